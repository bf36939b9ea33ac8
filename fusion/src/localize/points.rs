//! Metric 3D points of a database image's keypoints, from the LIDAR map.
//!
//! The map is projected into the (rectified, pinhole) image at its final pose. Occlusion is a
//! z-buffer: each map point is splatted as a square about one voxel wide at its depth, the
//! nearest depth wins, and a map point counts as *visible* only where it is (within a
//! tolerance) the nearest surface at its own pixel; points behind a wall project into the
//! image too, but lie behind the splats of the wall.
//!
//! A keypoint's point is the intersection of its ray with the plane fitted (least squares,
//! in the camera frame) to the nearest visible map points around it. The plane, rather than
//! the nearest point, gives sub-voxel depth on the walls and floors where most keypoints lie;
//! its residuals are the reliability test: neighbours that straddle a depth discontinuity (a
//! door frame's edge in front of the corridor behind it) or a corner do not fit one plane,
//! and such a keypoint keeps no point. So do keypoints with too few visible neighbours near
//! them (the ceiling and the upper walls, which the HDL-64E's +2 deg upper field of view
//! sees only from far away), and rays that graze the plane.

use nalgebra::{Isometry3, Matrix3, Point3, SymmetricEigen, Vector3};

use super::features::Keypoint;
use super::lidar_map::{LidarMap, CELL_M};

/// How keypoints get their depth.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DepthOptions {
    /// Map points nearer than this to the camera are ignored, metres.
    pub min_depth_m: f64,
    /// Map points farther than this are ignored, metres.
    pub max_depth_m: f64,
    /// Visible map points the plane is fitted to.
    pub neighbours: usize,
    /// Neighbours farther than this from the keypoint in the image are not used, pixels.
    pub max_radius_px: f64,
    /// A map point is visible when its depth is within this fraction of the z-buffer's.
    pub visible_tolerance: f64,
    /// RMS distance of the neighbours from their plane above which the keypoint is
    /// rejected (a discontinuity, a corner), metres; the LIDAR's 15 mm range noise is
    /// averaged in the voxels, so a wall fits to a few millimetres.
    pub max_plane_rms_m: f64,
    /// The ray must meet the plane at least this steeply: |cos| of the angle between ray
    /// and normal.
    pub min_incidence_cos: f64,
}

impl Default for DepthOptions {
    fn default() -> Self {
        DepthOptions {
            min_depth_m: 0.3,
            max_depth_m: 30.0,
            neighbours: 10,
            max_radius_px: 12.0,
            visible_tolerance: 0.03,
            max_plane_rms_m: 0.012,
            min_incidence_cos: 0.12,
        }
    }
}

/// A database image's geometry: its pose and pinhole camera.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageGeometry {
    /// `T_E_S`: the sensor's pose in E (x right, y down, z forward).
    pub e_from_camera: Isometry3<f64>,
    /// The rectified image's camera matrix.
    pub camera_matrix: [[f64; 3]; 3],
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
}

/// A map point projected into the image.
#[derive(Debug, Clone, Copy)]
struct Projected {
    u: f32,
    v: f32,
    /// The point in the camera frame, metres.
    p: [f32; 3],
}

/// Side of the bucket grid cells, pixels.
const CELL_PX: f64 = 8.0;

/// The 3D point in E of each keypoint, `None` where the map gives no reliable depth.
pub fn keypoint_points(
    map: &LidarMap,
    image: &ImageGeometry,
    keypoints: &[Keypoint],
    options: &DepthOptions,
) -> Vec<Option<[f64; 3]>> {
    let (w, h) = (image.width as usize, image.height as usize);
    if keypoints.is_empty() || w == 0 || h == 0 || map.points.is_empty() {
        return vec![None; keypoints.len()];
    }
    let k = image.camera_matrix;
    let (fx, fy, cx, cy) = (k[0][0], k[1][1], k[0][2], k[1][2]);
    let camera_from_e = image.e_from_camera.inverse();
    let r = camera_from_e.rotation.to_rotation_matrix().into_inner();
    let t = camera_from_e.translation.vector;
    let rf: [f32; 9] = std::array::from_fn(|i| r[(i / 3, i % 3)] as f32);
    let tf = [t.x as f32, t.y as f32, t.z as f32];
    let (zmin, zmax) = (options.min_depth_m as f32, options.max_depth_m as f32);
    let (fxf, fyf, cxf, cyf) = (fx as f32, fy as f32, cx as f32, cy as f32);
    let (wf, hf) = (w as f32, h as f32);

    // Project, and splat into the z-buffer.
    let mut projected = Vec::new();
    let mut zbuf = vec![f32::INFINITY; w * h];
    let splat = 0.75 * fx.max(fy) as f32 * map.voxel_m as f32;
    // Only the floor-plan cells that can be in view: near enough, and not wholly behind the
    // camera (a cell's points lie within half its diagonal plus the storey's height of its
    // centre at the camera's height).
    let centre = image.e_from_camera.translation.vector;
    let axis = image.e_from_camera.rotation * Vector3::z();
    let half_diagonal = CELL_M * std::f64::consts::FRAC_1_SQRT_2;
    let behind = half_diagonal + 3.0 * axis.z.abs();
    let reach = options.max_depth_m + half_diagonal;
    let cells = map.cells.iter().filter(|((i, j), _)| {
        let c = Vector3::new(
            (f64::from(*i) + 0.5) * CELL_M,
            (f64::from(*j) + 0.5) * CELL_M,
            centre.z,
        );
        let d = c - centre;
        d.x.hypot(d.y) <= reach && d.dot(&axis) >= -behind
    });
    for mp in cells.flat_map(|(_, r)| &map.points[r.clone()]) {
        let [x, y, z] = mp.position;
        let pz = rf[6] * x + rf[7] * y + rf[8] * z + tf[2];
        if !(zmin..=zmax).contains(&pz) {
            continue;
        }
        let px = rf[0] * x + rf[1] * y + rf[2] * z + tf[0];
        let py = rf[3] * x + rf[4] * y + rf[5] * z + tf[1];
        let u = fxf * px / pz + cxf;
        let v = fyf * py / pz + cyf;
        if !(u > -0.5 && v > -0.5 && u < wf - 0.5 && v < hf - 0.5) {
            continue;
        }
        projected.push(Projected {
            u,
            v,
            p: [px, py, pz],
        });
        let half = (splat / pz).round().clamp(0.0, 16.0) as i64;
        let (ui, vi) = (u.round() as i64, v.round() as i64);
        for yy in (vi - half).max(0)..=(vi + half).min(h as i64 - 1) {
            let row = yy as usize * w;
            for xx in (ui - half).max(0)..=(ui + half).min(w as i64 - 1) {
                let cell = &mut zbuf[row + xx as usize];
                if pz < *cell {
                    *cell = pz;
                }
            }
        }
    }
    // Only the points at the front of their own pixel, bucketed by image cell.
    let tol = 1.0 + options.visible_tolerance as f32;
    projected.retain(|p| {
        let i = p.v.round() as usize * w + p.u.round() as usize;
        p.p[2] <= zbuf[i] * tol
    });
    let (gw, gh) = (
        (w as f64 / CELL_PX).ceil() as usize,
        (h as f64 / CELL_PX).ceil() as usize,
    );
    let cell_of = |u: f32, v: f32| {
        let cx = ((u.max(0.0) as f64) / CELL_PX) as usize;
        let cy = ((v.max(0.0) as f64) / CELL_PX) as usize;
        cy.min(gh - 1) * gw + cx.min(gw - 1)
    };
    let mut starts = vec![0usize; gw * gh + 1];
    for p in &projected {
        starts[cell_of(p.u, p.v) + 1] += 1;
    }
    for i in 0..gw * gh {
        starts[i + 1] += starts[i];
    }
    let mut fill = starts.clone();
    let mut order = vec![0usize; projected.len()];
    for (i, p) in projected.iter().enumerate() {
        let c = cell_of(p.u, p.v);
        order[fill[c]] = i;
        fill[c] += 1;
    }

    let reach = (options.max_radius_px / CELL_PX).ceil() as i64;
    let r2max = (options.max_radius_px * options.max_radius_px) as f32;
    let mut near: Vec<(f32, usize)> = Vec::new();
    keypoints
        .iter()
        .map(|kp| {
            near.clear();
            let (ccx, ccy) = (
                (kp.x.max(0.0) as f64 / CELL_PX) as i64,
                (kp.y.max(0.0) as f64 / CELL_PX) as i64,
            );
            for gy in (ccy - reach).max(0)..=(ccy + reach).min(gh as i64 - 1) {
                for gx in (ccx - reach).max(0)..=(ccx + reach).min(gw as i64 - 1) {
                    let c = gy as usize * gw + gx as usize;
                    for &i in &order[starts[c]..starts[c + 1]] {
                        let p = &projected[i];
                        let d2 = (p.u - kp.x).powi(2) + (p.v - kp.y).powi(2);
                        if d2 <= r2max {
                            near.push((d2, i));
                        }
                    }
                }
            }
            if near.len() < options.neighbours.max(3) {
                return None;
            }
            near.select_nth_unstable_by(options.neighbours - 1, |a, b| a.0.total_cmp(&b.0));
            let pts: Vec<Vector3<f64>> = near[..options.neighbours]
                .iter()
                .map(|&(_, i)| {
                    let p = projected[i].p;
                    Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
                })
                .collect();
            let ray = Vector3::new(
                (f64::from(kp.x) - cx) / fx,
                (f64::from(kp.y) - cy) / fy,
                1.0,
            );
            let depth = plane_depth(&pts, &ray, options)?;
            let pc = Point3::from(ray * depth);
            let pe = image.e_from_camera * pc;
            Some([pe.x, pe.y, pe.z])
        })
        .collect()
}

/// The depth (camera z) at which `ray` (z = 1) meets the plane of `pts`, if they are planar
/// enough, the ray meets the plane steeply enough, and the intersection lies among them.
fn plane_depth(pts: &[Vector3<f64>], ray: &Vector3<f64>, options: &DepthOptions) -> Option<f64> {
    let n = pts.len() as f64;
    let centroid = pts.iter().sum::<Vector3<f64>>() / n;
    let mut cov = Matrix3::zeros();
    for p in pts {
        let d = p - centroid;
        cov += d * d.transpose();
    }
    cov /= n;
    let eig = SymmetricEigen::new(cov);
    let (imin, _) = eig
        .eigenvalues
        .iter()
        .enumerate()
        .min_by(|a, b| a.1.total_cmp(b.1))?;
    let rms = eig.eigenvalues[imin].max(0.0).sqrt();
    if rms > options.max_plane_rms_m {
        return None;
    }
    let normal = eig.eigenvectors.column(imin).into_owned();
    let denom = normal.dot(ray);
    if denom.abs() < options.min_incidence_cos * ray.norm() {
        return None;
    }
    let depth = normal.dot(&centroid) / denom;
    let (lo, hi) = pts.iter().fold((f64::MAX, f64::MIN), |(lo, hi), p| {
        (lo.min(p.z), hi.max(p.z))
    });
    let margin = 0.1 * (hi - lo) + 0.02;
    (depth > 0.0 && depth >= lo - margin && depth <= hi + margin).then_some(depth)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::lidar_map::MapBuilder;
    use nalgebra::{Translation3, UnitQuaternion};

    /// A camera at the origin of E looking along E's +x (x right = -y_E, y down = -z_E).
    fn camera() -> ImageGeometry {
        let r = Matrix3::new(0.0, 0.0, 1.0, -1.0, 0.0, 0.0, 0.0, -1.0, 0.0);
        let rotation = UnitQuaternion::from_matrix(&r);
        ImageGeometry {
            e_from_camera: Isometry3::from_parts(Translation3::new(0.0, 0.0, 1.0), rotation),
            camera_matrix: [[400.0, 0.0, 200.0], [0.0, 400.0, 150.0], [0.0, 0.0, 1.0]],
            width: 400,
            height: 300,
        }
    }

    fn wall(b: &mut MapBuilder, x: f64, y: std::ops::Range<f64>, z: std::ops::Range<f64>) {
        let step = 0.02;
        let mut yy = y.start;
        while yy < y.end {
            let mut zz = z.start;
            while zz < z.end {
                b.add(&Point3::new(x, yy, zz), 100.0);
                zz += step;
            }
            yy += step;
        }
    }

    fn kp(x: f32, y: f32) -> Keypoint {
        Keypoint {
            x,
            y,
            size: 4.0,
            angle: 0.0,
        }
    }

    #[test]
    fn a_keypoint_on_a_wall_gets_the_wall_point_and_the_wall_behind_an_occluder_is_hidden() {
        let mut b = MapBuilder::new(0.02);
        // A far wall at x = 6 m and, in front of its left part, a near panel at x = 3 m.
        wall(&mut b, 6.0, -3.0..3.0, 0.0..2.0);
        wall(&mut b, 3.0, 0.2..1.5, 0.0..2.0);
        let map = b.finish();
        let cam = camera();
        // Pixel columns: u = 200 + 400 * (-y) / x. The panel (y 0.2..1.5 at 3 m) covers u from
        // 0 to 173; the far wall shows to the right of it.
        let kps = [kp(100.0, 150.0), kp(300.0, 150.0), kp(173.3, 150.0)];
        let pts = keypoint_points(&map, &cam, &kps, &DepthOptions::default());
        let p0 = pts[0].expect("on the panel");
        assert!((p0[0] - 3.0).abs() < 0.01, "{p0:?}");
        let expect_y = -(100.0 - 200.0) / 400.0 * 3.0;
        assert!((p0[1] - expect_y).abs() < 0.01, "{p0:?}");
        assert!((p0[2] - 1.0).abs() < 0.01, "{p0:?}");
        let p1 = pts[1].expect("on the far wall");
        assert!((p1[0] - 6.0).abs() < 0.01, "{p1:?}");
        // On the panel's edge the neighbours straddle 3 m and 6 m: no point.
        assert!(pts[2].is_none(), "{:?}", pts[2]);
    }

    #[test]
    fn no_map_no_points() {
        let map = MapBuilder::new(0.02).finish();
        let pts = keypoint_points(&map, &camera(), &[kp(10.0, 10.0)], &DepthOptions::default());
        assert_eq!(pts, vec![None]);
    }
}
