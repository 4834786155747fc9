"""Results of the perception backends: plain dataclasses of numpy arrays (never checkpointed).

Frames (graph/README.md §6): camera coordinates look along -z with y up and x right, so a pixel
``(u, v)`` at depth ``Z`` back-projects to ``((u - cx) Z / f, -(v - cy) Z / f, -Z)``. Depth is
distance along the optical axis; in the scale-free profiles it is in an unknown unit that the
metric-scale initialisation (eq. initial_scale_app) converts to metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class GeometryResult:
    """Dense geometry of one frame.

    - ``depth``: float32 (H, W), > 0 where ``valid``; metres if ``metric`` else an unknown unit.
    - ``confidence``: float32 (H, W) in [0, 1] (0 where invalid); compared with tau_geo.
    - ``points_cam``: float32 (H, W, 3) camera-frame points in the unit of ``depth``.
    - ``valid``: bool (H, W), finite positive depth.
    - ``T_cam_to_world``: float64 (4, 4) pose when the backend knows it (oracle, hybrid), else None.
    """

    depth: NDArray[np.float32]
    confidence: NDArray[np.float32]
    points_cam: NDArray[np.float32]
    valid: NDArray[np.bool_]
    metric: bool
    T_cam_to_world: NDArray[np.float64] | None = None

    def trace_summary(self) -> str:
        h, w = self.depth.shape
        return f"GeometryResult[{h}x{w}, valid={float(self.valid.mean()):.2f}, metric={self.metric}]"


@dataclass(frozen=True)
class DescriptorMap:
    """Dense L2-normalised descriptors on a stride grid.

    ``features`` float32 (Hg, Wg, D); grid cell (i, j) describes pixel row
    ``min(i*stride + stride//2, H-1)`` and column ``min(j*stride + stride//2, W-1)`` of an
    (H, W) image (``image_shape``).
    """

    features: NDArray[np.float32]
    stride: int
    image_shape: tuple[int, int]

    def at_pixels(self, uv: NDArray[np.floating]) -> NDArray[np.float32]:
        """Descriptors (N, D) at pixel coordinates ``uv`` (N, 2) = (column, row), nearest cell."""
        h, w = self.image_shape
        u = np.clip(np.asarray(uv[:, 0], dtype=np.float64), 0, w - 1)
        v = np.clip(np.asarray(uv[:, 1], dtype=np.float64), 0, h - 1)
        gh, gw = self.features.shape[:2]
        j = np.clip(np.round((u - self.stride // 2) / self.stride).astype(np.int64), 0, gw - 1)
        i = np.clip(np.round((v - self.stride // 2) / self.stride).astype(np.int64), 0, gh - 1)
        return self.features[i, j]

    def trace_summary(self) -> str:
        return f"DescriptorMap{list(self.features.shape)}/s{self.stride}"


@dataclass(frozen=True)
class Instance:
    """One detected instance: a boolean (H, W) mask, a score in [0, 1] and the phrase it answers."""

    mask: NDArray[np.bool_]
    score: float
    phrase: str
    label: str = ""
    box_xyxy: tuple[int, int, int, int] = (0, 0, 0, 0)


@dataclass(frozen=True)
class RelevanceMap:
    """Image-text relevance normalised to [0, 1] over valid pixels.

    ``reliability`` is the source weight q of eq. semantic_evidence_fusion: 0 when the map is not
    discriminative (value range below delta_x) or nothing is valid; then ``values`` is all zeros.
    """

    values: NDArray[np.float32]
    reliability: float
    raw_range: float

    def trace_summary(self) -> str:
        return f"RelevanceMap[{self.values.shape[0]}x{self.values.shape[1]}, q={self.reliability:.2f}]"


@dataclass(frozen=True)
class RegistrationResult:
    """Inter-frame registration of the mono pipeline.

    ``T_prev_to_cur`` maps previous-camera points to current-camera points (eq.
    sim3_correspondence) as a float64 (4, 4) Sim(3) matrix, or None on failure; ``ok`` is False
    when the pose was kept and fusion must be skipped (Appendix slam_details).
    """

    ok: bool
    T_prev_to_cur: NDArray[np.float64] | None
    n_candidates: int
    n_filtered: int
    n_inliers: int
    reason: str = ""
    extras: dict[str, float] = field(default_factory=dict)
