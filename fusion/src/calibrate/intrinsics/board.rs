//! The calibration board as the command line names it: `chessboard:COLSxROWS:SQUARE_M` or
//! `charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT`.
//!
//! For a chessboard COLSxROWS counts the INNER corners (where four squares meet; OpenCV's
//! `patternSize`), so the common 10 x 7 squares board is `chessboard:9x6:...`. For ChArUco it
//! counts SQUARES (OpenCV's `CharucoBoard` squaresX x squaresY). DICT is the marker dictionary
//! by the configuration's names (`4x4_50` ... `7x7_1000`, `aruco_original`; OpenCV's
//! `DICT_6X6_250` spelling works too).

use std::fmt;
use std::str::FromStr;

use config::markers::UnknownDictionary;
use config::ArucoDictionary;

/// The two forms a board is written in, for error messages.
const FORMS: &str = "chessboard:COLSxROWS:SQUARE_M (inner corners) or \
                     charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT (squares)";
/// Fewest corners or squares per side a board may have (OpenCV's chessboard detector wants
/// more than two inner corners per side).
const MIN_SIDE: u32 = 3;
/// Most corners or squares per side.
const MAX_SIDE: u32 = 64;

/// A calibration board: its pattern and its printed size.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum BoardSpec {
    /// A chessboard of `cols` x `rows` inner corners with squares of side `square_m`.
    Chessboard {
        /// Inner corners along a row (OpenCV's patternSize width).
        cols: u32,
        /// Inner corners along a column (patternSize height).
        rows: u32,
        /// Side of a square, metres.
        square_m: f64,
    },
    /// OpenCV's ChArUco board: `squares_x` x `squares_y` squares of side `square_m`, markers of
    /// side `marker_m` from `dictionary` in the white ones.
    Charuco {
        /// Squares along a row (CharucoBoard's squaresX).
        squares_x: u32,
        /// Squares along a column (squaresY).
        squares_y: u32,
        /// Side of a square, metres.
        square_m: f64,
        /// Side of a marker, metres.
        marker_m: f64,
        /// The markers' dictionary.
        dictionary: ArucoDictionary,
    },
}

/// A board specification that does not parse; every message quotes the specification.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum BoardSpecError {
    /// The kind before the first `:` is neither `chessboard` nor `charuco`.
    #[error("board `{spec}`: unknown kind `{kind}`; expected {FORMS}")]
    UnknownKind {
        /// The specification as given.
        spec: String,
        /// The kind as given.
        kind: String,
    },
    /// Too few or too many `:`-separated fields for the kind.
    #[error("board `{spec}`: {found} fields, a {kind} has {expected} ({form})")]
    Fields {
        /// The specification as given.
        spec: String,
        /// `chessboard` or `charuco`.
        kind: &'static str,
        /// Fields found.
        found: usize,
        /// Fields a board of this kind has.
        expected: usize,
        /// Its form.
        form: &'static str,
    },
    /// The size is not `COLSxROWS` within bounds.
    #[error("board `{spec}`: size `{size}`: {problem}")]
    Size {
        /// The specification as given.
        spec: String,
        /// The size field as given.
        size: String,
        /// What is wrong with it.
        problem: String,
    },
    /// A length that is not a positive number of metres (or a marker not smaller than its
    /// square).
    #[error("board `{spec}`: {what} `{value}`: {problem}")]
    Length {
        /// The specification as given.
        spec: String,
        /// `square` or `marker`.
        what: &'static str,
        /// The field as given.
        value: String,
        /// What is wrong with it.
        problem: String,
    },
    /// The dictionary is not one of the configuration's.
    #[error("board `{spec}`: {source}")]
    Dictionary {
        /// The specification as given.
        spec: String,
        /// The dictionary error (it lists the valid names).
        source: UnknownDictionary,
    },
    /// The board has more white squares than the dictionary has markers.
    #[error(
        "board `{spec}`: {markers} white squares need {markers} markers, but {dictionary} has {ids}"
    )]
    TooManyMarkers {
        /// The specification as given.
        spec: String,
        /// Markers the board needs.
        markers: u32,
        /// The dictionary.
        dictionary: ArucoDictionary,
        /// Markers in it.
        ids: u32,
    },
}

impl BoardSpec {
    /// Side of a square, metres.
    pub fn square_m(&self) -> f64 {
        match *self {
            BoardSpec::Chessboard { square_m, .. } | BoardSpec::Charuco { square_m, .. } => {
                square_m
            }
        }
    }

    /// How many inner corners the board has (all of them are seen in a chessboard view; a
    /// ChArUco view may see a part).
    pub fn corner_count(&self) -> usize {
        match *self {
            BoardSpec::Chessboard { cols, rows, .. } => (cols * rows) as usize,
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                ..
            } => ((squares_x - 1) * (squares_y - 1)) as usize,
        }
    }

    /// The board in words, for tables: `chessboard, 9 x 6 inner corners, 25 mm squares`.
    pub fn describe(&self) -> String {
        match *self {
            BoardSpec::Chessboard {
                cols,
                rows,
                square_m,
            } => format!(
                "chessboard, {cols} x {rows} inner corners, {} mm squares",
                millimetres(square_m)
            ),
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_m,
                marker_m,
                dictionary,
            } => format!(
                "ChArUco, {squares_x} x {squares_y} squares of {} mm, {dictionary} markers of {} mm",
                millimetres(square_m),
                millimetres(marker_m)
            ),
        }
    }
}

fn millimetres(m: f64) -> String {
    let mm = m * 1000.0;
    if (mm - mm.round()).abs() < 1e-9 {
        format!("{mm:.0}")
    } else {
        format!("{mm}")
    }
}

impl fmt::Display for BoardSpec {
    /// The specification as the command line takes it; it parses back to the same board.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match *self {
            BoardSpec::Chessboard {
                cols,
                rows,
                square_m,
            } => write!(f, "chessboard:{cols}x{rows}:{square_m}"),
            BoardSpec::Charuco {
                squares_x,
                squares_y,
                square_m,
                marker_m,
                dictionary,
            } => write!(
                f,
                "charuco:{squares_x}x{squares_y}:{square_m}:{marker_m}:{dictionary}"
            ),
        }
    }
}

impl FromStr for BoardSpec {
    type Err = BoardSpecError;

    fn from_str(s: &str) -> Result<BoardSpec, BoardSpecError> {
        let spec = s.trim();
        let fields: Vec<&str> = spec.split(':').map(str::trim).collect();
        let kind = fields[0].to_ascii_lowercase();
        let (kind, expected, form) = match kind.as_str() {
            "chessboard" => (
                "chessboard",
                3,
                "chessboard:COLSxROWS:SQUARE_M, inner corners",
            ),
            "charuco" => (
                "charuco",
                5,
                "charuco:COLSxROWS:SQUARE_M:MARKER_M:DICT, squares",
            ),
            _ => {
                return Err(BoardSpecError::UnknownKind {
                    spec: spec.to_owned(),
                    kind: fields[0].to_owned(),
                })
            }
        };
        if fields.len() != expected {
            return Err(BoardSpecError::Fields {
                spec: spec.to_owned(),
                kind,
                found: fields.len(),
                expected,
                form,
            });
        }
        let what = if kind == "chessboard" {
            "inner corners"
        } else {
            "squares"
        };
        let (nx, ny) = parse_size(spec, fields[1], what)?;
        let square_m = parse_length(spec, "square", fields[2])?;
        if kind == "chessboard" {
            return Ok(BoardSpec::Chessboard {
                cols: nx,
                rows: ny,
                square_m,
            });
        }
        let marker_m = parse_length(spec, "marker", fields[3])?;
        if marker_m >= square_m {
            return Err(BoardSpecError::Length {
                spec: spec.to_owned(),
                what: "marker",
                value: fields[3].to_owned(),
                problem: format!("must be smaller than the square ({square_m} m)"),
            });
        }
        let dictionary: ArucoDictionary =
            fields[4]
                .parse()
                .map_err(|source| BoardSpecError::Dictionary {
                    spec: spec.to_owned(),
                    source,
                })?;
        // OpenCV puts a marker in every white square: half of them, rounded down.
        let markers = nx * ny / 2;
        if markers > dictionary.id_count() {
            return Err(BoardSpecError::TooManyMarkers {
                spec: spec.to_owned(),
                markers,
                dictionary,
                ids: dictionary.id_count(),
            });
        }
        Ok(BoardSpec::Charuco {
            squares_x: nx,
            squares_y: ny,
            square_m,
            marker_m,
            dictionary,
        })
    }
}

fn parse_size(spec: &str, size: &str, what: &str) -> Result<(u32, u32), BoardSpecError> {
    let bad = |problem: String| BoardSpecError::Size {
        spec: spec.to_owned(),
        size: size.to_owned(),
        problem,
    };
    let (a, b) = size
        .split_once(['x', 'X'])
        .ok_or_else(|| bad(format!("expected COLSxROWS ({what}), e.g. 9x6")))?;
    let count = |v: &str| {
        v.trim()
            .parse::<u32>()
            .ok()
            .filter(|n| (MIN_SIDE..=MAX_SIDE).contains(n))
            .ok_or_else(|| {
                bad(format!(
                    "`{v}` is not a count of {what} from {MIN_SIDE} to {MAX_SIDE}"
                ))
            })
    };
    Ok((count(a)?, count(b)?))
}

fn parse_length(spec: &str, what: &'static str, value: &str) -> Result<f64, BoardSpecError> {
    match value.parse::<f64>() {
        Ok(v) if v.is_finite() && v > 0.0 && v < 10.0 => Ok(v),
        _ => Err(BoardSpecError::Length {
            spec: spec.to_owned(),
            what,
            value: value.to_owned(),
            problem: "expected a side in metres, above 0 and below 10 (e.g. 0.025)".to_owned(),
        }),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn both_kinds_parse_and_print_back() {
        let c: BoardSpec = "chessboard:9x6:0.025".parse().unwrap();
        assert_eq!(
            c,
            BoardSpec::Chessboard {
                cols: 9,
                rows: 6,
                square_m: 0.025
            }
        );
        assert_eq!(c.corner_count(), 54);
        assert_eq!(c.to_string().parse::<BoardSpec>().unwrap(), c);
        assert_eq!(
            c.describe(),
            "chessboard, 9 x 6 inner corners, 25 mm squares"
        );
        let a: BoardSpec = " charuco:7X5:0.04:0.03:DICT_6X6_250 ".parse().unwrap();
        assert_eq!(
            a,
            BoardSpec::Charuco {
                squares_x: 7,
                squares_y: 5,
                square_m: 0.04,
                marker_m: 0.03,
                dictionary: ArucoDictionary::D6x6_250
            }
        );
        assert_eq!(a.to_string(), "charuco:7x5:0.04:0.03:6x6_250");
        assert_eq!(a.corner_count(), 24);
    }

    fn error(spec: &str) -> String {
        spec.parse::<BoardSpec>().unwrap_err().to_string()
    }

    #[test]
    fn every_bad_specification_says_what_is_wrong() {
        assert!(
            error("checkerboard:9x6:0.025")
                .starts_with("board `checkerboard:9x6:0.025`: unknown kind `checkerboard`"),
            "{}",
            error("checkerboard:9x6:0.025")
        );
        assert_eq!(
            error("chessboard:9x6"),
            "board `chessboard:9x6`: 2 fields, a chessboard has 3 \
             (chessboard:COLSxROWS:SQUARE_M, inner corners)"
        );
        assert!(error("chessboard:9*6:0.025").contains("size `9*6`: expected COLSxROWS"));
        assert!(error("chessboard:2x6:0.025")
            .contains("`2` is not a count of inner corners from 3 to 64"));
        assert!(error("chessboard:9x6:-1").contains("square `-1`: expected a side in metres"));
        assert!(error("charuco:5x7:0.04:0.05:6x6_250")
            .contains("marker `0.05`: must be smaller than the square (0.04 m)"));
        assert!(error("charuco:5x7:0.04:0.03:6x6_25").contains("unknown ArUco dictionary"));
        assert_eq!(
            error("charuco:11x11:0.04:0.03:4x4_50"),
            "board `charuco:11x11:0.04:0.03:4x4_50`: 60 white squares need 60 markers, but \
             4x4_50 has 50"
        );
    }
}
