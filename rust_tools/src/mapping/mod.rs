//! World-aligned global top-down map (paper §Global BEV map, Appendix map fusion).
//!
//! `map` holds the tiled store and its cells, `params` its parameters, `integrate` the fusion
//! of frames, `codec` the tile byte layout and snapshots, `window` the local windows read from it.

pub mod codec;
pub mod integrate;
pub mod map;
pub mod params;
pub mod window;

pub use codec::TILE_FORMAT_VERSION;
pub use integrate::{
    FloorDisk, FloorValues, IntegrateStats, PixelFrame, RaySource, Semantics, MAX_DISK_RADIUS_CELLS,
    MAX_MARK_CELLS, MAX_RANGE_SIGMA_REL, MAX_RAY_CELLS, MAX_SPREAD_SIGMAS, MIN_VALUE_WEIGHT,
};
pub use map::{FxHasher, GlobalMap, Tile, TileKey, MAX_CELL_INDEX};
pub use params::{HeightBands, MapParams};
pub use window::LocalWindow;
