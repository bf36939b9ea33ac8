//! The LIDAR front end of the fusion process: datagrams in, one odometry step per scan out,
//! on the LIDAR's own clock.
//!
//! The fusion timeline is the Velodyne's clock (unwrapped microseconds past the hour), not
//! the host's: odometry needs the sensor's firing times anyway (deskew), and a replay at N
//! times real time compresses host time but not sensor time. Host stamps (kernel receive
//! times) are fitted onto it online, which is how camera frames, stamped by the host on
//! arrival, find their place on the LIDAR timeline (`LidarFront::sensor_us`). The fit is
//! [`crate::clock::LidarClock`] (the capture odometry's too), [`hal::clock_model`]'s model
//! (the acquisition daemon's too): the least-delayed datagram of every half second, a robust
//! line through those moved down to their lower envelope, over a two-hour window.

use hal::velodyne::packet::{MalformedCounts, Packet};
use hal::velodyne::{Calibration, CalibrationError, Model, ScanAssembler, ScanConfig};

use crate::clock::{ClockFit, LidarClock};
use crate::odometry::capture::MIN_SCAN_POINTS;
use crate::odometry::{points_from_scan, scan_end_us, Odometry, OdometryConfig, ScanOdometry};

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
    clock: LidarClock,
    /// Data packets handed in.
    pub packets: u64,
    /// Packets the decoder refused, by kind (counted and skipped).
    pub malformed: MalformedCounts,
    /// Scans too small to register.
    pub skipped_scans: u64,
    /// Sensor time of the last packet decoded, unwrapped microseconds.
    pub last_packet_us: Option<f64>,
    /// From a packet's first firing to its last, microseconds.
    packet_span_us: f64,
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
            clock: LidarClock::new(model),
            packet_span_us: model
                .timing_table_s()
                .iter()
                .flatten()
                .fold(0.0f64, |m, &t| m.max(f64::from(t)))
                * 1e6,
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
                let stamp_us = Packet::new_unchecked(payload).timestamp_us();
                self.last_packet_us = Some(self.clock.observe(stamp_us, t_host_ns));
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
        self.clock.finish();
        out
    }

    /// The host-to-sensor clock fit so far.
    pub fn clock(&self) -> ClockFit {
        self.clock.fit()
    }

    /// Host time `t_host_ns` on the LIDAR timeline, unwrapped sensor microseconds (`None`
    /// before the first packet).
    ///
    /// The clock is fitted to packets' stamps, which are their *first* firing's time, while
    /// the host receives a packet only after its last firing: the packet's span (from the
    /// model's firing table, 286 us for the HDL-64E S2) is added back, so that another
    /// sensor's host stamp (a camera frame's) lands where it happened on the LIDAR's
    /// timeline, short only by the network's own latency.
    pub fn sensor_us(&self, t_host_ns: u64) -> Option<f64> {
        Some(self.clock.sensor_us(t_host_ns)? + self.packet_span_us)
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
