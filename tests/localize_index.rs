//! `truthcart index` on a short simulated run: the CLI simulates a run, fuses it and indexes
//! it; the index's 3D points lie on the simulated building's surfaces, a held-out database
//! frame retrieves an image of the same place and gives correct 2D-3D correspondences, the
//! PLY and COLMAP exports parse, and a run without final tags or without an index gets a
//! clear one-line error.

use std::collections::{HashMap, HashSet};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};

use fusion::camera::{DecodeParams, Intrinsics};
use fusion::database::{Database, Source};
use fusion::localize::images::ImageReader;
use fusion::localize::{LocalizationIndex, MatchOptions, QueryMatcher};
use hal::record::{FrameStore, RunDir};
use nalgebra::{Point3, Vector3};
use serde_json::Value;
use truthcart_tests::{run, run_ok, truthcart_bin};

fn truthcart() -> Command {
    Command::new(truthcart_bin())
}

/// A simulated run of `seconds` at 808x616 per sensor in `dir/NAME`, fused.
fn simulate_and_fuse(dir: &Path, name: &str, seconds: &str) -> PathBuf {
    let out = dir.join(name);
    run_ok(
        truthcart()
            .args(["sim", "run", "--loops", "1", "--seconds", seconds])
            .args(["--resolution", "808x616", "--seed", "3", "--out"])
            .arg(&out)
            .stdout(Stdio::null()),
    );
    run_ok(
        truthcart()
            .args(["fuse", "--json", "--run"])
            .arg(&out)
            .stdout(Stdio::null()),
    );
    out
}

fn stderr(out: &std::process::Output) -> String {
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// A correct 2D-3D pair reprojects this close at the frame's geo-tag, pixels: a LIDAR point is
/// good to about a centimetre and a point triangulated from the database images to 2 cm (the
/// tracks' 1-sigma bar), 1-5 px at 1-2 m in these 808x616 images; a mismatch lands tens of
/// pixels away.
const PAIR_TOLERANCE_PX: f64 = 5.0;
#[test]
fn a_fused_run_is_indexed_with_metric_points_retrieval_and_exports() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let run_dir = simulate_and_fuse(tmp.path(), "run", "30");

    // Before the index: the matcher's input is refused with what to do.
    let err = LocalizationIndex::open(&run_dir).expect_err("no index yet");
    assert!(err.to_string().contains("truthcart index"), "{err}");

    let out = run_ok(truthcart().arg("index").arg(&run_dir).arg("--json"));
    let summary: Value = serde_json::from_slice(&out.stdout).expect("index --json");
    let indexed = summary["indexed_images"].as_u64().expect("indexed_images");
    let tagged = summary["tagged_images"].as_u64().expect("tagged_images");
    assert!(indexed >= 20 && indexed < tagged / 2, "{summary}");
    assert_eq!(
        summary["images_per_sensor"][5], 0,
        "the upward sensor is left out: {summary}"
    );
    assert!(summary["points"].as_u64() > Some(1000), "{summary}");

    let index = LocalizationIndex::open(&run_dir).expect("index");
    assert_eq!(index.images().len() as u64, indexed);

    // Every 3D point lies on a surface of the simulated building (walls, floor): within a
    // few centimetres, the geo-tag error plus the LIDAR's averaged range noise.
    let world = sim::world::World::load(run_dir.join("truth/world.toml")).expect("world");
    let caster = sim::raycast::RayCaster::new(&world);
    let mut distances: Vec<f64> = Vec::new();
    for i in 0..index.images().len() {
        for k in index.keypoints(i) {
            if let Some(p) = k.point_e() {
                distances.push(caster.distance_to_surface_m(p));
            }
        }
    }
    distances.sort_by(f64::total_cmp);
    let q = |f: f64| distances[((distances.len() - 1) as f64 * f) as usize];
    assert!(q(0.5) < 0.02, "median distance to a surface {} m", q(0.5));
    assert!(q(0.95) < 0.06, "95th percentile {} m", q(0.95));

    // A held-out database frame (not indexed) as a query: the best retrieved image is of the
    // same place, and its correspondences reproject at the frame's geo-tag.
    let db = Database::open(&RunDir::new(&run_dir).database()).expect("database");
    let cfg = config::Config::load(RunDir::new(&run_dir).run_toml()).expect("run.toml");
    let indexed_frames: HashSet<(u64, u8)> = index
        .images()
        .iter()
        .map(|i| (i.frame_id, i.sensor))
        .collect();
    let rows = db.intrinsics().expect("intrinsics");
    let lens: HashMap<u8, Intrinsics> = db
        .sensors()
        .expect("sensors")
        .into_iter()
        .filter_map(|s| {
            rows.iter()
                .find(|r| r.id == s.intrinsics_id)
                .map(|r| (s.sensor, r.intrinsics))
        })
        .collect();
    let held_out: Vec<_> = db
        .tagged_frames(Source::Final)
        .expect("frames")
        .into_iter()
        .filter(|t| {
            t.frame.sensor < 5 && !indexed_frames.contains(&(t.frame.frame_id, t.frame.sensor))
        })
        .collect();
    let store = FrameStore::open(&RunDir::new(&run_dir).camera_dir()).expect("frame store");
    let mut reader = ImageReader::new(DecodeParams::configured(&cfg.camera)).expect("reader");
    let mut matcher = QueryMatcher::new(&index, MatchOptions::default(), None).expect("matcher");
    let (mut queries, mut same_place, mut localizable) = (0, 0, 0);
    let (mut all_pairs, mut correct_pairs) = (0, 0);
    for t in held_out.iter().step_by(held_out.len() / 12) {
        let (image, cam) = reader
            .read(&store, &t.frame, &lens[&t.frame.sensor])
            .expect("held-out image");
        let k = cam.camera_matrix;
        let camera = Intrinsics::pinhole(cam.width, cam.height, k[0][0], k[1][1], k[0][2], k[1][2]);
        let m = matcher.match_image(image, &camera).expect("match");
        queries += 1;
        let pose = t.pose.environment_from_sensor;
        let Some(best) = m.candidates.first() else {
            continue;
        };
        let best = index.images()[best.image as usize].pose.isometry();
        let dist = (best.translation.vector - pose.translation.vector).norm();
        let angle = (best.rotation * Vector3::z()).angle(&(pose.rotation * Vector3::z()));
        same_place += usize::from(dist < 1.5 && angle.to_degrees() < 30.0);
        let inv = pose.inverse();
        let correct = m
            .correspondences
            .iter()
            .filter(|c| {
                let p = inv * Point3::from(c.point_e);
                let u = camera.fx * p.x / p.z + camera.cx;
                let v = camera.fy * p.y / p.z + camera.cy;
                p.z > 0.0 && (u - c.pixel[0]).hypot(v - c.pixel[1]) < PAIR_TOLERANCE_PX
            })
            .count();
        all_pairs += m.correspondences.len();
        correct_pairs += correct;
        localizable += usize::from(correct >= 10);
    }
    // Held-out frames of the side sensors often face a bare wall a metre away: few features
    // there, so the bar is on most queries and on the pairs' precision, not on every query.
    assert!(queries >= 10);
    assert!(
        same_place * 10 >= queries * 8,
        "{same_place} of {queries} retrieved the same place"
    );
    assert!(
        localizable * 2 >= queries,
        "{localizable} of {queries} gave 10 correct 2D-3D pairs"
    );
    assert!(
        correct_pairs * 4 >= all_pairs * 3,
        "{correct_pairs} of {all_pairs} 2D-3D pairs reproject within {PAIR_TOLERANCE_PX} px at \
         the geo-tag"
    );

    // The LIDAR map as PLY: a header Open3D reads and the point count it announces.
    let export = tmp.path().join("export");
    run_ok(
        truthcart()
            .arg("export")
            .arg(&run_dir)
            .args(["--format", "ply", "--voxel", "0.1", "--out"])
            .arg(&export),
    );
    let bytes = std::fs::read(export.join("lidar_map.ply")).expect("ply");
    let end = b"end_header\n";
    let at = bytes
        .windows(end.len())
        .position(|w| w == end)
        .expect("header end")
        + end.len();
    let header = std::str::from_utf8(&bytes[..at]).expect("ascii header");
    assert!(
        header.starts_with("ply\nformat binary_little_endian 1.0\n"),
        "{header}"
    );
    let n: usize = header
        .lines()
        .find_map(|l| l.strip_prefix("element vertex "))
        .and_then(|v| v.parse().ok())
        .expect("vertex count");
    assert!(n > 10_000, "{n} points");
    assert_eq!(bytes.len() - at, n * 16, "four floats per point");

    // COLMAP with the index: every track names an image, every observation a point.
    let colmap = tmp.path().join("colmap");
    run_ok(
        truthcart()
            .arg("export")
            .arg(&run_dir)
            .args(["--format", "colmap", "--out"])
            .arg(&colmap),
    );
    let points3d = std::fs::read_to_string(colmap.join("points3D.txt")).expect("points3D");
    let mut point_ids = HashSet::new();
    let mut tracks = Vec::new();
    for line in points3d.lines().filter(|l| !l.starts_with('#')) {
        let f: Vec<&str> = line.split_whitespace().collect();
        assert!(f.len() >= 8 && (f.len() - 8).is_multiple_of(2), "{line}");
        let id: u64 = f[0].parse().expect("POINT3D_ID");
        for v in &f[1..4] {
            assert!(v.parse::<f64>().expect("XYZ").is_finite(), "{line}");
        }
        point_ids.insert(id);
        for t in f[8..].chunks(2) {
            tracks.push((
                id,
                t[0].parse::<usize>().expect("IMAGE_ID"),
                t[1].parse::<usize>().expect("POINT2D_IDX"),
            ));
        }
    }
    let images = std::fs::read_to_string(colmap.join("images.txt")).expect("images");
    let data: Vec<&str> = images.lines().filter(|l| !l.starts_with('#')).collect();
    let mut observations: HashMap<usize, Vec<u64>> = HashMap::new();
    for pair in data.chunks(2) {
        let id: usize = pair[0]
            .split_whitespace()
            .next()
            .and_then(|v| v.parse().ok())
            .expect("IMAGE_ID");
        let f: Vec<&str> = pair
            .get(1)
            .map_or(vec![], |l| l.split_whitespace().collect());
        assert!(f.len().is_multiple_of(3), "POINTS2D of image {id}");
        let ids = f
            .chunks(3)
            .map(|o| o[2].parse::<u64>().expect("POINT3D_ID"))
            .collect();
        observations.insert(id, ids);
    }
    let with_points = index.images().iter().filter(|i| i.points > 0).count();
    assert_eq!(
        observations.values().filter(|v| !v.is_empty()).count(),
        with_points,
        "the indexed images with LIDAR points list them"
    );
    assert!(tracks.len() as u64 > 1000);
    for (point, image, idx) in tracks {
        assert_eq!(
            observations[&image].get(idx),
            Some(&point),
            "track of point {point}"
        );
    }
    assert!(observations
        .values()
        .flatten()
        .all(|p| point_ids.contains(p)));

    // A run without final tags (the end-of-run pass switched off) cannot be indexed.
    let no_final = tmp.path().join("no-final");
    std::fs::create_dir_all(&no_final).expect("dir");
    for entry in ["lidar.pcap", "camera", "truth"] {
        std::os::unix::fs::symlink(run_dir.join(entry), no_final.join(entry)).expect("link");
    }
    let toml = std::fs::read_to_string(run_dir.join("run.toml")).expect("run.toml");
    assert!(
        toml.contains("batch_after_run = true"),
        "the run's config names the key"
    );
    std::fs::write(
        no_final.join("run.toml"),
        toml.replace("batch_after_run = true", "batch_after_run = false"),
    )
    .expect("run.toml");
    run_ok(
        truthcart()
            .args(["fuse", "--json", "--run"])
            .arg(&no_final)
            .stdout(Stdio::null()),
    );
    let out = run(truthcart().arg("index").arg(&no_final));
    assert!(!out.status.success());
    let msg = stderr(&out);
    assert!(msg.contains("no final geo-tags"), "{msg}");
    assert!(!msg.contains("panicked"), "{msg}");
}

#[test]
fn a_directory_that_is_not_a_fused_run_is_refused_in_one_line() {
    let tmp = tempfile::tempdir().expect("tempdir");
    let out = run(truthcart().arg("index").arg(tmp.path()));
    assert!(!out.status.success());
    let msg = stderr(&out);
    assert!(
        msg.contains("run.toml") || msg.contains("fusion.sqlite"),
        "{msg}"
    );
    assert!(!msg.contains("panicked"), "{msg}");
}
