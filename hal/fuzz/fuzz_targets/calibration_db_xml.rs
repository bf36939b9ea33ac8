//! Any text as a vendor db.xml: a calibration or a typed error naming where, never a panic.
#![no_main]

use hal::velodyne::Calibration;
use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    if let Ok(text) = std::str::from_utf8(data) {
        match Calibration::from_db_xml_str(text) {
            Ok(calibration) => {
                std::hint::black_box(calibration.validate().is_ok());
            }
            Err(e) => {
                std::hint::black_box(e.to_string());
            }
        }
    }
});
