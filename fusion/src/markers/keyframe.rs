//! Keyframes: one measurement per marker per pass (DESIGN.md, "Keyframes").
//!
//! For each marker the frames where it is detected with its centre within the threshold of
//! the image centre form runs, one per pass; a run closes online when the marker's centre
//! moves back beyond the threshold or the marker is not detected in a frame of that sensor
//! (lost), and yields the sighting nearest the image centre. The marker id is the data
//! association, so one keyframe per pass gives unambiguous loop closures.

use std::collections::BTreeMap;

/// A closed run's chosen sighting.
#[derive(Debug, Clone, PartialEq)]
pub struct Keyframe<T> {
    /// Marker id.
    pub marker: u32,
    /// Sensor the run was seen by.
    pub sensor: usize,
    /// Pass number of this marker (0 = first keyframe of the marker, counted over sensors).
    pub pass: u32,
    /// Frames in the run.
    pub run_frames: u32,
    /// Distance from the image centre of the chosen sighting, pixels.
    pub offset_px: f64,
    /// The caller's sighting (measurement, time, frame id).
    pub sighting: T,
}

#[derive(Debug, Clone)]
struct Run<T> {
    best_offset_px: f64,
    best: T,
    frames: u32,
}

/// The online keyframe selector, per sensor and marker.
#[derive(Debug, Clone)]
pub struct KeyframeSelector<T> {
    threshold_px: f64,
    open: BTreeMap<(usize, u32), Run<T>>,
    passes: BTreeMap<u32, u32>,
}

impl<T: Clone> KeyframeSelector<T> {
    /// A selector opening runs below `threshold_px` from the image centre.
    pub fn new(threshold_px: f64) -> Self {
        KeyframeSelector {
            threshold_px,
            open: BTreeMap::new(),
            passes: BTreeMap::new(),
        }
    }

    /// One frame of `sensor`: every marker detected in it, with its centre's distance from
    /// the image centre. Returns the keyframes of the runs this frame closes.
    pub fn frame(
        &mut self,
        sensor: usize,
        sightings: impl IntoIterator<Item = (u32, f64, T)>,
    ) -> Vec<Keyframe<T>> {
        let mut inside: BTreeMap<u32, (f64, T)> = BTreeMap::new();
        for (id, offset_px, s) in sightings {
            if offset_px < self.threshold_px {
                // Duplicate ids in one frame (two printed copies): keep the nearer one.
                let keep = inside.get(&id).is_none_or(|(o, _)| offset_px < *o);
                if keep {
                    inside.insert(id, (offset_px, s));
                }
            }
        }
        let closing: Vec<(usize, u32)> = self
            .open
            .keys()
            .filter(|(s, id)| *s == sensor && !inside.contains_key(id))
            .copied()
            .collect();
        let mut out = Vec::new();
        for key in closing {
            if let Some(run) = self.open.remove(&key) {
                out.push(self.close(key, run));
            }
        }
        for (id, (offset_px, s)) in inside {
            let run = self.open.entry((sensor, id)).or_insert_with(|| Run {
                best_offset_px: f64::INFINITY,
                best: s.clone(),
                frames: 0,
            });
            run.frames += 1;
            if offset_px < run.best_offset_px {
                run.best_offset_px = offset_px;
                run.best = s;
            }
        }
        out
    }

    /// Closes every open run (end of the run).
    pub fn finish(&mut self) -> Vec<Keyframe<T>> {
        let open = std::mem::take(&mut self.open);
        open.into_iter()
            .map(|(key, run)| self.close(key, run))
            .collect()
    }

    /// Runs open now.
    pub fn open_runs(&self) -> usize {
        self.open.len()
    }

    fn close(&mut self, (sensor, marker): (usize, u32), run: Run<T>) -> Keyframe<T> {
        let pass = self.passes.entry(marker).or_insert(0);
        let k = Keyframe {
            marker,
            sensor,
            pass: *pass,
            run_frames: run.frames,
            offset_px: run.best_offset_px,
            sighting: run.best,
        };
        *pass += 1;
        k
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn one_keyframe_per_pass_at_the_frame_nearest_the_centre() {
        let mut sel = KeyframeSelector::new(100.0);
        let mut keyframes = Vec::new();
        // Two passes of marker 5: offsets fall then rise; frame index as the sighting.
        let offsets = [300.0, 120.0, 90.0, 40.0, 10.0, 35.0, 80.0, 140.0, 500.0];
        let mut frame = 0u32;
        for _pass in 0..2 {
            for o in offsets {
                keyframes.extend(sel.frame(1, [(5, o, frame)]));
                frame += 1;
            }
            // Lost for a while.
            for _ in 0..5 {
                keyframes.extend(sel.frame(1, std::iter::empty()));
                frame += 1;
            }
        }
        assert_eq!(keyframes.len(), 2, "{keyframes:?}");
        assert_eq!(keyframes[0].sighting, 4);
        assert_eq!(keyframes[0].pass, 0);
        assert_eq!(keyframes[0].run_frames, 5);
        assert_eq!(keyframes[1].sighting, 4 + 14);
        assert_eq!(keyframes[1].pass, 1);
        assert_eq!(sel.open_runs(), 0);
    }

    #[test]
    fn a_lost_marker_closes_its_run_and_other_sensors_do_not() {
        let mut sel = KeyframeSelector::new(100.0);
        assert!(sel.frame(1, [(3, 50.0, 'a')]).is_empty());
        // A frame of another sensor without marker 3 does not close s1's run.
        assert!(sel.frame(2, std::iter::empty()).is_empty());
        assert!(sel.frame(1, [(3, 20.0, 'b')]).is_empty());
        let k = sel.frame(1, [(4, 500.0, 'c')]);
        assert_eq!(k.len(), 1);
        assert_eq!(k[0].sighting, 'b');
        assert!(sel.frame(1, [(3, 60.0, 'd')]).is_empty());
        let k = sel.finish();
        assert_eq!((k.len(), k[0].pass, k[0].sighting), (1, 1, 'd'));
    }
}
