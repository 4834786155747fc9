"""Exact resume of the registration pipeline (mono profile): what it must remember, as state.

Monocular odometry registers each frame against its reference frame (the last one that
registered). That reference is an image and dense geometry, which never enter the checkpoint;
instead the state keeps the agent state at which it was observed and its frame index, and a resume
re-renders it (rendering and the emulated depth are deterministic) and rebuilds the record.
"""

from __future__ import annotations

from typing import Any

from graph.context import RunContext
from graph.nodes.common import sim3_from_state, sim3_to_state
from graph.perception.registration import FrameRecord
from graph.state import AgentState


def export_geometry_state(ctx: RunContext, state: AgentState) -> dict[str, Any]:
    """The pipeline's resumable state after the frame of this step was processed."""
    pipe = ctx.perception.geometry
    odo = pipe.odometry
    prev = dict(state["geometry_state"])
    ref = getattr(odo, "_ref", None)
    out: dict[str, Any] = {
        "s0": pipe.s0,
        "working_scale": getattr(pipe, "_working_scale", None),
        "scan_done": bool(pipe.scan_done),
        "T_cam_to_world": sim3_to_state(odo.T_cam_to_world),
        "T_ref_to_world": sim3_to_state(odo._T_ref_to_world),
        "failures": int(getattr(odo, "_failures", 0)),
        "log_scale_var": float(getattr(odo, "log_scale_var", 0.0)),
        "ref_log_scale_var": float(getattr(odo, "_ref_log_scale_var", 0.0)),
        "ref_env_state": prev.get("ref_env_state"),
        "ref_frame_index": prev.get("ref_frame_index"),
    }
    if ref is not None and ref is not ctx.caches.odometry_ref:
        # this frame became the reference: it was observed at the current agent state
        ctx.caches.odometry_ref = ref
        out["ref_env_state"] = state["env_state"] or ctx.env.get_agent_state()
        out["ref_frame_index"] = state["frame_index"]
    return out


def restore_geometry_state(ctx: RunContext, state: AgentState) -> None:
    """Puts the pipeline back where the checkpoint left it (called by the runner before resuming)."""
    g = state["geometry_state"]
    pipe = ctx.perception.geometry
    if not g:
        return
    pipe.s0 = g["s0"]
    pipe._working_scale = g["working_scale"]
    pipe.scan_done = bool(g["scan_done"])
    odo = pipe.odometry
    odo.T_cam_to_world = sim3_from_state(g["T_cam_to_world"])
    odo._T_ref_to_world = sim3_from_state(g["T_ref_to_world"])
    odo._failures = int(g["failures"])
    if "log_scale_var" in g:
        odo.log_scale_var = float(g["log_scale_var"])
        odo._ref_log_scale_var = float(g["ref_log_scale_var"])
    odo._ref = None
    pipe.pending_actions = [(int(a), bool(c)) for a, c in g.get("pending_actions", [])]
    if g.get("ref_env_state") is None or pipe.geometry is None:
        return
    here = ctx.env.get_agent_state()
    ctx.env.set_agent_state(g["ref_env_state"])
    obs = ctx.env.observe()
    ctx.env.set_agent_state(here)
    frame_index = int(g["ref_frame_index"])
    geo = pipe.geometry.reconstruct(obs, frame_index)
    if geo.metric:
        return
    desc = pipe.descriptor.describe(obs.rgb) if pipe.descriptor is not None else None
    odo._ref = FrameRecord(obs.rgb, geo, desc, float(g["working_scale"]))
    ctx.caches.odometry_ref = odo._ref
