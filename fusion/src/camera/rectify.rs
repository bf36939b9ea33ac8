//! Rectification: removing a sensor's lens distortion (OpenCV's plumb-bob model, `k1 k2 p1
//! p2 k3`) so that pixels follow the pinhole model marker bearings are computed with.
//!
//! The undistortion maps depend only on the intrinsics and the image size, so a
//! [`Rectifier`] computes them once (`initUndistortRectifyMap`, fixed-point `CV_16SC2` maps for
//! a fast `remap`) and every frame costs one remap. [`RectifierCache`] keeps one per sensor
//! and mode.

use std::collections::HashMap;

use hal::ladybug::{Mode, SENSOR_HEIGHT, SENSOR_WIDTH};
use opencv::core::{Mat, Scalar, Size, CV_16SC2, CV_64F};
use opencv::prelude::*;
use opencv::{calib3d, core, imgproc};

use super::decode::{CvContext, DecodeError};

/// A sensor's pinhole intrinsics and distortion: the project's one camera model, from the HAL.
pub use hal::intrinsics::Intrinsics;

/// Whether the intrinsics describe a usable camera (finite, positive focal lengths and size).
fn check(intrinsics: &Intrinsics) -> Result<(), DecodeError> {
    let i = intrinsics;
    if !i.is_usable() {
        return Err(DecodeError::Params(format!(
            "intrinsics are not usable: {i:?}"
        )));
    }
    Ok(())
}

fn mat3(m: &[[f64; 3]; 3]) -> Result<Mat, DecodeError> {
    Mat::from_slice_2d(m).cv("Mat::from_slice_2d")
}

/// Undistorts images of one sensor with precomputed maps.
pub struct Rectifier {
    map1: Mat,
    map2: Mat,
    size: Size,
    new_camera_matrix: [[f64; 3]; 3],
}

impl Rectifier {
    /// Computes the maps for `intrinsics`. The rectified image keeps the original camera
    /// matrix (`alpha = None`: same focal length and principal point, corners cropped), or
    /// uses `getOptimalNewCameraMatrix` with `alpha` in 0..=1 (0: only valid pixels, 1: every
    /// source pixel kept).
    pub fn new(intrinsics: &Intrinsics, alpha: Option<f64>) -> Result<Rectifier, DecodeError> {
        check(intrinsics)?;
        let size = Size::new(intrinsics.width as i32, intrinsics.height as i32);
        let k = mat3(&intrinsics.camera_matrix())?;
        let d = Mat::from_slice(&intrinsics.distortion).cv("Mat::from_slice")?;
        let new_k = match alpha {
            None => k.try_clone().cv("Mat::clone")?,
            Some(a) => calib3d::get_optimal_new_camera_matrix(
                &k,
                &d,
                size,
                a.clamp(0.0, 1.0),
                size,
                None,
                false,
            )
            .cv("getOptimalNewCameraMatrix")?,
        };
        let mut new_camera_matrix = [[0.0; 3]; 3];
        for (r, row) in new_camera_matrix.iter_mut().enumerate() {
            for (c, v) in row.iter_mut().enumerate() {
                *v = *new_k.at_2d::<f64>(r as i32, c as i32).cv("Mat::at_2d")?;
            }
        }
        let (mut map1, mut map2) = (Mat::default(), Mat::default());
        calib3d::init_undistort_rectify_map(
            &k,
            &d,
            &core::no_array(),
            &new_k,
            size,
            CV_16SC2,
            &mut map1,
            &mut map2,
        )
        .cv("initUndistortRectifyMap")?;
        debug_assert_eq!(new_k.typ(), CV_64F);
        Ok(Rectifier {
            map1,
            map2,
            size,
            new_camera_matrix,
        })
    }

    /// The camera matrix of the rectified image (what bearings are computed with).
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        self.new_camera_matrix
    }

    /// The image size the maps are for.
    pub fn size(&self) -> (u32, u32) {
        (self.size.width as u32, self.size.height as u32)
    }

    /// Undistorts `src` (any channel count, the maps' size) into `dst` with bilinear
    /// interpolation; pixels with no source are black.
    pub fn rectify(&self, src: &Mat, dst: &mut Mat) -> Result<(), DecodeError> {
        let got = src.size().cv("Mat::size")?;
        if got != self.size {
            return Err(DecodeError::Params(format!(
                "image is {}x{}, the rectifier is for {}x{}",
                got.width, got.height, self.size.width, self.size.height
            )));
        }
        imgproc::remap(
            src,
            dst,
            &self.map1,
            &self.map2,
            imgproc::INTER_LINEAR,
            core::BORDER_CONSTANT,
            Scalar::all(0.0),
        )
        .cv("remap")
    }
}

/// One [`Rectifier`] per (sensor, mode), built on first use.
#[derive(Default)]
pub struct RectifierCache {
    alpha: Option<f64>,
    rectifiers: HashMap<(usize, Mode), Rectifier>,
}

impl RectifierCache {
    /// An empty cache whose rectifiers use `alpha` (see [`Rectifier::new`]).
    pub fn new(alpha: Option<f64>) -> RectifierCache {
        RectifierCache {
            alpha,
            rectifiers: HashMap::new(),
        }
    }

    /// The rectifier of `sensor` in `mode`, computing its maps from the full-resolution
    /// `intrinsics` the first time.
    pub fn get(
        &mut self,
        sensor: usize,
        mode: Mode,
        intrinsics: &Intrinsics,
    ) -> Result<&Rectifier, DecodeError> {
        use std::collections::hash_map::Entry;
        match self.rectifiers.entry((sensor, mode)) {
            Entry::Occupied(e) => Ok(e.into_mut()),
            Entry::Vacant(v) => {
                Ok(v.insert(Rectifier::new(&intrinsics.for_mode(mode), self.alpha)?))
            }
        }
    }

    /// Rectifiers built so far.
    pub fn len(&self) -> usize {
        self.rectifiers.len()
    }

    /// True if none has been built.
    pub fn is_empty(&self) -> bool {
        self.rectifiers.is_empty()
    }
}

/// Default intrinsics for a sensor without calibration: focal length 800 px, principal point
/// at the image centre, no distortion (the config crate's placeholder).
pub fn placeholder_intrinsics() -> Intrinsics {
    Intrinsics::pinhole(
        SENSOR_WIDTH as u32,
        SENSOR_HEIGHT as u32,
        800.0,
        800.0,
        (SENSOR_WIDTH as f64 - 1.0) / 2.0,
        (SENSOR_HEIGHT as f64 - 1.0) / 2.0,
    )
}
