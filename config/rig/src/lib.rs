//! The cart as configured, in the HAL's terms: the one place where `config`'s plain values
//! become the HAL's sensor models. The acquisition daemon (its simulated camera), fusion
//! (geo-tagging, decoding, marker measurement) and the simulator (rendering a run) all build
//! what they image through and decode with here, so the same configuration always means the
//! same head, the same mosaic and the same LIDAR.
//!
//! - [`camera`]: the Ladybug3 head ([`hal::ladybug::HeadModel`]): lenses, extrinsics, buffer
//!   order, Bayer layout; the video mode; rescaling the configured intrinsics to another
//!   image size; the lens of a camera description file (a camera to localize or simulate).
//! - [`lidar`]: the Velodyne model and which calibration a run decodes with.

pub mod camera;
pub mod lidar;

pub use camera::{
    bayer_pattern, description_intrinsics, head_model, intrinsics_description, intrinsics_of,
    scale_camera, video_mode,
};
pub use lidar::{
    calibration, configured_calibration, velodyne_model, CalibrationChoice, CalibrationError,
};
