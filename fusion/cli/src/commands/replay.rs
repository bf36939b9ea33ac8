//! `truthcart replay RUN_DIR`: a recorded run streamed back into the live system through
//! the real acquisition daemon (acquire::replay), with a summary of how faithfully it played.

use std::path::PathBuf;
use std::process::ExitCode;

use acquire::replay::{ReplayOptions, ReplaySummary};
use anyhow::Context;
use clap::Args;

use super::args::RuntimeDirArgs;

/// `truthcart replay RUN_DIR --config FILE [--runtime-dir DIR] [--speed X] [--record]
/// [--hold] [--wait-subscribers N] [--json]`
#[derive(Debug, Args)]
pub struct ReplayArgs {
    /// The run directory to replay (written by `truthcart acquire` or `truthcart sim run`).
    pub run_dir: PathBuf,
    /// The live system's configuration (its LIDAR port, services, recording directory); the
    /// camera is replaced by the run's frame store.
    #[arg(long)]
    pub config: PathBuf,
    #[command(flatten)]
    pub runtime: RuntimeDirArgs,
    /// Playback speed factor (1 = as recorded).
    #[arg(long, default_value_t = 1.0, allow_negative_numbers = true)]
    pub speed: f64,
    /// Record the replay as a new run in `recording.directory`.
    #[arg(long)]
    pub record: bool,
    /// Keep the daemon up after the replay until SIGTERM/SIGINT.
    #[arg(long)]
    pub hold: bool,
    /// Send nothing until this many subscribers (fusion, `ipc listen`) are connected to the
    /// daemon's LIDAR and camera services.
    #[arg(long, default_value_t = 0)]
    pub wait_subscribers: u32,
    /// Print the summary as one JSON object (stable: acquire::replay::ReplaySummary).
    #[arg(long)]
    pub json: bool,
}

/// Runs the replay; exit 1 when the recording of a `--record` replay failed.
pub fn run(args: ReplayArgs) -> anyhow::Result<ExitCode> {
    let config = super::load_config(&args.config)?;
    let socket_path = args.runtime.socket_path(Some(&config));
    let json = args.json;
    let summary = acquire::replay::run(
        ReplayOptions {
            run_dir: args.run_dir.clone(),
            config,
            config_path: std::path::absolute(&args.config).unwrap_or(args.config),
            socket_path,
            speed: args.speed,
            record: args.record,
            hold: args.hold,
            wait_subscribers: args.wait_subscribers,
        },
        move |summary| print(summary, json),
    )
    .with_context(|| format!("truthcart replay {}", args.run_dir.display()))?;
    Ok(if summary.recording.as_ref().is_some_and(|r| r.failed) {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

fn print(s: &ReplaySummary, json: bool) {
    if json {
        match serde_json::to_string(s) {
            Ok(text) => println!("{text}"),
            Err(e) => eprintln!("error: the summary as JSON: {e}"),
        }
        return;
    }
    let l = &s.lidar;
    let c = &s.camera;
    println!(
        "replayed {} at {}x{}",
        s.run_dir,
        s.speed,
        if s.interrupted { " (interrupted)" } else { "" }
    );
    println!(
        "  LIDAR: {} of {} packets sent to {} ({} bytes, {} refused), {} received by the \
         daemon; kernel drops {}, ring drops {}, foreign-source drops {}",
        l.packets_sent,
        l.packets_recorded,
        l.destination,
        l.bytes_sent,
        l.refused,
        l.packets_received,
        l.kernel_drops,
        l.ring_drops,
        l.foreign_source_drops
    );
    println!(
        "         {:.3} s of recording in {:.3} s (expected {:.3} s), latest send {:.0} us \
         after its time",
        l.recorded_s,
        l.wall_s,
        l.recorded_s / s.speed,
        l.max_lateness_s * 1e6
    );
    if c.present {
        println!(
            "  camera: {} of {} frames replayed, {} missing, {} errors, state {}",
            c.frames_replayed, c.frames_recorded, c.dropped_frames, c.errors, c.state
        );
    } else {
        println!("  camera: none in this run (LIDAR only)");
    }
    println!(
        "  time: {:.3} s of recording in {:.3} s wall (expected {:.3} s at {}x)",
        s.recorded_s, s.wall_s, s.expected_wall_s, s.speed
    );
    if let Some(r) = &s.recording {
        println!(
            "  recorded to {}: {} LIDAR packets, {} camera frames, {} bytes{}",
            r.run_dir,
            r.lidar_packets,
            r.camera_frames,
            r.bytes,
            if r.failed { " (FAILED)" } else { "" }
        );
    }
    println!(
        "  {}",
        if s.complete {
            "complete: every packet and frame played"
        } else {
            "INCOMPLETE: see the counts above"
        }
    );
}
