//! LIDAR odometry on the simulated thesis hallway: the real binary simulates a run and runs
//! the odometry on its capture, and the trajectory is judged against the run's ground truth.
//!
//! 60 s of the default run: the start pause, two back-and-forth correlation movements,
//! 20 m of the 2 m north corridor, the first corner (1 m radius) and 18 m of the west
//! corridor: corridors, a turn, stops and reversals.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::sync::OnceLock;

use fusion::odometry::capture::odometry_from_pcap;
use fusion::odometry::trajectory::{drift, read_tum, Drift};
use fusion::odometry::OdometryConfig;
use hal::velodyne::Calibration;

const SECONDS: &str = "60";

fn truthcart() -> Command {
    Command::new(env!("CARGO_BIN_EXE_truthcart"))
}

fn run_ok(cmd: &mut Command) -> std::process::Output {
    let out = cmd.output().expect("start truthcart");
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

/// One simulated run shared by the tests of this file (simulating it takes seconds).
fn run_dir() -> &'static Path {
    static DIR: OnceLock<(tempfile::TempDir, PathBuf)> = OnceLock::new();
    &DIR.get_or_init(|| {
        let dir = tempfile::tempdir().expect("tempdir");
        let root = dir.path().join("run");
        run_ok(
            truthcart()
                .args(["sim", "run", "--lidar-only", "--seconds", SECONDS, "--out"])
                .arg(&root),
        );
        (dir, root)
    })
    .1
}

fn report(what: &str, d: &Drift) {
    eprintln!(
        "{what}: {} poses, {:.1} m, end error {:.3} m ({:.3}%), max {:.3} m, yaw {:.3} deg, \
         relative {:?}",
        d.poses,
        d.distance_m,
        d.end_error_m,
        d.end_drift * 100.0,
        d.max_error_m,
        d.end_yaw_error_rad.to_degrees(),
        d.relative
    );
}

#[test]
fn odometry_on_corridors_and_a_turn_drifts_less_than_one_percent() {
    let root = run_dir();
    let dir = tempfile::tempdir().expect("tempdir");
    let tum = dir.path().join("odometry.tum");
    let factors = dir.path().join("factors.csv");
    let out = run_ok(
        truthcart()
            .args(["odometry", "--json", "--pcap"])
            .arg(root.join("lidar.pcap"))
            .arg("--out")
            .arg(&tum)
            .arg("--factors")
            .arg(&factors),
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON summary");
    assert_eq!(summary["scans"], 600, "{summary}");
    assert_eq!(summary["malformed_packets"], 0, "{summary}");
    assert!(summary["degenerate_scans"].is_u64(), "{summary}");
    // No --calibration: the block the simulated unit streams (the bundled one's values).
    assert!(
        summary["calibration"]
            .as_str()
            .is_some_and(|c| c.contains("streamed by the unit")),
        "{summary}"
    );

    let estimate = read_tum(&tum).expect("odometry TUM");
    let truth = read_tum(root.join("truth/platform.tum")).expect("truth TUM");
    assert_eq!(estimate.len(), 600);
    // The poses are on the run's host timeline: the first scan ends 0.1 s into the run.
    assert!((estimate[0].t_s - truth[0].t_s - 0.1).abs() < 1e-3);
    let d = drift(&estimate, &truth, &[5.0, 10.0, 20.0]);
    report("truthcart odometry", &d);
    assert!(d.distance_m > 35.0, "the run covers the corridors: {d:?}");
    assert!(d.end_drift <= 0.01, "{d:?}");
    for &(len, err, n) in &d.relative {
        assert!(n > 0 && err <= 0.01, "relative error over {len} m: {d:?}");
    }
    assert!(d.end_yaw_error_rad.abs() < 0.5f64.to_radians(), "{d:?}");

    // Every between factor has a positive-definite covariance and a plausible size.
    let csv = std::fs::read_to_string(&factors).expect("factors CSV");
    let mut rows = 0;
    for line in csv.lines().skip(1) {
        let f: Vec<f64> = line
            .split(',')
            .map(|v| v.parse().expect("number"))
            .collect();
        let (cxx, cxy, cxt, cyy, cyt, ctt) = (f[4], f[5], f[6], f[7], f[8], f[9]);
        let c = nalgebra::Matrix3::new(cxx, cxy, cxt, cxy, cyy, cyt, cxt, cyt, ctt);
        assert!(c.cholesky().is_some(), "not positive definite: {line}");
        assert!(
            cxx.sqrt() < 0.05 && ctt.sqrt() < 1f64.to_radians(),
            "{line}"
        );
        rows += 1;
    }
    assert_eq!(rows, 599);
}

/// Deskewing matters in the turn: without it the same pipeline drifts measurably more.
#[test]
fn odometry_deskewing_with_per_point_times_beats_taking_the_points_as_measured() {
    let root = run_dir();
    let truth = read_tum(root.join("truth/platform.tum")).expect("truth TUM");
    let calibration = Calibration::builtin_hdl64e_s2();
    let pcap = root.join("lidar.pcap");
    let with =
        odometry_from_pcap(&pcap, &calibration, OdometryConfig::default()).expect("odometry");
    let without = odometry_from_pcap(
        &pcap,
        &calibration,
        OdometryConfig {
            deskew: false,
            ..OdometryConfig::default()
        },
    )
    .expect("odometry");
    let dw = drift(&with.trajectory(), &truth, &[10.0]);
    let dn = drift(&without.trajectory(), &truth, &[10.0]);
    report("deskew on", &dw);
    report("deskew off", &dn);
    assert!(dw.end_drift <= 0.01, "{dw:?}");
    assert!(dw.relative[0].1 < dn.relative[0].1, "{dw:?}\n{dn:?}");
    // The degeneracy analysis is reported for every registered scan.
    assert!(with.scans.iter().skip(1).all(|s| s
        .registration
        .is_some_and(|r| r.degeneracy.eigenvalues[5] > 0.0)));
}

/// `fuse --run` reads the run's capture before decoding it, so it follows the calibration
/// rule of every capture reader: with no lidar.calibration in run.toml, the block the unit
/// streamed.
#[test]
fn fusion_over_the_run_decodes_with_the_units_streamed_calibration() {
    let root = run_dir();
    let dir = tempfile::tempdir().expect("tempdir");
    let out = run_ok(
        truthcart()
            .env("RUST_LOG", "info")
            .args(["fuse", "--json", "--force", "--run"])
            .arg(root)
            .arg("--graph")
            .arg(dir.path().join("fusion.graph")),
    );
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("LIDAR calibration: unit status calibration block (streamed by the unit)"),
        "{stderr}"
    );
    let summary: serde_json::Value = serde_json::from_slice(&out.stdout).expect("JSON summary");
    assert!(
        summary["poses"].as_u64().is_some_and(|n| n > 500),
        "{summary}"
    );
}
