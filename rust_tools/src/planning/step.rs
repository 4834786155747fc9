//! One planning step on a local window (paper §Waypoint Selection and Local Planning): safe
//! region -> semantic SLIC candidates -> waypoint selection -> Fast Marching field from the
//! waypoint, stopped once the agent's cell is settled -> short-term goal -> discrete action.

use std::time::Instant;

use crate::error::{ToolError, ToolResult};
use crate::mapping::{GlobalMap, LocalWindow};
use crate::planning::fmm::FmmWorkspace;
use crate::planning::local::{
    discrete_action, select_waypoint, short_term_goal, Action, PreviousWaypoint, SelectParams, Selection,
};
use crate::planning::region::{safe_region, SafeRegion};
use crate::planning::slic::{semantic_slic, SlicParams, SlicResult};

/// Parameters of [`plan_step`] (values: `graph.config.MappingConfig.plan_params()`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanParams {
    pub resolution_m: f64,
    /// `d_safe` of eq. feasible_region.
    pub d_safe_m: f64,
    /// How far the region seed may move off an unsafe agent cell.
    pub snap_radius_m: f64,
    pub slic: SlicParams,
    pub select: SelectParams,
    /// Length of the descent path that defines the short-term goal.
    pub horizon_m: f64,
    /// Controller tolerance on the heading error.
    pub turn_tolerance_rad: f64,
    pub fmm_order: u8,
}

/// The paper's values, for the unit tests only: callers pass `graph.config.MappingConfig`'s.
#[cfg(test)]
impl Default for PlanParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            d_safe_m: 0.25,
            snap_radius_m: 0.5,
            slic: SlicParams::default(),
            select: SelectParams::default(),
            horizon_m: 1.0,
            turn_tolerance_rad: 15f64.to_radians(),
            fmm_order: 2,
        }
    }
}

/// Everything one step computed.
#[derive(Debug, Clone)]
pub struct PlanOutcome {
    pub region: SafeRegion,
    pub slic: SlicResult,
    /// World `(x, z)` and score of each candidate, in SLIC label order.
    pub candidates_xz: Vec<([f64; 2], f64)>,
    pub selection: Selection,
    /// Window cell of the chosen waypoint.
    pub waypoint_cell: Option<(usize, usize)>,
    /// Geodesic distance to the waypoint, metres, row-major window; `+inf` outside the region
    /// or beyond the agent's settled distance (early exit). Empty without a waypoint.
    pub distance_m: Vec<f32>,
    /// Geodesic distance from the agent's (seed) cell to the waypoint, metres; `None` without a
    /// waypoint or when the agent's cell was not reached.
    pub waypoint_distance_m: Option<f64>,
    pub fmm_settled: usize,
    pub goal_cell: Option<(usize, usize)>,
    pub goal_xz: Option<[f64; 2]>,
    pub path_length_m: f64,
    pub action: Option<Action>,
    pub heading_error_rad: f64,
    /// Milliseconds spent in: region, slic, select, fmm, goal + action.
    pub stage_ms: [f64; 5],
}

fn ms_since(t: Instant) -> f64 {
    t.elapsed().as_secs_f64() * 1e3
}

impl PlanParams {
    fn validate(&self) -> ToolResult<()> {
        let vals =
            [self.resolution_m, self.d_safe_m, self.snap_radius_m, self.horizon_m, self.turn_tolerance_rad];
        if vals.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || self.resolution_m <= 0.0 {
            return Err(ToolError::value("plan parameters must be finite and >= 0 (resolution > 0)"));
        }
        Ok(())
    }
}

/// Window cell of world `(x, z)`, or `None` outside the window.
pub fn window_cell(win: &LocalWindow, resolution_m: f64, xz: [f64; 2]) -> Option<(usize, usize)> {
    let row = (xz[1] / resolution_m).round() as i64 - win.origin.0;
    let col = (xz[0] / resolution_m).round() as i64 - win.origin.1;
    let s = win.size as i64;
    (row >= 0 && col >= 0 && row < s && col < s).then_some((row as usize, col as usize))
}

/// World `(x, z)` of the centre of window cell `(row, col)` (eq. gtm_unproject_app).
pub fn cell_xz(win: &LocalWindow, resolution_m: f64, cell: (usize, usize)) -> [f64; 2] {
    [
        (win.origin.1 + cell.1 as i64) as f64 * resolution_m,
        (win.origin.0 + cell.0 as i64) as f64 * resolution_m,
    ]
}

/// Where SLIC reads the semantic features from.
#[derive(Debug, Clone, Copy)]
pub enum FeatureSource<'a> {
    /// No feature term.
    None,
    /// The window's own feature layer (`win.feature`).
    Window,
    /// Straight from the map, only for the region's bounding box (no full-window copy).
    Map(&'a GlobalMap),
}

/// Bounding box `[r0, r1) x [c0, c1)` of the true cells of `mask` plus `extra`, grown by
/// `margin` cells and clipped to the `h x w` grid.
fn bbox(
    h: usize,
    w: usize,
    mask: &[bool],
    extra: (usize, usize),
    margin: usize,
) -> (usize, usize, usize, usize) {
    let (mut r0, mut r1, mut c0, mut c1) = (extra.0, extra.0, extra.1, extra.1);
    for (r, row) in mask.chunks_exact(w).enumerate() {
        if let (Some(a), Some(b)) = (row.iter().position(|&m| m), row.iter().rposition(|&m| m)) {
            r0 = r0.min(r);
            r1 = r1.max(r);
            c0 = c0.min(a);
            c1 = c1.max(b);
        }
    }
    (r0.saturating_sub(margin), (r1 + margin + 1).min(h), c0.saturating_sub(margin), (c1 + margin + 1).min(w))
}

fn crop<T: Copy>(src: &[T], w: usize, b: (usize, usize, usize, usize), d: usize) -> Vec<T> {
    let mut out = Vec::with_capacity((b.1 - b.0) * (b.3 - b.2) * d);
    for r in b.0..b.1 {
        out.extend_from_slice(&src[(r * w + b.2) * d..(r * w + b.3) * d]);
    }
    out
}

fn uncrop<T: Copy>(src: &[T], h: usize, w: usize, b: (usize, usize, usize, usize), fill: T) -> Vec<T> {
    let mut out = vec![fill; h * w];
    let bw = b.3 - b.2;
    for (i, r) in (b.0..b.1).enumerate() {
        out[r * w + b.2..r * w + b.3].copy_from_slice(&src[i * bw..(i + 1) * bw]);
    }
    out
}

/// Runs one planning step. `previous`: the previous waypoint (world `(x, z)`) and whether it is
/// associated with a navigation failure; `history`: earlier `(agent, waypoint)` pairs.
///
/// The work is restricted to where it can matter: the clearance transform and the region to
/// the bounding box of the navigable cells (grown by the clearance and snap margins, so the
/// result is the same as on the whole window), SLIC and the Fast Marching field to the
/// region's bounding box, and the field stops once the agent's cell is settled.
pub fn plan_step(
    win: &LocalWindow,
    agent_xz: [f64; 2],
    yaw_rad: f64,
    previous: Option<([f64; 2], bool)>,
    history: &[([f64; 2], [f64; 2])],
    p: &PlanParams,
) -> ToolResult<PlanOutcome> {
    let src = if win.feature_dim > 0 { FeatureSource::Window } else { FeatureSource::None };
    plan_step_with(win, src, agent_xz, yaw_rad, previous, history, p)
}

/// [`plan_step`] with an explicit [`FeatureSource`].
#[allow(clippy::too_many_arguments)]
pub fn plan_step_with(
    win: &LocalWindow,
    features: FeatureSource<'_>,
    agent_xz: [f64; 2],
    yaw_rad: f64,
    previous: Option<([f64; 2], bool)>,
    history: &[([f64; 2], [f64; 2])],
    p: &PlanParams,
) -> ToolResult<PlanOutcome> {
    p.validate()?;
    if !(agent_xz.iter().all(|v| v.is_finite()) && yaw_rad.is_finite()) {
        return Err(ToolError::value("agent position and yaw must be finite"));
    }
    let (h, w) = (win.size, win.size);
    let res = p.resolution_m;
    let agent = window_cell(win, res, agent_xz)
        .ok_or_else(|| ToolError::value(format!("agent {agent_xz:?} is outside the local window")))?;

    let t = Instant::now();
    let navigable = win.navigable();
    let d_safe = (p.d_safe_m / res) as f32;
    let snap = (p.snap_radius_m / res) as f32;
    let margin = (d_safe.ceil() + snap.ceil()) as usize + 2;
    let b = bbox(h, w, &navigable, agent, margin);
    let (bh, bw) = (b.1 - b.0, b.3 - b.2);
    let th = win.occ_threshold;
    let occ_crop: Vec<bool> = crop(&win.occ, w, b, 1).iter().map(|&l| l > th).collect();
    let nav_crop = crop(&navigable, w, b, 1);
    let reg = safe_region(bh, bw, &nav_crop, &occ_crop, (agent.0 - b.0, agent.1 - b.2), d_safe, snap)?;
    let region = SafeRegion {
        mask: uncrop(&reg.mask, h, w, b, false),
        area: reg.area,
        seed: reg.seed.map(|(r, c)| (r + b.0, c + b.2)),
    };
    let t_region = ms_since(t);

    let t = Instant::now();
    let rb = bbox(h, w, &region.mask, region.seed.unwrap_or(agent), 0);
    let (rh, rw) = (rb.1 - rb.0, rb.3 - rb.2);
    let region_crop = crop(&region.mask, w, rb, 1);
    let value_crop = crop(&win.value, w, rb, 1);
    let (feat_crop, d) = match features {
        FeatureSource::None => (Vec::new(), 0),
        FeatureSource::Window => (crop(&win.feature, w, rb, win.feature_dim), win.feature_dim),
        FeatureSource::Map(m) => {
            let mut buf = Vec::new();
            m.fill_features((win.origin.0 + rb.0 as i64, win.origin.1 + rb.2 as i64), rh, rw, &mut buf);
            (buf, m.params().feature_dim)
        }
    };
    let mut slic = semantic_slic(rh, rw, &region_crop, &value_crop, &feat_crop, d, &p.slic)?;
    slic.labels = uncrop(&slic.labels, h, w, rb, -1);
    for c in slic.candidates.iter_mut() {
        c.cell = (c.cell.0 + rb.0, c.cell.1 + rb.2);
        c.centroid = (c.centroid.0 + rb.0 as f32, c.centroid.1 + rb.2 as f32);
    }
    let candidates_xz: Vec<([f64; 2], f64)> =
        slic.candidates.iter().map(|c| (cell_xz(win, res, c.cell), c.score as f64)).collect();
    let t_slic = ms_since(t);

    let t = Instant::now();
    let prev = match previous {
        Some((xz, failed)) => {
            if !xz.iter().all(|v| v.is_finite()) {
                return Err(ToolError::value("previous waypoint must be finite"));
            }
            let cell = window_cell(win, res, xz);
            let reachable = cell.is_some_and(|(r, c)| region.mask[r * w + c]);
            let score = cell.and_then(|(r, c)| {
                let l = slic.labels[r * w + c];
                (l >= 0).then(|| slic.candidates[l as usize].score as f64)
            });
            Some(PreviousWaypoint { xz, score, reachable, failed })
        }
        None => None,
    };
    let selection = select_waypoint(&candidates_xz, prev, agent_xz, history, &p.select)?;
    let waypoint_cell = selection.xz.and_then(|xz| window_cell(win, res, xz));
    let t_select = ms_since(t);

    let t = Instant::now();
    let mut distance_m = Vec::new();
    let mut fmm_settled = 0;
    let start = region.seed;
    if let (Some(wp), Some(st)) = (waypoint_cell, start) {
        // the field lives in the region's bounding box; the waypoint is inside the region
        // (a candidate or a reachable previous waypoint)
        let mut src = vec![false; rh * rw];
        if (rb.0..rb.1).contains(&wp.0) && (rb.2..rb.3).contains(&wp.1) {
            src[(wp.0 - rb.0) * rw + (wp.1 - rb.2)] = true;
        }
        let mut ws: FmmWorkspace = FmmWorkspace::default();
        let stop = (st.0 - rb.0) * rw + (st.1 - rb.2);
        let stats = ws.march(rh, rw, &region_crop, &src, p.fmm_order, Some(stop), None);
        fmm_settled = stats.settled;
        let mut field = vec![0.0; rh * rw];
        ws.write_distance(res as f32, &mut field);
        distance_m = uncrop(&field, h, w, rb, f32::INFINITY);
    }
    let waypoint_distance_m = start
        .filter(|_| !distance_m.is_empty())
        .map(|st| distance_m[st.0 * w + st.1] as f64)
        .filter(|d| d.is_finite());
    let t_fmm = ms_since(t);

    let t = Instant::now();
    let (mut goal_cell, mut goal_xz, mut path_length_m, mut action, mut heading_error_rad) =
        (None, None, 0.0, None, 0.0);
    if let Some(st) = start {
        if !distance_m.is_empty() {
            if let Some((g, len)) = short_term_goal(h, w, &distance_m, st, (p.horizon_m / res) as f32) {
                let gxz = if g == st { selection.xz.unwrap_or(agent_xz) } else { cell_xz(win, res, g) };
                let (a, e) = discrete_action(agent_xz, yaw_rad, gxz, p.turn_tolerance_rad)?;
                goal_cell = Some(g);
                goal_xz = Some(gxz);
                path_length_m = len as f64 * res;
                action = Some(a);
                heading_error_rad = e;
            }
        }
    }
    let t_goal = ms_since(t);

    Ok(PlanOutcome {
        region,
        slic,
        candidates_xz,
        selection,
        waypoint_cell,
        distance_m,
        waypoint_distance_m,
        fmm_settled,
        goal_cell,
        goal_xz,
        path_length_m,
        action,
        heading_error_rad,
        stage_ms: [t_region, t_slic, t_select, t_fmm, t_goal],
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::{GlobalMap, MapParams, Semantics};

    /// A 6 m x 6 m room with a wall across its middle (gap on the +x side) and a valuable area
    /// behind the wall; the agent starts in front of it.
    fn room() -> GlobalMap {
        let mut m = GlobalMap::new(MapParams { feature_dim: 0, ..Default::default() }).unwrap();
        let mut pts = Vec::new();
        let mut vals = Vec::new();
        let mut x = -3.0f32;
        while x <= 3.0 {
            let mut z = -3.0f32;
            while z <= 3.0 {
                let wall = z.abs() < 0.06 && x < 1.5;
                let border = x.abs() > 2.95 || z.abs() > 2.95;
                pts.push([x, if wall || border { 0.8 } else { 0.0 }, z]);
                vals.push(if z < -1.0 { 0.9 } else { 0.1 });
                z += 0.05;
            }
            x += 0.05;
        }
        let conf = vec![1.0; pts.len()];
        m.integrate(&pts, &conf, 0.0, Semantics { values: Some(&vals), features: None }).unwrap();
        m
    }

    #[test]
    fn plans_around_the_wall_towards_value() {
        let m = room();
        let agent = [-1.0, 1.5];
        let mut win = LocalWindow::default();
        m.fill_window(m.world_to_cell(agent[0], agent[1]).unwrap(), 160, false, &mut win);
        let out = plan_step(&win, agent, 0.0, None, &[], &PlanParams::default()).unwrap();
        assert!(out.region.area > 1000);
        let wp = out.selection.xz.expect("a waypoint");
        assert!(wp[1] < -1.0, "waypoint {wp:?} should be in the valuable area behind the wall");
        // the agent faces -z (towards the wall); the field leads around the gap at x > 1.5
        let goal = out.goal_xz.unwrap();
        assert!(goal[0] > agent[0], "short-term goal {goal:?} should head towards the gap");
        assert!(out.action.is_some());
        // geodesic distance at the agent is at least the detour through the gap
        let ac = window_cell(&win, 0.05, agent).unwrap();
        let d_agent = out.distance_m[ac.0 * 160 + ac.1] as f64;
        let detour = ((1.75 - agent[0]).powi(2) + agent[1].powi(2)).sqrt()
            + ((wp[0] - 1.75).powi(2) + wp[1].powi(2)).sqrt();
        assert!(d_agent >= detour - 0.1, "{d_agent} < {detour}");
        assert!(out.fmm_settled < out.region.area, "early exit once the agent is settled");
        // the region keeps clear of the wall by d_safe
        for (i, &inside) in out.region.mask.iter().enumerate() {
            if inside {
                let xz = cell_xz(&win, 0.05, (i / 160, i % 160));
                assert!(
                    !(xz[1].abs() < 0.25 + 0.06 && xz[0] < 1.5 - 0.0),
                    "cell {xz:?} too close to the wall"
                );
            }
        }
        // hysteresis: planning again with the chosen waypoint keeps it
        let again = plan_step(&win, agent, 0.0, Some((wp, false)), &[], &PlanParams::default()).unwrap();
        assert_eq!(again.selection.xz, Some(wp));
        assert_eq!(again.selection.reason.as_str(), "kept_previous");
        let failed =
            plan_step(&win, agent, 0.0, Some((wp, true)), &[(agent, wp)], &PlanParams::default()).unwrap();
        assert_ne!(failed.selection.xz, Some(wp));
    }

    #[test]
    fn cropped_planning_equals_planning_on_the_whole_window() {
        let m = room();
        let agent = [-1.0, 1.5];
        let mut win = LocalWindow::default();
        m.fill_window(m.world_to_cell(agent[0], agent[1]).unwrap(), 200, false, &mut win);
        let out = plan_step(&win, agent, 0.0, None, &[], &PlanParams::default()).unwrap();
        let nav = win.navigable();
        let occ = win.occupied();
        let ac = window_cell(&win, 0.05, agent).unwrap();
        let full = safe_region(200, 200, &nav, &occ, ac, 5.0, 10.0).unwrap();
        assert_eq!(full.mask, out.region.mask);
        assert_eq!(full.seed, out.region.seed);
        let slic = semantic_slic(200, 200, &full.mask, &win.value, &[], 0, &SlicParams::default()).unwrap();
        let scores: Vec<f32> = slic.candidates.iter().map(|c| c.score).collect();
        let ours: Vec<f32> = out.slic.candidates.iter().map(|c| c.score).collect();
        assert_eq!(scores.len(), ours.len());
    }

    #[test]
    fn outside_window_is_an_error() {
        let m = room();
        let mut win = LocalWindow::default();
        m.fill_window((0, 0), 40, false, &mut win);
        assert!(plan_step(&win, [10.0, 10.0], 0.0, None, &[], &PlanParams::default()).is_err());
    }
}
