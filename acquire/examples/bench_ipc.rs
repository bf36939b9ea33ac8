//! Camera frame hand-off through the iceoryx2 camera service: for frames of 1, 4, 12 and
//! 16 MiB, the time from the frame's arrival (stamped just before publishing) to a
//! subscriber in another thread holding it, p50/p99, and the memcpy of the same size alone
//! (the one copy into shared memory) for comparison.
//!
//! Then the cost of publishing one LIDAR batch (one 1206-byte datagram: loan, copy, send, and
//! the wake-up notify) on a service built like the daemon's, with and without a subscriber:
//! what publishing adds to the LIDAR writer thread per drain burst.
//!
//! Last, the LIDAR path at 1x: a sender thread sends 1206-byte packets at 3,472/s over
//! loopback to the real receive path (`LidarReceiver`), the real writer thread
//! (`LidarWriter`, not recording) publishes them, and a `LidarSubscriber` thread measures the
//! kernel receive stamp -> subscriber receive latency, p50/p99.
//!
//! `cargo run --release -p acquire --example bench_ipc [-- FRAMES_PER_SIZE [LIDAR_SECONDS]]`
//! (default 40 frames, at 20 frames/s: about 2 s per size; 10 s of LIDAR). The same LIDAR
//! latency across real processes: `scripts/bench-daemon-cpu`.

use std::time::{Duration, Instant};

use acquire::lidar::LidarReceiver;
use acquire::publish::cleanup::StaleCleanup;
use acquire::publish::IpcPublishers;
use acquire::recorder::lidar::LidarWriter;
use config::IpcConfig;
use contract::lidar_batch::record_len;
use contract::schema::{self, LidarBatchHeader, ServiceLayout};
use contract::{CameraSubscriber, LidarSubscriber, Wake};
use hal::host_clock::monotonic_ns;
use hal::ladybug::Mode;
use hal::source::CameraFrameMeta;
use iceoryx2::prelude::*;

const MIB: usize = 1024 * 1024;

fn percentile(sorted: &[u64], q: f64) -> f64 {
    sorted[((sorted.len() - 1) as f64 * q).round() as usize] as f64 * 1e-3
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let frames: usize = std::env::args()
        .nth(1)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(40);
    let config = IpcConfig {
        service_prefix: format!("truthcart-bench-{}", std::process::id()),
        max_subscribers: 1,
        camera_buffer_frames: 4,
        max_frame_bytes: 16 * MIB as u64,
        lidar_buffer_packets: 1024,
        ..IpcConfig::default()
    };
    let lidar_seconds: f64 = std::env::args()
        .nth(2)
        .map(|a| a.parse())
        .transpose()?
        .unwrap_or(10.0);
    let (_services, lidar, mut camera) = IpcPublishers::create(&config, StaleCleanup::default())?;
    let mut subscriber = CameraSubscriber::open(&config)?;

    println!("| frame | arrival -> subscriber p50 | p99 | memcpy alone p50 | p99 |");
    println!("|---|---|---|---|---|");
    for size_mib in [1usize, 4, 12, 16] {
        let frame: Vec<u8> = (0..size_mib * MIB).map(|i| i as u8).collect();
        let mut copy_target = vec![0u8; frame.len()];
        let (tx, rx) = std::sync::mpsc::channel::<Vec<u64>>();
        let total = frames;
        std::thread::scope(|scope| -> Result<(), Box<dyn std::error::Error + Send + Sync>> {
            let sub = &mut subscriber;
            scope.spawn(move || {
                let mut latencies = Vec::with_capacity(total);
                let until = Instant::now() + Duration::from_secs(60);
                while latencies.len() < total && Instant::now() < until {
                    if let Ok(Wake::Ready) = sub.wait(Duration::from_millis(100)) {
                        while let Ok(Some(())) = sub.receive(|header, bytes| {
                            let now = monotonic_ns();
                            std::hint::black_box(bytes.len());
                            latencies.push(now.saturating_sub(header.t_host_ns));
                        }) {}
                    }
                }
                let _ = tx.send(latencies);
            });
            let mut copies = Vec::with_capacity(total);
            for _ in 0..total {
                let meta = CameraFrameMeta {
                    len: frame.len(),
                    t_host_ns: monotonic_ns(),
                    cycle_time: None,
                    sequence: None,
                    mode: Mode::Raw,
                    dropped: 0,
                };
                camera.publish(&meta, &frame);
                std::thread::sleep(Duration::from_millis(25));
                let t = monotonic_ns();
                copy_target.copy_from_slice(&frame);
                std::hint::black_box(&copy_target);
                copies.push(monotonic_ns() - t);
                std::thread::sleep(Duration::from_millis(25));
            }
            let mut latencies = rx.recv()?;
            latencies.sort_unstable();
            copies.sort_unstable();
            if latencies.is_empty() {
                return Err("no frame arrived".into());
            }
            println!(
                "| {size_mib} MiB | {:.0} us | {:.0} us | {:.0} us | {:.0} us |  ({} of {total} frames)",
                percentile(&latencies, 0.5),
                percentile(&latencies, 0.99),
                percentile(&copies, 0.5),
                percentile(&copies, 0.99),
                latencies.len(),
            );
            Ok(())
        })
        .map_err(|e| e.to_string())?;
    }
    lidar_publish_cost(&config)?;
    lidar_latency_at_1x(&config, lidar, lidar_seconds)?;
    Ok(())
}

/// Kernel receive stamp -> subscriber receive through the receive path, the writer thread and
/// the iceoryx2 LIDAR service, at the HDL-64E's 3,472 packets/s.
fn lidar_latency_at_1x(
    config: &IpcConfig,
    publisher: acquire::publish::LidarPublisher,
    seconds: f64,
) -> Result<(), Box<dyn std::error::Error>> {
    const RATE: f64 = 3472.2;
    let lidar_config = config::LidarConfig {
        bind_address: std::net::Ipv4Addr::LOCALHOST.into(),
        port: 0,
        receive_buffer_bytes: 8 << 20,
        ..config::LidarConfig::default()
    };
    let (receiver, consumer) = LidarReceiver::start(&lidar_config)?;
    let local = receiver.local_address();
    let writer = LidarWriter::spawn(consumer, Duration::from_secs(1), local, Some(publisher))?;
    let mut subscriber = LidarSubscriber::open(config)?;
    let total = (RATE * seconds) as usize;
    let sent_all = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(false));
    let listener_done = sent_all.clone();
    let listener = std::thread::spawn(move || {
        let mut latencies = Vec::with_capacity(total);
        let until = Instant::now() + Duration::from_secs_f64(seconds + 10.0);
        while latencies.len() < total && Instant::now() < until {
            let finished = listener_done.load(std::sync::atomic::Ordering::Acquire);
            let wake = subscriber.wait(Duration::from_millis(100));
            if finished && !matches!(wake, Ok(Wake::Ready)) {
                break;
            }
            if let Ok(Wake::Ready) = wake {
                while let Ok(Some(())) = subscriber.receive(|_, batch| {
                    let now = monotonic_ns();
                    for packet in batch.packets() {
                        latencies.push(now.saturating_sub(packet.t_host_ns()));
                    }
                }) {}
            }
        }
        (latencies, subscriber.counts())
    });
    let socket = std::net::UdpSocket::bind((std::net::Ipv4Addr::LOCALHOST, 0))?;
    socket.connect(local)?;
    let packet = [0u8; 1206];
    let start = Instant::now();
    let mut sent = 0usize;
    while sent < total {
        let due = ((RATE * start.elapsed().as_secs_f64()) as usize).min(total);
        while sent < due {
            socket.send(&packet)?;
            sent += 1;
        }
        std::thread::sleep(Duration::from_micros(100));
    }
    sent_all.store(true, std::sync::atomic::Ordering::Release);
    let (mut latencies, counts) = listener.join().map_err(|_| "listener panicked")?;
    drop(writer);
    receiver.stop()?;
    latencies.sort_unstable();
    if latencies.is_empty() {
        return Err("no LIDAR batch arrived".into());
    }
    println!();
    println!("| LIDAR at 1x, kernel stamp -> subscriber | packets | p50 | p99 | max |");
    println!("|---|---|---|---|---|");
    println!(
        "| {seconds:.0} s at {RATE:.0} pkt/s | {} of {total} ({} batches, {} dropped) | {:.1} us | {:.1} us | {:.1} us |",
        latencies.len(),
        counts.samples,
        counts.dropped_items,
        percentile(&latencies, 0.5),
        percentile(&latencies, 0.99),
        *latencies.last().unwrap_or(&0) as f64 * 1e-3,
    );
    Ok(())
}

/// Per-batch cost of the LIDAR publishing steps, microseconds.
fn lidar_publish_cost(config: &IpcConfig) -> Result<(), Box<dyn std::error::Error>> {
    let layout = ServiceLayout::new(config);
    let node = schema::node("truthcart-bench-lidar")?;
    let name = format!("{}/lidar-cost", config.service_prefix);
    let service = node
        .service_builder(&schema::service_name(&name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<LidarBatchHeader>()
        .max_subscribers(layout.max_subscribers)
        .subscriber_max_buffer_size(1024)
        .history_size(0)
        .enable_safe_overflow(true)
        .create()?;
    let publisher = service
        .publisher_builder()
        .initial_max_slice_len(layout.max_batch_bytes())
        .allocation_strategy(AllocationStrategy::Static)
        .max_loaned_samples(1)
        .create()?;
    let events = node
        .service_builder(&schema::service_name(&ServiceLayout::ready(&name))?)
        .event()
        .create()?;
    let notifier = events.notifier_builder().create()?;
    let batch = vec![7u8; record_len(1206)];
    let n = 50_000;
    let send = |drain: &dyn Fn()| -> Result<f64, Box<dyn std::error::Error>> {
        let t = Instant::now();
        for i in 0..n {
            let sample = publisher.loan_slice_uninit(batch.len())?;
            sample.write_from_slice(&batch).send()?;
            if i % 512 == 0 {
                drain();
            }
        }
        Ok(t.elapsed().as_secs_f64() * 1e6 / f64::from(n))
    };
    let notify = || -> Result<f64, Box<dyn std::error::Error>> {
        let t = Instant::now();
        for _ in 0..n {
            notifier.notify()?;
        }
        Ok(t.elapsed().as_secs_f64() * 1e6 / f64::from(n))
    };
    let alone = (send(&|| {})?, notify()?);
    let subscriber = service.subscriber_builder().create()?;
    let _listener = events.listener_builder().create()?;
    let drain = || while let Ok(Some(_)) = subscriber.receive() {};
    let watched = (send(&drain)?, notify()?);
    println!();
    println!("| LIDAR batch of one datagram | loan + copy + send | notify |");
    println!("|---|---|---|");
    println!("| no subscriber | {:.2} us | {:.2} us |", alone.0, alone.1);
    println!(
        "| one subscriber | {:.2} us | {:.2} us |",
        watched.0, watched.1
    );
    Ok(())
}
