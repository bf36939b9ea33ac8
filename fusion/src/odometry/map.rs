//! The local map: world-frame points in a voxel hash, a bounded number per voxel, with a
//! plane fitted around each voxel for the point-to-plane metric.
//!
//! As in KISS-ICP, the map is only what registration needs: points near the cart (voxels
//! farther than the sensor's range are dropped as the cart moves on), thinned so that the
//! points of one voxel are at least `voxel_size / sqrt(max_points)` apart (a cart standing
//! still does not fill its voxels with copies of one scan). Nearest neighbours are found
//! in the 27 voxels around the query; registration never looks farther than one voxel, so
//! this is exact for the correspondences it uses, and a hash lookup is cheaper than keeping
//! a k-d tree balanced under per-scan insertions and removals.
//!
//! Planes are fitted to the points within one voxel edge of a voxel's centroid, taken from it
//! and its 26 neighbours: far from the sensor the floor is sampled ring by ring, and one
//! voxel alone then holds a line, not a plane. They are fitted lazily, the first time a
//! registration asks (a few hundred voxels per scan, not every voxel that changed), and
//! forgotten when a point lands in the voxel or a neighbour.

use std::cell::Cell as Lazy;

use nalgebra::{Matrix3, Point3, Vector3};

use super::voxel::{VoxelHashMap, VoxelKey};

/// A plane fitted to one voxel's points.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Plane {
    /// Unit normal (sign arbitrary).
    pub normal: Vector3<f64>,
    /// Centroid of the points the plane was fitted to: a point on the plane.
    pub centroid: Point3<f64>,
}

/// The points of one voxel and, once asked for, the plane around them.
#[derive(Debug, Clone)]
struct Cell {
    points: Vec<Point3<f64>>,
    /// `None`: not fitted since the neighbourhood changed; `Some(None)`: not planar.
    plane: Lazy<Option<Option<Plane>>>,
    dirty: bool,
}

/// The nearest map point to a query, and the plane of its voxel.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Neighbour {
    /// The nearest map point.
    pub point: Point3<f64>,
    /// The plane of the voxel holding it, when that voxel's points are planar.
    pub plane: Option<Plane>,
    /// Squared distance from the query, m^2.
    pub distance2: f64,
}

/// The 27 voxel offsets around and including a voxel.
const NEIGHBOURHOOD: [(i32, i32, i32); 27] = {
    let mut out = [(0, 0, 0); 27];
    let mut i = 0;
    while i < 27 {
        out[i] = (i as i32 / 9 - 1, (i as i32 / 3) % 3 - 1, i as i32 % 3 - 1);
        i += 1;
    }
    out
};

/// Fewest points a plane is fitted to.
const MIN_PLANE_POINTS: usize = 5;
/// A voxel is planar when its smallest covariance eigenvalue is below this fraction of the
/// middle one: thin in one direction, spread in two (a corner or an edge is not).
const PLANARITY_RATIO: f64 = 0.1;

/// The local voxel map of world-frame points.
#[derive(Debug, Clone)]
pub struct VoxelMap {
    voxel_size_m: f64,
    inv_size: f64,
    max_points_per_voxel: usize,
    min_spacing2: f64,
    cells: VoxelHashMap<Cell>,
    dirty: Vec<VoxelKey>,
}

impl VoxelMap {
    /// An empty map of `voxel_size_m` cubes holding at most `max_points_per_voxel` each.
    pub fn new(voxel_size_m: f64, max_points_per_voxel: usize) -> VoxelMap {
        let max_points_per_voxel = max_points_per_voxel.max(1);
        let spacing = voxel_size_m / (max_points_per_voxel as f64).sqrt();
        VoxelMap {
            voxel_size_m,
            inv_size: 1.0 / voxel_size_m,
            max_points_per_voxel,
            min_spacing2: spacing * spacing,
            cells: VoxelHashMap::default(),
            dirty: Vec::new(),
        }
    }

    /// Edge length of a voxel, metres.
    pub fn voxel_size_m(&self) -> f64 {
        self.voxel_size_m
    }

    /// True when the map holds no point.
    pub fn is_empty(&self) -> bool {
        self.cells.is_empty()
    }

    /// Voxels in the map.
    pub fn voxel_count(&self) -> usize {
        self.cells.len()
    }

    /// Points in the map.
    pub fn point_count(&self) -> usize {
        self.cells.values().map(|c| c.points.len()).sum()
    }

    /// Every map point (for inspection and export).
    pub fn points(&self) -> impl Iterator<Item = &Point3<f64>> {
        self.cells.values().flat_map(|c| c.points.iter())
    }

    /// Adds world-frame points (full voxels and points too close to a kept one are skipped),
    /// and forgets the planes around the voxels that changed.
    pub fn add_points(&mut self, points: &[Point3<f64>]) {
        for p in points {
            let key = VoxelKey::of(p, self.inv_size);
            let cell = self.cells.entry(key).or_insert_with(|| Cell {
                points: Vec::with_capacity(self.max_points_per_voxel),
                plane: Lazy::new(None),
                dirty: false,
            });
            if cell.points.len() >= self.max_points_per_voxel
                || cell
                    .points
                    .iter()
                    .any(|q| (q - p).norm_squared() < self.min_spacing2)
            {
                continue;
            }
            cell.points.push(*p);
            if !cell.dirty {
                cell.dirty = true;
                self.dirty.push(key);
            }
        }
        for key in std::mem::take(&mut self.dirty) {
            for (dx, dy, dz) in NEIGHBOURHOOD {
                if let Some(cell) = self.cells.get_mut(&key.offset(dx, dy, dz)) {
                    cell.dirty = false;
                    cell.plane.set(None);
                }
            }
        }
    }

    /// Drops the voxels whose first point is farther than `max_distance_m` from `origin`.
    pub fn remove_far(&mut self, origin: &Point3<f64>, max_distance_m: f64) {
        let max2 = max_distance_m * max_distance_m;
        self.cells
            .retain(|_, c| (c.points[0] - origin).norm_squared() <= max2);
    }

    /// The nearest map point to `p` among the 27 voxels around it.
    pub fn nearest(&self, p: &Point3<f64>) -> Option<Neighbour> {
        let key = VoxelKey::of(p, self.inv_size);
        let mut best: Option<(f64, &Point3<f64>, &Cell)> = None;
        let mut best_key = key;
        for (dx, dy, dz) in NEIGHBOURHOOD {
            let k = key.offset(dx, dy, dz);
            let Some(cell) = self.cells.get(&k) else {
                continue;
            };
            for q in &cell.points {
                let d2 = (q - p).norm_squared();
                if best.is_none_or(|(b, _, _)| d2 < b) {
                    best = Some((d2, q, cell));
                    best_key = k;
                }
            }
        }
        best.map(|(distance2, q, cell)| Neighbour {
            point: *q,
            plane: self.plane_of(best_key, cell),
            distance2,
        })
    }

    /// The plane around voxel `key` (cached in `cell`, which is the voxel's cell).
    fn plane_of(&self, key: VoxelKey, cell: &Cell) -> Option<Plane> {
        if let Some(plane) = cell.plane.get() {
            return plane;
        }
        let n = cell.points.len() as f64;
        let centre = Point3::from(
            cell.points
                .iter()
                .fold(Vector3::zeros(), |acc, p| acc + p.coords)
                / n,
        );
        let r2 = self.voxel_size_m * self.voxel_size_m;
        let mut support = Vec::with_capacity(64);
        for (dx, dy, dz) in NEIGHBOURHOOD {
            if let Some(c) = self.cells.get(&key.offset(dx, dy, dz)) {
                support.extend(
                    c.points
                        .iter()
                        .filter(|q| (*q - centre).norm_squared() <= r2),
                );
            }
        }
        let plane = fit_plane(&support);
        cell.plane.set(Some(plane));
        plane
    }
}

/// The least-squares plane through `points`, if they are planar (see `PLANARITY_RATIO`).
///
/// Fitted twice: a voxel neighbourhood at an edge (floor and wall) holds two planes, and
/// the first fit leans between them; the second keeps only the points within
/// `PLANE_INLIER_M` of the first and so settles on the dominant surface.
pub fn fit_plane(points: &[Point3<f64>]) -> Option<Plane> {
    let first = pca_plane(points.iter())?;
    let inliers = points
        .iter()
        .filter(|p| first.normal.dot(&(*p - first.centroid)).abs() < PLANE_INLIER_M);
    pca_plane(inliers)
}

/// Points farther than this from a first plane fit are left out of the second, metres
/// (twice the HDL-64E's range noise).
const PLANE_INLIER_M: f64 = 0.03;

fn pca_plane<'a>(points: impl Iterator<Item = &'a Point3<f64>> + Clone) -> Option<Plane> {
    let (n, sum) = points
        .clone()
        .fold((0usize, Vector3::zeros()), |(n, acc), p| {
            (n + 1, acc + p.coords)
        });
    if n < MIN_PLANE_POINTS {
        return None;
    }
    let centroid = sum / n as f64;
    let mut cov = Matrix3::zeros();
    for p in points {
        let d = p.coords - centroid;
        cov += d * d.transpose();
    }
    cov /= n as f64;
    let eig = cov.symmetric_eigen();
    let mut order = [0usize, 1, 2];
    order.sort_by(|&a, &b| eig.eigenvalues[a].total_cmp(&eig.eigenvalues[b]));
    let (l0, l1) = (eig.eigenvalues[order[0]], eig.eigenvalues[order[1]]);
    if l1 <= 0.0 || l0 > PLANARITY_RATIO * l1 {
        return None;
    }
    let normal = eig.eigenvectors.column(order[0]).normalize();
    Some(Plane {
        normal,
        centroid: Point3::from(centroid),
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn wall(map: &mut VoxelMap) {
        // A wall at x = 3 (normal along x), 4 x 2 m, on a 5 cm grid.
        let pts: Vec<Point3<f64>> = (0..80)
            .flat_map(|i| (0..40).map(move |j| Point3::new(3.0, i as f64 * 0.05, j as f64 * 0.05)))
            .collect();
        map.add_points(&pts);
    }

    #[test]
    fn voxels_are_capped_and_planes_fitted() {
        let mut map = VoxelMap::new(0.5, 20);
        wall(&mut map);
        assert!(map.voxel_count() >= 8 * 4);
        assert!(map.point_count() <= map.voxel_count() * 20);
        let n = map
            .nearest(&Point3::new(2.9, 1.02, 1.01))
            .expect("neighbour");
        assert!(n.distance2 < 0.2 * 0.2);
        let plane = n.plane.expect("a wall voxel is planar");
        assert!(plane.normal.x.abs() > 0.999, "{:?}", plane.normal);
        // Adding the same wall again changes nothing: the spacing rule rejects copies.
        let before = map.point_count();
        wall(&mut map);
        assert_eq!(map.point_count(), before);
    }

    #[test]
    fn corners_are_not_planes_and_far_voxels_go() {
        let mut pts = Vec::new();
        for i in 0..10 {
            for j in 0..10 {
                pts.push(Point3::new(0.05 * i as f64, 0.05 * j as f64, 0.0));
                pts.push(Point3::new(0.0, 0.05 * i as f64, 0.05 * j as f64));
                pts.push(Point3::new(0.05 * i as f64, 0.0, 0.05 * j as f64));
            }
        }
        assert!(fit_plane(&pts).is_none());
        let mut map = VoxelMap::new(1.0, 1000);
        map.add_points(&pts);
        map.add_points(&[Point3::new(50.0, 0.0, 0.0)]);
        assert_eq!(map.voxel_count(), 2);
        map.remove_far(&Point3::origin(), 10.0);
        assert_eq!(map.voxel_count(), 1);
        assert!(map.nearest(&Point3::new(50.0, 0.0, 0.0)).is_none());
    }
}
