//! The fusion side of the services: [`LidarSubscriber`] (packet batches) and
//! [`CameraSubscriber`] (frames).
//!
//! ```no_run
//! # fn main() -> Result<(), contract::IpcError> {
//! use contract::{LidarSubscriber, Wake};
//! let config = config::IpcConfig::default();
//! let mut lidar = LidarSubscriber::open(&config)?;
//! loop {
//!     match lidar.wait(lidar.deadline())? {
//!         Wake::Ready => while let Some(()) = lidar.receive(|_header, batch| {
//!             for packet in batch.packets() {
//!                 let (_bytes, _t_host_ns) = (packet.payload(), packet.t_host_ns());
//!             }
//!         })? {},
//!         Wake::Timeout => {}
//!         Wake::PublisherGone => break,
//!     }
//! }
//! # Ok(()) }
//! ```
//!
//! Waiting is event-driven: `wait` blocks in the event service's listener (`timed_wait`,
//! woken by the publisher's notify after each send, a unix datagram in iceoryx2 0.10) with the
//! caller's deadline; nothing sleeps and polls for samples.
//!
//! Every sample is read in place in shared memory and released when the closure returns.
//! Losses show as gaps in the publisher's sequence numbers and are counted exactly
//! ([`SubscriberCounts`]); a publisher that restarted (sequence back to 0) is counted too.

use std::time::Duration;

use config::IpcConfig;
use iceoryx2::port::listener::{Listener, ListenerWaitError};
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::builder::event::EventOpenError;
use iceoryx2::service::port_factory::publish_subscribe;
use serde::Serialize;

use crate::lidar_batch::LidarBatch;
use crate::schema::{self, CameraFrameHeader, IpcService, LidarBatchHeader, ServiceLayout};
use crate::IpcError;

/// What [`LidarSubscriber::wait`] / [`CameraSubscriber::wait`] found.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Wake {
    /// Samples are waiting: call `receive` until it returns `None`.
    Ready,
    /// Nothing arrived before the timeout; the publisher is alive.
    Timeout,
    /// Nothing arrived and the publisher is gone (stopped, or dead).
    PublisherGone,
}

/// What a subscriber received and lost so far.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize)]
pub struct SubscriberCounts {
    /// Samples received (batches or frames).
    pub samples: u64,
    /// Items in them (datagrams or frames).
    pub items: u64,
    /// Samples lost after the first one received: the publisher sent them but they were
    /// dropped before this subscriber read them (it fell behind by more than its buffer).
    pub dropped_samples: u64,
    /// Items in the lost samples.
    pub dropped_items: u64,
    /// Items the publisher had sent before the first sample this subscriber read. A
    /// subscriber that connected before they were sent lost them too (it fell behind before
    /// its first read); one that joined a running publisher never saw them. The
    /// subscriber cannot tell which: the caller, who knows when it connected, can.
    pub items_before_first: u64,
    /// Samples whose sequence number went backwards without a restart (should stay 0).
    pub out_of_order: u64,
    /// Times the publisher started over (sequence 0 after a later one).
    pub publisher_restarts: u64,
    /// Samples whose payload did not parse (should stay 0).
    pub malformed: u64,
}

impl SubscriberCounts {
    /// Counts one sample with publisher sequence `sequence` whose items start at item index
    /// `items_before` and number `items`, given what came before.
    fn observe(
        &mut self,
        expected: &mut Option<(u64, u64)>,
        sequence: u64,
        items_before: u64,
        items: u64,
    ) {
        match *expected {
            Some((next, next_items)) if sequence > next => {
                self.dropped_samples += sequence - next;
                self.dropped_items += items_before.saturating_sub(next_items);
            }
            Some((next, _)) if sequence < next => {
                if sequence == 0 {
                    self.publisher_restarts += 1;
                } else {
                    self.out_of_order += 1;
                }
            }
            Some(_) => {}
            None => self.items_before_first = items_before,
        }
        *expected = Some((sequence + 1, items_before + items));
        self.samples += 1;
        self.items += items;
    }
}

type PubSubService<H> = publish_subscribe::PortFactory<IpcService, [u8], H>;

/// One topic's ports and bookkeeping.
struct Topic<H: std::fmt::Debug + ZeroCopySend + 'static> {
    name: String,
    subscriber: Subscriber<IpcService, [u8], H>,
    listener: Listener<IpcService>,
    service: PubSubService<H>,
    node: Node<IpcService>,
    deadline: Duration,
    counts: SubscriberCounts,
    expected: Option<(u64, u64)>,
}

impl<H: std::fmt::Debug + ZeroCopySend + 'static> Topic<H> {
    fn open(config: &IpcConfig, name: String, node_name: &str) -> Result<Topic<H>, IpcError> {
        let node = schema::node(node_name)?;
        let service = node
            .service_builder(&schema::service_name(&name)?)
            .publish_subscribe::<[u8]>()
            .user_header::<H>()
            .open()
            .map_err(|e| IpcError::open(&name, e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::port(&name, "subscriber", e))?;
        let ready = ServiceLayout::ready(&name);
        let listener = node
            .service_builder(&schema::service_name(&ready)?)
            .event()
            .open()
            .map_err(|e| match e {
                // The daemon creates it just after the data service: not there yet.
                EventOpenError::DoesNotExist => IpcError::NotFound(ready.clone()),
                e => IpcError::service(&ready, e),
            })?
            .listener_builder()
            .create()
            .map_err(|e| IpcError::port(&ready, "listener", e))?;
        Ok(Topic {
            name,
            subscriber,
            listener,
            service,
            node,
            deadline: Duration::from_millis(config.wait_deadline_ms),
            counts: SubscriberCounts::default(),
            expected: None,
        })
    }

    fn has_samples(&self) -> Result<bool, IpcError> {
        self.subscriber
            .has_samples()
            .map_err(|e| self.receive_error("looking for samples", e))
    }

    fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError> {
        if self.has_samples()? {
            return Ok(Wake::Ready);
        }
        let woken = match self.listener.timed_wait(|_| {}, timeout) {
            Ok(n) => n > 0,
            // A signal the process handles itself (SIGTERM to `ipc listen`): let it look.
            Err(ListenerWaitError::InterruptSignal) => false,
            Err(e) => return Err(self.receive_error("waiting for a wake-up", e)),
        };
        if woken || self.has_samples()? {
            Ok(Wake::Ready)
        } else if self.publisher_gone() {
            Ok(Wake::PublisherGone)
        } else {
            Ok(Wake::Timeout)
        }
    }

    /// True if no publisher is registered, or every registered one belongs to a dead node
    /// (killed: its registration stays until someone cleans up).
    fn publisher_gone(&self) -> bool {
        let dynamic = self.service.dynamic_config();
        let mut nodes = Vec::new();
        dynamic.list_publishers(|p| {
            nodes.push(p.node_id);
            CallbackProgression::Continue
        });
        nodes.iter().all(|id| {
            matches!(
                Node::<IpcService>::state_of(self.node.config(), *id),
                Ok(None) | Ok(Some(NodeState::Dead(_)))
            )
        })
    }

    fn receive_error(
        &self,
        what: &'static str,
        e: impl std::error::Error + Send + Sync + 'static,
    ) -> IpcError {
        IpcError::receive(&self.name, what, e)
    }
}

/// Subscribes to `<prefix>/lidar/packets`: batches of datagrams with their stamps.
pub struct LidarSubscriber {
    topic: Topic<LidarBatchHeader>,
}

impl LidarSubscriber {
    /// Opens the service the daemon created ([`IpcError::NotFound`] until it has).
    pub fn open(config: &IpcConfig) -> Result<LidarSubscriber, IpcError> {
        Ok(LidarSubscriber {
            topic: Topic::open(
                config,
                config.service(schema::LIDAR_TOPIC),
                "truthcart-lidar-subscriber",
            )?,
        })
    }

    /// `ipc.wait_deadline_ms`: how long to wait before asking whether the publisher lives.
    pub fn deadline(&self) -> Duration {
        self.topic.deadline
    }

    /// Waits up to `timeout` for a batch (returns at once if one is waiting).
    pub fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError> {
        self.topic.wait(timeout)
    }

    /// Takes the oldest waiting batch, if any, and hands its header and payload view to `f`
    /// (the sample is released when `f` returns). A batch whose payload does not parse is
    /// counted in [`SubscriberCounts::malformed`] and reported as an error.
    pub fn receive<R>(
        &mut self,
        f: impl FnOnce(&LidarBatchHeader, LidarBatch<&[u8]>) -> R,
    ) -> Result<Option<R>, IpcError> {
        let topic = &mut self.topic;
        let Some(sample) = topic
            .subscriber
            .receive()
            .map_err(|e| topic.receive_error("receiving", e))?
        else {
            return Ok(None);
        };
        let header = *sample.user_header();
        topic.counts.observe(
            &mut topic.expected,
            header.batch_sequence,
            header.packets_before,
            u64::from(header.packet_count),
        );
        match LidarBatch::new_checked(sample.payload(), header.packet_count as usize) {
            Ok(batch) => Ok(Some(f(&header, batch))),
            Err(e) => {
                topic.counts.malformed += 1;
                Err(IpcError::MalformedBatch {
                    service: topic.name.clone(),
                    batch: header.batch_sequence,
                    source: e,
                })
            }
        }
    }

    /// What was received and lost so far.
    pub fn counts(&self) -> SubscriberCounts {
        self.topic.counts
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.topic.name
    }
}

/// Subscribes to `<prefix>/camera/frames`: one frame per sample.
pub struct CameraSubscriber {
    topic: Topic<CameraFrameHeader>,
}

impl CameraSubscriber {
    /// Opens the service the daemon created ([`IpcError::NotFound`] until it has).
    pub fn open(config: &IpcConfig) -> Result<CameraSubscriber, IpcError> {
        Ok(CameraSubscriber {
            topic: Topic::open(
                config,
                config.service(schema::CAMERA_TOPIC),
                "truthcart-camera-subscriber",
            )?,
        })
    }

    /// `ipc.wait_deadline_ms`.
    pub fn deadline(&self) -> Duration {
        self.topic.deadline
    }

    /// Waits up to `timeout` for a frame (returns at once if one is waiting).
    pub fn wait(&mut self, timeout: Duration) -> Result<Wake, IpcError> {
        self.topic.wait(timeout)
    }

    /// Takes the oldest waiting frame, if any, and hands its header and bytes to `f` (the
    /// sample is released when `f` returns).
    pub fn receive<R>(
        &mut self,
        f: impl FnOnce(&CameraFrameHeader, &[u8]) -> R,
    ) -> Result<Option<R>, IpcError> {
        let topic = &mut self.topic;
        let Some(sample) = topic
            .subscriber
            .receive()
            .map_err(|e| topic.receive_error("receiving", e))?
        else {
            return Ok(None);
        };
        let header = *sample.user_header();
        topic
            .counts
            .observe(&mut topic.expected, header.sequence, header.sequence, 1);
        Ok(Some(f(&header, sample.payload())))
    }

    /// What was received and lost so far.
    pub fn counts(&self) -> SubscriberCounts {
        self.topic.counts
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.topic.name
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_exactly_what_was_lost() {
        let mut c = SubscriberCounts::default();
        let mut expected = None;
        // Batches of 3, 2, (lost: 4, 1), 5.
        c.observe(&mut expected, 0, 0, 3);
        c.observe(&mut expected, 1, 3, 2);
        c.observe(&mut expected, 4, 10, 5);
        assert_eq!((c.samples, c.items), (3, 10));
        assert_eq!((c.dropped_samples, c.dropped_items), (2, 5));
        c.observe(&mut expected, 0, 0, 1);
        assert_eq!((c.publisher_restarts, c.out_of_order), (1, 0));
    }

    #[test]
    fn the_first_sample_is_the_baseline() {
        let mut c = SubscriberCounts::default();
        let mut expected = None;
        c.observe(&mut expected, 41, 900, 2);
        c.observe(&mut expected, 42, 902, 1);
        assert_eq!(c.dropped_samples, 0);
        assert_eq!(c.items, 3);
        assert_eq!(c.items_before_first, 900);
    }
}
