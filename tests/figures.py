"""Checks that a written figure is a real image, not just a non-empty file."""

from __future__ import annotations

from pathlib import Path

import imageio.v3 as iio
import numpy as np


def assert_figure(path: Path, min_width: int = 200, min_height: int = 150) -> np.ndarray:
    """Decode the PNG at ``path`` and check its size and that it is not blank; returns it."""
    image = iio.imread(path)
    assert image.ndim == 3 and image.shape[2] in (3, 4), f"{path}: not a colour image, shape {image.shape}"
    assert image.shape[1] >= min_width and image.shape[0] >= min_height, f"{path}: {image.shape[:2]} too small"
    assert image[..., :3].std() > 5.0, f"{path}: a blank image"
    return image
