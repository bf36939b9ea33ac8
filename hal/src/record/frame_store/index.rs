//! The index: one entry per record (its offset, a copy of its header, a CRC), how an index
//! file is checked against the data file, and how the data file is scanned when the index
//! falls short.

use super::record::{record_len, RecordError, RecordHeader, RecordMeta, RECORD_HEADER_LEN};
use super::{FileHeader, FileKind, INDEX_ENTRY_LEN};

/// Where one record is and what it says: an index entry, parsed.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Slot {
    /// Byte offset of the record header in the data file.
    pub offset: u64,
    /// Payload length, bytes.
    pub payload_len: u32,
    /// The record's stored CRC.
    pub crc: u32,
    /// The record's metadata.
    pub meta: RecordMeta,
}

impl Slot {
    /// The slot of the record whose header is `header`, at `offset`.
    pub fn parse<T: AsRef<[u8]>>(
        offset: u64,
        header: &RecordHeader<T>,
    ) -> Result<Slot, RecordError> {
        let meta = RecordMeta::parse(header)?;
        Ok(Slot {
            offset,
            payload_len: header.payload_len(),
            crc: header.crc(),
            meta,
        })
    }

    /// Offset of the first payload byte.
    pub fn payload_start(&self) -> u64 {
        self.offset + RECORD_HEADER_LEN as u64
    }

    /// Offset just past the record's padding: where the next record starts.
    pub fn end(&self) -> u64 {
        self.offset + record_len(self.payload_len)
    }

    /// True when the data file holds exactly this record at this slot's offset (header only;
    /// the CRC is not recomputed).
    pub fn matches(&self, data: &[u8]) -> bool {
        let Some(bytes) = usize::try_from(self.offset)
            .ok()
            .and_then(|o| data.get(o..))
        else {
            return false;
        };
        RecordHeader::new_checked(bytes)
            .and_then(|h| Slot::parse(self.offset, &h))
            .is_ok_and(|s| s == *self)
    }
}

/// Bytes of an entry its CRC covers: the offset and the header copy.
const ENTRY_CRC_COVERED: usize = 8 + RECORD_HEADER_LEN;

/// The index entry of the record at `offset` whose header is `header`.
pub(super) fn entry_bytes(offset: u64, header: &[u8; RECORD_HEADER_LEN]) -> [u8; INDEX_ENTRY_LEN] {
    let mut e = [0u8; INDEX_ENTRY_LEN];
    e[..8].copy_from_slice(&offset.to_le_bytes());
    e[8..ENTRY_CRC_COVERED].copy_from_slice(header);
    let crc = crc32fast::hash(&e[..ENTRY_CRC_COVERED]);
    e[ENTRY_CRC_COVERED..ENTRY_CRC_COVERED + 4].copy_from_slice(&crc.to_le_bytes());
    e
}

/// Parses one index entry (exactly [`INDEX_ENTRY_LEN`] bytes), checking its CRC.
fn parse_entry(e: &[u8]) -> Result<Slot, RecordError> {
    let Some(e) = e.first_chunk::<INDEX_ENTRY_LEN>() else {
        return Err(RecordError::Truncated {
            need: INDEX_ENTRY_LEN,
            have: e.len(),
        });
    };
    let (covered, tail) = e.split_at(ENTRY_CRC_COVERED);
    let (crc, reserved) = tail.split_at(4);
    let stored = u32::from_le_bytes([crc[0], crc[1], crc[2], crc[3]]);
    let computed = crc32fast::hash(covered);
    if stored != computed {
        return Err(RecordError::CrcMismatch { stored, computed });
    }
    if reserved.iter().any(|&b| b != 0) {
        return Err(RecordError::NotZero {
            field: "reserved bytes",
        });
    }
    let (offset, header) = covered.split_at(8);
    let mut o = [0u8; 8];
    o.copy_from_slice(offset);
    Slot::parse(u64::from_le_bytes(o), &RecordHeader::new_checked(header)?)
}

/// The whole index file of store `store_id` describing `slots`, whose record headers are in
/// `data`.
pub(super) fn index_file_bytes(store_id: u64, data: &[u8], slots: &[Slot]) -> Vec<u8> {
    let mut out = Vec::with_capacity(super::FILE_HEADER_LEN + slots.len() * INDEX_ENTRY_LEN);
    out.extend_from_slice(&FileHeader::emit(FileKind::Index, store_id));
    for s in slots {
        // Slots come from a scan of `data`, so their headers are there; copy them verbatim.
        let header = usize::try_from(s.offset)
            .ok()
            .and_then(|o| data.get(o..))
            .and_then(|h| h.first_chunk::<RECORD_HEADER_LEN>());
        if let Some(h) = header {
            out.extend_from_slice(&entry_bytes(s.offset, h));
        }
    }
    out
}

/// What an index file says about a data file.
#[derive(Debug)]
pub(super) struct IndexCheck {
    /// The entries that agree with the data file, a prefix of the index's.
    pub slots: Vec<Slot>,
    /// Why the index stopped being usable before its end, if it did.
    pub problem: Option<String>,
}

/// Checks an index file against the data file `data` (of store `store_id`) whose records
/// start at `records_start`.
///
/// The index must carry the data file's store id, and every entry its CRC, a valid header
/// copy, the offset where the previous record ends, and an end within the data file. Only the
/// first and the last entry are compared with the record headers in the data file: that
/// touches two pages however long the run, and it catches an index written before a power
/// loss that kept the index but not all of the data.
pub(super) fn check_index(
    index: &[u8],
    store_id: u64,
    data: &[u8],
    records_start: u64,
) -> IndexCheck {
    let unusable = |problem: String| IndexCheck {
        slots: Vec::new(),
        problem: Some(problem),
    };
    let header = match FileHeader::parse(index, FileKind::Index) {
        Ok(h) => h,
        Err(e) => return unusable(format!("unusable index header: {e}")),
    };
    if header.store_id != store_id {
        return unusable(format!(
            "the index belongs to another store (id {:#018x}, the data file's is {store_id:#018x})",
            header.store_id
        ));
    }
    let body = index.get(header.header_len as usize..).unwrap_or_default();
    let data_len = data.len() as u64;
    let mut slots = Vec::with_capacity(body.len() / INDEX_ENTRY_LEN);
    let mut expected = records_start;
    let mut problem = None;
    for (k, e) in body.chunks(INDEX_ENTRY_LEN).enumerate() {
        if e.len() < INDEX_ENTRY_LEN {
            problem = Some(format!("the index ends inside entry {k}"));
            break;
        }
        let slot = match parse_entry(e) {
            Ok(s) => s,
            Err(err) => {
                problem = Some(format!("index entry {k}: {err}"));
                break;
            }
        };
        if slot.offset != expected {
            problem = Some(format!(
                "index entry {k} points at byte {}, but record {k} starts at byte {expected}",
                slot.offset
            ));
            break;
        }
        if slot.end() > data_len {
            problem = Some(format!(
                "index entry {k} reaches byte {}, past the end of the data ({data_len} bytes)",
                slot.end()
            ));
            break;
        }
        expected = slot.end();
        slots.push(slot);
    }
    let ends_agree = match (slots.first(), slots.last()) {
        (Some(first), Some(last)) => first.matches(data) && last.matches(data),
        _ => true,
    };
    if !ends_agree {
        return unusable("the index does not match the records in the data file".to_owned());
    }
    IndexCheck { slots, problem }
}

/// The records a scan of the data file found, and where and why it stopped early.
#[derive(Debug)]
pub(super) struct Scan {
    /// The records found, in order.
    pub slots: Vec<Slot>,
    /// Offset of the first byte that is not a complete record, and what is wrong there; `None`
    /// when the scan reached the end of the file exactly.
    pub stop: Option<(u64, RecordError)>,
}

/// Scans `data` for records from byte `from` (a record boundary) to the end, checking every
/// header and, with `check_crc`, every payload's CRC.
pub(super) fn scan(data: &[u8], from: u64, check_crc: bool) -> Scan {
    let data_len = data.len() as u64;
    let mut slots = Vec::new();
    let mut offset = from;
    let stop = loop {
        if offset >= data_len {
            break None;
        }
        match scan_one(data, offset, check_crc) {
            Ok(slot) => {
                offset = slot.end();
                slots.push(slot);
            }
            Err(e) => break Some((offset, e)),
        }
    };
    Scan { slots, stop }
}

/// Checks the record at `offset` of `data`, its payload's CRC too with `check_crc`.
pub(super) fn scan_one(data: &[u8], offset: u64, check_crc: bool) -> Result<Slot, RecordError> {
    let data_len = data.len() as u64;
    let rest = usize::try_from(offset)
        .ok()
        .and_then(|o| data.get(o..))
        .unwrap_or_default();
    let header = RecordHeader::new_checked(rest)?;
    let slot = Slot::parse(offset, &header)?;
    if slot.end() > data_len {
        return Err(RecordError::PastEnd {
            payload_len: slot.payload_len,
            end: slot.end(),
            file_len: data_len,
        });
    }
    if check_crc {
        let payload = rest
            .get(RECORD_HEADER_LEN..RECORD_HEADER_LEN + slot.payload_len as usize)
            .unwrap_or_default();
        header.check_crc(payload)?;
    }
    Ok(slot)
}

/// [`entry_bytes`] for the whole-store tests, which forge entries.
#[cfg(test)]
pub(super) fn index_entry_for_test(
    offset: u64,
    header: &[u8; RECORD_HEADER_LEN],
) -> [u8; INDEX_ENTRY_LEN] {
    entry_bytes(offset, header)
}
