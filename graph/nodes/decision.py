"""The stages of one decision step, shared by the navigation nodes, the initial scan and the
recovery panorama (graph/README.md §3): the frame's geometry with the pose and histories it
updates, what one perception event is asked, the evidence of a step and the constraint trackers'
advance with its map effect (:func:`fade_semantics`), and the plan on the map. The frame stages
(:data:`Stage`: geometry, perception, fusion, tracking) are written once here; the navigation
nodes run them one node each, the recovery panorama as :data:`PANORAMA_STAGES`, the initial scan
as its own sequence (:func:`run_stages`, :func:`process_frame`)."""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, cast

import rust_tools
from graph import following, tracing
from graph.constraints import (
    StepEvidence,
    detector_phrase,
    is_landmark,
    object_targets,
    qualifier_phrase,
    qualifier_targets,
    reset_objects,
    start_sub_instruction,
    sub_complete,
    target_position,
    update_regions,
    update_sub_instruction,
    waive_turns,
)
from graph.context import RunContext
from graph.env import Observation
from graph.instructions.schema import LocationConstraint, ObjectConstraint, SubInstruction
from graph.nodes.common import active_sub, body_from_camera, pose_xz_yaw, sim3_to_state
from graph.nodes.frames import FrameProducts, Perception, fuse, perceive_or_none, reconstruct
from graph.nodes.pipeline_state import export_geometry_state
from graph.state import AgentState, bounded


def geometry_update(
    ctx: RunContext, state: AgentState, obs: Observation
) -> tuple[FrameProducts, dict[str, Any]]:
    """Reconstructs the step's frame and returns it with the pose/histories update."""
    fp = reconstruct(ctx, state, obs, state["frame_index"])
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


def _evidence_base(state: AgentState) -> tuple[float, float, float]:
    return pose_xz_yaw(state["T_body_to_world"])


def _next_query(state: AgentState, i: int) -> dict[str, Any] | None:
    """The value query of the first sub-instruction after ``i`` that names a landmark."""
    for j in range(i + 1, len(state["vocabulary"])):
        sub = SubInstruction.model_validate(state["sub_instructions"][j])
        if any(is_landmark(c) for c in sub.constraints):
            return dict(state["vocabulary"][j])
    return None


def value_vocabulary(
    state: AgentState, sub: SubInstruction, tracker: dict[str, Any] | None
) -> dict[str, Any]:
    """The active sub-instruction's vocabulary, with the value query of the next one that names a
    landmark when this one names none ("walk to the right") or once only passages remain that are
    under way: traversals whose region was entered and objects to pass that were approached. A
    traversal is completed by leaving the region, a pass by moving on, and the way on that matters
    is the one towards what comes next."""
    i = state["active_index"]
    vocab: dict[str, Any] = state["vocabulary"][i]
    nxt = _next_query(state, i)
    if nxt is None:
        return vocab
    if not any(is_landmark(c) for c in sub.constraints):
        return {**vocab, "query": nxt["query"], "invert": nxt.get("invert", False)}
    if tracker is None:
        return vocab
    open_constraints = [
        c for c, ok in zip(sub.constraints, tracker["satisfied"], strict=False) if not ok and is_landmark(c)
    ]
    if not open_constraints:
        return vocab
    regions, objects = tracker["regions"], tracker["objects"]
    for c in open_constraints:
        if isinstance(c, LocationConstraint) and c.mode == "traverse":
            if not regions.get(c.region, {}).get("entered"):
                return vocab
        elif isinstance(c, ObjectConstraint) and c.relation in ("pass", "approach_then_move_away"):
            if not objects.get(c.phrase.text, {}).get("approached"):
                return vocab
        else:
            return vocab
    return {**vocab, "query": nxt["query"], "invert": nxt.get("invert", False)}


def _entities(sub: SubInstruction) -> tuple[list[str], list[str], list[str]]:
    """The object prompts, region names and qualifier region names perception is asked about."""
    objects: list[str] = []
    regions: list[str] = []
    qual_regions: list[str] = []
    for c in sub.constraints:
        if isinstance(c, ObjectConstraint):
            objects.append(detector_phrase(c))
        elif isinstance(c, LocationConstraint):
            regions.append(c.region)
        else:
            continue
        for q in c.qualifiers:
            if q.region:
                regions.append(q.head)
                qual_regions.append(q.head)
            else:
                objects.append(qualifier_phrase(q))
    return objects, regions, qual_regions


def perception_vocabulary(
    state: AgentState, sub: SubInstruction, tracker: dict[str, Any] | None
) -> dict[str, Any]:
    """What one perception event is asked: the value query of :func:`value_vocabulary`; the objects
    and regions of the active sub-instruction, of the ones watched ahead (graph.following) and of
    their qualifiers; and the regions whose share of each detected instance is measured
    (``in_region``: "the plant in the kitchen")."""
    vocab = dict(value_vocabulary(state, sub, tracker))
    subs = [sub] + [SubInstruction.model_validate(state["sub_instructions"][int(j)]) for j in state["watch"]]
    objects: list[str] = []
    regions: list[str] = []
    qual: list[str] = []
    for s_ in subs:
        o, r, q = _entities(s_)
        objects += o
        regions += r
        qual += q
    all_subs = _subs(state)
    dest = following.destination_index(all_subs)
    room = None if dest is None else following.route_room(all_subs, dest)
    if room is not None and (state["active_index"] == dest or str(dest) in state["watch"]):
        qual.append(room)  # which instance of the destination object lies in the route's room
    vocab["objects"] = list(dict.fromkeys(objects))
    vocab["regions"] = list(dict.fromkeys(regions))
    vocab["qualifier_regions"] = list(dict.fromkeys(qual))
    return vocab


def _subs(state: AgentState) -> list[SubInstruction]:
    return [SubInstruction.model_validate(raw) for raw in state["sub_instructions"]]


def step_evidence(ctx: RunContext, state: AgentState, p: Any, *, scanning: bool = False) -> StepEvidence:
    """The step's evidence for the trackers: the pose, this event's sightings and region answers (if
    perception ran), what earlier events localised, and the view cone a miss is judged in."""
    x, z, yaw = _evidence_base(state)
    known: dict[str, tuple[float, float]] = {}
    subs = state["sub_instructions"]
    trackers = [(state["active_index"], state["constraint_states"][-1])] if state["constraint_states"] else []
    trackers += [(int(j), t) for j, t in state["watch"].items()]
    for i, t in trackers:
        if not 0 <= i < len(subs):
            continue
        sub = SubInstruction.model_validate(subs[i])
        for k, tgt in object_targets(sub, t, ctx.config.perception):
            c = sub.constraints[k]
            assert isinstance(c, ObjectConstraint)
            known.setdefault(detector_phrase(c), tgt)
        for phrase, tgt in qualifier_targets(t, ctx.config.perception).items():
            known.setdefault(phrase, tgt)
    return StepEvidence(
        x,
        z,
        yaw,
        perceived=p is not None,
        objects={} if p is None else p.objects,
        regions={} if p is None else p.regions,
        known=known,
        view_half_angle_rad=math.radians(ctx.config.camera.hfov_deg) / 2.0,
        view_range_m=ctx.config.perception.value_max_range_m,
        scanning=scanning,
        query_evidence=0.0 if p is None else float(p.query_evidence),
        region_seen={} if p is None or p.region_seen is None else dict(p.region_seen),
    )


def _activate(
    sub: SubInstruction, ev: StepEvidence, regions: dict[str, dict[str, Any]], watched: dict[str, Any] | None
) -> dict[str, Any]:
    """A fresh tracker for a sub-instruction becoming active; what was seen of its landmarks while
    it was watched (object support and estimates, region entries) carries over."""
    tracker = start_sub_instruction(sub, ev, regions)
    if watched is not None:
        tracker["objects"] = {k: dict(v) for k, v in watched["objects"].items()}
        for k, v in watched["regions"].items():
            if k in tracker["regions"]:
                tracker["regions"][k] = {
                    **tracker["regions"][k],
                    **{
                        key: bool(tracker["regions"][k].get(key)) or bool(v.get(key))
                        for key in ("entered", "exited", "left_after_entry", "with_seen")
                    },
                }
                if v.get("seen_xz") is not None:
                    tracker["regions"][k]["seen_xz"] = v["seen_xz"]
    return tracker


def _target_distance(
    sub: SubInstruction, tracker: dict[str, Any], ev: StepEvidence, ctx: RunContext
) -> float | None:
    targets = object_targets(sub, tracker, ctx.config.perception)
    open_ = [t for i, t in targets if not tracker["satisfied"][i]]
    if not open_:
        return None
    tx, tz = open_[0]
    return math.hypot(ev.x - tx, ev.z - tz)


def _ended(active: int, reached: int) -> dict[int, following.Outcome]:
    """The sub-instructions from ``active`` up to a later ``reached`` one: all overtaken but it."""
    out: dict[int, following.Outcome] = {k: "overtaken" for k in range(active, reached)}
    out[reached] = "done"
    return out


def advance_constraints(ctx: RunContext, state: AgentState, ev: StepEvidence) -> dict[str, Any]:
    """Folds evidence into the active tracker and the watched ones; ends the active sub-instruction
    when it is complete, overtaken by a later landmark or the destination, or stalled
    (graph.following); re-grounds it when it stalls for the first time. A state update only: the
    map's side of an ended sub-instruction is :func:`fade_semantics`."""
    sub = active_sub(state)
    if sub is None:
        return {}
    cfg, fcfg = ctx.config.perception, ctx.config.following
    turn_deg = ctx.config.actions.turn_deg
    subs = _subs(state)
    n, i, step = len(subs), state["active_index"], state["step"]
    trackers = [dict(t) for t in state["constraint_states"]]
    regions = {k: dict(v) for k, v in state["region_states"].items()}
    watch = {k: dict(v) for k, v in state["watch"].items()}
    tracker = trackers[-1]
    transitions = update_regions(regions, ev, cfg)
    dest = following.destination_index(subs)
    room = None if dest is None else following.route_room(subs, dest)
    done = update_sub_instruction(
        sub, tracker, regions, ev, cfg, turn_deg, transitions, room if i == dest else None
    )
    for key, t in watch.items():
        k = int(key)
        update_sub_instruction(
            subs[k], t, regions, ev, cfg, turn_deg, transitions, room if k == dest else None
        )
    update: dict[str, Any] = {"constraint_states": trackers, "region_states": regions, "watch": watch}
    if (
        not done
        and following.spinning(
            list(state["action_history"]),
            list(state["pose_history"]),
            fcfg,
            ctx.config.failure.min_translation_m,
        )
        and waive_turns(sub, tracker)
    ):
        tracker["turns_waived_step"] = step
        done = sub_complete(sub, tracker, cfg)
    if tracker.get("evidence_step") is None and (
        (ev.perceived and ev.query_evidence >= fcfg.evidence_min)
        or object_targets(sub, tracker, cfg)
        or any(r.get("seen_xz") is not None for r in tracker["regions"].values())
    ):
        tracker["evidence_step"] = step  # what the value query names has been in view
    following.note_progress(tracker, step, _target_distance(sub, tracker, ev, ctx), fcfg)
    tgt = target_position(sub, tracker)
    targets = dict(state["targets"])
    if tgt is not None:
        targets[str(i)] = [tgt[0], tgt[1]]
    nxt: int | None = None  # the sub-instruction that becomes active
    ended: dict[int, following.Outcome] = {}
    by_index = {i: tracker} | {int(k): t for k, t in watch.items()}
    for key, t in watch.items():
        if not following.left_behind(subs, i, int(key), by_index, regions):
            following.forget_entries(subs[int(key)], t)  # seen from a room the route leaves first: no entry
    if done:
        nxt, ended = i + 1, {i: "done"}
    elif (
        dest is not None
        and str(dest) in watch
        and following.arrival_met(subs[dest], watch[str(dest)], True)
        and following.verified(subs[dest], watch[str(dest)])
        and following.route_ok(subs, dest, by_index, regions)
        and following.left_behind(subs, i, dest, by_index, regions)
    ):
        nxt = dest + 1
        ended = _ended(i, dest)
    else:
        for j in sorted((int(k) for k in watch), reverse=True):
            if (
                j != dest
                and following.arrival_met(subs[j], watch[str(j)], False)
                and following.left_behind(subs, i, j, by_index, regions)
            ):
                nxt = j + 1
                ended = _ended(i, j)
                break
    if nxt is None:
        action = following.stall_action(tracker, step, i == dest, fcfg)
        if action == "skip":
            nxt, ended = i + 1, {i: "stalled"}
        elif action == "reground":
            reset_objects(tracker)
            tracker["regrounded"] = step
            tracker["progress_step"] = step
            tracker["evidence_step"] = None
            targets.pop(str(i), None)
            update["perception_cache"] = {**state["perception_cache"], "force": True}
            update["commitment"] = None
    update["targets"] = targets
    if nxt is None:
        return update
    # the ended sub-instructions, in order: the active one, then the watched ones it skipped
    following.end_tracker(tracker, ended[i], step)
    for k in range(i + 1, nxt):
        t = watch.get(str(k)) or _activate(subs[k], ev, regions, None)
        following.end_tracker(t, ended.get(k, "overtaken"), step)
        trackers.append(t)
        tk = target_position(subs[k], t)
        if tk is not None:
            targets[str(k)] = [tk[0], tk[1]]
    update["active_index"] = nxt
    update["waypoint"] = None
    update["waypoint_progress"] = []
    update["commitment"] = None
    update["perception_cache"] = {**state["perception_cache"], "force": True}
    new_watch: dict[str, dict[str, Any]] = {}
    if nxt < n:
        trackers.append(_activate(subs[nxt], ev, regions, watch.get(str(nxt))))
        for j in following.watched_indices(subs, nxt, dest, fcfg.lookahead):
            new_watch[str(j)] = watch.get(str(j)) or start_sub_instruction(subs[j], ev, regions)
    update["watch"] = new_watch
    return update


def fade_semantics(ctx: RunContext, update: dict[str, Any]) -> None:
    """The map effect of constraint tracking: when the update of :func:`advance_constraints` makes
    another sub-instruction active (it writes ``active_index``), the map's semantic value layers
    fade by ``mapping.semantic_attenuation``, so the ended target's values do not pull the agent
    towards it. Called after tracking by the ``track_constraints`` node and :data:`PANORAMA_STAGES`."""
    if "active_index" in update:
        tracing.call(
            "rust_tools.GlobalMap.attenuate_semantics",
            ctx.world_map.attenuate_semantics,
            ctx.config.mapping.semantic_attenuation,
        )


#: hysteresis margin that keeps a committed goal as the waypoint whatever the candidates score
KEEP_MARGIN = 1e9


def plan(
    ctx: RunContext, state: AgentState, goal_override: list[float] | None = None, keep: bool = False
) -> rust_tools.PlanOutcome:
    """Safe region, semantic SLIC, waypoint selection, FMM and the discrete action, straight on the
    map (``GlobalMap.plan``: no copy of the local window; its grids only when recording).
    ``goal_override`` is the previous waypoint the selection weighs; with ``keep`` it stays the
    waypoint while it is reachable and not reached (a committed goal: graph.explore)."""
    m = ctx.config.mapping
    x, z, yaw = _evidence_base(state)
    wp = goal_override or state.get("waypoint")
    previous = None if wp is None else ((wp[0], wp[1]), False)
    history = [((h[0], h[1]), (h[2], h[3])) for h in state["waypoint_history"]]
    params = m.plan_params()
    if keep:
        params = params.replace(hysteresis_margin=KEEP_MARGIN)

    def call(params: rust_tools.PlanParams) -> rust_tools.PlanOutcome:
        out: rust_tools.PlanOutcome = tracing.call(
            "rust_tools.GlobalMap.plan",
            ctx.world_map.plan,
            (x, z),
            yaw,
            params,
            previous,
            history,
            with_grids=ctx.recorder is not None,
        )
        return out

    out = call(params)
    tight = min(m.d_safe_m, ctx.config.actions.agent_radius_m)
    if out.selection.xz is None and out.region_area < m.a_min_cells and tight < m.d_safe_m:
        # squeezed between obstacles (a start pose against a wall): the d_safe margin leaves the
        # agent a pocket smaller than one SLIC component; plan once more with the agent's own
        # radius as the margin, which still keeps the agent clear of what is mapped
        out = call(params.replace(d_safe_m=tight))
    return out


def perception_record(state: AgentState, reason: str | None, digest: str | None) -> dict[str, Any]:
    """The ``perception_cache`` after a perception event at the state's pose: where and why it
    ran, and the value cache it stored (the next event reprojects it)."""
    x, z, yaw = _evidence_base(state)
    return {
        "active_index": state["active_index"],
        "x": x,
        "z": z,
        "yaw_rad": yaw,
        "acc_turn_rad": 0.0,
        "reason": reason,
        "step": state["step"],
        "value_blob": digest,
    }


def track(
    ctx: RunContext, state: AgentState, p: Perception | None, *, scanning: bool = False
) -> dict[str, Any]:
    """The tracking stage: the step's evidence folded into the constraint trackers."""
    return advance_constraints(ctx, state, step_evidence(ctx, state, p, scanning=scanning))


@dataclass
class FrameStep:
    """One frame through the decision step's stages (:func:`run_stages`): the observation, its
    products once a geometry stage ran, its perception event (None when none ran or the backend
    failed) and the state update the stages made."""

    obs: Observation
    frame_products: FrameProducts | None = None
    perception: Perception | None = None
    update: dict[str, Any] = field(default_factory=dict)

    @property
    def frame(self) -> FrameProducts:
        """The frame's products (a geometry stage ran before)."""
        if self.frame_products is None:
            raise RuntimeError("a frame stage ran before the frame's geometry stage")
        return self.frame_products


#: one stage of the decision step: (context, state with the earlier stages' update, the frame so
#: far); it fills the frame's products or perception and adds its state update to ``step.update``
Stage = Callable[[RunContext, AgentState, FrameStep], None]


def run_stages(ctx: RunContext, state: AgentState, step: FrameStep, stages: Sequence[Stage]) -> FrameStep:
    """Runs ``stages`` in order on one frame; each sees the state with the update of those before."""
    for stage in stages:
        stage(ctx, cast(AgentState, {**state, **step.update}), step)
    return step


def process_frame(ctx: RunContext, state: AgentState, obs: Observation, stages: Sequence[Stage]) -> FrameStep:
    """One observation through ``stages`` (graph/README.md §3): the recovery panorama's
    :data:`PANORAMA_STAGES` for each of its turns, the initial scan's :func:`reconstruct_frame` for
    each heading; the navigation nodes run the same stages one node each."""
    return run_stages(ctx, state, FrameStep(obs), stages)


def locate_frame(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
    """Geometry: the frame reconstructed and registered, with the pose and histories it updates."""
    step.frame_products, update = geometry_update(ctx, state, step.obs)
    step.update.update(update)


def reconstruct_frame(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
    """Geometry without the pose: the frame reconstructed at ``state["frame_index"]`` (the initial
    scan, whose frames are put in metres once the scale is known)."""
    step.frame_products = reconstruct(ctx, state, step.obs, state["frame_index"])


def perceive_event(reason: str) -> Stage:
    """Perception on every usable frame while a sub-instruction is active (a look-around, whose
    frames are one of many: a failing backend is no evidence); ``reason`` goes into the cache."""

    def stage(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
        sub = active_sub(state)
        if not step.frame.usable or sub is None:
            return
        tracker = state["constraint_states"][-1] if state["constraint_states"] else None
        p, digest = perceive_or_none(ctx, state, step.frame, perception_vocabulary(state, sub, tracker))
        step.perception = p
        if p is not None:
            step.update["perception_cache"] = perception_record(state, reason, digest)

    return stage


def perceive_with(vocab: dict[str, Any]) -> Stage:
    """Perception of the frame with a fixed vocabulary (the initial scan's first target)."""

    def stage(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
        step.perception, _ = perceive_or_none(ctx, state, step.frame, vocab)

    return stage


def fuse_frame(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
    """Map fusion of the frame, with the semantic values of its perception event if one ran."""
    p = step.perception
    fuse(ctx, step.frame, None if p is None else p.value.value, None if p is None else p.value.confidence)


def track_stage(*, scanning: bool) -> Stage:
    """Constraint tracking of the frame's evidence while a sub-instruction is active
    (``scanning``: a look-around, whose turns are not the instruction's)."""

    def stage(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
        if active_sub(state) is not None:
            step.update.update(track(ctx, state, step.perception, scanning=scanning))

    return stage


def fade_stage(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
    """:func:`fade_semantics` after the frame's tracking."""
    fade_semantics(ctx, step.update)


#: the recovery panorama's stages for each turn; map fusion is the panorama's, after it closed
#: the loop (:func:`fuse_frame`)
PANORAMA_STAGES: tuple[Stage, ...] = (
    locate_frame,
    perceive_event("recovery"),
    track_stage(scanning=True),
    fade_stage,
)
