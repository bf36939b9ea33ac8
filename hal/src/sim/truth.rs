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
