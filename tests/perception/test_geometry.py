"""Fisheye camera against OpenCV, the two measurement models on synthetic balls."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from dexdribbler.perception.camera import FisheyeCamera
from dexdribbler.perception.models import (
    box_center_and_size,
    box_covariance,
    camera_rotation_from_mujoco_xyaxes,
    projection_intersection_position,
    viewing_angle_position,
)
from dexdribbler.sim.robots import get_robot


def test_projection_matches_opencv_fisheye_without_distortion() -> None:
    cam = FisheyeCamera()
    rng = np.random.default_rng(0)
    points = rng.normal(size=(200, 3))
    points[:, 2] = np.abs(points[:, 2]) + 0.2  # in front (OpenCV's model covers theta < 90 deg)
    ours, _ = cam.project(points)
    K = np.array([[cam.focal_px, 0, cam.width_px / 2], [0, cam.focal_px, cam.height_px / 2], [0, 0, 1.0]])
    theirs, _ = cv2.fisheye.projectPoints(points[None].astype(np.float64), np.zeros(3), np.zeros(3), K, np.zeros(4))
    np.testing.assert_allclose(ours, theirs[0], atol=1e-6)


def test_unproject_inverts_project_beyond_90_degrees() -> None:
    cam = FisheyeCamera()
    theta = np.radians(np.array([0.0, 30.0, 89.0, 100.0]))
    alpha = np.radians(np.array([0.0, 45.0, 170.0, -60.0]))
    rays = np.stack([np.sin(theta) * np.cos(alpha), np.sin(theta) * np.sin(alpha), np.cos(theta)], axis=1)
    pixels, visible = cam.project(rays * 2.0)
    np.testing.assert_allclose(cam.unproject(pixels), rays, atol=1e-9)
    radius = np.hypot(pixels[:, 0] - 464, pixels[:, 1] - 400)
    np.testing.assert_allclose(radius, 270.0 * theta, atol=1e-9)  # r = f theta
    assert visible[:3].all()


def _ball_box(cam: FisheyeCamera, center_cam: np.ndarray, radius: float) -> np.ndarray:
    """The pixel box of a sphere's outline (sampled silhouette)."""
    direction = center_cam / np.linalg.norm(center_cam)
    half_angle = np.arcsin(radius / np.linalg.norm(center_cam))
    a = np.cross(direction, [0.0, 1.0, 0.0] if abs(direction[1]) < 0.9 else [1.0, 0.0, 0.0])
    a /= np.linalg.norm(a)
    b = np.cross(direction, a)
    phis = np.linspace(0, 2 * np.pi, 720)
    rim = np.cos(half_angle) * direction[None] + np.sin(half_angle) * (
        np.cos(phis)[:, None] * a + np.sin(phis)[:, None] * b
    )
    pixels, _ = cam.project(rim)
    return np.array([pixels[:, 0].min(), pixels[:, 1].min(), pixels[:, 0].max(), pixels[:, 1].max()])


def test_both_models_recover_a_ball_in_front_of_the_go1_camera() -> None:
    cam = FisheyeCamera()
    spec = next(c for c in get_robot("go1").cameras if c.name == "front_fisheye")
    rot_bc = camera_rotation_from_mujoco_xyaxes(spec.xyaxes)
    np.testing.assert_allclose(rot_bc[:, 2], [1, 0, 0])  # optical axis forward
    pos_bc = np.array(spec.pos_m)
    base_height = 0.28
    for ball_b in (np.array([0.8, 0.1, 0.09 - base_height]), np.array([0.5, -0.3, 0.09 - base_height])):
        ball_cam = rot_bc.T @ (ball_b - pos_bc)
        box = _ball_box(cam, ball_cam, 0.09)
        angle = viewing_angle_position(box, cam, rot_bc, pos_bc)
        center = projection_intersection_position(box, cam, rot_bc, pos_bc, 0.09 - base_height)
        # the box centre is not exactly the ball centre's image in a fisheye: a few cm
        assert np.linalg.norm(angle - ball_b) < 0.06
        assert np.linalg.norm(center - ball_b) < 0.06


def test_box_center_and_size_fix_the_paper_typos() -> None:
    center, size = box_center_and_size(np.array([10.0, 20.0, 30.0, 60.0]))
    np.testing.assert_allclose(center, [20.0, 40.0])  # (x_min + x_max) / 2, (y_min + y_max) / 2
    assert size == pytest.approx(np.sqrt(20 * 40))  # geometric mean of width and height


def test_projection_plane_follows_gravity_on_a_pitched_body() -> None:
    robot = get_robot("go1")
    spec = next(c for c in robot.cameras if c.name == "front_fisheye")
    cam, rot_bc, pos_bc = FisheyeCamera(), camera_rotation_from_mujoco_xyaxes(spec.xyaxes), np.array(spec.pos_m)
    pitch, height, radius = np.radians(12.0), 0.24, 0.09  # body 0.24 m up, nose 12 deg down
    rot_wb = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    ball_w = np.array([0.95, -0.07, radius - height])  # world axes, relative to the body origin
    ball_b = rot_wb.T @ ball_w
    pixel, visible = cam.project(rot_bc.T @ (ball_b - pos_bc))
    assert visible
    box = np.array([pixel[0] - 10, pixel[1] - 10, pixel[0] + 10, pixel[1] + 10])  # centred on the true centre
    up_b = rot_wb.T @ np.array([0.0, 0.0, 1.0])
    with_gravity = projection_intersection_position(box, cam, rot_bc, pos_bc, radius - height, up_b)
    level_body = projection_intersection_position(box, cam, rot_bc, pos_bc, radius - height)
    np.testing.assert_allclose(with_gravity, ball_b, atol=1e-3)
    assert not np.all(np.abs(level_body - ball_b) < 0.5)  # the paper's level-body plane: off by metres or NaN


def test_box_covariance_of_a_linear_model_and_of_the_viewing_angle_model() -> None:
    a = np.array([[1.0, 0.0, 2.0, 0.0], [0.0, -1.0, 0.0, 0.5], [1.0, 1.0, 1.0, 1.0]])
    cov = box_covariance(lambda box: a @ box, np.array([1.0, 2.0, 3.0, 4.0]), 2.0, 0.1)
    np.testing.assert_allclose(cov, 4.0 * a[:2] @ a[:2].T + 0.01 * np.eye(2), atol=1e-9)
    robot = get_robot("go1")
    spec = next(c for c in robot.cameras if c.name == "front_fisheye")
    rot, pos, cam = camera_rotation_from_mujoco_xyaxes(spec.xyaxes), np.asarray(spec.pos_m), FisheyeCamera()
    variances = []
    for distance in (0.5, 1.0, 2.0):  # the ball straight ahead of the body, on the ground
        ball_b = np.array([distance, 0.0, 0.09 - 0.28])
        box = _ball_box(cam, rot.T @ (ball_b - pos), 0.09)
        model = lambda b: viewing_angle_position(b, cam, rot, pos)  # noqa: E731
        variances.append(np.trace(box_covariance(model, box, 2.0, 0.0)))
    # the size-based distance error grows about with D^2 (its variance with D^4)
    assert variances[0] < variances[1] < variances[2] and variances[2] > 20 * variances[1] / 4
    assert np.isinf(box_covariance(lambda b: np.full(3, np.nan), np.zeros(4), 2.0, 0.0)).all()


def test_a_box_at_the_image_border_or_the_lens_edge_is_cut() -> None:
    cam = FisheyeCamera()
    assert not cam.box_at_border(np.array([400.0, 350.0, 460.0, 410.0]))  # in the middle
    assert cam.box_at_border(np.array([400.0, 0.5, 460.0, 40.0]))  # the top image edge
    assert cam.box_at_border(np.array([880.0, 380.0, 927.0, 420.0]))  # the right image edge
    # beyond the 105 degree circle (radius f * 1.833 = 495 px) along the diagonal
    cx, cy = cam.principal_point
    r = cam.focal_px * cam.max_theta_rad / np.sqrt(2)
    assert cam.box_at_border(np.array([cx + r - 15, cy + r - 15, cx + r + 5, cy + r + 5]))  # reaches the circle
    # a whole 30 px ball whose box corner, not the ball, lies beyond the circle: not cut
    d = (cam.focal_px * cam.max_theta_rad - 15.0 - 4.0) / np.sqrt(2)  # ball centre 19 px inside the edge
    assert not cam.box_at_border(np.array([cx + d - 15, cy + d - 15, cx + d + 15, cy + d + 15]))
    assert np.hypot(d + 15, d + 15) > cam.focal_px * cam.max_theta_rad  # (its corner is outside)
