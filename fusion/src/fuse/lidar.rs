//! The LIDAR front end of the fusion process: datagrams in, one odometry step per scan out,
//! on the LIDAR's own clock.
//!
//! The fusion timeline is the Velodyne's clock (unwrapped microseconds past the hour), not
//! the host's: odometry needs the sensor's firing times anyway (deskew), and a replay at N
//! times real time compresses host time but not sensor time. Host stamps (kernel receive
//! times) are fitted onto it online, which is how camera frames, stamped by the host on
//! arrival, find their place on the LIDAR timeline (`LidarFront::sensor_us`). The fit is
//! [`hal::clock_model`]'s (the acquisition daemon's model too): the least-delayed datagram
//! of every half second, a robust line through those moved down to their lower envelope,
//! over a two-hour window.

use hal::velodyne::packet::{MalformedCounts, Packet};
use hal::velodyne::{
    Calibration, CalibrationError, Model, ScanAssembler, ScanConfig, SensorClockUnwrapper,
    BLOCKS_PER_PACKET, RETURNS_PER_BLOCK,
};

use hal::clock_model::{ClockModel, ClockModelConfig, ClockTracker};

use crate::odometry::capture::{ClockFit, MIN_SCAN_POINTS};
use crate::odometry::{points_from_scan, scan_end_us, Odometry, OdometryConfig, ScanOdometry};

/// Sensor time the clock fit spans, seconds: longer than any run.
const WINDOW_S: f64 = 2.0 * 3600.0;

/// The clock model as the line fusion works with (sensor microseconds to host seconds).
fn clock_fit(model: &ClockModel) -> ClockFit {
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

/// A scan's odometry on the LIDAR timeline.
#[derive(Debug, Clone, Copy)]
pub struct ScanStep {
    /// End of the scan (its reference time), unwrapped sensor microseconds.
    pub t_us: f64,
    /// The odometry's answer (pose in the odometry frame, motion from the last scan).
    pub odometry: ScanOdometry,
    /// The scan was cut short or broken by missing data.
    pub partial: bool,
    /// Gaps inside the scan (lost packets).
    pub gaps: usize,
}

/// Datagrams to scans to odometry.
pub struct LidarFront {
    assembler: ScanAssembler,
    odometry: Odometry,
    unwrapper: SensorClockUnwrapper,
    tracker: ClockTracker,
    fit: ClockFit,
    last_firing_us: f64,
    /// Data packets handed in.
    pub packets: u64,
    /// Packets the decoder refused, by kind (counted and skipped).
    pub malformed: MalformedCounts,
    /// Scans too small to register.
    pub skipped_scans: u64,
    /// Sensor time of the last packet decoded, unwrapped microseconds.
    pub last_packet_us: Option<f64>,
}

impl LidarFront {
    /// A front end for an HDL-64E S2 with `calibration`.
    pub fn new(
        calibration: &Calibration,
        config: OdometryConfig,
    ) -> Result<Self, CalibrationError> {
        let model = Model::Hdl64eS2;
        Ok(LidarFront {
            assembler: ScanAssembler::new(model, calibration, ScanConfig::default())?,
            odometry: Odometry::new(config),
            unwrapper: SensorClockUnwrapper::new(),
            tracker: ClockTracker::new(ClockModelConfig::velodyne().with_window_s(WINDOW_S)),
            fit: ClockFit::default(),
            last_firing_us: model.firing_offset_us(BLOCKS_PER_PACKET - 1, RETURNS_PER_BLOCK - 1),
            packets: 0,
            malformed: MalformedCounts::default(),
            skipped_scans: 0,
            last_packet_us: None,
        })
    }

    /// One received datagram (payload and host receive stamp); the scan it completes, if any,
    /// registered.
    pub fn datagram(&mut self, t_host_ns: u64, payload: &[u8]) -> Option<ScanStep> {
        self.packets += 1;
        match self.assembler.push_bytes(payload) {
            Ok(scan) => {
                // push_bytes validated the packet, so the unchecked view is in bounds.
                let t_us = self
                    .unwrapper
                    .unwrap_us(Packet::new_unchecked(payload).timestamp_us())
                    as f64;
                // The host stamps a datagram when its last firing has been sent.
                let sensor_s = (t_us + self.last_firing_us) * 1e-6;
                if self.tracker.observe_unwrapped(sensor_s, t_host_ns).refitted {
                    self.fit = clock_fit(&self.tracker.model());
                }
                self.last_packet_us = Some(t_us);
                scan.and_then(|s| self.register(s))
            }
            Err(e) => {
                self.malformed.add(e.kind());
                None
            }
        }
    }

    /// The last, partial scan at the end of the stream.
    pub fn finish(&mut self) -> Vec<ScanStep> {
        let mut out = Vec::new();
        while let Some(scan) = self.assembler.finish() {
            out.extend(self.register(scan));
        }
        self.tracker.flush();
        self.fit = clock_fit(&self.tracker.model());
        out
    }

    /// The host-to-sensor clock fit so far.
    pub fn clock(&self) -> ClockFit {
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

    fn register(&mut self, scan: hal::velodyne::Scan) -> Option<ScanStep> {
        let step = if scan.points.len() < MIN_SCAN_POINTS {
            self.skipped_scans += 1;
            None
        } else {
            let t_us = scan_end_us(&scan);
            let points = points_from_scan(&scan);
            let odometry = self.odometry.register(t_us * 1e-6, &points);
            Some(ScanStep {
                t_us,
                odometry,
                partial: scan.partial,
                gaps: scan.gaps.len(),
            })
        };
        self.assembler.recycle(scan.points);
        step
    }
}
