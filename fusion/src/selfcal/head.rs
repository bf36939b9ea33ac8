//! The camera head's mount on the cart, from the run itself: every marker sighting says where
//! the marker is from the head (through the configured extrinsics); the LIDAR trajectory and
//! the surveyed landmarks say where it is from the platform. A head mounted `(dx, dy, dyaw)`
//! off its configured pose moves every such point rigidly in the platform frame, the same
//! way in every sighting, while the trajectory's heading turns through the building: a
//! least-squares fit of that planar correction, with the landmarks free under their survey
//! priors, is the head's planar extrinsics.
//!
//! Why every sighting and not only the keyframes: a keyframe is the most centred sighting of
//! a pass, so all keyframes see their marker at nearly the same bearing, where a yaw of the
//! head and a shift along the track move the marker the same way (the landmark absorbs
//! both). A marker crossing the image is seen from bearings tens of degrees apart, and a yaw
//! turns those points differently from a shift.
//!
//! The head's height, roll and pitch barely touch a bearing and a range in the plane, so this
//! pass does not claim them (the target-based bench calibration measures all six). The
//! trajectory is held at the smoother's solution: the pass alternates with it (fusion's end of
//! run: fit, re-solve the graph with the corrected keyframes, fit again), so the sigmas it
//! reports are conditional on the trajectory, which the LIDAR pins far tighter than the
//! markers do.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, DVector};

use crate::smoother::se2::{wrap_angle, Point2, Pose2};

/// One marker sighting as the head saw it.
#[derive(Debug, Clone, Copy)]
pub struct HeadObservation {
    /// The platform's pose at the sighting's exposure (the smoother's).
    pub platform: Pose2,
    /// The marker.
    pub marker: u32,
    /// The marker in the platform frame as the configured extrinsics put it, metres.
    pub measured: Point2,
    /// Sigma of its bearing, radians.
    pub sigma_bearing_rad: f64,
    /// Sigma of its range, metres.
    pub sigma_range_m: f64,
}

/// A planar correction of the head: true minus configured, about `pivot`.
#[derive(Debug, Clone, Copy, PartialEq, Default, serde::Serialize)]
pub struct PlanarCorrection {
    /// Along platform x, metres.
    pub dx_m: f64,
    /// Along platform y, metres.
    pub dy_m: f64,
    /// About platform z, radians.
    pub dyaw_rad: f64,
}

impl PlanarCorrection {
    /// Where a point the configured head measured really is (platform frame): the head's
    /// motion about `pivot` applied to it.
    pub fn apply(&self, p: &Point2, pivot: &Point2) -> Point2 {
        let (s, c) = self.dyaw_rad.sin_cos();
        let r = p - pivot;
        Point2::new(
            pivot.x + c * r.x - s * r.y + self.dx_m,
            pivot.y + s * r.x + c * r.y + self.dy_m,
        )
    }

    /// This correction followed by `then` (both about the same pivot).
    pub fn then(&self, then: &PlanarCorrection, pivot: &Point2) -> PlanarCorrection {
        // Compose through the image of two points.
        let a = then.apply(&self.apply(pivot, pivot), pivot);
        let dyaw_rad = wrap_angle(self.dyaw_rad + then.dyaw_rad);
        PlanarCorrection {
            dx_m: a.x - pivot.x,
            dy_m: a.y - pivot.y,
            dyaw_rad,
        }
    }
}

/// The fit's result.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct HeadFit {
    /// The correction.
    pub correction: PlanarCorrection,
    /// Its standard deviations (dx m, dy m, dyaw rad), conditional on the trajectory.
    pub sigma: PlanarCorrection,
    /// Sightings used.
    pub sightings: usize,
    /// Landmarks they saw.
    pub landmarks: usize,
    /// Root mean square of the whitened sighting residuals at the solution.
    pub rms_whitened: f64,
}

/// Why there is no fit.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum HeadFitError {
    /// Too few sightings for three unknowns plus the landmarks.
    #[error("too few marker sightings to fit the head's mount: {0}")]
    TooFew(usize),
    /// The normal equations are singular (every sighting from one heading, no survey).
    #[error("the sightings do not constrain the head's mount (singular normal equations)")]
    Singular,
}

/// Fits the head's planar correction about `pivot` (the head's centre in P) to
/// `observations`, landmarks starting at and held to `survey` with `survey_sigma_m` (a
/// marker not in the survey floats free).
pub fn fit(
    observations: &[HeadObservation],
    pivot: Point2,
    survey: &BTreeMap<u32, Point2>,
    survey_sigma_m: f64,
) -> Result<HeadFit, HeadFitError> {
    let mut ids: Vec<u32> = observations.iter().map(|o| o.marker).collect();
    ids.sort_unstable();
    ids.dedup();
    if observations.len() < 6 {
        return Err(HeadFitError::TooFew(observations.len()));
    }
    let index: BTreeMap<u32, usize> = ids.iter().enumerate().map(|(i, &id)| (id, i)).collect();
    let n = 3 + 2 * ids.len();
    // Start: no correction, landmarks where the survey (else the first keyframe) puts them.
    let mut x = DVector::zeros(n);
    for (&id, &i) in &index {
        let start = survey.get(&id).copied().unwrap_or_else(|| {
            observations
                .iter()
                .find(|o| o.marker == id)
                .map_or(Point2::zeros(), |o| o.platform.transform_from(&o.measured))
        });
        x[3 + 2 * i] = start.x;
        x[4 + 2 * i] = start.y;
    }
    let residuals = |x: &DVector<f64>| -> DVector<f64> {
        let c = PlanarCorrection {
            dx_m: x[0],
            dy_m: x[1],
            dyaw_rad: x[2],
        };
        let mut r = Vec::with_capacity(2 * observations.len() + 2 * ids.len());
        for o in observations {
            let i = index[&o.marker];
            let l = Point2::new(x[3 + 2 * i], x[4 + 2 * i]);
            let predicted = o.platform.transform_to(&l);
            let measured = c.apply(&o.measured, &pivot);
            r.push(
                wrap_angle(predicted.y.atan2(predicted.x) - measured.y.atan2(measured.x))
                    / o.sigma_bearing_rad,
            );
            r.push((predicted.norm() - measured.norm()) / o.sigma_range_m);
        }
        for (&id, &i) in &index {
            if let Some(s) = survey.get(&id) {
                r.push((x[3 + 2 * i] - s.x) / survey_sigma_m);
                r.push((x[4 + 2 * i] - s.y) / survey_sigma_m);
            }
        }
        DVector::from_vec(r)
    };
    let k = 2 * observations.len();
    let mut hessian = DMatrix::zeros(n, n);
    for _ in 0..20 {
        let r = residuals(&x);
        // Huber weights on the keyframe rows (a bad keyframe must not drag the mount).
        let w: Vec<f64> = (0..r.len())
            .map(|i| {
                let a = r[i].abs();
                if i < k && a > 3.0 {
                    3.0 / a
                } else {
                    1.0
                }
            })
            .collect();
        let mut j = DMatrix::zeros(r.len(), n);
        for c in 0..n {
            let h = 1e-6;
            let mut xp = x.clone();
            xp[c] += h;
            let mut xm = x.clone();
            xm[c] -= h;
            let d = (residuals(&xp) - residuals(&xm)) / (2.0 * h);
            j.set_column(c, &d);
        }
        for (i, wi) in w.iter().enumerate() {
            let s = wi.sqrt();
            j.row_mut(i).scale_mut(s);
        }
        let rw = DVector::from_fn(r.len(), |i, _| r[i] * w[i].sqrt());
        hessian = j.transpose() * &j;
        let g = j.transpose() * &rw;
        let Some(chol) = hessian.clone().cholesky() else {
            return Err(HeadFitError::Singular);
        };
        let step = chol.solve(&(-g));
        x += &step;
        if step.rows(0, 3).amax() < 1e-9 {
            break;
        }
    }
    let Some(cov) = hessian.cholesky().map(|c| c.inverse()) else {
        return Err(HeadFitError::Singular);
    };
    let r = residuals(&x);
    let rms = (r.rows(0, k).norm_squared() / k as f64).sqrt();
    // The sightings of one pass share their errors (the same marker, a few frames apart):
    // the covariance is scaled by the residuals' own variance when they exceed the assumed
    // noise, so the sigmas say what the data support rather than the noise model.
    let cov = cov * (rms * rms).max(1.0);
    Ok(HeadFit {
        correction: PlanarCorrection {
            dx_m: x[0],
            dy_m: x[1],
            dyaw_rad: x[2],
        },
        sigma: PlanarCorrection {
            dx_m: cov[(0, 0)].sqrt(),
            dy_m: cov[(1, 1)].sqrt(),
            dyaw_rad: cov[(2, 2)].sqrt(),
        },
        sightings: observations.len(),
        landmarks: ids.len(),
        rms_whitened: rms,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_square_loop_recovers_a_planted_mount() {
        // Markers around a 20 m square, 2 m right of the path; the cart drives it twice and
        // sees each marker ahead, beside and behind; the true head sits 1 cm forward, 1.5 cm
        // right, turned 0.5 deg.
        let truth = PlanarCorrection {
            dx_m: 0.01,
            dy_m: -0.015,
            dyaw_rad: 0.5f64.to_radians(),
        };
        let pivot = Point2::new(0.02, 0.01);
        let mut survey = BTreeMap::new();
        let mut obs = Vec::new();
        for lap in 0..2 {
            for side in 0..4 {
                let yaw = side as f64 * std::f64::consts::FRAC_PI_2;
                let (sy, cy) = yaw.sin_cos();
                let corner = [(0.0, 0.0), (20.0, 0.0), (20.0, 20.0), (0.0, 20.0)][side];
                let at = |along: f64| Pose2::new(corner.0 + cy * along, corner.1 + sy * along, yaw);
                for s in 0..6 {
                    let m_id = (side * 6 + s) as u32;
                    let along = 2.5 + 3.0 * s as f64;
                    let l = at(along).transform_from(&Point2::new(0.0, -2.0));
                    survey.insert(m_id, l);
                    for ahead in [-1.5, 0.0, 1.5] {
                        let pose = at(along + ahead + 0.2 * lap as f64);
                        // The true head sees the marker at p_true; the configured head reports
                        // the point the correction maps to p_true.
                        let p_true = pose.transform_to(&l);
                        let undo_yaw = PlanarCorrection {
                            dyaw_rad: -truth.dyaw_rad,
                            ..PlanarCorrection::default()
                        };
                        let measured =
                            undo_yaw.apply(&(p_true - Point2::new(truth.dx_m, truth.dy_m)), &pivot);
                        obs.push(HeadObservation {
                            platform: pose,
                            marker: m_id,
                            measured,
                            sigma_bearing_rad: 0.003,
                            sigma_range_m: 0.01,
                        });
                    }
                }
            }
        }
        let fit = fit(&obs, pivot, &survey, 0.01).expect("fit");
        let c = fit.correction;
        assert!((c.dx_m - truth.dx_m).abs() < 1e-6, "{c:?}");
        assert!((c.dy_m - truth.dy_m).abs() < 1e-6, "{c:?}");
        assert!((c.dyaw_rad - truth.dyaw_rad).abs() < 1e-8, "{c:?}");
        assert!(
            fit.sigma.dx_m > 0.0 && fit.sigma.dx_m < 0.005,
            "{:?}",
            fit.sigma
        );
        assert!(fit.sigma.dyaw_rad < 0.1f64.to_radians(), "{:?}", fit.sigma);
        // Seen from one bearing only, the yaw is a shift along the track the landmarks take.
        let centred: Vec<_> = obs.iter().skip(1).step_by(3).copied().collect();
        let weak = fit_fn(&centred, pivot, &survey);
        assert!(
            weak.sigma.dyaw_rad > 3.0 * fit.sigma.dyaw_rad,
            "{:?} vs {:?}",
            weak.sigma,
            fit.sigma
        );
    }

    fn fit_fn(obs: &[HeadObservation], pivot: Point2, survey: &BTreeMap<u32, Point2>) -> HeadFit {
        fit(obs, pivot, survey, 0.01).expect("fit")
    }
}
