//! `<prefix>/clock/models`: both sensors' clock models, as the daemon fits them, in one
//! fixed-size [`ClockModelsSample`], published once a second and at once when a model moved
//! notably, so that a subscriber can map sensor time to host time without fitting anything
//! itself. The service keeps the latest sample as history: a subscriber that connects late
//! gets it immediately.

use config::IpcConfig;
use hal::clock_model::ClockModel;
use iceoryx2::port::subscriber::Subscriber;
use iceoryx2::prelude::*;
use iceoryx2::service::port_factory::publish_subscribe;

use crate::schema::{self, IpcService};
use crate::IpcError;

/// Topic of the clock models under the prefix.
pub const CLOCK_TOPIC: &str = "clock/models";
/// Samples a clock-model subscriber may hold unread (it only wants the latest).
pub const CLOCK_BUFFER: usize = 4;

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

/// The service's port factory.
pub type ClockService = publish_subscribe::PortFactory<IpcService, ClockModelsSample, ()>;

/// Opens `<prefix>/clock/models` on `node`, creating it if it does not exist, with the
/// qualities both sides agree on: one publisher, [`CLOCK_BUFFER`] samples per subscriber,
/// the latest sample kept as history for late subscribers, safe overflow.
pub fn open_or_create(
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
        .map_err(|e| IpcError::service(name, e))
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
                Err(e) => return Err(IpcError::receive(&self.name, "receive", e)),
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
}
