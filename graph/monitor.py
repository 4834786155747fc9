"""Persistent failure detection (paper §Navigation Failure Detection, Appendix perception_failure).

Four indicators over a short window — ineffective forward motion, spatial recurrence, heading
oscillation and lack of waypoint progress — feed a stagnation counter: negative events raise it,
sustained effective motion with waypoint progress lowers it, and recovery starts only when it
exceeds the threshold, so one bad action never triggers recovery on its own.
"""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass

from graph.angles import wrap_angle_rad
from graph.config import ActionConfig, FailureConfig, MappingConfig
from graph.env import FORWARD, TURN_LEFT, TURN_RIGHT


@dataclass(frozen=True)
class MonitorReport:
    ineffective_forward: bool
    recurrence: bool
    oscillation: bool
    no_progress: bool
    stagnation: int
    failed: bool

    @property
    def events(self) -> list[str]:
        names = ("ineffective_forward", "recurrence", "oscillation", "no_progress")
        return [n for n in names if getattr(self, n)]


def ineffective_forward(
    poses: list[list[float]], actions: list[int], act: ActionConfig, cfg: FailureConfig
) -> bool:
    """At least ``ineffective_forward_count`` forward actions in the window moved less than
    ``min_forward_ratio`` of the commanded step.

    Histories are aligned at their ends: ``poses[-1]`` is the pose the latest action was taken
    from, so the action ``actions[-(j + 2)]`` moved the agent from ``poses[-(j + 2)]`` to
    ``poses[-(j + 1)]`` (the latest action's outcome is judged next step)."""
    n = min(cfg.window_steps, len(actions) - 1, len(poses) - 1)
    bad = 0
    for j in range(max(0, n)):
        if actions[-(j + 2)] != FORWARD:
            continue
        a, b = poses[-(j + 2)], poses[-(j + 1)]
        if math.hypot(b[0] - a[0], b[1] - a[1]) < cfg.min_forward_ratio * act.forward_m:
            bad += 1
    return bad >= cfg.ineffective_forward_count


def commanded_path(poses: list[list[float]], actions: list[int], act: ActionConfig) -> list[list[float]]:
    """The estimated path with every step's length bounded by what its action could move: a
    FORWARD at most ``forward_m``, a turn nothing. Directions and headings are the estimate's.

    A monocular scale that runs high inflates the estimated steps (0.32-0.44 m for a 0.25 m step
    was seen), so a path judged on them "moves" more than it did; this path is scale-consistent.
    Histories are aligned at their ends as in :func:`ineffective_forward`; poses older than the
    oldest action are left out."""
    m = min(len(poses), len(actions))
    if m < 2:
        return [list(p) for p in poses[-1:]]
    P, A = poses[-m:], actions[-m:]
    out = [[float(P[0][0]), float(P[0][1]), float(P[0][2])]]
    for i in range(m - 1):
        a, b = P[i], P[i + 1]
        dx, dz = b[0] - a[0], b[1] - a[1]
        d = math.hypot(dx, dz)
        limit = act.forward_m if A[i] == FORWARD else 0.0
        f = min(1.0, limit / d) if d > 1e-12 else 0.0
        out.append([out[-1][0] + f * dx, out[-1][1] + f * dz, float(b[2])])
    return out


def spatial_recurrence(poses: list[list[float]], mcfg: MappingConfig, cfg: FailureConfig) -> bool:
    """The current position is within d_cyc,pos of a position visited at least
    ``recurrence_min_gap_steps`` ago, while the agent moved in between (not standing still)."""
    if len(poses) <= cfg.recurrence_min_gap_steps:
        return False
    x, z = poses[-1][0], poses[-1][1]
    for old in poses[: -cfg.recurrence_min_gap_steps]:
        if math.hypot(x - old[0], z - old[1]) < mcfg.d_cyc_pos_m:
            path = sum(
                math.hypot(b[0] - a[0], b[1] - a[1])
                for a, b in zip(
                    poses[-cfg.recurrence_min_gap_steps :],
                    poses[-cfg.recurrence_min_gap_steps + 1 :],
                    strict=False,
                )
            )
            return path > 2.0 * mcfg.d_cyc_pos_m
    return False


def heading_oscillation(
    poses: list[list[float]], actions: list[int], mcfg: MappingConfig, cfg: FailureConfig
) -> bool:
    """Repeated heading changes of at least delta_psi that alternate in sign or keep turning, without
    meaningful translation over the window."""
    n = min(cfg.window_steps, len(poses) - 1)
    if n < cfg.oscillation_count:
        return False
    window = poses[-n - 1 :]
    big = 0
    for a, b in itertools.pairwise(window):
        if abs(wrap_angle_rad(b[2] - a[2])) >= math.radians(mcfg.delta_psi_deg):
            big += 1
    moved = math.hypot(window[-1][0] - window[0][0], window[-1][1] - window[0][1])
    turns = [a for a in actions[-n:] if a in (TURN_LEFT, TURN_RIGHT)]
    return (
        big >= cfg.oscillation_count and len(turns) >= cfg.oscillation_count and moved < cfg.min_translation_m
    )


def no_waypoint_progress(distances_m: list[float], cfg: FailureConfig) -> bool:
    """The geodesic distance to the unchanged active waypoint did not drop by ``min_waypoint_progress_m``
    over a full window. ``distances_m`` restarts whenever the waypoint changes."""
    if len(distances_m) < cfg.window_steps:
        return False
    window = distances_m[-cfg.window_steps :]
    finite = [d for d in window if math.isfinite(d)]
    if len(finite) < 2:
        return True
    return finite[0] - min(finite[1:]) < cfg.min_waypoint_progress_m


def assess(
    *,
    poses: list[list[float]],
    actions: list[int],
    waypoint_distances_m: list[float],
    stagnation: int,
    constraint_progress: bool,
    turning_allowed: bool,
    act: ActionConfig,
    mcfg: MappingConfig,
    cfg: FailureConfig,
) -> MonitorReport:
    """Updates the stagnation counter from the four indicators.

    ``constraint_progress``: the active constraints advanced this step (counts as progress).
    ``turning_allowed``: an explicit turn constraint is active, so oscillation is not a failure.
    Ineffective forward motion is judged on the estimated steps (a blocked step registers short);
    recurrence, oscillation and effective motion on the :func:`commanded_path` (scale-consistent).
    """
    path = commanded_path(poses, actions, act)
    ineff = ineffective_forward(poses, actions, act, cfg)
    recur = spatial_recurrence(path, mcfg, cfg)
    osc = heading_oscillation(path, actions, mcfg, cfg) and not turning_allowed
    stalled = no_waypoint_progress(waypoint_distances_m, cfg) and not constraint_progress
    negatives = sum((ineff, recur, osc, stalled))
    moved = len(path) >= 2 and math.hypot(path[-1][0] - path[-2][0], path[-1][1] - path[-2][1]) >= (
        cfg.min_forward_ratio * act.forward_m
    )
    if negatives:
        stagnation += negatives
    elif moved or constraint_progress:
        stagnation = max(0, stagnation - 1)
    return MonitorReport(ineff, recur, osc, stalled, stagnation, stagnation > cfg.stagnation_threshold)


def recovery_progress(
    poses: list[list[float]],
    actions: list[int],
    steps_since: int,
    index_since: int,
    active_index: int,
    act: ActionConfig,
    cfg: FailureConfig,
) -> bool:
    """Whether the navigation since the last successful recovery (``steps_since`` steps ago, at
    sub-instruction ``index_since``) made progress: a later sub-instruction is active, or the
    :func:`commanded_path` got at least ``recovery_progress_m`` away from where it recovered.

    The paper marks an episode unrecoverable when "repeated recovery attempts remain
    unsuccessful" and bounds the attempts by R_max: the attempts are counted while they fail one
    after the other, and a recovery that led to progress ends the count (graph.nodes.recovery)."""
    if active_index > index_since:
        return True
    path = commanded_path(poses, actions, act)
    if steps_since <= 0 or len(path) < 2:
        return False
    start = path[-min(steps_since + 1, len(path))]
    return math.hypot(path[-1][0] - start[0], path[-1][1] - start[1]) >= cfg.recovery_progress_m
