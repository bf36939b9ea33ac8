//! One frame record of the data file: a 40-byte little-endian header, the camera's bytes, and
//! zero padding to the next multiple of 8 (the layout table is in the [parent
//! module](super)).
//!
//! In the smoltcp manner, [`RecordHeader`] is a zero-copy view over the header bytes with named
//! field accessors (the writer emits into a stack buffer through it, the reader checks mapped
//! bytes through it) and [`RecordMeta`] is the parsed, owned meaning of a header.

use crate::ladybug::{CycleTime, Mode};
use crate::source::camera::CameraFrameMeta;

/// The first four bytes of every record, `TCFR` (read little-endian: 0x5246_4354).
pub const RECORD_MAGIC: u32 = u32::from_le_bytes(*b"TCFR");
/// Length of a record header, bytes. A multiple of [`RECORD_ALIGN`], so the payload that
/// follows an aligned header is aligned too.
pub const RECORD_HEADER_LEN: usize = 40;
/// Every record (hence every payload) starts at a multiple of this many bytes in the file.
pub const RECORD_ALIGN: u64 = 8;

/// Flag bit: the sequence id field holds the camera's sequence id.
pub const FLAG_SEQUENCE: u8 = 1 << 0;
/// Flag bit: the cycle-time field holds the camera's embedded cycle-time stamp.
pub const FLAG_CYCLE_TIME: u8 = 1 << 1;
const KNOWN_FLAGS: u8 = FLAG_SEQUENCE | FLAG_CYCLE_TIME;

mod field {
    /// A byte range inside the record header.
    pub type Field = core::ops::Range<usize>;

    pub const MAGIC: Field = 0..4;
    pub const PAYLOAD_LEN: Field = 4..8;
    pub const T_HOST_NS: Field = 8..16;
    pub const SEQUENCE: Field = 16..20;
    pub const CYCLE_TIME: Field = 20..24;
    pub const DROPPED: Field = 24..28;
    pub const MODE: usize = 28;
    pub const FLAGS: usize = 29;
    pub const RESERVED: Field = 30..36;
    pub const CRC: Field = 36..40;
    /// The header bytes the CRC covers (everything before the CRC itself).
    pub const CRC_COVERED: Field = 0..36;
}

/// What is wrong with one record (or, for [`RecordError::TooLarge`], with a frame given to the
/// writer). The store's errors wrap it with the file, record index and byte offset.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum RecordError {
    /// Fewer bytes than a record header are left.
    #[error("record header truncated: {need} bytes needed, {have} present")]
    Truncated {
        /// Bytes a header needs.
        need: usize,
        /// Bytes present.
        have: usize,
    },
    /// The record does not start with `TCFR`.
    #[error("bad record magic {found:#010x} (expected {RECORD_MAGIC:#010x}, \"TCFR\")")]
    BadMagic {
        /// The first four bytes, little-endian.
        found: u32,
    },
    /// The video mode byte is not a Format7 index truthcart supports.
    #[error("unknown video mode byte {byte} (expected a Format7 index: 7, 3, 0 or 2)")]
    UnknownMode {
        /// The byte.
        byte: u8,
    },
    /// Flag bits this format version does not define are set.
    #[error("unknown flag bits {flags:#04x}")]
    UnknownFlags {
        /// The flags byte.
        flags: u8,
    },
    /// A reserved byte, or a field whose flag says "absent", is not zero.
    #[error("{field} is not zero")]
    NotZero {
        /// `"reserved bytes"`, `"absent sequence id"` or `"absent cycle time"`.
        field: &'static str,
    },
    /// The payload and its padding reach past the end of the file.
    #[error("payload of {payload_len} bytes ends at byte {end}, past the end of the file ({file_len} bytes)")]
    PastEnd {
        /// The payload length the header claims.
        payload_len: u32,
        /// Where the record (with padding) would end.
        end: u64,
        /// The file's length.
        file_len: u64,
    },
    /// The CRC over the header and payload does not match the stored one.
    #[error("CRC mismatch: stored {stored:#010x}, computed {computed:#010x}")]
    CrcMismatch {
        /// The CRC in the header.
        stored: u32,
        /// The CRC of the bytes present.
        computed: u32,
    },
    /// The record differs from what the index says about it.
    #[error("record header does not match its index entry")]
    IndexMismatch,
    /// A frame too long for the 32-bit length field (writer only).
    #[error(
        "a {len}-byte frame does not fit a record (at most {} bytes)",
        u32::MAX
    )]
    TooLarge {
        /// The frame's length.
        len: usize,
    },
}

/// `n` rounded up to the next multiple of [`RECORD_ALIGN`].
pub const fn align_up(n: u64) -> u64 {
    n.div_ceil(RECORD_ALIGN) * RECORD_ALIGN
}

/// Bytes a record with a `payload_len`-byte payload occupies in the file: header, payload and
/// padding.
pub const fn record_len(payload_len: u32) -> u64 {
    align_up(RECORD_HEADER_LEN as u64 + payload_len as u64)
}

fn read_u32(b: &[u8], f: field::Field) -> u32 {
    let mut q = [0u8; 4];
    q.copy_from_slice(&b[f]);
    u32::from_le_bytes(q)
}

fn read_u64(b: &[u8], f: field::Field) -> u64 {
    let mut q = [0u8; 8];
    q.copy_from_slice(&b[f]);
    u64::from_le_bytes(q)
}

/// A zero-copy view of a record header over a buffer.
///
/// Accessors read the first [`RECORD_HEADER_LEN`] bytes; anything after them (the payload,
/// when the view wraps a whole mapped file tail) is ignored.
#[derive(Debug, Clone, Copy)]
pub struct RecordHeader<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> RecordHeader<T> {
    /// Wraps a buffer without checking its length (see [`RecordHeader::check_len`]).
    pub const fn new_unchecked(buffer: T) -> RecordHeader<T> {
        RecordHeader { buffer }
    }

    /// Wraps a buffer after checking that it holds a whole header.
    pub fn new_checked(buffer: T) -> Result<RecordHeader<T>, RecordError> {
        let h = RecordHeader::new_unchecked(buffer);
        h.check_len()?;
        Ok(h)
    }

    /// Ensures that no accessor method will panic if called: the buffer holds at least
    /// [`RECORD_HEADER_LEN`] bytes.
    pub fn check_len(&self) -> Result<(), RecordError> {
        let have = self.buffer.as_ref().len();
        if have < RECORD_HEADER_LEN {
            return Err(RecordError::Truncated {
                need: RECORD_HEADER_LEN,
                have,
            });
        }
        Ok(())
    }

    /// The wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The record magic (should be [`RECORD_MAGIC`]).
    pub fn magic(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::MAGIC)
    }

    /// Length of the payload (the camera frame) that follows the header, bytes.
    pub fn payload_len(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::PAYLOAD_LEN)
    }

    /// The frame's arrival time on the host timeline, ns.
    pub fn t_host_ns(&self) -> u64 {
        read_u64(self.buffer.as_ref(), field::T_HOST_NS)
    }

    /// The sequence id field as stored (meaningful only with [`FLAG_SEQUENCE`]).
    pub fn sequence_raw(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::SEQUENCE)
    }

    /// The cycle-time field as stored (meaningful only with [`FLAG_CYCLE_TIME`]).
    pub fn cycle_time_raw(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::CYCLE_TIME)
    }

    /// Frames lost between the previous frame and this one.
    pub fn dropped(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::DROPPED)
    }

    /// The video mode byte, a Format7 index ([`Mode::format7_index`]).
    pub fn mode_byte(&self) -> u8 {
        self.buffer.as_ref()[field::MODE]
    }

    /// The flags byte ([`FLAG_SEQUENCE`], [`FLAG_CYCLE_TIME`]).
    pub fn flags(&self) -> u8 {
        self.buffer.as_ref()[field::FLAGS]
    }

    /// True when the reserved bytes are all zero, as this format version writes them.
    pub fn reserved_is_zero(&self) -> bool {
        self.buffer.as_ref()[field::RESERVED]
            .iter()
            .all(|&b| b == 0)
    }

    /// The stored CRC-32 over the header's first 36 bytes and the payload.
    pub fn crc(&self) -> u32 {
        read_u32(self.buffer.as_ref(), field::CRC)
    }

    /// The sequence id, if the record has one.
    pub fn sequence(&self) -> Option<u32> {
        (self.flags() & FLAG_SEQUENCE != 0).then(|| self.sequence_raw())
    }

    /// The embedded cycle-time stamp, if the record has one (as stored, not range-checked).
    pub fn cycle_time(&self) -> Option<CycleTime> {
        (self.flags() & FLAG_CYCLE_TIME != 0).then(|| CycleTime::from_raw(self.cycle_time_raw()))
    }

    /// The video mode, if the byte names one truthcart supports.
    pub fn mode(&self) -> Option<Mode> {
        Mode::from_format7_index(self.mode_byte())
    }

    /// Bytes the whole record occupies in the file: header, payload and padding.
    pub fn record_len(&self) -> u64 {
        record_len(self.payload_len())
    }

    /// The CRC-32 this header and `payload` should carry.
    pub fn compute_crc(&self, payload: &[u8]) -> u32 {
        let mut h = crc32fast::Hasher::new();
        h.update(&self.buffer.as_ref()[field::CRC_COVERED]);
        h.update(payload);
        h.finalize()
    }

    /// Checks the stored CRC against `payload`.
    pub fn check_crc(&self, payload: &[u8]) -> Result<(), RecordError> {
        let (stored, computed) = (self.crc(), self.compute_crc(payload));
        if stored != computed {
            return Err(RecordError::CrcMismatch { stored, computed });
        }
        Ok(())
    }

    /// The header bytes, exactly [`RECORD_HEADER_LEN`] of them.
    pub fn as_bytes(&self) -> &[u8] {
        &self.buffer.as_ref()[..RECORD_HEADER_LEN]
    }
}

fn write_u32(b: &mut [u8], f: field::Field, v: u32) {
    b[f].copy_from_slice(&v.to_le_bytes());
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> RecordHeader<T> {
    /// Sets the record magic.
    pub fn set_magic(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::MAGIC, v);
    }

    /// Sets the payload length.
    pub fn set_payload_len(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::PAYLOAD_LEN, v);
    }

    /// Sets the host arrival time, ns.
    pub fn set_t_host_ns(&mut self, v: u64) {
        self.buffer.as_mut()[field::T_HOST_NS].copy_from_slice(&v.to_le_bytes());
    }

    /// Sets the sequence id field (the flag is separate).
    pub fn set_sequence_raw(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::SEQUENCE, v);
    }

    /// Sets the cycle-time field (the flag is separate).
    pub fn set_cycle_time_raw(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::CYCLE_TIME, v);
    }

    /// Sets the dropped-frames count.
    pub fn set_dropped(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::DROPPED, v);
    }

    /// Sets the video mode byte.
    pub fn set_mode_byte(&mut self, v: u8) {
        self.buffer.as_mut()[field::MODE] = v;
    }

    /// Sets the flags byte.
    pub fn set_flags(&mut self, v: u8) {
        self.buffer.as_mut()[field::FLAGS] = v;
    }

    /// Zeroes the reserved bytes.
    pub fn clear_reserved(&mut self) {
        self.buffer.as_mut()[field::RESERVED].fill(0);
    }

    /// Sets the stored CRC.
    pub fn set_crc(&mut self, v: u32) {
        write_u32(self.buffer.as_mut(), field::CRC, v);
    }

    /// Computes the CRC over the header fields and `payload` and stores it.
    pub fn fill_crc(&mut self, payload: &[u8]) {
        let crc = self.compute_crc(payload);
        self.set_crc(crc);
    }
}

/// The parsed meaning of a record header: what the store keeps about a frame besides its
/// bytes. The payload length and CRC are not here: they follow from the payload.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecordMeta {
    /// When the frame arrived, on the host timeline, ns.
    pub t_host_ns: u64,
    /// The camera's image-info sequence id, when the frame has one (JPEG modes).
    pub sequence: Option<u32>,
    /// The IEEE-1394 cycle-time stamp the camera embedded, when it did, stored as given.
    pub cycle_time: Option<CycleTime>,
    /// The video mode, i.e. the layout of the frame's bytes.
    pub mode: Mode,
    /// Frames known to be lost between the previous frame and this one.
    pub dropped: u32,
}

impl RecordMeta {
    /// The record of a frame a [`crate::source::CameraSource`] delivered.
    pub fn from_camera(meta: &CameraFrameMeta) -> RecordMeta {
        RecordMeta {
            t_host_ns: meta.t_host_ns,
            sequence: meta.sequence,
            cycle_time: meta.cycle_time,
            mode: meta.mode,
            dropped: meta.dropped,
        }
    }

    /// The camera-source metadata of this record's frame of `len` bytes.
    pub fn to_camera(&self, len: usize) -> CameraFrameMeta {
        CameraFrameMeta {
            len,
            t_host_ns: self.t_host_ns,
            cycle_time: self.cycle_time,
            sequence: self.sequence,
            mode: self.mode,
            dropped: self.dropped,
        }
    }

    /// Parses a header: magic, mode, flags and the zero fields are checked; the CRC and the
    /// payload length are not (they need the payload and the file).
    pub fn parse<T: AsRef<[u8]>>(header: &RecordHeader<T>) -> Result<RecordMeta, RecordError> {
        header.check_len()?;
        if header.magic() != RECORD_MAGIC {
            return Err(RecordError::BadMagic {
                found: header.magic(),
            });
        }
        let mode = header.mode().ok_or(RecordError::UnknownMode {
            byte: header.mode_byte(),
        })?;
        let flags = header.flags();
        if flags & !KNOWN_FLAGS != 0 {
            return Err(RecordError::UnknownFlags { flags });
        }
        if !header.reserved_is_zero() {
            return Err(RecordError::NotZero {
                field: "reserved bytes",
            });
        }
        // "Absent" is the flag, and the field is 0 then, so that a record has exactly one
        // encoding and equal metadata always means equal header bytes.
        if flags & FLAG_SEQUENCE == 0 && header.sequence_raw() != 0 {
            return Err(RecordError::NotZero {
                field: "absent sequence id",
            });
        }
        if flags & FLAG_CYCLE_TIME == 0 && header.cycle_time_raw() != 0 {
            return Err(RecordError::NotZero {
                field: "absent cycle time",
            });
        }
        Ok(RecordMeta {
            t_host_ns: header.t_host_ns(),
            sequence: header.sequence(),
            cycle_time: header.cycle_time(),
            mode,
            dropped: header.dropped(),
        })
    }

    /// Writes this metadata, the payload length and the CRC over both into `header`.
    ///
    /// Refuses (and writes nothing) when the payload is longer than the 32-bit length field.
    /// The header buffer must be [`RecordHeader::check_len`]-valid.
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]>>(
        &self,
        header: &mut RecordHeader<T>,
        payload: &[u8],
    ) -> Result<(), RecordError> {
        let len = u32::try_from(payload.len())
            .map_err(|_| RecordError::TooLarge { len: payload.len() })?;
        header.check_len()?;
        header.set_magic(RECORD_MAGIC);
        header.set_payload_len(len);
        header.set_t_host_ns(self.t_host_ns);
        header.set_sequence_raw(self.sequence.unwrap_or(0));
        header.set_cycle_time_raw(self.cycle_time.map_or(0, CycleTime::raw));
        header.set_dropped(self.dropped);
        header.set_mode_byte(self.mode.format7_index());
        let mut flags = 0;
        if self.sequence.is_some() {
            flags |= FLAG_SEQUENCE;
        }
        if self.cycle_time.is_some() {
            flags |= FLAG_CYCLE_TIME;
        }
        header.set_flags(flags);
        header.clear_reserved();
        header.fill_crc(payload);
        Ok(())
    }

    /// The 40 header bytes of a record of this metadata and `payload`.
    pub fn header_bytes(&self, payload: &[u8]) -> Result<[u8; RECORD_HEADER_LEN], RecordError> {
        let mut bytes = [0u8; RECORD_HEADER_LEN];
        self.emit(&mut RecordHeader::new_unchecked(&mut bytes[..]), payload)?;
        Ok(bytes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn meta() -> RecordMeta {
        RecordMeta {
            t_host_ns: 1_767_225_600_123_456_789,
            sequence: Some(0xDEAD_BEEF),
            cycle_time: CycleTime::from_parts(97, 1234, 567),
            mode: Mode::JpegHalfHeight,
            dropped: 3,
        }
    }

    #[test]
    fn header_bytes_sit_where_the_layout_table_says() {
        let m = meta();
        let payload = b"camera bytes";
        let b = m.header_bytes(payload).unwrap();
        assert_eq!(&b[0..4], b"TCFR");
        assert_eq!(&b[4..8], &(payload.len() as u32).to_le_bytes());
        assert_eq!(&b[8..16], &m.t_host_ns.to_le_bytes());
        assert_eq!(&b[16..20], &0xDEAD_BEEFu32.to_le_bytes());
        assert_eq!(&b[20..24], &m.cycle_time.unwrap().raw().to_le_bytes());
        assert_eq!(&b[24..28], &3u32.to_le_bytes());
        assert_eq!(b[28], 3, "JpegHalfHeight is Format7 mode 3");
        assert_eq!(b[29], FLAG_SEQUENCE | FLAG_CYCLE_TIME);
        assert_eq!(&b[30..36], &[0; 6]);
        let mut crc = crc32fast::Hasher::new();
        crc.update(&b[..36]);
        crc.update(payload);
        assert_eq!(&b[36..40], &crc.finalize().to_le_bytes());
    }

    #[test]
    fn meta_round_trips_through_the_header_in_every_mode() {
        for mode in Mode::ALL {
            for (sequence, cycle_time) in [
                (None, None),
                (Some(0), None),
                (None, Some(CycleTime::from_raw(0))),
                (Some(u32::MAX), CycleTime::from_parts(127, 7999, 3071)),
            ] {
                let m = RecordMeta {
                    mode,
                    sequence,
                    cycle_time,
                    ..meta()
                };
                let payload = vec![mode.format7_index(); 17];
                let b = m.header_bytes(&payload).unwrap();
                let h = RecordHeader::new_checked(&b[..]).unwrap();
                assert_eq!(RecordMeta::parse(&h), Ok(m));
                assert_eq!(h.payload_len(), 17);
                assert_eq!(h.record_len(), 64);
                assert_eq!(h.check_crc(&payload), Ok(()));
            }
        }
    }

    #[test]
    fn camera_meta_converts_both_ways() {
        let m = meta();
        let c = m.to_camera(1234);
        assert_eq!(c.len, 1234);
        assert_eq!(RecordMeta::from_camera(&c), m);
    }

    #[test]
    fn damaged_headers_are_refused_with_the_reason() {
        let good = meta().header_bytes(b"x").unwrap();
        assert_eq!(
            RecordHeader::new_checked(&good[..39]).unwrap_err(),
            RecordError::Truncated { need: 40, have: 39 }
        );
        let parse = |b: &[u8]| RecordMeta::parse(&RecordHeader::new_unchecked(b));
        let mut b = good;
        b[0] = b'X';
        assert!(matches!(parse(&b), Err(RecordError::BadMagic { .. })));
        let mut b = good;
        b[28] = 5;
        assert_eq!(parse(&b), Err(RecordError::UnknownMode { byte: 5 }));
        let mut b = good;
        b[29] = 0x80;
        assert_eq!(parse(&b), Err(RecordError::UnknownFlags { flags: 0x80 }));
        let mut b = good;
        b[33] = 1;
        assert!(matches!(parse(&b), Err(RecordError::NotZero { .. })));
        let mut b = good;
        b[29] = FLAG_CYCLE_TIME; // sequence "absent" but its field is not 0
        assert_eq!(
            parse(&b),
            Err(RecordError::NotZero {
                field: "absent sequence id"
            })
        );
        let h = RecordHeader::new_unchecked(&good[..]);
        assert!(matches!(
            h.check_crc(b"y"),
            Err(RecordError::CrcMismatch { .. })
        ));
    }

    #[test]
    fn records_are_padded_to_eight_bytes() {
        assert_eq!(record_len(0), 40);
        assert_eq!(record_len(1), 48);
        assert_eq!(record_len(8), 48);
        assert_eq!(record_len(9), 56);
        assert_eq!(record_len(u32::MAX), align_up(40 + u32::MAX as u64));
    }
}
