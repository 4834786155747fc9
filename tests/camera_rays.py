"""The synthetic level camera the geometry tests share: 224 x 224 px, 90 deg HFOV, Habitat's camera
frame (-z forward, y up)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

H = W = 224
F = (W / 2) / np.tan(np.radians(45.0))  # focal length in px (hfov 90 deg)


def rays() -> NDArray[np.float64]:
    """Camera-frame ray directions with unit z-depth, one per pixel centre, shape (H, W, 3)."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float64) + 0.5
    return np.stack([(u - W / 2) / F, -(v - H / 2) / F, -np.ones_like(u)], axis=-1)
