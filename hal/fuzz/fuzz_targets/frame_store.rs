//! Fuzzes the camera frame store over arbitrary files: open (index check, scan), iteration,
//! verify, replay and recover, then appending to the recovered store. No input may panic, and
//! whatever `recover` keeps must open as a clean, verified store that takes more frames.
//!
//! The first input byte picks how the rest becomes a store directory:
//! - 0: the bytes are the data file, no index;
//! - 1: a valid data file header, then the bytes as records; the second byte splits off an
//!   index file (a valid index header, then bytes) from the end;
//! - 2: frames cut from the bytes are written through the writer, then one byte of the store
//!   is flipped and the data file cut, as the input's last bytes say.
#![no_main]

use std::fs;
use std::path::{Path, PathBuf};

use hal::ladybug::Mode;
use hal::record::frame_store::{
    recover, FrameStore, FrameStoreSource, FrameStoreWriter, IndexState, RecordMeta, DATA_FILE,
    INDEX_FILE,
};
use hal::source::CameraSource;
use libfuzzer_sys::fuzz_target;

fn dir() -> PathBuf {
    // tmpfs when there is one: recovery fsyncs, which a disk makes slow.
    let base = Path::new("/dev/shm");
    let base = if base.is_dir() {
        base.to_path_buf()
    } else {
        std::env::temp_dir()
    };
    base.join(format!("hal-fuzz-frame-store-{}", std::process::id()))
}

fn header(magic: &[u8; 8], entry_len: u16) -> Vec<u8> {
    let mut h = magic.to_vec();
    h.extend_from_slice(&1u16.to_le_bytes());
    h.extend_from_slice(&32u16.to_le_bytes());
    h.extend_from_slice(&entry_len.to_le_bytes());
    h.resize(32, 0);
    h
}

fn meta(i: u8) -> RecordMeta {
    RecordMeta {
        t_host_ns: i as u64 * 1000,
        sequence: (i & 1 == 0).then_some(i as u32),
        cycle_time: None,
        mode: Mode::ALL[i as usize % 4],
        dropped: 0,
    }
}

fn build(dir: &Path, data: &[u8]) -> Option<()> {
    let (&mode, rest) = data.split_first()?;
    match mode % 3 {
        0 => fs::write(dir.join(DATA_FILE), rest).ok()?,
        1 => {
            let (&split, rest) = rest.split_first()?;
            let at = rest.len() * split as usize / 256;
            let mut d = header(b"TCFRAMES", 0);
            d.extend_from_slice(&rest[..at]);
            fs::write(dir.join(DATA_FILE), d).ok()?;
            if split & 1 == 1 {
                let mut i = header(b"TCFINDEX", 56);
                i.extend_from_slice(&rest[at..]);
                fs::write(dir.join(INDEX_FILE), i).ok()?;
            }
        }
        _ => {
            let (frames, ctl) = rest.split_last_chunk::<4>()?;
            let mut w = FrameStoreWriter::create_with_store_id(dir, 7).ok()?;
            let mut frames = frames;
            let mut i = 0u8;
            while let Some((&len, tail)) = frames.split_first() {
                let n = (len as usize).min(tail.len());
                w.append(&meta(i), &tail[..n]).ok()?;
                frames = &tail[n..];
                i = i.wrapping_add(1);
            }
            w.close().ok()?;
            let file = if ctl[0] & 1 == 0 {
                DATA_FILE
            } else {
                INDEX_FILE
            };
            let mut bytes = fs::read(dir.join(file)).ok()?;
            let len = bytes.len();
            if ctl[0] & 2 != 0 && len > 0 {
                let at = u16::from_le_bytes([ctl[1], ctl[2]]) as usize % len;
                bytes[at] ^= ctl[3] | 1;
            }
            fs::write(dir.join(file), &bytes).ok()?;
            if ctl[0] & 4 != 0 {
                let data = fs::read(dir.join(DATA_FILE)).ok()?;
                let keep = data.len() - (ctl[3] as usize).min(data.len());
                fs::write(dir.join(DATA_FILE), &data[..keep]).ok()?;
            }
        }
    }
    Some(())
}

fn check_opened(store: &FrameStore, file_len: u64) {
    let mut bytes = 0u64;
    for r in store.iter() {
        assert_eq!(r.frame.as_ptr() as usize % 8, 0, "unaligned frame");
        assert_eq!(store.frame(r.index), Some(r.frame));
        bytes += r.frame.len() as u64 + 40;
    }
    assert!(bytes <= file_len);
    assert_eq!(store.frame(store.len()), None);
    let _ = store.verify().map_err(|e| e.to_string());
}

fuzz_target!(|data: &[u8]| {
    let dir = dir();
    let _ = fs::remove_dir_all(&dir);
    if fs::create_dir_all(&dir).is_err() || build(&dir, data).is_none() {
        return;
    }
    let file_len = fs::metadata(dir.join(DATA_FILE)).map_or(0, |m| m.len());

    if let Ok(store) = FrameStore::open(&dir) {
        check_opened(&store, file_len);
        let mut src = FrameStoreSource::new(store);
        let mut buf = vec![0u8; src.max_frame_len().min(1 << 16)];
        let mut n = 0;
        while let Ok(Some(m)) = src.next_frame(&mut buf) {
            assert!(m.len <= src.max_frame_len());
            n += 1;
        }
        assert!(n + src.damaged() as usize == src.store().len());
    }

    let Ok(report) = recover(&dir) else {
        return;
    };
    let _ = report.to_string();
    let store = FrameStore::open(&dir).expect("a recovered store opens");
    assert_eq!(store.len() as u64, report.frames);
    assert_eq!(store.data_len(), report.bytes_kept);
    assert_eq!(store.index_state(), &IndexState::Complete);
    assert_eq!(store.torn_tail_bytes(), 0);
    store.verify().expect("a recovered store verifies");
    drop(store);
    assert!(recover(&dir).expect("recovers twice").was_clean());

    let mut w = FrameStoreWriter::open_append(&dir).expect("a recovered store takes frames");
    w.append(&meta(1), b"one more frame").expect("append");
    w.close().expect("close");
    let store = FrameStore::open(&dir).expect("reopens");
    assert_eq!(store.len() as u64, report.frames + 1);
    assert_eq!(store.frame(store.len() - 1), Some(&b"one more frame"[..]));
    store.verify().expect("verifies after append");
});
