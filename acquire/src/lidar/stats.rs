//! Counters of the LIDAR receive path, readable from any thread without a lock.
//!
//! Each counter has exactly one writer: the receive thread publishes its counts once per
//! `recvmmsg` batch (plain stores), the consumer adds the ones it sees (validation). Readers
//! (status, the control socket, tests) load them with relaxed ordering: a [`snapshot`] is a
//! consistent *set of counters* only to within one batch, which is all a status display or a
//! drop count needs.
//!
//! [`snapshot`]: LidarStats::snapshot

use std::collections::BTreeMap;
use std::sync::atomic::{AtomicI32, AtomicI64, AtomicU32, AtomicU64, Ordering::Relaxed};

use hal::velodyne::MalformedKind;
use serde::{Deserialize, Serialize};

use super::socket::SocketSetup;
use hal::host_clock::ClockOffset;

/// What the receive thread counts, kept in plain integers on that thread and published with
/// [`LidarStats::publish_receive`].
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub(crate) struct ReceiveCounts {
    pub datagrams: u64,
    pub bytes: u64,
    pub pushed: u64,
    pub foreign_source_drops: u64,
    pub ring_drops: u64,
    pub ring_high_water: u64,
    pub truncated: u64,
    pub kernel_drops: u64,
    pub kernel_drop_counter: u32,
    pub missing_kernel_stamps: u64,
    pub control_truncated: u64,
    pub receive_errors: u64,
    pub last_receive_errno: i32,
    pub last_kernel_realtime_ns: u64,
    pub last_host_ns: u64,
    /// Host stamp of the first datagram accepted (0 = none yet).
    pub first_host_ns: u64,
    pub realtime_steps: u64,
    pub realtime_minus_monotonic_ns: i64,
}

/// Live counters of one LIDAR receiver (shared between the receive thread, the consumer and
/// any reader as an `Arc`).
#[derive(Debug)]
pub struct LidarStats {
    setup: SocketSetup,
    ring_slots: u64,
    clock_at_start: ClockOffset,
    // Written by the receive thread only.
    datagrams: AtomicU64,
    bytes: AtomicU64,
    pushed: AtomicU64,
    foreign_source_drops: AtomicU64,
    ring_drops: AtomicU64,
    ring_high_water: AtomicU64,
    truncated: AtomicU64,
    kernel_drops: AtomicU64,
    kernel_drop_counter: AtomicU32,
    missing_kernel_stamps: AtomicU64,
    control_truncated: AtomicU64,
    receive_errors: AtomicU64,
    last_receive_errno: AtomicI32,
    last_kernel_realtime_ns: AtomicU64,
    last_host_ns: AtomicU64,
    first_host_ns: AtomicU64,
    realtime_steps: AtomicU64,
    realtime_minus_monotonic_ns: AtomicI64,
    // Written by the consumer only.
    delivered: AtomicU64,
    malformed: [AtomicU64; MalformedKind::ALL.len()],
}

impl LidarStats {
    pub(crate) fn new(setup: SocketSetup, ring_slots: usize, clock: ClockOffset) -> LidarStats {
        LidarStats {
            setup,
            ring_slots: ring_slots as u64,
            clock_at_start: clock,
            datagrams: AtomicU64::new(0),
            bytes: AtomicU64::new(0),
            pushed: AtomicU64::new(0),
            foreign_source_drops: AtomicU64::new(0),
            ring_drops: AtomicU64::new(0),
            ring_high_water: AtomicU64::new(0),
            truncated: AtomicU64::new(0),
            kernel_drops: AtomicU64::new(0),
            kernel_drop_counter: AtomicU32::new(0),
            missing_kernel_stamps: AtomicU64::new(0),
            control_truncated: AtomicU64::new(0),
            receive_errors: AtomicU64::new(0),
            last_receive_errno: AtomicI32::new(0),
            last_kernel_realtime_ns: AtomicU64::new(0),
            last_host_ns: AtomicU64::new(0),
            first_host_ns: AtomicU64::new(0),
            realtime_steps: AtomicU64::new(0),
            realtime_minus_monotonic_ns: AtomicI64::new(clock.realtime_minus_monotonic_ns),
            delivered: AtomicU64::new(0),
            malformed: std::array::from_fn(|_| AtomicU64::new(0)),
        }
    }

    /// Publishes the receive thread's counts (that thread is their only writer).
    pub(crate) fn publish_receive(&self, c: &ReceiveCounts) {
        self.datagrams.store(c.datagrams, Relaxed);
        self.bytes.store(c.bytes, Relaxed);
        self.pushed.store(c.pushed, Relaxed);
        self.foreign_source_drops
            .store(c.foreign_source_drops, Relaxed);
        self.ring_drops.store(c.ring_drops, Relaxed);
        self.ring_high_water.store(c.ring_high_water, Relaxed);
        self.truncated.store(c.truncated, Relaxed);
        self.kernel_drops.store(c.kernel_drops, Relaxed);
        self.kernel_drop_counter
            .store(c.kernel_drop_counter, Relaxed);
        self.missing_kernel_stamps
            .store(c.missing_kernel_stamps, Relaxed);
        self.control_truncated.store(c.control_truncated, Relaxed);
        self.receive_errors.store(c.receive_errors, Relaxed);
        self.last_receive_errno.store(c.last_receive_errno, Relaxed);
        self.last_kernel_realtime_ns
            .store(c.last_kernel_realtime_ns, Relaxed);
        self.last_host_ns.store(c.last_host_ns, Relaxed);
        self.first_host_ns.store(c.first_host_ns, Relaxed);
        self.realtime_steps.store(c.realtime_steps, Relaxed);
        self.realtime_minus_monotonic_ns
            .store(c.realtime_minus_monotonic_ns, Relaxed);
    }

    /// Host stamp (CLOCK_MONOTONIC ns) of the first datagram accepted from the sensor: what a
    /// replayed camera aligns its pacing with (`camera.replay_anchor = "lidar"`).
    pub fn first_host_ns(&self) -> Option<u64> {
        let t = self.first_host_ns.load(Relaxed);
        (t != 0).then_some(t)
    }

    /// Counts one datagram handed to the consumer, and its malformation if any.
    pub(crate) fn count_delivered(&self, malformed: Option<MalformedKind>) {
        self.delivered.fetch_add(1, Relaxed);
        if let Some(kind) = malformed {
            self.malformed[kind as usize].fetch_add(1, Relaxed);
        }
    }

    /// How the socket was set up (address, granted receive buffer).
    pub fn setup(&self) -> &SocketSetup {
        &self.setup
    }

    /// Datagrams read from the socket, from any source, including those dropped afterwards.
    pub fn datagrams(&self) -> u64 {
        self.datagrams.load(Relaxed)
    }

    /// Datagrams from the sensor placed in the ring.
    pub fn pushed(&self) -> u64 {
        self.pushed.load(Relaxed)
    }

    /// Datagrams the consumer has taken out of the ring.
    pub fn delivered(&self) -> u64 {
        self.delivered.load(Relaxed)
    }

    /// Datagrams the kernel dropped on this socket (its receive buffer was full), from the
    /// `SO_RXQ_OVFL` counter. The kernel reports the counter with the *next* datagram it
    /// queues, so drops after the last received datagram are not yet visible.
    pub fn kernel_drops(&self) -> u64 {
        self.kernel_drops.load(Relaxed)
    }

    /// Datagrams dropped because their source was not the configured sensor address.
    pub fn foreign_source_drops(&self) -> u64 {
        self.foreign_source_drops.load(Relaxed)
    }

    /// Datagrams from the sensor dropped because the ring was full (the consumer fell behind).
    pub fn ring_drops(&self) -> u64 {
        self.ring_drops.load(Relaxed)
    }

    /// Most slots ever occupied at once.
    pub fn ring_high_water(&self) -> u64 {
        self.ring_high_water.load(Relaxed)
    }

    /// Datagrams longer than a slot, stored cut to the slot's capacity.
    pub fn truncated(&self) -> u64 {
        self.truncated.load(Relaxed)
    }

    /// Delivered datagrams that are not a valid data packet, of `kind`.
    pub fn malformed(&self, kind: MalformedKind) -> u64 {
        self.malformed[kind as usize].load(Relaxed)
    }

    /// Every counter at once, as plain values for status output and the control socket.
    pub fn snapshot(&self) -> LidarReceiveSnapshot {
        let malformed: BTreeMap<String, u64> = MalformedKind::ALL
            .iter()
            .map(|&kind| (kind.name().to_owned(), self.malformed(kind)))
            .collect();
        let pushed = self.pushed();
        let delivered = self.delivered();
        LidarReceiveSnapshot {
            setup: self.setup.clone(),
            ring_slots: self.ring_slots,
            datagrams: self.datagrams(),
            bytes: self.bytes.load(Relaxed),
            pushed,
            delivered,
            queued: pushed.saturating_sub(delivered),
            kernel_drops: self.kernel_drops(),
            kernel_drop_counter: self.kernel_drop_counter.load(Relaxed),
            foreign_source_drops: self.foreign_source_drops(),
            ring_drops: self.ring_drops(),
            ring_high_water: self.ring_high_water(),
            truncated: self.truncated(),
            malformed_total: malformed.values().sum(),
            malformed,
            missing_kernel_stamps: self.missing_kernel_stamps.load(Relaxed),
            control_truncated: self.control_truncated.load(Relaxed),
            receive_errors: self.receive_errors.load(Relaxed),
            last_receive_errno: self.last_receive_errno.load(Relaxed),
            last_kernel_realtime_ns: self.last_kernel_realtime_ns.load(Relaxed),
            last_host_ns: self.last_host_ns.load(Relaxed),
            clock_at_start: self.clock_at_start,
            realtime_minus_monotonic_ns: self.realtime_minus_monotonic_ns.load(Relaxed),
            realtime_steps: self.realtime_steps.load(Relaxed),
        }
    }
}

/// The LIDAR receive counters at one moment, as plain serialisable values.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct LidarReceiveSnapshot {
    /// The socket: bound address, sensor filter, requested and granted receive buffer.
    pub setup: SocketSetup,
    /// Slots in the ring between the receive thread and the consumer.
    pub ring_slots: u64,
    /// Datagrams read from the socket, from any source.
    pub datagrams: u64,
    /// Payload bytes of those datagrams (their full length, even when truncated).
    pub bytes: u64,
    /// Datagrams from the sensor placed in the ring.
    pub pushed: u64,
    /// Datagrams the consumer took out of the ring.
    pub delivered: u64,
    /// Datagrams waiting in the ring (`pushed - delivered`).
    pub queued: u64,
    /// Datagrams the kernel dropped (receive buffer full), cumulative.
    pub kernel_drops: u64,
    /// The kernel's raw `SO_RXQ_OVFL` counter as last reported (32 bits, wraps).
    pub kernel_drop_counter: u32,
    /// Datagrams dropped for coming from an address other than the sensor's.
    pub foreign_source_drops: u64,
    /// Sensor datagrams dropped because the ring was full.
    pub ring_drops: u64,
    /// Most ring slots ever occupied at once.
    pub ring_high_water: u64,
    /// Datagrams longer than a slot, stored cut (and delivered flagged).
    pub truncated: u64,
    /// Delivered datagrams that are not a valid data packet, all kinds.
    pub malformed_total: u64,
    /// Delivered malformed datagrams by kind (`hal::velodyne::MalformedKind::name`), zeros
    /// included so the set of keys is stable.
    pub malformed: BTreeMap<String, u64>,
    /// Datagrams that came without a kernel receive stamp (stamped on arrival in user space).
    pub missing_kernel_stamps: u64,
    /// Datagrams whose control messages did not fit the buffer (`MSG_CTRUNC`).
    pub control_truncated: u64,
    /// Failed receive calls other than the read timeout.
    pub receive_errors: u64,
    /// errno of the last failed receive call, 0 if none.
    pub last_receive_errno: i32,
    /// Kernel receive stamp (CLOCK_REALTIME) of the latest datagram, ns since the epoch.
    pub last_kernel_realtime_ns: u64,
    /// The same stamp on the host timeline (CLOCK_MONOTONIC), ns.
    pub last_host_ns: u64,
    /// The realtime/monotonic offset sampled when the receiver started.
    pub clock_at_start: ClockOffset,
    /// The offset in use now (differs from the start after a wall-clock step).
    pub realtime_minus_monotonic_ns: i64,
    /// Wall-clock steps seen while receiving.
    pub realtime_steps: u64,
}
