//! g2o's 2D format: `VERTEX_SE2 id x y theta`, `VERTEX_XY id x y`,
//! `EDGE_SE2 i j dx dy dtheta I11 I12 I13 I22 I23 I33`, `EDGE_SE2_XY i j x y I11 I12 I22`
//! (information matrices as upper triangles, row-major).
//!
//! Vertices of both kinds share one id space in g2o; an edge may name a vertex declared
//! anywhere in the file. `FIX id` lines are accepted and ignored (the solver fixes the gauge
//! itself, see [`crate::smoother::FactorGraph::anchor_gauge`]).

use std::collections::HashMap;

use super::{information, insert_new, Fields, LineError};
use crate::smoother::factor::{Factor, Key, Value, Values};
use crate::smoother::graph::FactorGraph;
use crate::smoother::se2::{Point2, Pose2};

/// Parses g2o text.
pub fn parse(text: &str) -> Result<FactorGraph, LineError> {
    let lines: Vec<Fields<'_>> = text
        .lines()
        .enumerate()
        .filter_map(|(i, l)| Fields::split(i + 1, l))
        .collect();
    // Pass 1: vertices, so edges may precede the vertices they name.
    let mut values = Values::new();
    let mut kind: HashMap<u64, Key> = HashMap::new();
    for f in &lines {
        match f.tag {
            "VERTEX_SE2" => {
                f.expect(4, true, "id x y theta")?;
                let id = f.id(0, "id")?;
                let [x, y, th] = f.nums(1, ["x", "y", "theta"])?;
                if kind.insert(id, Key::Pose(id)).is_some() {
                    return Err(f.err(format!("vertex {id} is defined twice")));
                }
                insert_new(
                    &mut values,
                    f,
                    Key::Pose(id),
                    Value::Pose(Pose2::new(x, y, th)),
                )?;
            }
            "VERTEX_XY" => {
                f.expect(3, true, "id x y")?;
                let id = f.id(0, "id")?;
                let [x, y] = f.nums(1, ["x", "y"])?;
                if kind.insert(id, Key::Landmark(id)).is_some() {
                    return Err(f.err(format!("vertex {id} is defined twice")));
                }
                insert_new(
                    &mut values,
                    f,
                    Key::Landmark(id),
                    Value::Point(Point2::new(x, y)),
                )?;
            }
            "EDGE_SE2" | "EDGE_SE2_XY" | "FIX" => {}
            other => return Err(f.err(format!("unknown tag {other:?} for g2o 2D"))),
        }
    }
    let vertex = |f: &Fields<'_>, i: usize, want_pose: bool| -> Result<u64, LineError> {
        let id = f.id(i, "vertex id")?;
        match kind.get(&id) {
            None => Err(f.err(format!("unknown vertex id {id}"))),
            Some(Key::Pose(_)) if want_pose => Ok(id),
            Some(Key::Landmark(_)) if !want_pose => Ok(id),
            Some(_) => Err(f.err(format!(
                "vertex {id} is not a {}",
                if want_pose { "VERTEX_SE2" } else { "VERTEX_XY" }
            ))),
        }
    };
    let mut graph = FactorGraph::new();
    for f in &lines {
        match f.tag {
            "EDGE_SE2" => {
                f.expect(11, true, "i j dx dy dtheta I11 I12 I13 I22 I23 I33")?;
                let i = vertex(f, 0, true)?;
                let j = vertex(f, 1, true)?;
                let [dx, dy, dth] = f.nums(2, ["dx", "dy", "dtheta"])?;
                let info = f.nums(5, ["I11", "I12", "I13", "I22", "I23", "I33"])?;
                let noise = information(f, 3, &info)?;
                let fac = Factor::between_pose2(i, j, Pose2::new(dx, dy, dth), noise)
                    .map_err(|e| f.err(e.0))?;
                graph.add(fac);
            }
            "EDGE_SE2_XY" => {
                f.expect(7, true, "i j x y I11 I12 I22")?;
                let i = vertex(f, 0, true)?;
                let j = vertex(f, 1, false)?;
                let [x, y] = f.nums(2, ["x", "y"])?;
                let info = f.nums(4, ["I11", "I12", "I22"])?;
                let noise = information(f, 2, &info)?;
                let fac =
                    Factor::pose_point(i, j, Point2::new(x, y), noise).map_err(|e| f.err(e.0))?;
                graph.add(fac);
            }
            "FIX" => {
                f.expect(1, true, "id")?;
                let id = f.id(0, "id")?;
                if !kind.contains_key(&id) {
                    return Err(f.err(format!("unknown vertex id {id}")));
                }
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
    fn reads_vertices_and_edges_in_any_order() {
        let g = parse(
            "EDGE_SE2 0 1 1 0 0 100 0 0 100 0 1000\nVERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 1 0 0\nVERTEX_XY 7 2 1\nEDGE_SE2_XY 1 7 1 1 10 0 10\n",
        )
        .unwrap();
        assert_eq!(g.factors.len(), 2);
        assert_eq!(g.initial.num_poses(), 2);
        assert_eq!(g.initial.num_landmarks(), 1);
        let info = g.factors[0].noise().information();
        assert!((info[(2, 2)] - 1000.0).abs() < 1e-9);
    }

    #[test]
    fn rejects_malformed_lines_with_their_number() {
        for (text, line, needle) in [
            ("VERTEX_SE2 0 0 0\n", 1, "expected 4 fields"),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 x 0\n",
                2,
                "not a finite number",
            ),
            (
                "VERTEX_SE2 0 0 0 0\n\nEDGE_SE2 0 5 1 0 0 1 0 0 1 0 1\n",
                3,
                "unknown vertex id 5",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_SE2 1 0 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 -1 0 1\n",
                3,
                "not positive definite",
            ),
            (
                "VERTEX_SE2 0 0 0 0\nVERTEX_XY 1 0 0\nEDGE_SE2 0 1 1 0 0 1 0 0 1 0 1\n",
                3,
                "not a VERTEX_SE2",
            ),
            ("VERTEX_SE3:QUAT 0 0 0 0 0 0 0 1\n", 1, "unknown tag"),
        ] {
            let (l, msg) = parse(text).unwrap_err();
            assert_eq!(l, line, "{msg}");
            assert!(msg.contains(needle), "{msg}");
        }
    }
}
