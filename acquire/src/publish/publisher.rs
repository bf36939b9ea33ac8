//! The daemon's side of the services: the LIDAR batch publisher (fed by the LIDAR writer
//! thread, one batch per drain burst), the camera frame publisher (fed by the camera thread,
//! one sample per frame), and what the status reports about them.
//!
//! Acquisition never waits on a subscriber: the services overflow safely (a slow subscriber
//! loses its oldest samples), and a failed loan, send or notify is counted and logged at most
//! every [`FAILURE_LOG_INTERVAL`], never fatal.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::IpcConfig;
use hal::source::CameraFrameMeta;
use iceoryx2::port::notifier::Notifier;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::{event, publish_subscribe};
use serde::Serialize;

use super::cleanup::StaleCleanup;
use super::clock::ClockPublisher;
use super::status::StatusPublisher;
use crate::lidar::PacketSlot;
use contract::lidar_batch::{BatchPacketFields, LidarBatchWriter};
use contract::schema::{
    self, CameraFrameHeader, IpcService, LidarBatchHeader, ServiceLayout, PUBLISHER_LOANED_SAMPLES,
    SUBSCRIBER_BORROWED_SAMPLES,
};
use contract::{IpcError, MAX_DATAGRAM_BYTES};
use hal::host_clock::monotonic_ns;

/// Failures of one publisher are logged at most this often (with the count in between).
pub const FAILURE_LOG_INTERVAL: Duration = Duration::from_secs(10);

/// The iceoryx2 node's name for the daemon.
pub const DAEMON_NODE_NAME: &str = "truthcart-acquire";

type PubSubService<H> = publish_subscribe::PortFactory<IpcService, [u8], H>;

/// Counters of both publishers (shared with the supervisor for status).
#[derive(Debug, Default)]
pub struct IpcStats {
    /// LIDAR batches sent.
    pub lidar_batches: AtomicU64,
    /// Datagrams in those batches.
    pub lidar_packets: AtomicU64,
    /// Camera frames sent.
    pub camera_frames: AtomicU64,
    /// Loans, sends or notifies that failed (the sample is lost for every subscriber).
    pub publish_failures: AtomicU64,
    /// Camera frames longer than `ipc.max_frame_bytes` (not published).
    pub oversize_frames: AtomicU64,
}

/// The `ipc` object of the status JSON.
#[derive(Debug, Clone, Serialize)]
pub struct IpcStatus {
    /// Service names: LIDAR, camera, clock models, daemon status.
    pub services: Vec<String>,
    /// Subscribers connected to the LIDAR service.
    pub lidar_subscribers: usize,
    /// Subscribers connected to the camera service.
    pub camera_subscribers: usize,
    /// LIDAR batches sent.
    pub lidar_batches_published: u64,
    /// Datagrams in those batches.
    pub lidar_packets_published: u64,
    /// Camera frames sent.
    pub camera_frames_published: u64,
    /// Failed loans, sends and notifies.
    pub publish_failures: u64,
    /// Camera frames too long for `ipc.max_frame_bytes`.
    pub oversize_frames: u64,
    /// Shared memory the services may use, bytes.
    pub reserved_shm_bytes: u64,
    /// What the start-up cleanup of dead nodes did.
    pub stale: StaleCleanup,
    /// Clock-model samples sent.
    pub clock_models_published: u64,
    /// Status documents sent.
    pub status_published: u64,
    /// Status documents too large to publish.
    pub status_oversize: u64,
}

/// The daemon's node and services; the publishers themselves go to their threads.
pub struct IpcPublishers {
    // Declared before the node: ports and services go first.
    clock: ClockPublisher,
    status: StatusPublisher,
    lidar: PubSubService<LidarBatchHeader>,
    camera: PubSubService<CameraFrameHeader>,
    _node: Node<IpcService>,
    layout: ServiceLayout,
    stats: Arc<IpcStats>,
    stale: StaleCleanup,
}

impl std::fmt::Debug for IpcPublishers {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IpcPublishers")
            .field("layout", &self.layout)
            .finish_non_exhaustive()
    }
}

impl IpcPublishers {
    /// Creates the node, both services with their event services, and both publishers.
    /// `stale` is what the cleanup before found (reported in status).
    pub fn create(
        config: &IpcConfig,
        stale: StaleCleanup,
    ) -> Result<(IpcPublishers, LidarPublisher, CameraPublisher), IpcError> {
        let layout = ServiceLayout::new(config);
        let node = schema::node(DAEMON_NODE_NAME)?;
        let stats = Arc::new(IpcStats::default());

        let lidar = pub_sub::<LidarBatchHeader>(
            &node,
            &layout.lidar,
            &layout,
            layout.lidar_buffer_batches,
        )?;
        let lidar_publisher = lidar
            .publisher_builder()
            .initial_max_slice_len(layout.max_batch_bytes())
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(PUBLISHER_LOANED_SAMPLES)
            .create()
            .map_err(|e| IpcError::port(&layout.lidar, "publisher", e))?;
        let lidar_notifier = notifier(&node, &layout.lidar, &layout)?;

        let camera = pub_sub::<CameraFrameHeader>(
            &node,
            &layout.camera,
            &layout,
            layout.camera_buffer_frames,
        )?;
        let camera_publisher = camera
            .publisher_builder()
            .initial_max_slice_len(layout.max_frame_bytes)
            .allocation_strategy(AllocationStrategy::Static)
            .max_loaned_samples(PUBLISHER_LOANED_SAMPLES)
            .create()
            .map_err(|e| IpcError::port(&layout.camera, "publisher", e))?;
        let camera_notifier = notifier(&node, &layout.camera, &layout)?;
        let clock = ClockPublisher::create(&node, &layout.clock, layout.max_subscribers)?;
        let status = StatusPublisher::create(&node, &layout.status, layout.max_subscribers)?;

        let lidar_port = LidarPublisher {
            publisher: lidar_publisher,
            notifier: lidar_notifier,
            batch: LidarBatchWriter::new(layout.lidar_batch_packets, MAX_DATAGRAM_BYTES),
            first_packet_sequence: 0,
            batch_sequence: 0,
            packets_before: 0,
            stats: stats.clone(),
            failures: FailureLog::new(layout.lidar.clone()),
        };
        let camera_port = CameraPublisher {
            publisher: camera_publisher,
            notifier: camera_notifier,
            max_frame_bytes: layout.max_frame_bytes,
            sequence: 0,
            stats: stats.clone(),
            failures: FailureLog::new(layout.camera.clone()),
        };
        Ok((
            IpcPublishers {
                clock,
                status,
                lidar,
                camera,
                _node: node,
                layout,
                stats,
                stale,
            },
            lidar_port,
            camera_port,
        ))
    }

    /// The counters both publishers update.
    pub fn stats(&self) -> &Arc<IpcStats> {
        &self.stats
    }

    /// The names and limits in use.
    pub fn layout(&self) -> &ServiceLayout {
        &self.layout
    }

    /// The publisher of `<prefix>/clock/models` (the supervisor's).
    pub fn clock(&mut self) -> &mut ClockPublisher {
        &mut self.clock
    }

    /// The publisher of `<prefix>/daemon/status` (the supervisor's).
    pub fn status_publisher(&mut self) -> &mut StatusPublisher {
        &mut self.status
    }

    /// The `ipc` object of the status JSON.
    pub fn status(&self) -> IpcStatus {
        let s = &self.stats;
        IpcStatus {
            services: vec![
                self.layout.lidar.clone(),
                self.layout.camera.clone(),
                self.layout.clock.clone(),
                self.layout.status.clone(),
            ],
            lidar_subscribers: self.lidar.dynamic_config().number_of_subscribers(),
            camera_subscribers: self.camera.dynamic_config().number_of_subscribers(),
            lidar_batches_published: s.lidar_batches.load(Ordering::Relaxed),
            lidar_packets_published: s.lidar_packets.load(Ordering::Relaxed),
            camera_frames_published: s.camera_frames.load(Ordering::Relaxed),
            publish_failures: s.publish_failures.load(Ordering::Relaxed),
            oversize_frames: s.oversize_frames.load(Ordering::Relaxed),
            reserved_shm_bytes: self.layout.reserved_bytes(),
            stale: self.stale,
            clock_models_published: self.clock.published(),
            status_published: self.status.published(),
            status_oversize: self.status.oversize,
        }
    }
}

fn pub_sub<H: std::fmt::Debug + ZeroCopySend>(
    node: &Node<IpcService>,
    name: &str,
    layout: &ServiceLayout,
    buffer: usize,
) -> Result<PubSubService<H>, IpcError> {
    node.service_builder(&schema::service_name(name)?)
        .publish_subscribe::<[u8]>()
        .user_header::<H>()
        .max_publishers(1)
        .max_subscribers(layout.max_subscribers)
        .subscriber_max_buffer_size(buffer)
        .subscriber_max_borrowed_samples(SUBSCRIBER_BORROWED_SAMPLES)
        .history_size(0)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::service(name, e))
}

fn notifier(
    node: &Node<IpcService>,
    topic: &str,
    layout: &ServiceLayout,
) -> Result<Notifier<IpcService>, IpcError> {
    let name = ServiceLayout::ready(topic);
    let service: event::PortFactory<IpcService> = node
        .service_builder(&schema::service_name(&name)?)
        .event()
        .max_notifiers(1)
        .max_listeners(layout.max_subscribers)
        .open_or_create()
        .map_err(|e| IpcError::service(&name, e))?;
    service
        .notifier_builder()
        .create()
        .map_err(|e| IpcError::port(&name, "notifier", e))
}

/// Rate-limited logging of a publisher's failures.
struct FailureLog {
    service: String,
    last: Option<Instant>,
    suppressed: u64,
}

impl FailureLog {
    fn new(service: String) -> FailureLog {
        FailureLog {
            service,
            last: None,
            suppressed: 0,
        }
    }

    fn failed(&mut self, stats: &IpcStats, what: &str, reason: impl std::fmt::Debug) {
        stats.publish_failures.fetch_add(1, Ordering::Relaxed);
        let now = Instant::now();
        if self
            .last
            .is_some_and(|t| now.duration_since(t) < FAILURE_LOG_INTERVAL)
        {
            self.suppressed += 1;
            return;
        }
        log::warn!(
            "{}: {what} failed: {reason:?} ({} more failures since the last message)",
            self.service,
            self.suppressed
        );
        self.last = Some(now);
        self.suppressed = 0;
    }
}

/// Publishes LIDAR datagrams in batches: [`LidarPublisher::push`] each datagram of a drain
/// burst, then [`LidarPublisher::flush`] (also done by `push` when the batch is full).
pub struct LidarPublisher {
    publisher: Publisher<IpcService, [u8], LidarBatchHeader>,
    notifier: Notifier<IpcService>,
    batch: LidarBatchWriter,
    first_packet_sequence: u64,
    batch_sequence: u64,
    packets_before: u64,
    stats: Arc<IpcStats>,
    failures: FailureLog,
}

impl std::fmt::Debug for LidarPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("LidarPublisher")
            .field("batch_sequence", &self.batch_sequence)
            .field("pending", &self.batch.packet_count())
            .finish_non_exhaustive()
    }
}

impl LidarPublisher {
    /// Adds one received datagram (malformed ones too, flagged) to the batch being built.
    pub fn push(&mut self, slot: &PacketSlot, malformed: bool) {
        let payload = slot.payload();
        if self.batch.is_full_for(payload.len()) {
            self.flush();
        }
        if self.batch.packet_count() == 0 {
            self.first_packet_sequence = slot.sequence();
        }
        // A slot never holds more than the writer was sized for, so this cannot refuse.
        let _ = self.batch.push(&BatchPacketFields {
            t_host_ns: slot.t_host_ns(),
            kernel_realtime_ns: slot.kernel_realtime_ns(),
            sequence: slot.sequence(),
            kernel_drops: slot.kernel_drops(),
            source: slot.source(),
            wire_len: slot.wire_len(),
            malformed,
            payload,
        });
    }

    /// Sends the batch built so far, if any, and wakes the subscribers.
    pub fn flush(&mut self) {
        let count = self.batch.packet_count();
        if count == 0 {
            return;
        }
        let bytes = self.batch.bytes();
        let header = LidarBatchHeader {
            batch_sequence: self.batch_sequence,
            packets_before: self.packets_before,
            first_packet_sequence: self.first_packet_sequence,
            packet_count: count as u32,
            reserved: 0,
            sent_host_ns: monotonic_ns(),
        };
        let sent = match self.publisher.loan_slice_uninit(bytes.len()) {
            Ok(mut sample) => {
                *sample.user_header_mut() = header;
                sample
                    .write_from_slice(bytes)
                    .send()
                    .map_err(|e| ("send", format!("{e:?}")))
            }
            Err(e) => Err(("loan", format!("{e:?}"))),
        };
        self.batch.clear();
        match sent {
            Ok(_) => {
                // Only sent batches take sequence numbers: a subscriber's gap is then exactly
                // what it lost, and failures are counted here.
                self.batch_sequence += 1;
                self.packets_before += count as u64;
                self.stats.lidar_batches.fetch_add(1, Ordering::Relaxed);
                self.stats
                    .lidar_packets
                    .fetch_add(count as u64, Ordering::Relaxed);
                if let Err(e) = self.notifier.notify() {
                    self.failures.failed(&self.stats, "notify", e);
                }
            }
            Err((what, reason)) => self.failures.failed(&self.stats, what, reason),
        }
    }
}

/// Publishes camera frames, one sample each.
pub struct CameraPublisher {
    publisher: Publisher<IpcService, [u8], CameraFrameHeader>,
    notifier: Notifier<IpcService>,
    max_frame_bytes: usize,
    sequence: u64,
    stats: Arc<IpcStats>,
    failures: FailureLog,
}

impl std::fmt::Debug for CameraPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("CameraPublisher")
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl CameraPublisher {
    /// Copies the frame's stored bytes into a loaned sample (the one copy into shared
    /// memory), fills the header from `meta`, sends, and wakes the subscribers.
    pub fn publish(&mut self, meta: &CameraFrameMeta, bytes: &[u8]) {
        if bytes.len() > self.max_frame_bytes {
            self.stats.oversize_frames.fetch_add(1, Ordering::Relaxed);
            self.failures.failed(
                &self.stats,
                "publish",
                format!(
                    "a {}-byte frame exceeds ipc.max_frame_bytes = {}",
                    bytes.len(),
                    self.max_frame_bytes
                ),
            );
            return;
        }
        let header = CameraFrameHeader {
            sequence: self.sequence,
            t_host_ns: meta.t_host_ns,
            sent_host_ns: monotonic_ns(),
            frame_len: meta.len as u64,
            camera_sequence: meta.sequence.unwrap_or(0),
            cycle_time_raw: meta.cycle_time.map_or(0, |c| c.raw()),
            dropped: meta.dropped,
            has_camera_sequence: u8::from(meta.sequence.is_some()),
            has_cycle_time: u8::from(meta.cycle_time.is_some()),
            mode: meta.mode.format7_index(),
            reserved: 0,
        };
        let sent = match self.publisher.loan_slice_uninit(bytes.len()) {
            Ok(mut sample) => {
                *sample.user_header_mut() = header;
                sample
                    .write_from_slice(bytes)
                    .send()
                    .map_err(|e| ("send", format!("{e:?}")))
            }
            Err(e) => Err(("loan", format!("{e:?}"))),
        };
        match sent {
            Ok(_) => {
                self.sequence += 1;
                self.stats.camera_frames.fetch_add(1, Ordering::Relaxed);
                if let Err(e) = self.notifier.notify() {
                    self.failures.failed(&self.stats, "notify", e);
                }
            }
            Err((what, reason)) => self.failures.failed(&self.stats, what, reason),
        }
    }
}
