//! The rectified sensor image of a geo-tagged frame, out of the run's frame store: the frame's
//! record decoded to colour ([`crate::camera::Decoder`]) and undistorted with its sensor's
//! intrinsics ([`crate::camera::Rectifier`], which keeps the camera matrix), what the index's
//! keypoints are measured in.

use hal::record::FrameStore;
use opencv::core::Mat;
use opencv::prelude::*;

use super::LocalizeError;
use crate::camera::{DecodeParams, Decoder, Intrinsics, RectifierCache};
use crate::database::FrameRow;

/// A rectified image and its pinhole camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RectifiedCamera {
    /// The camera matrix of the rectified image.
    pub camera_matrix: [[f64; 3]; 3],
    /// Width, pixels.
    pub width: u32,
    /// Height, pixels.
    pub height: u32,
}

/// Decodes and rectifies database images, reusing its buffers and undistortion maps.
pub struct ImageReader {
    decoder: Decoder,
    rectifiers: RectifierCache,
    bgr: Mat,
    rectified: Mat,
}

impl std::fmt::Debug for ImageReader {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ImageReader").finish_non_exhaustive()
    }
}

impl ImageReader {
    /// A reader decoding with `params` (the run's camera configuration).
    pub fn new(params: DecodeParams) -> Result<ImageReader, LocalizeError> {
        Ok(ImageReader {
            decoder: Decoder::new(params)
                .map_err(|e| LocalizeError::Image(format!("decode parameters: {e}")))?,
            rectifiers: RectifierCache::new(None),
            bgr: Mat::default(),
            rectified: Mat::default(),
        })
    }

    /// The rectified BGR image of `frame` (sensor intrinsics `lens`, as recorded) and its
    /// camera; the image borrows the reader's buffer until the next call.
    pub fn read(
        &mut self,
        store: &FrameStore,
        frame: &FrameRow,
        lens: &Intrinsics,
    ) -> Result<(&Mat, RectifiedCamera), LocalizeError> {
        let record = usize::try_from(frame.store_record).map_err(|_| {
            LocalizeError::Image(format!("record {} out of range", frame.store_record))
        })?;
        let meta = store.meta(record).ok_or_else(|| {
            LocalizeError::Image(format!("the frame store has no record {record}"))
        })?;
        let bytes = store
            .frame_checked(record)
            .map_err(|e| LocalizeError::Image(e.to_string()))?
            .ok_or_else(|| LocalizeError::Image(format!("record {record} is missing")))?;
        let sensor = usize::from(frame.sensor);
        self.decoder
            .bgr(bytes, meta.mode, sensor, &mut self.bgr)
            .map_err(|e| LocalizeError::Image(e.to_string()))?;
        let rectifier = self
            .rectifiers
            .get(sensor, meta.mode, lens)
            .map_err(|e| LocalizeError::Image(e.to_string()))?;
        let (width, height) = rectifier.size();
        let camera = RectifiedCamera {
            camera_matrix: rectifier.camera_matrix(),
            width,
            height,
        };
        // Without distortion the rectified image is the image: the remap is skipped.
        let image = if lens
            .for_mode(meta.mode)
            .distortion
            .iter()
            .all(|&d| d == 0.0)
        {
            &self.bgr
        } else {
            rectifier
                .rectify(&self.bgr, &mut self.rectified)
                .map_err(|e| LocalizeError::Image(e.to_string()))?;
            &self.rectified
        };
        if (image.cols() as u32, image.rows() as u32) != (width, height) {
            return Err(LocalizeError::Image(format!(
                "the image is {}x{}, its intrinsics are for {width}x{height}",
                image.cols(),
                image.rows()
            )));
        }
        Ok((image, camera))
    }
}
