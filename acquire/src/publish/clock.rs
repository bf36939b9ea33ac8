//! The sensor clock models, from the threads that fit them to the service that publishes
//! them: `<prefix>/clock/models` ([`contract::clock`]).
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

use contract::clock::{open_or_create, ClockModelsSample, ClockService};
use contract::schema::IpcService;
use contract::IpcError;
use hal::clock_model::{ClockModel, ClockModelConfig, ClockTracker};
use hal::host_clock::monotonic_ns;
use iceoryx2::port::publisher::Publisher;
use iceoryx2::prelude::*;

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

#[cfg(test)]
mod tests {
    use super::*;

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
