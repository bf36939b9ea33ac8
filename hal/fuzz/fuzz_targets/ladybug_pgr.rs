//! Fuzzes the .pgr stream reader: header, key index and frame walking (with resync) over
//! arbitrary bytes. No input may panic, hang or allocate beyond the input's size.
#![no_main]

use std::io::Cursor;

use hal::ladybug::pgr::PgrReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(mut reader) = PgrReader::new(Cursor::new(data), "fuzz.pgr") else {
        return;
    };
    let mut buf = Vec::new();
    for _ in 0..256 {
        match reader.read_frame(&mut buf) {
            Ok(Some(info)) => assert!(info.len == buf.len() && info.offset < data.len() as u64),
            Ok(None) => break,
            Err(e) => {
                let _ = (e.kind(), e.to_string());
                if !e.is_frame_error() {
                    break;
                }
            }
        }
    }
});
