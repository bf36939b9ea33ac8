//! `truthcart replay RUN_DIR`: a recorded run streamed back into the live system, so that
//! acquisition and fusion cannot tell the replay from the cart.
//!
//! The replay runs the real acquisition daemon ([`crate::daemon::run`]: the same control
//! socket, iceoryx2 services and status) on a configuration changed in three places
//! ([`replay_config`]): the camera is the replay source over the run's frame store, anchored
//! to the first LIDAR datagram and sped up like the LIDAR stream; the LIDAR socket accepts
//! the loopback sender; nothing else changes. A driver thread waits until the daemon answers
//! `status` (services created, socket bound), starts a recording run if asked, then sends
//! the run's `lidar.pcap` over UDP with the original pacing ([`hal::source::stream_lidar`], the
//! sender of `truthcart sim stream`), waits until the daemon has taken every packet and the
//! camera replay has played its last frame, stops the recording, and ends the daemon (unless
//! holding).
//!
//! The run directory is only read: a run left unclean by a crash is refused with the
//! command that repairs it (`truthcart recover RUN_DIR`), rather than repaired behind the
//! user's back, because recovery cuts torn tails out of the files being replayed.

use std::net::{IpAddr, Ipv4Addr, Ipv6Addr, SocketAddr};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::camera::ReplayAnchor;
use config::{CameraBackend, Config};
use hal::pcap::{PcapFile, PcapLidarSource, PcapReadError};
use hal::record::frame_store::{FrameStore, FrameStoreError};
use hal::record::run_dir::RECORDING_MARKER;
use hal::record::RunDir;
use hal::source::{
    stream_lidar, LidarPacketMeta, LidarSource, StreamConfig, StreamError, StreamStats,
};
use hal::velodyne::{DATA_PORT, POSITION_PORT};
use nix::sys::signal::{SigSet, Signal};
use serde::Serialize;

use crate::daemon::{self, DaemonError, DaemonOptions};
use crate::recorder;
use contract::control::{client, Request, Status};

/// Replay speeds accepted (the range of `camera.replay_speed`).
pub const SPEED_RANGE: std::ops::RangeInclusive<f64> = 0.01..=1000.0;
/// How long the daemon may take to answer its first `status`.
const DAEMON_UP_TIMEOUT: Duration = Duration::from_secs(60);
/// How long `wait_subscribers` subscribers may take to connect.
const SUBSCRIBERS_TIMEOUT: Duration = Duration::from_secs(120);
/// A control request's deadline (a `stop` syncs and closes both files).
const REQUEST_TIMEOUT: Duration = Duration::from_secs(60);
/// After the last packet is sent: how long the daemon's counters may stand still before the
/// packets still missing are taken as lost.
const DRAIN_QUIET: Duration = Duration::from_secs(2);
/// Slack on top of the camera's recorded tail (its frames after the last LIDAR packet).
const CAMERA_END_SLACK: Duration = Duration::from_secs(15);
/// How often the daemon's status is sampled while the LIDAR stream runs.
const MONITOR_INTERVAL: Duration = Duration::from_millis(250);
/// How often the driver polls the daemon's status.
const POLL: Duration = Duration::from_millis(50);

/// Why a replay could not run.
#[derive(Debug, thiserror::Error)]
pub enum ReplayError {
    /// The run directory does not exist.
    #[error("{0}: no such run directory")]
    NoRunDir(PathBuf),
    /// The path is not a directory.
    #[error("{0}: not a run directory (not a directory)")]
    NotADirectory(PathBuf),
    /// The run still carries the recorder's marker.
    #[error(
        "{}: the run was left unclean by a crash (it still has {RECORDING_MARKER}); run \
         `truthcart recover {}` first (it cuts torn tails and rebuilds the index)",
        dir.display(), dir.display()
    )]
    Unclean {
        /// The run.
        dir: PathBuf,
    },
    /// The run is being recorded right now.
    #[error("{}: the run is still being recorded (by process {pid})", dir.display())]
    InUse {
        /// The run.
        dir: PathBuf,
        /// The recording process.
        pid: u32,
    },
    /// No `lidar.pcap`.
    #[error("{}: no lidar.pcap: not a run directory?", .0.display())]
    NoPcap(PathBuf),
    /// `lidar.pcap` cannot be read.
    #[error("{}: unreadable LIDAR capture: {source}", path.display())]
    BadPcap {
        /// The capture.
        path: PathBuf,
        /// The reader's reason.
        #[source]
        source: PcapReadError,
    },
    /// `lidar.pcap` holds no LIDAR data datagram.
    #[error("{}: holds no LIDAR data datagrams", .0.display())]
    NoLidarData(PathBuf),
    /// The camera frame store cannot be read.
    #[error("{}: unreadable camera frame store: {source}", dir.display())]
    BadFrameStore {
        /// The store's directory.
        dir: PathBuf,
        /// The reader's reason.
        #[source]
        source: FrameStoreError,
    },
    /// The speed factor is out of range.
    #[error("speed {0}: must be a factor from 0.01 to 1000 (1 = as recorded)")]
    BadSpeed(f64),
    /// Signals could not be set up.
    #[error("blocking SIGTERM/SIGINT: {0}")]
    Signals(#[source] nix::Error),
    /// The driver thread could not start.
    #[error("starting the replay thread: {0}")]
    Thread(#[source] std::io::Error),
    /// The daemon failed.
    #[error("the acquisition daemon: {0}")]
    Daemon(#[from] DaemonError),
    /// The daemon did not come up, or stopped answering.
    #[error("the acquisition daemon: {0}")]
    Control(String),
    /// The LIDAR stream failed.
    #[error("streaming lidar.pcap: {0}")]
    Stream(#[from] StreamError),
}

/// What a run directory holds for a replay, read without changing anything.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedRun {
    /// The run directory (absolute).
    pub dir: PathBuf,
    /// Its `lidar.pcap`.
    pub pcap: PathBuf,
    /// The UDP port of its LIDAR data datagrams ([`lidar_data_port`]).
    pub data_port: u16,
    /// Data datagrams in the capture.
    pub lidar_packets: u64,
    /// Capture time of the first and the last of them, ns since the Unix epoch.
    pub lidar_span_ns: (u64, u64),
    /// The camera frame store, if the run has one.
    pub camera: Option<RecordedCamera>,
}

/// A run's camera frame store, as far as a replay needs it.
#[derive(Debug, Clone, PartialEq)]
pub struct RecordedCamera {
    /// The store's directory (`RUN_DIR/camera`).
    pub dir: PathBuf,
    /// Frames in it.
    pub frames: u64,
    /// Host time of the first and the last frame, ns (the run's timeline, like the pcap).
    pub span_ns: (u64, u64),
}

impl RecordedRun {
    /// Checks `dir` is a whole run with a readable capture and (if present) frame store.
    /// A run without `camera/` (a LIDAR-only run) replays the LIDAR alone.
    pub fn inspect(dir: &Path) -> Result<RecordedRun, ReplayError> {
        let dir = std::path::absolute(dir).unwrap_or_else(|_| dir.to_owned());
        if !dir.exists() {
            return Err(ReplayError::NoRunDir(dir));
        }
        if !dir.is_dir() {
            return Err(ReplayError::NotADirectory(dir));
        }
        let layout = RunDir::new(&dir);
        if layout.recording_marker().exists() {
            return Err(match recorder::live_owner(&dir) {
                Some(pid) => ReplayError::InUse { dir, pid },
                None => ReplayError::Unclean { dir },
            });
        }
        let pcap = layout.lidar_pcap();
        if !pcap.is_file() {
            return Err(ReplayError::NoPcap(pcap));
        }
        let bad_pcap = |source| ReplayError::BadPcap {
            path: pcap.clone(),
            source,
        };
        let file = PcapFile::open(&pcap).map_err(bad_pcap)?;
        let data_port = lidar_data_port(&file)
            .map_err(bad_pcap)?
            .ok_or_else(|| ReplayError::NoLidarData(pcap.clone()))?;
        let mut lidar_packets = 0;
        let mut lidar_span_ns = (0, 0);
        for d in file.datagrams(Some(data_port)).map_err(bad_pcap)? {
            if lidar_packets == 0 {
                lidar_span_ns.0 = d.t_ns;
            }
            lidar_span_ns.1 = d.t_ns;
            lidar_packets += 1;
        }
        let camera_dir = layout.camera_dir();
        let camera = if camera_dir.exists() {
            let store =
                FrameStore::open(&camera_dir).map_err(|source| ReplayError::BadFrameStore {
                    dir: camera_dir.clone(),
                    source,
                })?;
            let n = store.len();
            let at = |i: usize| store.meta(i).map_or(0, |m| m.t_host_ns);
            Some(RecordedCamera {
                dir: camera_dir,
                frames: n as u64,
                span_ns: (at(0), at(n.saturating_sub(1))),
            })
        } else {
            None
        };
        Ok(RecordedRun {
            dir,
            pcap,
            data_port,
            lidar_packets,
            lidar_span_ns,
            camera,
        })
    }

    /// Recording time from the first LIDAR packet or camera frame to the last, seconds.
    pub fn recorded_s(&self) -> f64 {
        let (mut first, mut last) = self.lidar_span_ns;
        if let Some(c) = self.camera.as_ref().filter(|c| c.frames > 0) {
            first = first.min(c.span_ns.0);
            last = last.max(c.span_ns.1);
        }
        last.saturating_sub(first) as f64 * 1e-9
    }

    /// How long the camera plays on after the last LIDAR packet, recording time.
    fn camera_tail(&self) -> Duration {
        let last_frame = self.camera.as_ref().map_or(0, |c| c.span_ns.1);
        Duration::from_nanos(last_frame.saturating_sub(self.lidar_span_ns.1))
    }
}

/// The destination port of a capture's LIDAR data datagrams: 2368 when any are sent there
/// (a Velodyne, a simulated run); else the port of its first datagram that is not a position
/// packet (a run the daemon recorded on another port holds that port's datagrams only).
/// `None`: no data datagram at all. The camera replay's LIDAR anchor uses the same rule, so
/// it starts from the datagram the replay sends first.
pub fn lidar_data_port(file: &PcapFile) -> Result<Option<u16>, PcapReadError> {
    if file.datagrams(Some(DATA_PORT))?.next().is_some() {
        return Ok(Some(DATA_PORT));
    }
    Ok(file
        .datagrams(None)?
        .map(|d| d.dst.port())
        .find(|&port| port != POSITION_PORT))
}

/// The configuration the replay's daemon runs: `config` with the camera replaying `run`'s
/// frame store at `speed`, anchored to the first LIDAR datagram, and the LIDAR socket taking
/// the replay's sender. Returns it with the address the sender sends to.
pub fn replay_config(config: &Config, run: &RecordedRun, speed: f64) -> (Config, IpAddr) {
    let mut c = config.clone();
    c.camera.backend = CameraBackend::Replay;
    // A LIDAR-only run has no frame store: the replay source then fails to open and the
    // daemon goes on with the LIDAR alone, as on a cart whose camera is missing.
    c.camera.replay_path = Some(run.dir.clone());
    c.camera.replay_speed = speed;
    c.camera.replay_anchor = ReplayAnchor::Lidar;
    let destination = match c.lidar.bind_address {
        IpAddr::V4(a) if a.is_unspecified() => IpAddr::V4(Ipv4Addr::LOCALHOST),
        IpAddr::V6(a) if a.is_unspecified() => IpAddr::V6(Ipv6Addr::LOCALHOST),
        a => a,
    };
    // The sender's datagrams leave from the address they are sent to (a local address, over
    // loopback): the daemon's foreign-source filter, set to the cart's sensor address, would
    // drop every replayed packet, and a socket bound to the sensor's network device would not
    // see loopback traffic at all.
    c.lidar.sensor_address = Some(destination);
    c.lidar.bind_device = None;
    (c, destination)
}

/// How to replay.
#[derive(Debug, Clone)]
pub struct ReplayOptions {
    /// The run to replay.
    pub run_dir: PathBuf,
    /// The live system's configuration (overridden by [`replay_config`]).
    pub config: Config,
    /// Where it was loaded from.
    pub config_path: PathBuf,
    /// The daemon's control socket.
    pub socket_path: PathBuf,
    /// Playback speed factor (1 = as recorded).
    pub speed: f64,
    /// Record the replay as a new run (`start` before the first packet, `stop` after).
    pub record: bool,
    /// Keep the daemon up after the replay until SIGTERM/SIGINT.
    pub hold: bool,
    /// Send nothing until this many subscribers are connected to both services (fusion, a
    /// listener), so they see the run from its first packet.
    pub wait_subscribers: u32,
}

/// The LIDAR half of a replay.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct LidarReplay {
    /// UDP port the run's data datagrams were recorded on.
    pub recorded_port: u16,
    /// Where they were sent.
    pub destination: String,
    /// Data datagrams in the run.
    pub packets_recorded: u64,
    /// Datagrams sent.
    pub packets_sent: u64,
    /// Their payload bytes.
    pub bytes_sent: u64,
    /// Sends refused by the destination (nothing listening).
    pub refused: u64,
    /// Datagrams the daemon took in during the replay.
    pub packets_received: u64,
    /// Kernel drops the daemon counted during the replay (SO_RXQ_OVFL).
    pub kernel_drops: u64,
    /// Ring drops the daemon counted during the replay.
    pub ring_drops: u64,
    /// Datagrams the daemon dropped as not from the sensor address.
    pub foreign_source_drops: u64,
    /// Recording time from the first packet to the last, seconds.
    pub recorded_s: f64,
    /// Wall time from the first send to the last, seconds.
    pub wall_s: f64,
    /// The latest any packet left after its due time, seconds.
    pub max_lateness_s: f64,
}

/// The camera half of a replay.
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct CameraReplay {
    /// Whether the run has a frame store.
    pub present: bool,
    /// Frames in the run.
    pub frames_recorded: u64,
    /// Frames the replay source delivered to the daemon.
    pub frames_replayed: u64,
    /// Frames the daemon counted missing (sequence gaps).
    pub dropped_frames: u64,
    /// Source errors the daemon counted.
    pub errors: u64,
    /// The camera's state at the end (`ended` when the replay played its last frame).
    pub state: String,
}

/// The new run a `--record` replay wrote (the daemon's `stop` reply).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplayRecording {
    /// The run directory.
    pub run_dir: String,
    /// Packets in its lidar.pcap.
    pub lidar_packets: u64,
    /// Frames in its frame store.
    pub camera_frames: u64,
    /// Bytes written.
    pub bytes: u64,
    /// The run was stopped by an error.
    pub failed: bool,
}

/// What a replay did: the `--json` object of `truthcart replay` (stable: fields are only
/// ever added).
#[derive(Debug, Clone, Default, PartialEq, Serialize)]
pub struct ReplaySummary {
    /// The replayed run.
    pub run_dir: String,
    /// The speed factor.
    pub speed: f64,
    /// Recording time covered by the run (LIDAR and camera), seconds.
    pub recorded_s: f64,
    /// What that takes at the speed factor, seconds.
    pub expected_wall_s: f64,
    /// Wall time from the first packet sent to the end of both streams, seconds.
    pub wall_s: f64,
    /// The LIDAR stream.
    pub lidar: LidarReplay,
    /// The camera replay.
    pub camera: CameraReplay,
    /// The new run, with `--record`.
    pub recording: Option<ReplayRecording>,
    /// Ended early by SIGTERM/SIGINT.
    pub interrupted: bool,
    /// Every datagram sent reached the daemon and, with a camera, every frame was replayed.
    pub complete: bool,
}

/// Replays `options.run_dir` through the daemon; `on_end` gets the summary as soon as both
/// streams have ended (before the daemon ends, when holding). Returns the summary once the
/// daemon has shut down.
pub fn run(
    options: ReplayOptions,
    on_end: impl FnOnce(&ReplaySummary) + Send + 'static,
) -> Result<ReplaySummary, ReplayError> {
    if !(options.speed.is_finite() && SPEED_RANGE.contains(&options.speed)) {
        return Err(ReplayError::BadSpeed(options.speed));
    }
    let run = RecordedRun::inspect(&options.run_dir)?;
    let (config, destination_ip) = replay_config(&options.config, &run, options.speed);
    // Before any thread exists, so the driver thread too leaves these signals to the daemon's
    // signal thread (the daemon blocks them again on this thread: harmless).
    let mut signals = SigSet::empty();
    signals.add(Signal::SIGTERM);
    signals.add(Signal::SIGINT);
    signals.thread_block().map_err(ReplayError::Signals)?;
    let stop_daemon = Arc::new(AtomicBool::new(false));
    let daemon_gone = Arc::new(AtomicBool::new(false));
    let driver = Driver {
        socket: options.socket_path.clone(),
        run,
        destination_ip,
        speed: options.speed,
        record: options.record,
        wait_subscribers: options.wait_subscribers,
        daemon_gone: daemon_gone.clone(),
    };
    let hold = options.hold;
    let stop = stop_daemon.clone();
    let handle = std::thread::Builder::new()
        .name("replay".to_owned())
        .spawn(move || {
            let result = driver.drive();
            if let Ok(summary) = &result {
                on_end(summary);
                if hold && !summary.interrupted {
                    log::info!("replay ended: holding the daemon up until SIGTERM");
                }
            }
            if !hold || result.is_err() {
                stop.store(true, Ordering::Release);
            }
            result
        })
        .map_err(ReplayError::Thread)?;
    let daemon = daemon::run(DaemonOptions {
        config,
        config_path: options.config_path,
        socket_path: options.socket_path,
        stop: Some(stop_daemon),
    });
    daemon_gone.store(true, Ordering::Release);
    let driven = handle
        .join()
        .unwrap_or_else(|_| Err(ReplayError::Control("the replay thread panicked".into())));
    daemon?;
    driven
}

/// The replay thread: drives the daemon through its control socket and sends the packets.
struct Driver {
    socket: PathBuf,
    run: RecordedRun,
    destination_ip: IpAddr,
    speed: f64,
    record: bool,
    wait_subscribers: u32,
    /// Set when the daemon has returned (SIGTERM, or it failed).
    daemon_gone: Arc<AtomicBool>,
}

impl Driver {
    fn status(&self) -> Option<Status> {
        let mut reply = client::request(&self.socket, Request::Status, REQUEST_TIMEOUT).ok()?;
        serde_json::from_value(reply["status"].take()).ok()
    }

    fn gone(&self) -> bool {
        self.daemon_gone.load(Ordering::Acquire)
    }

    /// The daemon's status once it answers: every service is up and the socket bound.
    fn wait_up(&self) -> Result<Status, ReplayError> {
        let deadline = Instant::now() + DAEMON_UP_TIMEOUT;
        loop {
            if self.gone() {
                return Err(ReplayError::Control("ended before it came up".into()));
            }
            if let Some(status) = self.status() {
                return Ok(status);
            }
            if Instant::now() > deadline {
                return Err(ReplayError::Control(format!(
                    "no status from {} within {DAEMON_UP_TIMEOUT:?}",
                    self.socket.display()
                )));
            }
            std::thread::sleep(POLL);
        }
    }

    /// Waits until `wait_subscribers` subscribers are on both services.
    fn wait_subscribers(&self) -> Result<(), ReplayError> {
        let n = u64::from(self.wait_subscribers);
        let deadline = Instant::now() + SUBSCRIBERS_TIMEOUT;
        if n == 0 {
            return Ok(());
        }
        loop {
            if self.gone() {
                return Err(ReplayError::Control(
                    "ended while waiting for subscribers".into(),
                ));
            }
            let reply = client::request(&self.socket, Request::Status, REQUEST_TIMEOUT).ok();
            let ipc = reply.as_ref().map(|r| &r["status"]["ipc"]);
            let on = |k: &str| ipc.and_then(|i| i[k].as_u64()).unwrap_or(0);
            if on("lidar_subscribers") >= n && on("camera_subscribers") >= n {
                return Ok(());
            }
            if Instant::now() > deadline {
                return Err(ReplayError::Control(format!(
                    "{n} subscriber(s) did not connect within {SUBSCRIBERS_TIMEOUT:?} (lidar {}, \
                     camera {})",
                    on("lidar_subscribers"),
                    on("camera_subscribers")
                )));
            }
            std::thread::sleep(POLL);
        }
    }

    fn request(&self, request: Request) -> Result<serde_json::Value, ReplayError> {
        let reply = client::request(&self.socket, request, REQUEST_TIMEOUT)
            .map_err(|e| ReplayError::Control(e.to_string()))?;
        if reply["ok"].as_bool() != Some(true) {
            return Err(ReplayError::Control(format!(
                "{request:?} refused: {}",
                reply["error"].as_str().unwrap_or("no reason given")
            )));
        }
        Ok(reply)
    }

    fn drive(&self) -> Result<ReplaySummary, ReplayError> {
        let before = self.wait_up()?;
        let port = before
            .lidar
            .local_address
            .parse::<SocketAddr>()
            .map_err(|e| {
                ReplayError::Control(format!(
                    "status lidar.local_address {:?}: {e}",
                    before.lidar.local_address
                ))
            })?
            .port();
        let destination = SocketAddr::new(self.destination_ip, port);
        self.wait_subscribers()?;
        if self.record {
            let reply = self.request(Request::Start)?;
            log::info!(
                "replay: recording to {}",
                reply["run_dir"].as_str().unwrap_or("?")
            );
        }
        let mut source = UntilGone {
            inner: PcapLidarSource::open(&self.run.pcap, Some(self.run.data_port)).map_err(
                |source| ReplayError::BadPcap {
                    path: self.run.pcap.clone(),
                    source,
                },
            )?,
            gone: &self.daemon_gone,
        };
        log::info!(
            "replay: {} LIDAR packets to {destination} and {} camera frames, at {}x",
            self.run.lidar_packets,
            self.run.camera.as_ref().map_or(0, |c| c.frames),
            self.speed
        );
        let started = Instant::now();
        let streaming = AtomicBool::new(true);
        // The daemon's counters are followed during the stream, so that a replay ended by
        // SIGTERM still reports what the daemon had taken in.
        let (stream, mut last) = std::thread::scope(|scope| {
            let monitor = scope.spawn(|| {
                let mut last = None;
                while streaming.load(Ordering::Acquire) && !self.gone() {
                    last = self.status().or(last);
                    std::thread::sleep(MONITOR_INTERVAL);
                }
                last
            });
            let stream = stream_lidar(
                &mut source,
                &StreamConfig {
                    destination,
                    speed: Some(self.speed),
                    max_packets: None,
                },
            );
            streaming.store(false, Ordering::Release);
            (stream, monitor.join().ok().flatten())
        });
        let stream = stream?;
        last = self.drain(&before, &stream).or(last);
        last = self.camera_end().or(last);
        let wall_s = started.elapsed().as_secs_f64();
        let interrupted = self.gone();
        let recording = if self.record && !interrupted {
            let reply = self.request(Request::Stop)?;
            let n = |k: &str| reply[k].as_u64().unwrap_or(0);
            Some(ReplayRecording {
                run_dir: reply["run_dir"].as_str().unwrap_or_default().to_owned(),
                lidar_packets: n("lidar_packets"),
                camera_frames: n("camera_frames"),
                bytes: n("bytes"),
                failed: reply["failed"].as_bool().unwrap_or(true),
            })
        } else {
            None
        };
        let end = last.unwrap_or_else(|| before.clone());
        Ok(self.summary(&before, &end, &stream, wall_s, recording, interrupted))
    }

    /// Waits until the daemon has taken in (or counted lost) every datagram sent, or its
    /// counters stood still for [`DRAIN_QUIET`]; the last status seen.
    fn drain(&self, before: &Status, stream: &StreamStats) -> Option<Status> {
        let mut last: Option<Status> = None;
        let mut accounted = 0;
        let mut moved = Instant::now();
        while !self.gone() {
            if let Some(s) = self.status() {
                let d = delta(before, &s);
                let now = d.0 + d.1 + d.2 + d.3;
                last = Some(s);
                if now >= stream.packets {
                    break;
                }
                if now != accounted {
                    accounted = now;
                    moved = Instant::now();
                }
            }
            if moved.elapsed() > DRAIN_QUIET {
                break;
            }
            std::thread::sleep(POLL);
        }
        last
    }

    /// Waits until the camera replay has played its last frame (or the camera is dead, or
    /// the run has none); the last status seen.
    fn camera_end(&self) -> Option<Status> {
        self.run.camera.as_ref()?;
        let deadline =
            Instant::now() + self.run.camera_tail().div_f64(self.speed) + CAMERA_END_SLACK;
        let mut last = None;
        while !self.gone() && Instant::now() < deadline {
            if let Some(s) = self.status() {
                let done = matches!(s.camera.state.as_str(), "ended" | "dead");
                last = Some(s);
                if done {
                    break;
                }
            }
            std::thread::sleep(POLL);
        }
        if !(self.gone() || last.as_ref().is_some_and(|s| s.camera.state == "ended")) {
            log::warn!("replay: the camera replay did not end (see the camera state)");
        }
        last
    }

    fn summary(
        &self,
        before: &Status,
        end: &Status,
        stream: &StreamStats,
        wall_s: f64,
        recording: Option<ReplayRecording>,
        interrupted: bool,
    ) -> ReplaySummary {
        let (received, kernel, ring, foreign) = delta(before, end);
        let run = &self.run;
        let camera = CameraReplay {
            present: run.camera.is_some(),
            frames_recorded: run.camera.as_ref().map_or(0, |c| c.frames),
            frames_replayed: end.camera.frames.saturating_sub(before.camera.frames),
            dropped_frames: end
                .camera
                .dropped_frames
                .saturating_sub(before.camera.dropped_frames),
            errors: end.camera.errors.saturating_sub(before.camera.errors),
            state: end.camera.state.clone(),
        };
        let lidar = LidarReplay {
            recorded_port: run.data_port,
            destination: SocketAddr::new(
                self.destination_ip,
                end.lidar
                    .local_address
                    .parse::<SocketAddr>()
                    .map_or(0, |a| a.port()),
            )
            .to_string(),
            packets_recorded: run.lidar_packets,
            packets_sent: stream.packets,
            bytes_sent: stream.bytes,
            refused: stream.refused,
            packets_received: received,
            kernel_drops: kernel,
            ring_drops: ring,
            foreign_source_drops: foreign,
            recorded_s: stream.source_s,
            wall_s: stream.wall_s,
            max_lateness_s: stream.max_lateness_s,
        };
        let complete = !interrupted
            && lidar.packets_sent == run.lidar_packets
            && lidar.packets_received == lidar.packets_sent
            && (!camera.present || camera.frames_replayed == camera.frames_recorded);
        ReplaySummary {
            run_dir: run.dir.display().to_string(),
            speed: self.speed,
            recorded_s: run.recorded_s(),
            expected_wall_s: run.recorded_s() / self.speed,
            wall_s,
            lidar,
            camera,
            recording,
            interrupted,
            complete,
        }
    }
}

/// (received, kernel drops, ring drops, foreign-source drops) between two statuses.
fn delta(before: &Status, after: &Status) -> (u64, u64, u64, u64) {
    let (b, a) = (&before.lidar, &after.lidar);
    (
        a.packets.saturating_sub(b.packets),
        a.kernel_drops.saturating_sub(b.kernel_drops),
        a.ring_drops.saturating_sub(b.ring_drops),
        a.foreign_source_drops
            .saturating_sub(b.foreign_source_drops),
    )
}

/// A LIDAR source that ends when the daemon has gone (SIGTERM during the replay).
struct UntilGone<'a, S> {
    inner: S,
    gone: &'a AtomicBool,
}

impl<S: LidarSource> LidarSource for UntilGone<'_, S> {
    type Error = S::Error;

    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, S::Error> {
        if self.gone.load(Ordering::Acquire) {
            return Ok(None);
        }
        self.inner.next_packet(buf)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn run_dir_with(pcap: bool, marker: bool) -> tempfile::TempDir {
        let dir = tempfile::tempdir().unwrap();
        let run = RunDir::new(dir.path());
        if pcap {
            std::fs::write(run.lidar_pcap(), b"not a pcap").unwrap();
        }
        if marker {
            std::fs::write(run.recording_marker(), "pid 4294967295\n").unwrap();
        }
        dir
    }

    #[test]
    fn refusals_name_the_problem() {
        let missing = Path::new("/nonexistent/truthcart-run");
        let e = RecordedRun::inspect(missing).unwrap_err();
        assert!(matches!(e, ReplayError::NoRunDir(_)), "{e}");

        let empty = run_dir_with(false, false);
        let e = RecordedRun::inspect(empty.path()).unwrap_err().to_string();
        assert!(e.contains("no lidar.pcap"), "{e}");

        let bad = run_dir_with(true, false);
        let e = RecordedRun::inspect(bad.path()).unwrap_err();
        assert!(matches!(e, ReplayError::BadPcap { .. }), "{e}");

        let crashed = run_dir_with(true, true);
        let e = RecordedRun::inspect(crashed.path())
            .unwrap_err()
            .to_string();
        assert!(e.contains("truthcart recover"), "{e}");
    }

    #[test]
    fn the_config_takes_the_loopback_sender_and_the_replay_camera() {
        let mut cart = Config::default();
        cart.lidar.sensor_address = Some("192.168.1.201".parse().unwrap());
        cart.lidar.bind_device = Some("enp3s0".to_owned());
        let run = RecordedRun {
            dir: PathBuf::from("/runs/r1"),
            pcap: PathBuf::from("/runs/r1/lidar.pcap"),
            data_port: 2368,
            lidar_packets: 1,
            lidar_span_ns: (0, 0),
            camera: None,
        };
        let (c, to) = replay_config(&cart, &run, 2.5);
        assert_eq!(to, IpAddr::V4(Ipv4Addr::LOCALHOST));
        assert_eq!(c.lidar.sensor_address, Some(to));
        assert_eq!(c.lidar.bind_device, None);
        assert_eq!(c.camera.backend, CameraBackend::Replay);
        assert_eq!(c.camera.replay_anchor, ReplayAnchor::Lidar);
        assert_eq!(c.camera.replay_speed, 2.5);
        assert_eq!(c.camera.replay_path.as_deref(), Some(Path::new("/runs/r1")));
        assert_eq!(c.lidar.port, cart.lidar.port);
    }
}
