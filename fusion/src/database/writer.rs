//! Writing `fusion.sqlite`: creating it, the fusion's batched inserts while driving, and the
//! atomic end-of-run re-tag.

use std::path::Path;

use nalgebra::{Isometry3, Matrix2, Matrix3};
use rusqlite::{params, Connection, OpenFlags, Transaction, TransactionBehavior};

use super::rows::{
    range_method_str, FinalEstimate, FramePoseRow, FrameRow, GapRow, IntrinsicsRow, KeyframeRow,
    LandmarkEstimateRow, LandmarkRow, PlatformPoseRow, RunInfo, SensorRow, Source,
};
use super::schema::{self, SCHEMA_VERSION, SCHEMA_VERSION_KEY};
use super::{Database, DatabaseError};

/// SQLite integers are i64: host times (ns since the epoch) fit until 2262.
fn int(table: &'static str, column: &'static str, v: u64) -> Result<i64, DatabaseError> {
    i64::try_from(v).map_err(|_| DatabaseError::Value {
        table,
        column,
        detail: format!("{v} is beyond SQLite's integer range"),
    })
}

/// The six stored entries of a symmetric planar covariance (schema: `cov_xx .. cov_tt`).
fn planar_cov(c: &Option<Matrix3<f64>>) -> [Option<f64>; 6] {
    match c {
        Some(m) => [
            Some(m[(0, 0)]),
            Some(m[(0, 1)]),
            Some(m[(0, 2)]),
            Some(m[(1, 1)]),
            Some(m[(1, 2)]),
            Some(m[(2, 2)]),
        ],
        None => [None; 6],
    }
}

fn point_cov(c: &Option<Matrix2<f64>>) -> [Option<f64>; 3] {
    match c {
        Some(m) => [Some(m[(0, 0)]), Some(m[(0, 1)]), Some(m[(1, 1)])],
        None => [None; 3],
    }
}

fn pose_parts(p: &Isometry3<f64>) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

impl Database {
    /// Creates `path` (normally `RUN_DIR/fusion.sqlite`) with every table and the run's
    /// metadata. Refuses to overwrite an existing file.
    pub fn create(path: &Path, run: &RunInfo) -> Result<Database, DatabaseError> {
        if path.exists() {
            return Err(DatabaseError::AlreadyExists {
                path: path.to_path_buf(),
            });
        }
        let open_err = |source| DatabaseError::Open {
            path: path.to_path_buf(),
            source,
        };
        let mut conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE
                | OpenFlags::SQLITE_OPEN_CREATE
                | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(open_err)?;
        schema::configure(&conn, true).map_err(open_err)?;
        let tx = conn
            .transaction()
            .map_err(DatabaseError::sql("run_meta", "begin create"))?;
        tx.execute_batch(&schema::ddl())
            .map_err(DatabaseError::sql("(all)", "create tables"))?;
        let mut meta = vec![
            (SCHEMA_VERSION_KEY.to_string(), SCHEMA_VERSION.to_string()),
            ("run_id".to_string(), run.run_id.clone()),
            ("started_utc".to_string(), run.started_utc.clone()),
            ("software_version".to_string(), run.software_version.clone()),
            ("config_toml".to_string(), run.config_toml.clone()),
            (
                "range_method".to_string(),
                range_method_str(run.range_method).to_string(),
            ),
        ];
        meta.extend(run.extra.iter().cloned());
        for (k, v) in &meta {
            set_meta_in(&tx, k, v)?;
        }
        tx.commit()
            .map_err(DatabaseError::sql("run_meta", "commit create"))?;
        Ok(Database {
            conn,
            path: path.to_path_buf(),
        })
    }

    /// Opens an existing database for writing (a later batch pass, a tool adding metadata).
    pub fn open_writable(path: &Path) -> Result<Database, DatabaseError> {
        let open_err = |source| DatabaseError::Open {
            path: path.to_path_buf(),
            source,
        };
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_WRITE | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(open_err)?;
        schema::configure(&conn, true).map_err(open_err)?;
        let db = Database {
            conn,
            path: path.to_path_buf(),
        };
        db.check_schema_version()?;
        Ok(db)
    }

    fn begin(&mut self, table: &'static str) -> Result<Transaction<'_>, DatabaseError> {
        // IMMEDIATE takes the write lock up front, so a batch never fails half-way on a
        // reader's lock upgrade.
        self.conn
            .transaction_with_behavior(TransactionBehavior::Immediate)
            .map_err(DatabaseError::sql(table, "begin transaction"))
    }

    /// Sets one `run_meta` key (replacing its value).
    pub fn set_meta(&mut self, key: &str, value: &str) -> Result<(), DatabaseError> {
        set_meta_in(&self.conn, key, value)
    }

    /// Adds one sensor calibration.
    pub fn insert_intrinsics(&mut self, row: &IntrinsicsRow) -> Result<(), DatabaseError> {
        let i = &row.intrinsics;
        let [k1, k2, p1, p2, k3] = i.distortion;
        self.conn
            .prepare_cached(
                "INSERT INTO intrinsics (id, sensor, model, width, height, fx, fy, cx, cy,
                     k1, k2, p1, p2, k3)
                 VALUES (?1, ?2, 'opencv', ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13)",
            )
            .and_then(|mut s| {
                s.execute(params![
                    row.id, row.sensor, i.width, i.height, i.fx, i.fy, i.cx, i.cy, k1, k2, p1, p2,
                    k3
                ])
            })
            .map(drop)
            .map_err(DatabaseError::sql("intrinsics", "insert"))
    }

    /// Adds one sensor and its extrinsic (its intrinsics row must exist).
    pub fn insert_sensor(&mut self, row: &SensorRow) -> Result<(), DatabaseError> {
        let [x, y, z, qx, qy, qz, qw] = pose_parts(&row.platform_from_sensor);
        self.conn
            .prepare_cached(
                "INSERT INTO sensors (sensor, intrinsics_id, x, y, z, qx, qy, qz, qw)
                 VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9)",
            )
            .and_then(|mut s| {
                s.execute(params![
                    row.sensor,
                    row.intrinsics_id,
                    x,
                    y,
                    z,
                    qx,
                    qy,
                    qz,
                    qw
                ])
            })
            .map(drop)
            .map_err(DatabaseError::sql("sensors", "insert"))
    }

    /// Replaces sensor `sensor`'s extrinsic (the end-of-run self-calibration measured the
    /// head's mount: the final geo-tags were composed with this one).
    pub fn update_sensor_extrinsic(
        &mut self,
        sensor: u8,
        platform_from_sensor: &Isometry3<f64>,
    ) -> Result<(), DatabaseError> {
        let [x, y, z, qx, qy, qz, qw] = pose_parts(platform_from_sensor);
        self.conn
            .prepare_cached(
                "UPDATE sensors SET x = ?2, y = ?3, z = ?4, qx = ?5, qy = ?6, qz = ?7, qw = ?8
                 WHERE sensor = ?1",
            )
            .and_then(|mut s| s.execute(params![sensor, x, y, z, qx, qy, qz, qw]))
            .map(drop)
            .map_err(DatabaseError::sql("sensors", "update"))
    }

    /// Adds a batch of sensor images, in one transaction.
    pub fn insert_frames(&mut self, rows: &[FrameRow]) -> Result<(), DatabaseError> {
        let tx = self.begin("frames")?;
        insert_frames_in(&tx, rows)?;
        tx.commit()
            .map_err(DatabaseError::sql("frames", "commit insert"))
    }

    /// Adds a batch of online geo-tags, in one transaction (their frames must exist).
    pub fn insert_frame_poses(&mut self, rows: &[FramePoseRow]) -> Result<(), DatabaseError> {
        let tx = self.begin("frame_poses")?;
        insert_frame_poses_in(&tx, rows, Source::Online)?;
        tx.commit()
            .map_err(DatabaseError::sql("frame_poses", "commit insert"))
    }

    /// Adds a batch of frames and their online geo-tags together, in one transaction.
    pub fn insert_tagged_frames(
        &mut self,
        frames: &[FrameRow],
        poses: &[FramePoseRow],
    ) -> Result<(), DatabaseError> {
        let tx = self.begin("frames")?;
        insert_frames_in(&tx, frames)?;
        insert_frame_poses_in(&tx, poses, Source::Online)?;
        tx.commit()
            .map_err(DatabaseError::sql("frame_poses", "commit insert"))
    }

    /// Writes online platform poses, replacing any earlier online estimate at the same time:
    /// the incremental smoother keeps revising recent poses.
    pub fn upsert_platform_poses(&mut self, rows: &[PlatformPoseRow]) -> Result<(), DatabaseError> {
        let tx = self.begin("platform_poses")?;
        insert_platform_poses_in(&tx, rows, Source::Online)?;
        tx.commit()
            .map_err(DatabaseError::sql("platform_poses", "commit insert"))
    }

    /// Writes markers (surveyed or seen), replacing rows with the same ID.
    pub fn upsert_landmarks(&mut self, rows: &[LandmarkRow]) -> Result<(), DatabaseError> {
        let tx = self.begin("landmarks")?;
        {
            // An upsert, not INSERT OR REPLACE: replacing would delete the row its
            // estimates and keyframes refer to.
            let mut s = tx
                .prepare_cached(
                    "INSERT INTO landmarks (id, surveyed_x, surveyed_y, height_m, in_survey)
                     VALUES (?1, ?2, ?3, ?4, ?5)
                     ON CONFLICT (id) DO UPDATE SET surveyed_x = excluded.surveyed_x,
                         surveyed_y = excluded.surveyed_y, height_m = excluded.height_m,
                         in_survey = excluded.in_survey",
                )
                .map_err(DatabaseError::sql("landmarks", "prepare upsert"))?;
            for r in rows {
                s.execute(params![
                    r.id,
                    r.surveyed.map(|p| p[0]),
                    r.surveyed.map(|p| p[1]),
                    r.height_m,
                    r.in_survey
                ])
                .map_err(DatabaseError::sql("landmarks", "upsert"))?;
            }
        }
        tx.commit()
            .map_err(DatabaseError::sql("landmarks", "commit upsert"))
    }

    /// Writes online landmark estimates, replacing the previous online estimate of each.
    pub fn upsert_landmark_estimates(
        &mut self,
        rows: &[LandmarkEstimateRow],
    ) -> Result<(), DatabaseError> {
        let tx = self.begin("landmark_estimates")?;
        insert_landmark_estimates_in(&tx, rows, Source::Online)?;
        tx.commit()
            .map_err(DatabaseError::sql("landmark_estimates", "commit upsert"))
    }

    /// Adds marker keyframe measurements, in one transaction.
    pub fn insert_keyframes(&mut self, rows: &[KeyframeRow]) -> Result<(), DatabaseError> {
        let tx = self.begin("keyframes")?;
        {
            let mut s = tx
                .prepare_cached(
                    "INSERT INTO keyframes (marker_id, pass, frame_id, sensor, t_host_ns,
                         bearing_rad, range_m, range_method, area_px, pnp_range_m,
                         centre_x, centre_y, corner0_x, corner0_y, corner1_x, corner1_y,
                         corner2_x, corner2_y, corner3_x, corner3_y)
                     VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14,
                         ?15, ?16, ?17, ?18, ?19, ?20)",
                )
                .map_err(DatabaseError::sql("keyframes", "prepare insert"))?;
            for r in rows {
                let c = &r.corners_px;
                s.execute(params![
                    r.marker_id,
                    r.pass,
                    int("keyframes", "frame_id", r.frame_id)?,
                    r.sensor,
                    int("keyframes", "t_host_ns", r.t_host_ns)?,
                    r.bearing_rad,
                    r.range_m,
                    range_method_str(r.range_method),
                    r.area_px,
                    r.pnp_range_m,
                    r.centre_px[0],
                    r.centre_px[1],
                    c[0][0],
                    c[0][1],
                    c[1][0],
                    c[1][1],
                    c[2][0],
                    c[2][1],
                    c[3][0],
                    c[3][1],
                ])
                .map_err(DatabaseError::sql("keyframes", "insert"))?;
            }
        }
        tx.commit()
            .map_err(DatabaseError::sql("keyframes", "commit insert"))
    }

    /// Marks a stretch of the run without data.
    pub fn insert_gap(&mut self, gap: &GapRow) -> Result<(), DatabaseError> {
        let t_start_ns = int("gaps", "t_start_ns", gap.t_start_ns)?;
        let t_end_ns = int("gaps", "t_end_ns", gap.t_end_ns)?;
        self.conn
            .prepare_cached(
                "INSERT INTO gaps (kind, t_start_ns, t_end_ns, detail) VALUES (?1, ?2, ?3, ?4)",
            )
            .and_then(|mut s| {
                s.execute(params![gap.kind.as_str(), t_start_ns, t_end_ns, gap.detail])
            })
            .map(drop)
            .map_err(DatabaseError::sql("gaps", "insert"))
    }

    /// Re-tags the run with the batch pass's estimate, in ONE transaction: any earlier final
    /// rows are replaced, and if anything fails (or the process dies) before the commit, the
    /// file keeps exactly what it had, online tags included.
    pub fn write_final(&mut self, estimate: &FinalEstimate) -> Result<(), DatabaseError> {
        let tx = self.begin("frame_poses")?;
        for table in ["frame_poses", "platform_poses", "landmark_estimates"] {
            tx.execute(&format!("DELETE FROM {table} WHERE source = 'final'"), [])
                .map_err(DatabaseError::sql(
                    table,
                    "delete the previous final estimate",
                ))?;
        }
        insert_frame_poses_in(&tx, &estimate.frame_poses, Source::Final)?;
        insert_platform_poses_in(&tx, &estimate.platform_poses, Source::Final)?;
        insert_landmark_estimates_in(&tx, &estimate.landmarks, Source::Final)?;
        tx.commit().map_err(DatabaseError::sql(
            "frame_poses",
            "commit the final estimate",
        ))
    }
}

fn set_meta_in(conn: &Connection, key: &str, value: &str) -> Result<(), DatabaseError> {
    conn.prepare_cached("INSERT OR REPLACE INTO run_meta (key, value) VALUES (?1, ?2)")
        .and_then(|mut s| s.execute(params![key, value]))
        .map(drop)
        .map_err(DatabaseError::sql("run_meta", "set"))
}

fn insert_frames_in(tx: &Transaction<'_>, rows: &[FrameRow]) -> Result<(), DatabaseError> {
    let mut s = tx
        .prepare_cached(
            "INSERT INTO frames (frame_id, sensor, t_host_ns, t_camera_ns, sequence, store_record)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6)",
        )
        .map_err(DatabaseError::sql("frames", "prepare insert"))?;
    for r in rows {
        let t_camera_ns = r
            .t_camera_ns
            .map(|t| int("frames", "t_camera_ns", t))
            .transpose()?;
        s.execute(params![
            int("frames", "frame_id", r.frame_id)?,
            r.sensor,
            int("frames", "t_host_ns", r.t_host_ns)?,
            t_camera_ns,
            r.sequence,
            int("frames", "store_record", r.store_record)?,
        ])
        .map_err(DatabaseError::sql("frames", "insert"))?;
    }
    Ok(())
}

fn insert_frame_poses_in(
    tx: &Transaction<'_>,
    rows: &[FramePoseRow],
    source: Source,
) -> Result<(), DatabaseError> {
    let mut s = tx
        .prepare_cached(
            "INSERT INTO frame_poses (frame_id, sensor, source, x, y, z, qx, qy, qz, qw,
                 platform_x, platform_y, platform_theta,
                 cov_xx, cov_xy, cov_xt, cov_yy, cov_yt, cov_tt)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11, ?12, ?13, ?14, ?15, ?16,
                 ?17, ?18, ?19)",
        )
        .map_err(DatabaseError::sql("frame_poses", "prepare insert"))?;
    for r in rows {
        let [x, y, z, qx, qy, qz, qw] = pose_parts(&r.environment_from_sensor);
        let c = planar_cov(&r.covariance);
        s.execute(params![
            int("frame_poses", "frame_id", r.frame_id)?,
            r.sensor,
            source.as_str(),
            x,
            y,
            z,
            qx,
            qy,
            qz,
            qw,
            r.platform.x,
            r.platform.y,
            r.platform.theta,
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            c[5],
        ])
        .map_err(DatabaseError::sql("frame_poses", "insert"))?;
    }
    Ok(())
}

fn insert_platform_poses_in(
    tx: &Transaction<'_>,
    rows: &[PlatformPoseRow],
    source: Source,
) -> Result<(), DatabaseError> {
    let mut s = tx
        .prepare_cached(
            "INSERT OR REPLACE INTO platform_poses (t_host_ns, source, x, y, theta,
                 cov_xx, cov_xy, cov_xt, cov_yy, cov_yt, cov_tt)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7, ?8, ?9, ?10, ?11)",
        )
        .map_err(DatabaseError::sql("platform_poses", "prepare insert"))?;
    for r in rows {
        let c = planar_cov(&r.covariance);
        s.execute(params![
            int("platform_poses", "t_host_ns", r.t_host_ns)?,
            source.as_str(),
            r.pose.x,
            r.pose.y,
            r.pose.theta,
            c[0],
            c[1],
            c[2],
            c[3],
            c[4],
            c[5],
        ])
        .map_err(DatabaseError::sql("platform_poses", "insert"))?;
    }
    Ok(())
}

fn insert_landmark_estimates_in(
    tx: &Transaction<'_>,
    rows: &[LandmarkEstimateRow],
    source: Source,
) -> Result<(), DatabaseError> {
    let mut s = tx
        .prepare_cached(
            "INSERT OR REPLACE INTO landmark_estimates (id, source, x, y, cov_xx, cov_xy, cov_yy)
             VALUES (?1, ?2, ?3, ?4, ?5, ?6, ?7)",
        )
        .map_err(DatabaseError::sql("landmark_estimates", "prepare insert"))?;
    for r in rows {
        let c = point_cov(&r.covariance);
        s.execute(params![
            r.id,
            source.as_str(),
            r.position[0],
            r.position[1],
            c[0],
            c[1],
            c[2]
        ])
        .map_err(DatabaseError::sql("landmark_estimates", "insert"))?;
    }
    Ok(())
}
