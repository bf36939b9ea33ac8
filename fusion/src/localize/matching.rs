//! Matching a query image against the index: its SIFT features, the retrieved candidates,
//! descriptor matches verified by an essential-matrix RANSAC, and the 2D-3D correspondences
//! the absolute-pose stage takes, plus the corners of the ArUco markers the query shows.
//!
//! Per candidate, every query descriptor is compared with every candidate descriptor
//! ([`super::nearest`]: Lowe's ratio test and the mutual check over one matrix product), and
//! the kept matches are verified geometrically: an essential matrix by OpenCV's USAC on the
//! query's undistorted rays and the candidate's pinhole rays, since both cameras are
//! calibrated. A verified query keypoint becomes a correspondence with the index's point (the
//! LIDAR map's or a track's) of its closest descriptor match that has one; without one, with
//! the point its matches in two or more candidates triangulate to from the geo-tagged poses
//! ([`super::triangulation`]). The query's geometry uses undistorted rays; each
//! correspondence carries the query keypoint's pixel as detected (distorted), which is what
//! the pose stage expects.

use std::collections::HashMap;
use std::time::Instant;

use nalgebra::Vector3;
use opencv::core::{Mat, Point2d, Point2f, Size, TermCriteria, TermCriteria_Type, Vector};
use opencv::imgproc;
use opencv::prelude::*;

use super::absolute_pose::{Correspondence, CorrespondenceOrigin};
use super::features::{cv, FeatureExtractor, Features, SiftOptions, DESCRIPTOR_LEN};
use super::index::LocalizationIndex;
use super::marker_corners::undistort;
use super::nearest::{ratio_matches, DescriptorMatch, DescriptorSet};
use super::retrieval::retrieve;
use super::triangulation::{triangulate, TriangulationOptions, View};
use super::LocalizeError;
use crate::camera::Intrinsics;
use crate::markers::{DetectedMarker, MarkerDetector};

/// The matching stage's settings (the gates that decide what reaches the pose stage).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MatchOptions {
    /// The query's features (a 1080p phone image is halved before detection).
    pub sift: SiftOptions,
    /// Database images retrieved and verified per query.
    pub candidates: usize,
    /// Lowe's ratio: nearest over second-nearest descriptor distance at most.
    pub ratio: f32,
    /// Keep only mutual nearest neighbours.
    pub mutual: bool,
    /// A candidate needs this many ratio-test matches to be verified at all.
    pub min_matches: usize,
    /// Epipolar RANSAC threshold, pixels of the candidate (database) image.
    pub epipolar_threshold_px: f64,
    /// RANSAC confidence.
    pub confidence: f64,
    /// RANSAC iterations at most.
    pub max_iterations: i32,
    /// A candidate with fewer verified matches gives no correspondences.
    pub min_verified: usize,
    /// When a query keypoint's point is triangulated from the database images it was
    /// verified in ([`super::triangulation`]).
    pub triangulation: TriangulationOptions,
    /// Database images a point is triangulated from at most (the closest descriptor
    /// matches).
    pub max_triangulation_views: usize,
}

impl Default for MatchOptions {
    fn default() -> Self {
        MatchOptions {
            sift: SiftOptions::default(),
            // Measured on 40 phone queries of a 30 s run: 10 candidates localize 23, 20
            // localize 27 (a view across the hallway shares features with images taken
            // metres apart along it), for 0.1 s more per query.
            candidates: 20,
            ratio: 0.8,
            mutual: true,
            // 8 rather than 12: a candidate with 8-11 verified matches still adds its
            // features, and a second view of them for triangulation; a chance consensus
            // still has to survive the essential matrix and the pose stage's own RANSAC.
            min_matches: 8,
            epipolar_threshold_px: 1.5,
            confidence: 0.999,
            max_iterations: 1000,
            min_verified: 8,
            triangulation: TriangulationOptions::default(),
            max_triangulation_views: 6,
        }
    }
}

/// What one candidate gave (the `--json` debugging output).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct CandidateMatch {
    /// Index into the localization index's images.
    pub image: u32,
    /// Its frame.
    pub frame_id: u64,
    /// Its sensor.
    pub sensor: u8,
    /// Retrieval score (VLAD dot product).
    pub score: f32,
    /// Matches after the ratio test and the mutual check.
    pub matches: usize,
    /// Of which consistent with the essential matrix.
    pub verified: usize,
    /// Of which with a 3D point (its correspondences before deduplication).
    pub with_points: usize,
}

/// Time per stage of one query, seconds.
#[derive(Debug, Clone, Copy, Default, PartialEq, serde::Serialize)]
pub struct MatchTimes {
    /// SIFT on the query.
    pub features_s: f64,
    /// VLAD and retrieval.
    pub retrieval_s: f64,
    /// Descriptor matching and verification over the candidates.
    pub matching_s: f64,
    /// Marker detection.
    pub markers_s: f64,
}

/// The matching stage's answer for one query.
#[derive(Debug, Clone, PartialEq)]
pub struct QueryMatches {
    /// Keypoints found in the query.
    pub keypoints: usize,
    /// Per candidate, best retrieval score first.
    pub candidates: Vec<CandidateMatch>,
    /// The merged correspondences (one per query keypoint, then four per marker).
    pub correspondences: Vec<Correspondence>,
    /// Of the feature correspondences, those whose point was triangulated from the
    /// database images' rays (the index had no point for any of its matches).
    pub triangulated: usize,
    /// Markers of the index detected in the query.
    pub markers: Vec<u32>,
    /// Time per stage.
    pub times: MatchTimes,
}

impl QueryMatches {
    /// The database images the feature correspondences came from.
    pub fn frames_used(&self) -> Vec<u32> {
        let mut v: Vec<u32> = self
            .correspondences
            .iter()
            .filter_map(|c| match c.origin {
                CorrespondenceOrigin::Feature { image }
                | CorrespondenceOrigin::Triangulated { image } => Some(image),
                CorrespondenceOrigin::MarkerCorner { .. } => None,
            })
            .collect();
        v.sort_unstable();
        v.dedup();
        v
    }
}

/// Matches query images against one index, reusing its detector and buffers.
pub struct QueryMatcher<'a> {
    index: &'a LocalizationIndex,
    options: MatchOptions,
    extractor: FeatureExtractor,
    detector: Option<MarkerDetector>,
    candidate: DescriptorSet,
    dots: Vec<f32>,
}

impl std::fmt::Debug for QueryMatcher<'_> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("QueryMatcher")
            .field("options", &self.options)
            .finish_non_exhaustive()
    }
}

/// A database keypoint a query keypoint was verified against.
#[derive(Debug, Clone, Copy)]
struct Observation {
    /// Squared descriptor distance.
    distance2: f32,
    /// The database image (index order).
    image: u32,
    /// The keypoint within it.
    keypoint: usize,
}

impl<'a> QueryMatcher<'a> {
    /// A matcher over `index`; `detector` finds the query's markers (`None`: no markers).
    pub fn new(
        index: &'a LocalizationIndex,
        options: MatchOptions,
        detector: Option<MarkerDetector>,
    ) -> Result<QueryMatcher<'a>, LocalizeError> {
        Ok(QueryMatcher {
            index,
            options,
            extractor: FeatureExtractor::new(options.sift)?,
            detector,
            candidate: DescriptorSet::default(),
            dots: Vec::new(),
        })
    }

    /// The settings in use.
    pub fn options(&self) -> &MatchOptions {
        &self.options
    }

    /// The index queries are matched against.
    pub fn index(&self) -> &'a LocalizationIndex {
        self.index
    }

    /// Matches `image` (8-bit gray or BGR, as `camera` took it: distorted) against the index.
    pub fn match_image(
        &mut self,
        image: &Mat,
        camera: &Intrinsics,
    ) -> Result<QueryMatches, LocalizeError> {
        let (w, h) = (image.cols(), image.rows());
        if (w as u32, h as u32) != (camera.width, camera.height) {
            return Err(LocalizeError::Image(format!(
                "the image is {w}x{h}, the camera file describes {}x{}",
                camera.width, camera.height
            )));
        }
        let t0 = Instant::now();
        let features = self.extractor.extract(image)?;
        let t1 = Instant::now();
        let mut out = QueryMatches {
            keypoints: features.len(),
            candidates: Vec::new(),
            correspondences: Vec::new(),
            triangulated: 0,
            markers: Vec::new(),
            times: MatchTimes {
                features_s: (t1 - t0).as_secs_f64(),
                ..MatchTimes::default()
            },
        };
        if !features.is_empty() && !self.index.images().is_empty() {
            let vlad = self.index.vocabulary().vlad(&features.descriptors);
            let retrieved = retrieve(self.index, &vlad, self.options.candidates);
            let t2 = Instant::now();
            out.times.retrieval_s = (t2 - t1).as_secs_f64();
            self.match_candidates(&features, camera, &retrieved, &mut out)?;
            out.times.matching_s = t2.elapsed().as_secs_f64();
        }
        let t3 = Instant::now();
        self.add_markers(image, &mut out)?;
        out.times.markers_s = t3.elapsed().as_secs_f64();
        Ok(out)
    }

    fn match_candidates(
        &mut self,
        features: &Features,
        camera: &Intrinsics,
        retrieved: &[super::retrieval::Retrieved],
        out: &mut QueryMatches,
    ) -> Result<(), LocalizeError> {
        let n = features.len();
        let query = DescriptorSet::new(&features.descriptors);
        let pixels: Vec<[f64; 2]> = features
            .keypoints
            .iter()
            .map(|k| [f64::from(k.x), f64::from(k.y)])
            .collect();
        let rays = undistort(camera, &pixels);
        // Per query keypoint, every database keypoint it was verified against.
        let mut observed: HashMap<usize, Vec<Observation>> = HashMap::new();
        for r in retrieved {
            let image = r.image as usize;
            let info = self.index.images()[image];
            let db = self.index.descriptors(image);
            let m = db.len() / DESCRIPTOR_LEN;
            let mut report = CandidateMatch {
                image: r.image,
                frame_id: info.frame_id,
                sensor: info.sensor,
                score: r.score,
                matches: 0,
                verified: 0,
                with_points: 0,
            };
            if m >= 2 && n >= 2 {
                self.candidate.fill(db);
                let matches = ratio_matches(
                    &query,
                    &self.candidate,
                    self.options.ratio,
                    self.options.mutual,
                    &mut self.dots,
                );
                report.matches = matches.len();
                // `a` is the query's keypoint, `b` the candidate's.
                let matches: Vec<DescriptorMatch> = matches
                    .into_iter()
                    .filter(|m| rays[m.a].is_some())
                    .collect();
                if matches.len() >= self.options.min_matches.max(5) {
                    let keypoints = self.index.keypoints(image);
                    let verified = self.verify(&matches, &rays, keypoints, &info)?;
                    report.verified = verified.len();
                    if verified.len() >= self.options.min_verified {
                        for mt in verified {
                            if keypoints[mt.b].point_e().is_some() {
                                report.with_points += 1;
                            }
                            observed.entry(mt.a).or_default().push(Observation {
                                distance2: mt.distance2,
                                image: r.image,
                                keypoint: mt.b,
                            });
                        }
                    }
                }
            }
            out.candidates.push(report);
        }
        let mut observed: Vec<(usize, Vec<Observation>)> = observed.into_iter().collect();
        observed.sort_by_key(|(q, _)| *q);
        for (q, mut seen) in observed {
            seen.sort_by(|a, b| a.distance2.total_cmp(&b.distance2));
            let kp = &features.keypoints[q];
            let pixel = [f64::from(kp.x), f64::from(kp.y)];
            // The index's point of the closest descriptor match that has one; else the rays of
            // every database image the keypoint was verified in.
            let lidar = seen.iter().find_map(|o| {
                let point_e = self.index.keypoints(o.image as usize)[o.keypoint].point_e()?;
                Some(Correspondence {
                    pixel,
                    point_e,
                    origin: CorrespondenceOrigin::Feature { image: o.image },
                })
            });
            if let Some(c) = lidar {
                out.correspondences.push(c);
                continue;
            }
            if let Some(c) = self.triangulated(pixel, &seen) {
                out.triangulated += 1;
                out.correspondences.push(c);
            }
        }
        Ok(())
    }

    /// The correspondence of a query keypoint at `pixel` whose database matches `seen`
    /// (closest descriptor first, none with a point in the index) triangulate from two or more
    /// images.
    fn triangulated(&self, pixel: [f64; 2], seen: &[Observation]) -> Option<Correspondence> {
        let mut views: Vec<View> = Vec::with_capacity(seen.len());
        for &Observation {
            image, keypoint, ..
        } in seen
        {
            // One view per image (the mutual check already allows one match per image).
            if views.len() == self.options.max_triangulation_views {
                break;
            }
            let info = &self.index.images()[image as usize];
            let k = &self.index.keypoints(image as usize)[keypoint];
            views.push(View::new(
                info.pose.isometry(),
                &info.camera_matrix(),
                [f64::from(k.x), f64::from(k.y)],
            ));
        }
        let point_e = triangulate(&views, &self.options.triangulation)?;
        Some(Correspondence {
            pixel,
            point_e,
            origin: CorrespondenceOrigin::Triangulated {
                image: seen[0].image,
            },
        })
    }

    /// The matches consistent with one essential matrix between the query's rays and the
    /// candidate's.
    fn verify(
        &self,
        matches: &[DescriptorMatch],
        rays: &[Option<Vector3<f64>>],
        keypoints: &[super::index::KeypointRecord],
        image: &super::index::IndexedImage,
    ) -> Result<Vec<DescriptorMatch>, LocalizeError> {
        let q: Vector<Point2d> = matches
            .iter()
            .map(|m| {
                let r = rays[m.a].unwrap_or_default();
                Point2d::new(r.x, r.y)
            })
            .collect();
        let d: Vector<Point2d> = matches
            .iter()
            .map(|m| {
                let k = &keypoints[m.b];
                Point2d::new(
                    (f64::from(k.x) - image.cx) / image.fx,
                    (f64::from(k.y) - image.cy) / image.fy,
                )
            })
            .collect();
        let identity = Mat::from_slice_2d(&[[1.0f64, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
            .map_err(cv("Mat::from_slice_2d"))?;
        let mut mask = Mat::default();
        let threshold = self.options.epipolar_threshold_px / image.fx.max(image.fy);
        // USAC (SPRT early termination, local optimisation) rather than classic RANSAC: on
        // the phone queries 5.3x faster (27 verifications: 0.21 s against 1.14 s) with the
        // same localized queries; the classic loop runs to its iteration cap whenever the
        // inlier share is low, which is most candidates.
        let e = opencv::calib3d::find_essential_mat(
            &q,
            &d,
            &identity,
            opencv::calib3d::USAC_DEFAULT,
            self.options.confidence,
            threshold,
            self.options.max_iterations,
            &mut mask,
        )
        .map_err(cv("findEssentialMat"))?;
        if e.empty() || mask.empty() {
            return Ok(Vec::new());
        }
        let flags = mask.data_bytes().map_err(cv("Mat::data_bytes"))?;
        Ok(matches
            .iter()
            .zip(flags)
            .filter(|(_, &f)| f != 0)
            .map(|(m, _)| *m)
            .collect())
    }

    fn add_markers(&mut self, image: &Mat, out: &mut QueryMatches) -> Result<(), LocalizeError> {
        if self.detector.is_none() || self.index.markers().is_empty() {
            return Ok(());
        }
        let found = self.detect_markers(image)?;
        for d in found {
            let Some(m) = self.index.markers().iter().find(|m| m.id == d.id) else {
                continue;
            };
            out.markers.push(d.id);
            for (corner, (px, pe)) in d.corners.iter().zip(&m.corners).enumerate() {
                out.correspondences.push(Correspondence {
                    pixel: *px,
                    point_e: *pe,
                    origin: CorrespondenceOrigin::MarkerCorner {
                        marker: d.id,
                        corner: corner as u8,
                    },
                });
            }
        }
        Ok(())
    }
}

impl QueryMatcher<'_> {
    /// The markers in `image`. A large image is searched at half resolution (a quarter of the
    /// time; a marker big enough to help the pose is big enough there) and the corners are
    /// refined at full resolution (`cornerSubPix`, the detector's own refinement settings).
    fn detect_markers(&mut self, image: &Mat) -> Result<Vec<DetectedMarker>, LocalizeError> {
        let Some(detector) = self.detector.as_mut() else {
            return Ok(Vec::new());
        };
        let err =
            |e: crate::markers::MarkerError| LocalizeError::Image(format!("marker detection: {e}"));
        let threshold = self.options.sift.downscale_from_width;
        if threshold == 0 || (image.cols() as u32) < threshold {
            return detector.detect(image).map_err(err);
        }
        let gray = if image.channels() == 1 {
            image.try_clone().map_err(cv("Mat::clone"))?
        } else {
            let mut g = Mat::default();
            imgproc::cvt_color(image, &mut g, imgproc::COLOR_BGR2GRAY, 0)
                .map_err(cv("cvtColor"))?;
            g
        };
        let mut small = Mat::default();
        let size = Size::new(gray.cols() / 2, gray.rows() / 2);
        imgproc::resize(&gray, &mut small, size, 0.0, 0.0, imgproc::INTER_AREA)
            .map_err(cv("resize"))?;
        let mut found = detector.detect(&small).map_err(err)?;
        let config = *detector.config();
        for m in &mut found {
            let mut corners: Vector<Point2f> = m
                .corners
                .iter()
                .map(|c| Point2f::new((2.0 * c[0] + 0.5) as f32, (2.0 * c[1] + 0.5) as f32))
                .collect();
            let w = config.refine_window_px as i32;
            imgproc::corner_sub_pix(
                &gray,
                &mut corners,
                Size::new(w, w),
                Size::new(-1, -1),
                TermCriteria::new(
                    TermCriteria_Type::COUNT as i32 + TermCriteria_Type::EPS as i32,
                    config.refine_max_iterations as i32,
                    config.refine_min_accuracy_px,
                )
                .map_err(cv("TermCriteria::new"))?,
            )
            .map_err(cv("cornerSubPix"))?;
            for (c, p) in m.corners.iter_mut().zip(corners.iter()) {
                *c = [f64::from(p.x), f64::from(p.y)];
            }
        }
        Ok(found)
    }
}
