//! The sensors' clocks on the host timeline, as fusion fits them: one window for every fit,
//! and the LIDAR's clock as the line the fusion process and the capture odometry both use.
//!
//! Both sensors stamp their data on their own clocks, the host on arrival; the model that
//! maps one onto the other is [`hal::clock_model`]'s (the acquisition daemon's too): the
//! least-delayed pair of every block, a robust line through those, moved down to their lower
//! envelope, because a delivery delay is never negative and a line through every pair would
//! be pulled up and tilted by the late ones. Fusion fits its own (a recorded run has no
//! daemon's model, and the fit is cheap) over [`WINDOW_S`], longer than any run, so the
//! final fit rests on every second of it.
//!
//! The LIDAR's fit lives here rather than in the fusion process's LIDAR front end because
//! the odometry of a bare capture (`truthcart odometry`, [`crate::odometry::capture`]) puts
//! its poses on the host timeline the same way: one rule for the stamps a LIDAR datagram
//! gets, and [`ClockFit::from_model`] the one conversion to the line they work with.

use hal::clock_model::{ClockModel, ClockModelConfig, ClockTracker};
use hal::velodyne::{Model, SensorClockUnwrapper, BLOCKS_PER_PACKET, RETURNS_PER_BLOCK};

/// Sensor time a clock fit spans, seconds: two hours, longer than any run (both sensors'
/// fits, in the fusion process and in the capture odometry).
pub const WINDOW_S: f64 = 2.0 * 3600.0;

/// A line from unwrapped sensor time to host time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClockFit {
    /// Host seconds at sensor time `sensor_origin_us`.
    pub host_origin_s: f64,
    /// The sensor time the line is anchored at (the model's first pair), unwrapped
    /// microseconds.
    pub sensor_origin_us: f64,
    /// Host seconds per sensor second (1 + drift; 1/N in a replay at N times real time).
    pub rate: f64,
    /// RMS of the fit's block minima above the line, seconds: the delay left after the
    /// least-delayed pairs ([`ClockModel::residual_rms_s`]).
    pub residual_rms_s: f64,
}

impl ClockFit {
    /// The line of a clock model (the default, all zero, before the model has a pair).
    pub fn from_model(model: &ClockModel) -> ClockFit {
        if model.pairs == 0 {
            return ClockFit::default();
        }
        ClockFit {
            host_origin_s: model.host_origin_ns as f64 * 1e-9 + model.offset_s,
            sensor_origin_us: model.sensor_origin_s * 1e6,
            rate: model.rate,
            residual_rms_s: model.residual_rms_s,
        }
    }

    /// Host seconds of an unwrapped sensor time.
    pub fn host_s(&self, sensor_us: f64) -> f64 {
        self.host_origin_s + self.rate * (sensor_us - self.sensor_origin_us) * 1e-6
    }

    /// The unwrapped sensor time of host seconds `host_s` (the inverse of [`ClockFit::host_s`]).
    pub fn sensor_us(&self, host_s: f64) -> f64 {
        let rate = if self.rate > 0.0 { self.rate } else { 1.0 };
        self.sensor_origin_us + (host_s - self.host_origin_s) / rate * 1e6
    }
}

/// A Velodyne's clock on the host timeline, from its data packets' stamps and their host
/// receive stamps.
#[derive(Debug, Clone)]
pub struct LidarClock {
    unwrapper: SensorClockUnwrapper,
    tracker: ClockTracker,
    fit: ClockFit,
    /// A packet's last firing after its stamp, microseconds: the host stamps a datagram
    /// when its last firing has been sent.
    last_firing_us: f64,
}

impl LidarClock {
    /// The clock of a LIDAR of `model`, with nothing seen.
    pub fn new(model: Model) -> LidarClock {
        LidarClock {
            unwrapper: SensorClockUnwrapper::new(),
            tracker: ClockTracker::new(ClockModelConfig::velodyne().with_window_s(WINDOW_S)),
            fit: ClockFit::default(),
            last_firing_us: model.firing_offset_us(BLOCKS_PER_PACKET - 1, RETURNS_PER_BLOCK - 1),
        }
    }

    /// One data packet: its stamp (microseconds past the hour) and its datagram's host
    /// receive stamp, ns. Returns the stamp unwrapped, microseconds (the scans' timeline).
    pub fn observe(&mut self, stamp_us: u32, t_host_ns: u64) -> f64 {
        let t_us = self.unwrapper.unwrap_us(stamp_us) as f64;
        let sensor_s = (t_us + self.last_firing_us) * 1e-6;
        if self.tracker.observe_unwrapped(sensor_s, t_host_ns).refitted {
            self.fit = ClockFit::from_model(&self.tracker.model());
        }
        t_us
    }

    /// The end of the stream: the line fitted to every packet so far.
    pub fn finish(&mut self) {
        self.tracker.flush();
        self.fit = ClockFit::from_model(&self.tracker.model());
    }

    /// The line as last fitted.
    pub fn fit(&self) -> ClockFit {
        self.fit
    }

    /// Host time `t_host_ns` on the LIDAR timeline, unwrapped sensor microseconds (`None`
    /// before the first packet).
    pub fn sensor_us(&self, t_host_ns: u64) -> Option<f64> {
        if self.tracker.model().pairs == 0 {
            return None;
        }
        Some(self.fit.sensor_us(t_host_ns as f64 * 1e-9))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::velodyne::packet::MICROS_PER_HOUR;

    /// An HDL-64E data packet's spacing, microseconds.
    const PACKET_US: f64 = 288.0;
    const HOST0_NS: u64 = 1_767_225_600_000_000_000;
    /// 100 s before the top of the hour (the unwrapped timeline counts from that hour).
    const SENSOR0_US: f64 = 3_500_000_000.0;

    /// Host seconds of packet `i` by a host clock at `rate`, undelayed.
    fn host_s(i: u32, rate: f64) -> f64 {
        HOST0_NS as f64 * 1e-9 + f64::from(i) * PACKET_US * 1e-6 * rate
    }

    /// Feeds `n` packets whose host stamps run at `rate` and are `delay_ns(i)` late.
    fn clock(n: u32, rate: f64, delay_ns: impl Fn(u32) -> f64) -> LidarClock {
        let mut c = LidarClock::new(Model::Hdl64eS2);
        for i in 0..n {
            let sensor_us = SENSOR0_US + f64::from(i) * PACKET_US;
            let stamp = (sensor_us as u64 % u64::from(MICROS_PER_HOUR)) as u32;
            let rel_ns = f64::from(i) * PACKET_US * 1e3 * rate + delay_ns(i);
            assert_eq!(c.observe(stamp, HOST0_NS + rel_ns as u64), sensor_us);
        }
        c.finish();
        c
    }

    /// Where the line puts packet `i` (the line is in firing time: a packet's stamp plus
    /// its last firing), host seconds.
    fn fitted_s(c: &LidarClock, i: u32) -> f64 {
        c.fit()
            .host_s(SENSOR0_US + f64::from(i) * PACKET_US + c.last_firing_us)
    }

    #[test]
    fn the_lidar_clock_recovers_offset_and_drift_across_the_hour() {
        let rate = 1.0 + 20e-6;
        // 120 s of packets, crossing the top of the hour.
        let n = 416_666;
        let c = clock(n, rate, |_| 0.0);
        assert!((c.fit().rate - rate).abs() < 1e-9, "{:?}", c.fit());
        for i in [0, n / 2, n - 1] {
            let (got, want) = (fitted_s(&c, i), host_s(i, rate));
            // A microsecond: far below a packet's spacing, above f64 seconds' resolution.
            assert!((got - want).abs() < 1e-6, "packet {i}: {got} vs {want}");
            let unwrapped_us = SENSOR0_US + f64::from(i) * PACKET_US + c.last_firing_us;
            let back = c.fit().sensor_us(got);
            assert!(
                (back - unwrapped_us).abs() < 1.0,
                "{back} vs {unwrapped_us}"
            );
        }
    }

    #[test]
    fn late_deliveries_do_not_pull_the_lidar_clock_up() {
        // Every datagram 0.1 to 0.4 ms late and every 100th 30 ms late (a busy host): the
        // line lies on the least-delayed ones, 0.1 ms late, where a least-squares line
        // through every pair would lie 0.55 ms late.
        let delay_ns = |i: u32| {
            let busy = if i.is_multiple_of(100) { 30e6 } else { 0.0 };
            100e3 + f64::from(i * 7919 % 300) * 1e3 + busy
        };
        let n = 3472 * 30;
        let c = clock(n, 1.0, delay_ns);
        for i in [3472, n - 1] {
            let late_s = fitted_s(&c, i) - host_s(i, 1.0);
            assert!(
                (late_s - 0.1e-3).abs() < 5e-6,
                "packet {i}: {late_s} s late"
            );
        }
    }

    #[test]
    fn no_packet_no_lidar_time() {
        let mut c = LidarClock::new(Model::Hdl64eS2);
        assert_eq!(c.sensor_us(HOST0_NS), None);
        assert_eq!(c.fit(), ClockFit::default());
        c.finish();
        assert_eq!(c.sensor_us(HOST0_NS), None);
        assert_eq!(c.observe(42, HOST0_NS), 42.0);
        assert!(c.sensor_us(HOST0_NS).is_some());
    }
}
