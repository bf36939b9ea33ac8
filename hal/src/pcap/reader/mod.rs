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
//!
//! One job per file:
//!
//! - this file: the public face ([`PcapFile`], [`CaptureReader`], [`UdpDatagram`],
//!   [`PcapReadError`], [`CaptureFormat`], [`LinkType`]), the sniffing of the container from
//!   the magic number, and the `Cursor` that walks a capture's records whichever the container;
//! - `classic.rs`: the classic pcap file header and records;
//! - `pcapng.rs`: pcapng sections, interfaces and packet blocks, read around pcap-file where it
//!   rejects valid files;
//! - `link.rs`: one captured frame taken apart down to its UDP datagram (Ethernet II and VLAN
//!   tags, Linux cooked SLL / SLL2, raw IPv4), and what is counted when it is not one;
//! - `stats.rs`: [`PcapStats`], everything the reader met, by kind.

use std::fmt;
use std::fs::File;
use std::net::SocketAddrV4;
use std::path::{Path, PathBuf};

use memmap2::Mmap;
use pcap_file::pcap::PcapParser;
use pcap_file::Endianness;

mod classic;
mod link;
mod pcapng;
mod stats;
#[cfg(test)]
mod test_support;

pub use stats::PcapStats;

use pcapng::Interface;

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
            } => classic::read_file_header(bytes, origin, nanosecond, big_endian)?,
            CaptureFormat::PcapNg => pcapng::read_section_header(bytes, origin)?,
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

/// The `u16` at byte `at` in the byte order of the file (or section), if the buffer holds it.
fn read_u16(buf: &[u8], at: usize, endianness: Endianness) -> Option<u16> {
    let b = buf.get(at..at.checked_add(2)?)?;
    let b = [b[0], b[1]];
    Some(match endianness {
        Endianness::Big => u16::from_be_bytes(b),
        Endianness::Little => u16::from_le_bytes(b),
    })
}

/// The `u32` at byte `at` in the byte order of the file (or section), if the buffer holds it.
fn read_u32(buf: &[u8], at: usize, endianness: Endianness) -> Option<u32> {
    let b = buf.get(at..at.checked_add(4)?)?;
    let b = [b[0], b[1], b[2], b[3]];
    Some(match endianness {
        Endianness::Big => u32::from_be_bytes(b),
        Endianness::Little => u32::from_le_bytes(b),
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::pcap::reader::test_support::{
        assert_partition, ng_block, read_all, real_capture, write_pcap, Sent,
    };
    use crate::pcap::writer::TimestampResolution;
    use pcap_file::pcapng::blocks::SECTION_HEADER_BLOCK;
    use std::net::Ipv4Addr;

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
