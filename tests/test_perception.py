"""Perception: tracing, descriptor, relevance, emulated depth, grounding, scale, mono pipeline, bad input."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

import rust_tools
from graph import tracing
from graph.config import AgentConfig
from graph.perception.camera import backproject
from graph.perception.descriptor import (
    EmbeddedDescriptor,
    descriptor_similarity,
    reference_descriptor,
    visual_reference_map,
)
from graph.perception.emulated_depth import EmulatedMonoDepth
from graph.perception.relevance import normalise_relevance
from graph.perception.scale import MetricScale
from graph.perception.types import GeometryResult

CFG = AgentConfig()
HFOV = CFG.camera.hfov_deg


# ---- tracing -------------------------------------------------------------------------------------


def test_tracing_records_scope_inputs_result_and_errors(tmp_path: Path) -> None:
    mem = tracing.MemoryRecorder()
    path = tmp_path / "trace.jsonl"
    with tracing.JsonlRecorder(path) as jl:
        tracer = tracing.Tracer([mem, jl])
        previous = tracing.set_tracer(tracer)
        try:
            with tracing.scope(episode="ep-7", step=3, subgraph="navigation"), tracing.scope(node="register"):
                out = tracing.call("np.add", np.add, np.zeros((2, 3), np.float32), 1.0)
                with pytest.raises(ZeroDivisionError):
                    tracing.call("div", lambda a, b: a / b, 1, 0)
            assert tracing.current_scope() == tracing.TraceScope()
        finally:
            tracing.set_tracer(previous)
    assert out.shape == (2, 3)
    ok, bad = mem.spans
    assert (ok.episode, ok.step, ok.subgraph, ok.node, ok.tool) == (
        "ep-7",
        3,
        "navigation",
        "register",
        "np.add",
    )
    assert ok.inputs == ("float32[2, 3]", "1.0") and ok.result == "float32[2, 3]" and ok.ok
    assert bad.error is not None and bad.error.startswith("ZeroDivisionError") and bad.result is None
    stats = mem.stats()
    assert stats["div"].errors == 1 and stats["np.add"].calls == 1 and stats["np.add"].mean_ms >= 0.0
    spans = tracing.read_jsonl(path)
    assert spans == [ok, bad]
    assert json.loads(path.read_text().splitlines()[0])["node"] == "register"


def test_tracing_disabled_and_decorator() -> None:
    mem = tracing.MemoryRecorder(capacity=2)
    previous = tracing.set_tracer(tracing.Tracer([mem], enabled=False))
    try:
        double = tracing.traced("double")(lambda x: 2 * x)
        assert double(4) == 8
        assert mem.spans == []
        tracing.get_tracer().enabled = True
        for i in range(3):
            double(i)
        assert [s.result for s in mem.spans] == ["2", "4"]  # bounded: the oldest span dropped
        assert mem.stats()["double"].calls == 3
    finally:
        tracing.set_tracer(previous)
    assert tracing.summarize(b"abc").startswith("bytes[3]#")
    assert tracing.summarize("x" * 200).endswith("...'")


# ---- descriptor and relevance --------------------------------------------------------------------


def _textured(seed: int, h: int = 96, w: int = 96) -> np.ndarray:
    import cv2

    rng = np.random.default_rng(seed)
    noise = rng.integers(0, 256, (h // 4, w // 4, 3)).astype(np.uint8)
    return cv2.resize(noise, (w, h), interpolation=cv2.INTER_CUBIC)


def test_descriptor_shapes_norms_and_sampling() -> None:
    img = _textured(0)
    d = EmbeddedDescriptor(stride=2, radius=4).describe(img)
    assert d.features.shape == (48, 48, rust_tools.DESCRIPTOR_DIM)
    np.testing.assert_allclose(np.linalg.norm(d.features, axis=2), 1.0, atol=1e-4)
    full = EmbeddedDescriptor(stride=1, radius=4).describe(img)
    uv = np.array([[9.0, 21.0], [41.0, 3.0]])  # (column, row) on the stride-2 grid (odd = cell centre)
    np.testing.assert_array_equal(d.at_pixels(uv), full.features[[21, 3], [9, 41]])


def test_descriptor_matches_the_same_surface_after_a_shift() -> None:
    img = _textured(1, 128, 128)
    shifted = np.roll(img, (6, -9), axis=(0, 1))
    desc = EmbeddedDescriptor(stride=1)
    a, b = desc.describe(img), desc.describe(shifted)
    rng = np.random.default_rng(2)
    uv = rng.uniform(30, 90, (200, 2))
    same = descriptor_similarity(a.at_pixels(uv), b.at_pixels(uv + np.array([-9.0, 6.0])))
    other = descriptor_similarity(a.at_pixels(uv), b.at_pixels(rng.uniform(30, 90, (200, 2))))
    assert np.median(same) > 0.99
    assert np.mean(same >= CFG.registration.tau_sem) > 0.95
    assert np.mean(other >= CFG.registration.tau_sem) < np.mean(same >= CFG.registration.tau_sem) - 0.3


def test_visual_reference_map_highlights_the_reference_object() -> None:
    img = np.full((64, 64, 3), 200, np.uint8)
    img[:, :, 2] = 120
    img[10:30, 10:30] = (180, 20, 20)  # a red box: the reference
    img[40:60, 36:56] = (185, 25, 25)  # another red box elsewhere
    mask = np.zeros((64, 64), bool)
    mask[12:28, 12:28] = True
    desc = EmbeddedDescriptor(stride=2).describe(img)
    ref = reference_descriptor(desc, mask)
    assert ref is not None
    a = visual_reference_map(desc, ref)
    assert a.shape == (64, 64)
    assert a[50, 46] > a[5, 50] + 0.3  # the other red box, not the background
    assert reference_descriptor(desc, np.zeros((64, 64), bool)) is None


def test_relevance_normalisation_and_range_check() -> None:
    raw = np.tile(np.linspace(0.2, 0.8, 10), (4, 1))
    r = normalise_relevance(raw, None, delta_x=0.05)
    assert r.reliability == 1.0 and r.values.min() == 0.0 and math.isclose(float(r.values.max()), 1.0)
    flat = normalise_relevance(np.full((4, 10), 0.9) + 0.01 * raw, None, delta_x=0.05)
    assert flat.reliability == 0.0 and not flat.values.any()
    valid = np.zeros((4, 10), bool)
    valid[:, :2] = True  # only a narrow band of values is valid
    assert normalise_relevance(raw, valid, delta_x=0.1).reliability == 0.0
    assert normalise_relevance(raw, np.zeros((4, 10), bool), 0.05).reliability == 0.0
    nan = raw.copy()
    nan[0, 0] = np.nan
    assert normalise_relevance(nan, None, 0.05).values[0, 0] == 0.0


# ---- emulated depth ------------------------------------------------------------------------------


def _room_depth(h: int = 96, w: int = 96) -> np.ndarray:
    """Metric depth of a level camera 1.25 m above a floor facing a wall at 4 m, with a box at 2 m."""
    f = 0.5 * w / math.tan(math.radians(HFOV) / 2)
    v = np.arange(h)[:, None] - (h - 1) / 2
    floor = np.where(v > 0, 1.25 * f / np.maximum(v, 1e-6), np.inf)
    depth = np.minimum(np.full((h, w), 4.0), floor)
    depth[30:60, 30:50] = np.minimum(depth[30:60, 30:50], 2.0)
    return np.broadcast_to(depth, (h, w)).astype(np.float32).copy()


def test_emulated_depth_is_seeded_scale_free_and_structurally_close() -> None:
    gt = _room_depth()
    rgb = _textured(3)
    model = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=11)
    d1, c1, v1 = model.predict(gt, rgb, 5)
    d2, c2, _ = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=11).predict(gt, rgb, 5)
    np.testing.assert_array_equal(d1, d2)
    np.testing.assert_array_equal(c1, c2)
    d3, _, _ = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=12).predict(gt, rgb, 5)
    assert not np.allclose(d1, d3)
    med = d1 * np.median(gt[v1]) / np.median(d1[v1])
    absrel = np.mean(np.abs(med[v1] - gt[v1]) / gt[v1])
    assert 0.005 < absrel < 0.12
    assert np.corrcoef(d1[v1], gt[v1])[0, 1] > 0.9
    # the unknown scale: the raw output is the truth times exp(x_t) / S_e
    ratio = np.median(d1[v1]) / np.median(gt[v1])
    assert math.isclose(ratio, model.frame_scale(5), rel_tol=0.1)


def test_emulated_confidence_low_at_edges_far_and_on_blank_frames() -> None:
    gt = _room_depth()
    model = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=1)
    d_hat, conf, valid = model.predict(gt, _textured(4), 0)
    # the mixed depths of the smoothed box edge (between 2 m and 4 m) vs the box's face
    assert conf[45, 29] < 0.3 * conf[45, 40] and conf[45, 30] < 0.3 * conf[45, 40]
    k = model.frame_scale(0)
    mixed = valid & (d_hat > 1.2 * 2.0 * k) & (d_hat < 0.8 * 4.0 * k)
    mixed[:, 36:44] = False  # the box's face and the floor's continuum of depths are not mixed
    mixed[:32] = mixed[58:] = False
    assert mixed.sum() > 20 and np.median(conf[mixed]) < 0.25 * np.median(conf[valid])
    # a floor seen at grazing angles is a plane: it keeps its confidence away from edges
    assert np.median(conf[75:90, 55:90]) > 0.5
    far = gt.copy()
    far[:, :30] = 30.0  # far relative to the frame's median depth
    _, conf_far, _ = model.predict(far, _textured(4), 0)
    assert conf_far[5:40, 5:25].mean() < 0.3 * conf_far[5:40, 60:90].mean()
    _, conf_black, _ = model.predict(gt, np.zeros((96, 96, 3), np.uint8), 0)
    assert not conf_black.any()
    bad = gt.copy()
    bad[:10] = np.nan
    bad[10:20] = 0.0
    d, c, v = model.predict(bad, _textured(4), 0)
    assert not v[:20].any() and not c[:20].any() and not d[:20].any() and np.isfinite(d).all()
    d, c, v = model.predict(np.full((8, 8), np.nan, np.float32), None, 0)
    assert not v.any() and not d.any()


def test_emulated_confidence_knows_only_the_prediction_and_the_image() -> None:
    """The confidence is a function of the predicted depth, the image and seeded noise: not of the
    simulator depth, and not of the prediction's unknown scale."""
    gt = _room_depth()
    rgb = _textured(4)
    model = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=2)
    d_hat, conf, valid = model.predict(gt, rgb, 3)
    np.testing.assert_array_equal(conf, model.confidence(d_hat, valid, rgb, 3))
    np.testing.assert_allclose(model.confidence(3.0 * d_hat, valid, rgb, 3), conf, atol=1e-4)
    assert conf.min() >= 0.0 and conf.max() <= 1.0 and not conf[~valid].any()
    # a learned head's miscalibration: different frames, different noise on the same prediction
    assert not np.allclose(model.confidence(d_hat, valid, rgb, 4), conf)


def test_ground_plane_scale_recovers_the_unknown_unit() -> None:
    gt = _room_depth(128, 128)
    rgb = _textured(5, 128, 128)
    model = EmulatedMonoDepth(CFG.backends.emulated_depth, episode_seed=3)
    scale = MetricScale(CFG)
    truth = []
    for t in range(4):
        d, c, v = model.predict(gt, rgb, t)
        scale.observe(GeometryResult(d, c, backproject(d, v, HFOV), v, metric=False), t)
        truth.append(1.0 / model.frame_scale(t))
        assert scale.estimates[-1] is not None, scale.reasons[-1]
        assert math.isclose(scale.estimates[-1], truth[-1], rel_tol=0.2)
        assert (scale.s0 is None) == (t < CFG.registration.min_valid_scale_frames - 1)
    s0 = scale.s0
    assert s0 is not None and math.isclose(s0, float(np.median(truth)), rel_tol=0.2)
    # a frame with no ground (a wall only) gives no estimate and a reason
    s, why = scale.frame_scale(GeometryResult(*_wall_geometry(128)), 9)
    assert s is None and why


def test_a_second_scan_circle_fixes_s0_from_fewer_floors() -> None:
    """Episodes 108 and 127 of val_unseen start in a kitchen: 2 of 24 scan frames show a floor,
    and s0 stayed None (the episode ended as `scale_not_valid`). After 2 T_init frames the median
    of what there is starts the episode; before, the paper's minimum holds."""
    scale = MetricScale(CFG)
    n = 2 * CFG.registration.init_headings
    assert CFG.registration.min_valid_scale_frames > 2
    for t in range(n):
        s: float | None
        if t in (0, 12):
            s, why = float(1.2 + 0.3 * (t == 12)), "ok"
        else:
            s, why = scale.frame_scale(GeometryResult(*_wall_geometry(64)), t)
        scale.estimates.append(s)
        scale.reasons.append(why)
        if t < n - 1:
            assert scale.s0 is None
    assert scale.s0 == pytest.approx(1.35)
    none = MetricScale(CFG)
    none.estimates.extend([None] * n)
    assert none.s0 is None  # no floor at all: still no scale


def _wall_geometry(n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, bool]:
    d = np.full((n, n), 2.0, np.float32)
    v = np.ones((n, n), bool)
    return d, np.ones((n, n), np.float32), backproject(d, v, HFOV), v, False


# ---- motion prior, loop closure, odometry units ------------------------------------------------

from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT  # noqa: E402
from graph.perception.registration import (  # noqa: E402
    MonoOdometry,
    close_yaw_loop,
    motion_prior,
    wrap_angle,
    yaw_rad,
    yaw_rotation_sim3,
)


def test_motion_prior_of_the_discrete_actions() -> None:
    left = motion_prior([(TURN_LEFT, False)], CFG).T_cur_to_prev
    forward_cam = left.rotation @ np.array([0.0, 0.0, -1.0])
    assert forward_cam[0] < -0.49 and abs(yaw_rad(left.rotation) - math.radians(CFG.actions.turn_deg)) < 1e-9
    right = motion_prior([(TURN_RIGHT, False)], CFG).T_cur_to_prev
    assert abs(yaw_rad(right.rotation) + math.radians(CFG.actions.turn_deg)) < 1e-9
    full = motion_prior([(TURN_LEFT, False)] * 12, CFG).T_cur_to_prev
    np.testing.assert_allclose(full.matrix(), np.eye(4), atol=1e-9)
    # a step then a turn ends 0.25 m ahead; a turn then a step ends 0.25 m ahead of the turned camera
    a = motion_prior([(FORWARD, False), (TURN_LEFT, False)], CFG).T_cur_to_prev.translation
    b = motion_prior([(TURN_LEFT, False), (FORWARD, False)], CFG).T_cur_to_prev.translation
    np.testing.assert_allclose(a, [0.0, 0.0, -CFG.actions.forward_m], atol=1e-12)
    assert b[0] < -0.1 and np.linalg.norm(b) == pytest.approx(CFG.actions.forward_m)
    bumped = motion_prior([(FORWARD, True)], CFG)
    assert bumped.translation_slack_m == pytest.approx(CFG.actions.forward_m / 2)
    still = motion_prior([], CFG).T_cur_to_prev
    assert (
        still.matrix() == pytest.approx(np.eye(4))
        and motion_prior([(STOP, False)], CFG).translation_slack_m == 0
    )
    with pytest.raises(ValueError, match="unknown action"):
        motion_prior([(7, False)], CFG)


@settings(max_examples=60, deadline=None)
@given(
    n=st.integers(3, 16),
    bias_deg=st.floats(-3.0, 3.0),
    sign=st.sampled_from([-1.0, 1.0]),
    jitter=st.lists(st.floats(-5.0, 5.0), min_size=16, max_size=16),
)
def test_close_yaw_loop_removes_a_constant_bias(
    n: int, bias_deg: float, sign: float, jitter: list[float]
) -> None:
    """Turns of any size summing to one full circle, each measured with the same bias: closing the
    loop gives the true headings back exactly (the bias is what a chained registration accumulates)."""
    base = [sign * 2 * math.pi / n + math.radians(j) for j in jitter[: n - 1]]
    true = [*base, sign * 2 * math.pi - sum(base)]
    measured = [t + math.radians(bias_deg) for t in true]
    headings = close_yaw_loop(measured)
    expected = np.cumsum([0.0, *true[:-1]])
    assert len(headings) == n
    np.testing.assert_allclose(headings, expected, atol=1e-9)
    # without the closure the last heading would be off by (n - 1) biases
    assert abs(sum(measured[:-1]) - expected[-1]) == pytest.approx(
        abs(math.radians(bias_deg)) * (n - 1), abs=1e-9
    )
    with pytest.raises(ValueError):
        close_yaw_loop([1.0])
    assert wrap_angle(3 * math.pi) == pytest.approx(-math.pi)


@settings(max_examples=40, deadline=None)
@given(
    yaw=st.floats(-3.0, 3.0),
    x=st.floats(-5.0, 5.0),
    z=st.floats(-5.0, 5.0),
    s=st.floats(0.5, 2.0),
    k=st.floats(0.2, 5.0),
)
def test_odometry_rescale_makes_the_world_metric_about_the_start(
    yaw: float, x: float, z: float, s: float, k: float
) -> None:
    """s0 replaces the provisional unit: the start pose stays and every world point scales by k about
    it (so a scan in place keeps its geometry and later steps are metric)."""
    start = yaw_rotation_sim3(0.3, [1.0, 1.25, -2.0])
    odo = MonoOdometry(CFG)
    odo.reset(start)
    cur = start @ rust_tools.Sim3(s, yaw_rotation_sim3(yaw, [0, 0, 0]).quat_xyzw, [x, 0.1, z])
    odo.T_cam_to_world = cur
    p = np.array([[0.3, -0.2, -2.0], [1.0, 0.5, -4.0]])
    before = cur.apply(p)  # points in the old unit
    odo.rescale(1.0, k)
    after = odo.T_cam_to_world.apply(p * k)  # the same pixels in the new unit
    centre = start.translation
    np.testing.assert_allclose(after, centre + k * (before - centre), atol=1e-8)
    np.testing.assert_allclose(odo._T_origin.matrix(), start.matrix(), atol=1e-12)


def test_depth_outside_the_papers_range_is_flagged() -> None:
    """``lgvln eval depth`` warns on the relative error figures outside 0.67-1.5x of the paper's."""
    from evals.perception_eval import PAPER_DEPTH, depth_range_warnings, outside_paper_range

    at_paper = {k: dict(v) for k, v in PAPER_DEPTH.items()}
    assert outside_paper_range(at_paper) == [] and depth_range_warnings({"outside_paper_range": []}) == []
    milder = {k: dict(v) for k, v in PAPER_DEPTH.items()}
    milder["absrel_s0"]["median"] = 0.14  # the too-mild emulator an earlier stop found
    milder["silog"]["mean"] = float("nan")
    milder["rmse_m"]["mean"] = 5.0  # metres follow the houses, not the model: not checked
    outside = outside_paper_range(milder)
    assert outside == [
        "absrel_s0 median 0.1400 is 0.53x the paper's 0.2643",
        "silog mean nan is nanx the paper's 0.1486",
    ]
    lines = depth_range_warnings({"outside_paper_range": outside, "paper_band": [2 / 3, 1.5]})
    assert lines[0].startswith("warning: the emulated depth is outside 0.67-1.50x") and len(lines) == 3


def test_a_runs_tracer_is_active_inside_it_and_the_default_outside() -> None:
    """tracing.call reaches the tracer made active with tracing.using (a run's RunContext.tracer,
    around every node) and, outside it, the process default; the default comes back after."""
    default_mem, run_mem = tracing.MemoryRecorder(), tracing.MemoryRecorder()
    run = tracing.Tracer([run_mem])
    previous = tracing.set_tracer(tracing.Tracer([default_mem]))
    try:
        with tracing.using(run):
            assert tracing.get_tracer() is run
            tracing.call("inside", sum, [1, 2])
        tracing.call("outside", sum, [3])
    finally:
        tracing.set_tracer(previous)
    assert [s.tool for s in run_mem.spans] == ["inside"]
    assert [s.tool for s in default_mem.spans] == ["outside"]
