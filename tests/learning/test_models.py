"""The actor with the context estimator, and the estimator loss in the PPO update."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import torch

from dexdribbler.learning.build import build_algorithm
from dexdribbler.learning.config import ModelCfg, TrainCfg, eval_env_cfg
from dexdribbler.learning.runner import Trainer
from dexdribbler.tasks.env import DribbleEnv
from tests.learning.helpers import SMALL_MODEL, tiny_cfg


def test_paper_sizes_and_inputs() -> None:
    env = DribbleEnv(eval_env_cfg("dexdribbler"), 2, threads=1)
    alg = build_algorithm(env, TrainCfg(num_envs=2, init="none"), multi_gpu=None)  # from scratch: the paper's
    actor = alg.actor
    estimator_sizes = [m.out_features for m in actor.estimator if isinstance(m, torch.nn.Linear)]
    actor_sizes = [m.out_features for m in actor.mlp if isinstance(m, torch.nn.Linear)]
    critic_sizes = [m.out_features for m in alg.critic.mlp if isinstance(m, torch.nn.Linear)]
    assert estimator_sizes == [512, 256, 70]
    assert actor_sizes == [512, 256, 128, 12]
    assert critic_sizes == [512, 256, 128, 1]
    assert actor.estimator[0].in_features == 25 * 49
    assert actor.mlp[0].in_features == 25 * 49 + 70  # pi(O_t, z_t)
    current = build_algorithm(env, TrainCfg(num_envs=2, model=ModelCfg(actor_input="current")), None).actor
    assert current.mlp[0].in_features == 49 + 70  # released code: o_t and z_t
    assert isinstance(actor.estimator[1], torch.nn.ELU)


def test_estimate_is_detached_from_the_actor_gradient() -> None:
    env = DribbleEnv(eval_env_cfg("dexdribbler"), 4, threads=1)
    actor = build_algorithm(env, TrainCfg(num_envs=4, model=SMALL_MODEL), None).actor
    obs = env.get_observations()
    actor(obs).sum().backward()
    assert all(p.grad is None or p.grad.abs().sum() == 0 for p in actor.estimator.parameters())
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.mlp.parameters())
    loss, groups = actor.estimator_losses({"all": slice(0, 70)})
    loss.backward()
    assert any(p.grad is not None and p.grad.abs().sum() > 0 for p in actor.estimator.parameters())
    assert set(groups) == {"all"}


def test_the_current_step_actor_reads_the_newest_step_and_the_estimate() -> None:
    env = DribbleEnv(eval_env_cfg("dexdribbler"), 2, threads=1)
    cfg = TrainCfg(num_envs=2, init="none", model=dataclasses.replace(SMALL_MODEL, actor_input="current"))
    actor = build_algorithm(env, cfg, None).actor
    history = torch.randn(2, 25 * 49)
    estimate = torch.randn(2, 70)
    latent = actor.actor_latent(history, estimate)
    torch.testing.assert_close(latent, torch.cat([history[:, -49:], estimate], dim=-1))  # o_t (newest) and z_t


def test_estimator_regression_learns_normalised_targets() -> None:
    torch.manual_seed(0)
    env = DribbleEnv(eval_env_cfg("dexdribbler"), 64, threads=1)
    actor = build_algorithm(env, TrainCfg(num_envs=64, model=SMALL_MODEL), None).actor
    obs = env.get_observations()
    actor.update_normalization(obs)
    normalised = actor.target_normalizer(obs["estimator"])
    assert normalised.std(dim=0).max() < 1.5  # no unit dominates: every target near unit scale
    assert obs["estimator"].mean(dim=0).abs().max() > 0.1  # the raw targets are not centred ...
    assert normalised.mean(dim=0).abs().max() < 1e-3  # ... the normalised ones are: the statistics were updated
    optim = torch.optim.Adam(actor.estimator.parameters(), lr=1e-3)
    losses = []
    for _ in range(60):
        actor(obs)
        loss, _ = actor.estimator_losses({"all": slice(0, 70)})
        optim.zero_grad()
        loss.backward()
        optim.step()
        losses.append(loss.item())
    assert losses[-1] < 0.5 * losses[0]


def test_update_reports_estimator_losses_per_group(tmp_path: Path) -> None:
    trainer = Trainer(tiny_cfg(tmp_path), quiet=True)
    obs = trainer.env.get_observations()
    from dexdribbler.learning.progress import IterationStats

    trainer.collect(obs, IterationStats(8, "cpu", trainer.env.dt_s))
    losses = trainer.alg.update()
    expected = {"dr_params", "body", "ball", "ball_prediction"}
    assert set(trainer.alg.estimator_slices) == expected
    assert {f"estimator/{g}" for g in expected} <= set(losses)
    assert all(math.isfinite(v) for v in losses.values())
    assert {"value", "surrogate", "entropy", "estimator", "kl"} <= set(losses)
    reduced = Trainer(tiny_cfg(tmp_path, method="dribblebot", run_name="reduced"), quiet=True)
    assert set(reduced.alg.estimator_slices) == {"body", "ball"}
    assert reduced.env.get_observations()["estimator"].shape[1] == 13
