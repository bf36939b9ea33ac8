//! The daemon's side of the iceoryx2 contract ([`contract`]): zero-copy publishing to fusion and
//! monitors over iceoryx2 0.10 shared memory.
//!
//! - [`publisher`]: one batch per drain burst of the LIDAR ring, one sample per camera frame,
//!   an event after each; never waits on a subscriber, counts failures.
//! - [`clock`]: both sensors' clock models, from the threads that fit them to
//!   `<prefix>/clock/models`.
//! - [`status`]: `<prefix>/daemon/status`, the status JSON once a second.
//! - [`cleanup`]: removing what dead nodes (kill -9) left in `/dev/shm` and `/tmp/iceoryx2`.
//! - [`shm`]: the `/dev/shm` room check against the worst case the services reserve.

pub mod cleanup;
pub mod clock;
pub mod publisher;
pub mod shm;
pub mod status;

pub use clock::SharedClockModel;
pub use publisher::{CameraPublisher, IpcPublishers, IpcStats, IpcStatus, LidarPublisher};
