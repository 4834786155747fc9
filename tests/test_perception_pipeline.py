"""Perception on rendered houses: oracle grounding with the real sentence embedder, the mono
pipeline's poses with and without descriptor filtering, and bad input that must not crash."""

from __future__ import annotations

import numpy as np
import pytest
from emulator_levels import with_moderate_scale_drift

import rust_tools
from graph import tracing
from graph.config import AgentConfig
from graph.env import Observation
from graph.perception.descriptor import EmbeddedDescriptor
from graph.perception.grounding import LabelGrounder, default_embedder, detection_scores
from graph.perception.mono import EmulatedMonoGeometry
from graph.perception.oracle import OracleGeometry, OracleSemantics, clean_label
from graph.perception.pipeline import GeometryPipeline
from graph.perception.types import GeometryResult

CFG = AgentConfig()


@pytest.fixture(scope="module")
def grounder() -> LabelGrounder:
    # load torch / transformers first (before the renderer's GL libraries are imported)
    return LabelGrounder(
        default_embedder(), vocabulary=["sofa", "chair", "table", "bed", "lamp", "bedroom", "kitchen"]
    )


@pytest.fixture(scope="module")
def episode(grounder: LabelGrounder):  # type: ignore[no-untyped-def]
    from evals.perception_eval import rendered_episodes

    return next(rendered_episodes("val_seen", 1, CFG, max_frames=32, seed=0))


def test_detection_scores_keep_the_best_and_damp_neighbours() -> None:
    cos = np.array([[0.95, 0.80, 0.60, 0.30]])
    s = detection_scores(cos)[0]
    assert s[0] == pytest.approx(0.9)
    assert s[0] > s[1] > s[2] and s[3] == 0.0
    assert s[2] < CFG.perception.detection_threshold < s[0]


def test_grounding_with_the_real_embedder(grounder: LabelGrounder) -> None:
    sc = grounder.scores("the couch", ["sofa", "bed", "lamp"])
    assert sc["sofa"] >= CFG.perception.detection_threshold > max(sc["bed"], sc["lamp"])
    rooms = grounder.scores("the bedroom", ["bedroom", "kitchen", "hallway"])
    assert rooms["bedroom"] > 0.5 and rooms["kitchen"] < CFG.perception.detection_threshold
    assert grounder.scores("", ["sofa"]) == {}
    assert clean_label("bedroom 2") == "bedroom" and clean_label("dining_table") == "dining table"


def _semantic_obs() -> Observation:
    ids = np.full((40, 40), -1, np.int32)
    ids[20:, :] = 1  # floor of the bedroom, under the agent
    ids[5:18, 5:18] = 2  # a sofa
    ids[5:18, 25:38] = 3  # a lamp
    ids[0:2, 0:2] = 4  # a tiny chair fragment: below min_instance_px
    rgb = np.zeros((40, 40, 3), np.uint8)
    instances = {
        1: {"category": "floor", "room": "bedroom 1"},
        2: {"category": "sofa", "room": "bedroom 1"},
        3: {"category": "floor_lamp", "room": "bedroom 1"},
        4: {"category": "chair", "room": "bedroom 1"},
    }
    return Observation(rgb=rgb, instance_ids=ids, instances=instances)


def test_oracle_semantics_detect_relevance_region(grounder: LabelGrounder) -> None:
    sem = OracleSemantics(grounder, CFG.perception.detection_threshold, min_instance_px=30)
    obs = _semantic_obs()
    found = sem.detect(obs, ["the couch", "a chair"])
    assert [(i.label, i.phrase) for i in found] == [("sofa", "the couch")]
    assert found[0].mask.sum() == 13 * 13 and found[0].box_xyxy == (5, 5, 18, 18)
    rel = sem.relevance(obs, "the couch")
    assert rel.reliability == 1.0 and rel.values[10, 10] == 1.0 and rel.values[10, 30] < 0.3
    uniform = sem.relevance(obs, "the bedroom")  # every labelled pixel is in the bedroom
    assert (uniform.reliability == 0.0 and not uniform.values.any()) or uniform.values[25, 20] == 1.0
    assert sem.region_probability(obs, "the bedroom") > 0.5
    assert sem.region_probability(obs, "the kitchen") < 0.25
    with pytest.raises(ValueError, match="segmentation"):
        sem.detect(Observation(rgb=obs.rgb), ["sofa"])


def _run(episode, use_filter: bool):  # type: ignore[no-untyped-def]
    from evals.perception_eval import run_pose

    return run_pose(episode, CFG, use_filter)


def test_register_pair_recovers_relative_motion(episode) -> None:  # type: ignore[no-untyped-def]
    from graph.perception.registration import FrameRecord, register_pair

    geo = EmulatedMonoGeometry(CFG, 5)
    desc = EmbeddedDescriptor()
    errors = []
    for t in range(12, 30):
        a, b = episode.frames[t], episode.frames[t + 1]
        ga = geo.reconstruct(Observation(rgb=a.rgb, depth_m=a.depth_m), t)
        gb = geo.reconstruct(Observation(rgb=b.rgb, depth_m=b.depth_m), t + 1)
        # metric working unit from the known truth, to isolate registration from scale estimation
        ra = FrameRecord(a.rgb, ga, desc.describe(a.rgb), 1.0 / geo.model.frame_scale(t))
        rb = FrameRecord(b.rgb, gb, desc.describe(b.rgb), 1.0 / geo.model.frame_scale(t + 1))
        res = register_pair(ra, rb, CFG, use_descriptor=True, seed=t)
        if not res.ok:
            continue
        assert res.T_prev_to_cur is not None and res.n_inliers >= CFG.registration.min_inliers
        truth = np.linalg.inv(b.T_cam_to_world) @ a.T_cam_to_world
        errors.append(np.linalg.norm(res.T_prev_to_cur[:3, 3] - truth[:3, 3]))
    assert len(errors) >= 9, "most consecutive pairs must register"
    assert float(np.median(errors)) < 0.08


def test_descriptor_filter_raises_the_share_of_correct_matches(episode) -> None:  # type: ignore[no-untyped-def]
    """The mechanism behind Table pose_metrics: gamma >= tau_sem keeps correct matches, drops wrong ones."""
    from graph.perception.descriptor import descriptor_similarity
    from graph.perception.registration import match_orb_dis

    cam = rust_tools.PinholeCamera(CFG.camera.hfov_deg, CFG.camera.width_px, CFG.camera.height_px)
    desc = EmbeddedDescriptor()
    share_all, share_kept = [], []
    for t in range(0, 24):
        a, b = episode.frames[t], episode.frames[t + 1]
        uv0, uv1 = match_orb_dis(a.rgb, b.rgb, CFG.backends.max_correspondences)
        pts, valid = cam.backproject(a.depth_m)
        r = np.clip(np.rint(uv0[:, 1]).astype(int), 0, 223)
        c = np.clip(np.rint(uv0[:, 0]).astype(int), 0, 223)
        p_world = pts[r, c] @ a.T_cam_to_world[:3, :3].T + a.T_cam_to_world[:3, 3]
        p_b = (p_world - b.T_cam_to_world[:3, 3]) @ b.T_cam_to_world[:3, :3]
        uv_true, _, seen = cam.project(np.nan_to_num(p_b))
        ok = valid[r, c] & seen
        correct = np.linalg.norm(uv1 - uv_true, axis=1) < 3.0
        gamma = descriptor_similarity(
            desc.describe(a.rgb).at_pixels(uv0), desc.describe(b.rgb).at_pixels(uv1)
        )
        kept = ok & (gamma >= CFG.registration.tau_sem)
        if ok.sum() >= 20 and kept.sum() >= 10:
            share_all.append(correct[ok].mean())
            share_kept.append(correct[kept].mean())
    assert len(share_all) >= 15
    assert np.mean(share_kept) > np.mean(share_all) + 0.03
    assert np.mean(np.array(share_kept) >= np.array(share_all)) > 0.7


def test_pipeline_survives_bad_input(episode) -> None:  # type: ignore[no-untyped-def]
    mem = tracing.MemoryRecorder()
    previous = tracing.set_tracer(tracing.Tracer([mem]))
    try:
        pipe = GeometryPipeline(CFG, EmulatedMonoGeometry(CFG, 1), EmbeddedDescriptor())
        f = episode.frames[0]
        first = pipe.process(Observation(rgb=f.rgb, depth_m=f.depth_m), 0)
        assert first.fusion_ok and not first.scale_valid
        black = pipe.process(Observation(rgb=np.zeros_like(f.rgb), depth_m=f.depth_m), 1)
        assert not black.fusion_ok and black.registration is not None
        nan = pipe.process(Observation(rgb=f.rgb, depth_m=np.full_like(f.depth_m, np.nan)), 2)
        assert not nan.fusion_ok and not nan.valid.any()
        missing = pipe.process(Observation(rgb=f.rgb), 3)
        assert not missing.fusion_ok and "depth_m" in (missing.error or "")
        assert pipe.finish_scan() is False  # no ground estimates yet: scale not valid
        # the pose was kept through every failure
        np.testing.assert_allclose(missing.T_cam_to_world.matrix(), first.T_cam_to_world.matrix())
    finally:
        tracing.set_tracer(previous)
    tools = {s.tool for s in mem.spans}
    assert "geometry.emulated-mono" in tools and "perception.register" in tools
    assert any(s.error for s in mem.spans if s.tool == "geometry.emulated-mono")


class _Raises:
    name = "raises"

    def reconstruct(self, obs: Observation, frame_index: int) -> GeometryResult:
        raise RuntimeError("backend exploded")


def test_a_backend_that_raises_is_a_failed_frame(episode) -> None:  # type: ignore[no-untyped-def]
    pipe = GeometryPipeline(CFG, _Raises(), None)
    out = pipe.process(Observation(rgb=episode.frames[0].rgb), 0)
    assert not out.fusion_ok and "backend exploded" in (out.error or "")


def test_oracle_geometry_is_metric_with_the_simulator_pose(episode) -> None:  # type: ignore[no-untyped-def]
    f = episode.frames[3]
    pipe = GeometryPipeline(CFG, OracleGeometry(CFG.camera.hfov_deg), None)
    out = pipe.process(Observation(rgb=f.rgb, depth_m=f.depth_m, T_cam_to_world=f.T_cam_to_world), 0)
    assert out.fusion_ok and out.scale_valid
    np.testing.assert_allclose(out.T_cam_to_world.matrix(), f.T_cam_to_world, atol=1e-9)
    world = out.T_cam_to_world.apply(out.points_cam[out.valid].astype(np.float64))
    assert world[:, 1].min() > -0.05  # nothing below the floor


def test_profiles_build_and_route_the_pose(episode, grounder: LabelGrounder, tmp_path) -> None:  # type: ignore[no-untyped-def]
    from graph.perception.errors import MissingWeightsError
    from graph.perception.profiles import build_stack

    f = episode.frames[3]
    obs = Observation(rgb=f.rgb, depth_m=f.depth_m, T_cam_to_world=f.T_cam_to_world)
    poses = {}
    spread = CFG.mapping.model_copy(update={"range_sigma_rel": 0.07})
    for profile in ("oracle", "hybrid", "mono"):
        cfg = CFG.model_copy(
            update={"backends": CFG.backends.model_copy(update={"profile": profile}), "mapping": spread}
        )
        stack = build_stack(cfg, grounder)
        out = stack.geometry.process(obs, 0)
        assert out.fusion_ok
        poses[profile] = out.T_cam_to_world.matrix()
        # the map spreads predicted depth's obstacles by its range error, never the exact depth's
        want = 0.0 if profile == "oracle" else 0.07
        assert out.range_sigma_rel == want
    np.testing.assert_allclose(poses["oracle"], f.T_cam_to_world, atol=1e-9)
    np.testing.assert_allclose(poses["hybrid"], f.T_cam_to_world, atol=1e-9)
    assert not np.allclose(poses["mono"], f.T_cam_to_world, atol=1e-3)  # mono never sees the pose
    cfg = CFG.model_copy(
        update={
            "backends": CFG.backends.model_copy(
                update={"profile": "models", "vggt_dir": str(tmp_path / "nope")}
            )
        }
    )
    with pytest.raises(MissingWeightsError, match="vggt_dir") as err:
        build_stack(cfg, grounder)
    assert "nope" in str(err.value) and "blip2_dir is not set" in str(err.value)


def _heading_errors_deg(run) -> tuple[list[float], list[float]]:  # type: ignore[no-untyped-def]
    """Absolute and step-to-step heading errors (degrees) of the estimated vs the true camera."""
    from graph.perception.registration import rotation_angle_deg

    absolute = [rotation_angle_deg(e.rotation.T @ g.rotation) for e, g in zip(run.est, run.gt, strict=True)]
    steps = []
    for t in range(1, len(run.est)):
        rel_e = run.est[t - 1].rotation.T @ run.est[t].rotation
        rel_g = run.gt[t - 1].rotation.T @ run.gt[t].rotation
        steps.append(rotation_angle_deg(rel_e.T @ rel_g))
    return absolute, steps


def test_no_rotation_drift_over_the_scan_and_steps(episode) -> None:  # type: ignore[no-untyped-def]
    """The 12-heading scan (30 deg turns in place, several of them on weakly textured views) and the
    first steps of the path: with the commanded actions as motion prior and the scan loop closed,
    no step loses a turn and the heading stays within a few degrees of the truth. (Without them, a
    failed turn kept the previous pose, 30 deg off, and the scan drifted by ~8 deg.) At the
    moderate scale drift of tests/emulator_levels.py."""
    from evals.perception_eval import run_pose

    run = run_pose(episode, with_moderate_scale_drift(CFG), True)
    absolute, steps = _heading_errors_deg(run)
    assert episode.scan_frames == CFG.registration.init_headings and len(run.est) == 32
    assert max(steps) < 2.5, steps
    assert max(absolute) < 5.5, absolute
    # level camera: no tilt creeps in
    assert all(abs(T.rotation[1, 1] - 1.0) < 1e-9 for T in run.est)
    # the prior is a gate, not a replacement: most frames are registered
    assert run.failed <= len(run.est) // 3
