//! Odometry over a recorded capture: pcap in, one pose per scan on the host timeline out.
//!
//! Scans carry the sensor's own clock (unwrapped microseconds past the hour); the capture's
//! record times are the host's receive times. The capture odometry maps one onto the other
//! with the fusion process's LIDAR clock ([`LidarClock`]: [`hal::clock_model`]'s robust line
//! through the least-delayed datagrams, over the same window), fitted to every packet and
//! applied after the pass, so the poses land on the same host timeline as everything else in
//! the run directory. The host stamp is the receive time of a packet's last firing, so the
//! mapping includes the network latency of the least-delayed datagrams (a constant ~0.15 ms:
//! 0.15 mm at walking speed).

use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use hal::pcap::{PcapFile, PcapReadError};
use hal::velodyne::packet::{MalformedCounts, Packet};
use hal::velodyne::{Calibration, CalibrationError, Model, ScanAssembler, ScanConfig, DATA_PORT};
use thiserror::Error;

use super::trajectory::StampedPose;
use super::{points_from_scan, scan_end_us, Odometry, OdometryConfig, ScanOdometry};
use crate::clock::{ClockFit, LidarClock};

/// Why the odometry of a capture could not be run.
#[derive(Debug, Error)]
pub enum CaptureError {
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
    /// The sensor-to-host clock mapping (the LIDAR clock's line after the last packet).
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

/// What one decoding pass over a capture found: the packets, the refused ones and the
/// LIDAR clock's line fitted to every packet.
#[derive(Debug, Clone, Copy)]
pub struct DecodedCapture {
    /// Data packets read.
    pub packets: u64,
    /// Packets refused by the decoder, by kind.
    pub malformed: MalformedCounts,
    /// The sensor-to-host clock mapping (the LIDAR clock's line after the last packet).
    pub clock: ClockFit,
}

/// Decodes every data packet (UDP to `port`) of an HDL-64E S2 capture into scans, hands each scan to
/// `on_scan` in stream order, and fits the LIDAR clock ([`LidarClock`]) to every packet: the
/// one pass over a capture that the capture odometry and the LIDAR map
/// (`crate::localize::lidar_map`) both make, so both see the same scans on the same clock.
/// The line is final only after the last packet: a caller that needs host times while it
/// visits the scans makes a first pass for the clock.
pub fn decode_capture(
    path: &Path,
    port: u16,
    calibration: &Calibration,
    mut on_scan: impl FnMut(&hal::velodyne::Scan),
) -> Result<DecodedCapture, CaptureError> {
    let file = PcapFile::open(path)?;
    let model = Model::Hdl64eS2;
    let mut assembler = ScanAssembler::new(model, calibration, ScanConfig::default())?;
    let mut clock = LidarClock::new(model);
    let mut out = DecodedCapture {
        packets: 0,
        malformed: MalformedCounts::default(),
        clock: ClockFit::default(),
    };
    let mut datagrams = file.datagrams(Some(port))?;
    for datagram in datagrams.by_ref() {
        out.packets += 1;
        match assembler.push_bytes(datagram.payload) {
            Ok(scan) => {
                // push_bytes validated the packet, so the unchecked view is in bounds.
                clock.observe(
                    Packet::new_unchecked(datagram.payload).timestamp_us(),
                    datagram.t_ns,
                );
                if let Some(scan) = scan {
                    on_scan(&scan);
                    assembler.recycle(scan.points);
                }
            }
            Err(e) => out.malformed.add(e.kind()),
        }
    }
    while let Some(scan) = assembler.finish() {
        on_scan(&scan);
        assembler.recycle(scan.points);
    }
    if out.packets == 0 {
        return Err(CaptureError::Empty(path.to_owned()));
    }
    clock.finish();
    out.clock = clock.fit();
    Ok(out)
}

/// Runs the odometry over every data packet of an HDL-64E S2 capture.
pub fn odometry_from_pcap(
    path: &Path,
    calibration: &Calibration,
    config: OdometryConfig,
) -> Result<CaptureOdometry, CaptureError> {
    let mut odometry = Odometry::new(config);
    let mut scans = Vec::new();
    let mut skipped_scans = 0;
    let mut odometry_time = Duration::ZERO;
    // Sensor end times of the registered scans, mapped to host time at the end.
    let mut ends_us = Vec::new();
    let t_start = Instant::now();
    let decoded = decode_capture(path, DATA_PORT, calibration, |scan| {
        if scan.points.len() < MIN_SCAN_POINTS {
            skipped_scans += 1;
        } else {
            let t0 = Instant::now();
            let end_us = scan_end_us(scan);
            let points = points_from_scan(scan);
            scans.push(odometry.register(end_us * 1e-6, &points));
            ends_us.push(end_us);
            odometry_time += t0.elapsed();
        }
    })?;
    for (s, end_us) in scans.iter_mut().zip(ends_us) {
        s.t_s = decoded.clock.host_s(end_us);
    }
    Ok(CaptureOdometry {
        scans,
        packets: decoded.packets,
        malformed: decoded.malformed,
        skipped_scans,
        clock: decoded.clock,
        decode_time: t_start.elapsed().saturating_sub(odometry_time),
        odometry_time,
    })
}
