//! Per-laser calibration: where each laser points and how its ranges and intensities are
//! corrected.
//!
//! Three sources carry the same numbers in different units: the vendor's db.xml (degrees and
//! centimetres, [`db_xml`]), the ROS YAML format (radians and metres, [`ros_yaml`]), and the
//! unit itself, which streams a quantised copy in its status bytes
//! ([`crate::velodyne::status::CalibrationBlock`]). [`Calibration`] holds them in SI units
//! (radians, metres) at full precision; [`Calibration::compare`] reports where two sources
//! disagree.

pub mod db_xml;
pub mod ros_yaml;

use std::fmt;
use std::path::{Path, PathBuf};

use thiserror::Error;

use super::model::Model;

/// Calibration of one laser, in radians and metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LaserCalibration {
    /// Laser id: its position in the packet (0-31 upper bank, 32-63 lower bank on the 64E).
    pub laser_id: u8,
    /// Azimuth of the beam relative to the encoder azimuth (positive = clockwise seen from
    /// above, i.e. subtracted from the encoder angle), radians.
    pub rot_correction_rad: f64,
    /// Elevation of the beam (positive = up), radians.
    pub vert_correction_rad: f64,
    /// Range correction at the far calibration point (25.04 m), added to every range, metres.
    pub dist_correction_m: f64,
    /// Range correction at the near point along x (2.40 m), for two-point correction, metres.
    pub dist_correction_x_m: f64,
    /// Range correction at the near point along y (1.93 m), for two-point correction, metres.
    pub dist_correction_y_m: f64,
    /// Height of the laser's origin above the sensor origin, metres.
    pub vert_offset_m: f64,
    /// Horizontal offset of the laser's origin, perpendicular to the beam, metres.
    pub horiz_offset_m: f64,
    /// Focal distance of the intensity model, metres.
    pub focal_distance_m: f64,
    /// Focal slope of the intensity model (dimensionless).
    pub focal_slope: f64,
    /// Corrected intensities are clamped to at least this.
    pub min_intensity: u8,
    /// Corrected intensities are clamped to at most this.
    pub max_intensity: u8,
    /// Whether the two-point (near/far) range correction applies to this laser.
    ///
    /// As velodyne-decoder 3.1.0 and the ROS converter `gen_calibration.py` (its fix for
    /// ros-drivers/velodyne#473) decide it: true exactly when both near-point corrections
    /// are non-zero. A YAML `two_pt_correction_available` that disagrees is logged and
    /// overridden, so that the points agree with that peer.
    pub two_pt_correction_available: bool,
}

impl LaserCalibration {
    /// A laser with only its two angles set (no range, offset or intensity corrections).
    pub fn from_angles(laser_id: u8, rot_correction_rad: f64, vert_correction_rad: f64) -> Self {
        LaserCalibration {
            laser_id,
            rot_correction_rad,
            vert_correction_rad,
            dist_correction_m: 0.0,
            dist_correction_x_m: 0.0,
            dist_correction_y_m: 0.0,
            vert_offset_m: 0.0,
            horiz_offset_m: 0.0,
            focal_distance_m: 0.0,
            focal_slope: 0.0,
            min_intensity: 0,
            max_intensity: 255,
            two_pt_correction_available: false,
        }
    }

    /// The two-point rule shared by velodyne-decoder and gen_calibration.py.
    pub fn two_pt_rule(dist_correction_x_m: f64, dist_correction_y_m: f64) -> bool {
        dist_correction_x_m != 0.0 && dist_correction_y_m != 0.0
    }
}

/// Where a calibration came from, for reports and provenance records.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CalibrationSource {
    /// A vendor db.xml file (`None` when parsed from a string).
    DbXml(Option<PathBuf>),
    /// A ROS YAML file (`None` when parsed from a string).
    RosYaml(Option<PathBuf>),
    /// The calibration block the unit streams in its status bytes.
    StatusBlock,
    /// The fixed calibration built into truthcart for a model (the HDL-32E).
    Builtin(Model),
    /// Built in code (tests, the simulator).
    Constructed,
}

impl fmt::Display for CalibrationSource {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibrationSource::DbXml(Some(p)) => write!(f, "db.xml {}", p.display()),
            CalibrationSource::DbXml(None) => f.write_str("db.xml text"),
            CalibrationSource::RosYaml(Some(p)) => write!(f, "ROS YAML {}", p.display()),
            CalibrationSource::RosYaml(None) => f.write_str("ROS YAML text"),
            CalibrationSource::StatusBlock => f.write_str("unit status calibration block"),
            CalibrationSource::Builtin(m) => write!(f, "built-in {m} calibration"),
            CalibrationSource::Constructed => f.write_str("constructed calibration"),
        }
    }
}

/// A whole sensor's calibration.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Metres per raw distance unit (0.002 on the HDL-64E S2 and HDL-32E).
    pub distance_resolution_m: f64,
    /// One entry per enabled laser, sorted by `laser_id`, ids unique. Lasers that the
    /// db.xml disables are absent; the decoder drops their returns.
    pub lasers: Vec<LaserCalibration>,
    /// Where it came from.
    pub source: CalibrationSource,
}

/// A malformed or unreadable calibration, naming the file and, where known, the line, the
/// laser and the field.
#[derive(Debug, Error)]
pub enum CalibrationError {
    /// The file could not be read.
    #[error("cannot read calibration file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// Neither the extension nor the content says db.xml or ROS YAML.
    #[error("{file}: not a db.xml or ROS YAML calibration")]
    UnknownFormat {
        /// The file.
        file: String,
    },
    /// The text is not well-formed XML or YAML.
    #[error("{file}:{line}:{column}: {format} syntax error: {message}")]
    Syntax {
        /// The file (or `<string>`).
        file: String,
        /// "XML" or "YAML".
        format: &'static str,
        /// 1-based line.
        line: u32,
        /// 1-based column.
        column: u32,
        /// The parser's message.
        message: String,
    },
    /// A field is missing, malformed or out of range.
    #[error("{}: {problem}", FieldLocation { file, line: *line, laser: *laser, field })]
    Field {
        /// The file (or `<string>`).
        file: String,
        /// 1-based line, where the format has them.
        line: Option<u32>,
        /// Laser index (its id, or its position in the file when the id is what's wrong).
        laser: Option<usize>,
        /// The field's name as spelled in the file.
        field: String,
        /// What is wrong.
        problem: String,
    },
}

struct FieldLocation<'a> {
    file: &'a str,
    line: Option<u32>,
    laser: Option<usize>,
    field: &'a str,
}

impl fmt::Display for FieldLocation<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.file)?;
        if let Some(line) = self.line {
            write!(f, ":{line}")?;
        }
        if let Some(laser) = self.laser {
            write!(f, ": laser {laser}")?;
        }
        write!(f, ": field `{}`", self.field)
    }
}

/// One disagreement found by [`Calibration::compare`].
#[derive(Debug, Clone, PartialEq)]
pub enum CalibrationDifference {
    /// The distance resolutions differ.
    DistanceResolution {
        /// This calibration's value, metres.
        this_m: f64,
        /// The other's value, metres.
        other_m: f64,
    },
    /// A laser is present in only one of the two.
    MissingLaser {
        /// The laser.
        laser_id: u8,
        /// True if `self` has it and `other` does not.
        only_in_this: bool,
    },
    /// A per-laser field differs by more than the tolerance.
    Field {
        /// The laser.
        laser_id: u8,
        /// Field name as in [`LaserCalibration`] (e.g. `"rot_correction_rad"`).
        field: &'static str,
        /// This calibration's value (booleans as 0/1).
        this: f64,
        /// The other's value.
        other: f64,
    },
}

impl fmt::Display for CalibrationDifference {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            CalibrationDifference::DistanceResolution { this_m, other_m } => {
                write!(f, "distance resolution: {this_m} m vs {other_m} m")
            }
            CalibrationDifference::MissingLaser {
                laser_id,
                only_in_this,
            } => {
                let side = if *only_in_this { "the other" } else { "this" };
                write!(f, "laser {laser_id}: missing from {side} calibration")
            }
            CalibrationDifference::Field {
                laser_id,
                field,
                this,
                other,
            } => write!(
                f,
                "laser {laser_id}: {field}: {this} vs {other} (diff {:+e})",
                other - this
            ),
        }
    }
}

/// Largest differences [`Calibration::compare_with`] ignores, per kind of field.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CalibrationTolerance {
    /// For the two angles, radians.
    pub angle_rad: f64,
    /// For the range corrections and offsets, metres.
    pub distance_m: f64,
    /// For the focal distance, metres.
    pub focal_distance_m: f64,
    /// For the focal slope.
    pub focal_slope: f64,
    /// For the intensity bounds.
    pub intensity: u8,
}

impl CalibrationTolerance {
    /// Differences explained by the unit's status block quantisation (0.01 deg, 1 mm, 0.1 focal
    /// slope): half a step plus floating-point slack. Comparing a file with the block the unit
    /// streams reports only real disagreements.
    pub const STATUS_BLOCK: CalibrationTolerance = CalibrationTolerance {
        angle_rad: 0.005 * std::f64::consts::PI / 180.0 * 1.0001,
        distance_m: 0.0005 * 1.0001,
        focal_distance_m: 0.0005 * 1.0001,
        focal_slope: 0.05 * 1.0001,
        intensity: 0,
    };
    /// Differences explained by decimal printing of the same binary values (the ROS YAML
    /// and db.xml of one unit agree to this).
    pub const PRINTING: CalibrationTolerance = CalibrationTolerance {
        angle_rad: 1e-9,
        distance_m: 1e-9,
        focal_distance_m: 1e-9,
        focal_slope: 1e-9,
        intensity: 0,
    };
}

impl Default for CalibrationTolerance {
    fn default() -> Self {
        CalibrationTolerance::STATUS_BLOCK
    }
}

/// HDL-32E vertical angles (deg), in laser order, as velodyne-decoder 3.1.0's built-in
/// calibration (`CalibDB`) and the HDL-32E manual list them.
const HDL32E_VERT_DEG: [f32; 32] = [
    -30.67, -9.33, -29.33, -8.0, -28.0, -6.67, -26.67, -5.33, -25.33, -4.0, -24.0, -2.67, -22.67,
    -1.33, -21.33, 0.0, -20.0, 1.33, -18.67, 2.67, -17.33, 4.0, -16.0, 5.33, -14.67, 6.67, -13.33,
    8.0, -12.0, 9.33, -10.67, 10.67,
];

/// HDL-32E per-laser vertical offsets (m) from the HDL-32E envelope drawing, as
/// velodyne-decoder 3.1.0 applies them (VELODYNE.md is silent; we follow the peer so that the
/// points agree).
const HDL32E_VERT_OFFSET_M: [f32; 32] = [
    17.17e-3, 4.76e-3, 16.27e-3, 4.07e-3, 15.4e-3, 3.38e-3, 14.54e-3, 2.7e-3, 13.71e-3, 2.02e-3,
    12.89e-3, 1.35e-3, 12.09e-3, 0.67e-3, 11.31e-3, 0.0, 10.54e-3, -0.67e-3, 9.78e-3, -1.35e-3,
    9.04e-3, -2.02e-3, 8.3e-3, -2.7e-3, 7.58e-3, -3.38e-3, 6.86e-3, -4.07e-3, 6.15e-3, -4.76e-3,
    5.45e-3, -5.45e-3,
];

impl Calibration {
    /// Reads a vendor db.xml file.
    pub fn from_db_xml(path: impl AsRef<Path>) -> Result<Calibration, CalibrationError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        db_xml::parse(&text, Some(path))
    }

    /// Parses db.xml text.
    pub fn from_db_xml_str(text: &str) -> Result<Calibration, CalibrationError> {
        db_xml::parse(text, None)
    }

    /// Reads a ROS YAML calibration file.
    pub fn from_ros_yaml(path: impl AsRef<Path>) -> Result<Calibration, CalibrationError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        ros_yaml::parse(&text, Some(path))
    }

    /// Parses ROS YAML calibration text.
    pub fn from_ros_yaml_str(text: &str) -> Result<Calibration, CalibrationError> {
        ros_yaml::parse(text, None)
    }

    /// Reads a calibration file of either format: `.xml` is db.xml, `.yaml`/`.yml` is ROS
    /// YAML; any other extension is decided by the content (an XML declaration or a
    /// `<boost_serialization>` root means db.xml).
    pub fn load(path: impl AsRef<Path>) -> Result<Calibration, CalibrationError> {
        let path = path.as_ref();
        let text = read_text(path)?;
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(|e| e.to_ascii_lowercase());
        match ext.as_deref() {
            Some("xml") => db_xml::parse(&text, Some(path)),
            Some("yaml") | Some("yml") => ros_yaml::parse(&text, Some(path)),
            _ => {
                let head = text.trim_start_matches('\u{feff}').trim_start();
                if head.starts_with("<?xml") || head.starts_with("<boost_serialization") {
                    db_xml::parse(&text, Some(path))
                } else if head.contains("lasers") || text.contains("\nlasers:") {
                    ros_yaml::parse(&text, Some(path))
                } else {
                    Err(CalibrationError::UnknownFormat {
                        file: path.display().to_string(),
                    })
                }
            }
        }
    }

    /// The HDL-32E's fixed calibration: no rotational corrections, the manual's vertical
    /// angles (-30.67..+10.67 deg, interleaved), the envelope drawing's vertical offsets,
    /// 2 mm distance resolution. Bit-for-bit the values velodyne-decoder 3.1.0 uses.
    pub fn hdl32e() -> Calibration {
        let lasers = (0..32)
            .map(|i| {
                // velodyne-decoder: (float)(float_deg * M_PI / 180.0), evaluated in double.
                let vert = HDL32E_VERT_DEG[i] as f64 * std::f64::consts::PI / 180.0;
                let mut l = LaserCalibration::from_angles(i as u8, 0.0, vert as f32 as f64);
                l.vert_offset_m = HDL32E_VERT_OFFSET_M[i] as f64;
                l
            })
            .collect();
        Calibration {
            distance_resolution_m: 0.002f32 as f64,
            lasers,
            source: CalibrationSource::Builtin(Model::Hdl32e),
        }
    }

    /// The bundled HDL-64E S2 calibration: one real S2.1 unit's ROS YAML (`hal/data/velodyne/`), the
    /// default of the simulated 64E and of `truthcart lidar synth`, so that they need no file.
    pub fn builtin_hdl64e_s2() -> Calibration {
        const SZTAKI_S21_YAML: &str = include_str!("../../../data/velodyne/64e_s2.1-sztaki.yaml");
        match Calibration::from_ros_yaml_str(SZTAKI_S21_YAML) {
            Ok(calibration) => Calibration {
                source: CalibrationSource::Builtin(Model::Hdl64eS2),
                ..calibration
            },
            // The file is part of the crate and a unit test parses it: this cannot fail at
            // run time unless the crate itself is broken.
            Err(e) => panic!("bundled HDL-64E S2 calibration does not parse: {e}"),
        }
    }

    /// The calibration of one laser, if present.
    pub fn laser(&self, laser_id: u8) -> Option<&LaserCalibration> {
        self.lasers
            .binary_search_by_key(&laser_id, |l| l.laser_id)
            .ok()
            .map(|i| &self.lasers[i])
    }

    /// Ring number of each entry of [`Calibration::lasers`] (same order): 0 for the lowest
    /// elevation, increasing upwards. Ties keep laser order (a stable sort, as
    /// velodyne-decoder assigns rings), compared in single precision as it does.
    pub fn rings(&self) -> Vec<u8> {
        let mut order: Vec<usize> = (0..self.lasers.len()).collect();
        order.sort_by(|&a, &b| {
            let va = self.lasers[a].vert_correction_rad as f32;
            let vb = self.lasers[b].vert_correction_rad as f32;
            va.total_cmp(&vb)
        });
        let mut rings = vec![0u8; self.lasers.len()];
        for (ring, &i) in order.iter().enumerate() {
            rings[i] = ring as u8;
        }
        rings
    }

    /// Differences from `other` beyond [`CalibrationTolerance::STATUS_BLOCK`]: what to report
    /// when the unit's streamed block disagrees with the calibration file.
    pub fn compare(&self, other: &Calibration) -> Vec<CalibrationDifference> {
        self.compare_with(other, &CalibrationTolerance::STATUS_BLOCK)
    }

    /// Differences from `other` beyond `tol`, laser by laser and field by field.
    pub fn compare_with(
        &self,
        other: &Calibration,
        tol: &CalibrationTolerance,
    ) -> Vec<CalibrationDifference> {
        let mut out = Vec::new();
        if (self.distance_resolution_m - other.distance_resolution_m).abs() > 1e-9 {
            out.push(CalibrationDifference::DistanceResolution {
                this_m: self.distance_resolution_m,
                other_m: other.distance_resolution_m,
            });
        }
        for a in &self.lasers {
            let Some(b) = other.laser(a.laser_id) else {
                out.push(CalibrationDifference::MissingLaser {
                    laser_id: a.laser_id,
                    only_in_this: true,
                });
                continue;
            };
            let fields: [(&'static str, f64, f64, f64); 12] = [
                (
                    "rot_correction_rad",
                    a.rot_correction_rad,
                    b.rot_correction_rad,
                    tol.angle_rad,
                ),
                (
                    "vert_correction_rad",
                    a.vert_correction_rad,
                    b.vert_correction_rad,
                    tol.angle_rad,
                ),
                (
                    "dist_correction_m",
                    a.dist_correction_m,
                    b.dist_correction_m,
                    tol.distance_m,
                ),
                (
                    "dist_correction_x_m",
                    a.dist_correction_x_m,
                    b.dist_correction_x_m,
                    tol.distance_m,
                ),
                (
                    "dist_correction_y_m",
                    a.dist_correction_y_m,
                    b.dist_correction_y_m,
                    tol.distance_m,
                ),
                (
                    "vert_offset_m",
                    a.vert_offset_m,
                    b.vert_offset_m,
                    tol.distance_m,
                ),
                (
                    "horiz_offset_m",
                    a.horiz_offset_m,
                    b.horiz_offset_m,
                    tol.distance_m,
                ),
                (
                    "focal_distance_m",
                    a.focal_distance_m,
                    b.focal_distance_m,
                    tol.focal_distance_m,
                ),
                ("focal_slope", a.focal_slope, b.focal_slope, tol.focal_slope),
                (
                    "min_intensity",
                    a.min_intensity as f64,
                    b.min_intensity as f64,
                    tol.intensity as f64,
                ),
                (
                    "max_intensity",
                    a.max_intensity as f64,
                    b.max_intensity as f64,
                    tol.intensity as f64,
                ),
                (
                    "two_pt_correction_available",
                    a.two_pt_correction_available as u8 as f64,
                    b.two_pt_correction_available as u8 as f64,
                    0.0,
                ),
            ];
            for (field, this, other, tol) in fields {
                if (this - other).abs() > tol {
                    out.push(CalibrationDifference::Field {
                        laser_id: a.laser_id,
                        field,
                        this,
                        other,
                    });
                }
            }
        }
        for b in &other.lasers {
            if self.laser(b.laser_id).is_none() {
                out.push(CalibrationDifference::MissingLaser {
                    laser_id: b.laser_id,
                    only_in_this: false,
                });
            }
        }
        out
    }

    /// Checks the invariants every parser establishes: at least one laser, ids sorted and
    /// unique, a positive finite distance resolution, finite values, min <= max intensity.
    pub fn validate(&self) -> Result<(), CalibrationError> {
        let file = self.source.to_string();
        let err = |laser: Option<usize>, field: &str, problem: String| CalibrationError::Field {
            file: file.clone(),
            line: None,
            laser,
            field: field.to_string(),
            problem,
        };
        if !(self.distance_resolution_m.is_finite() && self.distance_resolution_m > 0.0) {
            return Err(err(
                None,
                "distance_resolution_m",
                format!("must be positive, is {}", self.distance_resolution_m),
            ));
        }
        if self.lasers.is_empty() {
            return Err(err(None, "lasers", "no lasers".into()));
        }
        for (i, l) in self.lasers.iter().enumerate() {
            if i > 0 && self.lasers[i - 1].laser_id >= l.laser_id {
                return Err(err(
                    Some(l.laser_id as usize),
                    "laser_id",
                    "laser ids must be sorted and unique".into(),
                ));
            }
            let values = [
                ("rot_correction_rad", l.rot_correction_rad),
                ("vert_correction_rad", l.vert_correction_rad),
                ("dist_correction_m", l.dist_correction_m),
                ("dist_correction_x_m", l.dist_correction_x_m),
                ("dist_correction_y_m", l.dist_correction_y_m),
                ("vert_offset_m", l.vert_offset_m),
                ("horiz_offset_m", l.horiz_offset_m),
                ("focal_distance_m", l.focal_distance_m),
                ("focal_slope", l.focal_slope),
            ];
            for (name, v) in values {
                if !v.is_finite() {
                    return Err(err(
                        Some(l.laser_id as usize),
                        name,
                        format!("not finite: {v}"),
                    ));
                }
            }
            if l.min_intensity > l.max_intensity {
                return Err(err(
                    Some(l.laser_id as usize),
                    "min_intensity",
                    format!(
                        "{} exceeds max_intensity {}",
                        l.min_intensity, l.max_intensity
                    ),
                ));
            }
        }
        Ok(())
    }
}

fn read_text(path: &Path) -> Result<String, CalibrationError> {
    std::fs::read_to_string(path).map_err(|source| CalibrationError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// The display name of a source file in error messages.
fn file_name(path: Option<&Path>) -> String {
    match path {
        Some(p) => p.display().to_string(),
        None => "<string>".to_string(),
    }
}

#[cfg(test)]
mod tests {
    use crate::test_files::*;

    #[test]
    fn builtin_hdl64e_s2_is_the_sztaki_unit() {
        let builtin = Calibration::builtin_hdl64e_s2();
        let file = Calibration::load(SZTAKI_YAML).expect("yaml");
        assert_eq!(builtin.source, CalibrationSource::Builtin(Model::Hdl64eS2));
        assert_eq!(builtin.lasers, file.lasers);
    }
    use super::*;

    #[test]
    fn load_picks_the_format_by_extension() {
        let xml = Calibration::load(SZTAKI_XML).expect("xml");
        assert!(matches!(xml.source, CalibrationSource::DbXml(Some(_))));
        let yaml = Calibration::load(SZTAKI_YAML).expect("yaml");
        assert!(matches!(yaml.source, CalibrationSource::RosYaml(Some(_))));
        assert_eq!(xml.lasers.len(), 64);
        assert_eq!(yaml.lasers.len(), 64);
    }

    #[test]
    fn load_sniffs_content_without_a_known_extension() {
        let dir = tempfile::tempdir().expect("tempdir");
        let xml_copy = dir.path().join("unit.db");
        std::fs::copy(SZTAKI_XML, &xml_copy).expect("copy");
        let yaml_copy = dir.path().join("unit.calib");
        std::fs::copy(SZTAKI_YAML, &yaml_copy).expect("copy");
        assert!(matches!(
            Calibration::load(&xml_copy).expect("xml").source,
            CalibrationSource::DbXml(_)
        ));
        assert!(matches!(
            Calibration::load(&yaml_copy).expect("yaml").source,
            CalibrationSource::RosYaml(_)
        ));
        let junk = dir.path().join("junk.bin");
        std::fs::write(&junk, "hello").expect("write");
        assert!(matches!(
            Calibration::load(&junk),
            Err(CalibrationError::UnknownFormat { .. })
        ));
        let missing = dir.path().join("missing.yaml");
        let err = Calibration::load(&missing).unwrap_err();
        assert!(matches!(err, CalibrationError::Io { .. }));
        assert!(err.to_string().contains("missing.yaml"));
    }

    #[test]
    fn hdl32e_builtin_has_manual_angles_and_rings() {
        let c = Calibration::hdl32e();
        c.validate().expect("valid");
        assert_eq!(c.lasers.len(), 32);
        let deg = |i: usize| c.lasers[i].vert_correction_rad.to_degrees();
        assert!((deg(0) + 30.67).abs() < 1e-5);
        assert!((deg(31) - 10.67).abs() < 1e-5);
        assert!(c.lasers.iter().all(|l| l.rot_correction_rad == 0.0));
        let rings = c.rings();
        assert_eq!(rings[0], 0); // -30.67 lowest
        assert_eq!(rings[31], 31); // +10.67 highest
        assert_eq!(rings[1], 16); // -9.33 is the 17th lowest
    }

    #[test]
    fn compare_reports_only_differences_beyond_tolerance() {
        let a = Calibration::from_ros_yaml(SZTAKI_YAML).expect("yaml");
        let mut b = a.clone();
        assert!(a.compare(&b).is_empty());
        b.lasers[5].rot_correction_rad += 0.004f64.to_radians(); // below half a 0.01 deg step
        assert!(a.compare(&b).is_empty());
        b.lasers[5].rot_correction_rad += 0.01f64.to_radians();
        b.lasers[9].max_intensity = 200;
        b.lasers.remove(63);
        let diffs = a.compare(&b);
        assert_eq!(diffs.len(), 3, "{diffs:?}");
        assert!(diffs.iter().any(|d| matches!(
            d,
            CalibrationDifference::Field {
                laser_id: 5,
                field: "rot_correction_rad",
                ..
            }
        )));
        assert!(diffs.iter().any(|d| matches!(
            d,
            CalibrationDifference::Field {
                laser_id: 9,
                field: "max_intensity",
                ..
            }
        )));
        assert!(diffs.iter().any(|d| matches!(
            d,
            CalibrationDifference::MissingLaser {
                laser_id: 63,
                only_in_this: true
            }
        )));
        for d in &diffs {
            assert!(d.to_string().contains("laser"));
        }
    }
}
