//! Writing a simulated run: the world, the cart's trajectory, the LIDAR and camera simulators
//! and the truth, into the run-directory layout the recorder writes on the cart
//! ([`hal::record::RunDir`]), so every tool reads a simulated run and a recorded one alike.
//! A simulated run adds `sim.toml` (the `[sim]` settings that reproduce it byte for byte) and
//! `truth/` (the ground truth, [`crate::truth`]).
//!
//! Host time: every timestamp in a simulated run (pcap records, `platform.tum`, camera frames)
//! is on one host timeline, nanoseconds since the Unix epoch ([`HostTimeline`]).

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::time::Instant;

use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::camera::{CameraSimConfig, CameraSimError, CameraSimulator};
use super::lidar::{LidarSimConfig, LidarSimulator};
use super::rng::mix64;
use super::trajectory::{Trajectory, TrajectoryConfig, TrajectoryError};
use super::truth::{self, PLATFORM_RATE_HZ, SURVEY_SIGMA_M};
use super::truth_offsets::TruthOffsets;
use super::world::{World, WorldError};
use super::world_file::WorldFileError;
use hal::ladybug::HeadModel;
use hal::pcap::{PcapWriteError, PcapWriter, PcapWriterOptions};
use hal::record::frame_store::{FrameStoreError, FrameStoreWriter, RecordMeta};
use hal::record::RunDir;
use hal::source::CameraSource;
use hal::velodyne::calibration::Calibration;
use hal::velodyne::packet::PAYLOAD_LEN;
use hal::velodyne::status::StatusError;

/// 2026-01-01T00:00:00Z, nanoseconds since the Unix epoch: where simulated runs start.
pub const DEFAULT_HOST_EPOCH_NS: u64 = 1_767_225_600_000_000_000;

/// The host clock of a simulated run: run time 0 is `epoch_ns`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct HostTimeline {
    /// Host time of run time 0, nanoseconds since the Unix epoch.
    pub epoch_ns: u64,
}

impl Default for HostTimeline {
    fn default() -> Self {
        HostTimeline {
            epoch_ns: DEFAULT_HOST_EPOCH_NS,
        }
    }
}

impl HostTimeline {
    /// Host time of run time `t_s` (not before the epoch), nanoseconds.
    pub fn host_ns(&self, t_s: f64) -> u64 {
        self.epoch_ns + (t_s.max(0.0) * 1e9).round() as u64
    }

    /// Host time of run time `t_s`, seconds since the Unix epoch.
    pub fn host_s(&self, t_s: f64) -> f64 {
        (self.epoch_ns / 1_000_000_000) as f64
            + ((self.epoch_ns % 1_000_000_000) as f64 * 1e-9 + t_s)
    }

    /// Run time of host time `t_ns`, seconds.
    pub fn run_time_s(&self, t_ns: u64) -> f64 {
        (t_ns as i128 - self.epoch_ns as i128) as f64 * 1e-9
    }
}

/// Everything that defines a simulated run besides the world, the calibration and the
/// cart config: written to `sim.toml` as `[sim]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimRunConfig {
    /// The run seed (the trajectory, LIDAR and survey seeds are derived from it).
    pub seed: u64,
    /// Simulate only the first this many seconds of the run (`None` = all of it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds: Option<f64>,
    /// How the cart drives.
    pub trajectory: TrajectoryConfig,
    /// How the LIDAR behaves.
    pub lidar: LidarSimConfig,
    /// How the camera behaves (used when the run has a camera).
    pub camera: CameraSimConfig,
    /// Tape error of the survey, metres per axis.
    pub survey_sigma_m: f64,
    /// Rate of `truth/platform.tum`, Hz.
    pub platform_rate_hz: f64,
    /// The host clock.
    pub host: HostTimeline,
    /// How the simulated cart differs from its configuration (`sim run --truth-offsets`).
    #[serde(skip_serializing_if = "TruthOffsets::is_zero")]
    pub truth_offsets: TruthOffsets,
}

impl Default for SimRunConfig {
    fn default() -> Self {
        SimRunConfig::with_seed(1)
    }
}

impl SimRunConfig {
    /// The default run with every seed derived from `seed` (derived seeds keep below 2^63:
    /// TOML integers are signed 64-bit).
    pub fn with_seed(seed: u64) -> SimRunConfig {
        SimRunConfig {
            seed,
            seconds: None,
            trajectory: TrajectoryConfig {
                seed: mix64(seed ^ 0x7EA7) >> 1,
                ..TrajectoryConfig::default()
            },
            lidar: LidarSimConfig {
                seed: mix64(seed ^ 0x11DA) >> 1,
                ..LidarSimConfig::default()
            },
            camera: CameraSimConfig {
                seed: mix64(seed ^ 0xCA3E) >> 1,
                ..CameraSimConfig::default()
            },
            survey_sigma_m: SURVEY_SIGMA_M,
            platform_rate_hz: PLATFORM_RATE_HZ,
            host: HostTimeline::default(),
            truth_offsets: TruthOffsets::default(),
        }
    }

    /// Seed of the survey's tape errors.
    pub fn survey_seed(&self) -> u64 {
        mix64(self.seed ^ 0x5A7E)
    }
}

/// What a simulated run produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RunSummary {
    /// LIDAR packets written.
    pub lidar_packets: u64,
    /// Run time simulated, seconds.
    pub simulated_s: f64,
    /// Wall-clock time the LIDAR simulation and pcap writing took, seconds.
    pub lidar_wall_s: f64,
    /// Camera frames written (0 for a LIDAR-only run).
    pub camera_frames: u64,
    /// Bytes of camera frames written.
    pub camera_bytes: u64,
    /// Wall-clock time the camera rendering, encoding and writing took, seconds (it runs
    /// alongside the LIDAR).
    pub camera_wall_s: f64,
    /// Wall-clock time of the whole run, seconds.
    pub wall_s: f64,
}

impl RunSummary {
    /// Simulated seconds per wall-clock second of the LIDAR simulation.
    pub fn real_time_factor(&self) -> f64 {
        if self.lidar_wall_s > 0.0 {
            self.simulated_s / self.lidar_wall_s
        } else {
            f64::INFINITY
        }
    }
}

/// Why a simulated run could not be written.
#[derive(Debug, Error)]
pub enum SimError {
    /// A file or directory of the run could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The path.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// The world is invalid.
    #[error("world \"{name}\": {source}")]
    World {
        /// The world's name.
        name: String,
        /// What is wrong.
        source: WorldError,
    },
    /// The world could not be written.
    #[error(transparent)]
    WorldFile(#[from] WorldFileError),
    /// The trajectory settings are invalid.
    #[error(transparent)]
    Trajectory(#[from] TrajectoryError),
    /// The calibration cannot be streamed (not a 64-laser calibration).
    #[error("calibration: {0}")]
    Calibration(#[from] StatusError),
    /// The pcap could not be written.
    #[error(transparent)]
    Pcap(#[from] PcapWriteError),
    /// The camera simulator failed.
    #[error("camera: {0}")]
    Camera(#[from] CameraSimError),
    /// The camera frame store could not be written.
    #[error(transparent)]
    FrameStore(#[from] FrameStoreError),
    /// A `sim.toml` that does not parse.
    #[error("{origin}: {message}")]
    Parse {
        /// The file as named by the user.
        origin: String,
        /// The parser's message (key and line).
        message: String,
    },
    /// The settings could not be serialised.
    #[error("cannot write sim.toml: {message}")]
    Serialize {
        /// The serialiser's message.
        message: String,
    },
}

fn write_file(
    path: &Path,
    f: impl FnOnce(&mut BufWriter<File>) -> std::io::Result<()>,
) -> Result<(), SimError> {
    let io = |source| SimError::Io {
        path: path.to_owned(),
        source,
    };
    let file = File::create(path).map_err(io)?;
    let mut out = BufWriter::new(file);
    f(&mut out).map_err(io)?;
    out.flush().map_err(io)
}

/// `sim.toml`'s shape.
#[derive(Serialize)]
struct SimToml<'a> {
    sim: &'a SimRunConfig,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SimTomlOwned {
    sim: SimRunConfig,
}

impl SimRunConfig {
    /// Parses a run's `sim.toml` (`origin` names it in errors), to reproduce the run.
    pub fn from_sim_toml(text: &str, origin: &str) -> Result<SimRunConfig, SimError> {
        toml::from_str::<SimTomlOwned>(text)
            .map(|t| t.sim)
            .map_err(|e| SimError::Parse {
                origin: origin.to_owned(),
                message: e.to_string().trim_end().to_owned(),
            })
    }
}

/// Simulates a run of `world` and writes it as a run directory at `dir` (created if needed):
/// `run.toml` (`config_snapshot_toml` as given), `sim.toml`, `lidar.pcap`, `truth/` and, when
/// `camera` is given (the head as `run.toml` describes it), the camera frame store and
/// `truth/camera_frames.csv`. The LIDAR and the camera are simulated at the same time on
/// their own threads; everything is streamed to disk, so memory stays flat however long the
/// run.
pub fn write_run(
    dir: &Path,
    world: &World,
    calibration: &Calibration,
    config: &SimRunConfig,
    config_snapshot_toml: &str,
    camera: Option<&HeadModel>,
) -> Result<RunSummary, SimError> {
    world.validate().map_err(|source| SimError::World {
        name: world.name.clone(),
        source,
    })?;
    let run = RunDir::new(dir);
    for d in [run.root().to_owned(), run.truth_dir()] {
        std::fs::create_dir_all(&d).map_err(|source| SimError::Io { path: d, source })?;
    }
    let trajectory = Trajectory::new(&world.path, &config.trajectory)?;
    let end_s = config.seconds.map_or(trajectory.duration_s(), |s| {
        s.clamp(0.0, trajectory.duration_s())
    });

    write_file(&run.run_toml(), |out| {
        out.write_all(config_snapshot_toml.as_bytes())
    })?;
    let sim_toml = toml::to_string(&SimToml { sim: config }).map_err(|e| SimError::Serialize {
        message: e.to_string(),
    })?;
    write_file(&run.sim_toml(), |out| {
        writeln!(
            out,
            "# truthcart simulator settings of this run (the sim crate, run.rs)"
        )?;
        out.write_all(sim_toml.as_bytes())
    })?;
    world.save(run.truth().world_toml())?;
    let z_m = world.floor_z_m + config.lidar.sensor_height_m;
    write_file(&run.truth().platform_tum(), |out| {
        truth::write_platform_tum(
            out,
            &trajectory,
            &config.host,
            z_m,
            (0.0, end_s),
            config.platform_rate_hz,
        )
    })?;
    write_file(&run.truth().landmarks_csv(), |out| {
        truth::write_landmarks_csv(out, world)
    })?;
    write_file(&run.truth().survey_csv(), |out| {
        truth::write_survey_csv(out, world, config.survey_sigma_m, config.survey_seed())
    })?;

    // The truth: what the cart believes (run.toml, `camera`) moved by the offsets.
    let offsets = &config.truth_offsets;
    if !offsets.is_zero() {
        write_file(&run.truth().offsets_toml(), |out| {
            writeln!(
                out,
                "# true minus configured, as `sim run --truth-offsets` applied it"
            )?;
            out.write_all(offsets.to_toml().as_bytes())
        })?;
    }
    let lidar_truth = LidarSimConfig {
        mount: offsets.lidar,
        ..config.lidar.clone()
    };
    let mut camera_truth = config.camera.clone();
    camera_truth.clock.readout_s += offsets.camera.delay_s;
    let head_truth = camera.map(|h| offsets.true_head(h));

    let started = Instant::now();
    let lidar = LidarSimulator::new(
        world,
        trajectory.clone(),
        calibration,
        lidar_truth,
        config.host,
        0.0,
        Some(end_s),
    )?;
    let camera = head_truth
        .map(|head| {
            CameraSimulator::new(
                world,
                trajectory,
                head,
                camera_truth,
                config.host,
                config.lidar.sensor_height_m,
                Some(end_s),
            )
        })
        .transpose()?;
    let (lidar_result, camera_result) = std::thread::scope(|scope| {
        let camera_thread = camera.map(|cam| {
            let run = &run;
            let store_id = config.camera.seed;
            scope.spawn(move || write_camera(run, cam, store_id))
        });
        let lidar = write_lidar(&run, lidar);
        let camera =
            camera_thread.map(|h| h.join().unwrap_or_else(|p| std::panic::resume_unwind(p)));
        (lidar, camera)
    });
    let (lidar_packets, lidar_wall_s) = lidar_result?;
    let (camera_frames, camera_bytes, camera_wall_s) =
        camera_result.transpose()?.unwrap_or_default();
    Ok(RunSummary {
        lidar_packets,
        simulated_s: end_s,
        lidar_wall_s,
        camera_frames,
        camera_bytes,
        camera_wall_s,
        wall_s: started.elapsed().as_secs_f64(),
    })
}

/// The LIDAR half of [`write_run`]: packets, wall seconds.
fn write_lidar(run: &RunDir, mut sim: LidarSimulator) -> Result<(u64, f64), SimError> {
    let started = Instant::now();
    let mut pcap = PcapWriter::create(run.lidar_pcap(), PcapWriterOptions::default())?;
    let mut buf = [0u8; PAYLOAD_LEN];
    let mut packets = 0;
    while let Some(t_host_ns) = sim.next_packet_bytes(&mut buf) {
        pcap.write_payload(t_host_ns, &buf)?;
        packets += 1;
    }
    pcap.sync()?;
    Ok((packets, started.elapsed().as_secs_f64()))
}

/// The camera half of [`write_run`]: every frame through the [`CameraSource`] interface into
/// the frame store (as the recorder would store them), and each frame's truth. Frames, bytes,
/// wall seconds.
fn write_camera(
    run: &RunDir,
    mut sim: CameraSimulator,
    store_id: u64,
) -> Result<(u64, u64, f64), SimError> {
    let started = Instant::now();
    // A fixed store id: the same seed writes the same bytes.
    let mut store = FrameStoreWriter::create_with_store_id(&run.camera_dir(), store_id)?;
    let truth_path = run.truth().camera_frames_csv();
    let io = |source| SimError::Io {
        path: truth_path.clone(),
        source,
    };
    let mut truth_csv = BufWriter::new(File::create(&truth_path).map_err(io)?);
    writeln!(truth_csv, "{}", truth::CAMERA_FRAMES_HEADER).map_err(io)?;
    let mut buf = vec![0u8; sim.max_frame_len()];
    let timeline = *sim.timeline();
    let mut poses = Vec::with_capacity(hal::ladybug::SENSORS);
    while let Some(meta) = sim.next_frame(&mut buf)? {
        let frame = &buf[..meta.len.min(buf.len())];
        store.append(&RecordMeta::from_camera(&meta), frame)?;
        let Some(t) = sim.last_truth() else { continue };
        poses.clear();
        poses.extend((0..hal::ladybug::SENSORS).filter_map(|s| sim.sensor_pose(&t, s)));
        truth::write_camera_frame_rows(
            &mut truth_csv,
            t.index,
            t.sequence,
            timeline.host_s(t.exposure_s),
            t.arrival_host_ns as f64 * 1e-9,
            &poses,
        )
        .map_err(io)?;
    }
    store.sync()?;
    truth_csv.flush().map_err(io)?;
    Ok((
        store.frames(),
        store.bytes_written(),
        started.elapsed().as_secs_f64(),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::pcap::PcapFile;

    #[test]
    fn a_short_run_writes_the_layout_and_is_reproducible() {
        let tmp = tempfile::tempdir().expect("tempdir");
        let world = World::thesis_hallway();
        let cal = Calibration::builtin_hdl64e_s2();
        let config = SimRunConfig {
            seconds: Some(0.3),
            ..SimRunConfig::with_seed(9)
        };
        let a = tmp.path().join("a");
        let summary = write_run(&a, &world, &cal, &config, "[lidar]\n", None).expect("run a");
        assert_eq!(summary.lidar_packets, 1041);
        let run = RunDir::new(&a);
        for p in [
            run.run_toml(),
            run.sim_toml(),
            run.lidar_pcap(),
            run.truth().world_toml(),
            run.truth().platform_tum(),
            run.truth().landmarks_csv(),
            run.truth().survey_csv(),
        ] {
            assert!(p.is_file(), "{} missing", p.display());
        }
        World::load(run.truth().world_toml()).expect("world.toml loads back");
        let sim_toml = std::fs::read_to_string(run.sim_toml()).expect("sim.toml");
        assert!(
            sim_toml.contains("[sim]") && sim_toml.contains("seed = 9"),
            "{sim_toml}"
        );

        let b = tmp.path().join("b");
        write_run(&b, &world, &cal, &config, "[lidar]\n", None).expect("run b");
        for (x, y) in [
            (run.lidar_pcap(), RunDir::new(&b).lidar_pcap()),
            (
                run.truth().platform_tum(),
                RunDir::new(&b).truth().platform_tum(),
            ),
            (
                run.truth().survey_csv(),
                RunDir::new(&b).truth().survey_csv(),
            ),
        ] {
            assert_eq!(std::fs::read(&x).expect("a"), std::fs::read(&y).expect("b"));
        }
        let pcap = PcapFile::open(run.lidar_pcap()).expect("pcap opens");
        let _ = pcap;
    }
}
