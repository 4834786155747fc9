"""Exact resume of the registration pipeline (mono profile): what it must remember, as state.

The pipeline exports and restores its own resumable state (``GeometryPipeline.resume_state`` /
``restore``); this module turns it into the JSON the graph state keeps. Monocular odometry
registers each frame against its reference frame (the last one that registered). That reference is
an image and dense geometry, which never enter the checkpoint; instead the state keeps the agent
state at which it was observed and its frame index, and a resume re-renders it (rendering and the
emulated depth are deterministic) and the pipeline rebuilds the record.
"""

from __future__ import annotations

from typing import Any

from graph.context import RunContext
from graph.nodes.common import sim3_from_state, sim3_to_state
from graph.perception.pipeline import PipelineResume
from graph.state import AgentState


def export_geometry_state(ctx: RunContext, state: AgentState) -> dict[str, Any]:
    """The pipeline's resumable state after the frame of this step was processed."""
    pipe = ctx.perception.geometry
    r = pipe.resume_state()
    prev = dict(state["geometry_state"])
    out: dict[str, Any] = {
        "s0": r.s0,
        "working_scale": r.working_scale,
        "scan_done": r.scan_done,
        "T_cam_to_world": sim3_to_state(r.T_cam_to_world),
        "T_ref_to_world": sim3_to_state(r.T_ref_to_world),
        "failures": r.failures,
        "log_scale_var": r.log_scale_var,
        "ref_log_scale_var": r.ref_log_scale_var,
        "ref_env_state": prev.get("ref_env_state"),
        "ref_frame_index": prev.get("ref_frame_index"),
    }
    ref = pipe.reference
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
    resume = PipelineResume(
        s0=g["s0"],
        working_scale=g["working_scale"],
        scan_done=bool(g["scan_done"]),
        T_cam_to_world=sim3_from_state(g["T_cam_to_world"]),
        T_ref_to_world=sim3_from_state(g["T_ref_to_world"]),
        failures=int(g["failures"]),
        log_scale_var=float(g["log_scale_var"]) if "log_scale_var" in g else None,
        ref_log_scale_var=float(g["ref_log_scale_var"]) if "log_scale_var" in g else None,
    )
    pipe.restore(resume, [(int(a), bool(c)) for a, c in g.get("pending_actions", [])])
    if g.get("ref_env_state") is None or pipe.geometry is None:
        return
    here = ctx.env.get_agent_state()
    ctx.env.set_agent_state(g["ref_env_state"])
    obs = ctx.env.observe()
    ctx.env.set_agent_state(here)
    ref = pipe.restore_reference(obs, int(g["ref_frame_index"]))
    if ref is not None:
        ctx.caches.odometry_ref = ref
