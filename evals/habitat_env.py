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

Interface (as the MuJoCo env): ``reset(options={"episode": Episode})`` -> ``(obs, info)``;
``step(action)`` with the VLN-CE actions 0 STOP, 1 FORWARD, 2 TURN_LEFT, 3 TURN_RIGHT -> ``(obs,
reward, terminated, truncated, info)``; ``obs`` holds ``rgb`` uint8 (H, W, 3), ``depth`` float32
(H, W, 1) metres (when enabled), ``pose`` float64 (4, 4) ``T_cam_to_world`` and ``instruction``;
``info`` carries the running metrics; ``get_agent_state`` / ``set_agent_state`` snapshot and
restore the agent. Frames are Habitat's own (world y up, camera along -z, quaternions [x, y, z, w]).
"""

from __future__ import annotations

import importlib
import math
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from evals.datasets.r2r_ce import ACTION_FORWARD, ACTION_STOP, ACTION_TURN_LEFT, ACTION_TURN_RIGHT, Episode
from evals.metrics import EpisodeMetrics, evaluate_episode
from graph.config import AgentConfig

#: VLN-CE action id -> habitat-sim action name (STOP is handled by the adapter)
HABITAT_ACTIONS: dict[int, str] = {
    ACTION_FORWARD: "move_forward",
    ACTION_TURN_LEFT: "turn_left",
    ACTION_TURN_RIGHT: "turn_right",
}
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


class HabitatVLNEnv:
    """Drives habitat-sim through R2R-CE episodes (see the module docstring for the interface)."""

    def __init__(self, habitat: HabitatConfig, agent: AgentConfig | None = None) -> None:
        self._hs = require_habitat()
        self.habitat = habitat
        self.agent_config = agent or AgentConfig()
        self._sim: Any = None
        self._scene: Path | None = None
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

    def _observe(self, raw: dict[str, Any]) -> dict[str, Any]:
        assert self.episode is not None
        state = self.get_agent_state()
        obs: dict[str, Any] = {
            "rgb": np.ascontiguousarray(raw["rgb"][..., :3], dtype=np.uint8),
            "pose": camera_pose(state["position"], state["rotation"], self.agent_config.camera.height_m),
            "instruction": self.episode.instruction.instruction_text,
        }
        if self.habitat.depth:
            obs["depth"] = np.asarray(raw["depth"], dtype=np.float32)[..., None]
        return obs

    # -- the environment interface
    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        del seed  # habitat-sim's stepping is deterministic; nothing to seed
        episode = (options or {}).get("episode")
        if not isinstance(episode, Episode):
            raise ValueError("reset needs options={'episode': Episode}")
        self._load_scene(episode)
        self.episode = episode
        self.set_agent_state(start_state(episode))
        self._positions = [list(episode.start_position)]
        self._actions, self._collisions, self._done = [], [], False
        return self._observe(self._sim.get_sensor_observations()), self._info()

    def step(self, action: object) -> tuple[dict[str, Any], float, bool, bool, dict[str, Any]]:
        a = check_action(action)
        if self.episode is None or self._done:
            raise RuntimeError("call reset(options={'episode': ...}) before step (the episode has ended)")
        if a == ACTION_STOP:
            raw = self._sim.get_sensor_observations()
            collided = False
            self._done = True
        else:
            raw = self._sim.step(HABITAT_ACTIONS[a])
            collided = bool(self._sim.previous_step_collided)
        self._actions.append(a)
        self._collisions.append(collided)
        self._positions.append(self.get_agent_state()["position"])
        truncated = not self._done and len(self._actions) >= self.agent_config.actions.max_actions
        self._done = self._done or truncated
        return self._observe(raw), 0.0, a == ACTION_STOP, truncated, self._info()

    def metrics(self) -> EpisodeMetrics:
        if self.episode is None:
            raise RuntimeError("no episode: call reset first")
        return evaluate_episode(
            self.episode, self._positions, self._actions, self.geodesic, collisions=self._collisions
        )

    def _info(self) -> dict[str, Any]:
        return self.metrics().model_dump()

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
