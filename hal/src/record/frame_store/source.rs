//! Replaying a frame store as a camera source.

use std::path::Path;

use super::reader::FrameStore;
use super::FrameStoreError;
use crate::source::camera::{copy_frame, CameraFrameMeta, CameraSource};

/// Replays a frame store's frames in order, as the camera delivered them, with the recorded
/// metadata (host time, cycle-time stamp, sequence id, mode, dropped). It does not pace: the
/// caller does.
///
/// Like the other replays ([`crate::ladybug::file_source`]), a damaged frame (a CRC mismatch, a
/// record that disagrees with the index) is skipped, logged, counted
/// ([`FrameStoreSource::damaged`]) and added to the next frame's `dropped`.
#[derive(Debug)]
pub struct FrameStoreSource {
    store: FrameStore,
    next: usize,
    damaged: u64,
    pending_dropped: u32,
    max_frame_len: usize,
}

impl FrameStoreSource {
    /// Opens the store in `dir` for replay.
    pub fn open(dir: &Path) -> Result<FrameStoreSource, FrameStoreError> {
        Ok(FrameStoreSource::new(FrameStore::open(dir)?))
    }

    /// Replays an open store from its first frame.
    pub fn new(store: FrameStore) -> FrameStoreSource {
        let max_frame_len = store.max_frame_len();
        FrameStoreSource {
            store,
            next: 0,
            damaged: 0,
            pending_dropped: 0,
            max_frame_len,
        }
    }

    /// The store being replayed.
    pub fn store(&self) -> &FrameStore {
        &self.store
    }

    /// Damaged frames skipped so far.
    pub fn damaged(&self) -> u64 {
        self.damaged
    }
}

impl CameraSource for FrameStoreSource {
    type Error = FrameStoreError;

    fn max_frame_len(&self) -> usize {
        self.max_frame_len
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, FrameStoreError> {
        while self.next < self.store.len() {
            let i = self.next;
            self.next += 1;
            match self.store.frame_checked(i) {
                Ok(Some(frame)) => {
                    let Some(meta) = self.store.meta(i) else {
                        break;
                    };
                    copy_frame(frame, buf);
                    let mut out = meta.to_camera(frame.len());
                    out.dropped = out.dropped.saturating_add(self.pending_dropped);
                    self.pending_dropped = 0;
                    return Ok(Some(out));
                }
                Ok(None) => break,
                Err(e) => {
                    log::warn!("skipping damaged frame: {e}");
                    self.damaged += 1;
                    self.pending_dropped = self.pending_dropped.saturating_add(1);
                }
            }
        }
        Ok(None)
    }
}
