//! The simulator's calibration boards are what OpenCV prints and reads: a ChArUco board the
//! simulator renders is OpenCV 4.6's `CharucoBoard::draw`, square for square and cell for cell,
//! and the corners fusion's board detector finds in a rendered view are where the lens
//! projects the board's true corners, with OpenCV's ids.

// test code: a panic is the failure report (the helpers render and detect the test's views)
#![allow(clippy::unwrap_used)]

use fusion::calibrate::intrinsics::{BoardDetector, BoardSpec, Detection};
use hal::intrinsics::Intrinsics;
use opencv::aruco::{get_predefined_dictionary, CharucoBoard, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, Scalar, Size, CV_8UC1};
use opencv::prelude::*;
use sim::aruco::MARKER_CELLS;
use sim::photos::{
    board_poses, BoardPattern, BoardPoseConfig, BoardRenderer, CalibrationBoard, PhotoLook,
};

/// Pixels per square of the comparison drawings.
const SQUARE_PX: i32 = 80;

#[test]
fn a_charuco_board_is_opencvs_drawing() {
    let dictionary = get_predefined_dictionary(PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    // Odd and even rows: OpenCV 4.6 and 4.7 disagree on even-row boards elsewhere, so both.
    for (sx, sy) in [(7, 5), (6, 4), (5, 8)] {
        let (square, marker) = (0.04, 0.024);
        let mut board =
            CharucoBoard::create(sx, sy, square as f32, marker as f32, &dictionary).unwrap();
        let mut img = Mat::default();
        board
            .draw(Size::new(sx * SQUARE_PX, sy * SQUARE_PX), &mut img, 0, 1)
            .unwrap();
        assert_eq!((img.cols(), img.rows()), (sx * SQUARE_PX, sy * SQUARE_PX));
        let ours = CalibrationBoard::new(
            BoardPattern::Charuco {
                squares_x: sx as u32,
                squares_y: sy as u32,
                marker_m: marker,
            },
            square,
        )
        .unwrap();
        let mut wrong = Vec::new();
        let mut check = |x_m: f64, y_m: f64| {
            let (px, py) = (
                (x_m / square * f64::from(SQUARE_PX)) as i32,
                (y_m / square * f64::from(SQUARE_PX)) as i32,
            );
            let opencv_black = *img.at_2d::<u8>(py, px).unwrap() < 128;
            let ours_black = ours.albedo(x_m, y_m).unwrap() < 0.5;
            if opencv_black != ours_black {
                wrong.push((x_m, y_m));
            }
        };
        let cell = marker / MARKER_CELLS as f64;
        let offset = (square - marker) / 2.0;
        for j in 0..sy {
            for i in 0..sx {
                let (x0, y0) = (f64::from(i) * square, f64::from(j) * square);
                // The square's rim, outside any marker, and every marker cell's centre.
                check(x0 + 0.1 * square, y0 + 0.5 * square);
                check(x0 + 0.5 * square, y0 + 0.9 * square);
                for r in 0..MARKER_CELLS {
                    for c in 0..MARKER_CELLS {
                        check(
                            x0 + offset + (c as f64 + 0.5) * cell,
                            y0 + offset + (r as f64 + 0.5) * cell,
                        );
                    }
                }
            }
        }
        assert!(
            wrong.is_empty(),
            "{sx}x{sy}: {} points differ from OpenCV's drawing: {wrong:?}",
            wrong.len()
        );
        // OpenCV's corner ids are ours: row by row from the top-left inner corner.
        let corners = board.chessboard_corners();
        let inner = ours.inner_corners();
        assert_eq!(corners.len(), inner.len());
        for (k, (p, q)) in corners.iter().zip(&inner).enumerate() {
            assert!(
                (f64::from(p.x) - q[0]).abs() < 1e-6 && (f64::from(p.y) - q[1]).abs() < 1e-6,
                "{sx}x{sy} corner {k}: OpenCV {p:?}, ours {q:?}"
            );
        }
    }
}

fn lens() -> Intrinsics {
    Intrinsics {
        width: 1024,
        height: 768,
        fx: 760.0,
        fy: 761.5,
        cx: 515.2,
        cy: 380.7,
        distortion: [-0.15, 0.03, 0.0004, -0.0006, 0.0],
    }
}

fn gray(rgb: &[u8], w: usize, h: usize) -> Mat {
    let mut m =
        Mat::new_rows_cols_with_default(h as i32, w as i32, CV_8UC1, Scalar::all(0.0)).unwrap();
    for (g, p) in m
        .data_bytes_mut()
        .unwrap()
        .iter_mut()
        .zip(rgb.chunks_exact(3))
    {
        *g = (0.299 * f64::from(p[0]) + 0.587 * f64::from(p[1]) + 0.114 * f64::from(p[2])).round()
            as u8;
    }
    m
}

/// How far detected corners are from the truth, pixels.
#[derive(Debug)]
struct CornerErrors {
    /// Corners compared.
    n: usize,
    /// Mean offset (detected - true) along x and y: a convention error shows here.
    mean: [f64; 2],
    /// RMS distance.
    rms: f64,
    /// Largest distance.
    worst: f64,
}

/// Detects `spec` in rendered views of `board` and compares each detected corner with the
/// projection of the true corner it is (by its object point: OpenCV's board frame is the
/// board's for ChArUco; for a chessboard, whose detector may start at either end, the nearest).
fn corner_errors(spec: &BoardSpec, board: &CalibrationBoard) -> CornerErrors {
    let lens = lens();
    let poses = board_poses(&lens, board, 9, 4, &BoardPoseConfig::default()).unwrap();
    let renderer = BoardRenderer::new(&lens, board.clone()).with_threads(2);
    let mut detector = BoardDetector::new(spec).unwrap();
    let truth_corners = board.inner_corners();
    let mut offsets = Vec::new();
    for (i, pose) in poses.iter().enumerate() {
        let rgb = renderer.render(pose, &PhotoLook::seeded(i as u64), i as u64 + 100);
        let image = gray(&rgb, 1024, 768);
        let Detection::Found(view) = detector.detect(&image).unwrap() else {
            panic!("view {i}: board not found");
        };
        let truth: Vec<[f64; 2]> = truth_corners
            .iter()
            .map(|c| lens.project(pose.to_camera([c[0], c[1], 0.0])).unwrap())
            .collect();
        for (p, o) in view.image_points.iter().zip(view.object_points.iter()) {
            let p = [f64::from(p.x), f64::from(p.y)];
            let distance = |t: &[f64; 2]| (p[0] - t[0]).hypot(p[1] - t[1]);
            let t = match spec {
                BoardSpec::Charuco { .. } => {
                    let k = truth_corners
                        .iter()
                        .position(|c| {
                            (c[0] - f64::from(o.x)).abs() < 1e-6
                                && (c[1] - f64::from(o.y)).abs() < 1e-6
                        })
                        .expect("a corner of the board");
                    truth[k]
                }
                BoardSpec::Chessboard { .. } => *truth
                    .iter()
                    .min_by(|a, b| distance(a).total_cmp(&distance(b)))
                    .expect("corners"),
            };
            offsets.push([p[0] - t[0], p[1] - t[1]]);
        }
    }
    let n = offsets.len();
    let mean = [0, 1].map(|k| offsets.iter().map(|d| d[k]).sum::<f64>() / n as f64);
    let squares: Vec<f64> = offsets.iter().map(|d| d[0] * d[0] + d[1] * d[1]).collect();
    CornerErrors {
        n,
        mean,
        rms: (squares.iter().sum::<f64>() / n as f64).sqrt(),
        worst: squares.iter().fold(0.0f64, |m, s| m.max(s.sqrt())),
    }
}

#[test]
fn detected_corners_are_where_the_lens_projects_the_true_ones() {
    let spec: BoardSpec = "charuco:7x5:0.04:0.028:6x6_250".parse().unwrap();
    let board = CalibrationBoard::new(
        BoardPattern::Charuco {
            squares_x: 7,
            squares_y: 5,
            marker_m: 0.028,
        },
        0.04,
    )
    .unwrap();
    let e = corner_errors(&spec, &board);
    eprintln!("ChArUco: {e:?}");
    assert!(e.n >= 9 * 12, "{e:?}");
    // No half-pixel convention shift (OpenCV's ChArUco corners come 0.5 px right and down).
    assert!(e.mean[0].abs() < 0.1 && e.mean[1].abs() < 0.1, "{e:?}");
    assert!(e.rms < 0.2 && e.worst < 0.5, "{e:?}");

    let spec: BoardSpec = "chessboard:9x6:0.03".parse().unwrap();
    let board = CalibrationBoard::new(BoardPattern::Chessboard { cols: 9, rows: 6 }, 0.03).unwrap();
    let e = corner_errors(&spec, &board);
    eprintln!("chessboard: {e:?}");
    assert_eq!(e.n, 9 * 54);
    assert!(e.mean[0].abs() < 0.05 && e.mean[1].abs() < 0.05, "{e:?}");
    assert!(e.rms < 0.1 && e.worst < 0.3, "{e:?}");
}
