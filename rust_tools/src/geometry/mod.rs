//! Similarity transforms, cameras, ground planes and registration (paper Appendix A and C).

pub mod descriptor;
pub mod sim3;
pub mod umeyama;

pub use sim3::Sim3;
pub use umeyama::umeyama_sim3;
