//! A rigid correction of a sensor's mount: what the truth is, minus what the configuration
//! says, as a small rotation and translation in platform axes.
//!
//! One convention for everything that moves a mount (the simulator's truth offsets, the
//! extrinsics calibration's result, `--write-config`): rotate about the platform axes through
//! a pivot (the whole head: the mean of its six optical centres; one sensor: its own optical
//! centre; the LIDAR: its origin), roll first, then pitch, then yaw (the configuration's
//! order, `config::camera`), then translate by (dx, dy, dz) in platform axes.

use serde::{Deserialize, Serialize};

use super::head::{HeadModel, SensorModel};

/// True minus configured pose of a mount, platform axes.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RigidCorrection {
    /// Translation along platform x (forward), metres.
    pub dx_m: f64,
    /// Translation along platform y (left), metres.
    pub dy_m: f64,
    /// Translation along platform z (up), metres.
    pub dz_m: f64,
    /// Rotation about platform x, degrees (applied first).
    pub droll_deg: f64,
    /// Rotation about platform y, degrees (second).
    pub dpitch_deg: f64,
    /// Rotation about platform z, degrees (last; positive = counter-clockwise from above).
    pub dyaw_deg: f64,
}

impl RigidCorrection {
    /// Whether it moves nothing.
    pub fn is_zero(&self) -> bool {
        *self == RigidCorrection::default()
    }

    /// The rotation Rz(yaw) Ry(pitch) Rx(roll), row-major.
    pub fn rotation(&self) -> [[f64; 3]; 3] {
        let (sr, cr) = self.droll_deg.to_radians().sin_cos();
        let (sp, cp) = self.dpitch_deg.to_radians().sin_cos();
        let (sy, cy) = self.dyaw_deg.to_radians().sin_cos();
        let rx = [[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]];
        let ry = [[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]];
        let rz = [[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]];
        mul(&rz, &mul(&ry, &rx))
    }

    /// Translation, metres.
    pub fn translation(&self) -> [f64; 3] {
        [self.dx_m, self.dy_m, self.dz_m]
    }

    /// Moves a mount (rotation platform-from-sensor `r`, origin `t` in P) about `pivot`.
    pub fn apply(
        &self,
        r: &[[f64; 3]; 3],
        t: [f64; 3],
        pivot: [f64; 3],
    ) -> ([[f64; 3]; 3], [f64; 3]) {
        let q = self.rotation();
        let d = self.translation();
        let rel = [t[0] - pivot[0], t[1] - pivot[1], t[2] - pivot[2]];
        let moved = mul_vec(&q, rel);
        (mul(&q, r), [0, 1, 2].map(|i| pivot[i] + moved[i] + d[i]))
    }

    /// Moves a point of the platform frame about `pivot` (the mount's motion applied to
    /// something rigidly attached to it).
    pub fn apply_point(&self, p: [f64; 3], pivot: [f64; 3]) -> [f64; 3] {
        self.apply(&IDENTITY, p, pivot).1
    }
}

const IDENTITY: [[f64; 3]; 3] = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];

impl SensorModel {
    /// This sensor moved by `c` about its own optical centre.
    pub fn corrected(&self, c: &RigidCorrection) -> SensorModel {
        let (r_p_s, t_p_s) = c.apply(&self.r_p_s, self.t_p_s, self.t_p_s);
        SensorModel {
            lens: self.lens,
            r_p_s,
            t_p_s,
        }
    }
}

impl HeadModel {
    /// The head's centre: the mean of its sensors' optical centres, platform frame.
    pub fn centre(&self) -> [f64; 3] {
        let n = self.sensors.len() as f64;
        [0, 1, 2].map(|i| self.sensors.iter().map(|s| s.t_p_s[i]).sum::<f64>() / n)
    }

    /// The whole head moved rigidly by `c` about its centre.
    pub fn corrected(&self, c: &RigidCorrection) -> HeadModel {
        let pivot = self.centre();
        let mut out = self.clone();
        for s in &mut out.sensors {
            (s.r_p_s, s.t_p_s) = c.apply(&s.r_p_s, s.t_p_s, pivot);
        }
        out
    }
}

fn mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let mut m = [[0.0; 3]; 3];
    for (i, row) in m.iter_mut().enumerate() {
        for (j, v) in row.iter_mut().enumerate() {
            *v = (0..3).map(|k| a[i][k] * b[k][j]).sum();
        }
    }
    m
}

fn mul_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| (0..3).map(|k| a[i][k] * v[k]).sum())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn yaw_turns_about_the_pivot_then_translates() {
        let c = RigidCorrection {
            dx_m: 0.01,
            dyaw_deg: 90.0,
            ..RigidCorrection::default()
        };
        let (r, t) = c.apply(&IDENTITY, [1.0, 0.0, 0.5], [0.0, 0.0, 0.5]);
        // (1, 0) about the pivot by +90 deg is (0, 1), then 1 cm forward.
        assert!(
            (t[0] - 0.01).abs() < 1e-12 && (t[1] - 1.0).abs() < 1e-12,
            "{t:?}"
        );
        assert!((t[2] - 0.5).abs() < 1e-12);
        // The sensor's x axis now points along platform y.
        assert!((r[1][0] - 1.0).abs() < 1e-12, "{r:?}");
    }

    #[test]
    fn roll_comes_before_pitch_and_yaw() {
        let c = RigidCorrection {
            droll_deg: 90.0,
            dyaw_deg: 90.0,
            ..RigidCorrection::default()
        };
        // y -> z by the roll; the yaw leaves z alone. (Yaw first would send y -> -x.)
        let p = c.apply_point([0.0, 1.0, 0.0], [0.0; 3]);
        assert!(p[0].abs() < 1e-12 && p[1].abs() < 1e-12 && (p[2] - 1.0).abs() < 1e-12);
    }
}
