"""The Kalman filter against the information-form update, with and without missing rows."""

from __future__ import annotations

import numpy as np
import pytest

from dexdribbler.perception.kalman import BallKalmanFilter, KalmanCfg, measurement_matrix


def _information_update(x: np.ndarray, P: np.ndarray, H: np.ndarray, R: np.ndarray, z: np.ndarray):
    """P+^-1 = P^-1 + H^T R^-1 H,  x+ = P+ (P^-1 x + H^T R^-1 z)."""
    info = np.linalg.inv(P) + H.T @ np.linalg.inv(R) @ H
    post = np.linalg.inv(info)
    return post @ (np.linalg.inv(P) @ x + H.T @ np.linalg.inv(R) @ z), post


@pytest.mark.parametrize("per_step_noise", [False, True])
@pytest.mark.parametrize("missing", [[], [0, 1], [2, 3, 4, 5, 6, 7], [8, 9], list(range(8))])
def test_update_equals_the_information_form(missing: list[int], per_step_noise: bool) -> None:
    rng = np.random.default_rng(len(missing))
    for _ in range(20):
        kf = BallKalmanFilter(dt_s=0.02)
        kf.initialize(rng.normal(size=2))
        kf.x = rng.normal(size=4)
        A = rng.normal(size=(4, 4))
        kf.P = A @ A.T + 0.1 * np.eye(4)
        kf.predict()
        x_prior, P_prior = kf.x.copy(), kf.P.copy()
        z = rng.normal(size=10)
        z[missing] = np.nan
        R = kf.R
        if per_step_noise:  # a geometric R: correlated 2 x 2 blocks, one per measurement
            R = np.zeros((10, 10))
            for start in range(0, 10, 2):
                B = rng.normal(size=(2, 2))
                R[start : start + 2, start : start + 2] = B @ B.T + 0.01 * np.eye(2)
        kf.update(z, R if per_step_noise else None)
        keep = np.isfinite(z)
        x_ref, P_ref = _information_update(x_prior, P_prior, measurement_matrix()[keep], R[np.ix_(keep, keep)], z[keep])
        np.testing.assert_allclose(kf.x, x_ref, atol=1e-9)
        np.testing.assert_allclose(kf.P, P_ref, atol=1e-9)


def test_no_measurement_is_prediction_only_and_paper_matrices() -> None:
    kf = BallKalmanFilter(dt_s=0.02)
    kf.initialize(np.array([1.0, 2.0]))
    np.testing.assert_array_equal(kf.x, [1.0, 2.0, 0.0, 0.0])
    np.testing.assert_array_equal(kf.P, 0.01 * np.eye(4))
    kf.x[2:] = [0.5, -0.5]
    x = kf.step(np.full(10, np.nan))
    np.testing.assert_allclose(x, [1.01, 1.99, 0.5, -0.5])
    F = np.array([[1, 0, 0.02, 0], [0, 1, 0, 0.02], [0, 0, 1, 0], [0, 0, 0, 1]])
    Q = np.diag([0.01, 0.01, 0.2, 0.2])
    np.testing.assert_allclose(kf.P, F @ (0.01 * np.eye(4)) @ F.T + Q, atol=1e-12)  # P = F P F^T + Q
    np.testing.assert_array_equal(np.diag(kf.Q), [0.01, 0.01, 0.2, 0.2])
    np.testing.assert_array_equal(np.diag(kf.R), [0.01] * 8 + [0.1, 0.1])
    H = measurement_matrix()
    assert H.shape == (10, 4) and H[8:, 2:].tolist() == [[1, 0], [0, 1]] and not H[:8, 2:].any()


def test_filter_beats_each_noisy_measurement_on_a_rolling_ball() -> None:
    rng = np.random.default_rng(0)
    kf = BallKalmanFilter(dt_s=0.02)
    p, v = np.array([0.5, 0.0]), np.array([0.8, 0.3])
    kf.initialize(p + rng.normal(scale=0.1, size=2))
    errors_filter, errors_single = [], []
    for _ in range(300):
        p = p + v * 0.02
        z = np.concatenate([p + rng.normal(scale=0.1, size=2) for _ in range(4)] + [v + rng.normal(scale=0.3, size=2)])
        z[rng.random(10) < 0.3] = np.nan  # dropped detections
        x = kf.step(z)
        errors_filter.append(np.linalg.norm(x[:2] - p))
        errors_single.append(np.linalg.norm(z[:2] - p) if np.isfinite(z[:2]).all() else np.nan)
    assert np.mean(errors_filter[50:]) < 0.6 * np.nanmean(errors_single[50:])


def test_errors() -> None:
    with pytest.raises(ValueError, match="dt_s must be > 0"):
        BallKalmanFilter(dt_s=0.0)
    with pytest.raises(RuntimeError, match="initialize"):
        BallKalmanFilter(dt_s=0.02).step(np.zeros(10))


def test_gate_rejects_an_outlier_block_and_keeps_the_rest() -> None:
    gated = BallKalmanFilter(0.02, KalmanCfg(gate_chi2=13.8))
    plain = BallKalmanFilter(0.02)
    for f in (gated, plain):
        f.initialize(np.array([1.0, 0.0]))
        f.predict()
    m = np.full(10, np.nan)
    m[0:2] = [1.01, 0.0]  # consistent viewing-angle measurement
    m[4:6] = [7.0, -2.0]  # a grazing-ray projection outlier
    kept = gated.gate(m)
    assert np.isfinite(kept[0:2]).all() and np.isnan(kept[4:6]).all()
    np.testing.assert_array_equal(plain.gate(m), m)  # no gate: the paper's filter uses every row
    gated.correct(kept)
    plain.update(m)
    assert abs(gated.x[0] - 1.0) < 0.05 < abs(plain.x[0] - 1.0)


def test_observer_reinitialises_after_a_run_of_rejected_positions() -> None:
    from dexdribbler.perception.observer import BallObserver, Detection, MountedCamera
    from dexdribbler.sim.robots.go1 import go1

    robot = go1()
    cams = (MountedCamera.from_robot(robot, "front_fisheye"), MountedCamera.from_robot(robot, "down_fisheye"))
    observer = BallObserver(cams, 0.02, kalman=KalmanCfg(gate_chi2=13.8), reinit_after=3)
    observer.filter.initialize(np.array([5.0, 5.0]))  # a filter that has lost the ball
    box = Detection(np.array([420.0, 330.0, 510.0, 420.0]), 0.9)  # a ball about a metre ahead
    estimates = [observer.step((box, None), None, 0.3) for _ in range(4)]
    assert np.linalg.norm(estimates[1][:2] - [5.0, 5.0]) < 0.5  # rejected: the filter coasts
    assert np.linalg.norm(estimates[-1][:2] - [5.0, 5.0]) > 3.0  # then starts again from the box
