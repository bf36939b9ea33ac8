//! The fusion process live: subscribed to the acquisition daemon's iceoryx2 services, fusing
//! every LIDAR batch and camera frame as it arrives, writing the run's database into the
//! daemon's current run directory (learnt from the control socket), and running the
//! end-of-run pass when the daemon stops recording (or on SIGTERM/SIGINT, or when the
//! daemon's publishers are gone).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::Config;
use contract::control::{client, Request};
use contract::{CameraSubscriber, IpcError, LidarSubscriber, SubscriberCounts, Wake};
use hal::source::CameraFrameMeta;

use super::run::{FinishReport, FuseError, FusionRun};
use super::store::{RunDatabase, FLUSH_INTERVAL};
use super::survey::SurveyedMarker;

/// How long the services may take to appear after the daemon starts.
const OPEN_TIMEOUT: Duration = Duration::from_secs(60);

/// Why live fusion stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    /// Opening, or reading from, the daemon's iceoryx2 services failed.
    #[error(transparent)]
    Ipc(#[from] IpcError),
    /// The run itself failed (graph, camera front end, LIDAR model).
    #[error(transparent)]
    Fuse(#[from] FuseError),
    /// Creating or writing the run's database failed.
    #[error("database: {0}")]
    Database(#[from] crate::database::DatabaseError),
    /// Writing the `ready` file or starting the worker thread failed, or the worker panicked.
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// How the live run went.
#[derive(Debug, Clone, Default)]
pub struct LiveReport {
    /// The run directory the daemon recorded to (the database is in it); `None` if the
    /// daemon never recorded while fusion listened.
    pub run_dir: Option<PathBuf>,
    /// LIDAR datagrams handed to the fusion (malformed and truncated ones left out).
    pub datagrams: u64,
    /// Camera frames handed to the fusion (frames with an unknown video mode left out).
    pub frames: u64,
    /// What the LIDAR subscriber received and lost.
    pub lidar: SubscriberCounts,
    /// What the camera subscriber received and lost.
    pub camera: SubscriberCounts,
    /// The end-of-run pass's figures.
    pub finish: FinishReport,
    /// Time spent writing the database, seconds (0 if none was written).
    pub database_s: f64,
    /// What ended the run: `"signal"`, `"publisher gone"` or `"recording stopped"`.
    pub stopped_by: &'static str,
}

/// What the subscriber side hands the fusion worker.
enum Msg {
    /// A batch of datagrams: (host stamp, payload range in `bytes`).
    Datagrams {
        stamps: Vec<(u64, std::ops::Range<usize>)>,
        bytes: Vec<u8>,
    },
    Frame(CameraFrameMeta, Vec<u8>),
    /// The daemon records to this run directory: create the database there.
    RunDir(PathBuf),
    /// Write what is new to the database.
    Flush,
}

/// Fuses the daemon's run. `ready` (if given) is created once both services are subscribed.
///
/// Two threads: this one only takes samples out of shared memory (copying them into the
/// worker's queue), so the services' bounded buffers never overflow while fusion works on
/// a slow scan or a frame with many markers; the worker fuses in arrival order and writes
/// the database. Acquisition never waits on either.
pub fn run_live(
    config: &Config,
    socket: &Path,
    survey: &[SurveyedMarker],
    run: &mut FusionRun,
    stop: &Arc<AtomicBool>,
    ready: Option<&Path>,
) -> Result<LiveReport, LiveError> {
    let (mut lidar, mut camera) = open_services(config, stop)?;
    if let Some(path) = ready {
        std::fs::write(path, b"subscribed\n")?;
    }
    log::info!(
        "fusion subscribed to {} and {}",
        lidar.service(),
        camera.service()
    );
    let (tx, rx) = crossbeam_channel::unbounded::<Msg>();
    std::thread::scope(|scope| {
        let worker = std::thread::Builder::new()
            .name("fusion".to_owned())
            .spawn_scoped(scope, move || worker(rx, config, survey, run))?;
        let mut report = LiveReport::default();
        let taken = subscribe_loop(socket, stop, &mut lidar, &mut camera, &tx, &mut report);
        drop(tx);
        let worked = worker.join().unwrap_or_else(|_| {
            Err(LiveError::Io(std::io::Error::other(
                "the fusion worker panicked",
            )))
        });
        taken?;
        let (finish, database_s, run_dir) = worked?;
        report.finish = finish;
        report.database_s = database_s;
        report.run_dir = run_dir.or(report.run_dir);
        report.lidar = lidar.counts();
        report.camera = camera.counts();
        Ok(report)
    })
}

/// The daemon's recording state, polled by its own thread so that a slow control-socket
/// reply never holds up the emptying of shared memory.
#[derive(Debug, Default)]
struct RecordingWatch {
    /// `Some(dir)` while the daemon records to `dir`.
    current: std::sync::Mutex<Option<Option<PathBuf>>>,
    done: AtomicBool,
}

impl RecordingWatch {
    fn poll(&self, socket: &Path) {
        // The daemon is asked how the run goes as often as the database is flushed.
        while !self.done.load(Ordering::Acquire) {
            match recording_dir(socket) {
                Ok(state) => {
                    if let Ok(mut c) = self.current.lock() {
                        *c = Some(state);
                    }
                }
                Err(e) => log::warn!("daemon status: {e}"),
            }
            // Short sleeps, so the thread ends promptly.
            for _ in 0..10 {
                if self.done.load(Ordering::Acquire) {
                    return;
                }
                std::thread::sleep(FLUSH_INTERVAL / 10);
            }
        }
    }

    fn get(&self) -> Option<Option<PathBuf>> {
        self.current.lock().ok().and_then(|c| c.clone())
    }
}

/// Takes samples out of shared memory until the run stops.
fn subscribe_loop(
    socket: &Path,
    stop: &Arc<AtomicBool>,
    lidar: &mut LidarSubscriber,
    camera: &mut CameraSubscriber,
    tx: &crossbeam_channel::Sender<Msg>,
    report: &mut LiveReport,
) -> Result<(), LiveError> {
    let watch = RecordingWatch::default();
    std::thread::scope(|scope| {
        let watcher = std::thread::Builder::new()
            .name("daemon-status".to_owned())
            .spawn_scoped(scope, || watch.poll(socket));
        let result = take_samples(stop, lidar, camera, tx, report, &watch);
        watch.done.store(true, Ordering::Release);
        if let Ok(w) = watcher {
            let _ = w.join();
        }
        result
    })
}

fn take_samples(
    stop: &Arc<AtomicBool>,
    lidar: &mut LidarSubscriber,
    camera: &mut CameraSubscriber,
    tx: &crossbeam_channel::Sender<Msg>,
    report: &mut LiveReport,
    watch: &RecordingWatch,
) -> Result<(), LiveError> {
    let mut seen_recording = false;
    let mut next_check = Instant::now();
    let wait = Duration::from_millis(2);
    loop {
        if stop.load(Ordering::Acquire) {
            report.stopped_by = "signal";
            break;
        }
        let gone = lidar.wait(wait)? == Wake::PublisherGone;
        drain(lidar, camera, tx, report)?;
        if gone && camera.wait(Duration::ZERO)? == Wake::PublisherGone {
            report.stopped_by = "publisher gone";
            break;
        }
        if Instant::now() >= next_check {
            next_check = Instant::now() + FLUSH_INTERVAL;
            match watch.get() {
                Some(Some(dir)) if !seen_recording => {
                    seen_recording = true;
                    report.run_dir = Some(dir.clone());
                    let _ = tx.send(Msg::RunDir(dir));
                }
                Some(None) if seen_recording => {
                    // The run was stopped: what the daemon published before the stop is in
                    // the services' buffers; take it, then end.
                    drain(lidar, camera, tx, report)?;
                    report.stopped_by = "recording stopped";
                    break;
                }
                _ => {}
            }
            let _ = tx.send(Msg::Flush);
        }
    }
    drain(lidar, camera, tx, report)?;
    Ok(())
}

/// The fusion worker: every message into the run, the database every second, the end-of-run
/// pass when the queue closes.
fn worker(
    rx: crossbeam_channel::Receiver<Msg>,
    config: &Config,
    survey: &[SurveyedMarker],
    run: &mut FusionRun,
) -> Result<(FinishReport, f64, Option<PathBuf>), LiveError> {
    let mut db: Option<RunDatabase> = None;
    let mut run_dir = None;
    for msg in rx {
        match msg {
            Msg::Datagrams { stamps, bytes } => {
                for (t, range) in stamps {
                    if let Some(payload) = bytes.get(range) {
                        run.datagram(t, payload)?;
                    }
                }
            }
            Msg::Frame(meta, bytes) => run.frame(&meta, &bytes)?,
            Msg::RunDir(dir) => {
                if db.is_none() {
                    log::info!("the daemon records to {}: database there", dir.display());
                    db = Some(RunDatabase::create(&dir, config, survey)?);
                    run_dir = Some(dir);
                }
            }
            Msg::Flush => {
                if let Some(db) = db.as_mut() {
                    db.flush(run)?;
                }
            }
        }
    }
    let finish = run.finish()?;
    let mut database_s = 0.0;
    match db.as_mut() {
        Some(db) => {
            db.write_final(run)?;
            database_s = db.time.as_secs_f64();
        }
        None => log::warn!("the daemon never recorded: no database written"),
    }
    Ok((finish, database_s, run_dir))
}

/// Everything waiting in both services, onto the worker's queue.
fn drain(
    lidar: &mut LidarSubscriber,
    camera: &mut CameraSubscriber,
    tx: &crossbeam_channel::Sender<Msg>,
    report: &mut LiveReport,
) -> Result<(), LiveError> {
    loop {
        let mut any = false;
        while let Some(msg) = lidar.receive(|_, batch| {
            let mut stamps = Vec::with_capacity(batch.packet_count());
            let mut bytes = Vec::new();
            for p in batch.packets() {
                // Malformed and cut datagrams are recorded raw by the daemon; the decoder
                // would refuse them anyway.
                if p.is_malformed() || p.is_truncated() {
                    continue;
                }
                let start = bytes.len();
                bytes.extend_from_slice(p.payload());
                stamps.push((p.t_host_ns(), start..bytes.len()));
            }
            Msg::Datagrams { stamps, bytes }
        })? {
            if let Msg::Datagrams { stamps, .. } = &msg {
                report.datagrams += stamps.len() as u64;
            }
            let _ = tx.send(msg);
            any = true;
        }
        while let Some(msg) = camera.receive(|h, bytes| {
            h.mode().map(|mode| {
                Msg::Frame(
                    CameraFrameMeta {
                        len: bytes.len(),
                        t_host_ns: h.t_host_ns,
                        cycle_time: h.cycle_time(),
                        sequence: h.camera_sequence(),
                        mode,
                        dropped: h.dropped,
                    },
                    bytes.to_vec(),
                )
            })
        })? {
            match msg {
                Some(m) => {
                    report.frames += 1;
                    let _ = tx.send(m);
                }
                None => log::warn!("a camera frame with an unknown video mode: skipped"),
            }
            any = true;
        }
        if !any {
            return Ok(());
        }
    }
}

fn open_services(
    config: &Config,
    stop: &Arc<AtomicBool>,
) -> Result<(LidarSubscriber, CameraSubscriber), LiveError> {
    let deadline = Instant::now() + OPEN_TIMEOUT;
    loop {
        let opened = LidarSubscriber::open(&config.ipc)
            .and_then(|l| CameraSubscriber::open(&config.ipc).map(|c| (l, c)));
        match opened {
            Ok(pair) => return Ok(pair),
            Err(IpcError::NotFound(what))
                if Instant::now() < deadline && !stop.load(Ordering::Acquire) =>
            {
                log::debug!("waiting for the daemon's services ({what})");
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// The daemon's current run directory (`None` when it is not recording).
fn recording_dir(socket: &Path) -> Result<Option<PathBuf>, String> {
    let reply = client::request(socket, Request::Status, Duration::from_secs(5))
        .map_err(|e| e.to_string())?;
    let rec = &reply["status"]["recording"];
    let rec = if rec.is_null() {
        &reply["recording"]
    } else {
        rec
    };
    if rec["state"] == "recording" {
        Ok(rec["run_dir"].as_str().map(PathBuf::from))
    } else {
        Ok(None)
    }
}
