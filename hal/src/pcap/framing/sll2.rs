//! Linux cooked capture v2 (SLL2): the 20-byte header newer libpcap records for `-i any`.

use super::{read_u16, truncated, write_u16, Field, Layer, Result};

mod field {
    use super::Field;
    pub const PROTOCOL: Field = 0..2;
    pub const RESERVED: Field = 2..4;
    pub const IF_INDEX: Field = 4..8;
    pub const ARPHRD_TYPE: Field = 8..10;
    pub const PACKET_TYPE: usize = 10;
    pub const LL_ADDR_LEN: usize = 11;
    pub const LL_ADDR: Field = 12..20;
    pub const PAYLOAD: usize = 20;
}

/// A view of a Linux cooked capture v2 (SLL2) header, what newer libpcap records for
/// `-i any`: the protocol moved to the front and the interface index was added.
#[derive(Debug, Clone)]
pub struct Sll2Header<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> Sll2Header<T> {
    /// Length of the SLL2 header.
    pub const HEADER_LEN: usize = field::PAYLOAD;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        Sll2Header { buffer }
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
            return Err(truncated(Layer::LinuxSll2, Self::HEADER_LEN, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Protocol of what follows: an Ethertype for Ethernet-like interfaces.
    pub fn protocol(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::PROTOCOL)
    }

    /// The reserved field (zero when written by libpcap).
    pub fn reserved(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::RESERVED)
    }

    /// Index of the interface the packet was captured on.
    pub fn if_index(&self) -> u32 {
        let b = &self.buffer.as_ref()[field::IF_INDEX];
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }

    /// ARPHRD_ type of the capturing interface (1 = Ethernet).
    pub fn arphrd_type(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::ARPHRD_TYPE)
    }

    /// Packet type: 0 to us, 1 broadcast, 2 multicast, 3 to someone else, 4 sent by us.
    pub fn packet_type(&self) -> u8 {
        self.buffer.as_ref()[field::PACKET_TYPE]
    }

    /// The sender's link-layer address (up to 8 bytes are recorded).
    pub fn ll_addr(&self) -> &[u8] {
        let buf = self.buffer.as_ref();
        let len = usize::from(buf[field::LL_ADDR_LEN]).min(field::LL_ADDR.len());
        &buf[field::LL_ADDR][..len]
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> Sll2Header<&'a T> {
    /// Everything after the header.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Sll2Header<T> {
    /// Sets the protocol (Ethertype) and clears the reserved field.
    pub fn set_protocol(&mut self, value: u16) {
        let buf = self.buffer.as_mut();
        write_u16(buf, field::PROTOCOL, value);
        write_u16(buf, field::RESERVED, 0);
    }

    /// Sets the interface index.
    pub fn set_if_index(&mut self, value: u32) {
        self.buffer.as_mut()[field::IF_INDEX].copy_from_slice(&value.to_be_bytes());
    }

    /// Sets the ARPHRD_ type.
    pub fn set_arphrd_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::ARPHRD_TYPE, value);
    }

    /// Sets the packet type.
    pub fn set_packet_type(&mut self, value: u8) {
        self.buffer.as_mut()[field::PACKET_TYPE] = value;
    }

    /// Sets the link-layer address (at most 8 bytes are kept; the length field says how many).
    pub fn set_ll_addr(&mut self, addr: &[u8]) {
        let len = addr.len().min(field::LL_ADDR.len());
        let buf = self.buffer.as_mut();
        // `len` is at most 8, so it fits.
        buf[field::LL_ADDR_LEN] = len as u8;
        let field = &mut buf[field::LL_ADDR];
        field.fill(0);
        field[..len].copy_from_slice(&addr[..len]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::framing::{ethertype, MacAddr};

    #[test]
    fn short_header_is_an_error_not_a_panic() {
        assert!(Sll2Header::new_checked(&[0u8; 19][..]).is_err());
    }

    #[test]
    fn reads_back_what_was_set() {
        let mut sll2 = [0u8; 20];
        let mut view = Sll2Header::new_unchecked(&mut sll2[..]);
        view.set_protocol(ethertype::IPV4);
        view.set_if_index(3);
        view.set_arphrd_type(1);
        view.set_packet_type(1);
        view.set_ll_addr(&MacAddr::VELODYNE_DEFAULT.0);
        let view = Sll2Header::new_checked(&sll2[..]).unwrap();
        assert_eq!(view.protocol(), ethertype::IPV4);
        assert_eq!(view.if_index(), 3);
        assert_eq!(view.ll_addr().len(), 6);
    }
}
