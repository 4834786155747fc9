//! World-aligned global top-down map (paper §Global BEV map, Appendix map fusion).

pub mod map;

pub use map::{
    FloorDisk, FloorValues, GlobalMap, HeightBands, IntegrateStats, LocalWindow, MapParams, PixelFrame,
    Semantics, TileKey, MIN_VALUE_WEIGHT,
};
