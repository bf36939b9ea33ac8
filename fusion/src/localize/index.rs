//! The localization index on disk: `RUN_DIR/localize/`, written by `truthcart index`, read
//! (memory-mapped) by `truthcart localize` and `truthcart export --format colmap`.
//!
//! # Format (version [`FORMAT_VERSION`])
//!
//! Five files; the binary ones are flat little-endian arrays with no header, sized by the
//! manifest, so that a reader maps them (memmap2) and uses them in place:
//!
//! - `manifest.json`: `{"format": "truthcart-localize", "version": 1, ...}` ([`Manifest`]):
//!   the run, the geo-tag source (`final`), the settings the index was built with, and
//!   - `images`: the indexed database images in index order (image `i` is the `i`-th entry;
//!     correspondences name images by this index): the frame (`frame_id`, `sensor`), the
//!     rectified image's size and pinhole camera (`width`, `height`, `fx`, `fy`, `cx`, `cy`,
//!     pixels, OpenCV's pixel-centre convention), its geo-tag `pose` (the sensor in E:
//!     optical centre `x y z` in metres and rotation `qx qy qz qw` E-from-sensor, sensor axes
//!     x right, y down, z forward), and its slice of the keypoint files (`first_keypoint`,
//!     `keypoints`) with the number of those that have a 3D point (`points`);
//!   - `markers`: the ArUco markers' corners in E (metres, OpenCV's corner order: top-left,
//!     top-right, bottom-right, bottom-left as printed), the wall normal they face along, the
//!     side length, and how many keyframe observations the corners were averaged from (0:
//!     built upright from the centre, normal and side);
//!   - `keypoints` (total), `points` (total with a 3D point), `vocabulary_words`, `vlad_len`.
//! - `keypoints.bin`: one [`KeypointRecord`] (28 bytes: `x y size angle` as f32, pixels and
//!   degrees of the rectified database image, then the keypoint's 3D point in E as three f32,
//!   metres: the LIDAR map's, or triangulated from a track across neighbouring database
//!   images ([`super::tracks`]); NaN when neither gave one) per keypoint, image after image.
//! - `descriptors.bin`: 128 bytes per keypoint in the same order: RootSIFT at the byte scale
//!   of [`super::features`].
//! - `vocabulary.bin`: `vocabulary_words x 128` f32, the visual words
//!   ([`super::vocabulary`]).
//! - `vlad.bin`: `images x vlad_len` f32, one unit VLAD vector per image.
//!
//! The index is written into `localize.partial/` and renamed into place, so a crash never
//! leaves a half-written index under the real name. A reader refuses another format or
//! version, and files whose sizes disagree with the manifest.

use std::fs::File;
use std::io::Write;
use std::path::{Path, PathBuf};

use bytemuck::{Pod, Zeroable};
use memmap2::Mmap;
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};
use serde::{Deserialize, Serialize};

use super::features::DESCRIPTOR_LEN;
use super::vocabulary::Vocabulary;
use super::LocalizeError;

#[cfg(target_endian = "big")]
compile_error!("the localization index's binary files are little-endian and read in place");

/// The index directory's name inside a run directory.
pub const DIR_NAME: &str = "localize";
/// The manifest's file name.
pub const MANIFEST_FILE: &str = "manifest.json";
/// The keypoint records' file name.
pub const KEYPOINTS_FILE: &str = "keypoints.bin";
/// The descriptors' file name.
pub const DESCRIPTORS_FILE: &str = "descriptors.bin";
/// The vocabulary's file name.
pub const VOCABULARY_FILE: &str = "vocabulary.bin";
/// The global descriptors' file name.
pub const VLAD_FILE: &str = "vlad.bin";
/// The manifest's `format`.
pub const FORMAT: &str = "truthcart-localize";
/// The version of the layout above; readers refuse others.
pub const FORMAT_VERSION: u32 = 1;

/// The index directory of the run in `run_dir`.
pub fn index_dir(run_dir: &Path) -> PathBuf {
    run_dir.join(DIR_NAME)
}

/// One keypoint on disk.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Pod, Zeroable)]
pub struct KeypointRecord {
    /// Column in the rectified database image, pixels.
    pub x: f32,
    /// Row, pixels.
    pub y: f32,
    /// OpenCV's keypoint size, pixels.
    pub size: f32,
    /// OpenCV's keypoint angle, degrees.
    pub angle: f32,
    /// The 3D point in E, metres; NaN when there is none.
    pub point: [f32; 3],
}

impl KeypointRecord {
    /// The keypoint's 3D point in E, if it has one.
    pub fn point_e(&self) -> Option<[f64; 3]> {
        self.point[0].is_finite().then(|| self.point.map(f64::from))
    }
}

/// A pose in the manifest: a position and a rotation (Hamilton, `qx qy qz qw`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PoseRecord {
    /// Position, metres.
    pub x: f64,
    /// Position, metres.
    pub y: f64,
    /// Position, metres.
    pub z: f64,
    /// Rotation, x.
    pub qx: f64,
    /// Rotation, y.
    pub qy: f64,
    /// Rotation, z.
    pub qz: f64,
    /// Rotation, w.
    pub qw: f64,
}

impl PoseRecord {
    /// The record of `pose`.
    pub fn from_isometry(pose: &Isometry3<f64>) -> PoseRecord {
        let t = pose.translation.vector;
        let q = pose.rotation;
        PoseRecord {
            x: t.x,
            y: t.y,
            z: t.z,
            qx: q.i,
            qy: q.j,
            qz: q.k,
            qw: q.w,
        }
    }

    /// The pose (the quaternion renormalised).
    pub fn isometry(&self) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::new(self.x, self.y, self.z),
            UnitQuaternion::from_quaternion(Quaternion::new(self.qw, self.qx, self.qy, self.qz)),
        )
    }
}

/// One indexed database image.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IndexedImage {
    /// The run's camera frame number.
    pub frame_id: u64,
    /// The sensor, 0..5.
    pub sensor: u8,
    /// Rectified image width, pixels.
    pub width: u32,
    /// Rectified image height, pixels.
    pub height: u32,
    /// Focal length x of the rectified image, pixels.
    pub fx: f64,
    /// Focal length y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// The sensor's final geo-tag, `T_E_S`.
    pub pose: PoseRecord,
    /// Index of its first keypoint in `keypoints.bin` / `descriptors.bin`.
    pub first_keypoint: u64,
    /// Its keypoints.
    pub keypoints: u32,
    /// Of which have a 3D point.
    pub points: u32,
}

impl IndexedImage {
    /// The rectified image's camera matrix.
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }
}

/// One marker's corners in E.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IndexedMarker {
    /// The marker's dictionary ID.
    pub id: u32,
    /// Corners in E, metres, OpenCV's order.
    pub corners: [[f64; 3]; 4],
    /// Unit normal of the marker's wall, pointing into the room.
    pub normal: [f64; 3],
    /// Side length, metres (the mean of the four sides).
    pub side_m: f64,
    /// Keyframe observations the corners were averaged from (0: built from the centre).
    pub observations: u32,
}

/// The settings an index was built with (for people and for the reader's checks).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct IndexSettings {
    /// SIFT keypoints per image at most.
    pub max_features: u32,
    /// Descriptors are RootSIFT.
    pub root_sift: bool,
    /// OpenCV's SIFT contrast threshold.
    pub contrast_threshold: f64,
    /// Selection: minimum translation between indexed images of a sensor, metres.
    pub min_translation_m: f64,
    /// Selection: minimum rotation, degrees.
    pub min_rotation_deg: f64,
    /// LIDAR map voxel, metres.
    pub map_voxel_m: f64,
}

/// `manifest.json`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Manifest {
    /// Always [`FORMAT`].
    pub format: String,
    /// [`FORMAT_VERSION`].
    pub version: u32,
    /// The truthcart version that wrote it.
    pub software_version: String,
    /// The run's id (its database's `run_id`).
    pub run_id: String,
    /// The geo-tag source the index was built from (`final`).
    pub source: String,
    /// The settings.
    pub settings: IndexSettings,
    /// Keypoints in the binary files.
    pub keypoints: u64,
    /// Of which have a 3D point.
    pub points: u64,
    /// Visual words in `vocabulary.bin`.
    pub vocabulary_words: u32,
    /// Floats per image in `vlad.bin`.
    pub vlad_len: u32,
    /// The indexed images, in index order.
    pub images: Vec<IndexedImage>,
    /// The markers.
    pub markers: Vec<IndexedMarker>,
}

/// Everything an index holds, in memory (what the builder writes).
#[derive(Debug, Clone, PartialEq)]
pub struct IndexContents {
    /// The manifest (its totals are set by [`write()`]).
    pub manifest: Manifest,
    /// Every keypoint, image after image.
    pub keypoints: Vec<KeypointRecord>,
    /// Their descriptors.
    pub descriptors: Vec<u8>,
    /// The vocabulary.
    pub vocabulary: Vocabulary,
    /// `images x vlad_len` floats.
    pub vlad: Vec<f32>,
}

/// Writes `contents` as the index of the run in `run_dir` (replacing any older one).
pub fn write(run_dir: &Path, mut contents: IndexContents) -> Result<PathBuf, LocalizeError> {
    let dir = index_dir(run_dir);
    let partial = run_dir.join(format!("{DIR_NAME}.partial"));
    if partial.exists() {
        std::fs::remove_dir_all(&partial).map_err(LocalizeError::io(&partial))?;
    }
    std::fs::create_dir_all(&partial).map_err(LocalizeError::io(&partial))?;
    let m = &mut contents.manifest;
    m.keypoints = contents.keypoints.len() as u64;
    m.points = contents
        .keypoints
        .iter()
        .filter(|k| k.point[0].is_finite())
        .count() as u64;
    m.vocabulary_words = contents.vocabulary.len() as u32;
    m.vlad_len = contents.vocabulary.vlad_len() as u32;
    let put = |name: &str, bytes: &[u8]| -> Result<(), LocalizeError> {
        let path = partial.join(name);
        let mut f = File::create(&path).map_err(LocalizeError::io(&path))?;
        f.write_all(bytes).map_err(LocalizeError::io(&path))?;
        f.sync_all().map_err(LocalizeError::io(&path))
    };
    put(KEYPOINTS_FILE, bytemuck::cast_slice(&contents.keypoints))?;
    put(DESCRIPTORS_FILE, &contents.descriptors)?;
    put(
        VOCABULARY_FILE,
        bytemuck::cast_slice(&contents.vocabulary.words),
    )?;
    put(VLAD_FILE, bytemuck::cast_slice(&contents.vlad))?;
    let json =
        serde_json::to_vec_pretty(&contents.manifest).map_err(|e| LocalizeError::BadIndex {
            path: partial.join(MANIFEST_FILE),
            detail: format!("cannot serialise the manifest: {e}"),
        })?;
    put(MANIFEST_FILE, &json)?;
    if dir.exists() {
        std::fs::remove_dir_all(&dir).map_err(LocalizeError::io(&dir))?;
    }
    std::fs::rename(&partial, &dir).map_err(LocalizeError::io(&dir))?;
    Ok(dir)
}

/// A read-only mapping of one binary file (an empty file maps to nothing).
#[derive(Debug)]
struct Mapped(Option<Mmap>);

impl Mapped {
    fn open(path: &Path, expected_len: u64) -> Result<Mapped, LocalizeError> {
        let file = File::open(path).map_err(LocalizeError::io(path))?;
        let len = file.metadata().map_err(LocalizeError::io(path))?.len();
        if len != expected_len {
            return Err(LocalizeError::BadIndex {
                path: path.to_path_buf(),
                detail: format!("{len} bytes, the manifest says {expected_len}"),
            });
        }
        if len == 0 {
            return Ok(Mapped(None));
        }
        // SAFETY: the index files are written once into a directory renamed into place and
        // never modified afterwards (a rebuild writes new files and replaces the
        // directory), so the mapped bytes do not change under the mapping.
        let map = unsafe { Mmap::map(&file) }.map_err(LocalizeError::io(path))?;
        Ok(Mapped(Some(map)))
    }

    fn bytes(&self) -> &[u8] {
        self.0.as_deref().unwrap_or(&[])
    }
}

/// An index opened for reading: the manifest in memory, the binary files mapped.
#[derive(Debug)]
pub struct LocalizationIndex {
    dir: PathBuf,
    manifest: Manifest,
    keypoints: Mapped,
    descriptors: Mapped,
    vlad: Mapped,
    vocabulary: Vocabulary,
}

impl LocalizationIndex {
    /// Opens the index of the run in `run_dir`.
    pub fn open(run_dir: &Path) -> Result<LocalizationIndex, LocalizeError> {
        Self::open_dir(&index_dir(run_dir))
    }

    /// Opens the index in `dir`.
    pub fn open_dir(dir: &Path) -> Result<LocalizationIndex, LocalizeError> {
        let manifest_path = dir.join(MANIFEST_FILE);
        if !manifest_path.is_file() {
            return Err(LocalizeError::NoIndex {
                path: dir.to_path_buf(),
            });
        }
        let text = std::fs::read(&manifest_path).map_err(LocalizeError::io(&manifest_path))?;
        let bad = |detail: String| LocalizeError::BadIndex {
            path: manifest_path.clone(),
            detail,
        };
        let probe: serde_json::Value =
            serde_json::from_slice(&text).map_err(|e| bad(format!("not JSON: {e}")))?;
        let format = probe.get("format").and_then(|v| v.as_str());
        let version = probe.get("version").and_then(|v| v.as_u64());
        if format != Some(FORMAT) || version != Some(u64::from(FORMAT_VERSION)) {
            return Err(bad(format!(
                "format {format:?} version {version:?}; this truthcart reads {FORMAT:?} version \
                 {FORMAT_VERSION} (rebuild with `truthcart index`)"
            )));
        }
        let manifest: Manifest =
            serde_json::from_value(probe).map_err(|e| bad(format!("manifest: {e}")))?;
        let n = manifest.keypoints;
        let words = u64::from(manifest.vocabulary_words);
        let vlad_len = u64::from(manifest.vlad_len);
        if vlad_len != words * DESCRIPTOR_LEN as u64 {
            return Err(bad(format!(
                "vlad_len {vlad_len} is not {words} words x {DESCRIPTOR_LEN}"
            )));
        }
        let mut next = 0u64;
        for (i, im) in manifest.images.iter().enumerate() {
            if im.first_keypoint != next {
                return Err(bad(format!(
                    "image {i} starts at keypoint {}, expected {next}",
                    im.first_keypoint
                )));
            }
            next += u64::from(im.keypoints);
        }
        if next != n {
            return Err(bad(format!(
                "the images hold {next} keypoints, the manifest says {n}"
            )));
        }
        let record = std::mem::size_of::<KeypointRecord>() as u64;
        let keypoints = Mapped::open(&dir.join(KEYPOINTS_FILE), n * record)?;
        let descriptors = Mapped::open(&dir.join(DESCRIPTORS_FILE), n * DESCRIPTOR_LEN as u64)?;
        let vlad = Mapped::open(
            &dir.join(VLAD_FILE),
            manifest.images.len() as u64 * vlad_len * 4,
        )?;
        let vocab_path = dir.join(VOCABULARY_FILE);
        let vocab_bytes = std::fs::read(&vocab_path).map_err(LocalizeError::io(&vocab_path))?;
        if vocab_bytes.len() as u64 != vlad_len * 4 {
            return Err(LocalizeError::BadIndex {
                path: vocab_path,
                detail: format!(
                    "{} bytes, the manifest says {}",
                    vocab_bytes.len(),
                    vlad_len * 4
                ),
            });
        }
        let words: Vec<f32> = vocab_bytes
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        let index = LocalizationIndex {
            dir: dir.to_path_buf(),
            manifest,
            keypoints,
            descriptors,
            vlad,
            vocabulary: Vocabulary { words },
        };
        // The casts below must hold for every later access; check them once here.
        bytemuck::try_cast_slice::<u8, KeypointRecord>(index.keypoints.bytes()).map_err(|e| {
            LocalizeError::BadIndex {
                path: dir.join(KEYPOINTS_FILE),
                detail: format!("cannot be read in place: {e}"),
            }
        })?;
        bytemuck::try_cast_slice::<u8, f32>(index.vlad.bytes()).map_err(|e| {
            LocalizeError::BadIndex {
                path: dir.join(VLAD_FILE),
                detail: format!("cannot be read in place: {e}"),
            }
        })?;
        Ok(index)
    }

    /// The directory the index lives in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The manifest.
    pub fn manifest(&self) -> &Manifest {
        &self.manifest
    }

    /// The indexed images.
    pub fn images(&self) -> &[IndexedImage] {
        &self.manifest.images
    }

    /// The markers.
    pub fn markers(&self) -> &[IndexedMarker] {
        &self.manifest.markers
    }

    /// The vocabulary.
    pub fn vocabulary(&self) -> &Vocabulary {
        &self.vocabulary
    }

    fn range(&self, image: usize) -> std::ops::Range<usize> {
        let im = &self.manifest.images[image];
        let a = im.first_keypoint as usize;
        a..a + im.keypoints as usize
    }

    /// Image `image`'s keypoints (panics if `image` is out of range).
    pub fn keypoints(&self, image: usize) -> &[KeypointRecord] {
        // Checked in open_dir: the mapping is aligned and a whole number of records.
        let all: &[KeypointRecord] = bytemuck::cast_slice(self.keypoints.bytes());
        &all[self.range(image)]
    }

    /// Image `image`'s descriptors, `DESCRIPTOR_LEN` bytes per keypoint.
    pub fn descriptors(&self, image: usize) -> &[u8] {
        let r = self.range(image);
        &self.descriptors.bytes()[r.start * DESCRIPTOR_LEN..r.end * DESCRIPTOR_LEN]
    }

    /// Every image's VLAD vector, image after image.
    pub fn vlad_all(&self) -> &[f32] {
        // Checked in open_dir.
        bytemuck::cast_slice(self.vlad.bytes())
    }

    /// Image `image`'s VLAD vector.
    pub fn vlad(&self, image: usize) -> &[f32] {
        let d = self.manifest.vlad_len as usize;
        &self.vlad_all()[image * d..(image + 1) * d]
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn contents() -> IndexContents {
        let pose = PoseRecord::from_isometry(&Isometry3::translation(1.0, 2.0, 3.0));
        let image = |first, n| IndexedImage {
            frame_id: 7,
            sensor: 1,
            width: 80,
            height: 60,
            fx: 50.0,
            fy: 50.0,
            cx: 39.5,
            cy: 29.5,
            pose,
            first_keypoint: first,
            keypoints: n,
            points: 1,
        };
        let kp = |x: f32, point: [f32; 3]| KeypointRecord {
            x,
            y: 2.0,
            size: 3.0,
            angle: 4.0,
            point,
        };
        IndexContents {
            manifest: Manifest {
                format: FORMAT.into(),
                version: FORMAT_VERSION,
                software_version: "test".into(),
                run_id: "r".into(),
                source: "final".into(),
                settings: IndexSettings {
                    max_features: 10,
                    root_sift: true,
                    contrast_threshold: 0.04,
                    min_translation_m: 0.3,
                    min_rotation_deg: 10.0,
                    map_voxel_m: 0.02,
                },
                keypoints: 0,
                points: 0,
                vocabulary_words: 0,
                vlad_len: 0,
                images: vec![image(0, 2), image(2, 1)],
                markers: vec![],
            },
            keypoints: vec![
                kp(1.0, [1.0, 2.0, 3.0]),
                kp(5.0, [f32::NAN; 3]),
                kp(9.0, [4.0, 5.0, 6.0]),
            ],
            descriptors: (0..3 * DESCRIPTOR_LEN).map(|i| (i % 251) as u8).collect(),
            vocabulary: Vocabulary {
                words: vec![0.5; DESCRIPTOR_LEN],
            },
            vlad: (0..2 * DESCRIPTOR_LEN).map(|i| i as f32).collect(),
        }
    }

    #[test]
    fn an_index_round_trips_and_a_missing_or_damaged_one_is_refused() {
        let dir = tempfile::tempdir().expect("tempdir");
        assert!(matches!(
            LocalizationIndex::open(dir.path()),
            Err(LocalizeError::NoIndex { .. })
        ));
        write(dir.path(), contents()).expect("write");
        let index = LocalizationIndex::open(dir.path()).expect("open");
        assert_eq!(index.images().len(), 2);
        assert_eq!(index.manifest().keypoints, 3);
        assert_eq!(index.manifest().points, 2);
        assert_eq!(index.keypoints(1)[0].x, 9.0);
        assert_eq!(index.keypoints(0)[0].point_e(), Some([1.0, 2.0, 3.0]));
        assert_eq!(index.keypoints(0)[1].point_e(), None);
        assert_eq!(index.descriptors(1)[0], (2 * DESCRIPTOR_LEN % 251) as u8);
        assert_eq!(index.vlad(1)[0], DESCRIPTOR_LEN as f32);
        assert_eq!(index.vocabulary().len(), 1);
        drop(index);

        // A truncated file is refused with its name.
        let kp = index_dir(dir.path()).join(KEYPOINTS_FILE);
        let bytes = std::fs::read(&kp).expect("read");
        std::fs::write(&kp, &bytes[..bytes.len() - 1]).expect("truncate");
        let err = LocalizationIndex::open(dir.path()).expect_err("truncated");
        assert!(err.to_string().contains(KEYPOINTS_FILE), "{err}");

        // Another version is refused with what to do.
        write(dir.path(), contents()).expect("rewrite");
        let m = index_dir(dir.path()).join(MANIFEST_FILE);
        let text = std::fs::read_to_string(&m).expect("manifest");
        std::fs::write(&m, text.replace("\"version\": 1", "\"version\": 99")).expect("edit");
        let err = LocalizationIndex::open(dir.path()).expect_err("version");
        assert!(err.to_string().contains("truthcart index"), "{err}");
    }
}
