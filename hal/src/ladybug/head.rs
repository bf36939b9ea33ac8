//! The Ladybug3 head as a camera model: each sensor's lens and mounting on the platform, the
//! order its images sit in a frame, and the Bayer layout of its mosaics. This is hardware
//! knowledge, shared by everything that images through the head: fusion's geo-tagging and
//! marker measurement, and the simulator's renderer, so a simulated run round-trips the frame
//! conventions exactly.

use std::fmt;
use std::str::FromStr;

use super::SENSORS;
use crate::frames::PlanarPose;
use crate::intrinsics::Intrinsics;

/// A sensor of the head: lens and mounting, `R_P_S` / `t_P_S` (sensor frame x right, y down,
/// z forward, the config crate's convention).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SensorModel {
    /// The lens at the rendered resolution.
    pub lens: Intrinsics,
    /// Rotation platform-from-sensor, row-major.
    pub r_p_s: [[f64; 3]; 3],
    /// Optical centre in the platform frame, metres.
    pub t_p_s: [f64; 3],
}

impl SensorModel {
    /// The sensor's pose in E when the platform (origin `platform_z_m` above the floor plane
    /// of E) is at `pose`: rotation E-from-sensor (row-major) and the optical centre.
    pub fn pose_in_e(&self, pose: PlanarPose, platform_z_m: f64) -> ([[f64; 3]; 3], [f64; 3]) {
        let (s, c) = pose.yaw_rad.sin_cos();
        let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
        let mut r = [[0.0; 3]; 3];
        for (i, row) in r.iter_mut().enumerate() {
            for (j, v) in row.iter_mut().enumerate() {
                *v = (0..3).map(|k| rz[i][k] * self.r_p_s[k][j]).sum();
            }
        }
        let t = self.t_p_s;
        let centre = [
            pose.x_m + c * t[0] - s * t[1],
            pose.y_m + s * t[0] + c * t[1],
            platform_z_m + t[2],
        ];
        (r, centre)
    }

    /// Projects a point of E into this sensor's image with the platform at `pose`, or
    /// `None` behind the sensor: the ground-truth projection tests compare detections with.
    pub fn project(&self, pose: PlanarPose, platform_z_m: f64, p_e: [f64; 3]) -> Option<[f64; 2]> {
        let (r, c) = self.pose_in_e(pose, platform_z_m);
        let d = [p_e[0] - c[0], p_e[1] - c[1], p_e[2] - c[2]];
        // R_S_E = R_E_S^T.
        let p_s = [0, 1, 2].map(|j| (0..3).map(|i| r[i][j] * d[i]).sum::<f64>());
        self.lens.project(p_s)
    }
}

/// The Bayer colour filter of the mosaic: channel (0 red, 1 green, 2 blue) at each cell of a
/// 2x2 block, `[row % 2][col % 2]`.
pub type BayerCells = [[usize; 2]; 2];

/// Colour filter layout of a reassembled mosaic, its top-left 2x2 cell read row by row.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default)]
pub enum BayerPattern {
    /// R G / G B.
    #[default]
    Rggb,
    /// G R / B G.
    Grbg,
    /// G B / R G.
    Gbrg,
    /// B G / G R.
    Bggr,
}

impl BayerPattern {
    /// Every pattern.
    pub const ALL: [BayerPattern; 4] = [
        BayerPattern::Rggb,
        BayerPattern::Grbg,
        BayerPattern::Gbrg,
        BayerPattern::Bggr,
    ];

    /// The colour (0 red, 1 green, 2 blue) at each cell of a 2x2 block of the mosaic.
    pub const fn cells(self) -> BayerCells {
        match self {
            BayerPattern::Rggb => [[0, 1], [1, 2]],
            BayerPattern::Grbg => [[1, 0], [2, 1]],
            BayerPattern::Gbrg => [[1, 2], [0, 1]],
            BayerPattern::Bggr => [[2, 1], [1, 0]],
        }
    }

    /// The BGR channel index (0 blue, 1 green, 2 red: OpenCV's order) sampled at mosaic pixel
    /// (`row`, `col`).
    pub const fn channel_at(self, row: usize, col: usize) -> usize {
        2 - self.cells()[row % 2][col % 2]
    }

    /// The name used in configuration and on the command line (`"rggb"`).
    pub const fn as_str(self) -> &'static str {
        match self {
            BayerPattern::Rggb => "rggb",
            BayerPattern::Grbg => "grbg",
            BayerPattern::Gbrg => "gbrg",
            BayerPattern::Bggr => "bggr",
        }
    }
}

impl fmt::Display for BayerPattern {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

impl FromStr for BayerPattern {
    type Err = String;

    fn from_str(s: &str) -> Result<BayerPattern, String> {
        BayerPattern::ALL
            .into_iter()
            .find(|p| p.as_str().eq_ignore_ascii_case(s.trim()))
            .ok_or_else(|| {
                format!("unknown Bayer pattern {s:?} (expected rggb, grbg, gbrg or bggr)")
            })
    }
}

/// The whole head: the six sensors (truthcart s0..s5), where each one's planes go in the
/// frame, and the colour filter of their mosaics.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadModel {
    /// Sensors s0..s5 at the rendered resolution.
    pub sensors: [SensorModel; SENSORS],
    /// Buffer position (libdc1394 `cam`) of sensor s0..s5 (a permutation of 0..6).
    pub buffer_index: [u8; SENSORS],
    /// Colour filter layout of every sensor's mosaic.
    pub bayer: BayerPattern,
}

impl HeadModel {
    /// A head with `sensors` in libdc1394's numbering and an RGGB mosaic (the Ladybug3's
    /// layout in the ROS driver's reading).
    pub fn new(sensors: [SensorModel; SENSORS]) -> HeadModel {
        HeadModel {
            sensors,
            buffer_index: [0, 1, 2, 3, 4, 5],
            bayer: BayerPattern::Rggb,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn patterns_name_their_cells_and_parse_back() {
        assert_eq!(BayerPattern::Rggb.cells(), [[0, 1], [1, 2]]);
        assert_eq!(BayerPattern::Rggb.channel_at(0, 0), 2);
        assert_eq!(BayerPattern::Bggr.channel_at(0, 0), 0);
        for p in BayerPattern::ALL {
            assert_eq!(p.as_str().parse::<BayerPattern>(), Ok(p));
            let greens = p.cells().iter().flatten().filter(|&&c| c == 1).count();
            assert_eq!(greens, 2, "{p}");
        }
    }
}
