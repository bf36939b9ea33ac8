//! The simulated sensor backend: a synthetic building, a cart driving through it, and a
//! Velodyne HDL-64E S2 that ray-casts every firing from the moving cart and emits the real
//! packets, plus the ground truth a run is judged against.
//!
//! - [`world`]: the floor plan (walls, floor, ceiling, textures, ArUco markers, the path);
//!   [`world::World::thesis_hallway`] is the default, the thesis's office hallway loop.
//! - [`world_file`]: worlds as documented TOML files, validated with errors that name the item.
//! - [`aruco`]: OpenCV's ArUco DICT_6X6_250 cell by cell, for printing markers into the world.
//! - [`raycast`]: the spatial index every LIDAR ray goes through.
//! - [`trajectory`]: the cart's run (correlation movements, counter-clockwise loops) and its
//!   pose at any time.
//! - [`lidar`]: the HDL-64E S2 simulator, a [`crate::source::LidarSource`].
//! - [`truth`]: ground-truth files (`platform.tum`, `landmarks.csv`, `survey.csv`).
//! - [`run_dir`]: the on-disk layout of a recorded run, and writing a simulated one.
//! - [`stream`]: any LIDAR source sent as real UDP datagrams at the sensor's pace, and camera
//!   sources paced on the same clock.
//! - [`rng`]: the seeded random numbers that make a run reproducible byte for byte.
//!
//! Frames (DESIGN.md): environment E is x West, y South, z up with the floor at
//! `floor_z_m`; platform P has its origin at the LIDAR centre, x forward, y left, z up, at
//! `sensor_height_m` above the floor; the LIDAR's raw frame L is x right, y forward, z up,
//! `R_P_L = [[0,1,0],[-1,0,0],[0,0,1]]`.
//!
//! - [`camera`]: the Ladybug3 simulator, a [`crate::source::CameraSource`]: the same world,
//!   trajectory and host timeline, six sensors rendered and encoded as real JPEG frames.

#![warn(missing_docs)]

pub mod aruco;
pub mod camera;
pub mod lidar;
pub mod raycast;
pub mod rng;
pub mod run_dir;
pub mod stream;
pub mod trajectory;
pub mod truth;
pub mod world;
pub mod world_file;

pub use lidar::{LidarSimConfig, LidarSimulator};
pub use raycast::{Hit, RayCaster, Surface};
pub use run_dir::{write_run, HostTimeline, RunDir, RunSummary, SimError, SimRunConfig};
pub use stream::{
    stream_lidar, stream_lidar_with_clock, PacedCamera, StreamClock, StreamConfig, StreamError,
    StreamStats,
};
pub use trajectory::{PlatformState, Pose2, Trajectory, TrajectoryConfig, TrajectoryError};
pub use world::{Marker, Poster, Texture, TextureKind, Wall, World, WorldError};
pub use world_file::WorldFileError;
