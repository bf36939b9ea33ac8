//! [`UdpFrameRepr`]: the Ethernet II / IPv4 / UDP headers in front of a Velodyne payload as one
//! owned value, emitted around a payload (the pcap writer) and parsed back (tests and tools).

use std::net::{Ipv4Addr, SocketAddrV4};

use super::{
    ethertype, truncated, EthernetFrame, FrameError, Ipv4Packet, Layer, MacAddr, Result, UdpPacket,
    IP_PROTOCOL_UDP,
};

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
    use crate::pcap::framing::REAL_HEADER;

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
    fn oversized_payload_and_short_output_are_refused() {
        let repr = UdpFrameRepr::default();
        let mut small = [0u8; 41];
        assert!(repr.emit(&[], &mut small).is_err());
        let huge = vec![0u8; UdpFrameRepr::MAX_PAYLOAD_LEN + 1];
        let mut out = vec![0u8; huge.len() + 42];
        assert!(repr.emit(&huge, &mut out).is_err());
    }
}
