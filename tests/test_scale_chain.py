"""Scale and heading that hold (issue 14): the ground plane of every frame as a measurement of the
pose chain's scale, furniture tops rejected, the scale carried across tracking resets, and the
registered and commanded motion combined by their uncertainty (graph.perception.registration,
graph.perception.scale)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from camera_rays import H, W
from camera_rays import rays as _rays
from emulator_levels import with_moderate_scale_drift
from hypothesis import given, settings
from hypothesis import strategies as st

import rust_tools
from graph.config import AgentConfig
from graph.env import FORWARD, TURN_LEFT
from graph.perception.registration import (
    FrameRecord,
    MonoOdometry,
    fuse_log_scale,
    fuse_planar,
    motion_prior,
    wrap_angle,
    yaw_rad,
    yaw_rotation_sim3,
)
from graph.perception.scale import MetricScale, below_share
from graph.perception.types import GeometryResult


def _geometry(
    cfg: AgentConfig, depth_factor: float, table_rows: tuple[int, int] | None = None, table_m: float = 0.5
) -> GeometryResult:
    """Camera-frame geometry of a level camera at h_cam over a floor (a wall 6 m ahead above the
    horizon), the depth off by ``depth_factor``; optionally a table top ``table_m`` above the
    floor in the image rows ``table_rows``."""
    h = cfg.camera.height_m
    rays = _rays()
    down = -rays[..., 1]
    depth = np.minimum(np.where(down > 1e-6, h / np.maximum(down, 1e-6), 6.0), 6.0)
    if table_rows is not None:
        r0, r1 = table_rows
        top = (h - table_m) / np.maximum(down, 1e-6)
        depth[r0:r1] = np.where(down[r0:r1] > 1e-6, top[r0:r1], depth[r0:r1])
    d = (depth * depth_factor).astype(np.float32)
    pts = (rays * d[..., None]).astype(np.float32)
    return GeometryResult(d, np.ones((H, W), np.float32), pts, np.ones((H, W), bool), metric=False)


# ---- ground plane ------------------------------------------------------------------------------


@pytest.mark.parametrize("factor", [0.7, 1.0, 1.6])
def test_the_floor_gives_the_frames_scale(factor: float) -> None:
    cfg = AgentConfig()
    s, why = MetricScale(cfg).frame_scale(_geometry(cfg, factor), 0)
    assert why == "ok" and s == pytest.approx(1.0 / factor, rel=5e-3)


def test_a_table_top_over_the_floor_is_not_the_floor() -> None:
    """The table fills most of the lower rows (RANSAC takes its plane), the floor shows below it."""
    cfg = AgentConfig()
    geo = _geometry(cfg, 1.0, table_rows=(H // 2, int(0.9 * H)), table_m=0.6)
    s, why = MetricScale(cfg).frame_scale(geo, 0)
    assert s is None and "below the plane" in why


def test_below_share_counts_points_under_the_plane() -> None:
    pts = np.zeros((100, 3))
    pts[:, 1] = -0.6  # a table top 0.6 m below the camera
    pts[80:, 1] = -1.25  # the floor below it
    inl = np.zeros(100, bool)
    inl[:80] = True
    assert below_share(pts, inl) == pytest.approx(0.2)
    assert below_share(pts, ~inl) == 0.0


# ---- scale filter ------------------------------------------------------------------------------


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-1.0, 1.0),
    st.floats(1e-4, 0.1),
    st.floats(-1.0, 1.0),
    st.floats(1e-4, 0.1),
)
def test_scale_update_lies_between_and_shrinks_the_variance(
    lp: float, vp: float, lo: float, vo: float
) -> None:
    log_s, var, ok = fuse_log_scale(lp, vp, lo, vo, gate_sigmas=1e9)
    assert ok
    assert min(lp, lo) - 1e-12 <= log_s <= max(lp, lo) + 1e-12
    assert var <= min(vp, vo) + 1e-12
    # the more certain side pulls harder
    assert (abs(log_s - lo) <= abs(log_s - lp) + 1e-12) == (vo <= vp) or abs(lp - lo) < 1e-9


def test_a_far_ground_scale_is_rejected() -> None:
    # chain known to 2 %, floor to 5 %: a table top 0.6 m high (scale 1.25 / 0.65) is 13 sigmas away
    log_s, var, ok = fuse_log_scale(0.0, 0.02**2, math.log(1.25 / 0.65), 0.05**2, gate_sigmas=3.0)
    assert not ok and log_s == 0.0 and var == 0.02**2


# ---- motion fusion -----------------------------------------------------------------------------

_T0 = yaw_rotation_sim3(0.3, [1.0, 1.25, -2.0])


def _moved(dyaw: float, dx: float, dz: float) -> rust_tools.Sim3:
    t = np.asarray(_T0.translation)
    return yaw_rotation_sim3(0.3 + dyaw, [float(t[0] + dx), 1.25, float(t[2] + dz)])


@settings(max_examples=200, deadline=None)
@given(
    st.floats(-0.6, 0.6),
    st.floats(-0.6, 0.6),
    st.floats(-0.3, 0.3),
    st.floats(-0.3, 0.3),
    st.floats(1e-6, 1e-2),
    st.floats(1e-6, 1e-2),
)
def test_fused_motion_is_the_weighted_mean(
    yaw_reg: float, yaw_cmd: float, x_reg: float, x_cmd: float, v_reg: float, v_cmd: float
) -> None:
    T = fuse_planar(
        _T0, _moved(yaw_reg, x_reg, 0.1), _moved(yaw_cmd, x_cmd, 0.1), (v_reg, v_cmd), (v_reg, v_cmd)
    )
    w = (1 / v_reg) / (1 / v_reg + 1 / v_cmd)
    got = wrap_angle(yaw_rad(T.rotation) - 0.3)
    assert got == pytest.approx(w * yaw_reg + (1 - w) * yaw_cmd, abs=1e-6)
    assert float(T.translation[0]) - 1.0 == pytest.approx(w * x_reg + (1 - w) * x_cmd, abs=1e-6)
    assert float(T.translation[2]) + 2.0 == pytest.approx(0.1, abs=1e-6)


def test_fusion_across_the_half_turn_seam() -> None:
    T0 = yaw_rotation_sim3(math.pi - 0.1, [0.0, 1.25, 0.0])
    reg = yaw_rotation_sim3(math.pi - 0.1 + 0.52, [0.0, 1.25, 0.0])
    cmd = yaw_rotation_sim3(math.pi - 0.1 + 0.5236, [0.0, 1.25, 0.0])
    T = fuse_planar(T0, reg, cmd, (1e-4, 1e-4), (1e-4, 1e-4))
    assert wrap_angle(yaw_rad(T.rotation) - (math.pi - 0.1)) == pytest.approx(0.5218, abs=1e-4)


# ---- the chain across failures -----------------------------------------------------------------


def _blank_record(cfg: AgentConfig, factor: float) -> FrameRecord:
    """A frame nothing registers against (a flat grey image): registration fails."""
    geo = _geometry(cfg, factor)
    return FrameRecord(np.full((H, W, 3), 128, np.uint8), geo, None, 1.0)


def test_a_tracking_reset_takes_the_floors_scale() -> None:
    """Two failed frames in a row reset tracking; the new reference must carry the scale its own
    floor gives, not the old reference's."""
    cfg = AgentConfig()
    odo = MonoOdometry(cfg, use_descriptor=False)
    odo.reset(rust_tools.Sim3.identity())
    odo.step(_blank_record(cfg, 1.0), 0)
    prior = motion_prior([(FORWARD, False)], cfg)
    for i in (1, 2):
        res = odo.step(_blank_record(cfg, 1.0 / 1.3), i, prior, ground_scale=1.3)
        assert not res.ok
    assert odo._failures == 0  # reset happened
    assert abs(math.log(odo.T_cam_to_world.scale / 1.3)) < 0.03
    assert odo._T_ref_to_world.scale == pytest.approx(odo.T_cam_to_world.scale)
    # dead reckoning moved the camera by the commanded steps (metres in a world of scale s)
    assert float(np.linalg.norm(odo.T_cam_to_world.translation)) == pytest.approx(0.5, rel=0.05)


def test_without_a_floor_the_scale_is_kept_but_less_certain() -> None:
    cfg = AgentConfig()
    odo = MonoOdometry(cfg, use_descriptor=False)
    odo.reset(rust_tools.Sim3.identity())
    odo.step(_blank_record(cfg, 1.0), 0)
    var0 = odo.log_scale_var
    odo.step(_blank_record(cfg, 1.0), 1, motion_prior([(TURN_LEFT, False)], cfg), ground_scale=None)
    assert odo.T_cam_to_world.scale == pytest.approx(1.0)
    assert odo.log_scale_var > var0


# ---- recovery panorama -------------------------------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("command_sigma_deg", [0.5, 50.0])
def test_the_recovery_panorama_is_loop_closed(command_sigma_deg: float) -> None:
    """A panorama of TURN_LEFTs from a pose along a val_seen path (not the start: navigation has
    run): after the loop is closed the headings of its frames are within a degree of the truth
    and no worse than the chained ones, the position is the one before the panorama, and the
    odometry ends back at the heading it started from. With the commanded turns nearly ignored
    (sigma 50 deg) the chain drifts by the registrations' errors and the closure removes it."""
    from evals.datasets.generate import generate_split, quat_xyzw_to_yaw
    from evals.perception_eval import camera_pose
    from evals.world.house import house_from_scene_id
    from evals.world.render import HouseRenderer
    from graph.env import Observation
    from graph.perception.descriptor import EmbeddedDescriptor
    from graph.perception.mono import EmulatedMonoGeometry
    from graph.perception.pipeline import GeometryPipeline

    base = with_moderate_scale_drift(AgentConfig())
    reg = base.registration.model_copy(update={"command_rotation_sigma_deg": command_sigma_deg})
    cfg = base.model_copy(update={"registration": reg})
    gen = generate_split("val_seen", houses=1, per_house=1, seed=0, config=cfg)
    ep = gen.episodes[0]
    gt = gen.ground_truth[ep.episode_id]
    px, py, pz = (float(v) for v in gt.locations[min(6, len(gt.locations) - 1)])
    pos = (px, py, pz)
    yaw0 = quat_xyzw_to_yaw(ep.start_rotation) + 0.4
    cam = cfg.camera
    geo = EmulatedMonoGeometry(cfg, ep.episode_id)
    desc = EmbeddedDescriptor(cfg.backends.descriptor_stride, cfg.backends.descriptor_radius)
    pipe = GeometryPipeline(cfg, geo, desc)
    T_true0 = camera_pose(pos, yaw0, cam.height_m)
    pipe.reset(rust_tools.Sim3.from_matrix(T_true0, 1e-6), episode_seed=ep.episode_id)
    pipe.s0 = pipe._working_scale = 1.0  # metric, the truth's (the test is about headings)
    pipe.scan_done = True
    frames, rgbs, truth = [], [], []
    with HouseRenderer(
        house_from_scene_id(ep.scene_id), cam.width_px, cam.height_px, cam.hfov_deg, cam.height_m
    ) as r:
        for k in range(cfg.registration.init_headings + 1):
            yaw = yaw0 + k * math.radians(cfg.actions.turn_deg)
            f = r.render(pos, yaw, depth=True)
            out = pipe.process(Observation(rgb=f.rgb, depth_m=f.depth), k, [] if k == 0 else [TURN_LEFT])
            if k:
                frames.append(out)
                rgbs.append(f.rgb)
                truth.append(yaw)
    T_before = rust_tools.Sim3.from_matrix(T_true0, 1e-6)
    chained = [
        abs(math.degrees(wrap_angle(yaw_rad(f.T_cam_to_world.rotation) - y)))
        for f, y in zip(frames, truth, strict=True)
    ]
    poses = pipe.close_panorama(frames, rgbs, TURN_LEFT, T_before)
    assert poses is not None
    closed = [
        abs(math.degrees(wrap_angle(yaw_rad(T.rotation) - y))) for T, y in zip(poses, truth, strict=True)
    ]
    print("chained", np.round(chained, 2), "closed", np.round(closed, 2))
    if command_sigma_deg > 10:
        # the heading the panorama ends at (where navigation resumes) and the mean over its frames
        assert closed[-1] < chained[-1] / 2 and np.mean(closed) < np.mean(chained), (closed, chained)
    assert max(closed) < 1.5, closed
    assert np.mean(closed) <= np.mean(chained) + 0.2, (closed, chained)
    assert all(np.allclose(T.translation, T_before.translation) for T in poses)
    pipe.apply_correction(frames[-1].T_cam_to_world, poses[-1])
    assert np.allclose(pipe.odometry.T_cam_to_world.matrix(), poses[-1].matrix(), atol=1e-9)
    # back at the heading the panorama started from, within the loop's residual
    assert abs(math.degrees(wrap_angle(yaw_rad(pipe.odometry.T_cam_to_world.rotation) - yaw0))) < 1.5
