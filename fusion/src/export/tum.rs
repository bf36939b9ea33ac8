//! The platform trajectory as a TUM RGB-D file (`platform.tum`), the format evo reads:
//! one line `t x y z qx qy qz qw` per pose, `t` in seconds of the host timeline, the pose of
//! the platform in the environment frame (planar: z = 0, yaw about z).

use std::io::Write;
use std::path::Path;

use super::{write_file, ExportError};
use crate::database::rows::environment_from_platform;
use crate::database::PlatformPoseRow;

/// The file name inside the export directory.
pub const FILE_NAME: &str = "platform.tum";

/// Writes one TUM line per pose; nanosecond times keep all their digits.
pub fn write_trajectory(w: &mut impl Write, poses: &[PlatformPoseRow]) -> std::io::Result<()> {
    for p in poses {
        let iso = environment_from_platform(&p.pose);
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
pub fn export(dir: &Path, poses: &[PlatformPoseRow]) -> Result<usize, ExportError> {
    write_file(&dir.join(FILE_NAME), |w| write_trajectory(w, poses))?;
    Ok(poses.len())
}
