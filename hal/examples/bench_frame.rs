//! Ladybug3 frame hand-off cost: the zero-copy view's validation of a 12 MB FORMAT7_7 frame
//! (24 JPEG planes of ~500 kB), and validation plus the one copy into the caller's buffer that
//! a camera source makes. `scripts/bench-camera` runs it.
//!
//! Usage: cargo run --release -p hal --example bench_frame

use std::time::Instant;

use hal::ladybug::frame::{emit_frame, Frame, ImageInfo};
use hal::ladybug::SLOTS;

/// A syntactically valid baseline grayscale JPEG of `width` x `height` carrying `payload`
/// bytes of entropy-coded filler: the view checks markers and lengths, not pixels.
fn fake_jpeg(width: u16, height: u16, payload: usize) -> Vec<u8> {
    let mut j = vec![0xFF, 0xD8, 0xFF, 0xE0, 0x00, 0x10];
    j.extend_from_slice(b"JFIF\0");
    j.extend_from_slice(&[1, 1, 0, 0, 1, 0, 1, 0, 0]);
    j.extend_from_slice(&[0xFF, 0xC0, 0x00, 0x0B, 8]);
    j.extend_from_slice(&height.to_be_bytes());
    j.extend_from_slice(&width.to_be_bytes());
    j.extend_from_slice(&[1, 1, 0x11, 0]);
    j.extend_from_slice(&[0xFF, 0xDA, 0x00, 0x08, 1, 1, 0, 0, 0x3F, 0]);
    j.extend((0..payload).map(|i| (i % 251) as u8 & 0x7F));
    j.extend_from_slice(&[0xFF, 0xD9]);
    j
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let planes: Vec<Vec<u8>> = (0..SLOTS).map(|_| fake_jpeg(808, 616, 500_000)).collect();
    let refs: [&[u8]; SLOTS] = std::array::from_fn(|s| planes[s].as_slice());
    let info = ImageInfo {
        version: 2,
        sequence_id: 1,
        time_seconds: 1_700_000_000,
        ..Default::default()
    };
    let mut frame = Vec::new();
    emit_frame(0, &info, &refs, &mut frame)?;

    let n = 2000;
    let start = Instant::now();
    let mut total = 0usize;
    for _ in 0..n {
        let f = Frame::new_checked(std::hint::black_box(&frame[..]))?;
        total += f.frame_len() + f.sequence_id() as usize;
    }
    let validate_us = start.elapsed().as_secs_f64() * 1e6 / n as f64;

    let mut dst = vec![0u8; frame.len()];
    let n2 = 100;
    let start = Instant::now();
    for _ in 0..n2 {
        let f = Frame::new_checked(std::hint::black_box(&frame[..]))?;
        let len = f.frame_len();
        dst[..len].copy_from_slice(&frame[..len]);
        std::hint::black_box(&mut dst);
    }
    let handoff_ms = start.elapsed().as_secs_f64() * 1e3 / n2 as f64;
    std::hint::black_box(total);
    println!(
        "frame of {} bytes: validate {validate_us:.2} us/frame; validate + copy into the caller's buffer {handoff_ms:.3} ms/frame",
        frame.len()
    );
    Ok(())
}
