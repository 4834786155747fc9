//! Fusing frames into the [`GlobalMap`]: points, pixel grids with a floor disk, free-space rays,
//! range-error spreading, the motion-consistency mark and semantic attenuation.

use std::collections::HashMap;

use crate::error::{ToolError, ToolResult};
use crate::mapping::map::{cell_index, FxBuild};
use crate::mapping::{GlobalMap, MAX_CELL_INDEX};

/// Per-cell sums of one frame before fusion.
#[derive(Debug, Clone, Copy, Default)]
struct CellAcc {
    ground_w: f32,
    obstacle_w: f32,
    value_w: f32,
    value_sum: f32,
    feature_w: f32,
    /// start of this cell's feature sum in the frame's feature buffer
    feature_at: u32,
    /// weight of this frame's ray-casting points ending in the cell
    ray_w: f32,
    /// lowest of those points, metres above the floor
    ray_min_h: f32,
    any: bool,
}

/// One frame's free-space evidence: the largest ray weight per crossed cell on a dense grid
/// (`origin` is the global cell of grid index 0) and the crossed cells in order.
#[derive(Debug, Default)]
struct FreeGrid {
    origin: (i64, i64),
    width: usize,
    height: usize,
    grid: Vec<f32>,
    touched: Vec<((i64, i64), f32)>,
}

impl FreeGrid {
    fn get(&self, cell: (i64, i64)) -> f32 {
        let (r, c) = (cell.0 - self.origin.0, cell.1 - self.origin.1);
        if r < 0 || c < 0 || r as usize >= self.height || c as usize >= self.width {
            return 0.0;
        }
        self.grid[r as usize * self.width + c as usize]
    }
}

/// What one frame did to the map.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IntegrateStats {
    pub points_ground: usize,
    pub points_obstacle: usize,
    pub points_ignored: usize,
    /// Points in a height band whose cell lies beyond [`MAX_CELL_INDEX`]: dropped, never placed.
    pub points_out_of_range: usize,
    pub cells_updated: usize,
    /// Cells given free-space evidence by this frame's rays (no obstacle hit in them this frame).
    pub cells_freed: usize,
}

/// Where a frame's rays start: the camera centre's world `(x, y, z)`; points `0..count` of the
/// frame cast rays (later points, e.g. a prior floor disk the camera cannot see, do not).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaySource {
    pub origin: [f32; 3],
    pub count: usize,
    /// Relative standard deviation of the frame's range (depth) error, `sigma(r) =
    /// range_sigma_rel r`: each obstacle hit is evidence against a surface along its ray beyond
    /// about 1.3 sigma of the hit, up to 3 sigma, behind it as in front (see
    /// [`GlobalMap::integrate_flat_rays`]); 0 for exact depth (the hit cell only).
    pub range_sigma_rel: f32,
}

/// Largest [`RaySource::range_sigma_rel`]: the evidence's `MAX_SPREAD_SIGMAS` sigmas stay in front
/// of the camera.
pub const MAX_RANGE_SIGMA_REL: f32 = 0.3;

/// A hit is evidence along its ray over `+-MAX_SPREAD_SIGMAS` standard deviations of its range
/// error: the window of the uniform alternative in [`range_log_ratio`].
pub const MAX_SPREAD_SIGMAS: f64 = 3.0;

/// `2 ln(2 MAX_SPREAD_SIGMAS / sqrt(2 pi))`: the log-likelihood ratio of a normal range error
/// against a uniform one over the window is `(RATIO_WIDTH2 - u^2) / 2` at `u` sigmas.
const RATIO_WIDTH2: f64 = 1.745_641_872_046_765;

/// The inverse sensor model of one hit along its ray, `u` sigmas from the hit (in front < 0):
/// the log-likelihood ratio of "the surface the ray met is here" (the range is `N(here,
/// sigma^2)`) against "it is elsewhere in the window" (the range is uniform over `+-3 sigma`),
/// scaled to 1 at the hit: `1 - u^2 / RATIO_WIDTH2`, positive within `1.32` sigmas, 0 there,
/// `-4.2` at the window's edge (callers use the negative side, clamped at -1).
fn range_log_ratio(u: f64) -> f64 {
    1.0 - u * u / RATIO_WIDTH2
}

/// One frame's evidence in a cell from the hits whose ray windows reach it: the share for a
/// surface there (its own hit) and the largest against, each in [0, 1] (one correlated
/// observation per frame: its range error is shared by its pixels, so its rays' evidence is not
/// summed).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct RangeEvidence {
    pos: f32,
    neg: f32,
}

/// Longest ray, in cells (20 m at 5 cm): farther hits clear only up to this distance.
pub const MAX_RAY_CELLS: i64 = 400;

/// Most cells [`GlobalMap::mark_blocked_motion`] examines (the bounding box of its strip): a
/// forward step of the paper marks a few dozen; 2^20 is a 51 m square at 5 cm.
pub const MAX_MARK_CELLS: u64 = 1 << 20;

/// One frame's optional per-point semantics.
#[derive(Debug, Clone, Copy, Default)]
pub struct Semantics<'a> {
    /// `(N,)` semantic value of each point, in [0, 1].
    pub values: Option<&'a [f32]>,
    /// `(N, D)` row-major semantic feature of each point.
    pub features: Option<&'a [f32]>,
}

/// Per-pixel semantics carried by the floor pixels of a [`PixelFrame`] (the navigable mask).
#[derive(Debug, Clone, Copy)]
pub struct FloorValues<'a> {
    /// `(N,)` semantic value of each pixel, in [0, 1].
    pub values: &'a [f32],
    /// `(N,)` confidence of each pixel's value, >= 0; it scales the pixel's weight.
    pub confidence: &'a [f32],
    /// `(N,)` pixels on the floor band: only these carry their value.
    pub floor: &'a [bool],
}

/// One frame on its pixel grid, before selection (see [`GlobalMap::integrate_pixels`]).
#[derive(Debug, Clone, Copy)]
pub struct PixelFrame<'a> {
    /// `(N, 3)` row-major world points `(x, y, z)` (y up, metres); unselected pixels are not
    /// read, so they may hold NaN.
    pub points_xyz: &'a [f32],
    /// `(N,)` weight of each pixel's point.
    pub confidence: &'a [f32],
    /// `(N,)` the pixels to fuse.
    pub select: &'a [bool],
    pub floor_values: Option<FloorValues<'a>>,
    /// The camera centre's world `(x, y, z)`: with it, the selected pixels cast free-space rays
    /// ([`GlobalMap::integrate_flat_rays`]); the floor disk never does.
    pub origin: Option<[f32; 3]>,
    /// [`RaySource::range_sigma_rel`] of the frame's depth (used with `origin` only).
    pub range_sigma_rel: f32,
}

/// A prior disk of floor points, one at each cell centre within `radius_cells` of a centre cell
/// (the blind zone under the camera, which the agent stands on).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FloorDisk {
    /// World `(x, z)` metres of the centre cell's centre.
    pub center_xz: [f32; 2],
    /// Cells `(a, b)` with `a^2 + b^2 <= radius_cells^2` around the centre get a point.
    pub radius_cells: u32,
    /// Weight of each disk point (observed points weigh their confidence).
    pub confidence: f32,
}

/// Smallest weight of a selected point whose value confidence scaled its weight to ~0.
pub const MIN_VALUE_WEIGHT: f32 = 1e-3;

impl GlobalMap {
    /// Fuses one frame of world points (paper §Global BEV map): `points` are `(x, y, z)` in the
    /// world frame (y up), `confidence` their non-negative weights, `floor_y` the floor height
    /// the height bands are measured from. Ground-band points add traversability evidence,
    /// obstacle-band points occupancy evidence; values and features are fused with the points'
    /// confidence. Every observed cell gets the decayed log-odds update, `count += 1` and
    /// `explored = 1`. A band point whose cell lies beyond [`MAX_CELL_INDEX`] is dropped and
    /// counted in `points_out_of_range`.
    pub fn integrate(
        &mut self,
        points: &[[f32; 3]],
        confidence: &[f32],
        floor_y: f32,
        sem: Semantics<'_>,
    ) -> ToolResult<IntegrateStats> {
        let flat: Vec<f32> = points.iter().flatten().copied().collect();
        self.integrate_flat(&flat, confidence, floor_y, sem)
    }

    /// [`GlobalMap::integrate`] with the points as a flat row-major `(N, 3)` slice (no copy).
    pub fn integrate_flat(
        &mut self,
        points_xyz: &[f32],
        confidence: &[f32],
        floor_y: f32,
        sem: Semantics<'_>,
    ) -> ToolResult<IntegrateStats> {
        self.integrate_flat_rays(points_xyz, confidence, floor_y, sem, None)
    }

    /// [`GlobalMap::integrate_flat`] with free-space evidence along rays: every band point `i <
    /// rays.count` ends a ray from the camera at `rays.origin`. Per frame, each ray's end cell
    /// gets weight `w = min(1, sum of its ray points' confidences)` and height `h_hit`, its lowest
    /// point's above the floor; a 2-D Bresenham line from the origin's cell to the end cell gives
    /// the cells it crosses, and those nearer than `(1 - free_margin_rel) * range - 1` cells
    /// (`range` the end cell's distance, capped at [`MAX_RAY_CELLS`]) where the ray, falling
    /// linearly from the camera's height to `h_hit`, runs at most `free_max_height_m` above the
    /// floor get the largest `w` of the rays crossing them. A crossed cell with no
    /// obstacle hit this frame then takes `l_obs = -occ_miss_logodds * w` in the decayed update of
    /// eq. log_odds_update (clamped to `[-occ_free_clamp, occ_clamp]`); its other layers are
    /// untouched (a ray passes above the floor, it is not traversability evidence). Cells with an
    /// obstacle hit this frame take only the hit: a frame never clears what it sees.
    ///
    /// Obstacle evidence (the inverse sensor model of a range error growing with range): a cell
    /// with obstacle points this frame observes one surface with weight `w = min(1, sum of their
    /// confidences)` and takes `hit * w`. With `rays.range_sigma_rel = s > 0`, that surface lies
    /// along the cell's ray (from the origin's cell) at its range `r` (cells) give or take `sigma
    /// = s * r`: each cell of that ray within `MAX_SPREAD_SIGMAS` sigmas (one per cell of the ray's
    /// dominant axis, in front of the camera) at `u` sigmas from the hit where `g(u)`, the
    /// log-likelihood ratio of a normal range error against a uniform one over the window scaled
    /// to 1 at the hit ([`range_log_ratio`]), is negative (beyond 1.32 sigma) takes evidence
    /// against a surface `w min(1, -g(u))`, behind the hit as in front of it; within 1.32 sigma the
    /// frame says nothing beyond its hit cell (a positive band there painted each single view's wall
    /// +-0.85 sigma thick: issue 14 notes). One frame's range error is shared by its pixels, so per
    /// cell the frame keeps the largest share against of its rays, not their sum; a cell any point
    /// of the frame hit takes only its hit (a frame never clears what it sees), another
    /// `-max(miss * free-space weight, hit * share against)`. Views with their own scale errors
    /// then clear the cells only some of them hit, and a wall seen often stays as thin as the hits
    /// they agree on instead of growing as thick as their union. With `s = 0` (exact depth) or
    /// without rays, each cell keeps its own `w`.
    pub fn integrate_flat_rays(
        &mut self,
        points_xyz: &[f32],
        confidence: &[f32],
        floor_y: f32,
        sem: Semantics<'_>,
        rays: Option<RaySource>,
    ) -> ToolResult<IntegrateStats> {
        if let Some(r) = rays {
            if !r.origin.iter().all(|v| v.is_finite()) {
                return Err(ToolError::value("ray origin must be finite"));
            }
            if !(r.range_sigma_rel >= 0.0 && r.range_sigma_rel <= MAX_RANGE_SIGMA_REL) {
                return Err(ToolError::value(format!(
                    "range_sigma_rel must be in [0, {MAX_RANGE_SIGMA_REL}], got {}",
                    r.range_sigma_rel
                )));
            }
        }
        if points_xyz.len() % 3 != 0 {
            return Err(ToolError::shape(format!(
                "points must have shape (N, 3), got {} numbers",
                points_xyz.len()
            )));
        }
        let points: &[f32] = points_xyz;
        let n = points.len() / 3;
        let d = self.params.feature_dim;
        if confidence.len() != n {
            return Err(ToolError::shape(format!("{n} points but {} confidences", confidence.len())));
        }
        if let Some(v) = sem.values {
            if v.len() != n {
                return Err(ToolError::shape(format!("{n} points but {} values", v.len())));
            }
            if let Some(i) = v.iter().position(|x| !x.is_finite()) {
                return Err(ToolError::value(format!("values[{i}] is not finite")));
            }
        }
        if let Some(f) = sem.features {
            if d == 0 {
                return Err(ToolError::shape("features given but the map has feature_dim 0"));
            }
            if f.len() != n * d {
                return Err(ToolError::shape(format!(
                    "features must have shape ({n}, {d}), got {} numbers",
                    f.len()
                )));
            }
            if let Some(i) = f.iter().position(|x| !x.is_finite()) {
                return Err(ToolError::value(format!("features[{}, {}] is not finite", i / d, i % d)));
            }
        }
        if let Some(i) = points.iter().position(|v| !v.is_finite()) {
            return Err(ToolError::value(format!("points[{}, {}] is not finite", i / 3, i % 3)));
        }
        if let Some(i) = confidence.iter().position(|c| !(c.is_finite() && *c >= 0.0)) {
            return Err(ToolError::value(format!(
                "confidence[{i}] = {} must be finite and >= 0",
                confidence[i]
            )));
        }
        if !floor_y.is_finite() {
            return Err(ToolError::value("floor_y must be finite"));
        }

        // 1. accumulate the frame per cell (a frame touches a few thousand cells)
        let bands = self.params.bands;
        let inv_r = 1.0 / self.params.resolution_m as f64;
        let mut stats = IntegrateStats::default();
        let mut index: HashMap<(i64, i64), u32, FxBuild> =
            HashMap::with_capacity_and_hasher(4096, FxBuild::default());
        let mut cells: Vec<((i64, i64), CellAcc)> = Vec::with_capacity(4096);
        let mut fsum: Vec<f32> = Vec::new();
        for (i, p) in points.chunks_exact(3).enumerate() {
            let h = p[1] - floor_y;
            let ground = h.abs() <= bands.ground_tolerance_m;
            let obstacle = h >= bands.obstacle_min_m && h <= bands.obstacle_max_m;
            if !ground && !obstacle {
                stats.points_ignored += 1;
                continue;
            }
            let (Some(row), Some(col)) = (cell_index(p[2] as f64 * inv_r), cell_index(p[0] as f64 * inv_r))
            else {
                stats.points_out_of_range += 1;
                continue;
            };
            let cell = (row, col);
            let slot = *index.entry(cell).or_insert_with(|| {
                cells.push((
                    cell,
                    CellAcc { feature_at: u32::MAX, ray_min_h: f32::INFINITY, ..Default::default() },
                ));
                (cells.len() - 1) as u32
            });
            let acc = &mut cells[slot as usize].1;
            let w = confidence[i];
            acc.any = true;
            if rays.is_some_and(|r| i < r.count) {
                acc.ray_w += w;
                acc.ray_min_h = acc.ray_min_h.min(h);
            }
            if ground {
                acc.ground_w += w;
                stats.points_ground += 1;
            } else {
                acc.obstacle_w += w;
                stats.points_obstacle += 1;
            }
            if let Some(v) = sem.values {
                acc.value_w += w;
                acc.value_sum += w * v[i];
            }
            if let Some(f) = sem.features {
                if acc.feature_at == u32::MAX {
                    acc.feature_at = fsum.len() as u32;
                    fsum.resize(fsum.len() + d, 0.0);
                }
                let at = acc.feature_at as usize;
                acc.feature_w += w;
                for (s, x) in fsum[at..at + d].iter_mut().zip(&f[i * d..(i + 1) * d]) {
                    *s += w * x;
                }
            }
        }

        // 2. free space along the rays, on a dense grid over the rays' bounding box
        let free = match rays {
            Some(r) => self.trace_rays(r, floor_y, &cells),
            None => FreeGrid::default(),
        };

        // 3. the obstacle evidence along the rays by the range error
        let spread = match rays {
            Some(r) if r.range_sigma_rel > 0.0 => Some(self.range_evidence(r, &cells)),
            _ => None,
        };

        // 4. fuse into the tiles
        let (lambda, hit, clamp) =
            (self.params.lambda_occ, self.params.occ_hit_logodds, self.params.occ_clamp);
        let (miss, free_clamp) = (self.params.occ_miss_logodds, self.params.occ_free_clamp);
        for (cell, acc) in &cells {
            if !acc.any {
                continue;
            }
            let (key, k) = self.split(cell.0, cell.1);
            let tile = self.tile_mut(key);
            tile.trav[k] += acc.ground_w;
            let e = match &spread {
                Some(sp) => sp.get(cell).copied().unwrap_or_default(),
                None => RangeEvidence { pos: acc.obstacle_w.min(1.0), neg: 0.0 },
            };
            let l_obs = if acc.obstacle_w > 0.0 || e.pos > 0.0 {
                hit * e.pos
            } else {
                // the range model's evidence against, in the hit's units, or the free-space ray's
                let l = (-miss * free.get(*cell)).min(-hit * e.neg);
                if l < 0.0 {
                    stats.cells_freed += 1;
                }
                l
            };
            tile.occ[k] = (lambda * tile.occ[k] + l_obs).clamp(-free_clamp, clamp);
            tile.explored[k] = 1;
            tile.count[k] = tile.count[k].saturating_add(1);
            if acc.value_w > 0.0 {
                let c = tile.value_conf[k];
                tile.value[k] = (tile.value[k] * c + acc.value_sum) / (c + acc.value_w);
                tile.value_conf[k] = c + acc.value_w;
            }
            if acc.feature_w > 0.0 {
                let c = tile.feature_conf[k];
                let at = acc.feature_at as usize;
                let dst = &mut tile.feature[k * d..(k + 1) * d];
                let mut norm2 = 0.0f32;
                for (x, s) in dst.iter_mut().zip(&fsum[at..at + d]) {
                    *x = *x * c + s;
                    norm2 += *x * *x;
                }
                if norm2 > 0.0 {
                    let inv = 1.0 / norm2.sqrt();
                    dst.iter_mut().for_each(|x| *x *= inv);
                }
                tile.feature_conf[k] = c + acc.feature_w;
            }
            stats.cells_updated += 1;
        }
        // cells where no point fell that a hit's window reached (and rays may have crossed):
        // occupancy only; evidence for a surface wins over evidence against it in one frame
        let spread = spread.unwrap_or_default();
        let mut spread_cells: Vec<((i64, i64), RangeEvidence)> =
            spread.iter().filter(|(c, _)| !index.contains_key(*c)).map(|(c, e)| (*c, *e)).collect();
        spread_cells.sort_unstable_by_key(|&(c, _)| c);
        for (cell, e) in spread_cells {
            let l_obs = if e.pos > 0.0 {
                hit * e.pos
            } else {
                stats.cells_freed += 1;
                (-miss * free.get(cell)).min(-hit * e.neg)
            };
            let (key, k) = self.split(cell.0, cell.1);
            let tile = self.tile_mut(key);
            tile.occ[k] = (lambda * tile.occ[k] + l_obs).clamp(-free_clamp, clamp);
        }
        // crossed cells where no point fell and no evidence spread: occupancy only
        for &(cell, w) in &free.touched {
            if index.contains_key(&cell) || spread.contains_key(&cell) {
                continue;
            }
            let (key, k) = self.split(cell.0, cell.1);
            let tile = self.tile_mut(key);
            tile.occ[k] = (lambda * tile.occ[k] - miss * w).clamp(-free_clamp, clamp);
            stats.cells_freed += 1;
        }
        Ok(stats)
    }

    /// Each obstacle cell's evidence of this frame along its ray (see
    /// [`GlobalMap::integrate_flat_rays`]): per reached cell, the hit's share for a surface (hit
    /// cells only) and the largest share against of the frame's rays (each in [0, 1]).
    fn range_evidence(
        &self,
        rays: RaySource,
        cells: &[((i64, i64), CellAcc)],
    ) -> HashMap<(i64, i64), RangeEvidence, FxBuild> {
        let mut out: HashMap<(i64, i64), RangeEvidence, FxBuild> =
            HashMap::with_capacity_and_hasher(8 * cells.len(), FxBuild::default());
        let inv_r = 1.0 / self.params.resolution_m as f64;
        let origin = (cell_index(rays.origin[2] as f64 * inv_r), cell_index(rays.origin[0] as f64 * inv_r));
        let sigma_rel = rays.range_sigma_rel as f64;
        for (cell, acc) in cells {
            if acc.obstacle_w <= 0.0 {
                continue;
            }
            let w = acc.obstacle_w.min(1.0);
            let hit = out.entry(*cell).or_default();
            hit.pos = hit.pos.max(w);
            let (dr, dc) = match origin {
                (Some(r), Some(c)) => ((cell.0 - r) as f64, (cell.1 - c) as f64),
                _ => continue,
            };
            let range = (dr * dr + dc * dc).sqrt();
            let sigma = sigma_rel * range;
            if range < 1.0 || sigma < 1e-3 {
                continue;
            }
            let (ur, uc) = (dr / range, dc / range);
            // one bin per cell of the dominant axis, bin k at k * step cells from the hit
            let step = 1.0 / ur.abs().max(uc.abs());
            let half = MAX_SPREAD_SIGMAS * sigma;
            let k_max = (half / step).floor() as i64;
            // bins stay in front of the camera's cell
            let k_min = (-k_max).max(-(((range - 1.0) / step).floor() as i64));
            for k in k_min..=k_max {
                if k == 0 {
                    continue;
                }
                let t = k as f64 * step;
                let g = range_log_ratio(t / sigma);
                let target = (cell.0 + (t * ur).round() as i64, cell.1 + (t * uc).round() as i64);
                if target.0.abs() > MAX_CELL_INDEX || target.1.abs() > MAX_CELL_INDEX || target == *cell {
                    continue;
                }
                let e = out.entry(target).or_default();
                if g <= 0.0 {
                    e.neg = e.neg.max(w * (-g).min(1.0) as f32);
                }
            }
        }
        out
    }

    /// The cells this frame's rays cross and their largest ray weight (see
    /// [`GlobalMap::integrate_flat_rays`]).
    fn trace_rays(&self, rays: RaySource, floor_y: f32, cells: &[((i64, i64), CellAcc)]) -> FreeGrid {
        let inv_r = 1.0 / self.params.resolution_m as f64;
        let (Some(o_row), Some(o_col)) =
            (cell_index(rays.origin[2] as f64 * inv_r), cell_index(rays.origin[0] as f64 * inv_r))
        else {
            return FreeGrid::default();
        };
        let keep = 1.0 - self.params.free_margin_rel as f64;
        let h_cam = (rays.origin[1] - floor_y) as f64;
        let h_max = self.params.free_max_height_m as f64;
        // the clipped end of every ray (relative to the origin cell), the squared distances
        // between which it clears, and its weight
        let mut ends: Vec<(i64, i64, i64, i64, f32)> = Vec::new();
        let (mut lo_r, mut hi_r, mut lo_c, mut hi_c) = (0i64, 0i64, 0i64, 0i64);
        for (cell, acc) in cells {
            if acc.ray_w <= 0.0 {
                continue;
            }
            let (dr, dc) = (cell.0 - o_row, cell.1 - o_col);
            let range = ((dr * dr + dc * dc) as f64).sqrt();
            let limit = (keep * range.min(MAX_RAY_CELLS as f64) - 1.0).floor() as i64;
            // the ray's height falls (or rises) linearly from the camera to its hit; it clears only
            // where it runs below free_max_height_m
            let h_hit = acc.ray_min_h as f64;
            let start = if h_cam <= h_max {
                0.0
            } else if h_hit < h_cam {
                range * (h_cam - h_max) / (h_cam - h_hit)
            } else {
                f64::INFINITY
            };
            if limit <= 0 || start >= limit as f64 {
                continue;
            }
            let start = start.ceil() as i64;
            let (er, ec) = if range > MAX_RAY_CELLS as f64 {
                let f = MAX_RAY_CELLS as f64 / range;
                ((dr as f64 * f).round() as i64, (dc as f64 * f).round() as i64)
            } else {
                (dr, dc)
            };
            lo_r = lo_r.min(er);
            hi_r = hi_r.max(er);
            lo_c = lo_c.min(ec);
            hi_c = hi_c.max(ec);
            ends.push((er, ec, start * start, limit * limit, acc.ray_w.min(1.0)));
        }
        if ends.is_empty() {
            return FreeGrid::default();
        }
        let (h, w) = ((hi_r - lo_r + 1) as usize, (hi_c - lo_c + 1) as usize);
        let mut grid = vec![0.0f32; h * w];
        let mut order: Vec<u32> = Vec::new();
        for &(er, ec, start2, limit2, wt) in &ends {
            // Bresenham from (0, 0) to (er, ec), stopping at the clearing limit
            let (adr, adc) = (er.abs(), ec.abs());
            let (sr, sc) = (er.signum(), ec.signum());
            let (mut r, mut c) = (0i64, 0i64);
            let mut err = adc - adr;
            loop {
                if r * r + c * c >= limit2 || (r == er && c == ec) {
                    break;
                }
                if r * r + c * c >= start2 {
                    let at = (r - lo_r) as usize * w + (c - lo_c) as usize;
                    if grid[at] == 0.0 {
                        order.push(at as u32);
                    }
                    if wt > grid[at] {
                        grid[at] = wt;
                    }
                }
                let e2 = 2 * err;
                if e2 > -adr {
                    err -= adr;
                    c += sc;
                }
                if e2 < adc {
                    err += adc;
                    r += sr;
                }
            }
        }
        let touched = order
            .iter()
            .map(|&at| {
                let at = at as usize;
                let (r, c) = ((at / w) as i64 + lo_r + o_row, (at % w) as i64 + lo_c + o_col);
                ((r, c), grid[at])
            })
            .filter(|&(_, wt)| wt > 0.0)
            .collect();
        FreeGrid { origin: (o_row + lo_r, o_col + lo_c), width: w, height: h, grid, touched }
    }

    /// Selects and fuses one frame given on its pixel grid, then a prior floor disk: the points
    /// of the selected pixels in pixel order, weighted by their confidence; with `floor_values`,
    /// floor pixels carry their value and weigh `max(confidence * value_confidence,`
    /// [`MIN_VALUE_WEIGHT`]`)`, other selected pixels carry value 0 (no semantic value there)
    /// and weigh `max(confidence, MIN_VALUE_WEIGHT)`; then the `disk` points at height
    /// `floor_y` with value 0. Exactly [`GlobalMap::integrate_flat_rays`] of those points, the
    /// selected pixels casting rays from `frame.origin` when given (the disk never does).
    pub fn integrate_pixels(
        &mut self,
        frame: PixelFrame<'_>,
        floor_y: f32,
        disk: Option<FloorDisk>,
    ) -> ToolResult<IntegrateStats> {
        let n = frame.select.len();
        if frame.points_xyz.len() != 3 * n {
            return Err(ToolError::shape(format!(
                "{n} pixels but {} point coordinates (expected {})",
                frame.points_xyz.len(),
                3 * n
            )));
        }
        if frame.confidence.len() != n {
            return Err(ToolError::shape(format!("{n} pixels but {} confidences", frame.confidence.len())));
        }
        if let Some(fv) = frame.floor_values {
            let lens = [fv.values.len(), fv.confidence.len(), fv.floor.len()];
            if lens.iter().any(|&l| l != n) {
                return Err(ToolError::shape(format!(
                    "{n} pixels but values / value confidences / floor mask of lengths {lens:?}"
                )));
            }
        }
        let disk_offsets = match disk {
            Some(d) => {
                if !(d.center_xz.iter().all(|v| v.is_finite())
                    && d.confidence.is_finite()
                    && d.confidence >= 0.0)
                {
                    return Err(ToolError::value(
                        "floor disk centre and confidence must be finite, confidence >= 0",
                    ));
                }
                disk_offsets(d.radius_cells)?
            }
            None => Vec::new(),
        };
        let k = frame.select.iter().filter(|&&s| s).count();
        let total = k + disk_offsets.len();
        let mut pts: Vec<f32> = Vec::with_capacity(3 * total);
        let mut conf: Vec<f32> = Vec::with_capacity(total);
        let mut vals: Option<Vec<f32>> = frame.floor_values.map(|_| Vec::with_capacity(total));
        for (i, _) in frame.select.iter().enumerate().filter(|(_, s)| **s) {
            pts.extend_from_slice(&frame.points_xyz[3 * i..3 * i + 3]);
            let c = frame.confidence[i];
            match (frame.floor_values, vals.as_mut()) {
                (Some(fv), Some(v)) => {
                    let (value, w) =
                        if fv.floor[i] { (fv.values[i], c * fv.confidence[i]) } else { (0.0, c) };
                    v.push(value);
                    // NaN stays NaN so that validation reports it
                    conf.push(if w.is_nan() { w } else { w.max(MIN_VALUE_WEIGHT) });
                }
                _ => conf.push(c),
            }
        }
        if let Some(d) = disk {
            let r = self.params.resolution_m;
            for (a, b) in disk_offsets {
                pts.extend_from_slice(&[
                    a as f32 * r + d.center_xz[0],
                    floor_y,
                    b as f32 * r + d.center_xz[1],
                ]);
                conf.push(d.confidence);
                if let Some(v) = vals.as_mut() {
                    v.push(0.0);
                }
            }
        }
        let sem = Semantics { values: vals.as_deref(), features: None };
        let rays =
            frame.origin.map(|origin| RaySource { origin, count: k, range_sigma_rel: frame.range_sigma_rel });
        self.integrate_flat_rays(&pts, &conf, floor_y, sem, rays)
    }

    /// Motion-consistency mark (paper §Global BEV map): a forward command from `start_xz` with
    /// heading `yaw_rad` (Habitat: about +y, yaw 0 faces -z) did not move the agent. Cells whose
    /// centres lie in the strip of half-width `half_width_m` over the segment from
    /// `start + near_m h` to `start + far_m h` (h the heading; flat ends) get `logodds` occupancy
    /// evidence. Semantics untouched. The strip's bounding box may hold at most
    /// [`MAX_MARK_CELLS`] cells, and every cell must be a map cell ([`MAX_CELL_INDEX`]).
    /// Returns the number of cells marked.
    pub fn mark_blocked_motion(
        &mut self,
        start_xz: [f64; 2],
        yaw_rad: f64,
        near_m: f64,
        far_m: f64,
        half_width_m: f64,
        logodds: f32,
    ) -> ToolResult<usize> {
        let all = [start_xz[0], start_xz[1], yaw_rad, near_m, far_m, half_width_m, logodds as f64];
        if all.iter().any(|v| !v.is_finite()) {
            return Err(ToolError::value("mark_blocked_motion: every argument must be finite"));
        }
        if !(0.0..far_m).contains(&near_m) || half_width_m < 0.0 || logodds <= 0.0 {
            return Err(ToolError::value("need 0 <= near_m < far_m, half_width_m >= 0 and logodds > 0"));
        }
        let (hx, hz) = (-yaw_rad.sin(), -yaw_rad.cos());
        let a = (start_xz[0] + near_m * hx, start_xz[1] + near_m * hz);
        let b = (start_xz[0] + far_m * hx, start_xz[1] + far_m * hz);
        let r = self.params.resolution_m as f64;
        let pad = half_width_m + r;
        let (x0, x1) = (a.0.min(b.0) - pad, a.0.max(b.0) + pad);
        let (z0, z1) = (a.1.min(b.1) - pad, a.1.max(b.1) + pad);
        let (Some((r0, c0)), Some((r1, c1))) = (self.world_to_cell(x0, z0), self.world_to_cell(x1, z1))
        else {
            return Err(ToolError::value("mark_blocked_motion: the strip lies outside the map's extent"));
        };
        let cells = (r1 - r0 + 1) as u64 * (c1 - c0 + 1) as u64;
        if cells > MAX_MARK_CELLS {
            return Err(ToolError::value(format!(
                "mark_blocked_motion: the strip's box covers {cells} cells, more than {MAX_MARK_CELLS} \
                 (far_m {far_m} / half_width_m {half_width_m} m are far beyond a forward step)"
            )));
        }
        let seg = (b.0 - a.0, b.1 - a.1);
        let len2 = seg.0 * seg.0 + seg.1 * seg.1;
        let clamp = self.params.occ_clamp;
        let mut marked = 0;
        for row in r0..=r1 {
            for col in c0..=c1 {
                let (x, z) = self.cell_to_world(row, col);
                // flat-ended strip: the projection must fall on the segment itself
                let t = ((x - a.0) * seg.0 + (z - a.1) * seg.1) / len2;
                let (px, pz) = (a.0 + t * seg.0 - x, a.1 + t * seg.1 - z);
                if (-1e-9..=1.0 + 1e-9).contains(&t)
                    && px * px + pz * pz <= half_width_m * half_width_m + 1e-12
                {
                    let (key, k) = self.split(row, col);
                    let tile = self.tile_mut(key);
                    tile.occ[k] = (tile.occ[k] + logodds).min(clamp);
                    tile.explored[k] = 1;
                    marked += 1;
                }
            }
        }
        Ok(marked)
    }

    /// Attenuates the semantic layers when the sub-instruction changes: value and the
    /// confidences of value and feature are multiplied by `factor` in [0, 1]; the geometric
    /// layers and exploration history are untouched (Appendix map_planning_details).
    pub fn attenuate_semantics(&mut self, factor: f32) -> ToolResult<()> {
        if !(0.0..=1.0).contains(&factor) {
            return Err(ToolError::value(format!("factor must be in [0, 1], got {factor}")));
        }
        if factor == 1.0 {
            return Ok(());
        }
        for (key, tile) in self.tiles.iter_mut() {
            if tile.value_conf.iter().chain(&tile.feature_conf).all(|&c| c == 0.0) {
                continue;
            }
            tile.value.iter_mut().for_each(|v| *v *= factor);
            tile.value_conf.iter_mut().for_each(|v| *v *= factor);
            tile.feature_conf.iter_mut().for_each(|v| *v *= factor);
            self.dirty.insert(*key);
        }
        Ok(())
    }
}

/// Largest accepted [`FloorDisk::radius_cells`] (a 10 m disk at 5 cm cells).
pub const MAX_DISK_RADIUS_CELLS: u32 = 200;

/// Cell offsets `(a, b)` (a along x, b along z) with `a^2 + b^2 <= r^2`, `a` outer, `b` inner.
fn disk_offsets(radius_cells: u32) -> ToolResult<Vec<(i32, i32)>> {
    if radius_cells > MAX_DISK_RADIUS_CELLS {
        return Err(ToolError::value(format!(
            "floor disk radius {radius_cells} cells exceeds {MAX_DISK_RADIUS_CELLS}"
        )));
    }
    let n = radius_cells as i32;
    let mut out = Vec::with_capacity((4 * n * n + 4 * n + 1) as usize);
    for a in -n..=n {
        for b in -n..=n {
            if a * a + b * b <= n * n {
                out.push((a, b));
            }
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::map::test_maps::map;
    use crate::mapping::*;
    use proptest::prelude::*;

    #[test]
    fn ground_and_obstacles_fill_the_right_layers() {
        let mut m = map(0);
        // floor at y = 0.2; a ground point at (1, 2), an obstacle at (-1, -2), a ceiling point
        let pts = [[1.0, 0.22, 2.0], [-1.0, 0.9, -2.0], [0.0, 2.5, 0.0], [-1.0, 0.25, -2.0]];
        let s = m.integrate(&pts, &[1.0, 1.0, 1.0, 1.0], 0.2, Semantics::default()).unwrap();
        assert_eq!((s.points_ground, s.points_obstacle, s.points_ignored), (2, 1, 1));
        let mut w = LocalWindow::default();
        let c = m.world_to_cell(0.0, 0.0).unwrap();
        m.fill_window(c, 200, false, &mut w);
        let at = |x: f64, z: f64| {
            let (r, c) = m.world_to_cell(x, z).unwrap();
            ((r - w.origin.0) as usize) * 200 + (c - w.origin.1) as usize
        };
        let (g, o) = (at(1.0, 2.0), at(-1.0, -2.0));
        assert!(w.trav[g] > 0.0 && w.occ[g] == 0.0 && w.navigable()[g]);
        // ground evidence and an obstacle in the same cell: occupancy wins
        assert!(w.occ[o] > 0.0 && w.trav[o] > 0.0 && !w.navigable()[o] && w.occupied()[o]);
        assert_eq!(w.count[g], 1);
        assert_eq!(w.known().iter().filter(|&&k| k).count(), 2);
        assert_eq!(m.tile_count(), 2);
    }

    #[test]
    fn a_weak_hit_blocks_only_above_the_threshold() {
        // one obstacle point of confidence 0.3 on a floor cell: log-odds 0.85 * 0.3 = 0.255
        let obs = |th: f32| {
            let p = MapParams { tile_size: 16, occ_threshold_logodds: th, ..Default::default() };
            let mut m = GlobalMap::new(p).unwrap();
            m.integrate(&[[0.0, 0.02, 0.0], [0.0, 0.9, 0.0]], &[1.0, 0.3], 0.0, Semantics::default())
                .unwrap();
            let mut w = LocalWindow::default();
            m.fill_window(m.world_to_cell(0.0, 0.0).unwrap(), 20, false, &mut w);
            let k = 10 * 20 + 10;
            assert!((w.occ[k] - 0.255).abs() < 1e-6 && w.trav[k] > 0.0);
            (w.occupied()[k], w.navigable()[k])
        };
        assert_eq!(obs(0.0), (true, false), "the default: any hit is an obstacle");
        assert_eq!(obs(0.25), (true, false));
        assert_eq!(obs(0.3), (false, true), "below the threshold the floor stays navigable");
        let bad = MapParams { occ_threshold_logodds: -0.1, ..Default::default() };
        assert!(GlobalMap::new(bad).is_err());
        let bad = MapParams { occ_threshold_logodds: 10.0, ..Default::default() };
        assert!(GlobalMap::new(bad).is_err(), "at occ_clamp nothing could ever be occupied");
    }

    #[test]
    fn occupancy_decays_with_lambda() {
        let mut m = map(0);
        m.integrate(&[[0.0, 1.0, 0.0]], &[1.0], 0.0, Semantics::default()).unwrap();
        let l1 = m.tile((0, 0)).unwrap().occ[0];
        assert!((l1 - 0.85).abs() < 1e-6);
        m.integrate(&[[0.0, 0.0, 0.0]], &[1.0], 0.0, Semantics::default()).unwrap();
        let l2 = m.tile((0, 0)).unwrap().occ[0];
        assert!((l2 - 0.98 * 0.85).abs() < 1e-6);
    }

    /// Log-odds of the cell holding world `(x, z)` (0 when never touched).
    fn occ_at(m: &GlobalMap, x: f64, z: f64) -> f32 {
        let (r, c) = m.world_to_cell(x, z).unwrap();
        let (key, k) = m.split(r, c);
        m.tile(key).map_or(0.0, |t| t.occ[k])
    }

    /// Rays from a camera 1.25 m above the floor at world `(x, z)`.
    fn rays_from(x: f32, z: f32, count: usize) -> Option<RaySource> {
        Some(RaySource { origin: [x, 1.25, z], count, range_sigma_rel: 0.0 })
    }

    /// A wall of obstacle points at x = `wall_x` (z in [-0.5, 0.5]) from 0.2 m to 1.4 m high, and
    /// the floor seen at x = `floor_x` (ground points).
    fn wall(wall_x: f32, floor_x: f32) -> Vec<f32> {
        let mut out = Vec::new();
        for i in 0..21 {
            let z = -0.5 + 0.05 * i as f32;
            for k in 0..7 {
                out.extend_from_slice(&[wall_x, 0.2 + 0.2 * k as f32, z]);
            }
            out.extend_from_slice(&[floor_x, 0.0, z]);
        }
        out
    }

    /// Every cell of the map with its log-odds: world `(x, z)` of its centre and the value.
    fn occ_cells(m: &GlobalMap) -> Vec<(f64, f64, f32)> {
        let t = m.params().tile_size as i64;
        let mut out = Vec::new();
        for key in m.tile_keys() {
            let tile = m.tile(key).unwrap();
            for (k, &l) in tile.occ.iter().enumerate() {
                if l != 0.0 {
                    let (r, c) = (key.0 as i64 * t + k as i64 / t, key.1 as i64 * t + k as i64 % t);
                    let (x, z) = m.cell_to_world(r, c);
                    out.push((x, z, l));
                }
            }
        }
        out
    }

    #[test]
    fn the_range_ratio_is_the_normal_against_the_uniform_window() {
        // ln N(u; 0, 1) - ln U(-3, 3) = ln(6 / sqrt(2 pi)) - u^2 / 2, scaled to 1 at u = 0
        let c = (2.0 * MAX_SPREAD_SIGMAS / (2.0 * std::f64::consts::PI).sqrt()).ln();
        for u in [0.0, 0.5, 1.0, 1.32, 2.0, 3.0] {
            let want = (c - u * u / 2.0) / c;
            assert!((range_log_ratio(u) - want).abs() < 1e-6, "g({u}) = {} != {want}", range_log_ratio(u));
        }
        assert!(range_log_ratio(1.32) > 0.0 && range_log_ratio(1.33) < 0.0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// One obstacle cell seen at range r with range error sigma = s r: the hit cell takes the
        /// full hit; every other changed cell lies on the ray and loses at most as much; within
        /// 1.32 sigma behind the hit (less a cell of rounding) nothing changes, beyond it (plus a
        /// cell) the surface loses evidence, behind the hit as in front of it; nothing beyond 3 sigma behind
        /// the hit changes; without s only the hit and the free cells in front change.
        #[test]
        fn a_hit_is_evidence_against_a_surface_beyond_its_range_error(
            ox in -3.0f32..3.0, oz in -3.0f32..3.0, yaw in 0.0f64..std::f64::consts::TAU,
            range_m in 0.8f64..8.0, s in 0.0f32..0.3, w in 0.05f32..3.0,
        ) {
            let p = MapParams { tile_size: 16, ..Default::default() };
            let mut m = GlobalMap::new(p).unwrap();
            let px = ox as f64 + range_m * yaw.cos();
            let pz = oz as f64 + range_m * yaw.sin();
            let rays = Some(RaySource { origin: [ox, 1.25, oz], count: 1, range_sigma_rel: s });
            m.integrate_flat_rays(&[px as f32, 0.8, pz as f32], &[w], 0.0, Semantics::default(), rays)
                .unwrap();
            let res = p.resolution_m as f64;
            let (o_r, o_c) = m.world_to_cell(ox as f64, oz as f64).unwrap();
            let (h_r, h_c) = m.world_to_cell(px, pz).unwrap();
            let (dr, dc) = ((h_r - o_r) as f64, (h_c - o_c) as f64);
            let r_cells = (dr * dr + dc * dc).sqrt();
            let (ur, uc) = (dr / r_cells, dc / r_cells);
            let sigma = s as f64 * r_cells;
            let (hit, miss) = (p.occ_hit_logodds, p.occ_miss_logodds);
            let wc = w.min(1.0);
            let tol = 1e-5;
            prop_assert!((occ_at(&m, px, pz) - hit * wc).abs() < tol, "hit cell {}", occ_at(&m, px, pz));
            for (x, z, l) in occ_cells(&m) {
                let (r, c) = (z / res - o_r as f64, x / res - o_c as f64);
                if (r.round() as i64, c.round() as i64) == (dr as i64, dc as i64) {
                    continue;
                }
                let along = r * ur + c * uc;
                let across = -r * uc + c * ur;
                // (Bresenham's free cells stray up to half a cell, the window's rounding as much)
                prop_assert!(across.abs() <= 0.75, "a cell {across} cells off the ray");
                prop_assert!(along > 0.0, "evidence behind the camera");
                prop_assert!(l <= hit * wc + tol && l >= -hit.max(miss) * wc - tol, "log-odds {l} out of range");
                let u = along - r_cells; // cells behind the hit (> 0) or in front of it (< 0)
                prop_assert!(u <= MAX_SPREAD_SIGMAS * sigma + 1.0, "{u} cells behind the hit, sigma {sigma}");
                prop_assert!(l <= tol, "{l} at {u} cells: only the hit cell gains");
                if u > 0.0 && u + 1.0 < 1.32 * sigma {
                    prop_assert!(l.abs() < tol, "{l} at {u} cells behind, sigma {sigma}: the surface may be here");
                } else if u.abs() > 1.33 * sigma + 1.0 {
                    prop_assert!(l < 0.0, "{l} at {u} cells, sigma {sigma}: the surface is not here");
                }
                if sigma < 1e-3 {
                    prop_assert!(u < 0.0 && l < 0.0, "without s only the free cells in front change");
                }
            }
        }
    }

    #[test]
    fn a_phantom_behind_a_wall_is_cleared_by_views_that_see_the_wall_nearer() {
        // one frame over-estimates the range of a wall at 3 m by 17 % (3.5 m); two frames from the
        // same place see it right. With s = 0.07 (sigma 21 cm at 3 m) the phantom is 2.4 sigma
        // behind their hits: they clear it and keep the wall; without s nothing looks behind a hit
        let run = |s: f32| {
            let p = MapParams { tile_size: 16, occ_threshold_logodds: 0.5, ..Default::default() };
            let mut m = GlobalMap::new(p).unwrap();
            let rays = Some(RaySource { origin: [0.0, 1.25, 0.0], count: 21 * 8, range_sigma_rel: s });
            let conf = vec![1.0; 21 * 8];
            m.integrate_flat_rays(&wall(3.5, 3.2), &conf, 0.0, Semantics::default(), rays).unwrap();
            let after_phantom = occ_at(&m, 3.5, 0.0);
            for _ in 0..2 {
                m.integrate_flat_rays(&wall(3.0, 2.7), &conf, 0.0, Semantics::default(), rays).unwrap();
            }
            (after_phantom, occ_at(&m, 3.5, 0.0), occ_at(&m, 3.0, 0.0))
        };
        let (seen, phantom, wall_l) = run(0.07);
        assert!(seen > 0.5 && phantom < 0.5 && wall_l > 0.5, "{seen} -> {phantom}, wall {wall_l}");
        let (_, phantom0, wall0) = run(0.0);
        assert!(phantom0 > 0.5 && wall0 > 0.5, "without s the phantom stays: {phantom0}");
    }

    #[test]
    fn a_wall_seen_with_scale_errors_is_thinner_with_the_range_model() {
        // a wall at x = 3 seen from x = 0 .. 2 in 36 frames, each with its own range scale error
        // (sd 7 %, the registered monocular residual): without the range model every frame's wall
        // is an obstacle (a band as thick as the errors' union), with it only the hits the others'
        // windows do not clear
        // 36 frames: the scale errors of a seeded normal(0, 0.07) (Box-Muller over a fixed LCG)
        let mut state = 12_345u64;
        let mut unif = move || {
            state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
            ((state >> 11) as f64 + 0.5) / (1u64 << 53) as f64
        };
        let scales: Vec<f32> = (0..36)
            .map(|_| {
                let (a, b) = (unif(), unif());
                (1.0 + 0.07 * (-2.0 * a.ln()).sqrt() * (std::f64::consts::TAU * b).cos()) as f32
            })
            .collect();
        let run = |s: f32| {
            let p = MapParams { tile_size: 16, occ_threshold_logodds: 0.5, ..Default::default() };
            let mut m = GlobalMap::new(p).unwrap();
            for (i, k) in scales.iter().enumerate() {
                let cam = 0.25 * (i % 9) as f32;
                let pts: Vec<f32> = wall(3.0, 2.5)
                    .chunks_exact(3)
                    .flat_map(|q| [cam + k * (q[0] - cam), q[1], q[2]])
                    .collect();
                let rays = Some(RaySource { origin: [cam, 1.25, 0.0], count: 21 * 8, range_sigma_rel: s });
                m.integrate_flat_rays(&pts, &vec![1.0; 21 * 8], 0.0, Semantics::default(), rays).unwrap();
            }
            // occupied cells along the line z = 0
            let occupied: Vec<f64> =
                (0..100).map(|i| i as f64 * 0.05).filter(|&x| occ_at(&m, x, 0.0) > 0.5).collect();
            occupied
        };
        let (sharp, spread) = (run(0.0), run(0.07));
        assert!(sharp.len() >= 5, "without the range model the band is wide: {sharp:?} vs {spread:?}");
        assert!(spread.len() + 4 <= sharp.len(), "{spread:?} vs {sharp:?}");
        assert!(spread.iter().any(|x| (x - 3.0).abs() < 0.01), "the wall stays at 3 m: {spread:?}");
        assert!(spread.iter().all(|x| (x - 3.0).abs() <= 0.1), "and near it: {spread:?}");
    }

    #[test]
    fn a_phantom_is_cleared_by_rays_through_it_and_a_real_wall_stays() {
        let mut m = map(0);
        // a flying pixel once leaves a phantom obstacle 2 m ahead
        m.integrate(&[[2.0, 0.8, 0.0]], &[1.0], 0.0, Semantics::default()).unwrap();
        assert!(occ_at(&m, 2.0, 0.0) > 0.0);
        // later frames see the wall at 4 m and the floor at 2.5 m behind it
        let pts = wall(4.0, 2.5);
        let conf = vec![1.0; pts.len() / 3];
        for frame in 0..4 {
            let s = m
                .integrate_flat_rays(&pts, &conf, 0.0, Semantics::default(), rays_from(0.0, 0.0, conf.len()))
                .unwrap();
            assert!(s.cells_freed > 0);
            if frame == 3 {
                assert!(occ_at(&m, 2.0, 0.0) < 0.0, "the phantom fades: {}", occ_at(&m, 2.0, 0.0));
            }
        }
        // the wall, seen every frame, is occupied; free space before it, nothing behind it
        assert!(occ_at(&m, 4.0, 0.0) > 2.0);
        assert!(occ_at(&m, 3.0, 0.0) < 0.0);
        assert_eq!(occ_at(&m, 5.0, 0.0), 0.0);
        // the rays run higher than free_max_height_m near the camera: no evidence there
        assert_eq!(occ_at(&m, 0.5, 0.0), 0.0);
        // the last stretch before the hit lies within the depth's own error: untouched
        assert_eq!(occ_at(&m, 3.85, 0.0), 0.0);
        // free space only touches occupancy
        let (r, c) = m.world_to_cell(3.0, 0.0).unwrap();
        let (key, k) = m.split(r, c);
        let t = m.tile(key).unwrap();
        assert_eq!((t.trav[k], t.explored[k], t.count[k]), (0.0, 0, 0));
    }

    #[test]
    fn a_ray_over_a_low_object_does_not_clear_it() {
        let mut m = map(0);
        // a bed top 0.5 m high at 2 m, seen once; then rays to the upper wall pass above it
        m.integrate(&[[2.0, 0.5, 0.0]], &[1.0], 0.0, Semantics::default()).unwrap();
        let high: Vec<f32> = (0..21).flat_map(|i| [4.0, 1.0, -0.5 + 0.05 * i as f32]).collect();
        let n = high.len() / 3;
        for _ in 0..10 {
            let s = m
                .integrate_flat_rays(&high, &vec![1.0; n], 0.0, Semantics::default(), rays_from(0.0, 0.0, n))
                .unwrap();
            assert_eq!(s.cells_freed, 0);
        }
        assert!(occ_at(&m, 2.0, 0.0) > 0.0);
    }

    #[test]
    fn free_space_saturates_and_a_hit_in_the_frame_is_never_cleared() {
        let mut m = map(0);
        let mut pts = wall(4.0, 3.5);
        pts.extend_from_slice(&[3.0, 0.5, 0.0]); // a chair in front of the wall, seen this frame
        let conf = vec![1.0; pts.len() / 3];
        for _ in 0..50 {
            m.integrate_flat_rays(&pts, &conf, 0.0, Semantics::default(), rays_from(0.0, 0.0, conf.len()))
                .unwrap();
        }
        assert!(occ_at(&m, 3.0, 0.0) > 0.0, "seen in every frame, never cleared");
        let free = occ_at(&m, 2.8, 0.0);
        assert!((free + m.params().occ_free_clamp).abs() < 1e-6, "clamped at -occ_free_clamp: {free}");
        // low-confidence rays clear less
        let mut a = map(0);
        let mut b = map(0);
        let p = wall(4.0, 3.5);
        let n = p.len() / 3;
        a.integrate_flat_rays(&p, &vec![1.0; n], 0.0, Semantics::default(), rays_from(0.0, 0.0, n)).unwrap();
        b.integrate_flat_rays(&p, &vec![0.01; n], 0.0, Semantics::default(), rays_from(0.0, 0.0, n)).unwrap();
        assert!(occ_at(&a, 2.8, 0.0) < occ_at(&b, 2.8, 0.0) && occ_at(&b, 2.8, 0.0) < 0.0);
        // points after `count` (a prior floor disk) cast no ray
        let mut c = map(0);
        let s = c
            .integrate_flat_rays(&p, &vec![1.0; n], 0.0, Semantics::default(), rays_from(0.0, 0.0, 0))
            .unwrap();
        assert_eq!(s.cells_freed, 0);
        assert_eq!(occ_at(&c, 2.8, 0.0), 0.0);
    }

    #[test]
    fn far_rays_are_capped_and_bad_origins_refused() {
        let mut m = map(0);
        let far = [1000.0f32, 0.3, 0.0];
        let low = Some(RaySource { origin: [0.0, 0.5, 0.0], count: 1, range_sigma_rel: 0.0 }); // a camera below 0.6 m
        let s = m.integrate_flat_rays(&far, &[1.0], 0.0, Semantics::default(), low).unwrap();
        let r = m.params().resolution_m as f64;
        assert!(s.cells_freed as i64 <= MAX_RAY_CELLS && s.cells_freed > 0);
        assert!(occ_at(&m, 0.5 * MAX_RAY_CELLS as f64 * r, 0.0) < 0.0);
        assert_eq!(occ_at(&m, 1.1 * MAX_RAY_CELLS as f64 * r, 0.0), 0.0);
        let bad = m.integrate_flat_rays(&far, &[1.0], 0.0, Semantics::default(), rays_from(f32::NAN, 0.0, 1));
        assert!(bad.is_err());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        /// Every cell a frame's rays free lies on a ray, nearer the origin than the ray's hit by
        /// the margin, holds no hit of the frame; the hits themselves only gain.
        #[test]
        fn rays_free_only_cells_before_their_hits(
            ox in -3.0f32..3.0, oz in -3.0f32..3.0,
            ends in proptest::collection::vec((-6.0f32..6.0, -6.0f32..6.0, 0.2f32..1.5), 1..12),
        ) {
            let mut m = map(0);
            let pts: Vec<f32> = ends.iter().flat_map(|&(x, z, y)| [x, y, z]).collect();
            let n = ends.len();
            let conf = vec![1.0; n];
            m.integrate_flat_rays(&pts, &conf, 0.0, Semantics::default(), rays_from(ox, oz, n)).unwrap();
            let o = m.world_to_cell(ox as f64, oz as f64).unwrap();
            let hits: Vec<(i64, i64)> =
                ends.iter().map(|&(x, z, _)| m.world_to_cell(x as f64, z as f64).unwrap()).collect();
            for key in m.tile_keys() {
                let t = m.tile(key).unwrap();
                let ts = m.params().tile_size as i64;
                for (k, &l) in t.occ.iter().enumerate() {
                    let cell = (key.0 as i64 * ts + (k as i64) / ts, key.1 as i64 * ts + (k as i64) % ts);
                    let obstacle = ends.iter().zip(&hits).any(|(e, h)| *h == cell && e.2 >= 0.15);
                    if obstacle {
                        prop_assert!(l > 0.0);
                    }
                    if l < 0.0 {
                        prop_assert!(!obstacle);
                        // on some ray, before its hit by the margin
                        let d = (((cell.0 - o.0).pow(2) + (cell.1 - o.1).pow(2)) as f64).sqrt();
                        let near_a_ray = hits.iter().any(|h| {
                            let range = (((h.0 - o.0).pow(2) + (h.1 - o.1).pow(2)) as f64).sqrt();
                            let (vr, vc) = ((h.0 - o.0) as f64, (h.1 - o.1) as f64);
                            let (wr, wc) = ((cell.0 - o.0) as f64, (cell.1 - o.1) as f64);
                            let off = (vr * wc - vc * wr).abs() / range.max(1e-9);
                            d < 0.9 * range - 1.0 + 1e-9 && off <= 1.0
                        });
                        prop_assert!(near_a_ray, "cell {:?} freed off every ray", cell);
                    }
                }
            }
        }
    }

    #[test]
    fn semantics_fuse_by_confidence_and_features_are_unit() {
        let mut m = map(2);
        let pts = [[0.0, 0.0, 0.0], [0.01, 0.0, 0.01]];
        let v = [1.0, 0.0];
        let f = [1.0, 0.0, 0.0, 1.0];
        m.integrate(&pts, &[3.0, 1.0], 0.0, Semantics { values: Some(&v), features: Some(&f) }).unwrap();
        let t = m.tile((0, 0)).unwrap();
        assert!((t.value[0] - 0.75).abs() < 1e-6);
        assert!((t.value_conf[0] - 4.0).abs() < 1e-6);
        let n = (t.feature[0].powi(2) + t.feature[1].powi(2)).sqrt();
        assert!((n - 1.0).abs() < 1e-6 && t.feature[0] > t.feature[1]);
        m.attenuate_semantics(0.5).unwrap();
        let t = m.tile((0, 0)).unwrap();
        assert!((t.value[0] - 0.375).abs() < 1e-6 && (t.value_conf[0] - 2.0).abs() < 1e-6);
        assert!(t.trav[0] > 0.0, "geometry untouched");
    }

    #[test]
    fn negative_coordinates_use_floor_tiles() {
        let m = map(0);
        assert_eq!(m.split(-1, -1), ((-1, -1), 15 * 16 + 15));
        assert_eq!(m.split(16, 0), ((1, 0), 0));
        assert_eq!(m.world_to_cell(-0.024, 0.026).unwrap(), (1, 0));
        assert_eq!(m.cell_to_world(2, -3), (-3.0 * 0.05f32 as f64, 2.0 * 0.05f32 as f64));
    }

    #[test]
    fn blocked_motion_marks_cells_ahead() {
        let mut m = map(0);
        // yaw 0 faces -z
        let k = m.mark_blocked_motion([0.0, 0.0], 0.0, 0.1, 0.35, 0.1, 2.0).unwrap();
        assert!(k > 0);
        let mut w = LocalWindow::default();
        m.fill_window((0, 0), 40, false, &mut w);
        for (i, &l) in w.occ.iter().enumerate() {
            let (r, c) = (i / 40, i % 40);
            let (x, z) = m.cell_to_world(r as i64 + w.origin.0, c as i64 + w.origin.1);
            if l > 0.0 {
                assert!(
                    (-0.35 - 1e-6..=-0.1 + 1e-6).contains(&z) && x.abs() <= 0.1 + 1e-6,
                    "marked ({x}, {z})"
                );
            }
        }
        assert!(w.occ[(m.world_to_cell(0.0, -0.2).unwrap().0 - w.origin.0) as usize * 40 + 20] > 0.0);
    }

    #[test]
    fn bad_inputs() {
        let mut m = map(2);
        assert!(matches!(
            m.integrate(&[[f32::NAN, 0.0, 0.0]], &[1.0], 0.0, Semantics::default()),
            Err(ToolError::Value(_))
        ));
        assert!(matches!(
            m.integrate(&[[0.0; 3]], &[-1.0], 0.0, Semantics::default()),
            Err(ToolError::Value(_))
        ));
        assert!(matches!(m.integrate(&[[0.0; 3]], &[], 0.0, Semantics::default()), Err(ToolError::Shape(_))));
        let f = [1.0f32; 3];
        assert!(matches!(
            m.integrate(&[[0.0; 3]], &[1.0], 0.0, Semantics { values: None, features: Some(&f) }),
            Err(ToolError::Shape(_))
        ));
        assert!(GlobalMap::new(MapParams { lambda_occ: 0.0, ..Default::default() }).is_err());
        assert!(m.attenuate_semantics(1.5).is_err());
    }

    #[test]
    fn far_points_are_dropped_and_counted_never_placed() {
        let mut m = map(0);
        let r = m.params.resolution_m as f64;
        let edge = MAX_CELL_INDEX as f64 * r;
        assert_eq!(m.world_to_cell(edge, -edge), Some((-MAX_CELL_INDEX, MAX_CELL_INDEX)));
        for far in [edge * 1.01, 4.7e17, 1e30, f64::INFINITY, f64::NAN] {
            assert_eq!(m.world_to_cell(far, 0.0), None, "{far}");
            assert_eq!(m.world_to_cell(0.0, -far), None, "{far}");
        }
        let pts = [[1e30f32, 0.0, 1e30], [4.7e17, 0.0, 4.7e17], [-1e20, 0.5, 0.0], [0.0, 0.0, 0.0]];
        let stats = m.integrate(&pts, &[1.0; 4], 0.0, Semantics::default()).unwrap();
        assert_eq!((stats.points_out_of_range, stats.points_ground, stats.cells_updated), (3, 1, 1));
        assert_eq!(m.tile_keys(), vec![(0, 0)], "only the near point has a tile");
        let t = m.tile((0, 0)).unwrap();
        assert_eq!(t.count.iter().sum::<u32>(), 1);
        assert_eq!(t.count[0], 1, "the near point is at cell (0, 0)");
    }

    #[test]
    fn blocked_motion_work_is_bounded() {
        let mut m = map(0);
        let t0 = std::time::Instant::now();
        let err = m.mark_blocked_motion([0.0, 0.0], 0.0, 0.0, 1e6, 1e6, 2.0).unwrap_err();
        assert!(matches!(err, ToolError::Value(ref s) if s.contains("cells")), "{err}");
        assert!(m.mark_blocked_motion([1e30, 0.0], 0.0, 0.1, 0.35, 0.1, 2.0).is_err());
        assert!(t0.elapsed().as_secs_f64() < 1.0);
        assert_eq!(m.tile_count(), 0, "a refused mark changes nothing");
        // the largest strip allowed still runs, marking cells inside its box only
        let side = ((MAX_MARK_CELLS as f64).sqrt() - 4.0) * m.params.resolution_m as f64;
        let n = m.mark_blocked_motion([0.0, 0.0], 0.0, 0.0, side * 0.5, side * 0.25, 2.0).unwrap();
        assert!(n > 0 && (n as u64) < MAX_MARK_CELLS);
    }
    #[test]
    fn disk_offsets_are_the_cells_within_the_radius() {
        assert_eq!(disk_offsets(0).unwrap(), vec![(0, 0)]);
        let d = disk_offsets(2).unwrap();
        // 13 cells: the centre, 4 at distance 1, 4 at sqrt 2, 4 at 2
        assert_eq!(d.len(), 13);
        assert_eq!(d[0], (-2, 0), "a outer, b inner");
        assert!(d.iter().all(|(a, b)| a * a + b * b <= 4));
        assert!(matches!(disk_offsets(MAX_DISK_RADIUS_CELLS + 1), Err(ToolError::Value(_))));
    }

    #[test]
    fn integrate_pixels_checks_its_inputs() {
        let mut m = map(0);
        let pts = [0.0f32; 6];
        let frame = PixelFrame {
            points_xyz: &pts,
            confidence: &[1.0],
            select: &[true, true],
            floor_values: None,
            origin: None,
            range_sigma_rel: 0.0,
        };
        assert!(matches!(m.integrate_pixels(frame, 0.0, None), Err(ToolError::Shape(_))));
        let sel = [true, false];
        let frame = PixelFrame {
            points_xyz: &pts,
            confidence: &[1.0, 1.0],
            select: &sel,
            floor_values: None,
            origin: None,
            range_sigma_rel: 0.0,
        };
        let nan_disk = FloorDisk { center_xz: [f32::NAN, 0.0], radius_cells: 1, confidence: 0.1 };
        assert!(matches!(m.integrate_pixels(frame, 0.0, Some(nan_disk)), Err(ToolError::Value(_))));
        let fv = FloorValues { values: &[0.5], confidence: &[1.0, 1.0], floor: &sel };
        let frame = PixelFrame { floor_values: Some(fv), ..frame };
        assert!(matches!(m.integrate_pixels(frame, 0.0, None), Err(ToolError::Shape(_))));
        // a NaN value confidence on a selected floor pixel is reported, not clamped away
        let fv = FloorValues { values: &[0.5, 0.5], confidence: &[f32::NAN, 1.0], floor: &sel };
        let frame = PixelFrame { floor_values: Some(fv), ..frame };
        assert!(matches!(m.integrate_pixels(frame, 0.0, None), Err(ToolError::Value(_))));
        assert_eq!(m.tile_count(), 0, "failed integrations change nothing");
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(32))]
        /// integrate_pixels == integrate_flat of the points gathered by hand (same order)
        #[test]
        fn integrate_pixels_is_select_then_integrate(
            seed in any::<u64>(), n in 1usize..300, with_values in any::<bool>(), radius in 0u32..6,
        ) {
            use rand::{Rng, SeedableRng};
            let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
            let floor_y = 0.3f32;
            let mut pts = vec![f32::NAN; 3 * n];
            let mut conf = vec![0.0f32; n];
            let mut select = vec![false; n];
            let mut floor = vec![false; n];
            let mut values = vec![0.0f32; n];
            let mut vconf = vec![0.0f32; n];
            for i in 0..n {
                select[i] = rng.random::<f32>() < 0.7;
                if select[i] {
                    pts[3 * i] = rng.random_range(-2.0..2.0);
                    pts[3 * i + 1] = floor_y + rng.random_range(-0.2..1.0);
                    pts[3 * i + 2] = rng.random_range(-2.0..2.0);
                }
                conf[i] = rng.random_range(0.0..1.0);
                floor[i] = rng.random::<f32>() < 0.5;
                values[i] = rng.random_range(0.0..1.0);
                vconf[i] = if rng.random::<f32>() < 0.2 { 0.0 } else { rng.random_range(0.0..1.0) };
            }
            let disk = FloorDisk { center_xz: [0.35, -0.4], radius_cells: radius, confidence: 0.1 };
            let fv = FloorValues { values: &values, confidence: &vconf, floor: &floor };
            let frame = PixelFrame {
                points_xyz: &pts, confidence: &conf, select: &select,
                floor_values: with_values.then_some(fv),
                origin: None,
                range_sigma_rel: 0.0,
            };
            let mut a = map(0);
            let sa = a.integrate_pixels(frame, floor_y, Some(disk)).unwrap();
            // the reference: gather by hand
            let (mut p, mut c, mut v) = (Vec::new(), Vec::new(), Vec::new());
            for i in (0..n).filter(|&i| select[i]) {
                p.extend_from_slice(&pts[3 * i..3 * i + 3]);
                if with_values {
                    v.push(if floor[i] { values[i] } else { 0.0 });
                    c.push((conf[i] * if floor[i] { vconf[i] } else { 1.0 }).max(1e-3));
                } else {
                    c.push(conf[i]);
                }
            }
            let r = radius as i32;
            for a in -r..=r {
                for b in -r..=r {
                    if a * a + b * b <= r * r {
                        p.extend_from_slice(&[a as f32 * 0.05 + 0.35, floor_y, b as f32 * 0.05 - 0.4]);
                        c.push(0.1);
                        v.push(0.0);
                    }
                }
            }
            let mut b = map(0);
            let sem = Semantics { values: with_values.then_some(v.as_slice()), features: None };
            let sb = b.integrate_flat(&p, &c, floor_y, sem).unwrap();
            prop_assert_eq!(sa, sb);
            prop_assert!(a == b, "maps differ");
        }
    }
}
