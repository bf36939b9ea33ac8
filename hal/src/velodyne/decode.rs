//! From returns to points: the vendor-manual model, as velodyne-decoder 3.1.0 implements it.
//!
//! For laser c with raw distance r (0 = no return) at encoder azimuth A (VELODYNE.md):
//!
//! - m = r * distance_resolution; the range filter applies to m + dist_correction.
//! - The azimuth is interpolated to the laser's firing time, A' = A + rate * (t_firing -
//!   t_firing_start), with `rate` the encoder advance from block 0 to block 11 divided by the
//!   time between their first firings; theta = A' - rot_correction.
//! - Two-point range correction when available and m < 25.04 m; then the sensor-frame point
//!   (x right, y forward, z up) with the horizontal offset perpendicular to the beam and the
//!   vertical offset added to z.
//! - Intensity: raw + 256 * focal_slope * |(1 - focal_distance/131)^2 - (1 - r/65535)^2|,
//!   clamped to the laser's [min, max].
//!
//! Where VELODYNE.md is silent we follow velodyne-decoder so that the two agree to well
//! under a millimetre:
//!
//! - The interpolated azimuth is rounded to a whole centidegree and looked up in a 36000-entry
//!   sin/cos table (`wrap(float)`: lround to nearest, ties away from zero). Rounding costs up
//!   to 0.005 deg (4.4 mm at 50 m) against exact interpolation; matching the peer's rounding
//!   bit for bit is what makes the two decoders agree at all ranges. The peer rounds after
//!   adding 36000 in single precision, where the step is 1/128 centidegree, so a value that
//!   close to a half rounds either way; we add in the same order and round the same way.
//! - All arithmetic is single precision, in the peer's order of operations, with its timing
//!   table ([`Model::timing_table_s`]) and its rotation-rate formula.
//! - Range limits default to 0.1 m and 250 m, both inclusive, on the corrected range.
//! - A laser with no calibration (disabled in the db.xml) yields no points.
//!
//! One deliberate difference: velodyne-decoder takes any 64E packet whose blocks 0 and 2
//! share an azimuth for dual return, so a stopped or barely turning head decodes as pairs
//! of strongest/last returns there. We call a packet dual only when all three firings repeat
//! and the head moves between them ([`Packet::looks_dual_return`]), and reject it; a packet
//! from a stopped head decodes as the single returns it holds.
//!
//! Checked against velodyne-decoder 3.1.0 on the real HDL-32E capture and on 2600 random
//! 64E packets (sztaki and utexas calibrations, ranges across the 25.04 m two-point limit and
//! past both range limits, azimuth wraps): the same points, bit for bit.
//!
//! Differences from the ROS1 driver (rawdata.cc), which we do not follow: it does not
//! interpolate 64E azimuths, extrapolates the two-point correction past 25.04 m, computes z
//! from the y-corrected range, applies the offsets inside the range and divides a metre
//! focal distance by 13100 (ros-drivers/velodyne#499).

use super::calibration::{Calibration, CalibrationError};
use super::model::Model;
use super::packet::{
    Bank, Block, Packet, PacketError, AZIMUTH_UNITS_PER_REV, BLOCKS_PER_PACKET, BLOCK_ID_LOWER,
    MICROS_PER_HOUR, RETURNS_PER_BLOCK, TIMESTAMP_OFFSET,
};
use core::mem::MaybeUninit;

/// HDL-32E return-mode byte (offset 1204) for dual return.
const HDL32E_RETURN_MODE_DUAL: u8 = 0x39;
/// Two-point calibration geometry from the HDL-64E manual, metres.
const FAR_POINT_M: f32 = 25.04;
const NEAR_POINT_X_M: f32 = 2.40;
const NEAR_POINT_Y_M: f32 = 1.93;
const AZIMUTH_UNITS: usize = AZIMUTH_UNITS_PER_REV as usize;
const BLOCK_LEN: usize = Block::<&[u8]>::LEN;

/// One measured point in the sensor frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Point {
    /// Metres, to the right (sensor frame: x right, y forward, z up).
    pub x: f32,
    /// Metres, forward (azimuth 0 is +y; azimuth grows clockwise seen from above).
    pub y: f32,
    /// Metres, up.
    pub z: f32,
    /// Corrected range: raw distance times resolution plus the laser's far-point
    /// correction (the quantity the range limits apply to), metres. Not |(x, y, z)|: the
    /// near-point and offset corrections move the point, not this number.
    pub distance_m: f32,
    /// Firing time in microseconds. Straight from [`PointDecoder::decode_packet`]: after the
    /// packet's timestamp. Inside a [`crate::velodyne::scan::Scan`]: after the scan's first
    /// firing (`Scan::t_first_us`).
    pub t_us: f32,
    /// Encoder azimuth interpolated to this laser's firing time and rounded to 0.01 deg,
    /// before the laser's rotational correction; 0..36000.
    pub azimuth_centideg: u16,
    /// Corrected intensity (raw plus the focal-distance correction, clamped to the laser's
    /// bounds), in the single precision velodyne-decoder computes it. Kept fractional: the
    /// correction is a calibrated gain, and rounding it would lose the agreement with the
    /// vendor model the peer test checks exactly.
    pub intensity: f32,
    /// Laser id (position in the packet: 0-31 upper, 32-63 lower).
    pub laser: u8,
    /// Ring: 0 for the laser with the lowest elevation, increasing upwards.
    pub ring: u8,
}

impl Point {
    /// The point in the ROS frame (x forward, y left, z up): (y, -x, z).
    pub fn ros_xyz(&self) -> [f32; 3] {
        [self.y, -self.x, self.z]
    }
}

/// Decoder settings that are not calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecoderOptions {
    /// Points with a corrected range below this are dropped (velodyne-decoder: 0.1 m).
    pub min_range_m: f32,
    /// Points with a corrected range above this are dropped (velodyne-decoder: 250 m).
    pub max_range_m: f32,
}

impl Default for DecoderOptions {
    fn default() -> Self {
        DecoderOptions {
            min_range_m: 0.1,
            max_range_m: 250.0,
        }
    }
}

/// Per-laser constants, in the peer's single precision.
#[derive(Debug, Clone, Copy, Default)]
struct LaserTable {
    /// Corrected ranges below this are dropped; +inf for a laser without calibration.
    min_range: f32,
    max_range: f32,
    laser: u8,
    cos_vert: f32,
    sin_vert: f32,
    cos_rot: f32,
    sin_rot: f32,
    dist: f32,
    dist_x: f32,
    dist_y: f32,
    vert_offset: f32,
    horiz_offset: f32,
    two_pt: bool,
    /// (1 - focal_distance/131)^2.
    focal_term: f32,
    /// 256 * focal_slope.
    focal_gain: f32,
    min_intensity: f32,
    max_intensity: f32,
    ring: u8,
}

/// Whether the running CPU has AVX2 (always false off x86-64).
fn cpu_has_avx2() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx2")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// The constants of one bank's 32 lasers, field by field, so that the per-block loops run
/// over contiguous arrays and the compiler can vectorise them.
#[derive(Debug, Clone)]
struct BankTable {
    min_range: [f32; RETURNS_PER_BLOCK],
    max_range: [f32; RETURNS_PER_BLOCK],
    cos_vert: [f32; RETURNS_PER_BLOCK],
    sin_vert: [f32; RETURNS_PER_BLOCK],
    cos_rot: [f32; RETURNS_PER_BLOCK],
    sin_rot: [f32; RETURNS_PER_BLOCK],
    dist: [f32; RETURNS_PER_BLOCK],
    dist_x: [f32; RETURNS_PER_BLOCK],
    dist_y: [f32; RETURNS_PER_BLOCK],
    vert_offset: [f32; RETURNS_PER_BLOCK],
    horiz_offset: [f32; RETURNS_PER_BLOCK],
    two_pt: [bool; RETURNS_PER_BLOCK],
    focal_term: [f32; RETURNS_PER_BLOCK],
    focal_gain: [f32; RETURNS_PER_BLOCK],
    min_intensity: [f32; RETURNS_PER_BLOCK],
    max_intensity: [f32; RETURNS_PER_BLOCK],
    laser: [u8; RETURNS_PER_BLOCK],
    ring: [u8; RETURNS_PER_BLOCK],
}

impl BankTable {
    fn new(lasers: &[LaserTable; RETURNS_PER_BLOCK]) -> BankTable {
        macro_rules! column {
            ($f:ident) => {
                core::array::from_fn(|j| lasers[j].$f)
            };
        }
        BankTable {
            min_range: column!(min_range),
            max_range: column!(max_range),
            cos_vert: column!(cos_vert),
            sin_vert: column!(sin_vert),
            cos_rot: column!(cos_rot),
            sin_rot: column!(sin_rot),
            dist: column!(dist),
            dist_x: column!(dist_x),
            dist_y: column!(dist_y),
            vert_offset: column!(vert_offset),
            horiz_offset: column!(horiz_offset),
            two_pt: column!(two_pt),
            focal_term: column!(focal_term),
            focal_gain: column!(focal_gain),
            min_intensity: column!(min_intensity),
            max_intensity: column!(max_intensity),
            laser: column!(laser),
            ring: column!(ring),
        }
    }
}

/// Turns data packets into points, with every table precomputed (no allocation per packet
/// beyond the caller's output vector growing).
#[derive(Debug, Clone)]
pub struct PointDecoder {
    model: Model,
    options: DecoderOptions,
    distance_resolution_m: f32,
    /// Per-laser constants by bank (upper, lower) and position in the block.
    banks: Box<[BankTable; 2]>,
    /// (cos, sin) of each whole-centidegree azimuth.
    azimuth_table: Box<[[f32; 2]; AZIMUTH_UNITS]>,
    /// Seconds from the firing's start (its first block's first laser) to each laser's firing.
    dt_s: [[f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET],
    /// Microseconds from the packet timestamp to each laser's firing.
    t_offset_us: [[f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET],
    /// Seconds from block 0's first firing to block 11's, the rotation-rate baseline.
    rate_baseline_s: f32,
    /// The CPU has AVX2: the block loops run in 256-bit lanes (about 20% faster here).
    /// Runtime detection instead of a build flag, so one binary runs on any x86-64 cart
    /// computer. No FMA: fused multiply-adds round differently, and the decoder must agree
    /// with the vendor model (and velodyne-decoder) to the last bit of the azimuth rounding.
    avx2: bool,
}

impl PointDecoder {
    /// A decoder for `model` with `calibration` and default options.
    pub fn new(model: Model, calibration: &Calibration) -> Result<PointDecoder, CalibrationError> {
        PointDecoder::with_options(model, calibration, DecoderOptions::default())
    }

    /// A decoder with explicit options. Fails if the calibration is invalid or names a laser
    /// the model does not have.
    pub fn with_options(
        model: Model,
        calibration: &Calibration,
        options: DecoderOptions,
    ) -> Result<PointDecoder, CalibrationError> {
        calibration.validate()?;
        let absent = LaserTable {
            min_range: f32::INFINITY,
            max_range: f32::NEG_INFINITY,
            ..LaserTable::default()
        };
        let mut banks = [[absent; RETURNS_PER_BLOCK]; 2];
        let rings = calibration.rings();
        for (l, &ring) in calibration.lasers.iter().zip(&rings) {
            if l.laser_id as usize >= model.lasers() {
                return Err(CalibrationError::Field {
                    file: calibration.source.to_string(),
                    line: None,
                    laser: Some(l.laser_id as usize),
                    field: "laser_id".into(),
                    problem: format!("the {model} has only {} lasers", model.lasers()),
                });
            }
            let vert = l.vert_correction_rad as f32;
            let rot = l.rot_correction_rad as f32;
            let focal = 1.0 - l.focal_distance_m as f32 / 131.0;
            let id = l.laser_id as usize;
            banks[id / RETURNS_PER_BLOCK][id % RETURNS_PER_BLOCK] = LaserTable {
                min_range: options.min_range_m,
                max_range: options.max_range_m,
                laser: l.laser_id,
                cos_vert: vert.cos(),
                sin_vert: vert.sin(),
                cos_rot: rot.cos(),
                sin_rot: rot.sin(),
                dist: l.dist_correction_m as f32,
                dist_x: l.dist_correction_x_m as f32,
                dist_y: l.dist_correction_y_m as f32,
                vert_offset: l.vert_offset_m as f32,
                horiz_offset: l.horiz_offset_m as f32,
                two_pt: l.two_pt_correction_available,
                focal_term: focal * focal,
                focal_gain: 256.0 * l.focal_slope as f32,
                min_intensity: l.min_intensity as f32,
                max_intensity: l.max_intensity as f32,
                ring,
            };
        }
        if calibration.lasers.len() < model.lasers() {
            log::info!(
                "{}: {} of the {model}'s {} lasers calibrated; the others yield no points",
                calibration.source,
                calibration.lasers.len(),
                model.lasers()
            );
        }

        // velodyne-decoder: 0.01f * index * (float)(M_PI / 180), then cosf/sinf.
        let deg_to_rad = (std::f64::consts::PI / 180.0) as f32;
        let mut azimuth_table = Box::new([[0f32; 2]; AZIMUTH_UNITS]);
        for (i, cs) in azimuth_table.iter_mut().enumerate() {
            let a = 0.01f32 * i as f32 * deg_to_rad;
            *cs = [a.cos(), a.sin()];
        }

        let timing = model.timing_table_s();
        let mut dt_s = [[0f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET];
        let mut t_offset_us = [[0f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET];
        for k in 0..BLOCKS_PER_PACKET {
            let t0 = timing[model.firing_start_block(k)][0];
            for j in 0..RETURNS_PER_BLOCK {
                dt_s[k][j] = timing[k][j] - t0;
                t_offset_us[k][j] = model.firing_offset_us(k, j) as f32;
            }
        }
        Ok(PointDecoder {
            model,
            options,
            distance_resolution_m: calibration.distance_resolution_m as f32,
            banks: Box::new([BankTable::new(&banks[0]), BankTable::new(&banks[1])]),
            azimuth_table,
            dt_s,
            t_offset_us,
            rate_baseline_s: timing[BLOCKS_PER_PACKET - 1][0] - timing[0][0],
            avx2: cpu_has_avx2(),
        })
    }

    /// The sensor model decoded.
    pub fn model(&self) -> Model {
        self.model
    }

    /// The options in force.
    pub fn options(&self) -> DecoderOptions {
        self.options
    }

    /// Checks that `packet` can be decoded for this model: exact length, known block ids the
    /// model sends, azimuths below 36000, a timestamp below one hour, and not the dual-return
    /// layout.
    pub fn validate<T: AsRef<[u8]>>(&self, packet: &Packet<T>) -> Result<(), PacketError> {
        packet.check_len()?;
        for k in 0..BLOCKS_PER_PACKET {
            let block_id = packet.block_id(k);
            let offset = super::packet::block_offset(k);
            match Bank::from_block_id(block_id) {
                None => {
                    return Err(PacketError::UnknownBlockId {
                        block: k,
                        offset,
                        block_id,
                    })
                }
                Some(bank) if !self.model.has_bank(bank) => {
                    return Err(PacketError::UnexpectedBank {
                        block: k,
                        offset,
                        block_id,
                        model: self.model.name(),
                    })
                }
                Some(_) => {}
            }
            let azimuth_centideg = packet.azimuth_centideg(k);
            if azimuth_centideg >= AZIMUTH_UNITS_PER_REV {
                return Err(PacketError::AzimuthOutOfRange {
                    block: k,
                    offset: offset + 2,
                    azimuth_centideg,
                });
            }
        }
        let timestamp_us = packet.timestamp_us();
        if timestamp_us >= MICROS_PER_HOUR {
            return Err(PacketError::TimestampOutOfRange {
                offset: TIMESTAMP_OFFSET,
                timestamp_us,
            });
        }
        let dual = match self.model {
            Model::Hdl64eS2 => packet.looks_dual_return(),
            Model::Hdl32e => {
                packet.status_type() == HDL32E_RETURN_MODE_DUAL || {
                    // Firmware before 2.2.20 leaves the mode byte unset; dual mode still
                    // sends each firing twice.
                    let az = |k| packet.azimuth_centideg(k);
                    (0..6).all(|f| az(2 * f) == az(2 * f + 1)) && az(0) != az(2)
                }
            }
        };
        if dual {
            return Err(PacketError::DualReturn {
                azimuth_centideg: packet.azimuth_centideg(0),
            });
        }
        Ok(())
    }

    /// Encoder rotation rate over the packet in centidegrees per second, as velodyne-decoder
    /// computes it: the azimuth advance from block 0 to block 11 (wrapped to 0..36000) over
    /// the time between their first firings. Call on a validated packet.
    #[inline]
    pub fn rotation_rate_centideg_per_s<T: AsRef<[u8]>>(&self, packet: &Packet<T>) -> f32 {
        let first = packet.azimuth_centideg(0) as i32;
        let last = packet.azimuth_centideg(BLOCKS_PER_PACKET - 1) as i32;
        let advance = (last - first + 36_000) % 36_000;
        advance as f32 / self.rate_baseline_s
    }

    /// Decodes every return of a packet, appending points to `out` in block then laser
    /// order; returns how many were appended. Nothing is appended if the packet is invalid.
    pub fn decode_packet<T: AsRef<[u8]>>(
        &self,
        packet: &Packet<T>,
        out: &mut Vec<Point>,
    ) -> Result<usize, PacketError> {
        self.validate(packet)?;
        let before = out.len();
        let rate = self.rotation_rate_centideg_per_s(packet);
        self.decode_blocks(packet, 0..BLOCKS_PER_PACKET, rate, 0.0, out);
        Ok(out.len() - before)
    }

    /// Decodes raw payload bytes (see [`PointDecoder::decode_packet`]).
    pub fn decode_bytes(&self, payload: &[u8], out: &mut Vec<Point>) -> Result<usize, PacketError> {
        self.decode_packet(&Packet::new_unchecked(payload), out)
    }

    /// Decodes `blocks` of a validated packet with the packet's rotation `rate`, appending
    /// to `out`; each point's `t_us` is `t_shift_us` plus its firing offset after the packet
    /// timestamp.
    pub(crate) fn decode_blocks<T: AsRef<[u8]>>(
        &self,
        packet: &Packet<T>,
        blocks: core::ops::Range<usize>,
        rate: f32,
        t_shift_us: f32,
        out: &mut Vec<Point>,
    ) {
        #[cfg(target_arch = "x86_64")]
        if self.avx2 {
            // SAFETY: `avx2` is set only when the running CPU reports AVX2.
            unsafe { self.decode_blocks_avx2(packet.as_bytes(), blocks, rate, t_shift_us, out) };
            return;
        }
        self.decode_blocks_any(packet.as_bytes(), blocks, rate, t_shift_us, out);
    }

    /// [`PointDecoder::decode_blocks`] compiled for AVX2.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn decode_blocks_avx2(
        &self,
        bytes: &[u8],
        blocks: core::ops::Range<usize>,
        rate: f32,
        t_shift_us: f32,
        out: &mut Vec<Point>,
    ) {
        self.decode_blocks_any(bytes, blocks, rate, t_shift_us, out);
    }

    /// The block loop; inlined into each instruction-set variant.
    #[inline(always)]
    fn decode_blocks_any(
        &self,
        bytes: &[u8],
        blocks: core::ops::Range<usize>,
        rate: f32,
        t_shift_us: f32,
        out: &mut Vec<Point>,
    ) {
        // Each block's kept points are compacted straight into `out`'s spare capacity: no
        // default-filled points written first, no second copy from a scratch buffer.
        out.reserve(blocks.len() * RETURNS_PER_BLOCK);
        for k in blocks {
            let start = super::packet::block_offset(k);
            let block = bytes
                .get(start..start + BLOCK_LEN)
                .and_then(|b| <&[u8; BLOCK_LEN]>::try_from(b).ok());
            let dst = out
                .spare_capacity_mut()
                .get_mut(..RETURNS_PER_BLOCK)
                .and_then(|d| <&mut [MaybeUninit<Point>; RETURNS_PER_BLOCK]>::try_from(d).ok());
            // Both always exist: validate() has checked the length, and the capacity was
            // reserved above.
            if let (Some(block), Some(dst)) = (block, dst) {
                let n = self.decode_block_bytes(block, k, rate, t_shift_us, dst);
                // SAFETY: `decode_block_bytes` wrote dst[0..n] (every slot below the final
                // write position holds a kept point), and dst is the start of the spare
                // capacity, so the first `n` elements past the length are initialised.
                unsafe { out.set_len(out.len() + n) };
            }
        }
    }

    /// The hot loop, in passes over the block's 32 returns: unpack, interpolate azimuths,
    /// look up their sines, compute the points (the passes over arrays vectorise), then
    /// compact the kept ones into `out`. Nothing branches on the data: whether a return is
    /// empty or out of range is unpredictable in real scenes, so every return is computed
    /// and the write position advances only for kept ones.
    #[inline(always)]
    fn decode_block_bytes(
        &self,
        block: &[u8; BLOCK_LEN],
        k: usize,
        rate: f32,
        t_shift_us: f32,
        dst: &mut [MaybeUninit<Point>; RETURNS_PER_BLOCK],
    ) -> usize {
        const N: usize = RETURNS_PER_BLOCK;
        let bank = usize::from(u16::from_le_bytes([block[0], block[1]]) == BLOCK_ID_LOWER);
        let c = &self.banks[bank];
        let block_azimuth = u16::from_le_bytes([block[2], block[3]]) as f32;
        let dt = &self.dt_s[k % BLOCKS_PER_PACKET];
        let t_offset = &self.t_offset_us[k % BLOCKS_PER_PACKET];
        let resolution = self.distance_resolution_m;

        let mut raw = [0f32; N];
        let mut raw_intensity = [0f32; N];
        let mut nonzero = [false; N];
        for j in 0..N {
            let r = u16::from_le_bytes([block[4 + 3 * j], block[5 + 3 * j]]);
            raw[j] = r as f32;
            nonzero[j] = r != 0;
            raw_intensity[j] = block[6 + 3 * j] as f32;
        }

        let mut azimuth = [0u32; N];
        for j in 0..N {
            // velodyne-decoder `wrap(float)`: lround(azimuth + 36000) % 36000. The sum is at
            // least 36000, where adding 0.5 is exact and truncation is floor: round half
            // away from zero without a libm call. It stays below 3 * 36000 (the advance
            // over one firing is under 7000), so two conditional subtractions wrap it.
            let a = (((block_azimuth + rate * dt[j]) + 36_000.0) + 0.5) as i32 as u32;
            let a = a.wrapping_sub(AZIMUTH_UNITS_PER_REV as u32);
            let a = if a >= 36_000 { a - 36_000 } else { a };
            let a = if a >= 36_000 { a - 36_000 } else { a };
            // A no-op that lets the compiler drop the table's bounds check.
            azimuth[j] = a.min(AZIMUTH_UNITS as u32 - 1);
        }
        let mut cos_a = [0f32; N];
        let mut sin_a = [0f32; N];
        for j in 0..N {
            let [cs, sn] = self.azimuth_table[azimuth[j] as usize];
            cos_a[j] = cs;
            sin_a[j] = sn;
        }

        let mut px = [0f32; N];
        let mut py = [0f32; N];
        let mut pz = [0f32; N];
        let mut range = [0f32; N];
        let mut intensity = [0f32; N];
        let mut keep = [false; N];
        for j in 0..N {
            let measured = raw[j] * resolution;
            let dist = c.dist[j];
            let corrected = measured + dist;
            // An absent laser has an empty range window.
            keep[j] = nonzero[j] & (corrected >= c.min_range[j]) & (corrected <= c.max_range[j]);
            range[j] = corrected;

            // theta = azimuth - rot_correction by the angle-difference identities.
            let cos_theta = cos_a[j] * c.cos_rot[j] + sin_a[j] * c.sin_rot[j];
            let sin_theta = sin_a[j] * c.cos_rot[j] - cos_a[j] * c.sin_rot[j];

            // Two-point correction (HDL-64E S3 manual order: offsets come only in the last
            // step), computed always and selected.
            let cos_vert = c.cos_vert[j];
            let xy = corrected * cos_vert;
            let xx = (xy * sin_theta).abs();
            let yy = (xy * cos_theta).abs();
            let kx = (xx - NEAR_POINT_X_M) / (FAR_POINT_M - NEAR_POINT_X_M);
            let ky = (yy - NEAR_POINT_Y_M) / (FAR_POINT_M - NEAR_POINT_Y_M);
            let two_pt = c.two_pt[j] & (measured < FAR_POINT_M);
            let tx = kx * dist + (1.0 - kx) * c.dist_x[j];
            let ty = ky * dist + (1.0 - ky) * c.dist_y[j];
            // z takes the mean of the x and y corrections (the manual's use of y alone looks
            // accidental; the peer and VELODYNE.md take the mean).
            let tz = (tx + ty) / 2.0;
            // Selected by bit mask: a plain `if` over values that cost a division is turned
            // back into a branch by the compiler.
            let mask = 0u32.wrapping_sub(two_pt as u32);
            let select =
                |a: f32, b: f32| f32::from_bits((a.to_bits() & mask) | (b.to_bits() & !mask));
            let corr_x = select(tx, dist);
            let corr_y = select(ty, dist);
            let corr_z = select(tz, dist);

            let horiz = c.horiz_offset[j];
            px[j] = (measured + corr_x) * cos_vert * sin_theta + horiz * -cos_theta;
            py[j] = (measured + corr_y) * cos_vert * cos_theta + horiz * sin_theta;
            pz[j] = (measured + corr_z) * c.sin_vert[j] + c.vert_offset[j];

            let r = 1.0 - raw[j] / 65535.0;
            let i = raw_intensity[j] + c.focal_gain[j] * (c.focal_term[j] - r * r).abs();
            // std::clamp in the peer; never NaN, so plain comparisons.
            let i = if i < c.min_intensity[j] {
                c.min_intensity[j]
            } else {
                i
            };
            intensity[j] = if i > c.max_intensity[j] {
                c.max_intensity[j]
            } else {
                i
            };
        }

        let mut n = 0;
        for j in 0..N {
            dst[n % N] = MaybeUninit::new(Point {
                x: px[j],
                y: py[j],
                z: pz[j],
                distance_m: range[j],
                t_us: t_shift_us + t_offset[j],
                azimuth_centideg: azimuth[j] as u16,
                intensity: intensity[j],
                laser: c.laser[j],
                ring: c.ring[j],
            });
            n += keep[j] as usize;
        }
        n
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::super::packet::{BlockRepr, MalformedKind, Repr, ReturnRepr, PAYLOAD_LEN};
    use super::*;
    use crate::test_files::*;

    /// A single-return 64E packet at azimuth `az0` advancing `step` per firing, every laser
    /// returning `raw`.
    pub(crate) fn hdl64e_packet(az0: u16, step: u16, raw: u16, t_us: u32) -> [u8; PAYLOAD_LEN] {
        let mut repr = Repr {
            timestamp_us: t_us,
            ..Repr::default()
        };
        for (k, b) in repr.blocks.iter_mut().enumerate() {
            *b = BlockRepr {
                bank: if k % 2 == 0 { Bank::Upper } else { Bank::Lower },
                azimuth_centideg: ((az0 as u32 + step as u32 * (k as u32 / 2)) % 36_000) as u16,
                returns: [ReturnRepr {
                    distance_raw: raw,
                    intensity: 100,
                }; 32],
            };
        }
        repr.to_bytes()
    }

    fn sztaki() -> Calibration {
        Calibration::from_ros_yaml(SZTAKI_YAML).expect("sztaki yaml")
    }

    /// An ideal calibration: no corrections at all, lasers fanned from -24 to +2 deg.
    fn ideal_64() -> Calibration {
        Calibration {
            distance_resolution_m: 0.002,
            lasers: (0..64)
                .map(|i| {
                    super::super::calibration::LaserCalibration::from_angles(
                        i,
                        0.0,
                        (-24.0 + 26.0 * i as f64 / 63.0).to_radians(),
                    )
                })
                .collect(),
            source: super::super::calibration::CalibrationSource::Constructed,
        }
    }

    #[test]
    fn ideal_geometry_lands_where_expected() {
        let dec = PointDecoder::new(Model::Hdl64eS2, &ideal_64()).expect("decoder");
        // Stopped sensor at 90 deg (pointing right): x = r cos(vert), y = 0.
        let bytes = hdl64e_packet(9000, 0, 5000, 0); // 10 m
        let mut pts = Vec::new();
        assert_eq!(dec.decode_bytes(&bytes, &mut pts).expect("decode"), 384);
        for p in &pts {
            let vert = (-24.0f64 + 26.0 * p.laser as f64 / 63.0).to_radians();
            assert!((p.x as f64 - 10.0 * vert.cos()).abs() < 1e-4, "{p:?}");
            assert!(p.y.abs() < 1e-4);
            assert!((p.z as f64 - 10.0 * vert.sin()).abs() < 1e-4);
            assert_eq!(p.azimuth_centideg, 9000);
            assert_eq!(p.ring, p.laser);
            assert_eq!(p.distance_m, 10.0);
        }
        // Firing times follow the manual table.
        assert_eq!(pts[0].t_us, 0.0);
        assert_eq!(pts[1].t_us, 1.26);
        assert_eq!(pts[32 + 5].t_us, 6.0 + 1.26); // lower block fires with the upper one
        assert_eq!(pts[383].t_us, 240.0 + 45.66);
    }

    #[test]
    fn azimuth_is_interpolated_to_each_firing() {
        let dec = PointDecoder::new(Model::Hdl64eS2, &ideal_64()).expect("decoder");
        // 17 centideg per 48 us firing: rate = 85 / 240 us.
        let bytes = hdl64e_packet(35_990, 17, 5000, 0);
        let mut pts = Vec::new();
        dec.decode_bytes(&bytes, &mut pts).expect("decode");
        let rate = 85.0 / 240.0;
        for p in &pts {
            let k = (p.t_us / 48.0).floor();
            let block_az = 35_990.0 + 17.0 * k as f64;
            let dt = p.t_us as f64 - 48.0 * k as f64;
            let exact = (block_az + rate * dt).rem_euclid(36_000.0);
            // Single precision after adding 36000 has a 1/128 centidegree step, so a value
            // within that of .5 may round either way, exactly as in velodyne-decoder.
            let diff =
                (p.azimuth_centideg as f64 - exact + 18_000.0).rem_euclid(36_000.0) - 18_000.0;
            assert!(diff.abs() <= 0.5 + 1.0 / 128.0, "{p:?} exact {exact}");
        }
        assert_eq!(pts[0].azimuth_centideg, 35_990);
        assert!(pts.iter().any(|p| p.azimuth_centideg < 100)); // wrapped past 0
    }

    #[test]
    fn range_limits_are_inclusive_and_zero_means_no_return() {
        let dec = PointDecoder::with_options(
            Model::Hdl64eS2,
            &ideal_64(),
            DecoderOptions {
                min_range_m: 1.0,
                max_range_m: 2.0,
            },
        )
        .expect("decoder");
        let mut pts = Vec::new();
        for (raw, n) in [(0u16, 0usize), (499, 0), (500, 384), (1000, 384), (1001, 0)] {
            pts.clear();
            let got = dec
                .decode_bytes(&hdl64e_packet(0, 10, raw, 0), &mut pts)
                .expect("ok");
            assert_eq!(got, n, "raw {raw}");
        }
    }

    #[test]
    fn sztaki_intensity_is_corrected_and_clamped() {
        let cal = sztaki();
        let dec = PointDecoder::new(Model::Hdl64eS2, &cal).expect("decoder");
        let mut pts = Vec::new();
        dec.decode_bytes(&hdl64e_packet(1000, 17, 3000, 0), &mut pts)
            .expect("decode");
        assert_eq!(pts.len(), 384);
        for p in &pts {
            let l = cal.laser(p.laser).expect("laser");
            let fd = 1.0 - l.focal_distance_m / 131.0;
            let r = 1.0 - 3000.0 / 65535.0;
            let want = (100.0 + 256.0 * l.focal_slope * (fd * fd - r * r).abs())
                .clamp(l.min_intensity as f64, l.max_intensity as f64);
            assert!(
                (p.intensity as f64 - want).abs() <= 1e-3,
                "{p:?} want {want}"
            );
        }
    }

    /// The vendor-manual model in double precision with exact azimuth interpolation: the
    /// single-precision, centidegree-rounded decoder stays within the rounding's reach.
    #[test]
    fn sztaki_points_match_the_manual_model_in_double_precision() {
        let cal = sztaki();
        let dec = PointDecoder::new(Model::Hdl64eS2, &cal).expect("decoder");
        for raw in [600u16, 5000, 12_000, 40_000] {
            let bytes = hdl64e_packet(12_345, 17, raw, 0);
            let mut pts = Vec::new();
            dec.decode_bytes(&bytes, &mut pts).expect("decode");
            for p in &pts {
                let l = cal.laser(p.laser).expect("laser");
                let m = raw as f64 * 0.002;
                // Same rounded azimuth as the decoder: compare the geometry, not the rounding.
                let theta = (p.azimuth_centideg as f64 / 100.0).to_radians() - l.rot_correction_rad;
                let (sv, cv) = l.vert_correction_rad.sin_cos();
                let (st, ct) = theta.sin_cos();
                let d = l.dist_correction_m;
                let (mut cx, mut cy, mut cz) = (d, d, d);
                if l.two_pt_correction_available && m < 25.04 {
                    let xx = ((m + d) * cv * st).abs();
                    let yy = ((m + d) * cv * ct).abs();
                    let kx = (xx - 2.40) / (25.04 - 2.40);
                    let ky = (yy - 1.93) / (25.04 - 1.93);
                    cx = kx * d + (1.0 - kx) * l.dist_correction_x_m;
                    cy = ky * d + (1.0 - ky) * l.dist_correction_y_m;
                    cz = (cx + cy) / 2.0;
                }
                let x = (m + cx) * cv * st - l.horiz_offset_m * ct;
                let y = (m + cy) * cv * ct + l.horiz_offset_m * st;
                let z = (m + cz) * sv + l.vert_offset_m;
                let err = ((p.x as f64 - x).powi(2)
                    + (p.y as f64 - y).powi(2)
                    + (p.z as f64 - z).powi(2))
                .sqrt();
                assert!(
                    err < 1e-4 * (1.0 + m / 10.0),
                    "raw {raw} laser {} err {err}",
                    p.laser
                );
            }
        }
    }

    #[test]
    fn invalid_and_dual_packets_are_rejected_without_output() {
        let dec = PointDecoder::new(Model::Hdl64eS2, &sztaki()).expect("decoder");
        let mut pts = Vec::new();
        let bytes = hdl64e_packet(1000, 17, 3000, 0);
        assert_eq!(
            dec.decode_bytes(&bytes[..1000], &mut pts)
                .unwrap_err()
                .kind(),
            MalformedKind::Truncated
        );
        let mut bad = bytes;
        bad[501] = 0x00;
        assert_eq!(
            dec.decode_bytes(&bad, &mut pts).unwrap_err().kind(),
            MalformedKind::UnknownBlockId
        );
        // S3 dual-return layout: firing f at blocks 4f..4f+3.
        let mut repr = Repr::parse(&Packet::new_unchecked(&bytes[..])).expect("parse");
        for (k, b) in repr.blocks.iter_mut().enumerate() {
            b.azimuth_centideg = 1000 + 17 * (k as u16 / 4);
        }
        let err = dec.decode_bytes(&repr.to_bytes(), &mut pts).unwrap_err();
        assert_eq!(err.kind(), MalformedKind::DualReturn);
        assert!(pts.is_empty());

        // A lower block from an HDL-32E is not a 32E packet.
        let dec32 = PointDecoder::new(Model::Hdl32e, &Calibration::hdl32e()).expect("decoder");
        let err = dec32.decode_bytes(&bytes, &mut pts).unwrap_err();
        assert_eq!(err.kind(), MalformedKind::UnexpectedBank);
    }

    #[test]
    fn calibration_with_too_many_lasers_is_refused_for_the_32e() {
        assert!(PointDecoder::new(Model::Hdl32e, &sztaki()).is_err());
        assert!(PointDecoder::new(Model::Hdl64eS2, &Calibration::hdl32e()).is_ok());
    }

    /// Data packets of the real HDL-32E capture (Ethernet/IPv4/UDP to port 2368).
    pub(crate) fn hdl32e_capture_payloads() -> Vec<(u32, Vec<u8>)> {
        let file = std::fs::File::open(HDL32E_PCAP).expect("open pcap");
        let mut reader = pcap_file::pcap::PcapReader::new(file).expect("pcap header");
        let mut out = Vec::new();
        while let Some(pkt) = reader.next_packet() {
            let pkt = pkt.expect("pcap record");
            let data = &pkt.data;
            let ihl = (data[14] & 0x0f) as usize * 4;
            let udp = 14 + ihl;
            let dst_port = u16::from_be_bytes([data[udp + 2], data[udp + 3]]);
            let payload = &data[udp + 8..];
            if dst_port == 2368 {
                out.push((pkt.timestamp.as_micros() as u32, payload.to_vec()));
            }
        }
        out
    }

    #[test]
    fn real_hdl32e_capture_decodes_to_plausible_points() {
        let packets = hdl32e_capture_payloads();
        assert_eq!(packets.len(), 84);
        let dec = PointDecoder::new(Model::Hdl32e, &Calibration::hdl32e()).expect("decoder");
        let mut pts = Vec::new();
        for (_, payload) in &packets {
            assert_eq!(payload.len(), PAYLOAD_LEN);
            let p = Packet::new_checked(&payload[..]).expect("valid 32E packet");
            assert_eq!((p.status_type(), p.status_value()), (0x37, 0x21));
            dec.decode_bytes(payload, &mut pts).expect("decode");
        }
        assert!(pts.len() > 15_000, "{} points", pts.len());
        for p in &pts {
            assert!(p.distance_m >= 0.1 && p.distance_m <= 250.0);
            let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
            assert!((r - p.distance_m).abs() < 0.02, "{p:?}");
            assert!(p.laser < 32 && p.ring < 32);
        }
    }

    /// Evidence about the "HDL-32E" capture: returns j and j+16 of a block are the same
    /// laser fired twice (a VLP-16 block holds two 16-laser firings), and the packet period
    /// is a VLP-16's 1327 us. Recorded here so that nobody tunes 32E geometry against it.
    #[test]
    fn real_capture_has_vlp16_timing() {
        let packets = hdl32e_capture_payloads();
        let stamps: Vec<u32> = packets
            .iter()
            .map(|(_, p)| Packet::new_unchecked(&p[..]).timestamp_us())
            .collect();
        for w in stamps.windows(2) {
            let dt = w[1] - w[0];
            assert!((1325..=1329).contains(&dt), "packet period {dt} us");
        }
        let (mut same, mut pairs) = (0, 0);
        for (_, p) in &packets {
            let p = Packet::new_unchecked(&p[..]);
            for k in 0..BLOCKS_PER_PACKET {
                for j in 0..16 {
                    let (a, b) = (
                        p.distance_raw(k, j) as i32,
                        p.distance_raw(k, j + 16) as i32,
                    );
                    if a > 0 && b > 0 {
                        pairs += 1;
                        same += ((a - b).abs() * 50 < a) as usize; // within 2 %
                    }
                }
            }
        }
        assert!(same * 10 > pairs * 8, "{same} of {pairs} pairs agree");
    }
}
