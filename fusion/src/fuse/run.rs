//! One fusion run: LIDAR datagrams and camera frames in (in arrival order), odometry, marker
//! keyframes and the incremental smoother in the middle, and out every camera frame tagged
//! with the platform pose at its exposure (online, then final after the batch pass).
//!
//! Everything a database needs is kept here in memory, in the order it happened (a thesis
//! run is ~4,200 frames and poses; an hour is ten times that, a few MB), and handed out
//! incrementally with [`FusionRun::take_new`], so the writer can persist it every second and
//! the end-of-run pass can re-tag every frame.

use std::collections::VecDeque;
use std::time::{Duration, Instant};

use hal::source::CameraFrameMeta;
use hal::velodyne::Calibration;

use crate::odometry::OdometryConfig;
use crate::smoother::batch::LmParams;

use super::camera::{CameraFront, CameraFrontError, CameraFrontStats};
use super::camera_clock::CameraClock;
use super::gaps::GapLog;
use super::geotag::Rig;
use super::graph::{GraphConfig, GraphError, KeyframeFactor, KeyframeOutcome, RunGraph};
use super::host_clock_steps::HostClockSteps;
use super::lidar::LidarFront;
use super::records::{FrameRecord, GapRecord, KeyframeRecord, NewRecords, PoseRecord, Tag, Taken};

/// The Ladybug3's delay from exposure to host arrival: sensor readout plus the frame's bytes
/// crossing the IEEE-1394b bus (S800 isochronous payload, ~80 MB/s). The same figures the
/// simulator models (`sim::camera::clock`); on the cart the live dc1394 backend can
/// measure it from the frame's cycle-time stamp against the host's cycle timer.
pub const READOUT_S: f64 = 0.004;
/// Bytes per second of the bus (see [`READOUT_S`]).
pub const BUS_BYTES_PER_S: f64 = 80e6;

/// Everything a fusion run is built from.
pub struct FuseSetup {
    /// The LIDAR's calibration.
    pub calibration: Calibration,
    /// The LIDAR odometry's settings.
    pub odometry: OdometryConfig,
    /// The camera front end (decoder, marker detector, keyframe selector).
    pub camera: CameraFront,
    /// The camera head on the platform.
    pub rig: Rig,
    /// The factor graph's settings.
    pub graph: GraphConfig,
    /// The surveyed landmarks, by marker id.
    pub survey: std::collections::BTreeMap<u32, crate::smoother::se2::Point2>,
    /// Sigma of a keyframe's bearing, radians.
    pub sigma_bearing_rad: f64,
    /// Sigma of a keyframe's range, metres.
    pub sigma_range_m: f64,
    /// Run the batch pass at the end.
    pub batch_after_run: bool,
}

/// Where the time went, per stage.
#[derive(Debug, Clone, Copy, Default)]
pub struct StageTimes {
    /// LIDAR decode, scan assembly and odometry.
    pub lidar: Duration,
    /// Camera decode, marker detection and measurement.
    pub markers: Duration,
    /// The smoother (incremental updates and the batch pass).
    pub smoother: Duration,
    /// Interpolating tags.
    pub tagging: Duration,
}

/// The end-of-run pass's figures.
#[derive(Debug, Clone, Copy, Default)]
pub struct FinishReport {
    /// The batch pass's error before it started.
    pub batch_initial_error: f64,
    /// Its error at the end.
    pub batch_final_error: f64,
    /// Its iterations.
    pub batch_iterations: usize,
    /// Whether it ran at all (configured, and a graph to run on).
    pub batch_ran: bool,
}

/// Why the run stopped.
#[derive(Debug, thiserror::Error)]
pub enum FuseError {
    /// The factor graph refused a factor or failed to solve.
    #[error(transparent)]
    Graph(#[from] GraphError),
    /// The camera front end failed.
    #[error(transparent)]
    Camera(#[from] CameraFrontError),
    /// The calibration does not fit the LIDAR model.
    #[error("LIDAR calibration: {0}")]
    Calibration(#[from] hal::velodyne::CalibrationError),
}

/// One run of the fusion.
pub struct FusionRun {
    lidar: LidarFront,
    camera: CameraFront,
    graph: RunGraph,
    rig: Rig,
    sigma_bearing_rad: f64,
    sigma_range_m: f64,
    batch_after_run: bool,
    frames: Vec<FrameRecord>,
    /// Frames (indices into `frames`) waiting for a pose after their exposure.
    untagged: VecDeque<usize>,
    /// Frames before this index have their online tag.
    tagged_upto: usize,
    poses: Vec<PoseRecord>,
    keyframes: Vec<KeyframeRecord>,
    gaps: GapLog,
    /// How much of each record [`FusionRun::take_new`] has handed out.
    taken: Taken,
    /// Host clock steps, found by the LIDAR's clock and taken out of every host stamp
    /// before it reaches the clock fits.
    host_steps: HostClockSteps,
    camera_clock: CameraClock,
    /// Time per stage.
    pub times: StageTimes,
}

impl FusionRun {
    /// A run from its setup.
    pub fn new(setup: FuseSetup) -> Result<Self, FuseError> {
        Ok(FusionRun {
            lidar: LidarFront::new(&setup.calibration, setup.odometry)?,
            camera: setup.camera,
            graph: RunGraph::new(setup.graph, setup.survey),
            rig: setup.rig,
            sigma_bearing_rad: setup.sigma_bearing_rad,
            sigma_range_m: setup.sigma_range_m,
            batch_after_run: setup.batch_after_run,
            frames: Vec::new(),
            untagged: VecDeque::new(),
            tagged_upto: 0,
            poses: Vec::new(),
            keyframes: Vec::new(),
            gaps: GapLog::new(),
            taken: Taken::default(),
            host_steps: HostClockSteps::new(),
            camera_clock: CameraClock::default(),
            times: StageTimes::default(),
        })
    }

    /// One LIDAR datagram (UDP payload and host receive stamp).
    pub fn datagram(&mut self, t_host_ns: u64, payload: &[u8]) -> Result<(), FuseError> {
        let rate = self.lidar.clock().rate;
        let verdict = self
            .host_steps
            .datagram(t_host_ns, payload, rate, &mut self.gaps);
        if let Some(held) = verdict.released {
            self.lidar_datagram(held.t_fit_ns, &held.payload)?;
        }
        match verdict.t_fit_ns {
            Some(t_fit_ns) => self.lidar_datagram(t_fit_ns, payload),
            None => Ok(()),
        }
    }

    /// A datagram, its host stamp on the clock fits' timeline, into the LIDAR front end, and
    /// the scan it completes into the graph.
    fn lidar_datagram(&mut self, t_fit_ns: u64, payload: &[u8]) -> Result<(), FuseError> {
        let t0 = Instant::now();
        let step = self.lidar.datagram(t_fit_ns, payload);
        self.times.lidar += t0.elapsed();
        let Some(step) = step else {
            return Ok(());
        };
        self.add_scan(&step)?;
        self.tag_ready(false);
        Ok(())
    }

    /// A registered scan into the graph, its pose recorded, the keyframes it brackets settled.
    fn add_scan(&mut self, step: &super::lidar::ScanStep) -> Result<(), FuseError> {
        let t0 = Instant::now();
        let motion = step.odometry.registration.map(|r| r.motion);
        let added = self.graph.add_scan(step.t_us, motion.as_ref())?;
        self.times.smoother += t0.elapsed();
        let id = self.graph.len() as u64 - 1;
        let clock = self.lidar.clock();
        self.poses.push(PoseRecord {
            id,
            t_us: step.t_us,
            t_host_ns: (clock.host_s(step.t_us) * 1e9).max(0.0) as u64,
            online: self.graph.pose(id).unwrap_or_default(),
            degenerate: step
                .odometry
                .registration
                .is_some_and(|r| r.degeneracy.is_degenerate()),
        });
        self.settle_keyframes(added);
        Ok(())
    }

    /// One camera frame: its bytes and what the camera source said about it.
    pub fn frame(&mut self, meta: &CameraFrameMeta, bytes: &[u8]) -> Result<(), FuseError> {
        let frame_id = self.frames.len() as u64;
        self.gaps.camera_frame(meta);
        let t_fit_ns = self.host_steps.frame(meta.t_host_ns);
        let cycle_s = meta
            .cycle_time
            .map(|c| self.camera_clock.observe(c.to_secs_f64(), t_fit_ns));
        let t_us = self.exposure_us(t_fit_ns, cycle_s, meta.len);
        self.frames.push(FrameRecord {
            frame_id,
            t_host_ns: meta.t_host_ns,
            sequence: meta.sequence,
            cycle_time_ns: meta
                .cycle_time
                .map(|c| (c.to_secs_f64() * 1e9).round() as u64),
            len: meta.len,
            cycle_s,
            t_us,
            online: None,
            final_tag: None,
        });
        self.untagged.push_back(self.frames.len() - 1);
        // Markers need the frame's place on the LIDAR timeline; before the first LIDAR packet
        // there is none (and no pose to attach a measurement to).
        if let Some(t_us) = t_us {
            let t0 = Instant::now();
            let closed = self
                .camera
                .frame(frame_id, t_us, bytes, meta.mode, &self.rig);
            self.times.markers += t0.elapsed();
            self.add_keyframes(closed)?;
        }
        self.tag_ready(false);
        Ok(())
    }

    /// The end of the stream: the last scan, the open keyframe runs, the remaining frames
    /// tagged, then (if configured) the batch pass and every frame and pose re-tagged.
    pub fn finish(&mut self) -> Result<FinishReport, FuseError> {
        // A datagram still held had no successor to tell a clock step from a delay: its
        // stamp is taken as it came.
        if let Some(held) = self.host_steps.finish() {
            self.lidar_datagram(held.t_fit_ns, &held.payload)?;
        }
        let t0 = Instant::now();
        let steps = self.lidar.finish();
        self.times.lidar += t0.elapsed();
        for step in steps {
            self.add_scan(&step)?;
        }
        let closed = self.camera.finish();
        self.add_keyframes(closed)?;
        self.tag_ready(true);
        let mut report = FinishReport::default();
        if self.batch_after_run && !self.graph.is_empty() {
            let t0 = Instant::now();
            let (e0, e1, it) = self.graph.finish(&LmParams::default())?;
            self.times.smoother += t0.elapsed();
            report = FinishReport {
                batch_initial_error: e0,
                batch_final_error: e1,
                batch_iterations: it,
                batch_ran: true,
            };
        }
        // The final tags, with the final clock fits for every exposure time.
        self.camera_clock.refit();
        let t0 = Instant::now();
        for i in 0..self.frames.len() {
            let f = &self.frames[i];
            let t_us = self.exposure_us(self.frame_fit_ns(i), f.cycle_s, f.len);
            let tag = t_us.and_then(|t| self.tag_at(t));
            let f = &mut self.frames[i];
            f.t_us = t_us.or(f.t_us);
            f.final_tag = tag;
        }
        self.times.tagging += t0.elapsed();
        Ok(report)
    }

    /// Records since the last call (frames once they have their online tag).
    pub fn take_new(&mut self) -> NewRecords<'_> {
        let from = self.taken;
        // Keyframes are handed out once their outcome is settled.
        let keyframes_end = self.keyframes[from.keyframes..]
            .iter()
            .position(|r| r.outcome.is_none())
            .map_or(self.keyframes.len(), |i| from.keyframes + i);
        let gaps = self.gaps.records();
        self.taken = Taken {
            frames: self.tagged_upto,
            poses: self.poses.len(),
            keyframes: keyframes_end,
            gaps: gaps.len(),
        };
        NewRecords {
            frames: &self.frames[from.frames..self.tagged_upto],
            poses: &self.poses[from.poses..],
            keyframes: &self.keyframes[from.keyframes..keyframes_end],
            gaps: &gaps[from.gaps..],
        }
    }

    /// Every frame so far.
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }

    /// Every smoother pose so far.
    pub fn poses(&self) -> &[PoseRecord] {
        &self.poses
    }

    /// Every keyframe so far.
    pub fn keyframes(&self) -> &[KeyframeRecord] {
        &self.keyframes
    }

    /// Every gap so far.
    pub fn gaps(&self) -> &[GapRecord] {
        self.gaps.records()
    }

    /// The graph (estimates, factors, landmarks).
    pub fn graph(&self) -> &RunGraph {
        &self.graph
    }

    /// The camera head.
    pub fn rig(&self) -> &Rig {
        &self.rig
    }

    /// The LIDAR front end's counters and clock.
    pub fn lidar(&self) -> &LidarFront {
        &self.lidar
    }

    /// The camera front end's counters.
    pub fn camera_stats(&self) -> CameraFrontStats {
        self.camera.stats
    }

    /// Exposure on the LIDAR timeline: the arrival (from the camera clock model when the frame
    /// has a cycle-time stamp, else its host stamp) minus the transfer delay.
    fn exposure_us(&self, t_host_ns: u64, cycle_s: Option<f64>, len: usize) -> Option<f64> {
        let arrival_ns = cycle_s
            .and_then(|x| self.camera_clock.arrival_ns(x))
            .unwrap_or(t_host_ns);
        let arrival_us = self.lidar.sensor_us(arrival_ns)?;
        Some(arrival_us - (READOUT_S + len as f64 / BUS_BYTES_PER_S) * 1e6)
    }

    fn add_keyframes(
        &mut self,
        closed: Vec<crate::markers::Keyframe<super::camera::Sighting>>,
    ) -> Result<(), FuseError> {
        for k in closed {
            let s = k.sighting;
            let factor = KeyframeFactor {
                t_us: s.t_us,
                marker: k.marker,
                bearing_rad: s.measurement.bearing_rad,
                range_m: s.measurement.range_m,
                sigma_bearing_rad: self.sigma_bearing_rad,
                sigma_range_m: self.sigma_range_m,
            };
            log::info!(
                "keyframe: marker {} pass {} (s{}, frame {}, {} frames in the run, {:.0} px off \
                 centre): bearing {:.2} deg, range {:.3} m (area model {}, PnP {}{})",
                k.marker,
                k.pass,
                k.sensor,
                s.frame_id,
                k.run_frames,
                k.offset_px,
                s.measurement.bearing_rad.to_degrees(),
                s.measurement.range_m,
                s.measurement
                    .area_range_m
                    .map_or("-".to_owned(), |r| format!("{r:.3} m")),
                s.measurement
                    .pnp_range_m
                    .map_or("-".to_owned(), |r| format!("{r:.3} m")),
                if s.measurement.pnp_ambiguous {
                    ", ambiguous flip"
                } else {
                    ""
                },
            );
            let t0 = Instant::now();
            let outcome = self.graph.add_keyframe(factor)?;
            self.times.smoother += t0.elapsed();
            self.keyframes.push(KeyframeRecord {
                marker: k.marker,
                pass: k.pass,
                sensor: k.sensor,
                frame_id: s.frame_id,
                t_us: s.t_us,
                run_frames: k.run_frames,
                measurement: s.measurement,
                outcome,
            });
        }
        Ok(())
    }

    /// Fills in the outcome of keyframes the graph has now added.
    fn settle_keyframes(&mut self, added: Vec<(KeyframeFactor, KeyframeOutcome)>) {
        for (factor, outcome) in added {
            if let Some(r) =
                self.keyframes.iter_mut().rev().find(|r| {
                    r.outcome.is_none() && r.marker == factor.marker && r.t_us == factor.t_us
                })
            {
                r.outcome = Some(outcome);
            }
        }
    }

    /// Tags the waiting frames whose exposure a pose now brackets (all of them at the end).
    fn tag_ready(&mut self, all: bool) {
        let t0 = Instant::now();
        let last = self.graph.last_t_us();
        while let Some(&i) = self.untagged.front() {
            let f = &self.frames[i];
            let t_us = f
                .t_us
                .or_else(|| self.exposure_us(self.frame_fit_ns(i), f.cycle_s, f.len));
            let ready = match (t_us, last) {
                (Some(t), Some(l)) => all || t <= l,
                _ => false,
            };
            if !ready {
                if all {
                    // No LIDAR clock at all: nothing can tag it.
                    self.untagged.pop_front();
                    self.tagged_upto = self.tagged_upto.max(i + 1);
                    continue;
                }
                break;
            }
            let tag = t_us.and_then(|t| self.tag_at(t));
            let f = &mut self.frames[i];
            f.t_us = t_us;
            f.online = tag;
            self.untagged.pop_front();
            self.tagged_upto = self.tagged_upto.max(i + 1);
        }
        self.times.tagging += t0.elapsed();
    }

    /// Frame `i`'s host stamp on the clock fits' timeline (before any host clock step).
    fn frame_fit_ns(&self, i: usize) -> u64 {
        self.host_steps.frame_fit_ns(i, self.frames[i].t_host_ns)
    }

    fn tag_at(&self, t_us: f64) -> Option<Tag> {
        self.graph.pose_at(t_us).map(|(platform, covariance)| Tag {
            platform,
            covariance,
        })
    }
}
