//! Recording Velodyne payloads as classic pcap files.
//!
//! The tools that read Velodyne recordings (VeloView, Wireshark, velodyne-decoder, the ROS
//! driver's pcap input) expect whole Ethernet/IPv4/UDP frames, so the writer synthesizes the
//! 42 header bytes around each payload ([`UdpFrameRepr`]), with a correct IPv4 header checksum
//! and, like a real Velodyne, no UDP checksum unless asked.
//!
//! **Timestamp resolution.** Nanoseconds by default, because the receive path stamps packets
//! with the kernel's nanosecond clock (`SO_TIMESTAMPNS`) and microseconds would throw that
//! away. The nanosecond pcap variant (magic `a1b23c4d`) is read by Wireshark/tshark natively,
//! by everything built on libpcap >= 1.5 (VeloView and ROS `velodyne_driver`'s `InputPCAP` open
//! files with `pcap_open_offline`, which accepts it and hands out microseconds), and by
//! velodyne-decoder, whose `read_pcap` uses `dpkt.pcap.Reader`: dpkt recognises
//! `TCPDUMP_MAGIC_NANO` and returns a `Decimal` stamp, which the C++ decoder's binding converts
//! to `double`. Readers older than libpcap 1.5 (WinPcap 4.1.3 on old Windows VeloView builds)
//! do not know it: choose [`TimestampResolution::Microsecond`] for those.
//!
//! **Container.** pcap-file writes the file header ([`PcapHeader::write_to`]) and each record
//! ([`RawPcapPacket::write_to`]). Its `PcapWriter` type is not used because it gives no access
//! to the inner writer except by consuming itself, and the recorder must flush and fsync the
//! file every second while it keeps recording. Files are always little-endian, whatever the
//! host, with link type Ethernet and snaplen 65535 (as a real capture of a Velodyne has).
//!
//! **Durability.** Writes go through a 1 MiB buffer. [`PcapWriter::flush`] hands them to the
//! kernel; [`PcapWriter::sync`] also makes them durable. A crash loses at most what was written
//! since the last `sync`, and a file cut mid-record still reads back up to the cut
//! ([`super::PcapStats::truncated_file`]).

use std::borrow::Cow;
use std::fs::File;
use std::io::{self, BufWriter, Write};
use std::net::SocketAddrV4;
use std::path::Path;

use byteorder_slice::LittleEndian;
use pcap_file::pcap::{PcapHeader, RawPcapPacket};
use pcap_file::{DataLink, Endianness, PcapError, TsResolution};

use super::framing::UdpFrameRepr;

/// Default size of the write buffer in front of the file ([`PcapWriterOptions::buffer_bytes`]).
pub const WRITE_BUFFER_BYTES: usize = 1 << 20;

/// The resolution of record timestamps in a written pcap file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum TimestampResolution {
    /// Nanoseconds (magic `a1b23c4d`): keeps the kernel receive stamp whole.
    #[default]
    Nanosecond,
    /// Microseconds (magic `a1b2c3d4`): for pre-2013 libpcap/WinPcap readers; nanoseconds are
    /// truncated.
    Microsecond,
}

/// How a [`PcapWriter`] writes its file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PcapWriterOptions {
    /// Record timestamp resolution.
    pub resolution: TimestampResolution,
    /// The headers put in front of payloads written with [`PcapWriter::write_payload`]: by
    /// default a Velodyne's (`192.168.1.201:2368` to `255.255.255.255:2368`, Velodyne MAC).
    /// [`PcapWriter::write_datagram`] overrides the addresses and ports per record.
    pub frame: UdpFrameRepr,
    /// The snaplen written in the file header; frames longer than this are refused.
    pub snaplen: u32,
    /// Size of the write buffer of [`PcapWriter::create`] (the recorder sets it from
    /// `recording.write_buffer_bytes`), bytes.
    pub buffer_bytes: usize,
}

impl Default for PcapWriterOptions {
    fn default() -> Self {
        PcapWriterOptions {
            resolution: TimestampResolution::default(),
            frame: UdpFrameRepr::default(),
            snaplen: 65_535,
            buffer_bytes: WRITE_BUFFER_BYTES,
        }
    }
}

/// Why a pcap file could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PcapWriteError {
    /// The file could not be created.
    #[error("cannot create capture {path}: {source}")]
    Create {
        /// The file.
        path: String,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// Writing the file header or a record failed (a full disk, usually).
    #[error("cannot write {what} to {target} at byte {offset}: {source}")]
    Write {
        /// The file (or `"<writer>"`).
        target: String,
        /// "the file header" or "record N".
        what: String,
        /// Byte offset in the file where the write started.
        offset: u64,
        /// The underlying reason.
        #[source]
        source: io::Error,
    },
    /// Flushing the buffer to the file failed.
    #[error("cannot flush {target}: {source}")]
    Flush {
        /// The file.
        target: String,
        /// The underlying reason.
        #[source]
        source: io::Error,
    },
    /// Making the file durable (fdatasync) failed.
    #[error("cannot sync {target} to disk: {source}")]
    Sync {
        /// The file.
        target: String,
        /// The underlying reason.
        #[source]
        source: io::Error,
    },
    /// The payload does not fit in one frame of this file.
    #[error("record {record}: a {len}-byte payload does not fit (at most {max} bytes)")]
    PayloadTooLarge {
        /// Index of the record that was being written.
        record: u64,
        /// The payload's length.
        len: usize,
        /// The largest payload the snaplen and IPv4 allow.
        max: usize,
    },
    /// The timestamp is past what a pcap record holds (32-bit seconds: February 2106).
    #[error("record {record}: timestamp {t_ns} ns is beyond the pcap range (year 2106)")]
    TimestampOutOfRange {
        /// Index of the record that was being written.
        record: u64,
        /// The timestamp, ns since the Unix epoch.
        t_ns: u64,
    },
}

/// Turns pcap-file's error back into the I/O error it wraps (the only kind its writers
/// produce), so that callers can tell a full disk from anything else.
fn into_io(e: PcapError) -> io::Error {
    match e {
        PcapError::IoError(e) => e,
        other => io::Error::other(other),
    }
}

/// A classic pcap writer for Velodyne payloads, buffered, with explicit flush and sync.
///
/// Dropping the writer flushes the buffer but swallows any error: call
/// [`flush`](PcapWriter::flush) or [`sync`](PcapWriter::sync) (or
/// [`into_inner`](PcapWriter::into_inner)) to see them.
#[derive(Debug)]
pub struct PcapWriter<W: Write = BufWriter<File>> {
    out: W,
    target: String,
    options: PcapWriterOptions,
    /// One frame, reused for every record: the write path does not allocate.
    scratch: Vec<u8>,
    records: u64,
    bytes_written: u64,
}

impl PcapWriter<BufWriter<File>> {
    /// Creates (or truncates) a pcap file behind a buffer of `options.buffer_bytes` and writes
    /// its header.
    pub fn create(
        path: impl AsRef<Path>,
        options: PcapWriterOptions,
    ) -> Result<Self, PcapWriteError> {
        let path = path.as_ref();
        let file = File::create(path).map_err(|source| PcapWriteError::Create {
            path: path.display().to_string(),
            source,
        })?;
        let out = BufWriter::with_capacity(options.buffer_bytes.max(1), file);
        Self::with_target(out, path.display().to_string(), options)
    }

    /// Flushes the buffer and makes everything written so far durable.
    ///
    /// This is `fdatasync`: data and the metadata needed to read it back (the file size) reach
    /// the disk; timestamps like mtime may lag, which a recording does not need and which
    /// would double the cost of a once-a-second sync.
    pub fn sync(&mut self) -> Result<(), PcapWriteError> {
        self.flush()?;
        self.out
            .get_ref()
            .sync_data()
            .map_err(|source| PcapWriteError::Sync {
                target: self.target.clone(),
                source,
            })
    }
}

impl<W: Write> PcapWriter<W> {
    /// Wraps any writer (unbuffered: wrap it in a `BufWriter` if it is a file) and writes the
    /// pcap file header.
    pub fn new(out: W, options: PcapWriterOptions) -> Result<Self, PcapWriteError> {
        Self::with_target(out, "<writer>".to_owned(), options)
    }

    fn with_target(
        mut out: W,
        target: String,
        options: PcapWriterOptions,
    ) -> Result<Self, PcapWriteError> {
        let header = PcapHeader {
            version_major: 2,
            version_minor: 4,
            ts_correction: 0,
            ts_accuracy: 0,
            snaplen: options.snaplen,
            datalink: DataLink::ETHERNET,
            ts_resolution: match options.resolution {
                TimestampResolution::Nanosecond => TsResolution::NanoSecond,
                TimestampResolution::Microsecond => TsResolution::MicroSecond,
            },
            endianness: Endianness::Little,
        };
        let written = header
            .write_to(&mut out)
            .map_err(|e| PcapWriteError::Write {
                target: target.clone(),
                what: "the file header".to_owned(),
                offset: 0,
                source: into_io(e),
            })?;
        Ok(PcapWriter {
            out,
            target,
            options,
            scratch: Vec::with_capacity(UdpFrameRepr::frame_len(1206)),
            records: 0,
            // At most 24 bytes.
            bytes_written: written as u64,
        })
    }

    /// The options this writer was made with.
    pub fn options(&self) -> &PcapWriterOptions {
        &self.options
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Bytes written so far (header included), buffered or not.
    pub fn bytes_written(&self) -> u64 {
        self.bytes_written
    }

    /// Largest payload one record can carry: bounded by the snaplen and by IPv4.
    pub fn max_payload_len(&self) -> usize {
        let snaplen = usize::try_from(self.options.snaplen).unwrap_or(usize::MAX);
        snaplen
            .saturating_sub(UdpFrameRepr::HEADER_LEN)
            .min(UdpFrameRepr::MAX_PAYLOAD_LEN)
    }

    /// Writes one payload captured at `t_ns` (ns since the Unix epoch) with the default
    /// addresses and ports of [`PcapWriterOptions::frame`].
    pub fn write_payload(&mut self, t_ns: u64, payload: &[u8]) -> Result<(), PcapWriteError> {
        let frame = self.options.frame;
        self.write_frame(&frame, t_ns, payload)
    }

    /// Writes one payload with its own sender and destination (e.g. a position packet from
    /// port 8308 to port 8308, or the real sender of a received datagram).
    pub fn write_datagram(
        &mut self,
        t_ns: u64,
        src: SocketAddrV4,
        dst: SocketAddrV4,
        payload: &[u8],
    ) -> Result<(), PcapWriteError> {
        let frame = UdpFrameRepr {
            src,
            dst,
            ..self.options.frame
        };
        self.write_frame(&frame, t_ns, payload)
    }

    fn write_frame(
        &mut self,
        repr: &UdpFrameRepr,
        t_ns: u64,
        payload: &[u8],
    ) -> Result<(), PcapWriteError> {
        let record = self.records;
        let max = self.max_payload_len();
        if payload.len() > max {
            return Err(PcapWriteError::PayloadTooLarge {
                record,
                len: payload.len(),
                max,
            });
        }
        let ts_sec = u32::try_from(t_ns / 1_000_000_000)
            .map_err(|_| PcapWriteError::TimestampOutOfRange { record, t_ns })?;
        // Below 10^9, so it fits.
        let ns = (t_ns % 1_000_000_000) as u32;
        let ts_frac = match self.options.resolution {
            TimestampResolution::Nanosecond => ns,
            TimestampResolution::Microsecond => ns / 1_000,
        };

        let frame_len = UdpFrameRepr::frame_len(payload.len());
        self.scratch.resize(frame_len, 0);
        // Cannot fail: the length was checked against MAX_PAYLOAD_LEN and the scratch sized.
        let frame_len =
            repr.emit(payload, &mut self.scratch)
                .map_err(|_| PcapWriteError::PayloadTooLarge {
                    record,
                    len: payload.len(),
                    max,
                })?;
        // Bounded by the snaplen, a u32.
        let len = frame_len as u32;
        let raw = RawPcapPacket {
            ts_sec,
            ts_frac,
            incl_len: len,
            orig_len: len,
            data: Cow::Borrowed(&self.scratch[..frame_len]),
        };
        let written = raw
            .write_to::<_, LittleEndian>(&mut self.out)
            .map_err(|e| PcapWriteError::Write {
                target: self.target.clone(),
                what: format!("record {record}"),
                offset: self.bytes_written,
                source: into_io(e),
            })?;
        self.records += 1;
        self.bytes_written += written as u64;
        Ok(())
    }

    /// Hands everything buffered to the operating system (not yet durable: see `sync`).
    pub fn flush(&mut self) -> Result<(), PcapWriteError> {
        self.out.flush().map_err(|source| PcapWriteError::Flush {
            target: self.target.clone(),
            source,
        })
    }

    /// Flushes and gives back the inner writer (for a file: the `BufWriter`, whose
    /// `into_inner` yields the `File`).
    pub fn into_inner(mut self) -> Result<W, PcapWriteError> {
        self.flush()?;
        Ok(self.out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::net::Ipv4Addr;

    #[test]
    fn header_and_record_layout_match_the_pcap_format() {
        let mut w = PcapWriter::new(Vec::new(), PcapWriterOptions::default()).unwrap();
        w.write_payload(1_415_644_617_383_637_123, &[0xaa; 1206])
            .unwrap();
        let bytes = w.into_inner().unwrap();
        assert_eq!(bytes.len(), 24 + 16 + 42 + 1206);
        // Little-endian nanosecond magic, version 2.4, snaplen 65535, Ethernet.
        assert_eq!(bytes[..4], [0x4d, 0x3c, 0xb2, 0xa1]);
        assert_eq!(bytes[4..8], [2, 0, 4, 0]);
        assert_eq!(bytes[16..20], 65_535u32.to_le_bytes());
        assert_eq!(bytes[20..24], 1u32.to_le_bytes());
        assert_eq!(bytes[24..28], 1_415_644_617u32.to_le_bytes());
        assert_eq!(bytes[28..32], 383_637_123u32.to_le_bytes());
        assert_eq!(bytes[32..36], 1248u32.to_le_bytes());
        assert_eq!(bytes[36..40], 1248u32.to_le_bytes());
        let (repr, payload) = UdpFrameRepr::parse(&bytes[40..]).unwrap();
        assert_eq!(repr, UdpFrameRepr::default());
        assert_eq!(payload, &[0xaa; 1206][..]);
    }

    #[test]
    fn microsecond_files_truncate_the_fraction() {
        let options = PcapWriterOptions {
            resolution: TimestampResolution::Microsecond,
            ..PcapWriterOptions::default()
        };
        let mut w = PcapWriter::new(Vec::new(), options).unwrap();
        w.write_payload(7_000_001_999, &[1, 2, 3]).unwrap();
        let bytes = w.into_inner().unwrap();
        assert_eq!(bytes[..4], [0xd4, 0xc3, 0xb2, 0xa1]);
        assert_eq!(bytes[24..28], 7u32.to_le_bytes());
        assert_eq!(bytes[28..32], 1u32.to_le_bytes());
    }

    #[test]
    fn refuses_what_a_pcap_cannot_hold() {
        let mut w = PcapWriter::new(Vec::new(), PcapWriterOptions::default()).unwrap();
        assert!(matches!(
            w.write_payload(u64::from(u32::MAX) * 1_000_000_000 + 1_000_000_000, &[0]),
            Err(PcapWriteError::TimestampOutOfRange { record: 0, .. })
        ));
        let too_big = vec![0u8; w.max_payload_len() + 1];
        assert!(matches!(
            w.write_payload(0, &too_big),
            Err(PcapWriteError::PayloadTooLarge { .. })
        ));
        assert_eq!(w.records(), 0);
        assert_eq!(w.bytes_written(), 24);
        let dst = SocketAddrV4::new(Ipv4Addr::new(10, 0, 0, 1), 8308);
        w.write_datagram(0, dst, dst, &[0; 512]).unwrap();
        assert_eq!(w.records(), 1);
    }

    #[test]
    fn create_flush_and_sync_on_a_real_file() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("rec.pcap");
        let mut w = PcapWriter::create(&path, PcapWriterOptions::default()).unwrap();
        w.write_payload(1, &[0; 1206]).unwrap();
        // Still in the 1 MiB buffer.
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 0);
        w.sync().unwrap();
        assert_eq!(std::fs::metadata(&path).unwrap().len(), 24 + 16 + 1248);
        drop(w.into_inner().unwrap());

        let missing = dir.path().join("no/such/dir/rec.pcap");
        let err = PcapWriter::create(&missing, PcapWriterOptions::default()).unwrap_err();
        assert!(err.to_string().contains("no/such/dir/rec.pcap"), "{err}");
    }
}
