//! The control socket: how `truthcart start|stop|status` (and operators' scripts) talk to the
//! running daemon.
//!
//! # Transport
//!
//! A Unix stream socket, `RUNTIME_DIR/control.sock` (`truthcart acquire --runtime-dir DIR`;
//! default `$RUNTIME_DIRECTORY`, which systemd sets from `RuntimeDirectory=truthcart`, else
//! the directory of `ipc.control_socket`, `/run/truthcart`). The socket is mode 0660, owned
//! by the daemon's user and group. Each connection's peer credentials (`SO_PEERCRED`, plus
//! the supplementary groups of that pid) are checked (the daemon's `acquire::control::peer`): the daemon's own uid, root
//! and members of the daemon's group (the operators: `usermod -aG truthcart NAME`) are
//! served; anyone else gets one error reply and is disconnected (and the attempt is logged).
//!
//! # Protocol
//!
//! Newline-delimited JSON: one request object per line, one reply object per line, in order;
//! a connection may carry any number of requests. Requests:
//!
//! ```text
//! {"cmd":"start"}     begin a recording run (recovering unclean earlier runs first)
//! {"cmd":"stop"}      end the recording run: flush, sync, close
//! {"cmd":"status"}    the daemon's state
//! ```
//!
//! Every reply has `"ok"`: `true`, or `false` with `"error"` (a sentence for a person):
//!
//! ```text
//! {"ok":false,"error":"already recording to /var/lib/truthcart/runs/2026-12-13T23-17-07Z"}
//! {"ok":true,"run_dir":"/var/lib/truthcart/runs/2026-12-13T23-17-07Z","recovered":[RECOVERY...]}
//! {"ok":true,"run_dir":"...","lidar_packets":3472,"camera_frames":10,"bytes":4413120,"failed":false}
//! {"ok":true,"status":STATUS}
//! ```
//!
//! `RECOVERY` is the daemon's `acquire::recorder::RunRecovery` (`dir`, `was_unclean`, `lidar`: {`records`,
//! `bytes_kept`, `bytes_cut`, `defect`, `header_rewritten`} or null, `camera`: {`frames`,
//! `bytes_kept`, `bytes_cut`, `index_rebuilt`} or null, `events_bytes_cut`).
//!
//! # `STATUS` (schema version 1; fields are only ever added)
//!
//! ```text
//! {
//!   "version": 1,                      schema version
//!   "pid": 1234, "uptime_s": 12.5,
//!   "lidar": {
//!     "state": "ok" | "dead",          dead = the receive or writer thread has stopped
//!     "local_address": "0.0.0.0:2368",
//!     "packets": N,                    sensor datagrams taken from the ring (all kinds)
//!     "datagrams": N,                  datagrams read from the socket, any source
//!     "bytes": N,                      their payload bytes
//!     "rate_pps": F,                   packets per second over the last second
//!     "kernel_drops": N,               SO_RXQ_OVFL: dropped by the kernel (buffer full)
//!     "ring_drops": N,                 dropped because the ring was full
//!     "foreign_source_drops": N,       dropped for not coming from lidar.sensor_address
//!     "truncated": N,                  longer than a slot (1472 bytes), kept cut
//!     "malformed_total": N,
//!     "malformed": {"KIND": N, ...},   every hal::velodyne::MalformedKind, zeros included
//!     "ring_slots": N, "ring_high_water": N, "queued": N,
//!     "receive_buffer_granted_bytes": N,
//!     "last_packet_age_s": F | null,
//!     "clock": CLOCK | null            the sensor clock model (null before the first packet)
//!   },
//!   "camera": {
//!     "backend": "dc1394" | "simulator" | "replay",
//!     "state": "starting" | "ok" | "dead" | "ended",
//!     "frames": N, "bytes": N, "rate_fps": F,
//!     "gaps": N,                       places where the sequence id jumped
//!     "dropped_frames": N,             frames missing in those gaps (or reported dropped)
//!     "sequence_restarts": N, "truncated": N, "errors": N,
//!     "last_sequence": N | null,
//!     "error": "..." | null,           why it is dead / the latest source error
//!     "clock": CLOCK | null            the cycle-time clock model (null before the first
//!                                      frame with a cycle-time stamp)
//!   },
//!   "recording": {
//!     "state": "idle" | "recording" | "failed",   failed = the last run was stopped by an
//!                                                 error (disk full): see "error"
//!     "directory": "/var/lib/truthcart/runs",     recording.directory
//!     "run_dir": "..." | null,         the current run, or the last one
//!     "started_unix_ns": N | null,
//!     "duration_s": F | null,
//!     "lidar_packets": N, "camera_frames": N,
//!     "bytes": N,                      both streams, files' bytes so far
//!     "runs": N,                       runs started since the daemon started
//!     "error": "..." | null,
//!     "disk_free_bytes": N | null,     statvfs of recording.directory (available to the user)
//!     "disk_total_bytes": N | null,
//!     "min_free_bytes": N              recording.min_free_bytes
//!   }
//! }
//! ```
//!
//! `CLOCK` is a [`hal::clock_model::ClockModel`]: the sensor's own clock mapped onto the host
//! timeline, `host_ns = host_origin_ns + (offset_s + rate * (sensor_s - sensor_origin_s)) *
//! 1e9` for unwrapped sensor seconds `sensor_s` (LIDAR: the data packets' timestamp, µs past
//! the hour, as seconds, unwrapped across the hour; camera: the IEEE-1394 cycle time,
//! unwrapped across its 128 s):
//!
//! ```text
//! {
//!   "sensor_origin_s": F, "host_origin_ns": N, "offset_s": F, "rate": F,
//!   "drift_ppm": F,                    (rate - 1) * 1e6 (a replay's speed shows here too)
//!   "residual_rms_s": F, "residual_max_s": F,   least-delayed pairs above the line
//!   "pairs": N,                        pairs since the last restart
//!   "blocks": N, "rejected_blocks": N, block minima fitted / rejected as outliers
//!   "outliers": N,                     pairs too far from the model, left out
//!   "resets": N,                       model restarts (sensor clock steps or resets)
//!   "refits": N, "valid": bool,        valid = enough blocks: use it
//!   "fitted_host_ns": N                the latest pair when it was fitted
//! }
//! ```

pub mod client;

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use hal::clock_model::ClockModel;
use serde::{Deserialize, Serialize};

/// The socket's file name in the runtime directory.
pub const SOCKET_NAME: &str = "control.sock";
/// Where the socket lives when nothing else says.
pub const DEFAULT_RUNTIME_DIR: &str = "/run/truthcart";
/// The status schema version.
pub const STATUS_VERSION: u32 = 1;

/// The control socket's path: `runtime_dir/control.sock`; else `$RUNTIME_DIRECTORY` (its
/// first entry: systemd separates several with ':'); else `fallback` (the daemon's
/// `ipc.control_socket`) or `/run/truthcart/control.sock`.
pub fn socket_path(runtime_dir: Option<&Path>, fallback: Option<&Path>) -> PathBuf {
    if let Some(dir) = runtime_dir {
        return dir.join(SOCKET_NAME);
    }
    if let Some(dir) = std::env::var_os("RUNTIME_DIRECTORY") {
        let dir = dir
            .to_string_lossy()
            .split(':')
            .next()
            .unwrap_or("")
            .to_owned();
        if !dir.is_empty() {
            return PathBuf::from(dir).join(SOCKET_NAME);
        }
    }
    fallback.map_or_else(
        || Path::new(DEFAULT_RUNTIME_DIR).join(SOCKET_NAME),
        Path::to_owned,
    )
}

/// A request on the control socket.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(tag = "cmd", rename_all = "snake_case")]
pub enum Request {
    /// Begin a recording run.
    Start,
    /// End the recording run.
    Stop,
    /// Report the daemon's state.
    Status,
}

/// The daemon's state (see the module docs for the meaning of every field).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Status {
    /// Schema version ([`STATUS_VERSION`]).
    pub version: u32,
    /// The daemon's process id.
    pub pid: u32,
    /// Seconds since the daemon started.
    pub uptime_s: f64,
    /// The LIDAR.
    pub lidar: LidarStatus,
    /// The camera.
    pub camera: CameraStatus,
    /// Recording.
    pub recording: RecordingStatus,
}

/// The LIDAR's part of [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarStatus {
    /// `ok` or `dead`.
    pub state: String,
    /// The socket's bound address.
    pub local_address: String,
    /// Sensor datagrams taken from the ring.
    pub packets: u64,
    /// Datagrams read from the socket, any source.
    pub datagrams: u64,
    /// Their payload bytes.
    pub bytes: u64,
    /// Packets per second over the last second.
    pub rate_pps: f64,
    /// Dropped by the kernel.
    pub kernel_drops: u64,
    /// Dropped for a full ring.
    pub ring_drops: u64,
    /// Dropped for a foreign source address.
    pub foreign_source_drops: u64,
    /// Kept cut to a slot.
    pub truncated: u64,
    /// Malformed, all kinds.
    pub malformed_total: u64,
    /// Malformed by kind.
    pub malformed: BTreeMap<String, u64>,
    /// Ring size.
    pub ring_slots: u64,
    /// Most ring slots ever occupied.
    pub ring_high_water: u64,
    /// Datagrams waiting in the ring.
    pub queued: u64,
    /// Kernel receive buffer granted.
    pub receive_buffer_granted_bytes: u64,
    /// Seconds since the latest datagram.
    pub last_packet_age_s: Option<f64>,
    /// The sensor clock model, once there is a pair.
    #[serde(default)]
    pub clock: Option<ClockModel>,
}

/// The camera's part of [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CameraStatus {
    /// `camera.backend`.
    pub backend: String,
    /// `starting`, `ok`, `dead` or `ended`.
    pub state: String,
    /// Frames delivered.
    pub frames: u64,
    /// Their bytes.
    pub bytes: u64,
    /// Frames per second over the last second.
    pub rate_fps: f64,
    /// Sequence-id gaps.
    pub gaps: u64,
    /// Frames missing.
    pub dropped_frames: u64,
    /// Camera restarts seen in the sequence ids.
    pub sequence_restarts: u64,
    /// Frames longer than the buffer.
    pub truncated: u64,
    /// Source errors.
    pub errors: u64,
    /// The latest sequence id.
    pub last_sequence: Option<u64>,
    /// Why the camera is dead, or its latest error.
    pub error: Option<String>,
    /// The cycle-time clock model, once there is a pair.
    #[serde(default)]
    pub clock: Option<ClockModel>,
}

/// The recorder's part of [`Status`].
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RecordingStatus {
    /// `idle`, `recording` or `failed`.
    pub state: String,
    /// `recording.directory`.
    pub directory: String,
    /// The current run, or the last one.
    pub run_dir: Option<String>,
    /// When that run started, ns since the epoch.
    pub started_unix_ns: Option<u64>,
    /// How long it has been (or was) recording, seconds.
    pub duration_s: Option<f64>,
    /// LIDAR datagrams written.
    pub lidar_packets: u64,
    /// Camera frames written.
    pub camera_frames: u64,
    /// Bytes written, both streams.
    pub bytes: u64,
    /// Runs started since the daemon started.
    pub runs: u64,
    /// Why the last run failed.
    pub error: Option<String>,
    /// Free bytes on the recording file system (for unprivileged users).
    pub disk_free_bytes: Option<u64>,
    /// Size of the recording file system.
    pub disk_total_bytes: Option<u64>,
    /// `recording.min_free_bytes`.
    pub min_free_bytes: u64,
}
