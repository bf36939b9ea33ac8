//! Finding where a pcap file written by a killed recorder stops being whole, and cutting it
//! there.
//!
//! A recorder killed mid-write (or a full disk) leaves `lidar.pcap` ending in part of a
//! record: a short record header, or a header whose captured length runs past the end of the
//! file. After a power loss the tail may also be zero-filled pages. The scanner walks the
//! record headers only (16 bytes each, no payload is read) and stops at the first record that
//! is not complete and plausible; everything before it is a readable capture.

use std::fs::OpenOptions;
use std::io;
use std::path::{Path, PathBuf};

use hal::pcap::{PcapWriter, PcapWriterOptions};
use memmap2::Mmap;
use serde::{Deserialize, Serialize};

/// Length of the classic pcap file header.
pub const FILE_HEADER_LEN: u64 = 24;
/// Length of a classic pcap record header.
pub const RECORD_HEADER_LEN: u64 = 16;
/// libpcap's own bound on a record's captured length: a header claiming more is garbage.
const MAX_RECORD_LEN: u32 = 262_144;

/// Where a pcap file's last complete record ends.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PcapScan {
    /// Complete records.
    pub records: u64,
    /// Byte offset just past the last complete record (the file header if none).
    pub good_len: u64,
    /// The file's length.
    pub file_len: u64,
    /// Why the scan stopped before the end, if it did.
    pub stopped_at: Option<TailDefect>,
}

/// What is wrong at the place a scan stopped.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TailDefect {
    /// Fewer than 16 bytes of record header remain.
    ShortHeader,
    /// The record's captured length runs past the end of the file.
    ShortRecord,
    /// The header is implausible (captured length above the bound or above the wire length,
    /// a nanosecond fraction of a second of 10^9 or more, or an all-zero header).
    Garbage,
}

/// Why a pcap file could not be scanned or repaired.
#[derive(Debug, thiserror::Error)]
pub enum PcapTailError {
    /// The file could not be opened, mapped, cut or synced.
    #[error("{path}: {what}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// What was being done.
        what: &'static str,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// The file does not start like a classic pcap file (and is too long to be a header cut
    /// short): it is not touched.
    #[error("{path}: not a classic pcap file (magic {magic:08x})")]
    NotPcap {
        /// The file.
        path: PathBuf,
        /// The first four bytes, little-endian.
        magic: u32,
    },
    /// Rewriting the header of a file cut inside it failed.
    #[error("{path}: rewriting the file header: {source}")]
    Header {
        /// The file.
        path: PathBuf,
        /// The writer's error.
        #[source]
        source: hal::pcap::PcapWriteError,
    },
}

/// Scans the bytes of a classic pcap file. `Ok(None)` = shorter than a file header.
pub fn scan(bytes: &[u8]) -> Result<Option<PcapScan>, u32> {
    if (bytes.len() as u64) < FILE_HEADER_LEN {
        return Ok(None);
    }
    let magic_le = u32::from_le_bytes([bytes[0], bytes[1], bytes[2], bytes[3]]);
    let (little, nanos) = match magic_le {
        0xa1b2_c3d4 => (true, false),
        0xa1b2_3c4d => (true, true),
        0xd4c3_b2a1 => (false, false),
        0x4d3c_b2a1 => (false, true),
        other => return Err(other),
    };
    let u32_at = |at: usize| {
        let b = [bytes[at], bytes[at + 1], bytes[at + 2], bytes[at + 3]];
        if little {
            u32::from_le_bytes(b)
        } else {
            u32::from_be_bytes(b)
        }
    };
    let snaplen = u32_at(16);
    let max_len = snaplen.max(MAX_RECORD_LEN);
    let file_len = bytes.len() as u64;
    let mut offset = FILE_HEADER_LEN;
    let mut records = 0u64;
    let stopped_at = loop {
        if offset == file_len {
            break None;
        }
        if file_len - offset < RECORD_HEADER_LEN {
            break Some(TailDefect::ShortHeader);
        }
        let at = offset as usize;
        let (ts_sec, ts_frac) = (u32_at(at), u32_at(at + 4));
        let (incl_len, orig_len) = (u32_at(at + 8), u32_at(at + 12));
        let zero = ts_sec == 0 && ts_frac == 0 && incl_len == 0 && orig_len == 0;
        let frac_limit = if nanos { 1_000_000_000 } else { 1_000_000 };
        if zero || incl_len > max_len || incl_len > orig_len || ts_frac >= frac_limit {
            break Some(TailDefect::Garbage);
        }
        let end = offset + RECORD_HEADER_LEN + u64::from(incl_len);
        if end > file_len {
            break Some(TailDefect::ShortRecord);
        }
        offset = end;
        records += 1;
    };
    Ok(Some(PcapScan {
        records,
        good_len: offset,
        file_len,
        stopped_at,
    }))
}

/// What [`repair`] did to a pcap file.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct PcapRepair {
    /// Complete records kept.
    pub records: u64,
    /// The file's length now.
    pub bytes_kept: u64,
    /// Bytes cut off the end.
    pub bytes_cut: u64,
    /// Why there was a tail to cut.
    pub defect: Option<TailDefect>,
    /// The file was shorter than its header and was given a fresh one.
    pub header_rewritten: bool,
}

/// Cuts a pcap file after its last complete record and makes the cut durable; a file cut
/// inside its 24-byte header gets a fresh (empty) capture's header. A whole file is left
/// untouched.
pub fn repair(path: &Path) -> Result<PcapRepair, PcapTailError> {
    let io_err = |what| {
        move |source| PcapTailError::Io {
            path: path.to_owned(),
            what,
            source,
        }
    };
    let file = OpenOptions::new()
        .read(true)
        .write(true)
        .open(path)
        .map_err(io_err("opening"))?;
    let file_len = file.metadata().map_err(io_err("reading the length"))?.len();
    let scanned = if file_len == 0 {
        Ok(None)
    } else {
        // SAFETY: read-only and dropped before the file is cut; the recorder that wrote the
        // file is dead or stopped (recovery runs before a new run starts).
        let map = unsafe { Mmap::map(&file) }.map_err(io_err("mapping"))?;
        scan(&map)
    };
    match scanned {
        Err(magic) => Err(PcapTailError::NotPcap {
            path: path.to_owned(),
            magic,
        }),
        Ok(None) => {
            drop(file);
            let mut writer =
                PcapWriter::create(path, PcapWriterOptions::default()).map_err(|source| {
                    PcapTailError::Header {
                        path: path.to_owned(),
                        source,
                    }
                })?;
            writer.sync().map_err(|source| PcapTailError::Header {
                path: path.to_owned(),
                source,
            })?;
            Ok(PcapRepair {
                records: 0,
                bytes_kept: FILE_HEADER_LEN,
                bytes_cut: file_len,
                defect: Some(TailDefect::ShortHeader),
                header_rewritten: true,
            })
        }
        Ok(Some(s)) => {
            if s.good_len < s.file_len {
                file.set_len(s.good_len).map_err(io_err("truncating"))?;
                file.sync_all().map_err(io_err("syncing"))?;
            }
            Ok(PcapRepair {
                records: s.records,
                bytes_kept: s.good_len,
                bytes_cut: s.file_len - s.good_len,
                defect: s.stopped_at,
                header_rewritten: false,
            })
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn capture(n: usize) -> Vec<u8> {
        let mut w = PcapWriter::new(Vec::new(), PcapWriterOptions::default()).expect("writer");
        for i in 0..n {
            w.write_payload(1_000_000_000 + i as u64, &[i as u8; 1206])
                .expect("record");
        }
        w.into_inner().expect("bytes")
    }

    #[test]
    fn a_whole_file_scans_to_its_end() {
        let bytes = capture(3);
        let s = scan(&bytes).expect("pcap").expect("long enough");
        assert_eq!(
            (s.records, s.good_len, s.stopped_at),
            (3, bytes.len() as u64, None)
        );
    }

    #[test]
    fn every_cut_keeps_the_complete_records_before_it() {
        let bytes = capture(3);
        let record = 16 + 42 + 1206;
        for cut in 24..bytes.len() {
            let s = scan(&bytes[..cut]).expect("pcap").expect("long enough");
            let whole = (cut - 24) / record;
            assert_eq!(s.records, whole as u64, "cut at {cut}");
            assert_eq!(s.good_len, (24 + whole * record) as u64);
            assert_eq!(s.stopped_at.is_some(), (cut - 24) % record != 0);
        }
        assert_eq!(scan(&bytes[..10]), Ok(None));
        assert_eq!(scan(&[0u8; 40]), Err(0));
    }

    #[test]
    fn a_zero_filled_tail_is_cut() {
        let mut bytes = capture(2);
        let good = bytes.len() as u64;
        bytes.extend_from_slice(&[0u8; 4096]);
        let s = scan(&bytes).expect("pcap").expect("long enough");
        assert_eq!((s.records, s.good_len), (2, good));
        assert_eq!(s.stopped_at, Some(TailDefect::Garbage));
    }

    #[test]
    fn repair_cuts_the_file_and_the_reader_agrees() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = hal::record::RunDir::new(dir.path()).lidar_pcap();
        let bytes = capture(5);
        std::fs::write(&path, &bytes[..bytes.len() - 100]).expect("write");
        let r = repair(&path).expect("repair");
        assert_eq!((r.records, r.bytes_cut), (4, 1264 - 100));
        let pcap = hal::pcap::PcapFile::open(&path).expect("open");
        let mut reader = pcap.datagrams(None).expect("reader");
        assert_eq!(reader.by_ref().count(), 4);
        assert!(reader.stats().read_to_end());
        // Repairing a whole file changes nothing.
        assert_eq!(repair(&path).expect("again").bytes_cut, 0);
        // A file cut inside its header becomes an empty capture.
        std::fs::write(&path, &bytes[..7]).expect("write");
        let r = repair(&path).expect("repair");
        assert!(r.header_rewritten);
        assert_eq!(std::fs::metadata(&path).expect("meta").len(), 24);
    }
}
