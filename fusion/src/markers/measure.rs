//! A detected marker as a bearing-range measurement from the platform origin (DESIGN.md,
//! "Marker measurements").
//!
//! The bearing is taken from the marker's centre (where its diagonals cross) through the
//! sensor's lens and its extrinsic rotation; the range either from the marker's pixel area
//! through the fitted rat12 model (the thesis method, valid only for the camera it was
//! fitted on) or from the marker's pose (PnP on the four corners, IPPE for squares, the
//! known side length; no per-camera fit). Both are computed when possible so the run log can
//! compare them; the configured one feeds the graph.
//!
//! The factor graph's bearing-range factor starts at the *platform* origin (the LIDAR
//! centre), not at the sensor's optical centre, which sits a few centimetres away: the
//! measured point is placed in the platform frame first (sensor offset + range along the
//! ray) and bearing and range are taken from there. Ignoring the offset would bias every
//! range by up to 4 cm, twice the geo-tag target.
//!
//! Corners are undistorted point by point instead of detecting on a rectified image: the
//! same geometry without resampling every image (one remap per frame costs more than the
//! detection of a few markers).

use config::markers::{RangeMethod, RangeModel};
use hal::ladybug::SensorModel;
use opencv::calib3d;
use opencv::core::{Mat, Point2d, Point3d, Vector, CV_64F};
use opencv::prelude::*;

use super::detect::{CvContext, DetectedMarker, MarkerError};

/// IPPE returns two poses for a square; the second is a real alternative (a flip) only when
/// its reprojection error is within this factor of the best's. Only the marker's position is
/// used here, which both solutions share closely, so an ambiguous flip is reported, not fatal.
const PNP_AMBIGUITY_RATIO: f64 = 1.5;

/// One marker sighting as a measurement.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MarkerMeasurement {
    /// Marker id.
    pub id: u32,
    /// Bearing of the marker centre from the platform origin, radians, counter-clockwise from
    /// the platform's +x (forward).
    pub bearing_rad: f64,
    /// Horizontal distance from the platform origin to the marker centre by the configured
    /// method, metres.
    pub range_m: f64,
    /// The same by the area model (`None` if the model gives no positive range).
    pub area_range_m: Option<f64>,
    /// The same by PnP (`None` if PnP failed).
    pub pnp_range_m: Option<f64>,
    /// IPPE's second solution was nearly as good as the first (a possible flip).
    pub pnp_ambiguous: bool,
    /// Marker centre in the image, pixels.
    pub centre_px: [f64; 2],
    /// Distance of the centre from the image centre (principal point), pixels.
    pub offset_px: f64,
    /// Corner polygon area, square pixels.
    pub area_px: f64,
    /// The corners as detected, pixels.
    pub corners: [[f64; 2]; 4],
}

/// What a measurement needs besides the detection.
#[derive(Debug, Clone)]
pub struct MeasureConfig {
    /// Which range feeds `range_m`.
    pub method: RangeMethod,
    /// The area-to-range model.
    pub model: RangeModel,
    /// Printed side length of the black square, metres.
    pub side_m: f64,
}

/// Measures `marker` seen by `sensor` (lens at the image's resolution). `None` when the
/// configured range cannot be had (the centre does not undistort, the model gives no range,
/// PnP fails).
pub fn measure(
    marker: &DetectedMarker,
    sensor: &SensorModel,
    config: &MeasureConfig,
) -> Result<Option<MarkerMeasurement>, MarkerError> {
    let centre_px = marker.centre();
    let lens = &sensor.lens;
    let Some((xn, yn)) = lens.undistort(centre_px[0], centre_px[1]) else {
        return Ok(None);
    };
    let ray_p = rotate(&sensor.r_p_s, [xn, yn, 1.0]);
    let area_px = marker.area_px();
    let slant = |r: f64| r * ray_p[0].hypot(ray_p[1]) / norm(ray_p);
    let area_range_m = {
        let r = config.model.range_m(area_px) - config.model.mu_m;
        (r.is_finite() && r > 0.0).then(|| platform_range(sensor, ray_p, slant(r)))
    };
    let pnp = pnp_position(marker, sensor, config.side_m)?;
    let pnp_range_m = pnp.map(|(p, _)| p[0].hypot(p[1]));
    let (bearing_rad, range_m) = match config.method {
        RangeMethod::AreaRat12 => match area_range_m {
            Some((b, r)) => (b, r),
            None => return Ok(None),
        },
        RangeMethod::Pnp => match pnp {
            Some((p, _)) => (p[1].atan2(p[0]), p[0].hypot(p[1])),
            None => return Ok(None),
        },
    };
    Ok(Some(MarkerMeasurement {
        id: marker.id,
        bearing_rad,
        range_m,
        area_range_m: area_range_m.map(|(_, r)| r),
        pnp_range_m,
        pnp_ambiguous: pnp.is_some_and(|(_, ambiguous)| ambiguous),
        centre_px,
        offset_px: (centre_px[0] - lens.cx).hypot(centre_px[1] - lens.cy),
        area_px,
        corners: marker.corners,
    }))
}

/// Bearing and horizontal range from the platform origin of the point `horizontal_m` along
/// the horizontal part of `ray_p` from the sensor's optical centre.
fn platform_range(sensor: &SensorModel, ray_p: [f64; 3], horizontal_m: f64) -> (f64, f64) {
    let h = ray_p[0].hypot(ray_p[1]);
    let p = [
        sensor.t_p_s[0] + horizontal_m * ray_p[0] / h,
        sensor.t_p_s[1] + horizontal_m * ray_p[1] / h,
    ];
    (p[1].atan2(p[0]), p[0].hypot(p[1]))
}

/// The marker centre in the platform frame by PnP (IPPE_SQUARE), and whether the flip was
/// ambiguous; `None` if OpenCV finds no pose in front of the camera.
fn pnp_position(
    marker: &DetectedMarker,
    sensor: &SensorModel,
    side_m: f64,
) -> Result<Option<([f64; 3], bool)>, MarkerError> {
    let h = side_m / 2.0;
    // IPPE_SQUARE's required object point order, which is also ArUco's corner order.
    let object: Vector<Point3d> = Vector::from_iter([
        Point3d::new(-h, h, 0.0),
        Point3d::new(h, h, 0.0),
        Point3d::new(h, -h, 0.0),
        Point3d::new(-h, -h, 0.0),
    ]);
    let image: Vector<Point2d> =
        Vector::from_iter(marker.corners.iter().map(|c| Point2d::new(c[0], c[1])));
    let lens = &sensor.lens;
    let k = Mat::from_slice_2d(&lens.camera_matrix()).cv("Mat::from_slice_2d(K)")?;
    let dist = Mat::from_slice(&lens.distortion).cv("Mat::from_slice(distortion)")?;
    let mut rvecs: Vector<Mat> = Vector::new();
    let mut tvecs: Vector<Mat> = Vector::new();
    let mut errors = Mat::default();
    let solutions = calib3d::solve_pnp_generic(
        &object,
        &image,
        &k,
        &dist,
        &mut rvecs,
        &mut tvecs,
        false,
        calib3d::SolvePnPMethod::SOLVEPNP_IPPE_SQUARE,
        &Mat::default(),
        &Mat::default(),
        &mut errors,
    )
    .cv("solvePnPGeneric(IPPE_SQUARE)")?;
    if solutions < 1 || tvecs.is_empty() {
        return Ok(None);
    }
    let error_of = |i: i32| -> f64 {
        if errors.empty() || i >= errors.rows() * errors.cols() {
            return f64::INFINITY;
        }
        if errors.typ() == CV_64F {
            errors.at::<f64>(i).map_or(f64::INFINITY, |v| *v)
        } else {
            errors.at::<f32>(i).map_or(f64::INFINITY, |v| f64::from(*v))
        }
    };
    let t = tvecs.get(0).cv("tvecs[0]")?;
    let mut ts = [0.0; 3];
    for (i, v) in ts.iter_mut().enumerate() {
        *v = *t.at::<f64>(i as i32).cv("tvec element")?;
    }
    if !(ts[2] > 0.0 && ts.iter().all(|v| v.is_finite())) {
        return Ok(None);
    }
    let ambiguous = solutions > 1 && error_of(1) < PNP_AMBIGUITY_RATIO * error_of(0);
    let r = rotate(&sensor.r_p_s, ts);
    Ok(Some((
        [
            sensor.t_p_s[0] + r[0],
            sensor.t_p_s[1] + r[1],
            sensor.t_p_s[2] + r[2],
        ],
        ambiguous,
    )))
}

fn rotate(r: &[[f64; 3]; 3], v: [f64; 3]) -> [f64; 3] {
    [0, 1, 2].map(|i| r[i][0] * v[0] + r[i][1] * v[1] + r[i][2] * v[2])
}

fn norm(v: [f64; 3]) -> f64 {
    (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::frames::PlanarPose;

    /// s1's geometry from the default config, at 808x616.
    fn s1() -> SensorModel {
        let cfg = config::Config::default();
        rig::head_model(&cfg.camera, 808, 616).sensors[1]
    }

    /// Projects a marker of side `side` centred at `centre_p` (platform frame), facing the
    /// sensor, into its image.
    fn project_marker(sensor: &SensorModel, centre_p: [f64; 3], side: f64) -> DetectedMarker {
        // The marker's normal points back at the sensor (horizontal); "right" as seen from
        // the front, "up" is +z.
        let d = [centre_p[0] - sensor.t_p_s[0], centre_p[1] - sensor.t_p_s[1]];
        let l = d[0].hypot(d[1]);
        let normal = [-d[0] / l, -d[1] / l];
        let right = [-normal[1], normal[0]];
        let h = side / 2.0;
        let at = |r: f64, up: f64| {
            [
                centre_p[0] + r * right[0],
                centre_p[1] + r * right[1],
                centre_p[2] + up,
            ]
        };
        let corners_p = [at(-h, h), at(h, h), at(h, -h), at(-h, -h)];
        let pose = PlanarPose {
            x_m: 0.0,
            y_m: 0.0,
            yaw_rad: 0.0,
        };
        let corners = corners_p.map(|c| sensor.project(pose, 0.0, c).expect("in front"));
        DetectedMarker { id: 7, corners }
    }

    #[test]
    fn pnp_recovers_bearing_and_range_from_the_platform_origin() {
        let sensor = s1();
        // s1 looks to the right (-y): a marker 2 m to the right, 0.3 m ahead.
        let centre = [0.3, -2.0, 0.0];
        let m = project_marker(&sensor, centre, 0.082);
        let cfg = MeasureConfig {
            method: RangeMethod::Pnp,
            model: RangeModel::default(),
            side_m: 0.082,
        };
        let got = measure(&m, &sensor, &cfg)
            .expect("measure")
            .expect("a range");
        let want_r = centre[0].hypot(centre[1]);
        let want_b = centre[1].atan2(centre[0]);
        assert!((got.range_m - want_r).abs() < 1e-3, "{got:?}");
        assert!((got.bearing_rad - want_b).abs() < 1e-4, "{got:?}");
        assert!(got.area_range_m.is_some());
    }

    #[test]
    fn the_area_method_places_the_point_along_the_ray() {
        let sensor = s1();
        let centre = [-0.2, -1.5, 0.0];
        let m = project_marker(&sensor, centre, 0.082);
        // A rat12 model that gives exactly the true slant distance at this marker's area
        // (p1 = 0, p2 chosen), so only the geometry is under test.
        let slant = ((centre[0] - sensor.t_p_s[0]).powi(2)
            + (centre[1] - sensor.t_p_s[1]).powi(2)
            + (centre[2] - sensor.t_p_s[2]).powi(2))
        .sqrt();
        let a = m.area_px();
        let model = RangeModel {
            p1: 0.0,
            p2: slant * (a * a + a + 1.0),
            q1: 1.0,
            q2: 1.0,
            mu_m: 0.0,
            sigma_m: 0.03,
        };
        let cfg = MeasureConfig {
            method: RangeMethod::AreaRat12,
            model,
            side_m: 0.082,
        };
        let got = measure(&m, &sensor, &cfg)
            .expect("measure")
            .expect("a range");
        assert!(
            (got.range_m - centre[0].hypot(centre[1])).abs() < 1e-6,
            "{got:?}"
        );
        assert!((got.bearing_rad - centre[1].atan2(centre[0])).abs() < 1e-6);
    }
}
