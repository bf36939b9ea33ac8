//! A source of raw LIDAR UDP payloads.

use std::net::SocketAddr;

/// What a source knows about one received datagram besides its bytes.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct LidarPacketMeta {
    /// Payload length in bytes (the datagram may be malformed: validation is the caller's).
    pub len: usize,
    /// Arrival time on the host timeline (CLOCK_MONOTONIC ns for live sockets, the capture's
    /// own timestamp for replays).
    pub t_host_ns: u64,
    /// Sender address, when the source has one.
    pub source: Option<SocketAddr>,
    /// Destination UDP port (2368 data, 8308 position on Velodyne units).
    pub dst_port: u16,
}

/// A source of Velodyne UDP payloads: a live socket, a pcap replay, or the simulator.
///
/// The caller owns the buffer so that the receive hot path never allocates.
pub trait LidarSource {
    /// The backend's own error type.
    type Error: std::error::Error + Send + Sync + 'static;

    /// Writes the next datagram's payload into `buf` (truncated to `buf.len()`; `meta.len`
    /// still tells the real length) and returns its metadata, or `Ok(None)` at the end of a
    /// finite stream.
    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, Self::Error>;
}
