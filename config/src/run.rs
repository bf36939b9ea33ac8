//! `[run]`: what a recording was made with, written by `truthcart acquire` into each run's
//! `run.toml` beside the config snapshot. A cart config leaves it out (it is accepted and
//! ignored there, so a run's `run.toml` can itself be used as a config).
//!
//! The config snapshot says what was *asked for*; `[run]` says what was *there*: the program,
//! the host, the sensors that answered (the camera's IEEE-1394 identity, the Velodyne's own
//! status-byte report: firmware, GPS state, temperature, the calibration stored in the unit)
//! and the exact calibration file used, copied into the run so re-processing it years later
//! does not depend on a file that has since been edited.

use serde::{Deserialize, Serialize};

/// `[run]`: the recording's provenance.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunRecord {
    /// The truthcart version that recorded the run.
    pub truthcart_version: String,
    /// The recording host's name.
    pub host: String,
    /// Start of the run, UTC (`YYYY-MM-DDTHH:MM:SSZ`).
    pub started_utc: String,
    /// `[run.lidar]`.
    pub lidar: LidarRecord,
    /// `[run.camera]`.
    pub camera: CameraRecord,
}

/// `[run.lidar]`: the Velodyne as recorded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarRecord {
    /// Where the per-laser calibration came from: the file given as `lidar.calibration` in
    /// the cart config (the snapshot's `lidar.calibration` names the copy in the run), or
    /// `"bundled"` (hal's HDL-64E S2.1 unit).
    pub calibration_source: String,
    /// SHA-256 of the calibration file's bytes (hex, what `sha256sum` prints), to tell
    /// copies apart; empty when bundled.
    pub calibration_sha256: String,
    /// The unit's firmware version byte (status type `V`), once the status cycle was seen.
    pub firmware_version: Option<u8>,
    /// The unit's GPS state byte (status type `G`).
    pub gps_status: Option<u8>,
    /// The unit's temperature at the start of the run, degrees Celsius (status type `T`).
    pub temperature_c: Option<u8>,
    /// Whether a whole calibration block was found in the status bytes at the start.
    pub unit_calibration_block: bool,
    /// Laser parameters where the unit's stored calibration differs from the one used to
    /// decode (0: the file is this unit's); unset without a block.
    pub unit_calibration_differences: Option<u32>,
    /// The calibration date stored in the unit (`YYYY-MM-DDTHH:MM:SS`), if it has one.
    pub unit_calibration_date: Option<String>,
    /// The motor speed configured in the unit, RPM.
    pub unit_motor_rpm: Option<i16>,
}

/// `[run.camera]`: the camera as recorded.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraRecord {
    /// The backend that ran: `dc1394`, `simulator`, `replay`, or `none` (no camera).
    pub backend: String,
    /// What the source says it is: for IEEE-1394, vendor, model and GUID; for the simulator,
    /// its image size; for a replay, the recording replayed.
    pub identity: String,
}
