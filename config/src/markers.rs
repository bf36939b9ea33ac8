//! `[markers]`: the ArUco markers on the walls and how a detection becomes a bearing and a range.

use std::fmt;
use std::path::PathBuf;
use std::str::FromStr;

use serde::{Deserialize, Serialize};

use crate::camera::SensorId;
use crate::checks::Checks;

/// An ArUco dictionary: OpenCV's predefined `NxN_count` (markers of N x N code cells inside a
/// one-cell black border, `count` distinct IDs) or the original ArUco library's. This is the
/// one dictionary type of truthcart: the name is the same in the configuration
/// (`markers.dictionary`, its serde name), on the command line (`--dictionary`, [`FromStr`])
/// and in messages ([`fmt::Display`]). The cart's markers are 6x6_250; the thesis also tested
/// a 4x4 dictionary for its 55 mm markers. Fusion's detector maps it to OpenCV's enum.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize, Deserialize)]
pub enum ArucoDictionary {
    /// 4x4 code cells, 50 markers.
    #[serde(rename = "4x4_50")]
    D4x4_50,
    /// 4x4 code cells, 100 markers.
    #[serde(rename = "4x4_100")]
    D4x4_100,
    /// 4x4 code cells, 250 markers.
    #[serde(rename = "4x4_250")]
    D4x4_250,
    /// 4x4 code cells, 1000 markers.
    #[serde(rename = "4x4_1000")]
    D4x4_1000,
    /// 5x5 code cells, 50 markers.
    #[serde(rename = "5x5_50")]
    D5x5_50,
    /// 5x5 code cells, 100 markers.
    #[serde(rename = "5x5_100")]
    D5x5_100,
    /// 5x5 code cells, 250 markers.
    #[serde(rename = "5x5_250")]
    D5x5_250,
    /// 5x5 code cells, 1000 markers.
    #[serde(rename = "5x5_1000")]
    D5x5_1000,
    /// 6x6 code cells, 50 markers.
    #[serde(rename = "6x6_50")]
    D6x6_50,
    /// 6x6 code cells, 100 markers.
    #[serde(rename = "6x6_100")]
    D6x6_100,
    /// 6x6 code cells, 250 markers: the cart's markers.
    #[default]
    #[serde(rename = "6x6_250")]
    D6x6_250,
    /// 6x6 code cells, 1000 markers.
    #[serde(rename = "6x6_1000")]
    D6x6_1000,
    /// 7x7 code cells, 50 markers.
    #[serde(rename = "7x7_50")]
    D7x7_50,
    /// 7x7 code cells, 100 markers.
    #[serde(rename = "7x7_100")]
    D7x7_100,
    /// 7x7 code cells, 250 markers.
    #[serde(rename = "7x7_250")]
    D7x7_250,
    /// 7x7 code cells, 1000 markers.
    #[serde(rename = "7x7_1000")]
    D7x7_1000,
    /// The original ArUco library's dictionary (5x5, 1024 IDs).
    #[serde(rename = "aruco_original")]
    ArucoOriginal,
}

impl ArucoDictionary {
    /// Every dictionary, in OpenCV's order (its `PredefinedDictionaryType` 0 to 16).
    pub const ALL: [ArucoDictionary; 17] = [
        ArucoDictionary::D4x4_50,
        ArucoDictionary::D4x4_100,
        ArucoDictionary::D4x4_250,
        ArucoDictionary::D4x4_1000,
        ArucoDictionary::D5x5_50,
        ArucoDictionary::D5x5_100,
        ArucoDictionary::D5x5_250,
        ArucoDictionary::D5x5_1000,
        ArucoDictionary::D6x6_50,
        ArucoDictionary::D6x6_100,
        ArucoDictionary::D6x6_250,
        ArucoDictionary::D6x6_1000,
        ArucoDictionary::D7x7_50,
        ArucoDictionary::D7x7_100,
        ArucoDictionary::D7x7_250,
        ArucoDictionary::D7x7_1000,
        ArucoDictionary::ArucoOriginal,
    ];

    /// The name in the configuration and on the command line (`"6x6_250"`), the serde name.
    pub const fn as_str(self) -> &'static str {
        match self {
            ArucoDictionary::D4x4_50 => "4x4_50",
            ArucoDictionary::D4x4_100 => "4x4_100",
            ArucoDictionary::D4x4_250 => "4x4_250",
            ArucoDictionary::D4x4_1000 => "4x4_1000",
            ArucoDictionary::D5x5_50 => "5x5_50",
            ArucoDictionary::D5x5_100 => "5x5_100",
            ArucoDictionary::D5x5_250 => "5x5_250",
            ArucoDictionary::D5x5_1000 => "5x5_1000",
            ArucoDictionary::D6x6_50 => "6x6_50",
            ArucoDictionary::D6x6_100 => "6x6_100",
            ArucoDictionary::D6x6_250 => "6x6_250",
            ArucoDictionary::D6x6_1000 => "6x6_1000",
            ArucoDictionary::D7x7_50 => "7x7_50",
            ArucoDictionary::D7x7_100 => "7x7_100",
            ArucoDictionary::D7x7_250 => "7x7_250",
            ArucoDictionary::D7x7_1000 => "7x7_1000",
            ArucoDictionary::ArucoOriginal => "aruco_original",
        }
    }

    /// Number of distinct marker IDs (valid IDs are `0..id_count()`).
    pub const fn id_count(self) -> u32 {
        match self {
            ArucoDictionary::ArucoOriginal => 1024,
            // The NxN dictionaries come in fours: 50, 100, 250 and 1000 markers.
            d => match (d as u32) % 4 {
                0 => 50,
                1 => 100,
                2 => 250,
                _ => 1000,
            },
        }
    }

    /// Code cells per marker side, border excluded (4 to 7; 5 for the original dictionary).
    pub const fn bits(self) -> u32 {
        match self {
            ArucoDictionary::ArucoOriginal => 5,
            d => 4 + (d as u32) / 4,
        }
    }
}

impl fmt::Display for ArucoDictionary {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A dictionary name that is none of [`ArucoDictionary::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown ArUco dictionary {name:?} (valid: {})",
    valid_dictionary_names()
)]
pub struct UnknownDictionary {
    /// The name as given.
    pub name: String,
}

fn valid_dictionary_names() -> String {
    ArucoDictionary::ALL.map(ArucoDictionary::as_str).join(", ")
}

impl FromStr for ArucoDictionary {
    type Err = UnknownDictionary;

    /// `"6x6_250"`; case does not matter, and OpenCV's own spelling (`DICT_6X6_250`) is
    /// accepted too, since that is what people copy from OpenCV's documentation.
    fn from_str(s: &str) -> Result<ArucoDictionary, UnknownDictionary> {
        let trimmed = s.trim();
        let lower = trimmed.to_ascii_lowercase();
        let bare = lower.strip_prefix("dict_").unwrap_or(&lower);
        ArucoDictionary::ALL
            .into_iter()
            .find(|d| d.as_str() == bare)
            .ok_or_else(|| UnknownDictionary {
                name: trimmed.to_string(),
            })
    }
}

/// What to do with a detected marker whose ID is not in the landmark survey.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UnknownIds {
    /// Drop its measurements.
    Ignore,
    /// Add it to the graph as a landmark without a prior: it still closes loops, and its
    /// position is estimated.
    #[default]
    AddUnprimed,
}

/// How the range to a marker is measured.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RangeMethod {
    /// The thesis method: pixel area of the marker's 4-corner polygon through the fitted
    /// `range_model` (valid only for the camera it was fitted on).
    #[default]
    AreaRat12,
    /// Marker pose from the 4 corners and the known side length (PnP): no per-camera fit.
    Pnp,
}

/// `[markers.range_model]`: the "rat12" model `d = (p1*a + p2) / (a^2 + q1*a + q2)`, range `d`
/// in metres from the marker's pixel area `a` in px^2, with a Gaussian noise model of its
/// residual. Defaults: fitted on the thesis data for the 82 mm marker.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RangeModel {
    /// Numerator coefficient of `a`, m*px^2.
    pub p1: f64,
    /// Numerator constant, m*px^4.
    pub p2: f64,
    /// Denominator coefficient of `a`, px^2.
    pub q1: f64,
    /// Denominator constant, px^4.
    pub q2: f64,
    /// Mean of the range residual (measured - true), metres.
    pub mu_m: f64,
    /// Standard deviation of the range residual, metres.
    pub sigma_m: f64,
}

impl Default for RangeModel {
    fn default() -> Self {
        RangeModel::MARKER_82MM
    }
}

impl RangeModel {
    /// The thesis fit for its 82 mm markers (the default).
    pub const MARKER_82MM: RangeModel = RangeModel {
        p1: 6285.94,
        p2: 4142886.5,
        q1: 7181.78,
        q2: 784966.9,
        mu_m: -0.0042,
        sigma_m: 0.0311,
    };

    /// The thesis fit for its 55 mm markers.
    pub const MARKER_55MM: RangeModel = RangeModel {
        p1: 3289.13,
        p2: 1258047.9,
        q1: 5262.79,
        q2: 208447.7,
        mu_m: 0.0014,
        sigma_m: 0.0229,
    };

    /// Modelled range for a marker of pixel area `area_px2`, metres (before removing `mu_m`).
    pub fn range_m(&self, area_px2: f64) -> f64 {
        let a = area_px2;
        (self.p1 * a + self.p2) / (a * a + self.q1 * a + self.q2)
    }

    fn check(&self, c: &mut Checks) {
        for (k, v) in [
            ("markers.range_model.p1", self.p1),
            ("markers.range_model.p2", self.p2),
            ("markers.range_model.q1", self.q1),
            ("markers.range_model.q2", self.q2),
        ] {
            c.range(k, v, -1e12, 1e12);
        }
        c.range("markers.range_model.mu_m", self.mu_m, -1.0, 1.0);
        c.range("markers.range_model.sigma_m", self.sigma_m, 0.0001, 10.0);
    }
}

/// `[markers]`: the marker set, the survey, and how detections become measurements.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MarkersConfig {
    /// ArUco dictionary the markers were printed from.
    pub dictionary: ArucoDictionary,
    /// Printed side length of the black square, metres.
    pub side_length_m: f64,
    /// Height of the marker centres above the floor, metres.
    pub height_m: f64,
    /// Landmark survey CSV (marker ID and position in the environment frame); `None` = no
    /// survey, every marker is unknown.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub landmarks: Option<PathBuf>,
    /// What to do with markers that are not in the survey.
    pub unknown_ids: UnknownIds,
    /// How the range is measured.
    pub range_method: RangeMethod,
    /// A detection is a keyframe candidate while the marker centre is within this distance of
    /// the image centre, pixels.
    pub keyframe_threshold_px: f64,
    /// Sensors whose images are searched for markers; empty = no marker measurements.
    pub facing_sensors: Vec<SensorId>,
    /// Area-to-range model (used when `range_method = "area_rat12"`).
    pub range_model: RangeModel,
}

impl Default for MarkersConfig {
    fn default() -> Self {
        MarkersConfig {
            dictionary: ArucoDictionary::D6x6_250,
            side_length_m: 0.082,
            height_m: 0.934,
            landmarks: None,
            unknown_ids: UnknownIds::AddUnprimed,
            range_method: RangeMethod::AreaRat12,
            keyframe_threshold_px: 150.0,
            facing_sensors: vec![SensorId::S1],
            range_model: RangeModel::default(),
        }
    }
}

impl MarkersConfig {
    pub(crate) fn check(&self, c: &mut Checks) {
        c.range("markers.side_length_m", self.side_length_m, 0.005, 2.0);
        c.range("markers.height_m", self.height_m, 0.0, 10.0);
        c.range(
            "markers.keyframe_threshold_px",
            self.keyframe_threshold_px,
            1.0,
            2000.0,
        );
        for (i, id) in self.facing_sensors.iter().enumerate() {
            if self.facing_sensors[..i].contains(id) {
                c.invalid(
                    "markers.facing_sensors",
                    format!(
                        "{:?}",
                        self.facing_sensors
                            .iter()
                            .map(|s| s.as_str())
                            .collect::<Vec<_>>()
                    ),
                    format!("sensor {id} is listed twice"),
                    &[],
                );
                break;
            }
        }
        self.range_model.check(c);
    }
}
