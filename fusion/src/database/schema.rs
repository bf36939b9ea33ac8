//! The tables of `fusion.sqlite`, every column with its unit and frame, and the one function
//! that lays them out in a new file.
//!
//! # Frames and units
//!
//! - Environment E: the building's surveyed frame (x West, y South, z up, metres).
//! - Platform P: the cart (origin at the LIDAR centre, x forward, y left, z up); the smoother
//!   estimates it as a planar pose (x, y, theta) in E, so its z is 0 in E.
//! - Sensor S: one Ladybug3 sensor, OpenCV optical axes (x right, y down, z out of the lens),
//!   as `config::camera` defines it.
//! - Times are integer nanoseconds: `t_host_ns` on the host (LIDAR) timeline every recording
//!   shares, `t_camera_ns` on the camera's own clock.
//! - Rotations are unit quaternions `(qx, qy, qz, qw)`, Hamilton convention, rotating vectors of
//!   the child frame into the parent (`v_E = R_E_S * v_S`).
//! - Planar covariances are the smoother's marginals in Pose2 tangent coordinates
//!   `(x, y, theta)` (m², m·rad, rad²) of its chart `pose · Exp(xi)`, i.e. in the platform's
//!   own axes (GTSAM's convention), stored as the six entries of the symmetric 3x3 matrix:
//!   `cov_xx, cov_xy, cov_xt, cov_yy, cov_yt, cov_tt` (`t` = theta). NULL when the estimator
//!   gave none.
//!
//! # Tables
//!
//! - `run_meta(key, value)`: what the run was. Keys written by [`super::Database::create`]:
//!   `schema_version`, `run_id`, `started_utc` (RFC 3339), `software_version`, `config_toml`
//!   (the whole configuration the fusion ran with), `range_method` (`area_rat12` or `pnp`,
//!   as in `[markers] range_method`); any other key a tool adds with `set_meta`.
//! - `intrinsics(id, sensor, model, width, height, fx, fy, cx, cy, k1, k2, p1, p2, k3)`: one
//!   calibration of one sensor for the image size stored (`width`, `height`, pixels), pinhole
//!   `fx fy cx cy` in pixels with OpenCV's pixel-centre convention (the centre of the top-left
//!   pixel is (0, 0)), `model` = `opencv` (OpenCV's 5-coefficient plumb-bob distortion
//!   `k1 k2 p1 p2 k3`).
//! - `sensors(sensor, intrinsics_id, x, y, z, qx, qy, qz, qw)`: sensor `sensor` (0..5), its
//!   intrinsics, and its extrinsic `T_P_S`: optical centre `(x, y, z)` in P, metres, and
//!   rotation `R_P_S`.
//! - `frames(frame_id, sensor, t_host_ns, t_camera_ns, sequence, store_record)`: one row per
//!   sensor image of every camera frame. `frame_id` is the run's camera frame number;
//!   `t_camera_ns` the camera clock (NULL if the source has none); `sequence` the camera's
//!   frame counter (NULL if none). The image itself is *not* copied into the database:
//!   `store_record` is the index of the frame's record in the run directory's frame store
//!   (`camera/frames.tcf`, `hal::record::FrameStore::frame(store_record)`), whose payload
//!   holds all six sensors' JPEG planes; `fusion::camera::Decoder` cuts sensor `sensor` out.
//! - `frame_poses(frame_id, sensor, source, x, y, z, qx, qy, qz, qw, platform_x, platform_y,
//!   platform_theta, cov_*)`: the geo-tag. `(x, y, z, q*)` is the pose of the *sensor* in E
//!   (`T_E_S = T_E_P * T_P_S`, metres); `platform_*` the planar platform pose it came from
//!   (metres, radians); `cov_*` that platform pose's covariance. `source` is `online` (the
//!   incremental smoother while driving) or `final` (the batch pass after the run).
//! - `platform_poses(t_host_ns, source, x, y, theta, cov_*)`: the smoother's platform
//!   trajectory in E, one row per scan/keyframe pose (metres, radians).
//! - `landmarks(id, surveyed_x, surveyed_y, height_m, in_survey)`: one ArUco marker: its
//!   dictionary ID, its surveyed centre in E (metres, NULL when not surveyed), the height of its
//!   centre above the E origin (metres, NULL if unknown), and whether it was in the survey
//!   file (0 = seen but unknown, added as an unprimed landmark).
//! - `landmark_estimates(id, source, x, y, cov_xx, cov_xy, cov_yy)`: the smoother's estimate of
//!   a marker's centre in E (metres) and its 2x2 marginal covariance (m²).
//! - `keyframes(marker_id, pass, frame_id, sensor, t_host_ns, bearing_rad, range_m,
//!   range_method, area_px, pnp_range_m, centre_x, centre_y, corner0_x .. corner3_y)`: one
//!   marker measurement per pass (`pass` counts from 0): bearing in P (radians,
//!   counter-clockwise from x), range used by the factor (metres) and the method that gave it
//!   (`area_rat12` or `pnp`), the marker's pixel area (px²), the PnP range for comparison
//!   (NULL if PnP failed), the marker centre and the four corners in OpenCV's order (pixels
//!   of the rectified image).
//! - `gaps(kind, t_start_ns, t_end_ns, detail)`: a stretch the run lacks: `camera` (no frames),
//!   `lidar` (no scans) or `clock_jump` (a sensor clock jumped; start = end = where), with a
//!   sentence for people.

use rusqlite::Connection;

/// The version of the layout below, stored as `run_meta.schema_version`; readers refuse others.
pub const SCHEMA_VERSION: u32 = 1;

/// The key of the schema version in `run_meta`.
pub const SCHEMA_VERSION_KEY: &str = "schema_version";

const PLANAR_COVARIANCE: &str = "cov_xx REAL, cov_xy REAL, cov_xt REAL, \
     cov_yy REAL, cov_yt REAL, cov_tt REAL";

/// The statements that create every table of a new database.
pub fn ddl() -> String {
    format!(
        "CREATE TABLE run_meta (
             key TEXT PRIMARY KEY NOT NULL,
             value TEXT NOT NULL
         );
         CREATE TABLE intrinsics (
             id INTEGER PRIMARY KEY NOT NULL,
             sensor INTEGER NOT NULL,
             model TEXT NOT NULL CHECK (model IN ('opencv')),
             width INTEGER NOT NULL, height INTEGER NOT NULL,
             fx REAL NOT NULL, fy REAL NOT NULL, cx REAL NOT NULL, cy REAL NOT NULL,
             k1 REAL NOT NULL, k2 REAL NOT NULL, p1 REAL NOT NULL, p2 REAL NOT NULL,
             k3 REAL NOT NULL
         );
         CREATE TABLE sensors (
             sensor INTEGER PRIMARY KEY NOT NULL,
             intrinsics_id INTEGER NOT NULL REFERENCES intrinsics(id),
             x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
             qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL
         );
         CREATE TABLE frames (
             frame_id INTEGER NOT NULL,
             sensor INTEGER NOT NULL REFERENCES sensors(sensor),
             t_host_ns INTEGER NOT NULL,
             t_camera_ns INTEGER,
             sequence INTEGER,
             store_record INTEGER NOT NULL,
             PRIMARY KEY (frame_id, sensor)
         );
         CREATE INDEX frames_by_time ON frames(t_host_ns);
         CREATE TABLE frame_poses (
             frame_id INTEGER NOT NULL,
             sensor INTEGER NOT NULL,
             source TEXT NOT NULL CHECK (source IN ('online', 'final')),
             x REAL NOT NULL, y REAL NOT NULL, z REAL NOT NULL,
             qx REAL NOT NULL, qy REAL NOT NULL, qz REAL NOT NULL, qw REAL NOT NULL,
             platform_x REAL NOT NULL, platform_y REAL NOT NULL, platform_theta REAL NOT NULL,
             {PLANAR_COVARIANCE},
             PRIMARY KEY (frame_id, sensor, source),
             FOREIGN KEY (frame_id, sensor) REFERENCES frames(frame_id, sensor)
         );
         CREATE TABLE platform_poses (
             t_host_ns INTEGER NOT NULL,
             source TEXT NOT NULL CHECK (source IN ('online', 'final')),
             x REAL NOT NULL, y REAL NOT NULL, theta REAL NOT NULL,
             {PLANAR_COVARIANCE},
             PRIMARY KEY (t_host_ns, source)
         );
         CREATE TABLE landmarks (
             id INTEGER PRIMARY KEY NOT NULL,
             surveyed_x REAL, surveyed_y REAL,
             height_m REAL,
             in_survey INTEGER NOT NULL CHECK (in_survey IN (0, 1))
         );
         CREATE TABLE landmark_estimates (
             id INTEGER NOT NULL REFERENCES landmarks(id),
             source TEXT NOT NULL CHECK (source IN ('online', 'final')),
             x REAL NOT NULL, y REAL NOT NULL,
             cov_xx REAL, cov_xy REAL, cov_yy REAL,
             PRIMARY KEY (id, source)
         );
         CREATE TABLE keyframes (
             marker_id INTEGER NOT NULL REFERENCES landmarks(id),
             pass INTEGER NOT NULL,
             frame_id INTEGER NOT NULL,
             sensor INTEGER NOT NULL,
             t_host_ns INTEGER NOT NULL,
             bearing_rad REAL NOT NULL,
             range_m REAL NOT NULL,
             range_method TEXT NOT NULL CHECK (range_method IN ('area_rat12', 'pnp')),
             area_px REAL NOT NULL,
             pnp_range_m REAL,
             centre_x REAL NOT NULL, centre_y REAL NOT NULL,
             corner0_x REAL NOT NULL, corner0_y REAL NOT NULL,
             corner1_x REAL NOT NULL, corner1_y REAL NOT NULL,
             corner2_x REAL NOT NULL, corner2_y REAL NOT NULL,
             corner3_x REAL NOT NULL, corner3_y REAL NOT NULL,
             PRIMARY KEY (marker_id, pass),
             FOREIGN KEY (frame_id, sensor) REFERENCES frames(frame_id, sensor)
         );
         CREATE TABLE gaps (
             kind TEXT NOT NULL CHECK (kind IN ('camera', 'lidar', 'clock_jump')),
             t_start_ns INTEGER NOT NULL,
             t_end_ns INTEGER NOT NULL,
             detail TEXT NOT NULL
         );"
    )
}

/// Per-connection settings: WAL so a reader (export, a status tool) never blocks the fusion's
/// writes and a crash loses at most the open transaction; `synchronous = NORMAL` is durable
/// at every checkpoint in WAL mode and keeps the once-a-second batches cheap; foreign keys so
/// a pose can never name a frame that was not written.
pub fn configure(conn: &Connection, writable: bool) -> rusqlite::Result<()> {
    if writable {
        conn.pragma_update(None, "journal_mode", "WAL")?;
        conn.pragma_update(None, "synchronous", "NORMAL")?;
    }
    conn.pragma_update(None, "foreign_keys", "ON")?;
    conn.busy_timeout(std::time::Duration::from_secs(5))?;
    Ok(())
}
