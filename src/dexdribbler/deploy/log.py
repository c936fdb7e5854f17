"""The deployment's step log and ``dexdribbler deploy replay``.

Format: one NumPy ``.npz`` file (columnar: one array per field, the first axis the step),
written atomically at the end of a run (also after a fault or Ctrl-C), plus ``header`` (a
JSON string: policy, robot, rate, the run's summary). Fields, per step:

- ``time_s`` (robot clock), ``mode`` (0 soft start, 1 policy, 2 damping stop), ``compute_ms``
  (observer + observation + policy + safety of the step), ``frames_ms`` (the robot's camera
  frames of the step: the detector on both cameras' new images where it runs one; the p99 of
  their sum, loop + frames, is ``period_ms_p99`` of the summary);
- ``joint_pos_rad``, ``joint_vel_radps`` (12), ``quat_wxyz`` (4), ``gyro_radps`` (3): the state read;
- ``detections`` (2, 5): each camera's box (x_min, y_min, x_max, y_max, confidence) of a frame
  that arrived that step, NaN otherwise; ``filter_x`` (4: position, velocity) and
  ``filter_p_diag`` (4): the Kalman filter after the step; ``ball_obs_b`` (3): what the policy
  saw; ``ball_lost`` (0/1); ``ball_truth_b`` (3): the true ball where known (sim), else NaN;
  ``truth_w`` (6): the true base and ball positions in the simulator's world frame (NaN on a
  robot);
- ``command_w`` (2), ``step_obs`` (49), ``actions`` (12), ``estimate`` (the estimator's
  outputs), ``targets_sent_rad`` (12).

``replay`` re-runs the observer and the policy on a log's recorded inputs (state, boxes,
commands) and reports how far its actions are from the logged ones, with plots of the
commands, the ball estimate against the truth and the loop's timing.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import tyro

from dexdribbler.utils.atomic import atomic_path


class StepLog:
    """Rows of named arrays, written as one ``.npz`` (see module docstring)."""

    def __init__(self, header: dict[str, object]) -> None:
        self.header = header
        self.rows: dict[str, list[np.ndarray]] = {}

    def add(self, **fields: object) -> None:
        for name, value in fields.items():
            self.rows.setdefault(name, []).append(np.array(value, dtype=np.float64, copy=True))

    def arrays(self) -> dict[str, np.ndarray]:
        return {name: np.stack(values) for name, values in self.rows.items()}

    def summary(self) -> dict[str, float]:
        if not self.rows:
            return {"steps": 0.0, "compute_ms_p50": float("nan"), "compute_ms_p99": float("nan"),
                    "period_ms_p99": float("nan"), "ball_rmse_m": float("nan")}  # fmt: skip
        a = self.arrays()
        policy = a["mode"] == 1
        err = np.linalg.norm(a["ball_obs_b"][:, :2] - a["ball_truth_b"][:, :2], axis=1)[policy]
        err = err[np.isfinite(err)]
        return {
            "steps": float(len(a["mode"])),
            "policy_steps": float(policy.sum()),
            "compute_ms_p50": float(np.percentile(a["compute_ms"], 50)),
            "compute_ms_p99": float(np.percentile(a["compute_ms"], 99)),
            "period_ms_p99": float(np.percentile(a["compute_ms"] + a["frames_ms"], 99)),
            "ball_rmse_m": float(np.sqrt(np.mean(err**2))) if len(err) else float("nan"),
        }

    def write(self, path: str | Path, summary: dict[str, object]) -> Path:
        path = Path(path)
        with atomic_path(path) as tmp, open(tmp, "wb") as f:
            np.savez(f, header=json.dumps({**self.header, "summary": summary}), **self.arrays())
        return path


def read_log(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"deploy log {str(path)!r} does not exist")
    try:
        with np.load(path, allow_pickle=False) as data:
            arrays = {k: data[k] for k in data.files}
    except (ValueError, OSError) as exc:
        raise ValueError(f"{str(path)!r} is not a deploy log (.npz): {exc}") from None
    if "header" not in arrays or "actions" not in arrays:
        raise ValueError(f"{str(path)!r} is not a deploy log (no header or actions)")
    return json.loads(str(arrays.pop("header"))), arrays


@dataclass
class ReplayCfg:
    """``dexdribbler deploy replay``.

    Attributes:
        log: a log written by ``dexdribbler deploy`` (positional: ``deploy replay LOG``).
        policy: the ONNX policy to replay with (default: the one the run exported, next to the log).
        out: where to write the plot.
    """

    log: tyro.conf.Positional[str]
    policy: str | None = None
    out: str = "deploy_replay.png"


def replay(cfg: ReplayCfg) -> dict[str, float]:
    """Re-run observer and policy on the log's inputs: the largest action difference to the
    logged ones over the policy steps, the ball RMSE, and a plot."""
    from dexdribbler.deploy.policy import OnnxPolicy, RobotState
    from dexdribbler.deploy.robots import CameraFrame
    from dexdribbler.deploy.runtime import Runtime, resolve_onnx
    from dexdribbler.deploy.safety import SafetyCfg
    from dexdribbler.perception.observer import Detection

    header, a = read_log(cfg.log)
    exported = Path(header["policy"].removeprefix("pretrained:")).stem + ".onnx"
    source = cfg.policy or str(Path(cfg.log).parent / exported)
    policy = OnnxPolicy(resolve_onnx(source, Path(cfg.log).parent))
    n = len(a["mode"])

    class Recorded:  # a robot that plays the log back
        joint_names = policy.meta.joint_names
        control_rate_hz = policy.meta.control_rate_hz
        k = 0

        @property
        def time_s(self) -> float:
            return float(a["time_s"][self.k])

        def ball_truth_b(self) -> np.ndarray:
            return a["ball_truth_b"][self.k]

        def truth_w(self) -> np.ndarray:
            return a["truth_w"][self.k]

        def read_state(self) -> RobotState:
            k = self.k
            return RobotState(a["time_s"][k], a["joint_pos_rad"][k], a["joint_vel_radps"][k], a["quat_wxyz"][k],
                              a["gyro_radps"][k])  # fmt: skip

        def frames(self) -> list[CameraFrame]:
            boxes = a["detections"][self.k]
            frames = []
            for cam in range(2):
                if np.isfinite(boxes[cam]).all():
                    frames.append(CameraFrame(cam, a["time_s"][self.k], Detection(boxes[cam, :4], boxes[cam, 4])))
            return frames

        def send(self, targets_rad, kp, kd) -> None:
            self.k += 1

        def close(self) -> dict[str, float]:
            return {}

    robot = Recorded()
    runtime = Runtime(policy, robot, SafetyCfg(camera_timeout_s=None, state_timeout_s=1e9))
    log = StepLog(header)
    for k in range(n):
        if a["mode"][k] >= 1:  # the live run's soft start decided when the policy took over: follow it
            runtime.soft_start.start_rad, runtime.soft_start.elapsed_s = a["joint_pos_rad"][k], np.inf
        runtime.step(a["command_w"][k], log)
    b = log.arrays()
    policy_rows = a["mode"] == 1
    diff = float(np.abs(b["actions"][policy_rows] - a["actions"][policy_rows]).max()) if policy_rows.any() else 0.0
    result = {"steps": float(n), "max_action_difference": diff, **{k: v for k, v in header["summary"].items()
                                                                    if isinstance(v, float)}}  # fmt: skip
    _plot(a, cfg.out)
    print(f"replayed {n} steps of {cfg.log}: largest action difference to the log {diff:.2e}; plot {cfg.out}")
    return result


def _plot(a: dict[str, np.ndarray], out: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = a["time_s"] - a["time_s"][0]
    fig, axes = plt.subplots(3, 1, figsize=(8, 8), sharex=True)
    axes[0].plot(t, a["command_w"][:, 0], label="command vx")
    axes[0].plot(t, a["command_w"][:, 1], label="command vy")
    axes[0].set_ylabel("m/s")
    for i, name in enumerate(("x", "y")):
        axes[1].plot(t, a["ball_obs_b"][:, i], label=f"ball {name} observed")
        axes[1].plot(t, a["ball_truth_b"][:, i], "--", label=f"ball {name} true")
    axes[1].set_ylabel("m (body)")
    axes[2].plot(t, a["compute_ms"], label="loop compute")
    if "frames_ms" in a:  # logs from before 2026-12-21 lack it
        axes[2].plot(t, a["compute_ms"] + a["frames_ms"], lw=0.8, label="with the camera frames (detector)")
    axes[2].set_ylabel("ms")
    axes[2].set_xlabel("s")
    for ax in axes:
        ax.legend(fontsize=7)
    fig.tight_layout()
    with atomic_path(Path(out)) as tmp:
        fig.savefig(tmp, format="png", dpi=90)
    plt.close(fig)
