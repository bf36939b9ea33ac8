//! When a camera frame was really exposed, from its own stamps.
//!
//! A frame's host stamp is taken on delivery, which a busy host can delay by tens of
//! milliseconds (a replayed frame the same); at walking speed 50 ms is 5 cm. The Ladybug's
//! embedded IEEE-1394 cycle-time stamp is taken by the camera, on the bus clock, which the
//! host adapter keeps locked to the host: host arrival = offset + rate * cycle time +
//! delivery delay, with the delay never negative. That is the model of
//! [`hal::clock_model`] (the one the acquisition daemon publishes too): the cycle time
//! unwrapped across its 128 s, the least-delayed frame of every second kept, a robust line
//! through those, moved down to their lower envelope. Frames without a cycle-time stamp keep
//! their host stamp.
//!
//! Fusion fits it itself from the frames it receives (a replayed run has no daemon's model,
//! and the fit is cheap); its window covers two hours, so the final tags of any run rest on
//! every second of it.

use hal::clock_model::{ClockModelConfig, ClockTracker};

use crate::clock::WINDOW_S;

/// The model: host arrival of an unwrapped cycle time.
#[derive(Debug, Clone)]
pub struct CameraClock {
    tracker: ClockTracker,
}

impl Default for CameraClock {
    fn default() -> Self {
        CameraClock {
            tracker: ClockTracker::new(ClockModelConfig::ladybug().with_window_s(WINDOW_S)),
        }
    }
}

impl CameraClock {
    /// Adds a frame's cycle time (seconds within the 128 s cycle) and host stamp; returns the
    /// unwrapped cycle time, seconds (the stamp itself if it is not a number).
    pub fn observe(&mut self, cycle_s: f64, host_ns: u64) -> f64 {
        self.tracker
            .observe(cycle_s, host_ns)
            .map_or(cycle_s, |o| o.sensor_s)
    }

    /// Fits the model to every frame so far (the end of a run calls it once, so the final
    /// tags use all frames).
    pub fn refit(&mut self) {
        self.tracker.flush();
    }

    /// The undelayed host time (ns) of a frame with unwrapped cycle time `x`, by the model as
    /// last fitted: of whatever host time it was fed (fusion feeds the arrival less the
    /// frame's bus transfer, `FusionRun::frame`).
    pub fn arrival_ns(&self, x: f64) -> Option<u64> {
        self.tracker.model().host_ns(x).filter(|&ns| ns > 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The cycle-time period, seconds.
    const WRAP_S: f64 = hal::clock_model::LADYBUG_WRAP_S;

    #[test]
    fn late_stamps_do_not_move_the_model_and_the_wrap_is_unwrapped() {
        let mut c = CameraClock::default();
        let mut xs = Vec::new();
        for k in 0..2000u64 {
            let t = 100.0 + k as f64 * 0.1; // true arrival, host seconds
            let cycle = (t + 17.3) % WRAP_S;
            // Every 50th frame delivered 80 ms late.
            let late = if k % 50 == 7 { 0.08 } else { 0.0 };
            xs.push((c.observe(cycle, ((t + late) * 1e9) as u64), t));
        }
        c.refit();
        for (x, t) in xs.iter().step_by(37) {
            let got = c.arrival_ns(*x).expect("model") as f64 * 1e-9;
            // 0.1 ms: far below a frame period, far above the stamps' rounding.
            assert!((got - t).abs() < 1e-4, "{got} vs {t}");
        }
    }
}
