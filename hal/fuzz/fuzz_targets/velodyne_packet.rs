//! Any bytes through the Velodyne packet view: `new_checked` either rejects them with a typed
//! error or every accessor and `Repr::parse` must succeed without panicking, and a parsed
//! packet must emit back to the same bytes.
#![no_main]

use hal::velodyne::packet::{Packet, Repr, BLOCKS_PER_PACKET, RETURNS_PER_BLOCK};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(packet) = Packet::new_checked(data) else {
        return;
    };
    let mut sum = u64::from(packet.timestamp_us())
        + u64::from(packet.status_type())
        + u64::from(packet.status_value());
    for k in 0..BLOCKS_PER_PACKET {
        sum += u64::from(packet.azimuth_centideg(k));
        for j in 0..RETURNS_PER_BLOCK {
            sum += u64::from(packet.distance_raw(k, j)) + u64::from(packet.intensity(k, j));
        }
    }
    std::hint::black_box(sum);
    let _ = packet.looks_dual_return();
    if let Ok(repr) = Repr::parse(&packet) {
        assert_eq!(&repr.to_bytes()[..], data, "parse/emit must round-trip");
    }
});
