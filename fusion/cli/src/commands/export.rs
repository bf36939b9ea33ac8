//! `truthcart export RUN_DIR --format tum|colmap|csv|ply --out DIR`: a run's geo-tagged image
//! database (`RUN_DIR/fusion.sqlite`) in a format other tools read, or its LIDAR map as a
//! point cloud.

use std::path::PathBuf;
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::ValueEnum;
use fusion::database::{Database, Source};
use fusion::export::{choose_source, colmap, csv, images, ply, tum};
use fusion::localize::lidar_map::run_timeline_offset_ns;
use fusion::localize::{
    LidarMap, LocalizationIndex, LocalizeError, MapOptions, PlatformTrajectory,
};
use hal::record::RunDir;

/// Export format.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum FormatArg {
    /// `platform.tum`: the platform trajectory (t x y z qx qy qz qw), for evo.
    Tum,
    /// COLMAP text model: cameras.txt, images.txt, points3D.txt (and the JPEGs with --images).
    Colmap,
    /// `frames.csv`: every geo-tagged sensor image.
    Csv,
    /// `lidar_map.ply`: the LIDAR map in E (x y z intensity, binary PLY), every scan placed by
    /// the final trajectory, voxel-downsampled (--voxel).
    Ply,
}

/// Which estimate to export.
#[derive(Debug, Clone, Copy, PartialEq, Eq, ValueEnum)]
pub enum SourceArg {
    /// The end-of-run batch pass.
    Final,
    /// The incremental smoother's tags written while driving.
    Online,
}

/// `truthcart export ...`
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// The run directory (holding fusion.sqlite and camera/).
    run_dir: PathBuf,
    /// Output format.
    #[arg(long, value_enum)]
    format: FormatArg,
    /// Output directory (created if missing).
    #[arg(long)]
    out: PathBuf,
    /// Estimate to export (default: final where the end-of-run pass wrote it, else online).
    #[arg(long, value_enum)]
    source: Option<SourceArg>,
    /// With --format colmap: also write every image the model names, from the frame store.
    #[arg(long)]
    images: bool,
    /// JPEG quality of --images, percent.
    #[arg(long, default_value_t = 95, value_parser = clap::value_parser!(u8).range(1..=100))]
    quality: u8,
    /// With --format ply: voxel edge of the downsampled map, metres.
    #[arg(long, default_value_t = 0.05)]
    voxel: f64,
}

pub fn run(args: ExportArgs) -> anyhow::Result<ExitCode> {
    if args.images && args.format != FormatArg::Colmap {
        bail!("--images goes with --format colmap (the model names the images)");
    }
    if !(args.voxel.is_finite() && args.voxel > 0.0) {
        bail!("--voxel {} must be a positive number of metres", args.voxel);
    }
    let db = Database::open(&RunDir::new(&args.run_dir).database())?;
    let source = choose_source(
        &db,
        args.source.map(|s| match s {
            SourceArg::Final => Source::Final,
            SourceArg::Online => Source::Online,
        }),
    )?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let out = args.out.display();
    match args.format {
        FormatArg::Tum => {
            let poses = db.platform_poses(source)?;
            let height = db
                .meta("platform_height_m")?
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(0.0);
            let n = tum::export(&args.out, &poses, height)?;
            println!(
                "{n} platform poses (source: {source}) -> {out}/{}",
                tum::FILE_NAME
            );
        }
        FormatArg::Csv => {
            let frames = db.tagged_frames(source)?;
            let n = csv::export(&args.out, &frames, source)?;
            println!(
                "{n} geo-tagged images (source: {source}) -> {out}/{}",
                csv::FILE_NAME
            );
        }
        FormatArg::Ply => {
            let poses = db.platform_poses(Source::Final)?;
            if poses.is_empty() {
                bail!(
                    "{}: the run has no final platform trajectory (run `truthcart fuse --run` to \
                     the end); the map is placed by it",
                    db.path().display()
                );
            }
            let height = db
                .meta("platform_height_m")?
                .and_then(|v| v.parse::<f64>().ok())
                .unwrap_or(0.0);
            let (cfg, calibration) = super::index::run_config_and_calibration(&args.run_dir)?;
            let options = MapOptions {
                min_range_m: cfg.lidar.min_range_m,
                max_range_m: cfg.lidar.max_range_m,
                ..MapOptions::default()
            };
            let store_dir = RunDir::new(&args.run_dir).camera_dir();
            let offset_ns = match hal::record::FrameStore::open(&store_dir) {
                Ok(store) => {
                    let rows: Vec<_> = db.frames()?;
                    run_timeline_offset_ns(&rows, &store)
                }
                Err(_) => 0,
            };
            let trajectory = PlatformTrajectory::new(&poses, height, offset_ns);
            let (map, stats) = LidarMap::build(
                &RunDir::new(&args.run_dir).lidar_pcap(),
                cfg.lidar.port,
                &calibration,
                &trajectory,
                &MapOptions {
                    voxel_m: args.voxel.min(options.voxel_m),
                    ..options
                },
            )?;
            let map = map.downsampled(args.voxel);
            let n = ply::export(&map, &args.out)?;
            println!(
                "LIDAR map (final trajectory, {} scans, {} returns): {n} points at {} m -> \
                 {out}/{}",
                stats.scans,
                stats.returns,
                args.voxel,
                ply::FILE_NAME
            );
        }
        FormatArg::Colmap => {
            let frames = db.tagged_frames(source)?;
            let index = match LocalizationIndex::open(&args.run_dir) {
                Ok(index) => Some(index),
                Err(LocalizeError::NoIndex { .. }) => None,
                Err(e) => return Err(e).context("the run's localization index"),
            };
            let s = colmap::export(&db, source, &frames, index.as_ref(), &args.out)?;
            println!(
                "COLMAP model (source: {source}): {} cameras, {} images, {} points -> {out}",
                s.cameras, s.images, s.points
            );
            match &index {
                Some(_) => println!(
                    "2D-3D tracks: {} of {} images (the localization index's) list their \
                     keypoints with a 3D point (LIDAR or triangulated)",
                    s.images_with_points, s.images
                ),
                None => println!(
                    "no localization index (truthcart index RUN_DIR): images have no 2D-3D tracks"
                ),
            }
            if args.images {
                let toml = db.meta("config_toml")?.unwrap_or_default();
                let cart = config::Config::from_toml_str(&toml, "run_meta.config_toml")
                    .context("the run's configuration")?;
                let n = images::export(
                    &args.run_dir,
                    &frames,
                    fusion::camera::DecodeParams::configured(&cart.camera),
                    args.quality,
                    &args.out,
                )?;
                println!("{n} images -> {out}/s*/");
            }
        }
    }
    Ok(ExitCode::SUCCESS)
}
