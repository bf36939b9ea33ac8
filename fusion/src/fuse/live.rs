//! The fusion process live: subscribed to the acquisition daemon's iceoryx2 services, fusing
//! every LIDAR batch and camera frame as it arrives, writing the run's database into the
//! daemon's current run directory (learnt from the control socket), and running the
//! end-of-run pass when the daemon stops recording (or on SIGTERM/SIGINT, or when the
//! daemon's publishers are gone).

use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use acquire::control::{client, Request};
use acquire::ipc::{CameraSubscriber, IpcError, LidarSubscriber, SubscriberCounts, Wake};
use config::Config;
use hal::source::CameraFrameMeta;

use super::run::{FinishReport, FuseError, FusionRun};
use super::store::RunDatabase;
use super::survey::SurveyedMarker;

/// How often the database receives what the run added, and the daemon is asked how the run
/// goes: a crash of the fusion process loses at most this much of the database (the raw
/// recording has everything, and `truthcart fuse --run` can redo it).
const FLUSH_INTERVAL: Duration = Duration::from_secs(1);
/// How long the services may take to appear after the daemon starts.
const OPEN_TIMEOUT: Duration = Duration::from_secs(60);

/// Why live fusion stopped with an error.
#[derive(Debug, thiserror::Error)]
pub enum LiveError {
    #[error(transparent)]
    Ipc(#[from] IpcError),
    #[error(transparent)]
    Fuse(#[from] FuseError),
    #[error("database: {0}")]
    Database(#[from] crate::database::DatabaseError),
    #[error("the daemon's control socket {path}: {reason}")]
    Control { path: PathBuf, reason: String },
    #[error("{0}")]
    Io(#[from] std::io::Error),
}

/// How the live run went.
#[derive(Debug, Clone, Default)]
pub struct LiveReport {
    pub run_dir: Option<PathBuf>,
    pub datagrams: u64,
    pub frames: u64,
    pub lidar: SubscriberCounts,
    pub camera: SubscriberCounts,
    pub finish: FinishReport,
    pub database_s: f64,
    pub stopped_by: &'static str,
}

/// Fuses the daemon's run. `ready` (if given) is created once both services are subscribed.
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
    let mut report = LiveReport::default();
    let mut db: Option<RunDatabase> = None;
    let mut seen_recording = false;
    let mut next_check = Instant::now();
    let wait = Duration::from_millis(5);
    loop {
        if stop.load(Ordering::Acquire) {
            report.stopped_by = "signal";
            break;
        }
        let mut gone = false;
        match lidar.wait(wait)? {
            Wake::PublisherGone => gone = true,
            Wake::Ready | Wake::Timeout => {}
        }
        drain(&mut lidar, &mut camera, run, &mut report)?;
        if gone && camera.wait(Duration::ZERO)? == Wake::PublisherGone {
            report.stopped_by = "publisher gone";
            break;
        }
        if Instant::now() >= next_check {
            next_check = Instant::now() + FLUSH_INTERVAL;
            let recording = recording_dir(socket);
            match (&recording, &db) {
                (Ok(Some(dir)), None) => {
                    log::info!("the daemon records to {}: database there", dir.display());
                    db = Some(RunDatabase::create(dir, config, survey)?);
                    report.run_dir = Some(dir.clone());
                    seen_recording = true;
                }
                (Ok(None), _) if seen_recording => {
                    // The run was stopped: what the daemon published before the stop is
                    // in the services' buffers; take it, then end.
                    drain(&mut lidar, &mut camera, run, &mut report)?;
                    report.stopped_by = "recording stopped";
                    break;
                }
                (Err(e), _) => log::warn!("daemon status: {e}"),
                _ => {}
            }
            if let Some(db) = db.as_mut() {
                db.flush(run)?;
            }
        }
    }
    drain(&mut lidar, &mut camera, run, &mut report)?;
    report.finish = run.finish()?;
    if db.is_none() {
        if let Ok(Some(dir)) = recording_dir(socket).or_else(|_| Ok::<_, String>(None)) {
            db = Some(RunDatabase::create(&dir, config, survey)?);
            report.run_dir = Some(dir);
        }
    }
    if let Some(db) = db.as_mut() {
        db.write_final(run)?;
        report.database_s = db.time.as_secs_f64();
    } else {
        log::warn!("the daemon never recorded: no database written");
    }
    report.lidar = lidar.counts();
    report.camera = camera.counts();
    Ok(report)
}

/// Everything waiting in both services, into the run.
fn drain(
    lidar: &mut LidarSubscriber,
    camera: &mut CameraSubscriber,
    run: &mut FusionRun,
    report: &mut LiveReport,
) -> Result<(), LiveError> {
    loop {
        let mut any = false;
        // LIDAR first: a frame's place on the LIDAR timeline needs the packets around it.
        while let Some(r) = lidar.receive(|_, batch| -> Result<u64, FuseError> {
            let mut n = 0;
            for p in batch.packets() {
                if p.is_malformed() || p.is_truncated() {
                    // Recorded raw by the daemon; the decoder would refuse it anyway.
                    continue;
                }
                run.datagram(p.t_host_ns(), p.payload())?;
                n += 1;
            }
            Ok(n)
        })? {
            report.datagrams += r?;
            any = true;
        }
        if let Some(r) = camera.receive(|h, bytes| -> Result<(), FuseError> {
            let Some(mode) = h.mode() else {
                log::warn!("camera frame {}: unknown video mode {}", h.sequence, h.mode);
                return Ok(());
            };
            let meta = CameraFrameMeta {
                len: bytes.len(),
                t_host_ns: h.t_host_ns,
                cycle_time: h.cycle_time(),
                sequence: h.camera_sequence(),
                mode,
                dropped: h.dropped,
            };
            run.frame(&meta, bytes)
        })? {
            r?;
            report.frames += 1;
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
    let rec = if rec.is_null() { &reply["recording"] } else { rec };
    if rec["state"] == "recording" {
        Ok(rec["run_dir"].as_str().map(PathBuf::from))
    } else {
        Ok(None)
    }
}
