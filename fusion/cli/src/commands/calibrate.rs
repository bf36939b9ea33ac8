//! `truthcart calibrate`: fitting the models the cart's measurements go through.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::{bail, Context};
use clap::{ArgGroup, Args, Subcommand};
use config::ArucoDictionary;
use fusion::calibrate::intrinsics::{self, BoardSpec};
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
    /// The camera head's mount on the cart, measured from a recorded run: x, y and yaw from
    /// every marker sighting against the LIDAR trajectory and the survey, roll and pitch from
    /// the markers' vertical edges, height from their surveyed heights.
    Extrinsics(super::calibrate_run::ExtrinsicsArgs),
    /// Camera intrinsics from photos of a calibration board: pinhole focal lengths, principal
    /// point and OpenCV's k1 k2 p1 p2 k3 distortion, each with its standard deviation
    /// (OpenCV's calibrateCameraExtended), the RMS reprojection error overall and per image,
    /// and the images rejected with the reason.
    ///
    /// Chessboard corners are found with findChessboardCorners and refined with cornerSubPix
    /// in a window of half the smallest square side in pixels (3 to 11 px half-size); ChArUco
    /// corners with the aruco module's detectMarkers and interpolateCornersCharuco.
    Intrinsics(IntrinsicsArgs),
}

/// `truthcart calibrate intrinsics`
#[derive(Debug, Args)]
pub struct IntrinsicsArgs {
    /// Directory of board photos (png, jpg, jpeg, bmp, tif, tiff; read in file-name order, all
    /// the same size).
    #[arg(long)]
    images: PathBuf,
    /// The board: `chessboard:COLSxROWS:SQUARE_M` where COLSxROWS counts the INNER corners
    /// (OpenCV's patternSize: a board of 10 x 7 squares is 9x6), or
    /// `charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT` where COLSxROWS counts the SQUARES (OpenCV's
    /// CharucoBoard squaresX x squaresY) and DICT is the markers' dictionary (4x4_50 ...
    /// 7x7_1000, aruco_original). Sides in metres (they scale the poses only, not the
    /// intrinsics).
    #[arg(long)]
    board: BoardSpec,
    /// Write the calibrated camera as a camera description file (TOML; what `truthcart
    /// localize --camera` and `truthcart sim photos --camera` read).
    #[arg(long, value_name = "FILE")]
    camera_out: Option<PathBuf>,
    /// Print `{"images_used","rms_px","fx","fy","cx","cy","k1","k2","p1","p2","k3",
    /// "sigma":{"fx",..},"width","height","board","images":[..],"per_image_rms_px":[..],
    /// "rejected":[{"image","reason"}]}` instead of the table.
    #[arg(long)]
    json: bool,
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
        CalibrateCommand::Intrinsics(args) => intrinsics(args),
    }
}

fn intrinsics(args: IntrinsicsArgs) -> anyhow::Result<ExitCode> {
    let calibration = intrinsics::calibrate_images(&args.images, &args.board)?;
    let mut out = std::io::stdout().lock();
    if args.json {
        serde_json::to_writer(&mut out, &intrinsics::report::json_report(&calibration))?;
        writeln!(out)?;
    } else {
        out.write_all(intrinsics::report::table(&calibration).as_bytes())?;
    }
    out.flush()?;
    if let Some(path) = &args.camera_out {
        let camera = rig::intrinsics_description(&calibration.lens);
        camera.validate().map_err(|e| {
            anyhow::anyhow!("the calibrated camera is not a valid description: {e}")
        })?;
        std::fs::write(path, camera.to_toml())
            .with_context(|| format!("writing {}", path.display()))?;
        eprintln!("wrote {}", path.display());
    }
    Ok(ExitCode::SUCCESS)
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
