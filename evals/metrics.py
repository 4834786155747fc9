"""VLN-CE evaluation metrics (Habitat / VLN-CE definitions), computed without a simulator.

Inputs are the agent's trajectory and a geodesic distance callable, so the same code scores the
embedded MuJoCo world, Habitat, or a log file. Positions are Habitat world coordinates in metres
(y up). Definitions (Anderson et al. 2018 for SPL, Ilharco et al. 2019 for nDTW, VLN-CE measures):

* ``distance_to_goal`` (NE): geodesic distance from the final position to the goal.
* ``success`` (SR): STOP was called and ``distance_to_goal < r`` (``r`` = goal radius, 3 m in R2R-CE;
  strict ``<`` as Habitat's ``Success``). An episode that ran out of actions without STOP fails.
* ``oracle_success`` (OSR): some visited position had geodesic distance ``< r``.
* ``spl``: ``success * l / max(p, l)`` with ``l`` the shortest geodesic start-goal distance
  (``info.geodesic_distance``) and ``p`` the path length.
* ``ndtw``: ``exp(-DTW(Q, R) / (|R| * r))``, DTW the exact dynamic-time-warping cost between the
  agent's positions ``Q`` and the reference ``R`` (both with consecutive repeats removed) under
  Euclidean point distance, as VLN-CE's ``NDTW`` measure computes it. VLN-CE's reference is the
  ground-truth ``locations`` of ``{split}_gt.json.gz``: pass them; without them the episode's
  ``reference_path`` densified to 0.25 m steps stands in. ``sdtw = success * ndtw``.
* ``path_length``: sum of Euclidean steps between consecutive positions.
* ``steps_taken``: actions issued, the final STOP included; ``collisions``: actions that collided.
"""

from __future__ import annotations

import itertools
import json
import math
import os
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray
from pydantic import BaseModel, ConfigDict, ValidationError

from evals.datasets.r2r_ce import Episode
from graph.env import STOP

#: geodesic distance in metres between two world points (inf when unreachable)
GeodesicFn = Callable[[Sequence[float], Sequence[float]], float]

#: metric keys averaged by :func:`aggregate`, in table order
METRIC_KEYS = (
    "success",
    "oracle_success",
    "spl",
    "ndtw",
    "sdtw",
    "distance_to_goal",
    "path_length",
    "steps_taken",
    "collisions",
)


def _points(points: ArrayLike, name: str) -> NDArray[np.float64]:
    arr = np.asarray(points, dtype=np.float64)
    if arr.ndim != 2 or arr.shape[1] != 3 or arr.shape[0] == 0:
        raise ValueError(f"{name} must be a non-empty (N, 3) array of positions, got shape {arr.shape}")
    if not np.isfinite(arr).all():
        raise ValueError(f"{name} holds non-finite coordinates")
    return arr


def dedupe_consecutive(points: ArrayLike) -> NDArray[np.float64]:
    """Drops positions equal to their predecessor (turns in place), as VLN-CE records positions."""
    arr = _points(points, "points")
    keep = np.ones(len(arr), dtype=bool)
    keep[1:] = np.any(arr[1:] != arr[:-1], axis=1)
    return arr[keep]


def densify_polyline(points: NDArray[np.float64], step_m: float) -> NDArray[np.float64]:
    """The polyline's vertices plus points at most ``step_m`` apart on every segment."""
    if step_m <= 0.0:
        raise ValueError(f"step_m must be positive, got {step_m}")
    out = [points[0]]
    for a, b in itertools.pairwise(points):
        n = max(1, math.ceil(float(np.linalg.norm(b - a)) / step_m - 1e-9))
        out.extend(a + (b - a) * (k / n) for k in range(1, n + 1))
    return np.array(out)


def path_length(points: ArrayLike) -> float:
    """Sum of Euclidean distances between consecutive positions, metres."""
    arr = _points(points, "points")
    return float(np.linalg.norm(np.diff(arr, axis=0), axis=1).sum())


def dtw(query: ArrayLike, reference: ArrayLike) -> float:
    """Exact dynamic-time-warping cost between two point sequences under Euclidean distance.

    ``D[i, j] = c[i, j] + min(D[i-1, j], D[i, j-1], D[i-1, j-1])`` with ``D[0, 0] = c[0, 0]``;
    returns ``D[N-1, M-1]``. Each row is solved at once with a prefix-sum minimum: the in-row
    recurrence ``D[i, j] = min(A[j], D[i, j-1] + c[i, j])``, ``A[j] = c[i, j] + min(D[i-1, j],
    D[i-1, j-1])``, unrolls to ``D[i, j] = S[j] + min_{k<=j}(A[k] - S[k])`` with ``S`` the
    cumulative sum of row ``i`` of ``c``. O(N M) time, O(M) memory beyond the cost matrix.
    """
    q = _points(query, "query")
    r = _points(reference, "reference")
    cost = np.linalg.norm(q[:, None, :] - r[None, :, :], axis=2)
    prev = np.cumsum(cost[0])
    for i in range(1, len(q)):
        row = cost[i]
        best_above = np.empty_like(prev)
        best_above[0] = prev[0]
        np.minimum(prev[1:], prev[:-1], out=best_above[1:])
        a = row + best_above
        s = np.cumsum(row)
        prev = s + np.minimum.accumulate(a - s)
    return float(prev[-1])


def ndtw(query: ArrayLike, reference: ArrayLike, success_distance_m: float) -> float:
    """Normalised DTW ``exp(-DTW / (|reference| * success_distance_m))`` in (0, 1]."""
    if success_distance_m <= 0.0:
        raise ValueError(f"success_distance_m must be positive, got {success_distance_m}")
    r = _points(reference, "reference")
    return math.exp(-dtw(query, r) / (len(r) * success_distance_m))


class EpisodeMetrics(BaseModel):
    """One episode's record (one JSONL line); keys follow VLN-CE's measure names."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    episode_id: int
    scene_id: str
    success: float
    oracle_success: float
    spl: float
    ndtw: float
    sdtw: float
    distance_to_goal: float
    path_length: float
    steps_taken: int
    collisions: int
    geodesic_distance: float


def evaluate_episode(
    episode: Episode,
    positions: ArrayLike,
    actions: Sequence[int],
    geodesic: GeodesicFn,
    *,
    collisions: Sequence[bool] | int = 0,
    reference: ArrayLike | None = None,
    success_distance_m: float | None = None,
    reference_step_m: float = 0.25,
) -> EpisodeMetrics:
    """Scores one finished episode.

    ``positions``: (T+1, 3) world positions, the start then one after each action (turns repeat
    the position). ``actions``: the T action ids issued; the episode called STOP iff the last is
    STOP (0). ``geodesic(a, b)``: metres from ``a`` to ``b``. ``reference``: the path nDTW compares
    with; VLN-CE uses the ground-truth ``locations`` (pass them). Without it the episode's sparse
    ``reference_path`` is densified to points every ``reference_step_m`` (one FORWARD step), which
    approximates them; a sparse reference would make nDTW small for a perfect run.
    ``success_distance_m`` defaults to the episode's goal radius.
    """
    pts = _points(positions, "positions")
    if len(pts) != len(actions) + 1:
        raise ValueError(f"positions must hold one more row than actions: {len(pts)} vs {len(actions)}")
    n_collisions = collisions if isinstance(collisions, int) else sum(bool(c) for c in collisions)
    if not isinstance(collisions, int) and len(collisions) != len(actions):
        raise ValueError(f"collisions must hold one flag per action: {len(collisions)} vs {len(actions)}")
    radius = episode.success_radius_m if success_distance_m is None else success_distance_m
    goal = episode.goal_position
    distances = [float(geodesic(tuple(p), goal)) for p in pts]
    final = distances[-1]
    called_stop = len(actions) > 0 and actions[-1] == STOP
    success = float(called_stop and final < radius)
    shortest = episode.info.geodesic_distance
    length = path_length(pts)
    denom = max(length, shortest)
    spl = success * shortest / denom if denom > 0.0 else success
    if reference is None:
        ref = densify_polyline(_points(episode.reference_path, "reference_path"), reference_step_m)
    else:
        ref = _points(reference, "reference")
    nd = ndtw(dedupe_consecutive(pts), dedupe_consecutive(ref), radius)
    return EpisodeMetrics(
        episode_id=episode.episode_id,
        scene_id=episode.scene_id,
        success=success,
        oracle_success=float(min(distances) < radius),
        spl=spl,
        ndtw=nd,
        sdtw=success * nd,
        distance_to_goal=final,
        path_length=length,
        steps_taken=len(actions),
        collisions=n_collisions,
        geodesic_distance=shortest,
    )


def aggregate(records: Iterable[EpisodeMetrics]) -> dict[str, float]:
    """Mean of every metric over the records, plus ``episodes`` (their count)."""
    rows = list(records)
    if not rows:
        raise ValueError("no episode records to aggregate")
    out: dict[str, float] = {"episodes": float(len(rows))}
    for key in METRIC_KEYS:
        out[key] = float(np.mean([float(getattr(r, key)) for r in rows]))
    return out


def append_jsonl(path: str | os.PathLike[str], record: EpisodeMetrics) -> None:
    """Appends one record as a JSON line (flushed and synced, so a crash loses at most that line)."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with p.open("a", encoding="utf-8") as fh:
        fh.write(json.dumps(record.model_dump(), allow_nan=True) + "\n")
        fh.flush()
        os.fsync(fh.fileno())


def read_jsonl(path: str | os.PathLike[str]) -> list[EpisodeMetrics]:
    """Reads per-episode records; a bad line raises ``ValueError`` naming the file and line."""
    p = Path(path)
    out: list[EpisodeMetrics] = []
    with p.open(encoding="utf-8") as fh:
        for lineno, line in enumerate(fh, start=1):
            if not line.strip():
                continue
            try:
                data: Any = json.loads(line)
                out.append(EpisodeMetrics.model_validate(data))
            except (json.JSONDecodeError, ValidationError) as exc:
                raise ValueError(f"{p}: line {lineno}: not an episode metrics record: {exc}") from None
    return out
