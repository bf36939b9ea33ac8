//! The head's tilt (roll and pitch on the cart), from the markers' vertical edges.
//!
//! A marker hangs on a wall, so its left and right edges are vertical lines. The plane through
//! the camera and a vertical edge contains the vertical: its normal is horizontal. Through the
//! configured extrinsics, a head that really sits tilted by `(droll, dpitch)` turns every such
//! normal `n` off the horizontal by exactly that tilt, `n_z = dpitch n_x - droll n_y` to first
//! order, the same for every edge of every sighting: a linear least-squares fit over all of
//! them. A side camera's edges (normals along the cart's x) pin the pitch; sightings off its
//! axis, and sensors facing other ways, the roll. Markers hung a little crooked average out
//! over many markers; the fit's sigma says how well they did.

use hal::ladybug::SensorModel;
use nalgebra::{Matrix2, Vector2, Vector3};

/// One sighting's corners as detected (pixels, OpenCV's order: the marker's top-left,
/// top-right, bottom-right, bottom-left) and the sensor that saw them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EdgeSighting {
    /// The sensor (index into the head).
    pub sensor: usize,
    /// The corners, distorted pixels.
    pub corners: [[f64; 2]; 4],
}

/// The tilt estimate: true minus configured, about the platform's x (roll) and y (pitch).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Tilt {
    /// Roll, radians.
    pub droll_rad: f64,
    /// Pitch, radians.
    pub dpitch_rad: f64,
    /// Their standard deviations, radians.
    pub sigma_roll_rad: f64,
    /// See above.
    pub sigma_pitch_rad: f64,
    /// Vertical edges used.
    pub edges: usize,
}

/// Why there is no tilt.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TiltError {
    /// Too few vertical edges (or all facing one way: the roll cannot be told).
    #[error("the markers' vertical edges do not constrain the head's tilt ({0} edges)")]
    Unconstrained(usize),
}

/// An edge plane whose normal leaves the horizontal by more than this is not a vertical edge
/// (a horizontal edge's plane is close to horizontal itself): 0.2 is 11.5 deg, far beyond
/// any mount's tilt.
const MAX_VERTICAL_NZ: f64 = 0.2;

/// Fits the tilt to the vertical edges of `sightings`, seen through `sensors`.
pub fn fit(sightings: &[EdgeSighting], sensors: &[SensorModel]) -> Result<Tilt, TiltError> {
    let mut normals: Vec<Vector3<f64>> = Vec::new();
    for s in sightings {
        let Some(model) = sensors.get(s.sensor) else {
            continue;
        };
        let ray = |c: [f64; 2]| -> Option<Vector3<f64>> {
            let (x, y) = model.lens.undistort(c[0], c[1])?;
            let r = &model.r_p_s;
            let v = [x, y, 1.0];
            Some(Vector3::from_fn(|i, _| {
                (0..3).map(|k| r[i][k] * v[k]).sum::<f64>()
            }))
        };
        let rays: Option<Vec<Vector3<f64>>> = s.corners.iter().map(|&c| ray(c)).collect();
        let Some(rays) = rays else { continue };
        for (a, b) in [(0, 3), (1, 2), (0, 1), (3, 2)] {
            let n = rays[a].cross(&rays[b]);
            let norm = n.norm();
            if norm <= 0.0 {
                continue;
            }
            let n = n / norm;
            if n.z.abs() < MAX_VERTICAL_NZ {
                normals.push(n);
            }
        }
    }
    // n_z = dpitch n_x - droll n_y: unknowns (droll, dpitch), row (-n_y, n_x).
    let mut ata = Matrix2::zeros();
    let mut atb = Vector2::zeros();
    for n in &normals {
        let row = Vector2::new(-n.y, n.x);
        ata += row * row.transpose();
        atb += row * n.z;
    }
    let count = normals.len();
    let Some(inv) = (count >= 10).then(|| ata.try_inverse()).flatten() else {
        return Err(TiltError::Unconstrained(count));
    };
    let x = inv * atb;
    let sse: f64 = normals
        .iter()
        .map(|n| (n.z - (x[1] * n.x - x[0] * n.y)).powi(2))
        .sum();
    let var = sse / (count as f64 - 2.0).max(1.0);
    let cov = inv * var;
    let tilt = Tilt {
        droll_rad: x[0],
        dpitch_rad: x[1],
        sigma_roll_rad: cov[(0, 0)].sqrt(),
        sigma_pitch_rad: cov[(1, 1)].sqrt(),
        edges: count,
    };
    // A roll no edge can see (every normal along x) shows as a huge sigma, not a number.
    if !(tilt.sigma_roll_rad < 0.01 && tilt.sigma_pitch_rad < 0.01) {
        return Err(TiltError::Unconstrained(count));
    }
    Ok(tilt)
}

/// The head's height error from the markers' elevations.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Height {
    /// True minus configured height of the head, metres.
    pub dz_m: f64,
    /// Its standard deviation (the spread of the markers' own estimates over their count:
    /// a marker's surveyed height error is shared by all its sightings), metres.
    pub sigma_m: f64,
    /// Markers it came from.
    pub markers: usize,
}

/// One sighting's marker centre as the height fit needs it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ElevationSighting {
    /// The sensor.
    pub sensor: usize,
    /// The marker.
    pub marker: u32,
    /// Its corners, distorted pixels.
    pub corners: [[f64; 2]; 4],
    /// Its range from the platform origin, metres.
    pub range_m: f64,
}

/// Fits the head's height error: for every sighting, the marker's surveyed height in E
/// (`heights`) less the sensor's configured height (`platform_z_m` plus its mount) less what
/// the elevation of its centre's ray (turned by the measured `tilt`) says it is above the
/// sensor. Per marker the median, then their mean.
pub fn fit_height(
    sightings: &[ElevationSighting],
    sensors: &[SensorModel],
    tilt: &hal::ladybug::RigidCorrection,
    heights: &std::collections::BTreeMap<u32, f64>,
    platform_z_m: f64,
) -> Option<Height> {
    let q = tilt.rotation();
    let mut per_marker: std::collections::BTreeMap<u32, Vec<f64>> = Default::default();
    for s in sightings {
        let (Some(model), Some(&h)) = (sensors.get(s.sensor), heights.get(&s.marker)) else {
            continue;
        };
        // The centre: where the diagonals cross (the projective centre of the square).
        let [a, b, c, d] = s.corners;
        let cross = |p: [f64; 2], q: [f64; 2]| p[0] * q[1] - p[1] * q[0];
        let (r, t) = ([c[0] - a[0], c[1] - a[1]], [d[0] - b[0], d[1] - b[1]]);
        let den = cross(r, t);
        if den.abs() < 1e-9 {
            continue;
        }
        let u = cross([b[0] - a[0], b[1] - a[1]], t) / den;
        let centre = [a[0] + u * r[0], a[1] + u * r[1]];
        let Some((x, y)) = model.lens.undistort(centre[0], centre[1]) else {
            continue;
        };
        let v = [x, y, 1.0];
        let p = [0, 1, 2].map(|i| (0..3).map(|k| model.r_p_s[i][k] * v[k]).sum::<f64>());
        let p = [0, 1, 2].map(|i| (0..3).map(|k| q[i][k] * p[k]).sum::<f64>());
        let horizontal = p[0].hypot(p[1]);
        if horizontal <= 0.0 {
            continue;
        }
        let tan_el = p[2] / horizontal;
        let distance = s.range_m / (1.0 + tan_el * tan_el).sqrt();
        let sensor_z = platform_z_m + model.t_p_s[2];
        per_marker
            .entry(s.marker)
            .or_default()
            .push(h - sensor_z - distance * tan_el);
    }
    let medians: Vec<f64> = per_marker
        .into_values()
        .map(|mut v| {
            v.sort_by(f64::total_cmp);
            v[v.len() / 2]
        })
        .collect();
    let m = medians.len();
    if m < 3 {
        return None;
    }
    let mean = medians.iter().sum::<f64>() / m as f64;
    let var = medians.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (m - 1) as f64;
    Some(Height {
        dz_m: mean,
        sigma_m: (var / m as f64).sqrt(),
        markers: m,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use hal::frames::PlanarPose;
    use hal::intrinsics::Intrinsics;
    use hal::ladybug::RigidCorrection;

    /// A sensor looking at the cart's right (yaw -90 deg), level.
    fn right_camera() -> SensorModel {
        // Columns: sensor x (right) = -x_P... for a camera looking along -y_P: x_S = -x_P,
        // y_S = -z_P, z_S = -y_P.
        SensorModel {
            lens: Intrinsics::pinhole(800, 600, 500.0, 500.0, 400.0, 300.0),
            r_p_s: [[-1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, -1.0, 0.0]],
            t_p_s: [0.0, -0.04, 0.0],
        }
    }

    #[test]
    fn a_planted_tilt_is_recovered_from_vertical_edges() {
        let configured = right_camera();
        let truth = RigidCorrection {
            droll_deg: 0.2,
            dpitch_deg: -0.3,
            ..RigidCorrection::default()
        };
        let tilted = configured.corrected(&truth);
        let mut sightings = Vec::new();
        // Markers 2 m to the right, along a corridor, seen from many places; 0.1 m squares
        // at the camera's height (corners in E; the platform at the origin, yaw 0).
        for k in -12..=12 {
            let x = 0.25 * k as f64;
            let h = 0.05;
            let corners_e = [
                [x - h, -2.0, h],
                [x + h, -2.0, h],
                [x + h, -2.0, -h],
                [x - h, -2.0, -h],
            ]
            .map(|c| [c[0], c[1], c[2]]);
            let Some(px) = corners_e
                .iter()
                .map(|&c| tilted.project(PlanarPose::default(), 0.0, c))
                .collect::<Option<Vec<_>>>()
            else {
                continue;
            };
            sightings.push(EdgeSighting {
                sensor: 0,
                corners: [px[0], px[1], px[2], px[3]],
            });
        }
        let t = fit(&sightings, &[configured]).expect("tilt");
        assert!((t.dpitch_rad.to_degrees() + 0.3).abs() < 0.01, "{t:?}");
        assert!((t.droll_rad.to_degrees() - 0.2).abs() < 0.05, "{t:?}");
    }
}
