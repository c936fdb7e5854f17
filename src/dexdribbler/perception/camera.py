"""Equidistant fisheye camera (paper Sec. "Fusion of Perception result": r = f theta).

Camera frame as OpenCV: x right, y down, z forward (optical axis). A point at angle theta
from the axis and azimuth alpha lands at radius r = f theta from the principal point:
u = c_x + f theta cos(alpha), v = c_y + f theta sin(alpha). The released values: f = 270 px,
928 x 800 images, a 210 deg field of view (theta up to 105 deg).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FisheyeCamera:
    """Intrinsics of an equidistant fisheye camera.

    Attributes:
        focal_px: f in r = f theta (px per rad).
        width_px: image width.
        height_px: image height.
        fov_deg: full field of view (points beyond half of it are not imaged).
        cx_px: principal point x (default: image centre).
        cy_px: principal point y (default: image centre).
    """

    focal_px: float = 270.0
    width_px: int = 928
    height_px: int = 800
    fov_deg: float = 210.0
    cx_px: float | None = None
    cy_px: float | None = None

    @property
    def principal_point(self) -> tuple[float, float]:
        cx = self.width_px / 2 if self.cx_px is None else self.cx_px
        cy = self.height_px / 2 if self.cy_px is None else self.cy_px
        return cx, cy

    @property
    def max_theta_rad(self) -> float:
        return math.radians(self.fov_deg) / 2

    def project(self, points_cam: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(..., 3) camera-frame points -> (..., 2) pixels and a (...) visibility mask."""
        p = np.asarray(points_cam, dtype=float)
        rho = np.hypot(p[..., 0], p[..., 1])
        theta = np.arctan2(rho, p[..., 2])
        scale = np.where(
            rho > 1e-12, self.focal_px * theta / np.maximum(rho, 1e-12), self.focal_px / np.maximum(p[..., 2], 1e-12)
        )
        cx, cy = self.principal_point
        pixels = np.stack([cx + scale * p[..., 0], cy + scale * p[..., 1]], axis=-1)
        inside = (pixels[..., 0] >= 0) & (pixels[..., 0] < self.width_px) & (pixels[..., 1] >= 0)
        inside &= pixels[..., 1] < self.height_px
        visible = (theta <= self.max_theta_rad) & inside
        return pixels, visible

    def unproject(self, pixels: np.ndarray) -> np.ndarray:
        """(..., 2) pixels -> (..., 3) unit rays in the camera frame."""
        px = np.asarray(pixels, dtype=float)
        cx, cy = self.principal_point
        du, dv = px[..., 0] - cx, px[..., 1] - cy
        r = np.hypot(du, dv)
        theta = r / self.focal_px
        alpha = np.arctan2(dv, du)
        s = np.sin(theta)
        return np.stack([s * np.cos(alpha), s * np.sin(alpha), np.cos(theta)], axis=-1)

    def angle_of(self, pixel_distance: np.ndarray) -> np.ndarray:
        """theta = r / f: the angle a radial pixel distance spans."""
        return np.asarray(pixel_distance, dtype=float) / self.focal_px

    def box_at_border(self, box: np.ndarray, margin_px: float = 2.0) -> bool:
        """Does a box (x_min, y_min, x_max, y_max) reach the image's border or the edge of the
        lens's field of view (within ``margin_px``)? Such a ball is cut: its box gives neither
        its size nor its centre (both measurement models would be wrong). For the lens edge
        the ball is taken as the ellipse inscribed in its box: its farthest point from the
        principal point, along the ray through the box centre, is tested against the circle
        r = f theta_max."""
        x0, y0, x1, y1 = (float(v) for v in box)
        if x0 < margin_px or y0 < margin_px or x1 > self.width_px - margin_px or y1 > self.height_px - margin_px:
            return True
        cx, cy = self.principal_point
        mx, my = (x0 + x1) / 2 - cx, (y0 + y1) / 2 - cy
        half_w, half_h = max((x1 - x0) / 2, 1e-9), max((y1 - y0) / 2, 1e-9)
        radius = math.hypot(mx, my)
        if radius < 1e-9:
            reach = max(half_w, half_h)
        else:
            ux, uy = mx / radius, my / radius
            reach = 1.0 / math.sqrt((ux / half_w) ** 2 + (uy / half_h) ** 2)
        return bool(radius + reach > self.focal_px * self.max_theta_rad - margin_px)
