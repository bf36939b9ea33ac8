//! The on-cart acquisition daemon: receive, timestamp, record and publish sensor data.
//!
//! - [`lidar`]: the LIDAR receive path: the Velodyne's UDP data packets received on a
//!   dedicated thread with kernel receive stamps and kernel drop counts, put into a lock-free
//!   ring of preallocated slots, validated and counted by the consumer.
//! - [`camera`]: the camera thread over the configured backend (libdc1394, replay, and the
//!   simulator when built with the `simulator` feature), sequence gaps counted.
//! - [`recorder`]: run directories (lidar.pcap, the camera frame store, run.toml,
//!   events.jsonl; the layout is [`hal::record::RunDir`]), written crash-safe, and their
//!   recovery after a crash.
//! - [`control`]: the control socket's server and its peer check (the protocol and the client
//!   are the contract's, [`contract::control`]).
//! - [`publish`]: the daemon's side of the iceoryx2 contract ([`contract`]): LIDAR packet batches,
//!   camera frames, the sensor clock models and the daemon status, zero-copy.
//! - [`daemon`]: `truthcart acquire`: all of it together, with signals and systemd
//!   notifications ([`notify`]).
//! - [`replay`]: `truthcart replay`: a recorded run streamed back through the daemon.
//!
//! Every stamp the daemon publishes is on the host timeline, CLOCK_MONOTONIC nanoseconds
//! ([`hal::host_clock`]). A recording puts its stamps on the run's one timeline: the
//! monotonic stamp plus the `CLOCK_REALTIME - CLOCK_MONOTONIC` offset sampled when the run
//! started (recorded in its start event), so pcap record times read as wall-clock dates in
//! Wireshark yet never jump if the wall clock is stepped mid-run. Each sensor's own clock is
//! mapped onto the host timeline by a [`hal::clock_model`] fitted in the thread that receives
//! the sensor, published and recorded.

pub mod camera;
pub mod control;
pub mod daemon;
pub mod lidar;
pub mod notify;
pub mod publish;
pub mod recorder;
pub mod replay;
