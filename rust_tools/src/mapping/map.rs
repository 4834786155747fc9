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

use crate::error::ToolResult;
use crate::mapping::MapParams;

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

pub(super) type FxBuild = BuildHasherDefault<FxHasher>;

/// Key of a tile: `(tile_row, tile_col)` = `(floor(row / T), floor(col / T))`.
pub type TileKey = (i32, i32);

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
    pub(super) fn new(t: usize, d: usize) -> Self {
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

/// Largest `|row|` or `|col|` of a map cell (2^30: 53 687 km at 5 cm). Tile keys stay far inside
/// `i32` and cell arithmetic inside `i64`; a world point beyond it has no cell (it is dropped and
/// counted by [`GlobalMap::integrate`], refused elsewhere), so it can never wrap onto a near one.
pub const MAX_CELL_INDEX: i64 = 1 << 30;

/// The cell index of a coordinate already divided by the resolution, if it is a map cell.
#[inline]
pub(super) fn cell_index(v: f64) -> Option<i64> {
    let c = v.round();
    // NaN fails the comparison
    (c.abs() <= MAX_CELL_INDEX as f64).then_some(c as i64)
}

/// The unbounded world-aligned map.
#[derive(Debug, Clone)]
pub struct GlobalMap {
    pub(super) params: MapParams,
    pub(super) tiles: HashMap<TileKey, Tile, FxBuild>,
    pub(super) dirty: HashSet<TileKey, FxBuild>,
}

impl PartialEq for GlobalMap {
    fn eq(&self, other: &Self) -> bool {
        self.params == other.params && self.tiles == other.tiles
    }
}

#[inline]
pub(super) fn floor_div(a: i64, b: i64) -> i64 {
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
    pub(super) fn split(&self, row: i64, col: i64) -> (TileKey, usize) {
        let t = self.params.tile_size as i64;
        let (tr, tc) = (floor_div(row, t), floor_div(col, t));
        let idx = ((row - tr * t) * t + (col - tc * t)) as usize;
        ((tr as i32, tc as i32), idx)
    }

    pub(super) fn tile_mut(&mut self, key: TileKey) -> &mut Tile {
        let (t, d) = (self.params.tile_size, self.params.feature_dim);
        self.dirty.insert(key);
        self.tiles.entry(key).or_insert_with(|| Tile::new(t, d))
    }
}

#[cfg(test)]
pub(super) mod test_maps {
    use super::*;
    use crate::mapping::Semantics;

    /// An empty map with 16-cell tiles and `d` feature dimensions.
    pub(in crate::mapping) fn map(d: usize) -> GlobalMap {
        GlobalMap::new(MapParams { tile_size: 16, feature_dim: d, ..Default::default() }).unwrap()
    }

    /// A map of `frames` random frames of points with values and 3-D features.
    pub(in crate::mapping) fn random_map(seed: u64, frames: usize) -> GlobalMap {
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
}
