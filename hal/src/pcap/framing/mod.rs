//! The link, network and transport headers around a captured Velodyne datagram.
//!
//! A pcap record holds a whole frame as it was on the wire (or as the Linux "cooked" capture
//! rewrote it): an Ethernet II header (possibly with 802.1Q VLAN tags) or a Linux cooked SLL /
//! SLL2 header, then IPv4, then UDP, then the sensor's payload. Each header here is a
//! smoltcp-style view: a private `mod field` names the byte ranges, `new_unchecked` wraps a
//! buffer without copying, `check_len` ensures that no accessor will panic, `new_checked` does
//! both, and setters exist when the buffer is mutable. [`UdpFrameRepr`] is the owned meaning of
//! the 42 header bytes (Ethernet 14 + IPv4 20 + UDP 8) that the pcap writer synthesizes around
//! each payload.
//!
//! All multi-byte header fields are big-endian (network byte order).
//!
//! One file per header, as in smoltcp's `wire` module:
//!
//! - `ethernet.rs`: [`EthernetFrame`], the Ethernet II header.
//! - `vlan.rs`: [`VlanTag`], one 802.1Q / 802.1ad tag.
//! - `sll.rs`: [`SllHeader`], the Linux cooked capture (v1) header.
//! - `sll2.rs`: [`Sll2Header`], the Linux cooked capture v2 header.
//! - `ipv4.rs`: [`Ipv4Packet`], with its header checksum.
//! - `udp.rs`: [`UdpPacket`], with the pseudo-header checksum.
//! - `frame_repr.rs`: [`UdpFrameRepr`], the whole Ethernet / IPv4 / UDP header as one owned
//!   value, parsed and emitted.
//! - `checksum.rs`: the Internet checksum (RFC 1071) that IPv4 and UDP share.
//!
//! This file holds what they all use: [`Layer`] and [`FrameError`], the [`ethertype`] values,
//! [`IP_PROTOCOL_UDP`], [`MacAddr`], and the big-endian field accessors.

use std::fmt;

mod checksum;
mod ethernet;
mod frame_repr;
mod ipv4;
mod sll;
mod sll2;
mod udp;
mod vlan;

pub use ethernet::EthernetFrame;
pub use frame_repr::UdpFrameRepr;
pub use ipv4::Ipv4Packet;
pub use sll::SllHeader;
pub use sll2::Sll2Header;
pub use udp::UdpPacket;
pub use vlan::VlanTag;

/// A byte range inside a header.
type Field = std::ops::Range<usize>;

/// Which header a [`FrameError`] is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Layer {
    /// Ethernet II.
    Ethernet,
    /// An IEEE 802.1Q (or 802.1ad) VLAN tag.
    Vlan,
    /// Linux cooked capture, version 1 (`LINKTYPE_LINUX_SLL`, 113).
    LinuxSll,
    /// Linux cooked capture, version 2 (`LINKTYPE_LINUX_SLL2`, 276).
    LinuxSll2,
    /// IPv4.
    Ipv4,
    /// UDP.
    Udp,
}

impl fmt::Display for Layer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(match self {
            Layer::Ethernet => "Ethernet",
            Layer::Vlan => "802.1Q VLAN",
            Layer::LinuxSll => "Linux cooked (SLL)",
            Layer::LinuxSll2 => "Linux cooked (SLL2)",
            Layer::Ipv4 => "IPv4",
            Layer::Udp => "UDP",
        })
    }
}

/// Why a header view could not be taken over a buffer, or a header could not be emitted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum FrameError {
    /// The buffer ends before the header (or the length the header claims) does.
    #[error("{layer} header truncated: {need} bytes needed, {have} present")]
    Truncated {
        /// The header concerned.
        layer: Layer,
        /// Bytes the header (or its own length field) requires.
        need: usize,
        /// Bytes actually present.
        have: usize,
    },
    /// A length or version field contradicts itself.
    #[error("{layer} header malformed: {what}")]
    Malformed {
        /// The header concerned.
        layer: Layer,
        /// What is wrong, in protocol terms.
        what: &'static str,
    },
}

/// Result of taking a header view.
pub type Result<T> = std::result::Result<T, FrameError>;

/// Ethertype values truthcart cares about (the Ethernet / SLL protocol field).
pub mod ethertype {
    /// IPv4.
    pub const IPV4: u16 = 0x0800;
    /// ARP: common on a Velodyne link, never carries sensor data.
    pub const ARP: u16 = 0x0806;
    /// IEEE 802.1Q VLAN tag.
    pub const VLAN: u16 = 0x8100;
    /// IEEE 802.1ad service tag ("QinQ" outer tag).
    pub const QINQ: u16 = 0x88A8;
    /// The pre-standard QinQ outer tag some switches still send.
    pub const QINQ_LEGACY: u16 = 0x9100;
    /// IPv6.
    pub const IPV6: u16 = 0x86DD;

    /// Whether `ethertype` announces a VLAN tag that must be stepped over.
    pub fn is_vlan_tag(ethertype: u16) -> bool {
        matches!(ethertype, VLAN | QINQ | QINQ_LEGACY)
    }
}

/// The IP protocol number of UDP.
pub const IP_PROTOCOL_UDP: u8 = 17;

/// A 48-bit Ethernet MAC address.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub struct MacAddr(pub [u8; 6]);

impl MacAddr {
    /// The broadcast address `ff:ff:ff:ff:ff:ff` (where a Velodyne sends by default).
    pub const BROADCAST: MacAddr = MacAddr([0xff; 6]);
    /// Velodyne Acoustics' organisationally unique identifier, the first three bytes of every
    /// Velodyne sensor's MAC (the real HDL-32E capture has `60:76:88:00:00:00`).
    pub const VELODYNE_OUI: [u8; 3] = [0x60, 0x76, 0x88];
    /// A Velodyne-looking source MAC: the Velodyne OUI followed by zeros, as in the real
    /// HDL-32E capture.
    pub const VELODYNE_DEFAULT: MacAddr = MacAddr([0x60, 0x76, 0x88, 0x00, 0x00, 0x00]);

    /// Reads a MAC from the first six bytes of `bytes` (callers pass a checked field).
    fn from_field(bytes: &[u8]) -> MacAddr {
        let mut mac = [0u8; 6];
        mac.copy_from_slice(&bytes[..6]);
        MacAddr(mac)
    }
}

impl fmt::Display for MacAddr {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let [a, b, c, d, e, g] = self.0;
        write!(f, "{a:02x}:{b:02x}:{c:02x}:{d:02x}:{e:02x}:{g:02x}")
    }
}

fn read_u16(buf: &[u8], field: Field) -> u16 {
    let b = &buf[field];
    u16::from_be_bytes([b[0], b[1]])
}

fn write_u16(buf: &mut [u8], field: Field, value: u16) {
    buf[field].copy_from_slice(&value.to_be_bytes());
}

fn truncated(layer: Layer, need: usize, have: usize) -> FrameError {
    FrameError::Truncated { layer, need, have }
}

/// The first 42 bytes of the first record of the real HDL-32E capture: the Ethernet, IPv4 and
/// UDP headers the views' tests read.
#[cfg(test)]
const REAL_HEADER: [u8; 42] = [
    0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x60, 0x76, 0x88, 0x00, 0x00, 0x00, 0x08, 0x00, 0x45, 0x00,
    0x04, 0xd2, 0x00, 0x00, 0x40, 0x00, 0xff, 0x11, 0xb4, 0xaa, 0xc0, 0xa8, 0x01, 0xc8, 0xff, 0xff,
    0xff, 0xff, 0x09, 0x40, 0x09, 0x40, 0x04, 0xbe, 0x00, 0x00,
];
