//! `truthcart index`: the localization index of a run, built from its final geo-tags.
//!
//! Stages (each timed in [`IndexSummary`]):
//! 1. the database images that matter ([`super::selection`]);
//! 2. in parallel: the LIDAR map ([`super::lidar_map`], one thread) and, on a pool of worker
//!    threads fed over a crossbeam channel, each selected image decoded from the frame store,
//!    rectified with its sensor's intrinsics and its SIFT features extracted
//!    ([`super::features`]);
//! 3. each keypoint's 3D point from the map ([`super::points`]), on the pool; then, for the
//!    keypoints it gives none, a point triangulated from tracks across neighbouring database
//!    images ([`super::tracks`]: the pairs matched on the pool);
//! 4. the vocabulary, trained on the indexed images' descriptors, and every image's VLAD
//!    vector ([`super::vocabulary`]);
//! 5. the markers' corners ([`super::marker_corners`]);
//! 6. the files ([`super::index`]).
//!
//! OpenCV's own thread pool is limited to one thread while the index is built: the pool here
//! already keeps every core busy with whole images, which parallelise better than the rows
//! of one.

use std::collections::HashMap;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use config::Config;
use hal::record::{FrameStore, RunDir};
use hal::velodyne::Calibration;
use nalgebra::Isometry3;

use super::features::{cv, FeatureExtractor, Features, SiftOptions};
use super::images::ImageReader;
use super::index::{
    self, IndexContents, IndexSettings, IndexedImage, KeypointRecord, Manifest, PoseRecord,
};
use super::lidar_map::{
    run_timeline_offset_ns, LidarMap, MapOptions, MapStats, PlatformTrajectory,
};
use super::marker_corners::{marker_corners, MarkerInputs};
use super::points::{keypoint_points, DepthOptions, ImageGeometry};
use super::selection::{select_frames, SelectionOptions};
use super::tracks::{
    match_pair, neighbour_pairs, triangulate_tracks, TrackImage, TrackOptions, TrackStats,
};
use super::vocabulary::{Vocabulary, VocabularyOptions};
use super::LocalizeError;
use crate::camera::{DecodeParams, Intrinsics};
use crate::database::{Database, Source, TaggedFrame};

/// Every setting of the index.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct IndexOptions {
    /// Which frames are indexed.
    pub selection: SelectionOptions,
    /// The database images' features.
    pub sift: SiftOptions,
    /// Keypoint depth from the map.
    pub depth: DepthOptions,
    /// Triangulated points for the keypoints the map gives none.
    pub tracks: TrackOptions,
    /// The LIDAR map.
    pub map: MapOptions,
    /// The retrieval vocabulary.
    pub vocabulary: VocabularyOptions,
    /// Worker threads (feature extraction, depth, VLAD); 0 = one per core.
    pub workers: usize,
}

impl Default for IndexOptions {
    fn default() -> Self {
        IndexOptions {
            selection: SelectionOptions::default(),
            sift: SiftOptions {
                // Database images are at most the Ladybug3's 1616 px: never halved.
                downscale_from_width: 0,
                ..SiftOptions::default()
            },
            depth: DepthOptions::default(),
            tracks: TrackOptions::default(),
            map: MapOptions::default(),
            vocabulary: VocabularyOptions::default(),
            workers: 0,
        }
    }
}

/// Where the build is, for a progress bar.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct IndexProgress {
    /// The stage: `features`, `points`, `tracks`, `vocabulary`, `writing`.
    pub stage: &'static str,
    /// Items of the stage done.
    pub done: u64,
    /// Items of the stage in all.
    pub total: u64,
}

/// What the build did.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct IndexSummary {
    /// The index directory written.
    pub dir: PathBuf,
    /// Frames with a final geo-tag (all sensors).
    pub tagged_images: usize,
    /// Of which indexed.
    pub indexed_images: usize,
    /// Indexed images per sensor, s0..s5.
    pub images_per_sensor: [usize; 6],
    /// Images that could not be decoded (left out).
    pub failed_images: usize,
    /// Keypoints stored.
    pub keypoints: u64,
    /// Of which with a 3D point.
    pub points: u64,
    /// Of those, triangulated from tracks across neighbouring images (the rest are the
    /// LIDAR map's).
    pub tracks: TrackStats,
    /// Markers with corners.
    pub markers: usize,
    /// Voxels of the LIDAR map.
    pub map_points: usize,
    /// LIDAR returns in the map.
    pub map_returns: u64,
    /// Scans in the map.
    pub map_scans: usize,
    /// Wall time of the LIDAR map (concurrent with the features), seconds.
    pub map_s: f64,
    /// Wall time of decoding and feature extraction, seconds.
    pub features_s: f64,
    /// Wall time of the keypoints' 3D points, seconds.
    pub points_s: f64,
    /// Wall time of the vocabulary and VLAD, seconds.
    pub vocabulary_s: f64,
    /// Wall time of writing, seconds.
    pub write_s: f64,
    /// Wall time in all, seconds.
    pub wall_s: f64,
}

/// One selected database image with what it needs to be decoded.
struct Job<'a> {
    tagged: &'a TaggedFrame,
    lens: Intrinsics,
}

/// One image's result of stage 2.
struct Extracted {
    features: Features,
    camera_matrix: [[f64; 3]; 3],
    width: u32,
    height: u32,
}

/// Builds `RUN_DIR/localize/` for the run in `run_dir` (configured by `config`, the run's
/// `run.toml`; its LIDAR capture decoded with `calibration`), reporting through `progress`.
pub fn build_index(
    run_dir: &Path,
    config: &Config,
    calibration: &Calibration,
    options: &IndexOptions,
    progress: &mut dyn FnMut(IndexProgress),
) -> Result<IndexSummary, LocalizeError> {
    let t_start = Instant::now();
    let run = RunDir::new(run_dir);
    let db = Database::open(&run.database())?;
    if !db.has_final()? {
        return Err(LocalizeError::NoFinalTags {
            path: db.path().to_path_buf(),
        });
    }
    let frames = db.tagged_frames(Source::Final)?;
    let intrinsics_rows: HashMap<i64, Intrinsics> = db
        .intrinsics()?
        .into_iter()
        .map(|r| (r.id, r.intrinsics))
        .collect();
    let lens_of: HashMap<u8, Intrinsics> = db
        .sensors()?
        .into_iter()
        .filter_map(|s| {
            intrinsics_rows
                .get(&s.intrinsics_id)
                .map(|i| (s.sensor, *i))
        })
        .collect();
    let height_m = db
        .meta("platform_height_m")?
        .and_then(|v| v.parse::<f64>().ok())
        .unwrap_or(config.fusion.platform_height_m);

    let mut ordered: Vec<&TaggedFrame> = frames.iter().collect();
    ordered.sort_by_key(|t| (t.frame.t_host_ns, t.frame.sensor));
    let ordered_frames: Vec<TaggedFrame> = ordered.into_iter().copied().collect();
    let selected: Vec<Job<'_>> = select_frames(&ordered_frames, &options.selection)
        .into_iter()
        .filter_map(|i| {
            let tagged = &ordered_frames[i];
            lens_of.get(&tagged.frame.sensor).map(|lens| Job {
                tagged,
                lens: *lens,
            })
        })
        .collect();
    let workers = match options.workers {
        0 => std::thread::available_parallelism().map_or(2, |n| n.get()),
        n => n,
    };
    opencv::core::set_num_threads(1).map_err(cv("setNumThreads"))?;

    // Stage 2: the map on its own thread, the features on the pool.
    let store_dir = run.camera_dir();
    let store = FrameStore::open(&store_dir).map_err(|e| {
        LocalizeError::Image(format!(
            "{}: cannot open the frame store: {e}",
            store_dir.display()
        ))
    })?;
    let rows: Vec<_> = frames.iter().map(|t| t.frame).collect();
    let trajectory = PlatformTrajectory::new(
        &db.platform_poses(Source::Final)?,
        height_m,
        run_timeline_offset_ns(&rows, &store),
    );
    let params = DecodeParams::configured(&config.camera);
    let total = selected.len() as u64;
    let t_features = Instant::now();
    let cancel = AtomicBool::new(false);
    let (map_result, extracted, features_s) = std::thread::scope(|s| {
        let cancel = &cancel;
        let map_thread = s.spawn(move || {
            let t0 = Instant::now();
            let r = LidarMap::build(
                &run.lidar_pcap(),
                config.lidar.port,
                calibration,
                &trajectory,
                &options.map,
            );
            // A failed map makes the features useless: stop the pool early.
            if r.is_err() {
                cancel.store(true, Ordering::Relaxed);
            }
            (r, t0.elapsed().as_secs_f64())
        });
        let (job_tx, job_rx) = crossbeam_channel::unbounded::<usize>();
        let (res_tx, res_rx) = crossbeam_channel::unbounded();
        for i in 0..selected.len() {
            // The receiver lives until the pool ends: sending cannot fail.
            let _ = job_tx.send(i);
        }
        drop(job_tx);
        for _ in 0..workers {
            let (job_rx, res_tx) = (job_rx.clone(), res_tx.clone());
            let (selected, store) = (&selected, &store);
            s.spawn(move || {
                let mut worker = match FeatureWorker::new(params, options.sift) {
                    Ok(w) => w,
                    Err(e) => {
                        let _ = res_tx.send((usize::MAX, Err(e)));
                        return;
                    }
                };
                for i in job_rx {
                    if cancel.load(Ordering::Relaxed) {
                        return;
                    }
                    let r = worker.extract(store, &selected[i]);
                    if res_tx.send((i, r)).is_err() {
                        return;
                    }
                }
            });
        }
        drop(res_tx);
        let mut extracted: Vec<Option<Extracted>> = (0..selected.len()).map(|_| None).collect();
        let mut first_error = None;
        for (done, (i, r)) in (1u64..).zip(res_rx) {
            match r {
                Ok(e) => extracted[i] = Some(e),
                Err(e) if i == usize::MAX => first_error = Some(e),
                Err(e) => {
                    let t = selected[i].tagged.frame;
                    log::warn!(
                        "frame {} sensor s{}: {e}; not indexed",
                        t.frame_id,
                        t.sensor
                    );
                }
            }
            progress(IndexProgress {
                stage: "features",
                done,
                total,
            });
        }
        let features_s = t_features.elapsed().as_secs_f64();
        let map = map_thread
            .join()
            .unwrap_or_else(|panic| std::panic::resume_unwind(panic));
        match first_error {
            Some(e) => (Err(e), extracted, features_s),
            None => (Ok(map), extracted, features_s),
        }
    });
    let (map_result, map_s) = map_result?;
    let (map, map_stats): (LidarMap, MapStats) = map_result?;
    log::info!(
        "{} of {} images selected, features in {features_s:.1} s; LIDAR map: {} voxels from {} \
         scans in {map_s:.1} s",
        selected.len(),
        frames.len(),
        map.points.len(),
        map_stats.scans
    );

    // Stage 3: 3D points.
    let t_points = Instant::now();
    let kept: Vec<(usize, Extracted)> = extracted
        .into_iter()
        .enumerate()
        .filter_map(|(i, e)| e.map(|e| (i, e)))
        .collect();
    let failed_images = selected.len() - kept.len();
    let mut points = parallel_map(&kept, workers, progress, "points", |(i, e)| {
        let geometry = ImageGeometry {
            e_from_camera: selected[*i].tagged.pose.environment_from_sensor,
            camera_matrix: e.camera_matrix,
            width: e.width,
            height: e.height,
        };
        keypoint_points(&map, &geometry, &e.features.keypoints, &options.depth)
    });
    // Stage 3b: tracks across neighbouring images give the keypoints the map missed a
    // triangulated point.
    let track_images: Vec<TrackImage> = kept
        .iter()
        .map(|(i, e)| TrackImage {
            e_from_camera: selected[*i].tagged.pose.environment_from_sensor,
            camera_matrix: e.camera_matrix,
            keypoints: &e.features.keypoints,
            descriptors: &e.features.descriptors,
        })
        .collect();
    let pairs = neighbour_pairs(&track_images, &options.tracks);
    let pair_matches = parallel_map(&pairs, workers, progress, "tracks", |&(i, j)| {
        match_pair(&track_images[i], &track_images[j], &options.tracks)
    });
    let lidar_points: usize = points.iter().flatten().filter(|p| p.is_some()).count();
    let tracks = triangulate_tracks(
        &track_images,
        &pairs,
        &pair_matches,
        &mut points,
        &options.tracks,
    );
    drop(pair_matches);
    let points_s = t_points.elapsed().as_secs_f64();
    log::info!(
        "3D points in {points_s:.1} s: {lidar_points} from the LIDAR map, {} more from {} \
         tracks over {} image pairs",
        tracks.new_points,
        tracks.triangulated_tracks,
        tracks.pairs
    );

    // Stage 4: vocabulary and VLAD.
    let t_vocab = Instant::now();
    let all_descriptors: Vec<u8> = kept
        .iter()
        .flat_map(|(_, e)| e.features.descriptors.iter().copied())
        .collect();
    progress(IndexProgress {
        stage: "vocabulary",
        done: 0,
        total: kept.len() as u64,
    });
    let vocabulary = Vocabulary::train(&all_descriptors, &options.vocabulary)?;
    drop(all_descriptors);
    let vlads = parallel_map(&kept, workers, progress, "vocabulary", |(_, e)| {
        vocabulary.vlad(&e.features.descriptors)
    });
    let vocabulary_s = t_vocab.elapsed().as_secs_f64();

    // Stage 5: markers.
    let frame_poses: HashMap<(u64, u8), Isometry3<f64>> = frames
        .iter()
        .map(|t| {
            (
                (t.frame.frame_id, t.frame.sensor),
                t.pose.environment_from_sensor,
            )
        })
        .collect();
    let landmarks = db.landmarks()?;
    let estimates = db.landmark_estimates(Source::Final)?;
    let keyframes = db.keyframes()?;
    let markers = marker_corners(
        &MarkerInputs {
            landmarks: &landmarks,
            estimates: &estimates,
            keyframes: &keyframes,
            frame_poses: &frame_poses,
            intrinsics: &lens_of,
            side_m: config.markers.side_length_m,
            height_m: config.markers.height_m,
        },
        &map,
    );

    // Stage 6: the files.
    let t_write = Instant::now();
    progress(IndexProgress {
        stage: "writing",
        done: 0,
        total: 1,
    });
    let mut images = Vec::with_capacity(kept.len());
    let mut keypoints = Vec::new();
    let mut descriptors = Vec::new();
    let mut images_per_sensor = [0usize; 6];
    for ((i, e), pts) in kept.iter().zip(&points) {
        let t = selected[*i].tagged;
        let first = keypoints.len() as u64;
        let mut with_points = 0u32;
        for (k, p) in e.features.keypoints.iter().zip(pts) {
            with_points += u32::from(p.is_some());
            keypoints.push(KeypointRecord {
                x: k.x,
                y: k.y,
                size: k.size,
                angle: k.angle,
                point: p.map_or([f32::NAN; 3], |p| p.map(|v| v as f32)),
            });
        }
        descriptors.extend_from_slice(&e.features.descriptors);
        if let Some(n) = images_per_sensor.get_mut(usize::from(t.frame.sensor)) {
            *n += 1;
        }
        let k = e.camera_matrix;
        images.push(IndexedImage {
            frame_id: t.frame.frame_id,
            sensor: t.frame.sensor,
            width: e.width,
            height: e.height,
            fx: k[0][0],
            fy: k[1][1],
            cx: k[0][2],
            cy: k[1][2],
            pose: PoseRecord::from_isometry(&t.pose.environment_from_sensor),
            first_keypoint: first,
            keypoints: e.features.len() as u32,
            points: with_points,
        });
    }
    let manifest = Manifest {
        format: index::FORMAT.into(),
        version: index::FORMAT_VERSION,
        software_version: env!("CARGO_PKG_VERSION").into(),
        run_id: db.meta("run_id")?.unwrap_or_default(),
        source: Source::Final.as_str().into(),
        settings: IndexSettings {
            max_features: options.sift.max_features as u32,
            root_sift: options.sift.root_sift,
            contrast_threshold: options.sift.contrast_threshold,
            min_translation_m: options.selection.min_translation_m,
            min_rotation_deg: options.selection.min_rotation_deg,
            map_voxel_m: options.map.voxel_m,
        },
        keypoints: 0,
        points: 0,
        vocabulary_words: 0,
        vlad_len: 0,
        images,
        markers,
    };
    let n_markers = manifest.markers.len();
    let indexed_images = manifest.images.len();
    let n_keypoints = keypoints.len() as u64;
    let n_points = keypoints.iter().filter(|k| k.point[0].is_finite()).count() as u64;
    let dir = index::write(
        run_dir,
        IndexContents {
            manifest,
            keypoints,
            descriptors,
            vocabulary,
            vlad: vlads.into_iter().flatten().collect(),
        },
    )?;
    progress(IndexProgress {
        stage: "writing",
        done: 1,
        total: 1,
    });
    Ok(IndexSummary {
        dir,
        tagged_images: frames.len(),
        indexed_images,
        images_per_sensor,
        failed_images,
        keypoints: n_keypoints,
        points: n_points,
        tracks,
        markers: n_markers,
        map_points: map.points.len(),
        map_returns: map_stats.returns,
        map_scans: map_stats.scans,
        map_s,
        features_s,
        points_s,
        vocabulary_s,
        write_s: t_write.elapsed().as_secs_f64(),
        wall_s: t_start.elapsed().as_secs_f64(),
    })
}

/// `f` over `items` on `workers` scoped threads (strided), results in item order.
fn parallel_map<T: Sync, R: Send>(
    items: &[T],
    workers: usize,
    progress: &mut dyn FnMut(IndexProgress),
    stage: &'static str,
    f: impl Fn(&T) -> R + Sync,
) -> Vec<R> {
    let total = items.len() as u64;
    let workers = workers.clamp(1, items.len().max(1));
    std::thread::scope(|s| {
        let (tx, rx) = crossbeam_channel::unbounded();
        for w in 0..workers {
            let (tx, f) = (tx.clone(), &f);
            s.spawn(move || {
                for (i, item) in items.iter().enumerate().skip(w).step_by(workers) {
                    if tx.send((i, f(item))).is_err() {
                        return;
                    }
                }
            });
        }
        drop(tx);
        let mut out: Vec<Option<R>> = (0..items.len()).map(|_| None).collect();
        for (done, (i, r)) in (1u64..).zip(rx) {
            out[i] = Some(r);
            progress(IndexProgress { stage, done, total });
        }
        // Every index was sent exactly once by the stride above.
        out.into_iter()
            .map(|r| r.expect("every item was processed"))
            .collect()
    })
}

/// A pool worker's image reader and feature extractor.
struct FeatureWorker {
    reader: ImageReader,
    extractor: FeatureExtractor,
}

impl FeatureWorker {
    fn new(params: DecodeParams, sift: SiftOptions) -> Result<FeatureWorker, LocalizeError> {
        Ok(FeatureWorker {
            reader: ImageReader::new(params)?,
            extractor: FeatureExtractor::new(sift)?,
        })
    }

    fn extract(&mut self, store: &FrameStore, job: &Job<'_>) -> Result<Extracted, LocalizeError> {
        let (image, camera) = self.reader.read(store, &job.tagged.frame, &job.lens)?;
        Ok(Extracted {
            features: self.extractor.extract(image)?,
            camera_matrix: camera.camera_matrix,
            width: camera.width,
            height: camera.height,
        })
    }
}
