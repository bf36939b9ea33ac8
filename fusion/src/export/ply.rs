//! The run's LIDAR map as a PLY point cloud (`lidar_map.ply`): every voxel's mean point in E
//! and its mean intensity, binary little-endian, the layout Open3D
//! (`o3d.io.read_point_cloud`, `o3d.t.io.read_point_cloud` for the intensity) and
//! CloudCompare (intensity as a scalar field) read:
//!
//! ```text
//! ply
//! format binary_little_endian 1.0
//! comment truthcart LIDAR map, environment frame E (x West, y South, z up), metres
//! comment voxel 0.05 m
//! element vertex N
//! property float x
//! property float y
//! property float z
//! property float intensity
//! end_header
//! ```
//! then `N` records of four little-endian f32.

use std::io::Write;
use std::path::Path;

use super::{write_file, ExportError};
use crate::localize::LidarMap;

/// The file name in the export directory.
pub const FILE_NAME: &str = "lidar_map.ply";

/// The PLY header of a cloud of `n` points of a map of `voxel_m` voxels.
pub fn header(n: usize, voxel_m: f64) -> String {
    format!(
        "ply\nformat binary_little_endian 1.0\n\
         comment truthcart LIDAR map, environment frame E (x West, y South, z up), metres\n\
         comment voxel {voxel_m} m\n\
         element vertex {n}\n\
         property float x\nproperty float y\nproperty float z\nproperty float intensity\n\
         end_header\n"
    )
}

/// Writes `map` as `dir/lidar_map.ply`; returns the number of points.
pub fn export(map: &LidarMap, dir: &Path) -> Result<usize, ExportError> {
    write_file(&dir.join(FILE_NAME), |w| {
        w.write_all(header(map.points.len(), map.voxel_m).as_bytes())?;
        for p in &map.points {
            for v in [p.position[0], p.position[1], p.position[2], p.intensity] {
                w.write_all(&v.to_le_bytes())?;
            }
        }
        Ok(())
    })?;
    Ok(map.points.len())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::localize::lidar_map::MapBuilder;
    use nalgebra::Point3;

    #[test]
    fn the_file_is_a_header_and_four_floats_per_point() {
        let mut b = MapBuilder::new(0.05);
        b.add(&Point3::new(1.0, 2.0, 3.0), 40.0);
        b.add(&Point3::new(-1.0, 0.5, 0.25), 80.0);
        let map = b.finish();
        let dir = tempfile::tempdir().expect("tempdir");
        assert_eq!(export(&map, dir.path()).expect("export"), 2);
        let bytes = std::fs::read(dir.path().join(FILE_NAME)).expect("read");
        let end = b"end_header\n";
        let at = bytes
            .windows(end.len())
            .position(|w| w == end)
            .expect("header ends")
            + end.len();
        let text = std::str::from_utf8(&bytes[..at]).expect("ascii header");
        assert!(text.contains("element vertex 2\n"), "{text}");
        let body = &bytes[at..];
        assert_eq!(body.len(), 2 * 16);
        let floats: Vec<f32> = body
            .chunks_exact(4)
            .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect();
        let mut points: Vec<&[f32]> = floats.chunks(4).collect();
        points.sort_by(|a, b| a[0].total_cmp(&b[0]));
        assert_eq!(points[1], &[1.0, 2.0, 3.0, 40.0]);
        assert_eq!(points[0], &[-1.0, 0.5, 0.25, 80.0]);
    }
}
