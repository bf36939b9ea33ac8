//! `[noise]`: the factor graph's noise models (thesis values as defaults).

use serde::{Deserialize, Serialize};

use crate::checks::Checks;

/// Robust loss applied to marker and odometry factors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RobustKernel {
    /// Plain least squares.
    None,
    /// Huber: quadratic up to `robust_kernel_parameter` sigmas, linear beyond.
    #[default]
    Huber,
    /// Cauchy: down-weights large residuals more strongly (parameter = scale in sigmas).
    Cauchy,
}

/// `[noise]`: the start prior, odometry, landmark and measurement noise of the smoother.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct NoiseConfig {
    /// Start pose prior, x in the environment frame, metres.
    pub start_x_m: f64,
    /// Start pose prior, y in the environment frame, metres.
    pub start_y_m: f64,
    /// Start pose prior, heading in the environment frame, degrees (counter-clockwise from +x).
    pub start_yaw_deg: f64,
    /// Start prior standard deviation along x, metres.
    pub start_sigma_x_m: f64,
    /// Start prior standard deviation along y, metres.
    pub start_sigma_y_m: f64,
    /// Start prior standard deviation of the heading, degrees.
    pub start_sigma_yaw_deg: f64,
    /// Scan-to-scan between factor, x sigma, metres: used when registration reports no
    /// covariance of its own.
    pub odometry_sigma_x_m: f64,
    /// Scan-to-scan between factor fallback, y sigma, metres.
    pub odometry_sigma_y_m: f64,
    /// Scan-to-scan between factor fallback, heading sigma, degrees.
    pub odometry_sigma_yaw_deg: f64,
    /// Prior on each surveyed landmark position (both axes), metres.
    pub landmark_prior_sigma_m: f64,
    /// Marker bearing measurement sigma, degrees.
    pub bearing_sigma_deg: f64,
    /// Marker range sigma when `markers.range_method = "pnp"`, metres (the area model carries
    /// its own in `[markers.range_model]`).
    pub pnp_range_sigma_m: f64,
    /// Robust kernel on the measurement factors.
    pub robust_kernel: RobustKernel,
    /// Kernel threshold in standard deviations (Huber 1.345, Cauchy 2.385 are the classic 95 %
    /// efficiency values); ignored for `"none"`.
    pub robust_kernel_parameter: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        NoiseConfig {
            start_x_m: 0.0,
            start_y_m: 1.2,
            start_yaw_deg: 0.0,
            start_sigma_x_m: 0.025,
            start_sigma_y_m: 0.025,
            start_sigma_yaw_deg: 1.0,
            odometry_sigma_x_m: 0.15,
            odometry_sigma_y_m: 0.15,
            odometry_sigma_yaw_deg: 0.5,
            landmark_prior_sigma_m: 0.25,
            bearing_sigma_deg: 1.0,
            pnp_range_sigma_m: 0.05,
            robust_kernel: RobustKernel::Huber,
            robust_kernel_parameter: 1.345,
        }
    }
}

impl NoiseConfig {
    pub(crate) fn check(&self, c: &mut Checks) {
        c.range("noise.start_x_m", self.start_x_m, -1e6, 1e6);
        c.range("noise.start_y_m", self.start_y_m, -1e6, 1e6);
        c.range("noise.start_yaw_deg", self.start_yaw_deg, -180.0, 180.0);
        for (k, v) in [
            ("noise.start_sigma_x_m", self.start_sigma_x_m),
            ("noise.start_sigma_y_m", self.start_sigma_y_m),
            ("noise.odometry_sigma_x_m", self.odometry_sigma_x_m),
            ("noise.odometry_sigma_y_m", self.odometry_sigma_y_m),
            ("noise.landmark_prior_sigma_m", self.landmark_prior_sigma_m),
            ("noise.pnp_range_sigma_m", self.pnp_range_sigma_m),
        ] {
            c.range(k, v, 0.0001, 100.0);
        }
        for (k, v) in [
            ("noise.start_sigma_yaw_deg", self.start_sigma_yaw_deg),
            ("noise.odometry_sigma_yaw_deg", self.odometry_sigma_yaw_deg),
            ("noise.bearing_sigma_deg", self.bearing_sigma_deg),
        ] {
            c.range(k, v, 0.001, 180.0);
        }
        c.range(
            "noise.robust_kernel_parameter",
            self.robust_kernel_parameter,
            0.001,
            100.0,
        );
    }
}
