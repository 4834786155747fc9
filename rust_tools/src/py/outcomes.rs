//! Python values of the cores' results: the dicts of a planning step and of a waypoint selection,
//! and (S, S) grids. Used by `py::planning` (`plan_step`, `select_waypoint`) and `py::mapping`
//! (`GlobalMap.plan`), which therefore do not depend on each other for them.

use numpy::{Element, IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::planning::local::Selection;
use crate::planning::PlanOutcome;

/// An (h, w) numpy array of row-major `v`.
pub fn to_grid<'py, T: Element>(py: Python<'py>, h: usize, w: usize, v: Vec<T>) -> Bound<'py, PyArray2<T>> {
    numpy::ndarray::Array2::from_shape_vec((h, w), v).expect("h*w").into_pyarray(py)
}

/// The dict of `select_waypoint` (and the `selection` of a plan).
pub fn selection_dict<'py>(py: Python<'py>, s: &Selection) -> PyResult<Bound<'py, PyDict>> {
    let d = PyDict::new(py);
    d.set_item("xz", s.xz.map(|p| (p[0], p[1])))?;
    d.set_item("index", s.index)?;
    d.set_item("score", s.score)?;
    d.set_item("reason", s.reason.as_str())?;
    d.set_item("suppressed", s.suppressed)?;
    d.set_item("previous_reached", s.previous_reached)?;
    Ok(d)
}

/// The dict of `plan_step` / `GlobalMap.plan` from a [`PlanOutcome`] on an `s x s` window.
/// With `grids = false` the (S, S) arrays `region`, `labels` and `distance_m` are None.
pub fn plan_to_dict(py: Python<'_>, out: PlanOutcome, s: usize, grids: bool) -> PyResult<Bound<'_, PyDict>> {
    let d = PyDict::new(py);
    if grids {
        d.set_item("region", to_grid(py, s, s, out.region.mask))?;
        d.set_item("labels", to_grid(py, s, s, out.slic.labels))?;
    } else {
        d.set_item("region", py.None())?;
        d.set_item("labels", py.None())?;
    }
    d.set_item("region_area", out.region.area)?;
    d.set_item("region_seed", out.region.seed)?;
    let cands: Vec<((f64, f64), f64)> = out.candidates_xz.iter().map(|(p, sc)| ((p[0], p[1]), *sc)).collect();
    d.set_item("candidates", cands)?;
    d.set_item("selection", selection_dict(py, &out.selection)?)?;
    d.set_item("waypoint_cell", out.waypoint_cell)?;
    d.set_item("waypoint_distance_m", out.waypoint_distance_m)?;
    if out.distance_m.is_empty() || !grids {
        d.set_item("distance_m", py.None())?;
    } else {
        d.set_item("distance_m", to_grid(py, s, s, out.distance_m))?;
    }
    d.set_item("fmm_settled", out.fmm_settled)?;
    d.set_item("goal_cell", out.goal_cell)?;
    d.set_item("goal_xz", out.goal_xz.map(|p| (p[0], p[1])))?;
    d.set_item("path_length_m", out.path_length_m)?;
    d.set_item("action", out.action.map(|a| a.as_str()))?;
    d.set_item("heading_error_rad", out.heading_error_rad)?;
    let st = PyDict::new(py);
    for (k, v) in ["region", "slic", "select", "fmm", "goal"].iter().zip(out.stage_ms) {
        st.set_item(*k, v)?;
    }
    d.set_item("stage_ms", st)?;
    Ok(d)
}
