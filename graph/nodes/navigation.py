"""The navigation subgraph: one decision step (graph/README.md §3, paper §Closed-Loop Navigation).

observe -> geometry -> perceive -> fuse_map -> track_constraints -> plan -> act -> monitor -> commit_map
"""

from __future__ import annotations

import math
from typing import Any

from langgraph.runtime import Runtime
from langgraph.types import RetryPolicy

from graph import tracing
from graph.constraints import (
    StepEvidence,
    ambiguous,
    pending_turn,
    start_sub_instruction,
    target_position,
    update_sub_instruction,
)
from graph.context import RunContext
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from graph.instructions.schema import LocationConstraint, SubInstruction
from graph.monitor import assess
from graph.nodes.common import (
    active_sub,
    body_from_camera,
    commit,
    execute,
    pending_commands,
    pose_xz_yaw,
    sim3_to_state,
)
from graph.nodes.frames import FrameProducts, fuse, perceive, reconstruct
from graph.nodes.pipeline_state import export_geometry_state
from graph.scheduling import perception_due, wrap_angle_rad
from graph.state import AgentState, bounded
from graph.topology import node

ACTIONS = {"FORWARD": FORWARD, "TURN_LEFT": TURN_LEFT, "TURN_RIGHT": TURN_RIGHT}


@node("observe", reads=set(), writes=set(), gives={"obs"})
def observe(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """The observation at the current agent state (the one the last action returned, or re-rendered)."""
    ctx = runtime.context
    obs = ctx.caches.pop("next_obs", None)
    ctx.step.obs = obs if obs is not None else tracing.call("env.observe", ctx.env.observe)
    return {}


def geometry_update(ctx: RunContext, state: AgentState) -> tuple[FrameProducts, dict[str, Any]]:
    """Reconstructs the step's frame and returns it with the pose/histories update."""
    fp = reconstruct(ctx, state, ctx.step.obs, state["frame_index"])
    ctx.step.frame = fp
    T_body = body_from_camera(fp.T_cam_to_world, ctx.config.camera.height_m)
    pose = sim3_to_state(T_body)
    x, z, yaw = pose_xz_yaw(pose)
    return fp, {
        "T_body_to_world": pose,
        "frame_index": state["frame_index"] + 1,
        "pose_history": bounded(state["pose_history"], [x, z, yaw]),
        "geometry_state": export_geometry_state(ctx, state),
    }


@node(
    "geometry",
    reads={"frame_index", "pose_history", "T_body_to_world", "geometry_state", "env_state"},
    writes={"T_body_to_world", "frame_index", "pose_history", "geometry_state"},
    takes={"obs"},
    gives={"frame"},
)
def geometry(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Reconstruction and registration of every frame (paper §Semantics-Enhanced Monocular 3D)."""
    _, update = geometry_update(runtime.context, state)
    return update


def _evidence_base(state: AgentState) -> tuple[float, float, float]:
    return pose_xz_yaw(state["T_body_to_world"])


#: attempts of a semantic perception call before the step goes on without it
BACKEND_ATTEMPTS = 2


def value_vocabulary(
    state: AgentState, sub: SubInstruction, tracker: dict[str, Any] | None
) -> dict[str, Any]:
    """The active sub-instruction's vocabulary, with the value query of the next one once only
    traversals remain and their regions have been entered: a traversal is completed by leaving
    the region, and the way out that matters is the one towards what comes next."""
    i = state["active_index"]
    vocab: dict[str, Any] = state["vocabulary"][i]
    if tracker is None or i + 1 >= len(state["vocabulary"]):
        return vocab
    open_constraints = [c for c, ok in zip(sub.constraints, tracker["satisfied"], strict=False) if not ok]
    if not open_constraints or not all(
        isinstance(c, LocationConstraint) and c.mode == "traverse" for c in open_constraints
    ):
        return vocab
    regions = tracker["regions"]
    if not all(regions.get(c.region, {}).get("entered") for c in open_constraints):  # type: ignore[union-attr]
        return vocab
    nxt = state["vocabulary"][i + 1]
    return {**vocab, "query": nxt["query"], "invert": nxt.get("invert", False)}


@node(
    "perceive",
    retry=RetryPolicy(
        max_attempts=BACKEND_ATTEMPTS, initial_interval=0.05, jitter=False, retry_on=lambda exc: True
    ),
    requires={"vocabulary"},
    reads={
        "perception_cache",
        "active_index",
        "constraint_states",
        "region_states",
        "sub_instructions",
        "pose_history",
        "T_body_to_world",
        "episode_id",
        "step",
    },
    writes={"perception_cache"},
    takes={"frame"},
    gives={"perception"},
)
def perceive_node(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Event-driven semantic perception and value estimation (Appendix perception_failure)."""
    ctx = runtime.context
    fp: FrameProducts = ctx.step.frame
    x, z, yaw = _evidence_base(state)
    cache = dict(state["perception_cache"])
    hist = state["pose_history"]
    turned = abs(wrap_angle_rad(hist[-1][2] - hist[-2][2])) if len(hist) >= 2 else 0.0
    acc = float(cache.get("acc_turn_rad", 0.0)) + turned
    sub = active_sub(state)
    tracker = state["constraint_states"][-1] if state["constraint_states"] else None
    is_amb = (
        sub is not None
        and tracker is not None
        and ambiguous(tracker, state["region_states"], ctx.config.perception)
    )
    decision = perception_due(
        {k: v for k, v in cache.items() if k in ("active_index", "x", "z", "yaw_rad")},
        active_index=state["active_index"],
        position_xz=(x, z),
        yaw_rad=yaw,
        accumulated_turn_rad=acc,
        force=bool(cache.get("force")),
        ambiguous=is_amb,
        cfg=ctx.config.perception,
    )
    if not decision.due or not fp.usable or sub is None:
        cache["acc_turn_rad"] = acc
        return {"perception_cache": cache}
    vocab = value_vocabulary(state, sub, tracker)
    try:
        result, digest = perceive(ctx, state, fp, vocab)
    except Exception as exc:
        # a failing semantic backend: retried by the node's RetryPolicy, then a clean failure
        # (this step goes on without semantic evidence; the cache stays due, so the next step tries again)
        attempts = ctx.caches.setdefault("perceive_attempts", {})
        key = (state["episode_id"], state["step"])
        attempts[key] = attempts.get(key, 0) + 1
        if attempts[key] < BACKEND_ATTEMPTS:
            raise
        cache["acc_turn_rad"] = acc
        cache["error"] = f"{type(exc).__name__}: {exc}"[:200]
        return {"perception_cache": cache}
    ctx.step.perception = result
    return {
        "perception_cache": {
            "active_index": state["active_index"],
            "x": x,
            "z": z,
            "yaw_rad": yaw,
            "acc_turn_rad": 0.0,
            "reason": decision.reason,
            "step": state["step"],
            "value_blob": digest,
            "events": int(cache.get("events", 0)) + 1,
        }
    }


@node("fuse_map", reads={"pose_history", "action_history"}, writes=set(), takes={"frame", "perception"})
def fuse_map(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Map fusion (paper §Global BEV map) with the motion-consistency correction."""
    ctx = runtime.context
    fp: FrameProducts = ctx.step.frame
    p = ctx.step.perception
    values = None if p is None else p.value.value
    conf = None if p is None else p.value.confidence
    fuse(ctx, fp, values, conf)
    hist, acts = state["pose_history"], state["action_history"]
    if acts and acts[-1] == FORWARD and len(hist) >= 2:
        a, b = hist[-2], hist[-1]
        moved = math.hypot(b[0] - a[0], b[1] - a[1])
        if moved < ctx.config.failure.min_forward_ratio * ctx.config.actions.forward_m:
            tracing.call(
                "rust_tools.GlobalMap.mark_blocked_motion",
                ctx.world_map.mark_blocked_motion,
                (a[0], a[1]),
                a[2],
                logodds=ctx.config.mapping.blocked_motion_logodds,
            )
    return {}


def advance_constraints(ctx: RunContext, state: AgentState, ev: StepEvidence) -> dict[str, Any]:
    """Folds evidence into the active tracker; advances the sub-instruction when it is complete."""
    sub = active_sub(state)
    if sub is None:
        return {}
    trackers = [dict(t) for t in state["constraint_states"]]
    regions = {k: dict(v) for k, v in state["region_states"].items()}
    tracker = trackers[-1]
    done = update_sub_instruction(
        sub, tracker, regions, ev, ctx.config.perception, ctx.config.actions.turn_deg
    )
    update: dict[str, Any] = {"constraint_states": trackers, "region_states": regions}
    tgt = target_position(sub, tracker)
    if tgt is not None:
        update["targets"] = {**state["targets"], str(state["active_index"]): [tgt[0], tgt[1]]}
    if done:
        nxt = state["active_index"] + 1
        update["active_index"] = nxt
        update["waypoint"] = None
        update["waypoint_progress"] = []
        update["perception_cache"] = {**state["perception_cache"], "force": True}
        tracing.call(
            "rust_tools.GlobalMap.attenuate_semantics",
            ctx.world_map.attenuate_semantics,
            ctx.config.mapping.semantic_attenuation,
        )
        if nxt < len(state["sub_instructions"]):
            nsub = active_sub({**state, "active_index": nxt})
            assert nsub is not None
            trackers.append(start_sub_instruction(nsub, ev, regions))
    return update


@node(
    "track_constraints",
    requires={"constraint_states"},
    reads={
        "sub_instructions",
        "active_index",
        "region_states",
        "targets",
        "T_body_to_world",
        "perception_cache",
    },
    takes={"perception"},
    writes={
        "constraint_states",
        "region_states",
        "targets",
        "active_index",
        "waypoint",
        "perception_cache",
        "waypoint_progress",
    },
)
def track_constraints(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Constraint evaluation and sub-instruction advance (eq. subinstruction_done)."""
    ctx = runtime.context
    x, z, yaw = _evidence_base(state)
    p = ctx.step.perception
    ev = StepEvidence(
        x,
        z,
        yaw,
        perceived=p is not None,
        objects={} if p is None else p.objects,
        regions={} if p is None else p.regions,
    )
    return advance_constraints(ctx, state, ev)


def final_target_reached(ctx: RunContext, state: AgentState) -> bool:
    """The last sub-instruction is complete and its target (if one was localised) is within range."""
    if state["active_index"] < len(state["sub_instructions"]):
        return False
    x, z, _ = _evidence_base(state)
    key = str(len(state["sub_instructions"]) - 1)
    tgt = state["targets"].get(key)
    if tgt is None:
        return True
    return math.hypot(x - tgt[0], z - tgt[1]) <= ctx.config.mapping.final_target_m


def plan(ctx: RunContext, state: AgentState, goal_override: list[float] | None = None) -> dict[str, Any]:
    """Safe region, semantic SLIC, waypoint selection, FMM and the discrete action, straight on the
    map (``GlobalMap.plan``: no copy of the local window; its grids only when recording)."""
    m = ctx.config.mapping
    x, z, yaw = _evidence_base(state)
    wp = goal_override or state.get("waypoint")
    previous = None if wp is None else ((wp[0], wp[1]), False)
    history = [((h[0], h[1]), (h[2], h[3])) for h in state["waypoint_history"]]

    def call(d_safe_m: float) -> dict[str, Any]:
        out: dict[str, Any] = tracing.call(
            "rust_tools.GlobalMap.plan",
            ctx.world_map.plan,
            (x, z),
            yaw,
            previous,
            history,
            **{**m.plan_settings(), "d_safe_m": d_safe_m},
            with_grids=ctx.recorder is not None,
        )
        return out

    out = call(m.d_safe_m)
    tight = min(m.d_safe_m, ctx.config.actions.agent_radius_m)
    if out["selection"]["xz"] is None and int(out["region_area"]) < m.a_min_cells and tight < m.d_safe_m:
        # squeezed between obstacles (a start pose against a wall): the d_safe margin leaves the
        # agent a pocket smaller than one SLIC component; plan once more with the agent's own
        # radius as the margin, which still keeps the agent clear of what is mapped
        out = call(tight)
    return out


def explicit_turn(ctx: RunContext, state: AgentState) -> int | None:
    """TURN_LEFT / TURN_RIGHT while the active sub-instruction's explicit turn is being executed."""
    sub = active_sub(state)
    if sub is None or not state["constraint_states"]:
        return None
    sign = pending_turn(sub, state["constraint_states"][-1], ctx.config.actions.turn_deg)
    return None if sign is None else (TURN_LEFT if sign > 0 else TURN_RIGHT)


@node(
    "plan",
    reads={
        "T_body_to_world",
        "waypoint",
        "waypoint_history",
        "waypoint_progress",
        "targets",
        "sub_instructions",
        "active_index",
        "constraint_states",
        "recovery_control",
        "step",
    },
    writes={"waypoint", "waypoint_history", "waypoint_progress", "pending_action", "short_term_goal"},
    takes={"frame"},
    emits={"stop"},
)
def plan_node(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Waypoint selection and local planning (paper §Waypoint Selection and Local Planning)."""
    ctx = runtime.context
    if final_target_reached(ctx, state):
        return {"pending_action": STOP, "signal": "stop"}
    control = state.get("recovery_control") or {}
    override = control.get("frontier")
    turn = explicit_turn(ctx, state) if override is None else None
    out = plan(ctx, state, override) if turn is None or ctx.recorder is not None else None
    if ctx.recorder is not None and out is not None:
        fp = ctx.step.frame
        if fp is not None:
            x0, z0, _ = _evidence_base(state)
            win = ctx.world_map.local_window((x0, z0), ctx.config.mapping.local_window_cells)
            ctx.recorder.log_step(state["step"], fp, out, win, ctx.config.camera.height_m)
    if turn is not None or out is None:
        # an explicit turn of the instruction takes precedence over the semantic waypoint (the
        # plan above only feeds a recording)
        return {"pending_action": turn}
    sel = out["selection"]
    wp = sel["xz"]
    x, z, _ = _evidence_base(state)
    update: dict[str, Any] = {"short_term_goal": None if out["goal_xz"] is None else list(out["goal_xz"])}
    if wp is None:
        # no reachable candidate yet (nothing mapped around): turn to look for free space
        update.update({"waypoint": None, "pending_action": TURN_LEFT})
        return update
    wp = [float(wp[0]), float(wp[1])]
    old = state.get("waypoint")
    changed = old is None or math.hypot(old[0] - wp[0], old[1] - wp[1]) > 1e-6
    progress = [] if changed else list(state["waypoint_progress"])
    # geodesic distance to the waypoint (not the length of the short descent path, which stays at
    # the planning horizon until the waypoint is near)
    d = out["waypoint_distance_m"]
    progress = bounded(progress, float(d) if d is not None else math.inf, ctx.config.failure.window_steps * 2)
    update["waypoint"] = wp
    update["waypoint_progress"] = progress
    if changed:
        update["waypoint_history"] = bounded(state["waypoint_history"], [x, z, wp[0], wp[1]])
    action = out["action"]
    update["pending_action"] = TURN_LEFT if action is None else ACTIONS[str(action)]
    return update


@node(
    "act",
    reads={"step", "action_history", "geometry_state"},
    fresh={"pending_action"},
    writes={"env_state", "step", "action_history", "last_outcome", "pending_action", "geometry_state"},
)
def act(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Executes the pending action and writes its outcome back (paper eq. graph_transition)."""
    ctx = runtime.context
    action = state.get("pending_action")
    if action is None or action == STOP:
        return {}
    obs = execute(ctx, int(action))
    ctx.caches["next_obs"] = obs
    return {
        # the commanded motion awaiting the next frame's registration survives a resume
        "geometry_state": {**state["geometry_state"], "pending_actions": pending_commands(ctx)},
        "env_state": ctx.env.get_agent_state(),
        "step": state["step"] + 1,
        "action_history": bounded(state["action_history"], int(action)),
        "last_outcome": {"action": int(action), "collided": bool(obs.collided)},
        "pending_action": None,
    }


@node(
    "monitor",
    reads={
        "pose_history",
        "action_history",
        "waypoint_progress",
        "stagnation",
        "step",
        "signal",
        "sub_instructions",
        "active_index",
        "constraint_states",
        "recovery_control",
        "T_body_to_world",
    },
    writes={"stagnation", "recovery_control"},
    emits={"failure", "budget"},
)
def monitor(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Windowed failure detection and the route: navigation, recovery or termination."""
    ctx = runtime.context
    if state["signal"] is not None:  # the planner already ended this step (STOP)
        return {}
    if ctx.config.actions.budget_spent(state["step"]):
        return {"signal": "budget"}
    sub = active_sub(state)
    tracker = state["constraint_states"][-1] if state["constraint_states"] else {}
    turning = sub is not None and any(c.kind == "turn" for c in sub.constraints)
    progress = any(tracker.get("satisfied", [])) if tracker else False
    rep = assess(
        poses=state["pose_history"],
        actions=state["action_history"],
        waypoint_distances_m=state["waypoint_progress"],
        stagnation=state["stagnation"],
        constraint_progress=progress,
        turning_allowed=turning,
        act=ctx.config.actions,
        mcfg=ctx.config.mapping,
        cfg=ctx.config.failure,
    )
    update: dict[str, Any] = {"stagnation": rep.stagnation}
    control = state.get("recovery_control") or {}
    frontier = control.get("frontier")
    if frontier is not None:
        x, z, _ = _evidence_base(state)
        if math.hypot(x - frontier[0], z - frontier[1]) <= ctx.config.mapping.d_wp_m * 2:
            # the redirection target is reached: resume semantic planning with fresh perception
            update["recovery_control"] = None
    if rep.failed:
        update["signal"] = "failure"
        update["recovery_control"] = {"events": rep.events}
    return update


@node("commit_map", reads=set(), writes={"map_manifest"})
def commit_map_node(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Stores changed map tiles content-addressed; the state keeps the manifest hash (graph/README.md §4)."""
    return commit(runtime.context)
