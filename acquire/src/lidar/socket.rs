//! The LIDAR data socket: bound, sized and switched to kernel receive stamps and drop counts.

use std::io;
use std::net::{IpAddr, Ipv4Addr, SocketAddrV4};

use config::LidarConfig;
use nix::sys::socket::{setsockopt, sockopt};
use serde::{Deserialize, Serialize};
use socket2::{Domain, Protocol, SockAddr, Socket, Type};

use super::{LidarReceiveError, ReceiverOptions};

/// Kernel buffer memory one 1206-byte datagram occupies on loopback (its skb truesize,
/// measured on this machine: a receive buffer reported as 2 MiB held 910 packets). NIC
/// drivers differ (page-sized receive buffers can double it); used only to tell the operator
/// roughly how long a stall the buffer covers.
const KERNEL_BYTES_PER_PACKET: u64 = 2304;

/// HDL-64E S2 data packets per second (one every 288 us).
const SENSOR_PACKETS_PER_S: f64 = 1e6 / 288.0;

/// How the data socket was set up, for status output and the run's record.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct SocketSetup {
    /// Address and port the socket is bound to (the real port when `lidar.port` was 0).
    pub local_address: SocketAddrV4,
    /// Datagrams from any other source address are dropped; `None` = any source.
    pub sensor_address: Option<Ipv4Addr>,
    /// Interface the socket is bound to (`SO_BINDTODEVICE`), if any.
    pub bind_device: Option<String>,
    /// `lidar.receive_buffer_bytes`: the kernel receive buffer asked for.
    pub receive_buffer_requested_bytes: u64,
    /// What the kernel granted, in the same units as the request: half of what
    /// `getsockopt(SO_RCVBUF)` reports, since Linux doubles the set value to cover its
    /// bookkeeping overhead.
    pub receive_buffer_granted_bytes: u64,
    /// What `getsockopt(SO_RCVBUF)` reports: the kernel's real limit on queued memory.
    pub receive_buffer_reported_bytes: u64,
    /// The request exceeded `net.core.rmem_max` and was forced past it (`SO_RCVBUFFORCE`,
    /// which needs CAP_NET_ADMIN).
    pub receive_buffer_forced: bool,
}

impl SocketSetup {
    /// Roughly how many HDL-64E datagrams the kernel buffer holds while nobody reads.
    pub fn buffered_packets_estimate(&self) -> u64 {
        self.receive_buffer_reported_bytes / KERNEL_BYTES_PER_PACKET
    }

    /// Roughly how long a stall of the receive thread the kernel buffer covers at the
    /// HDL-64E S2 packet rate, seconds.
    pub fn buffered_seconds_estimate(&self) -> f64 {
        self.buffered_packets_estimate() as f64 / SENSOR_PACKETS_PER_S
    }
}

/// Checks that an address from `[lidar]` is IPv4: the HDL-64E speaks nothing else, and an
/// IPv4-only socket keeps the receive path's source check to one address family.
pub(crate) fn ipv4(key: &'static str, address: IpAddr) -> Result<Ipv4Addr, LidarReceiveError> {
    match address {
        IpAddr::V4(ip) => Ok(ip),
        IpAddr::V6(_) => Err(LidarReceiveError::NotIpv4 { key, address }),
    }
}

/// Creates, configures and binds the data socket described by `[lidar]`.
pub(crate) fn open(
    config: &LidarConfig,
    options: &ReceiverOptions,
) -> Result<(Socket, SocketSetup), LidarReceiveError> {
    let bind = SocketAddrV4::new(
        ipv4("lidar.bind_address", config.bind_address)?,
        config.port,
    );
    let sensor_address = config
        .sensor_address
        .map(|ip| ipv4("lidar.sensor_address", ip))
        .transpose()?;
    let fail = |what: &'static str| {
        move |source: io::Error| LidarReceiveError::Socket {
            what,
            address: bind,
            source,
        }
    };

    let socket = Socket::new(Domain::IPV4, Type::DGRAM, Some(Protocol::UDP))
        .map_err(fail("creating the UDP socket"))?;
    if options.reuse_address {
        socket
            .set_reuse_address(true)
            .map_err(fail("setting SO_REUSEADDR"))?;
    }
    if let Some(device) = &config.bind_device {
        socket
            .bind_device(Some(device.as_bytes()))
            .map_err(|source| LidarReceiveError::BindDevice {
                device: device.clone(),
                source,
            })?;
    }
    let (granted, reported, forced) = size_receive_buffer(&socket, config.receive_buffer_bytes)
        .map_err(fail("setting SO_RCVBUF"))?;
    // Kernel receive stamps: the moment the datagram reached the host, not the later moment
    // this thread got to it (38 us median but 4 ms at p99 here). CLOCK_REALTIME only; see
    // hal::host_clock for the mapping onto the host timeline.
    setsockopt(&socket, sockopt::ReceiveTimestampns, &true)
        .map_err(io::Error::from)
        .map_err(fail("enabling SO_TIMESTAMPNS"))?;
    // The kernel's count of datagrams it dropped on this socket, delivered with each datagram.
    setsockopt(&socket, sockopt::RxqOvfl, &1)
        .map_err(io::Error::from)
        .map_err(fail("enabling SO_RXQ_OVFL"))?;
    // A blocked receive returns after this long, so the thread notices a stop request.
    socket
        .set_read_timeout(Some(options.read_timeout))
        .map_err(fail("setting SO_RCVTIMEO"))?;
    socket
        .bind(&SockAddr::from(bind))
        .map_err(fail("binding"))?;
    let local_address = socket
        .local_addr()
        .map_err(fail("reading the bound address"))?
        .as_socket_ipv4()
        .unwrap_or(bind);

    let setup = SocketSetup {
        local_address,
        sensor_address,
        bind_device: config.bind_device.clone(),
        receive_buffer_requested_bytes: config.receive_buffer_bytes,
        receive_buffer_granted_bytes: granted,
        receive_buffer_reported_bytes: reported,
        receive_buffer_forced: forced,
    };
    report_receive_buffer(&setup);
    Ok((socket, setup))
}

/// Asks for `requested` bytes of receive buffer; past `net.core.rmem_max` tries
/// `SO_RCVBUFFORCE` (works with CAP_NET_ADMIN, harmlessly refused without). Returns (granted
/// in request units, reported by the kernel, forced).
fn size_receive_buffer(socket: &Socket, requested: u64) -> io::Result<(u64, u64, bool)> {
    // setsockopt takes an int and the kernel doubles it: stay clear of the overflow.
    let ask = usize::try_from(requested)
        .unwrap_or(usize::MAX)
        .min(i32::MAX as usize / 2);
    socket.set_recv_buffer_size(ask)?;
    let mut reported = socket.recv_buffer_size()? as u64;
    let mut forced = false;
    if reported / 2 < ask as u64 && setsockopt(socket, sockopt::RcvBufForce, &ask).is_ok() {
        reported = socket.recv_buffer_size()? as u64;
        forced = true;
    }
    Ok((reported / 2, reported, forced))
}

/// Logs the receive buffer granted; warns, with the fix, when it is short of the request.
fn report_receive_buffer(setup: &SocketSetup) {
    let packets = setup.buffered_packets_estimate();
    let seconds = setup.buffered_seconds_estimate();
    if setup.receive_buffer_granted_bytes < setup.receive_buffer_requested_bytes {
        let rmem_max = std::fs::read_to_string("/proc/sys/net/core/rmem_max")
            .map(|s| s.trim().to_owned())
            .unwrap_or_else(|_| "?".to_owned());
        log::warn!(
            "lidar: receive buffer {granted} bytes granted of the {requested} requested \
             (lidar.receive_buffer_bytes; the kernel caps SO_RCVBUF at net.core.rmem_max = \
             {rmem_max}; getsockopt reports {reported}, twice the set value): about {packets} \
             packets or {seconds:.2} s of stall at the HDL-64E rate. Fix: sysctl -w \
             net.core.rmem_max={requested} (persist it in /etc/sysctl.d/), or give the \
             service CAP_NET_ADMIN, which lets it force the size",
            granted = setup.receive_buffer_granted_bytes,
            requested = setup.receive_buffer_requested_bytes,
            reported = setup.receive_buffer_reported_bytes,
        );
    } else {
        log::info!(
            "lidar: bound {}, receive buffer {} bytes{} (about {packets} packets or \
             {seconds:.2} s of stall at the HDL-64E rate)",
            setup.local_address,
            setup.receive_buffer_granted_bytes,
            if setup.receive_buffer_forced {
                " (forced past net.core.rmem_max)"
            } else {
                ""
            },
        );
    }
}
