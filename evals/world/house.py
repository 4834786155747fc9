"""Seeded procedural houses: rooms, doors, windows, wall pieces and furniture as a JSON-able spec.

Public API (kept small and stable; other modules build on it):

- :func:`generate_house` ``(seed) -> HouseSpec``: the same seed gives the identical house, on any
  machine (numpy PCG64 draws, every length rounded to 1 mm).
- :class:`HouseSpec`: frozen pydantic model. ``spec.save(path)`` / ``HouseSpec.load(path)`` write and
  read JSON (``to_json`` / ``from_json`` for strings); ``load`` checks that the seed still rebuilds the
  stored house when ``verify=True``.
- :func:`scene_id_for_seed` / :func:`seed_from_scene_id`: ``"house_000123" <-> 123``.
- :func:`house_from_scene_id`: the house an R2R-CE ``scene_id`` names, with a clear error otherwise.

Frames and units (Habitat's): metres; world ``y`` is up, the floor is ``y = 0``; the floor plan lives
in ``x`` (map column) and ``z`` (map row). A room is the axis-aligned box ``[x0, x1] x [z0, z1]``
between wall centre lines. Furniture has a pose ``(position, yaw_rad)``: ``position`` is the centre
of its bounding box in the world, ``size`` its full extents along its local ``(x, y, z)`` (width,
height, depth), its front faces local ``+z``, and ``yaw_rad`` (a multiple of 90 deg) turns it about
world ``+y``, so the front faces world ``(sin yaw, 0, cos yaw)``.

Layout: a hallway spine along ``x`` with public rooms (living room, kitchen, dining room, entryway,
laundry room) on one side and private rooms (bedrooms, bathrooms, office) on the other; every room
opens onto the hallway, and some neighbours share a door (kitchen-dining, living-dining, an en-suite
bathroom). Furniture is placed by room-kind templates (against walls, beds with nightstands, chairs
around tables, lamps on nightstands, paintings on walls) and never inside a door's clearance zone; the
generator checks with the navigable grid that every room and every door stays reachable.
"""

from __future__ import annotations

import itertools
import math
import re
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from pydantic import BaseModel, ConfigDict

#: version of the generator; stored in the JSON so that a spec from another version is detected
GENERATOR_VERSION = 2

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
ROOM_KINDS: tuple[RoomKind, ...] = (
    "bedroom",
    "bathroom",
    "kitchen",
    "living room",
    "dining room",
    "office",
    "hallway",
    "laundry room",
    "entryway",
)
Edge = Literal["north", "south", "west", "east"]
"""A room edge: north is ``z = z0``, south ``z = z1``, west ``x = x0``, east ``x = x1``."""

WALL_THICKNESS_M = 0.10
WALL_HEIGHT_M = 2.6
DOOR_HEIGHT_M = 2.1
SINGLE_DOOR_M = 0.9
DOUBLE_DOOR_M = 1.6
WINDOW_SILL_M = 0.9
WINDOW_TOP_M = 2.1
#: a free zone this deep in front of each door (both sides) holds no furniture
DOOR_CLEARANCE_M = 1.0
#: objects reaching below this height block the agent (its body is a 0.1 m cylinder up to here)
AGENT_BODY_HEIGHT_M = 1.5
HALF_T = WALL_THICKNESS_M / 2.0

#: colour names and their linear RGB in [0, 1]
COLOURS: dict[str, tuple[float, float, float]] = {
    "white": (0.92, 0.92, 0.90),
    "black": (0.08, 0.08, 0.09),
    "grey": (0.50, 0.50, 0.52),
    "dark grey": (0.27, 0.27, 0.29),
    "beige": (0.84, 0.76, 0.62),
    "brown": (0.45, 0.29, 0.16),
    "dark brown": (0.28, 0.17, 0.09),
    "red": (0.72, 0.14, 0.13),
    "orange": (0.88, 0.48, 0.16),
    "yellow": (0.92, 0.80, 0.25),
    "green": (0.25, 0.55, 0.27),
    "olive": (0.47, 0.49, 0.20),
    "teal": (0.12, 0.50, 0.52),
    "blue": (0.17, 0.33, 0.72),
    "navy": (0.10, 0.14, 0.36),
    "light blue": (0.56, 0.72, 0.88),
    "purple": (0.45, 0.25, 0.58),
    "pink": (0.90, 0.60, 0.68),
    "cream": (0.95, 0.91, 0.80),
    "silver": (0.75, 0.76, 0.78),
}
#: material names (each maps to a procedural texture in the renderer)
MATERIALS: tuple[str, ...] = (
    "wood",
    "fabric",
    "leather",
    "metal",
    "plastic",
    "ceramic",
    "glass",
    "marble",
    "stone",
    "wicker",
    "carpet",
    "tile",
    "wallpaper",
    "plaster",
    "parquet",
)


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Room(_Frozen):
    """A room: the box between its wall centre lines, with its surfaces' looks."""

    index: int
    kind: RoomKind
    name: str
    x0: float
    z0: float
    x1: float
    z1: float
    floor_material: str
    floor_colour: str
    wall_material: str
    wall_colour: str

    @property
    def interior(self) -> tuple[float, float, float, float]:
        """``(x0, z0, x1, z1)`` of the free floor inside the wall skins."""
        return (self.x0 + HALF_T, self.z0 + HALF_T, self.x1 - HALF_T, self.z1 - HALF_T)

    @property
    def center_xz(self) -> tuple[float, float]:
        return ((self.x0 + self.x1) / 2.0, (self.z0 + self.z1) / 2.0)

    @property
    def area_m2(self) -> float:
        return (self.x1 - self.x0) * (self.z1 - self.z0)


class Door(_Frozen):
    """A doorway (an opening without a leaf) between ``rooms[0]`` and ``rooms[1]``.

    ``axis`` is the direction of the wall it sits in: ``"x"`` for a wall of constant ``z``.
    ``position`` is the opening's centre on the wall centre line ``(x, z)``.
    """

    rooms: tuple[int, int]
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]
    kind: Literal["single", "double"]


class Window(_Frozen):
    """A window in an exterior wall of ``room``: opening from ``sill`` to ``top`` metres above the floor."""

    room: int
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]
    sill: float
    top: float


class FrontDoor(_Frozen):
    """The closed entrance door of the house (drawn in an exterior wall; not passable)."""

    room: int
    position: tuple[float, float]
    width: float
    axis: Literal["x", "z"]


class WallPiece(_Frozen):
    """An axis-aligned box of wall (one room's half-thickness skin), ``min``/``max`` corners ``(x, y, z)``."""

    room: int
    min: tuple[float, float, float]
    max: tuple[float, float, float]


class FurnitureObject(_Frozen):
    """One piece of furniture or decoration; see the module docstring for the pose convention."""

    id: int
    category: str
    colour: str
    material: str
    room: int
    position: tuple[float, float, float]
    yaw_rad: float
    size: tuple[float, float, float]
    #: the agent cannot pass through it (it reaches below the agent's body height and is not flat)
    blocks: bool
    #: the wall it stands against or hangs on, if any
    against: Edge | None = None

    def footprint(self) -> tuple[float, float, float, float]:
        """World ``(x0, z0, x1, z1)`` of the object's floor footprint (yaw is a multiple of 90 deg)."""
        quarter = round(self.yaw_rad / (math.pi / 2.0)) % 2
        wx, wz = (self.size[0], self.size[2]) if quarter == 0 else (self.size[2], self.size[0])
        x, _, z = self.position
        return (x - wx / 2.0, z - wz / 2.0, x + wx / 2.0, z + wz / 2.0)

    @property
    def description(self) -> str:
        """``"blue fabric armchair"``."""
        return f"{self.colour} {self.material} {self.category}"


class HouseSpec(_Frozen):
    """A generated house: everything the renderer, the navigable grid and episode generation need."""

    seed: int
    generator_version: int = GENERATOR_VERSION
    wall_height: float = WALL_HEIGHT_M
    rooms: tuple[Room, ...]
    doors: tuple[Door, ...]
    windows: tuple[Window, ...]
    front_door: FrontDoor | None
    walls: tuple[WallPiece, ...]
    objects: tuple[FurnitureObject, ...]

    @property
    def scene_id(self) -> str:
        return scene_id_for_seed(self.seed)

    @property
    def bounds_xz(self) -> tuple[float, float, float, float]:
        """``(x0, z0, x1, z1)`` of the outer wall centre lines."""
        return (
            min(r.x0 for r in self.rooms),
            min(r.z0 for r in self.rooms),
            max(r.x1 for r in self.rooms),
            max(r.z1 for r in self.rooms),
        )

    def room_at(self, x: float, z: float) -> int | None:
        """Index of the room whose box contains ``(x, z)``, or None outside the house."""
        for r in self.rooms:
            if r.x0 <= x <= r.x1 and r.z0 <= z <= r.z1:
                return r.index
        return None

    def objects_in(self, room: int) -> list[FurnitureObject]:
        return [o for o in self.objects if o.room == room]

    def to_json(self) -> str:
        return self.model_dump_json(indent=1)

    @classmethod
    def from_json(cls, text: str) -> HouseSpec:
        return cls.model_validate_json(text)

    def save(self, path: str | Path) -> None:
        """Writes the JSON atomically (a temporary file renamed into place)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp")
        tmp.write_text(self.to_json())
        tmp.replace(path)

    @classmethod
    def load(cls, path: str | Path, verify: bool = False) -> HouseSpec:
        """Reads a spec; with ``verify`` it must equal ``generate_house(spec.seed)``."""
        spec = cls.from_json(Path(path).read_text())
        if verify and generate_house(spec.seed) != spec:
            raise ValueError(
                f"{path}: house spec differs from generate_house({spec.seed}) "
                f"(generator version {GENERATOR_VERSION}, file says {spec.generator_version})"
            )
        return spec


# ---- scene ids ------------------------------------------------------------------------------

_SCENE_RE = re.compile(r"^house_(\d{1,9})$")


def scene_id_for_seed(seed: int) -> str:
    """``123 -> "house_000123"``."""
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    return f"house_{seed:06d}"


def seed_from_scene_id(scene_id: str) -> int:
    """``"house_000123" -> 123``; a path-like id (``".../house_000123.json"``) is accepted too."""
    stem = Path(scene_id).stem if scene_id.endswith(".json") else Path(scene_id).name
    m = _SCENE_RE.match(stem)
    if m is None:
        raise ValueError(f"unknown scene {scene_id!r}: generated houses are named 'house_NNNNNN'")
    return int(m.group(1))


def house_from_scene_id(scene_id: str) -> HouseSpec:
    """The generated house a ``scene_id`` names (``ValueError`` naming the scene otherwise)."""
    return generate_house(seed_from_scene_id(scene_id))


# ---- generator ------------------------------------------------------------------------------

#: room width (along the hallway) ranges per kind, metres
_WIDTH_RANGE: dict[RoomKind, tuple[float, float]] = {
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
_PUBLIC: tuple[RoomKind, ...] = ("entryway", "living room", "dining room", "kitchen", "laundry room")
_FLOORS: dict[RoomKind, tuple[tuple[str, ...], tuple[str, ...]]] = {
    "bedroom": (("carpet", "parquet", "wood"), ("beige", "grey", "brown", "cream", "light blue")),
    "bathroom": (("tile",), ("white", "light blue", "grey", "teal", "beige")),
    "kitchen": (("tile", "stone"), ("white", "grey", "beige", "dark grey")),
    "living room": (("parquet", "wood", "carpet"), ("brown", "beige", "dark brown", "grey")),
    "dining room": (("parquet", "wood"), ("brown", "dark brown", "beige")),
    "office": (("carpet", "wood"), ("grey", "navy", "brown", "beige")),
    "hallway": (("wood", "tile", "parquet"), ("brown", "beige", "grey")),
    "laundry room": (("tile",), ("white", "grey", "beige")),
    "entryway": (("tile", "stone"), ("grey", "beige", "dark grey")),
}
_WALL_COLOURS = ("white", "cream", "beige", "light blue", "pink", "yellow", "grey", "green", "teal")


def _r(v: float) -> float:
    """Rounds to 1 mm so that the JSON is short and identical across platforms."""
    return round(float(v), 3)


class _Rng:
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


def _room_kinds(rng: _Rng, n_rooms: int) -> list[RoomKind]:
    """Kinds of the non-hallway rooms (``n_rooms - 1`` of them)."""
    k = n_rooms - 1
    if k == 3:
        return ["living room", "bedroom", "bathroom"]
    base: list[RoomKind] = ["living room", "kitchen", "bedroom", "bathroom"]
    extra = rng.shuffled(["dining room", "office", "bedroom", "entryway", "laundry room", "bedroom"])
    return base + extra[: k - 4]


def _split_sides(rng: _Rng, kinds: list[RoomKind]) -> tuple[list[RoomKind], list[RoomKind]]:
    """Public rooms north, private rooms south, in a plausible order along ``x``; balanced in count."""
    order = {k: i for i, k in enumerate(_PUBLIC)}
    public = sorted([k for k in kinds if k in _PUBLIC], key=lambda k: order[k])
    private = [k for k in kinds if k not in _PUBLIC]
    bedrooms = [k for k in private if k == "bedroom"]
    others = [k for k in private if k != "bedroom"]
    # interleave: bedroom, bathroom/office, bedroom, ...
    private = []
    while bedrooms or others:
        if bedrooms:
            private.append(bedrooms.pop())
        if others:
            private.append(others.pop(0))
    while len(public) > len(private) + 1:
        private.append(public.pop())
    while len(private) > len(public) + 1:
        public.append(private.pop())
    if rng.chance(0.5):
        public.reverse()
        private.reverse()
    return public, private


def _widths(rng: _Rng, kinds: list[RoomKind]) -> list[float]:
    return [rng.uniform(*_WIDTH_RANGE[k]) for k in kinds]


_STRETCHY: tuple[RoomKind, ...] = ("living room", "bedroom", "dining room", "office", "kitchen")


def _stretch(kinds: list[RoomKind], widths: list[float], length: float) -> list[float]:
    """Widens a side's rooms to ``length``: roomy kinds first (up to 1.4x), then all proportionally."""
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


@dataclass
class _Layout:
    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    windows: list[Window] = field(default_factory=list)
    front_door: FrontDoor | None = None


def _make_room(rng: _Rng, index: int, kind: RoomKind, name: str, box: tuple[float, ...]) -> Room:
    floor_mats, floor_cols = _FLOORS[kind]
    wall_mat = "tile" if kind == "bathroom" and rng.chance(0.6) else rng.choice(("plaster", "wallpaper"))
    return Room(
        index=index,
        kind=kind,
        name=name,
        x0=_r(box[0]),
        z0=_r(box[1]),
        x1=_r(box[2]),
        z1=_r(box[3]),
        floor_material=rng.choice(floor_mats),
        floor_colour=rng.choice(floor_cols),
        wall_material=wall_mat,
        wall_colour=rng.choice(_WALL_COLOURS),
    )


def _names(kinds: list[RoomKind]) -> list[str]:
    """``"bedroom"``, or ``"bedroom 1"``, ``"bedroom 2"`` when there are several; first bedroom is master."""
    counts = {k: kinds.count(k) for k in kinds}
    seen: dict[RoomKind, int] = {}
    names: list[str] = []
    for k in kinds:
        seen[k] = seen.get(k, 0) + 1
        if counts[k] == 1:
            names.append(k)
        elif k == "bedroom" and seen[k] == 1:
            names.append("master bedroom")
        else:
            names.append(f"{k} {seen[k]}")
    return names


def _layout(rng: _Rng) -> _Layout:
    n_rooms = rng.integers(4, 9)
    public, private = _split_sides(rng, _room_kinds(rng, n_rooms))
    w_pub, w_priv = _widths(rng, public), _widths(rng, private)
    # a much shorter side gets one more room (while the house has fewer than 9)
    while 1 + len(public) + len(private) < 9 and min(sum(w_pub), sum(w_priv)) * 1.4 < max(
        sum(w_pub), sum(w_priv)
    ):
        if sum(w_pub) < sum(w_priv):
            kind: RoomKind = next(
                (k for k in ("dining room", "laundry room", "entryway") if k not in public), "dining room"
            )
            public.append(kind)
            w_pub.append(rng.uniform(*_WIDTH_RANGE[kind]))
        else:
            kind = "office" if "office" not in private else "bedroom"
            private.append(kind)
            w_priv.append(rng.uniform(*_WIDTH_RANGE[kind]))
    length = max(sum(w_pub), sum(w_priv))
    w_pub, w_priv = _stretch(public, w_pub, length), _stretch(private, w_priv, length)
    depth_pub = rng.uniform(3.8, 5.0)
    depth_priv = rng.uniform(3.2, 4.2)
    hall_w = rng.uniform(*_WIDTH_RANGE["hallway"])
    z_hall0, z_hall1 = depth_pub, depth_pub + hall_w
    z_end = z_hall1 + depth_priv

    kinds_all: list[RoomKind] = ["hallway", *public, *private]
    names = _names(kinds_all)
    out = _Layout()
    out.rooms.append(_make_room(rng, 0, "hallway", names[0], (0.0, z_hall0, length, z_hall1)))
    side_rooms: list[tuple[list[int], bool]] = []
    for kinds, widths, north in ((public, w_pub, True), (private, w_priv, False)):
        x = 0.0
        idxs = []
        for kind, w in zip(kinds, widths, strict=True):
            i = len(out.rooms)
            box = (x, 0.0, x + w, z_hall0) if north else (x, z_hall1, x + w, z_end)
            out.rooms.append(_make_room(rng, i, kind, names[i], box))
            idxs.append(i)
            x += w
        side_rooms.append((idxs, north))
    # round the shared boundaries consistently (neighbours must share exactly the same x)
    _add_doors(rng, out, side_rooms)
    _add_windows(rng, out, side_rooms, length, z_end)
    return out


def _door_on(rng: _Rng, lo: float, hi: float, width: float) -> float | None:
    """Centre of a door of ``width`` on the span ``[lo, hi]`` keeping 0.25 m from each end."""
    a, b = lo + HALF_T + 0.25 + width / 2.0, hi - HALF_T - 0.25 - width / 2.0
    if b < a:
        return None
    return _r(rng.uniform(a, b))


def _add_doors(rng: _Rng, out: _Layout, side_rooms: list[tuple[list[int], bool]]) -> None:
    hall = out.rooms[0]
    wide_kinds = ("living room", "dining room", "entryway")
    for idxs, north in side_rooms:
        z_wall = hall.z0 if north else hall.z1
        for i in idxs:
            r = out.rooms[i]
            double = r.kind in wide_kinds and rng.chance(0.7)
            width = DOUBLE_DOOR_M if double else SINGLE_DOOR_M
            x = _door_on(rng, r.x0, r.x1, width)
            if x is None:
                width, double = SINGLE_DOOR_M, False
                x = _door_on(rng, r.x0, r.x1, width)
            assert x is not None, "rooms are wider than a single door"
            out.doors.append(
                Door(
                    rooms=(0, i),
                    position=(x, z_wall),
                    width=width,
                    axis="x",
                    kind="double" if double else "single",
                )
            )
        # doors between neighbours on the same side
        for a, b in itertools.pairwise(idxs):
            ra, rb = out.rooms[a], out.rooms[b]
            pair = {ra.kind, rb.kind}
            p = 0.0
            if pair in ({"kitchen", "dining room"}, {"living room", "dining room"}):
                p = 1.0
            elif pair in ({"living room", "kitchen"}, {"living room", "entryway"}):
                p = 0.6
            elif pair == {"bedroom", "bathroom"}:
                p = 0.35
            if p > 0.0 and rng.chance(p):
                double = "bathroom" not in pair and rng.chance(0.5)
                width = DOUBLE_DOOR_M if double else SINGLE_DOOR_M
                z = _door_on(rng, ra.z0, ra.z1, width)
                if z is not None:
                    out.doors.append(
                        Door(
                            rooms=(a, b),
                            position=(ra.x1, z),
                            width=width,
                            axis="z",
                            kind="double" if double else "single",
                        )
                    )


def _add_windows(
    rng: _Rng, out: _Layout, side_rooms: list[tuple[list[int], bool]], length: float, z_end: float
) -> None:
    for idxs, north in side_rooms:
        for i in idxs:
            r = out.rooms[i]
            z_wall = r.z0 if north else r.z1
            if r.kind == "entryway" and out.front_door is None:
                x = _door_on(rng, r.x0, r.x1, 1.0)
                if x is not None:
                    out.front_door = FrontDoor(room=i, position=(x, z_wall), width=1.0, axis="x")
                    continue
            small = r.kind in ("bathroom", "laundry room")
            n = 1 if small or r.x1 - r.x0 < 3.5 else rng.integers(1, 2)
            span = (r.x1 - r.x0) / n
            for k in range(n):
                width = _r(
                    rng.uniform(0.6, 0.8) if small else rng.uniform(1.0, max(1.0, min(1.8, span - 0.8)))
                )
                x = _door_on(rng, r.x0 + k * span, r.x0 + (k + 1) * span, width)
                if x is None:
                    continue
                sill = 1.4 if small else WINDOW_SILL_M
                out.windows.append(
                    Window(room=i, position=(x, z_wall), width=width, axis="x", sill=sill, top=WINDOW_TOP_M)
                )
            # corner rooms get a window in the end wall too
            if r.x0 == 0.0 or abs(r.x1 - length) < 1e-9:
                x_wall = r.x0 if r.x0 == 0.0 else r.x1
                if not small and rng.chance(0.6):
                    width = _r(rng.uniform(0.9, 1.4))
                    z = _door_on(rng, r.z0, r.z1, width)
                    if z is not None:
                        out.windows.append(
                            Window(
                                room=i,
                                position=(x_wall, z),
                                width=width,
                                axis="z",
                                sill=WINDOW_SILL_M,
                                top=WINDOW_TOP_M,
                            )
                        )
    del z_end


# ---- wall pieces ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Opening:
    lo: float  # along the wall
    hi: float
    y0: float  # bottom of the hole
    y1: float  # top of the hole


def _edge_line(room: Room, edge: Edge) -> tuple[Literal["x", "z"], float, float, float]:
    """``(axis, const, lo, hi)`` of a room edge: the wall runs along ``axis`` at ``const``."""
    if edge == "north":
        return ("x", room.z0, room.x0, room.x1)
    if edge == "south":
        return ("x", room.z1, room.x0, room.x1)
    if edge == "west":
        return ("z", room.x0, room.z0, room.z1)
    return ("z", room.x1, room.z0, room.z1)


def _openings_on(layout: _Layout, room: Room, edge: Edge, wall_h: float) -> list[_Opening]:
    axis, const, lo, hi = _edge_line(room, edge)
    found = []
    holes: list[tuple[Literal["x", "z"], tuple[float, float], float, float, float]] = []
    for d in layout.doors:
        if room.index in d.rooms:
            holes.append((d.axis, d.position, d.width, 0.0, DOOR_HEIGHT_M))
    for w in layout.windows:
        if w.room == room.index:
            holes.append((w.axis, w.position, w.width, w.sill, w.top))
    for h_axis, (px, pz), width, y0, y1 in holes:
        along, across = (px, pz) if h_axis == "x" else (pz, px)
        if h_axis == axis and abs(across - const) < 1e-6 and lo <= along <= hi:
            found.append(_Opening(along - width / 2.0, along + width / 2.0, y0, min(y1, wall_h)))
    return sorted(found, key=lambda o: o.lo)


def _skin_box(
    room: Room, edge: Edge, a: float, b: float, y0: float, y1: float
) -> tuple[tuple[float, float, float], tuple[float, float, float]]:
    """Box of the room's half-thickness skin on ``edge`` between ``a`` and ``b`` along the wall."""
    axis, const, _, _ = _edge_line(room, edge)
    inward = HALF_T if edge in ("north", "west") else -HALF_T
    c0, c1 = sorted((const, const + inward))
    if axis == "x":
        return ((_r(a), _r(y0), _r(c0)), (_r(b), _r(y1), _r(c1)))
    return ((_r(c0), _r(y0), _r(a)), (_r(c1), _r(y1), _r(b)))


def _wall_pieces(layout: _Layout, wall_h: float) -> list[WallPiece]:
    pieces: list[WallPiece] = []
    edges: tuple[Edge, ...] = ("north", "south", "west", "east")
    for room in layout.rooms:
        for edge in edges:
            _, _, lo, hi = _edge_line(room, edge)
            cursor = lo
            for op in _openings_on(layout, room, edge, wall_h):
                if op.lo > cursor:
                    pieces.append(
                        WallPiece(room=room.index, **_box_kw(room, edge, cursor, op.lo, 0.0, wall_h))
                    )
                if op.y0 > 0.0:  # below a window
                    pieces.append(WallPiece(room=room.index, **_box_kw(room, edge, op.lo, op.hi, 0.0, op.y0)))
                if op.y1 < wall_h:  # lintel above a door or window
                    pieces.append(
                        WallPiece(room=room.index, **_box_kw(room, edge, op.lo, op.hi, op.y1, wall_h))
                    )
                cursor = op.hi
            if cursor < hi:
                pieces.append(WallPiece(room=room.index, **_box_kw(room, edge, cursor, hi, 0.0, wall_h)))
    return pieces


def _box_kw(
    room: Room, edge: Edge, a: float, b: float, y0: float, y1: float
) -> dict[str, tuple[float, float, float]]:
    lo, hi = _skin_box(room, edge, a, b, y0, y1)
    return {"min": lo, "max": hi}


# ---- furniture ------------------------------------------------------------------------------

Placement = Literal["wall", "center", "corner", "beside", "around", "on", "hang"]


@dataclass(frozen=True)
class _Template:
    category: str
    size: tuple[tuple[float, float], tuple[float, float], tuple[float, float]]  # (w, h, d) ranges
    placement: Placement
    materials: tuple[str, ...]
    colours: tuple[str, ...]
    count: tuple[int, int] = (1, 1)
    parent: str | None = None  # category this one goes beside / around / on
    probability: float = 1.0
    lift: float = 0.0  # bottom height for hanging objects (centre height for "hang")


_WOODS = ("brown", "dark brown", "beige", "white", "black")
_SOFT = (
    "grey",
    "blue",
    "beige",
    "green",
    "red",
    "navy",
    "teal",
    "brown",
    "cream",
    "purple",
    "yellow",
    "orange",
)
_APPL = ("white", "silver", "black", "grey")
_ART = ("red", "blue", "yellow", "green", "orange", "purple", "teal", "pink")

_T = _Template
_TEMPLATES: dict[RoomKind, tuple[_Template, ...]] = {
    "living room": (
        _T("sofa", ((1.8, 2.4), (0.8, 0.9), (0.85, 0.95)), "wall", ("fabric", "leather"), _SOFT),
        _T("tv stand", ((1.2, 1.8), (0.45, 0.55), (0.4, 0.5)), "wall", ("wood",), _WOODS),
        _T("tv", ((1.0, 1.4), (0.6, 0.8), (0.06, 0.08)), "on", ("plastic",), ("black",), parent="tv stand"),
        _T("armchair", ((0.8, 0.95), (0.8, 0.95), (0.8, 0.9)), "wall", ("fabric", "leather"), _SOFT, (1, 2)),
        _T("coffee table", ((0.9, 1.2), (0.4, 0.45), (0.5, 0.7)), "center", ("wood", "glass"), _WOODS),
        _T("rug", ((2.0, 2.8), (0.01, 0.01), (1.5, 2.0)), "center", ("carpet",), _SOFT),
        _T("bookshelf", ((0.8, 1.2), (1.8, 2.0), (0.3, 0.38)), "wall", ("wood",), _WOODS, probability=0.8),
        _T("plant", ((0.4, 0.55), (0.9, 1.4), (0.4, 0.55)), "corner", ("ceramic",), ("green",), (1, 2)),
        _T("floor lamp", ((0.35, 0.45), (1.5, 1.7), (0.35, 0.45)), "corner", ("metal",), ("black", "silver")),
        _T(
            "piano",
            ((1.4, 1.55), (1.2, 1.3), (0.55, 0.62)),
            "wall",
            ("wood",),
            ("black", "dark brown", "white"),
            probability=0.35,
        ),
        _T("painting", ((0.6, 1.2), (0.5, 0.9), (0.03, 0.04)), "hang", ("wood",), _ART, (1, 2), lift=1.6),
    ),
    "bedroom": (
        _T("bed", ((1.4, 1.8), (0.95, 1.1), (2.0, 2.1)), "wall", ("wood", "fabric"), _SOFT),
        _T("nightstand", ((0.45, 0.55), (0.5, 0.6), (0.4, 0.45)), "beside", ("wood",), _WOODS, (2, 2), "bed"),
        _T(
            "table lamp",
            ((0.25, 0.3), (0.45, 0.55), (0.25, 0.3)),
            "on",
            ("ceramic", "metal"),
            _SOFT,
            parent="nightstand",
        ),
        _T("wardrobe", ((1.0, 1.6), (1.9, 2.1), (0.55, 0.62)), "wall", ("wood",), _WOODS),
        _T("dresser", ((0.9, 1.3), (0.8, 0.95), (0.45, 0.5)), "wall", ("wood",), _WOODS, probability=0.7),
        _T(
            "mirror",
            ((0.5, 0.7), (0.8, 1.1), (0.03, 0.04)),
            "hang",
            ("glass",),
            ("silver",),
            probability=0.5,
            lift=1.45,
        ),
        _T("rug", ((1.6, 2.2), (0.01, 0.01), (1.2, 1.6)), "center", ("carpet",), _SOFT, probability=0.6),
        _T("painting", ((0.5, 1.0), (0.4, 0.8), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
        _T(
            "plant",
            ((0.35, 0.45), (0.6, 1.0), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.5,
        ),
    ),
    "kitchen": (
        _T(
            "counter",
            ((1.6, 2.4), (0.9, 0.92), (0.6, 0.62)),
            "wall",
            ("marble", "wood", "stone"),
            _APPL + _WOODS,
        ),
        _T("sink", ((0.8, 1.0), (0.9, 0.92), (0.6, 0.62)), "wall", ("metal",), ("silver", "white")),
        _T("stove", ((0.6, 0.76), (0.9, 0.92), (0.6, 0.62)), "wall", ("metal",), _APPL),
        _T("fridge", ((0.7, 0.9), (1.75, 1.9), (0.65, 0.72)), "wall", ("metal",), _APPL),
        _T(
            "cabinet",
            ((0.8, 1.2), (0.7, 0.8), (0.35, 0.4)),
            "hang",
            ("wood",),
            (*_WOODS, "white"),
            lift=1.85,
        ),
        _T("table", ((1.0, 1.3), (0.74, 0.76), (0.7, 0.85)), "center", ("wood",), _WOODS, probability=0.6),
        _T("chair", ((0.42, 0.48), (0.85, 0.95), (0.45, 0.5)), "around", ("wood",), _WOODS, (2, 4), "table"),
        _T(
            "plant",
            ((0.25, 0.35), (0.4, 0.6), (0.25, 0.35)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.4,
        ),
    ),
    "dining room": (
        _T(
            "dining table",
            ((1.5, 2.0), (0.74, 0.76), (0.9, 1.0)),
            "center",
            ("wood", "glass", "marble"),
            _WOODS,
        ),
        _T(
            "chair",
            ((0.42, 0.48), (0.85, 0.95), (0.45, 0.5)),
            "around",
            ("wood", "fabric"),
            _WOODS + _SOFT,
            (4, 6),
            "dining table",
        ),
        _T("cabinet", ((1.2, 1.8), (0.8, 0.9), (0.45, 0.5)), "wall", ("wood",), _WOODS),
        _T("painting", ((0.8, 1.4), (0.6, 0.9), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
        _T("plant", ((0.4, 0.55), (0.9, 1.4), (0.4, 0.55)), "corner", ("ceramic", "wicker"), ("green",)),
        _T("rug", ((2.2, 3.0), (0.01, 0.01), (1.8, 2.2)), "center", ("carpet",), _SOFT, probability=0.4),
    ),
    "office": (
        _T("desk", ((1.2, 1.6), (0.74, 0.76), (0.6, 0.75)), "wall", ("wood", "metal"), _WOODS),
        _T(
            "office chair",
            ((0.55, 0.65), (0.95, 1.1), (0.55, 0.65)),
            "around",
            ("fabric", "leather"),
            ("black", "grey", "blue"),
            parent="desk",
        ),
        _T("bookshelf", ((0.8, 1.2), (1.8, 2.0), (0.3, 0.38)), "wall", ("wood",), _WOODS, (1, 2)),
        _T(
            "table lamp",
            ((0.2, 0.28), (0.4, 0.5), (0.2, 0.28)),
            "on",
            ("metal",),
            ("black", "silver", "green"),
            parent="desk",
        ),
        _T(
            "armchair",
            ((0.8, 0.9), (0.8, 0.9), (0.8, 0.9)),
            "corner",
            ("leather", "fabric"),
            _SOFT,
            probability=0.5,
        ),
        _T("plant", ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)), "corner", ("ceramic",), ("green",)),
        _T("painting", ((0.5, 0.9), (0.4, 0.7), (0.03, 0.04)), "hang", ("wood",), _ART, lift=1.6),
    ),
    "bathroom": (
        _T("toilet", ((0.38, 0.42), (0.75, 0.8), (0.65, 0.72)), "wall", ("ceramic",), ("white",)),
        _T("sink", ((0.6, 0.8), (0.85, 0.9), (0.45, 0.5)), "wall", ("ceramic", "marble"), ("white", "cream")),
        _T(
            "mirror",
            ((0.5, 0.7), (0.6, 0.8), (0.03, 0.04)),
            "hang",
            ("glass",),
            ("silver",),
            lift=1.55,
            parent="sink",
        ),
        _T(
            "bathtub",
            ((1.5, 1.7), (0.55, 0.6), (0.7, 0.8)),
            "wall",
            ("ceramic",),
            ("white",),
            probability=0.6,
        ),
        _T("shower", ((0.85, 0.95), (2.0, 2.0), (0.85, 0.95)), "corner", ("glass",), ("light blue",)),
        _T(
            "towel rack",
            ((0.5, 0.6), (0.9, 1.0), (0.15, 0.2)),
            "wall",
            ("metal",),
            ("silver",),
            probability=0.6,
        ),
    ),
    "laundry room": (
        _T(
            "washing machine",
            ((0.6, 0.62), (0.85, 0.88), (0.6, 0.62)),
            "wall",
            ("metal",),
            ("white", "silver"),
        ),
        _T(
            "dryer",
            ((0.6, 0.62), (0.85, 0.88), (0.6, 0.62)),
            "wall",
            ("metal",),
            ("white", "silver"),
            probability=0.7,
        ),
        _T("cabinet", ((0.8, 1.2), (1.8, 2.0), (0.4, 0.5)), "wall", ("wood",), (*_WOODS, "white")),
        _T(
            "laundry basket",
            ((0.4, 0.5), (0.5, 0.6), (0.35, 0.45)),
            "corner",
            ("wicker", "plastic"),
            ("beige", "white", "blue"),
        ),
        _T("sink", ((0.5, 0.6), (0.85, 0.9), (0.45, 0.5)), "wall", ("ceramic",), ("white",), probability=0.5),
    ),
    "entryway": (
        _T("bench", ((1.0, 1.3), (0.45, 0.5), (0.38, 0.45)), "wall", ("wood",), _WOODS),
        _T("shoe rack", ((0.7, 0.9), (0.5, 0.8), (0.3, 0.35)), "wall", ("wood", "metal"), _WOODS),
        _T("coat rack", ((0.4, 0.5), (1.7, 1.8), (0.4, 0.5)), "corner", ("wood", "metal"), _WOODS),
        _T("mirror", ((0.5, 0.7), (0.9, 1.2), (0.03, 0.04)), "hang", ("glass",), ("silver",), lift=1.5),
        _T(
            "plant",
            ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.7,
        ),
        _T("rug", ((1.0, 1.4), (0.01, 0.01), (0.7, 1.0)), "center", ("carpet",), _SOFT),
    ),
    "hallway": (
        _T("painting", ((0.6, 1.0), (0.5, 0.8), (0.03, 0.04)), "hang", ("wood",), _ART, (1, 3), lift=1.6),
        _T(
            "plant",
            ((0.35, 0.45), (0.7, 1.1), (0.35, 0.45)),
            "corner",
            ("ceramic",),
            ("green",),
            probability=0.7,
        ),
        _T("cabinet", ((0.8, 1.1), (0.8, 0.9), (0.3, 0.35)), "wall", ("wood",), _WOODS, probability=0.5),
    ),
}

#: every furniture category the generator can place
CATEGORIES: tuple[str, ...] = tuple(sorted({t.category for ts in _TEMPLATES.values() for t in ts}))

_YAW: dict[Edge, float] = {"north": 0.0, "south": math.pi, "west": math.pi / 2.0, "east": 3.0 * math.pi / 2.0}


@dataclass
class _Placer:
    """Places one room's furniture; rejects overlaps, door zones and windows behind tall objects."""

    rng: _Rng
    layout: _Layout
    room: Room
    placed: list[FurnitureObject]
    next_id: Callable[[], int]
    reachable: Callable[[list[FurnitureObject]], bool]

    def door_zones(self) -> list[tuple[float, float, float, float]]:
        zones = []
        for d in self.layout.doors:
            if self.room.index not in d.rooms:
                continue
            px, pz = d.position
            half = d.width / 2.0 + 0.3
            if d.axis == "x":
                zones.append((px - half, pz - DOOR_CLEARANCE_M, px + half, pz + DOOR_CLEARANCE_M))
            else:
                zones.append((px - DOOR_CLEARANCE_M, pz - half, px + DOOR_CLEARANCE_M, pz + half))
        return zones

    def wall_spans_blocked(self, edge: Edge, tall: bool) -> list[tuple[float, float]]:
        """Intervals along ``edge`` where a standing object may not go (doors; windows if tall)."""
        axis, const, _, _ = _edge_line(self.room, edge)
        spans = []
        for d in self.layout.doors:
            along, across = (
                (d.position[0], d.position[1]) if d.axis == "x" else (d.position[1], d.position[0])
            )
            if d.axis == axis and abs(across - const) < 1e-6:
                spans.append((along - d.width / 2.0 - 0.3, along + d.width / 2.0 + 0.3))
        fd = self.layout.front_door
        if fd is not None and fd.room == self.room.index and fd.axis == axis:
            spans.append((fd.position[0] - 0.8, fd.position[0] + 0.8))
        for w in self.layout.windows:
            along, across = (
                (w.position[0], w.position[1]) if w.axis == "x" else (w.position[1], w.position[0])
            )
            if w.room == self.room.index and w.axis == axis and abs(across - const) < 1e-6 and tall:
                spans.append((along - w.width / 2.0 - 0.05, along + w.width / 2.0 + 0.05))
        return spans

    def free(self, fp: tuple[float, float, float, float], blocks: bool, hang: bool) -> bool:
        ix0, iz0, ix1, iz1 = self.room.interior
        eps = 1e-6
        if fp[0] < ix0 - eps or fp[1] < iz0 - eps or fp[2] > ix1 + eps or fp[3] > iz1 + eps:
            return False
        if hang:
            return all(
                not _overlap(fp, o.footprint(), 0.05)
                for o in self.placed
                if o.against is not None and not o.blocks
            )
        if not blocks:
            return True
        if any(_overlap(fp, z, 0.0) for z in self.door_zones()):
            return False
        return all(not (o.blocks and _overlap(fp, o.footprint(), 0.05)) for o in self.placed)

    def make(
        self,
        t: _Template,
        size: tuple[float, float, float],
        xz: tuple[float, float],
        yaw: float,
        y0: float,
        against: Edge | None,
    ) -> FurnitureObject:
        blocks = y0 < AGENT_BODY_HEIGHT_M and size[1] > 0.05 and t.placement != "hang"
        return FurnitureObject(
            id=-1,
            category=t.category,
            colour=self.rng.choice(t.colours),
            material=self.rng.choice(t.materials),
            room=self.room.index,
            position=(_r(xz[0]), _r(y0 + size[1] / 2.0), _r(xz[1])),
            yaw_rad=_r(yaw),
            size=(_r(size[0]), _r(size[1]), _r(size[2])),
            blocks=blocks,
            against=against,
        )

    def against_wall(
        self, size: tuple[float, float, float], edge: Edge, along: float, inset: float = 0.02
    ) -> tuple[float, float]:
        ix0, iz0, ix1, iz1 = self.room.interior
        d = size[2] / 2.0 + inset
        if edge == "north":
            return (along, iz0 + d)
        if edge == "south":
            return (along, iz1 - d)
        if edge == "west":
            return (ix0 + d, along)
        return (ix1 - d, along)

    def edge_span(self, edge: Edge) -> tuple[float, float]:
        ix0, iz0, ix1, iz1 = self.room.interior
        return (ix0, ix1) if edge in ("north", "south") else (iz0, iz1)

    def try_wall(
        self, t: _Template, size: tuple[float, float, float], tries: int = 24
    ) -> FurnitureObject | None:
        edges: list[Edge] = ["north", "south", "west", "east"]
        hang = t.placement == "hang"
        for _ in range(tries):
            edge = edges[self.rng.integers(0, 3)]
            lo, hi = self.edge_span(edge)
            half = size[0] / 2.0
            if hi - lo < size[0] + 0.02:
                continue
            along = self.rng.uniform(lo + half + 0.01, hi - half - 0.01)
            # beds, sofas and dressers may stand under a window; taller things may not
            tall = size[1] > WINDOW_SILL_M + 0.25 or hang
            if any(
                a - half < s1 and s0 < a + half
                for s0, s1 in self.wall_spans_blocked(edge, tall)
                for a in (along,)
            ):
                continue
            xz = self.against_wall(size, edge, along, 0.005 if hang else 0.02)
            y0 = (t.lift - size[1] / 2.0) if hang else 0.0
            obj = self.make(t, size, xz, _YAW[edge], y0, edge)
            if self.free(obj.footprint(), obj.blocks, hang) and self.accept(obj):
                return obj
        return None

    def try_corner(self, t: _Template, size: tuple[float, float, float]) -> FurnitureObject | None:
        ix0, iz0, ix1, iz1 = self.room.interior
        corners = [(ix0, iz0, "north"), (ix1, iz0, "north"), (ix0, iz1, "south"), (ix1, iz1, "south")]
        start = self.rng.integers(0, 3)
        for k in range(4):
            cx, cz, edge = corners[(start + k) % 4]
            sx = 1.0 if cx == ix0 else -1.0
            sz = 1.0 if cz == iz0 else -1.0
            xz = (cx + sx * (size[0] / 2.0 + 0.02), cz + sz * (size[2] / 2.0 + 0.02))
            e: Edge = "north" if edge == "north" else "south"
            obj = self.make(t, size, xz, _YAW[e], 0.0, e)
            if self.free(obj.footprint(), obj.blocks, False) and self.accept(obj):
                return obj
        return None

    def try_center(self, t: _Template, size: tuple[float, float, float]) -> FurnitureObject | None:
        cx, cz = self.room.center_xz
        ix0, iz0, ix1, iz1 = self.room.interior
        long_x = (ix1 - ix0) >= (iz1 - iz0)
        yaw = 0.0 if long_x else math.pi / 2.0
        for k in range(12):
            jitter = 0.0 if k == 0 else 0.6
            xz = (cx + self.rng.uniform(-jitter, jitter), cz + self.rng.uniform(-jitter, jitter))
            obj = self.make(t, size, xz, yaw, 0.0, None)
            if self.free(obj.footprint(), obj.blocks, False) and self.accept(obj):
                return obj
        return None

    def try_beside(
        self, t: _Template, size: tuple[float, float, float], parent: FurnitureObject, side: int
    ) -> FurnitureObject | None:
        # along the parent's wall, to its left (side=-1) or right (+1)
        if parent.against is None:
            return None
        edge = parent.against
        fp = parent.footprint()
        if edge in ("north", "south"):
            along = (fp[0] - size[0] / 2.0 - 0.05) if side < 0 else (fp[2] + size[0] / 2.0 + 0.05)
        else:
            along = (fp[1] - size[0] / 2.0 - 0.05) if side < 0 else (fp[3] + size[0] / 2.0 + 0.05)
        xz = self.against_wall(size, edge, along)
        obj = self.make(t, size, xz, _YAW[edge], 0.0, edge)
        if self.free(obj.footprint(), obj.blocks, False) and self.accept(obj):
            return obj
        return None

    def try_around(
        self, t: _Template, size: tuple[float, float, float], parent: FurnitureObject, slot: int
    ) -> FurnitureObject | None:
        fp = parent.footprint()
        cx, cz = (fp[0] + fp[2]) / 2.0, (fp[1] + fp[3]) / 2.0
        if parent.against is not None:  # a desk: the chair stands in front of it
            yaw_front = _YAW[parent.against]
            fx, fz = math.sin(yaw_front), math.cos(yaw_front)
            half_d = parent.size[2] / 2.0
            xz = (cx + fx * (half_d + size[2] / 2.0 - 0.1), cz + fz * (half_d + size[2] / 2.0 - 0.1))
            yaw = yaw_front + math.pi
        else:
            # slots: two long sides of the table, then its ends
            long_x = (fp[2] - fp[0]) >= (fp[3] - fp[1])
            half_long = ((fp[2] - fp[0]) if long_x else (fp[3] - fp[1])) / 2.0
            half_short = ((fp[3] - fp[1]) if long_x else (fp[2] - fp[0])) / 2.0
            pairs = max(1, min(2, int(half_long * 2.0 / 0.6)))
            offsets = [0.0] if pairs == 1 else [-half_long / 2.0, half_long / 2.0]
            slots = [(o, s) for o in offsets for s in (-1.0, 1.0)] + [(s * 9.0, 0.0) for s in (-1.0, 1.0)]
            if slot >= len(slots):
                return None
            o, s = slots[slot]
            dist = half_short + size[2] / 2.0 - 0.05
            if abs(o) > 5.0:  # an end seat
                along = math.copysign(half_long + size[2] / 2.0 - 0.05, o)
                xz = (cx + along, cz) if long_x else (cx, cz + along)
                yaw = (
                    (math.pi / 2.0 if along < 0 else 3.0 * math.pi / 2.0)
                    if long_x
                    else (0.0 if along < 0 else math.pi)
                )
            else:
                xz = (cx + o, cz + s * dist) if long_x else (cx + s * dist, cz + o)
                yaw = (
                    (0.0 if s < 0 else math.pi)
                    if long_x
                    else (math.pi / 2.0 if s < 0 else 3.0 * math.pi / 2.0)
                )
        obj = self.make(t, size, xz, yaw % (2.0 * math.pi), 0.0, None)
        others = [o for o in self.placed if o.id != parent.id]
        ok = (
            self.free(obj.footprint(), False, False)
            and all(not (o.blocks and _overlap(obj.footprint(), o.footprint(), 0.02)) for o in others)
            and not any(_overlap(obj.footprint(), z, 0.0) for z in self.door_zones())
        )
        if ok and self.accept(obj):
            return obj
        return None

    def try_on(
        self, t: _Template, size: tuple[float, float, float], parent: FurnitureObject
    ) -> FurnitureObject:
        px, py, pz = parent.position
        top = py + parent.size[1] / 2.0
        offset = 0.0
        if parent.category == "desk":  # the lamp stands at one end of the desk
            offset = parent.size[0] / 2.0 - size[0] / 2.0 - 0.05
        yaw = parent.yaw_rad
        ox, oz = offset * math.cos(yaw), -offset * math.sin(yaw)
        return self.make(t, size, (px + ox, pz + oz), yaw, top, parent.against)

    def hang_over(
        self, t: _Template, size: tuple[float, float, float], parent: FurnitureObject
    ) -> FurnitureObject:
        px, _, pz = parent.position
        edge = parent.against or "north"
        along = px if edge in ("north", "south") else pz
        xz = self.against_wall(size, edge, along, 0.005)
        return self.make(t, size, xz, _YAW[edge], t.lift - size[1] / 2.0, edge)

    def accept(self, obj: FurnitureObject) -> bool:
        if not obj.blocks:
            return True
        return self.reachable([*self.placed, obj])

    def place(self) -> None:
        for t in _TEMPLATES[self.room.kind]:
            if t.probability < 1.0 and not self.rng.chance(t.probability):
                continue
            count = self.rng.integers(*t.count)
            parents = [o for o in self.placed if o.room == self.room.index and o.category == t.parent]
            for k in range(count):
                size = (
                    _r(self.rng.uniform(*t.size[0])),
                    _r(self.rng.uniform(*t.size[1])),
                    _r(self.rng.uniform(*t.size[2])),
                )
                obj = self._one(t, size, parents, k)
                if obj is not None:
                    obj = obj.model_copy(update={"id": self.next_id()})
                    self.placed.append(obj)

    def _one(
        self, t: _Template, size: tuple[float, float, float], parents: list[FurnitureObject], k: int
    ) -> FurnitureObject | None:
        if t.parent is not None and not parents:
            return None
        if t.placement in ("wall", "hang") and t.parent is None:
            # the room's defining piece (the first template: bed, sofa, toilet, ...) gets more tries
            first = t is _TEMPLATES[self.room.kind][0]
            return self.try_wall(t, size, tries=80 if first else 24)
        if t.placement == "hang":
            return self.hang_over(t, size, parents[0])
        if t.placement == "corner":
            return self.try_corner(t, size)
        if t.placement == "center":
            return self.try_center(t, size)
        if t.placement == "beside":
            return self.try_beside(t, size, parents[0], -1 if k == 0 else 1)
        if t.placement == "around":
            return self.try_around(t, size, parents[0], k)
        if t.placement == "on":
            return self.try_on(t, size, parents[min(k, len(parents) - 1)])
        raise AssertionError(t.placement)


def _overlap(a: tuple[float, float, float, float], b: tuple[float, float, float, float], gap: float) -> bool:
    return a[0] < b[2] + gap and b[0] < a[2] + gap and a[1] < b[3] + gap and b[1] < a[3] + gap


def _furnish(
    rng: _Rng, layout: _Layout, walls: list[WallPiece], wall_h: float, seed: int
) -> list[FurnitureObject]:
    from evals.world.navigation import rooms_connected

    placed: list[FurnitureObject] = []
    counter = [0]

    def next_id() -> int:
        counter[0] += 1
        return counter[0] - 1

    def reachable(objs: list[FurnitureObject]) -> bool:
        trial = HouseSpec(
            seed=seed,
            wall_height=wall_h,
            rooms=tuple(layout.rooms),
            doors=tuple(layout.doors),
            windows=tuple(layout.windows),
            front_door=layout.front_door,
            walls=tuple(walls),
            objects=tuple(objs),
        )
        return rooms_connected(trial)

    for room in layout.rooms:
        _Placer(rng, layout, room, placed, next_id, reachable).place()
    return placed


def generate_house(seed: int) -> HouseSpec:
    """The house of ``seed`` (any int >= 0): same seed, identical spec (and JSON)."""
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise TypeError(f"house seed must be an int, got {type(seed).__name__}")
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    rng = _Rng(int(seed))
    layout = _layout(rng)
    walls = _wall_pieces(layout, WALL_HEIGHT_M)
    objects = _furnish(rng, layout, walls, WALL_HEIGHT_M, int(seed))
    return HouseSpec(
        seed=int(seed),
        rooms=tuple(layout.rooms),
        doors=tuple(layout.doors),
        windows=tuple(layout.windows),
        front_door=layout.front_door,
        walls=tuple(walls),
        objects=tuple(objects),
    )
