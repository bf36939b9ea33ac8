//! Zero-copy publishing between acquisition and fusion over iceoryx2 0.10 shared memory.
//!
//! - [`schema`]: service names under `ipc.service_prefix`, the `#[repr(C)]` user headers, the
//!   limits the ports are built with and the memory they reserve.
//! - [`lidar_batch`]: the LIDAR batch payload (datagrams with their stamps, back to back).
//! - [`publisher`]: the daemon's side: one batch per drain burst of the LIDAR ring, one sample
//!   per camera frame, an event after each; never waits on a subscriber, counts failures.
//! - [`subscriber`]: the fusion side: [`LidarSubscriber`] and [`CameraSubscriber`], waits with
//!   a deadline, borrowed views, drops counted from sequence gaps, publisher death noticed.
//! - [`clock_service`]: `<prefix>/clock/models`, both sensors' clock models (fitted in the
//!   LIDAR writer and camera threads, published by the supervisor), and its subscriber.
//! - [`status_service`]: `<prefix>/daemon/status`, the status JSON once a second, and its
//!   subscriber.
//! - [`cleanup`]: removing what dead nodes (kill -9) left in `/dev/shm` and `/tmp/iceoryx2`.
//! - [`shm`]: the `/dev/shm` room check against the worst case the services reserve.
//! - [`termination`]: SIGTERM/SIGINT for subscriber processes (iceoryx2's handling is off).

pub mod cleanup;
pub mod clock_service;
pub mod lidar_batch;
pub mod publisher;
pub mod schema;
pub mod shm;
pub mod status_service;
pub mod subscriber;
pub mod termination;

pub use clock_service::{ClockModelsSample, ClockSubscriber, SharedClockModel};
pub use lidar_batch::{BatchPacket, LidarBatch, LidarBatchError, LidarBatchWriter};
pub use publisher::{CameraPublisher, IpcPublishers, IpcStats, IpcStatus, LidarPublisher};
pub use schema::{CameraFrameHeader, LidarBatchHeader, ServiceLayout};
pub use status_service::StatusSubscriber;
pub use subscriber::{CameraSubscriber, LidarSubscriber, SubscriberCounts, Wake};

/// Why a service, port or node could not be set up or used.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A node or service name iceoryx2 does not accept.
    #[error("iceoryx2 name {name:?}: {reason}")]
    Name {
        /// The name.
        name: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The node could not be created.
    #[error("creating the iceoryx2 node: {0}")]
    Node(String),
    /// A service could not be created or opened.
    #[error("service {service}: {reason}")]
    Service {
        /// The service's name.
        service: String,
        /// iceoryx2's reason.
        reason: String,
    },
    /// The service does not exist (yet): no publisher has created it.
    #[error(
        "service {0} does not exist: is the acquisition daemon running with this service_prefix?"
    )]
    NotFound(String),
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("service {service}: creating the {port}: {reason}")]
    Port {
        /// The service's name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// Receiving or waiting failed.
    #[error("service {service}: {what}: {reason}")]
    Receive {
        /// The service's name.
        service: String,
        /// What was being done.
        what: &'static str,
        /// iceoryx2's reason.
        reason: String,
    },
    /// `/dev/shm` cannot hold what the services reserve.
    #[error(
        "{path}: {free} bytes free, but the [ipc] services reserve up to {needed} bytes \
         (max_subscribers x buffers x max sample): enlarge it (mount -o remount,size=... {path}) \
         or lower ipc.max_subscribers / camera_buffer_frames / max_frame_bytes / \
         lidar_buffer_packets"
    )]
    ShmTooSmall {
        /// The shared-memory file system.
        path: String,
        /// Bytes available.
        free: u64,
        /// Bytes the services may use.
        needed: u64,
    },
    /// The shared-memory file system could not be examined.
    #[error("{path}: cannot read its free space: {source}")]
    ShmStat {
        /// The shared-memory file system.
        path: String,
        /// The reason.
        #[source]
        source: nix::Error,
    },
    /// Dead nodes could not be listed.
    #[error("listing iceoryx2 nodes: {0}")]
    List(String),
}

impl IpcError {
    /// A port of `service` that iceoryx2 would not create.
    pub(crate) fn port(service: &str, port: &'static str, e: impl std::fmt::Debug) -> IpcError {
        IpcError::Port {
            service: service.to_owned(),
            port,
            reason: format!("{e:?}"),
        }
    }

    /// A publish-subscribe service a subscriber could not open: [`IpcError::NotFound`] when
    /// no daemon has created it (the usual case: fusion started first), else iceoryx2's reason.
    pub(crate) fn open(
        service: &str,
        e: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError,
    ) -> IpcError {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
        match e {
            PublishSubscribeOpenError::DoesNotExist => IpcError::NotFound(service.to_owned()),
            e => IpcError::Service {
                service: service.to_owned(),
                reason: format!("{e:?}"),
            },
        }
    }
}
