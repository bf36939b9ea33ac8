//! `[ipc]`: the iceoryx2 services between acquisition and fusion, and the control socket.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use crate::checks::{quoted, Checks};

/// `[ipc]`: service names and the limits the shared-memory ports are built with.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct IpcConfig {
    /// First component of every service name (`truthcart/lidar/packets`).
    pub service_prefix: String,
    /// Subscribers allowed per service.
    pub max_subscribers: u32,
    /// LIDAR packets a subscriber may fall behind before the oldest are dropped.
    pub lidar_buffer_packets: u32,
    /// Most LIDAR datagrams in one published batch (a batch is sent at the end of every
    /// drain burst, never held back to fill up: this only caps the sample size).
    pub lidar_batch_packets: u32,
    /// Camera frames a subscriber may fall behind before the oldest are dropped.
    pub camera_buffer_frames: u32,
    /// Largest camera frame sample, bytes (memory is reserved for the worst case).
    pub max_frame_bytes: u64,
    /// Longest a subscriber waits for data before checking its publisher is alive, ms.
    pub wait_deadline_ms: u64,
    /// Unix socket of the control CLI.
    pub control_socket: PathBuf,
}

impl Default for IpcConfig {
    fn default() -> Self {
        IpcConfig {
            service_prefix: "truthcart".to_owned(),
            max_subscribers: 4,
            lidar_buffer_packets: 4096,
            lidar_batch_packets: 4,
            camera_buffer_frames: 8,
            max_frame_bytes: 16 * 1024 * 1024,
            wait_deadline_ms: 1000,
            control_socket: PathBuf::from("/run/truthcart/control.sock"),
        }
    }
}

impl IpcConfig {
    /// The full service name for a topic: `service("lidar/packets")` = `truthcart/lidar/packets`.
    pub fn service(&self, topic: &str) -> String {
        format!("{}/{}", self.service_prefix, topic)
    }

    pub(crate) fn check(&self, c: &mut Checks) {
        let p = &self.service_prefix;
        let ok = !p.is_empty()
            && !p.starts_with('/')
            && !p.ends_with('/')
            && !p.contains("//")
            && p.chars()
                .all(|ch| ch.is_ascii_alphanumeric() || matches!(ch, '_' | '-' | '/' | '.'));
        if !ok {
            c.invalid(
                "ipc.service_prefix",
                quoted(p),
                "must be non-empty ASCII letters, digits, '_', '-', '.', and inner '/'",
                &[],
            );
        }
        c.range("ipc.max_subscribers", self.max_subscribers, 1, 64);
        c.range(
            "ipc.lidar_buffer_packets",
            self.lidar_buffer_packets,
            16,
            1_000_000,
        );
        c.range("ipc.lidar_batch_packets", self.lidar_batch_packets, 1, 256);
        c.range(
            "ipc.camera_buffer_frames",
            self.camera_buffer_frames,
            1,
            256,
        );
        c.range(
            "ipc.max_frame_bytes",
            self.max_frame_bytes,
            1024 * 1024,
            256 * 1024 * 1024,
        );
        c.range("ipc.wait_deadline_ms", self.wait_deadline_ms, 1, 60_000);
        if self.control_socket.as_os_str().is_empty() {
            c.invalid("ipc.control_socket", "\"\"", "must name a socket path", &[]);
        }
    }
}
