//! Recovery after a crash: cut the data file after its last good record, rewrite the index.

use std::fmt;
use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::Path;

use memmap2::Mmap;

use super::index::{index_file_bytes, scan};
use super::record::RecordError;
use super::{
    new_store_id, paths, sync_dir, FileHeader, FileKind, FrameStoreError, DATA_MAGIC,
    FILE_HEADER_LEN,
};

/// The record where [`recover`] stopped, and why.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct BadRecord {
    /// Its record index (the number of good frames before it).
    pub record: u64,
    /// Its byte offset in the data file (where the file was cut).
    pub offset: u64,
    /// What is wrong with it.
    pub error: RecordError,
}

/// What [`recover`] did.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RecoveryReport {
    /// Good frames in the store now.
    pub frames: u64,
    /// Length of the data file now, bytes.
    pub bytes_kept: u64,
    /// Bytes cut off the end of the data file.
    pub bytes_truncated: u64,
    /// True when the index file was missing or did not match the data, and was rewritten.
    pub index_rebuilt: bool,
    /// The first torn or corrupt record, where the data file was cut; `None` when every byte
    /// was a good record.
    pub first_bad: Option<BadRecord>,
}

impl RecoveryReport {
    /// True when recovery changed nothing: the store was cleanly closed.
    pub fn was_clean(&self) -> bool {
        self.bytes_truncated == 0 && !self.index_rebuilt
    }
}

impl fmt::Display for RecoveryReport {
    /// `"kept 12 frames (3456 bytes), cut 78 bytes at record 12 (byte 3456: ...), index rebuilt"`.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "kept {} frames ({} bytes)", self.frames, self.bytes_kept)?;
        if self.bytes_truncated > 0 {
            write!(f, ", cut {} bytes", self.bytes_truncated)?;
        }
        if let Some(bad) = &self.first_bad {
            write!(
                f,
                " at record {} (byte {}: {})",
                bad.record, bad.offset, bad.error
            )?;
        }
        if self.index_rebuilt {
            f.write_str(", index rebuilt")?;
        }
        Ok(())
    }
}

/// Recovers the store in `dir` after a crash, so that [`super::FrameStoreWriter::open_append`]
/// can continue it.
///
/// Scans the data file from the start, checking every record's header and CRC, and stops at
/// the first record that is torn or corrupt (short header, bad magic, length past the end of
/// the file, CRC mismatch). The data file is cut there and made durable; the index is
/// rewritten from the scan (to a temporary file, renamed over the index, then the directory
/// synced, so a crash during recovery leaves the old index or the new one, never half of
/// one). A clean store is left untouched.
///
/// Everything after the first bad record is dropped: after a crash that is the torn last
/// record, and the data after a damaged record cannot be told apart from garbage without
/// trusting lengths the CRC just refused. A data file that does not start with a frame store
/// header is refused and not touched, unless it is shorter than a header and holds only the
/// start of one (a creation cut short), which is completed.
pub fn recover(dir: &Path) -> Result<RecoveryReport, FrameStoreError> {
    let (data_path, index_path) = paths(dir);
    let mut file = OpenOptions::new()
        .read(true)
        .write(true)
        .open(&data_path)
        .map_err(|source| FrameStoreError::Open {
            path: data_path.clone(),
            source,
        })?;
    let file_len = file
        .metadata()
        .map_err(|source| FrameStoreError::Open {
            path: data_path.clone(),
            source,
        })?
        .len();
    let sync = |path: &Path| {
        let path = path.to_path_buf();
        move |source| FrameStoreError::Sync { path, source }
    };

    // SAFETY: read-only, and dropped before the file is cut (see `reader::map`).
    let map = unsafe { Mmap::map(&file) }.map_err(|source| FrameStoreError::Map {
        path: data_path.clone(),
        source,
    })?;
    let header = match FileHeader::parse(&map, FileKind::Data) {
        Ok(h) => h,
        Err(error) => {
            let short = (file_len as usize) < FILE_HEADER_LEN;
            let n = map.len().min(DATA_MAGIC.len());
            if !(short && map[..n] == DATA_MAGIC[..n]) {
                return Err(FrameStoreError::FileHeader {
                    path: data_path,
                    error,
                });
            }
            drop(map);
            return restart_empty(&mut file, dir, file_len);
        }
    };
    let records_start = header.header_len as u64;
    let found = scan(&map, records_start, true);
    let bytes_kept = found.slots.last().map_or(records_start, |s| s.end());
    let new_index = index_file_bytes(header.store_id, &map, &found.slots);
    drop(map);
    let first_bad = found.stop.map(|(offset, error)| BadRecord {
        record: found.slots.len() as u64,
        offset,
        error,
    });

    if bytes_kept < file_len {
        log::warn!(
            "{}: cutting {} bytes after the last good record ({} frames kept): {}",
            data_path.display(),
            file_len - bytes_kept,
            found.slots.len(),
            first_bad.map_or_else(|| "no record".to_owned(), |b| b.error.to_string())
        );
        file.set_len(bytes_kept)
            .map_err(|source| FrameStoreError::Truncate {
                path: data_path.clone(),
                len: bytes_kept,
                source,
            })?;
        file.sync_data().map_err(sync(&data_path))?;
    }

    let index_rebuilt = std::fs::read(&index_path).ok().as_deref() != Some(&new_index[..]);
    if index_rebuilt {
        replace_index(dir, &index_path, &new_index)?;
    }
    Ok(RecoveryReport {
        frames: found.slots.len() as u64,
        bytes_kept,
        bytes_truncated: file_len - bytes_kept,
        index_rebuilt,
        first_bad,
    })
}

/// Writes `bytes` as the index: to a temporary file, made durable, renamed over the index, and
/// the rename made durable.
fn replace_index(dir: &Path, index_path: &Path, bytes: &[u8]) -> Result<(), FrameStoreError> {
    let tmp = index_path.with_extension("idx.tmp");
    let mut f = File::create(&tmp).map_err(|source| FrameStoreError::Create {
        path: tmp.clone(),
        source,
    })?;
    f.write_all(bytes)
        .map_err(|source| FrameStoreError::Write {
            path: tmp.clone(),
            what: "the rebuilt index".to_owned(),
            offset: 0,
            source,
        })?;
    f.sync_all().map_err(|source| FrameStoreError::Sync {
        path: tmp.clone(),
        source,
    })?;
    drop(f);
    std::fs::rename(&tmp, index_path).map_err(|source| FrameStoreError::Replace {
        from: tmp.clone(),
        path: index_path.to_path_buf(),
        source,
    })?;
    sync_dir(dir)
}

/// Completes a data file cut inside its file header: an empty store.
fn restart_empty(
    file: &mut File,
    dir: &Path,
    file_len: u64,
) -> Result<RecoveryReport, FrameStoreError> {
    let (data_path, index_path) = paths(dir);
    log::warn!(
        "{}: completing a file header cut at {file_len} bytes (an empty store)",
        data_path.display()
    );
    let write = |source| FrameStoreError::Write {
        path: data_path.clone(),
        what: "the file header".to_owned(),
        offset: 0,
        source,
    };
    file.set_len(0)
        .map_err(|source| FrameStoreError::Truncate {
            path: data_path.clone(),
            len: 0,
            source,
        })?;
    // The handle's position may be anywhere; write the header at the start.
    std::io::Seek::rewind(file).map_err(write)?;
    let store_id = new_store_id();
    file.write_all(&FileHeader::emit(FileKind::Data, store_id))
        .map_err(write)?;
    file.sync_data().map_err(|source| FrameStoreError::Sync {
        path: data_path.clone(),
        source,
    })?;
    replace_index(
        dir,
        &index_path,
        &FileHeader::emit(FileKind::Index, store_id),
    )?;
    Ok(RecoveryReport {
        frames: 0,
        bytes_kept: FILE_HEADER_LEN as u64,
        bytes_truncated: file_len,
        index_rebuilt: true,
        first_bad: None,
    })
}
