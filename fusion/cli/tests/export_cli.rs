//! `truthcart export` on a database built from a synthetic run (a circle; the default config's
//! sensors and extrinsics), read back by the peers from PyPI: evo's `evo_ape` must measure the
//! noise injected into the trajectory, pycolmap must load the COLMAP model and place each
//! camera where the extrinsic puts the sensor.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

use config::camera::{SensorConfig, SensorId};
use config::RangeMethod;
use fusion::camera::Intrinsics;
use fusion::database::{
    Database, FinalEstimate, FramePoseRow, FrameRow, IntrinsicsRow, LandmarkEstimateRow,
    LandmarkRow, PlatformPoseRow, RunInfo, SensorRow,
};
use fusion::smoother::se2::Pose2;
use hal::record::RunDir;
use nalgebra::Matrix3;

const POSES: u64 = 200;
/// One camera frame every this many platform poses (10 Hz poses, 1 Hz frames here).
const FRAME_EVERY: u64 = 10;
const T0_NS: u64 = 1_765_000_000_123_456_789;
const ONLINE_NOISE_M: f64 = 0.05;
const FINAL_NOISE_M: f64 = 0.02;

/// The peer venv's Python: $TRUTHCART_PYTHON, else the repository's `.venv`.
fn peer_python() -> PathBuf {
    let python = std::env::var_os("TRUTHCART_PYTHON")
        .map(PathBuf::from)
        .unwrap_or_else(|| Path::new(env!("CARGO_MANIFEST_DIR")).join("../.venv/bin/python"));
    assert!(
        python.exists(),
        "peer Python {} not found: run scripts/test (it creates .venv via scripts/setup --test)",
        python.display()
    );
    python
}

fn run(cmd: &mut Command) -> Output {
    let out = cmd.output().unwrap_or_else(|e| panic!("{cmd:?}: {e}"));
    assert!(
        out.status.success(),
        "{cmd:?} failed: {}\n{}",
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    out
}

fn truth(k: u64) -> Pose2 {
    // A 4 m radius circle driven counter-clockwise once, heading along the tangent.
    let a = k as f64 / POSES as f64 * std::f64::consts::TAU;
    Pose2::new(
        4.0 * a.cos(),
        4.0 * a.sin(),
        a + std::f64::consts::FRAC_PI_2,
    )
}

fn t_ns(k: u64) -> u64 {
    T0_NS + k * 100_000_000
}

/// Truth displaced by exactly `noise_m` in a direction that turns from pose to pose, so the
/// translation APE of every pose, and hence the RMSE, is `noise_m`.
fn noisy(k: u64, noise_m: f64) -> Pose2 {
    let p = truth(k);
    let dir = k as f64 * 2.399_963; // the golden angle, rad
    Pose2::new(
        p.x + noise_m * dir.cos(),
        p.y + noise_m * dir.sin(),
        p.theta + 0.001 * dir.sin(),
    )
}

fn sensor_config(id: SensorId) -> SensorConfig {
    let mut c = SensorConfig::default_for(id);
    // s5 carries a k3 term, so cameras.txt must use FULL_OPENCV for it.
    if id == SensorId::S5 {
        c.k1 = -0.1;
        c.k3 = 0.02;
    } else {
        c.k1 = -0.2;
        c.p1 = 0.001;
    }
    c
}

const SENSORS: [SensorId; 6] = [
    SensorId::S0,
    SensorId::S1,
    SensorId::S2,
    SensorId::S3,
    SensorId::S4,
    SensorId::S5,
];

const LANDMARKS: [(u32, [f64; 2]); 3] = [(0, [5.5, 0.0]), (7, [0.0, -5.5]), (12, [-5.5, 0.3])];
const MARKER_HEIGHT_M: f64 = 1.2;

/// Writes `run_dir/fusion.sqlite` with the online estimate and, if `with_final`, the final.
fn build_run(run_dir: &Path, with_final: bool) {
    let mut db = Database::create(
        &RunDir::new(run_dir).database(),
        &RunInfo {
            run_id: "circle".into(),
            started_utc: "2026-12-14T01:00:00Z".into(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            config_toml: String::new(),
            range_method: RangeMethod::AreaRat12,
            extra: Vec::new(),
        },
    )
    .expect("create the run database");
    let mut sensors = Vec::new();
    for id in SENSORS {
        let c = sensor_config(id);
        let s = id.index() as u8;
        db.insert_intrinsics(&IntrinsicsRow {
            id: i64::from(s) + 1,
            sensor: s,
            intrinsics: rig::intrinsics_of(&c),
        })
        .expect("insert the intrinsics row");
        let row = SensorRow::from_config(s, i64::from(s) + 1, &c);
        db.insert_sensor(&row).expect("insert the sensor row");
        sensors.push(row);
    }
    let cov = Some(Matrix3::from_diagonal_element(1e-4));
    let tags = |noise_m: f64| -> (Vec<FrameRow>, Vec<FramePoseRow>) {
        let mut frames = Vec::new();
        let mut poses = Vec::new();
        for k in (0..POSES).step_by(FRAME_EVERY as usize) {
            let frame_id = k / FRAME_EVERY;
            for s in &sensors {
                frames.push(FrameRow {
                    frame_id,
                    sensor: s.sensor,
                    t_host_ns: t_ns(k),
                    t_camera_ns: None,
                    sequence: Some(frame_id as u32),
                    store_record: frame_id,
                });
                poses.push(FramePoseRow::compose(
                    frame_id,
                    s.sensor,
                    noisy(k, noise_m),
                    cov,
                    &s.platform_from_sensor,
                    0.0,
                ));
            }
        }
        (frames, poses)
    };
    let (frames, online) = tags(ONLINE_NOISE_M);
    db.insert_tagged_frames(&frames, &online)
        .expect("insert the frames and their online tags");
    let trajectory = |noise_m: f64| -> Vec<PlatformPoseRow> {
        (0..POSES)
            .map(|k| PlatformPoseRow {
                t_host_ns: t_ns(k),
                pose: noisy(k, noise_m),
                covariance: cov,
            })
            .collect()
    };
    db.upsert_platform_poses(&trajectory(ONLINE_NOISE_M))
        .expect("insert the online trajectory");
    let mut landmarks: Vec<LandmarkRow> = LANDMARKS
        .iter()
        .map(|&(id, p)| LandmarkRow {
            id,
            surveyed: Some(p),
            height_m: Some(MARKER_HEIGHT_M),
            in_survey: true,
        })
        .collect();
    // Seen, not surveyed, never estimated: no 3D point.
    landmarks.push(LandmarkRow {
        id: 99,
        surveyed: None,
        height_m: None,
        in_survey: false,
    });
    db.upsert_landmarks(&landmarks)
        .expect("insert the landmarks");
    let estimates = |dx: f64| -> Vec<LandmarkEstimateRow> {
        LANDMARKS
            .iter()
            .map(|&(id, p)| LandmarkEstimateRow {
                id,
                position: [p[0] + dx, p[1]],
                covariance: None,
            })
            .collect()
    };
    db.upsert_landmark_estimates(&estimates(0.1))
        .expect("insert the online landmark estimates");
    if with_final {
        db.write_final(&FinalEstimate {
            frame_poses: tags(FINAL_NOISE_M).1,
            platform_poses: trajectory(FINAL_NOISE_M),
            landmarks: estimates(0.01),
        })
        .expect("write the final estimate");
    }
}

fn export(run_dir: &Path, format: &str, out: &Path, extra: &[&str]) -> String {
    let out = run(Command::new(env!("CARGO_BIN_EXE_truthcart"))
        .arg("export")
        .arg(run_dir)
        .args(["--format", format, "--out"])
        .arg(out)
        .args(extra));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The translation APE RMSE `evo_ape` prints (no alignment), metres.
fn evo_ape_rmse(truth: &Path, estimate: &Path, home: &Path) -> f64 {
    let evo_ape = peer_python().with_file_name("evo_ape");
    // evo keeps its settings under $HOME; a private HOME keeps the test from touching the user's.
    let out = run(Command::new(&evo_ape)
        .arg("tum")
        .arg(truth)
        .arg(estimate)
        .env("HOME", home)
        .env("MPLCONFIGDIR", home));
    let text = String::from_utf8_lossy(&out.stdout);
    text.lines()
        .find_map(|l| {
            let mut w = l.split_whitespace();
            (w.next() == Some("rmse")).then(|| w.next()?.parse::<f64>().ok())?
        })
        .unwrap_or_else(|| panic!("no rmse in evo_ape's output:\n{text}"))
}

fn write_truth(path: &Path) {
    // Written here, independently of the exporter: t x y z qx qy qz qw, yaw about z.
    let lines: String = (0..POSES)
        .map(|k| {
            let p = truth(k);
            format!(
                "{:.9} {} {} 0 0 0 {} {}\n",
                t_ns(k) as f64 * 1e-9,
                p.x,
                p.y,
                (p.theta / 2.0).sin(),
                (p.theta / 2.0).cos()
            )
        })
        .collect();
    std::fs::write(path, lines).expect("write the truth trajectory");
}

#[test]
fn tum_export_reads_back_in_evo_with_the_injected_error() {
    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path().join("run");
    std::fs::create_dir(&run_dir).unwrap();
    build_run(&run_dir, true);
    let truth = dir.path().join("truth.tum");
    write_truth(&truth);

    let final_dir = dir.path().join("final");
    let said = export(&run_dir, "tum", &final_dir, &[]);
    assert!(said.contains("source: final"), "{said}");
    let rmse = evo_ape_rmse(&truth, &final_dir.join("platform.tum"), dir.path());
    assert!((rmse - FINAL_NOISE_M).abs() < 2e-6, "final APE RMSE {rmse}");

    let online_dir = dir.path().join("online");
    let said = export(&run_dir, "tum", &online_dir, &["--source", "online"]);
    assert!(said.contains("source: online"), "{said}");
    let rmse = evo_ape_rmse(&truth, &online_dir.join("platform.tum"), dir.path());
    assert!(
        (rmse - ONLINE_NOISE_M).abs() < 2e-6,
        "online APE RMSE {rmse}"
    );
}

#[test]
fn without_a_final_pass_the_online_estimate_is_exported_and_said_so() {
    let dir = tempfile::tempdir().unwrap();
    build_run(dir.path(), false);
    let said = export(dir.path(), "csv", &dir.path().join("out"), &[]);
    assert!(said.contains("source: online"), "{said}");
}

#[test]
fn csv_export_has_a_header_and_a_row_per_geotag() {
    let dir = tempfile::tempdir().unwrap();
    build_run(dir.path(), true);
    let out = dir.path().join("out");
    export(dir.path(), "csv", &out, &[]);
    let text = std::fs::read_to_string(out.join("frames.csv")).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    assert_eq!(&header[..3], ["frame_id", "sensor", "t_host_ns"]);
    let rows: Vec<Vec<&str>> = lines.map(|l| l.split(',').collect()).collect();
    assert_eq!(rows.len(), (POSES / FRAME_EVERY) as usize * SENSORS.len());
    assert!(rows.iter().all(|r| r.len() == header.len()));
    let col = |name: &str| header.iter().position(|h| *h == name).unwrap();
    // Frame 3 of s2: its platform pose is the final estimate at pose 30.
    let row = rows
        .iter()
        .find(|r| r[col("frame_id")] == "3" && r[col("sensor")] == "2")
        .unwrap();
    assert_eq!(row[col("source")], "final");
    assert_eq!(row[col("t_host_ns")], t_ns(30).to_string());
    let px: f64 = row[col("platform_x")].parse().unwrap();
    assert!((px - noisy(30, FINAL_NOISE_M).x).abs() < 1e-12);
    assert_eq!(row[col("t_camera_ns")], "", "NULL is an empty cell");
}

#[test]
fn colmap_export_reads_back_in_pycolmap_with_each_camera_where_its_sensor_is() {
    let dir = tempfile::tempdir().unwrap();
    build_run(dir.path(), true);
    let model = dir.path().join("colmap");
    let said = export(dir.path(), "colmap", &model, &[]);
    assert!(said.contains("source: final"), "{said}");

    let script = r#"
import json, sys
import pycolmap
r = pycolmap.Reconstruction(sys.argv[1])
images = {}
for image_id, im in r.images.items():
    images[im.name] = {
        "camera_id": im.camera_id,
        "centre": [float(v) for v in im.projection_center()],
        "direction": [float(v) for v in im.viewing_direction()],
    }
cameras = {str(k): {"model": c.model.name, "width": c.width, "height": c.height,
                    "params": [float(v) for v in c.params]} for k, c in r.cameras.items()}
points = {str(k): [float(v) for v in p.xyz] for k, p in r.points3D.items()}
print(json.dumps({"images": images, "cameras": cameras, "points": points}))
"#;
    let out = run(Command::new(peer_python())
        .arg("-c")
        .arg(script)
        .arg(&model));
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();

    let frames = (POSES / FRAME_EVERY) as usize;
    assert_eq!(
        v["images"].as_object().unwrap().len(),
        frames * SENSORS.len()
    );
    assert_eq!(v["cameras"].as_object().unwrap().len(), SENSORS.len());
    assert_eq!(v["points"].as_object().unwrap().len(), LANDMARKS.len());

    // s5 has k3, the horizon sensors do not; the principal point moves to COLMAP's
    // pixel-corner origin.
    assert_eq!(v["cameras"]["6"]["model"], "FULL_OPENCV");
    assert_eq!(v["cameras"]["1"]["model"], "OPENCV");
    let s0 = sensor_config(SensorId::S0);
    let params: Vec<f64> = v["cameras"]["1"]["params"]
        .as_array()
        .unwrap()
        .iter()
        .map(|p| p.as_f64().unwrap())
        .collect();
    assert_eq!(
        params,
        [
            s0.fx,
            s0.fy,
            s0.cx + 0.5,
            s0.cy + 0.5,
            s0.k1,
            s0.k2,
            s0.p1,
            s0.p2
        ]
    );

    // Every image sits where the sensor is: platform pose (final estimate) composed with
    // the config extrinsic, computed here from the config's own R_P_S and t_P_S.
    for id in SENSORS {
        let c = sensor_config(id);
        let (t, axis) = (c.t_p_s(), c.optical_axis_p());
        for frame_id in [0u64, 7, 19] {
            let p = noisy(frame_id * FRAME_EVERY, FINAL_NOISE_M);
            let (s, co) = p.theta.sin_cos();
            let want_centre = [p.x + co * t[0] - s * t[1], p.y + s * t[0] + co * t[1], t[2]];
            let want_dir = [
                co * axis[0] - s * axis[1],
                s * axis[0] + co * axis[1],
                axis[2],
            ];
            let image = &v["images"][format!("s{}/{frame_id:06}.jpg", id.index())];
            assert_eq!(image["camera_id"], id.index() as u64 + 1);
            for (key, want) in [("centre", want_centre), ("direction", want_dir)] {
                let got: Vec<f64> = image[key]
                    .as_array()
                    .unwrap()
                    .iter()
                    .map(|x| x.as_f64().unwrap())
                    .collect();
                for (g, w) in got.iter().zip(want) {
                    assert!(
                        (g - w).abs() < 1e-9,
                        "{id:?} frame {frame_id} {key}: {got:?} vs {want:?}"
                    );
                }
            }
        }
    }

    // Landmarks: the final estimate, at marker height.
    let (id, p) = LANDMARKS[1];
    let got: Vec<f64> = v["points"][id.to_string()]
        .as_array()
        .unwrap()
        .iter()
        .map(|x| x.as_f64().unwrap())
        .collect();
    assert_eq!(got, [p[0] + 0.01, p[1], MARKER_HEIGHT_M]);
}

/// A flat colour per sensor, BGR, so a decoded image can be told apart and checked.
fn sensor_colour(sensor: usize, frame_id: u64) -> [f64; 3] {
    [
        20.0 + 40.0 * sensor as f64,
        100.0 + 50.0 * frame_id as f64,
        200.0 - 30.0 * sensor as f64,
    ]
}

#[test]
fn colmap_images_are_cut_out_of_the_frame_store_under_the_model_names() {
    use hal::ladybug::frame::ImageInfo;
    use hal::ladybug::{Mode, SENSORS as HEAD_SENSORS, SENSOR_HEIGHT, SENSOR_WIDTH};
    use hal::record::frame_store::RecordMeta;
    use hal::record::FrameStoreWriter;
    use opencv::core::{Mat, Scalar, CV_8UC3};
    use opencv::prelude::*;

    let dir = tempfile::tempdir().unwrap();
    let run_dir = dir.path();
    std::fs::create_dir(run_dir.join("camera")).unwrap();
    let mut store = FrameStoreWriter::create(&run_dir.join("camera")).unwrap();
    for frame_id in 0..2u64 {
        let scenes: Vec<Mat> = (0..HEAD_SENSORS)
            .map(|s| {
                Mat::new_rows_cols_with_default(
                    SENSOR_HEIGHT as i32,
                    SENSOR_WIDTH as i32,
                    CV_8UC3,
                    {
                        let [b, g, r] = sensor_colour(s, frame_id);
                        Scalar::new(b, g, r, 0.0)
                    },
                )
                .unwrap()
            })
            .collect();
        let images: [Option<&Mat>; HEAD_SENSORS] = std::array::from_fn(|s| Some(&scenes[s]));
        let info = ImageInfo {
            version: 2,
            sequence_id: frame_id as u32,
            ..Default::default()
        };
        let mut bytes = Vec::new();
        fusion::camera::encode::encode_frame(
            &images,
            &fusion::camera::DecodeParams::default(),
            Mode::Jpeg,
            90,
            0,
            &info,
            &mut bytes,
        )
        .unwrap();
        let meta = RecordMeta {
            t_host_ns: t_ns(frame_id),
            sequence: Some(frame_id as u32),
            cycle_time: None,
            mode: Mode::Jpeg,
            dropped: 0,
        };
        store.append(&meta, &bytes).unwrap();
    }
    store.close().unwrap();

    // The database of that run: sensors s1 and s4, frames 0 and 1 (records 0 and 1).
    let mut db = Database::create(
        &RunDir::new(run_dir).database(),
        &RunInfo {
            run_id: "images".into(),
            started_utc: "2026-12-14T01:00:00Z".into(),
            software_version: env!("CARGO_PKG_VERSION").into(),
            config_toml: String::new(),
            range_method: RangeMethod::AreaRat12,
            extra: Vec::new(),
        },
    )
    .unwrap();
    let mut frames = Vec::new();
    let mut poses = Vec::new();
    for id in [SensorId::S1, SensorId::S4] {
        let c = sensor_config(id);
        let s = id.index() as u8;
        db.insert_intrinsics(&IntrinsicsRow {
            id: i64::from(s),
            sensor: s,
            intrinsics: Intrinsics::pinhole(c.width, c.height, c.fx, c.fy, c.cx, c.cy),
        })
        .unwrap();
        let row = SensorRow::from_config(s, i64::from(s), &c);
        db.insert_sensor(&row).unwrap();
        for frame_id in 0..2u64 {
            frames.push(FrameRow {
                frame_id,
                sensor: s,
                t_host_ns: t_ns(frame_id),
                t_camera_ns: None,
                sequence: Some(frame_id as u32),
                store_record: frame_id,
            });
            poses.push(FramePoseRow::compose(
                frame_id,
                s,
                truth(frame_id),
                None,
                &row.platform_from_sensor,
                0.0,
            ));
        }
    }
    db.insert_tagged_frames(&frames, &poses).unwrap();
    drop(db);

    let model = run_dir.join("colmap");
    let said = export(run_dir, "colmap", &model, &["--images", "--quality", "90"]);
    assert!(said.contains("4 images"), "{said}");
    for f in &frames {
        let path = model.join(format!("s{}/{:06}.jpg", f.sensor, f.frame_id));
        let image =
            opencv::imgcodecs::imread(path.to_str().unwrap(), opencv::imgcodecs::IMREAD_COLOR)
                .unwrap();
        assert_eq!(
            (image.cols(), image.rows()),
            (SENSOR_WIDTH as i32, SENSOR_HEIGHT as i32),
            "{}",
            path.display()
        );
        let mean = opencv::core::mean(&image, &opencv::core::no_array()).unwrap();
        let want = sensor_colour(usize::from(f.sensor), f.frame_id);
        for c in 0..3 {
            assert!(
                (mean[c] - want[c]).abs() < 4.0,
                "{}: mean {mean:?}, wrote {want:?}",
                path.display()
            );
        }
    }
    assert!(
        !model.join("s0").exists(),
        "only the sensors the model names"
    );
}

#[test]
fn a_run_directory_without_a_database_fails_naming_the_file() {
    let dir = tempfile::tempdir().unwrap();
    let out = Command::new(env!("CARGO_BIN_EXE_truthcart"))
        .arg("export")
        .arg(dir.path())
        .args(["--format", "tum", "--out"])
        .arg(dir.path().join("out"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(
        stderr.contains("cannot open the database") && stderr.contains("fusion.sqlite"),
        "{stderr}"
    );
}
