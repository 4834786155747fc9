"""Seeded procedural houses: rooms, doors, windows, wall pieces and furniture as a JSON-able spec.

Public API (kept small and stable; other modules build on it):

- :func:`generate_house` ``(seed) -> HouseSpec``: the same seed gives the identical house, on any
  machine (numpy PCG64 draws, every length rounded to 1 mm).
- :func:`load_verified` ``(path) -> HouseSpec``: a spec file that must equal what this generator
  builds from its seed.
- :func:`house_from_scene_id` ``(scene_id, houses_dir=None)``: the house an R2R-CE ``scene_id`` names:
  its spec file in ``houses_dir`` when there is one, else generated; a clear error otherwise.

The spec, its frames and units are :mod:`evals.world.spec`.

Layout: a floor plan of one of the layout families of :mod:`evals.world.layouts` (a straight
corridor, an L/T-shaped hallway, an open plan without hallway, rooms reached through rooms, a
central foyer): axis-aligned room boxes, doors, double doors and wide archways between rooms that
share a wall, windows and the front door in outside walls. Furniture is placed by room-kind
templates (:mod:`evals.world.furniture`: against walls, beds with nightstands, chairs around
tables, lamps on nightstands, paintings on walls) and never inside a door's clearance zone; the
generator checks with the navigable grid that every room and every door stays reachable.

Scenes are assets: an episode file's houses are the spec files beside it
(``houses/house_NNNNNN.json``, see :func:`house_from_scene_id`); ``generate_house`` only creates
specs, and a spec keeps loading, rendering and navigating the same when the generator changes
(``generator_version`` says which generator wrote it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from evals.world.furniture import DEFINING_PIECES, TEMPLATES, Template
from evals.world.layouts import (
    LAYOUT_FAMILIES as LAYOUT_FAMILIES,
)
from evals.world.layouts import (
    ROOM_KINDS as ROOM_KINDS,
)
from evals.world.layouts import (
    LayoutFamily,
    LinkStyle,
    Plan,
    RoomKind,
    draw_plan,
    family_for_seed,
    r3,
    shared_wall,
)
from evals.world.layouts import Rng as _Rng
from evals.world.navigation import rooms_connected
from evals.world.spec import (
    AGENT_BODY_HEIGHT_M,
    DOOR_CLEARANCE_M,
    DOOR_HEIGHT_M,
    DOUBLE_DOOR_M,
    GENERATOR_VERSION,
    HALF_T,
    SINGLE_DOOR_M,
    WALL_HEIGHT_M,
    WINDOW_SILL_M,
    WINDOW_TOP_M,
    Door,
    Edge,
    FrontDoor,
    FurnitureObject,
    HouseSpec,
    HouseSpecError,
    Room,
    WallPiece,
    Window,
    scene_id_for_seed,
    seed_from_scene_id,
)


def house_from_scene_id(scene_id: str, houses_dir: str | Path | None = None) -> HouseSpec:
    """The house a ``scene_id`` names: its spec file ``houses_dir/<scene_id>.json`` when there is
    one (the scene as it was written), else generated from the seed by today's generator.
    ``ValueError`` naming the scene when it is no generated house."""
    seed = seed_from_scene_id(scene_id)
    if houses_dir is not None:
        path = Path(houses_dir) / f"{scene_id_for_seed(seed)}.json"
        if path.is_file():
            spec = HouseSpec.load(path)
            if spec.seed != seed:
                raise HouseSpecError(f"{path}: holds the house of seed {spec.seed}, not {scene_id}")
            return spec
    return generate_house(seed)


def load_verified(path: str | Path) -> HouseSpec:
    """The spec in ``path`` (:meth:`HouseSpec.load`), which must also equal
    ``generate_house(spec.seed)``: only a spec written by this generator version can."""
    p = Path(path)
    spec = HouseSpec.load(p)
    if spec.generator_version != GENERATOR_VERSION:
        raise HouseSpecError(
            f"{p}: written by generator version {spec.generator_version}; this is version "
            f"{GENERATOR_VERSION}, which builds other houses from the same seed "
            "(load it with HouseSpec.load)"
        )
    if generate_house(spec.seed) != spec:
        raise HouseSpecError(f"{p}: house spec differs from generate_house({spec.seed})")
    return spec


# ---- generator ------------------------------------------------------------------------------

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


_r = r3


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


def _names(kinds: Sequence[RoomKind], areas: Sequence[float]) -> list[str]:
    """``"bedroom"``, or ``"bedroom 1"``, ``"bedroom 2"`` when there are several; the largest bedroom
    is the master bedroom."""
    counts = {k: kinds.count(k) for k in kinds}
    beds = [i for i, k in enumerate(kinds) if k == "bedroom"]
    master = max(beds, key=lambda i: areas[i]) if len(beds) > 1 else -1
    seen: dict[RoomKind, int] = {}
    names: list[str] = []
    for i, k in enumerate(kinds):
        if counts[k] == 1:
            names.append(k)
        elif i == master:
            names.append("master bedroom")
        else:
            seen[k] = seen.get(k, 0) + 1
            names.append(f"{k} {seen[k] + int(k == 'bedroom')}")
    return names


def _door_on(rng: _Rng, lo: float, hi: float, width: float) -> float | None:
    """Centre of an opening of ``width`` on the span ``[lo, hi]`` keeping 0.25 m from each end."""
    a, b = lo + HALF_T + 0.25 + width / 2.0, hi - HALF_T - 0.25 - width / 2.0
    if b < a:
        return None
    return _r(rng.uniform(a, b))


#: the widest open archway between two parts of an open plan, metres
MAX_OPENING_M = 4.0


def _link_door(rng: _Rng, plan: Plan, a: int, b: int, style: LinkStyle) -> Door:
    wall = shared_wall(plan.rooms[a], plan.rooms[b])
    assert wall is not None, "plan_problems checked every link"
    kind: Literal["single", "double", "opening"] = "single"
    width = SINGLE_DOOR_M
    if style == "open":
        open_w = _r(min(MAX_OPENING_M, wall.length - 2.0 * (HALF_T + 0.25) - 0.01))
        if open_w >= DOUBLE_DOOR_M:
            kind, width = "opening", open_w
    if style in ("double", "open") and kind == "single" and wall.length >= DOUBLE_DOOR_M + 0.6:
        kind, width = "double", DOUBLE_DOOR_M
    along = _door_on(rng, wall.lo, wall.hi, width)
    assert along is not None, "a link's wall is long enough for a single door"
    position = (along, wall.const) if wall.axis == "x" else (wall.const, along)
    return Door(rooms=(a, b), position=position, width=width, axis=wall.axis, kind=kind)


def _exterior_spans(plan: Plan, i: int) -> list[tuple[Edge, float, float]]:
    """Pieces of room ``i``'s edges that no other room shares (outside walls), longest first."""
    room = plan.rooms[i]
    out: list[tuple[Edge, float, float]] = []
    edges: tuple[tuple[Edge, Literal["x", "z"], float, float, float], ...] = (
        ("north", "x", room.z0, room.x0, room.x1),
        ("south", "x", room.z1, room.x0, room.x1),
        ("west", "z", room.x0, room.z0, room.z1),
        ("east", "z", room.x1, room.z0, room.z1),
    )
    for edge, axis, const, lo, hi in edges:
        covered = []
        for j in range(len(plan.rooms)):
            wall = shared_wall(room, plan.rooms[j]) if j != i else None
            if wall is not None and wall.axis == axis and abs(wall.const - const) < 1e-6:
                covered.append((wall.lo, wall.hi))
        cursor = lo
        for c0, c1 in sorted(covered):
            if c0 - cursor > 0.05:
                out.append((edge, cursor, c0))
            cursor = max(cursor, c1)
        if hi - cursor > 0.05:
            out.append((edge, cursor, hi))
    return sorted(out, key=lambda e: -(e[2] - e[1]))


def _edge_position(room: Room, edge: Edge, along: float) -> tuple[tuple[float, float], Literal["x", "z"]]:
    if edge == "north":
        return (along, room.z0), "x"
    if edge == "south":
        return (along, room.z1), "x"
    return ((room.x0 if edge == "west" else room.x1), along), "z"


def _add_openings_outside(rng: _Rng, plan: Plan, out: _Layout) -> None:
    """The front door in the entrance's longest outside wall, then windows in outside walls."""
    fd_span: tuple[int, Edge, float, float] | None = None
    entrance = out.rooms[plan.entrance]
    for edge, lo, hi in _exterior_spans(plan, plan.entrance):
        x = _door_on(rng, lo, hi, 1.0)
        if x is not None:
            position, axis = _edge_position(entrance, edge, x)
            out.front_door = FrontDoor(room=entrance.index, position=position, width=1.0, axis=axis)
            fd_span = (entrance.index, edge, lo, hi)
            break
    for room in out.rooms:
        small = room.kind in ("bathroom", "laundry room")
        walls_with_windows = 0
        for k, (edge, lo, hi) in enumerate(_exterior_spans(plan, room.index)):
            if fd_span == (room.index, edge, lo, hi) or walls_with_windows == 2:
                continue
            if room.kind == "hallway" and not rng.chance(0.3):
                continue
            if k > 0 and not rng.chance(0.6):
                continue
            n = 1 if small or hi - lo < 3.5 else rng.integers(1, 2)
            span = (hi - lo) / n
            placed = False
            for j in range(n):
                width = _r(
                    rng.uniform(0.6, 0.8) if small else rng.uniform(1.0, max(1.0, min(1.8, span - 0.8)))
                )
                along = _door_on(rng, lo + j * span, lo + (j + 1) * span, width)
                if along is None:
                    continue
                position, axis = _edge_position(room, edge, along)
                sill = 1.4 if small else WINDOW_SILL_M
                out.windows.append(
                    Window(
                        room=room.index,
                        position=position,
                        width=width,
                        axis=axis,
                        sill=sill,
                        top=WINDOW_TOP_M,
                    )
                )
                placed = True
            walls_with_windows += int(placed)


def _layout(rng: _Rng, family: LayoutFamily) -> tuple[LayoutFamily, _Layout]:
    plan = draw_plan(rng, family)
    names = _names([r.kind for r in plan.rooms], [r.width * r.depth for r in plan.rooms])
    out = _Layout()
    for i, (pr, name) in enumerate(zip(plan.rooms, names, strict=True)):
        out.rooms.append(_make_room(rng, i, pr.kind, pr.name or name, (pr.x0, pr.z0, pr.x1, pr.z1)))
    for a, b, style in plan.links:
        out.doors.append(_link_door(rng, plan, a, b, style))
    _add_openings_outside(rng, plan, out)
    return plan.family, out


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


# ---- furniture placement (the catalogue is evals.world.furniture) ----------------------------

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
            fd_along, fd_across = (
                (fd.position[0], fd.position[1]) if axis == "x" else (fd.position[1], fd.position[0])
            )
            if abs(fd_across - const) < 1e-6:
                spans.append((fd_along - 0.8, fd_along + 0.8))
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
        t: Template,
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
        self, t: Template, size: tuple[float, float, float], tries: int = 24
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

    def try_corner(self, t: Template, size: tuple[float, float, float]) -> FurnitureObject | None:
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

    def try_center(self, t: Template, size: tuple[float, float, float]) -> FurnitureObject | None:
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
        self, t: Template, size: tuple[float, float, float], parent: FurnitureObject, side: int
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
        self, t: Template, size: tuple[float, float, float], parent: FurnitureObject, slot: int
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
        self, t: Template, size: tuple[float, float, float], parent: FurnitureObject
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
        self, t: Template, size: tuple[float, float, float], parent: FurnitureObject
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
        for t in TEMPLATES[self.room.kind]:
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
        self, t: Template, size: tuple[float, float, float], parents: list[FurnitureObject], k: int
    ) -> FurnitureObject | None:
        if t.parent is not None and not parents:
            return None
        if t.placement in ("wall", "hang") and t.parent is None:
            # the room's defining piece (the first template: bed, sofa, toilet, ...) gets more tries
            first = t is TEMPLATES[self.room.kind][0]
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


#: plans drawn at most per house (the last one is kept even when a defining piece is missing)
_HOUSE_DRAWS = 8


def _unfurnished(layout: _Layout, objects: Sequence[FurnitureObject]) -> list[int]:
    """Rooms whose defining piece could not be placed."""
    have = {(o.room, o.category) for o in objects}
    return [
        r.index
        for r in layout.rooms
        if r.kind in DEFINING_PIECES and (r.index, DEFINING_PIECES[r.kind]) not in have
    ]


def generate_house(seed: int) -> HouseSpec:
    """The house of ``seed`` (any int >= 0): same seed, identical spec (and JSON)."""
    if not isinstance(seed, int | np.integer) or isinstance(seed, bool):
        raise TypeError(f"house seed must be an int, got {type(seed).__name__}")
    if seed < 0:
        raise ValueError(f"house seed must be >= 0, got {seed}")
    rng = _Rng(int(seed))
    for _ in range(_HOUSE_DRAWS):
        family, layout = _layout(rng, family_for_seed(int(seed)))
        walls = _wall_pieces(layout, WALL_HEIGHT_M)
        objects = _furnish(rng, layout, walls, WALL_HEIGHT_M, int(seed))
        if not _unfurnished(layout, objects):
            break
    return HouseSpec(
        seed=int(seed),
        family=family,
        rooms=tuple(layout.rooms),
        doors=tuple(layout.doors),
        windows=tuple(layout.windows),
        front_door=layout.front_door,
        walls=tuple(walls),
        objects=tuple(objects),
    )
