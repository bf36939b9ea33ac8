//! The HAL boundary, in the embedded-hal spirit: one small trait per capability, each with
//! its own error type, implemented by every backend (live socket or bus, recording replay,
//! simulator), and the pacing that plays any of them on its own clock.
//!
//! - [`lidar`]: [`LidarSource`], a stream of stamped Velodyne datagrams.
//! - [`camera`]: [`CameraSource`], a stream of stamped camera frames.
//! - [`pace`]: a LIDAR source sent as UDP at its packets' pace ([`stream_lidar`]), a camera
//!   source delivering each frame when it is due ([`PacedCamera`]).

pub mod camera;
pub mod lidar;
pub mod pace;

pub use camera::{CameraFrameMeta, CameraSource};
pub use lidar::{LidarPacketMeta, LidarSource};
pub use pace::{
    stream_lidar, stream_lidar_with_clock, PacedCamera, StreamClock, StreamConfig, StreamError,
    StreamStats,
};
