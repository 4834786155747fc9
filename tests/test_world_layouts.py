"""Layout families of the generated houses: each is connected, every room reachable, it renders,
and the shortest-path follower reaches the goal; the plan checks and statistics are right."""

from __future__ import annotations

import json
from pathlib import Path

import cv2
import numpy as np
import pytest

from evals.cli import main
from evals.datasets.generate import HouseEpisodeSampler, house_episodes, house_seeds, quat_xyzw_to_yaw
from evals.datasets.instructions import world_vocab
from evals.world import navigation as nav
from evals.world.env import HouseEnv
from evals.world.follower import ShortestPathFollower, run_episode
from evals.world.furniture import DEFINING_PIECES
from evals.world.house import generate_house
from evals.world.layouts import (
    LAYOUT_FAMILIES,
    MIN_DOOR_SPAN_M,
    Plan,
    Rng,
    draw_plan,
    family_for_seed,
    plan_problems,
    shared_wall,
)
from evals.world.render import HouseRenderer
from evals.world.spec import HouseSpec
from evals.world.stats import door_graph, entrance, rooms_through_rooms, two_row_corridor, world_stats
from evals.world.topdown import _fit_label, _line_height, render_topdown

PER_FAMILY = 2


@pytest.fixture(scope="module")
def by_family() -> dict[str, list[HouseSpec]]:
    """The first train houses of each family."""
    out: dict[str, list[HouseSpec]] = {f: [] for f in LAYOUT_FAMILIES}
    for seed in house_seeds("train", 5 * PER_FAMILY):
        house = generate_house(seed)
        out[house.family].append(house)
    return out


def test_families_are_stratified_by_seed() -> None:
    for block in range(0, 200, 5):
        assert sorted(family_for_seed(s) for s in range(block, block + 5)) == sorted(LAYOUT_FAMILIES)
    for split in ("train", "val_seen", "val_unseen", "test"):
        assert house_seeds(split, 1)[0] % 5 == 0  # so that any first N houses of a split are balanced
    assert len({family_for_seed(s) for s in range(0, 100, 5)}) > 1  # the order differs between blocks


@pytest.mark.parametrize("family", LAYOUT_FAMILIES)
def test_every_family_is_connected_and_furnished(by_family: dict[str, list[HouseSpec]], family: str) -> None:
    houses = by_family[family]
    assert len(houses) == PER_FAMILY
    for house in houses:
        assert house.family == family
        assert nav.rooms_connected(house), house.scene_id
        graph = door_graph(house)
        start = entrance(house)
        seen, todo = {start}, [start]
        while todo:
            for b in graph[todo.pop()] - seen:
                seen.add(b)
                todo.append(b)
        assert seen == {r.index for r in house.rooms}, house.scene_id
        grid = nav.navigable_grid(house)
        for room in house.rooms:  # every room has reachable floor
            assert (grid.reachable & (grid.room_index == room.index)).sum() > 50, (house.scene_id, room.name)
            if room.kind in DEFINING_PIECES:
                assert any(o.category == DEFINING_PIECES[room.kind] for o in house.objects_in(room.index))
        assert house.front_door is not None and house.windows
        kinds = [r.kind for r in house.rooms]
        hallways = kinds.count("hallway")
        assert two_row_corridor(house) == (family == "corridor"), house.scene_id
        if family == "corridor":
            assert hallways == 1
        if family == "branching":
            halls = [r for r in house.rooms if r.kind == "hallway"]
            assert hallways == 2 and {r.x1 - r.x0 > r.z1 - r.z0 for r in halls} == {True, False}
        if family == "open_plan":
            assert hallways == 0 and any(d.kind == "opening" for d in house.doors)
        if family == "through_rooms":
            assert rooms_through_rooms(house) >= 1
        if family == "foyer":
            foyer = next(r for r in house.rooms if r.name == "foyer")
            assert house.front_door.room == foyer.index and len(graph[foyer.index]) >= 3


@pytest.mark.parametrize("family", LAYOUT_FAMILIES)
def test_every_family_renders_and_the_follower_reaches_the_goal(
    by_family: dict[str, list[HouseSpec]], family: str
) -> None:
    house = by_family[family][0]
    draft, written = house_episodes(house, 1, np.random.default_rng(3))[0]
    vocab = world_vocab()
    from evals.datasets.generate import _episode

    episode = _episode(draft, 1, written.text, vocab)
    env = HouseEnv(episodes=[episode])
    try:
        info = run_episode(env, ShortestPathFollower(env), options={"episode_id": 1})
        assert info["success"] == 1.0, (house.scene_id, info["distance_to_goal"])
        frame = env.renderer.render(
            episode.start_position, quat_xyzw_to_yaw(episode.start_rotation), semantic=True
        )
        assert frame.rgb.std() > 10.0 and frame.semantic is not None
        assert len(np.unique(frame.semantic)) >= 3
    finally:
        env.close()
    top = render_topdown(house, draft.path_xyz, nav.navigable_grid(house))
    assert top.shape[2] == 3 and top.std() > 20.0


def test_open_archways_render_as_gaps_in_the_wall(by_family: dict[str, list[HouseSpec]]) -> None:
    """Looking through an open-plan archway from one room shows the floor of the next room."""
    house = by_family["open_plan"][0]
    door = max((d for d in house.doors if d.kind == "opening"), key=lambda d: d.width)
    a, b = (house.rooms[i] for i in door.rooms)
    px, pz = door.position
    # stand 1.2 m inside room a, facing the archway square on
    if door.axis == "x":
        sign = 1.0 if a.z0 >= pz - 1e-6 else -1.0
        pos, yaw = (px, 0.0, pz + sign * 1.2), (0.0 if sign > 0 else np.pi)
    else:
        sign = 1.0 if a.x0 >= px - 1e-6 else -1.0
        pos, yaw = (px + sign * 1.2, 0.0, pz), (np.pi / 2 if sign > 0 else -np.pi / 2)
    grid = nav.navigable_grid(house)
    assert grid.is_navigable(pos[0], pos[2])
    with HouseRenderer(house, 160, 120) as renderer:
        frame = renderer.render(pos, float(yaw), semantic=True)
        assert frame.semantic is not None
        rooms = {renderer.instances[i - 1].room for i in np.unique(frame.semantic[60:, 60:100]) if i > 0}
    assert b.index in rooms


def test_plan_checks_catch_broken_plans() -> None:
    plan = Plan("corridor")
    hall = plan.add("hallway", 0.0, 4.0, 10.0, 5.5)
    bed = plan.add("bedroom", 0.0, 0.0, 4.0, 4.0)
    bath = plan.add("bathroom", 4.0, 0.0, 6.0, 4.0)
    plan.link(hall, bed)
    plan.entrance = hall
    assert any("cannot be reached" in p for p in plan_problems(plan))
    plan.link(bath, bed)
    assert plan_problems(plan) == []
    wall = shared_wall(plan.rooms[bed], plan.rooms[bath])
    assert wall is not None and (wall.axis, wall.const, wall.lo, wall.hi) == ("z", 4.0, 0.0, 4.0)
    assert shared_wall(plan.rooms[hall], plan.rooms[bath]) is not None
    small = plan.add("laundry room", 6.0, 3.0, 8.0, 4.0)  # touches the hallway, 1 m deep
    plan.link(small, hall)
    problems = plan_problems(plan)
    assert any("laundry room" in p for p in problems)
    plan.rooms[small].z0 = 2.0
    plan.links[-1] = (small, bath, "door")  # shares only 2 m of wall with the bathroom: enough
    assert plan_problems(plan) == []
    plan.links[-1] = (small, bed, "door")  # shares no wall with the bedroom
    assert any("too little for a door" in p for p in plan_problems(plan))
    assert MIN_DOOR_SPAN_M >= 0.9 + 2 * 0.3


def test_every_family_draws_valid_plans_in_every_orientation() -> None:
    for family in LAYOUT_FAMILIES:
        for seed in range(40):
            plan = draw_plan(Rng(seed), family)
            assert plan_problems(plan) == [], (family, seed)
            assert min(r.x0 for r in plan.rooms) == 0.0 and min(r.z0 for r in plan.rooms) == 0.0


def test_two_row_classifier() -> None:
    house = generate_house(next(s for s in range(10) if family_for_seed(s) == "corridor"))
    assert two_row_corridor(house)
    # shorten the hallway to 70 % of the house: no longer a two-row plan
    hall = next(r for r in house.rooms if r.kind == "hallway")
    x0, _, x1, _ = house.bounds_xz
    along_x = hall.x1 - hall.x0 > hall.z1 - hall.z0
    if along_x:
        short = hall.model_copy(update={"x1": hall.x0 + 0.7 * (x1 - x0)})
    else:
        _, z0, _, z1 = house.bounds_xz
        short = hall.model_copy(update={"z1": hall.z0 + 0.7 * (z1 - z0)})
    rooms = tuple(short if r.index == hall.index else r for r in house.rooms)
    assert not two_row_corridor(house.model_copy(update={"rooms": rooms}))


def test_world_stats_and_maps_commands(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["world", "stats", "--split", "train", "--houses", "5", "--per-house", "1", "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["houses"] == 5 and sum(stats["families"].values()) == 5
    assert set(stats["families"]) == set(LAYOUT_FAMILIES) and all(v == 1 for v in stats["families"].values())
    assert stats["two_row_corridor_share"] == pytest.approx(0.2)
    keys = (
        "rooms_per_house",
        "doors_per_room",
        "hallways_per_house",
        "rooms_passed_per_path",
        "turns_per_path",
    )
    for key in (*keys, "words_per_instruction", "sub_instructions_per_instruction", "geodesic_m"):
        assert np.isfinite(stats[key]["mean"]), key
    assert stats["rooms_passed_per_path"]["min"] >= 2  # a start and a goal room
    out = tmp_path / "maps.png"
    assert main(["world", "maps", "--split", "train", "--per-family", "1", "--out", str(out), "--json"]) == 0
    drawn = json.loads(capsys.readouterr().out)
    assert [h["family"] for h in drawn["houses"]] == list(LAYOUT_FAMILIES)
    img = cv2.imread(str(out))
    assert img is not None and img.shape[1] == drawn["size_px"][0]


def test_world_stats_of_a_hand_made_set() -> None:
    corridor = generate_house(next(s for s in range(10) if family_for_seed(s) == "corridor"))
    open_plan = generate_house(next(s for s in range(10) if family_for_seed(s) == "open_plan"))
    sampler = HouseEpisodeSampler(open_plan)
    draft = sampler.draw(np.random.default_rng(0))
    stats = world_stats(
        [corridor, open_plan],
        [(open_plan.scene_id, draft.path_xyz, draft.geodesic_m)],
        [("walk out of the room and stop by the sofa", 2), ("go", None)],
    )
    assert stats["two_row_corridor_share"] == 0.5 and stats["no_hallway_share"] == 0.5
    assert stats["hallways_per_house"]["mean"] == 0.5
    assert stats["words_per_instruction"]["mean"] == pytest.approx((10 + 1) / 2)
    assert stats["sub_instructions_per_instruction"]["mean"] == 2.0
    assert stats["geodesic_m"]["mean"] == pytest.approx(draft.geodesic_m)
    doors = sum(2 for _ in corridor.doors) / len(corridor.rooms)
    assert stats["by_family"]["corridor"]["doors_per_room"] == pytest.approx(doors)


def test_room_names_fit_their_rooms_on_small_maps() -> None:
    # a wide room keeps the 0.5 one-line name (what the pinned version-2 map was drawn with)
    assert _fit_label("master bedroom", (300.0, 200.0)) == (0.5, ["master bedroom"], True)
    # a small square room breaks the name onto two lines before shrinking it below 0.4
    scale, lines, upright = _fit_label("master bedroom", (70.0, 60.0))
    assert upright and lines == ["master", "bedroom"] and scale >= 0.4
    # a hallway 1.3 m wide on a 20 px/m map: the name turns to run along it
    scale, lines, upright = _fit_label("hallway", (16.0, 200.0))
    assert not upright and lines == ["hallway"] and scale >= 0.4
    # whatever is chosen fits the room, as drawn
    for text, box in (
        ("laundry room", (50.0, 50.0)),
        ("bathroom 1", (20.0, 120.0)),
        ("kitchen", (90.0, 30.0)),
    ):
        scale, lines, upright = _fit_label(text, box)
        width = max(cv2.getTextSize(t, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)[0][0] for t in lines)
        along, across = box if upright else box[::-1]
        assert width <= along and len(lines) * _line_height(scale) <= across, (text, box)
