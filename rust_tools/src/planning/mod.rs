//! Safe reachable region, semantic SLIC waypoints and Fast Marching planning (paper §Waypoint
//! Selection and Local Planning, Appendix map_planning_details).

pub mod edt;
pub mod fmm;
pub mod local;
pub mod region;
pub mod slic;
pub mod step;

pub use fmm::{fmm_distance, FmmOptions, FmmWorkspace};
pub use local::{discrete_action, select_waypoint, short_term_goal, Action, SelectParams};
pub use region::{frontiers, safe_region, SafeRegion};
pub use slic::{semantic_slic, SlicParams, SlicResult};
pub use step::{plan_step, PlanOutcome, PlanParams};
