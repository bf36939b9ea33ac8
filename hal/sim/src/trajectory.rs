//! The cart's run: where the platform is at any time.
//!
//! A run is built from the world's path ([`super::world::PathSpec`]): stand still, a few short
//! back-and-forth "correlation movements" (the thesis drove them at the start and the end to
//! align the sensor clocks by hand), stand still, `loops` counter-clockwise loops through the
//! waypoints and back to the start without stopping, stand still, correlation movements again,
//! stand still. Corners are rounded on arcs of `turn_radius_m`; the speed profile respects a
//! longitudinal acceleration bound and a lateral one (so the cart slows into turns); a small
//! seeded lateral wobble makes the path look driven by a person. The whole run is sampled
//! every 2 cm of travel (and at each pause), and [`Trajectory::state_at`] interpolates.

use std::f64::consts::PI;

use hal::frames::{wrap_angle, PlanarPose};
use serde::{Deserialize, Serialize};
use thiserror::Error;

use super::rng::Rng;
use super::world::PathSpec;

/// Distance between samples along the path, metres.
const STEP_M: f64 = 0.02;

/// The platform's pose and motion at one instant.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct PlatformState {
    /// Time since the start of the run, seconds.
    pub t_s: f64,
    /// Pose; `yaw_rad` is continuous over the run (it grows by 2 pi per loop), not wrapped.
    pub pose: PlanarPose,
    /// Velocity in E, x, metres per second.
    pub vx_mps: f64,
    /// Velocity in E, y, metres per second.
    pub vy_mps: f64,
    /// Yaw rate, radians per second (positive = turning left).
    pub yaw_rate_radps: f64,
    /// Speed along the platform's forward axis (negative when reversing), metres per second.
    pub forward_speed_mps: f64,
}

/// How the cart drives.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct TrajectoryConfig {
    /// Loops of the path.
    pub loops: u32,
    /// Cruise speed, metres per second.
    pub cruise_speed_mps: f64,
    /// Longitudinal acceleration bound, metres per second squared.
    pub max_accel_mps2: f64,
    /// Lateral (centripetal) acceleration bound in turns, metres per second squared.
    pub max_lateral_accel_mps2: f64,
    /// Radius of the arc that rounds each corner, metres.
    pub turn_radius_m: f64,
    /// Back-and-forth movements at the start and at the end.
    pub correlation_moves: u32,
    /// Length of each correlation movement, metres.
    pub correlation_distance_m: f64,
    /// Top speed of the correlation movements, metres per second.
    pub correlation_speed_mps: f64,
    /// Standing still at the start, between phases and at the end, seconds.
    pub pause_s: f64,
    /// Amplitude of the lateral wobble on the loops, metres.
    pub wobble_m: f64,
    /// Seed of the wobble.
    pub seed: u64,
}

impl Default for TrajectoryConfig {
    fn default() -> Self {
        TrajectoryConfig {
            loops: 3,
            cruise_speed_mps: 1.0,
            max_accel_mps2: 0.4,
            max_lateral_accel_mps2: 0.3,
            turn_radius_m: 1.0,
            correlation_moves: 2,
            correlation_distance_m: 0.5,
            correlation_speed_mps: 0.3,
            pause_s: 3.0,
            wobble_m: 0.02,
            seed: 1,
        }
    }
}

/// Why a trajectory cannot be built.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum TrajectoryError {
    /// A setting out of range.
    #[error("trajectory setting {name} = {value} is out of range ({allowed})")]
    Setting {
        /// The setting.
        name: &'static str,
        /// Its value.
        value: f64,
        /// What is allowed.
        allowed: &'static str,
    },
    /// Two consecutive path points coincide.
    #[error("path points {index} and {next} coincide at ({x}, {y})")]
    RepeatedPoint {
        /// Index in the driven polyline (0 = start).
        index: usize,
        /// The next index.
        next: usize,
        /// Where, x.
        x: f64,
        /// Where, y.
        y: f64,
    },
}

#[derive(Debug, Clone, Copy, PartialEq)]
struct Sample {
    t_s: f64,
    x_m: f64,
    y_m: f64,
    /// Unwrapped.
    yaw_rad: f64,
    /// Along the platform's forward axis, signed.
    speed_mps: f64,
}

/// A point of the geometric path before timing.
#[derive(Debug, Clone, Copy)]
struct PathPoint {
    x: f64,
    y: f64,
    /// Direction of travel.
    heading: f64,
    curvature: f64,
}

/// The cart's whole run, queryable at any time.
#[derive(Debug, Clone)]
pub struct Trajectory {
    samples: Vec<Sample>,
    loop_start_s: Vec<f64>,
    config: TrajectoryConfig,
}

impl Trajectory {
    /// The run along `path` (validated with its world) driven as `config` says.
    pub fn new(path: &PathSpec, config: &TrajectoryConfig) -> Result<Trajectory, TrajectoryError> {
        let c = config;
        for (name, value, ok, allowed) in [
            (
                "cruise_speed_mps",
                c.cruise_speed_mps,
                c.cruise_speed_mps > 0.0 && c.cruise_speed_mps <= 5.0,
                "0 < v <= 5",
            ),
            (
                "max_accel_mps2",
                c.max_accel_mps2,
                c.max_accel_mps2 > 0.0 && c.max_accel_mps2 <= 10.0,
                "0 < a <= 10",
            ),
            (
                "max_lateral_accel_mps2",
                c.max_lateral_accel_mps2,
                c.max_lateral_accel_mps2 > 0.0 && c.max_lateral_accel_mps2 <= 10.0,
                "0 < a <= 10",
            ),
            (
                "turn_radius_m",
                c.turn_radius_m,
                c.turn_radius_m > 0.0 && c.turn_radius_m <= 20.0,
                "0 < r <= 20",
            ),
            (
                "correlation_distance_m",
                c.correlation_distance_m,
                c.correlation_distance_m > 0.0 && c.correlation_distance_m <= 5.0,
                "0 < d <= 5",
            ),
            (
                "correlation_speed_mps",
                c.correlation_speed_mps,
                c.correlation_speed_mps > 0.0 && c.correlation_speed_mps <= 5.0,
                "0 < v <= 5",
            ),
            (
                "pause_s",
                c.pause_s,
                (0.0..=600.0).contains(&c.pause_s),
                "0..=600",
            ),
            (
                "wobble_m",
                c.wobble_m,
                (0.0..=0.5).contains(&c.wobble_m),
                "0..=0.5",
            ),
        ] {
            if !(ok && value.is_finite()) {
                return Err(TrajectoryError::Setting {
                    name,
                    value,
                    allowed,
                });
            }
        }
        let start = [path.start_x_m, path.start_y_m];
        let yaw0 = path.start_yaw_deg.to_radians();
        let ahead = [
            start[0] + c.correlation_distance_m * yaw0.cos(),
            start[1] + c.correlation_distance_m * yaw0.sin(),
        ];
        let mut run = Builder {
            samples: vec![Sample {
                t_s: 0.0,
                x_m: start[0],
                y_m: start[1],
                yaw_rad: yaw0,
                speed_mps: 0.0,
            }],
            config: c.clone(),
            rng: Rng::new(c.seed),
        };
        run.pause(c.pause_s);
        run.correlation(start, ahead)?;
        let mut polyline = vec![start];
        for _ in 0..c.loops {
            polyline.extend_from_slice(&path.waypoints);
            polyline.push(start);
        }
        let loop_start_s = if c.loops > 0 {
            run.drive(&polyline, c.cruise_speed_mps, false, c.wobble_m)?
        } else {
            Vec::new()
        };
        run.pause(c.pause_s);
        run.correlation(start, ahead)?;
        Ok(Trajectory {
            samples: run.samples,
            loop_start_s,
            config: c.clone(),
        })
    }

    /// The settings the run was built with.
    pub fn config(&self) -> &TrajectoryConfig {
        &self.config
    }

    /// Length of the run, seconds.
    pub fn duration_s(&self) -> f64 {
        self.samples.last().map_or(0.0, |s| s.t_s)
    }

    /// Times at which each loop starts, and the last one ends, at the start point (`loops + 1`
    /// entries, or none without loops), seconds.
    pub fn loop_boundaries_s(&self) -> &[f64] {
        &self.loop_start_s
    }

    /// The pose at time `t_s` (clamped to the run), yaw wrapped to [-pi, pi).
    pub fn pose_at(&self, t_s: f64) -> PlanarPose {
        let mut p = self.state_at(t_s).pose;
        p.yaw_rad = wrap_angle(p.yaw_rad);
        p
    }

    /// Pose and motion at time `t_s` (clamped to the run), linearly interpolated between
    /// samples 2 cm of travel apart.
    pub fn state_at(&self, t_s: f64) -> PlatformState {
        let s = &self.samples;
        let last = s.len() - 1;
        let t = t_s.clamp(0.0, s[last].t_s);
        // First sample with t_s > t, minus one: the segment holding t.
        let i = s
            .partition_point(|p| p.t_s <= t)
            .saturating_sub(1)
            .min(last.saturating_sub(1));
        let (a, b) = (s[i], s[(i + 1).min(last)]);
        let dt = b.t_s - a.t_s;
        let f = if dt > 0.0 { (t - a.t_s) / dt } else { 0.0 };
        let lerp = |u: f64, v: f64| u + f * (v - u);
        let yaw = lerp(a.yaw_rad, b.yaw_rad);
        let speed = lerp(a.speed_mps, b.speed_mps);
        let (vx, vy, yaw_rate) = if dt > 0.0 {
            (
                (b.x_m - a.x_m) / dt,
                (b.y_m - a.y_m) / dt,
                (b.yaw_rad - a.yaw_rad) / dt,
            )
        } else {
            (0.0, 0.0, 0.0)
        };
        PlatformState {
            t_s: t,
            pose: PlanarPose {
                x_m: lerp(a.x_m, b.x_m),
                y_m: lerp(a.y_m, b.y_m),
                yaw_rad: yaw,
            },
            vx_mps: vx,
            vy_mps: vy,
            yaw_rate_radps: yaw_rate,
            forward_speed_mps: speed,
        }
    }
}

struct Builder {
    samples: Vec<Sample>,
    config: TrajectoryConfig,
    rng: Rng,
}

impl Builder {
    fn last(&self) -> Sample {
        self.samples[self.samples.len() - 1]
    }

    fn pause(&mut self, seconds: f64) {
        if seconds > 0.0 {
            let mut s = self.last();
            s.t_s += seconds;
            s.speed_mps = 0.0;
            self.samples.push(s);
        }
    }

    fn correlation(&mut self, start: [f64; 2], ahead: [f64; 2]) -> Result<(), TrajectoryError> {
        let v = self.config.correlation_speed_mps;
        for _ in 0..self.config.correlation_moves {
            self.drive(&[start, ahead], v, false, 0.0)?;
            self.pause(0.5);
            self.drive(&[ahead, start], v, true, 0.0)?;
            self.pause(0.5);
        }
        if self.config.correlation_moves > 0 {
            self.pause(self.config.pause_s);
        }
        Ok(())
    }

    /// Drives along `polyline` from rest to rest, appending samples; returns the times at
    /// which the vertices equal to the polyline's first point are passed.
    fn drive(
        &mut self,
        polyline: &[[f64; 2]],
        top_speed_mps: f64,
        reverse: bool,
        wobble_m: f64,
    ) -> Result<Vec<f64>, TrajectoryError> {
        for i in 0..polyline.len().saturating_sub(1) {
            let (a, b) = (polyline[i], polyline[i + 1]);
            if (b[0] - a[0]).hypot(b[1] - a[1]) < 1e-6 {
                return Err(TrajectoryError::RepeatedPoint {
                    index: i,
                    next: i + 1,
                    x: a[0],
                    y: a[1],
                });
            }
        }
        let (points, marks_s) = fillet_path(polyline, self.config.turn_radius_m);
        let points = ease_curvature(&points);
        let n = points.len();
        if n < 2 {
            return Ok(Vec::new());
        }
        let length = (n - 1) as f64 * STEP_M;
        // Lateral wobble: two incommensurate sines with seeded phases, faded in and out over
        // the first and last 4 m so that the leg starts and ends on the path.
        let phases = [self.rng.uniform() * 2.0 * PI, self.rng.uniform() * 2.0 * PI];
        let (l1, l2) = (7.3, 17.9);
        let wobble = |s: f64| -> (f64, f64) {
            if wobble_m == 0.0 {
                return (0.0, 0.0);
            }
            let fade_len = 4.0f64.min(length / 2.0);
            let ramp = |u: f64| {
                let u = (u / fade_len).clamp(0.0, 1.0);
                u * u * (3.0 - 2.0 * u)
            };
            let dramp = |u: f64| {
                if u <= 0.0 || u >= fade_len {
                    0.0
                } else {
                    let x = u / fade_len;
                    6.0 * x * (1.0 - x) / fade_len
                }
            };
            let g = ramp(s) * ramp(length - s);
            let dg = dramp(s) * ramp(length - s) - ramp(s) * dramp(length - s);
            let k1 = 2.0 * PI / l1;
            let k2 = 2.0 * PI / l2;
            let w = 0.6 * (k1 * s + phases[0]).sin() + 0.4 * (k2 * s + phases[1]).sin();
            let dw = 0.6 * k1 * (k1 * s + phases[0]).cos() + 0.4 * k2 * (k2 * s + phases[1]).cos();
            (wobble_m * g * w, wobble_m * (dg * w + g * dw))
        };
        // Speed limit per sample, then the acceleration-bounded profile by a forward and a
        // backward pass (the classic time-optimal profile under |a| <= a_max).
        let a_max = self.config.max_accel_mps2;
        let a_lat = self.config.max_lateral_accel_mps2;
        let mut v: Vec<f64> = points
            .iter()
            .map(|p| {
                if p.curvature.abs() > 1e-9 {
                    top_speed_mps.min((a_lat / p.curvature.abs()).sqrt())
                } else {
                    top_speed_mps
                }
            })
            .collect();
        v[0] = 0.0;
        v[n - 1] = 0.0;
        for i in 1..n {
            v[i] = v[i].min((v[i - 1] * v[i - 1] + 2.0 * a_max * STEP_M).sqrt());
        }
        for i in (0..n - 1).rev() {
            v[i] = v[i].min((v[i + 1] * v[i + 1] + 2.0 * a_max * STEP_M).sqrt());
        }
        let t0 = self.last().t_s;
        let mut t = t0;
        let mut times = Vec::with_capacity(n);
        let mut prev_yaw = self.last().yaw_rad;
        let sign = if reverse { -1.0 } else { 1.0 };
        for i in 0..n {
            if i > 0 {
                let mean = 0.5 * (v[i - 1] + v[i]);
                t += STEP_M / mean.max(1e-3);
            }
            times.push(t);
            let s = i as f64 * STEP_M;
            let p = points[i];
            let (w, dw) = wobble(s);
            let (sin_h, cos_h) = p.heading.sin_cos();
            let heading = p.heading + dw.atan();
            let yaw = if reverse { heading + PI } else { heading };
            // Keep yaw continuous with the previous sample.
            let yaw = prev_yaw + wrap_angle(yaw - prev_yaw);
            prev_yaw = yaw;
            let sample = Sample {
                t_s: t,
                x_m: p.x - w * sin_h,
                y_m: p.y + w * cos_h,
                yaw_rad: yaw,
                speed_mps: sign * v[i],
            };
            if i == 0 {
                // The leg starts where the run stands: replace nothing, only continue.
                continue;
            }
            self.samples.push(sample);
        }
        Ok(marks_s
            .iter()
            .map(|&s_m| {
                let k = ((s_m / STEP_M).round() as usize).min(n - 1);
                times[k]
            })
            .collect())
    }
}

/// Arc length over which the steering eases into and out of a turn (the Gaussian's sigma),
/// metres. A line meeting an arc is a step in curvature: a yaw rate that jumps from 0 to
/// v / r in no time, which no cart pushed by a person does (its yaw rate ramps over a second
/// or so), and which a LIDAR's constant-velocity deskew of the 100 ms scan holding the step
/// cannot follow.
const EASE_SIGMA_M: f64 = 0.3;

/// The path with its curvature eased: positions smoothed along the arc length by a Gaussian
/// of [`EASE_SIGMA_M`] (point-reflected at the ends, which keeps straight stretches and both
/// end points exactly where they were), heading and curvature taken from the smoothed
/// positions. The corners are cut by a few millimetres; the curvature ramps instead of
/// stepping.
fn ease_curvature(points: &[PathPoint]) -> Vec<PathPoint> {
    let n = points.len();
    let half = (3.0 * EASE_SIGMA_M / STEP_M).ceil() as isize;
    // A straight leg has nothing to ease (and a short one, like the correlation movements,
    // is shorter than the kernel).
    if n < 3 || points.iter().all(|p| p.curvature == 0.0) {
        return points.to_vec();
    }
    let weights: Vec<f64> = (-half..=half)
        .map(|k| (-0.5 * (k as f64 * STEP_M / EASE_SIGMA_M).powi(2)).exp())
        .collect();
    let total: f64 = weights.iter().sum();
    // Point reflection about an end: p(-k) = 2 p(0) - p(k).
    let at = |i: isize| -> [f64; 2] {
        let last = n as isize - 1;
        let (base, j, sign) = if i < 0 {
            (0, -i, -1.0)
        } else if i > last {
            (last, 2 * last - i, -1.0)
        } else {
            (i, i, 1.0)
        };
        let j = j.clamp(0, last) as usize;
        let b = points[base as usize];
        if sign > 0.0 {
            [points[j].x, points[j].y]
        } else {
            [2.0 * b.x - points[j].x, 2.0 * b.y - points[j].y]
        }
    };
    let smooth: Vec<[f64; 2]> = (0..n as isize)
        .map(|i| {
            let mut p = [0.0; 2];
            for (k, w) in (-half..=half).zip(&weights) {
                let q = at(i + k);
                p[0] += w * q[0];
                p[1] += w * q[1];
            }
            [p[0] / total, p[1] / total]
        })
        .collect();
    let mut out: Vec<PathPoint> = (0..n)
        .map(|i| {
            let (a, b) = (smooth[i.saturating_sub(1)], smooth[(i + 1).min(n - 1)]);
            let h = (b[1] - a[1]).atan2(b[0] - a[0]);
            // Continuous with the geometric heading (which may be unwrapped past +-pi).
            let heading = points[i].heading + wrap_angle(h - points[i].heading);
            PathPoint {
                x: smooth[i][0],
                y: smooth[i][1],
                heading,
                curvature: 0.0,
            }
        })
        .collect();
    for i in 0..n {
        let (a, b) = (
            out[i.saturating_sub(1)].heading,
            out[(i + 1).min(n - 1)].heading,
        );
        let ds = STEP_M * ((i + 1).min(n - 1) - i.saturating_sub(1)) as f64;
        out[i].curvature = wrap_angle(b - a) / ds;
    }
    out
}

/// The polyline with its corners rounded on arcs, sampled every [`STEP_M`]; also the arc
/// lengths at which the path passes the vertices equal to its first point (the loop
/// boundaries; where such a vertex is a corner, the end of its arc).
fn fillet_path(polyline: &[[f64; 2]], radius_m: f64) -> (Vec<PathPoint>, Vec<f64>) {
    #[derive(Clone, Copy)]
    enum Piece {
        Line {
            a: [f64; 2],
            b: [f64; 2],
        },
        Arc {
            c: [f64; 2],
            r: f64,
            a0: f64,
            sweep: f64,
        },
    }
    let n = polyline.len();
    let dir = |i: usize| {
        let (a, b) = (polyline[i], polyline[i + 1]);
        let l = (b[0] - a[0]).hypot(b[1] - a[1]);
        ([(b[0] - a[0]) / l, (b[1] - a[1]) / l], l)
    };
    let mut pieces = Vec::new();
    let mut mark_pieces = vec![0usize];
    let mut cursor = polyline[0];
    for i in 1..n - 1 {
        let (u1, l1) = dir(i - 1);
        let (u2, l2) = dir(i);
        let phi = (u1[0] * u2[1] - u1[1] * u2[0]).atan2(u1[0] * u2[0] + u1[1] * u2[1]);
        let p = polyline[i];
        if phi.abs() < 1e-6 {
            if p == polyline[0] {
                pieces.push(Piece::Line { a: cursor, b: p });
                cursor = p;
                mark_pieces.push(pieces.len());
            }
            continue;
        }
        let half_tan = (phi.abs() / 2.0).tan();
        let tangent = (radius_m * half_tan).min(0.5 * l1).min(0.5 * l2);
        let r = tangent / half_tan;
        let t1 = [p[0] - u1[0] * tangent, p[1] - u1[1] * tangent];
        let side = phi.signum();
        let c = [t1[0] - side * u1[1] * r, t1[1] + side * u1[0] * r];
        pieces.push(Piece::Line { a: cursor, b: t1 });
        let a0 = (t1[1] - c[1]).atan2(t1[0] - c[0]);
        pieces.push(Piece::Arc {
            c,
            r,
            a0,
            sweep: phi,
        });
        if p == polyline[0] {
            mark_pieces.push(pieces.len());
        }
        cursor = [p[0] + u2[0] * tangent, p[1] + u2[1] * tangent];
    }
    pieces.push(Piece::Line {
        a: cursor,
        b: polyline[n - 1],
    });
    if polyline[n - 1] == polyline[0] {
        mark_pieces.push(pieces.len());
    }
    // Arc length at the start of each piece.
    let lengths: Vec<f64> = pieces
        .iter()
        .map(|p| match *p {
            Piece::Line { a, b } => (b[0] - a[0]).hypot(b[1] - a[1]),
            Piece::Arc { r, sweep, .. } => r * sweep.abs(),
        })
        .collect();
    let mut starts = vec![0.0];
    for l in &lengths {
        let last = starts[starts.len() - 1];
        starts.push(last + l);
    }
    let total = starts[starts.len() - 1];
    let marks = mark_pieces.iter().map(|&k| starts[k]).collect();
    let count = (total / STEP_M).floor() as usize + 1;
    let mut out = Vec::with_capacity(count + 1);
    let mut k = 0;
    for i in 0..count {
        let s = i as f64 * STEP_M;
        while k + 1 < pieces.len() && s > starts[k + 1] {
            k += 1;
        }
        out.push(eval(&pieces[k], s - starts[k]));
    }
    // End exactly at the last point (the final partial step is shortened away).
    if let Some(last) = out.last_mut() {
        *last = eval(&pieces[pieces.len() - 1], lengths[pieces.len() - 1]);
    }

    /// The point `s` metres into a piece.
    fn eval(piece: &Piece, s: f64) -> PathPoint {
        match *piece {
            Piece::Line { a, b } => {
                let l = (b[0] - a[0]).hypot(b[1] - a[1]).max(1e-12);
                let u = [(b[0] - a[0]) / l, (b[1] - a[1]) / l];
                PathPoint {
                    x: a[0] + u[0] * s,
                    y: a[1] + u[1] * s,
                    heading: u[1].atan2(u[0]),
                    curvature: 0.0,
                }
            }
            Piece::Arc { c, r, a0, sweep } => {
                let ang = a0 + sweep.signum() * s / r;
                PathPoint {
                    x: c[0] + r * ang.cos(),
                    y: c[1] + r * ang.sin(),
                    heading: ang + sweep.signum() * PI / 2.0,
                    curvature: sweep.signum() / r,
                }
            }
        }
    }
    (out, marks)
}

#[cfg(test)]
mod tests {
    use super::super::world::World;
    use super::*;

    fn default_run() -> (World, Trajectory) {
        let world = World::thesis_hallway();
        let t = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("trajectory");
        (world, t)
    }

    #[test]
    fn default_run_is_about_seven_minutes_and_starts_at_the_start() {
        let (_, t) = default_run();
        let d = t.duration_s();
        assert!((360.0..=480.0).contains(&d), "duration {d} s");
        let p = t.pose_at(0.0);
        assert_eq!((p.x_m, p.y_m, p.yaw_rad), (0.0, 1.2, 0.0));
        let end = t.pose_at(d);
        assert!(
            end.x_m.abs() < 1e-6 && (end.y_m - 1.2).abs() < 1e-6 && end.yaw_rad.abs() < 1e-6,
            "{end:?}"
        );
    }

    #[test]
    fn turns_ease_in_and_out() {
        // The yaw rate ramps into a turn instead of stepping (a person steering): its change
        // over 100 ms, one LIDAR scan, stays a fraction of the turn's rate.
        let (_, t) = default_run();
        let mut peak_rate = 0.0f64;
        let mut worst_change = 0.0f64;
        let mut time = 0.2;
        let rate = |t0: f64| {
            let (a, b) = (t.state_at(t0 - 0.05), t.state_at(t0 + 0.05));
            wrap_angle(b.pose.yaw_rad - a.pose.yaw_rad) / 0.1
        };
        while time < t.duration_s() - 0.2 {
            peak_rate = peak_rate.max(rate(time).abs());
            worst_change = worst_change.max((rate(time + 0.1) - rate(time)).abs());
            time += 0.01;
        }
        assert!(peak_rate > 0.3, "the loop turns: {peak_rate} rad/s");
        assert!(
            worst_change < 0.3 * peak_rate,
            "yaw rate changes {worst_change} rad/s within a scan (peak {peak_rate})"
        );
    }

    #[test]
    fn run_is_smooth_bounded_and_inside_the_corridors() {
        let (world, t) = default_run();
        let cfg = TrajectoryConfig::default();
        let dt = 0.01;
        let mut prev = t.state_at(0.0);
        let mut prev_speed = 0.0;
        let mut time = dt;
        let mut moved_backwards = false;
        while time <= t.duration_s() {
            let s = t.state_at(time);
            let step = (s.pose.x_m - prev.pose.x_m).hypot(s.pose.y_m - prev.pose.y_m);
            assert!(
                step <= cfg.cruise_speed_mps * dt * 1.05 + 1e-9,
                "jump {step} at {time}"
            );
            let dyaw = (s.pose.yaw_rad - prev.pose.yaw_rad).abs();
            assert!(dyaw < 0.01, "yaw step {dyaw} at {time}");
            let speed = s.forward_speed_mps;
            // The sampled profile may exceed the bound by the discretisation of one step.
            assert!(
                (speed - prev_speed).abs() / dt <= cfg.max_accel_mps2 * 1.6,
                "accel at {time}: {} -> {}",
                prev_speed,
                speed
            );
            moved_backwards |= speed < -0.1;
            let p = [s.pose.x_m, s.pose.y_m];
            for wall in &world.walls {
                for (a, b) in wall.segments() {
                    let d = super::super::world::geometry::point_segment_distance(p, a, b);
                    assert!(d > 0.5, "{d} m from wall {} at t {time}", wall.name);
                }
            }
            prev = s;
            prev_speed = speed;
            time += dt;
        }
        assert!(moved_backwards, "correlation movements reverse");
    }

    #[test]
    fn loops_close_and_turn_counter_clockwise() {
        let (world, t) = default_run();
        let b = t.loop_boundaries_s();
        assert_eq!(b.len(), 4);
        let start = world.start_pose();
        for (k, &tb) in b.iter().enumerate() {
            let s = t.state_at(tb);
            let d = (s.pose.x_m - start.x_m).hypot(s.pose.y_m - start.y_m);
            assert!(d < 0.05, "loop boundary {k} is {d} m from the start");
            let turned = s.pose.yaw_rad - start.yaw_rad;
            assert!(
                (turned - 2.0 * PI * k as f64).abs() < 0.05,
                "after {k} loops the cart has turned {turned} rad"
            );
        }
        for w in b.windows(2) {
            let lap = w[1] - w[0];
            assert!((120.0..150.0).contains(&lap), "lap {lap} s");
        }
    }

    #[test]
    fn seed_changes_only_the_wobble() {
        let world = World::thesis_hallway();
        let a = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("a");
        let b = Trajectory::new(
            &world.path,
            &TrajectoryConfig {
                seed: 2,
                ..TrajectoryConfig::default()
            },
        )
        .expect("b");
        let (pa, pb) = (a.pose_at(100.0), b.pose_at(100.0));
        let d = (pa.x_m - pb.x_m).hypot(pa.y_m - pb.y_m);
        assert!(d > 1e-4 && d < 0.1, "{d}");
    }
}
