//! The ROS `velodyne_pointcloud` YAML calibration (radians and metres).
//!
//! ```yaml
//! num_lasers: 64            # optional; must match the list when present
//! distance_resolution: 0.002
//! lasers:
//! - {laser_id: 0, rot_correction: -0.1249, vert_correction: -0.1530, dist_correction: 1.52,
//!    dist_correction_x: 1.55, dist_correction_y: 1.52, vert_offset_correction: 0.195,
//!    horiz_offset_correction: 0.026, focal_distance: 12.0, focal_slope: 1.4,
//!    min_intensity: 30, max_intensity: 235, two_pt_correction_available: true}
//! ```
//!
//! Required, as in velodyne-decoder 3.1.0 and the ROS driver: `distance_resolution` and, per
//! laser, `laser_id`, `rot_correction`, `vert_correction`; the rest default to 0
//! (`max_intensity` to 255). Intensity bounds may be written as floats and are floored, as
//! velodyne-decoder does.
//!
//! yaml-rust2's document tree has no positions, so the file is loaded through its event
//! parser into a small tree that remembers each node's line, for error messages.

use std::path::Path;

use yaml_rust2::parser::{Event, MarkedEventReceiver, Parser};
use yaml_rust2::scanner::Marker;

use super::{file_name, Calibration, CalibrationError, CalibrationSource, LaserCalibration};

#[derive(Debug)]
enum Value {
    Scalar(String),
    Seq(Vec<Node>),
    Map(Vec<(Node, Node)>),
}

#[derive(Debug)]
struct Node {
    value: Value,
    line: u32,
}

impl Node {
    fn get(&self, key: &str) -> Option<&Node> {
        match &self.value {
            Value::Map(entries) => entries
                .iter()
                .find(|(k, _)| matches!(&k.value, Value::Scalar(text) if text == key))
                .map(|(_, v)| v),
            _ => None,
        }
    }
}

/// A collection being built: a list, or a map with the key that awaits its value.
enum Frame {
    Seq {
        line: u32,
        items: Vec<Node>,
    },
    Map {
        line: u32,
        entries: Vec<(Node, Node)>,
        key: Option<Node>,
    },
}

/// Builds [`Node`]s from parser events.
#[derive(Default)]
struct TreeBuilder {
    stack: Vec<Frame>,
    done: Option<Node>,
    alias_line: Option<u32>,
}

impl TreeBuilder {
    fn push_value(&mut self, node: Node) {
        match self.stack.last_mut() {
            Some(Frame::Seq { items, .. }) => items.push(node),
            // Keys and values arrive alternately.
            Some(Frame::Map { entries, key, .. }) => match key.take() {
                Some(k) => entries.push((k, node)),
                None => *key = Some(node),
            },
            None => {
                // Only the first document is read.
                if self.done.is_none() {
                    self.done = Some(node);
                }
            }
        }
    }
}

impl MarkedEventReceiver for TreeBuilder {
    fn on_event(&mut self, ev: Event, mark: Marker) {
        let line = mark.line() as u32;
        match ev {
            Event::Scalar(text, ..) => self.push_value(Node {
                value: Value::Scalar(text),
                line,
            }),
            Event::SequenceStart(..) => self.stack.push(Frame::Seq {
                line,
                items: Vec::new(),
            }),
            Event::MappingStart(..) => self.stack.push(Frame::Map {
                line,
                entries: Vec::new(),
                key: None,
            }),
            Event::SequenceEnd | Event::MappingEnd => {
                let node = match self.stack.pop() {
                    Some(Frame::Seq { line, items }) => Node {
                        value: Value::Seq(items),
                        line,
                    },
                    Some(Frame::Map { line, entries, .. }) => Node {
                        value: Value::Map(entries),
                        line,
                    },
                    None => return,
                };
                self.push_value(node);
            }
            Event::Alias(_) => {
                self.alias_line.get_or_insert(line);
            }
            _ => {}
        }
    }
}

struct Ctx {
    file: String,
}

impl Ctx {
    fn err(
        &self,
        line: u32,
        laser: Option<usize>,
        field: &str,
        problem: impl Into<String>,
    ) -> CalibrationError {
        CalibrationError::Field {
            file: self.file.clone(),
            line: Some(line),
            laser,
            field: field.to_string(),
            problem: problem.into(),
        }
    }

    fn number(
        &self,
        node: &Node,
        laser: Option<usize>,
        field: &str,
    ) -> Result<f64, CalibrationError> {
        let Value::Scalar(text) = &node.value else {
            return Err(self.err(
                node.line,
                laser,
                field,
                "expected a number, found a list or map",
            ));
        };
        match text.trim().parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(
                node.line,
                laser,
                field,
                format!("not a finite number: {text:?}"),
            )),
        }
    }

    fn opt_number(
        &self,
        map: &Node,
        laser: Option<usize>,
        field: &str,
        default: f64,
    ) -> Result<f64, CalibrationError> {
        match map.get(field) {
            Some(n) => self.number(n, laser, field),
            None => Ok(default),
        }
    }

    fn req_number(
        &self,
        map: &Node,
        laser: Option<usize>,
        field: &str,
    ) -> Result<f64, CalibrationError> {
        match map.get(field) {
            Some(n) => self.number(n, laser, field),
            None => Err(self.err(map.line, laser, field, "missing")),
        }
    }

    fn intensity(
        &self,
        map: &Node,
        laser: Option<usize>,
        field: &str,
        default: f64,
    ) -> Result<u8, CalibrationError> {
        let v = self.opt_number(map, laser, field, default)?.floor();
        if (0.0..=255.0).contains(&v) {
            Ok(v as u8)
        } else {
            let line = map.get(field).map_or(map.line, |n| n.line);
            Err(self.err(line, laser, field, format!("{v} is not in 0..=255")))
        }
    }
}

/// Parses ROS YAML text; `path` names the file in errors and in the calibration's source.
pub fn parse(text: &str, path: Option<&Path>) -> Result<Calibration, CalibrationError> {
    let ctx = Ctx {
        file: file_name(path),
    };
    let mut builder = TreeBuilder::default();
    Parser::new_from_str(text)
        .load(&mut builder, false)
        .map_err(|e| CalibrationError::Syntax {
            file: ctx.file.clone(),
            format: "YAML",
            line: e.marker().line() as u32,
            column: e.marker().col() as u32 + 1,
            message: e.info().to_string(),
        })?;
    if let Some(line) = builder.alias_line {
        return Err(ctx.err(
            line,
            None,
            "*alias",
            "YAML aliases are not supported in calibration files",
        ));
    }
    let root = builder
        .done
        .ok_or_else(|| ctx.err(1, None, "lasers", "empty document"))?;
    if !matches!(root.value, Value::Map(_)) {
        return Err(ctx.err(root.line, None, "lasers", "top level must be a mapping"));
    }

    let distance_resolution_m = ctx.req_number(&root, None, "distance_resolution")?;
    if distance_resolution_m <= 0.0 {
        let line = root
            .get("distance_resolution")
            .map_or(root.line, |n| n.line);
        return Err(ctx.err(
            line,
            None,
            "distance_resolution",
            format!("must be positive, is {distance_resolution_m}"),
        ));
    }
    let lasers_node = root
        .get("lasers")
        .ok_or_else(|| ctx.err(root.line, None, "lasers", "missing"))?;
    let Value::Seq(items) = &lasers_node.value else {
        return Err(ctx.err(lasers_node.line, None, "lasers", "must be a list"));
    };

    let mut lasers: Vec<LaserCalibration> = Vec::with_capacity(items.len());
    for (position, item) in items.iter().enumerate() {
        if !matches!(item.value, Value::Map(_)) {
            return Err(ctx.err(
                item.line,
                Some(position),
                "lasers",
                "each laser must be a mapping",
            ));
        }
        let id = ctx.req_number(item, Some(position), "laser_id")?;
        if id.fract() != 0.0 || !(0.0..=255.0).contains(&id) {
            let line = item.get("laser_id").map_or(item.line, |n| n.line);
            return Err(ctx.err(
                line,
                Some(position),
                "laser_id",
                format!("{id} is not an integer in 0..=255"),
            ));
        }
        let laser_id = id as u8;
        let laser = Some(laser_id as usize);
        if lasers.iter().any(|l| l.laser_id == laser_id) {
            return Err(ctx.err(item.line, laser, "laser_id", "duplicate laser id"));
        }
        let dist_correction_x_m = ctx.opt_number(item, laser, "dist_correction_x", 0.0)?;
        let dist_correction_y_m = ctx.opt_number(item, laser, "dist_correction_y", 0.0)?;
        let two_pt = LaserCalibration::two_pt_rule(dist_correction_x_m, dist_correction_y_m);
        if let Some(flag) = item.get("two_pt_correction_available") {
            let stated = match &flag.value {
                Value::Scalar(text) => match text.trim() {
                    "true" | "True" | "TRUE" | "1" => Some(true),
                    "false" | "False" | "FALSE" | "0" => Some(false),
                    _ => None,
                },
                _ => None,
            };
            match stated {
                None => {
                    return Err(ctx.err(flag.line, laser, "two_pt_correction_available", "expected true or false"))
                }
                Some(stated) if stated != two_pt => log::warn!(
                    "{}:{}: laser {laser_id}: two_pt_correction_available: {stated} disagrees with \
                     dist_correction_x/y; using {two_pt} (non-zero x and y), as velodyne-decoder does",
                    ctx.file,
                    flag.line
                ),
                Some(_) => {}
            }
        }
        let l = LaserCalibration {
            laser_id,
            rot_correction_rad: ctx.req_number(item, laser, "rot_correction")?,
            vert_correction_rad: ctx.req_number(item, laser, "vert_correction")?,
            dist_correction_m: ctx.opt_number(item, laser, "dist_correction", 0.0)?,
            dist_correction_x_m,
            dist_correction_y_m,
            vert_offset_m: ctx.opt_number(item, laser, "vert_offset_correction", 0.0)?,
            horiz_offset_m: ctx.opt_number(item, laser, "horiz_offset_correction", 0.0)?,
            focal_distance_m: ctx.opt_number(item, laser, "focal_distance", 0.0)?,
            focal_slope: ctx.opt_number(item, laser, "focal_slope", 0.0)?,
            min_intensity: ctx.intensity(item, laser, "min_intensity", 0.0)?,
            max_intensity: ctx.intensity(item, laser, "max_intensity", 255.0)?,
            two_pt_correction_available: two_pt,
        };
        if l.min_intensity > l.max_intensity {
            return Err(ctx.err(
                item.line,
                laser,
                "min_intensity",
                format!(
                    "{} exceeds max_intensity {}",
                    l.min_intensity, l.max_intensity
                ),
            ));
        }
        lasers.push(l);
    }
    if lasers.is_empty() {
        return Err(ctx.err(lasers_node.line, None, "lasers", "no lasers"));
    }
    if let Some(n) = root.get("num_lasers") {
        let count = ctx.number(n, None, "num_lasers")?;
        if count != lasers.len() as f64 {
            return Err(ctx.err(
                n.line,
                None,
                "num_lasers",
                format!("says {count}, the list has {}", lasers.len()),
            ));
        }
    }
    lasers.sort_by_key(|l| l.laser_id);
    Ok(Calibration {
        distance_resolution_m,
        lasers,
        source: CalibrationSource::RosYaml(path.map(Path::to_path_buf)),
    })
}

/// Writes a calibration in the ROS YAML format (full precision, every field), e.g. to save
/// one recovered from the unit's status block for velodyne-decoder or the ROS driver.
pub fn to_string(calibration: &Calibration) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    // Writing to a String cannot fail.
    let _ = writeln!(s, "# {}", calibration.source);
    let _ = writeln!(s, "num_lasers: {}", calibration.lasers.len());
    let _ = writeln!(
        s,
        "distance_resolution: {:?}",
        calibration.distance_resolution_m
    );
    let _ = writeln!(s, "lasers:");
    for l in &calibration.lasers {
        let _ = writeln!(s, "- laser_id: {}", l.laser_id);
        let _ = writeln!(s, "  rot_correction: {:?}", l.rot_correction_rad);
        let _ = writeln!(s, "  vert_correction: {:?}", l.vert_correction_rad);
        let _ = writeln!(s, "  dist_correction: {:?}", l.dist_correction_m);
        let _ = writeln!(s, "  dist_correction_x: {:?}", l.dist_correction_x_m);
        let _ = writeln!(s, "  dist_correction_y: {:?}", l.dist_correction_y_m);
        let _ = writeln!(s, "  vert_offset_correction: {:?}", l.vert_offset_m);
        let _ = writeln!(s, "  horiz_offset_correction: {:?}", l.horiz_offset_m);
        let _ = writeln!(s, "  focal_distance: {:?}", l.focal_distance_m);
        let _ = writeln!(s, "  focal_slope: {:?}", l.focal_slope);
        let _ = writeln!(s, "  min_intensity: {}", l.min_intensity);
        let _ = writeln!(s, "  max_intensity: {}", l.max_intensity);
        let _ = writeln!(
            s,
            "  two_pt_correction_available: {}",
            l.two_pt_correction_available
        );
    }
    s
}

impl Calibration {
    /// This calibration as ROS YAML text (see [`to_string`]).
    pub fn to_ros_yaml_string(&self) -> String {
        to_string(self)
    }
}

#[cfg(test)]
mod tests {
    use super::super::CalibrationTolerance;
    use super::*;
    use crate::test_files::*;

    #[test]
    fn sztaki_yaml_parses() {
        let c = Calibration::from_ros_yaml(SZTAKI_YAML).expect("parse");
        c.validate().expect("valid");
        assert_eq!(c.lasers.len(), 64);
        assert_eq!(c.distance_resolution_m, 0.002);
        let l0 = c.laser(0).expect("0");
        assert_eq!(l0.rot_correction_rad, -0.1248942899601548);
        assert_eq!(l0.dist_correction_m, 1.5195264000000002);
        assert_eq!((l0.min_intensity, l0.max_intensity), (30, 235));
        assert_eq!(c.laser(1).expect("1").max_intensity, 255); // absent: default
        assert!(c.lasers.iter().all(|l| l.two_pt_correction_available));
    }

    #[test]
    fn utexas_two_point_flag_follows_the_corrections() {
        // The file says `two_pt_correction_available: true` with zero x/y corrections;
        // velodyne-decoder (and gen_calibration.py) treat that as unavailable.
        let c = Calibration::from_ros_yaml(UTEXAS_YAML).expect("parse");
        assert_eq!(c.lasers.len(), 64);
        assert!(c.lasers.iter().all(|l| !l.two_pt_correction_available));
        assert!((c.laser(0).expect("0").dist_correction_m - 0.1).abs() < 1e-6);
    }

    #[test]
    fn yaml_writer_round_trips() {
        let c = Calibration::from_db_xml(SZTAKI_XML).expect("xml");
        let text = c.to_ros_yaml_string();
        let back = Calibration::from_ros_yaml_str(&text).expect("re-parse");
        assert!(c
            .compare_with(&back, &CalibrationTolerance::PRINTING)
            .is_empty());
        assert_eq!(c.lasers, back.lasers);
    }

    #[test]
    fn errors_name_line_laser_and_field() {
        let text = std::fs::read_to_string(SZTAKI_YAML).expect("read");
        let needle = "vert_correction: 0.04339494149708345";
        let at = text.find(needle).expect("laser 2 vert");
        let line = text[..at].matches('\n').count() as u32 + 1;
        let patched = text.replace(needle, "vert_correction: up");
        let err = Calibration::from_ros_yaml_str(&patched).unwrap_err();
        match &err {
            CalibrationError::Field {
                line: l,
                laser,
                field,
                ..
            } => {
                assert_eq!(*l, Some(line));
                assert_eq!(*laser, Some(2));
                assert_eq!(field, "vert_correction");
            }
            other => panic!("unexpected {other:?}"),
        }
        assert!(
            err.to_string().contains("laser 2: field `vert_correction`"),
            "{err}"
        );

        let patched = text.replacen("  rot_correction: -0.1248942899601548\n", "", 1);
        let err = Calibration::from_ros_yaml_str(&patched).unwrap_err();
        assert!(
            matches!(&err, CalibrationError::Field { laser: Some(0), field, .. } if field == "rot_correction"),
            "{err}"
        );

        let patched = text.replacen("laser_id: 1\n", "laser_id: 0\n", 1);
        assert!(Calibration::from_ros_yaml_str(&patched)
            .unwrap_err()
            .to_string()
            .contains("duplicate"));

        let patched = text.replacen("max_intensity: 235", "max_intensity: 256", 1);
        assert!(Calibration::from_ros_yaml_str(&patched).is_err());

        let err = Calibration::from_ros_yaml_str("lasers: [\n").unwrap_err();
        assert!(
            matches!(err, CalibrationError::Syntax { format: "YAML", .. }),
            "{err}"
        );

        let err = Calibration::from_ros_yaml_str("distance_resolution: 0.002\nnum_lasers: 2\nlasers:\n- {laser_id: 0, rot_correction: 0, vert_correction: 0}\n").unwrap_err();
        assert!(err.to_string().contains("num_lasers"), "{err}");

        let ok = Calibration::from_ros_yaml_str("distance_resolution: 0.002\nlasers:\n- {laser_id: 0, rot_correction: 0, vert_correction: 0.1, min_intensity: 10.7}\n").expect("minimal");
        assert_eq!(ok.lasers[0].min_intensity, 10);
    }
}
