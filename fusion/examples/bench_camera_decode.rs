//! Camera decode cost on one core: JPEG decode + demosaic of a full six-sensor Ladybug3 frame
//! (a textured scene with a marker on each sensor, encoded the way the camera does it), and of
//! the one marker-facing sensor fusion decodes every frame. `scripts/bench-camera` runs it.
//!
//! Usage: cargo run --release -p fusion --example bench_camera_decode

use fusion::camera::encode::{encode_frame, encode_sensor};
use fusion::camera::{BayerPattern, DecodeParams, Decoder};
use hal::ladybug::frame::ImageInfo;
use hal::ladybug::{Mode, SENSORS, SENSOR_HEIGHT, SENSOR_WIDTH};
use opencv::core::{Mat, Rect, Scalar, CV_8UC3};
use opencv::prelude::*;
use opencv::{aruco, imgproc};

const W: i32 = SENSOR_WIDTH as i32;

/// A white image with ArUco 6x6_250 marker `id` (`side` px) at (`x`, `y`).
fn marker_scene(id: i32, side: i32, x: i32, y: i32, h: i32) -> opencv::Result<Mat> {
    let dict = aruco::get_predefined_dictionary(aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250)?;
    let mut marker = Mat::default();
    aruco::draw_marker(&dict, id, side, &mut marker, 1)?;
    let mut marker_bgr = Mat::default();
    imgproc::cvt_color(&marker, &mut marker_bgr, imgproc::COLOR_GRAY2BGR, 0)?;
    let mut scene = Mat::new_rows_cols_with_default(h, W, CV_8UC3, Scalar::all(255.0))?;
    let mut roi = Mat::roi_mut(&mut scene, Rect::new(x, y, side, side))?;
    marker_bgr.copy_to(&mut roi)?;
    Ok(scene)
}

fn info(seq: u32) -> ImageInfo {
    ImageInfo {
        version: 2,
        sequence_id: seq,
        time_seconds: 1_700_000_000,
        ..Default::default()
    }
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    // Six textured scenes: mid-grey noise, lightly blurred (a busy indoor scene compresses
    // to ~100-200 kB per plane at quality 80), with a marker on each.
    let mut scenes = Vec::new();
    for s in 0..SENSORS {
        let mut noise =
            Mat::new_rows_cols_with_default(SENSOR_HEIGHT as i32, W, CV_8UC3, Scalar::all(0.0))?;
        opencv::core::randn(&mut noise, &Scalar::all(128.0), &Scalar::all(40.0))?;
        let mut scene = Mat::default();
        imgproc::gaussian_blur_def(&noise, &mut scene, opencv::core::Size::new(3, 3), 0.8)?;
        let marker = marker_scene(
            s as i32,
            300,
            200 + 150 * s as i32,
            300,
            SENSOR_HEIGHT as i32,
        )?;
        let roi = Rect::new(150 + 150 * s as i32, 250, 400, 400);
        let src = Mat::roi(&marker, roi)?;
        let mut dst = Mat::roi_mut(&mut scene, roi)?;
        src.copy_to(&mut dst)?;
        scenes.push(scene);
    }
    let images: [Option<&Mat>; SENSORS] = std::array::from_fn(|s| Some(&scenes[s]));
    let params = DecodeParams::default();
    let mut bytes = Vec::new();
    encode_frame(&images, &params, Mode::Jpeg, 80, 0, &info(1), &mut bytes)?;
    opencv::core::set_num_threads(1)?;
    let mut decoder = Decoder::new(params)?;
    let mut bgr = Mat::default();
    let n = 10;
    let t = std::time::Instant::now();
    for _ in 0..n {
        for s in 0..SENSORS {
            decoder.bgr(&bytes, Mode::Jpeg, s, &mut bgr)?;
        }
    }
    let full_ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let t = std::time::Instant::now();
    for _ in 0..n {
        decoder.bgr(&bytes, Mode::Jpeg, 1, &mut bgr)?;
    }
    let one_ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let t = std::time::Instant::now();
    for _ in 0..n {
        decoder.mosaic(&bytes, Mode::Jpeg, 1)?;
    }
    let mosaic_ms = t.elapsed().as_secs_f64() * 1e3 / n as f64;
    let quarters: Vec<Vec<u8>> = encode_sensor(&scenes[0], BayerPattern::Rggb, 80)?.into();
    println!(
        "frame {} bytes (q80, planes ~{} B): 6 sensors decode+demosaic {full_ms:.1} ms/frame ({:.1} frames/s on one core); \
         one sensor {one_ms:.1} ms (JPEG decode + interleave {mosaic_ms:.1} ms, demosaic {:.1} ms)",
        bytes.len(),
        quarters[0].len(),
        1e3 / full_ms,
        one_ms - mosaic_ms
    );
    Ok(())
}
