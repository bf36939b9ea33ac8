//! `truthcart calibrate`: fitting the models the cart's measurements go through.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{ArgGroup, Args, Subcommand};
use config::ArucoDictionary;
use fusion::calibrate::{self, report, Calibration, Model, RangeSample};

/// `truthcart calibrate ...`
#[derive(Debug, Subcommand)]
pub enum CalibrateCommand {
    /// Thesis experiment 1: fit poly1-3, exp1-2, power1-2 and rat12 (MATLAB's names;
    /// distance = f(area)) to marker areas at known distances and rank them by MATLAB's RMSE,
    /// sqrt(SSE / (n - k)).
    Range(RangeArgs),
    /// The camera's exposure delay beyond the bus transfer, measured from a recorded run:
    /// the ceiling sensor's image rotation against the LIDAR's yaw (the cart must turn).
    TimeOffset(super::calibrate_run::TimeOffsetArgs),
    /// The camera head's mount on the cart (x, y, yaw), measured from a recorded run: marker
    /// keyframes against the LIDAR trajectory and the survey.
    Extrinsics(super::calibrate_run::ExtrinsicsArgs),
}

/// `truthcart calibrate range`
#[derive(Debug, Args)]
#[command(group(ArgGroup::new("source").required(true).args(["input", "images"])))]
pub struct RangeArgs {
    /// CSV of pairs: header `distance_m,area_px`, one pair a line.
    #[arg(long)]
    input: Option<PathBuf>,
    /// Directory with marker images and `images.csv` (`image,distance_m`), as `truthcart sim
    /// marker-range` writes: the marker is detected in each image and its area used.
    #[arg(long)]
    images: Option<PathBuf>,
    /// Dictionary of the marker in `--images`: 4x4_50 ... 7x7_1000 or aruco_original (the
    /// names of the configuration's markers.dictionary).
    #[arg(long, default_value_t = ArucoDictionary::default(), requires = "images")]
    dictionary: ArucoDictionary,
    /// Marker id to measure in `--images` (default: the only marker in each image).
    #[arg(long, requires = "images")]
    id: Option<u32>,
    /// Held-out pairs (`distance_m,area_px` CSV) to check the best model on: fits a Gaussian
    /// (mu, sigma) to its residuals, predicted - true.
    #[arg(long)]
    verify: Option<PathBuf>,
    /// Print `{"n":..,"models":[{"name":..,"coefficients":[..],"sse":..,"rmse":..}],
    /// "best":..}` instead of the table.
    #[arg(long)]
    json: bool,
    /// Print the `[markers]` TOML of the fitted rat12 model (the configuration's area model;
    /// with mu_m/sigma_m when --verify is given) instead of the table.
    #[arg(long, conflicts_with = "json")]
    write_config: bool,
}

/// Runs a `truthcart calibrate` subcommand.
pub fn run(cmd: CalibrateCommand) -> anyhow::Result<ExitCode> {
    match cmd {
        CalibrateCommand::Range(args) => range(args),
        CalibrateCommand::TimeOffset(args) => super::calibrate_run::time_offset(args),
        CalibrateCommand::Extrinsics(args) => super::calibrate_run::extrinsics(args),
    }
}

fn range(args: RangeArgs) -> anyhow::Result<ExitCode> {
    let samples = load_samples(&args)?;
    if samples.is_empty() {
        bail!("no calibration pairs to fit");
    }
    let calibration = Calibration::fit_all(&samples);
    for e in &calibration.not_fitted {
        log::warn!("{e}");
    }
    let Some(best) = calibration.best() else {
        bail!(
            "no model could be ranked with {} pairs: RMSE needs more pairs than coefficients ({})",
            samples.len(),
            calibration
                .not_fitted
                .iter()
                .map(|e| e.to_string())
                .collect::<Vec<_>>()
                .join("; ")
        );
    };
    let held_out = args
        .verify
        .as_deref()
        .map(calibrate::read_range_csv)
        .transpose()?;
    let verification = match (&held_out, args.verify.as_deref()) {
        (Some(pairs), Some(path)) => Some(
            calibrate::verify(best, pairs)
                .with_context(|| format!("--verify {}: no pairs", path.display()))?,
        ),
        _ => None,
    };
    let mut out = std::io::stdout().lock();
    if args.write_config {
        let rat12_verification = match (&held_out, calibration.get(Model::Rat12)) {
            (Some(pairs), Some(rat12)) => calibrate::verify(rat12, pairs),
            _ => None,
        };
        let Some(toml) = report::markers_toml(&calibration, rat12_verification.as_ref()) else {
            bail!(
                "rat12, the configuration's range model, could not be fitted: {}",
                calibration
                    .not_fitted
                    .iter()
                    .find(|e| e.model() == Some(Model::Rat12))
                    .map_or_else(|| "no reason given".to_string(), |e| e.to_string())
            );
        };
        out.write_all(toml.as_bytes())?;
    } else if args.json {
        serde_json::to_writer(
            &mut out,
            &report::json_report(&calibration, verification.as_ref()),
        )?;
        writeln!(out)?;
    } else {
        out.write_all(report::table(&calibration, verification.as_ref()).as_bytes())?;
    }
    out.flush()?;
    Ok(ExitCode::SUCCESS)
}

fn load_samples(args: &RangeArgs) -> anyhow::Result<Vec<RangeSample>> {
    if let Some(path) = &args.input {
        return Ok(calibrate::read_range_csv(path)?);
    }
    let Some(dir) = args.images.as_deref() else {
        bail!("one of --input or --images is required");
    };
    from_images(dir, args.dictionary, args.id)
}

fn from_images(
    dir: &Path,
    dictionary: ArucoDictionary,
    id: Option<u32>,
) -> anyhow::Result<Vec<RangeSample>> {
    let measured = calibrate::samples_from_images(dir, dictionary, id)?;
    for s in &measured.skipped {
        eprintln!(
            "skipped {} ({} m): {}",
            s.image.display(),
            s.distance_m,
            s.reason
        );
    }
    eprintln!(
        "{}: marker measured in {} of {} images",
        dir.display(),
        measured.samples.len(),
        measured.samples.len() + measured.skipped.len()
    );
    Ok(measured.samples)
}
