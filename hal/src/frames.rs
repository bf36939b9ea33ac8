//! The frames every part of truthcart shares, and the planar pose of the platform in them.
//!
//! - Environment E: right-handed, x West, y South, z up, origin at a surveyed point.
//! - Platform P: origin at the LIDAR centre, x forward, y left, z up. The cart drives on a
//!   floor, so its pose in E is planar: [`PlanarPose`] (x, y, yaw of P's +x).
//! - LIDAR L (the Velodyne's raw frame): y forward, x right, z up, so
//!   `R_P_L = [[0,1,0],[-1,0,0],[0,0,1]]` ([`platform_from_lidar`]).
//! - Camera sensor k: x right, y down, z out of the lens (OpenCV); its mounting on P is a
//!   [`crate::ladybug::SensorModel`].
//!
//! The smoother's SE(2) group element (with its Jacobians) is the fusion crate's `Pose2`;
//! this is the plain pose the hardware models and the simulator carry.

use serde::{Deserialize, Serialize};

/// The platform's pose in E: where P's origin is and where its +x points.
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
pub struct PlanarPose {
    /// x in E (West), metres.
    pub x_m: f64,
    /// y in E (South), metres.
    pub y_m: f64,
    /// Heading of the platform's +x (forward), counter-clockwise from E's +x, radians. Not
    /// necessarily wrapped: a trajectory keeps it continuous over a run.
    pub yaw_rad: f64,
}

/// Wraps an angle into (-π, π], GTSAM's convention for a heading.
pub fn wrap_angle(theta: f64) -> f64 {
    // atan2 of (sin, cos) is exact on the principal branch and cheap enough for residuals.
    let w = theta.sin().atan2(theta.cos());
    if w <= -std::f64::consts::PI {
        w + 2.0 * std::f64::consts::PI
    } else {
        w
    }
}

/// A point of the LIDAR frame L in the platform frame P: `R_P_L * p`.
#[inline]
pub fn platform_from_lidar(p: [f64; 3]) -> [f64; 3] {
    [p[1], -p[0], p[2]]
}

/// A point of the platform frame P in the LIDAR frame L: `R_P_L^T * p`.
#[inline]
pub fn lidar_from_platform(p: [f64; 3]) -> [f64; 3] {
    [-p[1], p[0], p[2]]
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::f64::consts::PI;

    #[test]
    fn wrapped_angles_stay_in_the_half_open_interval() {
        for k in -20..=20 {
            let theta = k as f64 * 0.7;
            let w = wrap_angle(theta);
            assert!(w > -PI && w <= PI, "{theta} -> {w}");
            assert!(((theta - w) / (2.0 * PI)).round() * 2.0 * PI - (theta - w) < 1e-9);
        }
        assert_eq!(wrap_angle(PI), PI);
        assert_eq!(wrap_angle(-PI), PI);
    }

    #[test]
    fn lidar_forward_is_platform_forward() {
        // L's +y is P's +x; L's +x (right) is P's -y.
        assert_eq!(platform_from_lidar([0.0, 1.0, 0.0]), [1.0, 0.0, 0.0]);
        assert_eq!(platform_from_lidar([1.0, 0.0, 0.0]), [0.0, -1.0, 0.0]);
        let p = [0.3, -1.2, 0.5];
        assert_eq!(lidar_from_platform(platform_from_lidar(p)), p);
    }
}
