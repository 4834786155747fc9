"""Benchmark case ``ransac``: ``rust_tools.ransac_sim3`` vs Open3D's correspondence RANSAC.

Both run in this process on identical inputs: 2,000 correspondences between two camera frames
(points 0.5-8 m in front of a camera looking along -z, inside a 90 degree field of view), a random
Sim(3) with scale near 1 and a rotation of up to ~30 degrees, 1 cm Gaussian noise on the inliers,
and 40 % outliers drawn from the same viewing volume. Open3D runs
``registration_ransac_based_on_correspondence`` with ``TransformationEstimationPointToPoint(
with_scaling=True)``, 3-point samples, the same 0.10 m threshold and confidence 0.999 (its
default iteration cap of 100,000). Times are medians over ``repeats`` calls after one warm-up.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

import rust_tools

N_CORRESPONDENCES = 2000
OUTLIER_RATIO = 0.40
NOISE_M = 0.01
INLIER_THRESHOLD_M = 0.10
CONFIDENCE = 0.999


@dataclass(frozen=True)
class RansacScene:
    """Correspondences ``src[i] <-> dst[i]`` with ``dst ≈ T_src_to_dst(src)`` on the inliers."""

    src: NDArray[np.float64]
    dst: NDArray[np.float64]
    T_src_to_dst: rust_tools.Sim3
    is_inlier: NDArray[np.bool_]


def _viewing_volume(rng: np.random.Generator, n: int) -> NDArray[np.float64]:
    depth_m = rng.uniform(0.5, 8.0, n)
    x = rng.uniform(-1.0, 1.0, n) * depth_m
    y = rng.uniform(-1.0, 1.0, n) * depth_m
    return np.stack([x, y, -depth_m], axis=1)


def make_scene(
    seed: int = 0, n: int = N_CORRESPONDENCES, outlier_ratio: float = OUTLIER_RATIO
) -> RansacScene:
    """A reproducible scene of ``n`` correspondences with ``outlier_ratio`` outliers."""
    rng = np.random.default_rng(seed)
    axis = rng.normal(size=3)
    angle_rad = rng.uniform(0.0, math.radians(30.0))
    quat = np.append(axis / np.linalg.norm(axis) * math.sin(angle_rad / 2), math.cos(angle_rad / 2))
    truth = rust_tools.Sim3(float(rng.uniform(0.95, 1.05)), list(quat), list(rng.normal(scale=0.3, size=3)))
    src = _viewing_volume(rng, n)
    dst = truth.apply(src) + rng.normal(scale=NOISE_M, size=(n, 3))
    is_outlier = np.zeros(n, dtype=bool)
    is_outlier[rng.choice(n, size=round(outlier_ratio * n), replace=False)] = True
    dst[is_outlier] = truth.apply(_viewing_volume(rng, int(is_outlier.sum())))
    return RansacScene(src=src, dst=dst, T_src_to_dst=truth, is_inlier=~is_outlier)


def _errors(matrix: NDArray[np.float64], truth: rust_tools.Sim3) -> tuple[float, float, float]:
    """Rotation (deg), translation (m) and absolute scale error of a 4x4 ``[[sR, t], [0, 1]]``."""
    sr = matrix[:3, :3]
    scale = float(np.cbrt(np.linalg.det(sr)))
    rel = (sr / scale) @ truth.rotation.T
    rot_err_deg = math.degrees(math.acos(float(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0))))
    trans_err_m = float(np.linalg.norm(matrix[:3, 3] - truth.translation))
    return rot_err_deg, trans_err_m, abs(scale - truth.scale)


def _median_ms(fn: Callable[[], NDArray[np.float64]], repeats: int) -> tuple[float, NDArray[np.float64]]:
    result = fn()  # warm-up
    times_ms = []
    for _ in range(repeats):
        start = time.perf_counter()
        result = fn()
        times_ms.append((time.perf_counter() - start) * 1e3)
    return float(np.median(times_ms)), result


def _ours(scene: RansacScene, seed: int) -> NDArray[np.float64]:
    reg = rust_tools.ransac_sim3(
        scene.src, scene.dst, inlier_threshold_m=INLIER_THRESHOLD_M, seed=seed, confidence=CONFIDENCE
    )
    if not reg.ok:
        raise RuntimeError(f"ransac_sim3 failed on the benchmark scene: {reg.reason}")
    return reg.transform.matrix()


def _open3d(scene: RansacScene) -> NDArray[np.float64]:
    import open3d as o3d

    reg = o3d.pipelines.registration
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.src))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(scene.dst))
    idx = np.arange(len(scene.src), dtype=np.int32)
    corres = o3d.utility.Vector2iVector(np.stack([idx, idx], axis=1))
    result = reg.registration_ransac_based_on_correspondence(
        source,
        target,
        corres,
        INLIER_THRESHOLD_M,
        reg.TransformationEstimationPointToPoint(with_scaling=True),
        3,
        [],
        reg.RANSACConvergenceCriteria(100000, CONFIDENCE),
    )
    return np.asarray(result.transformation, dtype=np.float64)


def run_ransac_case(seed: int = 0, repeats: int = 5) -> dict[str, float]:
    """Times and accuracies of ours and Open3D on one scene; ``ratio`` = ref_ms / ours_ms."""
    import open3d as o3d

    if repeats < 1:
        raise ValueError(f"repeats must be >= 1, got {repeats}")
    o3d.utility.random.seed(seed)
    scene = make_scene(seed)
    ours_ms, ours_m = _median_ms(lambda: _ours(scene, seed), repeats)
    ref_ms, ref_m = _median_ms(lambda: _open3d(scene), repeats)
    ours_err = _errors(ours_m, scene.T_src_to_dst)
    ref_err = _errors(ref_m, scene.T_src_to_dst)
    return {
        "ours_ms": ours_ms,
        "ref_ms": ref_ms,
        "ratio": ref_ms / ours_ms,
        "ours_rot_err_deg": ours_err[0],
        "ours_trans_err_m": ours_err[1],
        "ours_scale_err": ours_err[2],
        "ref_rot_err_deg": ref_err[0],
        "ref_trans_err_m": ref_err[1],
        "ref_scale_err": ref_err[2],
    }


if __name__ == "__main__":
    print(json.dumps(run_ransac_case(), indent=2))
