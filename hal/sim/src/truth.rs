//! Ground-truth files of a simulated run, in the environment frame E.
//!
//! - `platform.tum`: the platform pose (`t x y z qx qy qz qw`, TUM RGB-D format, one line per
//!   sample, `t` in seconds on the host timeline, 100 Hz by default), z the LIDAR centre's
//!   height, the quaternion the yaw about z.
//! - `landmarks.csv`: `id,x,y,z,nx,ny,nz`, each marker's true centre and wall normal.
//! - `survey.csv`: `id,x,y,z`, the markers as a person with a tape would measure them: the true
//!   centre plus independent Gaussian errors per axis (default sigma 12 mm, seeded). This is
//!   what the fusion takes as landmark priors.
//! - `camera_frames.csv`: [`CAMERA_FRAMES_HEADER`], each frame's sensors' true poses.
//! - camera poses as TUM (`t x y z qx qy qz qw`, [`CameraPose`]): the poses query photos were
//!   rendered from (`truthcart sim photos`' `truth.tum`, `truthcart sim query-poses`).
//!
//! Each file's writer and reader live here together, so the format is defined once.

use std::io::{self, Write};
use std::path::Path;

use super::rng::Rng;
use super::run::HostTimeline;
use super::trajectory::Trajectory;
use super::world::World;

/// Default rate of `platform.tum`, Hz.
pub const PLATFORM_RATE_HZ: f64 = 100.0;
/// Default tape error of the survey, metres (per axis, one sigma).
pub const SURVEY_SIGMA_M: f64 = 0.012;

/// Writes `platform.tum` for run times `[start_s, end_s]` every `1 / rate_hz` seconds.
pub fn write_platform_tum<W: Write>(
    out: &mut W,
    trajectory: &Trajectory,
    timeline: &HostTimeline,
    z_m: f64,
    (start_s, end_s): (f64, f64),
    rate_hz: f64,
) -> io::Result<()> {
    writeln!(
        out,
        "# t x y z qx qy qz qw (platform P in environment E; t: host seconds)"
    )?;
    let n = ((end_s - start_s) * rate_hz).floor().max(0.0) as u64;
    for i in 0..=n {
        let t = start_s + i as f64 / rate_hz;
        let p = trajectory.pose_at(t);
        let (s, c) = (p.yaw_rad / 2.0).sin_cos();
        writeln!(
            out,
            "{:.6} {:.6} {:.6} {:.6} 0 0 {:.9} {:.9}",
            timeline.host_s(t),
            p.x_m,
            p.y_m,
            z_m,
            s,
            c
        )?;
    }
    Ok(())
}

/// A rotation matrix (row-major) as a unit quaternion `[x, y, z, w]` with `w >= 0`
/// (Shepperd's method: the largest of the four candidates is the one to divide by).
pub fn quaternion_xyzw(r: &[[f64; 3]; 3]) -> [f64; 4] {
    let trace = r[0][0] + r[1][1] + r[2][2];
    let q = if trace > 0.0 {
        let s = (trace + 1.0).sqrt() * 2.0;
        [
            (r[2][1] - r[1][2]) / s,
            (r[0][2] - r[2][0]) / s,
            (r[1][0] - r[0][1]) / s,
            s / 4.0,
        ]
    } else if r[0][0] > r[1][1] && r[0][0] > r[2][2] {
        let s = (1.0 + r[0][0] - r[1][1] - r[2][2]).sqrt() * 2.0;
        [
            s / 4.0,
            (r[0][1] + r[1][0]) / s,
            (r[0][2] + r[2][0]) / s,
            (r[2][1] - r[1][2]) / s,
        ]
    } else if r[1][1] > r[2][2] {
        let s = (1.0 + r[1][1] - r[0][0] - r[2][2]).sqrt() * 2.0;
        [
            (r[0][1] + r[1][0]) / s,
            s / 4.0,
            (r[1][2] + r[2][1]) / s,
            (r[0][2] - r[2][0]) / s,
        ]
    } else {
        let s = (1.0 + r[2][2] - r[0][0] - r[1][1]).sqrt() * 2.0;
        [
            (r[0][2] + r[2][0]) / s,
            (r[1][2] + r[2][1]) / s,
            s / 4.0,
            (r[1][0] - r[0][1]) / s,
        ]
    };
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    let sign = if q[3] < 0.0 { -1.0 } else { 1.0 };
    q.map(|v| sign * v / n)
}

/// The rotation matrix (row-major) of a quaternion `[x, y, z, w]`, normalised first: the
/// inverse of [`quaternion_xyzw`]. `None` for a (near) zero or non-finite quaternion.
pub fn rotation_from_xyzw(q: [f64; 4]) -> Option<[[f64; 3]; 3]> {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if !(n.is_finite() && n > 1e-9) {
        return None;
    }
    let [x, y, z, w] = q.map(|v| v / n);
    Some([
        [
            1.0 - 2.0 * (y * y + z * z),
            2.0 * (x * y - z * w),
            2.0 * (x * z + y * w),
        ],
        [
            2.0 * (x * y + z * w),
            1.0 - 2.0 * (x * x + z * z),
            2.0 * (y * z - x * w),
        ],
        [
            2.0 * (x * z - y * w),
            2.0 * (y * z + x * w),
            1.0 - 2.0 * (x * x + y * y),
        ],
    ])
}

/// A camera's full pose in E at a time: a query photo's (`truthcart sim photos`), a
/// localized image's. Camera frame x right, y down, z forward (OpenCV).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraPose {
    /// Time or index of the pose (a TUM line's `t`), seconds.
    pub t_s: f64,
    /// Optical centre in E, metres.
    pub centre: [f64; 3],
    /// Rotation E-from-camera, row-major (its columns are the camera's axes in E).
    pub r_e_c: [[f64; 3]; 3],
}

impl CameraPose {
    /// The camera's optical axis (its z) in E.
    pub fn optical_axis(&self) -> [f64; 3] {
        [self.r_e_c[0][2], self.r_e_c[1][2], self.r_e_c[2][2]]
    }

    /// A point of E in the camera frame.
    pub fn to_camera(&self, p_e: [f64; 3]) -> [f64; 3] {
        let d = [0, 1, 2].map(|k| p_e[k] - self.centre[k]);
        // R_C_E = R_E_C^T.
        [0, 1, 2].map(|j| (0..3).map(|i| self.r_e_c[i][j] * d[i]).sum::<f64>())
    }
}

/// Writes camera poses as TUM lines (`t x y z qx qy qz qw`, the pose of the camera in E, camera
/// frame x right, y down, z forward) after a `#` header line.
pub fn write_camera_poses_tum<W: Write>(out: &mut W, poses: &[CameraPose]) -> io::Result<()> {
    writeln!(
        out,
        "# t x y z qx qy qz qw (camera in environment E; camera x right, y down, z forward)"
    )?;
    for p in poses {
        let q = quaternion_xyzw(&p.r_e_c);
        writeln!(
            out,
            "{} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}",
            p.t_s, p.centre[0], p.centre[1], p.centre[2], q[0], q[1], q[2], q[3]
        )?;
    }
    Ok(())
}

/// Reads camera poses from a TUM file (`t x y z qx qy qz qw` per line; `#` comments and blank
/// lines skipped), in file order. A line that is not eight finite numbers with a non-zero
/// quaternion, or a file without a pose, is an error naming the file and the line.
pub fn read_camera_poses_tum(path: &Path) -> Result<Vec<CameraPose>, TruthReadError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| TruthReadError::new(path, 0, e.to_string()))?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        let l = l.trim();
        if l.starts_with('#') || l.is_empty() {
            continue;
        }
        let fields: Vec<&str> = l.split_whitespace().collect();
        let v: Vec<f64> = fields
            .iter()
            .filter_map(|x| x.parse::<f64>().ok())
            .filter(|x| x.is_finite())
            .collect();
        if fields.len() != 8 || v.len() != 8 {
            return Err(TruthReadError::new(
                path,
                i + 1,
                format!("expected 8 numbers `t x y z qx qy qz qw`, found `{l}`"),
            ));
        }
        let r_e_c = rotation_from_xyzw([v[4], v[5], v[6], v[7]]).ok_or_else(|| {
            TruthReadError::new(path, i + 1, "the quaternion qx qy qz qw is zero")
        })?;
        out.push(CameraPose {
            t_s: v[0],
            centre: [v[1], v[2], v[3]],
            r_e_c,
        });
    }
    if out.is_empty() {
        return Err(TruthReadError::new(path, 0, "no pose in the file"));
    }
    Ok(out)
}

/// The header of `camera_frames.csv`: one row per frame and sensor, the sensor's true pose in
/// E at exposure (optical centre, and the rotation E-from-sensor with the sensor frame x
/// right, y down, z forward), times in host seconds.
pub const CAMERA_FRAMES_HEADER: &str =
    "frame,sequence,sensor,t_exposure,t_arrival,x,y,z,qx,qy,qz,qw";

/// Writes the rows of one frame of `camera_frames.csv`.
pub fn write_camera_frame_rows<W: Write>(
    out: &mut W,
    frame: u64,
    sequence: u32,
    t_exposure_host_s: f64,
    t_arrival_host_s: f64,
    sensor_poses: &[([[f64; 3]; 3], [f64; 3])],
) -> io::Result<()> {
    for (s, (r, c)) in sensor_poses.iter().enumerate() {
        let q = quaternion_xyzw(r);
        writeln!(
            out,
            "{frame},{sequence},s{s},{t_exposure_host_s:.6},{t_arrival_host_s:.6},{:.6},{:.6},{:.6},{:.9},{:.9},{:.9},{:.9}",
            c[0], c[1], c[2], q[0], q[1], q[2], q[3]
        )?;
    }
    Ok(())
}

/// Writes `landmarks.csv`: the markers' true centres and normals.
pub fn write_landmarks_csv<W: Write>(out: &mut W, world: &World) -> io::Result<()> {
    writeln!(out, "id,x,y,z,nx,ny,nz")?;
    for m in &world.markers {
        let c = world.marker_centre_m(m);
        writeln!(
            out,
            "{},{:.6},{:.6},{:.6},{:.6},{:.6},0",
            m.id, c[0], c[1], c[2], m.normal[0], m.normal[1]
        )?;
    }
    Ok(())
}

/// Writes `survey.csv`: the markers' centres with a seeded tape error of `sigma_m` per axis.
pub fn write_survey_csv<W: Write>(
    out: &mut W,
    world: &World,
    sigma_m: f64,
    seed: u64,
) -> io::Result<()> {
    let mut rng = Rng::new(seed);
    writeln!(out, "id,x,y,z")?;
    for m in &world.markers {
        let c = world.marker_centre_m(m);
        let e = [rng.normal(), rng.normal(), rng.normal()];
        writeln!(
            out,
            "{},{:.4},{:.4},{:.4}",
            m.id,
            c[0] + sigma_m * e[0],
            c[1] + sigma_m * e[1],
            c[2] + sigma_m * e[2]
        )?;
    }
    Ok(())
}

/// A truth file that could not be read: the file, the line (0 for the file as a whole) and
/// what is wrong.
#[derive(Debug, thiserror::Error)]
#[error("{path}:{line}: {message}")]
pub struct TruthReadError {
    /// The file.
    pub path: String,
    /// The line, from 1; 0 for the file as a whole.
    pub line: usize,
    /// What is wrong.
    pub message: String,
}

impl TruthReadError {
    fn new(path: &Path, line: usize, message: impl Into<String>) -> TruthReadError {
        TruthReadError {
            path: path.display().to_string(),
            line,
            message: message.into(),
        }
    }
}

/// One row of `camera_frames.csv`: a sensor's true pose at a frame's exposure.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraFrameRow {
    /// Frame number in the run.
    pub frame: u64,
    /// The frame's image-info sequence id.
    pub sequence: u32,
    /// Sensor index (s0..s5 as 0..5).
    pub sensor: usize,
    /// Exposure, host seconds.
    pub t_exposure_s: f64,
    /// Arrival at the host, host seconds.
    pub t_arrival_s: f64,
    /// Optical centre in E, metres.
    pub centre: [f64; 3],
    /// Rotation E-from-sensor as a unit quaternion `[x, y, z, w]`.
    pub rotation_xyzw: [f64; 4],
}

/// One row of `landmarks.csv`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LandmarkRow {
    /// Marker id.
    pub id: u32,
    /// True centre in E, metres.
    pub centre: [f64; 3],
    /// Wall normal in E.
    pub normal: [f64; 3],
}

/// One line of `platform.tum`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlatformSample {
    /// Host seconds.
    pub t_s: f64,
    /// Position in E, metres.
    pub position: [f64; 3],
    /// Heading (yaw about z), radians.
    pub yaw_rad: f64,
}

fn csv_rows(path: &Path) -> Result<Vec<(usize, Vec<String>)>, TruthReadError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| TruthReadError::new(path, 0, e.to_string()))?;
    Ok(text
        .lines()
        .enumerate()
        .skip(1)
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(i, l)| (i + 1, l.split(',').map(|s| s.trim().to_owned()).collect()))
        .collect())
}

fn csv_field<T: std::str::FromStr>(
    path: &Path,
    line: usize,
    fields: &[String],
    k: usize,
) -> Result<T, TruthReadError> {
    fields.get(k).and_then(|f| f.parse().ok()).ok_or_else(|| {
        TruthReadError::new(path, line, format!("field {} missing or malformed", k + 1))
    })
}

/// Reads `camera_frames.csv` ([`CAMERA_FRAMES_HEADER`]).
pub fn read_camera_frames(path: &Path) -> Result<Vec<CameraFrameRow>, TruthReadError> {
    let mut out = Vec::new();
    for (line, f) in csv_rows(path)? {
        let sensor: String = csv_field(path, line, &f, 2)?;
        let Some(sensor) = sensor
            .strip_prefix('s')
            .and_then(|s| s.parse::<usize>().ok())
        else {
            return Err(TruthReadError::new(
                path,
                line,
                format!("sensor `{sensor}` is not s0..s5"),
            ));
        };
        let v: Vec<f64> = (5..12)
            .map(|k| csv_field(path, line, &f, k))
            .collect::<Result<_, _>>()?;
        out.push(CameraFrameRow {
            frame: csv_field(path, line, &f, 0)?,
            sequence: csv_field(path, line, &f, 1)?,
            sensor,
            t_exposure_s: csv_field(path, line, &f, 3)?,
            t_arrival_s: csv_field(path, line, &f, 4)?,
            centre: [v[0], v[1], v[2]],
            rotation_xyzw: [v[3], v[4], v[5], v[6]],
        });
    }
    Ok(out)
}

/// Reads `landmarks.csv` (`id,x,y,z,nx,ny,nz`).
pub fn read_landmarks(path: &Path) -> Result<Vec<LandmarkRow>, TruthReadError> {
    let mut out = Vec::new();
    for (line, f) in csv_rows(path)? {
        let v: Vec<f64> = (1..7)
            .map(|k| csv_field(path, line, &f, k))
            .collect::<Result<_, _>>()?;
        out.push(LandmarkRow {
            id: csv_field(path, line, &f, 0)?,
            centre: [v[0], v[1], v[2]],
            normal: [v[3], v[4], v[5]],
        });
    }
    Ok(out)
}

/// Reads `platform.tum` (`t x y z qx qy qz qw`, the quaternion a yaw about z).
pub fn read_platform_tum(path: &Path) -> Result<Vec<PlatformSample>, TruthReadError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| TruthReadError::new(path, 0, e.to_string()))?;
    let mut out = Vec::new();
    for (i, l) in text.lines().enumerate() {
        if l.starts_with('#') || l.trim().is_empty() {
            continue;
        }
        let v: Vec<f64> = l
            .split_whitespace()
            .filter_map(|x| x.parse().ok())
            .collect();
        if v.len() != 8 {
            return Err(TruthReadError::new(path, i + 1, "expected 8 numbers"));
        }
        out.push(PlatformSample {
            t_s: v[0],
            position: [v[1], v[2], v[3]],
            yaw_rad: 2.0 * v[6].atan2(v[7]),
        });
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    #[test]
    fn quaternions_of_rotations_round_trip() {
        // Rotations about each axis by angles that exercise every branch of Shepperd's method.
        for (axis, angle) in [(2usize, 0.3f64), (0, 3.0), (1, 3.0), (2, 3.1), (0, -1.2)] {
            let (s, c) = angle.sin_cos();
            let mut r = [[0.0; 3]; 3];
            let (i, j) = ((axis + 1) % 3, (axis + 2) % 3);
            r[axis][axis] = 1.0;
            r[i][i] = c;
            r[j][j] = c;
            r[i][j] = -s;
            r[j][i] = s;
            let q = quaternion_xyzw(&r);
            let (hs, hc) = (angle / 2.0).sin_cos();
            let sign = if hc < 0.0 { -1.0 } else { 1.0 };
            let mut want = [0.0, 0.0, 0.0, sign * hc];
            want[axis] = sign * hs;
            for k in 0..4 {
                assert!(
                    (q[k] - want[k]).abs() < 1e-12,
                    "axis {axis} angle {angle}: {q:?} vs {want:?}"
                );
            }
        }
    }

    use super::super::trajectory::TrajectoryConfig;
    use super::*;

    #[test]
    fn files_have_their_headers_rates_and_errors() {
        let world = World::thesis_hallway();
        let t = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("trajectory");
        let mut tum = Vec::new();
        let timeline = HostTimeline::default();
        write_platform_tum(&mut tum, &t, &timeline, 0.934, (0.0, 2.0), 100.0).expect("tum");
        let tum = String::from_utf8(tum).expect("utf8");
        let lines: Vec<&str> = tum.lines().skip(1).collect();
        assert_eq!(lines.len(), 201);
        let first: Vec<f64> = lines[0]
            .split(' ')
            .map(|v| v.parse().expect("number"))
            .collect();
        assert_eq!(first.len(), 8);
        assert_eq!(&first[1..], &[0.0, 1.2, 0.934, 0.0, 0.0, 0.0, 1.0]);

        let mut survey = Vec::new();
        write_survey_csv(&mut survey, &world, SURVEY_SIGMA_M, 4).expect("survey");
        let survey = String::from_utf8(survey).expect("utf8");
        let mut sq = 0.0;
        let mut n = 0;
        for (line, m) in survey.lines().skip(1).zip(&world.markers) {
            let v: Vec<f64> = line
                .split(',')
                .map(|x| x.parse().expect("number"))
                .collect();
            let c = world.marker_centre_m(m);
            for k in 0..3 {
                sq += (v[k + 1] - c[k]).powi(2);
                n += 1;
            }
        }
        let rms = (sq / n as f64).sqrt();
        assert!((0.006..0.02).contains(&rms), "survey rms error {rms}");

        let mut landmarks = Vec::new();
        write_landmarks_csv(&mut landmarks, &world).expect("landmarks");
        let landmarks = String::from_utf8(landmarks).expect("utf8");
        assert!(landmarks.starts_with("id,x,y,z,nx,ny,nz\n1,3.000000,0.200000,0.934000,0"));
        assert_eq!(landmarks.lines().count(), 25);
    }

    #[test]
    fn camera_frames_and_platform_read_back_what_was_written() {
        let dir = tempfile::tempdir().expect("tempdir");
        let path = dir.path().join("camera_frames.csv");
        let mut out = Vec::new();
        writeln!(out, "{CAMERA_FRAMES_HEADER}").expect("header");
        let r = [[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]];
        write_camera_frame_rows(&mut out, 7, 42, 10.5, 10.52, &[(r, [1.0, 2.0, 3.0])])
            .expect("rows");
        std::fs::write(&path, out).expect("write");
        let rows = read_camera_frames(&path).expect("read");
        assert_eq!(rows.len(), 1);
        let row = rows[0];
        assert_eq!((row.frame, row.sequence, row.sensor), (7, 42, 0));
        assert_eq!((row.t_exposure_s, row.t_arrival_s), (10.5, 10.52));
        assert_eq!(row.centre, [1.0, 2.0, 3.0]);
        let q = quaternion_xyzw(&r);
        for (got, want) in row.rotation_xyzw.iter().zip(q) {
            assert!((got - want).abs() < 1e-9);
        }
        std::fs::write(&path, "frame,sequence,sensor\n1,2,c9,0\n").expect("write");
        let e = read_camera_frames(&path).expect_err("bad sensor");
        assert_eq!(e.line, 2, "{e}");
        let tum = dir.path().join("platform.tum");
        std::fs::write(
            &tum,
            "# t x y z qx qy qz qw\n1.5 1 2 0.934 0 0 0.5 0.8660254037844386\n",
        )
        .expect("write");
        let samples = read_platform_tum(&tum).expect("tum");
        assert!((samples[0].yaw_rad - std::f64::consts::FRAC_PI_3).abs() < 1e-9);
        assert_eq!(samples[0].position, [1.0, 2.0, 0.934]);
    }
}
