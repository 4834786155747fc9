//! The parameter object of a planning step, `rust_tools.PlanParams`: built once from
//! `graph.config.MappingConfig.plan_params()` (its only defaults) and passed to `plan_step`,
//! `GlobalMap.plan`, `semantic_slic` and `select_waypoint`. Used by `py::planning` and `py::mapping`, which therefore do not depend on
//! each other for it.

use pyo3::prelude::*;

use crate::error::ToolError;
use crate::planning::{PlanParams, SelectParams, SlicParams};

/// Every setting of one planning step except the cell size, which the window or map it runs on
/// owns. Frozen; `replace(**changes)` gives a changed copy.
#[pyclass(name = "PlanParams", module = "rust_tools._core", frozen, eq, get_all)]
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PyPlanParams {
    /// Side in cells of the window `GlobalMap.plan` takes around the agent (`plan_step` runs on
    /// the window it is given).
    pub window_cells: usize,
    pub d_safe_m: f64,
    pub snap_radius_m: f64,
    pub slic_step_cells: usize,
    pub slic_lambda1: f32,
    pub slic_lambda2: f32,
    pub slic_iterations: usize,
    pub a_min_cells: usize,
    pub d_wp_m: f64,
    pub d_cyc_pos_m: f64,
    pub d_cyc_wp_m: f64,
    pub hysteresis_margin: f64,
    pub horizon_m: f64,
    pub turn_tolerance_deg: f64,
}

impl PyPlanParams {
    /// The core parameters on cells of `resolution_m` metres.
    pub fn core(&self, resolution_m: f64) -> PlanParams {
        PlanParams {
            resolution_m,
            d_safe_m: self.d_safe_m,
            snap_radius_m: self.snap_radius_m,
            slic: self.slic(),
            select: self.select(),
            horizon_m: self.horizon_m,
            turn_tolerance_rad: self.turn_tolerance_deg.to_radians(),
            fmm_order: 2,
        }
    }

    /// The SLIC settings (`semantic_slic`).
    pub fn slic(&self) -> SlicParams {
        SlicParams {
            step_cells: self.slic_step_cells,
            lambda1: self.slic_lambda1,
            lambda2: self.slic_lambda2,
            iterations: self.slic_iterations,
            a_min_cells: self.a_min_cells,
        }
    }

    /// The waypoint selection settings (`select_waypoint`).
    pub fn select(&self) -> SelectParams {
        SelectParams {
            d_wp_m: self.d_wp_m,
            d_cyc_pos_m: self.d_cyc_pos_m,
            d_cyc_wp_m: self.d_cyc_wp_m,
            hysteresis_margin: self.hysteresis_margin,
        }
    }

    fn validate(self) -> PyResult<Self> {
        if self.window_cells == 0 || self.window_cells > 8192 {
            return Err(ToolError::value(format!(
                "window_cells must be in [1, 8192], got {}",
                self.window_cells
            ))
            .into());
        }
        Ok(self)
    }
}

#[pymethods]
impl PyPlanParams {
    /// All settings by keyword, none defaulted (the defaults live in `graph.config`).
    #[new]
    #[pyo3(signature = (*, window_cells, d_safe_m, snap_radius_m, slic_step_cells, slic_lambda1, slic_lambda2,
                        slic_iterations, a_min_cells, d_wp_m, d_cyc_pos_m, d_cyc_wp_m, hysteresis_margin,
                        horizon_m, turn_tolerance_deg))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        window_cells: usize,
        d_safe_m: f64,
        snap_radius_m: f64,
        slic_step_cells: usize,
        slic_lambda1: f32,
        slic_lambda2: f32,
        slic_iterations: usize,
        a_min_cells: usize,
        d_wp_m: f64,
        d_cyc_pos_m: f64,
        d_cyc_wp_m: f64,
        hysteresis_margin: f64,
        horizon_m: f64,
        turn_tolerance_deg: f64,
    ) -> PyResult<Self> {
        Self {
            window_cells,
            d_safe_m,
            snap_radius_m,
            slic_step_cells,
            slic_lambda1,
            slic_lambda2,
            slic_iterations,
            a_min_cells,
            d_wp_m,
            d_cyc_pos_m,
            d_cyc_wp_m,
            hysteresis_margin,
            horizon_m,
            turn_tolerance_deg,
        }
        .validate()
    }

    /// A copy with the given settings changed (the others as here).
    #[pyo3(signature = (*, window_cells = None, d_safe_m = None, snap_radius_m = None, slic_step_cells = None,
                        slic_lambda1 = None, slic_lambda2 = None, slic_iterations = None, a_min_cells = None,
                        d_wp_m = None, d_cyc_pos_m = None, d_cyc_wp_m = None, hysteresis_margin = None,
                        horizon_m = None, turn_tolerance_deg = None))]
    #[allow(clippy::too_many_arguments)]
    fn replace(
        &self,
        window_cells: Option<usize>,
        d_safe_m: Option<f64>,
        snap_radius_m: Option<f64>,
        slic_step_cells: Option<usize>,
        slic_lambda1: Option<f32>,
        slic_lambda2: Option<f32>,
        slic_iterations: Option<usize>,
        a_min_cells: Option<usize>,
        d_wp_m: Option<f64>,
        d_cyc_pos_m: Option<f64>,
        d_cyc_wp_m: Option<f64>,
        hysteresis_margin: Option<f64>,
        horizon_m: Option<f64>,
        turn_tolerance_deg: Option<f64>,
    ) -> PyResult<Self> {
        Self {
            window_cells: window_cells.unwrap_or(self.window_cells),
            d_safe_m: d_safe_m.unwrap_or(self.d_safe_m),
            snap_radius_m: snap_radius_m.unwrap_or(self.snap_radius_m),
            slic_step_cells: slic_step_cells.unwrap_or(self.slic_step_cells),
            slic_lambda1: slic_lambda1.unwrap_or(self.slic_lambda1),
            slic_lambda2: slic_lambda2.unwrap_or(self.slic_lambda2),
            slic_iterations: slic_iterations.unwrap_or(self.slic_iterations),
            a_min_cells: a_min_cells.unwrap_or(self.a_min_cells),
            d_wp_m: d_wp_m.unwrap_or(self.d_wp_m),
            d_cyc_pos_m: d_cyc_pos_m.unwrap_or(self.d_cyc_pos_m),
            d_cyc_wp_m: d_cyc_wp_m.unwrap_or(self.d_cyc_wp_m),
            hysteresis_margin: hysteresis_margin.unwrap_or(self.hysteresis_margin),
            horizon_m: horizon_m.unwrap_or(self.horizon_m),
            turn_tolerance_deg: turn_tolerance_deg.unwrap_or(self.turn_tolerance_deg),
        }
        .validate()
    }

    fn __repr__(&self) -> String {
        format!(
            "PlanParams(window_cells={}, d_safe_m={}, snap_radius_m={}, slic_step_cells={}, slic_lambda1={}, \
             slic_lambda2={}, slic_iterations={}, a_min_cells={}, d_wp_m={}, d_cyc_pos_m={}, d_cyc_wp_m={}, \
             hysteresis_margin={}, horizon_m={}, turn_tolerance_deg={})",
            self.window_cells,
            self.d_safe_m,
            self.snap_radius_m,
            self.slic_step_cells,
            self.slic_lambda1,
            self.slic_lambda2,
            self.slic_iterations,
            self.a_min_cells,
            self.d_wp_m,
            self.d_cyc_pos_m,
            self.d_cyc_wp_m,
            self.hysteresis_margin,
            self.horizon_m,
            self.turn_tolerance_deg
        )
    }
}

/// Registers `PlanParams`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlanParams>()
}
