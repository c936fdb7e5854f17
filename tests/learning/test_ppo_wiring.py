"""The PPO update with the estimator: rsl-rl's update when the estimator loss is off, and the
estimator learns when it is on (a sign error in the surrogate fails here)."""

from __future__ import annotations

import copy
from pathlib import Path

import pytest
import torch
from rsl_rl.algorithms import PPO

from dexdribbler.learning.checkpoint import load_checkpoint
from dexdribbler.learning.progress import IterationStats
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def _collected(tmp_path: Path) -> Trainer:
    """A tiny trainer whose storage holds one collected rollout."""
    trainer = Trainer(tiny_cfg(tmp_path, precision="fp32", num_envs=16), quiet=True)
    trainer.alg.train_mode()
    stats = IterationStats(trainer.env.num_envs, "cpu", trainer.env.dt_s)
    stats.begin()
    trainer.collect(trainer.env.get_observations(), stats)
    return trainer


@pytest.fixture
def rollout(tmp_path: Path):
    trainer = _collected(tmp_path)
    alg = trainer.alg
    yield trainer, copy.deepcopy(alg.storage), copy.deepcopy((alg.actor.state_dict(), alg.critic.state_dict()))
    trainer.close()


def _restore(alg, storage, weights) -> None:
    alg.storage = copy.deepcopy(storage)
    alg.actor.load_state_dict(weights[0])
    alg.critic.load_state_dict(weights[1])
    alg.optimizer = torch.optim.Adam([*alg.actor.parameters(), *alg.critic.parameters()], lr=1e-3)
    alg.learning_rate = 1e-3


def _params(alg) -> torch.Tensor:
    return torch.cat([p.detach().flatten().clone() for p in [*alg.actor.parameters(), *alg.critic.parameters()]])


def test_without_the_estimator_loss_the_update_is_rsl_rls(rollout) -> None:
    trainer, storage, weights = rollout
    alg = trainer.alg
    alg.estimator_loss_coef = 0.0
    alg.clip_param = 0.01  # surrogate and value clipping both active on this batch
    _restore(alg, storage, weights)
    torch.manual_seed(5)
    ours = alg.update()
    after_ours = _params(alg)
    _restore(alg, storage, weights)
    torch.manual_seed(5)
    theirs = PPO.update(alg)
    torch.testing.assert_close(_params(alg), after_ours, atol=1e-6, rtol=1e-5)
    assert ours["surrogate"] == pytest.approx(theirs["surrogate"], rel=1e-5, abs=1e-7)
    assert ours["value"] == pytest.approx(theirs["value"], rel=1e-5)
    _restore(alg, storage, weights)
    assert not torch.allclose(after_ours, _params(alg))  # the update did move the weights


def _estimator_mse(alg, storage) -> float:
    obs = storage.observations.flatten(0, 1)
    with torch.no_grad():
        alg.actor(obs)
        return float(alg.actor.estimator_losses({})[0])


def test_the_estimator_loss_falls_and_its_weights_move(tmp_path: Path) -> None:
    from dexdribbler.learning.config import ModelCfg

    model = ModelCfg(actor_hidden_dims=(32, 16), critic_hidden_dims=(32, 16), estimator_hidden_dims=(32,),
                     obs_normalization=False)  # fmt: skip
    trainer = Trainer(tiny_cfg(tmp_path, precision="fp32", num_envs=16, model=model), quiet=True)
    alg = trainer.alg
    alg.train_mode()
    stats = IterationStats(trainer.env.num_envs, "cpu", trainer.env.dt_s)
    stats.begin()
    trainer.collect(trainer.env.get_observations(), stats)
    storage = copy.deepcopy(alg.storage)
    before = {k: v.clone() for k, v in alg.actor.state_dict().items()}
    first = _estimator_mse(alg, storage)
    for _ in range(5):
        alg.storage = copy.deepcopy(storage)
        alg.update()
    assert _estimator_mse(alg, storage) < 0.9 * first
    assert all(not torch.equal(v, before[k]) for k, v in alg.actor.state_dict().items() if k.startswith("estimator."))
    trainer.close()


def test_a_frozen_actor_keeps_its_weights_while_the_critic_learns(tmp_path: Path) -> None:
    """The critic warm-up of a warm start: the policy head and std fixed, critic and estimator
    learn, no learning-rate change."""
    trainer = _collected(tmp_path)
    alg = trainer.alg
    actor = {k: v.clone() for k, v in alg.actor.state_dict().items() if k.startswith(("mlp.", "distribution."))}
    critic = {k: v.clone() for k, v in alg.critic.state_dict().items() if "normalizer" not in k}
    estimator = {k: v.clone() for k, v in alg.actor.state_dict().items() if k.startswith("estimator.")}
    lr = alg.learning_rate
    storage = copy.deepcopy(alg.storage)
    alg.actor_frozen = True
    alg.update()
    assert all(torch.equal(alg.actor.state_dict()[k], v) for k, v in actor.items())
    assert any(not torch.equal(alg.critic.state_dict()[k], v) for k, v in critic.items())
    assert any(not torch.equal(v, estimator[k]) for k, v in alg.actor.state_dict().items() if k in estimator)
    assert alg.learning_rate == lr
    # the policy head's gradients went through Adam (its moments warmed up for the first real step)
    head = [p for name, p in alg.actor.named_parameters() if "estimator." not in name]
    assert all(alg.optimizer.state[p]["exp_avg_sq"].abs().sum() > 0 for p in head)
    # the first update after the warm-up starts at the adaptive schedule's floor
    alg.storage = storage
    seen = []
    adapt = alg._adapt_learning_rate
    alg._adapt_learning_rate = lambda kl: (seen.append(alg.learning_rate), adapt(kl))
    alg.actor_frozen = False
    alg.update()
    assert seen[0] == alg.MIN_LEARNING_RATE < lr
    assert any(not torch.equal(alg.actor.state_dict()[k], v) for k, v in actor.items())
    trainer.close()


def test_a_warm_start_from_a_policy_file_warms_the_critic_up_first(tmp_path: Path) -> None:
    from dexdribbler.learning.policy_file import write_policy_file

    source = Trainer(tiny_cfg(tmp_path, iterations=1, run_name="src"), quiet=True)
    source.learn()
    source.close()
    write_policy_file(load_checkpoint(source.run_dir / "last.pt"), tmp_path / "policy.pt")
    trainer = Trainer(tiny_cfg(tmp_path, init=str(tmp_path / "policy.pt"), critic_warmup_iterations=2,
                               iterations=3, run_name="dst"), quiet=True)  # fmt: skip
    assert trainer.critic_warmup == 2
    frozen = []
    original = trainer.alg.update

    def update():
        frozen.append(trainer.alg.actor_frozen)
        return original()

    trainer.alg.update = update
    trainer.learn()
    assert frozen == [True, True, False]
    # a resume keeps the run's warm-up whatever --init says now
    resumed = Trainer(tiny_cfg(tmp_path, init="none", resume=str(trainer.run_dir / "model_2.pt"), iterations=3,
                               run_name="dst"), quiet=True)  # fmt: skip
    assert resumed.critic_warmup == 2 and resumed.iteration == 2
    resumed.close()
    with_critic = Trainer(tiny_cfg(tmp_path, init=str(source.run_dir / "last.pt"), run_name="d2"), quiet=True)
    assert with_critic.critic_warmup == 0  # a checkpoint's critic carries over: no warm-up
    trainer.close()
    with_critic.close()


def test_the_new_input_columns_move_by_their_factor(rollout) -> None:
    """One Adam step (one epoch, one mini-batch): the warm start's new first-layer columns move
    ``new_input_lr_factor`` times as far as with factor 1, every other weight the same."""
    trainer, storage, weights = rollout
    alg = trainer.alg
    alg.num_learning_epochs, alg.num_mini_batches, alg.desired_kl = 1, 1, None
    columns = torch.tensor([3, 7, 11])
    moved = {}
    for factor in (1.0, 10.0):
        _restore(alg, storage, weights)
        alg.new_input_columns, alg.new_input_lr_factor = columns, factor
        start = alg.actor.mlp[0].weight.detach().clone()
        alg.update()
        moved[factor] = alg.actor.mlp[0].weight.detach() - start
    torch.testing.assert_close(moved[10.0][:, columns], 10.0 * moved[1.0][:, columns])
    others = torch.ones(moved[1.0].shape[1], dtype=torch.bool)
    others[columns] = False
    torch.testing.assert_close(moved[10.0][:, others], moved[1.0][:, others])
    assert moved[1.0][:, columns].abs().sum() > 0
