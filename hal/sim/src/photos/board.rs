//! Calibration boards in front of a described camera: what `truthcart sim calibration-images`
//! renders so that `truthcart calibrate intrinsics` can be scored against the lens it was
//! rendered through.
//!
//! A board is a printed sheet: the squares of a chessboard or of OpenCV's ChArUco board, with a
//! one-square white margin around them (the quiet zone a chessboard detector needs). Its frame
//! is the print's: origin at the top-left corner of the squares, x right along the top row, y
//! down the left column, z into the sheet (away from a viewer who reads it), metres.
//!
//! - [`CalibrationBoard`]: the layout, square by square and, for ChArUco, marker cell by cell,
//!   as OpenCV 4.6 draws it (`CharucoBoard::draw`: the top-left square black, markers in the
//!   white squares with ids 0, 1, ... row by row from the top;
//!   `fusion/tests/calibration_boards.rs` compares the two drawings). The simulator prints
//!   OpenCV's DICT_6X6_250 only ([`crate::aruco`]), so ChArUco boards carry 6x6_250 markers.
//! - [`board_poses`]: seeded placements that cover the field of view (the board's centre aimed
//!   at each cell of a grid over the image in turn), at several distances (the board filling
//!   different shares of the image) and tilts, every one wholly inside the image.
//! - [`BoardRenderer`]: one image, every pixel's ray met with the board's plane through the
//!   lens ([`PixelRays`], the same inversion the query photos use) and supersampled 4 x 4 over
//!   the pixel's footprint on the sheet, so edges are anti-aliased as a camera's pixel
//!   integrates them; then a camera's processing and sensor noise ([`PhotoLook`]).

use hal::intrinsics::Intrinsics;

use super::super::aruco;
use super::super::rng::{mix64, NormalTable, Rng};
use super::pinhole::PixelRays;
use super::render::{render_rows, Development, PhotoLook};

/// Albedo of the sheet's paper.
const PAPER: f32 = 0.78;
/// Albedo of the printed black.
const INK: f32 = 0.05;
/// Albedo of what is behind the board (a plain wall).
const BACKGROUND: f32 = 0.32;
/// Sub-samples per axis over a pixel's footprint.
const SUPERSAMPLE: usize = 4;

/// What is printed on a board.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoardPattern {
    /// A chessboard of `cols` x `rows` INNER corners (OpenCV's `patternSize`), i.e. `cols + 1`
    /// x `rows + 1` squares, the top-left one black.
    Chessboard {
        /// Inner corners along a row.
        cols: u32,
        /// Inner corners along a column.
        rows: u32,
    },
    /// OpenCV's ChArUco board of `squares_x` x `squares_y` SQUARES (its `CharucoBoard`), the
    /// top-left one black, a 6x6_250 marker of side `marker_m` centred in every white square.
    Charuco {
        /// Squares along a row.
        squares_x: u32,
        /// Squares along a column.
        squares_y: u32,
        /// Side of a marker (its black border included), metres.
        marker_m: f64,
    },
}

/// A board that cannot be printed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardError {
    /// Too few or too many squares.
    #[error("a board of {squares_x} x {squares_y} squares: each side needs 3 to 64 squares")]
    Squares {
        /// Squares along a row.
        squares_x: u32,
        /// Squares along a column.
        squares_y: u32,
    },
    /// A square side that is not a length.
    #[error("square side {square_m} m: must be a positive length below 1 m")]
    Square {
        /// The side given, metres.
        square_m: f64,
    },
    /// A marker that does not fit its square.
    #[error(
        "marker side {marker_m} m: must be positive and smaller than the square ({square_m} m)"
    )]
    Marker {
        /// The marker side given, metres.
        marker_m: f64,
        /// The square side, metres.
        square_m: f64,
    },
    /// More markers than the simulator's dictionary has.
    #[error(
        "a ChArUco board of {squares_x} x {squares_y} squares needs {markers} markers; the \
         simulator prints 6x6_250, which has {}",
        aruco::dictionary_size()
    )]
    TooManyMarkers {
        /// Squares along a row.
        squares_x: u32,
        /// Squares along a column.
        squares_y: u32,
        /// Markers the board needs.
        markers: usize,
    },
}

/// A printed calibration board: its pattern and square side.
#[derive(Debug, Clone, PartialEq)]
pub struct CalibrationBoard {
    pattern: BoardPattern,
    square_m: f64,
    /// The marker id in each square, row-major; `None` for squares without one.
    markers: Vec<Option<u32>>,
}

impl CalibrationBoard {
    /// The board of `pattern` with squares of side `square_m`, checked printable.
    pub fn new(pattern: BoardPattern, square_m: f64) -> Result<CalibrationBoard, BoardError> {
        if !(square_m.is_finite() && square_m > 0.0 && square_m < 1.0) {
            return Err(BoardError::Square { square_m });
        }
        let (squares_x, squares_y) = squares_of(pattern);
        if !(3..=64).contains(&squares_x) || !(3..=64).contains(&squares_y) {
            return Err(BoardError::Squares {
                squares_x,
                squares_y,
            });
        }
        let mut markers = vec![None; (squares_x * squares_y) as usize];
        if let BoardPattern::Charuco { marker_m, .. } = pattern {
            if !(marker_m.is_finite() && marker_m > 0.0 && marker_m < square_m) {
                return Err(BoardError::Marker { marker_m, square_m });
            }
            let white = markers.len() / 2;
            if white > aruco::dictionary_size() {
                return Err(BoardError::TooManyMarkers {
                    squares_x,
                    squares_y,
                    markers: white,
                });
            }
            // OpenCV's order: row by row from the top, left to right, in the white squares.
            let mut id = 0;
            for y in 0..squares_y {
                for x in 0..squares_x {
                    if (x + y) % 2 == 1 {
                        markers[(y * squares_x + x) as usize] = Some(id);
                        id += 1;
                    }
                }
            }
        }
        Ok(CalibrationBoard {
            pattern,
            square_m,
            markers,
        })
    }

    /// What is printed.
    pub fn pattern(&self) -> BoardPattern {
        self.pattern
    }

    /// Side of a square, metres.
    pub fn square_m(&self) -> f64 {
        self.square_m
    }

    /// Squares along a row and along a column.
    pub fn squares(&self) -> (u32, u32) {
        squares_of(self.pattern)
    }

    /// Width and height of the squares' area, metres.
    pub fn size_m(&self) -> (f64, f64) {
        let (nx, ny) = self.squares();
        (f64::from(nx) * self.square_m, f64::from(ny) * self.square_m)
    }

    /// Width of the white margin printed around the squares, metres (one square).
    pub fn margin_m(&self) -> f64 {
        self.square_m
    }

    /// The inner corners (where four squares meet) in the board frame, row by row from the
    /// top-left: OpenCV's order for a ChArUco board's corner ids, and the order OpenCV's
    /// chessboard detector reports an upright chessboard's corners in.
    pub fn inner_corners(&self) -> Vec<[f64; 2]> {
        let (nx, ny) = self.squares();
        (1..ny)
            .flat_map(|y| {
                (1..nx).map(move |x| [f64::from(x) * self.square_m, f64::from(y) * self.square_m])
            })
            .collect()
    }

    /// The printed sheet's outline (the squares and the margin), corners clockwise from the
    /// top-left, board frame.
    pub fn sheet_corners(&self) -> [[f64; 2]; 4] {
        let (w, h) = self.size_m();
        let m = self.margin_m();
        [[-m, -m], [w + m, -m], [w + m, h + m], [-m, h + m]]
    }

    /// The albedo of the sheet at `(x, y)` of the board frame, metres; `None` off the sheet.
    pub fn albedo(&self, x: f64, y: f64) -> Option<f32> {
        let (w, h) = self.size_m();
        let m = self.margin_m();
        if !(-m..w + m).contains(&x) || !(-m..h + m).contains(&y) {
            return None;
        }
        if !(0.0..w).contains(&x) || !(0.0..h).contains(&y) {
            return Some(PAPER);
        }
        let (nx, _) = self.squares();
        let (sx, sy) = (x / self.square_m, y / self.square_m);
        let (i, j) = (sx.floor() as u32, sy.floor() as u32);
        if (i + j) % 2 == 0 {
            return Some(INK);
        }
        let (BoardPattern::Charuco { marker_m, .. }, Some(Some(id))) = (
            self.pattern,
            self.markers.get((j * nx + i) as usize).copied(),
        ) else {
            return Some(PAPER);
        };
        // The marker centred in its square, in cells of marker_m / 8 from its top-left.
        let offset = (self.square_m - marker_m) / 2.0;
        let cell = marker_m / aruco::MARKER_CELLS as f64;
        let (u, v) = (
            (x - f64::from(i) * self.square_m - offset) / cell,
            (y - f64::from(j) * self.square_m - offset) / cell,
        );
        let cells = aruco::MARKER_CELLS as f64;
        if !(0.0..cells).contains(&u) || !(0.0..cells).contains(&v) {
            return Some(PAPER);
        }
        match aruco::is_black(id, v as usize, u as usize) {
            Some(true) => Some(INK),
            _ => Some(PAPER),
        }
    }
}

fn squares_of(pattern: BoardPattern) -> (u32, u32) {
    match pattern {
        BoardPattern::Chessboard { cols, rows } => (cols.saturating_add(1), rows.saturating_add(1)),
        BoardPattern::Charuco {
            squares_x,
            squares_y,
            ..
        } => (squares_x, squares_y),
    }
}

/// Where a board is in front of the camera: a point `p_b` of the board frame is at
/// `r_c_b p_b + t_c_b` in the camera frame (x right, y down, z forward), metres.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BoardPose {
    /// Rotation camera-from-board, row-major.
    pub r_c_b: [[f64; 3]; 3],
    /// The board frame's origin (the squares' top-left corner) in the camera frame, metres.
    pub t_c_b: [f64; 3],
}

impl BoardPose {
    /// A point of the board frame in the camera frame.
    pub fn to_camera(&self, p_b: [f64; 3]) -> [f64; 3] {
        let (r, t) = (&self.r_c_b, self.t_c_b);
        [0, 1, 2].map(|i| r[i][0] * p_b[0] + r[i][1] * p_b[1] + r[i][2] * p_b[2] + t[i])
    }
}

/// How the boards are placed.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardPoseConfig {
    /// Widths of the board's squares in the image, as shares of the image width, used in
    /// turn: one per distance.
    pub fills: Vec<f64>,
    /// The board's centre is aimed at each cell of a `grid` x `grid` partition of the image in
    /// turn, so that the set covers the field of view (corners and edges, where the
    /// distortion shows, included).
    pub grid: u32,
    /// Smallest and largest tilt of the board away from facing the camera, degrees.
    pub tilt_deg: (f64, f64),
    /// Largest turn of the board about its normal, degrees either way.
    pub max_roll_deg: f64,
    /// Smallest distance of the printed sheet from the image border, pixels.
    pub margin_px: f64,
}

impl Default for BoardPoseConfig {
    fn default() -> Self {
        BoardPoseConfig {
            fills: vec![0.6, 0.45, 0.32],
            grid: 3,
            // A board facing the camera leaves focal length and distance confounded: every view
            // is tilted, by at most 45 degrees (beyond that the far squares foreshorten below
            // what a corner detector finds reliably).
            tilt_deg: (15.0, 45.0),
            max_roll_deg: 20.0,
            margin_px: 4.0,
        }
    }
}

/// Why board placements could not be drawn.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardPoseError {
    /// The lens has no usable field (no ray through the image centre, or a bad size).
    #[error("camera {width}x{height}: the lens cannot be inverted across the image")]
    Lens {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
    /// No placement of view `view` kept the whole sheet in the image.
    #[error(
        "no placement of the board keeps the whole sheet inside the {width}x{height} image \
         (view {view}, {attempts} tries)"
    )]
    NoRoom {
        /// The view that could not be placed (0-based).
        view: usize,
        /// Placements tried.
        attempts: usize,
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
    },
}

/// `count` seeded placements of `board` in front of `lens` (see [`BoardPoseConfig`]); the same
/// inputs and `seed` give the same poses.
pub fn board_poses(
    lens: &Intrinsics,
    board: &CalibrationBoard,
    count: usize,
    seed: u64,
    config: &BoardPoseConfig,
) -> Result<Vec<BoardPose>, BoardPoseError> {
    const ATTEMPTS: usize = 600;
    let lens_error = BoardPoseError::Lens {
        width: lens.width,
        height: lens.height,
    };
    if !lens.is_usable() || config.fills.is_empty() {
        return Err(lens_error);
    }
    let (w, h) = (f64::from(lens.width), f64::from(lens.height));
    // The widest field the image sees (normalised radius): a point beyond it cannot be in the
    // image, however a strong distortion would fold its projection back in.
    let corners = [
        (0.0, 0.0),
        (w - 1.0, 0.0),
        (0.0, h - 1.0),
        (w - 1.0, h - 1.0),
    ];
    let mut max_radius = 0.0f64;
    for (u, v) in corners {
        let (x, y) = lens.undistort(u, v).ok_or(lens_error.clone())?;
        max_radius = max_radius.max(x.hypot(y));
    }
    let grid = config.grid.max(1);
    let cells = (grid * grid) as usize;
    let (bw, bh) = board.size_m();
    let centre_b = [bw / 2.0, bh / 2.0, 0.0];
    let mut outline: Vec<[f64; 2]> = board.inner_corners();
    let sheet = board.sheet_corners();
    for k in 0..4 {
        let (a, b) = (sheet[k], sheet[(k + 1) % 4]);
        outline.extend((0..16).map(|s| {
            let f = f64::from(s) / 16.0;
            [a[0] + f * (b[0] - a[0]), a[1] + f * (b[1] - a[1])]
        }));
    }
    let mut rng = Rng::new(mix64(seed ^ 0xB0A2_D0CA_11B2));
    let mut poses = Vec::with_capacity(count);
    for view in 0..count {
        let cell = view % cells;
        let (cell_x, cell_y) = ((cell as u32 % grid), (cell as u32 / grid));
        let mut fill = config.fills[(view + view / cells) % config.fills.len()];
        let mut placed = None;
        for attempt in 0..ATTEMPTS {
            // A board too big for its cell is made smaller, a little at a time.
            if attempt > 0 && attempt % 60 == 0 {
                fill *= 0.85;
            }
            let u = (f64::from(cell_x) + rng.uniform()) * w / f64::from(grid) - 0.5;
            let v = (f64::from(cell_y) + rng.uniform()) * h / f64::from(grid) - 0.5;
            let tilt = (config.tilt_deg.0
                + (config.tilt_deg.1 - config.tilt_deg.0) * rng.uniform())
            .to_radians();
            let tilt_axis = std::f64::consts::TAU * rng.uniform();
            let roll = ((2.0 * rng.uniform() - 1.0) * config.max_roll_deg).to_radians();
            let Some(ray) = lens.ray(u, v) else {
                continue;
            };
            let depth = lens.fx * bw / (fill * w);
            let centre_c = ray.map(|r| r * depth / ray[2]);
            // Turned about its normal, tilted about an axis in its plane, then faced along the
            // ray: the tilt is the angle between the board's normal and the viewing ray.
            let r_c_b = mat_mul(
                &facing(ray),
                &mat_mul(
                    &axis_angle([tilt_axis.cos(), tilt_axis.sin(), 0.0], tilt),
                    &axis_angle([0.0, 0.0, 1.0], roll),
                ),
            );
            let rc = mat_vec(&r_c_b, centre_b);
            let pose = BoardPose {
                r_c_b,
                t_c_b: [0, 1, 2].map(|i| centre_c[i] - rc[i]),
            };
            let inside = outline.iter().all(|p| {
                let q = pose.to_camera([p[0], p[1], 0.0]);
                if q[2] < 0.05 || (q[0] / q[2]).hypot(q[1] / q[2]) >= max_radius {
                    return false;
                }
                lens.project(q).is_some_and(|px| {
                    let m = config.margin_px;
                    (m..w - 1.0 - m).contains(&px[0]) && (m..h - 1.0 - m).contains(&px[1])
                })
            });
            if inside {
                placed = Some(pose);
                break;
            }
        }
        poses.push(placed.ok_or(BoardPoseError::NoRoom {
            view,
            attempts: ATTEMPTS,
            width: lens.width,
            height: lens.height,
        })?);
    }
    Ok(poses)
}

/// The rotation about unit `axis` by `angle` radians (Rodrigues).
fn axis_angle(axis: [f64; 3], angle: f64) -> [[f64; 3]; 3] {
    let (s, c) = angle.sin_cos();
    let [x, y, z] = axis;
    let t = 1.0 - c;
    [
        [c + x * x * t, x * y * t - z * s, x * z * t + y * s],
        [y * x * t + z * s, c + y * y * t, y * z * t - x * s],
        [z * x * t - y * s, z * y * t + x * s, c + z * z * t],
    ]
}

/// The smallest rotation that turns the camera's z axis onto the unit ray `d`: a board
/// rotated by it faces the camera along that ray.
fn facing(d: [f64; 3]) -> [[f64; 3]; 3] {
    let axis = [-d[1], d[0], 0.0];
    let s = axis[0].hypot(axis[1]);
    if s < 1e-12 {
        return axis_angle([0.0, 0.0, 1.0], 0.0);
    }
    axis_angle([axis[0] / s, axis[1] / s, 0.0], s.atan2(d[2]))
}

fn mat_mul(a: &[[f64; 3]; 3], b: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    [0, 1, 2].map(|i| [0, 1, 2].map(|j| (0..3).map(|k| a[i][k] * b[k][j]).sum()))
}

fn mat_vec(a: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| a[i][0] * v[0] + a[i][1] * v[1] + a[i][2] * v[2])
}

/// Renders one board through one lens.
#[derive(Debug, Clone)]
pub struct BoardRenderer {
    board: CalibrationBoard,
    rays: PixelRays,
    threads: usize,
    normals: NormalTable,
}

impl BoardRenderer {
    /// The renderer of `board` through `lens`; the lens is inverted once here.
    pub fn new(lens: &Intrinsics, board: CalibrationBoard) -> BoardRenderer {
        BoardRenderer {
            board,
            rays: PixelRays::new(lens),
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            normals: NormalTable::new(),
        }
    }

    /// The same renderer rendering with `threads` threads (at least one).
    pub fn with_threads(mut self, threads: usize) -> BoardRenderer {
        self.threads = threads.max(1);
        self
    }

    /// The board seen at `pose` as 8-bit RGB, row-major, `width * height * 3` bytes, through
    /// `look` with its sensor noise fixed by `noise_seed`.
    pub fn render(&self, pose: &BoardPose, look: &PhotoLook, noise_seed: u64) -> Vec<u8> {
        let (w, h) = self.rays.size();
        let develop = Development::new(look, &self.normals, noise_seed);
        let normal = [pose.r_c_b[0][2], pose.r_c_b[1][2], pose.r_c_b[2][2]];
        let on_board = |col: usize, row: usize| -> Option<[f64; 2]> {
            let d = self.rays.at(col, row)?.map(f64::from);
            let along = normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2];
            let reach =
                normal[0] * pose.t_c_b[0] + normal[1] * pose.t_c_b[1] + normal[2] * pose.t_c_b[2];
            let s = reach / along;
            if !(s.is_finite() && s > 0.0) {
                return None;
            }
            let p = [0, 1, 2].map(|k| s * d[k] - pose.t_c_b[k]);
            let r = &pose.r_c_b;
            Some([0, 1].map(|j| r[0][j] * p[0] + r[1][j] * p[1] + r[2][j] * p[2]))
        };
        let ambient = look.ambient;
        let radiance = |col: usize, row: usize| -> [f32; 3] {
            let Some(centre) = on_board(col, row) else {
                return [BACKGROUND; 3];
            };
            // The sheet is lit as the query photos' walls are: an ambient share and the rest
            // falling off with the cosine to the viewing ray. What is behind it is not lit by
            // the board's plane.
            let cos = self.rays.at(col, row).map_or(1.0, |d| {
                let d = d.map(f64::from);
                (normal[0] * d[0] + normal[1] * d[1] + normal[2] * d[2]).abs()
            });
            let light = ambient + (1.0 - ambient) * cos as f32;
            let seen = |x: f64, y: f64| self.board.albedo(x, y).map_or(BACKGROUND, |a| a * light);
            // The pixel's footprint on the sheet from its neighbours (central differences; one
            // sided at the image border).
            let step = |a: Option<[f64; 2]>, b: Option<[f64; 2]>, span: f64| match (a, b) {
                (Some(a), Some(b)) => Some([(b[0] - a[0]) / span, (b[1] - a[1]) / span]),
                _ => None,
            };
            let across = step(
                on_board(col.saturating_sub(1), row),
                on_board(col + 1, row),
                (col + 1).min(w - 1) as f64 - col.saturating_sub(1) as f64,
            );
            let down = step(
                on_board(col, row.saturating_sub(1)),
                on_board(col, row + 1),
                (row + 1).min(h - 1) as f64 - row.saturating_sub(1) as f64,
            );
            let value = match (across, down) {
                (Some(a), Some(d)) => {
                    let mut sum = 0.0f32;
                    for sy in 0..SUPERSAMPLE {
                        for sx in 0..SUPERSAMPLE {
                            let ox = (sx as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                            let oy = (sy as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                            sum += seen(
                                centre[0] + ox * a[0] + oy * d[0],
                                centre[1] + ox * a[1] + oy * d[1],
                            );
                        }
                    }
                    sum / (SUPERSAMPLE * SUPERSAMPLE) as f32
                }
                _ => seen(centre[0], centre[1]),
            };
            [value; 3]
        };
        render_rows(w, h, self.threads, |row, out| {
            develop.row(row, w, h, out, |col| radiance(col, row))
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Intrinsics {
        Intrinsics {
            width: 640,
            height: 480,
            fx: 520.0,
            fy: 521.0,
            cx: 318.2,
            cy: 243.9,
            distortion: [-0.2, 0.05, 0.0005, -0.0003, 0.0],
        }
    }

    #[test]
    fn a_chessboard_alternates_from_a_black_top_left_square() {
        let b = CalibrationBoard::new(BoardPattern::Chessboard { cols: 4, rows: 3 }, 0.03)
            .expect("board");
        assert_eq!(b.squares(), (5, 4));
        assert_eq!(b.albedo(0.015, 0.015), Some(INK));
        assert_eq!(b.albedo(0.045, 0.015), Some(PAPER));
        assert_eq!(b.albedo(0.045, 0.045), Some(INK));
        assert_eq!(b.albedo(-0.01, 0.05), Some(PAPER), "margin");
        assert_eq!(b.albedo(-0.031, 0.05), None, "off the sheet");
        let corners = b.inner_corners();
        assert_eq!(corners.len(), 12);
        assert_eq!(corners[0], [0.03, 0.03]);
        assert_eq!(corners[4], [0.03, 0.06], "row by row");
    }

    #[test]
    fn charuco_markers_sit_in_the_white_squares_in_opencvs_order() {
        let b = CalibrationBoard::new(
            BoardPattern::Charuco {
                squares_x: 5,
                squares_y: 4,
                marker_m: 0.03,
            },
            0.04,
        )
        .expect("board");
        // Square (1, 0) holds marker 0, (0, 1) marker 2: ids row by row.
        assert_eq!(b.markers[1], Some(0));
        assert_eq!(b.markers[3], Some(1));
        assert_eq!(b.markers[5], Some(2));
        assert_eq!(b.markers[0], None);
        // The marker's border is black, the square's rim around it white.
        assert_eq!(b.albedo(0.04 + 0.006, 0.006), Some(INK));
        assert_eq!(b.albedo(0.04 + 0.003, 0.003), Some(PAPER));
        assert!(matches!(
            CalibrationBoard::new(
                BoardPattern::Charuco {
                    squares_x: 30,
                    squares_y: 20,
                    marker_m: 0.01
                },
                0.02
            ),
            Err(BoardError::TooManyMarkers { markers: 300, .. })
        ));
        assert!(CalibrationBoard::new(
            BoardPattern::Charuco {
                squares_x: 5,
                squares_y: 4,
                marker_m: 0.05
            },
            0.04
        )
        .is_err());
    }

    #[test]
    fn placements_cover_the_image_and_keep_the_sheet_inside() {
        let lens = lens();
        let board =
            CalibrationBoard::new(BoardPattern::Chessboard { cols: 9, rows: 6 }, 0.025).unwrap();
        let config = BoardPoseConfig::default();
        let poses = board_poses(&lens, &board, 18, 5, &config).expect("poses");
        assert_eq!(poses, board_poses(&lens, &board, 18, 5, &config).unwrap());
        let mut cells = [0usize; 9];
        for pose in &poses {
            let (bw, bh) = board.size_m();
            let c = lens
                .project(pose.to_camera([bw / 2.0, bh / 2.0, 0.0]))
                .unwrap();
            let cell =
                (c[0] / 640.0 * 3.0).floor() as usize + 3 * (c[1] / 480.0 * 3.0).floor() as usize;
            cells[cell.min(8)] += 1;
            for p in board.sheet_corners() {
                let q = lens.project(pose.to_camera([p[0], p[1], 0.0])).unwrap();
                assert!(
                    (0.0..640.0).contains(&q[0]) && (0.0..480.0).contains(&q[1]),
                    "{q:?}"
                );
            }
            // Tilted 15 to 45 degrees from facing the camera along its ray.
            let ray = pose.to_camera([bw / 2.0, bh / 2.0, 0.0]);
            let n = [pose.r_c_b[0][2], pose.r_c_b[1][2], pose.r_c_b[2][2]];
            let cos = (n[0] * ray[0] + n[1] * ray[1] + n[2] * ray[2])
                / (ray[0] * ray[0] + ray[1] * ray[1] + ray[2] * ray[2]).sqrt();
            let tilt = cos.acos().to_degrees();
            assert!((14.9..45.1).contains(&tilt), "tilt {tilt}");
        }
        assert!(
            cells.iter().all(|&n| n >= 1),
            "every part of the image: {cells:?}"
        );
    }

    #[test]
    fn a_rendered_board_shows_its_squares_where_the_lens_projects_them() {
        let lens = lens();
        let board =
            CalibrationBoard::new(BoardPattern::Chessboard { cols: 4, rows: 3 }, 0.05).unwrap();
        let pose = BoardPose {
            r_c_b: axis_angle([1.0, 0.0, 0.0], 0.0),
            t_c_b: [-0.125, -0.1, 0.8],
        };
        let look = PhotoLook {
            noise_sigma_dn: 0.0,
            vignetting: 0.0,
            ..PhotoLook::seeded(1)
        };
        let r = BoardRenderer::new(&lens, board.clone()).with_threads(2);
        let rgb = r.render(&pose, &look, 3);
        assert_eq!(
            rgb,
            BoardRenderer::new(&lens, board)
                .with_threads(1)
                .render(&pose, &look, 3)
        );
        let at = |x: f64, y: f64| {
            let p = lens.project(pose.to_camera([x, y, 0.0])).unwrap();
            rgb[(p[1].round() as usize * 640 + p[0].round() as usize) * 3]
        };
        // The middle of the black top-left square is dark, of its white neighbour bright.
        assert!(at(0.025, 0.025) < 100, "{}", at(0.025, 0.025));
        assert!(at(0.075, 0.025) > 170, "{}", at(0.075, 0.025));
        assert!(at(-0.025, 0.1) > 170, "the margin is paper");
    }
}
