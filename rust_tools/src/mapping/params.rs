//! Parameters of the [`GlobalMap`](crate::mapping::GlobalMap): height bands and [`MapParams`].

use crate::error::{ToolError, ToolResult};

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

/// Parameters of a [`GlobalMap`](crate::mapping::GlobalMap).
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
    /// weight `min(1, w)` (free-space evidence, see [`GlobalMap::integrate_flat_rays`](crate::mapping::GlobalMap::integrate_flat_rays)).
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
