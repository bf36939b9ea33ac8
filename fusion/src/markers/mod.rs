//! ArUco markers in camera images: the OpenCV detector that finds the markers of the
//! configured dictionary (`config::ArucoDictionary`, the one dictionary type, which
//! [`opencv_dictionary`] maps to OpenCV's) with sub-pixel corners. The corners are what the
//! marker measurements start from (DESIGN.md): the centre gives the bearing, the polygon area
//! the thesis range model, all four a PnP pose.

pub mod detect;
pub mod keyframe;
pub mod measure;

pub use detect::{opencv_dictionary, DetectedMarker, DetectorConfig, MarkerDetector, MarkerError};
pub use keyframe::{Keyframe, KeyframeSelector};
pub use measure::{measure, MarkerMeasurement, MeasureConfig};
