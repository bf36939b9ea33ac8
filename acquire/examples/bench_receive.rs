//! LIDAR receive-path throughput on loopback: the highest sustained packet rate with zero
//! loss.
//!
//! A sender thread sends 1206-byte HDL-64E S2 packets (a real test-pattern stream, status
//! cycle included) to a `LidarReceiver` on 127.0.0.1 at increasing rates, a few seconds each;
//! a consumer thread pops and validates every packet. Per rate it reports what was sent and
//! delivered, the kernel and ring drops, the CPU time of each thread, and the latency from the
//! kernel receive stamp to the consumer's pop.
//!
//! ```text
//! bench_receive [--seconds S] [--rates R1,R2,...] [--receive-buffer BYTES] [--ring-slots N]
//!               [--spin]
//! ```
//!
//! The consumer sleeps on an empty ring until the receive thread's push wakes it
//! (`PacketConsumer::pop_timeout`); `--spin`: it busy-polls instead (the latency floor, one
//! more busy core). Pacing: the sender tops up to the due count every 250 us, so at high
//! rates packets leave in small bursts (at 150k pkt/s, about 38 per tick).

use std::net::{Ipv4Addr, SocketAddr, UdpSocket};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use acquire::lidar::{LidarReceiver, LidarStats, ReceiverOptions};
use config::LidarConfig;
use hal::host_clock::monotonic_ns;
use hal::velodyne::test_pattern::{TestPattern, TestPatternConfig};
use hal::velodyne::Calibration;

const TICK: Duration = Duration::from_micros(250);

struct Args {
    seconds: f64,
    rates: Vec<f64>,
    receive_buffer: u64,
    ring_slots: usize,
    spin: bool,
}

fn parse_args() -> Result<Args, String> {
    let mut args = Args {
        seconds: 3.0,
        rates: vec![
            3472.2, 10_000.0, 35_000.0, 70_000.0, 100_000.0, 150_000.0, 200_000.0,
        ],
        receive_buffer: 8 << 20,
        ring_slots: ReceiverOptions::default().ring_slots,
        spin: false,
    };
    let mut it = std::env::args().skip(1);
    while let Some(flag) = it.next() {
        let mut value = || it.next().ok_or(format!("{flag} needs a value"));
        match flag.as_str() {
            "--seconds" => args.seconds = value()?.parse().map_err(|e| format!("{e}"))?,
            "--rates" => {
                args.rates = value()?
                    .split(',')
                    .map(|r| r.parse().map_err(|e| format!("rate {r:?}: {e}")))
                    .collect::<Result<_, _>>()?
            }
            "--receive-buffer" => {
                args.receive_buffer = value()?.parse().map_err(|e| format!("{e}"))?
            }
            "--ring-slots" => args.ring_slots = value()?.parse().map_err(|e| format!("{e}"))?,
            "--spin" => args.spin = true,
            other => return Err(format!("unknown argument {other:?}")),
        }
    }
    Ok(args)
}

/// CPU time a thread of this process has used, by thread name, nanoseconds: the kernel's
/// per-thread CPU clock (clockid `(~tid << 3) | 6`, the encoding glibc's
/// pthread_getcpuclockid uses), found through /proc/self/task/*/comm.
fn thread_cpu_ns(name: &str) -> Option<u64> {
    for entry in std::fs::read_dir("/proc/self/task").ok()?.flatten() {
        let comm = std::fs::read_to_string(entry.path().join("comm")).unwrap_or_default();
        if comm.trim() != name {
            continue;
        }
        let tid: i32 = entry.file_name().to_str()?.parse().ok()?;
        let clock = ((!tid) << 3) | 6;
        let mut ts = libc::timespec {
            tv_sec: 0,
            tv_nsec: 0,
        };
        // SAFETY: a valid out-pointer; an invalid clock id only makes the call fail.
        if unsafe { libc::clock_gettime(clock, &mut ts) } != 0 {
            return None;
        }
        return Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
    }
    None
}

/// CPU time the calling thread has used, nanoseconds.
fn own_cpu_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid out-pointer and a clock every Linux has.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

fn cpu_percent(name: &str, before: Option<u64>, wall: Duration) -> String {
    match (before, thread_cpu_ns(name)) {
        (Some(a), Some(b)) => format!("{:.1}", (b - a) as f64 / wall.as_nanos() as f64 * 100.0),
        _ => "?".into(),
    }
}

/// One status cycle's worth of distinct packets, sent round and round.
fn packets() -> Vec<[u8; 1206]> {
    let mut pattern = TestPattern::new(
        TestPatternConfig {
            packets: Some(4160),
            ..TestPatternConfig::default()
        },
        &Calibration::builtin_hdl64e_s2(),
    )
    .expect("pattern");
    std::iter::from_fn(|| pattern.next_bytes()).collect()
}

fn percentile(sorted: &[u64], p: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let i = ((sorted.len() - 1) as f64 * p).round() as usize;
    sorted[i] as f64 / 1000.0
}

fn wait_until(timeout: Duration, mut done: impl FnMut() -> bool) -> bool {
    let deadline = Instant::now() + timeout;
    while Instant::now() < deadline {
        if done() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(1));
    }
    done()
}

/// Counters at a phase boundary.
#[derive(Clone, Copy)]
struct Mark {
    datagrams: u64,
    delivered: u64,
    kernel_drops: u64,
    ring_drops: u64,
    malformed: u64,
}

fn mark(stats: &LidarStats) -> Mark {
    let s = stats.snapshot();
    Mark {
        datagrams: s.datagrams,
        delivered: s.delivered,
        kernel_drops: s.kernel_drops,
        ring_drops: s.ring_drops,
        malformed: s.malformed_total,
    }
}

fn main() {
    // The receiver logs the granted receive buffer (and warns, with the fix, if short).
    env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info")).init();
    let args = match parse_args() {
        Ok(args) => args,
        Err(e) => {
            eprintln!("bench_receive: {e}");
            std::process::exit(2);
        }
    };
    let config = LidarConfig {
        bind_address: Ipv4Addr::LOCALHOST.into(),
        port: 0,
        receive_buffer_bytes: args.receive_buffer,
        ..LidarConfig::default()
    };
    let options = ReceiverOptions {
        ring_slots: args.ring_slots,
        ..ReceiverOptions::default()
    };
    let (receiver, mut consumer) = LidarReceiver::start_with(&config, &options).expect("start");
    let stats = receiver.stats().clone();
    let setup = stats.setup().clone();
    println!(
        "receiver {}: receive buffer {} granted of {} requested (reported {}{}), ring {} slots, \
         consumer {}",
        setup.local_address,
        setup.receive_buffer_granted_bytes,
        setup.receive_buffer_requested_bytes,
        setup.receive_buffer_reported_bytes,
        if setup.receive_buffer_forced {
            ", forced past rmem_max: running with CAP_NET_ADMIN"
        } else {
            ""
        },
        args.ring_slots,
        if args.spin {
            "spinning"
        } else {
            "woken by each push"
        },
    );

    // The consumer: pops everything, keeps (host stamp, latency) for the percentiles.
    let done = Arc::new(AtomicBool::new(false));
    let consumer_thread = {
        let done = done.clone();
        let spin = args.spin;
        let expected: usize = args
            .rates
            .iter()
            .map(|r| (r * args.seconds) as usize + 1)
            .sum();
        std::thread::Builder::new()
            .name("bench-consumer".into())
            .spawn(move || {
                let mut samples: Vec<(u64, u64)> = Vec::with_capacity(expected + 1024);
                loop {
                    // Read before looking at the ring: once set, an empty ring stays empty.
                    let finished = done.load(Ordering::Acquire);
                    let packet = if spin {
                        consumer.pop()
                    } else {
                        consumer.pop_timeout(Duration::from_millis(10))
                    };
                    match packet {
                        Some(p) => {
                            let now = monotonic_ns();
                            samples.push((p.t_host_ns(), now.saturating_sub(p.t_host_ns())));
                        }
                        None if finished => break,
                        None if spin => std::hint::spin_loop(),
                        None => {}
                    }
                }
                samples
            })
            .expect("consumer thread")
    };

    let destination = SocketAddr::V4(receiver.local_address());
    let socket = UdpSocket::bind((Ipv4Addr::LOCALHOST, 0)).expect("sender socket");
    socket.connect(destination).expect("connect");
    let packets = packets();

    println!(
        "{:>9} {:>9} {:>8} {:>9} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8}",
        "rate", "sent/s", "sent", "delivered", "kernel", "ring", "loss", "recv%", "cons%", "send%"
    );
    let mut next_packet = 0usize;
    let mut phases = Vec::new();
    // Sustained: this rate and every lower one lost nothing.
    let mut best_zero_loss: Option<f64> = None;
    let mut lost_any = false;
    for &rate in &args.rates {
        let before = mark(&stats);
        let cpu = (
            thread_cpu_ns("lidar-receive"),
            thread_cpu_ns("bench-consumer"),
            own_cpu_ns(),
        );
        let start = Instant::now();
        let start_ns = monotonic_ns();
        let phase = Duration::from_secs_f64(args.seconds);
        let mut sent = 0u64;
        let mut refused = 0u64;
        loop {
            let elapsed = start.elapsed();
            if elapsed >= phase {
                break;
            }
            let due = (rate * elapsed.as_secs_f64()) as u64;
            while sent < due {
                match socket.send(&packets[next_packet]) {
                    Ok(_) => {}
                    Err(_) => refused += 1,
                }
                next_packet = (next_packet + 1) % packets.len();
                sent += 1;
            }
            let next_tick = TICK.saturating_sub(start.elapsed().saturating_sub(elapsed));
            std::thread::sleep(next_tick);
        }
        let wall = start.elapsed();
        let send_cpu = format!(
            "{:.1}",
            (own_cpu_ns() - cpu.2) as f64 / wall.as_nanos() as f64 * 100.0
        );
        // Let the receiver finish, then one lone datagram after a pause: it carries the
        // kernel's drop counter for anything lost at the end of the phase.
        wait_until(Duration::from_secs(2), || {
            let m = mark(&stats);
            m.datagrams + m.kernel_drops - before.datagrams - before.kernel_drops >= sent
        });
        std::thread::sleep(Duration::from_millis(50));
        let _ = socket.send(&packets[next_packet]);
        sent += 1;
        wait_until(Duration::from_secs(2), || {
            let m = mark(&stats);
            m.datagrams + m.kernel_drops - before.datagrams - before.kernel_drops >= sent
        });
        wait_until(Duration::from_secs(5), || {
            stats.delivered() >= stats.pushed()
        });
        let after = mark(&stats);
        let end_ns = monotonic_ns();
        let delivered = after.delivered - before.delivered;
        let kernel = after.kernel_drops - before.kernel_drops;
        let ring = after.ring_drops - before.ring_drops;
        let loss = sent.saturating_sub(delivered);
        let recv_cpu = cpu_percent("lidar-receive", cpu.0, wall);
        let cons_cpu = cpu_percent("bench-consumer", cpu.1, wall);
        phases.push((rate, start_ns, end_ns));
        println!(
            "{:>9.0} {:>9.0} {:>8} {:>9} {:>7} {:>7} {:>7} {:>8} {:>8} {:>8}",
            rate,
            (sent - 1) as f64 / wall.as_secs_f64(),
            sent,
            delivered,
            kernel,
            ring,
            loss,
            recv_cpu,
            cons_cpu,
            send_cpu,
        );
        if after.malformed != before.malformed || refused > 0 {
            println!(
                "          malformed {} refused sends {refused}",
                after.malformed - before.malformed
            );
        }
        lost_any |= loss > 0 || kernel > 0 || ring > 0;
        if !lost_any {
            best_zero_loss = Some(rate);
        }
    }
    done.store(true, Ordering::Release);
    receiver.stop().expect("stop");
    let samples = consumer_thread.join().expect("consumer");

    println!("latency, kernel receive stamp to consumer pop:");
    for (rate, start_ns, end_ns) in phases {
        let mut lat: Vec<u64> = samples
            .iter()
            .filter(|(t, _)| (start_ns..end_ns).contains(t))
            .map(|&(_, l)| l)
            .collect();
        lat.sort_unstable();
        println!(
            "{:>9.0} pkt/s: p50 {:>7.1} us  p99 {:>7.1} us  max {:>8.1} us  ({} packets)",
            rate,
            percentile(&lat, 0.5),
            percentile(&lat, 0.99),
            lat.last().map_or(f64::NAN, |&l| l as f64 / 1000.0),
            lat.len()
        );
    }
    let s = stats.snapshot();
    println!(
        "ring high-water {} of {} slots; kernel drops {}, ring drops {} in all",
        s.ring_high_water, s.ring_slots, s.kernel_drops, s.ring_drops
    );
    match best_zero_loss {
        Some(rate) => println!("RESULT highest zero-loss rate {rate:.0} pkt/s"),
        None => println!("RESULT no rate without loss"),
    }
}
