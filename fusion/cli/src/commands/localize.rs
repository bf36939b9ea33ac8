//! `truthcart localize RUN_DIR IMAGE... --camera CAMERA [--json] [--out POSES.tum]`: every
//! image (or every image in a directory: a video's frames in one call) localized against the
//! run's index, with its pose and uncertainty, or the reason it is not.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use anyhow::Context;
use fusion::localize::{
    localize_image, LocalizationIndex, MatchOptions, PoseOptions, QueryMatcher, QueryOutcome,
    Verdict,
};
use fusion::markers::MarkerDetector;
use hal::record::RunDir;
use serde_json::json;

/// Image file endings a directory argument is searched for (what OpenCV's imgcodecs reads).
const IMAGE_EXTENSIONS: [&str; 6] = ["png", "jpg", "jpeg", "bmp", "tif", "tiff"];

/// `truthcart localize ...`
#[derive(Debug, clap::Args)]
pub struct LocalizeArgs {
    /// The run directory with its localization index (`truthcart index RUN_DIR`).
    run_dir: PathBuf,
    /// Query images, or directories of them (taken in name order).
    #[arg(required = true)]
    images: Vec<PathBuf>,
    /// The query camera's description: TOML (width height fx fy cx cy k1 k2 p1 p2 k3) or
    /// OpenCV FileStorage YAML/JSON (camera_matrix, distortion_coefficients, image_width,
    /// image_height).
    #[arg(long, value_name = "FILE")]
    camera: PathBuf,
    /// One JSON document on stdout: per image its pose, uncertainty, inliers, the database
    /// frames used, the top candidates and times, or the reason it is not localized.
    #[arg(long)]
    json: bool,
    /// Write the localized images' poses as TUM (`t x y z qx qy qz qw`, t = the image's index
    /// in the expanded list, the camera in E).
    #[arg(long, value_name = "POSES.tum")]
    out: Option<PathBuf>,
}

pub fn run(args: LocalizeArgs) -> anyhow::Result<ExitCode> {
    let description = config::camera_description::CameraDescription::load(&args.camera)?;
    let camera = rig::description_intrinsics(&description);
    let run = RunDir::new(&args.run_dir);
    let cfg = super::load_config(&run.run_toml())
        .with_context(|| format!("the run's configuration {}", run.run_toml().display()))?;
    let index = LocalizationIndex::open(&args.run_dir)?;
    let detector = MarkerDetector::new(cfg.markers.dictionary)?;
    let mut matcher = QueryMatcher::new(&index, MatchOptions::default(), Some(detector))?;
    let images = expand(&args.images)?;
    let options = PoseOptions::default();
    let mut outcomes = Vec::with_capacity(images.len());
    for path in &images {
        let outcome = localize_image(&mut matcher, path, &camera, &options);
        if !args.json {
            println!("{}", text_line(&outcome));
        }
        outcomes.push(outcome);
    }
    if args.json {
        let doc = json!({ "images": outcomes.iter().map(json_of).collect::<Vec<_>>() });
        println!("{}", serde_json::to_string_pretty(&doc)?);
    }
    if let Some(out) = &args.out {
        write_tum(out, &outcomes)?;
    }
    let localized = outcomes.iter().filter(|o| o.verdict.is_localized()).count();
    let unreadable = outcomes
        .iter()
        .filter(|o| matches!(o.verdict, Verdict::Unreadable(_)))
        .count();
    if !args.json {
        println!(
            "{localized} of {} images localized ({unreadable} unreadable)",
            outcomes.len()
        );
    }
    // Failing to localize is an answer; only a call where nothing could even be read fails.
    Ok(if unreadable == outcomes.len() {
        ExitCode::FAILURE
    } else {
        ExitCode::SUCCESS
    })
}

/// The image files the arguments name: files as given, directories' images in name order.
fn expand(args: &[PathBuf]) -> anyhow::Result<Vec<PathBuf>> {
    let mut images = Vec::new();
    for a in args {
        if a.is_dir() {
            let mut found: Vec<PathBuf> = std::fs::read_dir(a)
                .with_context(|| format!("{}", a.display()))?
                .filter_map(|e| e.ok().map(|e| e.path()))
                .filter(|p| is_image_name(p))
                .collect();
            found.sort();
            images.extend(found);
        } else {
            images.push(a.clone());
        }
    }
    Ok(images)
}

fn is_image_name(p: &Path) -> bool {
    p.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

fn text_line(o: &QueryOutcome) -> String {
    let name = o.image.display();
    match &o.verdict {
        Verdict::Unreadable(reason) => format!("{name}: unreadable: {reason}"),
        Verdict::NotLocalized(reason) => {
            format!("{name}: not localized ({:.2} s): {reason}", o.time_s)
        }
        Verdict::Localized { pose, frames } => {
            let t = pose.e_from_camera.translation.vector;
            format!(
                "{name}: x {:.3} y {:.3} z {:.3} m, sigma {:.3} m / {:.2} deg, {} inliers, {} \
                 database frames, {:.2} s",
                t.x,
                t.y,
                t.z,
                pose.sigma_position_m,
                pose.sigma_rotation_deg,
                pose.inliers.len(),
                frames.len(),
                o.time_s
            )
        }
    }
}

fn json_of(o: &QueryOutcome) -> serde_json::Value {
    let candidates: Vec<_> = o
        .candidates
        .iter()
        .map(|c| {
            json!({"frame_id": c.frame_id, "sensor": c.sensor, "score": c.score,
                   "matches": c.matches, "verified": c.verified, "with_points": c.with_points})
        })
        .collect();
    let times = json!({
        "features_s": o.match_times.features_s, "retrieval_s": o.match_times.retrieval_s,
        "matching_s": o.match_times.matching_s, "markers_s": o.match_times.markers_s,
        "pose_s": o.pose_s,
    });
    let image = o.image.display().to_string();
    match &o.verdict {
        Verdict::Unreadable(reason) | Verdict::NotLocalized(reason) => json!({
            "image": image, "localized": false, "reason": reason, "keypoints": o.keypoints,
            "correspondences": o.correspondences, "triangulated": o.triangulated,
            "candidates": candidates,
            "time_s": o.time_s, "times": times,
        }),
        Verdict::Localized { pose, frames } => {
            let t = pose.e_from_camera.translation.vector;
            let q = pose.e_from_camera.rotation;
            json!({
                "image": image, "localized": true,
                "pose": {"x": t.x, "y": t.y, "z": t.z, "qx": q.i, "qy": q.j, "qz": q.k, "qw": q.w},
                "sigma_position_m": pose.sigma_position_m,
                "sigma_rotation_deg": pose.sigma_rotation_deg,
                "inliers": pose.inliers.len(),
                "reprojection_rms_px": pose.reprojection_rms_px,
                "frames": frames.iter().map(|(f, s)| json!({"frame_id": f, "sensor": s})).collect::<Vec<_>>(),
                "markers": o.markers, "keypoints": o.keypoints,
                "correspondences": o.correspondences, "triangulated": o.triangulated,
            "candidates": candidates,
                "time_s": o.time_s, "times": times,
            })
        }
    }
}

fn write_tum(path: &Path, outcomes: &[QueryOutcome]) -> anyhow::Result<()> {
    let mut f = std::io::BufWriter::new(
        std::fs::File::create(path).with_context(|| format!("{}", path.display()))?,
    );
    for (i, o) in outcomes.iter().enumerate() {
        if let Verdict::Localized { pose, .. } = &o.verdict {
            let t = pose.e_from_camera.translation.vector;
            let q = pose.e_from_camera.rotation;
            writeln!(
                f,
                "{i} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
                t.x, t.y, t.z, q.i, q.j, q.k, q.w
            )?;
        }
    }
    f.flush().with_context(|| format!("{}", path.display()))?;
    Ok(())
}
