"""The floor plan of a generated house (graph/README.md §1; evals/world/house.py): the rooms of a
layout family's plan (:mod:`evals.world.layouts`) with their floors and walls' colours, the doors,
double doors and archways between rooms that share a wall, the windows and the front door in outside
walls."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

from evals.world.layouts import (
    LayoutFamily,
    LinkStyle,
    Plan,
    RoomKind,
    draw_plan,
    r3,
    shared_wall,
)
from evals.world.layouts import Rng as _Rng
from evals.world.spec import (
    DOUBLE_DOOR_M,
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
    Room,
    WallPiece,
    Window,
)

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
class HouseLayout:
    """The floor plan being built: rooms, doors, windows and the front door."""

    rooms: list[Room] = field(default_factory=list)
    doors: list[Door] = field(default_factory=list)
    windows: list[Window] = field(default_factory=list)
    front_door: FrontDoor | None = None

    def spec(
        self,
        seed: int,
        walls: Sequence[WallPiece],
        objects: Sequence[FurnitureObject],
        *,
        family: LayoutFamily = "corridor",
        wall_height: float = WALL_HEIGHT_M,
    ) -> HouseSpec:
        """The house spec of this plan with its wall pieces and furniture."""
        return HouseSpec(
            seed=seed,
            family=family,
            wall_height=wall_height,
            rooms=tuple(self.rooms),
            doors=tuple(self.doors),
            windows=tuple(self.windows),
            front_door=self.front_door,
            walls=tuple(walls),
            objects=tuple(objects),
        )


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


def _add_openings_outside(rng: _Rng, plan: Plan, out: HouseLayout) -> None:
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


def build_layout(rng: _Rng, family: LayoutFamily) -> tuple[LayoutFamily, HouseLayout]:
    plan = draw_plan(rng, family)
    names = _names([r.kind for r in plan.rooms], [r.width * r.depth for r in plan.rooms])
    out = HouseLayout()
    for i, (pr, name) in enumerate(zip(plan.rooms, names, strict=True)):
        out.rooms.append(_make_room(rng, i, pr.kind, pr.name or name, (pr.x0, pr.z0, pr.x1, pr.z1)))
    for a, b, style in plan.links:
        out.doors.append(_link_door(rng, plan, a, b, style))
    _add_openings_outside(rng, plan, out)
    return plan.family, out
