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
use hal::velodyne::packet::Packet;
use hal::velodyne::Calibration;
use nalgebra::Matrix3;

use crate::markers::MarkerMeasurement;
use crate::odometry::OdometryConfig;
use crate::smoother::batch::LmParams;
use crate::smoother::se2::Pose2;

use super::camera::{CameraFront, CameraFrontError, CameraFrontStats};
use super::geotag::Rig;
use super::graph::{GraphConfig, GraphError, KeyframeFactor, KeyframeOutcome, RunGraph};
use super::lidar::LidarFront;

/// The Ladybug3's delay from exposure to host arrival: sensor readout plus the frame's bytes
/// crossing the IEEE-1394b bus (S800 isochronous payload, ~80 MB/s). The same figures the
/// simulator models (`sim::camera::clock`); on the cart the live dc1394 backend can
/// measure it from the frame's cycle-time stamp against the host's cycle timer.
pub const READOUT_S: f64 = 0.004;
/// Bytes per second of the bus (see [`READOUT_S`]).
pub const BUS_BYTES_PER_S: f64 = 80e6;

/// A gap in LIDAR data longer than this is recorded (a scan is 100 ms; a packet 0.29 ms).
const LIDAR_GAP: Duration = Duration::from_millis(50);
/// Host stamps of consecutive datagrams disagreeing with the LIDAR's own clock by more than
/// this are a host clock step or a delivery delay (told apart by the next datagram), not
/// receive jitter (kernel receive stamps jitter by well under a millisecond).
const HOST_STEP: Duration = Duration::from_millis(50);
/// The Velodyne's timestamp counts microseconds past the hour.
const HOUR_US: i64 = 3_600_000_000;

/// A datagram held back by [`FusionRun::watch_lidar_stamps`].
struct HeldDatagram {
    t_host_ns: u64,
    payload: Vec<u8>,
    /// How far its host stamp ran ahead of the LIDAR's clock, seconds.
    step_s: f64,
    /// The previous datagram's host stamp, and the LIDAR time between the two.
    last_host_ns: u64,
    sensor_dt_s: f64,
}

/// Everything a fusion run is built from.
pub struct FuseSetup {
    pub calibration: Calibration,
    pub odometry: OdometryConfig,
    pub camera: CameraFront,
    pub rig: Rig,
    pub graph: GraphConfig,
    pub survey: std::collections::BTreeMap<u32, crate::smoother::se2::Point2>,
    /// Sigma of a keyframe's bearing, radians, and of its range, metres.
    pub sigma_bearing_rad: f64,
    pub sigma_range_m: f64,
    /// Run the batch pass at the end.
    pub batch_after_run: bool,
}

/// A platform pose with its covariance (x, y, theta).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tag {
    pub platform: Pose2,
    pub covariance: Matrix3<f64>,
}

/// A camera frame as the run knows it.
#[derive(Debug, Clone)]
pub struct FrameRecord {
    /// The fusion process's frame number, from 0.
    pub frame_id: u64,
    /// Host arrival stamp, ns.
    pub t_host_ns: u64,
    /// The camera's sequence id.
    pub sequence: Option<u32>,
    /// The camera's cycle-time stamp, ns within its 128 s cycle.
    pub cycle_time_ns: Option<u64>,
    /// Bytes of the frame.
    pub len: usize,
    /// The cycle-time stamp unwrapped, seconds (for the camera clock model).
    pub cycle_s: Option<f64>,
    /// Exposure on the LIDAR timeline, microseconds (once the LIDAR clock is known).
    pub t_us: Option<f64>,
    /// The tag when the frame was first tagged.
    pub online: Option<Tag>,
    /// The tag after the end-of-run batch pass.
    pub final_tag: Option<Tag>,
}

/// A keyframe as it went into the graph.
#[derive(Debug, Clone, Copy)]
pub struct KeyframeRecord {
    pub marker: u32,
    pub pass: u32,
    pub sensor: usize,
    pub frame_id: u64,
    pub t_us: f64,
    pub run_frames: u32,
    pub measurement: MarkerMeasurement,
    /// `None` while it waits for the scan after its time.
    pub outcome: Option<KeyframeOutcome>,
}

/// A smoother pose (one per registered scan).
#[derive(Debug, Clone, Copy)]
pub struct PoseRecord {
    pub id: u64,
    pub t_us: f64,
    /// The pose's time on the host timeline, ns (through the LIDAR clock fit).
    pub t_host_ns: u64,
    /// The estimate when the pose was added.
    pub online: Pose2,
    /// The scan was degenerate (a direction held at the motion prior).
    pub degenerate: bool,
}

/// What kind of gap.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum GapKind {
    /// Camera frames lost (sequence jump or frames the source dropped).
    Camera,
    /// No LIDAR data for longer than a few packets.
    Lidar,
    /// A sensor or host clock went backwards or jumped.
    Clock,
}

impl GapKind {
    pub fn as_str(&self) -> &'static str {
        match self {
            GapKind::Camera => "camera",
            GapKind::Lidar => "lidar",
            GapKind::Clock => "clock",
        }
    }
}

/// A gap in the data.
#[derive(Debug, Clone)]
pub struct GapRecord {
    pub kind: GapKind,
    pub t_start_host_ns: u64,
    pub t_end_host_ns: u64,
    pub detail: String,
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
    pub batch_initial_error: f64,
    pub batch_final_error: f64,
    pub batch_iterations: usize,
    pub batch_ran: bool,
}

/// New records since the last [`FusionRun::take_new`].
#[derive(Debug, Default)]
pub struct NewRecords<'a> {
    pub frames: &'a [FrameRecord],
    pub poses: &'a [PoseRecord],
    pub keyframes: &'a [KeyframeRecord],
    pub gaps: &'a [GapRecord],
}

/// Why the run stopped.
#[derive(Debug, thiserror::Error)]
pub enum FuseError {
    #[error(transparent)]
    Graph(#[from] GraphError),
    #[error(transparent)]
    Camera(#[from] CameraFrontError),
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
    gaps: Vec<GapRecord>,
    taken: (usize, usize, usize, usize),
    last_datagram_host_ns: Option<u64>,
    /// The LIDAR's own stamp of that datagram, microseconds past the hour.
    last_datagram_sensor_us: Option<u32>,
    /// The sum of the host clock steps seen so far, ns: subtracted from every host stamp
    /// before it reaches the clock fits, so they stay on one timeline across a step.
    host_step_ns: i64,
    /// `host_step_ns` when each frame (by index) arrived.
    frame_host_steps: Vec<i64>,
    /// A datagram whose host stamp ran ahead of the LIDAR's clock, until the next one says
    /// whether the host clock stepped. A frame arriving in that interval (a fraction of a
    /// millisecond) is placed as if the clock had not stepped.
    held: Option<HeldDatagram>,
    last_sequence: Option<u32>,
    last_frame_host_ns: Option<u64>,
    camera_clock: super::camera_clock::CameraClock,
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
            gaps: Vec::new(),
            taken: (0, 0, 0, 0),
            last_datagram_host_ns: None,
            last_datagram_sensor_us: None,
            host_step_ns: 0,
            frame_host_steps: Vec::new(),
            held: None,
            last_sequence: None,
            last_frame_host_ns: None,
            camera_clock: Default::default(),
            times: StageTimes::default(),
        })
    }

    /// One LIDAR datagram (UDP payload and host receive stamp).
    pub fn datagram(&mut self, t_host_ns: u64, payload: &[u8]) -> Result<(), FuseError> {
        if let Some(held) = self.watch_lidar_stamps(t_host_ns, payload) {
            self.lidar_datagram(unstep(held.t_host_ns, self.host_step_ns), &held.payload)?;
        }
        if self.held.is_some() {
            return Ok(());
        }
        self.lidar_datagram(unstep(t_host_ns, self.host_step_ns), payload)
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
        if let Some(seq) = meta.sequence {
            let missing = self
                .last_sequence
                .map_or(0, |last| seq.wrapping_sub(last).wrapping_sub(1));
            let missing = if missing > 1_000_000 { 0 } else { missing };
            let dropped = missing.max(meta.dropped);
            if dropped > 0 {
                let start = self.last_frame_host_ns.unwrap_or(meta.t_host_ns);
                self.gap(
                    GapKind::Camera,
                    start,
                    meta.t_host_ns,
                    format!("{dropped} camera frames missing before sequence {seq}"),
                );
            }
            self.last_sequence = Some(seq);
        }
        self.last_frame_host_ns = Some(meta.t_host_ns);
        let t_fit_ns = unstep(meta.t_host_ns, self.host_step_ns);
        let cycle_s = meta
            .cycle_time
            .map(|c| self.camera_clock.observe(c.to_secs_f64(), t_fit_ns));
        let t_us = self.exposure_us(t_fit_ns, cycle_s, meta.len);
        self.frame_host_steps.push(self.host_step_ns);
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
        if let Some(held) = self.held.take() {
            self.lidar_datagram(unstep(held.t_host_ns, self.host_step_ns), &held.payload)?;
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
        let (f, p, k, g) = self.taken;
        // Keyframes are handed out once their outcome is settled.
        let k_end = self.keyframes[k..]
            .iter()
            .position(|r| r.outcome.is_none())
            .map_or(self.keyframes.len(), |i| k + i);
        self.taken = (self.tagged_upto, self.poses.len(), k_end, self.gaps.len());
        NewRecords {
            frames: &self.frames[f..self.tagged_upto],
            poses: &self.poses[p..],
            keyframes: &self.keyframes[k..k_end],
            gaps: &self.gaps[g..],
        }
    }

    /// Every frame, pose, keyframe and gap.
    pub fn frames(&self) -> &[FrameRecord] {
        &self.frames
    }
    pub fn poses(&self) -> &[PoseRecord] {
        &self.poses
    }
    pub fn keyframes(&self) -> &[KeyframeRecord] {
        &self.keyframes
    }
    pub fn gaps(&self) -> &[GapRecord] {
        &self.gaps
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
        let step = self.frame_host_steps.get(i).copied().unwrap_or(0);
        unstep(self.frames[i].t_host_ns, step)
    }

    /// Compares a datagram's host stamp with the LIDAR's own stamp against the previous
    /// datagram's. The LIDAR clock runs on through a step of the host clock (NTP, an
    /// operator setting the clock), so a host advance the LIDAR clock does not share is a
    /// host clock step, recorded and taken out of later stamps; an advance both share is
    /// missing data. Without this, a step of seconds bends the host-to-LIDAR clock fit and
    /// every frame after it is tagged with a pose metres away.
    ///
    /// A stamp going backwards can only be a step. One jumping ahead can also be a delivery
    /// delay (a stalled sender or receive path, then the backlog in a burst), which must not
    /// move the timeline: such a datagram is held (`self.held`) until the next one, which
    /// arrives on pace after a step and at once after a delay. Returns the held datagram
    /// once that is decided, to be fed before this one.
    fn watch_lidar_stamps(&mut self, t_host_ns: u64, payload: &[u8]) -> Option<HeldDatagram> {
        // A malformed datagram has no usable stamp; the LIDAR front end counts it.
        let sensor_us = Packet::new_checked(payload).ok()?.timestamp_us();
        let last = self.last_datagram_host_ns.zip(self.last_datagram_sensor_us);
        self.last_datagram_host_ns = Some(t_host_ns);
        self.last_datagram_sensor_us = Some(sensor_us);
        let (last_host_ns, last_sensor_us) = last?;
        // Host seconds per LIDAR second: 1 on the cart, 1/N in a replay at N times real time.
        let rate = match self.lidar.clock().rate {
            r if r > 0.0 => r,
            _ => 1.0,
        };
        let mut sensor_dt_us =
            (i64::from(sensor_us) - i64::from(last_sensor_us)).rem_euclid(HOUR_US);
        if sensor_dt_us > HOUR_US / 2 {
            sensor_dt_us -= HOUR_US;
        }
        let sensor_dt_s = sensor_dt_us as f64 * 1e-6;
        let host_dt_s = (i128::from(t_host_ns) - i128::from(last_host_ns)) as f64 * 1e-9;
        let released = self.held.take().inspect(|held| {
            // On pace: at least half the expected spacing after the held datagram.
            if sensor_dt_us >= 0 && host_dt_s >= 0.5 * rate * sensor_dt_s {
                self.host_step(
                    held.step_s,
                    last_host_ns,
                    held.last_host_ns,
                    held.sensor_dt_s,
                );
            } else {
                log::warn!(
                    "LIDAR datagrams reached the host {:.3} s late (then in a burst): a \
                     delivery delay, not a clock step",
                    held.step_s
                );
            }
        });
        if sensor_dt_us < 0 {
            // Reordered datagrams (or a LIDAR clock reset): nothing to compare the host with.
            return released;
        }
        let step_s = host_dt_s - rate * sensor_dt_s;
        if step_s < -HOST_STEP.as_secs_f64() {
            self.host_step(step_s, t_host_ns, last_host_ns, sensor_dt_s);
        } else if step_s > HOST_STEP.as_secs_f64() {
            self.held = Some(HeldDatagram {
                t_host_ns,
                payload: payload.to_vec(),
                step_s,
                last_host_ns,
                sensor_dt_s,
            });
        } else if sensor_dt_s > LIDAR_GAP.as_secs_f64() {
            self.gap(
                GapKind::Lidar,
                last_host_ns,
                t_host_ns,
                format!("no LIDAR data for {sensor_dt_s:.3} s"),
            );
        }
        released
    }

    /// Records a host clock step of `step_s` between host stamps `a_ns` and `b_ns` of two
    /// datagrams `sensor_dt_s` apart on the LIDAR's clock, and takes it out of later stamps.
    fn host_step(&mut self, step_s: f64, a_ns: u64, b_ns: u64, sensor_dt_s: f64) {
        self.host_step_ns += (step_s * 1e9).round() as i64;
        self.gap(
            GapKind::Clock,
            a_ns.min(b_ns),
            a_ns.max(b_ns),
            format!(
                "the host clock stepped {step_s:+.3} s between two LIDAR datagrams {:.3} ms \
                 apart on the LIDAR's clock; later host stamps are moved back onto the \
                 timeline before the step",
                sensor_dt_s * 1e3
            ),
        );
    }

    fn tag_at(&self, t_us: f64) -> Option<Tag> {
        self.graph.pose_at(t_us).map(|(platform, covariance)| Tag {
            platform,
            covariance,
        })
    }

    fn gap(&mut self, kind: GapKind, t_start_host_ns: u64, t_end_host_ns: u64, detail: String) {
        log::warn!("{} gap: {detail}", kind.as_str());
        self.gaps.push(GapRecord {
            kind,
            t_start_host_ns,
            t_end_host_ns,
            detail,
        });
    }
}

/// A host stamp with the host clock steps `step_ns` taken out.
fn unstep(t_host_ns: u64, step_ns: i64) -> u64 {
    u64::try_from(i128::from(t_host_ns) - i128::from(step_ns)).unwrap_or(0)
}
