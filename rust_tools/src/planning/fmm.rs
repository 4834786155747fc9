//! Fast Marching Method on a 4-connected grid (Sethian 1996): geodesic distance from a set of
//! source cells through traversable cells, the field the local planner descends
//! (paper §FMM Planning and Action Execution).
//!
//! The solver is the classic upwind eikonal scheme `|grad u| = 1` with a binary min-heap of
//! tentative values: cells are settled ("frozen") in increasing order of distance and each newly
//! frozen cell updates its four neighbours from their frozen neighbours only. `order = 2` uses the
//! second-order one-sided difference `(3u - 4u1 + u2) / 2h` along an axis whenever the two upwind
//! cells are frozen and monotone, as scikit-fmm does by default; otherwise (and as a fallback
//! when the quadratic has no causal root) the first-order difference is used.
//!
//! Priority queue: an indexed binary min-heap with decrease-key ([`IndexedHeap`]), so each cell
//! is queued once and popped once. Its entries are `(distance bits << 32) | cell` words: for
//! non-negative `f32` the IEEE bit pattern orders like the value, so one integer compare orders
//! the heap. The marcher is generic over [`MonotoneQueue`]; the lazy-deletion
//! `std::collections::BinaryHeap` ([`BinaryQueue`]) is kept to test the indexed heap against.

use std::cmp::Reverse;
use std::collections::BinaryHeap;

use ndarray::{Array2, ArrayView2};

use crate::error::{ToolError, ToolResult};

/// Options of [`fmm_distance`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FmmOptions {
    /// Cell side in metres; the returned field is in metres.
    pub resolution_m: f32,
    /// Finite-difference order along each axis: 1 or 2 (scikit-fmm's default is 2).
    pub order: u8,
    /// Stop as soon as this `(row, col)` cell is settled; cells not settled by then are `+inf`.
    pub stop_at: Option<(usize, usize)>,
    /// Stop once the settled distance exceeds this many metres; farther cells are `+inf`.
    pub max_distance_m: Option<f32>,
}

impl Default for FmmOptions {
    fn default() -> Self {
        Self { resolution_m: 0.05, order: 2, stop_at: None, max_distance_m: None }
    }
}

/// Width of the blocked frame around the padded grid: two cells, so the second-order stencil
/// of any interior cell stays inside the buffer without bounds checks.
const PAD: usize = 2;

/// Reusable buffers of the marcher, so repeated calls on the same grid size allocate nothing.
///
/// The grid is stored padded by a frame of [`PAD`] blocked cells, as one `f32` per cell that
/// encodes its state: a settled distance `d >= 0`; an open cell with tentative value `u` as `-u`
/// (`-inf` before any update); a blocked cell as NaN. Reading "settled value or `+inf`" is then
/// one compare (`x >= 0`), and the whole state of a cell is one load.
#[derive(Debug, Default, Clone)]
pub struct FmmWorkspace<Q: MonotoneQueue = IndexedHeap> {
    val: Vec<f32>,
    heap: Q,
    h: usize,
    w: usize,
}

#[inline]
fn settled_or_inf(x: f32) -> f32 {
    if x >= 0.0 {
        x
    } else {
        f32::INFINITY
    }
}

/// Summary of one march: how many cells were settled and whether an early exit fired.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FmmStats {
    pub settled: usize,
    pub stopped_early: bool,
}

/// A min-priority queue of `(key, cell)` for monotone keys (see the module docs).
pub trait MonotoneQueue: Default {
    /// Empties the queue for a grid of `cells` cells.
    fn reset(&mut self, cells: usize);
    /// Inserts `cell` with priority `key`, or lowers its key if it is queued (queues without
    /// decrease-key insert a second entry; the stale one is skipped by the marcher). `key` must
    /// be >= the last popped key.
    fn push(&mut self, key: f32, cell: u32);
    /// Removes an entry of smallest key.
    fn pop(&mut self) -> Option<(f32, u32)>;
}

const NOT_QUEUED: u32 = u32::MAX;

/// Indexed binary min-heap with decrease-key: each cell is queued at most once, so a march pops
/// exactly one entry per settled cell. `pos[cell]` is the cell's slot in `heap` or `NOT_QUEUED`.
#[derive(Debug, Default, Clone)]
pub struct IndexedHeap {
    heap: Vec<u64>,
    pos: Vec<u32>,
}

impl IndexedHeap {
    #[inline]
    fn sift_up(&mut self, mut i: usize, x: u64) {
        while i > 0 {
            let p = (i - 1) / 2;
            let y = self.heap[p];
            if y <= x {
                break;
            }
            self.heap[i] = y;
            self.pos[(y & 0xffff_ffff) as usize] = i as u32;
            i = p;
        }
        self.heap[i] = x;
        self.pos[(x & 0xffff_ffff) as usize] = i as u32;
    }
}

impl MonotoneQueue for IndexedHeap {
    fn reset(&mut self, cells: usize) {
        self.heap.clear();
        self.pos.clear();
        self.pos.resize(cells, NOT_QUEUED);
    }

    #[inline]
    fn push(&mut self, key: f32, cell: u32) {
        let x = ((key.to_bits() as u64) << 32) | cell as u64;
        let at = self.pos[cell as usize];
        if at == NOT_QUEUED {
            self.heap.push(x);
            self.sift_up(self.heap.len() - 1, x);
        } else if x < self.heap[at as usize] {
            self.sift_up(at as usize, x);
        }
    }

    #[inline]
    fn pop(&mut self) -> Option<(f32, u32)> {
        let top = *self.heap.first()?;
        self.pos[(top & 0xffff_ffff) as usize] = NOT_QUEUED;
        let x = self.heap.pop().expect("non-empty");
        let n = self.heap.len();
        if n > 0 {
            let h = &mut self.heap;
            let mut i = 0;
            loop {
                let mut c = 2 * i + 1;
                if c >= n {
                    break;
                }
                if c + 1 < n && h[c + 1] < h[c] {
                    c += 1;
                }
                let y = h[c];
                if y >= x {
                    break;
                }
                h[i] = y;
                self.pos[(y & 0xffff_ffff) as usize] = i as u32;
                i = c;
            }
            h[i] = x;
            self.pos[(x & 0xffff_ffff) as usize] = i as u32;
        }
        Some((f32::from_bits((top >> 32) as u32), (top & 0xffff_ffff) as u32))
    }
}

/// `std::collections::BinaryHeap` as a [`MonotoneQueue`]: the textbook choice, kept to check the
/// radix heap against.
#[derive(Debug, Default, Clone)]
pub struct BinaryQueue(BinaryHeap<Reverse<u64>>);

impl MonotoneQueue for BinaryQueue {
    fn reset(&mut self, _cells: usize) {
        self.0.clear();
    }
    fn push(&mut self, key: f32, cell: u32) {
        self.0.push(Reverse(((key.to_bits() as u64) << 32) | cell as u64));
    }
    fn pop(&mut self) -> Option<(f32, u32)> {
        self.0.pop().map(|Reverse(k)| (f32::from_bits((k >> 32) as u32), (k & 0xffff_ffff) as u32))
    }
}

impl<Q: MonotoneQueue> FmmWorkspace<Q> {
    #[inline]
    fn stride(&self) -> usize {
        self.w + 2 * PAD
    }

    #[inline]
    fn padded(&self, r: usize, c: usize) -> usize {
        (r + PAD) * self.stride() + c + PAD
    }

    /// Marches from `sources` through `traversible` (both row-major, `h * w` long) and leaves the
    /// distance in cells in the workspace; read it with [`FmmWorkspace::distance_cells_at`] or
    /// [`FmmWorkspace::write_distance`]. `stop_at` is a row-major cell index.
    ///
    /// Source cells are at distance 0 whether or not they are traversable (a goal inside an
    /// object still seeds the field); the front then spreads through traversable cells only.
    #[allow(clippy::too_many_arguments)]
    pub fn march(
        &mut self,
        h: usize,
        w: usize,
        traversible: &[bool],
        sources: &[bool],
        order: u8,
        stop_at: Option<usize>,
        max_cells: Option<f32>,
    ) -> FmmStats {
        debug_assert!(traversible.len() == h * w && sources.len() == h * w);
        self.h = h;
        self.w = w;
        let pw = self.stride();
        let n = (h + 2 * PAD) * pw;
        self.val.clear();
        self.val.resize(n, f32::NAN);
        self.heap.reset(n);
        for r in 0..h {
            let base = (r + PAD) * pw + PAD;
            let (trav, src) = (&traversible[r * w..(r + 1) * w], &sources[r * w..(r + 1) * w]);
            for ((v, &t), &s) in self.val[base..base + w].iter_mut().zip(trav).zip(src) {
                *v = if s {
                    0.0
                } else if t {
                    f32::NEG_INFINITY
                } else {
                    f32::NAN
                };
            }
        }
        let stop = stop_at.map(|i| self.padded(i / w, i % w));
        let second = order >= 2;
        let mut settled = 0usize;
        // sources are settled at 0 from the start; the front starts at their neighbours
        for (i, _) in sources.iter().enumerate().filter(|(_, &s)| s) {
            let k = self.padded(i / w, i % w);
            settled += 1;
            if stop == Some(k) {
                return FmmStats { settled, stopped_early: true };
            }
            self.relax_neighbours(k, 0.0, second);
        }
        let limit = max_cells.unwrap_or(f32::INFINITY);
        while let Some((d, i)) = self.heap.pop() {
            let i = i as usize;
            if self.val[i] >= 0.0 {
                continue; // a stale entry of a settled cell
            }
            if d > limit {
                // every remaining tentative value is at least `d`: none is within the limit
                return FmmStats { settled, stopped_early: true };
            }
            self.val[i] = d;
            settled += 1;
            if stop == Some(i) {
                return FmmStats { settled, stopped_early: true };
            }
            self.relax_neighbours(i, d, second);
        }
        FmmStats { settled, stopped_early: false }
    }

    #[inline]
    fn relax_neighbours(&mut self, i: usize, d: f32, second: bool) {
        let pw = self.stride();
        for j in [i - pw, i + pw, i - 1, i + 1] {
            let x = self.val[j];
            // open cells only (negative); settled ones are >= 0, blocked ones NaN
            if x.is_nan() || x >= 0.0 {
                continue;
            }
            // `u >= d` holds mathematically (causality); the max guards rounding so the
            // queue's keys stay monotone
            let u = self.solve(j, second).max(d);
            if u < -x {
                self.val[j] = -u;
                self.heap.push(u, j as u32);
            }
        }
    }

    /// Settled distance in cells of `(row, col)` after [`FmmWorkspace::march`]; `+inf` if the
    /// cell was not settled.
    #[inline]
    pub fn distance_cells_at(&self, r: usize, c: usize) -> f32 {
        settled_or_inf(self.val[self.padded(r, c)])
    }

    /// Writes the settled distances times `scale` into `out` (row-major `h * w`); `+inf` where
    /// not settled.
    pub fn write_distance(&self, scale: f32, out: &mut [f32]) {
        let (w, pw) = (self.w, self.stride());
        for (r, dst) in out.chunks_exact_mut(w).enumerate().take(self.h) {
            let base = (r + PAD) * pw + PAD;
            for (o, &d) in dst.iter_mut().zip(&self.val[base..base + w]) {
                *o = settled_or_inf(d) * scale;
            }
        }
    }

    /// Upwind term of one axis at cell `j` with neighbours `j - step` and `j + step`:
    /// `Some((t, a, v1))` such that the axis contributes `a (u - t)^2` to the eikonal quadratic,
    /// with `v1` the nearer settled neighbour; `None` when the axis has no settled neighbour.
    #[inline]
    fn axis(&self, j: usize, step: usize, second: bool) -> Option<(f32, f32, f32)> {
        let f = &self.val;
        let (lo, hi) = (settled_or_inf(f[j - step]), settled_or_inf(f[j + step]));
        let (v1, far) = if lo <= hi { (lo, j - 2 * step) } else { (hi, j + 2 * step) };
        if v1 == f32::INFINITY {
            return None;
        }
        if second {
            let v2 = settled_or_inf(f[far]);
            if v2 <= v1 {
                // second-order one-sided difference (3u - 4 v1 + v2) / 2 = grad
                return Some(((4.0 * v1 - v2) / 3.0, 2.25, v1));
            }
        }
        Some((v1, 1.0, v1))
    }

    #[inline]
    fn solve(&self, j: usize, second: bool) -> f32 {
        let vert = self.axis(j, self.stride(), second);
        let horiz = self.axis(j, 1, second);
        match (vert, horiz) {
            (Some(p), Some(q)) => {
                if let Some(u) = two_axes(p.0, p.1, q.0, q.1) {
                    return u;
                }
                if second && (p.1 != 1.0 || q.1 != 1.0) {
                    if let Some(u) = two_axes(p.2, 1.0, q.2, 1.0) {
                        return u;
                    }
                }
                p.2.min(q.2) + 1.0
            }
            (Some((t, a, _)), None) | (None, Some((t, a, _))) => t + if a == 1.0 { 1.0 } else { 2.0 / 3.0 },
            (None, None) => f32::INFINITY,
        }
    }
}

/// Solves `a1 (u - t1)^2 + a2 (u - t2)^2 = 1` for its larger root
/// `u = (a1 t1 + a2 t2 + sqrt(a1 + a2 - a1 a2 (t1 - t2)^2)) / (a1 + a2)` (the cancellation-free
/// form) and checks causality `u >= max(t1, t2)`; `None` when there is no causal real root,
/// meaning the front reaches the cell along one axis only.
#[inline]
fn two_axes(t1: f32, a1: f32, t2: f32, a2: f32) -> Option<f32> {
    let aa = a1 + a2;
    let dt = t1 - t2;
    let disc = aa - a1 * a2 * dt * dt;
    if disc < 0.0 {
        return None;
    }
    let u = (a1 * t1 + a2 * t2 + disc.sqrt()) / aa;
    (u >= t1.max(t2)).then_some(u)
}

/// Validates the two masks and flattens them to row-major slices (borrowed when contiguous).
fn as_flat<'a>(name: &str, a: &'a ArrayView2<'_, bool>) -> ToolResult<std::borrow::Cow<'a, [bool]>> {
    if a.is_empty() {
        return Err(ToolError::shape(format!("{name} is empty (shape {:?})", a.shape())));
    }
    Ok(match a.as_slice() {
        Some(s) => std::borrow::Cow::Borrowed(s),
        None => std::borrow::Cow::Owned(a.iter().copied().collect()),
    })
}

/// Checks the options shared by the FMM entry points.
pub fn check_options(opts: &FmmOptions, h: usize, w: usize) -> ToolResult<()> {
    if !(opts.resolution_m.is_finite() && opts.resolution_m > 0.0) {
        return Err(ToolError::value(format!("resolution_m must be > 0, got {}", opts.resolution_m)));
    }
    if opts.order != 1 && opts.order != 2 {
        return Err(ToolError::value(format!("order must be 1 or 2, got {}", opts.order)));
    }
    if let Some((r, c)) = opts.stop_at {
        if r >= h || c >= w {
            return Err(ToolError::value(format!("stop_at ({r}, {c}) is outside the {h}x{w} grid")));
        }
    }
    if let Some(m) = opts.max_distance_m {
        if m.is_nan() || m < 0.0 {
            return Err(ToolError::value(format!("max_distance_m must be >= 0, got {m}")));
        }
    }
    if h * w >= u32::MAX as usize {
        return Err(ToolError::shape(format!("grid {h}x{w} has too many cells")));
    }
    Ok(())
}

/// Geodesic distance in metres from the `sources` cells through `traversible` cells.
///
/// Both masks are `(H, W)` with row = z and column = x (map convention). Unreachable cells, and
/// cells not settled before an early exit (`stop_at`, `max_distance_m`), are `+inf`.
pub fn fmm_distance(
    traversible: &ArrayView2<'_, bool>,
    sources: &ArrayView2<'_, bool>,
    opts: &FmmOptions,
) -> ToolResult<Array2<f32>> {
    let mut ws = FmmWorkspace::default();
    fmm_distance_with(&mut ws, traversible, sources, opts)
}

/// [`fmm_distance`] reusing the buffers of `ws`.
pub fn fmm_distance_with(
    ws: &mut FmmWorkspace,
    traversible: &ArrayView2<'_, bool>,
    sources: &ArrayView2<'_, bool>,
    opts: &FmmOptions,
) -> ToolResult<Array2<f32>> {
    if traversible.shape() != sources.shape() {
        return Err(ToolError::shape(format!(
            "traversible {:?} and sources {:?} differ in shape",
            traversible.shape(),
            sources.shape()
        )));
    }
    let (h, w) = traversible.dim();
    let trav = as_flat("traversible", traversible)?;
    let src = as_flat("sources", sources)?;
    check_options(opts, h, w)?;
    let stop = opts.stop_at.map(|(r, c)| r * w + c);
    let max_cells = opts.max_distance_m.map(|m| m / opts.resolution_m);
    ws.march(h, w, &trav, &src, opts.order, stop, max_cells);
    let mut out = Array2::<f32>::zeros((h, w));
    let slice = out.as_slice_mut().expect("a new array is contiguous");
    ws.write_distance(opts.resolution_m, slice);
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::collections::VecDeque;

    fn point_source(h: usize, w: usize, r: usize, c: usize) -> Array2<bool> {
        let mut s = Array2::from_elem((h, w), false);
        s[[r, c]] = true;
        s
    }

    fn run(trav: &Array2<bool>, src: &Array2<bool>, order: u8) -> Array2<f32> {
        let opts = FmmOptions { resolution_m: 1.0, order, ..Default::default() };
        fmm_distance(&trav.view(), &src.view(), &opts).unwrap()
    }

    #[test]
    fn free_space_matches_euclidean_within_scheme_error() {
        let (h, w) = (121, 121);
        let trav = Array2::from_elem((h, w), true);
        let src = point_source(h, w, 60, 60);
        for order in [1u8, 2] {
            let d = run(&trav, &src, order);
            let mut worst_rel: f64 = 0.0;
            for ((r, c), &v) in d.indexed_iter() {
                let e = ((r as f64 - 60.0).powi(2) + (c as f64 - 60.0).powi(2)).sqrt();
                if r == 60 || c == 60 {
                    // along the axes both schemes are exact up to the first-order start
                    assert!((v as f64 - e).abs() < 0.35, "axis cell ({r},{c}): {v} vs {e}");
                }
                if e >= 10.0 {
                    worst_rel = worst_rel.max((v as f64 - e).abs() / e);
                }
            }
            // point-source error of the upwind schemes: under 8 % (order 1), 3 % (order 2) at 10+ cells
            let bound = if order == 1 { 0.08 } else { 0.03 };
            assert!(worst_rel < bound, "order {order}: worst relative error {worst_rel}");
        }
    }

    #[test]
    fn second_order_is_within_one_cell_on_a_large_grid() {
        let n = 301;
        let trav = Array2::from_elem((n, n), true);
        let src = point_source(n, n, 0, 0);
        let d = run(&trav, &src, 2);
        for ((r, c), &v) in d.indexed_iter() {
            let e = ((r * r + c * c) as f64).sqrt();
            assert!((v as f64 - e).abs() < 1.0, "({r},{c}): {v} vs {e}");
        }
    }

    #[test]
    fn wall_with_gap_forces_the_detour() {
        // wall on row 50 from column 0 to 89; gap at columns 90..99
        let (h, w) = (101, 100);
        let mut trav = Array2::from_elem((h, w), true);
        for c in 0..90 {
            trav[[50, c]] = false;
        }
        let src = point_source(h, w, 20, 10);
        let d = run(&trav, &src, 2);
        let p = (80.0f64, 10.0f64);
        // shortest continuous path must cross row 50 at a column >= 89.5
        let detour = {
            let a = ((50.0f64 - 20.0).powi(2) + (89.5f64 - 10.0).powi(2)).sqrt();
            let b = ((p.0 - 50.0).powi(2) + (p.1 - 89.5).powi(2)).sqrt();
            a + b
        };
        let v = d[[80, 10]] as f64;
        assert!(v >= detour - 1.0, "{v} < detour {detour}: the front crossed the wall");
        assert!(v <= detour * 1.03 + 2.0, "{v} much longer than the detour {detour}");
        for c in 0..90 {
            assert!(d[[50, c]].is_infinite());
        }
    }

    #[test]
    fn early_exit_and_cutoff() {
        let n = 64;
        let trav = Array2::from_elem((n, n), true);
        let src = point_source(n, n, 0, 0);
        let full = run(&trav, &src, 2);
        let opts = FmmOptions { resolution_m: 0.05, stop_at: Some((10, 10)), ..Default::default() };
        let early = fmm_distance(&trav.view(), &src.view(), &opts).unwrap();
        assert!((early[[10, 10]] - full[[10, 10]] * 0.05).abs() < 1e-5);
        assert!(early[[63, 63]].is_infinite());
        for ((r, c), &v) in early.indexed_iter() {
            if v.is_finite() {
                assert!((v - full[[r, c]] * 0.05).abs() < 1e-5);
                assert!(v <= early[[10, 10]] + 1e-6);
            }
        }
        let opts = FmmOptions { resolution_m: 0.05, max_distance_m: Some(1.0), ..Default::default() };
        let cut = fmm_distance(&trav.view(), &src.view(), &opts).unwrap();
        for ((r, c), &v) in cut.indexed_iter() {
            let f = full[[r, c]] * 0.05;
            if f <= 1.0 {
                assert!((v - f).abs() < 1e-5);
            } else {
                assert!(v.is_infinite());
            }
        }
    }

    #[test]
    fn bad_inputs_are_errors() {
        let a = Array2::from_elem((4, 4), true);
        let b = Array2::from_elem((4, 5), true);
        assert!(matches!(
            fmm_distance(&a.view(), &b.view(), &FmmOptions::default()),
            Err(ToolError::Shape(_))
        ));
        let e = Array2::from_elem((0, 4), true);
        assert!(matches!(
            fmm_distance(&e.view(), &e.view(), &FmmOptions::default()),
            Err(ToolError::Shape(_))
        ));
        for opts in [
            FmmOptions { resolution_m: 0.0, ..Default::default() },
            FmmOptions { resolution_m: f32::NAN, ..Default::default() },
            FmmOptions { order: 3, ..Default::default() },
            FmmOptions { stop_at: Some((4, 0)), ..Default::default() },
            FmmOptions { max_distance_m: Some(-1.0), ..Default::default() },
        ] {
            assert!(matches!(fmm_distance(&a.view(), &a.view(), &opts), Err(ToolError::Value(_))));
        }
    }

    #[test]
    fn indexed_heap_march_equals_binary_heap_march() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (h, w) = (90, 70);
        let trav: Vec<bool> = (0..h * w).map(|_| rng.random::<f64>() > 0.25).collect();
        let mut src = vec![false; h * w];
        src[45 * w + 35] = true;
        src[3 * w + 60] = true;
        for order in [1u8, 2] {
            let mut a = FmmWorkspace::<IndexedHeap>::default();
            let mut b = FmmWorkspace::<BinaryQueue>::default();
            let sa = a.march(h, w, &trav, &src, order, None, None);
            let sb = b.march(h, w, &trav, &src, order, None, None);
            assert_eq!(sa, sb);
            for r in 0..h {
                for c in 0..w {
                    let (x, y) = (a.distance_cells_at(r, c), b.distance_cells_at(r, c));
                    assert!(x == y || (x - y).abs() < 1e-5, "({r},{c}) {x} vs {y}");
                }
            }
        }
    }

    fn bfs_reachable(trav: &Array2<bool>, src: &Array2<bool>) -> Array2<bool> {
        let (h, w) = trav.dim();
        let mut seen = Array2::from_elem((h, w), false);
        let mut q = VecDeque::new();
        for ((r, c), &s) in src.indexed_iter() {
            if s {
                seen[[r, c]] = true;
                q.push_back((r, c));
            }
        }
        while let Some((r, c)) = q.pop_front() {
            let nb = [(r.wrapping_sub(1), c), (r + 1, c), (r, c.wrapping_sub(1)), (r, c + 1)];
            for (rr, cc) in nb {
                if rr < h && cc < w && trav[[rr, cc]] && !seen[[rr, cc]] {
                    seen[[rr, cc]] = true;
                    q.push_back((rr, cc));
                }
            }
        }
        seen
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(48))]
        #[test]
        fn random_grids_reach_exactly_the_connected_cells(
            h in 5usize..40, w in 5usize..40, density in 0.0f64..0.45, seed in any::<u64>(), order in 1u8..3,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let trav = Array2::from_shape_fn((h, w), |_| rng.random::<f64>() >= density);
            let (sr, sc) = (rng.random_range(0..h), rng.random_range(0..w));
            let src = point_source(h, w, sr, sc);
            let d = run(&trav, &src, order);
            let reach = bfs_reachable(&trav, &src);
            for ((r, c), &v) in d.indexed_iter() {
                prop_assert_eq!(v.is_finite(), reach[[r, c]], "cell ({}, {})", r, c);
                if v.is_finite() {
                    // never shorter than the straight line (no crossing of anything)
                    let e = (((r as f64) - sr as f64).powi(2) + ((c as f64) - sc as f64).powi(2)).sqrt();
                    prop_assert!(v as f64 >= e * 0.985 - 0.05, "({}, {}): {} < euclid {}", r, c, v, e);
                    // 1-Lipschitz along grid edges between reachable cells
                    if r + 1 < h && d[[r + 1, c]].is_finite() {
                        prop_assert!((d[[r + 1, c]] - v).abs() <= 1.0 + 1e-4);
                    }
                    if c + 1 < w && d[[r, c + 1]].is_finite() {
                        prop_assert!((d[[r, c + 1]] - v).abs() <= 1.0 + 1e-4);
                    }
                }
            }
        }
    }
}
