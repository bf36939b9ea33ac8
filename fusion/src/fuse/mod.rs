//! The fusion process (`truthcart fuse`): LIDAR datagrams and camera frames from the
//! acquisition daemon (over iceoryx2) or from a recorded run directory, LIDAR odometry, ArUco
//! marker keyframes and the incremental smoother, every camera frame geo-tagged, all written
//! to the run's database.
//!
//! One job per module:
//!
//! - `lidar`: datagrams -> scans -> odometry, and the LIDAR clock (the fusion timeline).
//! - `camera`: frames -> marker detections -> measurements -> keyframes.
//! - `camera_clock`: when a frame was really exposed, from its cycle-time stamp.
//! - `host_clock_steps`: host clock steps told from delivery delays by the LIDAR's clock,
//!   and taken out of every host stamp.
//! - `gaps`: every gap in the data, recorded once; the camera's lost frames.
//! - `graph`: the factor graph as it grows, and pose interpolation.
//! - `geotag`: platform pose -> the six sensors' poses.
//! - `survey`: the landmark survey file.
//! - `records`: what a run records (frames and their tags, poses, keyframes, gaps).
//! - `run`: one run, tying the above together in arrival order.
//! - `setup`: a run's setup from the cart configuration.
//! - `store`: the records into the run's database, as the run goes and at its end.
//! - `offline`: a recorded run directory fed in host-time order (`truthcart fuse --run`).
//! - `live`: the run fed from the daemon's services as it happens.

pub mod camera;
pub mod camera_clock;
pub mod gaps;
pub mod geotag;
pub mod graph;
pub mod host_clock_steps;
pub mod lidar;
pub mod live;
pub mod offline;
pub mod records;
pub mod run;
pub mod setup;
pub mod store;
pub mod survey;

pub use records::{FrameRecord, GapKind, GapRecord, KeyframeRecord, PoseRecord, Tag};
pub use run::{FuseError, FuseSetup, FusionRun};
pub use store::FLUSH_INTERVAL;
