//! A COLMAP text model (`cameras.txt`, `images.txt`, `points3D.txt`) of every geo-tagged
//! sensor image: known poses for COLMAP's `point_triangulator`, for localising new images
//! against the building, or for viewing in the COLMAP GUI.
//!
//! - One COLMAP camera per `intrinsics` row (CAMERA_ID = the row's id), with the real lens
//!   model: `OPENCV` (fx fy cx cy k1 k2 p1 p2) when k3 is 0, else `FULL_OPENCV` (k3, and
//!   k4 = k5 = k6 = 0). COLMAP puts the centre of the top-left pixel at (0.5, 0.5), OpenCV at
//!   (0, 0): the principal point is shifted by half a pixel.
//! - One image per geo-tagged sensor image, IMAGE_ID counting from 1 in frame, then sensor,
//!   order, NAME `s{sensor}/{frame_id:06}.jpg` (the file [`super::images`] writes). Its pose
//!   is world-to-camera, `T_S_E = T_E_S^-1`. truthcart's sensor frame already has COLMAP's
//!   camera axes (OpenCV: x right, y down, z forward; `config::camera`), so no axis change is
//!   needed. The POINTS2D line is empty: the model has no feature observations.
//! - One 3D point per landmark with a position (the source's estimate, else the survey),
//!   POINT3D_ID = marker ID, at the marker's height when known, else z = 0, with an empty
//!   track.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;

use super::{write_file, ExportError};
use crate::camera::Intrinsics;
use crate::database::{Database, Source, TaggedFrame};

/// The image name of one sensor image, relative to the model's image directory.
pub fn image_name(sensor: u8, frame_id: u64) -> String {
    format!("s{sensor}/{frame_id:06}.jpg")
}

/// What was written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ColmapSummary {
    /// Cameras in `cameras.txt`: one per `intrinsics` row.
    pub cameras: usize,
    /// Images in `images.txt`: one per geo-tagged sensor image.
    pub images: usize,
    /// 3D points in `points3D.txt`: one per landmark with an estimated or surveyed position.
    pub points: usize,
}

/// The `cameras.txt` line of one calibration.
pub fn camera_line(id: i64, i: &Intrinsics) -> String {
    let [k1, k2, p1, p2, k3] = i.distortion;
    let (cx, cy) = (i.cx + 0.5, i.cy + 0.5);
    let (model, distortion) = if k3 == 0.0 {
        ("OPENCV", format!("{k1} {k2} {p1} {p2}"))
    } else {
        ("FULL_OPENCV", format!("{k1} {k2} {p1} {p2} {k3} 0 0 0"))
    };
    format!(
        "{id} {model} {} {} {} {} {cx} {cy} {distortion}",
        i.width, i.height, i.fx, i.fy
    )
}

/// The `images.txt` line of one sensor image (without its empty POINTS2D line).
pub fn image_line(
    image_id: usize,
    camera_id: i64,
    environment_from_sensor: &Isometry3<f64>,
    name: &str,
) -> String {
    let sensor_from_environment = environment_from_sensor.inverse();
    let q = sensor_from_environment.rotation.quaternion();
    let t = sensor_from_environment.translation.vector;
    format!(
        "{image_id} {} {} {} {} {} {} {} {camera_id} {name}",
        q.w, q.i, q.j, q.k, t.x, t.y, t.z
    )
}

/// Writes the three files of the model of `source` into `dir`.
pub fn export(
    db: &Database,
    source: Source,
    frames: &[TaggedFrame],
    dir: &Path,
) -> Result<ColmapSummary, ExportError> {
    let intrinsics = db.intrinsics()?;
    let camera_of: HashMap<u8, i64> = db
        .sensors()?
        .into_iter()
        .map(|s| (s.sensor, s.intrinsics_id))
        .collect();
    let mut image_lines = Vec::with_capacity(frames.len());
    for (k, t) in frames.iter().enumerate() {
        let camera_id = *camera_of
            .get(&t.frame.sensor)
            .ok_or_else(|| ExportError::Incomplete {
                path: db.path().to_path_buf(),
                detail: format!(
                    "sensor s{} has geo-tagged frames but no row in the sensors table",
                    t.frame.sensor
                ),
            })?;
        image_lines.push(image_line(
            k + 1,
            camera_id,
            &t.pose.environment_from_sensor,
            &image_name(t.frame.sensor, t.frame.frame_id),
        ));
    }

    let estimates: HashMap<u32, [f64; 2]> = db
        .landmark_estimates(source)?
        .into_iter()
        .map(|e| (e.id, e.position))
        .collect();
    let points: Vec<String> = db
        .landmarks()?
        .into_iter()
        .filter_map(|l| {
            let [x, y] = estimates.get(&l.id).copied().or(l.surveyed)?;
            let z = l.height_m.unwrap_or(0.0);
            Some(format!("{} {x} {y} {z} 255 0 0 0", l.id))
        })
        .collect();

    write_file(&dir.join("cameras.txt"), |w| {
        writeln!(w, "# Camera list with one line of data per camera:")?;
        writeln!(w, "#   CAMERA_ID, MODEL, WIDTH, HEIGHT, PARAMS[]")?;
        writeln!(w, "# Number of cameras: {}", intrinsics.len())?;
        for row in &intrinsics {
            writeln!(w, "{}", camera_line(row.id, &row.intrinsics))?;
        }
        Ok(())
    })?;
    write_file(&dir.join("images.txt"), |w| {
        writeln!(w, "# Image list with two lines of data per image:")?;
        writeln!(
            w,
            "#   IMAGE_ID, QW, QX, QY, QZ, TX, TY, TZ, CAMERA_ID, NAME"
        )?;
        writeln!(w, "#   POINTS2D[] as (X, Y, POINT3D_ID)")?;
        writeln!(
            w,
            "# Number of images: {}, mean observations per image: 0",
            image_lines.len()
        )?;
        writeln!(w, "# truthcart geo-tags, source: {source}")?;
        for line in &image_lines {
            writeln!(w, "{line}")?;
            writeln!(w)?;
        }
        Ok(())
    })?;
    write_file(&dir.join("points3D.txt"), |w| {
        writeln!(w, "# 3D point list with one line of data per point:")?;
        writeln!(
            w,
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"
        )?;
        writeln!(
            w,
            "# Number of points: {}, mean track length: 0",
            points.len()
        )?;
        writeln!(
            w,
            "# truthcart landmarks (ArUco marker centres), source: {source}"
        )?;
        for p in &points {
            writeln!(w, "{p}")?;
        }
        Ok(())
    })?;
    Ok(ColmapSummary {
        cameras: intrinsics.len(),
        images: image_lines.len(),
        points: points.len(),
    })
}
