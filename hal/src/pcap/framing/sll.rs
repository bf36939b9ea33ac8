//! Linux cooked capture v1 (SLL): the 16-byte header `tcpdump -i any` records in place of the
//! link-layer header.

use super::{read_u16, truncated, write_u16, Field, Layer, Result};

mod field {
    use super::Field;
    pub const PACKET_TYPE: Field = 0..2;
    pub const ARPHRD_TYPE: Field = 2..4;
    pub const LL_ADDR_LEN: Field = 4..6;
    pub const LL_ADDR: Field = 6..14;
    pub const PROTOCOL: Field = 14..16;
    pub const PAYLOAD: usize = 16;
}

/// A view of a Linux cooked capture (SLL, v1) header: what `tcpdump -i any` records instead
/// of the Ethernet header.
#[derive(Debug, Clone)]
pub struct SllHeader<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> SllHeader<T> {
    /// Length of the SLL header.
    pub const HEADER_LEN: usize = field::PAYLOAD;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        SllHeader { buffer }
    }

    /// Wraps a buffer and checks its length.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let header = Self::new_unchecked(buffer);
        header.check_len()?;
        Ok(header)
    }

    /// Ensures that no accessor method will panic if called.
    pub fn check_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::HEADER_LEN {
            return Err(truncated(Layer::LinuxSll, Self::HEADER_LEN, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Packet type: 0 to us, 1 broadcast, 2 multicast, 3 to someone else, 4 sent by us.
    pub fn packet_type(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::PACKET_TYPE)
    }

    /// ARPHRD_ type of the capturing interface (1 = Ethernet).
    pub fn arphrd_type(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::ARPHRD_TYPE)
    }

    /// The sender's link-layer address (up to 8 bytes are recorded).
    pub fn ll_addr(&self) -> &[u8] {
        let buf = self.buffer.as_ref();
        let len = usize::from(read_u16(buf, field::LL_ADDR_LEN)).min(field::LL_ADDR.len());
        &buf[field::LL_ADDR][..len]
    }

    /// Protocol of what follows: an Ethertype for Ethernet-like interfaces.
    pub fn protocol(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::PROTOCOL)
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> SllHeader<&'a T> {
    /// Everything after the header.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> SllHeader<T> {
    /// Sets the packet type.
    pub fn set_packet_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::PACKET_TYPE, value);
    }

    /// Sets the ARPHRD_ type.
    pub fn set_arphrd_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::ARPHRD_TYPE, value);
    }

    /// Sets the link-layer address (at most 8 bytes are kept; the length field says how many).
    pub fn set_ll_addr(&mut self, addr: &[u8]) {
        let len = addr.len().min(field::LL_ADDR.len());
        let buf = self.buffer.as_mut();
        // `len` is at most 8, so it fits.
        write_u16(buf, field::LL_ADDR_LEN, len as u16);
        let field = &mut buf[field::LL_ADDR];
        field.fill(0);
        field[..len].copy_from_slice(&addr[..len]);
    }

    /// Sets the protocol (Ethertype).
    pub fn set_protocol(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::PROTOCOL, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::framing::{ethertype, MacAddr};

    #[test]
    fn short_header_is_an_error_not_a_panic() {
        assert!(SllHeader::new_checked(&[0u8; 15][..]).is_err());
    }

    #[test]
    fn reads_back_what_was_set() {
        let mut sll = [0u8; 16];
        let mut view = SllHeader::new_unchecked(&mut sll[..]);
        view.set_packet_type(1);
        view.set_arphrd_type(1);
        view.set_ll_addr(&MacAddr::VELODYNE_DEFAULT.0);
        view.set_protocol(ethertype::IPV4);
        let view = SllHeader::new_checked(&sll[..]).unwrap();
        assert_eq!(view.packet_type(), 1);
        assert_eq!(view.ll_addr(), &MacAddr::VELODYNE_DEFAULT.0);
        assert_eq!(view.protocol(), ethertype::IPV4);
    }
}
