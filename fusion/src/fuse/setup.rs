//! A fusion run's setup from the cart configuration.

use std::path::{Path, PathBuf};

use config::camera::SensorId;
use config::markers::{RangeMethod, UnknownIds};
use config::noise::RobustKernel;
use config::Config;
use hal::velodyne::Calibration;

use crate::camera::DecodeParams;
use crate::markers::MeasureConfig;
use crate::odometry::{OdometryConfig, RegistrationConfig};
use crate::smoother::isam::IsamParams;
use crate::smoother::noise::Robust;
use crate::smoother::se2::Pose2;

use super::camera::CameraFront;
use super::geotag::Rig;
use super::graph::GraphConfig;
use super::run::FuseSetup;
use super::survey::{positions, read_survey, SurveyedMarker};

/// Why the configuration does not make a fusion run.
#[derive(Debug, thiserror::Error)]
pub enum SetupError {
    /// The configured LIDAR calibration file could not be read or parsed.
    #[error("lidar.calibration {path}: {source}")]
    Calibration {
        /// The calibration file, resolved against the config file's directory.
        path: PathBuf,
        /// What is wrong with it.
        source: hal::velodyne::CalibrationError,
    },
    /// The landmark survey (`markers.landmarks`) could not be read or parsed.
    #[error("markers.landmarks: {0}")]
    Survey(#[from] super::survey::SurveyError),
    /// The camera front end could not be built (decode parameters, marker detector).
    #[error(transparent)]
    Camera(#[from] super::camera::CameraFrontError),
}

/// The setup, plus the survey as read (for the database's landmarks table).
pub struct Setup {
    /// Everything a [`super::FusionRun`] is built from.
    pub fuse: FuseSetup,
    /// The landmark survey, in file order (empty without `markers.landmarks`).
    pub survey: Vec<SurveyedMarker>,
}

/// Builds the run's setup from `cfg`. Relative paths in it (calibration, landmarks) are
/// taken from `base` (the config file's directory).
///
/// The LIDAR calibration follows the one rule of `rig::calibration`: `lidar.calibration`,
/// else `streamed`, the block the unit streamed in the capture's status bytes (known only
/// when the capture is at hand before decoding starts: fusion over a recorded run; live
/// fusion decodes from the first packet and passes `None`), else the bundled default.
pub fn setup_from_config(
    cfg: &Config,
    base: &Path,
    streamed: Option<Calibration>,
) -> Result<Setup, SetupError> {
    let resolve = |p: &Path| {
        if p.is_absolute() {
            p.to_owned()
        } else {
            base.join(p)
        }
    };
    let (calibration, choice) =
        rig::configured_calibration(&cfg.lidar, base, streamed).map_err(|e| {
            SetupError::Calibration {
                path: e.path,
                source: e.source,
            }
        })?;
    log::info!("LIDAR calibration: {} ({choice})", calibration.source);
    let f = &cfg.fusion;
    let odometry = OdometryConfig {
        deskew: f.odometry_deskew,
        voxel_size_m: f.odometry_voxel_size_m,
        max_points_per_voxel: f.odometry_max_points_per_voxel as usize,
        initial_threshold_m: f.odometry_initial_threshold_m,
        min_motion_m: f.odometry_min_motion_m,
        min_range_m: cfg.lidar.min_range_m,
        max_range_m: cfg.lidar.max_range_m,
        local_map_radius_m: f.odometry_local_map_radius_m,
        registration: RegistrationConfig {
            max_iterations: f.odometry_max_iterations as usize,
            convergence: f.odometry_convergence,
            ..RegistrationConfig::default()
        },
        ..OdometryConfig::default()
    };
    let s0 = cfg.camera.sensors.get(SensorId::S0);
    let (w, h) = (s0.width, s0.height);
    let rig = Rig {
        sensors: rig::head_model(&cfg.camera, w, h).sensors,
        platform_z_m: f.platform_height_m,
    };
    let params = DecodeParams::configured(&cfg.camera);
    let m = &cfg.markers;
    let facing = m
        .facing_sensors
        .iter()
        .filter_map(|s| SensorId::ALL.iter().position(|a| a == s))
        .collect();
    let measure = MeasureConfig {
        method: m.range_method,
        model: m.range_model.clone(),
        side_m: m.side_length_m,
    };
    let camera = CameraFront::new(
        params,
        m.dictionary,
        facing,
        measure,
        m.keyframe_threshold_px,
    )?;
    let n = &cfg.noise;
    let survey = match &m.landmarks {
        Some(p) => read_survey(&resolve(p))?,
        None => {
            log::warn!("no markers.landmarks survey: every marker is an unprimed landmark");
            Vec::new()
        }
    };
    let graph = GraphConfig {
        start: Pose2::new(n.start_x_m, n.start_y_m, n.start_yaw_deg.to_radians()),
        start_sigmas: [
            n.start_sigma_x_m,
            n.start_sigma_y_m,
            n.start_sigma_yaw_deg.to_radians(),
        ],
        odometry_sigmas: [
            n.odometry_sigma_x_m,
            n.odometry_sigma_y_m,
            n.odometry_sigma_yaw_deg.to_radians(),
        ],
        odometry_sigma_floor: [0.002, 0.002, 0.02f64.to_radians()],
        landmark_prior_sigma_m: n.landmark_prior_sigma_m,
        robust: match n.robust_kernel {
            RobustKernel::None => None,
            RobustKernel::Huber => Some(Robust::Huber {
                k: n.robust_kernel_parameter,
            }),
            RobustKernel::Cauchy => Some(Robust::Cauchy {
                k: n.robust_kernel_parameter,
            }),
        },
        add_unknown: m.unknown_ids == UnknownIds::AddUnprimed,
        isam: IsamParams {
            relinearize_threshold: f.smoother_relinearize_threshold,
            relinearize_skip: f.smoother_relinearize_skip as usize,
            ..IsamParams::default()
        },
    };
    let sigma_range_m = match m.range_method {
        RangeMethod::AreaRat12 => m.range_model.sigma_m,
        RangeMethod::Pnp => n.pnp_range_sigma_m,
    };
    // The ceiling sensor's tracker (none if that sensor does not look up or down).
    let ceiling = {
        let i = f.ceiling_sensor.index();
        rig.sensors
            .get(i)
            .and_then(crate::selfcal::ImageRotation::new)
            .map(|t| (i, t))
    };
    Ok(Setup {
        fuse: FuseSetup {
            calibration,
            odometry,
            camera,
            rig,
            graph,
            survey: positions(&survey),
            sigma_bearing_rad: n.bearing_sigma_deg.to_radians(),
            sigma_range_m,
            batch_after_run: f.batch_after_run,
            camera_delay_s: f.camera_delay_s,
            self_calibrate: f.self_calibrate,
            ceiling,
            marker_heights: survey.iter().filter_map(|m| Some((m.id, m.z_m?))).collect(),
        },
        survey,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::velodyne::calibration::CalibrationSource;

    #[test]
    fn the_lidar_calibration_is_the_file_else_the_streamed_block_else_the_bundled_one() {
        let cfg = Config::default();
        let base = Path::new(".");
        let bundled = setup_from_config(&cfg, base, None).expect("setup");
        assert_eq!(
            bundled.fuse.calibration.source,
            Calibration::builtin_hdl64e_s2().source
        );
        let mut streamed = Calibration::builtin_hdl64e_s2();
        streamed.source = CalibrationSource::StatusBlock;
        let setup = setup_from_config(&cfg, base, Some(streamed.clone())).expect("setup");
        assert_eq!(
            setup.fuse.calibration.source,
            CalibrationSource::StatusBlock
        );
        // A named file wins (and must be there), relative to the config's directory.
        let mut named = cfg.clone();
        named.lidar.calibration = Some(PathBuf::from("cal/unit.yaml"));
        let err = setup_from_config(&named, Path::new("/etc/cart"), Some(streamed))
            .err()
            .expect("no such file");
        assert!(err.to_string().contains("/etc/cart/cal/unit.yaml"), "{err}");
    }
}
