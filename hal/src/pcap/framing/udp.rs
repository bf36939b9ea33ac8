//! UDP: the transport header around a Velodyne packet, and its checksum over the IPv4
//! pseudo-header.

use std::net::Ipv4Addr;

use super::checksum::{fold_checksum, ones_complement_sum};
use super::{read_u16, truncated, write_u16, Field, FrameError, Layer, Result, IP_PROTOCOL_UDP};

mod field {
    use super::Field;
    pub const SRC_PORT: Field = 0..2;
    pub const DST_PORT: Field = 2..4;
    pub const LENGTH: Field = 4..6;
    pub const CHECKSUM: Field = 6..8;
    pub const PAYLOAD: usize = 8;
}

/// A read/write view of a UDP datagram.
#[derive(Debug, Clone)]
pub struct UdpPacket<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> UdpPacket<T> {
    /// Length of the UDP header.
    pub const HEADER_LEN: usize = field::PAYLOAD;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        UdpPacket { buffer }
    }

    /// Wraps a buffer and checks its lengths.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let packet = Self::new_unchecked(buffer);
        packet.check_len()?;
        Ok(packet)
    }

    /// Ensures that no accessor method will panic if called: the buffer holds the header and
    /// the whole length the header claims.
    pub fn check_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::HEADER_LEN {
            return Err(truncated(Layer::Udp, Self::HEADER_LEN, have));
        }
        let len = usize::from(self.len());
        if len < Self::HEADER_LEN {
            return Err(FrameError::Malformed {
                layer: Layer::Udp,
                what: "length field below the 8-byte header",
            });
        }
        if have < len {
            return Err(truncated(Layer::Udp, len, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Source port (a Velodyne sends data from 2368, position from 8308).
    pub fn src_port(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::SRC_PORT)
    }

    /// Destination port (2368 data, 8308 position).
    pub fn dst_port(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::DST_PORT)
    }

    /// Length of header + payload in bytes.
    pub fn len(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::LENGTH)
    }

    /// Whether the datagram carries no payload.
    pub fn is_empty(&self) -> bool {
        usize::from(self.len()) <= Self::HEADER_LEN
    }

    /// Checksum as stored (0 = not computed, which a Velodyne does).
    pub fn checksum(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::CHECKSUM)
    }

    /// Whether the checksum is right for these IPv4 endpoints; a zero checksum ("none") is
    /// accepted, as RFC 768 allows over IPv4.
    pub fn verify_checksum(&self, src: Ipv4Addr, dst: Ipv4Addr) -> bool {
        if self.checksum() == 0 {
            return true;
        }
        let datagram = &self.buffer.as_ref()[..usize::from(self.len())];
        fold_checksum(udp_sum(src, dst, datagram)) == 0
    }
}

/// The UDP pseudo-header sum (RFC 768) plus the datagram itself.
fn udp_sum(src: Ipv4Addr, dst: Ipv4Addr, datagram: &[u8]) -> u32 {
    let mut acc = ones_complement_sum(0, &src.octets());
    acc = ones_complement_sum(acc, &dst.octets());
    acc += u32::from(IP_PROTOCOL_UDP);
    // Callers bound the datagram by a 16-bit length field.
    acc += datagram.len() as u32;
    ones_complement_sum(acc, datagram)
}

impl<'a, T: AsRef<[u8]> + ?Sized> UdpPacket<&'a T> {
    /// The payload (the Velodyne packet), up to the UDP length.
    pub fn payload(&self) -> &'a [u8] {
        let buf = self.buffer.as_ref();
        &buf[field::PAYLOAD..usize::from(self.len())]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> UdpPacket<T> {
    /// Sets the source port.
    pub fn set_src_port(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::SRC_PORT, value);
    }

    /// Sets the destination port.
    pub fn set_dst_port(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::DST_PORT, value);
    }

    /// Sets the length (header + payload).
    pub fn set_len(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::LENGTH, value);
    }

    /// Sets the stored checksum.
    pub fn set_checksum(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::CHECKSUM, value);
    }

    /// Computes and stores the checksum over the pseudo-header and the datagram (length field
    /// already set, payload already in place).
    pub fn fill_checksum(&mut self, src: Ipv4Addr, dst: Ipv4Addr) {
        self.set_checksum(0);
        let len = usize::from(self.len());
        let sum = fold_checksum(udp_sum(src, dst, &self.buffer.as_ref()[..len]));
        // A computed zero is sent as all ones: zero means "no checksum".
        self.set_checksum(if sum == 0 { 0xffff } else { sum });
    }

    /// The payload, mutable.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        let len = usize::from(self.len());
        &mut self.buffer.as_mut()[field::PAYLOAD..len]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn short_and_inconsistent_headers_are_errors_not_panics() {
        assert!(UdpPacket::new_checked(&[0u8; 7][..]).is_err());
        // UDP length field below 8.
        let udp = [0x09, 0x40, 0x09, 0x40, 0x00, 0x04, 0x00, 0x00];
        assert!(matches!(
            UdpPacket::new_checked(&udp[..]),
            Err(FrameError::Malformed { .. })
        ));
    }
}
