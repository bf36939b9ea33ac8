//! `truthcart sim`: the simulated building, cart run and sensors (the sim crate).

use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use ::sim::photos;
use ::sim::{write_run, SimRunConfig, World};
use anyhow::{bail, Context};
use clap::Subcommand;
use config::CameraDescription;
use hal::pcap::PcapLidarSource;
use hal::record::{RunDir, TruthDir};
use hal::source::{stream_lidar, StreamConfig};
use hal::velodyne::{Model, DATA_PORT};
use indicatif::{ProgressBar, ProgressStyle};

/// `truthcart sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Write the default world (the thesis hallway loop) as a world file to edit.
    World {
        /// The world file (TOML) to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Simulate a run and write it as a run directory: lidar.pcap, camera/ (the frame
    /// store), run.toml, sim.toml and truth/ (platform.tum, landmarks.csv, survey.csv,
    /// world.toml, camera_frames.csv).
    Run {
        /// The run directory to write (created if needed).
        #[arg(long)]
        out: PathBuf,
        /// Counter-clockwise loops of the path.
        #[arg(long, default_value_t = 3)]
        loops: u32,
        /// Simulate only the first this many seconds of the run.
        #[arg(long)]
        seconds: Option<f64>,
        /// Run seed: the same seed writes the same bytes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// World file (default: the thesis hallway loop).
        #[arg(long)]
        world: Option<PathBuf>,
        /// The HDL-64E S2 calibration to simulate (vendor db.xml or ROS YAML), not one to
        /// decode with.
        ///
        /// The LIDAR returns are made with its angles and offsets and lidar.pcap streams it
        /// in its status bytes, as a real unit streams its own. Default: the bundled S2.1
        /// unit (64e_s2.1-sztaki.yaml).
        #[arg(long, value_name = "FILE")]
        calibration: Option<PathBuf>,
        /// Camera image size WIDTHxHEIGHT per sensor (the intrinsics are scaled to it, and
        /// run.toml records the scaled ones).
        #[arg(long, default_value = "1616x1232", value_parser = parse_resolution)]
        resolution: (u32, u32),
        /// Simulate the LIDAR only (no camera frames).
        #[arg(long)]
        lidar_only: bool,
        /// Cart configuration to simulate (sensor intrinsics and extrinsics; default: the
        /// built-in one).
        #[arg(long)]
        config: Option<PathBuf>,
        /// How the true cart differs from its configuration (TOML: `[camera] delay_s`,
        /// `[head]`, `[sensors.sN]`, `[lidar]`; see `sim::truth_offsets`). run.toml keeps
        /// the configured values; the sensors see the truth; truth/offsets.toml records it.
        #[arg(long, value_name = "FILE")]
        truth_offsets: Option<PathBuf>,
    },
    /// Thesis experiment 1: render one centred marker head-on at known distances and write
    /// the images and, per marker size, `range.csv` (`distance_m,area_px`, the detected
    /// marker's area) and `images.csv` (`image,distance_m`), for range-model calibration.
    MarkerRange {
        /// Output directory (one subdirectory per marker size).
        #[arg(long)]
        out: PathBuf,
        /// Marker sizes (side of the black square), metres.
        #[arg(long, value_delimiter = ',', default_value = "0.082,0.055")]
        sizes: Vec<f64>,
        /// Distances from the sensor's optical centre to the marker, metres.
        #[arg(
            long,
            value_delimiter = ',',
            default_value = "0.5,0.75,1.0,1.25,1.5,1.75,2.0,2.5,3.0,3.5,4.0"
        )]
        distances: Vec<f64>,
        /// Image size WIDTHxHEIGHT (the sensor's intrinsics are scaled to it).
        #[arg(long, default_value = "1616x1232", value_parser = parse_resolution)]
        resolution: (u32, u32),
        /// The sensor imaging the marker.
        #[arg(long, default_value = "s1", value_parser = parse_sensor)]
        sensor: config::camera::SensorId,
        /// Marker id (6x6_250).
        #[arg(long, default_value_t = 1)]
        id: u32,
        /// Cart configuration whose camera intrinsics to use (default: the built-in one).
        #[arg(long)]
        config: Option<PathBuf>,
    },
    /// Render query photos of a simulated run's building from given camera poses: what a phone
    /// (or any described camera) sees, with its lens distortion, sensor noise and its own
    /// exposure and white balance; writes DIR/NNNN.png (pose order, from 0000), DIR/truth.tum
    /// (the poses as rendered) and DIR/camera.toml (the camera description).
    Photos {
        /// The simulated run (its truth/world.toml is the building).
        #[arg(long)]
        run: PathBuf,
        /// Camera poses, TUM lines `t x y z qx qy qz qw`: the optical centre and orientation in
        /// E, camera frame x right, y down, z forward (`truthcart sim query-poses` draws them).
        #[arg(long)]
        poses: PathBuf,
        /// The camera: a camera description file (TOML, or OpenCV FileStorage YAML / JSON), or
        /// `phone` for the built-in phone (1920x1080, 65 deg horizontal field of view, mild
        /// distortion).
        #[arg(long)]
        camera: String,
        /// Output directory (created if needed).
        #[arg(long)]
        out: PathBuf,
        /// Seed of each photo's exposure, white balance and noise: the same seed writes the
        /// same bytes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Rendering threads (0 = one per available core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Render calibration board images for a camera: the board at seeded placements that
    /// cover the field of view (its centre aimed at each cell of a 3 x 3 grid over the image in
    /// turn) at three distances and tilted 15 to 45 degrees, every pixel's ray cast through
    /// the lens onto the board, with a camera's exposure, white balance and sensor noise.
    /// Writes DIR/NNNN.png, DIR/boards.csv (each board's true pose in the camera frame) and
    /// DIR/camera.toml (the true lens), for `truthcart calibrate intrinsics --images DIR`.
    #[command(group(clap::ArgGroup::new("lens").required(true).args(["camera", "sensor"])))]
    CalibrationImages {
        /// The camera: a camera description file (TOML, or OpenCV FileStorage YAML / JSON), or
        /// `phone` for the built-in phone.
        #[arg(long)]
        camera: Option<String>,
        /// A Ladybug3 sensor of the cart configuration (s0..s5) at its calibrated size.
        #[arg(long, value_parser = parse_sensor)]
        sensor: Option<config::camera::SensorId>,
        /// Cart configuration whose sensor intrinsics `--sensor` takes (default: the built-in
        /// one).
        #[arg(long, requires = "sensor")]
        config: Option<PathBuf>,
        /// The board, as `truthcart calibrate intrinsics --board` takes it:
        /// `chessboard:COLSxROWS:SQUARE_M` (INNER corners) or
        /// `charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT` (squares; the simulator prints 6x6_250
        /// markers only).
        #[arg(long)]
        board: fusion::calibrate::intrinsics::BoardSpec,
        /// Output directory (created if needed).
        #[arg(long)]
        out: PathBuf,
        /// How many images.
        #[arg(long, default_value_t = 20)]
        count: usize,
        /// Seed of the placements, looks and noise: the same seed writes the same bytes.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// Rendering threads (0 = one per available core).
        #[arg(long, default_value_t = 0)]
        threads: usize,
    },
    /// Draw seeded query poses along a simulated run's path, the localization benchmark's
    /// distribution (within 0.6 m of the cart's path, 1.0-1.9 m above the floor, heading within
    /// 60 deg of the path either way, pitch within 15 deg, roll within 5 deg, clear of walls),
    /// as TUM lines for `truthcart sim photos --poses`.
    QueryPoses {
        /// The simulated run (truth/world.toml and truth/platform.tum).
        #[arg(long)]
        run: PathBuf,
        /// How many poses.
        #[arg(long)]
        count: usize,
        /// Seed: the same seed draws the same poses.
        #[arg(long, default_value_t = 1)]
        seed: u64,
        /// The pose file (TUM) to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Send a run's LIDAR packets as real UDP datagrams, at the pace they were recorded (or
    /// N times it), to a live `truthcart acquire` or any receiver.
    Stream {
        /// A run directory (its lidar.pcap) or a pcap file.
        input: PathBuf,
        /// Destination address.
        #[arg(long, default_value = "127.0.0.1:2368")]
        to: SocketAddr,
        /// Playback speed factor (1 = real time).
        #[arg(long, default_value_t = 1.0, conflicts_with = "flood")]
        speed: f64,
        /// Send as fast as the socket takes the packets, without pacing.
        #[arg(long)]
        flood: bool,
        /// Stop after this many packets.
        #[arg(long)]
        max_packets: Option<u64>,
    },
}

/// Parses a sensor name, `s0`..`s5`.
pub fn parse_sensor(s: &str) -> Result<config::camera::SensorId, String> {
    config::camera::SensorId::ALL
        .into_iter()
        .find(|id| id.as_str() == s.trim())
        .ok_or_else(|| format!("`{s}` is not a sensor (s0..s5)"))
}

/// Parses `WIDTHxHEIGHT` (both even, the Bayer mosaic's 2x2 cells).
pub fn parse_resolution(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("`{s}` is not WIDTHxHEIGHT (e.g. 808x616)"))?;
    let parse = |v: &str| {
        v.trim()
            .parse::<u32>()
            .map_err(|e| format!("`{s}`: `{v}` is not a size in pixels: {e}"))
    };
    let (w, h) = (parse(w)?, parse(h)?);
    if w < 2 || h < 2 || w % 2 != 0 || h % 2 != 0 || w > 8192 || h > 8192 {
        return Err(format!(
            "`{s}`: width and height must be even numbers of pixels, 2 to 8192"
        ));
    }
    Ok((w, h))
}

fn marker_range(
    out: &std::path::Path,
    sizes: &[f64],
    distances: &[f64],
    resolution: (u32, u32),
    sensor: config::camera::SensorId,
    id: u32,
    config_path: Option<&std::path::Path>,
) -> anyhow::Result<ExitCode> {
    use crate::marker_range;
    use fusion::markers::MarkerDetector;
    use std::io::Write;

    for &s in sizes {
        if !(s.is_finite() && s > 0.0 && s < 2.0) {
            bail!("--sizes: {s} is not a marker side in metres (0 to 2)");
        }
    }
    for &d in distances {
        if !(d.is_finite() && d > 0.05 && d < 100.0) {
            bail!("--distances: {d} is not a distance in metres (0.05 to 100)");
        }
    }
    if id >= ::sim::aruco::dictionary_size() as u32 {
        bail!("--id {id}: the 6x6_250 dictionary has ids 0..249");
    }
    let cart = match config_path {
        Some(p) => super::load_config(p)?,
        None => config::Config::default(),
    };
    // The simulator prints 6x6_250 markers (sim::aruco), the default dictionary.
    let mut detector = MarkerDetector::new(config::ArucoDictionary::D6x6_250)?;
    let range_camera =
        marker_range::RangeCamera::new(&cart.camera, sensor, resolution.0, resolution.1);
    for &side in sizes {
        let dir = out.join(format!("{:.0}mm", side * 1000.0));
        std::fs::create_dir_all(&dir).with_context(|| format!("creating {}", dir.display()))?;
        let mut range = std::io::BufWriter::new(
            std::fs::File::create(dir.join("range.csv")).context("range.csv")?,
        );
        let mut images = std::io::BufWriter::new(
            std::fs::File::create(dir.join("images.csv")).context("images.csv")?,
        );
        writeln!(range, "distance_m,area_px")?;
        writeln!(images, "image,distance_m")?;
        let mut missed = Vec::new();
        for (i, &d) in distances.iter().enumerate() {
            let bgr = range_camera.render(id, side, d, i as u64)?;
            let name = format!("d{d:.3}m.png");
            let path = dir.join(&name);
            opencv::imgcodecs::imwrite(
                path.to_string_lossy().as_ref(),
                &bgr,
                &opencv::core::Vector::new(),
            )
            .with_context(|| format!("writing {}", path.display()))?;
            writeln!(images, "{name},{d}")?;
            match detector.detect(&bgr)?.into_iter().find(|m| m.id == id) {
                Some(m) => writeln!(range, "{d},{:.3}", m.area_px())?,
                None => missed.push(d),
            }
        }
        range.flush()?;
        images.flush()?;
        println!(
            "{}: {} distances, marker detected at {}{}",
            dir.display(),
            distances.len(),
            distances.len() - missed.len(),
            if missed.is_empty() {
                String::new()
            } else {
                format!(" (not at {missed:?} m: too small or outside the image)")
            }
        );
    }
    Ok(ExitCode::SUCCESS)
}

/// The truth of a simulated run, or why `run` is not one.
fn simulated_truth(run: &Path) -> anyhow::Result<TruthDir> {
    let truth = RunDir::new(run).truth();
    if !truth.world_toml().is_file() {
        bail!(
            "{}: not a simulated run (no {})",
            run.display(),
            truth.world_toml().display()
        );
    }
    Ok(truth)
}

/// The camera of `sim photos --camera`: the phone preset or a camera description file.
fn photo_camera(camera: &str) -> anyhow::Result<CameraDescription> {
    if camera == "phone" {
        return Ok(rig::intrinsics_description(&photos::phone_lens()));
    }
    CameraDescription::load(camera).map_err(|e| anyhow::anyhow!("{e}"))
}

fn sim_photos(
    run: &Path,
    poses: &Path,
    camera: &str,
    out: &Path,
    seed: u64,
    threads: usize,
) -> anyhow::Result<ExitCode> {
    let camera = photo_camera(camera)?;
    let truth = simulated_truth(run)?;
    let world = World::load(truth.world_toml())?;
    let poses = ::sim::truth::read_camera_poses_tum(poses)?;
    let lens = rig::description_intrinsics(&camera);
    let threads = worker_threads(threads);
    let bar = rendering_bar(poses.len(), "photos");
    let summary = photos::render_photos(&world, &lens, &poses, out, seed, threads, |n| {
        bar.set_position(n as u64)
    })?;
    bar.finish_and_clear();
    let camera_toml = out.join(photos::CAMERA_TOML);
    std::fs::write(&camera_toml, camera.to_toml())
        .with_context(|| format!("writing {}", camera_toml.display()))?;
    println!(
        "wrote {} photos {}x{} ({:.1} deg horizontal field of view) to {}: {:.2} s per photo rendering on {threads} threads, {:.1} s in all",
        summary.photos,
        camera.width,
        camera.height,
        camera.horizontal_fov_deg(),
        out.display(),
        summary.render_s_per_photo,
        summary.wall_s
    );
    Ok(ExitCode::SUCCESS)
}

/// The simulator's board for a calibration board specification.
fn sim_board(
    spec: &fusion::calibrate::intrinsics::BoardSpec,
) -> anyhow::Result<photos::CalibrationBoard> {
    use fusion::calibrate::intrinsics::BoardSpec;
    let pattern = match *spec {
        BoardSpec::Chessboard { cols, rows, .. } => photos::BoardPattern::Chessboard { cols, rows },
        BoardSpec::Charuco {
            squares_x,
            squares_y,
            marker_m,
            dictionary,
            ..
        } => {
            if dictionary != config::ArucoDictionary::D6x6_250 {
                bail!(
                    "--board {spec}: the simulator prints 6x6_250 markers only (the cart's \
                     dictionary); use charuco:{squares_x}x{squares_y}:{}:{marker_m}:6x6_250",
                    spec.square_m()
                );
            }
            photos::BoardPattern::Charuco {
                squares_x,
                squares_y,
                marker_m,
            }
        }
    };
    photos::CalibrationBoard::new(pattern, spec.square_m())
        .with_context(|| format!("--board {spec}"))
}

#[allow(clippy::too_many_arguments)]
fn sim_calibration_images(
    camera: Option<&str>,
    sensor: Option<config::camera::SensorId>,
    config_path: Option<&Path>,
    spec: &fusion::calibrate::intrinsics::BoardSpec,
    out: &Path,
    count: usize,
    seed: u64,
    threads: usize,
) -> anyhow::Result<ExitCode> {
    if count == 0 {
        bail!("--count 0: ask for at least one image");
    }
    let camera = match (camera, sensor) {
        (Some(c), _) => photo_camera(c)?,
        (None, Some(id)) => {
            let cart = match config_path {
                Some(p) => super::load_config(p)?,
                None => config::Config::default(),
            };
            rig::intrinsics_description(&rig::intrinsics_of(cart.camera.sensors.get(id)))
        }
        (None, None) => bail!("one of --camera or --sensor is required"),
    };
    let lens = rig::description_intrinsics(&camera);
    let board = sim_board(spec)?;
    let poses = photos::board_poses(
        &lens,
        &board,
        count,
        seed,
        &photos::BoardPoseConfig::default(),
    )
    .with_context(|| format!("placing the board {spec}"))?;
    let threads = worker_threads(threads);
    let bar = rendering_bar(count, "images");
    let summary = photos::render_board_images(&lens, &board, &poses, out, seed, threads, |n| {
        bar.set_position(n as u64)
    })?;
    bar.finish_and_clear();
    let camera_toml = out.join(photos::CAMERA_TOML);
    std::fs::write(&camera_toml, camera.to_toml())
        .with_context(|| format!("writing {}", camera_toml.display()))?;
    println!(
        "wrote {} images {}x{} of {} to {} ({:.2} s per image on {threads} threads); the true lens \
         is {}; calibrate with: truthcart calibrate intrinsics --images {} --board {spec}",
        summary.photos,
        camera.width,
        camera.height,
        spec.describe(),
        out.display(),
        summary.render_s_per_photo,
        camera_toml.display(),
        out.display()
    );
    Ok(ExitCode::SUCCESS)
}

fn sim_query_poses(run: &Path, count: usize, seed: u64, out: &Path) -> anyhow::Result<ExitCode> {
    if count == 0 {
        bail!("--count 0: ask for at least one pose");
    }
    let truth = simulated_truth(run)?;
    let poses = photos::query_poses_of_run(&truth, count, seed)?;
    let mut text = Vec::new();
    ::sim::truth::write_camera_poses_tum(&mut text, &poses)?;
    std::fs::write(out, text).with_context(|| format!("writing {}", out.display()))?;
    println!("wrote {} query poses to {}", poses.len(), out.display());
    Ok(ExitCode::SUCCESS)
}

/// `0` = one rendering thread per available core.
fn worker_threads(threads: usize) -> usize {
    match threads {
        0 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        n => n,
    }
}

/// The progress bar of a rendered set of `len` `what`s.
fn rendering_bar(len: usize, what: &str) -> ProgressBar {
    let bar = ProgressBar::new(len as u64);
    bar.set_style(
        ProgressStyle::with_template(&format!(
            "rendering {{bar:40}} {{pos}}/{{len}} {what} [{{elapsed_precise}}]"
        ))
        .unwrap_or_else(|_| ProgressStyle::default_bar()),
    );
    bar
}

/// Runs a `truthcart sim` subcommand.
pub fn run(cmd: SimCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        SimCommand::World { out } => {
            World::thesis_hallway()
                .save(&out)
                .with_context(|| format!("writing the default world to {}", out.display()))?;
            eprintln!("wrote {}", out.display());
            Ok(ExitCode::SUCCESS)
        }
        SimCommand::Run {
            out,
            loops,
            seconds,
            seed,
            world,
            calibration,
            resolution,
            lidar_only,
            config,
            truth_offsets,
        } => {
            if let Some(s) = seconds {
                if !(s.is_finite() && s > 0.0) {
                    bail!("--seconds {s}: must be a positive number of seconds");
                }
            }
            let world = match &world {
                Some(path) => World::load(path)?,
                None => World::thesis_hallway(),
            };
            // The file, else the bundled unit (nothing streams before the simulation).
            let (calibration, _) = rig::calibration(Model::Hdl64eS2, calibration.as_deref(), None)?;
            let mut sim = SimRunConfig::with_seed(seed);
            sim.trajectory.loops = loops;
            sim.seconds = seconds;
            if let Some(path) = &truth_offsets {
                let text = std::fs::read_to_string(path)
                    .with_context(|| format!("reading {}", path.display()))?;
                sim.truth_offsets = sim::truth_offsets::TruthOffsets::from_toml(
                    &text,
                    &path.display().to_string(),
                )?;
            }
            // The snapshot a recorder would write, with the camera on the simulator backend
            // (sim.toml says the whole run is simulated).
            let mut cart = match &config {
                Some(p) => super::load_config(p)?,
                None => config::Config::default(),
            };
            rig::scale_camera(&mut cart.camera, resolution.0, resolution.1);
            cart.camera.backend = config::CameraBackend::Simulator;
            cart.lidar.expected_rpm = sim.lidar.rpm.round() as u32;
            let snapshot = cart.to_toml().context("config snapshot")?;
            let head =
                (!lidar_only).then(|| rig::head_model(&cart.camera, resolution.0, resolution.1));
            let summary = write_run(&out, &world, &calibration, &sim, &snapshot, head.as_ref())
                .with_context(|| format!("simulating a run into {}", out.display()))?;
            println!(
                "wrote {}: {:.1} s simulated in {:.2} s ({:.2}x real time): {} LIDAR packets \
                 ({:.1}x real time alone), {} camera frames at {}x{} ({:.1} MB, {:.2}x real time)",
                out.display(),
                summary.simulated_s,
                summary.wall_s,
                summary.simulated_s / summary.wall_s.max(1e-9),
                summary.lidar_packets,
                summary.real_time_factor(),
                summary.camera_frames,
                resolution.0,
                resolution.1,
                summary.camera_bytes as f64 / 1e6,
                if summary.camera_wall_s > 0.0 {
                    summary.simulated_s / summary.camera_wall_s
                } else {
                    0.0
                }
            );
            Ok(ExitCode::SUCCESS)
        }
        SimCommand::MarkerRange {
            out,
            sizes,
            distances,
            resolution,
            sensor,
            id,
            config,
        } => marker_range(
            &out,
            &sizes,
            &distances,
            resolution,
            sensor,
            id,
            config.as_deref(),
        ),
        SimCommand::Photos {
            run,
            poses,
            camera,
            out,
            seed,
            threads,
        } => sim_photos(&run, &poses, &camera, &out, seed, threads),
        SimCommand::CalibrationImages {
            camera,
            sensor,
            config,
            board,
            out,
            count,
            seed,
            threads,
        } => sim_calibration_images(
            camera.as_deref(),
            sensor,
            config.as_deref(),
            &board,
            &out,
            count,
            seed,
            threads,
        ),
        SimCommand::QueryPoses {
            run,
            count,
            seed,
            out,
        } => sim_query_poses(&run, count, seed, &out),
        SimCommand::Stream {
            input,
            to,
            speed,
            flood,
            max_packets,
        } => {
            let pcap = if input.is_dir() {
                RunDir::new(&input).lidar_pcap()
            } else {
                input.clone()
            };
            let mut source = PcapLidarSource::open(&pcap, Some(DATA_PORT))
                .with_context(|| format!("opening {}", pcap.display()))?;
            let stats = stream_lidar(
                &mut source,
                &StreamConfig {
                    destination: to,
                    speed: (!flood).then_some(speed),
                    max_packets,
                },
            )?;
            println!(
                "sent {} packets ({} bytes) to {to}: {:.3} s of recording in {:.3} s, latest send {:.0} us after its time, {} refused (nothing listening)",
                stats.packets,
                stats.bytes,
                stats.source_s,
                stats.wall_s,
                stats.max_lateness_s * 1e6,
                stats.refused
            );
            Ok(ExitCode::SUCCESS)
        }
    }
}
