//! Python objects of the cores' results: `PlanOutcome` (a planning step), `Selection` (a
//! waypoint selection), `IntegrateStats` (a frame's fusion), and (S, S) grids. Used by `py::planning` (`plan_step`,
//! `select_waypoint`) and `py::mapping` (`GlobalMap.plan`), which therefore do not depend on
//! each other for them.

use std::collections::HashMap;

use numpy::{Element, IntoPyArray, PyArray2};
use pyo3::prelude::*;
use pyo3::types::PyDict;

use crate::mapping::IntegrateStats;
use crate::planning::local::Selection;
use crate::planning::PlanOutcome;

/// An (h, w) numpy array of row-major `v`.
pub fn to_grid<'py, T: Element>(py: Python<'py>, h: usize, w: usize, v: Vec<T>) -> Bound<'py, PyArray2<T>> {
    numpy::ndarray::Array2::from_shape_vec((h, w), v).expect("h*w").into_pyarray(py)
}

/// What one frame's fusion did (`GlobalMap.integrate`, `GlobalMap.integrate_pixels`).
#[pyclass(name = "IntegrateStats", module = "rust_tools._core", frozen, eq, get_all)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PyIntegrateStats {
    /// Points in the ground band (traversability evidence).
    pub points_ground: usize,
    /// Points in the obstacle band (occupancy evidence).
    pub points_obstacle: usize,
    /// Points in neither band.
    pub points_ignored: usize,
    /// Band points whose cell lies beyond the map's extent: dropped, never placed.
    pub points_out_of_range: usize,
    /// Cells observed by the frame.
    pub cells_updated: usize,
    /// Cells given free-space evidence by the frame's rays (no obstacle hit in them this frame).
    pub cells_freed: usize,
}

impl From<IntegrateStats> for PyIntegrateStats {
    fn from(s: IntegrateStats) -> Self {
        let IntegrateStats {
            points_ground,
            points_obstacle,
            points_ignored,
            points_out_of_range,
            cells_updated,
            cells_freed,
        } = s;
        Self {
            points_ground,
            points_obstacle,
            points_ignored,
            points_out_of_range,
            cells_updated,
            cells_freed,
        }
    }
}

#[pymethods]
impl PyIntegrateStats {
    /// The counts by name, in the order above (for a record).
    fn as_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let d = PyDict::new(py);
        d.set_item("points_ground", self.points_ground)?;
        d.set_item("points_obstacle", self.points_obstacle)?;
        d.set_item("points_ignored", self.points_ignored)?;
        d.set_item("points_out_of_range", self.points_out_of_range)?;
        d.set_item("cells_updated", self.cells_updated)?;
        d.set_item("cells_freed", self.cells_freed)?;
        Ok(d)
    }
    fn __repr__(&self) -> String {
        format!(
            "IntegrateStats(points_ground={}, points_obstacle={}, points_ignored={}, points_out_of_range={}, \
             cells_updated={}, cells_freed={})",
            self.points_ground,
            self.points_obstacle,
            self.points_ignored,
            self.points_out_of_range,
            self.cells_updated,
            self.cells_freed
        )
    }
}

/// What `select_waypoint` chose (also the `selection` of a plan).
#[pyclass(name = "Selection", module = "rust_tools._core", frozen)]
pub struct PySelection(Selection);

#[pymethods]
impl PySelection {
    /// Chosen waypoint, world `(x, z)` metres, or None.
    #[getter]
    fn xz(&self) -> Option<(f64, f64)> {
        self.0.xz.map(|p| (p[0], p[1]))
    }
    /// Index of the chosen candidate (None when the previous waypoint was kept, or none).
    #[getter]
    fn index(&self) -> Option<usize> {
        self.0.index
    }
    /// Score `J` of the chosen waypoint.
    #[getter]
    fn score(&self) -> Option<f64> {
        self.0.score
    }
    /// "kept_previous" | "best" | "fallback" | "no_candidate".
    #[getter]
    fn reason(&self) -> &'static str {
        self.0.reason.as_str()
    }
    /// Candidates removed as loop repeats.
    #[getter]
    fn suppressed(&self) -> usize {
        self.0.suppressed
    }
    /// Whether the previous waypoint was reached (distance <= d_wp).
    #[getter]
    fn previous_reached(&self) -> bool {
        self.0.previous_reached
    }
    fn __repr__(&self) -> String {
        format!(
            "Selection(xz={:?}, index={:?}, score={:?}, reason={:?}, suppressed={}, previous_reached={})",
            self.0.xz,
            self.0.index,
            self.0.score,
            self.0.reason.as_str(),
            self.0.suppressed,
            self.0.previous_reached
        )
    }
}

impl PySelection {
    pub fn new(s: Selection) -> Self {
        Self(s)
    }
}

/// One planning step's result on an `s x s` window (`plan_step`, `GlobalMap.plan`).
#[pyclass(name = "PlanOutcome", module = "rust_tools._core", frozen)]
pub struct PyPlanOutcome {
    out: PlanOutcome,
    size: usize,
    grids: bool,
}

impl PyPlanOutcome {
    /// Without `grids` the (S, S) arrays region, labels and distance_m are None (and dropped).
    pub fn new(mut out: PlanOutcome, size: usize, grids: bool) -> Self {
        if !grids {
            out.region.mask = Vec::new();
            out.slic.labels = Vec::new();
            out.distance_m = Vec::new();
        }
        Self { out, size, grids }
    }

    fn grid<'py, T: Element + Copy>(&self, py: Python<'py>, v: &[T]) -> Option<Bound<'py, PyArray2<T>>> {
        (self.grids && !v.is_empty()).then(|| to_grid(py, self.size, self.size, v.to_vec()))
    }
}

#[pymethods]
impl PyPlanOutcome {
    /// bool (S, S): the safe reachable region, or None without grids.
    #[getter]
    fn region<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<bool>>> {
        self.grid(py, &self.out.region.mask)
    }
    /// Cells in the region.
    #[getter]
    fn region_area(&self) -> usize {
        self.out.region.area
    }
    /// Window cell the region was grown from (the agent's, or the nearest safe one), or None.
    #[getter]
    fn region_seed(&self) -> Option<(usize, usize)> {
        self.out.region.seed
    }
    /// int32 (S, S): SLIC component of each cell, -1 outside every kept one; None without grids.
    #[getter]
    fn labels<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<i32>>> {
        self.grid(py, &self.out.slic.labels)
    }
    /// `[((x, z), score)]` world metres, in label order.
    #[getter]
    fn candidates(&self) -> Vec<((f64, f64), f64)> {
        self.out.candidates_xz.iter().map(|(p, s)| ((p[0], p[1]), *s)).collect()
    }
    /// The waypoint selection.
    #[getter]
    fn selection(&self) -> PySelection {
        PySelection(self.out.selection.clone())
    }
    /// Window cell of the chosen waypoint, or None.
    #[getter]
    fn waypoint_cell(&self) -> Option<(usize, usize)> {
        self.out.waypoint_cell
    }
    /// Geodesic distance in metres from the agent to the waypoint, or None.
    #[getter]
    fn waypoint_distance_m(&self) -> Option<f64> {
        self.out.waypoint_distance_m
    }
    /// float32 (S, S) metres to the waypoint (+inf outside the region or past the early exit);
    /// None without a waypoint or without grids.
    #[getter]
    fn distance_m<'py>(&self, py: Python<'py>) -> Option<Bound<'py, PyArray2<f32>>> {
        self.grid(py, &self.out.distance_m)
    }
    /// Cells the Fast Marching front settled.
    #[getter]
    fn fmm_settled(&self) -> usize {
        self.out.fmm_settled
    }
    /// Window cell of the short-term goal, or None.
    #[getter]
    fn goal_cell(&self) -> Option<(usize, usize)> {
        self.out.goal_cell
    }
    /// World `(x, z)` metres of the short-term goal, or None.
    #[getter]
    fn goal_xz(&self) -> Option<(f64, f64)> {
        self.out.goal_xz.map(|p| (p[0], p[1]))
    }
    /// Length of the descent path to the short-term goal, metres.
    #[getter]
    fn path_length_m(&self) -> f64 {
        self.out.path_length_m
    }
    /// "FORWARD" | "TURN_LEFT" | "TURN_RIGHT", or None without a goal.
    #[getter]
    fn action(&self) -> Option<&'static str> {
        self.out.action.map(|a| a.as_str())
    }
    /// Heading error towards the short-term goal, radians.
    #[getter]
    fn heading_error_rad(&self) -> f64 {
        self.out.heading_error_rad
    }
    /// Milliseconds per stage: region, slic, select, fmm, goal.
    #[getter]
    fn stage_ms(&self) -> HashMap<&'static str, f64> {
        ["region", "slic", "select", "fmm", "goal"].into_iter().zip(self.out.stage_ms).collect()
    }
    fn __repr__(&self) -> String {
        format!(
            "PlanOutcome(region_area={}, candidates={}, waypoint={:?}, action={:?})",
            self.out.region.area,
            self.out.candidates_xz.len(),
            self.out.selection.xz,
            self.out.action.map(|a| a.as_str())
        )
    }
}

/// Registers the result classes.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PySelection>()?;
    m.add_class::<PyIntegrateStats>()?;
    m.add_class::<PyPlanOutcome>()?;
    Ok(())
}
