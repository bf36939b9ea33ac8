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

/// Bytes per second the frame's bytes cross the IEEE-1394b bus at: S800's isochronous payload,
/// ~80 MB/s, a figure of the bus standard. A frame reaches the host this long after its
/// readout; what comes on top of it (readout, driver) is the camera's delay, which fusion
/// does not assume: it starts from `[fusion] camera_delay_s` and measures it at the end of the
/// run ([`crate::selfcal`]).
pub const BUS_BYTES_PER_S: f64 = 80e6;

/// How long `len` bytes take across the bus, nanoseconds.
fn transfer_ns(len: usize) -> u64 {
    (len as f64 / BUS_BYTES_PER_S * 1e9).round() as u64
}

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
    /// The camera's delay beyond the bus transfer frames are stamped with until the run has
    /// measured it, seconds (the configured prior).
    pub camera_delay_s: f64,
    /// Measure the delay and the head's mount at the end of the run and re-tag with them.
    pub self_calibrate: bool,
    /// The ceiling sensor and its yaw tracker (none when no sensor looks up).
    pub ceiling: Option<(usize, crate::selfcal::ImageRotation)>,
    /// The surveyed markers' centre heights in E, by id (those with a surveyed height).
    pub marker_heights: std::collections::BTreeMap<u32, f64>,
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
    /// Self-calibration: the ceiling sensor's tracking and the end-of-run pass.
    pub selfcal: Duration,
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
    /// The delay beyond the bus transfer that exposure times are computed with, seconds.
    camera_delay_s: f64,
    self_calibrate: bool,
    ceiling: Option<(usize, crate::selfcal::ImageRotation)>,
    /// The ceiling sensor's yaw between frames (frame ids, increment).
    yaw_increments: Vec<(u64, u64, crate::selfcal::YawIncrement)>,
    /// Every measured marker sighting (for the head's mount).
    sightings: Vec<crate::selfcal::MarkerSighting>,
    /// Surveyed marker heights in E, by id (the head's height from the markers' elevations).
    marker_heights: std::collections::BTreeMap<u32, f64>,
    /// The previous frame the ceiling tracker saw.
    ceiling_prev: Option<u64>,
    /// What the end-of-run self-calibration found.
    self_calibration: Option<crate::selfcal::SelfCalibration>,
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
            camera_delay_s: setup.camera_delay_s,
            self_calibrate: setup.self_calibrate,
            ceiling: setup.ceiling,
            yaw_increments: Vec::new(),
            sightings: Vec::new(),
            marker_heights: setup.marker_heights,
            ceiling_prev: None,
            self_calibration: None,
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
            // The stamp is the exposure's, on the bus clock; what follows it is the camera's
            // fixed delay and the transfer, which varies with the JPEG's size (a tenth of a
            // millisecond per 8 kB): the model is fitted to the arrival less the transfer, so
            // its lower envelope is not the smallest frames' and a large frame is not stamped
            // early.
            .map(|c| {
                self.camera_clock.observe(
                    c.to_secs_f64(),
                    t_fit_ns.saturating_sub(transfer_ns(meta.len)),
                )
            });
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
            let seen = self.camera.take_sightings();
            self.sightings.extend(seen);
            let t0 = Instant::now();
            self.track_ceiling(frame_id, t_us, bytes, meta.mode);
            self.times.selfcal += t0.elapsed();
        }
        self.tag_ready(false);
        Ok(())
    }

    /// The ceiling sensor's yaw since the previous frame, kept for the delay estimate. A
    /// sensor image that does not decode breaks the chain (no increment across it).
    fn track_ceiling(&mut self, frame_id: u64, t_us: f64, bytes: &[u8], mode: hal::ladybug::Mode) {
        let Some((sensor, tracker)) = self.ceiling.as_mut() else {
            return;
        };
        let code = self.camera.bayer_to_gray();
        let result = match self.camera.mosaic(bytes, mode, *sensor) {
            Ok(mosaic) => tracker.frame(t_us, mosaic, code).map_err(|e| e.to_string()),
            Err(e) => {
                tracker.reset();
                Err(e.to_string())
            }
        };
        match result {
            Ok(Some(inc)) => {
                if let Some(prev) = self.ceiling_prev {
                    self.yaw_increments.push((prev, frame_id, inc));
                }
            }
            Ok(None) => {}
            Err(e) => log::debug!("frame {frame_id}: ceiling sensor not tracked: {e}"),
        }
        self.ceiling_prev = Some(frame_id);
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
        // The final clock fits for every exposure time.
        self.camera_clock.refit();
        if self.self_calibrate && report.batch_ran {
            let t0 = Instant::now();
            self.run_self_calibration()?;
            self.times.selfcal += t0.elapsed();
        }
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

    /// The end-of-run self-calibration: the increments re-timed with the final clock fits,
    /// the delay and the head's mount measured, the graph re-solved with them, and the delay
    /// and the head the final tags use updated.
    fn run_self_calibration(&mut self) -> Result<(), FuseError> {
        // Every frame's exposure with the final clock fits, once (increments and sightings
        // share their frames).
        let exposure: Vec<Option<f64>> = (0..self.frames.len())
            .map(|i| {
                let r = &self.frames[i];
                self.exposure_us(self.frame_fit_ns(i), r.cycle_s, r.len)
            })
            .collect();
        let at = |f: u64| exposure.get(f as usize).copied().flatten();
        let increments: Vec<crate::selfcal::YawIncrement> = self
            .yaw_increments
            .iter()
            .filter_map(|&(f0, f1, inc)| {
                Some(crate::selfcal::YawIncrement {
                    t0_us: at(f0)?,
                    t1_us: at(f1)?,
                    ..inc
                })
            })
            .collect();
        let sightings: Vec<crate::selfcal::TimedSighting> = self
            .sightings
            .iter()
            .filter_map(|s| {
                Some(crate::selfcal::TimedSighting {
                    t_us: at(s.frame_id)?,
                    sighting: *s,
                })
            })
            .collect();
        let head = hal::ladybug::HeadModel::new(self.rig.sensors);
        let cal = crate::selfcal::calibrate(
            &mut self.graph,
            &crate::selfcal::Evidence {
                sensors: &self.rig.sensors,
                increments: &increments,
                sightings: &sightings,
                sigma_bearing_rad: self.sigma_bearing_rad,
                sigma_range_m: self.sigma_range_m,
                marker_heights: &self.marker_heights,
                platform_z_m: self.rig.platform_z_m,
                prior_delay_s: self.camera_delay_s,
            },
            &LmParams::default(),
        )?;
        match &cal.time_offset {
            Ok(t) => log::info!(
                "camera delay: {:.2} +- {:.2} ms (prior {:.2} ms, {} image-rotation increments)",
                t.delay_s * 1e3,
                t.sigma_s * 1e3,
                t.prior_s * 1e3,
                t.increments
            ),
            Err(e) => log::warn!("camera delay not measured: {e}; the prior stays"),
        }
        match &cal.head {
            Ok(h) => log::info!(
                "head mount: dx {:+.1} +- {:.1} mm, dy {:+.1} +- {:.1} mm, dyaw {:+.3} +- {:.3} deg \
                 from {} sightings{}",
                h.correction.dx_m * 1e3,
                h.sigma.dx_m * 1e3,
                h.correction.dy_m * 1e3,
                h.sigma.dy_m * 1e3,
                h.correction.dyaw_rad.to_degrees(),
                h.sigma.dyaw_rad.to_degrees(),
                h.sightings,
                if cal.head_applied { "" } else { " (not constrained: not applied)" }
            ),
            Err(e) => log::warn!("head mount not measured: {e}"),
        }
        match &cal.tilt {
            Ok(t) => log::info!(
                "head tilt: roll {:+.3} +- {:.3} deg, pitch {:+.3} +- {:.3} deg from {} marker edges",
                t.droll_rad.to_degrees(),
                t.sigma_roll_rad.to_degrees(),
                t.dpitch_rad.to_degrees(),
                t.sigma_pitch_rad.to_degrees(),
                t.edges
            ),
            Err(e) => log::warn!("head tilt not measured: {e}"),
        }
        self.camera_delay_s += cal.delay_change_s();
        self.rig.sensors = head.corrected(&cal.applied_correction()).sensors;
        self.self_calibration = Some(cal);
        Ok(())
    }

    /// What the end-of-run self-calibration found (`None` before the end, or when off).
    pub fn self_calibration(&self) -> Option<&crate::selfcal::SelfCalibration> {
        self.self_calibration.as_ref()
    }

    /// The camera delay beyond the bus transfer the exposure times use now, seconds.
    pub fn camera_delay_s(&self) -> f64 {
        self.camera_delay_s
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

    /// Exposure on the LIDAR timeline: the frame's readout end (the arrival less the frame's
    /// bus transfer; from the camera clock model when the frame has a cycle-time stamp, else
    /// its host stamp) minus the camera's delay.
    fn exposure_us(&self, t_host_ns: u64, cycle_s: Option<f64>, len: usize) -> Option<f64> {
        let readout_ns = cycle_s
            .and_then(|x| self.camera_clock.arrival_ns(x))
            .unwrap_or_else(|| t_host_ns.saturating_sub(transfer_ns(len)));
        let readout_us = self.lidar.sensor_us(readout_ns)?;
        Some(readout_us - self.camera_delay_s * 1e6)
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
