//! Registration of a deskewed, downsampled scan against the local map: Gauss-Newton on
//! SE(3) with a point-to-plane metric, a Geman-McClure kernel and a correspondence gate, and
//! an explicit treatment of the directions the scene does not constrain.
//!
//! **Metric.** A source point whose nearest map point lies in a planar voxel contributes
//! `n . (T p - c)` (one row); otherwise `T p - q` (three rows). Point-to-plane is what keeps
//! corridors honest: the floor, the ceiling and the side walls contribute nothing along the
//! corridor axis (their normals are orthogonal to it), instead of pulling the estimate
//! toward "no motion" the way point-to-point ICP does when the same floor rings come back
//! scan after scan.
//!
//! **Degeneracy.** What remains to fix the motion along a corridor is the far geometry (end
//! walls, door recesses, alcoves), sometimes only a handful of points. The Gauss-Newton
//! Hessian says so: its eigen-decomposition, with rotations scaled by a lever arm so that
//! all six coordinates are metres, gives per direction the information in units of "points
//! fully aligned with it". A direction with less than `min_direction_information` is
//! degenerate: the update is projected onto the well-constrained eigenvectors ("solution
//! remapping", Zhang, Kaess and Singh, ICRA 2016), so along the degenerate direction the
//! estimate stays at the constant-velocity prediction instead of sliding wherever noise
//! pushes it, and the scan is reported as degenerate.

use nalgebra::{Isometry3, Matrix6, Point3, Translation3, UnitQuaternion, Vector3, Vector6};

use super::map::VoxelMap;

/// Registration settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RegistrationConfig {
    /// Gauss-Newton iterations at most.
    pub max_iterations: usize,
    /// Stop when the update is smaller than this (metres and radians, as one norm).
    pub convergence: f64,
    /// Lever arm that converts a rotation into metres for the eigen-analysis, metres: a
    /// rotation of 1 mrad counts as the displacement of a point this far away. 1 m: the
    /// cart's own scale (a corridor's half width); longer levers make roll and pitch in a
    /// 2 m corridor look degenerate when the floor and walls pin them well.
    pub rotation_lever_m: f64,
    /// Directions with less information than this many fully aligned points are degenerate.
    pub min_direction_information: f64,
    /// Use point-to-point residuals where the map voxel is not planar (edges, corners,
    /// clutter). Off by default: in a corridor the non-planar voxels are mostly the
    /// floor-wall and wall-ceiling edges, which run along the corridor, and their sampled
    /// points pull the estimate toward zero motion along it exactly as plain ICP does.
    pub point_to_point_fallback: bool,
}

impl Default for RegistrationConfig {
    fn default() -> Self {
        RegistrationConfig {
            max_iterations: 50,
            convergence: 1e-4,
            rotation_lever_m: 1.0,
            min_direction_information: 10.0,
            point_to_point_fallback: false,
        }
    }
}

/// How well a registration constrained each direction of the motion.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Degeneracy {
    /// Eigenvalues of the scaled Gauss-Newton Hessian, ascending: per direction, the
    /// information in units of points fully aligned with it.
    pub eigenvalues: [f64; 6],
    /// The eigenvector of the smallest eigenvalue, `[x, y, z, L*roll, L*pitch, L*yaw]`
    /// (sensor frame, rotations times the lever arm).
    pub weakest_direction: [f64; 6],
    /// Directions below the information threshold, held at the motion prior.
    pub degenerate_directions: u8,
    /// A degenerate direction lies mostly (> 50% of its squared norm) in the cart's plane
    /// (x, y, yaw): the 2D motion itself is partly the prior's. A degenerate height, roll or
    /// pitch alone does not affect the reported planar motion.
    pub planar_degenerate: bool,
}

impl Degeneracy {
    /// True when at least one direction was held at the prior.
    pub fn is_degenerate(&self) -> bool {
        self.degenerate_directions > 0
    }

    /// Smallest over largest eigenvalue (0 for an empty registration).
    pub fn condition_ratio(&self) -> f64 {
        if self.eigenvalues[5] > 0.0 {
            self.eigenvalues[0] / self.eigenvalues[5]
        } else {
            0.0
        }
    }
}

/// The outcome of registering one scan.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Registration {
    /// Sensor pose in the map (world) frame.
    pub pose: Isometry3<f64>,
    /// Gauss-Newton Hessian `sum w J^T J` at the solution, for a right (sensor-frame)
    /// perturbation `T exp([rho; omega])`; divided by `residual_variance` it is the
    /// information.
    pub hessian: Matrix6<f64>,
    /// Weighted residual variance `sum w r^2 / (sum w - 6)`, m^2.
    pub residual_variance: f64,
    /// Source points with a correspondence inside the gate, in the last iteration.
    pub correspondences: usize,
    /// How many of them used the point-to-plane metric.
    pub planar_correspondences: usize,
    /// Gauss-Newton iterations run.
    pub iterations: usize,
    /// Per-direction information and the degeneracy flag, from the last iteration.
    pub degeneracy: Degeneracy,
}

/// Geman-McClure weight of a squared residual, for a kernel of scale `c` metres.
#[inline]
fn geman_mcclure(r2: f64, c2: f64) -> f64 {
    let d = 1.0 + r2 / c2;
    1.0 / (d * d)
}

/// The Jacobian row of `a . (T exp(dx) p)` for a right perturbation `dx = [rho; omega]`,
/// with `a` and `p` in the sensor frame: `a^T [I, -[p]x] = [a, p x a]`.
#[inline]
fn row(p: &Vector3<f64>, a: &Vector3<f64>) -> Vector6<f64> {
    let m = p.cross(a);
    Vector6::new(a.x, a.y, a.z, m.x, m.y, m.z)
}

/// Registers `source` (sensor frame) against `map`, starting at `initial`.
///
/// Correspondences farther than `max_correspondence_m` are rejected; `kernel_scale_m` is the
/// Geman-McClure scale. Both come from the adaptive threshold
/// ([`super::threshold::AdaptiveThreshold`]).
pub fn register_frame(
    source: &[Point3<f64>],
    map: &VoxelMap,
    initial: Isometry3<f64>,
    max_correspondence_m: f64,
    kernel_scale_m: f64,
    config: &RegistrationConfig,
) -> Registration {
    let gate2 = max_correspondence_m * max_correspondence_m;
    let c2 = kernel_scale_m * kernel_scale_m;
    let lever = config.rotation_lever_m;
    let scale = Vector6::new(1.0, 1.0, 1.0, 1.0 / lever, 1.0 / lever, 1.0 / lever);
    let mut pose = initial;
    let mut result = Registration {
        pose,
        hessian: Matrix6::zeros(),
        residual_variance: 0.0,
        correspondences: 0,
        planar_correspondences: 0,
        iterations: 0,
        degeneracy: Degeneracy::default(),
    };
    for iteration in 0..config.max_iterations {
        let mut h = Matrix6::<f64>::zeros();
        let mut g = Vector6::<f64>::zeros();
        let mut wr2 = 0.0;
        let mut wsum = 0.0;
        let mut matched = 0;
        let mut planar = 0;
        // Residuals are formed in the world and rotated into the sensor frame, where the
        // Jacobians are plain and the eigen-directions mean "forward", "left", "yaw".
        let rt = pose.rotation.inverse();
        for p in source {
            let pw = pose * p;
            let Some(nb) = map.nearest(&pw) else {
                continue;
            };
            if nb.distance2 > gate2 {
                continue;
            }
            matched += 1;
            match nb.plane {
                Some(plane) => {
                    planar += 1;
                    let r = plane.normal.dot(&(pw - plane.centroid));
                    let j = row(&p.coords, &(rt * plane.normal));
                    let w = geman_mcclure(r * r, c2);
                    h += (j * j.transpose()) * w;
                    g += j * (w * r);
                    wr2 += w * r * r;
                    wsum += w;
                }
                None if config.point_to_point_fallback => {
                    let r = rt * (pw - nb.point);
                    let w = geman_mcclure(r.norm_squared(), c2);
                    for (axis, ri) in r.iter().enumerate() {
                        let j = row(&p.coords, &Vector3::ith(axis, 1.0));
                        h += (j * j.transpose()) * w;
                        g += j * (w * ri);
                    }
                    wr2 += w * r.norm_squared();
                    wsum += 3.0 * w;
                }
                None => matched -= 1,
            }
        }
        // Solve H dx = -g in coordinates where all six are metres, keeping only the
        // eigen-directions the scene constrains.
        let hs = Matrix6::from_diagonal(&scale) * h * Matrix6::from_diagonal(&scale);
        let gs = g.component_mul(&scale);
        let eig = hs.symmetric_eigen();
        let mut order = [0usize, 1, 2, 3, 4, 5];
        order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
        let mut dxs = Vector6::zeros();
        let mut degenerate = 0u8;
        let mut planar_degenerate = false;
        for &i in &order {
            let lambda = eig.eigenvalues[i];
            if lambda < config.min_direction_information {
                degenerate += 1;
                let v = eig.eigenvectors.column(i);
                planar_degenerate |= v[0] * v[0] + v[1] * v[1] + v[5] * v[5] > 0.5;
                continue;
            }
            let v = eig.eigenvectors.column(i);
            dxs -= v * (v.dot(&gs) / lambda);
        }
        let dx = dxs.component_mul(&scale);
        let mut eigenvalues = [0.0; 6];
        for (k, &i) in order.iter().enumerate() {
            eigenvalues[k] = eig.eigenvalues[i].max(0.0);
        }
        let weakest = eig.eigenvectors.column(order[0]);
        let mut weakest_direction = [0.0; 6];
        for (k, w) in weakest_direction.iter_mut().enumerate() {
            *w = weakest[k];
        }
        let rho = Vector3::new(dx[0], dx[1], dx[2]);
        let omega = Vector3::new(dx[3], dx[4], dx[5]);
        pose *= Isometry3::from_parts(
            Translation3::from(rho),
            UnitQuaternion::from_scaled_axis(omega),
        );
        result = Registration {
            pose,
            hessian: h,
            residual_variance: if wsum > 6.0 { wr2 / (wsum - 6.0) } else { 0.0 },
            correspondences: matched,
            planar_correspondences: planar,
            iterations: iteration + 1,
            degeneracy: Degeneracy {
                eigenvalues,
                weakest_direction,
                degenerate_directions: degenerate,
                planar_degenerate,
            },
        };
        if dx.norm() < config.convergence {
            break;
        }
    }
    result
}

/// How well `source` at `pose` fits the map: the sum over source points of the
/// Geman-McClure weight of their point-to-plane residual at scale `kernel_scale_m` (0 for a
/// point without a planar correspondence). Comparable between poses of the same scan: the
/// "inlier mass" that picks the best of several initial guesses.
pub fn fit_score(
    source: &[Point3<f64>],
    map: &VoxelMap,
    pose: &Isometry3<f64>,
    kernel_scale_m: f64,
) -> f64 {
    let c2 = kernel_scale_m * kernel_scale_m;
    source
        .iter()
        .filter_map(|p| {
            let pw = pose * p;
            let nb = map.nearest(&pw)?;
            let plane = nb.plane?;
            let r = plane.normal.dot(&(pw - plane.centroid));
            Some(geman_mcclure(r * r, c2))
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A closed box room, 10 x 6 x 3 m, sampled on a 5 cm grid.
    fn room() -> Vec<Point3<f64>> {
        let mut pts = Vec::new();
        let step = 0.05;
        let (lx, ly, lz) = (10.0, 6.0, 3.0);
        let n = |l: f64| (l / step) as usize;
        for i in 0..=n(lx) {
            for j in 0..=n(ly) {
                let (x, y) = (i as f64 * step - 5.0, j as f64 * step - 3.0);
                pts.push(Point3::new(x, y, -1.0));
                pts.push(Point3::new(x, y, lz - 1.0));
            }
            for k in 0..=n(lz) {
                let (x, z) = (i as f64 * step - 5.0, k as f64 * step - 1.0);
                pts.push(Point3::new(x, -3.0, z));
                pts.push(Point3::new(x, 3.0, z));
            }
        }
        for j in 0..=n(ly) {
            for k in 0..=n(lz) {
                let (y, z) = (j as f64 * step - 3.0, k as f64 * step - 1.0);
                pts.push(Point3::new(-5.0, y, z));
                pts.push(Point3::new(5.0, y, z));
            }
        }
        pts
    }

    fn map_of(points: &[Point3<f64>]) -> VoxelMap {
        let mut map = VoxelMap::new(0.5, 20);
        map.add_points(&super::super::voxel::voxel_downsample(points, 0.1));
        map
    }

    #[test]
    fn a_room_is_registered_and_well_constrained() {
        let world = room();
        let map = map_of(&world);
        let truth = Isometry3::new(Vector3::new(0.2, -0.1, 0.03), Vector3::new(0.0, 0.01, 0.05));
        let source: Vec<Point3<f64>> = super::super::voxel::voxel_downsample(&world, 0.3)
            .iter()
            .map(|p| truth.inverse() * p)
            .collect();
        let reg = register_frame(
            &source,
            &map,
            Isometry3::identity(),
            1.0,
            0.3,
            &RegistrationConfig::default(),
        );
        let err = truth.inverse() * reg.pose;
        assert!(err.translation.vector.norm() < 5e-3, "{err}");
        assert!(
            err.rotation.angle() < 1e-3,
            "{err} after {} iterations",
            reg.iterations
        );
        assert!(!reg.degeneracy.is_degenerate(), "{:?}", reg.degeneracy);
    }

    #[test]
    fn an_endless_corridor_is_degenerate_along_its_axis_and_held_at_the_prior() {
        // Floor, ceiling and two walls, no end walls: nothing constrains x.
        let mut world = Vec::new();
        for i in 0..400 {
            let x = i as f64 * 0.05 - 10.0;
            for j in 0..40 {
                let y = j as f64 * 0.05 - 1.0;
                world.push(Point3::new(x, y, -1.0));
                world.push(Point3::new(x, y, 1.7));
            }
            for k in 0..54 {
                let z = k as f64 * 0.05 - 1.0;
                world.push(Point3::new(x, -1.0, z));
                world.push(Point3::new(x, 1.0, z));
            }
        }
        let map = map_of(&world);
        let truth = Isometry3::new(Vector3::new(0.3, 0.05, 0.0), Vector3::zeros());
        let source: Vec<Point3<f64>> = super::super::voxel::voxel_downsample(&world, 0.3)
            .iter()
            .filter(|p| p.x.abs() < 8.0)
            .map(|p| truth.inverse() * p)
            .collect();
        let prior = Isometry3::new(Vector3::new(0.25, 0.0, 0.0), Vector3::zeros());
        let reg = register_frame(
            &source,
            &map,
            prior,
            1.0,
            0.3,
            &RegistrationConfig {
                convergence: 1e-7,
                max_iterations: 200,
                ..RegistrationConfig::default()
            },
        );
        assert_eq!(
            reg.degeneracy.degenerate_directions, 1,
            "{:?}",
            reg.degeneracy
        );
        assert!(reg.degeneracy.weakest_direction[0].abs() > 0.99);
        assert!(reg.degeneracy.planar_degenerate);
        // x stays at the prior's 0.25; y is recovered from the walls.
        assert!((reg.pose.translation.x - 0.25).abs() < 2e-3, "{}", reg.pose);
        assert!((reg.pose.translation.y - 0.05).abs() < 5e-3, "{}", reg.pose);
    }
}
