"""The wall pieces of a generated house (graph/README.md §1; evals/world/house.py): every room edge
as boxes around its openings (doors, archways, windows, the front door)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

from evals.world.floorplan import HouseLayout
from evals.world.layouts import r3
from evals.world.spec import (
    DOOR_HEIGHT_M,
    HALF_T,
    Edge,
    Room,
    WallPiece,
)

_r = r3

# ---- wall pieces ----------------------------------------------------------------------------


@dataclass(frozen=True)
class _Opening:
    lo: float  # along the wall
    hi: float
    y0: float  # bottom of the hole
    y1: float  # top of the hole


def edge_line(room: Room, edge: Edge) -> tuple[Literal["x", "z"], float, float, float]:
    """``(axis, const, lo, hi)`` of a room edge: the wall runs along ``axis`` at ``const``."""
    if edge == "north":
        return ("x", room.z0, room.x0, room.x1)
    if edge == "south":
        return ("x", room.z1, room.x0, room.x1)
    if edge == "west":
        return ("z", room.x0, room.z0, room.z1)
    return ("z", room.x1, room.z0, room.z1)


def _openings_on(layout: HouseLayout, room: Room, edge: Edge, wall_h: float) -> list[_Opening]:
    axis, const, lo, hi = edge_line(room, edge)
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
    axis, const, _, _ = edge_line(room, edge)
    inward = HALF_T if edge in ("north", "west") else -HALF_T
    c0, c1 = sorted((const, const + inward))
    if axis == "x":
        return ((_r(a), _r(y0), _r(c0)), (_r(b), _r(y1), _r(c1)))
    return ((_r(c0), _r(y0), _r(a)), (_r(c1), _r(y1), _r(b)))


def wall_pieces(layout: HouseLayout, wall_h: float) -> list[WallPiece]:
    pieces: list[WallPiece] = []
    edges: tuple[Edge, ...] = ("north", "south", "west", "east")
    for room in layout.rooms:
        for edge in edges:
            _, _, lo, hi = edge_line(room, edge)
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
