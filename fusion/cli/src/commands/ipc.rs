//! `truthcart ipc listen`: a subscriber to the daemon's LIDAR and camera services that counts
//! what arrives and what was lost, checks the order, measures latency on the host timeline,
//! and prints a JSON summary at exit (duration elapsed, publisher gone, or SIGTERM/SIGINT).
//! It also follows the daemon's clock-model and status services (polled a few times a
//! second: each carries one small sample a second) and reports the latest clock models and
//! how many status documents arrived (and parsed).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::PathBuf;
use std::process::ExitCode;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use ::contract::{
    CameraSubscriber, ClockSubscriber, IpcError, LidarSubscriber, StatusSubscriber,
    SubscriberCounts, Wake,
};
use anyhow::Context;
use clap::{Args, Subcommand};
use config::IpcConfig;
use hal::clock_model::ClockModel;
use hal::host_clock::monotonic_ns;
use serde::Serialize;
use serde_json::json;

/// `truthcart ipc ...`
#[derive(Debug, Subcommand)]
pub enum IpcCommand {
    /// Subscribe to the LIDAR and camera services and report what arrived (JSON at exit).
    Listen(ListenArgs),
}

/// `truthcart ipc listen [--config FILE] [--duration S] [--slow-ms N] [--json]`
#[derive(Debug, Args)]
pub struct ListenArgs {
    /// The cart configuration (its `[ipc]` section); default: the built-in `[ipc]`.
    #[arg(long)]
    pub config: Option<PathBuf>,
    /// Stop after this many seconds; default: until SIGTERM/SIGINT or the publisher is gone.
    #[arg(long)]
    pub duration: Option<f64>,
    /// Sleep this long after every sample: a deliberately slow subscriber.
    #[arg(long, default_value_t = 0)]
    pub slow_ms: u64,
    /// Print the summary as one JSON object (otherwise as pretty JSON).
    #[arg(long)]
    pub json: bool,
    /// How long to wait for the daemon's services to appear, seconds.
    #[arg(long, default_value_t = 30.0)]
    pub open_timeout: f64,
    /// Append every LIDAR datagram received here as (u32 little-endian length, bytes).
    #[arg(long)]
    pub lidar_out: Option<PathBuf>,
}

/// Why listening ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
enum Ended {
    Duration,
    PublisherGone,
    Signal,
    /// The camera loop, stopped because the LIDAR loop ended.
    WithLidar,
}

/// Latency percentiles over a run, microseconds.
#[derive(Debug, Clone, Serialize)]
struct Latency {
    count: usize,
    p50_us: f64,
    p99_us: f64,
    max_us: f64,
}

fn latency(mut ns: Vec<u64>) -> Latency {
    ns.sort_unstable();
    let at = |q: f64| {
        if ns.is_empty() {
            0.0
        } else {
            ns[((ns.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3
        }
    };
    Latency {
        count: ns.len(),
        p50_us: at(0.5),
        p99_us: at(0.99),
        max_us: ns.last().map_or(0.0, |&v| v as f64 * 1e-3),
    }
}

/// One topic's tally.
#[derive(Debug, Default)]
struct Tally {
    counts: SubscriberCounts,
    ended: Option<Ended>,
    /// Places where a datagram's receive-path sequence was not the previous one + 1.
    sequence_breaks: u64,
    bytes: u64,
    /// Host stamp -> receive, ns (LIDAR: per datagram; camera: frame arrival).
    latency_ns: Vec<u64>,
    /// Camera: send -> receive, ns (the hand-off alone).
    handoff_ns: Vec<u64>,
    error: Option<String>,
}

/// What both loops share.
struct Control {
    stop: Arc<AtomicBool>,
    lidar_ended: AtomicBool,
    deadline: Option<Instant>,
    slow: Duration,
}

impl Control {
    /// Why to stop now, if at all.
    fn ended(&self) -> Option<Ended> {
        if self.stop.load(Ordering::Acquire) {
            Some(Ended::Signal)
        } else if self.lidar_ended.load(Ordering::Acquire) {
            Some(Ended::WithLidar)
        } else if self.deadline.is_some_and(|d| Instant::now() >= d) {
            Some(Ended::Duration)
        } else {
            None
        }
    }

    /// How long the next wait may take.
    fn wait_for(&self, deadline: Duration) -> Duration {
        // Short enough to notice a signal promptly.
        let cap = deadline.min(Duration::from_millis(200));
        self.deadline.map_or(cap, |d| {
            d.saturating_duration_since(Instant::now()).min(cap)
        })
    }

    fn pace(&self) {
        if !self.slow.is_zero() {
            std::thread::sleep(self.slow);
        }
    }
}

/// Opens a subscriber, retrying while the daemon has not created the service yet.
fn open_retrying<S>(
    open: impl Fn() -> Result<S, IpcError>,
    timeout: Duration,
    stop: &AtomicBool,
) -> anyhow::Result<S> {
    let until = Instant::now() + timeout;
    loop {
        match open() {
            Ok(s) => return Ok(s),
            Err(IpcError::NotFound(_))
                if Instant::now() < until && !stop.load(Ordering::Acquire) =>
            {
                std::thread::sleep(Duration::from_millis(100));
            }
            Err(e) => return Err(e.into()),
        }
    }
}

/// What [`until_end`] needs of a subscriber.
trait Waits {
    fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError>;
    fn deadline(&self) -> Duration;
}

impl Waits for LidarSubscriber {
    fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError> {
        LidarSubscriber::wait(self, timeout)
    }
    fn deadline(&self) -> Duration {
        LidarSubscriber::deadline(self)
    }
}

impl Waits for CameraSubscriber {
    fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError> {
        CameraSubscriber::wait(self, timeout)
    }
    fn deadline(&self) -> Duration {
        CameraSubscriber::deadline(self)
    }
}

/// Waits and drains `sub` until `control` ends the listening or the publisher goes, then
/// drains once more: what is still waiting was published before the end, so received +
/// dropped adds up to what the publisher sent. How it ended goes into `tally`.
fn until_end<S: Waits>(
    sub: &mut S,
    control: &Control,
    tally: &mut Tally,
    mut drain: impl FnMut(&mut S, &mut Tally) -> Result<(), IpcError>,
) {
    let mut listen = || -> Result<Ended, IpcError> {
        loop {
            if let Some(ended) = control.ended() {
                return Ok(ended);
            }
            match sub.wait(control.wait_for(sub.deadline()))? {
                Wake::Ready => drain(sub, tally)?,
                Wake::Timeout => {}
                Wake::PublisherGone => return Ok(Ended::PublisherGone),
            }
        }
    };
    let result = listen();
    match result.and_then(|ended| drain(sub, tally).map(|()| ended)) {
        Ok(ended) => tally.ended = Some(ended),
        Err(e) => tally.error = Some(e.to_string()),
    }
}

fn listen_lidar(
    mut sub: LidarSubscriber,
    control: &Control,
    mut out: Option<BufWriter<File>>,
) -> Tally {
    let mut tally = Tally::default();
    let mut last_sequence: Option<u64> = None;
    let drain = |sub: &mut LidarSubscriber, tally: &mut Tally| -> Result<(), IpcError> {
        loop {
            let got = sub.receive(|_, batch| {
                let now = monotonic_ns();
                for packet in batch.packets() {
                    tally
                        .latency_ns
                        .push(now.saturating_sub(packet.t_host_ns()));
                    tally.bytes += packet.payload().len() as u64;
                    if last_sequence.is_some_and(|s| packet.sequence() != s + 1) {
                        tally.sequence_breaks += 1;
                    }
                    last_sequence = Some(packet.sequence());
                    if let Some(out) = out.as_mut() {
                        let len = packet.payload().len() as u32;
                        if out
                            .write_all(&len.to_le_bytes())
                            .and_then(|()| out.write_all(packet.payload()))
                            .is_err()
                        {
                            tally.error = Some("writing --lidar-out failed".to_owned());
                        }
                    }
                }
            })?;
            if got.is_none() {
                return Ok(());
            }
            control.pace();
        }
    };
    until_end(&mut sub, control, &mut tally, drain);
    if let Some(mut out) = out {
        if out.flush().is_err() {
            tally.error = Some("writing --lidar-out failed".to_owned());
        }
    }
    tally.counts = sub.counts();
    tally
}

fn listen_camera(mut sub: CameraSubscriber, control: &Control) -> Tally {
    let mut tally = Tally::default();
    let drain = |sub: &mut CameraSubscriber, tally: &mut Tally| -> Result<(), IpcError> {
        loop {
            let got = sub.receive(|header, bytes| {
                let now = monotonic_ns();
                tally.latency_ns.push(now.saturating_sub(header.t_host_ns));
                tally
                    .handoff_ns
                    .push(now.saturating_sub(header.sent_host_ns));
                tally.bytes += bytes.len() as u64;
            })?;
            if got.is_none() {
                return Ok(());
            }
            control.pace();
        }
    };
    until_end(&mut sub, control, &mut tally, drain);
    tally.counts = sub.counts();
    tally
}

/// What the clock-model and status services delivered.
#[derive(Debug, Default)]
struct DaemonTally {
    clock_service: Option<String>,
    clock_samples: u64,
    /// The latest (sequence, LIDAR model, camera model).
    clock_latest: Option<(u64, ClockModel, ClockModel)>,
    status_service: Option<String>,
    status_samples: u64,
    status_dropped: u64,
    /// Status documents that were not JSON objects (should stay 0).
    status_malformed: u64,
    /// `lidar.packets` of the first and the latest status.
    status_lidar_packets: Option<(u64, u64)>,
    error: Option<String>,
}

/// How often the clock-model and status services are polled.
const DAEMON_POLL: Duration = Duration::from_millis(100);

/// Follows `<prefix>/clock/models` and `<prefix>/daemon/status` until the listening ends
/// (a daemon without them is reported, not fatal).
fn listen_daemon(ipc: &IpcConfig, control: &Control) -> DaemonTally {
    let mut tally = DaemonTally::default();
    let mut clock: Option<ClockSubscriber> = None;
    let mut status: Option<StatusSubscriber> = None;
    let mut last_status_sequence = None;
    let mut last_open_try: Option<Instant> = None;
    let mut poll = |clock: &mut Option<ClockSubscriber>,
                    status: &mut Option<StatusSubscriber>,
                    tally: &mut DaemonTally|
     -> Result<(), IpcError> {
        if let Some(sub) = clock.as_mut() {
            if let Some(sample) = sub.receive_latest()? {
                tally.clock_latest =
                    Some((sample.sequence, sample.lidar.into(), sample.camera.into()));
            }
            tally.clock_samples = sub.samples;
        }
        if let Some(sub) = status.as_mut() {
            if let Some((header, bytes)) = sub.receive_latest()? {
                if last_status_sequence != Some(header.sequence) {
                    last_status_sequence = Some(header.sequence);
                    match serde_json::from_slice::<serde_json::Value>(bytes) {
                        Ok(v) if v.is_object() => {
                            if let Some(n) = v["lidar"]["packets"].as_u64() {
                                let first = tally.status_lidar_packets.map_or(n, |(f, _)| f);
                                tally.status_lidar_packets = Some((first, n));
                            }
                        }
                        _ => tally.status_malformed += 1,
                    }
                }
            }
            tally.status_samples = sub.samples;
            tally.status_dropped = sub.dropped;
        }
        Ok(())
    };
    loop {
        let ended = control.ended().is_some();
        if (clock.is_none() || status.is_none())
            && last_open_try.is_none_or(|t| t.elapsed() >= Duration::from_secs(1))
        {
            last_open_try = Some(Instant::now());
            let opened = (|| -> Result<(), IpcError> {
                if clock.is_none() {
                    clock = open_optional(ClockSubscriber::open(ipc))?;
                }
                if status.is_none() {
                    status = open_optional(StatusSubscriber::open(ipc))?;
                }
                Ok(())
            })();
            if let Err(e) = opened {
                tally.error = Some(e.to_string());
                break;
            }
        }
        if let Err(e) = poll(&mut clock, &mut status, &mut tally) {
            tally.error = Some(e.to_string());
            break;
        }
        if ended {
            break;
        }
        std::thread::sleep(DAEMON_POLL);
    }
    tally.clock_service = clock.as_ref().map(|s| s.service().to_owned());
    tally.status_service = status.as_ref().map(|s| s.service().to_owned());
    tally
}

/// A subscriber, or `None` while its service does not exist.
fn open_optional<S>(opened: Result<S, IpcError>) -> Result<Option<S>, IpcError> {
    match opened {
        Ok(s) => Ok(Some(s)),
        Err(IpcError::NotFound(_)) => Ok(None),
        Err(e) => Err(e),
    }
}

fn daemon_summary(t: DaemonTally) -> (serde_json::Value, serde_json::Value) {
    let (sequence, lidar, camera) = match t.clock_latest {
        Some((s, l, c)) => (Some(s), Some(l), Some(c)),
        None => (None, None, None),
    };
    let clock = json!({
        "service": t.clock_service,
        "samples": t.clock_samples,
        "latest_sequence": sequence,
        "lidar": lidar,
        "camera": camera,
        "error": t.error,
    });
    let status = json!({
        "service": t.status_service,
        "samples": t.status_samples,
        "dropped_samples": t.status_dropped,
        "malformed_samples": t.status_malformed,
        "first_lidar_packets": t.status_lidar_packets.map(|(f, _)| f),
        "latest_lidar_packets": t.status_lidar_packets.map(|(_, l)| l),
    });
    (clock, status)
}

fn summary(service: &str, t: Tally, lidar: bool) -> serde_json::Value {
    let mut v = json!({
        "service": service,
        "ended": t.ended,
        "samples": t.counts.samples,
        "dropped_samples": t.counts.dropped_samples,
        "out_of_order": t.counts.out_of_order,
        "publisher_restarts": t.counts.publisher_restarts,
        "malformed_samples": t.counts.malformed,
        "bytes": t.bytes,
        "latency": latency(t.latency_ns),
        "error": t.error,
    });
    if lidar {
        v["batches"] = t.counts.samples.into();
        v["packets"] = t.counts.items.into();
        v["dropped_packets"] = t.counts.dropped_items.into();
        v["packets_before_first"] = t.counts.items_before_first.into();
        v["sequence_breaks"] = t.sequence_breaks.into();
    } else {
        v["frames"] = t.counts.items.into();
        v["dropped_frames"] = t.counts.dropped_items.into();
        v["frames_before_first"] = t.counts.items_before_first.into();
        v["handoff"] = serde_json::to_value(latency(t.handoff_ns)).unwrap_or_default();
    }
    v
}

/// Runs `truthcart ipc ...`.
pub fn run(cmd: IpcCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        IpcCommand::Listen(args) => listen(args),
    }
}

fn listen(args: ListenArgs) -> anyhow::Result<ExitCode> {
    // First, before any other thread: the signal mask is inherited.
    let stop = super::termination::termination_flag().context("taking SIGTERM/SIGINT")?;
    let ipc: IpcConfig = match &args.config {
        Some(path) => super::load_config(path)?.ipc,
        None => IpcConfig::default(),
    };
    let started = Instant::now();
    let open_timeout = Duration::from_secs_f64(args.open_timeout.max(0.0));
    let lidar = open_retrying(|| LidarSubscriber::open(&ipc), open_timeout, &stop)?;
    let camera = open_retrying(|| CameraSubscriber::open(&ipc), open_timeout, &stop)?;
    let (lidar_service, camera_service) = (lidar.service().to_owned(), camera.service().to_owned());
    let out = match &args.lidar_out {
        Some(path) => Some(BufWriter::new(
            File::create(path).with_context(|| format!("creating {}", path.display()))?,
        )),
        None => None,
    };
    let control = Control {
        stop,
        lidar_ended: AtomicBool::new(false),
        deadline: args
            .duration
            .map(|s| Instant::now() + Duration::from_secs_f64(s.max(0.0))),
        slow: Duration::from_millis(args.slow_ms),
    };
    log::info!("listening on {lidar_service} and {camera_service}");
    let (lidar, camera, daemon) = std::thread::scope(|scope| {
        let camera = scope.spawn(|| listen_camera(camera, &control));
        let daemon = scope.spawn(|| listen_daemon(&ipc, &control));
        let lidar = listen_lidar(lidar, &control, out);
        // The camera loop ends by itself only with its publisher: once the LIDAR side has
        // ended, stop it too.
        control.lidar_ended.store(true, Ordering::Release);
        (lidar, camera.join(), daemon.join())
    });
    let camera = camera.map_err(|_| anyhow::anyhow!("the camera subscriber thread panicked"))?;
    let daemon = daemon.map_err(|_| anyhow::anyhow!("the clock/status thread panicked"))?;
    let (clock, status) = daemon_summary(daemon);
    let ended = lidar.ended;
    let failed = lidar.error.is_some() || camera.error.is_some();
    let report = json!({
        "ended": ended,
        "elapsed_s": started.elapsed().as_secs_f64(),
        "slow_ms": args.slow_ms,
        "lidar": summary(&lidar_service, lidar, true),
        "camera": summary(&camera_service, camera, false),
        "clock": clock,
        "status": status,
    });
    if args.json {
        println!("{report}");
    } else {
        println!("{}", serde_json::to_string_pretty(&report)?);
    }
    Ok(if failed {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}
