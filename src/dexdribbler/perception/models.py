"""The two geometric measurement models (paper Sec. "Fusion of Perception result").

The paper's formulas carry typos (y_min - y_min for the box height, (x_max - x_min) / 2 for
the box centre); implemented here is the intended geometry:

- Viewing-angle model: the ball's pixel diameter is the geometric mean sqrt(w h) of the box
  sides; its angular diameter dtheta follows from it, its distance from the camera centre is
  D = D_ball / (2 sin(dtheta / 2)), and the ball centre lies at D along the ray through the
  box centre. In an equidistant fisheye a small angle maps to f px radially but to
  f theta / sin(theta) px tangentially, so the geometric-mean size is
  f dtheta sqrt(theta / sin theta); dividing that factor out (the paper's dtheta = sqrt(w h) / f
  omits it) removes the distance bias near the image edge.
- Projection-intersection model: the ray through the box centre, intersected with the
  horizontal plane at ball-centre height (the ball rolls on the ground; the body's swing is
  ignored).

Boxes are (x_min, y_min, x_max, y_max) in px; positions come out in the body frame, given
the camera's pose in the body frame (rotation R_bc with columns = camera axes in the body
frame, and position t_bc).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from dexdribbler.perception.camera import FisheyeCamera


def box_center_and_size(box: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centre ((x_min + x_max) / 2, (y_min + y_max) / 2) and geometric-mean size sqrt(w h)."""
    b = np.asarray(box, dtype=float)
    center = np.stack([(b[..., 0] + b[..., 2]) / 2, (b[..., 1] + b[..., 3]) / 2], axis=-1)
    size = np.sqrt(np.clip(b[..., 2] - b[..., 0], 0, None) * np.clip(b[..., 3] - b[..., 1], 0, None))
    return center, size


def viewing_angle_position(
    box: np.ndarray, camera: FisheyeCamera, rot_bc: np.ndarray, pos_bc: np.ndarray, ball_diameter_m: float = 0.18
) -> np.ndarray:
    """Ball centre (..., 3) in the body frame from the box size (viewing-angle model)."""
    center, size = box_center_and_size(box)
    theta = camera.angle_of(np.hypot(*(center - np.asarray(camera.principal_point)).T))
    stretch = np.sqrt(np.where(theta > 1e-6, theta / np.sin(np.clip(theta, 1e-6, np.pi - 1e-6)), 1.0))
    dtheta = camera.angle_of(size) / stretch
    distance = ball_diameter_m / (2.0 * np.sin(np.clip(dtheta, 1e-6, None) / 2.0))
    ray_cam = camera.unproject(center)
    return pos_bc + (ray_cam * distance[..., None]) @ rot_bc.T


def projection_intersection_position(
    box: np.ndarray,
    camera: FisheyeCamera,
    rot_bc: np.ndarray,
    pos_bc: np.ndarray,
    ball_center_z_b: float,
    up_b: np.ndarray | None = None,
) -> np.ndarray:
    """Ball centre (..., 3) in the body frame: the box-centre ray meets the plane of ball
    centres, ``up_b . p = ball_center_z_b`` (ball radius minus the body height above the
    ground, measured along the world's vertical).

    ``up_b`` is the world's up direction in the body frame (minus the IMU's projected
    gravity); None assumes a level body, as the paper's formula does. A pitched body makes
    the level-body plane wrong by metres for a ball a metre ahead (the ray meets it almost
    parallel), so the observer passes the measured ``up_b``. NaN where the ray does not reach
    the plane."""
    center, _ = box_center_and_size(box)
    up = np.array([0.0, 0.0, 1.0]) if up_b is None else np.asarray(up_b, dtype=float) / np.linalg.norm(up_b)
    ray_b = camera.unproject(center) @ rot_bc.T
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (ball_center_z_b - pos_bc @ up) / (ray_b @ up)
    t = np.where(t > 0, t, np.nan)
    return pos_bc + ray_b * t[..., None]


def box_covariance(
    model: Callable[[np.ndarray], np.ndarray],
    box: np.ndarray,
    box_noise_px: float,
    floor_m: float,
    step_px: float = 0.5,
) -> np.ndarray:
    """2 x 2 covariance of a model's horizontal position, Sigma = J J^T sigma_px^2 + floor^2 I.

    ``model`` maps a box (x_min, y_min, x_max, y_max) to a body-frame position (3,); J (2 x 4)
    is its central finite-difference Jacobian (``step_px``) with respect to the four corners,
    each with an independent error of ``box_noise_px``. A position the model cannot give
    (NaN, e.g. a ray that misses the plane) or an unbounded one gets an infinite variance.
    """
    b = np.asarray(box, dtype=float)
    jacobian = np.empty((2, 4))
    for k in range(4):
        delta = np.zeros(4)
        delta[k] = step_px
        jacobian[:, k] = (model(b + delta)[:2] - model(b - delta)[:2]) / (2.0 * step_px)
    if not np.isfinite(jacobian).all():
        return np.full((2, 2), np.inf)
    return box_noise_px**2 * jacobian @ jacobian.T + floor_m**2 * np.eye(2)


def camera_rotation_from_mujoco_xyaxes(xyaxes: tuple[float, ...]) -> np.ndarray:
    """R_bc (columns: OpenCV camera axes x right, y down, z forward, in the body frame) from
    a MuJoCo camera's ``xyaxes`` (MuJoCo cameras: x right, y up, looking along -z)."""
    x = np.asarray(xyaxes[:3], dtype=float)
    y_up = np.asarray(xyaxes[3:], dtype=float)
    x /= np.linalg.norm(x)
    y_up = y_up - x * (x @ y_up)
    y_up /= np.linalg.norm(y_up)
    z_back = np.cross(x, y_up)
    return np.stack([x, -y_up, -z_back], axis=1)
