//! Least-squares fits of the range models to (area, distance) samples: polynomials solved
//! directly, the others by Levenberg-Marquardt from several starting points, keeping the
//! lowest SSE.
//!
//! Starting points come from "variable projection" grids: every model here is linear in some
//! coefficients once the others are fixed (`a` of `a*exp(b*x)` once `b` is), so for a grid
//! of the nonlinear ones the linear ones are solved exactly and the best few grid points,
//! plus the classical linearised fits (log-linear for exp1/power1, Levi's linearisation for
//! rat12, exponential peeling for exp2), go to Levenberg-Marquardt.

use levenberg_marquardt::{LeastSquaresProblem, LevenbergMarquardt};
use nalgebra::storage::Owned;
use nalgebra::{DMatrix, DVector, Dyn};

use super::models::Model;
use super::RangeSample;

/// One model fitted to samples, coefficients in the samples' units (MATLAB's order).
#[derive(Debug, Clone, PartialEq)]
pub struct Fit {
    /// Which model.
    pub model: Model,
    /// Its coefficients, for area in px^2 and distance in metres.
    pub coefficients: Vec<f64>,
    /// Sum of squared residuals (model - measured), m^2.
    pub sse: f64,
    /// `sqrt(SSE / (n - k))` as MATLAB's curve-fitting toolbox reports it; `None` when
    /// `n <= k` (no degrees of freedom left).
    pub rmse: Option<f64>,
    /// Number of samples fitted.
    pub n: usize,
}

impl Fit {
    /// The modelled distance for a marker of `area_px` square pixels, metres.
    pub fn predict_m(&self, area_px: f64) -> f64 {
        self.model.eval(&self.coefficients, area_px)
    }
}

/// Why a model could not be fitted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum FitError {
    /// Fewer samples than coefficients: the model is underdetermined.
    #[error("{model} has {needed} coefficients and cannot be fitted to {got} points")]
    TooFewPoints {
        /// The model.
        model: Model,
        /// Its number of coefficients.
        needed: usize,
        /// Samples given.
        got: usize,
    },
    /// A power model's `ln x` needs positive areas.
    #[error("{model} needs positive areas, but sample {index} has area {area_px} px^2")]
    NonPositiveArea {
        /// The model.
        model: Model,
        /// Zero-based sample index.
        index: usize,
        /// Its area.
        area_px: f64,
    },
    /// A sample is NaN or infinite.
    #[error("sample {index} is not finite (area {area_px} px^2, distance {distance_m} m)")]
    NonFinite {
        /// Zero-based sample index.
        index: usize,
        /// Its area.
        area_px: f64,
        /// Its distance.
        distance_m: f64,
    },
    /// No start led to finite coefficients (a singular design, e.g. all areas equal).
    #[error("{model}: no starting point gave a finite fit (are all areas the same?)")]
    NoFiniteFit {
        /// The model.
        model: Model,
    },
}

impl FitError {
    /// The model this error is about, if it is about one.
    pub fn model(&self) -> Option<Model> {
        match self {
            FitError::TooFewPoints { model, .. }
            | FitError::NonPositiveArea { model, .. }
            | FitError::NoFiniteFit { model } => Some(*model),
            FitError::NonFinite { .. } => None,
        }
    }
}

/// Fits `model` to `samples` by least squares on the distance residuals.
pub fn fit(model: Model, samples: &[RangeSample]) -> Result<Fit, FitError> {
    for (index, s) in samples.iter().enumerate() {
        if !(s.area_px.is_finite() && s.distance_m.is_finite()) {
            return Err(FitError::NonFinite {
                index,
                area_px: s.area_px,
                distance_m: s.distance_m,
            });
        }
        if model.needs_positive_x() && s.area_px <= 0.0 {
            return Err(FitError::NonPositiveArea {
                model,
                index,
                area_px: s.area_px,
            });
        }
    }
    let k = model.coefficient_count();
    let n = samples.len();
    if n < k {
        return Err(FitError::TooFewPoints {
            model,
            needed: k,
            got: n,
        });
    }
    let scale = samples
        .iter()
        .map(|s| s.area_px.abs())
        .fold(0.0, f64::max)
        .max(f64::MIN_POSITIVE);
    let data = Scaled {
        x: samples.iter().map(|s| s.area_px / scale).collect(),
        y: samples.iter().map(|s| s.distance_m).collect(),
    };
    let scaled = match model.poly_degree() {
        Some(degree) => solve_linear(&poly_basis(&data.x, degree), &data.y)
            .filter(|c| c.iter().all(|v| v.is_finite())),
        None => refine_best(model, &data, &starts(model, &data)),
    }
    .ok_or(FitError::NoFiniteFit { model })?;
    let mut coefficients = model.unscale(&scaled, scale);
    if model == Model::Exp2 {
        canonical_exp2(&mut coefficients);
    }
    let sse = samples
        .iter()
        .map(|s| (model.eval(&coefficients, s.area_px) - s.distance_m).powi(2))
        .sum::<f64>();
    if !(sse.is_finite() && coefficients.iter().all(|c| c.is_finite())) {
        return Err(FitError::NoFiniteFit { model });
    }
    Ok(Fit {
        model,
        rmse: rmse(sse, n, k),
        coefficients,
        sse,
        n,
    })
}

/// MATLAB's RMSE ("standard error of the regression"): `sqrt(SSE / (n - k))`, undefined when
/// no degrees of freedom are left.
pub fn rmse(sse: f64, n: usize, k: usize) -> Option<f64> {
    (n > k).then(|| (sse / (n - k) as f64).sqrt())
}

/// exp2 is symmetric in its two terms; report the faster-varying term (smaller `b`) first
/// so that fits of the same data read the same.
fn canonical_exp2(c: &mut [f64]) {
    if c[1] > c[3] {
        c.swap(0, 2);
        c.swap(1, 3);
    }
}

/// Samples with `x` scaled to at most 1 in magnitude.
struct Scaled {
    x: Vec<f64>,
    y: Vec<f64>,
}

impl Scaled {
    fn sse(&self, model: Model, c: &[f64]) -> f64 {
        let sse = self
            .x
            .iter()
            .zip(&self.y)
            .map(|(&x, &y)| (model.eval(c, x) - y).powi(2))
            .sum::<f64>();
        if sse.is_nan() {
            f64::INFINITY
        } else {
            sse
        }
    }
}

/// Least-squares solution of `design * c = y` by SVD (rank-deficient designs get the
/// minimum-norm solution rather than a failure), or `None` if it is not finite.
fn solve_linear(design: &DMatrix<f64>, y: &[f64]) -> Option<Vec<f64>> {
    if design.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let rhs = DVector::from_column_slice(y);
    let svd = design.clone().svd(true, true);
    let max_sv = svd.singular_values.max();
    let c = svd.solve(&rhs, max_sv * 1e-13).ok()?;
    c.iter()
        .all(|v| v.is_finite())
        .then(|| c.as_slice().to_vec())
}

fn poly_basis(x: &[f64], degree: usize) -> DMatrix<f64> {
    DMatrix::from_fn(x.len(), degree + 1, |i, j| x[i].powi((degree - j) as i32))
}

/// Exponent grid for exp models in scaled units (`x` in (0, 1]).
const EXP_RATES: [f64; 19] = [
    -30.0, -20.0, -10.0, -6.0, -4.0, -3.0, -2.0, -1.0, -0.5, -0.2, -0.05, 0.05, 0.2, 0.5, 1.0, 2.0,
    4.0, 6.0, 10.0,
];

/// Exponent grid for power models (scale-free).
const POWERS: [f64; 16] = [
    -3.0, -2.5, -2.0, -1.5, -1.0, -0.75, -0.5, -0.33, -0.25, -0.1, 0.1, 0.25, 0.5, 1.0, 2.0, 3.0,
];

/// Denominator grids for rat12 in scaled units.
const RAT_Q1: [f64; 7] = [-0.5, 0.0, 0.01, 0.1, 0.5, 2.0, 10.0];
const RAT_Q2: [f64; 8] = [0.0, 1e-5, 1e-4, 1e-3, 0.01, 0.1, 1.0, 10.0];

/// How many of the best grid starts go on to Levenberg-Marquardt.
const GRID_STARTS: usize = 6;

/// Starting coefficients (scaled units) for a nonlinear model.
fn starts(model: Model, d: &Scaled) -> Vec<Vec<f64>> {
    let mut grid: Vec<Vec<f64>> = Vec::new();
    let mut classic: Vec<Vec<f64>> = Vec::new();
    let n = d.x.len();
    match model {
        Model::Exp1 => {
            for &b in &EXP_RATES {
                let basis = DMatrix::from_fn(n, 1, |i, _| (b * d.x[i]).exp());
                if let Some(a) = solve_linear(&basis, &d.y) {
                    grid.push(vec![a[0], b]);
                }
            }
            classic.extend(log_linear(&d.x, &d.y, false));
        }
        Model::Power1 => {
            for &b in &POWERS {
                let basis = DMatrix::from_fn(n, 1, |i, _| d.x[i].powf(b));
                if let Some(a) = solve_linear(&basis, &d.y) {
                    grid.push(vec![a[0], b]);
                }
            }
            classic.extend(log_linear(&d.x, &d.y, true));
        }
        Model::Power2 => {
            for &b in &POWERS {
                let basis =
                    DMatrix::from_fn(n, 2, |i, j| if j == 0 { d.x[i].powf(b) } else { 1.0 });
                if let Some(ac) = solve_linear(&basis, &d.y) {
                    grid.push(vec![ac[0], b, ac[1]]);
                }
            }
            classic.extend(log_linear(&d.x, &d.y, true).map(|ab| vec![ab[0], ab[1], 0.0]));
        }
        Model::Exp2 => {
            for (i, &b) in EXP_RATES.iter().enumerate() {
                for &rate_d in &EXP_RATES[i + 1..] {
                    let basis = DMatrix::from_fn(n, 2, |r, j| {
                        (if j == 0 { b } else { rate_d } * d.x[r]).exp()
                    });
                    if let Some(ac) = solve_linear(&basis, &d.y) {
                        grid.push(vec![ac[0], b, ac[1], rate_d]);
                    }
                }
            }
            classic.extend(exp_peeling(d));
        }
        Model::Rat12 => {
            for &q1 in &RAT_Q1 {
                for &q2 in &RAT_Q2 {
                    let den: Vec<f64> = d.x.iter().map(|&x| x * x + q1 * x + q2).collect();
                    // A pole inside the data is no place to start from.
                    if den.iter().any(|&v| v <= 0.0) {
                        continue;
                    }
                    let basis = DMatrix::from_fn(n, 2, |i, j| {
                        if j == 0 {
                            d.x[i] / den[i]
                        } else {
                            1.0 / den[i]
                        }
                    });
                    if let Some(p) = solve_linear(&basis, &d.y) {
                        grid.push(vec![p[0], p[1], q1, q2]);
                    }
                }
            }
            // Levi: y*(x^2 + q1*x + q2) = p1*x + p2 is linear in all four coefficients.
            let basis = DMatrix::from_fn(n, 4, |i, j| {
                let (x, y) = (d.x[i], d.y[i]);
                [x, 1.0, -x * y, -y][j]
            });
            let rhs: Vec<f64> = d.x.iter().zip(&d.y).map(|(&x, &y)| y * x * x).collect();
            classic.extend(solve_linear(&basis, &rhs));
        }
        Model::Poly1 | Model::Poly2 | Model::Poly3 => {}
    }
    let mut ranked: Vec<(f64, Vec<f64>)> =
        grid.into_iter().map(|c| (d.sse(model, &c), c)).collect();
    ranked.sort_by(|a, b| a.0.total_cmp(&b.0));
    ranked.truncate(GRID_STARTS);
    classic.extend(ranked.into_iter().map(|(_, c)| c));
    classic.retain(|c| c.iter().all(|v| v.is_finite()));
    classic
}

/// `ln y = ln a + b * t` with `t = x` (exp1) or `t = ln x` (power1), on the samples where
/// the logarithms exist; the sign of `a` follows the majority of `y`.
fn log_linear(x: &[f64], y: &[f64], log_x: bool) -> Option<Vec<f64>> {
    let sign = if y.iter().filter(|&&v| v < 0.0).count() * 2 > y.len() {
        -1.0
    } else {
        1.0
    };
    let (t, ly): (Vec<f64>, Vec<f64>) = x
        .iter()
        .zip(y)
        .filter(|(&xi, &yi)| sign * yi > 0.0 && (!log_x || xi > 0.0))
        .map(|(&xi, &yi)| (if log_x { xi.ln() } else { xi }, (sign * yi).ln()))
        .unzip();
    if t.len() < 2 {
        return None;
    }
    let basis = DMatrix::from_fn(t.len(), 2, |i, j| if j == 0 { 1.0 } else { t[i] });
    let c = solve_linear(&basis, &ly)?;
    Some(vec![sign * c[0].exp(), c[1]])
}

/// Exponential peeling: the slower term dominates at the larger `x` (for decaying data), so
/// fit exp1 there, subtract it, and fit exp1 to what is left at the smaller `x`.
fn exp_peeling(d: &Scaled) -> Vec<Vec<f64>> {
    let mut order: Vec<usize> = (0..d.x.len()).collect();
    order.sort_by(|&a, &b| d.x[a].total_cmp(&d.x[b]));
    let half = order.len() / 2;
    let (low, high) = order.split_at(half);
    let pick = |idx: &[usize], v: &[f64]| idx.iter().map(|&i| v[i]).collect::<Vec<f64>>();
    let mut out = Vec::new();
    for (tail, head) in [(high, low), (low, high)] {
        let Some(slow) = log_linear(&pick(tail, &d.x), &pick(tail, &d.y), false) else {
            continue;
        };
        let rest: Vec<f64> = head
            .iter()
            .map(|&i| d.y[i] - slow[0] * (slow[1] * d.x[i]).exp())
            .collect();
        if let Some(fast) = log_linear(&pick(head, &d.x), &rest, false) {
            out.push(vec![fast[0], fast[1], slow[0], slow[1]]);
        }
        // And the one-term fit split in two, a start that needs no structure in the data.
        out.push(vec![
            slow[0] / 2.0,
            slow[1] * 1.5,
            slow[0] / 2.0,
            slow[1] * 0.5,
        ]);
    }
    out
}

/// Runs Levenberg-Marquardt from every start and keeps the lowest SSE (starts included,
/// should every refinement fail).
fn refine_best(model: Model, d: &Scaled, starts: &[Vec<f64>]) -> Option<Vec<f64>> {
    let mut best: Option<(f64, Vec<f64>)> = None;
    let lm = LevenbergMarquardt::new()
        .with_ftol(1e-15)
        .with_xtol(1e-15)
        .with_gtol(1e-15)
        .with_patience(400);
    for start in starts {
        let problem = Curve {
            model,
            x: &d.x,
            y: &d.y,
            c: DVector::from_column_slice(start),
        };
        let (problem, _report) = lm.minimize(problem);
        for candidate in [problem.c.as_slice(), start.as_slice()] {
            let sse = d.sse(model, candidate);
            if sse.is_finite() && best.as_ref().is_none_or(|(b, _)| sse < *b) {
                best = Some((sse, candidate.to_vec()));
            }
        }
    }
    best.map(|(_, c)| c)
}

/// The least-squares problem of one model on scaled samples, for the `levenberg-marquardt`
/// crate (MINPACK's trust-region LM).
struct Curve<'a> {
    model: Model,
    x: &'a [f64],
    y: &'a [f64],
    c: DVector<f64>,
}

impl LeastSquaresProblem<f64, Dyn, Dyn> for Curve<'_> {
    type ResidualStorage = Owned<f64, Dyn>;
    type JacobianStorage = Owned<f64, Dyn, Dyn>;
    type ParameterStorage = Owned<f64, Dyn>;

    fn set_params(&mut self, c: &DVector<f64>) {
        self.c.copy_from(c);
    }

    fn params(&self) -> DVector<f64> {
        self.c.clone()
    }

    fn residuals(&self) -> Option<DVector<f64>> {
        let c = self.c.as_slice();
        Some(DVector::from_iterator(
            self.x.len(),
            self.x
                .iter()
                .zip(self.y)
                .map(|(&x, &y)| self.model.eval(c, x) - y),
        ))
    }

    fn jacobian(&self) -> Option<DMatrix<f64>> {
        let c = self.c.as_slice();
        let k = c.len();
        let mut jac = DMatrix::zeros(self.x.len(), k);
        let mut row = vec![0.0; k];
        for (i, &x) in self.x.iter().enumerate() {
            self.model.gradient(c, x, &mut row);
            for (j, &g) in row.iter().enumerate() {
                jac[(i, j)] = g;
            }
        }
        jac.iter().all(|v| v.is_finite()).then_some(jac)
    }
}
