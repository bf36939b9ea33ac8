//! Writes `hal/src/sim/aruco_6x6_250.rs`: OpenCV's predefined ArUco dictionary DICT_6X6_250 as
//! one `u64` bit pattern per marker, so the simulator in `hal` (which has no OpenCV) prints the
//! markers fusion's detector reads.
//!
//! Each marker's bits are read twice, from an 8x8 px drawing (`aruco::drawMarker` at one pixel
//! per cell plus the one-cell border: what a printed marker actually looks like) and from the
//! dictionary's `bytesList` (`Dictionary::getBitsFromByteList`), and the table is written only
//! if both agree, so neither a misread drawing nor a misunderstood byte layout goes unnoticed.
//!
//! Usage: cargo run --release -p fusion --example gen_aruco_table [-- OUT_FILE]
//! (default OUT_FILE: hal/src/sim/aruco_6x6_250.rs in this workspace).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use anyhow::{ensure, Context};
use opencv::aruco::{self, Dictionary, PREDEFINED_DICTIONARY_NAME};
use opencv::core::{self, Mat, Ptr, CV_8UC1};
use opencv::prelude::*;

/// Inner cells per side of a 6x6 marker.
const BITS: i32 = 6;
/// Black border width, cells (OpenCV's default and the printed markers').
const BORDER: i32 = 1;
/// Cells per side including the border.
const CELLS: i32 = BITS + 2 * BORDER;

const COMMAND: &str = "cargo run --release -p fusion --example gen_aruco_table";

fn main() -> anyhow::Result<()> {
    let out = match std::env::args_os().nth(1) {
        Some(path) => PathBuf::from(path),
        None => Path::new(env!("CARGO_MANIFEST_DIR")).join("../hal/src/sim/aruco_6x6_250.rs"),
    };
    let dict = aruco::get_predefined_dictionary(PREDEFINED_DICTIONARY_NAME::DICT_6X6_250)
        .context("getPredefinedDictionary(DICT_6X6_250)")?;
    ensure!(
        dict.marker_size() == BITS,
        "DICT_6X6_250 has {}x{} bits, expected 6x6",
        dict.marker_size(),
        dict.marker_size()
    );
    let count = dict.bytes_list().rows();
    ensure!(
        count == 250,
        "DICT_6X6_250 has {count} markers, expected 250"
    );

    let mut codes = Vec::with_capacity(count as usize);
    for id in 0..count {
        let drawn = code_from_drawing(&dict, id)?;
        let listed = code_from_byte_list(&dict, id)?;
        ensure!(
            drawn == listed,
            "marker {id}: the drawing reads {drawn:#011x} but bytesList holds {listed:#011x}"
        );
        codes.push(drawn);
    }

    let version = core::get_version_string().context("cv::getVersionString")?;
    let source = render(&codes, &version);
    std::fs::write(&out, source).with_context(|| format!("cannot write {}", out.display()))?;
    println!(
        "wrote {} ({} markers, OpenCV {version})",
        out.display(),
        codes.len()
    );
    Ok(())
}

/// Marker `id` drawn at one pixel per cell, read back cell by cell: white = 1.
fn code_from_drawing(dict: &Ptr<Dictionary>, id: i32) -> anyhow::Result<u64> {
    let mut img = Mat::default();
    aruco::draw_marker(dict, id, CELLS, &mut img, BORDER)
        .with_context(|| format!("drawMarker({id})"))?;
    ensure!(
        img.rows() == CELLS && img.cols() == CELLS && img.typ() == CV_8UC1,
        "drawMarker({id}) gave a {}x{} image of type {}, expected {CELLS}x{CELLS} 8-bit gray",
        img.cols(),
        img.rows(),
        img.typ()
    );
    let mut code = 0u64;
    for row in 0..CELLS {
        for col in 0..CELLS {
            let v = *img.at_2d::<u8>(row, col)?;
            ensure!(
                v == 0 || v == 255,
                "marker {id} cell ({row}, {col}) is gray ({v}) at one pixel per cell"
            );
            let inner =
                (BORDER..BORDER + BITS).contains(&row) && (BORDER..BORDER + BITS).contains(&col);
            if !inner {
                ensure!(v == 0, "marker {id}: border cell ({row}, {col}) is white");
                continue;
            }
            code = (code << 1) | u64::from(v == 255);
        }
    }
    Ok(code)
}

/// Marker `id`'s rotation-0 bits from the dictionary's byte list (OpenCV: 1 = white).
fn code_from_byte_list(dict: &Ptr<Dictionary>, id: i32) -> anyhow::Result<u64> {
    let bytes = dict.bytes_list();
    let row = bytes
        .row(id)
        .with_context(|| format!("bytesList.row({id})"))?;
    let bits = Dictionary::get_bits_from_byte_list(&row, BITS)
        .with_context(|| format!("getBitsFromByteList({id})"))?;
    let mut code = 0u64;
    for r in 0..BITS {
        for c in 0..BITS {
            let b = *bits.at_2d::<u8>(r, c)?;
            ensure!(b <= 1, "marker {id} bit ({r}, {c}) = {b}, expected 0 or 1");
            code = (code << 1) | u64::from(b);
        }
    }
    Ok(code)
}

/// The generated module. Each literal is written in binary with one `_`-separated group per
/// row, so the file shows the markers' pictures and rustfmt leaves it as it is.
fn render(codes: &[u64], version: &str) -> String {
    let header = [
        "//! OpenCV's predefined ArUco dictionary DICT_6X6_250, one bit pattern per marker, for",
        "//! the simulator, which prints markers without OpenCV (see [`super`]).",
        "//!",
        &format!("//! @generated by `{COMMAND}`"),
        &format!("//! from OpenCV {version} (`cv::aruco::getPredefinedDictionary(DICT_6X6_250)`)."),
        "//! Do not edit: rerun the generator. `fusion/tests/aruco_dictionary.rs` checks every",
        "//! cell against OpenCV's drawings.",
        "",
        "/// DICT_6X6_250 marker `id` at rotation 0, as printed: its 6x6 inner cells row-major",
        "/// from the top-left, bit 35 = top-left cell, bit 0 = bottom-right cell; 1 = white,",
        "/// 0 = black (OpenCV's own bit convention). Each literal's `_`-separated groups are the",
        "/// rows, top first.",
    ];
    let mut s = header.join("\n");
    let _ = writeln!(s, "\npub const DICT_6X6_250: [u64; {}] = [", codes.len());
    for (id, code) in codes.iter().enumerate() {
        let rows: Vec<String> = (0..BITS)
            .map(|r| {
                let shift = (BITS - 1 - r) * BITS;
                format!("{:06b}", (code >> shift) & 0b11_1111)
            })
            .collect();
        let _ = writeln!(s, "    0b{}, // {id}", rows.join("_"));
    }
    s.push_str("];\n");
    s
}
