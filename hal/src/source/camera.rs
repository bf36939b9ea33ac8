//! A source of raw Ladybug3 camera frames.

use crate::ladybug::{CycleTime, Mode};

/// What a source knows about one frame besides its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CameraFrameMeta {
    /// Frame length in bytes. When it exceeds the caller's buffer the frame was truncated to
    /// the buffer (validation is the caller's); a buffer of [`CameraSource::max_frame_len`]
    /// bytes never truncates.
    pub len: usize,
    /// When the frame was taken, on the host timeline: CLOCK_MONOTONIC ns for the live
    /// camera (mapped from its cycle-time stamp), the recording's own time for replays.
    pub t_host_ns: u64,
    /// The IEEE-1394 cycle-time stamp the camera embedded, when it did (FRAME_INFO).
    pub cycle_time: Option<CycleTime>,
    /// The image-info sequence id (frames since the head powered up), when the frame has one
    /// (JPEG modes).
    pub sequence: Option<u32>,
    /// The video mode, i.e. the layout of the bytes.
    pub mode: Mode,
    /// Frames known to be lost between the previous frame and this one (from the sequence
    /// id, and frames the source itself had to discard).
    pub dropped: u32,
}

impl CameraFrameMeta {
    /// True if the frame did not fit a buffer of `buf_len` bytes.
    pub const fn is_truncated(&self, buf_len: usize) -> bool {
        self.len > buf_len
    }
}

/// A source of Ladybug3 frames: the camera through libdc1394, a recording replay (.pgr
/// streams, frame files), or the simulator.
///
/// The caller owns the buffer so that the acquisition hot path never allocates: it sizes it
/// once from [`CameraSource::max_frame_len`] (or lends a shared-memory sample of that size)
/// and the source copies each frame into it exactly once.
pub trait CameraSource {
    /// The backend's own error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// The longest frame this source can produce, bytes: a buffer this long never truncates.
    fn max_frame_len(&self) -> usize;

    /// Writes the next frame into `buf` (truncated to `buf.len()`; `meta.len` still tells the
    /// real length) and returns its metadata, or `Ok(None)` at the end of a finite stream.
    /// A live source never blocks forever: with no frame within its configured timeout it
    /// returns an error.
    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Self::Error>;
}

/// Copies `frame` into `buf`, truncating to the buffer: the one copy every source makes.
/// Returns the number of bytes copied.
pub fn copy_frame(frame: &[u8], buf: &mut [u8]) -> usize {
    let n = frame.len().min(buf.len());
    buf[..n].copy_from_slice(&frame[..n]);
    n
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The smallest possible source: proves the trait is object-safe enough to box per
    /// backend error and that a finite stream ends with `Ok(None)`.
    struct Two(u32);

    impl CameraSource for Two {
        type Error = std::io::Error;
        fn max_frame_len(&self) -> usize {
            8
        }
        fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Self::Error> {
            if self.0 == 2 {
                return Ok(None);
            }
            self.0 += 1;
            let frame = [self.0 as u8; 8];
            copy_frame(&frame, buf);
            Ok(Some(CameraFrameMeta {
                len: frame.len(),
                t_host_ns: self.0 as u64,
                cycle_time: None,
                sequence: Some(self.0),
                mode: Mode::Raw,
                dropped: 0,
            }))
        }
    }

    #[test]
    fn a_finite_source_ends_and_reports_truncation() {
        let mut s = Two(0);
        let mut small = [0u8; 4];
        let m = s.next_frame(&mut small).unwrap().unwrap();
        assert!(m.is_truncated(small.len()));
        assert_eq!(small, [1; 4]);
        let mut buf = vec![0u8; s.max_frame_len()];
        let m = s.next_frame(&mut buf).unwrap().unwrap();
        assert!(!m.is_truncated(buf.len()));
        assert!(s.next_frame(&mut buf).unwrap().is_none());
    }
}
