"""Type stubs of the compiled module ``rust_tools._core`` (checked by stubtest)."""

from collections.abc import Sequence
from typing import final

import numpy as np
from numpy.typing import NDArray

__version__: str
__all__ = [
    "DESCRIPTOR_DIM",
    "DegenerateInputError",
    "GlobalMap",
    "GroundPlane",
    "IntegrateStats",
    "InvalidValueError",
    "LocalWindow",
    "MapParams",
    "PinholeCamera",
    "PlanOutcome",
    "PlanParams",
    "Registration",
    "RustToolsError",
    "Selection",
    "ShapeError",
    "Sim3",
    "SnapshotError",
    "__version__",
    "align_trajectory",
    "ate_rmse",
    "blake3_hex",
    "camera_to_world",
    "dense_descriptor",
    "discrete_action",
    "filter_correspondences",
    "fit_ground_plane",
    "fmm_distance",
    "frontiers",
    "initial_scale",
    "plan_step",
    "ransac_sim3",
    "relative_camera_pose",
    "reproject_depth",
    "rte_rmse",
    "safe_region",
    "scale_from_ground",
    "select_waypoint",
    "semantic_slic",
    "short_term_goal",
    "umeyama_sim3",
]

# ---- errors -------------------------------------------------------------------------------

class RustToolsError(Exception):
    """Base class of every rust_tools error."""

class ShapeError(RustToolsError, ValueError):
    """An array has the wrong number of dimensions, length or dtype layout."""

class InvalidValueError(RustToolsError, ValueError):
    """A value is outside its domain (NaN, infinite, negative weight, bad parameter)."""

class DegenerateInputError(RustToolsError, ValueError):
    """Well-formed input carrying too little information (too few or collinear points)."""

class SnapshotError(RustToolsError):
    """A map snapshot or tile that cannot be restored."""

# ---- geometry -----------------------------------------------------------------------------
# Frames: Habitat (world y up, camera x right, y up, looking along -z). ``T_a_to_b`` maps
# coordinates of frame a into frame b. Distances in metres unless a docstring says otherwise.

@final
class Sim3:
    """A similarity transform ``x' = s R x + t`` (paper eq. sim3_action_app); SE(3) when s = 1."""

    def __new__(
        cls,
        scale: float = 1.0,
        quat_xyzw: tuple[float, float, float, float] | list[float] = ...,
        translation: tuple[float, float, float] | list[float] = ...,
    ) -> Sim3: ...
    @staticmethod
    def identity() -> Sim3: ...
    @staticmethod
    def from_matrix(matrix: NDArray[np.float64], tol: float = 1e-6) -> Sim3:
        """Parses a 4x4 homogeneous matrix ``[[sR, t], [0, 0, 0, 1]]``."""
    @staticmethod
    def exp(xi: NDArray[np.float64]) -> Sim3:
        """Exponential of ``xi = [omega (3), upsilon (3), sigma]`` float64 (7,).

        ``omega``: rotation vector (radians), ``upsilon``: translational part, ``sigma``: log-scale;
        ``s = e^sigma``, ``R = exp(omega^)``, ``t = W(omega, sigma) upsilon`` with
        ``W = int_0^1 e^(sigma tau) exp(tau omega^) d tau``. ``sigma = 0`` is the SE(3) exponential.
        """
    @property
    def scale(self) -> float:
        """Scale factor ``s > 0``."""
    @property
    def rotation(self) -> NDArray[np.float64]:
        """Rotation ``R``, float64 (3, 3)."""
    @property
    def translation(self) -> NDArray[np.float64]:
        """Translation ``t``, float64 (3,), in the target frame."""
    @property
    def quat_xyzw(self) -> list[float]:
        """Quaternion ``[x, y, z, w]`` of ``R`` with ``w >= 0``."""
    def matrix(self) -> NDArray[np.float64]:
        """The 4x4 homogeneous matrix (float64)."""
    def to_params(self) -> tuple[float, list[float], list[float]]:
        """``(scale, quat_xyzw, translation)``: 8 numbers, the checkpointed form."""
    def log(self) -> NDArray[np.float64]:
        """Logarithm ``[omega, upsilon, sigma]`` float64 (7,), ``|omega| <= pi``; inverse of ``exp``."""
    def is_rigid(self, tol: float = 1e-9) -> bool:
        """Whether ``|s - 1| <= tol`` (the transform is in SE(3))."""
    def apply(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Applies ``s R x + t`` to float64 points (N, 3); returns (N, 3)."""
    def inverse(self) -> Sim3: ...
    def __matmul__(self, other: Sim3, /) -> Sim3:
        """Composition ``self ∘ other`` (``other`` applied first)."""
    def __rmatmul__(self, other: Sim3, /) -> Sim3: ...
    def __reduce__(self) -> tuple[type[Sim3], tuple[float, list[float], list[float]]]:
        """Pickle support: rebuilt from ``to_params()``."""

def camera_to_world(T_body_to_world: Sim3, T_cam_to_body: Sim3) -> Sim3:
    """``T_cam_to_world = T_body_to_world ∘ T_cam_to_body`` (eq. camera_pose_app)."""

def relative_camera_pose(T_prev_cam_to_world: Sim3, T_cur_cam_to_world: Sim3) -> Sim3:
    """``T_prev_cam_to_cur_cam = T_cur_cam_to_world^-1 ∘ T_prev_cam_to_world`` (eq. relative_sim3_app)."""

def umeyama_sim3(
    src: NDArray[np.float64],
    dst: NDArray[np.float64],
    weights: NDArray[np.float64] | None = None,
) -> Sim3:
    """Weighted Umeyama fit of ``dst ≈ s R src + t``; src, dst (N, 3) float64; weights (N,) >= 0."""

@final
class Registration:
    """Outcome of ``ransac_sim3``; when ``ok`` is False the caller keeps its previous pose."""

    @property
    def transform(self) -> Sim3:
        """``T_src_to_dst`` (best estimate found, identity if none)."""
    @property
    def inliers(self) -> NDArray[np.bool_]:
        """bool (N,): residual below the inlier threshold under ``transform`` (and weight > 0)."""
    @property
    def ok(self) -> bool:
        """Whether the estimate passed every acceptance test."""
    @property
    def reason(self) -> str:
        """``"ok"`` or the first failed test in words."""
    @property
    def num_inliers(self) -> int:
        """Number of inliers."""
    @property
    def rmse_m(self) -> float:
        """RMS residual over the inliers, metres (units of ``dst``); NaN without inliers."""
    @property
    def iterations(self) -> int:
        """Minimal samples drawn."""

def ransac_sim3(
    src: NDArray[np.float64],
    dst: NDArray[np.float64],
    weights: NDArray[np.float64] | None = None,
    *,
    inlier_threshold_m: float = 0.10,
    seed: int = 0,
    max_iterations: int = 10000,
    confidence: float = 0.999,
    max_log_scale: float | None = None,
    min_inliers: int = 30,
    refine_iterations: int = 10,
) -> Registration:
    """Robust Sim(3) registration ``dst ≈ s R src + t`` (eqs. sim3_correspondence, app_robust_sim3).

    ``src``, ``dst``: float64 (N, 3) corresponding points (previous / current camera frame);
    ``weights``: float64 (N,) >= 0, e.g. from ``filter_correspondences`` (0 = ignored). Seeded
    RANSAC on 3-point samples (inlier: ``|dst - T(src)| < inlier_threshold_m`` in the dst frame),
    adaptive to ``confidence``, LO refits, then IRLS with a Cauchy loss times ``weights`` on the
    inliers. ``ok`` needs ``min_inliers`` inliers and ``|log s| <= max_log_scale`` (None: no
    bound; eq. app_scale_constraint); a violated bound is reported, never clamped. Raises only on
    malformed input (shapes, NaN, negative weights, N = 0, bad parameters; ``max_iterations`` <=
    1 000 000, ``refine_iterations`` <= 1000). GIL released; Ctrl-C interrupts (KeyboardInterrupt).
    """

@final
class PinholeCamera:
    """Pinhole camera from its horizontal FOV (degrees) and image size (pixels).

    ``fx = fy = 0.5 W / tan(hfov / 2)``, ``cx = (W - 1) / 2``, ``cy = (H - 1) / 2``: integer pixel
    coordinates (u = column, v = row) are pixel centres (OpenGL centre u + 0.5 of cell [u, u + 1),
    as Habitat and the MuJoCo renderer). Camera frame: x right, y up, looking along -z; depth is
    the distance along the optical axis (-z); NaN or <= 0 marks an invalid pixel.
    """

    def __new__(cls, hfov_deg: float, width: int, height: int) -> PinholeCamera: ...
    @property
    def width(self) -> int:
        """Image width W in pixels."""
    @property
    def height(self) -> int:
        """Image height H in pixels."""
    @property
    def hfov_deg(self) -> float:
        """Horizontal field of view in degrees."""
    @property
    def fx(self) -> float:
        """Horizontal focal length in pixels."""
    @property
    def fy(self) -> float:
        """Vertical focal length in pixels (= fx)."""
    @property
    def cx(self) -> float:
        """Principal point column ``(W - 1) / 2``."""
    @property
    def cy(self) -> float:
        """Principal point row ``(H - 1) / 2``."""
    @property
    def K(self) -> NDArray[np.float64]:
        """float64 (3, 3) intrinsics on OpenCV rays; camera point = ``Z diag(1,-1,-1) K^-1 [u,v,1]``."""
    def backproject(
        self,
        depth: NDArray[np.float32],
        T_cam_to_world: Sim3 | None = None,
        *,
        flatten: bool = False,
    ) -> tuple[NDArray[np.float64], NDArray[np.bool_]]:
        """Depth float32 (H, W) -> (points float64 (H, W, 3), valid bool (H, W)) (eq. pixel_camera_point_app).

        Points are in the camera frame, or mapped by ``T_cam_to_world`` when given (eq.
        pixel_to_world_app); NaN at invalid pixels. ``flatten``: shapes (H*W, 3) and (H*W,).
        """
    def project(
        self, points: NDArray[np.float64]
    ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Camera-frame points float64 (N, 3) -> (uv float64 (N, 2), depth float64 (N,), valid bool (N,)).

        ``uv`` is NaN where depth <= 0; ``valid``: depth > 0 and inside the image.
        """
    def __reduce__(self) -> tuple[type[PinholeCamera], tuple[float, int, int]]:
        """Pickle support: rebuilt from ``(hfov_deg, width, height)``."""

def reproject_depth(
    camera: PinholeCamera,
    depth_src: NDArray[np.float32],
    depth_dst: NDArray[np.float32],
    T_src_cam_to_dst_cam: Sim3,
    values: NDArray[np.float32] | None = None,
    *,
    rel_tol: float = 0.05,
) -> tuple[NDArray[np.float32], NDArray[np.bool_], NDArray[np.float32] | None]:
    """Forward-warps a source view into a destination view (M_rep of eq. image_value_temporal).

    ``depth_src``, ``depth_dst``: float32 (H, W); ``values``: float32 (H, W) or (H, W, C) source
    values. Returns ``(depth, valid, values)``: float32 (H, W) z-buffered depth of the landed
    samples along the destination axis (NaN where none), bool (H, W) valid = landed with positive
    depth inside the image and ``|Z - depth_dst| <= rel_tol * depth_dst``, carried values (0
    where not valid) or None. GIL released.
    """

@final
class GroundPlane:
    """Fitted ground plane ``normal . x + offset = 0`` (camera frame) and its verdict."""

    @property
    def normal(self) -> NDArray[np.float64]:
        """float64 (3,) unit normal pointing from the plane toward the camera."""
    @property
    def offset(self) -> float:
        """``|b|``: camera-to-plane distance in the units of the points."""
    @property
    def inliers(self) -> NDArray[np.bool_]:
        """bool (N,): within the inlier distance of the final plane."""
    @property
    def num_inliers(self) -> int:
        """Number of inliers."""
    @property
    def residual_rms(self) -> float:
        """Weighted RMS point-to-plane distance of the inliers (units of the points)."""
    @property
    def normal_angle_deg(self) -> float:
        """Angle between the normal and the expected up direction, degrees."""
    @property
    def reference_length(self) -> float:
        """Median point range; the relative tolerances scale with it."""
    @property
    def ok(self) -> bool:
        """Whether every acceptance test passed."""
    @property
    def reason(self) -> str:
        """``"ok"`` or the first failed test."""

def fit_ground_plane(
    points: NDArray[np.float64],
    weights: NDArray[np.float64] | None = None,
    *,
    inlier_threshold_rel: float = 0.02,
    min_inliers: int = 200,
    up: tuple[float, float, float] | list[float] = ...,
    max_normal_angle_deg: float = 15.0,
    max_residual_rel: float = 0.01,
    max_iterations: int = 1000,
    confidence: float = 0.999,
    seed: int = 0,
) -> GroundPlane:
    """RANSAC + confidence-weighted PCA ground plane of float64 (N, 3) camera-frame points.

    ``weights``: float64 (N,) >= 0 (confidence; 0 = ignored); ``up``: expected vertical in the
    camera frame (default +y). Tolerances are fractions of the median point range (scale-free):
    ``ok`` needs ``min_inliers`` inliers, normal within ``max_normal_angle_deg`` of ``up`` and
    weighted RMS residual <= ``max_residual_rel``. GIL released.
    """

def scale_from_ground(
    plane: GroundPlane, camera_height_m: float, *, scale_min: float = 0.05, scale_max: float = 20.0
) -> float | None:
    """``h_cam / |b|`` (eq. height_scale) if the plane is ok and the scale in [scale_min, scale_max]."""

def initial_scale(scales: Sequence[float | None], *, min_frames: int = 3) -> float | None:
    """``s0`` = median of the valid scales (eq. initial_scale); None if fewer than ``min_frames``."""

def filter_correspondences(
    gamma: NDArray[np.float64],
    conf_prev: NDArray[np.float64],
    conf_cur: NDArray[np.float64],
    *,
    tau_sem: float = 0.65,
    tau_geo: float = 0.10,
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """(keep bool (N,), weights float64 (N,)) of eqs. app_semantic_filtering, app_matching_weight.

    keep = ``gamma >= tau_sem`` and both confidences ``>= tau_geo``; weight =
    ``min(conf_prev, conf_cur) * gamma`` where kept, else 0. Inputs float64 (N,).
    """

def align_trajectory(
    est_positions: NDArray[np.float64], gt_positions: NDArray[np.float64], *, with_scale: bool = True
) -> Sim3:
    """Least-squares ``S`` with ``gt ≈ S(est)`` for float64 (N, 3) positions (Sim(3) or SE(3))."""

def ate_rmse(
    est_positions: NDArray[np.float64], gt_positions: NDArray[np.float64], *, with_scale: bool = True
) -> float:
    """ATE RMSE (metres) of float64 (N, 3) positions after the ``align_trajectory`` alignment."""

def rte_rmse(
    est_poses: Sequence[Sim3],
    gt_poses: Sequence[Sim3],
    *,
    delta: int = 1,
    align: bool = True,
    with_scale: bool = True,
) -> float:
    """Translational RTE RMSE (metres) over pose pairs (i, i + delta), poses ``T_cam_to_world``.

    With ``align`` the estimate is first mapped by the position alignment of ``ate_rmse``; a
    pair's error is ``|R_est,i^T (p_est,i+d - p_est,i) - R_gt,i^T (p_gt,i+d - p_gt,i)|``.
    """

# ---- descriptor ---------------------------------------------------------------------------

DESCRIPTOR_DIM: int
"""Length of one ``dense_descriptor`` vector."""

def dense_descriptor(rgb: NDArray[np.uint8], stride: int = 1, radius: int = 4) -> NDArray[np.float32]:
    """Dense colour + texture descriptor (embedded stand-in for CleanDIFT); GIL released.

    ``rgb`` uint8 (H, W, 3) -> float32 (ceil(H/stride), ceil(W/stride), DESCRIPTOR_DIM), each
    vector L2-normalised; cell (i, j) describes pixel (min(i*stride + stride//2, H-1),
    min(j*stride + stride//2, W-1)); ``radius`` is the fine window half-size in pixels.
    """

# ---- mapping ------------------------------------------------------------------------------
# Global cells: (row, col) = (round(z / r), round(x / r)) of world (x, z) metres, r = resolution.

@final
class LocalWindow:
    """A fixed-size world-aligned map window (row from z, column from x).

    Window cell ``(i, j)`` is global cell ``origin_cell + (i, j)``; cell ``(size // 2, size // 2)``
    is the global cell of the requested centre (eq. gtm_project_app snapped to the global grid).
    Layers are new arrays of shape (size, size); cells never observed are unknown (all zero).
    """

    @property
    def size(self) -> int:
        """Side in cells."""
    @property
    def origin_cell(self) -> tuple[int, int]:
        """Global cell of window cell (0, 0)."""
    @property
    def resolution_m(self) -> float:
        """Cell side in metres."""
    @property
    def traversability(self) -> NDArray[np.float32]:
        """float32: confidence-weighted count of ground-supported points."""
    @property
    def occupancy_logodds(self) -> NDArray[np.float32]:
        """float32: occupancy log-odds (eq. log_odds_update)."""
    @property
    def occupied(self) -> NDArray[np.bool_]:
        """bool: log-odds above the map's ``occ_threshold_logodds`` (0 by default)."""
    @property
    def navigable(self) -> NDArray[np.bool_]:
        """bool: traversability evidence and not occupied."""
    @property
    def known(self) -> NDArray[np.bool_]:
        """bool: observed at least once (False = unknown)."""
    @property
    def count(self) -> NDArray[np.uint32]:
        """uint32: frames that observed the cell."""
    @property
    def value(self) -> NDArray[np.float32]:
        """float32: fused semantic value."""
    @property
    def value_confidence(self) -> NDArray[np.float32]:
        """float32: accumulated confidence of the value."""
    @property
    def features(self) -> NDArray[np.float32] | None:
        """float32 (size, size, D) unit features, or None if taken without features."""
    def world_to_window(self, x: float, z: float) -> tuple[int, int] | None:
        """Window cell of world (x, z) metres, or None outside the window."""
    def window_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, z) metres of a window cell centre (eq. gtm_unproject_app)."""
    def world_to_window_float(self, x: float, z: float) -> tuple[float, float]:
        """Fractional window (row, col) of world (x, z) metres (cell centres are whole numbers);
        not bounded to the window."""
    def window_to_world_array(self, cells: NDArray[np.int64]) -> NDArray[np.float64]:
        """float64 (N, 2) world (x, z) metres of the centres of int64 (N, 2) window cells (row,
        col), as ``np.argwhere`` gives them; not bounded to the window."""

def blake3_hex(data: bytes) -> str:
    """Hex BLAKE3-256 of ``data`` (64 lowercase hex digits): the content address of map tiles and
    of every blob in the checkpoint store. GIL released for inputs of 256 KiB or more."""

@final
class GlobalMap:
    """Unbounded world-aligned Global Top-Down Map in square tiles allocated on demand.

    Layers per cell: traversability evidence, occupancy log-odds with decay ``lambda_occ``,
    explored flag, observation count, semantic value with confidence, D-dim unit feature with
    confidence. Its settings are a ``MapParams``; height bands are metres above the
    ``floor_y`` given with each frame.
    """

    def __new__(cls, params: MapParams) -> GlobalMap:
        """An empty map with ``params`` (built by ``graph.config.MappingConfig.map_params()``)."""
    @property
    def params(self) -> MapParams:
        """The parameters the map was made with."""
    @property
    def resolution_m(self) -> float:
        """Cell side in metres."""
    @property
    def tile_size(self) -> int:
        """Tile side in cells."""
    @property
    def feature_dim(self) -> int:
        """Dimension D of the semantic feature layer (0 = none)."""
    @property
    def tile_count(self) -> int:
        """Allocated tiles."""
    @property
    def bounds(self) -> tuple[float, float, float, float] | None:
        """``(min_x, min_z, max_x, max_z)`` metres covered by tiles, None when empty."""
    def integrate(
        self,
        points_world: NDArray[np.float32] | NDArray[np.float64],
        confidence: NDArray[np.float32] | NDArray[np.float64],
        floor_y: float,
        values: NDArray[np.float32] | NDArray[np.float64] | None = None,
        features: NDArray[np.float32] | NDArray[np.float64] | None = None,
    ) -> IntegrateStats:
        """Fuses one frame of world points (N, 3) (y up, metres) with confidences (N,) >= 0.

        Points with ``|y - floor_y| <= ground_tolerance_m`` add traversability evidence, points
        with ``obstacle_min_m <= y - floor_y <= obstacle_max_m`` occupancy log-odds; every
        observed cell gets ``l = lambda_occ l + l_obs``, count + 1, explored. ``values`` (N,)
        and ``features`` (N, D) are fused by confidence (features re-normalised). float32 is read
        without a copy. Returns its ``IntegrateStats`` (``cells_freed`` is 0 here): a band point
        whose cell lies beyond ``2**30`` cells from the origin is dropped and counted (never
        placed). NaN or empty input raises. GIL released; Ctrl-C interrupts long calls
        (KeyboardInterrupt).
        """
    def integrate_pixels(
        self,
        points_world: NDArray[np.float32] | NDArray[np.float64],
        confidence: NDArray[np.float32] | NDArray[np.float64],
        select: NDArray[np.bool_],
        floor_y: float,
        values: NDArray[np.float32] | NDArray[np.float64] | None = None,
        value_confidence: NDArray[np.float32] | NDArray[np.float64] | None = None,
        floor: NDArray[np.bool_] | None = None,
        floor_disk: tuple[float, float, int, float] | None = None,
        ray_origin: tuple[float, float, float] | None = None,
        range_sigma_rel: float = 0.0,
    ) -> IntegrateStats:
        """Selects and fuses one frame given on its pixel grid.

        ``points_world`` (..., 3) world frame (y up, metres; NaN allowed where not selected),
        ``confidence`` (...) >= 0 and ``select`` (...) bool share the pixel grid (e.g. (H, W)).
        The selected pixels are fused in row-major order, exactly as ``integrate`` of
        ``points_world[select]``. With ``values``, ``value_confidence`` (...) and ``floor`` (...)
        bool (all three or none), floor pixels carry their value with weight
        ``max(confidence * value_confidence, 1e-3)``, the other selected pixels value 0 with weight
        ``max(confidence, 1e-3)``. ``floor_disk = (center_x_m, center_z_m, radius_cells,
        confidence)`` then adds one floor point at ``floor_y`` on each cell centre ``(a, b)`` cells
        from the centre with ``a^2 + b^2 <= radius_cells^2`` (a along x outer, b along z inner),
        value 0. With ``ray_origin`` (the camera centre's world x, y, z) every selected band point
        ends a free-space ray: the cells a 2-D line from the origin's cell crosses before
        ``(1 - free_margin_rel) * range - 1`` cells where the ray (falling linearly from the
        camera's height to its lowest hit in the end cell) runs at most ``free_max_height_m``
        above ``floor_y``, with no obstacle hit this frame, get
        ``-occ_miss_logodds * min(1, weight)`` in the decayed log-odds update (clamped to
        ``[-occ_free_clamp, occ_clamp]``), their other layers untouched; the disk casts none.
        With ``ray_origin`` and ``range_sigma_rel`` = s in (0, 0.3] (the relative standard
        deviation of the frame's range error), each obstacle hit of weight ``w = min(1, weight)``
        at range r is evidence against a surface along its ray from 1.32 to 3 sigma (sigma = s r)
        on both sides of the hit: a cell u sigmas away takes ``w * min(1, -g(u))``, g = 1 - u^2 /
        1.7456 the normal-vs-uniform log-likelihood ratio scaled to 1 at the hit; per cell the
        frame keeps its rays' largest share against; a cell no point of the frame hit takes
        ``-max(occ_miss_logodds * ray weight, occ_hit_logodds * share against)`` (rust_tools/README.md).
        Returns its ``IntegrateStats``. GIL released.
        """
    def mark_blocked_motion(
        self,
        start_xz: tuple[float, float],
        yaw_rad: float,
        *,
        near_m: float,
        far_m: float,
        half_width_m: float,
        logodds: float,
    ) -> int:
        """Occupancy evidence ahead of a forward motion that did not move; returns cells marked.

        Yaw: Habitat, about +y, yaw 0 faces -z. The strip of half-width ``half_width_m`` from
        ``near_m`` to ``far_m`` ahead of ``start_xz`` gets ``logodds``; semantics untouched. A
        strip whose bounding box exceeds ``2**20`` cells, or outside the map's extent, raises.
        No defaults: the agent passes ``graph.config.MappingConfig``'s ``blocked_motion_*``.
        """
    def attenuate_semantics(self, factor: float) -> None:
        """Multiplies value and the semantic confidences by ``factor`` in [0, 1]."""
    def local_window(
        self, center_xz: tuple[float, float], size: int, with_features: bool = False
    ) -> LocalWindow:
        """The size x size window centred on the cell of ``center_xz`` (world metres); the agent's
        ``size`` is ``MappingConfig.local_window_cells``."""
    def world_to_cell(self, x: float, z: float) -> tuple[int, int]:
        """Global cell ``(round(z / r), round(x / r))``; raises beyond ``2**30`` cells."""
    def cell_to_world(self, row: int, col: int) -> tuple[float, float]:
        """World (x, z) metres of a global cell centre."""
    def snapshot_changed(self) -> list[tuple[tuple[int, int], str, bytes]]:
        """Tiles changed since the last call: ``[(tile key, blake3 hex, bytes)]``, sorted.

        Bytes: little-endian tile layout version 1 (magic "LGTM", u16 version, u16 T, u16 D,
        u16 0, i32 tile_row, i32 tile_col, then f32 trav, f32 occ, u8 explored, u32 count,
        f32 value, f32 value_conf, f32 feature_conf, f32 feature (T*T*D), each row-major).
        """
    def snapshot_all(self) -> list[tuple[tuple[int, int], str, bytes]]:
        """Every tile as ``(key, blake3 hex, bytes)``, sorted by key."""
    def restore(self, tiles: Sequence[tuple[tuple[int, int], str, bytes]], replace: bool = True) -> None:
        """Restores tiles (all of a snapshot gives a bit-identical map); SnapshotError if corrupt."""
    def plan(
        self,
        agent_xz: tuple[float, float],
        yaw_rad: float,
        params: PlanParams,
        previous: tuple[tuple[float, float], bool] | None = None,
        history: Sequence[tuple[tuple[float, float], tuple[float, float]]] = ...,
        *,
        with_grids: bool = False,
    ) -> PlanOutcome:
        """``plan_step`` on the ``params.window_cells`` window around the agent, without copying
        features; the cell size is the map's.

        SLIC reads the features from the tiles for the region's bounding box only; window
        buffers are reused across calls. The ``PlanOutcome`` of ``plan_step``, but its (S, S)
        arrays region / labels / distance_m are None unless ``with_grids``. GIL released.
        """

@final
class PlanParams:
    """Every setting of one planning step (``plan_step``, ``GlobalMap.plan``) but the cell size,
    which the window or map owns. Built by ``graph.config.MappingConfig.plan_params()``, where the
    defaults live; frozen, compared by value; ``replace`` gives a changed copy."""

    def __new__(
        cls,
        *,
        window_cells: int,
        d_safe_m: float,
        snap_radius_m: float,
        slic_step_cells: int,
        slic_lambda1: float,
        slic_lambda2: float,
        slic_iterations: int,
        a_min_cells: int,
        d_wp_m: float,
        d_cyc_pos_m: float,
        d_cyc_wp_m: float,
        hysteresis_margin: float,
        horizon_m: float,
        turn_tolerance_deg: float,
    ) -> PlanParams: ...
    def replace(
        self,
        *,
        window_cells: int | None = None,
        d_safe_m: float | None = None,
        snap_radius_m: float | None = None,
        slic_step_cells: int | None = None,
        slic_lambda1: float | None = None,
        slic_lambda2: float | None = None,
        slic_iterations: int | None = None,
        a_min_cells: int | None = None,
        d_wp_m: float | None = None,
        d_cyc_pos_m: float | None = None,
        d_cyc_wp_m: float | None = None,
        hysteresis_margin: float | None = None,
        horizon_m: float | None = None,
        turn_tolerance_deg: float | None = None,
    ) -> PlanParams:
        """A copy with the given settings changed."""
    @property
    def window_cells(self) -> int:
        """Side in cells of the window ``GlobalMap.plan`` takes around the agent, in [1, 8192]."""
    @property
    def d_safe_m(self) -> float:
        """``d_safe`` of eq. feasible_region, metres."""
    @property
    def snap_radius_m(self) -> float:
        """How far the region seed may move off an unsafe agent cell, metres."""
    @property
    def slic_step_cells(self) -> int:
        """SLIC grid step S, cells."""
    @property
    def slic_lambda1(self) -> float:
        """SLIC weight of the value term."""
    @property
    def slic_lambda2(self) -> float:
        """SLIC weight of the feature term."""
    @property
    def slic_iterations(self) -> int:
        """SLIC assignment / update rounds (<= 100)."""
    @property
    def a_min_cells(self) -> int:
        """Smallest SLIC component kept, cells."""
    @property
    def d_wp_m(self) -> float:
        """A waypoint closer than this is reached, metres."""
    @property
    def d_cyc_pos_m(self) -> float:
        """Loop suppression: same decision state within this distance, metres."""
    @property
    def d_cyc_wp_m(self) -> float:
        """Loop suppression: same waypoint within this distance, metres."""
    @property
    def hysteresis_margin(self) -> float:
        """The previous waypoint is kept while its score is at least the best minus this."""
    @property
    def horizon_m(self) -> float:
        """Length of the descent path to the short-term goal, metres."""
    @property
    def turn_tolerance_deg(self) -> float:
        """Controller heading tolerance for FORWARD, degrees."""

@final
class MapParams:
    """Every setting of a ``GlobalMap`` (the log-odds upper clamp is the core's). Built by
    ``graph.config.MappingConfig.map_params()``, where the defaults live; frozen, compared by value;
    ``replace`` gives a changed copy."""

    def __new__(
        cls,
        *,
        resolution_m: float,
        tile_size: int,
        feature_dim: int,
        lambda_occ: float,
        ground_tolerance_m: float,
        obstacle_min_m: float,
        obstacle_max_m: float,
        occ_hit_logodds: float,
        occ_miss_logodds: float,
        occ_free_clamp: float,
        free_margin_rel: float,
        free_max_height_m: float,
        occ_threshold_logodds: float,
    ) -> MapParams: ...
    def replace(
        self,
        *,
        resolution_m: float | None = None,
        tile_size: int | None = None,
        feature_dim: int | None = None,
        lambda_occ: float | None = None,
        ground_tolerance_m: float | None = None,
        obstacle_min_m: float | None = None,
        obstacle_max_m: float | None = None,
        occ_hit_logodds: float | None = None,
        occ_miss_logodds: float | None = None,
        occ_free_clamp: float | None = None,
        free_margin_rel: float | None = None,
        free_max_height_m: float | None = None,
        occ_threshold_logodds: float | None = None,
    ) -> MapParams:
        """A copy with the given settings changed."""
    @property
    def resolution_m(self) -> float:
        """Cell side, metres."""
    @property
    def tile_size(self) -> int:
        """Tile side, cells."""
    @property
    def feature_dim(self) -> int:
        """Dimension D of the semantic feature layer (0 = none)."""
    @property
    def lambda_occ(self) -> float:
        """Occupancy decay of eq. log_odds_update, in (0, 1]."""
    @property
    def ground_tolerance_m(self) -> float:
        """Ground band: ``|y - floor_y|`` at most this, metres."""
    @property
    def obstacle_min_m(self) -> float:
        """Obstacle band bottom above the floor, metres."""
    @property
    def obstacle_max_m(self) -> float:
        """Obstacle band top above the floor, metres."""
    @property
    def occ_hit_logodds(self) -> float:
        """Log-odds of one confident obstacle observation."""
    @property
    def occ_miss_logodds(self) -> float:
        """Log-odds removed per unit ray weight from a crossed cell."""
    @property
    def occ_free_clamp(self) -> float:
        """Lower clamp magnitude of the log-odds."""
    @property
    def free_margin_rel(self) -> float:
        """Share of a ray's range before its hit left uncleared."""
    @property
    def free_max_height_m(self) -> float:
        """A ray clears only where it runs at most this high above the floor, metres."""
    @property
    def occ_threshold_logodds(self) -> float:
        """A cell is occupied above these log-odds (>= 0)."""

@final
class IntegrateStats:
    """What one frame's fusion did (``GlobalMap.integrate``, ``GlobalMap.integrate_pixels``)."""

    @property
    def points_ground(self) -> int:
        """Points in the ground band (traversability evidence)."""
    @property
    def points_obstacle(self) -> int:
        """Points in the obstacle band (occupancy evidence)."""
    @property
    def points_ignored(self) -> int:
        """Points in neither band."""
    @property
    def points_out_of_range(self) -> int:
        """Band points beyond the map's extent: dropped, never placed."""
    @property
    def cells_updated(self) -> int:
        """Cells observed by the frame."""
    @property
    def cells_freed(self) -> int:
        """Cells given free-space evidence by the frame's rays."""
    def as_dict(self) -> dict[str, int]:
        """The six counts by name, in this order."""

@final
class Selection:
    """What a waypoint selection chose (``select_waypoint``, ``PlanOutcome.selection``)."""

    @property
    def xz(self) -> tuple[float, float] | None:
        """Chosen waypoint, world (x, z) metres, or None."""
    @property
    def index(self) -> int | None:
        """Index of the chosen candidate (None when the previous waypoint was kept, or none)."""
    @property
    def score(self) -> float | None:
        """Score J of the chosen waypoint."""
    @property
    def reason(self) -> str:
        """Why: "kept_previous" | "best" | "fallback" | "no_candidate"."""
    @property
    def suppressed(self) -> int:
        """Candidates removed as loop repeats."""
    @property
    def previous_reached(self) -> bool:
        """Whether the previous waypoint was reached (distance <= d_wp)."""

@final
class PlanOutcome:
    """One planning step's result on an (S, S) window (``plan_step``, ``GlobalMap.plan``).

    Window cells are (row, col) of the window the step ran on; the (S, S) arrays are new copies
    on each access, None when the step was asked for no grids.
    """

    @property
    def region(self) -> NDArray[np.bool_] | None:
        """bool (S, S): the safe reachable region (eq. feasible_region)."""
    @property
    def region_area(self) -> int:
        """Cells in the region."""
    @property
    def region_seed(self) -> tuple[int, int] | None:
        """Window cell the region grew from (the agent's, or the nearest safe one)."""
    @property
    def labels(self) -> NDArray[np.int32] | None:
        """int32 (S, S): SLIC component of each cell, -1 outside every kept one."""
    @property
    def candidates(self) -> list[tuple[tuple[float, float], float]]:
        """``[((x, z), score)]`` world metres, in label order."""
    @property
    def selection(self) -> Selection:
        """The waypoint selection."""
    @property
    def waypoint_cell(self) -> tuple[int, int] | None:
        """Window cell of the chosen waypoint."""
    @property
    def waypoint_distance_m(self) -> float | None:
        """Geodesic distance from the agent to the waypoint, metres (None if not reached)."""
    @property
    def distance_m(self) -> NDArray[np.float32] | None:
        """float32 (S, S) metres to the waypoint, +inf outside the region or past the early exit;
        None without a waypoint."""
    @property
    def fmm_settled(self) -> int:
        """Cells the Fast Marching front settled."""
    @property
    def goal_cell(self) -> tuple[int, int] | None:
        """Window cell of the short-term goal."""
    @property
    def goal_xz(self) -> tuple[float, float] | None:
        """World (x, z) metres of the short-term goal."""
    @property
    def path_length_m(self) -> float:
        """Length of the descent path to the short-term goal, metres."""
    @property
    def action(self) -> str | None:
        """The command: "FORWARD" | "TURN_LEFT" | "TURN_RIGHT", or None without a short-term goal."""
    @property
    def heading_error_rad(self) -> float:
        """Heading error towards the short-term goal, radians (Habitat yaw, positive = left)."""
    @property
    def stage_ms(self) -> dict[str, float]:
        """Milliseconds per stage: region, slic, select, fmm, goal."""

# ---- planning -----------------------------------------------------------------------------

def fmm_distance(
    traversible: NDArray[np.bool_],
    sources: NDArray[np.bool_],
    resolution_m: float,
    *,
    order: int = 2,
    stop_at: tuple[int, int] | None = None,
    max_distance_m: float | None = None,
) -> NDArray[np.float32]:
    """Geodesic distance in metres from ``sources`` through ``traversible`` (Fast Marching).

    ``traversible``, ``sources``: bool (H, W) map grids (row from z, column from x). Returns
    float32 (H, W) metres, ``+inf`` where unreachable or not settled before an early exit.
    Source cells are at 0 even when not traversable. ``order``: upwind difference order, 1 or 2
    (as scikit-fmm). ``stop_at=(row, col)``: stop once that cell is settled.
    ``max_distance_m``: stop once the front passes that distance.
    """

def safe_region(
    navigable: NDArray[np.bool_],
    occupied: NDArray[np.bool_],
    agent_cell: tuple[int, int],
    *,
    d_safe_m: float,
    resolution_m: float,
    snap_radius_m: float,
) -> tuple[NDArray[np.bool_], tuple[int, int] | None]:
    """Safe reachable region (eq. feasible_region) and its seed cell.

    navigable and not occupied and farther than ``d_safe_m`` from every occupied cell (exact
    Euclidean distance transform), the 4-connected component of ``agent_cell`` (or of the
    nearest safe cell within ``snap_radius_m`` when the agent's own cell is not safe). No
    defaults: callers pass ``MappingConfig.d_safe_m`` / ``snap_radius_m`` and the map's cell size.
    """

def frontiers(region: NDArray[np.bool_], known: NDArray[np.bool_]) -> NDArray[np.bool_]:
    """bool (H, W): region cells with a 4-neighbour that is unknown."""

def semantic_slic(
    region: NDArray[np.bool_],
    value: NDArray[np.float32],
    params: PlanParams,
    features: NDArray[np.float32] | None = None,
) -> tuple[NDArray[np.int32], list[tuple[tuple[int, int], float, int]]]:
    """Semantic SLIC candidates (eq. semantic_slic_app): ``(labels, [(cell, J, area)])``.

    With ``params.slic_step_cells`` S, ``slic_lambda1``, ``slic_lambda2``, ``slic_iterations``
    and ``a_min_cells``: d = spatial (cells) + lambda1 |dV| + lambda2 (1 - cos F); clusters
    intersected with the region, split into 8-connected components, those under ``a_min_cells``
    dropped; labels int32 (H, W) index the kept components (-1 elsewhere); the cell is the
    component cell nearest its centroid; J is the mean value (eq. new_waypoint_best).
    ``features``: (H, W, D) unit vectors. ``slic_iterations`` <= 100 and ``slic_step_cells`` <=
    65536; Ctrl-C interrupts (KeyboardInterrupt).
    """

def select_waypoint(
    candidates: Sequence[tuple[tuple[float, float], float]],
    agent_xz: tuple[float, float],
    params: PlanParams,
    previous: tuple[tuple[float, float], float | None, bool, bool] | None = None,
    history: Sequence[tuple[tuple[float, float], tuple[float, float]]] = ...,
) -> Selection:
    """Waypoint selection with hysteresis and loop suppression (world (x, z) metres), with
    ``params.d_wp_m``, ``d_cyc_pos_m``, ``d_cyc_wp_m`` and ``hysteresis_margin``.

    ``previous``: ``((x, z), updated score or None, reachable, failed)``; ``history``:
    ``[(agent xz, waypoint xz)]``.
    """

def short_term_goal(
    distance: NDArray[np.float32], start_cell: tuple[int, int], horizon_cells: float
) -> tuple[tuple[int, int], float] | None:
    """Steepest descent of a distance field for ``horizon_cells``: (goal cell, path cells)."""

def discrete_action(
    agent_xz: tuple[float, float], yaw_rad: float, goal_xz: tuple[float, float], tolerance_deg: float
) -> tuple[str, float]:
    """("FORWARD" | "TURN_LEFT" | "TURN_RIGHT", heading error rad); Habitat yaw, positive = left.
    ``tolerance_deg``: the agent's is ``MappingConfig.turn_tolerance_deg`` (no default here)."""

def plan_step(
    window: LocalWindow,
    agent_xz: tuple[float, float],
    yaw_rad: float,
    params: PlanParams,
    previous: tuple[tuple[float, float], bool] | None = None,
    history: Sequence[tuple[tuple[float, float], tuple[float, float]]] = ...,
) -> PlanOutcome:
    """One planning step on a window: region, SLIC, selection, FMM (early exit), goal, action.

    ``params``: every setting but the cell size, which is the window's (``params.window_cells`` is
    not used: the window has its size). ``previous``: ``((x, z), failed)``; ``history``:
    ``[(agent xz, waypoint xz)]``. GIL released.
    """
