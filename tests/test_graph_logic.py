"""Pure decision logic of the graph: perception scheduling, failure monitor, value fusion."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st

from graph.angles import wrap_angle_rad
from graph.config import AgentConfig
from graph.env import FORWARD, TURN_LEFT, TURN_RIGHT
from graph.monitor import (
    assess,
    heading_oscillation,
    ineffective_forward,
    no_waypoint_progress,
    spatial_recurrence,
)
from graph.perception.registration import wrap_angle
from graph.perception.relevance import normalise_relevance
from graph.scheduling import perception_due
from graph.value import (
    ValueFrame,
    fuse_evidence,
    observation_confidence,
    temporal_update,
)

CFG = AgentConfig()


def _due(cache: dict[str, float], **kw: object) -> str | None:
    args: dict[str, object] = {
        "active_index": 0,
        "position_xz": (0.0, 0.0),
        "yaw_rad": 0.0,
        "accumulated_turn_rad": 0.0,
        "force": False,
        "ambiguous": False,
    }
    args.update(kw)
    d = perception_due(cache, cfg=CFG.perception, **args)  # type: ignore[arg-type]
    assert d.due == (d.reason is not None)
    return d.reason


def test_perception_schedule_triggers() -> None:
    cache = {"active_index": 0, "x": 0.0, "z": 0.0, "yaw_rad": 0.0}
    assert _due({}) == "initial"
    assert _due(cache) is None
    assert _due(cache, force=True) == "recovery"
    assert _due(cache, active_index=1) == "sub_instruction"
    assert _due(cache, position_xz=(0.29, 0.0)) is None
    assert _due(cache, position_xz=(0.30, 0.0)) == "moved"  # tau_p = 0.30 m
    assert _due(cache, accumulated_turn_rad=math.radians(29.0)) is None
    assert _due(cache, accumulated_turn_rad=math.radians(30.0)) == "turned"  # tau_psi = 30 deg
    assert _due(cache, ambiguous=True) == "ambiguous"


@given(st.floats(-50, 50))
def test_wrap_angle_is_in_range_and_equivalent(a: float) -> None:
    w = wrap_angle_rad(a)
    assert -math.pi <= w <= math.pi
    assert math.isclose(math.cos(w), math.cos(a), abs_tol=1e-9)
    assert math.isclose(math.sin(w), math.sin(a), abs_tol=1e-9)
    assert wrap_angle(a) == w  # the copy left in registration.py agrees bit for bit


def test_wrap_angle_interval_is_half_open() -> None:
    assert wrap_angle_rad(math.pi) == -math.pi
    assert wrap_angle_rad(-math.pi) == -math.pi
    assert wrap_angle_rad(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_angle_rad(-3 * math.pi / 2) == pytest.approx(math.pi / 2)
    assert wrap_angle_rad(0.25) == pytest.approx(0.25, abs=1e-15)


def _straight(n: int, step: float = 0.25) -> list[list[float]]:
    return [[0.0, -i * step, 0.0] for i in range(n)]


def test_ineffective_forward_needs_several_blocked_moves() -> None:
    blocked = [[0.0, 0.0, 0.0]] * 9
    fwd = [FORWARD] * 8
    assert ineffective_forward(blocked, fwd, CFG.actions, CFG.failure)
    assert not ineffective_forward(_straight(9), fwd, CFG.actions, CFG.failure)
    # a single blocked move among free ones is not a failure
    poses = [*_straight(8), _straight(8)[-1]]
    assert not ineffective_forward(poses, fwd, CFG.actions, CFG.failure)


def test_spatial_recurrence_detects_a_loop_but_not_standing_still() -> None:
    loop = [[math.cos(t) * 1.0, math.sin(t) * 1.0, 0.0] for t in np.linspace(0, 2 * math.pi, 26)]
    assert spatial_recurrence(loop, CFG.mapping, CFG.failure)
    still = [[0.0, 0.0, 0.0]] * 26
    assert not spatial_recurrence(still, CFG.mapping, CFG.failure)
    assert not spatial_recurrence(_straight(26), CFG.mapping, CFG.failure)


def test_heading_oscillation() -> None:
    yaw = math.radians(30)
    wiggle = [[0.0, 0.0, yaw * (i % 2)] for i in range(9)]
    acts = [TURN_LEFT if i % 2 == 0 else TURN_RIGHT for i in range(8)]
    assert heading_oscillation(wiggle, acts, CFG.mapping, CFG.failure)
    small = [[0.0, 0.0, math.radians(10) * (i % 2)] for i in range(9)]
    assert not heading_oscillation(small, acts, CFG.mapping, CFG.failure)  # below delta_psi = 25 deg
    moving = [[0.0, -0.25 * i, yaw * (i % 2)] for i in range(9)]
    assert not heading_oscillation(moving, acts, CFG.mapping, CFG.failure)


def test_waypoint_progress_window() -> None:
    assert not no_waypoint_progress([5.0, 4.8, 4.5, 4.3, 4.0, 3.8, 3.5, 3.3], CFG.failure)
    assert no_waypoint_progress([5.0, 5.0, 4.95, 5.0, 5.0, 4.98, 5.0, 5.0], CFG.failure)
    assert not no_waypoint_progress([5.0, 5.0], CFG.failure)  # window not full yet


def test_stagnation_counter_needs_persistent_failure() -> None:
    stag = 0
    blocked = [[0.0, 0.0, 0.0]]
    acts: list[int] = []
    failed_at = None
    for step in range(30):
        acts.append(FORWARD)
        blocked.append([0.0, 0.0, 0.0])
        rep = assess(
            poses=blocked,
            actions=acts,
            waypoint_distances_m=[4.0] * len(acts),
            stagnation=stag,
            constraint_progress=False,
            turning_allowed=False,
            act=CFG.actions,
            mcfg=CFG.mapping,
            cfg=CFG.failure,
        )
        stag = rep.stagnation
        if rep.failed:
            failed_at = step
            break
    assert failed_at is not None and failed_at >= 3, "one blocked move must not trigger recovery"
    # free motion with progress keeps the counter at zero
    rep = assess(
        poses=_straight(12),
        actions=[FORWARD] * 11,
        waypoint_distances_m=[5 - 0.25 * i for i in range(11)],
        stagnation=2,
        constraint_progress=False,
        turning_allowed=False,
        act=CFG.actions,
        mcfg=CFG.mapping,
        cfg=CFG.failure,
    )
    assert rep.stagnation == 1 and not rep.failed


def test_normalisation_and_range_check() -> None:
    valid = np.ones((4, 4), bool)
    vals = np.arange(16, dtype=np.float32).reshape(4, 4)
    r = normalise_relevance(vals, valid, delta_x=0.05)
    assert r.reliability == 1.0 and r.values.min() == 0.0 and r.values.max() == 1.0
    flat = normalise_relevance(np.full((4, 4), 0.9, np.float32) + vals * 1e-4, valid, delta_x=0.05)
    assert flat.reliability == 0.0 and not flat.values.any()  # nearly uniform map is not discriminative
    valid[0, 0] = False
    m2 = normalise_relevance(vals, valid, 0.05).values
    assert m2[0, 0] == 0.0 and m2[0, 1] == 0.0 and m2.max() == 1.0


def test_fusion_weights_and_missing_sources() -> None:
    a = np.full((2, 2), 0.2, np.float32)
    b = np.full((2, 2), 0.8, np.float32)
    np.testing.assert_allclose(fuse_evidence(a, 1.0, b, 1.0, 1.0, 1.0), 0.5, atol=1e-5)
    np.testing.assert_allclose(fuse_evidence(a, 0.0, b, 1.0, 1.0, 1.0), 0.8, atol=1e-5)
    np.testing.assert_allclose(fuse_evidence(a, 1.0, b, 1.0, 1.0, 0.0), 0.2, atol=1e-5)  # beta_b = 0
    assert not fuse_evidence(a, 0.0, b, 0.0, 1.0, 1.0).any()


def test_observation_confidence_prefers_axis_and_near() -> None:
    depth = np.full((21, 21), 2.0, np.float32)
    conf = np.ones_like(depth)
    valid = np.ones(depth.shape, bool)
    q = observation_confidence(depth, valid, conf, max_range_m=5.0, pose_reliability=1.0)
    assert q[10, 10] > q[0, 0] > 0
    far = observation_confidence(depth * 2, valid, conf, max_range_m=5.0, pose_reliability=1.0)
    assert far[10, 10] < q[10, 10]
    valid[3, 3] = False
    assert observation_confidence(depth, valid, conf, max_range_m=5.0, pose_reliability=1.0)[3, 3] == 0


def test_temporal_update_is_confidence_weighted() -> None:
    cur = ValueFrame(np.full((3, 3), 1.0, np.float32), np.full((3, 3), 0.5, np.float32))
    prev = ValueFrame(np.zeros((3, 3), np.float32), np.full((3, 3), 1.0, np.float32))
    rep = np.ones((3, 3), bool)
    rep[0, 0] = False
    nav = np.ones((3, 3), bool)
    nav[2, 2] = False
    out = temporal_update(cur, prev, rep, nav, eta=0.5)
    assert out.value[1, 1] == pytest.approx(0.5 / 1.0, rel=1e-4)  # (0.5*1 + 0.5*1*0) / (0.5 + 0.5)
    assert out.value[0, 0] == pytest.approx(1.0, rel=1e-4)  # history invalid there
    assert out.value[2, 2] == 0.0 and out.confidence[2, 2] == 0.0  # masked by M_nav
    assert out.confidence.max() <= 1.0
    assert temporal_update(cur, None, None, nav, 0.5).value[1, 1] == pytest.approx(1.0, rel=1e-4)
