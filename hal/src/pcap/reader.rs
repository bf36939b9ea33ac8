//! Reading UDP datagrams out of pcap and pcapng capture files.
//!
//! The capture is mapped into memory and every [`UdpDatagram`] borrows its payload straight
//! from the map: a replay copies each Velodyne packet once, into the caller's buffer.
//!
//! The container (classic pcap in either byte order, microsecond or nanosecond; pcapng with
//! any number of sections and interfaces) is parsed by the `pcap-file` crate. The frames inside
//! are taken apart with the header views in [`super::framing`]: Ethernet II (with 802.1Q / QinQ
//! tags), Linux cooked SLL and SLL2, and raw IPv4. Anything that is not a whole IPv4/UDP datagram
//! is counted by kind in [`PcapStats`] and skipped; nothing in a capture makes the reader panic
//! or lose the records it has already read. A file cut mid-record (a recorder killed, a full
//! disk) yields every complete record and then reports where the cut is.

use std::borrow::Cow;
use std::fmt;
use std::fs::File;
use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};

use byteorder_slice::{BigEndian, LittleEndian};
use memmap2::Mmap;
use pcap_file::pcap::PcapParser;
use pcap_file::pcapng::blocks::interface_description::{
    InterfaceDescriptionBlock, InterfaceDescriptionOption,
};
use pcap_file::pcapng::blocks::{
    ENHANCED_PACKET_BLOCK, INTERFACE_DESCRIPTION_BLOCK, PACKET_BLOCK, SECTION_HEADER_BLOCK,
    SIMPLE_PACKET_BLOCK,
};
use pcap_file::pcapng::{Block, RawBlock};
use pcap_file::{Endianness, PcapError, TsResolution};

use super::framing::{
    ethertype, EthernetFrame, FrameError, Ipv4Packet, Sll2Header, SllHeader, UdpPacket, VlanTag,
    IP_PROTOCOL_UDP,
};

/// One UDP datagram found in a capture, its payload borrowed from the mapped file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UdpDatagram<'a> {
    /// Capture timestamp: nanoseconds since the Unix epoch, as the capturing host stamped it.
    pub t_ns: u64,
    /// Sender address and port (a Velodyne: its IP, port 2368 or 8308).
    pub src: SocketAddrV4,
    /// Destination address and port (2368 data, 8308 position).
    pub dst: SocketAddrV4,
    /// The UDP payload: a 1206-byte data packet or a 512-byte position packet from a Velodyne.
    pub payload: &'a [u8],
}

/// What the reader met in a capture, by kind.
///
/// Every packet record lands in exactly one of `udp_datagrams`, `filtered_out`, `non_ip`,
/// `non_udp`, `fragments`, `truncated_records`, `malformed_headers`, `unsupported_link` and
/// `bad_records`, so they add up to `records`.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct PcapStats {
    /// Packet records read (pcap records; pcapng enhanced, simple and obsolete packet blocks).
    pub records: u64,
    /// UDP datagrams handed out (they passed the port filter).
    pub udp_datagrams: u64,
    /// Whole UDP datagrams to another destination port than the filter's.
    pub filtered_out: u64,
    /// Frames that do not carry IPv4: ARP, IPv6, LLDP, spanning tree...
    pub non_ip: u64,
    /// IPv4 packets that are not UDP (ICMP, TCP, IGMP...).
    pub non_udp: u64,
    /// IPv4 fragments: Velodyne datagrams are never fragmented, and these are not reassembled.
    pub fragments: u64,
    /// Records whose capture was cut short (captured length < wire length, e.g. a small
    /// snaplen) before the end of the UDP datagram.
    pub truncated_records: u64,
    /// Records whose link, IPv4 or UDP header is inconsistent (bad lengths, wrong version,
    /// too many VLAN tags), although the capture is complete.
    pub malformed_headers: u64,
    /// Handed-out datagrams whose IPv4 header checksum is wrong. They are still handed out:
    /// checksum offload on the capturing host makes captured checksums unreliable, so this is
    /// a hint, not a verdict.
    pub bad_ip_checksums: u64,
    /// Handed-out datagrams whose IPv4 total length claims more bytes than the (completely
    /// captured) frame holds, read by their UDP length instead. Every HDL-32E position packet
    /// does this: its firmware reuses the data packets' IPv4 header (total length 1234).
    pub ip_length_mismatches: u64,
    /// Records on a link type the reader does not take apart (see [`LinkType`]).
    pub unsupported_link: u64,
    /// Container-level defects in one record: captured length above the wire length, a pcapng
    /// packet block naming an undeclared interface, or an unparseable packet block.
    pub bad_records: u64,
    /// pcapng blocks that carry no packet (section header, interface description, statistics,
    /// name resolution, custom blocks...).
    pub other_blocks: u64,
    /// Byte offset where the file ends mid-record, when it does (a recorder that died); all
    /// complete records before it were read.
    pub truncated_file: Option<u64>,
    /// Byte offset of a record or block whose framing is garbage (impossible length, pcapng
    /// length fields that disagree), after which the file cannot be followed; all records
    /// before it were read.
    pub corrupt_file: Option<u64>,
}

impl PcapStats {
    /// Packet records that were read but not handed out, whatever the reason.
    pub fn skipped(&self) -> u64 {
        self.records.saturating_sub(self.udp_datagrams)
    }

    /// Whether the whole file was read to its end (neither cut nor corrupt).
    pub fn read_to_end(&self) -> bool {
        self.truncated_file.is_none() && self.corrupt_file.is_none()
    }
}

impl fmt::Display for PcapStats {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(
            f,
            "{} records: {} UDP datagrams handed out, {} other ports, {} non-IPv4, {} non-UDP, \
             {} fragments, {} truncated, {} malformed, {} unsupported link, {} bad records, \
             {} bad IPv4 checksums, {} IPv4 length mismatches, {} non-packet blocks",
            self.records,
            self.udp_datagrams,
            self.filtered_out,
            self.non_ip,
            self.non_udp,
            self.fragments,
            self.truncated_records,
            self.malformed_headers,
            self.unsupported_link,
            self.bad_records,
            self.bad_ip_checksums,
            self.ip_length_mismatches,
            self.other_blocks
        )?;
        if let Some(offset) = self.truncated_file {
            write!(f, "; file cut mid-record at byte {offset}")?;
        }
        if let Some(offset) = self.corrupt_file {
            write!(f, "; unreadable from byte {offset}")?;
        }
        Ok(())
    }
}

/// Why a capture could not be opened at all.
///
/// Problems *inside* a readable capture are not errors: they are counted in [`PcapStats`].
#[derive(Debug, thiserror::Error)]
pub enum PcapReadError {
    /// The file could not be opened or its size read.
    #[error("cannot open capture {path}: {source}")]
    Open {
        /// The capture file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file could not be mapped into memory.
    #[error("cannot map capture {path} into memory: {source}")]
    Map {
        /// The capture file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: std::io::Error,
    },
    /// The file is too short to hold even a capture file header.
    #[error("{path} is not a capture: {len} bytes is too short for a pcap or pcapng header")]
    TooShort {
        /// The capture file.
        path: PathBuf,
        /// Its length in bytes.
        len: usize,
    },
    /// The file does not start with a pcap or pcapng magic number.
    #[error(
        "{path} is not a pcap or pcapng capture: it starts with {magic} (pcap starts with \
         a1b2c3d4/d4c3b2a1 or a1b23c4d/4d3cb2a1, pcapng with 0a0d0d0a)"
    )]
    NotACapture {
        /// The capture file.
        path: PathBuf,
        /// The first bytes of the file, in hex (and as text when printable).
        magic: String,
    },
    /// The magic number is right but the file header cannot be parsed.
    #[error("{path}: bad {format} file header: {reason}")]
    BadHeader {
        /// The capture file.
        path: PathBuf,
        /// "pcap" or "pcapng".
        format: &'static str,
        /// What the container parser said.
        reason: String,
    },
}

/// Which container a capture file uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CaptureFormat {
    /// Classic libpcap format.
    Pcap {
        /// Timestamps carry nanoseconds (magic `a1b23c4d`) rather than microseconds.
        nanosecond: bool,
        /// Headers are big-endian (written on a big-endian host).
        big_endian: bool,
    },
    /// pcapng (Wireshark's default since 1.8).
    PcapNg,
}

/// The link layer of captured frames, as far as the reader takes it apart.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum LinkType {
    /// `LINKTYPE_ETHERNET` (1): Ethernet II, 802.1Q / QinQ tags allowed.
    Ethernet,
    /// `LINKTYPE_LINUX_SLL` (113): Linux cooked capture v1 (`tcpdump -i any`).
    LinuxSll,
    /// `LINKTYPE_LINUX_SLL2` (276): Linux cooked capture v2.
    LinuxSll2,
    /// `LINKTYPE_RAW` (101) or `LINKTYPE_IPV4` (228): the frame starts at the IP header.
    RawIp,
    /// Anything else: records are counted in [`PcapStats::unsupported_link`].
    Other(u32),
}

impl LinkType {
    /// The link type for a `LINKTYPE_` value (the FCS-length bits of a pcap header are
    /// ignored).
    pub fn from_linktype(value: u32) -> LinkType {
        match value & 0x0fff_ffff {
            1 => LinkType::Ethernet,
            113 => LinkType::LinuxSll,
            276 => LinkType::LinuxSll2,
            101 | 228 => LinkType::RawIp,
            other => LinkType::Other(other),
        }
    }
}

/// A capture file mapped into memory.
pub struct PcapFile {
    path: PathBuf,
    map: Mmap,
    format: CaptureFormat,
}

impl fmt::Debug for PcapFile {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PcapFile")
            .field("path", &self.path)
            .field("len", &self.map.len())
            .field("format", &self.format)
            .finish()
    }
}

impl PcapFile {
    /// Opens and maps a capture, and checks that it starts like a pcap or pcapng file.
    pub fn open(path: impl AsRef<Path>) -> Result<PcapFile, PcapReadError> {
        let path = path.as_ref().to_path_buf();
        let file = File::open(&path).map_err(|source| PcapReadError::Open {
            path: path.clone(),
            source,
        })?;
        // SAFETY: the map is only read. A capture being replayed is a finished recording; if
        // another process shrank the file while it is mapped, reads past the new end would
        // fault (SIGBUS) — the documented cost of mapping, accepted for zero-copy replay.
        // Bytes appended after the map was made are simply not seen.
        let map = unsafe { Mmap::map(&file) }.map_err(|source| PcapReadError::Map {
            path: path.clone(),
            source,
        })?;
        let format = sniff_format(&map, &path)?;
        // Validate the file header now, so that a bad one is reported by `open`.
        Cursor::new(&map, &path, None)?;
        Ok(PcapFile { path, map, format })
    }

    /// The file this capture was read from.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        self.format
    }

    /// The whole file's bytes.
    pub fn bytes(&self) -> &[u8] {
        &self.map
    }

    /// Iterates over the file's UDP datagrams, only those sent to `dst_port` when given
    /// (2368 for Velodyne data, 8308 for position packets).
    pub fn datagrams(&self, dst_port: Option<u16>) -> Result<CaptureReader<'_>, PcapReadError> {
        CaptureReader::new(&self.map, &self.path, dst_port)
    }
}

/// An iterator over the UDP datagrams of a capture held in memory, with the running
/// [`PcapStats`].
pub struct CaptureReader<'a> {
    bytes: &'a [u8],
    cursor: Cursor,
}

impl fmt::Debug for CaptureReader<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("CaptureReader")
            .field("len", &self.bytes.len())
            .field("cursor", &self.cursor)
            .finish()
    }
}

impl<'a> CaptureReader<'a> {
    /// Reads a capture already in memory. `origin` names it in errors and warnings (a path, or
    /// any label); `dst_port` keeps only datagrams sent to that UDP port.
    pub fn new(
        bytes: &'a [u8],
        origin: &Path,
        dst_port: Option<u16>,
    ) -> Result<CaptureReader<'a>, PcapReadError> {
        Ok(CaptureReader {
            bytes,
            cursor: Cursor::new(bytes, origin, dst_port)?,
        })
    }

    /// What has been met so far (everything, once the iterator has returned `None`).
    pub fn stats(&self) -> &PcapStats {
        &self.cursor.stats
    }

    /// The container format.
    pub fn format(&self) -> CaptureFormat {
        self.cursor.format()
    }

    /// Byte offset of the next record to read.
    pub fn offset(&self) -> usize {
        self.cursor.offset
    }
}

impl<'a> Iterator for CaptureReader<'a> {
    type Item = UdpDatagram<'a>;

    fn next(&mut self) -> Option<UdpDatagram<'a>> {
        self.cursor.next_datagram(self.bytes)
    }
}

// ---------------------------------------------------------------------------------------------
// The cursor: container state that does not borrow the bytes, so that a replay can own both
// the map and its position.
// ---------------------------------------------------------------------------------------------

/// Libpcap's own bound on a record's captured length (its `MAXIMUM_SNAPLEN`): a record header
/// claiming more than this (or the file's snaplen, if larger) is garbage, not a cut file.
const MAX_PLAUSIBLE_RECORD_LEN: u32 = 262_144;

/// More stacked VLAN tags than any real network uses: beyond this the frame is malformed.
const MAX_VLAN_TAGS: usize = 4;

/// One pcapng interface, as far as reading packets needs it.
#[derive(Debug, Clone, Copy)]
struct Interface {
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

fn read_u16(buf: &[u8], at: usize, endianness: Endianness) -> Option<u16> {
    let b = buf.get(at..at.checked_add(2)?)?;
    let b = [b[0], b[1]];
    Some(match endianness {
        Endianness::Big => u16::from_be_bytes(b),
        Endianness::Little => u16::from_le_bytes(b),
    })
}

fn read_u32(buf: &[u8], at: usize, endianness: Endianness) -> Option<u32> {
    let b = buf.get(at..at.checked_add(4)?)?;
    let b = [b[0], b[1], b[2], b[3]];
    Some(match endianness {
        Endianness::Big => u32::from_be_bytes(b),
        Endianness::Little => u32::from_le_bytes(b),
    })
}

enum Container {
    Pcap {
        parser: PcapParser,
        link: LinkType,
        nanosecond: bool,
        big_endian: bool,
        max_record_len: u32,
    },
    PcapNg {
        endianness: Endianness,
        interfaces: Vec<Interface>,
        /// Timestamp of the last packet seen, given to simple packet blocks (which carry none)
        /// so that replay time does not jump back to 1970.
        last_t_ns: u64,
    },
}

/// Reading position and state inside one capture's bytes.
///
/// It does not hold the bytes: every call must pass the same slice that `new` was given.
pub(crate) struct Cursor {
    origin: PathBuf,
    container: Container,
    dst_port: Option<u16>,
    offset: usize,
    finished: bool,
    stats: PcapStats,
}

impl fmt::Debug for Cursor {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("Cursor")
            .field("origin", &self.origin)
            .field("format", &self.format())
            .field("dst_port", &self.dst_port)
            .field("offset", &self.offset)
            .field("finished", &self.finished)
            .field("stats", &self.stats)
            .finish()
    }
}

/// Renders the first bytes of a file for an error message: hex, plus the text if printable.
fn describe_magic(bytes: &[u8]) -> String {
    let head = &bytes[..bytes.len().min(8)];
    let hex: String = head.iter().map(|b| format!("{b:02x}")).collect();
    if !head.is_empty() && head.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        format!("{hex} (\"{}\")", String::from_utf8_lossy(head))
    } else {
        hex
    }
}

fn sniff_format(bytes: &[u8], origin: &Path) -> Result<CaptureFormat, PcapReadError> {
    let Some(magic) = bytes.get(..4) else {
        return Err(PcapReadError::TooShort {
            path: origin.to_path_buf(),
            len: bytes.len(),
        });
    };
    let format = match magic {
        [0xa1, 0xb2, 0xc3, 0xd4] => CaptureFormat::Pcap {
            nanosecond: false,
            big_endian: true,
        },
        [0xd4, 0xc3, 0xb2, 0xa1] => CaptureFormat::Pcap {
            nanosecond: false,
            big_endian: false,
        },
        [0xa1, 0xb2, 0x3c, 0x4d] => CaptureFormat::Pcap {
            nanosecond: true,
            big_endian: true,
        },
        [0x4d, 0x3c, 0xb2, 0xa1] => CaptureFormat::Pcap {
            nanosecond: true,
            big_endian: false,
        },
        [0x0a, 0x0d, 0x0d, 0x0a] => CaptureFormat::PcapNg,
        _ => {
            return Err(PcapReadError::NotACapture {
                path: origin.to_path_buf(),
                magic: describe_magic(bytes),
            })
        }
    };
    let min_len = match format {
        CaptureFormat::Pcap { .. } => 24,
        // Block type, length, byte-order magic, versions, section length, trailing length.
        CaptureFormat::PcapNg => 28,
    };
    if bytes.len() < min_len {
        return Err(PcapReadError::TooShort {
            path: origin.to_path_buf(),
            len: bytes.len(),
        });
    }
    Ok(format)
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
    /// Reads the file header (pcap) or first section header (pcapng).
    pub(crate) fn new(
        bytes: &[u8],
        origin: &Path,
        dst_port: Option<u16>,
    ) -> Result<Cursor, PcapReadError> {
        let format = sniff_format(bytes, origin)?;
        let (container, offset) = match format {
            CaptureFormat::Pcap {
                nanosecond,
                big_endian,
            } => {
                let (rest, parser) =
                    PcapParser::new(bytes).map_err(|e| PcapReadError::BadHeader {
                        path: origin.to_path_buf(),
                        format: "pcap",
                        reason: e.to_string(),
                    })?;
                let header = parser.header();
                // pcap-file derives these from the magic, exactly as `sniff_format` did.
                debug_assert_eq!(nanosecond, header.ts_resolution == TsResolution::NanoSecond);
                let link = LinkType::from_linktype(u32::from(header.datalink));
                let offset = bytes.len() - rest.len();
                (
                    Container::Pcap {
                        parser,
                        link,
                        nanosecond,
                        big_endian,
                        max_record_len: header.snaplen.max(MAX_PLAUSIBLE_RECORD_LEN),
                    },
                    offset,
                )
            }
            CaptureFormat::PcapNg => {
                let bad = |reason: String| PcapReadError::BadHeader {
                    path: origin.to_path_buf(),
                    format: "pcapng",
                    reason,
                };
                // The section header block's type reads the same in both byte orders, and
                // pcap-file finds the order from the byte-order magic inside it.
                let (rest, raw) =
                    RawBlock::from_slice::<BigEndian>(bytes).map_err(|e| bad(e.to_string()))?;
                let block = raw
                    .try_into_block::<BigEndian>()
                    .map_err(|e| bad(e.to_string()))?;
                let Block::SectionHeader(section) = block else {
                    return Err(bad("the first block is not a section header".into()));
                };
                (
                    Container::PcapNg {
                        endianness: section.endianness,
                        interfaces: Vec::new(),
                        last_t_ns: 0,
                    },
                    bytes.len() - rest.len(),
                )
            }
        };
        let mut stats = PcapStats::default();
        if matches!(format, CaptureFormat::PcapNg) {
            stats.other_blocks = 1;
        }
        Ok(Cursor {
            origin: origin.to_path_buf(),
            container,
            dst_port,
            offset,
            finished: false,
            stats,
        })
    }

    pub(crate) fn stats(&self) -> &PcapStats {
        &self.stats
    }

    fn format(&self) -> CaptureFormat {
        match &self.container {
            Container::Pcap {
                nanosecond,
                big_endian,
                ..
            } => CaptureFormat::Pcap {
                nanosecond: *nanosecond,
                big_endian: *big_endian,
            },
            Container::PcapNg { .. } => CaptureFormat::PcapNg,
        }
    }

    /// The next datagram that passes the filter, or `None` at the end of the file (or at a
    /// cut or corrupt spot, recorded in the stats).
    pub(crate) fn next_datagram<'a>(&mut self, bytes: &'a [u8]) -> Option<UdpDatagram<'a>> {
        while !self.finished {
            let Some(rest) = bytes.get(self.offset..) else {
                self.finished = true;
                break;
            };
            if rest.is_empty() {
                self.finished = true;
                break;
            }
            let record_offset = self.offset;
            let found = if matches!(self.container, Container::Pcap { .. }) {
                self.next_pcap_record(bytes, rest, record_offset)
            } else {
                self.next_pcapng_block(bytes, rest, record_offset)
            };
            if found.is_some() {
                return found;
            }
        }
        None
    }

    /// Reads one classic pcap record; `Some` if it held a datagram to hand out.
    fn next_pcap_record<'a>(
        &mut self,
        bytes: &'a [u8],
        rest: &'a [u8],
        record_offset: usize,
    ) -> Option<UdpDatagram<'a>> {
        let Container::Pcap {
            parser,
            link,
            nanosecond,
            big_endian,
            max_record_len,
        } = &self.container
        else {
            return None;
        };
        let (link, nanosecond, big_endian, max_record_len) =
            (*link, *nanosecond, *big_endian, *max_record_len);
        match parser.next_raw_packet(rest) {
            Ok((remainder, raw)) => {
                self.offset = bytes.len() - remainder.len();
                self.stats.records += 1;
                let Cow::Borrowed(frame) = raw.data else {
                    // pcap-file borrows from the slice it is given; an owned copy would mean
                    // its behaviour changed, and the record cannot be handed out zero-copy.
                    self.stats.bad_records += 1;
                    return None;
                };
                if raw.incl_len > raw.orig_len {
                    self.stats.bad_records += 1;
                    log::debug!(
                        "{}: record {} at byte {record_offset}: captured length {} above wire \
                         length {}",
                        self.origin.display(),
                        self.stats.records - 1,
                        raw.incl_len,
                        raw.orig_len
                    );
                    return None;
                }
                // No range check on the fraction: libpcap does none, and a fraction of
                // exactly one second (a rounding bug in some writers) still means a time.
                let frac_ns = if nanosecond {
                    u64::from(raw.ts_frac)
                } else {
                    u64::from(raw.ts_frac) * 1_000
                };
                let t_ns = u64::from(raw.ts_sec) * 1_000_000_000 + frac_ns;
                let cut = raw.incl_len < raw.orig_len;
                self.hand_out(link, frame, cut, t_ns, record_offset)
            }
            Err(PcapError::IncompleteBuffer) => {
                // A cut file, unless the record header claims a length no capture has: then
                // the bytes are garbage and the "cut" is a symptom.
                let incl_len = read_u32(
                    rest,
                    8,
                    if big_endian {
                        Endianness::Big
                    } else {
                        Endianness::Little
                    },
                );
                match incl_len {
                    Some(len) if len > max_record_len => {
                        self.corrupt(record_offset, "record header claims an impossible length")
                    }
                    _ => self.truncated(record_offset),
                }
                None
            }
            Err(e) => {
                self.corrupt(record_offset, &e.to_string());
                None
            }
        }
    }

    /// Reads one pcapng block; `Some` if it was a packet holding a datagram to hand out.
    fn next_pcapng_block<'a>(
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

    /// Decodes a record's frame, counts the outcome, and returns the datagram if it passes.
    fn hand_out<'a>(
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

    fn bad_record(&mut self, offset: usize, what: &str) {
        self.stats.bad_records += 1;
        log::debug!(
            "{}: record at byte {offset} skipped: {what}",
            self.origin.display()
        );
    }

    fn truncated(&mut self, offset: usize) {
        self.finished = true;
        self.stats.truncated_file = Some(offset as u64);
        log::warn!(
            "{}: capture ends mid-record at byte {offset}; the {} complete records before it \
             were read",
            self.origin.display(),
            self.stats.records
        );
    }

    fn corrupt(&mut self, offset: usize, what: &str) {
        self.finished = true;
        self.stats.corrupt_file = Some(offset as u64);
        log::warn!(
            "{}: capture unreadable from byte {offset} ({what}); the {} records before it were \
             read",
            self.origin.display(),
            self.stats.records
        );
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::framing::{MacAddr, UdpFrameRepr};
    use crate::pcap::writer::{PcapWriter, PcapWriterOptions, TimestampResolution};
    use crate::pcap::{VELODYNE_DATA_PORT, VELODYNE_POSITION_PORT};
    use pcap_file::pcap::{PcapHeader, PcapPacket, PcapWriter as RawPcapWriter};
    use pcap_file::pcapng::blocks::enhanced_packet::EnhancedPacketBlock;
    use pcap_file::pcapng::blocks::simple_packet::SimplePacketBlock;
    use pcap_file::pcapng::PcapNgWriter;
    use pcap_file::DataLink;
    use std::net::Ipv4Addr;
    use std::time::Duration;

    const MEM: &str = "<test capture>";

    fn real_capture() -> PathBuf {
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
    struct Sent {
        t_ns: u64,
        src: SocketAddrV4,
        dst: SocketAddrV4,
        payload: Vec<u8>,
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
    fn velodyne_traffic(n: usize) -> Vec<Sent> {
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

    fn write_pcap(sent: &[Sent], resolution: TimestampResolution) -> Vec<u8> {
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

    fn read_all(bytes: &[u8], dst_port: Option<u16>) -> (Vec<Sent>, PcapStats) {
        let mut reader = CaptureReader::new(bytes, Path::new(MEM), dst_port).unwrap();
        let got: Vec<Sent> = reader.by_ref().map(Sent::from).collect();
        (got, reader.stats().clone())
    }

    /// The stats partition the records: every record is counted exactly once.
    fn assert_partition(stats: &PcapStats) {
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

    fn frame(sent: &Sent) -> Vec<u8> {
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
    fn pcap_header(linktype: u32) -> Vec<u8> {
        let mut h = vec![0xd4, 0xc3, 0xb2, 0xa1, 2, 0, 4, 0];
        h.extend_from_slice(&[0; 8]);
        h.extend_from_slice(&65_535u32.to_le_bytes());
        h.extend_from_slice(&linktype.to_le_bytes());
        h
    }

    /// A classic little-endian record; `orig_len` may differ from the data's length.
    fn pcap_record(t_us: u64, data: &[u8], orig_len: usize) -> Vec<u8> {
        let mut r = Vec::new();
        r.extend_from_slice(&((t_us / 1_000_000) as u32).to_le_bytes());
        r.extend_from_slice(&((t_us % 1_000_000) as u32).to_le_bytes());
        r.extend_from_slice(&(data.len() as u32).to_le_bytes());
        r.extend_from_slice(&(orig_len as u32).to_le_bytes());
        r.extend_from_slice(data);
        r
    }

    #[test]
    fn written_payloads_read_back_identical_in_both_resolutions() {
        let sent = velodyne_traffic(48);
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        let (got, stats) = read_all(&bytes, None);
        assert_eq!(got, sent);
        assert_eq!(stats.records, 48);
        assert_eq!(stats.udp_datagrams, 48);
        assert_eq!(stats.bad_ip_checksums, 0);
        assert!(stats.read_to_end());
        assert_partition(&stats);

        let bytes = write_pcap(&sent, TimestampResolution::Microsecond);
        let reader = CaptureReader::new(&bytes, Path::new(MEM), None).unwrap();
        assert_eq!(
            reader.format(),
            CaptureFormat::Pcap {
                nanosecond: false,
                big_endian: false
            }
        );
        let (got, _) = read_all(&bytes, None);
        let truncated: Vec<Sent> = sent
            .iter()
            .map(|s| Sent {
                t_ns: s.t_ns / 1_000 * 1_000,
                ..s.clone()
            })
            .collect();
        assert_eq!(got, truncated);
    }

    #[test]
    fn the_port_filter_keeps_one_stream_and_counts_the_other() {
        let sent = velodyne_traffic(40);
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        for (port, len) in [(VELODYNE_DATA_PORT, 1206), (VELODYNE_POSITION_PORT, 512)] {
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
    fn classic_pcap_in_both_byte_orders_and_resolutions() {
        let sent = velodyne_traffic(9);
        for endianness in [Endianness::Big, Endianness::Little] {
            for ts_resolution in [TsResolution::MicroSecond, TsResolution::NanoSecond] {
                let header = PcapHeader {
                    endianness,
                    ts_resolution,
                    ..PcapHeader::default()
                };
                let mut w = RawPcapWriter::with_header(Vec::new(), header).unwrap();
                for s in &sent {
                    let f = frame(s);
                    w.write_packet(&PcapPacket::new(
                        Duration::from_nanos(s.t_ns),
                        f.len() as u32,
                        &f,
                    ))
                    .unwrap();
                }
                let bytes = w.into_writer();
                let reader = CaptureReader::new(&bytes, Path::new(MEM), None).unwrap();
                assert_eq!(
                    reader.format(),
                    CaptureFormat::Pcap {
                        nanosecond: ts_resolution == TsResolution::NanoSecond,
                        big_endian: endianness == Endianness::Big
                    }
                );
                let (got, stats) = read_all(&bytes, None);
                assert_eq!(stats.udp_datagrams, 9, "{endianness:?} {ts_resolution:?}");
                for (g, s) in got.iter().zip(&sent) {
                    let t = if ts_resolution == TsResolution::MicroSecond {
                        s.t_ns / 1_000 * 1_000
                    } else {
                        s.t_ns
                    };
                    assert_eq!(g.t_ns, t);
                    assert_eq!((g.src, g.dst), (s.src, s.dst));
                    assert_eq!(g.payload, s.payload);
                }
            }
        }
    }

    /// Writes a pcapng section: interface 0 Ethernet in nanoseconds, interface 1 Linux SLL in
    /// the default microseconds; data on interface 0, position packets on interface 1, and a
    /// simple packet block at the end.
    fn write_pcapng(sent: &[Sent], endianness: Endianness) -> Vec<u8> {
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
    fn sll_frame(ip: &[u8]) -> Vec<u8> {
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
    fn sll2_frame(ip: &[u8]) -> Vec<u8> {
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

    /// A little-endian pcapng block.
    fn ng_block(type_: u32, body: &[u8]) -> Vec<u8> {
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

    #[test]
    fn a_file_cut_anywhere_yields_every_complete_record_before_the_cut() {
        let sent: Vec<Sent> = velodyne_traffic(6)
            .into_iter()
            .map(|s| Sent {
                payload: s.payload[..30].to_vec(),
                ..s
            })
            .collect();
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        // Where each record starts, and the end.
        let record_len = 16 + 42 + 30;
        let boundaries: Vec<usize> = (0..=sent.len()).map(|i| 24 + i * record_len).collect();
        for cut in 24..bytes.len() {
            let (got, stats) = read_all(&bytes[..cut], None);
            let complete = boundaries
                .iter()
                .filter(|&&b| b + record_len <= cut)
                .count();
            assert_eq!(got, sent[..complete], "cut at {cut}");
            if boundaries.contains(&cut) {
                assert!(stats.read_to_end(), "cut at {cut}");
            } else {
                assert_eq!(stats.truncated_file, Some(boundaries[complete] as u64));
            }
            assert_eq!(stats.corrupt_file, None);
        }
        for cut in 0..24 {
            let err = CaptureReader::new(&bytes[..cut], Path::new(MEM), None).unwrap_err();
            assert!(matches!(err, PcapReadError::TooShort { len, .. } if len == cut));
        }
    }

    #[test]
    fn a_cut_pcapng_file_and_a_cut_real_capture() {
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

        let real = std::fs::read(real_capture()).unwrap();
        let (all, _) = read_all(&real, None);
        // (cut, complete records before it, where the cut record starts); 1288 is exactly the
        // end of the first record (24 + 16 + 1248), so nothing is cut there.
        for (cut, complete, cut_record) in [
            (25, 0, Some(24)),
            (40, 0, Some(24)),
            (1000, 0, Some(24)),
            (1288, 1, None),
            (1289, 1, Some(1288)),
            (real.len() - 1, 99, Some(real.len() as u64 - 16 - 1248)),
        ] {
            let (got, stats) = read_all(&real[..cut], None);
            assert_eq!(got[..], all[..complete], "cut at {cut}");
            assert_eq!(stats.truncated_file, cut_record, "cut at {cut}");
        }
    }

    #[test]
    fn garbage_record_lengths_are_corruption_not_truncation() {
        let sent = velodyne_traffic(3);
        let mut bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        let at = bytes.len();
        bytes.extend(pcap_record(0, &[0; 64], 64));
        bytes[at + 8..at + 12].copy_from_slice(&0x7fff_0000u32.to_le_bytes());
        let (got, stats) = read_all(&bytes, None);
        assert_eq!(got, sent);
        assert_eq!(stats.corrupt_file, Some(at as u64));
        assert_eq!(stats.truncated_file, None);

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

    #[test]
    fn files_that_are_not_captures_are_named_with_their_magic() {
        let dir = tempfile::tempdir().unwrap();
        let text = dir.path().join("notes.txt");
        std::fs::write(&text, "hello world, not a capture").unwrap();
        let err = PcapFile::open(&text).unwrap_err();
        let message = err.to_string();
        assert!(matches!(err, PcapReadError::NotACapture { .. }));
        assert!(message.contains("notes.txt"), "{message}");
        assert!(message.contains("68656c6c6f20776f"), "{message}");
        assert!(message.contains("hello wo"), "{message}");

        let empty = dir.path().join("empty.pcap");
        std::fs::write(&empty, b"").unwrap();
        let err = PcapFile::open(&empty).unwrap_err();
        assert!(
            matches!(err, PcapReadError::TooShort { len: 0, .. }),
            "{err}"
        );

        let missing = dir.path().join("missing.pcap");
        let err = PcapFile::open(&missing).unwrap_err();
        assert!(matches!(err, PcapReadError::Open { .. }));
        assert!(err.to_string().contains("missing.pcap"));

        // A pcapng magic with a broken section header.
        let mut ng = ng_block(SECTION_HEADER_BLOCK, &[0x1a, 0x2b, 0x3c, 0x4d, 1, 0, 0, 0]);
        ng.extend_from_slice(&[0; 16]);
        let err = CaptureReader::new(&ng, Path::new("bad.pcapng"), None).unwrap_err();
        assert!(
            matches!(
                err,
                PcapReadError::BadHeader {
                    format: "pcapng",
                    ..
                }
            ),
            "{err}"
        );
    }

    /// The real HDL-32E capture: 84 data packets of 1206 bytes to port 2368 and 16 position
    /// packets of 512 bytes to port 8308, from 192.168.1.200.
    #[test]
    fn the_real_hdl32e_capture() {
        let file = PcapFile::open(real_capture()).unwrap();
        assert_eq!(
            file.format(),
            CaptureFormat::Pcap {
                nanosecond: false,
                big_endian: false
            }
        );
        let mut reader = file.datagrams(None).unwrap();
        let all: Vec<UdpDatagram<'_>> = reader.by_ref().collect();
        let stats = reader.stats().clone();
        assert_eq!(all.len(), 100);
        assert_eq!(stats.records, 100);
        assert_eq!(stats.bad_ip_checksums, 0);
        // The position packets' IPv4 header claims 1234 bytes.
        assert_eq!(stats.ip_length_mismatches, 16);
        assert!(stats.read_to_end());
        assert_partition(&stats);
        assert_eq!(all[0].t_ns, 1_415_644_617_383_637_000);
        assert!(all.windows(2).all(|w| w[0].t_ns <= w[1].t_ns));
        let sensor = Ipv4Addr::new(192, 168, 1, 200);
        assert!(all.iter().all(|d| *d.src.ip() == sensor));
        assert!(all.iter().all(|d| *d.dst.ip() == Ipv4Addr::BROADCAST));

        for (port, len, count) in [(2368, 1206, 84), (8308, 512, 16)] {
            let mut reader = file.datagrams(Some(port)).unwrap();
            let got: Vec<UdpDatagram<'_>> = reader.by_ref().collect();
            assert_eq!(got.len(), count, "port {port}");
            assert!(got.iter().all(|d| d.payload.len() == len));
            assert!(got
                .iter()
                .all(|d| d.src.port() == port && d.dst.port() == port));
            assert_eq!(reader.stats().filtered_out, 100 - count as u64);
        }

        // Re-recording it with the writer loses nothing (its timestamps are microseconds).
        let sent: Vec<Sent> = all.iter().copied().map(Sent::from).collect();
        let bytes = write_pcap(&sent, TimestampResolution::Nanosecond);
        let (again, stats) = read_all(&bytes, None);
        assert_eq!(again, sent);
        // The writer emits a correct IPv4 length for the position packets.
        assert_eq!(stats.ip_length_mismatches, 0);
    }
}
