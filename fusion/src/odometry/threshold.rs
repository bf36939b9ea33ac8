//! KISS-ICP's adaptive correspondence threshold.
//!
//! The reasoning (Vizzo et al., RA-L 2023, sec. III-C): how far a correspondence can be off
//! is bounded by how wrong the prediction was. The constant-velocity prediction's error
//! `dT = T_pred^-1 T_est` moves a point at the sensor's maximum range by at most
//! `delta = 2 r_max sin(theta/2) + |t|`; the standard deviation `sigma` of `delta` over the
//! scans so far gives the gate (3 sigma) and the robust kernel's scale. No hand-tuned
//! distance, and the gate tightens by itself when the motion is smooth.

use nalgebra::Isometry3;

/// Running estimate of the prediction error, the source of the correspondence gate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct AdaptiveThreshold {
    initial_threshold_m: f64,
    min_motion_m: f64,
    max_range_m: f64,
    sum_squares: f64,
    samples: u64,
}

impl AdaptiveThreshold {
    /// A threshold that starts at `initial_threshold_m` and learns from prediction errors
    /// larger than `min_motion_m` (smaller ones say nothing beyond the sensor noise).
    pub fn new(initial_threshold_m: f64, min_motion_m: f64, max_range_m: f64) -> Self {
        AdaptiveThreshold {
            initial_threshold_m,
            min_motion_m,
            max_range_m,
            sum_squares: 0.0,
            samples: 0,
        }
    }

    /// Records one scan's prediction error `T_pred^-1 T_est`.
    pub fn update(&mut self, model_deviation: &Isometry3<f64>) {
        let theta = model_deviation.rotation.angle();
        let delta = 2.0 * self.max_range_m * (theta / 2.0).sin()
            + model_deviation.translation.vector.norm();
        if delta > self.min_motion_m {
            self.sum_squares += delta * delta;
            self.samples += 1;
        }
    }

    /// The current sigma, metres: the gate is three of these.
    pub fn sigma_m(&self) -> f64 {
        if self.samples == 0 {
            self.initial_threshold_m
        } else {
            (self.sum_squares / self.samples as f64).sqrt()
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn starts_at_the_initial_value_and_learns_from_real_errors() {
        let mut t = AdaptiveThreshold::new(2.0, 0.1, 100.0);
        assert_eq!(t.sigma_m(), 2.0);
        t.update(&Isometry3::translation(0.01, 0.0, 0.0)); // below min motion: ignored
        assert_eq!(t.sigma_m(), 2.0);
        t.update(&Isometry3::new(
            Vector3::zeros(),
            Vector3::new(0.0, 0.0, 0.002),
        ));
        assert!((t.sigma_m() - 0.2).abs() < 1e-6, "{}", t.sigma_m());
    }
}
