//! What a fusion run records, in the order it happened: camera frames with their tags,
//! smoother poses, keyframes and gaps in the data.
//!
//! These are the run's output, kept apart from the run that makes them because more than the
//! run reads them: the database writer (`store`) persists them every
//! [`FLUSH_INTERVAL`](super::FLUSH_INTERVAL), the binary reports on them, and tests compare
//! them. [`NewRecords`] is the slice of each handed out since the last look.

use nalgebra::Matrix3;

use crate::markers::MarkerMeasurement;
use crate::smoother::se2::Pose2;

use super::graph::KeyframeOutcome;

/// A platform pose with its covariance (x, y, theta).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tag {
    /// The platform pose (interpolated between the smoother's poses around the time).
    pub platform: Pose2,
    /// Its covariance (the nearer smoother pose's).
    pub covariance: Matrix3<f64>,
}

/// A camera frame as the run knows it.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// The fusion process's frame number, from 0.
    pub frame_id: u64,
    /// Host arrival stamp, ns.
    pub t_host_ns: u64,
    /// The camera's sequence id.
    pub sequence: Option<u32>,
    /// The camera's cycle-time stamp, ns within its 128 s cycle.
    pub cycle_time_ns: Option<u64>,
    /// Bytes of the frame.
    pub len: usize,
    /// The cycle-time stamp unwrapped, seconds (for the camera clock model).
    pub cycle_s: Option<f64>,
    /// Exposure on the LIDAR timeline, microseconds (once the LIDAR clock is known).
    pub t_us: Option<f64>,
    /// The tag when the frame was first tagged.
    pub online: Option<Tag>,
    /// The tag after the end-of-run batch pass.
    pub final_tag: Option<Tag>,
}

/// A keyframe as it went into the graph.
#[derive(Debug, Clone, Copy)]
pub struct KeyframeRecord {
    /// Marker id.
    pub marker: u32,
    /// Pass number of this marker (0 = its first keyframe, counted over sensors).
    pub pass: u32,
    /// Sensor of the camera head that saw it.
    pub sensor: usize,
    /// The frame the measurement comes from.
    pub frame_id: u64,
    /// That frame's exposure on the LIDAR timeline, microseconds.
    pub t_us: f64,
    /// Frames in the run of sightings it was chosen from.
    pub run_frames: u32,
    /// Bearing and range to the marker.
    pub measurement: MarkerMeasurement,
    /// `None` while it waits for the scan after its time.
    pub outcome: Option<KeyframeOutcome>,
}

/// A smoother pose (one per registered scan).
#[derive(Debug, Clone, Copy)]
pub struct PoseRecord {
    /// The pose's id in the graph (from 0, in time order).
    pub id: u64,
    /// The scan's time on the LIDAR timeline, microseconds.
    pub t_us: f64,
    /// The pose's time on the host timeline, ns (through the LIDAR clock fit).
    pub t_host_ns: u64,
    /// The estimate when the pose was added.
    pub online: Pose2,
    /// The scan was degenerate (a direction held at the motion prior).
    pub degenerate: bool,
}

/// What kind of gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GapKind {
    /// Camera frames lost (sequence jump or frames the source dropped).
    Camera,
    /// No LIDAR data for longer than a few packets.
    Lidar,
    /// A sensor or host clock went backwards or jumped.
    Clock,
}

impl GapKind {
    /// The kind's name in logs: `camera`, `lidar` or `clock`.
    pub fn as_str(&self) -> &'static str {
        match self {
            GapKind::Camera => "camera",
            GapKind::Lidar => "lidar",
            GapKind::Clock => "clock",
        }
    }
}

/// A gap in the data.
#[derive(Debug, Clone)]
pub struct GapRecord {
    /// What went missing or wrong.
    pub kind: GapKind,
    /// Host stamp of the last input before the gap, ns.
    pub t_start_host_ns: u64,
    /// Host stamp of the first input after it, ns.
    pub t_end_host_ns: u64,
    /// What happened, in words (also logged).
    pub detail: String,
}

/// New records since the last [`FusionRun::take_new`](super::FusionRun::take_new).
#[derive(Debug, Default)]
pub struct NewRecords<'a> {
    /// Frames that have their online tag.
    pub frames: &'a [FrameRecord],
    /// Poses added.
    pub poses: &'a [PoseRecord],
    /// Keyframes whose outcome is settled.
    pub keyframes: &'a [KeyframeRecord],
    /// Gaps recorded.
    pub gaps: &'a [GapRecord],
}

/// How many of each record [`FusionRun::take_new`](super::FusionRun::take_new) has handed
/// out: the start of the next [`NewRecords`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(super) struct Taken {
    /// Frames handed out.
    pub(super) frames: usize,
    /// Poses handed out.
    pub(super) poses: usize,
    /// Keyframes handed out.
    pub(super) keyframes: usize,
    /// Gaps handed out.
    pub(super) gaps: usize,
}
