//! `<prefix>/daemon/status`: the daemon's status JSON (the same document `truthcart status
//! --json` returns, see [`crate::control`]) published once a second, for monitors that
//! would rather subscribe than poll the control socket, and its subscriber.
//!
//! The payload is the JSON's bytes (a `[u8]` slice, at most [`MAX_STATUS_BYTES`]); a
//! document that does not fit is counted and not sent, never cut. The service keeps the
//! latest sample as history, so a subscriber that connects gets it at once.

use config::IpcConfig;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use crate::schema::{self, IpcService};
use crate::IpcError;

/// Topic of the status under the prefix.
pub const STATUS_TOPIC: &str = "daemon/status";
/// The largest status document published, bytes (a status is ~3 KiB).
pub const MAX_STATUS_BYTES: usize = 64 * 1024;
/// Samples a status subscriber may hold unread.
pub const STATUS_BUFFER: usize = 4;

/// User header of a status sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("truthcart::StatusHeader")]
pub struct StatusHeader {
    /// 0, 1, 2, ... per sample since the publisher started.
    pub sequence: u64,
    /// When the sample was published, CLOCK_MONOTONIC ns.
    pub published_host_ns: u64,
}

/// The service's port factory.
pub type StatusService = publish_subscribe::PortFactory<IpcService, [u8], StatusHeader>;

/// Shared memory one status publisher reserves at most, bytes (every subscriber's buffer
/// and borrowed sample, its history and its loan, each of the largest document).
pub fn reserved_bytes(max_subscribers: usize) -> u64 {
    ((max_subscribers * (STATUS_BUFFER + 1) + 2)
        * (MAX_STATUS_BYTES + std::mem::size_of::<StatusHeader>() + 64)) as u64
}

/// A subscriber of `<prefix>/daemon/status` that keeps the latest document.
pub struct StatusSubscriber {
    subscriber: Subscriber<IpcService, [u8], StatusHeader>,
    _service: StatusService,
    _node: Node<IpcService>,
    name: String,
    latest: Vec<u8>,
    latest_header: Option<StatusHeader>,
    /// Samples received.
    pub samples: u64,
    /// Samples lost (gaps in the sequence).
    pub dropped: u64,
}

impl std::fmt::Debug for StatusSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("StatusSubscriber")
            .field("name", &self.name)
            .field("samples", &self.samples)
            .finish_non_exhaustive()
    }
}

impl StatusSubscriber {
    /// Opens the service `[ipc]` names (its own node); [`IpcError::NotFound`] if no daemon
    /// has created it yet.
    pub fn open(config: &IpcConfig) -> Result<StatusSubscriber, IpcError> {
        let name = config.service(STATUS_TOPIC);
        let node = schema::node("truthcart-status-subscriber")?;
        let service = node
            .service_builder(&schema::service_name(&name)?)
            .publish_subscribe::<[u8]>()
            .user_header::<StatusHeader>()
            .open()
            .map_err(|e| IpcError::open(&name, e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::port(&name, "subscriber", e))?;
        Ok(StatusSubscriber {
            subscriber,
            _service: service,
            _node: node,
            name,
            latest: Vec::new(),
            latest_header: None,
            samples: 0,
            dropped: 0,
        })
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Reads everything waiting; returns the latest document ever received (its header and
    /// bytes), `None` before the first.
    pub fn receive_latest(&mut self) -> Result<Option<(StatusHeader, &[u8])>, IpcError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    let header = *sample.user_header();
                    if let Some(last) = self.latest_header {
                        self.dropped += header.sequence.saturating_sub(last.sequence + 1);
                    }
                    self.latest.clear();
                    self.latest.extend_from_slice(sample.payload());
                    self.latest_header = Some(header);
                    self.samples += 1;
                }
                Ok(None) => break,
                Err(e) => return Err(IpcError::receive(&self.name, "receive", e)),
            }
        }
        Ok(self.latest_header.map(|h| (h, self.latest.as_slice())))
    }
}
