//! Renders simulated Ladybug3 frames where marker 1 faces sensor s1, decodes them with the
//! fusion decoder and writes every sensor's image as PNG: a look at what the simulator makes.
//! `cargo run --release -p fusion --example sim_camera_look -- OUT_DIR [WIDTH HEIGHT]`

use fusion::camera::{DecodeParams, Decoder};
use hal::ladybug::Mode;
use opencv::core::Vector;
use opencv::imgcodecs;
use sim::camera::{CameraSimConfig, CameraSimulator};
use sim::{HostTimeline, Trajectory, TrajectoryConfig, World};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let out = std::path::PathBuf::from(args.get(1).map_or("/tmp/simcam", |s| s.as_str()));
    let w: u32 = args.get(2).map_or(Ok(808), |s| s.parse())?;
    let h: u32 = args.get(3).map_or(Ok(616), |s| s.parse())?;
    std::fs::create_dir_all(&out)?;
    let world = World::thesis_hallway();
    let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default())?;
    // The first time the cart passes x = 3 (marker 1) going West.
    let t = (0..20000)
        .map(|i| i as f64 * 0.01)
        .find(|&t| {
            let p = trajectory.pose_at(t);
            (p.x_m - 3.0).abs() < 0.02 && p.yaw_rad.cos() > 0.9
        })
        .unwrap_or(10.0);
    let cfg = config::Config::default();
    let head = rig::head_model(&cfg.camera, w, h);
    let mut sim = CameraSimulator::new(
        &world,
        trajectory,
        head,
        CameraSimConfig {
            threads: std::env::var("THREADS")
                .ok()
                .and_then(|t| t.parse().ok())
                .unwrap_or(0),
            ..CameraSimConfig::default()
        },
        HostTimeline::default(),
        0.934,
        None,
    )?;
    let k = sim.frame_at_or_after(t);
    let mut decoder = Decoder::new(DecodeParams {
        plane_size: Some((w as usize / 2, h as usize / 2)),
        ..DecodeParams::default()
    })?;
    let started = std::time::Instant::now();
    let n = 10;
    for i in 0..n {
        let (bytes, truth) = sim.render_frame(k + i)?;
        if i == 0 {
            println!(
                "frame {} at t = {:.3} s, {} bytes, pose {:?}",
                truth.index, truth.exposure_s, truth.len, truth.pose
            );
            let bytes = bytes.to_vec();
            for s in 0..6 {
                let mut bgr = opencv::core::Mat::default();
                decoder.bgr(&bytes, Mode::Jpeg, s, &mut bgr)?;
                imgcodecs::imwrite(
                    out.join(format!("s{s}.png")).to_string_lossy().as_ref(),
                    &bgr,
                    &Vector::new(),
                )?;
            }
        }
    }
    let per = started.elapsed().as_secs_f64() / n as f64;
    println!(
        "{w}x{h}: {:.1} ms per six-sensor frame ({:.2}x real time at 10 fps)",
        per * 1e3,
        0.1 / per
    );
    Ok(())
}
