//! The LIDAR receive path on loopback: real UDP datagrams from real sockets into
//! `acquire::lidar`, checked byte for byte and counter for counter.
//!
//! Every test binds its own ephemeral port on 127.0.0.1. Senders never run more than
//! `IN_FLIGHT` datagrams ahead of what the receive thread has read, so a busy test machine
//! cannot overflow the kernel buffer (except in the test that wants exactly that).

use std::net::{IpAddr, Ipv4Addr, SocketAddr, SocketAddrV4, UdpSocket};
use std::sync::Arc;
use std::time::{Duration, Instant};

use acquire::lidar::{
    LidarReceiveError, LidarReceiveSnapshot, LidarReceiver, LidarStats, PacketConsumer,
    ReceiverOptions,
};
use config::LidarConfig;
use contract::MAX_DATAGRAM_BYTES;
use hal::host_clock::{monotonic_ns, realtime_ns};
use hal::source::LidarSource;
use hal::source::{stream_lidar, StreamConfig};
use hal::velodyne::test_pattern::{TestPattern, TestPatternConfig};
use hal::velodyne::{Calibration, MalformedKind, Packet, PAYLOAD_LEN};

/// Datagrams a sender may have outstanding: 256 x ~2.3 KB of kernel memory, far below the
/// 8 MiB buffer the tests ask for.
const IN_FLIGHT: u64 = 256;
/// Longest any test waits for datagrams that should come.
const PATIENCE: Duration = Duration::from_secs(10);

const SENSOR_IP: Ipv4Addr = Ipv4Addr::new(127, 0, 0, 1);
const FOREIGN_IP: Ipv4Addr = Ipv4Addr::new(127, 0, 0, 2);

/// `[lidar]` for a receiver on an ephemeral loopback port with a large receive buffer
/// (rmem_max here is 4 MiB: the kernel grants that and reports 8 MiB).
fn loopback_config(sensor_address: Option<Ipv4Addr>) -> LidarConfig {
    LidarConfig {
        bind_address: IpAddr::V4(SENSOR_IP),
        port: 0,
        sensor_address: sensor_address.map(IpAddr::V4),
        receive_buffer_bytes: 8 << 20,
        ..LidarConfig::default()
    }
}

fn start(
    sensor_address: Option<Ipv4Addr>,
    options: ReceiverOptions,
) -> (LidarReceiver, PacketConsumer, SocketAddr) {
    let (receiver, consumer) =
        LidarReceiver::start_with(&loopback_config(sensor_address), &options).expect("start");
    let destination = SocketAddr::V4(receiver.local_address());
    (receiver, consumer, destination)
}

fn pattern(packets: u64, seed: u64) -> TestPattern {
    TestPattern::new(
        TestPatternConfig {
            packets: Some(packets),
            seed,
            ..TestPatternConfig::default()
        },
        &Calibration::builtin_hdl64e_s2(),
    )
    .expect("test pattern")
}

/// `n` distinct, valid HDL-64E S2 data packets (every one has its own timestamp).
fn valid_packets(n: u64, seed: u64) -> Vec<Vec<u8>> {
    let mut pattern = pattern(n, seed);
    std::iter::from_fn(|| pattern.next_bytes().map(|b| b.to_vec())).collect()
}

fn sender(ip: Ipv4Addr) -> UdpSocket {
    UdpSocket::bind(SocketAddrV4::new(ip, 0)).expect("sender socket")
}

/// Polls `done` until it holds or `PATIENCE` runs out.
fn wait_until(mut done: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + PATIENCE;
    while Instant::now() < deadline {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    done()
}

/// Sends datagrams with flow control against what the receive thread has read.
struct FlowSender {
    stats: Arc<LidarStats>,
    destination: SocketAddr,
    sent: u64,
}

impl FlowSender {
    fn new(stats: &Arc<LidarStats>, destination: SocketAddr) -> FlowSender {
        FlowSender {
            stats: stats.clone(),
            destination,
            sent: stats.datagrams(),
        }
    }

    fn send(&mut self, socket: &UdpSocket, bytes: &[u8]) {
        let stats = &self.stats;
        let sent = self.sent;
        assert!(
            wait_until(|| sent - (stats.datagrams() + stats.kernel_drops()) < IN_FLIGHT),
            "receiver stuck: {:?}",
            stats.snapshot()
        );
        socket.send_to(bytes, self.destination).expect("send");
        self.sent += 1;
    }

    /// Waits until the receive thread has read (or the kernel has dropped) everything sent.
    fn settle(&self) {
        let stats = &self.stats;
        assert!(
            wait_until(|| stats.datagrams() + stats.kernel_drops() >= self.sent),
            "sent {} but the receiver saw only {:?}",
            self.sent,
            stats.snapshot()
        );
    }
}

/// (a) Valid packets from a plain UDP sender arrive exactly, in order, with kernel stamps
/// that are close to now, and host stamps on the monotonic clock.
#[test]
fn valid_packets_arrive_in_order_with_kernel_stamps() {
    let (receiver, mut consumer, destination) = start(None, ReceiverOptions::default());
    let packets = valid_packets(2000, 1);
    let started_realtime = realtime_ns();
    let started_monotonic = monotonic_ns();
    let socket = sender(SENSOR_IP);
    let sender_address = socket.local_addr().expect("sender address");
    let send_thread = {
        let packets = packets.clone();
        let mut flow = FlowSender::new(receiver.stats(), destination);
        std::thread::spawn(move || {
            for p in &packets {
                flow.send(&socket, p);
            }
        })
    };

    let mut last_kernel_ns = 0;
    let mut last_host_ns = 0;
    let stats = receiver.stats().clone();
    for (i, want) in packets.iter().enumerate() {
        let got = consumer
            .pop_timeout(PATIENCE)
            .unwrap_or_else(|| panic!("packet {i} did not arrive: {:?}", stats.snapshot()));
        let now_monotonic = monotonic_ns();
        assert_eq!(got.payload(), &want[..], "packet {i}");
        assert_eq!(got.sequence(), i as u64);
        assert_eq!(
            got.kernel_drops(),
            0,
            "the kernel dropped packets before {i}"
        );
        assert_eq!(SocketAddr::V4(got.source()), sender_address);
        assert!(got.malformed().is_none() && !got.is_truncated());
        assert_eq!(
            got.packet().expect("valid").timestamp_us(),
            Packet::new_checked(&want[..])
                .expect("valid")
                .timestamp_us()
        );
        assert!(
            got.kernel_realtime_ns() >= last_kernel_ns,
            "kernel stamps go back at {i}"
        );
        assert!(
            got.t_host_ns() >= last_host_ns,
            "host stamps go back at {i}"
        );
        // The kernel stamped the datagram after the test started and before it was popped
        // (1 ms of slack for the offset's own uncertainty).
        assert!(got.kernel_realtime_ns() + 1_000_000 >= started_realtime);
        assert!(got.kernel_realtime_ns() <= realtime_ns() + 1_000_000);
        assert!(got.t_host_ns() + 1_000_000 >= started_monotonic);
        assert!(got.t_host_ns() <= now_monotonic + 1_000_000);
        last_kernel_ns = got.kernel_realtime_ns();
        last_host_ns = got.t_host_ns();
    }
    send_thread.join().expect("sender");
    assert!(consumer.pop().is_none());

    let s = receiver.stats().snapshot();
    assert_eq!(
        (s.datagrams, s.pushed, s.delivered, s.queued),
        (2000, 2000, 2000, 0)
    );
    assert_eq!(s.bytes, 2000 * PAYLOAD_LEN as u64);
    assert_eq!(
        (
            s.kernel_drops,
            s.ring_drops,
            s.foreign_source_drops,
            s.truncated
        ),
        (0, 0, 0, 0)
    );
    assert_eq!(
        (
            s.malformed_total,
            s.missing_kernel_stamps,
            s.control_truncated
        ),
        (0, 0, 0)
    );
    assert!((1..=2000).contains(&s.ring_high_water), "{s:?}");
    assert_eq!(s.last_kernel_realtime_ns, last_kernel_ns);
    assert_eq!(s.last_host_ns, last_host_ns);
    assert_eq!(
        s.clock_at_start.realtime_minus_monotonic_ns,
        s.realtime_minus_monotonic_ns
    );
    // 8 MiB asked; at least the 4 MiB rmem_max of these machines is granted.
    assert_eq!(s.setup.receive_buffer_requested_bytes, 8 << 20);
    assert!(
        s.setup.receive_buffer_granted_bytes >= 4 << 20,
        "{:?}",
        s.setup
    );
    assert_eq!(
        s.setup.receive_buffer_reported_bytes,
        2 * s.setup.receive_buffer_granted_bytes
    );
    receiver.stop().expect("stop");
}

/// The simulator's network side (`hal::source::pace`, what `truthcart sim stream` runs) into
/// the receiver, read back through the `LidarSource` trait, which ends when the receiver
/// stops.
#[test]
fn a_simulated_stream_reads_back_through_the_lidar_source_trait() {
    let (receiver, mut consumer, destination) = start(None, ReceiverOptions::default());
    // 1000 packets at 8x the sensor's pace: 36 ms, and all of them fit the kernel buffer
    // even if the receive thread were not scheduled at all meanwhile.
    let stream = std::thread::spawn(move || {
        stream_lidar(
            &mut pattern(1000, 7),
            &StreamConfig {
                destination,
                speed: Some(8.0),
                max_packets: None,
            },
        )
    });
    let mut expected = pattern(1000, 7);
    let mut buf = [0u8; 2048];
    let mut last_t_host_ns = 0;
    for i in 0..1000 {
        let meta = consumer
            .next_packet(&mut buf)
            .expect("infallible")
            .unwrap_or_else(|| panic!("stream ended at {i}"));
        let want = expected.next_bytes().expect("pattern");
        assert_eq!(meta.len, PAYLOAD_LEN);
        assert_eq!(&buf[..meta.len], &want[..], "packet {i}");
        assert_eq!(meta.dst_port, destination.port());
        assert_eq!(meta.source.map(|s| s.ip()), Some(IpAddr::V4(SENSOR_IP)));
        assert!(meta.t_host_ns >= last_t_host_ns);
        last_t_host_ns = meta.t_host_ns;
    }
    let sent = stream.join().expect("stream thread").expect("stream");
    assert_eq!(sent.packets, 1000);
    receiver.stop().expect("stop");
    assert_eq!(consumer.next_packet(&mut buf).expect("infallible"), None);
}

/// (b) Malformed datagrams, made by mutating valid packets, are delivered in order, flagged
/// with their kind, and counted by kind; one longer than a slot is cut and flagged.
#[test]
fn malformed_datagrams_are_delivered_flagged_and_counted_by_kind() {
    let (receiver, mut consumer, destination) = start(None, ReceiverOptions::default());
    let valid = valid_packets(9, 2);
    let mutate = |i: usize, f: &dyn Fn(&mut Packet<&mut [u8]>)| {
        let mut bytes = valid[i].clone();
        f(&mut Packet::new_unchecked(&mut bytes[..]));
        bytes
    };
    let mut long = valid[3].clone();
    long.extend_from_slice(&[0xAB; 10]);
    let mut jumbo = valid[7].clone();
    jumbo.resize(2000, 0x5A);
    let mut bad_block_id = valid[4].clone();
    bad_block_id[300..302].copy_from_slice(&[0xFF, 0xCC]);
    let cases: Vec<(Vec<u8>, Option<MalformedKind>)> = vec![
        (valid[0].clone(), None),
        (valid[1][..1000].to_vec(), Some(MalformedKind::Truncated)),
        (Vec::new(), Some(MalformedKind::Truncated)),
        (long, Some(MalformedKind::Oversized)),
        (bad_block_id, Some(MalformedKind::UnknownBlockId)),
        (
            mutate(5, &|p| p.set_azimuth_centideg(5, 36_000)),
            Some(MalformedKind::AzimuthOutOfRange),
        ),
        (
            mutate(6, &|p| p.set_timestamp_us(3_600_000_000)),
            Some(MalformedKind::TimestampOutOfRange),
        ),
        (jumbo.clone(), Some(MalformedKind::Oversized)),
        (valid[8].clone(), None),
    ];

    let socket = sender(SENSOR_IP);
    let mut flow = FlowSender::new(receiver.stats(), destination);
    for (bytes, _) in &cases {
        flow.send(&socket, bytes);
    }
    for (i, (sent, kind)) in cases.iter().enumerate() {
        let got = consumer.pop_timeout(PATIENCE).expect("delivered");
        assert_eq!(got.malformed(), *kind, "case {i}");
        assert_eq!(got.packet().is_ok(), kind.is_none(), "case {i}");
        assert_eq!(got.wire_len(), sent.len(), "case {i}");
        if sent.len() > MAX_DATAGRAM_BYTES {
            assert!(got.is_truncated());
            assert_eq!(got.payload(), &sent[..MAX_DATAGRAM_BYTES]);
        } else {
            assert!(!got.is_truncated());
            assert_eq!(got.payload(), &sent[..], "case {i}");
        }
    }

    let stats = receiver.stats();
    let count = |kind| stats.malformed(kind);
    assert_eq!(count(MalformedKind::Truncated), 2);
    assert_eq!(count(MalformedKind::Oversized), 2);
    assert_eq!(count(MalformedKind::UnknownBlockId), 1);
    assert_eq!(count(MalformedKind::AzimuthOutOfRange), 1);
    assert_eq!(count(MalformedKind::TimestampOutOfRange), 1);
    assert_eq!(count(MalformedKind::UnexpectedBank), 0);
    assert_eq!(count(MalformedKind::DualReturn), 0);
    let snapshot = stats.snapshot();
    assert_eq!(
        (
            snapshot.delivered,
            snapshot.malformed_total,
            snapshot.truncated
        ),
        (9, 7, 1)
    );
    let wire: usize = cases.iter().map(|(b, _)| b.len()).sum();
    assert_eq!(snapshot.bytes, wire as u64);

    // The snapshot is what `status --json` will print: every kind by name, zeros included.
    let json = serde_json::to_value(&snapshot).expect("json");
    assert_eq!(json["malformed"]["unknown_block_id"], 1);
    assert_eq!(json["malformed"]["dual_return"], 0);
    assert_eq!(
        json["malformed"].as_object().map(|m| m.len()),
        Some(MalformedKind::ALL.len())
    );
    let back: LidarReceiveSnapshot = serde_json::from_value(json).expect("parse back");
    assert_eq!(back, snapshot);
    receiver.stop().expect("stop");
}

/// (c) With a sensor address configured, datagrams from any other address are dropped and
/// counted; the sensor's arrive complete and in order, with no gap in their sequence.
#[test]
fn datagrams_from_a_foreign_source_are_dropped_and_counted() {
    let (receiver, mut consumer, destination) = start(Some(SENSOR_IP), ReceiverOptions::default());
    let sensor = sender(SENSOR_IP);
    let foreign = sender(FOREIGN_IP);
    let sensor_packets = valid_packets(300, 3);
    let foreign_packets = valid_packets(100, 4);
    let mut flow = FlowSender::new(receiver.stats(), destination);
    for (i, p) in sensor_packets.iter().enumerate() {
        if i % 3 == 1 {
            flow.send(&foreign, &foreign_packets[i / 3]);
        }
        flow.send(&sensor, p);
    }
    flow.settle();

    for (i, want) in sensor_packets.iter().enumerate() {
        let got = consumer.pop_timeout(PATIENCE).expect("sensor packet");
        assert_eq!(got.payload(), &want[..], "sensor packet {i}");
        assert_eq!(
            got.source(),
            match sensor.local_addr() {
                Ok(SocketAddr::V4(a)) => a,
                other => panic!("sensor address {other:?}"),
            }
        );
        assert_eq!(got.sequence(), i as u64);
    }
    assert!(consumer.pop().is_none(), "a foreign datagram got through");
    let s = receiver.stats().snapshot();
    assert_eq!(s.setup.sensor_address, Some(SENSOR_IP));
    assert_eq!((s.datagrams, s.foreign_source_drops), (400, 100));
    assert_eq!((s.pushed, s.delivered, s.ring_drops), (300, 300, 0));
    receiver.stop().expect("stop");
}

/// (d) A consumer that does not pop fills the ring; every datagram after that is counted as
/// a ring drop, exactly: sent = delivered + ring drops + kernel drops.
#[test]
fn a_full_ring_counts_every_drop_exactly() {
    let options = ReceiverOptions {
        ring_slots: 64,
        ..ReceiverOptions::default()
    };
    let (receiver, mut consumer, destination) = start(None, options);
    let packets = valid_packets(510, 5);
    let socket = sender(SENSOR_IP);
    let mut flow = FlowSender::new(receiver.stats(), destination);
    for p in &packets[..500] {
        flow.send(&socket, p);
    }
    flow.settle();
    let stats = receiver.stats().clone();
    assert_eq!(consumer.len(), 64);
    assert_eq!((stats.pushed(), stats.ring_high_water()), (64, 64));
    assert_eq!(stats.ring_drops() + stats.kernel_drops(), 500 - 64);

    // The ring kept the first 64: a full ring drops what comes, never what it holds.
    for (i, want) in packets[..64].iter().enumerate() {
        let got = consumer.pop().expect("queued");
        assert_eq!(got.payload(), &want[..]);
        assert_eq!(got.sequence(), i as u64);
    }
    assert!(consumer.pop().is_none());

    // Room again: the next packets arrive, their sequence numbers showing the gap.
    for p in &packets[500..] {
        flow.send(&socket, p);
    }
    for (i, want) in packets[500..].iter().enumerate() {
        let got = consumer.pop_timeout(PATIENCE).expect("after the gap");
        assert_eq!(got.payload(), &want[..]);
        assert_eq!(got.sequence() + got.kernel_drops(), 500 + i as u64);
    }
    flow.settle();
    let s = stats.snapshot();
    assert_eq!(s.delivered, 74);
    assert_eq!(s.delivered + s.ring_drops + s.kernel_drops, 510, "{s:?}");
    receiver.stop().expect("stop");
}

/// The kernel's own drops (a receive buffer too small for a burst) are read from
/// SO_RXQ_OVFL and counted exactly: sent = delivered + kernel drops, and each delivered slot
/// says how many were lost before it.
#[test]
fn kernel_drops_are_read_from_the_socket_and_counted_exactly() {
    let mut config = loopback_config(None);
    // The kernel's minimum (about two packets): bursts overflow it for certain.
    config.receive_buffer_bytes = 4096;
    let (receiver, mut consumer) =
        LidarReceiver::start_with(&config, &ReceiverOptions::default()).expect("start");
    let destination = SocketAddr::V4(receiver.local_address());
    let stats = receiver.stats().clone();
    let socket = sender(SENSOR_IP);
    let packet = valid_packets(1, 6).remove(0);
    let mut sent = 0u64;
    let mut delivered = 0;
    let mut last_drops = 0;
    let mut bursts = 0;
    while stats.kernel_drops() == 0 && bursts < 100 {
        for _ in 0..256 {
            socket.send_to(&packet, destination).expect("send");
            sent += 1;
        }
        bursts += 1;
        // One more, alone, once the burst is read: it carries the drop counter of the burst.
        wait_until(|| reader_caught_up(&stats, sent));
        socket.send_to(&packet, destination).expect("send");
        sent += 1;
        assert!(
            wait_until(|| stats.datagrams() + stats.kernel_drops() >= sent),
            "sent {sent}, receiver: {:?}",
            stats.snapshot()
        );
        while let Some(got) = consumer.pop() {
            assert_eq!(
                got.sequence(),
                delivered,
                "kernel drops leave no sequence gap"
            );
            assert!(got.kernel_drops() >= last_drops);
            last_drops = got.kernel_drops();
            delivered += 1;
        }
    }
    assert!(
        stats.kernel_drops() > 0,
        "{bursts} bursts of 256 into a two-packet buffer and no kernel drop: {:?}",
        stats.snapshot()
    );
    let s = stats.snapshot();
    assert_eq!(last_drops, s.kernel_drops);
    assert_eq!(u64::from(s.kernel_drop_counter), s.kernel_drops);
    assert_eq!(delivered + s.kernel_drops, sent, "{s:?}");
    assert_eq!(s.ring_drops, 0);
    receiver.stop().expect("stop");
}

/// True once the receive thread has read everything sent, or read nothing for 5 ms (the
/// rest of the burst was dropped by the kernel).
fn reader_caught_up(stats: &LidarStats, sent: u64) -> bool {
    let before = stats.datagrams() + stats.kernel_drops();
    std::thread::sleep(Duration::from_millis(5));
    let after = stats.datagrams() + stats.kernel_drops();
    after >= sent || after == before
}

/// (e) stop() returns within about one read timeout, idle or under traffic, closes the
/// socket, and leaves the consumer to drain what is queued.
#[test]
fn stop_returns_promptly_idle_and_under_traffic() {
    let (receiver, _consumer, destination) = start(None, ReceiverOptions::default());
    std::thread::sleep(Duration::from_millis(50));
    let t = Instant::now();
    receiver.stop().expect("stop");
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "idle stop took {:?}",
        t.elapsed()
    );
    // The socket is closed: a socket without SO_REUSEADDR can bind the port again.
    UdpSocket::bind(destination).expect("port free after stop");

    let (receiver, mut consumer, destination) = start(None, ReceiverOptions::default());
    let running = Arc::new(std::sync::atomic::AtomicBool::new(true));
    let traffic = {
        let running = running.clone();
        let packet = valid_packets(1, 8).remove(0);
        std::thread::spawn(move || {
            let socket = sender(SENSOR_IP);
            while running.load(std::sync::atomic::Ordering::Relaxed) {
                let _ = socket.send_to(&packet, destination);
                std::thread::sleep(Duration::from_micros(50));
            }
        })
    };
    let stats = receiver.stats().clone();
    assert!(wait_until(|| stats.datagrams() > 100));
    let t = Instant::now();
    receiver.stop().expect("stop");
    assert!(
        t.elapsed() < Duration::from_secs(2),
        "busy stop took {:?}",
        t.elapsed()
    );
    running.store(false, std::sync::atomic::Ordering::Relaxed);
    traffic.join().expect("traffic");
    assert!(!consumer.is_receiving());
    let mut drained = 0;
    while consumer.pop_timeout(PATIENCE).is_some() {
        drained += 1;
    }
    assert_eq!(drained, stats.pushed());
}

/// Bad settings are refused at start with the key or option named.
#[test]
fn bad_settings_are_refused_with_their_name() {
    let mut config = loopback_config(None);
    config.bind_address = "::1".parse().expect("v6");
    let err = LidarReceiver::start(&config).expect_err("IPv6");
    assert!(matches!(
        err,
        LidarReceiveError::NotIpv4 {
            key: "lidar.bind_address",
            ..
        }
    ));
    assert!(err.to_string().contains("lidar.bind_address"), "{err}");

    let options = ReceiverOptions {
        batch: 0,
        ..ReceiverOptions::default()
    };
    let err = LidarReceiver::start_with(&loopback_config(None), &options).expect_err("batch 0");
    assert!(err.to_string().contains("batch"), "{err}");
}

/// A consumer sleeping on the empty ring is woken by every push, not by a timer: datagrams
/// sent one at a time, each only after the previous one was popped (so the consumer is just
/// going to sleep when the next lands), all arrive, in order, and no wait for one runs to
/// its timeout (which a lost wake-up would).
#[test]
fn a_sleeping_consumer_is_woken_by_every_push() {
    const ROUNDS: u64 = 5_000;
    let (receiver, mut consumer, destination) = start(None, ReceiverOptions::default());
    let packets = valid_packets(64, 9);
    let socket = sender(SENSOR_IP);
    let timeout = Duration::from_secs(5);
    let mut slowest = Duration::ZERO;
    for i in 0..ROUNDS {
        socket
            .send_to(&packets[i as usize % packets.len()], destination)
            .expect("send");
        let t = Instant::now();
        let got = consumer
            .pop_timeout(timeout)
            .expect("every datagram arrives");
        slowest = slowest.max(t.elapsed());
        assert_eq!(got.sequence(), i);
        assert_eq!(got.payload(), &packets[i as usize % packets.len()][..]);
    }
    assert!(
        slowest < timeout,
        "a wait ran to its timeout: a lost wake-up"
    );
    assert_eq!(receiver.stats().delivered(), ROUNDS);
    receiver.stop().expect("stop");
}

/// A waker interrupts the consumer's wait at once (the writer thread's commands), and an
/// interruption sent while nobody waits ends the next wait instead of being lost.
#[test]
fn a_waker_interrupts_the_wait_for_datagrams() {
    let (receiver, mut consumer, _destination) = start(None, ReceiverOptions::default());
    let waker = consumer.waker();
    let interrupter = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        waker.interrupt();
    });
    let t = Instant::now();
    assert!(consumer.pop_timeout(Duration::from_secs(30)).is_none());
    assert!(t.elapsed() < Duration::from_secs(20), "not interrupted");
    interrupter.join().expect("interrupter");

    consumer.waker().interrupt();
    let t = Instant::now();
    assert!(consumer.pop_timeout(Duration::from_secs(30)).is_none());
    assert!(
        t.elapsed() < Duration::from_secs(20),
        "the early interruption was lost"
    );
    // Taken: the next wait runs to its timeout.
    assert!(consumer.pop_timeout(Duration::from_millis(20)).is_none());
    assert!(consumer.is_receiving());
    receiver.stop().expect("stop");
}

/// The end of receiving wakes a sleeping consumer: a wait with a long timeout returns as
/// soon as the receiver stops.
#[test]
fn stopping_the_receiver_wakes_a_waiting_consumer() {
    let (receiver, mut consumer, _destination) = start(None, ReceiverOptions::default());
    let stopper = std::thread::spawn(move || {
        std::thread::sleep(Duration::from_millis(50));
        receiver.stop().expect("stop");
    });
    let t = Instant::now();
    assert!(consumer.pop_timeout(Duration::from_secs(30)).is_none());
    assert!(t.elapsed() < Duration::from_secs(20), "slept past the stop");
    assert!(!consumer.is_receiving());
    stopper.join().expect("stopper");
}
