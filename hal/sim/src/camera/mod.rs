//! The simulated Ladybug3: six sensors rendering the world from the moving cart through the
//! head's camera model ([`hal::ladybug::HeadModel`]), frames on the camera's own (slightly
//! fast) clock, encoded in the real FORMAT7_7 JPEG layout.
//!
//! - [`appearance`]: textures, markers (OpenCV's real 6x6_250 bits) and decals on surfaces.
//! - [`artwork`]: the posters, doors, signs and fire equipment on the walls.
//! - [`glyphs`]: the bitmap font of their lettering.
//! - [`render`]: one sensor's image, straight into its Bayer planes.
//! - [`clock`]: frame times, cycle-time stamps, sequence ids, arrival times.
//! - [`jpeg`]: grayscale JPEG planes through libjpeg-turbo.
//! - [`simulator`]: the whole head as a [`hal::source::CameraSource`].

pub mod appearance;
pub mod artwork;
pub mod clock;
pub mod glyphs;
pub mod jpeg;
pub mod render;
pub mod simulator;

pub use clock::{CameraClock, CameraClockConfig};
pub use render::{Exposure, Scene, SensorView};
pub use simulator::{CameraSimConfig, CameraSimError, CameraSimulator, FrameTruth};
