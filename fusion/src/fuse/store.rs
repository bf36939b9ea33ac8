//! The run's records into the geo-tagged image database (`fusion.sqlite` in the run
//! directory): the intrinsics, extrinsics and survey at the start, every second the newly
//! tagged frames (online), smoother poses, keyframes and gaps, and at the end the final
//! estimate in one transaction (a crash during it leaves the online tags valid).
//!
//! Images are not copied: a frame's `store_record` is its record in the run's
//! `camera/frames.tcf`. The fusion process numbers frames in the order it receives them,
//! which is the frame store's order when fusion subscribed before the run started (what the
//! daemon and the demo do); a frame fusion never received is missing from the database, not
//! misnumbered, because its sequence id is kept beside it.

use std::collections::BTreeSet;
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

use config::Config;
use hal::ladybug::SENSORS;
use hal::record::RunDir;
use nalgebra::{Isometry3, Matrix2};

use crate::database::rows::platform_from_sensor;
use crate::database::{
    Database, DatabaseError, FinalEstimate, FramePoseRow, FrameRow, GapKind as DbGapKind, GapRow,
    IntrinsicsRow, KeyframeRow, LandmarkEstimateRow, LandmarkRow, PlatformPoseRow, RunInfo,
    SensorRow,
};

use super::geotag::Rig;
use super::records::{FrameRecord, GapKind, Tag};
use super::run::FusionRun;
use super::survey::SurveyedMarker;

/// How often the database receives what the run added, live and offline (`truthcart fuse`):
/// a crash of the fusion process loses at most this much of the database (the raw recording
/// has everything, and `truthcart fuse --run` can redo it).
pub const FLUSH_INTERVAL: Duration = Duration::from_secs(1);

/// The database of one run, written as the run goes.
pub struct RunDatabase {
    db: Database,
    config: Config,
    rig: DbRig,
    landmarks: BTreeSet<u32>,
    /// Time spent writing.
    pub time: Duration,
}

impl RunDatabase {
    /// Creates `run_dir/fusion.sqlite` with the run's metadata, the six sensors' intrinsics
    /// and extrinsics, and the survey.
    pub fn create(
        run_dir: &Path,
        config: &Config,
        survey: &[SurveyedMarker],
    ) -> Result<RunDatabase, DatabaseError> {
        let t0 = Instant::now();
        let path: PathBuf = RunDir::new(run_dir).database();
        let run_id = run_dir
            .file_name()
            .map(|n| n.to_string_lossy().into_owned())
            .unwrap_or_default();
        let info = RunInfo {
            run_id,
            started_utc: now_rfc3339(),
            software_version: env!("CARGO_PKG_VERSION").to_owned(),
            config_toml: toml::to_string(config).unwrap_or_default(),
            range_method: config.markers.range_method,
            extra: vec![(
                "platform_height_m".to_owned(),
                config.fusion.platform_height_m.to_string(),
            )],
        };
        let mut db = Database::create(&path, &info)?;
        for (i, id) in config::camera::SensorId::ALL.iter().enumerate() {
            let s = config.camera.sensors.get(*id);
            db.insert_intrinsics(&IntrinsicsRow {
                id: i as i64,
                sensor: i as u8,
                intrinsics: rig::intrinsics_of(s),
            })?;
            db.insert_sensor(&SensorRow::from_config(i as u8, i as i64, s))?;
        }
        let rows: Vec<LandmarkRow> = survey
            .iter()
            .map(|m| LandmarkRow {
                id: m.id,
                surveyed: Some([m.x_m, m.y_m]),
                height_m: m.z_m.or(Some(config.markers.height_m)),
                in_survey: true,
            })
            .collect();
        db.upsert_landmarks(&rows)?;
        Ok(RunDatabase {
            db,
            rig: DbRig::new(config),
            config: config.clone(),
            landmarks: survey.iter().map(|m| m.id).collect(),
            time: t0.elapsed(),
        })
    }

    /// The database file.
    pub fn path(&self) -> &Path {
        self.db.path()
    }

    /// Writes what the run has added since the last flush (online estimates).
    pub fn flush(&mut self, run: &mut FusionRun) -> Result<(), DatabaseError> {
        let t0 = Instant::now();
        let rig = &self.rig;
        let clock = run.lidar().clock();
        let range_method = self.config.markers.range_method;
        let height = self.config.markers.height_m;
        let new = run.take_new();
        let mut frames = Vec::with_capacity(new.frames.len() * SENSORS);
        let mut poses = Vec::with_capacity(new.frames.len() * SENSORS);
        for f in new.frames {
            for sensor in 0..SENSORS {
                frames.push(frame_row(f, sensor));
                if let Some(tag) = &f.online {
                    poses.push(rig.pose_row(f.frame_id, sensor, tag));
                }
            }
        }
        let platform: Vec<PlatformPoseRow> = new
            .poses
            .iter()
            .map(|p| PlatformPoseRow {
                t_host_ns: p.t_host_ns,
                pose: p.online,
                covariance: None,
            })
            .collect();
        let mut unknown = Vec::new();
        let keyframes: Vec<KeyframeRow> = new
            .keyframes
            .iter()
            .map(|k| {
                if !self.landmarks.contains(&k.marker) {
                    unknown.push(k.marker);
                }
                let m = &k.measurement;
                KeyframeRow {
                    marker_id: k.marker,
                    pass: k.pass,
                    frame_id: k.frame_id,
                    sensor: k.sensor as u8,
                    t_host_ns: (clock.host_s(k.t_us) * 1e9).max(0.0) as u64,
                    bearing_rad: m.bearing_rad,
                    range_m: m.range_m,
                    range_method,
                    area_px: m.area_px,
                    pnp_range_m: m.pnp_range_m,
                    centre_px: m.centre_px,
                    corners_px: m.corners,
                }
            })
            .collect();
        let gaps: Vec<GapRow> = new
            .gaps
            .iter()
            .map(|g| GapRow {
                kind: match g.kind {
                    GapKind::Camera => DbGapKind::Camera,
                    GapKind::Lidar => DbGapKind::Lidar,
                    GapKind::Clock => DbGapKind::ClockJump,
                },
                t_start_ns: g.t_start_host_ns,
                t_end_ns: g.t_end_host_ns,
                detail: g.detail.clone(),
            })
            .collect();
        unknown.sort_unstable();
        unknown.dedup();
        let unknown_rows: Vec<LandmarkRow> = unknown
            .iter()
            .map(|&id| LandmarkRow {
                id,
                surveyed: None,
                height_m: Some(height),
                in_survey: false,
            })
            .collect();
        self.landmarks.extend(unknown);
        if !frames.is_empty() {
            self.db.insert_tagged_frames(&frames, &poses)?;
        }
        if !platform.is_empty() {
            self.db.upsert_platform_poses(&platform)?;
        }
        if !unknown_rows.is_empty() {
            self.db.upsert_landmarks(&unknown_rows)?;
        }
        if !keyframes.is_empty() {
            self.db.insert_keyframes(&keyframes)?;
            let estimates = landmark_estimates(run);
            self.db.upsert_landmark_estimates(&estimates)?;
        }
        for g in &gaps {
            self.db.insert_gap(g)?;
        }
        self.time += t0.elapsed();
        Ok(())
    }

    /// The end of the run: everything not yet written, then the final estimate of every
    /// frame, pose and landmark in one transaction.
    pub fn write_final(&mut self, run: &mut FusionRun) -> Result<(), DatabaseError> {
        self.flush(run)?;
        let t0 = Instant::now();
        if let Some(cal) = run.self_calibration() {
            // The final tags use the head as the run measured it: so do their rows, and the
            // sensors table says which extrinsics those are (the online rows keep the
            // configured head they were composed with).
            if cal.head_applied {
                self.rig = DbRig::from_rig(run.rig());
                for (i, iso) in self.rig.platform_from_sensor.iter().enumerate() {
                    self.db.update_sensor_extrinsic(i as u8, iso)?;
                }
            }
            self.db.set_meta(
                "self_calibration",
                &serde_json::to_string(cal).unwrap_or_default(),
            )?;
        }
        self.db
            .set_meta("camera_delay_s", &run.camera_delay_s().to_string())?;
        let rig = &self.rig;
        let mut frame_poses = Vec::with_capacity(run.frames().len() * SENSORS);
        for f in run.frames() {
            if let Some(tag) = &f.final_tag {
                for sensor in 0..SENSORS {
                    frame_poses.push(rig.pose_row(f.frame_id, sensor, tag));
                }
            }
        }
        let platform_poses = run
            .poses()
            .iter()
            .filter_map(|p| {
                run.graph().pose(p.id).map(|pose| PlatformPoseRow {
                    t_host_ns: p.t_host_ns,
                    pose,
                    covariance: None,
                })
            })
            .collect();
        let estimate = FinalEstimate {
            frame_poses,
            platform_poses,
            landmarks: landmark_estimates(run),
        };
        if run.graph().is_final() {
            self.db.write_final(&estimate)?;
        }
        self.db.set_meta(
            "summary",
            &format!(
                "{} frames, {} poses, {} keyframes, {} gaps",
                run.frames().len(),
                run.poses().len(),
                run.keyframes().len(),
                run.gaps().len()
            ),
        )?;
        self.time += t0.elapsed();
        Ok(())
    }
}

fn landmark_estimates(run: &FusionRun) -> Vec<LandmarkEstimateRow> {
    let g = run.graph();
    g.landmark_ids()
        .filter_map(|id| {
            g.landmark(id).map(|p| LandmarkEstimateRow {
                id,
                position: [p.x, p.y],
                covariance: None::<Matrix2<f64>>,
            })
        })
        .collect()
}

fn frame_row(f: &FrameRecord, sensor: usize) -> FrameRow {
    FrameRow {
        frame_id: f.frame_id,
        sensor: sensor as u8,
        t_host_ns: f.t_host_ns,
        t_camera_ns: f.cycle_time_ns,
        sequence: f.sequence,
        store_record: f.frame_id,
    }
}

/// The camera head as the database composes it: each sensor's `T_P_S` from the config and
/// the platform's height.
struct DbRig {
    platform_from_sensor: [Isometry3<f64>; SENSORS],
    platform_height_m: f64,
}

impl DbRig {
    fn new(config: &Config) -> DbRig {
        DbRig {
            platform_from_sensor: config::camera::SensorId::ALL
                .map(|id| platform_from_sensor(config.camera.sensors.get(id))),
            platform_height_m: config.fusion.platform_height_m,
        }
    }

    /// The head as fusion's rig holds it (after the self-calibration moved it).
    fn from_rig(rig: &Rig) -> DbRig {
        DbRig {
            platform_from_sensor: std::array::from_fn(|i| {
                let s = &rig.sensors[i];
                crate::database::rows::isometry(&s.r_p_s, s.t_p_s)
            }),
            platform_height_m: rig.platform_z_m,
        }
    }

    fn pose_row(&self, frame_id: u64, sensor: usize, tag: &Tag) -> FramePoseRow {
        FramePoseRow::compose(
            frame_id,
            sensor as u8,
            tag.platform,
            Some(tag.covariance),
            &self.platform_from_sensor[sensor],
            self.platform_height_m,
        )
    }
}

/// Now as RFC 3339 UTC (seconds), without a date crate: the civil-from-days algorithm.
fn now_rfc3339() -> String {
    let secs = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0, |d| d.as_secs()) as i64;
    let (days, rem) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
    let z = days + 719_468;
    let era = z.div_euclid(146_097);
    let doe = z - era * 146_097;
    let yoe = (doe - doe / 1460 + doe / 36_524 - doe / 146_096) / 365;
    let doy = doe - (365 * yoe + yoe / 4 - yoe / 100);
    let mp = (5 * doy + 2) / 153;
    let d = doy - (153 * mp + 2) / 5 + 1;
    let m = if mp < 10 { mp + 3 } else { mp - 9 };
    let y = yoe + era * 400 + i64::from(m <= 2);
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}Z",
        rem / 3600,
        rem % 3600 / 60,
        rem % 60
    )
}
