"""Optional Habitat-Sim adapter: real R2R-CE episodes on Matterport3D scans, same interface as the
embedded MuJoCo world.

``habitat-sim`` is an optional extra (``pip install -c .ci/constraints.txt -e '.[habitat]'``, or
its conda package) and the MP3D scans are licence-gated, so neither exists on the project's CI
machines. Everything here that does not need the simulator is plain Python and tested: the
simulator description built from :class:`graph.config.AgentConfig` (R2R-CE sensors: RGB + depth
224x224, HFOV 90 deg, camera 1.25 m; FORWARD 0.25 m, TURN 30 deg; agent radius 0.1 m), the
episode -> scene path and start state conversion, camera poses, action checking, and the error
raised when the simulator is missing. :class:`HabitatVLNEnv` itself imports ``habitat_sim`` on
construction and is a thin loop over ``Simulator.step``.

Interface (as ``LGVLN-House-v0``, :mod:`evals.world.env`): episodes are given at construction
(a list of :class:`~evals.datasets.r2r_ce.Episode` or an R2R-CE ``{split}.json.gz``);
``reset(options={"episode_id": i})`` (or the next episode, or a seeded pick with ``seed``) ->
``(obs, info)``; ``step(action)`` with the VLN-CE actions 0 STOP, 1 FORWARD, 2 TURN_LEFT,
3 TURN_RIGHT -> ``(obs, reward, terminated, truncated, info)`` with VLN-CE's reward (geodesic
progress - 0.01, + 2.5 on a successful STOP); ``obs`` holds ``rgb`` uint8 (H, W, 3), ``depth``
float32 (H, W, 1) metres (when enabled), ``pose`` float64 (7,) = feet position ``(x, y, z)`` and
rotation ``[x, y, z, w]``, and ``instruction``; ``info`` carries the running metrics of
:mod:`evals.metrics`, ``collided``, ``episode_id`` and ``scene_id`` (``info["metrics"]``, the full
record, once the episode ends); ``get_agent_state`` / ``set_agent_state`` snapshot and restore the
agent. Frames are Habitat's own (world y up, camera along -z, quaternions [x, y, z, w]).
"""

from __future__ import annotations

import importlib
import math
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from evals.datasets.r2r_ce import (
    Episode,
    load_episodes,
)
from evals.metrics import EpisodeMetrics, evaluate_episode
from graph.config import AgentConfig
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT

#: VLN-CE action id -> habitat-sim action name (STOP is handled by the adapter)
HABITAT_ACTIONS: dict[int, str] = {
    FORWARD: "move_forward",
    TURN_LEFT: "turn_left",
    TURN_RIGHT: "turn_right",
}
#: VLN-CE reward terms (habitat-lab / VLN-CE ``SLACK_REWARD``, ``SUCCESS_REWARD``)
SLACK_REWARD = -0.01
SUCCESS_REWARD = 2.5
INSTALL_HINT = (
    "install the `habitat` extra: pip install -c .ci/constraints.txt -e '.[habitat]' (or conda habitat-sim)"
)


class HabitatUnavailableError(ImportError):
    """habitat-sim is not importable."""


class UnknownSceneError(FileNotFoundError):
    """An episode names a scene that is not under the scenes directory."""


def require_habitat() -> Any:
    """The ``habitat_sim`` module, or :class:`HabitatUnavailableError` naming the extra to install."""
    try:
        return importlib.import_module("habitat_sim")
    except ImportError as exc:
        raise HabitatUnavailableError(f"habitat-sim is not installed ({exc}); {INSTALL_HINT}") from None


def habitat_available() -> bool:
    try:
        require_habitat()
    except HabitatUnavailableError:
        return False
    return True


class HabitatConfig(BaseModel):
    """What the adapter needs beyond :class:`AgentConfig`."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    #: root that R2R-CE ``scene_id`` values are relative to (``data/scene_datasets`` in VLN-CE)
    scenes_dir: Path
    #: the agent cylinder's height, R2R-CE (VLN-CE ``AGENT_0.HEIGHT``)
    agent_height_m: float = Field(1.5, gt=0.0)
    depth: bool = True
    #: R2R-CE depth sensor range, metres (VLN-CE ``DEPTH_SENSOR.MIN_DEPTH/MAX_DEPTH``)
    depth_max_m: float = Field(10.0, gt=0.0)
    gpu_device_id: int = 0
    allow_sliding: bool = True


def scene_path(episode: Episode, scenes_dir: Path) -> Path:
    """The scan file of ``episode`` (``scenes_dir / scene_id``); :class:`UnknownSceneError` if missing."""
    path = Path(scenes_dir) / episode.scene_id
    if not path.is_file():
        raise UnknownSceneError(
            f"unknown scene {episode.scene_id!r} of episode {episode.episode_id}: {path} does not exist "
            f"(the MP3D scans go under {scenes_dir})"
        )
    return path


def simulator_description(agent: AgentConfig, habitat: HabitatConfig, scene: Path) -> dict[str, Any]:
    """The simulator set-up as plain data (what :func:`make_habitat_configuration` builds)."""
    cam = agent.camera
    sensors: list[dict[str, Any]] = [
        {
            "uuid": "rgb",
            "sensor_type": "COLOR",
            "resolution": [cam.height_px, cam.width_px],
            "position": [0.0, cam.height_m, 0.0],
            "hfov": cam.hfov_deg,
        }
    ]
    if habitat.depth:
        sensors.append({**sensors[0], "uuid": "depth", "sensor_type": "DEPTH"})
    acts = agent.actions
    return {
        "sim": {
            "scene_id": str(scene),
            "gpu_device_id": habitat.gpu_device_id,
            "allow_sliding": habitat.allow_sliding,
        },
        "agent": {
            "height": habitat.agent_height_m,
            "radius": acts.agent_radius_m,
            "sensors": sensors,
            "action_space": {
                "move_forward": acts.forward_m,
                "turn_left": acts.turn_deg,
                "turn_right": acts.turn_deg,
            },
        },
    }


def make_habitat_configuration(description: dict[str, Any]) -> Any:
    """A ``habitat_sim.Configuration`` from :func:`simulator_description` (needs habitat-sim)."""
    hs = require_habitat()
    sim_cfg = hs.SimulatorConfiguration()
    for key, value in description["sim"].items():
        setattr(sim_cfg, key, value)
    specs = []
    for s in description["agent"]["sensors"]:
        spec = hs.CameraSensorSpec()
        spec.uuid = s["uuid"]
        spec.sensor_type = getattr(hs.SensorType, s["sensor_type"])
        spec.resolution = s["resolution"]
        spec.position = s["position"]
        spec.hfov = s["hfov"]
        specs.append(spec)
    agent_cfg = hs.agent.AgentConfiguration()
    agent_cfg.height = description["agent"]["height"]
    agent_cfg.radius = description["agent"]["radius"]
    agent_cfg.sensor_specifications = specs
    agent_cfg.action_space = {
        name: hs.agent.ActionSpec(name, hs.agent.ActuationSpec(amount=amount))
        for name, amount in description["agent"]["action_space"].items()
    }
    return hs.Configuration(sim_cfg, [agent_cfg])


def check_action(action: object) -> int:
    """The action as an int in 0..3, or ``ValueError`` naming the action space."""
    if isinstance(action, bool) or not isinstance(action, int | np.integer) or not 0 <= int(action) <= 3:
        raise ValueError(
            f"action {action!r} is outside Discrete(4): 0 STOP, 1 FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT"
        )
    return int(action)


def rotation_matrix_xyzw(q: tuple[float, float, float, float] | list[float]) -> NDArray[np.float64]:
    """3x3 rotation of a unit quaternion ``[x, y, z, w]``."""
    x, y, z, w = (float(c) for c in q)
    n = math.sqrt(x * x + y * y + z * z + w * w)
    if not 0.5 < n < 1.5:
        raise ValueError(f"not a unit quaternion [x, y, z, w]: {q}")
    x, y, z, w = x / n, y / n, z / n, w / n
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def camera_pose(
    position: tuple[float, float, float] | list[float],
    rotation_xyzw: tuple[float, float, float, float] | list[float],
    camera_height_m: float,
) -> NDArray[np.float64]:
    """``T_cam_to_world`` (4, 4) of a camera ``camera_height_m`` above the agent, looking along its -z."""
    T = np.eye(4)
    R = rotation_matrix_xyzw(rotation_xyzw)
    T[:3, :3] = R
    T[:3, 3] = np.asarray(position, dtype=np.float64) + R @ np.array([0.0, camera_height_m, 0.0])
    return T


def start_state(episode: Episode) -> dict[str, list[float]]:
    """The episode's start as an agent-state snapshot (``position``, ``rotation`` [x, y, z, w])."""
    return {"position": list(episode.start_position), "rotation": list(episode.start_rotation)}


def pick_episode_index(
    episodes: Sequence[Episode], cursor: int, options: dict[str, Any] | None, rng: np.random.Generator | None
) -> int:
    """Which episode ``reset`` runs: ``options["episode_id"]``, else a seeded pick, else ``cursor``."""
    if not episodes:
        raise ValueError("no episodes")
    if options and "episode_id" in options:
        wanted = int(options["episode_id"])
        for i, ep in enumerate(episodes):
            if ep.episode_id == wanted:
                return i
        raise ValueError(f"unknown episode_id {wanted}")
    if rng is not None:
        return int(rng.integers(0, len(episodes)))
    return cursor % len(episodes)


def vlnce_reward(before_m: float, after_m: float, stopped: bool, success: bool) -> float:
    """VLN-CE's reward: geodesic progress minus 0.01 per action, plus 2.5 on a successful STOP."""
    progress = before_m - after_m if math.isfinite(before_m) and math.isfinite(after_m) else 0.0
    return progress + SLACK_REWARD + (SUCCESS_REWARD if stopped and success else 0.0)


class HabitatVLNEnv:
    """Drives habitat-sim through R2R-CE episodes (see the module docstring for the interface)."""

    def __init__(
        self,
        habitat: HabitatConfig,
        episodes: Sequence[Episode] | None = None,
        episodes_path: str | Path | None = None,
        agent: AgentConfig | None = None,
    ) -> None:
        self._hs = require_habitat()
        if episodes is not None and episodes_path is None:
            self.episodes = list(episodes)
        elif episodes_path is not None and episodes is None:
            self.episodes = load_episodes(episodes_path)
        else:
            raise ValueError("give episodes or episodes_path (one of them)")
        if not self.episodes:
            raise ValueError("no episodes")
        self.habitat = habitat
        self.agent_config = agent or AgentConfig()
        self._sim: Any = None
        self._scene: Path | None = None
        self._cursor = 0
        self.episode: Episode | None = None
        self._positions: list[list[float]] = []
        self._actions: list[int] = []
        self._collisions: list[bool] = []
        self._done = False

    # -- simulator plumbing
    def _load_scene(self, episode: Episode) -> None:
        scene = scene_path(episode, self.habitat.scenes_dir)
        if self._sim is not None and scene == self._scene:
            return
        cfg = make_habitat_configuration(simulator_description(self.agent_config, self.habitat, scene))
        if self._sim is None:
            self._sim = self._hs.Simulator(cfg)
        else:
            self._sim.reconfigure(cfg)
        self._scene = scene

    def geodesic(self, a: Any, b: Any) -> float:
        path = self._hs.ShortestPath()
        path.requested_start = np.asarray(a, dtype=np.float32)
        path.requested_end = np.asarray(b, dtype=np.float32)
        self._sim.pathfinder.find_path(path)
        return float(path.geodesic_distance)

    def _distance_to_goal(self) -> float:
        assert self.episode is not None
        return self.geodesic(self._positions[-1], self.episode.goal_position)

    def _observe(self, raw: dict[str, Any]) -> dict[str, Any]:
        assert self.episode is not None
        state = self.get_agent_state()
        obs: dict[str, Any] = {
            "rgb": np.ascontiguousarray(raw["rgb"][..., :3], dtype=np.uint8),
            "pose": np.array([*state["position"], *state["rotation"]], dtype=np.float64),
            "instruction": self.episode.instruction.instruction_text,
        }
        if self.habitat.depth:
            obs["depth"] = np.asarray(raw["depth"], dtype=np.float32)[..., None]
        return obs

    # -- the environment interface
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        rng = np.random.default_rng(seed) if seed is not None else None
        index = pick_episode_index(self.episodes, self._cursor, options, rng)
        self._cursor = index + 1
        episode = self.episodes[index]
        self._load_scene(episode)
        self.episode = episode
        self.set_agent_state(start_state(episode))
        self._positions = [list(episode.start_position)]
        self._actions, self._collisions, self._done = [], [], False
        return self._observe(self._sim.get_sensor_observations()), self._info()

    def step(self, action: object) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = check_action(action)
        if self.episode is None or self._done:
            raise RuntimeError("call reset() before step() (the episode has ended)")
        before = self._distance_to_goal()
        if a == STOP:
            raw = self._sim.get_sensor_observations()
            collided = False
        else:
            raw = self._sim.step(HABITAT_ACTIONS[a])
            collided = bool(self._sim.previous_step_collided)
        self._actions.append(a)
        self._collisions.append(collided)
        self._positions.append(self.get_agent_state()["position"])
        terminated = a == STOP
        truncated = not terminated and len(self._actions) >= self.agent_config.actions.max_actions
        self._done = terminated or truncated
        info = self._info()
        info["collided"] = collided
        reward = vlnce_reward(before, float(info["distance_to_goal"]), terminated, info["success"] > 0.0)
        return self._observe(raw), reward, terminated, truncated, info

    def metrics(self) -> EpisodeMetrics:
        if self.episode is None:
            raise RuntimeError("no episode: call reset first")
        return evaluate_episode(
            self.episode, self._positions, self._actions, self.geodesic, collisions=self._collisions
        )

    def _info(self) -> dict[str, Any]:
        record = self.metrics()
        info: dict[str, Any] = {**record.model_dump(), "collided": False}
        if self._done:
            info["metrics"] = record
        return info

    def get_agent_state(self) -> dict[str, Any]:
        state = self._sim.get_agent(0).get_state()
        q = state.rotation  # numpy-quaternion (w, x, y, z)
        return {
            "position": [float(c) for c in state.position],
            "rotation": [float(q.x), float(q.y), float(q.z), float(q.w)],
        }

    def set_agent_state(self, state: dict[str, Any]) -> None:
        common = importlib.import_module("habitat_sim.utils.common")
        agent_state = self._hs.AgentState()
        agent_state.position = np.asarray(state["position"], dtype=np.float32)
        agent_state.rotation = common.quat_from_coeffs(np.asarray(state["rotation"], dtype=np.float64))
        self._sim.get_agent(0).set_state(agent_state)

    def close(self) -> None:
        if self._sim is not None:
            self._sim.close()
            self._sim = None
