//! IEEE 802.1Q / 802.1ad VLAN tags: the 4 bytes each that a tagged Ethernet frame carries
//! between its addresses and the Ethertype of its payload.

use super::{read_u16, truncated, write_u16, Field, Layer, Result};

mod field {
    use super::Field;
    pub const TCI: Field = 0..2;
    pub const ETHERTYPE: Field = 2..4;
    pub const PAYLOAD: usize = 4;
}

/// A view of one 802.1Q / 802.1ad VLAN tag: the 4 bytes that follow an Ethertype of
/// [`ethertype::VLAN`](super::ethertype::VLAN) (or a QinQ value), ending in the Ethertype of
/// what comes next.
#[derive(Debug, Clone)]
pub struct VlanTag<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> VlanTag<T> {
    /// Length of one tag after the Ethertype that announced it.
    pub const HEADER_LEN: usize = field::PAYLOAD;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        VlanTag { buffer }
    }

    /// Wraps a buffer and checks its length.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let tag = Self::new_unchecked(buffer);
        tag.check_len()?;
        Ok(tag)
    }

    /// Ensures that no accessor method will panic if called.
    pub fn check_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::HEADER_LEN {
            return Err(truncated(Layer::Vlan, Self::HEADER_LEN, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Priority code point (3 bits).
    pub fn priority(&self) -> u8 {
        // The shift leaves 3 bits.
        (read_u16(self.buffer.as_ref(), field::TCI) >> 13) as u8
    }

    /// VLAN identifier (12 bits).
    pub fn vlan_id(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::TCI) & 0x0fff
    }

    /// The Ethertype of what follows the tag.
    pub fn ethertype(&self) -> u16 {
        read_u16(self.buffer.as_ref(), field::ETHERTYPE)
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> VlanTag<&'a T> {
    /// Everything after the tag.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> VlanTag<T> {
    /// Sets priority (3 bits, higher bits ignored) and VLAN id (12 bits, higher bits ignored).
    pub fn set_tci(&mut self, priority: u8, vlan_id: u16) {
        let tci = (u16::from(priority & 0x7) << 13) | (vlan_id & 0x0fff);
        write_u16(self.buffer.as_mut(), field::TCI, tci);
    }

    /// Sets the Ethertype of what follows the tag.
    pub fn set_ethertype(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), field::ETHERTYPE, value);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::framing::ethertype;

    #[test]
    fn short_header_is_an_error_not_a_panic() {
        assert!(VlanTag::new_checked(&[0u8; 3][..]).is_err());
    }

    #[test]
    fn reads_back_what_was_set() {
        let mut tag = [0u8; 4];
        let mut view = VlanTag::new_unchecked(&mut tag[..]);
        view.set_tci(5, 0x123);
        view.set_ethertype(ethertype::IPV4);
        let view = VlanTag::new_checked(&tag[..]).unwrap();
        assert_eq!((view.priority(), view.vlan_id()), (5, 0x123));
        assert_eq!(view.ethertype(), ethertype::IPV4);
    }
}
