"""Helpers shared by the nodes: poses in state form, the step's observation, map commits."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph import tracing
from graph.context import RunContext
from graph.env import Observation
from graph.instructions.schema import SubInstruction
from graph.mapstore import commit_map
from graph.state import AgentState


def sim3_to_state(T: rust_tools.Sim3) -> list[float]:
    """``[s, qx, qy, qz, qw, tx, ty, tz]``."""
    s, q, t = T.to_params()
    return [float(s), *map(float, q), *map(float, t)]


def sim3_from_state(v: list[float]) -> rust_tools.Sim3:
    return rust_tools.Sim3(float(v[0]), [float(x) for x in v[1:5]], [float(x) for x in v[5:8]])


def camera_to_body(height_m: float) -> rust_tools.Sim3:
    """``T_cam_to_body``: the camera ``height_m`` above the body origin (the agent's feet), level."""
    return rust_tools.Sim3(1.0, [0.0, 0.0, 0.0, 1.0], [0.0, height_m, 0.0])


def body_from_camera(T_cam_to_world: rust_tools.Sim3, height_m: float) -> rust_tools.Sim3:
    """``T_body_to_world = T_cam_to_world ∘ T_cam_to_body^-1`` (eq. camera_pose_app inverted)."""
    return T_cam_to_world @ camera_to_body(height_m).inverse()


def yaw_of(T: rust_tools.Sim3) -> float:
    """Heading about +y of a camera/body rotation; 0 looks along -z (Habitat)."""
    fwd = T.rotation @ np.array([0.0, 0.0, -1.0])
    return math.atan2(-float(fwd[0]), -float(fwd[2]))


def pose_xz_yaw(state_pose: list[float]) -> tuple[float, float, float]:
    """``(x, z, yaw_rad)`` of the body pose kept in the state."""
    T = sim3_from_state(state_pose)
    t = T.translation
    return float(t[0]), float(t[2]), yaw_of(T)


def active_sub(state: AgentState) -> SubInstruction | None:
    subs = state["sub_instructions"]
    i = state["active_index"]
    return SubInstruction.model_validate(subs[i]) if 0 <= i < len(subs) else None


def commit(ctx: RunContext) -> dict[str, Any]:
    """The state update that records the map as it is now."""
    manifest = commit_map(ctx)
    return {} if manifest is None else {"map_manifest": manifest}


def floor_points(
    points_world: NDArray[np.float32], valid: NDArray[np.bool_], floor_y: float, tolerance_m: float
) -> NDArray[np.bool_]:
    """Pixels whose world point lies on the floor band (``|y - floor_y| <= tolerance_m``)."""
    y = points_world[..., 1]
    with np.errstate(invalid="ignore"):
        out: NDArray[np.bool_] = valid & (np.abs(y - floor_y) <= tolerance_m)
    return out


def execute(ctx: RunContext, action: int) -> Observation:
    """Executes one navigation action (inside the budget) and tells the geometry pipeline about it:
    the commanded motion is the prior of the next registration (the agent knows what it did; see
    ``GeometryPipeline.command``). Every non-scan ``env.act`` goes through here."""
    obs: Observation = tracing.call("env.act", ctx.env.act, int(action))
    ctx.perception.geometry.command(int(action), bool(obs.collided))
    return obs


def pending_commands(ctx: RunContext) -> list[list[int]]:
    """The actions noted since the last processed frame, as checkpointable ``[action, collided]``."""
    return [[int(a), int(c)] for a, c in ctx.perception.geometry.pending_actions]
