//! How a calibration is shown: the text table, the stable JSON, and the `[markers]` TOML
//! that puts the fitted range model into a cart configuration.

use std::fmt::Write as _;

use serde::Serialize;

use super::{Calibration, Fit, Model, Verification};

/// The `--json` document: `{"n":..,"models":[{"name":..,"coefficients":[..],"sse":..,
/// "rmse":..}],"best":..}`, plus the models that could not be fitted and, after `--verify`,
/// the held-out check.
#[derive(Debug, Serialize)]
pub struct JsonReport<'a> {
    /// Number of samples fitted.
    pub n: usize,
    /// One entry per fitted model.
    pub models: Vec<JsonModel<'a>>,
    /// Name of the lowest-RMSE model (`null` if none has an RMSE).
    pub best: Option<&'static str>,
    /// Models that could not be fitted.
    pub not_fitted: Vec<JsonNotFitted>,
    /// The best model on the held-out pairs.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub verify: Option<JsonVerify>,
}

/// One fitted model in [`JsonReport`].
#[derive(Debug, Serialize)]
pub struct JsonModel<'a> {
    /// MATLAB's name.
    pub name: &'static str,
    /// Coefficients in MATLAB's order, for area in px^2 and distance in metres.
    pub coefficients: &'a [f64],
    /// Sum of squared residuals, m^2.
    pub sse: f64,
    /// `sqrt(SSE / (n - k))`, `null` when `n <= k`.
    pub rmse: Option<f64>,
}

/// A model that could not be fitted, in [`JsonReport`].
#[derive(Debug, Serialize)]
pub struct JsonNotFitted {
    /// MATLAB's name (`null` for a problem with the data itself).
    pub name: Option<&'static str>,
    /// Why.
    pub reason: String,
}

/// The held-out check in [`JsonReport`].
#[derive(Debug, Serialize)]
pub struct JsonVerify {
    /// The model checked.
    pub model: &'static str,
    /// Number of held-out pairs.
    pub n: usize,
    /// Mean residual (predicted - true), metres.
    pub mu_m: f64,
    /// Standard deviation of the residuals, metres.
    pub sigma_m: f64,
    /// Largest absolute residual, metres.
    pub max_abs_m: f64,
    /// Residual per pair, metres.
    pub residuals_m: Vec<f64>,
}

/// The JSON report of `calibration` (and `verification`).
pub fn json_report<'a>(
    calibration: &'a Calibration,
    verification: Option<&Verification>,
) -> JsonReport<'a> {
    JsonReport {
        n: calibration.n,
        models: calibration
            .fits
            .iter()
            .map(|f| JsonModel {
                name: f.model.name(),
                coefficients: &f.coefficients,
                sse: f.sse,
                rmse: f.rmse,
            })
            .collect(),
        best: calibration.best().map(|f| f.model.name()),
        not_fitted: calibration
            .not_fitted
            .iter()
            .map(|e| JsonNotFitted {
                name: e.model().map(Model::name),
                reason: e.to_string(),
            })
            .collect(),
        verify: verification.map(|v| JsonVerify {
            model: v.model.name(),
            n: v.n,
            mu_m: v.mu_m,
            sigma_m: v.sigma_m,
            max_abs_m: v.max_abs_m,
            residuals_m: v.residuals_m.clone(),
        }),
    }
}

/// The text table: model / coefficients / SSE / RMSE, one line per model, then the best.
pub fn table(calibration: &Calibration, verification: Option<&Verification>) -> String {
    let mut out = String::new();
    let _ = writeln!(
        out,
        "{} pairs (distance_m = f(area_px)); RMSE = sqrt(SSE / (n - k))",
        calibration.n
    );
    let _ = writeln!(
        out,
        "{:<7} {:<78} {:>12} {:>12}",
        "model", "coefficients", "SSE", "RMSE"
    );
    for model in Model::ALL {
        if let Some(f) = calibration.get(model) {
            let rmse = match f.rmse {
                Some(r) => format!("{r:.6}"),
                None => format!("none (n={} <= k={})", f.n, model.coefficient_count()),
            };
            let _ = writeln!(
                out,
                "{:<7} {:<78} {:>12.6e} {:>12}",
                model.name(),
                coefficients_text(f),
                f.sse,
                rmse
            );
        } else if let Some(e) = calibration
            .not_fitted
            .iter()
            .find(|e| e.model() == Some(model))
        {
            let _ = writeln!(out, "{:<7} not fitted: {e}", model.name());
        }
    }
    for e in calibration
        .not_fitted
        .iter()
        .filter(|e| e.model().is_none())
    {
        let _ = writeln!(out, "not fitted: {e}");
    }
    match calibration.best() {
        Some(f) => {
            let _ = writeln!(
                out,
                "best: {} ({}), RMSE {:.6} m",
                f.model.name(),
                f.model.formula(),
                f.rmse.unwrap_or(f64::NAN)
            );
        }
        None => {
            let _ = writeln!(
                out,
                "best: none (no model has an RMSE: too few pairs for n > k)"
            );
        }
    }
    if let Some(v) = verification {
        let _ = writeln!(
            out,
            "verify: {} on {} held-out pairs: residual (predicted - true) mu {:.5} m, \
             sigma {:.5} m, max |residual| {:.5} m",
            v.model.name(),
            v.n,
            v.mu_m,
            v.sigma_m,
            v.max_abs_m
        );
    }
    out
}

fn coefficients_text(f: &Fit) -> String {
    f.model
        .coefficient_names()
        .iter()
        .zip(&f.coefficients)
        .map(|(name, c)| format!("{name}={c:.6e}"))
        .collect::<Vec<_>>()
        .join(" ")
}

/// The configuration's smallest accepted `sigma_m` (config/src/markers.rs).
const CONFIG_MIN_SIGMA_M: f64 = 0.0001;

/// The `[markers]` TOML for the fitted rat12 model, the only area model the configuration
/// carries, with `mu_m`/`sigma_m` from `verification` (which must be of rat12) when given.
/// `None` if rat12 could not be fitted.
pub fn markers_toml(
    calibration: &Calibration,
    verification: Option<&Verification>,
) -> Option<String> {
    let rat12 = calibration.get(Model::Rat12)?;
    let c = &rat12.coefficients;
    let mut out = String::new();
    let _ = writeln!(
        out,
        "# truthcart calibrate range: rat12 fitted to {} pairs, RMSE {}",
        rat12.n,
        rat12
            .rmse
            .map_or("none (n <= 4)".to_string(), |r| format!("{r:.6} m"))
    );
    if let Some(best) = calibration.best().filter(|b| b.model != Model::Rat12) {
        let _ = writeln!(
            out,
            "# (lowest RMSE: {} at {:.6} m; the configuration's area model is rat12)",
            best.model.name(),
            best.rmse.unwrap_or(f64::NAN)
        );
    }
    let _ = writeln!(out, "[markers]");
    let _ = writeln!(out, "range_method = \"area_rat12\"");
    let _ = writeln!(out);
    let _ = writeln!(out, "[markers.range_model]");
    for (name, v) in ["p1", "p2", "q1", "q2"].iter().zip(c) {
        // `{:?}` is Rust's shortest round-trip form, which is also a valid TOML float.
        let _ = writeln!(out, "{name} = {v:?}");
    }
    match verification.filter(|v| v.model == Model::Rat12) {
        Some(v) => {
            let _ = writeln!(out, "mu_m = {:?}", v.mu_m);
            if v.sigma_m < CONFIG_MIN_SIGMA_M {
                let _ = writeln!(
                    out,
                    "# measured sigma {:?} m, raised to the configuration's minimum",
                    v.sigma_m
                );
            }
            let _ = writeln!(out, "sigma_m = {:?}", v.sigma_m.max(CONFIG_MIN_SIGMA_M));
        }
        None => {
            let _ = writeln!(
                out,
                "# mu_m and sigma_m not measured (run with --verify FILE): the defaults apply"
            );
        }
    }
    Some(out)
}
