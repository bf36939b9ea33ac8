//! The LIDAR writer thread: drains the receive path's ring all the time, and while a run is
//! recording writes every datagram into the run's lidar.pcap.
//!
//! The ring is drained whether or not a run records, so the receive thread never drops for a
//! full ring between runs. Each datagram is written raw, malformed ones included (nothing
//! the sensor sent is thrown away), with its kernel receive stamp on the run's one timeline
//! (the monotonic stamp plus the offset sampled when the run started,
//! [`ActiveRun::recorded_ns`]: wall-clock dates, as pcap readers expect, that never jump
//! when the wall clock is stepped) and its real source address and port; the destination is
//! the socket's port on the broadcast address the Velodyne sends to (the socket is bound to
//! 0.0.0.0, so the datagram's own destination address is not known).
//!
//! The same loop publishes: every datagram, recorded or not, malformed or not, goes into the
//! iceoryx2 LIDAR service, one batch per drain burst (a batch is never held back waiting for
//! more datagrams: that would add latency).
//!
//! Waiting is event-driven: with the ring empty the thread sleeps in
//! [`PacketConsumer::pop_timeout`], woken by the receive thread's push (so a datagram at 1x is
//! published as soon as it lands, and an idle thread costs nothing), or by a command or the
//! shutdown ([`Waker::interrupt`] after each send). The sleep is bounded by `IDLE_WAIT`,
//! so the heartbeat the watchdog reads advances even when nothing arrives.

use std::net::{Ipv4Addr, SocketAddrV4};
use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::{Duration, Instant};

use crossbeam_channel::{Receiver, Sender};
use hal::clock_model::ClockModelConfig;
use hal::pcap::{PcapWriteError, PcapWriter};
use serde::{Deserialize, Serialize};
use serde_json::json;

use super::{pcap_tail, ActiveRun};
use crate::lidar::{PacketConsumer, PacketSlot, Waker};
use crate::publish::clock::{ClockFeed, SharedClockModel};
use crate::publish::LidarPublisher;

/// Longest the thread sleeps without a datagram or a command: a lap of its loop (one
/// heartbeat) takes at most this long plus the work of the lap.
const IDLE_WAIT: Duration = Duration::from_millis(25);
/// Datagrams handled between looks at the commands when the ring is busy.
const BURST: usize = 1024;

/// True when a pcap write failed because the file system is full (ENOSPC) or over quota.
pub fn is_storage_full(e: &PcapWriteError) -> bool {
    match e {
        PcapWriteError::Write { source, .. }
        | PcapWriteError::Flush { source, .. }
        | PcapWriteError::Sync { source, .. }
        | PcapWriteError::Create { source, .. } => matches!(
            source.kind(),
            std::io::ErrorKind::StorageFull | std::io::ErrorKind::QuotaExceeded
        ),
        _ => false,
    }
}

/// How the LIDAR half of a run ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
pub struct LidarStopReport {
    /// Datagrams written to lidar.pcap.
    pub packets: u64,
    /// Bytes of lidar.pcap, header included.
    pub bytes: u64,
    /// The file had to be closed early (write error or full disk) and was cut back to its
    /// last whole record.
    pub failed: bool,
}

enum Command {
    Start {
        writer: PcapWriter,
        path: PathBuf,
        run: Arc<ActiveRun>,
        started: Sender<()>,
    },
    Stop {
        done: Sender<LidarStopReport>,
    },
}

/// The running writer thread (owns the ring's consumer end).
#[derive(Debug)]
pub struct LidarWriter {
    commands: Sender<Command>,
    waker: Waker,
    clock: Arc<SharedClockModel>,
    shutdown: Arc<AtomicBool>,
    heartbeat: Arc<AtomicU64>,
    handle: Option<JoinHandle<()>>,
}

impl LidarWriter {
    /// Starts the thread on `consumer`; records are flushed and synced every `sync_interval`;
    /// every datagram is also published on `publisher`, if there is one.
    pub fn spawn(
        consumer: PacketConsumer,
        sync_interval: Duration,
        local: SocketAddrV4,
        publisher: Option<LidarPublisher>,
    ) -> std::io::Result<LidarWriter> {
        let (commands, rx) = crossbeam_channel::unbounded();
        let shutdown = Arc::new(AtomicBool::new(false));
        let heartbeat = Arc::new(AtomicU64::new(0));
        let waker = consumer.waker();
        let dst_ip = if local.ip().is_unspecified() {
            Ipv4Addr::BROADCAST
        } else {
            *local.ip()
        };
        let clock = Arc::new(SharedClockModel::default());
        let mut thread = Thread {
            clock_feed: ClockFeed::new(ClockModelConfig::velodyne(), clock.clone()),
            consumer,
            commands: rx,
            shutdown: shutdown.clone(),
            heartbeat: heartbeat.clone(),
            sync_interval,
            dst: SocketAddrV4::new(dst_ip, local.port()),
            recording: None,
            publisher,
        };
        let handle = std::thread::Builder::new()
            .name("lidar-writer".to_owned())
            .spawn(move || thread.run())?;
        Ok(LidarWriter {
            commands,
            waker,
            clock,
            shutdown,
            heartbeat,
            handle: Some(handle),
        })
    }

    /// Starts writing into `writer` (the run's lidar.pcap at `path`); returns once the thread
    /// writes, so every datagram taken in after a `start` reply belongs to the run.
    pub fn start(&self, writer: PcapWriter, path: PathBuf, run: Arc<ActiveRun>) -> bool {
        // Acknowledged: the reply to `start` must not go out before the thread records, or
        // the datagrams taken in between would be missing from the run.
        let (started, ack) = crossbeam_channel::bounded(1);
        self.command(Command::Start {
            writer,
            path,
            run,
            started,
        }) && ack.recv_timeout(Duration::from_secs(20)).is_ok()
    }

    /// Stops writing: flushes, syncs and closes the file; waits up to `timeout`.
    pub fn stop(&self, timeout: Duration) -> Option<LidarStopReport> {
        let (done, report) = crossbeam_channel::bounded(1);
        if !self.command(Command::Stop { done }) {
            return None;
        }
        report.recv_timeout(timeout).ok()
    }

    /// Sends a command and interrupts the thread's wait for datagrams, so it is served now.
    fn command(&self, command: Command) -> bool {
        let sent = self.commands.send(command).is_ok();
        self.waker.interrupt();
        sent
    }

    /// Laps of the thread's loop so far: it advances at least every 50 ms while the thread
    /// is alive and not stuck (a lap sleeps at most `IDLE_WAIT`, 25 ms; what the watchdog
    /// looks at).
    pub fn heartbeat(&self) -> u64 {
        self.heartbeat.load(Ordering::Relaxed)
    }

    /// The Velodyne clock model the thread fits (refitted about twice a second).
    pub fn clock(&self) -> &Arc<SharedClockModel> {
        &self.clock
    }

    /// True while the thread runs.
    pub fn is_alive(&self) -> bool {
        self.handle.as_ref().is_some_and(|h| !h.is_finished())
    }
}

impl Drop for LidarWriter {
    fn drop(&mut self) {
        self.shutdown.store(true, Ordering::Release);
        self.waker.interrupt();
        if let Some(handle) = self.handle.take() {
            if handle.join().is_err() {
                log::error!("lidar writer thread panicked");
            }
        }
    }
}

struct Recording {
    writer: PcapWriter,
    path: PathBuf,
    run: Arc<ActiveRun>,
    next_sync: Instant,
    last_sequence: Option<u64>,
    last_kernel_drops: u64,
    pending_ring_drops: u64,
    pending_kernel_drops: u64,
}

struct Thread {
    /// The sensor clock model, fed with every valid data packet.
    clock_feed: ClockFeed,
    consumer: PacketConsumer,
    commands: Receiver<Command>,
    shutdown: Arc<AtomicBool>,
    heartbeat: Arc<AtomicU64>,
    sync_interval: Duration,
    dst: SocketAddrV4,
    recording: Option<Recording>,
    publisher: Option<LidarPublisher>,
}

impl Thread {
    fn run(&mut self) {
        loop {
            self.heartbeat.fetch_add(1, Ordering::Relaxed);
            while let Ok(command) = self.commands.try_recv() {
                self.command(command);
            }
            if self.shutdown.load(Ordering::Acquire) {
                // Whatever is queued is written before the file is closed.
                self.drain(usize::MAX);
                self.finish();
                return;
            }
            if !self.consumer.is_receiving() && self.consumer.is_empty() {
                // Nothing more will come: wait for a command or the shutdown only.
                self.consumer.wait_for_interrupt(IDLE_WAIT);
            }
            self.drain(BURST);
            self.sync_if_due();
        }
    }

    fn command(&mut self, command: Command) {
        match command {
            Command::Start {
                writer,
                path,
                run,
                started,
            } => {
                if let Some(old) = self.recording.take() {
                    log::error!("lidar writer: start while recording; closing the old run");
                    self.close(old);
                }
                self.recording = Some(Recording {
                    writer,
                    path,
                    run,
                    next_sync: Instant::now() + self.sync_interval,
                    last_sequence: None,
                    last_kernel_drops: self.consumer.stats().kernel_drops(),
                    pending_ring_drops: 0,
                    pending_kernel_drops: 0,
                });
                let _ = started.send(());
            }
            Command::Stop { done } => {
                // Datagrams received before the stop belong to the run.
                self.drain(usize::MAX);
                let report = self.finish();
                let _ = done.send(report);
            }
        }
    }

    /// Takes up to `max` datagrams out of the ring (sleeping up to [`IDLE_WAIT`] for the
    /// first, woken by its push or by a command).
    fn drain(&mut self, max: usize) {
        let mut handled = 0;
        let wait = if max == usize::MAX {
            Duration::ZERO
        } else {
            IDLE_WAIT
        };
        while handled < max {
            let packet = if handled == 0 {
                self.consumer.pop_timeout(wait)
            } else {
                self.consumer.pop()
            };
            let Some(packet) = packet else { break };
            handled += 1;
            if let Ok(p) = packet.packet() {
                let sensor_s = f64::from(p.timestamp_us()) * 1e-6;
                self.clock_feed.observe(sensor_s, packet.slot().t_host_ns());
            }
            if let Some(publisher) = self.publisher.as_mut() {
                publisher.push(packet.slot(), packet.malformed().is_some());
            }
            if let Some(rec) = self.recording.as_mut() {
                if let Err(e) = write(rec, packet.slot(), self.dst) {
                    drop(packet);
                    if let Some(rec) = self.recording.take() {
                        fail(rec, e);
                    }
                }
            }
        }
        // One batch per burst: what this drain found is sent now.
        if let Some(publisher) = self.publisher.as_mut() {
            publisher.flush();
        }
    }

    fn sync_if_due(&mut self) {
        let Some(rec) = self.recording.as_mut() else {
            return;
        };
        if Instant::now() < rec.next_sync {
            return;
        }
        rec.next_sync = Instant::now() + self.sync_interval;
        log_drops(rec);
        if let Err(e) = rec.writer.sync() {
            if let Some(rec) = self.recording.take() {
                fail(rec, e);
            }
        }
    }

    /// Ends the current recording, if any, cleanly.
    fn finish(&mut self) -> LidarStopReport {
        match self.recording.take() {
            Some(rec) => self.close(rec),
            None => LidarStopReport::default(),
        }
    }

    fn close(&mut self, mut rec: Recording) -> LidarStopReport {
        log_drops(&mut rec);
        match rec.writer.sync() {
            Ok(()) => {
                publish(&rec);
                LidarStopReport {
                    packets: rec.writer.records(),
                    bytes: rec.writer.bytes_written(),
                    failed: false,
                }
            }
            Err(e) => fail(rec, e),
        }
    }
}

fn write(rec: &mut Recording, slot: &PacketSlot, dst: SocketAddrV4) -> Result<(), PcapWriteError> {
    if let Some(last) = rec.last_sequence {
        rec.pending_ring_drops += slot.sequence().saturating_sub(last + 1);
    }
    rec.last_sequence = Some(slot.sequence());
    if slot.kernel_drops() > rec.last_kernel_drops {
        rec.pending_kernel_drops += slot.kernel_drops() - rec.last_kernel_drops;
        rec.last_kernel_drops = slot.kernel_drops();
    }
    // The kernel's receive stamp on the run's one timeline (monotonic + the offset sampled at
    // start): equal to the raw CLOCK_REALTIME stamp unless the wall clock was stepped.
    rec.writer.write_datagram(
        rec.run.recorded_ns(slot.t_host_ns()),
        slot.source(),
        dst,
        slot.payload(),
    )?;
    publish(rec);
    Ok(())
}

fn publish(rec: &Recording) {
    rec.run
        .lidar_packets
        .store(rec.writer.records(), Ordering::Relaxed);
    rec.run
        .lidar_bytes
        .store(rec.writer.bytes_written(), Ordering::Relaxed);
}

/// One `lidar_drops` event for the drops seen since the last one (at most one a second).
fn log_drops(rec: &mut Recording) {
    if rec.pending_kernel_drops == 0 && rec.pending_ring_drops == 0 {
        return;
    }
    let _ = rec.run.events.log(
        "lidar_drops",
        json!({
            "kernel": rec.pending_kernel_drops,
            "ring": rec.pending_ring_drops,
            "after_packet": rec.writer.records(),
        }),
    );
    rec.pending_kernel_drops = 0;
    rec.pending_ring_drops = 0;
}

/// A write failed: log it, close the file, cut it back to its last whole record and mark the
/// run failed (the daemon then stops the rest of the run).
fn fail(rec: Recording, error: PcapWriteError) -> LidarStopReport {
    rec.run
        .stream_failed("lidar", is_storage_full(&error), &error);
    let Recording {
        writer, path, run, ..
    } = rec;
    // Dropping flushes what it can; the cut below removes any torn record it leaves.
    drop(writer);
    let (packets, bytes) = match pcap_tail::repair(&path) {
        Ok(r) => (r.records, r.bytes_kept),
        Err(e) => {
            log::error!("cannot cut {} back to whole records: {e}", path.display());
            (0, 0)
        }
    };
    run.lidar_packets.store(packets, Ordering::Relaxed);
    run.lidar_bytes.store(bytes, Ordering::Relaxed);
    LidarStopReport {
        packets,
        bytes,
        failed: true,
    }
}
