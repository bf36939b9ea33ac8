//! The link-layer decode: one captured frame (Ethernet II with 802.1Q / QinQ tags, Linux
//! cooked SLL or SLL2, raw IPv4) taken apart down to its UDP datagram, and the counting of the
//! records that hold none.

use std::net::SocketAddrV4;

use super::{Cursor, LinkType, UdpDatagram};
use crate::pcap::framing::{
    ethertype, EthernetFrame, FrameError, Ipv4Packet, Sll2Header, SllHeader, UdpPacket, VlanTag,
    IP_PROTOCOL_UDP,
};

/// More stacked VLAN tags than any real network uses: beyond this the frame is malformed.
const MAX_VLAN_TAGS: usize = 4;

/// Why a record was not handed out.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Skip {
    FilteredOut,
    NonIp,
    NonUdp,
    Fragment,
    Truncated,
    Malformed,
    UnsupportedLink,
}

/// A record that held a whole IPv4/UDP datagram.
struct Decoded<'a> {
    src: SocketAddrV4,
    dst: SocketAddrV4,
    payload: &'a [u8],
    ip_checksum_ok: bool,
    ip_length_lie: bool,
}

/// Takes one captured frame apart down to its UDP payload. `cut` says whether the capture
/// kept fewer bytes than were on the wire, which decides whether a short header is a
/// truncated record or a malformed one.
fn decode_frame(
    link: LinkType,
    frame: &[u8],
    cut: bool,
    dst_port: Option<u16>,
) -> Result<Decoded<'_>, Skip> {
    let short = |e: FrameError| match e {
        FrameError::Truncated { .. } if cut => Skip::Truncated,
        _ => Skip::Malformed,
    };
    let (mut proto, mut rest) = match link {
        LinkType::Ethernet => {
            let eth = EthernetFrame::new_checked(frame).map_err(short)?;
            (eth.ethertype(), eth.payload())
        }
        LinkType::LinuxSll => {
            let sll = SllHeader::new_checked(frame).map_err(short)?;
            (sll.protocol(), sll.payload())
        }
        LinkType::LinuxSll2 => {
            let sll2 = Sll2Header::new_checked(frame).map_err(short)?;
            (sll2.protocol(), sll2.payload())
        }
        LinkType::RawIp => match frame.first().map(|b| b >> 4) {
            Some(4) => (ethertype::IPV4, frame),
            Some(6) => return Err(Skip::NonIp),
            Some(_) => return Err(Skip::Malformed),
            None if cut => return Err(Skip::Truncated),
            None => return Err(Skip::Malformed),
        },
        LinkType::Other(_) => return Err(Skip::UnsupportedLink),
    };
    let mut tags = 0;
    while ethertype::is_vlan_tag(proto) {
        tags += 1;
        if tags > MAX_VLAN_TAGS {
            return Err(Skip::Malformed);
        }
        let tag = VlanTag::new_checked(rest).map_err(short)?;
        proto = tag.ethertype();
        rest = tag.payload();
    }
    if proto != ethertype::IPV4 {
        return Err(Skip::NonIp);
    }
    let ip = Ipv4Packet::new_unchecked(rest);
    let (ip_payload, ip_length_lie) = match ip.check_len() {
        Ok(()) => (ip.payload(), false),
        // The whole frame was captured, yet the IPv4 total length claims more: HDL-32E
        // position packets do this (they reuse the data packets' header). Fall back on what is
        // there and let the UDP length decide.
        Err(FrameError::Truncated { .. }) if !cut && ip.check_header_len().is_ok() => {
            (ip.available_payload(), true)
        }
        Err(e) => return Err(short(e)),
    };
    if ip.version() != 4 {
        return Err(Skip::Malformed);
    }
    if ip.is_fragment() {
        return Err(Skip::Fragment);
    }
    if ip.protocol() != IP_PROTOCOL_UDP {
        return Err(Skip::NonUdp);
    }
    // Everything the capture could hold of the IPv4 datagram is present (checked above), so a
    // UDP length beyond it is a lie, not a cut capture.
    let udp = UdpPacket::new_checked(ip_payload).map_err(|_| Skip::Malformed)?;
    if dst_port.is_some_and(|port| port != udp.dst_port()) {
        return Err(Skip::FilteredOut);
    }
    Ok(Decoded {
        src: SocketAddrV4::new(ip.src_addr(), udp.src_port()),
        dst: SocketAddrV4::new(ip.dst_addr(), udp.dst_port()),
        payload: udp.payload(),
        ip_checksum_ok: ip.verify_checksum(),
        ip_length_lie,
    })
}

impl Cursor {
    /// Decodes a record's frame, counts the outcome, and returns the datagram if it passes.
    pub(super) fn hand_out<'a>(
        &mut self,
        link: LinkType,
        frame: &'a [u8],
        cut: bool,
        t_ns: u64,
        record_offset: usize,
    ) -> Option<UdpDatagram<'a>> {
        match decode_frame(link, frame, cut, self.dst_port) {
            Ok(decoded) => {
                self.stats.udp_datagrams += 1;
                if !decoded.ip_checksum_ok {
                    self.stats.bad_ip_checksums += 1;
                }
                if decoded.ip_length_lie {
                    self.stats.ip_length_mismatches += 1;
                }
                Some(UdpDatagram {
                    t_ns,
                    src: decoded.src,
                    dst: decoded.dst,
                    payload: decoded.payload,
                })
            }
            Err(skip) => {
                let counter = match skip {
                    Skip::FilteredOut => &mut self.stats.filtered_out,
                    Skip::NonIp => &mut self.stats.non_ip,
                    Skip::NonUdp => &mut self.stats.non_udp,
                    Skip::Fragment => &mut self.stats.fragments,
                    Skip::Truncated => &mut self.stats.truncated_records,
                    Skip::Malformed => &mut self.stats.malformed_headers,
                    Skip::UnsupportedLink => &mut self.stats.unsupported_link,
                };
                *counter += 1;
                if matches!(skip, Skip::Malformed | Skip::Truncated) {
                    log::debug!(
                        "{}: record at byte {record_offset} skipped: {skip:?} header",
                        self.origin.display()
                    );
                }
                None
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::reader::test_support::{
        assert_partition, frame, pcap_header, pcap_record, read_all, sll2_frame, sll_frame,
        velodyne_traffic, write_pcap, Sent,
    };
    use crate::pcap::reader::PcapStats;
    use crate::pcap::writer::TimestampResolution;
    use crate::velodyne::{DATA_PORT, POSITION_PORT};

    #[test]
    fn the_port_filter_keeps_one_stream_and_counts_the_other() {
        let sent = velodyne_traffic(40);
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        for (port, len) in [(DATA_PORT, 1206), (POSITION_PORT, 512)] {
            let (got, stats) = read_all(&bytes, Some(port));
            let expected: Vec<Sent> = sent
                .iter()
                .filter(|s| s.dst.port() == port)
                .cloned()
                .collect();
            assert!(got.iter().all(|s| s.payload.len() == len));
            assert_eq!(got, expected);
            assert_eq!(stats.filtered_out, 40 - expected.len() as u64);
            assert_partition(&stats);
        }
        let (got, _) = read_all(&bytes, Some(9999));
        assert!(got.is_empty());
    }

    #[test]
    fn linux_cooked_raw_ip_and_vlan_captures() {
        let sent = velodyne_traffic(4);
        type Wrap = fn(&[u8]) -> Vec<u8>;
        let vlan: Wrap = |eth| {
            let mut f = eth[..12].to_vec();
            f.extend_from_slice(&[0x81, 0x00, 0x20, 0x05, 0x08, 0x00]);
            f.extend_from_slice(&eth[14..]);
            f
        };
        let qinq: Wrap = |eth| {
            let mut f = eth[..12].to_vec();
            f.extend_from_slice(&[0x88, 0xa8, 0x00, 0x64, 0x81, 0x00, 0x00, 0x05, 0x08, 0x00]);
            f.extend_from_slice(&eth[14..]);
            f
        };
        let cases: [(u32, Wrap); 6] = [
            (113, |eth| sll_frame(&eth[14..])),
            (276, |eth| sll2_frame(&eth[14..])),
            (101, |eth| eth[14..].to_vec()),
            (228, |eth| eth[14..].to_vec()),
            (1, vlan),
            (1, qinq),
        ];
        for (linktype, wrap) in cases {
            let mut bytes = pcap_header(linktype);
            for s in &sent {
                let f = wrap(&frame(s));
                bytes.extend(pcap_record(s.t_ns / 1_000, &f, f.len()));
            }
            let (got, stats) = read_all(&bytes, None);
            assert_eq!(stats.udp_datagrams, 4, "link type {linktype}: {stats}");
            for (g, s) in got.iter().zip(&sent) {
                assert_eq!(g.t_ns, s.t_ns / 1_000 * 1_000);
                assert_eq!((g.src, g.dst), (s.src, s.dst));
                assert_eq!(g.payload, s.payload);
            }
        }
        // A link type the reader does not take apart is counted, not guessed at.
        let mut bytes = pcap_header(105);
        bytes.extend(pcap_record(0, &frame(&sent[0]), 1248));
        let (got, stats) = read_all(&bytes, None);
        assert!(got.is_empty());
        assert_eq!(stats.unsupported_link, 1);
    }

    #[test]
    fn garbage_frames_are_counted_by_kind() {
        let good = velodyne_traffic(2);
        let eth = frame(&good[0]);
        let mut bytes = pcap_header(1);
        let mut push = |f: &[u8], orig_len: usize| bytes.extend(pcap_record(1, f, orig_len));

        push(&eth, eth.len()); // good
        let mut arp = eth[..42].to_vec();
        arp[12..14].copy_from_slice(&ethertype::ARP.to_be_bytes());
        push(&arp, arp.len()); // non_ip
        let mut v6 = eth.clone();
        v6[12..14].copy_from_slice(&ethertype::IPV6.to_be_bytes());
        push(&v6, v6.len()); // non_ip
        let mut icmp = eth.clone();
        icmp[14 + 9] = 1;
        push(&icmp, icmp.len()); // non_udp
        let mut first_fragment = eth.clone();
        first_fragment[14 + 6] = 0x20; // more fragments
        push(&first_fragment, first_fragment.len()); // fragments
        let mut later_fragment = eth.clone();
        later_fragment[14 + 6..14 + 8].copy_from_slice(&[0x00, 0xb9]); // offset 1480
        push(&later_fragment, later_fragment.len()); // fragments
        push(&eth[..100], eth.len()); // truncated_records: snaplen 100
        push(&eth[..10], eth.len()); // truncated_records: cut inside Ethernet
        push(&eth[..10], 10); // malformed: a 10-byte frame
        let mut ihl = eth.clone();
        ihl[14] = 0x43;
        push(&ihl, ihl.len()); // malformed: IHL 3
        let mut v5 = eth.clone();
        v5[14] = 0x55;
        push(&v5, v5.len()); // malformed: version 5
        let mut udp_short = eth.clone();
        udp_short[34 + 4..34 + 6].copy_from_slice(&4u16.to_be_bytes());
        push(&udp_short, udp_short.len()); // malformed: UDP length 4
        let mut udp_long = eth.clone();
        udp_long[34 + 4..34 + 6].copy_from_slice(&2000u16.to_be_bytes());
        push(&udp_long, udp_long.len()); // malformed: UDP length beyond IPv4
        let mut tags = eth[..12].to_vec();
        for _ in 0..5 {
            tags.extend_from_slice(&[0x81, 0x00, 0x00, 0x01]);
        }
        tags.extend_from_slice(&eth[12..]);
        push(&tags, tags.len()); // malformed: 5 VLAN tags
        push(&eth, 100); // bad_records: captured 1248 of a 100-byte frame
        let mut bad_sum = eth.clone();
        bad_sum[14 + 10] ^= 0xff;
        push(&bad_sum, bad_sum.len()); // handed out, bad checksum counted
        let position = frame(&velodyne_traffic(4)[3]);
        push(&position, position.len()); // filtered_out when filtering 2368
        let mut padded = eth.clone();
        padded.extend_from_slice(&[0xee; 4]); // an FCS left in the capture: ignored
        push(&padded, padded.len()); // good

        let (got, stats) = read_all(&bytes, Some(2368));
        assert_eq!(got.len(), 3);
        assert!(got.iter().all(|g| g.payload == good[0].payload));
        let expected = PcapStats {
            records: 18,
            udp_datagrams: 3,
            filtered_out: 1,
            non_ip: 2,
            non_udp: 1,
            fragments: 2,
            truncated_records: 2,
            malformed_headers: 6,
            bad_ip_checksums: 1,
            ip_length_mismatches: 0,
            unsupported_link: 0,
            bad_records: 1,
            other_blocks: 0,
            truncated_file: None,
            corrupt_file: None,
        };
        assert_eq!(stats, expected, "{stats}");
        assert_partition(&stats);
    }
}
