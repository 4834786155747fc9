"""The recovery subgraph (paper §Recovery Subgraph, Appendix recovery_details, Table recovery_policy):

recovery_level -> recovery_execute -> recovery_check -> commit_map

Levels are progressive: R1 viewpoint (a panorama at the current pose, loop-closed), R2 semantic
reset (invalidate the current target hypothesis and rebuild it), R3 redirection (a reachable
frontier as an intermediate target, keeping the instruction). At most R_max consecutive attempts
without progress in between, then unrecoverable.
On success the map, semantic memory and histories stay; the temporary waypoint, pending action and
stagnation are cleared and perception is forced to refresh.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from langgraph.runtime import Runtime

import rust_tools
from graph import tracing
from graph.context import RunContext
from graph.env import TURN_LEFT
from graph.nodes.common import (
    body_from_camera,
    commit,
    execute,
    floor_points,
    pose_xz_yaw,
    sim3_to_state,
)
from graph.nodes.decision import (
    PANORAMA_STAGES,
    FrameStep,
    fuse_frame,
    plan,
    process_frame,
    run_stages,
)
from graph.nodes.frames import FrameProducts
from graph.nodes.pipeline_state import export_geometry_state
from graph.state import AgentState, bounded
from graph.topology import node

LEVELS = ("R1_viewpoint", "R2_semantic", "R3_redirect")
#: what the R1 panorama changes: it acts, observes, maps and tracks constraints like navigation steps
PANORAMA_WRITES = (
    "env_state",
    "step",
    "action_history",
    "T_body_to_world",
    "pose_history",
    "frame_index",
    "geometry_state",
    "perception_cache",
    "constraint_states",
    "targets",
    "active_index",
    "region_states",
    "watch",
    "commitment",
    "waypoint",
    "waypoint_progress",
)


@node(
    "record_failure",
    reads={"recovery_control", "step", "T_body_to_world", "active_index", "failure_log"},
    writes={"failure_log"},
)
def record_failure(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Optional: logs why recovery started (events, step, pose, sub-instruction). Not in the
    default topology; insert it before ``recovery_level`` to study failures."""
    x, z, yaw = pose_xz_yaw(state["T_body_to_world"])
    entry = {
        "step": state["step"],
        "events": list((state.get("recovery_control") or {}).get("events", [])),
        "sub_instruction": state["active_index"],
        "x": x,
        "z": z,
        "yaw_rad": yaw,
    }
    return {"failure_log": bounded(state["failure_log"], entry)}


@node(
    "recovery_level",
    reads={"recovery_attempts", "recovery_level", "recovery_control", "recoveries"},
    writes={"recovery_level", "recovery_attempts", "outcome", "recovery_control", "recoveries"},
    emits={"unrecoverable"},
)
def recovery_level(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Chooses the next level; beyond R_max attempts the episode is unrecoverable.

    The attempts (and the level) count consecutive recoveries that did not lead to progress: the
    monitor resets both once the navigation after a successful recovery progressed
    (``graph.monitor.recovery_progress``), so R_max bounds the attempts of one stuck situation,
    not of the episode ("if repeated recovery attempts remain unsuccessful, the episode is
    eventually marked as unrecoverable", paper §Recovery Subgraph)."""
    ctx = runtime.context
    attempts = state["recovery_attempts"] + 1
    if attempts > ctx.config.mapping.r_max:
        return {"signal": "unrecoverable", "outcome": "unrecoverable", "recovery_attempts": attempts}
    level = min(state["recovery_level"], len(LEVELS) - 1)
    control = dict(state.get("recovery_control") or {})
    control["level"] = LEVELS[level]
    return {
        "recovery_level": level + 1,
        "recovery_attempts": attempts,
        "recovery_control": control,
        "recoveries": state.get("recoveries", 0) + 1,
    }


def _panorama(ctx: RunContext, state: AgentState) -> dict[str, Any]:
    """R1: turn a full circle observing every heading, then fuse geometry and semantic evidence.

    With our odometry the circle is loop-closed like the initial scan before its frames enter the
    map (:func:`_close_loop`): the chained turn registrations would otherwise leave the heading
    after the panorama, and the walls it maps, off by their accumulated error."""
    n = ctx.config.registration.init_headings
    st: dict[str, Any] = dict(state)
    T_before = ctx.perception.geometry.odometry.T_cam_to_world
    seen: list[FrameStep] = []
    for _ in range(n):
        if ctx.config.actions.budget_spent(st["step"]):
            break
        tracing.inner_step(st["step"] + 1)  # each turn of the panorama is a step span of its own
        obs = execute(ctx, TURN_LEFT)
        ctx.step.clear()
        ctx.step.obs = obs
        st["env_state"] = ctx.env.get_agent_state()
        st["step"] += 1
        st["action_history"] = bounded(st["action_history"], TURN_LEFT)
        done = process_frame(ctx, cast(AgentState, st), obs, PANORAMA_STAGES)
        st.update(done.update)
        seen.append(done)
    if ctx.perception.uses_odometry:
        st.update(_close_loop(ctx, st, [f.frame for f in seen], T_before))
    for f in seen:
        run_stages(ctx, cast(AgentState, st), f, (fuse_frame,))
    ctx.caches.next_obs = ctx.step.peek("obs")
    return st


def _close_loop(
    ctx: RunContext, st: dict[str, Any], frames: list[FrameProducts], T_before: rust_tools.Sim3
) -> dict[str, Any]:
    """Loop-closes a full panorama (``GeometryPipeline.close_panorama``): its frames are re-posed in
    place, the odometry moved by the correction of the last one, and the pose, the panorama's
    pose history entries and the resumable pipeline state updated. Nothing when the circle is
    incomplete (the budget ended it) or does not close."""
    pipe = ctx.perception.geometry
    poses = tracing.call(
        "perception.close_panorama",
        pipe.close_panorama,
        [f.frame for f in frames],
        [f.obs.rgb for f in frames],
        TURN_LEFT,
        T_before,
    )
    if poses is None:
        return {}
    h = ctx.config.camera.height_m
    pipe.apply_correction(frames[-1].T_cam_to_world, poses[-1])
    for f, T in zip(frames, poses, strict=True):
        repose_frame(ctx, f, T)
    history = list(st["pose_history"])
    k = min(len(frames), len(history))
    for i, f in enumerate(frames[len(frames) - k :]):
        x, z, yaw = pose_xz_yaw(sim3_to_state(body_from_camera(f.T_cam_to_world, h)))
        history[len(history) - k + i] = [x, z, yaw]
    pose = sim3_to_state(body_from_camera(pipe.odometry.T_cam_to_world, h))
    upd: dict[str, Any] = {"T_body_to_world": pose, "pose_history": history}
    upd["geometry_state"] = export_geometry_state(ctx, cast(AgentState, {**st, **upd}))
    return upd


def repose_frame(ctx: RunContext, f: FrameProducts, T: rust_tools.Sim3) -> None:
    """Re-expresses a frame's selected points, floor and pose with the camera pose ``T`` (in place)."""
    pts = (f.frame.points_cam * f.depth_rescale).reshape(-1, 3).astype(np.float64)
    world = T.apply(pts).reshape(f.points_world.shape).astype(np.float32)
    world[~f.select] = np.nan
    f.points_world = world
    f.T_cam_to_world = T
    f.floor_y = float(T.translation[1]) - ctx.config.camera.height_m
    f.floor = floor_points(world, f.select, f.floor_y, ctx.config.mapping.ground_tolerance_m)


def _semantic_reset(ctx: RunContext, state: AgentState) -> dict[str, Any]:
    """R2: drop the current target hypothesis (object support and estimates) and its values."""
    trackers = [dict(t) for t in state["constraint_states"]]
    if trackers:
        t = trackers[-1]
        t["objects"] = {
            k: {**v, "events": [], "estimates": [], "min_dist": None, "start_dist": None, "approached": False}
            for k, v in t["objects"].items()
        }
    tracing.call("rust_tools.GlobalMap.attenuate_semantics", ctx.world_map.attenuate_semantics, 0.0)
    targets = {k: v for k, v in state["targets"].items() if k != str(state["active_index"])}
    return {"constraint_states": trackers, "targets": targets}


def _frontier(ctx: RunContext, state: AgentState) -> list[float] | None:
    """R3: a reachable frontier of the safe region, preferring new viewpoints (far from the recent
    trajectory) and, among those, shorter geodesic detours."""
    m = ctx.config.mapping
    x, z, _ = pose_xz_yaw(state["T_body_to_world"])
    win = ctx.world_map.local_window((x, z), m.local_window_cells)
    agent = win.world_to_window(x, z)
    if agent is None:
        return None
    mask, seed = tracing.call(
        "rust_tools.safe_region",
        rust_tools.safe_region,
        win.navigable,
        win.occupied,
        agent,
        d_safe_m=m.d_safe_m,
        resolution_m=m.resolution_m,
        snap_radius_m=m.snap_radius_m,
    )
    if seed is None:
        return None
    front = tracing.call("rust_tools.frontiers", rust_tools.frontiers, mask, win.known)
    cells = np.argwhere(front)
    if len(cells) == 0:
        return None
    dist = tracing.call(
        "rust_tools.fmm_distance", rust_tools.fmm_distance, mask, _one_hot(mask.shape, seed), m.resolution_m
    )
    d = dist[cells[:, 0], cells[:, 1]]
    ok = np.isfinite(d) & (d > 1.0)
    if not ok.any():
        return None
    # prefer frontiers away from the recent trajectory (new viewpoints), then near ones
    recent = np.array([[p[0], p[1]] for p in state["pose_history"][-20:]])
    best, best_score = None, -math.inf
    for (r, c), dd in zip(cells[ok], d[ok], strict=True):
        wx, wz = win.window_to_world(int(r), int(c))
        novelty = float(np.min(np.hypot(recent[:, 0] - wx, recent[:, 1] - wz))) if len(recent) else 0.0
        score = novelty - 0.2 * float(dd)
        if score > best_score:
            best, best_score = [float(wx), float(wz)], score
    return best


def _one_hot(shape: tuple[int, ...], cell: tuple[int, int]) -> np.ndarray[Any, np.dtype[np.bool_]]:
    out = np.zeros(shape, dtype=bool)
    out[cell] = True
    return out


@node(
    "recovery_execute",
    reads={*PANORAMA_WRITES, "recovery_control", "vocabulary", "signal", "sub_instructions"},
    requires={"constraint_states"},
    writes={*PANORAMA_WRITES, "recovery_control", "waypoint"},
    gives={"obs", "frame"},
)
def recovery_execute(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Runs the chosen recovery level."""
    ctx = runtime.context
    control = dict(state.get("recovery_control") or {})
    level = control.get("level")
    if state["signal"] is not None:  # recovery_level ended the run (unrecoverable)
        return {}
    if level == "R1_viewpoint":
        st = _panorama(ctx, state)
        return {k: st[k] for k in PANORAMA_WRITES}
    if level == "R2_semantic":
        return {
            **_semantic_reset(ctx, state),
            "perception_cache": {**state["perception_cache"], "force": True},
        }
    frontier = _frontier(ctx, state)
    control["frontier"] = frontier
    return {"recovery_control": control, "waypoint": frontier}


@node(
    "recovery_check",
    reads={
        "recovery_control",
        "step",
        "signal",
        "perception_cache",
        "T_body_to_world",
        "waypoint",
        "waypoint_history",
        "active_index",
    },
    emits={"retry", "recovered", "budget"},
    writes={
        "stagnation",
        "waypoint",
        "pending_action",
        "short_term_goal",
        "perception_cache",
        "recovery_control",
        "waypoint_progress",
    },
)
def recovery_check(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Success when a valid reachable waypoint exists again; otherwise the next level."""
    ctx = runtime.context
    if state["signal"] is not None:
        return {}
    if ctx.config.actions.budget_spent(state["step"]):
        return {"signal": "budget"}
    control = dict(state.get("recovery_control") or {})
    frontier = control.get("frontier")
    out = plan(ctx, state, frontier)
    ok = out.selection.xz is not None and out.action is not None
    if control.get("level") == "R3_redirect":
        ok = ok and frontier is not None
    if not ok:
        return {"signal": "retry"}
    return {
        "signal": "recovered",
        "stagnation": 0,
        "waypoint": frontier,
        "pending_action": None,
        "short_term_goal": None,
        "waypoint_progress": [],
        "perception_cache": {**state["perception_cache"], "force": True},
        # where the count of consecutive attempts may end (graph.monitor.recovery_progress)
        "recovery_control": {
            "since": {"step": state["step"], "index": state["active_index"]},
            **({"frontier": frontier} if frontier is not None else {}),
        },
    }


@node("commit_map_recovery", reads=set(), writes={"map_manifest"})
def commit_map_recovery(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Stores the map after recovery."""
    return commit(runtime.context)
