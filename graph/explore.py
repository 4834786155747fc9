"""Where to go when the value map says nothing, and how to walk up to a target (ours).

Paper Fig. NAVI, task 1: when the target is not in view, "the system relies on accumulated map
information and the surrounding geometry to continue frontier exploration". Here that is a scored
choice among the frontier cells of the safe reachable region (eq. feasible_region): near ones first
(geodesic metres through the region, a score of -1 per ``explore_distance_m``), in the direction the
instruction points (the heading after its turns, or the side of a "go left"), and the agent commits
to its choice (:mod:`graph.nodes.navigation` keeps it until it is reached, the value map speaks, or
``explore_commit_steps`` pass). Frontier cells within a metre of the agent are not targets.

All positions are world ``(x, z)`` metres; headings are yaw about +y, 0 looking along -z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph import tracing
from graph.config import AgentConfig

#: frontier cells closer than this to the agent are not exploration targets
MIN_FRONTIER_M = 1.0


@dataclass(frozen=True)
class SafeRegion:
    """The safe reachable region (eq. feasible_region) of the local window around the agent."""

    window: Any  # rust_tools.LocalWindow
    mask: NDArray[np.bool_]
    seed: tuple[int, int]


def safe_region_at(world_map: Any, x: float, z: float, cfg: AgentConfig) -> SafeRegion | None:
    m = cfg.mapping
    win = world_map.local_window((x, z), m.local_window_cells)
    agent = win.world_to_window(x, z)
    if agent is None:
        return None
    mask, seed = tracing.call(
        "rust_tools.safe_region",
        rust_tools.safe_region,
        win.navigable,
        win.occupied,
        agent,
        d_safe_m=m.d_safe_m,
        resolution_m=m.resolution_m,
        snap_radius_m=m.snap_radius_m,
    )
    if seed is None:
        return None
    return SafeRegion(win, mask, (int(seed[0]), int(seed[1])))


def nearest_reachable(region: SafeRegion, target_xz: tuple[float, float]) -> tuple[float, float] | None:
    """The cell of the safe region nearest to ``target_xz`` (an object's position is on the object,
    never in the free space around it: paper §Semantic Waypoint Selection, final target refinement)."""
    cells = np.argwhere(region.mask)
    if len(cells) == 0:
        return None
    r, c = region.window.world_to_window_float(*target_xz)
    k = int(np.argmin((cells[:, 0] - r) ** 2 + (cells[:, 1] - c) ** 2))
    wx, wz = region.window.window_to_world(int(cells[k, 0]), int(cells[k, 1]))
    return float(wx), float(wz)


def heading_vector(yaw_rad: float) -> tuple[float, float]:
    return (-math.sin(yaw_rad), -math.cos(yaw_rad))


def frontier_target(
    region: SafeRegion,
    agent_xz: tuple[float, float],
    preferred_yaw_rad: float,
    cfg: AgentConfig,
) -> tuple[float, float] | None:
    """The frontier cell to explore: highest ``cos(angle to the preferred heading) * w_heading -
    geodesic / explore_distance_m`` among frontier cells farther than MIN_FRONTIER_M; None when the
    region has no frontier (everything around is mapped)."""
    f = cfg.following
    win, mask = region.window, region.mask
    front = tracing.call("rust_tools.frontiers", rust_tools.frontiers, mask, win.known)
    cells = np.argwhere(front)
    if len(cells) == 0:
        return None
    seed = np.zeros(mask.shape, dtype=bool)
    seed[region.seed] = True
    dist = tracing.call(
        "rust_tools.fmm_distance", rust_tools.fmm_distance, mask, seed, cfg.mapping.resolution_m
    )
    d = dist[cells[:, 0], cells[:, 1]]
    ok = np.isfinite(d) & (d > MIN_FRONTIER_M)
    if not ok.any():
        return None
    cells, d = cells[ok], d[ok]
    xz = win.window_to_world_array(cells)
    wx, wz = xz[:, 0], xz[:, 1]
    hx, hz = heading_vector(preferred_yaw_rad)
    dx, dz = wx - agent_xz[0], wz - agent_xz[1]
    norm = np.maximum(np.hypot(dx, dz), 1e-6)
    cos = (dx * hx + dz * hz) / norm
    score = f.explore_heading_weight * cos - d / f.explore_distance_m
    k = int(np.argmax(score))
    return float(wx[k]), float(wz[k])
