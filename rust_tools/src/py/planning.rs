//! Bindings of `crate::planning`: Fast Marching distance, safe region, SLIC waypoints, local
//! planner.

use numpy::{IntoPyArray, Ix2, Ix3, PyArray2, PyUntypedArrayMethods};
use pyo3::prelude::*;

use crate::error::ToolError;
use crate::planning::local::PreviousWaypoint;
use crate::planning::{self, FmmOptions};
use crate::py::arrays::{array, data};
use crate::py::mapping::PyLocalWindow;
use crate::py::outcomes::{to_grid, PyPlanOutcome, PySelection};
use crate::py::params::PyPlanParams;

/// Geodesic distance in metres from `sources` through `traversible` by the Fast Marching Method.
///
/// `traversible`, `sources`: bool (H, W) map grids (row from z, column from x). Returns float32
/// (H, W) in metres; `+inf` where unreachable or not settled before an early exit. Source cells
/// are at 0 even when not traversable. `order` is the upwind difference order (1 or 2, as
/// scikit-fmm). `stop_at=(row, col)` stops once that cell is settled; `max_distance_m` stops
/// once the front passes that distance.
#[pyfunction]
#[pyo3(signature = (traversible, sources, resolution_m, *, order = 2, stop_at = None, max_distance_m = None))]
fn fmm_distance<'py>(
    py: Python<'py>,
    traversible: &Bound<'py, PyAny>,
    sources: &Bound<'py, PyAny>,
    resolution_m: f32,
    order: u8,
    stop_at: Option<(usize, usize)>,
    max_distance_m: Option<f32>,
) -> PyResult<Bound<'py, PyArray2<f32>>> {
    let trav = array::<bool, Ix2>("traversible", "bool", traversible)?;
    let src = array::<bool, Ix2>("sources", "bool", sources)?;
    let (t, s) = (trav.as_array(), src.as_array());
    let opts = FmmOptions { resolution_m, order, stop_at, max_distance_m };
    let out = super::detach(py, || planning::fmm_distance(&t, &s, &opts))?;
    Ok(out.into_pyarray(py))
}

fn same_shape(names: &str, a: &[usize], b: &[usize]) -> PyResult<()> {
    if a != b {
        return Err(ToolError::shape(format!("{names} differ in shape: {a:?} vs {b:?}")).into());
    }
    if a.contains(&0) {
        return Err(ToolError::shape(format!("{names} are empty ({a:?})")).into());
    }
    Ok(())
}

/// Safe reachable region of eq. feasible_region: navigable, not occupied, farther than
/// `d_safe_m` from every occupied cell (exact EDT), 4-connected component of `agent_cell`.
/// `navigable`, `occupied`: bool (H, W). Returns `(region bool (H, W), seed cell or None)`; the
/// seed is the agent's cell, or the nearest safe cell within `snap_radius_m` when the agent's
/// own cell is not safe.
#[pyfunction]
#[pyo3(signature = (navigable, occupied, agent_cell, *, d_safe_m, resolution_m, snap_radius_m))]
#[allow(clippy::type_complexity)]
fn safe_region<'py>(
    py: Python<'py>,
    navigable: &Bound<'py, PyAny>,
    occupied: &Bound<'py, PyAny>,
    agent_cell: (usize, usize),
    d_safe_m: f64,
    resolution_m: f64,
    snap_radius_m: f64,
) -> PyResult<(Bound<'py, PyArray2<bool>>, Option<(usize, usize)>)> {
    let nav = array::<bool, Ix2>("navigable", "bool", navigable)?;
    let occ = array::<bool, Ix2>("occupied", "bool", occupied)?;
    same_shape("navigable and occupied", nav.shape(), occ.shape())?;
    if !(resolution_m.is_finite() && resolution_m > 0.0) {
        return Err(ToolError::value("resolution_m must be > 0").into());
    }
    let (h, w) = (nav.shape()[0], nav.shape()[1]);
    let (n, o) = (data(&nav), data(&occ));
    let reg = super::detach(py, || {
        planning::safe_region(
            h,
            w,
            &n,
            &o,
            agent_cell,
            (d_safe_m / resolution_m) as f32,
            (snap_radius_m / resolution_m) as f32,
        )
    })?;
    Ok((to_grid(py, h, w, reg.mask), reg.seed))
}

/// Frontier cells: cells of `region` (bool (H, W)) with a 4-neighbour that is not `known`.
#[pyfunction]
fn frontiers<'py>(
    py: Python<'py>,
    region: &Bound<'py, PyAny>,
    known: &Bound<'py, PyAny>,
) -> PyResult<Bound<'py, PyArray2<bool>>> {
    let r = array::<bool, Ix2>("region", "bool", region)?;
    let k = array::<bool, Ix2>("known", "bool", known)?;
    same_shape("region and known", r.shape(), k.shape())?;
    let (h, w) = (r.shape()[0], r.shape()[1]);
    let out = planning::frontiers(h, w, &data(&r), &data(&k))?;
    Ok(to_grid(py, h, w, out))
}

type CandidateTuple = ((usize, usize), f32, usize);

/// Semantic SLIC candidates (eq. semantic_slic_app) with the `slic_*` and `a_min_cells` settings
/// of `params`. `region`: bool (H, W); `value`: float32 (H, W); `features`: float32 (H, W, D)
/// unit vectors or None. Returns `(labels int32 (H, W),
/// [(cell (row, col), score J, area cells)])`: label = index of the kept 8-connected component,
/// -1 elsewhere; the cell is the component's cell nearest its centroid. GIL released.
#[pyfunction]
#[pyo3(signature = (region, value, params, features = None))]
fn semantic_slic<'py>(
    py: Python<'py>,
    region: &Bound<'py, PyAny>,
    value: &Bound<'py, PyAny>,
    params: &PyPlanParams,
    features: Option<&Bound<'py, PyAny>>,
) -> PyResult<(Bound<'py, PyArray2<i32>>, Vec<CandidateTuple>)> {
    let r = array::<bool, Ix2>("region", "bool", region)?;
    let v = array::<f32, Ix2>("value", "float32", value)?;
    same_shape("region and value", r.shape(), v.shape())?;
    let (h, w) = (r.shape()[0], r.shape()[1]);
    let vals = data(&v);
    if vals.iter().any(|x| !x.is_finite()) {
        return Err(ToolError::value("value has non-finite entries").into());
    }
    let (feat, d) = match features {
        Some(f) => {
            let ro = array::<f32, Ix3>("features", "float32", f)?;
            let view = ro.as_array();
            if view.shape()[0] != h || view.shape()[1] != w {
                return Err(ToolError::shape(format!(
                    "features {:?} do not match the region ({h}, {w})",
                    view.shape()
                ))
                .into());
            }
            let fv: Vec<f32> = view.iter().copied().collect();
            if fv.iter().any(|x| !x.is_finite()) {
                return Err(ToolError::value("features have non-finite entries").into());
            }
            (fv, view.shape()[2])
        }
        None => (Vec::new(), 0),
    };
    let reg = data(&r);
    let params = params.slic();
    let res = super::detach(py, || planning::semantic_slic(h, w, &reg, &vals, &feat, d, &params))?;
    let cands = res.candidates.iter().map(|c| (c.cell, c.score, c.area)).collect();
    Ok((to_grid(py, h, w, res.labels), cands))
}

/// Waypoint selection with hysteresis and loop suppression (Appendix map_planning_details) with
/// the `d_wp_m`, `d_cyc_*` and `hysteresis_margin` settings of `params`. `candidates`: `[((x, z), score)]` world metres; `previous`: `((x, z), score or None,
/// reachable, failed)` or None; `history`: `[((agent x, z), (waypoint x, z))]`. Returns a
/// `Selection`: `xz`, `index`, `score`, `reason` ("kept_previous" | "best" | "fallback" |
/// "no_candidate"), `suppressed`, `previous_reached`.
#[pyfunction]
#[pyo3(signature = (candidates, agent_xz, params, previous = None, history = Vec::new()))]
#[allow(clippy::type_complexity)]
fn select_waypoint(
    candidates: Vec<((f64, f64), f64)>,
    agent_xz: (f64, f64),
    params: &PyPlanParams,
    previous: Option<((f64, f64), Option<f64>, bool, bool)>,
    history: Vec<((f64, f64), (f64, f64))>,
) -> PyResult<PySelection> {
    let c: Vec<([f64; 2], f64)> = candidates.iter().map(|((x, z), s)| ([*x, *z], *s)).collect();
    let h: Vec<([f64; 2], [f64; 2])> = history.iter().map(|(a, b)| ([a.0, a.1], [b.0, b.1])).collect();
    let prev = previous.map(|((x, z), score, reachable, failed)| PreviousWaypoint {
        xz: [x, z],
        score,
        reachable,
        failed,
    });
    let p = params.select();
    Ok(PySelection::new(planning::select_waypoint(&c, prev, [agent_xz.0, agent_xz.1], &h, &p)?))
}

/// Short-term goal: steepest descent of `distance` (float32 (H, W), +inf outside the region)
/// from `start_cell` over the 8 neighbours (no corner cutting) for `horizon_cells` cells of
/// path. Returns `((row, col), path length in cells)` or None when the start is unreachable.
#[pyfunction]
fn short_term_goal(
    distance: &Bound<'_, PyAny>,
    start_cell: (usize, usize),
    horizon_cells: f32,
) -> PyResult<Option<((usize, usize), f32)>> {
    let d = array::<f32, Ix2>("distance", "float32", distance)?;
    let (h, w) = (d.shape()[0], d.shape()[1]);
    if h == 0 || w == 0 {
        return Err(ToolError::shape("distance is empty").into());
    }
    if start_cell.0 >= h || start_cell.1 >= w {
        return Err(ToolError::value(format!("start_cell {start_cell:?} is outside ({h}, {w})")).into());
    }
    if !(horizon_cells.is_finite() && horizon_cells >= 0.0) {
        return Err(ToolError::value("horizon_cells must be finite and >= 0").into());
    }
    let v = data(&d);
    if v.iter().any(|x| x.is_nan()) {
        return Err(ToolError::value("distance has NaN entries").into());
    }
    Ok(planning::short_term_goal(h, w, &v, start_cell, horizon_cells))
}

/// Discrete controller: heading error `e = wrap(yaw_towards(goal) - yaw_rad)` (Habitat yaw about
/// +y, yaw 0 faces -z, positive = left); FORWARD when `|e| <= tolerance_deg`, else TURN_LEFT
/// (e > 0) or TURN_RIGHT. Returns `(action, e in radians)`.
#[pyfunction]
fn discrete_action(
    agent_xz: (f64, f64),
    yaw_rad: f64,
    goal_xz: (f64, f64),
    tolerance_deg: f64,
) -> PyResult<(&'static str, f64)> {
    let (a, e) = planning::discrete_action(
        [agent_xz.0, agent_xz.1],
        yaw_rad,
        [goal_xz.0, goal_xz.1],
        tolerance_deg.to_radians(),
    )?;
    Ok((a.as_str(), e))
}

/// One planning step on a `LocalWindow` with `params` (`PlanParams`; the cell size is the
/// window's): safe region, semantic SLIC, waypoint selection, FMM from the waypoint stopped once
/// the agent's cell is settled, short-term goal, action. `previous`: `((x, z), failed)` of the
/// last waypoint or None; `history`: `[((agent x, z), (waypoint x, z))]`. Returns a
/// `PlanOutcome` with its (S, S) grids. GIL released.
#[pyfunction]
#[pyo3(signature = (window, agent_xz, yaw_rad, params, previous = None, history = Vec::new()))]
#[allow(clippy::type_complexity)]
fn plan_step(
    py: Python<'_>,
    window: &PyLocalWindow,
    agent_xz: (f64, f64),
    yaw_rad: f64,
    params: &PyPlanParams,
    previous: Option<((f64, f64), bool)>,
    history: Vec<((f64, f64), (f64, f64))>,
) -> PyResult<PyPlanOutcome> {
    let params = params.core(window.resolution_m);
    let prev = previous.map(|((x, z), failed)| ([x, z], failed));
    let hist: Vec<([f64; 2], [f64; 2])> = history.iter().map(|(a, b)| ([a.0, a.1], [b.0, b.1])).collect();
    let win = &window.inner;
    let out = super::detach(py, || {
        planning::plan_step(win, [agent_xz.0, agent_xz.1], yaw_rad, prev, &hist, &params)
    })?;
    Ok(PyPlanOutcome::new(out, win.size, true))
}

/// Registers the planning functions.
pub fn register(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(fmm_distance, m)?)?;
    m.add_function(wrap_pyfunction!(safe_region, m)?)?;
    m.add_function(wrap_pyfunction!(frontiers, m)?)?;
    m.add_function(wrap_pyfunction!(semantic_slic, m)?)?;
    m.add_function(wrap_pyfunction!(select_waypoint, m)?)?;
    m.add_function(wrap_pyfunction!(short_term_goal, m)?)?;
    m.add_function(wrap_pyfunction!(discrete_action, m)?)?;
    m.add_function(wrap_pyfunction!(plan_step, m)?)?;
    Ok(())
}
