//! Writing a frame store: the recorder's and the simulator's side.

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

use super::index::entry_bytes;
use super::reader::{FrameStore, IndexState};
use super::record::{record_len, RecordMeta, RECORD_HEADER_LEN};
use super::{
    new_store_id, paths, sync_dir, FileHeader, FileKind, FrameStoreError, FILE_HEADER_LEN,
    INDEX_ENTRY_LEN,
};

/// Default size of the write buffer in front of the data file (the recorder sizes it from
/// `recording.write_buffer_bytes`, [`FrameStoreWriter::create_buffered`]). Large enough to
/// batch several JPEG frames (1-3 MB) into one write; a frame larger than the buffer (a raw
/// 12 MB mosaic) goes to the kernel directly, without a copy.
pub const WRITE_BUFFER_BYTES: usize = 8 << 20;
/// Size of the write buffer in front of the index file (1365 entries).
const INDEX_BUFFER_BYTES: usize = 64 << 10;
/// Source of the padding bytes.
const ZEROS: [u8; 8] = [0; 8];

/// The index entry of a record whose bytes may still be in the data buffer.
struct PendingEntry {
    /// Where the record ends in the data file.
    end: u64,
    bytes: [u8; INDEX_ENTRY_LEN],
}

/// Appends frames to a frame store.
///
/// Writes are buffered ([`WRITE_BUFFER_BYTES`]). [`FrameStoreWriter::flush`] hands everything
/// to the kernel, so it survives the process being killed; [`FrameStoreWriter::sync`] also
/// makes it durable against a power loss. Dropping the writer flushes (and logs a failure):
/// call [`FrameStoreWriter::sync`] or [`FrameStoreWriter::close`] to see errors.
///
/// After a write error (a full disk) the writer refuses further frames, since its data file
/// may now end in a torn record; everything before that record stays readable, and [`recover`]
/// followed by [`FrameStoreWriter::open_append`] continues the store once there is room.
///
/// [`recover`]: super::recover
pub struct FrameStoreWriter {
    data_path: PathBuf,
    index_path: PathBuf,
    data: BufWriter<File>,
    index: BufWriter<File>,
    /// Entries of records not yet known to be in the kernel, oldest first.
    pending: Vec<PendingEntry>,
    /// Length of the data file once the buffer is written.
    data_len: u64,
    /// Length of the index file once its buffer and the pending entries are written.
    index_written: u64,
    frames: u64,
    failed: bool,
}

impl std::fmt::Debug for FrameStoreWriter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("FrameStoreWriter")
            .field("data_path", &self.data_path)
            .field("frames", &self.frames)
            .field("bytes_written", &self.data_len)
            .field("failed", &self.failed)
            .finish()
    }
}

impl FrameStoreWriter {
    /// Creates a store in `dir` (creating the directory): the data file and the index, each
    /// with its file header, made durable.
    ///
    /// Refuses a directory whose data file already holds anything, so a restarted recorder
    /// never destroys a run: such a store is continued with [`super::recover`] and
    /// [`FrameStoreWriter::open_append`]. An empty data file (a creation cut short) is reused.
    pub fn create(dir: &Path) -> Result<FrameStoreWriter, FrameStoreError> {
        FrameStoreWriter::create_buffered(dir, WRITE_BUFFER_BYTES)
    }

    /// [`FrameStoreWriter::create`] with a data buffer of `buffer_bytes` (at least one byte)
    /// instead of [`WRITE_BUFFER_BYTES`].
    pub fn create_buffered(
        dir: &Path,
        buffer_bytes: usize,
    ) -> Result<FrameStoreWriter, FrameStoreError> {
        let mut writer = FrameStoreWriter::create_with_store_id(dir, new_store_id())?;
        writer.resize_buffer(buffer_bytes)?;
        Ok(writer)
    }

    /// Replaces the (empty) data buffer with one of `buffer_bytes`: only right after
    /// creation, when nothing is buffered yet.
    fn resize_buffer(&mut self, buffer_bytes: usize) -> Result<(), FrameStoreError> {
        let write_error = |source| FrameStoreError::Write {
            path: self.data_path.clone(),
            what: "the file header".to_owned(),
            offset: 0,
            source,
        };
        self.data.flush().map_err(write_error)?;
        let file = self.data.get_ref().try_clone().map_err(write_error)?;
        self.data = BufWriter::with_capacity(buffer_bytes.max(1), file);
        Ok(())
    }

    /// [`FrameStoreWriter::create`] with a given store id instead of a fresh one: the
    /// simulator derives it from its seed, so that a simulated run reproduces byte for byte.
    /// Two stores must never share an id.
    pub fn create_with_store_id(
        dir: &Path,
        store_id: u64,
    ) -> Result<FrameStoreWriter, FrameStoreError> {
        std::fs::create_dir_all(dir).map_err(|source| FrameStoreError::Create {
            path: dir.to_path_buf(),
            source,
        })?;
        let (data_path, index_path) = paths(dir);
        let create = |path: &Path| {
            let path = path.to_path_buf();
            move |source| FrameStoreError::Create { path, source }
        };
        // No truncation on open: the length check below decides, so an existing run is
        // never cut by the open itself.
        let mut data = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(false)
            .open(&data_path)
            .map_err(create(&data_path))?;
        let len = data.metadata().map_err(create(&data_path))?.len();
        if len > 0 {
            return Err(FrameStoreError::AlreadyExists {
                path: data_path,
                len,
            });
        }
        // The index is derived from the data, and the data is empty: whatever it held is void.
        let mut index = OpenOptions::new()
            .write(true)
            .create(true)
            .truncate(true)
            .open(&index_path)
            .map_err(create(&index_path))?;
        for (file, path, kind) in [
            (&mut data, &data_path, FileKind::Data),
            (&mut index, &index_path, FileKind::Index),
        ] {
            file.write_all(&FileHeader::emit(kind, store_id))
                .map_err(|source| FrameStoreError::Write {
                    path: path.clone(),
                    what: "the file header".to_owned(),
                    offset: 0,
                    source,
                })?;
            file.sync_data().map_err(|source| FrameStoreError::Sync {
                path: path.clone(),
                source,
            })?;
        }
        sync_dir(dir)?;
        if let Some(parent) = dir.parent().filter(|p| !p.as_os_str().is_empty()) {
            sync_dir(parent)?;
        }
        Ok(FrameStoreWriter::over(
            data_path,
            data,
            FILE_HEADER_LEN as u64,
            index_path,
            index,
            FILE_HEADER_LEN as u64,
            0,
        ))
    }

    /// Continues a cleanly closed or recovered store: its index describes every record and
    /// the data file ends exactly after the last one.
    ///
    /// Anything else (the recorder was killed, the disk filled) is refused with
    /// [`FrameStoreError::NeedsRecovery`]: appending after a torn record would hide every
    /// later frame from readers. Run [`super::recover`] first.
    pub fn open_append(dir: &Path) -> Result<FrameStoreWriter, FrameStoreError> {
        let (data_path, index_path) = paths(dir);
        let store = FrameStore::open(dir)?;
        let needs_recovery = |reason: String| FrameStoreError::NeedsRecovery {
            path: dir.to_path_buf(),
            reason,
        };
        if let IndexState::Partial { reason, .. } | IndexState::Rebuilt { reason } =
            store.index_state()
        {
            return Err(needs_recovery(reason.clone()));
        }
        if store.torn_tail_bytes() > 0 {
            return Err(needs_recovery(format!(
                "the data file ends in {} bytes that are not a complete record",
                store.torn_tail_bytes()
            )));
        }
        let (data_len, frames) = (store.data_len(), store.len() as u64);
        let index_len = store.index_len();
        drop(store);
        let open = |path: &Path| {
            let path = path.to_path_buf();
            move |source| FrameStoreError::Open { path, source }
        };
        // Append mode: every write lands at the end, whatever else has the file open.
        let data = OpenOptions::new()
            .append(true)
            .open(&data_path)
            .map_err(open(&data_path))?;
        let index = OpenOptions::new()
            .append(true)
            .open(&index_path)
            .map_err(open(&index_path))?;
        let now = (
            data.metadata().map_err(open(&data_path))?.len(),
            index.metadata().map_err(open(&index_path))?.len(),
        );
        if now != (data_len, index_len) {
            return Err(needs_recovery(
                "the store changed while it was being opened (another writer?)".to_owned(),
            ));
        }
        Ok(FrameStoreWriter::over(
            data_path, data, data_len, index_path, index, index_len, frames,
        ))
    }

    fn over(
        data_path: PathBuf,
        data: File,
        data_len: u64,
        index_path: PathBuf,
        index: File,
        index_len: u64,
        frames: u64,
    ) -> FrameStoreWriter {
        FrameStoreWriter {
            data_path,
            index_path,
            data: BufWriter::with_capacity(WRITE_BUFFER_BYTES, data),
            index: BufWriter::with_capacity(INDEX_BUFFER_BYTES, index),
            pending: Vec::with_capacity(64),
            data_len,
            index_written: index_len,
            frames,
            failed: false,
        }
    }

    /// Appends one frame, exactly as the camera sent it, and returns its record index (0 for
    /// the first frame of the store).
    pub fn append(&mut self, meta: &RecordMeta, frame: &[u8]) -> Result<u64, FrameStoreError> {
        if self.failed {
            return Err(FrameStoreError::WriterFailed {
                path: self.data_path.clone(),
            });
        }
        let record = self.frames;
        let offset = self.data_len;
        let header = meta
            .header_bytes(frame)
            .map_err(|error| FrameStoreError::Refused {
                path: self.data_path.clone(),
                record,
                error,
            })?;
        let len = record_len(frame.len() as u32);
        let padding = (len - RECORD_HEADER_LEN as u64 - frame.len() as u64) as usize;
        let written = self
            .data
            .write_all(&header)
            .and_then(|()| self.data.write_all(frame))
            .and_then(|()| self.data.write_all(&ZEROS[..padding]));
        if let Err(source) = written {
            self.failed = true;
            return Err(FrameStoreError::Write {
                path: self.data_path.clone(),
                what: format!("record {record}"),
                offset,
                source,
            });
        }
        self.data_len += len;
        self.frames += 1;
        self.pending.push(PendingEntry {
            end: self.data_len,
            bytes: entry_bytes(offset, &header),
        });
        self.release_entries()?;
        Ok(record)
    }

    /// Moves the entries of records that are wholly in the kernel from `pending` to the index
    /// buffer: the index may then reach the file at any time without pointing past the data.
    fn release_entries(&mut self) -> Result<(), FrameStoreError> {
        let in_kernel = self.data_len - self.data.buffer().len() as u64;
        let n = self.pending.partition_point(|e| e.end <= in_kernel);
        if n == 0 {
            return Ok(());
        }
        let offset = self.index_written;
        for e in self.pending.drain(..n) {
            if let Err(source) = self.index.write_all(&e.bytes) {
                self.failed = true;
                return Err(FrameStoreError::Write {
                    path: self.index_path.clone(),
                    what: "index entries".to_owned(),
                    offset,
                    source,
                });
            }
            self.index_written += INDEX_ENTRY_LEN as u64;
        }
        Ok(())
    }

    /// Hands every appended frame and its index entry to the kernel (data first): after this,
    /// killing the process loses nothing.
    ///
    /// Allowed after a write error too: it writes out what was completely appended before it.
    pub fn flush(&mut self) -> Result<(), FrameStoreError> {
        self.data.flush().map_err(|source| {
            self.failed = true;
            FrameStoreError::Flush {
                path: self.data_path.clone(),
                source,
            }
        })?;
        self.release_entries()?;
        self.index.flush().map_err(|source| FrameStoreError::Flush {
            path: self.index_path.clone(),
            source,
        })
    }

    /// [`FrameStoreWriter::flush`], then fdatasync of the data file, then of the index: after
    /// this, a power loss loses nothing.
    pub fn sync(&mut self) -> Result<(), FrameStoreError> {
        self.flush()?;
        for (file, path) in [
            (self.data.get_ref(), &self.data_path),
            (self.index.get_ref(), &self.index_path),
        ] {
            file.sync_data().map_err(|source| FrameStoreError::Sync {
                path: path.clone(),
                source,
            })?;
        }
        Ok(())
    }

    /// Syncs and closes the store, reporting any error that dropping would only log.
    pub fn close(mut self) -> Result<(), FrameStoreError> {
        self.sync()
    }

    /// Length of the data file with everything appended so far, buffered bytes included.
    pub fn bytes_written(&self) -> u64 {
        self.data_len
    }

    /// Frames in the store, including those appended before [`FrameStoreWriter::open_append`].
    pub fn frames(&self) -> u64 {
        self.frames
    }

    /// The data file.
    pub fn data_path(&self) -> &Path {
        &self.data_path
    }

    /// True after a write error: [`FrameStoreWriter::append`] refuses frames.
    pub fn has_failed(&self) -> bool {
        self.failed
    }
}

impl Drop for FrameStoreWriter {
    fn drop(&mut self) {
        if let Err(e) = self.flush() {
            log::warn!("frame store writer dropped with unwritten frames: {e}");
        }
    }
}

#[cfg(test)]
impl FrameStoreWriter {
    /// Points the data buffer at another file (`/dev/full` in the disk-full tests), keeping
    /// the names in error messages.
    pub(super) fn redirect_data_for_test(&mut self, file: File) {
        *self.data.get_mut() = file;
    }
}
