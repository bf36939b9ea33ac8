//! Ground-truth files of a simulated run, in the environment frame E.
//!
//! - `platform.tum`: the platform pose (`t x y z qx qy qz qw`, TUM RGB-D format, one line per
//!   sample, `t` in seconds on the host timeline, 100 Hz by default), z the LIDAR centre's
//!   height, the quaternion the yaw about z.
//! - `landmarks.csv`: `id,x,y,z,nx,ny,nz`, each marker's true centre and wall normal.
//! - `survey.csv`: `id,x,y,z`, the markers as a person with a tape would measure them: the true
//!   centre plus independent Gaussian errors per axis (default sigma 12 mm, seeded). This is
//!   what the fusion takes as landmark priors.

use std::io::{self, Write};

use super::rng::Rng;
use super::run_dir::HostTimeline;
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
}
