//! ArUco markers as the simulator prints them: OpenCV's DICT_6X6_250 (the dictionary the cart's
//! walls carry, DESIGN.md), cell by cell, without OpenCV.
//!
//! A printed marker is an 8x8 grid of square cells: a one-cell black border around the 6x6
//! cells of its code. Cells are addressed (`row`, `col`) from the top-left of the marker as
//! printed (row down, column right), the orientation OpenCV's `drawMarker` draws and its
//! detector reports corners in, so a marker rendered from [`is_black`] is detected with the
//! same id and corner order.
//!
//! The bit patterns are generated from OpenCV itself (`fusion/examples/gen_aruco_table.rs`);
//! `fusion/tests/aruco_dictionary.rs` proves every cell equal to OpenCV's drawing.

#[path = "aruco_6x6_250.rs"]
mod table;

pub use table::DICT_6X6_250;

/// Code cells per side of a 6x6 marker.
pub const MARKER_BITS: usize = 6;
/// Width of the black border, cells (OpenCV's default, and the markers the thesis printed).
pub const BORDER_BITS: usize = 1;
/// Cells per side of the whole printed marker, border included.
pub const MARKER_CELLS: usize = MARKER_BITS + 2 * BORDER_BITS;

/// Number of markers in the dictionary (ids `0..dictionary_size()`).
pub const fn dictionary_size() -> usize {
    DICT_6X6_250.len()
}

/// Whether cell (`row`, `col`) of printed marker `id` is black, for the full
/// [`MARKER_CELLS`] x [`MARKER_CELLS`] marker including its border; `None` for an id outside
/// the dictionary or a cell outside the marker.
pub fn is_black(id: u32, row: usize, col: usize) -> Option<bool> {
    let code = *DICT_6X6_250.get(usize::try_from(id).ok()?)?;
    if row >= MARKER_CELLS || col >= MARKER_CELLS {
        return None;
    }
    let inner = BORDER_BITS..BORDER_BITS + MARKER_BITS;
    if !inner.contains(&row) || !inner.contains(&col) {
        return Some(true);
    }
    let cell = (row - BORDER_BITS) * MARKER_BITS + (col - BORDER_BITS);
    let bit = MARKER_BITS * MARKER_BITS - 1 - cell;
    // The table follows OpenCV's convention, 1 = white.
    Some((code >> bit) & 1 == 0)
}

#[cfg(test)]
mod tests {
    use super::*;

    const CODE_MASK: u64 = (1 << (MARKER_BITS * MARKER_BITS)) - 1;

    /// `code` turned a quarter turn (clockwise; the tests try all three turns, so the sense
    /// does not matter).
    fn rotate(code: u64) -> u64 {
        let n = MARKER_BITS;
        let bit = |r: usize, c: usize| (code >> (n * n - 1 - (r * n + c))) & 1;
        let mut out = 0;
        for r in 0..n {
            for c in 0..n {
                out = (out << 1) | bit(n - 1 - c, r);
            }
        }
        out
    }

    fn picture(id: u32) -> Vec<String> {
        (0..MARKER_CELLS)
            .map(|r| {
                (0..MARKER_CELLS)
                    .map(|c| {
                        if is_black(id, r, c).unwrap() {
                            '#'
                        } else {
                            '.'
                        }
                    })
                    .collect()
            })
            .collect()
    }

    #[test]
    fn the_dictionary_has_250_six_by_six_codes() {
        assert_eq!(dictionary_size(), 250);
        assert_eq!(MARKER_CELLS, 8);
        for (id, code) in DICT_6X6_250.iter().enumerate() {
            assert_eq!(code & !CODE_MASK, 0, "marker {id} has bits beyond 36");
        }
    }

    #[test]
    fn the_border_is_black() {
        for id in 0..dictionary_size() as u32 {
            for i in 0..MARKER_CELLS {
                for (r, c) in [(0, i), (MARKER_CELLS - 1, i), (i, 0), (i, MARKER_CELLS - 1)] {
                    assert_eq!(
                        is_black(id, r, c),
                        Some(true),
                        "marker {id} cell ({r}, {c})"
                    );
                }
            }
        }
    }

    /// Marker 0 as OpenCV 4.6 draws it (`bytesList` row 0 is 30, 61, 216, 42, 6).
    #[test]
    fn marker_0_is_opencvs() {
        let expected = [
            "########", //
            "####...#", //
            "#.###..#", //
            "#..#...#", //
            "##..####", //
            "###.#.##", //
            "#.##..##", //
            "########",
        ];
        assert_eq!(picture(0), expected);
    }

    #[test]
    fn outside_the_dictionary_or_the_marker_is_none() {
        assert_eq!(is_black(250, 1, 1), None);
        assert_eq!(is_black(u32::MAX, 0, 0), None);
        assert_eq!(is_black(0, MARKER_CELLS, 0), None);
        assert_eq!(is_black(0, 0, MARKER_CELLS), None);
        assert!(is_black(249, MARKER_CELLS - 1, MARKER_CELLS - 1).is_some());
    }

    #[test]
    fn rotate_is_a_quarter_turn() {
        // Top-left cell -> top-right cell (clockwise).
        let top_left = 1 << 35;
        let top_right = 1 << 30;
        assert_eq!(rotate(top_left), top_right);
        for code in DICT_6X6_250 {
            assert_eq!(rotate(rotate(rotate(rotate(code)))), code);
        }
    }

    /// The dictionary's own property (OpenCV: "minimum hamming distance between any two codes
    /// = 11"), which is what lets the detector tell a marker's id and its rotation apart: every
    /// code differs from every other code in any rotation, and from its own turned versions, in
    /// at least 11 cells. Implies the codes are distinct and none equals another's rotation.
    #[test]
    fn codes_are_distinct_in_every_rotation() {
        const MIN_DISTANCE: u32 = 11;
        let rotations: Vec<[u64; 4]> = DICT_6X6_250
            .iter()
            .map(|&c| {
                let r1 = rotate(c);
                let r2 = rotate(r1);
                [c, r1, r2, rotate(r2)]
            })
            .collect();
        for (i, &a) in DICT_6X6_250.iter().enumerate() {
            for (turn, &own) in rotations[i].iter().enumerate().skip(1) {
                let d = (a ^ own).count_ones();
                assert!(
                    d >= MIN_DISTANCE,
                    "marker {i} is {d} cells from its own turn {turn}"
                );
            }
            for (j, rot) in rotations.iter().enumerate().skip(i + 1) {
                for (turn, &b) in rot.iter().enumerate() {
                    let d = (a ^ b).count_ones();
                    assert!(
                        d >= MIN_DISTANCE,
                        "markers {i} and {j} (turned {turn}) differ in only {d} cells"
                    );
                }
            }
        }
    }
}
