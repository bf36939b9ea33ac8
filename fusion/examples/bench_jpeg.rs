//! The simulator's JPEG encoder (libjpeg-turbo's TurboJPEG API, sim::camera::jpeg)
//! against OpenCV's imencode (libjpeg-turbo's libjpeg API on Debian) and the pure-Rust
//! jpeg-encoder crate (the alternative that was measured and rejected), on the same Bayer
//! planes of a simulated frame, in the same run, interleaved.
//! `cargo run --release -p fusion --example bench_jpeg [-- WIDTH HEIGHT REPS]`

use hal::ladybug::frame::Frame;
use hal::ladybug::{PLANES, SENSORS};
use opencv::core::{Mat, Vector};
use opencv::imgcodecs;
use opencv::prelude::*;
use sim::camera::{CameraSimConfig, CameraSimulator};
use sim::{HostTimeline, Trajectory, TrajectoryConfig, World};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    let w: u32 = args.get(1).map_or(Ok(1616), |s| s.parse())?;
    let h: u32 = args.get(2).map_or(Ok(1232), |s| s.parse())?;
    let reps: usize = args.get(3).map_or(Ok(5), |s| s.parse())?;
    let world = World::thesis_hallway();
    let trajectory = Trajectory::new(&world.path, &TrajectoryConfig::default())?;
    let cfg = config::Config::default();
    let head = rig::head_model(&cfg.camera, w, h);
    let mut sim = CameraSimulator::new(
        &world,
        trajectory,
        head,
        CameraSimConfig::default(),
        HostTimeline::default(),
        0.934,
        None,
    )?;
    let (bytes, _) = sim.render_frame(300)?;
    let frame = Frame::new_checked(bytes.to_vec())?;
    // The 24 planes as raw gray images (decoded once).
    let mut planes: Vec<Mat> = Vec::new();
    for cam in 0..SENSORS {
        for k in 0..PLANES {
            let jpeg = frame
                .plane(cam, k)
                .ok_or_else(|| anyhow::anyhow!("plane"))?;
            planes.push(imgcodecs::imdecode(
                &Mat::from_slice(jpeg)?,
                imgcodecs::IMREAD_GRAYSCALE,
            )?);
        }
    }
    let (pw, ph) = (planes[0].cols() as u16, planes[0].rows() as u16);
    let raw: Vec<Vec<u8>> = planes
        .iter()
        .map(|p| p.data_bytes().map(|b| b.to_vec()))
        .collect::<opencv::Result<_>>()?;

    let params = Vector::from_slice(&[imgcodecs::IMWRITE_JPEG_QUALITY, 85]);
    let (mut rust_s, mut cv_s, mut rust_bytes, mut cv_bytes) = (0.0, 0.0, 0usize, 0usize);
    let (mut tj_s, mut tj_bytes) = (0.0, 0usize);
    let mut out = Vec::new();
    let mut buf = Vector::<u8>::new();
    let mut tj = sim::camera::jpeg::GrayJpegEncoder::new()?;
    for _ in 0..reps {
        // Interleave the three so that machine noise hits all alike.
        let t = std::time::Instant::now();
        for p in &raw {
            tj.encode(p, pw as usize, ph as usize, 85, &mut out)?;
            tj_bytes += out.len();
        }
        tj_s += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        for p in &raw {
            out.clear();
            jpeg_encoder::Encoder::new(&mut out, 85).encode(
                p,
                pw,
                ph,
                jpeg_encoder::ColorType::Luma,
            )?;
            rust_bytes += out.len();
        }
        rust_s += t.elapsed().as_secs_f64();
        let t = std::time::Instant::now();
        for p in &planes {
            imgcodecs::imencode(".jpg", p, &mut buf, &params)?;
            cv_bytes += buf.len();
        }
        cv_s += t.elapsed().as_secs_f64();
    }
    let n = (reps * raw.len()) as f64;
    println!(
        "RESULT {w}x{h} images, {pw}x{ph} planes, quality 85, ms/plane (KB): simulator (TurboJPEG) \
         {:.3} ({:.0}), OpenCV imencode {:.3} ({:.0}), jpeg-encoder {:.3} ({:.0}); \
         simulator/OpenCV time {:.2}x, jpeg-encoder/OpenCV {:.2}x",
        tj_s / n * 1e3,
        tj_bytes as f64 / n / 1e3,
        cv_s / n * 1e3,
        cv_bytes as f64 / n / 1e3,
        rust_s / n * 1e3,
        rust_bytes as f64 / n / 1e3,
        tj_s / cv_s,
        rust_s / cv_s
    );
    Ok(())
}
