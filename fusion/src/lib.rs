//! truthcart fusion: scans and frames in, a geo-tagged image database out.
pub mod calibrate;
pub mod camera;
pub mod clock;
pub mod database;
pub mod export;
pub mod fuse;
pub mod localize;
pub mod markers;
pub mod odometry;
pub mod selfcal;
pub mod smoother;
