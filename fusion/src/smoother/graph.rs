//! The factor graph as data: a list of factors and the initial values of their variables.

use super::factor::{Factor, Key, Values};
use super::linear::NormalEquations;

/// A factor names a variable that has no value (or one of the wrong type).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("factor {factor} uses {key}, which has no value")]
pub struct MissingKey {
    /// The factor's index in the graph (for the smoother: among every factor it was given).
    pub factor: usize,
    /// The variable it uses that has no value.
    pub key: Key,
}

/// A nonlinear factor graph with its initial estimate (GTSAM's NonlinearFactorGraph + Values).
#[derive(Debug, Clone, Default, PartialEq)]
pub struct FactorGraph {
    /// The factors, in the order they were added.
    pub factors: Vec<Factor>,
    /// The initial estimate of every variable (the solvers' starting point).
    pub initial: Values,
}

impl FactorGraph {
    /// An empty graph.
    pub fn new() -> Self {
        Self::default()
    }

    /// Adds a factor.
    pub fn add(&mut self, f: Factor) {
        self.factors.push(f);
    }

    /// Checks that every factor's keys have values.
    pub fn check(&self, values: &Values) -> Result<(), MissingKey> {
        for (i, f) in self.factors.iter().enumerate() {
            for k in f.keys() {
                if !values.contains(k) {
                    return Err(MissingKey { factor: i, key: *k });
                }
            }
        }
        Ok(())
    }

    /// The total error at `values`: `0.5 Σ ‖R e‖²` (robust factors: their loss). Factors whose
    /// keys are missing count as infinite error.
    pub fn error(&self, values: &Values) -> f64 {
        self.factors
            .iter()
            .map(|f| f.error(values).unwrap_or(f64::INFINITY))
            .sum()
    }

    /// Whether any factor is a prior (without one the gauge is free).
    pub fn has_prior(&self) -> bool {
        self.factors.iter().any(|f| f.keys().len() == 1)
    }
}

/// Variable indices (positions in `values`) of each factor, for building normal equations.
pub(crate) fn factor_indices(
    factors: &[Factor],
    values: &Values,
) -> Result<(Vec<[usize; 2]>, Vec<usize>), MissingKey> {
    let mut idx = Vec::with_capacity(factors.len());
    let mut arity = Vec::with_capacity(factors.len());
    for (i, f) in factors.iter().enumerate() {
        let mut v = [0usize; 2];
        for (k, key) in f.keys().iter().enumerate() {
            v[k] = values.position(key).ok_or(MissingKey {
                factor: i,
                key: *key,
            })?;
        }
        idx.push(v);
        arity.push(f.keys().len());
    }
    Ok((idx, arity))
}

/// The normal-equation pattern of `factors` over `values`' variables.
pub(crate) fn pattern(factors: &[Factor], values: &Values) -> Result<NormalEquations, MissingKey> {
    let (idx, arity) = factor_indices(factors, values)?;
    let dims: Vec<usize> = values.keys().iter().map(|k| k.dim()).collect();
    Ok(NormalEquations::new(&dims, &idx, &arity))
}

/// One incremental update: the variables first seen in it and the factors added with them.
#[derive(Debug, Clone, Default)]
pub struct Step {
    /// The factors of the update, in graph order.
    pub factors: Vec<Factor>,
    /// Initial values of the variables first seen in the update.
    pub values: Values,
}

impl FactorGraph {
    /// Splits the graph, in factor order, into the updates an online smoother would have seen:
    /// a new step starts with each factor that introduces a pose while the current step
    /// already introduced one. Variables no factor uses are left out.
    pub fn incremental_steps(&self) -> Vec<Step> {
        let mut steps = Vec::new();
        let mut seen = std::collections::HashSet::new();
        let mut cur = Step::default();
        let mut cur_has_pose = false;
        for f in &self.factors {
            let new: Vec<Key> = f
                .keys()
                .iter()
                .filter(|k| !seen.contains(*k))
                .copied()
                .collect();
            let new_pose = new.iter().any(|k| matches!(k, Key::Pose(_)));
            if new_pose && cur_has_pose {
                steps.push(std::mem::take(&mut cur));
                cur_has_pose = false;
            }
            for k in new {
                seen.insert(k);
                if let Some(v) = self.initial.get(&k) {
                    cur.values.insert(k, *v);
                }
            }
            cur_has_pose |= new_pose;
            cur.factors.push(f.clone());
        }
        if !cur.factors.is_empty() {
            steps.push(cur);
        }
        steps
    }

    /// Fixes the gauge of a graph without priors (g2o and GTSAM datasets have none) by a prior
    /// on the first pose at its initial value, sigmas 1e-3 m, 1e-3 m, 1e-3 rad, as the first
    /// factor. Every other factor is invariant to a rigid motion of the whole map, so the
    /// prior's error stays zero at the optimum and the optimum of the rest is unchanged.
    /// Returns the anchored pose, or `None` if the graph already has a prior.
    pub fn anchor_gauge(&mut self) -> Option<Key> {
        if self.has_prior() {
            return None;
        }
        let key = self
            .factors
            .iter()
            .flat_map(|f| f.keys().iter())
            .find(|k| matches!(k, Key::Pose(_)))
            .copied()?;
        let (Key::Pose(id), Some(super::factor::Value::Pose(p))) = (key, self.initial.get(&key))
        else {
            return None;
        };
        let noise = super::noise::NoiseModel::from_sigmas(&[1e-3, 1e-3, 1e-3]).ok()?;
        let prior = Factor::prior_pose2(id, *p, noise).ok()?;
        self.factors.insert(0, prior);
        Some(key)
    }
}
