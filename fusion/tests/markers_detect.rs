//! `fusion::markers::MarkerDetector` on synthetic scenes with known corners: OpenCV-drawn
//! markers pasted at known places (turned by quarter turns), and one warped by a known
//! homography, each corner checked to half a pixel.

// test code: a panic is the failure report (the helpers only build OpenCV test scenes)
#![allow(clippy::unwrap_used)]

use config::ArucoDictionary;
use fusion::markers::{opencv_dictionary, DetectedMarker, MarkerDetector, MarkerError};
use opencv::aruco::{self, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{self, Mat, Rect, Scalar, Size, BORDER_CONSTANT, CV_32FC1, CV_8UC1};
use opencv::imgproc;
use opencv::prelude::*;

const W: i32 = 1000;
const H: i32 = 700;
const TOLERANCE_PX: f64 = 0.5;

/// Marker `id` of `dict`, `side` pixels square, gray.
fn draw(dict: PREDEFINED_DICTIONARY_NAME, id: i32, side: i32) -> Mat {
    let dict = aruco::get_predefined_dictionary(dict).unwrap();
    let mut m = Mat::default();
    aruco::draw_marker(&dict, id, side, &mut m, 1).unwrap();
    m
}

fn white(w: i32, h: i32) -> Mat {
    Mat::new_rows_cols_with_default(h, w, CV_8UC1, Scalar::all(255.0)).unwrap()
}

/// The printed corners (top-left, top-right, bottom-right, bottom-left) of a `side`-pixel
/// marker image in its own pixel coordinates: the outer edges of its outer pixels.
fn printed_corners(side: i32) -> [[f64; 2]; 4] {
    let (a, b) = (-0.5, f64::from(side) - 0.5);
    [[a, a], [b, a], [b, b], [a, b]]
}

/// Pastes marker `id` (6x6_250) turned `quarter_turns` times clockwise into `scene` with its
/// top-left pixel at (`x0`, `y0`); returns where its printed corners now are.
fn paste(scene: &mut Mat, id: i32, side: i32, x0: i32, y0: i32, quarter_turns: u32) -> Expected {
    let mut m = draw(PREDEFINED_DICTIONARY_NAME::DICT_6X6_250, id, side);
    let mut corners = printed_corners(side);
    for _ in 0..quarter_turns {
        let mut turned = Mat::default();
        core::rotate(&m, &mut turned, core::ROTATE_90_CLOCKWISE).unwrap();
        m = turned;
        // A clockwise quarter turn takes pixel (u, v) to (side - 1 - v, u).
        for c in &mut corners {
            *c = [f64::from(side) - 1.0 - c[1], c[0]];
        }
    }
    let mut roi = Mat::roi_mut(scene, Rect::new(x0, y0, side, side)).unwrap();
    m.copy_to(&mut roi).unwrap();
    Expected {
        id: id as u32,
        corners: corners.map(|[x, y]| [x + f64::from(x0), y + f64::from(y0)]),
    }
}

#[derive(Debug, Clone)]
struct Expected {
    id: u32,
    corners: [[f64; 2]; 4],
}

fn apply(h: &[[f64; 3]; 3], p: [f64; 2]) -> [f64; 2] {
    let w = h[2][0] * p[0] + h[2][1] * p[1] + h[2][2];
    [
        (h[0][0] * p[0] + h[0][1] * p[1] + h[0][2]) / w,
        (h[1][0] * p[0] + h[1][1] * p[1] + h[1][2]) / w,
    ]
}

/// Marker `id` warped into `scene` by `homography` (source pixel -> scene pixel, both with
/// pixel centres at integers, as `warpPerspective` maps them), composited by darkest pixel.
fn warp_into(scene: &mut Mat, id: i32, homography: &[[f64; 3]; 3]) -> Expected {
    let (side, margin) = (80, 60);
    let mut src = white(side + 2 * margin, side + 2 * margin);
    let m = draw(PREDEFINED_DICTIONARY_NAME::DICT_6X6_250, id, side);
    let mut roi = Mat::roi_mut(&mut src, Rect::new(margin, margin, side, side)).unwrap();
    m.copy_to(&mut roi).unwrap();
    let hm = Mat::from_slice_2d(homography).unwrap();
    let mut warped = Mat::default();
    imgproc::warp_perspective(
        &src,
        &mut warped,
        &hm,
        Size::new(W, H),
        imgproc::INTER_LINEAR,
        BORDER_CONSTANT,
        Scalar::all(255.0),
    )
    .unwrap();
    let mut out = Mat::default();
    core::min(&*scene, &warped, &mut out).unwrap();
    *scene = out;
    let corners = printed_corners(side)
        .map(|[x, y]| apply(homography, [x + f64::from(margin), y + f64::from(margin)]));
    Expected {
        id: id as u32,
        corners,
    }
}

/// A perspective view, about 1.3x larger than drawn.
const HOMOGRAPHY: [[f64; 3]; 3] = [
    [1.3, 0.15, 500.0],
    [-0.1, 1.1, 380.0],
    [0.0004, 0.0002, 1.0],
];

/// The test scene and what is in it.
fn scene() -> (Mat, Vec<Expected>) {
    let mut scene = white(W, H);
    let mut expected = vec![
        paste(&mut scene, 0, 120, 60, 60, 0),
        paste(&mut scene, 17, 160, 300, 60, 1),
        paste(&mut scene, 249, 96, 600, 60, 2),
        paste(&mut scene, 42, 144, 60, 400, 3),
        // Small: 6 px cells, and 4 px cells, the smallest the refinement window is set for
        // (OpenCV's default window puts this one's corners 0.9 px off).
        paste(&mut scene, 5, 48, 850, 300, 0),
        paste(&mut scene, 77, 32, 850, 450, 0),
        paste(&mut scene, 200, 64, 300, 450, 1),
    ];
    expected.push(warp_into(&mut scene, 123, &HOMOGRAPHY));
    expected.sort_by_key(|e| e.id);
    (scene, expected)
}

fn assert_matches(found: &[DetectedMarker], expected: &[Expected], what: &str) {
    let ids: Vec<u32> = found.iter().map(|m| m.id).collect();
    let want: Vec<u32> = expected.iter().map(|e| e.id).collect();
    assert_eq!(ids, want, "{what}: ids");
    for (m, e) in found.iter().zip(expected) {
        for (k, (got, want)) in m.corners.iter().zip(&e.corners).enumerate() {
            let err = (got[0] - want[0]).hypot(got[1] - want[1]);
            assert!(
                err <= TOLERANCE_PX,
                "{what}: marker {} corner {k} at {got:?}, expected {want:?} ({err:.3} px off)",
                m.id
            );
        }
    }
}

#[test]
fn markers_are_found_with_their_ids_and_corners() {
    let (scene, expected) = scene();
    let mut detector = MarkerDetector::new(ArucoDictionary::D6x6_250).unwrap();
    let found = detector.detect(&scene).unwrap();
    assert_matches(&found, &expected, "sharp scene");

    // The same scene as a camera sees it: edges a couple of pixels wide. A symmetric blur
    // leaves the edges' lines, and so the corners, where they were.
    let mut blurred = Mat::default();
    imgproc::gaussian_blur(
        &scene,
        &mut blurred,
        Size::new(0, 0),
        1.0,
        1.0,
        core::BORDER_REPLICATE,
    )
    .unwrap();
    let found_blurred = detector.detect(&blurred).unwrap();
    assert_matches(&found_blurred, &expected, "blurred scene");

    // The detector is reusable, and colour input reads the same as gray.
    let mut bgr = Mat::default();
    imgproc::cvt_color(&scene, &mut bgr, imgproc::COLOR_GRAY2BGR, 0).unwrap();
    assert_eq!(detector.detect(&bgr).unwrap(), found);
    let mut bgra = Mat::default();
    imgproc::cvt_color(&scene, &mut bgra, imgproc::COLOR_GRAY2BGRA, 0).unwrap();
    assert_eq!(detector.detect(&bgra).unwrap(), found);
}

#[test]
fn the_warped_markers_centre_is_the_image_of_its_printed_centre() {
    let (scene, expected) = scene();
    let found = MarkerDetector::new(ArucoDictionary::default())
        .unwrap()
        .detect(&scene)
        .unwrap();
    let m = found.iter().find(|m| m.id == 123).unwrap();
    let e = expected.iter().find(|e| e.id == 123).unwrap();
    // A homography keeps the diagonals' crossing; the corners' mean it does not.
    let want = apply(&HOMOGRAPHY, [60.0 + 39.5, 60.0 + 39.5]);
    let c = m.centre();
    assert!(
        (c[0] - want[0]).hypot(c[1] - want[1]) <= TOLERANCE_PX,
        "centre {c:?}, expected {want:?}"
    );
    let want_area = DetectedMarker {
        id: e.id,
        corners: e.corners,
    }
    .area_px();
    // Half a pixel on each corner moves the area by at most about half the perimeter.
    assert!(
        (m.area_px() - want_area).abs() < 0.02 * want_area,
        "area {} px^2, expected {want_area} px^2",
        m.area_px()
    );
}

#[test]
fn a_blank_image_has_no_markers() {
    let mut detector = MarkerDetector::new(ArucoDictionary::D6x6_250).unwrap();
    assert!(detector.detect(&white(640, 480)).unwrap().is_empty());
    let black = Mat::new_rows_cols_with_default(480, 640, CV_8UC1, Scalar::all(0.0)).unwrap();
    assert!(detector.detect(&black).unwrap().is_empty());
}

#[test]
fn a_marker_is_found_only_with_its_own_dictionary() {
    let mut scene = white(400, 300);
    let m = draw(PREDEFINED_DICTIONARY_NAME::DICT_4X4_50, 7, 120);
    let mut roi = Mat::roi_mut(&mut scene, Rect::new(100, 80, 120, 120)).unwrap();
    m.copy_to(&mut roi).unwrap();
    let found = MarkerDetector::new(ArucoDictionary::D4x4_50)
        .unwrap()
        .detect(&scene)
        .unwrap();
    assert_eq!(found.iter().map(|m| m.id).collect::<Vec<_>>(), vec![7]);
    let c = found[0].corners;
    assert!((c[0][0] - 99.5).abs() <= TOLERANCE_PX && (c[2][1] - 199.5).abs() <= TOLERANCE_PX);
    let six = MarkerDetector::new(ArucoDictionary::D6x6_250)
        .unwrap()
        .detect(&scene)
        .unwrap();
    assert!(six.is_empty(), "{six:?}");
}

/// Every dictionary the configuration accepts finds its own markers, the original ArUco
/// library's too: the mapping to OpenCV's dictionaries is whole.
#[test]
fn every_configurable_dictionary_finds_its_markers() {
    for d in ArucoDictionary::ALL {
        let mut scene = white(400, 300);
        let id = d.id_count() as i32 - 1;
        let m = draw(opencv_dictionary(d), id, 120);
        let mut roi = Mat::roi_mut(&mut scene, Rect::new(100, 80, 120, 120)).unwrap();
        m.copy_to(&mut roi).unwrap();
        let found = MarkerDetector::new(d).unwrap().detect(&scene).unwrap();
        assert_eq!(
            found.iter().map(|m| m.id).collect::<Vec<_>>(),
            vec![id as u32],
            "{d}"
        );
    }
}

#[test]
fn images_the_detector_cannot_read_are_errors() {
    let mut detector = MarkerDetector::new(ArucoDictionary::default()).unwrap();
    assert!(matches!(
        detector.detect(&Mat::default()),
        Err(MarkerError::EmptyImage)
    ));
    let float = Mat::new_rows_cols_with_default(10, 10, CV_32FC1, Scalar::all(0.0)).unwrap();
    let err = detector.detect(&float).unwrap_err();
    assert!(matches!(
        err,
        MarkerError::UnsupportedImage { channels: 1, .. }
    ));
    assert!(err.to_string().contains("8-bit gray, BGR or BGRA"), "{err}");
}
