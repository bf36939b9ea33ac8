//! Points for the database keypoints the LIDAR map gave none: the keypoints of neighbouring
//! database images matched, chained into tracks, and each track triangulated from the
//! images' geo-tags (COLMAP's `point_triangulator` with the poses fixed, in its simplest
//! form).
//!
//! The HDL-64E sees little above its own height, so the LIDAR map leaves most keypoints on
//! the upper walls, signs, posters and the ceiling without a point (measured on a 30 s run:
//! 9 % of keypoints had one), and a phone query that matches one database image there has
//! no 2D-3D correspondence to show for it. Neighbouring database images (a few tenths of a
//! metre apart, the same camera model, nearly the same viewpoint) match each other far more
//! easily than a phone matches them, and their relative pose is known, so each match is
//! checked against the epipolar geometry of the geo-tags instead of a RANSAC.
//!
//! Pipeline (plain functions, run by [`super::build`]): [`neighbour_pairs`] chooses pairs by
//! pose; [`match_pair`] matches one pair (ratio test, mutual check, epipolar distance);
//! [`triangulate_tracks`] joins the pairs' matches into tracks (union-find over keypoints),
//! triangulates each track with [`super::triangulation`] (every view within 2 px, rays at
//! 2 deg or more) and gives its point to the members without one. A member's LIDAR point is
//! kept: it is the better depth.

use nalgebra::{Isometry3, Matrix3, Vector3};

use super::features::Keypoint;
use super::nearest::{ratio_matches, DescriptorSet};
use super::triangulation::{triangulate, TriangulationOptions, View};

/// How tracks are built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrackOptions {
    /// Neighbours each image is matched with at most (the nearest by optical centre).
    pub neighbours: usize,
    /// Neighbours' optical centres at most this far apart, metres.
    pub max_baseline_m: f64,
    /// ... and at least this far: closer, the epipolar test says nothing (no baseline).
    pub min_baseline_m: f64,
    /// Neighbours' optical axes within this angle, degrees.
    pub max_axis_angle_deg: f64,
    /// Lowe's ratio.
    pub ratio: f32,
    /// Largest distance of a match from its epipolar line, pixels of the second image.
    pub max_epipolar_px: f64,
    /// Tracks with more members are left out: a long chain of pair matches has most likely
    /// joined two physical points through one mismatch.
    pub max_track_len: usize,
    /// When a track's point is trusted.
    pub triangulation: TriangulationOptions,
}

impl Default for TrackOptions {
    fn default() -> Self {
        TrackOptions {
            neighbours: 4,
            max_baseline_m: 2.5,
            min_baseline_m: 0.1,
            max_axis_angle_deg: 35.0,
            ratio: 0.8,
            max_epipolar_px: 1.5,
            max_track_len: 12,
            triangulation: TriangulationOptions::default(),
        }
    }
}

/// One database image as the tracks see it.
#[derive(Debug, Clone, Copy)]
pub struct TrackImage<'a> {
    /// `T_E_S` of the rectified image.
    pub e_from_camera: Isometry3<f64>,
    /// Its camera matrix.
    pub camera_matrix: [[f64; 3]; 3],
    /// Its keypoints.
    pub keypoints: &'a [Keypoint],
    /// Their descriptors (RootSIFT bytes).
    pub descriptors: &'a [u8],
}

/// What the tracks did.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct TrackStats {
    /// Image pairs matched.
    pub pairs: usize,
    /// Matches that passed the epipolar test, over all pairs.
    pub matches: usize,
    /// Tracks of two or more keypoints.
    pub tracks: usize,
    /// Tracks whose point was trusted.
    pub triangulated_tracks: usize,
    /// Keypoints that got a point from a track (they had no LIDAR point).
    pub new_points: usize,
}

/// The pairs `(i, j)`, `i < j`, of images to match: for each image its `neighbours` nearest
/// images whose optical centre lies between `min_baseline_m` and `max_baseline_m` away and
/// whose optical axis is within `max_axis_angle_deg`.
pub fn neighbour_pairs(images: &[TrackImage<'_>], options: &TrackOptions) -> Vec<(usize, usize)> {
    let centres: Vec<Vector3<f64>> = images
        .iter()
        .map(|im| im.e_from_camera.translation.vector)
        .collect();
    let axes: Vec<Vector3<f64>> = images
        .iter()
        .map(|im| im.e_from_camera.rotation * Vector3::z())
        .collect();
    let min_cos = options.max_axis_angle_deg.to_radians().cos();
    let mut pairs = Vec::new();
    let mut near: Vec<(f64, usize)> = Vec::new();
    for i in 0..images.len() {
        near.clear();
        for j in 0..images.len() {
            let d = (centres[j] - centres[i]).norm();
            if j != i
                && (options.min_baseline_m..=options.max_baseline_m).contains(&d)
                && axes[i].dot(&axes[j]) >= min_cos
            {
                near.push((d, j));
            }
        }
        near.sort_by(|a, b| a.0.total_cmp(&b.0));
        pairs.extend(
            near.iter()
                .take(options.neighbours)
                .map(|&(_, j)| (i.min(j), i.max(j))),
        );
    }
    pairs.sort_unstable();
    pairs.dedup();
    pairs
}

/// The matches `(keypoint of a, keypoint of b)` of one pair: ratio test, mutual check, and
/// within `max_epipolar_px` of the epipolar line the geo-tags put it on.
pub fn match_pair(
    a: &TrackImage<'_>,
    b: &TrackImage<'_>,
    options: &TrackOptions,
) -> Vec<(usize, usize)> {
    let (da, db) = (
        DescriptorSet::new(a.descriptors),
        DescriptorSet::new(b.descriptors),
    );
    let matches = ratio_matches(&da, &db, options.ratio, true, &mut Vec::new());
    // X_b = R X_a + t; the essential matrix [t]x R takes a's normalised rays to b's
    // epipolar lines.
    let b_from_a = b.e_from_camera.inverse() * a.e_from_camera;
    let r = b_from_a.rotation.to_rotation_matrix().into_inner();
    let t = b_from_a.translation.vector;
    let essential = t.cross_matrix() * r;
    let (ka, kb) = (a.camera_matrix, b.camera_matrix);
    let ray = |k: &[[f64; 3]; 3], kp: &Keypoint| {
        Vector3::new(
            (f64::from(kp.x) - k[0][2]) / k[0][0],
            (f64::from(kp.y) - k[1][2]) / k[1][1],
            1.0,
        )
    };
    let focal_b = kb[0][0].max(kb[1][1]);
    matches
        .into_iter()
        .filter(|m| {
            let xa = ray(&ka, &a.keypoints[m.a]);
            let xb = ray(&kb, &b.keypoints[m.b]);
            epipolar_distance(&essential, &xa, &xb) * focal_b <= options.max_epipolar_px
        })
        .map(|m| (m.a, m.b))
        .collect()
}

/// Distance of `xb` from the epipolar line `essential * xa`, normalised image units.
fn epipolar_distance(essential: &Matrix3<f64>, xa: &Vector3<f64>, xb: &Vector3<f64>) -> f64 {
    let l = essential * xa;
    let norm = l.x.hypot(l.y);
    if norm < 1e-12 {
        return f64::INFINITY;
    }
    (xb.dot(&l) / norm).abs()
}

/// Joins the pairs' matches (`pairs[k]` matched as `matches[k]`) into tracks, triangulates
/// each, and fills `points` (per image, per keypoint; `Some` = the LIDAR map's) where it is
/// `None`.
pub fn triangulate_tracks(
    images: &[TrackImage<'_>],
    pairs: &[(usize, usize)],
    matches: &[Vec<(usize, usize)>],
    points: &mut [Vec<Option<[f64; 3]>>],
    options: &TrackOptions,
) -> TrackStats {
    let mut first = Vec::with_capacity(images.len() + 1);
    first.push(0usize);
    for im in images {
        first.push(first.last().copied().unwrap_or(0) + im.keypoints.len());
    }
    let mut sets = UnionFind::new(*first.last().unwrap_or(&0));
    let mut stats = TrackStats {
        pairs: pairs.len(),
        ..TrackStats::default()
    };
    for (&(i, j), m) in pairs.iter().zip(matches) {
        stats.matches += m.len();
        for &(ka, kb) in m {
            sets.union(first[i] + ka, first[j] + kb);
        }
    }
    // Members of each set, (image, keypoint), grouped by root.
    let mut members: Vec<(usize, usize, usize)> = Vec::new();
    for (image, window) in first.windows(2).enumerate() {
        for (k, node) in (window[0]..window[1]).enumerate() {
            let root = sets.find(node);
            if root != node || sets.size[root] > 1 {
                members.push((root, image, k));
            }
        }
    }
    members.sort_unstable();
    for track in members.chunk_by(|a, b| a.0 == b.0) {
        stats.tracks += 1;
        if track.len() > options.max_track_len
            || track.windows(2).any(|w| w[0].1 == w[1].1)
            || track.iter().all(|&(_, im, k)| points[im][k].is_some())
        {
            // Too long, two keypoints of one image (a mismatch joined two points), or
            // nothing to give.
            continue;
        }
        let views: Vec<View> = track
            .iter()
            .map(|&(_, im, k)| {
                let image = &images[im];
                let kp = &image.keypoints[k];
                View::new(
                    image.e_from_camera,
                    &image.camera_matrix,
                    [f64::from(kp.x), f64::from(kp.y)],
                )
            })
            .collect();
        let Some(point) = triangulate(&views, &options.triangulation) else {
            continue;
        };
        stats.triangulated_tracks += 1;
        for &(_, im, k) in track {
            if points[im][k].is_none() {
                points[im][k] = Some(point);
                stats.new_points += 1;
            }
        }
    }
    stats
}

/// Disjoint sets over keypoints (path halving, union by size): the tracks.
struct UnionFind {
    parent: Vec<usize>,
    size: Vec<u32>,
}

impl UnionFind {
    fn new(n: usize) -> UnionFind {
        UnionFind {
            parent: (0..n).collect(),
            size: vec![1; n],
        }
    }

    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    fn union(&mut self, a: usize, b: usize) {
        let (mut a, mut b) = (self.find(a), self.find(b));
        if a == b {
            return;
        }
        if self.size[a] < self.size[b] {
            std::mem::swap(&mut a, &mut b);
        }
        self.parent[b] = a;
        self.size[a] += self.size[b];
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::features::{DESCRIPTOR_LEN, DESCRIPTOR_SCALE};
    use nalgebra::{Point3, Translation3, UnitQuaternion};

    const K: [[f64; 3]; 3] = [[400.0, 0.0, 404.0], [0.0, 400.0, 308.0], [0.0, 0.0, 1.0]];

    /// A camera at `x` along a wall at y = 2 m, looking at it (sensor z = E +y).
    fn camera_at(x: f64) -> Isometry3<f64> {
        let look = UnitQuaternion::from_matrix(&Matrix3::new(
            1.0, 0.0, 0.0, //
            0.0, 0.0, 1.0, //
            0.0, -1.0, 0.0,
        ));
        Isometry3::from_parts(Translation3::new(x, 0.0, 1.2), look)
    }

    /// A distinct unit descriptor per point index.
    fn descriptor(i: usize) -> Vec<u8> {
        let mut v = vec![0u8; DESCRIPTOR_LEN];
        v[i % DESCRIPTOR_LEN] = DESCRIPTOR_SCALE as u8;
        v[(i / DESCRIPTOR_LEN + 7) % DESCRIPTOR_LEN] = (DESCRIPTOR_SCALE * 0.3) as u8;
        v
    }

    fn keypoint_of(pose: &Isometry3<f64>, p: &Point3<f64>) -> Option<Keypoint> {
        let q = pose.inverse_transform_point(p);
        let (u, v) = (K[0][0] * q.x / q.z + K[0][2], K[1][1] * q.y / q.z + K[1][2]);
        (q.z > 0.0 && (0.0..808.0).contains(&u) && (0.0..616.0).contains(&v)).then_some(Keypoint {
            x: u as f32,
            y: v as f32,
            size: 4.0,
            angle: 0.0,
        })
    }

    #[test]
    fn wall_points_seen_from_three_images_are_triangulated_to_the_wall() {
        // Points on the wall y = 2, above the LIDAR (no point from the map).
        let wall: Vec<Point3<f64>> = (0..60)
            .map(|i| Point3::new(-1.0 + 0.05 * i as f64, 2.0, 1.5 + 0.02 * (i % 9) as f64))
            .collect();
        let poses = [camera_at(0.0), camera_at(0.5), camera_at(1.0)];
        let mut kps: Vec<Vec<Keypoint>> = Vec::new();
        let mut descs: Vec<Vec<u8>> = Vec::new();
        for pose in &poses {
            let (mut k, mut d) = (Vec::new(), Vec::new());
            for (i, p) in wall.iter().enumerate() {
                if let Some(kp) = keypoint_of(pose, p) {
                    k.push(kp);
                    d.extend(descriptor(i));
                }
            }
            kps.push(k);
            descs.push(d);
        }
        let images: Vec<TrackImage> = (0..3)
            .map(|i| TrackImage {
                e_from_camera: poses[i],
                camera_matrix: K,
                keypoints: &kps[i],
                descriptors: &descs[i],
            })
            .collect();
        let options = TrackOptions::default();
        let pairs = neighbour_pairs(&images, &options);
        assert_eq!(pairs, vec![(0, 1), (0, 2), (1, 2)]);
        let matches: Vec<_> = pairs
            .iter()
            .map(|&(i, j)| match_pair(&images[i], &images[j], &options))
            .collect();
        let mut points: Vec<Vec<Option<[f64; 3]>>> =
            kps.iter().map(|k| vec![None; k.len()]).collect();
        // One keypoint already has a LIDAR point: it keeps it.
        let lidar = [9.0, 9.0, 9.0];
        points[0][0] = Some(lidar);
        let stats = triangulate_tracks(&images, &pairs, &matches, &mut points, &options);
        assert!(stats.triangulated_tracks >= 50, "{stats:?}");
        assert_eq!(points[0][0], Some(lidar));
        for (i, pts) in points.iter().enumerate() {
            for (k, p) in pts.iter().enumerate().skip(usize::from(i == 0)) {
                let Some(p) = p else { continue };
                // The keypoint's pixel is rounded to f32: well under a millimetre here.
                assert!((p[1] - 2.0).abs() < 0.005, "image {i} keypoint {k}: {p:?}");
            }
        }
    }

    #[test]
    fn a_match_off_its_epipolar_line_is_refused() {
        let p = Point3::new(0.2, 2.0, 1.6);
        let elsewhere = Point3::new(0.2, 2.0, 1.9);
        let (a, b) = (camera_at(0.0), camera_at(0.5));
        let ka = [keypoint_of(&a, &p).expect("in view")];
        let kb = [keypoint_of(&b, &elsewhere).expect("in view")];
        let d: Vec<u8> = [descriptor(3), descriptor(90)].concat();
        let (da, db) = (&d[..DESCRIPTOR_LEN], &d[..DESCRIPTOR_LEN]);
        // Two rows each so the ratio test has a second neighbour.
        let ka2 = [ka[0], ka[0]];
        let kb2 = [kb[0], kb[0]];
        let da2 = [da, &d[DESCRIPTOR_LEN..]].concat();
        let db2 = [db, &d[DESCRIPTOR_LEN..]].concat();
        let ia = TrackImage {
            e_from_camera: a,
            camera_matrix: K,
            keypoints: &ka2,
            descriptors: &da2,
        };
        let ib = TrackImage {
            e_from_camera: b,
            camera_matrix: K,
            keypoints: &kb2,
            descriptors: &db2,
        };
        // Row 0 matches row 0 by descriptor, but 0.3 m off in height is ~60 px off the line.
        let m = match_pair(&ia, &ib, &TrackOptions::default());
        assert!(!m.contains(&(0, 0)), "{m:?}");
    }
}
