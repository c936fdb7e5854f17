"""The ball observer: detection boxes of the two fisheye cameras and the estimator's ball
velocity -> the ball position the policy expects (body frame, z = 0), through the paper's
Kalman filter.

Each camera's box gives two position measurements (viewing-angle and projection-
intersection models); a camera without a detection drops both. Optionally
(``border_margin_px``) a box that reaches the image border or the edge of the field of view
(a cut ball, whose box is too small and off-centre) is dropped too; measured in
``docs/perception.md``, it does not improve the filter with the geometric R, so it is off. The filter starts from the
viewing-angle position of the more confident box.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.kalman import BallKalmanFilter, KalmanCfg
from dexdribbler.perception.models import (
    box_covariance,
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


def relative_velocity_b(
    ball_vel_b: np.ndarray,
    base_lin_vel_b: np.ndarray | None,
    base_ang_vel_b: np.ndarray | None,
    ball_pos_xy_b: np.ndarray,
) -> np.ndarray:
    """Horizontal d/dt of the body-frame ball position: v_ball - v_base - omega x p (body frame,
    p at the ball's height taken as z = 0); the missing terms count as zero."""
    v = np.asarray(ball_vel_b, dtype=float)[:2].copy()
    if base_lin_vel_b is not None:
        v -= np.asarray(base_lin_vel_b, dtype=float)[:2]
    if base_ang_vel_b is not None:
        p = np.array([ball_pos_xy_b[0], ball_pos_xy_b[1], 0.0])
        v -= np.cross(np.asarray(base_ang_vel_b, dtype=float), p)[:2]
    return v


@dataclass
class BallObserver:
    """Fuses two cameras' detections and the estimated ball velocity (see module docstring)."""

    cameras: tuple[MountedCamera, MountedCamera]
    dt_s: float
    ball_radius_m: float = 0.09
    kalman: KalmanCfg = field(default_factory=KalmanCfg)
    reinit_after: int = 5
    """With a gate: re-initialise after this many steps in a row whose positions were all rejected."""
    border_margin_px: float | None = None
    """Drop a box within this many px of the image border or of the lens's field of view (a
    cut ball: ``FisheyeCamera.box_at_border``); None (default) keeps every box, as the paper does."""

    def __post_init__(self) -> None:
        self.filter = BallKalmanFilter(self.dt_s, self.kalman)
        self._rejected_streak = 0
        self.last_positions_b = np.full((4, 2), np.nan)
        """The four position measurements of the latest :meth:`step` (NaN where missing), as
        :meth:`measurements` gives them."""

    def measure(
        self,
        detections: tuple[Detection | None, Detection | None],
        base_height_m: float,
        up_b: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray | None]:
        """The 10-value measurement [angle1, angle2, center1, center2, (velocity)], NaN where
        missing, and this step's R (None with the paper's constant R). ``up_b``: the world's
        up direction in the body frame (None: a level body)."""
        cfg = self.kalman
        m = np.full(10, np.nan)
        noise = None if cfg.noise_model == "paper" else np.diag(np.asarray(cfg.measurement_noise, dtype=float))
        plane_z = self.ball_radius_m - base_height_m
        for k, (det, mount) in enumerate(zip(detections, self.cameras, strict=True)):
            if det is None or self.cut(det, mount):
                continue
            models = {
                2 * k: lambda box, c=mount: viewing_angle_position(box, c.camera, c.rot_bc, c.pos_bc,
                                                                   2 * self.ball_radius_m),
                4 + 2 * k: lambda box, c=mount: projection_intersection_position(box, c.camera, c.rot_bc,
                                                                                 c.pos_bc, plane_z, up_b),
            }  # fmt: skip
            for row, model in models.items():
                m[row : row + 2] = model(det.box)[:2]
                if noise is not None:
                    block = box_covariance(model, det.box, cfg.box_noise_px, cfg.position_noise_floor_m)
                    noise[row : row + 2, row : row + 2] = block
        return m, noise

    def cut(self, detection: Detection, mount: MountedCamera) -> bool:
        """Is this box dropped as a cut ball (see ``border_margin_px``)?"""
        return self.border_margin_px is not None and mount.camera.box_at_border(detection.box, self.border_margin_px)

    def measurements(
        self,
        detections: tuple[Detection | None, Detection | None],
        base_height_m: float,
        up_b: np.ndarray | None = None,
    ) -> np.ndarray:
        """The measurement vector of :meth:`measure` alone."""
        return self.measure(detections, base_height_m, up_b)[0]

    def step(
        self,
        detections: tuple[Detection | None, Detection | None],
        estimated_ball_vel_b: np.ndarray | None,
        base_height_m: float,
        up_b: np.ndarray | None = None,
        base_lin_vel_b: np.ndarray | None = None,
        base_ang_vel_b: np.ndarray | None = None,
    ) -> np.ndarray | None:
        """Ball position (3,) in the body frame with z = 0, or None before the first detection.

        The filter's state is the ball's position relative to the body and its rate of
        change. The estimator gives the ball's velocity in body axes; on a moving robot the
        rate of change of the relative position is v_rel = v_ball - v_base - omega x p (all in
        the body frame). With ``base_lin_vel_b`` (the estimator's) and ``base_ang_vel_b`` (the
        gyro's) given, the velocity rows measure v_rel; without them, v_ball as the paper
        writes, which is right only for a robot at rest.
        """
        m, noise = self.measure(detections, base_height_m, up_b)
        self.last_positions_b = m[:8].reshape(4, 2).copy()
        if noise is not None:  # a model with an unbounded error gives no usable position
            unusable = ~np.isfinite(np.diag(noise))
            m[unusable] = np.nan
            noise[unusable, :] = noise[:, unusable] = 0.0
        if estimated_ball_vel_b is not None:
            m[8:10] = relative_velocity_b(estimated_ball_vel_b, base_lin_vel_b, base_ang_vel_b, self.filter.x[:2])
        if self.filter.initialized:
            self.filter.predict()
            gated = self.filter.gate(m, noise)
            all_rejected = np.isfinite(m[:8]).any() and not np.isfinite(gated[:8]).any()
            self._rejected_streak = self._rejected_streak + 1 if all_rejected else 0
            if self._rejected_streak < self.reinit_after:
                self.filter.correct(gated, noise)
                return np.array([self.filter.x[0], self.filter.x[1], 0.0])
            self._rejected_streak = 0  # the filter has lost the ball: start again from the boxes
        seen = [(d.confidence, k) for k, d in enumerate(detections) if d is not None]
        seen = [(c, k) for c, k in seen if np.isfinite(m[2 * k : 2 * k + 2]).all()]  # not cut, usable
        if not seen:  # no usable box yet (a lost filter always had positions to reject)
            return None
        _, best = max(seen)
        self.filter.initialize(m[2 * best : 2 * best + 2])
        return np.array([*self.filter.x[:2], 0.0])
