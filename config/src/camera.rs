//! `[camera]`: the Ladybug3, its six sensors' intrinsics, and each sensor's pose on the cart.
//!
//! # Extrinsic convention (shared by the simulator and the fusion)
//!
//! Frames: platform P has x forward, y left, z up; camera sensor S has x right, y down, z out of
//! the lens (OpenCV). Each sensor stores `t_P_S` (`x_m`, `y_m`, `z_m`: the optical centre in P,
//! metres) and `roll_deg`, `pitch_deg`, `yaw_deg`, and
//!
//! ```text
//! R_P_S = Rz(yaw) * Ry(pitch) * Rx(roll) * R_P_N,      v_P = R_P_S * v_S + t_P_S
//!
//!         [ 0  0  1 ]   the "neutral" camera N (all angles 0) looks along platform +x,
//! R_P_N = [-1  0  0 ]   its image right is platform -y (the cart's right side)
//!         [ 0 -1  0 ]   and its image down is platform -z.
//! ```
//!
//! `Rx`, `Ry`, `Rz` are right-handed rotations about the *platform* axes (x forward, y left,
//! z up), applied roll first, then pitch, then yaw: ROS REP-103 roll/pitch/yaw of a forward
//! looking body, followed by the fixed body-to-optical rotation. Hence:
//! - **yaw** is the heading of the optical axis, positive = counter-clockwise seen from above:
//!   yaw 0 looks forward (+x), +90 looks left (+y), -90 looks right (-y). DESIGN.md's sensor
//!   offsets are these yaws: s1 at -86.0279 deg looks at the cart's right side.
//! - **pitch** positive tilts the optical axis *down* (right hand about +y, which points left);
//!   the up-looking s5 has pitch -90.
//! - **roll** turns the camera about its optical axis, positive = clockwise as seen from behind
//!   the camera (the image's right edge goes down).
//!
//! Matrices are row-major, `r[row][col]`: `v_P[i] = sum_j r[i][j] * v_S[j]`; column j of `R_P_S`
//! is sensor axis j expressed in the platform frame (column 2 = the viewing direction).

use std::fmt;
use std::path::PathBuf;

use serde::{Deserialize, Deserializer, Serialize, Serializer};

use crate::checks::{quoted, Checks};

/// Where camera frames come from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraBackend {
    /// A Ladybug3 on the IEEE-1394 bus, through libdc1394.
    #[default]
    Dc1394,
    /// The synthetic world of the hal simulator.
    Simulator,
    /// Frames recorded earlier (`replay_path`: a truthcart frame store or a vendor .pgr stream).
    Replay,
}

/// Where a replayed camera's pacing starts.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReplayAnchor {
    /// When the daemon opens the camera.
    #[default]
    Start,
    /// When the first LIDAR datagram arrives (the replayed run's first LIDAR packet).
    Lidar,
}

/// Ladybug3 Format7 video mode (LADYBUG3.md).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum VideoMode {
    /// JPEG, 6 sensors x 4 Bayer planes of 808x616 (full 1616x1232 images), up to 15 fps.
    #[default]
    #[serde(rename = "format7_7")]
    Format7_7,
    /// JPEG, half height (24 planes of 808x308, images 1616x616), up to 30 fps.
    #[serde(rename = "format7_3")]
    Format7_3,
    /// Raw 8-bit Bayer, six 1616x1232 images stacked, up to 6.5 fps.
    #[serde(rename = "format7_0")]
    Format7_0,
    /// Raw 8-bit Bayer, half height (six 1616x616 images), up to 13 fps.
    #[serde(rename = "format7_2")]
    Format7_2,
}

impl VideoMode {
    /// The highest frame rate the mode sustains, Hz.
    pub fn max_frame_rate_hz(self) -> f64 {
        match self {
            VideoMode::Format7_7 => 15.0,
            VideoMode::Format7_3 => 30.0,
            VideoMode::Format7_0 => 6.5,
            VideoMode::Format7_2 => 13.0,
        }
    }

    /// True for the JPEG-compressed modes (where `jpeg_quality` applies).
    pub fn is_jpeg(self) -> bool {
        matches!(self, VideoMode::Format7_7 | VideoMode::Format7_3)
    }

    /// True for the half-height modes: images are 1616x616, so the full-resolution intrinsics
    /// scale by 0.5 vertically (`fy`, `cy`).
    pub fn is_half_height(self) -> bool {
        matches!(self, VideoMode::Format7_3 | VideoMode::Format7_2)
    }

    /// The config spelling (`"format7_7"`).
    pub fn as_str(self) -> &'static str {
        match self {
            VideoMode::Format7_7 => "format7_7",
            VideoMode::Format7_3 => "format7_3",
            VideoMode::Format7_0 => "format7_0",
            VideoMode::Format7_2 => "format7_2",
        }
    }
}

/// Colour filter layout of the sensors' Bayer mosaic, top-left 2x2 cell read row by row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum BayerOrder {
    /// R G / G B (the ROS driver's reading of the Ladybug3).
    #[default]
    Rggb,
    /// G R / B G.
    Grbg,
    /// G B / R G.
    Gbrg,
    /// B G / G R.
    Bggr,
}

/// One of the six Ladybug3 sensors: s0..s4 around the horizon, s5 looking up.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum SensorId {
    /// Horizon sensor 0.
    S0,
    /// Horizon sensor 1 (by default the one facing the markers, on the cart's right).
    S1,
    /// Horizon sensor 2.
    S2,
    /// Horizon sensor 3.
    S3,
    /// Horizon sensor 4.
    S4,
    /// The up-looking sensor.
    S5,
}

impl SensorId {
    /// All six, in order.
    pub const ALL: [SensorId; 6] = [
        SensorId::S0,
        SensorId::S1,
        SensorId::S2,
        SensorId::S3,
        SensorId::S4,
        SensorId::S5,
    ];

    /// 0..=5.
    pub fn index(self) -> usize {
        self as usize
    }

    /// The sensor with index `i` (0..=5).
    pub fn from_index(i: usize) -> Option<SensorId> {
        SensorId::ALL.get(i).copied()
    }

    /// The config spelling (`"s1"`).
    pub fn as_str(self) -> &'static str {
        ["s0", "s1", "s2", "s3", "s4", "s5"][self.index()]
    }
}

impl fmt::Display for SensorId {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// The camera's 64-bit IEEE-1394 GUID. Written in the config as a hex string
/// (`"0x00b09d0100a1b2c3"`, the `0x` optional) or, when it fits, a TOML integer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct CameraGuid(pub u64);

impl fmt::Display for CameraGuid {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "0x{:016x}", self.0)
    }
}

impl std::str::FromStr for CameraGuid {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let t = s.trim();
        let hex = t
            .strip_prefix("0x")
            .or_else(|| t.strip_prefix("0X"))
            .unwrap_or(t);
        if hex.is_empty() || hex.len() > 16 || !hex.chars().all(|c| c.is_ascii_hexdigit()) {
            return Err(format!(
                "`{s}` is not a GUID (1 to 16 hex digits, optional 0x prefix)"
            ));
        }
        u64::from_str_radix(hex, 16)
            .map(CameraGuid)
            .map_err(|e| format!("`{s}` is not a GUID: {e}"))
    }
}

impl Serialize for CameraGuid {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

impl<'de> Deserialize<'de> for CameraGuid {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct GuidVisitor;
        impl serde::de::Visitor<'_> for GuidVisitor {
            type Value = CameraGuid;
            fn expecting(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
                f.write_str("a GUID as a hex string (\"0x00b09d0100a1b2c3\") or an integer")
            }
            fn visit_i64<E: serde::de::Error>(self, v: i64) -> Result<CameraGuid, E> {
                u64::try_from(v)
                    .map(CameraGuid)
                    .map_err(|_| E::custom(format!("GUID {v} is negative")))
            }
            fn visit_u64<E: serde::de::Error>(self, v: u64) -> Result<CameraGuid, E> {
                Ok(CameraGuid(v))
            }
            fn visit_str<E: serde::de::Error>(self, v: &str) -> Result<CameraGuid, E> {
                v.parse().map_err(E::custom)
            }
        }
        d.deserialize_any(GuidVisitor)
    }
}

/// Declares `SensorConfig` and its all-optional twin `SensorPatch` from one field list, so a
/// `[camera.sensors.s1]` table overrides only the keys it names and the rest keep *that
/// sensor's* defaults (the yaw of s1 is not the yaw of s0).
macro_rules! sensor_config {
    ($( $(#[$meta:meta])* $field:ident : $ty:ty, )*) => {
        /// One Ladybug3 sensor: pinhole intrinsics with OpenCV (plumb bob) distortion for the full
        /// 1616x1232 image, and its pose on the cart (platform from sensor, see the module docs
        /// for the exact convention).
        #[derive(Debug, Clone, PartialEq, Serialize)]
        pub struct SensorConfig {
            $( $(#[$meta])* pub $field: $ty, )*
        }

        #[derive(Debug, Default, Deserialize)]
        #[serde(deny_unknown_fields)]
        struct SensorPatch {
            $( $field: Option<$ty>, )*
        }

        impl SensorPatch {
            fn apply(self, mut base: SensorConfig) -> SensorConfig {
                $( if let Some(v) = self.$field { base.$field = v; } )*
                base
            }
        }
    };
}

sensor_config! {
    /// Image width, pixels.
    width: u32,
    /// Image height, pixels.
    height: u32,
    /// Focal length along x, pixels.
    fx: f64,
    /// Focal length along y, pixels.
    fy: f64,
    /// Principal point x, pixels (0 = left edge of the first pixel's centre, OpenCV).
    cx: f64,
    /// Principal point y, pixels.
    cy: f64,
    /// Radial distortion k1.
    k1: f64,
    /// Radial distortion k2.
    k2: f64,
    /// Tangential distortion p1.
    p1: f64,
    /// Tangential distortion p2.
    p2: f64,
    /// Radial distortion k3.
    k3: f64,
    /// Optical centre in the platform frame, x (forward), metres.
    x_m: f64,
    /// Optical centre in the platform frame, y (left), metres.
    y_m: f64,
    /// Optical centre in the platform frame, z (up), metres.
    z_m: f64,
    /// Rotation about the optical axis, degrees (positive = clockwise seen from behind).
    roll_deg: f64,
    /// Tilt of the optical axis, degrees (positive = down; -90 = looking straight up).
    pitch_deg: f64,
    /// Heading of the optical axis, degrees (0 = forward, positive = counter-clockwise seen
    /// from above, -90 = the cart's right side).
    yaw_deg: f64,
}

/// The fixed rotation from the neutral optical frame N to the platform: column j is optical
/// axis j in P (x right = -y_P, y down = -z_P, z forward = +x_P).
const R_P_N: [[f64; 3]; 3] = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];

/// Default poses (yaw deg, pitch deg, t_P_S m) of s0..s5. The yaws are DESIGN.md's measured
/// offsets; the translations put each optical centre 40 mm out from the head centre along its
/// axis (s5: 50 mm up), with the head at the platform origin: placeholders until measured.
const DEFAULT_POSES: [(f64, f64, [f64; 3]); 6] = [
    (-16.93, 0.0, [0.038, -0.012, 0.0]),
    (-86.0279, 0.0, [0.003, -0.040, 0.0]),
    (-162.978, 0.0, [-0.038, -0.012, 0.0]),
    (121.8812, 0.0, [-0.021, 0.034, 0.0]),
    (56.4392, 0.0, [0.022, 0.033, 0.0]),
    (0.0, -90.0, [0.0, 0.0, 0.05]),
];

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

impl SensorConfig {
    /// The default for sensor `id`: placeholder intrinsics (fx = fy = 800 px, principal point
    /// at the image centre, no distortion: calibrate the real head) and the pose from
    /// DESIGN.md's yaw offsets.
    pub fn default_for(id: SensorId) -> SensorConfig {
        let (yaw_deg, pitch_deg, t) = DEFAULT_POSES[id.index()];
        SensorConfig {
            width: 1616,
            height: 1232,
            fx: 800.0,
            fy: 800.0,
            cx: 807.5,
            cy: 615.5,
            k1: 0.0,
            k2: 0.0,
            p1: 0.0,
            p2: 0.0,
            k3: 0.0,
            x_m: t[0],
            y_m: t[1],
            z_m: t[2],
            roll_deg: 0.0,
            pitch_deg,
            yaw_deg,
        }
    }

    /// `R_P_S`, the rotation taking sensor-frame vectors into the platform frame, row-major
    /// (see the module docs for the convention).
    pub fn r_p_s(&self) -> [[f64; 3]; 3] {
        let (sr, cr) = self.roll_deg.to_radians().sin_cos();
        let (sp, cp) = self.pitch_deg.to_radians().sin_cos();
        let (sy, cy) = self.yaw_deg.to_radians().sin_cos();
        let rz = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
        let ry = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
        let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
        mat_mul(&mat_mul(&mat_mul(&rz, &ry), &rx), &R_P_N)
    }

    /// `t_P_S`, the sensor's optical centre in the platform frame, metres.
    pub fn t_p_s(&self) -> [f64; 3] {
        [self.x_m, self.y_m, self.z_m]
    }

    /// Sets the pose from `R_P_S` (row-major) and `t_P_S`: the inverse of [`Self::r_p_s`]
    /// and [`Self::t_p_s`] (roll, pitch, yaw from `R_P_S R_P_N^T = Rz Ry Rx`).
    pub fn set_pose(&mut self, r_p_s: &[[f64; 3]; 3], t_p_s: [f64; 3]) {
        // R_P_N is a permutation with signs: its transpose is its inverse.
        let mut m = [[0.0; 3]; 3];
        for (i, row) in m.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| r_p_s[i][k] * R_P_N[j][k]).sum();
            }
        }
        self.yaw_deg = m[1][0].atan2(m[0][0]).to_degrees();
        self.pitch_deg = (-m[2][0]).clamp(-1.0, 1.0).asin().to_degrees();
        self.roll_deg = m[2][1].atan2(m[2][2]).to_degrees();
        [self.x_m, self.y_m, self.z_m] = t_p_s;
    }

    /// The viewing direction (sensor +z) in the platform frame: column 2 of `R_P_S`.
    pub fn optical_axis_p(&self) -> [f64; 3] {
        let r = self.r_p_s();
        [r[0][2], r[1][2], r[2][2]]
    }

    /// The camera matrix K, row-major: `[[fx, 0, cx], [0, fy, cy], [0, 0, 1]]`.
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// Distortion coefficients in OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn distortion(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    fn check(&self, c: &mut Checks, id: SensorId) {
        let k = |field: &str| format!("camera.sensors.{id}.{field}");
        c.range(&k("width"), self.width, 1, 8192);
        c.range(&k("height"), self.height, 1, 8192);
        c.range(&k("fx"), self.fx, 1.0, 100_000.0);
        c.range(&k("fy"), self.fy, 1.0, 100_000.0);
        // The principal point's range depends on the image size: check it only against a valid one.
        if (1..=8192).contains(&self.width) {
            c.range(&k("cx"), self.cx, 0.0, f64::from(self.width));
        }
        if (1..=8192).contains(&self.height) {
            c.range(&k("cy"), self.cy, 0.0, f64::from(self.height));
        }
        for (name, v) in [
            ("k1", self.k1),
            ("k2", self.k2),
            ("p1", self.p1),
            ("p2", self.p2),
            ("k3", self.k3),
        ] {
            c.range(&k(name), v, -100.0, 100.0);
        }
        for (name, v) in [("x_m", self.x_m), ("y_m", self.y_m), ("z_m", self.z_m)] {
            c.range(&k(name), v, -10.0, 10.0);
        }
        c.range(&k("roll_deg"), self.roll_deg, -180.0, 180.0);
        c.range(&k("pitch_deg"), self.pitch_deg, -90.0, 90.0);
        c.range(&k("yaw_deg"), self.yaw_deg, -180.0, 180.0);
    }
}

/// `[camera.sensors]`: the six sensors, each table `[camera.sensors.sN]` overriding only the
/// keys it names.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(from = "SensorsPatch")]
pub struct SensorsConfig {
    /// Horizon sensor 0.
    pub s0: SensorConfig,
    /// Horizon sensor 1.
    pub s1: SensorConfig,
    /// Horizon sensor 2.
    pub s2: SensorConfig,
    /// Horizon sensor 3.
    pub s3: SensorConfig,
    /// Horizon sensor 4.
    pub s4: SensorConfig,
    /// The up-looking sensor.
    pub s5: SensorConfig,
}

#[derive(Debug, Default, Deserialize)]
#[serde(default, deny_unknown_fields)]
struct SensorsPatch {
    s0: SensorPatch,
    s1: SensorPatch,
    s2: SensorPatch,
    s3: SensorPatch,
    s4: SensorPatch,
    s5: SensorPatch,
}

impl From<SensorsPatch> for SensorsConfig {
    fn from(p: SensorsPatch) -> Self {
        SensorsConfig {
            s0: p.s0.apply(SensorConfig::default_for(SensorId::S0)),
            s1: p.s1.apply(SensorConfig::default_for(SensorId::S1)),
            s2: p.s2.apply(SensorConfig::default_for(SensorId::S2)),
            s3: p.s3.apply(SensorConfig::default_for(SensorId::S3)),
            s4: p.s4.apply(SensorConfig::default_for(SensorId::S4)),
            s5: p.s5.apply(SensorConfig::default_for(SensorId::S5)),
        }
    }
}

impl Default for SensorsConfig {
    fn default() -> Self {
        SensorsPatch::default().into()
    }
}

impl SensorsConfig {
    /// The sensor `id`.
    pub fn get(&self, id: SensorId) -> &SensorConfig {
        match id {
            SensorId::S0 => &self.s0,
            SensorId::S1 => &self.s1,
            SensorId::S2 => &self.s2,
            SensorId::S3 => &self.s3,
            SensorId::S4 => &self.s4,
            SensorId::S5 => &self.s5,
        }
    }

    /// The sensor `id`, mutable.
    pub fn get_mut(&mut self, id: SensorId) -> &mut SensorConfig {
        match id {
            SensorId::S0 => &mut self.s0,
            SensorId::S1 => &mut self.s1,
            SensorId::S2 => &mut self.s2,
            SensorId::S3 => &mut self.s3,
            SensorId::S4 => &mut self.s4,
            SensorId::S5 => &mut self.s5,
        }
    }

    /// All six with their ids, in order.
    pub fn iter(&self) -> impl Iterator<Item = (SensorId, &SensorConfig)> {
        SensorId::ALL.into_iter().map(move |id| (id, self.get(id)))
    }
}

/// `[camera]`: the Ladybug3 capture settings and the six sensors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraConfig {
    /// Frame source.
    pub backend: CameraBackend,
    /// Recording replayed when `backend = "replay"`.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub replay_path: Option<PathBuf>,
    /// Replay speed factor (1 = as recorded).
    pub replay_speed: f64,
    /// What the replay's pacing starts from: the daemon's start, or the first LIDAR datagram
    /// received (`"lidar"`: a run streamed back with `sim stream` plays its frames aligned with
    /// its LIDAR packets, as they were recorded).
    pub replay_anchor: ReplayAnchor,
    /// Which camera to open; `None` = the only Ladybug3 on the bus (more than one is an error).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub guid: Option<CameraGuid>,
    /// Format7 video mode.
    pub mode: VideoMode,
    /// Frame rate requested from the camera, Hz.
    pub frame_rate_hz: f64,
    /// JPEG quality in the JPEG modes, percent.
    pub jpeg_quality: u8,
    /// libdc1394 DMA ring size, frames.
    pub dma_buffers: u32,
    /// Bayer layout of the mosaic.
    pub bayer_order: BayerOrder,
    /// Entry k = position (0..5) of sensor sk's images in the camera's frame buffer (the `cam`
    /// index of the JPEG offset table): the open sources disagree on which physical sensor is
    /// "0", so the mapping is configuration.
    pub sensor_buffer_index: [u8; 6],
    /// Image width each sensor is rendered at when `backend = "simulator"`, pixels (the
    /// intrinsics are scaled to it): a small size keeps a simulated camera real-time.
    pub sim_width: u32,
    /// Image height each sensor is rendered at when `backend = "simulator"`, pixels.
    pub sim_height: u32,
    /// Per-sensor intrinsics and extrinsics.
    pub sensors: SensorsConfig,
}

impl Default for CameraConfig {
    fn default() -> Self {
        CameraConfig {
            backend: CameraBackend::Dc1394,
            replay_path: None,
            replay_speed: 1.0,
            replay_anchor: ReplayAnchor::Start,
            guid: None,
            mode: VideoMode::Format7_7,
            frame_rate_hz: 10.0,
            jpeg_quality: 80,
            dma_buffers: 8,
            bayer_order: BayerOrder::Rggb,
            sensor_buffer_index: [0, 1, 2, 3, 4, 5],
            sim_width: 1616,
            sim_height: 1232,
            sensors: SensorsConfig::default(),
        }
    }
}

impl CameraConfig {
    /// The sensor whose images sit at position `buffer_index` of the camera's frame buffer.
    pub fn sensor_at_buffer_index(&self, buffer_index: u8) -> Option<SensorId> {
        self.sensor_buffer_index
            .iter()
            .position(|&b| b == buffer_index)
            .and_then(SensorId::from_index)
    }

    pub(crate) fn check(&self, c: &mut Checks) {
        c.range("camera.frame_rate_hz", self.frame_rate_hz, 1.0, 30.0);
        c.range("camera.replay_speed", self.replay_speed, 0.01, 1000.0);
        let max = self.mode.max_frame_rate_hz();
        if self.frame_rate_hz > max && self.frame_rate_hz <= 30.0 {
            c.invalid(
                "camera.frame_rate_hz",
                self.frame_rate_hz,
                format!(
                    "above {max} Hz, the fastest rate of camera.mode = \"{}\"",
                    self.mode.as_str()
                ),
                &["camera.mode"],
            );
        }
        c.range("camera.jpeg_quality", self.jpeg_quality, 1, 100);
        c.range("camera.dma_buffers", self.dma_buffers, 2, 64);
        let mut seen = [false; 6];
        let mut permutation = true;
        for &b in &self.sensor_buffer_index {
            match seen.get_mut(usize::from(b)) {
                Some(s) if !*s => *s = true,
                _ => permutation = false,
            }
        }
        if !permutation {
            c.invalid(
                "camera.sensor_buffer_index",
                format!("{:?}", self.sensor_buffer_index),
                "must list each of 0, 1, 2, 3, 4, 5 exactly once",
                &[],
            );
        }
        if self.backend == CameraBackend::Replay && self.replay_path.is_none() {
            c.invalid(
                "camera.backend",
                quoted("replay"),
                "needs camera.replay_path (the recording to replay)",
                &[],
            );
        }
        // The simulator's Bayer mosaic is built from 2x2 cells: sizes must be even.
        for (key, v) in [
            ("camera.sim_width", self.sim_width),
            ("camera.sim_height", self.sim_height),
        ] {
            c.range(key, v, 2, 8192);
            if v % 2 != 0 && (2..=8192).contains(&v) {
                c.invalid(
                    key,
                    v,
                    "must be even (the Bayer mosaic is made of 2x2 cells)",
                    &[],
                );
            }
        }
        for (id, s) in self.sensors.iter() {
            s.check(c, id);
        }
    }
}
