//! The vendor's db.xml calibration (a boost::serialization archive of the `DB` class).
//!
//! Units: angles in degrees, distances in centimetres (`distLSB_` too), focal slope
//! dimensionless. Read the way the ROS driver's converter `gen_calibration.py` reads it:
//! `enabled_` drops disabled lasers; `minIntensity_`/`maxIntensity_` are per-laser arrays;
//! cm become m by `* 0.01` and degrees become radians by `* (pi/180)`, exactly as that script
//! computes them in double precision, so a YAML made by it from the same db.xml parses to
//! bit-identical angles and distances.
//!
//! One deliberate difference: the script files intensity bounds under the wrong laser (it
//! appends each non-default value to the next free laser slot instead of the laser's own;
//! the sztaki YAML shows it). Here `minIntensity_[i]` belongs to laser `i`, as the vendor
//! means it; [`super::Calibration::compare`] then reports the YAML's misplaced bounds.

use std::path::Path;

use roxmltree::{Document, Node, ParsingOptions};

use super::{file_name, Calibration, CalibrationError, CalibrationSource, LaserCalibration};

const CM_TO_M: f64 = 0.01;
/// db.xml of every HDL-64E says 0.2 cm; used when `distLSB_` is absent (gen_calibration.py
/// writes 0.2 *metres* then, a bug we do not copy).
const DEFAULT_DIST_LSB_CM: f64 = 0.2;

struct Ctx<'a, 'input> {
    doc: &'a Document<'input>,
    file: String,
}

impl<'input> Ctx<'_, 'input> {
    fn line(&self, node: Node<'_, 'input>) -> u32 {
        self.doc.text_pos_at(node.range().start).row
    }

    fn err(
        &self,
        node: Node<'_, 'input>,
        laser: Option<usize>,
        field: &str,
        problem: impl Into<String>,
    ) -> CalibrationError {
        CalibrationError::Field {
            file: self.file.clone(),
            line: Some(self.line(node)),
            laser,
            field: field.to_string(),
            problem: problem.into(),
        }
    }

    fn text<'n>(
        &self,
        node: Node<'n, 'input>,
        laser: Option<usize>,
    ) -> Result<&'n str, CalibrationError> {
        node.text()
            .map(str::trim)
            .filter(|t| !t.is_empty())
            .ok_or_else(|| self.err(node, laser, node.tag_name().name(), "empty value"))
    }

    fn f64(&self, node: Node<'_, 'input>, laser: Option<usize>) -> Result<f64, CalibrationError> {
        let text = self.text(node, laser)?;
        match text.parse::<f64>() {
            Ok(v) if v.is_finite() => Ok(v),
            _ => Err(self.err(
                node,
                laser,
                node.tag_name().name(),
                format!("not a finite number: {text:?}"),
            )),
        }
    }

    fn int(&self, node: Node<'_, 'input>, laser: Option<usize>) -> Result<i64, CalibrationError> {
        let text = self.text(node, laser)?;
        text.parse::<i64>().map_err(|_| {
            self.err(
                node,
                laser,
                node.tag_name().name(),
                format!("not an integer: {text:?}"),
            )
        })
    }

    /// The `<item>` children of a boost `std::vector` (skipping `count`/`item_version`),
    /// checked against its `<count>`.
    fn items<'n>(&self, vec: Node<'n, 'input>) -> Result<Vec<Node<'n, 'input>>, CalibrationError> {
        let items: Vec<_> = elements(vec).filter(|n| n.has_tag_name("item")).collect();
        if let Some(count) = child(vec, "count") {
            let count = self.int(count, None)?;
            if count != items.len() as i64 {
                return Err(self.err(
                    vec,
                    None,
                    vec.tag_name().name(),
                    format!("<count> says {count} items, found {}", items.len()),
                ));
            }
        }
        Ok(items)
    }
}

fn elements<'a, 'input>(node: Node<'a, 'input>) -> impl Iterator<Item = Node<'a, 'input>> {
    node.children().filter(|n| n.is_element())
}

fn child<'a, 'input>(node: Node<'a, 'input>, name: &str) -> Option<Node<'a, 'input>> {
    elements(node).find(|n| n.has_tag_name(name))
}

/// Parses db.xml text; `path` names the file in errors and in the calibration's source.
pub fn parse(text: &str, path: Option<&Path>) -> Result<Calibration, CalibrationError> {
    let file = file_name(path);
    let options = ParsingOptions {
        // The archive starts with `<!DOCTYPE boost_serialization>`; roxmltree still guards
        // against entity expansion attacks with DTDs allowed.
        allow_dtd: true,
        nodes_limit: 1_000_000,
    };
    let doc = Document::parse_with_options(text, options).map_err(|e| {
        let pos = e.pos();
        CalibrationError::Syntax {
            file: file.clone(),
            format: "XML",
            line: pos.row,
            column: pos.col,
            message: e.to_string(),
        }
    })?;
    let ctx = Ctx { doc: &doc, file };
    let root = doc.root_element();
    // The archive root is <boost_serialization><DB>; accept a bare <DB> too.
    let db = if root.has_tag_name("DB") {
        root
    } else {
        child(root, "DB").ok_or_else(|| ctx.err(root, None, "DB", "no <DB> element"))?
    };

    let dist_lsb_cm = match child(db, "distLSB_") {
        Some(n) => ctx.f64(n, None)?,
        None => {
            log::warn!(
                "{}: no distLSB_, assuming {DEFAULT_DIST_LSB_CM} cm",
                ctx.file
            );
            DEFAULT_DIST_LSB_CM
        }
    };
    if dist_lsb_cm <= 0.0 {
        let node = child(db, "distLSB_").unwrap_or(db);
        return Err(ctx.err(
            node,
            None,
            "distLSB_",
            format!("must be positive, is {dist_lsb_cm}"),
        ));
    }

    let per_laser_ints = |name: &str| -> Result<Option<Vec<(i64, Node)>>, CalibrationError> {
        let Some(vec) = child(db, name) else {
            return Ok(None);
        };
        let values = ctx
            .items(vec)?
            .into_iter()
            .enumerate()
            .map(|(i, n)| ctx.int(n, Some(i)).map(|v| (v, n)))
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(values))
    };
    let enabled = per_laser_ints("enabled_")?;
    let min_intensity = per_laser_ints("minIntensity_")?;
    let max_intensity = per_laser_ints("maxIntensity_")?;
    let intensity_bound = |table: &Option<Vec<(i64, Node)>>,
                           id: usize,
                           name: &str,
                           default: u8|
     -> Result<u8, CalibrationError> {
        let Some(table) = table else {
            return Ok(default);
        };
        let Some(&(v, node)) = table.get(id) else {
            return Err(ctx.err(db, Some(id), name, format!("has no entry for laser {id}")));
        };
        u8::try_from(v).map_err(|_| ctx.err(node, Some(id), name, format!("{v} is not in 0..=255")))
    };

    let points = child(db, "points_").ok_or_else(|| ctx.err(db, None, "points_", "missing"))?;
    let mut lasers = Vec::new();
    for (position, item) in ctx.items(points)?.into_iter().enumerate() {
        let px = child(item, "px")
            .ok_or_else(|| ctx.err(item, Some(position), "px", "item without <px>"))?;
        let id_node =
            child(px, "id_").ok_or_else(|| ctx.err(px, Some(position), "id_", "missing"))?;
        let id = ctx.int(id_node, Some(position))?;
        let id = u8::try_from(id).map_err(|_| {
            ctx.err(
                id_node,
                Some(position),
                "id_",
                format!("{id} is not in 0..=255"),
            )
        })?;
        let laser = Some(id as usize);
        if let Some(enabled) = &enabled {
            match enabled.get(id as usize) {
                Some(&(0, _)) => continue,
                Some(_) => {}
                None => {
                    return Err(ctx.err(id_node, laser, "enabled_", "has no entry for this laser"))
                }
            }
        }
        let required = |name: &str| -> Result<f64, CalibrationError> {
            let n = child(px, name).ok_or_else(|| ctx.err(px, laser, name, "missing"))?;
            ctx.f64(n, laser)
        };
        // Older archives lack the two-point and intensity fields: zero, as gen_calibration.py
        // (which writes only what it finds) and every YAML reader then assume.
        let optional = |name: &str| -> Result<f64, CalibrationError> {
            match child(px, name) {
                Some(n) => ctx.f64(n, laser),
                None => Ok(0.0),
            }
        };
        let dist_correction_x_m = optional("distCorrectionX_")? * CM_TO_M;
        let dist_correction_y_m = optional("distCorrectionY_")? * CM_TO_M;
        let l = LaserCalibration {
            laser_id: id,
            rot_correction_rad: required("rotCorrection_")?.to_radians(),
            vert_correction_rad: required("vertCorrection_")?.to_radians(),
            dist_correction_m: required("distCorrection_")? * CM_TO_M,
            dist_correction_x_m,
            dist_correction_y_m,
            vert_offset_m: optional("vertOffsetCorrection_")? * CM_TO_M,
            horiz_offset_m: optional("horizOffsetCorrection_")? * CM_TO_M,
            focal_distance_m: optional("focalDistance_")? * CM_TO_M,
            focal_slope: optional("focalSlope_")?,
            min_intensity: intensity_bound(&min_intensity, id as usize, "minIntensity_", 0)?,
            max_intensity: intensity_bound(&max_intensity, id as usize, "maxIntensity_", 255)?,
            two_pt_correction_available: LaserCalibration::two_pt_rule(
                dist_correction_x_m,
                dist_correction_y_m,
            ),
        };
        if l.min_intensity > l.max_intensity {
            return Err(ctx.err(
                id_node,
                laser,
                "minIntensity_",
                format!(
                    "{} exceeds maxIntensity_ {}",
                    l.min_intensity, l.max_intensity
                ),
            ));
        }
        if lasers.iter().any(|o: &LaserCalibration| o.laser_id == id) {
            return Err(ctx.err(id_node, laser, "id_", "duplicate laser id"));
        }
        lasers.push(l);
    }
    if lasers.is_empty() {
        return Err(ctx.err(points, None, "points_", "no enabled lasers"));
    }
    lasers.sort_by_key(|l| l.laser_id);
    Ok(Calibration {
        distance_resolution_m: dist_lsb_cm * CM_TO_M,
        lasers,
        source: CalibrationSource::DbXml(path.map(Path::to_path_buf)),
    })
}

#[cfg(test)]
mod tests {
    use super::super::CalibrationTolerance;
    use super::*;
    use crate::test_files::*;

    fn sztaki_xml_text() -> String {
        std::fs::read_to_string(SZTAKI_XML).expect("read sztaki xml")
    }

    #[test]
    fn sztaki_xml_parses_in_si_units() {
        let c = Calibration::from_db_xml(SZTAKI_XML).expect("parse");
        c.validate().expect("valid");
        assert_eq!(c.lasers.len(), 64);
        assert!((c.distance_resolution_m - 0.002).abs() < 1e-15);
        let l62 = c.laser(62).expect("laser 62");
        assert!((l62.rot_correction_rad - (-1.9503998f64).to_radians()).abs() < 1e-15);
        assert!((l62.vert_correction_rad - (-12.416959f64).to_radians()).abs() < 1e-15);
        assert!((l62.dist_correction_m - 1.4478067).abs() < 1e-12);
        assert!((l62.horiz_offset_m - 0.026).abs() < 1e-9);
        assert!((l62.focal_distance_m - 10.0).abs() < 1e-12);
        assert_eq!(l62.focal_slope, 1.0);
        assert!(l62.two_pt_correction_available);
        // minIntensity_[1] is 30, maxIntensity_[0] 235, maxIntensity_[56] 220 in the file.
        assert_eq!(c.laser(1).expect("1").min_intensity, 30);
        assert_eq!(c.laser(0).expect("0").min_intensity, 0);
        assert_eq!(c.laser(0).expect("0").max_intensity, 235);
        assert_eq!(c.laser(56).expect("56").max_intensity, 220);
    }

    /// gen_calibration.py's intensity bookkeeping, reproduced: each non-default value is set
    /// on laser `index` if that slot exists, else appended as the next laser.
    fn gen_calibration_intensity_slots(min: &[u8], max: &[u8]) -> Vec<(Option<u8>, Option<u8>)> {
        let mut slots: Vec<(Option<u8>, Option<u8>)> = Vec::new();
        for (i, &v) in min.iter().enumerate() {
            if v != 0 {
                if i < slots.len() {
                    slots[i].0 = Some(v);
                } else {
                    slots.push((Some(v), None));
                }
            }
        }
        for (i, &v) in max.iter().enumerate() {
            if v != 255 {
                if i < slots.len() {
                    slots[i].1 = Some(v);
                } else {
                    slots.push((None, Some(v)));
                }
            }
        }
        slots
    }

    #[test]
    fn sztaki_xml_and_yaml_are_the_same_unit() {
        let xml = Calibration::from_db_xml(SZTAKI_XML).expect("xml");
        let yaml = Calibration::from_ros_yaml(SZTAKI_YAML).expect("yaml");
        // The YAML was made from this db.xml by gen_calibration.py, in double precision and
        // printed with repr(): angles and distances agree to the last bit or two.
        let diffs = xml.compare_with(&yaml, &CalibrationTolerance::PRINTING);
        let geometric: Vec<_> = diffs
            .iter()
            .filter(|d| {
                !matches!(d, super::super::CalibrationDifference::Field { field, .. }
                    if *field == "min_intensity" || *field == "max_intensity")
            })
            .collect();
        assert!(geometric.is_empty(), "{geometric:?}");
        let mut max_angle = 0f64;
        let mut max_dist = 0f64;
        for (a, b) in xml.lasers.iter().zip(&yaml.lasers) {
            max_angle = max_angle
                .max((a.rot_correction_rad - b.rot_correction_rad).abs())
                .max((a.vert_correction_rad - b.vert_correction_rad).abs());
            for (x, y) in [
                (a.dist_correction_m, b.dist_correction_m),
                (a.dist_correction_x_m, b.dist_correction_x_m),
                (a.dist_correction_y_m, b.dist_correction_y_m),
                (a.vert_offset_m, b.vert_offset_m),
                (a.horiz_offset_m, b.horiz_offset_m),
                (a.focal_distance_m, b.focal_distance_m),
            ] {
                max_dist = max_dist.max((x - y).abs());
            }
        }
        assert!(max_angle <= 1e-15, "angles differ by {max_angle:e} rad");
        assert!(max_dist <= 1e-15, "distances differ by {max_dist:e} m");

        // The intensity bounds differ only by gen_calibration.py's misfiling.
        let min: Vec<u8> = xml.lasers.iter().map(|l| l.min_intensity).collect();
        let max: Vec<u8> = xml.lasers.iter().map(|l| l.max_intensity).collect();
        let slots = gen_calibration_intensity_slots(&min, &max);
        for (i, l) in yaml.lasers.iter().enumerate() {
            let (smin, smax) = slots.get(i).copied().unwrap_or((None, None));
            assert_eq!(l.min_intensity, smin.unwrap_or(0), "laser {i} min");
            assert_eq!(l.max_intensity, smax.unwrap_or(255), "laser {i} max");
        }
    }

    #[test]
    fn disabled_lasers_are_dropped() {
        let text = sztaki_xml_text();
        // Disable laser 3: the fourth <item> of <enabled_>.
        let start = text.find("<enabled_>").expect("enabled_");
        let mut pos = start;
        for _ in 0..4 {
            pos += text[pos..].find("<item>1</item>").expect("item") + 1;
        }
        let at = pos - 1;
        let mut patched = text.clone();
        patched.replace_range(at..at + "<item>1</item>".len(), "<item>0</item>");
        let c = Calibration::from_db_xml_str(&patched).expect("parse");
        assert_eq!(c.lasers.len(), 63);
        assert!(c.laser(3).is_none());
        assert!(c.laser(4).is_some());
    }

    #[test]
    fn malformed_value_names_line_laser_and_field() {
        let text = sztaki_xml_text();
        let needle = "<vertCorrection_>-12.416959</vertCorrection_>";
        let at = text.find(needle).expect("laser 62 vert");
        let line = text[..at].matches('\n').count() as u32 + 1;
        let patched = text.replace(needle, "<vertCorrection_>-12.4x</vertCorrection_>");
        let err = Calibration::from_db_xml_str(&patched).unwrap_err();
        match &err {
            CalibrationError::Field {
                line: l,
                laser,
                field,
                ..
            } => {
                assert_eq!(*l, Some(line));
                assert_eq!(*laser, Some(62));
                assert_eq!(field, "vertCorrection_");
            }
            other => panic!("unexpected {other:?}"),
        }
        let msg = err.to_string();
        assert!(
            msg.contains("laser 62") && msg.contains("vertCorrection_"),
            "{msg}"
        );
    }

    #[test]
    fn missing_field_and_bad_count_and_syntax_are_errors() {
        let text = sztaki_xml_text();
        let patched = text
            .replacen("<rotCorrection_>", "<rotCorrectionX_>", 1)
            .replacen("</rotCorrection_>", "</rotCorrectionX_>", 1);
        let err = Calibration::from_db_xml_str(&patched).unwrap_err();
        assert!(
            matches!(&err, CalibrationError::Field { field, laser: Some(0), .. } if field == "rotCorrection_"),
            "{err}"
        );

        let points = text.find("<points_").expect("points_");
        let mut patched = text.clone();
        let count = points + text[points..].find("<count>64</count>").expect("count");
        patched.replace_range(count..count + 17, "<count>65</count>");
        let err = Calibration::from_db_xml_str(&patched).unwrap_err();
        assert!(err.to_string().contains("points_"), "{err}");

        let err = Calibration::from_db_xml_str("<DB><distLSB_>0.2</distLSB_>").unwrap_err();
        assert!(
            matches!(err, CalibrationError::Syntax { format: "XML", .. }),
            "{err}"
        );

        let patched = text.replacen("<item>235</item>", "<item>300</item>", 1);
        let err = Calibration::from_db_xml_str(&patched).unwrap_err();
        assert!(err.to_string().contains("maxIntensity_"), "{err}");
    }
}
