"""Scenes are assets: an episode file's houses are the spec files beside it, and a spec written by
an older generator loads, navigates and renders exactly as it did then (pinned below)."""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from evals.datasets.generate import quat_xyzw_to_yaw
from evals.datasets.r2r_ce import load_episodes, load_ground_truth
from evals.world import navigation as nav
from evals.world.env import HouseEnv
from evals.world.house import generate_house, house_from_scene_id, load_verified
from evals.world.render import HouseRenderer
from evals.world.spec import GENERATOR_VERSION, HouseSpec, HouseSpecError, houses_dir_for
from evals.world.stats import two_row_corridor
from evals.world.topdown import render_topdown

#: written by generator version 2 (house 11 and two episodes in it) before layout families existed
V2 = Path(__file__).parent / "data" / "scene_v2"
V2_SPEC = V2 / "houses" / "house_000011.json"
EXPECTED = json.loads((V2 / "expected.json").read_text())


@pytest.fixture(scope="module")
def v2_house() -> HouseSpec:
    return HouseSpec.load(V2_SPEC)


def test_a_version_2_spec_loads_as_it_was_written(v2_house: HouseSpec) -> None:
    assert v2_house.generator_version == 2 < GENERATOR_VERSION
    assert v2_house.family == "corridor" and two_row_corridor(v2_house)
    assert generate_house(11) != v2_house  # today's generator builds another house from seed 11
    with pytest.raises(HouseSpecError, match="generator version 2"):
        load_verified(V2_SPEC)


def test_a_version_2_spec_navigates_and_maps_exactly_as_then(v2_house: HouseSpec) -> None:
    grid = nav.navigable_grid(v2_house)
    assert list(grid.shape) == EXPECTED["navigable_shape"]
    assert int(grid.navigable.sum()) == EXPECTED["navigable_cells"]
    assert hashlib.sha256(np.packbits(grid.navigable).tobytes()).hexdigest() == EXPECTED["navigable_sha256"]
    episodes = load_episodes(V2 / "train.json.gz")
    geodesic = [nav.geodesic_distance(grid, e.start_position, e.goal_position) for e in episodes]
    assert geodesic == pytest.approx(EXPECTED["geodesic_m"], abs=1e-6)
    top = render_topdown(v2_house, grid=grid)
    assert hashlib.sha256(top.tobytes()).hexdigest() == EXPECTED["topdown_sha256"]


def test_a_version_2_spec_renders_as_then(v2_house: HouseSpec) -> None:
    ep = load_episodes(V2 / "train.json.gz")[0]
    with HouseRenderer(v2_house, 224, 224) as renderer:
        frame = renderer.render(
            ep.start_position, quat_xyzw_to_yaw(ep.start_rotation), depth=True, semantic=True
        )
    assert frame.depth is not None and frame.semantic is not None
    # block means, not bytes: another OpenGL implementation may round a pixel differently
    rgb = frame.rgb.reshape(8, 28, 8, 28, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(rgb, np.array(EXPECTED["rgb_block_means_8x8"]), atol=2.0)
    depth = frame.depth.reshape(8, 28, 8, 28).mean(axis=(1, 3))
    np.testing.assert_allclose(depth, np.array(EXPECTED["depth_block_means_8x8_m"]), atol=0.01)
    assert sorted(int(i) for i in np.unique(frame.semantic)) == EXPECTED["semantic_instances"]


def test_an_episode_file_plays_in_the_houses_beside_it(v2_house: HouseSpec) -> None:
    """The world env reads the v2 spec beside the file: its ground truth replays step for step."""
    path = V2 / "train.json.gz"
    gt = load_ground_truth(V2 / "train_gt.json.gz")
    env = HouseEnv(episodes_path=path)
    try:
        assert env.houses_dir == houses_dir_for(path)
        for ep in env.episodes:
            env.reset(options={"episode_id": ep.episode_id})
            assert env.house == v2_house
            info: dict[str, object] = {}
            for action in gt[ep.episode_id].actions:
                _, _, _, _, info = env.step(action)
            positions = env.get_agent_state().positions[:-1]
            assert [list(p) for p in positions] == [list(p) for p in gt[ep.episode_id].locations]
            assert info["success"] == 1.0
    finally:
        env.close()


def test_a_scene_without_its_spec_file_is_generated(tmp_path: Path) -> None:
    shutil.copy(V2 / "train.json.gz", tmp_path / "train.json.gz")
    assert house_from_scene_id("house_000011", houses_dir_for(tmp_path / "train.json.gz")) == generate_house(
        11
    )
    assert house_from_scene_id("house_000011") == generate_house(11)


def test_the_file_wins_over_the_generator(tmp_path: Path) -> None:
    """A generator change must not change the houses of an existing episode file: the house of a
    scene is whatever its spec file says, even when today's generator would build another."""
    house = generate_house(3)
    edited = house.model_copy(update={"objects": house.objects[:-2]})
    (tmp_path / "houses").mkdir()
    edited.save(tmp_path / "houses" / "house_000003.json")
    assert house_from_scene_id("house_000003", tmp_path / "houses") == edited != house


def test_bad_spec_files_give_one_line_errors(tmp_path: Path) -> None:
    houses = tmp_path / "houses"
    houses.mkdir()
    (houses / "house_000004.json").write_text('{"seed": 4, "rooms": "many"}')
    with pytest.raises(HouseSpecError) as err:
        house_from_scene_id("house_000004", houses)
    assert "house_000004.json: not a house spec" in str(err.value) and "\n" not in str(err.value)
    (houses / "house_000005.json").write_text("{not json")
    with pytest.raises(HouseSpecError, match=r"house_000005\.json: not a house spec"):
        house_from_scene_id("house_000005", houses)
    shutil.copy(V2_SPEC, houses / "house_000006.json")
    with pytest.raises(HouseSpecError, match="holds the house of seed 11, not house_000006"):
        house_from_scene_id("house_000006", houses)


def test_world_stats_of_an_episode_file_reads_its_houses(capsys: pytest.CaptureFixture[str]) -> None:
    from evals.cli import main

    assert main(["world", "stats", "--episodes", str(V2 / "train.json.gz"), "--json"]) == 0
    stats = json.loads(capsys.readouterr().out)
    assert stats["episodes_file"] == str(V2 / "train.json.gz") and stats["episodes"] == 2
    assert stats["families"]["corridor"] == 1 and stats["two_row_corridor_share"] == 1.0
    assert stats["geodesic_m"]["mean"] == pytest.approx(sum(EXPECTED["geodesic_m"]) / 2)
    assert stats["sub_instructions_per_instruction"] is None  # no segmentation file beside it
