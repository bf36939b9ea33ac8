//! Command-line front end: argument parsing and dispatch to the library crates.

pub mod config;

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
    /// Print or validate the cart configuration.
    Config {
        #[command(subcommand)]
        cmd: config::ConfigCommand,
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
        Command::Config { cmd } => config::run(cmd),
    }
}
