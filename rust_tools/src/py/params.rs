//! The parameter objects of the bindings, `rust_tools.PlanParams` (a planning step) and
//! `rust_tools.MapParams` (a `GlobalMap`): built once from `graph.config.MappingConfig`
//! (`plan_params()`, `map_params()`; the only defaults) and passed whole to the entry points.
//! Used by `py::planning` and `py::mapping`, which therefore do not depend on each other for them.
//!
//! Each class's settings are written once, in a [`frozen_params!`] invocation, which generates
//! the struct with its getters, equality, the keyword-only constructor without defaults,
//! `replace(**changes)` and `__repr__`; `tests/test_rust_params.py` checks `_core.pyi` against
//! the generated signatures.

use pyo3::prelude::*;

use crate::error::ToolError;
use crate::mapping::{HeightBands, MapParams};
use crate::planning::{PlanParams, SelectParams, SlicParams};

/// A frozen pyclass of settings: `frozen_params! { #[doc] Name as "PyName" { field: type, ... } }`
/// generates the struct (one getter per field, equality by value), a keyword-only `__new__`
/// taking every field (no defaults), `replace(**changes)` and `__repr__`. Both constructors call
/// the type's own `fn validate(self) -> PyResult<Self>`.
macro_rules! frozen_params {
    (
        $(#[$meta:meta])*
        $name:ident as $py_name:literal {
            $( $(#[$fmeta:meta])* $field:ident : $ty:ty ),* $(,)?
        }
    ) => {
        $(#[$meta])*
        #[pyclass(name = $py_name, module = "rust_tools._core", frozen, eq, get_all)]
        #[derive(Debug, Clone, Copy, PartialEq)]
        pub struct $name {
            $( $(#[$fmeta])* pub $field: $ty, )*
        }

        #[pymethods]
        impl $name {
            /// All settings by keyword, none defaulted (the defaults live in `graph.config`).
            #[new]
            #[pyo3(signature = (*, $($field),*))]
            #[allow(clippy::too_many_arguments)]
            fn new($($field: $ty),*) -> PyResult<Self> {
                Self { $($field),* }.validate()
            }

            /// A copy with the given settings changed (the others as here).
            #[pyo3(signature = (*, $($field = None),*))]
            #[allow(clippy::too_many_arguments)]
            fn replace(&self, $($field: Option<$ty>),*) -> PyResult<Self> {
                Self { $($field: $field.unwrap_or(self.$field)),* }.validate()
            }

            fn __repr__(&self) -> String {
                let fields: Vec<String> = vec![$(format!("{}={}", stringify!($field), self.$field)),*];
                format!("{}({})", $py_name, fields.join(", "))
            }
        }
    };
}

frozen_params! {
    /// Every setting of one planning step except the cell size, which the window or map it runs on
    /// owns. Frozen; `replace(**changes)` gives a changed copy.
    PyPlanParams as "PlanParams" {
        /// Side in cells of the window `GlobalMap.plan` takes around the agent (`plan_step` runs on
        /// the window it is given).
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
    }
}

frozen_params! {
    /// Every setting of a `GlobalMap` (`crate::mapping::MapParams`; the log-odds upper clamp
    /// `occ_clamp` is the core's constant). Frozen; `replace(**changes)` gives a changed copy.
    PyMapParams as "MapParams" {
        resolution_m: f32,
        tile_size: usize,
        feature_dim: usize,
        lambda_occ: f32,
        ground_tolerance_m: f32,
        obstacle_min_m: f32,
        obstacle_max_m: f32,
        occ_hit_logodds: f32,
        occ_miss_logodds: f32,
        occ_free_clamp: f32,
        free_margin_rel: f32,
        free_max_height_m: f32,
        occ_threshold_logodds: f32,
    }
}

impl PyMapParams {
    /// The core parameters.
    pub fn core(&self) -> MapParams {
        MapParams {
            resolution_m: self.resolution_m,
            tile_size: self.tile_size,
            feature_dim: self.feature_dim,
            lambda_occ: self.lambda_occ,
            occ_hit_logodds: self.occ_hit_logodds,
            occ_miss_logodds: self.occ_miss_logodds,
            occ_free_clamp: self.occ_free_clamp,
            free_margin_rel: self.free_margin_rel,
            free_max_height_m: self.free_max_height_m,
            occ_threshold_logodds: self.occ_threshold_logodds,
            bands: HeightBands {
                ground_tolerance_m: self.ground_tolerance_m,
                obstacle_min_m: self.obstacle_min_m,
                obstacle_max_m: self.obstacle_max_m,
            },
            ..Default::default()
        }
    }

    fn validate(self) -> PyResult<Self> {
        self.core().validate()?;
        Ok(self)
    }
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

/// Registers `PlanParams` and `MapParams`.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<PyPlanParams>()?;
    m.add_class::<PyMapParams>()
}
