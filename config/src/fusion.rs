//! `[fusion]`: LIDAR odometry and smoother tuning.

use serde::{Deserialize, Serialize};

use crate::camera::SensorId;
use crate::checks::Checks;

/// `[fusion]`: parameters of the scan registration (KISS-ICP style) and of the smoother.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct FusionConfig {
    /// Remove the motion distortion within each scan before registering it.
    pub odometry_deskew: bool,
    /// Voxel edge of the downsampled scan and the local map, metres.
    pub odometry_voxel_size_m: f64,
    /// Points kept per voxel of the local map.
    pub odometry_max_points_per_voxel: u32,
    /// Radius of the local map around the cart, metres: voxels farther than this from the
    /// cart are dropped after every scan, which bounds the map's memory and the cost of a
    /// registration however long the run.
    pub odometry_local_map_radius_m: f64,
    /// Correspondence threshold before the adaptive threshold has seen motion, metres.
    pub odometry_initial_threshold_m: f64,
    /// Motion below which a scan does not update the adaptive threshold, metres.
    pub odometry_min_motion_m: f64,
    /// Iteration cap of one registration.
    pub odometry_max_iterations: u32,
    /// Registration stops when the update is below this (norm of the se(3) increment).
    pub odometry_convergence: f64,
    /// Incremental smoother: relinearize variables whose update exceeds this.
    pub smoother_relinearize_threshold: f64,
    /// Incremental smoother: check for relinearization every this many updates.
    pub smoother_relinearize_skip: u32,
    /// Run a batch optimization over the whole graph after the run ends.
    pub batch_after_run: bool,
    /// Height of the platform origin (the LIDAR centre) above the floor, metres: the z of
    /// every geo-tag (the smoother is planar).
    pub platform_height_m: f64,
    /// The camera's fixed delay from exposure to host arrival beyond the frame's bus
    /// transfer, seconds: what fusion stamps frames with until the run has measured it (a
    /// prior, not a fact: the end of the run replaces it with its own estimate when
    /// `self_calibrate` is on and the run turned enough to show it).
    pub camera_delay_s: f64,
    /// At the end of the run, measure the camera's delay (image rotation of
    /// `ceiling_sensor` against the LIDAR's yaw) and the head's planar mount (marker
    /// keyframes against the trajectory and the survey), and re-solve and re-tag with them.
    pub self_calibrate: bool,
    /// The sensor looking at the ceiling, whose image rotation is the cart's yaw.
    pub ceiling_sensor: SensorId,
}

impl Default for FusionConfig {
    fn default() -> Self {
        FusionConfig {
            odometry_deskew: true,
            // Measured on the simulated hallway: 0.3-0.5 m all reach < 0.1% drift.
            odometry_voxel_size_m: 0.4,
            odometry_max_points_per_voxel: 20,
            // The sensor's range (lidar.max_range_m): indoors nothing farther is ever seen.
            odometry_local_map_radius_m: 120.0,
            odometry_initial_threshold_m: 2.0,
            odometry_min_motion_m: 0.1,
            // Gauss-Newton converges in 3-10 iterations on consecutive scans; the cap only
            // bounds a registration that oscillates.
            odometry_max_iterations: 50,
            odometry_convergence: 1e-4,
            smoother_relinearize_threshold: 0.1,
            smoother_relinearize_skip: 1,
            batch_after_run: true,
            platform_height_m: 0.934,
            camera_delay_s: 0.0,
            self_calibrate: true,
            ceiling_sensor: SensorId::S5,
        }
    }
}

impl FusionConfig {
    pub(crate) fn check(&self, c: &mut Checks) {
        c.range("fusion.camera_delay_s", self.camera_delay_s, -1.0, 1.0);
        c.range(
            "fusion.platform_height_m",
            self.platform_height_m,
            0.0,
            10.0,
        );
        c.range(
            "fusion.odometry_voxel_size_m",
            self.odometry_voxel_size_m,
            0.01,
            5.0,
        );
        c.range(
            "fusion.odometry_max_points_per_voxel",
            self.odometry_max_points_per_voxel,
            1,
            1000,
        );
        c.range(
            "fusion.odometry_local_map_radius_m",
            self.odometry_local_map_radius_m,
            1.0,
            500.0,
        );
        c.range(
            "fusion.odometry_initial_threshold_m",
            self.odometry_initial_threshold_m,
            0.01,
            20.0,
        );
        c.range(
            "fusion.odometry_min_motion_m",
            self.odometry_min_motion_m,
            0.0,
            10.0,
        );
        c.range(
            "fusion.odometry_max_iterations",
            self.odometry_max_iterations,
            1,
            10_000,
        );
        c.range(
            "fusion.odometry_convergence",
            self.odometry_convergence,
            1e-12,
            1.0,
        );
        c.range(
            "fusion.smoother_relinearize_threshold",
            self.smoother_relinearize_threshold,
            0.0,
            10.0,
        );
        c.range(
            "fusion.smoother_relinearize_skip",
            self.smoother_relinearize_skip,
            1,
            1000,
        );
    }
}
