//! The sensor clock models as the supervisor follows them. The LIDAR writer and the camera
//! thread each refit their sensor's model ([`hal::clock_model`]) and store it in a
//! [`SharedClockModel`]; the supervisor publishes both together to `<prefix>/clock/models`
//! (at once when one moved notably, and once a second; see [`crate::publish::clock`]) and
//! records them in the run's events as `clock_model` (when one moved notably since it was
//! last recorded, and at least every [`CLOCK_EVENT_INTERVAL`]), so a recording carries the
//! models its stamps were taken with.

use std::sync::Arc;
use std::time::Instant;

use hal::clock_model::ClockModel;
use serde_json::json;

use super::supervisor::Supervisor;
use crate::publish::clock::{notably_changed, SharedClockModel};
use crate::recorder::events::CLOCK_EVENT_INTERVAL;

/// Which sensor a clock model is of.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) enum Sensor {
    /// The Velodyne.
    Lidar,
    /// The Ladybug3 (or the configured camera backend).
    Camera,
}

impl Sensor {
    const BOTH: [Sensor; 2] = [Sensor::Lidar, Sensor::Camera];

    fn name(self) -> &'static str {
        match self {
            Sensor::Lidar => "lidar",
            Sensor::Camera => "camera",
        }
    }
}

/// The sensor clock models as the supervisor follows them: where the threads store them,
/// what was last published, and what was last recorded in the run's events.
#[derive(Debug)]
pub(super) struct Clocks {
    shared: [Arc<SharedClockModel>; 2],
    seen_versions: [u64; 2],
    published: [ClockModel; 2],
    /// Per sensor, when and what was last logged in the current run.
    logged: [Option<(Instant, ClockModel)>; 2],
}

impl Clocks {
    /// Follows the models the LIDAR writer and the camera thread store.
    pub(super) fn new(lidar: Arc<SharedClockModel>, camera: Arc<SharedClockModel>) -> Clocks {
        Clocks {
            shared: [lidar, camera],
            seen_versions: [0; 2],
            published: [ClockModel::default(); 2],
            logged: [None; 2],
        }
    }

    /// The sensor's latest model, `None` before its first pair.
    pub(super) fn model(&self, sensor: Sensor) -> Option<ClockModel> {
        let shared = &self.shared[sensor as usize];
        (shared.version() > 0).then(|| shared.load())
    }

    /// A new run has recorded no model yet: its first models are recorded at the next tick.
    pub(super) fn run_started(&mut self) {
        self.logged = [None; 2];
    }
}

impl Supervisor {
    /// After any refit: publishes both models at once if one moved notably since it was
    /// last published, and records it in the run's events if it moved notably since it
    /// was last recorded.
    pub(super) fn watch_clocks(&mut self) {
        let versions = self.clocks.shared.each_ref().map(|s| s.version());
        if versions == self.clocks.seen_versions {
            return;
        }
        self.clocks.seen_versions = versions;
        let mut publish = false;
        for sensor in Sensor::BOTH {
            let Some(model) = self.clocks.model(sensor) else {
                continue;
            };
            publish |= notably_changed(&self.clocks.published[sensor as usize], &model);
            let logged = self.clocks.logged[sensor as usize];
            if logged.is_some_and(|(_, last)| notably_changed(&last, &model)) {
                self.log_clock(sensor, model, "refit");
            }
        }
        if publish {
            self.publish_clocks();
        }
    }

    /// Once a second: both models published, and each recorded if its last record is
    /// [`CLOCK_EVENT_INTERVAL`] old (or the run has none yet).
    pub(super) fn publish_clocks_periodically(&mut self) {
        self.publish_clocks();
        if self.run.is_some() {
            for sensor in Sensor::BOTH {
                let due = self.clocks.logged[sensor as usize]
                    .is_none_or(|(at, _)| at.elapsed() >= CLOCK_EVENT_INTERVAL);
                if let (true, Some(model)) = (due, self.clocks.model(sensor)) {
                    self.log_clock(sensor, model, "periodic");
                }
            }
        }
    }

    /// Both models into `<prefix>/clock/models`.
    fn publish_clocks(&mut self) {
        let lidar = self.clocks.model(Sensor::Lidar).unwrap_or_default();
        let camera = self.clocks.model(Sensor::Camera).unwrap_or_default();
        if let Ok(ipc) = self.ipc.as_mut() {
            ipc.clock().publish(&lidar, &camera);
        }
        self.clocks.published = [lidar, camera];
    }

    /// A `clock_model` event for `sensor` in the recording run, if there is one.
    fn log_clock(&mut self, sensor: Sensor, model: ClockModel, reason: &str) {
        let Some(run) = &self.run else { return };
        let _ = run.events.log(
            "clock_model",
            json!({"sensor": sensor.name(), "reason": reason, "model": model}),
        );
        self.clocks.logged[sensor as usize] = Some((Instant::now(), model));
    }
}
