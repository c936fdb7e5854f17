"""The paper's neural-aided Kalman filter (Sec. "Kalman filter combining three models").

State x = [p, v] (ball position and velocity in the plane, 4 values); constant-velocity model
x_t = F x_{t-1} + w, F = [[I, dt I], [0, I]], w ~ N(0, Q), Q = diag(0.01, 0.01, 0.2, 0.2).
Measurements m = [p_angle_cam1, p_angle_cam2, p_center_cam1, p_center_cam2, v_phi]
(10 values: four position measurements, two cameras x two models, and the estimator's ball
velocity), m = H x + noise, R = diag(0.01 x 8, 0.1, 0.1). P0 = 0.01 I, v0 = 0, p0 from the
viewing-angle model of the more confident box. Missing detections (NaN) drop their rows of
H, R and m; with every row missing the update is the prediction alone.

Besides the paper's constant R, ``noise_model="geometric"`` gives each position measurement
the covariance that a box-corner error of ``box_noise_px`` (the detector's, measured by
``perception score``) produces through its geometric model (``models.box_covariance``): a
far ball's size-based distance and a grazing projection ray then count for little, a near
ball's for much. The paper's R weights all four positions equally.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

MEASUREMENTS = ("angle_cam1", "angle_cam2", "center_cam1", "center_cam2", "velocity")
NOISE_MODELS = ("paper", "geometric")


def measurement_matrix() -> np.ndarray:
    """H (10 x 4): four position blocks [I 0] and one velocity block [0 I]."""
    eye, zero = np.eye(2), np.zeros((2, 2))
    return np.vstack([np.hstack([eye, zero])] * 4 + [np.hstack([zero, eye])])


@dataclass
class KalmanCfg:
    """Noise settings (paper values).

    Attributes:
        process_noise: diagonal of Q (p_x, p_y, v_x, v_y).
        measurement_noise: diagonal of R (8 position values, 2 velocity values).
        initial_covariance: P0 = this x I.
    """

    process_noise: tuple[float, ...] = (0.01, 0.01, 0.2, 0.2)
    measurement_noise: tuple[float, ...] = (0.01,) * 8 + (0.1, 0.1)
    initial_covariance: float = 0.01
    gate_chi2: float | None = None
    """Reject a 2-value measurement block whose normalised innovation y^T S^-1 y exceeds this
    (13.8 = chi^2(2) at 99.9 %). None: every available row is used (the paper's filter)."""
    noise_model: str = "paper"
    """``paper``: R as above for every step; ``geometric``: each position's 2 x 2 block from its
    box through its model (module docstring); the velocity rows keep the paper's values."""
    box_noise_px: float = 2.0
    """Geometric noise: standard deviation of each box corner (px of the full-size image)."""
    position_noise_floor_m: float = 0.03
    """Geometric noise: standard deviation added to every position (model error, m)."""

    def __post_init__(self) -> None:
        if self.noise_model not in NOISE_MODELS:
            raise ValueError(f"noise_model must be one of {NOISE_MODELS}, got {self.noise_model!r}")
        if len(self.measurement_noise) != 10 or len(self.process_noise) != 4:
            raise ValueError(
                f"measurement_noise needs 10 values and process_noise 4, got {len(self.measurement_noise)} "
                f"and {len(self.process_noise)}"
            )
        if min(self.process_noise) <= 0 or min(self.measurement_noise) <= 0:
            raise ValueError(
                f"process_noise and measurement_noise must be > 0, got {self.process_noise} and "
                f"{self.measurement_noise}"
            )
        if self.box_noise_px <= 0 or self.position_noise_floor_m < 0:
            raise ValueError(
                f"box_noise_px must be > 0 and position_noise_floor_m >= 0, got {self.box_noise_px} "
                f"and {self.position_noise_floor_m}"
            )


@dataclass
class BallKalmanFilter:
    """One filter: ``initialize``, then ``step(measurement)`` every control period."""

    dt_s: float
    cfg: KalmanCfg = field(default_factory=KalmanCfg)

    def __post_init__(self) -> None:
        if self.dt_s <= 0:
            raise ValueError(f"dt_s must be > 0, got {self.dt_s}")
        self.F = np.block([[np.eye(2), self.dt_s * np.eye(2)], [np.zeros((2, 2)), np.eye(2)]])
        self.Q = np.diag(self.cfg.process_noise)
        self.H = measurement_matrix()
        self.R = np.diag(self.cfg.measurement_noise)
        self.x = np.zeros(4)
        self.P = self.cfg.initial_covariance * np.eye(4)
        self.initialized = False

    def initialize(self, position_xy: np.ndarray) -> None:
        """x0 = [p0, 0], P0 = 0.01 I."""
        self.x = np.array([position_xy[0], position_xy[1], 0.0, 0.0])
        self.P = self.cfg.initial_covariance * np.eye(4)
        self.initialized = True

    def predict(self) -> None:
        self.x = self.F @ self.x
        self.P = self.F @ self.P @ self.F.T + self.Q

    def gate(self, measurement: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """The measurement with the blocks that fail the chi^2 gate set to NaN (no gate: as is).
        ``noise``: this step's R (10 x 10; None: the constant R)."""
        m = np.asarray(measurement, dtype=float).copy()
        if self.cfg.gate_chi2 is None:
            return m
        R_all = self.R if noise is None else noise
        for start in range(0, len(m), 2):
            block = slice(start, start + 2)
            if not np.isfinite(m[block]).all():
                continue
            H = self.H[block]
            S = H @ self.P @ H.T + R_all[block, block]
            y = m[block] - H @ self.x
            if float(y @ np.linalg.solve(S, y)) > self.cfg.gate_chi2:
                m[block] = np.nan
        return m

    def update(self, measurement: np.ndarray, noise: np.ndarray | None = None) -> None:
        """Standard update with the available (finite) rows of the 10-value measurement
        (after the optional chi^2 gate)."""
        self.correct(self.gate(measurement, noise), noise)

    def correct(self, measurement: np.ndarray, noise: np.ndarray | None = None) -> None:
        """The update step with every finite row (no gate); ``noise`` as in :meth:`gate`."""
        m = np.asarray(measurement, dtype=float)
        rows = np.isfinite(m)
        if not rows.any():
            return
        R_all = self.R if noise is None else noise
        H, R, z = self.H[rows], R_all[np.ix_(rows, rows)], m[rows]
        S = H @ self.P @ H.T + R
        K = np.linalg.solve(S, H @ self.P).T  # P H^T S^-1 (S symmetric)
        self.x = self.x + K @ (z - H @ self.x)
        self.P = (np.eye(4) - K @ H) @ self.P

    def step(self, measurement: np.ndarray, noise: np.ndarray | None = None) -> np.ndarray:
        """Predict, then update; returns the state [p, v]."""
        if not self.initialized:
            raise RuntimeError("initialize the filter with a first position before stepping it")
        self.predict()
        self.update(measurement, noise)
        return self.x.copy()
