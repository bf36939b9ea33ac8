//! What the sensor clock model costs per pair: `cargo run --release --example
//! clock_model_cost -p hal [-- SECONDS]`. Feeds SECONDS (default 60) of HDL-64E packets
//! (3,472 a second, exponential delays, 1 % of them a host stall) through a `ClockTracker`
//! five times and prints ns per pair, the refits included (one per half-second block, over
//! a window of up to 1,200 blocks: it fills after 10 minutes).

use std::hint::black_box;
use std::time::Instant;

use hal::clock_model::{ClockModelConfig, ClockTracker};

fn main() {
    let rate_hz = 3472.0;
    let seconds: f64 = std::env::args()
        .nth(1)
        .and_then(|a| a.parse().ok())
        .unwrap_or(60.0);
    let n = (seconds * rate_hz) as usize;
    // The pairs first, so the loop times the model alone.
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut uniform = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 11) as f64 / (1u64 << 53) as f64
    };
    let pairs: Vec<(f64, u64)> = (0..n)
        .map(|k| {
            let t = k as f64 / rate_hz;
            let mut delay = -50e-6 * (1.0 - uniform()).ln();
            if uniform() < 0.01 {
                delay += 0.2 + 2.8 * uniform();
            }
            let raw = (3590.0 + t) % 3600.0;
            let host = 1_000_000_000_000 + ((t * (1.0 + 40e-6) + delay) * 1e9) as u64;
            (raw, host)
        })
        .collect();
    for round in 0..5 {
        let mut tracker = ClockTracker::new(ClockModelConfig::velodyne());
        let t0 = Instant::now();
        let mut refits = 0u64;
        for &(raw, host) in &pairs {
            if let Some(o) = tracker.observe(black_box(raw), black_box(host)) {
                refits += u64::from(o.refitted);
            }
        }
        let dt = t0.elapsed();
        let m = tracker.model();
        println!(
            "round {round}: {:.1} ns per pair over {n} pairs ({refits} refits), drift {:.2} ppm, \
             valid {}",
            dt.as_nanos() as f64 / n as f64,
            m.drift_ppm,
            m.valid
        );
    }
}
