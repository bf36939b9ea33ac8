//! The JPEG files a COLMAP model names (`s{sensor}/{frame_id:06}.jpg`), cut out of the run's
//! frame store: the database only references images, so exporting them decodes each sensor
//! image from its frame-store record and encodes it as a stand-alone colour JPEG.

use std::path::Path;

use hal::record::RunDir;
use opencv::core::Mat;

use super::colmap::image_name;
use super::ExportError;
use crate::camera::decode::encode_jpeg;
use crate::camera::{DecodeParams, Decoder};
use crate::database::TaggedFrame;

/// Writes one JPEG per tagged frame into `dir` from the frame store in `run_dir/camera`;
/// returns the number written.
pub fn export(
    run_dir: &Path,
    frames: &[TaggedFrame],
    params: DecodeParams,
    quality: u8,
    dir: &Path,
) -> Result<usize, ExportError> {
    let run = RunDir::new(run_dir);
    let store_dir = run.camera_dir();
    let store = hal::record::FrameStore::open(&store_dir).map_err(|e| ExportError::Incomplete {
        path: store_dir.clone(),
        detail: format!("cannot open the frame store: {e}"),
    })?;
    let mut decoder = Decoder::new(params).map_err(|e| ExportError::Incomplete {
        path: run.database(),
        detail: format!("the run's decode parameters: {e}"),
    })?;
    let mut bgr = Mat::default();
    for t in frames {
        let (frame_id, sensor) = (t.frame.frame_id, t.frame.sensor);
        let image_err = |detail: String| ExportError::Image {
            frame_id,
            sensor,
            detail,
        };
        let record = usize::try_from(t.frame.store_record)
            .map_err(|_| image_err(format!("record {} out of range", t.frame.store_record)))?;
        let meta = store.meta(record).ok_or_else(|| {
            image_err(format!(
                "the frame store holds {} records, not record {record}",
                store.len()
            ))
        })?;
        let bytes = store
            .frame_checked(record)
            .map_err(|e| image_err(e.to_string()))?
            .ok_or_else(|| image_err(format!("record {record} is missing")))?;
        decoder
            .bgr(bytes, meta.mode, usize::from(sensor), &mut bgr)
            .map_err(|e| image_err(e.to_string()))?;
        let jpeg = encode_jpeg(&bgr, quality).map_err(|e| image_err(e.to_string()))?;
        let path = dir.join(image_name(sensor, frame_id));
        let write_err = |source| ExportError::Write {
            path: path.clone(),
            source,
        };
        if let Some(parent) = path.parent() {
            std::fs::create_dir_all(parent).map_err(write_err)?;
        }
        std::fs::write(&path, jpeg).map_err(write_err)?;
    }
    Ok(frames.len())
}
