//! The `replay` camera backend: a recorded frame store played back at its recorded pace (or
//! `camera.replay_speed` times it), stamped on delivery like a live driver's frames.
//!
//! With `camera.replay_anchor = "lidar"` the pacing starts when the first LIDAR datagram
//! arrives, with that datagram standing for the replayed run's first LIDAR record: a run
//! streamed back with `truthcart sim stream RUN --speed X` then plays its camera frames
//! exactly as aligned with its LIDAR packets as they were recorded (to the UDP send jitter),
//! so the fusion process cannot tell the replay from the cart. Anchoring at the daemon's
//! start instead would offset the camera by however long the stream took to begin.

use std::error::Error;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, Instant};

use config::camera::ReplayAnchor;
use hal::pcap::PcapFile;
use hal::record::frame_store::FrameStoreSource;
use hal::record::RunDir;
use hal::source::{CameraFrameMeta, CameraSource, PacedCamera, StreamClock};
use hal::velodyne::DATA_PORT;

use super::FrameSource;
use crate::lidar::LidarStats;
use hal::host_clock::monotonic_ns;

/// A frame-store replay, paced from the daemon's start or from the first LIDAR datagram.
pub struct ReplayCamera {
    source: Option<FrameStoreSource>,
    paced: Option<PacedCamera<FrameStoreSource>>,
    /// The recording's host time that plays at the anchor.
    origin_ns: u64,
    speed: f64,
    /// The LIDAR receiver's counters, when anchored to the LIDAR.
    anchor: Option<Arc<LidarStats>>,
}

impl ReplayCamera {
    /// The frame store `store` of run directory `run_dir` (its `lidar.pcap` gives the LIDAR
    /// anchor's origin), paced at `speed`.
    pub fn open(
        store: FrameStoreSource,
        run_dir: Option<&Path>,
        speed: f64,
        anchor: ReplayAnchor,
        lidar: Option<Arc<LidarStats>>,
    ) -> Result<ReplayCamera, String> {
        let first_frame_ns = store.store().meta(0).map_or(0, |m| m.t_host_ns);
        let mut camera = ReplayCamera {
            source: Some(store),
            paced: None,
            origin_ns: first_frame_ns,
            speed,
            anchor: None,
        };
        match anchor {
            ReplayAnchor::Start => camera.start(Instant::now()),
            ReplayAnchor::Lidar => {
                let Some(dir) = run_dir else {
                    return Err(
                        "camera.replay_anchor = \"lidar\" needs camera.replay_path to be a run \
                         directory (with lidar.pcap)"
                            .to_owned(),
                    );
                };
                camera.origin_ns = first_lidar_ns(&RunDir::new(dir).lidar_pcap())?;
                camera.anchor = lidar;
                if camera.anchor.is_none() {
                    return Err("camera.replay_anchor = \"lidar\": no LIDAR receiver".to_owned());
                }
            }
        }
        Ok(camera)
    }

    fn start(&mut self, at: Instant) {
        if let Some(source) = self.source.take() {
            let clock = StreamClock {
                origin_ns: self.origin_ns,
                start: at,
                speed: self.speed,
            };
            self.paced = Some(PacedCamera::new(source, clock));
        }
    }
}

/// The host stamp of the first Velodyne data record of a capture.
fn first_lidar_ns(pcap: &Path) -> Result<u64, String> {
    let file = PcapFile::open(pcap).map_err(|e| format!("replay anchor: {e}"))?;
    // The port a replay sends (a run recorded on another port than 2368 holds that port).
    let port = crate::replay::lidar_data_port(&file)
        .map_err(|e| format!("replay anchor: {e}"))?
        .unwrap_or(DATA_PORT);
    let mut datagrams = file
        .datagrams(Some(port))
        .map_err(|e| format!("replay anchor: {e}"))?;
    datagrams
        .next()
        .map(|d| d.t_ns)
        .ok_or_else(|| format!("replay anchor: {} holds no LIDAR data", pcap.display()))
}

impl FrameSource for ReplayCamera {
    fn max_frame_len(&self) -> usize {
        match (&self.paced, &self.source) {
            (Some(p), _) => CameraSource::max_frame_len(p),
            (None, Some(s)) => CameraSource::max_frame_len(s),
            (None, None) => 0,
        }
    }

    fn wait_ready(&mut self, timeout: Duration) -> bool {
        if self.paced.is_some() {
            return true;
        }
        if let Some(first) = self.anchor.as_ref().and_then(|a| a.first_host_ns()) {
            // The datagram's stamp is CLOCK_MONOTONIC, which is what Instant counts on Linux.
            let ago = Duration::from_nanos(monotonic_ns().saturating_sub(first));
            let now = Instant::now();
            self.start(now.checked_sub(ago).unwrap_or(now));
            log::info!(
                "camera replay: anchored to the first LIDAR datagram ({:.1} ms ago), speed {}",
                ago.as_secs_f64() * 1e3,
                self.speed
            );
            return true;
        }
        std::thread::sleep(timeout.min(Duration::from_millis(2)));
        false
    }

    fn next_frame(
        &mut self,
        buf: &mut [u8],
    ) -> Result<Option<CameraFrameMeta>, Box<dyn Error + Send + Sync>> {
        match &mut self.paced {
            Some(p) => CameraSource::next_frame(p, buf).map_err(|e| Box::new(e) as _),
            None => Err("camera replay: not anchored yet".into()),
        }
    }
}
