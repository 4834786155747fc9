"""Constraint tracking (paper Appendix constraint_details) on hand-built sub-instructions."""

from __future__ import annotations

import math
from typing import Any

import pytest

from graph.config import AgentConfig
from graph.constraints import (
    ObjectSighting,
    StepEvidence,
    classify_motion,
    pending_turn,
    relevance_query,
    start_sub_instruction,
    update_sub_instruction,
)
from graph.instructions.schema import (
    CharSpan,
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    SubInstruction,
    TurnConstraint,
)

CFG = AgentConfig().perception


def _span(text: str, word: str) -> CharSpan:
    i = text.index(word)
    return CharSpan(text=word, start=i, end=i + len(word))


def _sub(text: str, *constraints: object) -> SubInstruction:
    return SubInstruction(text=text, start=0, end=len(text), constraints=constraints)


def _turn_left(text: str = "turn left") -> SubInstruction:
    return _sub(
        text, TurnConstraint(trigger=_span(text, "turn left"), direction="left", min_deg=60, max_deg=120)
    )


def _run(sub: SubInstruction, evidence: list[StepEvidence]) -> list[bool]:
    regions: dict[str, dict[str, object]] = {}
    tracker = start_sub_instruction(sub, evidence[0], regions)
    return [update_sub_instruction(sub, tracker, regions, ev, CFG) for ev in evidence[1:]]


def _ev(x: float = 0.0, z: float = 0.0, yaw_deg: float = 0.0, **kw: Any) -> StepEvidence:
    return StepEvidence(
        x=x, z=z, yaw_rad=math.radians(yaw_deg), perceived=bool(kw.pop("perceived", False)), **kw
    )


def test_turn_left_by_heading_only() -> None:
    evs = [_ev(yaw_deg=30.0 * i) for i in range(5)]  # 0, 30, 60, 90, 120 deg to the left
    # 60 deg meets the interval, but the turn is executed to its middle (90 deg) before the
    # sub-instruction completes; satisfaction is latched afterwards
    assert _run(_turn_left(), evs) == [False, False, True, True]
    # turning right never satisfies a left turn
    assert not any(_run(_turn_left(), [_ev(yaw_deg=-30.0 * i) for i in range(5)]))
    # sideways travel to the left without rotation is not a turn
    assert not any(_run(_turn_left(), [_ev(x=-0.25 * i) for i in range(8)]))


def test_turn_angle_wraps_across_pi() -> None:
    # start facing 170 deg, turn left by 90 deg through +-180
    evs = [_ev(yaw_deg=170 + 30 * i) for i in range(4)]
    assert _run(_turn_left(), evs)[-1]


def test_motion_left_needs_displacement_not_rotation() -> None:
    text = "move left"
    sub = _sub(text, MotionConstraint(trigger=_span(text, "move left"), direction="left"))
    # yaw 0 looks along -z; left is -x
    assert _run(sub, [_ev(x=-0.25 * i) for i in range(5)])[-1]
    assert not any(_run(sub, [_ev(yaw_deg=30 * i) for i in range(6)]))
    assert not any(_run(sub, [_ev(x=+0.25 * i) for i in range(6)]))


@pytest.mark.parametrize(
    ("dx", "dz", "expected"),
    [
        (0.0, -1.0, "forward"),
        (0.0, 1.0, "backward"),
        (-1.0, 0.0, "left"),
        (1.0, 0.0, "right"),
        (-math.sin(math.radians(14)), -math.cos(math.radians(14)), "forward"),
        (-math.sin(math.radians(16)), -math.cos(math.radians(16)), "left"),
        (math.sin(math.radians(119)), -math.cos(math.radians(119)), "right"),
        (math.sin(math.radians(121)), -math.cos(math.radians(121)), "backward"),
        (0.1, 0.1, "none"),
    ],
)
def test_motion_classification_boundaries(dx: float, dz: float, expected: str) -> None:
    assert classify_motion(0.0, dx, dz, CFG) == expected


def test_object_approach_needs_support_and_range() -> None:
    text = "walk to the sofa"
    sub = _sub(text, ObjectConstraint(phrase=_span(text, "the sofa"), head="sofa", relation="approach"))
    seen = {"the sofa": ObjectSighting(score=0.9, x=0.0, z=-1.0)}
    # one detection right next to it is not enough (temporal support)
    assert _run(sub, [_ev(), _ev(perceived=True, objects=seen)]) == [False]
    # two consistent events within r_obj complete it
    assert _run(sub, [_ev(), _ev(perceived=True, objects=seen), _ev(perceived=True, objects=seen)]) == [
        False,
        True,
    ]
    far = {"the sofa": ObjectSighting(score=0.9, x=0.0, z=-5.0)}
    assert not any(_run(sub, [_ev()] + [_ev(perceived=True, objects=far)] * 5))
    weak = {"the sofa": ObjectSighting(score=0.1, x=0.0, z=-1.0)}  # below the 0.25 threshold
    assert not any(_run(sub, [_ev()] + [_ev(perceived=True, objects=weak)] * 5))


def test_object_pass_requires_getting_close_then_leaving() -> None:
    text = "walk past the table"
    sub = _sub(text, ObjectConstraint(phrase=_span(text, "the table"), head="table", relation="pass"))
    tbl = {"the table": ObjectSighting(score=0.8, x=1.0, z=-3.0)}
    path = [_ev(z=-0.5 * i, perceived=True, objects=tbl) for i in range(13)]
    done = _run(sub, path)
    first = done.index(True)
    assert path[first + 1].z < -3.0, "pass completes only after the agent went by the table"


def test_location_enter_and_traverse_need_stable_evidence() -> None:
    text = "go through the kitchen"
    trav = _sub(
        text, LocationConstraint(phrase=_span(text, "the kitchen"), region="kitchen", mode="traverse")
    )
    inside = [_ev(perceived=True, regions={"kitchen": 0.9})]
    outside = [_ev(perceived=True, regions={"kitchen": 0.1})]
    # a single positive answer cannot satisfy a traversal
    assert not any(_run(trav, [_ev()] + inside + outside * 5))
    seq = [_ev()] + inside * 4 + outside * 3
    assert _run(trav, seq)[-1] and not any(_run(trav, seq)[:-1])
    text2 = "enter the kitchen"
    enter = _sub(
        text2, LocationConstraint(phrase=_span(text2, "the kitchen"), region="kitchen", mode="enter")
    )
    assert _run(enter, [_ev()] + inside * 3) == [False, False, True]  # kappa_in = 3
    flicker = [_ev(perceived=True, regions={"kitchen": 0.9 if i % 2 else 0.1}) for i in range(10)]
    assert not any(_run(enter, [_ev(), *flicker]))


def test_all_constraints_must_hold() -> None:
    text = "turn left and move left"
    sub = _sub(
        text,
        TurnConstraint(trigger=_span(text, "turn left"), direction="left", min_deg=60, max_deg=120),
        MotionConstraint(trigger=_span(text, "move left"), direction="left"),
    )
    # turn left to 90 deg (now facing -x, the start's left), then walk along the new heading
    evs = [_ev(yaw_deg=30 * i) for i in range(4)]
    evs += [_ev(x=-0.25 * i, yaw_deg=90) for i in range(1, 5)]
    done = _run(sub, evs)
    assert not any(done[:3])  # turned but not yet displaced
    assert done[-1]


def _walk(sub: SubInstruction, yaw_steps_deg: list[float]) -> list[int | None]:
    """The explicit-turn actions the tracker asks for while the heading follows ``yaw_steps_deg``."""
    regions: dict[str, dict[str, object]] = {}
    tracker = start_sub_instruction(sub, _ev(yaw_deg=yaw_steps_deg[0]), regions)
    out: list[int | None] = [pending_turn(sub, tracker, 30.0)]
    for yaw in yaw_steps_deg[1:]:
        update_sub_instruction(sub, tracker, regions, _ev(yaw_deg=yaw), CFG, 30.0)
        out.append(pending_turn(sub, tracker, 30.0))
    return out


def test_explicit_turn_is_executed_to_the_middle_of_its_interval_once() -> None:
    # turn left (60..120): three left turns, then nothing, even after the planner turns back
    assert _walk(_turn_left(), [0, 30, 60, 90, 60, 30]) == [1, 1, 1, None, None, None]
    text = "turn right"
    right = _sub(
        text, TurnConstraint(trigger=_span(text, "turn right"), direction="right", min_deg=-120, max_deg=-60)
    )
    assert _walk(right, [0, -30, -60, -90]) == [-1, -1, -1, None]
    text = "turn around"
    around = _sub(
        text,
        TurnConstraint(
            trigger=_span(text, "turn around"), direction="around", min_deg=150, max_deg=210, either_sign=True
        ),
    )
    assert _walk(around, [0, 30, 60, 90, 120, 150, 180]) == [1, 1, 1, 1, 1, 1, None]


def test_explicit_turn_waits_for_the_constraints_written_before_it() -> None:
    text = "walk out of the kitchen and turn left"
    sub = _sub(
        text,
        TurnConstraint(trigger=_span(text, "turn left"), direction="left", min_deg=60, max_deg=120),
        LocationConstraint(phrase=_span(text, "the kitchen"), region="kitchen", mode="exit"),
    )
    regions: dict[str, dict[str, object]] = {}
    tracker = start_sub_instruction(sub, _ev(), regions)
    assert pending_turn(sub, tracker, 30.0) is None  # the exit comes first in the text
    for _ in range(3):
        update_sub_instruction(sub, tracker, regions, _ev(perceived=True, regions={"kitchen": 0.9}), CFG)
    for _ in range(3):
        update_sub_instruction(sub, tracker, regions, _ev(perceived=True, regions={"kitchen": 0.1}), CFG)
    assert tracker["satisfied"][1]
    assert pending_turn(sub, tracker, 30.0) == 1


def test_a_turn_at_a_landmark_waits_until_the_landmark_is_reached() -> None:
    text = "make a left at the door"
    sub = _sub(
        text,
        TurnConstraint(trigger=_span(text, "make a left"), direction="left", min_deg=60, max_deg=120),
        ObjectConstraint(phrase=_span(text, "the door"), head="door", relation="approach"),
    )
    regions: dict[str, dict[str, object]] = {}
    tracker = start_sub_instruction(sub, _ev(), regions)
    far = ObjectSighting(x=4.0, z=0.0, score=0.9)
    for _ in range(3):
        update_sub_instruction(sub, tracker, regions, _ev(perceived=True, objects={"door": far}), CFG)
    assert pending_turn(sub, tracker, 30.0) is None  # the door is 4 m away: no turn yet
    for _ in range(3):
        update_sub_instruction(sub, tracker, regions, _ev(x=3.5, perceived=True, objects={"door": far}), CFG)
    assert tracker["satisfied"][1]
    assert pending_turn(sub, tracker, 30.0) == 1


def test_a_location_before_any_perception_is_unknown_not_an_error() -> None:
    # the first sub-instruction's tracker is started before the episode has region records, and
    # the first navigation frame may not be perceived
    text = "walk into the kitchen"
    sub = _sub(text, LocationConstraint(phrase=_span(text, "the kitchen"), region="kitchen", mode="enter"))
    tracker = start_sub_instruction(sub, _ev(), {})
    regions: dict[str, dict[str, object]] = {}
    assert not update_sub_instruction(sub, tracker, regions, _ev(perceived=False), CFG)
    assert "kitchen" in regions


def test_value_query_prefers_the_destination_and_inverts_an_exit() -> None:
    text = "walk out of the kitchen into the hallway"
    sub = _sub(
        text,
        LocationConstraint(phrase=_span(text, "the kitchen"), region="kitchen", mode="exit"),
        LocationConstraint(phrase=_span(text, "the hallway"), region="hallway", mode="enter"),
    )
    assert relevance_query(sub, {}) == ("hallway", False)
    text = "leave the bedroom"
    only_exit = _sub(
        text, LocationConstraint(phrase=_span(text, "the bedroom"), region="bedroom", mode="exit")
    )
    assert relevance_query(only_exit, {}) == ("bedroom", True)
    text = "pass the sofa and stop at the white chair"
    objs = _sub(
        text,
        ObjectConstraint(phrase=_span(text, "the sofa"), head="sofa", relation="pass"),
        ObjectConstraint(
            phrase=_span(text, "the white chair"), head="chair", attributes=("white",), relation="stop_at"
        ),
    )
    assert relevance_query(objs, {0: "sofa", 1: "white chair"}) == ("white chair", False)
