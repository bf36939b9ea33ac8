//! The rows of `fusion.sqlite` as Rust values: what the fusion writes and the exporters read.
//! Units and frames are the schema's ([`super::schema`]).

use config::camera::SensorConfig;
use config::RangeMethod;
use nalgebra::{Isometry3, Matrix2, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

use crate::camera::Intrinsics;
use crate::smoother::se2::Pose2;

/// Which estimator a pose or landmark estimate came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Source {
    /// The incremental smoother, while the run was driven.
    Online,
    /// The batch pass over the whole graph after the run.
    Final,
}

impl Source {
    /// The stored spelling.
    pub const fn as_str(self) -> &'static str {
        match self {
            Source::Online => "online",
            Source::Final => "final",
        }
    }

    /// Parses the stored spelling.
    pub fn parse(s: &str) -> Option<Source> {
        match s {
            "online" => Some(Source::Online),
            "final" => Some(Source::Final),
            _ => None,
        }
    }
}

impl std::fmt::Display for Source {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The run metadata [`super::Database::create`] writes into `run_meta`.
#[derive(Debug, Clone, PartialEq)]
pub struct RunInfo {
    /// The run's name (the run directory's, by convention).
    pub run_id: String,
    /// When the run started, RFC 3339 UTC.
    pub started_utc: String,
    /// The truthcart version that fused it.
    pub software_version: String,
    /// The whole configuration the fusion ran with, TOML.
    pub config_toml: String,
    /// How marker ranges were measured.
    pub range_method: RangeMethod,
    /// Any further key/value pairs.
    pub extra: Vec<(String, String)>,
}

/// The stored spelling of a range method (the config's).
pub const fn range_method_str(m: RangeMethod) -> &'static str {
    match m {
        RangeMethod::AreaRat12 => "area_rat12",
        RangeMethod::Pnp => "pnp",
    }
}

/// Parses a stored range method.
pub fn parse_range_method(s: &str) -> Option<RangeMethod> {
    match s {
        "area_rat12" => Some(RangeMethod::AreaRat12),
        "pnp" => Some(RangeMethod::Pnp),
        _ => None,
    }
}

/// One calibration of one sensor (`intrinsics` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IntrinsicsRow {
    /// Key other tables refer to.
    pub id: i64,
    /// The sensor (0..5) it calibrates.
    pub sensor: u8,
    /// Pinhole + OpenCV plumb-bob distortion for the stored image size.
    pub intrinsics: Intrinsics,
}

/// One sensor on the cart (`sensors` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorRow {
    /// The sensor, 0..5.
    pub sensor: u8,
    /// Its calibration in `intrinsics`.
    pub intrinsics_id: i64,
    /// `T_P_S`: sensor (OpenCV optical axes) to platform.
    pub platform_from_sensor: Isometry3<f64>,
}

impl SensorRow {
    /// The row for a configured sensor: its extrinsic under `config::camera`'s convention.
    pub fn from_config(sensor: u8, intrinsics_id: i64, config: &SensorConfig) -> SensorRow {
        SensorRow {
            sensor,
            intrinsics_id,
            platform_from_sensor: platform_from_sensor(config),
        }
    }
}

/// `T_P_S` of a configured sensor as an isometry (`R_P_S` and `t_P_S` of `config::camera`).
pub fn platform_from_sensor(config: &SensorConfig) -> Isometry3<f64> {
    isometry(&config.r_p_s(), config.t_p_s())
}

/// `T_P_S` from a rotation platform-from-sensor (row-major) and the optical centre in P.
pub fn isometry(r: &[[f64; 3]; 3], t: [f64; 3]) -> Isometry3<f64> {
    let m = Matrix3::new(
        r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
    );
    // r_p_s is a product of exact rotations; from_matrix re-orthonormalises rounding only.
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix(&m));
    Isometry3::from_parts(Translation3::new(t[0], t[1], t[2]), rotation)
}

/// `T_E_P` of a planar platform pose: yaw `theta` about E's z, the platform origin (the LIDAR
/// centre) `height_m` above E's floor.
pub fn environment_from_platform(platform: &Pose2, height_m: f64) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::new(platform.x, platform.y, height_m),
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), platform.theta),
    )
}

/// One sensor image of one camera frame (`frames` table).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct FrameRow {
    /// The run's camera frame number.
    pub frame_id: u64,
    /// The sensor, 0..5.
    pub sensor: u8,
    /// Host-timeline time of the frame, ns.
    pub t_host_ns: u64,
    /// The camera's own clock, ns, if the source has one.
    pub t_camera_ns: Option<u64>,
    /// The camera's frame counter, if the source has one.
    pub sequence: Option<u32>,
    /// Index of the frame's record in `camera/frames.tcf`.
    pub store_record: u64,
}

/// The geo-tag of one sensor image (`frame_poses` table), for one [`Source`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FramePoseRow {
    /// The frame, as in `frames`.
    pub frame_id: u64,
    /// The sensor, 0..5.
    pub sensor: u8,
    /// `T_E_S`: the sensor's pose in the environment frame.
    pub environment_from_sensor: Isometry3<f64>,
    /// The planar platform pose at the frame's time it was composed from.
    pub platform: Pose2,
    /// That platform pose's covariance (Pose2 tangent coordinates), if known.
    pub covariance: Option<Matrix3<f64>>,
}

impl FramePoseRow {
    /// Geo-tags a sensor image: `T_E_S = T_E_P(platform) * T_P_S` (DESIGN.md: C = R_E_P R_P_S,
    /// V = V_P + R_E_P t_P_S), the platform `platform_height_m` above the floor.
    pub fn compose(
        frame_id: u64,
        sensor: u8,
        platform: Pose2,
        covariance: Option<Matrix3<f64>>,
        platform_from_sensor: &Isometry3<f64>,
        platform_height_m: f64,
    ) -> FramePoseRow {
        FramePoseRow {
            frame_id,
            sensor,
            environment_from_sensor: environment_from_platform(&platform, platform_height_m)
                * platform_from_sensor,
            platform,
            covariance,
        }
    }
}

/// A frame's row together with its geo-tag (a join of `frames` and `frame_poses`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TaggedFrame {
    /// The sensor image (`frames`).
    pub frame: FrameRow,
    /// Its geo-tag from the requested [`Source`] (`frame_poses`).
    pub pose: FramePoseRow,
}

/// One pose of the smoother's platform trajectory (`platform_poses` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformPoseRow {
    /// Host-timeline time of the pose (its scan or keyframe), ns.
    pub t_host_ns: u64,
    /// The planar pose in E.
    pub pose: Pose2,
    /// Its marginal covariance, if known.
    pub covariance: Option<Matrix3<f64>>,
}

/// One ArUco marker of the run (`landmarks` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkRow {
    /// The marker's dictionary ID.
    pub id: u32,
    /// Surveyed centre in E (x, y), metres, if surveyed.
    pub surveyed: Option<[f64; 2]>,
    /// Height of the centre in E, metres, if known.
    pub height_m: Option<f64>,
    /// Whether the survey file listed it.
    pub in_survey: bool,
}

/// The smoother's estimate of one marker (`landmark_estimates` table), for one [`Source`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkEstimateRow {
    /// The marker's dictionary ID.
    pub id: u32,
    /// Estimated centre in E (x, y), metres.
    pub position: [f64; 2],
    /// Its 2x2 marginal covariance, m², if known.
    pub covariance: Option<Matrix2<f64>>,
}

/// One marker keyframe measurement (`keyframes` table).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KeyframeRow {
    /// The marker's dictionary ID.
    pub marker_id: u32,
    /// Which pass past the marker, from 0.
    pub pass: u32,
    /// The frame it was measured in.
    pub frame_id: u64,
    /// The sensor that saw it.
    pub sensor: u8,
    /// Host-timeline time of that frame, ns.
    pub t_host_ns: u64,
    /// Bearing in the platform frame, radians counter-clockwise from x.
    pub bearing_rad: f64,
    /// The range the factor used, metres.
    pub range_m: f64,
    /// How `range_m` was measured.
    pub range_method: RangeMethod,
    /// The marker's pixel area, px².
    pub area_px: f64,
    /// The PnP range, metres, if PnP succeeded.
    pub pnp_range_m: Option<f64>,
    /// The marker centre, pixels.
    pub centre_px: [f64; 2],
    /// The four corners in OpenCV's order, pixels.
    pub corners_px: [[f64; 2]; 4],
}

/// What kind of stretch a [`GapRow`] marks.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GapKind {
    /// No camera frames arrived.
    Camera,
    /// No LIDAR scans arrived.
    Lidar,
    /// A sensor clock jumped.
    ClockJump,
}

impl GapKind {
    /// The stored spelling.
    pub const fn as_str(self) -> &'static str {
        match self {
            GapKind::Camera => "camera",
            GapKind::Lidar => "lidar",
            GapKind::ClockJump => "clock_jump",
        }
    }

    /// Parses the stored spelling.
    pub fn parse(s: &str) -> Option<GapKind> {
        match s {
            "camera" => Some(GapKind::Camera),
            "lidar" => Some(GapKind::Lidar),
            "clock_jump" => Some(GapKind::ClockJump),
            _ => None,
        }
    }
}

/// A stretch of the run that lacks data (`gaps` table).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct GapRow {
    /// Which data is missing (or that a clock jumped).
    pub kind: GapKind,
    /// Host-timeline start, ns.
    pub t_start_ns: u64,
    /// Host-timeline end, ns (= start for a clock jump).
    pub t_end_ns: u64,
    /// What happened, for people.
    pub detail: String,
}

/// Everything the end-of-run batch pass re-tags, written by
/// [`super::Database::write_final`] in one transaction.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FinalEstimate {
    /// The batch geo-tag of every sensor image (the `final` rows of `frame_poses`).
    pub frame_poses: Vec<FramePoseRow>,
    /// The batch platform trajectory in E (the `final` rows of `platform_poses`).
    pub platform_poses: Vec<PlatformPoseRow>,
    /// The batch estimate of every marker in E (the `final` rows of `landmark_estimates`).
    pub landmarks: Vec<LandmarkEstimateRow>,
}
