//! The contract between the acquisition daemon and its subscribers (fusion, `truthcart ipc
//! listen`, monitors): everything both sides must agree on, and nothing else. The two
//! processes meet only through this crate and the run directory's layout
//! ([`hal::record::RunDir`]).
//!
//! - [`schema`]: the iceoryx2 service names under `ipc.service_prefix`, the `#[repr(C)]` user
//!   headers of their samples, the limits their ports are built with and the memory they
//!   reserve.
//! - [`lidar_batch`]: the LIDAR batch payload (datagrams with their stamps, back to back).
//! - [`subscriber`]: [`LidarSubscriber`] and [`CameraSubscriber`]: waits with a deadline,
//!   borrowed views, drops counted from sequence gaps, publisher death noticed.
//! - [`clock`]: `<prefix>/clock/models`, both sensors' clock models, and its subscriber.
//! - [`status`]: `<prefix>/daemon/status`, the status JSON once a second, and its subscriber.
//! - [`control`]: the control socket's protocol (requests, replies, the status schema) and
//!   its client.
//!
//! The daemon's side (publishers, the control server) is the `acquire` crate's.

pub mod clock;
pub mod control;
pub mod lidar_batch;
pub mod schema;
pub mod status;
pub mod subscriber;

pub use clock::{ClockModelsSample, ClockSubscriber};
pub use lidar_batch::{
    BatchPacket, LidarBatch, LidarBatchError, LidarBatchWriter, MAX_DATAGRAM_BYTES,
};
pub use schema::{CameraFrameHeader, LidarBatchHeader, ServiceLayout};
pub use status::StatusSubscriber;
pub use subscriber::{CameraSubscriber, LidarSubscriber, SubscriberCounts, Wake};

/// An error iceoryx2 returned, kept whole as the source of an [`IpcError`] (its own type,
/// so a caller can still downcast it, and its own text).
pub type Iceoryx2Error = Box<dyn std::error::Error + Send + Sync + 'static>;

/// Why a service, port or node could not be set up or used.
#[derive(Debug, thiserror::Error)]
pub enum IpcError {
    /// A node or service name iceoryx2 does not accept.
    #[error("iceoryx2 name {name:?}: {source}")]
    Name {
        /// The name.
        name: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// The node could not be created.
    #[error("creating the iceoryx2 node: {0}")]
    Node(#[source] Iceoryx2Error),
    /// A service could not be created or opened.
    #[error("service {service}: {source}")]
    Service {
        /// The service's name.
        service: String,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// The service does not exist (yet): no publisher has created it.
    #[error(
        "service {0} does not exist: is the acquisition daemon running with this service_prefix?"
    )]
    NotFound(String),
    /// A port (publisher, subscriber, notifier, listener) could not be created.
    #[error("service {service}: creating the {port}: {source}")]
    Port {
        /// The service's name.
        service: String,
        /// Which port.
        port: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// Receiving or waiting failed.
    #[error("service {service}: {what}: {source}")]
    Receive {
        /// The service's name.
        service: String,
        /// What was being done.
        what: &'static str,
        /// iceoryx2's error.
        #[source]
        source: Iceoryx2Error,
    },
    /// A LIDAR batch sample whose records do not parse (a publisher bug or a foreign
    /// publisher on the service): counted as malformed by the subscriber.
    #[error("service {service}: batch {batch}: {source}")]
    MalformedBatch {
        /// The service's name.
        service: String,
        /// The batch's sequence number.
        batch: u64,
        /// What is wrong with it.
        #[source]
        source: LidarBatchError,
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
    List(#[source] Iceoryx2Error),
}

impl IpcError {
    /// A port of `service` that iceoryx2 would not create.
    pub fn port(
        service: &str,
        port: &'static str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::Port {
            service: service.to_owned(),
            port,
            source: Box::new(e),
        }
    }

    /// A service iceoryx2 would not create or open.
    pub fn service(service: &str, e: impl std::error::Error + Send + Sync + 'static) -> IpcError {
        IpcError::Service {
            service: service.to_owned(),
            source: Box::new(e),
        }
    }

    /// Receiving from or waiting on `service` failed while doing `what`.
    pub fn receive(
        service: &str,
        what: &'static str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::Receive {
            service: service.to_owned(),
            what,
            source: Box::new(e),
        }
    }

    /// A publish-subscribe service a subscriber could not open: [`IpcError::NotFound`] when
    /// no daemon has created it (the usual case: fusion started first), else iceoryx2's error.
    pub fn open(
        service: &str,
        e: iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError,
    ) -> IpcError {
        use iceoryx2::service::builder::publish_subscribe::PublishSubscribeOpenError;
        match e {
            PublishSubscribeOpenError::DoesNotExist => IpcError::NotFound(service.to_owned()),
            e => IpcError::service(service, e),
        }
    }
}
