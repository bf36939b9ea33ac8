//! The LIDAR receive path: the Velodyne's UDP data packets from the socket to a consumer.
//!
//! ```text
//!  socket (SO_RCVBUF, SO_TIMESTAMPNS, SO_RXQ_OVFL)
//!    │  recvmmsg, straight into ring slots           receive thread: receive, stamp, push,
//!    ▼                                                wake the consumer if it sleeps
//!  ring of preallocated PacketSlots (lock-free SPSC)  full ring: datagram counted, not kept
//!    │
//!    ▼
//!  PacketConsumer::pop -> ReceivedPacket             consumer: validate, count by kind;
//!                                                     sleeps on a futex while empty
//! ```
//!
//! - [`socket`]: binds and sizes the socket, turns on kernel stamps and drop counts.
//! - [`receiver`]: the receive thread.
//! - [`ring`]: the slot ring and its consumer end.
//! - [`wake`]: how a consumer sleeps on an empty ring and the receive thread wakes it.
//! - [`stats`]: the counters, and their serialisable snapshot.
//!
//! ```no_run
//! use acquire::lidar::LidarReceiver;
//! let (receiver, mut packets) = LidarReceiver::start(&config::LidarConfig::default())?;
//! while let Some(packet) = packets.pop_timeout(std::time::Duration::from_secs(1)) {
//!     match packet.packet() {
//!         Ok(p) => println!("{} ns: azimuth {}", packet.t_host_ns(), p.azimuth_centideg(0)),
//!         Err(e) => println!("malformed ({e}), {} bytes kept raw", packet.payload().len()),
//!     }
//! }
//! receiver.stop()?;
//! # Ok::<(), acquire::lidar::LidarReceiveError>(())
//! ```

pub mod receiver;
pub mod ring;
pub mod socket;
pub mod stats;
pub mod wake;

use std::io;
use std::net::{IpAddr, SocketAddrV4};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::thread::JoinHandle;
use std::time::Duration;

use config::LidarConfig;
use thiserror::Error;

pub use receiver::MAX_BATCH;
pub use ring::{PacketConsumer, PacketSlot, ReceivedPacket};
pub use socket::SocketSetup;
pub use stats::{LidarReceiveSnapshot, LidarStats};
pub use wake::Waker;

use hal::host_clock::ClockOffset;

/// Settings of the receive path that `[lidar]` does not (yet) have.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ReceiverOptions {
    /// Slots in the ring between the receive thread and the consumer: how far the consumer
    /// may fall behind before datagrams are dropped. The default 8192 slots (12 MiB) hold
    /// 2.4 s of HDL-64E S2 packets.
    pub ring_slots: usize,
    /// Datagrams one `recvmmsg` may return, 1..=[`MAX_BATCH`]. At the sensor rate nearly
    /// every call returns one; a batch matters when catching up after a stall.
    pub batch: usize,
    /// Longest a receive blocks: the receive thread notices [`LidarReceiver::stop`] within
    /// this time.
    pub read_timeout: Duration,
    /// Set SO_REUSEADDR, so another program (VeloView, a second receiver) can bind the port
    /// too: the sensor broadcasts, and every such socket gets its own copy. (Had the sensor a
    /// unicast destination, the kernel would hand each datagram to only one of them.)
    pub reuse_address: bool,
}

impl Default for ReceiverOptions {
    fn default() -> Self {
        ReceiverOptions {
            ring_slots: 8192,
            batch: 32,
            read_timeout: Duration::from_millis(100),
            reuse_address: true,
        }
    }
}

/// Why the receive path could not start or did not stop cleanly.
#[derive(Debug, Error)]
pub enum LidarReceiveError {
    /// An address in `[lidar]` is IPv6; the Velodyne speaks IPv4 only.
    #[error("{key} = {address}: the Velodyne speaks IPv4 only; give an IPv4 address")]
    NotIpv4 {
        /// The config key (`lidar.bind_address`, `lidar.sensor_address`).
        key: &'static str,
        /// The address given.
        address: IpAddr,
    },
    /// A socket call failed.
    #[error("lidar socket {address}: {what}")]
    Socket {
        /// What was being done.
        what: &'static str,
        /// The address being bound.
        address: SocketAddrV4,
        /// The OS error.
        source: io::Error,
    },
    /// `SO_BINDTODEVICE` failed (no such interface, or not permitted).
    #[error("lidar.bind_device = {device:?}: cannot bind the socket to that interface")]
    BindDevice {
        /// The interface name.
        device: String,
        /// The OS error.
        source: io::Error,
    },
    /// A [`ReceiverOptions`] value is out of range.
    #[error("receiver option {option} = {value}: {expected}")]
    Option {
        /// Which option.
        option: &'static str,
        /// Its value.
        value: String,
        /// What it must be.
        expected: &'static str,
    },
    /// The receive thread could not be started.
    #[error("starting the lidar receive thread")]
    Spawn(#[source] io::Error),
    /// The receive thread panicked (a bug: it is the only way it ends other than `stop`).
    #[error("the lidar receive thread panicked")]
    Panicked,
}

/// The running LIDAR receive path: owns the receive thread. Dropping it stops the thread;
/// [`LidarReceiver::stop`] does the same and reports how it ended.
#[derive(Debug)]
pub struct LidarReceiver {
    stop: Arc<AtomicBool>,
    thread: Option<JoinHandle<()>>,
    stats: Arc<LidarStats>,
    local_address: SocketAddrV4,
}

impl LidarReceiver {
    /// Starts receiving as `[lidar]` says (bind address and port, sensor address, bind
    /// device, receive buffer), with default [`ReceiverOptions`]. Returns the receiver and
    /// the consumer end of its ring.
    pub fn start(
        config: &LidarConfig,
    ) -> Result<(LidarReceiver, PacketConsumer), LidarReceiveError> {
        LidarReceiver::start_with(config, &ReceiverOptions::default())
    }

    /// [`LidarReceiver::start`] with explicit options.
    pub fn start_with(
        config: &LidarConfig,
        options: &ReceiverOptions,
    ) -> Result<(LidarReceiver, PacketConsumer), LidarReceiveError> {
        check_options(options)?;
        let (socket, setup) = socket::open(config, options)?;
        let local_address = setup.local_address;
        let sensor_address = setup.sensor_address;
        // Sampled once, before the first datagram, and kept in the stats: every host stamp
        // of the run is `kernel stamp - this offset` (until a wall-clock step, if any).
        let clock = ClockOffset::sample();
        let stats = Arc::new(LidarStats::new(setup, options.ring_slots, clock));
        let (producer, consumer) = ring::packet_ring(options.ring_slots);
        let stop = Arc::new(AtomicBool::new(false));
        let receiving = Arc::new(AtomicBool::new(true));
        let wake = Arc::new(wake::WakeWord::default());
        let thread = receiver::ReceiveThread {
            socket,
            ring: producer,
            stats: stats.clone(),
            stop: stop.clone(),
            receiving: receiving.clone(),
            wake: wake.clone(),
            sensor_address,
            clock,
            batch: options.batch,
        };
        let handle = std::thread::Builder::new()
            .name("lidar-receive".to_owned())
            .spawn(move || thread.run())
            .map_err(LidarReceiveError::Spawn)?;
        let consumer = PacketConsumer::new(
            consumer,
            stats.clone(),
            receiving,
            wake,
            local_address.port(),
        );
        Ok((
            LidarReceiver {
                stop,
                thread: Some(handle),
                stats,
                local_address,
            },
            consumer,
        ))
    }

    /// The address the socket is bound to (the real port when `lidar.port` was 0).
    pub fn local_address(&self) -> SocketAddrV4 {
        self.local_address
    }

    /// The receive path's counters.
    pub fn stats(&self) -> &Arc<LidarStats> {
        &self.stats
    }

    /// Stops the receive thread (within one read timeout) and waits for it. Datagrams
    /// already in the ring stay there for the consumer; the socket is closed.
    pub fn stop(mut self) -> Result<(), LidarReceiveError> {
        self.shut_down()
    }

    fn shut_down(&mut self) -> Result<(), LidarReceiveError> {
        self.stop.store(true, Ordering::Release);
        match self.thread.take() {
            Some(handle) => handle.join().map_err(|_| LidarReceiveError::Panicked),
            None => Ok(()),
        }
    }
}

impl Drop for LidarReceiver {
    fn drop(&mut self) {
        if self.shut_down().is_err() {
            log::error!("lidar: the receive thread panicked");
        }
    }
}

fn check_options(options: &ReceiverOptions) -> Result<(), LidarReceiveError> {
    let bad = |option, value: String, expected| {
        Err(LidarReceiveError::Option {
            option,
            value,
            expected,
        })
    };
    if options.ring_slots == 0 {
        return bad("ring_slots", "0".into(), "at least 1");
    }
    if !(1..=MAX_BATCH).contains(&options.batch) {
        return bad("batch", options.batch.to_string(), "1 to 64");
    }
    if options.read_timeout.is_zero() || options.read_timeout > Duration::from_secs(10) {
        return bad(
            "read_timeout",
            format!("{:?}", options.read_timeout),
            "above zero and at most 10 s",
        );
    }
    Ok(())
}
