//! A recording run's life, from `start` to its close: the one place that creates, fills in and
//! closes a run directory ([`hal::record::RunDir`]), so the order that makes a run crash-safe
//! is written once.
//!
//! - Start ([`Supervisor::start`]): runs left unclean by a crash are recovered first, free
//!   space is checked against `recording.min_free_bytes`, then the directory is created with
//!   its `.recording` marker, `run.toml` and the calibration copy are written, the events
//!   log is opened with its `start` event (and one `recovered_previous` per recovered run),
//!   `lidar.pcap` and the camera's frame store are created, the directory is synced, and only
//!   then are the files handed to the writer threads.
//! - Stop ([`Supervisor::stop`]): both writers close their files; `run.toml` is rewritten
//!   with what the LIDAR unit reported in the recording ([`RunSnapshot::add_lidar_unit`]);
//!   the `stop` event is logged and synced; the marker is removed only if both files were
//!   closed, so a writer that did not answer leaves a run the next start recovers.
//! - Closed by the tick ([`Supervisor::check_run`]): a run a writer thread gave up on (full
//!   disk, write error), or one whose disk fell below `recording.min_free_bytes`, is stopped
//!   as above.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::sync::Arc;
use std::time::Duration;

use config::CameraRecord;
use hal::host_clock::{realtime_ns, ClockOffset};
use hal::pcap::{PcapWriter, PcapWriterOptions};
use hal::record::frame_store::FrameStoreWriter;
use hal::record::RunDir;
use serde_json::{json, Value};

use super::clocks::Sensor;
use super::supervisor::Supervisor;
use crate::camera::backend_name;
use crate::control::server::error_reply;
use crate::recorder::events::EventLog;
use crate::recorder::provenance::{utc_iso, RunSnapshot};
use crate::recorder::{self, disk_space, ActiveRun, RunRecovery};

/// How long `stop` waits for each writer thread to close its file.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);

/// Recovers every run under `root` still carrying the marker; logs what was done.
pub(super) fn recover_unclean(root: &Path) -> Vec<RunRecovery> {
    let runs = match recorder::unclean_runs(root) {
        Ok(r) => r,
        Err(e) => {
            log::error!("{}: cannot look for unclean runs: {e}", root.display());
            return Vec::new();
        }
    };
    let mut done = Vec::new();
    for dir in runs {
        match recorder::recover_run(&dir) {
            Ok(r) => {
                log::warn!("recovered a run left by a crash: {r}");
                done.push(r);
            }
            Err(e @ recorder::RecoverError::InUse { .. }) => log::warn!("{e}"),
            Err(e) => log::error!("{}: cannot recover: {e}", dir.display()),
        }
    }
    done
}

impl Supervisor {
    /// The `start` request: a new run directory, recording (see the module documentation).
    pub(super) fn start(&mut self) -> Value {
        if let Some(run) = &self.run {
            return error_reply(format!("already recording to {}", run.dir.display()));
        }
        let config = &self.options.config;
        let root = &config.recording.directory;
        self.recovered.extend(recover_unclean(root));
        if let Some((free, _)) = disk_space(root) {
            if free < config.recording.min_free_bytes {
                return error_reply(format!(
                    "only {free} bytes free on {}, below recording.min_free_bytes = {}",
                    root.display(),
                    config.recording.min_free_bytes
                ));
            }
        }
        let started_unix_ns = realtime_ns();
        let dir = match recorder::create_run_dir(root, started_unix_ns) {
            Ok(d) => d,
            Err(e) => {
                return error_reply(format!(
                    "cannot create a run directory in {}: {e}",
                    root.display()
                ))
            }
        };
        match self.open_run(&dir, started_unix_ns) {
            Ok(run) => {
                self.runs += 1;
                self.last_failure = None;
                log::info!("recording to {}", dir.display());
                let recovered = std::mem::take(&mut self.recovered);
                self.run = Some(run);
                // The new run's first models are recorded at the next tick.
                self.clocks.run_started();
                json!({"ok": true, "run_dir": dir, "recovered": recovered})
            }
            Err(e) => {
                log::error!("{}: {e}", dir.display());
                if let Err(e) = recorder::close_run_dir(&dir) {
                    log::error!("{}: {e}", dir.display());
                }
                error_reply(format!("cannot start recording in {}: {e}", dir.display()))
            }
        }
    }

    /// Writes the run's snapshot and events log, opens both streams' files and hands them to
    /// their threads.
    fn open_run(&mut self, dir: &Path, started_unix_ns: u64) -> Result<Arc<ActiveRun>, String> {
        let config = &self.options.config;
        let layout = RunDir::new(dir);
        let camera = CameraRecord {
            backend: if self.camera.is_some() {
                backend_name(config.camera.backend).to_owned()
            } else {
                "none".to_owned()
            },
            identity: self.camera_stats.identity().unwrap_or_default(),
        };
        let snapshot = RunSnapshot::prepare(config, dir, utc_iso(started_unix_ns), camera)
            .map_err(|e| format!("run.toml: {e}"))?;
        snapshot
            .write(&layout.run_toml())
            .map_err(|e| format!("{}: {e}", layout.run_toml().display()))?;
        self.run_snapshot = Some(snapshot);
        let events_path = layout.events_jsonl();
        let events =
            EventLog::open(&events_path).map_err(|e| format!("{}: {e}", events_path.display()))?;
        let clock = ClockOffset::sample();
        let run = Arc::new(ActiveRun {
            dir: dir.to_owned(),
            events,
            started_unix_ns,
            timeline_offset_ns: clock.realtime_minus_monotonic_ns,
            lidar_packets: Default::default(),
            lidar_bytes: Default::default(),
            camera_frames: Default::default(),
            camera_bytes: Default::default(),
            failed: Default::default(),
            failure: Default::default(),
        });
        let setup = self.receiver.stats().setup().clone();
        let camera_on = self.camera.is_some();
        let _ = run.events.log(
            "start",
            json!({
                "run_dir": dir,
                "config": self.options.config_path,
                "pid": std::process::id(),
                "clock": clock,
                "lidar": setup,
                "camera_backend": backend_name(config.camera.backend),
                "camera_state": self.camera_stats.state(),
                "camera_error": self.camera_stats.last_error(),
            }),
        );
        for r in &self.recovered {
            let _ = run.events.log(
                "recovered_previous",
                serde_json::to_value(r).unwrap_or(Value::Null),
            );
        }
        let pcap = layout.lidar_pcap();
        // recording.write_buffer_bytes sizes both streams' buffers (validated to 4 KiB..256 MiB).
        let buffer_bytes = usize::try_from(self.options.config.recording.write_buffer_bytes)
            .unwrap_or(hal::pcap::writer::WRITE_BUFFER_BYTES);
        let options = PcapWriterOptions {
            buffer_bytes,
            ..PcapWriterOptions::default()
        };
        let writer = PcapWriter::create(&pcap, options).map_err(|e| e.to_string())?;
        let camera_writer = if camera_on {
            Some(
                FrameStoreWriter::create_buffered(&layout.camera_dir(), buffer_bytes)
                    .map_err(|e| e.to_string())?,
            )
        } else {
            None
        };
        recorder::sync_dir(dir).map_err(|e| format!("{}: {e}", dir.display()))?;
        if !self.lidar_writer.start(writer, pcap, run.clone()) {
            return Err("the lidar writer thread is gone".to_owned());
        }
        if let (Some(camera), Some(w)) = (&self.camera, camera_writer) {
            if !camera.start(w, layout.camera_dir(), run.clone()) {
                log::error!("the camera thread is gone: recording the LIDAR only");
            }
        }
        Ok(run)
    }

    /// Stops the recording run (`reason` goes into its `stop` event), closes it and replies
    /// with what it recorded (see the module documentation).
    pub(super) fn stop(&mut self, reason: &str) -> Value {
        let Some(run) = self.run.take() else {
            return error_reply("not recording");
        };
        let lidar = self.lidar_writer.stop(STOP_TIMEOUT);
        let camera = self.camera.as_ref().and_then(|c| c.stop(STOP_TIMEOUT));
        if lidar.is_none() {
            log::error!("the lidar writer did not close lidar.pcap in time");
        }
        if self.camera.is_some() && camera.is_none() {
            log::error!("the camera thread did not close the frame store in time");
        }
        if let (Some(mut snapshot), Some(_)) = (self.run_snapshot.take(), lidar) {
            // lidar.pcap is closed: what the unit said about itself goes into run.toml.
            let layout = RunDir::new(&run.dir);
            snapshot.add_lidar_unit(&layout.lidar_pcap(), self.options.config.lidar.port);
            if let Err(e) = snapshot.write(&layout.run_toml()) {
                log::error!("{}: {e}", layout.run_toml().display());
            }
        }
        let lidar_packets = run.lidar_packets.load(Ordering::Relaxed);
        let camera_frames = run.camera_frames.load(Ordering::Relaxed);
        let bytes = run.bytes();
        let failure = run.failure();
        if let Some(f) = &failure {
            self.last_failure = Some(f.clone());
        }
        let _ = run.events.log(
            "stop",
            json!({
                "reason": reason,
                "lidar_packets": lidar_packets,
                "camera_frames": camera_frames,
                "bytes": bytes,
                "error": failure,
                "lidar_kernel_drops_total": self.receiver.stats().kernel_drops(),
                "lidar_ring_drops_total": self.receiver.stats().ring_drops(),
                "clock": {
                    "lidar": self.clocks.model(Sensor::Lidar),
                    "camera": self.clocks.model(Sensor::Camera),
                },
            }),
        );
        if let Err(e) = run.events.sync() {
            log::error!("{}: {e}", run.events.path().display());
        }
        // Only with both files closed is the run clean; a writer that did not answer leaves
        // the marker, and the next start recovers the run.
        let closed = lidar.is_some() && (self.camera.is_none() || camera.is_some());
        if closed {
            if let Err(e) = recorder::close_run_dir(&run.dir) {
                log::error!("{}: {e}", run.dir.display());
            }
        }
        let duration_s = realtime_ns().saturating_sub(run.started_unix_ns) as f64 * 1e-9;
        log::info!(
            "run {} closed ({reason}): {lidar_packets} LIDAR packets, {camera_frames} camera \
             frames, {bytes} bytes",
            run.dir.display()
        );
        let reply = json!({
            "ok": true,
            "run_dir": run.dir,
            "lidar_packets": lidar_packets,
            "camera_frames": camera_frames,
            "bytes": bytes,
            "failed": failure.is_some(),
        });
        self.last_run = Some((run, duration_s));
        reply
    }

    /// Once a second, while recording: closes the run if a writer thread gave up on it, or
    /// fails and closes it if free space fell below `recording.min_free_bytes`; else syncs
    /// its events log.
    pub(super) fn check_run(&mut self) {
        let Some(run) = self.run.clone() else {
            return;
        };
        let min_free = self.options.config.recording.min_free_bytes;
        if run.failed.load(Ordering::Acquire) {
            self.stop("write_failed");
        } else if let Some((free, _)) = disk_space(&run.dir) {
            if free < min_free {
                let message = format!(
                    "disk almost full: {free} bytes free, below recording.min_free_bytes = \
                     {min_free}"
                );
                log::error!("{message}: stopping the run");
                let _ = run.events.log(
                    "disk_low",
                    json!({"free_bytes": free, "min_free_bytes": min_free}),
                );
                run.fail(message);
                self.stop("disk_low");
            } else if let Err(e) = run.events.sync() {
                log::warn!("{}: {e}", run.events.path().display());
            }
        }
    }
}
