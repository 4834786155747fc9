"""Polylines through a house: points along them, the rooms they pass, their corners.

Paths are ``(N, 3)`` world points in metres (y up, the agent looks along -z at yaw 0); turns are
signed radians, left (counter-clockwise seen from above) positive. The instruction writer
(:mod:`evals.datasets.instructions`) and the world statistics (:mod:`evals.world.stats`) read paths
through these.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

from evals.world.agent import heading_yaw
from graph.angles import wrap_angle_rad


def densify(path: NDArray[np.float64], step_m: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Points every ``step_m`` (at most) along a polyline, vertices kept, and their arc lengths."""
    pts, arcs = [path[0]], [0.0]
    for a, b in itertools.pairwise(path):
        seg = float(np.linalg.norm(b - a))
        n = max(1, math.ceil(seg / step_m - 1e-9))
        for k in range(1, n + 1):
            pts.append(a + (b - a) * (k / n))
            arcs.append(arcs[-1] + seg / n)
    return np.array(pts), np.array(arcs)


def room_runs(
    rooms: Sequence[int], arcs: NDArray[np.float64], min_run_m: float = 0.5
) -> list[tuple[int, float, float]]:
    """``(room, arc_start, arc_end)`` runs along the path; short middle runs (a clipped corner) merge away."""
    runs: list[list[float]] = []
    for room, arc in zip(rooms, arcs, strict=True):
        if room < 0:
            continue
        if runs and runs[-1][0] == room:
            runs[-1][2] = float(arc)
        else:
            runs.append([room, float(arc), float(arc)])
    changed = True
    while changed and len(runs) > 2:
        changed = False
        for i in range(1, len(runs) - 1):
            if runs[i][2] - runs[i][1] < min_run_m:
                runs[i - 1][2] = runs[i][2]
                del runs[i]
                if i < len(runs) and runs[i][0] == runs[i - 1][0]:
                    runs[i - 1][2] = runs[i][2]
                    del runs[i]
                changed = True
                break
    return [(int(r), a, b) for r, a, b in runs]


def path_turns(
    path: NDArray[np.float64], min_turn_deg: float = 40.0, merge_m: float = 0.8
) -> list[tuple[float, float]]:
    """``(arc_m, signed angle rad)`` at the path's corners (left positive); close corners merge."""
    seg = np.diff(path, axis=0)
    lengths = np.linalg.norm(seg, axis=1)
    headings = [heading_yaw(float(d[0]), float(d[2])) for d in seg]
    arcs = np.concatenate([[0.0], np.cumsum(lengths)])
    raw = [(float(arcs[i]), wrap_angle_rad(headings[i] - headings[i - 1])) for i in range(1, len(headings))]
    merged: list[list[float]] = []
    for arc, ang in raw:
        if merged and arc - merged[-1][0] < merge_m and np.sign(ang) == np.sign(merged[-1][1]):
            merged[-1][1] += ang
        else:
            merged.append([arc, ang])
    return [(a, g) for a, g in merged if abs(g) >= math.radians(min_turn_deg)]
