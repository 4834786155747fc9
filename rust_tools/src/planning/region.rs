//! The safe reachable region `R_t` of eq. feasible_region and its frontiers.
//!
//! `R_t = CC({x | navigable(x), not occupied(x), dist(x, occupied) > d_safe}, p_t)`: the
//! clearance is an exact Euclidean distance transform of the occupied cells (Felzenszwalb &
//! Huttenlocher), the connected component is 4-connected (the connectivity of the Fast Marching
//! front that later runs inside the region).

use std::collections::VecDeque;

use crate::error::{ToolError, ToolResult};
use crate::planning::edt::squared_edt;

/// The region and how it was seeded.
#[derive(Debug, Clone, PartialEq)]
pub struct SafeRegion {
    /// Row-major `h * w` mask of `R_t`.
    pub mask: Vec<bool>,
    /// Cells in the region.
    pub area: usize,
    /// Cell the flood fill started from: the agent's cell, or the nearest safe cell within the
    /// snap radius when the agent's own cell is not safe; `None` when the region is empty.
    pub seed: Option<(usize, usize)>,
}

/// Computes `R_t` on a row-major `h x w` window.
///
/// `navigable`: traversable and not occupied; `occupied`: obstacle cells; `agent`: the agent's
/// cell; `d_safe_cells`: clearance in cells (strictly greater is required). When the agent's
/// cell itself fails the clearance test (it stands closer than `d_safe` to an obstacle) the
/// component of the nearest safe cell within `snap_radius_cells` is used instead (not in the
/// paper: without it the agent could never leave a wall it brushed against).
pub fn safe_region(
    h: usize,
    w: usize,
    navigable: &[bool],
    occupied: &[bool],
    agent: (usize, usize),
    d_safe_cells: f32,
    snap_radius_cells: f32,
) -> ToolResult<SafeRegion> {
    if navigable.len() != h * w || occupied.len() != h * w {
        return Err(ToolError::shape(format!("navigable and occupied must both have {h}x{w} cells")));
    }
    if h == 0 || w == 0 {
        return Err(ToolError::shape("the window is empty"));
    }
    if agent.0 >= h || agent.1 >= w {
        return Err(ToolError::value(format!("agent cell {agent:?} is outside the {h}x{w} window")));
    }
    let ok = |v: f32| v.is_finite() && v >= 0.0;
    if !(ok(d_safe_cells) && ok(snap_radius_cells)) {
        return Err(ToolError::value("d_safe and the snap radius must be finite and >= 0"));
    }
    let d2 = squared_edt(h, w, occupied);
    let limit = d_safe_cells * d_safe_cells;
    let safe: Vec<bool> = (0..h * w).map(|i| navigable[i] && !occupied[i] && d2[i] > limit).collect();
    let seed = if safe[agent.0 * w + agent.1] {
        Some(agent)
    } else {
        nearest_true(h, w, &safe, agent, snap_radius_cells)
    };
    let mut mask = vec![false; h * w];
    let mut area = 0;
    if let Some((r, c)) = seed {
        area = flood4(h, w, &safe, r * w + c, &mut mask);
    }
    Ok(SafeRegion { mask, area, seed })
}

/// Nearest cell (Euclidean, ties by scan order) with `mask == true` within `radius` cells.
pub fn nearest_true(
    h: usize,
    w: usize,
    mask: &[bool],
    at: (usize, usize),
    radius: f32,
) -> Option<(usize, usize)> {
    let rad = radius.floor() as isize;
    let mut best: Option<((usize, usize), isize)> = None;
    for dr in -rad..=rad {
        for dc in -rad..=rad {
            let d2 = dr * dr + dc * dc;
            if (d2 as f32) > radius * radius {
                continue;
            }
            let (r, c) = (at.0 as isize + dr, at.1 as isize + dc);
            if r < 0 || c < 0 || r >= h as isize || c >= w as isize {
                continue;
            }
            if mask[r as usize * w + c as usize] && best.is_none_or(|(_, b)| d2 < b) {
                best = Some(((r as usize, c as usize), d2));
            }
        }
    }
    best.map(|(p, _)| p)
}

/// 4-connected flood fill of `allowed` from `start` into `out`; returns the area.
pub fn flood4(h: usize, w: usize, allowed: &[bool], start: usize, out: &mut [bool]) -> usize {
    if !allowed[start] {
        return 0;
    }
    let mut q = VecDeque::with_capacity(1024);
    out[start] = true;
    q.push_back(start);
    let mut area = 0;
    while let Some(i) = q.pop_front() {
        area += 1;
        let (r, c) = (i / w, i % w);
        let mut visit = |j: usize| {
            if allowed[j] && !out[j] {
                out[j] = true;
                q.push_back(j);
            }
        };
        if r > 0 {
            visit(i - w);
        }
        if r + 1 < h {
            visit(i + w);
        }
        if c > 0 {
            visit(i - 1);
        }
        if c + 1 < w {
            visit(i + 1);
        }
    }
    area
}

/// Frontier cells: cells of `region` with a 4-neighbour that is unknown (`known == false`).
pub fn frontiers(h: usize, w: usize, region: &[bool], known: &[bool]) -> ToolResult<Vec<bool>> {
    if region.len() != h * w || known.len() != h * w {
        return Err(ToolError::shape(format!("region and known must both have {h}x{w} cells")));
    }
    let mut out = vec![false; h * w];
    for r in 0..h {
        for c in 0..w {
            let i = r * w + c;
            if !region[i] {
                continue;
            }
            let unknown = (r > 0 && !known[i - w])
                || (r + 1 < h && !known[i + w])
                || (c > 0 && !known[i - 1])
                || (c + 1 < w && !known[i + 1]);
            out[i] = unknown;
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn region_keeps_clearance_and_is_connected(
            h in 8usize..40, w in 8usize..40, density in 0.0f64..0.08, seed in any::<u64>(), d_safe in 0.0f32..5.0,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let occupied: Vec<bool> = (0..h * w).map(|_| rng.random::<f64>() < density).collect();
            let navigable: Vec<bool> = occupied.iter().map(|&o| !o && rng.random::<f64>() < 0.95).collect();
            let agent = (rng.random_range(0..h), rng.random_range(0..w));
            let reg = safe_region(h, w, &navigable, &occupied, agent, d_safe, 3.0).unwrap();
            let obstacles: Vec<(usize, usize)> = (0..h * w).filter(|&i| occupied[i]).map(|i| (i / w, i % w)).collect();
            for i in (0..h * w).filter(|&i| reg.mask[i]) {
                let (r, c) = (i / w, i % w);
                prop_assert!(navigable[i] && !occupied[i]);
                for &(orow, ocol) in &obstacles {
                    let d = ((r as f32 - orow as f32).powi(2) + (c as f32 - ocol as f32).powi(2)).sqrt();
                    prop_assert!(d > d_safe, "cell ({}, {}) is {} from an obstacle", r, c, d);
                }
            }
            // one 4-connected component containing the seed
            if let Some((sr, sc)) = reg.seed {
                prop_assert!(reg.mask[sr * w + sc]);
                let mut again = vec![false; h * w];
                prop_assert_eq!(flood4(h, w, &reg.mask, sr * w + sc, &mut again), reg.area);
                prop_assert_eq!(reg.mask.iter().filter(|&&m| m).count(), reg.area);
            } else {
                prop_assert_eq!(reg.area, 0);
            }
        }
    }

    #[test]
    fn wall_splits_and_frontier_borders_unknown() {
        let (h, w) = (20, 20);
        let mut occ = vec![false; h * w];
        for r in 0..h {
            occ[r * w + 10] = true;
        }
        let nav: Vec<bool> = occ.iter().map(|o| !o).collect();
        let reg = safe_region(h, w, &nav, &occ, (5, 3), 2.0, 0.0).unwrap();
        for r in 0..h {
            for c in 0..w {
                let inside = reg.mask[r * w + c];
                assert_eq!(inside, c <= 7, "({r},{c})");
            }
        }
        let mut known = vec![true; h * w];
        known[5 * w + 8] = false;
        let f = frontiers(h, w, &reg.mask, &known).unwrap();
        assert_eq!(f.iter().filter(|&&x| x).count(), 1);
        assert!(f[5 * w + 7]);
        // agent too close to the wall snaps to the nearest safe cell
        let reg = safe_region(h, w, &nav, &occ, (5, 9), 2.0, 3.0).unwrap();
        assert_eq!(reg.seed, Some((5, 7)));
        let reg = safe_region(h, w, &nav, &occ, (5, 9), 2.0, 1.0).unwrap();
        assert_eq!((reg.seed, reg.area), (None, 0));
    }
}
