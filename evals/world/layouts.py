"""Floor plans of the generated houses: layout families drawn as room boxes and the links between them.

A :class:`Plan` is a list of axis-aligned room boxes that tile the house without overlapping (the
outline need not be a rectangle) and a list of links, each a pair of rooms that share a wall and
get an opening in it: a single door, a double door, or a wide open archway (open plans). Families
(:data:`LAYOUT_FAMILIES`):

- ``corridor``: one straight hallway across the whole house, public rooms on one side and private
  rooms on the other (the only layout of generator version 2);
- ``branching``: an L- or T-shaped hallway (a main arm and a branch at right angles to it) with a
  block of rooms across the end of the main arm;
- ``open_plan``: no hallway; living room, dining room and kitchen form one space joined by wide
  openings, and the bedrooms, bathrooms and office open off it;
- ``through_rooms``: rooms reached through rooms: the kitchen only through the dining room, an
  en-suite bathroom inside a bedroom, a walk-through office before a bedroom; sometimes a short hall;
- ``foyer``: a central entrance hall with the front door; rooms open off it on three sides.

The family of a house follows from its seed (:func:`family_for_seed`, stratified over blocks of five
seeds).

Every plan is checked before it is used (:func:`plan_problems`): each link's rooms share at least
:data:`MIN_DOOR_SPAN_M` of wall, every room is reachable from the entrance through links, rooms
have plausible sizes. :func:`draw_plan` then applies a random symmetry of the rectangle (mirror in
x, mirror in z, transpose) and moves the plan's corner to the origin, so a family comes in every
orientation. Frames: ``x`` east (map column), ``z`` south (map row), metres, every coordinate
rounded to 1 mm.
"""

from __future__ import annotations

import itertools
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal, get_args

import numpy as np

RoomKind = Literal[
    "bedroom",
    "bathroom",
    "kitchen",
    "living room",
    "dining room",
    "office",
    "hallway",
    "laundry room",
    "entryway",
]
ROOM_KINDS: tuple[RoomKind, ...] = get_args(RoomKind)
LayoutFamily = Literal["corridor", "branching", "open_plan", "through_rooms", "foyer"]
LAYOUT_FAMILIES: tuple[LayoutFamily, ...] = get_args(LayoutFamily)


def family_for_seed(seed: int) -> LayoutFamily:
    """The layout family of house ``seed``: stratified, so that every block of five consecutive
    seeds (0-4, 5-9, ...) holds each family once, in an order drawn from the block's own stream.
    Any run of houses from the start of a split (its first seed is a multiple of five) is then
    spread evenly over the families instead of by the luck of independent draws."""
    block, slot = divmod(int(seed), len(LAYOUT_FAMILIES))
    order = np.random.Generator(np.random.PCG64([block, 0x1A7])).permutation(len(LAYOUT_FAMILIES))
    return LAYOUT_FAMILIES[int(order[slot])]


LinkStyle = Literal["door", "double", "open"]

#: a link needs a single door (0.9 m) with 0.3 m of wall on either side (wall half-thickness + 0.25 m),
#: and 2 cm to spare for rounding
MIN_DOOR_SPAN_M = 1.52
#: the largest room a plan may hold (an open-plan living room), square metres
MAX_ROOM_AREA_M2 = 42.0
#: the narrowest side a room of each kind may have (a bed, a sofa, a dining table must fit), metres
MIN_ROOM_SIDE_M: dict[RoomKind, float] = {
    "bedroom": 2.7,
    "bathroom": 1.8,
    "kitchen": 2.4,
    "living room": 3.2,
    "dining room": 2.6,
    "office": 2.2,
    "hallway": 1.3,
    "laundry room": 1.8,
    "entryway": 1.8,
}
_EPS = 1e-6

#: room width (along its row) ranges per kind, metres
WIDTH_RANGE: dict[RoomKind, tuple[float, float]] = {
    "bedroom": (3.2, 4.4),
    "bathroom": (2.2, 2.8),
    "kitchen": (3.0, 4.0),
    "living room": (4.4, 6.0),
    "dining room": (3.2, 4.2),
    "office": (2.8, 3.6),
    "laundry room": (2.0, 2.6),
    "entryway": (2.2, 2.8),
    "hallway": (1.3, 1.6),
}
PUBLIC_KINDS: tuple[RoomKind, ...] = ("entryway", "living room", "dining room", "kitchen", "laundry room")
#: kinds that get a double door onto a hallway or foyer most of the time
WIDE_KINDS: tuple[RoomKind, ...] = ("living room", "dining room", "entryway")


def r3(v: float) -> float:
    """Rounds to 1 mm so that plans (and the JSON) are identical across platforms."""
    return round(float(v), 3)


class Rng:
    """Thin wrapper over numpy's PCG64 with the few draws the generator needs."""

    def __init__(self, seed: int) -> None:
        self._g = np.random.Generator(np.random.PCG64(seed))

    def uniform(self, lo: float, hi: float) -> float:
        return float(self._g.uniform(lo, hi))

    def integers(self, lo: int, hi_inclusive: int) -> int:
        return int(self._g.integers(lo, hi_inclusive + 1))

    def choice(self, items: Sequence[str]) -> str:
        return items[int(self._g.integers(0, len(items)))]

    def chance(self, p: float) -> bool:
        return bool(self._g.uniform() < p)

    def shuffled(self, items: Sequence[RoomKind]) -> list[RoomKind]:
        order = self._g.permutation(len(items))
        return [items[int(i)] for i in order]


@dataclass
class PlanRoom:
    """A room box ``[x0, x1] x [z0, z1]`` between wall centre lines."""

    kind: RoomKind
    x0: float
    z0: float
    x1: float
    z1: float
    #: a name other than the kind's ("foyer" for the central entryway)
    name: str | None = None

    @property
    def width(self) -> float:
        return self.x1 - self.x0

    @property
    def depth(self) -> float:
        return self.z1 - self.z0


@dataclass(frozen=True)
class SharedWall:
    """The wall two rooms share: it runs along ``axis`` at ``const`` from ``lo`` to ``hi``.

    ``axis`` is the direction of the wall (``"x"``: a wall of constant ``z``), as for a door.
    """

    axis: Literal["x", "z"]
    const: float
    lo: float
    hi: float

    @property
    def length(self) -> float:
        return self.hi - self.lo


def shared_wall(a: PlanRoom, b: PlanRoom) -> SharedWall | None:
    """The wall segment rooms ``a`` and ``b`` have in common, or None when they do not touch along a wall."""
    for const, touch in ((a.x1, abs(a.x1 - b.x0) < _EPS), (a.x0, abs(b.x1 - a.x0) < _EPS)):
        if touch:
            lo, hi = max(a.z0, b.z0), min(a.z1, b.z1)
            if hi - lo > _EPS:
                return SharedWall("z", const, lo, hi)
    for const, touch in ((a.z1, abs(a.z1 - b.z0) < _EPS), (a.z0, abs(b.z1 - a.z0) < _EPS)):
        if touch:
            lo, hi = max(a.x0, b.x0), min(a.x1, b.x1)
            if hi - lo > _EPS:
                return SharedWall("x", const, lo, hi)
    return None


@dataclass
class Plan:
    family: LayoutFamily
    rooms: list[PlanRoom] = field(default_factory=list)
    links: list[tuple[int, int, LinkStyle]] = field(default_factory=list)
    #: the room that holds the front door
    entrance: int = 0

    def add(self, kind: RoomKind, x0: float, z0: float, x1: float, z1: float, name: str | None = None) -> int:
        self.rooms.append(PlanRoom(kind, r3(x0), r3(z0), r3(x1), r3(z1), name))
        return len(self.rooms) - 1

    def link(self, a: int, b: int, style: LinkStyle = "door") -> None:
        if a != b and not self.linked(a, b):
            self.links.append((a, b, style))

    def linked(self, a: int, b: int) -> bool:
        return any({a, b} == {p, q} for p, q, _ in self.links)

    def span(self, a: int, b: int) -> float:
        wall = shared_wall(self.rooms[a], self.rooms[b])
        return 0.0 if wall is None else wall.length

    def neighbours(self, a: int, min_span: float = MIN_DOOR_SPAN_M) -> list[int]:
        """Rooms sharing at least ``min_span`` of wall with room ``a``, longest shared wall first."""
        out = [b for b in range(len(self.rooms)) if b != a and self.span(a, b) >= min_span - _EPS]
        return sorted(out, key=lambda b: -self.span(a, b))

    def link_best(self, a: int, among: Sequence[int], style: LinkStyle = "door") -> bool:
        """Links ``a`` to the room of ``among`` it shares the longest wall with (if long enough)."""
        cands = [b for b in self.neighbours(a) if b in among]
        if not cands:
            return False
        self.link(a, cands[0], style)
        return True

    def reachable(self) -> set[int]:
        seen, todo = {self.entrance}, [self.entrance]
        while todo:
            a = todo.pop()
            for p, q, _ in self.links:
                for u, v in ((p, q), (q, p)):
                    if u == a and v not in seen:
                        seen.add(v)
                        todo.append(v)
        return seen


def plan_problems(plan: Plan) -> list[str]:
    """What is wrong with a plan (empty when it can be built)."""
    problems = []
    rooms = plan.rooms
    for i, a in enumerate(rooms):
        if (
            min(a.width, a.depth) < MIN_ROOM_SIDE_M[a.kind] - _EPS
            or a.width * a.depth > MAX_ROOM_AREA_M2 + _EPS
        ):
            problems.append(f"room {i} ({a.kind}) is {a.width:.2f} x {a.depth:.2f} m")
        for j in range(i + 1, len(rooms)):
            b = rooms[j]
            if min(a.x1, b.x1) - max(a.x0, b.x0) > _EPS and min(a.z1, b.z1) - max(a.z0, b.z0) > _EPS:
                problems.append(f"rooms {i} and {j} overlap")
    for p, q, _ in plan.links:
        if plan.span(p, q) < MIN_DOOR_SPAN_M - _EPS:
            problems.append(f"rooms {p} and {q} share {plan.span(p, q):.2f} m of wall, too little for a door")
    missing = set(range(len(rooms))) - plan.reachable()
    if missing:
        problems.append(f"rooms {sorted(missing)} cannot be reached from the entrance")
    return problems


# ---- helpers --------------------------------------------------------------------------------


def _widths(rng: Rng, kinds: Sequence[RoomKind]) -> list[float]:
    return [rng.uniform(*WIDTH_RANGE[k]) for k in kinds]


def _bounds(lo: float, hi: float, widths: Sequence[float]) -> list[float]:
    """Boundaries ``lo = b0 < b1 < ... < bn = hi`` splitting ``[lo, hi]`` in proportion to ``widths``."""
    total = sum(widths)
    out, acc = [r3(lo)], lo
    for w in widths[:-1]:
        acc += (hi - lo) * w / total
        out.append(r3(acc))
    out.append(r3(hi))
    return out


def _row(plan: Plan, kinds: Sequence[RoomKind], x0: float, x1: float, z0: float, z1: float,
         widths: Sequence[float]) -> list[int]:  # fmt: skip
    """Rooms side by side along ``x`` filling ``[x0, x1] x [z0, z1]``."""
    b = _bounds(x0, x1, widths)
    return [plan.add(k, b[i], z0, b[i + 1], z1) for i, k in enumerate(kinds)]


def _column(plan: Plan, kinds: Sequence[RoomKind], x0: float, x1: float, z0: float, z1: float,
            depths: Sequence[float]) -> list[int]:  # fmt: skip
    """Rooms stacked along ``z`` filling ``[x0, x1] x [z0, z1]``."""
    b = _bounds(z0, z1, depths)
    return [plan.add(k, x0, b[i], x1, b[i + 1]) for i, k in enumerate(kinds)]


_STRETCHY: tuple[RoomKind, ...] = ("living room", "bedroom", "dining room", "office", "kitchen")


def stretch(kinds: Sequence[RoomKind], widths: Sequence[float], length: float) -> list[float]:
    """Widens a row's rooms to ``length``: roomy kinds first (up to 1.4x), then all proportionally."""
    out = list(widths)
    extra = length - sum(out)
    stretchy = [i for i, k in enumerate(kinds) if k in _STRETCHY]
    room_for = sum(0.4 * out[i] for i in stretchy)
    if extra > 0.0 and room_for > 0.0:
        share = min(1.0, extra / room_for)
        for i in stretchy:
            out[i] += 0.4 * out[i] * share
    total = sum(out)
    return [w * length / total for w in out]


def _hall_style(rng: Rng, kind: RoomKind) -> LinkStyle:
    return "double" if kind in WIDE_KINDS and rng.chance(0.7) else "door"


def _private(rng: Rng, n: int, bathrooms: int = 1) -> list[RoomKind]:
    """``n`` private rooms: at least one bedroom and ``bathrooms`` bathrooms, then a mix."""
    baths: list[RoomKind] = ["bathroom"] * bathrooms
    kinds: list[RoomKind] = ["bedroom", *baths]
    extra = rng.shuffled(["bedroom", "office", "bedroom", "laundry room", "bedroom", "bedroom", "office"])
    filler: list[RoomKind] = ["bedroom"] * n
    return (kinds + extra + filler)[:n]


_SMALL_FIRST: dict[RoomKind, int] = {"bathroom": 0, "laundry room": 1, "office": 2, "bedroom": 3}


def _assign_by_size(plan: Plan, idxs: Sequence[int], kinds: Sequence[RoomKind]) -> None:
    """Gives ``kinds`` to the rooms ``idxs``: the small kinds (bathroom, laundry) the smallest rooms."""
    by_area = sorted(idxs, key=lambda i: plan.rooms[i].width * plan.rooms[i].depth)
    for i, kind in zip(by_area, sorted(kinds, key=lambda k: _SMALL_FIRST.get(k, 4)), strict=True):
        plan.rooms[i].kind = kind


def _interleave(kinds: Sequence[RoomKind]) -> list[RoomKind]:
    """Bedroom, bathroom / office, bedroom, ...: no two small rooms side by side when avoidable."""
    beds = [k for k in kinds if k == "bedroom"]
    others = [k for k in kinds if k != "bedroom"]
    out: list[RoomKind] = []
    while beds or others:
        if beds:
            out.append(beds.pop())
        if others:
            out.append(others.pop(0))
    return out


def _neighbour_links(rng: Rng, plan: Plan, idxs: Sequence[int]) -> None:
    """Doors between neighbours of one row where homes have them (kitchen-dining, en-suite, ...)."""
    for a, b in itertools.pairwise(idxs):
        pair = {plan.rooms[a].kind, plan.rooms[b].kind}
        p = 0.0
        if pair in ({"kitchen", "dining room"}, {"living room", "dining room"}):
            p = 1.0
        elif pair in ({"living room", "kitchen"}, {"living room", "entryway"}):
            p = 0.6
        elif pair == {"bedroom", "bathroom"}:
            p = 0.35
        if p > 0.0 and rng.chance(p) and plan.span(a, b) >= MIN_DOOR_SPAN_M:
            plan.link(a, b, "double" if "bathroom" not in pair and rng.chance(0.5) else "door")


# ---- families -------------------------------------------------------------------------------


def _corridor_kinds(rng: Rng, n_rooms: int) -> list[RoomKind]:
    k = n_rooms - 1
    base: list[RoomKind] = ["living room", "kitchen", "bedroom", "bathroom"]
    extra = rng.shuffled(["dining room", "office", "bedroom", "entryway", "laundry room", "bedroom"])
    return base + extra[: k - 4]


def _corridor(rng: Rng) -> Plan:
    """A straight hallway across the house; public rooms north of it, private rooms south."""
    kinds = _corridor_kinds(rng, rng.integers(5, 9))
    order = {k: i for i, k in enumerate(PUBLIC_KINDS)}
    public = sorted([k for k in kinds if k in PUBLIC_KINDS], key=lambda k: order[k])
    private = _interleave([k for k in kinds if k not in PUBLIC_KINDS])
    while len(public) > len(private) + 1:
        private.append(public.pop())
    while len(private) > len(public) + 1:
        public.append(private.pop())
    if rng.chance(0.5):
        public.reverse()
        private.reverse()
    w_pub, w_priv = _widths(rng, public), _widths(rng, private)
    length = max(sum(w_pub), sum(w_priv))
    w_pub, w_priv = stretch(public, w_pub, length), stretch(private, w_priv, length)
    depth_pub, depth_priv = rng.uniform(3.8, 5.0), rng.uniform(3.2, 4.2)
    hall_w = rng.uniform(*WIDTH_RANGE["hallway"])
    ragged = rng.chance(0.5)  # rooms of one side need not all be equally deep
    plan = Plan("corridor")
    hall = plan.add("hallway", 0.0, depth_pub, length, depth_pub + hall_w)
    z_hall1 = plan.rooms[hall].z1
    rows = []
    for kinds_side, widths, north in ((public, w_pub, True), (private, w_priv, False)):
        b = _bounds(0.0, length, widths)
        idxs = []
        for i, k in enumerate(kinds_side):
            d = (depth_pub if north else depth_priv) + (rng.uniform(-0.6, 0.6) if ragged else 0.0)
            box = (
                (b[i], depth_pub - d, b[i + 1], depth_pub)
                if north
                else (b[i], z_hall1, b[i + 1], z_hall1 + d)
            )
            idxs.append(plan.add(k, *box))
        rows.append(idxs)
    for idxs in rows:
        for i in idxs:
            plan.link(hall, i, _hall_style(rng, plan.rooms[i].kind))
        _neighbour_links(rng, plan, idxs)
    kinds_now = [r.kind for r in plan.rooms]
    plan.entrance = kinds_now.index("entryway" if "entryway" in kinds_now else "living room")
    return plan


def _branching(rng: Rng) -> Plan:
    """An L- or T-shaped hallway: a main arm along x ending at a block of public rooms, and a
    branch along z with private rooms on one or both sides."""
    plan = Plan("branching")
    hw = rng.uniform(1.55, 1.8)
    dn, ds = rng.uniform(3.6, 4.6), rng.uniform(3.8, 5.2)
    depth = dn + hw + ds
    w_north = [rng.uniform(2.8, 4.4) for _ in range(rng.integers(2, 3))]
    arm = sum(w_north)
    east_w = min(rng.uniform(3.8, 5.0), MAX_ROOM_AREA_M2 / (depth - 2.8))
    # where the branch leaves the arm: inside it (a T) or at its west end (an L)
    t_shape = arm - hw >= 2 * 2.6 and rng.chance(0.6)
    b = rng.uniform(2.6, arm - hw - 2.6) if t_shape else (0.0 if rng.chance(0.5) else arm - hw)
    main = plan.add("hallway", 0.0, dn, arm, dn + hw)
    branch = plan.add("hallway", b, dn + hw, b + hw, depth)
    plan.link(main, branch, "open")
    north = _row(plan, ["bedroom"] * len(w_north), 0.0, arm, 0.0, dn, w_north)
    z_top = plan.rooms[main].z1
    private = list(north)
    off_main: list[int] = list(north)  # rooms whose door opens onto the main arm
    along_branch: list[tuple[int, int | None]] = []  # (upper, lower) rooms beside the branch
    for x0, x1, branch_east in ((0.0, b, True), (b + hw, arm, False)):
        if x1 - x0 < 2.4:
            continue
        n = max(1, round((x1 - x0) / 4.2))
        row = _row(plan, ["bedroom"] * n, x0, x1, z_top, depth, [rng.uniform(0.8, 1.2) for _ in range(n)])
        beside = row[-1] if branch_east else row[0]
        off_main += [i for i in row if i != beside]
        private += row
        lower = None
        if ds >= 4.6 and rng.chance(0.6):  # two rooms along the branch, a small one behind
            box = plan.rooms[beside]
            cut = r3(box.z1 - rng.uniform(1.9, min(2.5, ds - 2.7)))
            plan.rooms[beside] = PlanRoom(box.kind, box.x0, box.z0, box.x1, cut)
            lower = plan.add("bedroom", box.x0, cut, box.x1, box.z1)
            private.append(lower)
        along_branch.append((beside, lower))
    _assign_by_size(plan, private, _private(rng, len(private), bathrooms=1 + int(len(private) >= 5)))
    for i in off_main:
        plan.link(main, i)
    _neighbour_links(rng, plan, north)
    for upper, lower in along_branch:
        plan.link(upper, branch if rng.chance(0.7) else main)
        if lower is not None:
            plan.link(lower, branch)
            if {plan.rooms[upper].kind, plan.rooms[lower].kind} == {"bedroom", "bathroom"} and rng.chance(
                0.5
            ):
                plan.link(upper, lower)  # an en-suite bathroom with a second door
    zk = rng.uniform(dn + hw, depth - 3.0)
    lower_kind: RoomKind = "kitchen" if rng.chance(0.6) else "dining room"
    living, low = _column(plan, ["living room", lower_kind], arm, arm + east_w, 0.0, depth, [zk, depth - zk])
    plan.link(main, living, "double" if rng.chance(0.6) else "door")
    plan.link(living, low, "open" if rng.chance(0.5) else "double")
    for i in range(len(plan.rooms)):
        if i not in (living, low) and plan.span(i, low) >= MIN_DOOR_SPAN_M and rng.chance(0.4):
            plan.link(i, low)
    plan.entrance = living
    return plan


def _open_plan(rng: Rng) -> Plan:
    """No hallway: living room, dining room and kitchen joined by wide openings, the private
    rooms off them (an en-suite bathroom now and then, sometimes a small entryway)."""
    plan = Plan("open_plan")
    dp, dq = rng.uniform(4.2, 5.4), rng.uniform(3.2, 4.2)
    depth = dp + dq
    # the living room may run the full depth at one end (an L of open space)
    tall_living = rng.chance(0.4)
    with_dining = tall_living or rng.chance(0.75)
    public: list[RoomKind] = (
        ["living room", "dining room", "kitchen"] if with_dining else ["living room", "kitchen"]
    )
    n_private = rng.integers(2, 3) if tall_living else rng.integers(3, 4)
    private = _interleave(_private(rng, n_private, bathrooms=1 + int(n_private >= 4 and rng.chance(0.5))))
    if n_private == 3 and not tall_living and rng.chance(0.4):
        private.insert(0 if rng.chance(0.5) else len(private), "entryway")
    x_start = 0.0
    living = -1
    if tall_living:
        wl = min(rng.uniform(4.0, 5.0), MAX_ROOM_AREA_M2 / depth)
        living = plan.add("living room", 0.0, 0.0, wl, depth)
        public = public[1:]
        x_start = wl
    w_pub, w_priv = _widths(rng, public), _widths(rng, private)
    length = max(sum(w_pub), sum(w_priv))
    w_pub, w_priv = stretch(public, w_pub, length), stretch(private, w_priv, length)
    pub = _row(plan, public, x_start, x_start + length, 0.0, dp, w_pub)
    priv = _row(plan, private, x_start, x_start + length, dp, depth, w_priv)
    if tall_living:
        pub = [living, *pub]
    else:
        living = pub[0]
    for a, b in itertools.pairwise(pub):
        plan.link(a, b, "open")
    for k, i in enumerate(priv):
        kind = plan.rooms[i].kind
        beds = [j for j in priv if plan.rooms[j].kind == "bedroom" and plan.span(i, j) >= MIN_DOOR_SPAN_M]
        if kind == "bathroom" and beds and rng.chance(0.5):
            plan.link(i, beds[0])  # en-suite: only through the bedroom
        elif not plan.link_best(i, pub, "double" if kind == "entryway" else "door"):
            plan.link_best(i, priv[max(0, k - 1) : k + 2])
    plan.entrance = next((i for i in priv if plan.rooms[i].kind == "entryway"), living)
    return plan


def _through_rooms(rng: Rng) -> Plan:
    """Rooms reached through rooms: a chain of public rooms (kitchen only through the dining room),
    bedroom suites (an en-suite bathroom, a walk-through office), sometimes a short hall."""
    plan = Plan("through_rooms")
    dn, ds = rng.uniform(3.8, 4.8), rng.uniform(3.4, 4.4)
    public: list[RoomKind] = (
        ["living room", "dining room", "kitchen"] if rng.chance(0.8) else ["living room", "kitchen"]
    )
    if rng.chance(0.4):
        public.insert(0, "entryway")
    if rng.chance(0.5):
        public.reverse()
    second: list[list[RoomKind]] = [
        ["office", "bedroom"],
        ["bedroom"],
        ["bedroom", "bathroom"],
        ["laundry room"],
    ]
    units: list[list[RoomKind]] = [["bedroom", "bathroom"], second[rng.integers(0, len(second) - 1)]]
    if rng.chance(0.35):
        units.append(["bedroom"])
    units = [u if rng.chance(0.5) else u[::-1] for u in units]
    hall_at = rng.integers(1, len(units) - 1) if rng.chance(0.45) else -1
    south: list[RoomKind] = []
    for k, unit in enumerate(units):
        if k == hall_at:
            south.append("hallway")
        south.extend(unit)
    w_pub = _widths(rng, public)
    w_south = [
        rng.uniform(1.6, 1.9) if k == "hallway" else w
        for k, w in zip(south, _widths(rng, south), strict=True)
    ]
    length = max(sum(w_pub), sum(w_south))
    w_pub, w_south = stretch(public, w_pub, length), _stretch_keep(south, w_south, length)
    pub = _row(plan, public, 0.0, length, 0.0, dn, w_pub)
    priv = _row(plan, south, 0.0, length, dn, dn + ds, w_south)
    for a, b in itertools.pairwise(pub):
        kinds_ab = {plan.rooms[a].kind, plan.rooms[b].kind}
        plan.link(a, b, "door" if kinds_ab & {"kitchen", "entryway"} else "double")
    hall = next((i for i in priv if plan.rooms[i].kind == "hallway"), None)
    if hall is not None:
        plan.link_best(hall, pub, "double")
    pos = 0
    for k, unit in enumerate(units):
        pos += int(k == hall_at)
        idxs = priv[pos : pos + len(unit)]
        pos += len(unit)
        kinds = [plan.rooms[i].kind for i in idxs]
        front = idxs[0]
        if len(idxs) == 2:  # the bedroom behind the office, the bathroom inside the bedroom
            front = idxs[kinds.index("office")] if "office" in kinds else idxs[kinds.index("bedroom")]
            plan.link(front, idxs[1] if front == idxs[0] else idxs[0])
        to_hall = hall is not None and plan.span(front, hall) >= MIN_DOOR_SPAN_M
        if not plan.link_best(front, [hall] if to_hall and hall is not None else pub):
            for i in idxs:
                if plan.link_best(i, pub):
                    break
    plan.entrance = next((i for i in pub if plan.rooms[i].kind == "entryway"), pub[0])
    return plan


def _stretch_keep(kinds: Sequence[RoomKind], widths: Sequence[float], length: float) -> list[float]:
    """:func:`stretch` for a row with a hallway: the hallway keeps its width."""
    rest = [(k, w) for k, w in zip(kinds, widths, strict=True) if k != "hallway"]
    hall = sum(w for k, w in zip(kinds, widths, strict=True) if k == "hallway")
    wide = iter(stretch([k for k, _ in rest], [w for _, w in rest], length - hall))
    return [w if k == "hallway" else next(wide) for k, w in zip(kinds, widths, strict=True)]


def _foyer(rng: Rng) -> Plan:
    """A central entrance hall (the foyer, holding the front door) with public rooms across its
    back and private rooms on its two sides."""
    plan = Plan("foyer")
    fw, fd, dn = rng.uniform(3.0, 4.0), rng.uniform(4.8, 5.4), rng.uniform(3.8, 4.8)
    left_w, right_w = rng.uniform(3.2, 4.4), rng.uniform(3.2, 4.4)
    fx0, fx1 = left_w, left_w + fw
    length, depth = fx1 + right_w, dn + fd
    foyer = plan.add("entryway", fx0, dn, fx1, depth, name="foyer")
    # the back row: two rooms meeting above the foyer, sometimes a third beyond one of them
    cut = rng.uniform(fx0 + 1.5, fx1 - 1.5)
    bounds = [0.0, cut, length]
    outer = -1
    if rng.chance(0.55):
        sides = []
        if min(fx0, cut - 2.8) >= 2.8:
            sides.append(0)
        if length - 2.8 >= max(fx1, cut + 2.8):
            sides.append(2)
        if sides:
            outer = sides[rng.integers(0, len(sides) - 1)]
            if outer == 0:
                bounds = [0.0, rng.uniform(2.8, min(fx0, cut - 2.8)), cut, length]
            else:
                bounds = [0.0, cut, rng.uniform(max(fx1, cut + 2.8), length - 2.8), length]
    back: list[RoomKind]
    if outer < 0:
        back = ["living room", "kitchen"]
        if rng.chance(0.5):
            back.reverse()
    else:  # the kitchen beyond the dining room
        back = (
            ["kitchen", "dining room", "living room"]
            if outer == 0
            else ["living room", "dining room", "kitchen"]
        )
    back_idx = [plan.add(k, bounds[i], 0.0, bounds[i + 1], dn) for i, k in enumerate(back)]
    for i in back_idx:
        if plan.span(i, foyer) >= MIN_DOOR_SPAN_M:
            plan.link(foyer, i, _hall_style(rng, plan.rooms[i].kind))
    for a, b in itertools.pairwise(back_idx):
        if not (plan.linked(a, foyer) and plan.linked(b, foyer)) or rng.chance(0.6):
            plan.link(a, b, "open" if rng.chance(0.4) else "double")
    cols = []
    split = (True, rng.chance(0.6)) if rng.chance(0.5) else (rng.chance(0.6), True)
    for (x0, x1), two in zip(((0.0, fx0), (fx1, length)), split, strict=True):
        low = rng.uniform(1.9, min(2.5, fd - 2.8))  # a bathroom or laundry behind (or before) a bedroom
        depths = ([low, fd - low] if rng.chance(0.5) else [fd - low, low]) if two else [fd]
        cols.append(_column(plan, ["bedroom"] * len(depths), x0, x1, dn, depth, depths))
    small = [min(col, key=lambda i: plan.rooms[i].depth) for col in cols if len(col) == 2]
    big = [i for col in cols for i in col if i not in small]
    small_kinds: list[RoomKind] = ["bathroom", "laundry room" if rng.chance(0.5) else "bathroom"]
    _assign_by_size(plan, small, small_kinds[: len(small)])
    _assign_by_size(plan, big, ["office" if k and rng.chance(0.3) else "bedroom" for k in range(len(big))])
    for col in cols:
        kinds = sorted(plan.rooms[c].kind for c in col)
        suite = kinds == ["bathroom", "bedroom"] and rng.chance(0.5)
        for i in col:
            if suite and plan.rooms[i].kind == "bathroom":
                plan.link(i, next(c for c in col if c != i))  # en-suite
            else:
                plan.link(foyer, i)
            if plan.rooms[i].kind in ("office", "laundry room") and rng.chance(0.5):
                plan.link_best(i, back_idx)  # a laundry off the kitchen, a study off the living room
    plan.entrance = foyer
    return plan


_BUILDERS = {
    "corridor": _corridor,
    "branching": _branching,
    "open_plan": _open_plan,
    "through_rooms": _through_rooms,
    "foyer": _foyer,
}


# ---- symmetry and the public entry point ----------------------------------------------------


def _transform(plan: Plan, mirror_x: bool, mirror_z: bool, transpose: bool) -> Plan:
    x0 = min(r.x0 for r in plan.rooms)
    z0 = min(r.z0 for r in plan.rooms)
    x1 = max(r.x1 for r in plan.rooms)
    z1 = max(r.z1 for r in plan.rooms)
    out = Plan(plan.family, links=list(plan.links), entrance=plan.entrance)
    for r in plan.rooms:
        ax0, ax1 = (x1 - r.x1, x1 - r.x0) if mirror_x else (r.x0 - x0, r.x1 - x0)
        az0, az1 = (z1 - r.z1, z1 - r.z0) if mirror_z else (r.z0 - z0, r.z1 - z0)
        if transpose:
            ax0, az0, ax1, az1 = az0, ax0, az1, ax1
        out.add(r.kind, ax0, az0, ax1, az1, r.name)
    return out


def draw_plan(rng: Rng, family: LayoutFamily) -> Plan:
    """A checked plan of ``family`` in a random orientation. A draw that fails
    :func:`plan_problems` is redrawn from the same stream."""
    for _ in range(50):
        plan = _BUILDERS[family](rng)
        if not plan_problems(plan):
            break
    else:
        raise RuntimeError(f"no valid {family} plan in 50 draws: {plan_problems(plan)}")
    return _transform(plan, rng.chance(0.5), rng.chance(0.5), rng.chance(0.5))
