//! Whole-store tests: writer, reader, index damage, recovery at every cut, replay, full disk.

use std::fs;
use std::path::Path;

use super::index::index_entry_for_test;
use super::*;
use crate::ladybug::{CycleTime, Mode};
use crate::source::CameraSource;

/// A small deterministic generator (xorshift64*), so failures reproduce.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_F491_4F6C_DD1D)
    }

    fn below(&mut self, n: u64) -> u64 {
        self.next() % n
    }
}

fn meta(i: u32) -> RecordMeta {
    RecordMeta {
        t_host_ns: 1_767_225_600_000_000_000 + i as u64 * 66_666_667,
        sequence: (i % 3 != 2).then_some(1000 + i),
        cycle_time: (i % 4 != 1).then(|| CycleTime::from_ns(i as u64 * 66_666_667)),
        mode: Mode::ALL[i as usize % Mode::ALL.len()],
        dropped: i % 5,
    }
}

fn frame(i: u32, len: usize) -> Vec<u8> {
    (0..len)
        .map(|k| {
            (k as u32)
                .wrapping_mul(31)
                .wrapping_add(i.wrapping_mul(101)) as u8
        })
        .collect()
}

/// What a store should hold, record by record, with each record's end offset.
struct Expected {
    records: Vec<(RecordMeta, Vec<u8>)>,
    ends: Vec<u64>,
}

fn write_store(dir: &Path, sizes: &[usize]) -> Expected {
    let mut w = FrameStoreWriter::create(dir).unwrap();
    let mut records = Vec::new();
    let mut ends = Vec::new();
    for (i, &len) in sizes.iter().enumerate() {
        let (m, f) = (meta(i as u32), frame(i as u32, len));
        assert_eq!(w.append(&m, &f).unwrap(), i as u64);
        ends.push(w.bytes_written());
        records.push((m, f));
    }
    assert_eq!(w.frames(), sizes.len() as u64);
    w.close().unwrap();
    Expected { records, ends }
}

fn assert_store_holds(dir: &Path, expected: &[(RecordMeta, Vec<u8>)]) -> FrameStore {
    let store = FrameStore::open(dir).unwrap();
    assert_eq!(store.len(), expected.len());
    for (r, (m, f)) in store.iter().zip(expected) {
        assert_eq!(&r.meta, m, "record {}", r.index);
        assert_eq!(r.frame, f.as_slice(), "record {}", r.index);
        assert_eq!(store.meta(r.index), Some(*m));
        assert_eq!(
            r.frame.as_ptr() as usize % 8,
            0,
            "record {} unaligned",
            r.index
        );
    }
    assert_eq!(store.iter().len(), expected.len());
    store.verify().unwrap();
    store
}

/// A copy of the store's two files in a fresh directory.
fn copy_store(from: &Path) -> tempfile::TempDir {
    let to = tempfile::tempdir().unwrap();
    for name in [DATA_FILE, INDEX_FILE] {
        if from.join(name).exists() {
            fs::copy(from.join(name), to.path().join(name)).unwrap();
        }
    }
    to
}

fn cut(path: &Path, len: u64) {
    fs::OpenOptions::new()
        .write(true)
        .open(path)
        .unwrap()
        .set_len(len)
        .unwrap();
}

#[test]
fn many_frames_of_every_size_round_trip_byte_identical() {
    let dir = tempfile::tempdir().unwrap();
    let mut rng = Rng(7);
    let mut sizes = vec![0, 1, 7, 8, 9, 0, 1023, 3 * 4096 + 5, 12_000_000, 0, 33];
    sizes.extend((0..300).map(|_| rng.below(5000) as usize));
    sizes.push(12 * 1024 * 1024 + 3);
    let want = write_store(dir.path(), &sizes);
    let store = assert_store_holds(dir.path(), &want.records);
    assert_eq!(store.index_state(), &IndexState::Complete);
    assert_eq!(store.torn_tail_bytes(), 0);
    assert_eq!(
        store.data_len(),
        fs::metadata(dir.path().join(DATA_FILE)).unwrap().len()
    );
    assert_eq!(store.data_len(), *want.ends.last().unwrap());
    assert_eq!(store.max_frame_len(), 12 * 1024 * 1024 + 3);
    assert_eq!(store.frame(sizes.len()), None);
    assert_eq!(store.meta(sizes.len()), None);
    assert!(store.frame_checked(sizes.len()).unwrap().is_none());
    // Frames are in arrival order, so a time finds its frame by binary search.
    assert_eq!(store.first_at_or_after(0), 0);
    assert_eq!(store.first_at_or_after(meta(42).t_host_ns), 42);
    assert_eq!(store.first_at_or_after(meta(42).t_host_ns + 1), 43);
    assert_eq!(store.first_at_or_after(u64::MAX), store.len());
    // The index file is exactly a header and one entry per record.
    let index_len = fs::metadata(dir.path().join(INDEX_FILE)).unwrap().len();
    assert_eq!(index_len, 32 + 56 * sizes.len() as u64);
}

#[test]
fn an_empty_store_opens_empty() {
    let dir = tempfile::tempdir().unwrap();
    FrameStoreWriter::create(dir.path())
        .unwrap()
        .close()
        .unwrap();
    let store = assert_store_holds(dir.path(), &[]);
    assert!(store.is_empty());
    assert_eq!(store.index_state(), &IndexState::Complete);
    assert_eq!(store.data_len(), 32);
}

#[test]
fn create_refuses_a_store_with_frames_but_reuses_an_empty_file() {
    let dir = tempfile::tempdir().unwrap();
    let store_dir = dir.path().join("run").join("camera");
    write_store(&store_dir, &[10, 20]);
    let err = FrameStoreWriter::create(&store_dir).unwrap_err();
    assert!(
        matches!(err, FrameStoreError::AlreadyExists { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("frames.tcf"), "{err}");
    // Refusing left the store alone.
    assert_eq!(FrameStore::open(&store_dir).unwrap().len(), 2);
    // A creation that died before writing its header left an empty file: reused.
    fs::write(store_dir.join(DATA_FILE), b"").unwrap();
    write_store(&store_dir, &[5]);
    assert_eq!(FrameStore::open(&store_dir).unwrap().len(), 1);
}

#[test]
fn a_missing_short_or_garbage_index_is_rebuilt_from_the_data() {
    let src = tempfile::tempdir().unwrap();
    let sizes = [100, 0, 3, 4096, 17, 250, 1, 64];
    let want = write_store(src.path(), &sizes);
    let index = fs::read(src.path().join(INDEX_FILE)).unwrap();
    let other = tempfile::tempdir().unwrap();
    write_store(other.path(), &[100, 0, 3, 4095, 17]);
    let foreign = fs::read(other.path().join(INDEX_FILE)).unwrap();

    let mut garbage = vec![0u8; index.len()];
    let mut rng = Rng(99);
    garbage.iter_mut().for_each(|b| *b = rng.next() as u8);
    let e = INDEX_ENTRY_LEN;
    let mut bad_entry = index.clone();
    bad_entry[32 + 3 * e] ^= 0x08; // entry 3's offset
    let mut bad_copy = index.clone();
    bad_copy[32 + 5 * e + 8 + 10] ^= 0x01; // entry 5's copy of the host time
                                           // Entries whose CRCs are right but which chain to the wrong offsets: entry 2 claims one
                                           // more payload byte than its record has (same padded length, so the chain still holds;
                                           // only the comparison with the data can tell).
    let mut shifted = index.clone();
    shifted.truncate(32 + 3 * e);
    let last = 32 + 2 * e;
    shifted[last + 8 + 4] += 1;
    let header: [u8; RECORD_HEADER_LEN] = shifted[last + 8..last + 48].try_into().unwrap();
    let offset = u64::from_le_bytes(shifted[last..last + 8].try_into().unwrap());
    shifted[last..].copy_from_slice(&index_entry_for_test(offset, &header));

    type Damage = (&'static str, Option<Vec<u8>>, bool);
    let cases: Vec<Damage> = vec![
        ("deleted", None, true),
        ("empty", Some(Vec::new()), true),
        ("inside the header", Some(index[..10].to_vec()), true),
        ("header only", Some(index[..32].to_vec()), true),
        (
            "two entries and a torn third",
            Some(index[..32 + 2 * e + 5].to_vec()),
            false,
        ),
        (
            "all but the last entry",
            Some(index[..index.len() - e].to_vec()),
            false,
        ),
        (
            "one byte short",
            Some(index[..index.len() - 1].to_vec()),
            false,
        ),
        ("garbage", Some(garbage), true),
        ("a shifted entry", Some(bad_entry), false),
        ("another store's", Some(foreign), true),
        ("an entry's copy differs", Some(bad_copy), false),
        ("a wrong length with a right CRC", Some(shifted), true),
    ];
    for (what, bytes, from_scratch) in cases {
        let dir = copy_store(src.path());
        match &bytes {
            None => fs::remove_file(dir.path().join(INDEX_FILE)).unwrap(),
            Some(b) => fs::write(dir.path().join(INDEX_FILE), b).unwrap(),
        }
        let store = assert_store_holds(dir.path(), &want.records);
        match store.index_state() {
            IndexState::Rebuilt { .. } => assert!(from_scratch, "{what}: rebuilt"),
            IndexState::Partial { used, .. } => {
                assert!(!from_scratch, "{what}: partial");
                assert!(*used < sizes.len(), "{what}");
            }
            IndexState::Complete => panic!("{what}: damaged index taken as complete"),
        }
        // A damaged index keeps the writer off until recovery rewrites it.
        assert!(matches!(
            FrameStoreWriter::open_append(dir.path()),
            Err(FrameStoreError::NeedsRecovery { .. })
        ));
        let report = recover(dir.path()).unwrap();
        assert!(report.index_rebuilt, "{what}");
        assert_eq!(report.bytes_truncated, 0, "{what}");
        assert_eq!(
            fs::read(dir.path().join(INDEX_FILE)).unwrap(),
            index,
            "{what}"
        );
    }
}

#[test]
fn recovery_at_every_cut_inside_the_last_two_records_keeps_every_earlier_frame() {
    let src = tempfile::tempdir().unwrap();
    let sizes = [0, 5, 13, 100, 37, 64];
    let want = write_store(src.path(), &sizes);
    let data = fs::read(src.path().join(DATA_FILE)).unwrap();
    let index = fs::read(src.path().join(INDEX_FILE)).unwrap();
    let n = sizes.len();
    let first_cut = want.ends[n - 3];
    let extra = (meta(99), frame(99, 21));
    for cut_at in first_cut..=data.len() as u64 {
        let dir = tempfile::tempdir().unwrap();
        fs::write(dir.path().join(DATA_FILE), &data[..cut_at as usize]).unwrap();
        fs::write(dir.path().join(INDEX_FILE), &index).unwrap();
        let kept = want.ends.iter().filter(|&&e| e <= cut_at).count();
        let kept_bytes = if kept == 0 { 32 } else { want.ends[kept - 1] };
        let intact = &want.records[..kept];

        // Before recovery the reader already sees every complete frame and nothing else.
        let store = assert_store_holds(dir.path(), intact);
        assert_eq!(store.torn_tail_bytes(), cut_at - kept_bytes, "cut {cut_at}");
        drop(store);

        let report = recover(dir.path()).unwrap();
        assert_eq!(report.frames, kept as u64, "cut {cut_at}");
        assert_eq!(report.bytes_kept, kept_bytes, "cut {cut_at}");
        assert_eq!(report.bytes_truncated, cut_at - kept_bytes, "cut {cut_at}");
        assert_eq!(
            report.first_bad.is_some(),
            cut_at != kept_bytes,
            "cut {cut_at}"
        );
        assert_eq!(report.index_rebuilt, kept < n, "cut {cut_at}");
        let store = assert_store_holds(dir.path(), intact);
        assert_eq!(store.index_state(), &IndexState::Complete, "cut {cut_at}");
        drop(store);
        assert!(recover(dir.path()).unwrap().was_clean(), "cut {cut_at}");

        let mut w = FrameStoreWriter::open_append(dir.path()).unwrap();
        assert_eq!(w.frames(), kept as u64);
        assert_eq!(w.append(&extra.0, &extra.1).unwrap(), kept as u64);
        w.close().unwrap();
        let mut continued = intact.to_vec();
        continued.push(extra.clone());
        let store = assert_store_holds(dir.path(), &continued);
        assert_eq!(store.index_state(), &IndexState::Complete, "cut {cut_at}");
    }
}

#[test]
fn a_flipped_byte_is_caught_by_verify_recover_and_replay() {
    let src = tempfile::tempdir().unwrap();
    let sizes = [50, 60, 70, 80, 90];
    let want = write_store(src.path(), &sizes);
    // A payload byte of record 2, and the host time in record 3's header.
    let payload_byte = want.ends[1] + 40 + 33;
    let header_byte = want.ends[2] + 9;
    for (at, record) in [(payload_byte, 2u64), (header_byte, 3)] {
        let dir = copy_store(src.path());
        let mut data = fs::read(dir.path().join(DATA_FILE)).unwrap();
        data[at as usize] ^= 0x40;
        fs::write(dir.path().join(DATA_FILE), &data).unwrap();

        let store = FrameStore::open(dir.path()).unwrap();
        assert_eq!(store.len(), 5, "open does not read payloads");
        let err = store.verify().unwrap_err();
        match &err {
            FrameStoreError::Corrupt {
                record: r,
                offset,
                error: RecordError::CrcMismatch { .. },
                ..
            } => {
                assert_eq!((*r, *offset), (record, want.ends[record as usize - 1]));
            }
            other => panic!("{other}"),
        }
        assert!(
            err.to_string().contains(&format!("record {record}")),
            "{err}"
        );
        assert!(store.frame_checked(record as usize).is_err());
        assert!(store.frame_checked(record as usize - 1).is_ok());

        // Replay skips it and counts it as dropped before the next frame.
        let mut src_ = FrameStoreSource::new(store);
        let mut buf = vec![0u8; src_.max_frame_len()];
        let mut seen = Vec::new();
        while let Some(m) = src_.next_frame(&mut buf).unwrap() {
            seen.push((m.t_host_ns, m.dropped));
        }
        assert_eq!(seen.len(), 4);
        assert_eq!(src_.damaged(), 1);
        let after = record as usize + 1;
        assert_eq!(
            seen[record as usize],
            (meta(after as u32).t_host_ns, meta(after as u32).dropped + 1)
        );
        drop(src_);

        let report = recover(dir.path()).unwrap();
        assert_eq!(report.frames, record);
        let bad = report.first_bad.unwrap();
        assert_eq!(bad.record, record);
        assert!(matches!(bad.error, RecordError::CrcMismatch { .. }));
        assert!(report.to_string().contains("CRC mismatch"), "{report}");
        assert_store_holds(dir.path(), &want.records[..record as usize]);
        let mut w = FrameStoreWriter::open_append(dir.path()).unwrap();
        w.append(&meta(7), &frame(7, 7)).unwrap();
        w.close().unwrap();
        assert_eq!(
            FrameStore::open(dir.path()).unwrap().len(),
            record as usize + 1
        );
    }
}

#[test]
fn the_index_on_disk_never_points_past_the_data_on_disk() {
    // Whatever instant the writer is killed at, the files on disk are what it has handed to
    // the kernel so far: check them after every append, with frames larger and smaller than
    // the write buffer (so the data buffer drains at arbitrary points inside records), and
    // after the flushes that bring the index up to date.
    let dir = tempfile::tempdir().unwrap();
    let mut w = FrameStoreWriter::create(dir.path()).unwrap();
    let mut rng = Rng(3);
    let mut records = Vec::new();
    let mut max_indexed = 0;
    for i in 0..24u32 {
        let len = match i % 4 {
            0 => rng.below(12 << 20) as usize,
            _ => rng.below(3 << 20) as usize,
        };
        let f = frame(i, len);
        w.append(&meta(i), &f).unwrap();
        records.push((meta(i), f));

        let index = fs::read(dir.path().join(INDEX_FILE)).unwrap();
        let entries = (index.len() - 32) / INDEX_ENTRY_LEN;
        assert_eq!(
            (index.len() - 32) % INDEX_ENTRY_LEN,
            0,
            "index entries are written whole"
        );
        let store = FrameStore::open(dir.path()).unwrap();
        assert!(
            !matches!(store.index_state(), IndexState::Rebuilt { .. }) || entries == 0,
            "after frame {i}: {:?}",
            store.index_state()
        );
        assert!(
            store.len() >= entries,
            "after frame {i}: index ahead of data"
        );
        for r in store.iter() {
            assert_eq!(r.frame, records[r.index].1.as_slice());
        }
        store.verify().unwrap();
        drop(store);
        max_indexed = max_indexed.max(entries);
        if i % 5 == 4 {
            w.flush().unwrap();
            let store = FrameStore::open(dir.path()).unwrap();
            assert_eq!(store.index_state(), &IndexState::Complete);
            assert_eq!(store.len(), records.len());
        }
    }
    assert!(max_indexed >= 20, "flushes wrote the index");
    w.close().unwrap();
    assert_store_holds(dir.path(), &records);
}

#[test]
fn open_append_refuses_a_store_that_needs_recovery() {
    let dir = tempfile::tempdir().unwrap();
    let want = write_store(dir.path(), &[10, 20, 30]);
    cut(&dir.path().join(DATA_FILE), want.ends[2] - 3);
    let err = FrameStoreWriter::open_append(dir.path()).unwrap_err();
    assert!(
        matches!(err, FrameStoreError::NeedsRecovery { .. }),
        "{err}"
    );
    assert!(err.to_string().contains("recovery"), "{err}");
    let report = recover(dir.path()).unwrap();
    assert_eq!((report.frames, report.bytes_kept), (2, want.ends[1]));
    let mut w = FrameStoreWriter::open_append(dir.path()).unwrap();
    w.append(&meta(2), &frame(2, 30)).unwrap();
    drop(w); // dropping flushes
    assert_store_holds(dir.path(), &want.records);
}

#[test]
fn recover_completes_a_cut_file_header_and_refuses_other_files() {
    let dir = tempfile::tempdir().unwrap();
    fs::write(dir.path().join(DATA_FILE), &DATA_MAGIC[..5]).unwrap();
    let report = recover(dir.path()).unwrap();
    assert_eq!((report.frames, report.bytes_truncated), (0, 5));
    assert_store_holds(dir.path(), &[]);
    let mut w = FrameStoreWriter::open_append(dir.path()).unwrap();
    w.append(&meta(0), &frame(0, 9)).unwrap();
    w.close().unwrap();
    assert_store_holds(dir.path(), &[(meta(0), frame(0, 9))]);

    let other = tempfile::tempdir().unwrap();
    let not_a_store = b"PGRLADYBUGSTREAM and more bytes than a header".to_vec();
    fs::write(other.path().join(DATA_FILE), &not_a_store).unwrap();
    let err = recover(other.path()).unwrap_err();
    assert!(matches!(err, FrameStoreError::FileHeader { .. }), "{err}");
    assert_eq!(fs::read(other.path().join(DATA_FILE)).unwrap(), not_a_store);
    assert!(FrameStore::open(other.path()).is_err());
    let missing = recover(&other.path().join("nothing")).unwrap_err();
    assert!(missing.to_string().contains("frames.tcf"), "{missing}");
}

#[test]
fn replay_yields_the_frames_in_order_with_their_meta() {
    let dir = tempfile::tempdir().unwrap();
    let sizes = [1024, 0, 4000, 17, 333];
    let want = write_store(dir.path(), &sizes);
    let mut src = FrameStoreSource::open(dir.path()).unwrap();
    assert_eq!(src.max_frame_len(), 4000);
    let mut buf = vec![0u8; src.max_frame_len()];
    for (m, f) in &want.records {
        let got = src.next_frame(&mut buf).unwrap().unwrap();
        assert_eq!(got.len, f.len());
        assert_eq!(&buf[..got.len], f.as_slice());
        assert_eq!(got.t_host_ns, m.t_host_ns);
        assert_eq!(got.sequence, m.sequence);
        assert_eq!(got.cycle_time, m.cycle_time);
        assert_eq!(got.mode, m.mode);
        assert_eq!(got.dropped, m.dropped);
        assert_eq!(RecordMeta::from_camera(&got), *m);
    }
    assert!(src.next_frame(&mut buf).unwrap().is_none());
    assert_eq!(src.damaged(), 0);

    // A small buffer gets the start of the frame and the real length, as from any source.
    let mut src = FrameStoreSource::open(dir.path()).unwrap();
    let mut small = [0u8; 16];
    let got = src.next_frame(&mut small).unwrap().unwrap();
    assert!(got.is_truncated(small.len()));
    assert_eq!(&small[..], &want.records[0].1[..16]);
}

#[test]
fn a_full_disk_names_the_file_and_keeps_what_was_written() {
    let Ok(full) = fs::OpenOptions::new().write(true).open("/dev/full") else {
        eprintln!("no /dev/full: skipping the disk-full test");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let data_path = dir.path().join(DATA_FILE);
    let mut w = FrameStoreWriter::create(dir.path()).unwrap();
    for i in 0..3 {
        w.append(&meta(i), &frame(i, 1000)).unwrap();
    }
    w.sync().unwrap();
    // From here on the disk is full.
    w.redirect_data_for_test(full.try_clone().unwrap());

    // A frame larger than the buffer is written through at once: the error is immediate.
    let err = w
        .append(&meta(3), &frame(3, WRITE_BUFFER_BYTES + 1))
        .unwrap_err();
    assert!(err.is_storage_full(), "{err}");
    match &err {
        FrameStoreError::Write { path, what, .. } => {
            assert_eq!(path, &data_path);
            assert_eq!(what, "record 3");
        }
        other => panic!("{other}"),
    }
    assert!(err.to_string().contains("frames.tcf"), "{err}");
    assert!(w.has_failed());
    assert!(matches!(
        w.append(&meta(4), &frame(4, 10)),
        Err(FrameStoreError::WriterFailed { .. })
    ));
    drop(w);
    let expected: Vec<_> = (0..3).map(|i| (meta(i), frame(i, 1000))).collect();
    let store = assert_store_holds(dir.path(), &expected);
    assert_eq!(store.index_state(), &IndexState::Complete);

    // A small frame fits the buffer: the error comes with the flush that writes it.
    let dir = tempfile::tempdir().unwrap();
    let mut w = FrameStoreWriter::create(dir.path()).unwrap();
    w.append(&meta(0), &frame(0, 100)).unwrap();
    w.sync().unwrap();
    w.redirect_data_for_test(full);
    w.append(&meta(1), &frame(1, 100)).unwrap();
    let err = w.flush().unwrap_err();
    assert!(err.is_storage_full(), "{err}");
    assert!(matches!(&err, FrameStoreError::Flush { path, .. } if path.ends_with(DATA_FILE)));
    drop(w);
    assert_store_holds(dir.path(), &[(meta(0), frame(0, 100))]);
}

#[test]
fn arbitrary_bytes_as_a_data_file_never_panic() {
    // The fuzz target's property, on a few thousand inputs built around a real store.
    let src = tempfile::tempdir().unwrap();
    write_store(src.path(), &[10, 0, 33, 8]);
    let data = fs::read(src.path().join(DATA_FILE)).unwrap();
    let mut rng = Rng(11);
    let dir = tempfile::tempdir().unwrap();
    for _ in 0..2000 {
        let mut d = data.clone();
        for _ in 0..rng.below(4) + 1 {
            let at = rng.below(d.len() as u64) as usize;
            d[at] = rng.next() as u8;
        }
        d.truncate(rng.below(d.len() as u64 + 1) as usize);
        fs::write(dir.path().join(DATA_FILE), &d).unwrap();
        let _ = fs::remove_file(dir.path().join(INDEX_FILE));
        if let Ok(store) = FrameStore::open(dir.path()) {
            let bytes: usize = store.iter().map(|r| r.frame.len()).sum();
            assert!(bytes <= d.len());
            let _ = store.verify();
        }
        if let Ok(report) = recover(dir.path()) {
            let store = FrameStore::open(dir.path()).unwrap();
            assert_eq!(store.len() as u64, report.frames);
            store.verify().unwrap();
        }
    }
}
