"""Reference mapping-and-planning step in plain numpy / scipy / scikit-fmm / scikit-image.

The same step as ``GlobalMap.integrate`` + ``local_window`` + ``plan_step``, written the way one
would without ``rust_tools``: a dense world-aligned grid (fixed extent, same cell convention
``row = round(z / r)``, ``col = round(x / r)``) updated with ``np.bincount``; the window a slice;
the safe region from ``scipy.ndimage.distance_transform_edt`` and ``scipy.ndimage.label``; SLIC from
``skimage.segmentation.slic`` on the value and feature channels inside the region, then
8-connected components per segment; the same waypoint rules; the field from ``skfmm.distance``
(which has no early exit); the same descent and controller. Used only as the benchmark's
reference: it is never imported by ``graph``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import skfmm
from numpy.typing import NDArray
from scipy import ndimage
from skimage.segmentation import slic

from graph.angles import wrap_angle_rad
from graph.config import MappingConfig


@dataclass
class DenseMap:
    """Dense layers of a square world region of ``extent_cells`` cells centred on the origin."""

    cfg: MappingConfig
    feature_dim: int
    extent_cells: int = 1024
    trav: NDArray[np.float32] = field(init=False)
    occ: NDArray[np.float32] = field(init=False)
    count: NDArray[np.uint32] = field(init=False)
    value: NDArray[np.float32] = field(init=False)
    value_conf: NDArray[np.float32] = field(init=False)
    feature: NDArray[np.float32] = field(init=False)
    feature_conf: NDArray[np.float32] = field(init=False)

    def __post_init__(self) -> None:
        n = self.extent_cells
        self.trav = np.zeros((n, n), np.float32)
        self.occ = np.zeros((n, n), np.float32)
        self.count = np.zeros((n, n), np.uint32)
        self.value = np.zeros((n, n), np.float32)
        self.value_conf = np.zeros((n, n), np.float32)
        self.feature = np.zeros((n, n, self.feature_dim), np.float32)
        self.feature_conf = np.zeros((n, n), np.float32)

    def integrate(
        self,
        points: NDArray[np.float32],
        conf: NDArray[np.float32],
        floor_y: float,
        values: NDArray[np.float32],
        features: NDArray[np.float32],
    ) -> None:
        cfg, n, r = self.cfg, self.extent_cells, self.cfg.resolution_m
        h = points[:, 1] - floor_y
        ground = np.abs(h) <= cfg.ground_tolerance_m
        obstacle = (h >= cfg.obstacle_min_m) & (h <= cfg.obstacle_max_m)
        keep = ground | obstacle
        rows = np.rint(points[keep, 2] / r).astype(np.int64) + n // 2
        cols = np.rint(points[keep, 0] / r).astype(np.int64) + n // 2
        lin = rows * n + cols
        cells, inv = np.unique(lin, return_inverse=True)
        w = conf[keep].astype(np.float64)
        g = np.bincount(inv, weights=w * ground[keep], minlength=len(cells))
        o = np.bincount(inv, weights=w * obstacle[keep], minlength=len(cells))
        vs = np.bincount(inv, weights=w * values[keep], minlength=len(cells))
        ws = np.bincount(inv, weights=w, minlength=len(cells))
        fs = np.stack(
            [
                np.bincount(inv, weights=w * features[keep, k], minlength=len(cells))
                for k in range(self.feature_dim)
            ],
            axis=1,
        )
        flat = np.unravel_index(cells, (n, n))
        self.trav[flat] += g.astype(np.float32)
        l_obs = cfg.occ_hit_logodds * np.minimum(o, 1.0)
        self.occ[flat] = np.clip(cfg.lambda_occ * self.occ[flat] + l_obs, -10.0, 10.0)
        self.count[flat] += 1
        c = self.value_conf[flat]
        self.value[flat] = (self.value[flat] * c + vs) / (c + ws)
        self.value_conf[flat] = c + ws
        fc = self.feature_conf[flat]
        f = self.feature[flat] * fc[:, None] + fs
        norm = np.linalg.norm(f, axis=1, keepdims=True)
        self.feature[flat] = np.where(norm > 0, f / np.maximum(norm, 1e-30), f)
        self.feature_conf[flat] = fc + ws

    def cell(self, xz: tuple[float, float]) -> tuple[int, int]:
        r = self.cfg.resolution_m
        return round(xz[1] / r), round(xz[0] / r)

    def window(self, center_xz: tuple[float, float], size: int) -> dict[str, Any]:
        """Slices of the layers, window cell (size // 2, size // 2) = the centre's cell."""
        cr, cc = self.cell(center_xz)
        r0, c0 = cr - size // 2 + self.extent_cells // 2, cc - size // 2 + self.extent_cells // 2
        sl = (slice(r0, r0 + size), slice(c0, c0 + size))
        return {
            "origin": (cr - size // 2, cc - size // 2),
            "trav": self.trav[sl].copy(),
            "occ": self.occ[sl].copy(),
            "known": self.count[sl] > 0,
            "value": self.value[sl].copy(),
            "feature": self.feature[sl].copy(),
        }


def _region(
    win: dict[str, Any], agent: tuple[int, int], cfg: MappingConfig
) -> tuple[NDArray[np.bool_], tuple[int, int] | None]:
    occupied = win["occ"] > cfg.occ_threshold_logodds
    navigable = (win["trav"] > 0.0) & ~occupied
    clearance = ndimage.distance_transform_edt(~occupied)
    safe = navigable & (clearance > cfg.d_safe_m / cfg.resolution_m)
    labels, _ = ndimage.label(safe)
    seed = agent
    if not safe[agent]:
        cand = np.argwhere(safe)
        if len(cand) == 0:
            return np.zeros_like(safe), None
        d = np.hypot(cand[:, 0] - agent[0], cand[:, 1] - agent[1])
        k = int(np.argmin(d))
        if d[k] > cfg.snap_radius_m / cfg.resolution_m:
            return np.zeros_like(safe), None
        seed = (int(cand[k, 0]), int(cand[k, 1]))
    out: NDArray[np.bool_] = labels == labels[seed]
    return out, seed


def _candidates(
    win: dict[str, Any], region: NDArray[np.bool_], cfg: MappingConfig
) -> list[tuple[tuple[int, int], float]]:
    area = int(region.sum())
    if area == 0:
        return []
    image = np.concatenate(
        [cfg.slic_lambda1 * win["value"][..., None], cfg.slic_lambda2 * win["feature"]], axis=-1
    )
    n_segments = max(1, area // (cfg.slic_step_cells**2))
    seg = slic(
        image.astype(np.float64),
        n_segments=n_segments,
        compactness=10.0,
        max_num_iter=cfg.slic_iterations,
        mask=region,
        channel_axis=-1,
        enforce_connectivity=False,
        start_label=1,
    )
    out: list[tuple[tuple[int, int], float]] = []
    eight = np.ones((3, 3), dtype=bool)
    for k, sl in enumerate(ndimage.find_objects(seg), start=1):
        if sl is None:
            continue
        comps, n = ndimage.label(seg[sl] == k, structure=eight)
        for j in range(1, n + 1):
            cells = np.argwhere(comps == j)
            if len(cells) < cfg.a_min_cells:
                continue
            cells += np.array([sl[0].start, sl[1].start])
            centre = cells.mean(axis=0)
            rep = cells[int(np.argmin(((cells - centre) ** 2).sum(axis=1)))]
            score = float(win["value"][cells[:, 0], cells[:, 1]].mean())
            out.append(((int(rep[0]), int(rep[1])), score))
    return out


def _descend(dist: NDArray[np.float64], start: tuple[int, int], horizon_cells: float) -> tuple[int, int]:
    r, c = start
    length = 0.0
    h, w = dist.shape
    while length < horizon_cells:
        best: tuple[float, int, int, float] | None = None
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or not np.isfinite(dist[rr, cc]):
                    continue
                diag = dr != 0 and dc != 0
                if diag and not (np.isfinite(dist[rr, c]) and np.isfinite(dist[r, cc])):
                    continue
                step = math.sqrt(2.0) if diag else 1.0
                slope = (dist[r, c] - dist[rr, cc]) / step
                if slope > 0 and (best is None or slope > best[0]):
                    best = (slope, rr, cc, step)
        if best is None:
            break
        _, r, c, step = best
        length += step
    return r, c


def reference_plan(
    win: dict[str, Any], agent_xz: tuple[float, float], yaw_rad: float, cfg: MappingConfig
) -> dict[str, Any]:
    """Region, candidates, best waypoint, skfmm field, short-term goal and action; stage times."""
    res = cfg.resolution_m
    o_r, o_c = win["origin"]
    agent = (round(agent_xz[1] / res) - o_r, round(agent_xz[0] / res) - o_c)
    stage: dict[str, float] = {}
    t = time.perf_counter()
    region, seed = _region(win, agent, cfg)
    stage["region"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    cands = _candidates(win, region, cfg)
    stage["slic"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()

    def world(cell: tuple[int, int]) -> tuple[float, float]:
        return ((o_c + cell[1]) * res, (o_r + cell[0]) * res)

    open_c = [c for c in cands if math.dist(world(c[0]), agent_xz) > cfg.d_wp_m]
    best = max(open_c, key=lambda c: c[1]) if open_c else None
    stage["select"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    action = None
    dist = None
    if best is not None and seed is not None:
        phi = np.ones(region.shape)
        phi[best[0]] = 0.0
        d = skfmm.distance(np.ma.MaskedArray(phi, mask=~region), dx=res)
        dist = np.ma.filled(np.ma.asarray(d).astype(np.float64), np.inf)
        dist[~region] = np.inf
    stage["fmm"] = (time.perf_counter() - t) * 1e3
    t = time.perf_counter()
    if dist is not None and seed is not None:
        goal = _descend(dist / res, seed, cfg.planning_horizon_m / res)
        gx, gz = world(goal)
        err = wrap_angle_rad(math.atan2(-(gx - agent_xz[0]), -(gz - agent_xz[1])) - yaw_rad)
        tol = math.radians(cfg.turn_tolerance_deg)
        action = "FORWARD" if abs(err) <= tol else ("TURN_LEFT" if err > 0 else "TURN_RIGHT")
    stage["goal"] = (time.perf_counter() - t) * 1e3
    return {"region": region, "candidates": cands, "waypoint": best, "action": action, "stage_ms": stage}
