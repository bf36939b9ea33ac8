//! `truthcart sim`: the simulated building, cart run and sensors (hal::sim).

use std::net::SocketAddr;
use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::Subcommand;
use hal::pcap::{PcapLidarSource, VELODYNE_DATA_PORT};
use hal::sim::{stream_lidar, write_lidar_run, RunDir, SimRunConfig, StreamConfig, World};
use hal::velodyne::Calibration;

/// `truthcart sim ...`
#[derive(Debug, Subcommand)]
pub enum SimCommand {
    /// Write the default world (the thesis hallway loop) as a world file to edit.
    World {
        /// The world file (TOML) to write.
        #[arg(long)]
        out: PathBuf,
    },
    /// Simulate a run and write it as a run directory: lidar.pcap, run.toml, sim.toml and
    /// truth/ (platform.tum, landmarks.csv, survey.csv, world.toml). LIDAR only for now.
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
        /// LIDAR calibration to simulate and stream (db.xml or ROS YAML; default: the bundled
        /// HDL-64E S2.1 unit).
        #[arg(long)]
        calibration: Option<PathBuf>,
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
            let calibration = match &calibration {
                Some(path) => Calibration::load(path)?,
                None => Calibration::builtin_hdl64e_s2(),
            };
            let mut sim = SimRunConfig::with_seed(seed);
            sim.trajectory.loops = loops;
            sim.seconds = seconds;
            // The snapshot a recorder would write, with both sensors on the simulator backend.
            let mut cart = config::Config::default();
            cart.lidar.backend = config::LidarBackend::Simulator;
            cart.camera.backend = config::CameraBackend::Simulator;
            cart.lidar.expected_rpm = sim.lidar.rpm.round() as u32;
            let snapshot = cart
                .to_toml()
                .map_err(|e| anyhow::anyhow!("config snapshot: {e}"))?;
            let summary = write_lidar_run(&out, &world, &calibration, &sim, &snapshot)
                .with_context(|| format!("simulating a run into {}", out.display()))?;
            println!(
                "wrote {}: {:.1} s simulated, {} LIDAR packets in {:.2} s ({:.1}x real time)",
                out.display(),
                summary.simulated_s,
                summary.lidar_packets,
                summary.lidar_wall_s,
                summary.real_time_factor()
            );
            Ok(ExitCode::SUCCESS)
        }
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
            let mut source = PcapLidarSource::open(&pcap, Some(VELODYNE_DATA_PORT))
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
