//! Bindings of `crate::geometry`: `Sim3`, registration, the pinhole camera, reprojection,
//! ground plane and scale, correspondence filtering and trajectory metrics.

use nalgebra::{Matrix4, Vector3};
use numpy::ndarray::{Array1, Array2, Ix2, Ix3, IxDyn};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayDyn};
use pyo3::prelude::*;

use crate::error::ToolError;
use crate::geometry::{self, GroundParams, PinholeCamera, RansacParams, Sim3};
use crate::py::arrays::{points_arg, read_f32, read_f64, vector_arg};

/// A similarity transform `x' = s R x + t` (paper eq. sim3_action_app).
#[pyclass(name = "Sim3", module = "rust_tools._core", frozen)]
#[derive(Clone)]
pub struct PySim3 {
    pub inner: Sim3,
}

impl From<Sim3> for PySim3 {
    fn from(inner: Sim3) -> Self {
        Self { inner }
    }
}

fn mat_to_py<'py, const R: usize, const C: usize>(
    py: Python<'py>,
    m: &nalgebra::SMatrix<f64, R, C>,
) -> Bound<'py, PyArray2<f64>> {
    Array2::from_shape_fn((R, C), |(i, j)| m[(i, j)]).into_pyarray(py)
}

fn vec3_to_py<'py>(py: Python<'py>, v: &Vector3<f64>) -> Bound<'py, PyArray1<f64>> {
    Array1::from_iter(v.iter().copied()).into_pyarray(py)
}

#[pymethods]
impl PySim3 {
    /// `Sim3(scale=1.0, quat_xyzw=(0, 0, 0, 1), translation=(0, 0, 0))`.
    #[new]
    #[pyo3(signature = (scale = 1.0, quat_xyzw = [0.0, 0.0, 0.0, 1.0], translation = [0.0, 0.0, 0.0]))]
    fn new(scale: f64, quat_xyzw: [f64; 4], translation: [f64; 3]) -> PyResult<Self> {
        Ok(Sim3::from_params(scale, quat_xyzw, translation)?.into())
    }

    /// The identity transform.
    #[staticmethod]
    fn identity() -> Self {
        Sim3::identity().into()
    }

    /// Parses a 4x4 homogeneous matrix `[[sR, t], [0, 0, 0, 1]]`.
    #[staticmethod]
    #[pyo3(signature = (matrix, tol = 1e-6))]
    fn from_matrix(matrix: &Bound<'_, PyAny>, tol: f64) -> PyResult<Self> {
        let a = read_f64::<Ix2>("matrix", "(4, 4)", matrix)?;
        let a = a.view();
        if a.shape() != [4, 4] {
            return Err(ToolError::shape(format!("matrix must be 4x4, got {:?}", a.shape())).into());
        }
        let m = Matrix4::from_fn(|r, c| a[[r, c]]);
        Ok(Sim3::from_matrix(&m, tol)?.into())
    }

    /// The exponential of `xi = [omega (3), upsilon (3), sigma]` (float64 (7,)): rotation
    /// vector in radians, translational part, log-scale; `s = e^sigma`, `R = exp(omega^)`,
    /// `t = W(omega, sigma) upsilon`. With `sigma = 0` it is the SE(3) exponential.
    #[staticmethod]
    fn exp(xi: &Bound<'_, PyAny>) -> PyResult<Self> {
        let v = vector_arg("xi", xi)?;
        let xi: [f64; 7] = v
            .as_slice()
            .try_into()
            .map_err(|_| ToolError::shape(format!("xi must have shape (7,), got ({},)", v.len())))?;
        Ok(Sim3::exp(xi)?.into())
    }

    /// Scale factor `s > 0`.
    #[getter]
    fn scale(&self) -> f64 {
        self.inner.scale
    }

    /// Rotation `R` as a float64 (3, 3) array.
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, self.inner.rotation.matrix())
    }

    /// Translation `t` as a float64 (3,) array, in the target frame.
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3_to_py(py, &self.inner.translation)
    }

    /// Quaternion `[x, y, z, w]` of `R` with `w >= 0`.
    #[getter]
    fn quat_xyzw(&self) -> [f64; 4] {
        self.inner.to_params().1
    }

    /// The 4x4 homogeneous matrix `[[sR, t], [0, 0, 0, 1]]` (float64).
    fn matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.matrix())
    }

    /// `(scale, [qx, qy, qz, qw], [tx, ty, tz])`: 8 numbers, the checkpointed form.
    fn to_params(&self) -> (f64, [f64; 4], [f64; 3]) {
        self.inner.to_params()
    }

    /// The logarithm `[omega (3), upsilon (3), sigma]` as float64 (7,), `|omega| <= pi`;
    /// `Sim3.exp(T.log())` gives `T` back.
    fn log<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(self.inner.log()).into_pyarray(py)
    }

    /// Whether the scale is 1 within `tol`, i.e. the transform is a rigid SE(3) one.
    #[pyo3(signature = (tol = 1e-9))]
    fn is_rigid(&self, tol: f64) -> bool {
        self.inner.is_rigid(tol)
    }

    /// Applies `s R x + t` to float64 points of shape (N, 3); returns (N, 3).
    fn apply<'py>(&self, py: Python<'py>, points: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts = points_arg("points", points)?;
        let mut out = Array2::<f64>::zeros((pts.len(), 3));
        for (i, p) in pts.iter().enumerate() {
            let q = self.inner.apply(p);
            out[[i, 0]] = q.x;
            out[[i, 1]] = q.y;
            out[[i, 2]] = q.z;
        }
        Ok(out.into_pyarray(py))
    }

    /// The inverse transform.
    fn inverse(&self) -> Self {
        self.inner.inverse().into()
    }

    /// `a @ b` is the composition `a ∘ b` (apply `b` first).
    fn __matmul__(&self, other: &PySim3) -> Self {
        self.inner.compose(&other.inner).into()
    }

    /// Pickle support: rebuilt from `to_params()` (the quaternion is renormalised).
    #[allow(clippy::type_complexity)]
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (f64, [f64; 4], [f64; 3]))> {
        Ok((slf.get_type().into_any(), slf.get().inner.to_params()))
    }

    fn __repr__(&self) -> String {
        let (s, q, t) = self.inner.to_params();
        format!(
            "Sim3(scale={s:.6}, quat_xyzw=[{:.6}, {:.6}, {:.6}, {:.6}], translation=[{:.6}, {:.6}, {:.6}])",
            q[0], q[1], q[2], q[3], t[0], t[1], t[2]
        )
    }
}

/// `T_cam_to_world = T_body_to_world ∘ T_cam_to_body` (paper eq. camera_pose_app).
#[pyfunction]
#[allow(non_snake_case)]
fn camera_to_world(T_body_to_world: &PySim3, T_cam_to_body: &PySim3) -> PySim3 {
    geometry::camera_to_world(&T_body_to_world.inner, &T_cam_to_body.inner).into()
}

/// `T_prev_cam_to_cur_cam = T_cur_cam_to_world^-1 ∘ T_prev_cam_to_world` (eq. relative_sim3_app).
#[pyfunction]
#[allow(non_snake_case)]
fn relative_camera_pose(T_prev_cam_to_world: &PySim3, T_cur_cam_to_world: &PySim3) -> PySim3 {
    geometry::relative_camera_pose(&T_prev_cam_to_world.inner, &T_cur_cam_to_world.inner).into()
}

fn optional_weights(weights: Option<&Bound<'_, PyAny>>) -> PyResult<Option<Vec<f64>>> {
    weights.map(|w| vector_arg("weights", w)).transpose()
}

/// Weighted Umeyama fit of `dst ≈ s R src + t`; `src`, `dst` float64 (N, 3), `weights` (N,) >= 0.
#[pyfunction]
#[pyo3(signature = (src, dst, weights = None))]
fn umeyama_sim3(
    py: Python<'_>,
    src: &Bound<'_, PyAny>,
    dst: &Bound<'_, PyAny>,
    weights: Option<&Bound<'_, PyAny>>,
) -> PyResult<PySim3> {
    let s = points_arg("src", src)?;
    let d = points_arg("dst", dst)?;
    let w = optional_weights(weights)?;
    let fit = super::detach(py, || geometry::umeyama_sim3(&s, &d, w.as_deref()))?;
    Ok(fit.into())
}

/// The outcome of `ransac_sim3`. When `ok` is False, `reason` says why and `transform` is the
/// best estimate found (identity if none); the caller keeps its previous pose.
#[pyclass(name = "Registration", module = "rust_tools._core", frozen)]
pub struct PyRegistration {
    inner: geometry::Registration,
}

#[pymethods]
impl PyRegistration {
    /// `T_src_to_dst` with `dst ≈ s R src + t`.
    #[getter]
    fn transform(&self) -> PySim3 {
        self.inner.transform.into()
    }
    /// bool (N,): residual below the inlier threshold under `transform` (and weight > 0).
    #[getter]
    fn inliers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        Array1::from_vec(self.inner.inliers.clone()).into_pyarray(py)
    }
    /// Whether the estimate passed every acceptance test.
    #[getter]
    fn ok(&self) -> bool {
        self.inner.ok
    }
    /// `"ok"` or the first failed test in words.
    #[getter]
    fn reason(&self) -> String {
        self.inner.reason.clone()
    }
    /// Number of inliers.
    #[getter]
    fn num_inliers(&self) -> usize {
        self.inner.num_inliers
    }
    /// RMS residual over the inliers in metres (units of `dst`); NaN without inliers.
    #[getter]
    fn rmse_m(&self) -> f64 {
        self.inner.rmse
    }
    /// Minimal samples drawn.
    #[getter]
    fn iterations(&self) -> usize {
        self.inner.iterations
    }
    fn __repr__(&self) -> String {
        format!(
            "Registration(ok={}, reason={:?}, num_inliers={}, rmse_m={:.4}, iterations={})",
            if self.inner.ok { "True" } else { "False" },
            self.inner.reason,
            self.inner.num_inliers,
            self.inner.rmse,
            self.inner.iterations
        )
    }
}

/// Robust Sim(3) registration `dst ≈ s R src + t` (paper eqs. sim3_correspondence,
/// app_robust_sim3, app_scale_constraint).
///
/// `src`, `dst`: float64 (N, 3), corresponding points (previous and current camera frame);
/// `weights`: float64 (N,) >= 0, e.g. `filter_correspondences` weights (zero = ignored).
/// RANSAC on 3-point samples with `inlier_threshold_m` on `|dst - T(src)|` (metres, in the
/// `dst` frame), adaptive to `confidence`, seeded by `seed`; LO refits; then IRLS with a
/// Cauchy loss (scale half the threshold) on the inliers times `weights`. Accepted (`ok`) if
/// at least `min_inliers` inliers remain and `|log s| <= max_log_scale` (None: no bound); a
/// scale outside the bound is reported, never clamped. The GIL is released.
#[pyfunction]
#[pyo3(signature = (
    src, dst, weights = None, *, inlier_threshold_m = 0.10, seed = 0, max_iterations = 10_000,
    confidence = 0.999, max_log_scale = None, min_inliers = 30, refine_iterations = 10
))]
#[allow(clippy::too_many_arguments)]
fn ransac_sim3(
    py: Python<'_>,
    src: &Bound<'_, PyAny>,
    dst: &Bound<'_, PyAny>,
    weights: Option<&Bound<'_, PyAny>>,
    inlier_threshold_m: f64,
    seed: u64,
    max_iterations: usize,
    confidence: f64,
    max_log_scale: Option<f64>,
    min_inliers: usize,
    refine_iterations: usize,
) -> PyResult<PyRegistration> {
    let s = points_arg("src", src)?;
    let d = points_arg("dst", dst)?;
    let w = optional_weights(weights)?;
    let params = RansacParams {
        inlier_threshold: inlier_threshold_m,
        max_iterations,
        confidence,
        max_log_scale: max_log_scale.unwrap_or(f64::INFINITY),
        min_inliers,
        seed,
        refine_iterations,
    };
    let inner = super::detach(py, || geometry::ransac_sim3(&s, &d, w.as_deref(), &params))?;
    Ok(PyRegistration { inner })
}

/// A pinhole camera with square pixels from its horizontal FOV and image size.
///
/// `fx = fy = 0.5 W / tan(hfov / 2)`, `cx = (W - 1) / 2`, `cy = (H - 1) / 2`: integer pixel
/// coordinates `(u, v)` = (column, row) are pixel centres (the OpenGL centre `u + 0.5` of
/// cell `[u, u + 1)`, as Habitat and the MuJoCo renderer rasterise). Points are in the Habitat
/// camera frame: x right, y up, looking along -z; depth is the distance along the optical
/// axis (`-z`) and NaN or `<= 0` marks an invalid pixel.
#[pyclass(name = "PinholeCamera", module = "rust_tools._core", frozen)]
pub struct PyPinholeCamera {
    inner: PinholeCamera,
}

#[pymethods]
impl PyPinholeCamera {
    #[new]
    fn new(hfov_deg: f64, width: usize, height: usize) -> PyResult<Self> {
        Ok(Self { inner: PinholeCamera::from_hfov(hfov_deg, width, height)? })
    }
    /// Image width in pixels.
    #[getter]
    fn width(&self) -> usize {
        self.inner.width
    }
    /// Image height in pixels.
    #[getter]
    fn height(&self) -> usize {
        self.inner.height
    }
    /// Horizontal field of view in degrees.
    #[getter]
    fn hfov_deg(&self) -> f64 {
        self.inner.hfov_deg()
    }
    /// Horizontal focal length in pixels.
    #[getter]
    fn fx(&self) -> f64 {
        self.inner.fx
    }
    /// Vertical focal length in pixels (equal to `fx`).
    #[getter]
    fn fy(&self) -> f64 {
        self.inner.fy
    }
    /// Principal point column `(W - 1) / 2`.
    #[getter]
    fn cx(&self) -> f64 {
        self.inner.cx
    }
    /// Principal point row `(H - 1) / 2`.
    #[getter]
    fn cy(&self) -> f64 {
        self.inner.cy
    }
    /// The intrinsic matrix float64 (3, 3), acting on OpenCV-frame rays (x right, y down,
    /// z forward); the Habitat camera point is `Z diag(1, -1, -1) K^-1 [u, v, 1]`.
    #[getter]
    #[allow(non_snake_case)]
    fn K<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        mat_to_py(py, &self.inner.k())
    }

    /// Back-projects a depth image (eqs. pixel_camera_point_app, pixel_to_world_app).
    ///
    /// `depth`: float32 (H, W) (float64 is converted), distance along the optical axis.
    /// Returns `(points, valid)`: float64 (H, W, 3) points in the camera frame, or in the frame
    /// `T_cam_to_world` maps to when given, NaN at invalid pixels; bool (H, W) validity. With
    /// `flatten=True` the shapes are (H*W, 3) and (H*W,) in row-major pixel order.
    #[pyo3(signature = (depth, T_cam_to_world = None, *, flatten = false))]
    #[allow(non_snake_case, clippy::type_complexity)]
    fn backproject<'py>(
        &self,
        py: Python<'py>,
        depth: &Bound<'py, PyAny>,
        T_cam_to_world: Option<&PySim3>,
        flatten: bool,
    ) -> PyResult<(Bound<'py, PyArrayDyn<f64>>, Bound<'py, PyArrayDyn<bool>>)> {
        let d = read_f32::<Ix2>("depth", "(H, W)", depth)?;
        let view = d.view();
        let t = T_cam_to_world.map(|t| t.inner);
        let cam = self.inner;
        let (pts, valid) = super::detach(py, || cam.backproject_depth(&view, t.as_ref()))?;
        let (h, w) = (cam.height, cam.width);
        let (pts, valid) = if flatten {
            (pts.into_shape_with_order(IxDyn(&[h * w, 3])), valid.into_shape_with_order(IxDyn(&[h * w])))
        } else {
            (pts.into_shape_with_order(IxDyn(&[h, w, 3])), valid.into_shape_with_order(IxDyn(&[h, w])))
        };
        let pts = pts.map_err(|e| ToolError::shape(e.to_string()))?;
        let valid = valid.map_err(|e| ToolError::shape(e.to_string()))?;
        Ok((pts.into_pyarray(py), valid.into_pyarray(py)))
    }

    /// Projects camera-frame points float64 (N, 3). Returns `(uv, depth, valid)`: float64
    /// (N, 2) pixel coordinates `(u, v)` (NaN where depth <= 0), float64 (N,) depth `-z`, and
    /// bool (N,) `depth > 0` and inside the image (`-0.5 <= u < W - 0.5`, same for v).
    #[allow(clippy::type_complexity)]
    fn project<'py>(
        &self,
        py: Python<'py>,
        points: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>)> {
        let pts = points_arg("points", points)?;
        let n = pts.len();
        let mut uv = Array2::<f64>::from_elem((n, 2), f64::NAN);
        let mut depth = Array1::<f64>::zeros(n);
        let mut valid = Array1::<bool>::from_elem(n, false);
        for (i, p) in pts.iter().enumerate() {
            depth[i] = -p.z;
            if let Some((u, v, _)) = self.inner.project_point(p) {
                uv[[i, 0]] = u;
                uv[[i, 1]] = v;
                valid[i] = self.inner.pixel_at(u, v).is_some();
            }
        }
        Ok((uv.into_pyarray(py), depth.into_pyarray(py), valid.into_pyarray(py)))
    }

    /// Pickle support: rebuilt from `(hfov_deg, width, height)`.
    fn __reduce__<'py>(slf: &Bound<'py, Self>) -> PyResult<(Bound<'py, PyAny>, (f64, usize, usize))> {
        let c = slf.get().inner;
        Ok((slf.get_type().into_any(), (c.hfov_deg(), c.width, c.height)))
    }

    fn __repr__(&self) -> String {
        format!(
            "PinholeCamera(hfov_deg={:.4}, width={}, height={})",
            self.inner.hfov_deg(),
            self.inner.width,
            self.inner.height
        )
    }
}

/// Carries one view's depth (and values) into another view of the same camera (the validity
/// mask `M_rep` of eq. image_value_temporal, with `T` from eq. relative_sim3_app).
///
/// `depth_src`, `depth_dst`: float32 (H, W) depths of the source and destination views;
/// `T_src_cam_to_dst_cam`: Sim3 from the source to the destination camera frame; `values`:
/// optional float32 (H, W) or (H, W, C) per-pixel source values. Every valid source pixel is
/// back-projected, transformed, projected and splatted into its nearest destination pixel,
/// the closest sample winning. Returns `(depth, valid, values)`: float32 (H, W) depth of the
/// landed sample along the destination axis (NaN where none landed); bool (H, W) valid = a
/// sample with positive depth landed inside the image and `|Z - depth_dst| <= rel_tol *
/// depth_dst` (occlusion consistency); the carried values (same trailing shape as `values`,
/// 0 where not valid) or None. The GIL is released.
#[pyfunction]
#[pyo3(signature = (camera, depth_src, depth_dst, T_src_cam_to_dst_cam, values = None, *, rel_tol = 0.05))]
#[allow(non_snake_case, clippy::type_complexity)]
fn reproject_depth<'py>(
    py: Python<'py>,
    camera: &PyPinholeCamera,
    depth_src: &Bound<'py, PyAny>,
    depth_dst: &Bound<'py, PyAny>,
    T_src_cam_to_dst_cam: &PySim3,
    values: Option<&Bound<'py, PyAny>>,
    rel_tol: f64,
) -> PyResult<(Bound<'py, PyArray2<f32>>, Bound<'py, PyArray2<bool>>, Option<Bound<'py, PyArrayDyn<f32>>>)> {
    let ds = read_f32::<Ix2>("depth_src", "(H, W)", depth_src)?;
    let dd = read_f32::<Ix2>("depth_dst", "(H, W)", depth_dst)?;
    let vals = values.map(|v| read_f32::<IxDyn>("values", "(H, W) or (H, W, C)", v)).transpose()?;
    let vals3 = match &vals {
        None => None,
        Some(v) => {
            let view = v.view();
            let squeeze = view.ndim() == 2;
            let v3 = match view.ndim() {
                2 => view.insert_axis(numpy::ndarray::Axis(2)).into_dimensionality::<Ix3>(),
                3 => view.into_dimensionality::<Ix3>(),
                _ => {
                    return Err(ToolError::shape(format!(
                        "values must have shape (H, W) or (H, W, C), got {:?}",
                        v.view().shape()
                    ))
                    .into())
                }
            }
            .map_err(|e| ToolError::shape(e.to_string()))?;
            Some((v3, squeeze))
        }
    };
    let (sv, dv) = (ds.view(), dd.view());
    let cam = camera.inner;
    let t = T_src_cam_to_dst_cam.inner;
    let rep =
        super::detach(py, || geometry::reproject(&cam, &sv, &t, &dv, vals3.as_ref().map(|v| &v.0), rel_tol))?;
    let out_vals = match (rep.values, vals3) {
        (Some(v), Some((_, squeeze))) => {
            let shape: Vec<usize> = if squeeze { vec![cam.height, cam.width] } else { v.shape().to_vec() };
            let v = v.into_shape_with_order(IxDyn(&shape)).map_err(|e| ToolError::shape(e.to_string()))?;
            Some(v.into_pyarray(py))
        }
        _ => None,
    };
    Ok((rep.depth.into_pyarray(py), rep.valid.into_pyarray(py), out_vals))
}

/// A fitted ground plane `normal . x + offset = 0` (camera frame) and its acceptance verdict.
#[pyclass(name = "GroundPlane", module = "rust_tools._core", frozen)]
pub struct PyGroundPlane {
    inner: geometry::GroundPlane,
}

#[pymethods]
impl PyGroundPlane {
    /// float64 (3,) unit normal pointing from the plane toward the camera.
    #[getter]
    fn normal<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        vec3_to_py(py, &self.inner.normal)
    }
    /// `|b|`: camera-to-plane distance in the units of the points.
    #[getter]
    fn offset(&self) -> f64 {
        self.inner.offset
    }
    /// bool (N,): within the inlier distance of the final plane.
    #[getter]
    fn inliers<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<bool>> {
        Array1::from_vec(self.inner.inliers.clone()).into_pyarray(py)
    }
    /// Number of inliers.
    #[getter]
    fn num_inliers(&self) -> usize {
        self.inner.num_inliers
    }
    /// Weighted RMS point-to-plane distance of the inliers (units of the points).
    #[getter]
    fn residual_rms(&self) -> f64 {
        self.inner.residual_rms
    }
    /// Angle between the normal and the expected up direction, degrees.
    #[getter]
    fn normal_angle_deg(&self) -> f64 {
        self.inner.normal_angle_deg
    }
    /// Median distance of the points from the camera; the relative tolerances scale with it.
    #[getter]
    fn reference_length(&self) -> f64 {
        self.inner.reference_length
    }
    /// Whether every acceptance test passed.
    #[getter]
    fn ok(&self) -> bool {
        self.inner.ok
    }
    /// `"ok"` or the first failed test.
    #[getter]
    fn reason(&self) -> String {
        self.inner.reason.clone()
    }
    fn __repr__(&self) -> String {
        format!(
            "GroundPlane(ok={}, reason={:?}, offset={:.4}, num_inliers={}, normal_angle_deg={:.2})",
            if self.inner.ok { "True" } else { "False" },
            self.inner.reason,
            self.inner.offset,
            self.inner.num_inliers,
            self.inner.normal_angle_deg
        )
    }
}

/// Fits the ground plane `n . x + b = 0` to candidate ground points (eq. ground_points_app).
///
/// `points`: float64 (N, 3) in the camera frame (Habitat axes), any scale; `weights`: float64
/// (N,) >= 0 (VGGT confidence; zero = ignored). RANSAC (3-point planes whose normal is within
/// `max_normal_angle_deg` of `up`, the expected vertical in the camera frame), then
/// confidence-weighted PCA on the inliers. Distances are relative to the median point range,
/// so the verdict does not depend on the reconstruction's scale: inliers lie within
/// `inlier_threshold_rel` of it, and `ok` needs `min_inliers` inliers, the normal within the
/// angle and a weighted RMS residual below `max_residual_rel` of it. The GIL is released.
#[pyfunction]
#[pyo3(signature = (
    points, weights = None, *, inlier_threshold_rel = 0.02, min_inliers = 200, up = [0.0, 1.0, 0.0],
    max_normal_angle_deg = 15.0, max_residual_rel = 0.01, max_iterations = 1000, confidence = 0.999, seed = 0
))]
#[allow(clippy::too_many_arguments)]
fn fit_ground_plane(
    py: Python<'_>,
    points: &Bound<'_, PyAny>,
    weights: Option<&Bound<'_, PyAny>>,
    inlier_threshold_rel: f64,
    min_inliers: usize,
    up: [f64; 3],
    max_normal_angle_deg: f64,
    max_residual_rel: f64,
    max_iterations: usize,
    confidence: f64,
    seed: u64,
) -> PyResult<PyGroundPlane> {
    let pts = points_arg("points", points)?;
    let w = optional_weights(weights)?;
    let params = GroundParams {
        inlier_threshold_rel,
        min_inliers,
        up: Vector3::from(up),
        max_normal_angle_deg,
        max_residual_rel,
        max_iterations,
        confidence,
        seed,
    };
    let inner = super::detach(py, || geometry::fit_ground_plane(&pts, w.as_deref(), &params))?;
    Ok(PyGroundPlane { inner })
}

/// Per-frame metric scale `h_cam / |b|` (eq. height_scale) of an accepted plane, or None if
/// the plane was rejected or the scale falls outside `[scale_min, scale_max]`.
#[pyfunction]
#[pyo3(signature = (plane, camera_height_m, *, scale_min = 0.05, scale_max = 20.0))]
fn scale_from_ground(
    plane: &PyGroundPlane,
    camera_height_m: f64,
    scale_min: f64,
    scale_max: f64,
) -> PyResult<Option<f64>> {
    Ok(geometry::scale_from_ground(&plane.inner, camera_height_m, scale_min, scale_max)?)
}

/// `s0 = median` of the valid per-frame scales (eq. initial_scale); None, NaN and values
/// `<= 0` are invalid frames. Returns None while fewer than `min_frames` frames are valid.
#[pyfunction]
#[pyo3(signature = (scales, *, min_frames = 3))]
fn initial_scale(scales: Vec<Option<f64>>, min_frames: usize) -> PyResult<Option<f64>> {
    Ok(geometry::initial_scale(&scales, min_frames)?)
}

/// Semantic + geometric correspondence filter and weights (eqs. app_semantic_filtering,
/// app_matching_weight). `gamma`, `conf_prev`, `conf_cur`: float64 (N,) descriptor cosine
/// similarity and the geometric confidences at both ends. Returns `(keep, weights)`: bool (N,)
/// `gamma >= tau_sem` and both confidences `>= tau_geo`; float64 (N,) `min(conf_prev,
/// conf_cur) * gamma` where kept, else 0.
#[pyfunction]
#[pyo3(signature = (gamma, conf_prev, conf_cur, *, tau_sem = 0.65, tau_geo = 0.10))]
#[allow(clippy::type_complexity)]
fn filter_correspondences<'py>(
    py: Python<'py>,
    gamma: &Bound<'py, PyAny>,
    conf_prev: &Bound<'py, PyAny>,
    conf_cur: &Bound<'py, PyAny>,
    tau_sem: f64,
    tau_geo: f64,
) -> PyResult<(Bound<'py, PyArray1<bool>>, Bound<'py, PyArray1<f64>>)> {
    let g = vector_arg("gamma", gamma)?;
    let a = vector_arg("conf_prev", conf_prev)?;
    let b = vector_arg("conf_cur", conf_cur)?;
    let (keep, w) = geometry::filter_correspondences(&g, &a, &b, tau_sem, tau_geo)?;
    Ok((Array1::from_vec(keep).into_pyarray(py), Array1::from_vec(w).into_pyarray(py)))
}

/// The least-squares alignment `S` with `gt ≈ S(est)` of float64 (N, 3) positions (Umeyama;
/// Sim(3) if `with_scale`, else SE(3)); straight trajectories are accepted.
#[pyfunction]
#[pyo3(signature = (est_positions, gt_positions, *, with_scale = true))]
fn align_trajectory(
    est_positions: &Bound<'_, PyAny>,
    gt_positions: &Bound<'_, PyAny>,
    with_scale: bool,
) -> PyResult<PySim3> {
    let e = points_arg("est_positions", est_positions)?;
    let g = points_arg("gt_positions", gt_positions)?;
    Ok(geometry::align_trajectory(&e, &g, with_scale)?.into())
}

/// ATE RMSE in metres: `sqrt(mean |gt_i - S(est_i)|^2)` over float64 (N, 3) positions after
/// the alignment `S` of `align_trajectory` (Sim(3) by default, as the paper evaluates).
#[pyfunction]
#[pyo3(signature = (est_positions, gt_positions, *, with_scale = true))]
fn ate_rmse(
    est_positions: &Bound<'_, PyAny>,
    gt_positions: &Bound<'_, PyAny>,
    with_scale: bool,
) -> PyResult<f64> {
    let e = points_arg("est_positions", est_positions)?;
    let g = points_arg("gt_positions", gt_positions)?;
    Ok(geometry::ate_rmse(&e, &g, with_scale)?.0)
}

/// Translational RTE RMSE in metres over pose pairs `(i, i + delta)` (frames, default 1:
/// consecutive). Poses are Sim3 `T_cam_to_world` (or body-to-world). When `align`, the
/// estimate is first mapped by the position alignment of `ate_rmse`; then the error of a pair
/// is `|R_est,i^T (p_est,i+d - p_est,i) - R_gt,i^T (p_gt,i+d - p_gt,i)|`, each displacement
/// in the frame of pose i (the translation of the relative-pose error); the poses' own scale
/// factors do not enter.
#[pyfunction]
#[pyo3(signature = (est_poses, gt_poses, *, delta = 1, align = true, with_scale = true))]
fn rte_rmse(
    est_poses: Vec<PyRef<'_, PySim3>>,
    gt_poses: Vec<PyRef<'_, PySim3>>,
    delta: usize,
    align: bool,
    with_scale: bool,
) -> PyResult<f64> {
    let e: Vec<Sim3> = est_poses.iter().map(|p| p.inner).collect();
    let g: Vec<Sim3> = gt_poses.iter().map(|p| p.inner).collect();
    Ok(geometry::rte_rmse(&e, &g, delta, align, with_scale)?)
}

/// Registers the geometry classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySim3>()?;
    m.add_class::<PyRegistration>()?;
    m.add_class::<PyPinholeCamera>()?;
    m.add_class::<PyGroundPlane>()?;
    m.add_function(wrap_pyfunction!(umeyama_sim3, m)?)?;
    m.add_function(wrap_pyfunction!(ransac_sim3, m)?)?;
    m.add_function(wrap_pyfunction!(camera_to_world, m)?)?;
    m.add_function(wrap_pyfunction!(relative_camera_pose, m)?)?;
    m.add_function(wrap_pyfunction!(reproject_depth, m)?)?;
    m.add_function(wrap_pyfunction!(fit_ground_plane, m)?)?;
    m.add_function(wrap_pyfunction!(scale_from_ground, m)?)?;
    m.add_function(wrap_pyfunction!(initial_scale, m)?)?;
    m.add_function(wrap_pyfunction!(filter_correspondences, m)?)?;
    m.add_function(wrap_pyfunction!(align_trajectory, m)?)?;
    m.add_function(wrap_pyfunction!(ate_rmse, m)?)?;
    m.add_function(wrap_pyfunction!(rte_rmse, m)?)?;
    Ok(())
}
