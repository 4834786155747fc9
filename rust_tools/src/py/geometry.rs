//! Bindings of `crate::geometry`: the `Sim3` class and the registration functions.

use nalgebra::Matrix4;
use numpy::ndarray::{Array1, Array2};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::error::{ensure_finite, ToolError};
use crate::geometry::{self, Sim3};
use crate::py::arrays::points3;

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
    fn from_matrix(matrix: PyReadonlyArray2<'_, f64>, tol: f64) -> PyResult<Self> {
        let a = matrix.as_array();
        if a.shape() != [4, 4] {
            return Err(ToolError::shape(format!("matrix must be 4x4, got {:?}", a.shape())).into());
        }
        let m = Matrix4::from_fn(|r, c| a[[r, c]]);
        Ok(Sim3::from_matrix(&m, tol)?.into())
    }

    /// Scale factor `s > 0`.
    #[getter]
    fn scale(&self) -> f64 {
        self.inner.scale
    }

    /// Rotation `R` as a float64 (3, 3) array.
    #[getter]
    fn rotation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let r = self.inner.rotation.matrix();
        Array2::from_shape_fn((3, 3), |(i, j)| r[(i, j)]).into_pyarray(py)
    }

    /// Translation `t` as a float64 (3,) array, in the target frame.
    #[getter]
    fn translation<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        Array1::from_iter(self.inner.translation.iter().copied()).into_pyarray(py)
    }

    /// Quaternion `[x, y, z, w]` of `R` with `w >= 0`.
    #[getter]
    fn quat_xyzw(&self) -> [f64; 4] {
        self.inner.to_params().1
    }

    /// The 4x4 homogeneous matrix `[[sR, t], [0, 0, 0, 1]]` (float64).
    fn matrix<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let m = self.inner.matrix();
        Array2::from_shape_fn((4, 4), |(i, j)| m[(i, j)]).into_pyarray(py)
    }

    /// `(scale, [qx, qy, qz, qw], [tx, ty, tz])`: 8 numbers, the checkpointed form.
    fn to_params(&self) -> (f64, [f64; 4], [f64; 3]) {
        self.inner.to_params()
    }

    /// Applies `s R x + t` to float64 points of shape (N, 3); returns (N, 3).
    fn apply<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let pts = points3("points", &points.as_array())?;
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

    fn __repr__(&self) -> String {
        let (s, q, t) = self.inner.to_params();
        format!(
            "Sim3(scale={s:.6}, quat_xyzw=[{:.6}, {:.6}, {:.6}, {:.6}], translation=[{:.6}, {:.6}, {:.6}])",
            q[0], q[1], q[2], q[3], t[0], t[1], t[2]
        )
    }
}

/// Weighted Umeyama fit of `dst ≈ s R src + t`; `src`, `dst` float64 (N, 3), `weights` (N,) >= 0.
#[pyfunction]
#[pyo3(signature = (src, dst, weights = None))]
fn umeyama_sim3(
    py: Python<'_>,
    src: PyReadonlyArray2<'_, f64>,
    dst: PyReadonlyArray2<'_, f64>,
    weights: Option<PyReadonlyArray1<'_, f64>>,
) -> PyResult<PySim3> {
    let s = points3("src", &src.as_array())?;
    let d = points3("dst", &dst.as_array())?;
    let w: Option<Vec<f64>> = weights.map(|w| w.as_array().to_vec());
    if let Some(w) = &w {
        ensure_finite("weights", w.iter().copied())?;
    }
    let fit = py.detach(|| geometry::umeyama_sim3(&s, &d, w.as_deref()))?;
    Ok(fit.into())
}

/// Registers the geometry classes and functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySim3>()?;
    m.add_function(wrap_pyfunction!(umeyama_sim3, m)?)?;
    Ok(())
}
