//! Every geo-tag of one source as CSV (`frames.csv`), one row per sensor image with a header
//! line: the frame's times and frame-store record, the sensor pose in the environment frame,
//! the platform pose it came from and that pose's covariance (the schema's columns and units;
//! empty cells where a value is NULL).

use std::io::Write;
use std::path::Path;

use super::{write_file, ExportError};
use crate::database::{Source, TaggedFrame};

/// The file name inside the export directory.
pub const FILE_NAME: &str = "frames.csv";

/// The header line's columns.
pub const HEADER: &str = "frame_id,sensor,t_host_ns,t_camera_ns,sequence,store_record,source,\
     x,y,z,qx,qy,qz,qw,platform_x,platform_y,platform_theta,\
     cov_xx,cov_xy,cov_xt,cov_yy,cov_yt,cov_tt";

fn opt(v: Option<impl std::fmt::Display>) -> String {
    v.map(|v| v.to_string()).unwrap_or_default()
}

/// Writes the header and one row per tagged frame. Every cell is a number or the source's
/// name, so no quoting is ever needed.
pub fn write_frames(
    w: &mut impl Write,
    frames: &[TaggedFrame],
    source: Source,
) -> std::io::Result<()> {
    writeln!(w, "{HEADER}")?;
    for TaggedFrame { frame: f, pose: p } in frames {
        let t = p.environment_from_sensor.translation.vector;
        let q = p.environment_from_sensor.rotation.quaternion();
        let cov = match p.covariance {
            Some(c) => [
                c[(0, 0)],
                c[(0, 1)],
                c[(0, 2)],
                c[(1, 1)],
                c[(1, 2)],
                c[(2, 2)],
            ]
            .map(|v| v.to_string())
            .join(","),
            None => ",,,,,".to_string(),
        };
        writeln!(
            w,
            "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            f.frame_id,
            f.sensor,
            f.t_host_ns,
            opt(f.t_camera_ns),
            opt(f.sequence),
            f.store_record,
            source,
            t.x,
            t.y,
            t.z,
            q.i,
            q.j,
            q.k,
            q.w,
            p.platform.x,
            p.platform.y,
            p.platform.theta,
            cov
        )?;
    }
    Ok(())
}

/// Writes `dir/frames.csv`; returns the number of rows.
pub fn export(dir: &Path, frames: &[TaggedFrame], source: Source) -> Result<usize, ExportError> {
    write_file(&dir.join(FILE_NAME), |w| write_frames(w, frames, source))?;
    Ok(frames.len())
}
