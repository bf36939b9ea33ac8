//! The HAL boundary, in the embedded-hal spirit: one small trait per capability, each with
//! its own error type, implemented by every backend (live socket or bus, recording replay,
//! simulator).

pub mod lidar;

pub use lidar::{LidarPacketMeta, LidarSource};
