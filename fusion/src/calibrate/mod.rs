//! Calibration of the models the cart's measurements go through.
//!
//! Range-model calibration (thesis experiment 1, DESIGN.md; this module's items): images of one
//! marker at known distances give (area, distance) pairs; the eight MATLAB curve families are
//! fitted by least squares, ranked by MATLAB's RMSE, the best kept, and held-out pairs give the
//! Gaussian noise model of its residual that the `[markers.range_model]` configuration carries.
//!
//! Camera intrinsics ([`intrinsics`]): photos of a chessboard or ChArUco board give a camera's
//! lens, written as a camera description file.

pub mod fit;
pub mod intrinsics;
pub mod models;
pub mod report;
pub mod samples;

pub use fit::{fit, rmse, Fit, FitError};
pub use models::{Model, UnknownModel};
pub use samples::{
    parse_image_list, parse_range_csv, read_image_list, read_range_csv, samples_from_images,
    ImageSamples, ListedImage, SampleError, SkippedImage,
};

/// One calibration pair: a marker's pixel area at a known distance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RangeSample {
    /// Distance from the camera to the marker, metres.
    pub distance_m: f64,
    /// Area of the detected marker's corner polygon, px^2.
    pub area_px: f64,
}

/// Every model fitted to one sample set.
#[derive(Debug, Clone, PartialEq)]
pub struct Calibration {
    /// Number of samples.
    pub n: usize,
    /// The models that could be fitted, in [`Model::ALL`] order.
    pub fits: Vec<Fit>,
    /// The models that could not, and why.
    pub not_fitted: Vec<FitError>,
}

impl Calibration {
    /// Fits all eight models to `samples`.
    pub fn fit_all(samples: &[RangeSample]) -> Calibration {
        let mut fits = Vec::new();
        let mut not_fitted = Vec::new();
        for model in Model::ALL {
            match fit(model, samples) {
                Ok(f) => fits.push(f),
                Err(e) => not_fitted.push(e),
            }
        }
        Calibration {
            n: samples.len(),
            fits,
            not_fitted,
        }
    }

    /// The model with the lowest RMSE (models without an RMSE, `n <= k`, are not ranked);
    /// the earlier in [`Model::ALL`] on a tie.
    pub fn best(&self) -> Option<&Fit> {
        self.fits
            .iter()
            .filter_map(|f| f.rmse.map(|r| (r, f)))
            .fold(None, |best: Option<(f64, &Fit)>, (r, f)| match best {
                Some((b, _)) if b <= r => best,
                _ => Some((r, f)),
            })
            .map(|(_, f)| f)
    }

    /// The fit of one model, if it could be fitted.
    pub fn get(&self, model: Model) -> Option<&Fit> {
        self.fits.iter().find(|f| f.model == model)
    }
}

/// A fitted model checked on held-out pairs: its residuals (predicted - true, the sign of the
/// configuration's `mu_m`) and the Gaussian fitted to them.
#[derive(Debug, Clone, PartialEq)]
pub struct Verification {
    /// The model checked.
    pub model: Model,
    /// Number of held-out pairs.
    pub n: usize,
    /// Residual per pair, metres, in input order.
    pub residuals_m: Vec<f64>,
    /// Mean residual, metres.
    pub mu_m: f64,
    /// Standard deviation of the residuals (the `n - 1` estimate, as MATLAB's `fitdist`
    /// reports it; 0 for a single pair), metres.
    pub sigma_m: f64,
    /// Largest absolute residual, metres.
    pub max_abs_m: f64,
}

/// Predicts the held-out `samples` with `fit` and fits a Gaussian to the residuals; `None`
/// for an empty set.
pub fn verify(fit: &Fit, samples: &[RangeSample]) -> Option<Verification> {
    if samples.is_empty() {
        return None;
    }
    let residuals_m: Vec<f64> = samples
        .iter()
        .map(|s| fit.predict_m(s.area_px) - s.distance_m)
        .collect();
    let n = residuals_m.len();
    let mu_m = residuals_m.iter().sum::<f64>() / n as f64;
    let sigma_m = if n > 1 {
        (residuals_m.iter().map(|r| (r - mu_m).powi(2)).sum::<f64>() / (n - 1) as f64).sqrt()
    } else {
        0.0
    };
    let max_abs_m = residuals_m.iter().fold(0.0, |m: f64, r| m.max(r.abs()));
    Some(Verification {
        model: fit.model,
        n,
        residuals_m,
        mu_m,
        sigma_m,
        max_abs_m,
    })
}
