"""Constraint-guided semantic value estimation (paper §Constraint-Guided Semantic Value Estimation,
Appendix value_details): evidence fusion, observation confidence and the temporal update.

All maps are float32 (H, W) image-space arrays over the navigation image.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

F32 = NDArray[np.float32]
EPS = 1e-6


def fuse_evidence(a: F32, q_a: float, b: F32, q_b: float, beta_a: float, beta_b: float) -> F32:
    """Eq. semantic_evidence_fusion: ``E = (b_a q_a A + b_b q_b B) / (b_a q_a + b_b q_b + eps)``.

    With one source unavailable (q = 0) the other is used alone (up to eps).
    """
    wa, wb = beta_a * q_a, beta_b * q_b
    return ((wa * a + wb * b) / (wa + wb + EPS)).astype(np.float32)


def observation_confidence(
    depth_m: F32,
    valid: NDArray[np.bool_],
    geometric_confidence: F32,
    *,
    max_range_m: float,
    pose_reliability: float,
) -> F32:
    """Per-pixel observation confidence in [0, 1] (Appendix value_details): geometric validity and
    confidence, closeness to the optical axis (cosine falloff to the image border), observation
    distance (linear falloff to ``max_range_m``) and pose reliability."""
    h, w = depth_m.shape
    u = (np.arange(w, dtype=np.float32) + 0.5) / w * 2.0 - 1.0
    v = (np.arange(h, dtype=np.float32) + 0.5) / h * 2.0 - 1.0
    radial = np.sqrt(u[None, :] ** 2 + v[:, None] ** 2) / np.sqrt(2.0)
    axis = np.cos(0.5 * np.pi * radial) ** 0.5
    with np.errstate(invalid="ignore"):
        dist = np.clip(1.0 - np.nan_to_num(depth_m, nan=max_range_m) / max_range_m, 0.0, 1.0)
    q = np.clip(geometric_confidence, 0.0, 1.0) * axis * dist * float(np.clip(pose_reliability, 0.0, 1.0))
    return np.where(valid, q, 0.0).astype(np.float32)


@dataclass(frozen=True)
class ValueFrame:
    """The fused image-space value ``V_img`` and confidence ``Q_val`` of one frame."""

    value: F32
    confidence: F32


def temporal_update(
    current: ValueFrame,
    previous: ValueFrame | None,
    reprojection_valid: NDArray[np.bool_] | None,
    nav_mask: NDArray[np.bool_],
    eta: float,
) -> ValueFrame:
    """Eqs. image_value_temporal and image_conf_temporal.

    ``previous`` is the last frame's value already reprojected into the current view and
    ``reprojection_valid`` its validity ``M_rep`` (positive depth, inside the image, occlusion
    consistent). ``nav_mask`` is ``M_nav`` (traversable, not occluded by foreground obstacles).
    """
    q_cur, v_cur = current.confidence, current.value
    if previous is None or reprojection_valid is None:
        hist_q = np.zeros_like(q_cur)
        hist_v = np.zeros_like(v_cur)
    else:
        m = reprojection_valid.astype(np.float32)
        hist_q = eta * m * previous.confidence
        hist_v = previous.value
    num = q_cur * v_cur + hist_q * hist_v
    den = q_cur + hist_q + EPS
    nav = nav_mask.astype(np.float32)
    value = nav * num / den
    conf = nav * np.clip(q_cur + hist_q, 0.0, 1.0)
    return ValueFrame(value.astype(np.float32), conf.astype(np.float32))
