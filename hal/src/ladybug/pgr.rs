//! `.pgr` stream files: what the vendor's Ladybug SDK records (`ladybugWriteImageToStream`),
//! so that runs captured with the vendor tools can be replayed into truthcart.
//!
//! No public specification of the format exists. This reader is built from three sources of
//! different weight, and every field below says which one it rests on:
//!
//! - **(L)** LADYBUG3.md (the project's authoritative notes): a 16-byte ASCII signature
//!   `PGRLADYBUGSTREAM`, then a little-endian header holding, in this order, the version,
//!   frame rate, base and head serial, data format, resolution, Bayer format, config-data
//!   size, number of images, key index entries every 50 frames, stream data offset, GPS
//!   offset/size and an offset table; then the calibration blob; then the frames, each one raw
//!   camera buffer (the [`frame`] layout in the JPEG modes).
//! - **(D)** An open-source re-declaration of the SDK's `LadybugStreamHeadInfo` structure and
//!   its enums, and open-source readers of these files. From them come the exact offsets
//!   below (25 reserved words after the serials, a padding-size word before the data
//!   format), the enum values of the data format and Bayer format, a 512-entry offset table
//!   filling 0x400..0xC00 and stored *backwards* (the first image's offset is the last
//!   entry), and, from version 7 on, a frame-header-size word at 0x0B0 and a float frame rate
//!   at 0x0F0.
//! - **(A)** Assumptions of this reader, not backed by either: the calibration blob starts
//!   right after the header at 0xC00; a JPEG frame ends where its last plane ends (its table's
//!   `max(offset + size)`) and is followed by `padding_size` bytes; a raw frame is exactly six
//!   mosaics. Because the padding rule is the weakest link, the reader does not trust it
//!   blindly: when the next frame's 0xCAFEBABE fingerprint is not where the arithmetic says,
//!   it scans forward for the next fingerprint whose offset table fits the file (as open
//!   viewers of these files do) and reports the bytes skipped.
//!
//! ```text
//! 0x000  [16]  "PGRLADYBUGSTREAM"                                   (L)
//! 0x010  u32   stream version                                       (L)(D)
//! 0x014  u32   frame rate (integer Hz)                              (L)(D)
//! 0x018  u32   base unit serial (= head serial on a Ladybug3)       (L)(D)
//! 0x01C  u32   head serial                                          (L)(D)
//! 0x020  [25]  reserved u32                                         (D)
//! 0x084  u32   padding size after each image                        (D)
//! 0x088  u32   data format (LadybugDataFormat)                      (L)(D)
//! 0x08C  u32   resolution (LadybugResolution; 8 = 1616x1232)        (L)(D)
//! 0x090  u32   Bayer format (LadybugStippledFormat)                 (L)(D)
//! 0x094  u32   configuration data size                              (L)(D)
//! 0x098  u32   number of images in this file                        (L)(D)
//! 0x09C  u32   number of key index entries used (<= 512)            (L)(D)
//! 0x0A0  u32   key index increment (50)                             (L)(D)
//! 0x0A4  u32   stream data offset (first image)                     (L)(D)
//! 0x0A8  u32   GPS summary data offset                              (L)(D)
//! 0x0AC  u32   GPS summary data size                                (L)(D)
//! 0x0B0  u32   frame header size (version >= 7; 0 = none)           (D)
//! 0x0F0  f32   frame rate (version >= 7)                            (D)
//! 0x400  [512] u32 offset table: entry 511 - j = offset of image j * increment   (L)(D)
//! 0xC00        configuration (calibration) data                     (L)(A)
//! ```
//!
//! [`PgrWriter`] writes exactly this layout; the tests round-trip through it.

use std::fs::File;
use std::io::{self, Read, Seek, SeekFrom, Write};
use std::path::{Path, PathBuf};

use super::frame::{self, Frame, FrameError, FINGERPRINT};
use super::{ErrorKind, Mode, RawMode};

/// The file signature.
pub const SIGNATURE: &[u8; 16] = b"PGRLADYBUGSTREAM";
/// Signature plus header plus offset table: where the configuration data starts.
pub const HEADER_LEN: usize = 0xC00;
/// Entries in the offset table.
pub const KEY_INDEX_SLOTS: usize = 512;
/// The SDK's key index increment.
pub const DEFAULT_INCREMENT: u32 = 50;
/// Largest frame this reader will read (a corrupt table could claim 4 GiB): the largest
/// Format7 container of the Ladybug3, 1616 x 7392 bytes, with room to spare.
pub const MAX_FRAME_LEN: usize = 32 << 20;

mod field {
    pub type Field = core::ops::Range<usize>;
    pub const SIGNATURE: Field = 0x000..0x010;
    pub const VERSION: usize = 0x010;
    pub const FRAME_RATE: usize = 0x014;
    pub const SERIAL_BASE: usize = 0x018;
    pub const SERIAL_HEAD: usize = 0x01C;
    pub const PADDING_SIZE: usize = 0x084;
    pub const DATA_FORMAT: usize = 0x088;
    pub const RESOLUTION: usize = 0x08C;
    pub const STIPPLED_FORMAT: usize = 0x090;
    pub const CONFIG_SIZE: usize = 0x094;
    pub const IMAGE_COUNT: usize = 0x098;
    pub const KEY_INDEX_COUNT: usize = 0x09C;
    pub const INCREMENT: usize = 0x0A0;
    pub const STREAM_DATA_OFFSET: usize = 0x0A4;
    pub const GPS_OFFSET: usize = 0x0A8;
    pub const GPS_SIZE: usize = 0x0AC;
    pub const FRAME_HEADER_SIZE: usize = 0x0B0;
    pub const FRAME_RATE_F32: usize = 0x0F0;
    pub const OFFSET_TABLE: usize = 0x400;
}

/// The stream version from which the frame-header-size and float frame-rate fields exist (D).
pub const VERSION_WITH_FRAME_HEADER: u32 = 7;

/// `LadybugDataFormat` (D): how images are stored in the stream.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum DataFormat {
    /// 0: pixel-interleaved six images (Ladybug1 only).
    Interleaved,
    /// 1: six raw mosaics one after the other (FORMAT7_0).
    Sequential,
    /// 2: the sequential buffer JPEG-compressed as one image (monochrome heads).
    SequentialJpeg,
    /// 3: sequential, each image split into its 4 Bayer planes, uncompressed.
    ColorSepSequential,
    /// 4: sequential, 4 Bayer planes per sensor, JPEG (FORMAT7_7).
    ColorSepSequentialJpeg,
    /// 5: [`DataFormat::Sequential`] at half height (FORMAT7_2).
    SequentialHalfHeight,
    /// 6: [`DataFormat::ColorSepSequentialJpeg`] at half height (FORMAT7_3).
    ColorSepSequentialHalfHeightJpeg,
    /// Any other value.
    Unknown(u32),
}

impl DataFormat {
    /// The format for a header value.
    pub const fn from_raw(v: u32) -> DataFormat {
        match v {
            0 => DataFormat::Interleaved,
            1 => DataFormat::Sequential,
            2 => DataFormat::SequentialJpeg,
            3 => DataFormat::ColorSepSequential,
            4 => DataFormat::ColorSepSequentialJpeg,
            5 => DataFormat::SequentialHalfHeight,
            6 => DataFormat::ColorSepSequentialHalfHeightJpeg,
            other => DataFormat::Unknown(other),
        }
    }

    /// The header value.
    pub const fn raw(self) -> u32 {
        match self {
            DataFormat::Interleaved => 0,
            DataFormat::Sequential => 1,
            DataFormat::SequentialJpeg => 2,
            DataFormat::ColorSepSequential => 3,
            DataFormat::ColorSepSequentialJpeg => 4,
            DataFormat::SequentialHalfHeight => 5,
            DataFormat::ColorSepSequentialHalfHeightJpeg => 6,
            DataFormat::Unknown(v) => v,
        }
    }

    /// The Ladybug3 video mode that produces this format, if truthcart reads it.
    pub const fn mode(self) -> Option<Mode> {
        match self {
            DataFormat::Sequential => Some(Mode::Raw),
            DataFormat::SequentialHalfHeight => Some(Mode::RawHalfHeight),
            DataFormat::ColorSepSequentialJpeg => Some(Mode::Jpeg),
            DataFormat::ColorSepSequentialHalfHeightJpeg => Some(Mode::JpegHalfHeight),
            _ => None,
        }
    }

    /// The stream format recording `mode`.
    pub const fn for_mode(mode: Mode) -> DataFormat {
        match mode {
            Mode::Raw => DataFormat::Sequential,
            Mode::RawHalfHeight => DataFormat::SequentialHalfHeight,
            Mode::Jpeg => DataFormat::ColorSepSequentialJpeg,
            Mode::JpegHalfHeight => DataFormat::ColorSepSequentialHalfHeightJpeg,
        }
    }
}

/// `LadybugStippledFormat` (D): the Bayer layout the SDK recorded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum StippledFormat {
    /// 0.
    Bggr,
    /// 1.
    Gbrg,
    /// 2.
    Grbg,
    /// 3.
    Rggb,
    /// 4: the camera's default.
    Default,
    /// Any other value.
    Unknown(u32),
}

impl StippledFormat {
    /// The format for a header value.
    pub const fn from_raw(v: u32) -> StippledFormat {
        match v {
            0 => StippledFormat::Bggr,
            1 => StippledFormat::Gbrg,
            2 => StippledFormat::Grbg,
            3 => StippledFormat::Rggb,
            4 => StippledFormat::Default,
            other => StippledFormat::Unknown(other),
        }
    }

    /// The header value.
    pub const fn raw(self) -> u32 {
        match self {
            StippledFormat::Bggr => 0,
            StippledFormat::Gbrg => 1,
            StippledFormat::Grbg => 2,
            StippledFormat::Rggb => 3,
            StippledFormat::Default => 4,
            StippledFormat::Unknown(v) => v,
        }
    }
}

/// `LadybugResolution` value of the Ladybug3's 1616x1232 sensors (D).
pub const RESOLUTION_1616X1232: u32 = 8;

/// The parsed header of a .pgr file.
#[derive(Debug, Clone, PartialEq)]
pub struct PgrHeader {
    /// Stream file version.
    pub version: u32,
    /// Frame rate, whole Hz (the compressor rate in older versions).
    pub frame_rate: u32,
    /// Base unit serial number.
    pub serial_base: u32,
    /// Head serial number.
    pub serial_head: u32,
    /// Bytes of padding after each image (D)(A).
    pub padding_size: u32,
    /// How images are stored.
    pub data_format: DataFormat,
    /// `LadybugResolution` value.
    pub resolution: u32,
    /// Bayer layout.
    pub stippled_format: StippledFormat,
    /// Bytes of configuration (calibration) data.
    pub config_size: u32,
    /// Images in this file.
    pub image_count: u32,
    /// Images between key index entries.
    pub increment: u32,
    /// Offset of the first image.
    pub stream_data_offset: u32,
    /// Offset of the GPS summary block (0 = none).
    pub gps_offset: u32,
    /// Size of the GPS summary block.
    pub gps_size: u32,
    /// Internal frame header size (version >= 7, else 0).
    pub frame_header_size: u32,
    /// Float frame rate (version >= 7, else 0.0).
    pub frame_rate_hz: f32,
    /// Key index in image order: `key_index[j]` is the offset of image `j * increment`.
    pub key_index: Vec<u32>,
}

impl PgrHeader {
    /// A header for a new stream written by [`PgrWriter`] (counts and index are filled in
    /// when it finishes).
    pub fn new(mode: Mode, frame_rate_hz: f32, serial_head: u32) -> PgrHeader {
        PgrHeader {
            version: VERSION_WITH_FRAME_HEADER,
            frame_rate: frame_rate_hz.round() as u32,
            serial_base: serial_head,
            serial_head,
            padding_size: 0,
            data_format: DataFormat::for_mode(mode),
            resolution: RESOLUTION_1616X1232,
            stippled_format: StippledFormat::Rggb,
            config_size: 0,
            image_count: 0,
            increment: DEFAULT_INCREMENT,
            stream_data_offset: HEADER_LEN as u32,
            gps_offset: 0,
            gps_size: 0,
            frame_header_size: 0,
            frame_rate_hz,
            key_index: Vec::new(),
        }
    }

    /// Parses the first [`HEADER_LEN`] bytes of a file. `path` is for error messages only.
    pub fn parse(bytes: &[u8], path: &Path) -> Result<PgrHeader, PgrError> {
        let path_buf = || path.to_path_buf();
        let sig_len = bytes.len().min(SIGNATURE.len());
        if bytes[..sig_len] != SIGNATURE[..sig_len] {
            return Err(PgrError::BadSignature {
                path: path_buf(),
                found: String::from_utf8_lossy(&bytes[..sig_len]).into_owned(),
            });
        }
        if bytes.len() < HEADER_LEN {
            return Err(PgrError::TruncatedIndex {
                path: path_buf(),
                len: bytes.len() as u64,
                need: HEADER_LEN as u64,
            });
        }
        debug_assert_eq!(&bytes[field::SIGNATURE], SIGNATURE);
        let u = |at: usize| {
            u32::from_le_bytes([bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]])
        };
        let version = u(field::VERSION);
        let key_count = u(field::KEY_INDEX_COUNT);
        let bad = |field: &'static str, value: u64, reason: String| PgrError::BadHeader {
            path: path_buf(),
            field,
            value,
            reason,
        };
        if key_count as usize > KEY_INDEX_SLOTS {
            return Err(bad(
                "key index entries",
                key_count as u64,
                format!("at most {KEY_INDEX_SLOTS}"),
            ));
        }
        let increment = u(field::INCREMENT);
        if increment == 0 && key_count > 1 {
            return Err(bad(
                "key index increment",
                0,
                "0 with more than one key index entry".into(),
            ));
        }
        let config_size = u(field::CONFIG_SIZE);
        let stream_data_offset = u(field::STREAM_DATA_OFFSET);
        let config_end = HEADER_LEN as u64 + config_size as u64;
        if (stream_data_offset as u64) < config_end {
            return Err(bad(
                "stream data offset",
                stream_data_offset as u64,
                format!("inside the header and {config_size}-byte configuration data (ends at {config_end:#x})"),
            ));
        }
        let key_index = (0..key_count as usize)
            .map(|j| u(field::OFFSET_TABLE + 4 * (KEY_INDEX_SLOTS - 1 - j)))
            .collect();
        let (frame_header_size, frame_rate_hz) = if version >= VERSION_WITH_FRAME_HEADER {
            let f = f32::from_bits(u(field::FRAME_RATE_F32));
            (
                u(field::FRAME_HEADER_SIZE),
                if f.is_finite() { f } else { 0.0 },
            )
        } else {
            (0, 0.0)
        };
        Ok(PgrHeader {
            version,
            frame_rate: u(field::FRAME_RATE),
            serial_base: u(field::SERIAL_BASE),
            serial_head: u(field::SERIAL_HEAD),
            padding_size: u(field::PADDING_SIZE),
            data_format: DataFormat::from_raw(u(field::DATA_FORMAT)),
            resolution: u(field::RESOLUTION),
            stippled_format: StippledFormat::from_raw(u(field::STIPPLED_FORMAT)),
            config_size,
            image_count: u(field::IMAGE_COUNT),
            increment,
            stream_data_offset,
            gps_offset: u(field::GPS_OFFSET),
            gps_size: u(field::GPS_SIZE),
            frame_header_size,
            frame_rate_hz,
            key_index,
        })
    }

    /// Writes the header into `out` (signature included; reserved space zeroed).
    ///
    /// # Panics
    /// If `key_index` has more than 512 entries.
    pub fn emit(&self, out: &mut [u8; HEADER_LEN]) {
        assert!(
            self.key_index.len() <= KEY_INDEX_SLOTS,
            "pgr key index too long"
        );
        out.fill(0);
        out[field::SIGNATURE].copy_from_slice(SIGNATURE);
        let mut w = |at: usize, v: u32| out[at..at + 4].copy_from_slice(&v.to_le_bytes());
        w(field::VERSION, self.version);
        w(field::FRAME_RATE, self.frame_rate);
        w(field::SERIAL_BASE, self.serial_base);
        w(field::SERIAL_HEAD, self.serial_head);
        w(field::PADDING_SIZE, self.padding_size);
        w(field::DATA_FORMAT, self.data_format.raw());
        w(field::RESOLUTION, self.resolution);
        w(field::STIPPLED_FORMAT, self.stippled_format.raw());
        w(field::CONFIG_SIZE, self.config_size);
        w(field::IMAGE_COUNT, self.image_count);
        w(field::KEY_INDEX_COUNT, self.key_index.len() as u32);
        w(field::INCREMENT, self.increment);
        w(field::STREAM_DATA_OFFSET, self.stream_data_offset);
        w(field::GPS_OFFSET, self.gps_offset);
        w(field::GPS_SIZE, self.gps_size);
        if self.version >= VERSION_WITH_FRAME_HEADER {
            w(field::FRAME_HEADER_SIZE, self.frame_header_size);
            w(field::FRAME_RATE_F32, self.frame_rate_hz.to_bits());
        }
        for (j, &off) in self.key_index.iter().enumerate() {
            w(field::OFFSET_TABLE + 4 * (KEY_INDEX_SLOTS - 1 - j), off);
        }
    }

    /// The Ladybug3 mode of the stream's images, if truthcart reads its data format.
    pub fn mode(&self) -> Option<Mode> {
        self.data_format.mode()
    }
}

/// Why a .pgr file cannot be read, with the file and the offending field, index entry or frame.
#[derive(Debug, thiserror::Error)]
pub enum PgrError {
    /// Reading the file failed.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The I/O error.
        source: io::Error,
    },
    /// The file does not start with `PGRLADYBUGSTREAM`.
    #[error("{}: not a Ladybug stream file: signature {found:?}, expected \"PGRLADYBUGSTREAM\"", path.display())]
    BadSignature {
        /// The file.
        path: PathBuf,
        /// What the first 16 bytes say (lossy UTF-8).
        found: String,
    },
    /// The file ends inside the header or its offset table.
    #[error("{}: truncated in the header/offset table: {len} bytes, need {need}", path.display())]
    TruncatedIndex {
        /// The file.
        path: PathBuf,
        /// File length.
        len: u64,
        /// Bytes needed.
        need: u64,
    },
    /// A header field with an impossible value.
    #[error("{}: bad header field {field} = {value}: {reason}", path.display())]
    BadHeader {
        /// The file.
        path: PathBuf,
        /// The field's name.
        field: &'static str,
        /// Its value.
        value: u64,
        /// Why it cannot be right.
        reason: String,
    },
    /// A key index entry pointing outside the image data or out of order.
    #[error("{}: key index entry {entry} (image {image}) = {offset:#x}: {reason}", path.display())]
    BadIndex {
        /// The file.
        path: PathBuf,
        /// Entry number in image order.
        entry: usize,
        /// The image it indexes.
        image: u64,
        /// The offset stored.
        offset: u32,
        /// What is wrong.
        reason: String,
    },
    /// A data format truthcart does not read.
    #[error("{}: data format {format:?} is not a Ladybug3 format truthcart reads", path.display())]
    UnsupportedFormat {
        /// The file.
        path: PathBuf,
        /// The format.
        format: DataFormat,
    },
    /// A frame that is damaged.
    #[error("{} frame {index} at offset {offset:#x}: {source}", path.display())]
    Frame {
        /// The file.
        path: PathBuf,
        /// Frame number in the file.
        index: u64,
        /// Its offset.
        offset: u64,
        /// What is wrong with it.
        source: FrameError,
    },
}

impl PgrError {
    /// The kind of error, for counting.
    pub fn kind(&self) -> ErrorKind {
        match self {
            PgrError::Io { .. } => ErrorKind::Io,
            PgrError::BadSignature { .. } => ErrorKind::BadSignature,
            PgrError::TruncatedIndex { .. } => ErrorKind::TruncatedIndex,
            PgrError::BadHeader { .. } | PgrError::UnsupportedFormat { .. } => ErrorKind::BadHeader,
            PgrError::BadIndex { .. } => ErrorKind::BadIndex,
            PgrError::Frame { source, .. } => source.kind(),
        }
    }

    /// True if reading can go on with the next frame (a damaged frame), false if the file as
    /// a whole is unusable.
    pub fn is_frame_error(&self) -> bool {
        matches!(self, PgrError::Frame { .. })
    }
}

/// Where one frame read from a stream came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PgrFrameInfo {
    /// Frame number in the file (damaged frames count).
    pub index: u64,
    /// Offset of the frame in the file.
    pub offset: u64,
    /// Frame length, bytes (without padding).
    pub len: usize,
    /// Bytes skipped to find this frame where the layout arithmetic did not (0 normally).
    pub skipped: u64,
}

/// A sequential reader of a .pgr stream over any seekable byte source (a file, or memory in
/// tests and fuzzing). Reads headers and frames with plain reads, no mapping: a file truncated
/// under the reader gives an error, not SIGBUS.
pub struct PgrReader<R> {
    source: R,
    path: PathBuf,
    file_len: u64,
    header: PgrHeader,
    mode: Mode,
    config: Vec<u8>,
    /// Offset of the next frame by the layout arithmetic.
    next_offset: u64,
    next_index: u64,
    /// End of image data: the GPS block if there is one, else the end of the file.
    data_end: u64,
    done: bool,
}

impl PgrReader<File> {
    /// Opens a .pgr file and reads its header, index and configuration data.
    pub fn open(path: impl AsRef<Path>) -> Result<PgrReader<File>, PgrError> {
        let path = path.as_ref();
        let file = File::open(path).map_err(|source| PgrError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        PgrReader::new(file, path)
    }
}

impl<R: Read + Seek> PgrReader<R> {
    /// Reads the header, index and configuration data from `source`; `path` names it in
    /// errors.
    pub fn new(mut source: R, path: impl AsRef<Path>) -> Result<PgrReader<R>, PgrError> {
        let path = path.as_ref().to_path_buf();
        let io_err = |source: io::Error| PgrError::Io {
            path: path.clone(),
            source,
        };
        let file_len = source.seek(SeekFrom::End(0)).map_err(io_err)?;
        source.seek(SeekFrom::Start(0)).map_err(io_err)?;
        let mut head = vec![0u8; HEADER_LEN.min(file_len as usize)];
        source.read_exact(&mut head).map_err(io_err)?;
        let header = PgrHeader::parse(&head, &path)?;
        let mode = header.mode().ok_or_else(|| PgrError::UnsupportedFormat {
            path: path.clone(),
            format: header.data_format,
        })?;
        let bad = |field: &'static str, value: u64, reason: String| PgrError::BadHeader {
            path: path.clone(),
            field,
            value,
            reason,
        };
        if header.stream_data_offset as u64 > file_len {
            return Err(bad(
                "stream data offset",
                header.stream_data_offset as u64,
                format!("past the end of the {file_len}-byte file"),
            ));
        }
        let data_end = if header.gps_offset != 0 {
            let gps_end = header.gps_offset as u64 + header.gps_size as u64;
            if (header.gps_offset as u64) < header.stream_data_offset as u64 || gps_end > file_len {
                return Err(bad(
                    "GPS data offset",
                    header.gps_offset as u64,
                    format!(
                        "GPS block {:#x}..{gps_end:#x} outside the image data {:#x}..{file_len:#x}",
                        header.gps_offset, header.stream_data_offset
                    ),
                ));
            }
            header.gps_offset as u64
        } else {
            file_len
        };
        let mut previous = 0u32;
        for (entry, &offset) in header.key_index.iter().enumerate() {
            let image = entry as u64 * header.increment as u64;
            let reason = if (offset as u64) < header.stream_data_offset as u64 {
                Some(format!(
                    "before the stream data at {:#x}",
                    header.stream_data_offset
                ))
            } else if offset as u64 >= data_end {
                Some(format!("past the end of the image data at {data_end:#x}"))
            } else if entry > 0 && offset <= previous {
                Some(format!("not after entry {} ({previous:#x})", entry - 1))
            } else {
                None
            };
            if let Some(reason) = reason {
                return Err(PgrError::BadIndex {
                    path: path.clone(),
                    entry,
                    image,
                    offset,
                    reason,
                });
            }
            previous = offset;
        }
        let mut config = vec![0u8; header.config_size as usize];
        source
            .seek(SeekFrom::Start(HEADER_LEN as u64))
            .map_err(io_err)?;
        source.read_exact(&mut config).map_err(io_err)?;
        let next_offset = header
            .key_index
            .first()
            .copied()
            .unwrap_or(header.stream_data_offset) as u64;
        Ok(PgrReader {
            source,
            path,
            file_len,
            mode,
            config,
            next_offset,
            next_index: 0,
            data_end,
            done: false,
            header,
        })
    }

    /// The parsed header.
    pub fn header(&self) -> &PgrHeader {
        &self.header
    }

    /// The video mode of the stream's frames.
    pub fn mode(&self) -> Mode {
        self.mode
    }

    /// The configuration (calibration) data the SDK stored.
    pub fn config_data(&self) -> &[u8] {
        &self.config
    }

    /// Length of the file, bytes.
    pub fn file_len(&self) -> u64 {
        self.file_len
    }

    /// The file this reader reads (for messages).
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Reads the next frame into `buf` (resized to the frame length). `Ok(None)` at the end of
    /// the stream. A damaged frame is an `Err` with [`PgrError::is_frame_error`]; reading may
    /// go on after it (the reader resynchronises on the next fingerprint).
    pub fn read_frame(&mut self, buf: &mut Vec<u8>) -> Result<Option<PgrFrameInfo>, PgrError> {
        if self.done
            || (self.header.image_count != 0 && self.next_index >= self.header.image_count as u64)
        {
            self.done = true;
            return Ok(None);
        }
        let index = self.next_index;
        let result = match self.mode.raw() {
            Some(raw) => self.read_raw(raw, index, buf),
            None => self.read_jpeg(index, buf),
        };
        match &result {
            Ok(Some(_)) | Err(PgrError::Frame { .. }) => self.next_index += 1,
            Ok(None) => self.done = true,
            Err(_) => self.done = true,
        }
        result
    }

    fn io_err(&self, source: io::Error) -> PgrError {
        PgrError::Io {
            path: self.path.clone(),
            source,
        }
    }

    fn frame_err(&self, index: u64, offset: u64, source: FrameError) -> PgrError {
        PgrError::Frame {
            path: self.path.clone(),
            index,
            offset,
            source,
        }
    }

    fn read_at(&mut self, offset: u64, buf: &mut [u8]) -> Result<(), PgrError> {
        self.source
            .seek(SeekFrom::Start(offset))
            .map_err(|e| self.io_err(e))?;
        self.source.read_exact(buf).map_err(|e| self.io_err(e))
    }

    fn read_raw(
        &mut self,
        raw: RawMode,
        index: u64,
        buf: &mut Vec<u8>,
    ) -> Result<Option<PgrFrameInfo>, PgrError> {
        let offset = self.next_offset + self.header.frame_header_size as u64;
        let len = raw.frame_len();
        let remaining = self.data_end.saturating_sub(offset);
        if remaining == 0 {
            return Ok(None);
        }
        if remaining < len as u64 {
            self.done = true;
            return Err(self.frame_err(
                index,
                offset,
                FrameError::Truncated {
                    len: remaining as usize,
                    need: len,
                },
            ));
        }
        buf.resize(len, 0);
        self.read_at(offset, buf)?;
        self.next_offset = offset + len as u64 + self.header.padding_size as u64;
        Ok(Some(PgrFrameInfo {
            index,
            offset,
            len,
            skipped: 0,
        }))
    }

    /// True if a JPEG frame header plausibly starts at `offset`: the fingerprint is there and
    /// every present table entry fits inside the image data.
    fn jpeg_header_at(
        &mut self,
        offset: u64,
        head: &mut [u8; frame::HEADER_LEN],
    ) -> Result<bool, PgrError> {
        if offset + frame::HEADER_LEN as u64 > self.data_end {
            return Ok(false);
        }
        self.read_at(offset, head)?;
        let f = Frame::new_unchecked(&head[..]);
        if f.fingerprint() != FINGERPRINT {
            return Ok(false);
        }
        let room = self.data_end - offset;
        Ok((0..super::SLOTS).all(|s| {
            let e = f.entry_at(s);
            !e.is_present() || (e.offset as usize >= frame::HEADER_LEN && e.end() <= room)
        }))
    }

    /// Scans forward from `from` for the next offset where [`Self::jpeg_header_at`] holds.
    fn resync(
        &mut self,
        from: u64,
        head: &mut [u8; frame::HEADER_LEN],
    ) -> Result<Option<u64>, PgrError> {
        const CHUNK: usize = 1 << 20;
        let needle = FINGERPRINT.to_be_bytes();
        let fp_at = 0x10u64; // the fingerprint's offset inside a frame
        let mut chunk = vec![0u8; CHUNK];
        let mut pos = from + fp_at;
        while pos + 4 <= self.data_end {
            let n = CHUNK.min((self.data_end - pos) as usize);
            self.read_at(pos, &mut chunk[..n])?;
            let mut i = 0;
            while i + 4 <= n {
                if chunk[i..i + 4] == needle {
                    let candidate = pos + i as u64 - fp_at;
                    if self.jpeg_header_at(candidate, head)? {
                        return Ok(Some(candidate));
                    }
                }
                i += 1;
            }
            // Overlap by 3 bytes so that a fingerprint across the chunk border is found.
            if n < 4 {
                break;
            }
            pos += (n - 3) as u64;
        }
        Ok(None)
    }

    fn read_jpeg(
        &mut self,
        index: u64,
        buf: &mut Vec<u8>,
    ) -> Result<Option<PgrFrameInfo>, PgrError> {
        let mut head = [0u8; frame::HEADER_LEN];
        let expected = self.next_offset;
        if expected >= self.data_end {
            return Ok(None);
        }
        let mut offset = expected;
        let mut found = self.jpeg_header_at(offset, &mut head)?;
        if !found && self.header.frame_header_size != 0 {
            offset = expected + self.header.frame_header_size as u64;
            found = self.jpeg_header_at(offset, &mut head)?;
        }
        if !found {
            match self.resync(expected, &mut head)? {
                Some(at) => offset = at,
                None => {
                    // Nothing after this point looks like a frame. Trailing zero padding is a
                    // normal end; anything else is a damaged last frame.
                    let tail = self.data_end - expected;
                    self.done = true;
                    if tail < frame::HEADER_LEN as u64 {
                        return Ok(None);
                    }
                    let n = frame::HEADER_LEN;
                    self.read_at(expected, &mut head[..n])?;
                    if head.iter().all(|&b| b == 0) {
                        return Ok(None);
                    }
                    // Say what is wrong with it: no fingerprint, or a table reaching past
                    // the end of the file (a stream cut short).
                    let f = Frame::new_unchecked(&head[..]);
                    let found = f.fingerprint();
                    let err = if found != FINGERPRINT {
                        FrameError::MissingFingerprint { found }
                    } else {
                        FrameError::Truncated {
                            len: tail as usize,
                            need: f.frame_len(),
                        }
                    };
                    return Err(self.frame_err(index, expected, err));
                }
            }
        }
        let skipped = offset - expected;
        if skipped > self.header.frame_header_size as u64 {
            log::debug!(
                "{}: frame {index}: skipped {skipped} bytes at {expected:#x} to the next fingerprint",
                self.path.display()
            );
        }
        let len = Frame::new_unchecked(&head[..]).frame_len();
        if len > MAX_FRAME_LEN {
            self.next_offset = offset + 4;
            return Err(self.frame_err(index, offset, FrameError::TooLarge { len: len as u64 }));
        }
        buf.resize(len, 0);
        buf[..frame::HEADER_LEN].copy_from_slice(&head);
        self.read_at(
            offset + frame::HEADER_LEN as u64,
            &mut buf[frame::HEADER_LEN..],
        )?;
        match Frame::new_checked(&buf[..]) {
            Ok(_) => {
                self.next_offset = offset + len as u64 + self.header.padding_size as u64;
                Ok(Some(PgrFrameInfo {
                    index,
                    offset,
                    len,
                    skipped,
                }))
            }
            Err(e) => {
                // Step past this header so that the next call resynchronises.
                self.next_offset = offset + 4;
                Err(self.frame_err(index, offset, e))
            }
        }
    }
}

/// Writes a .pgr stream in the layout [`PgrReader`] reads (see the module docs for which
/// parts of it rest on what). truthcart uses it in tests and to hand recordings to tools that
/// read vendor streams.
pub struct PgrWriter<W: Write + Seek> {
    out: W,
    header: PgrHeader,
    pos: u64,
}

impl<W: Write + Seek> PgrWriter<W> {
    /// Starts a stream: writes a provisional header and the configuration data. `header`'s
    /// counts, index and offsets are replaced.
    pub fn new(mut out: W, mut header: PgrHeader, config: &[u8]) -> io::Result<PgrWriter<W>> {
        let config_size = u32::try_from(config.len()).map_err(|_| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                "pgr configuration data over 4 GiB",
            )
        })?;
        header.config_size = config_size;
        header.stream_data_offset = HEADER_LEN as u32 + config_size;
        header.image_count = 0;
        header.key_index.clear();
        if header.increment == 0 {
            header.increment = DEFAULT_INCREMENT;
        }
        let mut head = [0u8; HEADER_LEN];
        header.emit(&mut head);
        out.seek(SeekFrom::Start(0))?;
        out.write_all(&head)?;
        out.write_all(config)?;
        let pos = header.stream_data_offset as u64;
        Ok(PgrWriter { out, header, pos })
    }

    /// Appends one frame (a raw camera buffer) and `padding_size` zero bytes.
    pub fn write_frame(&mut self, frame: &[u8]) -> io::Result<()> {
        let offset = u32::try_from(self.pos).map_err(|_| {
            io::Error::new(
                io::ErrorKind::InvalidInput,
                "pgr stream over 4 GiB: offsets are 32-bit",
            )
        })?;
        let i = self.header.image_count;
        if i.is_multiple_of(self.header.increment) && self.header.key_index.len() < KEY_INDEX_SLOTS
        {
            self.header.key_index.push(offset);
        }
        self.out.write_all(frame)?;
        let pad = vec![0u8; self.header.padding_size as usize];
        self.out.write_all(&pad)?;
        self.pos += (frame.len() + pad.len()) as u64;
        self.header.image_count += 1;
        Ok(())
    }

    /// Rewrites the header with the final counts and key index, and returns the output.
    pub fn finish(mut self) -> io::Result<W> {
        let mut head = [0u8; HEADER_LEN];
        self.header.emit(&mut head);
        self.out.seek(SeekFrom::Start(0))?;
        self.out.write_all(&head)?;
        self.out.seek(SeekFrom::Start(self.pos))?;
        self.out.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::super::frame::{emit_frame, ImageInfo};
    use super::super::jpeg::tests::fake_jpeg;
    use super::super::SLOTS;
    use super::*;
    use std::io::Cursor;

    fn jpeg_frame(seq: u32, payload: usize) -> Vec<u8> {
        let planes: Vec<Vec<u8>> = (0..SLOTS)
            .map(|s| fake_jpeg(808, 616, payload + s))
            .collect();
        let refs: [&[u8]; SLOTS] = std::array::from_fn(|s| planes[s].as_slice());
        let info = ImageInfo {
            version: 2,
            sequence_id: seq,
            time_seconds: 1_700_000_000 + seq,
            ..Default::default()
        };
        let mut out = Vec::new();
        emit_frame(seq << 4, &info, &refs, &mut out).unwrap();
        out
    }

    fn stream(frames: &[Vec<u8>], padding: u32) -> Vec<u8> {
        let mut header = PgrHeader::new(Mode::Jpeg, 15.0, 7_100_123);
        header.padding_size = padding;
        let mut w = PgrWriter::new(Cursor::new(Vec::new()), header, b"calibration blob").unwrap();
        for f in frames {
            w.write_frame(f).unwrap();
        }
        w.finish().unwrap().into_inner()
    }

    fn read_all(bytes: Vec<u8>) -> (Vec<(PgrFrameInfo, Vec<u8>)>, Vec<PgrError>) {
        let mut r = match PgrReader::new(Cursor::new(bytes), "test.pgr") {
            Ok(r) => r,
            Err(e) => return (Vec::new(), vec![e]),
        };
        let mut ok = Vec::new();
        let mut errs = Vec::new();
        let mut buf = Vec::new();
        for _ in 0..10_000 {
            match r.read_frame(&mut buf) {
                Ok(Some(info)) => ok.push((info, buf.clone())),
                Ok(None) => break,
                Err(e) => {
                    let fatal = !e.is_frame_error();
                    errs.push(e);
                    if fatal {
                        break;
                    }
                }
            }
        }
        (ok, errs)
    }

    #[test]
    fn written_stream_reads_back_frame_for_frame() {
        let frames: Vec<Vec<u8>> = (0..120)
            .map(|i| jpeg_frame(i, 40 + (i as usize % 7) * 3))
            .collect();
        for padding in [0, 512] {
            let bytes = stream(&frames, padding);
            let r = PgrReader::new(Cursor::new(bytes.clone()), "t.pgr").unwrap();
            let h = r.header();
            assert_eq!(h.image_count, 120);
            assert_eq!(h.key_index.len(), 3); // images 0, 50, 100
            assert_eq!(h.serial_head, 7_100_123);
            assert_eq!(h.frame_rate_hz, 15.0);
            assert_eq!(h.mode(), Some(Mode::Jpeg));
            assert_eq!(r.config_data(), b"calibration blob");
            // The offset table is stored backwards: image 0 in the last entry.
            let last = field::OFFSET_TABLE + 4 * (KEY_INDEX_SLOTS - 1);
            assert_eq!(
                u32::from_le_bytes(bytes[last..last + 4].try_into().unwrap()),
                h.stream_data_offset
            );
            let (ok, errs) = read_all(bytes);
            assert!(errs.is_empty(), "{errs:?}");
            assert_eq!(ok.len(), 120);
            for (i, (info, data)) in ok.iter().enumerate() {
                assert_eq!(info.index, i as u64);
                assert_eq!(info.skipped, 0);
                assert_eq!(data, &frames[i]);
            }
        }
    }

    #[test]
    fn reader_resynchronises_when_padding_is_not_as_declared() {
        let frames: Vec<Vec<u8>> = (0..5).map(|i| jpeg_frame(i, 30)).collect();
        // Declared padding 0 but 100 bytes of junk after frame 1.
        let mut bytes = stream(&frames[..2], 0);
        bytes.extend_from_slice(&[0x5A; 100]);
        for f in &frames[2..] {
            bytes.extend_from_slice(f);
        }
        // Fix the header: 5 images.
        bytes[field::IMAGE_COUNT..field::IMAGE_COUNT + 4].copy_from_slice(&5u32.to_le_bytes());
        let (ok, errs) = read_all(bytes);
        assert!(errs.is_empty(), "{errs:?}");
        assert_eq!(ok.len(), 5);
        assert_eq!(ok[2].0.skipped, 100);
        assert_eq!(ok[4].1, frames[4]);
    }

    #[test]
    fn wrong_signature_is_a_typed_error() {
        let mut bytes = stream(&[jpeg_frame(0, 10)], 0);
        bytes[..16].copy_from_slice(b"PGRLADYBUGSTREAX");
        let e = PgrReader::new(Cursor::new(bytes), "x.pgr").err().unwrap();
        assert_eq!(e.kind(), ErrorKind::BadSignature);
        assert!(e.to_string().contains("x.pgr"), "{e}");
        let e = PgrReader::new(Cursor::new(b"\x89PNG\r\n\x1a\n".to_vec()), "y.pgr")
            .err()
            .unwrap();
        assert_eq!(e.kind(), ErrorKind::BadSignature);
        let e = PgrReader::new(Cursor::new(Vec::new()), "empty.pgr")
            .err()
            .unwrap();
        assert_eq!(e.kind(), ErrorKind::TruncatedIndex);
    }

    #[test]
    fn truncated_index_is_a_typed_error() {
        let bytes = stream(&[jpeg_frame(0, 10)], 0);
        for cut in [16, 0x400, 0x800, HEADER_LEN - 1] {
            let e = PgrReader::new(Cursor::new(bytes[..cut].to_vec()), "cut.pgr")
                .err()
                .unwrap();
            assert_eq!(e.kind(), ErrorKind::TruncatedIndex, "{cut}: {e}");
        }
    }

    #[test]
    fn bad_index_and_header_values_are_typed_errors() {
        let frames: Vec<Vec<u8>> = (0..60).map(|i| jpeg_frame(i, 10)).collect();
        let bytes = stream(&frames, 0);
        let put =
            |b: &mut Vec<u8>, at: usize, v: u32| b[at..at + 4].copy_from_slice(&v.to_le_bytes());
        // Index entry for image 50 past the end of the file.
        let mut b = bytes.clone();
        put(
            &mut b,
            field::OFFSET_TABLE + 4 * (KEY_INDEX_SLOTS - 2),
            u32::MAX,
        );
        let e = PgrReader::new(Cursor::new(b), "i.pgr").err().unwrap();
        assert_eq!(e.kind(), ErrorKind::BadIndex);
        assert!(
            matches!(
                e,
                PgrError::BadIndex {
                    entry: 1,
                    image: 50,
                    ..
                }
            ),
            "{e}"
        );
        // Entries out of order.
        let mut b = bytes.clone();
        put(
            &mut b,
            field::OFFSET_TABLE + 4 * (KEY_INDEX_SLOTS - 2),
            HEADER_LEN as u32 + 16,
        );
        assert_eq!(
            PgrReader::new(Cursor::new(b), "o.pgr")
                .err()
                .unwrap()
                .kind(),
            ErrorKind::BadIndex
        );
        // The file cut after the header: the index points past the end.
        let cut = bytes[..HEADER_LEN + 16 + 100].to_vec();
        assert_eq!(
            PgrReader::new(Cursor::new(cut), "c.pgr")
                .err()
                .unwrap()
                .kind(),
            ErrorKind::BadIndex
        );
        // Too many key index entries.
        let mut b = bytes.clone();
        put(&mut b, field::KEY_INDEX_COUNT, 513);
        assert_eq!(
            PgrReader::new(Cursor::new(b), "k.pgr")
                .err()
                .unwrap()
                .kind(),
            ErrorKind::BadHeader
        );
        // Stream data inside the configuration data.
        let mut b = bytes.clone();
        put(&mut b, field::STREAM_DATA_OFFSET, HEADER_LEN as u32);
        assert_eq!(
            PgrReader::new(Cursor::new(b), "s.pgr")
                .err()
                .unwrap()
                .kind(),
            ErrorKind::BadHeader
        );
        // A data format truthcart does not read.
        let mut b = bytes.clone();
        put(&mut b, field::DATA_FORMAT, 0);
        assert_eq!(
            PgrReader::new(Cursor::new(b), "f.pgr")
                .err()
                .unwrap()
                .kind(),
            ErrorKind::BadHeader
        );
    }

    #[test]
    fn damaged_frames_are_reported_and_skipped() {
        let frames: Vec<Vec<u8>> = (0..4).map(|i| jpeg_frame(i, 20)).collect();
        let mut bytes = stream(&frames, 0);
        let second = HEADER_LEN + 16 + frames[0].len();
        // Frame 1: overlapping table entries.
        let e0 = second + frame::entry_offset(0);
        let e1 = second + frame::entry_offset(1);
        let copy: Vec<u8> = bytes[e0..e0 + 8].to_vec();
        bytes[e1..e1 + 8].copy_from_slice(&copy);
        let (ok, errs) = read_all(bytes.clone());
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert_eq!(errs[0].kind(), ErrorKind::EntryOverlap);
        assert!(matches!(errs[0], PgrError::Frame { index: 1, .. }));
        assert_eq!(ok.len(), 3);
        assert_eq!(ok[1].1, frames[2]);

        // A stream cut inside its last frame: the first three read, then a typed error.
        let cut = bytes.len() - 50;
        let mut short = stream(&frames, 0);
        short.truncate(cut);
        let (ok, errs) = read_all(short);
        assert_eq!(ok.len(), 3);
        assert_eq!(errs.len(), 1, "{errs:?}");
        assert!(errs[0].is_frame_error());
    }

    #[test]
    fn raw_streams_read_fixed_size_frames() {
        let mode = RawMode::HalfHeight;
        let mut header = PgrHeader::new(Mode::RawHalfHeight, 13.0, 1);
        header.padding_size = 8;
        let mut w = PgrWriter::new(Cursor::new(Vec::new()), header, &[]).unwrap();
        for i in 0..3u8 {
            w.write_frame(&vec![i; mode.frame_len()]).unwrap();
        }
        let bytes = w.finish().unwrap().into_inner();
        let (ok, errs) = read_all(bytes);
        assert!(errs.is_empty());
        assert_eq!(ok.len(), 3);
        assert!(ok[2].1.iter().all(|&b| b == 2));
    }

    #[test]
    fn random_damage_never_panics() {
        let frames: Vec<Vec<u8>> = (0..3).map(|i| jpeg_frame(i, 8)).collect();
        let bytes = stream(&frames, 0);
        let mut rng = 0x2545_F491_4F6C_DD1Du64;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let mut errors = 0;
        for _ in 0..3000 {
            let mut b = bytes.clone();
            for _ in 0..(next() % 6 + 1) {
                let r = next();
                let at = (next() as usize) % b.len();
                match r % 4 {
                    0 => b[at] ^= (r >> 8) as u8 | 1,
                    1 if at + 4 <= b.len() => {
                        b[at..at + 4].copy_from_slice(&(next() as u32).to_le_bytes())
                    }
                    2 => b.truncate(at.max(1)),
                    _ => {
                        // Aim at header fields, where damage matters most.
                        let f = 0x10 + 4 * (next() as usize % 40);
                        if f + 4 <= b.len() {
                            b[f..f + 4]
                                .copy_from_slice(&((next() as u32) >> (r % 32)).to_le_bytes());
                        }
                    }
                }
            }
            let (_, errs) = read_all(b);
            for e in errs {
                let _ = (e.kind(), e.to_string());
                errors += 1;
            }
        }
        assert!(errors > 100);
    }
}
