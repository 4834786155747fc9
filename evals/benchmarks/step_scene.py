"""A synthetic room seen by the R2R-CE camera, for the ``step`` benchmark case.

The room (world frame, y up, metres): floor y = 0, ceiling y = 2.6, walls at x = -3, x = 3,
z = -6 and z = 2, a box (x in [-0.6, 0.6], z in [-3.2, -2.4], height 0.8) and a low partition
(x in [0.8, 3], z in [-1.05, -0.95], height 1.0). A 224x224 pinhole camera with a 90 degree HFOV
at height 1.25 m ray-casts depth exactly. Per-point confidence falls with range; the semantic
value is high on and near the box (the "target"), and the D-dimensional feature is a unit vector
that depends on the surface hit, so both semantic terms of the SLIC distance matter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

WIDTH_PX = 224
HEIGHT_PX = 224
HFOV_DEG = 90.0
CAMERA_HEIGHT_M = 1.25
FEATURE_DIM = 8

# axis-aligned boxes (x0, x1, y0, y1, z0, z1) an observer ray can hit from inside the room
_BOXES = (
    (-0.6, 0.6, 0.0, 0.8, -3.2, -2.4),
    (0.8, 3.0, 0.0, 1.0, -1.05, -0.95),
)
_ROOM = (-3.0, 3.0, 0.0, 2.6, -6.0, 2.0)


@dataclass(frozen=True)
class Frame:
    """One frame of world points with their confidence, value and feature."""

    points_world: NDArray[np.float32]
    confidence: NDArray[np.float32]
    values: NDArray[np.float32]
    features: NDArray[np.float32]


def _ray_dirs(yaw_rad: float) -> NDArray[np.float64]:
    f = 0.5 * WIDTH_PX / math.tan(math.radians(HFOV_DEG) / 2.0)
    u, v = np.meshgrid(
        np.arange(WIDTH_PX) - (WIDTH_PX - 1) / 2.0, np.arange(HEIGHT_PX) - (HEIGHT_PX - 1) / 2.0
    )
    d_cam = np.stack([u / f, -v / f, -np.ones_like(u)], axis=-1).reshape(-1, 3)
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    rot_y = np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])
    out: NDArray[np.float64] = d_cam @ rot_y.T
    return out


def _slab(
    origin: NDArray[np.float64], dirs: NDArray[np.float64], box: tuple[float, ...], inside: bool
) -> NDArray[np.float64]:
    lo = np.array([box[0], box[2], box[4]])
    hi = np.array([box[1], box[3], box[5]])
    with np.errstate(divide="ignore", invalid="ignore"):
        t0 = (lo - origin) / dirs
        t1 = (hi - origin) / dirs
    tmin = np.nanmax(np.minimum(t0, t1), axis=1)
    tmax = np.nanmin(np.maximum(t0, t1), axis=1)
    if inside:
        # leaving the room: the exit distance
        return np.where(tmax > 0, tmax, np.inf)
    hit = (tmax >= tmin) & (tmin > 1e-9)
    return np.where(hit, tmin, np.inf)


def render(agent_xz: tuple[float, float], yaw_rad: float) -> Frame:
    """World points of the 224x224 frame seen from ``agent_xz`` with Habitat yaw ``yaw_rad``."""
    origin = np.array([agent_xz[0], CAMERA_HEIGHT_M, agent_xz[1]])
    dirs = _ray_dirs(yaw_rad)
    t = _slab(origin, dirs, _ROOM, inside=True)
    surface = np.zeros(len(dirs), dtype=np.int64)
    for k, box in enumerate(_BOXES, start=1):
        tb = _slab(origin, dirs, box, inside=False)
        closer = tb < t
        t = np.where(closer, tb, t)
        surface = np.where(closer, k, surface)
    pts = origin + dirs * t[:, None]
    rng_m = np.linalg.norm(pts - origin, axis=1)
    conf = 1.0 / (1.0 + 0.1 * rng_m)
    box_dist = np.hypot(pts[:, 0], pts[:, 2] + 2.8)
    values = np.clip(1.0 - box_dist / 3.0, 0.05, 1.0)
    values[surface == 1] = 1.0
    # surface-dependent unit features with a smooth spatial component
    feats = np.zeros((len(pts), FEATURE_DIM))
    feats[np.arange(len(pts)), surface % FEATURE_DIM] = 1.0
    feats[:, -1] += 0.3 * np.sin(pts[:, 0]) + 0.3 * np.cos(pts[:, 2])
    feats /= np.linalg.norm(feats, axis=1, keepdims=True)
    return Frame(
        points_world=pts.astype(np.float32),
        confidence=conf.astype(np.float32),
        values=values.astype(np.float32),
        features=feats.astype(np.float32),
    )


def initial_scan(agent_xz: tuple[float, float], headings: int = 12) -> list[Frame]:
    """The frames of the initial in-place scan (headings evenly spaced over 360 degrees)."""
    return [render(agent_xz, 2.0 * math.pi * k / headings) for k in range(headings)]
