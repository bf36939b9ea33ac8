//! One query image through the whole chain: read it, match it against the index (retrieval,
//! matching, markers: [`QueryMatcher`]), estimate its pose ([`estimate_absolute_pose`]), and
//! say what came out: a pose with its uncertainty and the database frames behind it, or the
//! one-line reason it is not localized. A bad image is an outcome, never an error: a person
//! localizing a video's frames wants every frame's verdict, not the first failure.

use std::path::{Path, PathBuf};
use std::time::Instant;

use opencv::imgcodecs;
use opencv::prelude::*;

use super::absolute_pose::{estimate_absolute_pose, AbsolutePose, PoseOptions};
use super::matching::{CandidateMatch, MatchTimes, QueryMatcher};
use super::CorrespondenceOrigin;
use crate::camera::Intrinsics;

/// What became of one query image.
#[derive(Debug, Clone)]
pub struct QueryOutcome {
    /// The image file.
    pub image: PathBuf,
    /// The pose, or why there is none.
    pub verdict: Verdict,
    /// Keypoints found in the query (0 when it was not read).
    pub keypoints: usize,
    /// The retrieved database images with their match counts, best first (for debugging).
    pub candidates: Vec<CandidateMatch>,
    /// 2D-3D correspondences handed to the pose stage.
    pub correspondences: usize,
    /// Of which with a point triangulated from the database images (no LIDAR point).
    pub triangulated: usize,
    /// Markers detected in the query.
    pub markers: Vec<u32>,
    /// Time per matching stage.
    pub match_times: MatchTimes,
    /// Time of the pose stage, seconds.
    pub pose_s: f64,
    /// Wall time of the whole query, reading the file included, seconds.
    pub time_s: f64,
}

/// The verdict on one query.
#[derive(Debug, Clone)]
pub enum Verdict {
    /// The image could not be read as an image (missing, corrupt, not an image).
    Unreadable(String),
    /// The image was read but is not localized, with the reason.
    NotLocalized(String),
    /// Localized.
    Localized {
        /// The camera's pose in E with its covariance and inliers (boxed: a 6x6 covariance
        /// is large beside a reason string).
        pose: Box<AbsolutePose>,
        /// The database frames `(frame_id, sensor)` whose features are among the inliers.
        frames: Vec<(u64, u8)>,
    },
}

impl Verdict {
    /// Whether the query has a pose.
    pub fn is_localized(&self) -> bool {
        matches!(self, Verdict::Localized { .. })
    }
}

/// Reads `path` (any format OpenCV's imgcodecs decodes) and localizes it as seen by `camera`.
pub fn localize_image(
    matcher: &mut QueryMatcher<'_>,
    path: &Path,
    camera: &Intrinsics,
    options: &PoseOptions,
) -> QueryOutcome {
    let t0 = Instant::now();
    let mut outcome = QueryOutcome {
        image: path.to_path_buf(),
        verdict: Verdict::NotLocalized(String::new()),
        keypoints: 0,
        candidates: Vec::new(),
        correspondences: 0,
        triangulated: 0,
        markers: Vec::new(),
        match_times: MatchTimes::default(),
        pose_s: 0.0,
        time_s: 0.0,
    };
    outcome.verdict = match read_image(path) {
        Err(reason) => Verdict::Unreadable(reason),
        Ok(image) => judge(matcher, &image, camera, options, &mut outcome),
    };
    outcome.time_s = t0.elapsed().as_secs_f64();
    outcome
}

fn judge(
    matcher: &mut QueryMatcher<'_>,
    image: &Mat,
    camera: &Intrinsics,
    options: &PoseOptions,
    outcome: &mut QueryOutcome,
) -> Verdict {
    let matches = match matcher.match_image(image, camera) {
        Ok(m) => m,
        Err(e) => return Verdict::NotLocalized(e.to_string()),
    };
    outcome.keypoints = matches.keypoints;
    outcome.candidates = matches.candidates.clone();
    outcome.correspondences = matches.correspondences.len();
    outcome.triangulated = matches.triangulated;
    outcome.markers = matches.markers.clone();
    outcome.match_times = matches.times;
    if matches.keypoints == 0 && matches.markers.is_empty() {
        return Verdict::NotLocalized(
            "no features in the image (black, blank or out of focus)".to_string(),
        );
    }
    if matches.correspondences.is_empty() {
        return Verdict::NotLocalized(format!(
            "no database image shares verified features with it ({} keypoints, {} candidates \
             tried): not a place this run saw",
            matches.keypoints,
            matches.candidates.len()
        ));
    }
    let t = Instant::now();
    let result = estimate_absolute_pose(camera, &matches.correspondences, options);
    outcome.pose_s = t.elapsed().as_secs_f64();
    match result {
        Err(rejection) => Verdict::NotLocalized(rejection.to_string()),
        Ok(pose) => {
            let index = matcher.index();
            let mut frames: Vec<(u64, u8)> = pose
                .inliers
                .iter()
                .filter_map(|&i| match matches.correspondences[i].origin {
                    CorrespondenceOrigin::Feature { image }
                    | CorrespondenceOrigin::Triangulated { image } => index
                        .images()
                        .get(image as usize)
                        .map(|im| (im.frame_id, im.sensor)),
                    CorrespondenceOrigin::MarkerCorner { .. } => None,
                })
                .collect();
            frames.sort_unstable();
            frames.dedup();
            Verdict::Localized {
                pose: Box::new(pose),
                frames,
            }
        }
    }
}

/// The image as 8-bit BGR, or a one-line reason.
fn read_image(path: &Path) -> Result<Mat, String> {
    if !path.is_file() {
        return Err(format!("{}: no such file", path.display()));
    }
    let name = path
        .to_str()
        .ok_or_else(|| format!("{}: the path is not UTF-8", path.display()))?;
    let image = imgcodecs::imread(name, imgcodecs::IMREAD_COLOR)
        .map_err(|e| format!("{}: {e}", path.display()))?;
    if image.empty() {
        return Err(format!(
            "{}: not an image OpenCV can decode (corrupt or another format)",
            path.display()
        ));
    }
    Ok(image)
}
