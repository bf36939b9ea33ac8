//! GTSAM's 2D dataset format, read exactly as `gtsam::load2D` (and `gtsam.load2D` in Python)
//! reads it with its defaults (`NoiseFormatAUTO`, no kernel):
//!
//! - `VERTEX2|VERTEX_SE2|VERTEX id x y yaw`: pose `id`; `VERTEX_XY id x y`: landmark `L(id)`.
//! - `EDGE2|EDGE|EDGE_SE2|ODOMETRY i j dx dy dyaw v0 v1 v2 v3 v4 v5`: a between factor whose
//!   six numbers are a *covariance*, in one of two layouts told apart by their zeros (GTSAM's
//!   AUTO rule): `v0,v2,v3 != 0` and `v1,v4,v5 == 0` is TORO order
//!   `[[v0 v1 v4] [v1 v2 v5] [v4 v5 v3]]` ("NoiseFormatGRAPH"); `v0,v3,v5 != 0` and
//!   `v1,v2,v4 == 0` is the upper triangle `[[v0 v1 v2] [v1 v3 v4] [v2 v4 v5]]`
//!   ("NoiseFormatCOV"); anything else is rejected, as GTSAM does.
//! - `BR i j bearing range bearing_sigma range_sigma`: bearing-range from pose `i` to `L(j)`.
//! - `LANDMARK i j x y v1 v2 v3`: landmark `L(j)` seen at `(x, y)` in pose `i`'s frame,
//!   converted to bearing `atan2(y, x)` and range `|(x, y)|`; if `|v1 - v3| < 1e-4` the sigmas
//!   are `sqrt(v1 / 10)` (bearing) and `sqrt(v1)` (range) (GTSAM assumes the x-y variance
//!   describes a sighting at 10 m), otherwise both are 1.
//! - Other tags are skipped, like `load2D` does.
//!
//! Initial values: vertices first; then, as factors are read, a missing first pose is the
//! identity, a missing second pose is `first · measured`, and a missing landmark is placed at
//! its measured bearing and range from the pose.

use super::{insert_new, Fields, LineError};
use crate::smoother::factor::{Factor, Key, Value, Values};
use crate::smoother::graph::FactorGraph;
use crate::smoother::noise::NoiseModel;
use crate::smoother::se2::{Point2, Pose2};
use nalgebra::DMatrix;

/// GTSAM's AUTO rule for the six noise numbers of an edge: the covariance matrix, or why not.
pub fn edge_covariance(v: &[f64; 6]) -> Result<DMatrix<f64>, String> {
    let nz = |x: f64| x != 0.0;
    let m = if nz(v[0]) && !nz(v[1]) && nz(v[2]) && nz(v[3]) && !nz(v[4]) && !nz(v[5]) {
        [v[0], v[1], v[4], v[1], v[2], v[5], v[4], v[5], v[3]]
    } else if nz(v[0]) && !nz(v[1]) && !nz(v[2]) && nz(v[3]) && !nz(v[4]) && nz(v[5]) {
        [v[0], v[1], v[2], v[1], v[3], v[4], v[2], v[4], v[5]]
    } else {
        return Err("unrecognized covariance matrix format (GTSAM's AUTO rule accepts only TORO-order or upper-triangle layouts with the diagonal set and cross terms zero)".into());
    };
    Ok(DMatrix::from_row_slice(3, 3, &m))
}

/// Parses GTSAM dataset text.
pub fn parse(text: &str) -> Result<FactorGraph, LineError> {
    let lines: Vec<Fields<'_>> = text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| Fields::split(i + 1, l))
        .collect();
    let mut values = Values::new();
    for f in &lines {
        match f.tag {
            "VERTEX2" | "VERTEX_SE2" | "VERTEX" => {
                f.expect(4, false, "id x y yaw")?;
                let id = f.id(0, "id")?;
                let [x, y, th] = f.nums(1, ["x", "y", "yaw"])?;
                insert_new(
                    &mut values,
                    f,
                    Key::Pose(id),
                    Value::Pose(Pose2::new(x, y, th)),
                )?;
            }
            "VERTEX_XY" => {
                f.expect(3, false, "id x y")?;
                let id = f.id(0, "id")?;
                let [x, y] = f.nums(1, ["x", "y"])?;
                insert_new(
                    &mut values,
                    f,
                    Key::Landmark(id),
                    Value::Point(Point2::new(x, y)),
                )?;
            }
            _ => {}
        }
    }
    let mut graph = FactorGraph::new();
    for f in &lines {
        match f.tag {
            "EDGE2" | "EDGE" | "EDGE_SE2" | "ODOMETRY" => {
                f.expect(11, false, "i j dx dy dyaw and 6 covariance numbers")?;
                let i = f.id(0, "i")?;
                let j = f.id(1, "j")?;
                let [dx, dy, dth] = f.nums(2, ["dx", "dy", "dyaw"])?;
                let v = f.nums(5, ["v0", "v1", "v2", "v3", "v4", "v5"])?;
                let cov = edge_covariance(&v).map_err(|m| f.err(m))?;
                let noise =
                    NoiseModel::from_covariance(cov).map_err(|e| f.err(format!("noise: {e}")))?;
                let z = Pose2::new(dx, dy, dth);
                let fac = Factor::between_pose2(i, j, z, noise).map_err(|e| f.err(e.0))?;
                if !values.contains(&Key::Pose(i)) {
                    values.insert_pose(i, Pose2::identity());
                }
                if !values.contains(&Key::Pose(j)) {
                    let pi = values.pose(i).unwrap_or_default();
                    values.insert_pose(j, pi.compose(&z));
                }
                graph.add(fac);
            }
            "BR" | "LANDMARK" => {
                let (i, j, bearing, range, sb, sr);
                if f.tag == "BR" {
                    f.expect(6, false, "i j bearing range bearing_sigma range_sigma")?;
                    i = f.id(0, "i")?;
                    j = f.id(1, "j")?;
                    [bearing, range, sb, sr] =
                        f.nums(2, ["bearing", "range", "bearing_sigma", "range_sigma"])?;
                } else {
                    f.expect(7, false, "i j x y v1 v2 v3")?;
                    i = f.id(0, "i")?;
                    j = f.id(1, "j")?;
                    let [x, y, v1, _v2, v3] = f.nums(2, ["x", "y", "v1", "v2", "v3"])?;
                    bearing = y.atan2(x);
                    range = x.hypot(y);
                    (sb, sr) = if (v1 - v3).abs() < 1e-4 {
                        ((v1 / 10.0).sqrt(), v1.sqrt())
                    } else {
                        (1.0, 1.0)
                    };
                }
                let noise =
                    NoiseModel::from_sigmas(&[sb, sr]).map_err(|e| f.err(format!("noise: {e}")))?;
                let fac =
                    Factor::bearing_range(i, j, bearing, range, noise).map_err(|e| f.err(e.0))?;
                if !values.contains(&Key::Pose(i)) {
                    values.insert_pose(i, Pose2::identity());
                }
                if !values.contains(&Key::Landmark(j)) {
                    let p = values.pose(i).unwrap_or_default();
                    let local = Point2::new(range * bearing.cos(), range * bearing.sin());
                    values.insert_point(j, p.transform_from(&local));
                }
                graph.add(fac);
            }
            _ => {}
        }
    }
    graph.initial = values;
    Ok(graph)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_victoria_park_lines_as_load2d_does() {
        let g = parse(
            "ODOMETRY 0 1 0.5 0 0.1 0.0001 0 0 4e-06 0 4e-06\nLANDMARK 1 5 11.5 -3.2 0.4 0 0.4\nBR 1 6 0.5 3 0.1 0.2\nUNKNOWN_TAG 1 2 3\n",
        )
        .unwrap();
        assert_eq!(g.factors.len(), 3);
        // Odometry noise: covariance diag(1e-4, 4e-6, 4e-6).
        let info = g.factors[0].noise().information();
        assert!((info[(0, 0)] - 1e4).abs() < 1e-6 && (info[(2, 2)] - 2.5e5).abs() < 1e-3);
        // LANDMARK: sigmas sqrt(0.04) = 0.2 rad and sqrt(0.4) m.
        let info = g.factors[1].noise().information();
        assert!((info[(0, 0)] - 25.0).abs() < 1e-9 && (info[(1, 1)] - 2.5).abs() < 1e-9);
        // Initial values: x0 identity, x1 = x0 * odometry, l5 placed from x1.
        assert_eq!(g.initial.pose(0), Some(Pose2::identity()));
        let x1 = g.initial.pose(1).unwrap();
        assert!((x1.x - 0.5).abs() < 1e-12 && (x1.theta - 0.1).abs() < 1e-12);
        let l5 = g.initial.point(5).unwrap();
        let (b, r) = x1.bearing_range(&l5);
        assert!(
            (b - (-3.2f64).atan2(11.5)).abs() < 1e-12 && (r - 11.5f64.hypot(3.2)).abs() < 1e-12
        );
    }

    #[test]
    fn toro_order_is_a_covariance() {
        // w10000-style: inf_ff inf_fs inf_ss inf_rr inf_fr inf_sr, read as covariance.
        let g = parse("EDGE2 0 1 1 0 0 0.25 0 0.5 0.01 0 0\n").unwrap();
        let cov = g.factors[0].noise().information().try_inverse().unwrap();
        assert!((cov[(0, 0)] - 0.25).abs() < 1e-12);
        assert!((cov[(1, 1)] - 0.5).abs() < 1e-12);
        assert!((cov[(2, 2)] - 0.01).abs() < 1e-12);
    }

    #[test]
    fn rejects_malformed_lines_with_their_number() {
        for (text, line, needle) in [
            ("VERTEX2 0 0 0\n", 1, "expected 4 fields"),
            (
                "EDGE2 0 1 1 0 0 1 0.1 0 1 0 1\n",
                1,
                "unrecognized covariance",
            ),
            ("# c\nEDGE2 0 1 1 0 0 1 0 0 1\n", 2, "expected 11 fields"),
            ("BR 0 1 0.1 2 0 0.1\n", 1, "sigma"),
            ("BR 0 1 abc 2 0.1 0.1\n", 1, "not a finite number"),
            ("LANDMARK -1 1 0.1 2 0.1 0 0.1\n", 1, "non-negative integer"),
            ("VERTEX2 0 0 0 0\nVERTEX2 0 1 1 1\n", 2, "defined twice"),
        ] {
            let (l, msg) = parse(text).unwrap_err();
            assert_eq!(l, line, "{msg}");
            assert!(msg.contains(needle), "{msg}");
        }
    }
}
