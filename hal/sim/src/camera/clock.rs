//! When the simulated Ladybug3 takes its frames, and what its frames say about time.
//!
//! Three clocks are involved, as on the cart:
//! - The camera's own crystal paces the frames. It runs slightly fast relative to the LIDAR
//!   (the thesis saw this with both set to 10 fps): frame k is exposed when the camera clock,
//!   `tau(t) = (1 + drift) t + offset`, reads `tau_0 + k / rate`. The image-info block's
//!   seconds/microseconds are this clock's reading (set from the host when the head powers
//!   up, then free-running), and the sequence id counts its frames since power-up.
//! - The IEEE-1394 bus clock stamps each frame (the FRAME_INFO cycle-time quadlet). The host
//!   adapter is the cycle master and the host reads it with `dc1394_read_cycle_timer`, so it
//!   is locked to the host: bus time = host time + `bus_offset`, modulo 128 s.
//! - The host receives the frame once it has crossed the bus: exposure + transfer time.

use serde::{Deserialize, Serialize};

use hal::ladybug::CycleTime;

/// Camera timing of a simulated run.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraClockConfig {
    /// Nominal frame rate, frames per second of the camera's clock.
    pub frame_rate_hz: f64,
    /// Camera clock minus run time at run time 0, seconds.
    pub offset_s: f64,
    /// Rate error of the camera clock, parts per million (positive = runs fast, more frames
    /// per true second than nominal).
    pub drift_ppm: f64,
    /// Bus (cycle-time) clock minus host run time, seconds.
    pub bus_offset_s: f64,
    /// Sequence id of the first frame of the run (frames since the head powered up).
    pub first_sequence: u32,
    /// Fixed part of the delay from exposure to host arrival, seconds (readout and driver).
    pub readout_s: f64,
    /// IEEE-1394b payload rate the frame bytes cross the bus at, bytes per second.
    pub bus_bytes_per_s: f64,
}

impl Default for CameraClockConfig {
    fn default() -> Self {
        CameraClockConfig {
            frame_rate_hz: 10.0,
            offset_s: 0.0437,
            // The thesis's camera ran about one frame ahead over 7 minutes: 1 / 4200 frames.
            drift_ppm: 240.0,
            bus_offset_s: 17.3,
            first_sequence: 52_117,
            readout_s: 0.004,
            // S800 isochronous payload, ~80 % of 100 MB/s.
            bus_bytes_per_s: 80e6,
        }
    }
}

/// The frame schedule and stamps of [`CameraClockConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraClock {
    config: CameraClockConfig,
    /// Camera-clock reading of frame 0, seconds.
    tau0_s: f64,
}

impl CameraClock {
    /// The schedule starting with the first frame at or after run time 0.
    pub fn new(config: CameraClockConfig) -> CameraClock {
        let period = 1.0 / config.frame_rate_hz;
        // tau(0) = offset; the first whole frame period at or after it.
        let tau0_s = (config.offset_s / period).ceil() * period;
        CameraClock { config, tau0_s }
    }

    /// The settings.
    pub fn config(&self) -> &CameraClockConfig {
        &self.config
    }

    /// Camera-clock reading at run time `t_s`.
    pub fn camera_time_s(&self, t_s: f64) -> f64 {
        (1.0 + self.config.drift_ppm * 1e-6) * t_s + self.config.offset_s
    }

    /// Camera-clock reading at which frame `k` is exposed.
    pub fn frame_camera_time_s(&self, k: u64) -> f64 {
        self.tau0_s + k as f64 / self.config.frame_rate_hz
    }

    /// Run time at which frame `k` is exposed.
    pub fn exposure_s(&self, k: u64) -> f64 {
        (self.frame_camera_time_s(k) - self.config.offset_s) / (1.0 + self.config.drift_ppm * 1e-6)
    }

    /// Frames exposed at run times below `end_s`.
    pub fn frames_before(&self, end_s: f64) -> u64 {
        let tau = self.camera_time_s(end_s);
        let n = ((tau - self.tau0_s) * self.config.frame_rate_hz).ceil();
        if n > 0.0 {
            n as u64
        } else {
            0
        }
    }

    /// The cycle-time stamp the bus gives a frame exposed at run time `t_s`.
    pub fn cycle_time(&self, t_s: f64) -> CycleTime {
        let bus_s = (t_s + self.config.bus_offset_s).max(0.0);
        CycleTime::from_ns((bus_s * 1e9).round() as u64)
    }

    /// Sequence id of frame `k`.
    pub fn sequence(&self, k: u64) -> u32 {
        self.config.first_sequence.wrapping_add(k as u32)
    }

    /// Run time at which the host has received frame `k` of `frame_len` bytes.
    pub fn arrival_s(&self, k: u64, frame_len: usize) -> f64 {
        self.exposure_s(k) + self.config.readout_s + frame_len as f64 / self.config.bus_bytes_per_s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_fast_camera_takes_more_frames_than_nominal() {
        let clock = CameraClock::new(CameraClockConfig::default());
        let nominal = 420.0 * 10.0;
        let n = clock.frames_before(420.0) as f64;
        // 240 ppm of 4200 frames is one frame more (the thesis's one-frame error).
        assert!((n - nominal - 1.0).abs() <= 1.0, "{n}");
        let t0 = clock.exposure_s(0);
        assert!((0.0..0.1).contains(&t0), "{t0}");
        let period = clock.exposure_s(1001) - clock.exposure_s(1000);
        assert!(period < 0.1 && period > 0.1 * (1.0 - 300e-6), "{period}");
    }

    #[test]
    fn stamps_follow_the_bus_clock_and_wrap() {
        let clock = CameraClock::new(CameraClockConfig::default());
        let a = clock.cycle_time(1.0);
        let b = clock.cycle_time(1.1);
        // 0.1 s, to the stamp's resolution (1/3072 of a 125 us cycle, ~41 ns).
        assert!(
            (b.since(a) as i64 - 100_000_000).abs() < 100,
            "{}",
            b.since(a)
        );
        let wrapped = clock.cycle_time(128.0 - 17.3 + 0.5);
        assert_eq!(wrapped.seconds(), 0);
        assert_eq!(clock.sequence(3), 52_120);
    }
}
