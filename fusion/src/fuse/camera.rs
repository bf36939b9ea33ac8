//! The camera front end of the fusion process: each frame of the marker-facing sensors
//! decoded, searched for ArUco markers, every detection measured (bearing, range), and the
//! keyframe selector fed; closed runs come out as keyframes.

use config::ArucoDictionary;
use hal::ladybug::Mode;
use opencv::core::Mat;

use crate::camera::{DecodeError, DecodeParams, Decoder};
use crate::markers::{
    measure, Keyframe, KeyframeSelector, MarkerDetector, MarkerError, MarkerMeasurement,
    MeasureConfig,
};

use super::geotag::Rig;

/// One sighting of a marker, as the keyframe selector carries it.
#[derive(Debug, Clone, Copy)]
pub struct Sighting {
    /// The fusion process's frame number.
    pub frame_id: u64,
    /// Exposure time on the LIDAR timeline, microseconds.
    pub t_us: f64,
    /// The measurement.
    pub measurement: MarkerMeasurement,
}

/// Why a frame's markers could not be searched (counted; the frame is still tagged).
#[derive(Debug, thiserror::Error)]
pub enum CameraFrontError {
    /// The decode parameters are invalid, or a sensor image could not be decoded from its
    /// frame (bad layout; a missing, corrupt or wrongly sized JPEG Bayer plane).
    #[error(transparent)]
    Decode(#[from] DecodeError),
    /// The marker detector could not be built, or failed on the image or a detection.
    #[error(transparent)]
    Marker(#[from] MarkerError),
}

/// Counters of the camera front end.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct CameraFrontStats {
    /// Sensor images searched.
    pub images: u64,
    /// Markers detected (all sightings).
    pub detections: u64,
    /// Detections that gave no measurement (no range).
    pub unmeasured: u64,
    /// Sensor images that did not decode.
    pub decode_errors: u64,
}

/// Decoder, detector, measurement and keyframe selection.
pub struct CameraFront {
    decoder: Decoder,
    detector: MarkerDetector,
    facing: Vec<usize>,
    measure: MeasureConfig,
    selector: KeyframeSelector<Sighting>,
    image: Mat,
    /// Every measured sighting since the last [`CameraFront::take_sightings`] (the
    /// self-calibration fits the head's mount to all of them, not only the keyframes).
    sightings: Vec<crate::selfcal::MarkerSighting>,
    /// Counters.
    pub stats: CameraFrontStats,
}

impl CameraFront {
    /// A front end decoding with `params`, searching `facing` sensors' images for markers of
    /// `dictionary`, keyframes below `threshold_px`.
    pub fn new(
        params: DecodeParams,
        dictionary: ArucoDictionary,
        facing: Vec<usize>,
        measure: MeasureConfig,
        threshold_px: f64,
    ) -> Result<Self, CameraFrontError> {
        Ok(CameraFront {
            decoder: Decoder::new(params)?,
            detector: MarkerDetector::new(dictionary)?,
            facing,
            measure,
            selector: KeyframeSelector::new(threshold_px),
            image: Mat::default(),
            sightings: Vec::new(),
            stats: CameraFrontStats::default(),
        })
    }

    /// One camera frame exposed at `t_us` on the LIDAR timeline: the keyframes it closes.
    /// A sensor image that fails to decode is counted and treated as a frame without
    /// markers (which closes that sensor's runs: the marker was not seen).
    pub fn frame(
        &mut self,
        frame_id: u64,
        t_us: f64,
        bytes: &[u8],
        mode: Mode,
        rig: &Rig,
    ) -> Vec<Keyframe<Sighting>> {
        let mut out = Vec::new();
        for i in 0..self.facing.len() {
            let sensor = self.facing[i];
            let sightings = match self.search(frame_id, t_us, bytes, mode, sensor, rig) {
                Ok(s) => s,
                Err(e) => {
                    self.stats.decode_errors += 1;
                    log::warn!("frame {frame_id} sensor s{sensor}: {e}");
                    Vec::new()
                }
            };
            out.extend(
                self.selector.frame(
                    sensor,
                    sightings
                        .into_iter()
                        .map(|s| (s.measurement.id, s.measurement.offset_px, s)),
                ),
            );
        }
        out
    }

    /// Sensor `sensor`'s Bayer mosaic of a frame (for the self-calibration's ceiling tracker,
    /// which shares this decoder's buffers).
    pub fn mosaic(
        &mut self,
        bytes: &[u8],
        mode: Mode,
        sensor: usize,
    ) -> Result<&Mat, CameraFrontError> {
        Ok(self.decoder.mosaic(bytes, mode, sensor)?)
    }

    /// OpenCV's conversion code from this head's mosaic to grey.
    pub fn bayer_to_gray(&self) -> i32 {
        crate::camera::decode::gray_conversion_code(self.decoder.params().bayer)
    }

    /// The sightings measured since the last call.
    pub fn take_sightings(&mut self) -> Vec<crate::selfcal::MarkerSighting> {
        std::mem::take(&mut self.sightings)
    }

    /// Closes every open run (end of the stream).
    pub fn finish(&mut self) -> Vec<Keyframe<Sighting>> {
        self.selector.finish()
    }

    fn search(
        &mut self,
        frame_id: u64,
        t_us: f64,
        bytes: &[u8],
        mode: Mode,
        sensor: usize,
        rig: &Rig,
    ) -> Result<Vec<Sighting>, CameraFrontError> {
        self.decoder.bgr(bytes, mode, sensor, &mut self.image)?;
        self.stats.images += 1;
        let found = self.detector.detect(&self.image)?;
        let mut out = Vec::with_capacity(found.len());
        let Some(model) = rig.sensors.get(sensor) else {
            return Ok(out);
        };
        for d in &found {
            self.stats.detections += 1;
            match measure(d, model, &self.measure)? {
                Some(measurement) => {
                    self.sightings.push(crate::selfcal::MarkerSighting {
                        frame_id,
                        sensor,
                        corners: measurement.corners,
                        marker: measurement.id,
                        bearing_rad: measurement.bearing_rad,
                        range_m: measurement.range_m,
                    });
                    out.push(Sighting {
                        frame_id,
                        t_us,
                        measurement,
                    })
                }
                None => self.stats.unmeasured += 1,
            }
        }
        Ok(out)
    }
}
