//! Self-calibration: what the cart cannot know well enough, measured from the run itself.
//!
//! - [`image_rotation`]: the cart's yaw between consecutive frames, seen by the ceiling
//!   sensor;
//! - [`time_offset`]: the camera's exposure delay, from that yaw against the LIDAR's;
//! - [`head`]: the head's planar mount, from marker sightings against the trajectory and the
//!   survey;
//! - [`tilt`]: the head's roll and pitch, from the markers' vertical edges.
//!
//! [`calibrate`] runs them at the end of a run on its solved graph: the delay first (it moves
//! the keyframes in time), then the head, alternating with batch re-solves of the graph so the
//! trajectory and the landmarks follow the corrected measurements.

pub mod head;
pub mod image_rotation;
pub mod tilt;
pub mod time_offset;

use crate::fuse::graph::{GraphError, KeyframeFactor, RunGraph};
use crate::smoother::batch::LmParams;
use crate::smoother::se2::Point2;

pub use head::{HeadFit, HeadFitError, PlanarCorrection};
pub use image_rotation::{ImageRotation, YawIncrement};
pub use time_offset::{TimeOffset, TimeOffsetError, YawTrack};

/// Limits above which a head component is reported as not constrained by the run (and the
/// correction is not applied): a centimetre and a fifth of a degree are where a geo-tag's
/// error budget (DESIGN.md: 2 cm, 0.2 deg) would be spent on the mount alone.
const HEAD_MAX_SIGMA_M: f64 = 0.01;
/// A correction is applied only when it stands this many sigmas clear of zero: the
/// configuration is the cart's best knowledge until the run says, beyond its own noise, that
/// the truth differs (applying every estimate moved a correctly configured cart's tags by its
/// estimates' noise: 1.53 -> 1.60 cm on the simulated 3-loop run).
const SIGNIFICANT: f64 = 3.0;
const HEAD_MAX_SIGMA_RAD: f64 = 0.2 * std::f64::consts::PI / 180.0;

/// One measured marker sighting, as the self-calibration keeps it (every detection, not only
/// the keyframes: a marker crossing the image is seen at many bearings, which is what
/// separates the head's yaw from its position).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerSighting {
    /// The frame it was seen in (its exposure time comes from the frame).
    pub frame_id: u64,
    /// The sensor that saw it.
    pub sensor: usize,
    /// Its corners as detected, pixels (OpenCV's order).
    pub corners: [[f64; 2]; 4],
    /// The marker.
    pub marker: u32,
    /// Bearing from the platform origin through the configured extrinsics, radians.
    pub bearing_rad: f64,
    /// Range, metres.
    pub range_m: f64,
}

/// A sighting at its exposure time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TimedSighting {
    /// Exposure (at the prior delay) on the LIDAR timeline, microseconds.
    pub t_us: f64,
    /// The sighting.
    pub sighting: MarkerSighting,
}

/// What the end-of-run self-calibration found and applied.
#[derive(Debug, Clone, PartialEq, serde::Serialize)]
pub struct SelfCalibration {
    /// The camera's delay, or why the run could not give it (then the prior stays).
    #[serde(serialize_with = "ser_result")]
    pub time_offset: Result<TimeOffset, TimeOffsetError>,
    /// The head's planar mount (the total correction applied), or why not.
    #[serde(serialize_with = "ser_result")]
    pub head: Result<HeadFit, HeadFitError>,
    /// Whether the head correction was applied to the geo-tags (every sigma within limits).
    pub head_applied: bool,
    /// The head's roll and pitch, or why not (applied when measured).
    #[serde(serialize_with = "ser_result")]
    pub tilt: Result<tilt::Tilt, tilt::TiltError>,
    /// The head's height error from the markers' elevations (applied when measured; needs
    /// surveyed marker heights).
    pub height: Option<tilt::Height>,
    /// Batch re-solves of the graph it took.
    pub resolves: usize,
}

fn ser_result<T: serde::Serialize, E: std::fmt::Display, S: serde::Serializer>(
    r: &Result<T, E>,
    s: S,
) -> Result<S::Ok, S::Error> {
    use serde::ser::SerializeMap;
    match r {
        Ok(v) => v.serialize(s),
        Err(e) => {
            let mut m = s.serialize_map(Some(1))?;
            m.serialize_entry("not_constrained", &e.to_string())?;
            m.end()
        }
    }
}

impl SelfCalibration {
    /// The correction the geo-tags use (zero when not applied).
    pub fn applied_head(&self) -> PlanarCorrection {
        match (&self.head, self.head_applied) {
            (Ok(fit), true) => fit.correction,
            _ => PlanarCorrection::default(),
        }
    }

    /// The whole correction the geo-tags use: the planar mount (when applied) and the tilt
    /// (when measured), in the offsets' convention.
    pub fn applied_correction(&self) -> hal::ladybug::RigidCorrection {
        let planar = self.applied_head();
        let significant = |v: f64, sigma: f64| {
            if v.abs() > SIGNIFICANT * sigma {
                v
            } else {
                0.0
            }
        };
        let (droll, dpitch) = self.tilt.as_ref().map_or((0.0, 0.0), |t| {
            (
                significant(t.droll_rad, t.sigma_roll_rad),
                significant(t.dpitch_rad, t.sigma_pitch_rad),
            )
        });
        hal::ladybug::RigidCorrection {
            dx_m: planar.dx_m,
            dy_m: planar.dy_m,
            dz_m: self.height.map_or(0.0, |h| significant(h.dz_m, h.sigma_m)),
            droll_deg: droll.to_degrees(),
            dpitch_deg: dpitch.to_degrees(),
            dyaw_deg: planar.dyaw_rad.to_degrees(),
        }
    }

    /// The delay's change from the prior, seconds (zero when not measured).
    pub fn delay_change_s(&self) -> f64 {
        self.time_offset
            .as_ref()
            .map_or(0.0, |t| t.delay_s - t.prior_s)
    }
}

/// A keyframe with the delay's change `shift_us` (its exposure was that much earlier) and the
/// head correction applied to its measured point.
fn corrected(
    k: &KeyframeFactor,
    shift_us: f64,
    head: &PlanarCorrection,
    pivot: &Point2,
) -> KeyframeFactor {
    let p = Point2::new(
        k.range_m * k.bearing_rad.cos(),
        k.range_m * k.bearing_rad.sin(),
    );
    let q = head.apply(&p, pivot);
    KeyframeFactor {
        t_us: k.t_us - shift_us,
        bearing_rad: q.y.atan2(q.x),
        range_m: q.norm(),
        ..*k
    }
}

/// What a run recorded that the self-calibration fits.
#[derive(Debug, Clone, Copy)]
pub struct Evidence<'a> {
    /// The head as configured (lenses at the recorded size, extrinsics).
    pub sensors: &'a [hal::ladybug::SensorModel],
    /// The ceiling sensor's yaw increments, stamped with `prior_delay_s`.
    pub increments: &'a [YawIncrement],
    /// Every marker sighting, stamped with `prior_delay_s`.
    pub sightings: &'a [TimedSighting],
    /// Sigma of a sighting's bearing, radians.
    pub sigma_bearing_rad: f64,
    /// Sigma of a sighting's range, metres.
    pub sigma_range_m: f64,
    /// Surveyed marker heights in E, by id.
    pub marker_heights: &'a std::collections::BTreeMap<u32, f64>,
    /// Height of the platform origin above E's floor, metres.
    pub platform_z_m: f64,
    /// The delay the frames were stamped with, seconds.
    pub prior_delay_s: f64,
}

/// The end-of-run self-calibration on a solved `graph` from the run's `evidence`. Re-solves
/// the graph with the corrected keyframes; the caller re-tags its frames with
/// [`SelfCalibration::delay_change_s`] and [`SelfCalibration::applied_correction`].
pub fn calibrate(
    graph: &mut RunGraph,
    evidence: &Evidence<'_>,
    params: &LmParams,
) -> Result<SelfCalibration, GraphError> {
    let Evidence {
        sensors,
        increments,
        sightings,
        sigma_bearing_rad,
        sigma_range_m,
        marker_heights: heights,
        platform_z_m,
        prior_delay_s: prior_s,
    } = *evidence;
    let sigmas = (sigma_bearing_rad, sigma_range_m);
    // The head's centre in the plane: the pivot of its planar correction.
    let n = sensors.len().max(1) as f64;
    let pivot = Point2::new(
        sensors.iter().map(|s| s.t_p_s[0]).sum::<f64>() / n,
        sensors.iter().map(|s| s.t_p_s[1]).sum::<f64>() / n,
    );
    let poses =
        (0..graph.len() as u64).filter_map(|id| Some((graph.t_us(id)?, graph.pose(id)?.theta)));
    let track = YawTrack::new(poses);
    let time_offset = time_offset::estimate(increments, &track, prior_s);
    let shift_us = time_offset
        .as_ref()
        .map_or(0.0, |t| (t.delay_s - t.prior_s) * 1e6);
    let raw: Vec<KeyframeFactor> = graph.added_keyframes().to_vec();
    let mut total = PlanarCorrection::default();
    let mut resolves = 0;
    let mut head = Err(HeadFitError::TooFew(sightings.len()));
    let mut applied = false;
    // Re-solve with the delay, fit the head, re-solve with it: two rounds take the
    // trajectory's share of a mount error out (the second fit's step is a small fraction of
    // the first).
    for round in 0..3 {
        let keyframes: Vec<KeyframeFactor> = raw
            .iter()
            .map(|k| corrected(k, shift_us, &total, &pivot))
            .collect();
        if round > 0 || shift_us != 0.0 {
            graph.resolve_with_keyframes(&keyframes, params)?;
            resolves += 1;
        }
        if round == 2 {
            break;
        }
        let observations: Vec<head::HeadObservation> = sightings
            .iter()
            .filter_map(|s| {
                let (platform, _) = graph.pose_at(s.t_us - shift_us)?;
                let m = &s.sighting;
                let p = Point2::new(
                    m.range_m * m.bearing_rad.cos(),
                    m.range_m * m.bearing_rad.sin(),
                );
                Some(head::HeadObservation {
                    platform,
                    marker: m.marker,
                    measured: total.apply(&p, &pivot),
                    sigma_bearing_rad: sigmas.0,
                    sigma_range_m: sigmas.1,
                })
            })
            .collect();
        let (survey, sigma) = graph.survey();
        let survey = survey.clone();
        match head::fit(&observations, pivot, &survey, sigma) {
            Ok(step) => {
                let constrained = step.sigma.dx_m <= HEAD_MAX_SIGMA_M
                    && step.sigma.dy_m <= HEAD_MAX_SIGMA_M
                    && step.sigma.dyaw_rad <= HEAD_MAX_SIGMA_RAD;
                // The head's translation in the plane is not the run's to tell: a cart that
                // drives its loop one way sees every marker from the same side, and the
                // trajectory (whose odometry may stretch a few millimetres per scan) slides to
                // put the configured cameras on the markers. Measured on the simulated hallway:
                // a true 20 mm forward offset came out -0.6 +- 4.1 mm (the geo-tags right all
                // the same: the cameras are where the markers say), and with no offset at all
                // the sideways one came out -7 to -20 mm at a 3 mm sigma. So only the yaw is
                // applied from this fit; x and y are reported as not constrained (the
                // target-based bench calibration is the tool for them).
                let step_c = PlanarCorrection {
                    dx_m: 0.0,
                    dy_m: 0.0,
                    ..step.correction
                };
                total = total.then(&step_c, &pivot);
                head = Ok(HeadFit {
                    correction: total,
                    ..step
                });
                let significant =
                    step.correction.dyaw_rad.abs() > SIGNIFICANT * step.sigma.dyaw_rad;
                if !constrained || (round == 0 && !significant) {
                    applied = false;
                    break;
                }
                applied = true;
            }
            Err(e) => {
                head = Err(e);
                break;
            }
        }
    }
    if !applied && resolves > 1 {
        // The head was not applied: the graph keeps the delay-corrected keyframes only.
        let keyframes: Vec<KeyframeFactor> = raw
            .iter()
            .map(|k| corrected(k, shift_us, &PlanarCorrection::default(), &pivot))
            .collect();
        graph.resolve_with_keyframes(&keyframes, params)?;
        resolves += 1;
    }
    let edges: Vec<tilt::EdgeSighting> = sightings
        .iter()
        .map(|s| tilt::EdgeSighting {
            sensor: s.sighting.sensor,
            corners: s.sighting.corners,
        })
        .collect();
    let tilt = tilt::fit(&edges, sensors);
    let tilt_rotation = hal::ladybug::RigidCorrection {
        droll_deg: tilt.as_ref().map_or(0.0, |t| t.droll_rad.to_degrees()),
        dpitch_deg: tilt.as_ref().map_or(0.0, |t| t.dpitch_rad.to_degrees()),
        ..hal::ladybug::RigidCorrection::default()
    };
    let elevations: Vec<tilt::ElevationSighting> = sightings
        .iter()
        .map(|s| tilt::ElevationSighting {
            sensor: s.sighting.sensor,
            marker: s.sighting.marker,
            corners: s.sighting.corners,
            range_m: s.sighting.range_m,
        })
        .collect();
    let height = tilt::fit_height(&elevations, sensors, &tilt_rotation, heights, platform_z_m);
    Ok(SelfCalibration {
        time_offset,
        head,
        head_applied: applied,
        tilt,
        height,
        resolves,
    })
}
