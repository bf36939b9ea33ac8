//! The simulator's ArUco table (`sim::aruco`, generated once from OpenCV) is OpenCV's
//! DICT_6X6_250, cell for cell: what the simulator prints is what fusion's detector reads.

use opencv::aruco::{draw_marker, get_predefined_dictionary, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{Mat, CV_8UC1};
use opencv::prelude::*;
use sim::aruco::{self, MARKER_CELLS};

/// Pixels per cell of the comparison drawings: large enough that a cell's centre pixel lies
/// well inside the cell whatever rounding `drawMarker` does at cell edges.
const CELL_PX: i32 = 8;

#[test]
fn every_cell_of_every_marker_equals_opencvs_drawing() {
    let dict = get_predefined_dictionary(PREDEFINED_DICTIONARY_NAME::DICT_6X6_250).unwrap();
    let opencv_count = dict.bytes_list().rows() as usize;
    assert_eq!(aruco::dictionary_size(), opencv_count);
    assert_eq!(dict.marker_size() as usize, aruco::MARKER_BITS);

    let side = MARKER_CELLS as i32 * CELL_PX;
    let mut wrong = Vec::new();
    for id in 0..opencv_count as u32 {
        let mut img = Mat::default();
        draw_marker(&dict, id as i32, side, &mut img, aruco::BORDER_BITS as i32).unwrap();
        assert_eq!((img.rows(), img.cols(), img.typ()), (side, side, CV_8UC1));
        for row in 0..MARKER_CELLS {
            for col in 0..MARKER_CELLS {
                let y = row as i32 * CELL_PX + CELL_PX / 2;
                let x = col as i32 * CELL_PX + CELL_PX / 2;
                let opencv_black = match *img.at_2d::<u8>(y, x).unwrap() {
                    0 => true,
                    255 => false,
                    v => panic!("marker {id} cell ({row}, {col}): gray {v} at its centre"),
                };
                if aruco::is_black(id, row, col) != Some(opencv_black) {
                    wrong.push((id, row, col));
                }
            }
        }
    }
    // Every wrong cell at once, so a damaged table says how damaged it is.
    assert!(
        wrong.is_empty(),
        "{} cells differ from OpenCV (id, row, col): {wrong:?}",
        wrong.len()
    );
    assert_eq!(aruco::is_black(opencv_count as u32, 1, 1), None);
}
