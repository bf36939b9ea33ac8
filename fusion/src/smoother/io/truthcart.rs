//! truthcart's graph format: what the fusion process writes for every run, so any run can be
//! re-solved offline. One record a line, in time order; information matrices as upper
//! triangles, row-major; `#` starts a comment.
//!
//! ```text
//! VERTEX_SE2 id x y theta                      pose x_id (initial value)
//! VERTEX_XY id x y                             landmark l_id (marker id)
//! PRIOR_SE2 id x y theta I11 I12 I13 I22 I23 I33
//! PRIOR_XY id x y I11 I12 I22
//! EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33      x_i⁻¹ x_j measured
//! EDGE_BEARING_RANGE i l bearing range Ibb Ibr Irr       x_i to l_l, bearing CCW in x_i's frame
//! EDGE_SE2_XY i l x y I11 I12 I22              extension: l_l measured in x_i's frame (g2o's)
//! ```
//!
//! Pose and landmark ids are separate spaces (scan numbers and marker ids). A variable must be
//! declared by its VERTEX line before a factor uses it: that is what makes the file replayable
//! in time order. Robust kernels are not part of the format; the Gaussian part is written.

use std::io::Write;

use super::{information, insert_new, Fields, LineError};
use crate::smoother::factor::{Factor, Key, Measurement, Value, Values};
use crate::smoother::graph::FactorGraph;
use crate::smoother::se2::{Point2, Pose2};

/// Parses truthcart graph text.
pub fn parse(text: &str) -> Result<FactorGraph, LineError> {
    let mut graph = FactorGraph::new();
    let mut values = Values::new();
    for (i, l) in text.lines().enumerate() {
        let Some(f) = Fields::split(i + 1, l) else {
            continue;
        };
        let known = |key: Key| -> Result<(), LineError> {
            if values.contains(&key) {
                Ok(())
            } else {
                Err(f.err(format!(
                    "unknown id: {key} has no VERTEX line before this one"
                )))
            }
        };
        match f.tag {
            "VERTEX_SE2" => {
                f.expect(4, true, "id x y theta")?;
                let id = f.id(0, "id")?;
                let [x, y, th] = f.nums(1, ["x", "y", "theta"])?;
                insert_new(
                    &mut values,
                    &f,
                    Key::Pose(id),
                    Value::Pose(Pose2::new(x, y, th)),
                )?;
            }
            "VERTEX_XY" => {
                f.expect(3, true, "id x y")?;
                let id = f.id(0, "id")?;
                let [x, y] = f.nums(1, ["x", "y"])?;
                insert_new(
                    &mut values,
                    &f,
                    Key::Landmark(id),
                    Value::Point(Point2::new(x, y)),
                )?;
            }
            "PRIOR_SE2" => {
                f.expect(10, true, "id x y theta I11 I12 I13 I22 I23 I33")?;
                let id = f.id(0, "id")?;
                known(Key::Pose(id))?;
                let [x, y, th] = f.nums(1, ["x", "y", "theta"])?;
                let info = f.nums(4, ["I11", "I12", "I13", "I22", "I23", "I33"])?;
                let noise = information(&f, 3, &info)?;
                graph.add(
                    Factor::prior_pose2(id, Pose2::new(x, y, th), noise).map_err(|e| f.err(e.0))?,
                );
            }
            "PRIOR_XY" => {
                f.expect(6, true, "id x y I11 I12 I22")?;
                let id = f.id(0, "id")?;
                known(Key::Landmark(id))?;
                let [x, y] = f.nums(1, ["x", "y"])?;
                let info = f.nums(3, ["I11", "I12", "I22"])?;
                let noise = information(&f, 2, &info)?;
                graph.add(
                    Factor::prior_point2(id, Point2::new(x, y), noise).map_err(|e| f.err(e.0))?,
                );
            }
            "EDGE_SE2" => {
                f.expect(11, true, "i j dx dy dtheta I11 I12 I13 I22 I23 I33")?;
                let a = f.id(0, "i")?;
                let b = f.id(1, "j")?;
                known(Key::Pose(a))?;
                known(Key::Pose(b))?;
                let [dx, dy, dth] = f.nums(2, ["dx", "dy", "dtheta"])?;
                let info = f.nums(5, ["I11", "I12", "I13", "I22", "I23", "I33"])?;
                let noise = information(&f, 3, &info)?;
                graph.add(
                    Factor::between_pose2(a, b, Pose2::new(dx, dy, dth), noise)
                        .map_err(|e| f.err(e.0))?,
                );
            }
            "EDGE_BEARING_RANGE" => {
                f.expect(7, true, "i l bearing range Ibb Ibr Irr")?;
                let a = f.id(0, "i")?;
                let l = f.id(1, "l")?;
                known(Key::Pose(a))?;
                known(Key::Landmark(l))?;
                let [bearing, range] = f.nums(2, ["bearing", "range"])?;
                let info = f.nums(4, ["Ibb", "Ibr", "Irr"])?;
                let noise = information(&f, 2, &info)?;
                graph.add(
                    Factor::bearing_range(a, l, bearing, range, noise).map_err(|e| f.err(e.0))?,
                );
            }
            "EDGE_SE2_XY" => {
                f.expect(7, true, "i l x y I11 I12 I22")?;
                let a = f.id(0, "i")?;
                let l = f.id(1, "l")?;
                known(Key::Pose(a))?;
                known(Key::Landmark(l))?;
                let [x, y] = f.nums(2, ["x", "y"])?;
                let info = f.nums(4, ["I11", "I12", "I22"])?;
                let noise = information(&f, 2, &info)?;
                graph.add(
                    Factor::pose_point(a, l, Point2::new(x, y), noise).map_err(|e| f.err(e.0))?,
                );
            }
            other => return Err(f.err(format!("unknown tag {other:?}"))),
        }
    }
    graph.initial = values;
    Ok(graph)
}

fn id(key: &Key) -> u64 {
    match key {
        Key::Pose(i) | Key::Landmark(i) => *i,
    }
}

fn upper(m: &nalgebra::DMatrix<f64>) -> String {
    let n = m.nrows();
    let mut s = String::new();
    for r in 0..n {
        for c in r..n {
            s.push(' ');
            s.push_str(&m[(r, c)].to_string());
        }
    }
    s
}

fn write_vertex(out: &mut impl Write, key: &Key, v: &Value) -> std::io::Result<()> {
    match v {
        Value::Pose(p) => writeln!(out, "VERTEX_SE2 {} {} {} {}", id(key), p.x, p.y, p.theta),
        Value::Point(p) => writeln!(out, "VERTEX_XY {} {} {}", id(key), p.x, p.y),
    }
}

/// Writes `factors` with `values` (e.g. a solution) as vertices, in time order: each vertex
/// just before the first factor that uses it, then any vertex no factor uses. Numbers are
/// written in Rust's shortest round-trip form, so reading the file back is exact.
pub fn write(out: &mut impl Write, factors: &[Factor], values: &Values) -> std::io::Result<()> {
    let mut written = std::collections::HashSet::new();
    for f in factors {
        for k in f.keys() {
            if written.insert(*k) {
                if let Some(v) = values.get(k) {
                    write_vertex(out, k, v)?;
                }
            }
        }
        let info = upper(&f.noise().information());
        let k = f.keys();
        match f.measurement() {
            Measurement::PriorPose2(p) => writeln!(
                out,
                "PRIOR_SE2 {} {} {} {}{info}",
                id(&k[0]),
                p.x,
                p.y,
                p.theta
            )?,
            Measurement::PriorPoint2(p) => {
                writeln!(out, "PRIOR_XY {} {} {}{info}", id(&k[0]), p.x, p.y)?
            }
            Measurement::BetweenPose2(z) => writeln!(
                out,
                "EDGE_SE2 {} {} {} {} {}{info}",
                id(&k[0]),
                id(&k[1]),
                z.x,
                z.y,
                z.theta
            )?,
            Measurement::BearingRange { bearing, range } => writeln!(
                out,
                "EDGE_BEARING_RANGE {} {} {bearing} {range}{info}",
                id(&k[0]),
                id(&k[1])
            )?,
            Measurement::PosePoint(z) => writeln!(
                out,
                "EDGE_SE2_XY {} {} {} {}{info}",
                id(&k[0]),
                id(&k[1]),
                z.x,
                z.y
            )?,
        }
    }
    for (k, v) in values.iter() {
        if !written.contains(k) {
            write_vertex(out, k, v)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "# a tiny run\nVERTEX_SE2 0 0 1.2 0\nPRIOR_SE2 0 0 1.2 0 1600 0 0 1600 0 3283\nVERTEX_XY 3 2 0\nPRIOR_XY 3 2 0 16 0 16\nVERTEX_SE2 1 1 1.2 0\nEDGE_SE2 0 1 1 0 0 44 0 0 44 0 13131\nEDGE_BEARING_RANGE 1 3 -0.9 1.5 400 0 1000\n";

    #[test]
    fn reads_and_round_trips() {
        let g = parse(SAMPLE).unwrap();
        assert_eq!(g.factors.len(), 4);
        assert_eq!(g.initial.num_poses(), 2);
        let mut buf = Vec::new();
        write(&mut buf, &g.factors, &g.initial).unwrap();
        let again = parse(std::str::from_utf8(&buf).unwrap()).unwrap();
        assert_eq!(again.initial, g.initial);
        assert_eq!(again.factors.len(), g.factors.len());
        for (a, b) in again.factors.iter().zip(&g.factors) {
            assert_eq!(a.measurement(), b.measurement());
            assert!((a.noise().information() - b.noise().information()).norm() < 1e-9);
        }
    }

    #[test]
    fn rejects_malformed_lines_with_their_number() {
        for (text, line, needle) in [
            ("VERTEX_SE2 0 0 0 0 9\n", 1, "expected 4 fields"),
            (
                "VERTEX_SE2 0 0 0 0\nPRIOR_SE2 0 0 0 0 1 0 0 1 0\n",
                2,
                "expected 10 fields",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
                2,
                "unknown id: x1",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_XY 0 0 0\nEDGE_BEARING_RANGE 0 0 0.1 2 1 2 1\n",
                3,
                "not positive definite",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_XY 0 0 0\nEDGE_BEARING_RANGE 0 0 0.1 nan 1 0 1\n",
                3,
                "not a finite number",
            ),
            (
                "VERTEX_XY 0 0 0\nPRIOR_XY 1 0 0 1 0 1\n",
                2,
                "unknown id: l1",
            ),
            ("EDGE_SE3 0 1\n", 1, "unknown tag"),
        ] {
            let (l, msg) = parse(text).unwrap_err();
            assert_eq!(l, line, "{msg}");
            assert!(msg.contains(needle), "{msg}");
        }
    }
}
