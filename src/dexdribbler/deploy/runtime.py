"""``dexdribbler deploy``: the control loop that runs an exported dribbler on a robot.

Every control period (the policy's rate, 50 Hz): read the robot state; take the camera frames
that arrived; step the ball observer (the paper's Kalman filter on the two cameras' boxes, the
estimator's ball velocity of the previous step as its velocity measurement); assemble the
observation from the policy's metadata (``deploy/policy.py``); run the policy and estimator
(onnxruntime); pass the joint targets through the safety layer (``deploy/safety.py``) and
send them with the policy's PD gains. A soft start brings the robot to the default pose
first; the watchdog turns any fault into a damping stop; a lost ball feeds the policy the
filter's prediction, then a stand command. Every step is logged (``deploy/log.py``).

Commands are in the robot's body frame at the first step (world frame = that frame): a
constant (``--command VX,VY``), the built-in ``--script dribble-and-stop`` (1 m/s forward for
5 s, then 0: the paper's experiment) or a CSV file of ``t_s,vx_mps,vy_mps`` rows (each holds
from its time on).
"""

from __future__ import annotations

import csv
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexdribbler.deploy.log import StepLog
from dexdribbler.deploy.policy import DeployError, ObservationBuilder, OnnxPolicy, projected_gravity
from dexdribbler.deploy.robots import Robot
from dexdribbler.deploy.safety import BallLoss, SafetyCfg, SoftStart, TargetLimiter, Watchdog
from dexdribbler.perception.dataset import CAMERAS
from dexdribbler.perception.observer import BallObserver, Detection, MountedCamera
from dexdribbler.sim.robots import get_robot

SCRIPTS = {"dribble-and-stop": ((0.0, 1.0, 0.0), (5.0, 0.0, 0.0))}
"""Built-in command scripts: (t_s, vx, vy) rows, each holding from its time on."""
MODES = ("soft_start", "policy", "stopped")


def read_command_file(path: str) -> tuple[tuple[float, float, float], ...]:
    """``t_s,vx_mps,vy_mps`` rows (a header line is allowed), times increasing from 0."""
    if not Path(path).is_file():
        raise DeployError(f"--command-file {path!r} does not exist")
    rows: list[tuple[float, float, float]] = []
    with open(path, newline="") as f:
        for n, row in enumerate(csv.reader(f), start=1):
            if not row or (n == 1 and not row[0].strip().lstrip("-").replace(".", "", 1).isdigit()):
                continue
            try:
                t, vx, vy = (float(v) for v in row)
            except ValueError:
                raise DeployError(f"--command-file {path}: line {n} {row} is not t_s,vx_mps,vy_mps") from None
            if not all(math.isfinite(v) for v in (t, vx, vy)) or (rows and t <= rows[-1][0]) or t < 0:
                raise DeployError(f"--command-file {path}: line {n}: times must be finite, >= 0 and increasing")
            rows.append((t, vx, vy))
    if not rows:
        raise DeployError(f"--command-file {path}: no command rows")
    return tuple(rows)


def command_at(schedule: tuple[tuple[float, float, float], ...], t_s: float) -> np.ndarray:
    current = (0.0, 0.0)
    for t, vx, vy in schedule:
        if t_s + 1e-9 >= t:
            current = (vx, vy)
    return np.array(current)


@dataclass
class DeployCfg:
    """``dexdribbler deploy``.

    Attributes:
        policy: an exported ONNX policy (``dexdribbler export``), or a checkpoint, policy file
            or ``pretrained:NAME`` (exported first, next to the log).
        robot: ``sim`` (the simulated Go1 and ball, stepped with the loop).
        seconds: run length (s) after the soft start.
        command: constant ball command ``VX,VY`` (m/s, body frame at the start).
        script: a built-in command script (``dribble-and-stop``); overrides ``command``.
        command_file: a CSV of ``t_s,vx_mps,vy_mps`` rows; overrides both.
        ball_ahead_m: (sim) the ball's start, this far ahead of the robot.
        camera_rate_hz: (sim) frame rate of each camera.
        realtime: pace the loop at the control rate (otherwise as fast as it computes).
        log: where to write the step log (``.npz``); an existing file is refused unless
            ``--overwrite``.
        overwrite: replace an existing log.
        seed: (sim) world seed.
        safety: limits of the safety layer.
    """

    policy: str = "pretrained:go1_dexdribbler"
    robot: str = "sim"
    seconds: float = 8.0
    command: str = "1.0,0.0"
    script: str | None = None
    command_file: str | None = None
    ball_ahead_m: float = 0.35
    camera_rate_hz: float = 30.0
    realtime: bool = False
    log: str = "deploy_log.npz"
    overwrite: bool = False
    seed: int = 0
    safety: SafetyCfg = field(default_factory=SafetyCfg)

    def __post_init__(self) -> None:
        if self.robot not in ("sim",):
            raise ValueError(f"--robot must be sim (no Go1 SDK adapter in this version), got {self.robot!r}")
        if not self.seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {self.seconds}")
        if self.script is not None and self.script not in SCRIPTS:
            raise ValueError(f"--script must be one of {list(SCRIPTS)}, got {self.script!r}")
        if not self.camera_rate_hz > 0:
            raise ValueError(f"--camera-rate-hz must be > 0, got {self.camera_rate_hz}")

    def schedule(self) -> tuple[tuple[float, float, float], ...]:
        if self.command_file is not None:
            return read_command_file(self.command_file)
        if self.script is not None:
            return SCRIPTS[self.script]
        try:
            vx, vy = (float(v) for v in self.command.split(","))
        except ValueError:
            raise DeployError(f"--command must be VX,VY in m/s, got {self.command!r}") from None
        return ((0.0, vx, vy),)


class Runtime:
    """The control loop (see module docstring) for one policy on one robot."""

    def __init__(self, policy: OnnxPolicy, robot: Robot, safety: SafetyCfg) -> None:
        meta = policy.meta
        if tuple(robot.joint_names) != meta.joint_names:
            raise DeployError(f"robot joints {list(robot.joint_names)} are not the policy's {list(meta.joint_names)}")
        if abs(robot.control_rate_hz - meta.control_rate_hz) > 1e-6:
            raise DeployError(f"the robot runs at {robot.control_rate_hz} Hz, the policy at {meta.control_rate_hz} Hz")
        self.policy, self.robot, self.meta, self.safety = policy, robot, meta, safety
        self.dt_s = 1.0 / meta.control_rate_hz
        spec = get_robot(meta.robot)
        mounts = tuple(MountedCamera.from_robot(spec, name) for name in CAMERAS)
        self.observer = BallObserver(mounts, self.dt_s, ball_radius_m=meta.ball_radius_m)  # type: ignore[arg-type]
        self.obs = ObservationBuilder(meta)
        self.soft_start = SoftStart(meta.default_joint_pos_rad, safety.soft_start_s)
        self.limiter = TargetLimiter(meta.joint_low_rad, meta.joint_high_rad, safety.max_target_rate_radps)
        self.watchdog = Watchdog(safety)
        self.ball_loss = BallLoss(safety)
        n = len(meta.joint_names)
        self.last_action = np.zeros(n)
        self.last_targets = meta.default_joint_pos_rad.copy()
        self.estimate = np.zeros(max(sl.stop for sl in meta.estimate_layout.values()))
        self.last_frame_s: float | None = None
        self.ball_b = np.zeros(3)

    def _ball(self, frames, state, up_b) -> tuple[np.ndarray, bool]:
        detections: list[Detection | None] = [None, None]
        for frame in frames:
            detections[frame.camera] = frame.detection
            self.last_frame_s = frame.time_s if self.last_frame_s is None else max(self.last_frame_s, frame.time_s)
        est = self.policy.estimate_block
        height = est(self.estimate, "base_height")
        ball = self.observer.step(
            (detections[0], detections[1]), est(self.estimate, "ball_vel_b"),
            float(height[0]) if height is not None and height[0] > 0.05 else 0.3, up_b,
            est(self.estimate, "base_lin_vel_b"), state.gyro_radps,
        )  # fmt: skip
        cov = self.observer.filter.P[:2, :2] if self.observer.filter.initialized else None
        lost = self.ball_loss.update(cov, self.dt_s)
        if ball is not None:
            self.ball_b = ball
        elif self.observer.filter.initialized:  # no usable box this step: the filter's prediction
            self.ball_b = np.array([*self.observer.filter.x[:2], 0.0])
        return self.ball_b, lost

    def step(self, now_s: float, command_w: np.ndarray, log: StepLog, truth_b: np.ndarray | None = None) -> str:
        """One control period; returns the mode it ran in (``MODES``)."""
        t0 = time.perf_counter()
        state = self.robot.read_state()
        frames = self.robot.frames()
        up_b = -projected_gravity(state.quat_wxyz)
        ball_b, lost = self._ball(frames, state, up_b)
        command_w = self.ball_loss.command(command_w)
        step_obs = self.obs.step_observation(state, self.last_action, ball_b, command_w)
        targets, actions, self.estimate = self.policy(self.obs.push(step_obs))
        self.obs.advance_clock()
        reason = self.watchdog.check(now_s, state.time_s, self.last_frame_s, state.quat_wxyz,
                                     state.joint_pos_rad, state.joint_vel_radps, targets, actions)  # fmt: skip
        kp, kd = self.meta.kp_nm_per_rad, self.meta.kd_nms_per_rad
        if reason is not None:
            mode, sent = "stopped", np.nan_to_num(state.joint_pos_rad)
            kp, kd = np.zeros_like(kp), np.full_like(kd, self.safety.damping_kd_nms_per_rad)
        elif not self.soft_start.done:
            mode, sent = "soft_start", self.limiter(self.soft_start.target(state.joint_pos_rad, self.dt_s), self.dt_s)
            actions = np.zeros_like(actions)  # the policy watches; its history holds zero actions
        else:
            mode = "policy"
            applied = self.last_targets if self.meta.action_lag_steps else targets  # as in training
            sent = self.limiter(applied, self.dt_s)
        self.last_action, self.last_targets = actions, targets
        compute_ms = (time.perf_counter() - t0) * 1e3
        self.robot.send(sent, kp, kd)
        log.add(time_s=now_s, mode=MODES.index(mode), joint_pos_rad=state.joint_pos_rad,
                joint_vel_radps=state.joint_vel_radps, quat_wxyz=state.quat_wxyz, gyro_radps=state.gyro_radps,
                step_obs=step_obs, actions=actions, targets_sent_rad=sent, command_w=command_w, ball_obs_b=ball_b,
                ball_truth_b=np.full(3, np.nan) if truth_b is None else truth_b, ball_lost=float(lost),
                filter_x=self.observer.filter.x, filter_p_diag=np.diag(self.observer.filter.P),
                detections=_detections(frames), compute_ms=compute_ms, estimate=self.estimate)  # fmt: skip
        return mode


def _detections(frames) -> np.ndarray:
    """(2, 5) boxes with confidence of this step's frames, NaN where none arrived or no ball."""
    out = np.full((2, 5), np.nan)
    for frame in frames:
        if frame.detection is not None:
            out[frame.camera] = [*frame.detection.box, frame.detection.confidence]
    return out


def resolve_onnx(source: str, out_dir: Path) -> Path:
    """An ONNX file as is; anything ``export`` takes is exported into ``out_dir`` first."""
    if source.endswith(".onnx"):
        return Path(source)
    from dexdribbler.learning.export import ExportCfg
    from dexdribbler.learning.export import main as export

    path = out_dir / (Path(source.removeprefix("pretrained:")).stem + ".onnx")
    export(ExportCfg(checkpoint=source, out=str(path)))
    return path


def run(cfg: DeployCfg) -> dict[str, float]:
    from dexdribbler.deploy.robots import SimRobot

    schedule = cfg.schedule()  # a bad command file fails before anything moves
    log_path = Path(cfg.log)
    if log_path.exists() and not cfg.overwrite:
        raise DeployError(f"--log {cfg.log} exists; choose another path or pass --overwrite")
    log_path.parent.mkdir(parents=True, exist_ok=True)
    policy = OnnxPolicy(resolve_onnx(cfg.policy, log_path.parent))
    robot = SimRobot(seed=cfg.seed, ball_ahead_m=cfg.ball_ahead_m, camera_rate_hz=cfg.camera_rate_hz)
    runtime = Runtime(policy, robot, cfg.safety)
    log = StepLog({"policy": cfg.policy, "robot": cfg.robot, "control_rate_hz": policy.meta.control_rate_hz})
    stop = {"signal": 0}
    previous = signal.signal(signal.SIGINT, lambda signum, _f: stop.update(signal=signum))
    steps = round((cfg.seconds + cfg.safety.soft_start_s) / runtime.dt_s)
    start, policy_steps, stopped_at = time.monotonic(), 0, None
    try:
        for k in range(steps):
            now = robot.time_s
            # the script's clock starts when the policy takes over; zero command during the soft start
            command = command_at(schedule, policy_steps * runtime.dt_s) if runtime.soft_start.done else np.zeros(2)
            policy_steps += runtime.soft_start.done
            if stop["signal"]:
                runtime.watchdog.reason = runtime.watchdog.reason or "Ctrl-C"
            mode = runtime.step(now, command, log, truth_b=robot.ball_pos_b())
            if mode == "stopped":
                stopped_at = k if stopped_at is None else stopped_at
                if k - stopped_at >= round(1.0 / runtime.dt_s):  # the damping stop held for 1 s
                    break
            if cfg.realtime:
                time.sleep(max(0.0, start + (k + 1) * runtime.dt_s - time.monotonic()))
    finally:
        signal.signal(signal.SIGINT, previous)
        summary = log.summary()
        summary["stop_reason"] = runtime.watchdog.reason or ""
        log.write(log_path, summary)
        robot.close()
    return summary


def main(cfg: DeployCfg) -> dict[str, float]:
    summary = run(cfg)
    print(f"wrote {cfg.log}: {summary['steps']:.0f} steps, loop compute p50 {summary['compute_ms_p50']:.2f} ms, "
          f"p99 {summary['compute_ms_p99']:.2f} ms; ball observed-vs-true RMSE {summary['ball_rmse_m']:.3f} m"
          + (f"; stopped: {summary['stop_reason']}" if summary["stop_reason"] else ""))  # fmt: skip
    if summary["stop_reason"] == "Ctrl-C":
        raise SystemExit(130)
    return summary
