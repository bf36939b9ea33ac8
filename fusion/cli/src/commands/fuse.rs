//! `truthcart fuse`: the fusion process. Offline over a recorded run directory (`--run`), or
//! live from the acquisition daemon's iceoryx2 services.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::args::RuntimeDirArgs;
use crate::truth::{compare, write_truth_tum, TruthReport};
use fusion::fuse::live::run_live;
use fusion::fuse::offline::feed_run_dir;
use fusion::fuse::setup::setup_from_config;
use fusion::fuse::store::RunDatabase;
use fusion::fuse::{FusionRun, FLUSH_INTERVAL};
use hal::pcap::PcapFile;
use hal::record::RunDir;
use hal::velodyne::DATA_PORT;

/// "passes: markers" histogram, e.g. `3 passes: 24 markers` (one keyframe per pass).
fn keyframes_per_marker(fusion: &FusionRun) -> String {
    let mut per: std::collections::BTreeMap<u32, u32> = std::collections::BTreeMap::new();
    for k in fusion.keyframes() {
        *per.entry(k.marker).or_default() += 1;
    }
    let mut hist: std::collections::BTreeMap<u32, u32> = std::collections::BTreeMap::new();
    for n in per.values() {
        *hist.entry(*n).or_default() += 1;
    }
    hist.iter()
        .map(|(k, n)| format!("{k} keyframes: {n} markers"))
        .collect::<Vec<_>>()
        .join(", ")
}

/// `truthcart fuse --run RUN_DIR` (offline) or `truthcart fuse --config FILE` (live).
#[derive(Debug, Args)]
pub struct FuseArgs {
    /// The cart configuration (default with --run: the run's run.toml).
    #[arg(long)]
    config: Option<PathBuf>,
    /// Re-process a recorded run directory instead of subscribing to the daemon.
    #[arg(long)]
    run: Option<PathBuf>,
    /// The landmark survey (overrides markers.landmarks).
    #[arg(long)]
    survey: Option<PathBuf>,
    /// A simulated run's truth directory: report the geo-tag errors against it.
    #[arg(long)]
    truth: Option<PathBuf>,
    /// Where the run's factor graph is written (truthcart graph format); default
    /// fusion.graph in the run directory.
    #[arg(long)]
    graph: Option<PathBuf>,
    // Live fusion only: where the daemon's control socket is.
    #[command(flatten)]
    runtime: RuntimeDirArgs,
    /// Create this file once subscribed (for scripts that must not start streaming before).
    #[arg(long)]
    ready_file: Option<PathBuf>,
    /// Replace an existing database of the run (offline re-processing).
    #[arg(long)]
    force: bool,
    /// Print one JSON object instead of the text summary.
    #[arg(long)]
    json: bool,
}

#[derive(Debug, Serialize)]
struct Summary {
    datagrams: u64,
    malformed_datagrams: u64,
    frames: u64,
    frames_tagged_online: usize,
    frames_tagged_final: usize,
    poses: usize,
    degenerate_scans: usize,
    landmarks: usize,
    keyframes: usize,
    keyframes_in_graph: usize,
    keyframes_per_marker: String,
    gaps: usize,
    database: String,
    batch_initial_error: f64,
    batch_final_error: f64,
    batch_iterations: usize,
    wall_s: f64,
    lidar_s: f64,
    markers_s: f64,
    smoother_s: f64,
    tagging_s: f64,
    database_s: f64,
    subscriber_dropped_packets: u64,
    subscriber_dropped_frames: u64,
    peak_rss_mib: Option<f64>,
    selfcal_s: f64,
    /// The camera delay beyond the bus transfer the final tags use, seconds.
    camera_delay_s: f64,
    /// What the end-of-run self-calibration measured.
    self_calibration: Option<fusion::selfcal::SelfCalibration>,
    truth: Option<TruthReport>,
}

pub fn run(args: FuseArgs) -> anyhow::Result<ExitCode> {
    // Signals first, before any thread exists (they inherit the mask).
    let stop = super::termination::termination_flag().context("signal handling")?;
    let (cfg, setup) = configured_setup(
        args.config.as_deref(),
        args.run.as_deref(),
        args.survey.as_deref(),
    )?;
    let survey = setup.survey.clone();
    let mut fusion = FusionRun::new(setup.fuse)?;
    let t0 = Instant::now();
    let (run_dir, database, database_s, datagrams, frames, dropped) = match &args.run {
        Some(run_dir) => {
            let db_path = RunDir::new(run_dir).database();
            if args.force && db_path.exists() {
                for ext in ["", "-wal", "-shm"] {
                    let _ = std::fs::remove_file(format!("{}{ext}", db_path.display()));
                }
            }
            let mut db = RunDatabase::create(run_dir, &cfg, &survey)?;
            let mut next_flush = Instant::now() + FLUSH_INTERVAL;
            let mut flush_error = None;
            let stats = feed_run_dir(run_dir, &mut fusion, |run, _| {
                if Instant::now() >= next_flush && flush_error.is_none() {
                    next_flush = Instant::now() + FLUSH_INTERVAL;
                    if let Err(e) = db.flush(run) {
                        flush_error = Some(e);
                    }
                }
            })?;
            if let Some(e) = flush_error {
                return Err(e).context("writing the database");
            }
            let finish = fusion.finish()?;
            db.write_final(&mut fusion)
                .context("writing the final estimate")?;
            (
                Some(run_dir.clone()),
                db.path().display().to_string(),
                db.time.as_secs_f64(),
                stats.datagrams,
                stats.frames,
                (finish, 0, 0),
            )
        }
        None => {
            let socket = args.runtime.socket_path(Some(&cfg));
            let report = run_live(
                &cfg,
                &socket,
                &survey,
                &mut fusion,
                &stop,
                args.ready_file.as_deref(),
            )?;
            log::info!("fusion ended: {}", report.stopped_by);
            let database = report
                .run_dir
                .as_ref()
                .map(|d| RunDir::new(d).database().display().to_string())
                .unwrap_or_default();
            (
                report.run_dir.clone(),
                database,
                report.database_s,
                report.datagrams,
                report.frames,
                (
                    report.finish,
                    report.lidar.dropped_items + report.lidar.items_before_first,
                    report.camera.dropped_items + report.camera.items_before_first,
                ),
            )
        }
    };
    let (finish, dropped_packets, dropped_frames) = dropped;
    let wall_s = t0.elapsed().as_secs_f64();
    let truth = match (&args.truth, &run_dir) {
        (Some(dir), Some(run_dir)) => {
            let truth = hal::record::TruthDir::new(dir);
            let tum = RunDir::new(run_dir).truth_platform_tum();
            write_truth_tum(&fusion, &truth, &tum, cfg.fusion.platform_height_m)?;
            Some(compare(&fusion, &truth)?)
        }
        _ => None,
    };
    if let Some(run_dir) = &run_dir {
        let graph_path = args
            .graph
            .clone()
            .unwrap_or_else(|| RunDir::new(run_dir).graph());
        write_graph(&fusion, &graph_path)?;
    }
    let t = fusion.times;
    let summary = Summary {
        datagrams,
        malformed_datagrams: fusion.lidar().malformed.total(),
        frames,
        frames_tagged_online: fusion
            .frames()
            .iter()
            .filter(|f| f.online.is_some())
            .count(),
        frames_tagged_final: fusion
            .frames()
            .iter()
            .filter(|f| f.final_tag.is_some())
            .count(),
        poses: fusion.poses().len(),
        degenerate_scans: fusion.poses().iter().filter(|p| p.degenerate).count(),
        landmarks: fusion.graph().landmark_ids().count(),
        keyframes: fusion.keyframes().len(),
        keyframes_in_graph: fusion
            .keyframes()
            .iter()
            .filter(|k| {
                matches!(
                    k.outcome,
                    Some(fusion::fuse::graph::KeyframeOutcome::Added { .. })
                )
            })
            .count(),
        keyframes_per_marker: keyframes_per_marker(&fusion),
        gaps: fusion.gaps().len(),
        database,
        batch_initial_error: finish.batch_initial_error,
        batch_final_error: finish.batch_final_error,
        batch_iterations: finish.batch_iterations,
        wall_s,
        lidar_s: t.lidar.as_secs_f64(),
        markers_s: t.markers.as_secs_f64(),
        smoother_s: t.smoother.as_secs_f64(),
        tagging_s: t.tagging.as_secs_f64(),
        database_s,
        subscriber_dropped_packets: dropped_packets,
        subscriber_dropped_frames: dropped_frames,
        peak_rss_mib: peak_rss_mib(),
        selfcal_s: t.selfcal.as_secs_f64(),
        camera_delay_s: fusion.camera_delay_s(),
        self_calibration: fusion.self_calibration().cloned(),
        truth,
    };
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        println!("{}", serde_json::to_string_pretty(&summary)?);
    }
    Ok(ExitCode::SUCCESS)
}

/// The configuration (`config`, else over a recorded run its run.toml) and the fusion
/// setup from it, with `survey` overriding markers.landmarks.
pub(super) fn configured_setup(
    config: Option<&Path>,
    run: Option<&Path>,
    survey: Option<&Path>,
) -> anyhow::Result<(config::Config, fusion::fuse::setup::Setup)> {
    let config_path = match (config, run) {
        (Some(c), _) => c.to_owned(),
        (None, Some(run)) => RunDir::new(run).run_toml(),
        (None, None) => anyhow::bail!("live fusion needs --config FILE (the daemon's)"),
    };
    let mut cfg = super::load_config(&config_path)?;
    if let Some(s) = survey {
        cfg.markers.landmarks =
            Some(std::fs::canonicalize(s).with_context(|| format!("{}", s.display()))?);
    }
    let base = config_path.parent().unwrap_or(Path::new(".")).to_owned();
    // Over a recorded run the capture is at hand before decoding starts: without
    // lidar.calibration, the block the unit streamed in it decodes it (rig::calibration's
    // rule, as for every capture reader). Live fusion decodes from the first packet, before a
    // status cycle is complete.
    let streamed = match run {
        Some(run) if cfg.lidar.calibration.is_none() => {
            let pcap = RunDir::new(run).lidar_pcap();
            if pcap.is_file() {
                // The port fusion::fuse::offline reads the run's capture on.
                let file = PcapFile::open(&pcap)?;
                super::lidar::streamed_calibration(&file, DATA_PORT)?
            } else {
                None
            }
        }
        _ => None,
    };
    let setup = setup_from_config(&cfg, &base, streamed)?;
    Ok((cfg, setup))
}

/// The process's peak resident set (VmHWM), MiB.
fn peak_rss_mib() -> Option<f64> {
    let status = std::fs::read_to_string("/proc/self/status").ok()?;
    let line = status.lines().find(|l| l.starts_with("VmHWM:"))?;
    let kib: f64 = line.split_whitespace().nth(1)?.parse().ok()?;
    Some(kib / 1024.0)
}

fn write_graph(fusion: &FusionRun, path: &Path) -> anyhow::Result<()> {
    let graph = fusion.graph().factor_graph();
    let tmp = path.with_extension("graph.tmp");
    let mut out = std::io::BufWriter::new(
        std::fs::File::create(&tmp).with_context(|| format!("creating {}", tmp.display()))?,
    );
    fusion::smoother::io::truthcart::write(&mut out, &graph.factors, &graph.initial)?;
    out.flush()?;
    drop(out);
    std::fs::rename(&tmp, path).with_context(|| format!("writing {}", path.display()))?;
    Ok(())
}
