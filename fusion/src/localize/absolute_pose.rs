//! The pose stage of localization: a camera's pose in E from 2D-3D correspondences, or the
//! reason it cannot be trusted.
//!
//! COLMAP's estimator split (minimal solver, robust loop, refinement, each result with its
//! inlier set and statistics):
//!
//! 1. the pixels are undistorted through the query camera's lens, so the minimal solver sees
//!    a pinhole;
//! 2. PnP inside RANSAC: OpenCV 4.6's USAC (P3P minimal samples, MSAC scoring, inner local
//!    optimisation: LO-RANSAC, as COLMAP's estimator), seeded so a query localizes the same
//!    way every time. Measured on 300 correspondences (synthetic hallway, 30 trials each):
//!    MAGSAC++ scoring found the same consensus as MSAC but cost 2.3x at 40 % inliers, 6-7x
//!    at 8-13 % and 40x (2 s) on pure mismatches; OpenCV's classic RANSAC with P3P or AP3P
//!    returned one pose 1.6 m off in 20 at 40 % inliers, with SQPnP it cost 150 ms;
//! 3. Levenberg-Marquardt on the inliers' reprojection error in the *distorted* image with a
//!    Huber kernel (`refine`), then the inliers re-selected at the refined pose and
//!    refined again until the set stops changing (the local optimisation of LO-RANSAC);
//! 4. the covariance from the Gauss-Newton information, `C = s² (Jᵀ W J)⁻¹` with `s²` the a
//!    posteriori residual variance;
//! 5. the checks that make "localized" mean something: enough inliers, a large enough share
//!    of the correspondences, inliers spread over the image, a small enough covariance, and
//!    no rival pose (a second RANSAC on the first one's outliers) with comparable support
//!    somewhere else. Repeated structure (identical doors along a hallway) is the classic
//!    way indoor localization is confidently wrong; the rival search is what catches it.
//!
//! Marker corners are correspondences like any other: precise, but only four per marker, and
//! a marker whose corners disagree with the features' consensus is an outlier like a bad
//! match (a moved or misidentified marker must not pull the pose).

use nalgebra::{Isometry3, Matrix2, Matrix6, Translation3, UnitQuaternion, Vector3, Vector6};
use opencv::calib3d::{self, LocalOptimMethod, SamplingMethod, ScoreMethod, UsacParams};
use opencv::core::{Mat, Point2d, Point3d, Vector};
use opencv::prelude::*;

use super::refine::{self, Refined};
use crate::camera::Intrinsics;

/// RANSAC's confidence that no better consensus was missed: high because a missed consensus
/// is a lost query and P3P samples are cheap.
const RANSAC_CONFIDENCE: f64 = 0.9999;

/// RANSAC's iteration bounds. The count follows from the smallest inlier share worth
/// finding (`samples_needed`); the cap keeps a 1 % share from costing seconds.
const RANSAC_MIN_ITERATIONS: i32 = 100;
const RANSAC_MAX_ITERATIONS: i32 = 100_000;

/// USAC's random state: fixed, so the same query gives the same pose on every run.
const RANSAC_SEED: i32 = 0x5EED;

/// Rounds of refine-then-reselect; the inlier set settles in one or two.
const REFINE_ROUNDS: usize = 4;

/// The Huber kernel's width as a fraction of the inlier threshold: residuals past a third of
/// the way to the threshold start losing weight, well beyond the pixel noise of a good match.
const HUBER_FRACTION_OF_THRESHOLD: f64 = 1.0 / 3.0;

/// Points whose scatter is thinner than this share of its middle extent lie on one plane
/// (a wall's posters and signs stand out of it by millimetres).
const PLANAR_RATIO: f64 = 0.1;

/// A planar rival whose reprojection RMS is within this factor of the pose's fits as well
/// (pixel noise makes the two differ by tens of percent either way).
const PLANAR_RIVAL_RMS_RATIO: f64 = 1.5;

/// Fewest leave-one-group-out poses the jackknife covariance is formed from: with two, the
/// spread is one difference.
const JACKKNIFE_MIN_GROUPS: usize = 3;

/// One 2D-3D correspondence: a query pixel and the point in the building it shows.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Correspondence {
    /// Query image pixel, as detected (distorted), OpenCV convention: (0, 0) is the centre of
    /// the top-left pixel.
    pub pixel: [f64; 2],
    /// The point in the environment frame E, metres.
    pub point_e: [f64; 3],
    /// Where the 3D point comes from.
    pub origin: CorrespondenceOrigin,
}

/// Where a correspondence's 3D point comes from.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum CorrespondenceOrigin {
    /// A local feature matched to a keypoint of a database image (its index in the index).
    Feature {
        /// The database image the matched keypoint belongs to.
        image: u32,
    },
    /// A local feature matched in several database images that have no LIDAR point for it,
    /// its point triangulated from their rays ([`super::triangulation`]).
    Triangulated {
        /// The database image of its closest descriptor match.
        image: u32,
    },
    /// A corner of an ArUco marker whose corners' positions in E the index estimated.
    MarkerCorner {
        /// Marker id.
        marker: u32,
        /// Corner, OpenCV's order (0 top-left, clockwise as printed).
        corner: u8,
    },
}

/// The thresholds that gate "localized" (one place, COLMAP's options-struct style).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseOptions {
    /// Reprojection error below which a correspondence is an inlier, pixels. Default 6: the
    /// 3D points come from a LIDAR map (~1.5 cm noise, 7 px at 3 m for a phone) and the
    /// database geo-tags carry their own centimetres; a tighter gate splits one consistent
    /// support into a false "rival".
    pub reprojection_threshold_px: f64,
    /// Fewest inliers for a pose. Default 15: a chance consensus of mismatches (another
    /// building, a black image's noise) reaches 4-8.
    pub min_inliers: usize,
    /// Smallest share of the usable correspondences that must be inliers. Default 0.1.
    pub min_inlier_ratio: f64,
    /// Smallest minor-axis standard deviation of the inliers' (undistorted) pixels, as a
    /// fraction of the image diagonal. Default 0.01 (22 px on 1920x1080): below it the
    /// inliers lie along a line (a plane seen edge-on, collinear points) or in a patch, and the
    /// pose is ill-determined.
    pub min_image_spread: f64,
    /// Largest 1-sigma position uncertainty (the worst axis), metres. Default 0.1: the
    /// issue's bound for a localized phone is (10 cm, 1 deg), which a pose uncertain by more
    /// cannot claim. Measured: every correct pose of 80 phone queries had at most 6.8 cm; a
    /// wrong one (an identical fire sign 6 m away, 34 inliers) had 10.1 cm.
    pub max_sigma_position_m: f64,
    /// Largest 1-sigma rotation uncertainty (the worst axis), degrees. Default 2.
    pub max_sigma_rotation_deg: f64,
    /// A rival consensus (found among the first pose's outliers) with at least this share
    /// of the first's inliers, farther away than `max_sigma_position_m` or
    /// `max_sigma_rotation_deg`, makes the query ambiguous (if it passes `min_inliers` and
    /// `min_inlier_ratio` itself). Default 0.5.
    pub ambiguity_ratio: f64,
    /// Fewest sources (database images and markers) among the inliers. Default 3: the
    /// points of one source share its error (see `group_jackknife`), which only a
    /// comparison of three or more sources measures; with fewer the covariance could only
    /// be the independent-errors one, measured 5.5x too narrow on such a query.
    pub min_sources: usize,
}

impl Default for PoseOptions {
    fn default() -> Self {
        PoseOptions {
            reprojection_threshold_px: 6.0,
            min_inliers: 15,
            min_inlier_ratio: 0.1,
            min_image_spread: 0.01,
            max_sigma_position_m: 0.1,
            max_sigma_rotation_deg: 2.0,
            ambiguity_ratio: 0.5,
            min_sources: JACKKNIFE_MIN_GROUPS,
        }
    }
}

/// A camera pose the correspondences support, with its uncertainty.
#[derive(Debug, Clone, PartialEq)]
pub struct AbsolutePose {
    /// The camera in E (camera frame x right, y down, z forward): its translation is the
    /// optical centre in E.
    pub e_from_camera: Isometry3<f64>,
    /// 1-sigma covariance, order `[x, y, z, rx, ry, rz]`: the optical centre in E (m²) and a
    /// small rotation in E applied on the left of the camera's orientation
    /// (`R' = exp([rx ry rz]) R`, rad²).
    pub covariance: Matrix6<f64>,
    /// 1-sigma position uncertainty along its worst axis (square root of the largest
    /// eigenvalue of the position block), metres.
    pub sigma_position_m: f64,
    /// 1-sigma rotation uncertainty about its worst axis, degrees.
    pub sigma_rotation_deg: f64,
    /// Indices (into the correspondences given) of the inliers.
    pub inliers: Vec<usize>,
    /// Reprojection RMS of the inliers in the distorted image, pixels.
    pub reprojection_rms_px: f64,
}

/// Why no pose is reported: each a one-line reason for a person.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum PoseRejection {
    /// Not enough usable correspondences to even try.
    #[error(
        "too few correspondences: {usable} usable ({discarded} discarded as non-finite or \
         outside the lens model), need {required}"
    )]
    TooFewCorrespondences {
        /// Correspondences with finite values whose pixel undistorts.
        usable: usize,
        /// Correspondences dropped (NaN/infinite, or a pixel the lens cannot undistort).
        discarded: usize,
        /// The minimum (`PoseOptions::min_inliers`).
        required: usize,
    },
    /// The best consensus is too small, absolutely or as a share.
    #[error(
        "too few inliers: {inliers} of {usable} correspondences agree on a pose (need {required} \
         and {min_ratio_percent:.0} %)"
    )]
    TooFewInliers {
        /// Inliers of the best pose found (0 if RANSAC found none).
        inliers: usize,
        /// Usable correspondences.
        usable: usize,
        /// `PoseOptions::min_inliers`.
        required: usize,
        /// `PoseOptions::min_inlier_ratio`, percent.
        min_ratio_percent: f64,
    },
    /// Two well-supported poses disagree.
    #[error(
        "ambiguous: a second pose {separation_m:.2} m / {separation_deg:.1} deg away has \
         {rival_inliers} inliers against {inliers}"
    )]
    Ambiguous {
        /// Inliers of the best pose.
        inliers: usize,
        /// Inliers of the rival.
        rival_inliers: usize,
        /// Distance between the two optical centres, metres.
        separation_m: f64,
        /// Rotation between the two orientations, degrees.
        separation_deg: f64,
    },
    /// The correspondences' geometry cannot determine a pose.
    #[error(
        "degenerate geometry: the {points} points lie along a line or in a small image region \
         (minor spread {spread_px:.1} px, need {required_px:.1} px)"
    )]
    Degenerate {
        /// How many points were checked (the usable correspondences, or the inliers).
        points: usize,
        /// Minor-axis standard deviation of their undistorted pixels.
        spread_px: f64,
        /// The minimum (`PoseOptions::min_image_spread` times the image diagonal).
        required_px: f64,
    },
    /// The inliers come from too few database images and markers to measure the error they
    /// share.
    #[error(
        "too few sources: the {inliers} inliers come from {sources} database images or \
         markers (need {required}: fewer cannot show the error their points share)"
    )]
    FewSources {
        /// Inliers.
        inliers: usize,
        /// Database images and markers among them.
        sources: usize,
        /// `PoseOptions::min_sources`.
        required: usize,
    },
    /// A pose was found, but its covariance is too large to trust.
    #[error(
        "uncertain: 1-sigma {sigma_position_m:.3} m / {sigma_rotation_deg:.2} deg (limits \
         {max_position_m} m / {max_rotation_deg} deg) with {inliers} inliers"
    )]
    Uncertain {
        /// Worst-axis 1-sigma position, metres (infinite if the information is singular).
        sigma_position_m: f64,
        /// Worst-axis 1-sigma rotation, degrees.
        sigma_rotation_deg: f64,
        /// `PoseOptions::max_sigma_position_m`.
        max_position_m: f64,
        /// `PoseOptions::max_sigma_rotation_deg`.
        max_rotation_deg: f64,
        /// Inliers of the pose.
        inliers: usize,
    },
    /// The camera or the options cannot be used (non-finite or non-positive values).
    #[error("invalid input: {0}")]
    InvalidInput(String),
    /// OpenCV's solver failed.
    #[error("OpenCV {operation}: {message}")]
    Solver {
        /// The OpenCV operation.
        operation: &'static str,
        /// OpenCV's message.
        message: String,
    },
}

trait SolverContext<T> {
    fn cv(self, operation: &'static str) -> Result<T, PoseRejection>;
}

impl<T> SolverContext<T> for opencv::Result<T> {
    fn cv(self, operation: &'static str) -> Result<T, PoseRejection> {
        self.map_err(|e| PoseRejection::Solver {
            operation,
            message: e.message,
        })
    }
}

/// The correspondences in the form the solvers use, with the unusable ones dropped.
struct Problem {
    lens: Intrinsics,
    /// Index into the caller's slice of each usable correspondence.
    original: Vec<usize>,
    /// Distorted pixels (refinement's measurements).
    pixels: Vec<[f64; 2]>,
    /// Undistorted pixels through the same focal lengths (the minimal solver's input).
    undistorted: Vec<[f64; 2]>,
    points: Vec<[f64; 3]>,
    /// The source each correspondence shares its errors with: its database image (a
    /// feature's or a triangulated point's), or its marker.
    groups: Vec<u64>,
}

impl Problem {
    fn new(camera: &Intrinsics, correspondences: &[Correspondence]) -> Problem {
        let lens = *camera;
        let mut problem = Problem {
            lens,
            original: Vec::with_capacity(correspondences.len()),
            pixels: Vec::with_capacity(correspondences.len()),
            undistorted: Vec::with_capacity(correspondences.len()),
            points: Vec::with_capacity(correspondences.len()),
            groups: Vec::with_capacity(correspondences.len()),
        };
        for (i, c) in correspondences.iter().enumerate() {
            let finite = c.pixel.iter().chain(&c.point_e).all(|v| v.is_finite());
            let Some((x, y)) = finite
                .then(|| lens.undistort(c.pixel[0], c.pixel[1]))
                .flatten()
            else {
                continue;
            };
            problem.original.push(i);
            problem.pixels.push(c.pixel);
            problem
                .undistorted
                .push([lens.fx * x + lens.cx, lens.fy * y + lens.cy]);
            problem.points.push(c.point_e);
            problem.groups.push(match c.origin {
                CorrespondenceOrigin::Feature { image }
                | CorrespondenceOrigin::Triangulated { image } => u64::from(image),
                CorrespondenceOrigin::MarkerCorner { marker, .. } => (1 << 32) | u64::from(marker),
            });
        }
        problem
    }

    fn len(&self) -> usize {
        self.original.len()
    }

    /// Minor-axis standard deviation of the undistorted pixels of `subset`.
    fn spread_px(&self, subset: &[usize]) -> f64 {
        let n = subset.len() as f64;
        if subset.len() < 2 {
            return 0.0;
        }
        let mean = subset.iter().fold([0.0, 0.0], |m, &i| {
            [
                m[0] + self.undistorted[i][0] / n,
                m[1] + self.undistorted[i][1] / n,
            ]
        });
        let mut cov = Matrix2::zeros();
        for &i in subset {
            let d = nalgebra::Vector2::new(
                self.undistorted[i][0] - mean[0],
                self.undistorted[i][1] - mean[1],
            );
            cov += d * d.transpose() / n;
        }
        cov.symmetric_eigenvalues().min().max(0.0).sqrt()
    }

    /// `subset`'s points and undistorted pixels, and the camera matrix, as OpenCV's PnP
    /// solvers take them (no distortion: the pixels are undistorted).
    fn pnp_inputs(
        &self,
        subset: &[usize],
    ) -> Result<(Vector<Point3d>, Vector<Point2d>, Mat), PoseRejection> {
        let object = subset
            .iter()
            .map(|&i| {
                let p = self.points[i];
                Point3d::new(p[0], p[1], p[2])
            })
            .collect();
        let image = subset
            .iter()
            .map(|&i| Point2d::new(self.undistorted[i][0], self.undistorted[i][1]))
            .collect();
        let k = Mat::from_slice_2d(&self.lens.camera_matrix()).cv("Mat::from_slice_2d(K)")?;
        Ok((object, image, k))
    }

    /// The distinct sources (database images, markers) of `subset`, sorted.
    fn sources(&self, subset: &[usize]) -> Vec<u64> {
        let mut sources: Vec<u64> = subset.iter().map(|&i| self.groups[i]).collect();
        sources.sort_unstable();
        sources.dedup();
        sources
    }

    /// Indices of `candidates` whose reprojection error at `pose` is below `threshold_px`.
    fn inliers_of(
        &self,
        pose: &Isometry3<f64>,
        candidates: &[usize],
        threshold_px: f64,
    ) -> Vec<usize> {
        candidates
            .iter()
            .copied()
            .filter(|&i| {
                refine::residual(&self.lens, pose, self.pixels[i], self.points[i])
                    .is_some_and(|r| r.norm() < threshold_px)
            })
            .collect()
    }
}

/// Estimates the camera's pose in E from `correspondences` seen by `camera`, or says why it
/// is not sure.
pub fn estimate_absolute_pose(
    camera: &Intrinsics,
    correspondences: &[Correspondence],
    options: &PoseOptions,
) -> Result<AbsolutePose, PoseRejection> {
    check_inputs(camera, options)?;
    let problem = Problem::new(camera, correspondences);
    let usable = problem.len();
    let required = options.min_inliers.max(4);
    if usable < required {
        return Err(PoseRejection::TooFewCorrespondences {
            usable,
            discarded: correspondences.len() - usable,
            required,
        });
    }
    let diagonal = f64::from(camera.width).hypot(f64::from(camera.height));
    let required_spread_px = options.min_image_spread * diagonal;
    let all: Vec<usize> = (0..usable).collect();
    let spread_px = problem.spread_px(&all);
    if spread_px < required_spread_px {
        return Err(PoseRejection::Degenerate {
            points: usable,
            spread_px,
            required_px: required_spread_px,
        });
    }

    let threshold = options.reprojection_threshold_px;
    let too_few = |inliers: usize| PoseRejection::TooFewInliers {
        inliers,
        usable,
        required,
        min_ratio_percent: options.min_inlier_ratio * 100.0,
    };
    let min_ratio = options
        .min_inlier_ratio
        .max(required as f64 / usable as f64);
    let Some(start) = ransac(&problem, &all, threshold, min_ratio)? else {
        return Err(too_few(0));
    };
    let (refined, inliers) = refine_with_reselection(&problem, &start, &all, threshold);
    let enough = |n: usize| n >= required && n as f64 >= options.min_inlier_ratio * usable as f64;
    let Some(refined) = refined.filter(|_| enough(inliers.len())) else {
        return Err(too_few(inliers.len()));
    };

    let spread_px = problem.spread_px(&inliers);
    if spread_px < required_spread_px {
        return Err(PoseRejection::Degenerate {
            points: inliers.len(),
            spread_px,
            required_px: required_spread_px,
        });
    }

    let sources = problem.sources(&inliers);
    if sources.len() < options.min_sources {
        return Err(PoseRejection::FewSources {
            inliers: inliers.len(),
            sources: sources.len(),
            required: options.min_sources,
        });
    }

    let uncertain = |sigma_position_m: f64, sigma_rotation_deg: f64| PoseRejection::Uncertain {
        sigma_position_m,
        sigma_rotation_deg,
        max_position_m: options.max_sigma_position_m,
        max_rotation_deg: options.max_sigma_rotation_deg,
        inliers: inliers.len(),
    };
    let Some(analytic) = refined
        .information
        .try_inverse()
        .map(|inverse| inverse * refined.residual_variance)
        .filter(|c| c.iter().all(|v| v.is_finite()))
    else {
        return Err(uncertain(f64::INFINITY, f64::INFINITY));
    };
    let covariance = match group_jackknife(
        &problem,
        &refined.e_from_camera,
        &inliers,
        &sources,
        threshold,
    ) {
        Some(spread) => scaled_to_spread(&analytic, &spread),
        None => analytic,
    };
    let sigma_position_m = worst_axis_sigma(&covariance, 0);
    let sigma_rotation_deg = worst_axis_sigma(&covariance, 3).to_degrees();
    if !(sigma_position_m <= options.max_sigma_position_m
        && sigma_rotation_deg <= options.max_sigma_rotation_deg)
    {
        return Err(uncertain(sigma_position_m, sigma_rotation_deg));
    }

    if let Some(rival) = rival(&problem, &refined.e_from_camera, &inliers, options)? {
        return Err(rival);
    }
    if let Some(rival) = planar_rival(
        &problem,
        &refined.e_from_camera,
        &inliers,
        refined.rms_px,
        options,
    )? {
        return Err(rival);
    }

    Ok(AbsolutePose {
        e_from_camera: refined.e_from_camera,
        covariance,
        sigma_position_m,
        sigma_rotation_deg,
        inliers: inliers.iter().map(|&i| problem.original[i]).collect(),
        reprojection_rms_px: refined.rms_px,
    })
}

fn check_inputs(camera: &Intrinsics, options: &PoseOptions) -> Result<(), PoseRejection> {
    if !camera.is_usable() {
        return Err(PoseRejection::InvalidInput(format!(
            "camera intrinsics are not usable (fx {} fy {} cx {} cy {} size {}x{} distortion \
             {:?})",
            camera.fx,
            camera.fy,
            camera.cx,
            camera.cy,
            camera.width,
            camera.height,
            camera.distortion
        )));
    }
    let positive = [
        options.reprojection_threshold_px,
        options.max_sigma_position_m,
        options.max_sigma_rotation_deg,
    ];
    let fractions = [
        options.min_inlier_ratio,
        options.min_image_spread,
        options.ambiguity_ratio,
    ];
    if !positive.iter().all(|v| v.is_finite() && *v > 0.0)
        || !fractions.iter().all(|v| v.is_finite() && *v >= 0.0)
    {
        return Err(PoseRejection::InvalidInput(format!(
            "pose options out of range: {options:?}"
        )));
    }
    Ok(())
}

/// The covariance of the pose by the delete-a-group jackknife over the inliers' sources: the
/// pose refined with each database image's (or marker's) correspondences left out in turn,
/// `(G - 1) / G * sum (d_g - mean)(d_g - mean)^T` over the G poses' differences `d_g`
/// (centre, and rotation vector of `R_g R^T`) from the full one.
///
/// Why: the a posteriori covariance treats every correspondence's error as independent, but
/// the points of one database image share its geo-tag's error and the LIDAR map's local bias
/// there, so thirty inliers from two images carry far less than thirty independent
/// measurements. Measured on 40 phone queries of a 30 s run before this: the position error
/// was a median 2.1 and at most 7.6 times the reported 1-sigma. `None` with fewer than
/// [`JACKKNIFE_MIN_GROUPS`] leave-outs (too few to show a spread).
fn group_jackknife(
    problem: &Problem,
    pose: &Isometry3<f64>,
    inliers: &[usize],
    groups: &[u64],
    threshold_px: f64,
) -> Option<Matrix6<f64>> {
    if groups.len() < JACKKNIFE_MIN_GROUPS {
        return None;
    }
    let huber_px = threshold_px * HUBER_FRACTION_OF_THRESHOLD;
    let rotation = pose.rotation.to_rotation_matrix();
    let mut deltas = Vec::with_capacity(groups.len());
    for g in groups {
        let rest: Vec<usize> = inliers
            .iter()
            .copied()
            .filter(|&i| problem.groups[i] != *g)
            .collect();
        // A group without which the rest holds no pose (fewer than four points) gives no
        // leave-out; the others still show the spread.
        let Some(r) = refine::refine(
            &problem.lens,
            pose,
            &problem.pixels,
            &problem.points,
            &rest,
            huber_px,
        ) else {
            continue;
        };
        let dc = r.e_from_camera.translation.vector - pose.translation.vector;
        let dr = (r.e_from_camera.rotation.to_rotation_matrix() * rotation.inverse()).scaled_axis();
        deltas.push(Vector6::new(dc.x, dc.y, dc.z, dr.x, dr.y, dr.z));
    }
    if deltas.len() < JACKKNIFE_MIN_GROUPS {
        return None;
    }
    let g = deltas.len() as f64;
    let mean = deltas.iter().sum::<Vector6<f64>>() / g;
    let spread = deltas
        .iter()
        .map(|d| (d - mean) * (d - mean).transpose())
        .sum::<Matrix6<f64>>()
        * ((g - 1.0) / g);
    spread.iter().all(|v| v.is_finite()).then_some(spread)
}

/// `analytic` scaled up (never down) until neither its worst position axis nor its worst
/// rotation axis is below the jackknife's `spread`: the analytic covariance keeps its shape,
/// which the few leave-outs estimate poorly, and takes the scale the correlated errors show.
fn scaled_to_spread(analytic: &Matrix6<f64>, spread: &Matrix6<f64>) -> Matrix6<f64> {
    let ratio = |offset: usize| {
        let a = worst_axis_sigma(analytic, offset);
        let s = worst_axis_sigma(spread, offset);
        if a > 0.0 {
            (s / a).powi(2)
        } else {
            1.0
        }
    };
    analytic * ratio(0).max(ratio(3)).max(1.0)
}

/// Square root of the largest eigenvalue of the 3x3 block of `covariance` at `offset`.
fn worst_axis_sigma(covariance: &Matrix6<f64>, offset: usize) -> f64 {
    let block = covariance.fixed_view::<3, 3>(offset, offset).into_owned();
    let symmetric = (block + block.transpose()) * 0.5;
    symmetric.symmetric_eigenvalues().max().max(0.0).sqrt()
}

/// Refines `start` on its inliers among `candidates`, re-selects the inliers at the refined
/// pose, and repeats until the set is stable. Returns the last refinement (None if the set
/// became too small to refine) and its inlier set.
fn refine_with_reselection(
    problem: &Problem,
    start: &Isometry3<f64>,
    candidates: &[usize],
    threshold_px: f64,
) -> (Option<Refined>, Vec<usize>) {
    let huber_px = threshold_px * HUBER_FRACTION_OF_THRESHOLD;
    let mut inliers = problem.inliers_of(start, candidates, threshold_px);
    let mut pose = *start;
    let mut refined = None;
    for _ in 0..REFINE_ROUNDS {
        let Some(r) = refine::refine(
            &problem.lens,
            &pose,
            &problem.pixels,
            &problem.points,
            &inliers,
            huber_px,
        ) else {
            break;
        };
        pose = r.e_from_camera;
        refined = Some(r);
        let reselected = problem.inliers_of(&pose, candidates, threshold_px);
        if reselected == inliers {
            break;
        }
        inliers = reselected;
    }
    // The last refinement was on the previous set if the loop ran out: refine once more on
    // the final set so the covariance and the inliers describe the same thing.
    if let Some(r) = &refined {
        if problem.inliers_of(&r.e_from_camera, candidates, threshold_px) != inliers {
            refined = refine::refine(
                &problem.lens,
                &pose,
                &problem.pixels,
                &problem.points,
                &inliers,
                huber_px,
            );
        }
    }
    (refined, inliers)
}

/// A second consensus among the outliers of `pose`: `Some(Ambiguous)` if it is comparable in
/// support and farther away than the uncertainty the options accept.
fn rival(
    problem: &Problem,
    pose: &Isometry3<f64>,
    inliers: &[usize],
    options: &PoseOptions,
) -> Result<Option<PoseRejection>, PoseRejection> {
    // A rival counts when it is well supported: it would pass the inlier gates on its own
    // (which also bounds its search to no more samples than the first RANSAC's) and has a
    // comparable share of the first's support.
    let needed = options
        .min_inliers
        .max(4)
        .max((options.ambiguity_ratio * inliers.len() as f64).ceil() as usize)
        .max((options.min_inlier_ratio * problem.len() as f64).ceil() as usize);
    let mut is_inlier = vec![false; problem.len()];
    for &i in inliers {
        is_inlier[i] = true;
    }
    let outliers: Vec<usize> = (0..problem.len()).filter(|&i| !is_inlier[i]).collect();
    // Too few outliers to hold a comparable consensus: no second RANSAC needed.
    if outliers.len() < needed {
        return Ok(None);
    }
    let threshold = options.reprojection_threshold_px;
    let min_ratio = needed as f64 / outliers.len() as f64;
    let Some(start) = ransac(problem, &outliers, threshold, min_ratio)? else {
        return Ok(None);
    };
    let (refined, rival_inliers) = refine_with_reselection(problem, &start, &outliers, threshold);
    let rival_pose = refined.map_or(start, |r| r.e_from_camera);
    if rival_inliers.len() < needed {
        return Ok(None);
    }
    let separation_m = (rival_pose.translation.vector - pose.translation.vector).norm();
    let separation_deg = rival_pose.rotation.angle_to(&pose.rotation).to_degrees();
    if separation_m <= options.max_sigma_position_m
        && separation_deg <= options.max_sigma_rotation_deg
    {
        return Ok(None);
    }
    Ok(Some(PoseRejection::Ambiguous {
        inliers: inliers.len(),
        rival_inliers: rival_inliers.len(),
        separation_m,
        separation_deg,
    }))
}

/// The planar two-fold ambiguity: when the inliers' points lie on one plane, PnP has two
/// solutions (the plane tilted either way about the line of sight, Schweighofer and Pinz),
/// told apart only by perspective, which a plane small in the image barely shows. OpenCV's
/// IPPE gives both; each is refined on the inliers, and if the one farther from `pose` keeps
/// at least `ambiguity_ratio` of the inliers within the threshold at a reprojection RMS within
/// [`PLANAR_RIVAL_RMS_RATIO`] of the pose's, and lies farther than the accepted uncertainty,
/// the query is ambiguous. Seen on a phone photo of a sign and a poster on one wall: 39
/// inliers, a pose 2.2 m / 79 deg off with a 1-sigma of 4.6 cm / 1.5 deg.
fn planar_rival(
    problem: &Problem,
    pose: &Isometry3<f64>,
    inliers: &[usize],
    rms_px: f64,
    options: &PoseOptions,
) -> Result<Option<PoseRejection>, PoseRejection> {
    if !is_planar(problem, inliers) {
        return Ok(None);
    }
    let (object, image, k) = problem.pnp_inputs(inliers)?;
    let mut rvecs = Vector::<Mat>::new();
    let mut tvecs = Vector::<Mat>::new();
    let mut errors = Mat::default();
    calib3d::solve_pnp_generic(
        &object,
        &image,
        &k,
        &Mat::default(),
        &mut rvecs,
        &mut tvecs,
        false,
        calib3d::SolvePnPMethod::SOLVEPNP_IPPE,
        &opencv::core::no_array(),
        &opencv::core::no_array(),
        &mut errors,
    )
    .cv("solvePnPGeneric(IPPE)")?;
    let threshold = options.reprojection_threshold_px;
    let huber_px = threshold * HUBER_FRACTION_OF_THRESHOLD;
    let needed = (options.ambiguity_ratio * inliers.len() as f64).ceil() as usize;
    for (rvec, tvec) in rvecs.iter().zip(tvecs.iter()) {
        let Some(start) = pose_from_vectors(&rvec, &tvec)? else {
            continue;
        };
        let Some(r) = refine::refine(
            &problem.lens,
            &start,
            &problem.pixels,
            &problem.points,
            inliers,
            huber_px,
        ) else {
            continue;
        };
        let separation_m = (r.e_from_camera.translation.vector - pose.translation.vector).norm();
        let separation_deg = r
            .e_from_camera
            .rotation
            .angle_to(&pose.rotation)
            .to_degrees();
        if separation_m <= options.max_sigma_position_m
            && separation_deg <= options.max_sigma_rotation_deg
        {
            continue;
        }
        let support = problem
            .inliers_of(&r.e_from_camera, inliers, threshold)
            .len();
        if support >= needed.max(options.min_inliers) && r.rms_px <= PLANAR_RIVAL_RMS_RATIO * rms_px
        {
            return Ok(Some(PoseRejection::Ambiguous {
                inliers: inliers.len(),
                rival_inliers: support,
                separation_m,
                separation_deg,
            }));
        }
    }
    Ok(None)
}

/// Whether the points of `subset` lie on one plane: the smallest standard deviation of
/// their scatter below [`PLANAR_RATIO`] of the middle one.
fn is_planar(problem: &Problem, subset: &[usize]) -> bool {
    if subset.len() < 4 {
        return false;
    }
    let n = subset.len() as f64;
    let mean = subset.iter().fold(Vector3::zeros(), |m, &i| {
        m + Vector3::from(problem.points[i]) / n
    });
    let mut cov = nalgebra::Matrix3::zeros();
    for &i in subset {
        let d = Vector3::from(problem.points[i]) - mean;
        cov += d * d.transpose() / n;
    }
    let mut ev: Vec<f64> = cov
        .symmetric_eigenvalues()
        .iter()
        .map(|v| v.max(0.0).sqrt())
        .collect();
    ev.sort_by(|a, b| a.total_cmp(b));
    ev[0] < PLANAR_RATIO * ev[1]
}

/// PnP in USAC (MSAC scoring, inner local optimisation) on the undistorted pixels of
/// `subset`, with enough samples to find a consensus of `min_ratio` of them: the camera in E,
/// or `None` when no consensus was found.
fn ransac(
    problem: &Problem,
    subset: &[usize],
    threshold_px: f64,
    min_ratio: f64,
) -> Result<Option<Isometry3<f64>>, PoseRejection> {
    let (object, image, mut k) = problem.pnp_inputs(subset)?;
    let no_distortion = Mat::default();
    let mut rvec = Mat::default();
    let mut tvec = Mat::default();
    let mut inliers = Mat::default();
    let mut params = UsacParams::default().cv("UsacParams::default")?;
    params.confidence = RANSAC_CONFIDENCE;
    params.max_iterations = samples_needed(min_ratio);
    params.random_generator_state = RANSAC_SEED;
    params.threshold = threshold_px;
    params.sampler = SamplingMethod::SAMPLING_UNIFORM;
    params.score = ScoreMethod::SCORE_METHOD_MSAC;
    params.lo_method = LocalOptimMethod::LOCAL_OPTIM_INNER_LO;
    params.is_parallel = false;
    let found = calib3d::solve_pnp_ransac_1(
        &object,
        &image,
        &mut k,
        &no_distortion,
        &mut rvec,
        &mut tvec,
        &mut inliers,
        params,
    )
    .cv("solvePnPRansac(USAC)")?;
    if !found || rvec.total() != 3 || tvec.total() != 3 {
        return Ok(None);
    }
    pose_from_vectors(&rvec, &tvec)
}

/// The camera in E from OpenCV's `rvec`, `tvec` (camera from E: `X_c = R X + t`); `None`
/// when they are not finite.
fn pose_from_vectors(rvec: &Mat, tvec: &Mat) -> Result<Option<Isometry3<f64>>, PoseRejection> {
    if rvec.total() != 3 || tvec.total() != 3 {
        return Ok(None);
    }
    let read = |m: &Mat| -> Result<Vector3<f64>, PoseRejection> {
        let mut v = Vector3::zeros();
        for (i, x) in v.iter_mut().enumerate() {
            *x = *m.at::<f64>(i as i32).cv("Mat::at")?;
        }
        Ok(v)
    };
    let (r, t) = (read(rvec)?, read(tvec)?);
    if !(r.iter().chain(t.iter()).all(|v| v.is_finite())) {
        return Ok(None);
    }
    let camera_from_e =
        Isometry3::from_parts(Translation3::from(t), UnitQuaternion::from_scaled_axis(r));
    Ok(Some(camera_from_e.inverse()))
}

/// RANSAC samples that draw one all-inlier P3P sample with `RANSAC_CONFIDENCE` when a share
/// `ratio` of the correspondences are inliers: `ln(1 - p) / ln(1 - ratio³)`. Searching for
/// less than the options could accept would only cost time (a lost query costs the full
/// count: ~9 200 samples, ~50 ms, at the default 10 %).
fn samples_needed(ratio: f64) -> i32 {
    let ratio = ratio.clamp(0.01, 1.0);
    let all_inliers = ratio.powi(3);
    if all_inliers >= 1.0 {
        return RANSAC_MIN_ITERATIONS;
    }
    let n = ((1.0 - RANSAC_CONFIDENCE).ln() / (1.0 - all_inliers).ln()).ceil();
    (n as i32).clamp(RANSAC_MIN_ITERATIONS, RANSAC_MAX_ITERATIONS)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Rotation3, Vector6};
    use sim::rng::Rng;

    /// A phone: 1920x1080, ~65 deg horizontal field of view, mild distortion.
    fn phone() -> Intrinsics {
        Intrinsics {
            width: 1920,
            height: 1080,
            fx: 1500.0,
            fy: 1500.0,
            cx: 959.5,
            cy: 539.5,
            distortion: [0.06, -0.08, 0.0005, -0.0003, 0.02],
        }
    }

    fn lens(camera: &Intrinsics) -> Intrinsics {
        *camera
    }

    /// A hallway: 40 m long (x), 2.2 m wide (y), 3 m high (z); the camera anywhere in its
    /// middle stretch at phone height, heading within 60 deg of the hallway either way,
    /// pitch within 15 deg, a little roll.
    fn random_pose(rng: &mut Rng) -> Isometry3<f64> {
        let centre = Vector3::new(
            10.0 + 20.0 * rng.uniform(),
            -0.6 + 1.2 * rng.uniform(),
            1.0 + 0.9 * rng.uniform(),
        );
        let backwards = if rng.uniform() < 0.5 { 0.0 } else { 180.0 };
        let yaw = (backwards + 120.0 * rng.uniform() - 60.0).to_radians();
        let pitch = (30.0 * rng.uniform() - 15.0).to_radians();
        let roll = (10.0 * rng.uniform() - 5.0).to_radians();
        // Looking along +x with z up: camera x (right) = -y, y (down) = -z, z (forward) = +x.
        let base = Rotation3::from_matrix_unchecked(nalgebra::Matrix3::new(
            0.0, 0.0, 1.0, //
            -1.0, 0.0, 0.0, //
            0.0, -1.0, 0.0,
        ));
        let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw)
            * base
            * Rotation3::from_axis_angle(&Vector3::x_axis(), pitch)
            * Rotation3::from_axis_angle(&Vector3::z_axis(), roll);
        Isometry3::from_parts(
            Translation3::from(centre),
            UnitQuaternion::from_rotation_matrix(&r),
        )
    }

    /// Where the ray through pixel (u, v) from `pose` meets the hallway's walls, floor or
    /// ceiling.
    fn hit(lens: &Intrinsics, pose: &Isometry3<f64>, u: f64, v: f64) -> Option<[f64; 3]> {
        let ray_c = lens.ray(u, v)?;
        let d = pose.rotation * Vector3::from(ray_c);
        let o = pose.translation.vector;
        let bounds = [(0.0, 40.0), (-1.1, 1.1), (0.0, 3.0)];
        let t = (0..3)
            .filter(|&a| d[a].abs() > 1e-12)
            .map(|a| {
                let wall = if d[a] > 0.0 { bounds[a].1 } else { bounds[a].0 };
                (wall - o[a]) / d[a]
            })
            .fold(f64::INFINITY, f64::min);
        let p = o + d * t;
        Some([p.x, p.y, p.z])
    }

    fn random_pixel(rng: &mut Rng, camera: &Intrinsics) -> [f64; 2] {
        [
            10.0 + rng.uniform() * (f64::from(camera.width) - 20.0),
            10.0 + rng.uniform() * (f64::from(camera.height) - 20.0),
        ]
    }

    /// `n` correspondences of the hallway seen from `pose`, pixels with `noise_px` Gaussian
    /// noise per axis.
    fn inliers(
        rng: &mut Rng,
        camera: &Intrinsics,
        pose: &Isometry3<f64>,
        n: usize,
        noise_px: f64,
    ) -> Vec<Correspondence> {
        let lens = lens(camera);
        let mut out = Vec::with_capacity(n);
        while out.len() < n {
            let [u, v] = random_pixel(rng, camera);
            let Some(point_e) = hit(&lens, pose, u, v) else {
                continue;
            };
            out.push(Correspondence {
                pixel: [u + noise_px * rng.normal(), v + noise_px * rng.normal()],
                point_e,
                // Four database images (sources), so the pose stage can measure their
                // shared error.
                origin: CorrespondenceOrigin::Feature {
                    image: (out.len() % 4) as u32,
                },
            });
        }
        out
    }

    /// The database image the test mismatches claim to come from.
    const OUTLIER_IMAGE: u32 = 100;

    /// `n` mismatches: a random pixel paired with a point of the hallway somewhere else.
    fn outliers(rng: &mut Rng, camera: &Intrinsics, n: usize) -> Vec<Correspondence> {
        let elsewhere = random_pose(rng);
        let mut points = inliers(rng, camera, &elsewhere, n, 0.0);
        for c in &mut points {
            c.pixel = random_pixel(rng, camera);
            c.origin = CorrespondenceOrigin::Feature {
                image: OUTLIER_IMAGE,
            };
        }
        points
    }

    /// Inliers and outliers shuffled together.
    fn scene(
        rng: &mut Rng,
        camera: &Intrinsics,
        pose: &Isometry3<f64>,
        n_inliers: usize,
        n_outliers: usize,
    ) -> Vec<Correspondence> {
        let mut all = inliers(rng, camera, pose, n_inliers, 0.5);
        all.extend(outliers(rng, camera, n_outliers));
        for i in (1..all.len()).rev() {
            let j = (rng.next_u64() % (i as u64 + 1)) as usize;
            all.swap(i, j);
        }
        all
    }

    /// The pose error in the covariance's order: centre (m), then the left rotation in E.
    fn error(estimate: &Isometry3<f64>, truth: &Isometry3<f64>) -> Vector6<f64> {
        let dc = estimate.translation.vector - truth.translation.vector;
        let dr = (estimate.rotation * truth.rotation.inverse()).scaled_axis();
        Vector6::new(dc.x, dc.y, dc.z, dr.x, dr.y, dr.z)
    }

    /// A poster on a wall, small in the image: the planar two-fold ambiguity (the plane
    /// tilted one way or the other reprojects alike), which PnP resolves by noise alone.
    #[test]
    fn a_small_planar_patch_is_never_a_confident_wrong_pose() {
        let camera = phone();
        let options = PoseOptions::default();
        let mut rng = Rng::new(23);
        let (mut wrong, mut refused, trials) = (0, 0, 40);
        for _ in 0..trials {
            let truth = random_pose(&mut rng);
            // A 0.5 m poster 4-8 m ahead, tilted up to 25 deg from facing the camera.
            let depth = 4.0 + 4.0 * rng.uniform();
            let tilt = Rotation3::from_euler_angles(
                (50.0 * rng.uniform() - 25.0f64).to_radians(),
                (50.0 * rng.uniform() - 25.0f64).to_radians(),
                0.0,
            );
            let mut correspondences = Vec::new();
            while correspondences.len() < 40 {
                let local = Vector3::new(rng.uniform() - 0.5, rng.uniform() - 0.5, 0.0) * 0.5;
                let in_camera = tilt * local + Vector3::new(0.0, 0.0, depth);
                let Some([u, v]) = camera.project(in_camera.into()) else {
                    continue;
                };
                let p = truth.transform_point(&Point3::from(in_camera));
                correspondences.push(Correspondence {
                    pixel: [u + 1.5 * rng.normal(), v + 1.5 * rng.normal()],
                    point_e: [p.x, p.y, p.z],
                    origin: CorrespondenceOrigin::Feature {
                        image: (correspondences.len() % 4) as u32,
                    },
                });
            }
            match estimate_absolute_pose(&camera, &correspondences, &options) {
                Ok(pose) => {
                    let e = error(&pose.e_from_camera, &truth);
                    let (dp, da) = (
                        e.fixed_rows::<3>(0).norm(),
                        e.fixed_rows::<3>(3).norm().to_degrees(),
                    );
                    // Wrong: off by more than three sigmas and more than (25 cm, 2 deg).
                    if (dp > 3.0 * pose.sigma_position_m && dp > 0.25)
                        || (da > 3.0 * pose.sigma_rotation_deg && da > 2.0)
                    {
                        wrong += 1;
                    }
                }
                Err(_) => refused += 1,
            }
        }
        // Without the planar rival check: 3 of 40 wrong, one 3.6 m / 33 deg off (the
        // flipped plane) with a 1-sigma of 0.18 m / 1.7 deg.
        assert_eq!(
            wrong, 0,
            "{wrong} of {trials} confidently wrong ({refused} refused)"
        );
    }

    /// Five database images' worth of correspondences, each image's points moved by one
    /// common offset (its geo-tag's error, 5 mm per axis): errors the a posteriori covariance
    /// takes as independent and the group jackknife sees.
    #[test]
    fn errors_shared_within_a_database_image_widen_the_covariance_to_the_true_error() {
        let camera = phone();
        let options = PoseOptions::default();
        let mut rng = Rng::new(19);
        let (mut honest, mut honest_one_group, mut unsure, trials) = (0, 0, 0, 40);
        for trial in 0..trials {
            let truth = random_pose(&mut rng);
            let mut grouped = Vec::new();
            for image in 0..5u32 {
                let offset = Vector3::new(rng.normal(), rng.normal(), rng.normal()) * 0.005;
                for mut c in inliers(&mut rng, &camera, &truth, 40, 0.5) {
                    c.point_e = (Vector3::from(c.point_e) + offset).into();
                    c.origin = CorrespondenceOrigin::Feature { image };
                    grouped.push(c);
                }
            }
            let one_group: Vec<Correspondence> = grouped
                .iter()
                .map(|c| Correspondence {
                    origin: CorrespondenceOrigin::Feature { image: 0 },
                    ..*c
                })
                .collect();
            let one_source = PoseOptions {
                min_sources: 1,
                ..options
            };
            let (jk, analytic) = match (
                estimate_absolute_pose(&camera, &grouped, &options),
                estimate_absolute_pose(&camera, &one_group, &one_source),
            ) {
                (Ok(jk), Ok(analytic)) => (jk, analytic),
                // Saying it is unsure is honest too; not often, though (below).
                (
                    Err(PoseRejection::Uncertain { .. } | PoseRejection::FewSources { .. }),
                    Ok(_),
                ) => {
                    unsure += 1;
                    continue;
                }
                (a, b) => panic!("trial {trial}: {:?} / {:?}", a.err(), b.err()),
            };
            assert!(
                jk.sigma_position_m >= analytic.sigma_position_m,
                "trial {trial}: the jackknife narrowed the covariance"
            );
            let dp = error(&jk.e_from_camera, &truth).fixed_rows::<3>(0).norm();
            if dp <= 3.0 * jk.sigma_position_m {
                honest += 1;
            }
            if dp <= 3.0 * analytic.sigma_position_m {
                honest_one_group += 1;
            }
        }
        // Within three of its worst-axis sigmas in nearly every trial; the analytic
        // covariance alone (every point independent) is far too narrow for shared errors.
        assert!(unsure <= trials / 10, "{unsure} of {trials} uncertain");
        let localized = trials - unsure;
        assert!(
            honest >= localized * 9 / 10,
            "{honest} of {localized} within 3 sigma"
        );
        assert!(
            honest_one_group < trials / 2,
            "{honest_one_group} of {trials} within 3 analytic sigma: the test's shared error \
             is too small to show anything"
        );
    }

    #[test]
    fn hallway_poses_within_a_centimetre_and_a_tenth_of_a_degree_at_50_percent_outliers() {
        let camera = phone();
        let options = PoseOptions::default();
        let mut rng = Rng::new(14);
        for trial in 0..30 {
            let truth = random_pose(&mut rng);
            let correspondences = scene(&mut rng, &camera, &truth, 150, 150);
            let pose = estimate_absolute_pose(&camera, &correspondences, &options)
                .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            let e = error(&pose.e_from_camera, &truth);
            let dp = e.fixed_rows::<3>(0).norm();
            let da = e.fixed_rows::<3>(3).norm().to_degrees();
            assert!(dp < 0.01 && da < 0.1, "trial {trial}: {dp} m, {da} deg");
            // Every inlier found is one of the true ones (image 0), and nearly all of those.
            let true_found = pose
                .inliers
                .iter()
                .filter(|&&i| {
                    !matches!(
                        correspondences[i].origin,
                        CorrespondenceOrigin::Feature {
                            image: OUTLIER_IMAGE
                        }
                    )
                })
                .count();
            assert_eq!(
                true_found,
                pose.inliers.len(),
                "trial {trial}: an outlier kept"
            );
            assert!(
                pose.inliers.len() >= 145,
                "trial {trial}: {} inliers",
                pose.inliers.len()
            );
            assert!(
                (0.4..0.8).contains(&pose.reprojection_rms_px),
                "trial {trial}: rms {} px for 0.5 px noise per axis",
                pose.reprojection_rms_px
            );
            assert!(pose.sigma_position_m < 0.01 && pose.sigma_rotation_deg < 0.1);
        }
    }

    #[test]
    fn covariance_is_consistent_with_the_errors() {
        // The normalised error eᵀ C⁻¹ e of a consistent 6-dof covariance is χ²(6): mean 6,
        // variance 12. The mean of 50 independent trials has a standard deviation of
        // sqrt(12 / 50) = 0.49; the band is three of those either side (4.5..7.5), so a
        // covariance too optimistic or too pessimistic by ~25 % fails.
        let camera = phone();
        let options = PoseOptions::default();
        let mut rng = Rng::new(6);
        let trials = 50;
        let mut sum = 0.0;
        for trial in 0..trials {
            let truth = random_pose(&mut rng);
            let correspondences = scene(&mut rng, &camera, &truth, 100, 100);
            let pose = estimate_absolute_pose(&camera, &correspondences, &options)
                .unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            let e = error(&pose.e_from_camera, &truth);
            let information = pose
                .covariance
                .try_inverse()
                .expect("a positive covariance");
            sum += (e.transpose() * information * e)[(0, 0)];
        }
        let mean = sum / f64::from(trials);
        eprintln!("mean normalised pose error over {trials} trials: {mean:.2} (chi2(6) mean 6)");
        assert!(
            (4.5..7.5).contains(&mean),
            "mean normalised error {mean}, expected ~6"
        );
    }

    #[test]
    fn time_per_call_at_300_correspondences_and_40_percent_inliers() {
        // A measurement for BENCHMARKS.md (printed, not asserted: no timing thresholds).
        let camera = phone();
        let options = PoseOptions::default();
        let mut rng = Rng::new(300);
        let mut elapsed = std::time::Duration::ZERO;
        let calls = 20;
        for trial in 0..calls {
            let truth = random_pose(&mut rng);
            let correspondences = scene(&mut rng, &camera, &truth, 120, 180);
            let start = std::time::Instant::now();
            let pose = estimate_absolute_pose(&camera, &correspondences, &options);
            elapsed += start.elapsed();
            let pose = pose.unwrap_or_else(|e| panic!("trial {trial}: {e}"));
            let e = error(&pose.e_from_camera, &truth);
            assert!(e.fixed_rows::<3>(0).norm() < 0.01, "trial {trial}");
        }
        eprintln!(
            "estimate_absolute_pose, 300 correspondences at 40 % inliers: {:.2} ms per call",
            elapsed.as_secs_f64() * 1e3 / f64::from(calls)
        );
    }

    #[test]
    fn too_few_correspondences_are_rejected_before_trying() {
        let camera = phone();
        let mut rng = Rng::new(1);
        let truth = random_pose(&mut rng);
        let few = inliers(&mut rng, &camera, &truth, 10, 0.5);
        let result = estimate_absolute_pose(&camera, &few, &PoseOptions::default());
        assert!(
            matches!(
                result,
                Err(PoseRejection::TooFewCorrespondences {
                    usable: 10,
                    discarded: 0,
                    required: 15
                })
            ),
            "{result:?}"
        );
    }

    #[test]
    fn mismatches_only_are_too_few_inliers() {
        let camera = phone();
        let mut rng = Rng::new(2);
        for trial in 0..5 {
            let junk = outliers(&mut rng, &camera, 300);
            let result = estimate_absolute_pose(&camera, &junk, &PoseOptions::default());
            assert!(
                matches!(result, Err(PoseRejection::TooFewInliers { .. })),
                "trial {trial}: {result:?}"
            );
        }
    }

    #[test]
    fn a_plane_seen_edge_on_is_degenerate() {
        // Points on a plane through the optical centre image onto one line: the pose is free
        // to turn about it.
        let camera = phone();
        let lens = lens(&camera);
        let mut rng = Rng::new(3);
        let truth = random_pose(&mut rng);
        let plane: Vec<Correspondence> = (0..100)
            .map(|_| {
                let u = 10.0 + rng.uniform() * 1900.0;
                let (x, _) = lens.undistort(u, 539.5).expect("inside the image");
                let depth = 1.0 + 8.0 * rng.uniform();
                let p = truth.transform_point(&Point3::new(x * depth, 0.0, depth));
                let [pu, pv] = lens.project([x * depth, 0.0, depth]).expect("in front");
                Correspondence {
                    pixel: [pu + 0.5 * rng.normal(), pv + 0.5 * rng.normal()],
                    point_e: [p.x, p.y, p.z],
                    origin: CorrespondenceOrigin::Feature { image: 0 },
                }
            })
            .collect();
        let result = estimate_absolute_pose(&camera, &plane, &PoseOptions::default());
        assert!(
            matches!(result, Err(PoseRejection::Degenerate { .. })),
            "{result:?}"
        );
    }

    #[test]
    fn a_small_patch_of_the_image_is_degenerate() {
        let camera = phone();
        let mut rng = Rng::new(4);
        let truth = random_pose(&mut rng);
        let mut patch = inliers(&mut rng, &camera, &truth, 60, 0.5);
        let lens = lens(&camera);
        for c in &mut patch {
            let [u, v] = [900.0 + 30.0 * rng.uniform(), 500.0 + 30.0 * rng.uniform()];
            c.point_e = hit(&lens, &truth, u, v).expect("inside the hallway");
            c.pixel = [u, v];
        }
        let result = estimate_absolute_pose(&camera, &patch, &PoseOptions::default());
        assert!(
            matches!(result, Err(PoseRejection::Degenerate { .. })),
            "{result:?}"
        );
    }

    #[test]
    fn two_comparable_consensuses_far_apart_are_ambiguous() {
        // A repeated structure: part of the image matched to the right place, part to the
        // same-looking place 4 m down the hallway.
        let camera = phone();
        let mut rng = Rng::new(5);
        for trial in 0..5 {
            let truth = random_pose(&mut rng);
            let repeat = Isometry3::from_parts(
                Translation3::new(4.0, 0.0, 0.0) * truth.translation,
                truth.rotation,
            );
            let mut all = inliers(&mut rng, &camera, &truth, 80, 0.5);
            all.extend(inliers(&mut rng, &camera, &repeat, 60, 0.5));
            all.extend(outliers(&mut rng, &camera, 60));
            let result = estimate_absolute_pose(&camera, &all, &PoseOptions::default());
            assert!(
                matches!(result, Err(PoseRejection::Ambiguous { .. })),
                "trial {trial}: {result:?}"
            );
        }
    }

    #[test]
    fn a_weak_second_consensus_is_not_ambiguous() {
        let camera = phone();
        let mut rng = Rng::new(7);
        let truth = random_pose(&mut rng);
        let repeat = Isometry3::from_parts(
            Translation3::new(4.0, 0.0, 0.0) * truth.translation,
            truth.rotation,
        );
        let mut all = inliers(&mut rng, &camera, &truth, 120, 0.5);
        all.extend(inliers(&mut rng, &camera, &repeat, 25, 0.5));
        all.extend(outliers(&mut rng, &camera, 60));
        let pose = estimate_absolute_pose(&camera, &all, &PoseOptions::default())
            .expect("the strong consensus wins");
        assert!(error(&pose.e_from_camera, &truth).fixed_rows::<3>(0).norm() < 0.01);
    }

    #[test]
    fn marker_corners_join_the_consensus_only_when_they_agree() {
        let camera = phone();
        let lens = lens(&camera);
        let mut rng = Rng::new(8);
        let truth = random_pose(&mut rng);
        let mut all = scene(&mut rng, &camera, &truth, 60, 60);
        // Two markers in view: one where the index says, one whose corners in E are 0.5 m off
        // (moved since the run).
        for (marker, offset) in [(3u32, 0.0), (7u32, 0.5)] {
            let centre = [
                400.0 + 900.0 * f64::from(marker % 2),
                300.0 + 50.0 * f64::from(marker),
            ];
            for corner in 0..4u8 {
                let u = centre[0]
                    + if corner == 1 || corner == 2 {
                        40.0
                    } else {
                        -40.0
                    };
                let v = centre[1] + if corner >= 2 { 40.0 } else { -40.0 };
                let mut point_e = hit(&lens, &truth, u, v).expect("inside the hallway");
                point_e[0] += offset;
                all.push(Correspondence {
                    pixel: [u, v],
                    point_e,
                    origin: CorrespondenceOrigin::MarkerCorner { marker, corner },
                });
            }
        }
        let pose = estimate_absolute_pose(&camera, &all, &PoseOptions::default()).expect("pose");
        let markers_in = |id: u32| {
            pose.inliers
                .iter()
                .filter(|&&i| {
                    matches!(all[i].origin, CorrespondenceOrigin::MarkerCorner { marker, .. } if marker == id)
                })
                .count()
        };
        assert_eq!(markers_in(3), 4, "the marker where the index says is in");
        assert_eq!(markers_in(7), 0, "the moved marker is out");
    }

    #[test]
    fn non_finite_values_are_discarded_and_never_panic() {
        let camera = phone();
        let options = PoseOptions::default();
        assert!(matches!(
            estimate_absolute_pose(&camera, &[], &options),
            Err(PoseRejection::TooFewCorrespondences { usable: 0, .. })
        ));
        let mut rng = Rng::new(9);
        let truth = random_pose(&mut rng);
        let mut all = scene(&mut rng, &camera, &truth, 100, 50);
        let good = all.len();
        for k in 0..20 {
            let mut c = all[k];
            match k % 4 {
                0 => c.pixel[0] = f64::NAN,
                1 => c.point_e[2] = f64::INFINITY,
                2 => c.point_e = [f64::NAN; 3],
                _ => c.pixel = [1e30, -1e30],
            }
            all.push(c);
        }
        let pose = estimate_absolute_pose(&camera, &all, &options).expect("the finite ones");
        assert!(
            pose.inliers.iter().all(|&i| i < good),
            "a non-finite correspondence used"
        );
        let nan: Vec<Correspondence> = all[good..].to_vec();
        assert!(matches!(
            estimate_absolute_pose(&camera, &nan, &options),
            Err(PoseRejection::TooFewCorrespondences {
                usable: 0,
                discarded: 20,
                ..
            })
        ));
        let broken = Intrinsics {
            fx: f64::NAN,
            ..camera
        };
        let result = estimate_absolute_pose(&broken, &all, &options);
        assert!(
            matches!(result, Err(PoseRejection::InvalidInput(_))),
            "{result:?}"
        );
        let result = estimate_absolute_pose(
            &camera,
            &all,
            &PoseOptions {
                reprojection_threshold_px: f64::NAN,
                ..options
            },
        );
        assert!(
            matches!(result, Err(PoseRejection::InvalidInput(_))),
            "{result:?}"
        );
    }

    #[test]
    fn rejections_read_as_one_line() {
        let reasons = [
            PoseRejection::TooFewCorrespondences {
                usable: 3,
                discarded: 1,
                required: 15,
            },
            PoseRejection::TooFewInliers {
                inliers: 9,
                usable: 300,
                required: 15,
                min_ratio_percent: 10.0,
            },
            PoseRejection::Ambiguous {
                inliers: 80,
                rival_inliers: 60,
                separation_m: 4.0,
                separation_deg: 0.3,
            },
            PoseRejection::Degenerate {
                points: 50,
                spread_px: 3.0,
                required_px: 22.0,
            },
            PoseRejection::Uncertain {
                sigma_position_m: 0.4,
                sigma_rotation_deg: 3.0,
                max_position_m: 0.2,
                max_rotation_deg: 2.0,
                inliers: 20,
            },
        ];
        for r in reasons {
            let line = r.to_string();
            assert!(!line.contains('\n') && line.len() < 160, "{line}");
        }
    }
}
