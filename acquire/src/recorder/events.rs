//! The run's events log, `events.jsonl`: one JSON object per line, appended as things happen.
//!
//! Every object has `event` (its kind), `t_unix_ns` (CLOCK_REALTIME, ns since the epoch) and
//! `t_host_ns` (the host timeline, CLOCK_MONOTONIC ns), then the kind's own fields. Kinds:
//! `start`, `stop`, `recovered` (this run was repaired after a crash), `recovered_previous`
//! (a crashed run found at start and repaired), `lidar_drops`, `camera_gap`, `camera_error`,
//! `camera_dead`, `disk_full`, `disk_low`, `write_error`, `clock_model` (a sensor clock
//! model: `sensor` "lidar" or "camera", `reason` "refit" when it moved notably or "periodic"
//! at least every [`CLOCK_EVENT_INTERVAL`] while recording, `model` the
//! [`hal::clock_model::ClockModel`]); the `stop` event carries the final models under
//! `clock` (`lidar`, `camera`: a model or null).
//!
//! Each line is written with one `write` on a file opened for appending, so a crash leaves at
//! most a torn last line ([`trim_torn_line`] removes it). Events are rare (a few per second at
//! worst): the file is unbuffered, and synced with the run's once-a-second sync.

use std::fs::{File, OpenOptions};
use std::io::{self, Write};
use std::path::{Path, PathBuf};
use std::sync::Mutex;

use serde_json::{Map, Value};

use hal::host_clock::{monotonic_ns, realtime_ns};

/// While recording, each sensor's clock model is logged at least this often.
pub const CLOCK_EVENT_INTERVAL: std::time::Duration = std::time::Duration::from_secs(10);

/// Disk space reserved for the log when it is opened (`fallocate` with `KEEP_SIZE`: blocks
/// allocated past the end, the file's length unchanged), so that the `disk_full` and `stop`
/// events still reach the disk when the recording filled it: about 200 events.
pub const RESERVED_BYTES: i64 = 64 * 1024;

/// Reserves [`RESERVED_BYTES`] for `file`; a file system without `fallocate` just does not
/// get the reservation.
fn reserve(file: &File) {
    use std::os::fd::AsRawFd;
    // SAFETY: fallocate on an open descriptor we own, with a plain range; it touches no
    // memory of ours.
    let r = unsafe {
        libc::fallocate(
            file.as_raw_fd(),
            libc::FALLOC_FL_KEEP_SIZE,
            0,
            RESERVED_BYTES,
        )
    };
    if r != 0 {
        log::debug!(
            "events log: no space reserved: {}",
            io::Error::last_os_error()
        );
    }
}

/// The append-only events log of one run, shared by the threads that record it.
#[derive(Debug)]
pub struct EventLog {
    path: PathBuf,
    file: Mutex<File>,
}

impl EventLog {
    /// Opens (creating if needed) the log at `path` for appending, and reserves
    /// [`RESERVED_BYTES`] of disk for it.
    pub fn open(path: &Path) -> io::Result<EventLog> {
        let file = OpenOptions::new().create(true).append(true).open(path)?;
        reserve(&file);
        Ok(EventLog {
            path: path.to_owned(),
            file: Mutex::new(file),
        })
    }

    /// The log file.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends one event of kind `event` with `fields` (a JSON object; anything else is
    /// stored under `"detail"`). A failure (a full disk) is logged and returned; callers
    /// recording data go on, since the data matter more than their diary.
    pub fn log(&self, event: &str, fields: Value) -> io::Result<()> {
        let line = event_line(event, fields, realtime_ns(), monotonic_ns());
        let mut file = self
            .file
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        let result = file.write_all(line.as_bytes());
        if let Err(e) = &result {
            log::warn!("{}: cannot log event {event}: {e}", self.path.display());
        }
        result
    }

    /// Makes every event logged so far durable.
    pub fn sync(&self) -> io::Result<()> {
        let file = self
            .file
            .lock()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        file.sync_data()
    }
}

/// One event as its JSON line (with the newline).
pub fn event_line(event: &str, fields: Value, t_unix_ns: u64, t_host_ns: u64) -> String {
    let mut object = Map::new();
    object.insert("event".to_owned(), Value::from(event));
    object.insert("t_unix_ns".to_owned(), Value::from(t_unix_ns));
    object.insert("t_host_ns".to_owned(), Value::from(t_host_ns));
    match fields {
        Value::Object(map) => object.extend(map),
        Value::Null => {}
        other => {
            object.insert("detail".to_owned(), other);
        }
    }
    let mut line = Value::Object(object).to_string();
    line.push('\n');
    line
}

/// Cuts a torn last line (no newline: the recorder died mid-write) off an events log.
/// Returns the bytes cut.
pub fn trim_torn_line(path: &Path) -> io::Result<u64> {
    let bytes = std::fs::read(path)?;
    let keep = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let cut = (bytes.len() - keep) as u64;
    if cut > 0 {
        let file = OpenOptions::new().write(true).open(path)?;
        file.set_len(keep as u64)?;
        file.sync_all()?;
    }
    Ok(cut)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lines_are_objects_with_the_common_fields_first() {
        let line = event_line("stop", serde_json::json!({"packets": 3}), 5, 7);
        assert!(line.ends_with('\n') && line.matches('\n').count() == 1);
        let v: Value = serde_json::from_str(&line).expect("json");
        assert_eq!(
            v,
            serde_json::json!({"event": "stop", "t_unix_ns": 5, "t_host_ns": 7, "packets": 3})
        );
    }

    #[test]
    fn a_torn_last_line_is_cut() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = hal::record::RunDir::new(dir.path()).events_jsonl();
        let log = EventLog::open(&path).expect("open");
        log.log("start", Value::Null).expect("log");
        drop(log);
        let whole = std::fs::metadata(&path).expect("meta").len();
        let mut f = OpenOptions::new().append(true).open(&path).expect("open");
        f.write_all(b"{\"event\":\"sto").expect("write");
        assert_eq!(trim_torn_line(&path).expect("trim"), 13);
        assert_eq!(std::fs::metadata(&path).expect("meta").len(), whole);
    }
}
