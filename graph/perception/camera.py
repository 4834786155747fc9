"""Back-projection through rust_tools.PinholeCamera (cached per intrinsics)."""

from __future__ import annotations

import functools

import numpy as np
from numpy.typing import NDArray

import rust_tools


@functools.lru_cache(maxsize=16)
def pinhole(hfov_deg: float, width: int, height: int) -> rust_tools.PinholeCamera:
    """The R2R-CE style pinhole camera (square pixels, centred principal point)."""
    return rust_tools.PinholeCamera(hfov_deg, width, height)


def backproject(depth: NDArray[np.float32], valid: NDArray[np.bool_], hfov_deg: float) -> NDArray[np.float32]:
    """Camera-frame points float32 (H, W, 3) in the unit of ``depth``; zeros where not ``valid``."""
    h, w = depth.shape
    d = np.where(valid, depth, np.nan).astype(np.float32)
    pts, _ = pinhole(hfov_deg, w, h).backproject(d)
    return np.where(valid[..., None], np.nan_to_num(pts, nan=0.0), 0.0).astype(np.float32)
