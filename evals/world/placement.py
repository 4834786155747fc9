"""Furniture placement in a generated house (graph/README.md §1; evals/world/house.py; the catalogue
is :mod:`evals.world.furniture`): room-kind templates against walls, beds with nightstands, chairs
around tables, lamps on nightstands, paintings on walls, never in a door's clearance zone, every
room and door kept reachable on the navigable grid."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

from evals.world.floorplan import HouseLayout
from evals.world.furniture import DEFINING_PIECES, TEMPLATES, Template
from evals.world.layouts import Rng as _Rng
from evals.world.layouts import r3
from evals.world.navigation import rooms_connected
from evals.world.spec import (
    AGENT_BODY_HEIGHT_M,
    DOOR_CLEARANCE_M,
    WINDOW_SILL_M,
    Edge,
    FurnitureObject,
    Room,
    WallPiece,
)
from evals.world.walls import edge_line

_r = r3

# ---- furniture placement (the catalogue is evals.world.furniture) ----------------------------

_YAW: dict[Edge, float] = {"north": 0.0, "south": math.pi, "west": math.pi / 2.0, "east": 3.0 * math.pi / 2.0}


@dataclass
class _Placer:
    """Places one room's furniture; rejects overlaps, door zones and windows behind tall objects."""

    rng: _Rng
    layout: HouseLayout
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
        axis, const, _, _ = edge_line(self.room, edge)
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


def furnish(
    rng: _Rng, layout: HouseLayout, walls: list[WallPiece], wall_h: float, seed: int
) -> list[FurnitureObject]:
    placed: list[FurnitureObject] = []
    counter = [0]

    def next_id() -> int:
        counter[0] += 1
        return counter[0] - 1

    def reachable(objs: list[FurnitureObject]) -> bool:
        return rooms_connected(layout.spec(seed, walls, objs, wall_height=wall_h))

    for room in layout.rooms:
        _Placer(rng, layout, room, placed, next_id, reachable).place()
    return placed


def unfurnished_rooms(layout: HouseLayout, objects: Sequence[FurnitureObject]) -> list[int]:
    """Rooms whose defining piece could not be placed."""
    have = {(o.room, o.category) for o in objects}
    return [
        r.index
        for r in layout.rooms
        if r.kind in DEFINING_PIECES and (r.index, DEFINING_PIECES[r.kind]) not in have
    ]
