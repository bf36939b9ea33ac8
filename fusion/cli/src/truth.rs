//! A fusion run against the simulator's ground truth (`truth/` of a simulated run
//! directory): geo-tag position and heading errors of every frame of every sensor, matched by
//! the camera's sequence id (which survives acquisition and replay untouched), for the
//! online tags, the final tags and the odometry alone; and landmark errors.

use std::collections::HashMap;
use std::path::Path;

use fusion::fuse::geotag::SensorPose;
use fusion::fuse::FusionRun;
use hal::record::TruthDir;
use nalgebra::{Quaternion, UnitQuaternion};
use serde::Serialize;
use sim::truth::{read_camera_frames, read_landmarks, read_platform_tum, TruthReadError};

/// One true sensor pose.
#[derive(Debug, Clone, Copy)]
struct TruePose {
    centre: [f64; 3],
    rotation: UnitQuaternion<f64>,
}

/// Position and heading RMSE of a set of tags.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq)]
pub struct TagErrors {
    /// Sensor images compared.
    pub n: usize,
    pub position_rmse_m: f64,
    pub position_max_m: f64,
    pub heading_rmse_deg: f64,
    pub heading_max_deg: f64,
}

/// The comparison.
#[derive(Debug, Clone, Default, Serialize)]
pub struct TruthReport {
    pub online: TagErrors,
    #[serde(rename = "final")]
    pub final_tags: TagErrors,
    pub odometry_only: TagErrors,
    /// Landmarks compared and their position RMSE, metres.
    pub landmarks: usize,
    pub landmark_rmse_m: f64,
    /// Frames of the run without a true pose (sequence not in the truth).
    pub unmatched_frames: usize,
}

/// Compares `run` with the truth in `truth_dir`.
pub fn compare(run: &FusionRun, truth: &TruthDir) -> Result<TruthReport, TruthReadError> {
    let frames: HashMap<(u32, usize), TruePose> = read_camera_frames(&truth.camera_frames_csv())?
        .into_iter()
        .map(|r| {
            let [x, y, z, w] = r.rotation_xyzw;
            let rotation = UnitQuaternion::from_quaternion(Quaternion::new(w, x, y, z));
            (
                (r.sequence, r.sensor),
                TruePose {
                    centre: r.centre,
                    rotation,
                },
            )
        })
        .collect();
    let landmarks: HashMap<u32, [f64; 2]> = read_landmarks(&truth.landmarks_csv())?
        .into_iter()
        .map(|l| (l.id, [l.centre[0], l.centre[1]]))
        .collect();
    let rig = run.rig();
    let mut acc = [Acc::default(), Acc::default(), Acc::default()];
    let mut unmatched = 0;
    for f in run.frames() {
        let Some(seq) = f.sequence else {
            unmatched += 1;
            continue;
        };
        let mut matched = false;
        for sensor in 0..rig.sensors.len() {
            let Some(truth) = frames.get(&(seq, sensor)) else {
                continue;
            };
            matched = true;
            let odometry = f.t_us.and_then(|t| run.graph().odometry_pose_at(t));
            for (a, platform) in acc.iter_mut().zip([
                f.online.map(|t| t.platform),
                f.final_tag.map(|t| t.platform),
                odometry,
            ]) {
                if let Some(p) = platform.and_then(|p| rig.sensor_pose(sensor, &p)) {
                    a.add(&p, truth);
                }
            }
        }
        if !matched {
            unmatched += 1;
        }
    }
    let mut sq = 0.0;
    let mut n = 0;
    for (id, xy) in &landmarks {
        if let Some(p) = run.graph().landmark(*id) {
            sq += (p.x - xy[0]).powi(2) + (p.y - xy[1]).powi(2);
            n += 1;
        }
    }
    let [online, final_tags, odometry_only] = acc.map(|a| a.errors());
    Ok(TruthReport {
        online,
        final_tags,
        odometry_only,
        landmarks: n,
        landmark_rmse_m: if n > 0 { (sq / n as f64).sqrt() } else { 0.0 },
        unmatched_frames: unmatched,
    })
}

/// Writes the simulator's true platform trajectory at the run's smoother poses, on the run's
/// own host timeline (TUM, `t x y z qx qy qz qw`), so evo can compare an export of the run's
/// database (`platform.tum`) with the truth: a replay re-stamps everything on arrival, so the
/// truth's times are mapped by a line fitted through the frames' (arrival here, arrival in
/// the simulation) pairs, matched by camera sequence id. Returns the poses written.
pub fn write_truth_tum(
    run: &FusionRun,
    truth: &TruthDir,
    path: &Path,
    platform_height_m: f64,
) -> Result<usize, TruthReadError> {
    let err = |message: String| TruthReadError {
        path: path.display().to_string(),
        line: 0,
        message,
    };
    let arrivals: HashMap<u32, f64> = read_camera_frames(&truth.camera_frames_csv())?
        .into_iter()
        .map(|r| (r.sequence, r.t_arrival_s))
        .collect();
    let pairs: Vec<(f64, f64)> = run
        .frames()
        .iter()
        .filter_map(|f| {
            let sim = arrivals.get(&f.sequence?)?;
            Some((f.t_host_ns as f64 * 1e-9, *sim))
        })
        .collect();
    if pairs.len() < 2 {
        return Err(err("fewer than two frames match the truth".to_owned()));
    }
    // Least squares sim = a + b * (host - host0), centred for precision.
    let (h0, s0) = pairs[0];
    let n = pairs.len() as f64;
    let (mut sx, mut sy, mut sxx, mut sxy) = (0.0, 0.0, 0.0, 0.0);
    for (h, s) in &pairs {
        let (x, y) = (h - h0, s - s0);
        sx += x;
        sy += y;
        sxx += x * x;
        sxy += x * y;
    }
    let b = (sxy - sx * sy / n) / (sxx - sx * sx / n);
    let a = (sy - b * sx) / n;
    let trajectory: Vec<(f64, [f64; 4])> = read_platform_tum(&truth.platform_tum())?
        .into_iter()
        .map(|p| {
            (
                p.t_s,
                [p.position[0], p.position[1], p.position[2], p.yaw_rad],
            )
        })
        .collect();
    let mut out = String::new();
    let mut written = 0;
    for p in run.poses() {
        let host_s = p.t_host_ns as f64 * 1e-9;
        let sim_s = s0 + a + b * (host_s - h0);
        let Some([x, y, _z, yaw]) = interpolate_tum(&trajectory, sim_s) else {
            continue;
        };
        let (sz, cz) = (yaw / 2.0).sin_cos();
        out.push_str(&format!(
            "{}.{:09} {x:.9} {y:.9} {platform_height_m:.9} 0 0 {sz:.12} {cz:.12}\n",
            p.t_host_ns / 1_000_000_000,
            p.t_host_ns % 1_000_000_000
        ));
        written += 1;
    }
    std::fs::write(path, out).map_err(|e| err(e.to_string()))?;
    Ok(written)
}

fn interpolate_tum(t: &[(f64, [f64; 4])], at: f64) -> Option<[f64; 4]> {
    let i = t.partition_point(|(ti, _)| *ti < at);
    if i == 0 || i >= t.len() {
        return None;
    }
    let ((ta, a), (tb, b)) = (t[i - 1], t[i]);
    let f = (at - ta) / (tb - ta);
    let dyaw = (b[3] - a[3] + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
        - std::f64::consts::PI;
    Some([
        a[0] + f * (b[0] - a[0]),
        a[1] + f * (b[1] - a[1]),
        a[2] + f * (b[2] - a[2]),
        a[3] + f * dyaw,
    ])
}

#[derive(Debug, Default, Clone, Copy)]
struct Acc {
    n: usize,
    sq_pos: f64,
    max_pos: f64,
    sq_head: f64,
    max_head: f64,
}

impl Acc {
    fn add(&mut self, est: &SensorPose, truth: &TruePose) {
        let d = (0..3)
            .map(|i| (est.centre[i] - truth.centre[i]).powi(2))
            .sum::<f64>()
            .sqrt();
        let h = est.rotation.angle_to(&truth.rotation).to_degrees();
        self.n += 1;
        self.sq_pos += d * d;
        self.max_pos = self.max_pos.max(d);
        self.sq_head += h * h;
        self.max_head = self.max_head.max(h);
    }

    fn errors(&self) -> TagErrors {
        if self.n == 0 {
            return TagErrors::default();
        }
        let n = self.n as f64;
        TagErrors {
            n: self.n,
            position_rmse_m: (self.sq_pos / n).sqrt(),
            position_max_m: self.max_pos,
            heading_rmse_deg: (self.sq_head / n).sqrt(),
            heading_max_deg: self.max_head,
        }
    }
}
