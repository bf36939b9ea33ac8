//! The HDL-64E S2 status-byte cycle and the calibration block it carries.
//!
//! Bytes 1204/1205 of every data packet are a (type, value) pair. Sixteen packets form a
//! cycle: `H M S D N Y G T V` (hour, minute, second, day, month, year-2000, GPS state,
//! temperature, firmware version), then `'1'..'7'` carrying the next seven bytes of the
//! unit's 1820-byte calibration block. A whole block takes 260 cycles = 4160 packets (about
//! 1.2 s at 3472 packets/s).
//!
//! Block layout (offsets in bytes, integers little-endian):
//!
//! | offset | size | content |
//! |---|---|---|
//! | 0 | 5 | `UNIT#` |
//! | 5, 6 | 1 + 1 | upper, lower block noise thresholds |
//! | 7 + 28*i | 21 | laser i (i = 0..64): u8 id, i16 vertical correction (0.01 deg), i16 rotational correction (0.01 deg), i16 far distance correction (mm), i16 distance correction X (mm), i16 distance correction Y (mm), i16 vertical offset (mm), i16 horizontal offset (mm), i16 focal distance (mm), i16 focal slope (x0.1), u8 min intensity, u8 max intensity |
//! | 28 + 28*i | 7 | reserved (i = 0..63: one cycle between lasers) |
//! | 1792 | 28 | tail: calibration date (year-2000, month, day, hour, minute, second), humidity %, i16 motor RPM, u16 FOV start, u16 FOV end (0.01 deg), u16 real life hours, source IP, destination IP, return mode, status flags, power level, u16 = 1820 (S2; a CRC-16 on the S3) |
//!
//! The tail layout and the laser record follow velodyne-decoder 3.1.0's `hdl64e.py`
//! (`decode_status_bytes`), itself following the S2/S3 manuals.

use thiserror::Error;

use super::calibration::{Calibration, CalibrationSource, LaserCalibration};

/// Length of the calibration block in bytes.
pub const CALIBRATION_BLOCK_LEN: usize = 1820;
/// Packets in one status cycle.
pub const PACKETS_PER_CYCLE: usize = 16;
/// Block bytes carried per cycle.
pub const BLOCK_BYTES_PER_CYCLE: usize = 7;
/// Cycles to carry the whole block.
pub const CYCLES_PER_BLOCK: usize = CALIBRATION_BLOCK_LEN / BLOCK_BYTES_PER_CYCLE;
/// Packets to carry the whole block (4160).
pub const PACKETS_PER_BLOCK: usize = CYCLES_PER_BLOCK * PACKETS_PER_CYCLE;
/// Status types of the first nine packets of a cycle, in order.
pub const HEADER_TYPES: [u8; 9] = *b"HMSDNYGTV";
/// Status types of the block-carrying packets, in order.
pub const BLOCK_TYPES: [u8; 7] = *b"1234567";

const UNIT_MARK: &[u8; 5] = b"UNIT#";
const LASERS: usize = 64;
const LASER_RECORD_LEN: usize = 21;
const LASER_STRIDE: usize = 28;
const LASERS_START: usize = 7;
const TAIL_START: usize = CALIBRATION_BLOCK_LEN - 28;
/// The S2 ends its block with the block length instead of a checksum.
const S2_TAIL_MARK: u16 = CALIBRATION_BLOCK_LEN as u16;

/// Why a calibration block cannot be encoded or decoded.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum StatusError {
    /// The calibration does not have the 64 lasers 0..63 the block holds.
    #[error("the calibration block holds lasers 0..63; laser {laser_id} is missing")]
    MissingLaser {
        /// The first missing laser.
        laser_id: u8,
    },
    /// A value does not fit its 16-bit field.
    #[error("laser {laser_id}: {field} = {value} does not fit the block's 16-bit field")]
    OutOfRange {
        /// The laser.
        laser_id: u8,
        /// The field's name.
        field: &'static str,
        /// The value in the field's unit (0.01 deg, mm or x0.1).
        value: f64,
    },
    /// The block does not start with `UNIT#`.
    #[error("calibration block does not start with UNIT#")]
    NoUnitMark,
    /// A laser record's id is not its position.
    #[error("calibration block byte {offset}: laser record {index} has id {laser_id}")]
    LaserIdMismatch {
        /// Record position 0..64.
        index: usize,
        /// The id read.
        laser_id: u8,
        /// Byte offset of the id.
        offset: usize,
    },
    /// The last two bytes are neither the S2's 1820 nor the S3's CRC-16.
    #[error(
        "calibration block tail {found:#06x} is neither 1820 (S2) nor the CRC-16 {crc:#06x} (S3)"
    )]
    BadTail {
        /// The value read.
        found: u16,
        /// The CRC the S3 would have sent.
        crc: u16,
    },
    /// A laser's min intensity exceeds its max.
    #[error("laser {laser_id}: min intensity {min} exceeds max intensity {max}")]
    IntensityBounds {
        /// The laser.
        laser_id: u8,
        /// Min intensity read.
        min: u8,
        /// Max intensity read.
        max: u8,
    },
}

/// Calibration date-time as the unit stores it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BlockDateTime {
    /// Year minus 2000.
    pub year_since_2000: u8,
    /// Month 1-12.
    pub month: u8,
    /// Day 1-31.
    pub day: u8,
    /// Hour 0-23.
    pub hour: u8,
    /// Minute 0-59.
    pub minute: u8,
    /// Second 0-59.
    pub second: u8,
}

/// The non-laser content of a calibration block: header thresholds and the 28-byte tail.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CalibrationBlockMeta {
    /// Upper block noise threshold.
    pub upper_noise_threshold: u8,
    /// Lower block noise threshold.
    pub lower_noise_threshold: u8,
    /// Calibration date, `None` when the unit sends 0xFF bytes (not calibrated).
    pub calibration_date: Option<BlockDateTime>,
    /// Relative humidity at calibration, percent.
    pub humidity_pct: u8,
    /// Configured motor speed, RPM.
    pub motor_rpm: i16,
    /// Field-of-view start, 0.01 deg.
    pub fov_start_centideg: u16,
    /// Field-of-view end, 0.01 deg.
    pub fov_end_centideg: u16,
    /// Operating hours.
    pub life_hours: u16,
    /// The unit's IP address.
    pub ip_source: [u8; 4],
    /// Destination IP address of its packets.
    pub ip_destination: [u8; 4],
    /// Return mode: 0 strongest, 1 last, 2 both.
    pub return_mode: u8,
    /// Status flags: bit 0 lens contaminated, 1 too hot, 2 too cold, 3 voltage low,
    /// 4 voltage high, 5 PPS present, 6 GPS time present.
    pub status_flags: u8,
    /// Laser power level.
    pub power_level: u8,
}

impl Default for CalibrationBlockMeta {
    /// What the simulator sends: a 600 RPM unit with the default Velodyne addresses.
    fn default() -> Self {
        CalibrationBlockMeta {
            upper_noise_threshold: 24,
            lower_noise_threshold: 24,
            calibration_date: Some(BlockDateTime {
                year_since_2000: 11,
                month: 1,
                day: 1,
                hour: 0,
                minute: 0,
                second: 0,
            }),
            humidity_pct: 30,
            motor_rpm: 600,
            fov_start_centideg: 0,
            fov_end_centideg: 36000,
            life_hours: 0,
            ip_source: [192, 168, 3, 43],
            ip_destination: [192, 168, 3, 255],
            return_mode: 0,
            status_flags: 0,
            power_level: 0xA0,
        }
    }
}

/// The unit's calibration block, as the 1820 raw bytes it streams.
#[derive(Clone, PartialEq, Eq)]
pub struct CalibrationBlock {
    bytes: [u8; CALIBRATION_BLOCK_LEN],
}

impl core::fmt::Debug for CalibrationBlock {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.debug_struct("CalibrationBlock")
            .field("head", &&self.bytes[..7])
            .field("meta", &self.meta())
            .finish_non_exhaustive()
    }
}

fn i16_at(b: &[u8], at: usize) -> i16 {
    i16::from_le_bytes([b[at], b[at + 1]])
}

fn u16_at(b: &[u8], at: usize) -> u16 {
    u16::from_le_bytes([b[at], b[at + 1]])
}

/// CRC-16 (polynomial 0x8005, initial value 0, no reflection) over the 64 laser records less
/// their id bytes, as the S3 computes it (velodyne-decoder `crc16` over `x[1:21]` of each
/// 28-byte laser stride).
fn s3_crc(bytes: &[u8; CALIBRATION_BLOCK_LEN]) -> u16 {
    let mut reg: u16 = 0;
    let region = &bytes[LASERS_START..CALIBRATION_BLOCK_LEN - 21];
    for chunk in region.chunks(LASER_STRIDE) {
        for &octet in chunk.get(1..LASER_RECORD_LEN).unwrap_or(&[]) {
            for i in 0..8 {
                let mut top = reg & 0x8000;
                if octet & (0x80 >> i) != 0 {
                    top ^= 0x8000;
                }
                reg <<= 1;
                if top != 0 {
                    reg ^= 0x8005;
                }
            }
        }
    }
    reg
}

impl CalibrationBlock {
    /// Wraps raw block bytes (as assembled from the status cycle) without checking them.
    pub fn from_bytes(bytes: [u8; CALIBRATION_BLOCK_LEN]) -> CalibrationBlock {
        CalibrationBlock { bytes }
    }

    /// The raw bytes.
    pub fn as_bytes(&self) -> &[u8; CALIBRATION_BLOCK_LEN] {
        &self.bytes
    }

    /// Encodes a 64-laser calibration as the unit would stream it: angles rounded to
    /// 0.01 deg, distances to 1 mm, focal slope to 0.1.
    pub fn from_calibration(
        calibration: &Calibration,
        meta: &CalibrationBlockMeta,
    ) -> Result<CalibrationBlock, StatusError> {
        let mut b = [0u8; CALIBRATION_BLOCK_LEN];
        b[..5].copy_from_slice(UNIT_MARK);
        b[5] = meta.upper_noise_threshold;
        b[6] = meta.lower_noise_threshold;
        for id in 0..LASERS as u8 {
            let l = calibration
                .laser(id)
                .ok_or(StatusError::MissingLaser { laser_id: id })?;
            let at = LASERS_START + LASER_STRIDE * id as usize;
            b[at] = id;
            let fields: [(&'static str, f64); 9] = [
                (
                    "vert_correction",
                    l.vert_correction_rad.to_degrees() * 100.0,
                ),
                ("rot_correction", l.rot_correction_rad.to_degrees() * 100.0),
                ("dist_correction", l.dist_correction_m * 1000.0),
                ("dist_correction_x", l.dist_correction_x_m * 1000.0),
                ("dist_correction_y", l.dist_correction_y_m * 1000.0),
                ("vert_offset", l.vert_offset_m * 1000.0),
                ("horiz_offset", l.horiz_offset_m * 1000.0),
                ("focal_distance", l.focal_distance_m * 1000.0),
                ("focal_slope", l.focal_slope * 10.0),
            ];
            for (n, (field, value)) in fields.into_iter().enumerate() {
                let q = value.round();
                if !(i16::MIN as f64..=i16::MAX as f64).contains(&q) {
                    return Err(StatusError::OutOfRange {
                        laser_id: id,
                        field,
                        value,
                    });
                }
                let o = at + 1 + 2 * n;
                b[o..o + 2].copy_from_slice(&(q as i16).to_le_bytes());
            }
            b[at + 19] = l.min_intensity;
            b[at + 20] = l.max_intensity;
        }
        let t = &mut b[TAIL_START..];
        match meta.calibration_date {
            Some(d) => t[..6].copy_from_slice(&[
                d.year_since_2000,
                d.month,
                d.day,
                d.hour,
                d.minute,
                d.second,
            ]),
            None => t[..6].fill(0xFF),
        }
        t[6] = meta.humidity_pct;
        t[7..9].copy_from_slice(&meta.motor_rpm.to_le_bytes());
        t[9..11].copy_from_slice(&meta.fov_start_centideg.to_le_bytes());
        t[11..13].copy_from_slice(&meta.fov_end_centideg.to_le_bytes());
        t[13..15].copy_from_slice(&meta.life_hours.to_le_bytes());
        t[15..19].copy_from_slice(&meta.ip_source);
        t[19..23].copy_from_slice(&meta.ip_destination);
        t[23] = meta.return_mode;
        t[24] = meta.status_flags;
        t[25] = meta.power_level;
        t[26..28].copy_from_slice(&S2_TAIL_MARK.to_le_bytes());
        Ok(CalibrationBlock { bytes: b })
    }

    /// Checks the block's structure: `UNIT#`, laser ids 0..63 in place, and the tail's
    /// 1820 (S2) or CRC-16 (S3).
    pub fn check(&self) -> Result<(), StatusError> {
        let b = &self.bytes;
        if &b[..5] != UNIT_MARK {
            return Err(StatusError::NoUnitMark);
        }
        for index in 0..LASERS {
            let offset = LASERS_START + LASER_STRIDE * index;
            if b[offset] as usize != index {
                return Err(StatusError::LaserIdMismatch {
                    index,
                    laser_id: b[offset],
                    offset,
                });
            }
        }
        let found = u16_at(b, CALIBRATION_BLOCK_LEN - 2);
        if found != S2_TAIL_MARK {
            let crc = s3_crc(b);
            if found != crc {
                return Err(StatusError::BadTail { found, crc });
            }
        }
        Ok(())
    }

    /// The header and tail fields.
    pub fn meta(&self) -> CalibrationBlockMeta {
        let b = &self.bytes;
        let t = &b[TAIL_START..];
        let calibration_date = if t[..6].iter().all(|&x| x != 0xFF) {
            Some(BlockDateTime {
                year_since_2000: t[0],
                month: t[1],
                day: t[2],
                hour: t[3],
                minute: t[4],
                second: t[5],
            })
        } else {
            None
        };
        CalibrationBlockMeta {
            upper_noise_threshold: b[5],
            lower_noise_threshold: b[6],
            calibration_date,
            humidity_pct: t[6],
            motor_rpm: i16_at(t, 7),
            fov_start_centideg: u16_at(t, 9),
            fov_end_centideg: u16_at(t, 11),
            life_hours: u16_at(t, 13),
            ip_source: [t[15], t[16], t[17], t[18]],
            ip_destination: [t[19], t[20], t[21], t[22]],
            return_mode: t[23],
            status_flags: t[24],
            power_level: t[25],
        }
    }

    /// Decodes the 64 lasers (after [`CalibrationBlock::check`]): 0.01 deg -> rad,
    /// mm -> m, x0.1 -> focal slope; 2 mm distance resolution (the S2's; the block does not
    /// carry it); two-point correction where both near-point corrections are non-zero.
    pub fn to_calibration(&self) -> Result<Calibration, StatusError> {
        self.check()?;
        let b = &self.bytes;
        let mut lasers = Vec::with_capacity(LASERS);
        for id in 0..LASERS {
            let at = LASERS_START + LASER_STRIDE * id;
            let f = |n: usize| i16_at(b, at + 1 + 2 * n) as f64;
            let (min, max) = (b[at + 19], b[at + 20]);
            if min > max {
                return Err(StatusError::IntensityBounds {
                    laser_id: id as u8,
                    min,
                    max,
                });
            }
            let dist_correction_x_m = f(3) * 0.001;
            let dist_correction_y_m = f(4) * 0.001;
            lasers.push(LaserCalibration {
                laser_id: id as u8,
                vert_correction_rad: (f(0) * 0.01).to_radians(),
                rot_correction_rad: (f(1) * 0.01).to_radians(),
                dist_correction_m: f(2) * 0.001,
                dist_correction_x_m,
                dist_correction_y_m,
                vert_offset_m: f(5) * 0.001,
                horiz_offset_m: f(6) * 0.001,
                focal_distance_m: f(7) * 0.001,
                focal_slope: f(8) * 0.1,
                min_intensity: min,
                max_intensity: max,
                two_pt_correction_available: LaserCalibration::two_pt_rule(
                    dist_correction_x_m,
                    dist_correction_y_m,
                ),
            });
        }
        Ok(Calibration {
            distance_resolution_m: 0.002,
            lasers,
            source: CalibrationSource::StatusBlock,
        })
    }
}

/// The unit's clock and health as the header packets of the status cycle report them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct UnitStatus {
    /// Hour 0-23 (GPS time when synchronised).
    pub hour: u8,
    /// Minute 0-59.
    pub minute: u8,
    /// Second 0-59.
    pub second: u8,
    /// Day of month 1-31.
    pub day: u8,
    /// Month 1-12.
    pub month: u8,
    /// Year minus 2000.
    pub year_since_2000: u8,
    /// GPS state byte (`G`).
    pub gps_status: u8,
    /// Temperature byte (`T`), degrees Celsius.
    pub temperature_c: u8,
    /// Firmware version byte (`V`).
    pub firmware_version: u8,
}

impl UnitStatus {
    /// What a simulated unit reports at `sensor_us` microseconds of its clock (the simulator
    /// and the test pattern): the clock started at 2011-01-01 23:00 (so the hourly wrap rolls
    /// into the next day's hour 0), no GPS, 40 C, firmware 0x38.
    pub fn simulated(sensor_us: f64) -> UnitStatus {
        let seconds = (sensor_us.max(0.0) / 1e6) as u64;
        UnitStatus {
            hour: ((23 + seconds / 3600) % 24) as u8,
            minute: ((seconds / 60) % 60) as u8,
            second: (seconds % 60) as u8,
            day: 1,
            month: 1,
            year_since_2000: 11,
            gps_status: 0,
            temperature_c: 40,
            firmware_version: 0x38,
        }
    }

    /// The value sent with header type `ty` (one of [`HEADER_TYPES`]).
    pub fn value_of(&self, ty: u8) -> Option<u8> {
        Some(match ty {
            b'H' => self.hour,
            b'M' => self.minute,
            b'S' => self.second,
            b'D' => self.day,
            b'N' => self.month,
            b'Y' => self.year_since_2000,
            b'G' => self.gps_status,
            b'T' => self.temperature_c,
            b'V' => self.firmware_version,
            _ => return None,
        })
    }

    fn set(&mut self, ty: u8, value: u8) {
        match ty {
            b'H' => self.hour = value,
            b'M' => self.minute = value,
            b'S' => self.second = value,
            b'D' => self.day = value,
            b'N' => self.month = value,
            b'Y' => self.year_since_2000 = value,
            b'G' => self.gps_status = value,
            b'T' => self.temperature_c = value,
            b'V' => self.firmware_version = value,
            _ => {}
        }
    }
}

/// Produces the status bytes of each packet of an endless stream, the way an S2 sends them.
#[derive(Debug, Clone)]
pub struct StatusCycleEncoder {
    block: CalibrationBlock,
}

impl StatusCycleEncoder {
    /// An encoder streaming `block`.
    pub fn new(block: CalibrationBlock) -> StatusCycleEncoder {
        StatusCycleEncoder { block }
    }

    /// The block being streamed.
    pub fn block(&self) -> &CalibrationBlock {
        &self.block
    }

    /// (status type, status value) of packet number `packet_index` (counted from any start
    /// aligned with a block: packet 0 sends `H` and the block's first bytes follow in packets
    /// 9..16), given the unit's clock and health at that packet.
    pub fn status_bytes(&self, packet_index: u64, unit: &UnitStatus) -> (u8, u8) {
        let in_cycle = (packet_index % PACKETS_PER_CYCLE as u64) as usize;
        let cycle = ((packet_index / PACKETS_PER_CYCLE as u64) % CYCLES_PER_BLOCK as u64) as usize;
        if in_cycle < HEADER_TYPES.len() {
            let ty = HEADER_TYPES[in_cycle];
            (ty, unit.value_of(ty).unwrap_or(0))
        } else {
            let n = in_cycle - HEADER_TYPES.len();
            (
                BLOCK_TYPES[n],
                self.block.bytes[cycle * BLOCK_BYTES_PER_CYCLE + n],
            )
        }
    }
}

/// Recovers the calibration block and unit status from the status bytes of a packet stream.
///
/// Feed every data packet's (type, value) in arrival order. Cycles are recognised by their
/// types, not by counting from the start, so the stream may begin anywhere. A lost packet
/// (a type out of sequence) discards the partial pass; the block is returned only when 260
/// consecutive intact cycles starting at `UNIT#` pass [`CalibrationBlock::check`], so a
/// missing whole cycle (invisible in the types) shows up as misplaced laser ids and is
/// rejected too. Returns the block again after every further intact pass.
#[derive(Debug, Clone)]
pub struct StatusCycleAssembler {
    /// The last up-to-260 complete 7-byte groups of an unbroken run of cycles.
    groups: std::collections::VecDeque<[u8; BLOCK_BYTES_PER_CYCLE]>,
    /// Position in the 16-packet cycle expected next, once synchronised.
    expected: Option<usize>,
    group: [u8; BLOCK_BYTES_PER_CYCLE],
    unit: UnitStatus,
    headers_seen: u16,
    unit_complete: bool,
    blocks_found: u64,
    sequence_breaks: u64,
}

impl Default for StatusCycleAssembler {
    fn default() -> Self {
        StatusCycleAssembler::new()
    }
}

fn cycle_position(ty: u8) -> Option<usize> {
    HEADER_TYPES
        .iter()
        .chain(BLOCK_TYPES.iter())
        .position(|&t| t == ty)
}

impl StatusCycleAssembler {
    /// An assembler that has seen nothing.
    pub fn new() -> StatusCycleAssembler {
        StatusCycleAssembler {
            groups: std::collections::VecDeque::with_capacity(CYCLES_PER_BLOCK + 1),
            expected: None,
            group: [0; BLOCK_BYTES_PER_CYCLE],
            unit: UnitStatus::default(),
            headers_seen: 0,
            unit_complete: false,
            blocks_found: 0,
            sequence_breaks: 0,
        }
    }

    /// Feeds one packet's status bytes; returns the calibration block when a full, valid
    /// pass has just been completed.
    pub fn push(&mut self, status_type: u8, status_value: u8) -> Option<CalibrationBlock> {
        let Some(pos) = cycle_position(status_type) else {
            // Not an S2 status type (an HDL-32E's factory bytes, an S3's 'W', or noise):
            // the sequence is broken.
            self.resync(None);
            return None;
        };
        match self.expected {
            Some(e) if e == pos => {}
            Some(_) => {
                self.resync(Some(pos));
                if pos != 0 {
                    return None;
                }
            }
            None => {
                // Synchronise on the first header: earlier block bytes of an unknown cycle
                // cannot be placed.
                if pos != 0 {
                    return None;
                }
            }
        }
        self.expected = Some((pos + 1) % PACKETS_PER_CYCLE);
        if pos < HEADER_TYPES.len() {
            self.unit.set(status_type, status_value);
            self.headers_seen |= 1 << pos;
            if self.headers_seen == (1 << HEADER_TYPES.len()) - 1 {
                self.unit_complete = true;
            }
            return None;
        }
        let n = pos - HEADER_TYPES.len();
        self.group[n] = status_value;
        if n + 1 < BLOCK_BYTES_PER_CYCLE {
            return None;
        }
        self.groups.push_back(self.group);
        if self.groups.len() > CYCLES_PER_BLOCK {
            self.groups.pop_front();
        }
        if self.groups.len() == CYCLES_PER_BLOCK && &self.groups[0][..5] == UNIT_MARK {
            let mut bytes = [0u8; CALIBRATION_BLOCK_LEN];
            for (i, g) in self.groups.iter().enumerate() {
                bytes[i * BLOCK_BYTES_PER_CYCLE..(i + 1) * BLOCK_BYTES_PER_CYCLE]
                    .copy_from_slice(g);
            }
            let block = CalibrationBlock::from_bytes(bytes);
            match block.check() {
                Ok(()) => {
                    self.blocks_found += 1;
                    return Some(block);
                }
                Err(e) => log::debug!("status cycle: discarding a pass: {e}"),
            }
        }
        None
    }

    fn resync(&mut self, pos: Option<usize>) {
        if self.expected.is_some() {
            self.sequence_breaks += 1;
        }
        self.groups.clear();
        self.headers_seen = 0;
        self.expected = match pos {
            Some(0) => Some(0),
            _ => None,
        };
    }

    /// The unit's clock and health from the latest complete header run, if any.
    pub fn unit_status(&self) -> Option<UnitStatus> {
        self.unit_complete.then_some(self.unit)
    }

    /// Valid blocks assembled so far.
    pub fn blocks_found(&self) -> u64 {
        self.blocks_found
    }

    /// Times the type sequence broke (lost or foreign packets) after synchronising.
    pub fn sequence_breaks(&self) -> u64 {
        self.sequence_breaks
    }
}

#[cfg(test)]
mod tests {
    use super::super::calibration::CalibrationTolerance;
    use super::*;
    use crate::test_files::*;

    fn sztaki() -> Calibration {
        Calibration::from_db_xml(SZTAKI_XML).expect("sztaki")
    }

    fn unit() -> UnitStatus {
        UnitStatus {
            hour: 13,
            minute: 37,
            second: 5,
            day: 13,
            month: 12,
            year_since_2000: 25,
            gps_status: 0,
            temperature_c: 41,
            firmware_version: 0x15,
        }
    }

    #[test]
    fn block_layout_is_as_documented() {
        let block = CalibrationBlock::from_calibration(&sztaki(), &CalibrationBlockMeta::default())
            .expect("encode");
        let b = block.as_bytes();
        assert_eq!(&b[..5], b"UNIT#");
        assert_eq!(b[7], 0);
        assert_eq!(b[7 + 28 * 63], 63);
        assert_eq!(u16_at(b, 1818), 1820);
        // Laser 62's vertical correction -12.416959 deg -> -1242.
        assert_eq!(i16_at(b, 7 + 28 * 62 + 1), -1242);
        block.check().expect("valid");
        assert_eq!(block.meta(), CalibrationBlockMeta::default());
    }

    #[test]
    fn calibration_survives_the_block_within_its_quantisation() {
        let cal = sztaki();
        let block = CalibrationBlock::from_calibration(&cal, &CalibrationBlockMeta::default())
            .expect("encode");
        let back = block.to_calibration().expect("decode");
        let diffs = cal.compare_with(&back, &CalibrationTolerance::STATUS_BLOCK);
        assert!(diffs.is_empty(), "{diffs:#?}");
        assert!(
            cal.compare_with(&back, &CalibrationTolerance::PRINTING)
                .len()
                > 64
        );
    }

    #[test]
    fn status_cycle_round_trip_through_4160_packets() {
        let cal = sztaki();
        let block = CalibrationBlock::from_calibration(&cal, &CalibrationBlockMeta::default())
            .expect("encode");
        let enc = StatusCycleEncoder::new(block.clone());
        let mut asm = StatusCycleAssembler::new();
        let mut found = Vec::new();
        // Start mid-cycle and mid-block: packet 1234 of the block.
        for i in 1234..1234 + 2 * PACKETS_PER_BLOCK as u64 {
            let (ty, value) = enc.status_bytes(i, &unit());
            if let Some(b) = asm.push(ty, value) {
                found.push((i, b));
            }
        }
        // The first complete pass starting at UNIT# ends with packet 2*4160 - 1.
        assert_eq!(
            found.len(),
            1,
            "{:?}",
            found.iter().map(|f| f.0).collect::<Vec<_>>()
        );
        assert_eq!(found[0].0, 2 * PACKETS_PER_BLOCK as u64 - 1);
        assert_eq!(found[0].1, block);
        assert_eq!(asm.unit_status(), Some(unit()));
        let back = found[0].1.to_calibration().expect("decode");
        assert!(cal.compare(&back).is_empty());

        // A stream that starts with the block needs exactly 4160 packets.
        let mut asm = StatusCycleAssembler::new();
        let first = (0..PACKETS_PER_BLOCK as u64).find_map(|i| {
            let (ty, value) = enc.status_bytes(i, &unit());
            asm.push(ty, value).map(|_| i)
        });
        assert_eq!(first, Some(PACKETS_PER_BLOCK as u64 - 1));
    }

    #[test]
    fn lost_packets_wait_for_the_next_full_pass() {
        let block = CalibrationBlock::from_calibration(&sztaki(), &CalibrationBlockMeta::default())
            .expect("encode");
        let enc = StatusCycleEncoder::new(block.clone());
        let mut asm = StatusCycleAssembler::new();
        let mut found = Vec::new();
        let n = PACKETS_PER_BLOCK as u64;
        for i in 0..3 * n {
            // Lose one block-carrying packet in the first pass, and one whole cycle (invisible
            // in the type sequence) in the second.
            if i == 2000 || (n + 1600..n + 1616).contains(&i) {
                continue;
            }
            let (ty, value) = enc.status_bytes(i, &unit());
            if let Some(b) = asm.push(ty, value) {
                found.push(i);
                assert_eq!(b, block);
            }
        }
        assert_eq!(found, vec![3 * n - 1]);
        assert!(asm.sequence_breaks() >= 1);
    }

    #[test]
    fn foreign_status_bytes_never_make_a_block() {
        let mut asm = StatusCycleAssembler::new();
        for i in 0..10_000u32 {
            // HDL-32E: constant return-mode and factory bytes.
            assert!(asm.push(0x37, 0x21).is_none());
            assert!(asm.push(b'0' + (i % 10) as u8, i as u8).is_none());
        }
        assert_eq!(asm.unit_status(), None);
    }

    #[test]
    fn corrupt_blocks_are_refused() {
        let block = CalibrationBlock::from_calibration(&sztaki(), &CalibrationBlockMeta::default())
            .expect("encode");
        let mut bytes = *block.as_bytes();
        bytes[7 + 28 * 10] = 11;
        assert!(matches!(
            CalibrationBlock::from_bytes(bytes).to_calibration(),
            Err(StatusError::LaserIdMismatch { index: 10, .. })
        ));
        let mut bytes = *block.as_bytes();
        bytes[1818] = 0;
        assert!(matches!(
            CalibrationBlock::from_bytes(bytes).check(),
            Err(StatusError::BadTail { .. })
        ));
        let mut bytes = *block.as_bytes();
        bytes[0] = b'X';
        assert_eq!(
            CalibrationBlock::from_bytes(bytes).check(),
            Err(StatusError::NoUnitMark)
        );
        let mut partial = sztaki();
        partial.lasers.remove(5);
        assert_eq!(
            CalibrationBlock::from_calibration(&partial, &CalibrationBlockMeta::default()),
            Err(StatusError::MissingLaser { laser_id: 5 })
        );
    }

    #[test]
    fn s3_crc_tail_is_accepted() {
        let block = CalibrationBlock::from_calibration(&sztaki(), &CalibrationBlockMeta::default())
            .expect("encode");
        let mut bytes = *block.as_bytes();
        let crc = s3_crc(&bytes);
        bytes[1818..].copy_from_slice(&crc.to_le_bytes());
        CalibrationBlock::from_bytes(bytes)
            .check()
            .expect("S3 CRC tail");
    }
}
