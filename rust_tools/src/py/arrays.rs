//! Conversions between numpy views and the small fixed-size types of the cores.

use nalgebra::Vector3;
use numpy::ndarray::ArrayView2;

use crate::error::{ensure_finite, ToolError, ToolResult};

/// Reads an `(N, 3)` float64 view into points, rejecting other shapes and non-finite values.
pub fn points3(name: &str, a: &ArrayView2<'_, f64>) -> ToolResult<Vec<Vector3<f64>>> {
    if a.ncols() != 3 {
        return Err(ToolError::shape(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    ensure_finite(name, a.iter().copied())?;
    Ok(a.rows().into_iter().map(|r| Vector3::new(r[0], r[1], r[2])).collect())
}
