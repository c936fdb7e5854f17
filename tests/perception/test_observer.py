"""The observer fuses both cameras' boxes into a ball track better than either model alone."""

from __future__ import annotations

import numpy as np
import pytest

from dexdribbler.perception.observer import BallObserver, Detection, MountedCamera
from dexdribbler.sim.robots import get_robot
from tests.perception.test_geometry import _ball_box


def test_observer_tracks_a_rolling_ball_from_noisy_boxes() -> None:
    robot = get_robot("go1")
    cams = (MountedCamera.from_robot(robot, "front_fisheye"), MountedCamera.from_robot(robot, "down_fisheye"))
    observer = BallObserver(cams, dt_s=0.02)
    rng = np.random.default_rng(0)
    height = 0.28
    ball = np.array([0.6, -0.2, 0.09 - height])
    vel = np.array([-0.3, 0.4, 0.0])
    err_filter, err_streams = [], []
    for _ in range(150):
        ball = ball + vel * 0.02
        detections = []
        for mount in cams:
            center_cam = mount.rot_bc.T @ (ball - mount.pos_bc)
            if center_cam[2] < 0.05 or rng.random() < 0.3:  # behind the camera, or a dropped frame
                detections.append(None)
                continue
            box = _ball_box(mount.camera, center_cam, 0.09) + rng.normal(scale=3.0, size=4)  # 3 px box noise
            detections.append(Detection(box, confidence=float(rng.random())))
        estimate = observer.step((detections[0], detections[1]), vel + rng.normal(scale=0.1, size=3), height)
        if estimate is None:
            continue
        assert estimate[2] == 0.0
        err_filter.append(np.linalg.norm(estimate[:2] - ball[:2]))
        m = observer.measurements((detections[0], detections[1]), height).reshape(5, 2)[:4]
        err_streams.append(np.linalg.norm(m - ball[:2], axis=1))  # NaN where that model had no box
    filt, streams = np.array(err_filter), np.array(err_streams)
    assert len(filt) > 100
    assert filt[10:].mean() < 0.03
    # on the steps where a single model measured, the filter is closer than that model
    for k in range(4):
        have = np.isfinite(streams[10:, k])
        assert filt[10:][have].mean() < streams[10:, k][have].mean(), k


def test_unknown_camera_is_named() -> None:
    with pytest.raises(ValueError, match="has no camera 'rear'"):
        MountedCamera.from_robot(get_robot("go1"), "rear")
