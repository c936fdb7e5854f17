"""Policy files and checkpoints load as plain data: no pickle code runs; shipped files are verified."""

from __future__ import annotations

import pickle
from pathlib import Path

import pytest
import torch

from dexdribbler.learning import policy_file
from dexdribbler.learning.checkpoint import CheckpointError, load_checkpoint, load_policy
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


class _Payload:
    def __reduce__(self):  # runs at unpickling
        return (Path.touch, (Path(_Payload.marker),))


def test_a_checkpoint_with_a_pickle_payload_is_refused_without_running_it(tmp_path: Path) -> None:
    marker = tmp_path / "ran"
    _Payload.marker = str(marker)
    bad = tmp_path / "evil.pt"
    payload = {"format": "dexdribbler-checkpoint-1", "payload": _Payload()}
    torch.save(payload, bad, pickle_protocol=pickle.HIGHEST_PROTOCOL)
    with pytest.raises(CheckpointError, match="refused"):
        load_checkpoint(bad)
    assert not marker.exists()


def test_a_policy_file_acts_like_its_checkpoint(tmp_path: Path) -> None:
    trainer = Trainer(tiny_cfg(tmp_path, task="locomotion"), quiet=True)
    trainer.learn()
    checkpoint = trainer.run_dir / "last.pt"
    digest = policy_file.write_policy_file(load_checkpoint(checkpoint), tmp_path / "policy.pt")
    assert digest == policy_file.sha256(tmp_path / "policy.pt")
    assert (tmp_path / "policy.pt").stat().st_size < checkpoint.stat().st_size  # no critic, no optimiser
    state = load_checkpoint(tmp_path / "policy.pt")
    assert "optimizer" not in state and "critic" not in state
    from_checkpoint, from_file = load_policy(checkpoint, trainer.env), load_policy(tmp_path / "policy.pt", trainer.env)
    obs = trainer.env.get_observations().clone()  # a view of the history otherwise
    # float16 weight matrices
    torch.testing.assert_close(from_file(obs), from_checkpoint(obs), atol=2e-3, rtol=0)
    trainer.close()


def test_pretrained_names_are_verified_against_the_manifest(monkeypatch: pytest.MonkeyPatch) -> None:
    with pytest.raises(ValueError, match="unknown pretrained policy"):
        policy_file.resolve("pretrained:no_such_policy")
    shipped = policy_file.manifest()
    if not shipped:
        pytest.skip("no policy shipped")
    name, entry = next(iter(shipped.items()))
    assert Path(policy_file.resolve(f"pretrained:{name}")).is_file()
    monkeypatch.setattr(policy_file, "manifest", lambda: {name: {**entry, "sha256": "0" * 64}})
    with pytest.raises(ValueError, match="checksum"):
        policy_file.resolve(f"pretrained:{name}")


@pytest.mark.parametrize("name", sorted(policy_file.manifest()))
def test_every_shipped_policy_verifies_loads_and_acts_in_its_task(name: str) -> None:
    from dexdribbler.learning.build import make_env
    from dexdribbler.learning.checkpoint import load_checkpoint, load_policy, train_cfg_from_state

    entry = policy_file.manifest()[name]
    assert entry["command"] and entry["figures"] and entry["iteration"] >= 1
    state = load_checkpoint(f"pretrained:{name}")
    assert "optimizer" not in state and "critic" not in state
    env = make_env(train_cfg_from_state(state, num_envs=2), 2, seed=0, threads=1)
    assert (state["train_cfg"]["task"] == "locomotion") == (entry["task"] == "locomotion")
    actions = load_policy(f"pretrained:{name}", env)(env.get_observations())
    assert actions.shape == (2, 12) and torch.isfinite(actions).all() and actions.abs().max() > 1e-3
    env.close()
