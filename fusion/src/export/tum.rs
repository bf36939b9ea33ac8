//! The platform trajectory as a TUM RGB-D file (`platform.tum`), the format evo reads:
//! one line `t x y z qx qy qz qw` per pose, `t` in seconds of the host timeline, the pose of
//! the platform in the environment frame (planar: yaw about z; z = the platform's height,
//! run metadata `platform_height_m`, 0 when the run does not record one).

use std::io::Write;
use std::path::Path;

use super::{write_file, ExportError};
use crate::database::rows::environment_from_platform;
use crate::database::PlatformPoseRow;

/// The file name inside the export directory.
pub const FILE_NAME: &str = "platform.tum";

/// Writes one TUM line per pose; nanosecond times keep all their digits.
pub fn write_trajectory(
    w: &mut impl Write,
    poses: &[PlatformPoseRow],
    platform_height_m: f64,
) -> std::io::Result<()> {
    for p in poses {
        let iso = environment_from_platform(&p.pose, platform_height_m);
        let t = iso.translation.vector;
        let q = iso.rotation.quaternion();
        writeln!(
            w,
            "{}.{:09} {:.9} {:.9} {:.9} {:.12} {:.12} {:.12} {:.12}",
            p.t_host_ns / 1_000_000_000,
            p.t_host_ns % 1_000_000_000,
            t.x,
            t.y,
            t.z,
            q.i,
            q.j,
            q.k,
            q.w
        )?;
    }
    Ok(())
}

/// Writes `dir/platform.tum`; returns the number of poses.
pub fn export(
    dir: &Path,
    poses: &[PlatformPoseRow],
    platform_height_m: f64,
) -> Result<usize, ExportError> {
    write_file(&dir.join(FILE_NAME), |w| {
        write_trajectory(w, poses, platform_height_m)
    })?;
    Ok(poses.len())
}
