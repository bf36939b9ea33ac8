//! The configured Velodyne in the HAL's terms: its model, and the one rule for which
//! calibration decodes its data.
//!
//! **Which calibration.** In order: the file the configuration (or the command line) names;
//! else the calibration block the unit itself streams in its status bytes (an HDL-64E S2
//! sends its factory calibration in a cycle of about 4,160 packets, 1.2 s), when the capture
//! at hand holds a whole cycle of it; else the model's bundled default (HDL-64E S2: one real
//! S2.1 unit's, `hal/data/velodyne/64e_s2.1-sztaki.yaml`; HDL-32E: its fixed angles). Live
//! fusion decodes from the first packet, before a status cycle is complete, so it has no
//! streamed block and takes the file or the bundled default; every offline reader of a
//! capture (fusion over a run, `lidar info`, `lidar dump`, `odometry`, the recorder's
//! provenance) follows the whole rule.

use std::path::{Path, PathBuf};

use config::lidar::{LidarConfig, LidarModel};
use hal::velodyne::{Calibration, Model};

/// The HAL's model of the configured sensor.
pub fn velodyne_model(model: LidarModel) -> Model {
    match model {
        LidarModel::Hdl64eS2 => Model::Hdl64eS2,
        LidarModel::Hdl32e => Model::Hdl32e,
    }
}

/// Where the calibration a capture is decoded with came from.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum CalibrationChoice {
    /// The file named by the configuration or the command line.
    File(PathBuf),
    /// The block the unit streamed in its status bytes.
    Streamed,
    /// The model's bundled default.
    Bundled,
}

impl std::fmt::Display for CalibrationChoice {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            CalibrationChoice::File(p) => write!(f, "file {}", p.display()),
            CalibrationChoice::Streamed => f.write_str("streamed by the unit"),
            CalibrationChoice::Bundled => f.write_str("bundled default"),
        }
    }
}

/// A calibration file that could not be used.
#[derive(Debug, thiserror::Error)]
#[error("calibration {path}: {source}")]
pub struct CalibrationError {
    /// The file.
    pub path: PathBuf,
    /// Why it could not be read.
    #[source]
    pub source: hal::velodyne::CalibrationError,
}

/// The model's bundled default calibration.
pub fn bundled(model: Model) -> Calibration {
    match model {
        Model::Hdl64eS2 => Calibration::builtin_hdl64e_s2(),
        Model::Hdl32e => Calibration::hdl32e(),
    }
}

/// The calibration to decode with, by the rule of the module documentation: `file` if given,
/// else `streamed` if the capture carried one, else the bundled default of `model`.
pub fn calibration(
    model: Model,
    file: Option<&Path>,
    streamed: Option<Calibration>,
) -> Result<(Calibration, CalibrationChoice), CalibrationError> {
    if let Some(path) = file {
        let calibration = Calibration::load(path).map_err(|source| CalibrationError {
            path: path.to_owned(),
            source,
        })?;
        return Ok((calibration, CalibrationChoice::File(path.to_owned())));
    }
    if let Some(streamed) = streamed {
        return Ok((streamed, CalibrationChoice::Streamed));
    }
    Ok((bundled(model), CalibrationChoice::Bundled))
}

/// The calibration a run configured with `lidar` decodes with: `lidar.calibration` resolved
/// against `base` (the config file's directory), else `streamed`, else the bundled default.
pub fn configured_calibration(
    lidar: &LidarConfig,
    base: &Path,
    streamed: Option<Calibration>,
) -> Result<(Calibration, CalibrationChoice), CalibrationError> {
    let file = lidar.calibration.as_ref().map(|p| {
        if p.is_absolute() {
            p.clone()
        } else {
            base.join(p)
        }
    });
    calibration(velodyne_model(lidar.model), file.as_deref(), streamed)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_file_beats_the_stream_which_beats_the_bundled_default() {
        let (bundled_64, choice) = calibration(Model::Hdl64eS2, None, None).expect("bundled");
        assert_eq!(choice, CalibrationChoice::Bundled);
        assert_eq!(bundled_64.lasers.len(), 64);
        let (bundled_32, _) = calibration(Model::Hdl32e, None, None).expect("bundled");
        assert_eq!(bundled_32.lasers.len(), 32);
        let (_, choice) =
            calibration(Model::Hdl64eS2, None, Some(bundled_32.clone())).expect("streamed");
        assert_eq!(choice, CalibrationChoice::Streamed);
        let e = calibration(
            Model::Hdl64eS2,
            Some(Path::new("/no/such.yaml")),
            Some(bundled_32),
        )
        .expect_err("a named file must exist");
        assert!(e.to_string().contains("/no/such.yaml"), "{e}");
    }

    #[test]
    fn a_relative_calibration_is_taken_from_the_config_directory() {
        let lidar = LidarConfig {
            calibration: Some(PathBuf::from("cal/unit.yaml")),
            ..LidarConfig::default()
        };
        let e = configured_calibration(&lidar, Path::new("/etc/truthcart"), None)
            .expect_err("no such file");
        assert_eq!(e.path, Path::new("/etc/truthcart/cal/unit.yaml"));
    }
}
