"""The follower's decision rules (graph.following, graph.explore, graph.constraints) on small
scripted scenes: instructions parsed by the real rule parser, evidence scripted step by step, maps
built from synthetic points in the real Rust map, the real node functions of the navigation
subgraph. Nothing of ours is mocked."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest

import rust_tools
from graph import explore, following, tracing
from graph.config import AgentConfig
from graph.constraints import (
    ObjectSighting,
    StepEvidence,
    detector_phrase,
    pending_turn,
    qualifier_phrase,
    start_sub_instruction,
    update_sub_instruction,
)
from graph.context import RunContext
from graph.instructions import (
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    RuleParser,
    SubInstruction,
)
from graph.mapstore import new_map
from graph.nodes.decision import advance_constraints, perception_vocabulary
from graph.nodes.navigation import final_decision
from graph.state import initial_state

CFG = AgentConfig()
PCFG = CFG.perception


@pytest.fixture(scope="module")
def parser() -> RuleParser:
    return RuleParser()


def _subs(parser: RuleParser, text: str) -> list[SubInstruction]:
    return list(parser.parse(text).sub_instructions)


def _ev(x: float = 0.0, z: float = 0.0, yaw_deg: float = 0.0, **kw: Any) -> StepEvidence:
    perceived = bool(kw.pop("perceived", bool(kw.get("objects") or kw.get("regions"))))
    return StepEvidence(x=x, z=z, yaw_rad=math.radians(yaw_deg), perceived=perceived, **kw)


def _track(sub: SubInstruction, evidence: list[StepEvidence]) -> tuple[dict[str, Any], list[bool]]:
    regions: dict[str, dict[str, Any]] = {}
    tracker = start_sub_instruction(sub, evidence[0], regions)
    done = [update_sub_instruction(sub, tracker, regions, ev, PCFG) for ev in evidence[1:]]
    return tracker, done


# ---- which instance ------------------------------------------------------------------------------


def test_a_region_qualifier_picks_the_instance_in_that_room(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Stop next to the green plant in the kitchen.")
    (c,) = sub.constraints
    assert isinstance(c, ObjectConstraint)
    plants = [
        ObjectSighting(1.0, 4.0, 0.0, {"kitchen": 0.0}),  # a plant in the living room, nearer
        ObjectSighting(1.0, -1.0, -1.5, {"kitchen": 1.0}),
    ]
    seen = {detector_phrase(c): plants}
    tracker, done = _track(sub, [_ev()] + [_ev(objects=seen)] * 3)
    est = tracker["objects"][c.phrase.text]["estimates"]
    assert est and all(e == [-1.0, -1.5] for e in est), "the plant in the kitchen, not the nearer one"
    assert done[-1], "stop_at within r_obj of the plant in the kitchen"
    # a plant seen only outside the kitchen is no sighting of "the plant in the kitchen"
    tracker, done = _track(sub, [_ev()] + [_ev(objects={detector_phrase(c): plants[:1]})] * 3)
    assert not any(tracker["objects"][c.phrase.text]["events"]) and not any(done)


def test_a_near_qualifier_picks_the_instance_by_the_other_object(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Wait by the lamp near the window.")
    (c,) = sub.constraints
    assert isinstance(c, ObjectConstraint) and [q.head for q in c.qualifiers] == ["window"]
    lamps = [ObjectSighting(0.9, 1.0, -1.0), ObjectSighting(0.9, -1.0, -1.0)]
    window = [ObjectSighting(1.0, -1.5, -1.5)]
    seen = {detector_phrase(c): lamps, qualifier_phrase(c.qualifiers[0]): window}
    tracker, _ = _track(sub, [_ev()] + [_ev(objects=seen)] * 3)
    assert tracker["objects"][c.phrase.text]["estimates"][-1] == [-1.0, -1.0]
    # the window remembered elsewhere does not contradict a lamp (there may be other windows)
    tracker, _ = _track(
        sub, [_ev()] + [_ev(objects={detector_phrase(c): lamps[:1]}, known={"window": (5.0, 5.0)})] * 3
    )
    assert tracker["objects"][c.phrase.text]["estimates"][-1] == [1.0, -1.0]


def test_a_missing_detection_is_a_miss_only_where_the_target_could_be_seen(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Walk to the sofa.")
    (c,) = sub.constraints
    assert isinstance(c, ObjectConstraint)
    sofa = {detector_phrase(c): [ObjectSighting(0.9, 0.0, -4.0)]}
    cone: dict[str, Any] = {"view_half_angle_rad": math.radians(45.0), "view_range_m": 6.0}
    seen = [_ev(objects=sofa, **cone)] * 2
    looking_away = [_ev(yaw_deg=180.0, perceived=True, **cone)] * 3
    looking_at = [_ev(perceived=True, **cone)] * 3
    tracker, _ = _track(sub, [_ev(), *seen, *looking_away])
    assert tracker["objects"][c.phrase.text]["events"] == [True, True], "behind the agent: no miss"
    tracker, _ = _track(sub, [_ev(), *seen, *looking_at])
    assert tracker["objects"][c.phrase.text]["events"] == [True, True, False, False, False]


# ---- motion, turns and look-arounds ----------------------------------------------------------------


def test_a_manner_is_waived_once_the_landmark_is_reached(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Walk straight through the hallway.")
    kinds = [type(c) for c in sub.constraints]
    assert kinds == [MotionConstraint, LocationConstraint]
    inside: dict[str, Any] = {"regions": {"hallway": 0.9}}
    outside: dict[str, Any] = {"regions": {"hallway": 0.1}}
    # the agent walks through the hallway sideways (the corridor bends): never "forward"
    path = [_ev(x=-0.3 * i, **(inside if i <= 4 else outside)) for i in range(8)]
    tracker, done = _track(sub, [_ev(), *path])
    assert done[-1] and tracker["waived"] == [0], "the traversal is the goal, 'straight' its manner"
    # the same walk without a landmark to reach is no "walk straight"
    (plain,) = _subs(parser, "Walk straight ahead.")
    _, done = _track(plain, [_ev(), *(_ev(x=-0.3 * i) for i in range(8))])
    assert not any(done)


def test_a_turn_into_a_region_is_no_turn_on_the_spot(parser: RuleParser) -> None:
    (into,) = _subs(parser, "Turn left into the kitchen.")
    tracker = start_sub_instruction(into, _ev(), {})
    assert pending_turn(into, tracker, 30.0) is None, "the kitchen is on the left: walk there"
    kitchen = [_ev(z=-0.3 * i, regions={"kitchen": 0.9}) for i in range(1, 4)]
    _, done = _track(into, [_ev(), *kitchen])
    assert done == [False, False, True], "entered (kappa_in = 3) without turning on the spot"
    (sequential,) = _subs(parser, "Turn left and enter the kitchen.")
    assert pending_turn(sequential, start_sub_instruction(sequential, _ev(), {}), 30.0) == 1


def test_a_look_around_does_not_make_the_instructions_turn(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Turn left.")
    scan = [_ev(yaw_deg=30.0 * i, scanning=True) for i in range(12)]
    tracker, done = _track(sub, [_ev(), *scan])
    assert not any(done) and tracker["delta_psi_deg"] == 0.0
    assert pending_turn(sub, tracker, 30.0) == 1, "the turn is still to be made"


# ---- moving through the sub-instructions -------------------------------------------------------------


def _ctx() -> RunContext:
    return RunContext(
        config=CFG,
        env=None,  # type: ignore[arg-type]  # the tracker logic never touches the world
        perception=None,  # type: ignore[arg-type]
        world_map=new_map(CFG),
        tracer=tracing.Tracer([tracing.MemoryRecorder()]),
    )


def _state(subs: list[SubInstruction]) -> dict[str, Any]:
    st: dict[str, Any] = dict(initial_state("e", " ".join(s.text for s in subs), 0))
    st["sub_instructions"] = [s.model_dump(mode="json") for s in subs]
    st["phase"] = "navigation"
    st["perception_cache"] = {}
    ev = _ev()
    st["constraint_states"] = [start_sub_instruction(subs[0], ev, st["region_states"])]
    dest = following.destination_index(subs)
    st["watch"] = {
        str(j): start_sub_instruction(subs[j], ev, st["region_states"])
        for j in following.watched_indices(subs, 0, dest, CFG.following.lookahead)
    }
    st["pose_history"] = [[0.0, 0.0, 0.0]]
    return st


def _step(ctx: RunContext, st: dict[str, Any], ev: StepEvidence) -> dict[str, Any]:
    st = {**st, **advance_constraints(ctx, st, ev)}  # type: ignore[arg-type]
    st["step"] += 1
    return st


ROUTE = "Walk past the piano. Enter the kitchen. Stop next to the red sofa."


def test_a_stalled_step_is_regrounded_then_skipped_but_never_the_destination(parser: RuleParser) -> None:
    subs = _subs(parser, ROUTE)
    ctx, st = _ctx(), _state(subs)
    n = CFG.following.stall_steps
    for _ in range(n):
        st = _step(ctx, st, _ev(perceived=True))
    assert "regrounded" not in st["constraint_states"][0], "stall_steps without progress: not yet"
    st = _step(ctx, st, _ev(perceived=True))
    assert st["active_index"] == 0 and st["constraint_states"][0]["regrounded"] == n
    assert st["perception_cache"]["force"], "re-grounding refreshes perception"
    for _ in range(n):
        st = _step(ctx, st, _ev(perceived=True))
    assert st["active_index"] == 1 and st["constraint_states"][0]["outcome"] == "stalled"
    for _ in range(2 * n + 1):
        st = _step(ctx, st, _ev(perceived=True))
    assert st["active_index"] == 2, "the kitchen step is skipped as well"
    for _ in range(4 * n):
        st = _step(ctx, st, _ev(perceived=True))
    assert st["active_index"] == 2, "the destination is never skipped"
    assert st["constraint_states"][2]["regrounded"] is not None


def test_reaching_a_later_landmark_overtakes_the_steps_before_it(parser: RuleParser) -> None:
    subs = _subs(parser, ROUTE)
    ctx, st = _ctx(), _state(subs)
    for i in range(3):
        st = _step(ctx, st, _ev(z=-0.5 * i, regions={"kitchen": 0.9}))
    assert st["active_index"] == 2, "in the kitchen: the piano is behind, the kitchen entered"
    assert [t.get("outcome") for t in st["constraint_states"][:2]] == ["overtaken", "done"]
    assert list(st["watch"]) == [], "nothing after the destination to watch"


def test_the_destination_ends_the_route_only_inside_the_room_the_route_names(parser: RuleParser) -> None:
    subs = _subs(parser, ROUTE)
    sofa_phrase = detector_phrase(subs[2].constraints[0])  # type: ignore[arg-type]
    sofa = {sofa_phrase: [ObjectSighting(0.9, 0.0, -1.0)]}
    ctx, st = _ctx(), _state(subs)
    for _ in range(3):  # the red sofa next to the agent, but the kitchen was never entered
        st = _step(ctx, st, _ev(objects=sofa, regions={"kitchen": 0.1}))
    assert st["active_index"] == 0, "a red sofa outside the kitchen is not the destination"
    ctx, st = _ctx(), _state(subs)
    for _ in range(3):
        st = _step(ctx, st, _ev(objects=sofa, regions={"kitchen": 0.9}))
    assert st["active_index"] == 3, "destination confirmed and reached in the kitchen: done"
    assert [t.get("outcome") for t in st["constraint_states"]] == ["overtaken", "overtaken", "done"]
    assert st["targets"]["2"] == [0.0, -1.0]


def test_turning_in_place_ends_the_pending_turns(parser: RuleParser) -> None:
    subs = _subs(parser, "Turn around and walk to the red sofa.")
    ctx, st = _ctx(), _state(subs)
    st["constraint_states"][0]["delta_psi_deg"] = 0.0
    # a turn that never registers (the heading is stuck), a whole circle of turn actions
    st["action_history"] = [2] * CFG.following.spin_steps
    st["pose_history"] = [[0.0, 0.0, 0.0]] * (CFG.following.spin_steps + 1)
    st = _step(ctx, st, _ev())
    tracker = st["constraint_states"][0]
    assert tracker["turns_waived_step"] == 0 and tracker["turns_done"][0] and 0 in tracker["waived"]
    assert pending_turn(subs[0], tracker, 30.0) is None


# ---- exploring and stopping ---------------------------------------------------------------------------


def _corridor(length_m: float = 6.0, width_m: float = 1.6) -> rust_tools.GlobalMap:
    """A corridor along x through the origin, walls along its sides; beyond its ends nothing is known."""
    m = new_map(CFG)
    xs = np.arange(-length_m / 2, length_m / 2, 0.05, dtype=np.float32)
    zs = np.arange(-width_m / 2, width_m / 2 + 1e-6, 0.05, dtype=np.float32)
    gx, gz = np.meshgrid(xs, zs)
    wall = np.abs(gz) > width_m / 2 - 0.06
    pts = np.stack([gx, np.where(wall, 0.8, 0.0), gz], axis=-1).reshape(-1, 3).astype(np.float32)
    m.integrate(pts, np.ones(len(pts), np.float32), 0.0)
    return m


def test_exploration_goes_the_way_the_instruction_points() -> None:
    m = _corridor()
    region = explore.safe_region_at(m, 0.0, 0.0, CFG)
    assert region is not None
    east = explore.frontier_target(region, (0.0, 0.0), -math.pi / 2, CFG)  # heading +x
    west = explore.frontier_target(region, (0.0, 0.0), math.pi / 2, CFG)  # heading -x
    assert east is not None and west is not None
    assert east[0] > 2.0 and west[0] < -2.0, (east, west)
    # all around mapped: nothing left to explore
    closed = new_map(CFG)
    xs = np.arange(-2.0, 2.0, 0.05, dtype=np.float32)
    gx, gz = np.meshgrid(xs, xs)
    border = (np.abs(gx) > 1.9) | (np.abs(gz) > 1.9)
    pts = np.stack([gx, np.where(border, 0.8, 0.0), gz], axis=-1).reshape(-1, 3).astype(np.float32)
    closed.integrate(pts, np.ones(len(pts), np.float32), 0.0)
    room = explore.safe_region_at(closed, 0.0, 0.0, CFG)
    assert room is not None and explore.frontier_target(room, (0.0, 0.0), 0.0, CFG) is None


def test_the_final_approach_walks_up_to_the_destination_then_stops(parser: RuleParser) -> None:
    subs = _subs(parser, "Stop next to the red sofa.")
    ctx = _ctx()
    ctx.world_map = _corridor()
    st = _state(subs)
    st["active_index"] = 1
    st["targets"] = {"0": [2.5, 0.9]}  # the sofa against the corridor's wall
    stop, goal = final_decision(ctx, st)  # type: ignore[arg-type]
    assert not stop and goal is not None
    assert math.hypot(goal[0] - 2.5, goal[1] - 0.9) < 0.7, "the free cell next to the sofa"
    st["T_body_to_world"] = [1.0, 0.0, 0.0, 0.0, 1.0, 2.4, 0.0, 0.4]
    assert final_decision(ctx, st) == (True, None), "within stop_m of the sofa"  # type: ignore[arg-type]
    # a destination never localised: STOP only as the instruction ends without one (no object)
    st["targets"] = {}
    st["T_body_to_world"] = [1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]
    assert final_decision(ctx, st) == (True, None)  # type: ignore[arg-type]


# ---- the trackers' reading of passing, walking, entering and traversing ---------------------------


def test_walking_on_around_an_object_passes_it(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Walk past the sofa.")
    (c,) = sub.constraints
    assert isinstance(c, ObjectConstraint)
    sofa = {detector_phrase(c): [ObjectSighting(0.9, 0.0, -1.0)]}
    # around the sofa at a constant 1 m: never farther than at the closest approach
    arc = [_ev(x=math.sin(0.4 * i), z=-1.0 + math.cos(0.4 * i), objects=sofa) for i in range(1, 6)]
    _, done = _track(sub, [_ev(), *arc])
    assert done[-1] and not done[1], "walked move_away_m on from the closest approach"
    # standing by it is no pass
    _, done = _track(sub, [_ev()] + [_ev(objects=sofa)] * 5)
    assert not any(done)


def test_a_weaving_walk_is_forward_overall(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Walk forward.")
    # six steps to the front right, six to the front left: no window of tau steps is "forward",
    # the whole walk is (0, -1.2): straight ahead
    steps = [(0.3, -0.1)] * 6 + [(-0.3, -0.1)] * 6
    path, x, z = [], 0.0, 0.0
    for dx, dz in steps:
        x, z = x + dx, z + dz
        path.append(_ev(x=x, z=z))
    _, done = _track(sub, [_ev(), *path])
    assert done[-1] and not any(done[:-1])


def test_entering_a_room_the_agent_is_already_in_is_met(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Enter the kitchen.")
    inside = {"kitchen": {"state": "inside", "pos_run": 3, "neg_run": 0, "visited": True}}
    tracker = start_sub_instruction(sub, _ev(), inside)
    assert update_sub_instruction(sub, tracker, inside, _ev(z=-0.3, regions={"kitchen": 0.9}), PCFG)
    # from outside it takes the entry (kappa_in inside answers)
    outside = {"kitchen": {"state": "outside", "pos_run": 0, "neg_run": 3, "visited": False}}
    tracker = start_sub_instruction(sub, _ev(), outside)
    assert not update_sub_instruction(sub, tracker, outside, _ev(z=-0.3, regions={"kitchen": 0.9}), PCFG)


def test_a_traversal_ends_when_the_region_is_left_after_the_entry(parser: RuleParser) -> None:
    (sub,) = _subs(parser, "Walk through the hallway.")
    out = [_ev(z=-0.3 * i, regions={"hallway": 0.1}) for i in range(1, 4)]
    inside = [_ev(z=-0.3 * i, regions={"hallway": 0.9}) for i in range(4, 12)]
    left = [_ev(z=-0.3 * i, regions={"hallway": 0.1}) for i in range(12, 15)]
    _, done = _track(sub, [_ev(), *out, *inside, *left])
    # the outside answers before the entry are where the agent came from, not the traversal's end
    assert not any(done[: len(out) + len(inside)]) and done[-1]


def test_a_later_room_does_not_overtake_a_step_that_leaves_the_room_the_agent_is_in(
    parser: RuleParser,
) -> None:
    subs = _subs(parser, "Leave the bedroom. Walk into the living room. Stop next to the red sofa.")
    assert [type(c).__name__ for s in subs for c in s.constraints][:2] == [
        "LocationConstraint",
        "LocationConstraint",
    ]
    ctx, st = _ctx(), _state(subs)
    # at the start both answer "inside": the living room seen through the bedroom's door
    for _ in range(4):
        st = _step(ctx, st, _ev(regions={"bedroom": 0.9, "living room": 0.9}))
    assert st["active_index"] == 0, "still in the bedroom the first step leaves: nothing overtaken"
    for k in range(PCFG.kappa_out + 1):
        st = _step(ctx, st, _ev(z=-0.5 * k, regions={"bedroom": 0.1, "living room": 0.9}))
    assert st["active_index"] == 2, "the bedroom left, in the living room: both steps behind"
    assert [t.get("outcome") for t in st["constraint_states"][:2]] == ["done", "done"]
    # the "living room" was the bedroom itself (a phrase grounding to both): once the bedroom is
    # left, so is it, and its entry seen from the start is forgotten
    ctx, st = _ctx(), _state(subs)
    for _ in range(4):
        st = _step(ctx, st, _ev(regions={"bedroom": 0.9, "living room": 0.9}))
    for k in range(PCFG.kappa_out + 1):
        st = _step(ctx, st, _ev(z=-0.5 * k, regions={"bedroom": 0.1, "living room": 0.1}))
    assert st["active_index"] == 1, "out of the bedroom, not yet in a living room"
    for k in range(PCFG.kappa_in + 1):
        st = _step(ctx, st, _ev(z=-3.0 - 0.5 * k, regions={"bedroom": 0.1, "living room": 0.9}))
    assert st["active_index"] == 2, "then walked into it"
    # the same with a step between: the living room's step is watched, not next
    text = "Leave the bedroom. Turn left. Walk into the living room. Stop next to the red sofa."
    subs = _subs(parser, text)
    ctx, st = _ctx(), _state(subs)
    for _ in range(4):
        st = _step(ctx, st, _ev(regions={"bedroom": 0.9, "living room": 0.9}))
    for k in range(PCFG.kappa_out + 1):
        st = _step(ctx, st, _ev(z=-0.5 * k, regions={"bedroom": 0.1, "living room": 0.1}))
    assert st["active_index"] == 1, "the turn is next; the living room seen from the bedroom is no entry"


def test_the_destination_object_is_the_one_in_the_room_the_route_enters(parser: RuleParser) -> None:
    subs = _subs(parser, "Go left into the kitchen. Then stop next to the black chair.")
    assert following.route_room(subs, 1) == "kitchen"
    assert (
        following.route_room(_subs(parser, "Walk out of the kitchen. Stop next to the black chair."), 1)
        is None
    )
    chair = detector_phrase(subs[1].constraints[0])  # type: ignore[arg-type]
    in_dining = {chair: [ObjectSighting(0.9, 0.0, -1.0, {"kitchen": 0.0})]}
    in_kitchen = {chair: [ObjectSighting(0.9, 3.0, -1.0, {"kitchen": 1.0})]}
    # the kitchen step was skipped as stalled (its entry never registered): the chair is next
    ctx, st = _ctx(), _state(subs)
    st["active_index"] = 1
    st["constraint_states"] = [st["constraint_states"][0], start_sub_instruction(subs[1], _ev(), {})]
    st["watch"] = {}
    st["vocabulary"] = [{"query": "kitchen"}, {"query": chair}]
    assert "kitchen" in perception_vocabulary(st, subs[1], st["constraint_states"][-1])["qualifier_regions"]  # type: ignore[arg-type]
    for _ in range(3):
        st = _step(ctx, st, _ev(objects=in_dining))
    assert st["active_index"] == 1, "a black chair outside the kitchen is not where the route ends"
    for _ in range(3):
        st = _step(ctx, st, _ev(x=2.5, objects={chair: in_dining[chair] + in_kitchen[chair]}))
    assert st["active_index"] == 2 and st["targets"]["1"] == [3.0, -1.0], "the chair in the kitchen"


def test_the_controller_does_not_turn_back_and_forth_towards_a_goal_that_shifts() -> None:
    """A short-term goal that moves by a degree or two with every frame (the map grows) must not
    leave the agent turning left, right, left... in place: within a few turns it walks."""
    tol, turn = CFG.mapping.turn_tolerance_deg, math.radians(CFG.actions.turn_deg)
    stuck = []
    for g_deg in range(360):
        yaw = 0.0
        for k in range(8):
            g = math.radians(g_deg + (1.3 if k % 2 == 0 else -1.3))
            action, _ = rust_tools.discrete_action((0.0, 0.0), yaw, (-math.sin(g), -math.cos(g)), tol)
            if action == "FORWARD":
                break
            yaw += turn if action == "TURN_LEFT" else -turn
        else:
            stuck.append(g_deg)
    assert not stuck, f"turning in place towards {stuck} deg"
