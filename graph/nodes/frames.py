"""Per-frame work shared by the subgraphs: reconstruct + register one observation, perceive it
(detections, relevance, visual references, value fusion), and fuse it into the global map.

These are plain functions of (context, state, observation); the nodes call them, the initial scan
and the recovery panorama call them once per heading.
"""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any

import cv2
import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph import tracing
from graph.constraints import ObjectSighting
from graph.context import RunContext
from graph.env import Observation
from graph.nodes.common import floor_points
from graph.perception.descriptor import reference_descriptor, visual_reference_map
from graph.perception.relevance import normalise_relevance
from graph.state import AgentState
from graph.value import ValueFrame, fuse_evidence, observation_confidence, temporal_update

F32 = NDArray[np.float32]


@dataclass
class FrameProducts:
    """One reconstructed frame in the world: what map fusion and perception need."""

    obs: Observation
    frame: Any  # graph.perception.pipeline.FrameGeometry
    T_cam_to_world: rust_tools.Sim3
    points_world: NDArray[np.float32]  # (H, W, 3), NaN where not selected
    select: NDArray[np.bool_]  # valid, confident points used for fusion
    floor: NDArray[np.bool_]  # selected points on the floor band (M_nav)
    floor_y: float
    usable: bool  # registration ok and metric scale valid: fuse it


def reconstruct(ctx: RunContext, state: AgentState, obs: Observation, frame_index: int) -> FrameProducts:
    """Geometry backend + scale + registration, then world points and the fusion masks."""
    frame = ctx.perception.geometry.process(obs, frame_index)
    return tracing.call("graph.world_points", _world_points, ctx, obs, frame)


def _world_points(ctx: RunContext, obs: Observation, frame: Any) -> FrameProducts:
    cfg = ctx.config
    T = frame.T_cam_to_world
    conf = frame.confidence
    valid = frame.valid & np.isfinite(frame.depth) & (frame.depth > 0)
    select = valid & (conf >= cfg.registration.tau_geo)
    if select.any():
        cut = float(np.percentile(conf[select], cfg.registration.confidence_percentile))
        if cut > cfg.registration.tau_geo:
            select &= conf >= cut
    pts = frame.points_cam.reshape(-1, 3).astype(np.float64)
    world = T.apply(pts).reshape(frame.points_cam.shape).astype(np.float32)
    world[~select] = np.nan
    floor_y = float(T.translation[1]) - cfg.camera.height_m
    floor = floor_points(world, select, floor_y, cfg.mapping.ground_tolerance_m)
    usable = bool(frame.fusion_ok and frame.scale_valid and select.any())
    return FrameProducts(obs, frame, T, world, select, floor, floor_y, usable)


#: weight of the blind-zone floor prior relative to observed points (confidence 1)
BLIND_ZONE_CONFIDENCE = 0.1


def blind_zone_disk(ctx: RunContext, fp: FrameProducts) -> tuple[float, float, int, float]:
    """The floor disk under the camera that it cannot see: the agent stands there, so the floor is
    taken as traversable (observed obstacles still mask it, occupancy takes precedence). As
    ``GlobalMap.integrate_pixels``'s ``floor_disk``: one point per map cell centre within
    ``ceil(blind_zone_m / resolution_m)`` cells of the agent's cell."""
    res = ctx.config.mapping.resolution_m
    radius_cells = math.ceil(ctx.config.mapping.blind_zone_m / res)
    t = fp.T_cam_to_world.translation
    cx, cz = round(float(t[0]) / res) * res, round(float(t[2]) / res) * res
    return cx, cz, radius_cells, BLIND_ZONE_CONFIDENCE


def fuse(ctx: RunContext, fp: FrameProducts, values: F32 | None, value_conf: F32 | None) -> dict[str, Any]:
    """Integrates the frame's selected points (semantic values on its floor points) and the blind
    zone disk into the global map: one Rust call, which does the selection too."""
    if not fp.usable:
        return {"fused": False}
    with_values = values is not None and value_conf is not None
    stats = tracing.call(
        "rust_tools.GlobalMap.integrate_pixels",
        ctx.world_map.integrate_pixels,
        fp.points_world,
        fp.frame.confidence,
        fp.select,
        fp.floor_y,
        values=values if with_values else None,
        value_confidence=value_conf if with_values else None,
        floor=fp.floor if with_values else None,
        floor_disk=blind_zone_disk(ctx, fp),
    )
    return {"fused": True, **dict(stats)}


# ---- semantic perception ------------------------------------------------------------------------

VALUE_CACHE_SCALE = 2  # the temporal value cache is kept at half resolution, float16


@dataclass
class Perception:
    """What one semantic perception event produced."""

    objects: dict[str, ObjectSighting | None]
    regions: dict[str, float]
    value: ValueFrame
    relevance_score: float  # how strongly the current view matches the active query (orientation)


def _patch_pool(e: F32, patch_px: int) -> F32:
    """Local-region scoring: the max over each ``patch_px`` neighbourhood, smoothed, so floor
    pixels beside a relevant object carry its relevance (as BLIP-2 region scores do)."""
    k = max(3, patch_px | 1)
    pooled = cv2.dilate(e, np.ones((k, k), np.uint8))
    return cv2.GaussianBlur(pooled, (k, k), 0).astype(np.float32)


def _encode_value_cache(v: ValueFrame, depth: F32, T: rust_tools.Sim3) -> bytes:
    s = VALUE_CACHE_SCALE
    stack = np.stack([v.value[::s, ::s], v.confidence[::s, ::s], np.nan_to_num(depth[::s, ::s])]).astype(
        np.float16
    )
    buf = io.BytesIO()
    np.save(buf, stack, allow_pickle=False)
    np.save(buf, T.matrix(), allow_pickle=False)
    return buf.getvalue()


def decode_value_cache(data: bytes) -> tuple[ValueFrame, F32, rust_tools.Sim3]:
    """The half-resolution value cache: (value frame, depth, T_cam_to_world)."""
    buf = io.BytesIO(data)
    stack = np.load(buf, allow_pickle=False).astype(np.float32)
    T = rust_tools.Sim3.from_matrix(np.load(buf, allow_pickle=False), 1e-5)
    return ValueFrame(stack[0], stack[1]), stack[2], T


def _previous_value(ctx: RunContext, state: AgentState) -> tuple[ValueFrame, F32, rust_tools.Sim3] | None:
    digest = state["perception_cache"].get("value_blob")
    if not digest or state["perception_cache"].get("active_index") != state["active_index"]:
        return None
    cached = ctx.caches.get("value_prev")
    if cached is not None and cached[0] == digest:
        return cached[1]  # type: ignore[no-any-return]
    if ctx.store is None:
        return None
    out = decode_value_cache(ctx.store.get_blob(digest))
    ctx.caches["value_prev"] = (digest, out)
    return out


def perceive(
    ctx: RunContext, state: AgentState, fp: FrameProducts, vocab: dict[str, Any]
) -> tuple[Perception, str | None]:
    """Detection, relevance, visual references and value fusion for the active sub-instruction.

    Returns the perception and the blob hash of the new value cache (None without a store)."""
    cfg = ctx.config.perception
    stack = ctx.perception
    obs = fp.obs
    if stack.needs_segmentation and obs.instance_ids is None:
        obs = tracing.call("env.observe_semantic", ctx.env.observe, semantic=True)
    phrases: list[str] = list(vocab.get("objects", []))
    regions: list[str] = list(vocab.get("regions", []))
    query = str(vocab.get("query", ""))
    instances = stack.detect(obs, phrases) if phrases else []
    valid = fp.select
    # B: image-text relevance of the active query
    if query:
        rel = stack.relevance(obs, query, valid)
        b, q_b = rel.values, rel.reliability
        if vocab.get("invert") and q_b > 0.0:
            # the place to leave: its complement over valid pixels attracts (see relevance_query)
            b = np.where(valid, 1.0 - b, 0.0).astype(np.float32)
    else:
        b, q_b = np.zeros(valid.shape, np.float32), 0.0
    # A: dense similarity to the visual reference of the detected target (shared descriptor)
    a, q_a = np.zeros(valid.shape, np.float32), 0.0
    desc = getattr(fp.frame, "descriptors", None)
    if desc is None and stack.descriptor is not None and instances:
        desc = tracing.call(f"descriptor.{stack.descriptor.name}", stack.descriptor.describe, obs.rgb)
    if desc is not None and instances:
        ref = reference_descriptor(desc, instances[0].mask)
        if ref is not None:
            rm = normalise_relevance(visual_reference_map(desc, ref), valid, cfg.delta_x)
            a, q_a = rm.values, rm.reliability
    value = tracing.call("graph.value_fusion", _value, ctx, state, fp, a, q_a, b, q_b)
    # object sightings: robust world position of each detected phrase's best instance
    objects: dict[str, ObjectSighting | None] = {p: None for p in phrases}
    for inst in instances:
        if objects.get(inst.phrase) is not None:
            continue
        m = inst.mask & valid
        if int(m.sum()) < 5:
            continue
        pts = fp.points_world[m]
        objects[inst.phrase] = ObjectSighting(
            float(inst.score), float(np.median(pts[:, 0])), float(np.median(pts[:, 2]))
        )
    region_p = {r: float(stack.region_probability(obs, r)) for r in regions}
    score = float(max([s.score for s in objects.values() if s is not None], default=0.0))
    score = max(score, float(b[valid].mean()) * q_b if valid.any() else 0.0)
    digest = tracing.call("graph.value_cache", _store_value, ctx, value, fp)
    return Perception(objects, region_p, value, score), digest


def perceive_or_none(
    ctx: RunContext, state: AgentState, fp: FrameProducts, vocab: dict[str, Any]
) -> tuple[Perception | None, str | None]:
    """:func:`perceive`, with a failing backend turned into "no semantic evidence this frame" (the
    error is in the trace). Used where a frame is one of many (initial scan, recovery panorama)."""
    try:
        return perceive(ctx, state, fp, vocab)
    except Exception:
        return None, None


def _value(
    ctx: RunContext, state: AgentState, fp: FrameProducts, a: F32, q_a: float, b: F32, q_b: float
) -> ValueFrame:
    """Eq. semantic_evidence_fusion, observation confidence, then the temporal update."""
    cfg = ctx.config.perception
    e = _patch_pool(fuse_evidence(a, q_a, b, q_b, cfg.beta_a, cfg.beta_b), cfg.value_patch_px)
    q_cur = observation_confidence(
        fp.frame.depth,
        fp.select,
        fp.frame.confidence,
        max_range_m=cfg.value_max_range_m,
        pose_reliability=1.0 if fp.frame.fusion_ok else 0.0,
    )
    return _temporal(ctx, ValueFrame(e, q_cur), _previous_value(ctx, state), fp, fp.floor)


def _store_value(ctx: RunContext, value: ValueFrame, fp: FrameProducts) -> str | None:
    """Stores the value cache the next perception event reprojects (content-addressed)."""
    if ctx.store is None:
        return None
    data = _encode_value_cache(value, fp.frame.depth, fp.T_cam_to_world)
    digest = ctx.store.put_blob(data)
    ctx.caches["value_prev"] = (digest, decode_value_cache(data))
    return digest


def _temporal(
    ctx: RunContext,
    current: ValueFrame,
    prev: tuple[ValueFrame, F32, rust_tools.Sim3] | None,
    fp: FrameProducts,
    nav_mask: NDArray[np.bool_],
) -> ValueFrame:
    """Eq. image_value_temporal with the previous event's value reprojected into this view."""
    eta = ctx.config.perception.eta
    if prev is None:
        return temporal_update(current, None, None, nav_mask, eta)
    pv, pdepth, pT = prev
    s = VALUE_CACHE_SCALE
    h, w = current.value.shape
    cam = ctx.caches.get("half_camera")
    if cam is None:
        cam = rust_tools.PinholeCamera(ctx.config.camera.hfov_deg, w // s, h // s)
        ctx.caches["half_camera"] = cam
    T_rel = rust_tools.relative_camera_pose(pT, fp.T_cam_to_world)
    cur_depth = np.where(fp.frame.valid, fp.frame.depth, np.nan)[::s, ::s].astype(np.float32)
    src_depth = np.where(pdepth > 0, pdepth, np.nan).astype(np.float32)
    vals = np.stack([pv.value, pv.confidence], axis=-1).astype(np.float32)
    _, ok, carried = tracing.call(
        "rust_tools.reproject_depth", rust_tools.reproject_depth, cam, src_depth, cur_depth, T_rel, vals
    )
    if carried is None:
        return temporal_update(current, None, None, nav_mask, eta)

    def up(a: NDArray[Any]) -> NDArray[Any]:
        out: NDArray[Any] = cv2.resize(a, (w, h), interpolation=cv2.INTER_NEAREST)
        return out

    hist = ValueFrame(up(carried[..., 0]).astype(np.float32), up(carried[..., 1]).astype(np.float32))
    rep_valid = up(ok.astype(np.uint8)).astype(bool)
    return temporal_update(current, hist, rep_valid, nav_mask, eta)
