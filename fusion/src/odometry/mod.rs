//! LIDAR odometry in the KISS-ICP spirit: a handful of plain functions and one small struct
//! that carries the state from scan to scan.
//!
//! Per scan ([`Odometry::register`]):
//! 1. range-filter and voxel-downsample the points twice: at half the map voxel for the map,
//!    at 1.5 voxels for registration ([`voxel`]);
//! 2. deskew them with the constant-velocity twist and their firing times ([`deskew`]);
//! 3. register against the local map from the constant-velocity prediction: point-to-plane
//!    Gauss-Newton, Geman-McClure kernel, gate from the adaptive threshold, degenerate
//!    directions held at the prediction ([`register`], [`threshold`]); when the estimated
//!    motion differs from the prediction, deskew again with the estimate and register again;
//!    when it did, or the residuals say the scan is smeared (a turn began or ended, between
//!    scans or inside one), register again from hypotheses on the yaw rate after a change
//!    placed at a few times through the scan, with that rate estimated alongside the pose,
//!    and keep the pass that explains the most points;
//! 4. add the scan to the map and drop what the cart has left behind ([`map`]);
//! 5. report the planar relative motion with its covariance, where inside it the velocity
//!    changed, and the degeneracy analysis ([`planar`]): the between factor the smoother
//!    takes, and how to interpolate along it.
//!
//! Frames: points come in the LIDAR frame L (x right, y forward, z up) and are turned into
//! the platform frame P (x forward, y left, z up, same origin) on the way in, so every pose
//! here is a platform pose; the odometry frame is the platform frame at the first scan.
//! The cart is planar, but registration is 6-DoF: roll, pitch and height are estimated (and
//! used to deskew), and marginalised out of the reported motion.

pub mod capture;
pub mod deskew;
pub mod map;
pub mod planar;
pub mod register;
pub mod threshold;
pub mod trajectory;
pub mod voxel;

use nalgebra::{Isometry3, Matrix6, Point3, UnitQuaternion, Vector3, Vector6};

use deskew::ScanMotion;
pub use map::VoxelMap;
pub use planar::{MotionKnot, PlanarMotion};
pub use register::{Degeneracy, Registration, RegistrationConfig};
pub use threshold::AdaptiveThreshold;

/// Odometry settings. The defaults are for the HDL-64E S2 indoors.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OdometryConfig {
    /// Edge of a map voxel, metres. KISS-ICP derives 1 m from a 100 m range, made for
    /// streets; 2 m corridors need their walls, door recesses and corners resolved. On the
    /// simulated hallway 0.3-0.5 m all reach < 0.1% drift; 0.6 m loses the corridor after
    /// the first corner (too few planar voxels between walls 2 m apart).
    pub voxel_size_m: f64,
    /// Points closer than this are dropped (the cart itself and the person pushing it), m.
    pub min_range_m: f64,
    /// Points farther than this are dropped, metres.
    pub max_range_m: f64,
    /// Map voxels farther than this from the cart are removed after every scan, metres
    /// (`fusion.odometry_local_map_radius_m`).
    pub local_map_radius_m: f64,
    /// Points per map voxel at most (KISS-ICP: 20).
    pub max_points_per_voxel: usize,
    /// Correspondence sigma before any prediction error has been seen, metres.
    pub initial_threshold_m: f64,
    /// Prediction errors below this do not teach the adaptive threshold, metres.
    pub min_motion_m: f64,
    /// Floor of the kernel scale and gate sigma: the range noise of the sensor (15 mm for the
    /// HDL-64E) makes tighter gates throw away good correspondences, metres.
    pub min_sigma_m: f64,
    /// Deskew with the constant-velocity model (off: points taken as measured).
    pub deskew: bool,
    /// Extra deskew-and-register passes at most when the estimated motion during the scan
    /// differs from the prediction by more than the two limits below.
    pub max_redeskew_passes: usize,
    /// Translation difference over one scan that triggers another pass, metres.
    pub redeskew_translation_m: f64,
    /// Rotation difference over one scan that triggers another pass, radians.
    pub redeskew_rotation_rad: f64,
    /// A registration whose residual RMS exceeds this many times the typical one is taken as
    /// smeared (deskewed with the wrong motion): like one whose estimate moved the deskew,
    /// it is registered again from yaw-rate hypotheses.
    pub smeared_residual_ratio: f64,
    /// The yaw-rate hypotheses: offsets from the previous scan's rate, as the turn over one
    /// scan they make, radians (the previous rate itself is always tried).
    pub recovery_yaw_offsets_rad: [f64; 4],
    /// The times a yaw-rate change is placed at: the scan cut in this many equal parts, the
    /// change at the start of each (the first: a new rate over the whole scan).
    pub velocity_change_steps: usize,
    /// How many times the best change time is refined, by half the last step either way.
    pub velocity_change_refinements: usize,
    /// Gauss-Newton and degeneracy settings.
    pub registration: RegistrationConfig,
    /// Standard deviation of the constant-velocity prediction over one scan, translation,
    /// metres: the information a degenerate direction falls back to in the covariance.
    pub prior_sigma_m: f64,
    /// The same for rotation, radians.
    pub prior_sigma_rad: f64,
}

impl Default for OdometryConfig {
    fn default() -> Self {
        OdometryConfig {
            voxel_size_m: 0.4,
            min_range_m: 1.0,
            max_range_m: 100.0,
            local_map_radius_m: 100.0,
            max_points_per_voxel: 20,
            initial_threshold_m: 2.0,
            min_motion_m: 0.1,
            min_sigma_m: 0.05,
            deskew: true,
            max_redeskew_passes: 1,
            redeskew_translation_m: 0.03,
            redeskew_rotation_rad: 0.3f64.to_radians(),
            smeared_residual_ratio: 2.0,
            // A cart turning at 0.55 rad/s (1 m radius at 0.55 m/s) turns 3.2 deg per scan.
            recovery_yaw_offsets_rad: [-0.06, -0.03, 0.03, 0.06],
            // Quarters, refined to sixteenths: 6 ms of a 100 ms scan.
            velocity_change_steps: 4,
            velocity_change_refinements: 2,
            registration: RegistrationConfig::default(),
            prior_sigma_m: 0.05,
            prior_sigma_rad: 1f64.to_radians(),
        }
    }
}

/// One LIDAR point handed to the odometry.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedPoint {
    /// Position in the platform frame P (x forward, y left, z up), metres.
    pub position: Point3<f64>,
    /// Firing time relative to the scan's reference time, seconds (<= 0 when the reference
    /// is the scan's end).
    pub t_s: f64,
}

/// The platform-frame points of a decoded Velodyne scan, timed relative to its last firing
/// (the scan's reference time; see [`scan_end_us`]).
pub fn points_from_scan(scan: &hal::velodyne::Scan) -> Vec<TimedPoint> {
    let end_us = scan.t_last_us - scan.t_first_us;
    scan.points
        .iter()
        .map(|p| TimedPoint {
            // R_P_L = [[0,1,0],[-1,0,0],[0,0,1]]: forward is L's +y, left is L's -x.
            position: Point3::new(p.y as f64, -p.x as f64, p.z as f64),
            t_s: (p.t_us as f64 - end_us) * 1e-6,
        })
        .collect()
}

/// The reference time of a scan's odometry pose: its last firing, unwrapped sensor us.
pub fn scan_end_us(scan: &hal::velodyne::Scan) -> f64 {
    scan.t_last_us
}

/// How one scan registered, from the second scan on.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanRegistration {
    /// Planar motion from the previous scan's pose to this one's, with its covariance.
    pub motion: PlanarMotion,
    /// Per-direction information of the registration, and the degeneracy flag.
    pub degeneracy: Degeneracy,
    /// Points registered (after downsampling).
    pub source_points: usize,
    /// Of which found a correspondence.
    pub correspondences: usize,
    /// Of which used the point-to-plane metric.
    pub planar_correspondences: usize,
    /// Gauss-Newton iterations of the last pass.
    pub iterations: usize,
    /// Deskew-and-register passes (1 when the prediction was right).
    pub passes: usize,
    /// The first registration moved the deskew or its residuals were large, and the scan
    /// was registered again from yaw-rate hypotheses (a turn began or ended).
    pub recovered: bool,
    /// RMS of the weighted residuals, metres.
    pub residual_rms_m: f64,
    /// Correspondence gate used, metres.
    pub gate_m: f64,
}

/// The odometry's answer for one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScanOdometry {
    /// The scan's reference time, as given to [`Odometry::register`].
    pub t_s: f64,
    /// Platform pose in the odometry frame at `t_s`.
    pub pose: Isometry3<f64>,
    /// The registration; `None` for the first scan, which only starts the map.
    pub registration: Option<ScanRegistration>,
}

/// One registration pass of a scan: the deskewed points as registered, the registration
/// source among them, the result, and the motions it started and ended with.
struct Pass {
    frame: Vec<Point3<f64>>,
    source: Vec<Point3<f64>>,
    reg: Registration,
    /// The motion the scan was deskewed with.
    motion: ScanMotion,
    /// The motion the registration ended with (the yaw rate estimated, the rest from the
    /// two poses).
    ended: ScanMotion,
    /// Whether the yaw rate was estimated with the pose.
    rate: bool,
}

/// Whether deskewing with `b` instead of `a` moves the scan's points by more than the
/// re-deskew limits (over the time from the scan's first firing `first_firing_s` to its end).
fn moved(a: &ScanMotion, b: &ScanMotion, first_firing_s: f64, c: &OdometryConfig) -> bool {
    let change = deskew::se3_log(
        &(a.relative_pose(first_firing_s).inverse() * b.relative_pose(first_firing_s)),
    );
    change.fixed_rows::<3>(0).norm() >= c.redeskew_translation_m
        || change.fixed_rows::<3>(3).norm() >= c.redeskew_rotation_rad
}

/// The state carried between scans: the map, the last poses and the adaptive threshold.
#[derive(Debug, Clone)]
pub struct Odometry {
    config: OdometryConfig,
    map: VoxelMap,
    threshold: AdaptiveThreshold,
    /// (reference time s, pose) of the last two scans.
    last: Option<(f64, Isometry3<f64>)>,
    /// Body-frame velocity twist `[v; omega]` per second, from the last two poses.
    velocity: Vector6<f64>,
    /// Running typical residual RMS of a good registration, metres.
    typical_rms_m: Option<f64>,
}

impl Odometry {
    /// An odometry that has seen nothing yet.
    pub fn new(config: OdometryConfig) -> Odometry {
        Odometry {
            config,
            map: VoxelMap::new(config.voxel_size_m, config.max_points_per_voxel),
            threshold: AdaptiveThreshold::new(
                config.initial_threshold_m,
                config.min_motion_m,
                config.max_range_m,
            ),
            last: None,
            velocity: Vector6::zeros(),
            typical_rms_m: None,
        }
    }

    /// The settings in use.
    pub fn config(&self) -> &OdometryConfig {
        &self.config
    }

    /// The local map.
    pub fn map(&self) -> &VoxelMap {
        &self.map
    }

    /// Registers one scan whose reference time is `t_s` (any monotonic timeline, seconds).
    pub fn register(&mut self, t_s: f64, points: &[TimedPoint]) -> ScanOdometry {
        let c = &self.config;
        let (min2, max2) = (c.min_range_m * c.min_range_m, c.max_range_m * c.max_range_m);
        let (positions, times): (Vec<Point3<f64>>, Vec<f64>) = points
            .iter()
            .filter(|p| (min2..=max2).contains(&p.position.coords.norm_squared()))
            .map(|p| (p.position, p.t_s))
            .unzip();

        // Downsample before deskewing: the motion during a scan moves points by centimetres,
        // which changes which point a voxel keeps but not what the grid holds, and deskewing
        // 5% of the points costs 5% of the time.
        let keep = voxel::voxel_downsample_indices(&positions, 0.5 * c.voxel_size_m);
        let raw: Vec<Point3<f64>> = keep.iter().map(|&i| positions[i]).collect();
        let raw_times: Vec<f64> = keep.iter().map(|&i| times[i]).collect();
        let dt = self.last.map_or(0.0, |(t0, _)| t_s - t0);
        let deskewed = |motion: &ScanMotion| {
            let mut frame = raw.clone();
            if c.deskew {
                deskew::deskew_motion(&mut frame, &raw_times, motion);
            }
            frame
        };

        let Some((_, last_pose)) = self.last else {
            let frame = deskewed(&ScanMotion::constant(self.velocity));
            self.map.add_points(&frame);
            self.last = Some((t_s, Isometry3::identity()));
            return ScanOdometry {
                t_s,
                pose: Isometry3::identity(),
                registration: None,
            };
        };
        let prediction = last_pose * deskew::se3_exp(&(self.velocity * dt));
        let sigma = self.threshold.sigma_m().max(c.min_sigma_m);
        // The gate may be wide (a turn's prediction error at 100 m is metres), the kernel not:
        // beyond a voxel a residual is no longer a surface seen twice.
        let kernel_m = sigma.min(c.voxel_size_m);
        let typical = self.typical_rms_m;
        // The scan's motion runs from its first firing to its reference time.
        let first_firing_s = raw_times.iter().copied().fold(0.0, f64::min);
        // The prior on a yaw rate estimated with the pose: around the rate the pass was
        // deskewed with, `prior_sigma_rad` over one scan, worth one point at the kernel scale
        // (a regulariser for a scan whose firing times say nothing about its rate).
        let rate_prior_information = (kernel_m * dt.max(1e-3) / c.prior_sigma_rad).powi(2);
        let before = self.velocity;

        // One pass: the scan deskewed with `motion`, registered from `initial`, with the yaw
        // rate from `motion.change_t_s` on as a seventh unknown when `rate`.
        let register_pass = |motion: ScanMotion, initial: Isometry3<f64>, rate: bool| {
            let frame = deskewed(&motion);
            let keep = voxel::voxel_downsample_indices(&frame, 1.5 * c.voxel_size_m);
            let source: Vec<Point3<f64>> = keep.iter().map(|&i| frame[i]).collect();
            let lags: Vec<f64> = if rate {
                keep.iter()
                    .map(|&i| raw_times[i].max(motion.change_t_s))
                    .collect()
            } else {
                Vec::new()
            };
            let reg = register::register_with_yaw_rate(
                &source,
                &self.map,
                initial,
                rate.then_some(register::YawRate {
                    lags_s: &lags,
                    prior_information: rate_prior_information,
                }),
                3.0 * sigma,
                kernel_m,
                &c.registration,
            );
            let dw = reg.yaw_rate_correction_radps;
            // The points where the registration put them: turned by the rate it estimated.
            let (frame, source) = if dw != 0.0 {
                let frame: Vec<Point3<f64>> = frame
                    .iter()
                    .zip(&raw_times)
                    .map(|(p, &t)| {
                        UnitQuaternion::from_scaled_axis(
                            Vector3::z() * (dw * t.max(motion.change_t_s)),
                        ) * p
                    })
                    .collect();
                let source = keep.iter().map(|&i| frame[i]).collect();
                (frame, source)
            } else {
                (frame, source)
            };
            // The motion this pass ends with, to deskew again with: the two poses' over the
            // scan; with a change of rate inside the scan, their translation, roll and pitch
            // rates with the yaw rates on either side of the change (the previous scan's,
            // this one's estimate).
            let mut ended =
                ScanMotion::constant(deskew::se3_log(&(last_pose.inverse() * reg.pose)) / dt);
            ended.change_t_s = motion.change_t_s;
            if motion.change_t_s > first_firing_s {
                ended.before[5] = motion.before[5];
                ended.after[5] = motion.after[5] + dw;
            }
            Pass {
                frame,
                source,
                reg,
                motion,
                ended,
                rate,
            }
        };
        // Deskews again with the motion the last pass ended with while that moves the points
        // (at most `max_redeskew_passes` times), so that a smeared scan neither registers
        // badly nor enters the map.
        let refine = |mut pass: Pass, passes: &mut usize| {
            for _ in 0..c.max_redeskew_passes {
                if !moved(&pass.motion, &pass.ended, first_firing_s, c) {
                    break;
                }
                pass = register_pass(pass.ended, pass.reg.pose, pass.rate);
                *passes += 1;
            }
            pass
        };
        // How many points a pass explains: what picks the best of several.
        let score_kernel_m = typical.map_or(kernel_m, |t| 2.0 * t);
        let score = |pass: &Pass| {
            register::fit_score(&pass.source, &self.map, &pass.reg.pose, score_kernel_m)
        };

        // The motion during this scan is the motion being estimated (the scan runs from the
        // previous reference time to this one). The prediction deskews the first pass; when
        // the estimate differs from it, the scan is deskewed again with the estimate and
        // registered again.
        let mut first_motion = ScanMotion::constant(self.velocity);
        first_motion.change_t_s = first_firing_s;
        let first = register_pass(first_motion, prediction, false);
        let mut passes = 1;
        let changed = moved(&first.motion, &first.ended, first_firing_s, c);
        let mut chosen = refine(first, &mut passes);
        // When the motion changed, or the residuals are larger than usual, the yaw rate may
        // have changed: a turn begins or ends. Between scans, that puts the prediction a few
        // degrees off, which at 20 m is farther than the one-voxel correspondence search
        // reaches. Inside a scan, no one velocity deskews it: a robust registration of a scan
        // deskewed with one fits the larger part of the scan, not its end (on the simulated
        // hallway up to 10 cm and 1 deg off at a turn's first or last scan), and the average
        // velocity it leaves deskews and predicts the next scans wrong in turn. So the scan is
        // registered again from hypotheses: the yaw rate after a change placed at a few
        // times through the scan (the whole scan included), from a few rates, the rate
        // before the change the previous scan's, each refined with the rate after it as a
        // seventh unknown; the pass that explains the most points is kept, and its change
        // time refined by halving steps.
        let rms = chosen.reg.residual_variance.sqrt();
        let smeared = typical.is_some_and(|t| rms > c.smeared_residual_ratio * t);
        let recovered = c.deskew && dt > 0.0 && (changed || smeared);
        if recovered {
            let mut best = score(&chosen);
            let mut best_change: Option<(f64, f64)> = None;
            let grid = c.velocity_change_steps.max(1);
            let rates = std::iter::once(0.0)
                .chain(c.recovery_yaw_offsets_rad.iter().map(|d| d / dt))
                .map(|d| before[5] + d);
            let mut hypotheses: Vec<(f64, f64)> = Vec::new();
            for rate in rates {
                for k in 0..grid {
                    // A change at the previous rate is no change.
                    if k == 0 || rate != before[5] {
                        hypotheses.push((k as f64 / grid as f64, rate));
                    }
                }
            }
            let mut step = 0.5 / grid as f64;
            let mut refinements = 0;
            while !hypotheses.is_empty() {
                for (fraction, rate) in std::mem::take(&mut hypotheses) {
                    let mut after = before;
                    after[5] = rate;
                    let motion = ScanMotion {
                        before,
                        after,
                        change_t_s: (1.0 - fraction) * first_firing_s,
                    };
                    // From where the motion leads from the last pose, or, refining the change
                    // time, from the best pose so far.
                    let initial = if refinements == 0 {
                        last_pose * motion.relative_pose(first_firing_s).inverse()
                    } else {
                        chosen.reg.pose
                    };
                    passes += 1;
                    let pass = refine(register_pass(motion, initial, true), &mut passes);
                    let s = score(&pass);
                    if s > best {
                        best = s;
                        best_change = (fraction > 0.0).then_some((fraction, pass.ended.after[5]));
                        chosen = pass;
                    }
                }
                if refinements < c.velocity_change_refinements {
                    if let Some((f, rate)) = best_change {
                        hypotheses = [f - step, f + step]
                            .into_iter()
                            .filter(|f| *f > 0.0 && *f < 1.0)
                            .map(|f| (f, rate))
                            .collect();
                    }
                }
                refinements += 1;
                step /= 2.0;
            }
        }
        let Pass {
            frame,
            source,
            reg,
            ended,
            ..
        } = chosen;
        let rms = reg.residual_variance.sqrt();
        self.typical_rms_m = Some(match self.typical_rms_m {
            // A slow average that a failed scan moves little.
            Some(t) => 0.95 * t + 0.05 * rms.min(3.0 * t),
            None => rms,
        });
        let pose = reg.pose;
        self.threshold.update(&(prediction.inverse() * pose));

        let delta = last_pose.inverse() * pose;
        let changes = ended.change_t_s > first_firing_s;
        if dt > 0.0 {
            // The velocity the next scan starts with: the two poses' over a scan at one rate
            // (the scan's own estimate of its rate is noisier and, carried from scan to
            // scan, would wander); after a change, the yaw rate at the scan's end.
            self.velocity = deskew::se3_log(&delta) / dt;
            if changes {
                self.velocity[5] = ended.after[5];
            }
        }
        let world_frame: Vec<Point3<f64>> = frame.iter().map(|p| pose * p).collect();
        self.map.add_points(&world_frame);
        self.map
            .remove_far(&Point3::from(pose.translation.vector), c.local_map_radius_m);
        self.last = Some((t_s, pose));

        let covariance = self.covariance(&reg);
        let mut motion = PlanarMotion::from_relative(&delta, &covariance);
        if changes && dt > 0.0 {
            motion.knot = Some(MotionKnot::new(
                1.0 + ended.change_t_s / dt,
                &(delta * ended.relative_pose(ended.change_t_s)),
            ));
        }
        ScanOdometry {
            t_s,
            pose,
            registration: Some(ScanRegistration {
                motion,
                degeneracy: reg.degeneracy,
                source_points: source.len(),
                correspondences: reg.correspondences,
                planar_correspondences: reg.planar_correspondences,
                iterations: reg.iterations,
                passes,
                recovered,
                residual_rms_m: reg.residual_variance.sqrt(),
                gate_m: 3.0 * sigma,
            }),
        }
    }

    /// The body-frame covariance of the new pose: the Gauss-Newton Hessian scaled by the
    /// residual variance (the information the data carry), plus the constant-velocity prior
    /// (what a degenerate direction falls back to), inverted.
    ///
    /// Optimistic by construction: it treats the residuals as independent, while the map
    /// they are measured against was built from the same sensor. The smoother may scale it.
    fn covariance(&self, reg: &Registration) -> Matrix6<f64> {
        let c = &self.config;
        let s2 = reg.residual_variance.max(1e-6);
        let mut info = reg.hessian / s2;
        for i in 0..3 {
            info[(i, i)] += 1.0 / (c.prior_sigma_m * c.prior_sigma_m);
            info[(i + 3, i + 3)] += 1.0 / (c.prior_sigma_rad * c.prior_sigma_rad);
        }
        let cov = info
            .try_inverse()
            .unwrap_or_else(|| Matrix6::identity() * 1e6);
        (cov + cov.transpose()) * 0.5
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    /// An axis-aligned box, metres.
    struct Aabb {
        min: Vector3<f64>,
        max: Vector3<f64>,
    }

    /// A corridor 37 m long, 3 m wide and 3 m high, closed at both ends, with door recesses
    /// and a pillar so that the length of it is seen too; the sensor is 0.93 m above the
    /// floor at y = 0.
    fn corridor() -> (Aabb, Vec<Aabb>) {
        let b = |min: [f64; 3], max: [f64; 3]| Aabb {
            min: Vector3::from(min),
            max: Vector3::from(max),
        };
        let room = b([-12.0, -1.5, -0.93], [25.0, 1.5, 2.07]);
        let obstacles = vec![
            b([4.0, 1.2, -0.93], [4.8, 1.5, 2.07]),
            b([11.0, -1.5, -0.93], [11.6, -1.1, 2.07]),
            b([-5.0, 1.1, -0.93], [-4.4, 1.5, 2.07]),
            b([18.0, -0.4, -0.93], [18.5, 0.1, 2.07]),
        ];
        (room, obstacles)
    }

    /// The nearest hit along `dir` from `origin`: the room from inside, obstacles from outside.
    fn cast(origin: &Vector3<f64>, dir: &Vector3<f64>, room: &Aabb, obstacles: &[Aabb]) -> f64 {
        let mut exit = f64::INFINITY;
        for k in 0..3 {
            if dir[k].abs() > 1e-12 {
                let bound = if dir[k] > 0.0 {
                    room.max[k]
                } else {
                    room.min[k]
                };
                exit = exit.min((bound - origin[k]) / dir[k]);
            }
        }
        let mut best = exit;
        for o in obstacles {
            let (mut t0, mut t1) = (0.0f64, f64::INFINITY);
            for k in 0..3 {
                if dir[k].abs() < 1e-12 {
                    if origin[k] < o.min[k] || origin[k] > o.max[k] {
                        t0 = f64::INFINITY;
                    }
                    continue;
                }
                let (a, b) = (
                    (o.min[k] - origin[k]) / dir[k],
                    (o.max[k] - origin[k]) / dir[k],
                );
                t0 = t0.max(a.min(b));
                t1 = t1.min(a.max(b));
            }
            if t0 <= t1 && t0 < best {
                best = t0;
            }
        }
        best
    }

    /// The cart's path: standing until 0.5 s, then up to 0.5 m/s at 1 m/s^2 along the
    /// corridor, and at `t_turn_s` turning left at 0.5 rad/s at once (a step of the yaw rate:
    /// a turn begins). Planar poses every 0.1 ms from -0.1 s, integrated.
    struct Cart {
        poses: Vec<(f64, f64, f64)>,
    }

    impl Cart {
        const STEP_S: f64 = 1e-4;

        fn new(t_turn_s: f64, until_s: f64) -> Cart {
            let (mut x, mut y, mut yaw) = (0.0f64, 0.0f64, 0.0f64);
            let mut poses = Vec::new();
            let mut t = -0.1;
            while t <= until_s + 0.01 {
                poses.push((x, y, yaw));
                let v = (t - 0.5).clamp(0.0, 0.5);
                let w = if t >= t_turn_s { 0.5 } else { 0.0 };
                x += v * yaw.cos() * Self::STEP_S;
                y += v * yaw.sin() * Self::STEP_S;
                yaw += w * Self::STEP_S;
                t += Self::STEP_S;
            }
            Cart { poses }
        }

        fn at(&self, t_s: f64) -> Isometry3<f64> {
            let (x, y, yaw) = self.poses[((t_s + 0.1) / Self::STEP_S).round() as usize];
            Isometry3::from_parts(
                Translation3::new(x, y, 0.0),
                UnitQuaternion::from_scaled_axis(Vector3::z() * yaw),
            )
        }
    }

    /// Scan `k` (ending at `k * 0.1` s): 32 beams, 1 deg apart in azimuth, each firing from
    /// where the cart is at its time, in the platform frame at that time.
    fn scan(k: usize, cart: &Cart) -> (f64, Vec<TimedPoint>) {
        let (room, obstacles) = corridor();
        let dt = 0.1;
        let t_end = k as f64 * dt;
        let mut points = Vec::new();
        for step in 0..360 {
            let t = -dt + (step + 1) as f64 * dt / 360.0;
            let pose = cart.at(t_end + t);
            let azimuth = (step as f64).to_radians();
            for beam in 0..32 {
                let elevation = (-25.0 + 40.0 * beam as f64 / 31.0f64).to_radians();
                let d = Vector3::new(
                    elevation.cos() * azimuth.cos(),
                    elevation.cos() * azimuth.sin(),
                    elevation.sin(),
                );
                let world_dir = pose.rotation * d;
                let r = cast(&pose.translation.vector, &world_dir, &room, &obstacles);
                if r.is_finite() && r < 60.0 {
                    points.push(TimedPoint {
                        position: Point3::from(d * r),
                        t_s: t,
                    });
                }
            }
        }
        (t_end, points)
    }

    #[test]
    fn a_turn_that_begins_inside_a_scan_is_followed_without_a_burst() {
        // The yaw rate steps 60% into scan 20; the scans from there are the ones that went
        // wrong with one constant velocity per scan (the scan fitted by its larger part, its
        // average velocity deskewing the next ones).
        let t_turn_s = 1.9 + 0.06;
        let cart = Cart::new(t_turn_s, 3.0);
        let mut odometry = Odometry::new(OdometryConfig::default());
        let mut worst = (0.0f64, 0.0f64);
        let mut knot = None;
        for k in 0..30 {
            let (t, points) = scan(k, &cart);
            let out = odometry.register(t, &points);
            let err = cart.at(t).inverse() * out.pose;
            if k >= 19 {
                worst.0 = worst.0.max(err.translation.vector.xy().norm());
                worst.1 = worst
                    .1
                    .max(err.rotation.euler_angles().2.abs().to_degrees());
            }
            if k == 20 {
                knot = out.registration.and_then(|r| r.motion.knot);
            }
        }
        // With one velocity per scan: 1.0 deg at the turn's first scan, 0.25 deg at the next.
        // (The position is loose: this corridor pins its length with a few recesses only.)
        assert!(
            worst.1 < 0.2 && worst.0 < 0.03,
            "worst error {worst:?} (m, deg)"
        );
        // The scan with the step says where its motion changed.
        let knot = knot.expect("the turn's first scan has a knot");
        assert!((knot.fraction - 0.6).abs() < 0.1, "{knot:?}");
    }
}
