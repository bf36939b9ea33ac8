//! ArUco detection with OpenCV 4.6's contrib `aruco` module: markers of one
//! [`ArucoDictionary`] found in a gray or colour image, each with its id and four sub-pixel
//! corners.
//!
//! Pixel coordinates are OpenCV's: x right, y down, the centre of the top-left pixel at
//! (0, 0), so a marker drawn into pixels `[x0, x0 + s)` has its outer corners at `x0 - 0.5`
//! and `x0 + s - 0.5`.

use config::ArucoDictionary;
use opencv::aruco::{self, DetectorParameters, CORNER_REFINE_SUBPIX, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, Point2f, Ptr, Vector, CV_8U};
use opencv::imgproc;
use opencv::prelude::*;

/// OpenCV's predefined dictionary of `dictionary`, for `getPredefinedDictionary`: the one
/// place the configured name meets OpenCV's enum (the names are the same, upper case, with
/// `DICT_` in front).
pub const fn opencv_dictionary(dictionary: ArucoDictionary) -> PREDEFINED_DICTIONARY_NAME {
    use ArucoDictionary as D;
    use PREDEFINED_DICTIONARY_NAME as P;
    match dictionary {
        D::D4x4_50 => P::DICT_4X4_50,
        D::D4x4_100 => P::DICT_4X4_100,
        D::D4x4_250 => P::DICT_4X4_250,
        D::D4x4_1000 => P::DICT_4X4_1000,
        D::D5x5_50 => P::DICT_5X5_50,
        D::D5x5_100 => P::DICT_5X5_100,
        D::D5x5_250 => P::DICT_5X5_250,
        D::D5x5_1000 => P::DICT_5X5_1000,
        D::D6x6_50 => P::DICT_6X6_50,
        D::D6x6_100 => P::DICT_6X6_100,
        D::D6x6_250 => P::DICT_6X6_250,
        D::D6x6_1000 => P::DICT_6X6_1000,
        D::D7x7_50 => P::DICT_7X7_50,
        D::D7x7_100 => P::DICT_7X7_100,
        D::D7x7_250 => P::DICT_7X7_250,
        D::D7x7_1000 => P::DICT_7X7_1000,
        D::ArucoOriginal => P::DICT_ARUCO_ORIGINAL,
    }
}

/// Why markers could not be detected.
#[derive(Debug, thiserror::Error)]
pub enum MarkerError {
    /// The image holds no pixels.
    #[error("marker detection got an empty image")]
    EmptyImage,
    /// The image is not 8-bit gray, BGR or BGRA.
    #[error(
        "marker detection needs an 8-bit gray, BGR or BGRA image, got depth {depth} with \
         {channels} channels"
    )]
    UnsupportedImage {
        /// OpenCV depth code (`CV_8U` = 0).
        depth: i32,
        /// Channels.
        channels: i32,
    },
    /// A detector setting out of range.
    #[error("marker detector: {0}")]
    Config(String),
    /// OpenCV returned something other than one id and four corners per marker.
    #[error("marker detection: OpenCV returned {0}")]
    Malformed(String),
    /// An OpenCV call failed.
    #[error("OpenCV {op}: {source}")]
    OpenCv {
        /// The operation.
        op: &'static str,
        /// OpenCV's error.
        source: opencv::Error,
    },
}

/// Attaches an operation name to OpenCV errors (as `camera::decode` does for its own errors).
pub(crate) trait CvContext<T> {
    fn cv(self, op: &'static str) -> Result<T, MarkerError>;
}

impl<T> CvContext<T> for opencv::Result<T> {
    fn cv(self, op: &'static str) -> Result<T, MarkerError> {
        self.map_err(|source| MarkerError::OpenCv { op, source })
    }
}

/// One marker found in an image.
#[derive(Debug, Clone, PartialEq)]
pub struct DetectedMarker {
    /// Id in the detector's dictionary.
    pub id: u32,
    /// Outer corners of the black border in pixels (x, y), in OpenCV's order: the marker's
    /// top-left, top-right, bottom-right and bottom-left as printed (clockwise in the image
    /// when seen from the front), whatever its rotation in the image.
    pub corners: [[f64; 2]; 4],
}

impl DetectedMarker {
    /// The marker's centre in pixels: where its diagonals cross. Unlike the corners' mean this
    /// is the image of the printed centre under any perspective, which is what a bearing
    /// needs. A degenerate quadrilateral (parallel diagonals) falls back to the mean.
    pub fn centre(&self) -> [f64; 2] {
        let [p0, p1, p2, p3] = self.corners;
        let d02 = [p2[0] - p0[0], p2[1] - p0[1]];
        let d13 = [p3[0] - p1[0], p3[1] - p1[1]];
        let cross = |a: [f64; 2], b: [f64; 2]| a[0] * b[1] - a[1] * b[0];
        let denom = cross(d02, d13);
        let scale = (d02[0].hypot(d02[1]) * d13[0].hypot(d13[1])).max(f64::MIN_POSITIVE);
        if denom.abs() <= 1e-12 * scale {
            let mean = |k: usize| self.corners.iter().map(|p| p[k]).sum::<f64>() / 4.0;
            return [mean(0), mean(1)];
        }
        // p0 + t * d02 = p1 + s * d13, solved for t.
        let t = cross([p1[0] - p0[0], p1[1] - p0[1]], d13) / denom;
        [p0[0] + t * d02[0], p0[1] + t * d02[1]]
    }

    /// Area of the corner polygon in square pixels (shoelace formula): the input of the
    /// thesis's area-to-range model.
    pub fn area_px(&self) -> f64 {
        let c = &self.corners;
        let twice: f64 = (0..4)
            .map(|i| {
                let (a, b) = (c[i], c[(i + 1) % 4]);
                a[0] * b[1] - b[0] * a[1]
            })
            .sum();
        twice.abs() / 2.0
    }
}

/// Detector settings. The defaults suit the cart's 6x6_250 markers in Ladybug3 sensor images.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DetectorConfig {
    /// The dictionary the markers come from.
    pub dictionary: ArucoDictionary,
    /// Half the side of the sub-pixel corner refinement window, pixels (the window is
    /// `2 * w + 1` pixels square).
    pub refine_window_px: u32,
    /// Iteration limit of the corner refinement.
    pub refine_max_iterations: u32,
    /// The corner refinement stops once an iteration moves the corner less than this, pixels.
    pub refine_min_accuracy_px: f64,
}

impl Default for DetectorConfig {
    fn default() -> DetectorConfig {
        DetectorConfig {
            dictionary: ArucoDictionary::default(),
            // The refinement fits the corner to the image gradients in its window, which should
            // see only the two border edges meeting at the corner: one cell further in, code
            // cells' edges run parallel to them and pull the corner inwards. A 7x7 window stays
            // inside the one-cell border from 4 px cells up, i.e. 6x6 markers of 32 px: an
            // 82 mm marker roughly 2 m from a Ladybug3 sensor (3.3 mm lens, 4.4 um pixels:
            // about 750 px focal length). OpenCV's default (5) puts such a marker's corners
            // 0.9 px off (tests/markers_detect.rs); on big markers it would be about 0.05 px
            // closer, since a larger window averages away the rounded tip of a blurred corner.
            refine_window_px: 3,
            // The fit converges in a few iterations on a sharp corner; the limit only bounds
            // the cost of blurred, low-contrast ones.
            refine_max_iterations: 50,
            // Stop once a step moves the corner by a hundredth of a pixel, well below the
            // corner's noise, rather than OpenCV's default tenth: range from area turns every
            // corner error into range error, and the extra iterations cost microseconds.
            refine_min_accuracy_px: 0.01,
        }
    }
}

/// Finds the markers of one dictionary in images, reusing its buffers from image to image.
pub struct MarkerDetector {
    config: DetectorConfig,
    dictionary: Ptr<aruco::Dictionary>,
    parameters: Ptr<DetectorParameters>,
    gray: Mat,
    corners: Vector<Vector<Point2f>>,
    ids: Vector<i32>,
    rejected: Vector<Vector<Point2f>>,
}

impl std::fmt::Debug for MarkerDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("MarkerDetector")
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl MarkerDetector {
    /// A detector for `dictionary` with the default settings ([`DetectorConfig::default`]).
    pub fn new(dictionary: ArucoDictionary) -> Result<MarkerDetector, MarkerError> {
        MarkerDetector::with_config(DetectorConfig {
            dictionary,
            ..DetectorConfig::default()
        })
    }

    /// A detector with explicit settings.
    pub fn with_config(config: DetectorConfig) -> Result<MarkerDetector, MarkerError> {
        let as_i32 = |v: u32, what: &str| {
            i32::try_from(v).ok().filter(|&v| v >= 1).ok_or_else(|| {
                MarkerError::Config(format!("{what} must be 1..={}, got {v}", i32::MAX))
            })
        };
        let window = as_i32(config.refine_window_px, "refine_window_px")?;
        let iterations = as_i32(config.refine_max_iterations, "refine_max_iterations")?;
        let accuracy = config.refine_min_accuracy_px;
        if !(accuracy.is_finite() && accuracy > 0.0) {
            return Err(MarkerError::Config(format!(
                "refine_min_accuracy_px must be positive, got {accuracy}"
            )));
        }
        let dictionary = aruco::get_predefined_dictionary(opencv_dictionary(config.dictionary))
            .cv("aruco::getPredefinedDictionary")?;
        let mut parameters =
            DetectorParameters::create().cv("aruco::DetectorParameters::create")?;
        parameters.set_corner_refinement_method(CORNER_REFINE_SUBPIX);
        parameters.set_corner_refinement_win_size(window);
        parameters.set_corner_refinement_max_iterations(iterations);
        parameters.set_corner_refinement_min_accuracy(accuracy);
        Ok(MarkerDetector {
            config,
            dictionary,
            parameters,
            gray: Mat::default(),
            corners: Vector::new(),
            ids: Vector::new(),
            rejected: Vector::new(),
        })
    }

    /// The settings this detector runs with.
    pub fn config(&self) -> &DetectorConfig {
        &self.config
    }

    /// The markers in `image` (8-bit gray, BGR or BGRA), sorted by id (then by position, for
    /// an id seen twice).
    pub fn detect(&mut self, image: &Mat) -> Result<Vec<DetectedMarker>, MarkerError> {
        if image.empty() {
            return Err(MarkerError::EmptyImage);
        }
        let gray = match (image.depth(), image.channels()) {
            (CV_8U, 1) => image,
            (CV_8U, channels @ (3 | 4)) => {
                let code = if channels == 3 {
                    imgproc::COLOR_BGR2GRAY
                } else {
                    imgproc::COLOR_BGRA2GRAY
                };
                imgproc::cvt_color(image, &mut self.gray, code, 0).cv("imgproc::cvtColor")?;
                &self.gray
            }
            (depth, channels) => return Err(MarkerError::UnsupportedImage { depth, channels }),
        };
        aruco::detect_markers(
            gray,
            &self.dictionary,
            &mut self.corners,
            &mut self.ids,
            &self.parameters,
            &mut self.rejected,
        )
        .cv("aruco::detectMarkers")?;

        if self.ids.len() != self.corners.len() {
            return Err(MarkerError::Malformed(format!(
                "{} ids for {} corner sets",
                self.ids.len(),
                self.corners.len()
            )));
        }
        let mut markers = Vec::with_capacity(self.ids.len());
        for (id, quad) in self.ids.iter().zip(self.corners.iter()) {
            let id =
                u32::try_from(id).map_err(|_| MarkerError::Malformed(format!("marker id {id}")))?;
            if quad.len() != 4 {
                return Err(MarkerError::Malformed(format!(
                    "{} corners for marker {id}",
                    quad.len()
                )));
            }
            let mut corners = [[0.0; 2]; 4];
            for (c, p) in corners.iter_mut().zip(quad.iter()) {
                *c = [f64::from(p.x), f64::from(p.y)];
            }
            markers.push(DetectedMarker { id, corners });
        }
        markers.sort_by(|a, b| {
            a.id.cmp(&b.id)
                .then_with(|| a.corners[0][1].total_cmp(&b.corners[0][1]))
                .then_with(|| a.corners[0][0].total_cmp(&b.corners[0][0]))
        });
        Ok(markers)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_dictionary_is_opencvs_of_the_same_name_and_size() {
        for (index, d) in ArucoDictionary::ALL.into_iter().enumerate() {
            let cv = opencv_dictionary(d);
            // OpenCV's enum name is the same name, upper case, with DICT_ in front, and it
            // reads back as the same dictionary.
            let name = format!("{cv:?}");
            assert_eq!(name, format!("DICT_{}", d.as_str().to_ascii_uppercase()));
            assert_eq!(name.parse::<ArucoDictionary>(), Ok(d));
            assert_eq!(cv as i32, index as i32, "{d}: OpenCV's value");
            let dict = aruco::get_predefined_dictionary(cv).unwrap();
            assert_eq!(dict.marker_size(), d.bits() as i32, "{d}: bits");
            assert_eq!(dict.bytes_list().rows(), d.id_count() as i32, "{d}: ids");
        }
    }

    fn close(a: [f64; 2], b: [f64; 2]) -> bool {
        (a[0] - b[0]).abs() < 1e-9 && (a[1] - b[1]).abs() < 1e-9
    }

    #[test]
    fn a_square_has_its_centre_and_area() {
        let m = DetectedMarker {
            id: 0,
            corners: [[10.0, 20.0], [30.0, 20.0], [30.0, 40.0], [10.0, 40.0]],
        };
        assert!(close(m.centre(), [20.0, 30.0]));
        assert_eq!(m.area_px(), 400.0);
    }

    #[test]
    fn the_centre_of_a_perspective_quad_is_where_the_diagonals_cross() {
        // A trapezoid: the diagonals cross at 2/3 of the way down (ratio of parallel sides),
        // not at the corners' mean (which is halfway).
        let m = DetectedMarker {
            id: 0,
            corners: [[0.0, 0.0], [40.0, 0.0], [30.0, 30.0], [10.0, 30.0]],
        };
        assert!(close(m.centre(), [20.0, 20.0]), "{:?}", m.centre());
        assert_eq!(m.area_px(), (40.0 + 20.0) / 2.0 * 30.0);
        // Counter-clockwise order (a mirrored view) has the same area.
        let mut ccw = m.clone();
        ccw.corners.reverse();
        assert_eq!(ccw.area_px(), m.area_px());
    }

    #[test]
    fn a_degenerate_quad_falls_back_to_the_mean() {
        let m = DetectedMarker {
            id: 0,
            corners: [[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [3.0, 0.0]],
        };
        assert!(close(m.centre(), [1.5, 0.0]));
        assert_eq!(m.area_px(), 0.0);
    }

    #[test]
    fn bad_settings_are_rejected() {
        for config in [
            DetectorConfig {
                refine_window_px: 0,
                ..DetectorConfig::default()
            },
            DetectorConfig {
                refine_max_iterations: 0,
                ..DetectorConfig::default()
            },
            DetectorConfig {
                refine_min_accuracy_px: f64::NAN,
                ..DetectorConfig::default()
            },
        ] {
            assert!(matches!(
                MarkerDetector::with_config(config),
                Err(MarkerError::Config(_))
            ));
        }
    }
}
