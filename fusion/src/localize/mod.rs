//! Localizing a new camera against the geo-tagged database (thesis experiment 4).
//!
//! - [`absolute_pose`]: the pose stage, 2D-3D correspondences to a camera pose in E with its
//!   covariance, or the reason it is not sure;
//! - `refine`: the pose's non-linear refinement on its inliers and the information matrix.

pub mod absolute_pose;
mod refine;

pub use absolute_pose::{
    estimate_absolute_pose, AbsolutePose, Correspondence, CorrespondenceOrigin, PoseOptions,
    PoseRejection,
};
