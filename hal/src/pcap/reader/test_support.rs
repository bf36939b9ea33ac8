//! Captures made in memory for the reader's tests: Velodyne-like traffic written as classic
//! pcap or pcapng, hand-made records and blocks, and the checks every test shares.

use std::borrow::Cow;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::{Path, PathBuf};
use std::time::Duration;

use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
use pcap_file::pcapng::blocks::interface_description::{
    InterfaceDescriptionBlock, InterfaceDescriptionOption,
};
use pcap_file::pcapng::blocks::simple_packet::SimplePacketBlock;
use pcap_file::pcapng::PcapNgWriter;
use pcap_file::{DataLink, Endianness};

use super::{CaptureReader, PcapStats, UdpDatagram};
use crate::pcap::framing::{ethertype, MacAddr, UdpFrameRepr};
use crate::pcap::writer::{PcapWriter, PcapWriterOptions, TimestampResolution};

pub(super) const MEM: &str = "<test capture>";

pub(super) fn real_capture() -> PathBuf {
    PathBuf::from(crate::test_files::HDL32E_PCAP)
}

/// Arbitrary but reproducible bytes.
fn noise(seed: u64, len: usize) -> Vec<u8> {
    let mut x = seed.wrapping_mul(0x9E37_79B9_7F4A_7C15) | 1;
    (0..len)
        .map(|_| {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            (x >> 24) as u8
        })
        .collect()
}

/// An owned datagram, to compare what was written with what is read.
#[derive(Debug, Clone, PartialEq, Eq)]
pub(super) struct Sent {
    pub(super) t_ns: u64,
    pub(super) src: SocketAddrV4,
    pub(super) dst: SocketAddrV4,
    pub(super) payload: Vec<u8>,
}

impl From<UdpDatagram<'_>> for Sent {
    fn from(d: UdpDatagram<'_>) -> Sent {
        Sent {
            t_ns: d.t_ns,
            src: d.src,
            dst: d.dst,
            payload: d.payload.to_vec(),
        }
    }
}

/// Velodyne-like traffic: data packets (1206 B, port 2368) with a position packet
/// (512 B, port 8308) every fourth, from two senders.
pub(super) fn velodyne_traffic(n: usize) -> Vec<Sent> {
    let t0 = 1_700_000_000_123_456_789u64;
    (0..n)
        .map(|i| {
            let position = i % 4 == 3;
            let port = if position { 8308 } else { 2368 };
            let ip = Ipv4Addr::new(192, 168, 1, 201 + (i % 2) as u8);
            Sent {
                t_ns: t0 + i as u64 * 1_327_211,
                src: SocketAddrV4::new(ip, port),
                dst: SocketAddrV4::new(Ipv4Addr::BROADCAST, port),
                payload: noise(i as u64, if position { 512 } else { 1206 }),
            }
        })
        .collect()
}

pub(super) fn write_pcap(sent: &[Sent], resolution: TimestampResolution) -> Vec<u8> {
    let options = PcapWriterOptions {
        resolution,
        ..PcapWriterOptions::default()
    };
    let mut w = PcapWriter::new(Vec::new(), options).unwrap();
    for s in sent {
        w.write_datagram(s.t_ns, s.src, s.dst, &s.payload).unwrap();
    }
    w.into_inner().unwrap()
}

pub(super) fn read_all(bytes: &[u8], dst_port: Option<u16>) -> (Vec<Sent>, PcapStats) {
    let mut reader = CaptureReader::new(bytes, Path::new(MEM), dst_port).unwrap();
    let got: Vec<Sent> = reader.by_ref().map(Sent::from).collect();
    (got, reader.stats().clone())
}

/// The stats partition the records: every record is counted exactly once.
pub(super) fn assert_partition(stats: &PcapStats) {
    assert_eq!(
        stats.records,
        stats.udp_datagrams
            + stats.filtered_out
            + stats.non_ip
            + stats.non_udp
            + stats.fragments
            + stats.truncated_records
            + stats.malformed_headers
            + stats.unsupported_link
            + stats.bad_records,
        "{stats:?}"
    );
}

pub(super) fn frame(sent: &Sent) -> Vec<u8> {
    let repr = UdpFrameRepr {
        src: sent.src,
        dst: sent.dst,
        ..UdpFrameRepr::default()
    };
    let mut out = vec![0u8; UdpFrameRepr::frame_len(sent.payload.len())];
    repr.emit(&sent.payload, &mut out).unwrap();
    out
}

/// A classic little-endian microsecond pcap file header for `linktype`.
pub(super) fn pcap_header(linktype: u32) -> Vec<u8> {
    let mut h = vec![0xd4, 0xc3, 0xb2, 0xa1, 2, 0, 4, 0];
    h.extend_from_slice(&[0; 8]);
    h.extend_from_slice(&65_535u32.to_le_bytes());
    h.extend_from_slice(&linktype.to_le_bytes());
    h
}

/// A classic little-endian record; `orig_len` may differ from the data's length.
pub(super) fn pcap_record(t_us: u64, data: &[u8], orig_len: usize) -> Vec<u8> {
    let mut r = Vec::new();
    r.extend_from_slice(&((t_us / 1_000_000) as u32).to_le_bytes());
    r.extend_from_slice(&((t_us % 1_000_000) as u32).to_le_bytes());
    r.extend_from_slice(&(data.len() as u32).to_le_bytes());
    r.extend_from_slice(&(orig_len as u32).to_le_bytes());
    r.extend_from_slice(data);
    r
}

/// Writes a pcapng section: interface 0 Ethernet in nanoseconds, interface 1 Linux SLL in
/// the default microseconds; data on interface 0, position packets on interface 1, and a
/// simple packet block at the end.
pub(super) fn write_pcapng(sent: &[Sent], endianness: Endianness) -> Vec<u8> {
    let mut w = PcapNgWriter::with_endianness(Vec::new(), endianness).unwrap();
    w.write_pcapng_block(InterfaceDescriptionBlock {
        linktype: DataLink::ETHERNET,
        snaplen: 0,
        options: vec![InterfaceDescriptionOption::IfTsResol(9)],
    })
    .unwrap();
    w.write_pcapng_block(InterfaceDescriptionBlock::new(DataLink::LINUX_SLL, 65_535))
        .unwrap();
    for s in sent {
        let eth = frame(s);
        let (interface_id, data, units) = if s.dst.port() == 8308 {
            (1, sll_frame(&eth[14..]), s.t_ns / 1_000)
        } else {
            (0, eth, s.t_ns)
        };
        w.write_pcapng_block(EnhancedPacketBlock {
            interface_id,
            // pcap-file writes this as the raw count of the interface's units.
            timestamp: Duration::from_nanos(units),
            original_len: data.len() as u32,
            data: Cow::Owned(data),
            options: vec![],
        })
        .unwrap();
    }
    let last = frame(sent.last().unwrap());
    w.write_pcapng_block(SimplePacketBlock {
        original_len: last.len() as u32,
        data: Cow::Owned(last),
    })
    .unwrap();
    w.into_inner()
}

/// A Linux cooked (v1) frame around an IPv4 packet.
pub(super) fn sll_frame(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![0u8; 16];
    let mut sll = crate::pcap::framing::SllHeader::new_unchecked(&mut f[..]);
    sll.set_packet_type(1);
    sll.set_arphrd_type(1);
    sll.set_ll_addr(&MacAddr::VELODYNE_DEFAULT.0);
    sll.set_protocol(ethertype::IPV4);
    f.extend_from_slice(ip);
    f
}

/// A Linux cooked v2 frame around an IPv4 packet.
pub(super) fn sll2_frame(ip: &[u8]) -> Vec<u8> {
    let mut f = vec![0u8; 20];
    let mut sll2 = crate::pcap::framing::Sll2Header::new_unchecked(&mut f[..]);
    sll2.set_protocol(ethertype::IPV4);
    sll2.set_if_index(2);
    sll2.set_arphrd_type(1);
    sll2.set_packet_type(1);
    sll2.set_ll_addr(&MacAddr::VELODYNE_DEFAULT.0);
    f.extend_from_slice(ip);
    f
}

/// A little-endian pcapng block.
pub(super) fn ng_block(type_: u32, body: &[u8]) -> Vec<u8> {
    let mut body = body.to_vec();
    while !body.len().is_multiple_of(4) {
        body.push(0);
    }
    let len = (body.len() + 12) as u32;
    let mut b = type_.to_le_bytes().to_vec();
    b.extend_from_slice(&len.to_le_bytes());
    b.extend_from_slice(&body);
    b.extend_from_slice(&len.to_le_bytes());
    b
}
