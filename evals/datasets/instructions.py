"""R2R-style instructions written from a route through a generated house, with their segmentation.

The route (a taut shortest path) is read as a sequence of events along its arc length: the turn
needed at the start relative to the agent's initial heading, leaving the start room, walking
through intermediate rooms and hallways, turns at the path's corners (placed at doors, hallway
junctions or the landmark standing at the corner when there is one), landmarks passed or walked
towards (furniture within about a metre of the path, preferring ones that walls hide from the
start), entering the goal room, and a stop next to the goal object with its colour (sometimes its
material) and a relation ("by the window", "next to the bed"). Each event becomes one clause, one
sub-instruction, in one of at least 30 phrasings drawn with the seeded RNG.

Instructions come in three styles drawn per route, as people write them: terse (two or three
short clauses, few landmarks), plain, and landmark-rich (up to six clauses, landmarks passed on a
named side, turns at landmarks). Rooms are not always named ("leave the room", "go into the next
room"). The clauses are joined into one to four sentences. :func:`describe_route` returns the
text with its ground truth: the character span of every sub-instruction (a clause with the
connector or opener that leads into it, as Fine-Grained R2R segments them) and of every landmark
phrase, so that instruction parsers can be scored on generated episodes
(:func:`fgr2r_record`, :func:`lar2r_record`).

Directions: a turn is to the left when the heading's yaw grows (Habitat: +yaw about +y turns the
agent's forward vector ``(-sin yaw, -cos yaw)`` towards its left).
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from evals.datasets.r2r_ce import InstructionVocab
from evals.world.agent import heading_yaw
from evals.world.furniture import CATEGORIES
from evals.world.house import ROOM_KINDS
from evals.world.navigation import NavigableGrid
from evals.world.paths import densify, path_turns, room_runs
from evals.world.spec import COLOURS, MATERIALS, FurnitureObject, HouseSpec, Room
from graph.angles import wrap_angle_rad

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
#: a turn at a corner where a landmark stands; {dir} "left" / "right", {obj}
TURN_AT = (
    "turn {dir} at {obj}",
    "at {obj} turn {dir}",
    "turn {dir} when you reach {obj}",
    "turn {dir} once you reach {obj}",
    "turn {dir} after {obj}",
    "turn {dir} just past {obj}",
    "turn {dir} by {obj}",
    "make a {dir} at {obj}",
    "take a {dir} at {obj}",
    "make a {dir} after {obj}",
    "take a {dir} after {obj}",
    "go {dir} at {obj}",
    "head {dir} at {obj}",
    "hang a {dir} at {obj}",
    "when you get to {obj} turn {dir}",
    "when you reach {obj} go {dir}",
    "once you pass {obj} turn {dir}",
    "after {obj} turn {dir}",
    "after passing {obj} turn {dir}",
    "turn {dir} beside {obj}",
    "turn {dir} next to {obj}",
    "turn {dir} near {obj}",
    "bear {dir} at {obj}",
    "veer {dir} at {obj}",
    "turn {dir} when you see {obj}",
    "turn to the {dir} at {obj}",
    "turn to your {dir} at {obj}",
    "at {obj} make a {dir}",
    "at {obj} take a {dir}",
    "at {obj} go {dir}",
    "by {obj} turn {dir}",
    "turn {dir} as you reach {obj}",
    "turn {dir} in front of {obj}",
)
#: walking towards a landmark on the way; {obj}
TOWARD = (
    "walk toward {obj}",
    "walk towards {obj}",
    "head toward {obj}",
    "head towards {obj}",
    "go toward {obj}",
    "go towards {obj}",
    "move toward {obj}",
    "make your way toward {obj}",
    "make your way over to {obj}",
    "walk over to {obj}",
    "go over to {obj}",
    "head over to {obj}",
    "walk up to {obj}",
    "go up to {obj}",
    "approach {obj}",
    "walk in the direction of {obj}",
    "head in the direction of {obj}",
    "go in the direction of {obj}",
    "aim for {obj}",
    "head for {obj}",
    "walk to {obj}",
    "go to {obj}",
    "continue toward {obj}",
    "keep walking toward {obj}",
    "keep heading toward {obj}",
    "carry on toward {obj}",
    "walk straight toward {obj}",
    "go straight toward {obj}",
    "head straight for {obj}",
    "proceed toward {obj}",
    "move towards {obj}",
)
#: a straight stretch with nothing else to say
STRAIGHT = (
    "walk straight",
    "go straight",
    "walk straight ahead",
    "go straight ahead",
    "head straight",
    "head straight ahead",
    "walk forward",
    "go forward",
    "move forward",
    "keep going straight",
    "keep walking straight",
    "continue straight",
    "continue straight ahead",
    "continue forward",
    "walk ahead",
    "carry on straight",
    "carry straight on",
    "proceed straight",
    "proceed forward",
    "walk forward a few steps",
    "take a few steps forward",
    "walk a few steps ahead",
    "go forward a little",
    "walk on ahead",
    "keep heading straight",
    "head forward",
    "move straight ahead",
    "go on straight",
    "walk straight on",
    "keep straight",
    "stay straight",
)
CLAUSE_KINDS: dict[str, tuple[str, ...]] = {
    "orient": ORIENT,
    "exit": EXIT,
    "enter": ENTER,
    "enter_turn": ENTER_TURN,
    "go_through": GO_THROUGH,
    "turn": TURN,
    "turn_at": TURN_AT,
    "pass": PASS,
    "toward": TOWARD,
    "straight": STRAIGHT,
    "stop": STOP,
}
#: go-through words that only suit a hallway ("walk down the hallway", not "down the kitchen")
_HALLWAY_ONLY = frozenset({"along", "down"})
#: joins two clauses of one sentence
CONNECTORS = (" and ", ", then ", " and then ", ", and ", " then ")
#: opens a sentence after the first
OPENERS = ("", "", "", "then ", "next ", "after that ", "now ", "from there ")
TURN_WHERE_DOOR = (" at the doorway", " at the door", " through the doorway", " after the doorway")
TURN_WHERE_HALL = (" in the hallway", " at the end of the hallway", " down the hallway")
REL_WINDOW = (" by the window", " near the window", " under the window", " in front of the window")
REL_NEXT = (" next to {obj}", " beside {obj}", " by {obj}", " near {obj}")
REL_ROOM = (" in {room}",)
#: what an unnamed room is called: leaving it, and going into or through it
ROOM_HERE = ("the room", "this room")
ROOM_NEXT = ("the next room", "the room ahead", "the room in front of you", "the adjoining room")
HALL_NAMES = ("the hallway", "the hall", "the corridor")
FOYER_NAMES = ("the foyer", "the entryway", "the entrance hall")
SIZE_WORDS = ("large", "small", "big", "larger", "smaller", "bigger")
#: categories whose material is not worth saying ("the wood painting")
_NO_MATERIAL = frozenset({"painting", "mirror", "plant", "rug", "tv", "table lamp", "floor lamp", "shower"})
#: landmark categories too small or too flat to call out
_NOT_LANDMARKS = frozenset({"table lamp", "towel rack", "laundry basket", "rug"})
_ORDINALS = ("first", "second", "third", "fourth", "fifth", "sixth", "seventh", "eighth", "ninth")
#: nouns of the phrasings themselves that name landmarks ("through the doorway")
_TEMPLATE_LANDMARKS = re.compile(r"\b(?:the|your) (?:doorway|door|window|hallway|hall|corridor)\b")

Style = Literal["terse", "plain", "rich"]


@dataclass(frozen=True)
class StyleRule:
    """How one style writes: clause budget, landmarks, how often rooms are named, sentences."""

    weight: float
    clauses: tuple[int, int]
    landmarks: tuple[int, int]
    #: chance that an intermediate room (or the start room) is named rather than "the room"
    name_room: float
    #: chance that the goal gets a relation ("by the window")
    relation: float
    #: chance that a pass clause says on which side the landmark is
    side: float
    #: longest phrasing (words without its slots) the style uses
    max_template_words: int
    sentences: tuple[int, int]


#: the three styles; weights and sizes set (on train houses) so that the mean instruction has
#: about 27 words and 3.7 sub-instructions, as R2R (26.5 words on val_seen) and its Fine-Grained
#: segmentation (3.7) have
STYLES: dict[Style, StyleRule] = {
    "terse": StyleRule(0.3, (2, 3), (0, 1), 0.6, 0.35, 0.2, 3, (1, 2)),
    "plain": StyleRule(0.45, (3, 5), (0, 2), 0.7, 0.6, 0.4, 5, (2, 3)),
    "rich": StyleRule(0.25, (4, 6), (1, 3), 0.85, 0.9, 0.7, 9, (2, 4)),
}


@cache
def world_vocab() -> InstructionVocab:
    """The vocabulary of every instruction this module can write (stable across splits)."""
    texts: list[str] = []
    for kind in (*CLAUSE_KINDS.values(), CONNECTORS, OPENERS, TURN_WHERE_DOOR, TURN_WHERE_HALL,
                 REL_WINDOW, REL_NEXT, REL_ROOM, ROOM_HERE, ROOM_NEXT, HALL_NAMES, FOYER_NAMES,
                 SIZE_WORDS):  # fmt: skip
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


class _Namer:
    """Noun phrases for rooms and objects that tell them apart in this house."""

    def __init__(self, house: HouseSpec, rng: np.random.Generator, name_room: float = 1.0) -> None:
        self.house = house
        self.rng = rng
        self.name_room = name_room
        #: rooms named so far, in order
        self.mentioned: list[int] = []
        #: the goal object, never used to name a room
        self.goal_id = -1

    def room(self, index: int) -> str:
        name = self._room(index)
        self.mentioned.append(index)
        return name

    def _room(self, index: int) -> str:
        room = self.house.rooms[index]
        if room.kind == "hallway":
            return str(self.rng.choice(HALL_NAMES))
        if room.kind == "entryway" and room.name == "foyer":
            return str(self.rng.choice(FOYER_NAMES))
        same_kind = [r for r in self.house.rooms if r.kind == room.kind]
        if len(same_kind) == 1:
            return f"the {room.kind}"
        if room.name == "master bedroom":
            return "the master bedroom"
        if len(same_kind) == 2:
            other = next(r for r in same_kind if r.index != room.index)
            if other.index in self.mentioned and other.name != "master bedroom":
                return f"the other {room.kind}"
            ratio = room.area_m2 / other.area_m2
            if ratio >= 1.25 or ratio <= 0.8:
                big = ratio > 1.0
                word = str(self.rng.choice(SIZE_WORDS[(0 if big else 1) :: 2]))
                return f"the {word} {room.kind}"
        feature = self._distinctive(room, same_kind)
        return f"the {room.kind} with {feature}" if feature else f"the {room.kind}"

    def room_or_generic(self, index: int, generic: Sequence[str]) -> str:
        """The room's name, or (with chance ``1 - name_room``) an unnamed "the room"."""
        if self.rng.random() < self.name_room:
            return self.room(index)
        if self.house.rooms[index].kind == "hallway":
            return str(self.rng.choice(HALL_NAMES))
        return str(self.rng.choice(generic))

    def _distinctive(self, room: Room, same_kind: list[Room]) -> str | None:
        """The largest piece of furniture no other room of the kind has in that colour (never the
        goal: "the bedroom with the red bed ... stop by the red bed" gives the stop away twice)."""
        others = {
            (o.colour, o.category)
            for r in same_kind
            if r.index != room.index
            for o in self.house.objects_in(r.index)
        }
        cands = [
            o
            for o in self.house.objects_in(room.index)
            if o.blocks and (o.colour, o.category) not in others and o.id != self.goal_id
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


def _nameable(house: HouseSpec, obj: FurnitureObject) -> tuple[bool, bool]:
    """(can be named apart in its room, needs its colour to be)."""
    same = [o for o in house.objects_in(obj.room) if o.category == obj.category]
    if len(same) > 1 and sum(o.colour == obj.colour for o in same) > 1:
        return False, True
    return True, len(same) > 1


def _landmark_objects(facts: RouteFacts, visited: set[int]) -> list[FurnitureObject]:
    out = []
    for obj in facts.house.objects:
        if obj.id == facts.goal_object.id or obj.room not in visited or obj.category in _NOT_LANDMARKS:
            continue
        if obj.position[1] - obj.size[1] / 2.0 > 0.05 and obj.size[1] < 0.3:
            continue  # small things on other furniture
        if _nameable(facts.house, obj)[0]:
            out.append(obj)
    return out


def _landmarks(
    facts: RouteFacts,
    dense: NDArray[np.float64],
    arcs: NDArray[np.float64],
    rng: np.random.Generator,
    namer: _Namer,
    objects: list[FurnitureObject],
    rule: StyleRule,
    busy: list[float],
) -> list[_Event]:
    """Landmarks passed (or walked towards) along the way, away from the arcs in ``busy``."""
    total = float(arcs[-1])
    pts = dense[:, [0, 2]]
    cands: list[tuple[bool, float, float, FurnitureObject, str, bool]] = []
    for obj in objects:
        d = _footprint_distance(obj, pts)
        i = int(np.argmin(d))
        if d[i] > 1.0 or not 1.0 <= arcs[i] <= total - 2.0:
            continue
        j = min(i + 1, len(dense) - 1)
        h = dense[j] - dense[max(j - 1, 0)]
        left_vec = np.array([h[2], -h[0]])  # forward (hx, hz) turned +90 deg of yaw: (hz, -hx)
        rel = np.array([obj.position[0], obj.position[2]]) - pts[i]
        side = "left" if float(np.dot(rel, left_vec)) > 0 else "right"
        # ahead: the path runs at it (the object lies close to the path's direction at its nearest point)
        ahead = float(np.dot(rel, h[[0, 2]])) > 0.5 * float(np.linalg.norm(rel)) * float(
            np.linalg.norm(h[[0, 2]])
        )
        hidden = not facts.visible_from_start((obj.position[0], obj.position[2]))
        cands.append((not hidden, float(rng.random()), float(arcs[i]), obj, side, ahead))
    cands.sort(key=lambda c: (c[0], c[1]))
    want = int(rng.integers(rule.landmarks[0], rule.landmarks[1] + 1))
    chosen: list[_Event] = []
    for _, _, arc, obj, side, ahead in cands:
        if len(chosen) >= want:
            break
        if all(abs(arc - a) >= 1.5 for a in [*busy, *(e.arc_m for e in chosen)]):
            colour = _nameable(facts.house, obj)[1]
            name = namer.obj(obj, with_colour=colour or rng.random() < 0.6)
            kind = "toward" if ahead and rng.random() < 0.5 else "pass"
            slots = {"obj": name, "side": side if rng.random() < rule.side else ""}
            chosen.append(_Event(arc, kind, slots, priority=3))
    return chosen


def _corner_landmark(
    facts: RouteFacts, objects: list[FurnitureObject], corner_xz: NDArray[np.float64], namer: _Namer,
    rng: np.random.Generator,
) -> str | None:  # fmt: skip
    """A landmark standing at a corner of the path (within 1.2 m), named, or None."""
    near = [(float(_footprint_distance(o, corner_xz[None, :])[0]), o) for o in objects if o.blocks]
    near = [(d, o) for d, o in near if d <= 1.2]
    if not near:
        return None
    _, obj = min(near, key=lambda t: t[0])
    return namer.obj(obj, with_colour=_nameable(facts.house, obj)[1] or rng.random() < 0.5)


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
    if namer.mentioned and namer.mentioned[-1] == goal.room:
        return ""  # the room was just named
    return str(rng.choice(REL_ROOM)).format(room=namer.room(goal.room))


def draw_style(rng: np.random.Generator) -> Style:
    names = list(STYLES)
    weights = np.array([STYLES[s].weight for s in names])
    return names[int(rng.choice(len(names), p=weights / weights.sum()))]


def route_events(facts: RouteFacts, rng: np.random.Generator, style: Style = "plain") -> list[_Event]:
    """The route's events in path order (see the module docstring)."""
    rule = STYLES[style]
    namer = _Namer(facts.house, rng, rule.name_room)
    namer.goal_id = facts.goal_object.id
    path = facts.path_xyz
    dense, arcs = densify(path, 0.1)
    rooms = [facts.grid.room_at(float(p[0]), float(p[2])) for p in dense]
    runs = room_runs(rooms, arcs)
    events: list[_Event] = []
    first = path[min(1, len(path) - 1)] - path[0]
    d0 = wrap_angle_rad(heading_yaw(float(first[0]), float(first[2])) - facts.start_yaw_rad)
    if abs(d0) > math.radians(135):
        events.append(_Event(0.0, "orient", {"turn": "around"}, priority=1))
    elif abs(d0) > math.radians(50):
        events.append(_Event(0.0, "orient", {"turn": "left" if d0 > 0 else "right"}, priority=1))
    transitions = [(runs[i][2], runs[i + 1][0]) for i in range(len(runs) - 1)]
    turns = path_turns(path)
    used_turns: set[int] = set()
    kinds = {r.index: r.kind for r in facts.house.rooms}
    visited = {r for r, _, _ in runs}
    objects = _landmark_objects(facts, visited)
    if len(runs) > 1:
        start_room = runs[0][0]
        if kinds[start_room] == "hallway":
            events.append(
                _Event(0.0, "go_through", {"room": namer.room(start_room), "hallway": "yes"}, priority=2)
            )
        else:
            name = namer.room_or_generic(start_room, ROOM_HERE)
            events.append(_Event(max(0.01, runs[0][2] - 1.05), "exit", {"room": name}, priority=0))
    elif np.linalg.norm(path[-1] - path[0]) > 3.0:
        events.append(_Event(0.02, "straight", {}, priority=4))
    for k, (arc, room) in enumerate(transitions):
        last = k == len(transitions) - 1
        turn_i = next(
            (i for i, (ta, _) in enumerate(turns) if -1.2 <= arc - ta <= 0.6 and i not in used_turns), None
        )
        # the goal room is named more often than rooms on the way
        name = namer.room(room) if last and rng.random() < 0.8 else namer.room_or_generic(room, ROOM_NEXT)
        # entering the goal room outlives every other event but the stop
        prio = -1 if last else 0
        if turn_i is not None and (last or kinds[room] != "hallway"):
            used_turns.add(turn_i)
            direction = "left" if turns[turn_i][1] > 0 else "right"
            events.append(_Event(arc, "enter_turn", {"dir": direction, "room": name}, priority=prio))
        elif last:
            events.append(_Event(arc, "enter", {"room": name}, priority=prio))
        else:
            hall = {"hallway": "yes"} if kinds[room] == "hallway" else {}
            events.append(_Event(arc + 0.1, "go_through", {"room": name, **hall}, priority=2))
    for i, (arc, ang) in enumerate(turns):
        if i in used_turns or arc < 1.0:
            continue
        direction = "left" if ang > 0 else "right"
        corner = path[
            1 + int(np.searchsorted(np.cumsum(np.linalg.norm(np.diff(path, axis=0), axis=1)), arc - 1e-6))
        ]
        at = _corner_landmark(facts, objects, np.array([corner[0], corner[2]]), namer, rng)
        if at is not None and rng.random() < 0.6:
            events.append(_Event(arc, "turn_at", {"dir": direction, "obj": at}, priority=1))
            continue
        near_door = any(abs(arc - ta) <= 1.0 for ta, _ in transitions)
        room_here = rooms[int(np.searchsorted(arcs, arc).clip(0, len(rooms) - 1))]
        if near_door:
            where = str(rng.choice(TURN_WHERE_DOOR))
        elif room_here >= 0 and kinds[room_here] == "hallway":
            where = str(rng.choice(TURN_WHERE_HALL))
        else:
            where = ""
        events.append(_Event(arc, "turn", {"dir": direction, "where": where}, priority=1))
    events.extend(_landmarks(facts, dense, arcs, rng, namer, objects, rule, [e.arc_m for e in events]))
    stop_obj = namer.obj(facts.goal_object)
    rel = _goal_relation(facts, namer, rng) if rng.random() < rule.relation else ""
    events.append(_Event(float(arcs[-1]) + 1.0, "stop", {"obj": stop_obj, "rel": rel}))
    events.sort(key=lambda e: e.arc_m)
    return events


# ---- writing -------------------------------------------------------------------------------


@dataclass(frozen=True)
class WrittenInstruction:
    """An instruction with its ground truth: sub-instruction and landmark character spans."""

    text: str
    #: ``(start, end)`` of each sub-instruction (its clause with the connector leading into it)
    sub_instructions: tuple[tuple[int, int], ...]
    #: ``(start, end)`` of each landmark phrase (objects, rooms, doors, windows), in text order
    landmarks: tuple[tuple[int, int], ...]
    style: Style

    def sub_texts(self) -> list[str]:
        return [self.text[a:b] for a, b in self.sub_instructions]


def _first_word(text: str) -> str:
    return text.split(" ", 1)[0]


def _preposition_before(template: str, slot: str) -> str:
    head = template.split(slot, 1)[0].split()
    return head[-1] if head else ""


def _template_words(template: str) -> int:
    return len([w for w in template.split() if "{" not in w])


def _clause(event: _Event, rng: np.random.Generator, previous: str | None, rule: StyleRule) -> str:
    """One phrasing of ``event``; avoids opening with the previous clause's first word and
    repeating the goal relation's preposition ("by the bed by the window")."""
    options = CLAUSE_KINDS[event.kind]
    if event.kind == "go_through" and not event.slots.get("hallway"):
        options = tuple(t for t in options if not any(w in t.split() for w in _HALLWAY_ONLY))
    if event.kind == "pass":
        with_side = bool(event.slots.get("side"))
        options = tuple(t for t in options if ("{side}" in t) == with_side)
    short = tuple(t for t in options if _template_words(t) <= rule.max_template_words)
    options = short or options
    rel_word = _first_word(event.slots.get("rel", "").strip())
    template = str(rng.choice(options))
    for _ in range(8):
        if previous is not None and _first_word(template) == _first_word(previous):
            template = str(rng.choice(options))
            continue
        if rel_word and _preposition_before(template, "{obj}") == rel_word:
            template = str(rng.choice(options))
            continue
        break
    return template.format(**event.slots)


def _connector(text: str, clause: str, rng: np.random.Generator) -> str:
    """A connector that repeats neither an "and" nor a "then" already in the sentence."""
    has_and = " and " in f" {text} {clause} "
    has_then = " then " in f" {text} ".replace(",", " ")
    options = [c for c in CONNECTORS if not (has_and and "and" in c) and not (has_then and "then" in c)]
    return str(rng.choice(options)) if options else ", after that "


def _sentences(
    clauses: list[str], rng: np.random.Generator, rule: StyleRule
) -> tuple[str, list[tuple[int, int]]]:
    """The clauses joined into sentences, and each clause's span (with its connector or opener)."""
    n = len(clauses)
    lo, hi = rule.sentences
    n_sent = int(rng.integers(min(lo, n), min(hi, n) + 1))
    sizes = [n // n_sent + (1 if i < n % n_sent else 0) for i in range(n_sent)]
    text = ""
    spans: list[tuple[int, int]] = []
    used_openers: set[str] = set()
    pos = 0
    for i, size in enumerate(sizes):
        group = clauses[pos : pos + size]
        pos += size
        if i > 0:
            text += " "
        sentence_start = len(text)
        opener = ""
        if i > 0:
            opener = str(rng.choice(OPENERS))
            if opener and opener in used_openers:
                opener = ""
            used_openers.add(opener)
        sentence = opener + group[0]
        spans.append((sentence_start, sentence_start + len(sentence)))
        for c in group[1:]:
            connector = _connector(sentence, c, rng)
            lead = len(connector) - len(connector.lstrip(" ,"))
            start = sentence_start + len(sentence) + lead
            sentence += connector + c
            spans.append((start, sentence_start + len(sentence)))
        text += sentence[0].upper() + sentence[1:] + "."
    return text, spans


def _landmark_spans(text: str, phrases: Sequence[str]) -> list[tuple[int, int]]:
    lower = text.lower()
    found: set[tuple[int, int]] = set()
    for phrase in sorted(set(phrases), key=len, reverse=True):
        for m in re.finditer(r"\b" + re.escape(phrase) + r"\b", lower):
            if not any(a <= m.start() and m.end() <= b for a, b in found):
                found.add((m.start(), m.end()))
    for m in _TEMPLATE_LANDMARKS.finditer(lower):
        if not any(a < m.end() and m.start() < b for a, b in found):
            found.add((m.start(), m.end()))
    return sorted(found)


def _slot_phrases(event: _Event) -> list[str]:
    out = [v for k, v in event.slots.items() if k in ("obj", "room")]
    rel = event.slots.get("rel", "")
    for word in ("the ",):
        if word in rel:
            out.append(rel[rel.index(word) :])
    return out


def describe_route(
    facts: RouteFacts, rng: np.random.Generator, style: Style | None = None
) -> WrittenInstruction:
    """An instruction for the route in ``style`` (drawn when None), with its segmentation."""
    style = style if style is not None else draw_style(rng)
    rule = STYLES[style]
    events = route_events(facts, rng, style)
    budget = int(rng.integers(rule.clauses[0], rule.clauses[1] + 1))
    while len(events) > budget:
        worst = max(range(len(events) - 1), key=lambda i: (events[i].priority, events[i].arc_m))
        del events[worst]
    if len(events) < 2:
        room = facts.grid.room_at(float(facts.path_xyz[0][0]), float(facts.path_xyz[0][2]))
        slots = {"room": _Namer(facts.house, rng).room(room)}
        if facts.house.rooms[room].kind == "hallway":
            slots["hallway"] = "yes"
        events.insert(0, _Event(0.0, "go_through", slots))
    clauses: list[str] = []
    for e in events:
        clauses.append(_clause(e, rng, clauses[-1] if clauses else None, rule))
    text, spans = _sentences(clauses, rng, rule)
    phrases = [p for e in events for p in _slot_phrases(e)]
    return WrittenInstruction(text, tuple(spans), tuple(_landmark_spans(text, phrases)), style)


# ---- ground truth in the Fine-Grained R2R and LAR2R formats ---------------------------------

_WORD = re.compile(r"\w+")
_TOKEN = re.compile(r"\w+|[^\w\s]")


def fgr2r_record(path_id: int, written: Sequence[WrittenInstruction]) -> dict[str, Any]:
    """One record of a Fine-Grained R2R file (``instructions`` and ``new_instructions``, the
    sub-instructions as lower-case word lists in a Python-literal string, as FGR2R stores them)."""
    segs = []
    for w in written:
        bounds = [a for a, _ in w.sub_instructions] + [len(w.text)]
        segs.append([_WORD.findall(w.text[a:b].lower()) for a, b in itertools.pairwise(bounds)])
    return {
        "path_id": int(path_id),
        "instructions": [w.text for w in written],
        "new_instructions": repr(segs),
    }


def lar2r_record(written: Sequence[WrittenInstruction]) -> dict[str, Any]:
    """One entry of an LAR2R file: per instruction index, the ``\\w+|[^\\w\\s]`` token indices
    inside landmark phrases (one pseudo viewpoint ``"route"`` holds them all)."""
    view: dict[str, dict[str, list[int]]] = {}
    for k, w in enumerate(written):
        tokens = [(m.start(), m.end()) for m in _TOKEN.finditer(w.text)]
        marked = [i for i, (a, b) in enumerate(tokens) if any(s < b and a < e for s, e in w.landmarks)]
        view[str(k)] = {"landmark": marked}
    return {"id": 0, "route": view}
