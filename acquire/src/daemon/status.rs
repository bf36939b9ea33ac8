//! The daemon's status document ([`contract::control::Status`] plus the `ipc` object), one
//! builder for both of its readers: the control socket's `status` request and
//! `<prefix>/daemon/status`, published once a second, so the two never disagree.

use std::sync::atomic::Ordering;

use serde_json::{json, Value};

use super::clocks::Sensor;
use super::supervisor::Supervisor;
use crate::camera::backend_name;
use crate::recorder::disk_space;
use contract::control::{CameraStatus, LidarStatus, RecordingStatus, Status, STATUS_VERSION};
use contract::status::STATUS_TOPIC;
use hal::host_clock::{monotonic_ns, realtime_ns};

impl Supervisor {
    /// The STATUS document (see [`contract::control`]), with the `ipc` object.
    pub(super) fn status_json(&self) -> Result<Value, serde_json::Error> {
        let mut status = serde_json::to_value(self.status())?;
        status["ipc"] = match &self.ipc {
            Ok(ipc) => {
                let mut v = serde_json::to_value(ipc.status())?;
                v["state"] = "ok".into();
                v
            }
            Err(e) => json!({"state": "off", "error": e, "stale": self.stale}),
        };
        Ok(status)
    }

    /// Once a second: the status JSON into `<prefix>/daemon/status`, when publishing.
    pub(super) fn publish_status(&mut self) {
        if self.ipc.is_err() {
            return;
        }
        match self.status_json().and_then(|v| serde_json::to_vec(&v)) {
            Ok(bytes) => {
                if let Ok(ipc) = self.ipc.as_mut() {
                    ipc.status_publisher().publish(&bytes);
                }
            }
            Err(e) => log::warn!("status for {}: {e}", STATUS_TOPIC),
        }
    }

    /// The status of the LIDAR, the camera and the recording, as of now.
    fn status(&self) -> Status {
        let s = self.receiver.stats().snapshot();
        let last_packet_age_s = (s.last_host_ns > 0)
            .then(|| monotonic_ns().saturating_sub(s.last_host_ns) as f64 * 1e-9);
        let lidar = LidarStatus {
            state: if self.lidar_writer.is_alive() {
                "ok"
            } else {
                "dead"
            }
            .to_owned(),
            local_address: s.setup.local_address.to_string(),
            packets: s.delivered,
            datagrams: s.datagrams,
            bytes: s.bytes,
            rate_pps: self.rates.lidar_pps,
            kernel_drops: s.kernel_drops,
            ring_drops: s.ring_drops,
            foreign_source_drops: s.foreign_source_drops,
            truncated: s.truncated,
            malformed_total: s.malformed_total,
            malformed: s.malformed,
            ring_slots: s.ring_slots,
            ring_high_water: s.ring_high_water,
            queued: s.queued,
            receive_buffer_granted_bytes: s.setup.receive_buffer_granted_bytes,
            last_packet_age_s,
            clock: self.clocks.model(Sensor::Lidar),
        };
        let c = &self.camera_stats;
        let last_sequence = c.last_sequence.load(Ordering::Relaxed);
        let state = c.state();
        let camera = CameraStatus {
            backend: backend_name(self.options.config.camera.backend).to_owned(),
            state: serde_json::to_value(state)
                .ok()
                .and_then(|v| v.as_str().map(str::to_owned))
                .unwrap_or_else(|| format!("{state:?}")),
            frames: c.frames.load(Ordering::Relaxed),
            bytes: c.bytes.load(Ordering::Relaxed),
            rate_fps: self.rates.camera_fps,
            gaps: c.gaps.load(Ordering::Relaxed),
            dropped_frames: c.dropped_frames.load(Ordering::Relaxed),
            sequence_restarts: c.sequence_restarts.load(Ordering::Relaxed),
            truncated: c.truncated.load(Ordering::Relaxed),
            errors: c.errors.load(Ordering::Relaxed),
            last_sequence: (last_sequence != u64::MAX).then_some(last_sequence),
            error: c.last_error(),
            clock: self.clocks.model(Sensor::Camera),
        };
        let config = &self.options.config;
        let disk = disk_space(&config.recording.directory);
        let (run, duration_s) = match (&self.run, &self.last_run) {
            (Some(run), _) => (
                Some(run),
                Some(realtime_ns().saturating_sub(run.started_unix_ns) as f64 * 1e-9),
            ),
            (None, Some((run, d))) => (Some(run), Some(*d)),
            (None, None) => (None, None),
        };
        let recording = RecordingStatus {
            state: if self.run.is_some() {
                "recording"
            } else if self.last_failure.is_some() {
                "failed"
            } else {
                "idle"
            }
            .to_owned(),
            directory: config.recording.directory.display().to_string(),
            run_dir: run.map(|r| r.dir.display().to_string()),
            started_unix_ns: run.map(|r| r.started_unix_ns),
            duration_s,
            lidar_packets: run.map_or(0, |r| r.lidar_packets.load(Ordering::Relaxed)),
            camera_frames: run.map_or(0, |r| r.camera_frames.load(Ordering::Relaxed)),
            bytes: run.map_or(0, |r| r.bytes()),
            runs: self.runs,
            error: self
                .run
                .as_ref()
                .and_then(|r| r.failure())
                .or_else(|| self.last_failure.clone()),
            disk_free_bytes: disk.map(|d| d.0),
            disk_total_bytes: disk.map(|d| d.1),
            min_free_bytes: config.recording.min_free_bytes,
        };
        Status {
            version: STATUS_VERSION,
            pid: std::process::id(),
            uptime_s: self.started.elapsed().as_secs_f64(),
            lidar,
            camera,
            recording,
        }
    }
}
