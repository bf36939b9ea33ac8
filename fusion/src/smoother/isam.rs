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
//!    - every `relinearize_skip` updates, variables whose `max |δ_i|` exceeds
//!      `relinearize_threshold` (GTSAM's 0.1) are moved, `θ_i ← θ_i ⊕ δ_i`, `δ_i ← 0`, and only
//!      the factors touching them are relinearized;
//!    - the normal equations are re-assembled from the cached linearizations (a scatter into a
//!      fixed pattern) and refactored numerically with faer's sparse Cholesky;
//!    - the **ordering** is incremental: a fresh AMD ordering is kept and extended by putting
//!      new variables last (the newest poses, which the next updates touch, stay at the end of
//!      the elimination, as iSAM's constrained ordering does). The ordering is recomputed with
//!      a fresh AMD when the factor's fill exceeds `fill_factor` times its fill at the last AMD,
//!      or when a loop closure (a new factor between two variables that already existed) makes
//!      the old ordering stale. When an update adds no new variable or variable pair, the
//!      symbolic factorization itself is reused.
//!    - δ for all variables is recomputed by one forward/back substitution.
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
//! block columns of the variable asked for (never the whole inverse).

use nalgebra::{DMatrix, Matrix3};

use super::batch::{converged, LmParams, SolveError};
use super::factor::{Factor, Key, Linearized, Measurement, Value, Values};
use super::graph::MissingKey;
use super::linear::{Cholesky, NormalEquations, Ordering};
use super::se2::Pose2;

/// Parameters of the incremental smoother (defaults: GTSAM ISAM2's, where it has the same
/// knob).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IsamParams {
    /// Relinearize a variable when the largest component of its delta exceeds this.
    pub relinearize_threshold: f64,
    /// Check for relinearization only every this many updates (ISAM2's relinearizeSkip).
    pub relinearize_skip: usize,
    /// Recompute the AMD ordering when `len(L) / nnz(H)` grows beyond this factor of its
    /// value at the last AMD ordering.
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
    pub updates: usize,
    /// Updates taken by the O(1) odometry path.
    pub odometry_steps: usize,
    pub numeric_factorizations: usize,
    pub symbolic_factorizations: usize,
    pub amd_orderings: usize,
    pub relinearized_variables: usize,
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
    ne: Option<NormalEquations>,
    /// Variables or factors were added since `ne` was built.
    structure_changed: bool,
    chol: Option<Cholesky>,
    /// Whether `chol` holds the numeric factor of the current linearizations.
    factored: bool,
    order: Vec<usize>,
    /// Inverse of `order`, for the system `ne` was built with.
    pos: Vec<usize>,
    fill_at_amd: f64,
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
            ne: None,
            structure_changed: false,
            chol: None,
            factored: false,
            order: Vec::new(),
            pos: Vec::new(),
            fill_at_amd: 0.0,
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

    fn var_value(&self, v: usize) -> Value {
        let o = self.offsets[v];
        let val = self.theta.values_slice()[v];
        val.retract(&self.delta[o..o + val.dim()])
    }

    /// The current estimate `θ ⊕ δ` of every variable.
    pub fn estimate(&self) -> Values {
        let mut out = self.theta.clone();
        for v in 0..self.theta.len() {
            out.set_at(v, self.var_value(v));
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
            self.order.push(self.theta.len() - 1);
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
        if self.theta.len() > first_new_var || self.factors.len() > first_new_factor {
            self.structure_changed = true;
        }

        if self.try_odometry_step(first_new_var, first_new_factor) {
            self.stats.odometry_steps += 1;
            return Ok(());
        }
        let loop_closure = self.factors[first_new_factor..]
            .iter()
            .zip(&self.idx[first_new_factor..])
            .zip(&self.arity[first_new_factor..])
            .any(|((_, v), &a)| a == 2 && v[0] < first_new_var && v[1] < first_new_var);
        // Relinearization is checked at most every `relinearize_skip` updates, like ISAM2's,
        // but deferred past odometry steps (which move no δ) to the next general update.
        if self.stats.updates - self.last_relinearization_check >= self.params.relinearize_skip {
            self.last_relinearization_check = self.stats.updates;
            self.relinearize(self.params.relinearize_threshold);
        }
        self.solve(loop_closure)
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
        let oa = self.offsets[a];
        let da = nalgebra::Vector3::new(self.delta[oa], self.delta[oa + 1], self.delta[oa + 2]);
        let rhs = -(nalgebra::Vector3::new(lin.residual[0], lin.residual[1], lin.residual[2])
            + lin.jacobians[0] * da);
        let Some(db) = lin.jacobians[1].lu().solve(&rhs) else {
            return false;
        };
        let ob = self.offsets[b];
        self.delta[ob..ob + 3].copy_from_slice(db.as_slice());
        self.lins[fi] = Some(lin);
        self.factored = false;
        true
    }

    /// Moves variables whose delta exceeds `threshold` into θ and marks their factors for
    /// relinearization.
    fn relinearize(&mut self, threshold: f64) {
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
                }
                self.stats.relinearized_variables += 1;
            }
        }
    }

    /// Linearizes pending factors, refactors and solves for δ.
    fn solve(&mut self, fresh_ordering: bool) -> Result<(), SolveError> {
        self.factorize(fresh_ordering)?;
        let ne = self.ne.as_ref().ok_or(SolveError::Empty)?;
        let mut delta = ne.rhs.clone();
        if let Some(ch) = self.chol.as_mut() {
            ch.solve_in_place(&mut delta, 1);
        }
        // Back from elimination order to insertion order.
        for (v, key) in self.theta.keys().iter().enumerate() {
            let src = ne.offset(self.pos[v]);
            let dst = self.offsets[v];
            self.delta[dst..dst + key.dim()].copy_from_slice(&delta[src..src + key.dim()]);
        }
        Ok(())
    }

    /// The position of each variable in the elimination order.
    fn positions(&self) -> Vec<usize> {
        let mut pos = vec![0usize; self.order.len()];
        for (p, &v) in self.order.iter().enumerate() {
            pos[v] = p;
        }
        pos
    }

    /// The normal equations assembled directly in elimination order, so the factorization
    /// needs no permutation (faer would otherwise permute H on every numeric factorization).
    fn permuted_system(&self, pos: &[usize]) -> NormalEquations {
        let mut dims = vec![0usize; pos.len()];
        for (v, k) in self.theta.keys().iter().enumerate() {
            dims[pos[v]] = k.dim();
        }
        let idx: Vec<[usize; 2]> = self.idx.iter().map(|v| [pos[v[0]], pos[v[1]]]).collect();
        NormalEquations::new(&dims, &idx, &self.arity)
    }

    /// A fresh AMD ordering of the whole pattern, as a variable order.
    fn fresh_order(&mut self) -> Result<(), SolveError> {
        let dims: Vec<usize> = self.theta.keys().iter().map(|k| k.dim()).collect();
        let natural = NormalEquations::new(&dims, &self.idx, &self.arity);
        let amd = Cholesky::analyze(&natural, &Ordering::Amd)?;
        self.stats.symbolic_factorizations += 1;
        self.stats.amd_orderings += 1;
        self.order = amd.block_order(&natural);
        self.fill_at_amd = amd.factor_len() as f64 / natural.nnz() as f64;
        Ok(())
    }

    fn factorize(&mut self, fresh_ordering: bool) -> Result<(), SolveError> {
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
        if self.ne.is_none() || self.structure_changed {
            let amd = fresh_ordering || self.fill_at_amd == 0.0;
            if amd {
                self.fresh_order()?;
            }
            let mut pos = self.positions();
            let mut ne = self.permuted_system(&pos);
            // New factors between already-connected variables keep the pattern, and with it
            // the symbolic factorization.
            let reuse =
                matches!((&self.chol, &self.ne), (Some(_), Some(old)) if old.same_pattern(&ne));
            if !reuse {
                let mut ch = Cholesky::analyze(&ne, &Ordering::Identity)?;
                self.stats.symbolic_factorizations += 1;
                let fill = ch.factor_len() as f64 / ne.nnz() as f64;
                if !amd && fill > self.params.fill_factor * self.fill_at_amd {
                    self.fresh_order()?;
                    pos = self.positions();
                    ne = self.permuted_system(&pos);
                    ch = Cholesky::analyze(&ne, &Ordering::Identity)?;
                    self.stats.symbolic_factorizations += 1;
                }
                self.chol = Some(ch);
            }
            self.pos = pos;
            self.ne = Some(ne);
            self.structure_changed = false;
        }
        let ne = self.ne.as_mut().ok_or(SolveError::Empty)?;
        ne.clear();
        for (i, lin) in self.lins.iter().enumerate() {
            if let Some(lin) = lin {
                let v = self.idx[i];
                ne.add(i, &[self.pos[v[0]], self.pos[v[1]]][..self.arity[i]], lin);
            }
        }
        if let Some(ch) = self.chol.as_mut() {
            ch.factorize(ne)?;
        }
        self.stats.numeric_factorizations += 1;
        self.factored = true;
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
            self.solve(false)?;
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
        if !self.factored || self.ne.is_none() || self.structure_changed {
            self.factorize(false)?;
        }
        let ne = self.ne.as_ref().ok_or(SolveError::Empty)?;
        let ch = self.chol.as_mut().ok_or(SolveError::Empty)?;
        Ok(block_of_inverse(ne, ch, self.pos[v], key.dim()))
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
