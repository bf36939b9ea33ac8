//! When a camera frame was really exposed, from its own stamps.
//!
//! A frame's host stamp is taken on delivery, which a busy host can delay by tens of
//! milliseconds (a replayed frame the same); at walking speed 50 ms is 5 cm. The Ladybug's
//! embedded IEEE-1394 cycle-time stamp is taken by the camera, on the bus clock, which the
//! host adapter keeps locked to the host: host arrival = offset + rate * cycle time +
//! delivery delay, with the delay never negative. So the rate comes from a least-squares line
//! over all frames, and the offset from the *lower envelope* (the least-delayed frame), which
//! one-sided delays cannot pull. Frames without a cycle-time stamp keep their host stamp.
//!
//! Acquisition does not yet publish per-sensor clock models (issue 5), so fusion fits this
//! one itself from the frames it receives.

/// The cycle-time counter wraps every 128 s.
const WRAP_S: f64 = 128.0;

/// The model: host arrival seconds of an unwrapped cycle time.
#[derive(Debug, Clone, Default)]
pub struct CameraClock {
    last_raw_s: Option<f64>,
    turns: f64,
    origin: Option<(f64, f64)>,
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    /// (cycle, host) pairs relative to the origin, for the lower envelope.
    pairs: Vec<(f64, f64)>,
    /// The fitted (offset, rate), relative to the origin: refitted on a schedule (see
    /// [`CameraClock::observe`]), so asking for a frame's arrival is O(1), not a pass over
    /// every frame so far (which an hour-long run would make quadratic).
    model: Option<(f64, f64)>,
}

/// Every this many frames the model is refitted (and at every frame before that many).
const REFIT_EVERY: usize = 64;

impl CameraClock {
    /// Adds a frame's cycle time (seconds within the 128 s cycle) and host stamp; returns the
    /// unwrapped cycle time, seconds.
    pub fn observe(&mut self, cycle_s: f64, host_ns: u64) -> f64 {
        if let Some(last) = self.last_raw_s {
            if cycle_s + WRAP_S / 2.0 < last {
                self.turns += 1.0;
            }
        }
        self.last_raw_s = Some(cycle_s);
        let x = cycle_s + self.turns * WRAP_S;
        let host_s = host_ns as f64 * 1e-9;
        let (x0, y0) = *self.origin.get_or_insert((x, host_s));
        let (dx, dy) = (x - x0, host_s - y0);
        self.n += 1.0;
        self.sx += dx;
        self.sy += dy;
        self.sxx += dx * dx;
        self.sxy += dx * dy;
        self.pairs.push((dx, dy));
        if self.pairs.len() <= REFIT_EVERY || self.pairs.len().is_multiple_of(REFIT_EVERY) {
            self.refit();
        }
        x
    }

    /// Fits the model to every frame so far (the end of a run calls it once more, so the
    /// final tags use all frames).
    pub fn refit(&mut self) {
        self.model = self.origin.map(|_| self.fit());
    }

    /// Host seconds per cycle-time second (1 on the cart, 1/speed in a replay).
    fn rate(&self) -> f64 {
        let vx = self.sxx - self.sx * self.sx / self.n;
        if self.n < 2.0 || vx <= 1e-6 {
            return 1.0;
        }
        (self.sxy - self.sx * self.sy / self.n) / vx
    }

    /// The undelayed host arrival time (ns) of a frame with unwrapped cycle time `x`, by the
    /// model as last fitted.
    pub fn arrival_ns(&self, x: f64) -> Option<u64> {
        let (x0, y0) = self.origin?;
        let (a, b) = self.model?;
        let host_s = y0 + a + b * (x - x0);
        (host_s.is_finite() && host_s > 0.0).then(|| (host_s * 1e9).round() as u64)
    }

    /// (offset, rate). Pass 1: the line through everything, moved down to the lower
    /// envelope. Pass 2: the line through the frames within INLIER_S of that envelope only
    /// (late frames would tilt it), moved down to their envelope.
    fn fit(&self) -> (f64, f64) {
        let b0 = self.rate();
        let a0 = self.envelope(b0, |_| true);
        let inlier = |(dx, dy): &(f64, f64)| dy - b0 * dx - a0 < INLIER_S;
        let (mut n, mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0, 0.0);
        for p in self.pairs.iter().filter(|p| inlier(p)) {
            n += 1.0;
            sx += p.0;
            sy += p.1;
            sxx += p.0 * p.0;
            sxy += p.0 * p.1;
        }
        let vx = sxx - sx * sx / n;
        let b = if n >= 2.0 && vx > 1e-6 {
            (sxy - sx * sy / n) / vx
        } else {
            b0
        };
        (self.envelope(b, inlier), b)
    }

    fn envelope(&self, b: f64, keep: impl Fn(&(f64, f64)) -> bool) -> f64 {
        self.pairs
            .iter()
            .filter(|p| keep(p))
            .map(|(dx, dy)| dy - b * dx)
            .fold(f64::INFINITY, f64::min)
    }
}

/// Frames delivered within this of the envelope count as undelayed (scheduling jitter).
const INLIER_S: f64 = 0.002;

#[cfg(test)]
mod tests {
    use super::*;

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
