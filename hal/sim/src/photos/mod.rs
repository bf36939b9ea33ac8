//! Simulated query photos: what a cheap camera (a phone) sees of a run's building from poses
//! a person might take it from, with the poses as ground truth, for localizing against the
//! run's geo-tagged database (issue 14, thesis Experiment 4) and scoring it.
//!
//! - [`pinhole`]: the camera (a lens at a full 3D pose) and the per-pixel rays of its lens.
//! - [`render`]: one photo, every pixel cast in 3D, through a phone's processing.
//! - [`query`]: seeded query poses along the cart's path, the benchmark's distribution.
//! - [`board`]: calibration boards (chessboard, ChArUco) placed in front of a camera and
//!   rendered through its lens, for scoring intrinsics calibration against the lens.
//!
//! [`render_photos`] writes a photo set: `DIR/NNNN.png` (8-bit RGB, in pose order from 0000,
//! [`photo_file_name`]) and `DIR/truth.tum` ([`TRUTH_TUM`], the poses as rendered, camera in E,
//! x right, y down, z forward: [`crate::truth::write_camera_poses_tum`]); the binary adds
//! `DIR/camera.toml` ([`CAMERA_TOML`], the camera description). [`phone_lens`] is the phone
//! preset (`truthcart sim photos --camera phone`).
//!
//! [`render_board_images`] writes a calibration image set the same way: `DIR/NNNN.png` and
//! `DIR/boards.csv` ([`BOARDS_CSV`], each board's true pose in the camera frame); the binary
//! adds `DIR/camera.toml`, the lens they were rendered through.

pub mod board;
pub mod pinhole;
pub mod query;
pub mod render;

use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::time::Instant;

use hal::intrinsics::Intrinsics;
use hal::record::TruthDir;

use super::rng::mix64;
use super::truth::{
    quaternion_xyzw, read_platform_tum, write_camera_poses_tum, CameraPose, TruthReadError,
};
use super::world::World;
use super::world_file::WorldFileError;

pub use board::{
    board_poses, BoardError, BoardPattern, BoardPose, BoardPoseConfig, BoardPoseError,
    BoardRenderer, CalibrationBoard,
};
pub use pinhole::{PhotoCamera, PixelRays};
pub use query::{hand_held_rotation, query_poses, QueryPoseConfig, QueryPoseError};
pub use render::{PhotoLook, PhotoRenderer};

/// The poses a photo set was rendered from, in its directory.
pub const TRUTH_TUM: &str = "truth.tum";
/// The camera description of a photo set, in its directory.
pub const CAMERA_TOML: &str = "camera.toml";
/// The boards' true poses of a calibration image set, in its directory: CSV
/// `image,x_m,y_m,z_m,qx,qy,qz,qw`, the board frame's origin in the camera frame and the
/// rotation camera-from-board ([`BoardPose`]).
pub const BOARDS_CSV: &str = "boards.csv";

/// The file name of photo `index` of a set: `0000.png`, `0001.png`, ...
pub fn photo_file_name(index: usize) -> String {
    format!("{index:04}.png")
}

/// The phone preset: 1920 x 1080, 65 degrees horizontal field of view (fx = 960 / tan 32.5
/// deg), a principal point a little off centre as real phones have, and mild pincushion
/// distortion (k1 = 0.05, k2 = -0.02).
pub fn phone_lens() -> Intrinsics {
    Intrinsics {
        width: 1920,
        height: 1080,
        fx: 1507.0,
        fy: 1507.0,
        cx: 961.3,
        cy: 538.2,
        distortion: [0.05, -0.02, 0.0, 0.0, 0.0],
    }
}

/// Why photos could not be made.
#[derive(Debug, thiserror::Error)]
pub enum PhotoError {
    /// The run's world file.
    #[error(transparent)]
    World(#[from] WorldFileError),
    /// A truth or pose file.
    #[error(transparent)]
    Truth(#[from] TruthReadError),
    /// Query poses could not be drawn.
    #[error(transparent)]
    QueryPoses(#[from] QueryPoseError),
    /// Board placements could not be drawn.
    #[error(transparent)]
    BoardPoses(#[from] BoardPoseError),
    /// No pose to render.
    #[error("no pose to render")]
    NoPoses,
    /// A lens the renderer cannot image through.
    #[error("camera {width}x{height}: {reason}")]
    Intrinsics {
        /// Image width.
        width: u32,
        /// Image height.
        height: u32,
        /// What is wrong.
        reason: String,
    },
    /// Writing a file.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Encoding a PNG.
    #[error("{}: PNG encoding: {message}", path.display())]
    Png {
        /// The file.
        path: PathBuf,
        /// The encoder's message.
        message: String,
    },
}

/// What [`render_photos`] made.
#[derive(Debug, Clone, PartialEq)]
pub struct PhotoSetSummary {
    /// Photos written.
    pub photos: usize,
    /// Wall time rendering (without encoding), seconds per photo, mean.
    pub render_s_per_photo: f64,
    /// Wall time of the whole set (lens inversion, rendering, encoding, writing), seconds.
    pub wall_s: f64,
}

/// The seeds of photo `index` of a set made with `seed`: its look and its sensor noise.
fn photo_seeds(seed: u64, index: usize) -> (u64, u64) {
    let look = mix64(seed ^ (index as u64).wrapping_mul(0x9E37_79B9_7F4A_7C15));
    (look, mix64(look ^ 0x0015_E500_15E5))
}

/// Renders `world` through `lens` from each of `poses` into `out` (created if needed):
/// `NNNN.png` per pose and `truth.tum`. Each photo's look and noise are seeded by `seed` and
/// its index, so the same inputs write the same bytes. `progress` is called with the number
/// of photos written after each.
pub fn render_photos(
    world: &World,
    lens: &Intrinsics,
    poses: &[CameraPose],
    out: &Path,
    seed: u64,
    threads: usize,
    mut progress: impl FnMut(usize),
) -> Result<PhotoSetSummary, PhotoError> {
    // The lens is checked before a renderer is built on it (render_set checks it again).
    check_lens(lens)?;
    let renderer = PhotoRenderer::new(world, *lens).with_threads(threads);
    let summary = render_set(lens, poses.len(), out, &mut progress, |i, _| {
        let (look_seed, noise_seed) = photo_seeds(seed, i);
        Ok(renderer.render(&poses[i], &PhotoLook::seeded(look_seed), noise_seed))
    })?;
    let truth = out.join(TRUTH_TUM);
    let io = |source| PhotoError::Io {
        path: truth.clone(),
        source,
    };
    let mut w = BufWriter::new(std::fs::File::create(&truth).map_err(io)?);
    write_camera_poses_tum(&mut w, poses).map_err(io)?;
    std::io::Write::flush(&mut w).map_err(io)?;
    Ok(summary)
}

/// The loop both image sets share: check the lens, create `out`, render image `i` of `count`
/// with `render(i, its file name)` and write it as `NNNN.png`, timing the rendering alone and
/// calling `progress` after each.
fn render_set(
    lens: &Intrinsics,
    count: usize,
    out: &Path,
    progress: &mut impl FnMut(usize),
    mut render: impl FnMut(usize, &str) -> Result<Vec<u8>, PhotoError>,
) -> Result<PhotoSetSummary, PhotoError> {
    let start = Instant::now();
    if count == 0 {
        return Err(PhotoError::NoPoses);
    }
    check_lens(lens)?;
    std::fs::create_dir_all(out).map_err(|source| PhotoError::Io {
        path: out.to_owned(),
        source,
    })?;
    let mut render_s = 0.0;
    for i in 0..count {
        let name = photo_file_name(i);
        let t = Instant::now();
        let rgb = render(i, &name)?;
        render_s += t.elapsed().as_secs_f64();
        write_png(&out.join(&name), lens.width, lens.height, &rgb)?;
        progress(i + 1);
    }
    Ok(PhotoSetSummary {
        photos: count,
        render_s_per_photo: render_s / count as f64,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

/// Renders `board` through `lens` at each of `poses` into `out` (created if needed):
/// `NNNN.png` per pose and `boards.csv`. Each image's look (exposure, white balance, tone curve,
/// vignetting) and sensor noise are seeded by `seed` and its index, as [`render_photos`]'s are.
/// `progress` is called with the number of images written after each.
pub fn render_board_images(
    lens: &Intrinsics,
    board: &CalibrationBoard,
    poses: &[BoardPose],
    out: &Path,
    seed: u64,
    threads: usize,
    mut progress: impl FnMut(usize),
) -> Result<PhotoSetSummary, PhotoError> {
    check_lens(lens)?;
    let renderer = BoardRenderer::new(lens, board.clone()).with_threads(threads);
    let mut csv = String::from("image,x_m,y_m,z_m,qx,qy,qz,qw\n");
    let summary = render_set(lens, poses.len(), out, &mut progress, |i, name| {
        let pose = &poses[i];
        let (look_seed, noise_seed) = photo_seeds(seed, i);
        let rgb = renderer.render(pose, &PhotoLook::seeded(look_seed), noise_seed);
        let [x, y, z] = pose.t_c_b;
        let [qx, qy, qz, qw] = quaternion_xyzw(&pose.r_c_b);
        csv.push_str(&format!(
            "{name},{x:.9},{y:.9},{z:.9},{qx:.12},{qy:.12},{qz:.12},{qw:.12}\n"
        ));
        Ok(rgb)
    })?;
    let path = out.join(BOARDS_CSV);
    std::fs::write(&path, csv).map_err(|source| PhotoError::Io { path, source })?;
    Ok(summary)
}

/// Query poses for a simulated run: `n` draws of the benchmark's distribution along the cart's
/// path in the run's world (`truth/world.toml`, `truth/platform.tum`).
pub fn query_poses_of_run(
    truth: &TruthDir,
    n: usize,
    seed: u64,
) -> Result<Vec<CameraPose>, PhotoError> {
    let world = World::load(truth.world_toml())?;
    let path = read_platform_tum(&truth.platform_tum())?;
    Ok(query_poses(
        &world,
        &path,
        n,
        seed,
        &QueryPoseConfig::default(),
    )?)
}

/// Refuses lenses the renderer cannot image through (no pixel, or a distortion that folds the
/// image over so the centre pixel has no ray).
fn check_lens(lens: &Intrinsics) -> Result<(), PhotoError> {
    let bad = |reason: &str| PhotoError::Intrinsics {
        width: lens.width,
        height: lens.height,
        reason: reason.to_owned(),
    };
    if lens.width == 0 || lens.height == 0 || lens.width > 16_384 || lens.height > 16_384 {
        return Err(bad("image size must be 1 to 16384 pixels per side"));
    }
    let corners = [
        (0.0, 0.0),
        (f64::from(lens.width - 1), 0.0),
        (0.0, f64::from(lens.height - 1)),
        (f64::from(lens.width - 1), f64::from(lens.height - 1)),
    ];
    if corners.iter().any(|&(u, v)| lens.ray(u, v).is_none()) {
        return Err(bad(
            "the distortion cannot be inverted at the image corners (not a monotonic lens)",
        ));
    }
    Ok(())
}

/// Writes 8-bit RGB as a PNG (fast compression: the photos are noisy, and a better ratio
/// costs more time than it saves disk).
pub fn write_png(path: &Path, width: u32, height: u32, rgb: &[u8]) -> Result<(), PhotoError> {
    let file = std::fs::File::create(path).map_err(|source| PhotoError::Io {
        path: path.to_owned(),
        source,
    })?;
    let png_error = |e: png::EncodingError| PhotoError::Png {
        path: path.to_owned(),
        message: e.to_string(),
    };
    let mut encoder = png::Encoder::new(BufWriter::new(file), width, height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(png_error)?;
    writer.write_image_data(rgb).map_err(png_error)?;
    writer.finish().map_err(png_error)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_photo_set_is_written_reproducibly_and_reads_back() {
        let world = World::thesis_hallway();
        let lens = phone_lens().scaled_to(160, 90);
        let poses = [
            CameraPose {
                t_s: 0.0,
                centre: [5.0, 1.2, 1.4],
                r_e_c: hand_held_rotation(0.0, 0.05, 0.02),
            },
            CameraPose {
                t_s: 1.0,
                centre: [2.0, 1.0, 1.1],
                r_e_c: hand_held_rotation(-1.2, -0.1, 0.0),
            },
        ];
        let dir = tempfile::tempdir().expect("tempdir");
        let (a, b) = (dir.path().join("a"), dir.path().join("b"));
        let mut seen = Vec::new();
        let s = render_photos(&world, &lens, &poses, &a, 3, 2, |n| seen.push(n)).expect("a");
        assert_eq!((s.photos, seen), (2, vec![1, 2]));
        render_photos(&world, &lens, &poses, &b, 3, 1, |_| {}).expect("b");
        for name in [photo_file_name(0), photo_file_name(1), TRUTH_TUM.to_owned()] {
            let (x, y) = (
                std::fs::read(a.join(&name)).expect("a"),
                std::fs::read(b.join(&name)).expect("b"),
            );
            assert_eq!(x, y, "{name}: same seed, same bytes, whatever the threads");
        }
        let back = crate::truth::read_camera_poses_tum(&a.join(TRUTH_TUM)).expect("truth");
        for (p, q) in back.iter().zip(&poses) {
            assert_eq!(p.t_s, q.t_s);
            for k in 0..3 {
                assert!((p.centre[k] - q.centre[k]).abs() < 1e-9);
                for j in 0..3 {
                    assert!((p.r_e_c[k][j] - q.r_e_c[k][j]).abs() < 1e-9);
                }
            }
        }
        let decoder = png::Decoder::new(std::io::BufReader::new(
            std::fs::File::open(a.join(photo_file_name(0))).expect("png"),
        ));
        let reader = decoder.read_info().expect("a PNG");
        assert_eq!((reader.info().width, reader.info().height), (160, 90));
        assert_eq!(reader.info().color_type, png::ColorType::Rgb);
        assert!(matches!(
            render_photos(&world, &lens, &[], &a, 3, 1, |_| {}),
            Err(PhotoError::NoPoses)
        ));
    }
}
