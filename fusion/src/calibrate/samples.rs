//! Where calibration pairs come from: a `distance_m,area_px` CSV, or a directory of marker
//! images listed with their distances in an `image,distance_m` CSV (what `truthcart sim
//! marker-range` writes), measured here with the marker detector.

use std::path::{Path, PathBuf};

use config::ArucoDictionary;
use opencv::imgcodecs;
use opencv::prelude::*;

use super::RangeSample;
use crate::markers::{MarkerDetector, MarkerError};

/// A sample file that cannot be read or parsed.
#[derive(Debug, thiserror::Error)]
pub enum SampleError {
    /// The file cannot be read.
    #[error("cannot read {path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// Why.
        #[source]
        source: std::io::Error,
    },
    /// The header lacks a column this reader needs.
    #[error("{origin}:{line}: header {header:?} has no `{column}` column (expected {expected})")]
    MissingColumn {
        /// The file.
        origin: String,
        /// 1-based line number of the header.
        line: usize,
        /// The header as written.
        header: String,
        /// The missing column.
        column: &'static str,
        /// The header this reader expects.
        expected: &'static str,
    },
    /// The file has no header line.
    #[error("{origin}: empty file (expected a header line {expected})")]
    Empty {
        /// The file.
        origin: String,
        /// The header this reader expects.
        expected: &'static str,
    },
    /// A data line is malformed.
    #[error("{origin}:{line}: {problem} in {text:?}")]
    BadLine {
        /// The file.
        origin: String,
        /// 1-based line number.
        line: usize,
        /// The line as written.
        text: String,
        /// What is wrong with it.
        problem: String,
    },
    /// An image cannot be decoded.
    #[error("cannot read image {path}: {reason}")]
    Image {
        /// The image.
        path: PathBuf,
        /// Why.
        reason: String,
    },
    /// The marker detector failed (not: found nothing).
    #[error("detecting markers in {path}: {source}")]
    Detect {
        /// The image.
        path: PathBuf,
        /// The detector's error.
        #[source]
        source: MarkerError,
    },
}

/// A CSV with a header line naming its columns; blank lines and `#` comments are skipped.
struct Table<'a> {
    origin: &'a str,
    header_line: usize,
    columns: Vec<&'a str>,
    rows: Vec<(usize, &'a str)>,
}

impl<'a> Table<'a> {
    fn parse(text: &'a str, origin: &'a str, expected: &'static str) -> Result<Self, SampleError> {
        let mut lines = text
            .lines()
            .enumerate()
            .map(|(i, l)| (i + 1, l.trim()))
            .filter(|(_, l)| !l.is_empty() && !l.starts_with('#'));
        let (header_line, header) = lines.next().ok_or_else(|| SampleError::Empty {
            origin: origin.to_string(),
            expected,
        })?;
        Ok(Table {
            origin,
            header_line,
            columns: header.split(',').map(str::trim).collect(),
            rows: lines.collect(),
        })
    }

    fn column(&self, name: &'static str, expected: &'static str) -> Result<usize, SampleError> {
        self.columns
            .iter()
            .position(|c| *c == name)
            .ok_or_else(|| SampleError::MissingColumn {
                origin: self.origin.to_string(),
                line: self.header_line,
                header: self.columns.join(","),
                column: name,
                expected,
            })
    }

    fn bad(&self, line: usize, text: &str, problem: String) -> SampleError {
        SampleError::BadLine {
            origin: self.origin.to_string(),
            line,
            text: text.to_string(),
            problem,
        }
    }

    /// The fields of one row, checked for the header's column count.
    fn fields(&self, line: usize, text: &'a str) -> Result<Vec<&'a str>, SampleError> {
        let fields: Vec<&str> = text.split(',').map(str::trim).collect();
        if fields.len() != self.columns.len() {
            return Err(self.bad(
                line,
                text,
                format!(
                    "{} fields where the header has {}",
                    fields.len(),
                    self.columns.len()
                ),
            ));
        }
        Ok(fields)
    }

    fn number(&self, line: usize, text: &str, field: &str, name: &str) -> Result<f64, SampleError> {
        match field.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.bad(
                line,
                text,
                format!("{name} {field:?} is not a finite number"),
            )),
        }
    }
}

const RANGE_HEADER: &str = "distance_m,area_px";
const IMAGES_HEADER: &str = "image,distance_m";

/// Parses a `distance_m,area_px` CSV (columns found by name; others ignored); `origin`
/// names the text in errors.
pub fn parse_range_csv(text: &str, origin: &str) -> Result<Vec<RangeSample>, SampleError> {
    let table = Table::parse(text, origin, RANGE_HEADER)?;
    let d_col = table.column("distance_m", RANGE_HEADER)?;
    let a_col = table.column("area_px", RANGE_HEADER)?;
    let mut samples = Vec::with_capacity(table.rows.len());
    for &(line, text) in &table.rows {
        let fields = table.fields(line, text)?;
        let distance_m = table.number(line, text, fields[d_col], "distance_m")?;
        let area_px = table.number(line, text, fields[a_col], "area_px")?;
        if distance_m <= 0.0 {
            return Err(table.bad(
                line,
                text,
                format!("distance_m {distance_m} is not positive"),
            ));
        }
        if area_px < 0.0 {
            return Err(table.bad(line, text, format!("area_px {area_px} is negative")));
        }
        samples.push(RangeSample {
            distance_m,
            area_px,
        });
    }
    Ok(samples)
}

/// Reads a `distance_m,area_px` CSV file.
pub fn read_range_csv(path: &Path) -> Result<Vec<RangeSample>, SampleError> {
    let text = read_text(path)?;
    parse_range_csv(&text, &path.display().to_string())
}

/// One listed image and the distance it was taken at.
#[derive(Debug, Clone, PartialEq)]
pub struct ListedImage {
    /// The image file, as listed (relative to the list's directory unless absolute).
    pub image: PathBuf,
    /// Its distance, metres.
    pub distance_m: f64,
}

/// Parses an `image,distance_m` CSV.
pub fn parse_image_list(text: &str, origin: &str) -> Result<Vec<ListedImage>, SampleError> {
    let table = Table::parse(text, origin, IMAGES_HEADER)?;
    let i_col = table.column("image", IMAGES_HEADER)?;
    let d_col = table.column("distance_m", IMAGES_HEADER)?;
    let mut images = Vec::with_capacity(table.rows.len());
    for &(line, text) in &table.rows {
        let fields = table.fields(line, text)?;
        if fields[i_col].is_empty() {
            return Err(table.bad(line, text, "empty image name".to_string()));
        }
        let distance_m = table.number(line, text, fields[d_col], "distance_m")?;
        if distance_m <= 0.0 {
            return Err(table.bad(
                line,
                text,
                format!("distance_m {distance_m} is not positive"),
            ));
        }
        images.push(ListedImage {
            image: PathBuf::from(fields[i_col]),
            distance_m,
        });
    }
    Ok(images)
}

/// The name of the image list in a marker-range directory.
pub const IMAGE_LIST: &str = "images.csv";

/// Reads `DIR/images.csv`, with image paths resolved against `DIR`.
pub fn read_image_list(dir: &Path) -> Result<Vec<ListedImage>, SampleError> {
    let path = dir.join(IMAGE_LIST);
    let text = read_text(&path)?;
    let mut images = parse_image_list(&text, &path.display().to_string())?;
    for listed in &mut images {
        listed.image = dir.join(&listed.image);
    }
    Ok(images)
}

/// An image that gave no sample, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct SkippedImage {
    /// The image.
    pub image: PathBuf,
    /// Its listed distance, metres.
    pub distance_m: f64,
    /// Why it was skipped.
    pub reason: String,
}

/// Samples measured from a directory of marker images.
#[derive(Debug, Clone, PartialEq)]
pub struct ImageSamples {
    /// One per image with a usable detection, in list order.
    pub samples: Vec<RangeSample>,
    /// The images without one.
    pub skipped: Vec<SkippedImage>,
}

/// Detects the marker in every image listed in `DIR/images.csv` and pairs its area with the
/// listed distance. `id`: the marker to use; `None` = the only marker in the image (an image
/// with several is skipped, since which one was at the distance is unknown).
pub fn samples_from_images(
    dir: &Path,
    dictionary: ArucoDictionary,
    id: Option<u32>,
) -> Result<ImageSamples, SampleError> {
    let listed = read_image_list(dir)?;
    let mut detector = MarkerDetector::new(dictionary).map_err(|source| SampleError::Detect {
        path: dir.to_path_buf(),
        source,
    })?;
    let mut out = ImageSamples {
        samples: Vec::new(),
        skipped: Vec::new(),
    };
    for ListedImage { image, distance_m } in listed {
        let bgr = read_image(&image)?;
        let markers = detector
            .detect(&bgr)
            .map_err(|source| SampleError::Detect {
                path: image.clone(),
                source,
            })?;
        let chosen = match id {
            Some(id) => markers.iter().find(|m| m.id == id).ok_or_else(|| {
                if markers.is_empty() {
                    "no marker detected".to_string()
                } else {
                    format!(
                        "marker {id} not detected (found {:?})",
                        markers.iter().map(|m| m.id).collect::<Vec<_>>()
                    )
                }
            }),
            None => match markers.as_slice() {
                [m] => Ok(m),
                [] => Err("no marker detected".to_string()),
                several => Err(format!(
                    "{} markers detected ({:?}); choose one with --id",
                    several.len(),
                    several.iter().map(|m| m.id).collect::<Vec<_>>()
                )),
            },
        };
        match chosen {
            Ok(m) => out.samples.push(RangeSample {
                distance_m,
                area_px: m.area_px(),
            }),
            Err(reason) => out.skipped.push(SkippedImage {
                image,
                distance_m,
                reason,
            }),
        }
    }
    Ok(out)
}

fn read_text(path: &Path) -> Result<String, SampleError> {
    std::fs::read_to_string(path).map_err(|source| SampleError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// Reads `path` as 8-bit BGR, the detector turning it to gray as it does for the
/// simulator's in-memory images: decoding straight to gray (libpng's own weights) moves the
/// refined corners enough to change an area by a few tenths of a percent. OpenCV's `imread`
/// does not say why it fails, so the file is opened first for the OS's reason.
fn read_image(path: &Path) -> Result<Mat, SampleError> {
    let image_error = |reason: String| SampleError::Image {
        path: path.to_path_buf(),
        reason,
    };
    std::fs::File::open(path).map_err(|e| image_error(e.to_string()))?;
    let name = path
        .to_str()
        .ok_or_else(|| image_error("OpenCV needs a UTF-8 path".to_string()))?;
    let image =
        imgcodecs::imread(name, imgcodecs::IMREAD_COLOR).map_err(|e| image_error(e.to_string()))?;
    if image.empty() {
        return Err(image_error(
            "not an image format OpenCV can decode, or a damaged file".to_string(),
        ));
    }
    Ok(image)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bad_line_is_named_by_its_number() {
        let text = "distance_m,area_px\n0.5,1000\n\n1.0,abc\n";
        let err = parse_range_csv(text, "r.csv").unwrap_err().to_string();
        assert!(err.starts_with("r.csv:4: area_px \"abc\""), "{err}");
        let err = parse_range_csv("distance_m,area_px\n0.5\n", "r.csv")
            .unwrap_err()
            .to_string();
        assert!(err.starts_with("r.csv:2: 1 fields"), "{err}");
        let err = parse_range_csv("distance,area_px\n", "r.csv")
            .unwrap_err()
            .to_string();
        assert!(err.contains("no `distance_m` column"), "{err}");
    }

    #[test]
    fn columns_are_found_by_name() {
        let s = parse_range_csv("# comment\narea_px,distance_m\n1000,0.5\n", "r").unwrap();
        assert_eq!(
            s,
            vec![RangeSample {
                distance_m: 0.5,
                area_px: 1000.0
            }]
        );
        let l = parse_image_list("image,distance_m\nd0.500m.png,0.5\n", "i").unwrap();
        assert_eq!(l[0].image, PathBuf::from("d0.500m.png"));
    }
}
