//! Reading a frame store: both files memory-mapped, frames handed out in place.

use std::fmt;
use std::fs::File;
use std::path::{Path, PathBuf};

use memmap2::Mmap;

use super::index::{check_index, scan, scan_one, Slot};
use super::record::{RecordError, RecordMeta};
use super::{paths, FileHeader, FileKind, FrameStoreError};

/// How the reader found the records: from the index file, or by scanning the data file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum IndexState {
    /// The index file described every record of the data file: nothing was scanned.
    Complete,
    /// The index file's first `used` entries were used and the records after them found by
    /// scanning the data file (a recorder killed before its index caught up, or a damaged
    /// index tail).
    Partial {
        /// Entries taken from the index file.
        used: usize,
        /// Why the rest was scanned.
        reason: String,
    },
    /// The index file was missing or unusable: every record was found by scanning.
    Rebuilt {
        /// Why.
        reason: String,
    },
}

/// A frame store opened for reading.
///
/// [`FrameStore::open`] checks the structure of the store: the index against the data file
/// (see [`IndexState`]), every record's extent against the file's length. So [`FrameStore::meta`]
/// and [`FrameStore::frame`] never fail for an index below [`FrameStore::len`]; they do not
/// check CRCs, [`FrameStore::frame_checked`] and [`FrameStore::verify`] do.
///
/// Bytes appended to the data file after `open` are not seen; open the store again for them.
pub struct FrameStore {
    data_path: PathBuf,
    data: Mmap,
    slots: Vec<Slot>,
    index_state: IndexState,
    index_len: u64,
    store_id: u64,
    torn_tail: Option<(u64, RecordError)>,
}

impl fmt::Debug for FrameStore {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("FrameStore")
            .field("data_path", &self.data_path)
            .field("frames", &self.slots.len())
            .field("data_len", &self.data.len())
            .field("index_state", &self.index_state)
            .field("torn_tail", &self.torn_tail)
            .finish()
    }
}

/// Maps a whole file read-only.
fn map(path: &Path) -> Result<Mmap, FrameStoreError> {
    let file = File::open(path).map_err(|source| FrameStoreError::Open {
        path: path.to_path_buf(),
        source,
    })?;
    // SAFETY: the map is only read. The recorder only ever appends to these files, which a
    // map does not see; a file shrunk while mapped (`recover` run on a store that another
    // process is reading) would make reads past the new end fault with SIGBUS, the documented
    // cost of zero-copy reading: recover a store only while nothing reads it.
    unsafe { Mmap::map(&file) }.map_err(|source| FrameStoreError::Map {
        path: path.to_path_buf(),
        source,
    })
}

impl FrameStore {
    /// Opens the store in `dir`: maps the data file and the index, and rebuilds the index in
    /// memory from the data file wherever the index file falls short (logged as a warning).
    ///
    /// A torn last record (the writer was killed) is left out and logged; the files are never
    /// modified (that is [`super::recover`]'s job). Fails only when the data file cannot be
    /// read or does not start with a frame store header.
    pub fn open(dir: &Path) -> Result<FrameStore, FrameStoreError> {
        let (data_path, index_path) = paths(dir);
        let data = map(&data_path)?;
        let header = FileHeader::parse(&data, FileKind::Data).map_err(|error| {
            FrameStoreError::FileHeader {
                path: data_path.clone(),
                error,
            }
        })?;
        let records_start = header.header_len as u64;

        let (mut slots, mut problem, index_len) = match map(&index_path) {
            Ok(index) => {
                let check = check_index(&index, header.store_id, &data, records_start);
                (check.slots, check.problem, index.len() as u64)
            }
            Err(e) => (Vec::new(), Some(format!("no usable index ({e})")), 0),
        };
        let used = slots.len();
        let from = slots.last().map_or(records_start, Slot::end);
        // Structure only: opening must not read every payload of a long run (module docs).
        let tail = scan(&data, from, false);
        if !tail.slots.is_empty() && problem.is_none() {
            problem = Some(format!(
                "the index describes {used} records, the data file holds more"
            ));
        }
        slots.extend(tail.slots);
        let index_state = match problem {
            None => IndexState::Complete,
            Some(reason) if used == 0 => IndexState::Rebuilt { reason },
            Some(reason) => IndexState::Partial { used, reason },
        };
        match &index_state {
            IndexState::Complete => {}
            IndexState::Partial { reason, .. } | IndexState::Rebuilt { reason } => {
                log::warn!(
                    "{}: {reason}; used {used} index entries and scanned the data file for \
                     the other {} records",
                    index_path.display(),
                    slots.len() - used
                );
            }
        }
        if let Some((offset, e)) = &tail.stop {
            log::warn!(
                "{}: ignoring the last {} bytes (from byte {offset}, record {}): {e}",
                data_path.display(),
                data.len() as u64 - offset,
                slots.len()
            );
        }
        Ok(FrameStore {
            data_path,
            data,
            slots,
            index_state,
            index_len,
            store_id: header.store_id,
            torn_tail: tail.stop,
        })
    }

    /// The data file.
    pub fn data_path(&self) -> &Path {
        &self.data_path
    }

    /// Frames in the store.
    pub fn len(&self) -> usize {
        self.slots.len()
    }

    /// True when the store holds no frame.
    pub fn is_empty(&self) -> bool {
        self.slots.is_empty()
    }

    /// The metadata of frame `i`, `None` past the end.
    pub fn meta(&self, i: usize) -> Option<RecordMeta> {
        self.slots.get(i).map(|s| s.meta)
    }

    /// The bytes of frame `i`, in place in the mapped file (8-byte aligned), `None` past the
    /// end. The CRC is not checked: see [`FrameStore::frame_checked`].
    pub fn frame(&self, i: usize) -> Option<&[u8]> {
        self.slots.get(i).and_then(|s| self.payload(s))
    }

    fn payload(&self, s: &Slot) -> Option<&[u8]> {
        let start = usize::try_from(s.payload_start()).ok()?;
        self.data
            .get(start..start.checked_add(s.payload_len as usize)?)
    }

    /// The bytes of frame `i` after checking its record against the index and its CRC; `Ok(None)`
    /// past the end.
    pub fn frame_checked(&self, i: usize) -> Result<Option<&[u8]>, FrameStoreError> {
        let Some(slot) = self.slots.get(i) else {
            return Ok(None);
        };
        let corrupt = |error| FrameStoreError::Corrupt {
            path: self.data_path.clone(),
            record: i as u64,
            offset: slot.offset,
            error,
        };
        let found = scan_one(&self.data, slot.offset, true).map_err(corrupt)?;
        if found != *slot {
            return Err(corrupt(RecordError::IndexMismatch));
        }
        self.payload(slot)
            .map(Some)
            .ok_or_else(|| corrupt(RecordError::IndexMismatch))
    }

    /// Checks every record against the index and its CRC (reading the whole data file);
    /// the error names the first bad record.
    pub fn verify(&self) -> Result<(), FrameStoreError> {
        for i in 0..self.slots.len() {
            self.frame_checked(i)?;
        }
        Ok(())
    }

    /// The frames in order, with their metadata (CRCs not checked).
    pub fn iter(&self) -> Iter<'_> {
        Iter {
            store: self,
            next: 0,
        }
    }

    /// How the records were found.
    pub fn index_state(&self) -> &IndexState {
        &self.index_state
    }

    /// Bytes at the end of the data file that are not a complete record (a torn last write),
    /// 0 for a cleanly closed store.
    pub fn torn_tail_bytes(&self) -> u64 {
        self.torn_tail
            .as_ref()
            .map_or(0, |(offset, _)| self.data.len() as u64 - offset)
    }

    /// The store's id, from the data file's header.
    pub fn store_id(&self) -> u64 {
        self.store_id
    }

    /// Length of the data file, bytes.
    pub fn data_len(&self) -> u64 {
        self.data.len() as u64
    }

    /// Length of the index file, bytes (0 when missing).
    pub(super) fn index_len(&self) -> u64 {
        self.index_len
    }

    /// The longest frame in the store, bytes.
    pub fn max_frame_len(&self) -> usize {
        self.slots
            .iter()
            .map(|s| s.payload_len as usize)
            .max()
            .unwrap_or(0)
    }

    /// Index of the first frame that arrived at or after `t_host_ns` (`len()` if none did),
    /// by binary search: frames are appended in arrival order.
    pub fn first_at_or_after(&self, t_host_ns: u64) -> usize {
        self.slots.partition_point(|s| s.meta.t_host_ns < t_host_ns)
    }
}

/// One frame of a store: its metadata and its bytes in place.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Record<'a> {
    /// The record index (0 = first frame).
    pub index: usize,
    /// The frame's metadata.
    pub meta: RecordMeta,
    /// The frame's bytes, exactly as the camera sent them.
    pub frame: &'a [u8],
}

/// The frames of a [`FrameStore`], in order.
#[derive(Debug, Clone)]
pub struct Iter<'a> {
    store: &'a FrameStore,
    next: usize,
}

impl<'a> Iterator for Iter<'a> {
    type Item = Record<'a>;

    fn next(&mut self) -> Option<Record<'a>> {
        let index = self.next;
        let slot = self.store.slots.get(index)?;
        self.next += 1;
        Some(Record {
            index,
            meta: slot.meta,
            frame: self.store.payload(slot).unwrap_or_default(),
        })
    }

    fn size_hint(&self) -> (usize, Option<usize>) {
        let n = self.store.slots.len().saturating_sub(self.next);
        (n, Some(n))
    }
}

impl ExactSizeIterator for Iter<'_> {}

impl<'a> IntoIterator for &'a FrameStore {
    type Item = Record<'a>;
    type IntoIter = Iter<'a>;

    fn into_iter(self) -> Iter<'a> {
        self.iter()
    }
}
