//! The FLIR (Point Grey) Ladybug3 spherical camera: its frame layouts, its clock, the files its
//! frames are recorded in, and the head's camera model.
//!
//! - [`frame`]: the JPEG frame (Format7 modes 7 and 3): a 1 KiB header with the embedded
//!   IEEE-1394 cycle-time stamp, the image-info block (0xCAFEBABE) and a 24-entry table of
//!   {offset, size} pointing at one grayscale JPEG per sensor and Bayer plane. Zero-copy view
//!   [`Frame`], owned [`Repr`], and the emitter the simulator and the tests use.
//! - [`raw`]: the raw Bayer frames (Format7 modes 0 and 2): six sensor images stacked.
//! - [`cycle_time`]: the 1394 cycle-time register format and its mapping to host time.
//! - [`pgr`]: the vendor SDK's `.pgr` stream files (reader and a matching writer).
//! - [`frame_file`]: one frame per file, as libdc1394's `examples/ladybug.c` writes them.
//! - [`file_source`]: camera sources over those recordings; [`sequence`]: dropped-frame
//!   detection from the sequence id.
//! - [`head`]: the head as a camera model: each sensor's [`Intrinsics`](crate::intrinsics::Intrinsics) and mounting, the buffer
//!   order, the Bayer layout ([`HeadModel`]).
//! - [`jpeg`]: just enough JPEG marker parsing to check a plane and read its size without
//!   decoding it (decoding is the fusion crate's job, never the acquisition hot path's).
//!
//! Sensor and plane numbering everywhere in this module is libdc1394's `examples/ladybug.c`
//! numbering: the table entry of sensor `cam` (0..5) and Bayer plane `k` (0..3) sits at
//! `0x340 + (5 - cam) * 32 + (3 - k) * 8`. Which physical sensor is "cam 0" is not settled by
//! the open sources, so the mapping to truthcart's s0..s5 is configuration (applied above the
//! HAL, in decoding).

pub mod correction;
pub mod cycle_time;
pub mod file_source;
pub mod frame;
pub mod frame_file;
pub mod head;
pub mod jpeg;
pub mod pgr;
pub mod raw;
pub mod sequence;

use std::fmt;
use std::str::FromStr;

pub use correction::RigidCorrection;
pub use cycle_time::CycleTime;
pub use frame::{Entry, Frame, FrameError, ImageInfo, Repr};
pub use head::{BayerCells, BayerPattern, HeadModel, SensorModel};
pub use raw::{RawFrame, RawMode};

/// Sensors in a Ladybug3 head (five around the horizon, one looking up).
pub const SENSORS: usize = 6;
/// Bayer planes per sensor in the JPEG modes (each 2x2 cell of the mosaic split into four
/// quarter-size images).
pub const PLANES: usize = 4;
/// JPEG planes in one frame, the number of entries in the offset table.
pub const SLOTS: usize = SENSORS * PLANES;
/// Width of one sensor's full Bayer mosaic, pixels.
pub const SENSOR_WIDTH: usize = 1616;
/// Height of one sensor's full Bayer mosaic, pixels (half of it in the half-height modes).
pub const SENSOR_HEIGHT: usize = 1232;

/// The Format7 video modes of the Ladybug3 that truthcart supports (LADYBUG3.md's table).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum Mode {
    /// FORMAT7_7: JPEG, 24 planes of 808x616 (full 1616x1232 images), up to 15 fps.
    #[default]
    Jpeg,
    /// FORMAT7_3: JPEG, half height, 24 planes of 808x308 (1616x616 images), up to 30 fps.
    JpegHalfHeight,
    /// FORMAT7_0: raw 8-bit Bayer, six 1616x1232 images stacked (1616x7392), up to 6.5 fps.
    Raw,
    /// FORMAT7_2: raw 8-bit Bayer, six 1616x616 images stacked, up to 13 fps.
    RawHalfHeight,
}

impl Mode {
    /// Every supported mode, JPEG first.
    pub const ALL: [Mode; 4] = [
        Mode::Jpeg,
        Mode::JpegHalfHeight,
        Mode::Raw,
        Mode::RawHalfHeight,
    ];

    /// The Format7 mode number (0..7) the camera is switched to.
    pub const fn format7_index(self) -> u8 {
        match self {
            Mode::Jpeg => 7,
            Mode::JpegHalfHeight => 3,
            Mode::Raw => 0,
            Mode::RawHalfHeight => 2,
        }
    }

    /// The mode for a Format7 mode number, if truthcart supports it.
    pub const fn from_format7_index(index: u8) -> Option<Mode> {
        match index {
            7 => Some(Mode::Jpeg),
            3 => Some(Mode::JpegHalfHeight),
            0 => Some(Mode::Raw),
            2 => Some(Mode::RawHalfHeight),
            _ => None,
        }
    }

    /// True for the JPEG-compressed modes (frames in the [`frame`] layout).
    pub const fn is_jpeg(self) -> bool {
        matches!(self, Mode::Jpeg | Mode::JpegHalfHeight)
    }

    /// True for the half-height modes (images 1616x616).
    pub const fn is_half_height(self) -> bool {
        matches!(self, Mode::JpegHalfHeight | Mode::RawHalfHeight)
    }

    /// Height of one sensor's Bayer mosaic in this mode, pixels (the width is always 1616).
    pub const fn image_height(self) -> usize {
        if self.is_half_height() {
            SENSOR_HEIGHT / 2
        } else {
            SENSOR_HEIGHT
        }
    }

    /// Size of one JPEG Bayer plane in this mode, (width, height) pixels: a quarter of the
    /// mosaic. Meaningless for the raw modes, which have no planes.
    pub const fn plane_size(self) -> (usize, usize) {
        (SENSOR_WIDTH / 2, self.image_height() / 2)
    }

    /// The raw layout of a raw mode, `None` for the JPEG modes.
    pub const fn raw(self) -> Option<RawMode> {
        match self {
            Mode::Raw => Some(RawMode::Full),
            Mode::RawHalfHeight => Some(RawMode::HalfHeight),
            _ => None,
        }
    }

    /// The name used in configuration and on the command line (`"format7_7"`).
    pub const fn as_str(self) -> &'static str {
        match self {
            Mode::Jpeg => "format7_7",
            Mode::JpegHalfHeight => "format7_3",
            Mode::Raw => "format7_0",
            Mode::RawHalfHeight => "format7_2",
        }
    }
}

impl fmt::Display for Mode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A mode name that is not one of `format7_7`, `format7_3`, `format7_0`, `format7_2` (or the
/// bare numbers 7, 3, 0, 2).
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown Ladybug3 video mode {0:?} (expected format7_7, format7_3, format7_0 or format7_2)"
)]
pub struct UnknownMode(pub String);

impl FromStr for Mode {
    type Err = UnknownMode;

    fn from_str(s: &str) -> Result<Mode, UnknownMode> {
        let lower = s.trim().to_ascii_lowercase();
        let number = lower
            .strip_prefix("format7_")
            .or_else(|| lower.strip_prefix("format7-"))
            .unwrap_or(&lower);
        number
            .parse::<u8>()
            .ok()
            .and_then(Mode::from_format7_index)
            .ok_or_else(|| UnknownMode(s.to_owned()))
    }
}

/// The kind of a Ladybug data error, without its details: readers and the capture path count
/// bad frames by kind (`counts[kind as usize]`, see [`ErrorKind::ALL`] and [`ErrorCounts`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum ErrorKind {
    /// A frame shorter than its header or than its mode's layout needs.
    Truncated,
    /// No 0xCAFEBABE image-info fingerprint at 0x010.
    MissingFingerprint,
    /// A table entry whose offset + size reaches past the end of the frame.
    EntryOutOfBounds,
    /// A table entry pointing into the 1 KiB header.
    EntryInHeader,
    /// Two table entries whose byte ranges overlap.
    EntryOverlap,
    /// A plane that does not start with a JPEG start-of-image marker.
    NotJpeg,
    /// A plane whose JPEG headers are damaged (no frame header, impossible sizes).
    CorruptJpeg,
    /// A frame too large for the 32-bit offsets of the table (emitter only).
    TooLarge,
    /// A .pgr file that does not start with `PGRLADYBUGSTREAM`.
    BadSignature,
    /// A .pgr header with values that cannot be right (sizes beyond the file, > 512 key
    /// index entries, ...).
    BadHeader,
    /// A .pgr file that ends inside its header or offset table.
    TruncatedIndex,
    /// A .pgr key index entry pointing outside the file or out of order.
    BadIndex,
    /// A frame file whose length and contents fit no known mode.
    UnknownLayout,
    /// An I/O error reading a file.
    Io,
    /// A plane needed to decode a sensor's image is absent (size 0 in the table).
    MissingPlane,
    /// Decoding failed below the byte layout (the JPEG decoder or demosaicing refused).
    Decode,
}

impl ErrorKind {
    /// Every kind, in declaration order (`ALL[kind as usize] == kind`).
    pub const ALL: [ErrorKind; 16] = [
        ErrorKind::Truncated,
        ErrorKind::MissingFingerprint,
        ErrorKind::EntryOutOfBounds,
        ErrorKind::EntryInHeader,
        ErrorKind::EntryOverlap,
        ErrorKind::NotJpeg,
        ErrorKind::CorruptJpeg,
        ErrorKind::TooLarge,
        ErrorKind::BadSignature,
        ErrorKind::BadHeader,
        ErrorKind::TruncatedIndex,
        ErrorKind::BadIndex,
        ErrorKind::UnknownLayout,
        ErrorKind::Io,
        ErrorKind::MissingPlane,
        ErrorKind::Decode,
    ];

    /// A short stable name for logs and counters (`"truncated"`, `"entry_overlap"`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            ErrorKind::Truncated => "truncated",
            ErrorKind::MissingFingerprint => "missing_fingerprint",
            ErrorKind::EntryOutOfBounds => "entry_out_of_bounds",
            ErrorKind::EntryInHeader => "entry_in_header",
            ErrorKind::EntryOverlap => "entry_overlap",
            ErrorKind::NotJpeg => "not_jpeg",
            ErrorKind::CorruptJpeg => "corrupt_jpeg",
            ErrorKind::TooLarge => "too_large",
            ErrorKind::BadSignature => "bad_signature",
            ErrorKind::BadHeader => "bad_header",
            ErrorKind::TruncatedIndex => "truncated_index",
            ErrorKind::BadIndex => "bad_index",
            ErrorKind::UnknownLayout => "unknown_layout",
            ErrorKind::Io => "io",
            ErrorKind::MissingPlane => "missing_plane",
            ErrorKind::Decode => "decode",
        }
    }
}

impl fmt::Display for ErrorKind {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// Counts of bad frames by [`ErrorKind`], for the summaries of readers, tools and the capture
/// path ("3 frames skipped: 2 entry_overlap, 1 truncated").
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ErrorCounts {
    counts: [u64; ErrorKind::ALL.len()],
}

impl ErrorCounts {
    /// Counts one error of `kind`.
    pub fn record(&mut self, kind: ErrorKind) {
        self.counts[kind as usize] += 1;
    }

    /// How many errors of `kind` were counted.
    pub fn get(&self, kind: ErrorKind) -> u64 {
        self.counts[kind as usize]
    }

    /// All errors counted.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// The kinds seen at least once, with their counts, in [`ErrorKind::ALL`] order.
    pub fn iter(&self) -> impl Iterator<Item = (ErrorKind, u64)> + '_ {
        ErrorKind::ALL
            .iter()
            .map(|&k| (k, self.counts[k as usize]))
            .filter(|&(_, n)| n > 0)
    }
}

impl fmt::Display for ErrorCounts {
    /// `"2 entry_overlap, 1 truncated"`, or `"none"`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let mut first = true;
        for (kind, n) in self.iter() {
            if !first {
                f.write_str(", ")?;
            }
            write!(f, "{n} {kind}")?;
            first = false;
        }
        if first {
            f.write_str("none")?;
        }
        Ok(())
    }
}

/// The metadata the frame's own bytes give: cycle-time stamp, sequence id, and the image-info
/// time (ns since the Unix epoch) when valid.
pub fn frame_meta_fields(
    bytes: &[u8],
    mode: Mode,
) -> (Option<CycleTime>, Option<u32>, Option<u64>) {
    match mode.raw() {
        None => {
            let f = frame::Frame::new_unchecked(bytes);
            if f.check_len().is_err() {
                return (None, None, None);
            }
            (
                f.cycle_time(),
                Some(f.sequence_id()),
                f.image_info().unix_time_ns(),
            )
        }
        Some(raw) => {
            let f = raw::RawFrame::new_unchecked(bytes, raw);
            if f.check_len().is_err() {
                return (None, None, None);
            }
            (f.cycle_time(), None, None)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_round_trip_their_names_and_numbers() {
        for mode in Mode::ALL {
            assert_eq!(Mode::from_format7_index(mode.format7_index()), Some(mode));
            assert_eq!(mode.as_str().parse::<Mode>(), Ok(mode));
            assert_eq!(mode.format7_index().to_string().parse::<Mode>(), Ok(mode));
        }
        assert!("format7_5".parse::<Mode>().is_err());
        assert!("jpeg".parse::<Mode>().is_err());
        assert_eq!(Mode::Jpeg.plane_size(), (808, 616));
        assert_eq!(Mode::JpegHalfHeight.plane_size(), (808, 308));
        assert_eq!(Mode::RawHalfHeight.image_height(), 616);
    }

    #[test]
    fn error_kinds_index_their_table_and_count() {
        for (i, kind) in ErrorKind::ALL.iter().enumerate() {
            assert_eq!(*kind as usize, i);
            assert!(!kind.name().is_empty());
        }
        let mut counts = ErrorCounts::default();
        assert_eq!(counts.to_string(), "none");
        counts.record(ErrorKind::EntryOverlap);
        counts.record(ErrorKind::EntryOverlap);
        counts.record(ErrorKind::Truncated);
        assert_eq!(counts.total(), 3);
        assert_eq!(counts.get(ErrorKind::EntryOverlap), 2);
        assert_eq!(counts.to_string(), "1 truncated, 2 entry_overlap");
    }
}
