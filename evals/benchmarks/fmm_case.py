"""Benchmark case ``fmm``: ``rust_tools.fmm_distance`` vs scikit-fmm on a 480x480 grid.

Identical inputs in one process: a 480x480 grid at 0.05 m with 60 random rectangular obstacles
(3-39 cells a side), one source cell in the middle. scikit-fmm gets the level set ``phi = 0`` at
the source and 1 elsewhere, masked where not traversable, ``dx = 0.05`` and its default order 2;
ours runs order 2 as well. Accuracy: the largest absolute difference in metres over the cells
both reach, and whether both reach the same cells.
"""

from __future__ import annotations

import numpy as np
import skfmm
from numpy.typing import NDArray

import rust_tools
from evals.benchmarks.timing import median_ms

GRID_CELLS = 480
RESOLUTION_M = 0.05


def fmm_scene(seed: int = 0) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(traversible, sources) bool (480, 480): random boxes, one source at the centre."""
    rng = np.random.default_rng(seed)
    n = GRID_CELLS
    trav = np.ones((n, n), dtype=bool)
    for _ in range(60):
        r, c = rng.integers(0, n, size=2)
        h, w = rng.integers(3, 40, size=2)
        trav[r : r + h, c : c + w] = False
    mid = n // 2
    trav[mid - 5 : mid + 6, mid - 5 : mid + 6] = True
    src = np.zeros_like(trav)
    src[mid, mid] = True
    return trav, src


def reference_fmm(trav: NDArray[np.bool_], src: NDArray[np.bool_]) -> NDArray[np.float64]:
    """scikit-fmm distance in metres, +inf where unreachable."""
    phi = np.ma.MaskedArray(np.where(src, 0.0, 1.0), mask=~trav)
    d = skfmm.distance(phi, dx=RESOLUTION_M)
    out: NDArray[np.float64] = np.ma.filled(np.ma.asarray(d).astype(np.float64), np.inf)
    out[~trav & ~src] = np.inf
    return out


def run_fmm_case(seed: int = 0, repeats: int = 7) -> dict[str, float]:
    """Keys ours_ms, ref_ms, ratio (ref / ours), max_abs_diff_m, same_reach (1.0 / 0.0)."""
    trav, src = fmm_scene(seed)
    ours_ms, ours = median_ms(lambda: rust_tools.fmm_distance(trav, src, RESOLUTION_M), repeats)
    ref_ms, ref = median_ms(lambda: reference_fmm(trav, src), repeats)
    both = np.isfinite(ours) & np.isfinite(ref)
    return {
        "ours_ms": ours_ms,
        "ref_ms": ref_ms,
        "ratio": ref_ms / ours_ms,
        "max_abs_diff_m": float(np.max(np.abs(ours[both].astype(np.float64) - ref[both]))),
        "same_reach": float(np.array_equal(np.isfinite(ours), np.isfinite(ref))),
    }
