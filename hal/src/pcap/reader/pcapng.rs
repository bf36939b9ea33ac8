//! The pcapng container: sections (each with its byte order), interface descriptions (link
//! type, snaplen, timestamp resolution and offset) and the packet blocks that name them, read
//! with pcap-file and, where pcap-file 2.0.0 rejects or misreads valid blocks, directly.

use std::borrow::Cow;
use std::path::Path;

use byteorder_slice::{BigEndian, LittleEndian};
use pcap_file::pcapng::blocks::interface_description::{
    InterfaceDescriptionBlock, InterfaceDescriptionOption,
};
use pcap_file::pcapng::blocks::{
    ENHANCED_PACKET_BLOCK, INTERFACE_DESCRIPTION_BLOCK, PACKET_BLOCK, SECTION_HEADER_BLOCK,
    SIMPLE_PACKET_BLOCK,
};
use pcap_file::pcapng::{Block, RawBlock};
use pcap_file::{Endianness, PcapError};

use super::{read_u16, read_u32, Container, Cursor, LinkType, PcapReadError, UdpDatagram};

/// One pcapng interface, as far as reading packets needs it.
#[derive(Debug, Clone, Copy)]
pub(super) struct Interface {
    link: LinkType,
    snaplen: u32,
    /// `if_tsresol`: bit 7 clear = 10^-n s per unit, set = 2^-n s; absent = microseconds.
    tsresol: u8,
    /// `if_tsoffset`: seconds to add to every timestamp.
    tsoffset_s: i64,
}

impl Interface {
    const DEFAULT_TSRESOL: u8 = 6;

    fn from_idb(idb: &InterfaceDescriptionBlock<'_>) -> Interface {
        let mut iface = Interface {
            link: LinkType::from_linktype(u32::from(idb.linktype)),
            snaplen: idb.snaplen,
            tsresol: Self::DEFAULT_TSRESOL,
            tsoffset_s: 0,
        };
        for option in &idb.options {
            match option {
                InterfaceDescriptionOption::IfTsResol(r) => iface.tsresol = *r,
                // The option is a signed 64-bit count; pcap-file hands it over as u64.
                InterfaceDescriptionOption::IfTsOffset(o) => iface.tsoffset_s = *o as i64,
                _ => {}
            }
        }
        iface
    }

    /// Reads an interface description block body directly.
    ///
    /// pcap-file 2.0.0 rejects some valid blocks: an option list without the closing
    /// `opt_endofopt` (allowed by the pcapng spec, readers must stop at the block end) and
    /// `if_tzone` with its specified 4-byte length. Only the link type, snaplen and the two
    /// timestamp options matter here, so this fallback reads just those.
    fn from_body_lenient(body: &[u8], endianness: Endianness) -> Option<Interface> {
        let linktype = read_u16(body, 0, endianness)?;
        let snaplen = read_u32(body, 4, endianness)?;
        let mut iface = Interface {
            link: LinkType::from_linktype(u32::from(linktype)),
            snaplen,
            tsresol: Self::DEFAULT_TSRESOL,
            tsoffset_s: 0,
        };
        let mut at = 8;
        while let (Some(code), Some(len)) = (
            read_u16(body, at, endianness),
            read_u16(body, at + 2, endianness),
        ) {
            let len = usize::from(len);
            // An option running past the block end ends the list: keep what was read.
            let Some(value) = body.get(at + 4..at + 4 + len) else {
                break;
            };
            match (code, len) {
                (0, _) => break,
                (9, 1) => iface.tsresol = value[0],
                (14, 8) => {
                    let mut b = [0u8; 8];
                    b.copy_from_slice(value);
                    iface.tsoffset_s = match endianness {
                        Endianness::Big => i64::from_be_bytes(b),
                        Endianness::Little => i64::from_le_bytes(b),
                    };
                }
                _ => {}
            }
            at += 4 + len.div_ceil(4) * 4;
        }
        Some(iface)
    }

    /// Converts a timestamp in this interface's units to ns since the epoch.
    fn to_ns(self, units: u64) -> Option<u64> {
        let exponent = u32::from(self.tsresol & 0x7f);
        let units_per_s: u128 = if self.tsresol & 0x80 == 0 {
            10u128.checked_pow(exponent)?
        } else {
            1u128.checked_shl(exponent)?
        };
        let ns = u128::from(units) * 1_000_000_000 / units_per_s;
        let ns = i128::try_from(ns).ok()? + i128::from(self.tsoffset_s) * 1_000_000_000;
        u64::try_from(ns).ok()
    }
}

/// Reads the first section header block: the container state, and the offset of the block
/// after it.
pub(super) fn read_section_header(
    bytes: &[u8],
    origin: &Path,
) -> Result<(Container, usize), PcapReadError> {
    let bad = |reason: String| PcapReadError::BadHeader {
        path: origin.to_path_buf(),
        format: "pcapng",
        reason,
    };
    // The section header block's type reads the same in both byte orders, and
    // pcap-file finds the order from the byte-order magic inside it.
    let (rest, raw) = RawBlock::from_slice::<BigEndian>(bytes).map_err(|e| bad(e.to_string()))?;
    let block = raw
        .try_into_block::<BigEndian>()
        .map_err(|e| bad(e.to_string()))?;
    let Block::SectionHeader(section) = block else {
        return Err(bad("the first block is not a section header".into()));
    };
    Ok((
        Container::PcapNg {
            endianness: section.endianness,
            interfaces: Vec::new(),
            last_t_ns: 0,
        },
        bytes.len() - rest.len(),
    ))
}

/// Parses one pcapng block body with pcap-file, in the section's byte order.
fn parse_block<'a>(
    endianness: Endianness,
    type_: u32,
    initial_len: u32,
    body: &'a [u8],
) -> Result<Block<'a>, PcapError> {
    let raw = RawBlock {
        type_,
        initial_len,
        body: Cow::Borrowed(body),
        trailer_len: initial_len,
    };
    match endianness {
        Endianness::Big => raw.try_into_block::<BigEndian>(),
        Endianness::Little => raw.try_into_block::<LittleEndian>(),
    }
}

/// The fields of an enhanced (or obsolete) packet block that reading needs.
struct PacketFields<'a> {
    interface_id: u32,
    /// Timestamp in the interface's units.
    ts_units: u64,
    orig_len: u32,
    data: &'a [u8],
}

/// Reads the fixed part of an enhanced packet block (type 6) or obsolete packet block
/// (type 2) body directly.
///
/// Used when pcap-file rejects an enhanced packet block over its options (it requires an
/// `opt_endofopt` the spec makes optional), and always for the obsolete packet block, whose
/// 64-bit timestamp pcap-file 2.0.0 reads as one integer instead of the high and low 32-bit
/// halves the format stores (wrong in little-endian files).
fn packet_fields_lenient(
    type_: u32,
    body: &[u8],
    endianness: Endianness,
) -> Option<PacketFields<'_>> {
    let interface_id = if type_ == PACKET_BLOCK {
        u32::from(read_u16(body, 0, endianness)?)
    } else {
        read_u32(body, 0, endianness)?
    };
    let ts_high = read_u32(body, 4, endianness)?;
    let ts_low = read_u32(body, 8, endianness)?;
    let cap_len = usize::try_from(read_u32(body, 12, endianness)?).ok()?;
    let orig_len = read_u32(body, 16, endianness)?;
    let data = body.get(20..20usize.checked_add(cap_len)?)?;
    Some(PacketFields {
        interface_id,
        ts_units: (u64::from(ts_high) << 32) | u64::from(ts_low),
        orig_len,
        data,
    })
}

impl Cursor {
    /// Reads one pcapng block; `Some` if it was a packet holding a datagram to hand out.
    pub(super) fn next_pcapng_block<'a>(
        &mut self,
        bytes: &'a [u8],
        rest: &'a [u8],
        block_offset: usize,
    ) -> Option<UdpDatagram<'a>> {
        let Container::PcapNg { endianness, .. } = &self.container else {
            return None;
        };
        let endianness = *endianness;
        let framed = match endianness {
            Endianness::Big => RawBlock::from_slice::<BigEndian>(rest),
            Endianness::Little => RawBlock::from_slice::<LittleEndian>(rest),
        };
        let (remainder, raw) = match framed {
            Ok(framed) => framed,
            Err(PcapError::IncompleteBuffer) => {
                self.truncated(block_offset);
                return None;
            }
            Err(e) => {
                self.corrupt(block_offset, &e.to_string());
                return None;
            }
        };
        self.offset = bytes.len() - remainder.len();
        let (type_, initial_len) = (raw.type_, raw.initial_len);
        let Cow::Borrowed(body) = raw.body else {
            self.corrupt(block_offset, "block body not borrowed from the file");
            return None;
        };

        match type_ {
            SECTION_HEADER_BLOCK => {
                self.stats.other_blocks += 1;
                match parse_block(endianness, type_, initial_len, body) {
                    Ok(Block::SectionHeader(section)) => {
                        if let Container::PcapNg {
                            endianness,
                            interfaces,
                            ..
                        } = &mut self.container
                        {
                            *endianness = section.endianness;
                            interfaces.clear();
                        }
                    }
                    // Without its section header the byte order of what follows is unknown.
                    _ => self.corrupt(block_offset, "unreadable section header block"),
                }
                None
            }
            INTERFACE_DESCRIPTION_BLOCK => {
                self.stats.other_blocks += 1;
                let iface = match parse_block(endianness, type_, initial_len, body) {
                    Ok(Block::InterfaceDescription(idb)) => Some(Interface::from_idb(&idb)),
                    _ => Interface::from_body_lenient(body, endianness),
                };
                match iface {
                    Some(iface) => {
                        if let Container::PcapNg { interfaces, .. } = &mut self.container {
                            interfaces.push(iface);
                        }
                    }
                    // Packets name interfaces by position: losing one misattributes the rest.
                    None => self.corrupt(block_offset, "unreadable interface description block"),
                }
                None
            }
            ENHANCED_PACKET_BLOCK | PACKET_BLOCK => {
                self.stats.records += 1;
                let fields = match (type_, parse_block(endianness, type_, initial_len, body)) {
                    (ENHANCED_PACKET_BLOCK, Ok(Block::EnhancedPacket(epb))) => match epb.data {
                        Cow::Borrowed(data) => Some(PacketFields {
                            interface_id: epb.interface_id,
                            // pcap-file stores the raw 64-bit count as if it were ns.
                            ts_units: u64::try_from(epb.timestamp.as_nanos()).unwrap_or(u64::MAX),
                            orig_len: epb.original_len,
                            data,
                        }),
                        Cow::Owned(_) => None,
                    },
                    _ => packet_fields_lenient(type_, body, endianness),
                };
                let Some(fields) = fields else {
                    self.bad_record(block_offset, "unparseable packet block");
                    return None;
                };
                self.hand_out_pcapng(fields, block_offset)
            }
            SIMPLE_PACKET_BLOCK => {
                self.stats.records += 1;
                let orig_len = read_u32(body, 0, endianness);
                let (first_iface, t_ns) = match &self.container {
                    Container::PcapNg {
                        interfaces,
                        last_t_ns,
                        ..
                    } => (interfaces.first().copied(), *last_t_ns),
                    Container::Pcap { .. } => (None, 0),
                };
                let (Some(orig_len), Some(iface)) = (orig_len, first_iface) else {
                    self.bad_record(block_offset, "simple packet block without interface 0");
                    return None;
                };
                // The block keeps min(wire length, snaplen) bytes, then padding.
                let data = &body[4..];
                let mut cap_len = data
                    .len()
                    .min(usize::try_from(orig_len).unwrap_or(usize::MAX));
                if iface.snaplen > 0 {
                    cap_len = cap_len.min(usize::try_from(iface.snaplen).unwrap_or(usize::MAX));
                }
                let cut = cap_len < usize::try_from(orig_len).unwrap_or(usize::MAX);
                self.hand_out(iface.link, &data[..cap_len], cut, t_ns, block_offset)
            }
            _ => {
                self.stats.other_blocks += 1;
                None
            }
        }
    }

    fn hand_out_pcapng<'a>(
        &mut self,
        fields: PacketFields<'a>,
        block_offset: usize,
    ) -> Option<UdpDatagram<'a>> {
        let iface = match &self.container {
            Container::PcapNg { interfaces, .. } => usize::try_from(fields.interface_id)
                .ok()
                .and_then(|i| interfaces.get(i))
                .copied(),
            Container::Pcap { .. } => None,
        };
        let Some(iface) = iface else {
            self.bad_record(block_offset, "packet names an undeclared interface");
            return None;
        };
        let Some(t_ns) = iface.to_ns(fields.ts_units) else {
            self.bad_record(block_offset, "timestamp out of range");
            return None;
        };
        if let Container::PcapNg { last_t_ns, .. } = &mut self.container {
            *last_t_ns = t_ns;
        }
        let cap_len = fields.data.len();
        let Ok(orig_len) = usize::try_from(fields.orig_len) else {
            self.bad_record(block_offset, "wire length out of range");
            return None;
        };
        if cap_len > orig_len {
            self.bad_record(block_offset, "captured length above wire length");
            return None;
        }
        self.hand_out(
            iface.link,
            fields.data,
            cap_len < orig_len,
            t_ns,
            block_offset,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::reader::test_support::{
        assert_partition, frame, ng_block, read_all, velodyne_traffic, write_pcapng, MEM,
    };
    use crate::pcap::reader::{CaptureFormat, CaptureReader};
    use pcap_file::pcapng::PcapNgWriter;

    #[test]
    fn pcapng_sections_interfaces_and_resolutions() {
        let sent = velodyne_traffic(12);
        // Two sections in one file, of opposite byte orders, as `cat a.pcapng b.pcapng` makes.
        let mut bytes = write_pcapng(&sent, Endianness::Little);
        bytes.extend(write_pcapng(&sent, Endianness::Big));
        let reader = CaptureReader::new(&bytes, Path::new(MEM), None).unwrap();
        assert_eq!(reader.format(), CaptureFormat::PcapNg);
        let (got, stats) = read_all(&bytes, None);
        for section in got.chunks(13) {
            assert_eq!(section.len(), 13);
            for (g, s) in section.iter().zip(&sent) {
                let t = if s.dst.port() == 8308 {
                    s.t_ns / 1_000 * 1_000
                } else {
                    s.t_ns
                };
                assert_eq!(g.t_ns, t);
                assert_eq!((g.src, g.dst), (s.src, s.dst));
                assert_eq!(g.payload, s.payload);
            }
            // The simple packet block has no timestamp: it inherits the last one seen.
            assert_eq!(section[12].payload, sent[11].payload);
            assert_eq!(section[12].t_ns, section[11].t_ns);
        }
        assert_eq!(stats.records, 26);
        assert_eq!(stats.udp_datagrams, 26);
        // Per section: the section header and two interface descriptions.
        assert_eq!(stats.other_blocks, 6);
        assert!(stats.read_to_end());
        assert_partition(&stats);
    }

    #[test]
    fn pcapng_option_lists_without_end_marker_are_read() {
        let s = &velodyne_traffic(1)[0];
        let f = frame(s);
        let mut bytes = PcapNgWriter::with_endianness(Vec::new(), Endianness::Little)
            .unwrap()
            .into_inner();
        // Interface: Ethernet, if_tsresol = 9, no opt_endofopt.
        let mut idb = Vec::new();
        idb.extend_from_slice(&1u16.to_le_bytes());
        idb.extend_from_slice(&0u16.to_le_bytes());
        idb.extend_from_slice(&0u32.to_le_bytes());
        idb.extend_from_slice(&[9, 0, 1, 0, 9, 0, 0, 0]);
        bytes.extend(ng_block(INTERFACE_DESCRIPTION_BLOCK, &idb));
        // Enhanced packet with a comment option and no opt_endofopt.
        let mut epb = Vec::new();
        epb.extend_from_slice(&0u32.to_le_bytes());
        epb.extend_from_slice(&((s.t_ns >> 32) as u32).to_le_bytes());
        epb.extend_from_slice(&(s.t_ns as u32).to_le_bytes());
        epb.extend_from_slice(&(f.len() as u32).to_le_bytes());
        epb.extend_from_slice(&(f.len() as u32).to_le_bytes());
        epb.extend_from_slice(&f);
        while !epb.len().is_multiple_of(4) {
            epb.push(0);
        }
        epb.extend_from_slice(&[1, 0, 4, 0, b'v', b'l', b'p', b'!']);
        bytes.extend(ng_block(ENHANCED_PACKET_BLOCK, &epb));
        // The obsolete packet block, same packet, interface 0.
        let mut pb = epb.clone();
        pb[..4].copy_from_slice(&[0, 0, 0, 0]);
        bytes.extend(ng_block(PACKET_BLOCK, &pb));
        // An unknown block type is skipped and counted.
        bytes.extend(ng_block(0x0BAD_0001, b"custom"));

        let (got, stats) = read_all(&bytes, None);
        assert_eq!(got, vec![s.clone(), s.clone()]);
        assert_eq!(stats.other_blocks, 3);
        assert!(stats.read_to_end());
    }

    #[test]
    fn a_cut_pcapng_file() {
        let sent = velodyne_traffic(5);
        let bytes = write_pcapng(&sent, Endianness::Little);
        let (all, _) = read_all(&bytes, None);
        let mut previous = 0;
        for cut in (28..bytes.len()).step_by(7) {
            let (got, stats) = read_all(&bytes[..cut], None);
            assert!(got.len() >= previous);
            assert_eq!(got[..], all[..got.len()], "cut at {cut}");
            assert!(stats.truncated_file.is_some() || stats.read_to_end());
            previous = got.len();
        }
    }

    #[test]
    fn garbage_record_lengths_are_corruption_not_truncation() {
        let sent = velodyne_traffic(3);
        let mut ng = write_pcapng(&sent, Endianness::Little);
        let at = ng.len();
        ng.extend(ng_block(0x0BAD_0001, b"abcd"));
        // Trailing length no longer matches the leading one.
        let end = ng.len();
        ng[end - 4] ^= 0x10;
        let (got, stats) = read_all(&ng, None);
        assert_eq!(got.len(), 4);
        assert_eq!(stats.corrupt_file, Some(at as u64));
    }
}
