//! `[recording]`: where and how the run's raw data is written. (Fusion writes the geo-tagged
//! database into the run's own directory, `RUN_DIR/fusion.sqlite`, beside what it was made from.)

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::checks::Checks;

/// `[recording]`: the raw recording of every packet and frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RecordingConfig {
    /// Directory that receives one subdirectory per run.
    pub directory: PathBuf,
    /// Recorded files are fsync'ed at least this often, milliseconds.
    pub fsync_interval_ms: u64,
    /// Recording refuses to start, and stops cleanly, below this much free space, bytes.
    pub min_free_bytes: u64,
    /// Size of each recorded stream's write buffer (the pcap writer's and the camera frame
    /// store's), bytes: a write reaches the kernel when the buffer is full, at a flush, or at
    /// the fsync interval.
    pub write_buffer_bytes: u64,
}

impl Default for RecordingConfig {
    fn default() -> Self {
        RecordingConfig {
            directory: PathBuf::from("/var/lib/truthcart/runs"),
            fsync_interval_ms: 1000,
            min_free_bytes: 10 * 1024 * 1024 * 1024,
            write_buffer_bytes: 1024 * 1024,
        }
    }
}

impl RecordingConfig {
    pub(crate) fn check(&self, c: &mut Checks) {
        check_dir(c, "recording.directory", &self.directory);
        c.range(
            "recording.fsync_interval_ms",
            self.fsync_interval_ms,
            1,
            600_000,
        );
        c.range(
            "recording.write_buffer_bytes",
            self.write_buffer_bytes,
            4096,
            256 * 1024 * 1024,
        );
    }
}

fn check_dir(c: &mut Checks, key: &str, dir: &std::path::Path) {
    if dir.as_os_str().is_empty() {
        c.invalid(key, "\"\"", "must name a directory", &[]);
    }
}
