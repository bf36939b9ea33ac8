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

use std::fmt;
use std::net::{Ipv4Addr, SocketAddrV4};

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

/// The ones' complement sum of 16-bit big-endian words (RFC 1071), not yet inverted.
fn ones_complement_sum(mut acc: u32, data: &[u8]) -> u32 {
    let mut chunks = data.chunks_exact(2);
    for pair in &mut chunks {
        acc += u32::from(u16::from_be_bytes([pair[0], pair[1]]));
    }
    if let [last] = chunks.remainder() {
        acc += u32::from(*last) << 8;
    }
    acc
}

fn fold_checksum(mut acc: u32) -> u16 {
    while acc > 0xffff {
        acc = (acc & 0xffff) + (acc >> 16);
    }
    // Truncation is the point: the fold above leaves 16 significant bits.
    !(acc as u16)
}

// ---------------------------------------------------------------------------------------------
// Ethernet II
// ---------------------------------------------------------------------------------------------

mod ethernet_field {
    use super::Field;
    pub const DESTINATION: Field = 0..6;
    pub const SOURCE: Field = 6..12;
    pub const ETHERTYPE: Field = 12..14;
    pub const PAYLOAD: usize = 14;
}

/// A read/write view of an Ethernet II frame.
#[derive(Debug, Clone)]
pub struct EthernetFrame<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> EthernetFrame<T> {
    /// Length of the Ethernet II header (no FCS: captures rarely keep it, and the IPv4 length
    /// bounds the payload anyway).
    pub const HEADER_LEN: usize = ethernet_field::PAYLOAD;

    /// Wraps a buffer without checking it.
    pub const fn new_unchecked(buffer: T) -> Self {
        EthernetFrame { buffer }
    }

    /// Wraps a buffer and checks its length.
    pub fn new_checked(buffer: T) -> Result<Self> {
        let frame = Self::new_unchecked(buffer);
        frame.check_len()?;
        Ok(frame)
    }

    /// Ensures that no accessor method will panic if called.
    pub fn check_len(&self) -> Result<()> {
        let have = self.buffer.as_ref().len();
        if have < Self::HEADER_LEN {
            return Err(truncated(Layer::Ethernet, Self::HEADER_LEN, have));
        }
        Ok(())
    }

    /// Gives back the wrapped buffer.
    pub fn into_inner(self) -> T {
        self.buffer
    }

    /// Destination MAC address.
    pub fn dst_addr(&self) -> MacAddr {
        MacAddr::from_field(&self.buffer.as_ref()[ethernet_field::DESTINATION])
    }

    /// Source MAC address (a Velodyne's starts with [`MacAddr::VELODYNE_OUI`]).
    pub fn src_addr(&self) -> MacAddr {
        MacAddr::from_field(&self.buffer.as_ref()[ethernet_field::SOURCE])
    }

    /// The Ethertype of what follows the header ([`ethertype`]).
    pub fn ethertype(&self) -> u16 {
        read_u16(self.buffer.as_ref(), ethernet_field::ETHERTYPE)
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> EthernetFrame<&'a T> {
    /// Everything after the 14-byte header, borrowed from the underlying buffer.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[ethernet_field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> EthernetFrame<T> {
    /// Sets the destination MAC address.
    pub fn set_dst_addr(&mut self, addr: MacAddr) {
        self.buffer.as_mut()[ethernet_field::DESTINATION].copy_from_slice(&addr.0);
    }

    /// Sets the source MAC address.
    pub fn set_src_addr(&mut self, addr: MacAddr) {
        self.buffer.as_mut()[ethernet_field::SOURCE].copy_from_slice(&addr.0);
    }

    /// Sets the Ethertype.
    pub fn set_ethertype(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), ethernet_field::ETHERTYPE, value);
    }

    /// Everything after the header, mutable.
    pub fn payload_mut(&mut self) -> &mut [u8] {
        &mut self.buffer.as_mut()[ethernet_field::PAYLOAD..]
    }
}

// ---------------------------------------------------------------------------------------------
// 802.1Q VLAN tag
// ---------------------------------------------------------------------------------------------

mod vlan_field {
    use super::Field;
    pub const TCI: Field = 0..2;
    pub const ETHERTYPE: Field = 2..4;
    pub const PAYLOAD: usize = 4;
}

/// A view of one 802.1Q / 802.1ad VLAN tag: the 4 bytes that follow an Ethertype of
/// [`ethertype::VLAN`] (or a QinQ value), ending in the Ethertype of what comes next.
#[derive(Debug, Clone)]
pub struct VlanTag<T: AsRef<[u8]>> {
    buffer: T,
}

impl<T: AsRef<[u8]>> VlanTag<T> {
    /// Length of one tag after the Ethertype that announced it.
    pub const HEADER_LEN: usize = vlan_field::PAYLOAD;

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
        (read_u16(self.buffer.as_ref(), vlan_field::TCI) >> 13) as u8
    }

    /// VLAN identifier (12 bits).
    pub fn vlan_id(&self) -> u16 {
        read_u16(self.buffer.as_ref(), vlan_field::TCI) & 0x0fff
    }

    /// The Ethertype of what follows the tag.
    pub fn ethertype(&self) -> u16 {
        read_u16(self.buffer.as_ref(), vlan_field::ETHERTYPE)
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> VlanTag<&'a T> {
    /// Everything after the tag.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[vlan_field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> VlanTag<T> {
    /// Sets priority (3 bits, higher bits ignored) and VLAN id (12 bits, higher bits ignored).
    pub fn set_tci(&mut self, priority: u8, vlan_id: u16) {
        let tci = (u16::from(priority & 0x7) << 13) | (vlan_id & 0x0fff);
        write_u16(self.buffer.as_mut(), vlan_field::TCI, tci);
    }

    /// Sets the Ethertype of what follows the tag.
    pub fn set_ethertype(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), vlan_field::ETHERTYPE, value);
    }
}

// ---------------------------------------------------------------------------------------------
// Linux cooked capture v1 (SLL)
// ---------------------------------------------------------------------------------------------

mod sll_field {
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
    pub const HEADER_LEN: usize = sll_field::PAYLOAD;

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
        read_u16(self.buffer.as_ref(), sll_field::PACKET_TYPE)
    }

    /// ARPHRD_ type of the capturing interface (1 = Ethernet).
    pub fn arphrd_type(&self) -> u16 {
        read_u16(self.buffer.as_ref(), sll_field::ARPHRD_TYPE)
    }

    /// The sender's link-layer address (up to 8 bytes are recorded).
    pub fn ll_addr(&self) -> &[u8] {
        let buf = self.buffer.as_ref();
        let len = usize::from(read_u16(buf, sll_field::LL_ADDR_LEN)).min(sll_field::LL_ADDR.len());
        &buf[sll_field::LL_ADDR][..len]
    }

    /// Protocol of what follows: an Ethertype for Ethernet-like interfaces.
    pub fn protocol(&self) -> u16 {
        read_u16(self.buffer.as_ref(), sll_field::PROTOCOL)
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> SllHeader<&'a T> {
    /// Everything after the header.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[sll_field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> SllHeader<T> {
    /// Sets the packet type.
    pub fn set_packet_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), sll_field::PACKET_TYPE, value);
    }

    /// Sets the ARPHRD_ type.
    pub fn set_arphrd_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), sll_field::ARPHRD_TYPE, value);
    }

    /// Sets the link-layer address (at most 8 bytes are kept; the length field says how many).
    pub fn set_ll_addr(&mut self, addr: &[u8]) {
        let len = addr.len().min(sll_field::LL_ADDR.len());
        let buf = self.buffer.as_mut();
        // `len` is at most 8, so it fits.
        write_u16(buf, sll_field::LL_ADDR_LEN, len as u16);
        let field = &mut buf[sll_field::LL_ADDR];
        field.fill(0);
        field[..len].copy_from_slice(&addr[..len]);
    }

    /// Sets the protocol (Ethertype).
    pub fn set_protocol(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), sll_field::PROTOCOL, value);
    }
}

// ---------------------------------------------------------------------------------------------
// Linux cooked capture v2 (SLL2)
// ---------------------------------------------------------------------------------------------

mod sll2_field {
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
    pub const HEADER_LEN: usize = sll2_field::PAYLOAD;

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
        read_u16(self.buffer.as_ref(), sll2_field::PROTOCOL)
    }

    /// The reserved field (zero when written by libpcap).
    pub fn reserved(&self) -> u16 {
        read_u16(self.buffer.as_ref(), sll2_field::RESERVED)
    }

    /// Index of the interface the packet was captured on.
    pub fn if_index(&self) -> u32 {
        let b = &self.buffer.as_ref()[sll2_field::IF_INDEX];
        u32::from_be_bytes([b[0], b[1], b[2], b[3]])
    }

    /// ARPHRD_ type of the capturing interface (1 = Ethernet).
    pub fn arphrd_type(&self) -> u16 {
        read_u16(self.buffer.as_ref(), sll2_field::ARPHRD_TYPE)
    }

    /// Packet type: 0 to us, 1 broadcast, 2 multicast, 3 to someone else, 4 sent by us.
    pub fn packet_type(&self) -> u8 {
        self.buffer.as_ref()[sll2_field::PACKET_TYPE]
    }

    /// The sender's link-layer address (up to 8 bytes are recorded).
    pub fn ll_addr(&self) -> &[u8] {
        let buf = self.buffer.as_ref();
        let len = usize::from(buf[sll2_field::LL_ADDR_LEN]).min(sll2_field::LL_ADDR.len());
        &buf[sll2_field::LL_ADDR][..len]
    }
}

impl<'a, T: AsRef<[u8]> + ?Sized> Sll2Header<&'a T> {
    /// Everything after the header.
    pub fn payload(&self) -> &'a [u8] {
        &self.buffer.as_ref()[sll2_field::PAYLOAD..]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> Sll2Header<T> {
    /// Sets the protocol (Ethertype) and clears the reserved field.
    pub fn set_protocol(&mut self, value: u16) {
        let buf = self.buffer.as_mut();
        write_u16(buf, sll2_field::PROTOCOL, value);
        write_u16(buf, sll2_field::RESERVED, 0);
    }

    /// Sets the interface index.
    pub fn set_if_index(&mut self, value: u32) {
        self.buffer.as_mut()[sll2_field::IF_INDEX].copy_from_slice(&value.to_be_bytes());
    }

    /// Sets the ARPHRD_ type.
    pub fn set_arphrd_type(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), sll2_field::ARPHRD_TYPE, value);
    }

    /// Sets the packet type.
    pub fn set_packet_type(&mut self, value: u8) {
        self.buffer.as_mut()[sll2_field::PACKET_TYPE] = value;
    }

    /// Sets the link-layer address (at most 8 bytes are kept; the length field says how many).
    pub fn set_ll_addr(&mut self, addr: &[u8]) {
        let len = addr.len().min(sll2_field::LL_ADDR.len());
        let buf = self.buffer.as_mut();
        // `len` is at most 8, so it fits.
        buf[sll2_field::LL_ADDR_LEN] = len as u8;
        let field = &mut buf[sll2_field::LL_ADDR];
        field.fill(0);
        field[..len].copy_from_slice(&addr[..len]);
    }
}

// ---------------------------------------------------------------------------------------------
// IPv4
// ---------------------------------------------------------------------------------------------

mod ipv4_field {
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
        self.buffer.as_ref()[ipv4_field::VER_IHL] >> 4
    }

    /// Header length in bytes (IHL x 4), options included.
    pub fn header_len(&self) -> usize {
        usize::from(self.buffer.as_ref()[ipv4_field::VER_IHL] & 0x0f) * 4
    }

    /// DSCP and ECN byte (formerly "type of service").
    pub fn dscp_ecn(&self) -> u8 {
        self.buffer.as_ref()[ipv4_field::DSCP_ECN]
    }

    /// Total length of the packet (header + payload) in bytes.
    pub fn total_len(&self) -> u16 {
        read_u16(self.buffer.as_ref(), ipv4_field::LENGTH)
    }

    /// Identification (used to reassemble fragments; a Velodyne sends 0).
    pub fn ident(&self) -> u16 {
        read_u16(self.buffer.as_ref(), ipv4_field::IDENT)
    }

    /// The "don't fragment" flag (a Velodyne sets it).
    pub fn dont_frag(&self) -> bool {
        read_u16(self.buffer.as_ref(), ipv4_field::FLG_OFF) & 0x4000 != 0
    }

    /// The "more fragments" flag.
    pub fn more_frags(&self) -> bool {
        read_u16(self.buffer.as_ref(), ipv4_field::FLG_OFF) & 0x2000 != 0
    }

    /// Fragment offset in bytes.
    pub fn frag_offset(&self) -> u16 {
        (read_u16(self.buffer.as_ref(), ipv4_field::FLG_OFF) & 0x1fff) << 3
    }

    /// Whether this packet is a piece of a fragmented datagram (first piece included).
    pub fn is_fragment(&self) -> bool {
        self.more_frags() || self.frag_offset() != 0
    }

    /// Time to live.
    pub fn ttl(&self) -> u8 {
        self.buffer.as_ref()[ipv4_field::TTL]
    }

    /// Protocol number of the payload ([`IP_PROTOCOL_UDP`] for Velodyne data).
    pub fn protocol(&self) -> u8 {
        self.buffer.as_ref()[ipv4_field::PROTOCOL]
    }

    /// Header checksum as stored.
    pub fn checksum(&self) -> u16 {
        read_u16(self.buffer.as_ref(), ipv4_field::CHECKSUM)
    }

    /// Source address.
    pub fn src_addr(&self) -> Ipv4Addr {
        let b = &self.buffer.as_ref()[ipv4_field::SRC_ADDR];
        Ipv4Addr::new(b[0], b[1], b[2], b[3])
    }

    /// Destination address.
    pub fn dst_addr(&self) -> Ipv4Addr {
        let b = &self.buffer.as_ref()[ipv4_field::DST_ADDR];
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
        self.buffer.as_mut()[ipv4_field::VER_IHL] = 0x40 | ihl;
    }

    /// Sets the DSCP/ECN byte.
    pub fn set_dscp_ecn(&mut self, value: u8) {
        self.buffer.as_mut()[ipv4_field::DSCP_ECN] = value;
    }

    /// Sets the total length.
    pub fn set_total_len(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), ipv4_field::LENGTH, value);
    }

    /// Sets the identification.
    pub fn set_ident(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), ipv4_field::IDENT, value);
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
        write_u16(self.buffer.as_mut(), ipv4_field::FLG_OFF, raw);
    }

    /// Sets the time to live.
    pub fn set_ttl(&mut self, value: u8) {
        self.buffer.as_mut()[ipv4_field::TTL] = value;
    }

    /// Sets the protocol number.
    pub fn set_protocol(&mut self, value: u8) {
        self.buffer.as_mut()[ipv4_field::PROTOCOL] = value;
    }

    /// Sets the stored checksum (see [`fill_checksum`](Ipv4Packet::fill_checksum)).
    pub fn set_checksum(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), ipv4_field::CHECKSUM, value);
    }

    /// Sets the source address.
    pub fn set_src_addr(&mut self, addr: Ipv4Addr) {
        self.buffer.as_mut()[ipv4_field::SRC_ADDR].copy_from_slice(&addr.octets());
    }

    /// Sets the destination address.
    pub fn set_dst_addr(&mut self, addr: Ipv4Addr) {
        self.buffer.as_mut()[ipv4_field::DST_ADDR].copy_from_slice(&addr.octets());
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

// ---------------------------------------------------------------------------------------------
// UDP
// ---------------------------------------------------------------------------------------------

mod udp_field {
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
    pub const HEADER_LEN: usize = udp_field::PAYLOAD;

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
        read_u16(self.buffer.as_ref(), udp_field::SRC_PORT)
    }

    /// Destination port (2368 data, 8308 position).
    pub fn dst_port(&self) -> u16 {
        read_u16(self.buffer.as_ref(), udp_field::DST_PORT)
    }

    /// Length of header + payload in bytes.
    pub fn len(&self) -> u16 {
        read_u16(self.buffer.as_ref(), udp_field::LENGTH)
    }

    /// Whether the datagram carries no payload.
    pub fn is_empty(&self) -> bool {
        usize::from(self.len()) <= Self::HEADER_LEN
    }

    /// Checksum as stored (0 = not computed, which a Velodyne does).
    pub fn checksum(&self) -> u16 {
        read_u16(self.buffer.as_ref(), udp_field::CHECKSUM)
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
        &buf[udp_field::PAYLOAD..usize::from(self.len())]
    }
}

impl<T: AsRef<[u8]> + AsMut<[u8]>> UdpPacket<T> {
    /// Sets the source port.
    pub fn set_src_port(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), udp_field::SRC_PORT, value);
    }

    /// Sets the destination port.
    pub fn set_dst_port(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), udp_field::DST_PORT, value);
    }

    /// Sets the length (header + payload).
    pub fn set_len(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), udp_field::LENGTH, value);
    }

    /// Sets the stored checksum.
    pub fn set_checksum(&mut self, value: u16) {
        write_u16(self.buffer.as_mut(), udp_field::CHECKSUM, value);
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
        &mut self.buffer.as_mut()[udp_field::PAYLOAD..len]
    }
}

// ---------------------------------------------------------------------------------------------
// Ethernet + IPv4 + UDP, as one owned description
// ---------------------------------------------------------------------------------------------

/// The owned meaning of the 42 header bytes (Ethernet II 14 + IPv4 20 + UDP 8) in front of a
/// Velodyne payload on the wire.
///
/// The defaults are what a Velodyne sends: MAC `60:76:88:00:00:00` (Velodyne OUI) to the
/// broadcast MAC, `192.168.1.201:2368` to `255.255.255.255:2368`, TTL 255, "don't fragment",
/// identification 0, no UDP checksum.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UdpFrameRepr {
    /// Sender MAC.
    pub src_mac: MacAddr,
    /// Receiver MAC.
    pub dst_mac: MacAddr,
    /// Sender IPv4 address and UDP port.
    pub src: SocketAddrV4,
    /// Receiver IPv4 address and UDP port.
    pub dst: SocketAddrV4,
    /// IPv4 time to live.
    pub ttl: u8,
    /// IPv4 identification.
    pub ident: u16,
    /// Whether to compute the UDP checksum (a Velodyne sends 0 = none, which IPv4 allows).
    pub udp_checksum: bool,
}

impl Default for UdpFrameRepr {
    fn default() -> Self {
        UdpFrameRepr {
            src_mac: MacAddr::VELODYNE_DEFAULT,
            dst_mac: MacAddr::BROADCAST,
            src: SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 201), 2368),
            dst: SocketAddrV4::new(Ipv4Addr::BROADCAST, 2368),
            ttl: 255,
            ident: 0,
            udp_checksum: false,
        }
    }
}

impl UdpFrameRepr {
    /// Bytes of header in front of the payload: Ethernet 14 + IPv4 20 + UDP 8.
    pub const HEADER_LEN: usize = 42;
    /// Largest payload an IPv4 datagram can carry (65535 - 20 - 8).
    pub const MAX_PAYLOAD_LEN: usize = 65_535 - 28;

    const IP_OFFSET: usize = 14;
    const UDP_OFFSET: usize = 34;

    /// Length of the whole frame for a payload of `payload_len` bytes.
    pub fn frame_len(payload_len: usize) -> usize {
        Self::HEADER_LEN + payload_len
    }

    /// Writes the whole frame (headers, then `payload`) into the start of `frame`, with the
    /// IPv4 header checksum filled in, and returns the frame length.
    pub fn emit(&self, payload: &[u8], frame: &mut [u8]) -> Result<usize> {
        if payload.len() > Self::MAX_PAYLOAD_LEN {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "payload longer than an IPv4 datagram can carry",
            });
        }
        let frame_len = Self::frame_len(payload.len());
        if frame.len() < frame_len {
            return Err(truncated(Layer::Ethernet, frame_len, frame.len()));
        }
        let frame = &mut frame[..frame_len];
        // Both fit in u16: the payload was bounded by MAX_PAYLOAD_LEN above.
        let udp_len = (UdpPacket::<&[u8]>::HEADER_LEN + payload.len()) as u16;
        let ip_len = udp_len + Ipv4Packet::<&[u8]>::MIN_HEADER_LEN as u16;

        frame[Self::HEADER_LEN..].copy_from_slice(payload);

        let mut eth = EthernetFrame::new_unchecked(&mut frame[..]);
        eth.set_dst_addr(self.dst_mac);
        eth.set_src_addr(self.src_mac);
        eth.set_ethertype(ethertype::IPV4);

        let mut udp = UdpPacket::new_unchecked(&mut frame[Self::UDP_OFFSET..]);
        udp.set_src_port(self.src.port());
        udp.set_dst_port(self.dst.port());
        udp.set_len(udp_len);
        if self.udp_checksum {
            udp.fill_checksum(*self.src.ip(), *self.dst.ip());
        } else {
            udp.set_checksum(0);
        }

        let mut ip = Ipv4Packet::new_unchecked(&mut frame[Self::IP_OFFSET..Self::UDP_OFFSET]);
        ip.set_version_and_header_len(Ipv4Packet::<&[u8]>::MIN_HEADER_LEN);
        ip.set_dscp_ecn(0);
        // The view only spans the header here, so write the length before anything reads it.
        ip.set_total_len(ip_len);
        ip.set_ident(self.ident);
        ip.set_flags_and_frag_offset(true, false, 0);
        ip.set_ttl(self.ttl);
        ip.set_protocol(IP_PROTOCOL_UDP);
        ip.set_src_addr(*self.src.ip());
        ip.set_dst_addr(*self.dst.ip());
        ip.fill_checksum();

        Ok(frame_len)
    }

    /// Parses an Ethernet II / IPv4 / UDP frame (no VLAN tag, no IP options) back into its
    /// header description and payload: the inverse of [`emit`](UdpFrameRepr::emit), for
    /// tests and tools.
    pub fn parse(frame: &[u8]) -> Result<(UdpFrameRepr, &[u8])> {
        let eth = EthernetFrame::new_checked(frame)?;
        if eth.ethertype() != ethertype::IPV4 {
            return Err(FrameError::Malformed {
                layer: Layer::Ethernet,
                what: "ethertype is not IPv4",
            });
        }
        let ip = Ipv4Packet::new_checked(eth.payload())?;
        if ip.version() != 4 {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "version is not 4",
            });
        }
        if ip.protocol() != IP_PROTOCOL_UDP {
            return Err(FrameError::Malformed {
                layer: Layer::Ipv4,
                what: "protocol is not UDP",
            });
        }
        let udp = UdpPacket::new_checked(ip.payload())?;
        let repr = UdpFrameRepr {
            src_mac: eth.src_addr(),
            dst_mac: eth.dst_addr(),
            src: SocketAddrV4::new(ip.src_addr(), udp.src_port()),
            dst: SocketAddrV4::new(ip.dst_addr(), udp.dst_port()),
            ttl: ip.ttl(),
            ident: ip.ident(),
            udp_checksum: udp.checksum() != 0,
        };
        Ok((repr, udp.payload()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The first 42 bytes of the first record of the real HDL-32E capture.
    const REAL_HEADER: [u8; 42] = [
        0xff, 0xff, 0xff, 0xff, 0xff, 0xff, 0x60, 0x76, 0x88, 0x00, 0x00, 0x00, 0x08, 0x00, 0x45,
        0x00, 0x04, 0xd2, 0x00, 0x00, 0x40, 0x00, 0xff, 0x11, 0xb4, 0xaa, 0xc0, 0xa8, 0x01, 0xc8,
        0xff, 0xff, 0xff, 0xff, 0x09, 0x40, 0x09, 0x40, 0x04, 0xbe, 0x00, 0x00,
    ];

    #[test]
    fn real_velodyne_header_parses_and_its_checksum_verifies() {
        let mut frame = REAL_HEADER.to_vec();
        frame.resize(42 + 1206, 0xab);
        let eth = EthernetFrame::new_checked(&frame[..]).unwrap();
        assert_eq!(eth.src_addr().0[..3], MacAddr::VELODYNE_OUI);
        assert_eq!(eth.dst_addr(), MacAddr::BROADCAST);
        assert_eq!(eth.ethertype(), ethertype::IPV4);
        let ip = Ipv4Packet::new_checked(eth.payload()).unwrap();
        assert_eq!(ip.version(), 4);
        assert_eq!(ip.header_len(), 20);
        assert_eq!(ip.total_len(), 1234);
        assert!(ip.dont_frag());
        assert!(!ip.is_fragment());
        assert_eq!(ip.ttl(), 255);
        assert_eq!(ip.protocol(), IP_PROTOCOL_UDP);
        assert!(ip.verify_checksum());
        assert_eq!(ip.src_addr(), Ipv4Addr::new(192, 168, 1, 200));
        assert_eq!(ip.dst_addr(), Ipv4Addr::BROADCAST);
        let udp = UdpPacket::new_checked(ip.payload()).unwrap();
        assert_eq!((udp.src_port(), udp.dst_port()), (2368, 2368));
        assert_eq!(udp.len(), 1214);
        assert_eq!(udp.checksum(), 0);
        assert_eq!(udp.payload().len(), 1206);
    }

    #[test]
    fn emit_reproduces_the_real_velodyne_header_byte_for_byte() {
        let repr = UdpFrameRepr {
            src: SocketAddrV4::new(Ipv4Addr::new(192, 168, 1, 200), 2368),
            ..UdpFrameRepr::default()
        };
        let payload = vec![0xabu8; 1206];
        let mut frame = vec![0u8; UdpFrameRepr::frame_len(payload.len())];
        let n = repr.emit(&payload, &mut frame).unwrap();
        assert_eq!(n, 1248);
        assert_eq!(frame[..42], REAL_HEADER);
        let (parsed, parsed_payload) = UdpFrameRepr::parse(&frame).unwrap();
        assert_eq!(parsed, repr);
        assert_eq!(parsed_payload, &payload[..]);
    }

    #[test]
    fn udp_checksum_round_trips_and_detects_corruption() {
        let repr = UdpFrameRepr {
            udp_checksum: true,
            ..UdpFrameRepr::default()
        };
        let payload: Vec<u8> = (0..=255u8).cycle().take(513).collect();
        let mut frame = vec![0u8; UdpFrameRepr::frame_len(payload.len())];
        repr.emit(&payload, &mut frame).unwrap();
        let ip = Ipv4Packet::new_checked(&frame[14..]).unwrap();
        let udp = UdpPacket::new_checked(ip.payload()).unwrap();
        assert_ne!(udp.checksum(), 0);
        assert!(udp.verify_checksum(ip.src_addr(), ip.dst_addr()));
        frame[100] ^= 0x01;
        let ip = Ipv4Packet::new_checked(&frame[14..]).unwrap();
        let udp = UdpPacket::new_checked(ip.payload()).unwrap();
        assert!(!udp.verify_checksum(ip.src_addr(), ip.dst_addr()));
    }

    #[test]
    fn short_and_inconsistent_headers_are_errors_not_panics() {
        assert!(matches!(
            EthernetFrame::new_checked(&[0u8; 13][..]),
            Err(FrameError::Truncated {
                layer: Layer::Ethernet,
                need: 14,
                have: 13
            })
        ));
        assert!(VlanTag::new_checked(&[0u8; 3][..]).is_err());
        assert!(SllHeader::new_checked(&[0u8; 15][..]).is_err());
        assert!(Sll2Header::new_checked(&[0u8; 19][..]).is_err());
        assert!(UdpPacket::new_checked(&[0u8; 7][..]).is_err());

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
        // UDP length field below 8.
        let udp = [0x09, 0x40, 0x09, 0x40, 0x00, 0x04, 0x00, 0x00];
        assert!(matches!(
            UdpPacket::new_checked(&udp[..]),
            Err(FrameError::Malformed { .. })
        ));
    }

    #[test]
    fn vlan_and_cooked_headers_read_back_what_was_set() {
        let mut tag = [0u8; 4];
        let mut view = VlanTag::new_unchecked(&mut tag[..]);
        view.set_tci(5, 0x123);
        view.set_ethertype(ethertype::IPV4);
        let view = VlanTag::new_checked(&tag[..]).unwrap();
        assert_eq!((view.priority(), view.vlan_id()), (5, 0x123));
        assert_eq!(view.ethertype(), ethertype::IPV4);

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

    #[test]
    fn oversized_payload_and_short_output_are_refused() {
        let repr = UdpFrameRepr::default();
        let mut small = [0u8; 41];
        assert!(repr.emit(&[], &mut small).is_err());
        let huge = vec![0u8; UdpFrameRepr::MAX_PAYLOAD_LEN + 1];
        let mut out = vec![0u8; huge.len() + 42];
        assert!(repr.emit(&huge, &mut out).is_err());
    }
}
