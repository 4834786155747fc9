//! The numpy argument readers of every binding (`py::geometry`, `py::mapping`, `py::planning`):
//! arrays in, views or vectors for the cores out.
//!
//! Arrays of the native dtype are borrowed without copying; the other float width is converted
//! once (float32 depth given as float64, float64 points given as float32) where a reader says so
//! ([`read_f64`], [`read_f32`], [`floats`]); [`array`] and [`bools`] take exactly their
//! dtype. Anything else raises `ShapeError` naming the argument, the expected dtype (and shape),
//! and what was given ([`describe`]).

use std::borrow::Cow;

use nalgebra::Vector3;
use numpy::ndarray::{Array, ArrayView, ArrayView2, Dimension};
use numpy::{
    Element, PyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArray, PyReadonlyArray2, PyReadonlyArrayDyn,
    PyUntypedArrayMethods,
};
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

impl<T: numpy::Element, D: Dimension> NdCow<'_, T, D> {
    /// The array as an ndarray view.
    pub fn view(&self) -> ArrayView<'_, T, D> {
        match self {
            Self::View(a) => a.as_array(),
            Self::Owned(a) => a.view(),
        }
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

/// Row-major data of a 2-D view: borrowed when C-contiguous, copied otherwise.
pub fn flat<'a, T: Element + Copy>(a: &'a PyReadonlyArray2<'_, T>) -> Cow<'a, [T]> {
    match a.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(a.as_array().iter().copied().collect()),
    }
}

/// A float argument: a borrowed float32 numpy array, or float64 converted to float32.
pub enum FloatArg<'py> {
    View(PyReadonlyArrayDyn<'py, f32>),
    Owned(Vec<f32>),
}

impl FloatArg<'_> {
    /// Row-major data: borrowed for a C-contiguous float32 array, copied otherwise.
    pub fn data(&self) -> Cow<'_, [f32]> {
        match self {
            FloatArg::View(ro) => match ro.as_slice() {
                Ok(s) => Cow::Borrowed(s),
                Err(_) => Cow::Owned(ro.as_array().iter().copied().collect()),
            },
            FloatArg::Owned(v) => Cow::Borrowed(v),
        }
    }
}

/// Reads a float32 (no copy) or float64 (converted) array with `ndim` dimensions.
pub fn floats<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
    ndim: usize,
) -> PyResult<(FloatArg<'py>, Vec<usize>)> {
    if let Ok(a) = obj.cast::<PyArrayDyn<f32>>() {
        if a.ndim() == ndim {
            return Ok((FloatArg::View(a.readonly()), a.shape().to_vec()));
        }
    }
    if let Ok(a) = obj.cast::<PyArrayDyn<f64>>() {
        if a.ndim() == ndim {
            let ro = a.readonly();
            let v = ro.as_array();
            return Ok((FloatArg::Owned(v.iter().map(|&x| x as f32).collect()), a.shape().to_vec()));
        }
    }
    Err(ToolError::shape(format!(
        "{name} must be a {ndim}-D numpy array of dtype float32 or float64, got {}",
        describe(obj)
    ))
    .into())
}

/// Reads a boolean array: its row-major data (borrowed when C-contiguous) and shape.
pub fn bools<'py>(
    name: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<(PyReadonlyArrayDyn<'py, bool>, Vec<usize>)> {
    match obj.cast::<PyArrayDyn<bool>>() {
        Ok(a) => Ok((a.readonly(), a.shape().to_vec())),
        Err(_) => Err(ToolError::shape(format!(
            "{name} must be a numpy array of dtype bool, got {}",
            describe(obj)
        ))
        .into()),
    }
}

pub fn bool_data<'a>(ro: &'a PyReadonlyArrayDyn<'_, bool>) -> Cow<'a, [bool]> {
    match ro.as_slice() {
        Ok(s) => Cow::Borrowed(s),
        Err(_) => Cow::Owned(ro.as_array().iter().copied().collect()),
    }
}
