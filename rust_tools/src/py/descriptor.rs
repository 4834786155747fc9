//! Bindings of `crate::geometry::descriptor`.

use numpy::{IntoPyArray, Ix3, PyArray3};
use pyo3::prelude::*;

use crate::geometry::descriptor::{self, DescriptorParams, DESCRIPTOR_DIM};
use crate::py::arrays::array;

/// Dense colour + texture descriptor of an RGB image (the embedded stand-in for CleanDIFT).
///
/// `rgb`: uint8 (H, W, 3). Returns float32 (ceil(H/stride), ceil(W/stride), DESCRIPTOR_DIM), one
/// L2-normalised vector per grid cell; cell (i, j) describes pixel row `min(i*stride + stride//2, H-1)`
/// and column `min(j*stride + stride//2, W-1)`. `radius` is the half-size of the fine window in
/// pixels. The GIL is released while it runs.
#[pyfunction]
#[pyo3(signature = (rgb, stride = 1, radius = 4))]
fn dense_descriptor<'py>(
    py: Python<'py>,
    rgb: &Bound<'py, PyAny>,
    stride: usize,
    radius: usize,
) -> PyResult<Bound<'py, PyArray3<f32>>> {
    let rgb = array::<u8, Ix3>("rgb", "uint8", rgb)?;
    let view = rgb.as_array();
    let params = DescriptorParams { stride, radius };
    let out = super::detach(py, || descriptor::dense_descriptor(&view, params))?;
    Ok(out.into_pyarray(py))
}

/// Registers the descriptor functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(dense_descriptor, m)?)?;
    m.add("DESCRIPTOR_DIM", DESCRIPTOR_DIM)?;
    Ok(())
}
