"""Recovery accounting (issue 14): R_max bounds consecutive recoveries without progress, not the
episode's, and failure indicators judge motion on a scale-consistent path (graph.monitor,
graph.nodes.recovery, the monitor node)."""

from __future__ import annotations

import math
from types import SimpleNamespace
from typing import Any

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from graph.config import AgentConfig
from graph.env import FORWARD, TURN_LEFT
from graph.monitor import commanded_path, recovery_progress, spatial_recurrence
from graph.nodes.navigation import monitor
from graph.nodes.recovery import recovery_level
from graph.state import initial_state

CFG = AgentConfig()


def _walk(steps: list[int], step_m: float, turn_drift_m: float = 0.0) -> list[list[float]]:
    """Estimated poses of a walk (``[x, z, yaw]``) from the start: each FORWARD moves ``step_m``
    along the heading (a monocular scale that runs high: more than forward_m), each TURN_LEFT
    turns 30 deg and moves ``turn_drift_m`` sideways (a turn registration's spurious translation)."""
    x = z = yaw = 0.0
    poses = [[x, z, yaw]]
    for a in steps:
        if a == FORWARD:
            x, z = x - step_m * math.sin(yaw), z - step_m * math.cos(yaw)
        else:
            yaw += math.radians(30.0)
            x += turn_drift_m
        poses.append([x, z, yaw])
    return poses


def _aligned(poses: list[list[float]], actions: list[int]) -> tuple[list[list[float]], list[int]]:
    """Histories as the graph keeps them: ``poses[-1]`` is the pose the latest action was taken
    from (the latest action's outcome is observed next step)."""
    return poses, [*actions, FORWARD]


# ---- the scale-consistent path -----------------------------------------------------------------


@settings(max_examples=100, deadline=None)
@given(st.lists(st.sampled_from([FORWARD, TURN_LEFT]), min_size=1, max_size=40), st.floats(0.25, 0.6))
def test_commanded_path_steps_are_bounded_by_the_actions(actions: list[int], step_m: float) -> None:
    poses, acts = _aligned(_walk(actions, step_m, turn_drift_m=0.1), actions)
    path = commanded_path(poses, acts, CFG.actions)
    assert len(path) == len(poses)
    for a, p, q in zip(actions, path, path[1:], strict=False):
        d = math.hypot(q[0] - p[0], q[1] - p[1])
        assert d == pytest.approx(CFG.actions.forward_m if a == FORWARD else 0.0, abs=1e-9)
        assert q[2] == pytest.approx(p[2] + (0.0 if a == FORWARD else math.radians(30.0)))


def test_turning_in_place_with_drifting_registrations_is_no_recurrence() -> None:
    """Twelve turns in place whose registrations each moved the camera 0.1 m: the estimated path
    wanders 1.2 m and comes back near a position of 12 steps ago; the agent did not move."""
    steps = [FORWARD] * 4 + [TURN_LEFT] * 14
    poses, acts = _aligned(_walk(steps, 0.25, turn_drift_m=0.1), steps)
    # a closed loop of spurious motion: the drift goes out and back
    for i in range(len(poses)):
        if i > 11:
            poses[i][0] = poses[4][0] + 0.1 * (18 - i) / 3
    assert spatial_recurrence(poses, CFG.mapping, CFG.failure)  # the estimated path says so
    assert not spatial_recurrence(commanded_path(poses, acts, CFG.actions), CFG.mapping, CFG.failure)


def test_a_real_revisit_is_still_a_recurrence() -> None:
    """Out 6 steps, half a turn, back 6 steps: a revisit on the commanded path too, with the
    estimated steps 60 % too long."""
    steps = [FORWARD] * 6 + [TURN_LEFT] * 6 + [FORWARD] * 6
    poses, acts = _aligned(_walk(steps, 0.4), steps)
    assert spatial_recurrence(commanded_path(poses, acts, CFG.actions), CFG.mapping, CFG.failure)


# ---- progress after a recovery -----------------------------------------------------------------


@pytest.mark.parametrize(("forwards", "progress"), [(3, False), (4, True), (8, True)])
def test_progress_is_distance_on_the_commanded_path(forwards: int, progress: bool) -> None:
    """4 steps of 0.25 m reach recovery_progress_m = 1 m; the estimate's inflated 0.45 m steps
    would have counted 3 steps (1.35 m) as progress."""
    steps = [TURN_LEFT] * 5 + [FORWARD] * forwards
    poses, acts = _aligned(_walk(steps, 0.45), steps)
    assert CFG.failure.recovery_progress_m == 1.0
    got = recovery_progress(poses, acts, forwards, 0, 0, CFG.actions, CFG.failure)
    assert got is progress


def test_a_later_sub_instruction_is_progress() -> None:
    poses, acts = _aligned(_walk([TURN_LEFT], 0.25), [TURN_LEFT])
    assert recovery_progress(poses, acts, 1, 0, 1, CFG.actions, CFG.failure)
    assert not recovery_progress(poses, acts, 1, 1, 1, CFG.actions, CFG.failure)


# ---- the count of attempts through the nodes ---------------------------------------------------

RUNTIME: Any = SimpleNamespace(context=SimpleNamespace(config=CFG))


def _state(**kw: Any) -> dict[str, Any]:
    s: dict[str, Any] = dict(initial_state("1", "walk", 0))
    s.update(kw)
    return s


def _attempt(s: dict[str, Any]) -> dict[str, Any]:
    """recovery_level, then a successful recovery_check (its control, as written there)."""
    s.update(recovery_level(s, RUNTIME))
    if s.get("signal") == "unrecoverable":
        return s
    s["recovery_control"] = {"since": {"step": s["step"], "index": s["active_index"]}}
    s["stagnation"] = 0
    return s


def _navigate(s: dict[str, Any], actions: list[int]) -> dict[str, Any]:
    """Navigation steps: the graph's histories grow and the monitor runs after every act."""
    poses = list(s["pose_history"]) or [[0.0, 0.0, 0.0]]
    acts = list(s["action_history"])
    x, z, yaw = poses[-1]
    for a in actions:
        acts.append(a)
        if a == FORWARD:
            x, z = x - 0.45 * math.sin(yaw), z - 0.45 * math.cos(yaw)  # scale-inflated estimate
        else:
            yaw += math.radians(30.0)
        s.update(pose_history=poses, action_history=acts, step=s["step"] + 1, signal=None)
        s.update(monitor(s, RUNTIME))
        poses = [*poses, [x, z, yaw]]
    s.update(pose_history=poses, action_history=acts)
    return s


def test_r_max_counts_consecutive_recoveries_without_progress() -> None:
    s = _state(pose_history=[[0.0, 0.0, 0.0]])
    for _ in range(CFG.mapping.r_max):
        s = _attempt(s)
        assert s.get("signal") != "unrecoverable"
        s = _navigate(s, [TURN_LEFT, FORWARD])  # no progress: 0.25 m
    assert s["recovery_attempts"] == CFG.mapping.r_max and s["recovery_level"] == CFG.mapping.r_max
    s = _attempt(s)
    assert s["signal"] == "unrecoverable"


def test_a_recovery_that_leads_to_progress_ends_the_count() -> None:
    s = _state(pose_history=[[0.0, 0.0, 0.0]])
    for _ in range(2 * CFG.mapping.r_max):  # twice R_max recoveries, each followed by progress
        s = _attempt(s)
        assert s.get("signal") != "unrecoverable"
        assert s["recovery_attempts"] == 1 and s["recovery_level"] == 1  # R1 again, not R2
        s = _navigate(s, [FORWARD] * 5)
        assert s["recovery_attempts"] == 0 and s["recovery_level"] == 0
        assert "since" not in (s["recovery_control"] or {})
    assert s["recoveries"] == 2 * CFG.mapping.r_max  # the episode's record counts every attempt
