"""``LGVLN-House-v0``: VLN-CE in the generated houses, as a gymnasium environment.

- Actions, ``Discrete(4)`` in VLN-CE order: 0 STOP, 1 FORWARD (``forward_m``, 0.25 m),
  2 TURN_LEFT, 3 TURN_RIGHT (``turn_deg``, 30 deg). STOP ends the episode (``terminated``); running out
  of ``max_steps`` actions truncates it.
- Observations, a dict: ``rgb`` uint8 (H, W, 3) and ``instruction`` (``spaces.Text``) always;
  ``depth`` float32 (H, W, 1) metres along the optical axis, ``pose`` float64 (7,) = agent position
  ``(x, y, z)`` of its feet and rotation ``[x, y, z, w]`` (Habitat frame: y up, forward is -z at yaw 0,
  yaw about +y), and ``semantic`` int32 (H, W) instance ids (see :attr:`HouseEnv.instances` for their
  category and room) only when :class:`WorldConfig` enables them.
- ``info``: the running metrics of :mod:`evals.metrics` (``distance_to_goal`` geodesic, ``success``,
  ``spl``, ``oracle_success``, ``path_length``, ``collisions``, ``steps``; ``success`` and ``spl`` are
  0 until STOP), plus ``collided`` (last action), ``episode_id`` and ``scene_id``; when the episode
  ends, ``info["metrics"]`` is the full :class:`evals.metrics.EpisodeMetrics` record (nDTW included).
- Reward (VLN-CE's): decrease of the geodesic distance to the goal, minus 0.01 per action, plus 2.5
  on a successful STOP.
- :meth:`HouseEnv.get_agent_state` / :meth:`HouseEnv.set_agent_state` save and restore the pose and
  the episode's progress (a JSON-able :class:`AgentState`); rendering is deterministic, so the same
  state gives the same observation.

Episodes come from the caller: ``episodes`` (a list of :class:`evals.datasets.r2r_ce.Episode`, e.g.
``evals.datasets.generate.generate_split(...).episodes``) or ``episodes_path`` (an R2R-CE
``{split}.json.gz``); the world never generates episodes itself (the datasets layer builds on the
world, not the other way round). Their scenes are the house specs in ``houses_dir`` (by default
``houses/`` beside ``episodes_path``, where ``lgvln episodes generate`` writes them); a scene
without a spec file there is generated from its seed. ``reset()`` takes the next episode in order;
``reset(seed=s)`` picks one from the seeded generator; ``options={"episode_id": i}`` picks that one.
"""

from __future__ import annotations

import math
import string
from collections.abc import Sequence
from pathlib import Path
from typing import Any, SupportsFloat

import gymnasium
import numpy as np
from gymnasium import spaces
from numpy.typing import NDArray
from pydantic import BaseModel, ConfigDict, Field

from evals.datasets.r2r_ce import (
    Episode,
    load_episodes,
)
from evals.metrics import EpisodeMetrics, evaluate_episode
from evals.world import navigation as nav
from evals.world.agent import forward_vector, slide_move
from evals.world.house import house_from_scene_id
from evals.world.render import Z_FAR_M, HouseRenderer, Instance
from evals.world.spec import HouseSpec, houses_dir_for, seed_from_scene_id
from graph.config import AgentConfig
from graph.env import ACTION_NAMES, FORWARD, STOP, TURN_LEFT, TURN_RIGHT

ENV_ID = "LGVLN-House-v0"

#: characters an instruction observation may hold
INSTRUCTION_CHARSET = string.ascii_letters + string.digits + string.punctuation + " "
SUCCESS_REWARD = 2.5
SLACK_REWARD = -0.01

_DEFAULTS = AgentConfig()


class WorldConfig(BaseModel):
    """Sensors and actions of the world; defaults are R2R-CE's (from :class:`graph.config.AgentConfig`)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    width_px: int = Field(_DEFAULTS.camera.width_px, gt=0)
    height_px: int = Field(_DEFAULTS.camera.height_px, gt=0)
    hfov_deg: float = Field(_DEFAULTS.camera.hfov_deg, gt=0.0, lt=180.0)
    camera_height_m: float = Field(_DEFAULTS.camera.height_m, gt=0.0)
    forward_m: float = Field(_DEFAULTS.actions.forward_m, gt=0.0)
    turn_deg: float = Field(_DEFAULTS.actions.turn_deg, gt=0.0)
    agent_radius_m: float = Field(_DEFAULTS.actions.agent_radius_m, gt=0.0)
    success_distance_m: float = Field(_DEFAULTS.actions.success_distance_m, gt=0.0)
    #: VLN-CE's episode limit (its ``MAX_EPISODE_STEPS``); the agent's own budget is smaller
    max_steps: int = Field(500, gt=0)
    depth: bool = False
    pose: bool = False
    semantic: bool = False
    max_instruction_chars: int = Field(2048, gt=0)

    @classmethod
    def from_agent_config(cls, config: AgentConfig, **sensors: Any) -> WorldConfig:
        return cls(
            width_px=config.camera.width_px,
            height_px=config.camera.height_px,
            hfov_deg=config.camera.hfov_deg,
            camera_height_m=config.camera.height_m,
            forward_m=config.actions.forward_m,
            turn_deg=config.actions.turn_deg,
            agent_radius_m=config.actions.agent_radius_m,
            success_distance_m=config.actions.success_distance_m,
            **sensors,
        )


class AgentState(BaseModel):
    """Everything needed to resume an episode exactly (JSON-able, a few kB)."""

    model_config = ConfigDict(frozen=True, extra="forbid")
    episode_id: int
    scene_id: str
    position: tuple[float, float, float]
    rotation: tuple[float, float, float, float]
    #: heading as a whole number of turns from the episode's start heading (keeps yaw exact)
    heading_steps: int
    start_yaw_rad: float
    positions: tuple[tuple[float, float, float], ...]
    actions: tuple[int, ...]
    collided: tuple[bool, ...]
    done: bool

    @property
    def yaw_rad(self) -> float:
        return _yaw_from_quat(self.rotation)


def _yaw_from_quat(q: Sequence[float]) -> float:
    x, y, z, w = (float(c) for c in q)
    fx = -2.0 * (x * z + w * y)
    fz = -(1.0 - 2.0 * (x * x + y * y))
    return math.atan2(-fx, -fz)


def quat_from_yaw(yaw: float) -> tuple[float, float, float, float]:
    """``[x, y, z, w]`` of a rotation by ``yaw`` about +y."""
    return (0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0))


_quat_from_yaw = quat_from_yaw


class HouseEnv(gymnasium.Env[dict[str, Any], np.int64]):
    """VLN-CE episodes in generated houses; see the module docstring."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 4}  # noqa: RUF012 (gymnasium's own declaration)

    def __init__(
        self,
        episodes: Sequence[Episode] | None = None,
        episodes_path: str | Path | None = None,
        config: WorldConfig | None = None,
        render_mode: str | None = None,
        houses_dir: str | Path | None = None,
    ) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r} is not supported; use 'rgb_array' or None")
        self.render_mode = render_mode
        self.config = config or WorldConfig()
        if (episodes is None) == (episodes_path is None):
            raise ValueError(
                "give episodes or episodes_path (one of them; generated episodes come from "
                "evals.datasets.generate.generate_split)"
            )
        if episodes_path is not None:
            episodes = load_episodes(episodes_path)
        if not episodes:
            raise ValueError("no episodes")
        if houses_dir is None and episodes_path is not None:
            houses_dir = houses_dir_for(episodes_path)
        #: where the scenes' spec files are read from (None: every scene is generated from its seed)
        self.houses_dir: Path | None = None if houses_dir is None else Path(houses_dir)
        for ep in episodes:
            try:
                seed_from_scene_id(ep.scene_id)
            except ValueError as exc:
                raise ValueError(f"episode {ep.episode_id}: {exc}") from None
        self.episodes: list[Episode] = list(episodes)
        self._by_id = {ep.episode_id: i for i, ep in enumerate(self.episodes)}
        c = self.config
        obs: dict[str, spaces.Space[Any]] = {
            "rgb": spaces.Box(0, 255, (c.height_px, c.width_px, 3), np.uint8),
            "instruction": spaces.Text(c.max_instruction_chars, min_length=0, charset=INSTRUCTION_CHARSET),
        }
        if c.depth:
            obs["depth"] = spaces.Box(0.0, Z_FAR_M, (c.height_px, c.width_px, 1), np.float32)
        if c.pose:
            obs["pose"] = spaces.Box(-1e4, 1e4, (7,), np.float64)
        if c.semantic:
            obs["semantic"] = spaces.Box(0, np.iinfo(np.int32).max, (c.height_px, c.width_px), np.int32)
        self.observation_space = spaces.Dict(obs)
        self.action_space = spaces.Discrete(4)
        self._turn_rad = math.radians(c.turn_deg)
        self._cursor = 0
        self._house: HouseSpec | None = None
        self._renderer: HouseRenderer | None = None
        self._grid: nav.NavigableGrid | None = None
        self._episode: Episode | None = None
        self._field: NDArray[np.float32] | None = None
        self._state: AgentState | None = None
        self._last_obs: dict[str, Any] | None = None
        #: (number of positions seen, their closest geodesic distance to the goal): oracle success
        self._closest: tuple[int, float] = (0, math.inf)

    # ---- houses and episodes ------------------------------------------------------------------

    @property
    def house(self) -> HouseSpec:
        if self._house is None:
            raise RuntimeError("call reset() first")
        return self._house

    @property
    def grid(self) -> nav.NavigableGrid:
        if self._grid is None:
            raise RuntimeError("call reset() first")
        return self._grid

    @property
    def episode(self) -> Episode:
        if self._episode is None:
            raise RuntimeError("call reset() first")
        return self._episode

    @property
    def goal_field(self) -> NDArray[np.float32]:
        """Geodesic distance (m) of every grid cell to the current episode's goal."""
        if self._field is None:
            raise RuntimeError("call reset() first")
        return self._field

    @property
    def renderer(self) -> HouseRenderer:
        if self._renderer is None:
            raise RuntimeError("call reset() first")
        return self._renderer

    @property
    def loaded_scene_id(self) -> str | None:
        """The house currently loaded (None before the first reset)."""
        return None if self._house is None else self._house.scene_id

    @property
    def agent_yaw_rad(self) -> float:
        state = self.get_agent_state()
        return state.start_yaw_rad + state.heading_steps * self._turn_rad

    @property
    def instances(self) -> list[Instance]:
        """Instance ``i`` of the ``semantic`` observation is ``instances[i - 1]`` (0 is nothing)."""
        if self._renderer is None:
            raise RuntimeError("call reset() first")
        return self._renderer.instances

    def _load_scene(self, scene_id: str) -> None:
        if self._house is not None and self._house.scene_id == scene_id and self._renderer is not None:
            return
        house = house_from_scene_id(scene_id, self.houses_dir)
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        c = self.config
        self._house = house
        self._grid = nav.navigable_grid(house, agent_radius_m=c.agent_radius_m)
        self._renderer = HouseRenderer(house, c.width_px, c.height_px, c.hfov_deg, c.camera_height_m)

    def _begin(self, episode: Episode) -> None:
        self._load_scene(episode.scene_id)
        grid = self.grid
        where = f"episode {episode.episode_id} in {episode.scene_id}"
        sx, _, sz = episode.start_position
        if not grid.is_navigable(sx, sz):
            raise ValueError(
                f"{where}: start position ({sx:.3f}, {sz:.3f}) is inside a wall or furniture "
                f"(not navigable for an agent of radius {grid.agent_radius_m} m)"
            )
        gx, _, gz = episode.goal_position
        if not grid.is_navigable(gx, gz):
            raise ValueError(f"{where}: goal position ({gx:.3f}, {gz:.3f}) is not navigable")
        field = nav.distance_field(grid, episode.goal_position)
        if not np.isfinite(field[grid.world_to_cell(sx, sz)]):
            raise ValueError(f"{where}: the goal cannot be reached from the start")
        self._episode = episode
        self._field = field
        self._closest = (0, math.inf)
        yaw0 = _yaw_from_quat(episode.start_rotation)
        start = (float(sx), float(episode.start_position[1]), float(sz))
        self._state = AgentState(
            episode_id=episode.episode_id,
            scene_id=episode.scene_id,
            position=start,
            rotation=_quat_from_yaw(yaw0),
            heading_steps=0,
            start_yaw_rad=yaw0,
            positions=(start,),
            actions=(),
            collided=(),
            done=False,
        )

    # ---- gymnasium API ------------------------------------------------------------------------

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[dict[str, Any], dict[str, Any]]:
        super().reset(seed=seed)
        options = options or {}
        if "episode_id" in options:
            eid = int(options["episode_id"])
            if eid not in self._by_id:
                raise ValueError(f"unknown episode_id {eid}")
            index = self._by_id[eid]
        elif seed is not None:
            index = int(self.np_random.integers(0, len(self.episodes)))
        else:
            index = self._cursor
        self._cursor = (index + 1) % len(self.episodes)
        self._begin(self.episodes[index])
        obs = self._observe()
        return obs, self._info()

    def step(self, action: Any) -> tuple[dict[str, Any], SupportsFloat, bool, bool, dict[str, Any]]:
        state = self._state
        if state is None:
            raise RuntimeError("call reset() before step()")
        if state.done:
            raise RuntimeError("the episode is over (STOP was called or steps ran out); call reset()")
        a = self._check_action(action)
        before = self._distance(state.position)
        position, heading, collided = state.position, state.heading_steps, False
        if a == FORWARD:
            dx, dz = forward_vector(state.start_yaw_rad + heading * self._turn_rad)
            step = self.config.forward_m
            moved = slide_move(self.grid, position[0], position[2], dx * step, dz * step)
            position = (moved.x, position[1], moved.z)
            collided = moved.collided
        elif a == TURN_LEFT:
            heading += 1
        elif a == TURN_RIGHT:
            heading -= 1
        actions = (*state.actions, a)
        terminated = a == STOP
        truncated = not terminated and len(actions) >= self.config.max_steps
        yaw = state.start_yaw_rad + heading * self._turn_rad
        self._state = state.model_copy(
            update={
                "position": position,
                "rotation": _quat_from_yaw(yaw),
                "heading_steps": heading,
                "positions": (*state.positions, position),
                "actions": actions,
                "collided": (*state.collided, collided),
                "done": terminated or truncated,
            }
        )
        after = self._distance(position)
        info = self._info()
        reward = (before - after) + SLACK_REWARD
        if terminated and info["success"] > 0.0:
            reward += SUCCESS_REWARD
        obs = self._observe()
        return obs, float(reward), terminated, truncated, info

    def _check_action(self, action: Any) -> int:
        try:
            a = int(action)
            ok = a == action and self.action_space.contains(np.int64(a))
        except (TypeError, ValueError):
            ok = False
        if not ok:
            names = ", ".join(f"{i} {n}" for i, n in sorted(ACTION_NAMES.items()))
            raise ValueError(f"action {action!r} is outside the action space Discrete(4) ({names})")
        return a

    def render(self) -> NDArray[np.uint8] | None:
        if self.render_mode != "rgb_array":
            return None
        if self._state is None:
            raise RuntimeError("call reset() first")
        obs = self._last_obs if self._last_obs is not None else self._observe()
        rgb: NDArray[np.uint8] = obs["rgb"]
        return rgb

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self._house = None

    # ---- state --------------------------------------------------------------------------------

    def get_agent_state(self) -> AgentState:
        if self._state is None:
            raise RuntimeError("call reset() first")
        return self._state

    def set_agent_state(self, state: AgentState) -> dict[str, Any]:
        """Restores ``state`` (its episode must be one of this env's); returns the observation there."""
        self.restore_agent_state(state)
        return self._observe()

    def restore_agent_state(self, state: AgentState) -> None:
        """As :meth:`set_agent_state` without rendering the observation (cheap; e.g. scan turns)."""
        if state.episode_id not in self._by_id:
            raise ValueError(f"unknown episode_id {state.episode_id}")
        episode = self.episodes[self._by_id[state.episode_id]]
        if episode.scene_id != state.scene_id:
            raise ValueError(
                f"episode {state.episode_id} is in {episode.scene_id}, the state says {state.scene_id}"
            )
        if self._episode is None or self._episode.episode_id != episode.episode_id:
            self._begin(episode)
        x, _, z = state.position
        if not self.grid.is_navigable(x, z):
            raise ValueError(f"agent state position ({x:.3f}, {z:.3f}) is not navigable in {state.scene_id}")
        self._state = state
        self._last_obs = None
        self._closest = (0, math.inf)
        self._cursor = (self._by_id[state.episode_id] + 1) % len(self.episodes)

    # ---- observations and metrics -------------------------------------------------------------

    def _observe(self) -> dict[str, Any]:
        state = self._state
        assert state is not None and self._renderer is not None
        c = self.config
        yaw = state.start_yaw_rad + state.heading_steps * self._turn_rad
        frame = self._renderer.render(state.position, yaw, depth=c.depth, semantic=c.semantic)
        text = self.episode.instruction.instruction_text
        text = "".join(ch if ch in INSTRUCTION_CHARSET else " " for ch in text)[: c.max_instruction_chars]
        obs: dict[str, Any] = {"rgb": frame.rgb, "instruction": text}
        if c.depth:
            assert frame.depth is not None
            obs["depth"] = np.minimum(frame.depth, Z_FAR_M)[:, :, None]
        if c.pose:
            obs["pose"] = np.array([*state.position, *state.rotation], dtype=np.float64)
        if c.semantic:
            obs["semantic"] = frame.semantic
        self._last_obs = obs
        return obs

    def _distance(self, position: Sequence[float]) -> float:
        grid = self.grid
        row, col = grid.world_to_cell(float(position[0]), float(position[2]))
        if not grid.inside(row, col):
            return math.inf
        return float(self.goal_field[row, col])

    def geodesic(self, a: Sequence[float], b: Sequence[float]) -> float:
        """Geodesic metres from ``a`` to ``b`` (the goal's field when ``b`` is the goal)."""
        goal = self.episode.goal_position
        if all(abs(float(u) - float(v)) < 1e-9 for u, v in zip(b, goal, strict=True)):
            return self._distance(a)
        return nav.geodesic_distance(self.grid, tuple(a), tuple(b))  # type: ignore[arg-type]

    def episode_metrics(self) -> EpisodeMetrics:
        """The metrics of the episode so far, as if it ended now (``success`` needs STOP)."""
        state = self.get_agent_state()
        return evaluate_episode(
            self.episode,
            np.array(state.positions),
            list(state.actions),
            self.geodesic,
            collisions=list(state.collided),
            success_distance_m=self.config.success_distance_m,
        )

    def _closest_distance(self, state: AgentState) -> float:
        """Closest geodesic distance to the goal over the trajectory (updated incrementally)."""
        seen, best = self._closest
        if seen > len(state.positions):
            seen, best = 0, math.inf
        for p in state.positions[seen:]:
            best = min(best, self._distance(p))
        self._closest = (len(state.positions), best)
        return best

    def _info(self) -> dict[str, Any]:
        state = self.get_agent_state()
        pts = np.array(state.positions)
        length = float(np.linalg.norm(np.diff(pts, axis=0), axis=1).sum()) if len(pts) > 1 else 0.0
        distances = [self._distance(p) for p in state.positions[-1:]]
        d_now = distances[-1]
        radius = self.config.success_distance_m
        stopped = bool(state.actions) and state.actions[-1] == STOP
        success = float(stopped and d_now < radius)
        shortest = self.episode.info.geodesic_distance
        denom = max(length, shortest)
        info: dict[str, Any] = {
            "episode_id": state.episode_id,
            "scene_id": state.scene_id,
            "distance_to_goal": d_now,
            "success": success,
            "spl": success * shortest / denom if denom > 0.0 else success,
            "oracle_success": float(self._closest_distance(state) < radius),
            "path_length": length,
            "collisions": int(sum(state.collided)),
            "steps": len(state.actions),
            "collided": bool(state.collided[-1]) if state.collided else False,
        }
        if state.done:
            info["metrics"] = self.episode_metrics()
        return info
