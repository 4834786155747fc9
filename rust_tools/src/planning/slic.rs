//! Semantic SLIC waypoint candidates (eqs. semantic_slic_app, new_waypoint_best).
//!
//! SLIC (Achanta et al. 2012) restricted to the safe region, with the clustering distance
//! `d = d_spatial + lambda1 |V(x) - V(c)| + lambda2 (1 - <F(x), F(c)>)`: `d_spatial` is the
//! Euclidean distance in cells between the cell and the cluster centre, `V` the map value and `F`
//! the unit semantic feature (the term is dropped when the map has no features). Each centre
//! searches the `2S x 2S` window around it (`S` the grid step). After the iterations each
//! cluster is split into 8-connected components; components under `A_min` cells are dropped;
//! the representative waypoint of a component is its cell nearest the component's centroid;
//! the score `J` is the component's mean value.

use crate::error::{ToolError, ToolResult};
use crate::interrupt::Budget;

/// Most assignment / update rounds a call may ask for (SLIC converges in about ten; the paper's
/// configuration uses 4). `graph.config.MappingConfig.slic_iterations` has the same bound.
pub const MAX_SLIC_ITERATIONS: usize = 100;
/// Largest grid step `S` (cells): far above any window, and small enough that no index overflows.
pub const MAX_SLIC_STEP_CELLS: usize = 1 << 16;

/// SLIC parameters.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SlicParams {
    /// Grid step `S` of the initial centres, cells.
    pub step_cells: usize,
    /// `lambda1`, weight of the value term.
    pub lambda1: f32,
    /// `lambda2`, weight of the feature term.
    pub lambda2: f32,
    /// Assignment / update rounds.
    pub iterations: usize,
    /// `A_min`: smallest component kept, cells.
    pub a_min_cells: usize,
}

/// The paper's values, for the unit tests only: callers pass `graph.config.MappingConfig`'s.
#[cfg(test)]
impl Default for SlicParams {
    fn default() -> Self {
        Self { step_cells: 20, lambda1: 20.0, lambda2: 10.0, iterations: 4, a_min_cells: 40 }
    }
}

/// One candidate waypoint: a kept component.
#[derive(Debug, Clone, PartialEq)]
pub struct Candidate {
    /// Representative cell `(row, col)`, inside the component (hence inside the region).
    pub cell: (usize, usize),
    /// Component centroid `(row, col)` in cells.
    pub centroid: (f32, f32),
    /// Cells in the component.
    pub area: usize,
    /// `J`: mean value over the component (eq. new_waypoint_best).
    pub score: f32,
    /// Index of the component in [`SlicResult::components`] order = its label.
    pub label: usize,
}

/// Output of [`semantic_slic`].
#[derive(Debug, Clone, PartialEq)]
pub struct SlicResult {
    /// Row-major label of each cell: the index of its kept component, `-1` elsewhere.
    pub labels: Vec<i32>,
    /// Kept components, in label order.
    pub candidates: Vec<Candidate>,
}

struct Centre {
    r: f32,
    c: f32,
    v: f32,
    f: Vec<f32>,
}

/// Runs semantic SLIC on a row-major `h x w` window. `value`: `h * w`; `feature`: `h * w * d`
/// unit vectors (or empty with `d = 0`); `region`: the safe region mask.
pub fn semantic_slic(
    h: usize,
    w: usize,
    region: &[bool],
    value: &[f32],
    feature: &[f32],
    d: usize,
    p: &SlicParams,
) -> ToolResult<SlicResult> {
    let n = h * w;
    if region.len() != n || value.len() != n || feature.len() != n * d {
        return Err(ToolError::shape(format!(
            "region, value and feature must have {h}x{w} cells (feature {h}x{w}x{d})"
        )));
    }
    if p.step_cells == 0 || p.iterations == 0 || p.a_min_cells == 0 {
        return Err(ToolError::value("step_cells, iterations and a_min_cells must be > 0"));
    }
    if p.step_cells > MAX_SLIC_STEP_CELLS {
        return Err(ToolError::value(format!(
            "step_cells must be <= {MAX_SLIC_STEP_CELLS}, got {}",
            p.step_cells
        )));
    }
    if p.iterations > MAX_SLIC_ITERATIONS {
        return Err(ToolError::value(format!(
            "iterations must be <= {MAX_SLIC_ITERATIONS}, got {}",
            p.iterations
        )));
    }
    if !(p.lambda1.is_finite() && p.lambda1 >= 0.0 && p.lambda2.is_finite() && p.lambda2 >= 0.0) {
        return Err(ToolError::value("lambda1 and lambda2 must be finite and >= 0"));
    }
    // bounding box of the region
    let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
    for (r, row) in region.chunks_exact(w).enumerate() {
        if let (Some(a), Some(b)) = (row.iter().position(|&x| x), row.iter().rposition(|&x| x)) {
            r0 = r0.min(r);
            r1 = r1.max(r);
            c0 = c0.min(a);
            c1 = c1.max(b);
        }
    }
    if r0 == usize::MAX {
        return Ok(SlicResult { labels: vec![-1; n], candidates: Vec::new() });
    }
    let s = p.step_cells;
    // initial centres: one per S x S block of the box that meets the region, at its region
    // cell nearest the block centre
    let mut centres: Vec<Centre> = Vec::new();
    let mut br = r0;
    while br <= r1 {
        let mut bc = c0;
        while bc <= c1 {
            let (er, ec) = ((br + s).min(r1 + 1), (bc + s).min(c1 + 1));
            let (mr, mc) = ((br + er) as f32 / 2.0, (bc + ec) as f32 / 2.0);
            let mut best: Option<(usize, f32)> = None;
            for r in br..er {
                for c in bc..ec {
                    let i = r * w + c;
                    if region[i] {
                        let dd = (r as f32 - mr).powi(2) + (c as f32 - mc).powi(2);
                        if best.is_none_or(|(_, b)| dd < b) {
                            best = Some((i, dd));
                        }
                    }
                }
            }
            if let Some((i, _)) = best {
                centres.push(Centre {
                    r: (i / w) as f32,
                    c: (i % w) as f32,
                    v: value[i],
                    f: feature[i * d..(i + 1) * d].to_vec(),
                });
            }
            bc += s;
        }
        br += s;
    }

    // the region as runs of consecutive cells per row of the box: every pass below visits region
    // cells only, in row-major order (the order, and so every float sum, of a pass over all cells)
    let mut runs: Vec<(usize, usize)> = Vec::new();
    let mut row_runs: Vec<usize> = Vec::with_capacity(r1 - r0 + 2);
    for r in r0..=r1 {
        row_runs.push(runs.len());
        let row = &region[r * w..(r + 1) * w];
        let mut c = c0;
        while c <= c1 {
            if row[c] {
                let a = c;
                while c <= c1 && row[c] {
                    c += 1;
                }
                runs.push((a, c));
            } else {
                c += 1;
            }
        }
    }
    row_runs.push(runs.len());
    let runs_of = |r: usize| &runs[row_runs[r - r0]..row_runs[r - r0 + 1]];

    // labels, distances and the component search's marks live on the box only (`bw` wide, at
    // `(r - r0) * bw + (c - c0)`): a few small buffers instead of window-sized ones per call
    let bw = c1 - c0 + 1;
    let bn = (r1 - r0 + 1) * bw;
    let mut label = vec![u32::MAX; bn];
    let mut dist = vec![f32::INFINITY; bn];
    let use_f = d > 0 && p.lambda2 > 0.0;
    let si = s as isize;
    let mut work = Budget::new();
    for _ in 0..p.iterations {
        for r in r0..=r1 {
            for &(a, b) in runs_of(r) {
                let at = (r - r0) * bw; // runs lie in the box: a >= c0
                dist[at + a - c0..at + b - c0].iter_mut().for_each(|x| *x = f32::INFINITY);
            }
        }
        for (k, ctr) in centres.iter().enumerate() {
            let (cr, cc) = (ctr.r.round() as isize, ctr.c.round() as isize);
            let rr0 = (cr - si).max(r0 as isize) as usize;
            let rr1 = (cr + si).min(r1 as isize) as usize;
            let cc0 = (cc - si).max(c0 as isize) as usize;
            let cc1 = (cc + si).min(c1 as isize) as usize;
            if rr0 > rr1 || cc0 > cc1 {
                continue;
            }
            work.spend(((rr1 - rr0 + 1) * (cc1 - cc0 + 1) * (1 + d)) as u64)?;
            let k32 = k as u32;
            for r in rr0..=rr1 {
                let dr2 = (r as f32 - ctr.r).powi(2);
                for &(a, b) in runs_of(r) {
                    let (lo, hi) = (a.max(cc0), b.min(cc1 + 1));
                    if lo >= hi {
                        continue;
                    }
                    // `(r - r0) * bw - c0` underflows on the box's first row when c0 > 0, so c0 is
                    // taken from the column instead (lo, c >= c0)
                    let (at, at_l) = (r * w, (r - r0) * bw);
                    if !use_f {
                        // no early exit: a straight loop of selects the compiler vectorises
                        let cells = dist[at_l + lo - c0..at_l + hi - c0]
                            .iter_mut()
                            .zip(&mut label[at_l + lo - c0..at_l + hi - c0]);
                        for ((dst, lab), (c, &v)) in cells.zip((lo..hi).zip(&value[at + lo..at + hi])) {
                            let dd =
                                (dr2 + (c as f32 - ctr.c).powi(2)).sqrt() + p.lambda1 * (v - ctr.v).abs();
                            let better = dd < *dst;
                            *dst = if better { dd } else { *dst };
                            *lab = if better { k32 } else { *lab };
                        }
                        continue;
                    }
                    for c in lo..hi {
                        let (i, li) = (at + c, at_l + c - c0);
                        let mut dd =
                            (dr2 + (c as f32 - ctr.c).powi(2)).sqrt() + p.lambda1 * (value[i] - ctr.v).abs();
                        // the feature term is >= 0: skip it when the cell is already closer elsewhere
                        if dd >= dist[li] {
                            continue;
                        }
                        let dot: f32 =
                            feature[i * d..(i + 1) * d].iter().zip(&ctr.f).map(|(a, b)| a * b).sum();
                        dd += p.lambda2 * (1.0 - dot);
                        if dd < dist[li] {
                            dist[li] = dd;
                            label[li] = k32;
                        }
                    }
                }
            }
        }
        // update the centres: mean position and value, renormalised mean feature
        // row and column sums as integers: exactly the f64 running sums (integers below 2^53)
        let mut acc = vec![(0u64, 0u64, 0f64, 0usize); centres.len()];
        let mut facc = vec![0f32; centres.len() * d];
        for r in r0..=r1 {
            for &(a, b) in runs_of(r) {
                for c in a..b {
                    let (i, li) = (r * w + c, (r - r0) * bw + c - c0);
                    if label[li] == u32::MAX {
                        continue;
                    }
                    let k = label[li] as usize;
                    let acc_k = &mut acc[k];
                    acc_k.0 += r as u64;
                    acc_k.1 += c as u64;
                    acc_k.2 += value[i] as f64;
                    acc_k.3 += 1;
                    if use_f {
                        for (x, y) in facc[k * d..(k + 1) * d].iter_mut().zip(&feature[i * d..(i + 1) * d]) {
                            *x += y;
                        }
                    }
                }
            }
        }
        for (k, ctr) in centres.iter_mut().enumerate() {
            let a = acc[k];
            if a.3 == 0 {
                continue;
            }
            let m = a.3 as f64;
            ctr.r = (a.0 as f64 / m) as f32;
            ctr.c = (a.1 as f64 / m) as f32;
            ctr.v = (a.2 / m) as f32;
            if use_f {
                let f = &facc[k * d..(k + 1) * d];
                let norm = f.iter().map(|x| x * x).sum::<f32>().sqrt();
                if norm > 0.0 {
                    ctr.f.iter_mut().zip(f).for_each(|(x, y)| *x = y / norm);
                }
            }
        }
    }

    // split each cluster into 8-connected components
    let mut out = vec![-1i32; n];
    let mut seen = vec![false; bn];
    let mut candidates = Vec::new();
    let mut q: Vec<usize> = Vec::new();
    let mut cells: Vec<usize> = Vec::new();
    let local = |r: usize, c: usize| (r - r0) * bw + c - c0;
    let starts =
        (r0..=r1).flat_map(|r| runs_of(r).iter().flat_map(move |&(a, b)| (a..b).map(move |c| (r, c))));
    for (sr0, sc0) in starts {
        let (start, start_l) = (sr0 * w + sc0, local(sr0, sc0));
        if seen[start_l] || label[start_l] == u32::MAX {
            continue;
        }
        let k = label[start_l];
        cells.clear();
        seen[start_l] = true;
        q.clear();
        q.push(start);
        let mut next = 0;
        while next < q.len() {
            let i = q[next];
            next += 1;
            cells.push(i);
            let (r, c) = ((i / w) as isize, (i % w) as isize);
            for dr in -1..=1 {
                for dc in -1..=1 {
                    let (rr, cc) = (r + dr, c + dc);
                    // the region lies inside its box: a neighbour outside the box is not in it
                    let inside =
                        rr >= r0 as isize && cc >= c0 as isize && rr <= r1 as isize && cc <= c1 as isize;
                    if (dr == 0 && dc == 0) || !inside {
                        continue;
                    }
                    let (j, jl) = (rr as usize * w + cc as usize, local(rr as usize, cc as usize));
                    if region[j] && !seen[jl] && label[jl] == k {
                        seen[jl] = true;
                        q.push(j);
                    }
                }
            }
        }
        if cells.len() < p.a_min_cells {
            continue;
        }
        let m = cells.len() as f64;
        let (mut sr, mut sc, mut sv) = (0f64, 0f64, 0f64);
        for &i in &cells {
            sr += (i / w) as f64;
            sc += (i % w) as f64;
            sv += value[i] as f64;
        }
        let (mr, mc) = (sr / m, sc / m);
        let rep = *cells
            .iter()
            .min_by(|&&a, &&b| {
                let da = ((a / w) as f64 - mr).powi(2) + ((a % w) as f64 - mc).powi(2);
                let db = ((b / w) as f64 - mr).powi(2) + ((b % w) as f64 - mc).powi(2);
                da.total_cmp(&db).then(a.cmp(&b))
            })
            .expect("a kept component has cells");
        let lab = candidates.len();
        for &i in &cells {
            out[i] = lab as i32;
        }
        candidates.push(Candidate {
            cell: (rep / w, rep % w),
            centroid: (mr as f32, mc as f32),
            area: cells.len(),
            score: (sv / m) as f32,
            label: lab,
        });
    }
    Ok(SlicResult { labels: out, candidates })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::planning::region::flood4;
    use proptest::prelude::*;
    use std::collections::VecDeque;

    /// The implementation before the run-based passes (every pass over the whole window), kept to
    /// test [`semantic_slic`] against: the results must be identical.
    /// Runs semantic SLIC on a row-major `h x w` window. `value`: `h * w`; `feature`: `h * w * d`
    /// unit vectors (or empty with `d = 0`); `region`: the safe region mask.
    pub fn semantic_slic_reference(
        h: usize,
        w: usize,
        region: &[bool],
        value: &[f32],
        feature: &[f32],
        d: usize,
        p: &SlicParams,
    ) -> ToolResult<SlicResult> {
        let n = h * w;
        if region.len() != n || value.len() != n || feature.len() != n * d {
            return Err(ToolError::shape(format!(
                "region, value and feature must have {h}x{w} cells (feature {h}x{w}x{d})"
            )));
        }
        if p.step_cells == 0 || p.iterations == 0 || p.a_min_cells == 0 {
            return Err(ToolError::value("step_cells, iterations and a_min_cells must be > 0"));
        }
        if p.step_cells > MAX_SLIC_STEP_CELLS {
            return Err(ToolError::value(format!(
                "step_cells must be <= {MAX_SLIC_STEP_CELLS}, got {}",
                p.step_cells
            )));
        }
        if p.iterations > MAX_SLIC_ITERATIONS {
            return Err(ToolError::value(format!(
                "iterations must be <= {MAX_SLIC_ITERATIONS}, got {}",
                p.iterations
            )));
        }
        if !(p.lambda1.is_finite() && p.lambda1 >= 0.0 && p.lambda2.is_finite() && p.lambda2 >= 0.0) {
            return Err(ToolError::value("lambda1 and lambda2 must be finite and >= 0"));
        }
        // bounding box of the region
        let (mut r0, mut r1, mut c0, mut c1) = (usize::MAX, 0, usize::MAX, 0);
        for i in (0..n).filter(|&i| region[i]) {
            let (r, c) = (i / w, i % w);
            r0 = r0.min(r);
            r1 = r1.max(r);
            c0 = c0.min(c);
            c1 = c1.max(c);
        }
        if r0 == usize::MAX {
            return Ok(SlicResult { labels: vec![-1; n], candidates: Vec::new() });
        }
        let s = p.step_cells;
        // initial centres: one per S x S block of the box that meets the region, at its region
        // cell nearest the block centre
        let mut centres: Vec<Centre> = Vec::new();
        let mut br = r0;
        while br <= r1 {
            let mut bc = c0;
            while bc <= c1 {
                let (er, ec) = ((br + s).min(r1 + 1), (bc + s).min(c1 + 1));
                let (mr, mc) = ((br + er) as f32 / 2.0, (bc + ec) as f32 / 2.0);
                let mut best: Option<(usize, f32)> = None;
                for r in br..er {
                    for c in bc..ec {
                        let i = r * w + c;
                        if region[i] {
                            let dd = (r as f32 - mr).powi(2) + (c as f32 - mc).powi(2);
                            if best.is_none_or(|(_, b)| dd < b) {
                                best = Some((i, dd));
                            }
                        }
                    }
                }
                if let Some((i, _)) = best {
                    centres.push(Centre {
                        r: (i / w) as f32,
                        c: (i % w) as f32,
                        v: value[i],
                        f: feature[i * d..(i + 1) * d].to_vec(),
                    });
                }
                bc += s;
            }
            br += s;
        }

        let mut label = vec![u32::MAX; n];
        let mut dist = vec![f32::INFINITY; n];
        let use_f = d > 0 && p.lambda2 > 0.0;
        let si = s as isize;
        let mut work = Budget::new();
        for _ in 0..p.iterations {
            dist.iter_mut().for_each(|x| *x = f32::INFINITY);
            for (k, ctr) in centres.iter().enumerate() {
                let (cr, cc) = (ctr.r.round() as isize, ctr.c.round() as isize);
                let rr0 = (cr - si).max(r0 as isize) as usize;
                let rr1 = (cr + si).min(r1 as isize) as usize;
                let cc0 = (cc - si).max(c0 as isize) as usize;
                let cc1 = (cc + si).min(c1 as isize) as usize;
                if rr0 > rr1 || cc0 > cc1 {
                    continue;
                }
                work.spend(((rr1 - rr0 + 1) * (cc1 - cc0 + 1) * (1 + d)) as u64)?;
                for r in rr0..=rr1 {
                    let dr2 = (r as f32 - ctr.r).powi(2);
                    for c in cc0..=cc1 {
                        let i = r * w + c;
                        if !region[i] {
                            continue;
                        }
                        let mut dd =
                            (dr2 + (c as f32 - ctr.c).powi(2)).sqrt() + p.lambda1 * (value[i] - ctr.v).abs();
                        // the feature term is >= 0: skip it when the cell is already closer elsewhere
                        if dd >= dist[i] {
                            continue;
                        }
                        if use_f {
                            let dot: f32 =
                                feature[i * d..(i + 1) * d].iter().zip(&ctr.f).map(|(a, b)| a * b).sum();
                            dd += p.lambda2 * (1.0 - dot);
                        }
                        if dd < dist[i] {
                            dist[i] = dd;
                            label[i] = k as u32;
                        }
                    }
                }
            }
            // update the centres: mean position and value, renormalised mean feature
            let mut acc = vec![(0f64, 0f64, 0f64, 0usize); centres.len()];
            let mut facc = vec![0f32; centres.len() * d];
            for i in (0..n).filter(|&i| region[i] && label[i] != u32::MAX) {
                let k = label[i] as usize;
                let a = &mut acc[k];
                a.0 += (i / w) as f64;
                a.1 += (i % w) as f64;
                a.2 += value[i] as f64;
                a.3 += 1;
                if use_f {
                    for (x, y) in facc[k * d..(k + 1) * d].iter_mut().zip(&feature[i * d..(i + 1) * d]) {
                        *x += y;
                    }
                }
            }
            for (k, ctr) in centres.iter_mut().enumerate() {
                let a = acc[k];
                if a.3 == 0 {
                    continue;
                }
                let m = a.3 as f64;
                ctr.r = (a.0 / m) as f32;
                ctr.c = (a.1 / m) as f32;
                ctr.v = (a.2 / m) as f32;
                if use_f {
                    let f = &facc[k * d..(k + 1) * d];
                    let norm = f.iter().map(|x| x * x).sum::<f32>().sqrt();
                    if norm > 0.0 {
                        ctr.f.iter_mut().zip(f).for_each(|(x, y)| *x = y / norm);
                    }
                }
            }
        }

        // split each cluster into 8-connected components
        let mut out = vec![-1i32; n];
        let mut seen = vec![false; n];
        let mut candidates = Vec::new();
        let mut q = VecDeque::new();
        let mut cells: Vec<usize> = Vec::new();
        for start in 0..n {
            if !region[start] || seen[start] || label[start] == u32::MAX {
                continue;
            }
            let k = label[start];
            cells.clear();
            seen[start] = true;
            q.push_back(start);
            while let Some(i) = q.pop_front() {
                cells.push(i);
                let (r, c) = ((i / w) as isize, (i % w) as isize);
                for dr in -1..=1 {
                    for dc in -1..=1 {
                        let (rr, cc) = (r + dr, c + dc);
                        if (dr == 0 && dc == 0) || rr < 0 || cc < 0 || rr >= h as isize || cc >= w as isize {
                            continue;
                        }
                        let j = rr as usize * w + cc as usize;
                        if region[j] && !seen[j] && label[j] == k {
                            seen[j] = true;
                            q.push_back(j);
                        }
                    }
                }
            }
            if cells.len() < p.a_min_cells {
                continue;
            }
            let m = cells.len() as f64;
            let (mut sr, mut sc, mut sv) = (0f64, 0f64, 0f64);
            for &i in &cells {
                sr += (i / w) as f64;
                sc += (i % w) as f64;
                sv += value[i] as f64;
            }
            let (mr, mc) = (sr / m, sc / m);
            let rep = *cells
                .iter()
                .min_by(|&&a, &&b| {
                    let da = ((a / w) as f64 - mr).powi(2) + ((a % w) as f64 - mc).powi(2);
                    let db = ((b / w) as f64 - mr).powi(2) + ((b % w) as f64 - mc).powi(2);
                    da.total_cmp(&db).then(a.cmp(&b))
                })
                .expect("a kept component has cells");
            let lab = candidates.len();
            for &i in &cells {
                out[i] = lab as i32;
            }
            candidates.push(Candidate {
                cell: (rep / w, rep % w),
                centroid: (mr as f32, mc as f32),
                area: cells.len(),
                score: (sv / m) as f32,
                label: lab,
            });
        }
        Ok(SlicResult { labels: out, candidates })
    }

    fn eight_connected(h: usize, w: usize, mask: &[bool]) -> bool {
        let Some(start) = mask.iter().position(|&m| m) else { return true };
        let mut seen = vec![false; h * w];
        let mut q = VecDeque::from([start]);
        seen[start] = true;
        let mut count = 0;
        while let Some(i) = q.pop_front() {
            count += 1;
            let (r, c) = ((i / w) as isize, (i % w) as isize);
            for dr in -1..=1isize {
                for dc in -1..=1isize {
                    let (rr, cc) = (r + dr, c + dc);
                    if rr >= 0 && cc >= 0 && rr < h as isize && cc < w as isize {
                        let j = rr as usize * w + cc as usize;
                        if mask[j] && !seen[j] {
                            seen[j] = true;
                            q.push_back(j);
                        }
                    }
                }
            }
        }
        count == mask.iter().filter(|&&m| m).count()
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        #[test]
        fn components_are_connected_inside_the_region_and_big_enough(
            h in 10usize..50, w in 10usize..50, seed in any::<u64>(), step in 4usize..12, a_min in 1usize..30,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let open: Vec<bool> = (0..h * w).map(|_| rng.random::<f64>() < 0.85).collect();
            let mut region = vec![false; h * w];
            let start = (0..h * w).find(|&i| open[i]).unwrap_or(0);
            flood4(h, w, &open, start, &mut region);
            let value: Vec<f32> = (0..h * w).map(|i| if (i % w) < w / 2 { 0.9 } else { rng.random_range(0.0..0.3) }).collect();
            let d = 3;
            let feature: Vec<f32> = (0..h * w).flat_map(|i| {
                let a = (i as f32 * 0.37).sin();
                let b = (i as f32 * 0.11).cos();
                let n = (a * a + b * b + 1.0).sqrt();
                [a / n, b / n, 1.0 / n]
            }).collect();
            let p = SlicParams { step_cells: step, a_min_cells: a_min, ..Default::default() };
            let res = semantic_slic(h, w, &region, &value, &feature, d, &p).unwrap();
            for cand in &res.candidates {
                let mask: Vec<bool> = res.labels.iter().map(|&l| l == cand.label as i32).collect();
                prop_assert_eq!(mask.iter().filter(|&&m| m).count(), cand.area);
                prop_assert!(cand.area >= a_min);
                prop_assert!(eight_connected(h, w, &mask));
                prop_assert!(mask.iter().zip(&region).all(|(&m, &r)| !m || r), "component leaves the region");
                prop_assert!(mask[cand.cell.0 * w + cand.cell.1], "representative outside its component");
                let mean: f32 = (0..h * w).filter(|&i| mask[i]).map(|i| value[i]).sum::<f32>() / cand.area as f32;
                prop_assert!((mean - cand.score).abs() < 1e-4);
            }
            prop_assert!(res.labels.iter().zip(&region).all(|(&l, &r)| l < 0 || r));
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn run_based_slic_equals_the_whole_window_reference(
            h in 5usize..70, w in 5usize..70, seed in any::<u64>(), step in 2usize..15, iterations in 1usize..6,
            density in 0.0f64..0.4, levels in 1u32..5, with_features in any::<bool>(), a_min in 1usize..20,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let open: Vec<bool> = (0..h * w).map(|_| rng.random::<f64>() >= density).collect();
            // two flooded pockets: a region with holes, ragged rows and more than one run per row
            let mut region = vec![false; h * w];
            let mut other = vec![false; h * w];
            for _ in 0..2 {
                let start = rng.random_range(0..h * w);
                if open[start] {
                    flood4(h, w, &open, start, &mut other);
                    region.iter_mut().zip(&other).for_each(|(a, &b)| *a |= b);
                }
            }
            // few value levels: many exactly equal distances, so ties must break the same way
            let value: Vec<f32> = (0..h * w).map(|_| rng.random_range(0..levels) as f32 / levels as f32).collect();
            let d = if with_features { 3 } else { 0 };
            let feature: Vec<f32> = (0..h * w * d).map(|_| rng.random_range(-1.0f32..1.0)).collect();
            let p = SlicParams { step_cells: step, iterations, a_min_cells: a_min, ..Default::default() };
            let got = semantic_slic(h, w, &region, &value, &feature, d, &p).unwrap();
            let want = semantic_slic_reference(h, w, &region, &value, &feature, d, &p).unwrap();
            prop_assert_eq!(got, want);
        }
    }

    #[test]
    fn value_boundary_separates_clusters() {
        // left half high value, right half low: no kept component mixes both halves
        let (h, w) = (40, 40);
        let region = vec![true; h * w];
        let value: Vec<f32> = (0..h * w).map(|i| if i % w < 20 { 1.0 } else { 0.0 }).collect();
        let p = SlicParams { step_cells: 10, a_min_cells: 10, ..Default::default() };
        let res = semantic_slic(h, w, &region, &value, &[], 0, &p).unwrap();
        assert!(!res.candidates.is_empty());
        for cand in &res.candidates {
            assert!(cand.score == 0.0 || cand.score == 1.0, "mixed component with J = {}", cand.score);
        }
        let best = res.candidates.iter().max_by(|a, b| a.score.total_cmp(&b.score)).unwrap();
        assert!(best.cell.1 < 20);
        assert!(semantic_slic(h, w, &region, &value, &[], 0, &SlicParams { step_cells: 0, ..p }).is_err());
        let empty = semantic_slic(h, w, &vec![false; h * w], &value, &[], 0, &p).unwrap();
        assert!(empty.candidates.is_empty());
        // the work a call may ask for is bounded
        for bad in [
            SlicParams { iterations: MAX_SLIC_ITERATIONS + 1, ..p },
            SlicParams { iterations: 1_000_000_000, ..p },
            SlicParams { step_cells: usize::MAX, ..p },
        ] {
            assert!(matches!(semantic_slic(h, w, &region, &value, &[], 0, &bad), Err(ToolError::Value(_))));
        }
        fn stop() -> bool {
            true
        }
        let (h, w) = (1200, 1200);
        let region = vec![true; h * w];
        let value = vec![0.5f32; h * w];
        let p = SlicParams { iterations: MAX_SLIC_ITERATIONS, ..p };
        let got = crate::interrupt::with_check(stop, || semantic_slic(h, w, &region, &value, &[], 0, &p));
        assert_eq!(got, Err(ToolError::Interrupted));
    }
}
