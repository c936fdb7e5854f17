"""Warm start of a dribbling policy from a locomotion one: it acts like P on the shared inputs."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from dexdribbler.learning.anchor import anchor_weight
from dexdribbler.learning.checkpoint import load_checkpoint
from dexdribbler.learning.config import PPOCfg
from dexdribbler.learning.runner import Trainer
from dexdribbler.learning.transfer import column_map
from tests.learning.helpers import SMALL_MODEL, tiny_cfg


def test_the_ball_command_takes_the_columns_of_the_body_velocity_command() -> None:
    new = [("gait", slice(0, 4)), ("ball_pos_b", slice(4, 7)), ("command_yaw", slice(7, 9))]
    old = [("gait", slice(0, 4)), ("velocity_command_yaw", slice(4, 7))]
    assert column_map(new, old) == [(0, 0), (1, 1), (2, 2), (3, 3), (7, 4), (8, 5)]


def test_the_column_map_pairs_named_blocks_at_every_history_step() -> None:
    new = [("a", slice(0, 2)), ("ball", slice(2, 5)), ("c", slice(5, 6))]
    old = [("a", slice(0, 2)), ("c", slice(2, 3))]
    assert column_map(new, old, repeats=2, new_width=6, old_width=3) == [
        (0, 0),
        (1, 1),
        (6, 3),
        (7, 4),
        (5, 2),
        (11, 5),
    ]


def _current_locomotion_run(tmp_path: Path) -> Path:
    trainer = Trainer(tiny_cfg(tmp_path, task="locomotion", run_name="cur", model=CURRENT_MODEL), quiet=True)
    trainer.learn()
    trainer.close()
    return trainer.run_dir / "last.pt"


CURRENT_MODEL = replace(SMALL_MODEL, actor_input="current")


@pytest.mark.parametrize(
    ("method", "actor_input"), [("dexdribbler", "history"), ("dribblebot", "history"), ("dexdribbler", "current")]
)
def test_a_transferred_dribbling_actor_acts_like_the_locomotion_actor(
    tmp_path: Path, locomotion_run: Path, method: str, actor_input: str
) -> None:
    model = SMALL_MODEL if actor_input == "history" else CURRENT_MODEL
    if actor_input == "current":
        locomotion_run = _current_locomotion_run(tmp_path)
    state = load_checkpoint(locomotion_run)
    new = Trainer(
        tiny_cfg(tmp_path, method=method, init=str(locomotion_run), iterations=1, precision="fp32", model=model),
        quiet=True,
    )
    old_cfg = tiny_cfg(
        tmp_path, task="locomotion", resume=str(locomotion_run), iterations=3, run_name="o", precision="fp32",
        model=model,
    )  # fmt: skip
    old = Trainer(old_cfg, quiet=True)
    new_actor, old_actor = new.alg.actor.eval(), old.alg.actor.eval()
    steps = 25
    old_hist = torch.randn(5, steps, old.env.step_obs_dim)
    # P's yaw-rate command at its running mean (normalised to 0 it adds nothing); its (vx, vy)
    # command is the dribbler's ball command in the yaw frame (the last two slots)
    mean = old_actor.obs_normalizer._mean.reshape(steps, -1)
    old_hist[..., 46] = mean[:, 46]
    new_hist = torch.randn(5, steps, new.env.step_obs_dim) * 3  # the ball terms hold anything
    new_hist[..., :44] = old_hist[..., :44]  # the proprioceptive slots both tasks share
    new_hist[..., 47:49] = old_hist[..., 44:46]  # ball command (yaw frame) = body command
    old_obs = TensorDict({"policy": old_hist.reshape(5, -1), "estimator": torch.zeros(5, 7)}, batch_size=[5])
    new_obs = TensorDict({"policy": new_hist.reshape(5, -1)}, batch_size=[5])
    with torch.inference_mode():
        torch.testing.assert_close(new_actor(new_obs), old_actor(old_obs), atol=1e-4, rtol=1e-4)
        # and the body-state estimate carries over (the estimator's shared output rows)
        z_new = new_actor.encode(new_actor.obs_normalizer(new_obs["policy"]))
        z_old = old_actor.encode(old_actor.obs_normalizer(old_obs["policy"]))
        names = [n for n, _ in new.env.observation_layout()["estimator"]]
        body = new.env.observation_layout()["estimator"][names.index("base_lin_vel_b")][1]
        torch.testing.assert_close(z_new[:, body.start : body.start + 7], z_old, atol=1e-4, rtol=1e-4)
    # the command matters: P commanded otherwise acts otherwise (so the pairing is not vacuous)
    other = new_hist.clone()
    other[..., 47:49] += 1.0
    with torch.inference_mode():
        moved = (new_actor(TensorDict({"policy": other.reshape(5, -1)}, batch_size=[5])) - new_actor(new_obs)).abs()
    assert moved.max() > 1e-3
    # the new first-layer columns the run knows: every ball-position column and every new target of z
    cols = new.alg.new_input_columns
    weight = new_actor.mlp[0].weight
    assert (weight[:, cols] == 0).all() and (weight.abs().sum(dim=0) == 0).sum() == len(cols)
    read = steps if actor_input == "history" else 1  # history steps the actor's first layer reads
    assert len(cols) == 3 * read + (weight.shape[1] - read * new.env.step_obs_dim - 7)
    assert state["iteration"] == 2
    new.close()
    old.close()


def test_auto_takes_the_actor_input_of_the_source_and_history_from_scratch(tmp_path: Path) -> None:
    source = _current_locomotion_run(tmp_path)
    auto = replace(SMALL_MODEL, actor_input="auto")
    warm = Trainer(tiny_cfg(tmp_path, init=str(source), model=auto, run_name="warm"), quiet=True)
    scratch = Trainer(tiny_cfg(tmp_path, model=auto, run_name="scratch"), quiet=True)
    assert warm.alg.actor.actor_input == "current" and warm.cfg.model.actor_input == "current"
    assert scratch.alg.actor.actor_input == "history"
    warm.close()
    scratch.close()


def test_a_warm_start_across_actor_inputs_is_refused_with_both_names(tmp_path: Path, locomotion_run: Path) -> None:
    with pytest.raises(ValueError, match=r"actor-input current: the source's actor reads --model\.actor-input history"):
        Trainer(tiny_cfg(tmp_path, init=str(locomotion_run), model=CURRENT_MODEL), quiet=True)


def test_the_anchor_keeps_a_fine_tuned_policy_near_its_source_and_survives_a_resume(
    tmp_path: Path, locomotion_run: Path
) -> None:
    fast = PPOCfg(num_steps_per_env=8, num_learning_epochs=4, num_mini_batches=2, learning_rate=3e-2, schedule="fixed")

    def run(name: str, coef: float, iterations: int = 4, **kw: object) -> Trainer:
        cfg = tiny_cfg(
            tmp_path, init=str(locomotion_run), iterations=iterations, critic_warmup_iterations=1, anchor_coef=coef,
            run_name=name, ppo=fast, **kw,
        )  # fmt: skip
        trainer = Trainer(cfg, quiet=True)
        trainer.learn()
        return trainer

    fresh = Trainer(tiny_cfg(tmp_path, init=str(locomotion_run), anchor_coef=1.0, run_name="fresh"), quiet=True)
    with torch.inference_mode():  # the anchor is the actor as transferred
        obs = fresh.env.get_observations()
        assert torch.equal(fresh.alg.anchor(obs), fresh.alg.actor.eval()(obs))
    transferred = {k: v.clone() for k, v in fresh.alg.anchor.state_dict().items()}
    fresh.close()
    free, held = run("free", 0.0), run("held", 50.0)
    assert free.alg.anchor is None and held.alg.anchor is not None
    source = held.alg.anchor  # the transferred actor, frozen: the same for both runs (same seed and source)
    for name, value in source.state_dict().items():  # training left it as transferred
        assert torch.equal(value, transferred[name]), name
    obs = held.env.get_observations()
    with torch.inference_mode():
        start = source(obs)
        drift = {
            name: (t.alg.actor.eval()(obs) - start).abs().mean().item() for name, t in (("free", free), ("held", held))
        }
    assert drift["free"] > 1e-3, drift  # without the anchor these updates move the policy
    assert drift["held"] < 0.5 * drift["free"], drift
    assert all(param.grad is None for param in source.parameters())
    assert all(row["anchor_kl"] > 0 for row in held.rows)  # (the source has a critic: no warm-up)
    assert all(math.isnan(row["anchor_kl"]) for row in free.rows)
    # beta 0 after the first update: logged, the anchor run on one mini-batch an update
    cfg = tiny_cfg(tmp_path, init=str(locomotion_run), iterations=4, anchor_coef=50.0, anchor_iterations=1,
                   run_name="decayed", ppo=fast)  # fmt: skip
    decayed = Trainer(cfg, quiet=True)
    calls = []
    decayed.alg.anchor.register_forward_hook(lambda *_: calls.append(1))
    decayed.learn()
    assert all(row["anchor_kl"] > 0 for row in decayed.rows)
    assert len(calls) == fast.num_learning_epochs * fast.num_mini_batches + 3
    decayed.close()
    # the schedule: constant, or falling to 0 over anchor_iterations policy updates
    assert anchor_weight(replace(held.cfg, anchor_iterations=4), -1) == 0.0
    assert anchor_weight(replace(held.cfg, anchor_iterations=4), 1) == pytest.approx(37.5)
    assert anchor_weight(replace(held.cfg, anchor_iterations=4), 9) == 0.0
    assert anchor_weight(held.cfg, 9) == 50.0
    # a resume keeps the run's own anchor; a run without one refuses --anchor-coef
    back = Trainer(replace(held.cfg, resume=str(held.run_dir / "last.pt"), iterations=5), quiet=True)
    for a, b in zip(back.alg.anchor.state_dict().values(), source.state_dict().values(), strict=True):
        assert torch.equal(a, b)
    with pytest.raises(ValueError, match=r"--anchor-coef 1.0 anchors to the warm start's source: give --init P"):
        tiny_cfg(tmp_path, anchor_coef=1.0)
    with pytest.raises(ValueError, match=r"--anchor-coef 50.0: checkpoint .* was trained without an anchor"):
        Trainer(replace(free.cfg, resume=str(free.run_dir / "last.pt"), iterations=5, anchor_coef=50.0), quiet=True)
    for t in (free, held, back):
        t.close()


def test_the_new_columns_normalisers_learn_the_new_tasks_statistics(tmp_path: Path, locomotion_run: Path) -> None:
    """The source's count (every sample it trained on) would freeze the new columns at mean 0,
    variance 1; they take this run's statistics instead, the shared ones go on from P's."""
    trainer = Trainer(tiny_cfg(tmp_path, init=str(locomotion_run), iterations=2), quiet=True)
    actor, layout = trainer.alg.actor, trainer.env.observation_layout()
    targets = dict(layout["estimator"])
    mass = targets["dr/ball_mass_kg"].start
    ball_x = (
        dict(layout["policy_step"])["ball_pos_b"].start + (actor.obs_dim // actor.step_obs_dim - 1) * actor.step_obs_dim
    )
    shared = dict(layout["policy_step"])["projected_gravity_b"].start + 2  # g_z of the first step
    before = actor.obs_normalizer._mean[0, shared].item()
    assert actor.target_normalizer._mean[0, mass] == 0.0 and actor.obs_normalizer._std[0, ball_x] == 1.0
    trainer.learn()
    drawn = trainer.env.get_observations()["estimator"][:, mass]  # this run's ball masses (privileged units)
    assert abs(actor.target_normalizer._mean[0, mass].item() - drawn.mean().item()) < 0.5 * drawn.std().item() + 1e-3
    assert 0 < actor.target_normalizer._std[0, mass].item() < 0.9
    assert actor.obs_normalizer._std[0, ball_x].item() != 1.0
    fresh = dict((id(normalizer), cols) for normalizer, cols in trainer.alg.fresh_columns)[id(actor.obs_normalizer)]
    assert ball_x in fresh and shared not in fresh  # the shared ones go on with P's statistics and count
    assert actor.obs_normalizer._mean[0, shared].item() == pytest.approx(before, abs=0.01)
    trainer.close()


def test_an_interrupted_critic_warm_up_goes_on_estimating_the_new_columns(tmp_path: Path, locomotion_run: Path) -> None:
    """A policy file has no critic: the new columns' statistics gather over the warm-up, and a
    resume during it goes on from the checkpoint's statistics."""
    from dexdribbler.learning.policy_file import write_policy_file

    write_policy_file(load_checkpoint(locomotion_run), tmp_path / "policy.pt")
    cfg = tiny_cfg(tmp_path, init=str(tmp_path / "policy.pt"), critic_warmup_iterations=3, iterations=1)
    trainer = Trainer(cfg, quiet=True)
    trainer.learn()
    left, counts = trainer.alg.fresh_updates_left, [s.count.item() for s in trainer.alg._fresh_stats]
    assert left == 2 and min(counts) > 0
    trainer.close()
    back = Trainer(replace(cfg, resume=str(trainer.run_dir / "last.pt"), iterations=2), quiet=True)
    assert back.alg.fresh_updates_left == left
    assert [s.count.item() for s in back.alg._fresh_stats] == counts
    assert [(name, cols) for name, cols, _ in back.alg.fresh_state()["columns"]] == [
        (name, cols) for name, cols, _ in trainer.alg.fresh_state()["columns"]
    ]  # each normaliser's own columns
    normalizer, cols = next((n, c) for n, c in back.alg.fresh_columns if n is back.alg.actor.obs_normalizer)
    before = normalizer._mean[0, cols].clone()  # the ball terms: they change at every step
    back.learn()
    assert back.alg.fresh_updates_left == left - 1
    samples = cfg.num_envs * cfg.ppo.num_steps_per_env
    assert [s.count.item() for s in back.alg._fresh_stats] == [c + samples for c in counts]
    assert not torch.equal(normalizer._mean[0, cols], before)
    for (n, c), stats in zip(back.alg.fresh_columns, back.alg._fresh_stats, strict=True):
        assert torch.equal(n._mean[:, c], stats._mean)  # the columns are the gathered statistics
    back.close()
