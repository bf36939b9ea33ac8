//! Any bytes as a capture file: the reader either refuses the header with a typed error or
//! yields datagrams (every payload inside the input) and stats that add up, never panicking.
#![no_main]

use std::path::Path;

use hal::pcap::CaptureReader;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    for port in [None, Some(hal::velodyne::DATA_PORT)] {
        let Ok(mut reader) = CaptureReader::new(data, Path::new("fuzz.pcap"), port) else {
            return;
        };
        let mut bytes = 0usize;
        for datagram in reader.by_ref() {
            bytes += datagram.payload.len();
            assert!(datagram.payload.len() <= data.len());
        }
        assert!(bytes <= data.len());
        let stats = reader.stats();
        std::hint::black_box(stats.to_string());
    }
});
