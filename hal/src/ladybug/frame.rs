//! The Ladybug3 JPEG frame (Format7 modes 7 and 3): what `frame->image` holds after
//! `dc1394_capture_dequeue`, and what each image of a `.pgr` stream holds.
//!
//! ```text
//! 0x000  u32  embedded IEEE-1394 cycle-time stamp (FRAME_INFO bit 0); low 4 bits may carry
//!             a frame counter, so the stamp is the quadlet & 0xFFFFFFF0
//! 0x004  u32  reserved
//! 0x008  u32  data size
//! 0x00C  u32  reserved
//! 0x010  u32  image-info fingerprint 0xCAFEBABE            ┐
//! 0x014  u32  image-info version                           │ LadybugImageInfo, filled in
//! 0x018  u32  seconds since the Unix epoch (0 = invalid)   │ by the camera
//! 0x01C  u32  microseconds                                 │
//! 0x020  u32  sequence id (frames since power-up)          │
//! 0x024  u32  rate; 0x028 gains[6]; 0x040 white balance;   │
//!             0x044 Bayer gain; 0x048 Bayer map; 0x04C     │
//!             brightness; 0x050 gamma; 0x054 head serial;  │
//!             0x058 shutters[6] (to 0x070)                 ┘
//! 0x338  u32  GPS data offset, 0x33C u32 GPS data size
//! 0x340  24 x {u32 offset, u32 size}: sensor cam (0..5), Bayer plane k (0..3) at
//!             0x340 + (5 - cam) * 32 + (3 - k) * 8; offset from the start of the frame;
//!             size 0 = plane absent
//! 0x400  JPEG data: one grayscale JFIF image per present plane
//! ```
//!
//! All fields are big-endian. Sources: LADYBUG3.md (cycle time, data size, fingerprint,
//! times, sequence id, the order of the image-info fields, the table and its indexing, the
//! data start) and libdc1394's `examples/ladybug.c` (the table indexing). The two reserved
//! words, the exact offsets of the image-info fields after the sequence id and the GPS
//! offset/size at 0x338 follow an open-source reader of these frames and the SDK's
//! `LadybugImageInfo` declaration; truthcart only reports them.
//!
//! The frame *length* is the end of its last plane, `max(offset + size)`; the buffer around it
//! (the Format7 container, `total_bytes`) is usually longer and zero-padded. Every offset and
//! size is validated against the buffer before anything is sliced.

use std::fmt;

use super::jpeg;
use super::{CycleTime, ErrorKind, PLANES, SENSORS, SLOTS};

/// The image-info fingerprint at 0x010 (`LADYBUGIMAGEINFO_STRUCT_FINGERPRINT`).
pub const FINGERPRINT: u32 = 0xCAFE_BABE;
/// The header before the JPEG data: fields and the offset table.
pub const HEADER_LEN: usize = 0x400;
/// Offset of the first entry of the JPEG offset table.
pub const TABLE_OFFSET: usize = field::TABLE;
/// Bits of quadlet 0 that hold the cycle-time stamp (the low 4 may be a frame counter).
pub const STAMP_MASK: u32 = 0xFFFF_FFF0;

mod field {
    /// A byte range inside the frame.
    pub type Field = core::ops::Range<usize>;

    pub const STAMP: Field = 0x000..0x004;
    pub const DATA_SIZE: Field = 0x008..0x00C;
    pub const FINGERPRINT: Field = 0x010..0x014;
    pub const VERSION: Field = 0x014..0x018;
    pub const TIME_SECONDS: Field = 0x018..0x01C;
    pub const TIME_MICROSECONDS: Field = 0x01C..0x020;
    pub const SEQUENCE_ID: Field = 0x020..0x024;
    pub const RATE: Field = 0x024..0x028;
    /// Six per-sensor gains, u32 each.
    pub const GAINS: usize = 0x028;
    pub const WHITE_BALANCE: Field = 0x040..0x044;
    pub const BAYER_GAIN: Field = 0x044..0x048;
    pub const BAYER_MAP: Field = 0x048..0x04C;
    pub const BRIGHTNESS: Field = 0x04C..0x050;
    pub const GAMMA: Field = 0x050..0x054;
    pub const SERIAL: Field = 0x054..0x058;
    /// Six per-sensor shutters, u32 each.
    pub const SHUTTERS: usize = 0x058;
    pub const GPS_OFFSET: Field = 0x338..0x33C;
    pub const GPS_SIZE: Field = 0x33C..0x340;
    /// The JPEG offset table: 24 entries of {offset, size}.
    pub const TABLE: usize = 0x340;
    pub const ENTRY_LEN: usize = 8;
    /// The first byte of JPEG data.
    pub const DATA: usize = 0x400;
}

/// The table slot (0..24, in storage order from 0x340) of sensor `cam`, Bayer plane `k`, in
/// libdc1394's `examples/ladybug.c` numbering: `0x340 + (5 - cam) * 32 + (3 - k) * 8`.
///
/// # Panics
/// If `cam >= 6` or `k >= 4`.
pub const fn slot(cam: usize, k: usize) -> usize {
    assert!(cam < SENSORS && k < PLANES);
    (SENSORS - 1 - cam) * PLANES + (PLANES - 1 - k)
}

/// The (sensor `cam`, Bayer plane `k`) stored in table `slot`, inverse of [`slot`].
pub const fn sensor_plane(slot: usize) -> (usize, usize) {
    (SENSORS - 1 - slot / PLANES, PLANES - 1 - slot % PLANES)
}

/// Byte offset of table slot `slot`'s entry in the frame.
pub const fn entry_offset(slot: usize) -> usize {
    field::TABLE + slot * field::ENTRY_LEN
}

/// One {offset, size} entry of the JPEG offset table.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct Entry {
    /// Offset of the JPEG from the start of the frame.
    pub offset: u32,
    /// Its length in bytes; 0 = the plane is absent (not selected in IMAGE_SELECTION).
    pub size: u32,
}

impl Entry {
    /// True if the plane is present.
    pub const fn is_present(self) -> bool {
        self.size != 0
    }

    /// One past the last byte, as u64 so that it cannot overflow.
    pub const fn end(self) -> u64 {
        self.offset as u64 + self.size as u64
    }
}

/// Why a buffer is not a valid JPEG frame, with the offsets and table slots at fault.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The buffer is shorter than what its layout needs.
    #[error("frame truncated: {len} bytes, the layout needs {need}")]
    Truncated {
        /// Buffer length.
        len: usize,
        /// Bytes needed.
        need: usize,
    },
    /// No image-info fingerprint: the buffer is not a Ladybug JPEG frame, or it is shifted.
    #[error(
        "no image-info fingerprint at 0x010: found {found:#010x}, expected 0xcafebabe \
         (not a Ladybug3 JPEG frame, or a raw-mode frame)"
    )]
    MissingFingerprint {
        /// The word found at 0x010.
        found: u32,
    },
    /// A present entry reaching past the end of the buffer.
    #[error(
        "JPEG table slot {slot} ({}, entry at {:#05x}): offset {offset:#x} + size {size} \
         ends past the {len}-byte frame",
        slot_name(*.slot), entry_offset(*.slot)
    )]
    EntryOutOfBounds {
        /// Table slot 0..24.
        slot: usize,
        /// Offset read.
        offset: u32,
        /// Size read.
        size: u32,
        /// Buffer length.
        len: usize,
    },
    /// A present entry starting inside the 1 KiB header.
    #[error(
        "JPEG table slot {slot} ({}, entry at {:#05x}): offset {offset:#x} points into the \
         header (JPEG data starts at 0x400)",
        slot_name(*.slot), entry_offset(*.slot)
    )]
    EntryInHeader {
        /// Table slot 0..24.
        slot: usize,
        /// Offset read.
        offset: u32,
    },
    /// Two present entries whose byte ranges overlap.
    #[error(
        "JPEG table slots {first} ({}) and {second} ({}) overlap: {first_end:#x} > {second_offset:#x}",
        slot_name(*.first), slot_name(*.second)
    )]
    EntryOverlap {
        /// The slot whose range starts first.
        first: usize,
        /// The slot starting inside it.
        second: usize,
        /// End of the first range.
        first_end: u64,
        /// Start of the second range.
        second_offset: u32,
    },
    /// A present plane that does not start with FF D8 FF.
    #[error(
        "JPEG table slot {slot} ({}): the plane at {offset:#x} is not a JPEG (starts {head:02x?})",
        slot_name(*.slot)
    )]
    NotJpeg {
        /// Table slot 0..24.
        slot: usize,
        /// Offset of the plane.
        offset: u32,
        /// Its first bytes (zero-filled if shorter).
        head: [u8; 3],
    },
    /// A plane whose JPEG headers cannot be read, or describe the wrong image.
    #[error("JPEG table slot {slot} ({}): corrupt JPEG at {offset:#x}: {reason}", slot_name(*.slot))]
    CorruptJpeg {
        /// Table slot 0..24.
        slot: usize,
        /// Offset of the plane.
        offset: u32,
        /// What is wrong.
        reason: String,
    },
    /// The emitter was given more data than 32-bit offsets can address.
    #[error("frame too large for the 32-bit offset table: {len} bytes")]
    TooLarge {
        /// Frame length that would result.
        len: u64,
    },
}

impl FrameError {
    /// The kind of error, for counting.
    pub const fn kind(&self) -> ErrorKind {
        match self {
            FrameError::Truncated { .. } => ErrorKind::Truncated,
            FrameError::MissingFingerprint { .. } => ErrorKind::MissingFingerprint,
            FrameError::EntryOutOfBounds { .. } => ErrorKind::EntryOutOfBounds,
            FrameError::EntryInHeader { .. } => ErrorKind::EntryInHeader,
            FrameError::EntryOverlap { .. } => ErrorKind::EntryOverlap,
            FrameError::NotJpeg { .. } => ErrorKind::NotJpeg,
            FrameError::CorruptJpeg { .. } => ErrorKind::CorruptJpeg,
            FrameError::TooLarge { .. } => ErrorKind::TooLarge,
        }
    }
}

/// `"sensor 4 plane 2"` for a slot, in libdc1394 numbering.
fn slot_name(slot: usize) -> SlotName {
    SlotName(slot)
}

struct SlotName(usize);

impl fmt::Display for SlotName {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        if self.0 < SLOTS {
            let (cam, k) = sensor_plane(self.0);
            write!(f, "sensor {cam} plane {k}")
        } else {
            write!(f, "slot {}", self.0)
        }
    }
}

#[inline(always)]
fn read_u32(b: &[u8], at: usize) -> u32 {
    u32::from_be_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]])
}

#[inline(always)]
fn write_u32(b: &mut [u8], at: usize, v: u32) {
    b[at..at + 4].copy_from_slice(&v.to_be_bytes());
}

/// A zero-copy view of a Ladybug3 JPEG frame.
///
/// [`Frame::new_unchecked`] wraps any buffer; [`Frame::check_len`] ensures that no accessor
/// will panic (the header is there and every present table entry lies inside the buffer, past
/// the header); [`Frame::validate`] adds the semantic checks (fingerprint, no overlapping
/// entries, every plane starts like a JPEG); [`Frame::new_checked`] does all three. The
/// capture path uses `new_checked`: 24 entries and 24 three-byte probes, a few hundred
/// nanoseconds for a 12 MB frame.
#[derive(Debug, Clone, Copy)]
pub struct Frame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Frame<T> {
    /// Wraps a buffer without checking it: accessors may panic until [`Frame::check_len`] has
    /// passed.
    pub const fn new_unchecked(buffer: T) -> Frame<T> {
        Frame { buffer }
    }

    /// Wraps a buffer and runs [`Frame::check_len`] and [`Frame::validate`].
    pub fn new_checked(buffer: T) -> Result<Frame<T>, FrameError> {
        let frame = Frame::new_unchecked(buffer);
        frame.check_len()?;
        frame.validate()?;
        Ok(frame)
    }

    /// Ensures that no accessor method will panic if called: the buffer holds the 1 KiB
    /// header, and every present table entry starts at or after 0x400 and ends inside the
    /// buffer.
    pub fn check_len(&self) -> Result<(), FrameError> {
        let b = self.buffer.as_ref();
        if b.len() < HEADER_LEN {
            return Err(FrameError::Truncated {
                len: b.len(),
                need: HEADER_LEN,
            });
        }
        for slot in 0..SLOTS {
            let e = self.entry_at(slot);
            if !e.is_present() {
                continue;
            }
            if (e.offset as usize) < field::DATA {
                return Err(FrameError::EntryInHeader {
                    slot,
                    offset: e.offset,
                });
            }
            if e.end() > b.len() as u64 {
                return Err(FrameError::EntryOutOfBounds {
                    slot,
                    offset: e.offset,
                    size: e.size,
                    len: b.len(),
                });
            }
        }
        Ok(())
    }

    /// The semantic checks, after [`Frame::check_len`]: the 0xCAFEBABE fingerprint, no two
    /// present entries overlapping, every present plane starting with FF D8 FF. Does not
    /// decode or walk the JPEGs (see [`Frame::probe_planes`] for the deeper check).
    pub fn validate(&self) -> Result<(), FrameError> {
        let found = self.fingerprint();
        if found != FINGERPRINT {
            return Err(FrameError::MissingFingerprint { found });
        }
        // Sort present entries by offset (a fixed array: no allocation) and compare
        // neighbours: any overlap shows up between some pair of neighbours.
        let mut order = [(0u32, 0u32, 0usize); SLOTS];
        let mut n = 0;
        for slot in 0..SLOTS {
            let e = self.entry_at(slot);
            if e.is_present() {
                order[n] = (e.offset, e.size, slot);
                n += 1;
            }
        }
        let present = &mut order[..n];
        present.sort_unstable();
        for pair in present.windows(2) {
            let (off_a, size_a, slot_a) = pair[0];
            let (off_b, _, slot_b) = pair[1];
            let end_a = off_a as u64 + size_a as u64;
            if end_a > off_b as u64 {
                return Err(FrameError::EntryOverlap {
                    first: slot_a,
                    second: slot_b,
                    first_end: end_a,
                    second_offset: off_b,
                });
            }
        }
        let b = self.buffer.as_ref();
        for &(offset, size, slot) in present.iter() {
            let plane = &b[offset as usize..offset as usize + size as usize];
            if !jpeg::starts_like_jpeg(plane) {
                let mut head = [0u8; 3];
                for (h, p) in head.iter_mut().zip(plane) {
                    *h = *p;
                }
                return Err(FrameError::NotJpeg { slot, offset, head });
            }
        }
        Ok(())
    }

    /// Walks the JPEG headers of every present plane and checks its size against `plane_size`
    /// (width, height) when given: catches corrupt JPEG headers without decoding. Tools and
    /// replays use it; the capture path does not need it.
    pub fn probe_planes(&self, plane_size: Option<(usize, usize)>) -> Result<(), FrameError> {
        for slot in 0..SLOTS {
            let Some(plane) = self.plane_at(slot) else {
                continue;
            };
            let offset = self.entry_at(slot).offset;
            let info = jpeg::probe(plane).map_err(|e| FrameError::CorruptJpeg {
                slot,
                offset,
                reason: e.to_string(),
            })?;
            if let Some((w, h)) = plane_size {
                if (info.width as usize, info.height as usize) != (w, h) || info.components != 1 {
                    return Err(FrameError::CorruptJpeg {
                        slot,
                        offset,
                        reason: format!(
                            "{}x{} with {} components, expected a {w}x{h} grayscale plane",
                            info.width, info.height, info.components
                        ),
                    });
                }
            }
        }
        Ok(())
    }

    /// Consumes the view, returning the buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The whole underlying buffer (frame and any container padding).
    pub fn as_bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// Quadlet 0 as stored: the cycle-time stamp, and maybe a 4-bit counter in its low bits.
    pub fn stamp_raw(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::STAMP.start)
    }

    /// The embedded cycle-time stamp (quadlet 0 masked with 0xFFFFFFF0), if its fields are in
    /// range. Only meaningful when the camera's FRAME_INFO register enables it.
    pub fn cycle_time(&self) -> Option<CycleTime> {
        CycleTime::new_checked(self.stamp_raw() & STAMP_MASK)
    }

    /// The 4-bit counter that may share quadlet 0 with the stamp.
    pub fn stamp_counter(&self) -> u8 {
        (self.stamp_raw() & !STAMP_MASK) as u8
    }

    /// The data-size field at 0x008, as the camera wrote it.
    pub fn data_size(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::DATA_SIZE.start)
    }

    /// The word at 0x010: [`FINGERPRINT`] in a valid frame.
    pub fn fingerprint(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::FINGERPRINT.start)
    }

    /// Image-info structure version.
    pub fn version(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::VERSION.start)
    }

    /// Image-info time, whole seconds since the Unix epoch (0 = the image info is invalid).
    pub fn time_seconds(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TIME_SECONDS.start)
    }

    /// Image-info time, microseconds within the second.
    pub fn time_microseconds(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::TIME_MICROSECONDS.start)
    }

    /// The sequence id: frames since the head powered up. Gaps mean dropped frames.
    pub fn sequence_id(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::SEQUENCE_ID.start)
    }

    /// The table entry in storage slot `slot` (0..24).
    ///
    /// # Panics
    /// If `slot >= 24` or the buffer is shorter than the header.
    pub fn entry_at(&self, slot: usize) -> Entry {
        assert!(slot < SLOTS);
        let b = self.buffer.as_ref();
        let at = entry_offset(slot);
        Entry {
            offset: read_u32(b, at),
            size: read_u32(b, at + 4),
        }
    }

    /// The table entry of sensor `cam`, Bayer plane `k` (libdc1394 numbering).
    pub fn entry(&self, cam: usize, k: usize) -> Entry {
        self.entry_at(slot(cam, k))
    }

    /// The JPEG bytes in slot `slot`, or `None` if the plane is absent.
    ///
    /// # Panics
    /// If [`Frame::check_len`] would fail.
    pub fn plane_at(&self, slot: usize) -> Option<&[u8]> {
        let e = self.entry_at(slot);
        if !e.is_present() {
            return None;
        }
        let start = e.offset as usize;
        Some(&self.buffer.as_ref()[start..start + e.size as usize])
    }

    /// The JPEG bytes of sensor `cam`, Bayer plane `k` (libdc1394 numbering), or `None` if
    /// the plane is absent.
    pub fn plane(&self, cam: usize, k: usize) -> Option<&[u8]> {
        self.plane_at(slot(cam, k))
    }

    /// The frame length: the end of the last present plane, or the header length if none is
    /// present. The buffer may be longer (container padding).
    pub fn frame_len(&self) -> usize {
        (0..SLOTS)
            .map(|s| self.entry_at(s))
            .filter(|e| e.is_present())
            .map(|e| e.end() as usize)
            .max()
            .unwrap_or(HEADER_LEN)
            .max(HEADER_LEN)
    }

    /// The image-info block (0x010..0x070).
    pub fn image_info(&self) -> ImageInfo {
        let b = self.buffer.as_ref();
        let six = |base: usize| {
            let mut v = [0u32; SENSORS];
            for (i, x) in v.iter_mut().enumerate() {
                *x = read_u32(b, base + 4 * i);
            }
            v
        };
        ImageInfo {
            version: read_u32(b, field::VERSION.start),
            time_seconds: read_u32(b, field::TIME_SECONDS.start),
            time_microseconds: read_u32(b, field::TIME_MICROSECONDS.start),
            sequence_id: read_u32(b, field::SEQUENCE_ID.start),
            rate: read_u32(b, field::RATE.start),
            gains: six(field::GAINS),
            white_balance: read_u32(b, field::WHITE_BALANCE.start),
            bayer_gain: read_u32(b, field::BAYER_GAIN.start),
            bayer_map: read_u32(b, field::BAYER_MAP.start),
            brightness: read_u32(b, field::BRIGHTNESS.start),
            gamma: read_u32(b, field::GAMMA.start),
            serial: read_u32(b, field::SERIAL.start),
            shutters: six(field::SHUTTERS),
        }
    }

    /// The GPS {offset, size} entry at 0x338 (assumed layout; 0 size = no GPS data).
    pub fn gps_entry(&self) -> Entry {
        let b = self.buffer.as_ref();
        Entry {
            offset: read_u32(b, field::GPS_OFFSET.start),
            size: read_u32(b, field::GPS_SIZE.start),
        }
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Frame<T> {
    /// Sets quadlet 0 (stamp and counter bits) as stored.
    pub fn set_stamp_raw(&mut self, value: u32) {
        write_u32(self.buffer.as_mut(), field::STAMP.start, value);
    }

    /// Sets the data-size field.
    pub fn set_data_size(&mut self, value: u32) {
        write_u32(self.buffer.as_mut(), field::DATA_SIZE.start, value);
    }

    /// Sets the fingerprint word (tests write bad ones).
    pub fn set_fingerprint(&mut self, value: u32) {
        write_u32(self.buffer.as_mut(), field::FINGERPRINT.start, value);
    }

    /// Sets the sequence id.
    pub fn set_sequence_id(&mut self, value: u32) {
        write_u32(self.buffer.as_mut(), field::SEQUENCE_ID.start, value);
    }

    /// Sets the table entry in storage slot `slot`.
    pub fn set_entry_at(&mut self, slot: usize, entry: Entry) {
        assert!(slot < SLOTS);
        let at = entry_offset(slot);
        let b = self.buffer.as_mut();
        write_u32(b, at, entry.offset);
        write_u32(b, at + 4, entry.size);
    }

    /// Writes the whole image-info block (0x010..0x070), fingerprint included.
    pub fn set_image_info(&mut self, info: &ImageInfo) {
        let b = self.buffer.as_mut();
        write_u32(b, field::FINGERPRINT.start, FINGERPRINT);
        write_u32(b, field::VERSION.start, info.version);
        write_u32(b, field::TIME_SECONDS.start, info.time_seconds);
        write_u32(b, field::TIME_MICROSECONDS.start, info.time_microseconds);
        write_u32(b, field::SEQUENCE_ID.start, info.sequence_id);
        write_u32(b, field::RATE.start, info.rate);
        for i in 0..SENSORS {
            write_u32(b, field::GAINS + 4 * i, info.gains[i]);
            write_u32(b, field::SHUTTERS + 4 * i, info.shutters[i]);
        }
        write_u32(b, field::WHITE_BALANCE.start, info.white_balance);
        write_u32(b, field::BAYER_GAIN.start, info.bayer_gain);
        write_u32(b, field::BAYER_MAP.start, info.bayer_map);
        write_u32(b, field::BRIGHTNESS.start, info.brightness);
        write_u32(b, field::GAMMA.start, info.gamma);
        write_u32(b, field::SERIAL.start, info.serial);
    }

    /// Sets the GPS {offset, size} entry at 0x338.
    pub fn set_gps_entry(&mut self, entry: Entry) {
        let b = self.buffer.as_mut();
        write_u32(b, field::GPS_OFFSET.start, entry.offset);
        write_u32(b, field::GPS_SIZE.start, entry.size);
    }

    /// The JPEG bytes in slot `slot`, mutable (the simulator writes planes in place).
    ///
    /// # Panics
    /// If [`Frame::check_len`] would fail.
    pub fn plane_at_mut(&mut self, slot: usize) -> Option<&mut [u8]> {
        let e = self.entry_at(slot);
        if !e.is_present() {
            return None;
        }
        let start = e.offset as usize;
        Some(&mut self.buffer.as_mut()[start..start + e.size as usize])
    }
}

/// The image-info block the camera writes at 0x010 (`LadybugImageInfo`), fingerprint aside.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct ImageInfo {
    /// Structure version (2 in the SDK's declaration).
    pub version: u32,
    /// Seconds since the Unix epoch; 0 = the whole block is invalid.
    pub time_seconds: u32,
    /// Microseconds within the second.
    pub time_microseconds: u32,
    /// Frames since the head powered up.
    pub sequence_id: u32,
    /// Horizontal refresh rate (reserved).
    pub rate: u32,
    /// Gain register copies, one per sensor.
    pub gains: [u32; SENSORS],
    /// White-balance register copy.
    pub white_balance: u32,
    /// Bayer gain register copy (0x1044).
    pub bayer_gain: u32,
    /// Bayer map register copy (0x1040).
    pub bayer_map: u32,
    /// Brightness register copy.
    pub brightness: u32,
    /// Gamma register copy.
    pub gamma: u32,
    /// Serial number of the head.
    pub serial: u32,
    /// Shutter register copies, one per sensor.
    pub shutters: [u32; SENSORS],
}

impl ImageInfo {
    /// The image-info time in ns since the Unix epoch, `None` when `time_seconds` is 0.
    pub fn unix_time_ns(&self) -> Option<u64> {
        (self.time_seconds != 0).then(|| {
            self.time_seconds as u64 * 1_000_000_000 + self.time_microseconds as u64 * 1_000
        })
    }
}

/// The parsed, owned meaning of a frame's header and table (not the JPEG bytes).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Repr {
    /// Quadlet 0 as stored (cycle-time stamp in bits 31..4).
    pub stamp_raw: u32,
    /// The data-size field.
    pub data_size: u32,
    /// The image-info block.
    pub info: ImageInfo,
    /// The GPS {offset, size} entry.
    pub gps: Entry,
    /// The 24 table entries in storage order (see [`slot`]).
    pub entries: [Entry; SLOTS],
}

impl Repr {
    /// Parses a frame that passes [`Frame::check_len`] and [`Frame::validate`].
    pub fn parse<T: AsRef<[u8]>>(frame: &Frame<T>) -> Result<Repr, FrameError> {
        frame.check_len()?;
        frame.validate()?;
        let mut entries = [Entry::default(); SLOTS];
        for (slot, e) in entries.iter_mut().enumerate() {
            *e = frame.entry_at(slot);
        }
        Ok(Repr {
            stamp_raw: frame.stamp_raw(),
            data_size: frame.data_size(),
            info: frame.image_info(),
            gps: frame.gps_entry(),
            entries,
        })
    }

    /// A header whose table lays planes of the given lengths (storage order, 0 = absent) back
    /// to back from 0x400, with `data_size` set to the resulting frame length (what the
    /// emitter assumes the field means).
    pub fn with_layout(
        stamp_raw: u32,
        info: ImageInfo,
        plane_lens: &[usize; SLOTS],
    ) -> Result<Repr, FrameError> {
        let mut entries = [Entry::default(); SLOTS];
        let mut at = field::DATA as u64;
        for (e, &len) in entries.iter_mut().zip(plane_lens) {
            if len == 0 {
                continue;
            }
            let end = at + len as u64;
            if end > u32::MAX as u64 {
                return Err(FrameError::TooLarge { len: end });
            }
            *e = Entry {
                offset: at as u32,
                size: len as u32,
            };
            at = end;
        }
        Ok(Repr {
            stamp_raw,
            data_size: at as u32,
            info,
            gps: Entry::default(),
            entries,
        })
    }

    /// The cycle-time stamp, if quadlet 0 holds a valid one.
    pub fn cycle_time(&self) -> Option<CycleTime> {
        CycleTime::new_checked(self.stamp_raw & STAMP_MASK)
    }

    /// The frame length this table describes: `max(offset + size)`, at least the header.
    pub fn frame_len(&self) -> usize {
        self.entries
            .iter()
            .filter(|e| e.is_present())
            .map(|e| e.end() as usize)
            .max()
            .unwrap_or(HEADER_LEN)
            .max(HEADER_LEN)
    }

    /// Writes the header and table into `frame` (the JPEG bytes are the caller's). Zeroes the
    /// rest of the header so that no stale bytes survive. `frame` must hold at least
    /// [`HEADER_LEN`] bytes.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(&self, frame: &mut Frame<T>) {
        frame.buffer.as_mut()[..HEADER_LEN].fill(0);
        frame.set_stamp_raw(self.stamp_raw);
        frame.set_data_size(self.data_size);
        frame.set_image_info(&self.info);
        frame.set_gps_entry(self.gps);
        for (slot, e) in self.entries.iter().enumerate() {
            frame.set_entry_at(slot, *e);
        }
    }
}

/// Emits a complete frame into `out` (cleared first): the header, then the JPEG `planes`
/// (storage order, empty = absent) back to back from 0x400. Returns the header written. The
/// simulator renders frames through this; `out` keeps its capacity between calls.
pub fn emit_frame(
    stamp_raw: u32,
    info: &ImageInfo,
    planes: &[&[u8]; SLOTS],
    out: &mut Vec<u8>,
) -> Result<Repr, FrameError> {
    let mut lens = [0usize; SLOTS];
    for (l, p) in lens.iter_mut().zip(planes) {
        *l = p.len();
    }
    let repr = Repr::with_layout(stamp_raw, *info, &lens)?;
    out.clear();
    out.resize(repr.frame_len(), 0);
    let mut frame = Frame::new_unchecked(&mut out[..]);
    repr.emit(&mut frame);
    for (e, p) in repr.entries.iter().zip(planes) {
        if e.is_present() {
            let start = e.offset as usize;
            out[start..start + p.len()].copy_from_slice(p);
        }
    }
    Ok(repr)
}

/// The planes of sensor-major, plane-minor arrays (`[cam][k]`, libdc1394 numbering)
/// rearranged into storage order for [`emit_frame`].
pub fn planes_in_storage_order<'a>(by_sensor: &[[&'a [u8]; PLANES]; SENSORS]) -> [&'a [u8]; SLOTS] {
    let mut out: [&[u8]; SLOTS] = [&[]; SLOTS];
    for (cam, planes) in by_sensor.iter().enumerate() {
        for (k, p) in planes.iter().enumerate() {
            out[slot(cam, k)] = p;
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::super::jpeg::tests::fake_jpeg;
    use super::*;

    fn info(seq: u32) -> ImageInfo {
        ImageInfo {
            version: 2,
            time_seconds: 1_700_000_000,
            time_microseconds: 123_456,
            sequence_id: seq,
            rate: 0,
            gains: [1, 2, 3, 4, 5, 6],
            white_balance: 0x8000_0000 | (600 << 12) | 600,
            bayer_gain: 7,
            bayer_map: 8,
            brightness: 9,
            gamma: 10,
            serial: 7_100_123,
            shutters: [11, 12, 13, 14, 15, 16],
        }
    }

    /// A frame with 24 distinct fake planes of varying lengths.
    fn synthetic() -> (Vec<u8>, Vec<Vec<u8>>, Repr) {
        let planes: Vec<Vec<u8>> = (0..SLOTS)
            .map(|s| fake_jpeg(808, 616, 50 + 13 * s))
            .collect();
        let refs: [&[u8]; SLOTS] = std::array::from_fn(|s| planes[s].as_slice());
        let mut out = Vec::new();
        let stamp = CycleTime::from_parts(12, 3456, 1024).unwrap().raw() | 0x5;
        let repr = emit_frame(stamp, &info(42), &refs, &mut out).unwrap();
        (out, planes, repr)
    }

    #[test]
    fn slot_numbering_is_libdc1394s() {
        // ladybug.c: adr = 0x340 + (5 - cam) * 32 + (3 - k) * 8.
        for cam in 0..SENSORS {
            for k in 0..PLANES {
                let s = slot(cam, k);
                assert_eq!(entry_offset(s), 0x340 + (5 - cam) * 32 + (3 - k) * 8);
                assert_eq!(sensor_plane(s), (cam, k));
            }
        }
        assert_eq!(entry_offset(SLOTS), HEADER_LEN);
    }

    #[test]
    fn synthetic_frame_round_trips_through_emitter_and_view() {
        let (bytes, planes, repr) = synthetic();
        let frame = Frame::new_checked(&bytes[..]).unwrap();
        assert_eq!(Repr::parse(&frame).unwrap(), repr);
        assert_eq!(frame.frame_len(), bytes.len());
        assert_eq!(frame.data_size() as usize, bytes.len());
        assert_eq!(frame.sequence_id(), 42);
        assert_eq!(frame.image_info(), info(42));
        assert_eq!(frame.cycle_time(), CycleTime::from_parts(12, 3456, 1024));
        assert_eq!(frame.stamp_counter(), 5);
        for (s, plane) in planes.iter().enumerate() {
            assert_eq!(frame.plane_at(s), Some(plane.as_slice()));
        }
        frame.probe_planes(Some((808, 616))).unwrap();
        assert!(frame.probe_planes(Some((808, 308))).is_err());

        // Re-emitting the parsed repr over a copy reproduces the bytes exactly.
        let mut copy = bytes.clone();
        copy[..HEADER_LEN].fill(0xAA);
        repr.emit(&mut Frame::new_unchecked(&mut copy[..]));
        assert_eq!(copy, bytes);

        // Container padding after the frame is allowed.
        let mut padded = bytes.clone();
        padded.resize(bytes.len() + 4096, 0);
        let f = Frame::new_checked(&padded[..]).unwrap();
        assert_eq!(f.frame_len(), bytes.len());
    }

    #[test]
    fn absent_planes_are_none_and_sensor_major_order_maps_to_slots() {
        let a = fake_jpeg(808, 616, 10);
        let b = fake_jpeg(808, 616, 20);
        let mut by_sensor: [[&[u8]; PLANES]; SENSORS] = [[&[]; PLANES]; SENSORS];
        by_sensor[1] = [&a, &b, &a, &b];
        let mut out = Vec::new();
        emit_frame(0, &info(1), &planes_in_storage_order(&by_sensor), &mut out).unwrap();
        let f = Frame::new_checked(&out[..]).unwrap();
        assert_eq!(f.plane(1, 0), Some(a.as_slice()));
        assert_eq!(f.plane(1, 1), Some(b.as_slice()));
        assert_eq!(f.plane(0, 0), None);
        assert!(!f.entry(5, 3).is_present());
        // Sensor 1 plane 0 is in slot (5-1)*4 + 3 = 19.
        assert_eq!(f.plane_at(19), Some(a.as_slice()));
        // No planes at all: a bare header is a valid (empty) frame.
        emit_frame(0, &info(1), &[&[]; SLOTS], &mut out).unwrap();
        assert_eq!(out.len(), HEADER_LEN);
        assert_eq!(
            Frame::new_checked(&out[..]).unwrap().frame_len(),
            HEADER_LEN
        );
    }

    #[test]
    fn truncated_frames_are_typed_errors() {
        let (bytes, _, _) = synthetic();
        for len in [0, 3, 0x10, 0x3FF] {
            let e = Frame::new_checked(&bytes[..len]).unwrap_err();
            assert_eq!(
                e,
                FrameError::Truncated {
                    len,
                    need: HEADER_LEN
                }
            );
            assert_eq!(e.kind(), ErrorKind::Truncated);
        }
        // Cut inside the last plane: that entry is out of bounds.
        let cut = bytes.len() - 1;
        let e = Frame::new_checked(&bytes[..cut]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::EntryOutOfBounds);
        assert!(e.to_string().contains("ends past the"), "{e}");
    }

    #[test]
    fn offsets_and_sizes_outside_the_frame_are_rejected() {
        let (bytes, _, repr) = synthetic();
        let s = slot(2, 1);
        let cases = [
            (
                Entry {
                    offset: u32::MAX,
                    size: 1,
                },
                ErrorKind::EntryOutOfBounds,
            ),
            (
                Entry {
                    offset: 0x400,
                    size: u32::MAX,
                },
                ErrorKind::EntryOutOfBounds,
            ),
            (
                Entry {
                    offset: u32::MAX,
                    size: u32::MAX,
                },
                ErrorKind::EntryOutOfBounds,
            ),
            (
                Entry {
                    offset: bytes.len() as u32,
                    size: 1,
                },
                ErrorKind::EntryOutOfBounds,
            ),
            (
                Entry {
                    offset: 0x3FF,
                    size: 1,
                },
                ErrorKind::EntryInHeader,
            ),
            (
                Entry {
                    offset: 0,
                    size: 16,
                },
                ErrorKind::EntryInHeader,
            ),
        ];
        for (entry, kind) in cases {
            let mut b = bytes.clone();
            Frame::new_unchecked(&mut b[..]).set_entry_at(s, entry);
            let e = Frame::new_checked(&b[..]).unwrap_err();
            assert_eq!(e.kind(), kind, "{entry:?}: {e}");
            assert!(e.to_string().contains("sensor 2 plane 1"), "{e}");
        }
        // Offset past the end but size 0: absent, fine.
        let mut b = bytes.clone();
        Frame::new_unchecked(&mut b[..]).set_entry_at(
            s,
            Entry {
                offset: u32::MAX,
                size: 0,
            },
        );
        assert!(Frame::new_checked(&b[..]).is_ok());
        let _ = repr;
    }

    #[test]
    fn overlapping_entries_are_rejected() {
        let (bytes, _, repr) = synthetic();
        // Slot 5 starting one byte before slot 4 ends.
        let mut b = bytes.clone();
        let prev = repr.entries[4];
        let mut e5 = repr.entries[5];
        e5.offset = prev.offset + prev.size - 1;
        Frame::new_unchecked(&mut b[..]).set_entry_at(5, e5);
        let e = Frame::new_checked(&b[..]).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::EntryOverlap);
        assert!(
            matches!(
                e,
                FrameError::EntryOverlap {
                    first: 4,
                    second: 5,
                    ..
                }
            ),
            "{e}"
        );
        // Two entries pointing at the same plane overlap too.
        let mut b = bytes.clone();
        Frame::new_unchecked(&mut b[..]).set_entry_at(9, repr.entries[3]);
        assert_eq!(
            Frame::new_checked(&b[..]).unwrap_err().kind(),
            ErrorKind::EntryOverlap
        );
        // One plane nested inside another.
        let mut b = bytes.clone();
        let big = repr.entries[0];
        Frame::new_unchecked(&mut b[..]).set_entry_at(
            23,
            Entry {
                offset: big.offset + 2,
                size: 3,
            },
        );
        assert_eq!(
            Frame::new_checked(&b[..]).unwrap_err().kind(),
            ErrorKind::EntryOverlap
        );
    }

    #[test]
    fn missing_fingerprint_is_rejected() {
        let (mut bytes, _, _) = synthetic();
        Frame::new_unchecked(&mut bytes[..]).set_fingerprint(0xBEBAFECA);
        let e = Frame::new_checked(&bytes[..]).unwrap_err();
        assert_eq!(e, FrameError::MissingFingerprint { found: 0xBEBAFECA });
        assert_eq!(e.kind(), ErrorKind::MissingFingerprint);
        assert!(Frame::new_checked(&[0u8; 4096][..]).is_err());
    }

    #[test]
    fn planes_that_are_not_jpeg_are_rejected() {
        let (bytes, _, repr) = synthetic();
        let mut b = bytes.clone();
        let e = repr.entries[7];
        b[e.offset as usize + 1] = 0x00;
        let err = Frame::new_checked(&b[..]).unwrap_err();
        assert_eq!(err.kind(), ErrorKind::NotJpeg);
        assert!(matches!(
            err,
            FrameError::NotJpeg {
                slot: 7,
                head: [0xFF, 0x00, 0xFF],
                ..
            }
        ));
        // Corrupt headers past the SOI are found by probe_planes.
        let mut b = bytes.clone();
        b[e.offset as usize + 4] = 0xFF; // APP0 length -> 0xFF10, past the plane
        let f = Frame::new_checked(&b[..]).unwrap();
        assert_eq!(
            f.probe_planes(None).unwrap_err().kind(),
            ErrorKind::CorruptJpeg
        );
    }

    #[test]
    fn random_damage_never_panics() {
        // A deterministic mutation loop over a real layout: flips, table rewrites, cuts.
        let (bytes, _, _) = synthetic();
        let mut rng = 0x9E37_79B9_7F4A_7C15u64;
        let mut next = move || {
            rng ^= rng << 13;
            rng ^= rng >> 7;
            rng ^= rng << 17;
            rng
        };
        let mut kinds = crate::ladybug::ErrorCounts::default();
        for _ in 0..20_000 {
            let mut b = bytes.clone();
            for _ in 0..(next() % 4 + 1) {
                let r = next();
                match r % 3 {
                    0 => {
                        let at = (next() as usize) % b.len();
                        b[at] ^= (r >> 8) as u8 | 1;
                    }
                    1 => {
                        let at = entry_offset((next() % SLOTS as u64) as usize) + (r as usize & 4);
                        if at + 4 <= b.len() {
                            let v = (next() as u32) >> (r % 24);
                            b[at..at + 4].copy_from_slice(&v.to_be_bytes());
                        }
                    }
                    _ => {
                        let len = (next() as usize) % (b.len() + 1);
                        b.truncate(len);
                    }
                }
                if b.is_empty() {
                    break;
                }
            }
            match Frame::new_checked(&b[..]) {
                Ok(f) => {
                    let _ = f.frame_len();
                    for s in 0..SLOTS {
                        let _ = f.plane_at(s);
                    }
                    if let Err(e) = f.probe_planes(Some((808, 616))) {
                        kinds.record(e.kind());
                    }
                }
                Err(e) => {
                    let _ = e.to_string();
                    kinds.record(e.kind());
                }
            }
        }
        assert!(kinds.total() > 1000, "{kinds}");
    }

    #[test]
    fn emitter_refuses_frames_beyond_32_bit_offsets() {
        let mut lens = [0usize; SLOTS];
        lens[0] = u32::MAX as usize;
        let e = Repr::with_layout(0, ImageInfo::default(), &lens).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::TooLarge);
    }
}
