//! The run's gap log: every gap in the data recorded once, with a warning, in the order it
//! was found; and the camera's lost frames, told by its sequence ids.
//!
//! Gaps are found in more than one place (the camera's sequence ids here, the LIDAR's own
//! clock in [`host_clock_steps`](super::host_clock_steps)), but they are one record type
//! with one log line and one order, which is what the database's `gaps` table and the
//! operator read. The camera's rule for lost frames is the HAL's
//! ([`SequenceTracker`]: the one the camera sources use too), so a jump of the sequence id
//! means the same number of lost frames everywhere.

use hal::ladybug::sequence::SequenceTracker;
use hal::source::CameraFrameMeta;

use super::records::{GapKind, GapRecord};

/// Every gap of a run, and what it takes to find the camera's.
#[derive(Debug, Clone, Default)]
pub struct GapLog {
    records: Vec<GapRecord>,
    /// The camera's sequence ids so far.
    sequence: SequenceTracker,
    /// Host stamp of the last camera frame, ns (where a camera gap starts).
    last_frame_host_ns: Option<u64>,
}

impl GapLog {
    /// A log with no gap.
    pub fn new() -> Self {
        Self::default()
    }

    /// Records a gap of `kind` between host stamps `t_start_host_ns` and `t_end_host_ns`,
    /// and logs it as a warning.
    pub fn record(
        &mut self,
        kind: GapKind,
        t_start_host_ns: u64,
        t_end_host_ns: u64,
        detail: String,
    ) {
        log::warn!("{} gap: {detail}", kind.as_str());
        self.records.push(GapRecord {
            kind,
            t_start_host_ns,
            t_end_host_ns,
            detail,
        });
    }

    /// A camera frame arrived: records the frames lost before it, by its sequence id (the
    /// HAL's rule: a jump forward is lost frames, a duplicate, a jump backwards or one too
    /// far is none) or as its source counted them, whichever is more. A frame without a
    /// sequence id says nothing about lost frames.
    pub fn camera_frame(&mut self, meta: &CameraFrameMeta) {
        if let Some(seq) = meta.sequence {
            let dropped = self.sequence.observe(seq).max(meta.dropped);
            if dropped > 0 {
                let start = self.last_frame_host_ns.unwrap_or(meta.t_host_ns);
                self.record(
                    GapKind::Camera,
                    start,
                    meta.t_host_ns,
                    format!("{dropped} camera frames missing before sequence {seq}"),
                );
            }
        }
        self.last_frame_host_ns = Some(meta.t_host_ns);
    }

    /// Every gap so far, in the order found.
    pub fn records(&self) -> &[GapRecord] {
        &self.records
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::ladybug::Mode;

    fn meta(t_host_ns: u64, sequence: Option<u32>, dropped: u32) -> CameraFrameMeta {
        CameraFrameMeta {
            len: 0,
            t_host_ns,
            cycle_time: None,
            sequence,
            mode: Mode::default(),
            dropped,
        }
    }

    #[test]
    fn a_sequence_jump_is_one_camera_gap_from_the_frame_before() {
        let mut g = GapLog::new();
        g.camera_frame(&meta(100, Some(7), 0));
        g.camera_frame(&meta(200, Some(8), 0));
        assert!(g.records().is_empty());
        g.camera_frame(&meta(600, Some(12), 0));
        let r = g.records();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!(r[0].kind, GapKind::Camera);
        assert_eq!((r[0].t_start_host_ns, r[0].t_end_host_ns), (200, 600));
        assert_eq!(r[0].detail, "3 camera frames missing before sequence 12");
    }

    #[test]
    fn restarts_and_duplicates_are_no_gap_but_the_source_s_count_is() {
        let mut g = GapLog::new();
        g.camera_frame(&meta(100, Some(10), 0));
        g.camera_frame(&meta(200, Some(11), 0));
        // The same frame twice.
        g.camera_frame(&meta(300, Some(11), 0));
        // Backwards: the head restarted.
        g.camera_frame(&meta(400, Some(3), 0));
        // Too far forward (more than 19 hours of frames): a restart too.
        g.camera_frame(&meta(500, Some(3 + (1 << 21)), 0));
        assert!(g.records().is_empty(), "{:?}", g.records());
        // No sequence id: nothing to go by, not even the source's count.
        g.camera_frame(&meta(600, None, 4));
        assert!(g.records().is_empty(), "{:?}", g.records());
        // The source dropped more than the sequence id shows.
        g.camera_frame(&meta(700, Some(4 + (1 << 21)), 2));
        let r = g.records();
        assert_eq!(r.len(), 1, "{r:?}");
        assert_eq!((r[0].t_start_host_ns, r[0].t_end_host_ns), (600, 700));
        assert_eq!(
            r[0].detail,
            format!("2 camera frames missing before sequence {}", 4 + (1 << 21))
        );
    }

    #[test]
    fn the_sequence_id_wraps_past_u32_max() {
        let mut g = GapLog::new();
        g.camera_frame(&meta(100, Some(u32::MAX - 1), 0));
        g.camera_frame(&meta(200, Some(u32::MAX), 0));
        g.camera_frame(&meta(300, Some(0), 0));
        assert!(g.records().is_empty(), "{:?}", g.records());
        g.camera_frame(&meta(400, Some(2), 0));
        assert_eq!(g.records().len(), 1, "{:?}", g.records());
        assert_eq!(
            g.records()[0].detail,
            "1 camera frames missing before sequence 2"
        );
    }
}
