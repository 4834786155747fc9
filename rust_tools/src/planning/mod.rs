//! Safe reachable region, semantic SLIC waypoints and Fast Marching planning (paper §Waypoint
//! Selection and Local Planning, Appendix map_planning_details).

pub mod fmm;

pub use fmm::{fmm_distance, FmmOptions, FmmWorkspace};
