"""The runtime's safety layer: soft start, target limits, watchdog, ball loss.

Each is a small object with one job, run by the control loop (``deploy/runtime.py``) every
step, and tested on its own (``tests/deploy/test_safety.py``).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class SafetyCfg:
    """Limits of the safety layer.

    Attributes:
        soft_start_s: the joint targets move linearly from the measured pose to the default
            pose over this long before the policy takes over.
        max_target_rate_radps: joint targets change by at most this per second.
        state_timeout_s: robot state older than this stops the robot (damping).
        camera_timeout_s: no camera frame for this long stops the robot (None: no check,
            for a ball source without cameras).
        max_tilt_rad: a body tilt (angle between the body z axis and up) beyond this stops it.
        damping_kd_nms_per_rad: the damping stop: zero stiffness, this damping, hold.
        ball_lost_std_m: the ball is lost once the filter's position standard deviation
            (the square root of the larger eigenvalue of its position covariance) exceeds this.
        ball_lost_stand_s: after this long lost, the command becomes zero (stand).
    """

    soft_start_s: float = 2.0
    max_target_rate_radps: float = 20.0
    state_timeout_s: float = 0.1
    camera_timeout_s: float | None = 0.5
    max_tilt_rad: float = 1.0
    damping_kd_nms_per_rad: float = 2.0
    ball_lost_std_m: float = 0.5
    ball_lost_stand_s: float = 1.0

    def __post_init__(self) -> None:
        for name in ("soft_start_s", "max_target_rate_radps", "state_timeout_s", "max_tilt_rad", "ball_lost_std_m"):
            if not getattr(self, name) > 0:
                raise ValueError(f"--safety.{name.replace('_', '-')} must be > 0, got {getattr(self, name)}")
        if self.camera_timeout_s is not None and not self.camera_timeout_s > 0:
            raise ValueError(f"--safety.camera-timeout-s must be > 0, got {self.camera_timeout_s}")


class SoftStart:
    """q*(t) = q0 + min(t / T, 1) (q_default - q0) from the pose measured at the first call."""

    def __init__(self, default_rad: np.ndarray, duration_s: float) -> None:
        self.default_rad = default_rad
        self.duration_s = duration_s
        self.start_rad: np.ndarray | None = None
        self.elapsed_s = 0.0

    @property
    def done(self) -> bool:
        return self.start_rad is not None and self.elapsed_s >= self.duration_s

    def target(self, measured_rad: np.ndarray, dt_s: float) -> np.ndarray:
        if self.start_rad is None:
            self.start_rad = measured_rad.copy()
        self.elapsed_s += dt_s
        alpha = min(self.elapsed_s / self.duration_s, 1.0)
        return self.start_rad + alpha * (self.default_rad - self.start_rad)


class TargetLimiter:
    """Joint targets clipped to the joint ranges and changed by at most rate x dt per step."""

    def __init__(self, low_rad: np.ndarray, high_rad: np.ndarray, max_rate_radps: float) -> None:
        self.low_rad, self.high_rad, self.max_rate_radps = low_rad, high_rad, max_rate_radps
        self.last: np.ndarray | None = None

    def __call__(self, target_rad: np.ndarray, dt_s: float) -> np.ndarray:
        out = np.clip(target_rad, self.low_rad, self.high_rad)
        if self.last is not None:
            step = self.max_rate_radps * dt_s
            out = np.clip(out, self.last - step, self.last + step)
        self.last = out.copy()
        return out


def tilt_rad(quat_wxyz: np.ndarray) -> float:
    """Angle between the body z axis and the world's up (0 when level)."""
    _, x, y, _ = quat_wxyz
    up_z = 1.0 - 2.0 * (x * x + y * y)  # z component of the body z axis in the world
    return math.acos(max(-1.0, min(1.0, up_z))) if math.isfinite(up_z) else math.inf


class Watchdog:
    """Decides the damping stop: stale state, stale camera frames, tilt or a NaN anywhere.
    Once tripped it stays tripped (the reason is kept); a restart is a new run. Before the
    first camera frame, the frame age counts from the first check (cameras take a moment to
    deliver their first frame)."""

    def __init__(self, cfg: SafetyCfg) -> None:
        self.cfg = cfg
        self.reason: str | None = None
        self.started_s: float | None = None

    def check(
        self, now_s: float, state_time_s: float, last_frame_s: float | None, quat_wxyz: np.ndarray, *values: np.ndarray
    ) -> str | None:
        if self.reason is not None:
            return self.reason
        cfg = self.cfg
        self.started_s = now_s if self.started_s is None else self.started_s
        frame_age_s = now_s - (self.started_s if last_frame_s is None else last_frame_s)
        if not all(np.isfinite(v).all() for v in (quat_wxyz, *values)) or not math.isfinite(state_time_s):
            self.reason = "NaN in the robot state or the policy output"
        elif now_s - state_time_s > cfg.state_timeout_s:
            self.reason = f"robot state {now_s - state_time_s:.3f} s old (limit {cfg.state_timeout_s} s)"
        elif cfg.camera_timeout_s is not None and frame_age_s > cfg.camera_timeout_s:
            age = f"never in {frame_age_s:.3f} s" if last_frame_s is None else f"{frame_age_s:.3f} s ago"
            self.reason = f"last camera frame {age} (limit {cfg.camera_timeout_s} s)"
        elif tilt_rad(quat_wxyz) > cfg.max_tilt_rad:
            self.reason = f"body tilt {tilt_rad(quat_wxyz):.2f} rad (limit {cfg.max_tilt_rad} rad)"
        return self.reason


class BallLoss:
    """The ball is lost when the filter's position uncertainty exceeds the limit; the policy
    is then fed the filter's prediction, and after ``ball_lost_stand_s`` a stand command."""

    def __init__(self, cfg: SafetyCfg) -> None:
        self.cfg = cfg
        self.lost_for_s = 0.0

    def update(self, position_cov: np.ndarray | None, dt_s: float) -> bool:
        """Is the ball lost now? ``position_cov``: the filter's 2x2 position covariance (None
        before the first detection: lost)."""
        std = math.inf if position_cov is None else math.sqrt(max(np.linalg.eigvalsh(position_cov).max(), 0.0))
        lost = not std <= self.cfg.ball_lost_std_m
        self.lost_for_s = self.lost_for_s + dt_s if lost else 0.0
        return lost

    def command(self, command_w: np.ndarray) -> np.ndarray:
        return np.zeros_like(command_w) if self.lost_for_s >= self.cfg.ball_lost_stand_s else command_w
