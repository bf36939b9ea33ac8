//! The on-cart acquisition runtime: receive, timestamp, record and publish sensor data.
//!
//! - [`lidar`]: the LIDAR receive path: the Velodyne's UDP data packets received on a
//!   dedicated thread with kernel receive stamps and kernel drop counts, put into a lock-free
//!   ring of preallocated slots, validated and counted by the consumer.
//! - [`camera`]: the camera thread over the configured backend (libdc1394, simulator,
//!   replay), sequence gaps counted.
//! - [`recorder`]: run directories (lidar.pcap, the camera frame store, run.toml,
//!   events.jsonl), written crash-safe, and their recovery after a crash.
//! - [`control`]: the control socket's protocol (newline-delimited JSON), server and client.
//! - [`ipc`]: zero-copy publishing over iceoryx2 (LIDAR packet batches, camera frames, the
//!   sensor clock models, the daemon status) and the subscribers fusion uses.
//! - [`daemon`]: `truthcart acquire`: all of it together, with signals and systemd
//!   notifications ([`notify`]).
//! - [`replay`]: `truthcart replay`: a recorded run streamed back through the daemon.
//!
//! Every stamp is on one host timeline, CLOCK_MONOTONIC nanoseconds ([`clock`]), except pcap
//! record times, which are the kernel's CLOCK_REALTIME receive stamps (what pcap readers
//! expect); the offset between the two is in each run's start event. Each sensor's own clock
//! is mapped onto it by a [`hal::clock_model`] fitted in the thread that receives the sensor,
//! published and recorded.

pub mod camera;
pub mod clock;
pub mod control;
pub mod daemon;
pub mod ipc;
pub mod lidar;
pub mod notify;
pub mod recorder;
pub mod replay;
