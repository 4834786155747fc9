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
from graph.config import AgentConfig
from graph.constraints import ObjectSighting
from graph.context import RunContext
from graph.env import Observation
from graph.nodes.common import floor_points
from graph.perception.descriptor import reference_descriptor, visual_reference_map
from graph.perception.relevance import normalise_relevance
from graph.state import AgentState
from graph.value import ValueFrame, fuse_evidence, observation_confidence, temporal_update

F32 = NDArray[np.float32]
#: a stored value cache decoded: (value frame, depth, T_cam_to_world)
ValueCache = tuple[ValueFrame, F32, rust_tools.Sim3]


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
    # False when this frame's depth scale needed the floor check (scale-free depth with the
    # simulator pose, or a frame our registration rejected) and the floor was not found:
    # perceived, but kept out of the map
    scale_checked: bool = True
    #: the floor check's correction of the depth (``points_world`` are the camera's points
    #: times it, about the camera centre); 1 when unchecked
    depth_rescale: float = 1.0


def reconstruct(ctx: RunContext, state: AgentState, obs: Observation, frame_index: int) -> FrameProducts:
    """Geometry backend + scale + registration, then world points and the fusion masks."""
    frame = ctx.perception.geometry.process(obs, frame_index)
    return tracing.call("graph.world_points", _world_points, ctx, obs, frame)


def fusion_select(
    depth: NDArray[np.floating],
    valid: NDArray[np.bool_],
    confidence: NDArray[np.floating],
    tau_geo: float,
    jump_rel: float | None = None,
) -> NDArray[np.bool_]:
    """The pixels fused into the map: valid depth with confidence at least ``tau_geo``, the paper's
    low-confidence filter as an absolute bound. No per-frame quantile: far and floor points, whose
    confidence is lower, stay and weigh less (the map fuses with the confidence as weight). With
    ``jump_rel``, pixels on a depth discontinuity (:func:`depth_jumps`) are left out too."""
    d = np.asarray(depth)
    ok = valid & np.isfinite(d) & (d > 0)
    out: NDArray[np.bool_] = ok & (np.asarray(confidence) >= tau_geo)
    if jump_rel is not None and out.any():
        out &= ~depth_jumps(d, ok, jump_rel)
    return out


def depth_jumps(depth: NDArray[np.floating], valid: NDArray[np.bool_], jump_rel: float) -> NDArray[np.bool_]:
    """Pixels at a depth discontinuity, where a network's depth mixes foreground and background
    (flying pixels): the gradient of the inverse depth ``u = 1 / d`` exceeds its smallest value in
    the 7x7 neighbourhood by more than ``jump_rel * u``, and the depth lies strictly between the
    two sides, more than ``jump_rel`` (relative) above the 5x5 minimum and below the 5x5 maximum.
    On a plane ``u`` is affine in the pixel coordinates, its gradient constant: floors and walls
    at grazing angles are not jumps; at a sharp (exact) edge every pixel belongs to one side, so
    exact depth keeps its thin objects. Invalid neighbours (no depth, e.g. beyond the range) do not
    make a pixel a jump."""
    v = valid & np.isfinite(depth) & (depth > 0)
    u = np.where(v, 1.0 / np.maximum(np.nan_to_num(depth, nan=1.0), 1e-6), 0.0).astype(np.float32)
    gx = cv2.Sobel(u, cv2.CV_32F, 1, 0, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    gy = cv2.Sobel(u, cv2.CV_32F, 0, 1, ksize=3, borderType=cv2.BORDER_REPLICATE) / 8.0
    g = np.sqrt(gx * gx + gy * gy)
    g_min = cv2.erode(g, np.ones((7, 7), np.uint8), borderType=cv2.BORDER_REPLICATE)
    d = np.where(v, np.nan_to_num(depth, nan=0.0), 0.0).astype(np.float32)
    k5 = np.ones((5, 5), np.uint8)
    d_max = cv2.dilate(d, k5)
    d_min = cv2.erode(np.where(v, d, np.float32(1e30)).astype(np.float32), k5)
    between = (d > (1.0 + jump_rel) * d_min) & (d * (1.0 + jump_rel) < d_max)
    out: NDArray[np.bool_] = v & (g - g_min > jump_rel * u) & between
    return out


def _world_points(ctx: RunContext, obs: Observation, frame: Any) -> FrameProducts:
    cfg = ctx.config
    T = frame.T_cam_to_world
    conf = frame.confidence
    select = fusion_select(
        frame.depth, frame.valid, conf, cfg.registration.tau_geo, cfg.mapping.depth_jump_rel
    )
    pts = frame.points_cam.reshape(-1, 3).astype(np.float64)
    world = T.apply(pts).reshape(frame.points_cam.shape).astype(np.float32)
    world[~select] = np.nan
    checked, rescale = True, 1.0
    rescued = _dead_reckoned(ctx, frame)
    if frame.scale_valid and (_needs_floor_check(ctx) or rescued):
        k = tracing.call("graph.floor_rescale", floor_rescale, cfg, world, select, conf, T, frame.frame_index)
        checked = k is not None
        if k is not None and k != 1.0:
            rescale = k
            centre = np.asarray(T.translation, np.float32)
            world = (centre + np.float32(k) * (world - centre)).astype(np.float32)
    floor_y = float(T.translation[1]) - cfg.camera.height_m
    floor = floor_points(world, select, floor_y, cfg.mapping.ground_tolerance_m)
    usable = bool((frame.fusion_ok or rescued) and frame.scale_valid and select.any())
    return FrameProducts(obs, frame, T, world, select, floor, floor_y, usable, checked, rescale)


def _dead_reckoned(ctx: RunContext, frame: Any) -> bool:
    """A frame our registration rejected (``mapping.fuse_dead_reckoned``): its pose is the
    commanded motion's, and its depth is fused once its own floor has checked its scale."""
    return bool(
        ctx.config.mapping.fuse_dead_reckoned
        and ctx.perception.uses_odometry
        and not frame.fusion_ok
        and frame.registration is not None
        and frame.error is None
    )


def _needs_floor_check(ctx: RunContext) -> bool:
    """Scale-free depth made metric by our s0, with the simulator pose (hybrid): nothing follows
    the depth's scale after s0. With our odometry the registered Sim(3) does (eq.
    app_scale_constraint); metric depth (oracle) never had a scale to estimate (s0 stays None)."""
    return not ctx.perception.uses_odometry and ctx.perception.geometry.s0 is not None


#: range of the per-frame depth correction ``k`` that :func:`floor_rescale` accepts: a floor that
#: seems too far (k < 1) can only be a scale error; one that seems much too near is more likely
#: a table top (measured on val_seen: 1.25 left a drifting frame's whole floor in the obstacle
#: band, 2.0 did not)
MIN_FLOOR_RESCALE = 0.25
MAX_FLOOR_RESCALE = 2.0
#: corrections smaller than this are not applied (the metric world of true depth stays as it is)
FLOOR_RESCALE_DEAD_BAND = 0.02
#: ground candidates given to the plane fit (an even subsample of them)
FLOOR_FIT_POINTS = 3000


def floor_rescale(
    cfg: AgentConfig,
    world: NDArray[np.float32],
    select: NDArray[np.bool_],
    conf: NDArray[np.float32],
    T: rust_tools.Sim3,
    frame_index: int,
) -> float | None:
    """Per-frame depth correction ``k`` from the floor this frame sees (ours, not in the paper).

    The scale ``s0`` is fixed after the initial scan (eq. initial_scale), but a monocular depth
    network's scale wanders from frame to frame (AbsRel with s0 far above the median-aligned
    one, Table depth_metrics_decomp). The camera height is known, so the floor of each frame
    tells its own scale: a plane is fitted (``rust_tools.fit_ground_plane``, world up) to the
    confident points of the lower image rows, relative to the camera centre, and
    ``k = h_cam / drop`` with ``drop`` the median height of its inliers below the camera.
    Depth errors along the rays are multiplicative, so scaling the frame's world points about
    the camera centre by ``k`` puts its floor back at ``floor_y`` and its walls nearer their
    place. 1.0 (no change) within FLOOR_RESCALE_DEAD_BAND of 1; None (the scale is unchecked)
    when no plane is found, when points lie below it (it is not the floor) or when ``k`` is
    outside [MIN_FLOOR_RESCALE, MAX_FLOOR_RESCALE].

    ``world``: (H, W, 3) world points (y up) of the frame with camera pose ``T``; ``select`` the
    pixels to use, ``conf`` their confidence."""
    h, _ = select.shape
    cand = select.copy()
    cand[: int(cfg.backends.ground_rows_from * h)] = False
    idx = np.flatnonzero(cand.reshape(-1))
    if idx.size < cfg.registration.min_ground_inliers:
        return None
    if idx.size > FLOOR_FIT_POINTS:
        idx = idx[np.linspace(0, idx.size - 1, FLOOR_FIT_POINTS).astype(np.int64)]
    centre = np.asarray(T.translation, np.float64)
    q = world.reshape(-1, 3)[idx].astype(np.float64) - centre
    w = conf.reshape(-1)[idx].astype(np.float64)
    plane = rust_tools.fit_ground_plane(
        q,
        w,
        min_inliers=min(cfg.registration.min_ground_inliers, idx.size // 4),
        up=(0.0, 1.0, 0.0),
        max_normal_angle_deg=cfg.registration.ground_normal_max_deg,
        # looser than the scale fit's defaults: smoothed, warped depth bends the floor a little
        inlier_threshold_rel=0.03,
        max_residual_rel=0.02,
        seed=frame_index,
    )
    if not plane.ok:
        return None
    # the floor is level: its distance below the camera is the drop of the plane's points (the
    # fitted plane itself may tilt by a few degrees with the depth's structure errors)
    drop = -q[:, 1]
    inl = np.asarray(plane.inliers, dtype=bool)
    depth_below = float(np.median(drop[inl]))
    if not depth_below > 0.0:
        return None
    # the floor is the lowest surface: a table top would leave the floor's points below it
    if float(np.mean(drop > 1.1 * depth_below)) > 0.1:
        return None
    k = cfg.camera.height_m / depth_below
    if abs(k - 1.0) < FLOOR_RESCALE_DEAD_BAND:
        return 1.0  # within the floor's own unevenness: leave a right scale alone
    # a surface above the floor (a bed, a table) looks like a floor too near the camera: a
    # correction moving the points away (k > 1) is bounded lower than one pulling them in.
    # Below the bound such a surface filling the lower rows is still taken for the floor (the
    # drift of a monocular scale is common, furniture filling the view rarer)
    if not MIN_FLOOR_RESCALE <= k <= MAX_FLOOR_RESCALE:
        return None
    return k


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


def _camera_centre(fp: FrameProducts) -> tuple[float, float, float]:
    t = fp.T_cam_to_world.translation
    return float(t[0]), float(t[1]), float(t[2])


def fuse(ctx: RunContext, fp: FrameProducts, values: F32 | None, value_conf: F32 | None) -> dict[str, Any]:
    """Integrates the frame's selected points (semantic values on its floor points) and the blind
    zone disk into the global map: one Rust call, which does the selection too; the selected
    points cast free-space rays from the camera centre (phantom obstacles fade) and their obstacle
    evidence is spread along those rays by the depth's range error, the disk none. A frame whose
    depth scale could not be checked against the floor (``scale_checked``) is not fused: its
    walls and floor may be off by the drift of a monocular scale (tens of percent)."""
    if not fp.usable or not fp.scale_checked:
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
        ray_origin=_camera_centre(fp),
        range_sigma_rel=fp.frame.range_sigma_rel,
    )
    return {"fused": True, **stats.as_dict()}


# ---- semantic perception ------------------------------------------------------------------------

VALUE_CACHE_SCALE = 2  # the temporal value cache is kept at half resolution, float16


@dataclass
class Perception:
    """What one semantic perception event produced."""

    objects: dict[str, list[ObjectSighting]]
    regions: dict[str, float]
    value: ValueFrame
    relevance_score: float  # how strongly the current view matches the active query (orientation)
    #: raw range of the active query's image-text relevance before normalisation: whether what the
    #: query names is in view at all (graph.following: explore until it is)
    query_evidence: float = 0.0
    #: where each region asked about was seen on the floor, world (x, z) (graph.constraints)
    region_seen: dict[str, tuple[float, float]] | None = None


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
    cached = ctx.caches.value_prev
    if cached is not None and cached[0] == digest:
        return cached[1]
    if ctx.store is None:
        return None
    out = decode_value_cache(ctx.store.get_blob(digest))
    ctx.caches.value_prev = (digest, out)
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
    evidence = 0.0
    if query:
        rel = stack.relevance(obs, query, valid)
        b, q_b = rel.values, rel.reliability
        evidence = float(rel.raw_range)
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
    region_p = {r: float(stack.region_probability(obs, r)) for r in regions}
    seen = _region_sightings(ctx, stack, obs, fp, regions, query, None if not query else rel)
    # object sightings: robust world position of every detected instance of each phrase (best
    # first), with its share of each region a qualifier names ("the plant in the kitchen")
    shares = _region_shares(stack, obs, valid, list(vocab.get("qualifier_regions", [])), region_p)
    objects: dict[str, list[ObjectSighting]] = {p: [] for p in phrases}
    for inst in instances:
        m = inst.mask & valid
        if int(m.sum()) < 5:
            continue
        pts = fp.points_world[m]
        objects.setdefault(inst.phrase, []).append(
            ObjectSighting(
                float(inst.score),
                float(np.median(pts[:, 0])),
                float(np.median(pts[:, 2])),
                {r: share(inst.mask) for r, share in shares.items()},
            )
        )
    for found in objects.values():
        found.sort(key=lambda o: -o.score)
    score = float(max([o.score for found in objects.values() for o in found], default=0.0))
    score = max(score, float(b[valid].mean()) * q_b if valid.any() else 0.0)
    digest = tracing.call("graph.value_cache", _store_value, ctx, value, fp)
    return Perception(objects, region_p, value, score, evidence, seen), digest


#: floor pixels a region must show in a frame to count as seen there
MIN_REGION_PIXELS = 50


def _region_sightings(
    ctx: RunContext,
    stack: Any,
    obs: Observation,
    fp: FrameProducts,
    regions: list[str],
    query: str,
    query_rel: Any,
) -> dict[str, tuple[float, float]]:
    """Where each region was seen in this frame: the median world (x, z) of the floor pixels whose
    raw relevance to the region's name (normalised value times the raw range, the map's minimum
    taken as 0) reaches ``following.evidence_min`` (the region is in view, e.g. through a
    doorway), when enough such floor shows."""
    out: dict[str, tuple[float, float]] = {}
    need = ctx.config.following.evidence_min
    for r in regions:
        rel = query_rel if r == query and query_rel is not None else stack.relevance(obs, r, fp.select)
        if rel.reliability <= 0.0 or rel.raw_range < need:
            continue
        m = fp.floor & (rel.values * rel.raw_range >= need)
        if int(m.sum()) < MIN_REGION_PIXELS:
            continue
        pts = fp.points_world[m]
        out[r] = (float(np.median(pts[:, 0])), float(np.median(pts[:, 2])))
    return out


def _region_shares(
    stack: Any, obs: Observation, valid: NDArray[np.bool_], regions: list[str], region_p: dict[str, float]
) -> dict[str, Any]:
    """Per region name, a function of an instance mask: how much of the instance lies in the region,
    from the region's image-text relevance over the mask (in [0, 1]). A view without contrast
    (one region fills it, the relevance map has no reliability) gives every instance the view's
    region answer."""
    out: dict[str, Any] = {}
    for r in regions:
        rel = stack.relevance(obs, r, valid)
        if rel.reliability > 0.0:
            values = rel.values

            def share(mask: NDArray[np.bool_], values: NDArray[np.float32] = values) -> float:
                m = mask & valid
                return float(values[m].mean()) if m.any() else 0.0

            out[r] = share
        else:
            p = region_p.get(r)
            p = float(stack.region_probability(obs, r)) if p is None else p
            out[r] = lambda mask, p=p: p
    return out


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
    ctx.caches.value_prev = (digest, decode_value_cache(data))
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
    cam = ctx.caches.half_camera
    if cam is None:
        cam = rust_tools.PinholeCamera(ctx.config.camera.hfov_deg, w // s, h // s)
        ctx.caches.half_camera = cam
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
