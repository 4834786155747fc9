"""R2R-style instructions written from a route through a generated house.

The route (a taut shortest path) is read as a sequence of events along its arc length: the turn
needed at the start relative to the agent's initial heading, leaving the start room, walking
through intermediate rooms and hallways, turns at the path's corners (placed at doors and hallway
junctions when they are there), landmarks passed (furniture within about a metre of the path,
preferring ones that walls hide from the start), entering the goal room, and a stop next to the
goal object with its colour (and sometimes material) and a relation ("by the window", "next to the
bed"). Each event becomes a clause in one of at least 30 phrasings drawn with the seeded RNG; the
clauses are joined into 2-5 sentences.

Directions: a turn is to the left when the heading's yaw grows (Habitat: +yaw about +y turns the
agent's forward vector ``(-sin yaw, -cos yaw)`` towards its left).
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache

import numpy as np
from numpy.typing import NDArray

from evals.datasets.r2r_ce import InstructionVocab
from evals.world.house import CATEGORIES, COLOURS, MATERIALS, ROOM_KINDS, FurnitureObject, HouseSpec, Room
from evals.world.navigation import NavigableGrid

# ---- phrasings (lower case; slots in braces) ------------------------------------------------

#: the first turn relative to the start heading; {turn} is "around", "left" or "right"
ORIENT = (
    "turn {turn}",
    "first turn {turn}",
    "start by turning {turn}",
    "begin by turning {turn}",
    "turn {turn} to start",
    "turn {turn} first",
    "from where you stand turn {turn}",
    "from your starting spot turn {turn}",
    "to begin turn {turn}",
    "right away turn {turn}",
    "please turn {turn}",
    "turn yourself {turn}",
    "go ahead and turn {turn}",
    "start off by turning {turn}",
    "first of all turn {turn}",
    "before moving turn {turn}",
    "before you walk turn {turn}",
    "you should turn {turn} first",
    "you need to turn {turn}",
    "turn {turn} at once",
    "turn {turn} from where you are",
    "turn {turn} where you stand",
    "turn {turn} from the spot you are in",
    "to start off turn {turn}",
    "at the start turn {turn}",
    "straight away turn {turn}",
    "from the start turn {turn}",
    "please start by turning {turn}",
    "first you will turn {turn}",
    "quickly turn {turn}",
    "turn {turn} before going anywhere",
)
#: leaving the start room; {room} like "the bedroom"
EXIT = (
    "walk out of {room}",
    "leave {room}",
    "exit {room}",
    "step out of {room}",
    "head out of {room}",
    "go out of {room}",
    "get out of {room}",
    "make your way out of {room}",
    "walk out of {room} through the doorway",
    "leave {room} through the door",
    "exit {room} through the doorway",
    "head out the door of {room}",
    "go out the door of {room}",
    "walk out the door of {room}",
    "move out of {room}",
    "walk away from {room}",
    "go out from {room}",
    "step out the doorway of {room}",
    "walk through the doorway out of {room}",
    "go through the door to leave {room}",
    "head through the doorway and out of {room}",
    "walk to the door and leave {room}",
    "go to the doorway and exit {room}",
    "find the door and walk out of {room}",
    "head for the door of {room} and step out",
    "make your way to the door and leave {room}",
    "walk toward the doorway and out of {room}",
    "proceed out of {room}",
    "continue out of {room}",
    "carefully walk out of {room}",
    "leave {room} behind",
)
#: entering a room; {room}
ENTER = (
    "enter {room}",
    "walk into {room}",
    "go into {room}",
    "step into {room}",
    "head into {room}",
    "move into {room}",
    "walk in to {room}",
    "go inside {room}",
    "make your way into {room}",
    "continue into {room}",
    "proceed into {room}",
    "walk through the doorway into {room}",
    "go through the door into {room}",
    "step through the doorway into {room}",
    "head through the door into {room}",
    "pass through the doorway into {room}",
    "walk through the door to {room}",
    "go through the doorway to {room}",
    "enter {room} through the doorway",
    "enter {room} through the door",
    "walk into {room} ahead",
    "head inside {room}",
    "go on into {room}",
    "keep going into {room}",
    "carry on into {room}",
    "walk ahead into {room}",
    "go straight into {room}",
    "walk straight into {room}",
    "head straight into {room}",
    "make your way inside {room}",
    "step inside {room}",
)
#: a turn just before a room change; {dir} "left" / "right", {room}
ENTER_TURN = (
    "turn {dir} into {room}",
    "turn {dir} and enter {room}",
    "take a {dir} into {room}",
    "make a {dir} into {room}",
    "go {dir} into {room}",
    "head {dir} into {room}",
    "turn {dir} and walk into {room}",
    "turn {dir} and go into {room}",
    "turn {dir} and step into {room}",
    "turn {dir} through the doorway into {room}",
    "turn {dir} through the door into {room}",
    "make a {dir} turn into {room}",
    "take a {dir} turn into {room}",
    "hang a {dir} into {room}",
    "veer {dir} into {room}",
    "bear {dir} into {room}",
    "turn {dir} to enter {room}",
    "turn {dir} to go into {room}",
    "make a {dir} and enter {room}",
    "take a {dir} and walk into {room}",
    "swing {dir} into {room}",
    "turn to the {dir} into {room}",
    "turn to your {dir} and enter {room}",
    "go to the {dir} into {room}",
    "head to the {dir} into {room}",
    "walk {dir} into {room}",
    "turn {dir} and head into {room}",
    "make a {dir} turn and enter {room}",
    "take the door on the {dir} into {room}",
    "use the doorway on your {dir} to enter {room}",
    "go through the door on your {dir} into {room}",
)
#: walking through an intermediate room or hallway; {room}
GO_THROUGH = (
    "walk through {room}",
    "go through {room}",
    "head through {room}",
    "pass through {room}",
    "cross {room}",
    "walk across {room}",
    "go across {room}",
    "make your way through {room}",
    "continue through {room}",
    "proceed through {room}",
    "keep walking through {room}",
    "walk straight through {room}",
    "go straight through {room}",
    "head straight through {room}",
    "move through {room}",
    "travel through {room}",
    "cut through {room}",
    "walk along {room}",
    "go along {room}",
    "head along {room}",
    "continue along {room}",
    "walk down {room}",
    "go down {room}",
    "head down {room}",
    "continue down {room}",
    "keep going through {room}",
    "carry on through {room}",
    "walk on through {room}",
    "make your way across {room}",
    "stroll through {room}",
    "pass across {room}",
)
#: a turn at a corner of the path; {dir} "left" / "right", {where} " at the doorway" or ""
TURN = (
    "turn {dir}{where}",
    "take a {dir}{where}",
    "make a {dir}{where}",
    "go {dir}{where}",
    "head {dir}{where}",
    "make a {dir} turn{where}",
    "take a {dir} turn{where}",
    "hang a {dir}{where}",
    "veer {dir}{where}",
    "bear {dir}{where}",
    "turn to the {dir}{where}",
    "turn to your {dir}{where}",
    "swing {dir}{where}",
    "go round to the {dir}{where}",
    "curve {dir}{where}",
    "turn off {dir}{where}",
    "go off to the {dir}{where}",
    "go to the {dir}{where}",
    "head to the {dir}{where}",
    "walk to the {dir}{where}",
    "move to the {dir}{where}",
    "turn {dir} here{where}",
    "turn {dir}{where} and keep walking",
    "turn {dir}{where} and continue",
    "make a {dir}{where} and keep going",
    "take a {dir}{where} and carry on",
    "go {dir}{where} and walk on",
    "turn {dir}{where} and walk ahead",
    "turn {dir}{where} and go forward",
    "steer {dir}{where}",
    "turn off to the {dir}{where}",
)
#: a landmark passed; {obj} like "the red sofa", {side} "left" / "right"
PASS = (
    "walk past {obj}",
    "go past {obj}",
    "pass {obj}",
    "head past {obj}",
    "move past {obj}",
    "continue past {obj}",
    "keep walking past {obj}",
    "walk by {obj}",
    "go by {obj}",
    "pass by {obj}",
    "walk past {obj} on your {side}",
    "go past {obj} on your {side}",
    "pass {obj} on your {side}",
    "keep {obj} on your {side}",
    "walk with {obj} on your {side}",
    "walk by {obj} on the {side}",
    "go by {obj} on the {side}",
    "pass {obj} on the {side}",
    "walk alongside {obj}",
    "walk beside {obj}",
    "go alongside {obj}",
    "stroll past {obj}",
    "make your way past {obj}",
    "proceed past {obj}",
    "carry on past {obj}",
    "continue by {obj}",
    "head by {obj}",
    "walk straight past {obj}",
    "go straight past {obj}",
    "walk on past {obj}",
    "keep going past {obj}",
)
#: the stop; {obj} like "the blue armchair", {rel} " by the window" or ""
STOP = (
    "stop next to {obj}{rel}",
    "stop beside {obj}{rel}",
    "stop by {obj}{rel}",
    "stop near {obj}{rel}",
    "stop in front of {obj}{rel}",
    "wait next to {obj}{rel}",
    "wait beside {obj}{rel}",
    "wait by {obj}{rel}",
    "wait near {obj}{rel}",
    "stand next to {obj}{rel}",
    "stand beside {obj}{rel}",
    "stand by {obj}{rel}",
    "stand near {obj}{rel}",
    "halt next to {obj}{rel}",
    "halt by {obj}{rel}",
    "come to a stop next to {obj}{rel}",
    "come to a stop by {obj}{rel}",
    "stop when you reach {obj}{rel}",
    "stop once you reach {obj}{rel}",
    "stop when you get to {obj}{rel}",
    "stop as soon as you reach {obj}{rel}",
    "walk up to {obj}{rel} and stop",
    "go up to {obj}{rel} and stop",
    "head to {obj}{rel} and stop",
    "walk over to {obj}{rel} and stop there",
    "go to {obj}{rel} and wait there",
    "make your way to {obj}{rel} and stop",
    "finish next to {obj}{rel}",
    "end next to {obj}{rel}",
    "your goal is next to {obj}{rel}",
    "stop right next to {obj}{rel}",
)
CLAUSE_KINDS: dict[str, tuple[str, ...]] = {
    "orient": ORIENT,
    "exit": EXIT,
    "enter": ENTER,
    "enter_turn": ENTER_TURN,
    "go_through": GO_THROUGH,
    "turn": TURN,
    "pass": PASS,
    "stop": STOP,
}
#: go-through words that only suit a hallway ("walk down the hallway", not "down the kitchen")
_HALLWAY_ONLY = frozenset({"along", "down"})
#: relative frequency of 2, 3, 4 and 5 sentences per instruction
_SENTENCE_WEIGHTS = {1: 1.0, 2: 0.35, 3: 0.4, 4: 0.17, 5: 0.08}
#: joins two clauses of one sentence
CONNECTORS = (" and ", ", then ", " and then ", ", and ", " then ")
#: opens a sentence after the first
OPENERS = ("", "", "", "then ", "next ", "after that ", "now ", "from there ")
TURN_WHERE_DOOR = (" at the doorway", " at the door", " through the doorway", " after the doorway")
TURN_WHERE_HALL = (" in the hallway", " at the end of the hallway", " down the hallway")
REL_WINDOW = (" by the window", " near the window", " under the window", " in front of the window")
REL_NEXT = (" next to {obj}", " beside {obj}", " by {obj}", " near {obj}")
REL_ROOM = (" in {room}",)
#: categories whose material is not worth saying ("the wood painting")
_NO_MATERIAL = frozenset({"painting", "mirror", "plant", "rug", "tv", "table lamp", "floor lamp", "shower"})
#: landmark categories too small or too flat to call out
_NOT_LANDMARKS = frozenset({"table lamp", "towel rack", "laundry basket"})
_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")


@cache
def world_vocab() -> InstructionVocab:
    """The vocabulary of every instruction this module can write (stable across splits)."""
    texts: list[str] = []
    for kind in (*CLAUSE_KINDS.values(), CONNECTORS, OPENERS, TURN_WHERE_DOOR, TURN_WHERE_HALL,
                 REL_WINDOW, REL_NEXT, REL_ROOM):  # fmt: skip
        texts.extend(t.replace("{", " ").replace("}", " ") for t in kind)
    texts.extend(
        [*CATEGORIES, *COLOURS, *MATERIALS, *ROOM_KINDS, *_ORDINALS, "master", "around", "left", "right"]
    )
    texts.extend(str(i) for i in range(10))
    texts.extend(["the", "with", "."])
    return InstructionVocab.build(texts)


# ---- route analysis ------------------------------------------------------------------------


@dataclass(frozen=True)
class RouteFacts:
    """What the writer may know about a route."""

    house: HouseSpec
    grid: NavigableGrid
    #: taut shortest path (N, 3), start first, goal last
    path_xyz: NDArray[np.float64]
    start_yaw_rad: float
    goal_object: FurnitureObject
    #: whether a floor point ``(x, z)`` can be seen from the start (walls only)
    visible_from_start: Callable[[tuple[float, float]], bool]


@dataclass(frozen=True)
class _Event:
    arc_m: float
    kind: str
    slots: dict[str, str] = field(default_factory=dict)
    #: lower numbers survive when a route has too many events
    priority: int = 0


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _yaw(dx: float, dz: float) -> float:
    return math.atan2(-dx, -dz)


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
    headings = [_yaw(float(d[0]), float(d[2])) for d in seg]
    arcs = np.concatenate([[0.0], np.cumsum(lengths)])
    raw = [(float(arcs[i]), _wrap(headings[i] - headings[i - 1])) for i in range(1, len(headings))]
    merged: list[list[float]] = []
    for arc, ang in raw:
        if merged and arc - merged[-1][0] < merge_m and np.sign(ang) == np.sign(merged[-1][1]):
            merged[-1][1] += ang
        else:
            merged.append([arc, ang])
    return [(a, g) for a, g in merged if abs(g) >= math.radians(min_turn_deg)]


class _Namer:
    """Noun phrases for rooms and objects that tell them apart in this house."""

    def __init__(self, house: HouseSpec, rng: np.random.Generator) -> None:
        self.house = house
        self.rng = rng

    def room(self, index: int) -> str:
        room = self.house.rooms[index]
        same_kind = [r for r in self.house.rooms if r.kind == room.kind]
        if len(same_kind) == 1:
            return f"the {room.kind}"
        if room.name == "master bedroom":
            return "the master bedroom"
        feature = self._distinctive(room, same_kind)
        return f"the {room.kind} with {feature}" if feature else f"the {room.name}"

    def _distinctive(self, room: Room, same_kind: list[Room]) -> str | None:
        others = {
            (o.colour, o.category)
            for r in same_kind
            if r.index != room.index
            for o in self.house.objects_in(r.index)
        }
        cands = [
            o for o in self.house.objects_in(room.index) if o.blocks and (o.colour, o.category) not in others
        ]
        if not cands:
            return None
        best = max(cands, key=lambda o: o.size[0] * o.size[2])
        return f"the {best.colour} {best.category}"

    def obj(self, obj: FurnitureObject, with_colour: bool = True) -> str:
        if with_colour and obj.category not in _NO_MATERIAL and self.rng.random() < 0.25:
            return f"the {obj.colour} {obj.material} {obj.category}"
        return f"the {obj.colour} {obj.category}" if with_colour else f"the {obj.category}"


def _footprint_distance(obj: FurnitureObject, pts_xz: NDArray[np.float64]) -> NDArray[np.float64]:
    x0, z0, x1, z1 = obj.footprint()
    dx = np.maximum(np.maximum(x0 - pts_xz[:, 0], pts_xz[:, 0] - x1), 0.0)
    dz = np.maximum(np.maximum(z0 - pts_xz[:, 1], pts_xz[:, 1] - z1), 0.0)
    out: NDArray[np.float64] = np.hypot(dx, dz)
    return out


def _landmarks(
    facts: RouteFacts,
    dense: NDArray[np.float64],
    arcs: NDArray[np.float64],
    rng: np.random.Generator,
    namer: _Namer,
    visited: set[int],
) -> list[_Event]:
    total = float(arcs[-1])
    pts = dense[:, [0, 2]]
    cands: list[tuple[bool, float, float, FurnitureObject, str]] = []
    for obj in facts.house.objects:
        if obj.id == facts.goal_object.id or obj.room not in visited or obj.category in _NOT_LANDMARKS:
            continue
        if obj.position[1] - obj.size[1] / 2.0 > 0.05 and obj.size[1] < 0.3:
            continue  # small things on other furniture
        d = _footprint_distance(obj, pts)
        i = int(np.argmin(d))
        if d[i] > 1.0 or not 1.0 <= arcs[i] <= total - 2.0:
            continue
        same = [o for o in facts.house.objects_in(obj.room) if o.category == obj.category]
        if len(same) > 1 and sum(o.colour == obj.colour for o in same) > 1:
            continue  # cannot be named apart
        j = min(i + 1, len(dense) - 1)
        h = dense[j] - dense[max(j - 1, 0)]
        left_vec = np.array([h[2], -h[0]])  # forward (hx, hz) turned +90 deg of yaw: (hz, -hx)
        side = (
            "left"
            if float(np.dot(np.array([obj.position[0], obj.position[2]]) - pts[i], left_vec)) > 0
            else "right"
        )
        hidden = not facts.visible_from_start((obj.position[0], obj.position[2]))
        cands.append((not hidden, float(rng.random()), float(arcs[i]), obj, side))
    cands.sort(key=lambda c: (c[0], c[1]))
    chosen: list[_Event] = []
    for _, _, arc, obj, side in cands:
        if len(chosen) == 2:
            break
        if all(abs(arc - e.arc_m) >= 1.5 for e in chosen):
            colour = len([o for o in facts.house.objects_in(obj.room) if o.category == obj.category]) > 1
            name = namer.obj(obj, with_colour=colour or rng.random() < 0.6)
            chosen.append(_Event(arc, "pass", {"obj": name, "side": side}, priority=3))
    return chosen


def _goal_relation(facts: RouteFacts, namer: _Namer, rng: np.random.Generator) -> str:
    goal = facts.goal_object
    x0, z0, x1, z1 = goal.footprint()
    for w in facts.house.windows:
        if w.room != goal.room:
            continue
        dx = max(x0 - w.position[0], w.position[0] - x1, 0.0)
        dz = max(z0 - w.position[1], w.position[1] - z1, 0.0)
        if math.hypot(dx, dz) <= 1.2:
            return str(rng.choice(REL_WINDOW))
    pts = np.array([[goal.position[0], goal.position[2]]])
    near = [
        (float(_footprint_distance(o, pts)[0]), o)
        for o in facts.house.objects_in(goal.room)
        if o.id != goal.id and o.category != goal.category and o.category not in _NOT_LANDMARKS and o.blocks
    ]
    near = [(d, o) for d, o in near if d - max(goal.size[0], goal.size[2]) / 2.0 <= 1.0]
    if near and rng.random() < 0.8:
        _, other = min(near, key=lambda t: t[0])
        return str(rng.choice(REL_NEXT)).format(obj=namer.obj(other, with_colour=rng.random() < 0.5))
    return str(rng.choice(REL_ROOM)).format(room=namer.room(goal.room))


def route_events(facts: RouteFacts, rng: np.random.Generator) -> list[_Event]:
    """The route's events in path order (see the module docstring)."""
    namer = _Namer(facts.house, rng)
    path = facts.path_xyz
    dense, arcs = densify(path, 0.1)
    rooms = [facts.grid.room_at(float(p[0]), float(p[2])) for p in dense]
    runs = room_runs(rooms, arcs)
    events: list[_Event] = []
    first = path[min(1, len(path) - 1)] - path[0]
    d0 = _wrap(_yaw(float(first[0]), float(first[2])) - facts.start_yaw_rad)
    if abs(d0) > math.radians(135):
        events.append(_Event(0.0, "orient", {"turn": "around"}, priority=1))
    elif abs(d0) > math.radians(50):
        events.append(_Event(0.0, "orient", {"turn": "left" if d0 > 0 else "right"}, priority=1))
    transitions = [(runs[i][2], runs[i + 1][0]) for i in range(len(runs) - 1)]
    turns = path_turns(path)
    used_turns: set[int] = set()
    kinds = {r.index: r.kind for r in facts.house.rooms}
    if len(runs) > 1:
        start_room = runs[0][0]
        if kinds[start_room] == "hallway":
            events.append(
                _Event(0.0, "go_through", {"room": namer.room(start_room), "hallway": "yes"}, priority=2)
            )
        else:
            events.append(
                _Event(max(0.01, runs[0][2] - 1.05), "exit", {"room": namer.room(start_room)}, priority=0)
            )
    for k, (arc, room) in enumerate(transitions):
        last = k == len(transitions) - 1
        turn_i = next(
            (i for i, (ta, _) in enumerate(turns) if -1.2 <= arc - ta <= 0.6 and i not in used_turns), None
        )
        if turn_i is not None and (last or kinds[room] != "hallway"):
            used_turns.add(turn_i)
            direction = "left" if turns[turn_i][1] > 0 else "right"
            events.append(_Event(arc, "enter_turn", {"dir": direction, "room": namer.room(room)}, priority=0))
        elif last:
            events.append(_Event(arc, "enter", {"room": namer.room(room)}, priority=0))
        else:
            hall = {"hallway": "yes"} if kinds[room] == "hallway" else {}
            events.append(_Event(arc + 0.1, "go_through", {"room": namer.room(room), **hall}, priority=2))
    for i, (arc, ang) in enumerate(turns):
        if i in used_turns or arc < 1.0:
            continue
        near_door = any(abs(arc - ta) <= 1.0 for ta, _ in transitions)
        room_here = rooms[int(np.searchsorted(arcs, arc).clip(0, len(rooms) - 1))]
        if near_door:
            where = str(rng.choice(TURN_WHERE_DOOR))
        elif room_here >= 0 and kinds[room_here] == "hallway":
            where = str(rng.choice(TURN_WHERE_HALL))
        else:
            where = ""
        events.append(
            _Event(arc, "turn", {"dir": "left" if ang > 0 else "right", "where": where}, priority=1)
        )
    visited = {r for r, _, _ in runs}
    events.extend(_landmarks(facts, dense, arcs, rng, namer, visited))
    stop_obj = namer.obj(facts.goal_object)
    events.append(
        _Event(float(arcs[-1]) + 1.0, "stop", {"obj": stop_obj, "rel": _goal_relation(facts, namer, rng)})
    )
    events.sort(key=lambda e: e.arc_m)
    return events


# ---- writing -------------------------------------------------------------------------------


def _first_word(text: str) -> str:
    return text.split(" ", 1)[0]


def _preposition_before(template: str, slot: str) -> str:
    head = template.split(slot, 1)[0].split()
    return head[-1] if head else ""


def _clause(event: _Event, rng: np.random.Generator, previous: str | None) -> str:
    """One phrasing of ``event``; avoids opening with the previous clause's first word and
    repeating the goal relation's preposition ("by the bed by the window")."""
    options = CLAUSE_KINDS[event.kind]
    if event.kind == "go_through" and not event.slots.get("hallway"):
        options = tuple(t for t in options if not any(w in t.split() for w in _HALLWAY_ONLY))
    rel_word = _first_word(event.slots.get("rel", "").strip())
    for _ in range(8):
        template = str(rng.choice(options))
        if previous is not None and _first_word(template) == _first_word(previous):
            continue
        if rel_word and _preposition_before(template, "{obj}") == rel_word:
            continue
        break
    return template.format(**event.slots)


def _connector(text: str, clause: str, rng: np.random.Generator) -> str:
    """A connector that repeats neither an "and" nor a "then" already in the sentence."""
    has_and = " and " in f" {text} {clause} "
    has_then = " then " in f" {text} ".replace(",", " ")
    options = [c for c in CONNECTORS if not (has_and and "and" in c) and not (has_then and "then" in c)]
    return str(rng.choice(options)) if options else ", after that "


def _sentences(clauses: list[str], rng: np.random.Generator) -> str:
    n = len(clauses)
    # 2-5 sentences, mostly two or three clauses' worth as in R2R; never more sentences than clauses
    choices = [k for k in range(2, 6) if k <= n] or [1]
    weights = np.array([_SENTENCE_WEIGHTS[k] for k in choices])
    n_sent = int(rng.choice(choices, p=weights / weights.sum()))
    sizes = [n // n_sent + (1 if i < n % n_sent else 0) for i in range(n_sent)]
    out: list[str] = []
    used_openers: set[str] = set()
    pos = 0
    for i, size in enumerate(sizes):
        group = clauses[pos : pos + size]
        pos += size
        text = group[0]
        for c in group[1:]:
            connector = _connector(text, c, rng)
            text += connector + c
        if i > 0:
            opener = str(rng.choice(OPENERS))
            if opener and opener in used_openers:
                opener = ""
            used_openers.add(opener)
            text = opener + text
        out.append(text[0].upper() + text[1:] + ".")
    return " ".join(out)


def describe_route(facts: RouteFacts, rng: np.random.Generator, max_clauses: int = 5) -> str:
    """A 2-5 sentence instruction for the route."""
    events = route_events(facts, rng)
    while len(events) > max_clauses:
        worst = max(range(len(events) - 1), key=lambda i: (events[i].priority, events[i].arc_m))
        del events[worst]
    if len(events) < 2:
        events.insert(
            0,
            _Event(
                0.0,
                "go_through",
                {
                    "room": _Namer(facts.house, rng).room(
                        facts.grid.room_at(float(facts.path_xyz[0][0]), float(facts.path_xyz[0][2]))
                    )
                },
            ),
        )
    clauses: list[str] = []
    for e in events:
        clauses.append(_clause(e, rng, clauses[-1] if clauses else None))
    return _sentences(clauses, rng)
