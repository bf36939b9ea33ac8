//! The receive thread: receive, stamp, push. Nothing else happens on it.
//!
//! Each lap is one `recvmmsg` that lets the kernel write up to a batch of datagrams straight
//! into vacant ring slots, then a pass over the batch reading each datagram's control
//! messages (kernel receive stamp, kernel drop counter) and source address, and one release
//! of the accepted slots to the consumer. No allocation (every buffer is made before the
//! loop), no lock (the ring is lock-free SPSC, counters are atomics), no syscall but the
//! receive itself (clock reads are vDSO calls; a failing socket is the one path that sleeps),
//! with one accepted exception: after a lap that pushed, a `FUTEX_WAKE` if the consumer is
//! asleep waiting for it ([`super::wake`]; a fence and a load when it is not).
//!
//! `libc::recvmmsg` is called directly rather than nix's `recvmmsg`: nix 0.30 reuses its
//! `MultiHeaders` without restoring `msg_controllen`, which the kernel overwrites on return
//! with the bytes it used, so after one datagram without a drop count every later one whose
//! drop counter *is* attached comes back `MSG_CTRUNC` and nix refuses to read any of its
//! control messages, losing the timestamp and the drop count exactly when drops happen
//! (reproduced here with nix 0.30.1; nix-rust/nix PR #2813, open). Owning the headers also
//! lets the kernel write into ring memory without an intermediate buffer.

use std::io;
use std::mem;
use std::net::{Ipv4Addr, SocketAddrV4};
use std::os::fd::{AsRawFd, RawFd};
use std::ptr;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use ringbuf::traits::{Observer, Producer};
use ringbuf::HeapProd;
use socket2::Socket;

use super::ring::PacketSlot;
use super::stats::{LidarStats, ReceiveCounts};
use super::wake::WakeWord;
use contract::MAX_DATAGRAM_BYTES;
use hal::host_clock::{monotonic_ns, realtime_ns, ClockOffset};

/// Most datagrams one `recvmmsg` may return (the batch option is clamped to this).
pub const MAX_BATCH: usize = 64;

/// Control-message space per datagram: a timestamp (32 bytes with its header) and a drop
/// counter (24) need 56; the rest is room for anything else someone enables on the socket,
/// so that never truncates the two that matter.
const CONTROL_BUFFER_BYTES: usize = 128;

/// How often the wall clock is checked for a step (see [`hal::host_clock`]).
const CLOCK_CHECK_INTERVAL_NS: u64 = 1_000_000_000;

/// How long the thread pauses after a failed receive that is not a timeout, so a broken
/// socket is counted rather than spun on.
const ERROR_BACKOFF: Duration = Duration::from_millis(10);

/// Control-message buffer, aligned like `cmsghdr` as CMSG_FIRSTHDR requires.
#[repr(C, align(8))]
#[derive(Clone, Copy)]
struct ControlBuffer([u8; CONTROL_BUFFER_BYTES]);

/// What the kernel said about one datagram besides its bytes.
struct DatagramMeta {
    /// Length on the wire (`MSG_TRUNC` makes the kernel report it even when cut).
    wire_len: usize,
    source: SocketAddrV4,
    kernel_realtime_ns: Option<u64>,
    drop_counter: Option<u32>,
    control_truncated: bool,
}

/// The `recvmmsg` headers, address and control buffers, allocated once per thread.
struct MessageHeaders {
    headers: Vec<libc::mmsghdr>,
    iovecs: Vec<libc::iovec>,
    names: Vec<libc::sockaddr_in>,
    controls: Vec<ControlBuffer>,
}

impl MessageHeaders {
    fn new(batch: usize) -> MessageHeaders {
        MessageHeaders {
            headers: (0..batch)
                // SAFETY: mmsghdr is a plain C struct (pointers, lengths, flags) for which
                // all-zero bytes (null pointers, zero lengths) are a valid value.
                .map(|_| unsafe { mem::zeroed::<libc::mmsghdr>() })
                .collect(),
            iovecs: (0..batch)
                // SAFETY: iovec is a plain C struct (a pointer and a length); all-zero bytes
                // (a null, empty buffer) are a valid value.
                .map(|_| unsafe { mem::zeroed::<libc::iovec>() })
                .collect(),
            names: (0..batch)
                // SAFETY: sockaddr_in is a plain C struct of integers; all-zero bytes are a
                // valid value (AF_UNSPEC, address 0.0.0.0, port 0).
                .map(|_| unsafe { mem::zeroed::<libc::sockaddr_in>() })
                .collect(),
            controls: vec![ControlBuffer([0; CONTROL_BUFFER_BYTES]); batch],
        }
    }

    /// Receives up to `targets.len()` datagrams, datagram `i` into slot `targets[i]`:
    /// blocks (up to the socket's read timeout) for the first, then takes what is queued.
    fn receive(&mut self, fd: RawFd, targets: &[*mut PacketSlot]) -> io::Result<usize> {
        let n = targets.len().min(self.headers.len());
        let iovecs = self.iovecs.as_mut_ptr();
        let names = self.names.as_mut_ptr();
        let controls = self.controls.as_mut_ptr();
        for (i, &slot) in targets[..n].iter().enumerate() {
            // Every field is set afresh: the kernel overwrites msg_namelen, msg_controllen and
            // msg_flags with what it returned (see the module notes).
            // SAFETY: i < n <= the length of every Vec; the pointers stay valid for the call.
            unsafe {
                *iovecs.add(i) = libc::iovec {
                    iov_base: PacketSlot::payload_buffer(slot).cast(),
                    iov_len: MAX_DATAGRAM_BYTES,
                };
                let h = &mut self.headers[i];
                h.msg_len = 0;
                h.msg_hdr.msg_name = names.add(i).cast();
                h.msg_hdr.msg_namelen = mem::size_of::<libc::sockaddr_in>() as libc::socklen_t;
                h.msg_hdr.msg_iov = iovecs.add(i);
                h.msg_hdr.msg_iovlen = 1;
                h.msg_hdr.msg_control = controls.add(i).cast();
                h.msg_hdr.msg_controllen = CONTROL_BUFFER_BYTES as _;
                h.msg_hdr.msg_flags = 0;
            }
        }
        // MSG_WAITFORONE: block for the first datagram only (SO_RCVTIMEO bounds that wait;
        // recvmmsg's own timeout argument is broken, see recvmmsg(2) BUGS). MSG_TRUNC: report
        // the real length of a datagram longer than the slot.
        // SAFETY: the first n headers point at live buffers of the lengths they state: slot
        // payloads the caller owns, and this struct's address and control buffers.
        let received = unsafe {
            libc::recvmmsg(
                fd,
                self.headers.as_mut_ptr(),
                n as libc::c_uint,
                (libc::MSG_WAITFORONE | libc::MSG_TRUNC) as _,
                ptr::null_mut(),
            )
        };
        if received < 0 {
            Err(io::Error::last_os_error())
        } else {
            Ok(received as usize)
        }
    }

    /// What the kernel reported with datagram `i` of the last [`MessageHeaders::receive`].
    fn meta(&self, i: usize) -> DatagramMeta {
        let h = &self.headers[i];
        let name = &self.names[i];
        let source = if h.msg_hdr.msg_namelen as usize >= mem::size_of::<libc::sockaddr_in>()
            && name.sin_family == libc::AF_INET as libc::sa_family_t
        {
            SocketAddrV4::new(
                Ipv4Addr::from(u32::from_be(name.sin_addr.s_addr)),
                u16::from_be(name.sin_port),
            )
        } else {
            SocketAddrV4::new(Ipv4Addr::UNSPECIFIED, 0)
        };
        let mut meta = DatagramMeta {
            wire_len: h.msg_len as usize,
            source,
            kernel_realtime_ns: None,
            drop_counter: None,
            control_truncated: h.msg_hdr.msg_flags & libc::MSG_CTRUNC != 0,
        };
        // SAFETY: the kernel filled msg_control with msg_controllen bytes of well-formed
        // control messages; CMSG_FIRSTHDR/NXTHDR stay inside them, and each payload is read
        // unaligned after checking that the message is long enough for it.
        unsafe {
            let mut cmsg = libc::CMSG_FIRSTHDR(&h.msg_hdr);
            while !cmsg.is_null() {
                let header = ptr::read_unaligned(cmsg);
                let data = libc::CMSG_DATA(cmsg);
                let len = header.cmsg_len as usize;
                if header.cmsg_level == libc::SOL_SOCKET {
                    if header.cmsg_type == libc::SCM_TIMESTAMPNS
                        && len >= libc::CMSG_LEN(mem::size_of::<libc::timespec>() as _) as usize
                    {
                        let ts = ptr::read_unaligned(data.cast::<libc::timespec>());
                        meta.kernel_realtime_ns =
                            Some(ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64);
                    } else if header.cmsg_type == libc::SO_RXQ_OVFL
                        && len >= libc::CMSG_LEN(mem::size_of::<u32>() as _) as usize
                    {
                        meta.drop_counter = Some(ptr::read_unaligned(data.cast::<u32>()));
                    }
                }
                cmsg = libc::CMSG_NXTHDR(&h.msg_hdr, cmsg);
            }
        }
        meta
    }
}

/// Everything the receive thread owns.
pub(crate) struct ReceiveThread {
    pub socket: Socket,
    pub ring: HeapProd<PacketSlot>,
    pub stats: Arc<LidarStats>,
    pub stop: Arc<AtomicBool>,
    pub receiving: Arc<AtomicBool>,
    pub wake: Arc<WakeWord>,
    pub sensor_address: Option<Ipv4Addr>,
    pub clock: ClockOffset,
    pub batch: usize,
}

/// Clears the "receiving" flag however the thread ends (a panic included), and wakes a
/// sleeping consumer, so it learns at once that no more datagrams will come.
struct ReceivingFlag(Arc<AtomicBool>, Arc<WakeWord>);

impl Drop for ReceivingFlag {
    fn drop(&mut self) {
        self.0.store(false, Ordering::Release);
        self.1.wake_if_sleeping();
    }
}

impl ReceiveThread {
    /// Runs until `stop` is set (noticed within one read timeout).
    pub fn run(mut self) {
        let _flag = ReceivingFlag(self.receiving.clone(), self.wake.clone());
        let fd = self.socket.as_raw_fd();
        let batch = self.batch.clamp(1, MAX_BATCH);
        let mut headers = MessageHeaders::new(batch);
        // Where datagrams go while the ring is full: still read, so the loss is counted here,
        // exactly and as the consumer's (a kernel drop would blame this thread), and pushed
        // after all if the consumer made room meanwhile.
        let mut overflow = vec![PacketSlot::EMPTY; batch];
        let mut counts = ReceiveCounts {
            realtime_minus_monotonic_ns: self.clock.realtime_minus_monotonic_ns,
            ..ReceiveCounts::default()
        };
        let mut last_drop_counter: u32 = 0;
        let mut next_clock_check_ns = monotonic_ns() + CLOCK_CHECK_INTERVAL_NS;
        let mut targets = [ptr::null_mut::<PacketSlot>(); MAX_BATCH];

        while !self.stop.load(Ordering::Acquire) {
            let (first, second) = self.ring.vacant_slices_mut();
            let vacant = first.len() + second.len();
            let into_ring = vacant > 0;
            let n = if into_ring { vacant.min(batch) } else { batch };
            if into_ring {
                let slots = first.iter_mut().chain(second.iter_mut());
                for (target, slot) in targets.iter_mut().zip(slots).take(n) {
                    *target = slot.as_mut_ptr();
                }
            } else {
                for (target, slot) in targets.iter_mut().zip(overflow.iter_mut()) {
                    *target = slot;
                }
            }

            let received = match headers.receive(fd, &targets[..n]) {
                Ok(received) => received,
                Err(e) => {
                    match e.kind() {
                        io::ErrorKind::WouldBlock
                        | io::ErrorKind::TimedOut
                        | io::ErrorKind::Interrupted => {}
                        _ => {
                            counts.receive_errors += 1;
                            counts.last_receive_errno = e.raw_os_error().unwrap_or(-1);
                            self.stats.publish_receive(&counts);
                            std::thread::sleep(ERROR_BACKOFF);
                        }
                    }
                    self.check_clock(&mut next_clock_check_ns, &mut counts);
                    continue;
                }
            };

            let pushed_before = counts.pushed;
            let mut accepted = 0;
            for (i, &target) in targets[..received].iter().enumerate() {
                let meta = headers.meta(i);
                counts.datagrams += 1;
                counts.bytes += meta.wire_len as u64;
                counts.control_truncated += u64::from(meta.control_truncated);
                // The kernel attaches its counter only once it is non-zero; it is 32 bits
                // and wraps, so it is accumulated by difference.
                if let Some(counter) = meta.drop_counter {
                    counts.kernel_drops += u64::from(counter.wrapping_sub(last_drop_counter));
                    last_drop_counter = counter;
                    counts.kernel_drop_counter = counter;
                }
                let kernel_realtime_ns = meta.kernel_realtime_ns.unwrap_or_else(|| {
                    counts.missing_kernel_stamps += 1;
                    realtime_ns()
                });
                let t_host_ns = self.clock.host_ns(kernel_realtime_ns);
                counts.last_kernel_realtime_ns = kernel_realtime_ns;
                counts.last_host_ns = t_host_ns;

                if self
                    .sensor_address
                    .is_some_and(|sensor| *meta.source.ip() != sensor)
                {
                    counts.foreign_source_drops += 1;
                    continue;
                }
                if counts.first_host_ns == 0 {
                    counts.first_host_ns = t_host_ns;
                }
                // Sensor datagrams before this one: pushed in earlier laps, accepted earlier in
                // this one, or dropped for a full ring.
                let sequence = counts.pushed + accepted as u64 + counts.ring_drops;
                counts.truncated += u64::from(meta.wire_len > MAX_DATAGRAM_BYTES);
                if !into_ring {
                    // SAFETY: `target` is an overflow slot of this thread, not otherwise
                    // referenced while the batch is handled.
                    let slot = unsafe { &mut *target };
                    slot.set_meta(
                        meta.wire_len,
                        kernel_realtime_ns,
                        t_host_ns,
                        meta.source,
                        sequence,
                        counts.kernel_drops,
                    );
                    // The consumer may have freed slots while this receive waited: keep what
                    // fits (a copy, on this rare path only), drop the rest.
                    if self.ring.try_push(*slot).is_ok() {
                        counts.pushed += 1;
                        let occupied = self.ring.occupied_len() as u64;
                        counts.ring_high_water = counts.ring_high_water.max(occupied);
                    } else {
                        counts.ring_drops += 1;
                    }
                    continue;
                }
                let slot = targets[accepted];
                // SAFETY: `slot` and `target` are distinct vacant ring slots (accepted < i)
                // owned by this thread until advance_write_index; their memory is
                // initialised (see ring::packet_ring) and nothing else references it.
                unsafe {
                    if accepted != i {
                        // A foreign datagram left a hole: move this one down so the accepted
                        // slots stay contiguous.
                        (*slot).copy_payload_from(&*target, meta.wire_len);
                    }
                    (*slot).set_meta(
                        meta.wire_len,
                        kernel_realtime_ns,
                        t_host_ns,
                        meta.source,
                        sequence,
                        counts.kernel_drops,
                    );
                }
                accepted += 1;
            }
            if accepted > 0 {
                counts.pushed += accepted as u64;
                let occupied = (self.ring.occupied_len() + accepted) as u64;
                counts.ring_high_water = counts.ring_high_water.max(occupied);
            }
            // The counts go out before the datagrams they count: a consumer that has popped a
            // datagram (an Acquire of the write index stored below) sees counters that
            // include it (the consumer, woken at once, is otherwise ahead of them).
            self.check_clock(&mut next_clock_check_ns, &mut counts);
            self.stats.publish_receive(&counts);
            if accepted > 0 {
                // SAFETY: the first `accepted` vacant slots were written above.
                unsafe { self.ring.advance_write_index(accepted) };
            }
            if counts.pushed != pushed_before {
                self.wake.wake_if_sleeping();
            }
        }
        self.stats.publish_receive(&counts);
    }

    /// Once a second: re-measures the realtime/monotonic offset and adopts it if the wall
    /// clock was stepped, so host stamps stay on CLOCK_MONOTONIC (stamps taken between the
    /// step and this check, at most a second's worth, carry the step).
    fn check_clock(&mut self, next_check_ns: &mut u64, counts: &mut ReceiveCounts) {
        let now = monotonic_ns();
        if now < *next_check_ns {
            return;
        }
        *next_check_ns = now + CLOCK_CHECK_INTERVAL_NS;
        let sample = ClockOffset::sample();
        if self.clock.stepped(&sample) {
            self.clock = sample;
            counts.realtime_steps += 1;
            counts.realtime_minus_monotonic_ns = sample.realtime_minus_monotonic_ns;
        }
    }
}

#[cfg(test)]
mod tests {
    use std::net::{IpAddr, UdpSocket};

    use ringbuf::traits::Consumer;

    use super::*;
    use crate::lidar::{ring, socket, ReceiverOptions};

    /// Queues `datagrams` (sender address, bytes) on a fresh socket *before* the receive
    /// thread starts, so its first `recvmmsg` takes them as one batch; runs the thread on a
    /// ring of `ring_slots` and returns what reached the ring and the final counts.
    fn receive_one_batch(
        sensor_address: Option<Ipv4Addr>,
        ring_slots: usize,
        datagrams: &[(Ipv4Addr, Vec<u8>)],
    ) -> (Vec<PacketSlot>, crate::lidar::LidarReceiveSnapshot) {
        let config = config::LidarConfig {
            bind_address: IpAddr::V4(Ipv4Addr::LOCALHOST),
            port: 0,
            sensor_address: sensor_address.map(IpAddr::V4),
            receive_buffer_bytes: 4 << 20,
            ..config::LidarConfig::default()
        };
        let options = ReceiverOptions::default();
        let (socket, setup) = socket::open(&config, &options).expect("socket");
        let destination = setup.local_address;
        for (ip, bytes) in datagrams {
            let sender = UdpSocket::bind((*ip, 0)).expect("sender");
            sender.send_to(bytes, destination).expect("send");
        }
        let clock = ClockOffset::sample();
        let stats = Arc::new(LidarStats::new(setup, ring_slots, clock));
        let (producer, mut consumer) = ring::packet_ring(ring_slots);
        let stop = Arc::new(AtomicBool::new(false));
        let thread = ReceiveThread {
            socket,
            ring: producer,
            stats: stats.clone(),
            stop: stop.clone(),
            receiving: Arc::new(AtomicBool::new(true)),
            wake: Arc::new(WakeWord::default()),
            sensor_address,
            clock,
            batch: MAX_BATCH,
        };
        let handle = std::thread::spawn(move || thread.run());
        let deadline = std::time::Instant::now() + Duration::from_secs(10);
        while stats.datagrams() < datagrams.len() as u64 && std::time::Instant::now() < deadline {
            std::thread::sleep(Duration::from_millis(1));
        }
        stop.store(true, Ordering::Release);
        handle.join().expect("receive thread");
        (consumer.pop_iter().collect(), stats.snapshot())
    }

    fn datagram(tag: u8, len: usize) -> Vec<u8> {
        (0..len).map(|i| tag ^ (i as u8)).collect()
    }

    /// Foreign datagrams in the middle of one batch leave no hole: the sensor's are moved
    /// down, bytes and metadata intact, in order.
    #[test]
    fn foreign_datagrams_inside_a_batch_are_squeezed_out() {
        let sensor = Ipv4Addr::LOCALHOST;
        let foreign = Ipv4Addr::new(127, 0, 0, 2);
        let plan = [
            (sensor, datagram(1, 1206)),
            (foreign, datagram(2, 1206)),
            (sensor, datagram(3, 100)),
            (foreign, datagram(4, 1206)),
            (foreign, datagram(5, 1206)),
            (sensor, datagram(6, 1500)),
            (sensor, datagram(7, 1206)),
        ];
        let (slots, stats) = receive_one_batch(Some(sensor), 16, &plan);
        let want: Vec<&Vec<u8>> = plan
            .iter()
            .filter(|(ip, _)| *ip == sensor)
            .map(|(_, b)| b)
            .collect();
        assert_eq!(slots.len(), want.len());
        for (i, (slot, bytes)) in slots.iter().zip(&want).enumerate() {
            let stored = bytes.len().min(MAX_DATAGRAM_BYTES);
            assert_eq!(slot.payload(), &bytes[..stored], "slot {i}");
            assert_eq!(slot.wire_len(), bytes.len());
            assert_eq!(slot.sequence(), i as u64);
            assert_eq!(*slot.source().ip(), sensor);
        }
        assert!(slots[2].is_truncated());
        assert_eq!((stats.datagrams, stats.foreign_source_drops), (7, 3));
        assert_eq!((stats.pushed, stats.truncated, stats.ring_drops), (4, 1, 0));
    }

    /// A batch larger than the ring: what fits is kept in order, the rest counted as ring
    /// drops, and the sequence numbers run on across the dropped ones.
    #[test]
    fn a_batch_larger_than_the_ring_drops_the_excess() {
        let plan: Vec<_> = (0..10)
            .map(|i| (Ipv4Addr::LOCALHOST, datagram(i, 1206)))
            .collect();
        let (slots, stats) = receive_one_batch(None, 4, &plan);
        assert_eq!(slots.len(), 4);
        for (i, slot) in slots.iter().enumerate() {
            assert_eq!(slot.payload(), &plan[i].1[..]);
            assert_eq!(slot.sequence(), i as u64);
        }
        assert_eq!(
            (stats.pushed, stats.ring_drops, stats.ring_high_water),
            (4, 6, 4)
        );
    }
}
