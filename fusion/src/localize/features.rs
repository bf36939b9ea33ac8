//! Local features: SIFT keypoints (OpenCV 4.6's features2d) with RootSIFT descriptors.
//!
//! RootSIFT (Arandjelović and Zisserman, "Three things everyone should know to improve
//! object retrieval", 2012): the SIFT histogram L1-normalised and square-rooted, so that the
//! Euclidean distance between two descriptors is the Hellinger kernel between the histograms;
//! it is a free improvement for matching and for VLAD. The descriptors are stored as bytes,
//! `round(512 * v)` saturated at 255, the scale OpenCV uses for its own 8-bit SIFT (a RootSIFT
//! component is at most 1, and in practice below 0.5).
//!
//! OpenCV's SIFT always doubles the image before building the pyramid (first octave -1), so
//! an image costs four times its pixel count. [`SiftOptions::downscale_from_width`] halves a large image
//! first (INTER_AREA): the pyramid then starts at the image's own resolution, for a quarter
//! of the time, and the keypoints are scaled back to the full image's pixels.

use opencv::core::{KeyPoint, Mat, Ptr, Size, Vector, CV_32F, CV_8U};
use opencv::features2d::SIFT;
use opencv::prelude::*;
use opencv::{core, imgproc};

use super::LocalizeError;

/// Bytes of one descriptor.
pub const DESCRIPTOR_LEN: usize = 128;

/// Scale of the stored bytes: a byte is `round(DESCRIPTOR_SCALE * v)`, saturated.
pub const DESCRIPTOR_SCALE: f32 = 512.0;

/// One keypoint, in the pixels of the image it was found in (OpenCV's convention: the
/// centre of the top-left pixel is (0, 0)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keypoint {
    /// Column, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// Diameter of the keypoint's neighbourhood (OpenCV's `KeyPoint::size`), pixels.
    pub size: f32,
    /// Orientation, degrees (OpenCV's `KeyPoint::angle`).
    pub angle: f32,
}

/// The features of one image: keypoints and their descriptors, strongest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Features {
    /// The keypoints.
    pub keypoints: Vec<Keypoint>,
    /// `DESCRIPTOR_LEN` bytes per keypoint, in keypoint order.
    pub descriptors: Vec<u8>,
}

impl Features {
    /// Keypoints held.
    pub fn len(&self) -> usize {
        self.keypoints.len()
    }

    /// True without keypoints.
    pub fn is_empty(&self) -> bool {
        self.keypoints.is_empty()
    }

    /// Descriptor `i`.
    pub fn descriptor(&self, i: usize) -> &[u8] {
        &self.descriptors[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN]
    }
}

/// Detector settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SiftOptions {
    /// Keypoints kept at most, strongest first (OpenCV's `nfeatures`).
    pub max_features: usize,
    /// Images at least this wide are halved before detection (see the module doc); 0 never.
    pub downscale_from_width: u32,
    /// OpenCV's contrast threshold (its default 0.04; lower finds more, weaker keypoints).
    pub contrast_threshold: f64,
    /// RootSIFT descriptors (else OpenCV's SIFT, L2-normalised, at the same byte scale).
    pub root_sift: bool,
}

impl Default for SiftOptions {
    fn default() -> Self {
        SiftOptions {
            max_features: 2000,
            downscale_from_width: 1280,
            contrast_threshold: 0.015,
            root_sift: true,
        }
    }
}

/// Finds SIFT features, reusing OpenCV's detector and buffers from image to image.
pub struct FeatureExtractor {
    options: SiftOptions,
    sift: Ptr<SIFT>,
    gray: Mat,
    small: Mat,
    keypoints: Vector<KeyPoint>,
    descriptors: Mat,
}

impl std::fmt::Debug for FeatureExtractor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FeatureExtractor")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

/// OpenCV's failure as this module's error.
pub(crate) fn cv(op: &'static str) -> impl FnOnce(opencv::Error) -> LocalizeError {
    move |source| LocalizeError::OpenCv { op, source }
}

impl FeatureExtractor {
    /// A detector with `options`.
    pub fn new(options: SiftOptions) -> Result<FeatureExtractor, LocalizeError> {
        let nfeatures = i32::try_from(options.max_features).unwrap_or(i32::MAX);
        let sift = SIFT::create_with_descriptor_type(
            nfeatures,
            3,
            options.contrast_threshold,
            10.0,
            1.6,
            CV_32F,
        )
        .map_err(cv("SIFT::create"))?;
        Ok(FeatureExtractor {
            options,
            sift,
            gray: Mat::default(),
            small: Mat::default(),
            keypoints: Vector::new(),
            descriptors: Mat::default(),
        })
    }

    /// The settings in use.
    pub fn options(&self) -> &SiftOptions {
        &self.options
    }

    /// The features of `image` (8-bit gray or BGR).
    pub fn extract(&mut self, image: &Mat) -> Result<Features, LocalizeError> {
        if image.empty() {
            return Err(LocalizeError::Image("the image is empty".into()));
        }
        if image.depth() != CV_8U {
            return Err(LocalizeError::Image(format!(
                "the image has depth {}, not 8-bit",
                image.depth()
            )));
        }
        let gray = match image.channels() {
            1 => image,
            3 => {
                imgproc::cvt_color(image, &mut self.gray, imgproc::COLOR_BGR2GRAY, 0)
                    .map_err(cv("cvtColor"))?;
                &self.gray
            }
            4 => {
                imgproc::cvt_color(image, &mut self.gray, imgproc::COLOR_BGRA2GRAY, 0)
                    .map_err(cv("cvtColor"))?;
                &self.gray
            }
            n => return Err(LocalizeError::Image(format!("the image has {n} channels"))),
        };
        let width = gray.cols().max(0) as u32;
        let halve =
            self.options.downscale_from_width > 0 && width >= self.options.downscale_from_width;
        let input = if halve {
            let size = Size::new(gray.cols() / 2, gray.rows() / 2);
            imgproc::resize(gray, &mut self.small, size, 0.0, 0.0, imgproc::INTER_AREA)
                .map_err(cv("resize"))?;
            &self.small
        } else {
            gray
        };
        self.keypoints.clear();
        self.sift
            .detect_and_compute(
                input,
                &core::no_array(),
                &mut self.keypoints,
                &mut self.descriptors,
                false,
            )
            .map_err(cv("SIFT::detectAndCompute"))?;
        let n = self.keypoints.len();
        let mut out = Features {
            keypoints: Vec::with_capacity(n),
            descriptors: Vec::with_capacity(n * DESCRIPTOR_LEN),
        };
        if n == 0 {
            return Ok(out);
        }
        // Strongest first, so that a cap anywhere downstream keeps the best.
        let mut order: Vec<usize> = (0..n).collect();
        let response = |i: usize| self.keypoints.get(i).map(|k| k.response()).unwrap_or(0.0);
        order.sort_by(|&a, &b| response(b).total_cmp(&response(a)));
        let data = self
            .descriptors
            .data_typed::<f32>()
            .map_err(cv("Mat::data_typed"))?;
        if data.len() != n * DESCRIPTOR_LEN {
            return Err(LocalizeError::Image(format!(
                "SIFT returned {} descriptor values for {n} keypoints",
                data.len()
            )));
        }
        // OpenCV 4.6's SIFT builds its first octave by doubling the image with INTER_LINEAR,
        // whose pixel i lies at (i - 0.5) / 2 of the input, but maps keypoints back by i / 2:
        // every keypoint comes out a quarter pixel right and low (measured on blobs: +0.258
        // px). Corrected here, then halving maps pixel centres back by x = 2 x_half + 0.5.
        const SIFT_OFFSET_PX: f32 = 0.25;
        let (scale, shift) = if halve { (2.0f32, 0.5f32) } else { (1.0, 0.0) };
        for i in order.into_iter().take(self.options.max_features) {
            let k = self.keypoints.get(i).map_err(cv("Vector::get"))?;
            let p = k.pt();
            out.keypoints.push(Keypoint {
                x: (p.x - SIFT_OFFSET_PX) * scale + shift,
                y: (p.y - SIFT_OFFSET_PX) * scale + shift,
                size: k.size() * scale,
                angle: k.angle(),
            });
            let d = &data[i * DESCRIPTOR_LEN..(i + 1) * DESCRIPTOR_LEN];
            quantize(d, self.options.root_sift, &mut out.descriptors);
        }
        Ok(out)
    }
}

/// Appends the byte descriptor of the float SIFT histogram `d`: RootSIFT (L1 normalised,
/// square-rooted) or plain SIFT (L2 normalised).
pub fn quantize(d: &[f32], root_sift: bool, out: &mut Vec<u8>) {
    if root_sift {
        let l1: f32 = d
            .iter()
            .map(|v| v.abs())
            .sum::<f32>()
            .max(f32::MIN_POSITIVE);
        out.extend(d.iter().map(|v| {
            ((v.abs() / l1).sqrt() * DESCRIPTOR_SCALE)
                .round()
                .min(255.0) as u8
        }));
    } else {
        let l2: f32 = d
            .iter()
            .map(|v| v * v)
            .sum::<f32>()
            .sqrt()
            .max(f32::MIN_POSITIVE);
        out.extend(
            d.iter()
                .map(|v| ((v.abs() / l2) * DESCRIPTOR_SCALE).round().min(255.0) as u8),
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use opencv::core::{Scalar, CV_8UC1};

    #[test]
    fn root_sift_bytes_are_unit_vectors_at_the_byte_scale() {
        let d: Vec<f32> = (0..128).map(|i| ((i * 37) % 11) as f32).collect();
        let mut out = Vec::new();
        quantize(&d, true, &mut out);
        let norm: f32 = out
            .iter()
            .map(|&b| (b as f32 / DESCRIPTOR_SCALE).powi(2))
            .sum::<f32>()
            .sqrt();
        assert!((norm - 1.0).abs() < 0.02, "{norm}");
    }

    #[test]
    fn keypoints_sit_on_blobs_to_a_tenth_of_a_pixel_at_full_and_half_resolution() {
        // Blobs at known places on a flat background: keypoints sit on their centres at
        // either scale (OpenCV's quarter-pixel offset corrected).
        let mut img =
            Mat::new_rows_cols_with_default(800, 1400, CV_8UC1, Scalar::all(40.0)).expect("mat");
        let centres = [(200, 200), (700, 400), (1100, 600), (400, 600)];
        for &(x, y) in &centres {
            imgproc::circle(
                &mut img,
                core::Point::new(x, y),
                14,
                Scalar::all(220.0),
                -1,
                imgproc::LINE_AA,
                0,
            )
            .expect("circle");
        }
        for downscale_from_width in [0, 1280] {
            let mut fx = FeatureExtractor::new(SiftOptions {
                downscale_from_width,
                ..SiftOptions::default()
            })
            .expect("sift");
            let f = fx.extract(&img).expect("extract");
            assert!(!f.is_empty());
            assert_eq!(f.descriptors.len(), f.len() * DESCRIPTOR_LEN);
            for &(x, y) in &centres {
                let nearest = f
                    .keypoints
                    .iter()
                    .map(|k| (k.x - x as f32).hypot(k.y - y as f32))
                    .fold(f32::MAX, f32::min);
                assert!(
                    nearest < 0.1,
                    "blob at ({x}, {y}): nearest keypoint {nearest} px (downscale from \
                     {downscale_from_width}; {:?})",
                    f.keypoints
                );
            }
        }
    }

    #[test]
    fn an_empty_image_is_an_error() {
        let mut fx = FeatureExtractor::new(SiftOptions::default()).expect("sift");
        assert!(fx.extract(&Mat::default()).is_err());
    }
}
