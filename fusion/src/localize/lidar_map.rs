//! The run's LIDAR map in the environment frame E: every scan of `lidar.pcap`, each point
//! placed by the run's **final** platform trajectory at its own firing time, accumulated in a
//! voxel grid.
//!
//! The capture is decoded by the capture odometry's pass ([`decode_capture`]: the same scan
//! assembly, the same LIDAR clock line), twice: the first pass fits the clock, so that the
//! second can put every firing on the host timeline the database's platform poses are
//! stamped on. A point fired at sensor time `t` is turned into the platform frame P
//! ([`points_from_scan`], `R_P_L`) and then into E by the platform pose at `host(t)`,
//! interpolated on SE(2) between the final poses around it, the platform origin (the LIDAR
//! centre) `platform_height_m` above E's floor: `p_E = T_E_P(host(t)) p_P`. Placing each
//! firing by the trajectory itself is the deskew, with the smoothed trajectory instead of
//! the odometry's constant-velocity twist.
//!
//! The database and the run directory need not share one host timeline: a run fused live
//! has its database on the daemon's monotonic stamps, while the daemon recorded `lidar.pcap`
//! and the frame store on the run's timeline (monotonic plus the wall-clock offset sampled at
//! the start). [`run_timeline_offset_ns`] measures the difference on the frames both hold (a
//! database row names its frame-store record), and the trajectory is moved onto the capture's
//! timeline by it; for a run fused offline from its directory it is zero.
//!
//! Each voxel keeps the mean of its points (the LIDAR's 15 mm range noise averages down over
//! the many scans that see a wall) and of their intensities. A voxel of 2 cm resolves the
//! keypoints' surfaces; [`LidarMap::downsampled`] coarsens it for export.

use std::collections::HashMap;
use std::path::Path;

use hal::velodyne::Calibration;
use nalgebra::{Point3, Vector3};

use crate::database::{FrameRow, PlatformPoseRow};
use crate::odometry::capture::{decode_capture, CaptureError, MIN_SCAN_POINTS};
use crate::odometry::points_from_scan;
use crate::odometry::voxel::{VoxelHashMap, VoxelKey};
use crate::smoother::se2::Pose2;
use hal::record::FrameStore;

/// How the map is built.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapOptions {
    /// Edge of a map voxel, metres.
    pub voxel_m: f64,
    /// Returns closer than this are dropped (the cart and the person pushing it), metres.
    pub min_range_m: f64,
    /// Returns farther than this are dropped, metres: beyond it a database image's pixel
    /// covers more than a voxel and a keypoint's depth no longer comes from its own surface.
    pub max_range_m: f64,
    /// Pose samples per scan the firings are placed by (nearest sample): a scan lasts 0.1 s,
    /// so 128 samples put a firing at most 0.4 ms from its sample, 0.2 mrad in a 0.5 rad/s
    /// turn (4 mm at 20 m).
    pub samples_per_scan: usize,
    /// A scan is used only when the platform moved at least this far since the last scan
    /// used (or turned `min_scan_turn_deg`), metres: consecutive scans see the same surfaces
    /// from 10 cm apart, and standing still adds nothing but time.
    pub min_scan_motion_m: f64,
    /// See `min_scan_motion_m`, degrees.
    pub min_scan_turn_deg: f64,
}

impl Default for MapOptions {
    fn default() -> Self {
        MapOptions {
            // A keypoint's depth is a plane fitted to ten voxel means: 5 cm voxels resolve the
            // walls, floors and door recesses, and the plane averages their noise.
            voxel_m: 0.05,
            min_range_m: 1.0,
            max_range_m: 40.0,
            samples_per_scan: 128,
            min_scan_motion_m: 0.25,
            min_scan_turn_deg: 5.0,
        }
    }
}

/// One voxel of the map.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MapPoint {
    /// Mean of the voxel's returns in E, metres.
    pub position: [f32; 3],
    /// Mean corrected intensity of its returns (the decoder's scale, 0-255).
    pub intensity: f32,
    /// Returns that fell in the voxel.
    pub hits: u32,
}

/// The LIDAR map of a run.
#[derive(Debug, Clone, Default)]
pub struct LidarMap {
    /// Voxel edge the points were accumulated at, metres.
    pub voxel_m: f64,
    /// One point per occupied voxel, grouped by [`CELL_M`] floor-plan cell.
    pub points: Vec<MapPoint>,
    /// Per floor-plan cell `(floor(x / CELL_M), floor(y / CELL_M))`, its range of `points`.
    pub cells: HashMap<(i32, i32), std::ops::Range<usize>>,
}

/// Edge of the floor-plan cells the map's points are grouped by, metres (what a camera's
/// view is cut to before its points are projected).
pub const CELL_M: f64 = 1.0;

/// What building the map did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct MapStats {
    /// Data packets in the capture.
    pub packets: u64,
    /// Scans placed in the map.
    pub scans: usize,
    /// Scans left out: outside the final trajectory's time span, too small, or taken before
    /// the platform had moved far enough from the last scan used.
    pub skipped_scans: usize,
    /// Returns accumulated.
    pub returns: u64,
}

/// Why the map could not be built.
#[derive(Debug, thiserror::Error)]
pub enum MapError {
    /// The capture could not be read or decoded.
    #[error("lidar.pcap: {0}")]
    Capture(#[from] CaptureError),
    /// The final trajectory has fewer than two poses.
    #[error("the final platform trajectory has {0} poses; the map needs at least two")]
    Trajectory(usize),
}

/// The platform trajectory in E as a function of host time: SE(2) interpolation between the
/// stored poses (the smoother's, one per scan).
#[derive(Debug, Clone)]
pub struct PlatformTrajectory {
    t_s: Vec<f64>,
    poses: Vec<Pose2>,
    /// Height of the platform origin (the LIDAR centre) above E's floor, metres.
    pub height_m: f64,
}

impl PlatformTrajectory {
    /// The trajectory of `rows` (any order), the platform `height_m` above the floor, its
    /// times moved by `offset_ns` (onto the run directory's timeline: see
    /// [`run_timeline_offset_ns`]).
    pub fn new(rows: &[PlatformPoseRow], height_m: f64, offset_ns: i64) -> PlatformTrajectory {
        let mut rows: Vec<&PlatformPoseRow> = rows.iter().collect();
        rows.sort_by_key(|r| r.t_host_ns);
        PlatformTrajectory {
            t_s: rows
                .iter()
                .map(|r| (r.t_host_ns as i128 + i128::from(offset_ns)) as f64 * 1e-9)
                .collect(),
            poses: rows.iter().map(|r| r.pose).collect(),
            height_m,
        }
    }

    /// Poses held.
    pub fn len(&self) -> usize {
        self.poses.len()
    }

    /// True without poses.
    pub fn is_empty(&self) -> bool {
        self.poses.is_empty()
    }

    /// The platform pose at host time `t_s`; `None` outside the trajectory's span.
    pub fn at(&self, t_s: f64) -> Option<Pose2> {
        let i = self.t_s.partition_point(|&t| t < t_s);
        if i == self.t_s.len() {
            return None;
        }
        if i == 0 {
            return (self.t_s[0] - t_s <= 1e-9).then_some(self.poses[0]);
        }
        let (ta, tb) = (self.t_s[i - 1], self.t_s[i]);
        let f = if tb > ta { (t_s - ta) / (tb - ta) } else { 1.0 };
        let (a, b) = (self.poses[i - 1], self.poses[i]);
        Some(a.compose(&Pose2::exp(&(a.between(&b).log() * f))))
    }
}

/// The run directory's host timeline minus the database's, nanoseconds: the median over
/// `frames` (database rows) of the frame store's stamp of the row's record minus the row's
/// own stamp. Zero when no frame can be compared (a run without camera).
pub fn run_timeline_offset_ns(frames: &[FrameRow], store: &FrameStore) -> i64 {
    let mut d: Vec<i64> = frames
        .iter()
        .step_by((frames.len() / 1000).max(1))
        .filter_map(|f| {
            let meta = store.meta(usize::try_from(f.store_record).ok()?)?;
            Some(meta.t_host_ns as i64 - f.t_host_ns as i64)
        })
        .collect();
    if d.is_empty() {
        return 0;
    }
    let mid = d.len() / 2;
    *d.select_nth_unstable(mid).1
}

/// Accumulated returns of one voxel (f64 sums: thousands of returns of a wall 40 m from E's
/// origin keep sub-millimetre means).
#[derive(Debug, Clone, Copy, Default)]
struct Accumulator {
    sum: [f64; 3],
    intensity: f64,
    hits: u32,
}

/// A voxel grid of returns in E.
#[derive(Debug, Default)]
pub struct MapBuilder {
    inv_voxel: f64,
    voxel_m: f64,
    cells: VoxelHashMap<Accumulator>,
    returns: u64,
}

impl MapBuilder {
    /// An empty grid of `voxel_m` cells.
    pub fn new(voxel_m: f64) -> MapBuilder {
        MapBuilder {
            inv_voxel: 1.0 / voxel_m,
            voxel_m,
            cells: VoxelHashMap::default(),
            returns: 0,
        }
    }

    /// One return at `p` (E, metres) with `intensity`.
    #[inline]
    pub fn add(&mut self, p: &Point3<f64>, intensity: f64) {
        let key = VoxelKey::of(p, self.inv_voxel);
        let cell = self.cells.entry(key).or_default();
        cell.sum[0] += p.x;
        cell.sum[1] += p.y;
        cell.sum[2] += p.z;
        cell.intensity += intensity;
        cell.hits += 1;
        self.returns += 1;
    }

    /// Returns added.
    pub fn returns(&self) -> u64 {
        self.returns
    }

    /// Adds every voxel of `other` (a scan's) into this grid.
    pub fn merge(&mut self, other: &mut MapBuilder) {
        for (key, c) in other.cells.drain() {
            let cell = self.cells.entry(key).or_default();
            for k in 0..3 {
                cell.sum[k] += c.sum[k];
            }
            cell.intensity += c.intensity;
            cell.hits += c.hits;
        }
        self.returns += other.returns;
        other.returns = 0;
    }

    /// The map: one mean point per voxel.
    pub fn finish(self) -> LidarMap {
        let points: Vec<MapPoint> = self
            .cells
            .values()
            .map(|c| {
                let n = f64::from(c.hits);
                MapPoint {
                    position: [
                        (c.sum[0] / n) as f32,
                        (c.sum[1] / n) as f32,
                        (c.sum[2] / n) as f32,
                    ],
                    intensity: (c.intensity / n) as f32,
                    hits: c.hits,
                }
            })
            .collect();
        LidarMap::grouped(self.voxel_m, points)
    }
}

impl LidarMap {
    /// A map of `points`, grouped by floor-plan cell.
    pub fn grouped(voxel_m: f64, mut points: Vec<MapPoint>) -> LidarMap {
        let cell_of = |p: &MapPoint| {
            (
                (f64::from(p.position[0]) / CELL_M).floor() as i32,
                (f64::from(p.position[1]) / CELL_M).floor() as i32,
            )
        };
        points.sort_by_key(cell_of);
        let mut cells = HashMap::new();
        let mut start = 0;
        for i in 1..=points.len() {
            if i == points.len() || cell_of(&points[i]) != cell_of(&points[start]) {
                cells.insert(cell_of(&points[start]), start..i);
                start = i;
            }
        }
        LidarMap {
            voxel_m,
            points,
            cells,
        }
    }

    /// Builds the map of the capture at `pcap` (the LIDAR's data packets: UDP to `port`, the
    /// run's `lidar.port`), decoded with `calibration`, placed by `trajectory` (the run's
    /// final platform poses).
    pub fn build(
        pcap: &Path,
        port: u16,
        calibration: &Calibration,
        trajectory: &PlatformTrajectory,
        options: &MapOptions,
    ) -> Result<(LidarMap, MapStats), MapError> {
        if trajectory.len() < 2 {
            return Err(MapError::Trajectory(trajectory.len()));
        }
        // Pass 1: the LIDAR clock's line over the whole capture.
        let clock = decode_capture(pcap, port, calibration, |_| {})?.clock;
        // Pass 2: every return into E.
        let mut builder = MapBuilder::new(options.voxel_m);
        // A scan's returns are gathered in a small grid of their own first: neighbouring
        // firings hit the same voxels, and the scan's grid stays in cache while the map's
        // does not.
        let mut scan_grid = MapBuilder::new(options.voxel_m);
        let mut last_used: Option<(f64, f64, f64)> = None;
        let min_turn = options.min_scan_turn_deg.to_radians();
        let mut stats = MapStats::default();
        let (min2, max2) = (
            options.min_range_m * options.min_range_m,
            options.max_range_m * options.max_range_m,
        );
        let samples = options.samples_per_scan.max(2);
        let mut placements: Vec<Option<(f64, f64, f64, f64)>> = vec![None; samples];
        let decoded = decode_capture(pcap, port, calibration, |scan| {
            if scan.points.len() < MIN_SCAN_POINTS {
                stats.skipped_scans += 1;
                return;
            }
            let span_us = (scan.t_last_us - scan.t_first_us).max(1.0);
            // The platform at `samples` instants over the scan: (x, y, cos, sin).
            let mut any = false;
            for (k, slot) in placements.iter_mut().enumerate() {
                let t_us = scan.t_first_us + span_us * k as f64 / (samples - 1) as f64;
                *slot = trajectory
                    .at(clock.host_s(t_us))
                    .map(|p| (p.x, p.y, p.theta.cos(), p.theta.sin()));
                any |= slot.is_some();
            }
            let Some((mx, my, mc, ms)) = placements[samples / 2] else {
                stats.skipped_scans += 1;
                return;
            };
            if !any {
                stats.skipped_scans += 1;
                return;
            }
            let heading = ms.atan2(mc);
            if let Some((lx, ly, lh)) = last_used {
                let turned = (heading - lh + std::f64::consts::PI)
                    .rem_euclid(2.0 * std::f64::consts::PI)
                    - std::f64::consts::PI;
                if (mx - lx).hypot(my - ly) < options.min_scan_motion_m && turned.abs() < min_turn {
                    stats.skipped_scans += 1;
                    return;
                }
            }
            last_used = Some((mx, my, heading));
            stats.scans += 1;
            let scale = (samples - 1) as f64 / span_us;
            let end_offset_us = scan.t_last_us - scan.t_first_us;
            for (timed, raw) in points_from_scan(scan).iter().zip(&scan.points) {
                let r2 = timed.position.coords.norm_squared();
                if !(min2..=max2).contains(&r2) {
                    continue;
                }
                // points_from_scan times a firing relative to the scan's end.
                let since_first_us = timed.t_s * 1e6 + end_offset_us;
                let k = ((since_first_us * scale).round().max(0.0) as usize).min(samples - 1);
                let Some((x, y, c, s)) = placements[k] else {
                    continue;
                };
                let p = timed.position;
                let e = Point3::new(
                    x + c * p.x - s * p.y,
                    y + s * p.x + c * p.y,
                    trajectory.height_m + p.z,
                );
                scan_grid.add(&e, f64::from(raw.intensity));
            }
            builder.merge(&mut scan_grid);
        })?;
        stats.packets = decoded.packets;
        stats.returns = builder.returns();
        Ok((builder.finish(), stats))
    }

    /// The map coarsened to voxels of `voxel_m` (at least this map's): one hit-weighted mean
    /// point per coarse voxel.
    pub fn downsampled(&self, voxel_m: f64) -> LidarMap {
        if voxel_m <= self.voxel_m {
            return self.clone();
        }
        let inv = 1.0 / voxel_m;
        let mut cells: VoxelHashMap<Accumulator> = VoxelHashMap::default();
        for p in &self.points {
            let v = Point3::new(
                f64::from(p.position[0]),
                f64::from(p.position[1]),
                f64::from(p.position[2]),
            );
            let n = f64::from(p.hits);
            let cell = cells.entry(VoxelKey::of(&v, inv)).or_default();
            cell.sum[0] += v.x * n;
            cell.sum[1] += v.y * n;
            cell.sum[2] += v.z * n;
            cell.intensity += f64::from(p.intensity) * n;
            cell.hits += p.hits;
        }
        MapBuilder {
            inv_voxel: inv,
            voxel_m,
            cells,
            returns: 0,
        }
        .finish()
    }

    /// The points as f64 positions in E.
    pub fn position(&self, i: usize) -> Vector3<f64> {
        let p = self.points[i].position;
        Vector3::new(f64::from(p[0]), f64::from(p[1]), f64::from(p[2]))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(t_s: f64, x: f64, y: f64, theta: f64) -> PlatformPoseRow {
        PlatformPoseRow {
            t_host_ns: (t_s * 1e9) as u64,
            pose: Pose2::new(x, y, theta),
            covariance: None,
        }
    }

    #[test]
    fn the_trajectory_interpolates_on_se2_inside_its_span_only() {
        let t =
            PlatformTrajectory::new(&[row(1.0, 1.0, 0.0, 0.5), row(0.0, 0.0, 0.0, 0.0)], 0.9, 0);
        let mid = t.at(0.5).expect("inside");
        assert!((mid.theta - 0.25).abs() < 1e-12);
        // SE(2) interpolation follows the arc, not the chord: y > 0 halfway.
        assert!(mid.y.abs() > 1e-3, "{mid:?}");
        assert!((mid.x - 0.5).abs() < 0.02);
        assert!(t.at(-0.1).is_none());
        assert!(t.at(1.1).is_none());
        assert_eq!(t.at(1.0).expect("end").x, 1.0);
        // Moved onto another timeline, the same poses answer at the moved times.
        let later = PlatformTrajectory::new(
            &[row(0.0, 0.0, 0.0, 0.0), row(1.0, 1.0, 0.0, 0.5)],
            0.9,
            2_000_000_000,
        );
        assert!(later.at(0.5).is_none());
        assert!((later.at(2.5).expect("inside").theta - 0.25).abs() < 1e-12);
    }

    #[test]
    fn voxels_keep_the_mean_of_their_returns_and_coarsen_by_hit_weight() {
        let mut b = MapBuilder::new(0.1);
        b.add(&Point3::new(0.01, 0.01, 0.01), 10.0);
        b.add(&Point3::new(0.03, 0.05, 0.07), 30.0);
        b.add(&Point3::new(0.15, 0.05, 0.05), 50.0);
        let map = b.finish();
        assert_eq!(map.points.len(), 2);
        let first = map
            .points
            .iter()
            .find(|p| p.hits == 2)
            .expect("two returns in the first voxel");
        assert!((first.position[0] - 0.02).abs() < 1e-6);
        assert!((first.position[2] - 0.04).abs() < 1e-6);
        assert!((first.intensity - 20.0).abs() < 1e-6);
        let coarse = map.downsampled(1.0);
        assert_eq!(coarse.points.len(), 1);
        assert_eq!(coarse.points[0].hits, 3);
        assert!((coarse.points[0].position[0] - (0.02 * 2.0 + 0.15) as f32 / 3.0).abs() < 1e-6);
    }
}
