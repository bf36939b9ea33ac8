//! The camera's exposure delay from motion correlation: the yaw the ceiling sensor saw between
//! consecutive frames ([`super::image_rotation`]) against the LIDAR trajectory's yaw over the
//! same interval, shifted in time until they agree. This is the thesis's hand alignment of
//! camera and LIDAR motion (its sections 2.9 and 4.2), done by least squares.
//!
//! Frames are stamped with the delay fusion assumed (`d0`); a frame really exposed `e` later
//! than that assumption puts it, `t_true = t - e`, so increment k is
//! `yaw(t1 - e) - yaw(t0 - e)` of the LIDAR's yaw track, and the delay is `d0 + e`.
//!
//! Two traps the issue named, and why they do not bite here: the residual compares
//! increments, so neither signal needs de-meaning (a constant heading offset cancels); and the
//! LIDAR's yaw between its 10 Hz poses is a cubic Hermite curve with Catmull-Rom tangents,
//! not a straight line: linear interpolation bends every increment towards the chord, which
//! on a turn's ramp biases the offset by milliseconds even on noise-free data.
//!
//! Information only comes from changes of the yaw rate (an increment's derivative by `e` is
//! the yaw-rate difference across it): a straight corridor says nothing, and the estimate
//! says so ([`TimeOffsetError::Unconstrained`]) instead of printing a number.

use super::image_rotation::YawIncrement;

/// The delay estimate.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct TimeOffset {
    /// The camera's fixed exposure-to-host-arrival delay beyond the bus transfer, seconds.
    pub delay_s: f64,
    /// Its standard deviation, seconds.
    pub sigma_s: f64,
    /// The delay the frames were stamped with (the configured prior), seconds.
    pub prior_s: f64,
    /// Increments used (inside the robust fit's inlier band).
    pub increments: usize,
    /// Robust standard deviation of an increment's residual, radians.
    pub residual_rad: f64,
}

/// Why there is no estimate.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TimeOffsetError {
    /// Too few increments or trajectory poses to fit anything.
    #[error("too few measurements: {increments} image-rotation increments, {poses} LIDAR poses")]
    TooFew {
        /// Increments.
        increments: usize,
        /// Poses.
        poses: usize,
    },
    /// The run did not turn enough for the delay to show (its sigma would be this).
    #[error(
        "the run does not constrain the camera's delay: its sigma would be {sigma_ms:.1} ms \
         (the cart must turn: a straight run's yaw rate does not change)"
    )]
    Unconstrained {
        /// The sigma the data would give, milliseconds.
        sigma_ms: f64,
    },
}

/// The LIDAR trajectory's yaw as a smooth function of time.
#[derive(Debug, Clone)]
pub struct YawTrack {
    t_us: Vec<f64>,
    yaw: Vec<f64>,
}

impl YawTrack {
    /// From poses (time us, yaw rad) in time order; the yaw is unwrapped.
    pub fn new(poses: impl IntoIterator<Item = (f64, f64)>) -> YawTrack {
        let mut t_us = Vec::new();
        let mut yaw: Vec<f64> = Vec::new();
        for (t, y) in poses {
            if t_us.last().is_some_and(|&l| t <= l) {
                continue;
            }
            let y = match yaw.last() {
                Some(&prev) => prev + crate::smoother::se2::wrap_angle(y - prev),
                None => y,
            };
            t_us.push(t);
            yaw.push(y);
        }
        let yaw = smooth(&t_us, &yaw);
        YawTrack { t_us, yaw }
    }

    /// Poses.
    pub fn len(&self) -> usize {
        self.t_us.len()
    }

    /// Whether there are none.
    pub fn is_empty(&self) -> bool {
        self.t_us.is_empty()
    }

    /// Yaw at `t_us` (cubic Hermite, Catmull-Rom tangents), `None` outside the poses.
    pub fn at(&self, t_us: f64) -> Option<f64> {
        let n = self.t_us.len();
        if n < 4 || t_us < self.t_us[0] || t_us > self.t_us[n - 1] {
            return None;
        }
        let i = self.t_us.partition_point(|&t| t <= t_us).clamp(1, n - 1) - 1;
        let (t0, t1) = (self.t_us[i], self.t_us[i + 1]);
        let h = t1 - t0;
        let s = (t_us - t0) / h;
        let slope = |k: usize| {
            let (a, b) = (k.saturating_sub(1), (k + 1).min(n - 1));
            (self.yaw[b] - self.yaw[a]) / (self.t_us[b] - self.t_us[a])
        };
        let (m0, m1) = (slope(i) * h, slope(i + 1) * h);
        let (s2, s3) = (s * s, s * s * s);
        Some(
            (2.0 * s3 - 3.0 * s2 + 1.0) * self.yaw[i]
                + (s3 - 2.0 * s2 + s) * m0
                + (-2.0 * s3 + 3.0 * s2) * self.yaw[i + 1]
                + (s3 - s2) * m1,
        )
    }

    /// The yaw from `t0_us` to `t1_us`.
    fn increment(&self, t0_us: f64, t1_us: f64) -> Option<f64> {
        Some(self.at(t1_us)? - self.at(t0_us)?)
    }
}

/// Poses on either side of each one in its smoothing window: a cubic over 0.9 s of 10 Hz
/// scans follows a turn's ramp (the yaw rate eases in over a second) and averages the
/// registration's noise.
const SMOOTH_HALF: usize = 4;

/// Each yaw replaced by a local cubic least-squares fit over its neighbours (a
/// Savitzky-Golay filter on the poses' own times).
///
/// Why: the scans' yaw carries registration noise (~0.5 mrad per scan), and the variance of a
/// noisy track interpolated between its samples depends on where between them it is read:
/// least at mid-way (two samples averaged), most on a sample. The camera's frames keep an
/// almost constant phase against the scans, so an unsmoothed fit prefers the shift that puts
/// frames mid-way between scans; on the simulated hallway that is 6 ms of bias at a 0.5 ms
/// sigma. After a local cubic, neighbouring samples share their errors and the phase stops
/// mattering.
fn smooth(t_us: &[f64], yaw: &[f64]) -> Vec<f64> {
    let n = yaw.len();
    if n < 2 * SMOOTH_HALF + 1 {
        return yaw.to_vec();
    }
    (0..n)
        .map(|i| {
            let lo = i.saturating_sub(SMOOTH_HALF).min(n - 2 * SMOOTH_HALF - 1);
            let hi = lo + 2 * SMOOTH_HALF + 1;
            // Normal equations of y ~ c0 + c1 x + c2 x^2 + c3 x^3, x in seconds from t_i.
            let mut a = nalgebra::Matrix4::<f64>::zeros();
            let mut b = nalgebra::Vector4::<f64>::zeros();
            for k in lo..hi {
                let x = (t_us[k] - t_us[i]) * 1e-6;
                let v = nalgebra::Vector4::new(1.0, x, x * x, x * x * x);
                a += v * v.transpose();
                b += v * yaw[k];
            }
            a.lu().solve(&b).map_or(yaw[i], |c| c[0])
        })
        .collect()
}

/// The widest shift searched, seconds either way: far beyond any real camera's delay, and
/// inside the half-period of a turn so the search cannot lock onto the next one.
const SEARCH_S: f64 = 0.25;
/// Above this sigma the delay is reported as not constrained, seconds: 5 ms is half a frame
/// period at 10 fps and 5 mm at walking pace, the scale the geo-tags care about.
const MAX_SIGMA_S: f64 = 0.005;

/// Fits the delay: `prior_s` is the delay the increments' times were stamped with.
pub fn estimate(
    increments: &[YawIncrement],
    track: &YawTrack,
    prior_s: f64,
) -> Result<TimeOffset, TimeOffsetError> {
    let too_few = || TimeOffsetError::TooFew {
        increments: increments.len(),
        poses: track.len(),
    };
    if increments.len() < 20 || track.len() < 4 {
        return Err(too_few());
    }
    // Robust scale from the zero-shift residuals (median absolute deviation).
    let residuals = |e_us: f64| -> Vec<(f64, f64)> {
        increments
            .iter()
            .filter_map(|k| {
                let model = track.increment(k.t0_us - e_us, k.t1_us - e_us)?;
                // d(model)/de by central difference over 1 ms (the track is smooth).
                let h = 500.0;
                let up = track.increment(k.t0_us - e_us - h, k.t1_us - e_us - h)?;
                let down = track.increment(k.t0_us - e_us + h, k.t1_us - e_us + h)?;
                Some((k.yaw_rad - model, (up - down) / (2.0 * h)))
            })
            .collect()
    };
    let mad = |r: &[(f64, f64)]| {
        let mut a: Vec<f64> = r.iter().map(|x| x.0.abs()).collect();
        a.sort_by(f64::total_cmp);
        a.get(a.len() / 2).copied().unwrap_or(0.0) * 1.4826
    };
    // Coarse: the shift with the smallest robust cost, every millisecond.
    let huber = |r: &[(f64, f64)], scale: f64| -> f64 {
        let c = 3.0 * scale.max(1e-6);
        r.iter()
            .map(|&(x, _)| {
                let a = x.abs();
                if a <= c {
                    0.5 * a * a
                } else {
                    c * (a - 0.5 * c)
                }
            })
            .sum::<f64>()
            / r.len().max(1) as f64
    };
    let scale0 = mad(&residuals(0.0));
    let mut best = (f64::INFINITY, 0.0);
    let steps = (SEARCH_S * 1000.0) as i64;
    for k in -steps..=steps {
        let e_us = k as f64 * 1000.0;
        let r = residuals(e_us);
        if r.len() < increments.len() / 2 {
            continue;
        }
        let cost = huber(&r, scale0);
        if cost < best.0 {
            best = (cost, e_us);
        }
    }
    if !best.0.is_finite() {
        return Err(too_few());
    }
    // Fine: Gauss-Newton on the inliers (3 sigma of the robust scale at the coarse minimum).
    let mut e_us = best.1;
    let mut sigma_us = f64::INFINITY;
    let mut used = 0;
    let mut scale = scale0;
    for _ in 0..10 {
        let r = residuals(e_us);
        // A microradian floor: far below any camera's precision, so noise-free data keep
        // their inliers.
        scale = mad(&r).max(1e-6);
        let (mut jtj, mut jtr) = (0.0, 0.0);
        used = 0;
        for &(res, j) in &r {
            if res.abs() <= 3.0 * scale {
                jtj += j * j;
                jtr += j * res;
                used += 1;
            }
        }
        if jtj <= 0.0 {
            break;
        }
        // r(e + d) ~ r(e) - J d... the model's derivative is J, the residual's is -J.
        let step = jtr / jtj;
        e_us += step;
        sigma_us = scale / jtj.sqrt();
        if step.abs() < 1.0 {
            break;
        }
    }
    if !(sigma_us.is_finite()) || sigma_us * 1e-6 > MAX_SIGMA_S {
        return Err(TimeOffsetError::Unconstrained {
            sigma_ms: sigma_us * 1e-3,
        });
    }
    Ok(TimeOffset {
        delay_s: prior_s + e_us * 1e-6,
        sigma_s: sigma_us * 1e-6,
        prior_s,
        increments: used,
        residual_rad: scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A cart that drives straight, turns 90 deg (yaw rate ramping up and down), and drives
    /// straight again, three times.
    fn yaw_true(t_s: f64) -> f64 {
        let mut yaw = 0.0;
        for k in 0..3 {
            let start = 5.0 + 12.0 * k as f64;
            // A smooth-step turn over 3 s.
            let s = ((t_s - start) / 3.0).clamp(0.0, 1.0);
            yaw += std::f64::consts::FRAC_PI_2 * (3.0 * s * s - 2.0 * s * s * s);
        }
        yaw
    }

    /// Seeded draws of a plain approximate normal (a sum of twelve uniforms), enough for a test.
    fn normal(seed: u64) -> impl FnMut() -> f64 {
        let mut seed = seed;
        move || {
            (0..12)
                .map(|_| {
                    seed = seed
                        .wrapping_mul(6364136223846793005)
                        .wrapping_add(1442695040888963407);
                    (seed >> 11) as f64 / (1u64 << 53) as f64
                })
                .sum::<f64>()
                - 6.0
        }
    }

    fn scene(true_extra_s: f64, noise: f64) -> (Vec<YawIncrement>, YawTrack) {
        // LIDAR poses at 10 Hz, camera frames at ~10 Hz on another phase.
        let track = YawTrack::new((0..400).map(|i| {
            let t = i as f64 * 0.1;
            (t * 1e6, crate::smoother::se2::wrap_angle(yaw_true(t)))
        }));
        let mut gauss = normal(7);
        let incs = (0..380)
            .map(|k| {
                let t0 = 0.3 + k as f64 * 0.1003;
                let t1 = t0 + 0.1003;
                // Stamped with the prior; exposed `true_extra_s` earlier than the stamp says.
                let yaw = yaw_true(t1 - true_extra_s) - yaw_true(t0 - true_extra_s);
                YawIncrement {
                    t0_us: t0 * 1e6,
                    t1_us: t1 * 1e6,
                    yaw_rad: yaw + noise * gauss(),
                    inliers: 100,
                }
            })
            .collect();
        (incs, track)
    }

    #[test]
    fn the_delay_is_found_within_its_sigma_from_smooth_interpolation() {
        for extra in [0.0, 0.023, -0.017, 0.050] {
            let (incs, track) = scene(extra, 0.0);
            let t = estimate(&incs, &track, 0.001).expect("estimate");
            // Noise-free: only the interpolation's error remains (a linear one was ms off).
            assert!((t.delay_s - 0.001 - extra).abs() < 2e-4, "{extra}: {:?}", t);
            let (incs, track) = scene(extra, 2e-4);
            let t = estimate(&incs, &track, 0.001).expect("estimate");
            assert!(
                (t.delay_s - 0.001 - extra).abs() < 4.0 * t.sigma_s + 1e-4,
                "{t:?}"
            );
            assert!(t.sigma_s < 1e-3, "{t:?}");
        }
    }

    #[test]
    fn noisy_scans_at_a_fixed_phase_do_not_pull_the_delay() {
        // The trap the smoothing is for: LIDAR poses with 0.5 mrad of yaw noise each, camera
        // frames at the scans' rate and a fixed phase against them (as on the cart), eased
        // turns. Read between noisy samples, the track's noise depends on the phase, and an
        // unsmoothed fit was pulled several milliseconds towards the frames-between-scans
        // shift (this test failed without `smooth`).
        let mut gauss = normal(11);
        let extra = 0.027;
        let mut errors = Vec::new();
        for _ in 0..4 {
            let track = YawTrack::new((0..420).map(|i| {
                let t = i as f64 * 0.1;
                (t * 1e6, yaw_true(t) + 5e-4 * gauss())
            }));
            let incs: Vec<_> = (0..400)
                .map(|k| {
                    let t0 = 0.33 + k as f64 * 0.1;
                    let t1 = t0 + 0.1;
                    YawIncrement {
                        t0_us: t0 * 1e6,
                        t1_us: t1 * 1e6,
                        yaw_rad: yaw_true(t1 - extra) - yaw_true(t0 - extra) + 2e-4 * gauss(),
                        inliers: 100,
                    }
                })
                .collect();
            let t = estimate(&incs, &track, 0.0).expect("estimate");
            errors.push(t.delay_s - extra);
        }
        let mean = errors.iter().sum::<f64>() / errors.len() as f64;
        assert!(mean.abs() < 1e-3, "mean error {mean} s over {errors:?}");
    }

    #[test]
    fn a_straight_run_is_reported_unconstrained() {
        let track = YawTrack::new((0..400).map(|i| (i as f64 * 1e5, 0.3)));
        let incs: Vec<_> = (0..300)
            .map(|k| YawIncrement {
                t0_us: 3e5 + k as f64 * 1e5,
                t1_us: 4e5 + k as f64 * 1e5,
                yaw_rad: 1e-4 * ((k % 7) as f64 - 3.0),
                inliers: 100,
            })
            .collect();
        assert!(matches!(
            estimate(&incs, &track, 0.0),
            Err(TimeOffsetError::Unconstrained { .. })
        ));
    }
}
