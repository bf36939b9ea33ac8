//! The HAL boundary, in the embedded-hal spirit: one small trait per capability, each with
//! its own error type, implemented by every backend (live socket or bus, recording replay,
//! simulator).

pub mod camera;
pub mod lidar;

pub use camera::{CameraFrameMeta, CameraSource};
pub use lidar::{LidarPacketMeta, LidarSource};
