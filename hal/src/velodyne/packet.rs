//! The Velodyne data packet: the 1206-byte UDP payload sent to port 2368.
//!
//! Twelve 100-byte firing blocks (a 2-byte block id naming the laser bank, a 2-byte encoder
//! azimuth in 0.01 deg, then 32 returns of a 2-byte raw distance and a 1-byte intensity),
//! followed by a 4-byte timestamp (microseconds past the top of the hour of the packet's first
//! firing) and two status bytes. Everything is little-endian.
//!
//! In the smoltcp manner, [`Packet`] is a zero-copy view over a buffer with named field
//! accessors (the decoder's hot path uses it) and [`Repr`] is the parsed, owned meaning (tools,
//! tests and the simulator use it; the simulator emits every packet through [`Repr::emit`]).

use thiserror::Error;

/// UDP port a Velodyne sends its data packets to (the position packets' is
/// [`POSITION_PORT`](super::position::POSITION_PORT)).
pub const DATA_PORT: u16 = 2368;
/// Length of a data packet's UDP payload in bytes.
pub const PAYLOAD_LEN: usize = 1206;
/// Firing blocks in one data packet.
pub const BLOCKS_PER_PACKET: usize = 12;
/// Returns (laser measurements) in one firing block.
pub const RETURNS_PER_BLOCK: usize = 32;
/// Encoder azimuth values are 0..36000 (hundredths of a degree).
pub const AZIMUTH_UNITS_PER_REV: u16 = 36_000;
/// Block id of an upper-bank block (lasers 0-31), read little-endian (bytes `FF EE`).
pub const BLOCK_ID_UPPER: u16 = 0xEEFF;
/// Block id of a lower-bank block (lasers 32-63), read little-endian (bytes `FF DD`).
pub const BLOCK_ID_LOWER: u16 = 0xDDFF;
/// The sensor's microsecond clock wraps at the top of every hour.
pub const MICROS_PER_HOUR: u32 = 3_600_000_000;

mod field {
    #![allow(non_snake_case)]
    /// A byte range inside the packet.
    pub type Field = core::ops::Range<usize>;

    pub const BLOCK_LEN: usize = 100;
    pub const RETURN_LEN: usize = 3;
    /// Block id, relative to the start of a block.
    pub const BLOCK_ID: Field = 0..2;
    /// Encoder azimuth, relative to the start of a block.
    pub const AZIMUTH: Field = 2..4;
    /// First return, relative to the start of a block.
    pub const RETURNS_START: usize = 4;
    /// Raw distance, relative to the start of a return.
    pub const DISTANCE: Field = 0..2;
    /// Intensity byte, relative to the start of a return.
    pub const INTENSITY: usize = 2;
    pub const TIMESTAMP: Field = 1200..1204;
    pub const STATUS_TYPE: usize = 1204;
    pub const STATUS_VALUE: usize = 1205;

    /// Offset of block `k`.
    pub const fn block(k: usize) -> usize {
        k * BLOCK_LEN
    }
    /// Offset of return `j` of block `k`.
    pub const fn ret(k: usize, j: usize) -> usize {
        block(k) + RETURNS_START + j * RETURN_LEN
    }
}

/// Byte offset of block `k` in the packet (for error messages and tools).
pub const fn block_offset(k: usize) -> usize {
    field::block(k)
}

/// Byte offset of the timestamp field.
pub const TIMESTAMP_OFFSET: usize = field::TIMESTAMP.start;

/// The laser bank a firing block belongs to, from its block id.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Bank {
    /// Block id 0xEEFF: lasers 0-31 on the HDL-64E, all 32 lasers on the HDL-32E.
    Upper,
    /// Block id 0xDDFF: lasers 32-63 on the HDL-64E.
    Lower,
}

impl Bank {
    /// The bank named by a block id, or `None` for an id that no supported sensor sends.
    pub const fn from_block_id(id: u16) -> Option<Bank> {
        match id {
            BLOCK_ID_UPPER => Some(Bank::Upper),
            BLOCK_ID_LOWER => Some(Bank::Lower),
            _ => None,
        }
    }

    /// The block id that names this bank on the wire.
    pub const fn block_id(self) -> u16 {
        match self {
            Bank::Upper => BLOCK_ID_UPPER,
            Bank::Lower => BLOCK_ID_LOWER,
        }
    }

    /// Laser id of the bank's first laser (0 upper, 32 lower).
    pub const fn laser_base(self) -> u8 {
        match self {
            Bank::Upper => 0,
            Bank::Lower => 32,
        }
    }
}

/// What is wrong with a malformed packet, without the details: callers count malformed
/// packets by kind (an array indexed by `kind as usize` works; see [`MalformedKind::ALL`]).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum MalformedKind {
    /// Shorter than 1206 bytes.
    Truncated,
    /// Longer than 1206 bytes.
    Oversized,
    /// A block id other than 0xEEFF or 0xDDFF.
    UnknownBlockId,
    /// A known block id that the configured model never sends (0xDDFF from an HDL-32E).
    UnexpectedBank,
    /// An encoder azimuth of 36000 or more.
    AzimuthOutOfRange,
    /// A timestamp of an hour or more (the field counts microseconds past the hour).
    TimestampOutOfRange,
    /// The dual-return layout (HDL-64E S3 dual mode, or HDL-32E return mode 0x39), which the
    /// single-return decoder must not silently misread.
    DualReturn,
}

impl MalformedKind {
    /// Every kind, in declaration order (`ALL[kind as usize] == kind`).
    pub const ALL: [MalformedKind; 7] = [
        MalformedKind::Truncated,
        MalformedKind::Oversized,
        MalformedKind::UnknownBlockId,
        MalformedKind::UnexpectedBank,
        MalformedKind::AzimuthOutOfRange,
        MalformedKind::TimestampOutOfRange,
        MalformedKind::DualReturn,
    ];

    /// A short stable name for logs and counters (`"truncated"`, `"unknown_block_id"`, ...).
    pub const fn name(self) -> &'static str {
        match self {
            MalformedKind::Truncated => "truncated",
            MalformedKind::Oversized => "oversized",
            MalformedKind::UnknownBlockId => "unknown_block_id",
            MalformedKind::UnexpectedBank => "unexpected_bank",
            MalformedKind::AzimuthOutOfRange => "azimuth_out_of_range",
            MalformedKind::TimestampOutOfRange => "timestamp_out_of_range",
            MalformedKind::DualReturn => "dual_return",
        }
    }
}

/// Malformed-packet counters, one per [`MalformedKind`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct MalformedCounts {
    counts: [u64; MalformedKind::ALL.len()],
}

impl MalformedCounts {
    /// Counts one packet of `kind`.
    pub fn add(&mut self, kind: MalformedKind) {
        self.counts[kind as usize] += 1;
    }

    /// Packets counted of `kind`.
    pub fn get(&self, kind: MalformedKind) -> u64 {
        self.counts[kind as usize]
    }

    /// Packets counted of every kind.
    pub fn total(&self) -> u64 {
        self.counts.iter().sum()
    }

    /// (kind, count) for every kind, zeros included.
    pub fn iter(&self) -> impl Iterator<Item = (MalformedKind, u64)> + '_ {
        MalformedKind::ALL.iter().map(|&k| (k, self.get(k)))
    }
}

/// Why a buffer is not a valid data packet, with the byte offset and value at fault.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Error)]
pub enum PacketError {
    /// The buffer is shorter than a data packet.
    #[error("data packet truncated: {len} bytes, expected {PAYLOAD_LEN}")]
    Truncated {
        /// Actual length in bytes.
        len: usize,
    },
    /// The buffer is longer than a data packet.
    #[error("data packet oversized: {len} bytes, expected {PAYLOAD_LEN}")]
    Oversized {
        /// Actual length in bytes.
        len: usize,
    },
    /// A block id that is neither 0xEEFF nor 0xDDFF.
    #[error("block {block} (byte {offset}): unknown block id {block_id:#06x}")]
    UnknownBlockId {
        /// Block index 0..12.
        block: usize,
        /// Byte offset of the block id.
        offset: usize,
        /// The id read (little-endian).
        block_id: u16,
    },
    /// A valid block id that the configured sensor model never sends.
    #[error("block {block} (byte {offset}): block id {block_id:#06x} is not sent by the {model}")]
    UnexpectedBank {
        /// Block index 0..12.
        block: usize,
        /// Byte offset of the block id.
        offset: usize,
        /// The id read (little-endian).
        block_id: u16,
        /// The configured model's name.
        model: &'static str,
    },
    /// An encoder azimuth outside 0..36000.
    #[error("block {block} (byte {offset}): azimuth {azimuth_centideg} is not below 36000")]
    AzimuthOutOfRange {
        /// Block index 0..12.
        block: usize,
        /// Byte offset of the azimuth field.
        offset: usize,
        /// The value read, in 0.01 deg.
        azimuth_centideg: u16,
    },
    /// A timestamp of an hour or more.
    #[error("timestamp (byte {offset}) {timestamp_us} us is not below one hour")]
    TimestampOutOfRange {
        /// Byte offset of the timestamp field.
        offset: usize,
        /// The value read.
        timestamp_us: u32,
    },
    /// The dual-return layout, which this single-return decoder rejects.
    #[error(
        "dual-return packet (blocks 0 and 2 share azimuth {azimuth_centideg}): \
         only single-return mode is supported; set the sensor to strongest or last return"
    )]
    DualReturn {
        /// The azimuth shared by the repeated firing.
        azimuth_centideg: u16,
    },
}

impl PacketError {
    /// The kind of malformation, for counting.
    pub const fn kind(&self) -> MalformedKind {
        match self {
            PacketError::Truncated { .. } => MalformedKind::Truncated,
            PacketError::Oversized { .. } => MalformedKind::Oversized,
            PacketError::UnknownBlockId { .. } => MalformedKind::UnknownBlockId,
            PacketError::UnexpectedBank { .. } => MalformedKind::UnexpectedBank,
            PacketError::AzimuthOutOfRange { .. } => MalformedKind::AzimuthOutOfRange,
            PacketError::TimestampOutOfRange { .. } => MalformedKind::TimestampOutOfRange,
            PacketError::DualReturn { .. } => MalformedKind::DualReturn,
        }
    }
}

#[inline(always)]
fn read_u16(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

#[inline(always)]
fn write_u16(b: &mut [u8], at: usize, v: u16) {
    b[at..at + 2].copy_from_slice(&v.to_le_bytes());
}

/// A zero-copy view of a data packet over any byte buffer.
///
/// Accessors panic if the buffer is shorter than [`PAYLOAD_LEN`] (use
/// [`Packet::new_checked`] or [`Packet::check_len`] first) or if a block index is 12 or more
/// or a return index 32 or more (those are programming errors, not bad data).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Packet<T> {
    /// Wraps a buffer without checking anything.
    pub const fn new_unchecked(buffer: T) -> Packet<T> {
        Packet { buffer }
    }

    /// Wraps a buffer after checking its length ([`Packet::check_len`]) and every field that
    /// has a fixed set of valid values ([`Packet::check_fields`]).
    pub fn new_checked(buffer: T) -> Result<Packet<T>, PacketError> {
        let packet = Packet::new_unchecked(buffer);
        packet.check_len()?;
        packet.check_fields()?;
        Ok(packet)
    }

    /// Ensures that no accessor method will panic if called: the buffer is exactly
    /// [`PAYLOAD_LEN`] bytes (a longer datagram is not a data packet either).
    pub fn check_len(&self) -> Result<(), PacketError> {
        let len = self.buffer.as_ref().len();
        match len.cmp(&PAYLOAD_LEN) {
            core::cmp::Ordering::Less => Err(PacketError::Truncated { len }),
            core::cmp::Ordering::Greater => Err(PacketError::Oversized { len }),
            core::cmp::Ordering::Equal => Ok(()),
        }
    }

    /// Checks every block id (0xEEFF or 0xDDFF), every azimuth (below 36000) and the
    /// timestamp (below one hour). Call after [`Packet::check_len`]. Dual-return layout is a
    /// valid wire format and is *not* rejected here (see [`Packet::looks_dual_return`]).
    pub fn check_fields(&self) -> Result<(), PacketError> {
        for k in 0..BLOCKS_PER_PACKET {
            let block_id = self.block_id(k);
            if Bank::from_block_id(block_id).is_none() {
                return Err(PacketError::UnknownBlockId {
                    block: k,
                    offset: field::block(k) + field::BLOCK_ID.start,
                    block_id,
                });
            }
            let azimuth_centideg = self.azimuth_centideg(k);
            if azimuth_centideg >= AZIMUTH_UNITS_PER_REV {
                return Err(PacketError::AzimuthOutOfRange {
                    block: k,
                    offset: field::block(k) + field::AZIMUTH.start,
                    azimuth_centideg,
                });
            }
        }
        let timestamp_us = self.timestamp_us();
        if timestamp_us >= MICROS_PER_HOUR {
            return Err(PacketError::TimestampOutOfRange {
                offset: field::TIMESTAMP.start,
                timestamp_us,
            });
        }
        Ok(())
    }

    /// Consumes the view and returns the buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// The whole underlying buffer.
    pub fn as_bytes(&self) -> &[u8] {
        self.buffer.as_ref()
    }

    /// Block id of block `k` (0xEEFF upper, 0xDDFF lower), read little-endian.
    #[inline]
    pub fn block_id(&self, k: usize) -> u16 {
        assert!(k < BLOCKS_PER_PACKET);
        read_u16(
            self.buffer.as_ref(),
            field::block(k) + field::BLOCK_ID.start,
        )
    }

    /// The bank of block `k`, or `None` for an unknown block id.
    #[inline]
    pub fn bank(&self, k: usize) -> Option<Bank> {
        Bank::from_block_id(self.block_id(k))
    }

    /// Encoder azimuth of block `k` at its first firing, in 0.01 deg.
    #[inline]
    pub fn azimuth_centideg(&self, k: usize) -> u16 {
        assert!(k < BLOCKS_PER_PACKET);
        read_u16(self.buffer.as_ref(), field::block(k) + field::AZIMUTH.start)
    }

    /// Raw distance of return `j` in block `k`, in units of the calibration's distance
    /// resolution (2 mm on the HDL-64E S2 and HDL-32E); 0 means no return.
    #[inline]
    pub fn distance_raw(&self, k: usize, j: usize) -> u16 {
        assert!(k < BLOCKS_PER_PACKET && j < RETURNS_PER_BLOCK);
        read_u16(
            self.buffer.as_ref(),
            field::ret(k, j) + field::DISTANCE.start,
        )
    }

    /// Raw intensity of return `j` in block `k`.
    #[inline]
    pub fn intensity(&self, k: usize, j: usize) -> u8 {
        assert!(k < BLOCKS_PER_PACKET && j < RETURNS_PER_BLOCK);
        self.buffer.as_ref()[field::ret(k, j) + field::INTENSITY]
    }

    /// Microseconds past the top of the hour of the packet's first firing (sensor clock).
    #[inline]
    pub fn timestamp_us(&self) -> u32 {
        let b = &self.buffer.as_ref()[field::TIMESTAMP];
        u32::from_le_bytes([b[0], b[1], b[2], b[3]])
    }

    /// Status type byte (HDL-64E: one of `H M S D N Y G T V 1..7`; HDL-32E: return mode).
    #[inline]
    pub fn status_type(&self) -> u8 {
        self.buffer.as_ref()[field::STATUS_TYPE]
    }

    /// Status value byte (HDL-64E: the value for [`Packet::status_type`]; HDL-32E: the
    /// factory/model byte).
    #[inline]
    pub fn status_value(&self) -> u8 {
        self.buffer.as_ref()[field::STATUS_VALUE]
    }

    /// A view of block `k`.
    #[inline]
    pub fn block(&self, k: usize) -> Block<&[u8]> {
        assert!(k < BLOCKS_PER_PACKET);
        let start = field::block(k);
        Block::new_unchecked(&self.buffer.as_ref()[start..start + field::BLOCK_LEN])
    }

    /// True if the packet has the HDL-64E S3 dual-return layout: three firings per packet,
    /// each sent twice (strongest then last), so blocks 0/2, 4/6 and 8/10 (and the lower
    /// blocks 1/3, 5/7, 9/11) share an azimuth while consecutive firings do not.
    ///
    /// A stopped motor makes every azimuth equal; that is not taken for dual return. In
    /// single-return mode at the slowest supported 300 RPM the encoder still advances about
    /// 8.6 centidegrees per 48 us firing, so blocks 0 and 2 never share an azimuth.
    pub fn looks_dual_return(&self) -> bool {
        let az = |k| self.azimuth_centideg(k);
        let pairs_repeat = (0..3).all(|f| {
            let k = 4 * f;
            az(k) == az(k + 2) && az(k + 1) == az(k + 3)
        });
        let moving = az(0) != az(4) || az(4) != az(8);
        pairs_repeat && moving
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Packet<T> {
    /// Sets the block id of block `k`.
    #[inline]
    pub fn set_block_id(&mut self, k: usize, id: u16) {
        assert!(k < BLOCKS_PER_PACKET);
        write_u16(
            self.buffer.as_mut(),
            field::block(k) + field::BLOCK_ID.start,
            id,
        );
    }

    /// Sets the encoder azimuth of block `k`, in 0.01 deg.
    #[inline]
    pub fn set_azimuth_centideg(&mut self, k: usize, azimuth_centideg: u16) {
        assert!(k < BLOCKS_PER_PACKET);
        write_u16(
            self.buffer.as_mut(),
            field::block(k) + field::AZIMUTH.start,
            azimuth_centideg,
        );
    }

    /// Sets the raw distance of return `j` in block `k`.
    #[inline]
    pub fn set_distance_raw(&mut self, k: usize, j: usize, distance_raw: u16) {
        assert!(k < BLOCKS_PER_PACKET && j < RETURNS_PER_BLOCK);
        write_u16(
            self.buffer.as_mut(),
            field::ret(k, j) + field::DISTANCE.start,
            distance_raw,
        );
    }

    /// Sets the raw intensity of return `j` in block `k`.
    #[inline]
    pub fn set_intensity(&mut self, k: usize, j: usize, intensity: u8) {
        assert!(k < BLOCKS_PER_PACKET && j < RETURNS_PER_BLOCK);
        self.buffer.as_mut()[field::ret(k, j) + field::INTENSITY] = intensity;
    }

    /// Sets the timestamp (microseconds past the hour of the first firing).
    #[inline]
    pub fn set_timestamp_us(&mut self, timestamp_us: u32) {
        self.buffer.as_mut()[field::TIMESTAMP].copy_from_slice(&timestamp_us.to_le_bytes());
    }

    /// Sets the status type byte.
    #[inline]
    pub fn set_status_type(&mut self, status_type: u8) {
        self.buffer.as_mut()[field::STATUS_TYPE] = status_type;
    }

    /// Sets the status value byte.
    #[inline]
    pub fn set_status_value(&mut self, status_value: u8) {
        self.buffer.as_mut()[field::STATUS_VALUE] = status_value;
    }
}

/// A zero-copy view of one 100-byte firing block.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Block<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Block<T> {
    /// Length of a firing block in bytes.
    pub const LEN: usize = field::BLOCK_LEN;

    /// Wraps a buffer of at least [`Block::LEN`] bytes without checking.
    pub const fn new_unchecked(buffer: T) -> Block<T> {
        Block { buffer }
    }

    /// The block id (0xEEFF upper, 0xDDFF lower).
    #[inline]
    pub fn block_id(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::BLOCK_ID.start)
    }

    /// The bank, or `None` for an unknown block id.
    #[inline]
    pub fn bank(&self) -> Option<Bank> {
        Bank::from_block_id(self.block_id())
    }

    /// Encoder azimuth at the block's first firing, in 0.01 deg.
    #[inline]
    pub fn azimuth_centideg(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::AZIMUTH.start)
    }

    /// Raw distance of return `j` (0 = no return).
    #[inline]
    pub fn distance_raw(&self, j: usize) -> u16 {
        assert!(j < RETURNS_PER_BLOCK);
        read_u16(
            self.buffer.as_ref(),
            field::ret(0, j) + field::DISTANCE.start,
        )
    }

    /// Raw intensity of return `j`.
    #[inline]
    pub fn intensity(&self, j: usize) -> u8 {
        assert!(j < RETURNS_PER_BLOCK);
        self.buffer.as_ref()[field::ret(0, j) + field::INTENSITY]
    }
}

/// One return as sent: raw distance and raw intensity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Hash)]
pub struct ReturnRepr {
    /// Raw distance in units of the distance resolution; 0 = no return.
    pub distance_raw: u16,
    /// Raw intensity.
    pub intensity: u8,
}

/// One firing block's meaning.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub struct BlockRepr {
    /// Which laser bank fired.
    pub bank: Bank,
    /// Encoder azimuth at the block's first firing, 0..36000 (0.01 deg).
    pub azimuth_centideg: u16,
    /// The bank's 32 returns, in laser order.
    pub returns: [ReturnRepr; RETURNS_PER_BLOCK],
}

impl Default for BlockRepr {
    fn default() -> Self {
        BlockRepr {
            bank: Bank::Upper,
            azimuth_centideg: 0,
            returns: [ReturnRepr::default(); RETURNS_PER_BLOCK],
        }
    }
}

/// A data packet's meaning, owned.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct Repr {
    /// The 12 firing blocks in wire order.
    pub blocks: [BlockRepr; BLOCKS_PER_PACKET],
    /// Microseconds past the top of the hour of the first firing.
    pub timestamp_us: u32,
    /// Status type byte.
    pub status_type: u8,
    /// Status value byte.
    pub status_value: u8,
}

impl Repr {
    /// Parses a packet view, checking its length and fields like [`Packet::new_checked`].
    pub fn parse<T: AsRef<[u8]> + ?Sized>(packet: &Packet<&T>) -> Result<Repr, PacketError> {
        packet.check_len()?;
        packet.check_fields()?;
        let mut repr = Repr {
            timestamp_us: packet.timestamp_us(),
            status_type: packet.status_type(),
            status_value: packet.status_value(),
            ..Repr::default()
        };
        for (k, block) in repr.blocks.iter_mut().enumerate() {
            // check_fields has accepted every block id.
            block.bank = packet.bank(k).unwrap_or(Bank::Upper);
            block.azimuth_centideg = packet.azimuth_centideg(k);
            for (j, ret) in block.returns.iter_mut().enumerate() {
                ret.distance_raw = packet.distance_raw(k, j);
                ret.intensity = packet.intensity(k, j);
            }
        }
        Ok(repr)
    }

    /// Length of the emitted packet in bytes.
    pub const fn buffer_len(&self) -> usize {
        PAYLOAD_LEN
    }

    /// Writes every field into `packet`, whose buffer must hold at least [`PAYLOAD_LEN`]
    /// bytes (panics otherwise, like any accessor on a short buffer).
    pub fn emit<T: AsRef<[u8]> + AsMut<[u8]> + ?Sized>(&self, packet: &mut Packet<&mut T>) {
        for (k, block) in self.blocks.iter().enumerate() {
            packet.set_block_id(k, block.bank.block_id());
            packet.set_azimuth_centideg(k, block.azimuth_centideg);
            for (j, ret) in block.returns.iter().enumerate() {
                packet.set_distance_raw(k, j, ret.distance_raw);
                packet.set_intensity(k, j, ret.intensity);
            }
        }
        packet.set_timestamp_us(self.timestamp_us);
        packet.set_status_type(self.status_type);
        packet.set_status_value(self.status_value);
    }

    /// Emits into a fresh array.
    pub fn to_bytes(&self) -> [u8; PAYLOAD_LEN] {
        let mut bytes = [0u8; PAYLOAD_LEN];
        self.emit(&mut Packet::new_unchecked(&mut bytes[..]));
        bytes
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A repr in which every field has a distinct, non-trivial value.
    fn distinctive_repr() -> Repr {
        let mut repr = Repr {
            timestamp_us: 3_599_999_123,
            status_type: b'T',
            status_value: 41,
            ..Repr::default()
        };
        for (k, block) in repr.blocks.iter_mut().enumerate() {
            block.bank = if k % 2 == 0 { Bank::Upper } else { Bank::Lower };
            block.azimuth_centideg = (35_990 + 17 * (k as u16 / 2)) % 36_000;
            for (j, ret) in block.returns.iter_mut().enumerate() {
                ret.distance_raw = (k * 1000 + j * 31 + 0x0101) as u16 ^ 0x8000;
                ret.intensity = (k * 32 + j) as u8 ^ 0x5a;
            }
        }
        repr
    }

    #[test]
    fn every_field_round_trips_through_bytes() {
        let repr = distinctive_repr();
        let bytes = repr.to_bytes();
        let packet = Packet::new_checked(&bytes[..]).expect("valid packet");
        for k in 0..BLOCKS_PER_PACKET {
            let b = &repr.blocks[k];
            assert_eq!(packet.bank(k), Some(b.bank));
            assert_eq!(packet.block_id(k), b.bank.block_id());
            assert_eq!(packet.azimuth_centideg(k), b.azimuth_centideg);
            assert_eq!(packet.block(k).azimuth_centideg(), b.azimuth_centideg);
            for j in 0..RETURNS_PER_BLOCK {
                assert_eq!(packet.distance_raw(k, j), b.returns[j].distance_raw);
                assert_eq!(packet.intensity(k, j), b.returns[j].intensity);
                assert_eq!(packet.block(k).distance_raw(j), b.returns[j].distance_raw);
                assert_eq!(packet.block(k).intensity(j), b.returns[j].intensity);
            }
        }
        assert_eq!(packet.timestamp_us(), repr.timestamp_us);
        assert_eq!(packet.status_type(), repr.status_type);
        assert_eq!(packet.status_value(), repr.status_value);
        assert_eq!(Repr::parse(&packet).expect("parse"), repr);
    }

    #[test]
    fn wire_layout_is_little_endian_at_documented_offsets() {
        let mut repr = Repr::default();
        repr.blocks[3].bank = Bank::Lower;
        repr.blocks[3].azimuth_centideg = 0x1234;
        repr.blocks[3].returns[5] = ReturnRepr {
            distance_raw: 0xABCD,
            intensity: 0x77,
        };
        repr.timestamp_us = 0x0102_0304;
        repr.status_type = b'H';
        repr.status_value = 9;
        let b = repr.to_bytes();
        assert_eq!(&b[0..2], &[0xFF, 0xEE]);
        assert_eq!(&b[300..302], &[0xFF, 0xDD]);
        assert_eq!(&b[302..304], &[0x34, 0x12]);
        let r = 300 + 4 + 3 * 5;
        assert_eq!(&b[r..r + 3], &[0xCD, 0xAB, 0x77]);
        assert_eq!(&b[1200..1206], &[0x04, 0x03, 0x02, 0x01, b'H', 9]);
    }

    #[test]
    fn setters_round_trip_every_field() {
        let mut bytes = [0u8; PAYLOAD_LEN];
        let mut p = Packet::new_unchecked(&mut bytes[..]);
        for k in 0..BLOCKS_PER_PACKET {
            p.set_block_id(k, BLOCK_ID_LOWER);
            p.set_azimuth_centideg(k, 100 * k as u16 + 7);
            for j in 0..RETURNS_PER_BLOCK {
                p.set_distance_raw(k, j, (k * 37 + j * 1013) as u16);
                p.set_intensity(k, j, (k + j * 3) as u8);
            }
        }
        p.set_timestamp_us(123_456_789);
        p.set_status_type(b'7');
        p.set_status_value(0xFE);
        let p = Packet::new_checked(p.into_inner()).expect("valid");
        for k in 0..BLOCKS_PER_PACKET {
            assert_eq!(p.bank(k), Some(Bank::Lower));
            assert_eq!(p.azimuth_centideg(k), 100 * k as u16 + 7);
            for j in 0..RETURNS_PER_BLOCK {
                assert_eq!(p.distance_raw(k, j), (k * 37 + j * 1013) as u16);
                assert_eq!(p.intensity(k, j), (k + j * 3) as u8);
            }
        }
        assert_eq!(p.timestamp_us(), 123_456_789);
        assert_eq!((p.status_type(), p.status_value()), (b'7', 0xFE));
    }

    #[test]
    fn wrong_lengths_are_rejected_by_kind() {
        let bytes = distinctive_repr().to_bytes();
        let short = Packet::new_checked(&bytes[..1205]).unwrap_err();
        assert_eq!(short, PacketError::Truncated { len: 1205 });
        assert_eq!(short.kind(), MalformedKind::Truncated);
        let mut long = bytes.to_vec();
        long.push(0);
        let err = Packet::new_checked(&long[..]).unwrap_err();
        assert_eq!(err.kind(), MalformedKind::Oversized);
        assert!(Packet::new_checked(&[][..]).is_err());
    }

    #[test]
    fn unknown_block_id_is_rejected_with_block_and_offset() {
        let mut bytes = distinctive_repr().to_bytes();
        bytes[700] = 0xFF;
        bytes[701] = 0xCC;
        let err = Packet::new_checked(&bytes[..]).unwrap_err();
        assert_eq!(
            err,
            PacketError::UnknownBlockId {
                block: 7,
                offset: 700,
                block_id: 0xCCFF
            }
        );
        assert_eq!(err.kind(), MalformedKind::UnknownBlockId);
        assert!(err.to_string().contains("block 7"));
    }

    #[test]
    fn azimuth_and_timestamp_out_of_range_are_rejected() {
        let mut bytes = distinctive_repr().to_bytes();
        Packet::new_unchecked(&mut bytes[..]).set_azimuth_centideg(11, 36_000);
        let err = Packet::new_checked(&bytes[..]).unwrap_err();
        assert_eq!(
            err,
            PacketError::AzimuthOutOfRange {
                block: 11,
                offset: 1102,
                azimuth_centideg: 36_000
            }
        );
        let mut bytes = distinctive_repr().to_bytes();
        Packet::new_unchecked(&mut bytes[..]).set_timestamp_us(MICROS_PER_HOUR);
        let err = Packet::new_checked(&bytes[..]).unwrap_err();
        assert_eq!(err.kind(), MalformedKind::TimestampOutOfRange);
        assert!(Repr::parse(&Packet::new_unchecked(&bytes[..])).is_err());
    }

    #[test]
    fn dual_return_layout_is_recognised_and_single_is_not() {
        let single = distinctive_repr();
        let bytes = single.to_bytes();
        assert!(!Packet::new_unchecked(&bytes[..]).looks_dual_return());

        // S3 dual: firings f = 0..3 at azimuth a_f, blocks 4f..4f+3 = upper, lower (strongest),
        // upper, lower (last).
        let mut dual = single;
        for (k, block) in dual.blocks.iter_mut().enumerate() {
            block.azimuth_centideg = 1000 + 17 * (k as u16 / 4);
        }
        let bytes = dual.to_bytes();
        assert!(Packet::new_unchecked(&bytes[..]).looks_dual_return());

        // A stopped motor: every azimuth equal is not dual return.
        let mut stopped = single;
        for block in stopped.blocks.iter_mut() {
            block.azimuth_centideg = 4242;
        }
        let bytes = stopped.to_bytes();
        assert!(!Packet::new_unchecked(&bytes[..]).looks_dual_return());
    }

    #[test]
    fn malformed_kinds_index_their_table() {
        for (i, kind) in MalformedKind::ALL.iter().enumerate() {
            assert_eq!(*kind as usize, i);
            assert!(!kind.name().is_empty());
        }
    }
}
