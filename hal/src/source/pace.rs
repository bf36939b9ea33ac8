//! Sources paced on their own clock: any [`LidarSource`] sent as real UDP datagrams at the
//! times its packets carry, as the sensor would put them on the wire ([`stream_lidar`]), and
//! any [`CameraSource`] delivering each frame when it is due ([`PacedCamera`]).
//!
//! This is what a replay of a recorded run sends (`truthcart replay`), and how tests feed
//! the live acquisition runtime synthetic packets (`truthcart sim stream`). Pacing follows each packet's
//! `t_host_ns` relative to the first, divided by the speed factor; a sender that falls behind
//! (a descheduled thread) sends the late packets at once rather than drift, so the stream's
//! average rate stays the sensor's.

use std::net::{SocketAddr, UdpSocket};
use std::time::{Duration, Instant};

use socket2::{Domain, Protocol, Socket, Type};

use super::{CameraFrameMeta, CameraSource, LidarSource};
use crate::host_clock::monotonic_ns;

/// Sleeping is coarse (the kernel's default timer slack alone lets a sleep end 50 us late);
/// the last stretch before a packet is due is spun, so packets leave within a few
/// microseconds of their time. The sending thread asks for 1 us of timer slack
/// ([`tighten_timer_slack`]), so the spin can be short: at the HDL-64E's 288 us packet period
/// a 200 us spin kept a core 70 % busy at 1x, 50 us keeps it under a fifth.
const SPIN_BEFORE_DUE: Duration = Duration::from_micros(50);
/// Timer slack the sending thread asks for, ns.
const TIMER_SLACK_NS: libc::c_ulong = 1_000;

/// Largest datagram forwarded: Velodyne data and position packets are 1206 and 512 bytes.
const MAX_DATAGRAM: usize = 2048;

/// How to send.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamConfig {
    /// Where the datagrams go (the acquisition daemon's bind address).
    pub destination: SocketAddr,
    /// Playback speed: 1.0 = the source's own pacing, 4.0 = four times as fast; `None` sends
    /// as fast as the socket takes them.
    pub speed: Option<f64>,
    /// Stop after this many packets (`None`: the whole source).
    pub max_packets: Option<u64>,
}

/// What a stream sent.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct StreamStats {
    /// Datagrams sent.
    pub packets: u64,
    /// Payload bytes sent.
    pub bytes: u64,
    /// Datagrams the source reported longer than 2048 bytes, sent truncated.
    pub truncated: u64,
    /// Wall-clock time from the first to the last send.
    pub wall_s: f64,
    /// Source time covered (last packet's time minus the first's).
    pub source_s: f64,
    /// The latest any packet left after its due time, seconds.
    pub max_lateness_s: f64,
    /// Sends the destination refused (ICMP port unreachable: nothing listening yet). A
    /// sensor keeps sending whether anyone listens, and so does the stream.
    pub refused: u64,
}

/// Why a stream stopped early.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// The socket could not be created or configured.
    #[error("UDP socket for {destination}")]
    Socket {
        /// The destination.
        destination: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// A send failed (no route, the destination refused with ICMP, ...).
    #[error("sending packet {packet} to {destination}")]
    Send {
        /// Packets sent before this one.
        packet: u64,
        /// The destination.
        destination: SocketAddr,
        /// The OS error.
        source: std::io::Error,
    },
    /// The source failed.
    #[error("packet source after {packets} packets")]
    Source {
        /// Packets sent before the failure.
        packets: u64,
        /// The source's error.
        source: Box<dyn std::error::Error + Send + Sync>,
    },
    /// The speed factor is not a positive finite number.
    #[error("speed {0} is not a positive finite factor")]
    BadSpeed(f64),
}

/// A UDP socket for sending to `destination`, with a send buffer large enough to absorb a
/// burst of late packets (the kernel caps it at `net.core.wmem_max`).
fn sender_socket(destination: SocketAddr) -> Result<UdpSocket, StreamError> {
    let err = |source| StreamError::Socket {
        destination,
        source,
    };
    let socket = Socket::new(
        Domain::for_address(destination),
        Type::DGRAM,
        Some(Protocol::UDP),
    )
    .map_err(err)?;
    socket.set_send_buffer_size(4 << 20).map_err(err)?;
    if destination.ip().is_multicast() || destination.ip().is_unspecified() {
        return Err(err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            "destination must be a unicast or broadcast address",
        )));
    }
    socket.set_broadcast(true).map_err(err)?;
    socket.connect(&destination.into()).map_err(err)?;
    Ok(socket.into())
}

/// A shared time base for paced streams: recording host time `origin_ns` happens at `start`
/// on this machine, and the recording plays `speed` times as fast. A LIDAR stream and a
/// camera source paced by the same clock stay aligned as they were recorded.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StreamClock {
    /// The recording's host time that plays at `start`, ns.
    pub origin_ns: u64,
    /// When `origin_ns` plays.
    pub start: Instant,
    /// Playback speed factor (> 0).
    pub speed: f64,
}

impl StreamClock {
    /// When recording time `t_ns` plays (times before the origin play at the start).
    pub fn due(&self, t_ns: u64) -> Instant {
        let offset_s = t_ns.saturating_sub(self.origin_ns) as f64 * 1e-9 / self.speed;
        self.start + Duration::from_secs_f64(offset_s)
    }
}

/// Sends every packet of `source` to `config.destination`, paced by the packets' own times
/// (the first packet is sent at once).
pub fn stream_lidar<S: LidarSource>(
    source: &mut S,
    config: &StreamConfig,
) -> Result<StreamStats, StreamError> {
    stream_lidar_with_clock(source, config, None)
}

/// [`stream_lidar`] on a given clock (its `speed` wins over `config.speed`), so that other
/// streams of the same recording (a [`PacedCamera`]) play aligned with it.
pub fn stream_lidar_with_clock<S: LidarSource>(
    source: &mut S,
    config: &StreamConfig,
    clock: Option<StreamClock>,
) -> Result<StreamStats, StreamError> {
    if let Some(speed) = config.speed {
        if !(speed.is_finite() && speed > 0.0) {
            return Err(StreamError::BadSpeed(speed));
        }
    }
    let socket = sender_socket(config.destination)?;
    if config.speed.is_some() {
        tighten_timer_slack();
    }
    let mut buf = [0u8; MAX_DATAGRAM];
    let mut stats = StreamStats::default();
    let mut first: Option<(u64, Instant)> = None;
    while config.max_packets.is_none_or(|max| stats.packets < max) {
        let meta = match source.next_packet(&mut buf) {
            Ok(Some(meta)) => meta,
            Ok(None) => break,
            Err(e) => {
                return Err(StreamError::Source {
                    packets: stats.packets,
                    source: Box::new(e),
                })
            }
        };
        let (t0_ns, start) = *first.get_or_insert((meta.t_host_ns, Instant::now()));
        let pacing = clock.or(config.speed.map(|speed| StreamClock {
            origin_ns: t0_ns,
            start,
            speed,
        }));
        if let Some(clock) = pacing {
            let due = clock.due(meta.t_host_ns);
            wait_until(due);
            let late = Instant::now().saturating_duration_since(due).as_secs_f64();
            stats.max_lateness_s = stats.max_lateness_s.max(late);
        }
        let len = meta.len.min(MAX_DATAGRAM);
        stats.truncated += u64::from(meta.len > MAX_DATAGRAM);
        // A refusal reports an earlier datagram's ICMP error and drops this send: count it
        // and send once more, so a receiver that starts late still gets this packet.
        let mut result = socket.send(&buf[..len]);
        if matches!(&result, Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused) {
            stats.refused += 1;
            result = socket.send(&buf[..len]);
        }
        match result {
            Ok(_) => {}
            Err(e) if e.kind() == std::io::ErrorKind::ConnectionRefused => stats.refused += 1,
            Err(source) => {
                return Err(StreamError::Send {
                    packet: stats.packets,
                    destination: config.destination,
                    source,
                })
            }
        }
        stats.packets += 1;
        stats.bytes += len as u64;
        stats.wall_s = start.elapsed().as_secs_f64();
        stats.source_s = meta.t_host_ns.saturating_sub(t0_ns) as f64 * 1e-9;
    }
    Ok(stats)
}

/// A camera source delivered at the pace its frames were recorded, on a [`StreamClock`]:
/// how a simulated or recorded camera feeds the live acquisition runtime through the same
/// [`CameraSource`] interface as the real camera, aligned with the LIDAR's UDP stream.
/// Like a live driver, it stamps each frame on delivery (CLOCK_MONOTONIC, the acquisition
/// host timeline); the frame's own cycle-time stamp and sequence id are untouched.
pub struct PacedCamera<S> {
    inner: S,
    clock: StreamClock,
}

impl<S: CameraSource> PacedCamera<S> {
    /// Paces `inner` by `clock`.
    pub fn new(inner: S, clock: StreamClock) -> PacedCamera<S> {
        PacedCamera { inner, clock }
    }

    /// The wrapped source.
    pub fn into_inner(self) -> S {
        self.inner
    }
}

impl<S: CameraSource> CameraSource for PacedCamera<S> {
    type Error = S::Error;

    fn max_frame_len(&self) -> usize {
        self.inner.max_frame_len()
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Self::Error> {
        let Some(mut meta) = self.inner.next_frame(buf)? else {
            return Ok(None);
        };
        wait_until(self.clock.due(meta.t_host_ns));
        meta.t_host_ns = monotonic_ns();
        Ok(Some(meta))
    }
}

/// Lets this thread's sleeps end within [`TIMER_SLACK_NS`] of their time instead of the
/// default 50 us (`PR_SET_TIMERSLACK`, this thread only). Failing only costs a longer spin's
/// worth of lateness, so it is logged, not returned.
fn tighten_timer_slack() {
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument and touches no memory.
    let r = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, TIMER_SLACK_NS, 0, 0, 0) };
    if r != 0 {
        log::debug!(
            "PR_SET_TIMERSLACK: {}: pacing keeps the default slack",
            std::io::Error::last_os_error()
        );
    }
}

/// Sleeps until shortly before `due`, then spins to it.
fn wait_until(due: Instant) {
    loop {
        let now = Instant::now();
        if now >= due {
            return;
        }
        let left = due - now;
        if left > SPIN_BEFORE_DUE {
            std::thread::sleep(left - SPIN_BEFORE_DUE);
        } else {
            std::hint::spin_loop();
        }
    }
}

#[cfg(test)]
mod tests {
    #[test]
    fn a_paced_camera_delivers_no_earlier_than_recorded_and_restamps() {
        use crate::source::camera::copy_frame;
        /// Four frames recorded 20 ms apart.
        struct Recorded(u64);
        impl CameraSource for Recorded {
            type Error = std::io::Error;
            fn max_frame_len(&self) -> usize {
                4
            }
            fn next_frame(
                &mut self,
                buf: &mut [u8],
            ) -> Result<Option<CameraFrameMeta>, Self::Error> {
                if self.0 == 4 {
                    return Ok(None);
                }
                self.0 += 1;
                copy_frame(&[self.0 as u8; 4], buf);
                Ok(Some(CameraFrameMeta {
                    len: 4,
                    t_host_ns: 5_000_000_000 + self.0 * 20_000_000,
                    cycle_time: None,
                    sequence: Some(self.0 as u32),
                    mode: crate::ladybug::Mode::Jpeg,
                    dropped: 0,
                }))
            }
        }
        let start = Instant::now();
        let clock = StreamClock {
            origin_ns: 5_000_000_000,
            start,
            speed: 2.0,
        };
        let mut cam = PacedCamera::new(Recorded(0), clock);
        let mut buf = [0u8; 4];
        let mut stamps = Vec::new();
        while let Some(meta) = cam.next_frame(&mut buf).expect("frame") {
            // Never before its time on the shared clock (frame k is due k * 10 ms in).
            let due = clock.due(5_000_000_000 + meta.sequence.unwrap() as u64 * 20_000_000);
            assert!(Instant::now() >= due);
            assert_eq!(buf, [meta.sequence.unwrap() as u8; 4]);
            stamps.push(meta.t_host_ns);
        }
        assert_eq!(stamps.len(), 4);
        assert!(
            stamps.windows(2).all(|w| w[1] > w[0]),
            "restamped on the monotonic clock"
        );
        assert!(start.elapsed() >= Duration::from_millis(40));
    }

    use super::*;
    use crate::velodyne::test_pattern::{TestPattern, TestPatternConfig};
    use crate::velodyne::Calibration;

    fn pattern(packets: u64) -> TestPattern {
        TestPattern::new(
            TestPatternConfig {
                packets: Some(packets),
                ..TestPatternConfig::default()
            },
            &Calibration::builtin_hdl64e_s2(),
        )
        .expect("pattern")
    }

    /// Every packet arrives, byte for byte and in order, on a loopback receiver.
    #[test]
    fn loopback_receiver_gets_every_packet_in_order() {
        // Room for the whole stream, so a busy test machine cannot make the kernel drop any.
        let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP)).expect("socket");
        socket.set_recv_buffer_size(4 << 20).expect("SO_RCVBUF");
        let addr: SocketAddr = "127.0.0.1:0".parse().expect("address");
        socket.bind(&addr.into()).expect("bind");
        let receiver: UdpSocket = socket.into();
        receiver
            .set_read_timeout(Some(Duration::from_secs(2)))
            .expect("timeout");
        let destination = receiver.local_addr().expect("addr");
        let sender = std::thread::spawn(move || {
            stream_lidar(
                &mut pattern(200),
                &StreamConfig {
                    destination,
                    speed: Some(4.0),
                    max_packets: None,
                },
            )
        });
        let mut expected = pattern(200);
        let mut buf = [0u8; 2048];
        for i in 0..200 {
            let n = receiver.recv(&mut buf).expect("a datagram within 2 s");
            let want = expected.next_bytes().expect("pattern packet");
            assert_eq!(&buf[..n], &want[..], "packet {i}");
        }
        let stats = sender.join().expect("sender thread").expect("stream");
        assert_eq!(stats.packets, 200);
        assert_eq!(stats.bytes, 200 * 1206);
        // 199 packet periods of 288 us at 4x: about 14 ms of pacing.
        assert!((stats.source_s - 199.0 * 288e-6).abs() < 1e-6, "{stats:?}");
        assert!(stats.wall_s >= stats.source_s / 4.0 * 0.99, "{stats:?}");
    }

    /// Nobody listening: the stream still runs to the end and counts the refusals.
    #[test]
    fn a_missing_receiver_is_counted_not_fatal() {
        let port = {
            let probe = UdpSocket::bind("127.0.0.1:0").expect("bind");
            probe.local_addr().expect("addr")
        };
        let stats = stream_lidar(
            &mut pattern(50),
            &StreamConfig {
                destination: port,
                speed: None,
                max_packets: None,
            },
        )
        .expect("stream");
        assert_eq!(stats.packets, 50);
        assert!(stats.refused > 0, "{stats:?}");
    }

    #[test]
    fn max_packets_and_bad_speed() {
        let receiver = UdpSocket::bind("127.0.0.1:0").expect("bind");
        let destination = receiver.local_addr().expect("addr");
        let stats = stream_lidar(
            &mut pattern(100),
            &StreamConfig {
                destination,
                speed: None,
                max_packets: Some(7),
            },
        )
        .expect("stream");
        assert_eq!(stats.packets, 7);
        let err = stream_lidar(
            &mut pattern(1),
            &StreamConfig {
                destination,
                speed: Some(0.0),
                max_packets: None,
            },
        )
        .expect_err("zero speed");
        assert!(matches!(err, StreamError::BadSpeed(_)));
    }
}
