"""``dexdribbler bench deploy``: the deployment loop's compute per step and the detector's per
frame, against the 20 ms control period.

- ``loop``: ``repeats`` runs of the runtime on the lock-step simulated robot (``deploy
  --robot sim-lockstep``, boxes instead of images: observer + observation + policy + estimator +
  safety), ``steps`` steps each; p50 and p99 of each run's per-step compute, the median over runs.
- ``detector``: ``frames`` single-image calls of the ball detector (a ``perception train``
  checkpoint, or an untrained network of the default width, which costs the same) at its image
  size, with the default flip test, on the runtime's engine (onnxruntime; ``--engine torch`` for
  the module), on one frame and on both cameras' frames in one call; p50 and p99.
- ``pipeline``: the compute of one period in which both cameras' frames arrive (loop p99 plus
  the p99 of one detector call on both frames, as the runtime batches them), and the share of
  one core the whole pipeline keeps busy with both cameras at ``camera_rate_hz`` (loop p50 at
  the control rate plus 2 x rate x detector p50).
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dexdribbler.perception.detector import ENGINES, Engine
from dexdribbler.utils.threads import torch_threads


@dataclass
class BenchDeployCfg:
    """``dexdribbler bench deploy``.

    Attributes:
        policy: what ``deploy --policy`` takes.
        detector: a detector checkpoint; None: an untrained network of the default width at
            image scale ``image_scale``.
        image_scale: (no detector given) image size as a fraction of the camera's.
        steps: control steps per loop run (after a 1 s soft start).
        repeats: loop runs; the figures are their median.
        frames: detector calls.
        camera_rate_hz: each camera's frame rate for the pipeline's load.
        threads: the detector's threads (the loop's policy runs on one).
        engine: what runs the detector: ``onnxruntime`` (the runtime's) or ``torch``.
    """

    policy: str = "pretrained:go1_dexdribbler"
    detector: str | None = None
    image_scale: float = 0.25
    steps: int = 500
    repeats: int = 3
    frames: int = 100
    camera_rate_hz: float = 30.0
    threads: int = 1
    engine: Engine = "onnxruntime"

    def __post_init__(self) -> None:
        if self.engine not in ENGINES:
            raise ValueError(f"--engine {self.engine!r} is not one of {', '.join(ENGINES)}")
        for name in ("steps", "repeats", "frames", "threads"):
            if getattr(self, name) < 1:
                raise ValueError(f"--{name} must be >= 1, got {getattr(self, name)}")
        if not 0 < self.image_scale <= 1:
            raise ValueError(f"--image-scale must be in (0, 1], got {self.image_scale}")
        if not self.camera_rate_hz > 0:
            raise ValueError(f"--camera-rate-hz must be > 0, got {self.camera_rate_hz}")


def loop_figures(cfg: BenchDeployCfg, work: Path) -> dict[str, float]:
    from dexdribbler.deploy.runtime import DeployCfg, resolve_onnx, run
    from dexdribbler.deploy.safety import SafetyCfg

    onnx = resolve_onnx(cfg.policy, work)
    p50, p99 = [], []
    for k in range(cfg.repeats):
        dt_s = 0.02
        summary = run(DeployCfg(policy=str(onnx), robot="sim-lockstep", seconds=cfg.steps * dt_s,
                                log=str(work / f"loop{k}.npz"), safety=SafetyCfg(soft_start_s=1.0)))  # fmt: skip
        p50.append(summary["compute_ms_p50"])
        p99.append(summary["compute_ms_p99"])
    return {"loop_ms_p50": float(np.median(p50)), "loop_ms_p99": float(np.median(p99)),
            "loop_ms_p99_runs": p99}  # fmt: skip


def detector_figures(cfg: BenchDeployCfg) -> dict[str, float]:
    from dexdribbler.deploy.sim_server import image_shape
    from dexdribbler.perception.detector import BallDetector, BallNet

    if cfg.detector is not None:
        detector = BallDetector.load(cfg.detector, engine=cfg.engine, threads=cfg.threads)
        height, width = detector.height, detector.width
    else:
        height, width, _ = image_shape(cfg.image_scale)
        detector = BallDetector(BallNet(), (width, height), engine=cfg.engine, threads=cfg.threads)
    images = np.random.default_rng(0).integers(0, 255, size=(2, height, width, 3), dtype=np.uint8)
    out: dict[str, float] = {}
    with torch_threads(cfg.threads):
        for batch, key in ((1, "detector_ms"), (2, "detector_two_ms")):  # one camera's frame; both in one call
            times = []
            for k in range(cfg.frames + 5):
                t0 = time.perf_counter()
                detector.detect(images[:batch])
                if k >= 5:  # the first calls warm up
                    times.append((time.perf_counter() - t0) * 1e3)
            out[f"{key}_p50"], out[f"{key}_p99"] = (float(v) for v in np.percentile(times, [50, 99]))
    return {**out, "image_px": f"{width} x {height}"}  # type: ignore[dict-item]


def main(cfg: BenchDeployCfg) -> dict[str, object]:
    with tempfile.TemporaryDirectory() as tmp:
        out: dict[str, object] = {**loop_figures(cfg, Path(tmp)), **detector_figures(cfg)}
    period_ms = 20.0
    worst = out["loop_ms_p99"] + out["detector_two_ms_p99"]  # type: ignore[operator]
    busy = (out["loop_ms_p50"] / period_ms) + 2 * cfg.camera_rate_hz * out["detector_ms_p50"] / 1e3  # type: ignore[operator]
    out.update(period_with_two_frames_ms=worst, core_busy_fraction=busy)
    runs = ", ".join(f"{v:.2f}" for v in out.pop("loop_ms_p99_runs"))  # type: ignore[union-attr]
    print("| figure | value |\n| --- | --- |")
    print(
        f"| loop compute per step, no detector (median of {cfg.repeats} runs of {cfg.steps} steps), p50 / p99 | "
        f"{out['loop_ms_p50']:.2f} / {out['loop_ms_p99']:.2f} ms (p99 of the runs: {runs}) |"
    )
    print(
        f"| detector per frame ({out['image_px']} px, {cfg.engine}, {cfg.threads} thread), p50 / p99 | "
        f"{out['detector_ms_p50']:.2f} / {out['detector_ms_p99']:.2f} ms |"
    )
    print(
        f"| both cameras' frames in one call, p50 / p99 | {out['detector_two_ms_p50']:.2f} / "
        f"{out['detector_two_ms_p99']:.2f} ms |"
    )
    print(f"| a period with both cameras' frames (loop p99 + both-frame call p99) | {worst:.2f} ms of "
          f"{period_ms:.0f} ms |")  # fmt: skip
    print(f"| one core busy with both cameras at {cfg.camera_rate_hz:g} Hz | {100 * busy:.0f} % |")
    return out
