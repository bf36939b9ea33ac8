//! The run's factor graph as the fusion process grows it: one pose per registered scan, a
//! between factor per scan pair (noise from the registration's covariance), a prior on the
//! start pose and on every surveyed landmark, and a bearing-range factor per marker keyframe,
//! all fed to the incremental smoother as they happen.
//!
//! A keyframe's time falls between two scan poses. Its factor attaches to the *nearest* scan
//! pose, with the measurement moved into that pose's frame by the odometry's own motion over
//! the few tens of milliseconds between them (constant velocity over the scan pair). The
//! alternative, a pose per keyframe, would split a between factor in two with made-up noise
//! and break the one-pose-per-scan structure the smoother's fast path relies on; the motion
//! over at most half a scan period is known to well under a millimetre, far below the
//! measurement noise.

use std::collections::BTreeMap;

use nalgebra::{DMatrix, Matrix3, Vector3};

use crate::odometry::PlanarMotion;
use crate::smoother::batch::{levenberg_marquardt, LmParams, SolveError};
use crate::smoother::factor::{Factor, FactorError, Key, Measurement, Value, Values};
use crate::smoother::graph::FactorGraph;
use crate::smoother::isam::{Isam, IsamParams};
use crate::smoother::noise::{NoiseError, NoiseModel, Robust};
use crate::smoother::se2::{Point2, Pose2};

/// Why the graph refused an addition.
#[derive(Debug, thiserror::Error)]
pub enum GraphError {
    /// A factor could not be built (its keys or noise do not fit its measurement).
    #[error(transparent)]
    Factor(#[from] FactorError),
    /// A sigma or a registration covariance cannot serve as a noise model.
    #[error(transparent)]
    Noise(#[from] NoiseError),
    /// The smoother's update or the final batch solve failed.
    #[error(transparent)]
    Solve(#[from] SolveError),
}

/// Noise and policy of the graph (from the config's `[noise]` and `[markers]`).
#[derive(Debug, Clone)]
pub struct GraphConfig {
    /// The start pose prior: the platform's pose in E at the first scan.
    pub start: Pose2,
    /// Sigmas of the start pose prior (x m, y m, theta rad).
    pub start_sigmas: [f64; 3],
    /// Fallback between-factor sigmas when a registration has no usable covariance.
    pub odometry_sigmas: [f64; 3],
    /// The smallest sigmas a registration covariance is allowed (x, y, theta): the
    /// Hessian-based covariance of a well-constrained scan can claim sub-millimetre
    /// precision that the scan-to-map residual structure does not support.
    pub odometry_sigma_floor: [f64; 3],
    /// Prior sigma of each surveyed landmark, metres.
    pub landmark_prior_sigma_m: f64,
    /// Robust kernel on the marker factors.
    pub robust: Option<Robust>,
    /// Whether marker ids missing from the survey join as landmarks without a prior.
    pub add_unknown: bool,
    /// Smoother parameters.
    pub isam: IsamParams,
}

/// A marker measurement waiting for the scan poses around its time.
#[derive(Debug, Clone, Copy)]
pub struct KeyframeFactor {
    /// Keyframe time on the LIDAR timeline, microseconds.
    pub t_us: f64,
    /// The marker's dictionary ID (the landmark's key).
    pub marker: u32,
    /// Bearing of the marker from the platform origin at `t_us`, radians in the platform
    /// frame P, CCW from its +x.
    pub bearing_rad: f64,
    /// Range of the marker from the platform origin at `t_us`, metres.
    pub range_m: f64,
    /// Sigma of the bearing, radians.
    pub sigma_bearing_rad: f64,
    /// Sigma of the range, metres.
    pub sigma_range_m: f64,
}

/// What became of a keyframe.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum KeyframeOutcome {
    /// Added to the graph at pose `pose` (its id).
    Added {
        /// The pose the factor attaches to (the scan pose nearest the keyframe's time).
        pose: u64,
    },
    /// The marker is not in the survey and unknown ids are ignored.
    UnknownIgnored,
}

/// One pose of the graph.
#[derive(Debug, Clone, Copy)]
struct PoseNode {
    t_us: f64,
    /// The odometry step into this pose (identity for the first).
    motion: Pose2,
    /// Propagated covariance (between solves that touch it).
    covariance: Matrix3<f64>,
    /// The odometry alone from the start prior (for comparison).
    dead_reckoning: Pose2,
}

/// The growing graph and its incremental smoother.
pub struct RunGraph {
    config: GraphConfig,
    isam: Isam,
    poses: Vec<PoseNode>,
    survey: BTreeMap<u32, Point2>,
    landmarks: BTreeMap<u32, bool>,
    pending: Vec<KeyframeFactor>,
    final_values: Option<Values>,
    /// The factors of the final solve when they are not the smoother's (the end-of-run
    /// self-calibration rebuilt the marker factors).
    final_factors: Option<Vec<Factor>>,
    /// Every keyframe the graph holds a factor for, as it came (the self-calibration
    /// re-derives their factors with the measured delay and head mount).
    added: Vec<KeyframeFactor>,
    /// Keyframes dropped because their marker is unknown and ignored.
    pub unknown_ignored: u64,
}

impl RunGraph {
    /// An empty graph over the surveyed landmark positions `survey` (marker id -> x, y in E).
    pub fn new(config: GraphConfig, survey: BTreeMap<u32, Point2>) -> Self {
        RunGraph {
            isam: Isam::new(config.isam),
            config,
            poses: Vec::new(),
            survey,
            landmarks: BTreeMap::new(),
            pending: Vec::new(),
            final_values: None,
            final_factors: None,
            added: Vec::new(),
            unknown_ignored: 0,
        }
    }

    /// Poses so far.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// Whether there is no pose yet.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// Time of the newest pose.
    pub fn last_t_us(&self) -> Option<f64> {
        self.poses.last().map(|p| p.t_us)
    }

    /// Time of pose `id`.
    pub fn t_us(&self, id: u64) -> Option<f64> {
        self.poses.get(id as usize).map(|p| p.t_us)
    }

    /// The smoother (statistics, factors for the graph file).
    pub fn isam(&self) -> &Isam {
        &self.isam
    }

    /// Landmark ids in the graph.
    pub fn landmark_ids(&self) -> impl Iterator<Item = u32> + '_ {
        self.landmarks.keys().copied()
    }

    /// The surveyed position of marker `id`.
    pub fn surveyed(&self, id: u32) -> Option<Point2> {
        self.survey.get(&id).copied()
    }

    /// Adds the pose of a registered scan at `t_us` (the first one with the start prior,
    /// later ones with the between factor `motion` from the previous pose), then every
    /// pending keyframe the new pose brackets. Returns the keyframes added.
    pub fn add_scan(
        &mut self,
        t_us: f64,
        motion: Option<&PlanarMotion>,
    ) -> Result<Vec<(KeyframeFactor, KeyframeOutcome)>, GraphError> {
        let id = self.poses.len() as u64;
        let mut values = Values::new();
        let mut factors = Vec::new();
        let node = match self.poses.last() {
            None => {
                let cov =
                    Matrix3::from_diagonal(&Vector3::from(self.config.start_sigmas.map(|s| s * s)));
                factors.push(Factor::prior_pose2(
                    id,
                    self.config.start,
                    NoiseModel::from_sigmas(&self.config.start_sigmas)?,
                )?);
                values.insert_pose(id, self.config.start);
                PoseNode {
                    t_us,
                    motion: Pose2::identity(),
                    covariance: cov,
                    dead_reckoning: self.config.start,
                }
            }
            Some(prev) => {
                let (step, cov) = self.between(motion);
                factors.push(Factor::between_pose2(
                    id - 1,
                    id,
                    step,
                    NoiseModel::from_covariance(DMatrix::from_fn(3, 3, |r, c| cov[(r, c)]))?,
                )?);
                let from = self.pose(id - 1).unwrap_or(self.config.start);
                values.insert_pose(id, from.compose(&step));
                // Dead-reckoning propagation: exact for the marginal of a chain's newest
                // pose until a measurement closes a loop (then the smoother's marginal is
                // taken instead, see `add_keyframe_now`).
                let ad = step.inverse().adjoint();
                PoseNode {
                    t_us,
                    motion: step,
                    covariance: ad * prev.covariance * ad.transpose() + cov,
                    dead_reckoning: prev.dead_reckoning.compose(&step),
                }
            }
        };
        self.isam.update(factors, values)?;
        self.poses.push(node);
        let ready: Vec<KeyframeFactor>;
        (ready, self.pending) = self.pending.drain(..).partition(|k| k.t_us <= t_us);
        let mut out = Vec::new();
        for k in ready {
            let outcome = self.add_keyframe_now(&k)?;
            out.push((k, outcome));
        }
        Ok(out)
    }

    /// Queues a keyframe; it joins the graph once a pose at or after its time exists (at
    /// once if one does).
    pub fn add_keyframe(
        &mut self,
        k: KeyframeFactor,
    ) -> Result<Option<KeyframeOutcome>, GraphError> {
        if self.last_t_us().is_some_and(|t| k.t_us <= t) {
            return self.add_keyframe_now(&k).map(Some);
        }
        self.pending.push(k);
        Ok(None)
    }

    /// Keyframes still waiting for a pose after their time.
    pub fn pending_keyframes(&self) -> usize {
        self.pending.len()
    }

    fn add_keyframe_now(&mut self, k: &KeyframeFactor) -> Result<KeyframeOutcome, GraphError> {
        let surveyed = self.survey.get(&k.marker).copied();
        if surveyed.is_none() && !self.landmarks.contains_key(&k.marker) {
            log::warn!(
                "marker {} is not in the survey: {}",
                k.marker,
                if self.config.add_unknown {
                    "added as a landmark without a prior"
                } else {
                    "its measurements are ignored"
                }
            );
        }
        if surveyed.is_none() && !self.config.add_unknown {
            self.unknown_ignored += 1;
            return Ok(KeyframeOutcome::UnknownIgnored);
        }
        let (id, q, factor) = self.keyframe_factor(k)?;
        let mut factors = vec![factor];
        self.added.push(*k);
        let mut values = Values::new();
        if !self.landmarks.contains_key(&k.marker) {
            let initial = match surveyed {
                Some(s) => s,
                None => self
                    .pose(id)
                    .unwrap_or(self.config.start)
                    .transform_from(&q),
            };
            values.insert_point(u64::from(k.marker), initial);
            if let Some(s) = surveyed {
                let sigma = self.config.landmark_prior_sigma_m;
                factors.push(Factor::prior_point2(
                    u64::from(k.marker),
                    s,
                    NoiseModel::from_sigmas(&[sigma, sigma])?,
                )?);
            }
            self.landmarks.insert(k.marker, surveyed.is_some());
        }
        self.isam.update(factors, values)?;
        // A measurement changes the newest pose's marginal: take the smoother's.
        if let (Ok(cov), Some(last)) = (self.isam.latest_pose_covariance(), self.poses.last_mut()) {
            last.covariance = cov;
        }
        Ok(KeyframeOutcome::Added { pose: id })
    }

    /// A keyframe's bearing-range factor on the pose nearest its time: the pose, the measured
    /// point in that pose's frame, the factor.
    fn keyframe_factor(&self, k: &KeyframeFactor) -> Result<(u64, Point2, Factor), GraphError> {
        let (id, delta) = self.nearest_pose(k.t_us);
        // The measured point in the frame of the pose at t_us, then in pose `id`'s frame.
        let p = Point2::new(
            k.range_m * k.bearing_rad.cos(),
            k.range_m * k.bearing_rad.sin(),
        );
        let q = delta.transform_from(&p);
        let (bearing, range) = (q.y.atan2(q.x), q.norm());
        let mut noise = NoiseModel::from_sigmas(&[k.sigma_bearing_rad, k.sigma_range_m])?;
        if let Some(r) = self.config.robust {
            noise = noise.with_robust(r);
        }
        let factor = Factor::bearing_range(id, u64::from(k.marker), bearing, range, noise)?;
        Ok((id, q, factor))
    }

    /// Every keyframe the graph holds a factor for, as it was given.
    pub fn added_keyframes(&self) -> &[KeyframeFactor] {
        &self.added
    }

    /// The surveyed landmarks and their prior sigma, metres.
    pub fn survey(&self) -> (&BTreeMap<u32, Point2>, f64) {
        (&self.survey, self.config.landmark_prior_sigma_m)
    }

    /// Solves the whole graph again in batch with every marker factor rebuilt from
    /// `keyframes` (the added keyframes with corrected times and measurements, same order),
    /// from the current estimate. Returns (initial error, final error, iterations).
    pub fn resolve_with_keyframes(
        &mut self,
        keyframes: &[KeyframeFactor],
        params: &LmParams,
    ) -> Result<(f64, f64, usize), GraphError> {
        let mut factors: Vec<Factor> = self
            .isam
            .factors()
            .iter()
            .filter(|f| !matches!(f.measurement(), Measurement::BearingRange { .. }))
            .cloned()
            .collect();
        for k in keyframes {
            factors.push(self.keyframe_factor(k)?.2);
        }
        let graph = FactorGraph {
            factors,
            initial: self
                .final_values
                .clone()
                .unwrap_or_else(|| self.isam.estimate()),
        };
        let out = self.solve_batch(&graph, params)?;
        self.final_factors = Some(graph.factors);
        Ok(out)
    }

    /// Batch Levenberg-Marquardt over `graph`, then every pose's marginal covariance at the
    /// solution, which becomes the final estimate.
    fn solve_batch(
        &mut self,
        graph: &FactorGraph,
        params: &LmParams,
    ) -> Result<(f64, f64, usize), GraphError> {
        let report = levenberg_marquardt(graph, &graph.initial, params)?;
        let mut marginals = crate::smoother::marginals::Marginals::new(graph, &report.values)?;
        for (id, node) in self.poses.iter_mut().enumerate() {
            if let Ok(m) = marginals.covariance(&Key::Pose(id as u64)) {
                node.covariance = Matrix3::from_fn(|r, c| m[(r, c)]);
            }
        }
        let out = (report.initial_error, report.final_error, report.iterations);
        self.final_values = Some(report.values);
        Ok(out)
    }

    /// The pose nearest `t_us` and the motion from it to `t_us` (constant velocity over the
    /// scan pair around it).
    fn nearest_pose(&self, t_us: f64) -> (u64, Pose2) {
        let i = self.index_at_or_after(t_us);
        let id = match i {
            0 => 0,
            i if i >= self.poses.len() => self.poses.len() - 1,
            i => {
                if (self.poses[i].t_us - t_us) < (t_us - self.poses[i - 1].t_us) {
                    i
                } else {
                    i - 1
                }
            }
        };
        (id as u64, self.motion_from(id, t_us))
    }

    /// The odometry's motion from pose `id` to time `t_us`, by constant velocity over the
    /// scan pair containing `t_us` (extrapolated beyond the ends).
    fn motion_from(&self, id: usize, t_us: f64) -> Pose2 {
        let n = self.poses.len();
        if n < 2 {
            return Pose2::identity();
        }
        let t0 = self.poses[id].t_us;
        // The step whose interval holds t_us on this pose's side (the first or last step
        // beyond the ends); a negative fraction runs it backwards (Exp(-a xi) = Exp(a xi)^-1).
        let step_idx = if t_us >= t0 {
            (id + 1).min(n - 1)
        } else {
            id.max(1)
        };
        let dt = self.poses[step_idx].t_us - self.poses[step_idx - 1].t_us;
        if dt <= 0.0 {
            return Pose2::identity();
        }
        let f = (t_us - t0) / dt;
        Pose2::exp(&(self.poses[step_idx].motion.log() * f))
    }

    /// The smoother's current estimate of pose `id` (the batch solution after `finish`).
    pub fn pose(&self, id: u64) -> Option<Pose2> {
        if let Some(v) = &self.final_values {
            return v.pose(id);
        }
        match self.isam.estimate_of(&Key::Pose(id)) {
            Some(Value::Pose(p)) => Some(p),
            _ => None,
        }
    }

    /// The current estimate of landmark `id`.
    pub fn landmark(&self, id: u32) -> Option<Point2> {
        if let Some(v) = &self.final_values {
            return v.point(u64::from(id));
        }
        match self.isam.estimate_of(&Key::Landmark(u64::from(id))) {
            Some(Value::Point(p)) => Some(p),
            _ => None,
        }
    }

    /// The platform pose at `t_us` by SE(2) interpolation between the two poses around it
    /// (extrapolated with the odometry beyond the ends), with the nearer pose's covariance.
    pub fn pose_at(&self, t_us: f64) -> Option<(Pose2, Matrix3<f64>)> {
        self.interpolate(t_us, |id| self.pose(id))
    }

    /// The same for the odometry alone (dead reckoning from the start prior).
    pub fn odometry_pose_at(&self, t_us: f64) -> Option<Pose2> {
        self.interpolate(t_us, |id| {
            self.poses.get(id as usize).map(|p| p.dead_reckoning)
        })
        .map(|(p, _)| p)
    }

    fn interpolate(
        &self,
        t_us: f64,
        pose: impl Fn(u64) -> Option<Pose2>,
    ) -> Option<(Pose2, Matrix3<f64>)> {
        if self.poses.is_empty() {
            return None;
        }
        let i = self.index_at_or_after(t_us);
        if i == 0 || i >= self.poses.len() {
            let (id, delta) = self.nearest_pose(t_us);
            let p = pose(id)?;
            return Some((p.compose(&delta), self.poses[id as usize].covariance));
        }
        let (a, b) = (&self.poses[i - 1], &self.poses[i]);
        let f = ((t_us - a.t_us) / (b.t_us - a.t_us)).clamp(0.0, 1.0);
        let pa = pose(i as u64 - 1)?;
        let pb = pose(i as u64)?;
        let xi = pa.between(&pb).log();
        let p = pa.compose(&Pose2::exp(&(xi * f)));
        let cov = if f < 0.5 { a.covariance } else { b.covariance };
        Some((p, cov))
    }

    fn index_at_or_after(&self, t_us: f64) -> usize {
        self.poses.partition_point(|p| p.t_us < t_us)
    }

    fn between(&self, motion: Option<&PlanarMotion>) -> (Pose2, Matrix3<f64>) {
        let fallback =
            Matrix3::from_diagonal(&Vector3::from(self.config.odometry_sigmas.map(|s| s * s)));
        let Some(m) = motion else {
            return (Pose2::identity(), fallback * 100.0);
        };
        let mut cov = Matrix3::from_fn(|r, c| m.covariance[r][c]);
        let ok = cov.iter().all(|v| v.is_finite()) && cov.cholesky().is_some();
        if !ok {
            cov = fallback;
        }
        for (i, s) in self.config.odometry_sigma_floor.iter().enumerate() {
            cov[(i, i)] = cov[(i, i)].max(s * s);
        }
        (Pose2::new(m.x_m, m.y_m, m.theta_rad), cov)
    }

    /// The end-of-run pass: every pending keyframe is added at the last pose, then batch
    /// Levenberg-Marquardt over the whole graph from the incremental estimate, and the
    /// marginal covariance of every pose at the solution. Returns (initial error, final error,
    /// iterations).
    pub fn finish(&mut self, params: &LmParams) -> Result<(f64, f64, usize), GraphError> {
        for k in std::mem::take(&mut self.pending) {
            self.add_keyframe_now(&k)?;
        }
        let graph = self.factor_graph();
        self.solve_batch(&graph, params)
    }

    /// The whole graph with the current estimate as its values (what the run's graph file
    /// holds).
    pub fn factor_graph(&self) -> FactorGraph {
        FactorGraph {
            factors: self
                .final_factors
                .clone()
                .unwrap_or_else(|| self.isam.factors().to_vec()),
            initial: self
                .final_values
                .clone()
                .unwrap_or_else(|| self.isam.estimate()),
        }
    }

    /// Whether the batch pass has run.
    pub fn is_final(&self) -> bool {
        self.final_values.is_some()
    }
}
