//! Dropped-frame detection from the image-info sequence id.
//!
//! The camera counts frames from power-up and writes the count into every JPEG frame
//! (0x020). On current Linux kernels libdc1394's `frames_behind` is always 0, so the sequence
//! id is the only trustworthy witness of frames lost anywhere between the sensor and the
//! application (bus, DMA ring, or a slow consumer).

/// Largest forward jump still read as lost frames rather than a restarted camera: about 19
/// hours at 15 fps. A jump beyond it, or backwards, means the head was power-cycled or reset.
pub const MAX_GAP: u32 = 1 << 20;

/// Follows a stream's sequence ids and says how many frames went missing before each one.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct SequenceTracker {
    last: Option<u32>,
    dropped_total: u64,
    restarts: u64,
    duplicates: u64,
}

impl SequenceTracker {
    /// A tracker that has seen no frame.
    pub const fn new() -> SequenceTracker {
        SequenceTracker {
            last: None,
            dropped_total: 0,
            restarts: 0,
            duplicates: 0,
        }
    }

    /// Records the frame with sequence id `seq` and returns how many frames were lost since
    /// the previous one (0 for the first frame, a duplicate, or after a camera restart).
    pub fn observe(&mut self, seq: u32) -> u32 {
        let dropped = match self.last {
            None => 0,
            Some(last) => {
                let step = seq.wrapping_sub(last);
                if step == 0 {
                    self.duplicates += 1;
                    0
                } else if step <= MAX_GAP {
                    step - 1
                } else {
                    self.restarts += 1;
                    log::warn!("camera sequence id went from {last} to {seq}: camera restarted?");
                    0
                }
            }
        };
        self.last = Some(seq);
        self.dropped_total += dropped as u64;
        dropped
    }

    /// Frames lost so far.
    pub const fn dropped_total(&self) -> u64 {
        self.dropped_total
    }

    /// Times the sequence restarted (went backwards or jumped too far).
    pub const fn restarts(&self) -> u64 {
        self.restarts
    }

    /// Frames seen twice in a row.
    pub const fn duplicates(&self) -> u64 {
        self.duplicates
    }

    /// The last sequence id seen.
    pub const fn last(&self) -> Option<u32> {
        self.last
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gaps_count_as_drops_and_restarts_do_not() {
        let mut t = SequenceTracker::new();
        assert_eq!(t.observe(10), 0);
        assert_eq!(t.observe(11), 0);
        assert_eq!(t.observe(14), 2);
        assert_eq!(t.observe(14), 0);
        assert_eq!(t.duplicates(), 1);
        assert_eq!(t.observe(3), 0); // power cycle
        assert_eq!(t.restarts(), 1);
        assert_eq!(t.observe(4), 0);
        assert_eq!(t.dropped_total(), 2);
        // Wrapping past u32::MAX is a normal step.
        let mut w = SequenceTracker::new();
        w.observe(u32::MAX);
        assert_eq!(w.observe(1), 1);
        assert_eq!(w.last(), Some(1));
    }
}
