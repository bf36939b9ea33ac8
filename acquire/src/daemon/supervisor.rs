//! The supervisor: the daemon's main thread, the one owner of the recording state (the run,
//! the last run, recovered runs) and of the handles of the threads and services. Everything
//! that changes that state happens here, in one loop, so control requests, the
//! once-a-second tick and shutdown never race each other.
//!
//! The loop wakes at least every 100 ms (a request, or the wait's timeout): it serves the
//! request, follows the clock models ([`Supervisor::watch_clocks`]), and once a second ticks:
//! clock models and status published, rates sampled, the run checked (a writer that gave up,
//! free disk space), the systemd watchdog pinged while the LIDAR writer makes progress.

use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, RecvTimeoutError};
use serde_json::{json, Value};

use super::clocks::Clocks;
use super::DaemonOptions;
use crate::camera::{CameraStats, CameraThread};
use crate::control::server::{error_reply, Envelope};
use crate::lidar::LidarReceiver;
use crate::notify;
use crate::publish::cleanup::StaleCleanup;
use crate::publish::IpcPublishers;
use crate::recorder::lidar::LidarWriter;
use crate::recorder::provenance::RunSnapshot;
use crate::recorder::{ActiveRun, RunRecovery};
use contract::control;

/// The longest the loop waits for a request before it looks at the clocks and the tick.
const REQUEST_WAIT: Duration = Duration::from_millis(100);
/// How often the loop ticks.
const TICK_INTERVAL: Duration = Duration::from_secs(1);

/// The packet and frame rates, sampled once a second.
#[derive(Debug, Default)]
pub(super) struct Rates {
    /// When the counts were taken.
    at: Option<Instant>,
    /// LIDAR datagrams delivered, at `at`.
    lidar_packets: u64,
    /// Camera frames, at `at`.
    camera_frames: u64,
    /// LIDAR datagrams per second over the last interval.
    pub(super) lidar_pps: f64,
    /// Camera frames per second over the last interval.
    pub(super) camera_fps: f64,
}

/// The systemd watchdog, when the service runs under one.
#[derive(Debug)]
pub(super) struct Watchdog {
    interval: Duration,
    last_ping: Instant,
    last_heartbeat: u64,
}

impl Watchdog {
    /// The watchdog systemd asks for (`WATCHDOG_USEC`), if any.
    pub(super) fn from_systemd() -> Option<Watchdog> {
        notify::watchdog_interval().map(|interval| Watchdog {
            interval,
            last_ping: Instant::now(),
            last_heartbeat: 0,
        })
    }
}

/// The daemon's state, owned by the supervisor thread (see the module documentation).
pub(super) struct Supervisor {
    /// The sensor clock models as followed, published and recorded.
    pub(super) clocks: Clocks,
    /// How the daemon was started.
    pub(super) options: DaemonOptions,
    /// The LIDAR receive thread.
    pub(super) receiver: LidarReceiver,
    /// The LIDAR writer thread.
    pub(super) lidar_writer: LidarWriter,
    /// The camera thread, if the camera source opened.
    pub(super) camera: Option<CameraThread>,
    /// The camera thread's counters and state.
    pub(super) camera_stats: Arc<CameraStats>,
    /// The services, or why there are none.
    pub(super) ipc: Result<IpcPublishers, String>,
    /// What the cleanup of dead iceoryx2 nodes did at start.
    pub(super) stale: StaleCleanup,
    /// The run being recorded.
    pub(super) run: Option<Arc<ActiveRun>>,
    /// The current run's run.toml, completed at stop with what the LIDAR said about itself.
    pub(super) run_snapshot: Option<RunSnapshot>,
    /// The last closed run and how long it recorded, seconds.
    pub(super) last_run: Option<(Arc<ActiveRun>, f64)>,
    /// Why the last run was stopped by an error.
    pub(super) last_failure: Option<String>,
    /// Runs started since the daemon started.
    pub(super) runs: u64,
    /// When the daemon started.
    pub(super) started: Instant,
    /// Runs recovered since the last start, to be logged into the next run's events.
    pub(super) recovered: Vec<RunRecovery>,
    /// The rates the status reports.
    pub(super) rates: Rates,
    /// The systemd watchdog, if any.
    pub(super) watchdog: Option<Watchdog>,
}

impl Supervisor {
    /// Serves requests from `inbox` until `shutdown` (a signal) or `stop` (the embedding
    /// program) is set, or every sender of requests is gone.
    pub(super) fn serve(
        &mut self,
        inbox: &Receiver<Envelope>,
        shutdown: &AtomicBool,
        stop: &AtomicBool,
    ) {
        let mut next_tick = Instant::now();
        while !shutdown.load(Ordering::Acquire) && !stop.load(Ordering::Acquire) {
            match inbox.recv_timeout(REQUEST_WAIT) {
                Ok(envelope) => {
                    let reply = self.handle(envelope.request);
                    let _ = envelope.reply.send(reply);
                }
                Err(RecvTimeoutError::Timeout) => {}
                Err(RecvTimeoutError::Disconnected) => break,
            }
            self.watch_clocks();
            if Instant::now() >= next_tick {
                next_tick = Instant::now() + TICK_INTERVAL;
                self.tick();
            }
        }
    }

    /// One control request's reply.
    fn handle(&mut self, request: control::Request) -> Value {
        match request {
            control::Request::Start => self.start(),
            control::Request::Stop => match &self.run {
                Some(_) => self.stop("request"),
                None => error_reply("not recording"),
            },
            control::Request::Status => match self.status_json() {
                Ok(status) => json!({"ok": true, "status": status}),
                Err(e) => error_reply(format!("status: {e}")),
            },
        }
    }

    /// Once a second: rates, clock models and status published, disk space, failed runs,
    /// events sync, watchdog.
    fn tick(&mut self) {
        self.publish_clocks_periodically();
        self.publish_status();
        let now = Instant::now();
        self.sample_rates(now);
        self.check_run();
        self.ping_watchdog(now);
    }

    /// The packet and frame rates since the last tick.
    fn sample_rates(&mut self, now: Instant) {
        let lidar_packets = self.receiver.stats().delivered();
        let camera_frames = self.camera_stats.frames.load(Ordering::Relaxed);
        if let Some(at) = self.rates.at {
            let dt = now.duration_since(at).as_secs_f64().max(1e-3);
            self.rates.lidar_pps =
                lidar_packets.saturating_sub(self.rates.lidar_packets) as f64 / dt;
            self.rates.camera_fps =
                camera_frames.saturating_sub(self.rates.camera_frames) as f64 / dt;
        }
        self.rates.at = Some(now);
        self.rates.lidar_packets = lidar_packets;
        self.rates.camera_frames = camera_frames;
    }

    /// `WATCHDOG=1`, at half the watchdog's interval, and only if the LIDAR writer thread
    /// made progress since the last ping (so a stuck writer gets the daemon restarted).
    fn ping_watchdog(&mut self, now: Instant) {
        if let Some(w) = self.watchdog.as_mut() {
            let heartbeat = self.lidar_writer.heartbeat();
            if now.duration_since(w.last_ping) >= w.interval / 2 && heartbeat != w.last_heartbeat {
                if let Err(e) = notify::notify("WATCHDOG=1") {
                    log::warn!("sd_notify WATCHDOG=1: {e}");
                }
                w.last_ping = now;
                w.last_heartbeat = heartbeat;
            }
        }
    }
}
