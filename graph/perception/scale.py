"""Metric scale from the ground plane (paper eqs. ground_points_app, height_scale, initial_scale_app).

Ground candidates in a frame: pixels in the lower image rows (the camera is level, so the floor
is below the horizon; ``ground_rows_from`` of ``BackendsConfig``) whose confidence passes both
tau_geo and the confidence percentile. ``rust_tools.fit_ground_plane`` removes the non-ground
points (RANSAC) and fits a confidence-weighted plane; ``rust_tools.scale_from_ground`` turns an
accepted plane into ``s_t = h_cam / |b_t|``; ``s0`` is the median of at least
``min_valid_scale_frames`` valid estimates (``rust_tools.initial_scale``), None until then (after
a second full scan circle, of at least one: :attr:`MetricScale.s0`).

Not in the paper: a plane with many candidates well below it is not the floor (a table top, a
seat filling the lower rows; :func:`below_share`). The same per-frame estimate is, after s0, a
measurement of the pose chain's scale on every frame (``graph.perception.registration``).
"""

from __future__ import annotations

import numpy as np

import rust_tools
from graph.config import AgentConfig
from graph.perception.types import GeometryResult


def confidence_floor(confidence: np.ndarray, valid: np.ndarray, tau_geo: float, percentile: float) -> float:
    """max(tau_geo, the ``percentile``-th percentile of the valid confidences)."""
    vals = confidence[valid]
    if vals.size == 0:
        return float("inf")
    return max(tau_geo, float(np.percentile(vals, percentile)))


def below_share(points_cam: np.ndarray, inliers: np.ndarray) -> float:
    """Share of ``points_cam`` (camera frame, y up, level camera) more than 10 % farther below the
    camera than the median drop of the plane's ``inliers``: the floor is the lowest surface, so a
    plane with points well below it is a table top or a seat, not the floor."""
    drop = -points_cam[:, 1]
    if not inliers.any():
        return 1.0
    plane_drop = float(np.median(drop[inliers]))
    if not plane_drop > 0.0:
        return 1.0
    return float(np.mean(drop > 1.1 * plane_drop))


class MetricScale:
    """Collects per-frame ground-plane scale estimates and their median s0."""

    def __init__(self, config: AgentConfig) -> None:
        self.config = config
        self.estimates: list[float | None] = []
        self.reasons: list[str] = []

    def reset(self) -> None:
        self.estimates.clear()
        self.reasons.clear()

    def frame_scale(self, geo: GeometryResult, frame_index: int) -> tuple[float | None, str]:
        """``(s_t, reason)``: the scale estimate of one frame, or None and why it was rejected."""
        reg = self.config.registration
        h = geo.depth.shape[0]
        row0 = int(self.config.backends.ground_rows_from * h)
        floor = confidence_floor(geo.confidence, geo.valid, reg.tau_geo, reg.confidence_percentile)
        cand = geo.valid.copy()
        cand[:row0] = False
        cand &= geo.confidence >= floor
        n = int(cand.sum())
        if n < reg.min_ground_inliers:
            return None, f"only {n} confident ground candidates (< {reg.min_ground_inliers})"
        pts = geo.points_cam[cand].astype(np.float64)
        w = geo.confidence[cand].astype(np.float64)
        plane = rust_tools.fit_ground_plane(
            pts,
            w,
            min_inliers=reg.min_ground_inliers,
            max_normal_angle_deg=reg.ground_normal_max_deg,
            seed=frame_index,
        )
        if not plane.ok:
            return None, f"ground plane rejected: {plane.reason}"
        below = below_share(pts, np.asarray(plane.inliers, dtype=bool))
        if below > reg.ground_below_share_max:
            return None, f"{100 * below:.0f} % of the ground candidates lie below the plane: not the floor"
        s = rust_tools.scale_from_ground(
            plane, self.config.camera.height_m, scale_min=reg.scale_min, scale_max=reg.scale_max
        )
        if s is None:
            bad = self.config.camera.height_m / plane.offset
            return None, f"scale {bad:.3g} outside [{reg.scale_min}, {reg.scale_max}]"
        return float(s), "ok"

    def observe(self, geo: GeometryResult, frame_index: int) -> float | None:
        """Adds the estimate of one frame (None if invalid) and returns it."""
        s, why = self.frame_scale(geo, frame_index)
        self.estimates.append(s)
        self.reasons.append(why)
        return s

    @property
    def s0(self) -> float | None:
        """Median of the valid estimates once at least ``min_valid_scale_frames`` exist, or, once
        the scan has turned a second full circle (2 T_init frames, every heading seen twice), of
        however many there are: a cluttered start room (a kitchen) can show fewer floors than
        asked for, and the navigation's per-frame ground planes go on correcting the chain's
        scale, so one floor is a start where none ends the episode."""
        reg = self.config.registration
        need = reg.min_valid_scale_frames if len(self.estimates) < 2 * reg.init_headings else 1
        return rust_tools.initial_scale(list(self.estimates), min_frames=need)

    @property
    def num_valid(self) -> int:
        return sum(1 for s in self.estimates if s is not None)

    @property
    def needs_more_headings(self) -> bool:
        """True after the T_init scan while fewer than the required estimates are valid."""
        return self.num_valid < self.config.registration.min_valid_scale_frames
