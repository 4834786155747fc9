//! The numpy argument readers of every binding (`py::geometry`, `py::descriptor`, `py::mapping`,
//! `py::planning`): arrays in, views or row-major slices for the cores out. Two families, one
//! result type each:
//!
//! - [`array`]: exactly one dtype (bool, int64, float32 where no conversion is wanted, uint8),
//!   borrowed without copying ([`PyReadonlyArray`]); [`bools`] is it for any dimension with the
//!   shape.
//! - [`read_f64`] / [`read_f32`]: a float array of either width, borrowed when it has the wanted
//!   one and converted once otherwise ([`NdCow`]); [`floats`] is `read_f32` for a given number of
//!   dimensions with the shape, [`points_arg`] and [`vector_arg`] checked `(N, 3)` points and
//!   `(N,)` vectors.
//!
//! [`data`] and [`NdCow::data`] give the row-major elements, borrowed when C-contiguous. Anything
//! else raises `ShapeError` naming the argument, the expected dtype (and shape), and what was
//! given ([`describe`]).

use std::borrow::Cow;

use nalgebra::Vector3;
use numpy::ndarray::{Array, ArrayView, ArrayView2, Dimension, IxDyn};
use numpy::{Element, PyArray, PyArrayMethods, PyReadonlyArray, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::{ensure_finite, ToolError, ToolResult};

/// Describes a Python object for an error message: `array of dtype float32 and shape (3, 4)`
/// or its type name.
pub fn describe(obj: &Bound<'_, PyAny>) -> String {
    let dtype = obj.getattr("dtype").and_then(|d| d.str().map(|s| s.to_string()));
    let shape = obj.getattr("shape").and_then(|s| s.str().map(|s| s.to_string()));
    match (dtype, shape) {
        (Ok(d), Ok(s)) => format!("array of dtype {d} and shape {s}"),
        _ => obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "object".into()),
    }
}

/// A borrowed numpy array or an owned converted copy.
pub enum NdCow<'py, T: numpy::Element, D: Dimension> {
    /// Zero-copy view of the caller's array.
    View(PyReadonlyArray<'py, T, D>),
    /// Converted copy (other float width).
    Owned(Array<T, D>),
}

impl<T: numpy::Element + Copy, D: Dimension> NdCow<'_, T, D> {
    /// The array as an ndarray view.
    pub fn view(&self) -> ArrayView<'_, T, D> {
        match self {
            Self::View(a) => a.as_array(),
            Self::Owned(a) => a.view(),
        }
    }

    /// Row-major data: borrowed when C-contiguous, copied otherwise.
    pub fn data(&self) -> Cow<'_, [T]> {
        row_major(self.view())
    }
}

/// Row-major elements of a view: borrowed when C-contiguous, copied otherwise.
fn row_major<T: Copy, D: Dimension>(v: ArrayView<'_, T, D>) -> Cow<'_, [T]> {
    match v.to_slice() {
        Some(s) => Cow::Borrowed(s),
        None => Cow::Owned(v.iter().copied().collect()),
    }
}

fn dtype_error(name: &str, dtype: &str, shape: &str, obj: &Bound<'_, PyAny>) -> PyErr {
    ToolError::shape(format!(
        "{name} must be a numpy array of dtype {dtype} and shape {shape}, got {}",
        describe(obj)
    ))
    .into()
}

/// A float64 array of dimension `D` (float32 is converted).
pub fn read_f64<'py, D: Dimension>(
    name: &str,
    shape: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<NdCow<'py, f64, D>> {
    if let Ok(a) = obj.cast::<PyArray<f64, D>>() {
        return Ok(NdCow::View(a.readonly()));
    }
    if let Ok(a) = obj.cast::<PyArray<f32, D>>() {
        return Ok(NdCow::Owned(a.readonly().as_array().mapv(f64::from)));
    }
    Err(dtype_error(name, "float64", shape, obj))
}

/// A float32 array of dimension `D` (float64 is converted).
pub fn read_f32<'py, D: Dimension>(
    name: &str,
    shape: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<NdCow<'py, f32, D>> {
    if let Ok(a) = obj.cast::<PyArray<f32, D>>() {
        return Ok(NdCow::View(a.readonly()));
    }
    if let Ok(a) = obj.cast::<PyArray<f64, D>>() {
        return Ok(NdCow::Owned(a.readonly().as_array().mapv(|v| v as f32)));
    }
    Err(dtype_error(name, "float32", shape, obj))
}

/// Reads an `(N, 3)` float64 view into points, rejecting other shapes and non-finite values.
pub fn points3(name: &str, a: &ArrayView2<'_, f64>) -> ToolResult<Vec<Vector3<f64>>> {
    if a.ncols() != 3 {
        return Err(ToolError::shape(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    ensure_finite(name, a.iter().copied())?;
    Ok(a.rows().into_iter().map(|r| Vector3::new(r[0], r[1], r[2])).collect())
}

/// `(N, 3)` float points from any float numpy array.
pub fn points_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<Vector3<f64>>> {
    let a = read_f64::<numpy::Ix2>(name, "(N, 3)", obj)?;
    Ok(points3(name, &a.view())?)
}

/// A finite `(N,)` float vector from any float numpy array.
pub fn vector_arg(name: &str, obj: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    let a = read_f64::<numpy::Ix1>(name, "(N,)", obj)?;
    let v = a.view().to_vec();
    ensure_finite(name, v.iter().copied())?;
    Ok(v)
}

/// Borrows a numpy array of element type `T` and dimension `D` (`Ix2`, `Ix3`...) without
/// copying, or raises `ShapeError` naming the argument, the expected dtype and what was given.
pub fn array<'py, T: Element, D: Dimension>(
    name: &str,
    dtype: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyReadonlyArray<'py, T, D>> {
    match obj.cast::<PyArray<T, D>>() {
        Ok(a) => Ok(a.readonly()),
        Err(_) => {
            let ndim = D::NDIM.map(|n| format!("{n}-D ")).unwrap_or_default();
            Err(ToolError::shape(format!(
                "{name} must be a {ndim}numpy array of dtype {dtype}, got {}",
                describe(obj)
            ))
            .into())
        }
    }
}

/// Row-major data of a borrowed array: borrowed when C-contiguous, copied otherwise.
pub fn data<'a, T: Element + Copy, D: Dimension>(a: &'a PyReadonlyArray<'_, T, D>) -> Cow<'a, [T]> {
    row_major(a.as_array())
}

/// Reads a float32 (no copy) or float64 (converted) array with `ndim` dimensions, and its shape.
pub fn floats<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    ndim: usize,
) -> PyResult<(NdCow<'py, f32, IxDyn>, Vec<usize>)> {
    let a = read_f32::<IxDyn>(name, "", obj).ok().filter(|a| a.view().ndim() == ndim);
    match a {
        Some(a) => {
            let shape = a.view().shape().to_vec();
            Ok((a, shape))
        }
        None => Err(ToolError::shape(format!(
            "{name} must be a {ndim}-D numpy array of dtype float32 or float64, got {}",
            describe(obj)
        ))
        .into()),
    }
}

/// Reads a boolean array of any dimension (no copy), and its shape.
pub fn bools<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<(PyReadonlyArray<'py, bool, IxDyn>, Vec<usize>)> {
    let a = array::<bool, IxDyn>(name, "bool", obj)?;
    let shape = a.shape().to_vec();
    Ok((a, shape))
}
