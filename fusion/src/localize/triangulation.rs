//! A 3D point from the rays of several database images whose poses are known: the query-time
//! triangulation that gives a query keypoint a point when the LIDAR map gave none of the
//! database keypoints it matched.
//!
//! The HDL-64E sees little above its own height (+2 deg upper field of view), so the upper
//! walls, the posters and signs at eye level and the ceiling carry few LIDAR points, while the
//! phone looks at exactly those. A query keypoint matched (and verified) in two or more
//! database images names one physical point seen from each image's geo-tagged pose; the rays
//! meet there. This is how COLMAP builds a reference model from known poses (hloc's
//! `triangulation` step), done per query on the keypoints the query actually uses, so the
//! index stays one LIDAR-derived file and costs nothing more to build.
//!
//! The point is the least-squares meeting point of the rays (the midpoint method for two),
//! refined by Gauss-Newton on the reprojection error in every image; it is kept only when it
//! reprojects within `max_reprojection_px` in every view, lies in front of each at a sane
//! depth, and the rays meet at `min_angle_deg` or more: a narrow angle leaves depth
//! ill-determined (at 2 deg and 1 px, about 4 % of the depth), and only when its own
//! uncertainty (propagated from the keypoints' `keypoint_sigma_px`) is at most `max_sigma_m`.
//! A view that disagrees (a
//! mismatch in one of the images) is dropped and the rest retried, while two remain.

use nalgebra::{Isometry3, Matrix2x3, Matrix3, Point3, Vector2, Vector3};

/// One database image's observation of the point: its pose and pinhole camera, and the pixel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct View {
    /// `T_E_S` of the (rectified, pinhole) image.
    pub e_from_camera: Isometry3<f64>,
    /// Focal lengths and principal point, pixels.
    pub fx: f64,
    /// See `fx`.
    pub fy: f64,
    /// See `fx`.
    pub cx: f64,
    /// See `fx`.
    pub cy: f64,
    /// The keypoint's pixel.
    pub pixel: [f64; 2],
}

impl View {
    /// The observation at `pixel` of the image at `e_from_camera` with camera matrix `k`.
    pub fn new(e_from_camera: Isometry3<f64>, k: &[[f64; 3]; 3], pixel: [f64; 2]) -> View {
        View {
            e_from_camera,
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            pixel,
        }
    }
}

/// When a triangulated point is trusted.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TriangulationOptions {
    /// Largest reprojection error in any view, pixels of the database image.
    pub max_reprojection_px: f64,
    /// Smallest angle between two of the rays, degrees.
    pub min_angle_deg: f64,
    /// The point's depth in every view lies in this range, metres.
    pub min_depth_m: f64,
    /// See `min_depth_m`.
    pub max_depth_m: f64,
    /// Standard deviation of a keypoint's position, pixels (the triangulated point's
    /// uncertainty is propagated from it).
    pub keypoint_sigma_px: f64,
    /// Largest 1-sigma uncertainty of the point along its worst axis, metres: a far point
    /// seen over a short baseline meets the angle test yet is uncertain in depth by tens of
    /// centimetres.
    pub max_sigma_m: f64,
}

impl Default for TriangulationOptions {
    fn default() -> Self {
        TriangulationOptions {
            // The database keypoints are SIFT detections in rectified images: about half a
            // pixel; 2 px leaves room for the geo-tags' own centimetres and millidegrees.
            max_reprojection_px: 2.0,
            min_angle_deg: 2.0,
            min_depth_m: 0.3,
            max_depth_m: 30.0,
            keypoint_sigma_px: 0.5,
            // The LIDAR map's points are good to about a centimetre; a triangulated point
            // should be comparable (measured on the index test: with the angle test alone
            // the 95th percentile of the tracks' points was 11 cm off the true surfaces).
            max_sigma_m: 0.02,
        }
    }
}

/// The point in E the views agree on, or `None`.
pub fn triangulate(views: &[View], options: &TriangulationOptions) -> Option<[f64; 3]> {
    let mut views: Vec<View> = views.to_vec();
    while views.len() >= 2 {
        let (p, information) = refine(&views, meeting_point(&views)?)?;
        let errors: Vec<f64> = views
            .iter()
            .map(|v| reprojection_error(v, &p).unwrap_or(f64::INFINITY))
            .collect();
        let (worst, &worst_err) = errors
            .iter()
            .enumerate()
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        if worst_err <= options.max_reprojection_px {
            let sigma_m = information
                .try_inverse()
                .map(|c| {
                    c.symmetric_eigenvalues().max().max(0.0).sqrt() * options.keypoint_sigma_px
                })
                .unwrap_or(f64::INFINITY);
            return (sigma_m <= options.max_sigma_m && accept(&views, &p, options))
                .then(|| [p.x, p.y, p.z]);
        }
        views.swap_remove(worst);
    }
    None
}

/// Unit ray of `view`'s pixel in E, and the camera centre.
fn ray(view: &View) -> (Point3<f64>, Vector3<f64>) {
    let d = Vector3::new(
        (view.pixel[0] - view.cx) / view.fx,
        (view.pixel[1] - view.cy) / view.fy,
        1.0,
    );
    let centre = Point3::from(view.e_from_camera.translation.vector);
    (centre, (view.e_from_camera.rotation * d).normalize())
}

/// The point nearest all rays in the least-squares sense: `sum (I - d d^T) (X - C) = 0`.
fn meeting_point(views: &[View]) -> Option<Point3<f64>> {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for v in views {
        let (c, d) = ray(v);
        let m = Matrix3::identity() - d * d.transpose();
        a += m;
        b += m * c.coords;
    }
    // Parallel rays leave `a` singular (rank 2): no meeting point.
    let x = a.try_inverse()? * b;
    x.iter().all(|v| v.is_finite()).then(|| Point3::from(x))
}

/// The point in `view`'s camera frame and its pixel.
fn project(view: &View, p: &Point3<f64>) -> Option<(Vector3<f64>, Vector2<f64>)> {
    let q = view.e_from_camera.inverse_transform_point(p).coords;
    (q.z > 1e-6).then(|| {
        (
            q,
            Vector2::new(view.fx * q.x / q.z + view.cx, view.fy * q.y / q.z + view.cy),
        )
    })
}

fn reprojection_error(view: &View, p: &Point3<f64>) -> Option<f64> {
    let (_, uv) = project(view, p)?;
    Some((uv - Vector2::new(view.pixel[0], view.pixel[1])).norm())
}

/// Gauss-Newton on the summed squared reprojection errors (a 3x3 system a step), from the
/// rays' meeting point, which weighs far views' angular error by distance instead of pixels.
/// Returns the point and `J^T J` there (pixels² per metre²: its inverse times the keypoints'
/// variance is the point's covariance).
fn refine(views: &[View], mut p: Point3<f64>) -> Option<(Point3<f64>, Matrix3<f64>)> {
    let mut h = Matrix3::zeros();
    for _ in 0..5 {
        h = Matrix3::zeros();
        let mut g = Vector3::zeros();
        for v in views {
            let (q, uv) = project(v, &p)?;
            let r = uv - Vector2::new(v.pixel[0], v.pixel[1]);
            let iz = 1.0 / q.z;
            let dq = Matrix2x3::new(
                v.fx * iz,
                0.0,
                -v.fx * q.x * iz * iz,
                0.0,
                v.fy * iz,
                -v.fy * q.y * iz * iz,
            );
            // d q / d p = R_S_E.
            let j = dq
                * v.e_from_camera
                    .rotation
                    .inverse()
                    .to_rotation_matrix()
                    .matrix();
            h += j.transpose() * j;
            g += j.transpose() * r;
        }
        let step = h.try_inverse()? * g;
        p -= step;
        if step.norm() < 1e-7 {
            break;
        }
    }
    p.coords.iter().all(|v| v.is_finite()).then_some((p, h))
}

/// Depth in range in every view, and two rays at least `min_angle_deg` apart.
fn accept(views: &[View], p: &Point3<f64>, options: &TriangulationOptions) -> bool {
    let depth_ok = views.iter().all(|v| {
        project(v, p)
            .is_some_and(|(q, _)| (options.min_depth_m..=options.max_depth_m).contains(&q.z))
    });
    let directions: Vec<Vector3<f64>> = views
        .iter()
        .map(|v| (p - Point3::from(v.e_from_camera.translation.vector)).normalize())
        .collect();
    let min_cos = options.min_angle_deg.to_radians().cos();
    let wide = directions
        .iter()
        .enumerate()
        .any(|(i, a)| directions[i + 1..].iter().any(|b| a.dot(b) <= min_cos));
    depth_ok && wide
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera at `x` along E's x axis looking along +y (sensor z = E y), 800 px focal.
    fn camera_at(x: f64, yaw_deg: f64) -> Isometry3<f64> {
        // Sensor axes: x right = E x, y down = -E z, z forward = E y.
        let look = UnitQuaternion::from_matrix(&Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, //
            0.0, -1.0, 0.0,
        ));
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_deg.to_radians());
        Isometry3::from_parts(Translation3::new(x, 0.0, 1.5), yaw * look)
    }

    fn view_of(e_from_camera: Isometry3<f64>, p: &Point3<f64>, noise: [f64; 2]) -> View {
        let mut v = View {
            e_from_camera,
            fx: 800.0,
            fy: 800.0,
            cx: 400.0,
            cy: 300.0,
            pixel: [0.0, 0.0],
        };
        let (_, uv) = project(&v, p).expect("in front");
        v.pixel = [uv.x + noise[0], uv.y + noise[1]];
        v
    }

    #[test]
    fn three_views_meet_at_the_point_within_the_noise() {
        let p = Point3::new(0.7, 4.0, 2.1);
        let views = [
            view_of(camera_at(0.0, 0.0), &p, [0.3, -0.2]),
            view_of(camera_at(0.4, 3.0), &p, [-0.4, 0.1]),
            view_of(camera_at(0.9, -2.0), &p, [0.2, 0.4]),
        ];
        let x = triangulate(&views, &TriangulationOptions::default()).expect("triangulated");
        let err = (Point3::from(x) - p).norm();
        // 0.4 px at 800 px focal over a 0.9 m baseline at 4 m: a couple of centimetres.
        assert!(err < 0.03, "{err} m");
    }

    #[test]
    fn a_mismatched_view_is_dropped_and_the_rest_agree() {
        let p = Point3::new(-0.5, 3.0, 1.0);
        let elsewhere = Point3::new(0.5, 6.0, 2.0);
        let views = [
            view_of(camera_at(0.0, 0.0), &p, [0.0, 0.0]),
            view_of(camera_at(0.5, 0.0), &p, [0.0, 0.0]),
            view_of(camera_at(1.0, 0.0), &p, [0.0, 0.0]),
            view_of(camera_at(0.25, 0.0), &elsewhere, [0.0, 0.0]),
        ];
        let x = triangulate(&views, &TriangulationOptions::default()).expect("triangulated");
        assert!((Point3::from(x) - p).norm() < 1e-6);
    }

    #[test]
    fn two_views_that_disagree_give_nothing() {
        let views = [
            view_of(camera_at(0.0, 0.0), &Point3::new(0.0, 3.0, 1.5), [0.0, 0.0]),
            view_of(camera_at(0.5, 0.0), &Point3::new(0.0, 3.0, 1.0), [0.0, 0.0]),
        ];
        assert_eq!(triangulate(&views, &TriangulationOptions::default()), None);
    }

    #[test]
    fn a_narrow_baseline_gives_nothing() {
        // 5 cm apart, 6 m away: the rays meet at half a degree.
        let p = Point3::new(0.0, 6.0, 1.5);
        let views = [
            view_of(camera_at(0.0, 0.0), &p, [0.0, 0.0]),
            view_of(camera_at(0.05, 0.0), &p, [0.0, 0.0]),
        ];
        assert_eq!(triangulate(&views, &TriangulationOptions::default()), None);
    }

    #[test]
    fn a_point_behind_a_view_gives_nothing() {
        let p = Point3::new(0.0, 3.0, 1.5);
        let mut behind = view_of(camera_at(0.5, 0.0), &p, [0.0, 0.0]);
        // The same pixel from a camera turned around: its ray points away from p.
        behind.e_from_camera = camera_at(0.5, 180.0);
        let views = [view_of(camera_at(0.0, 0.0), &p, [0.0, 0.0]), behind];
        assert_eq!(triangulate(&views, &TriangulationOptions::default()), None);
    }
}
