//! Command-line front end: argument parsing and dispatch to the library crates.

pub mod camera;
pub mod config;
pub mod lidar;
pub mod markers;
pub mod sim;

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
    /// The simulator: a synthetic building, a cart run and its sensors' recordings.
    Sim {
        #[command(subcommand)]
        cmd: sim::SimCommand,
    },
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

pub fn run(cli: Cli) -> anyhow::Result<ExitCode> {
    match cli.command {
        Command::Camera { cmd } => camera::run(cmd),
        Command::Config { cmd } => config::run(cmd),
        Command::Lidar { cmd } => lidar::run(cmd),
        Command::Markers { cmd } => markers::run(cmd),
        Command::Sim { cmd } => sim::run(cmd),
    }
}
