//! The acquisition daemon (`truthcart acquire`): the LIDAR receive path and its writer
//! thread, the camera thread, the control socket, signals and systemd notifications, and the
//! supervisor loop that owns the recording state.
//!
//! ```text
//!  lidar-receive ─ring─> lidar-writer ──> lidar.pcap         (recording)
//!                             └─────────> <prefix>/lidar/packets (iceoryx2, always)
//!  camera ──────────────────────────────> camera/ frame store (recording)
//!        └──────────────────────────────> <prefix>/camera/frames (iceoryx2, always)
//!  control (+ one thread per connection) ──requests──> supervisor (this thread)
//!  signals (sigwait) ──flag──> supervisor: stop the run, flush, sync, exit 0
//! ```
//!
//! The supervisor wakes at least every 100 ms: serves control requests, publishes the clock
//! models at once when the LIDAR writer or camera thread refitted one notably (and records a
//! `clock_model` event if a run is recording), and once a second publishes the clock models
//! and the status JSON (`<prefix>/clock/models`, `<prefix>/daemon/status`), samples rates,
//! checks free disk space against `recording.min_free_bytes`, closes a run a
//! writer thread gave up on (full disk), syncs the events log and, under a systemd watchdog,
//! pings `WATCHDOG=1` only if the LIDAR writer thread made progress since the last ping (so a
//! stuck writer gets the daemon restarted). SIGTERM and SIGINT are blocked in every thread
//! and taken by one thread with `sigwait`: the one signal owner (the iceoryx2 node is
//! created with signal handling disabled).
//!
//! Before the services are created, the resources of dead iceoryx2 nodes (a daemon or a
//! subscriber killed with -9) are removed, and `/dev/shm` is checked for the worst case the
//! services reserve; the status JSON's `ipc` object reports both, the subscribers connected
//! and what was published.

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::{CameraRecord, Config};
use crossbeam_channel::RecvTimeoutError;
use hal::clock_model::ClockModel;
use hal::pcap::{PcapWriter, PcapWriterOptions};
use hal::record::frame_store::FrameStoreWriter;
use hal::record::RunDir;
use nix::sys::signal::{SigSet, Signal};
use serde_json::{json, Value};

use crate::camera::{backend_name, CameraStats, CameraThread};
use crate::control::server::{error_reply, ControlServer, Envelope};
use crate::lidar::{LidarReceiver, ReceiverOptions};
use crate::notify;
use crate::publish::cleanup::{self, StaleCleanup};
use crate::publish::clock::{notably_changed, SharedClockModel};
use crate::publish::{shm, CameraPublisher, IpcPublishers, LidarPublisher};
use crate::recorder::events::{EventLog, CLOCK_EVENT_INTERVAL};
use crate::recorder::lidar::LidarWriter;
use crate::recorder::provenance::{utc_iso, RunSnapshot};
use crate::recorder::{self, ActiveRun, RunRecovery};
use contract::control::{self, CameraStatus, LidarStatus, RecordingStatus, Status, STATUS_VERSION};
use contract::status::STATUS_TOPIC;
use contract::{IpcError, ServiceLayout};
use hal::host_clock::{monotonic_ns, realtime_ns, ClockOffset};

/// How long `stop` waits for each writer thread to close its file.
const STOP_TIMEOUT: Duration = Duration::from_secs(20);
/// How long the camera source may take to open.
const CAMERA_OPEN_TIMEOUT: Duration = Duration::from_secs(30);

/// How the daemon is started.
#[derive(Debug, Clone)]
pub struct DaemonOptions {
    /// The cart configuration.
    pub config: Config,
    /// Where it was loaded from (recorded in the start event).
    pub config_path: PathBuf,
    /// The control socket's path.
    pub socket_path: PathBuf,
    /// Set by the embedding program (`truthcart replay`) to end the daemon as SIGTERM does.
    pub stop: Option<Arc<AtomicBool>>,
}

/// Why the daemon could not start.
#[derive(Debug, thiserror::Error)]
pub enum DaemonError {
    /// Signals could not be set up.
    #[error("blocking SIGTERM/SIGINT for the signal thread: {0}")]
    Signals(#[source] nix::Error),
    /// The LIDAR receive path could not start.
    #[error("lidar: {0}")]
    Lidar(#[from] crate::lidar::LidarReceiveError),
    /// A thread could not be started.
    #[error("starting the {what} thread: {source}")]
    Thread {
        /// Which thread.
        what: &'static str,
        /// The reason.
        #[source]
        source: std::io::Error,
    },
    /// The control socket could not be set up.
    #[error(transparent)]
    Control(#[from] crate::control::server::ControlError),
    /// The iceoryx2 services could not be set up.
    #[error("iceoryx2 publishing: {0}")]
    Ipc(#[from] IpcError),
}

/// Runs the daemon until SIGTERM or SIGINT; returns after the run (if any) is closed.
pub fn run(options: DaemonOptions) -> Result<(), DaemonError> {
    // Before any thread exists, so that every thread inherits the mask and only the signal
    // thread ever takes these signals.
    let mut signals = SigSet::empty();
    signals.add(Signal::SIGTERM);
    signals.add(Signal::SIGINT);
    signals.thread_block().map_err(DaemonError::Signals)?;
    let shutdown = Arc::new(AtomicBool::new(false));
    let flag = shutdown.clone();
    std::thread::Builder::new()
        .name("signals".to_owned())
        .spawn(move || match signals.wait() {
            Ok(signal) => {
                log::info!("{signal}: stopping");
                flag.store(true, Ordering::Release);
            }
            Err(e) => log::error!("sigwait: {e}"),
        })
        .map_err(|source| DaemonError::Thread {
            what: "signal",
            source,
        })?;

    let config = &options.config;
    let root = config.recording.directory.clone();
    if let Err(e) = std::fs::create_dir_all(&root) {
        log::error!(
            "recording.directory {}: {e}: recording will fail until it can be created",
            root.display()
        );
    }
    // The socket first: a second daemon started by mistake stops here, before it could touch
    // the runs of the one already recording.
    let (requests, inbox) = crossbeam_channel::unbounded::<Envelope>();
    let server = ControlServer::bind(&options.socket_path, requests)?;
    let recovered = recover_unclean(&root);
    let stale = remove_stale_nodes();
    let (ipc, lidar_publisher, camera_publisher) = match start_ipc(&config.ipc, stale) {
        Ok((ipc, lidar, camera)) => (Ok(ipc), Some(lidar), Some(camera)),
        // Too little shared memory is a setup error to fix before the cart drives.
        Err(e @ IpcError::ShmTooSmall { .. }) => return Err(e.into()),
        // Anything else (e.g. another daemon already publishing under this prefix): record
        // all the same, without publishing, and say so in the log and the status.
        Err(e) => {
            log::error!("{e}: running without iceoryx2 publishing");
            (Err(e.to_string()), None, None)
        }
    };
    let services = match &ipc {
        Ok(ipc) => {
            let l = ipc.layout();
            format!("{}, {}, {} and {}", l.lidar, l.camera, l.clock, l.status)
        }
        Err(_) => "nothing (see above)".to_owned(),
    };

    let (receiver, consumer) =
        LidarReceiver::start_with(&config.lidar, &ReceiverOptions::default())?;
    let sync_interval = Duration::from_millis(config.recording.fsync_interval_ms);
    let lidar_writer = LidarWriter::spawn(
        consumer,
        sync_interval,
        receiver.local_address(),
        lidar_publisher,
    )
    .map_err(|source| DaemonError::Thread {
        what: "lidar writer",
        source,
    })?;
    let (camera, camera_stats) = CameraThread::spawn(
        config.camera.clone(),
        sync_interval,
        CAMERA_OPEN_TIMEOUT,
        Some(receiver.stats().clone()),
        camera_publisher,
    );
    log::info!(
        "acquiring: lidar on {}, camera {} ({:?}), control socket {}, publishing on {}",
        receiver.local_address(),
        backend_name(config.camera.backend),
        camera_stats.state(),
        server.path().display(),
        services,
    );
    if let Err(e) = notify::notify("READY=1") {
        log::warn!("sd_notify READY=1: {e}");
    }

    let mut daemon = Supervisor {
        clocks: Clocks::new(lidar_writer.clock().clone(), camera_stats.clock.clone()),
        options: options.clone(),
        receiver,
        lidar_writer,
        camera,
        camera_stats,
        ipc,
        stale,
        run: None,
        run_snapshot: None,
        last_run: None,
        last_failure: None,
        runs: 0,
        started: Instant::now(),
        recovered,
        rates: Rates::default(),
        watchdog: notify::watchdog_interval().map(|interval| Watchdog {
            interval,
            last_ping: Instant::now(),
            last_heartbeat: 0,
        }),
    };
    let mut next_tick = Instant::now();
    let stop = options.stop.clone().unwrap_or_default();
    while !shutdown.load(Ordering::Acquire) && !stop.load(Ordering::Acquire) {
        match inbox.recv_timeout(Duration::from_millis(100)) {
            Ok(envelope) => {
                let reply = daemon.handle(envelope.request);
                let _ = envelope.reply.send(reply);
            }
            Err(RecvTimeoutError::Timeout) => {}
            Err(RecvTimeoutError::Disconnected) => break,
        }
        daemon.watch_clocks();
        if Instant::now() >= next_tick {
            next_tick = Instant::now() + Duration::from_secs(1);
            daemon.tick();
        }
    }

    if let Err(e) = notify::notify("STOPPING=1") {
        log::warn!("sd_notify STOPPING=1: {e}");
    }
    if daemon.run.is_some() {
        let reply = daemon.stop("signal");
        log::info!("run closed: {reply}");
    }
    drop(server);
    let Supervisor {
        receiver,
        lidar_writer,
        camera,
        ipc,
        ..
    } = daemon;
    drop(camera);
    if let Err(e) = receiver.stop() {
        log::error!("{e}");
    }
    // After the receiver: the writer drains what the ring still holds.
    drop(lidar_writer);
    // Last: the ports in the threads above are gone, the services can go.
    drop(ipc);
    log::info!("stopped");
    Ok(())
}

/// Removes what dead iceoryx2 nodes left behind; logs and returns what was done.
fn remove_stale_nodes() -> StaleCleanup {
    match cleanup::remove_stale_nodes() {
        Ok(s) => {
            if s.dead_nodes > 0 {
                log::warn!(
                    "iceoryx2: {} dead nodes found, {} cleaned, {} could not be cleaned",
                    s.dead_nodes,
                    s.cleaned,
                    s.failed
                );
            }
            s
        }
        Err(e) => {
            log::error!("{e}: stale iceoryx2 resources are left in place");
            StaleCleanup::default()
        }
    }
}

/// Checks `/dev/shm` has room for the worst case, and creates the services and their
/// publishers.
fn start_ipc(
    config: &config::IpcConfig,
    stale: StaleCleanup,
) -> Result<(IpcPublishers, LidarPublisher, CameraPublisher), IpcError> {
    let layout = ServiceLayout::new(config);
    let needed = layout.reserved_bytes();
    let free = shm::check_room(Path::new(shm::SHM_DIR), needed)?;
    log::info!(
        "iceoryx2: the services may use up to {needed} bytes of {} ({free} free)",
        shm::SHM_DIR
    );
    IpcPublishers::create(config, stale)
}

/// Recovers every run under `root` still carrying the marker; logs what was done.
fn recover_unclean(root: &Path) -> Vec<RunRecovery> {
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

#[derive(Debug, Default)]
struct Rates {
    at: Option<Instant>,
    lidar_packets: u64,
    camera_frames: u64,
    lidar_pps: f64,
    camera_fps: f64,
}

#[derive(Debug)]
struct Watchdog {
    interval: Duration,
    last_ping: Instant,
    last_heartbeat: u64,
}

/// Which sensor a clock model is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Sensor {
    Lidar,
    Camera,
}

impl Sensor {
    const BOTH: [Sensor; 2] = [Sensor::Lidar, Sensor::Camera];

    fn name(self) -> &'static str {
        match self {
            Sensor::Lidar => "lidar",
            Sensor::Camera => "camera",
        }
    }
}

/// The sensor clock models as the supervisor follows them: where the threads store them,
/// what was last published, and what was last recorded in the run's events.
#[derive(Debug)]
struct Clocks {
    shared: [Arc<SharedClockModel>; 2],
    seen_versions: [u64; 2],
    published: [ClockModel; 2],
    /// Per sensor, when and what was last logged in the current run.
    logged: [Option<(Instant, ClockModel)>; 2],
}

impl Clocks {
    fn new(lidar: Arc<SharedClockModel>, camera: Arc<SharedClockModel>) -> Clocks {
        Clocks {
            shared: [lidar, camera],
            seen_versions: [0; 2],
            published: [ClockModel::default(); 2],
            logged: [None; 2],
        }
    }

    /// The sensor's latest model, `None` before its first pair.
    fn model(&self, sensor: Sensor) -> Option<ClockModel> {
        let shared = &self.shared[sensor as usize];
        (shared.version() > 0).then(|| shared.load())
    }
}

struct Supervisor {
    clocks: Clocks,
    options: DaemonOptions,
    receiver: LidarReceiver,
    lidar_writer: LidarWriter,
    camera: Option<CameraThread>,
    camera_stats: Arc<CameraStats>,
    /// The services, or why there are none.
    ipc: Result<IpcPublishers, String>,
    stale: StaleCleanup,
    run: Option<Arc<ActiveRun>>,
    /// The current run's run.toml, completed at stop with what the LIDAR said about itself.
    run_snapshot: Option<RunSnapshot>,
    /// The last closed run and how long it recorded, seconds.
    last_run: Option<(Arc<ActiveRun>, f64)>,
    /// Why the last run was stopped by an error.
    last_failure: Option<String>,
    runs: u64,
    started: Instant,
    /// Runs recovered since the last start, to be logged into the next run's events.
    recovered: Vec<RunRecovery>,
    rates: Rates,
    watchdog: Option<Watchdog>,
}

impl Supervisor {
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

    /// The STATUS document (see [`contract::control`]), with the `ipc` object.
    fn status_json(&self) -> Result<Value, serde_json::Error> {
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

    /// After any refit: publishes both models at once if one moved notably since it was
    /// last published, and records it in the run's events if it moved notably since it
    /// was last recorded.
    fn watch_clocks(&mut self) {
        let versions = self.clocks.shared.each_ref().map(|s| s.version());
        if versions == self.clocks.seen_versions {
            return;
        }
        self.clocks.seen_versions = versions;
        let mut publish = false;
        for sensor in Sensor::BOTH {
            let Some(model) = self.clocks.model(sensor) else {
                continue;
            };
            publish |= notably_changed(&self.clocks.published[sensor as usize], &model);
            let logged = self.clocks.logged[sensor as usize];
            if logged.is_some_and(|(_, last)| notably_changed(&last, &model)) {
                self.log_clock(sensor, model, "refit");
            }
        }
        if publish {
            self.publish_clocks();
        }
    }

    /// Both models into `<prefix>/clock/models`.
    fn publish_clocks(&mut self) {
        let lidar = self.clocks.model(Sensor::Lidar).unwrap_or_default();
        let camera = self.clocks.model(Sensor::Camera).unwrap_or_default();
        if let Ok(ipc) = self.ipc.as_mut() {
            ipc.clock().publish(&lidar, &camera);
        }
        self.clocks.published = [lidar, camera];
    }

    /// A `clock_model` event for `sensor` in the recording run, if there is one.
    fn log_clock(&mut self, sensor: Sensor, model: ClockModel, reason: &str) {
        let Some(run) = &self.run else { return };
        let _ = run.events.log(
            "clock_model",
            json!({"sensor": sensor.name(), "reason": reason, "model": model}),
        );
        self.clocks.logged[sensor as usize] = Some((Instant::now(), model));
    }

    /// Once a second: the clock models and the status published, and each model recorded if
    /// its last record is [`CLOCK_EVENT_INTERVAL`] old (or the run has none yet).
    fn publish_daemon_state(&mut self) {
        self.publish_clocks();
        if self.run.is_some() {
            for sensor in Sensor::BOTH {
                let due = self.clocks.logged[sensor as usize]
                    .is_none_or(|(at, _)| at.elapsed() >= CLOCK_EVENT_INTERVAL);
                if let (true, Some(model)) = (due, self.clocks.model(sensor)) {
                    self.log_clock(sensor, model, "periodic");
                }
            }
        }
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

    fn start(&mut self) -> Value {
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
                self.clocks.logged = [None; 2];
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

    fn stop(&mut self, reason: &str) -> Value {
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

    /// Once a second: rates, clock models and status published, disk space, failed runs,
    /// events sync, watchdog.
    fn tick(&mut self) {
        self.publish_daemon_state();
        let now = Instant::now();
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

        if let Some(run) = self.run.clone() {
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

/// (available to unprivileged users, total) bytes of the file system holding `path`.
pub fn disk_space(path: &Path) -> Option<(u64, u64)> {
    let s = nix::sys::statvfs::statvfs(path).ok()?;
    let unit = s.fragment_size() as u64;
    Some((
        (s.blocks_available() as u64).saturating_mul(unit),
        (s.blocks() as u64).saturating_mul(unit),
    ))
}
