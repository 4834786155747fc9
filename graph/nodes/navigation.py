"""The navigation subgraph: one decision step (graph/README.md §3, paper §Closed-Loop Navigation).

observe -> geometry -> perceive -> fuse_map -> track_constraints -> plan -> act -> monitor -> commit_map
"""

from __future__ import annotations

import math
from typing import Any

from langgraph.runtime import Runtime
from langgraph.types import RetryPolicy

import rust_tools
from graph import explore, following, tracing
from graph.angles import wrap_angle_rad
from graph.constraints import (
    ambiguous,
    execution_order,
    hint_turns,
    is_landmark,
    object_targets,
    pending_turn,
    qualifier_phrase,
    qualifier_targets,
)
from graph.context import RunContext
from graph.env import ACTION_CODES, FORWARD, STOP, TURN_LEFT, TURN_RIGHT
from graph.instructions.schema import (
    LocationConstraint,
    MotionConstraint,
    ObjectConstraint,
    SubInstruction,
    TurnConstraint,
)
from graph.monitor import assess, recovery_progress
from graph.nodes.common import active_sub, commit, execute, pending_commands
from graph.nodes.decision import (
    _evidence_base,
    _subs,
    fade_semantics,
    locate_frame,
    perception_record,
    perception_vocabulary,
    plan,
    process_frame,
    track,
)
from graph.nodes.frames import FrameProducts, fuse, perceive
from graph.scheduling import perception_due
from graph.state import AgentState, bounded
from graph.topology import node


@node("observe", reads=set(), writes=set(), gives={"obs"})
def observe(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """The observation at the current agent state (the one the last action returned, or re-rendered)."""
    ctx = runtime.context
    obs = ctx.caches.next_obs
    ctx.caches.next_obs = None
    ctx.step.obs = obs if obs is not None else tracing.call("env.observe", ctx.env.observe)
    return {}


@node(
    "geometry",
    reads={"frame_index", "pose_history", "geometry_state", "env_state"},
    writes={"T_body_to_world", "frame_index", "pose_history", "geometry_state"},
    takes={"obs"},
    gives={"frame"},
)
def geometry(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Reconstruction and registration of every frame (paper §Semantics-Enhanced Monocular 3D)."""
    ctx = runtime.context
    return process_frame(ctx, state, ctx.step.obs, (locate_frame,)).update


#: attempts of a semantic perception call before the step goes on without it
BACKEND_ATTEMPTS = 2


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
        "watch",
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
    vocab = perception_vocabulary(state, sub, tracker)
    try:
        result, digest = perceive(ctx, state, fp, vocab)
    except Exception as exc:
        # a failing semantic backend: retried by the node's RetryPolicy, then a clean failure
        # (this step goes on without semantic evidence; the cache stays due, so the next step tries again)
        attempts = ctx.caches.perceive_attempts
        key = (state["episode_id"], state["step"])
        attempts[key] = attempts.get(key, 0) + 1
        if attempts[key] < BACKEND_ATTEMPTS:
            raise
        cache["acc_turn_rad"] = acc
        cache["error"] = f"{type(exc).__name__}: {exc}"[:200]
        return {"perception_cache": cache}
    ctx.step.perception = result
    record = perception_record(state, decision.reason, digest)
    return {"perception_cache": {**record, "events": int(cache.get("events", 0)) + 1}}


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
                near_m=ctx.config.mapping.blocked_motion_near_m,
                far_m=ctx.config.mapping.blocked_motion_far_m,
                half_width_m=ctx.config.mapping.blocked_motion_half_width_m,
                logodds=ctx.config.mapping.blocked_motion_logodds,
            )
    return {}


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
        "watch",
        "step",
        "action_history",
        "pose_history",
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
        "watch",
        "commitment",
    },
)
def track_constraints(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Constraint evaluation and sub-instruction advance (eq. subinstruction_done, graph.following);
    an advance fades the map's semantic values (its one map effect, ``decision.fade_semantics``)."""
    ctx = runtime.context
    update = track(ctx, state, ctx.step.perception)
    fade_semantics(ctx, update)
    return update


def final_decision(ctx: RunContext, state: AgentState) -> tuple[bool, list[float] | None]:
    """Once every sub-instruction has ended: ``(True, None)`` = STOP, ``(False, goal)`` = walk on to
    ``goal``, the free cell nearest the destination object (paper: final target refinement). The
    agent stops within ``stop_m`` of the object, where it can get no closer, or after
    ``approach_steps`` of approach; without a localised destination object (a region to enter,
    an instruction without landmarks) at once. Before the end: ``(False, None)``."""
    subs = state["sub_instructions"]
    if state["active_index"] < len(subs):
        return False, None
    dest = following.destination_index(_subs(state))
    tgt = None if dest is None else state["targets"].get(str(dest))
    if tgt is None:
        return True, None
    fcfg = ctx.config.following
    x, z, _ = _evidence_base(state)
    if math.hypot(x - tgt[0], z - tgt[1]) <= fcfg.stop_m:
        return True, None
    c = state.get("commitment") or {}
    if c.get("mode") == "final" and state["step"] - int(c.get("since", state["step"])) >= fcfg.approach_steps:
        return True, None
    region = explore.safe_region_at(ctx.world_map, x, z, ctx.config)
    goal = None if region is None else explore.nearest_reachable(region, (tgt[0], tgt[1]))
    if goal is None or math.hypot(x - goal[0], z - goal[1]) <= ctx.config.mapping.d_wp_m:
        return True, None
    return False, [goal[0], goal[1]]


def explicit_turn(ctx: RunContext, state: AgentState) -> int | None:
    """TURN_LEFT / TURN_RIGHT while the active sub-instruction's explicit turn is being executed."""
    sub = active_sub(state)
    if sub is None or not state["constraint_states"]:
        return None
    sign = pending_turn(sub, state["constraint_states"][-1], ctx.config.actions.turn_deg)
    return None if sign is None else (TURN_LEFT if sign > 0 else TURN_RIGHT)


_MOTION_OFFSET_RAD = {"forward": 0.0, "left": math.pi / 2, "right": -math.pi / 2}


def preferred_yaw(state: AgentState, sub: SubInstruction | None, tracker: dict[str, Any] | None) -> float:
    """The heading exploration prefers: the side an open relative-motion constraint or a turn into
    a landmark names ("go to the left", "turn left into the bedroom": the start heading turned 90
    deg left), else the current heading (after the instruction's turns, ahead is where it points)."""
    _, _, yaw = _evidence_base(state)
    if sub is None or tracker is None:
        return yaw
    waived = set(tracker.get("waived", []))
    for i, c in enumerate(sub.constraints):
        if isinstance(c, MotionConstraint) and not tracker["satisfied"][i] and i not in waived:
            return float(tracker["ref_yaw_rad"]) + _MOTION_OFFSET_RAD[c.direction]
    for i in hint_turns(sub):
        c = sub.constraints[i]
        if isinstance(c, TurnConstraint) and not tracker["turns_done"][i]:
            # "turn left into the bedroom": the bedroom is on the left of where the step began
            return float(tracker["ref_yaw_rad"]) + _MOTION_OFFSET_RAD[c.direction]
    return yaw


def _landmark_xz(
    sub: SubInstruction, tracker: dict[str, Any], k: int, cfg: Any
) -> tuple[float, float] | None:
    """Where constraint ``k``'s landmark was seen: a confirmed object target (or, while it was not,
    the object a "near" / "with" qualifier places it by: "the painting beside the plant"), or a
    region's floor."""
    c = sub.constraints[k]
    if isinstance(c, ObjectConstraint):
        own = next((t for i, t in object_targets(sub, tracker, cfg) if i == k), None)
        if own is not None:
            return own
        anchors = qualifier_targets(tracker, cfg)
        return next(
            (anchors[qualifier_phrase(q)] for q in c.qualifiers if qualifier_phrase(q) in anchors), None
        )
    if isinstance(c, LocationConstraint):
        # "the bedroom with the purple bed": where its bed was seen says which bedroom
        anchors = qualifier_targets(tracker, cfg)
        for q in c.qualifiers:
            if q.relation == "with" and qualifier_phrase(q) in anchors:
                return anchors[qualifier_phrase(q)]
        seen = tracker["regions"].get(c.region, {}).get("seen_xz")
        return None if seen is None else (float(seen[0]), float(seen[1]))
    return None


def _first_seen_landmark(
    sub: SubInstruction, tracker: dict[str, Any], cfg: Any
) -> tuple[float, float] | None:
    """Where the first landmark of ``sub`` the agent still has to reach was seen ("the kitchen",
    seen through its door; "the sofa"), in execution order; None if it was not."""
    for k in execution_order(sub):
        c = sub.constraints[k]
        if not is_landmark(c) or tracker["satisfied"][k]:
            continue
        if isinstance(c, ObjectConstraint) and (
            c.relation == "move_away"
            or (
                c.relation in ("pass", "approach_then_move_away")
                and tracker["objects"][c.phrase.text]["approached"]
            )
        ):
            continue  # left behind, or already reached on the way past it
        if isinstance(c, LocationConstraint) and (
            c.mode in ("exit", "visited")
            or (c.mode == "traverse" and tracker["regions"][c.region]["entered"])
        ):
            continue  # where the agent is, not where it goes
        return _landmark_xz(sub, tracker, k, cfg)
    return None


def target_goal(
    ctx: RunContext,
    state: AgentState,
    sub: SubInstruction,
    tracker: dict[str, Any],
    region: explore.SafeRegion,
) -> tuple[float, float] | None:
    """The free cell next to where the next landmark to reach was seen: the active
    sub-instruction's, or, when its own open landmarks only say where the agent is or what it
    leaves ("walk out of the living room", a hallway it walks through), the next watched
    sub-instruction's ("... across the kitchen": the kitchen seen through its door). Once the
    landmark was seen, walk to it (paper §Semantic Waypoint Selection, target refinement)."""
    cfg = ctx.config.perception
    xz = _first_seen_landmark(sub, tracker, cfg)
    if xz is None:
        watch = state["watch"]
        nxt = min((int(j) for j in watch), default=None)
        if nxt is not None and nxt == state["active_index"] + 1:
            nsub = SubInstruction.model_validate(state["sub_instructions"][nxt])
            xz = _first_seen_landmark(nsub, watch[str(nxt)], cfg)
    return None if xz is None else explore.nearest_reachable(region, xz)


def exploration_goal(
    ctx: RunContext,
    state: AgentState,
    region: explore.SafeRegion,
    sub: SubInstruction | None,
    tracker: dict[str, Any] | None,
) -> tuple[list[float] | None, dict[str, Any] | None]:
    """The frontier to explore and the commitment that keeps it (graph.explore): the committed
    one while it is in the safe region, farther than MIN_FRONTIER_M and younger than
    ``explore_commit_steps``, else a new choice."""
    x, z, _ = _evidence_base(state)
    step, i = state["step"], state["active_index"]
    c = state.get("commitment") or {}
    if (
        c.get("mode") == "explore"
        and c.get("sub") == i
        and step - int(c["since"]) < ctx.config.following.explore_commit_steps
    ):
        gx, gz = c["xz"]
        cell = region.window.world_to_window(gx, gz)
        if math.hypot(gx - x, gz - z) > explore.MIN_FRONTIER_M and cell is not None and region.mask[cell]:
            return [gx, gz], c
    goal = tracing.call(
        "explore.frontier_target",
        explore.frontier_target,
        region,
        (x, z),
        preferred_yaw(state, sub, tracker),
        ctx.config,
    )
    if goal is None:
        return None, None
    return [goal[0], goal[1]], {"mode": "explore", "xz": [goal[0], goal[1]], "since": step, "sub": i}


def uninformative(out: rust_tools.PlanOutcome, cfg: Any) -> bool:
    """The value map names no waypoint: every candidate's score is below ``explore_value_min``."""
    scores = [float(s) for _, s in out.candidates]
    return not scores or max(scores) < cfg.following.explore_value_min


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
        "commitment",
        "action_history",
        "pose_history",
        "watch",
    },
    writes={
        "waypoint",
        "waypoint_history",
        "waypoint_progress",
        "pending_action",
        "short_term_goal",
        "commitment",
    },
    takes={"frame"},
    emits={"stop"},
)
def plan_node(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Waypoint selection and local planning (paper §Waypoint Selection and Local Planning), with
    the follower's goals of graph.explore: walk up to a localised target, explore a frontier in the
    instruction's direction when the value map says nothing, walk up to the destination before STOP."""
    ctx = runtime.context
    stop, final_goal = final_decision(ctx, state)
    if stop:
        return {"pending_action": STOP, "signal": "stop"}
    control = state.get("recovery_control") or {}
    override = control.get("frontier")
    sub = active_sub(state)
    tracker = state["constraint_states"][-1] if state["constraint_states"] and sub is not None else None
    turn = explicit_turn(ctx, state) if override is None and final_goal is None else None
    x, z, _ = _evidence_base(state)
    step = state["step"]
    old_c = state.get("commitment") or {}
    goal = override or final_goal
    commitment: dict[str, Any] | None = None
    if final_goal is not None and override is None:
        since = int(old_c["since"]) if old_c.get("mode") == "final" else step
        commitment = {"mode": "final", "xz": final_goal, "since": since, "sub": state["active_index"]}
    region: explore.SafeRegion | None = None
    if goal is None and turn is None and sub is not None and tracker is not None:
        region = explore.safe_region_at(ctx.world_map, x, z, ctx.config)
        tgt = None if region is None else target_goal(ctx, state, sub, tracker, region)
        if tgt is not None:
            goal = [tgt[0], tgt[1]]
            commitment = {"mode": "approach", "xz": goal, "since": step, "sub": state["active_index"]}
    out = plan(ctx, state, goal, keep=goal is not None) if turn is None or ctx.recorder is not None else None
    # what the value query names never came into view in this sub-instruction: its values are
    # noise of the min-max normalisation, the geometry is a better guide (paper Fig. NAVI, task 1)
    unseen = tracker is not None and tracker.get("evidence_step") is None
    if (
        turn is None
        and out is not None
        and goal is None
        and sub is not None
        and (unseen or uninformative(out, ctx.config))
    ):
        region = region or explore.safe_region_at(ctx.world_map, x, z, ctx.config)
        if region is not None:
            goal, commitment = exploration_goal(ctx, state, region, sub, tracker)
            if goal is not None:
                out = plan(ctx, state, goal, keep=True)
    if ctx.recorder is not None and out is not None:
        fp = ctx.step.frame
        if fp is not None:
            win = ctx.world_map.local_window((x, z), ctx.config.mapping.local_window_cells)
            ctx.recorder.log_step(state["step"], fp, out, win, ctx.config.camera.height_m)
    if turn is not None or out is None:
        # an explicit turn of the instruction takes precedence over the semantic waypoint (the
        # plan above only feeds a recording)
        return {"pending_action": turn, "commitment": None}
    sel_xz = out.selection.xz
    update: dict[str, Any] = {
        "short_term_goal": None if out.goal_xz is None else list(out.goal_xz),
        "commitment": commitment,
    }
    if sel_xz is None:
        # no reachable candidate yet (nothing mapped around): turn to look for free space, or,
        # after a whole circle of that, try a step forward
        spin = following.spinning(
            list(state["action_history"]),
            list(state["pose_history"]),
            ctx.config.following,
            ctx.config.failure.min_translation_m,
        )
        update.update({"waypoint": None, "pending_action": FORWARD if spin else TURN_LEFT})
        return update
    wp = [sel_xz[0], sel_xz[1]]
    old = state.get("waypoint")
    changed = old is None or math.hypot(old[0] - wp[0], old[1] - wp[1]) > 1e-6
    progress = [] if changed else list(state["waypoint_progress"])
    # geodesic distance to the waypoint (not the length of the short descent path, which stays at
    # the planning horizon until the waypoint is near)
    d = out.waypoint_distance_m
    progress = bounded(progress, float(d) if d is not None else math.inf, ctx.config.failure.window_steps * 2)
    update["waypoint"] = wp
    update["waypoint_progress"] = progress
    if changed:
        update["waypoint_history"] = bounded(state["waypoint_history"], [x, z, wp[0], wp[1]])
    action = out.action
    update["pending_action"] = TURN_LEFT if action is None else ACTION_CODES[action]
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
    ctx.caches.next_obs = obs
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
        "recovery_attempts",
    },
    writes={"stagnation", "recovery_control", "recovery_attempts", "recovery_level"},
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
    control = dict(state.get("recovery_control") or {})
    frontier = control.get("frontier")
    if frontier is not None:
        x, z, _ = _evidence_base(state)
        if math.hypot(x - frontier[0], z - frontier[1]) <= ctx.config.mapping.d_wp_m * 2:
            # the redirection target is reached: resume semantic planning with fresh perception
            control.pop("frontier")
            update["recovery_control"] = control or None
    since = control.get("since")
    if (
        since is not None
        and state["recovery_attempts"] > 0
        and recovery_progress(
            state["pose_history"],
            state["action_history"],
            state["step"] - int(since["step"]),
            int(since["index"]),
            state["active_index"],
            ctx.config.actions,
            ctx.config.failure,
        )
    ):
        # the last recovery led to progress: the next failure starts a new count toward R_max
        control.pop("since")
        update.update(recovery_attempts=0, recovery_level=0, recovery_control=control or None)
    if rep.failed:
        update["signal"] = "failure"
        update["recovery_control"] = {"events": rep.events}
    return update


@node("commit_map", reads=set(), writes={"map_manifest"})
def commit_map_node(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Stores changed map tiles content-addressed; the state keeps the manifest hash (graph/README.md §4)."""
    return commit(runtime.context)
