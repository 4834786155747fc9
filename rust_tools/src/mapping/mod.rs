//! World-aligned global top-down map (paper §Global BEV map, Appendix map fusion).

pub mod map;

pub use map::{
    FloorDisk, FloorValues, GlobalMap, HeightBands, IntegrateStats, LocalWindow, MapParams, PixelFrame,
    RaySource, Semantics, TileKey, MAX_CELL_INDEX, MAX_MARK_CELLS, MAX_RANGE_SIGMA_REL, MAX_RAY_CELLS,
    MIN_VALUE_WEIGHT,
};
