"""The ball observer: detection boxes of the two fisheye cameras and the estimator's ball
velocity -> the ball position the policy expects (body frame, z = 0), through the paper's
Kalman filter.

Each camera's box gives two position measurements (viewing-angle and projection-
intersection models); a camera without a detection drops both. The filter starts from the
viewing-angle position of the more confident box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.kalman import BallKalmanFilter, KalmanCfg
from dexdribbler.perception.models import (
    camera_rotation_from_mujoco_xyaxes,
    projection_intersection_position,
    viewing_angle_position,
)
from dexdribbler.sim.robots import RobotSpec


@dataclass
class Detection:
    """One ball box (x_min, y_min, x_max, y_max) in px with its confidence."""

    box: np.ndarray
    confidence: float


@dataclass
class MountedCamera:
    """A fisheye camera and its pose in the body frame."""

    camera: FisheyeCamera
    rot_bc: np.ndarray
    pos_bc: np.ndarray

    @staticmethod
    def from_robot(robot: RobotSpec, name: str, camera: FisheyeCamera | None = None) -> MountedCamera:
        spec = next((c for c in robot.cameras if c.name == name), None)
        if spec is None:
            raise ValueError(f"robot {robot.name!r} has no camera {name!r}; cameras: {[c.name for c in robot.cameras]}")
        return MountedCamera(camera or FisheyeCamera(), camera_rotation_from_mujoco_xyaxes(spec.xyaxes),
                             np.asarray(spec.pos_m, dtype=float))  # fmt: skip


@dataclass
class BallObserver:
    """Fuses two cameras' detections and the estimated ball velocity (see module docstring)."""

    cameras: tuple[MountedCamera, MountedCamera]
    dt_s: float
    ball_radius_m: float = 0.09
    kalman: KalmanCfg = field(default_factory=KalmanCfg)
    reinit_after: int = 5
    """With a gate: re-initialise after this many steps in a row whose positions were all rejected."""

    def __post_init__(self) -> None:
        self.filter = BallKalmanFilter(self.dt_s, self.kalman)
        self._rejected_streak = 0

    def measurements(
        self,
        detections: tuple[Detection | None, Detection | None],
        base_height_m: float,
        up_b: np.ndarray | None = None,
    ) -> np.ndarray:
        """The 10-value measurement [angle1, angle2, center1, center2, (velocity)], NaN where
        missing. ``up_b``: the world's up direction in the body frame (None: a level body)."""
        m = np.full(10, np.nan)
        plane_z = self.ball_radius_m - base_height_m
        for k, (det, mount) in enumerate(zip(detections, self.cameras, strict=True)):
            if det is None:
                continue
            m[2 * k : 2 * k + 2] = viewing_angle_position(det.box, mount.camera, mount.rot_bc, mount.pos_bc,
                                                          2 * self.ball_radius_m)[:2]  # fmt: skip
            m[4 + 2 * k : 6 + 2 * k] = projection_intersection_position(
                det.box, mount.camera, mount.rot_bc, mount.pos_bc, plane_z, up_b
            )[:2]
        return m

    def step(
        self,
        detections: tuple[Detection | None, Detection | None],
        estimated_ball_vel_b: np.ndarray | None,
        base_height_m: float,
        up_b: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Ball position (3,) in the body frame with z = 0, or None before the first detection."""
        m = self.measurements(detections, base_height_m, up_b)
        if estimated_ball_vel_b is not None:
            m[8:10] = estimated_ball_vel_b[:2]
        if self.filter.initialized:
            self.filter.predict()
            gated = self.filter.gate(m)
            all_rejected = np.isfinite(m[:8]).any() and not np.isfinite(gated[:8]).any()
            self._rejected_streak = self._rejected_streak + 1 if all_rejected else 0
            if self._rejected_streak < self.reinit_after:
                self.filter.correct(gated)
                return np.array([self.filter.x[0], self.filter.x[1], 0.0])
            self._rejected_streak = 0  # the filter has lost the ball: start again from the boxes
        seen = [(d.confidence, k) for k, d in enumerate(detections) if d is not None]
        if not seen:  # only before the first detection: a lost filter had positions to reject
            return None
        _, best = max(seen)
        self.filter.initialize(m[2 * best : 2 * best + 2])
        return np.array([*self.filter.x[:2], 0.0])
