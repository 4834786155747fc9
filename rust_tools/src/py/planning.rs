//! Bindings of `crate::planning`: Fast Marching distance, safe region, SLIC waypoints, local
//! planner. Also the numpy argument helpers shared with `py::mapping`.

use numpy::{Element, IntoPyArray, PyArray2, PyArrayMethods, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::error::ToolError;
use crate::planning::{self, FmmOptions};

/// Describes a Python object for an error message: `ndarray(float64, shape=(3, 4))` or its type.
fn describe(obj: &Bound<'_, PyAny>) -> String {
    let dtype = obj.getattr("dtype").and_then(|d| d.str().map(|s| s.to_string()));
    let shape = obj.getattr("shape").and_then(|s| s.str().map(|s| s.to_string()));
    match (dtype, shape) {
        (Ok(d), Ok(s)) => format!("array of dtype {d} and shape {s}"),
        _ => obj.get_type().name().map(|n| n.to_string()).unwrap_or_else(|_| "object".into()),
    }
}

/// Borrows a 2-D numpy array of element type `T` without copying, or raises `ShapeError`
/// naming the argument, the expected dtype and what was given.
pub(crate) fn array2<'py, T: Element>(
    name: &str,
    dtype: &str,
    obj: &Bound<'py, PyAny>,
) -> PyResult<PyReadonlyArray2<'py, T>> {
    match obj.cast::<PyArray2<T>>() {
        Ok(a) => Ok(a.readonly()),
        Err(_) => Err(ToolError::shape(format!(
            "{name} must be a 2-D numpy array of dtype {dtype}, got {}",
            describe(obj)
        ))
        .into()),
    }
}

/// Geodesic distance in metres from `sources` through `traversible` by the Fast Marching Method.
///
/// `traversible`, `sources`: bool (H, W) map grids (row from z, column from x). Returns float32
/// (H, W) in metres; `+inf` where unreachable or not settled before an early exit. Source cells
/// are at 0 even when not traversable. `order` is the upwind difference order (1 or 2, as
/// scikit-fmm). `stop_at=(row, col)` stops once that cell is settled; `max_distance_m` stops
/// once the front passes that distance.
#[pyfunction]
#[pyo3(signature = (traversible, sources, resolution_m = 0.05, *, order = 2, stop_at = None, max_distance_m = None))]
fn fmm_distance<'py>(
    py: Python<'py>,
    traversible: &Bound<'py, PyAny>,
    sources: &Bound<'py, PyAny>,
    resolution_m: f32,
    order: u8,
    stop_at: Option<(usize, usize)>,
    max_distance_m: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let trav = array2::<bool>("traversible", "bool", traversible)?;
    let src = array2::<bool>("sources", "bool", sources)?;
    let (t, s) = (trav.as_array(), src.as_array());
    let opts = FmmOptions { resolution_m, order, stop_at, max_distance_m };
    let out = py.detach(|| planning::fmm_distance(&t, &s, &opts))?;
    Ok(out.into_pyarray(py))
}

/// Registers the planning functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fmm_distance, m)?)?;
    Ok(())
}
