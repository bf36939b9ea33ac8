//! Noise models: how a factor's residual is weighted.
//!
//! A Gaussian model keeps the upper-triangular square-root information `R` (`RᵀR = Λ = Σ⁻¹`);
//! whitening multiplies residual and Jacobians by `R`, so the factor's error is
//! `0.5 ‖R e‖²` (GTSAM's convention). A robust model wraps a Gaussian with an M-estimator and is
//! solved by iteratively reweighted least squares: at each linearization the whitened rows are
//! scaled by `sqrt(w(‖R e‖))`, which makes the Gauss-Newton normal equations those of the
//! robust cost at that point.

use nalgebra::{DMatrix, DVector};
use thiserror::Error;

/// Why a matrix cannot serve as a noise model.
#[derive(Debug, Error, Clone, PartialEq)]
pub enum NoiseError {
    /// The matrix has no Cholesky factorisation.
    #[error("{what} matrix is not positive definite")]
    NotPositiveDefinite {
        /// Which matrix it was given as: `"information"` or `"covariance"`.
        what: &'static str,
    },
    /// The matrix holds a NaN or an infinity.
    #[error("{what} matrix has a non-finite entry")]
    NotFinite {
        /// Which matrix it was given as: `"information"` or `"covariance"`.
        what: &'static str,
    },
    /// A standard deviation (the one given) that is zero, negative, NaN or infinite.
    #[error("sigma {0} is not a positive finite number")]
    BadSigma(f64),
}

/// An M-estimator: downweights residuals far beyond `k` whitened sigmas.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Robust {
    /// Quadratic within `k`, linear beyond (GTSAM's default k = 1.345).
    Huber {
        /// The threshold, whitened sigmas.
        k: f64,
    },
    /// `k²/2 · ln(1 + x²/k²)`: outliers barely pull at all.
    Cauchy {
        /// The scale, whitened sigmas.
        k: f64,
    },
}

impl Robust {
    /// The loss of a whitened residual norm `x` (equal to `x²/2` for small `x`).
    pub fn loss(&self, x: f64) -> f64 {
        match *self {
            Robust::Huber { k } => {
                if x <= k {
                    0.5 * x * x
                } else {
                    k * x - 0.5 * k * k
                }
            }
            Robust::Cauchy { k } => 0.5 * k * k * (1.0 + x * x / (k * k)).ln(),
        }
    }

    /// The IRLS weight `ρ'(x)/x`.
    pub fn weight(&self, x: f64) -> f64 {
        match *self {
            Robust::Huber { k } => {
                if x <= k {
                    1.0
                } else {
                    k / x
                }
            }
            Robust::Cauchy { k } => 1.0 / (1.0 + x * x / (k * k)),
        }
    }
}

/// A factor's noise model: Gaussian, optionally made robust.
#[derive(Debug, Clone, PartialEq)]
pub struct NoiseModel {
    /// Upper-triangular square-root information, `RᵀR = Σ⁻¹`.
    sqrt_info: DMatrix<f64>,
    robust: Option<Robust>,
}

impl NoiseModel {
    /// A Gaussian from its information matrix `Λ = Σ⁻¹` (symmetric, positive definite).
    pub fn from_information(info: DMatrix<f64>) -> Result<Self, NoiseError> {
        check_finite(&info, "information")?;
        let sym = (&info + info.transpose()) * 0.5;
        let chol = sym.cholesky().ok_or(NoiseError::NotPositiveDefinite {
            what: "information",
        })?;
        // Λ = L Lᵀ, so R = Lᵀ is upper triangular with RᵀR = Λ.
        Ok(Self {
            sqrt_info: chol.l().transpose(),
            robust: None,
        })
    }

    /// A Gaussian from its covariance matrix Σ (symmetric, positive definite).
    pub fn from_covariance(cov: DMatrix<f64>) -> Result<Self, NoiseError> {
        check_finite(&cov, "covariance")?;
        let sym = (&cov + cov.transpose()) * 0.5;
        let chol = sym
            .cholesky()
            .ok_or(NoiseError::NotPositiveDefinite { what: "covariance" })?;
        let info = chol.inverse();
        Self::from_information(info)
            .map_err(|_| NoiseError::NotPositiveDefinite { what: "covariance" })
    }

    /// A diagonal Gaussian from standard deviations.
    pub fn from_sigmas(sigmas: &[f64]) -> Result<Self, NoiseError> {
        if let Some(&s) = sigmas.iter().find(|s| !(s.is_finite() && **s > 0.0)) {
            return Err(NoiseError::BadSigma(s));
        }
        let r = DMatrix::from_diagonal(&DVector::from_iterator(
            sigmas.len(),
            sigmas.iter().map(|s| 1.0 / s),
        ));
        Ok(Self {
            sqrt_info: r,
            robust: None,
        })
    }

    /// The same Gaussian wrapped by an M-estimator.
    pub fn with_robust(mut self, robust: Robust) -> Self {
        self.robust = Some(robust);
        self
    }

    /// The residual dimension.
    pub fn dim(&self) -> usize {
        self.sqrt_info.nrows()
    }

    /// The square-root information `R`.
    pub fn sqrt_information(&self) -> &DMatrix<f64> {
        &self.sqrt_info
    }

    /// The information matrix `RᵀR`.
    pub fn information(&self) -> DMatrix<f64> {
        self.sqrt_info.transpose() * &self.sqrt_info
    }

    /// The M-estimator, if any.
    pub fn robust(&self) -> Option<Robust> {
        self.robust
    }

    /// `R e` into `out` (length = dim).
    pub fn whiten(&self, e: &[f64], out: &mut [f64]) {
        let n = self.dim();
        for (i, o) in out.iter_mut().enumerate().take(n) {
            // R is upper triangular: row i starts at column i.
            *o = (i..n).map(|j| self.sqrt_info[(i, j)] * e[j]).sum();
        }
    }

    /// The factor error of a raw residual: `0.5 ‖R e‖²`, or the robust loss of `‖R e‖`.
    pub fn error(&self, e: &[f64]) -> f64 {
        let mut w = [0.0; 3];
        self.whiten(e, &mut w[..self.dim()]);
        let sq: f64 = w[..self.dim()].iter().map(|v| v * v).sum();
        match self.robust {
            None => 0.5 * sq,
            Some(r) => r.loss(sq.sqrt()),
        }
    }

    /// The IRLS row scale `sqrt(w)` for a whitened residual; 1 for a plain Gaussian.
    pub fn row_scale(&self, whitened: &[f64]) -> f64 {
        match self.robust {
            None => 1.0,
            Some(r) => r
                .weight(whitened.iter().map(|v| v * v).sum::<f64>().sqrt())
                .sqrt(),
        }
    }
}

fn check_finite(m: &DMatrix<f64>, what: &'static str) -> Result<(), NoiseError> {
    if m.iter().all(|v| v.is_finite()) {
        Ok(())
    } else {
        Err(NoiseError::NotFinite { what })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn whitening_reproduces_mahalanobis_distance() {
        let cov = DMatrix::from_row_slice(3, 3, &[0.5, 0.1, 0.0, 0.1, 0.3, 0.05, 0.0, 0.05, 0.2]);
        let m = NoiseModel::from_covariance(cov.clone()).unwrap();
        let e = [0.3, -0.2, 0.1];
        let ev = DVector::from_row_slice(&e);
        let expected = 0.5 * (ev.transpose() * cov.try_inverse().unwrap() * &ev)[(0, 0)];
        assert!((m.error(&e) - expected).abs() < 1e-12);
        // R is upper triangular.
        let r = m.sqrt_information();
        assert!(r[(1, 0)] == 0.0 && r[(2, 0)] == 0.0 && r[(2, 1)] == 0.0);
    }

    #[test]
    fn rejects_indefinite_and_bad_sigmas() {
        let bad = DMatrix::from_row_slice(2, 2, &[1.0, 2.0, 2.0, 1.0]);
        assert!(NoiseModel::from_information(bad).is_err());
        assert!(NoiseModel::from_sigmas(&[0.1, 0.0]).is_err());
        assert!(NoiseModel::from_sigmas(&[0.1, f64::NAN]).is_err());
    }

    #[test]
    fn robust_losses_are_quadratic_near_zero_and_weights_consistent() {
        for r in [Robust::Huber { k: 1.345 }, Robust::Cauchy { k: 2.0 }] {
            assert!((r.loss(0.01) - 0.5e-4).abs() < 1e-9);
            // weight = ρ'(x)/x, checked numerically.
            for x in [0.5, 3.0, 10.0] {
                let d = (r.loss(x + 1e-6) - r.loss(x - 1e-6)) / 2e-6;
                assert!((d / x - r.weight(x)).abs() < 1e-6);
            }
        }
    }
}
