//! Variables, values and factors of the planar SLAM graph.
//!
//! As in GTSAM, a factor is its measurement, its keys, a noise model and an error function
//! with analytic Jacobians; the optimizers only ever see whitened residuals and whitened
//! Jacobian blocks ([`Linearized`]).

use std::collections::HashMap;

use nalgebra::{Matrix2x3, Matrix3, Vector3};

use super::noise::NoiseModel;
use super::se2::{wrap_angle, Point2, Pose2};

/// A variable's name: a pose `x_i` (one per LIDAR scan) or a landmark `l_j` (one per marker ID).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Key {
    /// Platform pose `x_i`: in a run, `i` numbers the scan poses from 0 (in a graph file,
    /// the file's pose id).
    Pose(u64),
    /// Landmark `l_j`: in a run, `j` is the ArUco marker's dictionary ID (in a graph file,
    /// the file's landmark id).
    Landmark(u64),
}

impl Key {
    /// Tangent-space dimension of the variable this key names.
    pub fn dim(&self) -> usize {
        match self {
            Key::Pose(_) => 3,
            Key::Landmark(_) => 2,
        }
    }
}

impl std::fmt::Display for Key {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Key::Pose(i) => write!(f, "x{i}"),
            Key::Landmark(j) => write!(f, "l{j}"),
        }
    }
}

/// One variable's value.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value {
    /// The value of a [`Key::Pose`]: the platform pose in the world (environment) frame.
    Pose(Pose2),
    /// The value of a [`Key::Landmark`]: the marker centre in the world frame, metres.
    Point(Point2),
}

impl Value {
    /// Tangent-space dimension.
    pub fn dim(&self) -> usize {
        match self {
            Value::Pose(_) => 3,
            Value::Point(_) => 2,
        }
    }

    /// `self ⊕ delta` (poses: `p · Exp(delta)`, points: `p + delta`); `delta` has `dim()` entries.
    pub fn retract(&self, delta: &[f64]) -> Value {
        match self {
            Value::Pose(p) => Value::Pose(p.retract(&Vector3::new(delta[0], delta[1], delta[2]))),
            Value::Point(p) => Value::Point(p + Point2::new(delta[0], delta[1])),
        }
    }

    fn matches(&self, key: &Key) -> bool {
        matches!(
            (self, key),
            (Value::Pose(_), Key::Pose(_)) | (Value::Point(_), Key::Landmark(_))
        )
    }
}

/// A keyed store of variable values, in insertion order (which the optimizers use as their
/// natural variable order).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Values {
    keys: Vec<Key>,
    values: Vec<Value>,
    index: HashMap<Key, usize>,
}

impl Values {
    /// An empty store.
    pub fn new() -> Self {
        Self::default()
    }

    /// Inserts or replaces a value. Panics if the value's type does not match the key's.
    pub fn insert(&mut self, key: Key, value: Value) {
        assert!(value.matches(&key), "value type does not match key {key}");
        match self.index.get(&key) {
            Some(&i) => self.values[i] = value,
            None => {
                self.index.insert(key, self.keys.len());
                self.keys.push(key);
                self.values.push(value);
            }
        }
    }

    /// Inserts a pose `x_id`.
    pub fn insert_pose(&mut self, id: u64, pose: Pose2) {
        self.insert(Key::Pose(id), Value::Pose(pose));
    }

    /// Inserts a landmark `l_id`.
    pub fn insert_point(&mut self, id: u64, point: Point2) {
        self.insert(Key::Landmark(id), Value::Point(point));
    }

    /// The value of a key.
    pub fn get(&self, key: &Key) -> Option<&Value> {
        self.index.get(key).map(|&i| &self.values[i])
    }

    /// The pose `x_id`.
    pub fn pose(&self, id: u64) -> Option<Pose2> {
        match self.get(&Key::Pose(id)) {
            Some(Value::Pose(p)) => Some(*p),
            _ => None,
        }
    }

    /// The landmark `l_id`.
    pub fn point(&self, id: u64) -> Option<Point2> {
        match self.get(&Key::Landmark(id)) {
            Some(Value::Point(p)) => Some(*p),
            _ => None,
        }
    }

    /// Whether the key has a value.
    pub fn contains(&self, key: &Key) -> bool {
        self.index.contains_key(key)
    }

    /// The position of a key in insertion order.
    pub fn position(&self, key: &Key) -> Option<usize> {
        self.index.get(key).copied()
    }

    /// Number of variables.
    pub fn len(&self) -> usize {
        self.keys.len()
    }

    /// Whether there are no variables.
    pub fn is_empty(&self) -> bool {
        self.keys.is_empty()
    }

    /// Keys in insertion order.
    pub fn keys(&self) -> &[Key] {
        &self.keys
    }

    /// (key, value) pairs in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = (&Key, &Value)> {
        self.keys.iter().zip(self.values.iter())
    }

    /// Values in insertion order.
    pub(crate) fn values_slice(&self) -> &[Value] {
        &self.values
    }

    /// Replaces the value at an insertion position (same type).
    pub(crate) fn set_at(&mut self, i: usize, v: Value) {
        self.values[i] = v;
    }

    /// Number of pose variables.
    pub fn num_poses(&self) -> usize {
        self.keys
            .iter()
            .filter(|k| matches!(k, Key::Pose(_)))
            .count()
    }

    /// Number of landmark variables.
    pub fn num_landmarks(&self) -> usize {
        self.len() - self.num_poses()
    }
}

/// What a factor measures.
#[derive(Debug, Clone, PartialEq)]
pub enum Measurement {
    /// A prior on a pose (start pose, or a surveyed pose).
    PriorPose2(Pose2),
    /// A prior on a landmark (its surveyed position).
    PriorPoint2(Point2),
    /// The motion from the first pose to the second, in the first pose's frame (odometry).
    BetweenPose2(Pose2),
    /// Bearing (rad, in the pose frame, CCW from its +x) and range (m) from a pose to a landmark.
    BearingRange {
        /// Bearing, radians, in the pose frame, CCW from its +x.
        bearing: f64,
        /// Range, metres.
        range: f64,
    },
    /// A landmark's position in the pose's frame (g2o's EDGE_SE2_XY).
    PosePoint(Point2),
}

/// A factor: a measurement of one or two variables with its noise model.
#[derive(Debug, Clone, PartialEq)]
pub struct Factor {
    keys: [Key; 2],
    arity: usize,
    measurement: Measurement,
    noise: NoiseModel,
}

/// A factor linearized at a point: whitened residual `b` and whitened Jacobian blocks `A_k`, so
/// that the factor's error near the point is `0.5 ‖A δ + b‖²`. Blocks are padded to 3x3; the
/// used part is `dim x keys[k].dim()`.
#[derive(Debug, Clone, Copy)]
pub struct Linearized {
    /// Residual dimension: the rows used in `residual` and in each block of `jacobians`.
    pub dim: usize,
    /// The whitened residual `b = R e` (IRLS-scaled for a robust model); first `dim` used.
    pub residual: [f64; 3],
    /// The whitened Jacobian block of each key, in [`Factor::keys`] order: `dim` rows by that
    /// key's [`Key::dim`] columns (the second block is unused for a unary factor).
    pub jacobians: [Matrix3<f64>; 2],
}

/// A factor whose keys or noise dimension do not fit its measurement.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{0}")]
pub struct FactorError(pub String);

impl Factor {
    fn build(
        keys: [Key; 2],
        arity: usize,
        measurement: Measurement,
        noise: NoiseModel,
        dim: usize,
    ) -> Result<Self, FactorError> {
        if noise.dim() != dim {
            return Err(FactorError(format!(
                "noise model has dimension {}, the measurement needs {dim}",
                noise.dim()
            )));
        }
        Ok(Self {
            keys,
            arity,
            measurement,
            noise,
        })
    }

    /// A prior on pose `x_id`.
    pub fn prior_pose2(id: u64, prior: Pose2, noise: NoiseModel) -> Result<Self, FactorError> {
        let k = Key::Pose(id);
        Self::build([k, k], 1, Measurement::PriorPose2(prior), noise, 3)
    }

    /// A prior on landmark `l_id`.
    pub fn prior_point2(id: u64, prior: Point2, noise: NoiseModel) -> Result<Self, FactorError> {
        let k = Key::Landmark(id);
        Self::build([k, k], 1, Measurement::PriorPoint2(prior), noise, 2)
    }

    /// A between factor from `x_i` to `x_j` measuring `x_i⁻¹ · x_j`.
    pub fn between_pose2(
        i: u64,
        j: u64,
        measured: Pose2,
        noise: NoiseModel,
    ) -> Result<Self, FactorError> {
        if i == j {
            return Err(FactorError(format!("between factor from x{i} to itself")));
        }
        Self::build(
            [Key::Pose(i), Key::Pose(j)],
            2,
            Measurement::BetweenPose2(measured),
            noise,
            3,
        )
    }

    /// A bearing-range factor from pose `x_i` to landmark `l_j`; noise order (bearing, range).
    pub fn bearing_range(
        i: u64,
        j: u64,
        bearing: f64,
        range: f64,
        noise: NoiseModel,
    ) -> Result<Self, FactorError> {
        Self::build(
            [Key::Pose(i), Key::Landmark(j)],
            2,
            Measurement::BearingRange { bearing, range },
            noise,
            2,
        )
    }

    /// A landmark `l_j` observed at `measured` in the frame of pose `x_i`.
    pub fn pose_point(
        i: u64,
        j: u64,
        measured: Point2,
        noise: NoiseModel,
    ) -> Result<Self, FactorError> {
        Self::build(
            [Key::Pose(i), Key::Landmark(j)],
            2,
            Measurement::PosePoint(measured),
            noise,
            2,
        )
    }

    /// The variables this factor touches.
    pub fn keys(&self) -> &[Key] {
        &self.keys[..self.arity]
    }

    /// The measurement.
    pub fn measurement(&self) -> &Measurement {
        &self.measurement
    }

    /// The noise model.
    pub fn noise(&self) -> &NoiseModel {
        &self.noise
    }

    /// Residual dimension.
    pub fn dim(&self) -> usize {
        self.noise.dim()
    }

    fn pose_of(values: &Values, key: &Key) -> Option<Pose2> {
        match values.get(key) {
            Some(Value::Pose(p)) => Some(*p),
            _ => None,
        }
    }

    fn point_of(values: &Values, key: &Key) -> Option<Point2> {
        match values.get(key) {
            Some(Value::Point(p)) => Some(*p),
            _ => None,
        }
    }

    /// The unwhitened residual `h(x) ⊖ z` and, if asked, its Jacobians (unwhitened, padded).
    /// `None` if a key has no value of the right type.
    pub fn evaluate(
        &self,
        values: &Values,
        want_jacobians: bool,
    ) -> Option<([f64; 3], [Matrix3<f64>; 2])> {
        let mut e = [0.0; 3];
        let mut h = [Matrix3::zeros(); 2];
        match &self.measurement {
            Measurement::PriorPose2(prior) => {
                let x = Self::pose_of(values, &self.keys[0])?;
                // GTSAM's PriorFactor: Local(prior, x) in the default Pose2 chart.
                let d = prior.between(&x);
                e = [d.x, d.y, d.theta];
                if want_jacobians {
                    h[0] = d.chart_jacobian();
                }
            }
            Measurement::PriorPoint2(prior) => {
                let x = Self::point_of(values, &self.keys[0])?;
                e[0] = x.x - prior.x;
                e[1] = x.y - prior.y;
                if want_jacobians {
                    h[0][(0, 0)] = 1.0;
                    h[0][(1, 1)] = 1.0;
                }
            }
            Measurement::BetweenPose2(z) => {
                let a = Self::pose_of(values, &self.keys[0])?;
                let b = Self::pose_of(values, &self.keys[1])?;
                // GTSAM's BetweenFactor: Local(z, a⁻¹b) = coords(z⁻¹ a⁻¹ b).
                let (ab, h1, h2) = a.between_with_jacobians(&b);
                let err = z.between(&ab);
                e = [err.x, err.y, err.theta];
                if want_jacobians {
                    let c = err.chart_jacobian();
                    h[0] = c * h1;
                    h[1] = c * h2;
                }
            }
            Measurement::BearingRange { bearing, range } => {
                let x = Self::pose_of(values, &self.keys[0])?;
                let l = Self::point_of(values, &self.keys[1])?;
                let (q, hq_x, hq_l) = x.transform_to_with_jacobians(&l);
                let r2 = q.norm_squared();
                let r = r2.sqrt();
                e[0] = wrap_angle(q.y.atan2(q.x) - bearing);
                e[1] = r - range;
                if want_jacobians {
                    // d atan2(qy, qx)/dq = (-qy, qx)/r², d|q|/dq = q/r.
                    let db = nalgebra::RowVector2::new(-q.y / r2, q.x / r2);
                    let dr = nalgebra::RowVector2::new(q.x / r, q.y / r);
                    let bx = db * hq_x;
                    let rx = dr * hq_x;
                    let bl = db * hq_l;
                    let rl = dr * hq_l;
                    for c in 0..3 {
                        h[0][(0, c)] = bx[c];
                        h[0][(1, c)] = rx[c];
                    }
                    for c in 0..2 {
                        h[1][(0, c)] = bl[c];
                        h[1][(1, c)] = rl[c];
                    }
                }
            }
            Measurement::PosePoint(z) => {
                let x = Self::pose_of(values, &self.keys[0])?;
                let l = Self::point_of(values, &self.keys[1])?;
                let (q, hq_x, hq_l): (Point2, Matrix2x3<f64>, _) =
                    x.transform_to_with_jacobians(&l);
                e[0] = q.x - z.x;
                e[1] = q.y - z.y;
                if want_jacobians {
                    for r in 0..2 {
                        for c in 0..3 {
                            h[0][(r, c)] = hq_x[(r, c)];
                        }
                        for c in 0..2 {
                            h[1][(r, c)] = hq_l[(r, c)];
                        }
                    }
                }
            }
        }
        Some((e, h))
    }

    /// The factor's error at `values`: `0.5 ‖R e‖²` (or its robust loss).
    pub fn error(&self, values: &Values) -> Option<f64> {
        let (e, _) = self.evaluate(values, false)?;
        Some(self.noise.error(&e[..self.dim()]))
    }

    /// Whitened residual and Jacobians at `values` (robust models: IRLS-reweighted).
    pub fn linearize(&self, values: &Values) -> Option<Linearized> {
        let (e, h) = self.evaluate(values, true)?;
        let n = self.dim();
        let r = self.noise.sqrt_information();
        let mut out = Linearized {
            dim: n,
            residual: [0.0; 3],
            jacobians: [Matrix3::zeros(); 2],
        };
        self.noise.whiten(&e[..n], &mut out.residual[..n]);
        for (k, key) in self.keys().iter().enumerate() {
            for i in 0..n {
                for c in 0..key.dim() {
                    out.jacobians[k][(i, c)] = (i..n).map(|m| r[(i, m)] * h[k][(m, c)]).sum();
                }
            }
        }
        let s = self.noise.row_scale(&out.residual[..n]);
        if s != 1.0 {
            for v in &mut out.residual[..n] {
                *v *= s;
            }
            for j in &mut out.jacobians {
                *j *= s;
            }
        }
        Some(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::smoother::noise::Robust;
    use nalgebra::DMatrix;

    fn values() -> Values {
        let mut v = Values::new();
        v.insert_pose(0, Pose2::new(1.0, 2.0, 0.4));
        v.insert_pose(1, Pose2::new(2.5, 1.0, -2.8));
        v.insert_point(7, Point2::new(4.0, -1.5));
        v
    }

    fn full_noise(n: usize) -> NoiseModel {
        let mut m = DMatrix::<f64>::identity(n, n) * 4.0;
        m[(0, 1)] = 0.5;
        m[(1, 0)] = 0.5;
        NoiseModel::from_information(m).unwrap()
    }

    fn factors() -> Vec<Factor> {
        vec![
            Factor::prior_pose2(0, Pose2::new(0.9, 2.1, 0.35), full_noise(3)).unwrap(),
            Factor::prior_point2(7, Point2::new(4.1, -1.4), full_noise(2)).unwrap(),
            Factor::between_pose2(0, 1, Pose2::new(-1.0, 1.5, 3.0), full_noise(3)).unwrap(),
            Factor::bearing_range(1, 7, 0.3, 3.0, full_noise(2)).unwrap(),
            Factor::pose_point(0, 7, Point2::new(1.0, -2.0), full_noise(2)).unwrap(),
            Factor::bearing_range(
                0,
                7,
                -1.0,
                4.0,
                full_noise(2).with_robust(Robust::Huber { k: 1.345 }),
            )
            .unwrap(),
        ]
    }

    #[test]
    fn analytic_jacobians_match_finite_differences() {
        let v = values();
        for f in factors() {
            let (e0, h) = f.evaluate(&v, true).unwrap();
            for (k, key) in f.keys().iter().enumerate() {
                for c in 0..key.dim() {
                    let mut plus = v.clone();
                    let mut minus = v.clone();
                    let mut d = [0.0; 3];
                    d[c] = 1e-6;
                    plus.insert(*key, v.get(key).unwrap().retract(&d));
                    d[c] = -1e-6;
                    minus.insert(*key, v.get(key).unwrap().retract(&d));
                    let (ep, _) = f.evaluate(&plus, false).unwrap();
                    let (em, _) = f.evaluate(&minus, false).unwrap();
                    for r in 0..f.dim() {
                        let num = (ep[r] - em[r]) / 2e-6;
                        assert!(
                            (num - h[k][(r, c)]).abs() < 1e-6,
                            "{:?} key {key} row {r} col {c}: {num} vs {}",
                            f.measurement(),
                            h[k][(r, c)]
                        );
                    }
                }
            }
            assert!(e0.iter().all(|x| x.is_finite()));
        }
    }

    #[test]
    fn linearized_error_matches_factor_error_for_gaussians() {
        let v = values();
        for f in factors()
            .into_iter()
            .filter(|f| f.noise().robust().is_none())
        {
            let l = f.linearize(&v).unwrap();
            let half_sq: f64 = 0.5 * l.residual[..l.dim].iter().map(|x| x * x).sum::<f64>();
            assert!((half_sq - f.error(&v).unwrap()).abs() < 1e-12);
        }
    }

    #[test]
    fn bearing_residual_is_wrapped() {
        let mut v = Values::new();
        v.insert_pose(0, Pose2::identity());
        v.insert_point(0, Point2::new(-1.0, -1e-3));
        let f = Factor::bearing_range(
            0,
            0,
            std::f64::consts::PI - 1e-3,
            1.0,
            NoiseModel::from_sigmas(&[0.1, 0.1]).unwrap(),
        )
        .unwrap();
        let (e, _) = f.evaluate(&v, false).unwrap();
        assert!(e[0].abs() < 0.01, "{}", e[0]);
    }

    #[test]
    fn noise_dimension_is_checked() {
        assert!(Factor::prior_pose2(0, Pose2::identity(), full_noise(2)).is_err());
        assert!(Factor::between_pose2(1, 1, Pose2::identity(), full_noise(3)).is_err());
    }
}
