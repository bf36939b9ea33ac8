//! SE(2): planar rigid motions (`Pose2`) and points (`Point2`), written once for the smoother.
//!
//! Conventions are GTSAM's, so Jacobians and errors compare one to one with it:
//! - a pose is `(x, y, theta)`: the translation of the body in the world and its heading, CCW
//!   from the world's +x;
//! - tangent vectors are ordered `(x, y, theta)` (translation first);
//! - Jacobians are taken with respect to a *right* perturbation on the manifold:
//!   `f(p ⊕ ξ) = f(p) ⊞ H ξ + O(|ξ|²)` with `p ⊕ ξ = p · Exp(ξ)`.

use nalgebra::{Matrix2, Matrix3, Vector2, Vector3};

/// A point in the plane (a landmark, a marker centre), metres.
pub type Point2 = Vector2<f64>;

/// Below this angle (rad) the closed forms of Exp/Log divide by nearly zero; their Taylor
/// series are used instead, exact to well below f64 precision there (next term ~ θ⁶).
const SMALL_ANGLE_RAD: f64 = 1e-4;

pub use hal::frames::wrap_angle;

/// A planar pose: a rotation by `theta` followed by a translation `(x, y)`, as a map from the
/// pose's own frame into the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose2 {
    /// Translation along the world's x, metres.
    pub x: f64,
    /// Translation along the world's y, metres.
    pub y: f64,
    /// Heading, radians, kept in (-π, π].
    pub theta: f64,
}

impl Default for Pose2 {
    fn default() -> Self {
        Self::identity()
    }
}

impl Pose2 {
    /// A pose from its coordinates; the angle is wrapped into (-π, π].
    pub fn new(x: f64, y: f64, theta: f64) -> Self {
        Self {
            x,
            y,
            theta: wrap_angle(theta),
        }
    }

    /// The plain pose in E the hardware models take ([`hal::frames::PlanarPose`]).
    pub fn planar(&self) -> hal::frames::PlanarPose {
        hal::frames::PlanarPose {
            x_m: self.x,
            y_m: self.y,
            yaw_rad: self.theta,
        }
    }

    /// The identity motion.
    pub fn identity() -> Self {
        Self {
            x: 0.0,
            y: 0.0,
            theta: 0.0,
        }
    }

    /// The translation as a point.
    pub fn translation(&self) -> Point2 {
        Point2::new(self.x, self.y)
    }

    /// The rotation matrix R(theta).
    pub fn rotation(&self) -> Matrix2<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix2::new(c, -s, s, c)
    }

    /// `self · other`: first `other` in `self`'s frame, then `self`.
    pub fn compose(&self, other: &Pose2) -> Pose2 {
        let t = self.translation() + self.rotation() * other.translation();
        Pose2::new(t.x, t.y, self.theta + other.theta)
    }

    /// `self · other` with Jacobians with respect to `self` and `other`:
    /// `H1 = Ad(other⁻¹)`, `H2 = I`.
    pub fn compose_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3<f64>, Matrix3<f64>) {
        (
            self.compose(other),
            other.inverse().adjoint(),
            Matrix3::identity(),
        )
    }

    /// The inverse motion.
    pub fn inverse(&self) -> Pose2 {
        let t = -(self.rotation().transpose() * self.translation());
        Pose2::new(t.x, t.y, -self.theta)
    }

    /// `self⁻¹ · other`: `other` seen from `self` (what odometry measures between two poses).
    pub fn between(&self, other: &Pose2) -> Pose2 {
        let rt = self.rotation().transpose();
        let t = rt * (other.translation() - self.translation());
        Pose2::new(t.x, t.y, other.theta - self.theta)
    }

    /// `self⁻¹ · other` with Jacobians: `H1 = -Ad(between⁻¹)`, `H2 = I`.
    pub fn between_with_jacobians(&self, other: &Pose2) -> (Pose2, Matrix3<f64>, Matrix3<f64>) {
        let b = self.between(other);
        (b, -b.inverse().adjoint(), Matrix3::identity())
    }

    /// The adjoint map `Ad(p)`, which carries a tangent vector at `p` to the identity:
    /// `p · Exp(ξ) = Exp(Ad(p) ξ) · p`.
    pub fn adjoint(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, -s, self.y, s, c, -self.x, 0.0, 0.0, 1.0)
    }

    /// A point given in this pose's frame, in the world frame: `R p + t`.
    pub fn transform_from(&self, p: &Point2) -> Point2 {
        self.rotation() * p + self.translation()
    }

    /// `R p + t` with Jacobians with respect to the pose (2x3) and the point (2x2).
    pub fn transform_from_with_jacobians(
        &self,
        p: &Point2,
    ) -> (Point2, nalgebra::Matrix2x3<f64>, Matrix2<f64>) {
        let r = self.rotation();
        let q = self.transform_from(p);
        let d_rot = r * Vector2::new(-p.y, p.x);
        let h1 =
            nalgebra::Matrix2x3::new(r[(0, 0)], r[(0, 1)], d_rot.x, r[(1, 0)], r[(1, 1)], d_rot.y);
        (q, h1, r)
    }

    /// A world point in this pose's frame: `Rᵀ (p - t)`.
    pub fn transform_to(&self, p: &Point2) -> Point2 {
        self.rotation().transpose() * (p - self.translation())
    }

    /// `Rᵀ (p - t)` with Jacobians with respect to the pose (2x3) and the point (2x2).
    pub fn transform_to_with_jacobians(
        &self,
        p: &Point2,
    ) -> (Point2, nalgebra::Matrix2x3<f64>, Matrix2<f64>) {
        let rt = self.rotation().transpose();
        let q = rt * (p - self.translation());
        let h1 = nalgebra::Matrix2x3::new(-1.0, 0.0, q.y, 0.0, -1.0, -q.x);
        (q, h1, rt)
    }

    /// The exponential map from the tangent space at the identity, `(vx, vy, omega)`: the pose
    /// reached by moving with constant body twist for unit time (SE(2) proper, not the
    /// translation-then-rotation shortcut).
    pub fn exp(xi: &Vector3<f64>) -> Pose2 {
        let w = xi.z;
        let (a, b) = if w.abs() < SMALL_ANGLE_RAD {
            // sin(w)/w and (1 - cos w)/w by their series.
            let w2 = w * w;
            (1.0 - w2 / 6.0 + w2 * w2 / 120.0, w / 2.0 - w * w2 / 24.0)
        } else {
            (w.sin() / w, (1.0 - w.cos()) / w)
        };
        let x = a * xi.x - b * xi.y;
        let y = b * xi.x + a * xi.y;
        Pose2::new(x, y, w)
    }

    /// The logarithm map, inverse of [`Pose2::exp`] for |theta| < π.
    pub fn log(&self) -> Vector3<f64> {
        let w = self.theta;
        let half = w / 2.0;
        // V⁻¹ = [[a, w/2], [-w/2, a]] with a = (w/2) cot(w/2).
        let a = if w.abs() < SMALL_ANGLE_RAD {
            let w2 = w * w;
            1.0 - w2 / 12.0 - w2 * w2 / 720.0
        } else {
            half * half.cos() / half.sin()
        };
        Vector3::new(a * self.x + half * self.y, -half * self.x + a * self.y, w)
    }

    /// The manifold retraction used by the optimizers: `self · Exp(xi)`.
    pub fn retract(&self, xi: &Vector3<f64>) -> Pose2 {
        self.compose(&Pose2::exp(xi))
    }

    /// GTSAM's default Pose2 chart (the one its factor errors use): the coordinates
    /// `(x, y, theta)` of `self⁻¹ · other`. First-order equal to `Log(self⁻¹ · other)`.
    pub fn local_coordinates(&self, other: &Pose2) -> Vector3<f64> {
        let d = self.between(other);
        Vector3::new(d.x, d.y, d.theta)
    }

    /// Heading-rotated translation block used by the Jacobian of [`Pose2::local_coordinates`]
    /// with respect to its second argument: `d coords(e · Exp(ξ)) / dξ = diag(R(e), 1)`.
    pub(crate) fn chart_jacobian(&self) -> Matrix3<f64> {
        let (s, c) = self.theta.sin_cos();
        Matrix3::new(c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0)
    }

    /// Bearing (rad, CCW from this pose's +x axis) and range (m) to a world point.
    pub fn bearing_range(&self, p: &Point2) -> (f64, f64) {
        let q = self.transform_to(p);
        (q.y.atan2(q.x), q.norm())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const EPS: f64 = 1e-6;

    fn poses() -> Vec<Pose2> {
        vec![
            Pose2::new(1.0, 2.0, 0.3),
            Pose2::new(-3.5, 0.2, -2.9),
            Pose2::new(0.1, -0.4, 1e-7),
            Pose2::new(10.0, -7.0, 3.1),
        ]
    }

    fn tangent_diff(a: &Pose2, b: &Pose2) -> Vector3<f64> {
        Vector3::new(b.x - a.x, b.y - a.y, wrap_angle(b.theta - a.theta))
    }

    /// Numerical right-perturbation Jacobian of a pose-valued function, measured in the
    /// output's local chart.
    fn num_pose_jac(f: impl Fn(&Pose2) -> Pose2, p: &Pose2) -> Matrix3<f64> {
        let y0 = f(p);
        let mut h = Matrix3::zeros();
        for k in 0..3 {
            let mut d = Vector3::zeros();
            d[k] = EPS;
            let yp = f(&p.retract(&d));
            d[k] = -EPS;
            let ym = f(&p.retract(&d));
            let col = (y0.local_coordinates(&yp) - y0.local_coordinates(&ym)) / (2.0 * EPS);
            h.set_column(k, &col);
        }
        h
    }

    #[test]
    fn exp_log_round_trip_including_small_angles() {
        for xi in [
            Vector3::new(1.0, -2.0, 0.5),
            Vector3::new(0.3, 0.2, 1e-9),
            Vector3::new(-0.3, 0.2, 5e-5),
            Vector3::new(0.0, 0.0, -3.0),
            Vector3::new(2.0, 1.0, 1e-4),
        ] {
            let p = Pose2::exp(&xi);
            assert!((p.log() - xi).norm() < 1e-12, "{xi:?} -> {:?}", p.log());
        }
        // Exp of a pure rotation about the origin moves nothing; a quarter turn with unit
        // forward speed ends on the circle of radius 2/π.
        let q = Pose2::exp(&Vector3::new(1.0, 0.0, std::f64::consts::FRAC_PI_2));
        let r = 2.0 / std::f64::consts::PI;
        assert!((q.x - r).abs() < 1e-12 && (q.y - r).abs() < 1e-12);
    }

    #[test]
    fn group_identities() {
        for a in poses() {
            for b in poses() {
                let ab = a.compose(&b);
                assert!(tangent_diff(&a.between(&ab), &b).norm() < 1e-12);
                assert!(tangent_diff(&a.compose(&a.inverse()), &Pose2::identity()).norm() < 1e-12);
                let p = Point2::new(0.7, -1.3);
                assert!((a.transform_to(&a.transform_from(&p)) - p).norm() < 1e-12);
                assert!(
                    (ab.transform_from(&p) - a.transform_from(&b.transform_from(&p))).norm()
                        < 1e-12
                );
            }
        }
    }

    #[test]
    fn compose_and_between_jacobians_match_finite_differences() {
        for a in poses() {
            for b in poses() {
                let (_, h1, h2) = a.compose_with_jacobians(&b);
                assert!((h1 - num_pose_jac(|p| p.compose(&b), &a)).norm() < 1e-6);
                assert!((h2 - num_pose_jac(|p| a.compose(p), &b)).norm() < 1e-6);
                let (_, h1, h2) = a.between_with_jacobians(&b);
                assert!((h1 - num_pose_jac(|p| p.between(&b), &a)).norm() < 1e-6);
                assert!((h2 - num_pose_jac(|p| a.between(p), &b)).norm() < 1e-6);
            }
        }
    }

    #[test]
    fn point_transform_jacobians_match_finite_differences() {
        let pts = [Point2::new(0.7, -1.3), Point2::new(-4.0, 2.5)];
        for a in poses() {
            for p in pts {
                for (forward, (q, h1, h2)) in [
                    (true, a.transform_from_with_jacobians(&p)),
                    (false, a.transform_to_with_jacobians(&p)),
                ] {
                    let f = |pose: &Pose2, pt: &Point2| {
                        if forward {
                            pose.transform_from(pt)
                        } else {
                            pose.transform_to(pt)
                        }
                    };
                    assert!((q - f(&a, &p)).norm() < 1e-12);
                    for k in 0..3 {
                        let mut d = Vector3::zeros();
                        d[k] = EPS;
                        let plus = f(&a.retract(&d), &p);
                        d[k] = -EPS;
                        let minus = f(&a.retract(&d), &p);
                        let col = (plus - minus) / (2.0 * EPS);
                        assert!((h1.column(k) - col).norm() < 1e-6, "pose col {k}");
                    }
                    for k in 0..2 {
                        let mut d = Vector2::zeros();
                        d[k] = EPS;
                        let col = (f(&a, &(p + d)) - f(&a, &(p - d))) / (2.0 * EPS);
                        assert!((h2.column(k) - col).norm() < 1e-6, "point col {k}");
                    }
                }
            }
        }
    }

    #[test]
    fn wrap_angle_stays_in_half_open_interval() {
        let pi = std::f64::consts::PI;
        assert!((wrap_angle(3.0 * pi) - pi).abs() < 1e-12);
        assert!((wrap_angle(-pi) - pi).abs() < 1e-12);
        assert!((wrap_angle(0.25 - 4.0 * pi) - 0.25).abs() < 1e-12);
    }
}
