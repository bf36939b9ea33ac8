//! Where query photos are taken from: seeded random hand-held poses along the cart's path,
//! the distribution the localization benchmark (issue 14) is scored on. A person walks the
//! hallway the cart drove and takes photos: anywhere within 0.6 m of the path, the phone 1.0 to
//! 1.9 m above the floor, looking within 60 degrees of the corridor's direction (either way),
//! tilted up or down by up to 15 degrees and held with a little roll. Poses a person could not
//! take are rejected: inside or within 0.3 m of a wall, or facing a wall closer than 0.5 m
//! (a photo of bare paint localizes nothing and is not what the benchmark asks).

use super::super::raycast::{RayCaster, Surface};
use super::super::rng::{mix64, Rng};
use super::super::truth::{CameraPose, PlatformSample};
use super::super::world::World;

/// The distribution of query poses.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct QueryPoseConfig {
    /// Largest horizontal distance from the cart's path, metres.
    pub max_offset_m: f64,
    /// Height of the optical centre above the floor, lowest and highest, metres.
    pub height_m: (f64, f64),
    /// Largest angle between the optical axis's heading and the path's direction (or its
    /// reverse), degrees.
    pub max_heading_deg: f64,
    /// Largest pitch up or down, degrees.
    pub max_pitch_deg: f64,
    /// Largest roll about the optical axis, degrees.
    pub max_roll_deg: f64,
    /// Smallest distance from the optical centre to any wall, metres.
    pub min_wall_clearance_m: f64,
    /// Smallest distance along the optical axis to the surface it looks at, metres.
    pub min_view_distance_m: f64,
}

impl Default for QueryPoseConfig {
    fn default() -> Self {
        QueryPoseConfig {
            max_offset_m: 0.6,
            height_m: (1.0, 1.9),
            max_heading_deg: 60.0,
            max_pitch_deg: 15.0,
            max_roll_deg: 5.0,
            min_wall_clearance_m: 0.3,
            min_view_distance_m: 0.5,
        }
    }
}

/// Why query poses could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum QueryPoseError {
    /// The path has no length (fewer than two distinct platform positions).
    #[error("the cart's path has no length: {samples} platform samples, {length_m:.3} m driven")]
    NoPath {
        /// Platform samples given.
        samples: usize,
        /// Length of the path, metres.
        length_m: f64,
    },
    /// The world leaves no room for the distribution (every draw rejected).
    #[error(
        "only {found} of {wanted} query poses found in {attempts} draws: the world leaves no \
         room within {max_offset_m} m of the path"
    )]
    NoRoom {
        /// Poses asked for.
        wanted: usize,
        /// Poses found.
        found: usize,
        /// Draws made.
        attempts: usize,
        /// The offset bound, metres.
        max_offset_m: f64,
    },
}

/// Draws `n` query poses from `config`'s distribution along the cart's `path` (the run's
/// `truth/platform.tum`) in `world`; the same inputs and `seed` give the same poses. Each
/// pose's `t_s` is its index.
pub fn query_poses(
    world: &World,
    path: &[PlatformSample],
    n: usize,
    seed: u64,
    config: &QueryPoseConfig,
) -> Result<Vec<CameraPose>, QueryPoseError> {
    let walk = PathWalk::new(path);
    if walk.length_m() <= 0.0 {
        return Err(QueryPoseError::NoPath {
            samples: path.len(),
            length_m: walk.length_m(),
        });
    }
    let caster = RayCaster::new(world);
    let mut rng = Rng::new(mix64(seed ^ 0x0017_E7E0_9A7E));
    let mut out = Vec::with_capacity(n);
    let max_attempts = 1000 * n.max(1);
    let mut attempts = 0;
    while out.len() < n && attempts < max_attempts {
        attempts += 1;
        let (on_path, direction) = walk.at(rng.uniform() * walk.length_m());
        // Uniform over the disc of radius max_offset_m.
        let r = config.max_offset_m * rng.uniform().sqrt();
        let a = std::f64::consts::TAU * rng.uniform();
        let xy = [on_path[0] + r * a.cos(), on_path[1] + r * a.sin()];
        let height = config.height_m.0 + (config.height_m.1 - config.height_m.0) * rng.uniform();
        let reverse = if rng.uniform() < 0.5 {
            0.0
        } else {
            std::f64::consts::PI
        };
        let heading = direction + reverse + signed(&mut rng, config.max_heading_deg).to_radians();
        let pitch = signed(&mut rng, config.max_pitch_deg).to_radians();
        let roll = signed(&mut rng, config.max_roll_deg).to_radians();
        let pose = CameraPose {
            t_s: out.len() as f64,
            centre: [xy[0], xy[1], world.floor_z_m + height],
            r_e_c: hand_held_rotation(heading, pitch, roll),
        };
        if takeable(&caster, on_path, &pose, config) {
            out.push(pose);
        }
    }
    if out.len() < n {
        return Err(QueryPoseError::NoRoom {
            wanted: n,
            found: out.len(),
            attempts,
            max_offset_m: config.max_offset_m,
        });
    }
    Ok(out)
}

/// Uniform in `-max..max`.
fn signed(rng: &mut Rng, max: f64) -> f64 {
    (2.0 * rng.uniform() - 1.0) * max
}

/// A camera's rotation E-from-camera (x right, y down, z forward) with its optical axis at
/// `heading_rad` (counter-clockwise from E's +x, in the plan), pitched up by `pitch_rad` and
/// rolled by `roll_rad` about the optical axis (positive: the image turns clockwise).
pub fn hand_held_rotation(heading_rad: f64, pitch_rad: f64, roll_rad: f64) -> [[f64; 3]; 3] {
    let (sh, ch) = heading_rad.sin_cos();
    let (sp, cp) = pitch_rad.sin_cos();
    let forward = [cp * ch, cp * sh, sp];
    // Level right of the heading (z up: right of +x is -y), and down = forward x right.
    let right0 = [sh, -ch, 0.0];
    let down0 = [
        forward[1] * right0[2] - forward[2] * right0[1],
        forward[2] * right0[0] - forward[0] * right0[2],
        forward[0] * right0[1] - forward[1] * right0[0],
    ];
    let (sr, cr) = roll_rad.sin_cos();
    let right = [0, 1, 2].map(|k| cr * right0[k] + sr * down0[k]);
    let down = [0, 1, 2].map(|k| -sr * right0[k] + cr * down0[k]);
    [0, 1, 2].map(|i| [right[i], down[i], forward[i]])
}

/// Whether a person could take the photo: the centre is on the path's side of every wall and
/// clear of them, and the camera does not face a wall at arm's length.
fn takeable(
    caster: &RayCaster,
    on_path: [f64; 2],
    pose: &CameraPose,
    config: &QueryPoseConfig,
) -> bool {
    let c = pose.centre;
    let (dx, dy) = (c[0] - on_path[0], c[1] - on_path[1]);
    let offset = dx.hypot(dy);
    // Through a wall from the path (into a room block, through a pillar).
    if offset > 1e-9
        && caster
            .first_segment_2d(on_path, [dx / offset, dy / offset], offset)
            .is_some()
    {
        return false;
    }
    if wall_distance_m(caster, c) < config.min_wall_clearance_m {
        return false;
    }
    match caster.cast(c, pose.optical_axis(), config.min_view_distance_m) {
        Some(hit) => !matches!(hit.surface, Surface::Wall { .. }),
        None => true,
    }
}

/// Horizontal distance from `p` to the nearest wall that reaches its height, metres.
fn wall_distance_m(caster: &RayCaster, p: [f64; 3]) -> f64 {
    caster
        .segments()
        .iter()
        .filter(|s| p[2] <= s.top_z_m)
        .map(|s| {
            let ee = s.e[0] * s.e[0] + s.e[1] * s.e[1];
            let u = (((p[0] - s.a[0]) * s.e[0] + (p[1] - s.a[1]) * s.e[1]) / ee).clamp(0.0, 1.0);
            (p[0] - s.a[0] - u * s.e[0]).hypot(p[1] - s.a[1] - u * s.e[1])
        })
        .fold(f64::INFINITY, f64::min)
}

/// The cart's path by distance driven: so that query poses are spread evenly along the
/// hallway, not piled up where the cart stood still.
struct PathWalk {
    /// Distinct positions (x, y) and the distance driven to each.
    points: Vec<([f64; 2], f64)>,
}

impl PathWalk {
    fn new(path: &[PlatformSample]) -> PathWalk {
        let mut points: Vec<([f64; 2], f64)> = Vec::new();
        for s in path {
            let p = [s.position[0], s.position[1]];
            match points.last() {
                Some((q, d)) => {
                    let step = (p[0] - q[0]).hypot(p[1] - q[1]);
                    // Below a millimetre is standing still (or turning in place).
                    if step > 1e-3 {
                        points.push((p, d + step));
                    }
                }
                None => points.push((p, 0.0)),
            }
        }
        PathWalk { points }
    }

    fn length_m(&self) -> f64 {
        self.points.last().map_or(0.0, |(_, d)| *d)
    }

    /// The point `s` metres along the path and the path's direction there (radians,
    /// counter-clockwise from +x), from the chord over about a metre so that the cart's
    /// small wiggles do not steer it.
    fn at(&self, s: f64) -> ([f64; 2], f64) {
        let i = self
            .points
            .partition_point(|(_, d)| *d < s)
            .clamp(1, self.points.len() - 1);
        let ((a, da), (b, db)) = (self.points[i - 1], self.points[i]);
        let f = if db > da { (s - da) / (db - da) } else { 0.0 };
        let p = [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])];
        let find = |d: f64| {
            let k = self
                .points
                .partition_point(|(_, x)| *x < d)
                .min(self.points.len() - 1);
            self.points[k].0
        };
        let (back, ahead) = (find(s - 0.5), find(s + 0.5));
        (p, (ahead[1] - back[1]).atan2(ahead[0] - back[0]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::trajectory::{Trajectory, TrajectoryConfig};

    fn path(world: &World) -> Vec<PlatformSample> {
        let t = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("trajectory");
        (0..(t.duration_s() * 10.0) as usize)
            .map(|i| {
                let p = t.pose_at(i as f64 / 10.0);
                PlatformSample {
                    t_s: i as f64 / 10.0,
                    position: [p.x_m, p.y_m, 0.934],
                    yaw_rad: p.yaw_rad,
                }
            })
            .collect()
    }

    fn distance_to_path(path: &[PlatformSample], p: [f64; 3]) -> f64 {
        path.windows(2)
            .map(|w| {
                crate::world::geometry::point_segment_distance(
                    [p[0], p[1]],
                    [w[0].position[0], w[0].position[1]],
                    [w[1].position[0], w[1].position[1]],
                )
            })
            .fold(f64::INFINITY, f64::min)
    }

    #[test]
    fn poses_follow_the_distribution_and_the_seed() {
        let world = World::thesis_hallway();
        let path = path(&world);
        let config = QueryPoseConfig::default();
        let poses = query_poses(&world, &path, 300, 7, &config).expect("poses");
        assert_eq!(poses.len(), 300);
        let caster = RayCaster::new(&world);
        let walk = PathWalk::new(&path);
        let mut reversed = 0;
        for (i, p) in poses.iter().enumerate() {
            assert_eq!(p.t_s, i as f64);
            assert!(distance_to_path(&path, p.centre) <= 0.6 + 1e-9, "{p:?}");
            assert!((1.0..=1.9).contains(&p.centre[2]), "{p:?}");
            assert!(wall_distance_m(&caster, p.centre) >= 0.3, "{p:?}");
            // An orthonormal right-handed rotation.
            let r = p.r_e_c;
            let col = |j: usize| [r[0][j], r[1][j], r[2][j]];
            let dot = |a: [f64; 3], b: [f64; 3]| a[0] * b[0] + a[1] * b[1] + a[2] * b[2];
            let (x, y, z) = (col(0), col(1), col(2));
            assert!((dot(x, x) - 1.0).abs() < 1e-9 && dot(x, y).abs() < 1e-9);
            let cross = [
                x[1] * y[2] - x[2] * y[1],
                x[2] * y[0] - x[0] * y[2],
                x[0] * y[1] - x[1] * y[0],
            ];
            assert!((dot(cross, z) - 1.0).abs() < 1e-9);
            // Pitch within 15 degrees, roll within 5: the right axis stays nearly level.
            let pitch = z[2].asin().to_degrees();
            assert!(pitch.abs() <= 15.0 + 1e-9, "pitch {pitch}");
            let roll = (x[2] / (1.0 - z[2] * z[2]).sqrt()).asin().to_degrees();
            assert!(roll.abs() <= 5.0 + 1e-6, "roll {roll}");
            // Heading within 60 degrees of the path's direction there, either way (checked
            // against the directions at every path point within reach, as the drawn point is
            // one of them).
            let heading = z[1].atan2(z[0]);
            let mut best = f64::INFINITY;
            let mut best_forward = true;
            for (q, s) in &walk.points {
                if (q[0] - p.centre[0]).hypot(q[1] - p.centre[1]) <= 0.6 + 1e-6 {
                    let (_, dir) = walk.at(*s);
                    let off = hal::frames::wrap_angle(heading - dir).abs();
                    let (off, forward) = if off <= std::f64::consts::FRAC_PI_2 {
                        (off, true)
                    } else {
                        (std::f64::consts::PI - off, false)
                    };
                    if off < best {
                        (best, best_forward) = (off, forward);
                    }
                }
            }
            assert!(
                best.to_degrees() <= 62.0,
                "{p:?}: {} deg",
                best.to_degrees()
            );
            if !best_forward {
                reversed += 1;
            }
            // Not facing a wall at arm's length.
            if let Some(hit) = caster.cast(p.centre, z, 0.5) {
                assert!(!matches!(hit.surface, Surface::Wall { .. }), "{p:?}");
            }
        }
        assert!(
            (100..200).contains(&reversed),
            "{reversed} of 300 look back along the path"
        );
        assert_eq!(
            query_poses(&world, &path, 300, 7, &config).expect("again"),
            poses
        );
        assert_ne!(
            query_poses(&world, &path, 300, 8, &config).expect("other"),
            poses
        );
    }

    #[test]
    fn heading_is_within_bound_of_the_local_path_direction() {
        let world = World::thesis_hallway();
        let path = path(&world);
        let walk = PathWalk::new(&path);
        // Along the first straight (x from 0 to 21 at y = 1.2) the path runs West (+x).
        let (p, dir) = walk.at(10.0);
        assert!((p[1] - 1.2).abs() < 0.05 && dir.abs() < 0.05, "{p:?} {dir}");
        let r = hand_held_rotation(dir + 0.3, 0.1, 0.0);
        let z = [r[0][2], r[1][2], r[2][2]];
        assert!((z[1].atan2(z[0]) - (dir + 0.3)).abs() < 1e-9);
        assert!((z[2] - 0.1f64.sin()).abs() < 1e-12);
        let e = query_poses(&world, &path[..1], 3, 1, &QueryPoseConfig::default()).unwrap_err();
        assert!(matches!(e, QueryPoseError::NoPath { .. }), "{e}");
    }
}
