//! The ArUco markers' corners in E, for the marker corners a query shows.
//!
//! The database knows each marker's centre (the smoother's final estimate, at the marker's
//! height) but not its wall: the plane comes from the LIDAR map, fitted to the map points
//! around the centre (markers are flat on walls, so the wall's plane is the marker's). The
//! corners are where the rays of the corners detected in the marker's keyframes (one per
//! pass, in a geo-tagged frame) meet that plane, averaged over the keyframes: the marker's
//! real size and rotation on the wall, in the same geo-tags the rest of the index uses. A
//! marker whose keyframe corners do not give a square of about the configured side is built
//! upright on the plane from its centre and the configured side instead.

use std::collections::HashMap;

use hal::ladybug::Lens;
use nalgebra::{Isometry3, Matrix3, SymmetricEigen, Vector3};

use super::index::IndexedMarker;
use super::lidar_map::LidarMap;
use crate::camera::Intrinsics;
use crate::database::{KeyframeRow, LandmarkEstimateRow, LandmarkRow};

/// What the corners are built from.
#[derive(Debug, Clone, Copy)]
pub struct MarkerInputs<'a> {
    /// The run's markers (ids, heights).
    pub landmarks: &'a [LandmarkRow],
    /// The final estimates of their centres.
    pub estimates: &'a [LandmarkEstimateRow],
    /// The marker keyframes (corners in the sensor's image as detected, distorted).
    pub keyframes: &'a [KeyframeRow],
    /// Final geo-tags `T_E_S` by (frame, sensor).
    pub frame_poses: &'a HashMap<(u64, u8), Isometry3<f64>>,
    /// Each sensor's intrinsics (of the recorded image).
    pub intrinsics: &'a HashMap<u8, Intrinsics>,
    /// The configured side length, metres.
    pub side_m: f64,
    /// The configured marker height, metres (for markers whose row has none).
    pub height_m: f64,
}

/// Map points within this horizontal distance of a marker's centre fit its wall, metres.
const WALL_RADIUS_M: f64 = 0.3;
/// ... and within this height of it.
const WALL_HALF_HEIGHT_M: f64 = 0.3;
/// Keyframe corners are accepted when the square they make has a side within this fraction
/// of the configured one.
const SIDE_TOLERANCE: f64 = 0.2;

/// The corners of every marker with a final estimate, a wall in the map and a known side.
pub fn marker_corners(inputs: &MarkerInputs<'_>, map: &LidarMap) -> Vec<IndexedMarker> {
    let estimates: HashMap<u32, [f64; 2]> = inputs
        .estimates
        .iter()
        .map(|e| (e.id, e.position))
        .collect();
    let mut out = Vec::new();
    for l in inputs.landmarks {
        let Some(&[x, y]) = estimates.get(&l.id) else {
            continue;
        };
        let centre = Vector3::new(x, y, l.height_m.unwrap_or(inputs.height_m));
        let keyframes: Vec<&KeyframeRow> = inputs
            .keyframes
            .iter()
            .filter(|k| k.marker_id == l.id)
            .collect();
        let cameras: Vec<Vector3<f64>> = keyframes
            .iter()
            .filter_map(|k| inputs.frame_poses.get(&(k.frame_id, k.sensor)))
            .map(|p| p.translation.vector)
            .collect();
        let Some((normal, offset)) = wall_plane(map, &centre, &cameras) else {
            log::warn!(
                "marker {}: no wall plane in the LIDAR map at its estimate; not indexed",
                l.id
            );
            continue;
        };
        // The centre on the wall.
        let centre = centre - normal * (normal.dot(&centre) - offset);
        let observed = observed_corners(inputs, &keyframes, &normal, offset);
        let marker = match observed {
            Some((corners, n)) if side_ok(&corners, inputs.side_m) => {
                indexed(l.id, corners, &normal, n)
            }
            _ => indexed(l.id, upright(&centre, &normal, inputs.side_m), &normal, 0),
        };
        out.push(marker);
    }
    out
}

fn indexed(id: u32, corners: [Vector3<f64>; 4], normal: &Vector3<f64>, n: u32) -> IndexedMarker {
    IndexedMarker {
        id,
        corners: corners.map(|c| [c.x, c.y, c.z]),
        normal: [normal.x, normal.y, normal.z],
        side_m: mean_side(&corners),
        observations: n,
    }
}

fn mean_side(c: &[Vector3<f64>; 4]) -> f64 {
    (0..4).map(|i| (c[(i + 1) % 4] - c[i]).norm()).sum::<f64>() / 4.0
}

fn side_ok(c: &[Vector3<f64>; 4], side_m: f64) -> bool {
    (0..4).all(|i| {
        let s = (c[(i + 1) % 4] - c[i]).norm();
        (s - side_m).abs() <= SIDE_TOLERANCE * side_m
    })
}

/// The marker as printed upright on the wall: OpenCV's corner order (top-left, top-right,
/// bottom-right, bottom-left) as seen by a viewer facing the wall, i.e. looking along
/// `-normal` with E's z up.
pub fn upright(centre: &Vector3<f64>, normal: &Vector3<f64>, side_m: f64) -> [Vector3<f64>; 4] {
    let up = Vector3::z();
    // The viewer's right: camera x = (down) x (forward) = (-z) x (-n) = z x n.
    let right = up.cross(normal).normalize();
    let h = side_m / 2.0;
    [
        centre - right * h + up * h,
        centre + right * h + up * h,
        centre + right * h - up * h,
        centre - right * h - up * h,
    ]
}

/// The wall at `centre`: a unit horizontal normal pointing to the side the `cameras` are on,
/// and the plane offset (`normal . p = offset`).
fn wall_plane(
    map: &LidarMap,
    centre: &Vector3<f64>,
    cameras: &[Vector3<f64>],
) -> Option<(Vector3<f64>, f64)> {
    let r2 = WALL_RADIUS_M * WALL_RADIUS_M;
    let pts: Vec<Vector3<f64>> = (0..map.points.len())
        .map(|i| map.position(i))
        .filter(|p| {
            let d = p - centre;
            d.x * d.x + d.y * d.y <= r2 && d.z.abs() <= WALL_HALF_HEIGHT_M
        })
        .collect();
    if pts.len() < 20 {
        return None;
    }
    let c = pts.iter().sum::<Vector3<f64>>() / pts.len() as f64;
    let mut cov = Matrix3::zeros();
    for p in &pts {
        let d = p - c;
        cov += d * d.transpose();
    }
    let eig = SymmetricEigen::new(cov / pts.len() as f64);
    let imin = (0..3).min_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]))?;
    let n = eig.eigenvectors.column(imin).into_owned();
    // A wall is vertical: a normal far from horizontal is the floor or clutter.
    if n.z.abs() > 0.3 {
        return None;
    }
    let mut n = Vector3::new(n.x, n.y, 0.0).normalize();
    let towards: Vector3<f64> = cameras.iter().map(|k| k - centre).sum();
    if n.dot(&towards) < 0.0 {
        n = -n;
    }
    Some((n, n.dot(&c)))
}

/// The keyframes' corner rays on the plane, averaged; `None` without usable keyframes.
fn observed_corners(
    inputs: &MarkerInputs<'_>,
    keyframes: &[&KeyframeRow],
    normal: &Vector3<f64>,
    offset: f64,
) -> Option<([Vector3<f64>; 4], u32)> {
    let mut sum = [Vector3::zeros(); 4];
    let mut n = 0u32;
    for k in keyframes {
        let (Some(pose), Some(lens)) = (
            inputs.frame_poses.get(&(k.frame_id, k.sensor)),
            inputs.intrinsics.get(&k.sensor),
        ) else {
            continue;
        };
        let rays = undistort(lens, &k.corners_px);
        let origin = pose.translation.vector;
        let mut corners = [Vector3::zeros(); 4];
        let mut ok = true;
        for (c, r) in corners.iter_mut().zip(rays) {
            let Some(r) = r else {
                ok = false;
                break;
            };
            let ray = pose.rotation * r;
            let denom = normal.dot(&ray);
            let t = (offset - normal.dot(&origin)) / denom;
            if !(denom.abs() > 1e-6 && t > 0.0) {
                ok = false;
                break;
            }
            *c = origin + ray * t;
        }
        if ok {
            for (s, c) in sum.iter_mut().zip(corners) {
                *s += c;
            }
            n += 1;
        }
    }
    (n > 0).then(|| (sum.map(|s| s / f64::from(n)), n))
}

/// The lens model of `intrinsics` (the HAL's: OpenCV's plumb-bob with a converged inverse).
pub(crate) fn lens(intrinsics: &Intrinsics) -> Lens {
    Lens {
        width: intrinsics.width,
        height: intrinsics.height,
        fx: intrinsics.fx,
        fy: intrinsics.fy,
        cx: intrinsics.cx,
        cy: intrinsics.cy,
        distortion: intrinsics.distortion,
    }
}

/// Rays (z = 1, camera frame) of distorted pixels; `None` where the lens model does not
/// invert (beyond its valid field).
pub(crate) fn undistort(intrinsics: &Intrinsics, pixels: &[[f64; 2]]) -> Vec<Option<Vector3<f64>>> {
    let lens = lens(intrinsics);
    pixels
        .iter()
        .map(|p| {
            lens.undistort(p[0], p[1])
                .map(|(x, y)| Vector3::new(x, y, 1.0))
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::lidar_map::MapBuilder;
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    #[test]
    fn corners_come_from_the_keyframe_rays_on_the_lidar_wall() {
        // A wall at y = 0.2 facing +y (into the room), a marker centred at (3, 0.2, 0.934).
        let mut b = MapBuilder::new(0.02);
        for i in 0..60 {
            for j in 0..60 {
                b.add(
                    &Point3::new(2.4 + i as f64 * 0.02, 0.2, 0.35 + j as f64 * 0.02),
                    50.0,
                );
            }
        }
        let map = b.finish();
        let centre = Vector3::new(3.0, 0.2, 0.934);
        let truth = upright(&centre, &Vector3::y(), 0.082);
        // A camera 1 m in front, looking at the wall (along -y): x right = -x_E, y down = -z_E.
        let r = Matrix3::new(-1.0, 0.0, 0.0, 0.0, 0.0, -1.0, 0.0, -1.0, 0.0);
        let pose = Isometry3::from_parts(
            Translation3::new(3.1, 1.2, 0.934),
            UnitQuaternion::from_matrix(&r),
        );
        let lens = Intrinsics::pinhole(800, 600, 400.0, 400.0, 399.5, 299.5);
        let px: Vec<[f64; 2]> = truth
            .iter()
            .map(|c| {
                let p = pose.inverse() * Point3::from(*c);
                [400.0 * p.x / p.z + 399.5, 400.0 * p.y / p.z + 299.5]
            })
            .collect();
        let keyframe = KeyframeRow {
            marker_id: 4,
            pass: 0,
            frame_id: 10,
            sensor: 1,
            t_host_ns: 0,
            bearing_rad: 0.0,
            range_m: 1.0,
            range_method: config::RangeMethod::Pnp,
            area_px: 1000.0,
            pnp_range_m: None,
            centre_px: [0.0, 0.0],
            corners_px: [px[0], px[1], px[2], px[3]],
        };
        let landmarks = [LandmarkRow {
            id: 4,
            surveyed: None,
            height_m: Some(0.934),
            in_survey: true,
        }];
        // The estimate is 1 cm off the wall and 1 cm along it: the corners are not.
        let estimates = [LandmarkEstimateRow {
            id: 4,
            position: [3.01, 0.21],
            covariance: None,
        }];
        let poses = HashMap::from([((10, 1), pose)]);
        let intrinsics = HashMap::from([(1, lens)]);
        let inputs = MarkerInputs {
            landmarks: &landmarks,
            estimates: &estimates,
            keyframes: &[keyframe],
            frame_poses: &poses,
            intrinsics: &intrinsics,
            side_m: 0.082,
            height_m: 0.934,
        };
        let markers = marker_corners(&inputs, &map);
        assert_eq!(markers.len(), 1);
        let m = &markers[0];
        assert_eq!(m.observations, 1);
        assert!((Vector3::from(m.normal) - Vector3::y()).norm() < 1e-6);
        for (got, want) in m.corners.iter().zip(&truth) {
            assert!(
                (Vector3::from(*got) - want).norm() < 1e-6,
                "{got:?} vs {want}"
            );
        }
        // The viewer faces the wall looking North (-y; x is West): the top-left corner is
        // on the West side, at the top.
        assert!(m.corners[0][0] > m.corners[1][0]);
        assert!(m.corners[0][2] > m.corners[3][2]);
    }
}
