//! The simulator: the world truthcart is tested against. A synthetic building, a cart driving
//! through it, a Velodyne HDL-64E S2 that ray-casts every firing from the moving cart and emits
//! the real packets, a Ladybug3 that renders and encodes the real frames, and the ground truth
//! a run is judged against. It is a backend of the HAL's source traits like the real drivers,
//! and its own crate: no on-cart code links it (the daemon's `simulator` camera backend is
//! behind the `acquire` crate's feature of that name).
//!
//! - [`world`]: the floor plan (walls, floor, ceiling, textures, ArUco markers, the path);
//!   [`world::World::thesis_hallway`] is the default, the thesis's office hallway loop.
//! - [`world_file`]: worlds as documented TOML files, validated with errors that name the item.
//! - [`aruco`]: OpenCV's ArUco DICT_6X6_250 cell by cell, for printing markers into the world.
//! - [`raycast`]: the spatial index every LIDAR ray goes through.
//! - [`trajectory`]: the cart's run (correlation movements, counter-clockwise loops) and its
//!   pose at any time.
//! - [`lidar`]: the HDL-64E S2 simulator, a [`hal::source::LidarSource`].
//! - [`truth`]: ground-truth files (`platform.tum`, `landmarks.csv`, `survey.csv`).
//! - [`truth_offsets`]: how the simulated cart differs from its configuration (camera delay,
//!   head and sensor mounts, lenses, the LIDAR's mount).
//! - [`run`]: writing a simulated run directory (the layout is [`hal::record::RunDir`]), its
//!   settings (`sim.toml`) and its host timeline.
//! - [`rng`]: the seeded random numbers that make a run reproducible byte for byte.
//!
//! Frames ([`hal::frames`]): environment E is x West, y South, z up with the floor at
//! `floor_z_m`; platform P has its origin at the LIDAR centre, x forward, y left, z up, at
//! `sensor_height_m` above the floor; the LIDAR's raw frame L is x right, y forward, z up.
//!
//! - [`photos`]: query photos of the building from a phone at free 3D poses, the seeded
//!   query poses the localization benchmark uses, and the phone preset.
//! - [`camera`]: the Ladybug3 simulator, a [`hal::source::CameraSource`]: the same world,
//!   trajectory and host timeline, six sensors rendered and encoded as real JPEG frames.

#![warn(missing_docs)]

pub mod aruco;
pub mod camera;
pub mod lidar;
pub mod photos;
pub mod raycast;
pub mod rng;
pub mod run;
pub mod trajectory;
pub mod truth;
pub mod truth_offsets;
pub mod world;
pub mod world_file;

pub use lidar::{LidarSimConfig, LidarSimulator};

/// A fingerprint of this build's simulator sources and data (`src/`, `data/`: the world file,
/// the renderer, the LIDAR model), 16 hex digits: two builds with the same fingerprint
/// simulate the same run from the same settings, whatever their version numbers.
pub const SOURCE_HASH: &str = env!("SIM_SOURCE_HASH");
pub use raycast::{Hit, RayCaster, Surface};
pub use run::{write_run, HostTimeline, RunSummary, SimError, SimRunConfig};
pub use trajectory::{PlatformState, Trajectory, TrajectoryConfig, TrajectoryError};
pub use world::{Marker, Poster, PosterKind, Texture, TextureKind, Wall, World, WorldError};
pub use world_file::WorldFileError;
