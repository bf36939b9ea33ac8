//! `truthcart index RUN_DIR [--json]`: the run's localization index (`RUN_DIR/localize/`,
//! format in `fusion::localize::index`) from its final geo-tags, for `truthcart localize`.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use fusion::localize::{build_index, IndexOptions, IndexProgress};
use hal::pcap::PcapFile;
use hal::record::RunDir;
use hal::velodyne::Calibration;
use indicatif::{ProgressBar, ProgressStyle};

/// `truthcart index ...`
#[derive(Debug, clap::Args)]
pub struct IndexArgs {
    /// The run directory (holding fusion.sqlite with final geo-tags, camera/ and lidar.pcap).
    run_dir: PathBuf,
    /// Worker threads (default: one per core).
    #[arg(long, default_value_t = 0)]
    workers: usize,
    /// Print one JSON object (the build summary) instead of the text summary; no progress bar.
    #[arg(long)]
    json: bool,
}

/// The run's configuration (`run.toml`) and the calibration that decodes its capture, by the
/// rule `fuse --run` follows: `lidar.calibration` (relative to the run directory), else the
/// block the unit streamed in the capture (its data packets: UDP to `lidar.port`, where the
/// daemon received and recorded them), else the bundled default.
pub fn run_config_and_calibration(run_dir: &Path) -> anyhow::Result<(config::Config, Calibration)> {
    let run = RunDir::new(run_dir);
    let cfg = super::load_config(&run.run_toml())
        .with_context(|| format!("the run's configuration {}", run.run_toml().display()))?;
    let pcap = run.lidar_pcap();
    let streamed = if cfg.lidar.calibration.is_none() && pcap.is_file() {
        let file = PcapFile::open(&pcap)?;
        super::lidar::streamed_calibration(&file, cfg.lidar.port)?
    } else {
        None
    };
    let (calibration, choice) = rig::configured_calibration(&cfg.lidar, run_dir, streamed)
        .map_err(|e| anyhow::anyhow!("lidar.calibration {}: {}", e.path.display(), e.source))?;
    log::info!("LIDAR calibration: {} ({choice})", calibration.source);
    Ok((cfg, calibration))
}

pub fn run(args: IndexArgs) -> anyhow::Result<ExitCode> {
    let (cfg, calibration) = run_config_and_calibration(&args.run_dir)?;
    let options = IndexOptions {
        workers: args.workers,
        ..IndexOptions::default()
    };
    let bar = if args.json {
        ProgressBar::hidden()
    } else {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template("{msg:10} {bar:40} {pos}/{len} [{elapsed_precise}]")
                .unwrap_or_else(|_| ProgressStyle::default_bar()),
        );
        bar
    };
    let mut progress = |p: IndexProgress| {
        if bar.length() != Some(p.total) {
            bar.set_length(p.total);
        }
        bar.set_message(p.stage);
        bar.set_position(p.done);
    };
    let summary = build_index(&args.run_dir, &cfg, &calibration, &options, &mut progress)?;
    bar.finish_and_clear();
    if args.json {
        println!("{}", serde_json::to_string(&summary)?);
    } else {
        let s = &summary;
        println!(
            "index -> {}: {} of {} geo-tagged images (per sensor s0..s5: {:?}; {} failed), \
             {} keypoints, {} with a 3D point ({:.0}%: {} from the LIDAR map, {} triangulated \
             from {} tracks over {} image pairs), {} markers",
            s.dir.display(),
            s.indexed_images,
            s.tagged_images,
            s.images_per_sensor,
            s.failed_images,
            s.keypoints,
            s.points,
            100.0 * s.points as f64 / s.keypoints.max(1) as f64,
            s.points - s.tracks.new_points as u64,
            s.tracks.new_points,
            s.tracks.triangulated_tracks,
            s.tracks.pairs,
            s.markers
        );
        println!(
            "LIDAR map: {} voxels from {} returns of {} scans; time: map {:.1} s (concurrent), \
             features {:.1} s, points {:.1} s, vocabulary {:.1} s, write {:.1} s, total {:.1} s",
            s.map_points,
            s.map_returns,
            s.map_scans,
            s.map_s,
            s.features_s,
            s.points_s,
            s.vocabulary_s,
            s.write_s,
            s.wall_s
        );
    }
    Ok(ExitCode::SUCCESS)
}
