//! The simulated Ladybug3 against OpenCV: frames rendered from the moving cart, decoded by
//! the fusion decoder like real frames, and searched for ArUco markers. Every marker that is
//! in view and unoccluded must be found, with its corners within 1 px of where the true
//! sensor pose and intrinsics project the true corners.

use config::ArucoDictionary;
use fusion::camera::{DecodeParams, Decoder};
use fusion::markers::MarkerDetector;
use hal::frames::PlanarPose;
use hal::ladybug::Mode;
use hal::ladybug::SensorModel;
use opencv::core::Mat;
use sim::camera::{CameraSimConfig, CameraSimulator};
use sim::{HostTimeline, RayCaster, Trajectory, TrajectoryConfig, World};

const W: u32 = 808;
const H: u32 = 616;
/// The platform origin's height (the LIDAR centre, at the markers' height).
const PLATFORM_HEIGHT_M: f64 = 0.934;
/// Sensor s1, the one facing the markers.
const S1: usize = 1;

/// The four corners of a marker's black square in E, OpenCV's order (top-left, top-right,
/// bottom-right, bottom-left as printed, seen from the front).
fn marker_corners(world: &World, id: u32) -> [[f64; 3]; 4] {
    let m = world.marker(id).expect("marker");
    let c = world.marker_centre_m(m);
    let right = [-m.normal[1], m.normal[0]];
    let h = m.side_m / 2.0;
    let at = |r: f64, up: f64| [c[0] + r * right[0], c[1] + r * right[1], c[2] + up];
    [at(-h, h), at(h, h), at(h, -h), at(-h, -h)]
}

/// Whether a marker should be detectable in sensor `s`: all corners inside the image with a
/// margin, facing the sensor within 60 degrees, at least 16 px across, and nothing in
/// front of any corner.
fn expected_visible(
    world: &World,
    caster: &RayCaster,
    sensor: &SensorModel,
    pose: PlanarPose,
    id: u32,
) -> Option<[[f64; 2]; 4]> {
    let m = world.marker(id)?;
    let (_, centre) = sensor.pose_in_e(pose, world.floor_z_m + PLATFORM_HEIGHT_M);
    let c = world.marker_centre_m(m);
    let to_cam = [centre[0] - c[0], centre[1] - c[1], centre[2] - c[2]];
    let dist = (to_cam[0].powi(2) + to_cam[1].powi(2) + to_cam[2].powi(2)).sqrt();
    let cos = (to_cam[0] * m.normal[0] + to_cam[1] * m.normal[1]) / dist;
    if cos < 60f64.to_radians().cos() {
        return None;
    }
    let corners = marker_corners(world, id);
    let mut px = [[0.0; 2]; 4];
    for (p, corner) in px.iter_mut().zip(corners) {
        *p = sensor.project(pose, world.floor_z_m + PLATFORM_HEIGHT_M, corner)?;
        let margin = 8.0;
        if p[0] < margin || p[1] < margin || p[0] > W as f64 - margin || p[1] > H as f64 - margin {
            return None;
        }
        let d = [
            corner[0] - centre[0],
            corner[1] - centre[1],
            corner[2] - centre[2],
        ];
        let len = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
        let hit = caster.cast(centre, [d[0] / len, d[1] / len, d[2] / len], len + 1.0)?;
        if hit.t_m < len - 0.01 {
            return None;
        }
    }
    let side = (px[0][0] - px[1][0]).hypot(px[0][1] - px[1][1]);
    (side >= 16.0).then_some(px)
}

#[test]
fn every_visible_marker_is_detected_within_a_pixel_of_the_truth() {
    let world = World::thesis_hallway();
    let caster = RayCaster::new(&world);
    let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default()).expect("path");
    let first_loop_end = trajectory.loop_boundaries_s()[1];
    let cfg = config::Config::default();
    let head = rig::head_model(&cfg.camera, W, H);
    let s1 = head.sensors[S1];
    let mut sim = CameraSimulator::new(
        &world,
        trajectory.clone(),
        head,
        CameraSimConfig::default(),
        HostTimeline::default(),
        PLATFORM_HEIGHT_M,
        None,
    )
    .expect("simulator");
    let mut decoder = Decoder::new(DecodeParams {
        plane_size: Some((W as usize / 2, H as usize / 2)),
        ..DecodeParams::default()
    })
    .expect("decoder");
    let mut detector = MarkerDetector::new(ArucoDictionary::default()).expect("detector");

    // For each marker: the moment in the first loop its centre is nearest the middle of s1's
    // image, and frames 0.4 s before and after (oblique views).
    let mut frames = Vec::new();
    for m in &world.markers {
        let c = world.marker_centre_m(m);
        let best = (0..(first_loop_end / 0.05) as usize)
            .map(|i| i as f64 * 0.05)
            .filter_map(|t| {
                let pose = trajectory.pose_at(t);
                let p = s1.project(pose, PLATFORM_HEIGHT_M, c)?;
                let d = (pose.x_m - c[0]).hypot(pose.y_m - c[1]);
                (d < 3.0).then_some((t, (p[0] - s1.lens.cx).abs()))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1));
        let (t, _) = best.unwrap_or_else(|| panic!("marker {} never faces s1", m.id));
        let k = sim.frame_at_or_after(t);
        frames.extend([k.saturating_sub(4), k, k + 4]);
    }
    frames.sort_unstable();
    frames.dedup();

    let (mut expected_total, mut worst_px) = (0, 0.0f64);
    let mut bgr = Mat::default();
    for k in frames {
        let (bytes, truth) = sim.render_frame(k).expect("render");
        let bytes = bytes.to_vec();
        decoder
            .bgr(&bytes, Mode::Jpeg, S1, &mut bgr)
            .expect("decode s1");
        let found = detector.detect(&bgr).expect("detect");
        for d in &found {
            assert!(
                world.marker(d.id).is_some(),
                "frame {k}: detected id {} is not in the world",
                d.id
            );
        }
        for m in &world.markers {
            let Some(truth_px) = expected_visible(&world, &caster, &s1, truth.pose, m.id) else {
                continue;
            };
            expected_total += 1;
            let d = found.iter().find(|d| d.id == m.id).unwrap_or_else(|| {
                panic!(
                    "frame {k} (t = {:.2} s): marker {} is in view at {truth_px:?} but not detected \
                     (found {:?})",
                    truth.exposure_s,
                    m.id,
                    found.iter().map(|d| d.id).collect::<Vec<_>>()
                )
            });
            for (i, (got, want)) in d.corners.iter().zip(truth_px).enumerate() {
                let e = (got[0] - want[0]).hypot(got[1] - want[1]);
                worst_px = worst_px.max(e);
                assert!(
                    e <= 1.0,
                    "frame {k}: marker {} corner {i} at {got:?}, truth {want:?} ({e:.2} px off)",
                    m.id
                );
            }
        }
    }
    eprintln!("{expected_total} marker sightings checked, worst corner error {worst_px:.3} px");
    assert!(
        expected_total >= 24,
        "only {expected_total} sightings were expected"
    );
}
