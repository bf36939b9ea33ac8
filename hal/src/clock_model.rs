//! A sensor's own clock mapped onto the host timeline: one robust online model, used by the
//! acquisition daemon (published and recorded) and by fusion (sensor time with host meaning).
//!
//! Every sensor stamps its data on its own clock (the Velodyne: microseconds past the hour;
//! the Ladybug3: the IEEE-1394 cycle time, 128 s); the host stamps the same data on arrival
//! (CLOCK_MONOTONIC ns). The two are related by
//!
//! ```text
//! host arrival = offset + rate * sensor time + delay,     delay >= 0
//! ```
//!
//! with a rate of 1 + drift (tens of ppm for a crystal; 1/N in a replay at N times real time)
//! and a delay that is one-sided (delivery can be late, never early), mostly small, now and
//! then huge (a stalled host), plus rare sensor clock steps (a power cycle, a resync). So the
//! model does not fit a line through every pair, which the delays would pull up and tilt:
//!
//! - the sensor clock is *unwrapped* across its period (by the nearest turn to the previous
//!   reading, or, after a long silence, to where the host clock says the sensor should be);
//! - per fixed *block* of sensor time only the least-delayed pair is kept (the lower
//!   envelope), in a ring of the last `window_blocks` blocks: bounded memory for any run
//!   length, a window long enough (minutes) to see drift;
//! - at each block's close the line is fitted by least squares over the block minima, the
//!   minima further than a few MADs from it rejected and the line refitted, then moved down
//!   to the lowest inlier (the least-delayed pair of the window: delays only push up);
//! - a pair further than `step_s` from a valid model is an outlier, counted and left out; if
//!   such pairs persist for `reset_after_s` of host time the sensor clock has stepped (or the
//!   host's delivery changed for good), and a sensor time going backwards by more than
//!   `backward_s` is a step at once: either way the model restarts, counted.
//!
//! Per pair the work is a few float operations and no allocation; a refit (once per block,
//! O(window)) uses a scratch buffer allocated with the tracker.

use serde::{Deserialize, Serialize};

/// The Velodyne's clock wraps every hour (microseconds past the hour).
pub const VELODYNE_WRAP_S: f64 = 3600.0;
/// The IEEE-1394 cycle time wraps every 128 s.
pub const LADYBUG_WRAP_S: f64 = 128.0;

/// Consecutive outlying pairs needed (as well as `reset_after_s`) before a restart, so that
/// a single late pair after a long gap cannot restart the model.
const RESET_MIN_OUTLIERS: u32 = 3;
/// Rates a valid model may have: host seconds per sensor second from a replay at 1000x to
/// one at 1/1000 (anything else is a broken clock, not a drift).
const MIN_RATE: f64 = 1e-3;
/// See [`MIN_RATE`].
const MAX_RATE: f64 = 1e3;
/// A normal distribution's standard deviation is this many times its MAD.
const MAD_TO_SIGMA: f64 = 1.4826;

/// How a [`ClockTracker`] treats one sensor's clock.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ClockModelConfig {
    /// The sensor clock's period, seconds (`None`: it does not wrap).
    pub wrap_s: Option<f64>,
    /// Sensor seconds per block; each block keeps its least-delayed pair.
    pub block_s: f64,
    /// Blocks in the fit window (the memory bound: 16 + 8 bytes per block).
    pub window_blocks: usize,
    /// Closed blocks needed before the model is valid.
    pub min_blocks: usize,
    /// Host seconds per sensor second assumed before there is a fit.
    pub prior_rate: f64,
    /// Block minima further than this many (normal-scaled) MADs from the line are rejected.
    pub mad_k: f64,
    /// ...but never closer than this, seconds (scheduling jitter is not an outlier).
    pub inlier_floor_s: f64,
    /// A pair further than this from a valid model is an outlier, seconds.
    pub step_s: f64,
    /// Outlying pairs persisting this long (host seconds) restart the model.
    pub reset_after_s: f64,
    /// The sensor clock going backwards by more than this restarts the model, seconds.
    pub backward_s: f64,
}

impl ClockModelConfig {
    /// The Velodyne HDL-64E (3,472 data packets/s, clock in µs past the hour): half-second
    /// blocks, a 10-minute window.
    pub fn velodyne() -> ClockModelConfig {
        ClockModelConfig {
            wrap_s: Some(VELODYNE_WRAP_S),
            block_s: 0.5,
            window_blocks: 1200,
            min_blocks: 3,
            prior_rate: 1.0,
            mad_k: 4.0,
            inlier_floor_s: 0.5e-3,
            step_s: 1.0,
            reset_after_s: 1.0,
            backward_s: 1.0,
        }
    }

    /// The Ladybug3 (up to 15 frames/s, cycle time wrapping at 128 s): one-second blocks, a
    /// 10-minute window; its delivery jitter is milliseconds.
    pub fn ladybug() -> ClockModelConfig {
        ClockModelConfig {
            wrap_s: Some(LADYBUG_WRAP_S),
            block_s: 1.0,
            window_blocks: 600,
            min_blocks: 3,
            prior_rate: 1.0,
            mad_k: 4.0,
            inlier_floor_s: 2e-3,
            step_s: 1.0,
            reset_after_s: 2.0,
            backward_s: 1.0,
        }
    }

    /// The same with a window of `seconds` of sensor time (at least `min_blocks` blocks).
    pub fn with_window_s(self, seconds: f64) -> ClockModelConfig {
        let blocks = (seconds / self.block_s).ceil();
        let blocks = if blocks.is_finite() && blocks > 0.0 {
            blocks.min(1e7) as usize
        } else {
            0
        };
        ClockModelConfig {
            window_blocks: blocks.max(self.min_blocks).max(2),
            ..self
        }
    }
}

/// A snapshot of a sensor clock model: the line from unwrapped sensor seconds to host ns.
///
/// `host = host_origin_ns + (offset_s + rate * (sensor_s - sensor_origin_s)) * 1e9`: the host
/// time at which data stamped `sensor_s` would have arrived without delay.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct ClockModel {
    /// Unwrapped sensor seconds of the model's first pair (since the last restart).
    pub sensor_origin_s: f64,
    /// Host stamp of that pair, ns (CLOCK_MONOTONIC).
    pub host_origin_ns: u64,
    /// Host seconds after `host_origin_ns` at which `sensor_origin_s` arrived undelayed.
    pub offset_s: f64,
    /// Host seconds per sensor second.
    pub rate: f64,
    /// `(rate - 1) * 1e6`: the sensor clock's drift against the host's, ppm (in a replay at
    /// N times real time, the replay's speed shows here too).
    pub drift_ppm: f64,
    /// RMS of the inlier block minima above the line, seconds (the residual delay).
    pub residual_rms_s: f64,
    /// Largest of them, seconds.
    pub residual_max_s: f64,
    /// Pairs observed since the last restart.
    pub pairs: u64,
    /// Block minima the line was fitted to.
    pub blocks: u32,
    /// Block minima the fit rejected.
    pub rejected_blocks: u32,
    /// Pairs left out as outliers (too far from a valid model), since the tracker began.
    pub outliers: u64,
    /// Times the model restarted (sensor clock step or reset), since the tracker began.
    pub resets: u32,
    /// Times the line was fitted, since the tracker began.
    pub refits: u64,
    /// The line rests on at least `min_blocks` blocks: use it.
    pub valid: bool,
    /// Host stamp of the latest pair when the line was fitted, ns.
    pub fitted_host_ns: u64,
}

impl ClockModel {
    /// Host ns of unwrapped sensor seconds `sensor_s`, undelayed (`None` without a line or
    /// off the host timeline).
    pub fn host_ns(&self, sensor_s: f64) -> Option<u64> {
        if self.pairs == 0 || !self.rate.is_finite() || self.rate <= 0.0 {
            return None;
        }
        let rel_ns = (self.offset_s + self.rate * (sensor_s - self.sensor_origin_s)) * 1e9;
        if !rel_ns.is_finite() || rel_ns.abs() > 9e18 {
            return None;
        }
        let ns = self.host_origin_ns as i128 + rel_ns.round() as i128;
        u64::try_from(ns).ok()
    }

    /// Unwrapped sensor seconds of host ns `host_ns` (the inverse of [`ClockModel::host_ns`]).
    pub fn sensor_s(&self, host_ns: u64) -> Option<f64> {
        if self.pairs == 0 || !self.rate.is_finite() || self.rate <= 0.0 {
            return None;
        }
        let rel_s = (host_ns as i128 - self.host_origin_ns as i128) as f64 * 1e-9;
        Some(self.sensor_origin_s + (rel_s - self.offset_s) / self.rate)
    }

    /// The host stamp minus the model's undelayed arrival: the pair's delay, seconds.
    pub fn residual_s(&self, sensor_s: f64, host_ns: u64) -> Option<f64> {
        let undelayed = self.host_ns(sensor_s)?;
        Some((host_ns as i128 - undelayed as i128) as f64 * 1e-9)
    }
}

/// What one observation did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Observation {
    /// The sensor time, unwrapped, seconds.
    pub sensor_s: f64,
    /// The model was refitted (or restarted): a new snapshot is worth publishing.
    pub refitted: bool,
    /// The pair was left out as an outlier.
    pub outlier: bool,
}

/// One (sensor, host) pair relative to the model's origin, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct Pair {
    dx: f64,
    dy: f64,
}

/// The block being filled: its index and least-delayed pair so far.
#[derive(Debug, Clone, Copy)]
struct OpenBlock {
    index: i64,
    best: Pair,
    key: f64,
}

/// The line relative to the origin: `dy = a + b * dx`.
#[derive(Debug, Clone, Copy)]
struct Line {
    a: f64,
    b: f64,
}

/// A run of outlying pairs: the host stamp of the first and how many.
#[derive(Debug, Clone, Copy)]
struct OutlierRun {
    first_host_ns: u64,
    count: u32,
}

/// The online model of one sensor's clock: feed it every (sensor stamp, host stamp) pair.
#[derive(Debug, Clone)]
pub struct ClockTracker {
    config: ClockModelConfig,
    origin: Option<(f64, u64)>,
    last_raw_s: Option<f64>,
    turns: f64,
    last_sensor_s: f64,
    last_host_ns: u64,
    open: Option<OpenBlock>,
    /// Ring of closed block minima, oldest at `head`.
    blocks: Box<[Pair]>,
    head: usize,
    len: usize,
    /// Residuals for the median (same size as `blocks`).
    scratch: Box<[f64]>,
    line: Option<Line>,
    /// The latest pair taken (not an outlier), for the secant rate of the first blocks.
    latest: Pair,
    model: ClockModel,
    outlier_run: Option<OutlierRun>,
}

impl ClockTracker {
    /// A tracker that has seen nothing.
    pub fn new(config: ClockModelConfig) -> ClockTracker {
        let window = config.window_blocks.max(config.min_blocks).max(2);
        ClockTracker {
            config: ClockModelConfig {
                window_blocks: window,
                ..config
            },
            origin: None,
            last_raw_s: None,
            turns: 0.0,
            last_sensor_s: f64::NEG_INFINITY,
            last_host_ns: 0,
            open: None,
            blocks: vec![Pair::default(); window].into_boxed_slice(),
            head: 0,
            len: 0,
            scratch: vec![0.0; window + 1].into_boxed_slice(),
            line: None,
            latest: Pair::default(),
            model: ClockModel::default(),
            outlier_run: None,
        }
    }

    /// The configuration.
    pub fn config(&self) -> &ClockModelConfig {
        &self.config
    }

    /// The model as last fitted.
    pub fn model(&self) -> ClockModel {
        self.model
    }

    /// Closed block minima held (at most `window_blocks`).
    pub fn blocks_held(&self) -> usize {
        self.len
    }

    /// Closes the open block and refits, so the model rests on every pair so far (the end
    /// of a stream: pairs that would still have fallen into that block are then ignored).
    pub fn flush(&mut self) {
        if let Some(open) = self.open.take() {
            self.push_block(open.best);
            self.refit();
        }
    }

    /// One pair: the sensor's stamp as it reads (seconds within its period) and the host's
    /// stamp of the same datum. `None` (counted as an outlier) for a stamp that is not a
    /// finite number.
    pub fn observe(&mut self, raw_s: f64, host_ns: u64) -> Option<Observation> {
        if !raw_s.is_finite() {
            self.model.outliers += 1;
            return None;
        }
        let sensor_s = self.unwrap(raw_s, host_ns);
        Some(self.observe_unwrapped(sensor_s, host_ns))
    }

    /// One pair whose sensor stamp the caller has already unwrapped, seconds.
    pub fn observe_unwrapped(&mut self, sensor_s: f64, host_ns: u64) -> Observation {
        let mut restarted = false;
        if self.origin.is_some() && sensor_s < self.last_sensor_s - self.config.backward_s {
            self.restart();
            restarted = true;
        }
        let observation = self.add(sensor_s, host_ns);
        Observation {
            refitted: observation.refitted || restarted,
            ..observation
        }
    }

    /// Places a raw reading in its period: nearest the previous reading, or, after a silence
    /// long enough for the nearest turn to be wrong, nearest where the model puts it.
    fn unwrap(&mut self, raw_s: f64, host_ns: u64) -> f64 {
        let Some(wrap) = self.config.wrap_s.filter(|w| *w > 0.0) else {
            self.last_raw_s = Some(raw_s);
            return raw_s;
        };
        let Some(last_raw) = self.last_raw_s else {
            self.last_raw_s = Some(raw_s);
            self.turns = 0.0;
            return raw_s;
        };
        let guided = self
            .model
            .valid
            .then(|| self.model.sensor_s(host_ns))
            .flatten()
            .filter(|predicted| predicted - self.last_sensor_s > wrap / 4.0);
        let sensor_s = match guided {
            Some(predicted) => raw_s + ((predicted - raw_s) / wrap).round() * wrap,
            None => {
                let d = raw_s - last_raw;
                let turns = if d < -wrap / 2.0 {
                    self.turns + 1.0
                } else if d > wrap / 2.0 {
                    self.turns - 1.0
                } else {
                    self.turns
                };
                raw_s + turns * wrap
            }
        };
        self.turns = ((sensor_s - raw_s) / wrap).round();
        self.last_raw_s = Some(raw_s);
        sensor_s
    }

    /// Forgets the line and the blocks; the next pair is the new origin. The unwrapping
    /// goes on (unwrapped times stay on one count).
    fn restart(&mut self) {
        self.model = ClockModel {
            outliers: self.model.outliers,
            resets: self.model.resets.saturating_add(1),
            refits: self.model.refits,
            ..ClockModel::default()
        };
        self.origin = None;
        self.open = None;
        self.head = 0;
        self.len = 0;
        self.line = None;
        self.latest = Pair::default();
        self.outlier_run = None;
        self.last_sensor_s = f64::NEG_INFINITY;
    }

    fn add(&mut self, sensor_s: f64, host_ns: u64) -> Observation {
        let (x0, h0) = *self.origin.get_or_insert((sensor_s, host_ns));
        let dx = sensor_s - x0;
        let dy = (host_ns as i128 - h0 as i128) as f64 * 1e-9;
        self.model.pairs += 1;
        if self.model.valid {
            if let Some(outcome) = self.check_outlier(dx, dy, sensor_s, host_ns) {
                return outcome;
            }
        }
        self.last_sensor_s = self.last_sensor_s.max(sensor_s);
        self.last_host_ns = host_ns;
        let b = self.line.map_or(self.config.prior_rate, |l| l.b);
        let pair = Pair { dx, dy };
        self.latest = pair;
        let key = dy - b * dx;
        let index = (dx / self.config.block_s).floor() as i64;
        let early = self.len < self.config.min_blocks;
        // Until there are enough blocks the line is refitted now and then as pairs come (the
        // open block counts, and the rate that picks each block's least-delayed pair must be
        // learnt): at the 1st, 2nd, 4th, ... and every 64th pair.
        let early_refit =
            early && (self.model.pairs.is_power_of_two() || self.model.pairs.is_multiple_of(64));
        let closed = match self.open {
            None => {
                self.open = Some(OpenBlock {
                    index,
                    best: pair,
                    key,
                });
                false
            }
            Some(ref mut open) if index == open.index => {
                if key < open.key {
                    open.best = pair;
                    open.key = key;
                }
                false
            }
            Some(open) if index > open.index => {
                self.push_block(open.best);
                self.open = Some(OpenBlock {
                    index,
                    best: pair,
                    key,
                });
                true
            }
            // A pair from a block already closed (reordered by a few ms): counted only.
            Some(_) => false,
        };
        let refitted = closed || early_refit;
        if refitted {
            self.refit();
        }
        Observation {
            sensor_s,
            refitted,
            outlier: false,
        }
    }

    /// A pair far off a valid model: counted and left out; restarts the model if such pairs
    /// have persisted. `None` for a pair near the model.
    fn check_outlier(
        &mut self,
        dx: f64,
        dy: f64,
        sensor_s: f64,
        host_ns: u64,
    ) -> Option<Observation> {
        let line = self.line?;
        let residual = dy - (line.a + line.b * dx);
        if residual.abs() <= self.config.step_s {
            self.outlier_run = None;
            return None;
        }
        self.model.outliers += 1;
        let run = self.outlier_run.get_or_insert(OutlierRun {
            first_host_ns: host_ns,
            count: 0,
        });
        run.count = run.count.saturating_add(1);
        let lasted_s = host_ns.saturating_sub(run.first_host_ns) as f64 * 1e-9;
        if run.count >= RESET_MIN_OUTLIERS && lasted_s >= self.config.reset_after_s {
            self.restart();
            let first = self.add(sensor_s, host_ns);
            return Some(Observation {
                refitted: true,
                ..first
            });
        }
        Some(Observation {
            sensor_s,
            refitted: false,
            outlier: true,
        })
    }

    fn push_block(&mut self, pair: Pair) {
        let cap = self.blocks.len();
        if self.len < cap {
            self.blocks[(self.head + self.len) % cap] = pair;
            self.len += 1;
        } else {
            self.blocks[self.head] = pair;
            self.head = (self.head + 1) % cap;
        }
    }

    /// The points the line is fitted to: the closed blocks, and the open block while there
    /// are too few closed ones.
    fn points(&self) -> impl Iterator<Item = Pair> + '_ {
        let cap = self.blocks.len();
        let closed = (0..self.len).map(move |i| self.blocks[(self.head + i) % cap]);
        let open = self
            .open
            .filter(|_| self.len < self.config.min_blocks)
            .map(|o| o.best);
        closed.chain(open)
    }

    /// Least squares over the points `keep` accepts, centred; `None` for fewer than two or
    /// no spread in sensor time.
    fn least_squares(&self, keep: impl Fn(&Pair) -> bool) -> Option<Line> {
        let (mut n, mut sx, mut sy) = (0.0, 0.0, 0.0);
        for p in self.points().filter(|p| keep(p)) {
            n += 1.0;
            sx += p.dx;
            sy += p.dy;
        }
        if n < 2.0 {
            return None;
        }
        let (mx, my) = (sx / n, sy / n);
        let (mut sxx, mut sxy) = (0.0, 0.0);
        for p in self.points().filter(|p| keep(p)) {
            sxx += (p.dx - mx) * (p.dx - mx);
            sxy += (p.dx - mx) * (p.dy - my);
        }
        if sxx <= f64::EPSILON * n {
            return None;
        }
        let b = sxy / sxx;
        (b.is_finite() && b > 0.0).then_some(Line { a: my - b * mx, b })
    }

    /// Median of the first `n` scratch values (reorders them).
    fn scratch_median(&mut self, n: usize) -> f64 {
        let values = &mut self.scratch[..n];
        let mid = n / 2;
        let (_, m, _) = values.select_nth_unstable_by(mid, f64::total_cmp);
        *m
    }

    fn refit(&mut self) {
        let n_points = self.points().count();
        if n_points == 0 {
            return;
        }
        // Over less than a block of sensor time the points are too close for a slope: the
        // secant from the first pair to the latest (or the prior) serves until then.
        let (lo, hi) = self
            .points()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), p| {
                (lo.min(p.dx), hi.max(p.dx))
            });
        let secant = self.latest.dy / self.latest.dx;
        let fallback = Line {
            a: 0.0,
            b: if self.latest.dx >= self.config.block_s / 4.0 && secant > 0.0 && secant.is_finite()
            {
                secant
            } else {
                self.line.map_or(self.config.prior_rate, |l| l.b)
            },
        };
        let mut line = if hi - lo >= self.config.block_s {
            self.least_squares(|_| true).unwrap_or(fallback)
        } else {
            fallback
        };
        let mut threshold = f64::INFINITY;
        if n_points >= 4 {
            let cap = self.blocks.len();
            for i in 0..n_points {
                let p = if i < self.len {
                    self.blocks[(self.head + i) % cap]
                } else {
                    self.open.map(|o| o.best).unwrap_or_default()
                };
                self.scratch[i] = p.dy - (line.a + line.b * p.dx);
            }
            let median = self.scratch_median(n_points);
            for v in self.scratch[..n_points].iter_mut() {
                *v = (*v - median).abs();
            }
            let mad = self.scratch_median(n_points);
            threshold = (self.config.mad_k * MAD_TO_SIGMA * mad).max(self.config.inlier_floor_s);
            let first = line;
            let inlier = |p: &Pair| (p.dy - (first.a + first.b * p.dx) - median).abs() <= threshold;
            if let Some(refined) = self.least_squares(inlier) {
                line = refined;
            }
        }
        // The lower envelope: down to the least-delayed inlier.
        let inlier = |p: &Pair| (p.dy - (line.a + line.b * p.dx)).abs() <= threshold;
        let (mut lowest, mut kept) = (f64::INFINITY, 0u32);
        for p in self.points().filter(|p| inlier(p)) {
            lowest = lowest.min(p.dy - line.b * p.dx);
            kept += 1;
        }
        if kept == 0 {
            // Everything rejected (a median-centred threshold keeps at least half, but a
            // model must never be built from nothing).
            return;
        }
        let (mut sum2, mut max) = (0.0, 0.0f64);
        for p in self.points().filter(|p| inlier(p)) {
            let r = p.dy - line.b * p.dx - lowest;
            sum2 += r * r;
            max = max.max(r);
        }
        line.a = lowest;
        let Some((x0, h0)) = self.origin else { return };
        self.line = Some(line);
        let m = &mut self.model;
        m.sensor_origin_s = x0;
        m.host_origin_ns = h0;
        m.offset_s = line.a;
        m.rate = line.b;
        m.drift_ppm = (line.b - 1.0) * 1e6;
        m.residual_rms_s = (sum2 / f64::from(kept)).sqrt();
        m.residual_max_s = max;
        m.blocks = kept;
        m.rejected_blocks = (n_points as u32).saturating_sub(kept);
        m.refits += 1;
        m.valid = self.len >= self.config.min_blocks
            && kept as usize >= self.config.min_blocks
            && (MIN_RATE..=MAX_RATE).contains(&line.b);
        m.fitted_host_ns = self.last_host_ns;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// SplitMix64: deterministic noise without a dependency.
    struct Noise(u64);

    impl Noise {
        fn uniform(&mut self) -> f64 {
            self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = self.0;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            ((z ^ (z >> 31)) >> 11) as f64 / (1u64 << 53) as f64
        }

        /// Exponentially distributed, mean `mean`.
        fn exponential(&mut self, mean: f64) -> f64 {
            -mean * (1.0 - self.uniform()).ln()
        }
    }

    /// A synthetic sensor: true host arrival = host0 + offset + rate * elapsed sensor time.
    struct Synthetic {
        host0_ns: u64,
        offset_s: f64,
        rate: f64,
        sensor0_s: f64,
    }

    impl Synthetic {
        fn undelayed_ns(&self, elapsed_s: f64) -> u64 {
            let rel_ns = ((self.offset_s + self.rate * elapsed_s) * 1e9).round() as i128;
            (self.host0_ns as i128 + rel_ns) as u64
        }
    }

    const LIDAR: Synthetic = Synthetic {
        host0_ns: 5_000_000_000_000,
        offset_s: 0.123_456,
        rate: 1.0 + 40e-6,
        sensor0_s: 3590.0,
    };

    #[test]
    fn drift_and_offset_are_recovered_under_one_sided_delays_outliers_and_the_hour_wrap() {
        let mut tracker = ClockTracker::new(ClockModelConfig::velodyne());
        let mut noise = Noise(7);
        let period_s = 1.0 / 3472.0;
        let n = (120.0 / period_s) as usize;
        let mut last = f64::NEG_INFINITY;
        let mut huge = 0u64;
        for k in 0..n {
            let elapsed = k as f64 * period_s;
            // The sensor reads whole microseconds past the hour.
            let raw_us = ((LIDAR.sensor0_s + elapsed) * 1e6).round() as u64 % 3_600_000_000;
            let mut delay = noise.exponential(50e-6);
            if noise.uniform() < 0.01 {
                // A stalled host: 0.2 to 3 s late.
                delay += 0.2 + 2.8 * noise.uniform();
                huge += u64::from(delay > 1.0);
            }
            let host = LIDAR.undelayed_ns(elapsed) + (delay * 1e9) as u64;
            let o = tracker.observe(raw_us as f64 * 1e-6, host).expect("finite");
            assert!(o.sensor_s >= last, "unwrapped time went back at {k}");
            last = o.sensor_s;
        }
        let m = tracker.model();
        assert!(m.valid, "{m:?}");
        assert_eq!(m.resets, 0, "{m:?}");
        assert!(last > 3600.0 + 100.0, "the hour wrap was unwrapped: {last}");
        assert!(
            (m.drift_ppm - 40.0).abs() < 0.5,
            "drift {} ppm",
            m.drift_ppm
        );
        // Every pair more than step_s late is an outlier; some below it may be too.
        assert!(
            m.outliers >= huge * 9 / 10 && huge > 100,
            "{} of {huge}",
            m.outliers
        );
        assert!(m.residual_rms_s < 50e-6, "{m:?}");
        for elapsed in [1.0, 30.0, 60.0, 119.0] {
            let got = m.host_ns(LIDAR.sensor0_s + elapsed).expect("host");
            let want = LIDAR.undelayed_ns(elapsed);
            // Within 20 us of the undelayed arrival (the delays average 50 us).
            assert!(got.abs_diff(want) < 20_000, "at {elapsed}: {got} vs {want}");
            let back = m.sensor_s(got).expect("sensor");
            assert!((back - (LIDAR.sensor0_s + elapsed)).abs() < 1e-6);
        }
    }

    #[test]
    fn the_cycle_time_wrap_and_a_replay_rate_are_recovered() {
        let mut tracker = ClockTracker::new(ClockModelConfig::ladybug());
        let mut noise = Noise(11);
        // A replay at 4x: a quarter of a host second per camera second.
        let sensor = Synthetic {
            host0_ns: 77_000_000_000,
            offset_s: -3.5,
            rate: 0.25,
            sensor0_s: 100.0,
        };
        let mut first = None;
        let mut last = 0.0;
        for k in 0..(600 * 15) {
            let elapsed = k as f64 / 15.0;
            let raw = (sensor.sensor0_s + elapsed) % LADYBUG_WRAP_S;
            let mut delay = noise.exponential(3e-3);
            if noise.uniform() < 0.01 {
                delay += 0.05 + 0.45 * noise.uniform();
            }
            let host = sensor.undelayed_ns(elapsed) + (delay * 1e9) as u64;
            let o = tracker.observe(raw, host).expect("finite");
            first.get_or_insert(o.sensor_s);
            last = o.sensor_s;
        }
        let m = tracker.model();
        assert!(m.valid && m.resets == 0, "{m:?}");
        assert!(
            (last - first.unwrap_or(0.0) - 599.933).abs() < 0.01,
            "{last}"
        );
        assert!((m.rate / 0.25 - 1.0).abs() < 2e-6, "rate {}", m.rate);
        for elapsed in [10.0, 300.0, 590.0] {
            let got = m.host_ns(sensor.sensor0_s + elapsed).expect("host");
            let want = sensor.undelayed_ns(elapsed);
            assert!(
                got.abs_diff(want) < 1_000_000,
                "at {elapsed}: {got} vs {want}"
            );
        }
        assert!(m.residual_max_s < 5e-3, "{m:?}");
    }

    #[test]
    fn a_sensor_clock_reset_restarts_the_model() {
        let mut tracker = ClockTracker::new(ClockModelConfig::velodyne());
        let mut noise = Noise(3);
        let mut restarts = 0;
        for k in 0..40_000u64 {
            let elapsed = k as f64 * 1e-3;
            // After 20 s the sensor restarts its clock at 5 s past the hour.
            let sensor_s = if elapsed < 20.0 {
                1000.0 + elapsed
            } else {
                5.0 + (elapsed - 20.0)
            };
            let host = LIDAR.undelayed_ns(elapsed) + (noise.exponential(50e-6) * 1e9) as u64;
            let before = tracker.model().resets;
            let o = tracker.observe(sensor_s, host).expect("finite");
            if tracker.model().resets > before {
                assert!(o.refitted);
                restarts += 1;
            }
        }
        let m = tracker.model();
        assert_eq!((restarts, m.resets), (1, 1), "{m:?}");
        assert!(m.valid && (m.drift_ppm - 40.0).abs() < 5.0, "{m:?}");
        assert!(m.pairs < 20_001, "only pairs since the reset count: {m:?}");
        let got = m.host_ns(5.0 + 15.0).expect("host");
        assert!(got.abs_diff(LIDAR.undelayed_ns(35.0)) < 50_000);
    }

    #[test]
    fn a_forward_step_is_a_reset_once_it_persists() {
        let mut tracker = ClockTracker::new(ClockModelConfig::ladybug());
        for k in 0..(90 * 15) {
            let elapsed = k as f64 / 15.0;
            // After 60 s the camera's clock is 30 s ahead (a restart into another count).
            let sensor = 10.0 + elapsed + if elapsed >= 60.0 { 30.0 } else { 0.0 };
            let host = LIDAR.undelayed_ns(elapsed);
            tracker.observe(sensor % LADYBUG_WRAP_S, host);
        }
        let m = tracker.model();
        assert_eq!(m.resets, 1, "{m:?}");
        // The pairs of the first reset_after_s after the step were outliers.
        assert!(m.outliers >= 30, "{m:?}");
        assert!(m.valid, "{m:?}");
        let got = m.host_ns(10.0 + 80.0 + 30.0).expect("host");
        assert!(got.abs_diff(LIDAR.undelayed_ns(80.0)) < 10_000, "{m:?}");
    }

    #[test]
    fn a_silence_longer_than_half_the_wrap_is_unwrapped_by_the_host_clock() {
        let mut tracker = ClockTracker::new(ClockModelConfig::ladybug());
        let mut last = 0.0;
        // 30 s of frames, 100 s without any (the nearest turn would be off by 128 s), 30 s.
        for k in (0..(160 * 15)).filter(|k| !(450..1950).contains(k)) {
            let elapsed = k as f64 / 15.0;
            let o = tracker
                .observe(
                    (5.0 + elapsed) % LADYBUG_WRAP_S,
                    LIDAR.undelayed_ns(elapsed),
                )
                .expect("finite");
            last = o.sensor_s;
        }
        let m = tracker.model();
        assert_eq!((m.resets, m.outliers), (0, 0), "{m:?}");
        assert!((last - (5.0 + 2399.0 / 15.0)).abs() < 1e-6, "{last}");
        assert!((m.drift_ppm - 40.0).abs() < 1.0, "{m:?}");
    }

    #[test]
    fn memory_stays_bounded() {
        let config = ClockModelConfig::velodyne().with_window_s(25.0);
        let mut tracker = ClockTracker::new(config);
        assert_eq!(tracker.blocks.len(), 50);
        for k in 0..500_000u64 {
            let elapsed = k as f64 * 1e-3;
            tracker.observe(elapsed % 3600.0, LIDAR.undelayed_ns(elapsed));
        }
        assert_eq!(tracker.blocks_held(), 50);
        assert_eq!((tracker.blocks.len(), tracker.scratch.len()), (50, 51));
        let m = tracker.model();
        assert!(m.valid && m.blocks <= 50, "{m:?}");
    }

    #[test]
    fn before_enough_blocks_the_model_is_provisional_and_bad_stamps_are_counted() {
        let mut tracker = ClockTracker::new(ClockModelConfig::velodyne());
        assert_eq!(tracker.model().host_ns(1.0), None);
        assert_eq!(tracker.observe(f64::NAN, 1), None);
        assert_eq!(tracker.model().outliers, 1);
        for k in 0..300u64 {
            let elapsed = k as f64 * 1e-3;
            tracker.observe(elapsed, LIDAR.undelayed_ns(elapsed));
        }
        let m = tracker.model();
        assert!(!m.valid, "{m:?}");
        let got = m.host_ns(0.2).expect("a provisional answer");
        assert!(got.abs_diff(LIDAR.undelayed_ns(0.2)) < 10_000);
    }
}
