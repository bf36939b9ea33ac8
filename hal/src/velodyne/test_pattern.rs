//! Velodyne test patterns: synthetic packet streams with known content.
//!
//! Not the simulator (which ray-casts a world from a moving cart): a deterministic stream of
//! well-formed packets from a sensor standing in the middle of a box-shaped room, with the
//! real firing timing, azimuth advance and microseconds-past-the-hour clock (which wraps),
//! and, on the HDL-64E S2, the real status-byte cycle carrying the unit's calibration block.
//! Decoder and pcap tools, benchmarks, fuzz seeds and the peer tests use it; every packet goes
//! through [`Repr::emit`], the same encoder the simulator uses.

use std::convert::Infallible;

use super::calibration::Calibration;
use super::model::Model;
use super::packet::{
    Bank, BlockRepr, Repr, ReturnRepr, AZIMUTH_UNITS_PER_REV, DATA_PORT, MICROS_PER_HOUR,
    PAYLOAD_LEN, RETURNS_PER_BLOCK,
};
use super::status::{
    CalibrationBlock, CalibrationBlockMeta, StatusCycleEncoder, StatusError, UnitStatus,
};
use crate::source::{LidarPacketMeta, LidarSource};

/// HDL-32E status bytes: return mode "strongest" and the 32E's factory/product byte, as the
/// real capture in `hal/data/velodyne` carries them.
const HDL32E_STATUS: (u8, u8) = (0x37, 0x21);

/// What the pattern looks like.
#[derive(Debug, Clone, PartialEq)]
pub struct TestPatternConfig {
    /// Which sensor's packets to produce.
    pub model: Model,
    /// Motor speed, revolutions per minute (300..1200 on the 64E).
    pub rpm: f64,
    /// Sensor clock at the first packet, microseconds past the hour. The default starts one
    /// second before the top of the hour so that every stream longer than that crosses the
    /// wrap the decoders must unwrap.
    pub t0_us: u32,
    /// Encoder azimuth of the first firing, 0.01 deg.
    pub azimuth0_centideg: f64,
    /// Half the room's extent across (sensor x) and along (sensor y), metres.
    pub room_half_size_m: [f64; 2],
    /// Floor below and ceiling above the sensor's origin, metres (both positive).
    pub floor_depth_m: f64,
    /// Height of the ceiling above the sensor's origin, metres.
    pub ceiling_height_m: f64,
    /// Seed of the intensity and dropout pattern.
    pub seed: u64,
    /// Number of packets before the stream ends (`None` = endless, for a live sender).
    pub packets: Option<u64>,
}

impl Default for TestPatternConfig {
    fn default() -> Self {
        TestPatternConfig {
            model: Model::Hdl64eS2,
            rpm: 600.0,
            t0_us: MICROS_PER_HOUR - 1_000_000,
            azimuth0_centideg: 12_345.0,
            room_half_size_m: [6.0, 15.0],
            floor_depth_m: 1.9,
            ceiling_height_m: 1.2,
            seed: 1,
            packets: None,
        }
    }
}

/// Per-laser beam geometry the pattern ray-casts with.
#[derive(Debug, Clone, Copy, Default)]
struct Beam {
    cos_vert: f64,
    sin_vert: f64,
    rot_correction_rad: f64,
    dist_correction_m: f64,
}

/// A deterministic synthetic packet stream (see the module documentation).
#[derive(Debug, Clone)]
pub struct TestPattern {
    config: TestPatternConfig,
    beams: Vec<Beam>,
    distance_resolution_m: f64,
    status: Option<StatusCycleEncoder>,
    packet_index: u64,
    /// Azimuth advance per firing, 0.01 deg.
    advance_centideg_per_firing: f64,
}

impl TestPattern {
    /// A pattern for `config.model` whose distances the given calibration decodes back to the
    /// room (to within the two-point and offset corrections the pattern ignores). On the
    /// HDL-64E the calibration is also encoded into the status-byte cycle.
    pub fn new(
        config: TestPatternConfig,
        calibration: &Calibration,
    ) -> Result<TestPattern, StatusError> {
        let status = match config.model {
            Model::Hdl64eS2 => Some(StatusCycleEncoder::new(CalibrationBlock::from_calibration(
                calibration,
                &CalibrationBlockMeta {
                    motor_rpm: config.rpm.round() as i16,
                    ..CalibrationBlockMeta::default()
                },
            )?)),
            Model::Hdl32e => None,
        };
        let mut beams = vec![Beam::default(); config.model.lasers()];
        for laser in &calibration.lasers {
            if let Some(beam) = beams.get_mut(usize::from(laser.laser_id)) {
                *beam = Beam {
                    cos_vert: laser.vert_correction_rad.cos(),
                    sin_vert: laser.vert_correction_rad.sin(),
                    rot_correction_rad: laser.rot_correction_rad,
                    dist_correction_m: laser.dist_correction_m,
                };
            }
        }
        let advance_centideg_per_firing = config.rpm / 60.0
            * f64::from(AZIMUTH_UNITS_PER_REV)
            * config.model.firing_period_us()
            * 1e-6;
        Ok(TestPattern {
            config,
            beams,
            distance_resolution_m: calibration.distance_resolution_m,
            status,
            packet_index: 0,
            advance_centideg_per_firing,
        })
    }

    /// The pattern's settings.
    pub fn config(&self) -> &TestPatternConfig {
        &self.config
    }

    /// Packets produced so far.
    pub fn packets_sent(&self) -> u64 {
        self.packet_index
    }

    /// Sensor time of packet `index`'s first firing, unwrapped microseconds since the top of
    /// the hour the stream started in.
    pub fn packet_time_us(&self, index: u64) -> f64 {
        f64::from(self.config.t0_us) + index as f64 * self.config.model.packet_period_us()
    }

    /// The next packet's meaning, or `None` once `config.packets` have been produced.
    pub fn next_repr(&mut self) -> Option<Repr> {
        if self
            .config
            .packets
            .is_some_and(|limit| self.packet_index >= limit)
        {
            return None;
        }
        let index = self.packet_index;
        self.packet_index += 1;
        let model = self.config.model;
        let t_us = self.packet_time_us(index);
        let mut repr = Repr {
            timestamp_us: (t_us.round() as u64 % u64::from(MICROS_PER_HOUR)) as u32,
            ..Repr::default()
        };
        (repr.status_type, repr.status_value) = match &self.status {
            Some(encoder) => encoder.status_bytes(index, &UnitStatus::simulated(t_us)),
            None => HDL32E_STATUS,
        };
        let firings_per_packet = model.firings_per_packet() as u64;
        for (k, block) in repr.blocks.iter_mut().enumerate() {
            let firing = index * firings_per_packet + (k / model.blocks_per_firing()) as u64;
            let azimuth = (self.config.azimuth0_centideg
                + firing as f64 * self.advance_centideg_per_firing)
                .rem_euclid(f64::from(AZIMUTH_UNITS_PER_REV));
            let bank = match (model, k % 2) {
                (Model::Hdl64eS2, 1) => Bank::Lower,
                _ => Bank::Upper,
            };
            *block = BlockRepr {
                bank,
                // Truncation, as an encoder counts whole ticks; 35999.6 must not become 36000.
                azimuth_centideg: (azimuth as u16).min(AZIMUTH_UNITS_PER_REV - 1),
                returns: [ReturnRepr::default(); RETURNS_PER_BLOCK],
            };
            for j in 0..RETURNS_PER_BLOCK {
                let laser = model.laser_id(bank, j);
                block.returns[j] = self.return_of(laser, azimuth, firing);
            }
        }
        Some(repr)
    }

    /// The next packet's bytes, or `None` at the end of the stream.
    pub fn next_bytes(&mut self) -> Option<[u8; PAYLOAD_LEN]> {
        self.next_repr().map(|repr| repr.to_bytes())
    }

    /// The raw return of `laser` fired at encoder `azimuth_centideg` in firing number `firing`.
    fn return_of(&self, laser: u8, azimuth_centideg: f64, firing: u64) -> ReturnRepr {
        let Some(beam) = self.beams.get(usize::from(laser)) else {
            return ReturnRepr::default();
        };
        let hash = mix(self.config.seed ^ (firing << 8) ^ u64::from(laser));
        // About one return in 64 is a dropout (glass, a black surface): decoders must skip it.
        if hash.is_multiple_of(64) {
            return ReturnRepr::default();
        }
        let theta = (azimuth_centideg / 100.0).to_radians() - beam.rot_correction_rad;
        let range_m = self.room_range_m(beam, theta);
        let raw = ((range_m - beam.dist_correction_m) / self.distance_resolution_m).round();
        ReturnRepr {
            distance_raw: raw.clamp(1.0, f64::from(u16::MAX)) as u16,
            intensity: (hash >> 16) as u8,
        }
    }

    /// Range from the sensor origin along a beam to the room's walls, floor or ceiling.
    /// Azimuth `theta` is clockwise from sensor +y (forward), as the Velodyne measures it.
    fn room_range_m(&self, beam: &Beam, theta: f64) -> f64 {
        let [half_x, half_y] = self.config.room_half_size_m;
        let (sin_t, cos_t) = theta.sin_cos();
        let horizontal = (half_x / sin_t.abs().max(1e-9)).min(half_y / cos_t.abs().max(1e-9));
        let wall = horizontal / beam.cos_vert.max(1e-9);
        let plane = if beam.sin_vert < -1e-9 {
            self.config.floor_depth_m / -beam.sin_vert
        } else if beam.sin_vert > 1e-9 {
            self.config.ceiling_height_m / beam.sin_vert
        } else {
            f64::INFINITY
        };
        wall.min(plane)
    }
}

/// SplitMix64 finaliser: a cheap, well-mixed hash for the deterministic pattern.
fn mix(mut z: u64) -> u64 {
    z = z.wrapping_add(0x9E37_79B9_7F4A_7C15);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

/// The pattern is a simulated sensor backend: it serves packets like a socket or a replay.
/// Packet times on the host timeline are the sensor's own (unwrapped, in ns).
impl LidarSource for TestPattern {
    type Error = Infallible;

    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, Infallible> {
        let index = self.packet_index;
        let Some(bytes) = self.next_bytes() else {
            return Ok(None);
        };
        let n = buf.len().min(bytes.len());
        buf[..n].copy_from_slice(&bytes[..n]);
        Ok(Some(LidarPacketMeta {
            len: bytes.len(),
            t_host_ns: (self.packet_time_us(index) * 1e3) as u64,
            source: None,
            dst_port: DATA_PORT,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velodyne::packet::{Packet, BLOCKS_PER_PACKET};
    use crate::velodyne::status::{StatusCycleAssembler, PACKETS_PER_BLOCK};

    fn sztaki() -> Calibration {
        Calibration::from_ros_yaml(crate::test_files::SZTAKI_YAML)
            .expect("sztaki calibration parses")
    }

    #[test]
    fn packets_are_valid_and_deterministic() {
        let config = TestPatternConfig {
            packets: Some(50),
            ..TestPatternConfig::default()
        };
        let calibration = sztaki();
        let mut a = TestPattern::new(config.clone(), &calibration).expect("pattern");
        let mut b = TestPattern::new(config, &calibration).expect("pattern");
        let mut count = 0;
        while let Some(bytes) = a.next_bytes() {
            assert_eq!(Some(bytes), b.next_bytes(), "same seed, same bytes");
            let packet = Packet::new_checked(&bytes[..]).expect("valid packet");
            assert_eq!(packet.bank(0), Some(Bank::Upper));
            assert_eq!(packet.bank(1), Some(Bank::Lower));
            assert_eq!(packet.azimuth_centideg(0), packet.azimuth_centideg(1));
            count += 1;
        }
        assert_eq!(count, 50);
        assert_eq!(b.next_bytes(), None);
    }

    #[test]
    fn clock_wraps_at_the_hour_and_advances_by_the_packet_period() {
        let mut pattern = TestPattern::new(
            TestPatternConfig {
                t0_us: MICROS_PER_HOUR - 1_000,
                packets: Some(10),
                ..TestPatternConfig::default()
            },
            &sztaki(),
        )
        .expect("pattern");
        let stamps: Vec<u32> = std::iter::from_fn(|| pattern.next_repr())
            .map(|r| r.timestamp_us)
            .collect();
        assert_eq!(stamps[0], MICROS_PER_HOUR - 1_000);
        assert!(stamps[4] < 1_000, "wrapped past the hour: {stamps:?}");
        assert_eq!(stamps[1] - stamps[0], 288);
    }

    #[test]
    fn status_cycle_carries_the_calibration() {
        let calibration = sztaki();
        let mut pattern = TestPattern::new(
            TestPatternConfig {
                packets: Some(PACKETS_PER_BLOCK as u64 + 100),
                ..TestPatternConfig::default()
            },
            &calibration,
        )
        .expect("pattern");
        let mut assembler = StatusCycleAssembler::new();
        let mut block = None;
        while let Some(repr) = pattern.next_repr() {
            block = block.or(assembler.push(repr.status_type, repr.status_value));
        }
        let recovered = block
            .expect("a whole block in 4260 packets")
            .to_calibration()
            .expect("block decodes");
        assert_eq!(recovered.lasers.len(), 64);
        for (a, b) in recovered.lasers.iter().zip(&calibration.lasers) {
            assert!((a.vert_correction_rad - b.vert_correction_rad).abs() < 1e-3);
        }
    }

    #[test]
    fn hdl32e_pattern_uses_one_bank_and_factory_bytes() {
        let mut pattern = TestPattern::new(
            TestPatternConfig {
                model: Model::Hdl32e,
                packets: Some(3),
                ..TestPatternConfig::default()
            },
            &Calibration::hdl32e(),
        )
        .expect("pattern");
        let repr = pattern.next_repr().expect("a packet");
        assert!(repr.blocks.iter().all(|b| b.bank == Bank::Upper));
        assert_eq!((repr.status_type, repr.status_value), HDL32E_STATUS);
        assert!(repr.blocks[1].azimuth_centideg > repr.blocks[0].azimuth_centideg);
        assert_eq!(BLOCKS_PER_PACKET, repr.blocks.len());
    }
}
