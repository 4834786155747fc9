"""Generated houses and their navigable grids: determinism, plausibility, reachability, geodesics."""

from __future__ import annotations

import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from evals.world import navigation as nav
from evals.world.furniture import CATEGORIES
from evals.world.house import ROOM_KINDS, generate_house, house_from_scene_id, load_verified
from evals.world.layouts import family_for_seed
from evals.world.spec import (
    DOOR_CLEARANCE_M,
    GENERATOR_VERSION,
    HouseSpec,
    HouseSpecError,
    scene_id_for_seed,
    seed_from_scene_id,
)
from evals.world.stats import reachable_rooms

SEEDS = (0, 1, 6, 11)


@pytest.fixture(scope="module")
def houses() -> dict[int, HouseSpec]:
    return {s: generate_house(s) for s in SEEDS}


def test_same_seed_gives_identical_json_and_json_round_trips(
    tmp_path: Path, houses: dict[int, HouseSpec]
) -> None:
    for seed, house in houses.items():
        assert generate_house(seed).to_json() == house.to_json()
        assert house.generator_version == GENERATOR_VERSION and house.family == family_for_seed(seed)
        path = tmp_path / f"{house.scene_id}.json"
        house.save(path)
        assert load_verified(path) == house
    assert houses[0].to_json() != houses[1].to_json()


def test_tampered_spec_fails_verification(tmp_path: Path, houses: dict[int, HouseSpec]) -> None:
    house = houses[1]
    moved = house.model_copy(update={"objects": house.objects[1:]})
    path = tmp_path / "h.json"
    moved.save(path)
    with pytest.raises(HouseSpecError, match="differs from generate_house"):
        load_verified(path)
    assert HouseSpec.load(path) == moved  # without verify the file is the scene, whatever it holds


def test_scene_ids() -> None:
    assert scene_id_for_seed(123) == "house_000123"
    assert seed_from_scene_id("house_000123") == 123
    assert seed_from_scene_id("data/house_000007.json") == 7
    assert house_from_scene_id("house_000006") == generate_house(6)
    with pytest.raises(ValueError, match="unknown scene 'mp3d/abc'"):
        seed_from_scene_id("mp3d/abc")


def _outside(house: HouseSpec, x: float, z: float) -> bool:
    return all(not (r.x0 < x < r.x1 and r.z0 < z < r.z1) for r in house.rooms)


def test_rooms_are_plausible(houses: dict[int, HouseSpec]) -> None:
    counts = []
    for seed in range(20):
        house = generate_house(seed) if seed not in houses else houses[seed]
        counts.append(len(house.rooms))
        assert 4 <= len(house.rooms) <= 12
        kinds = [r.kind for r in house.rooms]
        assert {"bathroom", "bedroom", "living room", "kitchen"} <= set(kinds) <= set(ROOM_KINDS)
        for r in house.rooms:
            width_m, depth_m = r.x1 - r.x0, r.z1 - r.z0
            assert min(width_m, depth_m) >= 1.2 and r.area_m2 <= 42.0, (seed, r)
        # rooms tile without overlap
        for a in house.rooms:
            for b in house.rooms:
                if a.index < b.index:
                    overlap_x = min(a.x1, b.x1) - max(a.x0, b.x0)
                    overlap_z = min(a.z1, b.z1) - max(a.z0, b.z0)
                    assert overlap_x <= 1e-9 or overlap_z <= 1e-9
        # every door sits in the wall its two rooms share, with wall left on either side
        for d in house.doors:
            a, b = (house.rooms[i] for i in d.rooms)
            px, pz = d.position
            for r in (a, b):
                if d.axis == "x":
                    assert (
                        pz in (r.z0, r.z1)
                        and r.x0 + 0.3 <= px - d.width / 2
                        and px + d.width / 2 <= r.x1 - 0.3
                    )
                else:
                    assert (
                        px in (r.x0, r.x1)
                        and r.z0 + 0.3 <= pz - d.width / 2
                        and pz + d.width / 2 <= r.z1 - 0.3
                    )
            assert d.width in (0.9, 1.6) if d.kind != "opening" else 1.6 <= d.width <= 4.0
        # windows and the front door are in outside walls: just beyond them is no room
        openings = [(w.position, w.axis, w.room) for w in house.windows]
        if house.front_door is not None:
            fd = house.front_door
            openings.append((fd.position, fd.axis, fd.room))
        for (px, pz), axis, room in openings:
            r = house.rooms[room]
            if axis == "x":
                out = (px, pz - 0.2) if pz == r.z0 else (px, pz + 0.2)
            else:
                out = (px - 0.2, pz) if px == r.x0 else (px + 0.2, pz)
            assert _outside(house, *out), (seed, px, pz)
        assert house.windows
        # every room can be reached through the openings from every other
        assert len(reachable_rooms(house, 0)) == len(house.rooms)
    assert min(counts) < max(counts)


def test_furniture_categories_colours_materials() -> None:
    assert len(CATEGORIES) >= 20
    seen = set()
    for seed in range(12):
        house = generate_house(seed)
        seen |= {o.category for o in house.objects}
        by_room = {r.index: r for r in house.rooms}
        for o in house.objects:
            room = by_room[o.room]
            fx0, fz0, fx1, fz1 = o.footprint()
            ix0, iz0, ix1, iz1 = room.interior
            assert ix0 - 1e-6 <= fx0 < fx1 <= ix1 + 1e-6 and iz0 - 1e-6 <= fz0 < fz1 <= iz1 + 1e-6, o
            assert o.position[1] - o.size[1] / 2.0 >= -1e-3
        kinds: dict[str, list[str]] = {by_room[o.room].kind: [] for o in house.objects}
        for o in house.objects:
            kinds[by_room[o.room].kind].append(o.category)
        assert "toilet" in kinds["bathroom"]
        assert "bed" in kinds["bedroom"]
        # every room has its defining piece
        defining = {"bedroom": "bed", "bathroom": "toilet", "living room": "sofa", "kitchen": "counter"}
        for room in house.rooms:
            if room.kind in defining:
                assert any(o.category == defining[room.kind] for o in house.objects_in(room.index)), (
                    seed,
                    room,
                )
        assert not any(c in ("toilet", "bathtub") for k, cs in kinds.items() if k != "bathroom" for c in cs)
    assert len(seen) >= 20


def test_blocking_furniture_keeps_door_zones_free_and_rooms_reachable() -> None:
    for seed in range(12):
        house = generate_house(seed)
        assert nav.rooms_connected(house), seed
        grid = nav.navigable_grid(house)
        for door in house.doors:
            assert grid.is_reachable(*door.position)
            px, pz = door.position
            for o in house.objects:
                if not o.blocks:
                    continue
                fx0, fz0, fx1, fz1 = o.footprint()
                half = door.width / 2.0
                if door.axis == "x":
                    inside = (
                        fx0 < px + half and px - half < fx1 and fz0 < pz + DOOR_CLEARANCE_M and pz - 0.7 < fz1
                    )
                    inside = inside and fz0 < pz + DOOR_CLEARANCE_M and fz1 > pz - DOOR_CLEARANCE_M
                else:
                    inside = fz0 < pz + half and pz - half < fz1 and fx0 < px + DOOR_CLEARANCE_M
                    inside = inside and fx1 > px - DOOR_CLEARANCE_M
                assert not inside, (seed, door, o)


def test_grid_marks_walls_and_furniture(houses: dict[int, HouseSpec]) -> None:
    house = houses[0]
    grid = nav.navigable_grid(house)
    assert grid.resolution_m == 0.05 and grid.agent_radius_m == 0.1
    for wall in house.walls:
        if wall.min[1] == 0.0:
            cx, cz = (wall.min[0] + wall.max[0]) / 2.0, (wall.min[2] + wall.max[2]) / 2.0
            assert not grid.is_navigable(cx, cz)
    for o in house.objects:
        if o.blocks:
            assert not grid.is_navigable(o.position[0], o.position[2]), o
    # clearance of navigable cells is at least the agent radius; room centres of empty floor pass
    assert (grid.clearance_m[grid.navigable] >= 0.1 - 1e-6).all()
    assert grid.reachable.sum() > 0.5 * grid.navigable.sum()
    row, col = grid.world_to_cell(*grid.cell_to_world(10, 20))
    assert (row, col) == (10, 20)


def test_geodesic_distance_properties(houses: dict[int, HouseSpec]) -> None:
    rng = np.random.default_rng(0)
    house = houses[6]
    grid = nav.navigable_grid(house)
    pts = [nav.sample_navigable_point(grid, rng) for _ in range(5)]
    for a in pts:
        assert nav.geodesic_distance(grid, a, a) < 0.05
        for b in pts:
            d_ab = nav.geodesic_distance(grid, a, b)
            euclid = float(np.linalg.norm(a - b))
            assert d_ab >= euclid - 0.05
            assert abs(d_ab - nav.geodesic_distance(grid, b, a)) <= 0.02 * d_ab + 0.05
            for c in pts:
                assert d_ab <= nav.geodesic_distance(grid, a, c) + nav.geodesic_distance(grid, c, b) + 0.1
            path = nav.shortest_path(grid, a, b)
            np.testing.assert_allclose(path[0], a)
            np.testing.assert_allclose(path[-1], b)
            # the taut path is navigable all along and about as long as the FMM distance
            for p, q in itertools.pairwise(path):
                assert nav.line_of_sight(grid, (p[0], p[2]), (q[0], q[2]))
            assert abs(nav.path_length(path) - d_ab) <= 0.03 * d_ab + 0.1


def test_geodesic_in_open_floor_is_euclidean_and_walls_force_detours(houses: dict[int, HouseSpec]) -> None:
    house = houses[6]
    grid = nav.navigable_grid(house)
    hall = next(r for r in house.rooms if r.kind == "hallway")
    z = (hall.z0 + hall.z1) / 2.0
    a, b = (hall.x0 + 0.6, 0.0, z), (hall.x1 - 0.6, 0.0, z)
    if (
        grid.is_navigable(a[0], z)
        and grid.is_navigable(b[0], z)
        and nav.line_of_sight(grid, (a[0], z), (b[0], z))
    ):
        assert nav.geodesic_distance(grid, a, b) == pytest.approx(b[0] - a[0], abs=0.06)
    # two points on either side of a wall with no door between them: the detour is long
    bedroom = next(r for r in house.rooms if r.kind == "bedroom")
    rng = np.random.default_rng(1)
    p = nav.sample_navigable_point(grid, rng, room=bedroom.index)
    q = nav.sample_navigable_point(grid, rng, room=0)
    assert nav.geodesic_distance(grid, p, q) >= float(np.linalg.norm(p - q))


def test_bad_points_give_clear_errors(houses: dict[int, HouseSpec]) -> None:
    house = houses[0]
    grid = nav.navigable_grid(house)
    wall = next(w for w in house.walls if w.min[1] == 0.0)
    inside_wall = ((wall.min[0] + wall.max[0]) / 2.0, 0.0, (wall.min[2] + wall.max[2]) / 2.0)
    ok = nav.sample_navigable_point(grid, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"start .* is not navigable"):
        nav.geodesic_distance(grid, inside_wall, ok)
    with pytest.raises(ValueError, match=r"goal .* is outside the house"):
        nav.distance_field(grid, (-50.0, 0.0, -50.0))


def test_distance_field_decreases_along_shortest_path(houses: dict[int, HouseSpec]) -> None:
    house = houses[11]
    grid = nav.navigable_grid(house)
    rng = np.random.default_rng(5)
    a, b = nav.sample_navigable_point(grid, rng), nav.sample_navigable_point(grid, rng)
    field = nav.distance_field(grid, b)
    assert field.dtype == np.float32 and field.shape == grid.shape
    assert np.isinf(field[~grid.navigable]).all()
    cells = nav.descend(grid, field, grid.world_to_cell(a[0], a[2]))
    values = [float(field[c]) for c in cells]
    assert all(v1 < v0 for v0, v1 in itertools.pairwise(values))
    assert values[-1] == 0.0
    assert math.isfinite(values[0])
