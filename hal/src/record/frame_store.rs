//! The camera frame store: every camera frame of a run, as the camera sent it, in one
//! append-only data file with a rebuildable index beside it.
//!
//! A store is a directory (`RUN_DIR/camera/`, [`crate::record::RunDir::camera_dir`])
//! holding [`DATA_FILE`] (`frames.tcf`) and [`INDEX_FILE`] (`frames.idx`). The on-cart recorder
//! writes it through [`FrameStoreWriter`] and may be killed at any moment; [`recover`] cuts a
//! torn tail and rewrites the index, after which [`FrameStoreWriter::open_append`] continues
//! the store. [`FrameStore`] maps both files and hands out frames without copying;
//! [`FrameStoreSource`] replays them as a [`crate::source::CameraSource`].
//!
//! # Data file (`frames.tcf`)
//!
//! Everything is little-endian. A 32-byte file header, then records back to back:
//!
//! | offset | size | field |
//! |---:|---:|---|
//! | 0 | 8 | magic, ASCII `TCFRAMES` |
//! | 8 | 2 | format version, u16 = 1 |
//! | 10 | 2 | header length, u16 = 32: where the first record starts (a multiple of 8) |
//! | 12 | 4 | reserved, 0 |
//! | 16 | 8 | store id, u64: chosen at creation, repeated in the index header |
//! | 24 | 8 | reserved, 0 |
//!
//! Each record starts at a multiple of 8 bytes from the start of the file:
//!
//! | offset | size | field |
//! |---:|---:|---|
//! | 0 | 4 | magic, ASCII `TCFR` |
//! | 4 | 4 | payload length *n*, u32, bytes |
//! | 8 | 8 | host time, u64 ns: the frame's arrival stamp on the run's host timeline |
//! | 16 | 4 | sequence id, u32: the camera's image-info sequence id; 0 when absent |
//! | 20 | 4 | cycle time, u32: the raw embedded IEEE-1394 cycle-time stamp; 0 when absent |
//! | 24 | 4 | dropped, u32: frames lost between the previous frame and this one |
//! | 28 | 1 | video mode, the Format7 index ([`crate::ladybug::Mode::format7_index`]: 7, 3, 0, 2) |
//! | 29 | 1 | flags: bit 0 sequence id present, bit 1 cycle time present; other bits 0 |
//! | 30 | 6 | reserved, 0 |
//! | 36 | 4 | CRC-32 (IEEE, as `crc32fast`) over bytes 0..36 and the payload |
//! | 40 | *n* | payload: the camera frame, byte for byte |
//! | 40 + *n* | 0..7 | zero padding to the next multiple of 8 |
//!
//! "Absent" is said by the flag, and the field is then 0, so a record has exactly one
//! encoding. A record is complete only with its padding: a file cut inside the padding has
//! a torn last record (this keeps the next record aligned without rewriting anything).
//!
//! # Index file (`frames.idx`)
//!
//! A 32-byte header, then one 56-byte entry per record, in record order:
//!
//! | offset | size | field |
//! |---:|---:|---|
//! | 0 | 8 | magic, ASCII `TCFINDEX` |
//! | 8 | 2 | format version, u16 = 1 |
//! | 10 | 2 | header length, u16 = 32: where the first entry starts |
//! | 12 | 2 | entry length, u16 = 56 |
//! | 14 | 2 | reserved, 0 |
//! | 16 | 8 | store id, u64: the data file's |
//! | 24 | 8 | reserved, 0 |
//!
//! | offset | size | field (entry) |
//! |---:|---:|---|
//! | 0 | 8 | record offset in the data file, u64 |
//! | 8 | 40 | a copy of the record's header (length, host time, sequence id, ..., CRC) |
//! | 48 | 4 | CRC-32 over the entry's bytes 0..48 |
//! | 52 | 4 | reserved, 0 |
//!
//! The store id ties an index to its data file (an index copied from another run is
//! rebuilt, not believed); the entry CRC lets the reader check every entry without touching
//! the data file.
//!
//! A header length lets a later version add header fields that older readers skip; the
//! version changes only when an older reader would misread the records.
//!
//! # Why it is built this way
//!
//! - **Append-only data, derived index.** The data file alone is the truth: its records are
//!   self-describing, so a missing, short or damaged index is rebuilt by one scan, and a
//!   crash can only ever tear the record that was being written.
//! - **Index after data.** An index entry is handed to the kernel only after its whole record
//!   was ([`FrameStoreWriter`]), so a recorder killed with `kill -9` leaves an index that never
//!   points past the data. After a power loss unsynced pages may reach the disk in any order,
//!   so readers check the index against the data instead of trusting it.
//! - **CRC-32 over header and payload.** It catches a torn or zero-filled tail and flipped
//!   bits, header fields included (a wrong length or time is as bad as a wrong pixel). The
//!   store is not adversarial, so no cryptographic hash; `crc32fast` runs at many GB/s, well
//!   below the cost of the copy every frame goes through anyway.
//! - **8-byte alignment.** The file header and record header are multiples of 8 and records
//!   are padded, so every payload starts 8-aligned in the file, hence in a page-aligned memory
//!   map: readers hand out frames in place that word-wise and SIMD code (JPEG plane parsing,
//!   Bayer demosaicing) can read with aligned loads, as from the capture's DMA buffer.
//! - **Lazy CRC checks.** [`FrameStore::open`] checks the structure (index against data,
//!   lengths against the file), not the CRCs: a run holds tens of gigabytes and opening it
//!   must not read them all. CRCs are checked by [`FrameStore::frame_checked`] (which the
//!   replay source uses for every frame it yields), [`FrameStore::verify`] and [`recover`].

mod index;
mod reader;
mod record;
mod recover;
mod source;
mod writer;

#[cfg(test)]
mod tests;

use std::io;
use std::path::{Path, PathBuf};

pub use reader::{FrameStore, IndexState, Iter, Record};
pub use record::{
    align_up, record_len, RecordError, RecordHeader, RecordMeta, FLAG_CYCLE_TIME, FLAG_SEQUENCE,
    RECORD_ALIGN, RECORD_HEADER_LEN, RECORD_MAGIC,
};
pub use recover::{recover, BadRecord, RecoveryReport};
pub use source::FrameStoreSource;
pub use writer::{FrameStoreWriter, WRITE_BUFFER_BYTES};

/// The data file's name inside the store directory.
pub const DATA_FILE: &str = "frames.tcf";
/// The index file's name inside the store directory.
pub const INDEX_FILE: &str = "frames.idx";
/// The data file's magic.
pub const DATA_MAGIC: [u8; 8] = *b"TCFRAMES";
/// The index file's magic.
pub const INDEX_MAGIC: [u8; 8] = *b"TCFINDEX";
/// The format version this code writes and reads.
pub const FORMAT_VERSION: u16 = 1;
/// Length of the file header this code writes (data and index alike).
pub const FILE_HEADER_LEN: usize = 32;
/// Length of one index entry: the record's offset, a copy of its header, the entry's CRC and
/// 4 reserved bytes.
pub const INDEX_ENTRY_LEN: usize = 8 + RECORD_HEADER_LEN + 8;

/// Which of the two files a file header belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum FileKind {
    Data,
    Index,
}

impl FileKind {
    const fn magic(self) -> [u8; 8] {
        match self {
            FileKind::Data => DATA_MAGIC,
            FileKind::Index => INDEX_MAGIC,
        }
    }
}

/// What is wrong with a file header.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum FileHeaderError {
    /// The file is shorter than a file header.
    #[error("{len} bytes is too short for the {FILE_HEADER_LEN}-byte file header")]
    TooShort {
        /// The file's length.
        len: u64,
    },
    /// The file does not start with the expected magic.
    #[error("not a frame store file: it starts with {found:02x?}, expected {expected:?}")]
    BadMagic {
        /// The first bytes of the file.
        found: Vec<u8>,
        /// The magic expected, as text.
        expected: &'static str,
    },
    /// A format version this code does not know.
    #[error(
        "format version {version} is not supported (this reader knows version {FORMAT_VERSION})"
    )]
    UnsupportedVersion {
        /// The version in the file.
        version: u16,
    },
    /// A header length shorter than the header, not a multiple of 8, or past the file end.
    #[error("impossible header length {header_len} (file of {file_len} bytes)")]
    BadHeaderLen {
        /// The header length in the file.
        header_len: u16,
        /// The file's length.
        file_len: u64,
    },
    /// An index entry length other than 48.
    #[error("index entry length {entry_len}, expected {INDEX_ENTRY_LEN}")]
    BadEntryLen {
        /// The entry length in the file.
        entry_len: u16,
    },
}

/// A parsed file header (of either file).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
struct FileHeader {
    /// Where the records (data) or entries (index) start.
    header_len: u16,
    /// The store's id.
    store_id: u64,
}

impl FileHeader {
    /// The header this code writes.
    fn emit(kind: FileKind, store_id: u64) -> [u8; FILE_HEADER_LEN] {
        let mut b = [0u8; FILE_HEADER_LEN];
        b[0..8].copy_from_slice(&kind.magic());
        b[8..10].copy_from_slice(&FORMAT_VERSION.to_le_bytes());
        b[10..12].copy_from_slice(&(FILE_HEADER_LEN as u16).to_le_bytes());
        if kind == FileKind::Index {
            b[12..14].copy_from_slice(&(INDEX_ENTRY_LEN as u16).to_le_bytes());
        }
        b[16..24].copy_from_slice(&store_id.to_le_bytes());
        b
    }

    /// Parses the start of a whole file.
    fn parse(file: &[u8], kind: FileKind) -> Result<FileHeader, FileHeaderError> {
        let file_len = file.len() as u64;
        let Some(b) = file.get(..FILE_HEADER_LEN) else {
            // A file cut inside its magic still says what it is, so show what is there.
            if file.len() >= 8 && file[..8] != kind.magic() {
                return Err(bad_magic(file, kind));
            }
            return Err(FileHeaderError::TooShort { len: file_len });
        };
        if b[0..8] != kind.magic() {
            return Err(bad_magic(b, kind));
        }
        let version = u16::from_le_bytes([b[8], b[9]]);
        if version != FORMAT_VERSION {
            return Err(FileHeaderError::UnsupportedVersion { version });
        }
        let header_len = u16::from_le_bytes([b[10], b[11]]);
        if (header_len as usize) < FILE_HEADER_LEN
            || !(header_len as u64).is_multiple_of(RECORD_ALIGN)
            || header_len as u64 > file_len
        {
            return Err(FileHeaderError::BadHeaderLen {
                header_len,
                file_len,
            });
        }
        if kind == FileKind::Index {
            let entry_len = u16::from_le_bytes([b[12], b[13]]);
            if entry_len as usize != INDEX_ENTRY_LEN {
                return Err(FileHeaderError::BadEntryLen { entry_len });
            }
        }
        let mut id = [0u8; 8];
        id.copy_from_slice(&b[16..24]);
        Ok(FileHeader {
            header_len,
            store_id: u64::from_le_bytes(id),
        })
    }
}

/// A store id for a new store: different for every store created, so that an index is never
/// mistaken for another store's (the time and process make it unique across runs, the
/// randomly keyed hasher across stores created in one process).
fn new_store_id() -> u64 {
    use std::hash::{BuildHasher, Hasher};
    let mut h = std::collections::hash_map::RandomState::new().build_hasher();
    let now = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_nanos());
    h.write_u128(now);
    h.write_u32(std::process::id());
    h.finish()
}

fn bad_magic(b: &[u8], kind: FileKind) -> FileHeaderError {
    FileHeaderError::BadMagic {
        found: b.iter().take(8).copied().collect(),
        expected: match kind {
            FileKind::Data => "TCFRAMES",
            FileKind::Index => "TCFINDEX",
        },
    }
}

/// Why a frame store could not be created, written, read or recovered. Every variant names the
/// file; corrupt data also names the record and its byte offset.
#[derive(Debug, thiserror::Error)]
pub enum FrameStoreError {
    /// The store directory or one of its files could not be created.
    #[error("cannot create {path}: {source}")]
    Create {
        /// The directory or file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// [`FrameStoreWriter::create`] found frames already there.
    #[error(
        "refusing to overwrite the frame store {path} ({len} bytes): recover it and open it \
         for appending instead"
    )]
    AlreadyExists {
        /// The data file.
        path: PathBuf,
        /// Its length.
        len: u64,
    },
    /// A file could not be opened or its length read.
    #[error("cannot open {path}: {source}")]
    Open {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// A file could not be mapped into memory.
    #[error("cannot map {path} into memory: {source}")]
    Map {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// A file's header is not a frame store header this code can read.
    #[error("{path}: {error}")]
    FileHeader {
        /// The file.
        path: PathBuf,
        /// What is wrong.
        #[source]
        error: FileHeaderError,
    },
    /// A record is damaged (or, in [`FrameStore::verify`], differs from its index entry).
    #[error("{path}: record {record} at byte {offset}: {error}")]
    Corrupt {
        /// The data file.
        path: PathBuf,
        /// The record's index (0 = first frame).
        record: u64,
        /// The record's byte offset in the data file.
        offset: u64,
        /// What is wrong with it.
        #[source]
        error: RecordError,
    },
    /// [`FrameStoreWriter::append`] refused a frame (too long for a record).
    #[error("cannot append record {record} to {path}: {error}")]
    Refused {
        /// The data file.
        path: PathBuf,
        /// The record index the frame would have had.
        record: u64,
        /// Why.
        #[source]
        error: RecordError,
    },
    /// Writing failed (a full disk, usually: see [`FrameStoreError::is_storage_full`]).
    #[error("cannot write {what} to {path} at byte {offset}: {source}")]
    Write {
        /// The file.
        path: PathBuf,
        /// `"the file header"`, `"record N"` or `"index entries"`.
        what: String,
        /// Byte offset in the file where the write started.
        offset: u64,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// Handing buffered bytes to the kernel failed.
    #[error("cannot flush {path}: {source}")]
    Flush {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// Making a file or directory durable (fdatasync/fsync) failed.
    #[error("cannot sync {path} to disk: {source}")]
    Sync {
        /// The file or directory.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// [`recover`] could not cut the torn tail off the data file.
    #[error("cannot truncate {path} to {len} bytes: {source}")]
    Truncate {
        /// The data file.
        path: PathBuf,
        /// The length it was to be cut to.
        len: u64,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// [`recover`] could not put the rebuilt index in place.
    #[error("cannot replace {path} with {from}: {source}")]
    Replace {
        /// The temporary file written.
        from: PathBuf,
        /// The index file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
    /// [`FrameStoreWriter::open_append`] found a store that is not cleanly closed.
    #[error("{path} needs recovery before appending: {reason}")]
    NeedsRecovery {
        /// The store directory.
        path: PathBuf,
        /// What is not clean.
        reason: String,
    },
    /// A writer that failed to write refuses further frames: its data file may end in a torn
    /// record, and a frame appended after it would be lost to readers.
    #[error(
        "{path}: the writer stopped appending after an earlier write error; recover the store \
         to continue it"
    )]
    WriterFailed {
        /// The data file.
        path: PathBuf,
    },
}

impl FrameStoreError {
    /// True when the error is the file system being full (ENOSPC, or EDQUOT over quota): the
    /// recorder stops cleanly rather than retrying.
    pub fn is_storage_full(&self) -> bool {
        match self {
            FrameStoreError::Write { source, .. }
            | FrameStoreError::Flush { source, .. }
            | FrameStoreError::Sync { source, .. } => matches!(
                source.kind(),
                io::ErrorKind::StorageFull | io::ErrorKind::QuotaExceeded
            ),
            _ => false,
        }
    }
}

/// The two files of the store in `dir`.
fn paths(dir: &Path) -> (PathBuf, PathBuf) {
    (dir.join(DATA_FILE), dir.join(INDEX_FILE))
}

/// Makes a directory's entries (a created or renamed file) durable: on Linux a new file's name
/// is only safe after an fsync of its directory.
fn sync_dir(dir: &Path) -> Result<(), FrameStoreError> {
    let sync = |source| FrameStoreError::Sync {
        path: dir.to_path_buf(),
        source,
    };
    std::fs::File::open(dir)
        .map_err(sync)?
        .sync_all()
        .map_err(sync)
}

#[cfg(test)]
mod header_tests {
    use super::*;

    #[test]
    fn file_headers_round_trip_and_refuse_what_they_cannot_read() {
        for kind in [FileKind::Data, FileKind::Index] {
            let b = FileHeader::emit(kind, 0x0123_4567_89AB_CDEF);
            let want = FileHeader {
                header_len: 32,
                store_id: 0x0123_4567_89AB_CDEF,
            };
            assert_eq!(FileHeader::parse(&b, kind), Ok(want));
            assert_eq!(&b[16..24], &want.store_id.to_le_bytes());
            assert_eq!(
                FileHeader::parse(&b[..31], kind),
                Err(FileHeaderError::TooShort { len: 31 })
            );
            let mut v = b;
            v[8] = 2;
            assert_eq!(
                FileHeader::parse(&v, kind),
                Err(FileHeaderError::UnsupportedVersion { version: 2 })
            );
            let mut l = b;
            l[10] = 36;
            assert!(matches!(
                FileHeader::parse(&l, kind),
                Err(FileHeaderError::BadHeaderLen { header_len: 36, .. })
            ));
            // A longer header (a later minor addition) is skipped, once the file holds it.
            let mut long = b.to_vec();
            long[10] = 40;
            assert!(FileHeader::parse(&long, kind).is_err());
            long.resize(40, 0);
            assert_eq!(
                FileHeader::parse(&long, kind),
                Ok(FileHeader {
                    header_len: 40,
                    ..want
                })
            );
        }
        let data = FileHeader::emit(FileKind::Data, 1);
        assert_eq!(&data[..12], b"TCFRAMES\x01\x00\x20\x00");
        assert!(matches!(
            FileHeader::parse(&data, FileKind::Index),
            Err(FileHeaderError::BadMagic { .. })
        ));
        let index = FileHeader::emit(FileKind::Index, 1);
        assert_eq!(&index[..14], b"TCFINDEX\x01\x00\x20\x00\x38\x00");
        let mut e = index;
        e[12] = 40;
        assert_eq!(
            FileHeader::parse(&e, FileKind::Index),
            Err(FileHeaderError::BadEntryLen { entry_len: 40 })
        );
    }
}
