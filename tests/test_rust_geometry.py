"""Bindings of rust_tools' geometry: Sim(3) algebra, registration, camera, reprojection, ground
plane and scale, correspondence filtering, trajectory metrics, and their errors on bad input."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import rust_tools
from evals.benchmarks.ransac_case import make_scene, run_ransac_case
from rust_tools import (
    DegenerateInputError,
    InvalidValueError,
    PinholeCamera,
    ShapeError,
    Sim3,
)

# ---- Sim(3) algebra --------------------------------------------------------------------------


def _random_sim3(rng: np.random.Generator, scale_range: tuple[float, float] = (0.3, 3.0)) -> Sim3:
    q = rng.normal(size=4)
    return Sim3(float(rng.uniform(*scale_range)), list(q / np.linalg.norm(q)), list(rng.normal(size=3)))


def _rot_err_deg(a: np.ndarray, b: np.ndarray) -> float:
    return math.degrees(math.acos(float(np.clip((np.trace(a @ b.T) - 1.0) / 2.0, -1.0, 1.0))))


@settings(max_examples=60, deadline=None)
@given(
    omega=st.lists(st.floats(-1.7, 1.7), min_size=3, max_size=3),
    upsilon=st.lists(st.floats(-5.0, 5.0), min_size=3, max_size=3),
    sigma=st.floats(-2.0, 2.0),
)
def test_log_exp_round_trip(omega: list[float], upsilon: list[float], sigma: float) -> None:
    xi = np.array([*omega, *upsilon, sigma])
    T = Sim3.exp(xi)
    assert T.scale == pytest.approx(math.exp(sigma), rel=1e-12)
    np.testing.assert_allclose(T.log(), xi, atol=1e-9 * (1 + np.abs(xi).max()))
    np.testing.assert_allclose(Sim3.exp(T.log()).matrix(), T.matrix(), atol=1e-9 * (1 + T.scale))


def test_exp_of_a_pure_rotation_is_the_rotation_matrix() -> None:
    T = Sim3.exp(np.array([0.0, math.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0]))
    np.testing.assert_allclose(T.rotation, [[0, 0, 1], [0, 1, 0], [-1, 0, 0]], atol=1e-15)
    assert T.is_rigid()
    assert not Sim3(1.1).is_rigid()


def test_exp_rejects_bad_vectors() -> None:
    with pytest.raises(ShapeError):
        Sim3.exp(np.zeros(6))
    with pytest.raises(InvalidValueError):
        Sim3.exp(np.array([0, 0, 0, 0, 0, np.nan, 0.0]))
    with pytest.raises(ShapeError):
        Sim3.exp(np.zeros(7, dtype=np.int64))


def test_camera_pose_conventions() -> None:
    rng = np.random.default_rng(1)
    body_to_world = _random_sim3(rng)
    cam_to_body = Sim3(1.0, [0, 0, 0, 1], [0.0, 1.25, 0.0])
    cam_to_world = rust_tools.camera_to_world(body_to_world, cam_to_body)
    x_cam = rng.normal(size=(5, 3))
    np.testing.assert_allclose(cam_to_world.apply(x_cam), body_to_world.apply(cam_to_body.apply(x_cam)))
    cur = _random_sim3(rng)
    rel = rust_tools.relative_camera_pose(cam_to_world, cur)
    np.testing.assert_allclose(rel.apply(x_cam), cur.inverse().apply(cam_to_world.apply(x_cam)), atol=1e-12)


# ---- registration ----------------------------------------------------------------------------


def test_ransac_recovers_transform_with_half_outliers() -> None:
    scene = make_scene(seed=3, n=1000, outlier_ratio=0.5)
    reg = rust_tools.ransac_sim3(scene.src, scene.dst, seed=3)
    truth = scene.T_src_to_dst
    assert reg.ok, reg.reason
    assert reg.reason == "ok"
    assert _rot_err_deg(reg.transform.rotation, truth.rotation) < 0.1
    assert np.linalg.norm(reg.transform.translation - truth.translation) < 0.01
    assert abs(reg.transform.scale - truth.scale) < 2e-3
    assert reg.inliers.dtype == np.bool_ and reg.inliers.shape == (1000,)
    assert reg.num_inliers == int(reg.inliers.sum())
    # Gaussian noise of 1 cm: a true inlier beyond 10 cm is a > 5 sigma event
    assert (reg.inliers & scene.is_inlier).sum() >= 0.99 * scene.is_inlier.sum()
    assert (reg.inliers & ~scene.is_inlier).sum() <= 0.02 * (~scene.is_inlier).sum()
    assert 0.0 < reg.rmse_m < 0.03
    assert 0 < reg.iterations < 500
    again = rust_tools.ransac_sim3(scene.src, scene.dst, seed=3)
    np.testing.assert_array_equal(again.transform.matrix(), reg.transform.matrix())


def test_ransac_weights_exclude_points_and_bound_scale_is_reported() -> None:
    scene = make_scene(seed=4, n=600, outlier_ratio=0.3)
    weights = scene.is_inlier.astype(np.float64)
    reg = rust_tools.ransac_sim3(scene.src, scene.dst, weights)
    assert reg.ok and not (reg.inliers & ~scene.is_inlier).any()
    scaled = rust_tools.ransac_sim3(scene.src, 1.5 * scene.dst, max_log_scale=0.1)
    assert not scaled.ok and "scale" in scaled.reason
    assert scaled.transform.scale == pytest.approx(1.5 * scene.T_src_to_dst.scale, rel=5e-3)
    few = rust_tools.ransac_sim3(scene.src[:10], scene.dst[:10])
    assert not few.ok and few.transform.matrix().tolist() == np.eye(4).tolist()


@pytest.mark.parametrize(
    ("src", "dst", "kwargs", "error"),
    [
        (np.zeros((5, 2)), np.zeros((5, 2)), {}, ShapeError),
        (np.ones((5, 3)), np.ones((4, 3)), {}, ShapeError),
        (np.ones((5, 3), dtype=np.int64), np.ones((5, 3)), {}, ShapeError),
        ([[0.0, 0.0, 0.0]] * 5, np.ones((5, 3)), {}, ShapeError),
        (np.full((5, 3), np.nan), np.ones((5, 3)), {}, InvalidValueError),
        (np.zeros((0, 3)), np.zeros((0, 3)), {}, DegenerateInputError),
        (np.ones((5, 3)), np.ones((5, 3)), {"weights": -np.ones(5)}, InvalidValueError),
        (np.ones((5, 3)), np.ones((5, 3)), {"weights": np.ones(4)}, ShapeError),
        (np.ones((5, 3)), np.ones((5, 3)), {"inlier_threshold_m": 0.0}, InvalidValueError),
        (np.ones((5, 3)), np.ones((5, 3)), {"confidence": 1.0}, InvalidValueError),
        (np.ones((5, 3)), np.ones((5, 3)), {"min_inliers": 2}, InvalidValueError),
    ],
)
def test_ransac_bad_input_raises_clear_errors(
    src: np.ndarray, dst: np.ndarray, kwargs: dict[str, object], error: type[Exception]
) -> None:
    with pytest.raises(error):
        rust_tools.ransac_sim3(src, dst, **kwargs)  # type: ignore[arg-type]


def test_benchmark_case_runs_and_ours_is_at_least_as_accurate() -> None:
    out = run_ransac_case(seed=1, repeats=1)
    expected = {"ours_ms", "ref_ms", "ratio", "ours_rot_err_deg", "ours_trans_err_m", "ours_scale_err"}
    assert expected | {"ref_rot_err_deg", "ref_trans_err_m", "ref_scale_err"} == set(out)
    assert out["ratio"] == pytest.approx(out["ref_ms"] / out["ours_ms"])
    assert out["ours_rot_err_deg"] < 0.05 and out["ours_trans_err_m"] < 5e-3 and out["ours_scale_err"] < 1e-3
    assert out["ours_trans_err_m"] <= out["ref_trans_err_m"] + 1e-3


# ---- camera, reprojection --------------------------------------------------------------------


def _naive_backproject(cam: PinholeCamera, depth: np.ndarray) -> np.ndarray:
    v, u = np.mgrid[0 : cam.height, 0 : cam.width].astype(np.float64)
    z = depth.astype(np.float64)
    return np.stack([(u - cam.cx) / cam.fx * z, -(v - cam.cy) / cam.fy * z, -z], axis=-1)


def test_camera_intrinsics_and_backprojection() -> None:
    cam = PinholeCamera(90.0, 224, 224)
    assert cam.fx == pytest.approx(112.0) and cam.fy == cam.fx
    assert (cam.cx, cam.cy) == (111.5, 111.5)
    np.testing.assert_allclose(cam.K, np.array([[112.0, 0, 111.5], [0, 112.0, 111.5], [0, 0, 1]]))
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 5.0, (224, 224)).astype(np.float32)
    depth[0, 0], depth[5, 7], depth[9, 9] = np.nan, 0.0, -2.0
    pts, valid = cam.backproject(depth)
    assert pts.shape == (224, 224, 3) and pts.dtype == np.float64 and valid.dtype == np.bool_
    assert valid.sum() == 224 * 224 - 3 and np.isnan(pts[~valid]).all()
    np.testing.assert_allclose(pts[valid], _naive_backproject(cam, depth)[valid], rtol=1e-12)
    assert (pts[200, :, 1] < 0).all(), "rows below the centre have negative y"
    uv, z, ok = cam.project(pts[valid])
    v, u = np.nonzero(valid)
    np.testing.assert_allclose(uv, np.stack([u, v], 1), atol=1e-9)
    np.testing.assert_allclose(z, depth[valid], rtol=1e-6)
    assert ok.all()
    T = _random_sim3(rng)
    world, valid_w = cam.backproject(depth, T, flatten=True)
    assert world.shape == (224 * 224, 3) and valid_w.shape == (224 * 224,)
    np.testing.assert_allclose(world[valid_w], T.apply(pts[valid]), atol=1e-12)
    same, _ = cam.backproject(depth.astype(np.float64))
    np.testing.assert_array_equal(np.isnan(same), np.isnan(pts))


def test_project_marks_points_behind_or_outside() -> None:
    cam = PinholeCamera(90.0, 100, 50)
    uv, z, ok = cam.project(np.array([[0.0, 0.0, -1.0], [0.0, 0.0, 1.0], [5.0, 0.0, -1.0]]))
    np.testing.assert_allclose(uv[0], [49.5, 24.5])
    assert np.isnan(uv[1]).all() and z[1] == -1.0
    assert ok.tolist() == [True, False, False]


def test_camera_bad_input() -> None:
    with pytest.raises(InvalidValueError):
        PinholeCamera(180.0, 10, 10)
    with pytest.raises(InvalidValueError):
        PinholeCamera(90.0, 0, 10)
    cam = PinholeCamera(90.0, 8, 6)
    with pytest.raises(ShapeError):
        cam.backproject(np.ones((8, 6), dtype=np.float32))
    with pytest.raises(ShapeError):
        cam.backproject(np.ones((6, 8), dtype=np.uint16))
    with pytest.raises(ShapeError):
        cam.project(np.ones((4, 2)))


def _room_depth(cam: PinholeCamera, T_cam_to_world: Sim3) -> np.ndarray:
    """Depth of a floor at y = -1.25 and a wall at z = -6 (world) seen from ``T_cam_to_world``."""
    rays = _naive_backproject(cam, np.ones((cam.height, cam.width))) @ T_cam_to_world.rotation.T
    o = T_cam_to_world.translation
    with np.errstate(divide="ignore", invalid="ignore"):
        t_floor = np.where(rays[..., 1] < 0, (-1.25 - o[1]) / rays[..., 1], np.inf)
        t_wall = np.where(rays[..., 2] < 0, (-6.0 - o[2]) / rays[..., 2], np.inf)
    return np.minimum(t_floor, t_wall).astype(np.float32)


def test_reproject_depth_between_two_views() -> None:
    cam = PinholeCamera(90.0, 64, 48)
    prev = Sim3.identity()
    cur = Sim3(1.0, [0.0, math.sin(0.1), 0.0, math.cos(0.1)], [0.2, 0.0, -0.4])
    d_prev, d_cur = _room_depth(cam, prev), _room_depth(cam, cur)
    rel = rust_tools.relative_camera_pose(prev, cur)
    values = np.arange(48 * 64, dtype=np.float32).reshape(48, 64)
    depth, valid, carried = rust_tools.reproject_depth(cam, d_prev, d_cur, rel, values, rel_tol=0.02)
    assert depth.dtype == np.float32 and valid.dtype == np.bool_ and carried is not None
    assert carried.shape == (48, 64) and valid.mean() > 0.5
    assert (np.abs(depth[valid] - d_cur[valid]) <= 0.02 * d_cur[valid]).all()
    assert (carried[~valid] == 0).all()
    # the carried index names a source pixel whose world point is this pixel's world point
    src_pts, _ = cam.backproject(d_prev, prev, flatten=True)
    cur_pts, _ = cam.backproject(d_cur, cur)
    gap = np.linalg.norm(src_pts[carried[valid].astype(np.int64)] - cur_pts[valid], axis=1)
    assert gap.max() < 0.25
    # an occluder in front of the current camera invalidates what lies behind it
    occluded = d_cur.copy()
    occluded[10:20, 20:40] = 0.3
    _, valid_occ, none = rust_tools.reproject_depth(cam, d_prev, occluded, rel)
    assert none is None and not valid_occ[10:20, 20:40].any()
    stacked = np.stack([values, -values], axis=-1)
    _, _, carried3 = rust_tools.reproject_depth(cam, d_prev, d_cur, rel, stacked, rel_tol=0.02)
    assert carried3 is not None and carried3.shape == (48, 64, 2)
    np.testing.assert_array_equal(carried3[..., 0], carried)


def test_reproject_depth_bad_input() -> None:
    cam = PinholeCamera(90.0, 8, 6)
    d = np.ones((6, 8), dtype=np.float32)
    with pytest.raises(ShapeError):
        rust_tools.reproject_depth(cam, d, np.ones((6, 7), dtype=np.float32), Sim3.identity())
    with pytest.raises(ShapeError):
        rust_tools.reproject_depth(cam, d, d, Sim3.identity(), np.ones((6, 8, 2, 2), dtype=np.float32))
    with pytest.raises(InvalidValueError):
        rust_tools.reproject_depth(cam, d, d, Sim3.identity(), rel_tol=-1.0)


# ---- ground plane and scale ------------------------------------------------------------------


def _floor_points(rng: np.random.Generator, height: float, n: int, clutter: int) -> np.ndarray:
    floor = np.stack([rng.uniform(-3, 3, n), np.full(n, -height), -rng.uniform(0.5, 6.0, n)], 1)
    floor[:, 1] += rng.normal(scale=0.003 * height, size=n)
    junk = np.stack(
        [rng.uniform(-3, 3, clutter), rng.uniform(-1, 1, clutter), -rng.uniform(0.5, 6, clutter)], 1
    )
    return np.concatenate([floor, junk])


def test_ground_plane_recovers_height_and_scale() -> None:
    rng = np.random.default_rng(5)
    pts = _floor_points(rng, 1.25, 1500, 400) / 2.0  # reconstruction at half the metric scale
    plane = rust_tools.fit_ground_plane(pts, np.ones(len(pts)))
    assert plane.ok, plane.reason
    assert plane.offset == pytest.approx(0.625, abs=2e-3)
    np.testing.assert_allclose(plane.normal, [0, 1, 0], atol=5e-3)
    assert plane.inliers[:1500].mean() > 0.99 and plane.inliers[1500:].mean() < 0.1
    assert plane.normal_angle_deg < 1.0 and plane.residual_rms < 0.01
    s = rust_tools.scale_from_ground(plane, 1.25)
    assert s == pytest.approx(2.0, abs=0.01)
    assert rust_tools.scale_from_ground(plane, 1.25, scale_max=1.5) is None
    assert rust_tools.initial_scale([s, None, 1.9, float("nan"), 2.2]) == pytest.approx(s)
    assert rust_tools.initial_scale([2.0, None]) is None


def test_ground_plane_rejects_a_wall_and_bad_input() -> None:
    yy, xx = np.mgrid[-1:1:30j, -1:1:30j]
    wall = np.stack([xx.ravel(), yy.ravel(), np.full(900, -3.0)], 1)
    plane = rust_tools.fit_ground_plane(wall)
    assert not plane.ok and "vertical" in plane.reason
    assert rust_tools.scale_from_ground(plane, 1.25) is None
    with pytest.raises(DegenerateInputError):
        rust_tools.fit_ground_plane(np.zeros((0, 3)))
    with pytest.raises(InvalidValueError):
        rust_tools.fit_ground_plane(wall, max_normal_angle_deg=0.0)
    with pytest.raises(InvalidValueError):
        rust_tools.scale_from_ground(plane, -1.0)


# ---- correspondence filtering ----------------------------------------------------------------


def test_filter_correspondences_keeps_exactly_the_paper_set() -> None:
    rng = np.random.default_rng(2)
    gamma = rng.uniform(-1, 1, 500)
    c_prev, c_cur = rng.uniform(0, 0.5, 500), rng.uniform(0, 0.5, 500)
    keep, w = rust_tools.filter_correspondences(gamma, c_prev, c_cur)
    expect = (gamma >= 0.65) & (c_prev >= 0.10) & (c_cur >= 0.10)
    np.testing.assert_array_equal(keep, expect)
    np.testing.assert_allclose(w, np.where(expect, np.minimum(c_prev, c_cur) * gamma, 0.0))
    keep2, _ = rust_tools.filter_correspondences(gamma, c_prev, c_cur, tau_sem=0.9, tau_geo=0.0)
    np.testing.assert_array_equal(keep2, gamma >= 0.9)
    with pytest.raises(ShapeError):
        rust_tools.filter_correspondences(gamma, c_prev[:-1], c_cur)
    with pytest.raises(InvalidValueError):
        rust_tools.filter_correspondences(np.array([np.nan]), np.ones(1), np.ones(1))


# ---- trajectory metrics ----------------------------------------------------------------------


def _walk(n: int) -> list[Sim3]:
    poses = []
    for i in range(n):
        yaw = 0.4 * math.sin(0.2 * i)
        poses.append(
            Sim3(
                1.0,
                [0.0, math.sin(yaw / 2), 0.0, math.cos(yaw / 2)],
                [2 * math.sin(0.1 * i), 1.25, -0.25 * i],
            )
        )
    return poses


def test_trajectory_metrics_vanish_for_a_sim3_transformed_trajectory() -> None:
    rng = np.random.default_rng(9)
    gt = _walk(50)
    X = _random_sim3(rng)
    est = [X @ p for p in gt]
    p_est = np.array([p.translation for p in est])
    p_gt = np.array([p.translation for p in gt])
    assert rust_tools.ate_rmse(p_est, p_gt) < 1e-9
    assert rust_tools.ate_rmse(p_est, p_gt, with_scale=False) > 1e-3 or abs(X.scale - 1) < 1e-3
    assert rust_tools.rte_rmse(est, gt) < 1e-9
    np.testing.assert_allclose((rust_tools.align_trajectory(p_est, p_gt) @ X).matrix(), np.eye(4), atol=1e-8)


def test_trajectory_metrics_measure_known_errors() -> None:
    gt = _walk(40)
    p_gt = np.array([p.translation for p in gt])
    jitter = np.where(np.arange(40)[:, None] % 2 == 0, 1.0, -1.0) * np.array([0.05, 0.0, 0.0])
    assert rust_tools.ate_rmse(p_gt + jitter, p_gt) == pytest.approx(0.05, abs=0.005)
    est = [Sim3(1.0, p.quat_xyzw, list(p.translation + j)) for p, j in zip(gt, jitter, strict=True)]
    assert rust_tools.rte_rmse(est, gt, align=False) == pytest.approx(0.10, abs=1e-12)
    with pytest.raises(ShapeError):
        rust_tools.ate_rmse(p_gt, p_gt[:-1])
    with pytest.raises(DegenerateInputError):
        rust_tools.ate_rmse(np.zeros((5, 3)), p_gt[:5])
    with pytest.raises(DegenerateInputError):
        rust_tools.rte_rmse(gt[:2], gt[:2], delta=2)


def test_sim3_and_camera_pickle() -> None:
    import pickle

    T = Sim3(1.3, [0.1, -0.2, 0.3, 0.9], [1.0, 2.0, 3.0])
    np.testing.assert_allclose(pickle.loads(pickle.dumps(T)).matrix(), T.matrix(), atol=1e-14)
    cam = pickle.loads(pickle.dumps(PinholeCamera(79.0, 320, 240)))
    assert (cam.width, cam.height) == (320, 240) and cam.hfov_deg == pytest.approx(79.0)


def test_descriptor_reads_rgb_like_every_array_argument() -> None:
    """``dense_descriptor`` reads its image through the bindings' one exact-dtype reader: a
    non-uint8 or non-3-D array is a ``ShapeError`` naming the argument, not pyo3's TypeError."""
    assert rust_tools.dense_descriptor(np.zeros((4, 4, 3), np.uint8)).shape[:2] == (4, 4)
    bad: Any
    for bad in (np.zeros((4, 4, 3), np.float32), np.zeros((4, 4), np.uint8)):
        with pytest.raises(rust_tools.ShapeError, match="rgb must be a 3-D numpy array of dtype uint8"):
            rust_tools.dense_descriptor(bad)
