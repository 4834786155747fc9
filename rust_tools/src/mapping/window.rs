//! Fixed-size world-aligned windows of the [`GlobalMap`] ([`LocalWindow`]) and feature blocks.

use crate::mapping::map::{floor_div, Tile};
use crate::mapping::GlobalMap;

impl GlobalMap {
    /// Copies a `size x size` window whose cell `(o, o)`, `o = size / 2`, is global cell
    /// `center` into `out` (eq. gtm_project_app with the window snapped to the global grid:
    /// window `(i, j)` is global `(center.0 + i - o, center.1 + j - o)`). Cells of unallocated
    /// tiles are unknown: zero evidence everywhere.
    pub fn fill_window(&self, center: (i64, i64), size: usize, with_features: bool, out: &mut LocalWindow) {
        let d = if with_features { self.params.feature_dim } else { 0 };
        out.reset(size, d);
        out.origin = (center.0 - (size / 2) as i64, center.1 - (size / 2) as i64);
        out.occ_threshold = self.params.occ_threshold_logodds;
        let LocalWindow { origin, trav, occ, explored, count, value, value_conf, feature, .. } = out;
        self.for_each_tile_run(*origin, size, size, |tile, src, dst, len| {
            trav[dst..dst + len].copy_from_slice(&tile.trav[src..src + len]);
            occ[dst..dst + len].copy_from_slice(&tile.occ[src..src + len]);
            explored[dst..dst + len].copy_from_slice(&tile.explored[src..src + len]);
            count[dst..dst + len].copy_from_slice(&tile.count[src..src + len]);
            value[dst..dst + len].copy_from_slice(&tile.value[src..src + len]);
            value_conf[dst..dst + len].copy_from_slice(&tile.value_conf[src..src + len]);
            if d > 0 {
                feature[dst * d..(dst + len) * d].copy_from_slice(&tile.feature[src * d..(src + len) * d]);
            }
        });
    }

    /// Copies the features of the `h x w` block of global cells starting at `origin` into
    /// `out` (row-major `h * w * D`, zero where no tile exists).
    pub fn fill_features(&self, origin: (i64, i64), h: usize, w: usize, out: &mut Vec<f32>) {
        let d = self.params.feature_dim;
        out.clear();
        out.resize(h * w * d, 0.0);
        if d == 0 || h == 0 || w == 0 {
            return;
        }
        self.for_each_tile_run(origin, h, w, |tile, src, dst, len| {
            out[dst * d..(dst + len) * d].copy_from_slice(&tile.feature[src * d..(src + len) * d]);
        });
    }

    /// Calls `f(tile, src, dst, len)` for each row run where an existing tile overlaps the
    /// `h x w` block of global cells starting at `origin`: `len` cells from the tile's index
    /// `src` belong at the block's row-major index `dst` (width `w`).
    fn for_each_tile_run(
        &self,
        origin: (i64, i64),
        h: usize,
        w: usize,
        mut f: impl FnMut(&Tile, usize, usize, usize),
    ) {
        let t = self.params.tile_size as i64;
        let (r0, c0) = origin;
        let (r1, c1) = (r0 + h as i64, c0 + w as i64);
        for tr in floor_div(r0, t)..=floor_div(r1 - 1, t) {
            for tc in floor_div(c0, t)..=floor_div(c1 - 1, t) {
                let Some(tile) = self.tiles.get(&(tr as i32, tc as i32)) else { continue };
                // overlap of this tile with the block, in global cells
                let (gr0, gr1) = ((tr * t).max(r0), (tr * t + t).min(r1));
                let (gc0, gc1) = ((tc * t).max(c0), (tc * t + t).min(c1));
                let len = (gc1 - gc0) as usize;
                for gr in gr0..gr1 {
                    let src = ((gr - tr * t) * t + (gc0 - tc * t)) as usize;
                    let dst = (gr - r0) as usize * w + (gc0 - c0) as usize;
                    f(tile, src, dst, len);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mapping::map::test_maps::random_map;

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
