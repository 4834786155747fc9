//! Similarity transforms, cameras, ground planes and registration (paper Appendix A and C).

pub mod camera;
pub mod correspondence;
pub mod descriptor;
pub mod ground;
pub mod ransac;
pub mod sim3;
pub mod trajectory;
pub mod umeyama;

pub use camera::{reproject, PinholeCamera, Reprojection};
pub use correspondence::filter_correspondences;
pub use ground::{fit_ground_plane, initial_scale, scale_from_ground, GroundParams, GroundPlane};
pub use ransac::{ransac_sim3, RansacParams, Registration};
pub use sim3::{camera_to_world, relative_camera_pose, Sim3};
pub use trajectory::{align_trajectory, ate_rmse, rte_rmse};
pub use umeyama::umeyama_sim3;
