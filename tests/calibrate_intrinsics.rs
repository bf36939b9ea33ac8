//! `truthcart calibrate intrinsics` end to end: on board images the simulator rendered through
//! a known lens it recovers that lens (fx, fy, cx, cy within 0.3 %, k1 within 0.01); on
//! OpenCV's own sample photos (tests/data/opencv-left, real) it agrees with OpenCV's Python
//! calibrateCamera on the same photos (fx, fy within 0.3 %, cx, cy within 1.5 px, RMS within
//! 0.05 px); bad input is an error that names the file or the directory.

use std::path::Path;
use std::process::Command;

use config::CameraDescription;
use serde_json::Value;
use truthcart_tests::{peer_python, repo_root, run, run_ok, script, truthcart_bin};

const PARAMETERS: [&str; 9] = ["fx", "fy", "cx", "cy", "k1", "k2", "p1", "p2", "k3"];

fn calibrate_json(images: &Path, board: &str, camera_out: Option<&Path>) -> Value {
    let mut cmd = Command::new(truthcart_bin());
    cmd.args(["calibrate", "intrinsics", "--json", "--board", board])
        .arg("--images")
        .arg(images);
    if let Some(out) = camera_out {
        cmd.arg("--camera-out").arg(out);
    }
    let out = run_ok(&mut cmd);
    serde_json::from_slice(&out.stdout).expect("calibrate intrinsics --json prints JSON")
}

fn number(v: &Value, key: &str) -> f64 {
    v[key]
        .as_f64()
        .unwrap_or_else(|| panic!("`{key}` is not a number in {v}"))
}

/// Renders `count` images of `board` through `camera` and checks the calibration against it.
fn recovers_the_lens(camera: &CameraDescription, board: &str, count: usize) {
    let dir = tempfile::tempdir().expect("tempdir");
    let lens_file = dir.path().join("lens.toml");
    std::fs::write(&lens_file, camera.to_toml()).expect("lens file");
    let images = dir.path().join("images");
    run_ok(
        Command::new(truthcart_bin())
            .args(["sim", "calibration-images", "--board", board])
            .arg("--camera")
            .arg(&lens_file)
            .arg("--out")
            .arg(&images)
            .args(["--count", &count.to_string(), "--threads", "2"]),
    );
    let truth = CameraDescription::load(images.join("camera.toml")).expect("the true lens");
    assert_eq!(&truth, camera, "camera.toml is the lens rendered through");
    let camera_out = dir.path().join("calibrated.toml");
    let got = calibrate_json(&images, board, Some(&camera_out));
    assert_eq!(got["images_used"].as_u64(), Some(count as u64), "{got}");
    assert_eq!(got["rejected"].as_array().map(Vec::len), Some(0), "{got}");
    assert_eq!(
        got["per_image_rms_px"].as_array().map(Vec::len),
        Some(count),
        "{got}"
    );
    let rms = number(&got, "rms_px");
    assert!(rms > 0.0 && rms < 0.3, "RMS {rms} px on rendered boards");
    let want = [camera.fx, camera.fy, camera.cx, camera.cy];
    for (name, truth) in ["fx", "fy", "cx", "cy"].into_iter().zip(want) {
        let value = number(&got, name);
        let error = (value - truth) / truth;
        let sigma = number(&got["sigma"], name);
        eprintln!(
            "{board}: {name} {value:.3} (truth {truth}): {:+.4} %, sigma {sigma:.3}",
            100.0 * error
        );
        assert!(
            error.abs() < 0.003,
            "{name}: {value} vs {truth}: {:.3} %",
            100.0 * error
        );
        // The deviation is honest: the truth is within a few sigma of the estimate.
        assert!(
            sigma > 0.0 && (value - truth).abs() < 5.0 * sigma,
            "{name}: {value} vs {truth}, sigma {sigma}"
        );
    }
    let k1 = number(&got, "k1");
    assert!((k1 - camera.k1).abs() < 0.01, "k1 {k1} vs {}", camera.k1);
    // The camera file written is the calibration, and reads back as a camera.
    let written = CameraDescription::load(&camera_out).expect("--camera-out");
    assert_eq!(
        (written.width, written.height),
        (camera.width, camera.height)
    );
    for (name, v) in PARAMETERS.iter().zip([
        written.fx, written.fy, written.cx, written.cy, written.k1, written.k2, written.p1,
        written.p2, written.k3,
    ]) {
        // To the last ulps: serde_json's float parsing is not always correctly rounded.
        let j = number(&got, name);
        assert!(
            (v - j).abs() <= 1e-12 * j.abs().max(1e-300),
            "{name} in {}: {v} vs {j}",
            camera_out.display()
        );
    }
}

#[test]
fn rendered_chessboards_recover_the_lens_they_were_rendered_through() {
    // A wide lens with strong barrel distortion, off-centre principal point, non-square pixels.
    let camera = CameraDescription {
        width: 1280,
        height: 960,
        fx: 820.0,
        fy: 822.5,
        cx: 647.3,
        cy: 471.8,
        k1: -0.21,
        k2: 0.045,
        p1: 0.0007,
        p2: -0.0004,
        k3: 0.0,
    };
    recovers_the_lens(&camera, "chessboard:9x6:0.04", 20);
}

#[test]
fn rendered_charuco_boards_recover_the_lens_they_were_rendered_through() {
    // A phone-like lens with mild pincushion distortion.
    let camera = CameraDescription {
        width: 1280,
        height: 720,
        fx: 1004.7,
        fy: 1004.7,
        cx: 641.2,
        cy: 358.9,
        k1: 0.05,
        k2: -0.02,
        p1: 0.0,
        p2: 0.0,
        k3: 0.0,
    };
    // 11 x 8 squares: 70 corners a view (a 7 x 5 board's 24 leave cy 1.2 px, 0.33 %, uncertain).
    recovers_the_lens(&camera, "charuco:11x8:0.025:0.018:6x6_250", 20);
}

#[test]
fn real_photos_agree_with_opencvs_python_calibrate_camera() {
    let photos = repo_root().join("tests/data/opencv-left");
    let board = "chessboard:9x6:0.025";
    let ours = calibrate_json(&photos, board, None);
    let out = run_ok(
        Command::new(peer_python())
            .arg(script("peer/calibrate_intrinsics.py"))
            .arg("--images")
            .arg(&photos)
            .args(["--board", board]),
    );
    let peer: Value = serde_json::from_slice(&out.stdout).expect("the peer prints JSON");
    eprintln!(
        "truthcart: {ours}\nOpenCV Python {}: {peer}",
        peer["opencv"]
    );
    assert_eq!(ours["images_used"], peer["images_used"]);
    assert_eq!(ours["images"], peer["images"]);
    assert_eq!(
        ours["images_used"].as_u64(),
        Some(13),
        "all 13 photos show the board"
    );
    for name in ["fx", "fy"] {
        let (a, b) = (number(&ours, name), number(&peer, name));
        assert!(((a - b) / b).abs() < 0.003, "{name}: {a} vs OpenCV's {b}");
    }
    for name in ["cx", "cy"] {
        let (a, b) = (number(&ours, name), number(&peer, name));
        assert!((a - b).abs() < 1.5, "{name}: {a} vs OpenCV's {b}");
    }
    let (a, b) = (number(&ours, "rms_px"), number(&peer, "rms_px"));
    assert!((a - b).abs() < 0.05, "RMS {a} vs OpenCV's {b} px");
    // The deviations are OpenCV's (4.6's degrees-of-freedom error corrected: the peer's
    // OpenCV has the fix).
    for name in PARAMETERS {
        let (a, b) = (number(&ours["sigma"], name), number(&peer["sigma"], name));
        assert!(
            ((a - b) / b).abs() < 0.1,
            "sigma {name}: {a} vs OpenCV's {b}"
        );
    }
}

/// Writes a plain gray PNG (no board in it).
fn write_gray_png(path: &Path, width: u32, height: u32) {
    let file = std::fs::File::create(path).expect("png file");
    let mut encoder = png::Encoder::new(std::io::BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Grayscale);
    encoder.set_depth(png::BitDepth::Eight);
    let mut writer = encoder.write_header().expect("png header");
    let pixels: Vec<u8> = (0..width * height).map(|i| (i % 251) as u8).collect();
    writer.write_image_data(&pixels).expect("png data");
}

fn calibrate_error(images: &Path, board: &str) -> String {
    let out = run(Command::new(truthcart_bin())
        .args(["calibrate", "intrinsics", "--board", board])
        .arg("--images")
        .arg(images));
    assert!(
        !out.status.success(),
        "calibrating {} succeeded",
        images.display()
    );
    String::from_utf8_lossy(&out.stderr).into_owned()
}

#[test]
fn bad_input_is_an_error_that_names_the_file() {
    let dir = tempfile::tempdir().expect("tempdir");
    let photos = repo_root().join("tests/data/opencv-left");

    // No board in any image: the directory and how many images were tried.
    let blank = dir.path().join("blank");
    std::fs::create_dir(&blank).unwrap();
    for i in 0..3 {
        write_gray_png(&blank.join(format!("{i}.png")), 160, 120);
    }
    let e = calibrate_error(&blank, "chessboard:9x6:0.025");
    assert!(
        e.contains(&blank.display().to_string()) && e.contains("in any of the 3 images"),
        "{e}"
    );

    // One image of another size: that image, and the size it should have.
    let mixed = dir.path().join("mixed");
    std::fs::create_dir(&mixed).unwrap();
    for name in ["left01.jpg", "left02.jpg"] {
        std::fs::copy(photos.join(name), mixed.join(name)).unwrap();
    }
    let odd = mixed.join("left03.png");
    write_gray_png(&odd, 320, 240);
    let e = calibrate_error(&mixed, "chessboard:9x6:0.025");
    assert!(
        e.contains(&odd.display().to_string()) && e.contains("320x240") && e.contains("640x480"),
        "{e}"
    );

    // A board that does not parse: the specification and what is wrong with it.
    for (spec, says) in [
        ("chessboard:9x6", "2 fields, a chessboard has 3"),
        ("chessboard:9x6:abc", "square `abc`"),
        ("charuco:5x7:0.04:0.03:8x8_50", "unknown ArUco dictionary"),
        ("grid:9x6:0.025", "unknown kind `grid`"),
    ] {
        let out = run(Command::new(truthcart_bin())
            .args(["calibrate", "intrinsics", "--board", spec])
            .arg("--images")
            .arg(&photos));
        let e = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{spec}: {e}");
        assert!(
            e.contains(&format!("board `{spec}`")) && e.contains(says),
            "{spec}: {e}"
        );
    }

    // A directory without images, and one that is not there.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let e = calibrate_error(&empty, "chessboard:9x6:0.025");
    assert!(
        e.contains(&empty.display().to_string()) && e.contains("no images"),
        "{e}"
    );
    let e = calibrate_error(&dir.path().join("missing"), "chessboard:9x6:0.025");
    assert!(e.contains("missing"), "{e}");
}
