//! Scans: one revolution of points, cut by azimuth.
//!
//! A scan ends when the encoder azimuth passes the cut angle, never after a packet count: at
//! 600 RPM the HDL-64E S2 sends about 347.2 packets per revolution, a fractional number, and
//! the motor speed drifts. The cut falls between firings (an upper and lower 64E block stay
//! together), so a packet can contribute to two scans.
//!
//! Times are the sensor's own: the microseconds-past-the-hour timestamp, unwrapped across the
//! hourly wrap by [`SensorClockUnwrapper`]. Mapping them onto host time is the acquisition
//! layer's job.

use std::collections::VecDeque;

use super::calibration::{Calibration, CalibrationError};
use super::decode::{Point, PointDecoder};
use super::model::Model;
use super::packet::{MalformedCounts, Packet, PacketError, MICROS_PER_HOUR};

const HOUR_US: i64 = MICROS_PER_HOUR as i64;
const HALF_REV_CENTIDEG: u32 = 18_000;
const REV_CENTIDEG: u32 = 36_000;
/// Encoder jitter tolerated before an azimuth step counts as a jump, 0.01 deg.
const AZIMUTH_JITTER_CENTIDEG: u32 = 3;

/// Unwraps the sensor's hourly microsecond clock into a monotonic count.
///
/// Each reading is placed in the hour that puts it nearest the previous reading, so both
/// the forward wrap (3_599_999_999 -> 0) and a packet delayed across it are handled.
/// The result counts microseconds from the top of the hour in which the first reading fell.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SensorClockUnwrapper {
    last_us: Option<u32>,
    hour: i64,
}

impl SensorClockUnwrapper {
    /// An unwrapper that has seen nothing.
    pub fn new() -> SensorClockUnwrapper {
        SensorClockUnwrapper::default()
    }

    /// Unwraps one reading (microseconds past the hour) into microseconds since the top of
    /// the first reading's hour (negative only for a packet delayed from before that hour).
    pub fn unwrap_us(&mut self, t_us: u32) -> i64 {
        if let Some(last) = self.last_us {
            let d = t_us as i64 - last as i64;
            if d < -HOUR_US / 2 {
                self.hour += 1;
            } else if d > HOUR_US / 2 {
                self.hour -= 1;
            }
        }
        self.last_us = Some(t_us);
        self.hour * HOUR_US + t_us as i64
    }

    /// The last unwrapped value, if any.
    pub fn last_unwrapped_us(&self) -> Option<i64> {
        self.last_us.map(|t| self.hour * HOUR_US + t as i64)
    }
}

/// Scan-cutting settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanConfig {
    /// Encoder azimuth at which one scan ends and the next begins, 0.01 deg (0..36000).
    pub cut_azimuth_centideg: u16,
    /// A scan longer than this (a stopped or stalled motor) is closed as partial,
    /// microseconds. The slowest HDL-64E speed, 300 RPM, takes 200 ms per revolution.
    pub max_scan_duration_us: f64,
}

impl Default for ScanConfig {
    fn default() -> Self {
        ScanConfig {
            cut_azimuth_centideg: 0,
            max_scan_duration_us: 500_000.0,
        }
    }
}

/// Missing data inside a scan, between two consecutive firings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Gap {
    /// Index in `Scan::points` of the first point after the gap.
    pub point_index: usize,
    /// Start time of the last firing before the gap, unwrapped sensor microseconds.
    pub t_before_us: f64,
    /// Start time of the first firing after the gap.
    pub t_after_us: f64,
    /// Encoder azimuth of the last firing before the gap, 0.01 deg.
    pub azimuth_before_centideg: u16,
    /// Encoder azimuth of the first firing after the gap.
    pub azimuth_after_centideg: u16,
    /// The packet timestamp advanced more than 1.5 packet periods (or went backwards).
    pub time_jump: bool,
    /// The azimuth advanced more than 1.5 times the expected per-firing advance plus
    /// 0.03 deg of encoder jitter, or went backwards by more than that jitter.
    pub azimuth_jump: bool,
    /// Packets missing by the timestamps (0 for a pure azimuth jump).
    pub missing_packets: u32,
}

/// One revolution (or what the stream held of it) of points with its metadata.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Scan number in the stream, from 0.
    pub index: u64,
    /// The points in firing order; each `t_us` counts from `t_first_us`.
    pub points: Vec<Point>,
    /// Time of the scan's first firing, unwrapped sensor microseconds (fractional: HDL-32E
    /// firings fall between microsecond ticks).
    pub t_first_us: f64,
    /// Time of the scan's last laser firing.
    pub t_last_us: f64,
    /// Start time of the scan's last firing (with `t_first_us` and the azimuth covered,
    /// the rotation rate).
    pub t_last_firing_start_us: f64,
    /// Packets that contributed firings (a packet split by the cut counts in both scans).
    pub packets: u32,
    /// True unless the scan runs from one cut crossing to the next: the stream's first scan
    /// begun mid-revolution, the last one flushed by `finish`, and scans broken by a long
    /// outage, a backwards clock or the duration limit.
    pub partial: bool,
    /// Missing data inside the scan.
    pub gaps: Vec<Gap>,
    /// Encoder azimuth of the first firing, 0.01 deg.
    pub azimuth_first_centideg: u16,
    /// Encoder azimuth of the last firing.
    pub azimuth_last_centideg: u16,
    /// Sum of the forward azimuth advances between consecutive firings, 0.01 deg.
    pub azimuth_covered_centideg: u32,
}

impl Scan {
    /// Rotation speed over the scan, from the azimuth covered and the time between its first
    /// and last firings; `None` with fewer than two firings.
    pub fn rpm(&self) -> Option<f64> {
        let dt_us = self.t_last_firing_start_us - self.t_first_us;
        (dt_us > 0.0).then(|| {
            self.azimuth_covered_centideg as f64 / REV_CENTIDEG as f64 / (dt_us * 1e-6) * 60.0
        })
    }

    /// Time from the first to the last firing, microseconds.
    pub fn duration_us(&self) -> f64 {
        self.t_last_us - self.t_first_us
    }

    /// Absolute (unwrapped sensor) firing time of a point of this scan, microseconds.
    pub fn point_time_us(&self, point: &Point) -> f64 {
        self.t_first_us + point.t_us as f64
    }
}

#[derive(Debug, Clone, Copy)]
struct Firing {
    azimuth_centideg: u16,
    t_us: f64,
}

/// Clockwise advance from azimuth `from` to azimuth `to` (both 0..36000), in 0..36000.
/// Runs for every firing, so a conditional subtraction rather than an integer division.
#[inline]
fn azimuth_step(from: u16, to: u16) -> u32 {
    let step = to as u32 + REV_CENTIDEG - from as u32;
    if step >= REV_CENTIDEG {
        step - REV_CENTIDEG
    } else {
        step
    }
}

/// Cuts a packet stream into scans.
#[derive(Debug, Clone)]
pub struct ScanAssembler {
    decoder: PointDecoder,
    config: ScanConfig,
    clock: SensorClockUnwrapper,
    current: Option<Scan>,
    ready: VecDeque<Scan>,
    prev_firing: Option<Firing>,
    prev_packet_t_us: Option<f64>,
    /// Rotation rate of the last packet, centidegrees per microsecond.
    rate_centideg_per_us: Option<f64>,
    next_index: u64,
    spare: Option<Vec<Point>>,
    last_scan_len: usize,
    /// Take [`ScanAssembler::continue_scan`] for packets inside one scan (always, but for
    /// the test that proves it changes nothing).
    fast_path: bool,
}

impl ScanAssembler {
    /// An assembler decoding `model` with `calibration` (default decoder options).
    pub fn new(
        model: Model,
        calibration: &Calibration,
        config: ScanConfig,
    ) -> Result<ScanAssembler, CalibrationError> {
        Ok(ScanAssembler::with_decoder(
            PointDecoder::new(model, calibration)?,
            config,
        ))
    }

    /// An assembler around an existing decoder.
    pub fn with_decoder(decoder: PointDecoder, config: ScanConfig) -> ScanAssembler {
        let config = ScanConfig {
            cut_azimuth_centideg: config.cut_azimuth_centideg % REV_CENTIDEG as u16,
            ..config
        };
        ScanAssembler {
            decoder,
            config,
            clock: SensorClockUnwrapper::new(),
            current: None,
            ready: VecDeque::new(),
            prev_firing: None,
            prev_packet_t_us: None,
            rate_centideg_per_us: None,
            next_index: 0,
            spare: None,
            last_scan_len: 0,
            fast_path: true,
        }
    }

    /// The point decoder in use.
    pub fn decoder(&self) -> &PointDecoder {
        &self.decoder
    }

    /// The cutting settings in use.
    pub fn config(&self) -> ScanConfig {
        self.config
    }

    /// Hands back a finished scan's point buffer for reuse, so that steady-state decoding
    /// allocates nothing.
    pub fn recycle(&mut self, mut points: Vec<Point>) {
        points.clear();
        self.spare = Some(points);
    }

    /// Feeds raw payload bytes (see [`ScanAssembler::push_packet`]).
    pub fn push_bytes(&mut self, payload: &[u8]) -> Result<Option<Scan>, PacketError> {
        self.push_packet(&Packet::new_unchecked(payload))
    }

    /// Feeds one data packet; returns a scan when one is complete. An invalid packet is
    /// refused with its error and changes nothing.
    ///
    /// At real rotation speeds at most one scan completes per packet. After an outage long
    /// enough to break a scan, the same packet may also cross the cut; the second scan is then
    /// returned by the next call (or by [`ScanAssembler::finish`]).
    pub fn push_packet<T: AsRef<[u8]>>(
        &mut self,
        packet: &Packet<T>,
    ) -> Result<Option<Scan>, PacketError> {
        self.decoder.validate(packet)?;
        let model = self.decoder.model();
        let t_packet_us = self.clock.unwrap_us(packet.timestamp_us()) as f64;
        // The decoder interpolates azimuths with the packet's own rate, in its precision.
        let rate_centideg_per_s = self.decoder.rotation_rate_centideg_per_s(packet);
        let packet_rate = rate_centideg_per_s as f64 * 1e-6;
        let rate = self.rate_centideg_per_us.unwrap_or(packet_rate);
        let period_us = model.packet_period_us();

        let mut time_jump = false;
        let mut missing_packets = 0;
        if let Some(prev_t) = self.prev_packet_t_us {
            let dt = t_packet_us - prev_t;
            if !(0.0..=1.5 * period_us).contains(&dt) || dt == 0.0 {
                time_jump = true;
                missing_packets = ((dt / period_us).round() - 1.0).max(0.0) as u32;
            }
            // Backwards, or so long that the azimuth can no longer tell how far the head
            // turned: close the scan rather than guess.
            if dt < 0.0 || dt * rate >= HALF_REV_CENTIDEG as f64 {
                self.close_current(true);
                self.prev_firing = None;
                time_jump = false;
            }
        }

        if self.fast_path
            && !time_jump
            && self.continue_scan(packet, t_packet_us, rate, rate_centideg_per_s)
        {
            self.prev_packet_t_us = Some(t_packet_us);
            self.rate_centideg_per_us = Some(packet_rate);
            return Ok(self.ready.pop_front());
        }

        let blocks_per_firing = model.blocks_per_firing();
        let mut counted = false;
        // Blocks that belong to the current scan but are not decoded yet: consecutive firings
        // of one scan are decoded in one call (a packet usually lies inside one scan), which
        // halves the per-firing overhead. Flushed before anything that must see the scan's
        // point count (a gap, closing the scan) and at the end of the packet.
        let mut pending = 0..0;
        for firing in 0..model.firings_per_packet() {
            let k = firing * blocks_per_firing;
            let azimuth = packet.azimuth_centideg(k);
            let t_fire = t_packet_us + model.firing_offset_us(k, 0);
            let mut advance = 0;
            let mut gap = None;
            let mut crossed = false;
            if let Some(prev) = self.prev_firing {
                let step = azimuth_step(prev.azimuth_centideg, azimuth);
                let expected = rate * model.firing_period_us();
                let azimuth_jump = if step <= HALF_REV_CENTIDEG {
                    advance = step;
                    step as f64 > 1.5 * expected + AZIMUTH_JITTER_CENTIDEG as f64
                } else {
                    REV_CENTIDEG - step > AZIMUTH_JITTER_CENTIDEG
                };
                let time_jump_here = firing == 0 && time_jump;
                if azimuth_jump || time_jump_here {
                    gap = Some(Gap {
                        point_index: 0,
                        t_before_us: prev.t_us,
                        t_after_us: t_fire,
                        azimuth_before_centideg: prev.azimuth_centideg,
                        azimuth_after_centideg: azimuth,
                        time_jump: time_jump_here,
                        azimuth_jump,
                        missing_packets: if time_jump_here { missing_packets } else { 0 },
                    });
                }
                let rel_prev =
                    azimuth_step(self.config.cut_azimuth_centideg, prev.azimuth_centideg);
                crossed = step <= HALF_REV_CENTIDEG && rel_prev + step >= REV_CENTIDEG;
            }
            let too_long = self
                .current
                .as_ref()
                .is_some_and(|cur| t_fire - cur.t_first_us > self.config.max_scan_duration_us);
            if crossed || too_long {
                self.flush_pending(packet, &mut pending, rate_centideg_per_s, t_packet_us);
                // A gap at a boundary belongs to both sides: recorded past the end of the
                // closing scan and before the first point of the next.
                if let (Some(g), Some(cur)) = (gap, self.current.as_mut()) {
                    cur.gaps.push(Gap {
                        point_index: cur.points.len(),
                        ..g
                    });
                }
                self.close_current(!crossed);
                advance = 0;
                counted = false;
            }
            let starts_at_cut = crossed
                || (self.prev_firing.is_none() && {
                    // A stream (or a break) that starts within one firing's advance of the
                    // cut has lost nothing of this revolution.
                    let rel = azimuth_step(self.config.cut_azimuth_centideg, azimuth);
                    (rel as f64) <= rate.max(packet_rate) * model.firing_period_us() + 1.0
                });
            let (next_index, capacity, spare) =
                (self.next_index, self.last_scan_len, &mut self.spare);
            let cur = self.current.get_or_insert_with(|| {
                let mut points = spare.take().unwrap_or_default();
                // Headroom: revolutions differ by a packet or so, and a buffer that is a
                // little short would be reallocated (and page-faulted in) every scan.
                points.reserve(capacity + capacity / 8);
                Scan {
                    index: next_index,
                    points,
                    t_first_us: t_fire,
                    t_last_us: t_fire,
                    t_last_firing_start_us: t_fire,
                    packets: 0,
                    partial: !starts_at_cut,
                    gaps: Vec::new(),
                    azimuth_first_centideg: azimuth,
                    azimuth_last_centideg: azimuth,
                    azimuth_covered_centideg: 0,
                }
            });
            if let Some(mut gap) = gap {
                if !pending.is_empty() {
                    let t_shift_us = (t_packet_us - cur.t_first_us) as f32;
                    let blocks = std::mem::replace(&mut pending, 0..0);
                    self.decoder.decode_blocks(
                        packet,
                        blocks,
                        rate_centideg_per_s,
                        t_shift_us,
                        &mut cur.points,
                    );
                }
                gap.point_index = cur.points.len();
                cur.gaps.push(gap);
            }
            pending = if pending.is_empty() {
                k..k + blocks_per_firing
            } else {
                pending.start..k + blocks_per_firing
            };
            let last_block = k + blocks_per_firing - 1;
            cur.t_last_us = t_packet_us + model.firing_offset_us(last_block, 31);
            cur.t_last_firing_start_us = t_fire;
            cur.azimuth_last_centideg = azimuth;
            cur.azimuth_covered_centideg += advance;
            if !counted {
                cur.packets += 1;
                counted = true;
            }
            self.prev_firing = Some(Firing {
                azimuth_centideg: azimuth,
                t_us: t_fire,
            });
        }
        self.flush_pending(packet, &mut pending, rate_centideg_per_s, t_packet_us);
        self.prev_packet_t_us = Some(t_packet_us);
        self.rate_centideg_per_us = Some(packet_rate);
        Ok(self.ready.pop_front())
    }

    /// The common case in one step: a packet whose every firing continues the current scan
    /// (no azimuth jump, no cut crossing, within the duration limit) is decoded whole and the
    /// scan's bookkeeping updated once. Returns false, changing nothing, when any firing
    /// needs the general path in `push_packet`. The caller has ruled out a time jump.
    fn continue_scan<T: AsRef<[u8]>>(
        &mut self,
        packet: &Packet<T>,
        t_packet_us: f64,
        rate: f64,
        rate_centideg_per_s: f32,
    ) -> bool {
        let model = self.decoder.model();
        let (Some(prev), Some(cur)) = (self.prev_firing, self.current.as_mut()) else {
            return false;
        };
        let blocks_per_firing = model.blocks_per_firing();
        let firings = model.firings_per_packet();
        let max_step = 1.5 * rate * model.firing_period_us() + AZIMUTH_JITTER_CENTIDEG as f64;
        let mut rel = azimuth_step(self.config.cut_azimuth_centideg, prev.azimuth_centideg);
        let mut previous = prev.azimuth_centideg;
        let mut covered = 0;
        for firing in 0..firings {
            let azimuth = packet.azimuth_centideg(firing * blocks_per_firing);
            let step = azimuth_step(previous, azimuth);
            // The same tests as the general path: a jump, or a crossing of the cut.
            if step > HALF_REV_CENTIDEG || step as f64 > max_step || rel + step >= REV_CENTIDEG {
                return false;
            }
            rel += step;
            covered += step;
            previous = azimuth;
        }
        let k_last = (firings - 1) * blocks_per_firing;
        let t_last_fire = t_packet_us + model.firing_offset_us(k_last, 0);
        if t_last_fire - cur.t_first_us > self.config.max_scan_duration_us {
            return false;
        }
        let t_shift_us = (t_packet_us - cur.t_first_us) as f32;
        self.decoder.decode_blocks(
            packet,
            0..firings * blocks_per_firing,
            rate_centideg_per_s,
            t_shift_us,
            &mut cur.points,
        );
        let last_block = k_last + blocks_per_firing - 1;
        cur.t_last_us = t_packet_us + model.firing_offset_us(last_block, 31);
        cur.t_last_firing_start_us = t_last_fire;
        cur.azimuth_last_centideg = previous;
        cur.azimuth_covered_centideg += covered;
        cur.packets += 1;
        self.prev_firing = Some(Firing {
            azimuth_centideg: previous,
            t_us: t_last_fire,
        });
        true
    }

    /// Decodes the `pending` blocks of `packet` into the current scan and empties the range.
    fn flush_pending<T: AsRef<[u8]>>(
        &mut self,
        packet: &Packet<T>,
        pending: &mut core::ops::Range<usize>,
        rate_centideg_per_s: f32,
        t_packet_us: f64,
    ) {
        let blocks = std::mem::replace(pending, 0..0);
        if let (false, Some(cur)) = (blocks.is_empty(), self.current.as_mut()) {
            let t_shift_us = (t_packet_us - cur.t_first_us) as f32;
            self.decoder.decode_blocks(
                packet,
                blocks,
                rate_centideg_per_s,
                t_shift_us,
                &mut cur.points,
            );
        }
    }

    /// Flushes the stream's end: returns any scan still queued, then the last (partial)
    /// scan; `None` once nothing is left. Call until `None`. The assembler can then start
    /// a new stream (scan numbering continues).
    pub fn finish(&mut self) -> Option<Scan> {
        if let Some(scan) = self.ready.pop_front() {
            return Some(scan);
        }
        self.close_current(true);
        self.prev_firing = None;
        self.prev_packet_t_us = None;
        self.rate_centideg_per_us = None;
        self.clock = SensorClockUnwrapper::new();
        self.ready.pop_front()
    }

    /// Moves the scan being built to the ready queue; `early` marks it partial.
    fn close_current(&mut self, early: bool) {
        if let Some(mut scan) = self.current.take() {
            scan.partial |= early;
            self.next_index += 1;
            self.last_scan_len = scan.points.len();
            self.ready.push_back(scan);
        }
    }
}

/// Decodes a whole packet stream into scans in one call, skipping malformed packets
/// (counted by kind): "packet bytes in, scans out" for tools and tests.
pub fn decode_scans<I, B>(
    model: Model,
    calibration: &Calibration,
    config: ScanConfig,
    packets: I,
) -> Result<(Vec<Scan>, MalformedCounts), CalibrationError>
where
    I: IntoIterator<Item = B>,
    B: AsRef<[u8]>,
{
    let mut assembler = ScanAssembler::new(model, calibration, config)?;
    let mut scans = Vec::new();
    let mut malformed = MalformedCounts::default();
    for payload in packets {
        match assembler.push_bytes(payload.as_ref()) {
            Ok(Some(scan)) => scans.push(scan),
            Ok(None) => {}
            Err(e) => malformed.add(e.kind()),
        }
    }
    while let Some(scan) = assembler.finish() {
        scans.push(scan);
    }
    Ok((scans, malformed))
}

#[cfg(test)]
mod tests {
    use super::super::calibration::{CalibrationSource, LaserCalibration};
    use super::super::packet::{Bank, BlockRepr, MalformedKind, Repr, ReturnRepr, PAYLOAD_LEN};
    use super::*;

    fn ideal_64() -> Calibration {
        Calibration {
            distance_resolution_m: 0.002,
            lasers: (0..64)
                .map(|i| {
                    LaserCalibration::from_angles(
                        i,
                        0.0,
                        (-24.0 + 26.0 * i as f64 / 63.0).to_radians(),
                    )
                })
                .collect(),
            source: CalibrationSource::Constructed,
        }
    }

    /// A synthetic 64E at `rpm`, starting at `az0_centideg` and sensor time `t0_us`.
    struct Spinner {
        rpm: f64,
        az0_centideg: f64,
        t0_us: f64,
    }

    impl Spinner {
        fn azimuth_at(&self, t_us: f64) -> u16 {
            let a = self.az0_centideg + self.rpm / 60.0 * 36_000.0 * (t_us - self.t0_us) * 1e-6;
            (a.rem_euclid(36_000.0).floor() as u32 % 36_000) as u16
        }

        fn packet(&self, n: u64) -> [u8; PAYLOAD_LEN] {
            let t = self.t0_us + 288.0 * n as f64;
            let mut repr = Repr {
                timestamp_us: (t.round() as u64 % MICROS_PER_HOUR as u64) as u32,
                ..Repr::default()
            };
            for (k, b) in repr.blocks.iter_mut().enumerate() {
                *b = BlockRepr {
                    bank: if k % 2 == 0 { Bank::Upper } else { Bank::Lower },
                    azimuth_centideg: self.azimuth_at(t + 48.0 * (k / 2) as f64),
                    returns: [ReturnRepr {
                        distance_raw: 2500,
                        intensity: 50,
                    }; 32],
                };
            }
            repr.to_bytes()
        }
    }

    fn run(spinner: &Spinner, packets: u64, cut: u16, skip: impl Fn(u64) -> bool) -> Vec<Scan> {
        let config = ScanConfig {
            cut_azimuth_centideg: cut,
            ..ScanConfig::default()
        };
        let mut asm = ScanAssembler::new(Model::Hdl64eS2, &ideal_64(), config).expect("assembler");
        let mut scans = Vec::new();
        for n in 0..packets {
            if skip(n) {
                continue;
            }
            if let Some(s) = asm.push_bytes(&spinner.packet(n)).expect("valid") {
                scans.push(s);
            }
        }
        while let Some(s) = asm.finish() {
            scans.push(s);
        }
        scans
    }

    /// The one-step path for packets inside a scan yields exactly what the general path
    /// yields, across cuts at odd angles, lost packets, an outage and the hour's wrap.
    #[test]
    fn the_fast_path_changes_nothing() {
        let spinner = Spinner {
            rpm: 613.0,
            az0_centideg: 35_000.0,
            t0_us: MICROS_PER_HOUR as f64 - 300_000.0,
        };
        let lose = |n: u64| (700..705).contains(&n) || (1500..1800).contains(&n) || n == 2100;
        for cut in [0u16, 4_517, 17_999, 35_999] {
            let config = ScanConfig {
                cut_azimuth_centideg: cut,
                ..ScanConfig::default()
            };
            let mut fast =
                ScanAssembler::new(Model::Hdl64eS2, &ideal_64(), config).expect("assembler");
            let mut slow = fast.clone();
            slow.fast_path = false;
            let mut a = Vec::new();
            let mut b = Vec::new();
            for n in (0..3000).filter(|&n| !lose(n)) {
                let bytes = spinner.packet(n);
                a.extend(fast.push_bytes(&bytes).expect("valid"));
                b.extend(slow.push_bytes(&bytes).expect("valid"));
            }
            a.extend(std::iter::from_fn(|| fast.finish()));
            b.extend(std::iter::from_fn(|| slow.finish()));
            assert!(a.len() >= 8, "cut {cut}: {} scans", a.len());
            assert_eq!(a, b, "cut {cut}");
        }
    }

    fn rel(az: u16, cut: u16) -> u32 {
        (az as u32 + 36_000 - cut as u32) % 36_000
    }

    #[test]
    fn revolutions_are_cut_at_arbitrary_angles() {
        for (cut, az0) in [
            (0u16, 12_345.0),
            (9_000, 100.0),
            (35_999, 35_000.0),
            (17_777, 17_700.0),
        ] {
            let spinner = Spinner {
                rpm: 600.0,
                az0_centideg: az0,
                t0_us: 1_000_000.0,
            };
            // 5 revolutions at 347.2 packets each.
            let scans = run(&spinner, 1736, cut, |_| false);
            assert!(
                scans.len() >= 5 && scans.len() <= 6,
                "cut {cut}: {} scans",
                scans.len()
            );
            assert!(scans[0].partial || rel(scans[0].azimuth_first_centideg, cut) < 20);
            assert!(scans.last().expect("last").partial);
            let full: Vec<_> = scans.iter().filter(|s| !s.partial).collect();
            assert!(full.len() >= 4, "cut {cut}");
            for s in &full {
                // Starts just past the cut, ends just before it.
                assert!(rel(s.azimuth_first_centideg, cut) < 20, "cut {cut}: {s:?}");
                assert!(rel(s.azimuth_last_centideg, cut) > 36_000 - 20);
                let rpm = s.rpm().expect("rpm");
                assert!((rpm - 600.0).abs() < 1.0, "rpm {rpm}");
                // 2083.3 firings (one every 48 us) per revolution at 600 RPM.
                let firings = s.points.len() / 64;
                assert!((2082..=2085).contains(&firings), "{firings} firings");
                assert!(s.gaps.is_empty());
                assert!(s.packets == 347 || s.packets == 348 || s.packets == 349);
                assert!((s.duration_us() - 100_000.0).abs() < 100.0);
                // Point times count from the first firing; firings (64 points each here)
                // follow each other.
                assert_eq!(s.points[0].t_us, 0.0);
                let starts: Vec<f32> = s.points.chunks(64).map(|c| c[0].t_us).collect();
                assert!(starts.windows(2).all(|w| w[1] > w[0]));
            }
            // Consecutive indices, contiguous in time.
            for w in scans.windows(2) {
                assert_eq!(w[1].index, w[0].index + 1);
                let step = w[1].t_first_us - w[0].t_last_firing_start_us;
                assert!((step - 48.0).abs() < 1.0, "step {step}");
            }
            // Every firing lands in exactly one scan.
            let total: usize = scans.iter().map(|s| s.points.len()).sum();
            assert_eq!(total, 1736 * 384);
        }
    }

    #[test]
    fn rpm_is_estimated_per_scan() {
        for rpm in [300.0, 900.0, 1200.0] {
            let spinner = Spinner {
                rpm,
                az0_centideg: 0.0,
                t0_us: 0.0,
            };
            let scans = run(&spinner, 3000, 0, |_| false);
            for s in scans.iter().filter(|s| !s.partial) {
                let got = s.rpm().expect("rpm");
                assert!((got - rpm).abs() < rpm * 2e-3, "{got} vs {rpm}");
            }
        }
    }

    #[test]
    fn hourly_wrap_is_unwrapped() {
        let spinner = Spinner {
            rpm: 600.0,
            az0_centideg: 5_000.0,
            t0_us: MICROS_PER_HOUR as f64 - 150_000.0,
        };
        let scans = run(&spinner, 1200, 0, |_| false);
        assert!(scans.len() >= 3);
        for w in scans.windows(2) {
            assert!(w[1].t_first_us > w[0].t_last_us, "time went backwards");
        }
        assert!(
            scans
                .iter()
                .any(|s| s.t_first_us < MICROS_PER_HOUR as f64
                    && s.t_last_us > MICROS_PER_HOUR as f64)
        );
        assert!(scans.iter().all(|s| s.gaps.is_empty()));
        for s in scans.iter().filter(|s| !s.partial) {
            assert!((s.rpm().expect("rpm") - 600.0).abs() < 1.0);
        }

        let mut clock = SensorClockUnwrapper::new();
        assert_eq!(clock.unwrap_us(3_599_999_000), 3_599_999_000);
        assert_eq!(clock.unwrap_us(500), 3_600_000_500);
        assert_eq!(clock.unwrap_us(3_599_999_900), 3_599_999_900); // delayed across the wrap
        assert_eq!(clock.unwrap_us(1_000), 3_600_001_000);
        assert_eq!(clock.last_unwrapped_us(), Some(3_600_001_000));
    }

    #[test]
    fn lost_packets_are_reported_as_gaps() {
        let spinner = Spinner {
            rpm: 600.0,
            az0_centideg: 0.0,
            t0_us: 0.0,
        };
        // Lose packets 500..505 (in the second revolution).
        let scans = run(&spinner, 1500, 0, |n| (500..505).contains(&n));
        let with_gap: Vec<_> = scans.iter().filter(|s| !s.gaps.is_empty()).collect();
        assert_eq!(with_gap.len(), 1);
        let s = with_gap[0];
        assert!(!s.partial);
        assert_eq!(s.gaps.len(), 1);
        let g = s.gaps[0];
        assert!(g.time_jump && g.azimuth_jump, "{g:?}");
        assert_eq!(g.missing_packets, 5);
        assert!(
            (g.t_after_us - g.t_before_us - 6.0 * 288.0 + 240.0).abs() < 1.0,
            "{g:?}"
        );
        assert_eq!(
            s.points[g.point_index].t_us as f64 + s.t_first_us,
            g.t_after_us
        );
        // The revolution is still cut at the right place and its rate is right.
        assert!((s.rpm().expect("rpm") - 600.0).abs() < 1.0);
    }

    #[test]
    fn an_outage_longer_than_half_a_revolution_breaks_the_scan() {
        let spinner = Spinner {
            rpm: 600.0,
            az0_centideg: 0.0,
            t0_us: 0.0,
        };
        let scans = run(&spinner, 2000, 0, |n| (500..700).contains(&n));
        let partial: Vec<_> = scans
            .iter()
            .filter(|s| s.partial)
            .map(|s| s.index)
            .collect();
        // The first (begun at 0 deg: complete), the broken one before the outage, the one
        // after it, and the last.
        assert!(partial.len() >= 3, "{partial:?}");
        let total: usize = scans.iter().map(|s| s.points.len()).sum();
        assert_eq!(total, 1800 * 384);
        assert!(!scans[0].partial, "started at the cut angle");
    }

    #[test]
    fn invalid_packets_are_refused_and_counted() {
        let spinner = Spinner {
            rpm: 600.0,
            az0_centideg: 0.0,
            t0_us: 0.0,
        };
        let mut packets: Vec<Vec<u8>> = (0..800).map(|n| spinner.packet(n).to_vec()).collect();
        packets[10].truncate(100);
        packets[20][0] = 0x12;
        let (scans, malformed) = decode_scans(
            Model::Hdl64eS2,
            &ideal_64(),
            ScanConfig::default(),
            &packets,
        )
        .expect("decode");
        assert_eq!(malformed.get(MalformedKind::Truncated), 1);
        assert_eq!(malformed.get(MalformedKind::UnknownBlockId), 1);
        assert_eq!(malformed.total(), 2);
        assert!(scans.len() >= 2);
    }

    #[test]
    fn stopped_motor_scans_end_at_the_duration_limit() {
        let spinner = Spinner {
            rpm: 0.0,
            az0_centideg: 100.0,
            t0_us: 0.0,
        };
        let scans = run(&spinner, 4000, 0, |_| false); // 1.15 s
        assert!(scans.len() >= 2);
        assert!(scans.iter().all(|s| s.partial));
        assert!(scans.iter().all(|s| s.duration_us() <= 500_300.0));
    }

    #[test]
    fn real_capture_is_cut_into_scans() {
        let packets = super::super::decode::tests::hdl32e_capture_payloads();
        let (scans, malformed) = decode_scans(
            Model::Hdl32e,
            &Calibration::hdl32e(),
            ScanConfig::default(),
            packets.iter().map(|(_, p)| p),
        )
        .expect("decode");
        assert_eq!(malformed.total(), 0);
        // 0.11 s at 600 RPM: the end of one revolution (it crosses 0 deg) and the start of
        // the next.
        assert_eq!(scans.len(), 2);
        assert!(scans.iter().all(|s| s.partial));
        let points: usize = scans.iter().map(|s| s.points.len()).sum();
        assert_eq!(points, 19_579);
        // The capture calls itself an HDL-32E (factory byte 0x21), but its packets come every
        // 1327 us, a VLP-16's period (24 firings of 55.296 us), not the 32E's 552.96 us
        // (see decode's `real_capture_has_vlp16_timing`). Decoded as an HDL-32E, as
        // velodyne-decoder does, every packet boundary therefore looks like one lost packet
        // by the clock while the azimuth runs on smoothly: exactly what the gaps report.
        for s in &scans {
            assert!(!s.gaps.is_empty());
            for g in &s.gaps {
                assert!(
                    g.time_jump && !g.azimuth_jump && g.missing_packets == 1,
                    "{g:?}"
                );
                assert!(
                    (g.t_after_us - g.t_before_us - (1327.0 - 506.88)).abs() < 2.0,
                    "{g:?}"
                );
            }
        }
    }
}
