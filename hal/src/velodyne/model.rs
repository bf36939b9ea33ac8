//! Sensor models and their firing timing.
//!
//! Nothing in a data packet names the HDL-64E (the HDL-32E puts 0x21 in its last byte, but the
//! 64E uses those bytes for its status cycle), so the model is configuration.

use super::packet::{Bank, BLOCKS_PER_PACKET, RETURNS_PER_BLOCK};

/// A supported Velodyne sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Model {
    /// HDL-64E S2 / S2.1: 64 lasers in an upper and a lower bank of 32; blocks alternate
    /// upper, lower; one upper+lower firing every 48 us, six per packet.
    Hdl64eS2,
    /// HDL-32E: 32 lasers, every block upper (0xEEFF), one firing of all 32 lasers every
    /// 46.08 us, twelve per packet.
    Hdl32e,
}

/// HDL-64E S2 firing pattern within a group of four lasers (vendor manual, "Laser firing
/// time table"), in microseconds.
const HDL64E_S2_GROUP_PATTERN_US: [f64; 4] = [0.0, 1.26, 2.46, 3.66];
/// HDL-32E: 1.152 us per laser, 32 lasers + 9.216 us recharge = 46.08 us per firing cycle.
const HDL32E_LASER_PERIOD_US: f64 = 1.152;
const HDL32E_CYCLE_US: f64 = 46.08;

impl Model {
    /// Every supported model.
    pub const ALL: [Model; 2] = [Model::Hdl64eS2, Model::Hdl32e];

    /// The model's name as printed on the unit.
    pub const fn name(self) -> &'static str {
        match self {
            Model::Hdl64eS2 => "HDL-64E S2",
            Model::Hdl32e => "HDL-32E",
        }
    }

    /// Number of lasers.
    pub const fn lasers(self) -> usize {
        match self {
            Model::Hdl64eS2 => 64,
            Model::Hdl32e => 32,
        }
    }

    /// Blocks sent per firing: 2 on the 64E (an upper and a lower block fired together and
    /// sharing one azimuth), 1 on the 32E.
    pub const fn blocks_per_firing(self) -> usize {
        match self {
            Model::Hdl64eS2 => 2,
            Model::Hdl32e => 1,
        }
    }

    /// Firings (columns of simultaneous lasers) per packet: 6 on the 64E, 12 on the 32E.
    pub const fn firings_per_packet(self) -> usize {
        BLOCKS_PER_PACKET / self.blocks_per_firing()
    }

    /// Time between consecutive firings, in microseconds (48 on the 64E, 46.08 on the 32E).
    pub const fn firing_period_us(self) -> f64 {
        match self {
            Model::Hdl64eS2 => 48.0,
            Model::Hdl32e => HDL32E_CYCLE_US,
        }
    }

    /// Time covered by one packet (its firing count times the firing period), in
    /// microseconds: the expected timestamp step between consecutive packets.
    pub const fn packet_period_us(self) -> f64 {
        self.firing_period_us() * self.firings_per_packet() as f64
    }

    /// Whether a block with this bank can come from this model.
    pub const fn has_bank(self, bank: Bank) -> bool {
        match (self, bank) {
            (_, Bank::Upper) => true,
            (Model::Hdl64eS2, Bank::Lower) => true,
            (Model::Hdl32e, Bank::Lower) => false,
        }
    }

    /// Laser id of return `j` in a block of `bank`: 0-31 upper, 32-63 lower on the 64E; the
    /// 32E only has the upper bank.
    pub const fn laser_id(self, bank: Bank, j: usize) -> u8 {
        bank.laser_base() + j as u8
    }

    /// Firing time of return `j` of block `k` after the packet timestamp, in microseconds.
    ///
    /// HDL-64E S2 (VELODYNE.md, vendor manual): `48*floor(k/2) + 6*floor(j/4) +
    /// {0, 1.26, 2.46, 3.66}[j%4]`; an upper block and the lower block after it fire together.
    /// HDL-32E (its manual and packet-timing application note): `46.08*k + 1.152*j`.
    pub fn firing_offset_us(self, k: usize, j: usize) -> f64 {
        debug_assert!(k < BLOCKS_PER_PACKET && j < RETURNS_PER_BLOCK);
        match self {
            Model::Hdl64eS2 => {
                48.0 * (k / 2) as f64 + 6.0 * (j / 4) as f64 + HDL64E_S2_GROUP_PATTERN_US[j % 4]
            }
            Model::Hdl32e => HDL32E_CYCLE_US * k as f64 + HDL32E_LASER_PERIOD_US * j as f64,
        }
    }

    /// The firing-time table exactly as velodyne-decoder 3.1.0 builds it
    /// (`PacketDecoder::buildTimings`): seconds after the packet timestamp, computed in double
    /// and rounded to single precision. The decoder interpolates azimuths from this table in
    /// single precision so that its rounding to whole centidegrees agrees with that peer bit
    /// for bit.
    pub fn timing_table_s(self) -> [[f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET] {
        let mut table = [[0f32; RETURNS_PER_BLOCK]; BLOCKS_PER_PACKET];
        for (k, row) in table.iter_mut().enumerate() {
            for (j, t) in row.iter_mut().enumerate() {
                *t = match self {
                    // velodyne-decoder: (48*(k/2) + 6*(j/4) + pattern) * 1e-6, in double.
                    Model::Hdl64eS2 => (self.firing_offset_us(k, j) * 1e-6) as f32,
                    // velodyne-decoder: 46.080e-6 * k + 1.152e-6 * j, in double.
                    Model::Hdl32e => {
                        (HDL32E_CYCLE_US * 1e-6 * k as f64
                            + HDL32E_LASER_PERIOD_US * 1e-6 * j as f64)
                            as f32
                    }
                };
            }
        }
        table
    }

    /// The block whose first firing starts block `k`'s firing (the upper block of a 64E
    /// pair; the block itself on the 32E). Azimuth interpolation measures firing times from it.
    pub const fn firing_start_block(self, k: usize) -> usize {
        k / self.blocks_per_firing() * self.blocks_per_firing()
    }
}

impl core::fmt::Display for Model {
    fn fmt(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
        f.write_str(self.name())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hdl64e_s2_timing_follows_the_manual_table() {
        let m = Model::Hdl64eS2;
        assert_eq!(m.firing_offset_us(0, 0), 0.0);
        assert_eq!(m.firing_offset_us(0, 1), 1.26);
        assert_eq!(m.firing_offset_us(0, 2), 2.46);
        assert_eq!(m.firing_offset_us(0, 3), 3.66);
        assert_eq!(m.firing_offset_us(0, 4), 6.0);
        assert!((m.firing_offset_us(1, 31) - (42.0 + 3.66)).abs() < 1e-12);
        assert_eq!(m.firing_offset_us(2, 0), 48.0);
        assert!((m.firing_offset_us(11, 31) - (240.0 + 45.66)).abs() < 1e-12);
        // Upper and lower blocks of a pair fire together.
        for j in 0..32 {
            assert_eq!(m.firing_offset_us(4, j), m.firing_offset_us(5, j));
        }
        assert_eq!(m.packet_period_us(), 288.0);
        assert_eq!(m.firings_per_packet(), 6);
    }

    #[test]
    fn hdl32e_timing_is_1152_ns_per_laser() {
        let m = Model::Hdl32e;
        assert!((m.firing_offset_us(0, 31) - 35.712).abs() < 1e-9);
        assert!((m.firing_offset_us(11, 0) - 506.88).abs() < 1e-9);
        assert!((m.packet_period_us() - 552.96).abs() < 1e-9);
        assert!(!m.has_bank(Bank::Lower));
    }

    #[test]
    fn seconds_table_matches_microsecond_formula() {
        for m in Model::ALL {
            let t = m.timing_table_s();
            for (k, row) in t.iter().enumerate() {
                for (j, &s) in row.iter().enumerate() {
                    let us = m.firing_offset_us(k, j);
                    assert!((s as f64 * 1e6 - us).abs() < 1e-4, "{m} {k} {j}");
                }
            }
        }
    }
}
