//! The simulated Ladybug3: renders all six sensors at each frame time of the camera clock,
//! JPEG-encodes the 24 Bayer planes and lays them out in the real FORMAT7_7 frame through the
//! HAL's emitter ([`hal::ladybug::frame::emit_frame`]), so the camera path parses simulated
//! frames exactly like real ones. A [`CameraSource`], like the libdc1394 driver and the
//! replays.
//!
//! The sensors of a frame render in parallel (scoped threads taking the sensors one at a
//! time): rendering and encoding are independent per sensor, and the frame is assembled
//! after.

use std::time::Instant;

use serde::{Deserialize, Serialize};

use super::super::raycast::RayCaster;
use super::super::rng::mix64;
use super::super::run::HostTimeline;
use super::super::trajectory::Trajectory;
use super::super::world::World;
use super::appearance::Appearance;
use super::clock::{CameraClock, CameraClockConfig};
use super::jpeg::{GrayJpegEncoder, JpegError};
use super::render::{Exposure, Scene, SensorView, ViewScratch};
use hal::frames::PlanarPose;
#[cfg(test)]
use hal::intrinsics::Intrinsics;
use hal::ladybug::frame::{emit_frame, planes_in_storage_order, ImageInfo, STAMP_MASK};
use hal::ladybug::HeadModel;
use hal::ladybug::{CycleTime, FrameError, Mode, PLANES, SENSORS};
use hal::source::camera::copy_frame;
use hal::source::{CameraFrameMeta, CameraSource};

/// How the simulated camera behaves (besides the sensors' intrinsics and extrinsics, which
/// are the cart configuration's).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CameraSimConfig {
    /// Frame timing.
    pub clock: CameraClockConfig,
    /// JPEG quality 1..100 (the camera's JPEG_CTRL register).
    pub jpeg_quality: u8,
    /// Digital numbers per unit albedo under full light.
    pub gain_dn: f32,
    /// Peak-to-peak per-pixel noise, digital numbers.
    pub noise_dn: f32,
    /// Serial number written into the image-info block.
    pub serial: u32,
    /// Worker threads rendering the sensors of a frame (0 = one per available core).
    pub threads: usize,
    /// Seed of the sensor noise.
    pub seed: u64,
}

impl Default for CameraSimConfig {
    fn default() -> Self {
        CameraSimConfig {
            clock: CameraClockConfig::default(),
            jpeg_quality: 85,
            gain_dn: Exposure::default().gain_dn,
            noise_dn: Exposure::default().noise_dn,
            serial: 7_110_042,
            threads: 0,
            seed: 1,
        }
    }
}

/// The true state of one rendered frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FrameTruth {
    /// Frame number in the run (0 = first).
    pub index: u64,
    /// The image-info sequence id.
    pub sequence: u32,
    /// Exposure, run time, seconds.
    pub exposure_s: f64,
    /// Host receive time, ns on the run's host timeline.
    pub arrival_host_ns: u64,
    /// Platform pose at exposure.
    pub pose: PlanarPose,
    /// The embedded cycle-time stamp.
    pub cycle_time: CycleTime,
    /// Frame length, bytes.
    pub len: usize,
}

/// Per-sensor working buffers, reused frame after frame, and the sensor's JPEG compressor
/// (each worker thread encodes with the compressors of its own sensors).
struct SensorWork {
    scratch: ViewScratch,
    planes: [Vec<u8>; PLANES],
    jpegs: [Vec<u8>; PLANES],
    encoder: GrayJpegEncoder,
}

/// Why a frame could not be made.
#[derive(Debug, thiserror::Error)]
pub enum CameraSimError {
    /// The JPEG encoder refused a plane.
    #[error("JPEG encoding of sensor s{sensor} plane {plane}: {source}")]
    Jpeg {
        /// Sensor.
        sensor: usize,
        /// Plane.
        plane: usize,
        /// The encoder's error.
        source: JpegError,
    },
    /// The frame layout could not be emitted.
    #[error("emitting the frame: {0}")]
    Frame(#[from] FrameError),
    /// A sensor's image size is not even, or too large for a JPEG.
    #[error("sensor s{sensor}: {width}x{height} is not an even size of at most 131070x131070")]
    ImageSize {
        /// Sensor.
        sensor: usize,
        /// Width.
        width: u32,
        /// Height.
        height: u32,
    },
}

/// The simulated Ladybug3 over a world and a trajectory.
pub struct CameraSimulator {
    scene: Scene,
    views: Vec<SensorView>,
    head: HeadModel,
    work: Vec<SensorWork>,
    trajectory: Trajectory,
    clock: CameraClock,
    config: CameraSimConfig,
    timeline: HostTimeline,
    platform_z_m: f64,
    next_frame: u64,
    end_frame: u64,
    frame: Vec<u8>,
    render_s: f64,
    last_truth: Option<FrameTruth>,
    /// Worker threads per frame, settled once (`available_parallelism` reads cgroup files).
    threads: usize,
}

impl CameraSimulator {
    /// A simulator of the frames exposed in `[0, end_s)` of `trajectory` (the whole of it
    /// when `None`), with the platform origin `platform_height_m` above the floor.
    pub fn new(
        world: &World,
        trajectory: Trajectory,
        head: HeadModel,
        config: CameraSimConfig,
        timeline: HostTimeline,
        platform_height_m: f64,
        end_s: Option<f64>,
    ) -> Result<CameraSimulator, CameraSimError> {
        for (sensor, s) in head.sensors.iter().enumerate() {
            let (w, h) = (s.lens.width, s.lens.height);
            if w == 0 || h == 0 || w % 2 != 0 || h % 2 != 0 || w > 131_070 || h > 131_070 {
                return Err(CameraSimError::ImageSize {
                    sensor,
                    width: w,
                    height: h,
                });
            }
        }
        let caster = RayCaster::new(world);
        let appearance = Appearance::new(world, &caster);
        let scene = Scene {
            caster,
            appearance,
            floor_z_m: world.floor_z_m,
            ceiling_z_m: world.ceiling_z_m,
        };
        let views = head.sensors.iter().map(|s| SensorView::new(*s)).collect();
        let clock = CameraClock::new(config.clock);
        let threads = match config.threads {
            0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
            n => n,
        }
        .clamp(1, SENSORS);
        let end = end_s.map_or(trajectory.duration_s(), |e| e.min(trajectory.duration_s()));
        Ok(CameraSimulator {
            scene,
            views,
            work: (0..SENSORS)
                .map(|sensor| {
                    Ok(SensorWork {
                        scratch: ViewScratch::default(),
                        planes: Default::default(),
                        jpegs: Default::default(),
                        encoder: GrayJpegEncoder::new().map_err(|source| CameraSimError::Jpeg {
                            sensor,
                            plane: 0,
                            source,
                        })?,
                    })
                })
                .collect::<Result<_, CameraSimError>>()?,
            head,
            end_frame: clock.frames_before(end),
            trajectory,
            clock,
            config,
            timeline,
            platform_z_m: world.floor_z_m + platform_height_m,
            next_frame: 0,
            frame: Vec::new(),
            render_s: 0.0,
            last_truth: None,
            threads,
        })
    }

    /// The frame schedule.
    pub fn clock(&self) -> &CameraClock {
        &self.clock
    }

    /// Frames this simulator will produce in all.
    pub fn frame_count(&self) -> u64 {
        self.end_frame
    }

    /// The head being simulated.
    pub fn head(&self) -> &HeadModel {
        &self.head
    }

    /// Height of the platform origin in E, metres.
    pub fn platform_z_m(&self) -> f64 {
        self.platform_z_m
    }

    /// The truth of the frame [`CameraSource::next_frame`] delivered last.
    pub fn last_truth(&self) -> Option<FrameTruth> {
        self.last_truth
    }

    /// The host timeline the frames are stamped on.
    pub fn timeline(&self) -> &HostTimeline {
        &self.timeline
    }

    /// Wall-clock seconds spent rendering and encoding so far.
    pub fn render_seconds(&self) -> f64 {
        self.render_s
    }

    /// Renders the next frame into the simulator's own buffer and returns it with its truth,
    /// or `None` after the last frame.
    pub fn next_frame_bytes(&mut self) -> Result<Option<(&[u8], FrameTruth)>, CameraSimError> {
        if self.next_frame >= self.end_frame {
            return Ok(None);
        }
        let k = self.next_frame;
        self.next_frame += 1;
        let truth = self.render(k)?;
        self.last_truth = Some(truth);
        Ok(Some((&self.frame, truth)))
    }

    /// Renders frame `k` of the schedule (any order; it does not move the stream on) and
    /// returns it with its truth: what tests use to look at chosen moments of a run.
    pub fn render_frame(&mut self, k: u64) -> Result<(&[u8], FrameTruth), CameraSimError> {
        let truth = self.render(k)?;
        Ok((&self.frame, truth))
    }

    /// The first frame exposed at or after run time `t_s`.
    pub fn frame_at_or_after(&self, t_s: f64) -> u64 {
        self.clock.frames_before(t_s)
    }

    /// Pose of sensor `sensor` (s0..s5) in E at a frame: rotation E-from-sensor (row-major,
    /// sensor x right, y down, z forward) and optical centre, metres.
    pub fn sensor_pose(
        &self,
        truth: &FrameTruth,
        sensor: usize,
    ) -> Option<([[f64; 3]; 3], [f64; 3])> {
        let s = self.head.sensors.get(sensor)?;
        Some(s.pose_in_e(truth.pose, self.platform_z_m))
    }

    /// Renders frame `k` into `self.frame`.
    fn render(&mut self, k: u64) -> Result<FrameTruth, CameraSimError> {
        let started = Instant::now();
        let exposure_s = self.clock.exposure_s(k);
        let pose = self.trajectory.pose_at(exposure_s);
        let exposure = Exposure {
            gain_dn: self.config.gain_dn,
            noise_dn: self.config.noise_dn,
            ..Exposure::default()
        };
        let threads = self.threads;
        let (scene, views, head, z) = (&self.scene, &self.views, &self.head, self.platform_z_m);
        let quality = self.config.jpeg_quality.clamp(1, 100);
        let seed = mix64(self.config.seed ^ mix64(k));
        // Sensors are handed out one at a time (the sensors' costs differ with what they see,
        // so a fixed split leaves one worker idle at the end of every frame).
        let queue = std::sync::Mutex::new(self.work.iter_mut().enumerate().collect::<Vec<_>>());
        let results: Vec<Result<(), CameraSimError>> = std::thread::scope(|scope| {
            let handles: Vec<_> = (0..threads)
                .map(|_| {
                    let queue = &queue;
                    scope.spawn(move || {
                        loop {
                            let next = queue.lock().unwrap_or_else(|p| p.into_inner()).pop();
                            let Some((sensor, work)) = next else { break };
                            let view = &views[sensor];
                            view.render(
                                scene,
                                pose,
                                z,
                                head.bayer.cells(),
                                &exposure,
                                mix64(seed ^ sensor as u64),
                                &mut work.scratch,
                                &mut work.planes,
                            );
                            let (pw, ph) = view.plane_size();
                            let encoder = &mut work.encoder;
                            for (plane, (raw, jpeg)) in
                                work.planes.iter().zip(work.jpegs.iter_mut()).enumerate()
                            {
                                encoder
                                    .encode(raw, pw, ph, quality, jpeg)
                                    .map_err(|source| CameraSimError::Jpeg {
                                        sensor,
                                        plane,
                                        source,
                                    })?;
                            }
                        }
                        Ok(())
                    })
                })
                .collect();
            handles
                .into_iter()
                .map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)))
                .collect()
        });
        for r in results {
            r?;
        }
        let mut by_cam: [[&[u8]; PLANES]; SENSORS] = [[&[]; PLANES]; SENSORS];
        for (sensor, work) in self.work.iter().enumerate() {
            let cam = usize::from(self.head.buffer_index[sensor]) % SENSORS;
            for (k, j) in work.jpegs.iter().enumerate() {
                by_cam[cam][k] = j;
            }
        }
        let camera_ns =
            (self.clock.frame_camera_time_s(k) * 1e9).round() as u64 + self.timeline.epoch_ns;
        let info = ImageInfo {
            version: 2,
            time_seconds: (camera_ns / 1_000_000_000) as u32,
            time_microseconds: ((camera_ns % 1_000_000_000) / 1_000) as u32,
            sequence_id: self.clock.sequence(k),
            serial: self.config.serial,
            ..ImageInfo::default()
        };
        // Quadlet 0: the stamp, its low four bits a frame counter as the camera fills them
        // (readers mask them off, and so does the truth).
        let stamp_raw = (self.clock.cycle_time(exposure_s).raw() & STAMP_MASK) | (k as u32 & 0xF);
        let cycle_time = CycleTime::from_raw(stamp_raw & STAMP_MASK);
        emit_frame(
            stamp_raw,
            &info,
            &planes_in_storage_order(&by_cam),
            &mut self.frame,
        )?;
        self.render_s += started.elapsed().as_secs_f64();
        let len = self.frame.len();
        Ok(FrameTruth {
            index: k,
            sequence: info.sequence_id,
            exposure_s,
            arrival_host_ns: self.timeline.host_ns(self.clock.arrival_s(k, len)),
            pose,
            cycle_time,
            len,
        })
    }
}

impl CameraSource for CameraSimulator {
    type Error = CameraSimError;

    fn max_frame_len(&self) -> usize {
        // Header plus 24 planes; a JPEG of noise can exceed its raw size a little.
        let raw: usize = self
            .views
            .iter()
            .map(|v| {
                let (w, h) = v.plane_size();
                PLANES * (w * h + w * h / 4 + 4096)
            })
            .sum();
        hal::ladybug::frame::HEADER_LEN + raw
    }

    fn next_frame(&mut self, buf: &mut [u8]) -> Result<Option<CameraFrameMeta>, Self::Error> {
        let Some((bytes, truth)) = self.next_frame_bytes()? else {
            return Ok(None);
        };
        copy_frame(bytes, buf);
        Ok(Some(CameraFrameMeta {
            len: truth.len,
            t_host_ns: truth.arrival_host_ns,
            cycle_time: Some(truth.cycle_time),
            sequence: Some(truth.sequence),
            mode: Mode::Jpeg,
            dropped: 0,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::TrajectoryConfig;
    use hal::ladybug::frame::{Frame, Repr};
    use hal::ladybug::SensorModel;

    /// Six sensors yawed 72 degrees apart around the horizon (the sixth looking up), at a
    /// test resolution.
    pub(crate) fn small_head(width: u32, height: u32) -> HeadModel {
        let lens = Intrinsics {
            width,
            height,
            fx: width as f64 / 2.0,
            fy: width as f64 / 2.0,
            cx: (width as f64 - 1.0) / 2.0,
            cy: (height as f64 - 1.0) / 2.0,
            distortion: [-0.2, 0.05, 0.0, 0.0, 0.0],
        };
        // R_P_N: optical x right = -y_P, y down = -z_P, z forward = +x_P.
        let r_p_n = [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]];
        let sensor = |yaw_deg: f64, up: bool| {
            let (s, c) = yaw_deg.to_radians().sin_cos();
            let rz = [[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]];
            // Pitch -90 (looking up): R_y(-90).
            let ry = if up {
                [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
            } else {
                [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]
            };
            let mul = |a: [[f64; 3]; 3], b: [[f64; 3]; 3]| {
                let mut m = [[0.0; 3]; 3];
                for i in 0..3 {
                    for j in 0..3 {
                        m[i][j] = (0..3).map(|k| a[i][k] * b[k][j]).sum();
                    }
                }
                m
            };
            SensorModel {
                lens,
                r_p_s: mul(mul(rz, ry), r_p_n),
                t_p_s: [0.04 * c, 0.04 * s, if up { 0.05 } else { 0.0 }],
            }
        };
        HeadModel::new([
            sensor(-17.0, false),
            sensor(-86.0, false),
            sensor(-163.0, false),
            sensor(122.0, false),
            sensor(56.0, false),
            sensor(0.0, true),
        ])
    }

    fn simulator(seconds: f64, seed: u64) -> CameraSimulator {
        let world = World::thesis_hallway();
        let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("path");
        CameraSimulator::new(
            &world,
            trajectory,
            small_head(160, 120),
            CameraSimConfig {
                seed,
                ..CameraSimConfig::default()
            },
            HostTimeline::default(),
            0.934,
            Some(seconds),
        )
        .expect("simulator")
    }

    #[test]
    fn frames_parse_as_real_ladybug3_jpeg_frames() {
        let mut sim = simulator(0.35, 1);
        assert_eq!(sim.frame_count(), 3);
        let mut buf = vec![0u8; sim.max_frame_len()];
        let mut last_seq = None;
        while let Some(meta) = sim.next_frame(&mut buf).expect("frame") {
            assert!(!meta.is_truncated(buf.len()));
            let frame = Frame::new_checked(&buf[..meta.len]).expect("layout");
            frame.validate().expect("valid");
            frame
                .probe_planes(Some((80, 60)))
                .expect("24 JPEG planes of 80x60");
            let repr = Repr::parse(&frame).expect("parse");
            assert_eq!(repr.cycle_time(), meta.cycle_time);
            assert_eq!(Some(repr.info.sequence_id), meta.sequence);
            if let Some(prev) = last_seq {
                assert_eq!(repr.info.sequence_id, prev + 1);
            }
            last_seq = Some(repr.info.sequence_id);
            // The image-info time is the camera's clock: a real date, microseconds valid.
            assert!(
                repr.info.time_seconds > 1_700_000_000 && repr.info.time_microseconds < 1_000_000
            );
        }
    }

    #[test]
    fn same_seed_same_bytes() {
        let (mut a, mut b, mut c) = (simulator(0.2, 5), simulator(0.2, 5), simulator(0.2, 6));
        let fa = a.render_frame(1).expect("a").0.to_vec();
        let fb = b.render_frame(1).expect("b").0.to_vec();
        let fc = c.render_frame(1).expect("c").0.to_vec();
        assert_eq!(fa, fb);
        assert_ne!(fa, fc, "the sensor noise follows the seed");
    }

    #[test]
    fn an_odd_image_size_is_refused() {
        let world = World::thesis_hallway();
        let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("path");
        let mut head = small_head(160, 120);
        head.sensors[2].lens.width = 161;
        let e = CameraSimulator::new(
            &world,
            trajectory,
            head,
            CameraSimConfig::default(),
            HostTimeline::default(),
            0.934,
            Some(1.0),
        )
        .err()
        .expect("refused");
        assert!(
            e.to_string().contains("s2") && e.to_string().contains("161x120"),
            "{e}"
        );
    }
}
