//! The sensor clock models, from the threads that fit them to the service that publishes
//! them: `<prefix>/clock/models`.
//!
//! The LIDAR writer thread and the camera thread each feed a [`ClockFeed`] with every valid
//! packet or frame (a few float operations, no lock, no allocation); on a refit (about twice
//! a second) the feed stores a snapshot into its [`SharedClockModel`], the one lock it takes.
//! The supervisor reads both and publishes them together as one fixed-size
//! [`ClockModelsSample`] once a second, and at once when a model moved notably
//! ([`notably_changed`]), so that a subscriber can map sensor time to host time without
//! fitting anything itself. The service keeps the latest sample as history: a subscriber
//! that connects late gets it immediately.

use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

use config::IpcConfig;
use hal::clock_model::{ClockModel, ClockModelConfig, ClockTracker};
use iceoryx2::port::publisher::Publisher;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use super::schema::{self, IpcService};
use super::IpcError;
use crate::clock::monotonic_ns;

/// Topic of the clock models under the prefix.
pub const CLOCK_TOPIC: &str = "clock/models";
/// Samples a clock-model subscriber may hold unread (it only wants the latest).
pub const CLOCK_BUFFER: usize = 4;

/// A model moved "notably" when its prediction now differs by more than this, seconds.
pub const NOTABLE_SHIFT_S: f64 = 100e-6;
/// ...or its rate by more than this, ppm.
pub const NOTABLE_DRIFT_PPM: f64 = 1.0;

/// The latest model of one sensor, written by the thread that fits it, read by the
/// supervisor.
#[derive(Debug, Default)]
pub struct SharedClockModel {
    model: Mutex<ClockModel>,
    version: AtomicU64,
}

impl SharedClockModel {
    /// Replaces the snapshot.
    pub fn store(&self, model: ClockModel) {
        *self.model.lock().unwrap_or_else(|p| p.into_inner()) = model;
        self.version.fetch_add(1, Ordering::Release);
    }

    /// The latest snapshot (default: no pair yet).
    pub fn load(&self) -> ClockModel {
        *self.model.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Snapshots stored so far: a change means a refit.
    pub fn version(&self) -> u64 {
        self.version.load(Ordering::Acquire)
    }
}

/// A sensor's [`ClockTracker`] and where its snapshots go.
#[derive(Debug)]
pub struct ClockFeed {
    tracker: ClockTracker,
    shared: Arc<SharedClockModel>,
}

impl ClockFeed {
    /// A feed for a sensor configured as `config`, storing into `shared`.
    pub fn new(config: ClockModelConfig, shared: Arc<SharedClockModel>) -> ClockFeed {
        ClockFeed {
            tracker: ClockTracker::new(config),
            shared,
        }
    }

    /// One pair: the sensor's stamp as it reads (seconds within its period) and the host
    /// stamp. Stores a snapshot when the model was refitted.
    #[inline]
    pub fn observe(&mut self, raw_s: f64, host_ns: u64) {
        if self
            .tracker
            .observe(raw_s, host_ns)
            .is_some_and(|o| o.refitted)
        {
            self.shared.store(self.tracker.model());
        }
    }

    /// The model as last fitted.
    pub fn model(&self) -> ClockModel {
        self.tracker.model()
    }
}

/// True if `next` maps host time differently enough from `previous` to publish and record
/// it at once: validity or a restart changed, the rate moved by [`NOTABLE_DRIFT_PPM`], or the
/// prediction at `next`'s latest pair moved by [`NOTABLE_SHIFT_S`].
pub fn notably_changed(previous: &ClockModel, next: &ClockModel) -> bool {
    if previous.valid != next.valid || previous.resets != next.resets {
        return true;
    }
    if !next.valid {
        return false;
    }
    if ((next.rate - previous.rate) * 1e6).abs() > NOTABLE_DRIFT_PPM {
        return true;
    }
    let Some(sensor_s) = next.sensor_s(next.fitted_host_ns) else {
        return false;
    };
    match (previous.host_ns(sensor_s), next.host_ns(sensor_s)) {
        (Some(a), Some(b)) => a.abs_diff(b) as f64 * 1e-9 > NOTABLE_SHIFT_S,
        _ => true,
    }
}

/// One sensor's model as it travels in shared memory (see [`ClockModel`] for the fields).
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truthcart::ClockModelRecord")]
pub struct ClockModelRecord {
    /// Unwrapped sensor seconds of the model's origin.
    pub sensor_origin_s: f64,
    /// Host ns of the origin pair.
    pub host_origin_ns: u64,
    /// Host seconds after `host_origin_ns` at which `sensor_origin_s` arrived undelayed.
    pub offset_s: f64,
    /// Host seconds per sensor second.
    pub rate: f64,
    /// `(rate - 1) * 1e6`.
    pub drift_ppm: f64,
    /// RMS residual delay of the fitted blocks, seconds.
    pub residual_rms_s: f64,
    /// Largest residual delay of the fitted blocks, seconds.
    pub residual_max_s: f64,
    /// Pairs since the last restart.
    pub pairs: u64,
    /// Pairs left out as outliers.
    pub outliers: u64,
    /// Refits so far.
    pub refits: u64,
    /// Host ns of the latest pair at the refit.
    pub fitted_host_ns: u64,
    /// Blocks fitted.
    pub blocks: u32,
    /// Blocks rejected.
    pub rejected_blocks: u32,
    /// Restarts (clock steps, resets).
    pub resets: u32,
    /// 1 if the model is valid.
    pub valid: u8,
    /// Zero.
    pub reserved: [u8; 3],
}

impl From<ClockModel> for ClockModelRecord {
    fn from(m: ClockModel) -> ClockModelRecord {
        ClockModelRecord {
            sensor_origin_s: m.sensor_origin_s,
            host_origin_ns: m.host_origin_ns,
            offset_s: m.offset_s,
            rate: m.rate,
            drift_ppm: m.drift_ppm,
            residual_rms_s: m.residual_rms_s,
            residual_max_s: m.residual_max_s,
            pairs: m.pairs,
            outliers: m.outliers,
            refits: m.refits,
            fitted_host_ns: m.fitted_host_ns,
            blocks: m.blocks,
            rejected_blocks: m.rejected_blocks,
            resets: m.resets,
            valid: u8::from(m.valid),
            reserved: [0; 3],
        }
    }
}

impl From<ClockModelRecord> for ClockModel {
    fn from(r: ClockModelRecord) -> ClockModel {
        ClockModel {
            sensor_origin_s: r.sensor_origin_s,
            host_origin_ns: r.host_origin_ns,
            offset_s: r.offset_s,
            rate: r.rate,
            drift_ppm: r.drift_ppm,
            residual_rms_s: r.residual_rms_s,
            residual_max_s: r.residual_max_s,
            pairs: r.pairs,
            blocks: r.blocks,
            rejected_blocks: r.rejected_blocks,
            outliers: r.outliers,
            resets: r.resets,
            refits: r.refits,
            valid: r.valid != 0,
            fitted_host_ns: r.fitted_host_ns,
        }
    }
}

/// The payload of `<prefix>/clock/models`: both sensors' models at once.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, ZeroCopySend)]
#[type_name("truthcart::ClockModelsSample")]
pub struct ClockModelsSample {
    /// 0, 1, 2, ... per sample since the publisher started.
    pub sequence: u64,
    /// When the sample was published, CLOCK_MONOTONIC ns.
    pub published_host_ns: u64,
    /// The Velodyne's clock (sensor time: the data packet's timestamp, µs past the hour,
    /// as seconds, unwrapped).
    pub lidar: ClockModelRecord,
    /// The Ladybug3's clock (sensor time: the frame's IEEE-1394 cycle time, seconds,
    /// unwrapped across its 128 s period).
    pub camera: ClockModelRecord,
}

/// Shared memory one clock-model publisher reserves at most, bytes.
pub fn reserved_bytes(max_subscribers: usize) -> u64 {
    ((max_subscribers * (CLOCK_BUFFER + 1) + 2) * (std::mem::size_of::<ClockModelsSample>() + 64))
        as u64
}

type ClockService = publish_subscribe::PortFactory<IpcService, ClockModelsSample, ()>;

fn open_or_create(
    node: &Node<IpcService>,
    name: &str,
    max_subscribers: usize,
) -> Result<ClockService, IpcError> {
    node.service_builder(&schema::service_name(name)?)
        .publish_subscribe::<ClockModelsSample>()
        .max_publishers(1)
        .max_subscribers(max_subscribers)
        .subscriber_max_buffer_size(CLOCK_BUFFER)
        .subscriber_max_borrowed_samples(1)
        .history_size(1)
        .enable_safe_overflow(true)
        .open_or_create()
        .map_err(|e| IpcError::Service {
            service: name.to_owned(),
            reason: format!("{e:?}"),
        })
}

/// The daemon's publisher of `<prefix>/clock/models`.
pub struct ClockPublisher {
    // Before the service: the port goes first.
    publisher: Publisher<IpcService, ClockModelsSample, ()>,
    _service: ClockService,
    name: String,
    sequence: u64,
    /// Samples that could not be sent.
    pub failures: u64,
}

impl std::fmt::Debug for ClockPublisher {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClockPublisher")
            .field("name", &self.name)
            .field("sequence", &self.sequence)
            .finish_non_exhaustive()
    }
}

impl ClockPublisher {
    /// Creates the service `name` on `node` and its publisher.
    pub fn create(
        node: &Node<IpcService>,
        name: &str,
        max_subscribers: usize,
    ) -> Result<ClockPublisher, IpcError> {
        let service = open_or_create(node, name, max_subscribers)?;
        let publisher = service
            .publisher_builder()
            .max_loaned_samples(1)
            .create()
            .map_err(|e| IpcError::port(name, "publisher", e))?;
        Ok(ClockPublisher {
            publisher,
            _service: service,
            name: name.to_owned(),
            sequence: 0,
            failures: 0,
        })
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Samples sent so far.
    pub fn published(&self) -> u64 {
        self.sequence
    }

    /// Publishes both models; a failure is counted (and logged), never fatal.
    pub fn publish(&mut self, lidar: &ClockModel, camera: &ClockModel) {
        let sample = ClockModelsSample {
            sequence: self.sequence,
            published_host_ns: monotonic_ns(),
            lidar: (*lidar).into(),
            camera: (*camera).into(),
        };
        match self.publisher.send_copy(sample) {
            Ok(_) => self.sequence += 1,
            Err(e) => {
                self.failures += 1;
                if self.failures.is_power_of_two() {
                    log::warn!(
                        "{}: send failed ({} so far): {e:?}",
                        self.name,
                        self.failures
                    );
                }
            }
        }
    }
}

/// A subscriber of `<prefix>/clock/models` that keeps the latest sample.
pub struct ClockSubscriber {
    subscriber: Subscriber<IpcService, ClockModelsSample, ()>,
    _service: ClockService,
    _node: Node<IpcService>,
    name: String,
    latest: Option<ClockModelsSample>,
    /// Samples received.
    pub samples: u64,
}

impl std::fmt::Debug for ClockSubscriber {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ClockSubscriber")
            .field("name", &self.name)
            .field("samples", &self.samples)
            .finish_non_exhaustive()
    }
}

impl ClockSubscriber {
    /// Opens the service `[ipc]` names (its own node); [`IpcError::NotFound`] if no daemon
    /// has created it yet.
    pub fn open(config: &IpcConfig) -> Result<ClockSubscriber, IpcError> {
        let name = config.service(CLOCK_TOPIC);
        let node = schema::node("truthcart-clock-subscriber")?;
        let service = node
            .service_builder(&schema::service_name(&name)?)
            .publish_subscribe::<ClockModelsSample>()
            .open()
            .map_err(|e| IpcError::open(&name, e))?;
        let subscriber = service
            .subscriber_builder()
            .create()
            .map_err(|e| IpcError::port(&name, "subscriber", e))?;
        Ok(ClockSubscriber {
            subscriber,
            _service: service,
            _node: node,
            name,
            latest: None,
            samples: 0,
        })
    }

    /// The service's name.
    pub fn service(&self) -> &str {
        &self.name
    }

    /// Reads everything waiting; returns the latest sample ever received (`None` before
    /// the first).
    pub fn receive_latest(&mut self) -> Result<Option<ClockModelsSample>, IpcError> {
        loop {
            match self.subscriber.receive() {
                Ok(Some(sample)) => {
                    self.latest = Some(*sample.payload());
                    self.samples += 1;
                }
                Ok(None) => return Ok(self.latest),
                Err(e) => {
                    return Err(IpcError::Receive {
                        service: self.name.clone(),
                        what: "receive",
                        reason: format!("{e:?}"),
                    })
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn records_round_trip_models() {
        let m = ClockModel {
            sensor_origin_s: 12.5,
            host_origin_ns: 99,
            offset_s: -0.25,
            rate: 1.00004,
            drift_ppm: 40.0,
            residual_rms_s: 1e-5,
            residual_max_s: 3e-5,
            pairs: 1000,
            blocks: 20,
            rejected_blocks: 1,
            outliers: 3,
            resets: 1,
            refits: 21,
            valid: true,
            fitted_host_ns: 1234,
        };
        assert_eq!(ClockModel::from(ClockModelRecord::from(m)), m);
    }

    #[test]
    fn a_notable_change_is_a_shift_a_rate_or_a_restart() {
        let base = ClockModel {
            host_origin_ns: 1_000_000_000,
            rate: 1.0,
            pairs: 10,
            valid: true,
            fitted_host_ns: 11_000_000_000,
            ..ClockModel::default()
        };
        assert!(!notably_changed(&base, &base));
        let nudged = ClockModel {
            offset_s: 50e-6,
            ..base
        };
        assert!(!notably_changed(&base, &nudged));
        let shifted = ClockModel {
            offset_s: 200e-6,
            ..base
        };
        assert!(notably_changed(&base, &shifted));
        let drifted = ClockModel {
            rate: 1.0 + 5e-6,
            ..base
        };
        assert!(notably_changed(&base, &drifted));
        let restarted = ClockModel { resets: 1, ..base };
        assert!(notably_changed(&base, &restarted));
    }

    #[test]
    fn a_feed_stores_snapshots_on_refits() {
        let shared = Arc::new(SharedClockModel::default());
        let mut feed = ClockFeed::new(ClockModelConfig::ladybug(), shared.clone());
        for k in 0..100u64 {
            feed.observe((k as f64 / 15.0) % 128.0, 1_000_000_000 + k * 66_666_667);
        }
        assert!(shared.version() > 2);
        // Counters move with every pair; the line only with a refit.
        let (stored, now) = (shared.load(), feed.model());
        assert_eq!((stored.rate, stored.offset_s), (now.rate, now.offset_s));
        assert!(
            stored.valid && (stored.rate - 1.0).abs() < 1e-6,
            "{stored:?}"
        );
    }
}
