//! The incremental smoother: iSAM-style updates, one scan (pose) at a time.
//!
//! # Scheme
//!
//! The smoother keeps, like GTSAM's ISAM2, a *linearization point* θ and a *delta* δ: the
//! estimate is `θ ⊕ δ`, where δ solves the Gauss-Newton normal equations `H δ = -g` of every
//! factor linearized at θ. Each factor's whitened linearization is cached and only recomputed
//! when one of its variables is relinearized. An update:
//!
//! 1. **Pure odometry step** (one new pose, one between factor from an existing pose, Gaussian
//!    noise): the new pose is a dangling variable, so its factor adds no information about any
//!    other variable. The linear system grows by one block row/column whose solution given the
//!    rest is `δ_new = -A_new⁻¹ (b + A_prev δ_prev)` (a 3x3 solve), and every other δ is
//!    unchanged: *exactly* what a full solve of the grown system would return. The new
//!    pose is linearized at `(θ_prev ⊕ δ_prev) · z`. No factorization is touched: O(1).
//! 2. **Any other step** (a marker's bearing-range factor, a prior, a loop closure):
//!    - every `relinearize_skip` updates (counted over all updates, as ISAM2 does; an
//!      odometry step leaves the O(1) path when the check is due and finds a variable to move),
//!      variables whose `max |δ_i|` exceeds `relinearize_threshold` (GTSAM's 0.1) are moved,
//!      `θ_i ← θ_i ⊕ δ_i`, `δ_i ← 0`, and only the factors touching them are relinearized;
//!    - only the columns of the Cholesky factor that change are recomputed (see
//!      [`super::partial_cholesky`]): those of the variables of new and relinearized factors
//!      and their ancestors in the elimination tree, eliminated last in a fresh AMD order of
//!      their Schur complement with the new factors' variables at the very end (iSAM2's
//!      Bayes-tree update with its constrained ordering). A loop closure to an old pose thus
//!      costs the path from that pose to the root, not the whole graph. The whole factor is
//!      reordered when its fill grows beyond `fill_factor` times the fill after the last
//!      full ordering;
//!    - δ is back-substituted exactly (not ISAM2's approximate "wildfire" partial back
//!      substitution), lazily: the latest pose's δ needs only its path to the root; all of δ
//!      is computed when the relinearization check or [`Isam::estimate`] needs it.
//!
//! # Why it converges to the batch solution
//!
//! Every δ is the exact solution of the full linear system at θ (the cheap path is exact for
//! the linear system, not an approximation), so each general update is one Gauss-Newton step
//! on the whole graph, with some variables linearized at older points. At a fixed point where
//! no δ exceeds the threshold the estimate is within a second-order term of the optimum;
//! [`Isam::relinearize_all`] moves every variable and repeats until GTSAM's convergence rule
//! holds, which is then plain Gauss-Newton on the whole graph, converging to the same optimum
//! as batch (tested to 1e-6 relative).
//!
//! Marginal covariances come from the current Cholesky factor by solving `H X = E_k` for the
//! block columns of the variable asked for, along its path to the root (never the whole
//! inverse).

use nalgebra::{DMatrix, Matrix3, Vector3};

use super::batch::{converged, LmParams, SolveError};
use super::factor::{Factor, Key, Linearized, Measurement, Value, Values};
use super::graph::MissingKey;
use super::linear::{Cholesky, NormalEquations};
use super::partial_cholesky::{LinearFactors, PartialCholesky};
use super::se2::Pose2;

/// Parameters of the incremental smoother (defaults: GTSAM ISAM2's, where it has the same
/// knob).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsamParams {
    /// Relinearize a variable when the largest component of its delta exceeds this.
    pub relinearize_threshold: f64,
    /// Check for relinearization only every this many updates (ISAM2's relinearizeSkip).
    pub relinearize_skip: usize,
    /// Reorder the whole factor (a fresh AMD ordering) when its stored blocks grow beyond this
    /// factor of their number after the last full ordering.
    pub fill_factor: f64,
}

impl Default for IsamParams {
    fn default() -> Self {
        Self {
            relinearize_threshold: 0.1,
            relinearize_skip: 10,
            fill_factor: 1.5,
        }
    }
}

/// Counters of what the smoother did (for benchmarks and tests).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct IsamStats {
    /// Accepted calls of [`Isam::update`].
    pub updates: usize,
    /// Updates taken by the O(1) odometry path.
    pub odometry_steps: usize,
    /// Refactorizations (each recomputes only the changed columns).
    pub numeric_factorizations: usize,
    /// Orderings of a refactored part (one per refactorization).
    pub symbolic_factorizations: usize,
    /// Refactorizations that reordered the whole factor.
    pub amd_orderings: usize,
    /// Variables relinearized (their delta folded into the linearization point), summed over
    /// relinearization checks.
    pub relinearized_variables: usize,
    /// Variables whose factor columns were recomputed, summed over refactorizations.
    pub refactored_variables: usize,
}

/// The incremental smoother.
#[derive(Debug)]
pub struct Isam {
    params: IsamParams,
    factors: Vec<Factor>,
    idx: Vec<[usize; 2]>,
    arity: Vec<usize>,
    /// Factors touching each variable (for partial relinearization).
    var_factors: Vec<Vec<usize>>,
    theta: Values,
    delta: Vec<f64>,
    offsets: Vec<usize>,
    lins: Vec<Option<Linearized>>,
    dims: Vec<usize>,
    factor: PartialCholesky,
    /// Factors from this index on are not in `factor` yet.
    first_unfactored: usize,
    /// Variables whose rows of `H` changed by relinearization since the last refactorization.
    relinearized: Vec<usize>,
    /// Stored blocks after the last full ordering (0: none yet).
    blocks_at_full_order: usize,
    /// `delta` of the factored variables is older than the factor (see [`Isam::solve`]).
    delta_stale: bool,
    last_pose: Option<Key>,
    last_relinearization_check: usize,
    stats: IsamStats,
}

impl Default for Isam {
    fn default() -> Self {
        Self::new(IsamParams::default())
    }
}

impl Isam {
    /// An empty smoother.
    pub fn new(params: IsamParams) -> Self {
        Self {
            params,
            factors: Vec::new(),
            idx: Vec::new(),
            arity: Vec::new(),
            var_factors: Vec::new(),
            theta: Values::new(),
            delta: Vec::new(),
            offsets: Vec::new(),
            lins: Vec::new(),
            dims: Vec::new(),
            factor: PartialCholesky::default(),
            first_unfactored: 0,
            relinearized: Vec::new(),
            blocks_at_full_order: 0,
            delta_stale: false,
            last_pose: None,
            last_relinearization_check: 0,
            stats: IsamStats::default(),
        }
    }

    /// What the smoother has done so far.
    pub fn stats(&self) -> IsamStats {
        self.stats
    }

    /// All factors added so far.
    pub fn factors(&self) -> &[Factor] {
        &self.factors
    }

    /// The linearization point θ.
    pub fn linearization_point(&self) -> &Values {
        &self.theta
    }

    /// `δ_v`, padded to 3 components.
    fn delta_vector(&self, v: usize) -> Vector3<f64> {
        if self.delta_stale {
            if let Some(d) = self.factor.delta_of(v) {
                return d;
            }
        }
        let o = self.offsets[v];
        let mut d = Vector3::zeros();
        for (k, x) in self.delta[o..o + self.dims[v]].iter().enumerate() {
            d[k] = *x;
        }
        d
    }

    fn var_value(&self, v: usize) -> Value {
        let val = self.theta.values_slice()[v];
        val.retract(&self.delta_vector(v).as_slice()[..val.dim()])
    }

    /// Back-substitutes δ for every variable if the last refactorization left it pending.
    fn refresh_delta(&mut self) {
        if self.delta_stale {
            self.factor
                .solve_delta(&self.dims, &self.offsets, &mut self.delta);
            self.delta_stale = false;
        }
    }

    /// The current estimate `θ ⊕ δ` of every variable.
    pub fn estimate(&self) -> Values {
        let mut delta = self.delta.clone();
        if self.delta_stale {
            self.factor
                .solve_delta(&self.dims, &self.offsets, &mut delta);
        }
        let mut out = self.theta.clone();
        for (v, val) in self.theta.values_slice().iter().enumerate() {
            let o = self.offsets[v];
            out.set_at(v, val.retract(&delta[o..o + val.dim()]));
        }
        out
    }

    /// The current estimate of one variable.
    pub fn estimate_of(&self, key: &Key) -> Option<Value> {
        self.theta.position(key).map(|v| self.var_value(v))
    }

    /// The most recently added pose and its estimate.
    pub fn latest_pose(&self) -> Option<(Key, Pose2)> {
        let k = self.last_pose?;
        match self.estimate_of(&k) {
            Some(Value::Pose(p)) => Some((k, p)),
            _ => None,
        }
    }

    /// The error `0.5 Σ ‖R e‖²` of the current estimate.
    pub fn error(&self) -> f64 {
        let est = self.estimate();
        self.factors
            .iter()
            .map(|f| f.error(&est).unwrap_or(f64::INFINITY))
            .sum()
    }

    /// Adds new variables (with initial values, see [`Isam::predict`]) and new factors, and
    /// updates the estimate. On the odometry path this does O(1) work; [`Isam::error`] (O(n))
    /// is computed only when asked for.
    pub fn update(
        &mut self,
        new_factors: Vec<Factor>,
        new_values: Values,
    ) -> Result<(), SolveError> {
        // Validate everything before changing any state, so a rejected update leaves the
        // smoother as it was.
        if let Some(k) = new_values.keys().iter().find(|k| self.theta.contains(k)) {
            return Err(SolveError::Duplicate(*k));
        }
        for (i, f) in new_factors.iter().enumerate() {
            if let Some(k) = f
                .keys()
                .iter()
                .find(|k| !self.theta.contains(k) && !new_values.contains(k))
            {
                return Err(MissingKey {
                    factor: self.factors.len() + i,
                    key: *k,
                }
                .into());
            }
        }
        self.stats.updates += 1;
        let first_new_var = self.theta.len();
        for (k, v) in new_values.iter() {
            let off = self.delta.len();
            self.offsets.push(off);
            self.delta.extend(std::iter::repeat_n(0.0, v.dim()));
            self.theta.insert(*k, *v);
            self.var_factors.push(Vec::new());
            self.dims.push(v.dim());
            if matches!(k, Key::Pose(_)) {
                self.last_pose = Some(*k);
            }
        }
        let first_new_factor = self.factors.len();
        for f in new_factors {
            let mut v = [0usize; 2];
            for (i, key) in f.keys().iter().enumerate() {
                v[i] = self.theta.position(key).ok_or(MissingKey {
                    factor: self.factors.len(),
                    key: *key,
                })?;
            }
            for &var in &v[..f.keys().len()] {
                self.var_factors[var].push(self.factors.len());
            }
            self.idx.push(v);
            self.arity.push(f.keys().len());
            self.factors.push(f);
            self.lins.push(None);
        }

        // Relinearization is checked every `relinearize_skip` updates, like ISAM2's. An
        // odometry step moves no existing δ, so it stays on the O(1) path unless the check is
        // due and finds a variable to move (the first check after a loop closure): otherwise
        // the poses a closure moved would stay linearized at their old estimates until the
        // next marker sighting, or to the end of the run.
        let due =
            self.stats.updates - self.last_relinearization_check >= self.params.relinearize_skip;
        if due {
            self.last_relinearization_check = self.stats.updates;
        }
        let threshold = self.params.relinearize_threshold;
        let relinearize = due && self.needs_relinearization(threshold);
        if !relinearize && self.try_odometry_step(first_new_var, first_new_factor) {
            self.stats.odometry_steps += 1;
            return Ok(());
        }
        if relinearize {
            self.relinearize(threshold);
        }
        self.solve()
    }

    /// Whether some variable's delta exceeds `threshold`.
    fn needs_relinearization(&mut self, threshold: f64) -> bool {
        self.refresh_delta();
        self.delta.iter().any(|x| x.abs() > threshold)
    }

    /// Replaces the initial values of a step's new variables by predictions from the current
    /// estimate, as an online smoother does: a new pose is the estimate of the pose its between
    /// factor starts from composed with the measurement, a new landmark is placed at its
    /// measured bearing and range (or position) from the observing pose's estimate. Values
    /// that cannot be predicted (no such factor) are kept. Without this, a replayed file's
    /// initial values (dead reckoning) would be the linearization points of new variables.
    pub fn predict(&self, step: &mut super::graph::Step) {
        let current = |k: &Key, step: &super::graph::Step| -> Option<Value> {
            if step.values.contains(k) {
                None
            } else {
                self.estimate_of(k)
            }
        };
        let mut predicted: std::collections::HashSet<Key> = std::collections::HashSet::new();
        let known =
            |k: &Key, step: &super::graph::Step, predicted: &std::collections::HashSet<Key>| {
                if predicted.contains(k) {
                    step.values.get(k).copied()
                } else {
                    current(k, step)
                }
            };
        for f in &step.factors {
            let keys = f.keys();
            if keys.len() != 2 {
                continue;
            }
            let new1 = step.values.contains(&keys[1]) && !predicted.contains(&keys[1]);
            let new0 = step.values.contains(&keys[0]) && !predicted.contains(&keys[0]);
            let (target, v) = match (f.measurement(), new0, new1) {
                (_, false, true) => {
                    let Some(Value::Pose(p)) = known(&keys[0], step, &predicted) else {
                        continue;
                    };
                    let v = match f.measurement() {
                        Measurement::BetweenPose2(z) => Value::Pose(p.compose(z)),
                        Measurement::BearingRange { bearing, range } => {
                            Value::Point(p.transform_from(&super::se2::Point2::new(
                                range * bearing.cos(),
                                range * bearing.sin(),
                            )))
                        }
                        Measurement::PosePoint(z) => Value::Point(p.transform_from(z)),
                        _ => continue,
                    };
                    (keys[1], v)
                }
                // A between factor written from the new pose to an old one (as w10000's
                // edges are): the new pose is the old one's estimate times the inverse motion.
                (Measurement::BetweenPose2(z), true, false) => {
                    let Some(Value::Pose(p)) = known(&keys[1], step, &predicted) else {
                        continue;
                    };
                    (keys[0], Value::Pose(p.compose(&z.inverse())))
                }
                _ => continue,
            };
            step.values.insert(target, v);
            predicted.insert(target);
        }
    }

    /// The O(1) path for a new pose hanging off an existing one by a single between factor.
    fn try_odometry_step(&mut self, first_new_var: usize, first_new_factor: usize) -> bool {
        if self.theta.len() != first_new_var + 1 || self.factors.len() != first_new_factor + 1 {
            return false;
        }
        let fi = first_new_factor;
        let f = &self.factors[fi];
        let z = match f.measurement() {
            Measurement::BetweenPose2(z) if f.noise().robust().is_none() => *z,
            _ => return false,
        };
        let [a, b] = self.idx[fi];
        if b != first_new_var || a >= first_new_var {
            return false;
        }
        let Value::Pose(pa) = self.var_value(a) else {
            return false;
        };
        self.theta.set_at(b, Value::Pose(pa.compose(&z)));
        let Some(lin) = f.linearize(&self.theta) else {
            return false;
        };
        // A_b δ_b = -(b + A_a δ_a): A_b is square and invertible (R times a rotation).
        let da = self.delta_vector(a);
        let rhs = -(nalgebra::Vector3::new(lin.residual[0], lin.residual[1], lin.residual[2])
            + lin.jacobians[0] * da);
        let Some(db) = lin.jacobians[1].lu().solve(&rhs) else {
            return false;
        };
        let ob = self.offsets[b];
        self.delta[ob..ob + 3].copy_from_slice(db.as_slice());
        self.lins[fi] = Some(lin);
        true
    }

    /// Moves variables whose delta exceeds `threshold` into θ and marks their factors for
    /// relinearization.
    fn relinearize(&mut self, threshold: f64) {
        self.refresh_delta();
        for v in 0..self.theta.len() {
            let o = self.offsets[v];
            let val = self.theta.values_slice()[v];
            let d = &self.delta[o..o + val.dim()];
            if d.iter().any(|x| x.abs() > threshold) {
                self.theta.set_at(v, val.retract(d));
                self.delta[o..o + val.dim()]
                    .iter_mut()
                    .for_each(|x| *x = 0.0);
                for &f in &self.var_factors[v] {
                    self.lins[f] = None;
                    let vars = self.idx[f];
                    self.relinearized.extend_from_slice(&vars[..self.arity[f]]);
                }
                self.stats.relinearized_variables += 1;
            }
        }
    }

    /// Linearizes pending factors and refactors what changed. δ is back-substituted lazily:
    /// the latest pose's estimate needs only the path to its root (see
    /// [`PartialCholesky::delta_of`]); the full back substitution runs when every δ is
    /// needed (the relinearization check, [`Isam::estimate`]).
    fn solve(&mut self) -> Result<(), SolveError> {
        self.factorize()?;
        self.delta_stale = true;
        Ok(())
    }

    /// Whether the factor holds every variable and factor at the current linearizations.
    fn is_factored(&self) -> bool {
        self.first_unfactored == self.factors.len()
            && self.relinearized.is_empty()
            && self.factor.len() == self.theta.len()
    }

    fn factorize(&mut self) -> Result<(), SolveError> {
        if self.theta.is_empty() {
            return Err(SolveError::Empty);
        }
        for (i, f) in self.factors.iter().enumerate() {
            if self.lins[i].is_none() {
                self.lins[i] = Some(f.linearize(&self.theta).ok_or(MissingKey {
                    factor: i,
                    key: f.keys()[0],
                })?);
            }
        }
        // The variables of new factors go last (iSAM2's constrained ordering).
        let mut last: Vec<usize> = Vec::new();
        for f in self.first_unfactored..self.factors.len() {
            last.extend_from_slice(&self.idx[f][..self.arity[f]]);
        }
        last.sort_unstable();
        last.dedup();
        let full = self.blocks_at_full_order == 0
            || self.factor.blocks() as f64
                > self.params.fill_factor * self.blocks_at_full_order as f64;
        let affected: Vec<usize> = if full {
            self.factor.clear();
            (0..self.theta.len()).collect()
        } else {
            let mut a = std::mem::take(&mut self.relinearized);
            a.extend_from_slice(&last);
            a.extend(self.factor.len()..self.theta.len());
            a
        };
        let sys = LinearFactors {
            lins: &self.lins,
            vars: &self.idx,
            arity: &self.arity,
            var_factors: &self.var_factors,
            dims: &self.dims,
        };
        let done = match self.factor.refactor(&sys, &affected, &last) {
            Ok(done) => done,
            Err(e) => {
                // A failed elimination leaves the factor half-built: start over next time.
                self.factor.clear();
                self.blocks_at_full_order = 0;
                return Err(e.into());
            }
        };
        self.relinearized.clear();
        self.first_unfactored = self.factors.len();
        if full {
            self.blocks_at_full_order = done.blocks.max(1);
            self.stats.amd_orderings += 1;
        }
        self.stats.numeric_factorizations += 1;
        self.stats.symbolic_factorizations += 1;
        self.stats.refactored_variables += done.eliminated;
        Ok(())
    }

    /// Relinearizes every variable and iterates Gauss-Newton on the whole graph until GTSAM's
    /// convergence rule (relative/absolute error decrease 1e-5) holds: the end-of-run pass
    /// that makes the incremental estimate the batch optimum. Returns the iterations run.
    pub fn relinearize_all(&mut self, params: &LmParams) -> Result<usize, SolveError> {
        let mut error = self.error();
        let mut it = 0;
        while it < params.max_iterations {
            self.relinearize(0.0);
            self.solve()?;
            it += 1;
            let new_error = self.error();
            let done = converged(params, error, new_error);
            error = new_error;
            if done {
                break;
            }
        }
        Ok(it)
    }

    /// The marginal covariance of one variable (3x3 for a pose in its tangent order
    /// `(x, y, theta)`, 2x2 for a landmark), at the current linearization point: block columns
    /// of `H⁻¹` from the Cholesky factor.
    pub fn marginal_covariance(&mut self, key: &Key) -> Result<DMatrix<f64>, SolveError> {
        let v = self
            .theta
            .position(key)
            .ok_or(SolveError::UnknownKey(*key))?;
        if !self.is_factored() {
            // δ is already exact (the odometry path); this refactorization only brings the
            // new variables into the factor, and recomputes the same δ.
            self.solve()?;
        }
        let d = key.dim();
        let m = self
            .factor
            .inverse_block(v, d)
            .ok_or(SolveError::UnknownKey(*key))?;
        Ok(DMatrix::from_fn(d, d, |r, c| m[(r, c)]))
    }

    /// The marginal covariance of the latest pose.
    pub fn latest_pose_covariance(&mut self) -> Result<Matrix3<f64>, SolveError> {
        let k = self.last_pose.ok_or(SolveError::Empty)?;
        let m = self.marginal_covariance(&k)?;
        Ok(Matrix3::from_fn(|r, c| m[(r, c)]))
    }
}

/// The `d x d` diagonal block of `H⁻¹` for variable `v` by `d` sparse solves.
pub(crate) fn block_of_inverse(
    ne: &NormalEquations,
    ch: &mut Cholesky,
    v: usize,
    d: usize,
) -> DMatrix<f64> {
    let n = ne.n();
    let o = ne.offset(v);
    let mut cols = vec![0.0; n * d];
    for k in 0..d {
        cols[k * n + o + k] = 1.0;
    }
    ch.solve_in_place(&mut cols, d);
    let mut m = DMatrix::from_fn(d, d, |r, c| cols[c * n + o + r]);
    // Symmetrize round-off.
    m = (&m + m.transpose()) * 0.5;
    m
}
