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
//! writer thread gave up on (full disk, write error), syncs the events log and, under a
//! systemd watchdog, pings `WATCHDOG=1` only if the LIDAR writer thread made progress since
//! the last ping (so a stuck writer gets the daemon restarted). SIGTERM and SIGINT are
//! blocked in every thread and taken by one thread with `sigwait`: the one signal owner (the
//! iceoryx2 node is created with signal handling disabled).
//!
//! Before the services are created, the resources of dead iceoryx2 nodes (a daemon or a
//! subscriber killed with -9) are removed, and `/dev/shm` is checked for the worst case the
//! services reserve; the status JSON's `ipc` object reports both, the subscribers connected
//! and what was published.
//!
//! This module starts and ends it all ([`run`]: signals, socket, services, threads, and
//! their teardown in order); the supervisor's jobs each have a file:
//!
//! - `supervisor`: the supervisor's state, its loop and the once-a-second tick;
//! - `run_lifecycle`: a recording run started, stopped, and closed when a writer gave up;
//! - `clocks`: the sensor clock models followed, published and recorded;
//! - `status`: the status document, for `status` requests and `<prefix>/daemon/status`.

mod clocks;
mod run_lifecycle;
mod status;
mod supervisor;

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::Config;
use nix::sys::signal::{SigSet, Signal};

use self::clocks::Clocks;
use self::supervisor::{Rates, Supervisor, Watchdog};
use crate::camera::{backend_name, CameraThread};
use crate::control::server::{ControlServer, Envelope};
use crate::lidar::{LidarReceiver, ReceiverOptions};
use crate::notify;
use crate::publish::cleanup::{self, StaleCleanup};
use crate::publish::{shm, CameraPublisher, IpcPublishers, LidarPublisher};
use crate::recorder::lidar::LidarWriter;
use contract::{IpcError, ServiceLayout};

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
    let recovered = run_lifecycle::recover_unclean(&root);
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
        watchdog: Watchdog::from_systemd(),
    };
    let stop = options.stop.clone().unwrap_or_default();
    daemon.serve(&inbox, &shutdown, &stop);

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
