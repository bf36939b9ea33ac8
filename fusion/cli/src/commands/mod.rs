//! Command-line front end: argument parsing and dispatch to the library crates.

pub mod acquire;
pub mod args;
pub mod calibrate;
pub mod calibrate_run;
pub mod camera;
pub mod config;
pub mod control;
pub mod demo;
pub mod export;
pub mod fuse;
pub mod index;
pub mod ipc;
pub mod lidar;
pub mod localize;
pub mod markers;
pub mod odometry;
pub mod replay;
pub mod sim;
pub mod solve;
pub mod termination;

use std::path::Path;
use std::process::ExitCode;

use clap::{Parser, Subcommand};

/// truthcart: an indoor truthing system (Velodyne HDL-64E S2 + Ladybug3 + ArUco markers).
#[derive(Debug, Parser)]
#[command(name = "truthcart", version, about)]
pub struct Cli {
    #[command(subcommand)]
    pub command: Command,
}

#[derive(Debug, Subcommand)]
pub enum Command {
    /// The on-cart acquisition daemon (foreground; what systemd starts).
    Acquire(acquire::AcquireArgs),
    /// Stream a recorded run back through the acquisition daemon, with its original pacing.
    Replay(replay::ReplayArgs),
    /// Repair a run directory left by a crash (torn pcap tail, frame store, events log).
    Recover(acquire::RecoverArgs),
    /// Begin a recording run in the running daemon.
    Start(control::ControlArgs),
    /// End the daemon's recording run (flush, sync, close).
    Stop(control::ControlArgs),
    /// The running daemon's state per sensor (--json: the stable format).
    Status(control::ControlArgs),
    /// Fit the models measurements go through (the marker area-to-range model).
    Calibrate {
        #[command(subcommand)]
        cmd: calibrate::CalibrateCommand,
    },
    /// The Ladybug3 on the IEEE-1394 bus, and images out of its recordings.
    Camera {
        #[command(subcommand)]
        cmd: camera::CameraCommand,
    },
    /// Print or validate the cart configuration.
    Config {
        #[command(subcommand)]
        cmd: config::ConfigCommand,
    },
    /// The main job: a simulated cart run through acquisition and fusion, end to end.
    Demo(demo::DemoArgs),
    /// The fusion process: odometry, marker keyframes, the smoother, every frame geo-tagged.
    Fuse(fuse::FuseArgs),
    /// A run's geo-tagged image database as TUM (evo), a COLMAP text model, or CSV; its
    /// LIDAR map as PLY.
    Export(export::ExportArgs),
    /// Build the run's localization index (RUN_DIR/localize/) from its final geo-tags.
    Index(index::IndexArgs),
    /// Localize images of any calibrated camera (a phone, a GoPro) against the run's index.
    Localize(localize::LocalizeArgs),
    /// The daemon's shared-memory services: `ipc listen` subscribes and reports.
    Ipc {
        #[command(subcommand)]
        cmd: ipc::IpcCommand,
    },
    /// Inspect, decode and synthesise Velodyne captures.
    Lidar {
        #[command(subcommand)]
        cmd: lidar::LidarCommand,
    },
    /// ArUco markers in images: detection with sub-pixel corners.
    Markers {
        #[command(subcommand)]
        cmd: markers::MarkersCommand,
    },
    /// LIDAR odometry over a capture: one pose per scan (TUM), between factors, degeneracy.
    ///
    /// The capture is an HDL-64E S2's, decoded by the calibration rule every capture reader
    /// follows (see --calibration). Changed: without --calibration, `odometry` used to decode
    /// with the bundled HDL-64E S2.1 calibration whatever the capture carried; it now uses
    /// the calibration block the unit streams in the capture when there is a whole one (as
    /// `lidar info` and `lidar dump` do), and the bundled one only when there is none. The
    /// summary names the calibration used.
    Odometry(odometry::OdometryArgs),
    /// The simulator: a synthetic building, a cart run and its sensors' recordings.
    Sim {
        #[command(subcommand)]
        cmd: sim::SimCommand,
    },
    /// Optimize a factor-graph file (g2o, GTSAM dataset, truthcart) and report its error.
    Solve(solve::SolveArgs),
}

/// Logs go to stderr through `env_logger` (RUST_LOG, default `info`); under systemd stderr is
/// the journal, so no timestamps are added when `JOURNAL_STREAM` is set.
pub fn init_logging() {
    let mut builder =
        env_logger::Builder::from_env(env_logger::Env::default().default_filter_or("info"));
    if std::env::var_os("JOURNAL_STREAM").is_some() {
        builder.format_timestamp(None);
    }
    builder.init();
}

/// Loads the cart configuration at `path`: how every command reads a configuration file.
///
/// The error is the config crate's [`::config::ConfigErrors`] itself, not its text: every
/// problem in the file, one per line, each starting `file:line: key` (what `truthcart config
/// check` prints). `main` prints it after whatever context the caller adds (`.context("the
/// demo's cart config")` where the file's role needs saying), so the lines stay intact.
pub fn load_config(path: &Path) -> anyhow::Result<::config::Config> {
    Ok(::config::Config::load(path)?)
}

/// Runs the parsed command line; the exit code is the command's.
pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Acquire(args) => acquire::run(args),
        Command::Recover(args) => acquire::recover(args),
        Command::Replay(args) => replay::run(args),
        Command::Start(args) => control::run(::contract::control::Request::Start, args),
        Command::Stop(args) => control::run(::contract::control::Request::Stop, args),
        Command::Status(args) => control::run(::contract::control::Request::Status, args),
        Command::Calibrate { cmd } => calibrate::run(cmd),
        Command::Camera { cmd } => camera::run(cmd),
        Command::Config { cmd } => config::run(cmd),
        Command::Demo(args) => demo::run(args),
        Command::Fuse(args) => fuse::run(args),
        Command::Localize(args) => localize::run(args),
        Command::Export(args) => export::run(args),
        Command::Index(args) => index::run(args),
        Command::Ipc { cmd } => ipc::run(cmd),
        Command::Lidar { cmd } => lidar::run(cmd),
        Command::Markers { cmd } => markers::run(cmd),
        Command::Odometry(args) => odometry::run(args),
        Command::Sim { cmd } => sim::run(cmd),
        Command::Solve(args) => solve::run(args),
    }
}
