"""Warm start of a dribbling policy from a locomotion one: it acts like P on the shared inputs."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from dexdribbler.learning.checkpoint import load_checkpoint
from dexdribbler.learning.runner import Trainer
from dexdribbler.learning.transfer import column_map
from tests.learning.helpers import tiny_cfg


@pytest.fixture(scope="module")
def locomotion_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    tmp = tmp_path_factory.mktemp("loco")
    trainer = Trainer(tiny_cfg(tmp, task="locomotion", iterations=2), quiet=True)
    trainer.learn()
    trainer.close()
    return trainer.run_dir / "last.pt"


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


@pytest.mark.parametrize("method", ["dexdribbler", "dribblebot"])
def test_a_transferred_dribbling_actor_acts_like_the_locomotion_actor(
    tmp_path: Path, locomotion_run: Path, method: str
) -> None:
    state = load_checkpoint(locomotion_run)
    new = Trainer(
        tiny_cfg(tmp_path, method=method, init=str(locomotion_run), iterations=1, precision="fp32"), quiet=True
    )
    old_cfg = tiny_cfg(
        tmp_path, task="locomotion", resume=str(locomotion_run), iterations=3, run_name="o", precision="fp32"
    )
    old = Trainer(old_cfg, quiet=True)
    new_actor, old_actor = new.alg.actor.eval(), old.alg.actor.eval()
    steps = 25
    old_hist = torch.randn(5, steps, old.env.step_obs_dim)
    # P's own further inputs (the velocity command) at their running mean: normalised to 0, they
    # add nothing, as the dribbler's missing command adds nothing
    mean = old_actor.obs_normalizer._mean.reshape(steps, -1)
    old_hist[..., 44:] = mean[:, 44:]
    new_hist = torch.randn(5, steps, new.env.step_obs_dim) * 3  # the new inputs hold anything
    new_hist[..., :44] = old_hist[..., :44]  # the proprioceptive slots both tasks share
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
    assert state["iteration"] == 2
    new.close()
    old.close()
