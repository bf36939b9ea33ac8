//! The slot ring between the receive thread and its consumer: a lock-free single-producer
//! single-consumer ring (ringbuf) of preallocated, fixed-size packet slots.
//!
//! The kernel writes each datagram straight into a vacant slot (no copy in user space); the
//! consumer reads it in place through [`ReceivedPacket`] and releases the slot when that guard
//! is dropped. Nothing is allocated after start. A consumer that finds the ring empty sleeps
//! until the receive thread pushes ([`super::wake`]), rather than polling.

use std::convert::Infallible;
use std::fmt;
use std::net::{Ipv4Addr, SocketAddr, SocketAddrV4};
use std::ops::Deref;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use contract::MAX_DATAGRAM_BYTES;
use hal::source::{LidarPacketMeta, LidarSource};
use hal::velodyne::{MalformedKind, Packet, PacketError, PAYLOAD_LEN};
use ringbuf::traits::{Consumer, Observer, Split};
use ringbuf::{HeapCons, HeapProd, HeapRb};

use super::stats::LidarStats;
use super::wake::{Wake, WakeWord, Waker};

// A slot holds the largest datagram a LIDAR batch carries (the contract's limit); longer
// datagrams are stored cut and flagged.
const _: () = assert!(MAX_DATAGRAM_BYTES >= PAYLOAD_LEN);

/// One received datagram and what the receive thread knew about it.
#[derive(Clone, Copy)]
pub struct PacketSlot {
    kernel_realtime_ns: u64,
    t_host_ns: u64,
    sequence: u64,
    kernel_drops: u64,
    source: SocketAddrV4,
    wire_len: u32,
    len: u16,
    bytes: [u8; MAX_DATAGRAM_BYTES],
}

impl PacketSlot {
    /// A slot holding nothing, the ring's initial contents.
    pub(crate) const EMPTY: PacketSlot = PacketSlot {
        kernel_realtime_ns: 0,
        t_host_ns: 0,
        sequence: 0,
        kernel_drops: 0,
        source: SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0),
        wire_len: 0,
        len: 0,
        bytes: [0; MAX_DATAGRAM_BYTES],
    };

    /// The stored payload: the whole datagram, or its first [`MAX_DATAGRAM_BYTES`] bytes
    /// when it was longer ([`PacketSlot::is_truncated`]).
    #[inline]
    pub fn payload(&self) -> &[u8] {
        &self.bytes[..usize::from(self.len)]
    }

    /// The datagram's length on the wire, bytes.
    #[inline]
    pub fn wire_len(&self) -> usize {
        self.wire_len as usize
    }

    /// True if the datagram was longer than a slot and only its start is stored.
    #[inline]
    pub fn is_truncated(&self) -> bool {
        self.wire_len as usize > usize::from(self.len)
    }

    /// The kernel's receive stamp (`SO_TIMESTAMPNS`, CLOCK_REALTIME), ns since the epoch.
    #[inline]
    pub fn kernel_realtime_ns(&self) -> u64 {
        self.kernel_realtime_ns
    }

    /// The receive stamp on the host timeline (CLOCK_MONOTONIC), ns.
    #[inline]
    pub fn t_host_ns(&self) -> u64 {
        self.t_host_ns
    }

    /// The sender's address and port.
    #[inline]
    pub fn source(&self) -> SocketAddrV4 {
        self.source
    }

    /// Index of this datagram among all datagrams the receive thread accepted from the sensor
    /// (0, 1, 2, ...): a jump between consecutive slots is the number of datagrams dropped
    /// there because the ring was full.
    #[inline]
    pub fn sequence(&self) -> u64 {
        self.sequence
    }

    /// The kernel's cumulative count of datagrams it dropped on the socket, as reported with
    /// this datagram: an increase since the previous slot is the number lost just before it.
    #[inline]
    pub fn kernel_drops(&self) -> u64 {
        self.kernel_drops
    }

    /// Where the receive thread points the kernel: the payload bytes of a slot.
    #[inline]
    pub(crate) fn payload_buffer(slot: *mut PacketSlot) -> *mut u8 {
        // SAFETY: only computes a field address of a slot the caller owns; nothing is read.
        unsafe { std::ptr::addr_of_mut!((*slot).bytes).cast() }
    }

    /// Fills in what the receive thread knows about the datagram the kernel wrote.
    #[allow(clippy::too_many_arguments)]
    #[inline]
    pub(crate) fn set_meta(
        &mut self,
        wire_len: usize,
        kernel_realtime_ns: u64,
        t_host_ns: u64,
        source: SocketAddrV4,
        sequence: u64,
        kernel_drops: u64,
    ) {
        self.len = wire_len.min(MAX_DATAGRAM_BYTES) as u16;
        self.wire_len = u32::try_from(wire_len).unwrap_or(u32::MAX);
        self.kernel_realtime_ns = kernel_realtime_ns;
        self.t_host_ns = t_host_ns;
        self.source = source;
        self.sequence = sequence;
        self.kernel_drops = kernel_drops;
    }

    /// Copies the first `len` payload bytes of `from` (a compaction step of the receive
    /// thread, after dropping a datagram from a foreign source in the middle of a batch).
    #[inline]
    pub(crate) fn copy_payload_from(&mut self, from: &PacketSlot, len: usize) {
        let len = len.min(MAX_DATAGRAM_BYTES);
        self.bytes[..len].copy_from_slice(&from.bytes[..len]);
    }
}

impl fmt::Debug for PacketSlot {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PacketSlot")
            .field("sequence", &self.sequence)
            .field("len", &self.len)
            .field("wire_len", &self.wire_len)
            .field("source", &self.source)
            .field("kernel_realtime_ns", &self.kernel_realtime_ns)
            .field("t_host_ns", &self.t_host_ns)
            .field("kernel_drops", &self.kernel_drops)
            .finish_non_exhaustive()
    }
}

/// A new ring of `slots` slots, split into the receive thread's and the consumer's ends.
///
/// Every slot is written once here, before any thread sees the ring: the memory is then
/// initialised for good (the kernel and the receive thread only ever overwrite it), so the
/// consumer may read slots as plain values, and the pages are faulted in now rather than on
/// the receive thread's first lap.
pub(crate) fn packet_ring(slots: usize) -> (HeapProd<PacketSlot>, HeapCons<PacketSlot>) {
    let prefilled: Box<[PacketSlot]> = vec![PacketSlot::EMPTY; slots].into_boxed_slice();
    let (producer, mut consumer) = HeapRb::from(prefilled).split();
    // From a full ring of empty slots to an empty ring whose vacant slots are initialised
    // memory (PacketSlot is Copy: "dropping" them leaves the bytes in place).
    consumer.clear();
    (producer, consumer)
}

/// The consumer's end of the LIDAR receive path: takes received datagrams out of the ring in
/// arrival order and validates each as a Velodyne data packet.
pub struct PacketConsumer {
    ring: HeapCons<PacketSlot>,
    stats: Arc<LidarStats>,
    receiving: Arc<AtomicBool>,
    wake: Arc<WakeWord>,
    local_port: u16,
}

impl PacketConsumer {
    pub(crate) fn new(
        ring: HeapCons<PacketSlot>,
        stats: Arc<LidarStats>,
        receiving: Arc<AtomicBool>,
        wake: Arc<WakeWord>,
        local_port: u16,
    ) -> PacketConsumer {
        PacketConsumer {
            ring,
            stats,
            receiving,
            wake,
            local_port,
        }
    }

    /// The oldest received datagram, if any, read in place; its slot is released when the
    /// returned guard is dropped. Validates it ([`Packet::new_checked`]) and counts a
    /// malformed one by kind; malformed datagrams are delivered all the same, flagged
    /// (nothing the sensor sent is thrown away).
    pub fn pop(&mut self) -> Option<ReceivedPacket<'_>> {
        let slot = self.ring.first()?;
        let check = Packet::new_checked(slot.payload()).map(|_| ());
        self.stats
            .count_delivered(check.err().map(|e: PacketError| e.kind()));
        Some(ReceivedPacket {
            ring: &self.ring,
            slot,
            check,
        })
    }

    /// Like [`PacketConsumer::pop`], but sleeps up to `timeout` for a datagram, woken by the
    /// receive thread's push. Returns `None` at the timeout, when a [`Waker`] interrupts the
    /// wait, or at once when the receiver has stopped and the ring is empty.
    pub fn pop_timeout(&mut self, timeout: Duration) -> Option<ReceivedPacket<'_>> {
        if self.ring.is_empty() {
            let ring = &self.ring;
            let receiving = &self.receiving;
            // The receive thread clears the flag only after its last push (and then wakes
            // this sleep), so "stopped and empty" is final.
            self.wake.sleep(timeout, || {
                !ring.is_empty() || !receiving.load(Ordering::Acquire)
            });
        }
        self.pop()
    }

    /// Sleeps up to `timeout` or until a [`Waker`] interrupts, whatever the ring holds: the
    /// wait of a thread with nothing to consume (the receiver has stopped) but other work to
    /// serve. Returns true if interrupted.
    pub fn wait_for_interrupt(&mut self, timeout: Duration) -> bool {
        self.wake.sleep(timeout, || false) == Wake::Interrupted
    }

    /// A handle that interrupts this consumer's waits (from any thread).
    pub fn waker(&self) -> Waker {
        Waker(self.wake.clone())
    }

    /// Datagrams waiting in the ring.
    pub fn len(&self) -> usize {
        self.ring.occupied_len()
    }

    /// True if no datagram is waiting.
    pub fn is_empty(&self) -> bool {
        self.ring.is_empty()
    }

    /// Slots in the ring.
    pub fn capacity(&self) -> usize {
        self.ring.capacity().get()
    }

    /// True while the receive thread runs (datagrams may still arrive).
    pub fn is_receiving(&self) -> bool {
        self.receiving.load(Ordering::Acquire)
    }

    /// The receive path's counters.
    pub fn stats(&self) -> &Arc<LidarStats> {
        &self.stats
    }
}

impl fmt::Debug for PacketConsumer {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("PacketConsumer")
            .field("queued", &self.len())
            .field("capacity", &self.capacity())
            .field("receiving", &self.is_receiving())
            .finish_non_exhaustive()
    }
}

/// The live receive path as a [`LidarSource`], so scan assembly, recording and tests run the
/// same code on the cart as on a replay: each call copies the next datagram into `buf`,
/// waiting for one while the receiver runs, and ends (`Ok(None)`) once it has stopped and
/// the ring is drained.
impl LidarSource for PacketConsumer {
    type Error = Infallible;

    fn next_packet(&mut self, buf: &mut [u8]) -> Result<Option<LidarPacketMeta>, Infallible> {
        let dst_port = self.local_port;
        loop {
            if let Some(packet) = self.pop_timeout(Duration::from_millis(100)) {
                let payload = packet.payload();
                let n = payload.len().min(buf.len());
                buf[..n].copy_from_slice(&payload[..n]);
                return Ok(Some(LidarPacketMeta {
                    len: packet.wire_len(),
                    t_host_ns: packet.t_host_ns(),
                    source: Some(SocketAddr::V4(packet.source())),
                    dst_port,
                }));
            }
            if !self.is_receiving() && self.ring.is_empty() {
                return Ok(None);
            }
        }
    }
}

/// A received datagram, borrowed in place from its ring slot until dropped.
pub struct ReceivedPacket<'a> {
    ring: &'a HeapCons<PacketSlot>,
    slot: &'a PacketSlot,
    check: Result<(), PacketError>,
}

impl ReceivedPacket<'_> {
    /// The datagram as a validated data-packet view, or why it is not one.
    pub fn packet(&self) -> Result<Packet<&[u8]>, PacketError> {
        self.check
            .map(|()| Packet::new_unchecked(self.slot.payload()))
    }

    /// What is wrong with the datagram as a data packet; `None` if it is a valid one.
    pub fn error(&self) -> Option<PacketError> {
        self.check.err()
    }

    /// The kind of malformation, for counting; `None` if the packet is valid.
    pub fn malformed(&self) -> Option<MalformedKind> {
        self.check.err().map(|e| e.kind())
    }

    /// The slot, with the receive stamps and the raw bytes.
    pub fn slot(&self) -> &PacketSlot {
        self.slot
    }
}

impl Deref for ReceivedPacket<'_> {
    type Target = PacketSlot;

    fn deref(&self) -> &PacketSlot {
        self.slot
    }
}

impl Drop for ReceivedPacket<'_> {
    fn drop(&mut self) {
        // SAFETY: `slot` is the ring's eldest occupied item (`pop` took it with `first`), no
        // reference to it outlives this guard, PacketSlot is Copy (nothing to drop), and
        // `pop` borrows the consumer mutably, so this is the only guard and the only reader.
        unsafe { self.ring.advance_read_index(1) };
    }
}

impl fmt::Debug for ReceivedPacket<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.debug_struct("ReceivedPacket")
            .field("slot", self.slot)
            .field("check", &self.check)
            .finish()
    }
}
