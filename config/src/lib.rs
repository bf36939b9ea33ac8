//! truthcart configuration: one TOML file describes a cart (its LIDAR, its camera and the six
//! sensors' intrinsics and extrinsics, the markers, the noise models, the fusion tuning, where
//! data goes). An empty file is valid: every key has a default, and
//! [`Config::default_toml`] prints them all with a one-line comment each.
//!
//! Loading is strict: an unknown key, a value of the wrong type, a number out of range or a
//! missing referenced file is an error that names the file, the line, the key and what is
//! allowed, and every problem in the file is reported at once ([`ConfigErrors`]):
//!
//! ```text
//! cart.toml:3:1: unknown key `expected_rmp` in [lidar] (expected one of: model, backend, ...)
//! cart.toml:7: lidar.max_range_m = 500 is out of range 0.1..=200
//! ```
//!
//! The crate knows nothing of `hal`: values are plain (addresses, paths, numbers, small enums)
//! and the binary maps them onto hal types. The camera extrinsic convention that the simulator
//! and the fusion share is documented in [`camera`].
//!
//! [`camera_description`] is the crate's other format: the camera description file of a camera
//! to localize or simulate (TOML, or OpenCV's FileStorage YAML / JSON), with errors of the
//! same kind.
//!
//! Paths: relative paths are relative to the config file's directory. [`Config::load`] checks
//! that referenced input files exist and returns the config with every path made absolute;
//! [`Config::from_toml_str`] leaves paths as written.

#![warn(missing_docs)]

pub mod camera;
pub mod camera_description;
mod checks;
mod document;
pub mod error;
pub mod fusion;
pub mod ipc;
pub mod lidar;
pub mod markers;
pub mod noise;
pub mod recording;
pub mod run;
mod template;
#[cfg(test)]
mod tests;

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

pub use camera::{
    BayerOrder, CameraBackend, CameraConfig, CameraGuid, SensorConfig, SensorId, SensorsConfig,
    VideoMode,
};
pub use camera_description::{CameraDescription, CameraFileFormat};
pub use error::{ConfigError, ConfigErrors, Location};
pub use fusion::FusionConfig;
pub use ipc::IpcConfig;
pub use lidar::{LidarConfig, LidarModel};
pub use markers::{ArucoDictionary, MarkersConfig, RangeMethod, RangeModel, UnknownIds};
pub use noise::{NoiseConfig, RobustKernel};
pub use recording::RecordingConfig;
pub use run::{CameraRecord, LidarRecord, RunRecord};

use checks::{quoted, Checks, Violation};
use document::Document;

/// The whole cart configuration: one value per TOML table.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct Config {
    /// `[lidar]`: the Velodyne.
    pub lidar: LidarConfig,
    /// `[camera]`: the Ladybug3 and its six sensors.
    pub camera: CameraConfig,
    /// `[markers]`: ArUco markers and range/bearing measurement.
    pub markers: MarkersConfig,
    /// `[noise]`: factor-graph noise models.
    pub noise: NoiseConfig,
    /// `[fusion]`: odometry and smoother tuning.
    pub fusion: FusionConfig,
    /// `[recording]`: raw recording.
    pub recording: RecordingConfig,
    /// `[ipc]`: shared-memory services and the control socket.
    pub ipc: IpcConfig,
    /// `[run]`: only in a run's `run.toml`: what the run was recorded with ([`run`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub run: Option<RunRecord>,
}

/// A path-valued key that names an input which must exist before a run.
struct InputPath<'a> {
    key: &'static str,
    path: &'a Path,
    /// Directories are acceptable (a frame-store replay is a run directory).
    directory_ok: bool,
}

impl Config {
    /// Parses and validates a config document. `origin` names it in errors (usually the file
    /// path as the user gave it). Paths are left as written and referenced files are not
    /// checked: see [`Config::check_files`] and [`Config::load`].
    pub fn from_toml_str(text: &str, origin: &str) -> Result<Config, ConfigErrors> {
        let doc = Document::parse(text, origin).map_err(ConfigErrors::new)?;
        let (config, mut errors) = doc.deserialize();
        errors.extend(doc.locate_violations(config.violations()));
        ConfigErrors::new(errors).into_result()?;
        Ok(config)
    }

    /// Reads, parses and validates the config file at `path`, checks that the files it refers
    /// to exist (relative paths resolved against the file's directory) and returns the config
    /// with all paths made absolute. Every problem found is returned at once.
    pub fn load(path: impl AsRef<Path>) -> Result<Config, ConfigErrors> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Io {
            what: "config",
            path: path.to_owned(),
            source,
        })?;
        let origin = path.display().to_string();
        let base_dir = base_dir_of(path);
        let doc = Document::parse(&text, &origin).map_err(ConfigErrors::new)?;
        let (mut config, mut errors) = doc.deserialize();
        errors.extend(doc.locate_violations(config.violations()));
        errors.extend(config.file_errors(&base_dir, |key| doc.locate_key_or_related(key, &[])));
        ConfigErrors::new(errors).into_result()?;
        config.resolve_paths(&base_dir);
        log::debug!("loaded config {origin}");
        Ok(config)
    }

    /// Checks the range and consistency rules on a config built or modified in code (errors
    /// carry no line). `from_toml_str` and `load` already do this.
    pub fn validate(&self) -> Result<(), ConfigErrors> {
        let errors = self
            .violations()
            .into_iter()
            .map(|v| v.into_error(Location::default(), None))
            .collect();
        ConfigErrors::new(errors).into_result()
    }

    /// Checks that the input files the config refers to exist: `lidar.calibration`,
    /// `markers.landmarks`, and the replay input of the `replay` camera backend
    /// (`camera.replay_path`). Relative paths are resolved against `base_dir`, the config file's
    /// directory. `load` already does this.
    pub fn check_files(&self, base_dir: &Path) -> Result<(), ConfigErrors> {
        let errors = self.file_errors(base_dir, |_| (Location::default(), None));
        ConfigErrors::new(errors).into_result()
    }

    /// Makes every relative path in the config absolute by joining it to `base_dir` (the config
    /// file's directory), so the config no longer depends on the working directory.
    pub fn resolve_paths(&mut self, base_dir: &Path) {
        let fix = |p: &mut PathBuf| *p = resolve(base_dir, p);
        for p in [
            self.lidar.calibration.as_mut(),
            self.camera.replay_path.as_mut(),
            self.markers.landmarks.as_mut(),
        ]
        .into_iter()
        .flatten()
        {
            fix(p);
        }
        fix(&mut self.recording.directory);
        fix(&mut self.ipc.control_socket);
    }

    /// A complete, commented config: every key with its default value and a one-line comment
    /// (meaning, unit, allowed range); optional keys appear commented out. It parses back to
    /// `Config::default()`. This is what `truthcart config default` prints.
    pub fn default_toml() -> String {
        template::default_toml()
    }

    /// This config as plain TOML (no comments; optional keys that are unset are omitted), for the
    /// per-run snapshot `run.toml`. `from_toml_str` of the result gives back an equal config.
    pub fn to_toml(&self) -> Result<String, ConfigErrors> {
        toml::to_string(self).map_err(|e| {
            ConfigErrors::from(ConfigError::Serialize {
                message: e.to_string(),
            })
        })
    }

    fn violations(&self) -> Vec<Violation> {
        let mut c = Checks::default();
        self.lidar.check(&mut c);
        self.camera.check(&mut c);
        self.markers.check(&mut c);
        self.noise.check(&mut c);
        self.fusion.check(&mut c);
        self.recording.check(&mut c);
        self.ipc.check(&mut c);
        self.check_across_sections(&mut c);
        c.violations
    }

    fn check_across_sections(&self, c: &mut Checks) {
        // A raw (Bayer) frame is six full images stacked; JPEG frames are capped by the
        // Format7 container, which is no larger.
        let (w, h) = (1616u64, 1232u64);
        let rows = if self.camera.mode.is_half_height() {
            h / 2
        } else {
            h
        };
        let raw_bytes = 6 * w * rows;
        if self.ipc.max_frame_bytes < raw_bytes {
            c.invalid(
                "ipc.max_frame_bytes",
                self.ipc.max_frame_bytes,
                format!(
                    "a frame of camera.mode = \"{}\" can be {raw_bytes} bytes",
                    self.camera.mode.as_str()
                ),
                &["camera.mode"],
            );
        }
    }

    fn input_paths(&self) -> Vec<InputPath<'_>> {
        let mut v = Vec::new();
        if let Some(p) = &self.lidar.calibration {
            v.push(InputPath {
                key: "lidar.calibration",
                path: p,
                directory_ok: false,
            });
        }
        if let (CameraBackend::Replay, Some(p)) = (self.camera.backend, &self.camera.replay_path) {
            v.push(InputPath {
                key: "camera.replay_path",
                path: p,
                directory_ok: true,
            });
        }
        if let Some(p) = &self.markers.landmarks {
            v.push(InputPath {
                key: "markers.landmarks",
                path: p,
                directory_ok: false,
            });
        }
        v
    }

    fn file_errors(
        &self,
        base_dir: &Path,
        locate: impl Fn(&str) -> (Location, Option<String>),
    ) -> Vec<ConfigError> {
        let mut errors = Vec::new();
        for input in self.input_paths() {
            let resolved = resolve(base_dir, input.path);
            let (at, written) = locate(input.key);
            let value = written.unwrap_or_else(|| quoted(input.path.display()));
            if !resolved.exists() {
                errors.push(ConfigError::MissingFile {
                    at,
                    key: input.key.to_owned(),
                    value,
                    resolved,
                });
            } else if !input.directory_ok && resolved.is_dir() {
                errors.push(ConfigError::Invalid {
                    at,
                    key: input.key.to_owned(),
                    value,
                    reason: format!("{} is a directory, not a file", resolved.display()),
                });
            }
        }
        errors
    }
}

/// `path` if absolute, else `base_dir/path`.
pub fn resolve(base_dir: &Path, path: &Path) -> PathBuf {
    if path.is_absolute() {
        path.to_owned()
    } else {
        base_dir.join(path)
    }
}

/// The absolute directory of a config file, against which its relative paths resolve.
fn base_dir_of(path: &Path) -> PathBuf {
    let dir = match path.parent() {
        Some(d) if !d.as_os_str().is_empty() => d.to_owned(),
        _ => PathBuf::from("."),
    };
    std::path::absolute(&dir).unwrap_or(dir)
}
