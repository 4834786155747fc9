"""Statistics of the generated world: floor plans, paths and instructions (``lgvln world stats``).

Plans, per house: its layout family; rooms (hallways counted); doors per room (every opening
between two rooms counts once for each of them: single and double doors and open archways);
hallways (rooms of kind ``hallway``); whether it is a *two-row corridor plan* (one hallway box
spanning at least 80 % of the house along its long axis, every other room wholly on one side of
it: the only plan of generator version 2); and how many rooms are reached *through rooms*: rooms
whose every route from the entrance passes through a room that is neither a hallway nor the
entrance (an en-suite bathroom, a kitchen behind the dining room).

Paths, per episode, on the taut shortest path from start to goal: the rooms it passes (start
and goal rooms included; a clipped corner of less than 0.5 m is no visit), its turns (corners of
at least 40 deg, as the instruction writer reads them) and its geodesic length. Instructions:
words (whitespace-separated, as R2R's 26.5 words per instruction are counted) and
sub-instructions (the writer's ground-truth segmentation, as Fine-Grained R2R's 3.7).
"""

from __future__ import annotations

import statistics
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evals.world import navigation as nav
from evals.world.layouts import LAYOUT_FAMILIES
from evals.world.paths import densify, path_turns, room_runs
from evals.world.spec import HouseSpec

#: a hallway box spanning this share of the house makes a two-row corridor plan
TWO_ROW_SPAN = 0.8
_EPS = 1e-6


def two_row_corridor(house: HouseSpec) -> bool:
    """One hallway box spans at least 80 % of the house along its long axis and every other room
    lies wholly on one side of it."""
    bx0, bz0, bx1, bz1 = house.bounds_xz
    for h in house.rooms:
        if h.kind != "hallway":
            continue
        along_x = (h.x1 - h.x0) >= (h.z1 - h.z0)
        if along_x:
            span = (h.x1 - h.x0) / (bx1 - bx0)
            sided = all(r.z1 <= h.z0 + _EPS or r.z0 >= h.z1 - _EPS for r in house.rooms if r.index != h.index)
        else:
            span = (h.z1 - h.z0) / (bz1 - bz0)
            sided = all(r.x1 <= h.x0 + _EPS or r.x0 >= h.x1 - _EPS for r in house.rooms if r.index != h.index)
        if span >= TWO_ROW_SPAN - _EPS and sided:
            return True
    return False


def door_graph(house: HouseSpec) -> dict[int, set[int]]:
    """Room index -> the rooms an opening leads to."""
    graph: dict[int, set[int]] = {r.index: set() for r in house.rooms}
    for d in house.doors:
        a, b = d.rooms
        graph[a].add(b)
        graph[b].add(a)
    return graph


def entrance(house: HouseSpec) -> int:
    """The room of the front door; without one, the first entryway, living room or hallway."""
    if house.front_door is not None:
        return house.front_door.room
    for kind in ("entryway", "living room", "hallway"):
        for r in house.rooms:
            if r.kind == kind:
                return r.index
    return 0


def reachable_rooms(house: HouseSpec, start: int, avoid: frozenset[int] = frozenset()) -> set[int]:
    """Rooms reachable from ``start`` through openings without entering the rooms of ``avoid``."""
    graph = door_graph(house)
    seen, todo = {start}, [start]
    while todo:
        a = todo.pop()
        for b in graph[a]:
            if b not in seen and b not in avoid:
                seen.add(b)
                todo.append(b)
    return seen


def rooms_through_rooms(house: HouseSpec) -> int:
    """Rooms that can only be reached through another room that is neither a hallway nor the entrance."""
    start = entrance(house)
    circulation = {r.index for r in house.rooms if r.kind == "hallway"} | {start}
    count = 0
    for r in house.rooms:
        if r.index in circulation:
            continue
        # reachable while walking only through circulation space?
        others = frozenset(x.index for x in house.rooms if x.index not in circulation and x.index != r.index)
        if r.index not in reachable_rooms(house, start, others):
            count += 1
    return count


@dataclass(frozen=True)
class PlanStats:
    family: str
    rooms: int
    hallways: int
    doors_per_room: float
    two_row: bool
    through_rooms: int


def plan_stats(house: HouseSpec) -> PlanStats:
    graph_doors = Counter(i for d in house.doors for i in d.rooms)
    return PlanStats(
        family=house.family,
        rooms=len(house.rooms),
        hallways=sum(r.kind == "hallway" for r in house.rooms),
        doors_per_room=statistics.fmean(graph_doors[r.index] for r in house.rooms),
        two_row=two_row_corridor(house),
        through_rooms=rooms_through_rooms(house),
    )


@dataclass(frozen=True)
class PathStats:
    rooms_passed: int
    turns: int
    geodesic_m: float


def path_stats(grid: nav.NavigableGrid, path_xyz: NDArray[np.float64], geodesic_m: float) -> PathStats:
    dense, arcs = densify(path_xyz, 0.1)
    rooms = [grid.room_at(float(p[0]), float(p[2])) for p in dense]
    return PathStats(len(room_runs(rooms, arcs)), len(path_turns(path_xyz)), float(geodesic_m))


def _summary(values: Sequence[float]) -> dict[str, float]:
    if not values:
        return {"mean": float("nan"), "min": float("nan"), "max": float("nan")}
    return {"mean": statistics.fmean(values), "min": float(min(values)), "max": float(max(values))}


def world_stats(
    houses: Sequence[HouseSpec],
    paths: Sequence[tuple[str, NDArray[np.float64], float]],
    instructions: Sequence[tuple[str, int | None]],
    grid_of: Callable[[HouseSpec], nav.NavigableGrid] | None = None,
) -> dict[str, Any]:
    """The statistics of a set of houses, episode paths ``(scene_id, path, geodesic_m)`` and
    instructions ``(text, sub-instruction count or None)`` (see the module docstring)."""
    grid_of = grid_of or nav.navigable_grid
    plans = {h.scene_id: plan_stats(h) for h in houses}
    by_scene = {h.scene_id: h for h in houses}
    fam = Counter(p.family for p in plans.values())
    n = max(1, len(plans))
    per_path = [path_stats(grid_of(by_scene[s]), p, g) for s, p, g in paths]
    words = [len(t.split()) for t, _ in instructions]
    subs = [float(k) for _, k in instructions if k is not None]
    out: dict[str, Any] = {
        "houses": len(plans),
        "families": {f: fam.get(f, 0) for f in (*LAYOUT_FAMILIES, *sorted(set(fam) - set(LAYOUT_FAMILIES)))},
        "two_row_corridor_share": sum(p.two_row for p in plans.values()) / n,
        "no_hallway_share": sum(p.hallways == 0 for p in plans.values()) / n,
        "rooms_per_house": _summary([p.rooms for p in plans.values()]),
        "hallways_per_house": _summary([p.hallways for p in plans.values()]),
        "doors_per_room": _summary([p.doors_per_room for p in plans.values()]),
        "rooms_through_rooms_per_house": _summary([p.through_rooms for p in plans.values()]),
        "episodes": len(per_path),
        "rooms_passed_per_path": _summary([s.rooms_passed for s in per_path]),
        "turns_per_path": _summary([s.turns for s in per_path]),
        "geodesic_m": _summary([s.geodesic_m for s in per_path]),
        "words_per_instruction": _summary(words),
        "sub_instructions_per_instruction": _summary(subs) if subs else None,
    }
    out["by_family"] = {
        f: {
            "houses": fam[f],
            "rooms_per_house": statistics.fmean(p.rooms for p in plans.values() if p.family == f),
            "hallways_per_house": statistics.fmean(p.hallways for p in plans.values() if p.family == f),
            "doors_per_room": statistics.fmean(p.doors_per_room for p in plans.values() if p.family == f),
            "two_row_share": statistics.fmean(p.two_row for p in plans.values() if p.family == f),
        }
        for f in out["families"]
        if fam.get(f)
    }
    return out
