//! IPv4: the network header, its length checks and its header checksum.

use std::net::Ipv4Addr;

use super::checksum::{fold_checksum, ones_complement_sum};
use super::{read_u16, truncated, write_u16, Field, FrameError, Layer, Result};

mod field {
    use super::Field;
    pub const VER_IHL: usize = 0;
    pub const DSCP_ECN: usize = 1;
    pub const LENGTH: Field = 2..4;
    pub const IDENT: Field = 4..6;
    pub const FLG_OFF: Field = 6..8;
    pub const TTL: usize = 8;
    pub const PROTOCOL: usize = 9;
    pub const CHECKSUM: Field = 10..12;
    pub const SRC_ADDR: Field = 12..16;
    pub const DST_ADDR: Field = 16..20;
}

/// A read/write view of an IPv4 packet.
///
/// `check_len` verifies the header length and total length against the buffer, so
/// [`payload`](Ipv4Packet::payload) is exactly the datagram (Ethernet padding excluded). It
/// does not check the version or the checksum: callers decide what those mean to them.
#[derive(Debug, Clone)]
pub struct Ipv4Packet<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Ipv4Packet<T> {
    /// Length of an IPv4 header without options.
    pub const MIN_HEADER_LEN: usize = 20;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Ipv4Packet { buffer }
    }

    /// Wraps a buffer and checks its lengths.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Ensures that no accessor method will panic if called.
    ///
    /// [`FrameError::Truncated`] means the buffer is shorter than the header or than the total
    /// length the header claims (a cut capture, or a lying length);
    /// [`FrameError::Malformed`] means the length fields contradict each other.
    pub fn check_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::MIN_HEADER_LEN {
            return Err(truncated(Layer::Ipv4, Self::MIN_HEADER_LEN, have));
        }
        let header_len = self.header_len();
        if header_len < Self::MIN_HEADER_LEN {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "header length (IHL) below 20 bytes",
            });
        }
        let total_len = usize::from(self.total_len());
        if total_len < header_len {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "total length shorter than the header",
            });
        }
        if have < header_len {
            return Err(truncated(Layer::Ipv4, header_len, have));
        }
        if have < total_len {
            return Err(truncated(Layer::Ipv4, total_len, have));
        }
        Ok(())
    }

    /// Ensures that the header accessors will not panic, without requiring the buffer to hold
    /// the total length the header claims (see
    /// [`available_payload`](Ipv4Packet::available_payload)). `payload` still needs
    /// [`check_len`](Ipv4Packet::check_len).
    pub fn check_header_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::MIN_HEADER_LEN {
            return Err(truncated(Layer::Ipv4, Self::MIN_HEADER_LEN, have));
        }
        let header_len = self.header_len();
        if header_len < Self::MIN_HEADER_LEN {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "header length (IHL) below 20 bytes",
            });
        }
        if have < header_len {
            return Err(truncated(Layer::Ipv4, header_len, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// IP version (4 for IPv4).
    pub fn version(&self) -> u8 {
        self.buffer.as_ref()[field::VER_IHL] >> 4
    }

    /// Header length in bytes (IHL x 4), options included.
    pub fn header_len(&self) -> usize {
        usize::from(self.buffer.as_ref()[field::VER_IHL] & 0x0f) * 4
    }

    /// DSCP and ECN byte (formerly "type of service").
    pub fn dscp_ecn(&self) -> u8 {
        self.buffer.as_ref()[field::DSCP_ECN]
    }

    /// Total length of the packet (header + payload) in bytes.
    pub fn total_len(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::LENGTH)
    }

    /// Identification (used to reassemble fragments; a Velodyne sends 0).
    pub fn ident(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::IDENT)
    }

    /// The "don't fragment" flag (a Velodyne sets it).
    pub fn dont_frag(&self) -> bool {
        read_u16(self.buffer.as_ref(), field::FLG_OFF) & 0x4000 != 0
    }

    /// The "more fragments" flag.
    pub fn more_frags(&self) -> bool {
        read_u16(self.buffer.as_ref(), field::FLG_OFF) & 0x2000 != 0
    }

    /// Fragment offset in bytes.
    pub fn frag_offset(&self) -> u16 {
        (read_u16(self.buffer.as_ref(), field::FLG_OFF) & 0x1fff) << 3
    }

    /// Whether this packet is a piece of a fragmented datagram (first piece included).
    pub fn is_fragment(&self) -> bool {
        self.more_frags() || self.frag_offset() != 0
    }

    /// Time to live.
    pub fn ttl(&self) -> u8 {
        self.buffer.as_ref()[field::TTL]
    }

    /// Protocol number of the payload ([`IP_PROTOCOL_UDP`](super::IP_PROTOCOL_UDP) for Velodyne
    /// data).
    pub fn protocol(&self) -> u8 {
        self.buffer.as_ref()[field::PROTOCOL]
    }

    /// Header checksum as stored.
    pub fn checksum(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::CHECKSUM)
    }

    /// Source address.
    pub fn src_addr(&self) -> Ipv4Addr {
        let b = &self.buffer.as_ref()[field::SRC_ADDR];
        Ipv4Addr::new(b[0], b[1], b[2], b[3])
    }

    /// Destination address.
    pub fn dst_addr(&self) -> Ipv4Addr {
        let b = &self.buffer.as_ref()[field::DST_ADDR];
        Ipv4Addr::new(b[0], b[1], b[2], b[3])
    }

    /// Whether the header checksum is right.
    pub fn verify_checksum(&self) -> bool {
        let header = &self.buffer.as_ref()[..self.header_len()];
        fold_checksum(ones_complement_sum(0, header)) == 0
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> Ipv4Packet<&'a T> {
    /// The datagram after the header, up to the total length (link-layer padding excluded).
    pub fn payload(&self) -> &'a [u8] {
        let buf = self.buffer.as_ref();
        &buf[self.header_len()..usize::from(self.total_len())]
    }

    /// The bytes after the header that the buffer holds, up to the total length: the payload
    /// of a packet whose total length claims more than was sent. Never panics.
    ///
    /// HDL-32E firmware sends its position packets with the data packets' IPv4 header (total
    /// length 1234 for a 540-byte packet); the UDP length inside is right.
    pub fn available_payload(&self) -> &'a [u8] {
        let buf = self.buffer.as_ref();
        let start = self.header_len().min(buf.len());
        let end = usize::from(self.total_len()).clamp(start, buf.len());
        &buf[start..end]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Ipv4Packet<T> {
    /// Sets version 4 and a header length in bytes (a multiple of 4, 20..=60).
    pub fn set_version_and_header_len(&mut self, header_len: usize) {
        // A valid IHL fits in 4 bits; larger values are masked, as on the wire.
        let ihl = ((header_len / 4) & 0x0f) as u8;
        self.buffer.as_mut()[field::VER_IHL] = 0x40 | ihl;
    }

    /// Sets the DSCP/ECN byte.
    pub fn set_dscp_ecn(&mut self, value: u8) {
        self.buffer.as_mut()[field::DSCP_ECN] = value;
    }

    /// Sets the total length.
    pub fn set_total_len(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::LENGTH, value);
    }

    /// Sets the identification.
    pub fn set_ident(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::IDENT, value);
    }

    /// Sets the flags and fragment offset: `dont_frag`, `more_frags`, offset in bytes (a
    /// multiple of 8).
    pub fn set_flags_and_frag_offset(&mut self, dont_frag: bool, more_frags: bool, offset: u16) {
        let mut raw = (offset >> 3) & 0x1fff;
        if dont_frag {
            raw |= 0x4000;
        }
        if more_frags {
            raw |= 0x2000;
        }
        write_u16(self.buffer.as_mut(), field::FLG_OFF, raw);
    }

    /// Sets the time to live.
    pub fn set_ttl(&mut self, value: u8) {
        self.buffer.as_mut()[field::TTL] = value;
    }

    /// Sets the protocol number.
    pub fn set_protocol(&mut self, value: u8) {
        self.buffer.as_mut()[field::PROTOCOL] = value;
    }

    /// Sets the stored checksum (see [`fill_checksum`](Ipv4Packet::fill_checksum)).
    pub fn set_checksum(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::CHECKSUM, value);
    }

    /// Sets the source address.
    pub fn set_src_addr(&mut self, addr: Ipv4Addr) {
        self.buffer.as_mut()[field::SRC_ADDR].copy_from_slice(&addr.octets());
    }

    /// Sets the destination address.
    pub fn set_dst_addr(&mut self, addr: Ipv4Addr) {
        self.buffer.as_mut()[field::DST_ADDR].copy_from_slice(&addr.octets());
    }

    /// Computes and stores the header checksum (RFC 791): Wireshark flags a wrong one, and a
    /// replay onto a real network would be dropped by the receiving kernel.
    pub fn fill_checksum(&mut self) {
        self.set_checksum(0);
        let header_len = self.header_len();
        let sum = fold_checksum(ones_complement_sum(0, &self.buffer.as_ref()[..header_len]));
        self.set_checksum(sum);
    }

    /// The datagram after the header, mutable.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        let header_len = self.header_len();
        let total_len = usize::from(self.total_len());
        &mut self.buffer.as_mut()[header_len..total_len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::framing::REAL_HEADER;

    #[test]
    fn short_and_inconsistent_headers_are_errors_not_panics() {
        let mut ip = REAL_HEADER[14..34].to_vec();
        // IHL 4 (16 bytes) is below the minimum.
        ip[0] = 0x44;
        assert!(matches!(
            Ipv4Packet::new_checked(&ip[..]),
            Err(FrameError::Malformed { .. })
        ));
        // Total length (1234) beyond the 20 bytes present: a cut capture.
        ip[0] = 0x45;
        assert!(matches!(
            Ipv4Packet::new_checked(&ip[..]),
            Err(FrameError::Truncated {
                layer: Layer::Ipv4,
                need: 1234,
                have: 20
            })
        ));
        // Total length below the header length.
        ip[2] = 0;
        ip[3] = 10;
        assert!(matches!(
            Ipv4Packet::new_checked(&ip[..]),
            Err(FrameError::Malformed { .. })
        ));
    }
}
