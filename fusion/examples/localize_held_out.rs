//! The matching stage on held-out database frames: geo-tagged frames the index did not keep,
//! used as queries with their final geo-tag as the reference. Reports, per query, whether
//! the best retrieved image is of the same place, how many 2D-3D correspondences came out and
//! how many of them reproject within 3 px at the reference pose, and the time per stage.
//!
//! Usage: cargo run --release -p fusion --example localize_held_out -- RUN_DIR [N] [--upscale]
//! (`--upscale`: each query resized to 1920 px wide first, the cost of a 1080p phone image).

use std::collections::HashSet;
use std::path::PathBuf;

use fusion::camera::{DecodeParams, Intrinsics};
use fusion::database::{Database, Source};
use fusion::localize::images::ImageReader;
use fusion::localize::{LocalizationIndex, MatchOptions, QueryMatcher};
use fusion::markers::MarkerDetector;
use hal::record::{FrameStore, RunDir};
use nalgebra::{Point3, Vector3};
use opencv::core::Size;
use opencv::imgproc;
use opencv::prelude::*;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let run_dir = PathBuf::from(args.first().ok_or("usage: RUN_DIR [N] [--upscale]")?);
    let n: usize = args.get(1).and_then(|a| a.parse().ok()).unwrap_or(40);
    let upscale = args.iter().any(|a| a == "--upscale");
    opencv::core::set_num_threads(1)?;
    let run = RunDir::new(&run_dir);
    let db = Database::open(&run.database())?;
    let cfg = config::Config::load(run.run_toml())?;
    let index = LocalizationIndex::open(&run_dir)?;
    let indexed: HashSet<(u64, u8)> = index
        .images()
        .iter()
        .map(|i| (i.frame_id, i.sensor))
        .collect();
    let lens = {
        let rows = db.intrinsics()?;
        let mut m = std::collections::HashMap::new();
        for s in db.sensors()? {
            if let Some(r) = rows.iter().find(|r| r.id == s.intrinsics_id) {
                m.insert(s.sensor, r.intrinsics);
            }
        }
        m
    };
    let frames: Vec<_> = db
        .tagged_frames(Source::Final)?
        .into_iter()
        .filter(|t| t.frame.sensor < 5 && !indexed.contains(&(t.frame.frame_id, t.frame.sensor)))
        .collect();
    let store = FrameStore::open(&run.camera_dir())?;
    let mut reader = ImageReader::new(DecodeParams::configured(&cfg.camera))?;
    let detector = MarkerDetector::new(cfg.markers.dictionary)?;
    let mut matcher = QueryMatcher::new(&index, MatchOptions::default(), Some(detector))?;
    let step = (frames.len() / n.max(1)).max(1);
    let (mut same_place, mut total, mut good_queries) = (0, 0, 0);
    let mut times = [0.0f64; 4];
    println!("frame sensor keypoints top1_dist_m top1_angle_deg corr within3px markers features_ms retrieval_ms matching_ms markers_ms");
    for t in frames.iter().step_by(step).take(n) {
        let Some(l) = lens.get(&t.frame.sensor) else {
            continue;
        };
        let (image, cam) = reader.read(&store, &t.frame, l)?;
        let k = cam.camera_matrix;
        let mut camera =
            Intrinsics::pinhole(cam.width, cam.height, k[0][0], k[1][1], k[0][2], k[1][2]);
        let mut query = image.try_clone()?;
        if upscale {
            let s = 1920.0 / f64::from(cam.width);
            let size = Size::new(1920, (f64::from(cam.height) * s).round() as i32);
            imgproc::resize(image, &mut query, size, 0.0, 0.0, imgproc::INTER_LINEAR)?;
            camera = Intrinsics::pinhole(
                1920,
                size.height as u32,
                camera.fx * s,
                camera.fy * s,
                (camera.cx + 0.5) * s - 0.5,
                (camera.cy + 0.5) * s - 0.5,
            );
        }
        let m = matcher.match_image(&query, &camera)?;
        let pose = t.pose.environment_from_sensor;
        let (dist, angle) = m
            .candidates
            .first()
            .map(|c| {
                let im = index.images()[c.image as usize].pose.isometry();
                let d = (im.translation.vector - pose.translation.vector).norm();
                let a = (im.rotation * Vector3::z())
                    .angle(&(pose.rotation * Vector3::z()))
                    .to_degrees();
                (d, a)
            })
            .unwrap_or((f64::NAN, f64::NAN));
        let inv = pose.inverse();
        let within = m
            .correspondences
            .iter()
            .filter(|c| {
                let p = inv * Point3::from(c.point_e);
                p.z > 0.0 && {
                    let u = camera.fx * p.x / p.z + camera.cx;
                    let v = camera.fy * p.y / p.z + camera.cy;
                    (u - c.pixel[0]).hypot(v - c.pixel[1]) < 3.0
                }
            })
            .count();
        total += 1;
        same_place += usize::from(dist < 1.5 && angle < 30.0);
        good_queries += usize::from(within >= 20);
        let tm = m.times;
        for (acc, v) in
            times
                .iter_mut()
                .zip([tm.features_s, tm.retrieval_s, tm.matching_s, tm.markers_s])
        {
            *acc += v;
        }
        println!(
            "{} s{} {} {:.2} {:.1} {} {} {:?} {:.1} {:.1} {:.1} {:.1}",
            t.frame.frame_id,
            t.frame.sensor,
            m.keypoints,
            dist,
            angle,
            m.correspondences.len(),
            within,
            m.markers,
            tm.features_s * 1e3,
            tm.retrieval_s * 1e3,
            tm.matching_s * 1e3,
            tm.markers_s * 1e3
        );
    }
    let per = |v: f64| v / total.max(1) as f64 * 1e3;
    println!(
        "queries {total}: top-1 of the same place (1.5 m, 30 deg) {same_place}, with >= 20 correct \
         correspondences {good_queries}; mean ms: features {:.1}, retrieval {:.1}, matching {:.1}, markers {:.1}",
        per(times[0]),
        per(times[1]),
        per(times[2]),
        per(times[3])
    );
    Ok(())
}
