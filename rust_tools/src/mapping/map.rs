//! The Global Top-Down Map (paper §Global Bird's-Eye-View Map, Appendix map_planning_details):
//! world-aligned, unbounded, stored as fixed-size square tiles allocated on demand.
//!
//! Cells: the global cell of a world point `(x, y, z)` is `(row, col) = (round(z / r),
//! round(x / r))` with `r = resolution_m`; its centre is `(x, z) = (col r, row r)`. A tile of side
//! `T` cells holds the cells with `floor(row / T) = tile_row`, `floor(col / T) = tile_col`.
//!
//! Layers, per cell:
//! - `trav`: traversability evidence, the confidence-weighted count of ground-supported points;
//! - `occ`: occupancy log-odds `l_t = lambda_occ l_{t-1} + l_obs` (eq. log_odds_update), applied
//!   to every cell observed in a frame; with a ray origin ([`GlobalMap::integrate_flat_rays`]),
//!   the cells a pixel's ray crosses before its hit take negative `l_obs` (free-space evidence),
//!   so phantom obstacles from flying pixels fade when seen through (ours: the paper keeps free
//!   space in `trav` only, and its obstacles never clear);
//! - `explored`: 1 once any point fell in the cell; `count`: frames that observed the cell;
//! - `value`, `value_conf`: confidence-weighted mean semantic value and its accumulated weight;
//! - `feature` (D per cell), `feature_conf`: confidence-weighted mean feature, re-normalised to
//!   unit length after each fusion.
//!
//! A cell is *occupied* when `occ > occ_threshold_logodds` (probability above `sigmoid` of it; 1/2 with the default 0) and *navigable* when it has
//! traversability evidence and is not occupied: occupancy masks traversability.

use std::collections::{HashMap, HashSet};
use std::hash::{BuildHasherDefault, Hasher};

use crate::error::{ToolError, ToolResult};

/// A small multiplicative hasher for integer cell and tile keys (the Firefox / rustc "Fx"
/// hash): the maps here are keyed by a few integers from our own computations, so the DoS
/// resistance of the default SipHash buys nothing and costs a third of a frame's fusion time.
#[derive(Debug, Default, Clone, Copy)]
pub struct FxHasher(u64);

impl Hasher for FxHasher {
    #[inline]
    fn write(&mut self, bytes: &[u8]) {
        for chunk in bytes.chunks(8) {
            let mut b = [0u8; 8];
            b[..chunk.len()].copy_from_slice(chunk);
            self.write_u64(u64::from_le_bytes(b));
        }
    }
    #[inline]
    fn write_u64(&mut self, x: u64) {
        self.0 = (self.0.rotate_left(5) ^ x).wrapping_mul(0x51_7c_c1_b7_27_22_0a_95);
    }
    #[inline]
    fn write_i64(&mut self, x: i64) {
        self.write_u64(x as u64);
    }
    #[inline]
    fn write_i32(&mut self, x: i32) {
        self.write_u64(x as u32 as u64);
    }
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }
}

type FxBuild = BuildHasherDefault<FxHasher>;

/// Key of a tile: `(tile_row, tile_col)` = `(floor(row / T), floor(col / T))`.
pub type TileKey = (i32, i32);

/// Version of the tile byte layout written by [`GlobalMap::tile_bytes`].
pub const TILE_FORMAT_VERSION: u16 = 1;
const TILE_MAGIC: &[u8; 4] = b"LGTM";
const HEADER_LEN: usize = 4 + 2 + 2 + 2 + 2 + 4 + 4;

/// Height bands (metres, relative to the floor height given with each frame) that decide which
/// points are ground and which are obstacles. Points in neither band are ignored.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct HeightBands {
    /// Points with `|y - floor_y| <= ground_tolerance_m` support traversability.
    pub ground_tolerance_m: f32,
    /// Points with `obstacle_min_m <= y - floor_y <= obstacle_max_m` are obstacles.
    pub obstacle_min_m: f32,
    /// Upper end of the obstacle band (ceilings and lamps above it are ignored).
    pub obstacle_max_m: f32,
}

impl Default for HeightBands {
    fn default() -> Self {
        Self { ground_tolerance_m: 0.10, obstacle_min_m: 0.15, obstacle_max_m: 1.60 }
    }
}

/// Parameters of a [`GlobalMap`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapParams {
    pub resolution_m: f32,
    pub tile_size: usize,
    pub feature_dim: usize,
    /// Occupancy decay `lambda_occ` of eq. log_odds_update, in (0, 1].
    pub lambda_occ: f32,
    /// Log-odds added by one confident obstacle observation of a cell.
    pub occ_hit_logodds: f32,
    /// Log-odds are clamped to `[-occ_free_clamp, occ_clamp]`.
    pub occ_clamp: f32,
    /// A cell is occupied when its log-odds exceed this (>= 0): the logistic transform of
    /// eq. log_odds_update above `sigmoid(occ_threshold_logodds)`. With 0 a single hit of any
    /// weight makes a cell an obstacle; above 0 a weak observation (a far, low-confidence pixel)
    /// must be confirmed before it blocks.
    pub occ_threshold_logodds: f32,
    /// Log-odds removed from a cell that a ray crossed towards a farther hit, times the ray's
    /// weight `min(1, w)` (free-space evidence, see [`GlobalMap::integrate_flat_rays`]).
    pub occ_miss_logodds: f32,
    /// Lower clamp magnitude of the log-odds: free space saturates there, so a newly seen obstacle
    /// needs a bounded number of hits.
    pub occ_free_clamp: f32,
    /// A ray clears the cells nearer than `(1 - free_margin_rel) * range - 1 cell`: the last
    /// stretch before its hit is left alone, it lies within the depth's own error.
    pub free_margin_rel: f32,
    /// A ray clears a cell only where it runs at most this high above the floor: below the top of
    /// a solid object it would have hit it, above it proves nothing (a ray over a bed).
    pub free_max_height_m: f32,
    pub bands: HeightBands,
}

impl Default for MapParams {
    fn default() -> Self {
        Self {
            resolution_m: 0.05,
            tile_size: 64,
            feature_dim: 0,
            lambda_occ: 0.98,
            occ_hit_logodds: 0.85,
            occ_clamp: 10.0,
            occ_threshold_logodds: 0.0,
            occ_miss_logodds: 0.4,
            occ_free_clamp: 2.0,
            free_margin_rel: 0.1,
            free_max_height_m: 0.6,
            bands: HeightBands::default(),
        }
    }
}

impl MapParams {
    /// Checks every parameter's domain.
    pub fn validate(&self) -> ToolResult<()> {
        let pos = |name: &str, v: f32| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(ToolError::value(format!("{name} must be finite and > 0, got {v}")))
            }
        };
        pos("resolution_m", self.resolution_m)?;
        pos("occ_hit_logodds", self.occ_hit_logodds)?;
        pos("occ_clamp", self.occ_clamp)?;
        pos("occ_free_clamp", self.occ_free_clamp)?;
        if !(self.free_max_height_m.is_finite() && self.free_max_height_m >= 0.0) {
            return Err(ToolError::value("free_max_height_m must be finite and >= 0"));
        }
        if !(self.occ_threshold_logodds.is_finite()
            && self.occ_threshold_logodds >= 0.0
            && self.occ_threshold_logodds < self.occ_clamp)
        {
            return Err(ToolError::value(format!(
                "occ_threshold_logodds must be finite, >= 0 and below occ_clamp, got {}",
                self.occ_threshold_logodds
            )));
        }
        if !(self.occ_miss_logodds.is_finite() && self.occ_miss_logodds >= 0.0) {
            return Err(ToolError::value(format!(
                "occ_miss_logodds must be finite and >= 0, got {}",
                self.occ_miss_logodds
            )));
        }
        if !(0.0..1.0).contains(&self.free_margin_rel) {
            return Err(ToolError::value(format!(
                "free_margin_rel must be in [0, 1), got {}",
                self.free_margin_rel
            )));
        }
        if !(self.lambda_occ > 0.0 && self.lambda_occ <= 1.0) {
            return Err(ToolError::value(format!("lambda_occ must be in (0, 1], got {}", self.lambda_occ)));
        }
        if self.tile_size < 4 || self.tile_size > 1024 {
            return Err(ToolError::value(format!("tile_size must be in [4, 1024], got {}", self.tile_size)));
        }
        if self.feature_dim > 4096 {
            return Err(ToolError::value(format!("feature_dim must be <= 4096, got {}", self.feature_dim)));
        }
        let b = &self.bands;
        if !(b.ground_tolerance_m.is_finite() && b.ground_tolerance_m >= 0.0) {
            return Err(ToolError::value("ground_tolerance_m must be finite and >= 0"));
        }
        if !(b.obstacle_min_m.is_finite()
            && b.obstacle_max_m.is_finite()
            && b.obstacle_min_m < b.obstacle_max_m)
        {
            return Err(ToolError::value("the obstacle band needs finite obstacle_min_m < obstacle_max_m"));
        }
        if b.obstacle_min_m <= b.ground_tolerance_m {
            return Err(ToolError::value("obstacle_min_m must lie above ground_tolerance_m"));
        }
        Ok(())
    }
}

/// One tile: every layer as a flat row-major array of `T * T` cells (`T * T * D` for features).
#[derive(Debug, Clone, PartialEq)]
pub struct Tile {
    pub trav: Vec<f32>,
    pub occ: Vec<f32>,
    pub explored: Vec<u8>,
    pub count: Vec<u32>,
    pub value: Vec<f32>,
    pub value_conf: Vec<f32>,
    pub feature_conf: Vec<f32>,
    pub feature: Vec<f32>,
}

impl Tile {
    fn new(t: usize, d: usize) -> Self {
        let n = t * t;
        Self {
            trav: vec![0.0; n],
            occ: vec![0.0; n],
            explored: vec![0; n],
            count: vec![0; n],
            value: vec![0.0; n],
            value_conf: vec![0.0; n],
            feature_conf: vec![0.0; n],
            feature: vec![0.0; n * d],
        }
    }
}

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
    /// Relative standard deviation of the frame's range (depth) error, `sigma(r) = range_sigma_rel
    /// * r`: each obstacle hit is evidence along its ray over the cells that error covers, for the
    /// surface within about 1.3 sigma of the hit and against it beyond (see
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
/// `-4.2` at the window's edge (callers clamp the negative side at -1).
fn range_log_ratio(u: f64) -> f64 {
    1.0 - u * u / RATIO_WIDTH2
}

/// One frame's evidence in a cell from the hits whose ray windows reach it: the largest share
/// for a surface there and the largest against, each in [0, 1] (one correlated observation per
/// frame: its range error is shared by its pixels, so its rays' evidence is not summed).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct RangeEvidence {
    pos: f32,
    neg: f32,
}

/// Longest ray, in cells (20 m at 5 cm): farther hits clear only up to this distance.
pub const MAX_RAY_CELLS: i64 = 400;

/// Largest `|row|` or `|col|` of a map cell (2^30: 53 687 km at 5 cm). Tile keys stay far inside
/// `i32` and cell arithmetic inside `i64`; a world point beyond it has no cell (it is dropped and
/// counted by [`GlobalMap::integrate`], refused elsewhere), so it can never wrap onto a near one.
pub const MAX_CELL_INDEX: i64 = 1 << 30;

/// Most cells [`GlobalMap::mark_blocked_motion`] examines (the bounding box of its strip): a
/// forward step of the paper marks a few dozen; 2^20 is a 51 m square at 5 cm.
pub const MAX_MARK_CELLS: u64 = 1 << 20;

/// The cell index of a coordinate already divided by the resolution, if it is a map cell.
#[inline]
fn cell_index(v: f64) -> Option<i64> {
    let c = v.round();
    // NaN fails the comparison
    (c.abs() <= MAX_CELL_INDEX as f64).then_some(c as i64)
}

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

/// The unbounded world-aligned map.
#[derive(Debug, Clone)]
pub struct GlobalMap {
    params: MapParams,
    tiles: HashMap<TileKey, Tile, FxBuild>,
    dirty: HashSet<TileKey, FxBuild>,
}

impl PartialEq for GlobalMap {
    fn eq(&self, other: &Self) -> bool {
        self.params == other.params && self.tiles == other.tiles
    }
}

#[inline]
fn floor_div(a: i64, b: i64) -> i64 {
    a.div_euclid(b)
}

impl GlobalMap {
    /// An empty map; fails on parameters outside their domain.
    pub fn new(params: MapParams) -> ToolResult<Self> {
        params.validate()?;
        Ok(Self { params, tiles: HashMap::default(), dirty: HashSet::default() })
    }

    pub fn params(&self) -> &MapParams {
        &self.params
    }

    /// Number of allocated tiles.
    pub fn tile_count(&self) -> usize {
        self.tiles.len()
    }

    /// Keys of the allocated tiles, sorted.
    pub fn tile_keys(&self) -> Vec<TileKey> {
        let mut k: Vec<TileKey> = self.tiles.keys().copied().collect();
        k.sort_unstable();
        k
    }

    pub fn tile(&self, key: TileKey) -> Option<&Tile> {
        self.tiles.get(&key)
    }

    /// Global cell `(row, col)` of a world point `(x, z)`: `(round(z / r), round(x / r))`;
    /// `None` when a coordinate is not finite or the cell lies beyond [`MAX_CELL_INDEX`].
    #[inline]
    pub fn world_to_cell(&self, x: f64, z: f64) -> Option<(i64, i64)> {
        let r = self.params.resolution_m as f64;
        Some((cell_index(z / r)?, cell_index(x / r)?))
    }

    /// World `(x, z)` of the centre of global cell `(row, col)`.
    #[inline]
    pub fn cell_to_world(&self, row: i64, col: i64) -> (f64, f64) {
        let r = self.params.resolution_m as f64;
        (col as f64 * r, row as f64 * r)
    }

    /// `(min_x, min_z, max_x, max_z)` in metres of the cell edges covered by allocated tiles.
    pub fn bounds(&self) -> Option<(f64, f64, f64, f64)> {
        if self.tiles.is_empty() {
            return None;
        }
        let t = self.params.tile_size as i64;
        let r = self.params.resolution_m as f64;
        let (mut r0, mut c0, mut r1, mut c1) = (i64::MAX, i64::MAX, i64::MIN, i64::MIN);
        for &(tr, tc) in self.tiles.keys() {
            r0 = r0.min(tr as i64 * t);
            c0 = c0.min(tc as i64 * t);
            r1 = r1.max(tr as i64 * t + t - 1);
            c1 = c1.max(tc as i64 * t + t - 1);
        }
        Some(((c0 as f64 - 0.5) * r, (r0 as f64 - 0.5) * r, (c1 as f64 + 0.5) * r, (r1 as f64 + 0.5) * r))
    }

    #[inline]
    fn split(&self, row: i64, col: i64) -> (TileKey, usize) {
        let t = self.params.tile_size as i64;
        let (tr, tc) = (floor_div(row, t), floor_div(col, t));
        let idx = ((row - tr * t) * t + (col - tc * t)) as usize;
        ((tr as i32, tc as i32), idx)
    }

    fn tile_mut(&mut self, key: TileKey) -> &mut Tile {
        let (t, d) = (self.params.tile_size, self.params.feature_dim);
        self.dirty.insert(key);
        self.tiles.entry(key).or_insert_with(|| Tile::new(t, d))
    }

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
    /// confidences)`. With `rays.range_sigma_rel = s > 0`, that surface lies along the cell's ray
    /// (from the origin's cell) at its range `r` (cells) give or take `sigma = s * r`: each cell
    /// of that ray within `MAX_SPREAD_SIGMAS` sigmas (one per cell of the ray's dominant axis, in
    /// front of the camera) at `u` sigmas from the hit takes `w g(u)`, `g` the log-likelihood ratio
    /// of a normal range error against a uniform one over the window, 1 at the hit
    /// ([`range_log_ratio`]): evidence for the surface within 1.32 sigma, against it beyond (the
    /// negative side clamped at `-w`), behind the hit as in front of it. One frame's range error is
    /// shared by its pixels, so per cell the frame keeps the largest share for and the largest
    /// against of its rays, not their sum: `hit * pos` if any ray of the frame puts the surface
    /// there (a frame never clears what it sees), else `-miss * max(neg, free-space weight)`. Many
    /// frames with their own scale errors then agree on the surface where their windows overlap,
    /// and clear the cells only some of them hit (a wall seen often stays as thin as its views'
    /// spread allows, instead of as thick as their union). With `s = 0` (exact depth) or without
    /// rays, each cell keeps its own `w`.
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
    /// [`GlobalMap::integrate_flat_rays`]): per reached cell, the largest positive share and the
    /// largest negative share of the frame's rays (each in [0, 1]).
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
                if g > 0.0 {
                    e.pos = e.pos.max(w * g as f32);
                } else {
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

    /// Serialises one tile (layout version [`TILE_FORMAT_VERSION`], little-endian):
    ///
    /// ```text
    /// offset  size          field
    /// 0       4             magic "LGTM"
    /// 4       2             u16 format version (1)
    /// 6       2             u16 tile side T
    /// 8       2             u16 feature dimension D
    /// 10      2             u16 reserved (0)
    /// 12      4             i32 tile_row
    /// 16      4             i32 tile_col
    /// 20      4 T^2         f32 trav
    ///         4 T^2         f32 occ (log-odds)
    ///         T^2           u8  explored
    ///         4 T^2         u32 count
    ///         4 T^2         f32 value
    ///         4 T^2         f32 value_conf
    ///         4 T^2         f32 feature_conf
    ///         4 T^2 D       f32 feature (cell-major: the D numbers of cell 0, then cell 1, ...)
    /// ```
    pub fn tile_bytes(&self, key: TileKey) -> Option<Vec<u8>> {
        let tile = self.tiles.get(&key)?;
        let (t, d) = (self.params.tile_size, self.params.feature_dim);
        let n = t * t;
        let mut out = Vec::with_capacity(HEADER_LEN + n * (4 * 6 + 1) + 4 * n * d);
        out.extend_from_slice(TILE_MAGIC);
        out.extend_from_slice(&TILE_FORMAT_VERSION.to_le_bytes());
        out.extend_from_slice(&(t as u16).to_le_bytes());
        out.extend_from_slice(&(d as u16).to_le_bytes());
        out.extend_from_slice(&0u16.to_le_bytes());
        out.extend_from_slice(&key.0.to_le_bytes());
        out.extend_from_slice(&key.1.to_le_bytes());
        let put =
            |out: &mut Vec<u8>, v: &[f32]| v.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        put(&mut out, &tile.trav);
        put(&mut out, &tile.occ);
        out.extend_from_slice(&tile.explored);
        tile.count.iter().for_each(|x| out.extend_from_slice(&x.to_le_bytes()));
        put(&mut out, &tile.value);
        put(&mut out, &tile.value_conf);
        put(&mut out, &tile.feature_conf);
        put(&mut out, &tile.feature);
        Some(out)
    }

    /// Parses bytes written by [`GlobalMap::tile_bytes`] for this map's tile size and feature
    /// dimension; any mismatch or truncation is a [`ToolError::Snapshot`].
    pub fn parse_tile(&self, bytes: &[u8]) -> ToolResult<(TileKey, Tile)> {
        let bad = |m: String| ToolError::Snapshot(m);
        if bytes.len() < HEADER_LEN || &bytes[0..4] != TILE_MAGIC {
            return Err(bad("not a map tile (bad magic or too short)".into()));
        }
        let u16_at = |o: usize| u16::from_le_bytes([bytes[o], bytes[o + 1]]);
        let i32_at = |o: usize| i32::from_le_bytes([bytes[o], bytes[o + 1], bytes[o + 2], bytes[o + 3]]);
        let version = u16_at(4);
        if version != TILE_FORMAT_VERSION {
            return Err(bad(format!("tile format version {version}, expected {TILE_FORMAT_VERSION}")));
        }
        let (t, d) = (u16_at(6) as usize, u16_at(8) as usize);
        if t != self.params.tile_size || d != self.params.feature_dim {
            return Err(bad(format!(
                "tile of side {t} and feature_dim {d} does not fit a map of side {} and feature_dim {}",
                self.params.tile_size, self.params.feature_dim
            )));
        }
        let key = (i32_at(12), i32_at(16));
        let n = t * t;
        let expect = HEADER_LEN + n * (4 * 6 + 1) + 4 * n * d;
        if bytes.len() != expect {
            return Err(bad(format!("tile is {} bytes, expected {expect}", bytes.len())));
        }
        let mut at = HEADER_LEN;
        let mut f32s = |len: usize| {
            let v: Vec<f32> = bytes[at..at + 4 * len]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            at += 4 * len;
            v
        };
        let trav = f32s(n);
        let occ = f32s(n);
        let mut tile = Tile::new(0, 0);
        tile.trav = trav;
        tile.occ = occ;
        let explored = bytes[at..at + n].to_vec();
        at += n;
        let count: Vec<u32> = bytes[at..at + 4 * n]
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        at += 4 * n;
        let mut f32s = |len: usize| {
            let v: Vec<f32> = bytes[at..at + 4 * len]
                .chunks_exact(4)
                .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
                .collect();
            at += 4 * len;
            v
        };
        tile.value = f32s(n);
        tile.value_conf = f32s(n);
        tile.feature_conf = f32s(n);
        tile.feature = f32s(n * d);
        tile.explored = explored;
        tile.count = count;
        Ok((key, tile))
    }

    /// Content hash of tile bytes: BLAKE3, 32 bytes.
    pub fn hash_bytes(bytes: &[u8]) -> [u8; 32] {
        *blake3::hash(bytes).as_bytes()
    }

    /// The tiles changed since the previous call (or since creation / restore), as
    /// `(key, blake3 hash, bytes)` sorted by key; clears the change set.
    pub fn snapshot_changed(&mut self) -> Vec<(TileKey, [u8; 32], Vec<u8>)> {
        let mut keys: Vec<TileKey> = self.dirty.drain().collect();
        keys.sort_unstable();
        keys.into_iter().filter_map(|k| self.tile_bytes(k).map(|b| (k, Self::hash_bytes(&b), b))).collect()
    }

    /// Every tile as `(key, hash, bytes)`, sorted by key (does not touch the change set).
    pub fn snapshot_all(&self) -> Vec<(TileKey, [u8; 32], Vec<u8>)> {
        self.tile_keys()
            .into_iter()
            .filter_map(|k| self.tile_bytes(k).map(|b| (k, Self::hash_bytes(&b), b)))
            .collect()
    }

    /// Restores tiles from `(key, hash, bytes)`: each hash must match its bytes and each key the
    /// key inside the bytes, else nothing changes and a [`ToolError::Snapshot`] is returned.
    /// With `replace` the map first drops every tile (restoring all tiles of a snapshot then
    /// gives a bit-identical map); otherwise the given tiles overwrite their keys. The change
    /// set is cleared.
    pub fn restore(&mut self, tiles: &[(TileKey, [u8; 32], &[u8])], replace: bool) -> ToolResult<()> {
        let mut parsed = Vec::with_capacity(tiles.len());
        for (key, hash, bytes) in tiles {
            if Self::hash_bytes(bytes) != *hash {
                return Err(ToolError::Snapshot(format!(
                    "tile {key:?}: content hash does not match its bytes"
                )));
            }
            let (k, tile) = self.parse_tile(bytes)?;
            if k != *key {
                return Err(ToolError::Snapshot(format!("tile bytes hold key {k:?}, not {key:?}")));
            }
            parsed.push((k, tile));
        }
        if replace {
            self.tiles.clear();
        }
        self.tiles.extend(parsed);
        self.dirty.clear();
        Ok(())
    }

    /// Copies a `size x size` window whose cell `(o, o)`, `o = size / 2`, is global cell
    /// `center` into `out` (eq. gtm_project_app with the window snapped to the global grid:
    /// window `(i, j)` is global `(center.0 + i - o, center.1 + j - o)`). Cells of unallocated
    /// tiles are unknown: zero evidence everywhere.
    pub fn fill_window(&self, center: (i64, i64), size: usize, with_features: bool, out: &mut LocalWindow) {
        let d = if with_features { self.params.feature_dim } else { 0 };
        out.reset(size, d);
        out.origin = (center.0 - (size / 2) as i64, center.1 - (size / 2) as i64);
        out.occ_threshold = self.params.occ_threshold_logodds;
        let t = self.params.tile_size as i64;
        let (r0, c0) = out.origin;
        let (r1, c1) = (r0 + size as i64, c0 + size as i64);
        let (tr0, tr1) = (floor_div(r0, t), floor_div(r1 - 1, t));
        let (tc0, tc1) = (floor_div(c0, t), floor_div(c1 - 1, t));
        for tr in tr0..=tr1 {
            for tc in tc0..=tc1 {
                let Some(tile) = self.tiles.get(&(tr as i32, tc as i32)) else { continue };
                // overlap of this tile with the window, in global cells
                let (gr0, gr1) = ((tr * t).max(r0), (tr * t + t).min(r1));
                let (gc0, gc1) = ((tc * t).max(c0), (tc * t + t).min(c1));
                let len = (gc1 - gc0) as usize;
                for gr in gr0..gr1 {
                    let src = ((gr - tr * t) * t + (gc0 - tc * t)) as usize;
                    let dst = (gr - r0) as usize * size + (gc0 - c0) as usize;
                    out.trav[dst..dst + len].copy_from_slice(&tile.trav[src..src + len]);
                    out.occ[dst..dst + len].copy_from_slice(&tile.occ[src..src + len]);
                    out.explored[dst..dst + len].copy_from_slice(&tile.explored[src..src + len]);
                    out.count[dst..dst + len].copy_from_slice(&tile.count[src..src + len]);
                    out.value[dst..dst + len].copy_from_slice(&tile.value[src..src + len]);
                    out.value_conf[dst..dst + len].copy_from_slice(&tile.value_conf[src..src + len]);
                    if d > 0 {
                        out.feature[dst * d..(dst + len) * d]
                            .copy_from_slice(&tile.feature[src * d..(src + len) * d]);
                    }
                }
            }
        }
    }
}

impl GlobalMap {
    /// Copies the features of the `h x w` block of global cells starting at `origin` into
    /// `out` (row-major `h * w * D`, zero where no tile exists).
    pub fn fill_features(&self, origin: (i64, i64), h: usize, w: usize, out: &mut Vec<f32>) {
        let d = self.params.feature_dim;
        out.clear();
        out.resize(h * w * d, 0.0);
        if d == 0 || h == 0 || w == 0 {
            return;
        }
        let t = self.params.tile_size as i64;
        let (r0, c0) = origin;
        let (r1, c1) = (r0 + h as i64, c0 + w as i64);
        for tr in floor_div(r0, t)..=floor_div(r1 - 1, t) {
            for tc in floor_div(c0, t)..=floor_div(c1 - 1, t) {
                let Some(tile) = self.tiles.get(&(tr as i32, tc as i32)) else { continue };
                let (gr0, gr1) = ((tr * t).max(r0), (tr * t + t).min(r1));
                let (gc0, gc1) = ((tc * t).max(c0), (tc * t + t).min(c1));
                let len = (gc1 - gc0) as usize;
                for gr in gr0..gr1 {
                    let src = ((gr - tr * t) * t + (gc0 - tc * t)) as usize;
                    let dst = (gr - r0) as usize * w + (gc0 - c0) as usize;
                    out[dst * d..(dst + len) * d].copy_from_slice(&tile.feature[src * d..(src + len) * d]);
                }
            }
        }
    }
}

/// A fixed-size world-aligned window of the map (row from z, column from x), flat row-major.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct LocalWindow {
    pub size: usize,
    pub feature_dim: usize,
    /// Global cell of window cell (0, 0).
    pub origin: (i64, i64),
    /// The map's `occ_threshold_logodds`: cells with log-odds above it are occupied.
    pub occ_threshold: f32,
    pub trav: Vec<f32>,
    pub occ: Vec<f32>,
    pub explored: Vec<u8>,
    pub count: Vec<u32>,
    pub value: Vec<f32>,
    pub value_conf: Vec<f32>,
    /// `size * size * feature_dim`, empty when features were not requested.
    pub feature: Vec<f32>,
}

impl LocalWindow {
    fn reset(&mut self, size: usize, d: usize) {
        let n = size * size;
        self.size = size;
        self.feature_dim = d;
        for v in [&mut self.trav, &mut self.occ, &mut self.value, &mut self.value_conf] {
            v.clear();
            v.resize(n, 0.0);
        }
        self.explored.clear();
        self.explored.resize(n, 0);
        self.count.clear();
        self.count.resize(n, 0);
        self.feature.clear();
        self.feature.resize(n * d, 0.0);
    }

    /// Occupied cells: log-odds above the map's `occ_threshold_logodds`.
    pub fn occupied(&self) -> Vec<bool> {
        let th = self.occ_threshold;
        self.occ.iter().map(|&l| l > th).collect()
    }

    /// Navigable cells: traversability evidence and not occupied.
    pub fn navigable(&self) -> Vec<bool> {
        let th = self.occ_threshold;
        self.trav.iter().zip(&self.occ).map(|(&t, &l)| t > 0.0 && l <= th).collect()
    }

    /// Known cells: observed at least once (else unknown).
    pub fn known(&self) -> Vec<bool> {
        self.explored.iter().map(|&e| e != 0).collect()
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
    use proptest::prelude::*;

    fn map(d: usize) -> GlobalMap {
        GlobalMap::new(MapParams { tile_size: 16, feature_dim: d, ..Default::default() }).unwrap()
    }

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
        /// full hit; every other changed cell lies on the ray; within 1.32 sigma of the hit (less a
        /// cell of rounding) the surface gains evidence below the hit's, beyond it (plus a cell)
        /// loses at most as much, behind the hit as in front of it; nothing beyond 3 sigma behind
        /// the hit changes; without s only the hit and the free cells in front change.
        #[test]
        fn a_hit_is_evidence_for_its_surface_near_it_and_against_it_beyond(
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
                if u.abs() + 1.0 < 1.32 * sigma {
                    prop_assert!(l > 0.0, "{l} at {u} cells, sigma {sigma}: the surface may be here");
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
        // is an obstacle (a band as thick as the errors' union), with it only where their windows
        // agree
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
        assert!(spread.len() + 3 <= sharp.len(), "{spread:?} vs {sharp:?}");
        assert!(spread.iter().any(|x| (x - 3.0).abs() < 0.01), "the wall stays at 3 m: {spread:?}");
        assert!(spread.iter().all(|x| (x - 3.0).abs() <= 0.2), "and near it: {spread:?}");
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

    fn random_map(seed: u64, frames: usize) -> GlobalMap {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
        let mut m = map(3);
        for _ in 0..frames {
            let n = rng.random_range(1..300);
            let pts: Vec<[f32; 3]> = (0..n)
                .map(|_| {
                    [rng.random_range(-3.0..3.0), rng.random_range(-0.1..1.5), rng.random_range(-3.0..3.0)]
                })
                .collect();
            let conf: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..1.0)).collect();
            let vals: Vec<f32> = (0..n).map(|_| rng.random_range(0.0..1.0)).collect();
            let feats: Vec<f32> = (0..3 * n).map(|_| rng.random_range(-1.0..1.0)).collect();
            m.integrate(&pts, &conf, 0.0, Semantics { values: Some(&vals), features: Some(&feats) }).unwrap();
        }
        m
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        #[test]
        fn snapshot_restore_is_identity(seed in any::<u64>(), frames in 1usize..5) {
            let mut m = random_map(seed, frames);
            let snap = m.snapshot_changed();
            prop_assert_eq!(snap.len(), m.tile_count());
            prop_assert!(m.snapshot_changed().is_empty(), "the change set is cleared");
            let mut fresh = map(3);
            let refs: Vec<(TileKey, [u8; 32], &[u8])> = snap.iter().map(|(k, h, b)| (*k, *h, b.as_slice())).collect();
            fresh.restore(&refs, true).unwrap();
            prop_assert!(fresh == m);
            // bit-identical: the re-serialised tiles hash the same
            let again = fresh.snapshot_all();
            prop_assert_eq!(again.iter().map(|t| t.1).collect::<Vec<_>>(), snap.iter().map(|t| t.1).collect::<Vec<_>>());
        }
    }

    #[test]
    fn changed_tiles_only_and_corruption_is_detected() {
        let mut m = random_map(1, 2);
        let first = m.snapshot_changed();
        m.integrate(&[[0.01, 0.0, 0.01]], &[1.0], 0.0, Semantics::default()).unwrap();
        let second = m.snapshot_changed();
        assert_eq!(second.len(), 1);
        assert_eq!(second[0].0, (0, 0));
        // latest version of every tile restores the map
        let mut latest: HashMap<TileKey, ([u8; 32], Vec<u8>)> = HashMap::new();
        for (k, h, b) in first.into_iter().chain(second) {
            latest.insert(k, (h, b));
        }
        let refs: Vec<(TileKey, [u8; 32], &[u8])> =
            latest.iter().map(|(k, (h, b))| (*k, *h, b.as_slice())).collect();
        let mut fresh = map(3);
        fresh.restore(&refs, true).unwrap();
        assert!(fresh == m);
        // corrupt one byte: hash mismatch
        let (k, h, b) = &m.snapshot_all()[0];
        let mut bad = b.clone();
        bad[HEADER_LEN + 3] ^= 1;
        assert!(matches!(fresh.restore(&[(*k, *h, &bad)], false), Err(ToolError::Snapshot(_))));
        // consistent hash but truncated bytes
        let short = &b[..b.len() - 1];
        assert!(matches!(
            fresh.restore(&[(*k, GlobalMap::hash_bytes(short), short)], false),
            Err(ToolError::Snapshot(_))
        ));
        // wrong key
        assert!(matches!(fresh.restore(&[((99, 99), *h, b)], false), Err(ToolError::Snapshot(_))));
        assert!(fresh == m, "failed restores change nothing");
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

    #[test]
    fn window_matches_cell_lookup() {
        let m = random_map(5, 3);
        let mut w = LocalWindow::default();
        let center = m.world_to_cell(0.3, -0.7).unwrap();
        m.fill_window(center, 101, true, &mut w);
        assert_eq!(w.origin, (center.0 - 50, center.1 - 50));
        let t = m.params.tile_size as i64;
        for i in (0..101 * 101).step_by(7) {
            let (gr, gc) = (w.origin.0 + (i / 101) as i64, w.origin.1 + (i % 101) as i64);
            let (key, k) = m.split(gr, gc);
            match m.tile(key) {
                Some(tile) => {
                    assert_eq!(w.trav[i], tile.trav[k]);
                    assert_eq!(w.occ[i], tile.occ[k]);
                    assert_eq!(w.count[i], tile.count[k]);
                    assert_eq!(&w.feature[i * 3..i * 3 + 3], &tile.feature[k * 3..k * 3 + 3]);
                }
                None => assert!(w.trav[i] == 0.0 && w.explored[i] == 0),
            }
            let _ = t;
        }
    }
}
