"""Detector training / detection commands and the perception evaluation, end to end (small)."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pytest
import torch

from dexdribbler.cli import main
from dexdribbler.perception.dataset import DatasetCfg, generate
from dexdribbler.perception.detector import BallDetector, infer
from dexdribbler.perception.evaluation import PerceptionEvalCfg
from dexdribbler.perception.evaluation import main as perception_eval


def test_train_detect_and_onnx_on_a_tiny_dataset(tmp_path: Path) -> None:
    data, model = tmp_path / "data", tmp_path / "model"
    generate(DatasetCfg(out=str(data), num_scenes=4, val_fraction=0.5, scale=0.25, face_px=64), progress=False)
    assert main(["perception", "train", "--data", str(data), "--out", str(model), "--epochs", "1",
                 "--batch-size", "2", "--width", "8"]) == 0  # fmt: skip
    metrics = json.loads((model / "metrics.json").read_text())
    assert 0.0 <= metrics["val"]["ap50"] <= 1.0 and metrics["cpu_ms_per_frame"] > 0
    detector = BallDetector.load(str(model / "detector.pt"))
    frame = torch.rand(1, 3, detector.height, detector.width)
    session = ort.InferenceSession(str(model / "detector.onnx"), providers=["CPUExecutionProvider"])
    onnx_out = session.run(None, {"image": frame.numpy()})[0]  # the flip test is inside the graph
    np.testing.assert_allclose(onnx_out, infer(detector.net, frame, flip=True).detach().numpy(), atol=1e-4)
    images = sorted(str(p) for p in (data / "images").rglob("*.png"))[:2]
    assert main(["perception", "detect", "--model", str(model / "detector.pt"), "--images", *images,
                 "--out", str(tmp_path / "det")]) == 0  # fmt: skip
    assert len(json.loads((tmp_path / "det" / "detections.json").read_text())) == 2
    assert main(["perception", "score", "--model", str(model / "detector.pt"), "--data", str(data)]) == 0
    # fine-tuning from the checkpoint on two folders (the same one twice: twice the images)
    assert main(["perception", "train", "--data", str(data), str(data), "--out", str(tmp_path / "tuned"),
                 "--epochs", "1", "--batch-size", "2", "--init", str(model / "detector.pt")]) == 0  # fmt: skip
    tuned = json.loads((tmp_path / "tuned" / "metrics.json").read_text())
    assert (
        tuned["train_images"] == 2 * metrics["train_images"]
        and BallDetector.load(str(tmp_path / "tuned" / "detector.pt")).net.width == 8
    )
    assert (tmp_path / "det" / Path(images[0]).name).is_file()
    with pytest.raises(ValueError, match="not a dexdribbler detector checkpoint"):
        BallDetector.load(str(data / "boxes.json"))


def test_perception_eval_with_oracle_boxes(tmp_path: Path) -> None:
    cfg = PerceptionEvalCfg(detector="oracle", policy="stand", seconds=0.6, loop_envs=1, loop_seconds=0.1,
                            face_px=64, out=str(tmp_path))  # fmt: skip
    result = perception_eval(cfg)
    recorded = result["recorded"]
    assert recorded["counts"]["frames"] == 2 * 30 and "cut_at_border" in recorded["counts"]
    assert recorded["box_noise_px"] == 1.0  # the oracle's boxes, the geometric R by default
    front = recorded["models"]["viewing_angle_front"]
    assert front["steps"] > 0 and front["rmse_m"] < 0.1  # exact boxes of a ball 0.6 m ahead
    assert np.isfinite(recorded["filter"]["rmse_m"]) and recorded["filter"]["rmse_m"] < 0.2
    loop = result["in_the_loop"]
    assert np.isfinite(loop["ate_perceived_mps"]) and np.isfinite(loop["ate_ground_truth_mps"])
    for name in ("perception_eval.json", "estimate_vs_truth.png", "summary.md"):
        assert (tmp_path / name).is_file()
    # the observer alone, replayed on the recorded boxes: the same settings give the same track
    again = perception_eval(PerceptionEvalCfg(replay=str(tmp_path / "perception_eval.json"), out=str(tmp_path / "r")))
    assert again["recorded"]["filter"]["rmse_m"] == pytest.approx(recorded["filter"]["rmse_m"], abs=1e-12)
    assert again["in_the_loop"] is None
    replayed = str(tmp_path / "perception_eval.json")
    loose_cfg = PerceptionEvalCfg(replay=replayed, noise_model="paper", process_noise=(1.0, 1.0, 1.0, 1.0),
                                  out=str(tmp_path / "r2"))  # fmt: skip
    loose = perception_eval(loose_cfg)
    assert loose["recorded"]["filter"]["rmse_m"] != pytest.approx(recorded["filter"]["rmse_m"], abs=1e-6)
    with pytest.raises(ValueError, match="neither 'oracle' nor an existing detector file"):
        PerceptionEvalCfg(detector="missing.pt")
    with pytest.raises(ValueError, match="noise_model must be one of"):
        PerceptionEvalCfg(detector="oracle", noise_model="learned")
