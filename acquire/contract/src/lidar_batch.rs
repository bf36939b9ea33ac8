//! The payload of a LIDAR batch sample: the datagrams of one drain burst, back to back, each
//! as a fixed record head followed by its bytes, padded to 8 bytes.
//!
//! ```text
//!  0  t_host_ns           u64   receive stamp, CLOCK_MONOTONIC ns (the host timeline)
//!  8  kernel_realtime_ns  u64   the kernel's SO_TIMESTAMPNS stamp, CLOCK_REALTIME ns
//! 16  sequence            u64   index among the datagrams the receive path accepted
//! 24  kernel_drops        u64   the kernel's cumulative socket drop count (SO_RXQ_OVFL)
//! 32  source_ip           [u8; 4]
//! 36  source_port         u16
//! 38  flags               u16   bit 0 malformed (not a valid data packet), bit 1 truncated
//! 40  wire_len            u32   the datagram's length on the wire
//! 44  len                 u16   bytes stored after the head
//! 46  reserved            u16
//! 48  payload             [u8; len], then zero padding to a multiple of 8
//! ```
//!
//! Integers are little-endian. [`LidarBatch`] reads a payload in place (the subscriber side);
//! [`LidarBatchWriter`] appends records into a buffer (the publisher side).

use std::net::{Ipv4Addr, SocketAddrV4};

mod field {
    use std::ops::Range;

    pub const T_HOST_NS: Range<usize> = 0..8;
    pub const KERNEL_REALTIME_NS: Range<usize> = 8..16;
    pub const SEQUENCE: Range<usize> = 16..24;
    pub const KERNEL_DROPS: Range<usize> = 24..32;
    pub const SOURCE_IP: Range<usize> = 32..36;
    pub const SOURCE_PORT: Range<usize> = 36..38;
    pub const FLAGS: Range<usize> = 38..40;
    pub const WIRE_LEN: Range<usize> = 40..44;
    pub const LEN: Range<usize> = 44..46;
    pub const PAYLOAD: usize = 48;
}

/// The largest datagram a batch carries, bytes: 1472 is the largest UDP payload one standard
/// 1500-byte Ethernet frame carries, so anything the sensor can send unfragmented fits (a
/// data packet is 1206 bytes); the daemon stores longer datagrams cut and flags them.
pub const MAX_DATAGRAM_BYTES: usize = 1472;

/// Bytes of a record's head, before the datagram's bytes.
pub const RECORD_HEAD_LEN: usize = field::PAYLOAD;

const FLAG_MALFORMED: u16 = 1;
const FLAG_TRUNCATED: u16 = 2;

/// Bytes a record of a `len`-byte datagram takes, padding included.
pub const fn record_len(len: usize) -> usize {
    (RECORD_HEAD_LEN + len + 7) & !7
}

/// Why a batch payload cannot be read.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum LidarBatchError {
    /// A record's head or bytes run past the end of the payload.
    #[error("LIDAR batch: record {index} at byte {offset} runs past the payload's {len} bytes")]
    Truncated {
        /// Which record (0-based).
        index: usize,
        /// Where it starts in the payload.
        offset: usize,
        /// The payload's length.
        len: usize,
    },
}

/// A batch payload read in place, `packet_count` records long.
#[derive(Debug, Clone, Copy)]
pub struct LidarBatch<T: AsRef<[u8]>> {
    buffer: T,
    packet_count: usize,
}

impl<T: AsRef<[u8]>> LidarBatch<T> {
    /// Wraps a payload without looking at it.
    pub fn new_unchecked(buffer: T, packet_count: usize) -> LidarBatch<T> {
        LidarBatch {
            buffer,
            packet_count,
        }
    }

    /// Wraps a payload and checks it ([`LidarBatch::check_len`]).
    pub fn new_checked(buffer: T, packet_count: usize) -> Result<LidarBatch<T>, LidarBatchError> {
        let batch = LidarBatch::new_unchecked(buffer, packet_count);
        batch.check_len()?;
        Ok(batch)
    }

    /// Ensures that no accessor method will panic if called: the payload holds
    /// `packet_count` whole records.
    pub fn check_len(&self) -> Result<(), LidarBatchError> {
        let bytes = self.buffer.as_ref();
        let mut offset = 0;
        for index in 0..self.packet_count {
            let end = bytes
                .get(offset..offset + RECORD_HEAD_LEN)
                .map(|head| offset + record_len(usize::from(read_u16(head, field::LEN))));
            match end {
                Some(end) if end <= bytes.len() => offset = end,
                _ => {
                    return Err(LidarBatchError::Truncated {
                        index,
                        offset,
                        len: bytes.len(),
                    })
                }
            }
        }
        Ok(())
    }

    /// Datagrams in the batch.
    pub fn packet_count(&self) -> usize {
        self.packet_count
    }

    /// True if the batch holds no datagram.
    pub fn is_empty(&self) -> bool {
        self.packet_count == 0
    }

    /// The datagrams in arrival order.
    pub fn packets(&self) -> Packets<'_> {
        Packets {
            bytes: self.buffer.as_ref(),
            remaining: self.packet_count,
        }
    }

    /// The payload bytes.
    pub fn into_inner(self) -> T {
        self.buffer
    }
}

/// The datagrams of a [`LidarBatch`], in arrival order.
#[derive(Debug, Clone)]
pub struct Packets<'a> {
    bytes: &'a [u8],
    remaining: usize,
}

impl<'a> Iterator for Packets<'a> {
    type Item = BatchPacket<'a>;

    fn next(&mut self) -> Option<BatchPacket<'a>> {
        if self.remaining == 0 {
            return None;
        }
        let head = self.bytes.get(..RECORD_HEAD_LEN)?;
        let len = usize::from(read_u16(head, field::LEN));
        let record = self.bytes.get(..record_len(len))?;
        self.bytes = &self.bytes[record.len()..];
        self.remaining -= 1;
        Some(BatchPacket { record, len })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        (0, Some(self.remaining))
    }
}

/// One datagram of a batch, read in place.
#[derive(Debug, Clone, Copy)]
pub struct BatchPacket<'a> {
    record: &'a [u8],
    len: usize,
}

impl<'a> BatchPacket<'a> {
    /// The stored bytes (the whole datagram unless [`BatchPacket::is_truncated`]).
    pub fn payload(&self) -> &'a [u8] {
        &self.record[field::PAYLOAD..field::PAYLOAD + self.len]
    }

    /// Receive stamp on the host timeline, CLOCK_MONOTONIC ns.
    pub fn t_host_ns(&self) -> u64 {
        read_u64(self.record, field::T_HOST_NS)
    }

    /// The kernel's receive stamp, CLOCK_REALTIME ns since the epoch.
    pub fn kernel_realtime_ns(&self) -> u64 {
        read_u64(self.record, field::KERNEL_REALTIME_NS)
    }

    /// Index among the datagrams the receive path accepted (gaps: the ring was full).
    pub fn sequence(&self) -> u64 {
        read_u64(self.record, field::SEQUENCE)
    }

    /// The kernel's cumulative socket drop count as of this datagram.
    pub fn kernel_drops(&self) -> u64 {
        read_u64(self.record, field::KERNEL_DROPS)
    }

    /// The sender.
    pub fn source(&self) -> SocketAddrV4 {
        let ip = &self.record[field::SOURCE_IP];
        SocketAddrV4::new(
            Ipv4Addr::new(ip[0], ip[1], ip[2], ip[3]),
            read_u16(self.record, field::SOURCE_PORT),
        )
    }

    /// The datagram's length on the wire.
    pub fn wire_len(&self) -> usize {
        read_u32(self.record, field::WIRE_LEN) as usize
    }

    /// True if the datagram is not a valid Velodyne data packet (delivered all the same).
    pub fn is_malformed(&self) -> bool {
        read_u16(self.record, field::FLAGS) & FLAG_MALFORMED != 0
    }

    /// True if only the datagram's start is stored.
    pub fn is_truncated(&self) -> bool {
        read_u16(self.record, field::FLAGS) & FLAG_TRUNCATED != 0
    }

    /// The parsed, owned meaning.
    pub fn to_repr(&self) -> BatchPacketRepr {
        BatchPacketRepr {
            t_host_ns: self.t_host_ns(),
            kernel_realtime_ns: self.kernel_realtime_ns(),
            sequence: self.sequence(),
            kernel_drops: self.kernel_drops(),
            source: self.source(),
            wire_len: self.wire_len(),
            malformed: self.is_malformed(),
            payload: self.payload().to_vec(),
        }
    }
}

/// One datagram of a batch as owned values (tools and tests).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct BatchPacketRepr {
    /// Receive stamp on the host timeline, CLOCK_MONOTONIC ns.
    pub t_host_ns: u64,
    /// The kernel's receive stamp, CLOCK_REALTIME ns.
    pub kernel_realtime_ns: u64,
    /// Index among the datagrams the receive path accepted.
    pub sequence: u64,
    /// The kernel's cumulative socket drop count.
    pub kernel_drops: u64,
    /// The sender.
    pub source: SocketAddrV4,
    /// Length on the wire (more than `payload.len()` when truncated).
    pub wire_len: usize,
    /// Not a valid data packet.
    pub malformed: bool,
    /// The stored bytes (at most `u16::MAX`).
    pub payload: Vec<u8>,
}

/// Appends records into a preallocated buffer; the publisher copies the filled part into a
/// loaned sample (the slice length of a loan is fixed when it is loaned, and a batch's
/// length is known only at the end of the burst).
#[derive(Debug)]
pub struct LidarBatchWriter {
    buffer: Vec<u8>,
    used: usize,
    packet_count: usize,
    max_packets: usize,
}

impl LidarBatchWriter {
    /// Room for `max_packets` datagrams of up to `max_datagram_len` bytes each.
    pub fn new(max_packets: usize, max_datagram_len: usize) -> LidarBatchWriter {
        LidarBatchWriter {
            buffer: vec![0; max_packets * record_len(max_datagram_len)],
            used: 0,
            packet_count: 0,
            max_packets,
        }
    }

    /// Bytes the largest batch takes.
    pub fn capacity(&self) -> usize {
        self.buffer.len()
    }

    /// Datagrams appended since the last [`LidarBatchWriter::clear`].
    pub fn packet_count(&self) -> usize {
        self.packet_count
    }

    /// True if another record of `len` bytes does not fit.
    pub fn is_full_for(&self, len: usize) -> bool {
        self.packet_count >= self.max_packets || self.used + record_len(len) > self.buffer.len()
    }

    /// The filled part.
    pub fn bytes(&self) -> &[u8] {
        &self.buffer[..self.used]
    }

    /// Starts an empty batch.
    pub fn clear(&mut self) {
        self.used = 0;
        self.packet_count = 0;
    }

    /// Appends one record; `false` (nothing written) if it does not fit.
    pub fn push(&mut self, packet: &BatchPacketFields<'_>) -> bool {
        let len = packet.payload.len().min(usize::from(u16::MAX));
        if self.is_full_for(len) {
            return false;
        }
        let record = &mut self.buffer[self.used..self.used + record_len(len)];
        record[field::T_HOST_NS].copy_from_slice(&packet.t_host_ns.to_le_bytes());
        record[field::KERNEL_REALTIME_NS].copy_from_slice(&packet.kernel_realtime_ns.to_le_bytes());
        record[field::SEQUENCE].copy_from_slice(&packet.sequence.to_le_bytes());
        record[field::KERNEL_DROPS].copy_from_slice(&packet.kernel_drops.to_le_bytes());
        record[field::SOURCE_IP].copy_from_slice(&packet.source.ip().octets());
        record[field::SOURCE_PORT].copy_from_slice(&packet.source.port().to_le_bytes());
        let truncated = packet.wire_len > len;
        let flags = if packet.malformed { FLAG_MALFORMED } else { 0 }
            | if truncated { FLAG_TRUNCATED } else { 0 };
        record[field::FLAGS].copy_from_slice(&flags.to_le_bytes());
        let wire_len = u32::try_from(packet.wire_len).unwrap_or(u32::MAX);
        record[field::WIRE_LEN].copy_from_slice(&wire_len.to_le_bytes());
        record[field::LEN].copy_from_slice(&(len as u16).to_le_bytes());
        record[46..field::PAYLOAD].fill(0);
        record[field::PAYLOAD..field::PAYLOAD + len].copy_from_slice(&packet.payload[..len]);
        record[field::PAYLOAD + len..].fill(0);
        self.used += record.len();
        self.packet_count += 1;
        true
    }
}

/// What the writer records about one datagram (borrowing its bytes).
#[derive(Debug, Clone, Copy)]
pub struct BatchPacketFields<'a> {
    /// Receive stamp on the host timeline, CLOCK_MONOTONIC ns.
    pub t_host_ns: u64,
    /// The kernel's receive stamp, CLOCK_REALTIME ns.
    pub kernel_realtime_ns: u64,
    /// Index among the datagrams the receive path accepted.
    pub sequence: u64,
    /// The kernel's cumulative socket drop count.
    pub kernel_drops: u64,
    /// The sender.
    pub source: SocketAddrV4,
    /// Length on the wire.
    pub wire_len: usize,
    /// Not a valid data packet.
    pub malformed: bool,
    /// The stored bytes.
    pub payload: &'a [u8],
}

impl BatchPacketRepr {
    /// The fields to write this datagram with [`LidarBatchWriter::push`].
    pub fn fields(&self) -> BatchPacketFields<'_> {
        BatchPacketFields {
            t_host_ns: self.t_host_ns,
            kernel_realtime_ns: self.kernel_realtime_ns,
            sequence: self.sequence,
            kernel_drops: self.kernel_drops,
            source: self.source,
            wire_len: self.wire_len,
            malformed: self.malformed,
            payload: &self.payload,
        }
    }
}

// Callers have checked the record's length (check_len / the iterator's `get`).
fn read_u64(b: &[u8], r: std::ops::Range<usize>) -> u64 {
    let mut a = [0; 8];
    a.copy_from_slice(&b[r]);
    u64::from_le_bytes(a)
}

fn read_u32(b: &[u8], r: std::ops::Range<usize>) -> u32 {
    let mut a = [0; 4];
    a.copy_from_slice(&b[r]);
    u32::from_le_bytes(a)
}

fn read_u16(b: &[u8], r: std::ops::Range<usize>) -> u16 {
    u16::from_le_bytes([b[r.start], b[r.start + 1]])
}

#[cfg(test)]
mod tests {
    use super::*;

    fn packet(sequence: u64, len: usize, malformed: bool) -> BatchPacketRepr {
        BatchPacketRepr {
            t_host_ns: 1_000_000 + sequence,
            kernel_realtime_ns: 1_700_000_000_000_000_000 + sequence,
            sequence,
            kernel_drops: sequence / 2,
            source: SocketAddrV4::new(Ipv4Addr::new(192, 168, 3, 43), 2368),
            wire_len: len + usize::from(sequence == 2) * 100,
            malformed,
            payload: (0..len).map(|i| (i as u64 * 7 + sequence) as u8).collect(),
        }
    }

    #[test]
    fn round_trips_records_of_any_length() {
        let packets = [
            packet(0, 1206, false),
            packet(1, 0, true),
            packet(2, 5, true),
            packet(3, 1472, false),
        ];
        let mut writer = LidarBatchWriter::new(4, 1472);
        for p in &packets {
            assert!(writer.push(&p.fields()));
        }
        assert_eq!(writer.packet_count(), 4);
        assert_eq!(writer.bytes().len() % 8, 0);
        let batch = LidarBatch::new_checked(writer.bytes(), 4).unwrap();
        let read: Vec<BatchPacketRepr> = batch.packets().map(|p| p.to_repr()).collect();
        assert_eq!(read, packets);
        let third = batch.packets().nth(2).unwrap();
        assert!(third.is_truncated() && third.is_malformed());
        assert!(!batch.packets().next().unwrap().is_truncated());
    }

    #[test]
    fn refuses_a_record_past_the_end_and_a_short_count() {
        let mut writer = LidarBatchWriter::new(2, 1206);
        assert!(writer.push(&packet(0, 1206, false).fields()));
        let bytes = writer.bytes();
        assert!(matches!(
            LidarBatch::new_checked(&bytes[..bytes.len() - 8], 1),
            Err(LidarBatchError::Truncated { index: 0, .. })
        ));
        assert!(matches!(
            LidarBatch::new_checked(bytes, 2),
            Err(LidarBatchError::Truncated { index: 1, .. })
        ));
        assert!(LidarBatch::new_checked(&[][..], 0).unwrap().is_empty());
    }

    #[test]
    fn a_full_writer_refuses_and_clear_starts_over() {
        let mut writer = LidarBatchWriter::new(2, 1206);
        assert!(writer.push(&packet(0, 1206, false).fields()));
        assert!(writer.push(&packet(1, 1206, false).fields()));
        assert!(!writer.push(&packet(2, 10, false).fields()));
        assert_eq!(writer.packet_count(), 2);
        writer.clear();
        assert_eq!(writer.bytes().len(), 0);
        assert!(writer.push(&packet(3, 10, false).fields()));
        let batch = LidarBatch::new_checked(writer.bytes(), 1).unwrap();
        assert_eq!(batch.packets().next().unwrap().sequence(), 3);
    }
}
