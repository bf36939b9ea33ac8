//! The fusion process (`truthcart fuse`): LIDAR datagrams and camera frames from the
//! acquisition daemon (over iceoryx2) or from a recorded run directory, LIDAR odometry, ArUco
//! marker keyframes and the incremental smoother, every camera frame geo-tagged, all written
//! to the run's database.
//!
//! - `lidar`: datagrams -> scans -> odometry, and the LIDAR clock (the fusion timeline).
//! - `camera`: frames -> marker detections -> measurements -> keyframes.
//! - `graph`: the factor graph as it grows, and pose interpolation.
//! - `geotag`: platform pose -> the six sensors' poses.
//! - `survey`: the landmark survey file.
//! - `run`: one run, tying the above together in arrival order.

pub mod camera;
pub mod camera_clock;
pub mod geotag;
pub mod graph;
pub mod lidar;
pub mod live;
pub mod offline;
pub mod run;
pub mod setup;
pub mod store;
pub mod survey;

pub use run::{
    FrameRecord, FuseError, FuseSetup, FusionRun, GapKind, GapRecord, KeyframeRecord, PoseRecord,
    Tag,
};
