"""The Habitat adapter's simulator-free parts: configuration, episode conversion, poses, errors."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from evals.datasets import load_episodes
from evals.datasets.generate import quat_xyzw_to_yaw
from evals.habitat_env import (
    HabitatConfig,
    HabitatUnavailableError,
    HabitatVLNEnv,
    UnknownSceneError,
    camera_pose,
    check_action,
    habitat_available,
    pick_episode_index,
    require_habitat,
    scene_path,
    simulator_description,
    start_state,
    vlnce_reward,
)
from graph.config import AgentConfig

REAL = Path(__file__).parent / "data" / "r2r_ce_val_seen_3.json.gz"
needs_no_habitat = pytest.mark.skipif(habitat_available(), reason="habitat-sim is installed here")


@needs_no_habitat
def test_missing_simulator_names_the_extra(tmp_path: Path) -> None:
    with pytest.raises(HabitatUnavailableError, match=r"habitat.*extra"):
        require_habitat()
    with pytest.raises(ImportError, match=r"\.\[habitat\]"):
        HabitatVLNEnv(HabitatConfig(scenes_dir=tmp_path), episodes_path=REAL)


def test_simulator_description_carries_r2r_ce_settings(tmp_path: Path) -> None:
    desc = simulator_description(AgentConfig(), HabitatConfig(scenes_dir=tmp_path), tmp_path / "x.glb")
    rgb, depth = desc["agent"]["sensors"]
    assert rgb["uuid"] == "rgb" and depth["sensor_type"] == "DEPTH"
    assert rgb["resolution"] == [224, 224] and rgb["hfov"] == 90.0 and rgb["position"] == [0.0, 1.25, 0.0]
    assert desc["agent"]["action_space"] == {"move_forward": 0.25, "turn_left": 30.0, "turn_right": 30.0}
    assert desc["agent"]["radius"] == 0.1 and desc["sim"]["scene_id"] == str(tmp_path / "x.glb")
    no_depth = simulator_description(AgentConfig(), HabitatConfig(scenes_dir=tmp_path, depth=False), tmp_path)
    assert [s["uuid"] for s in no_depth["agent"]["sensors"]] == ["rgb"]


def test_real_episode_conversion(tmp_path: Path) -> None:
    ep = load_episodes(REAL)[0]
    with pytest.raises(UnknownSceneError, match="s8pcmisQ38h"):
        scene_path(ep, tmp_path)
    scan = tmp_path / ep.scene_id
    scan.parent.mkdir(parents=True)
    scan.write_bytes(b"glb")
    assert scene_path(ep, tmp_path) == scan
    state = start_state(ep)
    assert state["position"] == [5.582849979400635, -1.6265579462051392, 2.817889928817749]
    assert state["rotation"] == [-0.0, 0.9659258262890683, -0.0, -0.25881904510252063]


def test_camera_pose_looks_along_the_agent_heading() -> None:
    T = camera_pose([1.0, 0.5, -2.0], [0.0, 0.0, 0.0, 1.0], 1.25)
    assert np.allclose(T[:3, :3], np.eye(3)) and np.allclose(T[:3, 3], [1.0, 1.75, -2.0])
    ep = load_episodes(REAL)[0]
    T = camera_pose(list(ep.start_position), list(ep.start_rotation), 1.25)
    yaw = quat_xyzw_to_yaw(ep.start_rotation)
    forward = T[:3, :3] @ np.array([0.0, 0.0, -1.0])
    assert np.allclose(forward, [-math.sin(yaw), 0.0, -math.cos(yaw)], atol=1e-9)
    assert np.allclose(T[:3, :3] @ T[:3, :3].T, np.eye(3), atol=1e-12)
    assert T[1, 3] == pytest.approx(ep.start_position[1] + 1.25)


def test_actions_outside_the_space_are_refused() -> None:
    assert [check_action(a) for a in (0, 1, 2, np.int64(3))] == [0, 1, 2, 3]
    for bad in (4, -1, 1.0, True, "1", None):
        with pytest.raises(ValueError, match=r"Discrete\(4\)"):
            check_action(bad)


def test_episode_choice_and_reward() -> None:
    eps = load_episodes(REAL)
    assert pick_episode_index(eps, 0, {"episode_id": 3}, None) == 2
    assert pick_episode_index(eps, 4, None, None) == 1
    picks = {pick_episode_index(eps, 0, None, np.random.default_rng(s)) for s in range(20)}
    assert picks == {0, 1, 2}
    with pytest.raises(ValueError, match="unknown episode_id 9"):
        pick_episode_index(eps, 0, {"episode_id": 9}, None)
    assert vlnce_reward(5.0, 4.75, False, False) == pytest.approx(0.24)
    assert vlnce_reward(2.0, 2.0, True, True) == pytest.approx(2.49)
    assert vlnce_reward(2.0, 2.0, True, False) == pytest.approx(-0.01)
    assert vlnce_reward(math.inf, 3.0, False, False) == pytest.approx(-0.01)
