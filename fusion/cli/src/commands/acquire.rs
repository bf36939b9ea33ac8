//! `truthcart acquire` (the on-cart daemon) and `truthcart recover RUN_DIR`.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::Context;
use clap::Args;

use super::args::RuntimeDirArgs;

/// `truthcart acquire --config FILE [--runtime-dir DIR]`
#[derive(Debug, Args)]
pub struct AcquireArgs {
    /// The cart configuration.
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub runtime: RuntimeDirArgs,
}

/// `truthcart recover RUN_DIR`
#[derive(Debug, Args)]
pub struct RecoverArgs {
    /// The run directory to repair.
    pub run_dir: PathBuf,
    /// Print the report as JSON.
    #[arg(long)]
    pub json: bool,
}

/// Runs the daemon in the foreground until SIGTERM/SIGINT (what systemd starts).
pub fn run(args: AcquireArgs) -> anyhow::Result<ExitCode> {
    let config = super::load_config(&args.config)?;
    let socket_path = args.runtime.socket_path(Some(&config));
    acquire::daemon::run(acquire::daemon::DaemonOptions {
        config,
        config_path: std::path::absolute(&args.config).unwrap_or(args.config),
        socket_path,
        stop: None,
    })
    .context("truthcart acquire")?;
    Ok(ExitCode::SUCCESS)
}

/// Repairs a run left by a crash and says what was kept and cut.
pub fn recover(args: RecoverArgs) -> anyhow::Result<ExitCode> {
    let report = acquire::recorder::recover_run(&args.run_dir)
        .with_context(|| format!("recovering {}", args.run_dir.display()))?;
    if args.json {
        println!("{}", serde_json::to_string(&report)?);
    } else {
        println!("{report}");
        if report.was_whole() {
            println!("nothing was cut: the run was whole");
        }
    }
    Ok(ExitCode::SUCCESS)
}
