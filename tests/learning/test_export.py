"""ONNX export: one graph from history to joint targets, equal to torch, with metadata."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnx
import onnxruntime as ort
import torch

from dexdribbler.cli import main as cli
from dexdribbler.learning.export import DeployablePolicy
from dexdribbler.learning.runner import Trainer
from tests.learning.helpers import tiny_cfg


def test_onnx_matches_torch_and_carries_metadata(tmp_path: Path) -> None:
    trainer = Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    trainer.learn()
    out = tmp_path / "policy.onnx"
    assert cli(["export", "--checkpoint", str(trainer.run_dir / "last.pt"), "--out", str(out)]) == 0
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    torch_policy = DeployablePolicy(trainer.alg.actor, trainer.env).eval()
    # random histories drawn from the observation distribution the normaliser has seen
    norm = trainer.alg.actor.obs_normalizer
    gen = torch.Generator().manual_seed(0)
    history = (norm.mean + norm.std * torch.randn(16, 25 * 49, generator=gen)).numpy().astype(np.float32)
    onnx_targets, onnx_actions, onnx_estimate = session.run(None, {"observation_history": history})
    with torch.no_grad():
        targets, actions, estimate = torch_policy(torch.from_numpy(history))
    assert np.abs(onnx_actions - actions.numpy()).max() < 1e-5
    assert np.abs(onnx_targets - targets.numpy()).max() < 1e-5
    assert np.abs(onnx_estimate - estimate.numpy()).max() < 1e-4 * max(1.0, np.abs(estimate.numpy()).max())
    # the deterministic actor output is the policy mean
    with torch.no_grad():
        mean = trainer.alg.actor(trainer.env.get_observations())
    env_history = trainer.env.get_observations()["policy"].numpy()
    assert np.abs(session.run(["actions"], {"observation_history": env_history})[0] - mean.numpy()).max() < 1e-5
    meta = {p.key: json.loads(p.value) for p in onnx.load(str(out)).metadata_props}
    assert meta["joint_names"][0] == "FR_hip_joint" and len(meta["default_joint_pos_rad"]) == 12
    assert meta["control_rate_hz"] == 50.0 and meta["kp_nm_per_rad"][0] == 20.0
    assert meta["observation_step_layout"][0] == ["projected_gravity_b", 0, 3]
    assert meta["history_length"] == 25 and meta["method"] == "dexdribbler"


def test_exported_policy_runs_in_the_evaluation_suite(tmp_path: Path) -> None:
    from dexdribbler.eval.common import resolve_policy_spec
    from dexdribbler.eval.experiments import run_ate

    trainer = Trainer(tiny_cfg(tmp_path, iterations=1), quiet=True)
    trainer.learn()
    out = tmp_path / "policy.onnx"
    cli(["export", "--checkpoint", str(trainer.run_dir / "last.pt"), "--out", str(out)])
    spec = resolve_policy_spec(str(out))
    assert spec.method == "dexdribbler"
    onnx_result = run_ate(spec, "high", 2, 0, duration_s=0.2, interval_s=0.1)
    torch_result = run_ate(resolve_policy_spec(str(trainer.run_dir / "last.pt")), "high", 2, 0, 0.2, 0.1)
    np.testing.assert_allclose(onnx_result["ate_mps"], torch_result["ate_mps"], atol=1e-4)
