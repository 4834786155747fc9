"""Adapts the gymnasium house env (``LGVLN-House-v0``) to the graph's :class:`graph.env.NavEnvironment`.

The graph sees what its perception profile allows: RGB always; simulator depth when
``simulator_depth`` (the oracle uses it as is, the emulated monocular backends degrade it into a
scale-free prediction); the simulator camera pose only when ``simulator_pose`` (oracle, hybrid);
the instance segmentation only when ``simulator_semantics`` and a node asks for it (one extra
render). Initial-scan rotations (``act(..., scan=True)``) turn
the agent in place without recording an action, so they stay outside the 150-action budget and
the metrics, as in the paper.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

from evals.world.env import AgentState as WorldAgentState
from evals.world.env import HouseEnv, quat_from_yaw
from graph.env import TURN_LEFT, TURN_RIGHT, Observation


def camera_pose(
    position_xyz: tuple[float, float, float], yaw_rad: float, camera_height_m: float
) -> NDArray[np.float64]:
    """``T_cam_to_world`` (4x4) of a level camera ``camera_height_m`` above the agent's feet,
    rotated ``yaw_rad`` about +y (Habitat: the camera looks along -z at yaw 0)."""
    c, s = math.cos(yaw_rad), math.sin(yaw_rad)
    T = np.eye(4)
    T[:3, :3] = [[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]]
    T[:3, 3] = [position_xyz[0], position_xyz[1] + camera_height_m, position_xyz[2]]
    return T


class HouseNavEnv:
    """One episode of a :class:`HouseEnv`, driven by the graph."""

    def __init__(
        self,
        env: HouseEnv,
        episode_id: int,
        *,
        simulator_depth: bool,
        simulator_pose: bool,
        simulator_semantics: bool,
    ) -> None:
        self.env = env
        self.simulator_depth = simulator_depth
        self.simulator_pose = simulator_pose
        self.simulator_semantics = simulator_semantics
        env.reset(options={"episode_id": episode_id})
        self.episode = env.episode
        self._instances: dict[int, dict[str, Any]] | None = None

    @property
    def world_state(self) -> WorldAgentState:
        return self.env.get_agent_state()

    def _instance_table(self) -> dict[int, dict[str, Any]]:
        if self._instances is None:
            house = self.env.house
            table: dict[int, dict[str, Any]] = {}
            for inst in self.env.instances:
                room = (
                    house.rooms[inst.room].kind.replace("_", " ") if 0 <= inst.room < len(house.rooms) else ""
                )
                info: dict[str, Any] = {"category": inst.category.replace("_", " "), "room": room}
                if inst.object_id is not None:
                    obj = next((o for o in house.objects if o.id == inst.object_id), None)
                    if obj is not None:
                        info["attributes"] = [a for a in (obj.colour, obj.material) if a]
                table[inst.id - 1] = info
            self._instances = table
        return self._instances

    def observe(self, *, semantic: bool = False) -> Observation:
        st = self.world_state
        yaw = self.env.agent_yaw_rad
        want_sem = semantic and self.simulator_semantics
        frame = self.env.renderer.render(st.position, yaw, depth=self.simulator_depth, semantic=want_sem)
        obs = Observation(rgb=frame.rgb, collided=bool(st.collided[-1]) if st.collided else False)
        if self.simulator_depth:
            obs.depth_m = frame.depth
        if self.simulator_pose:
            obs.T_cam_to_world = camera_pose(st.position, yaw, self.env.config.camera_height_m)
        if want_sem and frame.semantic is not None:
            obs.instance_ids = (frame.semantic.astype(np.int32) - 1).astype(np.int32)
            obs.instances = self._instance_table()
        return obs

    def act(self, action: int, *, scan: bool = False) -> Observation:
        if scan:
            if action not in (TURN_LEFT, TURN_RIGHT):
                raise ValueError("scan actions are turns")
            st = self.world_state
            heading = st.heading_steps + (1 if action == TURN_LEFT else -1)
            yaw = st.start_yaw_rad + heading * math.radians(self.env.config.turn_deg)
            self.env.restore_agent_state(
                st.model_copy(update={"heading_steps": heading, "rotation": quat_from_yaw(yaw)})
            )
        elif not self.world_state.done:
            self.env.step(int(action))
        return self.observe()

    def get_agent_state(self) -> dict[str, Any]:
        return self.world_state.model_dump(mode="json")

    def set_agent_state(self, state: dict[str, Any]) -> None:
        self.env.restore_agent_state(WorldAgentState.model_validate(state))

    def metrics(self) -> dict[str, Any]:
        return self.env.episode_metrics().model_dump(mode="json")
