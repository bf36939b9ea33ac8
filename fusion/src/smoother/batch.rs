//! Batch optimization of a whole graph: sparse Gauss-Newton and Levenberg-Marquardt.
//!
//! Both build `H = JᵀJ` directly in faer's sparse form (see [`super::linear`]); the symbolic
//! Cholesky factorization with its AMD ordering is computed once, since the pattern does not
//! change between iterations, and every iteration (and every LM retry with another λ) is only a
//! numeric refactorization. Parameters and stopping rules are GTSAM's defaults, so iteration
//! counts and final errors compare one to one.

use super::factor::{Linearized, Values};
use super::graph::{factor_indices, pattern, FactorGraph, MissingKey};
use super::linear::{Cholesky, LinearError, NormalEquations, Ordering};

/// Why optimization could not run.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SolveError {
    /// A factor uses a variable that has no value.
    #[error(transparent)]
    MissingKey(#[from] MissingKey),
    /// The linear system of an iteration could not be factorized or solved.
    #[error(transparent)]
    Linear(#[from] LinearError),
    /// There is nothing to solve for: no variables (or, for the smoother, no pose yet).
    #[error("the graph has no variables")]
    Empty,
    /// An incremental update brought a value for a variable the smoother already has.
    #[error("variable {0} is already in the smoother")]
    Duplicate(super::factor::Key),
    /// A covariance was asked for a variable the graph does not have.
    #[error("no variable {0}")]
    UnknownKey(super::factor::Key),
}

/// Levenberg-Marquardt parameters (defaults: GTSAM's `LevenbergMarquardtParams`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LmParams {
    /// Most iterations (linearizations) before stopping unconverged.
    pub max_iterations: usize,
    /// Converged when an accepted step lowers the error by at most this fraction of it.
    pub relative_error_tol: f64,
    /// Converged when an accepted step lowers the error by at most this much.
    pub absolute_error_tol: f64,
    /// The damping λ of the first iteration.
    pub lambda_initial: f64,
    /// λ is divided by this after an accepted step, multiplied by it after a rejected one.
    pub lambda_factor: f64,
    /// An iteration that must raise λ to this without an accepted step ends the solve.
    pub lambda_upper_bound: f64,
    /// λ is never lowered below this.
    pub lambda_lower_bound: f64,
    /// A step is accepted when the actual error decrease exceeds this fraction of the
    /// decrease the linearized model predicted.
    pub min_model_fidelity: f64,
}

impl Default for LmParams {
    fn default() -> Self {
        Self {
            max_iterations: 100,
            relative_error_tol: 1e-5,
            absolute_error_tol: 1e-5,
            lambda_initial: 1e-5,
            lambda_factor: 10.0,
            lambda_upper_bound: 1e5,
            lambda_lower_bound: 0.0,
            min_model_fidelity: 1e-3,
        }
    }
}

/// The outcome of an optimization.
#[derive(Debug, Clone, PartialEq)]
pub struct SolveReport {
    /// The estimate the solve ended at.
    pub values: Values,
    /// The graph's error `0.5 Σ ‖R e‖²` at the initial values.
    pub initial_error: f64,
    /// The graph's error at `values`.
    pub final_error: f64,
    /// Iterations run (linearizations, whether or not their step was accepted).
    pub iterations: usize,
}

/// GTSAM's `checkConvergence`: stop when the error decrease is small in absolute or relative
/// terms (or the error rose, which the caller handles by not accepting the step).
pub fn converged(params: &LmParams, current: f64, new: f64) -> bool {
    let abs = current - new;
    let rel = if current > 0.0 { abs / current } else { 0.0 };
    new <= 0.0 || abs <= params.absolute_error_tol || rel <= params.relative_error_tol
}

/// Linearizes every factor at `values` into `ne`; returns the linearizations.
pub(crate) fn assemble(
    graph: &FactorGraph,
    values: &Values,
    idx: &[[usize; 2]],
    ne: &mut NormalEquations,
    lins: &mut Vec<Linearized>,
) -> Result<(), MissingKey> {
    ne.clear();
    lins.clear();
    for (i, f) in graph.factors.iter().enumerate() {
        let lin = f.linearize(values).ok_or(MissingKey {
            factor: i,
            key: f.keys()[0],
        })?;
        ne.add(i, &idx[i][..f.keys().len()], &lin);
        lins.push(lin);
    }
    Ok(())
}

/// `values ⊕ delta` for the scalar vector `delta` in insertion order.
pub fn retract(values: &Values, delta: &[f64]) -> Values {
    let mut out = values.clone();
    let mut o = 0;
    for (i, v) in values.values_slice().iter().enumerate() {
        let d = v.dim();
        out.set_at(i, v.retract(&delta[o..o + d]));
        o += d;
    }
    out
}

/// `0.5 ‖A δ + b‖²` of the linearized graph, minus `0.5 ‖b‖²`, from `g` and `H`:
/// `gᵀδ + 0.5 δᵀHδ` where `ne.rhs = -g` holds the undamped gradient.
fn linear_cost_change(ne: &NormalEquations, neg_g: &[f64], delta: &[f64], lambda: f64) -> f64 {
    let gd: f64 = neg_g.iter().zip(delta).map(|(a, b)| -a * b).sum();
    // ne holds H + λI; remove the damping from the quadratic form.
    let dd: f64 = delta.iter().map(|x| x * x).sum();
    -(gd + 0.5 * (ne.quadratic_form(delta) - lambda * dd))
}

/// Levenberg-Marquardt from `initial` (GTSAM's schedule: λ I damping, λ ÷ 10 after a step the
/// linear model predicted well, × 10 and retry otherwise, stop at λ ≥ 1e5).
pub fn levenberg_marquardt(
    graph: &FactorGraph,
    initial: &Values,
    params: &LmParams,
) -> Result<SolveReport, SolveError> {
    if initial.is_empty() {
        return Err(SolveError::Empty);
    }
    graph.check(initial)?;
    let (idx, _) = factor_indices(&graph.factors, initial)?;
    let mut ne = pattern(&graph.factors, initial)?;
    let mut chol = Cholesky::analyze(&ne, &Ordering::Amd)?;
    let mut lins = Vec::with_capacity(graph.factors.len());
    let mut values = initial.clone();
    let initial_error = graph.error(&values);
    let mut error = initial_error;
    let mut lambda = params.lambda_initial;
    let mut iterations = 0;
    let mut delta = vec![0.0; ne.n()];
    while iterations < params.max_iterations {
        assemble(graph, &values, &idx, &mut ne, &mut lins)?;
        let base = ne.values.clone();
        let neg_g = ne.rhs.clone();
        let mut accepted = None;
        loop {
            ne.values.copy_from_slice(&base);
            ne.add_diagonal(lambda);
            let solved = match chol.factorize(&ne) {
                Ok(()) => {
                    delta.copy_from_slice(&neg_g);
                    chol.solve_in_place(&mut delta, 1);
                    true
                }
                Err(LinearError::Indefinite) => false,
                Err(e) => return Err(e.into()),
            };
            if solved {
                let candidate = retract(&values, &delta);
                let new_error = graph.error(&candidate);
                let predicted = linear_cost_change(&ne, &neg_g, &delta, lambda);
                let actual = error - new_error;
                // GTSAM's test: the step is good when the nonlinear decrease is a fair share of
                // the decrease the linear model promised.
                let good = if predicted > f64::EPSILON {
                    actual / predicted > params.min_model_fidelity
                } else {
                    actual >= 0.0
                };
                if new_error.is_finite() && good {
                    lambda = (lambda / params.lambda_factor).max(params.lambda_lower_bound);
                    accepted = Some((candidate, new_error));
                    break;
                }
            }
            lambda *= params.lambda_factor;
            if lambda >= params.lambda_upper_bound {
                break;
            }
        }
        iterations += 1;
        match accepted {
            Some((candidate, new_error)) => {
                let done = converged(params, error, new_error);
                values = candidate;
                error = new_error;
                if done {
                    break;
                }
            }
            None => break,
        }
    }
    Ok(SolveReport {
        values,
        initial_error,
        final_error: error,
        iterations,
    })
}

/// Gauss-Newton from `initial` with GTSAM's stopping rule (same tolerances as LM).
pub fn gauss_newton(
    graph: &FactorGraph,
    initial: &Values,
    params: &LmParams,
) -> Result<SolveReport, SolveError> {
    if initial.is_empty() {
        return Err(SolveError::Empty);
    }
    graph.check(initial)?;
    let (idx, _) = factor_indices(&graph.factors, initial)?;
    let mut ne = pattern(&graph.factors, initial)?;
    let mut chol = Cholesky::analyze(&ne, &Ordering::Amd)?;
    let mut lins = Vec::new();
    let mut values = initial.clone();
    let initial_error = graph.error(&values);
    let mut error = initial_error;
    let mut iterations = 0;
    while iterations < params.max_iterations {
        assemble(graph, &values, &idx, &mut ne, &mut lins)?;
        chol.factorize(&ne)?;
        let mut delta = ne.rhs.clone();
        chol.solve_in_place(&mut delta, 1);
        values = retract(&values, &delta);
        let new_error = graph.error(&values);
        iterations += 1;
        let done = converged(params, error, new_error);
        error = new_error;
        if done {
            break;
        }
    }
    Ok(SolveReport {
        values,
        initial_error,
        final_error: error,
        iterations,
    })
}
