"""The observer fuses both cameras' boxes into a ball track better than either model alone."""

from __future__ import annotations

import numpy as np
import pytest

from dexdribbler.perception.kalman import KalmanCfg
from dexdribbler.perception.observer import BallObserver, Detection, MountedCamera, relative_velocity_b
from dexdribbler.sim.robots import get_robot
from tests.perception.test_geometry import _ball_box


def _track(
    noise_model: str, ball: np.ndarray, vel: np.ndarray, steps: int = 150, box_noise_px: float = 3.0
) -> tuple[np.ndarray, np.ndarray]:
    """A ball rolling at ``vel`` seen by both cameras through noisy boxes with 30 % dropped
    frames: the filter's errors and each single model's (NaN where it had no box)."""
    robot = get_robot("go1")
    cams = (MountedCamera.from_robot(robot, "front_fisheye"), MountedCamera.from_robot(robot, "down_fisheye"))
    observer = BallObserver(cams, dt_s=0.02, kalman=KalmanCfg(noise_model=noise_model, box_noise_px=box_noise_px))
    rng = np.random.default_rng(0)
    height = 0.28
    err_filter, err_streams = [], []
    for _ in range(steps):
        ball = ball + vel * 0.02
        detections = []
        for mount in cams:
            center_cam = mount.rot_bc.T @ (ball - mount.pos_bc)
            if center_cam[2] < 0.05 or rng.random() < 0.3:  # behind the camera, or a dropped frame
                detections.append(None)
                continue
            box = _ball_box(mount.camera, center_cam, 0.09) + rng.normal(scale=box_noise_px, size=4)
            detections.append(Detection(box, confidence=float(rng.random())))
        estimate = observer.step((detections[0], detections[1]), vel + rng.normal(scale=0.1, size=3), height)
        if estimate is None:
            continue
        assert estimate[2] == 0.0
        err_filter.append(np.linalg.norm(estimate[:2] - ball[:2]))
        m = observer.measurements((detections[0], detections[1]), height).reshape(5, 2)[:4]
        err_streams.append(np.linalg.norm(m - ball[:2], axis=1))
    return np.array(err_filter), np.array(err_streams)


def _beats_every_model(filt: np.ndarray, streams: np.ndarray) -> list[bool]:
    """Per model: on the steps where it measured, is the filter closer on average?"""
    out = []
    for k in range(4):
        have = np.isfinite(streams[10:, k])
        out.append(bool(have.any()) and bool(filt[10:][have].mean() < streams[10:, k][have].mean()))
    return out


@pytest.mark.parametrize("noise_model", ["paper", "geometric"])
def test_observer_tracks_a_rolling_ball_from_noisy_boxes(noise_model: str) -> None:
    filt, streams = _track(noise_model, np.array([0.6, -0.2, 0.09 - 0.28]), np.array([-0.3, 0.4, 0.0]))
    assert len(filt) > 100
    assert filt[10:].mean() < 0.03
    assert all(_beats_every_model(filt, streams))


def test_geometric_noise_weights_each_model_by_its_geometry() -> None:
    """A ball 1.2-2 m away: its size-based distance is poor (3 px of box error is 10-15 cm),
    the front projection better. The paper's equal R averages them; the geometric R weights them
    (0.060 m against 0.048 m when written)."""
    ball, vel = np.array([1.2, 0.5, 0.09 - 0.28]), np.array([0.3, 0.2, 0.0])
    paper, streams = _track("paper", ball, vel)
    geometric, streams_g = _track("geometric", ball, vel)
    np.testing.assert_array_equal(streams, streams_g)  # the same boxes
    assert all(_beats_every_model(geometric, streams))
    assert geometric[10:].mean() < 0.85 * paper[10:].mean()


def test_unknown_camera_is_named() -> None:
    with pytest.raises(ValueError, match="has no camera 'rear'"):
        MountedCamera.from_robot(get_robot("go1"), "rear")


def test_the_relative_ball_velocity_subtracts_the_base_motion_and_its_turn() -> None:
    """d/dt of the body-frame ball position = v_ball - v_base - omega x p."""
    ball_b = np.array([1.0, 0.5])
    still = relative_velocity_b(np.zeros(3), np.zeros(3), np.zeros(3), ball_b)
    np.testing.assert_allclose(still, [0.0, 0.0])
    walking = relative_velocity_b(np.array([0.3, 0.0, 0.0]), np.array([1.0, 0.2, 0.0]), None, ball_b)
    np.testing.assert_allclose(walking, [-0.7, -0.2])
    turning = relative_velocity_b(np.zeros(3), None, np.array([0.0, 0.0, 2.0]), ball_b)
    np.testing.assert_allclose(turning, [2.0 * 0.5, -2.0 * 1.0])  # -(w x p) = (w p_y, -w p_x)
