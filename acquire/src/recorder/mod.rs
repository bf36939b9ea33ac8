//! Recording runs: one run directory per `start`, written crash-safe, and repaired after a
//! crash.
//!
//! ```text
//! RECORDING_DIR/2026-12-13T23-17-07Z/   named by the UTC start time (-1, -2 ... on a clash)
//!   .recording     marker: present while the run is being written; a run that still has it
//!                  when no recorder is writing it was left by a crash and gets recovered
//!   run.toml       the config snapshot (config::Config::to_toml) and `[run]`: program, host,
//!                  start, the camera's identity, the LIDAR unit's status-byte report
//!                  (firmware, GPS, temperature, its stored calibration vs the one used),
//!                  rewritten atomically at stop ([`provenance`])
//!   calibration/   a copy of the LIDAR calibration file used (run.toml names the copy)
//!   events.jsonl   start, stop, drops, gaps, errors (see [`events`])
//!   lidar.pcap     every datagram from the sensor, raw, nanosecond pcap, record time = the
//!                  kernel receive stamp on the host timeline (CLOCK_MONOTONIC) plus the
//!                  `CLOCK_REALTIME - CLOCK_MONOTONIC` offset sampled when the run started
//!                  ([`ActiveRun::recorded_ns`]), real source address and port
//!   camera/        the frame store (hal::record::frame_store), when a camera is running;
//!                  arrival times on the same timeline
//! ```
//!
//! The names are [`hal::record::run_dir`]'s, and every path into a run is built by
//! [`RunDir`], as every other reader and writer of runs builds it.
//!
//! The LIDAR's datagrams are written by [`lidar::LidarWriter`], a thread fed from the
//! receive path's ring; the camera's by the camera thread ([`crate::camera`]). Both buffer
//! their writes and flush + fdatasync every `recording.fsync_interval_ms` (1 s by default):
//! a `kill -9` loses nothing handed to the kernel, a power loss at most that interval.
//! A full disk stops the run cleanly: the failing stream's file is cut back to its last whole
//! record and a `disk_full` event is logged ([`ActiveRun::stream_failed`]; another write
//! error logs `write_error`), then the daemon stops the other stream, syncs it and closes the
//! run (its `stop` event says `write_failed`), while receiving goes on.

pub mod events;
pub mod lidar;
pub mod pcap_tail;
pub mod provenance;

use std::fs;
use std::io;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Mutex;

use hal::record::frame_store;
use hal::record::RunDir;
use serde::{Deserialize, Serialize};

use self::events::EventLog;
use self::pcap_tail::PcapRepair;

/// One run being recorded, shared by the threads that write it and the daemon that
/// reports on it.
#[derive(Debug)]
pub struct ActiveRun {
    /// The run directory.
    pub dir: PathBuf,
    /// Its events log.
    pub events: EventLog,
    /// CLOCK_REALTIME at start, ns since the epoch.
    pub started_unix_ns: u64,
    /// `CLOCK_REALTIME - CLOCK_MONOTONIC` sampled once at start. Everything the run writes
    /// (pcap record times, frame-store arrival times) is host time (monotonic) plus this one
    /// offset: the files of a run share one timeline that reads as wall-clock dates (so
    /// Wireshark and VeloView show real times) yet never jumps when the wall clock is
    /// stepped mid-run, and it is the same timeline a simulated run writes.
    pub timeline_offset_ns: i64,
    /// LIDAR datagrams written to lidar.pcap.
    pub lidar_packets: AtomicU64,
    /// Bytes written to lidar.pcap (header included), buffered or not.
    pub lidar_bytes: AtomicU64,
    /// Camera frames written to the frame store.
    pub camera_frames: AtomicU64,
    /// Bytes written to the frame store's data file.
    pub camera_bytes: AtomicU64,
    /// Set by a writer thread that had to stop (full disk, write error): the daemon then
    /// closes the whole run.
    pub failed: AtomicBool,
    /// What went wrong, for status.
    pub failure: Mutex<Option<String>>,
}

impl ActiveRun {
    /// A host (CLOCK_MONOTONIC) time on the run's recorded timeline.
    pub fn recorded_ns(&self, t_host_ns: u64) -> u64 {
        t_host_ns.saturating_add_signed(self.timeline_offset_ns)
    }

    /// Marks the run failed with `reason` (the first reason wins).
    pub fn fail(&self, reason: String) {
        let mut failure = self.failure.lock().unwrap_or_else(|p| p.into_inner());
        if failure.is_none() {
            *failure = Some(reason);
        }
        self.failed.store(true, Ordering::Release);
    }

    /// A stream's writer had to stop (`stream` is `"lidar"` or `"camera"`): logs it, records
    /// a `disk_full` or `write_error` event and marks the run failed, so the daemon closes the
    /// rest of it. The caller then cuts its own file back to whole records.
    pub fn stream_failed(&self, stream: &str, storage_full: bool, error: &dyn std::fmt::Display) {
        log::error!("{stream} recording stopped: {error}");
        let (event, what) = if storage_full {
            ("disk_full", "disk full")
        } else {
            ("write_error", "write error")
        };
        let _ = self.events.log(
            event,
            serde_json::json!({"stream": stream, "error": error.to_string()}),
        );
        self.fail(format!("{what}: {stream}: {error}"));
    }

    /// Why the run failed, if it did.
    pub fn failure(&self) -> Option<String> {
        self.failure
            .lock()
            .unwrap_or_else(|p| p.into_inner())
            .clone()
    }

    /// Bytes written to both streams so far.
    pub fn bytes(&self) -> u64 {
        self.lidar_bytes.load(Ordering::Relaxed) + self.camera_bytes.load(Ordering::Relaxed)
    }
}

/// A run directory's name for a start at `unix_ns`: the UTC time as
/// `YYYY-MM-DDTHH-MM-SSZ` (no colons: they are awkward in shells and some file systems).
pub fn run_name(unix_ns: u64) -> String {
    let secs = unix_ns / 1_000_000_000;
    let days = (secs / 86_400) as i64;
    let rem = secs % 86_400;
    let (y, m, d) = civil_from_days(days);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}-{:02}-{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}

/// Gregorian date of a day count since 1970-01-01 (Howard Hinnant's `civil_from_days`).
pub(crate) fn civil_from_days(z: i64) -> (i64, u32, u32) {
    let z = z + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z.rem_euclid(146_097);
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let y = yoe + era * 400;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = (doy - (153 * mp + 2) / 5 + 1) as u32;
    let m = if mp < 10 { mp + 3 } else { mp - 9 } as u32;
    (if m <= 2 { y + 1 } else { y }, m, d)
}

/// Creates a fresh run directory under `root` for a start at `unix_ns`, suffixing `-1`,
/// `-2`, ... when a run of the same second exists, and puts the marker in it.
pub fn create_run_dir(root: &Path, unix_ns: u64) -> io::Result<PathBuf> {
    fs::create_dir_all(root)?;
    let base = run_name(unix_ns);
    for n in 0..1000 {
        let name = if n == 0 {
            base.clone()
        } else {
            format!("{base}-{n}")
        };
        let dir = root.join(name);
        match fs::create_dir(&dir) {
            Ok(()) => {
                fs::write(
                    RunDir::new(&dir).recording_marker(),
                    format!("pid {}\n", std::process::id()),
                )?;
                sync_dir(&dir)?;
                sync_dir(root)?;
                return Ok(dir);
            }
            Err(e) if e.kind() == io::ErrorKind::AlreadyExists => continue,
            Err(e) => return Err(e),
        }
    }
    Err(io::Error::new(
        io::ErrorKind::AlreadyExists,
        format!(
            "1000 runs named {base}* already exist in {}",
            root.display()
        ),
    ))
}

/// The process recording into `dir`, if its marker names one that is still alive and is a
/// truthcart: such a run is being written, not left by a crash, and must not be "recovered"
/// (a second daemon started by mistake would otherwise cut a live recording).
pub fn live_owner(dir: &Path) -> Option<u32> {
    let marker = fs::read_to_string(RunDir::new(dir).recording_marker()).ok()?;
    let pid: u32 = marker.trim().strip_prefix("pid ")?.trim().parse().ok()?;
    if pid == std::process::id() {
        return Some(pid);
    }
    let comm = fs::read_to_string(format!("/proc/{pid}/comm")).ok()?;
    (comm.trim() == "truthcart").then_some(pid)
}

/// Removes the marker of a cleanly closed run, durably.
pub fn close_run_dir(dir: &Path) -> io::Result<()> {
    match fs::remove_file(RunDir::new(dir).recording_marker()) {
        Ok(()) => {}
        Err(e) if e.kind() == io::ErrorKind::NotFound => {}
        Err(e) => return Err(e),
    }
    sync_dir(dir)
}

/// Makes a directory's entries durable (a new or removed file's name).
pub fn sync_dir(dir: &Path) -> io::Result<()> {
    fs::File::open(dir)?.sync_all()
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

/// The run directories under `root` that still carry the marker, oldest name first.
pub fn unclean_runs(root: &Path) -> io::Result<Vec<PathBuf>> {
    let mut runs = Vec::new();
    let entries = match fs::read_dir(root) {
        Ok(e) => e,
        Err(e) if e.kind() == io::ErrorKind::NotFound => return Ok(runs),
        Err(e) => return Err(e),
    };
    for entry in entries {
        let path = entry?.path();
        if path.is_dir() && RunDir::new(&path).recording_marker().exists() {
            runs.push(path);
        }
    }
    runs.sort();
    Ok(runs)
}

/// What [`recover_run`] did to the camera's frame store.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct FrameStoreRepair {
    /// Good frames in the store now.
    pub frames: u64,
    /// Length of the data file now, bytes.
    pub bytes_kept: u64,
    /// Bytes cut off the data file.
    pub bytes_cut: u64,
    /// The index was missing or wrong and was rebuilt.
    pub index_rebuilt: bool,
}

/// What [`recover_run`] found and did.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct RunRecovery {
    /// The run directory.
    pub dir: PathBuf,
    /// The run carried the marker (it was not closed cleanly).
    pub was_unclean: bool,
    /// lidar.pcap, if the run has one.
    pub lidar: Option<PcapRepair>,
    /// The frame store, if the run has one.
    pub camera: Option<FrameStoreRepair>,
    /// Bytes of a torn last line cut off events.jsonl.
    pub events_bytes_cut: u64,
}

impl RunRecovery {
    /// True if nothing needed cutting or rebuilding.
    pub fn was_whole(&self) -> bool {
        self.lidar.is_none_or(|l| l.bytes_cut == 0)
            && self
                .camera
                .is_none_or(|c| c.bytes_cut == 0 && !c.index_rebuilt)
            && self.events_bytes_cut == 0
    }
}

impl std::fmt::Display for RunRecovery {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}:", self.dir.display())?;
        match &self.lidar {
            Some(l) => write!(
                f,
                " lidar.pcap kept {} packets ({} bytes), cut {} bytes{};",
                l.records,
                l.bytes_kept,
                l.bytes_cut,
                if l.header_rewritten {
                    " (header rewritten)"
                } else {
                    ""
                }
            )?,
            None => write!(f, " no lidar.pcap;")?,
        }
        match &self.camera {
            Some(c) => write!(
                f,
                " camera kept {} frames ({} bytes), cut {} bytes{};",
                c.frames,
                c.bytes_kept,
                c.bytes_cut,
                if c.index_rebuilt {
                    ", index rebuilt"
                } else {
                    ""
                }
            )?,
            None => write!(f, " no camera frame store;")?,
        }
        write!(f, " events.jsonl cut {} bytes", self.events_bytes_cut)
    }
}

/// Why a run could not be recovered.
#[derive(Debug, thiserror::Error)]
pub enum RecoverError {
    /// The directory is not there.
    #[error("{0}: no such run directory")]
    NoRun(PathBuf),
    /// A live truthcart process is recording into the run.
    #[error("{dir}: being recorded by the running truthcart process {pid}: not touched")]
    InUse {
        /// The run directory.
        dir: PathBuf,
        /// The recording process.
        pid: u32,
    },
    /// lidar.pcap could not be repaired.
    #[error(transparent)]
    Pcap(#[from] pcap_tail::PcapTailError),
    /// The frame store could not be recovered.
    #[error(transparent)]
    FrameStore(#[from] frame_store::FrameStoreError),
    /// The events log or the marker could not be handled.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The operating system's reason.
        #[source]
        source: io::Error,
    },
}

/// Repairs a run directory left by a crash: cuts lidar.pcap after its last whole record,
/// recovers the frame store (cut torn tail, rebuild index), cuts a torn last line off the
/// events log, logs a `recovered` event into it and removes the marker. A whole run is left
/// as it is (apart from the event, when it carried the marker). A run whose marker names a
/// live truthcart process is refused ([`live_owner`]).
pub fn recover_run(dir: &Path) -> Result<RunRecovery, RecoverError> {
    if !dir.is_dir() {
        return Err(RecoverError::NoRun(dir.to_owned()));
    }
    if let Some(pid) = live_owner(dir) {
        return Err(RecoverError::InUse {
            dir: dir.to_owned(),
            pid,
        });
    }
    let run = RunDir::new(dir);
    let was_unclean = run.recording_marker().exists();
    let pcap = run.lidar_pcap();
    let lidar = pcap
        .exists()
        .then(|| pcap_tail::repair(&pcap))
        .transpose()?;
    let camera_dir = run.camera_dir();
    let camera = if camera_dir.join(frame_store::DATA_FILE).exists() {
        let report = frame_store::recover(&camera_dir)?;
        Some(FrameStoreRepair {
            frames: report.frames,
            bytes_kept: report.bytes_kept,
            bytes_cut: report.bytes_truncated,
            index_rebuilt: report.index_rebuilt,
        })
    } else {
        None
    };
    let events_path = run.events_jsonl();
    let io_err = |path: &Path| {
        let path = path.to_owned();
        move |source| RecoverError::Io { path, source }
    };
    let events_bytes_cut = if events_path.exists() {
        events::trim_torn_line(&events_path).map_err(io_err(&events_path))?
    } else {
        0
    };
    let recovery = RunRecovery {
        dir: dir.to_owned(),
        was_unclean,
        lidar,
        camera,
        events_bytes_cut,
    };
    if was_unclean || !recovery.was_whole() {
        let log = EventLog::open(&events_path).map_err(io_err(&events_path))?;
        let fields = serde_json::to_value(&recovery).unwrap_or(serde_json::Value::Null);
        // A failed event write is logged by EventLog; the repair itself is what matters.
        let _ = log.log("recovered", fields);
        log.sync().map_err(io_err(&events_path))?;
    }
    close_run_dir(dir).map_err(io_err(dir))?;
    Ok(recovery)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn run_names_are_utc_times() {
        assert_eq!(run_name(0), "1970-01-01T00-00-00Z");
        // 2026-01-01T00:00:00Z
        assert_eq!(run_name(1_767_225_600_000_000_000), "2026-01-01T00-00-00Z");
        // 2024-02-29T23:59:59.9Z (a leap day)
        assert_eq!(run_name(1_709_251_199_900_000_000), "2024-02-29T23-59-59Z");
    }

    #[test]
    fn runs_of_the_same_second_get_suffixes_and_markers() {
        let root = tempfile::tempdir().expect("tempdir");
        let a = create_run_dir(root.path(), 0).expect("first");
        let b = create_run_dir(root.path(), 0).expect("second");
        assert!(a.ends_with("1970-01-01T00-00-00Z"));
        assert!(b.ends_with("1970-01-01T00-00-00Z-1"));
        assert_eq!(unclean_runs(root.path()).expect("scan"), vec![a.clone(), b]);
        close_run_dir(&a).expect("close");
        assert_eq!(unclean_runs(root.path()).expect("scan").len(), 1);
    }

    #[test]
    fn recovering_a_crashed_run_cuts_and_logs() {
        let root = tempfile::tempdir().expect("tempdir");
        let dir = create_run_dir(root.path(), 0).expect("run");
        let run = RunDir::new(&dir);
        let mut w = hal::pcap::PcapWriter::create(
            run.lidar_pcap(),
            hal::pcap::PcapWriterOptions::default(),
        )
        .expect("pcap");
        for i in 0..3u64 {
            w.write_payload(i, &[7; 1206]).expect("write");
        }
        w.sync().expect("sync");
        drop(w);
        let f = fs::OpenOptions::new()
            .append(true)
            .open(run.lidar_pcap())
            .expect("open");
        f.set_len(24 + 2 * 1264 + 500).expect("cut");
        // The marker names this (live) process: the run is in use and left alone.
        assert!(matches!(recover_run(&dir), Err(RecoverError::InUse { .. })));
        fs::write(run.recording_marker(), "pid 4294967295\n").expect("dead owner");
        let r = recover_run(&dir).expect("recover");
        assert!(r.was_unclean);
        assert_eq!(r.lidar.map(|l| (l.records, l.bytes_cut)), Some((2, 500)));
        assert!(!run.recording_marker().exists());
        let events = fs::read_to_string(run.events_jsonl()).expect("events");
        let first: serde_json::Value =
            serde_json::from_str(events.lines().next().unwrap_or("")).expect("json line");
        assert_eq!(first["event"], "recovered", "{events}");
        assert!(recover_run(&root.path().join("nope")).is_err());
    }
}
