"""``dexdribbler perception eval``: the ball observer on rendered simulation, and in the loop.

1. **Recorded run.** One env runs a policy (scripted or a checkpoint) with the ball rolling
   away in front of the robot. Every control step both fisheye cameras are rendered
   (``perception/render.py``), the detector (or, with ``--detector oracle``, the render's
   exact occlusion-aware box) gives each camera's box, frames are dropped with the env's
   randomised camera frame rate, and the observer fuses the two geometric models of each
   camera with the estimated ball velocity. The estimator's velocity is stood in for by the
   true body-frame ball velocity plus N(0, 0.3 m/s) noise per axis, the noise of the filter's
   velocity rows (R = 0.1); the body velocity (also an estimator output) and the gyro turn it
   into the rate of change of the body-frame position (``observer.relative_velocity_b``).
   Reported: horizontal RMSE in the body frame of each single measurement (two models x two
   cameras, the boxes the observer uses) on the steps it measured, of the filter on the same
   steps and on all steps, detection, drop, occlusion and cut-box counts, and a plot of
   estimate against truth over time.
2. **In the loop.** The same policy's ATE over a few envs, once with the ball observation
   from ground truth and once from images -> detector -> filter (the newest history row's
   ball slice is overwritten before the policy acts), same seeds; the difference is
   reported. Rendering bounds it: about 0.2 s per env and step on 2 cores.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.dataset import CAMERAS
from dexdribbler.perception.detector import FLIP_TEST, BallDetector
from dexdribbler.perception.kalman import KalmanCfg
from dexdribbler.perception.observer import BallObserver, MountedCamera
from dexdribbler.perception.pipeline import MEASUREMENTS, PerceptionPipeline, fuse
from dexdribbler.tasks.env import DribbleEnv
from dexdribbler.utils.atomic import atomic_path, writable_folder, write_json_atomic, write_text_atomic


@dataclass
class PerceptionEvalCfg:
    """``dexdribbler perception eval``.

    Attributes:
        detector: a detector.pt from ``perception train``, or ``oracle`` (the render's exact boxes).
        policy: any policy the eval commands take (zero, stand, random, a checkpoint, a policy file,
            ``pretrained:NAME``, ``guided:``/``pusher:<walker>``).
        seconds: length of the recorded run (s).
        ball_distance_m: the ball starts this far in front of the robot...
        ball_speed_mps: ...rolling away at this speed.
        frame_drops: drop frames with the env's randomised camera frame rate.
        gate_chi2: the filter's chi^2 gate per 2-value measurement (13.8: chi^2(2) at 99.9 %;
            None: the paper's ungated filter).
        noise_model: ``paper`` (constant R) or ``geometric`` (each position's R from its box
            through its model; ``perception/kalman.py``).
        process_noise: diagonal of the filter's Q per control step (p_x, p_y, v_x, v_y).
            Default: white-noise relative acceleration of sigma_a = 10 m/s^2, i.e.
            (sigma_a^2 dt^4 / 4, sigma_a^2 dt^2) at dt = 0.02 s, picked on a recorded run of
            seed 1 (``docs/perception.md``). The paper's (0.01, 0.01, 0.2, 0.2) lets the
            position jump 0.1 m per 20 ms step, so the filter cannot average measurements.
        flip_test: the detector averages each frame with its mirror image (test-time flip;
            twice the compute; ``docs/perception.md`` measures both).
        border_margin_px: drop boxes within this many px of the image border or of the lens's
            field of view (a cut ball); None keeps every box (the paper).
        box_noise_px: the geometric R's box-corner error (px of the 928 x 800 image); None:
            the detector's own, measured on its validation images during training (its
            checkpoint's ``val.corner_rmse_px``, scaled to the full image); the oracle: 1 px.
        replay: a ``perception_eval.json`` of an earlier run: re-run only the observer, with
            these filter settings, on its recorded boxes (no rendering; no loop).
        loop_envs: envs of the in-the-loop ATE comparison (0 skips it).
        loop_seconds: length of each in-the-loop ATE run (s).
        face_px: cube-map face resolution.
        seed: seed of the env, frame drops and noise.
        out: report folder.
    """

    detector: str = "perception_detector/detector.pt"
    policy: str = "zero"
    seconds: float = 6.0
    ball_distance_m: float = 0.6
    ball_speed_mps: float = 0.5
    frame_drops: bool = True
    gate_chi2: float | None = 13.8
    noise_model: str = "geometric"
    box_noise_px: float | None = None
    border_margin_px: float | None = None
    process_noise: tuple[float, float, float, float] = (4e-6, 4e-6, 0.04, 0.04)
    flip_test: bool = FLIP_TEST
    replay: str | None = None
    loop_envs: int = 2
    loop_seconds: float = 10.0
    face_px: int = 256
    seed: int = 0
    out: str = "perception_eval"

    def __post_init__(self) -> None:
        for name in ("seconds", "loop_seconds"):
            if getattr(self, name) <= 0:
                raise ValueError(f"--{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.loop_envs < 0:
            raise ValueError(f"--loop-envs must be >= 0, got {self.loop_envs}")
        self.kalman()  # checks the filter settings before anything runs
        if self.replay is not None:
            if not Path(self.replay).is_file():
                raise ValueError(f"--replay {self.replay!r} is not a file")
        elif self.detector != "oracle" and not Path(self.detector).is_file():
            raise ValueError(f"--detector {self.detector!r} is neither 'oracle' nor an existing detector file")

    def kalman(self, detector_box_noise_px: float = 1.0) -> KalmanCfg:
        noise = detector_box_noise_px if self.box_noise_px is None else self.box_noise_px
        return KalmanCfg(process_noise=tuple(self.process_noise), gate_chi2=self.gate_chi2,
                         noise_model=self.noise_model, box_noise_px=noise)  # fmt: skip


def _load_detector(cfg: PerceptionEvalCfg) -> tuple[BallDetector | None, float, KalmanCfg]:
    """The detector (None: the oracle), its image scale and the filter settings for it."""
    if cfg.detector == "oracle":
        return None, 0.5, cfg.kalman()
    detector = BallDetector.load(cfg.detector, flip_test=cfg.flip_test)
    scale = detector.width / FisheyeCamera().width_px
    noise = detector.validation.get("corner_rmse_px")
    if cfg.box_noise_px is None and cfg.noise_model == "geometric" and noise is None:
        raise ValueError(f"detector {cfg.detector!r} records no box-corner error (trained before it was measured); "
                         "pass --box-noise-px (its `perception score` corner_rmse_px / image scale)")  # fmt: skip
    return detector, scale, cfg.kalman(float(noise) / scale if noise is not None else 1.0)


def _rmse(errors: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum(errors**2, axis=-1)))) if len(errors) else float("nan")


def recorded_run(cfg: PerceptionEvalCfg) -> dict[str, object]:
    """Part 1 of the module docstring."""
    from dexdribbler.eval.common import load_eval_policy, make_eval_env, resolve_policy_spec, set_ball_ahead

    spec = resolve_policy_spec(cfg.policy)
    env = make_eval_env(spec, "flat", 1, cfg.seed, cfg.seconds)
    policy = load_eval_policy(spec, env, cfg.seed)
    heading = set_ball_ahead(env, cfg.ball_distance_m, cfg.ball_speed_mps)
    env.reset_history()
    detector, scale, kalman = _load_detector(cfg)
    pipe = PerceptionPipeline(
        env,
        detector,
        scale,
        cfg.face_px,
        cfg.frame_drops,
        cfg.seed,
        kalman,
        border_margin_px=cfg.border_margin_px,
    )
    steps = round(cfg.seconds / env.dt_s)
    truth, estimates, measured, inputs = [], [], [], []
    obs, start = env.get_observations(), time.perf_counter()
    for t in range(steps):
        with torch.inference_mode():
            env.command_w[:] = heading * cfg.ball_speed_mps
            obs, _, _, _ = env.step(policy(obs))
        s = env.world.kinematics(env_ids=np.zeros(1, dtype=np.int64), dtype=torch.float64)
        truth.append(s.ball_pos_b[0, :2].cpu().numpy())
        out = pipe.perceive(0)
        estimates.append(np.full(2, np.nan) if out["estimate_b"] is None else out["estimate_b"][:2])
        measured.append(out["measurements"])
        inputs.append(out["inputs"])
        if (t + 1) % max(1, steps // 10) == 0:
            rate = (t + 1) / (time.perf_counter() - start)
            print(f"  recorded run step {t + 1}/{steps} ({rate:.1f} steps/s, ETA {(steps - t - 1) / rate:.0f} s)",
                  file=sys.stderr, flush=True)  # fmt: skip
    pipe.close()
    env.close()
    result = _score(np.array(truth), np.array(estimates), np.array(measured), env.dt_s)
    result["series"]["inputs"] = inputs
    return {"box_noise_px": kalman.box_noise_px, **result, "counts": pipe.counts,
            "dt_s": env.dt_s, "ball_radius_m": env.world.ball.radius_m}  # fmt: skip


def _score(truth_a: np.ndarray, est_a: np.ndarray, meas_a: np.ndarray, dt_s: float) -> dict[str, object]:
    """RMSE of each measurement model and of the filter on the same steps; (T,2), (T,2), (T,4,2)."""
    valid = ~np.isnan(est_a).any(axis=1)
    rows = {}
    for k, name in enumerate(MEASUREMENTS):
        steps_k = ~np.isnan(meas_a[:, k]).any(axis=1) & valid
        rows[name] = {
            "steps": int(steps_k.sum()),
            "rmse_m": _rmse(meas_a[steps_k, k] - truth_a[steps_k]),
            "filter_rmse_same_steps_m": _rmse(est_a[steps_k] - truth_a[steps_k]),
        }
    beats = all(r["filter_rmse_same_steps_m"] < r["rmse_m"] for r in rows.values() if r["steps"])
    return {
        "models": rows,
        "filter": {"steps": int(valid.sum()), "rmse_m": _rmse(est_a[valid] - truth_a[valid])},
        "filter_beats_every_model": bool(beats),
        "series": {
            "time_s": (np.arange(1, len(truth_a) + 1) * dt_s).tolist(),
            "truth_b": truth_a.tolist(),
            "filter_b": est_a.tolist(),
            "measurements_b": meas_a.tolist(),
        },
    }


def replay(cfg: PerceptionEvalCfg) -> dict[str, object]:
    """The observer with this config's filter settings on the boxes, velocities and IMU of a
    recorded run (``--replay perception_eval.json``): no rendering, no detector."""
    from dexdribbler.sim.robots import get_robot

    path = Path(cfg.replay)  # type: ignore[arg-type]
    try:
        recorded = json.loads(path.read_text())["recorded"]
        series = recorded["series"]
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ValueError(f"--replay {str(path)!r} is not a perception_eval.json of an earlier run: {err}") from err
    if "inputs" not in series:
        raise ValueError(f"{str(path)!r} holds no observer inputs (recorded before they were saved); record it again")
    robot = get_robot("go1")
    pair = (MountedCamera.from_robot(robot, CAMERAS[0], FisheyeCamera()),
            MountedCamera.from_robot(robot, CAMERAS[1], FisheyeCamera()))  # fmt: skip
    kalman = cfg.kalman(recorded["box_noise_px"])
    observer = BallObserver(pair, recorded["dt_s"], recorded["ball_radius_m"], kalman,
                            border_margin_px=cfg.border_margin_px)  # fmt: skip
    estimates, measured = [], []
    for inputs in recorded["series"]["inputs"]:
        estimate, m = fuse(observer, inputs)
        estimates.append(np.full(2, np.nan) if estimate is None else estimate[:2])
        measured.append(m)
    truth = np.array(recorded["series"]["truth_b"])
    result = _score(truth, np.array(estimates), np.array(measured), recorded["dt_s"])
    result["series"]["inputs"] = recorded["series"]["inputs"]
    counts = {**recorded["counts"], "cut_at_border": "not recounted in a replay"}
    return {"box_noise_px": kalman.box_noise_px, **result, "counts": counts, "replayed": str(path),
            "dt_s": recorded["dt_s"], "ball_radius_m": recorded["ball_radius_m"]}  # fmt: skip


def in_the_loop(cfg: PerceptionEvalCfg) -> dict[str, object]:
    """Part 2 of the module docstring: ATE with ground-truth and with perceived ball positions."""
    from dexdribbler.eval.common import resolve_policy_spec
    from dexdribbler.eval.experiments import run_ate

    spec = resolve_policy_spec(cfg.policy)
    detector, scale, kalman = _load_detector(cfg)
    pipes: list[PerceptionPipeline] = []

    def perceived(env: DribbleEnv):
        pipes.append(
            PerceptionPipeline(
                env, detector, scale, cfg.face_px, cfg.frame_drops, cfg.seed, kalman, False, cfg.border_margin_px
            )
        )
        return pipes[-1].observe_hook

    truth = run_ate(spec, "flat", cfg.loop_envs, cfg.seed, cfg.loop_seconds, cfg.loop_seconds)
    seen = run_ate(spec, "flat", cfg.loop_envs, cfg.seed, cfg.loop_seconds, cfg.loop_seconds, observe=perceived)
    for pipe in pipes:
        pipe.close()
    return {
        "envs": cfg.loop_envs,
        "seconds": cfg.loop_seconds,
        "ate_ground_truth_mps": truth["mean_ate_mps"],
        "ate_perceived_mps": seen["mean_ate_mps"],
        "ate_difference_mps": seen["mean_ate_mps"] - truth["mean_ate_mps"],  # type: ignore[operator]
        "counts": pipes[0].counts if pipes else {},
    }


def _plot(result: dict[str, object], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    series = result["series"]  # type: ignore[index]
    t = np.array(series["time_s"])
    truth, est, meas = np.array(series["truth_b"]), np.array(series["filter_b"]), np.array(series["measurements_b"])
    fig, axes = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    for axis, ax in enumerate(axes):
        for k, name in enumerate(MEASUREMENTS):
            ax.plot(t, meas[:, k, axis], ".", ms=3, alpha=0.5, label=name.replace("_", " "))
        ax.plot(t, truth[:, axis], "k-", lw=2, label="truth")
        ax.plot(t, est[:, axis], "r-", lw=1.5, label="Kalman filter")
        ax.set_ylabel(f"ball {'xy'[axis]} in body frame (m)")
        ax.set_ylim(np.nanmin(truth[:, axis]) - 1.0, np.nanmax(truth[:, axis]) + 1.0)  # outliers off the plot
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[1].set_xlabel("time (s)")
    fig.tight_layout()
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=120)
    plt.close(fig)


def _markdown(cfg: PerceptionEvalCfg, recorded: dict, loop: dict | None) -> str:
    noise = f" (box noise {recorded['box_noise_px']:.1f} px)" if cfg.noise_model == "geometric" else ""
    source = f"replay of `{cfg.replay}`" if cfg.replay else f"detector: `{cfg.detector}`, policy: `{cfg.policy}`"
    lines = [f"# Perception evaluation ({source})", "",
             f"Recorded run: {cfg.seconds:g} s, ball {cfg.ball_distance_m:g} m ahead rolling at "
             f"{cfg.ball_speed_mps:g} m/s, frame drops {'on' if cfg.frame_drops else 'off'}; filter: R "
             f"{cfg.noise_model}{noise}"
             + f", Q {tuple(cfg.process_noise)}, gate {cfg.gate_chi2}, border margin {cfg.border_margin_px} px, "
             f"flip test {cfg.flip_test}.", "",
             "| measurement | steps | RMSE (m) | filter RMSE on the same steps (m) |",
             "| --- | --- | --- | --- |"]  # fmt: skip
    for name, r in recorded["models"].items():
        lines.append(f"| {name} | {r['steps']} | {r['rmse_m']:.3f} | {r['filter_rmse_same_steps_m']:.3f} |")
    f = recorded["filter"]
    lines += [f"| Kalman filter (all steps) | {f['steps']} | {f['rmse_m']:.3f} | |", "",
              f"Filter beats every single measurement: **{recorded['filter_beats_every_model']}**. "
              f"Frames: {recorded['counts']}.", "", "![estimate vs truth](estimate_vs_truth.png)", ""]  # fmt: skip
    if loop:
        lines += ["## In the loop", "", f"{loop['envs']} envs x {loop['seconds']:g} s, same seeds: ATE "
                  f"{loop['ate_ground_truth_mps']:.3f} m/s with the true ball position, "
                  f"{loop['ate_perceived_mps']:.3f} m/s with the perceived one "
                  f"(difference {loop['ate_difference_mps']:+.3f} m/s).", ""]  # fmt: skip
    return "\n".join(lines)


def main(cfg: PerceptionEvalCfg) -> dict[str, object]:
    out = writable_folder(cfg.out)
    recorded = replay(cfg) if cfg.replay else recorded_run(cfg)
    loop = in_the_loop(cfg) if cfg.loop_envs and not cfg.replay else None
    result = {"recorded": recorded, "in_the_loop": loop, "settings": asdict(cfg)}
    write_json_atomic(out / "perception_eval.json", result)
    _plot(recorded, out / "estimate_vs_truth.png")
    report = _markdown(cfg, recorded, loop)
    write_text_atomic(out / "summary.md", report)
    print(report)
    return result
