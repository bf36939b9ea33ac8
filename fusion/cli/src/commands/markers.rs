//! `truthcart markers`: ArUco markers in images.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Subcommand;
use config::ArucoDictionary;
use fusion::camera::{Intrinsics, Rectifier};
use fusion::markers::{DetectedMarker, MarkerDetector};
use opencv::imgcodecs;
use opencv::prelude::*;
use serde::Serialize;

/// `truthcart markers ...`
#[derive(Debug, Subcommand)]
pub enum MarkersCommand {
    /// Detect ArUco markers in an image: ids and sub-pixel corners.
    ///
    /// Prints one line per marker, sorted by id: `id x0,y0 x1,y1 x2,y2 x3,y3`, the outer
    /// corners in pixels (OpenCV convention: pixel centres at integers) in the order top-left,
    /// top-right, bottom-right, bottom-left of the marker as printed, to 0.001 px.
    Detect {
        /// The image (any format OpenCV reads: PNG, JPEG, ...).
        image: PathBuf,
        /// The marker dictionary: 4x4_50 ... 7x7_1000 or aruco_original (the names of the
        /// configuration's markers.dictionary).
        #[arg(long, default_value_t = ArucoDictionary::default())]
        dictionary: ArucoDictionary,
        /// The camera's intrinsics: a TOML file with `fx`, `fy`, `cx`, `cy` and optionally
        /// `k1`, `k2`, `p1`, `p2`, `k3` (OpenCV's plumb-bob model; the keys of a
        /// `[camera.sensors.sN]` table), for the image's size. The image is rectified first
        /// (same camera matrix, distortion removed) and the corners are in the rectified
        /// image, the one bearings are computed in.
        #[arg(long)]
        intrinsics: Option<PathBuf>,
        /// Print `{"markers":[{"id":N,"corners":[[x,y],[x,y],[x,y],[x,y]]}]}` instead.
        #[arg(long)]
        json: bool,
    },
}

/// `--intrinsics FILE`: a pinhole camera with plumb-bob distortion.
#[derive(Debug, serde::Deserialize)]
#[serde(deny_unknown_fields)]
struct IntrinsicsFile {
    fx: f64,
    fy: f64,
    cx: f64,
    cy: f64,
    #[serde(default)]
    k1: f64,
    #[serde(default)]
    k2: f64,
    #[serde(default)]
    p1: f64,
    #[serde(default)]
    p2: f64,
    #[serde(default)]
    k3: f64,
    /// Accepted (a sensor table carries them) but the image's own size is what is used.
    #[serde(default)]
    width: Option<u32>,
    #[serde(default)]
    height: Option<u32>,
}

fn read_intrinsics(path: &Path, width: u32, height: u32) -> anyhow::Result<Intrinsics> {
    let text = std::fs::read_to_string(path)
        .with_context(|| format!("cannot read intrinsics {}", path.display()))?;
    let f: IntrinsicsFile =
        toml::from_str(&text).map_err(|e| anyhow::anyhow!("intrinsics {}: {e}", path.display()))?;
    for (k, v) in [("fx", f.fx), ("fy", f.fy)] {
        if !(v.is_finite() && v > 0.0) {
            bail!(
                "intrinsics {}: {k} = {v} is not a focal length in pixels",
                path.display()
            );
        }
    }
    if let (Some(w), Some(h)) = (f.width, f.height) {
        if (w, h) != (width, height) {
            bail!(
                "intrinsics {} are for {w}x{h} images, the image is {width}x{height}",
                path.display()
            );
        }
    }
    Ok(Intrinsics {
        width,
        height,
        fx: f.fx,
        fy: f.fy,
        cx: f.cx,
        cy: f.cy,
        distortion: [f.k1, f.k2, f.p1, f.p2, f.k3],
    })
}

/// Runs a `truthcart markers` subcommand.
pub fn run(cmd: MarkersCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        MarkersCommand::Detect {
            image,
            dictionary,
            intrinsics,
            json,
        } => detect(&image, dictionary, intrinsics.as_deref(), json),
    }
}

#[derive(Serialize)]
struct JsonReport {
    markers: Vec<JsonMarker>,
}

#[derive(Serialize)]
struct JsonMarker {
    id: u32,
    corners: [[f64; 2]; 4],
}

fn detect(
    path: &Path,
    dictionary: ArucoDictionary,
    intrinsics: Option<&Path>,
    json: bool,
) -> anyhow::Result<ExitCode> {
    let mut image = read_gray(path)?;
    if let Some(file) = intrinsics {
        let lens = read_intrinsics(file, image.cols() as u32, image.rows() as u32)?;
        let rectifier = Rectifier::new(&lens, None)?;
        let mut rectified = Mat::default();
        rectifier.rectify(&image, &mut rectified)?;
        image = rectified;
    }
    let mut detector = MarkerDetector::new(dictionary)?;
    let markers = detector
        .detect(&image)
        .with_context(|| format!("cannot detect markers in {}", path.display()))?;

    let mut out = BufWriter::new(std::io::stdout().lock());
    if json {
        let report = JsonReport {
            markers: markers
                .iter()
                .map(|m| JsonMarker {
                    id: m.id,
                    corners: m.corners.map(|p| p.map(round_px)),
                })
                .collect(),
        };
        serde_json::to_writer(&mut out, &report)?;
        writeln!(out)?;
    } else {
        for m in &markers {
            writeln!(out, "{}", text_line(m))?;
        }
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

/// Reads `path` as 8-bit gray (the detector works on gray; decoding straight to it saves a
/// conversion). OpenCV's `imread` says nothing about why it fails, so a file that cannot be
/// opened is reported by the OS first.
fn read_gray(path: &Path) -> anyhow::Result<Mat> {
    std::fs::File::open(path).with_context(|| format!("cannot open image {}", path.display()))?;
    let Some(name) = path.to_str() else {
        bail!(
            "cannot read image {}: OpenCV needs a UTF-8 path",
            path.display()
        );
    };
    let image = imgcodecs::imread(name, imgcodecs::IMREAD_GRAYSCALE)
        .with_context(|| format!("cannot read image {}", path.display()))?;
    if image.empty() {
        bail!(
            "cannot read image {}: not an image format OpenCV can decode, or a damaged file",
            path.display()
        );
    }
    Ok(image)
}

/// Corner coordinates to a thousandth of a pixel: the detector's single-precision corners
/// hold no more, and the output stays short and stable.
fn round_px(v: f64) -> f64 {
    let r = (v * 1000.0).round() / 1000.0;
    // No "-0" in the output.
    if r == 0.0 {
        0.0
    } else {
        r
    }
}

fn text_line(m: &DetectedMarker) -> String {
    let mut line = m.id.to_string();
    for [x, y] in m.corners {
        line.push_str(&format!(" {:.3},{:.3}", round_px(x), round_px(y)));
    }
    line
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_text_line_is_the_id_and_four_corners() {
        let m = DetectedMarker {
            id: 7,
            corners: [[1.0, 2.0], [3.25, -0.0001], [5.0, 6.0], [7.0004, 8.9996]],
        };
        assert_eq!(
            text_line(&m),
            "7 1.000,2.000 3.250,0.000 5.000,6.000 7.000,9.000"
        );
    }

    #[test]
    fn the_json_has_exactly_the_documented_shape() {
        let report = JsonReport {
            markers: vec![JsonMarker {
                id: 3,
                corners: [[1.5, 2.0], [3.0, 4.0], [5.0, 6.0], [7.0, 8.0]],
            }],
        };
        assert_eq!(
            serde_json::to_string(&report).unwrap(),
            r#"{"markers":[{"id":3,"corners":[[1.5,2.0],[3.0,4.0],[5.0,6.0],[7.0,8.0]]}]}"#
        );
    }
}
