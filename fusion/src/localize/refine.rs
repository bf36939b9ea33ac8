//! Non-linear refinement of one camera pose on its 2D-3D inliers, and the information matrix
//! its covariance comes from.
//!
//! The residual is the reprojection error in the *distorted* image, where the detector
//! measured the pixels: undistorting first would stretch the noise unevenly towards the
//! corners and weight the points wrongly. The pose is the camera's in E, perturbed on the
//! left in E (`R' = exp(dθ) R`, `c' = c + dc`), so the Gauss-Newton information is directly
//! the information of the camera centre and orientation in the building's frame, the numbers
//! a user reads.
//!
//! Hand-written rather than with the workspace's `levenberg-marquardt` crate: that crate
//! works on a vector space, a pose lives on SE(3), and the robust weights must be re-evaluated
//! at every step (iteratively reweighted least squares); six parameters make the normal
//! equations a 6x6 solve.

use hal::intrinsics::Intrinsics;
use nalgebra::{
    Isometry3, Matrix2x3, Matrix3, Matrix6, Point3, Rotation3, Translation3, UnitQuaternion,
    Vector2, Vector3, Vector6,
};

/// Iteration cap of Levenberg-Marquardt: from a RANSAC start it converges in 3-6 steps.
const MAX_ITERATIONS: usize = 30;

/// A step this small (metres and radians) has converged: far below any pose error that
/// matters and above the rounding of the residuals.
const STEP_CONVERGED: f64 = 1e-10;

/// Points closer to the image plane than this (metres along the optical axis) are behind or
/// at the camera: they do not project and count as outliers.
const MIN_DEPTH_M: f64 = 1e-6;

/// Finite-difference step for the lens's distortion Jacobian, in normalised coordinates: the
/// plumb-bob model is a low-order polynomial, so central differences at this step equal the
/// analytic derivative to ~1e-9 and the model stays written once (`hal::intrinsics::Intrinsics`).
const DISTORTION_STEP: f64 = 1e-7;

/// The refined pose and what its covariance is made of.
#[derive(Debug, Clone)]
pub(crate) struct Refined {
    /// The camera in E (camera frame x right, y down, z forward).
    pub e_from_camera: Isometry3<f64>,
    /// `J^T W J` at the solution, parameters `[dc (3, m), dθ (3, rad)]` in E.
    pub information: Matrix6<f64>,
    /// A posteriori variance of one residual component, px²: `Σ w r² / (2n - 6)`.
    pub residual_variance: f64,
    /// Unweighted reprojection RMS over the refined set, px.
    pub rms_px: f64,
}

/// Reprojection error `project(point) - pixel` (px) of one correspondence, or `None` when the
/// point is behind the camera.
pub(crate) fn residual(
    lens: &Intrinsics,
    e_from_camera: &Isometry3<f64>,
    pixel: [f64; 2],
    point_e: [f64; 3],
) -> Option<Vector2<f64>> {
    let p = e_from_camera.inverse_transform_point(&Point3::from(point_e));
    if p.z < MIN_DEPTH_M {
        return None;
    }
    let [u, v] = lens.project([p.x, p.y, p.z])?;
    Some(Vector2::new(u - pixel[0], v - pixel[1]))
}

/// Residual and its 2x6 Jacobian with respect to `[dc, dθ]`.
fn residual_and_jacobian(
    lens: &Intrinsics,
    rotation: &Matrix3<f64>,
    centre: &Vector3<f64>,
    pixel: [f64; 2],
    point_e: [f64; 3],
) -> Option<(Vector2<f64>, nalgebra::Matrix2x6<f64>)> {
    let d = Vector3::from(point_e) - centre;
    let rt = rotation.transpose();
    let p = rt * d;
    if p.z < MIN_DEPTH_M {
        return None;
    }
    let (x, y) = (p.x / p.z, p.y / p.z);
    let [u, v] = lens.project([p.x, p.y, p.z])?;
    let r = Vector2::new(u - pixel[0], v - pixel[1]);
    let h = DISTORTION_STEP;
    let (ax, ay) = lens.distort(x + h, y);
    let (bx, by) = lens.distort(x - h, y);
    let (cx, cy) = lens.distort(x, y + h);
    let (dx, dy) = lens.distort(x, y - h);
    // d(pixel)/d(normalised): focal lengths times the distortion's Jacobian.
    let dist = nalgebra::Matrix2::new(
        lens.fx * (ax - bx) / (2.0 * h),
        lens.fx * (cx - dx) / (2.0 * h),
        lens.fy * (ay - by) / (2.0 * h),
        lens.fy * (cy - dy) / (2.0 * h),
    );
    let iz = 1.0 / p.z;
    let perspective = Matrix2x3::new(iz, 0.0, -x * iz, 0.0, iz, -y * iz);
    let dpix_dp = dist * perspective;
    // p = Rᵀ (X - c): dp/dc = -Rᵀ; with R' = exp(dθ) R, p' = Rᵀ exp(-dθ) d ≈ p + Rᵀ [d]x dθ.
    let dp_dc = -rt;
    let dp_dtheta = rt * d.cross_matrix();
    let mut j = nalgebra::Matrix2x6::zeros();
    j.fixed_view_mut::<2, 3>(0, 0).copy_from(&(dpix_dp * dp_dc));
    j.fixed_view_mut::<2, 3>(0, 3)
        .copy_from(&(dpix_dp * dp_dtheta));
    Some((r, j))
}

/// Huber weight of a residual of norm `r` px (`k` px the kernel's width): quadratic inside,
/// linear outside, so one badly placed inlier cannot drag the pose.
fn huber_weight(r: f64, k: f64) -> f64 {
    if r <= k {
        1.0
    } else {
        k / r
    }
}

/// Huber cost of a residual of norm `r`: `r²/2` inside `k`, `k r - k²/2` outside.
fn huber_cost(r: f64, k: f64) -> f64 {
    if r <= k {
        0.5 * r * r
    } else {
        k * r - 0.5 * k * k
    }
}

fn pose_of(rotation: &Matrix3<f64>, centre: &Vector3<f64>) -> Isometry3<f64> {
    Isometry3::from_parts(
        Translation3::from(*centre),
        UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*rotation)),
    )
}

/// Total Huber cost of `subset` at a pose; `None` if a point of the subset falls behind it.
fn cost(
    lens: &Intrinsics,
    pose: &Isometry3<f64>,
    pixels: &[[f64; 2]],
    points: &[[f64; 3]],
    subset: &[usize],
    huber_px: f64,
) -> Option<f64> {
    subset.iter().try_fold(0.0, |sum, &i| {
        residual(lens, pose, pixels[i], points[i]).map(|r| sum + huber_cost(r.norm(), huber_px))
    })
}

/// Refines `start` on the correspondences `subset` (indices into `pixels`/`points`) by
/// Levenberg-Marquardt with a Huber kernel `huber_px` wide. `None` when the subset is too
/// small to determine a pose (fewer than 4 points) or a point falls behind the start pose.
pub(crate) fn refine(
    lens: &Intrinsics,
    start: &Isometry3<f64>,
    pixels: &[[f64; 2]],
    points: &[[f64; 3]],
    subset: &[usize],
    huber_px: f64,
) -> Option<Refined> {
    if subset.len() < 4 {
        return None;
    }
    let mut rotation = *start.rotation.to_rotation_matrix().matrix();
    let mut centre = start.translation.vector;
    let mut current = cost(lens, start, pixels, points, subset, huber_px)?;
    let mut lambda = 1e-4;
    for _ in 0..MAX_ITERATIONS {
        let (h, g) = normal_equations(lens, &rotation, &centre, pixels, points, subset, huber_px)?;
        let mut damped = h;
        for k in 0..6 {
            damped[(k, k)] += lambda * h[(k, k)].max(1e-12);
        }
        let Some(step) = damped.cholesky().map(|c| c.solve(&(-g))) else {
            lambda *= 10.0;
            if lambda > 1e10 {
                break;
            }
            continue;
        };
        let dc = step.fixed_rows::<3>(0).into_owned();
        let dtheta = step.fixed_rows::<3>(3).into_owned();
        let candidate_rotation = *Rotation3::new(dtheta).matrix() * rotation;
        let candidate_centre = centre + dc;
        let candidate = pose_of(&candidate_rotation, &candidate_centre);
        match cost(lens, &candidate, pixels, points, subset, huber_px) {
            Some(c) if c <= current => {
                rotation = candidate_rotation;
                centre = candidate_centre;
                current = c;
                lambda = (lambda * 0.1).max(1e-12);
                if step.norm() < STEP_CONVERGED {
                    break;
                }
            }
            _ => {
                lambda *= 10.0;
                if lambda > 1e10 {
                    break;
                }
            }
        }
    }
    let (information, _) =
        normal_equations(lens, &rotation, &centre, pixels, points, subset, huber_px)?;
    let pose = pose_of(&rotation, &centre);
    let (mut weighted, mut plain) = (0.0, 0.0);
    for &i in subset {
        let r = residual(lens, &pose, pixels[i], points[i])?.norm();
        weighted += huber_weight(r, huber_px) * r * r;
        plain += r * r;
    }
    let dof = (2 * subset.len()).saturating_sub(6).max(1) as f64;
    Some(Refined {
        e_from_camera: pose,
        information,
        residual_variance: weighted / dof,
        rms_px: (plain / subset.len() as f64).sqrt(),
    })
}

/// `J^T W J` and `J^T W r` over `subset`, Huber weights at the current residuals.
fn normal_equations(
    lens: &Intrinsics,
    rotation: &Matrix3<f64>,
    centre: &Vector3<f64>,
    pixels: &[[f64; 2]],
    points: &[[f64; 3]],
    subset: &[usize],
    huber_px: f64,
) -> Option<(Matrix6<f64>, Vector6<f64>)> {
    let mut h = Matrix6::zeros();
    let mut g = Vector6::zeros();
    for &i in subset {
        let (r, j) = residual_and_jacobian(lens, rotation, centre, pixels[i], points[i])?;
        let w = huber_weight(r.norm(), huber_px);
        h += w * j.transpose() * j;
        g += w * j.transpose() * r;
    }
    Some((h, g))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Intrinsics {
        Intrinsics {
            width: 1920,
            height: 1080,
            fx: 1500.0,
            fy: 1502.0,
            cx: 961.0,
            cy: 539.0,
            distortion: [-0.08, 0.03, 0.0008, -0.0005, -0.004],
        }
    }

    #[test]
    fn jacobian_matches_finite_differences() {
        let l = lens();
        let rotation = *Rotation3::from_euler_angles(0.3, -0.2, 1.1).matrix();
        let centre = Vector3::new(1.0, -2.0, 1.4);
        let pose = pose_of(&rotation, &centre);
        let point = pose.transform_point(&Point3::new(0.4, -0.3, 3.0));
        let x = [point.x, point.y, point.z];
        let (r0, j) =
            residual_and_jacobian(&l, &rotation, &centre, [900.0, 500.0], x).expect("in front");
        let h = 1e-6;
        for k in 0..6 {
            let mut d = Vector6::zeros();
            d[k] = h;
            let rot = *Rotation3::new(d.fixed_rows::<3>(3).into_owned()).matrix() * rotation;
            let c = centre + d.fixed_rows::<3>(0);
            let r = residual(&l, &pose_of(&rot, &c), [900.0, 500.0], x).expect("in front");
            let numeric = (r - r0) / h;
            for row in 0..2 {
                let scale = j[(row, k)].abs().max(1.0);
                assert!(
                    (numeric[row] - j[(row, k)]).abs() < 1e-3 * scale,
                    "d r{row} / d p{k}: analytic {} numeric {}",
                    j[(row, k)],
                    numeric[row]
                );
            }
        }
    }

    #[test]
    fn refinement_recovers_a_perturbed_pose_exactly_without_noise() {
        let l = lens();
        let truth = pose_of(
            Rotation3::from_euler_angles(-1.5, 0.1, 0.4).matrix(),
            &Vector3::new(3.0, 1.0, 1.5),
        );
        let mut pixels = Vec::new();
        let mut points = Vec::new();
        for i in 0..40 {
            let u = 100.0 + (i * 437 % 1700) as f64;
            let v = 80.0 + (i * 211 % 900) as f64;
            let (x, y) = l.undistort(u, v).expect("inside the image");
            let depth = 2.0 + (i % 7) as f64;
            let p = truth.transform_point(&Point3::new(x * depth, y * depth, depth));
            pixels.push([u, v]);
            points.push([p.x, p.y, p.z]);
        }
        let subset: Vec<usize> = (0..pixels.len()).collect();
        let start = Isometry3::from_parts(
            Translation3::from(truth.translation.vector + Vector3::new(0.05, -0.03, 0.02)),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.02, 0.015)) * truth.rotation,
        );
        let refined = refine(&l, &start, &pixels, &points, &subset, 2.0).expect("refines");
        let dp = (refined.e_from_camera.translation.vector - truth.translation.vector).norm();
        let da = refined.e_from_camera.rotation.angle_to(&truth.rotation);
        assert!(dp < 1e-7 && da < 1e-8, "position {dp} m, angle {da} rad");
        assert!(refined.rms_px < 1e-5, "rms {} px", refined.rms_px);
    }

    #[test]
    fn huber_is_continuous_at_its_knee() {
        let k = 2.0;
        assert!((huber_cost(k - 1e-9, k) - huber_cost(k + 1e-9, k)).abs() < 1e-8);
        assert_eq!(huber_weight(1.0, k), 1.0);
        assert!((huber_weight(4.0, k) - 0.5).abs() < 1e-12);
    }
}
