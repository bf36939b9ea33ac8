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
//!    motion differs from the prediction (a turn begins), deskew again with the estimate and
//!    register again; when the residuals say the registration failed (a turn began or ended
//!    between scans), register again from yaw-rate hypotheses and keep the best fit;
//! 4. add the scan to the map and drop what the cart has left behind ([`map`]);
//! 5. report the planar relative motion with its covariance and the degeneracy analysis
//!    ([`planar`]), the between factor the smoother takes.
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

use nalgebra::{Isometry3, Matrix6, Point3, Vector6};

pub use map::VoxelMap;
pub use planar::PlanarMotion;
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
    /// Yaw offsets over one scan tried from the prediction when a registration's residuals
    /// are three times the typical ones (a turn began or ended), radians.
    pub recovery_yaw_offsets_rad: [f64; 4],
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
            // A cart turning at 0.55 rad/s (1 m radius at 0.55 m/s) turns 3.2 deg per scan.
            recovery_yaw_offsets_rad: [-0.06, -0.03, 0.03, 0.06],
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
    /// The first registration's residuals were too large and the scan was registered again
    /// from yaw hypotheses.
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
        let deskewed = |velocity: &Vector6<f64>| {
            let mut frame = raw.clone();
            if c.deskew {
                deskew::deskew(&mut frame, &raw_times, velocity);
            }
            frame
        };

        let Some((_, last_pose)) = self.last else {
            let frame = deskewed(&self.velocity);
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
        let mut recovered = false;
        // The gate may be wide (a turn's prediction error at 100 m is metres), the kernel not:
        // beyond a voxel a residual is no longer a surface seen twice.
        let kernel_m = sigma.min(c.voxel_size_m);
        // The motion during this scan is the motion being estimated (the scan runs from the
        // previous reference time to this one). The prediction deskews the first pass; when
        // the estimate differs from it (a turn begins, the cart stops), the scan is deskewed
        // again with the estimate and registered again, so that a smeared scan neither
        // registers badly nor enters the map.
        let register_from = |velocity: Vector6<f64>, initial: Isometry3<f64>| {
            let mut velocity = velocity;
            let mut initial = initial;
            let mut passes = 0;
            loop {
                let frame = deskewed(&velocity);
                let source = voxel::voxel_downsample(&frame, 1.5 * c.voxel_size_m);
                let reg = register::register_frame(
                    &source,
                    &self.map,
                    initial,
                    3.0 * sigma,
                    kernel_m,
                    &c.registration,
                );
                passes += 1;
                if !c.deskew || dt <= 0.0 || passes > c.max_redeskew_passes {
                    return (frame, source, reg, passes);
                }
                let estimated = deskew::se3_log(&(last_pose.inverse() * reg.pose)) / dt;
                let change = (estimated - velocity) * dt;
                let (dt_m, dr_rad) = (
                    change.fixed_rows::<3>(0).norm(),
                    change.fixed_rows::<3>(3).norm(),
                );
                if dt_m < c.redeskew_translation_m && dr_rad < c.redeskew_rotation_rad {
                    return (frame, source, reg, passes);
                }
                velocity = estimated;
                initial = reg.pose;
            }
        };
        let (mut frame, mut source, mut reg, mut passes) = register_from(self.velocity, prediction);
        // A turn that begins or ends between two scans puts the prediction a few degrees off,
        // which at 20 m is farther than the one-voxel correspondence search reaches, and the
        // registration settles in a wrong minimum: its residuals give it away. Then the scan
        // is registered again from yaw-rate hypotheses around the prediction and the pose
        // that explains the most points is kept.
        let rms = reg.residual_variance.sqrt();
        if let Some(typical) = self.typical_rms_m.filter(|&t| dt > 0.0 && rms > 3.0 * t) {
            let score = |source: &[Point3<f64>], r: &Registration| {
                register::fit_score(source, &self.map, &r.pose, 2.0 * typical)
            };
            let mut best = score(&source, &reg);
            for &dyaw in &c.recovery_yaw_offsets_rad {
                let mut velocity = self.velocity;
                velocity[5] += dyaw / dt;
                let initial = last_pose * deskew::se3_exp(&(velocity * dt));
                let (f, s, r, p) = register_from(velocity, initial);
                let sc = score(&s, &r);
                if sc > best {
                    best = sc;
                    (frame, source, reg, passes) = (f, s, r, p + passes);
                }
            }
            recovered = true;
        }
        let rms = reg.residual_variance.sqrt();
        self.typical_rms_m = Some(match self.typical_rms_m {
            // A slow average that a failed scan moves little.
            Some(t) => 0.95 * t + 0.05 * rms.min(3.0 * t),
            None => rms,
        });
        let pose = reg.pose;
        self.threshold.update(&(prediction.inverse() * pose));

        let delta = last_pose.inverse() * pose;
        if dt > 0.0 {
            self.velocity = deskew::se3_log(&delta) / dt;
        }
        let world_frame: Vec<Point3<f64>> = frame.iter().map(|p| pose * p).collect();
        self.map.add_points(&world_frame);
        self.map
            .remove_far(&Point3::from(pose.translation.vector), c.local_map_radius_m);
        self.last = Some((t_s, pose));

        let covariance = self.covariance(&reg);
        ScanOdometry {
            t_s,
            pose,
            registration: Some(ScanRegistration {
                motion: PlanarMotion::from_relative(&delta, &covariance),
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
