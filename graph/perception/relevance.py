"""Source normalisation and the range check delta_x (Appendix value_details)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from graph.perception.types import RelevanceMap


def normalise_relevance(
    raw: NDArray[np.floating], valid: NDArray[np.bool_] | None, delta_x: float
) -> RelevanceMap:
    """Min-max normalises ``raw`` (H, W) to [0, 1] over ``valid`` pixels (all finite ones if None).

    When the valid value range is below ``delta_x`` the map is not discriminative: its
    reliability q is 0 and its values are all zero (eq. semantic_evidence_fusion then ignores it).
    Invalid pixels are 0.
    """
    r = np.asarray(raw, dtype=np.float64)
    if r.ndim != 2:
        raise ValueError(f"relevance map must have shape (H, W), got {r.shape}")
    ok = np.isfinite(r)
    if valid is not None:
        if valid.shape != r.shape:
            raise ValueError(f"valid mask shape {valid.shape} differs from map shape {r.shape}")
        ok &= valid
    zeros = np.zeros(r.shape, dtype=np.float32)
    if not ok.any():
        return RelevanceMap(zeros, 0.0, 0.0)
    lo, hi = float(r[ok].min()), float(r[ok].max())
    span = hi - lo
    if span < delta_x or span <= 0.0:
        return RelevanceMap(zeros, 0.0, span)
    values = np.where(ok, (r - lo) / span, 0.0).astype(np.float32)
    return RelevanceMap(values, 1.0, span)
