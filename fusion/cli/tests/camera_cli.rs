//! `truthcart camera ...` end to end, through the real binary.

// test code: a panic is the failure report (the helpers build OpenCV scenes and PGR files)
#![allow(clippy::unwrap_used)]

use std::path::Path;
use std::process::Command;

use fusion::camera::encode::encode_frame;
use fusion::camera::DecodeParams;
use hal::ladybug::frame::{Frame, ImageInfo};
use hal::ladybug::pgr::{PgrHeader, PgrWriter};
use hal::ladybug::{CycleTime, Mode, SENSORS, SENSOR_HEIGHT, SENSOR_WIDTH};
use opencv::core::{Mat, Point2f, Rect, Scalar, Vector, CV_8UC3};
use opencv::prelude::*;
use opencv::{aruco, imgcodecs, imgproc};

fn truthcart() -> Command {
    Command::new(env!("CARGO_BIN_EXE_truthcart"))
}

/// A frame whose sensor s shows ArUco marker `10 + s` (s1 shows marker 11).
fn frame(seq: u32) -> Vec<u8> {
    let dict =
        aruco::get_predefined_dictionary(aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    let scenes: Vec<Mat> = (0..SENSORS)
        .map(|s| {
            let mut marker = Mat::default();
            aruco::draw_marker(&dict, 10 + s as i32, 300, &mut marker, 1).unwrap();
            let mut bgr = Mat::default();
            imgproc::cvt_color(&marker, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).unwrap();
            let mut scene = Mat::new_rows_cols_with_default(
                SENSOR_HEIGHT as i32,
                SENSOR_WIDTH as i32,
                CV_8UC3,
                Scalar::all(255.0),
            )
            .unwrap();
            let mut roi = Mat::roi_mut(&mut scene, Rect::new(500, 400, 300, 300)).unwrap();
            bgr.copy_to(&mut roi).unwrap();
            scene
        })
        .collect();
    let images: [Option<&Mat>; SENSORS] = std::array::from_fn(|s| Some(&scenes[s]));
    let info = ImageInfo {
        version: 2,
        sequence_id: seq,
        time_seconds: 1_700_000_000,
        time_microseconds: seq,
        ..Default::default()
    };
    let stamp = CycleTime::from_parts(3, seq, 0).unwrap().raw();
    let mut out = Vec::new();
    encode_frame(
        &images,
        &DecodeParams::default(),
        Mode::Jpeg,
        85,
        stamp,
        &info,
        &mut out,
    )
    .unwrap();
    out
}

fn write_pgr(path: &Path, frames: &[Vec<u8>]) {
    let file = std::fs::File::create(path).unwrap();
    let mut w = PgrWriter::new(file, PgrHeader::new(Mode::Jpeg, 15.0, 7_000_001), b"cal").unwrap();
    for f in frames {
        w.write_frame(f).unwrap();
    }
    w.finish().unwrap();
}

fn detect(path: &Path) -> Vec<i32> {
    let img = imgcodecs::imread(path.to_str().unwrap(), imgcodecs::IMREAD_COLOR).unwrap();
    assert!(!img.empty(), "{} unreadable", path.display());
    let dict =
        aruco::get_predefined_dictionary(aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    let (mut corners, mut ids, mut rejected) = (
        Vector::<Vector<Point2f>>::new(),
        Vector::<i32>::new(),
        Vector::<Vector<Point2f>>::new(),
    );
    let params = aruco::DetectorParameters::create().unwrap();
    aruco::detect_markers(&img, &dict, &mut corners, &mut ids, &params, &mut rejected).unwrap();
    ids.to_vec()
}

#[test]
fn list_without_a_camera_exits_non_zero_and_says_why() {
    let out = truthcart().args(["camera", "list"]).output().unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("no IEEE-1394 camera found")
            || stderr.contains("built without libdc1394 support"),
        "{stderr}"
    );
    // And why: what /dev shows, or that no bus could be opened.
    assert!(
        stderr.contains("/dev/fw") || stderr.contains("device nodes") || stderr.contains("bus"),
        "{stderr}"
    );
    let out = truthcart()
        .args(["camera", "info", "0x00b09d0100a1b2c3"])
        .output()
        .unwrap();
    assert!(!out.status.success());
}

#[test]
fn extract_writes_per_sensor_images_and_an_index() {
    let dir = tempfile::tempdir().unwrap();
    let pgr = dir.path().join("stream-000000.pgr");
    write_pgr(&pgr, &[frame(10), frame(11), frame(13)]);
    // Two ladybug.c frame files, with container padding as total_bytes has.
    let raw_dir = dir.path().join("raw");
    std::fs::create_dir(&raw_dir).unwrap();
    for (i, seq) in [20u32, 21].iter().enumerate() {
        let mut f = frame(*seq);
        f.resize(f.len() + 4096, 0);
        std::fs::write(raw_dir.join(format!("test-{i:05}.raw")), f).unwrap();
    }
    let out_dir = dir.path().join("out");
    let out = truthcart()
        .args(["camera", "extract"])
        .arg(&pgr)
        .arg(raw_dir.join("test-00000.raw"))
        .arg(raw_dir.join("test-00001.raw"))
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(out_dir.join("frames.csv")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    assert_eq!(lines[0], "frame,sensor,t_host_s,t_camera_s,sequence");
    assert_eq!(lines.len(), 1 + 5 * SENSORS);
    // Frame 2 is the third .pgr frame: sequence 13, stamp 3 s + 13 cycles, image-info time.
    let row: Vec<&str> = lines
        .iter()
        .find(|l| l.starts_with("2,1,"))
        .unwrap()
        .split(',')
        .collect();
    assert_eq!(
        row,
        vec!["2", "1", "1700000000.000013000", "3.001625000", "13"]
    );
    for f in 0..5 {
        for s in 0..SENSORS {
            assert!(out_dir.join(format!("{f:06}_{s}.jpg")).is_file());
        }
    }
    // The written images are the sensors' colour images: s1 shows marker 11.
    assert_eq!(detect(&out_dir.join("000000_1.jpg")), vec![11]);
    assert_eq!(detect(&out_dir.join("000004_5.jpg")), vec![15]);

    // A run directory (frames under camera/) with a subset of sensors.
    let run = dir.path().join("run");
    std::fs::create_dir_all(run.join("camera")).unwrap();
    std::fs::copy(&pgr, run.join("camera/stream-000000.pgr")).unwrap();
    let out_dir2 = dir.path().join("out2");
    let out = truthcart()
        .args(["camera", "extract"])
        .arg(&run)
        .args(["--sensors", "1", "--out"])
        .arg(&out_dir2)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let csv = std::fs::read_to_string(out_dir2.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 3);
    assert!(!out_dir2.join("000000_0.jpg").exists());
}

#[test]
fn extract_counts_damaged_frames_and_exits_non_zero() {
    let dir = tempfile::tempdir().unwrap();
    let mut bad = frame(2);
    // Two table entries pointing at the same plane.
    let e0 = Frame::new_unchecked(&bad[..]).entry_at(0);
    Frame::new_unchecked(&mut bad[..]).set_entry_at(1, e0);
    let pgr = dir.path().join("damaged.pgr");
    write_pgr(&pgr, &[frame(1), bad, frame(3)]);
    let out_dir = dir.path().join("out");
    let out = truthcart()
        .args(["camera", "extract"])
        .arg(&pgr)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(1));
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("1 entry_overlap"), "{stderr}");
    let csv = std::fs::read_to_string(out_dir.join("frames.csv")).unwrap();
    assert_eq!(csv.lines().count(), 1 + 2 * SENSORS);

    // A file that is not a stream at all: a clear error naming it.
    let junk = dir.path().join("junk.pgr");
    std::fs::write(&junk, b"definitely not a ladybug stream").unwrap();
    let out = truthcart()
        .args(["camera", "extract"])
        .arg(&junk)
        .arg("--out")
        .arg(&out_dir)
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("junk.pgr") && stderr.contains("PGRLADYBUGSTREAM"),
        "{stderr}"
    );
}
