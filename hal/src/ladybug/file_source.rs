//! Camera sources over Ladybug3 recording files: `.pgr` streams and `ladybug.c` frame files. They
//! implement [`CameraSource`] like the live camera, so everything above the HAL runs on them
//! unchanged.
//!
//! Damaged frames are skipped, logged, counted by kind ([`PgrSource::errors`],
//! [`FrameFilesSource::errors`]) and added to the next frame's `dropped`; only errors that end
//! the whole stream are returned.

use std::fs::File;
use std::io::{Read, Seek};
use std::path::{Path, PathBuf};
use std::time::UNIX_EPOCH;

use super::frame::Frame;
use super::frame_file::{self, FrameFileError};
use super::pgr::{PgrError, PgrReader, MAX_FRAME_LEN};
use super::sequence::SequenceTracker;
use super::{frame_meta_fields, ErrorCounts};
use crate::source::camera::{copy_frame, CameraFrameMeta, CameraSource};

/// Replays a `.pgr` stream.
pub struct PgrSource<R> {
    reader: PgrReader<R>,
    scratch: Vec<u8>,
    tracker: SequenceTracker,
    errors: ErrorCounts,
    pending_dropped: u32,
    frame_period_ns: u64,
}

impl PgrSource<File> {
    /// Opens a `.pgr` file for replay.
    pub fn open(path: impl AsRef<Path>) -> Result<PgrSource<File>, PgrError> {
        Ok(PgrSource::new(PgrReader::open(path)?))
    }
}

impl<R: Read + Seek> PgrSource<R> {
    /// Replays frames from an open reader.
    pub fn new(reader: PgrReader<R>) -> PgrSource<R> {
        let h = reader.header();
        let hz = if h.frame_rate_hz > 0.0 {
            h.frame_rate_hz as f64
        } else {
            h.frame_rate as f64
        };
        let frame_period_ns = if hz > 0.0 {
            (1e9 / hz) as u64
        } else {
            66_666_667
        };
        PgrSource {
            reader,
            scratch: Vec::new(),
            tracker: SequenceTracker::new(),
            errors: ErrorCounts::default(),
            pending_dropped: 0,
            frame_period_ns,
        }
    }

    /// The underlying reader (header, configuration data).
    pub fn reader(&self) -> &PgrReader<R> {
        &self.reader
    }

    /// Damaged frames skipped so far, by kind.
    pub fn errors(&self) -> &ErrorCounts {
        &self.errors
    }
}

impl<R: Read + Seek> CameraSource for PgrSource<R> {
    type Error = PgrError;

    fn max_frame_len(&self) -> usize {
        match self.reader.mode().raw() {
            Some(raw) => raw.frame_len(),
            None => MAX_FRAME_LEN,
        }
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, PgrError> {
        loop {
            match self.reader.read_frame(&mut self.scratch) {
                Ok(None) => return Ok(None),
                Ok(Some(info)) => {
                    let mode = self.reader.mode();
                    let (cycle_time, sequence, unix_ns) = frame_meta_fields(&self.scratch, mode);
                    let dropped =
                        sequence.map_or(0, |s| self.tracker.observe(s)) + self.pending_dropped;
                    self.pending_dropped = 0;
                    copy_frame(&self.scratch, buf);
                    return Ok(Some(CameraFrameMeta {
                        len: info.len,
                        // The image-info time when the camera/SDK filled it in, else the
                        // nominal frame period from the stream's frame rate.
                        t_host_ns: unix_ns.unwrap_or(info.index * self.frame_period_ns),
                        cycle_time,
                        sequence,
                        mode,
                        dropped,
                    }));
                }
                Err(e) if e.is_frame_error() => {
                    log::warn!("skipping damaged frame: {e}");
                    self.errors.record(e.kind());
                    self.pending_dropped += 1;
                }
                Err(e) => return Err(e),
            }
        }
    }
}

/// Replays frame files (`ladybug.c`'s `<basename>-%05d.raw`), in the order given.
pub struct FrameFilesSource {
    paths: Vec<PathBuf>,
    next: usize,
    scratch: Vec<u8>,
    tracker: SequenceTracker,
    errors: ErrorCounts,
    pending_dropped: u32,
}

impl FrameFilesSource {
    /// Replays `paths` in order (sort them first if they come from a directory listing).
    pub fn new(paths: Vec<PathBuf>) -> FrameFilesSource {
        FrameFilesSource {
            paths,
            next: 0,
            scratch: Vec::new(),
            tracker: SequenceTracker::new(),
            errors: ErrorCounts::default(),
            pending_dropped: 0,
        }
    }

    /// Damaged or unreadable files skipped so far, by kind.
    pub fn errors(&self) -> &ErrorCounts {
        &self.errors
    }

    /// The file the last frame came from.
    pub fn last_path(&self) -> Option<&Path> {
        self.next
            .checked_sub(1)
            .and_then(|i| self.paths.get(i))
            .map(PathBuf::as_path)
    }
}

impl CameraSource for FrameFilesSource {
    type Error = FrameFileError;

    fn max_frame_len(&self) -> usize {
        MAX_FRAME_LEN
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, FrameFileError> {
        while let Some(path) = self.paths.get(self.next) {
            self.next += 1;
            let mode = match frame_file::read_frame_file(path, &mut self.scratch) {
                Ok(mode) => mode,
                Err(e) => {
                    log::warn!("skipping frame file: {e}");
                    self.errors.record(e.kind());
                    self.pending_dropped += 1;
                    continue;
                }
            };
            let (cycle_time, sequence, unix_ns) = frame_meta_fields(&self.scratch, mode);
            // ladybug.c writes each file as it captures, so the modification time stands in
            // for the capture time when the frame carries none.
            let t_host_ns = unix_ns.or_else(|| {
                let modified = std::fs::metadata(path).ok()?.modified().ok()?;
                Some(modified.duration_since(UNIX_EPOCH).ok()?.as_nanos() as u64)
            });
            let dropped = sequence.map_or(0, |s| self.tracker.observe(s)) + self.pending_dropped;
            self.pending_dropped = 0;
            let len = match mode.raw() {
                Some(raw) => raw.frame_len(),
                None => Frame::new_unchecked(&self.scratch[..]).frame_len(),
            };
            copy_frame(&self.scratch[..len], buf);
            return Ok(Some(CameraFrameMeta {
                len,
                t_host_ns: t_host_ns.unwrap_or(0),
                cycle_time,
                sequence,
                mode,
                dropped,
            }));
        }
        Ok(None)
    }
}

#[cfg(test)]
mod tests {
    use super::super::frame::{emit_frame, ImageInfo};
    use super::super::jpeg::tests::fake_jpeg;
    use super::super::pgr::{PgrHeader, PgrWriter};
    use super::super::{CycleTime, ErrorKind, Mode, SLOTS};
    use super::*;
    use std::io::Cursor;

    fn jpeg_frame(seq: u32) -> Vec<u8> {
        let planes: Vec<Vec<u8>> = (0..SLOTS).map(|s| fake_jpeg(808, 616, 10 + s)).collect();
        let refs: [&[u8]; SLOTS] = std::array::from_fn(|s| planes[s].as_slice());
        let info = ImageInfo {
            sequence_id: seq,
            time_seconds: 100 + seq,
            time_microseconds: 5,
            ..Default::default()
        };
        let mut out = Vec::new();
        let stamp = CycleTime::from_parts(seq, 0, 0).unwrap().raw();
        emit_frame(stamp, &info, &refs, &mut out).unwrap();
        out
    }

    #[test]
    fn pgr_replay_yields_meta_and_counts_drops_and_damage() {
        let mut w = PgrWriter::new(
            Cursor::new(Vec::new()),
            PgrHeader::new(Mode::Jpeg, 15.0, 9),
            &[],
        )
        .unwrap();
        let frames: Vec<Vec<u8>> = [0u32, 1, 2, 5, 6].iter().map(|&s| jpeg_frame(s)).collect();
        for f in &frames {
            w.write_frame(f).unwrap();
        }
        let mut bytes = w.finish().unwrap().into_inner();
        // Damage frame 4 (sequence 6): no fingerprint.
        let f4 = bytes.len() - frames[4].len();
        bytes[f4 + 0x10] = 0;
        let mut src = PgrSource::new(PgrReader::new(Cursor::new(bytes), "r.pgr").unwrap());
        let mut buf = vec![0u8; src.max_frame_len()];
        let mut metas = Vec::new();
        while let Some(m) = src.next_frame(&mut buf).unwrap() {
            assert_eq!(&buf[..m.len], frames[metas.len()].as_slice());
            metas.push(m);
        }
        assert_eq!(metas.len(), 4);
        assert_eq!(metas[3].sequence, Some(5));
        assert_eq!(metas[3].dropped, 2);
        assert_eq!(metas[1].t_host_ns, 101_000_005_000);
        assert_eq!(metas[2].cycle_time, CycleTime::from_parts(2, 0, 0));
        assert_eq!(metas[0].mode, Mode::Jpeg);
        assert_eq!(src.errors().total(), 1);
        assert_eq!(src.errors().get(ErrorKind::MissingFingerprint), 1);
    }

    #[test]
    fn frame_files_replay_in_order_and_skip_bad_files() {
        let dir = tempfile::tempdir().unwrap();
        let mut paths = Vec::new();
        for seq in 0..3u32 {
            let p = dir.path().join(format!("test-{seq:05}.raw"));
            let mut f = jpeg_frame(seq);
            f.resize(f.len() + 333, 0); // container padding, as total_bytes includes it
            std::fs::write(&p, &f).unwrap();
            paths.push(p);
        }
        let junk = dir.path().join("test-00003.raw");
        std::fs::write(&junk, b"junk").unwrap();
        paths.insert(2, junk);
        let mut src = FrameFilesSource::new(paths);
        let mut buf = vec![0u8; 1 << 16];
        let mut seqs = Vec::new();
        while let Some(m) = src.next_frame(&mut buf).unwrap() {
            assert_eq!(m.len, jpeg_frame(m.sequence.unwrap()).len());
            seqs.push((m.sequence.unwrap(), m.dropped));
        }
        // The junk file counts as a dropped frame before sequence 2.
        assert_eq!(seqs, vec![(0, 0), (1, 0), (2, 1)]);
        assert_eq!(src.errors().get(ErrorKind::UnknownLayout), 1);
    }
}
