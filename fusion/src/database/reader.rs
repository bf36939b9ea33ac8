//! Reading `fusion.sqlite` back: every table as rows, for the exporters and the tests.

use std::path::Path;

use nalgebra::{Isometry3, Matrix2, Matrix3, Quaternion, Translation3, UnitQuaternion};
use rusqlite::{Connection, OpenFlags, Row};

use super::rows::{
    parse_range_method, FramePoseRow, FrameRow, GapKind, GapRow, IntrinsicsRow, KeyframeRow,
    LandmarkEstimateRow, LandmarkRow, PlatformPoseRow, SensorRow, Source, TaggedFrame,
};
use super::schema::{self, SCHEMA_VERSION, SCHEMA_VERSION_KEY};
use super::{Database, DatabaseError};
use crate::camera::Intrinsics;
use crate::smoother::se2::Pose2;

/// A stored integer that must not be negative (times, frame numbers, record indices).
fn uint(table: &'static str, column: &'static str, v: i64) -> Result<u64, DatabaseError> {
    u64::try_from(v).map_err(|_| DatabaseError::Value {
        table,
        column,
        detail: format!("{v} is negative"),
    })
}

fn planar_cov(row: &Row<'_>, first: usize) -> rusqlite::Result<Option<Matrix3<f64>>> {
    let mut c = [0.0; 6];
    for (k, v) in c.iter_mut().enumerate() {
        match row.get::<_, Option<f64>>(first + k)? {
            Some(x) => *v = x,
            None => return Ok(None),
        }
    }
    let [xx, xy, xt, yy, yt, tt] = c;
    Ok(Some(Matrix3::new(xx, xy, xt, xy, yy, yt, xt, yt, tt)))
}

/// Reads `x y z qx qy qz qw` from seven consecutive columns; the stored quaternion is
/// renormalised (it was unit when written, up to REAL rounding).
fn isometry(row: &Row<'_>, first: usize) -> rusqlite::Result<Isometry3<f64>> {
    let v = |k: usize| row.get::<_, f64>(first + k);
    let q = Quaternion::new(v(6)?, v(3)?, v(4)?, v(5)?);
    Ok(Isometry3::from_parts(
        Translation3::new(v(0)?, v(1)?, v(2)?),
        UnitQuaternion::from_quaternion(q),
    ))
}

impl Database {
    /// Opens an existing database read-only (export, inspection); works while the fusion is
    /// still writing it.
    pub fn open(path: &Path) -> Result<Database, DatabaseError> {
        let open_err = |source| DatabaseError::Open {
            path: path.to_path_buf(),
            source,
        };
        let conn = Connection::open_with_flags(
            path,
            OpenFlags::SQLITE_OPEN_READ_ONLY | OpenFlags::SQLITE_OPEN_NO_MUTEX,
        )
        .map_err(open_err)?;
        schema::configure(&conn, false).map_err(open_err)?;
        let db = Database {
            conn,
            path: path.to_path_buf(),
        };
        db.check_schema_version()?;
        Ok(db)
    }

    pub(super) fn check_schema_version(&self) -> Result<(), DatabaseError> {
        let found = self.meta(SCHEMA_VERSION_KEY).ok().flatten();
        if found.as_deref() == Some(SCHEMA_VERSION.to_string().as_str()) {
            Ok(())
        } else {
            Err(DatabaseError::SchemaVersion {
                path: self.path.clone(),
                found,
                expected: SCHEMA_VERSION,
            })
        }
    }

    /// The SQLite journal mode in force (`wal` for a truthcart database).
    pub fn journal_mode(&self) -> Result<String, DatabaseError> {
        self.conn
            .query_row("PRAGMA journal_mode", [], |r| r.get(0))
            .map_err(DatabaseError::sql("run_meta", "read journal mode"))
    }

    /// One `run_meta` value.
    pub fn meta(&self, key: &str) -> Result<Option<String>, DatabaseError> {
        let mut s = self
            .conn
            .prepare_cached("SELECT value FROM run_meta WHERE key = ?1")
            .map_err(DatabaseError::sql("run_meta", "prepare select"))?;
        let mut rows = s
            .query([key])
            .map_err(DatabaseError::sql("run_meta", "select"))?;
        match rows
            .next()
            .map_err(DatabaseError::sql("run_meta", "select"))?
        {
            Some(r) => r
                .get(0)
                .map(Some)
                .map_err(DatabaseError::sql("run_meta", "read value")),
            None => Ok(None),
        }
    }

    /// Every `run_meta` pair, by key.
    pub fn run_meta(&self) -> Result<Vec<(String, String)>, DatabaseError> {
        self.select(
            "run_meta",
            "SELECT key, value FROM run_meta ORDER BY key",
            [],
            |r| Ok((r.get(0)?, r.get(1)?)),
        )
    }

    /// Every sensor calibration, by id.
    pub fn intrinsics(&self) -> Result<Vec<IntrinsicsRow>, DatabaseError> {
        self.select(
            "intrinsics",
            "SELECT id, sensor, width, height, fx, fy, cx, cy, k1, k2, p1, p2, k3
             FROM intrinsics ORDER BY id",
            [],
            |r| {
                Ok(IntrinsicsRow {
                    id: r.get(0)?,
                    sensor: r.get(1)?,
                    intrinsics: Intrinsics {
                        width: r.get(2)?,
                        height: r.get(3)?,
                        fx: r.get(4)?,
                        fy: r.get(5)?,
                        cx: r.get(6)?,
                        cy: r.get(7)?,
                        distortion: [r.get(8)?, r.get(9)?, r.get(10)?, r.get(11)?, r.get(12)?],
                    },
                })
            },
        )
    }

    /// Every sensor and its extrinsic, by sensor.
    pub fn sensors(&self) -> Result<Vec<SensorRow>, DatabaseError> {
        self.select(
            "sensors",
            "SELECT sensor, intrinsics_id, x, y, z, qx, qy, qz, qw FROM sensors ORDER BY sensor",
            [],
            |r| {
                Ok(SensorRow {
                    sensor: r.get(0)?,
                    intrinsics_id: r.get(1)?,
                    platform_from_sensor: isometry(r, 2)?,
                })
            },
        )
    }

    /// Every sensor image, by frame then sensor.
    pub fn frames(&self) -> Result<Vec<FrameRow>, DatabaseError> {
        let raw = self.select(
            "frames",
            "SELECT frame_id, sensor, t_host_ns, t_camera_ns, sequence, store_record
             FROM frames ORDER BY frame_id, sensor",
            [],
            |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    r.get::<_, u8>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, Option<i64>>(3)?,
                    r.get::<_, Option<u32>>(4)?,
                    r.get::<_, i64>(5)?,
                ))
            },
        )?;
        raw.into_iter()
            .map(|(frame_id, sensor, t_host, t_camera, sequence, store)| {
                Ok(FrameRow {
                    frame_id: uint("frames", "frame_id", frame_id)?,
                    sensor,
                    t_host_ns: uint("frames", "t_host_ns", t_host)?,
                    t_camera_ns: t_camera
                        .map(|t| uint("frames", "t_camera_ns", t))
                        .transpose()?,
                    sequence,
                    store_record: uint("frames", "store_record", store)?,
                })
            })
            .collect()
    }

    /// The geo-tags of one source, by frame then sensor.
    pub fn frame_poses(&self, source: Source) -> Result<Vec<FramePoseRow>, DatabaseError> {
        Ok(self
            .tagged_frames(source)?
            .into_iter()
            .map(|t| t.pose)
            .collect())
    }

    /// Every frame that has a geo-tag of `source`, with that tag, by frame then sensor.
    pub fn tagged_frames(&self, source: Source) -> Result<Vec<TaggedFrame>, DatabaseError> {
        let raw = self.select(
            "frame_poses",
            "SELECT f.frame_id, f.sensor, f.t_host_ns, f.t_camera_ns, f.sequence, f.store_record,
                 p.x, p.y, p.z, p.qx, p.qy, p.qz, p.qw,
                 p.platform_x, p.platform_y, p.platform_theta,
                 p.cov_xx, p.cov_xy, p.cov_xt, p.cov_yy, p.cov_yt, p.cov_tt
             FROM frame_poses p JOIN frames f USING (frame_id, sensor)
             WHERE p.source = ?1 ORDER BY f.frame_id, f.sensor",
            [source.as_str()],
            |r| {
                Ok((
                    (
                        r.get::<_, i64>(0)?,
                        r.get::<_, u8>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, Option<i64>>(3)?,
                        r.get::<_, Option<u32>>(4)?,
                        r.get::<_, i64>(5)?,
                    ),
                    isometry(r, 6)?,
                    Pose2::new(r.get(13)?, r.get(14)?, r.get(15)?),
                    planar_cov(r, 16)?,
                ))
            },
        )?;
        raw.into_iter()
            .map(
                |((frame_id, sensor, t_host, t_camera, sequence, store), pose, platform, cov)| {
                    let frame_id = uint("frames", "frame_id", frame_id)?;
                    Ok(TaggedFrame {
                        frame: FrameRow {
                            frame_id,
                            sensor,
                            t_host_ns: uint("frames", "t_host_ns", t_host)?,
                            t_camera_ns: t_camera
                                .map(|t| uint("frames", "t_camera_ns", t))
                                .transpose()?,
                            sequence,
                            store_record: uint("frames", "store_record", store)?,
                        },
                        pose: FramePoseRow {
                            frame_id,
                            sensor,
                            environment_from_sensor: pose,
                            platform,
                            covariance: cov,
                        },
                    })
                },
            )
            .collect()
    }

    /// Whether the end-of-run estimate has been written (any final geo-tag).
    pub fn has_final(&self) -> Result<bool, DatabaseError> {
        self.conn
            .query_row(
                "SELECT EXISTS (SELECT 1 FROM frame_poses WHERE source = 'final')",
                [],
                |r| r.get(0),
            )
            .map_err(DatabaseError::sql("frame_poses", "look for final rows"))
    }

    /// The platform trajectory of one source, by time.
    pub fn platform_poses(&self, source: Source) -> Result<Vec<PlatformPoseRow>, DatabaseError> {
        let raw = self.select(
            "platform_poses",
            "SELECT t_host_ns, x, y, theta, cov_xx, cov_xy, cov_xt, cov_yy, cov_yt, cov_tt
             FROM platform_poses WHERE source = ?1 ORDER BY t_host_ns",
            [source.as_str()],
            |r| {
                Ok((
                    r.get::<_, i64>(0)?,
                    Pose2::new(r.get(1)?, r.get(2)?, r.get(3)?),
                    planar_cov(r, 4)?,
                ))
            },
        )?;
        raw.into_iter()
            .map(|(t, pose, covariance)| {
                Ok(PlatformPoseRow {
                    t_host_ns: uint("platform_poses", "t_host_ns", t)?,
                    pose,
                    covariance,
                })
            })
            .collect()
    }

    /// Every marker, by ID.
    pub fn landmarks(&self) -> Result<Vec<LandmarkRow>, DatabaseError> {
        self.select(
            "landmarks",
            "SELECT id, surveyed_x, surveyed_y, height_m, in_survey FROM landmarks ORDER BY id",
            [],
            |r| {
                let sx: Option<f64> = r.get(1)?;
                let sy: Option<f64> = r.get(2)?;
                Ok(LandmarkRow {
                    id: r.get(0)?,
                    surveyed: sx.zip(sy).map(|(x, y)| [x, y]),
                    height_m: r.get(3)?,
                    in_survey: r.get(4)?,
                })
            },
        )
    }

    /// The landmark estimates of one source, by ID.
    pub fn landmark_estimates(
        &self,
        source: Source,
    ) -> Result<Vec<LandmarkEstimateRow>, DatabaseError> {
        self.select(
            "landmark_estimates",
            "SELECT id, x, y, cov_xx, cov_xy, cov_yy FROM landmark_estimates
             WHERE source = ?1 ORDER BY id",
            [source.as_str()],
            |r| {
                let c: [Option<f64>; 3] = [r.get(3)?, r.get(4)?, r.get(5)?];
                Ok(LandmarkEstimateRow {
                    id: r.get(0)?,
                    position: [r.get(1)?, r.get(2)?],
                    covariance: match c {
                        [Some(xx), Some(xy), Some(yy)] => Some(Matrix2::new(xx, xy, xy, yy)),
                        _ => None,
                    },
                })
            },
        )
    }

    /// Every marker keyframe, by marker then pass.
    pub fn keyframes(&self) -> Result<Vec<KeyframeRow>, DatabaseError> {
        let raw = self.select(
            "keyframes",
            "SELECT marker_id, pass, frame_id, sensor, t_host_ns, bearing_rad, range_m,
                 range_method, area_px, pnp_range_m, centre_x, centre_y, corner0_x, corner0_y,
                 corner1_x, corner1_y, corner2_x, corner2_y, corner3_x, corner3_y
             FROM keyframes ORDER BY marker_id, pass",
            [],
            |r| {
                let f = |k: usize| r.get::<_, f64>(k);
                Ok((
                    (
                        r.get::<_, u32>(0)?,
                        r.get::<_, u32>(1)?,
                        r.get::<_, i64>(2)?,
                        r.get::<_, u8>(3)?,
                        r.get::<_, i64>(4)?,
                    ),
                    (f(5)?, f(6)?, r.get::<_, String>(7)?, f(8)?),
                    r.get::<_, Option<f64>>(9)?,
                    [f(10)?, f(11)?],
                    [
                        [f(12)?, f(13)?],
                        [f(14)?, f(15)?],
                        [f(16)?, f(17)?],
                        [f(18)?, f(19)?],
                    ],
                ))
            },
        )?;
        raw.into_iter()
            .map(
                |(
                    (marker_id, pass, frame_id, sensor, t),
                    (bearing_rad, range_m, method, area_px),
                    pnp_range_m,
                    centre_px,
                    corners_px,
                )| {
                    Ok(KeyframeRow {
                        marker_id,
                        pass,
                        frame_id: uint("keyframes", "frame_id", frame_id)?,
                        sensor,
                        t_host_ns: uint("keyframes", "t_host_ns", t)?,
                        bearing_rad,
                        range_m,
                        range_method: parse_range_method(&method).ok_or_else(|| {
                            DatabaseError::Value {
                                table: "keyframes",
                                column: "range_method",
                                detail: format!("unknown range method {method:?}"),
                            }
                        })?,
                        area_px,
                        pnp_range_m,
                        centre_px,
                        corners_px,
                    })
                },
            )
            .collect()
    }

    /// Every gap, by start time.
    pub fn gaps(&self) -> Result<Vec<GapRow>, DatabaseError> {
        let raw = self.select(
            "gaps",
            "SELECT kind, t_start_ns, t_end_ns, detail FROM gaps ORDER BY t_start_ns, rowid",
            [],
            |r| {
                Ok((
                    r.get::<_, String>(0)?,
                    r.get::<_, i64>(1)?,
                    r.get::<_, i64>(2)?,
                    r.get::<_, String>(3)?,
                ))
            },
        )?;
        raw.into_iter()
            .map(|(kind, start, end, detail)| {
                Ok(GapRow {
                    kind: GapKind::parse(&kind).ok_or_else(|| DatabaseError::Value {
                        table: "gaps",
                        column: "kind",
                        detail: format!("unknown gap kind {kind:?}"),
                    })?,
                    t_start_ns: uint("gaps", "t_start_ns", start)?,
                    t_end_ns: uint("gaps", "t_end_ns", end)?,
                    detail,
                })
            })
            .collect()
    }

    fn select<T, P: rusqlite::Params>(
        &self,
        table: &'static str,
        sql: &str,
        params: P,
        map: impl FnMut(&Row<'_>) -> rusqlite::Result<T>,
    ) -> Result<Vec<T>, DatabaseError> {
        let mut s = self
            .conn
            .prepare_cached(sql)
            .map_err(DatabaseError::sql(table, "prepare select"))?;
        let rows = s
            .query_map(params, map)
            .map_err(DatabaseError::sql(table, "select"))?;
        rows.collect::<rusqlite::Result<Vec<T>>>()
            .map_err(DatabaseError::sql(table, "read rows"))
    }
}
