//! Thesis experiment 4, automatic and checked against truth: a short simulated run is fused and
//! indexed, phone photos are rendered at seeded poses along its path, and `truthcart localize`
//! places them in the building; bad inputs get a one-line reason, never a confident wrong pose.

use std::path::Path;
use std::process::Command;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use truthcart_tests::{run, run_ok, truthcart_bin};

/// Queries rendered; enough to see a share, few enough for CI.
const QUERIES: usize = 8;

fn truthcart(args: &[&str]) -> Command {
    let mut cmd = Command::new(truthcart_bin());
    cmd.args(args);
    cmd
}

/// `t x y z qx qy qz qw` lines (comments skipped).
fn read_tum(path: &Path) -> Vec<(usize, Vector3<f64>, UnitQuaternion<f64>)> {
    std::fs::read_to_string(path)
        .expect("read a TUM file")
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split_whitespace()
                .map(|x| x.parse().expect("a number"))
                .collect();
            let q = UnitQuaternion::from_quaternion(Quaternion::new(v[7], v[4], v[5], v[6]));
            (v[0] as usize, Vector3::new(v[1], v[2], v[3]), q)
        })
        .collect()
}

#[test]
fn phone_photos_are_localized_against_a_short_run_and_bad_input_is_refused() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let dir = tmp.path();
    let run_dir = dir.join("run");
    let r = run_dir.to_str().expect("utf-8 path");

    // A run without an index is refused with the command that builds one.
    run_ok(&mut truthcart(&[
        "sim",
        "run",
        "--seconds",
        "20",
        "--seed",
        "3",
        "--resolution",
        "808x616",
        "--out",
        r,
    ]));
    run_ok(&mut truthcart(&["fuse", "--run", r]));
    let camera = dir.join("phone.toml");
    let poses = dir.join("poses.tum");
    let photos = dir.join("photos");
    run_ok(
        truthcart(&[
            "sim",
            "query-poses",
            "--run",
            r,
            "--count",
            &QUERIES.to_string(),
            "--seed",
            "11",
        ])
        .arg("--out")
        .arg(&poses),
    );
    run_ok(
        truthcart(&[
            "sim", "photos", "--run", r, "--camera", "phone", "--seed", "2",
        ])
        .arg("--poses")
        .arg(&poses)
        .arg("--out")
        .arg(&photos),
    );
    std::fs::copy(photos.join("camera.toml"), &camera).expect("copy the camera file");
    let no_index = run(truthcart(&["localize", r])
        .arg(photos.join("0000.png"))
        .arg("--camera")
        .arg(&camera));
    assert!(!no_index.status.success());
    let err = String::from_utf8_lossy(&no_index.stderr);
    assert!(err.contains("truthcart index"), "{err}");

    run_ok(&mut truthcart(&["index", r, "--json"]));

    // The queries.
    let out = dir.join("localized.tum");
    let json = run_ok(
        truthcart(&["localize", r, "--json"])
            .arg(&photos)
            .arg("--camera")
            .arg(&camera)
            .arg("--out")
            .arg(&out),
    );
    let doc: serde_json::Value =
        serde_json::from_slice(&json.stdout).expect("localize --json is JSON");
    let images = doc["images"].as_array().expect("images array");
    assert_eq!(images.len(), QUERIES);
    let truth = read_tum(&photos.join("truth.tum"));
    assert_eq!(truth.len(), QUERIES);
    let (mut within, mut localized) = (0, 0);
    for (i, image) in images.iter().enumerate() {
        if image["localized"] != true {
            let reason = image["reason"]
                .as_str()
                .expect("a reason when not localized");
            assert!(!reason.is_empty() && !reason.contains('\n'), "{reason:?}");
            continue;
        }
        localized += 1;
        let p = &image["pose"];
        let f = |k: &str| p[k].as_f64().expect("pose field");
        let position = Vector3::new(f("x"), f("y"), f("z"));
        let rotation =
            UnitQuaternion::from_quaternion(Quaternion::new(f("qw"), f("qx"), f("qy"), f("qz")));
        let (_, tp, tq) = truth[i];
        let dp = (position - tp).norm();
        let dr = rotation.angle_to(&tq).to_degrees();
        // Never a confident wrong pose.
        assert!(
            dp < 1.0 && dr < 10.0,
            "query {i} localized {dp:.2} m / {dr:.1} deg off"
        );
        if dp < 0.10 && dr < 1.0 {
            within += 1;
        }
        assert!(image["inliers"].as_u64().expect("inliers") >= 15);
        assert!(!image["frames"].as_array().expect("frames").is_empty());
    }
    eprintln!("{localized} of {QUERIES} localized, {within} within (10 cm, 1 deg)");
    // The target is >= 90 % within (10 cm, 1 deg) on the benchmark; this short run
    // (20 s, 808x616 database images) localizes 5 of 8 today, all within the bound (3 of 8
    // before query-time triangulation). The test guards the whole chain and the rule that
    // matters most: no confident wrong pose.
    assert!(
        within >= 4,
        "only {within} of {QUERIES} queries within (10 cm, 1 deg)"
    );
    assert_eq!(
        read_tum(&out).len(),
        localized,
        "--out holds the localized ones"
    );

    // Bad images: black, corrupt, noise (a place this run never saw); each gets its reason
    // and the call still succeeds because something could be read.
    let bad = dir.join("bad");
    std::fs::create_dir_all(&bad).expect("mkdir");
    let black = bad.join("black.png");
    sim::photos::write_png(&black, 1920, 1080, &vec![0u8; 1920 * 1080 * 3])
        .expect("write the black image");
    let corrupt = bad.join("corrupt.png");
    std::fs::write(&corrupt, b"\x89PNG\r\n\x1a\nthis is not a png").expect("write");
    let mut noise = vec![0u8; 1920 * 1080 * 3];
    let mut state = 0x2545_f491_4f6c_dd1du64;
    for v in noise.iter_mut() {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        *v = (state >> 56) as u8;
    }
    let elsewhere = bad.join("elsewhere.png");
    sim::photos::write_png(&elsewhere, 1920, 1080, &noise).expect("write");
    let verdicts = run_ok(
        truthcart(&["localize", r, "--json"])
            .arg(&black)
            .arg(&corrupt)
            .arg(&elsewhere)
            .arg(bad.join("missing.png"))
            .arg("--camera")
            .arg(&camera),
    );
    let doc: serde_json::Value = serde_json::from_slice(&verdicts.stdout).expect("JSON");
    for image in doc["images"].as_array().expect("images") {
        assert_eq!(image["localized"], false, "{image}");
        assert!(
            image["reason"].as_str().is_some_and(|r| !r.is_empty()),
            "{image}"
        );
    }
    // Nothing readable at all: a non-zero exit.
    let nothing = run(truthcart(&["localize", r])
        .arg(&corrupt)
        .arg("--camera")
        .arg(&camera));
    assert!(!nothing.status.success());

    // A camera file with a missing key names it.
    let broken = dir.join("broken.toml");
    let text = std::fs::read_to_string(&camera).expect("read camera");
    let without_fx: String = text
        .lines()
        .filter(|l| !l.trim_start().starts_with("fx"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(&broken, without_fx).expect("write");
    let refused = run(truthcart(&["localize", r])
        .arg(photos.join("0000.png"))
        .arg("--camera")
        .arg(&broken));
    assert!(!refused.status.success());
    let err = String::from_utf8_lossy(&refused.stderr);
    assert!(err.contains("fx"), "{err}");
}
