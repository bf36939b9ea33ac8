//! The camera's own measure of the cart's turning: how far the head yawed between two
//! consecutive frames, from the image motion of the sensor that looks at the ceiling.
//!
//! Why that sensor: for a camera looking straight up, a yaw of the cart is a rotation of the
//! image about the optical axis and a translation of the cart is a translation of the image
//! (the ceiling is a plane parallel to the image), so in normalised coordinates the motion is
//! a similarity with unit scale whose angle *is* the yaw increment, whatever the ceiling's
//! height, the cart's speed or the focal length's error. A side-looking sensor's rotation
//! and translation flow are tangled by the depth of the scene.
//!
//! Corners (Shi-Tomasi) are tracked from one frame to the next with pyramidal Lucas-Kanade on
//! the half-resolution grey image, tracked back again (forward-backward check), undistorted
//! with the sensor's lens, and a similarity fitted by RANSAC (OpenCV's
//! `estimateAffinePartial2D`).

use hal::intrinsics::Intrinsics;
use hal::ladybug::SensorModel;
use opencv::core::{Mat, Point2f, Size, TermCriteria, Vector};
use opencv::prelude::*;
use opencv::{calib3d, imgproc, video};

/// Why a frame pair gave no rotation (counted, never fatal).
#[derive(Debug, thiserror::Error)]
pub enum ImageRotationError {
    /// An OpenCV call failed.
    #[error("{op}: {source}")]
    OpenCv {
        /// The call.
        op: &'static str,
        /// OpenCV's error.
        source: opencv::Error,
    },
}

trait Cv<T> {
    fn cv(self, op: &'static str) -> Result<T, ImageRotationError>;
}

impl<T> Cv<T> for opencv::Result<T> {
    fn cv(self, op: &'static str) -> Result<T, ImageRotationError> {
        self.map_err(|source| ImageRotationError::OpenCv { op, source })
    }
}

/// The yaw between two frames.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct YawIncrement {
    /// The earlier frame's exposure (at the delay fusion assumed), microseconds.
    pub t0_us: f64,
    /// The later frame's.
    pub t1_us: f64,
    /// Platform yaw from the earlier to the later frame, radians (counter-clockwise positive).
    pub yaw_rad: f64,
    /// Corners the similarity was fitted to (inliers).
    pub inliers: usize,
}

/// Tracks the ceiling sensor frame to frame.
pub struct ImageRotation {
    lens: Intrinsics,
    /// +1 when the sensor's optical axis points up the platform's z, -1 down.
    axis_sign: f64,
    prev: Option<(f64, Mat)>,
    gray: Mat,
    half: Mat,
}

/// Corners tracked per frame: a few hundred pin a similarity's angle to well under a
/// milliradian; more cost time without changing it.
const MAX_CORNERS: i32 = 300;
/// Fewest RANSAC inliers a rotation is kept with.
const MIN_INLIERS: usize = 30;

impl ImageRotation {
    /// A tracker for `sensor`, or `None` when its optical axis is not within ~25 deg of the
    /// vertical (then image rotation is not the cart's yaw).
    pub fn new(sensor: &SensorModel) -> Option<ImageRotation> {
        let axis_z = sensor.r_p_s[2][2];
        (axis_z.abs() > 0.9).then(|| ImageRotation {
            lens: sensor.lens,
            axis_sign: axis_z.signum(),
            prev: None,
            gray: Mat::default(),
            half: Mat::default(),
        })
    }

    /// Adds the sensor's Bayer mosaic (`bayer_to_gray`: OpenCV's conversion code for its
    /// pattern) exposed at `t_us`; returns the yaw since the previous frame when both could
    /// be tracked.
    pub fn frame(
        &mut self,
        t_us: f64,
        mosaic: &Mat,
        bayer_to_gray: i32,
    ) -> Result<Option<YawIncrement>, ImageRotationError> {
        if mosaic.cols() as u32 != self.lens.width || mosaic.rows() as u32 != self.lens.height {
            // Another image size than the lens is for: nothing to measure with.
            self.prev = None;
            return Ok(None);
        }
        imgproc::cvt_color(mosaic, &mut self.gray, bayer_to_gray, 0).cv("cvtColor")?;
        // Full-size Ladybug images are tracked at half resolution (the corners' precision is
        // still far below a pixel); small ones as they are.
        let current = if self.halve() {
            imgproc::pyr_down(
                &self.gray,
                &mut self.half,
                Size::default(),
                opencv::core::BORDER_DEFAULT,
            )
            .cv("pyrDown")?;
            self.half.clone()
        } else {
            self.gray.clone()
        };
        let out = match self.prev.take() {
            Some((t0, prev)) => self
                .track(&prev, &current)?
                .map(|(yaw, inliers)| YawIncrement {
                    t0_us: t0,
                    t1_us: t_us,
                    yaw_rad: yaw,
                    inliers,
                }),
            None => None,
        };
        self.prev = Some((t_us, current));
        Ok(out)
    }

    /// Whether images are tracked at half resolution (wider than 1000 px).
    fn halve(&self) -> bool {
        self.lens.width > 1000
    }

    /// Forgets the previous frame (a gap in the frames: no increment across it).
    pub fn reset(&mut self) {
        self.prev = None;
    }

    fn track(&self, a: &Mat, b: &Mat) -> Result<Option<(f64, usize)>, ImageRotationError> {
        let mut corners: Vector<Point2f> = Vector::new();
        imgproc::good_features_to_track(
            a,
            &mut corners,
            MAX_CORNERS,
            0.01,
            8.0,
            &opencv::core::no_array(),
            5,
            false,
            0.04,
        )
        .cv("goodFeaturesToTrack")?;
        if corners.len() < MIN_INLIERS {
            return Ok(None);
        }
        let criteria = TermCriteria::new(
            opencv::core::TermCriteria_COUNT + opencv::core::TermCriteria_EPS,
            30,
            0.01,
        )
        .cv("TermCriteria")?;
        let lk = |from: &Mat, to: &Mat, pts: &Vector<Point2f>| {
            let mut next: Vector<Point2f> = Vector::new();
            let mut status: Vector<u8> = Vector::new();
            let mut err: Vector<f32> = Vector::new();
            video::calc_optical_flow_pyr_lk(
                from,
                to,
                pts,
                &mut next,
                &mut status,
                &mut err,
                Size::new(21, 21),
                3,
                criteria,
                0,
                1e-4,
            )
            .map(|()| (next, status))
        };
        let (fwd, st) = lk(a, b, &corners).cv("calcOpticalFlowPyrLK")?;
        let (back, st_back) = lk(b, a, &fwd).cv("calcOpticalFlowPyrLK")?;
        // Half-resolution pixel -> full-resolution pixel (pyrDown's sample i is centred on 2i).
        let halve = self.halve();
        let full = |p: Point2f| {
            if halve {
                (2.0 * f64::from(p.x), 2.0 * f64::from(p.y))
            } else {
                (f64::from(p.x), f64::from(p.y))
            }
        };
        let mut from: Vector<Point2f> = Vector::new();
        let mut to: Vector<Point2f> = Vector::new();
        for i in 0..corners.len() {
            let (p, q, r) = (
                corners.get(i).cv("corner")?,
                fwd.get(i).cv("track")?,
                back.get(i).cv("back")?,
            );
            if st.get(i).cv("status")? == 0 || st_back.get(i).cv("status")? == 0 {
                continue;
            }
            // Forward-backward: a track that does not come home is a mismatch.
            if (p.x - r.x).hypot(p.y - r.y) > 0.5 {
                continue;
            }
            let (pu, pv) = full(p);
            let (qu, qv) = full(q);
            let (Some(n0), Some(n1)) = (self.lens.undistort(pu, pv), self.lens.undistort(qu, qv))
            else {
                continue;
            };
            from.push(Point2f::new(n0.0 as f32, n0.1 as f32));
            to.push(Point2f::new(n1.0 as f32, n1.1 as f32));
        }
        if from.len() < MIN_INLIERS {
            return Ok(None);
        }
        let mut inliers: Vector<u8> = Vector::new();
        // One pixel in normalised units.
        let thresh = 1.0 / self.lens.fx;
        let m = calib3d::estimate_affine_partial_2d(
            &from,
            &to,
            &mut inliers,
            calib3d::RANSAC,
            thresh,
            2000,
            0.99,
            10,
        )
        .cv("estimateAffinePartial2D")?;
        if m.empty() {
            return Ok(None);
        }
        let n = inliers.iter().filter(|&v| v != 0).count();
        if n < MIN_INLIERS {
            return Ok(None);
        }
        let (m00, m10) = (
            *m.at_2d::<f64>(0, 0).cv("at")?,
            *m.at_2d::<f64>(1, 0).cv("at")?,
        );
        // The image turns by alpha when the camera turns by -alpha about its optical axis;
        // that axis is +-z of the platform.
        let alpha = m10.atan2(m00);
        Ok(Some((-alpha * self.axis_sign, n)))
    }
}
