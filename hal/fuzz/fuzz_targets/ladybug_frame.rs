//! Fuzzes the Ladybug3 JPEG frame view, its Repr round trip, the mode detection of frame
//! files and the JPEG header probe: no input may panic, and whatever validates must re-emit
//! to the same meaning.
#![no_main]

use hal::ladybug::frame::{Frame, Repr};
use hal::ladybug::{frame_file, jpeg, SLOTS};
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    match Frame::new_checked(data) {
        Ok(frame) => {
            let _ = frame.frame_len();
            for slot in 0..SLOTS {
                let _ = frame.plane_at(slot);
            }
            let _ = frame.probe_planes(Some((808, 616)));
            if let Ok(repr) = Repr::parse(&frame) {
                let mut copy = data.to_vec();
                repr.emit(&mut Frame::new_unchecked(&mut copy[..]));
                let again = Frame::new_checked(&copy[..]).map(|f| Repr::parse(&f));
                assert!(
                    matches!(again, Ok(Ok(r)) if r == repr),
                    "emit/parse round trip"
                );
            }
        }
        Err(e) => {
            let _ = (e.kind(), e.to_string());
        }
    }
    let _ = frame_file::detect_mode(data);
    let _ = jpeg::probe(data);
});
