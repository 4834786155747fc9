"""Our monocular pose pipeline (paper §slam_sim3, Appendix slam_details).

For each new frame:

1. candidate correspondences with the reference frame (the last frame whose registration
   succeeded), from OpenCV: ORB features matched by Hamming distance with a ratio test (they
   survive the 30 deg turns) together with DIS dense optical flow sampled on a grid with a
   forward-backward check (many matches for forward steps, unreliable in weak texture), the
   default ``method="orb+dis"``; ``"orb"``, ``"dis"`` and ``"flow"`` (Shi-Tomasi + pyramidal
   Lucas-Kanade) alone are available too;
2. back-projection of both ends with the (scaled) depth of their frames;
3. filtering (eq. app_semantic_filtering): descriptor cosine similarity gamma >= tau_sem and both
   confidences >= tau_geo (the 25 % confidence percentile applies to the point cloud that is
   fused and to the ground points, not to the correspondences), weights
   ``min(C, C') * gamma`` (eq. app_matching_weight), via ``rust_tools.filter_correspondences``;
   without descriptor filtering gamma is 1 (the paper's "w/o CleanDIFT" row);
4. ``rust_tools.ransac_sim3``: RANSAC (inlier threshold 0.10 m), local optimisation and a
   Cauchy-IRLS refinement, accepted with at least N_min inliers and ``|log s| <= eps_s``.

On failure the previous pose is kept and the frame must not be fused (``ok=False``); the
reference frame stays the last registered one, and after two failures in a row the current
frame becomes the reference (with the kept pose) so that tracking can resume.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph.config import AgentConfig
from graph.perception.descriptor import descriptor_similarity
from graph.perception.types import DescriptorMap, GeometryResult, RegistrationResult

#: OpenCV through an untyped alias: its stubs reject plain numpy arrays in several of these calls
_cv: Any = cv2

MatchMethod = Literal["orb+dis", "orb", "dis", "flow"]


def _gray(rgb: NDArray[np.uint8]) -> NDArray[np.uint8]:
    g: NDArray[np.uint8] = _cv.cvtColor(np.ascontiguousarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
    return g


def match_flow(
    rgb_prev: NDArray[np.uint8], rgb_cur: NDArray[np.uint8], max_points: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(uv_prev, uv_cur) (N, 2) pixel coordinates (column, row) tracked by LK with an FB check."""
    g0, g1 = _gray(rgb_prev), _gray(rgb_cur)
    p0 = _cv.goodFeaturesToTrack(g0, maxCorners=max_points, qualityLevel=0.005, minDistance=5, blockSize=5)
    if p0 is None or len(p0) == 0:
        return np.zeros((0, 2)), np.zeros((0, 2))
    params = {
        "winSize": (21, 21),
        "maxLevel": 3,
        "criteria": (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 30, 0.01),
    }
    p1, st, _ = _cv.calcOpticalFlowPyrLK(g0, g1, p0, None, **params)
    if p1 is None:
        return np.zeros((0, 2)), np.zeros((0, 2))
    p0r, st2, _ = _cv.calcOpticalFlowPyrLK(g1, g0, p1, None, **params)
    fb = np.linalg.norm(p0.reshape(-1, 2) - p0r.reshape(-1, 2), axis=1)
    ok = (st.ravel() == 1) & (st2.ravel() == 1) & (fb < 1.0)
    return p0.reshape(-1, 2)[ok].astype(np.float64), p1.reshape(-1, 2)[ok].astype(np.float64)


_DIS: list[Any] = []


def match_dis(
    rgb_prev: NDArray[np.uint8], rgb_cur: NDArray[np.uint8], grid_px: int = 8
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(uv_prev, uv_cur) on a ``grid_px`` grid from dense DIS optical flow with a forward-backward
    check (1 px). Dense flow interpolates across weak texture, so these candidates need filtering."""
    if not _DIS:
        _DIS.append(_cv.DISOpticalFlow_create(cv2.DISOPTICAL_FLOW_PRESET_MEDIUM))
    dis = _DIS[0]
    g0, g1 = _gray(rgb_prev), _gray(rgb_cur)
    h, w = g0.shape
    fw = dis.calc(g0, g1, None)
    bw = dis.calc(g1, g0, None)
    ys, xs = np.mgrid[grid_px // 2 : h : grid_px, grid_px // 2 : w : grid_px]
    uv0 = np.stack([xs.ravel(), ys.ravel()], axis=1).astype(np.float64)
    uv1 = uv0 + fw[ys.ravel(), xs.ravel()]
    inside = (uv1[:, 0] >= 0) & (uv1[:, 0] <= w - 1) & (uv1[:, 1] >= 0) & (uv1[:, 1] <= h - 1)
    back = bw[
        np.clip(np.rint(uv1[:, 1]).astype(np.int64), 0, h - 1),
        np.clip(np.rint(uv1[:, 0]).astype(np.int64), 0, w - 1),
    ]
    ok = inside & (np.linalg.norm(fw[ys.ravel(), xs.ravel()] + back, axis=1) < 1.0)
    return uv0[ok], uv1[ok]


def match_orb_dis(
    rgb_prev: NDArray[np.uint8], rgb_cur: NDArray[np.uint8], max_points: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """ORB matches (large motions such as 30 deg turns) together with DIS flow samples (small ones)."""
    a0, a1 = match_orb(rgb_prev, rgb_cur, max_points)
    b0, b1 = match_dis(rgb_prev, rgb_cur)
    return np.concatenate([a0, b0]), np.concatenate([a1, b1])


def match_orb(
    rgb_prev: NDArray[np.uint8], rgb_cur: NDArray[np.uint8], max_points: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(uv_prev, uv_cur) from ORB features, Hamming k-NN matching and Lowe's ratio test (0.85)."""
    orb = _cv.ORB_create(nfeatures=max_points, edgeThreshold=15, patchSize=15, fastThreshold=8)
    k0, d0 = orb.detectAndCompute(_gray(rgb_prev), None)
    k1, d1 = orb.detectAndCompute(_gray(rgb_cur), None)
    if d0 is None or d1 is None or len(k0) < 2 or len(k1) < 2:
        return np.zeros((0, 2)), np.zeros((0, 2))
    matcher = _cv.BFMatcher(cv2.NORM_HAMMING)
    pairs = matcher.knnMatch(d0, d1, k=2)
    good = [m[0] for m in pairs if len(m) == 2 and m[0].distance < 0.85 * m[1].distance]
    uv0 = np.array([k0[m.queryIdx].pt for m in good], dtype=np.float64).reshape(-1, 2)
    uv1 = np.array([k1[m.trainIdx].pt for m in good], dtype=np.float64).reshape(-1, 2)
    return uv0, uv1


@dataclass
class FrameRecord:
    """What registration keeps of a frame: image, geometry in the current unit, descriptors."""

    rgb: NDArray[np.uint8]
    geometry: GeometryResult
    descriptors: DescriptorMap | None
    scale: float  # multiplies geometry.points_cam to get the working (metric once s0 is known) unit


def _sample(img: NDArray[np.generic], uv: NDArray[np.float64]) -> NDArray[np.generic]:
    h, w = img.shape[:2]
    cols = np.clip(np.rint(uv[:, 0]).astype(np.int64), 0, w - 1)
    rows = np.clip(np.rint(uv[:, 1]).astype(np.int64), 0, h - 1)
    out: NDArray[np.generic] = img[rows, cols]
    return out


def register_pair(
    prev: FrameRecord,
    cur: FrameRecord,
    config: AgentConfig,
    use_descriptor: bool,
    method: MatchMethod = "orb+dis",
    seed: int = 0,
) -> RegistrationResult:
    """One inter-frame registration ``x_cur ≈ s R x_prev + t`` (eq. sim3_correspondence)."""
    reg = config.registration
    n_max = config.backends.max_correspondences
    if method == "orb+dis":
        uv0, uv1 = match_orb_dis(prev.rgb, cur.rgb, n_max)
    elif method == "orb":
        uv0, uv1 = match_orb(prev.rgb, cur.rgb, n_max)
    elif method == "dis":
        uv0, uv1 = match_dis(prev.rgb, cur.rgb)
    else:
        uv0, uv1 = match_flow(prev.rgb, cur.rgb, n_max)
    n_cand = len(uv0)
    if n_cand < reg.min_inliers:
        return RegistrationResult(False, None, n_cand, 0, 0, f"only {n_cand} candidate matches")
    g0, g1 = prev.geometry, cur.geometry
    ok = _sample(g0.valid, uv0).astype(bool) & _sample(g1.valid, uv1).astype(bool)
    c0 = _sample(g0.confidence, uv0).astype(np.float64)
    c1 = _sample(g1.confidence, uv1).astype(np.float64)
    if use_descriptor:
        if prev.descriptors is None or cur.descriptors is None:
            raise ValueError("descriptor filtering needs descriptors of both frames")
        gamma = descriptor_similarity(prev.descriptors.at_pixels(uv0), cur.descriptors.at_pixels(uv1))
    else:
        gamma = np.ones(n_cand)
    gamma = np.where(ok, gamma, 0.0)
    keep, weights = rust_tools.filter_correspondences(
        gamma, np.where(ok, c0, 0.0), np.where(ok, c1, 0.0), tau_sem=reg.tau_sem, tau_geo=reg.tau_geo
    )
    n_keep = int(keep.sum())
    if n_keep < reg.min_inliers:
        return RegistrationResult(
            False, None, n_cand, n_keep, 0, f"only {n_keep} correspondences pass the filters"
        )
    src = _sample(g0.points_cam, uv0[keep]).astype(np.float64) * prev.scale
    dst = _sample(g1.points_cam, uv1[keep]).astype(np.float64) * cur.scale
    r = rust_tools.ransac_sim3(
        src,
        dst,
        weights[keep],
        inlier_threshold_m=reg.ransac_inlier_m,
        seed=seed,
        max_log_scale=reg.eps_scale,
        min_inliers=reg.min_inliers,
    )
    extras = {"rmse_m": float(r.rmse_m), "scale": float(r.transform.scale)}
    if not r.ok:
        return RegistrationResult(False, None, n_cand, n_keep, int(r.num_inliers), r.reason, extras)
    return RegistrationResult(True, r.transform.matrix(), n_cand, n_keep, int(r.num_inliers), "ok", extras)


class MonoOdometry:
    """Chains inter-frame Sim(3) registrations into ``T_cam_to_world`` (eq. relative_sim3_app)."""

    def __init__(
        self,
        config: AgentConfig,
        use_descriptor: bool = True,
        method: MatchMethod = "orb+dis",
        max_consecutive_failures: int = 2,
    ) -> None:
        self.config = config
        self.use_descriptor = use_descriptor
        self.method: MatchMethod = method
        self.max_consecutive_failures = max_consecutive_failures
        self.reset(rust_tools.Sim3.identity())

    def reset(self, T_cam_to_world: rust_tools.Sim3) -> None:
        self.T_cam_to_world = T_cam_to_world
        self._ref: FrameRecord | None = None
        self._T_ref_to_world = T_cam_to_world
        self._failures = 0
        self.frames = 0
        self.failed_frames = 0

    def rescale(self, old_scale: float, new_scale: float) -> None:
        """The working unit changes (e.g. s0 became known): keep world points where they are."""
        if self._ref is None or old_scale == new_scale:
            return
        k = new_scale / old_scale
        self._ref.scale *= k
        self._T_ref_to_world = self._T_ref_to_world @ rust_tools.Sim3(1.0 / k)
        self.T_cam_to_world = self.T_cam_to_world @ rust_tools.Sim3(1.0 / k)

    def step(self, record: FrameRecord, frame_index: int) -> RegistrationResult:
        """Registers ``record`` against the reference frame and updates ``T_cam_to_world``."""
        self.frames += 1
        if self._ref is None:
            self._ref = record
            self._T_ref_to_world = self.T_cam_to_world
            return RegistrationResult(True, np.eye(4), 0, 0, 0, "first frame")
        try:
            res = register_pair(
                self._ref, record, self.config, self.use_descriptor, self.method, seed=frame_index
            )
        except (rust_tools.RustToolsError, cv2.error, ValueError) as exc:
            res = RegistrationResult(False, None, 0, 0, 0, f"{type(exc).__name__}: {exc}")
        if res.ok and res.T_prev_to_cur is not None:
            T_ref_to_cur = rust_tools.Sim3.from_matrix(res.T_prev_to_cur, 1e-5)
            self.T_cam_to_world = self._T_ref_to_world @ T_ref_to_cur.inverse()
            self._ref = record
            self._T_ref_to_world = self.T_cam_to_world
            self._failures = 0
            return res
        self.failed_frames += 1
        self._failures += 1
        if self._failures >= self.max_consecutive_failures:
            # tracking is lost: restart from the current frame at the kept pose
            self._ref = record
            self._T_ref_to_world = self.T_cam_to_world
            self._failures = 0
        return res
