//! Ladybug3 frames through the HAL layout and OpenCV: rendered scenes are turned into frames
//! the way the camera makes them (Bayer sampling, four planes, one JPEG each, the HAL
//! emitter), then parsed, decoded and checked: colours come back, an ArUco marker on sensor
//! s1 is found, damage gives typed errors, rectification undoes distortion.

// test code: a panic is the failure report (the helpers only build OpenCV test scenes)
#![allow(clippy::unwrap_used)]

use fusion::camera::encode::{encode_frame, mosaic_from_bgr, planes_from_mosaic};
use fusion::camera::{BayerPattern, DecodeParams, Decoder, Intrinsics, Rectifier, RectifierCache};
use hal::ladybug::frame::{self, Frame, ImageInfo, Repr};
use hal::ladybug::raw::{emit_raw, RawMode};
use hal::ladybug::{CycleTime, ErrorKind, Mode, SENSORS, SENSOR_HEIGHT, SENSOR_WIDTH, SLOTS};
use opencv::core::{Mat, Point, Point2f, Rect, Scalar, Vector, CV_8UC1, CV_8UC3};
use opencv::prelude::*;
use opencv::{aruco, imgproc};

const W: i32 = SENSOR_WIDTH as i32;

fn white(h: i32) -> Mat {
    Mat::new_rows_cols_with_default(h, W, CV_8UC3, Scalar::all(255.0)).unwrap()
}

/// A white image with ArUco 6x6_250 marker `id` (`side` px, plus its white quiet zone) drawn
/// with its top-left corner at (`x`, `y`).
fn marker_scene(id: i32, side: i32, x: i32, y: i32, h: i32) -> Mat {
    let dict =
        aruco::get_predefined_dictionary(aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    let mut marker = Mat::default();
    aruco::draw_marker(&dict, id, side, &mut marker, 1).unwrap();
    let mut marker_bgr = Mat::default();
    imgproc::cvt_color(&marker, &mut marker_bgr, imgproc::COLOR_GRAY2BGR, 0).unwrap();
    let mut scene = white(h);
    let mut roi = Mat::roi_mut(&mut scene, Rect::new(x, y, side, side)).unwrap();
    marker_bgr.copy_to(&mut roi).unwrap();
    scene
}

fn detect(image: &Mat) -> (Vec<i32>, Vec<Vec<Point2f>>) {
    let dict =
        aruco::get_predefined_dictionary(aruco::PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    let params = aruco::DetectorParameters::create().unwrap();
    let mut corners = Vector::<Vector<Point2f>>::new();
    let mut ids = Vector::<i32>::new();
    let mut rejected = Vector::<Vector<Point2f>>::new();
    aruco::detect_markers(image, &dict, &mut corners, &mut ids, &params, &mut rejected).unwrap();
    (ids.to_vec(), corners.iter().map(|c| c.to_vec()).collect())
}

fn info(seq: u32) -> ImageInfo {
    ImageInfo {
        version: 2,
        sequence_id: seq,
        time_seconds: 1_700_000_000,
        ..Default::default()
    }
}

#[test]
fn marker_on_s1_survives_bayer_jpeg_frame_and_back() {
    let scene = marker_scene(7, 400, 600, 400, SENSOR_HEIGHT as i32);
    // Sanity: the rendered scene itself is detectable.
    assert_eq!(detect(&scene).0, vec![7]);

    // The camera: RGGB mosaic, four planes, each a grayscale JPEG, s1's planes in its slots.
    let params = DecodeParams::default();
    let mosaic = mosaic_from_bgr(&scene, BayerPattern::Rggb).unwrap();
    let planes = planes_from_mosaic(&mosaic).unwrap();
    assert_eq!((planes[0].cols(), planes[0].rows()), (808, 616));
    let jpegs: Vec<Vec<u8>> = planes
        .iter()
        .map(|p| fusion::camera::decode::encode_jpeg(p, 90).unwrap())
        .collect();
    // Each plane is a grayscale JFIF image, as the camera sends.
    assert_eq!(&jpegs[0][..4], &[0xFF, 0xD8, 0xFF, 0xE0]);
    assert_eq!(&jpegs[0][6..10], b"JFIF");
    let mut by_slot: [&[u8]; SLOTS] = [&[]; SLOTS];
    for (k, j) in jpegs.iter().enumerate() {
        by_slot[frame::slot(params.buffer_index[1] as usize, k)] = j;
    }
    let stamp = CycleTime::from_parts(42, 1000, 0).unwrap().raw();
    let mut bytes = Vec::new();
    let repr = frame::emit_frame(stamp, &info(99), &by_slot, &mut bytes).unwrap();

    // The consumer: view, Repr, decode, detect.
    let view = Frame::new_checked(&bytes[..]).unwrap();
    assert_eq!(Repr::parse(&view).unwrap(), repr);
    assert_eq!(view.sequence_id(), 99);
    assert_eq!(view.cycle_time(), CycleTime::from_parts(42, 1000, 0));
    view.probe_planes(Some(Mode::Jpeg.plane_size())).unwrap();
    let mut decoder = Decoder::new(params).unwrap();
    let mut bgr = Mat::default();
    decoder.bgr(&bytes, Mode::Jpeg, 1, &mut bgr).unwrap();
    assert_eq!(
        (bgr.cols(), bgr.rows(), bgr.typ()),
        (W, SENSOR_HEIGHT as i32, CV_8UC3)
    );
    let (ids, corners) = detect(&bgr);
    assert_eq!(ids, vec![7], "marker 7 found on s1");
    // Where it was drawn, to within a couple of pixels.
    let c = &corners[0];
    let (mx, my) = (
        c.iter().map(|p| p.x).sum::<f32>() / 4.0,
        c.iter().map(|p| p.y).sum::<f32>() / 4.0,
    );
    assert!(
        (mx - 800.0).abs() < 3.0 && (my - 600.0).abs() < 3.0,
        "centre ({mx}, {my})"
    );

    // The other sensors are absent: a typed error, not a panic or a black image.
    let e = decoder.bgr(&bytes, Mode::Jpeg, 0, &mut bgr).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::MissingPlane, "{e}");
}

#[test]
fn colours_survive_the_round_trip_for_every_pattern_and_sensor_mapping() {
    // Three saturated patches: blue, green, red (BGR order), large enough for JPEG.
    let mut scene = white(SENSOR_HEIGHT as i32);
    let patches = [
        (Scalar::new(255.0, 0.0, 0.0, 0.0), 100),
        (Scalar::new(0.0, 255.0, 0.0, 0.0), 600),
        (Scalar::new(0.0, 0.0, 255.0, 0.0), 1100),
    ];
    for (colour, x) in patches {
        imgproc::rectangle(
            &mut scene,
            Rect::new(x, 400, 300, 300),
            colour,
            -1,
            imgproc::LINE_8,
            0,
        )
        .unwrap();
    }
    for bayer in BayerPattern::ALL {
        let params = DecodeParams {
            buffer_index: [5, 3, 1, 0, 2, 4],
            bayer,
            plane_size: None,
        };
        let mut images: [Option<&Mat>; SENSORS] = [None; SENSORS];
        images[2] = Some(&scene);
        let mut bytes = Vec::new();
        encode_frame(&images, &params, Mode::Jpeg, 95, 0, &info(1), &mut bytes).unwrap();
        // s2 sits at buffer position 1.
        assert!(Frame::new_checked(&bytes[..])
            .unwrap()
            .plane(1, 0)
            .is_some());
        let mut decoder = Decoder::new(params).unwrap();
        let mut bgr = Mat::default();
        decoder.bgr(&bytes, Mode::Jpeg, 2, &mut bgr).unwrap();
        for (channel, (_, x)) in patches.iter().enumerate() {
            let px = *bgr.at_2d::<opencv::core::Vec3b>(550, x + 150).unwrap();
            for c in 0..3 {
                if c == channel {
                    assert!(px[c] > 200, "{bayer}: patch {channel} channel {c} = {px:?}");
                } else {
                    assert!(px[c] < 60, "{bayer}: patch {channel} channel {c} = {px:?}");
                }
            }
        }
        // Decoding with the wrong pattern swaps colours: the parameter matters.
        let wrong = BayerPattern::ALL
            .into_iter()
            .find(|&p| p.channel_at(0, 0) != bayer.channel_at(0, 0))
            .unwrap();
        let mut d2 = Decoder::new(DecodeParams {
            bayer: wrong,
            ..params
        })
        .unwrap();
        d2.bgr(&bytes, Mode::Jpeg, 2, &mut bgr).unwrap();
        let px = *bgr.at_2d::<opencv::core::Vec3b>(550, 1250).unwrap();
        assert!(
            px[2] < 200 || px[0] > 60 || px[1] > 60,
            "{bayer} read as {wrong}: {px:?}"
        );
    }
}

#[test]
fn half_height_and_raw_frames_decode() {
    let h = (SENSOR_HEIGHT / 2) as i32;
    let scene = marker_scene(7, 240, 700, 30, h);
    let params = DecodeParams::default();
    let mut images: [Option<&Mat>; SENSORS] = [None; SENSORS];
    images[1] = Some(&scene);
    let mut bytes = Vec::new();
    encode_frame(
        &images,
        &params,
        Mode::JpegHalfHeight,
        90,
        0,
        &info(5),
        &mut bytes,
    )
    .unwrap();
    let mut decoder = Decoder::new(params).unwrap();
    let mut bgr = Mat::default();
    decoder
        .bgr(&bytes, Mode::JpegHalfHeight, 1, &mut bgr)
        .unwrap();
    assert_eq!((bgr.cols(), bgr.rows()), (W, h));
    assert_eq!(detect(&bgr).0, vec![7]);
    // The wrong mode for the planes is a size error.
    let e = decoder.bgr(&bytes, Mode::Jpeg, 1, &mut bgr).unwrap_err();
    assert_eq!(e.kind(), ErrorKind::CorruptJpeg, "{e}");

    // Raw FORMAT7_2: the mosaic is stacked as is.
    let mosaic = mosaic_from_bgr(&scene, BayerPattern::Rggb).unwrap();
    let m = mosaic.data_bytes().unwrap();
    let blank = vec![0u8; RawMode::HalfHeight.sensor_len()];
    let mut sensors: [&[u8]; SENSORS] = [&blank; SENSORS];
    sensors[1] = m;
    let mut raw = Vec::new();
    emit_raw(RawMode::HalfHeight, &sensors, None, &mut raw);
    decoder.bgr(&raw, Mode::RawHalfHeight, 1, &mut bgr).unwrap();
    assert_eq!(detect(&bgr).0, vec![7]);
    let e = decoder
        .bgr(&raw[..1000], Mode::RawHalfHeight, 1, &mut bgr)
        .unwrap_err();
    assert_eq!(e.kind(), ErrorKind::Truncated);
}

#[test]
fn corrupt_jpeg_data_is_a_typed_error() {
    let scene = white(SENSOR_HEIGHT as i32);
    let params = DecodeParams::default();
    let mut images: [Option<&Mat>; SENSORS] = [None; SENSORS];
    images[0] = Some(&scene);
    let mut bytes = Vec::new();
    let repr = encode_frame(&images, &params, Mode::Jpeg, 80, 0, &info(1), &mut bytes).unwrap();
    let mut decoder = Decoder::new(params).unwrap();
    let mut bgr = Mat::default();
    decoder.bgr(&bytes, Mode::Jpeg, 0, &mut bgr).unwrap();

    // Everything after the SOI marker of plane 2 overwritten with garbage: the layout is
    // still valid, the JPEG decoder refuses.
    let e = repr.entries[frame::slot(0, 2)];
    let mut bad = bytes.clone();
    for (i, b) in bad[e.offset as usize + 3..(e.offset + e.size) as usize]
        .iter_mut()
        .enumerate()
    {
        *b = (i * 7 + 1) as u8;
    }
    assert!(Frame::new_checked(&bad[..]).is_ok());
    assert!(Frame::new_checked(&bad[..])
        .unwrap()
        .probe_planes(None)
        .is_err());
    let err = decoder.bgr(&bad, Mode::Jpeg, 0, &mut bgr).unwrap_err();
    assert_eq!(err.kind(), ErrorKind::CorruptJpeg, "{err}");
    assert!(err.to_string().contains("plane 2"), "{err}");

    // A layout error surfaces as the HAL's error, with its kind.
    let mut bad = bytes.clone();
    Frame::new_unchecked(&mut bad[..]).set_fingerprint(0);
    assert_eq!(
        decoder
            .bgr(&bad, Mode::Jpeg, 0, &mut bgr)
            .unwrap_err()
            .kind(),
        ErrorKind::MissingFingerprint
    );
    assert_eq!(
        decoder
            .bgr(&bytes[..100], Mode::Jpeg, 0, &mut bgr)
            .unwrap_err()
            .kind(),
        ErrorKind::Truncated
    );
    assert!(decoder.bgr(&bytes, Mode::Jpeg, 6, &mut bgr).is_err());
}

#[test]
fn rectification_moves_distorted_points_to_their_pinhole_positions() {
    let intr = Intrinsics {
        width: SENSOR_WIDTH as u32,
        height: SENSOR_HEIGHT as u32,
        fx: 700.0,
        fy: 700.0,
        cx: 807.5,
        cy: 615.5,
        distortion: [-0.25, 0.05, 0.0, 0.0, 0.0],
    };
    // An ideal point far from the centre, and where the lens would image it.
    let (xn, yn) = (0.6f64, 0.4f64);
    let r2 = xn * xn + yn * yn;
    let radial = 1.0 + intr.distortion[0] * r2 + intr.distortion[1] * r2 * r2;
    let (ud, vd) = (
        intr.fx * xn * radial + intr.cx,
        intr.fy * yn * radial + intr.cy,
    );
    let (uu, vu) = (intr.fx * xn + intr.cx, intr.fy * yn + intr.cy);
    // A dark image with one bright dot at the distorted position.
    let mut img =
        Mat::new_rows_cols_with_default(SENSOR_HEIGHT as i32, W, CV_8UC1, Scalar::all(0.0))
            .unwrap();
    imgproc::circle(
        &mut img,
        Point::new(ud.round() as i32, vd.round() as i32),
        4,
        Scalar::all(255.0),
        -1,
        imgproc::LINE_8,
        0,
    )
    .unwrap();
    let rect = Rectifier::new(&intr, None).unwrap();
    assert_eq!(rect.camera_matrix(), intr.camera_matrix());
    let mut out = Mat::default();
    rect.rectify(&img, &mut out).unwrap();
    // Centroid of the bright pixels.
    let (mut sx, mut sy, mut n) = (0.0, 0.0, 0.0);
    let d = out.data_bytes().unwrap();
    for (i, &v) in d.iter().enumerate() {
        if v > 100 {
            sx += (i % W as usize) as f64;
            sy += (i / W as usize) as f64;
            n += 1.0;
        }
    }
    assert!(n > 10.0);
    let (cx, cy) = (sx / n, sy / n);
    assert!(
        (cx - uu).abs() < 2.0 && (cy - vu).abs() < 2.0,
        "dot at ({cx:.1}, {cy:.1}), expected ({uu:.1}, {vu:.1}); distorted at ({ud:.1}, {vd:.1})"
    );
    // The wrong size is refused; the cache builds one rectifier per sensor and mode.
    assert!(rect
        .rectify(
            &Mat::new_rows_cols_with_default(10, 10, CV_8UC1, Scalar::all(0.0)).unwrap(),
            &mut out
        )
        .is_err());
    let mut cache = RectifierCache::new(Some(0.0));
    let half = cache.get(1, Mode::JpegHalfHeight, &intr).unwrap();
    assert_eq!(
        half.size(),
        (SENSOR_WIDTH as u32, (SENSOR_HEIGHT / 2) as u32)
    );
    cache.get(1, Mode::JpegHalfHeight, &intr).unwrap();
    cache.get(1, Mode::Jpeg, &intr).unwrap();
    assert_eq!(cache.len(), 2);
    let bad = Intrinsics { fx: 0.0, ..intr };
    assert!(Rectifier::new(&bad, None).is_err());
}
