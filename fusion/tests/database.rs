//! `fusion.sqlite`: every table round-trips, the file is in WAL mode, the end-of-run re-tag is
//! atomic under an injected failure, and a reopened file reads what was written.

use std::path::Path;

use config::camera::{SensorConfig, SensorId};
use config::RangeMethod;
use fusion::camera::Intrinsics;
use fusion::database::{
    Database, DatabaseError, FinalEstimate, FramePoseRow, FrameRow, GapKind, GapRow, IntrinsicsRow,
    KeyframeRow, LandmarkEstimateRow, LandmarkRow, PlatformPoseRow, RunInfo, SensorRow, Source,
};
use fusion::smoother::se2::Pose2;
use hal::record::run_dir::DATABASE_FILE;
use nalgebra::{Matrix2, Matrix3};

fn run_info() -> RunInfo {
    RunInfo {
        run_id: "run-0001".into(),
        started_utc: "2026-12-14T01:00:00Z".into(),
        software_version: "0.1.0".into(),
        config_toml: "[camera]\nframe_rate_hz = 10.0\n".into(),
        range_method: RangeMethod::Pnp,
        extra: vec![("operator".into(), "test".into())],
    }
}

/// Everything one small run writes, table by table.
struct Sample {
    intrinsics: Vec<IntrinsicsRow>,
    sensors: Vec<SensorRow>,
    frames: Vec<FrameRow>,
    online: Vec<FramePoseRow>,
    platform: Vec<PlatformPoseRow>,
    landmarks: Vec<LandmarkRow>,
    estimates: Vec<LandmarkEstimateRow>,
    keyframes: Vec<KeyframeRow>,
    gaps: Vec<GapRow>,
}

fn covariance(scale: f64) -> Matrix3<f64> {
    Matrix3::new(4.0, 0.5, 0.1, 0.5, 3.0, -0.2, 0.1, -0.2, 0.01) * scale
}

fn platform_at(k: u64, offset: f64) -> Pose2 {
    let a = k as f64 * 0.1;
    Pose2::new(
        5.0 * a.cos() + offset,
        5.0 * a.sin(),
        a + std::f64::consts::FRAC_PI_2,
    )
}

fn sample() -> Sample {
    let sensor_ids = [SensorId::S0, SensorId::S1, SensorId::S5];
    let mut intrinsics = Vec::new();
    let mut sensors = Vec::new();
    for (k, id) in sensor_ids.iter().enumerate() {
        let mut c = SensorConfig::default_for(*id);
        c.k1 = -0.2 + k as f64 * 0.01;
        c.k3 = if k == 2 { 0.03 } else { 0.0 };
        intrinsics.push(IntrinsicsRow {
            id: 10 + k as i64,
            sensor: id.index() as u8,
            intrinsics: Intrinsics {
                width: c.width,
                height: c.height,
                fx: c.fx,
                fy: c.fy + 1.5,
                cx: c.cx,
                cy: c.cy,
                distortion: c.distortion(),
            },
        });
        sensors.push(SensorRow::from_config(id.index() as u8, 10 + k as i64, &c));
    }
    let mut frames = Vec::new();
    let mut online = Vec::new();
    for frame_id in 0..4u64 {
        for s in &sensors {
            frames.push(FrameRow {
                frame_id,
                sensor: s.sensor,
                t_host_ns: 1_765_000_000_000_000_000 + frame_id * 100_000_000,
                t_camera_ns: (frame_id != 2).then_some(42_000 + frame_id * 99_999_000),
                sequence: (frame_id != 1).then_some(frame_id as u32 + 7),
                store_record: frame_id + 3,
            });
            online.push(FramePoseRow::compose(
                frame_id,
                s.sensor,
                platform_at(frame_id, 0.0),
                (frame_id != 3).then(|| covariance(1e-4)),
                &s.platform_from_sensor,
                0.0,
            ));
        }
    }
    let platform = (0..6)
        .map(|k| PlatformPoseRow {
            t_host_ns: 1_765_000_000_000_000_000 + k * 50_000_000,
            pose: platform_at(k, 0.0),
            covariance: (k != 0).then(|| covariance(1e-3)),
        })
        .collect();
    let landmarks = vec![
        LandmarkRow {
            id: 3,
            surveyed: Some([2.0, -1.5]),
            height_m: Some(1.2),
            in_survey: true,
        },
        LandmarkRow {
            id: 17,
            surveyed: None,
            height_m: None,
            in_survey: false,
        },
    ];
    let estimates = vec![
        LandmarkEstimateRow {
            id: 3,
            position: [2.01, -1.49],
            covariance: Some(Matrix2::new(0.01, 0.001, 0.001, 0.02)),
        },
        LandmarkEstimateRow {
            id: 17,
            position: [7.5, 0.25],
            covariance: None,
        },
    ];
    let keyframes = vec![KeyframeRow {
        marker_id: 3,
        pass: 0,
        frame_id: 1,
        sensor: 1,
        t_host_ns: 1_765_000_000_100_000_000,
        bearing_rad: -1.4,
        range_m: 1.8,
        range_method: RangeMethod::AreaRat12,
        area_px: 2500.5,
        pnp_range_m: Some(1.79),
        centre_px: [800.0, 600.0],
        corners_px: [
            [775.0, 575.0],
            [825.0, 575.5],
            [825.0, 625.0],
            [774.5, 625.0],
        ],
    }];
    let gaps = vec![
        GapRow {
            kind: GapKind::Camera,
            t_start_ns: 100,
            t_end_ns: 3_000_000_100,
            detail: "no frames for 3.0 s".into(),
        },
        GapRow {
            kind: GapKind::ClockJump,
            t_start_ns: 5_000,
            t_end_ns: 5_000,
            detail: "camera clock jumped by +2 s".into(),
        },
    ];
    Sample {
        intrinsics,
        sensors,
        frames,
        online,
        platform,
        landmarks,
        estimates,
        keyframes,
        gaps,
    }
}

fn write(path: &Path, s: &Sample) -> Database {
    let mut db = Database::create(path, &run_info()).expect("create the database");
    for i in &s.intrinsics {
        db.insert_intrinsics(i).expect("insert an intrinsics row");
    }
    for r in &s.sensors {
        db.insert_sensor(r).expect("insert a sensor row");
    }
    // Two batches, as the fusion writes them every second or so.
    let (f1, f2) = s.frames.split_at(5);
    db.insert_frames(f1).expect("insert the first frame batch");
    db.insert_frames(f2).expect("insert the second frame batch");
    db.insert_frame_poses(&s.online)
        .expect("insert the online frame poses");
    db.upsert_platform_poses(&s.platform)
        .expect("insert the platform poses");
    db.upsert_landmarks(&s.landmarks)
        .expect("insert the landmarks");
    db.upsert_landmark_estimates(&s.estimates)
        .expect("insert the landmark estimates");
    db.insert_keyframes(&s.keyframes)
        .expect("insert the keyframes");
    for g in &s.gaps {
        db.insert_gap(g).expect("insert a gap");
    }
    db.set_meta("lidar_packets_dropped", "0")
        .expect("set a run_meta key");
    db
}

fn assert_pose_rows_eq(got: &[FramePoseRow], want: &[FramePoseRow]) {
    assert_eq!(got.len(), want.len());
    for (g, w) in got.iter().zip(want) {
        assert_eq!((g.frame_id, g.sensor), (w.frame_id, w.sensor));
        assert_eq!(g.platform, w.platform);
        assert_eq!(g.covariance, w.covariance);
        let d = g
            .environment_from_sensor
            .inv_mul(&w.environment_from_sensor);
        assert!(d.translation.vector.norm() < 1e-12, "{g:?} vs {w:?}");
        assert!(d.rotation.angle() < 1e-12, "{g:?} vs {w:?}");
    }
}

#[test]
fn every_table_round_trips_through_a_reopened_file() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(DATABASE_FILE);
    let s = sample();
    drop(write(&path, &s));

    let db = Database::open(&path).unwrap();
    let meta = db.run_meta().unwrap();
    let get = |k: &str| {
        meta.iter()
            .find(|(key, _)| key == k)
            .map(|(_, v)| v.as_str())
    };
    assert_eq!(get("schema_version"), Some("1"));
    assert_eq!(get("run_id"), Some("run-0001"));
    assert_eq!(get("started_utc"), Some("2026-12-14T01:00:00Z"));
    assert_eq!(get("software_version"), Some("0.1.0"));
    assert_eq!(get("config_toml"), Some("[camera]\nframe_rate_hz = 10.0\n"));
    assert_eq!(get("range_method"), Some("pnp"));
    assert_eq!(get("operator"), Some("test"));
    assert_eq!(get("lidar_packets_dropped"), Some("0"));
    assert_eq!(db.meta("nonexistent").unwrap(), None);

    assert_eq!(db.intrinsics().unwrap(), s.intrinsics);
    let sensors = db.sensors().unwrap();
    assert_eq!(sensors.len(), s.sensors.len());
    for (g, w) in sensors.iter().zip(&s.sensors) {
        assert_eq!((g.sensor, g.intrinsics_id), (w.sensor, w.intrinsics_id));
        let d = g.platform_from_sensor.inv_mul(&w.platform_from_sensor);
        assert!(d.translation.vector.norm() < 1e-12 && d.rotation.angle() < 1e-12);
    }
    assert_eq!(db.frames().unwrap(), s.frames);
    assert_pose_rows_eq(&db.frame_poses(Source::Online).unwrap(), &s.online);
    assert!(db.frame_poses(Source::Final).unwrap().is_empty());
    assert!(!db.has_final().unwrap());
    let tagged = db.tagged_frames(Source::Online).unwrap();
    assert_eq!(
        tagged.iter().map(|t| t.frame).collect::<Vec<_>>(),
        s.frames,
        "each tag comes with its frame"
    );
    assert_eq!(db.platform_poses(Source::Online).unwrap(), s.platform);
    assert_eq!(db.landmarks().unwrap(), s.landmarks);
    assert_eq!(db.landmark_estimates(Source::Online).unwrap(), s.estimates);
    assert_eq!(db.keyframes().unwrap(), s.keyframes);
    assert_eq!(db.gaps().unwrap(), s.gaps);
}

#[test]
fn the_file_is_in_wal_mode_and_readable_while_written() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(DATABASE_FILE);
    let s = sample();
    let mut writer = write(&path, &s);
    assert!(
        dir.path().join(format!("{DATABASE_FILE}-wal")).exists(),
        "a WAL file beside the database"
    );
    let reader = Database::open(&path).unwrap();
    assert_eq!(reader.journal_mode().unwrap(), "wal");
    assert_eq!(reader.frames().unwrap().len(), s.frames.len());
    // The reader sees each batch the writer commits, while the writer stays open.
    writer
        .upsert_platform_poses(&[PlatformPoseRow {
            t_host_ns: 1,
            pose: Pose2::new(1.0, 2.0, 0.3),
            covariance: None,
        }])
        .unwrap();
    assert_eq!(
        reader.platform_poses(Source::Online).unwrap().len(),
        s.platform.len() + 1
    );
}

#[test]
fn online_revisions_replace_and_a_run_is_never_overwritten() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(DATABASE_FILE);
    let s = sample();
    let mut db = write(&path, &s);
    let revised = PlatformPoseRow {
        pose: Pose2::new(9.0, 9.0, 0.0),
        ..s.platform[2]
    };
    db.upsert_platform_poses(&[revised]).unwrap();
    let mut landmark = s.landmarks[1];
    landmark.surveyed = Some([1.0, 1.0]);
    db.upsert_landmarks(&[landmark]).unwrap();
    let poses = db.platform_poses(Source::Online).unwrap();
    assert_eq!(poses.len(), s.platform.len());
    assert_eq!(poses[2], revised);
    assert_eq!(db.landmarks().unwrap()[1], landmark);
    // Upserting a landmark keeps the estimates that refer to it.
    assert_eq!(db.landmark_estimates(Source::Online).unwrap().len(), 2);

    match Database::create(&path, &run_info()) {
        Err(DatabaseError::AlreadyExists { path: p }) => assert_eq!(p, path),
        other => panic!("expected AlreadyExists, got {other:?}"),
    }
}

#[test]
fn a_tag_for_a_frame_never_written_is_refused_naming_the_table() {
    let dir = tempfile::tempdir().unwrap();
    let s = sample();
    let mut db = write(&dir.path().join(DATABASE_FILE), &s);
    let mut orphan = s.online[0];
    orphan.frame_id = 999;
    let err = db.insert_frame_poses(&[s.online[0], orphan]).unwrap_err();
    assert!(
        matches!(
            err,
            DatabaseError::Sql {
                table: "frame_poses",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("frame_poses"), "{err}");
}

#[test]
fn another_schema_version_is_refused() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(DATABASE_FILE);
    let mut db = write(&path, &sample());
    db.set_meta("schema_version", "99").unwrap();
    drop(db);
    match Database::open(&path) {
        Err(DatabaseError::SchemaVersion {
            found, expected, ..
        }) => {
            assert_eq!(found.as_deref(), Some("99"));
            assert_eq!(expected, 1);
        }
        other => panic!("expected SchemaVersion, got {other:?}"),
    }
}

fn final_estimate(s: &Sample, offset: f64) -> FinalEstimate {
    let sensor = |id: u8| {
        s.sensors
            .iter()
            .find(|r| r.sensor == id)
            .expect("the sample has a row for every sensor")
    };
    FinalEstimate {
        frame_poses: s
            .frames
            .iter()
            .map(|f| {
                FramePoseRow::compose(
                    f.frame_id,
                    f.sensor,
                    platform_at(f.frame_id, offset),
                    Some(covariance(1e-6)),
                    &sensor(f.sensor).platform_from_sensor,
                    0.0,
                )
            })
            .collect(),
        platform_poses: s
            .platform
            .iter()
            .map(|p| PlatformPoseRow {
                pose: Pose2::new(p.pose.x + offset, p.pose.y, p.pose.theta),
                ..*p
            })
            .collect(),
        landmarks: s
            .estimates
            .iter()
            .map(|e| LandmarkEstimateRow {
                position: [e.position[0] + offset, e.position[1]],
                ..*e
            })
            .collect(),
    }
}

#[test]
fn the_final_retag_is_all_or_nothing() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join(DATABASE_FILE);
    let s = sample();
    let mut db = write(&path, &s);

    // Inject a failure in the last table write_final touches, after every frame pose and
    // platform pose of the final estimate has been inserted: SQLite aborts the statement.
    let side = rusqlite::Connection::open(&path).unwrap();
    side.execute_batch(
        "CREATE TRIGGER injected_failure BEFORE INSERT ON landmark_estimates
         WHEN NEW.source = 'final'
         BEGIN SELECT RAISE(ABORT, 'injected failure'); END;",
    )
    .unwrap();
    let err = db.write_final(&final_estimate(&s, 0.5)).unwrap_err();
    assert!(
        matches!(
            err,
            DatabaseError::Sql {
                table: "landmark_estimates",
                ..
            }
        ),
        "{err}"
    );
    assert!(err.to_string().contains("injected failure"), "{err}");

    // Only the online rows, complete and readable, from the same and from a new connection.
    for reader in [&db, &Database::open(&path).unwrap()] {
        assert!(!reader.has_final().unwrap());
        assert!(reader.frame_poses(Source::Final).unwrap().is_empty());
        assert!(reader.platform_poses(Source::Final).unwrap().is_empty());
        assert!(reader.landmark_estimates(Source::Final).unwrap().is_empty());
        assert_pose_rows_eq(&reader.frame_poses(Source::Online).unwrap(), &s.online);
        assert_eq!(reader.platform_poses(Source::Online).unwrap(), s.platform);
    }

    // Without the fault the same call lands whole, and online tags stay beside it.
    side.execute_batch("DROP TRIGGER injected_failure").unwrap();
    let first = final_estimate(&s, 0.5);
    db.write_final(&first).unwrap();
    drop(db);
    let mut db = Database::open_writable(&path).unwrap();
    assert!(db.has_final().unwrap());
    assert_pose_rows_eq(&db.frame_poses(Source::Final).unwrap(), &first.frame_poses);
    assert_eq!(
        db.platform_poses(Source::Final).unwrap(),
        first.platform_poses
    );
    assert_eq!(
        db.landmark_estimates(Source::Final).unwrap(),
        first.landmarks
    );
    assert_pose_rows_eq(&db.frame_poses(Source::Online).unwrap(), &s.online);

    // A second batch pass replaces the first final estimate entirely.
    let mut second = final_estimate(&s, -0.25);
    second.frame_poses.truncate(4);
    db.write_final(&second).unwrap();
    assert_pose_rows_eq(&db.frame_poses(Source::Final).unwrap(), &second.frame_poses);
    assert_eq!(
        db.platform_poses(Source::Final).unwrap(),
        second.platform_poses
    );
}

#[test]
fn a_sqlite_file_that_is_not_a_run_database_is_refused_saying_so() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("other.sqlite");
    rusqlite::Connection::open(&path)
        .unwrap()
        .execute_batch("CREATE TABLE t (x INTEGER)")
        .unwrap();
    let err = Database::open(&path).unwrap_err();
    assert!(
        matches!(err, DatabaseError::SchemaVersion { found: None, .. }),
        "{err}"
    );
    assert!(err.to_string().contains("not a truthcart"), "{err}");
}
