//! Waypoint selection with hysteresis and loop suppression (paper §Semantic Waypoint Selection,
//! Appendix Waypoint History and Loop Suppression), the short-term goal on the Fast Marching
//! field and the discrete controller (paper §FMM Planning and Action Execution).
//!
//! Yaw convention (Habitat): `yaw_rad` is the rotation about world +y; yaw 0 faces -z and the
//! heading of yaw `psi` is `(-sin psi, 0, -cos psi)`. A positive yaw change turns the agent
//! left (counter-clockwise seen from above).

use crate::error::{ToolError, ToolResult};

/// Parameters of [`select_waypoint`] (values: `graph.config.MappingConfig.plan_params()`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SelectParams {
    /// `d_wp`: a waypoint closer than this to the agent is reached.
    pub d_wp_m: f64,
    /// `d_cyc,pos`: the agent is back at an earlier decision state within this distance.
    pub d_cyc_pos_m: f64,
    /// `d_cyc,wp`: a candidate repeats the waypoint chosen there within this distance.
    pub d_cyc_wp_m: f64,
    /// Hysteresis: the previous waypoint is kept while its score is at least the best new score
    /// minus this margin (not in the paper).
    pub hysteresis_margin: f64,
}

/// The paper's values, for the unit tests only: callers pass `graph.config.MappingConfig`'s.
#[cfg(test)]
impl Default for SelectParams {
    fn default() -> Self {
        Self { d_wp_m: 0.25, d_cyc_pos_m: 0.50, d_cyc_wp_m: 0.30, hysteresis_margin: 0.05 }
    }
}

/// The waypoint of the previous decision, re-evaluated on the current map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PreviousWaypoint {
    pub xz: [f64; 2],
    /// Its updated score `J`, `None` if it lost all semantic support.
    pub score: Option<f64>,
    /// Still inside the safe reachable region.
    pub reachable: bool,
    /// Associated with a detected navigation failure.
    pub failed: bool,
}

/// Why [`select_waypoint`] chose what it chose.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum SelectReason {
    /// The previous waypoint is still valid and competitive (hysteresis).
    KeptPrevious,
    /// The best candidate after loop suppression.
    Best,
    /// Loop suppression removed every candidate: the best before suppression.
    Fallback,
    /// No candidate at all (and no valid previous waypoint).
    NoCandidate,
}

impl SelectReason {
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::KeptPrevious => "kept_previous",
            Self::Best => "best",
            Self::Fallback => "fallback",
            Self::NoCandidate => "no_candidate",
        }
    }
}

/// Outcome of [`select_waypoint`].
#[derive(Debug, Clone, PartialEq)]
pub struct Selection {
    /// Chosen waypoint, world `(x, z)` metres.
    pub xz: Option<[f64; 2]>,
    /// Index of the chosen candidate (`None` when the previous waypoint was kept or none).
    pub index: Option<usize>,
    pub score: Option<f64>,
    pub reason: SelectReason,
    /// Candidates removed as loop repeats.
    pub suppressed: usize,
    /// Whether the previous waypoint was reached (distance <= d_wp).
    pub previous_reached: bool,
}

#[inline]
fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt()
}

/// Picks the next waypoint among `candidates` (world `(x, z)`, score `J`).
///
/// Candidates within `d_wp` of the agent count as already reached and are skipped. A candidate
/// is a loop repeat when some history pair `(p, w)` has `|agent - p| < d_cyc,pos` and
/// `|candidate - w| < d_cyc,wp`; repeats are suppressed unless that leaves nothing, in which
/// case the best candidate before suppression is the fallback. The previous waypoint is kept
/// while it is reachable, not reached, not failed and scores at least the best new score minus
/// the hysteresis margin.
pub fn select_waypoint(
    candidates: &[([f64; 2], f64)],
    previous: Option<PreviousWaypoint>,
    agent_xz: [f64; 2],
    history: &[([f64; 2], [f64; 2])],
    p: &SelectParams,
) -> ToolResult<Selection> {
    let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
    if !finite(&agent_xz) || candidates.iter().any(|(xz, s)| !finite(xz) || !s.is_finite()) {
        return Err(ToolError::value("agent and candidate positions and scores must be finite"));
    }
    if history.iter().any(|(a, b)| !finite(a) || !finite(b)) {
        return Err(ToolError::value("history positions must be finite"));
    }
    let argmax = |it: &mut dyn Iterator<Item = usize>| {
        it.fold(None, |best: Option<usize>, i| match best {
            Some(b) if candidates[b].1 >= candidates[i].1 => Some(b),
            _ => Some(i),
        })
    };
    let open: Vec<usize> =
        (0..candidates.len()).filter(|&i| dist(candidates[i].0, agent_xz) > p.d_wp_m).collect();
    let is_loop = |i: usize| {
        history.iter().any(|(pos, wp)| {
            dist(agent_xz, *pos) < p.d_cyc_pos_m && dist(candidates[i].0, *wp) < p.d_cyc_wp_m
        })
    };
    let kept: Vec<usize> = open.iter().copied().filter(|&i| !is_loop(i)).collect();
    let suppressed = open.len() - kept.len();
    let (best, reason) = match argmax(&mut kept.iter().copied()) {
        Some(b) => (Some(b), SelectReason::Best),
        None => match argmax(&mut open.iter().copied()) {
            Some(b) => (Some(b), SelectReason::Fallback),
            None => (None, SelectReason::NoCandidate),
        },
    };
    let mut previous_reached = false;
    if let Some(prev) = previous {
        if !finite(&prev.xz) {
            return Err(ToolError::value("previous waypoint must be finite"));
        }
        previous_reached = dist(prev.xz, agent_xz) <= p.d_wp_m;
        let competitive = match (prev.score, best) {
            (Some(s), Some(b)) => s >= candidates[b].1 - p.hysteresis_margin,
            (Some(_), None) => true,
            (None, _) => false,
        };
        if prev.reachable && !prev.failed && !previous_reached && competitive {
            return Ok(Selection {
                xz: Some(prev.xz),
                index: None,
                score: prev.score,
                reason: SelectReason::KeptPrevious,
                suppressed,
                previous_reached,
            });
        }
    }
    Ok(Selection {
        xz: best.map(|b| candidates[b].0),
        index: best,
        score: best.map(|b| candidates[b].1),
        reason,
        suppressed,
        previous_reached,
    })
}

/// The short-term goal: from `start` (row, col), follow the steepest descent of the distance
/// field `dist` (row-major `h x w`, `+inf` outside the region) over the 8 neighbours, one cell
/// at a time (diagonal moves only when both side cells are finite: no corner cutting), until
/// the path is `horizon_cells` long or the field's minimum is reached. Returns the goal cell
/// and the path length in cells; `None` when `start` is unreachable.
pub fn short_term_goal(
    h: usize,
    w: usize,
    dist: &[f32],
    start: (usize, usize),
    horizon_cells: f32,
) -> Option<((usize, usize), f32)> {
    let at = |r: usize, c: usize| dist[r * w + c];
    if !at(start.0, start.1).is_finite() {
        return None;
    }
    let (mut r, mut c) = start;
    let mut length = 0.0f32;
    while length < horizon_cells {
        let here = at(r, c);
        let mut best: Option<(usize, usize, f32, f32)> = None;
        for dr in -1isize..=1 {
            for dc in -1isize..=1 {
                if dr == 0 && dc == 0 {
                    continue;
                }
                let (rr, cc) = (r as isize + dr, c as isize + dc);
                if rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                    continue;
                }
                let (rr, cc) = (rr as usize, cc as usize);
                let v = at(rr, cc);
                if !v.is_finite() {
                    continue;
                }
                let diagonal = dr != 0 && dc != 0;
                if diagonal && !(at(rr, c).is_finite() && at(r, cc).is_finite()) {
                    continue;
                }
                let step = if diagonal { std::f32::consts::SQRT_2 } else { 1.0 };
                // steepest descent: largest drop per unit length
                let slope = (here - v) / step;
                if slope > 0.0 && best.is_none_or(|b| slope > b.3) {
                    best = Some((rr, cc, step, slope));
                }
            }
        }
        match best {
            Some((rr, cc, step, _)) => {
                r = rr;
                c = cc;
                length += step;
            }
            None => break,
        }
    }
    Some(((r, c), length))
}

/// Discrete actions of the controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Action {
    Forward,
    TurnLeft,
    TurnRight,
}

impl Action {
    pub fn as_str(&self) -> &'static str {
        match self {
            Self::Forward => "FORWARD",
            Self::TurnLeft => "TURN_LEFT",
            Self::TurnRight => "TURN_RIGHT",
        }
    }
}

/// Wraps an angle to `(-pi, pi]`.
pub fn wrap_angle(a: f64) -> f64 {
    let t = std::f64::consts::TAU;
    let mut x = a.rem_euclid(t);
    if x > std::f64::consts::PI {
        x -= t;
    }
    x
}

/// Yaw (Habitat convention, see the module docs) of the direction from `from_xz` to `to_xz`.
pub fn yaw_towards(from_xz: [f64; 2], to_xz: [f64; 2]) -> f64 {
    let (dx, dz) = (to_xz[0] - from_xz[0], to_xz[1] - from_xz[1]);
    (-dx).atan2(-dz)
}

/// The controller: heading error `e = wrap(yaw_towards(agent, goal) - yaw)`; FORWARD when
/// `|e| <= tolerance_rad`, else TURN_LEFT for `e > 0` and TURN_RIGHT for `e < 0`. Returns the
/// action and `e` in radians. A goal at the agent's position gives FORWARD with `e = 0`.
pub fn discrete_action(
    agent_xz: [f64; 2],
    yaw_rad: f64,
    goal_xz: [f64; 2],
    tolerance_rad: f64,
) -> ToolResult<(Action, f64)> {
    if !(agent_xz.iter().chain(&goal_xz).all(|v| v.is_finite()) && yaw_rad.is_finite()) {
        return Err(ToolError::value("agent, yaw and goal must be finite"));
    }
    if !(tolerance_rad.is_finite() && tolerance_rad >= 0.0) {
        return Err(ToolError::value("tolerance must be finite and >= 0"));
    }
    if dist(agent_xz, goal_xz) < 1e-9 {
        return Ok((Action::Forward, 0.0));
    }
    let e = wrap_angle(yaw_towards(agent_xz, goal_xz) - yaw_rad);
    let a = if e.abs() <= tolerance_rad {
        Action::Forward
    } else if e > 0.0 {
        Action::TurnLeft
    } else {
        Action::TurnRight
    };
    Ok((a, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    #[test]
    fn habitat_yaw_convention() {
        // yaw 0 faces -z: a goal straight ahead at -z is FORWARD
        assert_eq!(discrete_action([0.0, 0.0], 0.0, [0.0, -1.0], 0.2).unwrap().0, Action::Forward);
        // the agent's left at yaw 0 is -x
        let (a, e) = discrete_action([0.0, 0.0], 0.0, [-1.0, 0.0], 0.2).unwrap();
        assert_eq!(a, Action::TurnLeft);
        assert!((e - FRAC_PI_2).abs() < 1e-12);
        assert_eq!(discrete_action([0.0, 0.0], 0.0, [1.0, 0.0], 0.2).unwrap().0, Action::TurnRight);
        // after turning left by 90 degrees the agent faces -x
        assert_eq!(discrete_action([0.0, 0.0], FRAC_PI_2, [-1.0, 0.0], 0.2).unwrap().0, Action::Forward);
        // behind: the error wraps to +-pi
        let (_, e) = discrete_action([0.0, 0.0], 0.0, [0.0, 1.0], 0.2).unwrap();
        assert!((e.abs() - std::f64::consts::PI).abs() < 1e-12);
        assert!(discrete_action([0.0, f64::NAN], 0.0, [0.0, 1.0], 0.2).is_err());
    }

    #[test]
    fn hysteresis_and_loop_suppression() {
        let p = SelectParams::default();
        let cands = [([2.0, 0.0], 0.5), ([0.0, 3.0], 0.9), ([0.1, 0.1], 1.0)];
        // the candidate at the agent is reached and skipped; best is index 1
        let s = select_waypoint(&cands, None, [0.0, 0.0], &[], &p).unwrap();
        assert_eq!((s.index, s.reason), (Some(1), SelectReason::Best));
        // previous waypoint competitive: kept
        let prev = PreviousWaypoint { xz: [2.0, 0.0], score: Some(0.88), reachable: true, failed: false };
        let s = select_waypoint(&cands, Some(prev), [0.0, 0.0], &[], &p).unwrap();
        assert_eq!((s.reason, s.xz), (SelectReason::KeptPrevious, Some([2.0, 0.0])));
        // lost support, unreachable, failed or reached: replaced
        for prev in [
            PreviousWaypoint { score: Some(0.5), ..prev },
            PreviousWaypoint { reachable: false, ..prev },
            PreviousWaypoint { failed: true, ..prev },
            PreviousWaypoint { score: None, ..prev },
            PreviousWaypoint { xz: [0.1, 0.0], ..prev },
        ] {
            let s = select_waypoint(&cands, Some(prev), [0.0, 0.0], &[], &p).unwrap();
            assert_eq!(s.index, Some(1), "{prev:?}");
        }
        // we were here before and chose near [0, 3]: suppressed, next best chosen
        let hist = [([0.2, 0.0], [0.0, 2.8])];
        let s = select_waypoint(&cands, None, [0.0, 0.0], &hist, &p).unwrap();
        assert_eq!((s.index, s.suppressed), (Some(0), 1));
        // history far from the agent: no suppression
        let far = [([5.0, 5.0], [0.0, 2.8])];
        assert_eq!(select_waypoint(&cands, None, [0.0, 0.0], &far, &p).unwrap().index, Some(1));
        // everything suppressed: fallback to the best before suppression
        let all = [([0.0, 0.0], [0.0, 3.0]), ([0.0, 0.0], [2.0, 0.0])];
        let s = select_waypoint(&cands, None, [0.0, 0.0], &all, &p).unwrap();
        assert_eq!((s.index, s.reason), (Some(1), SelectReason::Fallback));
        let s = select_waypoint(&[], None, [0.0, 0.0], &[], &p).unwrap();
        assert_eq!(s.reason, SelectReason::NoCandidate);
    }

    #[test]
    fn descent_follows_the_field_around_a_wall() {
        use crate::planning::fmm::{fmm_distance, FmmOptions};
        use ndarray::Array2;
        let (h, w) = (30, 30);
        let mut trav = Array2::from_elem((h, w), true);
        for c in 0..25 {
            trav[[15, c]] = false;
        }
        let mut src = Array2::from_elem((h, w), false);
        src[[25, 5]] = true;
        let d =
            fmm_distance(&trav.view(), &src.view(), &FmmOptions { resolution_m: 1.0, ..Default::default() })
                .unwrap();
        let flat = d.as_slice().unwrap();
        // from (5, 5) the path must go around the wall's end at column 25
        let (goal, len) = short_term_goal(h, w, flat, (5, 5), 1000.0).unwrap();
        assert_eq!(goal, (25, 5));
        assert!(len > 2.0 * 19.0, "path {len} is too short to go around the wall");
        let (g, l) = short_term_goal(h, w, flat, (5, 5), 5.0).unwrap();
        assert!((5.0..5.0 + std::f32::consts::SQRT_2).contains(&l));
        assert!(d[[g.0, g.1]] < d[[5, 5]]);
        let blocked = short_term_goal(h, w, flat, (15, 3), 5.0);
        assert!(blocked.is_none());
    }
}
