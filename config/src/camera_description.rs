//! The camera description file: the intrinsics of any camera that is to be localized against
//! a run's database (a phone, a GoPro), or simulated (`truthcart sim photos`). One format that
//! every command reads and `calibrate intrinsics` writes:
//!
//! ```toml
//! width = 1920     # image size, pixels
//! height = 1080
//! fx = 1450.0      # focal lengths, pixels
//! fy = 1450.0
//! cx = 959.5       # principal point, pixels (OpenCV: the top-left pixel's centre is 0, 0)
//! cy = 539.5
//! k1 = 0.0         # OpenCV radial-tangential distortion (k1, k2, p1, p2, k3): optional, 0
//! k2 = 0.0
//! p1 = 0.0
//! p2 = 0.0
//! k3 = 0.0
//! ```
//!
//! [`CameraDescription::load`] also reads OpenCV's `FileStorage` YAML (`%YAML:1.0`, matrices
//! as `!!opencv-matrix` with `rows`, `cols`, `dt`, `data`) and JSON (the same matrices as
//! objects with `"type_id": "opencv-matrix"`), as OpenCV's calibration sample writes them: the
//! keys `image_width`, `image_height`, `camera_matrix` (3x3) and `distortion_coefficients`
//! (4, 5, 8, 12 or 14 values; past the fifth they must be 0, as truthcart's model is the
//! five-coefficient one). Other keys of those files (calibration time, board size,
//! reprojection errors, extrinsics) are ignored. The format is chosen by extension (`.toml`,
//! `.yml`/`.yaml`, `.json`), else by content.
//!
//! Errors name the file, the line and the key, like the cart config's ([`crate::error`]); the
//! TOML format is strict (an unknown key is an error). Validation: a positive size, positive
//! focal lengths, the principal point inside the image, finite distortion.

use std::path::Path;

use serde::{Deserialize, Serialize};

use crate::checks::{Checks, Violation};
use crate::document::Document;
use crate::error::{ConfigError, ConfigErrors, Location};

/// A pinhole camera with OpenCV's radial-tangential ("plumb bob") distortion, as a camera
/// description file holds it. Pixel coordinates follow OpenCV: the centre of the top-left
/// pixel is (0, 0).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraDescription {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Radial distortion k1.
    #[serde(default)]
    pub k1: f64,
    /// Radial distortion k2.
    #[serde(default)]
    pub k2: f64,
    /// Tangential distortion p1.
    #[serde(default)]
    pub p1: f64,
    /// Tangential distortion p2.
    #[serde(default)]
    pub p2: f64,
    /// Radial distortion k3.
    #[serde(default)]
    pub k3: f64,
}

/// Which of the accepted formats a camera file is in.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CameraFileFormat {
    /// truthcart's TOML (the module's example).
    Toml,
    /// OpenCV `FileStorage` YAML (`%YAML:1.0`).
    OpencvYaml,
    /// OpenCV `FileStorage` JSON.
    OpencvJson,
}

impl CameraFileFormat {
    /// The format of `path` by its extension, else by its first non-blank characters
    /// (`%YAML` or `---`: YAML; `{`: JSON; anything else: TOML).
    pub fn detect(path: &Path, text: &str) -> CameraFileFormat {
        let ext = path
            .extension()
            .and_then(|e| e.to_str())
            .map(str::to_ascii_lowercase);
        match ext.as_deref() {
            Some("toml") => CameraFileFormat::Toml,
            Some("yml" | "yaml") => CameraFileFormat::OpencvYaml,
            Some("json") => CameraFileFormat::OpencvJson,
            _ => {
                let start = text.trim_start();
                if start.starts_with("%YAML") || start.starts_with("---") {
                    CameraFileFormat::OpencvYaml
                } else if start.starts_with('{') {
                    CameraFileFormat::OpencvJson
                } else {
                    CameraFileFormat::Toml
                }
            }
        }
    }
}

/// The TOML keys, all optional at the serde level so that every missing one is reported (and
/// named) at once rather than serde's first.
#[derive(Debug, Default, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
struct TomlKeys {
    width: Option<u32>,
    height: Option<u32>,
    fx: Option<f64>,
    fy: Option<f64>,
    cx: Option<f64>,
    cy: Option<f64>,
    k1: Option<f64>,
    k2: Option<f64>,
    p1: Option<f64>,
    p2: Option<f64>,
    k3: Option<f64>,
}

/// The required keys of the TOML format and what each holds (for "missing key" errors).
const REQUIRED: [(&str, &str); 6] = [
    ("width", "image width, pixels"),
    ("height", "image height, pixels"),
    ("fx", "focal length along x, pixels"),
    ("fy", "focal length along y, pixels"),
    ("cx", "principal point x, pixels"),
    ("cy", "principal point y, pixels"),
];

/// Largest accepted image side, pixels.
const MAX_SIDE_PX: u32 = 65_536;
/// Largest accepted focal length, pixels.
const MAX_FOCAL_PX: f64 = 1e6;
/// Largest accepted magnitude of a distortion coefficient (real lenses: well below 10).
const MAX_DISTORTION: f64 = 1e3;

impl CameraDescription {
    /// Reads a camera description in any accepted format ([`CameraFileFormat::detect`]) and
    /// validates it. Every problem found is returned at once.
    pub fn load(path: impl AsRef<Path>) -> Result<CameraDescription, ConfigErrors> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            what: "camera description",
            path: path.to_owned(),
            source,
        })?;
        let origin = path.display().to_string();
        match CameraFileFormat::detect(path, &text) {
            CameraFileFormat::Toml => CameraDescription::from_toml_str(&text, &origin),
            CameraFileFormat::OpencvYaml => CameraDescription::from_opencv_yaml_str(&text, &origin),
            CameraFileFormat::OpencvJson => CameraDescription::from_opencv_json_str(&text, &origin),
        }
    }

    /// Parses and validates truthcart's TOML format; `origin` names the document in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<CameraDescription, ConfigErrors> {
        let doc = Document::parse(text, origin).map_err(ConfigErrors::new)?;
        let (keys, mut errors) = doc.deserialize_as::<TomlKeys>();
        let values = [keys.width, keys.height].map(|v| v.map(f64::from));
        let floats = [keys.fx, keys.fy, keys.cx, keys.cy];
        for ((key, meaning), value) in REQUIRED.iter().zip(values.iter().chain(floats.iter())) {
            // A key that is present with a bad value already has its error.
            if value.is_none() && !doc.has_key(key) {
                errors.push(ConfigError::MissingKey {
                    at: doc.whole(),
                    key: (*key).to_owned(),
                    meaning: (*meaning).to_owned(),
                });
            }
        }
        if !errors.is_empty() {
            return Err(ConfigErrors::new(errors));
        }
        let camera = CameraDescription {
            width: keys.width.unwrap_or_default(),
            height: keys.height.unwrap_or_default(),
            fx: keys.fx.unwrap_or_default(),
            fy: keys.fy.unwrap_or_default(),
            cx: keys.cx.unwrap_or_default(),
            cy: keys.cy.unwrap_or_default(),
            k1: keys.k1.unwrap_or_default(),
            k2: keys.k2.unwrap_or_default(),
            p1: keys.p1.unwrap_or_default(),
            p2: keys.p2.unwrap_or_default(),
            k3: keys.k3.unwrap_or_default(),
        };
        ConfigErrors::new(doc.locate_violations(camera.violations())).into_result()?;
        Ok(camera)
    }

    /// Parses and validates an OpenCV `FileStorage` YAML file (see the module documentation).
    pub fn from_opencv_yaml_str(
        text: &str,
        origin: &str,
    ) -> Result<CameraDescription, ConfigErrors> {
        // OpenCV writes the directive as `%YAML:1.0`, which is not YAML's `%YAML 1.0`: the
        // line is OpenCV's marker, not something a YAML parser accepts.
        let body = match text.trim_start().strip_prefix("%YAML") {
            Some(rest) => rest.split_once('\n').map_or("", |(_, b)| b),
            None => text,
        };
        let docs = yaml_rust2::YamlLoader::load_from_str(body).map_err(|e| {
            let skipped = text.lines().count() - body.lines().count();
            ConfigError::Syntax {
                at: Location {
                    origin: Some(origin.to_owned()),
                    line: Some(e.marker().line() + skipped),
                    column: Some(e.marker().col() + 1),
                },
                message: format!("YAML: {}", e.info()),
            }
        })?;
        let root = docs.first().map_or(Node::Other, Node::from_yaml);
        FileStorage {
            text,
            origin,
            root,
            json: false,
        }
        .camera()
    }

    /// Parses and validates an OpenCV `FileStorage` JSON file (see the module documentation).
    pub fn from_opencv_json_str(
        text: &str,
        origin: &str,
    ) -> Result<CameraDescription, ConfigErrors> {
        let value: serde_json::Value =
            serde_json::from_str(text).map_err(|e| ConfigError::Syntax {
                at: Location {
                    origin: Some(origin.to_owned()),
                    line: Some(e.line()),
                    column: Some(e.column()),
                },
                message: format!("JSON: {e}"),
            })?;
        FileStorage {
            text,
            origin,
            root: Node::from_json(&value),
            json: true,
        }
        .camera()
    }

    /// Checks the ranges on a description built in code (errors carry no line); the loaders
    /// already do this.
    pub fn validate(&self) -> Result<(), ConfigErrors> {
        let errors = self
            .violations()
            .into_iter()
            .map(|v| v.into_error(Location::default(), None))
            .collect();
        ConfigErrors::new(errors).into_result()
    }

    /// The description as truthcart's TOML, with a comment per key; it parses back to an equal
    /// description (numbers are written with all their digits).
    pub fn to_toml(&self) -> String {
        format!(
            "# truthcart camera description: pinhole intrinsics with OpenCV's radial-tangential\n\
             # distortion; pixels, the centre of the top-left pixel at (0, 0).\n\
             width = {}   # image width, pixels\n\
             height = {}   # image height, pixels\n\
             fx = {:?}   # focal length along x, pixels\n\
             fy = {:?}   # focal length along y, pixels\n\
             cx = {:?}   # principal point x, pixels\n\
             cy = {:?}   # principal point y, pixels\n\
             k1 = {:?}   # radial distortion\n\
             k2 = {:?}\n\
             p1 = {:?}   # tangential distortion\n\
             p2 = {:?}\n\
             k3 = {:?}   # radial distortion, sixth order\n",
            self.width,
            self.height,
            self.fx,
            self.fy,
            self.cx,
            self.cy,
            self.k1,
            self.k2,
            self.p1,
            self.p2,
            self.k3
        )
    }

    /// Distortion coefficients in OpenCV order `[k1, k2, p1, p2, k3]`.
    pub fn distortion(&self) -> [f64; 5] {
        [self.k1, self.k2, self.p1, self.p2, self.k3]
    }

    /// The horizontal field of view of the undistorted pinhole, degrees.
    pub fn horizontal_fov_deg(&self) -> f64 {
        let w = f64::from(self.width);
        (((self.cx + 0.5) / self.fx).atan() + ((w - 0.5 - self.cx) / self.fx).atan()).to_degrees()
    }

    fn violations(&self) -> Vec<Violation> {
        let mut c = Checks::default();
        c.range("width", self.width, 1, MAX_SIDE_PX);
        c.range("height", self.height, 1, MAX_SIDE_PX);
        c.range("fx", self.fx, 1e-3, MAX_FOCAL_PX);
        c.range("fy", self.fy, 1e-3, MAX_FOCAL_PX);
        // The principal point may sit anywhere on the sensor, edges included.
        c.range("cx", self.cx, -0.5, f64::from(self.width) - 0.5);
        c.range("cy", self.cy, -0.5, f64::from(self.height) - 0.5);
        for (key, v) in ["k1", "k2", "p1", "p2", "k3"]
            .into_iter()
            .zip(self.distortion())
        {
            c.range(key, v, -MAX_DISTORTION, MAX_DISTORTION);
        }
        c.violations
    }
}

/// A `FileStorage` tree, from either YAML or JSON: only what a calibration file needs.
#[derive(Debug, Clone, PartialEq)]
enum Node {
    Number(f64),
    Text(String),
    Map(Vec<(String, Node)>),
    List(Vec<Node>),
    Other,
}

impl Node {
    fn from_yaml(y: &yaml_rust2::Yaml) -> Node {
        use yaml_rust2::Yaml;
        match y {
            Yaml::Integer(i) => Node::Number(*i as f64),
            // OpenCV writes whole numbers as `1.` and `0.`, which Rust's float parser takes.
            Yaml::Real(s) => s.parse().map_or(Node::Text(s.clone()), Node::Number),
            Yaml::String(s) => Node::Text(s.clone()),
            Yaml::Array(a) => Node::List(a.iter().map(Node::from_yaml).collect()),
            Yaml::Hash(h) => Node::Map(
                h.iter()
                    .filter_map(|(k, v)| Some((k.as_str()?.to_owned(), Node::from_yaml(v))))
                    .collect(),
            ),
            _ => Node::Other,
        }
    }

    fn from_json(v: &serde_json::Value) -> Node {
        use serde_json::Value;
        match v {
            Value::Number(n) => n.as_f64().map_or(Node::Other, Node::Number),
            Value::String(s) => Node::Text(s.clone()),
            Value::Array(a) => Node::List(a.iter().map(Node::from_json).collect()),
            Value::Object(o) => Node::Map(
                o.iter()
                    .map(|(k, v)| (k.clone(), Node::from_json(v)))
                    .collect(),
            ),
            _ => Node::Other,
        }
    }

    fn get(&self, key: &str) -> Option<&Node> {
        match self {
            Node::Map(m) => m.iter().find(|(k, _)| k == key).map(|(_, v)| v),
            _ => None,
        }
    }

    fn kind(&self) -> &'static str {
        match self {
            Node::Number(_) => "a number",
            Node::Text(_) => "a string",
            Node::Map(_) => "a map",
            Node::List(_) => "a list",
            Node::Other => "something else",
        }
    }
}

/// A parsed `FileStorage` document and its text (for the lines of errors).
struct FileStorage<'a> {
    text: &'a str,
    origin: &'a str,
    root: Node,
    json: bool,
}

impl FileStorage<'_> {
    fn camera(&self) -> Result<CameraDescription, ConfigErrors> {
        let mut errors = Vec::new();
        let width = self.size("image_width", "image width, pixels", &mut errors);
        let height = self.size("image_height", "image height, pixels", &mut errors);
        let k = self.matrix("camera_matrix", "the 3x3 camera matrix", &[9], &mut errors);
        let d = self.matrix(
            "distortion_coefficients",
            "k1 k2 p1 p2 [k3 ...]",
            &[4, 5, 8, 12, 14],
            &mut errors,
        );
        if let Some(k) = &k {
            let skew_ok = k[1].abs() <= 1e-9 * k[0].abs().max(1.0);
            let last_row_ok = k[3] == 0.0 && k[6] == 0.0 && k[7] == 0.0 && k[8] == 1.0;
            if !skew_ok || !last_row_ok {
                errors.push(self.invalid(
                    "camera_matrix",
                    format!("expected [fx, 0, cx, 0, fy, cy, 0, 0, 1] (no skew), found {k:?}"),
                ));
            }
        }
        if let Some(d) = &d {
            if d.iter().skip(5).any(|v| *v != 0.0) {
                errors.push(self.invalid(
                    "distortion_coefficients",
                    format!(
                        "coefficients past the fifth (k4 k5 k6 s1..s4 tx ty) must be 0: \
                         truthcart's lens model is k1 k2 p1 p2 k3; found {d:?}"
                    ),
                ));
            }
        }
        if !errors.is_empty() {
            return Err(ConfigErrors::new(errors));
        }
        let (Some(width), Some(height), Some(k), Some(d)) = (width, height, k, d) else {
            // Each None pushed an error above.
            return Err(ConfigErrors::new(errors));
        };
        let at = |i: usize| d.get(i).copied().unwrap_or(0.0);
        let camera = CameraDescription {
            width,
            height,
            fx: k[0],
            fy: k[4],
            cx: k[2],
            cy: k[5],
            k1: at(0),
            k2: at(1),
            p1: at(2),
            p2: at(3),
            k3: at(4),
        };
        let errors: Vec<ConfigError> = camera
            .violations()
            .into_iter()
            .map(|v| {
                let key = match v.key.as_str() {
                    "width" => "image_width",
                    "height" => "image_height",
                    "fx" | "fy" | "cx" | "cy" => "camera_matrix",
                    _ => "distortion_coefficients",
                };
                let value = v.value.clone();
                v.into_error(self.at(key), Some(value))
            })
            .collect();
        ConfigErrors::new(errors).into_result()?;
        Ok(camera)
    }

    /// Where `key` is written: the first line that starts with it.
    fn at(&self, key: &str) -> Location {
        let line = self.text.lines().position(|l| {
            let l = l.trim_start();
            if self.json {
                l.starts_with(&format!("\"{key}\""))
            } else {
                l.strip_prefix(key)
                    .is_some_and(|rest| rest.trim_start().starts_with(':'))
            }
        });
        Location {
            origin: Some(self.origin.to_owned()),
            line: line.map(|l| l + 1),
            column: None,
        }
    }

    fn invalid(&self, key: &str, message: String) -> ConfigError {
        ConfigError::InvalidValue {
            at: self.at(key),
            key: key.to_owned(),
            message,
        }
    }

    fn missing(&self, key: &str, meaning: &str) -> ConfigError {
        ConfigError::MissingKey {
            at: Location {
                origin: Some(self.origin.to_owned()),
                line: None,
                column: None,
            },
            key: key.to_owned(),
            meaning: meaning.to_owned(),
        }
    }

    fn size(&self, key: &str, meaning: &str, errors: &mut Vec<ConfigError>) -> Option<u32> {
        match self.root.get(key) {
            None => errors.push(self.missing(key, meaning)),
            Some(Node::Number(v))
                if v.fract() == 0.0 && *v >= 1.0 && *v <= f64::from(MAX_SIDE_PX) =>
            {
                return Some(*v as u32)
            }
            Some(n) => errors.push(self.invalid(
                key,
                format!("expected a whole number of pixels 1..={MAX_SIDE_PX}, found {n:?}"),
            )),
        }
        None
    }

    /// The `data` of an `opencv-matrix` under `key` with one of the `sizes` (rows x cols).
    fn matrix(
        &self,
        key: &str,
        meaning: &str,
        sizes: &[usize],
        errors: &mut Vec<ConfigError>,
    ) -> Option<Vec<f64>> {
        let Some(node) = self.root.get(key) else {
            errors.push(self.missing(key, meaning));
            return None;
        };
        let dim = |name: &str| match node.get(name) {
            Some(Node::Number(v)) if v.fract() == 0.0 && *v >= 0.0 => Some(*v as usize),
            _ => None,
        };
        let data: Option<Vec<f64>> = match node.get("data") {
            Some(Node::List(items)) => items
                .iter()
                .map(|n| match n {
                    Node::Number(v) => Some(*v),
                    _ => None,
                })
                .collect(),
            _ => None,
        };
        let (Some(rows), Some(cols), Some(data)) = (dim("rows"), dim("cols"), data) else {
            errors.push(self.invalid(
                key,
                format!(
                    "expected an opencv-matrix (rows, cols, dt, data: a list of numbers), found {}",
                    node.kind()
                ),
            ));
            return None;
        };
        if rows * cols != data.len() || !sizes.contains(&data.len()) {
            errors.push(self.invalid(
                key,
                format!(
                    "{rows}x{cols} with {} values; expected {meaning} ({} values)",
                    data.len(),
                    sizes
                        .iter()
                        .map(usize::to_string)
                        .collect::<Vec<_>>()
                        .join(" or ")
                ),
            ));
            return None;
        }
        Some(data)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Written by OpenCV 4.6's `cv::FileStorage` (python3-opencv 4.6.0, Debian 12) with the
    /// keys of OpenCV's calibration sample.
    const OPENCV_YAML: &str = include_str!("../tests/data/opencv_4.6_calibration.yml");
    const OPENCV_JSON: &str = include_str!("../tests/data/opencv_4.6_calibration.json");

    fn phone() -> CameraDescription {
        CameraDescription {
            width: 1920,
            height: 1080,
            fx: 1450.0,
            fy: 1451.25,
            cx: 959.5,
            cy: 539.5,
            k1: 0.05,
            k2: -0.02,
            p1: 0.001,
            p2: -0.0005,
            k3: 0.0,
        }
    }

    fn toml_errors(text: &str) -> Vec<String> {
        match CameraDescription::from_toml_str(text, "cam.toml") {
            Ok(c) => panic!("expected errors, parsed {c:?}"),
            Err(e) => e.iter().map(|e| e.to_string()).collect(),
        }
    }

    #[test]
    fn toml_round_trips_and_distortion_defaults_to_zero() {
        let c = phone();
        let text = c.to_toml();
        assert_eq!(
            CameraDescription::from_toml_str(&text, "cam.toml").unwrap(),
            c
        );
        let bare = "width = 640\nheight = 480\nfx = 500\nfy = 500.5\ncx = 319.5\ncy = 239.5\n";
        let b = CameraDescription::from_toml_str(bare, "cam.toml").unwrap();
        assert_eq!(b.distortion(), [0.0; 5]);
        assert_eq!((b.width, b.height, b.fx, b.fy), (640, 480, 500.0, 500.5));
        assert!(
            (b.horizontal_fov_deg() - 2.0 * (320.0f64 / 500.0).atan().to_degrees()).abs() < 1e-9
        );
    }

    #[test]
    fn missing_unknown_and_bad_keys_are_named_with_their_line() {
        let e = toml_errors("width = 640\nheight = 480\nfx = 500\ncx = 319.5\ncy = 239.5\n");
        assert_eq!(
            e,
            ["cam.toml: missing key `fy` (focal length along y, pixels)"]
        );
        let e = toml_errors(
            "width = 640\nheight = 480\nfx = 500\nfy = 500\ncx = 319.5\ncy = 239.5\nk4 = 0.1\n",
        );
        assert_eq!(e.len(), 1, "{e:?}");
        assert!(
            e[0].starts_with("cam.toml:7:1: unknown key `k4` at the top level"),
            "{e:?}"
        );
        let e =
            toml_errors("width = -640\nheight = 480\nfx = \"500\"\nfy = 500\ncx = 1.0\ncy = 2.0\n");
        assert_eq!(e.len(), 2, "{e:?}");
        assert!(
            e[0].starts_with("cam.toml:1:9: width: ") && e[0].contains("integer"),
            "{e:?}"
        );
        assert!(
            e[1].starts_with("cam.toml:3:6: fx: ") && e[1].contains("number"),
            "{e:?}"
        );
        let e = toml_errors("width = 640\nheight = 480\nfx = 0\nfy = 500\ncx = 700\ncy = 239.5\n");
        assert_eq!(
            e,
            [
                "cam.toml:3: fx = 0 is out of range 0.001..=1000000",
                "cam.toml:5: cx = 700 is out of range -0.5..=639.5",
            ]
        );
        let e = toml_errors("width = 640\nheight = \n");
        assert!(
            e[0].starts_with("cam.toml:2:") && e[0].contains("TOML syntax error"),
            "{e:?}"
        );
    }

    #[test]
    fn opencv_yaml_and_json_as_opencv_writes_them() {
        for (text, origin) in [(OPENCV_YAML, "cal.yml"), (OPENCV_JSON, "cal.json")] {
            let c = match CameraFileFormat::detect(Path::new(origin), text) {
                CameraFileFormat::OpencvYaml => {
                    CameraDescription::from_opencv_yaml_str(text, origin)
                }
                CameraFileFormat::OpencvJson => {
                    CameraDescription::from_opencv_json_str(text, origin)
                }
                CameraFileFormat::Toml => panic!("{origin} detected as TOML"),
            }
            .unwrap_or_else(|e| panic!("{origin}: {e}"));
            assert_eq!(c, phone(), "{origin}");
        }
        // By content when the extension says nothing.
        assert_eq!(
            CameraFileFormat::detect(Path::new("cal.txt"), OPENCV_YAML),
            CameraFileFormat::OpencvYaml
        );
        assert_eq!(
            CameraFileFormat::detect(Path::new("cal"), OPENCV_JSON),
            CameraFileFormat::OpencvJson
        );
        assert_eq!(
            CameraFileFormat::detect(Path::new("cam"), &phone().to_toml()),
            CameraFileFormat::Toml
        );
    }

    #[test]
    fn opencv_files_with_missing_or_bad_matrices_name_key_and_line() {
        let no_width = OPENCV_YAML.replace("image_width: 1920\n", "");
        let e = CameraDescription::from_opencv_yaml_str(&no_width, "cal.yml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "cal.yml: missing key `image_width` (image width, pixels)"
        );
        let short = OPENCV_JSON.replace("\"rows\": 3,", "\"rows\": 2,");
        let e = CameraDescription::from_opencv_json_str(&short, "cal.json")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cal.json:11: camera_matrix: 2x3 with 9 values"),
            "{e}"
        );
        let rational = OPENCV_YAML
            .replace(
                "-5.0000000000000001e-04, 0. ]",
                "-5.0000000000000001e-04, 0., 0.1, 0., 0. ]",
            )
            .replace("rows: 5\n", "rows: 8\n");
        let e = CameraDescription::from_opencv_yaml_str(&rational, "cal.yml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cal.yml:18: distortion_coefficients: coefficients past the fifth"),
            "{e}"
        );
        let broken = &OPENCV_JSON[..OPENCV_JSON.len() / 2];
        let e = CameraDescription::from_opencv_json_str(broken, "cal.json")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("cal.json:") && e.contains("JSON"), "{e}");
        let zero_fx = OPENCV_YAML.replace("data: [ 1450.,", "data: [ 0.,");
        let e = CameraDescription::from_opencv_yaml_str(&zero_fx, "cal.yml")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "cal.yml:12: fx = 0 is out of range 0.001..=1000000");
    }

    #[test]
    fn load_reads_files_and_reports_unreadable_ones() {
        let dir = tempfile::tempdir().unwrap();
        let yml = dir.path().join("cal.yml");
        std::fs::write(&yml, OPENCV_YAML).unwrap();
        assert_eq!(CameraDescription::load(&yml).unwrap(), phone());
        let toml = dir.path().join("cam.toml");
        std::fs::write(&toml, phone().to_toml()).unwrap();
        assert_eq!(CameraDescription::load(&toml).unwrap(), phone());
        let e = CameraDescription::load(dir.path().join("none.toml"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("cannot read camera description "), "{e}");
    }
}
