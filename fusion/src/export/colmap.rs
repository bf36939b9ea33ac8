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
//!   needed. The POINTS2D line is empty, except for the images of the run's localization
//!   index (`RUN_DIR/localize/`, when it exists: [`crate::localize::index`]): there it lists
//!   the image's keypoints that have a LIDAR point, `X Y POINT3D_ID`, in COLMAP's pixel
//!   convention and in the image as recorded (the index's rectified keypoints distorted back
//!   with the sensor's lens), so the model is a reference model with 2D-3D tracks.
//! - One 3D point per landmark with a position (the source's estimate, else the survey),
//!   POINT3D_ID = marker ID, at the marker's height when known, else z = 0, with an empty
//!   track; and one per indexed keypoint with a LIDAR point, POINT3D_ID =
//!   [`FIRST_KEYPOINT_POINT_ID`] + its index in the localization index, gray, error 0, its
//!   track the one observation (IMAGE_ID, POINT2D_IDX). Each keypoint's point comes from the
//!   LIDAR map on its own, so tracks have length one; the points of one surface seen in
//!   several images are distinct points a few millimetres apart.

use std::collections::HashMap;
use std::io::Write;
use std::path::Path;

use nalgebra::Isometry3;

use super::{write_file, ExportError};
use crate::camera::Intrinsics;
use crate::database::{Database, Source, TaggedFrame};
use crate::localize::LocalizationIndex;

/// POINT3D_ID of the first keypoint point (marker points use their marker ID, below 1000).
pub const FIRST_KEYPOINT_POINT_ID: u64 = 1_000_000;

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
    /// 3D points in `points3D.txt`: one per landmark with an estimated or surveyed position,
    /// and one per indexed keypoint with a LIDAR point.
    pub points: usize,
    /// Images with 2D-3D observations (those of the localization index).
    pub images_with_points: usize,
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

/// Writes the three files of the model of `source` into `dir`, with the 2D-3D tracks of
/// `index` (the run's localization index) when given.
pub fn export(
    db: &Database,
    source: Source,
    frames: &[TaggedFrame],
    index: Option<&LocalizationIndex>,
    dir: &Path,
) -> Result<ColmapSummary, ExportError> {
    let intrinsics = db.intrinsics()?;
    let camera_of: HashMap<u8, i64> = db
        .sensors()?
        .into_iter()
        .map(|s| (s.sensor, s.intrinsics_id))
        .collect();
    let lens_of: HashMap<i64, Intrinsics> =
        intrinsics.iter().map(|r| (r.id, r.intrinsics)).collect();
    // The index's images by (frame, sensor).
    let indexed: HashMap<(u64, u8), usize> = index
        .map(|ix| {
            ix.images()
                .iter()
                .enumerate()
                .map(|(i, im)| ((im.frame_id, im.sensor), i))
                .collect()
        })
        .unwrap_or_default();
    let mut image_lines = Vec::with_capacity(frames.len());
    let mut points2d = Vec::with_capacity(frames.len());
    let mut keypoint_points: Vec<String> = Vec::new();
    let mut images_with_points = 0;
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
        let mut line = String::new();
        if let (Some(ix), Some(&i), Some(lens)) = (
            index,
            indexed.get(&(t.frame.frame_id, t.frame.sensor)),
            lens_of.get(&camera_id),
        ) {
            let im = ix.images()[i];
            let first = im.first_keypoint;
            let mut observed = 0usize;
            for (j, kp) in ix.keypoints(i).iter().enumerate() {
                let Some([x, y, z]) = kp.point_e() else {
                    continue;
                };
                // The rectified pixel's ray, through the recorded image's lens.
                let ray = [
                    (f64::from(kp.x) - im.cx) / im.fx,
                    (f64::from(kp.y) - im.cy) / im.fy,
                    1.0,
                ];
                let Some([u, v]) = lens.project(ray) else {
                    continue;
                };
                let id = FIRST_KEYPOINT_POINT_ID + first + j as u64;
                if !line.is_empty() {
                    line.push(' ');
                }
                line.push_str(&format!("{} {} {id}", u + 0.5, v + 0.5));
                keypoint_points.push(format!(
                    "{id} {x} {y} {z} 200 200 200 0 {} {observed}",
                    k + 1
                ));
                observed += 1;
            }
            if observed > 0 {
                images_with_points += 1;
            }
        }
        points2d.push(line);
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
            "# Number of images: {}, mean observations per image: {}",
            image_lines.len(),
            keypoint_points.len() as f64 / image_lines.len().max(1) as f64
        )?;
        writeln!(w, "# truthcart geo-tags, source: {source}")?;
        match index {
            Some(_) => writeln!(
                w,
                "# {images_with_points} of {} images (those of the localization index) have \
                 POINTS2D: their keypoints with a LIDAR point",
                image_lines.len()
            )?,
            None => writeln!(w, "# no localization index: POINTS2D lines are empty")?,
        }
        for (line, obs) in image_lines.iter().zip(&points2d) {
            writeln!(w, "{line}")?;
            writeln!(w, "{obs}")?;
        }
        Ok(())
    })?;
    write_file(&dir.join("points3D.txt"), |w| {
        writeln!(w, "# 3D point list with one line of data per point:")?;
        writeln!(
            w,
            "#   POINT3D_ID, X, Y, Z, R, G, B, ERROR, TRACK[] as (IMAGE_ID, POINT2D_IDX)"
        )?;
        let n = points.len() + keypoint_points.len();
        writeln!(
            w,
            "# Number of points: {n}, mean track length: {}",
            keypoint_points.len() as f64 / n.max(1) as f64
        )?;
        writeln!(
            w,
            "# truthcart landmarks (ArUco marker centres, IDs below {FIRST_KEYPOINT_POINT_ID}), \
             source: {source}; then the localization index's keypoints with a LIDAR point"
        )?;
        for p in points.iter().chain(&keypoint_points) {
            writeln!(w, "{p}")?;
        }
        Ok(())
    })?;
    Ok(ColmapSummary {
        cameras: intrinsics.len(),
        images: image_lines.len(),
        points: points.len() + keypoint_points.len(),
        images_with_points,
    })
}
