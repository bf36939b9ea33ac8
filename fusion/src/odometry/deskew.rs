//! Motion compensation: every point moved to where the sensor was at the scan's reference
//! time, under the constant-velocity model.
//!
//! The HDL-64E S2 takes 100 ms per revolution at 600 RPM; at 1 m/s the cart moves 10 cm and,
//! in a turn at 0.3 rad/s, a wall point 20 m away sweeps 0.6 m during one scan. Each point
//! carries its firing time, so the sensor pose at that time is interpolated on SE(3) from
//! the last estimated velocity twist: `T_ref^-1 T(t) = exp((t - t_ref) xi)`.

use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

/// `[w]x`, the cross-product matrix.
#[inline]
fn hat(w: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -w.z, w.y, w.z, 0.0, -w.x, -w.y, w.x, 0.0)
}

/// The SE(3) exponential of the twist `xi = [rho; omega]` (translation part first).
pub fn se3_exp(xi: &Vector6<f64>) -> Isometry3<f64> {
    let rho = xi.fixed_rows::<3>(0).into_owned();
    let omega = xi.fixed_rows::<3>(3).into_owned();
    let theta2 = omega.norm_squared();
    let w = hat(&omega);
    // V = I + (1 - cos t)/t^2 W + (t - sin t)/t^3 W^2, by its Taylor series near 0.
    let (a, b) = if theta2 < 1e-10 {
        (0.5 - theta2 / 24.0, 1.0 / 6.0 - theta2 / 120.0)
    } else {
        let theta = theta2.sqrt();
        (
            (1.0 - theta.cos()) / theta2,
            (theta - theta.sin()) / (theta2 * theta),
        )
    };
    let v = Matrix3::identity() + w * a + w * w * b;
    Isometry3::from_parts(
        Translation3::from(v * rho),
        UnitQuaternion::from_scaled_axis(omega),
    )
}

/// The SE(3) logarithm, `[rho; omega]`: the inverse of [`se3_exp`].
pub fn se3_log(t: &Isometry3<f64>) -> Vector6<f64> {
    let omega = t.rotation.scaled_axis();
    let theta2 = omega.norm_squared();
    let w = hat(&omega);
    // V^-1 = I - W/2 + (1/t^2) (1 - t sin t / (2 (1 - cos t))) W^2.
    let c = if theta2 < 1e-10 {
        1.0 / 12.0 + theta2 / 720.0
    } else {
        let theta = theta2.sqrt();
        (1.0 - theta * theta.sin() / (2.0 * (1.0 - theta.cos()))) / theta2
    };
    let v_inv = Matrix3::identity() - w * 0.5 + w * w * c;
    let rho = v_inv * t.translation.vector;
    Vector6::new(rho.x, rho.y, rho.z, omega.x, omega.y, omega.z)
}

/// Moves each point, measured at `times_s[i]` (seconds relative to the reference time, so
/// usually <= 0), into the sensor frame at the reference time, given the sensor's velocity
/// twist `velocity` (per second, body frame, `[v; omega]`).
pub fn deskew(points: &mut [Point3<f64>], times_s: &[f64], velocity: &Vector6<f64>) {
    debug_assert_eq!(points.len(), times_s.len());
    for (p, &t) in points.iter_mut().zip(times_s) {
        *p = se3_exp(&(velocity * t)) * *p;
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exp_and_log_are_inverse() {
        for xi in [
            Vector6::new(0.1, -0.2, 0.05, 0.01, -0.02, 0.3),
            Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
            Vector6::new(0.0, 0.0, 0.0, 1e-7, 0.0, -2e-7),
            Vector6::new(-3.0, 2.0, 1.0, 1.0, 2.0, -0.5),
        ] {
            let back = se3_log(&se3_exp(&xi));
            assert!((back - xi).norm() < 1e-9, "{xi} -> {back}");
        }
    }

    #[test]
    fn a_constant_twist_is_a_screw_motion() {
        // Driving 1 m/s forward while turning 0.5 rad/s for 2 s: an arc of radius 2 m.
        let xi = Vector6::new(1.0, 0.0, 0.0, 0.0, 0.0, 0.5);
        let t = se3_exp(&(xi * 2.0));
        let r = 2.0;
        let expect = Vector3::new(r * 1.0f64.sin(), r * (1.0 - 1.0f64.cos()), 0.0);
        assert!((t.translation.vector - expect).norm() < 1e-12);
    }

    #[test]
    fn deskewing_undoes_the_motion_during_the_scan() {
        // A fixed world point seen by a sensor moving at `vel`: at time t (relative to the
        // reference) the sensor is at exp(t xi), so it measures exp(t xi)^-1 p.
        let vel = Vector6::new(1.0, 0.1, 0.0, 0.0, 0.0, 0.3);
        let world = Point3::new(10.0, 2.0, -0.5);
        let times = [-0.1, -0.05, 0.0];
        let mut pts: Vec<Point3<f64>> = times
            .iter()
            .map(|&t| se3_exp(&(vel * t)).inverse() * world)
            .collect();
        deskew(&mut pts, &times, &vel);
        for p in pts {
            assert!((p - world).norm() < 1e-12);
        }
    }
}
