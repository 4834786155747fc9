//! World-aligned global top-down map (paper §Global BEV map, Appendix map fusion).

pub mod map;

pub use map::{GlobalMap, HeightBands, IntegrateStats, LocalWindow, MapParams, Semantics, TileKey};
