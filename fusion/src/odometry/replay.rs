//! Odometry over a recorded capture: pcap in, one pose per scan on the host timeline out.
//!
//! Scans carry the sensor's own clock (unwrapped microseconds past the hour); the capture's
//! record times are the host's receive times. The offline replay maps one onto the other
//! with a least-squares line over every packet (offset and rate), so the poses land on the
//! same host timeline as everything else in the run directory. The host stamp is the
//! receive time of a packet's last firing, so the mapping includes the network latency (a
//! constant ~0.15 ms: 0.15 mm at walking speed).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hal::pcap::{PcapFile, PcapReadError};
use hal::velodyne::packet::{MalformedCounts, Packet};
use hal::velodyne::{
    Calibration, CalibrationError, Model, ScanAssembler, ScanConfig, SensorClockUnwrapper,
    BLOCKS_PER_PACKET, DATA_PORT, RETURNS_PER_BLOCK,
};
use thiserror::Error;

use super::trajectory::StampedPose;
use super::{points_from_scan, scan_end_us, Odometry, OdometryConfig, ScanOdometry};

/// Why a capture could not be replayed.
#[derive(Debug, Error)]
pub enum ReplayError {
    /// The capture could not be read.
    #[error(transparent)]
    Pcap(#[from] PcapReadError),
    /// The calibration does not fit the model.
    #[error(transparent)]
    Calibration(#[from] CalibrationError),
    /// No data packet in the capture.
    #[error("{0}: no Velodyne data packets")]
    Empty(PathBuf),
}

/// A least-squares line from sensor time to host time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct ClockFit {
    /// Host seconds at sensor time `sensor_origin_us`.
    pub host_origin_s: f64,
    /// Sensor time of the first packet, unwrapped microseconds.
    pub sensor_origin_us: f64,
    /// Host seconds per sensor second (1 + drift).
    pub rate: f64,
    /// RMS of the host stamps about the line, seconds (receive jitter).
    pub residual_rms_s: f64,
}

impl ClockFit {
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

/// Accumulates (sensor, host) pairs, centred on the first for precision. Running sums, so
/// the fit is O(1) at any time: the fusion process refits online as packets arrive.
#[derive(Debug, Clone, Copy, Default)]
pub struct ClockFitter {
    origin: Option<(f64, u64)>,
    n: f64,
    sx: f64,
    sy: f64,
    sxx: f64,
    sxy: f64,
    syy: f64,
}

impl ClockFitter {
    /// Adds one pair: an unwrapped sensor time and the host's stamp of it.
    pub fn add(&mut self, sensor_us: f64, host_ns: u64) {
        let (s0, h0) = *self.origin.get_or_insert((sensor_us, host_ns));
        let x = (sensor_us - s0) * 1e-6;
        let y = (host_ns as i128 - h0 as i128) as f64 * 1e-9;
        self.n += 1.0;
        self.sx += x;
        self.sy += y;
        self.sxx += x * x;
        self.sxy += x * y;
        self.syy += y * y;
    }

    /// Pairs added.
    pub fn len(&self) -> usize {
        self.n as usize
    }

    /// Whether no pair was added.
    pub fn is_empty(&self) -> bool {
        self.n == 0.0
    }

    /// The least-squares line through the pairs so far.
    pub fn fit(&self) -> ClockFit {
        let Some((s0, h0)) = self.origin else {
            return ClockFit::default();
        };
        let n = self.n;
        let vx = self.sxx - self.sx * self.sx / n;
        let rate = if vx > 0.0 {
            (self.sxy - self.sx * self.sy / n) / vx
        } else {
            1.0
        };
        let intercept = (self.sy - rate * self.sx) / n;
        let sse = (self.syy - 2.0 * intercept * self.sy - 2.0 * rate * self.sxy
            + intercept * intercept * n
            + 2.0 * intercept * rate * self.sx
            + rate * rate * self.sxx)
            .max(0.0);
        ClockFit {
            host_origin_s: h0 as f64 * 1e-9 + intercept,
            sensor_origin_us: s0,
            rate,
            residual_rms_s: (sse / n).sqrt(),
        }
    }
}

/// The odometry of a whole capture.
#[derive(Debug, Clone)]
pub struct CaptureOdometry {
    /// Per scan, in order; `t_s` is host seconds.
    pub scans: Vec<ScanOdometry>,
    /// Data packets read.
    pub packets: u64,
    /// Packets refused by the decoder, by kind.
    pub malformed: MalformedCounts,
    /// Scans too small to register (fewer than [`MIN_SCAN_POINTS`]), skipped.
    pub skipped_scans: usize,
    /// The sensor-to-host clock mapping.
    pub clock: ClockFit,
    /// Time spent reading and decoding packets into scans.
    pub decode_time: Duration,
    /// Time spent in the odometry proper (everything after the decoded scan).
    pub odometry_time: Duration,
}

impl CaptureOdometry {
    /// The poses on the host timeline.
    pub fn trajectory(&self) -> Vec<StampedPose> {
        self.scans
            .iter()
            .map(|s| StampedPose {
                t_s: s.t_s,
                pose: s.pose,
            })
            .collect()
    }

    /// Scans whose registration held a direction at the motion prior.
    pub fn degenerate_scans(&self) -> usize {
        self.scans
            .iter()
            .filter(|s| s.registration.is_some_and(|r| r.degeneracy.is_degenerate()))
            .count()
    }
}

/// Scans with fewer points are not registered (a stream's last, cut-off revolution).
pub const MIN_SCAN_POINTS: usize = 1000;

/// Runs the odometry over every data packet of an HDL-64E S2 capture.
pub fn odometry_from_pcap(
    path: &Path,
    calibration: &Calibration,
    config: OdometryConfig,
) -> Result<CaptureOdometry, ReplayError> {
    let file = PcapFile::open(path)?;
    let model = Model::Hdl64eS2;
    let mut assembler = ScanAssembler::new(model, calibration, ScanConfig::default())?;
    let mut odometry = Odometry::new(config);
    let mut clock = SensorClockUnwrapper::new();
    let mut fitter = ClockFitter::default();
    let last_firing_us = model.firing_offset_us(BLOCKS_PER_PACKET - 1, RETURNS_PER_BLOCK - 1);
    let mut out = CaptureOdometry {
        scans: Vec::new(),
        packets: 0,
        malformed: MalformedCounts::default(),
        skipped_scans: 0,
        clock: ClockFit::default(),
        decode_time: Duration::ZERO,
        odometry_time: Duration::ZERO,
    };
    // Sensor end times of the registered scans, mapped to host time at the end.
    let mut ends_us = Vec::new();
    let mut run = |scan: hal::velodyne::Scan,
                   out: &mut CaptureOdometry,
                   odometry: &mut Odometry,
                   assembler: &mut ScanAssembler| {
        if scan.points.len() < MIN_SCAN_POINTS {
            out.skipped_scans += 1;
        } else {
            let t0 = Instant::now();
            let end_us = scan_end_us(&scan);
            let points = points_from_scan(&scan);
            out.scans.push(odometry.register(end_us * 1e-6, &points));
            ends_us.push(end_us);
            out.odometry_time += t0.elapsed();
        }
        assembler.recycle(scan.points);
    };
    let t_start = Instant::now();
    let mut datagrams = file.datagrams(Some(DATA_PORT))?;
    for datagram in datagrams.by_ref() {
        out.packets += 1;
        match assembler.push_bytes(datagram.payload) {
            Ok(scan) => {
                let sensor_us =
                    clock.unwrap_us(Packet::new_unchecked(datagram.payload).timestamp_us()) as f64;
                fitter.add(sensor_us + last_firing_us, datagram.t_ns);
                if let Some(scan) = scan {
                    run(scan, &mut out, &mut odometry, &mut assembler);
                }
            }
            Err(e) => out.malformed.add(e.kind()),
        }
    }
    while let Some(scan) = assembler.finish() {
        run(scan, &mut out, &mut odometry, &mut assembler);
    }
    if out.packets == 0 {
        return Err(ReplayError::Empty(path.to_owned()));
    }
    out.decode_time = t_start.elapsed().saturating_sub(out.odometry_time);
    out.clock = fitter.fit();
    for (s, end_us) in out.scans.iter_mut().zip(ends_us) {
        s.t_s = out.clock.host_s(end_us);
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_clock_fit_recovers_offset_and_drift() {
        let mut f = ClockFitter::default();
        for i in 0..1000 {
            let sensor_us = 3_500_000_000.0 + i as f64 * 288.0;
            let host_ns =
                1_767_225_600_000_000_000u64 + (i as f64 * 288.0e3 * (1.0 + 20e-6)) as u64;
            f.add(sensor_us, host_ns);
        }
        let fit = f.fit();
        assert!((fit.rate - (1.0 + 20e-6)).abs() < 1e-9, "{fit:?}");
        assert!((fit.host_s(3_500_000_000.0) - 1_767_225_600.0).abs() < 1e-6);
    }
}
