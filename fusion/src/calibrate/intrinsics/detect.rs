//! Finding the board's corners in one image, with OpenCV 4.6.
//!
//! - Chessboard: `findChessboardCorners` (its default flags: adaptive threshold, normalised
//!   image), then `cornerSubPix` with a window chosen from the squares' size in the image
//!   ([`refine_window_px`]): a window wider than a square reaches the neighbouring corners'
//!   edges and drags the corner towards them. This is OpenCV's calibration tutorial recipe,
//!   and what the peer (`scripts/peer/calibrate_intrinsics.py`) does, so the two agree.
//! - ChArUco: the markers by `aruco::detectMarkers`, the chessboard corners between them by
//!   `aruco::interpolateCornersCharuco` (a local homography from the neighbouring markers, then
//!   its own `cornerSubPix` with a window limited by the distance to the markers, which sit
//!   inside the squares), without a camera model; moved by the half pixel OpenCV's ChArUco
//!   code adds, so that every corner is in the camera model's pixel convention, and refined
//!   again in a window that stays clear of the markers ([`charuco_refine_window_px`]).

use opencv::aruco::{self, CharucoBoard, DetectorParameters, Dictionary};
use opencv::calib3d;
use opencv::core::{
    no_array, Mat, Point2f, Point3f, Ptr, Size, TermCriteria, TermCriteria_Type, Vector,
};
use opencv::imgproc;
use opencv::prelude::*;

use super::board::BoardSpec;
use crate::markers::opencv_dictionary;

/// Smallest sub-pixel window half-size, pixels (OpenCV's tutorial uses 11 on 640 x 480
/// photos; below 3 the fit has too few gradients to average the noise).
pub const MIN_REFINE_WINDOW_PX: i32 = 3;
/// Largest sub-pixel window half-size, pixels.
pub const MAX_REFINE_WINDOW_PX: i32 = 11;
/// Fewest ChArUco corners a view must show to take part: a pose has six degrees of freedom,
/// and a handful of corners along one edge would fix it poorly.
pub const MIN_CHARUCO_CORNERS: usize = 6;

/// The corners of one view: where each was found in the image and where it is on the board.
#[derive(Debug, Clone)]
pub struct BoardView {
    /// Corners in the image, pixels (OpenCV's convention: the top-left pixel's centre is 0, 0).
    pub image_points: Vector<Point2f>,
    /// The same corners on the board (z = 0), metres, in OpenCV's board frame.
    pub object_points: Vector<Point3f>,
    /// The corners' sub-pixel window half-size, pixels.
    pub refine_window_px: Option<i32>,
}

/// Why an image gives no view.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Miss {
    /// The board was not found.
    NotFound,
    /// A ChArUco board was seen, but too few of its corners.
    TooFewCorners {
        /// Corners found.
        found: usize,
        /// Corners a view needs.
        needed: usize,
    },
}

impl std::fmt::Display for Miss {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Miss::NotFound => f.write_str("board not found"),
            Miss::TooFewCorners { found, needed } => write!(
                f,
                "only {found} ChArUco corners found ({needed} needed for a view)"
            ),
        }
    }
}

/// What one image gave.
#[derive(Debug, Clone)]
pub enum Detection {
    /// The board's corners.
    Found(BoardView),
    /// No usable view, and why.
    Missed(Miss),
}

enum Finder {
    Chessboard {
        size: Size,
        object: Vector<Point3f>,
    },
    Charuco {
        board: Ptr<CharucoBoard>,
        dictionary: Ptr<Dictionary>,
        parameters: Ptr<DetectorParameters>,
        object: Vector<Point3f>,
        /// The white rim between a square's edge and its marker, as a share of the marker's
        /// side: `(square - marker) / 2 / marker`.
        rim_per_marker: f64,
    },
}

/// Finds one board in images, reusing its OpenCV objects from image to image.
pub struct BoardDetector {
    finder: Finder,
    criteria: TermCriteria,
}

impl std::fmt::Debug for BoardDetector {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BoardDetector").finish_non_exhaustive()
    }
}

impl BoardDetector {
    /// A detector of `board`.
    pub fn new(board: &BoardSpec) -> opencv::Result<BoardDetector> {
        let finder = match *board {
            BoardSpec::Chessboard {
                cols,
                rows,
                square_m,
            } => {
                let (cols, rows) = (cols as i32, rows as i32);
                // Row by row, as findChessboardCorners reports them.
                let object = (0..rows)
                    .flat_map(|r| {
                        (0..cols).map(move |c| {
                            Point3f::new(
                                (f64::from(c) * square_m) as f32,
                                (f64::from(r) * square_m) as f32,
                                0.0,
                            )
                        })
                    })
                    .collect();
                Finder::Chessboard {
                    size: Size::new(cols, rows),
                    object,
                }
            }
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_m,
                marker_m,
                dictionary,
            } => {
                let dictionary = aruco::get_predefined_dictionary(opencv_dictionary(dictionary))?;
                let board = CharucoBoard::create(
                    squares_x as i32,
                    squares_y as i32,
                    square_m as f32,
                    marker_m as f32,
                    &dictionary,
                )?;
                let object = board.chessboard_corners();
                Finder::Charuco {
                    board,
                    dictionary,
                    parameters: DetectorParameters::create()?,
                    object,
                    rim_per_marker: (square_m - marker_m) / 2.0 / marker_m,
                }
            }
        };
        // OpenCV's tutorial criteria: 30 iterations, or a step below a thousandth of a pixel.
        let criteria = TermCriteria::new(
            TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
            30,
            0.001,
        )?;
        Ok(BoardDetector { finder, criteria })
    }

    /// The board in `gray` (8-bit, one channel).
    pub fn detect(&mut self, gray: &Mat) -> opencv::Result<Detection> {
        match &self.finder {
            Finder::Chessboard { size, object } => {
                let mut corners = Vector::<Point2f>::new();
                let found = calib3d::find_chessboard_corners(
                    gray,
                    *size,
                    &mut corners,
                    calib3d::CALIB_CB_ADAPTIVE_THRESH | calib3d::CALIB_CB_NORMALIZE_IMAGE,
                )?;
                if !found || corners.len() != object.len() {
                    return Ok(Detection::Missed(Miss::NotFound));
                }
                let points: Vec<[f32; 2]> = corners.iter().map(|p| [p.x, p.y]).collect();
                let window = refine_window_px(&points, size.width as usize, size.height as usize);
                imgproc::corner_sub_pix(
                    gray,
                    &mut corners,
                    Size::new(window, window),
                    Size::new(-1, -1),
                    self.criteria,
                )?;
                Ok(Detection::Found(BoardView {
                    image_points: corners,
                    object_points: object.clone(),
                    refine_window_px: Some(window),
                }))
            }
            Finder::Charuco {
                board,
                dictionary,
                parameters,
                object,
                rim_per_marker,
            } => {
                let mut marker_corners = Vector::<Vector<Point2f>>::new();
                let mut marker_ids = Vector::<i32>::new();
                let mut rejected = Vector::<Vector<Point2f>>::new();
                aruco::detect_markers(
                    gray,
                    dictionary,
                    &mut marker_corners,
                    &mut marker_ids,
                    parameters,
                    &mut rejected,
                )?;
                if marker_ids.is_empty() {
                    return Ok(Detection::Missed(Miss::NotFound));
                }
                let mut corners = Vector::<Point2f>::new();
                let mut ids = Vector::<i32>::new();
                aruco::interpolate_corners_charuco(
                    &marker_corners,
                    &marker_ids,
                    gray,
                    board,
                    &mut corners,
                    &mut ids,
                    &no_array(),
                    &no_array(),
                    2,
                )?;
                if ids.len() < MIN_CHARUCO_CORNERS {
                    return Ok(Detection::Missed(Miss::TooFewCorners {
                        found: ids.len(),
                        needed: MIN_CHARUCO_CORNERS,
                    }));
                }
                // interpolateCornersCharuco refines each corner with cornerSubPix from the
                // corner minus half a pixel and returns the result plus half a pixel (OpenCV 4.6
                // and its later objdetect CharucoDetector alike): a corner half a pixel right of
                // and below where findChessboardCorners and the camera model put it (the
                // top-left pixel's centre at 0, 0), which would move the principal point by as
                // much. fusion/tests/calibration_boards.rs measures the shift on rendered boards.
                let mut corners: Vector<Point2f> = corners
                    .iter()
                    .map(|p| Point2f::new(p.x - 0.5, p.y - 0.5))
                    .collect();
                // OpenCV's window is the distance to the nearest marker corner less 2 px, but
                // the window is a box: diagonally that distance reaches past the marker's
                // corner, and the marker's edges drag the chessboard corner (0.14 px RMS
                // against 0.07 px for a chessboard, on rendered boards). Refined again in a box
                // that stays inside the white rim around the markers, at its narrowest in this
                // view (from the smallest marker side seen).
                let smallest_marker_px = marker_corners
                    .iter()
                    .flat_map(|q| {
                        let q: Vec<Point2f> = q.iter().collect();
                        (0..q.len()).map(move |k| {
                            let (a, b) = (q[k], q[(k + 1) % q.len()]);
                            f64::from(a.x - b.x).hypot(f64::from(a.y - b.y))
                        })
                    })
                    .fold(f64::INFINITY, f64::min);
                let window = charuco_refine_window_px(smallest_marker_px * rim_per_marker);
                imgproc::corner_sub_pix(
                    gray,
                    &mut corners,
                    Size::new(window, window),
                    Size::new(-1, -1),
                    self.criteria,
                )?;
                let mut object_points = Vector::<Point3f>::with_capacity(ids.len());
                for id in &ids {
                    let p = usize::try_from(id)
                        .ok()
                        .and_then(|i| object.get(i).ok())
                        .ok_or_else(|| {
                            opencv::Error::new(
                                opencv::core::StsOutOfRange,
                                format!("ChArUco corner id {id} is not on the board"),
                            )
                        })?;
                    object_points.push(p);
                }
                Ok(Detection::Found(BoardView {
                    image_points: corners,
                    object_points,
                    refine_window_px: Some(window),
                }))
            }
        }
    }
}

/// The sub-pixel window half-size for a chessboard's `corners` (`cols` x `rows`, row by row):
/// half the smallest square side in the image (the shortest step between neighbouring
/// corners), clamped to [`MIN_REFINE_WINDOW_PX`]..=[`MAX_REFINE_WINDOW_PX`]. The window is
/// `2 w + 1` pixels wide, so it stays within the squares that meet at the corner.
pub fn refine_window_px(corners: &[[f32; 2]], cols: usize, rows: usize) -> i32 {
    let at = |r: usize, c: usize| corners[r * cols + c];
    let step = |a: [f32; 2], b: [f32; 2]| f64::from(a[0] - b[0]).hypot(f64::from(a[1] - b[1]));
    let mut smallest = f64::INFINITY;
    for r in 0..rows {
        for c in 0..cols {
            if c + 1 < cols {
                smallest = smallest.min(step(at(r, c), at(r, c + 1)));
            }
            if r + 1 < rows {
                smallest = smallest.min(step(at(r, c), at(r + 1, c)));
            }
        }
    }
    let half = (smallest / 2.0).floor();
    if !half.is_finite() {
        return MIN_REFINE_WINDOW_PX;
    }
    (half as i32).clamp(MIN_REFINE_WINDOW_PX, MAX_REFINE_WINDOW_PX)
}

/// The sub-pixel window half-size for ChArUco corners whose white rim (from the square's
/// corner to the markers' corners, along each image axis) is `rim_px` wide: one pixel inside
/// it, clamped to 2..=[`MAX_REFINE_WINDOW_PX`] (below 2 the fit sees too few gradients).
pub fn charuco_refine_window_px(rim_px: f64) -> i32 {
    let w = (rim_px - 1.0).floor();
    if !w.is_finite() {
        return 2;
    }
    (w as i32).clamp(2, MAX_REFINE_WINDOW_PX)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_window_is_half_the_smallest_square_clamped() {
        // A 3 x 2 grid with 20 px steps across and 13 px down.
        let grid = |dx: f32, dy: f32| -> Vec<[f32; 2]> {
            (0..2)
                .flat_map(|r| (0..3).map(move |c| [c as f32 * dx, r as f32 * dy]))
                .collect()
        };
        assert_eq!(refine_window_px(&grid(20.0, 13.0), 3, 2), 6);
        assert_eq!(refine_window_px(&grid(80.0, 90.0), 3, 2), 11);
        assert_eq!(refine_window_px(&grid(4.0, 5.0), 3, 2), 3);
        // ChArUco: one pixel inside the rim around the markers.
        assert_eq!(charuco_refine_window_px(7.5), 6);
        assert_eq!(charuco_refine_window_px(2.0), 2);
        assert_eq!(charuco_refine_window_px(40.0), 11);
    }
}
