//! Voxel grids: integer cell keys, the hash they are stored under, and downsampling.
//!
//! A voxel is the axis-aligned cube `floor(p / size)`; both the downsampler and the local map
//! ([`super::map::VoxelMap`]) key their hash maps by it, so "nearby" is a lookup of the 27
//! cells around a point rather than a tree search.

use std::collections::HashMap;
use std::hash::{BuildHasherDefault, Hash, Hasher};

use nalgebra::Point3;

/// Integer coordinates of a voxel: `floor(p / voxel_size)` per axis.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct VoxelKey {
    /// Cell index along x.
    pub x: i32,
    /// Cell index along y.
    pub y: i32,
    /// Cell index along z.
    pub z: i32,
}

impl VoxelKey {
    /// The voxel holding `p`, for cells of `1 / inv_size` metres.
    #[inline]
    pub fn of(p: &Point3<f64>, inv_size: f64) -> VoxelKey {
        VoxelKey {
            x: (p.x * inv_size).floor() as i32,
            y: (p.y * inv_size).floor() as i32,
            z: (p.z * inv_size).floor() as i32,
        }
    }

    /// The voxel shifted by whole cells.
    #[inline]
    pub fn offset(self, dx: i32, dy: i32, dz: i32) -> VoxelKey {
        VoxelKey {
            x: self.x + dx,
            y: self.y + dy,
            z: self.z + dz,
        }
    }
}

impl Hash for VoxelKey {
    /// The spatial hash of Teschner et al. (2003), which KISS-ICP also uses, followed by a
    /// multiplicative mix: hashbrown takes its control bits from the *top* of the hash, where
    /// the raw spatial hash of small coordinates is all zeros (or all ones).
    #[inline]
    fn hash<H: Hasher>(&self, state: &mut H) {
        let h = (self.x as u64).wrapping_mul(73_856_093)
            ^ (self.y as u64).wrapping_mul(19_349_669)
            ^ (self.z as u64).wrapping_mul(83_492_791);
        let h = h.wrapping_mul(0x9E37_79B9_7F4A_7C15);
        state.write_u64(h ^ (h >> 29));
    }
}

/// A hasher that passes a [`VoxelKey`]'s already mixed hash through (FNV-1a for anything
/// else, which the voxel maps never hash).
#[derive(Debug, Clone, Copy)]
pub struct VoxelHasher(u64);

impl Default for VoxelHasher {
    fn default() -> Self {
        VoxelHasher(0xcbf2_9ce4_8422_2325)
    }
}

impl Hasher for VoxelHasher {
    #[inline]
    fn finish(&self) -> u64 {
        self.0
    }

    fn write(&mut self, bytes: &[u8]) {
        for &b in bytes {
            self.0 = (self.0 ^ b as u64).wrapping_mul(0x100_0000_01b3);
        }
    }

    #[inline]
    fn write_u64(&mut self, v: u64) {
        self.0 = v;
    }
}

/// A hash map keyed by voxel.
pub type VoxelHashMap<V> = HashMap<VoxelKey, V, BuildHasherDefault<VoxelHasher>>;

/// Keeps the first point that falls in each voxel of `voxel_size_m`, in input order.
///
/// The first point rather than the centroid, as KISS-ICP does: it is a real measurement (a
/// centroid of a corner is on neither wall), and it costs one hash probe per point.
pub fn voxel_downsample(points: &[Point3<f64>], voxel_size_m: f64) -> Vec<Point3<f64>> {
    let inv = 1.0 / voxel_size_m;
    let mut seen: VoxelHashMap<()> = VoxelHashMap::default();
    seen.reserve(points.len() / 4);
    let mut out = Vec::with_capacity(points.len() / 4);
    for p in points {
        if seen.insert(VoxelKey::of(p, inv), ()).is_none() {
            out.push(*p);
        }
    }
    out
}

/// [`voxel_downsample`] returning the indices of the kept points, so that the caller can
/// carry per-point data (firing times) along.
pub fn voxel_downsample_indices(points: &[Point3<f64>], voxel_size_m: f64) -> Vec<usize> {
    let inv = 1.0 / voxel_size_m;
    let mut seen: VoxelHashMap<()> = VoxelHashMap::default();
    seen.reserve(points.len() / 4);
    let mut out = Vec::with_capacity(points.len() / 4);
    for (i, p) in points.iter().enumerate() {
        if seen.insert(VoxelKey::of(p, inv), ()).is_none() {
            out.push(i);
        }
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn keys_floor_negative_coordinates() {
        let k = VoxelKey::of(&Point3::new(-0.1, 0.0, 0.99), 1.0);
        assert_eq!(k, VoxelKey { x: -1, y: 0, z: 0 });
    }

    #[test]
    fn downsampling_keeps_one_point_per_voxel_in_order() {
        let pts: Vec<Point3<f64>> = (0..100)
            .map(|i| Point3::new(i as f64 * 0.1, 0.05, 0.05))
            .collect();
        let out = voxel_downsample(&pts, 0.5);
        assert_eq!(out.len(), 20);
        assert_eq!(out[0], pts[0]);
        assert!(out.windows(2).all(|w| w[1].x > w[0].x));
        assert_eq!(voxel_downsample_indices(&pts, 0.5).len(), 20);
    }
}
