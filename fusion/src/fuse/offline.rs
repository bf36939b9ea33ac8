//! A recorded run directory as the fusion process's input: the LIDAR capture and the camera
//! frame store merged in host-time order, exactly as the daemon would have published them.
//! Used to re-process a run offline, and by tests.

use std::path::Path;

use hal::pcap::{PcapFile, PcapReadError};
use hal::record::frame_store::{FrameStore, FrameStoreError};
use hal::velodyne::DATA_PORT;

use super::run::{FuseError, FusionRun};

/// Why a run directory could not be fed.
#[derive(Debug, thiserror::Error)]
pub enum OfflineError {
    /// `lidar.pcap` could not be opened or read.
    #[error(transparent)]
    Pcap(#[from] PcapReadError),
    /// The frame store in `camera/` could not be opened.
    #[error("camera frame store: {0}")]
    FrameStore(#[from] FrameStoreError),
    /// The run failed on an input.
    #[error(transparent)]
    Fuse(#[from] FuseError),
}

/// What was fed.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct OfflineStats {
    /// Datagrams to the LIDAR's data port fed from `lidar.pcap`.
    pub datagrams: u64,
    /// Camera frames fed from the frame store (damaged records not counted).
    pub frames: u64,
    /// Frame records whose checksum failed (skipped).
    pub damaged_frames: u64,
}

/// Feeds `dir`'s `lidar.pcap` and `camera/` (either may be missing) into `run` in host-time
/// order; `progress` is called after each input with the stats so far (for a progress bar or
/// a periodic database flush).
pub fn feed_run_dir(
    dir: &Path,
    run: &mut FusionRun,
    mut progress: impl FnMut(&mut FusionRun, &OfflineStats),
) -> Result<OfflineStats, OfflineError> {
    let pcap = dir.join("lidar.pcap");
    let pcap = pcap.is_file().then(|| PcapFile::open(&pcap)).transpose()?;
    let store_dir = dir.join("camera");
    let store = store_dir
        .join(hal::record::frame_store::DATA_FILE)
        .is_file()
        .then(|| FrameStore::open(&store_dir))
        .transpose()?;
    let mut datagrams = match &pcap {
        Some(p) => Some(p.datagrams(Some(DATA_PORT))?.peekable()),
        None => None,
    };
    let mut stats = OfflineStats::default();
    let frames = store.as_ref().map_or(0, |s| s.len());
    let mut next_frame = 0usize;
    loop {
        let frame_t = store
            .as_ref()
            .and_then(|s| (next_frame < frames).then(|| s.meta(next_frame)).flatten())
            .map(|m| m.t_host_ns);
        let datagram_t = datagrams.as_mut().and_then(|d| d.peek().map(|g| g.t_ns));
        let take_frame = match (frame_t, datagram_t) {
            (None, None) => break,
            (Some(_), None) => true,
            (None, Some(_)) => false,
            (Some(f), Some(d)) => f < d,
        };
        if take_frame {
            let Some(s) = store.as_ref() else { break };
            let i = next_frame;
            next_frame += 1;
            let Some(meta) = s.meta(i) else { continue };
            match s.frame_checked(i) {
                Ok(Some(bytes)) => {
                    stats.frames += 1;
                    run.frame(&meta.to_camera(bytes.len()), bytes)?;
                }
                Ok(None) => {}
                Err(e) => {
                    stats.damaged_frames += 1;
                    log::warn!("frame store record {i}: {e}; skipped");
                }
            }
        } else if let Some(g) = datagrams.as_mut().and_then(|d| d.next()) {
            stats.datagrams += 1;
            run.datagram(g.t_ns, g.payload)?;
        }
        progress(run, &stats);
    }
    Ok(stats)
}
