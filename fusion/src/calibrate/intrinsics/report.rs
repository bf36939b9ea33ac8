//! An intrinsics calibration as people and scripts read it: a table, or the JSON of
//! `truthcart calibrate intrinsics --json`.

use std::fmt::Write;

use serde_json::{json, Value};

use super::IntrinsicsCalibration;

/// The parameter names in OpenCV's order, as the JSON and the table write them.
pub const PARAMETERS: [&str; 9] = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

impl IntrinsicsCalibration {
    /// The nine parameters in [`PARAMETERS`] order, and their standard deviations.
    pub fn parameters(&self) -> [(f64, f64); 9] {
        let (l, s) = (&self.lens, &self.sigma);
        let [k1, k2, p1, p2, k3] = l.distortion;
        let [sk1, sk2, sp1, sp2, sk3] = s.distortion;
        [
            (l.fx, s.fx),
            (l.fy, s.fy),
            (l.cx, s.cx),
            (l.cy, s.cy),
            (k1, sk1),
            (k2, sk2),
            (p1, sp1),
            (p2, sp2),
            (k3, sk3),
        ]
    }
}

/// `{"images_used","rms_px","fx","fy","cx","cy","k1","k2","p1","p2","k3","sigma":{"fx",..},
/// "width","height","board","images":[..],"per_image_rms_px":[..],"rejected":[{"image",
/// "reason"}]}`: `images` names the views `per_image_rms_px` is for, in the same order.
pub fn json_report(c: &IntrinsicsCalibration) -> Value {
    let mut out = serde_json::Map::new();
    out.insert("images_used".into(), json!(c.views.len()));
    out.insert("rms_px".into(), json!(c.rms_px));
    let mut sigma = serde_json::Map::new();
    for (name, (value, s)) in PARAMETERS.iter().zip(c.parameters()) {
        out.insert((*name).into(), json!(value));
        sigma.insert((*name).into(), json!(s));
    }
    out.insert("sigma".into(), Value::Object(sigma));
    out.insert("width".into(), json!(c.lens.width));
    out.insert("height".into(), json!(c.lens.height));
    out.insert("board".into(), json!(c.board.to_string()));
    out.insert(
        "images".into(),
        json!(c.views.iter().map(|v| &v.image).collect::<Vec<_>>()),
    );
    out.insert(
        "per_image_rms_px".into(),
        json!(c.views.iter().map(|v| v.rms_px).collect::<Vec<_>>()),
    );
    out.insert(
        "rejected".into(),
        Value::Array(
            c.rejected
                .iter()
                .map(|r| json!({"image": r.image, "reason": r.reason}))
                .collect(),
        ),
    );
    Value::Object(out)
}

/// The calibration as a table: the board and images, every parameter with its standard
/// deviation, the RMS reprojection error overall and per image, the images rejected.
pub fn table(c: &IntrinsicsCalibration) -> String {
    let mut s = String::new();
    let tried = c.views.len() + c.rejected.len();
    // Writing to a String cannot fail.
    let _ = writeln!(
        s,
        "{} of {tried} images used ({}x{}), board: {}",
        c.views.len(),
        c.lens.width,
        c.lens.height,
        c.board.describe()
    );
    let _ = writeln!(s, "RMS reprojection error {:.3} px\n", c.rms_px);
    let _ = writeln!(s, "{:<4} {:>14} {:>12}", "", "value", "1-sigma");
    for (name, (value, sigma)) in PARAMETERS.iter().zip(c.parameters()) {
        let unit = if name.starts_with('f') || name.starts_with('c') {
            " px"
        } else {
            ""
        };
        let _ = writeln!(s, "{name:<4} {value:>14.6} {sigma:>12.6}{unit}");
    }
    let _ = writeln!(s, "\nper image:");
    for v in &c.views {
        let window = v
            .refine_window_px
            .map_or_else(String::new, |w| format!(", sub-pixel window {w} px"));
        let _ = writeln!(
            s,
            "  {:<24} {:>4} corners  RMS {:.3} px{window}",
            v.image, v.corners, v.rms_px
        );
    }
    if !c.rejected.is_empty() {
        let _ = writeln!(s, "rejected:");
        for r in &c.rejected {
            let _ = writeln!(s, "  {:<24} {}", r.image, r.reason);
        }
    }
    s
}
