//! `truthcart markers`: ArUco markers in images.

use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Subcommand;
use fusion::markers::{DetectedMarker, Dictionary, MarkerDetector};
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
        /// The marker dictionary: 4x4_50 ... 7x7_1000.
        #[arg(long, default_value_t = Dictionary::default())]
        dictionary: Dictionary,
        /// Print `{"markers":[{"id":N,"corners":[[x,y],[x,y],[x,y],[x,y]]}]}` instead.
        #[arg(long)]
        json: bool,
    },
}

/// Runs a `truthcart markers` subcommand.
pub fn run(cmd: MarkersCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        MarkersCommand::Detect {
            image,
            dictionary,
            json,
        } => detect(&image, dictionary, json),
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

fn detect(path: &Path, dictionary: Dictionary, json: bool) -> anyhow::Result<ExitCode> {
    let image = read_gray(path)?;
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
