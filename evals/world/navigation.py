"""The navigable grid of a house and geodesic distances on it.

Public API (small and stable):

- :func:`navigable_grid` ``(house, resolution_m=0.05, agent_radius_m=0.1) -> NavigableGrid`` (cached).
- :class:`NavigableGrid`: ``navigable`` bool (rows, cols), ``reachable`` (the largest connected
  navigable component), ``clearance_m``, ``room_index``; ``world_to_cell`` / ``cell_to_world``;
  ``is_navigable(x, z)``; ``room_at(x, z)``.
- :func:`distance_field` ``(grid, goal_xyz) -> float32 (rows, cols)``: geodesic metres to the goal
  (Fast Marching, ``rust_tools.fmm_distance``), ``inf`` where unreachable.
- :func:`geodesic_distance` ``(house_or_grid, a_xyz, b_xyz) -> float`` metres (``inf`` if unreachable).
- :func:`sample_navigable_point` ``(grid, rng, room=None) -> (x, 0, z)``.
- :func:`shortest_path` ``(grid, a_xyz, b_xyz) -> float64 (N, 3)``: a taut polyline from ``a`` to ``b``.
- :func:`rooms_connected` ``(house) -> bool``: every room and doorway reachable from every other.

Frames: Habitat world (y up); map cell ``(row, col)`` has its centre at
``x = origin_x + (col + 0.5) * res`` and ``z = origin_z + (row + 0.5) * res`` (row from z, column from
x). A point is navigable when the agent's cylinder (radius ``agent_radius_m``) centred there touches
no wall and no blocking furniture: its cell's clearance (distance to the nearest obstacle) is at
least the radius. Positions are the agent's feet: ``y = 0`` on the floor.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

import rust_tools
from evals.world.spec import AGENT_BODY_HEIGHT_M, HouseSpec

RESOLUTION_M = 0.05
AGENT_RADIUS_M = 0.1
_MARGIN_CELLS = 4

Vec3 = tuple[float, float, float]


@dataclass(frozen=True, eq=False)
class NavigableGrid:
    """Occupancy and clearance of one house at ``resolution_m`` for an agent of ``agent_radius_m``."""

    resolution_m: float
    agent_radius_m: float
    #: world ``(x, z)`` of the corner of cell (0, 0)
    origin_xz: tuple[float, float]
    #: cells the agent's centre may occupy, bool (rows, cols)
    navigable: NDArray[np.bool_]
    #: the largest 8-connected component of ``navigable``
    reachable: NDArray[np.bool_]
    #: distance from the cell centre to the nearest obstacle, metres, float32 (rows, cols)
    clearance_m: NDArray[np.float32]
    #: room index of every cell (by room boxes), -1 outside the house, int16 (rows, cols)
    room_index: NDArray[np.int16]

    @property
    def shape(self) -> tuple[int, int]:
        return (int(self.navigable.shape[0]), int(self.navigable.shape[1]))

    def world_to_cell(self, x: float, z: float) -> tuple[int, int]:
        """``(row, col)`` of the cell containing world ``(x, z)`` (may lie outside the grid)."""
        col = math.floor((x - self.origin_xz[0]) / self.resolution_m)
        row = math.floor((z - self.origin_xz[1]) / self.resolution_m)
        return (row, col)

    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World ``(x, z)`` of a cell centre."""
        return (
            self.origin_xz[0] + (col + 0.5) * self.resolution_m,
            self.origin_xz[1] + (row + 0.5) * self.resolution_m,
        )

    def inside(self, row: int, col: int) -> bool:
        return bool(0 <= row < self.navigable.shape[0] and 0 <= col < self.navigable.shape[1])

    def is_navigable(self, x: float, z: float) -> bool:
        """The agent may stand with its centre at world ``(x, z)``."""
        row, col = self.world_to_cell(x, z)
        return self.inside(row, col) and bool(self.navigable[row, col])

    def is_reachable(self, x: float, z: float) -> bool:
        """Navigable and in the house's main connected component."""
        row, col = self.world_to_cell(x, z)
        return self.inside(row, col) and bool(self.reachable[row, col])

    def room_at(self, x: float, z: float) -> int:
        """Room index at world ``(x, z)``, -1 outside the house."""
        row, col = self.world_to_cell(x, z)
        return int(self.room_index[row, col]) if self.inside(row, col) else -1


def _box_cells(
    x0: float,
    z0: float,
    x1: float,
    z1: float,
    origin: tuple[float, float],
    res: float,
    shape: tuple[int, int],
) -> tuple[slice, slice]:
    """Rows and columns of every cell that overlaps the box (conservative rasterisation)."""
    c0 = max(0, math.floor((x0 - origin[0]) / res + 1e-9))
    c1 = min(shape[1], math.ceil((x1 - origin[0]) / res - 1e-9))
    r0 = max(0, math.floor((z0 - origin[1]) / res + 1e-9))
    r1 = min(shape[0], math.ceil((z1 - origin[1]) / res - 1e-9))
    return (slice(r0, max(r0, r1)), slice(c0, max(c0, c1)))


def _build(house: HouseSpec, resolution_m: float, agent_radius_m: float) -> NavigableGrid:
    if resolution_m <= 0.0 or agent_radius_m < 0.0:
        raise ValueError(
            f"resolution_m must be > 0 and agent_radius_m >= 0, got {resolution_m}, {agent_radius_m}"
        )
    bx0, bz0, bx1, bz1 = house.bounds_xz
    pad = _MARGIN_CELLS * resolution_m
    origin = (bx0 - pad, bz0 - pad)
    shape = (
        math.ceil((bz1 - bz0 + 2 * pad) / resolution_m),
        math.ceil((bx1 - bx0 + 2 * pad) / resolution_m),
    )
    room_index = np.full(shape, -1, dtype=np.int16)
    inside = np.zeros(shape, dtype=bool)
    for room in house.rooms:
        rows, cols = _box_cells(room.x0, room.z0, room.x1, room.z1, origin, resolution_m, shape)
        room_index[rows, cols] = room.index
        ix0, iz0, ix1, iz1 = room.interior
        rows, cols = _box_cells(ix0, iz0, ix1, iz1, origin, resolution_m, shape)
        inside[rows, cols] = True
    # doorways join the interiors (the wall skins around them are obstacles again below)
    for door in house.doors:
        px, pz = door.position
        half = door.width / 2.0
        hx, hz = (half, 0.1) if door.axis == "x" else (0.1, half)
        rows, cols = _box_cells(px - hx, pz - hz, px + hx, pz + hz, origin, resolution_m, shape)
        inside[rows, cols] = True
    obstacle = ~inside
    for wall in house.walls:
        if wall.min[1] < AGENT_BODY_HEIGHT_M and wall.max[1] > 0.0:
            rows, cols = _box_cells(
                wall.min[0], wall.min[2], wall.max[0], wall.max[2], origin, resolution_m, shape
            )
            obstacle[rows, cols] = True
    for obj in house.objects:
        if obj.blocks:
            rows, cols = _box_cells(*obj.footprint(), origin, resolution_m, shape)
            obstacle[rows, cols] = True
    # distance from each free cell centre to the nearest obstacle cell's boundary
    edt = ndimage.distance_transform_edt(~obstacle).astype(np.float32)
    clearance = np.maximum(edt * resolution_m - resolution_m / 2.0, 0.0).astype(np.float32)
    navigable = (clearance >= agent_radius_m - 1e-6) & ~obstacle
    labels, n = ndimage.label(navigable, structure=np.ones((3, 3), dtype=bool))
    if n == 0:
        reachable = np.zeros(shape, dtype=bool)
    else:
        sizes = np.bincount(labels.ravel())
        sizes[0] = 0
        reachable = labels == int(np.argmax(sizes))
    for arr in (navigable, reachable, clearance, room_index):
        arr.setflags(write=False)
    return NavigableGrid(resolution_m, agent_radius_m, origin, navigable, reachable, clearance, room_index)


@functools.lru_cache(maxsize=16)
def _cached(house: HouseSpec, resolution_m: float, agent_radius_m: float) -> NavigableGrid:
    return _build(house, resolution_m, agent_radius_m)


def navigable_grid(
    house: HouseSpec, resolution_m: float = RESOLUTION_M, agent_radius_m: float = AGENT_RADIUS_M
) -> NavigableGrid:
    """The navigable grid of ``house`` (cached per house and parameters; arrays are read-only)."""
    return _cached(house, float(resolution_m), float(agent_radius_m))


def rooms_connected(house: HouseSpec, min_share: float = 0.85) -> bool:
    """Every doorway is passable and in the main component, and in every room at least ``min_share``
    of the navigable floor belongs to the main component (furniture cuts off no corner worth a visit)."""
    grid = _build(house, RESOLUTION_M, AGENT_RADIUS_M)
    for door in house.doors:
        row, col = grid.world_to_cell(*door.position)
        if not grid.reachable[row, col]:
            return False
    for room in house.rooms:
        in_room = grid.room_index == room.index
        nav = int(np.count_nonzero(grid.navigable & in_room))
        reach = int(np.count_nonzero(grid.reachable & in_room))
        if nav == 0 or reach < min_share * nav:
            return False
    return True


def _goal_cell(grid: NavigableGrid, xyz: Vec3 | NDArray[np.float64], what: str) -> tuple[int, int]:
    x, z = float(xyz[0]), float(xyz[2])
    row, col = grid.world_to_cell(x, z)
    if not grid.inside(row, col):
        raise ValueError(f"{what} ({x:.3f}, {z:.3f}) is outside the house")
    if not grid.navigable[row, col]:
        clearance = float(grid.clearance_m[row, col])
        raise ValueError(
            f"{what} ({x:.3f}, {z:.3f}) is not navigable: the agent (radius {grid.agent_radius_m} m) "
            f"would overlap a wall or furniture there (clearance {clearance:.3f} m)"
        )
    return (row, col)


def distance_field(grid: NavigableGrid, goal_xyz: Vec3 | NDArray[np.float64]) -> NDArray[np.float32]:
    """Geodesic distance in metres from every cell centre to the goal's cell; ``inf`` if unreachable.

    Fast Marching (second order) over ``grid.navigable`` by ``rust_tools.fmm_distance``. The goal must
    be navigable (``ValueError`` naming the problem otherwise).
    """
    row, col = _goal_cell(grid, goal_xyz, "goal")
    sources = np.zeros(grid.shape, dtype=bool)
    sources[row, col] = True
    return rust_tools.fmm_distance(grid.navigable, sources, grid.resolution_m, order=2)


def geodesic_distance(
    house: HouseSpec | NavigableGrid, a_xyz: Vec3 | NDArray[np.float64], b_xyz: Vec3 | NDArray[np.float64]
) -> float:
    """Shortest navigable distance in metres from ``a`` to ``b`` (``inf`` when no path exists)."""
    grid = house if isinstance(house, NavigableGrid) else navigable_grid(house)
    row, col = _goal_cell(grid, a_xyz, "start")
    _goal_cell(grid, b_xyz, "goal")
    sources = np.zeros(grid.shape, dtype=bool)
    gr, gc = grid.world_to_cell(float(b_xyz[0]), float(b_xyz[2]))
    sources[gr, gc] = True
    field = rust_tools.fmm_distance(grid.navigable, sources, grid.resolution_m, order=2, stop_at=(row, col))
    return float(field[row, col])


def sample_navigable_point(
    grid: NavigableGrid, rng: np.random.Generator, room: int | None = None, min_clearance_m: float = 0.0
) -> NDArray[np.float64]:
    """A uniform reachable cell centre ``(x, 0, z)``, optionally in one room and with extra clearance."""
    mask = grid.reachable
    if room is not None:
        mask = mask & (grid.room_index == room)
    if min_clearance_m > 0.0:
        mask = mask & (grid.clearance_m >= min_clearance_m)
    cells = np.flatnonzero(mask)
    if cells.size == 0:
        raise ValueError(f"no reachable cell{'' if room is None else f' in room {room}'} to sample from")
    row, col = np.unravel_index(int(cells[int(rng.integers(0, cells.size))]), grid.shape)
    x, z = grid.cell_to_world(int(row), int(col))
    return np.array([round(x, 4), 0.0, round(z, 4)])


_NEIGHBOURS = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]


def descend(
    grid: NavigableGrid, field: NDArray[np.float32], start_rc: tuple[int, int]
) -> list[tuple[int, int]]:
    """Cells from ``start_rc`` down the distance field to its source (steepest 8-neighbour descent,
    diagonal steps only between two navigable side cells)."""
    if not np.isfinite(field[start_rc]):
        raise ValueError(f"cell {start_rc} cannot reach the goal")
    path = [start_rc]
    row, col = start_rc
    rows, cols = grid.shape
    limit = rows * cols
    while field[row, col] > 0.0 and len(path) < limit:
        best, best_d = None, float(field[row, col])
        for dr, dc in _NEIGHBOURS:
            r, c = row + dr, col + dc
            if not (0 <= r < rows and 0 <= c < cols) or field[r, c] >= best_d:
                continue
            # a diagonal step may not cut the corner of an obstacle
            if dr and dc and not (grid.navigable[row + dr, col] and grid.navigable[row, col + dc]):
                continue
            best, best_d = (r, c), float(field[r, c])
        if best is None:
            break
        row, col = best
        path.append(best)
    return path


def line_of_sight(grid: NavigableGrid, a_xz: tuple[float, float], b_xz: tuple[float, float]) -> bool:
    """The agent can slide straight from ``a`` to ``b`` staying navigable (sampled every quarter cell)."""
    dist = math.hypot(b_xz[0] - a_xz[0], b_xz[1] - a_xz[1])
    n = max(1, math.ceil(dist / (grid.resolution_m * 0.25)))
    t = np.linspace(0.0, 1.0, n + 1)
    xs = a_xz[0] + t * (b_xz[0] - a_xz[0])
    zs = a_xz[1] + t * (b_xz[1] - a_xz[1])
    cols = np.floor((xs - grid.origin_xz[0]) / grid.resolution_m).astype(np.int64)
    rows = np.floor((zs - grid.origin_xz[1]) / grid.resolution_m).astype(np.int64)
    ok = (rows >= 0) & (rows < grid.shape[0]) & (cols >= 0) & (cols < grid.shape[1])
    if not ok.all():
        return False
    return bool(grid.navigable[rows, cols].all())


def taut_path(grid: NavigableGrid, points_xz: list[tuple[float, float]]) -> list[tuple[float, float]]:
    """String-pulls a polyline: keeps a point only where the straight shortcut past it is blocked."""
    if len(points_xz) <= 2:
        return list(points_xz)
    out = [points_xz[0]]
    anchor = points_xz[0]
    for j in range(2, len(points_xz)):
        if not line_of_sight(grid, anchor, points_xz[j]):
            anchor = points_xz[j - 1]
            out.append(anchor)
    out.append(points_xz[-1])
    return out


def path_from_field(
    grid: NavigableGrid,
    field: NDArray[np.float32],
    start_xyz: Vec3 | NDArray[np.float64],
    goal_xyz: Vec3 | NDArray[np.float64],
) -> NDArray[np.float64]:
    """Taut shortest path ``(N, 3)`` from ``start`` to ``goal`` given the goal's distance field."""
    start_rc = _goal_cell(grid, start_xyz, "start")
    cells = descend(grid, field, start_rc)
    pts = [(float(start_xyz[0]), float(start_xyz[2]))]
    pts += [grid.cell_to_world(r, c) for r, c in cells[1:-1]]
    pts.append((float(goal_xyz[0]), float(goal_xyz[2])))
    taut = taut_path(grid, pts)
    return np.array([[x, 0.0, z] for x, z in taut], dtype=np.float64)


def shortest_path(
    house: HouseSpec | NavigableGrid, a_xyz: Vec3 | NDArray[np.float64], b_xyz: Vec3 | NDArray[np.float64]
) -> NDArray[np.float64]:
    """A shortest navigable polyline ``(N, 3)`` (``y = 0``) from ``a`` to ``b``, both end points included.

    ``ValueError`` when an end point is not navigable or ``b`` cannot be reached from ``a``.
    """
    grid = house if isinstance(house, NavigableGrid) else navigable_grid(house)
    field = distance_field(grid, b_xyz)
    return path_from_field(grid, field, a_xyz, b_xyz)


def path_length(points: NDArray[np.float64]) -> float:
    """Length in metres of a polyline ``(N, 3)``."""
    if len(points) < 2:
        return 0.0
    return float(np.linalg.norm(np.diff(points, axis=0), axis=1).sum())
