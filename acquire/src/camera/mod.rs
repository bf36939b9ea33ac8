//! The camera thread: frames from the configured backend into one preallocated buffer,
//! counted, checked for sequence gaps, and appended to the run's frame store while a run
//! records.
//!
//! Backends (`camera.backend`):
//! - `simulator`: the camera simulator over the default world and trajectory, rendered at
//!   `camera.sim_width` x `camera.sim_height` (`simulated`, only when the daemon is built
//!   with its `simulator` feature), paced in real time;
//! - `replay`: the frame store at `camera.replay_path` (a run directory or its `camera/`),
//!   paced as it was recorded;
//! - `dc1394`: the Ladybug3 through libdc1394. Without a camera the open fails with the
//!   backend, the reason and what `/dev` shows; the daemon goes on with the LIDAR only and
//!   reports the camera `dead`.
//!
//! The source is opened *on* the camera thread (a libdc1394 capture is best owned by the
//! thread that dequeues from it), and the result of the open is reported back to
//! [`CameraThread::spawn`].

pub mod replay;
#[cfg(feature = "simulator")]
pub mod simulated;

use std::error::Error;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, AtomicU8, Ordering};
use std::sync::{Arc, Mutex};
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use config::{CameraBackend, CameraConfig};
use crossbeam_channel::{Receiver, Sender};
use hal::clock_model::ClockModelConfig;
use hal::ladybug::sequence::SequenceTracker;
use hal::record::frame_store::{self, FrameStoreSource, FrameStoreWriter, RecordMeta};
use hal::record::RunDir;
use hal::source::{CameraFrameMeta, CameraSource};
use serde::{Deserialize, Serialize};
use serde_json::json;

use crate::lidar::LidarStats;
use crate::publish::clock::{ClockFeed, SharedClockModel};
use crate::publish::CameraPublisher;
use crate::recorder::ActiveRun;

/// Consecutive source errors after which the camera is reported `dead` (it goes on being
/// tried, and is `ok` again with its next frame).
const DEAD_AFTER_ERRORS: u64 = 3;

/// A camera source with its error boxed, so the thread can hold any backend.
pub trait FrameSource {
    /// The longest frame, bytes.
    fn max_frame_len(&self) -> usize;
    /// Whether a frame can be asked for now; a source that must wait for something else (a
    /// replay anchored to the LIDAR stream) waits up to `timeout` and says no, so the camera
    /// thread keeps serving its commands meanwhile.
    fn wait_ready(&mut self, _timeout: Duration) -> bool {
        true
    }
    /// The next frame into `buf` (see [`CameraSource::next_frame`]).
    fn next_frame(
        &mut self,
        buf: &mut [u8],
    ) -> Result<Option<CameraFrameMeta>, Box<dyn Error + Send + Sync>>;
}

impl<S: CameraSource> FrameSource for S {
    fn max_frame_len(&self) -> usize {
        CameraSource::max_frame_len(self)
    }

    fn next_frame(
        &mut self,
        buf: &mut [u8],
    ) -> Result<Option<CameraFrameMeta>, Box<dyn Error + Send + Sync>> {
        CameraSource::next_frame(self, buf).map_err(|e| Box::new(e) as _)
    }
}

/// The camera's state as status reports it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraState {
    /// Opening the source.
    Starting,
    /// Delivering frames.
    Ok,
    /// Could not be opened, or failing: see the error.
    Dead,
    /// A finite source (replay, the simulator's trajectory) has delivered its last frame.
    Ended,
}

impl CameraState {
    fn from_u8(v: u8) -> CameraState {
        match v {
            1 => CameraState::Ok,
            2 => CameraState::Dead,
            3 => CameraState::Ended,
            _ => CameraState::Starting,
        }
    }
}

/// Live counters of the camera thread.
#[derive(Debug, Default)]
pub struct CameraStats {
    state: AtomicU8,
    /// Frames delivered by the source.
    pub frames: AtomicU64,
    /// Bytes of those frames.
    pub bytes: AtomicU64,
    /// Places where the sequence id jumped (one or more frames missing).
    pub gaps: AtomicU64,
    /// Frames missing in those gaps, plus those the source itself reported dropped.
    pub dropped_frames: AtomicU64,
    /// Times the sequence id went backwards or jumped too far (camera restarted).
    pub sequence_restarts: AtomicU64,
    /// Frames longer than the buffer (stored cut).
    pub truncated: AtomicU64,
    /// Errors from the source.
    pub errors: AtomicU64,
    /// Sequence id of the latest frame, `u64::MAX` before the first.
    pub last_sequence: AtomicU64,
    /// Host time of the latest frame, ns (0 before the first).
    pub last_frame_host_ns: AtomicU64,
    /// The cycle-time clock model the thread fits.
    pub clock: Arc<SharedClockModel>,
    last_error: Mutex<Option<String>>,
    identity: Mutex<Option<String>>,
}

impl CameraStats {
    fn new() -> CameraStats {
        CameraStats {
            last_sequence: AtomicU64::new(u64::MAX),
            ..CameraStats::default()
        }
    }

    /// The camera's state.
    pub fn state(&self) -> CameraState {
        CameraState::from_u8(self.state.load(Ordering::Relaxed))
    }

    fn set_state(&self, s: CameraState) {
        self.state.store(s as u8, Ordering::Relaxed);
    }

    /// The latest error, if any.
    pub fn last_error(&self) -> Option<String> {
        self.last_error
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    fn set_error(&self, e: String) {
        *self.last_error.lock().unwrap_or_else(|p| p.into_inner()) = Some(e);
    }

    /// What the opened source says it is (see [`open_source`]), once it is open.
    pub fn identity(&self) -> Option<String> {
        self.identity
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }
}

/// How the camera half of a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct CameraStopReport {
    /// Frames written to the frame store.
    pub frames: u64,
    /// Bytes of the data file.
    pub bytes: u64,
    /// The store had to be closed early (write error or full disk) and was recovered.
    pub failed: bool,
}

enum Command {
    Start {
        writer: FrameStoreWriter,
        dir: PathBuf,
        run: Arc<ActiveRun>,
    },
    Stop {
        done: Sender<CameraStopReport>,
    },
}

/// The config's backend name (`"dc1394"`, `"simulator"`, `"replay"`).
pub fn backend_name(backend: CameraBackend) -> &'static str {
    match backend {
        CameraBackend::Dc1394 => "dc1394",
        CameraBackend::Simulator => "simulator",
        CameraBackend::Replay => "replay",
    }
}

/// Opens the configured camera source (on the calling thread); `lidar` is the LIDAR
/// receiver's counters, which a LIDAR-anchored replay starts from. Also returns what the
/// source is, for the run's provenance (`[run.camera]`): the IEEE-1394 vendor, model and
/// GUID; the simulator's image size; the recording a replay reads.
pub fn open_source(
    camera: &CameraConfig,
    lidar: Option<Arc<LidarStats>>,
) -> Result<(Box<dyn FrameSource>, String), String> {
    match camera.backend {
        #[cfg(feature = "simulator")]
        CameraBackend::Simulator => simulated::paced_simulator(camera)
            .map(|s| {
                let identity = format!(
                    "simulated Ladybug3, six {}x{} sensors",
                    camera.sim_width, camera.sim_height
                );
                (Box::new(s) as Box<dyn FrameSource>, identity)
            })
            .map_err(|e| format!("camera.backend = \"simulator\": {e}")),
        #[cfg(not(feature = "simulator"))]
        CameraBackend::Simulator => Err("camera.backend = \"simulator\": this daemon was built \
             without the simulator (the acquire crate's `simulator` feature)"
            .to_owned()),
        CameraBackend::Replay => {
            let Some(path) = &camera.replay_path else {
                return Err("camera.backend = \"replay\" needs camera.replay_path".to_owned());
            };
            let dir = replay_store_dir(path);
            let source = FrameStoreSource::open(&dir).map_err(|e| {
                format!("camera.backend = \"replay\": cannot open the frame store: {e}")
            })?;
            let run_dir = (dir != *path).then_some(path.as_path());
            replay::ReplayCamera::open(
                source,
                run_dir,
                camera.replay_speed,
                camera.replay_anchor,
                lidar,
            )
            .map(|s| {
                let identity = format!("replay of {}", dir.display());
                (Box::new(s) as Box<dyn FrameSource>, identity)
            })
            .map_err(|e| format!("camera.backend = \"replay\": {e}"))
        }
        CameraBackend::Dc1394 => open_dc1394(camera),
    }
}

/// A replay path names a run directory (its `camera/` is used) or a frame store directory.
fn replay_store_dir(path: &Path) -> PathBuf {
    let camera = RunDir::new(path).camera_dir();
    if camera.join(frame_store::DATA_FILE).exists() {
        camera
    } else {
        path.to_owned()
    }
}

fn open_dc1394(camera: &CameraConfig) -> Result<(Box<dyn FrameSource>, String), String> {
    use hal::dc1394::{CaptureSettings, Dc1394Source, JpegQuality};
    let mode = rig::video_mode(camera.mode);
    let settings = CaptureSettings {
        guid: camera.guid.map(|g| g.0),
        mode,
        frame_rate_hz: Some(camera.frame_rate_hz as f32),
        jpeg_quality: JpegQuality::Manual(camera.jpeg_quality),
        dma_buffers: camera.dma_buffers,
        ..CaptureSettings::default()
    };
    let which = camera
        .guid
        .map_or_else(|| "the Ladybug3".to_owned(), |g| format!("camera {g}"));
    Dc1394Source::open(&settings)
        .map(|s| {
            let d = s.description();
            let identity = format!(
                "{} {} guid {:#018x} unit {}",
                d.vendor, d.model, d.guid, d.unit
            );
            (Box::new(s) as Box<dyn FrameSource>, identity)
        })
        .map_err(|e| {
            format!(
                "camera.backend = \"dc1394\": cannot open {which}: {e} ({})",
                hal::dc1394::bus_diagnosis()
            )
        })
}

/// The running camera thread.
#[derive(Debug)]
pub struct CameraThread {
    commands: Sender<Command>,
    shutdown: Arc<AtomicBool>,
    stats: Arc<CameraStats>,
    heartbeat: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
}

impl CameraThread {
    /// Starts the thread and opens the source on it; waits up to `open_timeout` for the open
    /// to succeed. On failure the thread is gone, and the stats say `dead` with the reason.
    /// Every frame is also published on `publisher`, if there is one.
    pub fn spawn(
        camera: CameraConfig,
        sync_interval: Duration,
        open_timeout: Duration,
        lidar: Option<Arc<LidarStats>>,
        publisher: Option<CameraPublisher>,
    ) -> (Option<CameraThread>, Arc<CameraStats>) {
        let stats = Arc::new(CameraStats::new());
        let (commands, rx) = crossbeam_channel::unbounded();
        let (opened_tx, opened) = crossbeam_channel::bounded::<Result<(), String>>(1);
        let shutdown = Arc::new(AtomicBool::new(false));
        let heartbeat = Arc::new(AtomicU64::new(0));
        let (stats_t, shutdown_t, heartbeat_t) =
            (stats.clone(), shutdown.clone(), heartbeat.clone());
        let spawned = std::thread::Builder::new()
            .name("camera".to_owned())
            .spawn(move || {
                let source = match open_source(&camera, lidar) {
                    Ok((s, identity)) => {
                        *stats_t.identity.lock().unwrap_or_else(|p| p.into_inner()) =
                            Some(identity);
                        s
                    }
                    Err(e) => {
                        let _ = opened_tx.send(Err(e));
                        return;
                    }
                };
                let _ = opened_tx.send(Ok(()));
                let mut thread = Thread {
                    clock_feed: ClockFeed::new(ClockModelConfig::ladybug(), stats_t.clock.clone()),
                    buffer: vec![0u8; source.max_frame_len()],
                    source,
                    commands: rx,
                    shutdown: shutdown_t,
                    stats: stats_t,
                    heartbeat: heartbeat_t,
                    sync_interval,
                    tracker: SequenceTracker::new(),
                    recording: None,
                    consecutive_errors: 0,
                    publisher,
                };
                thread.run();
            });
        let handle = match spawned {
            Ok(h) => h,
            Err(e) => {
                stats.set_state(CameraState::Dead);
                stats.set_error(format!("cannot start the camera thread: {e}"));
                return (None, stats);
            }
        };
        let open = opened
            .recv_timeout(open_timeout)
            .unwrap_or_else(|_| Err("the camera source did not open in time".to_owned()));
        match open {
            Ok(()) => {
                stats.set_state(CameraState::Ok);
                (
                    Some(CameraThread {
                        commands,
                        shutdown,
                        stats: stats.clone(),
                        heartbeat,
                        handle: Some(handle),
                    }),
                    stats,
                )
            }
            Err(e) => {
                log::error!("{e}; going on without the camera");
                stats.set_state(CameraState::Dead);
                stats.set_error(e);
                // The thread is ending (or stuck in the open): do not wait for it.
                shutdown.store(true, Ordering::Release);
                drop(handle);
                (None, stats)
            }
        }
    }

    /// Starts appending frames to `writer` (the run's frame store in `dir`).
    pub fn start(&self, writer: FrameStoreWriter, dir: PathBuf, run: Arc<ActiveRun>) -> bool {
        self.commands
            .send(Command::Start { writer, dir, run })
            .is_ok()
    }

    /// Stops appending: syncs and closes the store; waits up to `timeout` (the thread looks
    /// at its commands between frames).
    pub fn stop(&self, timeout: Duration) -> Option<CameraStopReport> {
        let (done, report) = crossbeam_channel::bounded(1);
        self.commands.send(Command::Stop { done }).ok()?;
        report.recv_timeout(timeout).ok()
    }

    /// The thread's counters.
    pub fn stats(&self) -> &Arc<CameraStats> {
        &self.stats
    }

    /// Laps of the thread's loop (one per frame or error).
    pub fn heartbeat(&self) -> u64 {
        self.heartbeat.load(Ordering::Relaxed)
    }
}

impl Drop for CameraThread {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Release);
        if let Some(handle) = self.handle.take() {
            if handle.join().is_err() {
                log::error!("camera thread panicked");
            }
        }
    }
}

struct Recording {
    writer: FrameStoreWriter,
    dir: PathBuf,
    run: Arc<ActiveRun>,
    next_sync: Instant,
}

struct Thread {
    /// The cycle-time clock model, fed with every frame that has a cycle-time stamp.
    clock_feed: ClockFeed,
    source: Box<dyn FrameSource>,
    /// The one frame buffer, allocated at open for the source's longest frame.
    buffer: Vec<u8>,
    commands: Receiver<Command>,
    shutdown: Arc<AtomicBool>,
    stats: Arc<CameraStats>,
    heartbeat: Arc<AtomicU64>,
    sync_interval: Duration,
    tracker: SequenceTracker,
    recording: Option<Recording>,
    consecutive_errors: u64,
    publisher: Option<CameraPublisher>,
}

impl Thread {
    fn run(&mut self) {
        let mut backoff = Duration::from_millis(10);
        loop {
            self.heartbeat.fetch_add(1, Ordering::Relaxed);
            while let Ok(command) = self.commands.try_recv() {
                self.command(command);
            }
            if self.shutdown.load(Ordering::Acquire) {
                self.finish();
                return;
            }
            self.sync_if_due();
            if self.stats.state() == CameraState::Ended {
                // Nothing more will come: serve commands until shut down.
                if let Ok(command) = self.commands.recv_timeout(Duration::from_millis(100)) {
                    self.command(command);
                }
                continue;
            }
            if !self.source.wait_ready(Duration::from_millis(20)) {
                continue;
            }
            match self.source.next_frame(&mut self.buffer) {
                Ok(Some(meta)) => {
                    backoff = Duration::from_millis(10);
                    self.consecutive_errors = 0;
                    self.stats.set_state(CameraState::Ok);
                    self.frame(meta);
                }
                Ok(None) => {
                    log::info!("camera: the source has delivered its last frame");
                    self.stats.set_state(CameraState::Ended);
                }
                Err(e) => {
                    self.consecutive_errors += 1;
                    self.stats.errors.fetch_add(1, Ordering::Relaxed);
                    let message = e.to_string();
                    log::warn!("camera: {message}");
                    if let Some(rec) = &self.recording {
                        let _ = rec
                            .run
                            .events
                            .log("camera_error", json!({"error": message}));
                        if self.consecutive_errors == DEAD_AFTER_ERRORS {
                            let _ = rec.run.events.log("camera_dead", json!({"error": message}));
                        }
                    }
                    self.stats.set_error(message);
                    if self.consecutive_errors >= DEAD_AFTER_ERRORS {
                        self.stats.set_state(CameraState::Dead);
                    }
                    // A failing source (camera unplugged) fails fast: do not spin on it.
                    std::thread::sleep(backoff);
                    backoff = (backoff * 2).min(Duration::from_secs(1));
                }
            }
        }
    }

    fn frame(&mut self, meta: CameraFrameMeta) {
        let stored = meta.len.min(self.buffer.len());
        let stats = &self.stats;
        stats.frames.fetch_add(1, Ordering::Relaxed);
        stats.bytes.fetch_add(stored as u64, Ordering::Relaxed);
        stats
            .truncated
            .fetch_add(u64::from(meta.len > stored), Ordering::Relaxed);
        stats
            .last_frame_host_ns
            .store(meta.t_host_ns, Ordering::Relaxed);
        if let Some(cycle) = meta.cycle_time.filter(|c| c.is_valid()) {
            self.clock_feed.observe(cycle.to_secs_f64(), meta.t_host_ns);
        }
        let gap = meta.sequence.map_or(0, |s| {
            let previous = self.tracker.last();
            let gap = self.tracker.observe(s);
            stats.last_sequence.store(u64::from(s), Ordering::Relaxed);
            if gap > 0 {
                stats.gaps.fetch_add(1, Ordering::Relaxed);
                if let Some(rec) = &self.recording {
                    let _ = rec.run.events.log(
                        "camera_gap",
                        json!({"previous_sequence": previous, "sequence": s, "missing": gap}),
                    );
                }
            }
            gap
        });
        stats
            .sequence_restarts
            .store(self.tracker.restarts(), Ordering::Relaxed);
        let dropped = meta.dropped.max(gap);
        stats
            .dropped_frames
            .fetch_add(u64::from(dropped), Ordering::Relaxed);
        // Published before recording (subscribers wait on it, the disk does not), from
        // `buffer` as the source filled it: the one copy into shared memory happens here.
        // Sources write into a caller's buffer sized before the frame's length is known, and
        // a loan's length is fixed when it is loaned, so the source cannot write into the loan.
        if let Some(publisher) = self.publisher.as_mut() {
            publisher.publish(&CameraFrameMeta { dropped, ..meta }, &self.buffer[..stored]);
        }
        if let Some(rec) = self.recording.as_mut() {
            let record = RecordMeta {
                dropped,
                // The run's one timeline, like the pcap (see `ActiveRun::timeline_offset_ns`).
                t_host_ns: rec.run.recorded_ns(meta.t_host_ns),
                ..RecordMeta::from_camera(&meta)
            };
            match rec.writer.append(&record, &self.buffer[..stored]) {
                Ok(_) => {
                    rec.run
                        .camera_frames
                        .store(rec.writer.frames(), Ordering::Relaxed);
                    rec.run
                        .camera_bytes
                        .store(rec.writer.bytes_written(), Ordering::Relaxed);
                }
                Err(e) => {
                    if let Some(rec) = self.recording.take() {
                        fail(rec, e);
                    }
                }
            }
        }
    }

    fn command(&mut self, command: Command) {
        match command {
            Command::Start { writer, dir, run } => {
                if let Some(old) = self.recording.take() {
                    log::error!("camera: start while recording; closing the old run");
                    close(old);
                }
                self.recording = Some(Recording {
                    writer,
                    dir,
                    run,
                    next_sync: Instant::now() + self.sync_interval,
                });
            }
            Command::Stop { done } => {
                let report = self.finish();
                let _ = done.send(report);
            }
        }
    }

    fn sync_if_due(&mut self) {
        let Some(rec) = self.recording.as_mut() else {
            return;
        };
        if Instant::now() < rec.next_sync {
            return;
        }
        rec.next_sync = Instant::now() + self.sync_interval;
        if let Err(e) = rec.writer.sync() {
            if let Some(rec) = self.recording.take() {
                fail(rec, e);
            }
        }
    }

    fn finish(&mut self) -> CameraStopReport {
        self.recording.take().map(close).unwrap_or_default()
    }
}

fn close(mut rec: Recording) -> CameraStopReport {
    match rec.writer.sync() {
        Ok(()) => {
            let report = CameraStopReport {
                frames: rec.writer.frames(),
                bytes: rec.writer.bytes_written(),
                failed: false,
            };
            rec.run
                .camera_frames
                .store(report.frames, Ordering::Relaxed);
            rec.run.camera_bytes.store(report.bytes, Ordering::Relaxed);
            report
        }
        Err(e) => fail(rec, e),
    }
}

/// A write failed: log it, close the store, recover it (cut the torn record, rebuild the
/// index) and mark the run failed.
fn fail(rec: Recording, error: frame_store::FrameStoreError) -> CameraStopReport {
    rec.run
        .stream_failed("camera", error.is_storage_full(), &error);
    let Recording {
        writer, dir, run, ..
    } = rec;
    drop(writer);
    let (frames, bytes) = match frame_store::recover(&dir) {
        Ok(r) => (r.frames, r.bytes_kept),
        Err(e) => {
            log::error!("cannot recover the frame store {}: {e}", dir.display());
            (0, 0)
        }
    };
    run.camera_frames.store(frames, Ordering::Relaxed);
    run.camera_bytes.store(bytes, Ordering::Relaxed);
    CameraStopReport {
        frames,
        bytes,
        failed: true,
    }
}
