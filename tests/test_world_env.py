"""The gymnasium env LGVLN-House-v0: checker, sliding collisions, resume, reference agents, bad input."""

from __future__ import annotations

import json
import math
from collections.abc import Iterator
from pathlib import Path

import gymnasium
import numpy as np
import pytest
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env

import evals.world  # noqa: F401  (registers the env)
from evals.cli import main
from evals.datasets.generate import generate_split
from evals.datasets.r2r_ce import Episode
from evals.world import navigation as nav
from evals.world.agent import slide_move
from evals.world.env import ENV_ID, AgentState, HouseEnv, WorldConfig
from evals.world.follower import RandomAgent, ShortestPathFollower, run_episode
from evals.world.house import generate_house

SENSORS = WorldConfig(depth=True, pose=True, semantic=True)


@pytest.fixture(scope="module")
def episodes() -> list[Episode]:
    return list(generate_split("val_unseen", houses=2, per_house=3, seed=0).episodes)


@pytest.fixture(scope="module")
def env(episodes: list[Episode]) -> Iterator[HouseEnv]:
    e = HouseEnv(episodes=episodes, config=SENSORS)
    yield e
    e.close()


def test_registered_and_passes_the_env_checker(episodes: list[Episode]) -> None:
    env = gymnasium.make(ENV_ID, episodes=episodes[:2], config=SENSORS, render_mode="rgb_array")
    inner = env.unwrapped
    assert isinstance(inner, HouseEnv)
    check_env(inner, skip_render_check=False)
    obs, info = env.reset(seed=1)
    assert set(obs) == {"rgb", "depth", "pose", "semantic", "instruction"}
    assert obs["instruction"] == inner.episode.instruction.instruction_text
    assert env.action_space == gymnasium.spaces.Discrete(4)
    for key in ("distance_to_goal", "success", "spl", "path_length", "collisions", "steps"):
        assert key in info
    env.close()


def test_only_enabled_sensors_are_observed(episodes: list[Episode]) -> None:
    env = HouseEnv(episodes=episodes[:1])
    obs, _ = env.reset()
    assert set(obs) == {"rgb", "instruction"}
    assert isinstance(env.observation_space, spaces.Dict)
    assert set(env.observation_space.spaces) == {"rgb", "instruction"}
    env.close()


def test_actions_move_and_turn_the_agent_in_habitat_frame(env: HouseEnv) -> None:
    env.reset(options={"episode_id": env.episodes[0].episode_id})
    s0 = env.get_agent_state()
    yaw0 = env.agent_yaw_rad
    env.step(2)  # TURN_LEFT: +30 deg about +y
    assert env.agent_yaw_rad == pytest.approx(yaw0 + math.radians(30))
    _, _, _, _, info = env.step(3)
    assert env.agent_yaw_rad == pytest.approx(yaw0)
    obs, _, _, _, info = env.step(1)
    s1 = env.get_agent_state()
    moved = np.subtract(s1.position, s0.position)
    if not info["collided"]:
        # forward is -z at yaw 0, rotated by yaw about +y
        np.testing.assert_allclose(moved, [-0.25 * math.sin(yaw0), 0.0, -0.25 * math.cos(yaw0)], atol=1e-9)
    np.testing.assert_allclose(obs["pose"][:3], s1.position)
    q = obs["pose"][3:]
    assert q[0] == 0.0 and q[2] == 0.0 and q[1] == pytest.approx(math.sin(yaw0 / 2.0))


def test_stop_terminates_and_reports_metrics(env: HouseEnv) -> None:
    env.reset(options={"episode_id": env.episodes[1].episode_id})
    _, reward, terminated, truncated, info = env.step(0)
    assert terminated and not truncated
    assert info["success"] == 0.0  # far from the goal
    m = info["metrics"]
    assert m.steps_taken == 1 and m.distance_to_goal == pytest.approx(
        env.episode.info.geodesic_distance, abs=0.1
    )
    assert reward == pytest.approx(-0.01, abs=1e-6)
    with pytest.raises(RuntimeError, match="episode is over"):
        env.step(1)


def test_collisions_slide_along_walls() -> None:
    house = generate_house(11)
    grid = nav.navigable_grid(house)
    # a spot against a solid stretch of some room's north wall: free along it, blocked just north of it
    spot = None
    for room in house.rooms:
        ix0, iz0, ix1, _ = room.interior
        for x in np.arange(ix0 + 0.6, ix1 - 0.6, 0.1):
            z = iz0 + next(dz for dz in np.arange(0.0, 1.0, 0.005) if grid.is_navigable(x, iz0 + dz))
            along = np.linspace(-0.5, 0.5, 41)
            if all(grid.is_navigable(x + dx, z) and not grid.is_navigable(x + dx, z - 0.03) for dx in along):
                spot = (float(x), float(z))
                break
        if spot:
            break
    assert spot is not None
    x, z = spot
    # straight into the wall: no motion, a collision
    res = slide_move(grid, x, z, 0.0, -0.25)
    assert res.collided and res.z == pytest.approx(z, abs=1e-9) and res.x == pytest.approx(x)
    # 45 deg into the wall: the x component survives (sliding), z stays blocked
    d = 0.25 / math.sqrt(2.0)
    res = slide_move(grid, x, z, d, -d)
    assert res.collided
    assert res.x - x == pytest.approx(d, abs=0.02)
    assert res.z <= z + 1e-9 and res.z >= z - 0.02
    assert grid.is_navigable(res.x, res.z)
    # in open floor nothing collides and the move is exact
    res = slide_move(grid, x, z + 0.3, d, d)
    assert not res.collided and (res.x, res.z) == pytest.approx((x + d, z + 0.3 + d))


def test_random_walk_never_leaves_the_navigable_grid(env: HouseEnv) -> None:
    env.reset(options={"episode_id": env.episodes[2].episode_id})
    rng = np.random.default_rng(0)
    collisions = 0
    for _ in range(120):
        _, _, term, trunc, info = env.step(int(rng.choice([1, 1, 1, 2, 3])))
        x, _, z = env.get_agent_state().position
        assert env.grid.is_navigable(x, z)
        collisions += info["collided"]
        if term or trunc:
            break
    assert info["collisions"] == collisions


def test_agent_state_round_trip_gives_identical_observations(episodes: list[Episode]) -> None:
    env = HouseEnv(episodes=episodes, config=SENSORS)
    env.reset(options={"episode_id": episodes[3].episode_id})
    for a in (1, 1, 2, 1, 3, 1, 1):
        env.step(a)
    saved = env.get_agent_state().model_dump_json()
    later = [env.step(a) for a in (1, 2, 1, 1)]
    env.close()

    other = HouseEnv(episodes=episodes, config=SENSORS)
    other.reset(options={"episode_id": episodes[0].episode_id})
    obs = other.set_agent_state(AgentState.model_validate_json(saved))
    assert obs["pose"] is not None
    for (obs_a, r_a, term_a, trunc_a, info_a), a in zip(later, (1, 2, 1, 1), strict=True):
        obs_b, r_b, term_b, trunc_b, info_b = other.step(a)
        for key in ("rgb", "depth", "semantic", "pose"):
            np.testing.assert_array_equal(obs_a[key], obs_b[key])
        assert (r_a, term_a, trunc_a) == (r_b, term_b, trunc_b)
        assert {k: v for k, v in info_a.items() if k != "metrics"} == {
            k: v for k, v in info_b.items() if k != "metrics"
        }
    assert json.loads(saved)["episode_id"] == episodes[3].episode_id
    other.close()


def test_reset_with_a_seed_is_deterministic(env: HouseEnv) -> None:
    a, _ = env.reset(seed=7)
    ep_a = env.episode.episode_id
    b, _ = env.reset(seed=7)
    assert env.episode.episode_id == ep_a
    np.testing.assert_array_equal(a["rgb"], b["rgb"])
    np.testing.assert_array_equal(a["depth"], b["depth"])


def test_follower_reaches_every_goal_efficiently(episodes: list[Episode]) -> None:
    env = gymnasium.make(ENV_ID, episodes=episodes)
    inner = env.unwrapped
    assert isinstance(inner, HouseEnv)
    follower = ShortestPathFollower(inner)
    for ep in episodes:
        info = run_episode(inner, follower, options={"episode_id": ep.episode_id})
        m = info["metrics"]
        assert m.success == 1.0, m
        assert m.spl > 0.95, m
        assert m.distance_to_goal < 0.5
    env.close()


def test_random_agent_runs(env: HouseEnv) -> None:
    info = run_episode(env, RandomAgent(3), options={"episode_id": env.episodes[0].episode_id})
    assert info["steps"] >= 1
    assert info["metrics"].steps_taken == info["steps"]


def test_bad_input_gives_clear_errors(episodes: list[Episode], env: HouseEnv) -> None:
    env.reset(options={"episode_id": episodes[0].episode_id})
    for bad in (7, -1, 1.5, "forward", None):
        with pytest.raises(ValueError, match="outside the action space Discrete"):
            env.step(bad)
    unknown = episodes[0].model_copy(update={"scene_id": "mp3d/zsNo4HB9uLZ/zsNo4HB9uLZ.glb"})
    with pytest.raises(ValueError, match="unknown scene 'mp3d/zsNo4HB9uLZ"):
        HouseEnv(episodes=[unknown])
    house = generate_house(int(episodes[0].scene_id.split("_")[1]))
    wall = next(w for w in house.walls if w.min[1] == 0.0 and w.max[0] - w.min[0] > 0.5)
    inside = ((wall.min[0] + wall.max[0]) / 2.0, 0.0, (wall.min[2] + wall.max[2]) / 2.0)
    in_wall = episodes[0].model_copy(update={"start_position": inside})
    bad_env = HouseEnv(episodes=[in_wall])
    with pytest.raises(ValueError, match=r"start position .* is inside a wall or furniture"):
        bad_env.reset()
    bad_env.close()
    with pytest.raises(ValueError, match="unknown episode_id"):
        env.reset(options={"episode_id": 10**9})


def test_cli_world_render_writes_pngs(tmp_path: Path) -> None:
    out = tmp_path / "h"
    assert main(["world", "render", "--house", "11", "--out", str(out), "--views", "2", "--json"]) == 0
    names = sorted(p.name for p in out.iterdir())
    assert "map.png" in names and "house_000011.json" in names
    for i in range(2):
        for kind in ("rgb", "depth", "semantic"):
            assert f"view{i:02d}_{kind}.png" in names
    assert not any(".tmp" in n for n in names)
