//! Trajectories as TUM files, and drift against ground truth.
//!
//! TUM format: one pose per line, `t x y z qx qy qz qw`, `#` comments.
//!
//! Drift is measured the two ways the odometry literature does: the end error over the
//! distance travelled (after aligning the start poses), and the KITTI-style relative
//! translation error: for every start pose and segment length d, the translation error of
//! the estimated motion over the next d metres of true path, divided by d, averaged.
//! Both in the plane: the cart is planar and its odometry output is (x, y, yaw), so poses
//! are projected to the ground plane first (height, roll and pitch dropped).

use std::io::{self, Write};
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion, Vector3};
use thiserror::Error;

/// A pose with its time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StampedPose {
    /// Seconds (a run's host timeline).
    pub t_s: f64,
    /// The pose.
    pub pose: Isometry3<f64>,
}

/// Why a TUM file could not be read.
#[derive(Debug, Error)]
pub enum TumError {
    /// The file could not be read.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: PathBuf,
        /// The error.
        source: io::Error,
    },
    /// A line is not `t x y z qx qy qz qw`.
    #[error("{path}:{line}: {reason}")]
    Line {
        /// The file.
        path: PathBuf,
        /// Line number, from 1.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
}

/// Reads a TUM trajectory.
pub fn read_tum(path: impl AsRef<Path>) -> Result<Vec<StampedPose>, TumError> {
    let path = path.as_ref();
    let text = std::fs::read_to_string(path).map_err(|source| TumError::Io {
        path: path.to_owned(),
        source,
    })?;
    parse_tum(&text, path)
}

/// Parses TUM text; `origin` names it in errors.
pub fn parse_tum(text: &str, origin: &Path) -> Result<Vec<StampedPose>, TumError> {
    let mut out = Vec::new();
    for (n, line) in text.lines().enumerate() {
        let line = line.trim();
        if line.is_empty() || line.starts_with('#') {
            continue;
        }
        let err = |reason: String| TumError::Line {
            path: origin.to_owned(),
            line: n + 1,
            reason,
        };
        let v: Vec<f64> = line
            .split_whitespace()
            .map(|f| {
                f.parse::<f64>()
                    .map_err(|_| err(format!("not a number: {f:?}")))
            })
            .collect::<Result<_, _>>()?;
        if v.len() != 8 {
            return Err(err(format!(
                "{} fields, expected 8 (t x y z qx qy qz qw)",
                v.len()
            )));
        }
        let q = Quaternion::new(v[7], v[4], v[5], v[6]);
        if (q.norm() - 1.0).abs() > 1e-3 {
            return Err(err(format!("quaternion norm {} is not 1", q.norm())));
        }
        out.push(StampedPose {
            t_s: v[0],
            pose: Isometry3::from_parts(
                Translation3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(q),
            ),
        });
    }
    Ok(out)
}

/// Writes a TUM trajectory with a header comment.
pub fn write_tum(mut out: impl Write, header: &str, poses: &[StampedPose]) -> io::Result<()> {
    writeln!(out, "# {header}")?;
    writeln!(out, "# t x y z qx qy qz qw")?;
    for p in poses {
        let t = p.pose.translation.vector;
        let q = p.pose.rotation;
        writeln!(
            out,
            "{:.6} {:.6} {:.6} {:.6} {:.9} {:.9} {:.9} {:.9}",
            p.t_s, t.x, t.y, t.z, q.i, q.j, q.k, q.w
        )?;
    }
    Ok(())
}

/// The pose at `t_s`, interpolated between the two samples around it (linear in
/// translation, slerp in rotation); `None` outside the trajectory. `poses` must be sorted.
pub fn interpolate(poses: &[StampedPose], t_s: f64) -> Option<Isometry3<f64>> {
    let i = poses.partition_point(|p| p.t_s < t_s);
    if i == poses.len() {
        return None;
    }
    let b = poses[i];
    if i == 0 {
        return ((b.t_s - t_s).abs() < 1e-9).then_some(b.pose);
    }
    let a = poses[i - 1];
    let s = (t_s - a.t_s) / (b.t_s - a.t_s);
    let t = a
        .pose
        .translation
        .vector
        .lerp(&b.pose.translation.vector, s);
    let r = a.pose.rotation.slerp(&b.pose.rotation, s);
    Some(Isometry3::from_parts(Translation3::from(t), r))
}

/// The pose projected to the ground plane: (x, y, yaw), height, roll and pitch zero.
pub fn planar(pose: &Isometry3<f64>) -> Isometry3<f64> {
    let r = pose.rotation.to_rotation_matrix();
    let yaw = r[(1, 0)].atan2(r[(0, 0)]);
    let t = pose.translation.vector;
    Isometry3::new(Vector3::new(t.x, t.y, 0.0), Vector3::new(0.0, 0.0, yaw))
}

/// Planar drift of an estimated trajectory against ground truth.
#[derive(Debug, Clone, PartialEq)]
pub struct Drift {
    /// Poses compared (estimates inside the truth's time span).
    pub poses: usize,
    /// Length of the true path over the compared span, metres.
    pub distance_m: f64,
    /// Position error at the last pose after aligning the first, metres.
    pub end_error_m: f64,
    /// Largest position error along the way, metres.
    pub max_error_m: f64,
    /// Heading error at the last pose, radians.
    pub end_yaw_error_rad: f64,
    /// `end_error_m / distance_m`.
    pub end_drift: f64,
    /// (segment length m, mean relative translation error as a fraction, segments) for each
    /// requested length that fits in the run.
    pub relative: Vec<(f64, f64, usize)>,
}

/// Compares `estimate` (its own frame) with `truth` (interpolated at the estimate's times),
/// aligning the first compared pose; relative errors over `segments_m`.
pub fn drift(estimate: &[StampedPose], truth: &[StampedPose], segments_m: &[f64]) -> Drift {
    let pairs: Vec<(Isometry3<f64>, Isometry3<f64>)> = estimate
        .iter()
        .filter_map(|e| interpolate(truth, e.t_s).map(|g| (planar(&e.pose), planar(&g))))
        .collect();
    let mut out = Drift {
        poses: pairs.len(),
        distance_m: 0.0,
        end_error_m: 0.0,
        max_error_m: 0.0,
        end_yaw_error_rad: 0.0,
        end_drift: 0.0,
        relative: Vec::new(),
    };
    if pairs.len() < 2 {
        return out;
    }
    let align = pairs[0].1 * pairs[0].0.inverse();
    let mut along = vec![0.0];
    for w in pairs.windows(2) {
        let d = (w[1].1.translation.vector - w[0].1.translation.vector).norm();
        along.push(along.last().copied().unwrap_or(0.0) + d);
    }
    out.distance_m = *along.last().unwrap_or(&0.0);
    for (e, g) in &pairs {
        let err = ((align * e).translation.vector - g.translation.vector).norm();
        out.max_error_m = out.max_error_m.max(err);
    }
    let (e, g) = pairs[pairs.len() - 1];
    let last = g.inverse() * (align * e);
    out.end_error_m = ((align * e).translation.vector - g.translation.vector).norm();
    out.end_yaw_error_rad = last.rotation.euler_angles().2;
    out.end_drift = if out.distance_m > 0.0 {
        out.end_error_m / out.distance_m
    } else {
        0.0
    };
    for &len in segments_m {
        let mut sum = 0.0;
        let mut n = 0;
        let mut j = 0;
        for i in 0..pairs.len() {
            j = j.max(i);
            while j < pairs.len() && along[j] - along[i] < len {
                j += 1;
            }
            if j == pairs.len() {
                break;
            }
            let de = pairs[i].0.inverse() * pairs[j].0;
            let dg = pairs[i].1.inverse() * pairs[j].1;
            sum += (dg.inverse() * de).translation.vector.norm() / len;
            n += 1;
        }
        if n > 0 {
            out.relative.push((len, sum / n as f64, n));
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    fn line(n: usize, scale: f64) -> Vec<StampedPose> {
        (0..n)
            .map(|i| StampedPose {
                t_s: i as f64,
                pose: Isometry3::new(Vector3::new(i as f64 * scale, 0.0, 0.0), Vector3::zeros()),
            })
            .collect()
    }

    #[test]
    fn tum_round_trips_and_bad_lines_are_named() {
        let poses = line(3, 1.0);
        let mut buf = Vec::new();
        write_tum(&mut buf, "test", &poses).expect("write");
        let back =
            parse_tum(std::str::from_utf8(&buf).expect("utf8"), Path::new("x.tum")).expect("parse");
        assert_eq!(back.len(), 3);
        assert!((back[2].pose.translation.x - 2.0).abs() < 1e-9);
        let e = parse_tum("1 2 3\n", Path::new("x.tum"))
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.tum:1:"), "{e}");
    }

    #[test]
    fn one_percent_scale_error_is_one_percent_drift() {
        let truth = line(101, 1.0);
        let est = line(101, 1.01);
        let d = drift(&est, &truth, &[5.0, 10.0]);
        assert!((d.distance_m - 100.0).abs() < 1e-9);
        assert!((d.end_drift - 0.01).abs() < 1e-9);
        assert_eq!(d.relative.len(), 2);
        assert!((d.relative[0].1 - 0.01).abs() < 1e-9);
        let mid = interpolate(&truth, 2.5).expect("inside");
        assert!((mid.translation.x - 2.5).abs() < 1e-12);
        assert!(interpolate(&truth, 200.0).is_none());
    }
}
