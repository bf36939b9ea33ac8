//! Camera intrinsics calibration: photos of a chessboard or ChArUco board in a directory give
//! a camera's pinhole intrinsics and OpenCV's `k1 k2 p1 p2 k3` distortion
//! ([`hal::intrinsics::Intrinsics`], the one lens model, written as a camera description
//! file), each with its standard deviation, by OpenCV's `calibrateCameraExtended`.
//!
//! A stage with files in and a result out ([`calibrate_images`]):
//!
//! 1. the images of the directory in file-name order (png, jpg, jpeg, bmp, tif, tiff), read
//!    as 8-bit gray; every one must have the first one's size (a photo from another camera or
//!    setting is an error naming the file, since it would not be the same calibration);
//! 2. the board found in each ([`detect`]); images without it are kept in
//!    [`IntrinsicsCalibration::rejected`] with the reason;
//! 3. one least-squares fit of all nine lens parameters and every view's pose
//!    (`calibrateCameraExtended`, no flags), with the RMS reprojection error over all corners
//!    and per view, and the standard deviations of the intrinsics from the fit's covariance.
//!
//! [`report`] prints the result as a table or as the JSON of `truthcart calibrate intrinsics
//! --json`.

pub mod board;
pub mod detect;
pub mod report;

use std::path::{Path, PathBuf};

use hal::intrinsics::Intrinsics;
use opencv::calib3d;
use opencv::core::{Mat, Point2f, Point3f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;

pub use board::{BoardSpec, BoardSpecError};
pub use detect::{
    charuco_refine_window_px, refine_window_px, BoardDetector, BoardView, Detection, Miss,
};

/// File extensions read as images (compared without case).
pub const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];

/// Why a directory could not be calibrated.
#[derive(Debug, thiserror::Error)]
pub enum IntrinsicsError {
    /// The directory cannot be listed.
    #[error("cannot list {}: {source}", dir.display())]
    ReadDir {
        /// The directory.
        dir: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// The directory holds no image file.
    #[error("{}: no images ({}) to calibrate from", dir.display(), IMAGE_EXTENSIONS.join(", "))]
    NoImages {
        /// The directory.
        dir: PathBuf,
    },
    /// An image is not the size of the first one.
    #[error(
        "{}: {width}x{height}, but {} is {first_width}x{first_height}: every image must come \
         from the same camera at the same size",
        image.display(),
        first.display()
    )]
    SizeMismatch {
        /// The image of another size.
        image: PathBuf,
        /// Its width, pixels.
        width: i32,
        /// Its height, pixels.
        height: i32,
        /// The first image read.
        first: PathBuf,
        /// The first image's width, pixels.
        first_width: i32,
        /// The first image's height, pixels.
        first_height: i32,
    },
    /// The board was found in none of the images.
    #[error(
        "{}: no {board} board found in any of the {tried} images tried{hint}",
        dir.display()
    )]
    NoBoard {
        /// The directory.
        dir: PathBuf,
        /// The board looked for, as specified.
        board: BoardSpec,
        /// Images tried.
        tried: usize,
        /// A reminder of what the board's size counts.
        hint: &'static str,
    },
    /// An OpenCV call failed.
    #[error("OpenCV {op}{}: {source}", image.as_ref().map(|p| format!(" on {}", p.display())).unwrap_or_default())]
    OpenCv {
        /// The operation.
        op: &'static str,
        /// The image it ran on, if one.
        image: Option<PathBuf>,
        /// OpenCV's error.
        #[source]
        source: opencv::Error,
    },
}

fn cv<T>(
    result: opencv::Result<T>,
    op: &'static str,
    image: Option<&Path>,
) -> Result<T, IntrinsicsError> {
    result.map_err(|source| IntrinsicsError::OpenCv {
        op,
        image: image.map(Path::to_owned),
        source,
    })
}

/// The standard deviation of each calibrated parameter (OpenCV's `stdDeviationsIntrinsics`):
/// focal lengths and principal point in pixels, distortion unitless.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LensSigma {
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

/// One view that took part in the fit.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibratedView {
    /// The image's file name within the directory.
    pub image: String,
    /// Corners found.
    pub corners: usize,
    /// The sub-pixel window half-size its chessboard corners were refined with, pixels.
    pub refine_window_px: Option<i32>,
    /// RMS reprojection error of its corners under the calibrated lens and its pose, pixels.
    pub rms_px: f64,
}

/// An image that did not take part, and why.
#[derive(Debug, Clone, PartialEq)]
pub struct RejectedImage {
    /// The image's file name within the directory.
    pub image: String,
    /// Why (the board not found, too few corners, not decodable).
    pub reason: String,
}

/// A calibrated camera and how well the photos supported it.
#[derive(Debug, Clone, PartialEq)]
pub struct IntrinsicsCalibration {
    /// The board the photos show.
    pub board: BoardSpec,
    /// The calibrated lens at the photos' size.
    pub lens: Intrinsics,
    /// Standard deviations of its parameters.
    pub sigma: LensSigma,
    /// RMS reprojection error over every corner of every view, pixels.
    pub rms_px: f64,
    /// The views used, in file-name order.
    pub views: Vec<CalibratedView>,
    /// The images not used, in file-name order.
    pub rejected: Vec<RejectedImage>,
}

/// The image files of `dir`, sorted by file name.
pub fn list_images(dir: &Path) -> Result<Vec<PathBuf>, IntrinsicsError> {
    let read_dir = |source| IntrinsicsError::ReadDir {
        dir: dir.to_owned(),
        source,
    };
    let mut images = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(read_dir)? {
        let path = entry.map_err(read_dir)?.path();
        let is_image = path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()));
        if is_image && path.is_file() {
            images.push(path);
        }
    }
    images.sort_by(|a, b| a.file_name().cmp(&b.file_name()));
    if images.is_empty() {
        return Err(IntrinsicsError::NoImages {
            dir: dir.to_owned(),
        });
    }
    Ok(images)
}

fn file_name(path: &Path) -> String {
    path.file_name().map_or_else(
        || path.display().to_string(),
        |n| n.to_string_lossy().into_owned(),
    )
}

/// Calibrates the camera that took the images of `dir` showing `board` (see the module
/// documentation for the steps).
pub fn calibrate_images(
    dir: &Path,
    board: &BoardSpec,
) -> Result<IntrinsicsCalibration, IntrinsicsError> {
    let images = list_images(dir)?;
    let mut detector = cv(BoardDetector::new(board), "board setup", None)?;
    let mut object_points = Vector::<Vector<Point3f>>::new();
    let mut image_points = Vector::<Vector<Point2f>>::new();
    let mut used: Vec<(String, usize, Option<i32>)> = Vec::new();
    let mut rejected = Vec::new();
    let mut first: Option<(PathBuf, Size)> = None;
    for path in &images {
        let gray = cv(
            imgcodecs::imread(path, imgcodecs::IMREAD_GRAYSCALE),
            "imread",
            Some(path),
        )?;
        if gray.empty() {
            rejected.push(RejectedImage {
                image: file_name(path),
                reason: "cannot be decoded as an image".to_owned(),
            });
            continue;
        }
        let size = cv(gray.size(), "Mat::size", Some(path))?;
        match &first {
            None => first = Some((path.clone(), size)),
            Some((first_path, first_size)) if *first_size != size => {
                return Err(IntrinsicsError::SizeMismatch {
                    image: path.clone(),
                    width: size.width,
                    height: size.height,
                    first: first_path.clone(),
                    first_width: first_size.width,
                    first_height: first_size.height,
                });
            }
            Some(_) => {}
        }
        match cv(detector.detect(&gray), "board detection", Some(path))? {
            Detection::Found(view) => {
                used.push((
                    file_name(path),
                    view.image_points.len(),
                    view.refine_window_px,
                ));
                object_points.push(view.object_points);
                image_points.push(view.image_points);
            }
            Detection::Missed(miss) => rejected.push(RejectedImage {
                image: file_name(path),
                reason: miss.to_string(),
            }),
        }
    }
    let Some((_, size)) = first.filter(|_| !used.is_empty()) else {
        return Err(IntrinsicsError::NoBoard {
            dir: dir.to_owned(),
            board: *board,
            tried: images.len(),
            hint: match board {
                BoardSpec::Chessboard { .. } => {
                    " (a chessboard's COLSxROWS counts its INNER corners: 10 x 7 squares are 9x6)"
                }
                BoardSpec::Charuco { .. } => {
                    " (a ChArUco board's COLSxROWS counts its squares, and DICT must be its markers' dictionary)"
                }
            },
        });
    };
    let fit = fit_lens(&object_points, &image_points, size)?;
    let views = used
        .into_iter()
        .zip(fit.per_view_rms_px)
        .map(
            |((image, corners, refine_window_px), rms_px)| CalibratedView {
                image,
                corners,
                refine_window_px,
                rms_px,
            },
        )
        .collect();
    Ok(IntrinsicsCalibration {
        board: *board,
        lens: fit.lens,
        sigma: fit.sigma,
        rms_px: fit.rms_px,
        views,
        rejected,
    })
}

/// What `calibrateCameraExtended` returned.
struct LensFit {
    lens: Intrinsics,
    sigma: LensSigma,
    rms_px: f64,
    per_view_rms_px: Vec<f64>,
}

/// The lens of `size` images that best reprojects the views' corners: all nine parameters
/// free, OpenCV's default termination (30 iterations or a relative step of machine epsilon).
fn fit_lens(
    object_points: &Vector<Vector<Point3f>>,
    image_points: &Vector<Vector<Point2f>>,
    size: Size,
) -> Result<LensFit, IntrinsicsError> {
    let op = "calibrateCameraExtended";
    let mut k = Mat::default();
    let mut d = Mat::default();
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let mut std_intrinsics = Mat::default();
    let mut std_extrinsics = Mat::default();
    let mut per_view = Mat::default();
    let criteria = cv(
        TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            30,
            f64::EPSILON,
        ),
        op,
        None,
    )?;
    let rms_px = cv(
        calib3d::calibrate_camera_extended(
            object_points,
            image_points,
            size,
            &mut k,
            &mut d,
            &mut rvecs,
            &mut tvecs,
            &mut std_intrinsics,
            &mut std_extrinsics,
            &mut per_view,
            0,
            criteria,
        ),
        op,
        None,
    )?;
    let at =
        |m: &Mat, i: i32| -> Result<f64, IntrinsicsError> { cv(m.at::<f64>(i).copied(), op, None) };
    let k_at = |r: i32, c: i32| cv(k.at_2d::<f64>(r, c).copied(), op, None);
    let mut distortion = [0.0; 5];
    let mut sigma_distortion = [0.0; 5];
    for i in 0..5 {
        distortion[i] = at(&d, i as i32)?;
        // stdDeviationsIntrinsics: fx, fy, cx, cy, k1, k2, p1, p2, k3, ...
        sigma_distortion[i] = at(&std_intrinsics, 4 + i as i32)?;
    }
    let per_view_rms_px = (0..per_view.total() as i32)
        .map(|i| at(&per_view, i))
        .collect::<Result<Vec<_>, _>>()?;
    let points: usize = image_points.iter().map(|v| v.len()).sum();
    let free = 9 + 6 * image_points.len();
    let version = (
        opencv::core::get_version_major(),
        opencv::core::get_version_minor(),
        opencv::core::get_version_revision(),
    );
    let correction = sigma_correction(version, points, free);
    let sigma_distortion = sigma_distortion.map(|s| s * correction);
    Ok(LensFit {
        lens: Intrinsics {
            width: size.width as u32,
            height: size.height as u32,
            fx: k_at(0, 0)?,
            fy: k_at(1, 1)?,
            cx: k_at(0, 2)?,
            cy: k_at(1, 2)?,
            distortion,
        },
        sigma: LensSigma {
            fx: at(&std_intrinsics, 0)? * correction,
            fy: at(&std_intrinsics, 1)? * correction,
            cx: at(&std_intrinsics, 2)? * correction,
            cy: at(&std_intrinsics, 3)? * correction,
            distortion: sigma_distortion,
        },
        rms_px,
        per_view_rms_px,
    })
}

/// The factor that turns the standard deviations of OpenCV `version` (major, minor, revision)
/// into those of the residuals' true degrees of freedom, for a fit of `points` corners with
/// `free` parameters.
///
/// The noise variance is the residuals' sum of squares over their degrees of freedom: two
/// residuals (x and y) per corner, less the free parameters. OpenCV before 4.7 divided by
/// `points - free` instead of `2 points - free` (opencv/opencv#19803, fixed by #22992), which
/// overstates every deviation by `sqrt((2 points - free) / (points - free))`: 1.46x on OpenCV's
/// 13 sample photos. Debian 12 ships 4.6, so the deviations are scaled back to what OpenCV
/// 4.7 and later (and 3.4.19, and the Python wheels) report.
pub fn sigma_correction(version: (i32, i32, i32), points: usize, free: usize) -> f64 {
    let (major, minor, revision) = version;
    let fixed = (major, minor) >= (4, 7) || (major == 3 && (minor, revision) >= (4, 19));
    if fixed || points <= free {
        return 1.0;
    }
    let (n, k) = (points as f64, free as f64);
    ((n - k) / (2.0 * n - k)).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn deviations_of_opencv_before_4_7_are_scaled_to_the_true_degrees_of_freedom() {
        // 13 views of 54 corners: 702 corners, 9 + 78 free parameters.
        let c = sigma_correction((4, 6, 0), 702, 87);
        assert!((1.0 / c - 1.4634).abs() < 1e-4, "{}", 1.0 / c);
        assert_eq!(sigma_correction((3, 4, 18), 702, 87), c);
        assert_eq!(sigma_correction((4, 7, 0), 702, 87), 1.0);
        assert_eq!(sigma_correction((3, 4, 19), 702, 87), 1.0);
        assert_eq!(sigma_correction((5, 0, 0), 702, 87), 1.0);
        assert_eq!(
            sigma_correction((4, 6, 0), 10, 87),
            1.0,
            "no residual to scale"
        );
    }
}
