//! The eight curve families of the range-model calibration, named and parameterised as
//! MATLAB's curve-fitting toolbox names them (`y` = distance in metres, `x` = marker area in
//! px^2): their evaluation, Jacobians, and the change of coefficients when `x` is rescaled.

use std::fmt;
use std::str::FromStr;

/// One curve family, with MATLAB's coefficient order.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Model {
    /// `p1*x + p2`
    Poly1,
    /// `p1*x^2 + p2*x + p3`
    Poly2,
    /// `p1*x^3 + p2*x^2 + p3*x + p4`
    Poly3,
    /// `a*exp(b*x)`
    Exp1,
    /// `a*exp(b*x) + c*exp(d*x)`
    Exp2,
    /// `a*x^b`
    Power1,
    /// `a*x^b + c`
    Power2,
    /// `(p1*x + p2) / (x^2 + q1*x + q2)`: the thesis's range model.
    Rat12,
}

/// Largest exponent argument evaluated: `exp(709)` is near `f64::MAX`. A trial step that
/// asks for more gets a huge but finite value, which the optimiser rejects, instead of an
/// infinity that poisons its arithmetic.
const MAX_EXP_ARG: f64 = 700.0;

fn guarded_exp(t: f64) -> f64 {
    t.min(MAX_EXP_ARG).exp()
}

impl Model {
    /// Every model, in the order the report lists them.
    pub const ALL: [Model; 8] = [
        Model::Poly1,
        Model::Poly2,
        Model::Poly3,
        Model::Exp1,
        Model::Exp2,
        Model::Power1,
        Model::Power2,
        Model::Rat12,
    ];

    /// MATLAB's name (`"rat12"`).
    pub const fn name(self) -> &'static str {
        match self {
            Model::Poly1 => "poly1",
            Model::Poly2 => "poly2",
            Model::Poly3 => "poly3",
            Model::Exp1 => "exp1",
            Model::Exp2 => "exp2",
            Model::Power1 => "power1",
            Model::Power2 => "power2",
            Model::Rat12 => "rat12",
        }
    }

    /// The formula, as MATLAB prints it.
    pub const fn formula(self) -> &'static str {
        match self {
            Model::Poly1 => "p1*x + p2",
            Model::Poly2 => "p1*x^2 + p2*x + p3",
            Model::Poly3 => "p1*x^3 + p2*x^2 + p3*x + p4",
            Model::Exp1 => "a*exp(b*x)",
            Model::Exp2 => "a*exp(b*x) + c*exp(d*x)",
            Model::Power1 => "a*x^b",
            Model::Power2 => "a*x^b + c",
            Model::Rat12 => "(p1*x + p2) / (x^2 + q1*x + q2)",
        }
    }

    /// Coefficient names in MATLAB's order.
    pub const fn coefficient_names(self) -> &'static [&'static str] {
        match self {
            Model::Poly1 => &["p1", "p2"],
            Model::Poly2 => &["p1", "p2", "p3"],
            Model::Poly3 => &["p1", "p2", "p3", "p4"],
            Model::Exp1 | Model::Power1 => &["a", "b"],
            Model::Exp2 => &["a", "b", "c", "d"],
            Model::Power2 => &["a", "b", "c"],
            Model::Rat12 => &["p1", "p2", "q1", "q2"],
        }
    }

    /// Number of coefficients `k` (the `k` of RMSE = sqrt(SSE / (n - k))).
    pub const fn coefficient_count(self) -> usize {
        self.coefficient_names().len()
    }

    /// Polynomial degree, for the three polynomial models (solved linearly).
    pub const fn poly_degree(self) -> Option<usize> {
        match self {
            Model::Poly1 => Some(1),
            Model::Poly2 => Some(2),
            Model::Poly3 => Some(3),
            _ => None,
        }
    }

    /// Whether the model takes `ln x` (power models): only positive `x` is in its domain.
    pub const fn needs_positive_x(self) -> bool {
        matches!(self, Model::Power1 | Model::Power2)
    }

    /// The model's value at `x` with coefficients `c` (MATLAB's order).
    pub fn eval(self, c: &[f64], x: f64) -> f64 {
        match self {
            Model::Poly1 | Model::Poly2 | Model::Poly3 => c.iter().fold(0.0, |acc, &p| acc * x + p),
            Model::Exp1 => c[0] * guarded_exp(c[1] * x),
            Model::Exp2 => c[0] * guarded_exp(c[1] * x) + c[2] * guarded_exp(c[3] * x),
            Model::Power1 => c[0] * x.powf(c[1]),
            Model::Power2 => c[0] * x.powf(c[1]) + c[2],
            Model::Rat12 => (c[0] * x + c[1]) / (x * x + c[2] * x + c[3]),
        }
    }

    /// The partial derivatives of the model's value at `x` by each coefficient, into `out`
    /// (length [`Model::coefficient_count`]).
    pub fn gradient(self, c: &[f64], x: f64, out: &mut [f64]) {
        match self {
            Model::Poly1 | Model::Poly2 | Model::Poly3 => {
                let k = out.len();
                for (i, g) in out.iter_mut().enumerate() {
                    *g = x.powi((k - 1 - i) as i32);
                }
            }
            Model::Exp1 => {
                let e = guarded_exp(c[1] * x);
                out[0] = e;
                out[1] = c[0] * x * e;
            }
            Model::Exp2 => {
                let e1 = guarded_exp(c[1] * x);
                let e2 = guarded_exp(c[3] * x);
                out[0] = e1;
                out[1] = c[0] * x * e1;
                out[2] = e2;
                out[3] = c[2] * x * e2;
            }
            Model::Power1 | Model::Power2 => {
                let p = x.powf(c[1]);
                out[0] = p;
                out[1] = c[0] * p * x.ln();
                if self == Model::Power2 {
                    out[2] = 1.0;
                }
            }
            Model::Rat12 => {
                let num = c[0] * x + c[1];
                let den = x * x + c[2] * x + c[3];
                out[0] = x / den;
                out[1] = 1.0 / den;
                out[2] = -num * x / (den * den);
                out[3] = -num / (den * den);
            }
        }
    }

    /// Coefficients for `x` in original units from coefficients fitted against `x / scale`:
    /// the fit runs on areas scaled to about 1 (areas reach 1e5 px^2, and `x^3` or `x^2`
    /// terms of that size make the least-squares problem badly conditioned), while the
    /// report, like MATLAB's, is in the data's own units. The curve is the same function of
    /// `x`; only its coefficients change.
    pub fn unscale(self, c: &[f64], scale: f64) -> Vec<f64> {
        let s = scale;
        match self {
            Model::Poly1 | Model::Poly2 | Model::Poly3 => {
                let k = c.len();
                c.iter()
                    .enumerate()
                    .map(|(i, &p)| p / s.powi((k - 1 - i) as i32))
                    .collect()
            }
            Model::Exp1 => vec![c[0], c[1] / s],
            Model::Exp2 => vec![c[0], c[1] / s, c[2], c[3] / s],
            Model::Power1 => vec![c[0] / s.powf(c[1]), c[1]],
            Model::Power2 => vec![c[0] / s.powf(c[1]), c[1], c[2]],
            // Numerator and denominator both multiplied by s^2 keep the denominator monic.
            Model::Rat12 => vec![c[0] * s, c[1] * s * s, c[2] * s, c[3] * s * s],
        }
    }
}

impl fmt::Display for Model {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

/// A model name that is none of [`Model::ALL`].
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error(
    "unknown range model {name:?} (valid: poly1, poly2, poly3, exp1, exp2, power1, power2, rat12)"
)]
pub struct UnknownModel {
    /// The name as given.
    pub name: String,
}

impl FromStr for Model {
    type Err = UnknownModel;

    fn from_str(s: &str) -> Result<Model, UnknownModel> {
        let lower = s.trim().to_ascii_lowercase();
        Model::ALL
            .into_iter()
            .find(|m| m.name() == lower)
            .ok_or_else(|| UnknownModel {
                name: s.trim().to_string(),
            })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gradients_match_finite_differences() {
        let coefficients: [(Model, &[f64]); 8] = [
            (Model::Poly1, &[0.3, -1.0]),
            (Model::Poly2, &[0.3, -1.0, 2.0]),
            (Model::Poly3, &[0.3, -1.0, 2.0, 0.5]),
            (Model::Exp1, &[2.0, -0.7]),
            (Model::Exp2, &[2.0, -0.7, 1.0, 0.2]),
            (Model::Power1, &[2.0, -0.7]),
            (Model::Power2, &[2.0, -0.7, 0.4]),
            (Model::Rat12, &[0.6, 0.4, 0.7, 0.08]),
        ];
        for (model, c) in coefficients {
            let x = 0.8;
            let mut g = vec![0.0; model.coefficient_count()];
            model.gradient(c, x, &mut g);
            for i in 0..c.len() {
                let h = 1e-6;
                let (mut up, mut down) = (c.to_vec(), c.to_vec());
                up[i] += h;
                down[i] -= h;
                let numeric = (model.eval(&up, x) - model.eval(&down, x)) / (2.0 * h);
                assert!(
                    (numeric - g[i]).abs() <= 1e-6 * (1.0 + g[i].abs()),
                    "{model} d/d{}: analytic {} numeric {numeric}",
                    model.coefficient_names()[i],
                    g[i]
                );
            }
        }
    }

    #[test]
    fn unscaled_coefficients_give_the_same_curve() {
        let scale = 1.5e5;
        let scaled: [(Model, &[f64]); 8] = [
            (Model::Poly1, &[0.3, -1.0]),
            (Model::Poly2, &[0.3, -1.0, 2.0]),
            (Model::Poly3, &[0.3, -1.0, 2.0, 0.5]),
            (Model::Exp1, &[2.0, -0.7]),
            (Model::Exp2, &[2.0, -0.7, 1.0, 0.2]),
            (Model::Power1, &[2.0, -0.7]),
            (Model::Power2, &[2.0, -0.7, 0.4]),
            (Model::Rat12, &[0.6, 0.4, 0.7, 0.08]),
        ];
        for (model, c) in scaled {
            let original = model.unscale(c, scale);
            for x in [1e3, 4e4, 1.5e5] {
                let want = model.eval(c, x / scale);
                let got = model.eval(&original, x);
                assert!(
                    (want - got).abs() <= 1e-9 * (1.0 + want.abs()),
                    "{model} at {x}"
                );
            }
        }
    }

    #[test]
    fn names_round_trip() {
        for m in Model::ALL {
            assert_eq!(m.name().parse::<Model>(), Ok(m));
            assert_eq!(m.coefficient_names().len(), m.coefficient_count());
        }
        assert!("rat21".parse::<Model>().is_err());
    }
}
