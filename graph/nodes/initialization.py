"""The initialization subgraph (paper §Initialization Subgraph, Appendix slam_details):

parse_instruction -> align_entities -> initial_scan -> initial_orientation -> commit_map

The 12-heading scan (and the turns of the initial orientation) are outside the action budget and
the metrics: they turn the agent in place through ``env.act(..., scan=True)``. The scan's frames
go through the decision step's stages (graph/README.md §3, ``graph/nodes/decision.py``):
``reconstruct_frame`` per heading, then, once ``s0`` is known, its metric stage, ``fuse_frame`` and
``perceive_with``.
"""

from __future__ import annotations

import math
from typing import Any, cast

import numpy as np
from langgraph.runtime import Runtime

from graph import following, tracing
from graph.constraints import StepEvidence, detector_phrase, relevance_query, start_sub_instruction
from graph.context import RunContext
from graph.env import TURN_LEFT, TURN_RIGHT
from graph.instructions.schema import (
    InstructionError,
    LocationConstraint,
    ObjectConstraint,
    SubInstruction,
    TurnConstraint,
)
from graph.nodes.common import (
    active_sub,
    body_from_camera,
    camera_to_body,
    commit,
    floor_points,
    pose_xz_yaw,
    sim3_to_state,
)
from graph.nodes.decision import (
    FrameStep,
    Stage,
    fuse_frame,
    perceive_with,
    process_frame,
    reconstruct_frame,
    run_stages,
)
from graph.nodes.frames import FrameProducts, reconstruct
from graph.nodes.pipeline_state import export_geometry_state
from graph.perception.pipeline import GeometryPipeline
from graph.perception.registration import yaw_rotation_sim3
from graph.state import AgentState, bounded
from graph.topology import node

#: extra headings collected when fewer than three scale estimates are valid (Appendix slam_details)
MAX_EXTRA_HEADINGS = 12


@node(
    "parse_instruction",
    reads={"instruction"},
    writes={"sub_instructions", "destination", "outcome"},
    emits={"invalid"},
)
def parse_instruction(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Decomposes the instruction into sub-instructions with constraints (§Instruction Decomposition)."""
    ctx = runtime.context
    if ctx.parser is None:
        raise RuntimeError("parse_instruction needs an instruction parser in the run context")
    try:
        parsed = tracing.call("instructions.parse", ctx.parser.parse, state["instruction"])
    except InstructionError as exc:
        return {"signal": "invalid", "outcome": f"invalid_instruction: {exc}"}
    return {
        "sub_instructions": [s.model_dump(mode="json") for s in parsed.sub_instructions],
        "destination": None if parsed.destination is None else parsed.destination.text,
    }


@node("align_entities", requires={"sub_instructions"}, writes={"vocabulary"})
def align_entities(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Aligns each sub-instruction's entities with the detector / retrieval vocabulary."""

    vocab = []
    for raw in state["sub_instructions"]:
        sub = SubInstruction.model_validate(raw)
        prompts = {
            i: detector_phrase(c) for i, c in enumerate(sub.constraints) if isinstance(c, ObjectConstraint)
        }
        objects = list(prompts.values())
        regions = [c.region for c in sub.constraints if isinstance(c, LocationConstraint)]
        query, invert = relevance_query(sub, prompts)
        vocab.append(
            {"objects": objects, "regions": regions, "query": query, "invert": invert, "text": sub.text}
        )
    return {"vocabulary": vocab}


def _metric_scan_frame(ctx: RunContext, f: FrameProducts, s0: float, yaw_rad: float | None) -> None:
    """Re-expresses a scan frame taken before s0 was known in metres (in place).

    With the simulator pose (oracle, hybrid) only the depth is rescaled. With our odometry (mono)
    the camera is put at its scan position ``(0, h_cam, 0)`` (the scan turns the agent in place)
    with the loop-closed registered heading ``yaw_rad`` of :func:`_scan_headings`, level (the
    camera is mounted level and turns about the vertical)."""
    if f.frame.scale == s0 and f.frame.registration is None:
        return
    h = ctx.config.camera.height_m
    T = f.T_cam_to_world
    if f.frame.registration is not None and yaw_rad is not None:
        T = yaw_rotation_sim3(yaw_rad, [0.0, h, 0.0])
    k = s0 / float(f.frame.scale)
    pts = (f.frame.points_cam * k).reshape(-1, 3).astype(np.float64)
    world = T.apply(pts).reshape(f.points_world.shape).astype(np.float32)
    world[~f.select] = np.nan
    f.points_world = world
    f.T_cam_to_world = T
    f.floor_y = float(T.translation[1]) - h
    f.floor = floor_points(world, f.select, f.floor_y, ctx.config.mapping.ground_tolerance_m)
    f.usable = bool(f.select.any())


def _in_metres(s0: float, yaw_rad: float | None) -> Stage:
    """The scan's stage that puts a frame in metres once ``s0`` is known (:func:`_metric_scan_frame`)."""

    def stage(ctx: RunContext, state: AgentState, step: FrameStep) -> None:
        _metric_scan_frame(ctx, step.frame, s0, yaw_rad)

    return stage


def _scan_headings(ctx: RunContext, frames: list[FrameStep]) -> list[float] | None:
    """Registered, loop-closed headings of the n scan frames (GeometryPipeline.scan_headings);
    None without our odometry (simulator pose)."""
    if not ctx.perception.uses_odometry:
        return None
    pipe: GeometryPipeline = ctx.perception.geometry
    return tracing.call(
        "perception.scan_headings",
        pipe.scan_headings,
        [f.frame.frame for f in frames],
        [f.obs.rgb for f in frames],
        TURN_RIGHT,
    )


@node(
    "initial_scan",
    # perception_cache / active_index: the value cache of the scan's perception events
    reads={"frame_index", "seed", "vocabulary", "perception_cache", "active_index"},
    writes={"s0", "scale_estimates", "frame_index", "scan_steps", "env_state", "outcome"},
    emits={"failed"},
)
def initial_scan(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Metric-scale initialisation from ground planes over T_init headings, then map fusion of the scan."""
    ctx = runtime.context
    cfg = ctx.config
    h = cfg.camera.height_m
    pipe = ctx.perception.geometry
    pipe.reset(camera_to_body(h), episode_seed=state["seed"])
    n = cfg.registration.init_headings
    frames: list[FrameStep] = []
    fi = state["frame_index"]
    scale_valid = False
    for i in range(n + MAX_EXTRA_HEADINGS):
        if i:
            tracing.call("env.act", ctx.env.act, TURN_RIGHT, scan=True)
            pipe.command(TURN_RIGHT)  # the motion prior of registration
        at = cast(AgentState, {**state, "frame_index": fi})
        frames.append(process_frame(ctx, at, ctx.env.observe(), (reconstruct_frame,)))
        fi += 1
        if i + 1 >= n:
            if frames[0].frame.frame.scale_valid:  # a metric backend (oracle): nothing to estimate
                scale_valid = True
                break
            scale_valid = bool(tracing.call("perception.finish_scan", pipe.finish_scan))
            if scale_valid:
                break
    turns = len(frames) - 1
    update: dict[str, Any] = {"frame_index": fi, "scan_steps": turns}
    s0 = pipe.s0 if pipe.s0 is not None else (1.0 if frames[0].frame.frame.scale_valid else None)
    if not scale_valid or s0 is None:
        return {**update, "signal": "failed", "outcome": "scale_not_valid"}
    vocab = state["vocabulary"][0] if state["vocabulary"] else {}
    scores: list[float] = []
    headings = _scan_headings(ctx, frames[:n])
    ctx.caches.scan_headings_rad = headings
    for i, f in enumerate(frames[:n]):
        # in metres, into the map, then how much it shows of the first target (the fusion comes
        # first: the scan's map carries no semantic values)
        metric = _in_metres(float(s0), None if headings is None else headings[i])
        run_stages(ctx, state, f, (metric, fuse_frame, *((perceive_with(vocab),) if vocab else ())))
        if vocab:
            scores.append(0.0 if f.perception is None else f.perception.relevance_score)
    ctx.caches.scan_scores = scores
    # back to the start heading (n turns make a full circle)
    for _ in range((n - turns % n) % n):
        tracing.call("env.act", ctx.env.act, TURN_RIGHT, scan=True)
        update["scan_steps"] += 1
    return {
        **update,
        "s0": s0,
        "scale_estimates": [float(v) for v in pipe.scale_model.estimates if v is not None],
        "env_state": ctx.env.get_agent_state(),
    }


@node(
    "initial_orientation",
    reads={
        "sub_instructions",
        "active_index",
        "signal",
        "env_state",
        "frame_index",
        "scan_steps",
        "geometry_state",
    },
    writes={
        "env_state",
        "T_body_to_world",
        "pose_history",
        "constraint_states",
        "watch",
        "geometry_state",
        "frame_index",
        "perception_cache",
        "scan_steps",
    },
)
def initial_orientation(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Faces the heading with the strongest evidence for the first target, unless the first
    sub-instruction asks for an explicit turn (which then stays an unsatisfied constraint)."""
    ctx = runtime.context
    if state["signal"] is not None:  # the scan already ended this run
        return {}
    first = active_sub(state)
    scores: list[float] = list(ctx.caches.scan_scores)
    wants_turn = first is not None and any(isinstance(c, TurnConstraint) for c in first.constraints)
    k = 0
    if scores and not wants_turn and max(scores) > 0:
        k = int(np.argmax(scores))  # heading k of the scan: k turns to the right of the start
    n = len(scores) or 1
    turns = k if k <= n // 2 else -(n - k)
    for _ in range(abs(turns)):
        tracing.call("env.act", ctx.env.act, TURN_RIGHT if turns > 0 else TURN_LEFT, scan=True)
    # the first frame of navigation becomes the registration reference in metres
    pipe = ctx.perception.geometry
    yaw = -turns * math.radians(ctx.config.actions.turn_deg)
    headings = ctx.caches.scan_headings_rad
    if headings and k < len(headings):
        yaw = float(headings[k])  # the registered heading the scan map was fused with
    T0 = yaw_rotation_sim3(yaw, [0.0, ctx.config.camera.height_m, 0.0])
    if ctx.perception.uses_odometry:
        pipe.odometry.reset(T0)
    env_state = ctx.env.get_agent_state()
    st = {**state, "env_state": env_state}
    fp = reconstruct(ctx, st, ctx.env.observe(), state["frame_index"])  # type: ignore[arg-type]
    T_body = body_from_camera(fp.T_cam_to_world, ctx.config.camera.height_m)
    pose = sim3_to_state(T_body)
    x, z, yaw_b = pose_xz_yaw(pose)
    ev = StepEvidence(x, z, yaw_b, perceived=False)
    trackers = [start_sub_instruction(first, ev, {})] if first is not None else []
    subs = [SubInstruction.model_validate(raw) for raw in state["sub_instructions"]]
    dest = following.destination_index(subs)
    watch = {
        str(j): start_sub_instruction(subs[j], ev, {})
        for j in following.watched_indices(subs, 0, dest, ctx.config.following.lookahead)
    }
    geometry_state = export_geometry_state(ctx, {**st, "frame_index": state["frame_index"]})  # type: ignore[typeddict-item]
    return {
        "env_state": env_state,
        "T_body_to_world": pose,
        "pose_history": bounded([], [x, z, yaw_b]),
        "constraint_states": trackers,
        "watch": watch,
        "geometry_state": geometry_state,
        "frame_index": state["frame_index"] + 1,
        "perception_cache": {"force": True},
        "scan_steps": state["scan_steps"] + abs(turns),
    }


@node("commit_map_init", reads=set(), writes={"map_manifest"})
def commit_map_init(state: AgentState, runtime: Runtime[RunContext]) -> dict[str, Any]:
    """Stores the map built by the initial scan."""
    return commit(runtime.context)
