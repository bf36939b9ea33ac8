//! `truthcart markers detect` end to end, through the real binary, on PNGs written here.

// test code: a panic is the failure report (the helpers build OpenCV scenes and PNGs)
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::{Command, Output};

use opencv::aruco::{self, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, Rect, Scalar, Vector, CV_8UC1};
use opencv::imgcodecs;
use opencv::prelude::*;

fn truthcart() -> Command {
    Command::new(env!("CARGO_BIN_EXE_truthcart"))
}

fn stderr(out: &Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A white 640x480 PNG at `path` with `(id, side, x0, y0)` markers of `dict`.
fn write_scene(path: &Path, dict: PREDEFINED_DICTIONARY_NAME, markers: &[(i32, i32, i32, i32)]) {
    let dict = aruco::get_predefined_dictionary(dict).unwrap();
    let mut scene = Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(255.0)).unwrap();
    for &(id, side, x0, y0) in markers {
        let mut m = Mat::default();
        aruco::draw_marker(&dict, id, side, &mut m, 1).unwrap();
        let mut roi = Mat::roi_mut(&mut scene, Rect::new(x0, y0, side, side)).unwrap();
        m.copy_to(&mut roi).unwrap();
    }
    assert!(imgcodecs::imwrite(path.to_str().unwrap(), &scene, &Vector::new()).unwrap());
}

/// The expected corners of a `side`-px marker drawn with its top-left pixel at (x0, y0).
fn corners(side: i32, x0: i32, y0: i32) -> [[f64; 2]; 4] {
    let (l, t) = (f64::from(x0) - 0.5, f64::from(y0) - 0.5);
    let (r, b) = (l + f64::from(side), t + f64::from(side));
    [[l, t], [r, t], [r, b], [l, b]]
}

fn parse_point(s: &str) -> [f64; 2] {
    let (x, y) = s.split_once(',').unwrap();
    [x.parse().unwrap(), y.parse().unwrap()]
}

fn assert_near(got: [f64; 2], want: [f64; 2]) {
    assert!(
        (got[0] - want[0]).abs() <= 0.5 && (got[1] - want[1]).abs() <= 0.5,
        "corner {got:?}, expected {want:?}"
    );
}

#[test]
fn detect_prints_one_line_per_marker_sorted_by_id() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("scene.png");
    let markers = [(42, 120, 380, 200), (7, 160, 60, 60)];
    write_scene(&png, PREDEFINED_DICTIONARY_NAME::DICT_6X6_250, &markers);

    let out = truthcart()
        .args(["markers", "detect"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 2, "{text}");
    for (line, &(id, side, x0, y0)) in lines.iter().zip(&[markers[1], markers[0]]) {
        let fields: Vec<&str> = line.split(' ').collect();
        assert_eq!(fields.len(), 5, "{line}");
        assert_eq!(fields[0], id.to_string(), "{line}");
        for (field, want) in fields[1..].iter().zip(corners(side, x0, y0)) {
            // Three decimals, always.
            let (_, frac) = field.split_once(',').unwrap().1.split_once('.').unwrap();
            assert_eq!(frac.len(), 3, "{line}");
            assert_near(parse_point(field), want);
        }
    }
}

#[test]
fn detect_json_has_exactly_the_documented_shape() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("scene.png");
    write_scene(
        &png,
        PREDEFINED_DICTIONARY_NAME::DICT_4X4_50,
        &[(3, 100, 200, 150)],
    );

    let out = truthcart()
        .args(["markers", "detect", "--dictionary", "4x4_50", "--json"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(
        text.starts_with(r#"{"markers":[{"id":3,"corners":[["#),
        "{text}"
    );
    assert!(text.ends_with("]]}]}\n"), "{text}");
    let v: serde_json::Value = serde_json::from_str(&text).unwrap();
    let top = v.as_object().unwrap();
    assert_eq!(top.keys().collect::<Vec<_>>(), vec!["markers"]);
    let markers = top["markers"].as_array().unwrap();
    assert_eq!(markers.len(), 1);
    let m = markers[0].as_object().unwrap();
    assert_eq!(m.len(), 2, "{text}");
    assert_eq!(m["id"], 3);
    let got = m["corners"].as_array().unwrap();
    assert_eq!(got.len(), 4);
    for (c, want) in got.iter().zip(corners(100, 200, 150)) {
        let c = c.as_array().unwrap();
        assert_eq!(c.len(), 2);
        assert_near([c[0].as_f64().unwrap(), c[1].as_f64().unwrap()], want);
    }

    // The default dictionary (6x6_250) sees nothing here: an empty list, exit 0.
    let out = truthcart()
        .args(["markers", "detect", "--json"])
        .arg(&png)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", stderr(&out));
    assert_eq!(String::from_utf8(out.stdout).unwrap(), "{\"markers\":[]}\n");
}

#[test]
fn an_unreadable_image_is_an_error_naming_the_path() {
    let dir = tempfile::tempdir().unwrap();
    let missing = dir.path().join("missing.png");
    let out = truthcart()
        .args(["markers", "detect"])
        .arg(&missing)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains(missing.to_str().unwrap()), "{err}");
    assert!(out.stdout.is_empty());

    let not_an_image = dir.path().join("notes.png");
    std::fs::write(&not_an_image, b"these are not pixels\n").unwrap();
    let out = truthcart()
        .args(["markers", "detect"])
        .arg(&not_an_image)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains(not_an_image.to_str().unwrap()), "{err}");
    assert!(err.contains("cannot read image"), "{err}");
}

#[test]
fn an_unknown_dictionary_lists_the_valid_names() {
    let out = truthcart()
        .args(["markers", "detect", "x.png", "--dictionary", "6x6_251"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = stderr(&out);
    assert!(err.contains("6x6_251"), "{err}");
    assert!(err.contains("4x4_50") && err.contains("6x6_250"), "{err}");
}

/// `--intrinsics`: the image is rectified before detection, so the corners are where the
/// lens model puts the detected (distorted) ones once undistorted; without distortion they
/// do not move.
#[test]
fn intrinsics_rectify_the_image_before_detection() {
    let dir = tempfile::tempdir().unwrap();
    let png = dir.path().join("scene.png");
    write_scene(
        &png,
        PREDEFINED_DICTIONARY_NAME::DICT_6X6_250,
        &[(5, 100, 420, 300)],
    );
    let detect = |intrinsics: Option<&Path>| -> Vec<[f64; 2]> {
        let mut cmd = truthcart();
        cmd.args(["markers", "detect"]).arg(&png);
        if let Some(f) = intrinsics {
            cmd.arg("--intrinsics").arg(f);
        }
        let out = cmd.output().unwrap();
        assert!(out.status.success(), "{}", stderr(&out));
        let text = String::from_utf8_lossy(&out.stdout).into_owned();
        let line = text.lines().next().expect("one marker");
        line.split_whitespace().skip(1).map(parse_point).collect()
    };
    let raw = detect(None);
    let pinhole = dir.path().join("pinhole.toml");
    std::fs::write(&pinhole, "fx = 500.0\nfy = 500.0\ncx = 319.5\ncy = 239.5\n").unwrap();
    for (a, b) in detect(Some(&pinhole)).iter().zip(&raw) {
        assert!((a[0] - b[0]).hypot(a[1] - b[1]) < 0.05, "{a:?} vs {b:?}");
    }
    let barrel = dir.path().join("barrel.toml");
    std::fs::write(
        &barrel,
        "fx = 500.0\nfy = 500.0\ncx = 319.5\ncy = 239.5\nk1 = -0.2\nwidth = 640\nheight = 480\n",
    )
    .unwrap();
    let lens = hal::intrinsics::Intrinsics {
        width: 640,
        height: 480,
        fx: 500.0,
        fy: 500.0,
        cx: 319.5,
        cy: 239.5,
        distortion: [-0.2, 0.0, 0.0, 0.0, 0.0],
    };
    let rectified = detect(Some(&barrel));
    for (got, seen) in rectified.iter().zip(&raw) {
        let (x, y) = lens.undistort(seen[0], seen[1]).expect("undistorts");
        let want = [500.0 * x + 319.5, 500.0 * y + 239.5];
        assert!(
            (got[0] - want[0]).hypot(got[1] - want[1]) < 0.5,
            "rectified corner {got:?}, the lens model says {want:?}"
        );
        assert!(
            (got[0] - seen[0]).hypot(got[1] - seen[1]) > 1.0,
            "distortion moved it"
        );
    }
    let bad = dir.path().join("bad.toml");
    std::fs::write(
        &bad,
        "fx = 500.0\nfy = 500.0\ncx = 1.0\ncy = 1.0\nwidth = 320\nheight = 240\n",
    )
    .unwrap();
    let out = truthcart()
        .args(["markers", "detect"])
        .arg(&png)
        .arg("--intrinsics")
        .arg(&bad)
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        stderr(&out).contains("are for 320x240 images"),
        "{}",
        stderr(&out)
    );
}
