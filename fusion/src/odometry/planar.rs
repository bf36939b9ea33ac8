//! The planar-cart view of a 3D motion: what the 2D smoother's between factor takes.

use nalgebra::{Isometry3, Matrix3, Matrix6};

/// A relative motion of the cart in the plane, with its covariance: the measurement and
/// noise of one Pose2 between factor (x forward and y left in the first pose's frame, theta
/// counter-clockwise).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlanarMotion {
    /// Forward displacement, metres.
    pub x_m: f64,
    /// Leftward displacement, metres.
    pub y_m: f64,
    /// Heading change, radians, counter-clockwise.
    pub theta_rad: f64,
    /// Covariance of (x, y, theta) in the tangent space of the motion (right perturbation,
    /// GTSAM's Pose2 convention), m^2, m rad, rad^2.
    pub covariance: [[f64; 3]; 3],
}

impl PlanarMotion {
    /// The planar part of the relative pose `delta` (sensor frame P at the earlier time),
    /// with `covariance_body`, the 6x6 covariance of `delta` for a right perturbation
    /// `[rho; omega]` of the later pose. Roll, pitch and z are marginalised out (a sub-block
    /// of a Gaussian's covariance is its marginal).
    pub fn from_relative(delta: &Isometry3<f64>, covariance_body: &Matrix6<f64>) -> Self {
        let r = delta.rotation.to_rotation_matrix();
        let theta_rad = r[(1, 0)].atan2(r[(0, 0)]);
        let idx = [0usize, 1, 5];
        let mut covariance = [[0.0; 3]; 3];
        for (a, &i) in idx.iter().enumerate() {
            for (b, &j) in idx.iter().enumerate() {
                covariance[a][b] = covariance_body[(i, j)];
            }
        }
        PlanarMotion {
            x_m: delta.translation.x,
            y_m: delta.translation.y,
            theta_rad,
            covariance,
        }
    }

    /// The covariance as a matrix.
    pub fn covariance_matrix(&self) -> Matrix3<f64> {
        Matrix3::from_fn(|i, j| self.covariance[i][j])
    }

    /// Standard deviations of x, y and theta.
    pub fn sigmas(&self) -> [f64; 3] {
        [
            self.covariance[0][0].sqrt(),
            self.covariance[1][1].sqrt(),
            self.covariance[2][2].sqrt(),
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn planar_part_of_a_yawed_motion() {
        let delta = Isometry3::new(Vector3::new(0.1, 0.02, 0.0), Vector3::new(0.0, 0.0, 0.05));
        let m = PlanarMotion::from_relative(&delta, &Matrix6::identity());
        assert!((m.theta_rad - 0.05).abs() < 1e-12);
        assert_eq!((m.x_m, m.y_m), (0.1, 0.02));
        assert_eq!(m.covariance[2][2], 1.0);
        assert_eq!(m.covariance[0][2], 0.0);
    }
}
