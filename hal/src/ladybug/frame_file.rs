//! Single-frame files as libdc1394's own `examples/ladybug.c` writes them: the whole
//! `frame->image` buffer of `frame->total_bytes` bytes, one file per frame, named
//! `<basename>-%05d.raw` (the example also writes each plane as `<basename>-%05d-%d-%d.jpg`;
//! truthcart reads the `.raw` files).
//!
//! The file holds no mode: it is told from the contents. A buffer with the 0xCAFEBABE
//! image-info fingerprint at 0x010 is a JPEG frame (full or half height from its planes' JPEG
//! headers); otherwise a buffer of at least six full mosaics is FORMAT7_0 and one of at least
//! six half-height mosaics FORMAT7_2 (the container may add padding after the image).

use std::fs;
use std::io;
use std::path::{Path, PathBuf};

use super::frame::{self, Frame, FrameError};
use super::{jpeg, ErrorKind, Mode, RawMode, SLOTS};

/// Why a frame file cannot be read.
#[derive(Debug, thiserror::Error)]
pub enum FrameFileError {
    /// Reading the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// Neither a JPEG frame nor long enough for a raw one.
    #[error(
        "{}: {len} bytes with no image-info fingerprint: neither a Ladybug3 JPEG frame nor \
         a raw frame (which needs at least {} bytes)",
        path.display(), RawMode::HalfHeight.frame_len()
    )]
    UnknownLayout {
        /// The file.
        path: PathBuf,
        /// Its length.
        len: usize,
    },
    /// A JPEG frame that is damaged.
    #[error("{}: {source}", path.display())]
    Frame {
        /// The file.
        path: PathBuf,
        /// What is wrong with the frame.
        source: FrameError,
    },
}

impl FrameFileError {
    /// The kind of error, for counting.
    pub fn kind(&self) -> ErrorKind {
        match self {
            FrameFileError::Io { .. } => ErrorKind::Io,
            FrameFileError::UnknownLayout { .. } => ErrorKind::UnknownLayout,
            FrameFileError::Frame { source, .. } => source.kind(),
        }
    }
}

/// Tells the mode of a camera buffer from its contents, validating a JPEG frame on the way
/// (structure and the first present plane's JPEG header, which gives full or half height).
/// `Ok(None)` if it is neither a JPEG frame nor long enough to be a raw one.
pub fn detect_mode(bytes: &[u8]) -> Result<Option<Mode>, FrameError> {
    let looks_jpeg = bytes.len() >= frame::HEADER_LEN
        && Frame::new_unchecked(bytes).fingerprint() == frame::FINGERPRINT;
    if looks_jpeg {
        let f = Frame::new_checked(bytes)?;
        let first = (0..SLOTS).find_map(|s| f.plane_at(s).map(|p| (s, p)));
        let Some((slot, plane)) = first else {
            // No planes at all: nothing tells the height; the full mode is the default.
            return Ok(Some(Mode::Jpeg));
        };
        let info = jpeg::probe(plane).map_err(|e| FrameError::CorruptJpeg {
            slot,
            offset: f.entry_at(slot).offset,
            reason: e.to_string(),
        })?;
        let mode = if info.height as usize == Mode::JpegHalfHeight.plane_size().1 {
            Mode::JpegHalfHeight
        } else {
            Mode::Jpeg
        };
        f.probe_planes(Some(mode.plane_size()))?;
        return Ok(Some(mode));
    }
    if bytes.len() >= RawMode::Full.frame_len() {
        Ok(Some(Mode::Raw))
    } else if bytes.len() >= RawMode::HalfHeight.frame_len() {
        Ok(Some(Mode::RawHalfHeight))
    } else {
        Ok(None)
    }
}

/// Reads a frame file into `buf` (replacing its contents) and tells its mode.
pub fn read_frame_file(path: &Path, buf: &mut Vec<u8>) -> Result<Mode, FrameFileError> {
    buf.clear();
    let data = fs::read(path).map_err(|source| FrameFileError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    *buf = data;
    match detect_mode(buf) {
        Ok(Some(mode)) => Ok(mode),
        Ok(None) => Err(FrameFileError::UnknownLayout {
            path: path.to_path_buf(),
            len: buf.len(),
        }),
        Err(source) => Err(FrameFileError::Frame {
            path: path.to_path_buf(),
            source,
        }),
    }
}

/// The frame number in a `ladybug.c` file name (`test-00042.raw` -> 42): the digits after the
/// last `-` of the file stem.
pub fn frame_number(path: &Path) -> Option<u64> {
    let stem = path.file_stem()?.to_str()?;
    let digits = stem.rsplit('-').next()?;
    if digits.is_empty() || !digits.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    digits.parse().ok()
}

/// Writes one frame file the way `ladybug.c` does (the whole buffer, nothing else).
pub fn write_frame_file(path: &Path, frame: &[u8]) -> io::Result<()> {
    fs::write(path, frame)
}

#[cfg(test)]
mod tests {
    use super::super::frame::{emit_frame, ImageInfo};
    use super::super::jpeg::tests::fake_jpeg;
    use super::super::raw::emit_raw;
    use super::*;

    fn jpeg_frame(h: u16) -> Vec<u8> {
        let planes: Vec<Vec<u8>> = (0..SLOTS).map(|s| fake_jpeg(808, h, 20 + s)).collect();
        let refs: [&[u8]; SLOTS] = std::array::from_fn(|s| planes[s].as_slice());
        let mut out = Vec::new();
        emit_frame(
            0,
            &ImageInfo {
                sequence_id: 3,
                ..Default::default()
            },
            &refs,
            &mut out,
        )
        .unwrap();
        out
    }

    #[test]
    fn modes_are_told_from_contents() {
        let mut full = jpeg_frame(616);
        assert_eq!(detect_mode(&full), Ok(Some(Mode::Jpeg)));
        // Container padding after the frame changes nothing.
        full.resize(full.len() + 10_000, 0);
        assert_eq!(detect_mode(&full), Ok(Some(Mode::Jpeg)));
        assert_eq!(
            detect_mode(&jpeg_frame(308)),
            Ok(Some(Mode::JpegHalfHeight))
        );
        let mosaic = vec![7u8; RawMode::HalfHeight.sensor_len()];
        let mut raw = Vec::new();
        emit_raw(RawMode::HalfHeight, &[&mosaic[..]; 6], None, &mut raw);
        assert_eq!(detect_mode(&raw), Ok(Some(Mode::RawHalfHeight)));
        raw.resize(RawMode::Full.frame_len(), 0);
        assert_eq!(detect_mode(&raw), Ok(Some(Mode::Raw)));
        assert_eq!(detect_mode(&[0u8; 5000]), Ok(None));
        // A JPEG frame with a damaged table is a frame error, not "unknown".
        let mut bad = jpeg_frame(616);
        Frame::new_unchecked(&mut bad[..]).set_entry_at(
            3,
            frame::Entry {
                offset: 0x10,
                size: 4,
            },
        );
        assert_eq!(
            detect_mode(&bad).unwrap_err().kind(),
            ErrorKind::EntryInHeader
        );
        // Planes of the wrong size for either mode.
        assert_eq!(
            detect_mode(&jpeg_frame(100)).unwrap_err().kind(),
            ErrorKind::CorruptJpeg
        );
    }

    #[test]
    fn files_read_back_with_their_frame_numbers() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("test-00042.raw");
        let frame = jpeg_frame(616);
        write_frame_file(&path, &frame).unwrap();
        let mut buf = Vec::new();
        assert_eq!(read_frame_file(&path, &mut buf).unwrap(), Mode::Jpeg);
        assert_eq!(buf, frame);
        assert_eq!(frame_number(&path), Some(42));
        assert_eq!(frame_number(Path::new("a/b-c.raw")), None);
        assert_eq!(frame_number(Path::new("00007.raw")), Some(7));

        let junk = dir.path().join("junk.raw");
        std::fs::write(&junk, b"hello").unwrap();
        let e = read_frame_file(&junk, &mut buf).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::UnknownLayout);
        assert!(e.to_string().contains("junk.raw"));
        let e = read_frame_file(&dir.path().join("missing.raw"), &mut buf).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Io);
    }
}
