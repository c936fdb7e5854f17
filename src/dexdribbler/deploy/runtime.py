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
5 s, then 0: the paper's experiment), a CSV file of ``t_s,vx_mps,vy_mps`` rows (each holds
from its time on), the arrow keys (``--keyboard``) or a joystick (``--joystick /dev/input/js0``);
see ``deploy/commands.py``.
"""

from __future__ import annotations

import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import torch

from dexdribbler.deploy.commands import SCRIPTS, JoystickCommand, KeyboardCommand, Schedule, read_command_file
from dexdribbler.deploy.log import StepLog
from dexdribbler.deploy.policy import DeployError, ObservationBuilder, OnnxPolicy, projected_gravity
from dexdribbler.deploy.robots import Robot
from dexdribbler.deploy.safety import BallLoss, SafetyCfg, SoftStart, TargetLimiter, Watchdog
from dexdribbler.perception.dataset import CAMERAS
from dexdribbler.perception.detector import BallDetector
from dexdribbler.perception.observer import BallObserver, Detection, MountedCamera
from dexdribbler.sim.robots import get_robot

MODES = ("soft_start", "policy", "stopped")
ROBOTS = ("sim", "sim-lockstep", "go1")


@dataclass
class DeployCfg:
    """``dexdribbler deploy``.

    Attributes:
        policy: an exported ONNX policy (``dexdribbler export``), or a checkpoint, policy file
            or ``pretrained:NAME`` (exported first, next to the log).
        robot: ``sim`` (the simulated Go1 and ball as a separate real-time process, over
            127.0.0.1 and shared memory) or ``sim-lockstep`` (the same world stepped inside the
            loop: exact and repeatable, as fast as it computes) or ``go1`` (the real robot through
            Unitree's legged SDK, ``deploy/go1.py``; needs ``--detector``).
        seconds: run length (s) after the soft start.
        command: constant ball command ``VX,VY`` (m/s, body frame at the start).
        script: a built-in command script (``dribble-and-stop``); overrides ``command``.
        command_file: a CSV of ``t_s,vx_mps,vy_mps`` rows; overrides both.
        keyboard: the arrow keys step the command by 0.25 m/s, space zeroes it; overrides the above.
        joystick: a Linux joystick device (``/dev/input/js0``): the left stick; overrides the above.
        max_command_mps: (keyboard, joystick) the largest command per axis (m/s).
        ball_ahead_m: (sim) the ball's start, this far ahead of the robot.
        terrain: (sim) the simulated world's terrain (``flat``: the nominal ball drag C_D 0.2
            unless ``randomize``; ``low``, ``mid``, ... as in ``dexdribbler eval``).
        randomize: (sim) draw the world's parameters from the training DR table with ``seed``
            (ball drag from the terrain's range), as the evaluation protocols do; off: the
            nominal robot and ball.
        camera_rate_hz: (sim) frame rate of each camera.
        cameras: (sim) ``boxes``: the process sends the ball's exact box per frame;
            ``images``: it renders each fisheye frame and the runtime runs ``detector`` on it.
        detector: a trained ball detector (``perception train``), for ``--cameras images`` and
            the Go1.
        go1_cameras: (go1) the front and down cameras' OpenCV devices, ``FRONT,DOWN``.
        image_scale: (images) rendered image size as a fraction of the camera's; must be the
            detector's.
        realtime: (sim-lockstep) pace the loop at the control rate (``sim`` is paced by the
            robot process's clock).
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
    keyboard: bool = False
    joystick: str | None = None
    max_command_mps: float = 1.5
    ball_ahead_m: float = 0.35
    terrain: str = "flat"
    randomize: bool = False
    camera_rate_hz: float = 30.0
    cameras: str = "boxes"
    detector: str | None = None
    go1_cameras: str = "0,1"
    image_scale: float = 0.25
    realtime: bool = False
    log: str = "deploy_log.npz"
    overwrite: bool = False
    seed: int = 0
    safety: SafetyCfg = field(default_factory=SafetyCfg)

    def __post_init__(self) -> None:
        if self.robot not in ROBOTS:
            raise ValueError(f"--robot must be one of {list(ROBOTS)}, got {self.robot!r}")
        if self.cameras not in ("boxes", "images"):
            raise ValueError(f"--cameras must be boxes or images, got {self.cameras!r}")
        if self.cameras == "images" and (self.robot != "sim" or self.detector is None):
            raise ValueError("--cameras images needs --robot sim and --detector PATH (a `perception train` model)")
        if self.robot == "go1" and self.detector is None:
            raise ValueError("--robot go1 needs --detector PATH (a `perception train` model) for its cameras")
        if len(self.go1_cameras.split(",")) != 2:
            raise ValueError(f"--go1-cameras must be FRONT,DOWN (two OpenCV devices), got {self.go1_cameras!r}")
        if not 0 < self.image_scale <= 1:
            raise ValueError(f"--image-scale must be in (0, 1], got {self.image_scale}")
        if not self.seconds > 0:
            raise ValueError(f"--seconds must be > 0, got {self.seconds}")
        if self.script is not None and self.script not in SCRIPTS:
            raise ValueError(f"--script must be one of {list(SCRIPTS)}, got {self.script!r}")
        if not self.camera_rate_hz > 0:
            raise ValueError(f"--camera-rate-hz must be > 0, got {self.camera_rate_hz}")
        from dexdribbler.sim.terrains import available_terrains

        if self.terrain not in available_terrains():
            raise ValueError(f"--terrain must be one of {available_terrains()}, got {self.terrain!r}")
        if self.robot == "go1" and (self.terrain != "flat" or self.randomize):
            raise ValueError(
                "--terrain and --randomize set the simulated world (--robot sim or sim-lockstep), not a Go1's"
            )

    def command_source(self) -> Schedule | KeyboardCommand | JoystickCommand:
        """The source of the ball command (``deploy/commands.py``)."""
        if self.joystick is not None:
            return JoystickCommand(self.joystick, self.max_command_mps)
        if self.keyboard:
            return KeyboardCommand(max_mps=self.max_command_mps)
        if self.command_file is not None:
            return Schedule(read_command_file(self.command_file))
        if self.script is not None:
            return Schedule(SCRIPTS[self.script])
        try:
            vx, vy = (float(v) for v in self.command.split(","))
        except ValueError:
            raise DeployError(f"--command must be VX,VY in m/s, got {self.command!r}") from None
        return Schedule(((0.0, vx, vy),))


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

    def step(self, command_w: np.ndarray, log: StepLog) -> str:
        """One control period; returns the mode it ran in (``MODES``)."""
        state = self.robot.read_state()
        now_s = self.robot.time_s
        truth_b, truth_w = self.robot.ball_truth_b(), self.robot.truth_w()  # the log's, where known
        t_frames = time.perf_counter()
        frames = self.robot.frames()  # through the detector where the robot's frames are images
        t0 = time.perf_counter()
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
                truth_w=np.full(6, np.nan) if truth_w is None else truth_w,
                filter_x=self.observer.filter.x, filter_p_diag=np.diag(self.observer.filter.P),
                detections=_detections(frames), compute_ms=compute_ms, frames_ms=(t0 - t_frames) * 1e3,
                estimate=self.estimate)  # fmt: skip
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


def load_detector(path: str) -> BallDetector:
    """``--detector``: its ONNX graph on onnxruntime, as the policy runs (1.5x torch's speed a
    frame on one thread, docs/deployment.md), built before the robot moves."""
    try:
        return BallDetector.load(path, engine="onnxruntime")
    except (ValueError, FileNotFoundError) as exc:
        raise DeployError(f"--detector {path}: {exc}") from None


def make_robot(cfg: DeployCfg, safety: SafetyCfg) -> Robot:
    """The robot ``cfg.robot`` names (``ROBOTS``)."""
    from dexdribbler.deploy.robots import SimRobot

    if cfg.robot == "sim-lockstep":
        return SimRobot(seed=cfg.seed, ball_ahead_m=cfg.ball_ahead_m, camera_rate_hz=cfg.camera_rate_hz,
                        terrain=cfg.terrain, randomize=cfg.randomize)  # fmt: skip
    from dexdribbler.deploy.sim_client import SimProcessRobot
    from dexdribbler.deploy.sim_server import SimServerCfg

    detector = load_detector(cfg.detector) if cfg.detector is not None else None
    if cfg.robot == "go1":
        from dexdribbler.deploy.go1 import Go1Robot

        assert detector is not None
        devices = tuple(int(d) if d.strip().isdigit() else d.strip() for d in cfg.go1_cameras.split(","))
        return Go1Robot(get_robot("go1").joint_names, detector, devices)  # type: ignore[arg-type]
    server = SimServerCfg(
        client_port=0, seed=cfg.seed, ball_ahead_m=cfg.ball_ahead_m, camera_rate_hz=cfg.camera_rate_hz,
        cameras=cfg.cameras, image_scale=cfg.image_scale, terrain=cfg.terrain, randomize=cfg.randomize,
    )  # fmt: skip
    return SimProcessRobot(server, detector, state_wait_s=safety.state_timeout_s)


def run(cfg: DeployCfg) -> dict[str, float]:
    if not cfg.max_command_mps > 0:
        raise DeployError(f"--max-command-mps must be > 0, got {cfg.max_command_mps}")
    log_path = Path(cfg.log)
    if log_path.exists() and not cfg.overwrite:
        raise DeployError(f"--log {cfg.log} exists; choose another path or pass --overwrite")
    log_path.parent.mkdir(parents=True, exist_ok=True)
    source = cfg.command_source()  # a bad command file or joystick fails before anything moves
    robot: Robot | None = None
    try:
        policy = OnnxPolicy(resolve_onnx(cfg.policy, log_path.parent))
        robot = make_robot(cfg, cfg.safety)
        runtime = Runtime(policy, robot, cfg.safety)
    except BaseException:
        source.close()
        if robot is not None:
            robot.close()
        raise
    world = {"seed": cfg.seed, "terrain": cfg.terrain, "randomize": cfg.randomize} if cfg.robot != "go1" else {}
    log = StepLog({"policy": cfg.policy, "robot": cfg.robot, "control_rate_hz": policy.meta.control_rate_hz, **world})
    stop = {"signal": 0}
    previous = signal.signal(signal.SIGINT, lambda signum, _f: stop.update(signal=signum))
    steps = round((cfg.seconds + cfg.safety.soft_start_s) / runtime.dt_s)
    print(f"deploy: robot {cfg.robot} connected; {cfg.seconds:g} s at {policy.meta.control_rate_hz:g} Hz after a "
          f"{cfg.safety.soft_start_s:g} s soft start (Ctrl-C stops)", flush=True)  # fmt: skip
    start, policy_steps, stopped_at = time.monotonic(), 0, None
    try:
        for k in range(steps):
            # the script's clock starts when the policy takes over; zero command during the soft start
            command = source(policy_steps * runtime.dt_s) if runtime.soft_start.done else np.zeros(2)
            policy_steps += runtime.soft_start.done
            if stop["signal"]:
                runtime.watchdog.reason = runtime.watchdog.reason or "Ctrl-C"
            mode = runtime.step(command, log)
            if mode == "stopped":
                stopped_at = k if stopped_at is None else stopped_at
                if k - stopped_at >= round(1.0 / runtime.dt_s):  # the damping stop held for 1 s
                    break
            if cfg.realtime and cfg.robot == "sim-lockstep":
                time.sleep(max(0.0, start + (k + 1) * runtime.dt_s - time.monotonic()))
    finally:
        signal.signal(signal.SIGINT, previous)
        source.close()
        summary = log.summary()
        summary["stop_reason"] = runtime.watchdog.reason or ""
        if cfg.script == "dribble-and-stop" and cfg.command_file is None and not (cfg.keyboard or cfg.joystick):
            summary.update(dribble_and_stop_verdict(log.arrays(), runtime.dt_s))
        summary.update({f"robot_{k}": float(v) for k, v in robot.close().items()})
        log.write(log_path, summary)
    return summary


def dribble_and_stop_verdict(a: dict[str, np.ndarray], dt_s: float) -> dict[str, float]:
    """The ``eval stop`` verdict of a ``--script dribble-and-stop`` run from its log, where the
    robot knows the truth (sim): success (ball within 0.5 m throughout, no damping stop, the ball
    carried at least half the commanded 5 m before the stop) and the ball's forward distance at
    the command's stop; a run that a damping stop ended before it is a fall (as in ``eval
    stop``), its distance taken at the log's last step (the run ends 1 s after the stop, where
    ``eval stop`` goes on to 5 s); empty when the run is too short for the script or the truth
    unknown."""
    from dexdribbler.eval.experiments import stop_verdict
    from dexdribbler.utils.rotations import yaw_from_quat

    policy = np.flatnonzero(a["mode"] >= 1)
    (t_stop, _, _), (t_go, speed, _) = SCRIPTS["dribble-and-stop"][1], SCRIPTS["dribble-and-stop"][0]
    switch = round((t_stop - t_go) / dt_s)
    stopped = np.array([(a["mode"][policy] == 2).any()])
    if len(policy) <= switch and stopped[0] and len(policy) > 0:
        switch = len(policy) - 1  # a damping stop ended the run during the dribble: judged where it ended
    if len(policy) <= switch or not np.isfinite(a["truth_w"][policy]).all():
        return {}
    truth = a["truth_w"][policy]
    yaw = float(yaw_from_quat(torch.as_tensor(a["quat_wxyz"][policy[0]])[None])[0])
    heading = np.array([[math.cos(yaw), math.sin(yaw)]])
    success, distance, travelled = stop_verdict(truth[:, None, 3:5], truth[:, None, 0:2], heading, switch, stopped,
                                                speed * (t_stop - t_go))  # fmt: skip
    return {"stop_success": float(success[0]), "ball_forward_m": float(travelled[0]),
            "max_ball_distance_m": float(distance.max())}  # fmt: skip


def main(cfg: DeployCfg) -> dict[str, float]:
    summary = run(cfg)
    print(f"wrote {cfg.log}: {summary['steps']:.0f} steps, loop compute p50 {summary['compute_ms_p50']:.2f} ms, "
          f"p99 {summary['compute_ms_p99']:.2f} ms, with the frames p99 {summary['period_ms_p99']:.2f} ms; "
          f"ball observed-vs-true RMSE {summary['ball_rmse_m']:.3f} m"
          + (f"; stopped: {summary['stop_reason']}" if summary["stop_reason"] else ""))  # fmt: skip
    if "stop_success" in summary:
        verdict = "success" if summary["stop_success"] else "no success"
        print(f"dribble-and-stop (eval stop's rule): {verdict}, ball carried {summary['ball_forward_m']:.2f} m, "
              f"at most {summary['max_ball_distance_m']:.2f} m away")  # fmt: skip
    if summary["stop_reason"] == "Ctrl-C":
        raise SystemExit(130)
    return summary
