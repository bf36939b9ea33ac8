//! What the services between acquisition and fusion are: their names, the user headers of
//! their samples, and the limits their ports are built with, all derived from `[ipc]`.
//!
//! | service                        | pattern                              | payload           |
//! |--------------------------------|--------------------------------------|-------------------|
//! | `<prefix>/lidar/packets`       | publish-subscribe `[u8]`, [`LidarBatchHeader`] | [`LidarBatch`](super::LidarBatch) records |
//! | `<prefix>/lidar/packets/ready` | event: notified after every batch    | -                 |
//! | `<prefix>/camera/frames`       | publish-subscribe `[u8]`, [`CameraFrameHeader`] | the frame's bytes |
//! | `<prefix>/camera/frames/ready` | event: notified after every frame    | -                 |
//! | `<prefix>/clock/models`        | publish-subscribe [`ClockModelsSample`](super::ClockModelsSample), history 1 | both sensors' clock models, once a second and on notable refits |
//! | `<prefix>/daemon/status`       | publish-subscribe `[u8]`, [`StatusHeader`](super::status::StatusHeader), history 1 | the status JSON (at most 64 KiB), once a second |
//!
//! Both publish-subscribe services keep no history and overflow safely: a subscriber that
//! falls behind loses its oldest samples, the publisher never waits; the sequence numbers in
//! the headers let the subscriber count what it lost.

use config::IpcConfig;
use iceoryx2::prelude::*;

use crate::lidar_batch::{record_len, MAX_DATAGRAM_BYTES};

/// The iceoryx2 service flavour on both sides: ports may move between threads (the daemon
/// creates them and hands them to the LIDAR writer and camera threads).
pub type IpcService = ipc_threadsafe::Service;

/// Topic of the LIDAR packet batches under the prefix.
pub const LIDAR_TOPIC: &str = "lidar/packets";
/// Topic of the camera frames under the prefix.
pub const CAMERA_TOPIC: &str = "camera/frames";
/// Suffix of a topic's wake-up event service.
pub const READY_SUFFIX: &str = "ready";

/// User header of a LIDAR batch sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("truthcart::LidarBatchHeader")]
pub struct LidarBatchHeader {
    /// 0, 1, 2, ... per batch published since the publisher started: a jump is batches this
    /// subscriber lost.
    pub batch_sequence: u64,
    /// Datagrams published in all earlier batches: with `packet_count`, a subscriber counts
    /// exactly how many datagrams it lost.
    pub packets_before: u64,
    /// Receive-path sequence of the batch's first datagram.
    pub first_packet_sequence: u64,
    /// Datagrams in the batch.
    pub packet_count: u32,
    /// Zero.
    pub reserved: u32,
    /// When the batch was sent, CLOCK_MONOTONIC ns.
    pub sent_host_ns: u64,
}

/// User header of a camera frame sample.
#[repr(C)]
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, ZeroCopySend)]
#[type_name("truthcart::CameraFrameHeader")]
pub struct CameraFrameHeader {
    /// 0, 1, 2, ... per frame published since the publisher started.
    pub sequence: u64,
    /// Frame arrival on the host timeline, CLOCK_MONOTONIC ns.
    pub t_host_ns: u64,
    /// When the frame was sent, CLOCK_MONOTONIC ns.
    pub sent_host_ns: u64,
    /// The frame's length from the source (more than the payload if it was cut).
    pub frame_len: u64,
    /// The camera's image-info sequence id, valid if `has_camera_sequence` is 1.
    pub camera_sequence: u32,
    /// The IEEE-1394 cycle-time register value, valid if `has_cycle_time` is 1.
    pub cycle_time_raw: u32,
    /// Frames lost before this one (camera sequence gap or source discards).
    pub dropped: u32,
    /// 1 if `camera_sequence` is set.
    pub has_camera_sequence: u8,
    /// 1 if `cycle_time_raw` is set.
    pub has_cycle_time: u8,
    /// The video mode: its Format7 mode number ([`hal::ladybug::Mode::format7_index`]: 7, 3,
    /// 0, 2), the byte the camera's frame store records too.
    pub mode: u8,
    /// Zero.
    pub reserved: u8,
}

impl CameraFrameHeader {
    /// The camera's sequence id, if the frame carries one.
    pub fn camera_sequence(&self) -> Option<u32> {
        (self.has_camera_sequence != 0).then_some(self.camera_sequence)
    }

    /// The embedded cycle-time stamp, if any.
    pub fn cycle_time(&self) -> Option<hal::ladybug::cycle_time::CycleTime> {
        (self.has_cycle_time != 0)
            .then(|| hal::ladybug::cycle_time::CycleTime::from_raw(self.cycle_time_raw))
    }

    /// The video mode, if truthcart supports its Format7 mode number.
    pub fn mode(&self) -> Option<hal::ladybug::Mode> {
        hal::ladybug::Mode::from_format7_index(self.mode)
    }
}

/// The names and limits of the services one `[ipc]` section describes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ServiceLayout {
    /// `<prefix>/lidar/packets`.
    pub lidar: String,
    /// `<prefix>/camera/frames`.
    pub camera: String,
    /// `<prefix>/clock/models`.
    pub clock: String,
    /// `<prefix>/daemon/status`.
    pub status: String,
    /// Subscribers per service.
    pub max_subscribers: usize,
    /// Batches a LIDAR subscriber may hold unread (each at least one datagram, so at least
    /// `lidar_buffer_packets` datagrams).
    pub lidar_buffer_batches: usize,
    /// Most datagrams per batch.
    pub lidar_batch_packets: usize,
    /// Frames a camera subscriber may hold unread.
    pub camera_buffer_frames: usize,
    /// Largest frame sample, bytes.
    pub max_frame_bytes: usize,
}

/// Samples a subscriber may hold borrowed at once (the one being read, and one spare).
pub const SUBSCRIBER_BORROWED_SAMPLES: usize = 2;
/// Samples a publisher may hold loaned at once (one is filled while none is pending).
pub const PUBLISHER_LOANED_SAMPLES: usize = 1;

impl ServiceLayout {
    /// The layout `[ipc]` asks for.
    pub fn new(config: &IpcConfig) -> ServiceLayout {
        ServiceLayout {
            lidar: config.service(LIDAR_TOPIC),
            camera: config.service(CAMERA_TOPIC),
            clock: config.service(crate::clock::CLOCK_TOPIC),
            status: config.service(crate::status::STATUS_TOPIC),
            max_subscribers: config.max_subscribers as usize,
            lidar_buffer_batches: config.lidar_buffer_packets as usize,
            lidar_batch_packets: config.lidar_batch_packets as usize,
            camera_buffer_frames: config.camera_buffer_frames as usize,
            max_frame_bytes: usize::try_from(config.max_frame_bytes).unwrap_or(usize::MAX),
        }
    }

    /// Largest LIDAR batch payload, bytes.
    pub fn max_batch_bytes(&self) -> usize {
        self.lidar_batch_packets * record_len(MAX_DATAGRAM_BYTES)
    }

    /// The name of a topic's wake-up event service.
    pub fn ready(topic_service: &str) -> String {
        format!("{topic_service}/{READY_SUFFIX}")
    }

    /// Samples a publisher's data segment holds: every subscriber's full buffer and
    /// borrowed samples, plus the publisher's loans (iceoryx2 reserves them all up front).
    pub fn samples_per_publisher(&self, buffer: usize) -> usize {
        self.max_subscribers * (buffer + SUBSCRIBER_BORROWED_SAMPLES) + PUBLISHER_LOANED_SAMPLES
    }

    /// Shared memory the publishers reserve, bytes: the worst case `/dev/shm` must hold.
    pub fn reserved_bytes(&self) -> u64 {
        let daemon = crate::status::reserved_bytes(self.max_subscribers)
            + crate::clock::reserved_bytes(self.max_subscribers);
        let lidar = self.samples_per_publisher(self.lidar_buffer_batches) as u64
            * (self.max_batch_bytes() + std::mem::size_of::<LidarBatchHeader>() + 64) as u64;
        let camera = self.samples_per_publisher(self.camera_buffer_frames) as u64
            * (self.max_frame_bytes + std::mem::size_of::<CameraFrameHeader>() + 64) as u64;
        lidar + camera + daemon
    }
}

/// Keeps iceoryx2's own logging to errors: its warnings (e.g. "no config file was loaded",
/// the built-in defaults being what truthcart wants) would otherwise reach stderr, which is
/// the journal under systemd.
pub fn quiet_iceoryx2_logs() {
    set_log_level(LogLevel::Error);
}

/// A node that leaves SIGTERM/SIGINT to the process (the daemon and `ipc listen` own them).
pub fn node(name: &str) -> Result<Node<IpcService>, crate::IpcError> {
    quiet_iceoryx2_logs();
    let node_name = NodeName::new(name).map_err(|e| crate::IpcError::Name {
        name: name.to_owned(),
        source: Box::new(e),
    })?;
    NodeBuilder::new()
        .name(&node_name)
        .signal_handling_mode(SignalHandlingMode::Disabled)
        .create::<IpcService>()
        .map_err(|e| crate::IpcError::Node(Box::new(e)))
}

/// A service name, checked.
pub fn service_name(name: &str) -> Result<ServiceName, crate::IpcError> {
    ServiceName::new(name).map_err(|e| crate::IpcError::Name {
        name: name.to_owned(),
        source: Box::new(e),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_follow_the_prefix() {
        let config = IpcConfig {
            service_prefix: "cart7".to_owned(),
            ..IpcConfig::default()
        };
        let layout = ServiceLayout::new(&config);
        assert_eq!(layout.lidar, "cart7/lidar/packets");
        assert_eq!(layout.camera, "cart7/camera/frames");
        assert_eq!(layout.clock, "cart7/clock/models");
        assert_eq!(layout.status, "cart7/daemon/status");
        assert_eq!(
            ServiceLayout::ready(&layout.lidar),
            "cart7/lidar/packets/ready"
        );
    }

    #[test]
    fn reserved_memory_grows_with_every_limit() {
        let base = ServiceLayout::new(&IpcConfig::default());
        let more_subscribers = ServiceLayout {
            max_subscribers: base.max_subscribers + 1,
            ..base.clone()
        };
        let bigger_frames = ServiceLayout {
            max_frame_bytes: base.max_frame_bytes * 2,
            ..base.clone()
        };
        assert!(more_subscribers.reserved_bytes() > base.reserved_bytes());
        assert!(bigger_frames.reserved_bytes() > base.reserved_bytes());
        // The camera dominates: 4 subscribers x (8 + 2) frames x 16 MiB.
        assert!(base.reserved_bytes() > 40 * 16 * 1024 * 1024);
    }

    #[test]
    fn camera_header_options_round_trip() {
        let h = CameraFrameHeader {
            camera_sequence: 9,
            has_camera_sequence: 1,
            mode: hal::ladybug::Mode::Raw.format7_index(),
            ..CameraFrameHeader::default()
        };
        assert_eq!(h.camera_sequence(), Some(9));
        assert_eq!(h.cycle_time(), None);
        assert_eq!(h.mode(), Some(hal::ladybug::Mode::Raw));
    }

    #[test]
    fn camera_header_mode_bytes_are_the_format7_numbers() {
        use hal::ladybug::Mode;
        // The wire values subscribers already read: they must never change.
        for (mode, byte) in [
            (Mode::Jpeg, 7),
            (Mode::JpegHalfHeight, 3),
            (Mode::Raw, 0),
            (Mode::RawHalfHeight, 2),
        ] {
            let h = CameraFrameHeader {
                mode: mode.format7_index(),
                ..CameraFrameHeader::default()
            };
            assert_eq!(h.mode, byte, "{mode:?}");
            assert_eq!(h.mode(), Some(mode));
        }
        for unknown in [1, 4, 5, 6, 8, 255] {
            let h = CameraFrameHeader {
                mode: unknown,
                ..CameraFrameHeader::default()
            };
            assert_eq!(h.mode(), None, "{unknown}");
        }
        // The layout around the byte is unchanged.
        assert_eq!(std::mem::size_of::<CameraFrameHeader>(), 48);
        assert_eq!(std::mem::offset_of!(CameraFrameHeader, mode), 46);
    }
}
