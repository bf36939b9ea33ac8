//! The main job end to end, on a short run: `truthcart demo` simulates one loop of the
//! hallway at a reduced image resolution, starts `truthcart acquire` and `truthcart fuse` as
//! real processes connected over iceoryx2, streams the run in over loopback UDP and the
//! replay camera, and exports the database. Then the outputs are checked independently:
//! every frame tagged and no packet lost, the geo-tag error against the simulator's truth,
//! the TUM export through evo, the COLMAP export through pycolmap, and a detected marker's
//! corners reprojected from the database's pose and intrinsics.

use std::path::{Path, PathBuf};
use std::process::Command;

use fusion::database::{Database, Source};
use serde_json::Value;
use truthcart_tests::{peer_python, run_ok, truthcart_bin};

/// Stated bounds for one loop at 640x480 (the full demo's targets are 2 cm and 0.2 deg over
/// three loops; one loop at this resolution sees each marker once, from fewer pixels).
const POSITION_RMSE_M: f64 = 0.03;
const HEADING_RMSE_DEG: f64 = 0.2;
const EVO_RMSE_M: f64 = 0.05;
/// Median over keyframes of the mean corner reprojection error, and the worst keyframe's
/// (a marker 1 m away moves 3 px per centimetre of pose error at 640x480).
const REPROJECTION_MEDIAN_PX: f64 = 3.0;
const REPROJECTION_WORST_PX: f64 = 10.0;

fn only_run(runs: &Path) -> PathBuf {
    let mut dirs: Vec<PathBuf> = std::fs::read_dir(runs)
        .expect("runs directory")
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_dir())
        .collect();
    assert_eq!(
        dirs.len(),
        1,
        "one run expected in {}: {dirs:?}",
        runs.display()
    );
    dirs.remove(0)
}

fn evo_rmse(truth: &Path, estimate: &Path, home: &Path) -> f64 {
    let evo_ape = peer_python().with_file_name("evo_ape");
    let out = run_ok(
        Command::new(&evo_ape)
            .arg("tum")
            .arg(truth)
            .arg(estimate)
            .env("HOME", home)
            .env("MPLCONFIGDIR", home),
    );
    let text = String::from_utf8_lossy(&out.stdout).into_owned();
    text.lines()
        .find_map(|l| {
            let mut w = l.split_whitespace();
            (w.next() == Some("rmse")).then(|| w.next()?.parse::<f64>().ok())?
        })
        .unwrap_or_else(|| panic!("no rmse in evo_ape's output:\n{text}"))
}

/// id -> (centre, normal) from the simulator's `truth/landmarks.csv`.
fn true_markers(path: &Path) -> std::collections::HashMap<u32, ([f64; 3], [f64; 2])> {
    std::fs::read_to_string(path)
        .expect("landmarks.csv")
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l
                .split(',')
                .map(|f| f.trim().parse().expect("number"))
                .collect();
            (v[0] as u32, ([v[1], v[2], v[3]], [v[4], v[5]]))
        })
        .collect()
}

#[test]
fn one_simulated_loop_through_acquisition_and_fusion_is_geo_tagged_and_exported() {
    let dir = tempfile::tempdir().expect("tempdir");
    let out = dir.path().join("demo");
    let run = run_ok(
        Command::new(truthcart_bin())
            .args(["demo", "--out"])
            .arg(&out)
            .args(["--loops", "1", "--resolution", "640x480", "--speed", "4"])
            .env("RUST_LOG", "warn"),
    );
    let report = String::from_utf8_lossy(&run.stdout).into_owned();
    eprintln!("{report}");
    assert!(report.contains("truthcart demo report"), "{report}");

    // Fusion's own summary (the report's source).
    let summary: Value = serde_json::from_str(
        std::fs::read_to_string(out.join("fuse.json"))
            .expect("fuse.json")
            .lines()
            .last()
            .expect("a summary line"),
    )
    .expect("summary JSON");
    let frames = summary["frames"].as_u64().expect("frames");
    let sim_frames = hal::record::frame_store::FrameStore::open(&out.join("sim/camera"))
        .expect("the simulated frame store")
        .len() as u64;
    assert_eq!(frames, sim_frames, "every simulated frame reached fusion");
    assert_eq!(summary["frames_tagged_online"].as_u64(), Some(frames));
    assert_eq!(summary["frames_tagged_final"].as_u64(), Some(frames));
    assert_eq!(summary["subscriber_dropped_packets"].as_u64(), Some(0));
    assert_eq!(summary["subscriber_dropped_frames"].as_u64(), Some(0));
    let pcap = hal::pcap::PcapFile::open(out.join("sim/lidar.pcap")).expect("sim pcap");
    let sent = pcap
        .datagrams(Some(hal::velodyne::DATA_PORT))
        .expect("datagrams")
        .count() as u64;
    assert_eq!(
        summary["datagrams"].as_u64(),
        Some(sent),
        "no LIDAR packet lost"
    );
    assert!(
        summary["keyframes_in_graph"].as_u64().unwrap_or(0) >= 20,
        "one loop passes the 24 markers: {}",
        summary["keyframes"]
    );
    let fin = &summary["truth"]["final"];
    let pos = fin["position_rmse_m"].as_f64().expect("position rmse");
    let head = fin["heading_rmse_deg"].as_f64().expect("heading rmse");
    assert!(pos < POSITION_RMSE_M, "final geo-tag position RMSE {pos} m");
    assert!(
        head < HEADING_RMSE_DEG,
        "final geo-tag heading RMSE {head} deg"
    );

    // The database, read back.
    let run_dir = only_run(&out.join("runs"));
    let db = Database::open(&hal::record::RunDir::new(&run_dir).database()).expect("database");
    assert_eq!(db.journal_mode().expect("journal mode"), "wal");
    let tagged = db.tagged_frames(Source::Final).expect("final tags");
    assert_eq!(
        tagged.len() as u64,
        frames * 6,
        "every sensor image of every frame"
    );

    // evo on the TUM export against the truth on the run's timeline.
    let home = dir.path().join("home");
    std::fs::create_dir_all(&home).expect("home");
    let rmse = evo_rmse(
        &run_dir.join("truth_platform.tum"),
        &out.join("export/tum/platform.tum"),
        &home,
    );
    assert!(rmse < EVO_RMSE_M, "evo APE RMSE {rmse} m");

    // pycolmap on the COLMAP export.
    let script = r#"
import json, sys
import pycolmap
r = pycolmap.Reconstruction(sys.argv[1])
print(json.dumps({"images": len(r.images), "cameras": len(r.cameras), "points": len(r.points3D)}))
"#;
    let out_py = run_ok(
        Command::new(peer_python())
            .arg("-c")
            .arg(script)
            .arg(out.join("export/colmap")),
    );
    let model: Value = serde_json::from_slice(&out_py.stdout).expect("pycolmap's counts as JSON");
    assert_eq!(model["images"].as_u64(), Some(frames * 6));
    assert_eq!(model["cameras"].as_u64(), Some(6));
    assert_eq!(model["points"].as_u64(), Some(24));

    // A keyframe's detected corners, reprojected from the database's final pose.
    let markers = true_markers(&out.join("sim/truth/landmarks.csv"));
    let intrinsics = db.intrinsics().expect("intrinsics");
    let keyframes = db.keyframes().expect("keyframes");
    assert!(!keyframes.is_empty());
    let mut per_keyframe = Vec::new();
    for k in &keyframes {
        let pose = tagged
            .iter()
            .find(|t| t.frame.frame_id == k.frame_id && t.frame.sensor == k.sensor)
            .expect("the keyframe's frame is tagged")
            .pose
            .environment_from_sensor;
        let lens = intrinsics
            .iter()
            .find(|i| i.sensor == k.sensor)
            .expect("intrinsics")
            .intrinsics;
        let (c, n) = markers[&k.marker_id];
        let right = [-n[1], n[0]];
        let h = 0.082 / 2.0;
        let at = |r: f64, up: f64| {
            nalgebra::Point3::new(c[0] + r * right[0], c[1] + r * right[1], c[2] + up)
        };
        let mut sum = 0.0;
        for (corner, seen) in [at(-h, h), at(h, h), at(h, -h), at(-h, -h)]
            .iter()
            .zip(k.corners_px)
        {
            let p = pose.inverse_transform_point(corner);
            let u = lens.fx * p.x / p.z + lens.cx;
            let v = lens.fy * p.y / p.z + lens.cy;
            sum += (u - seen[0]).hypot(v - seen[1]);
        }
        per_keyframe.push(sum / 4.0);
    }
    per_keyframe.sort_by(f64::total_cmp);
    let median = per_keyframe[per_keyframe.len() / 2];
    let worst = per_keyframe[per_keyframe.len() - 1];
    eprintln!("keyframe corner reprojection: median {median:.2} px, worst {worst:.2} px");
    assert!(
        median < REPROJECTION_MEDIAN_PX,
        "median reprojection {median:.2} px"
    );
    assert!(
        worst < REPROJECTION_WORST_PX,
        "worst reprojection {worst:.2} px"
    );
}
