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
4. with a motion prior (below): candidates farther than ``prior_match_gate_m`` (+ 15 % of their
   depth) from where the commanded motion puts them are dropped;
5. ``rust_tools.ransac_sim3``: RANSAC (inlier threshold 0.10 m), local optimisation and a
   Cauchy-IRLS refinement, accepted with at least N_min inliers and ``|log s| <= eps_s``;
6. with a motion prior, the registered motion must agree with it (rotation within
   ``prior_rotation_gate_deg``; displacement within ``prior_translation_gate_m`` across the
   commanded direction, its length within ``prior_step_ratio_max`` of the commanded one, see
   ``MonoOdometry._agrees``) or with no motion at all (an action that had no effect);
7. with ``planar_motion``, the accepted pose keeps only the level camera's heading and its
   height (``MonoOdometry._planar``).

Motion prior (not in the paper, standard in visual odometry): the agent knows the action it
commanded between two frames (TURN_LEFT / TURN_RIGHT by ``turn_deg`` in place, FORWARD by
``forward_m``, less after a collision) -- its own actuation, not the simulator pose. Without it
a weakly textured view (a wall filling the image during the scan) or a depth-scale spike fails
registration, the pose is kept, and a whole 30 deg turn is lost; wrong matches that happen to
agree with each other can also pass RANSAC with a rotation that is off by degrees.

On failure the frame must not be fused (``ok=False``). The pose is the commanded motion applied
to the previous pose when a prior is known, else the previous pose is kept (Appendix
slam_details); the reference frame stays the last registered one, and after two failures in a
row the current frame becomes the reference (with that pose) so that tracking can resume.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, Literal

import cv2
import numpy as np
from numpy.typing import NDArray

import rust_tools
from graph.config import AgentConfig
from graph.env import FORWARD, STOP, TURN_LEFT, TURN_RIGHT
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


_IDENTITY = rust_tools.Sim3.identity()


@dataclass(frozen=True)
class MotionPrior:
    """The commanded motion between two consecutive frames (the agent's own action).

    ``T_cur_to_prev``: rigid, metric: the current camera pose in the previous camera frame
    (camera x right, y up, looking along -z). ``translation_slack_m`` widens the translation gate
    where the outcome is uncertain (a FORWARD step that collided moved somewhere in [0, forward_m]).
    """

    T_cur_to_prev: rust_tools.Sim3
    translation_slack_m: float = 0.0


def action_prior(action: int, collided: bool, config: AgentConfig) -> MotionPrior:
    """The prior of one discrete VLN-CE action.

    TURN_LEFT turns about camera +y by ``+turn_deg`` (counter-clockwise seen from above), TURN_RIGHT
    by ``-turn_deg``, FORWARD moves ``forward_m`` along -z (half of it, +- half, after a collision),
    STOP does not move."""
    act = config.actions
    if action in (TURN_LEFT, TURN_RIGHT):
        half = math.radians(act.turn_deg if action == TURN_LEFT else -act.turn_deg) / 2.0
        return MotionPrior(rust_tools.Sim3(1.0, [0.0, math.sin(half), 0.0, math.cos(half)], [0.0, 0.0, 0.0]))
    if action == FORWARD:
        if collided:
            step = act.forward_m / 2.0
            return MotionPrior(rust_tools.Sim3(1.0, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -step]), step)
        return MotionPrior(rust_tools.Sim3(1.0, [0.0, 0.0, 0.0, 1.0], [0.0, 0.0, -act.forward_m]))
    if action == STOP:
        return MotionPrior(rust_tools.Sim3.identity())
    raise ValueError(f"unknown action {action}")


def motion_prior(actions: Sequence[tuple[int, bool]], config: AgentConfig) -> MotionPrior:
    """The prior of the ``(action, collided)`` executed one after the other between two frames
    (none: the agent did not move)."""
    T = rust_tools.Sim3.identity()
    slack = 0.0
    for action, collided in actions:
        p = action_prior(action, collided, config)
        T = T @ p.T_cur_to_prev
        slack += p.translation_slack_m
    return MotionPrior(T, slack)


def rotation_angle_deg(R: NDArray[np.float64]) -> float:
    """Angle of a rotation matrix (3, 3), degrees."""
    c = (float(np.trace(R)) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def yaw_rad(R: NDArray[np.float64]) -> float:
    """Heading about world +y of a rotation (3, 3); 0 looks along -z (Habitat)."""
    return math.atan2(float(R[0, 2]), float(R[2, 2]))


def yaw_rotation_sim3(yaw: float, translation: list[float]) -> rust_tools.Sim3:
    """A rigid transform rotating by ``yaw`` about +y (a level camera)."""
    return rust_tools.Sim3(1.0, [0.0, math.sin(yaw / 2.0), 0.0, math.cos(yaw / 2.0)], translation)


def wrap_angle(a: float) -> float:
    """``a`` in [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def close_yaw_loop(step_yaws_rad: list[float]) -> list[float]:
    """Headings of a turn in place that comes back to its start, with the loop closed.

    ``step_yaws_rad``: the n measured heading increments around the circle (the last one closes
    it: from the last heading back to the first). Their sum must be a whole number of turns; the
    difference (the accumulated registration error) is spread equally over the n increments, the
    least-squares solution of a pose graph on a cycle with equal weights. Returns the n headings
    relative to the first (the first is 0); the closing increment only constrains them."""
    n = len(step_yaws_rad)
    if n < 2:
        raise ValueError(f"a loop needs at least two increments, got {n}")
    total = float(sum(step_yaws_rad))
    residual = total - 2.0 * math.pi * round(total / (2.0 * math.pi))
    fix = residual / n
    headings = [0.0]
    for d in step_yaws_rad[:-1]:
        headings.append(headings[-1] + d - fix)
    return headings


def fuse_planar(
    T_prev: rust_tools.Sim3,
    T_reg: rust_tools.Sim3,
    T_cmd: rust_tools.Sim3,
    rot_var: tuple[float, float],
    trans_var: tuple[float, float],
) -> rust_tools.Sim3:
    """Inverse-variance combination of two estimates of a level camera's pose that moved from
    ``T_prev``: the registered one ``T_reg`` and the commanded one ``T_cmd``. Their heading
    increments (about +y) and their displacements are averaged with weights ``1 / var``
    (``rot_var = (registered, commanded)`` in rad^2, ``trans_var`` in m^2 per axis): the
    least-squares estimate of two independent Gaussian measurements of the same motion. The
    height and the scale are ``T_reg``'s."""
    w_r, w_c = 1.0 / rot_var[0], 1.0 / rot_var[1]
    yaw0 = yaw_rad(T_prev.rotation)
    d_reg = wrap_angle(yaw_rad(T_reg.rotation) - yaw0)
    d_cmd = wrap_angle(yaw_rad(T_cmd.rotation) - yaw0)
    yaw = yaw0 + (w_r * d_reg + w_c * d_cmd) / (w_r + w_c)
    v_r, v_c = 1.0 / trans_var[0], 1.0 / trans_var[1]
    t0 = np.asarray(T_prev.translation, dtype=np.float64)
    t_reg = np.asarray(T_reg.translation, dtype=np.float64)
    t_cmd = np.asarray(T_cmd.translation, dtype=np.float64)
    t = t0 + (v_r * (t_reg - t0) + v_c * (t_cmd - t0)) / (v_r + v_c)
    level = yaw_rotation_sim3(yaw, [float(t[0]), float(t_reg[1]), float(t[2])])
    return rust_tools.Sim3(T_reg.scale, level.quat_xyzw, list(level.translation))


def fuse_log_scale(
    log_pred: float, var_pred: float, log_obs: float, var_obs: float, gate_sigmas: float
) -> tuple[float, float, bool]:
    """One Kalman update of the log scale of the pose chain with one frame's ground-plane
    measurement: ``(log s, variance, accepted)``. A measurement whose innovation is beyond
    ``gate_sigmas`` standard deviations of ``var_pred + var_obs`` is not the floor (a table top,
    a seat, a depth spike) and leaves the prediction unchanged."""
    innovation = log_obs - log_pred
    s = var_pred + var_obs
    if innovation * innovation > gate_sigmas * gate_sigmas * s:
        return log_pred, var_pred, False
    gain = var_pred / s
    return log_pred + gain * innovation, (1.0 - gain) * var_pred, True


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
    T_prev_to_cur_prior: rust_tools.Sim3 | None = None,
) -> RegistrationResult:
    """One inter-frame registration ``x_cur ≈ s R x_prev + t`` (eq. sim3_correspondence).

    ``T_prev_to_cur_prior`` (in the records' working units), the motion the commanded action
    predicts, drops candidates inconsistent with it before RANSAC (step 4 of the module docs)."""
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
    w_keep = weights[keep]
    if T_prev_to_cur_prior is not None:
        gate = reg.prior_match_gate_m + 0.15 * np.linalg.norm(dst, axis=1)
        near = np.linalg.norm(dst - T_prev_to_cur_prior.apply(src), axis=1) <= gate
        src, dst, w_keep = src[near], dst[near], w_keep[near]
        n_keep = int(near.sum())
        if n_keep < reg.min_inliers:
            return RegistrationResult(
                False, None, n_cand, n_keep, 0, f"only {n_keep} correspondences agree with the motion prior"
            )
    r = rust_tools.ransac_sim3(
        src,
        dst,
        w_keep,
        inlier_threshold_m=reg.ransac_inlier_m,
        seed=seed,
        max_log_scale=reg.eps_scale,
        min_inliers=reg.min_inliers,
    )
    extras = {"rmse_m": float(r.rmse_m), "scale": float(r.transform.scale)}
    if not r.ok:
        return RegistrationResult(False, None, n_cand, n_keep, int(r.num_inliers), r.reason, extras)
    return RegistrationResult(True, r.transform.matrix(), n_cand, n_keep, int(r.num_inliers), "ok", extras)


def register_with_prior(
    prev: FrameRecord,
    cur: FrameRecord,
    prior: MotionPrior,
    config: AgentConfig,
    use_descriptor: bool,
    method: MatchMethod = "orb+dis",
    seed: int = 0,
) -> rust_tools.Sim3 | None:
    """``T_prev_to_cur`` registered between two frames (working units) if it agrees with the
    commanded motion ``prior`` (the gates of :class:`MonoOdometry`), else None."""
    reg = config.registration
    prior_prev_to_cur = prior.T_cur_to_prev.inverse()
    try:
        res = register_pair(prev, cur, config, use_descriptor, method, seed, prior_prev_to_cur)
    except (rust_tools.RustToolsError, cv2.error, ValueError):
        return None
    if not res.ok or res.T_prev_to_cur is None:
        return None
    T = rust_tools.Sim3.from_matrix(res.T_prev_to_cur, 1e-5)
    T_cur_to_prev = T.inverse()
    rot = rotation_angle_deg(T_cur_to_prev.rotation.T @ prior.T_cur_to_prev.rotation)
    dist = float(np.linalg.norm(T_cur_to_prev.translation - prior.T_cur_to_prev.translation))
    if rot > reg.prior_rotation_gate_deg or dist > reg.prior_translation_gate_m + prior.translation_slack_m:
        return None
    return T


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
        self._T_origin = T_cam_to_world
        self._ref: FrameRecord | None = None
        self._T_ref_to_world = T_cam_to_world
        self._failures = 0
        self.frames = 0
        self.failed_frames = 0
        #: variance of log T_cam_to_world.scale (the chain's scale) and of the reference's
        self.log_scale_var = self.config.registration.ground_scale_sigma**2
        self._ref_log_scale_var = self.log_scale_var
        self.ground_accepted = 0
        self.ground_rejected = 0

    def rescale(self, old_scale: float, new_scale: float) -> None:
        """The working unit changes (s0 became known): the world built in the old unit becomes
        metric. The world is scaled by ``k = new / old`` about the start pose (where both units
        meet), so the start pose stays, later poses move, and every pose maps the frame's points in
        the new unit to the same (now metric) world points as before, scaled by k."""
        if old_scale == new_scale:
            return
        k = new_scale / old_scale
        about_start = self._T_origin @ rust_tools.Sim3(k) @ self._T_origin.inverse()
        if self._ref is not None:
            self._ref.scale *= k
        self._T_ref_to_world = about_start @ self._T_ref_to_world @ rust_tools.Sim3(1.0 / k)
        self.T_cam_to_world = about_start @ self.T_cam_to_world @ rust_tools.Sim3(1.0 / k)

    def _planar(self, T: rust_tools.Sim3) -> rust_tools.Sim3:
        """``T`` with the level camera's degrees of freedom only: its heading about +y, and its
        height kept at the start pose's (the agent walks on one floor with a camera mounted level
        at h_cam, the constraint the ground-plane scale relies on as well). Tilt and height
        errors of a registration would otherwise accumulate and bend the map's floor."""
        t = T.translation
        height = float(self._T_origin.translation[1])
        level = yaw_rotation_sim3(yaw_rad(T.rotation), [float(t[0]), height, float(t[2])])
        return rust_tools.Sim3(T.scale, level.quat_xyzw, list(level.translation))

    def _predict(self, prior: MotionPrior) -> rust_tools.Sim3:
        """``T_cam_to_world`` of the current frame if it moved exactly as commanded."""
        T_prev = self.T_cam_to_world
        step = prior.T_cur_to_prev
        # a metric displacement in the previous camera frame is 1/s of a unit of that frame
        local = rust_tools.Sim3(1.0, step.quat_xyzw, list(step.translation / T_prev.scale))
        return T_prev @ local

    def _agrees(self, T_cur: rust_tools.Sim3, T_pred: rust_tools.Sim3, prior: MotionPrior) -> str | None:
        """None unless the registered pose is a gross outlier of the commanded motion (wrong matches
        that agree with each other); within these bounds the two are combined by their uncertainty
        (:meth:`_fuse_motion`), not accepted or rejected.

        Rotation: within ``prior_rotation_gate_deg``. Displacement from the previous pose: for a
        turn in place at most ``prior_step_ratio_max`` times ``prior_translation_gate_m``; for a
        step, along the commanded direction (perpendicular part within ``prior_translation_gate_m``)
        with a length between 1 / r and r times the commanded one, ``r = prior_step_ratio_max``
        (0 after a collision). The gates grow with the number of frames since the reference."""
        reg = self.config.registration
        n = self._failures + 1  # frames since the reference (failures reset together with it)
        rot = rotation_angle_deg(T_cur.rotation.T @ T_pred.rotation)
        if rot > reg.prior_rotation_gate_deg * n:
            return f"registered rotation is {rot:.1f} deg off the commanded motion"
        start = self.T_cam_to_world.translation
        moved = T_cur.translation - start
        commanded = T_pred.translation - start
        length = float(np.linalg.norm(commanded))
        gate = reg.prior_translation_gate_m * n
        r = reg.prior_step_ratio_max
        if length < 1e-9:
            dist = float(np.linalg.norm(moved))
            return None if dist <= gate * r else f"moved {dist:.2f} m on a turn in place"
        along = float(moved @ commanded) / length
        across = float(np.linalg.norm(moved - along * commanded / length))
        low = 0.0 if prior.translation_slack_m > 0 else length / r
        if across > gate or not low <= along <= (length + prior.translation_slack_m) * r:
            return f"moved {along:.2f} along / {across:.2f} across the commanded {length:.2f} step"
        return None

    def _fuse_motion(
        self, T_reg: rust_tools.Sim3, T_pred: rust_tools.Sim3, prior: MotionPrior
    ) -> rust_tools.Sim3:
        """The registered and the commanded pose combined by their variances (:func:`fuse_planar`).

        Registration: ``registration_*_sigma`` plus the ``*_turn`` share in proportion to the
        commanded rotation (turns register worse than steps: fewer shared features), as measured
        on the agent's own paths (the inlier count does not tell the error: steps with hundreds
        of inliers were off by 0.3-0.5 deg of one sign in some episodes). Command:
        ``command_*_sigma`` per frame since the reference (the previous pose was dead-reckoned on
        the commands after a failure), the displacement's widened by the prior's slack (a collided
        step moved somewhere in [0, forward_m])."""
        reg = self.config.registration
        n = self._failures + 1
        turn_share = rotation_angle_deg(prior.T_cur_to_prev.rotation) / max(
            self.config.actions.turn_deg, 1e-9
        )
        rot_reg = math.radians(
            reg.registration_rotation_sigma_deg + reg.registration_rotation_sigma_turn_deg * turn_share
        )
        t_reg = reg.registration_translation_sigma_m + reg.registration_translation_sigma_turn_m * turn_share
        rot_cmd = math.radians(reg.command_rotation_sigma_deg)
        t_cmd = reg.command_translation_sigma_m + prior.translation_slack_m
        return fuse_planar(
            self.T_cam_to_world,
            T_reg,
            T_pred,
            (rot_reg**2, n * rot_cmd**2),
            (t_reg**2, n * t_cmd**2),
        )

    def _fuse_ground(self, ground_scale: float | None, registered: bool) -> None:
        """Updates the scale of ``T_cam_to_world`` with this frame's ground-plane scale (the scale
        its floor asks for, None when no floor was found): a Kalman filter on log s whose prediction
        is the chain (the reference's variance plus ``chain_scale_sigma`` for a registered frame;
        the previous pose's plus ``frame_scale_sigma`` for one that did not register, whose depth
        has a scale of its own). The camera centre stays; only the scale of its points changes."""
        reg = self.config.registration
        T = self.T_cam_to_world
        if registered:
            var = self._ref_log_scale_var + reg.chain_scale_sigma**2
        else:
            var = self.log_scale_var + reg.frame_scale_sigma**2
        log_s = math.log(T.scale)
        if ground_scale is not None and ground_scale > 0.0:
            log_s, var, ok = fuse_log_scale(
                log_s, var, math.log(ground_scale), reg.ground_scale_sigma**2, reg.scale_gate_sigmas
            )
            self.ground_accepted += int(ok)
            self.ground_rejected += int(not ok)
        self.log_scale_var = var
        self.T_cam_to_world = rust_tools.Sim3(math.exp(log_s), T.quat_xyzw, list(T.translation))

    def _make_reference(self, record: FrameRecord) -> None:
        self._ref = record
        self._T_ref_to_world = self.T_cam_to_world
        self._ref_log_scale_var = self.log_scale_var
        self._failures = 0

    def step(
        self,
        record: FrameRecord,
        frame_index: int,
        prior: MotionPrior | None = None,
        ground_scale: float | None = None,
    ) -> RegistrationResult:
        """Registers ``record`` against the reference frame and updates ``T_cam_to_world``.

        ``prior``: the commanded motion since the previous frame (None if unknown);
        ``ground_scale``: the ``T_cam_to_world.scale`` this frame's ground plane asks for (camera
        height / the floor's drop in the record's working unit), None when no floor was found."""
        self.frames += 1
        if self._ref is None:
            self._make_reference(record)
            return RegistrationResult(True, np.eye(4), 0, 0, 0, "first frame")
        T_pred = None if prior is None else self._predict(prior)
        T_ref_to_cur_prior = None if T_pred is None else T_pred.inverse() @ self._T_ref_to_world
        try:
            res = register_pair(
                self._ref,
                record,
                self.config,
                self.use_descriptor,
                self.method,
                seed=frame_index,
                T_prev_to_cur_prior=T_ref_to_cur_prior,
            )
        except (rust_tools.RustToolsError, cv2.error, ValueError) as exc:
            res = RegistrationResult(False, None, 0, 0, 0, f"{type(exc).__name__}: {exc}")
        if res.ok and res.T_prev_to_cur is not None:
            T_ref_to_cur = rust_tools.Sim3.from_matrix(res.T_prev_to_cur, 1e-5)
            T_cur = self._T_ref_to_world @ T_ref_to_cur.inverse()
            why = None if T_pred is None or prior is None else self._agrees(T_cur, T_pred, prior)
            if why is not None and self._agrees(T_cur, self.T_cam_to_world, MotionPrior(_IDENTITY)) is None:
                # the commanded motion did not happen (e.g. the episode had ended)
                why, T_pred, prior = None, self.T_cam_to_world, MotionPrior(_IDENTITY)
            if why is None:
                if T_pred is not None and prior is not None:
                    T_cur = self._fuse_motion(T_cur, T_pred, prior)
                self.T_cam_to_world = self._planar(T_cur) if self.config.registration.planar_motion else T_cur
                self._fuse_ground(ground_scale, registered=True)
                self._make_reference(record)
                return res
            res = RegistrationResult(
                False, None, res.n_candidates, res.n_filtered, res.n_inliers, why, res.extras
            )
        self.failed_frames += 1
        self._failures += 1
        if T_pred is not None:
            self.T_cam_to_world = T_pred  # dead reckoning on the commanded motion; not fused
        self._fuse_ground(ground_scale, registered=False)
        if self._failures >= self.max_consecutive_failures:
            # tracking is lost: restart from the current frame at the kept pose, with the scale its
            # own floor gave (not the old reference's)
            self._make_reference(record)
        return res
