//! The one camera model of the project: a pinhole with OpenCV's plumb-bob distortion (`k1 k2
//! p1 p2 k3`). The configuration holds it per Ladybug3 sensor, the simulator renders through it
//! (so a rendered image is exactly what that calibration describes), fusion rectifies with it
//! and stores it in the database, and a query camera (a phone) is described by it.
//!
//! Rendering walks *pixels* and needs the ray of each, i.e. the inverse of the distortion;
//! OpenCV has no closed form either and iterates (`undistortPoints`). [`Intrinsics::ray`] does the
//! same with Newton steps on the 2x2 Jacobian, which converges in a few iterations for any
//! lens whose distortion is monotonic over the image.

use crate::ladybug::{Mode, SENSOR_HEIGHT};

/// Pinhole intrinsics and distortion of one image size, OpenCV conventions (pixel centres at
/// integer coordinates).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Intrinsics {
    /// Image width, pixels.
    pub width: u32,
    /// Image height, pixels.
    pub height: u32,
    /// Focal length along x, pixels.
    pub fx: f64,
    /// Focal length along y, pixels.
    pub fy: f64,
    /// Principal point x, pixels.
    pub cx: f64,
    /// Principal point y, pixels.
    pub cy: f64,
    /// Distortion `[k1, k2, p1, p2, k3]`.
    pub distortion: [f64; 5],
}

impl Intrinsics {
    /// Intrinsics without distortion.
    pub fn pinhole(width: u32, height: u32, fx: f64, fy: f64, cx: f64, cy: f64) -> Intrinsics {
        Intrinsics {
            width,
            height,
            fx,
            fy,
            cx,
            cy,
            distortion: [0.0; 5],
        }
    }

    /// The intrinsics of the image a Ladybug3 `mode` delivers: the half-height modes keep
    /// every other row pair, which halves `fy` and `cy` (OpenCV pixel-centre convention:
    /// `cy' = (cy + 0.5) / 2 - 0.5`). Full-height intrinsics are returned unchanged.
    pub fn for_mode(&self, mode: Mode) -> Intrinsics {
        if !mode.is_half_height() || self.height as usize != SENSOR_HEIGHT {
            return *self;
        }
        Intrinsics {
            height: self.height / 2,
            fy: self.fy / 2.0,
            cy: (self.cy + 0.5) / 2.0 - 0.5,
            ..*self
        }
    }

    /// Whether these describe a camera anything can image through: finite values, positive
    /// focal lengths and a non-empty size.
    pub fn is_usable(&self) -> bool {
        let finite = [self.fx, self.fy, self.cx, self.cy]
            .iter()
            .chain(&self.distortion)
            .all(|v| v.is_finite());
        finite && self.fx > 0.0 && self.fy > 0.0 && self.width > 0 && self.height > 0
    }

    /// The camera matrix K, row-major.
    pub fn camera_matrix(&self) -> [[f64; 3]; 3] {
        [
            [self.fx, 0.0, self.cx],
            [0.0, self.fy, self.cy],
            [0.0, 0.0, 1.0],
        ]
    }

    /// The same lens imaged at `width` x `height` (the sensor binned or the image resized):
    /// focal lengths scale, and the principal point keeps its place relative to pixel
    /// *edges* (`c' = (c + 0.5) s - 0.5`); distortion is in normalised coordinates and stays.
    pub fn scaled_to(&self, width: u32, height: u32) -> Intrinsics {
        let sx = f64::from(width) / f64::from(self.width);
        let sy = f64::from(height) / f64::from(self.height);
        Intrinsics {
            width,
            height,
            fx: self.fx * sx,
            fy: self.fy * sy,
            cx: (self.cx + 0.5) * sx - 0.5,
            cy: (self.cy + 0.5) * sy - 0.5,
            distortion: self.distortion,
        }
    }

    /// Distorts normalised image coordinates `(x, y)` (`X/Z, Y/Z`): OpenCV's forward model.
    pub fn distort(&self, x: f64, y: f64) -> (f64, f64) {
        let [k1, k2, p1, p2, k3] = self.distortion;
        let r2 = x * x + y * y;
        let radial = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3));
        (
            x * radial + 2.0 * p1 * x * y + p2 * (r2 + 2.0 * x * x),
            y * radial + p1 * (r2 + 2.0 * y * y) + 2.0 * p2 * x * y,
        )
    }

    /// Projects a point in the sensor frame (x right, y down, z forward) to pixel coordinates,
    /// or `None` behind the camera.
    pub fn project(&self, p: [f64; 3]) -> Option<[f64; 2]> {
        if p[2] <= 1e-9 {
            return None;
        }
        let (xd, yd) = self.distort(p[0] / p[2], p[1] / p[2]);
        Some([self.fx * xd + self.cx, self.fy * yd + self.cy])
    }

    /// The normalised coordinates `(x, y)` whose distorted image is pixel `(u, v)`, or `None`
    /// where the iteration does not converge (beyond the lens model's valid field).
    pub fn undistort(&self, u: f64, v: f64) -> Option<(f64, f64)> {
        let xd = (u - self.cx) / self.fx;
        let yd = (v - self.cy) / self.fy;
        if self.distortion == [0.0; 5] {
            return Some((xd, yd));
        }
        let (mut x, mut y) = (xd, yd);
        for _ in 0..30 {
            let (fx, fy) = self.distort(x, y);
            let (rx, ry) = (fx - xd, fy - yd);
            if rx * rx + ry * ry < 1e-24 {
                return Some((x, y));
            }
            // Jacobian by central differences: the model is a low-order polynomial, so this
            // is as good as the analytic one at this step size and cannot drift from it.
            let h = 1e-7;
            let (ax, ay) = self.distort(x + h, y);
            let (bx, by) = self.distort(x - h, y);
            let (cx_, cy_) = self.distort(x, y + h);
            let (dx, dy) = self.distort(x, y - h);
            let (j11, j21) = ((ax - bx) / (2.0 * h), (ay - by) / (2.0 * h));
            let (j12, j22) = ((cx_ - dx) / (2.0 * h), (cy_ - dy) / (2.0 * h));
            let det = j11 * j22 - j12 * j21;
            if det.abs() < 1e-12 {
                return None;
            }
            x -= (j22 * rx - j12 * ry) / det;
            y -= (-j21 * rx + j11 * ry) / det;
            if !(x.is_finite() && y.is_finite()) {
                return None;
            }
        }
        let (fx, fy) = self.distort(x, y);
        ((fx - xd).hypot(fy - yd) < 1e-9).then_some((x, y))
    }

    /// The unit ray of pixel `(u, v)` in the sensor frame, or `None` (see [`Intrinsics::undistort`]).
    pub fn ray(&self, u: f64, v: f64) -> Option<[f64; 3]> {
        let (x, y) = self.undistort(u, v)?;
        let n = (x * x + y * y + 1.0).sqrt();
        Some([x / n, y / n, 1.0 / n])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn lens() -> Intrinsics {
        Intrinsics {
            width: 1616,
            height: 1232,
            fx: 780.0,
            fy: 781.0,
            cx: 805.2,
            cy: 618.9,
            distortion: [-0.12, 0.02, 0.0011, -0.0007, -0.001],
        }
    }

    #[test]
    fn ray_inverts_project_across_the_image() {
        let l = lens();
        for v in (0..1232).step_by(77) {
            for u in (0..1616).step_by(101) {
                let r = l.ray(u as f64, v as f64).expect("converges");
                let p = l.project(r).expect("in front");
                assert!((p[0] - u as f64).abs() < 1e-6 && (p[1] - v as f64).abs() < 1e-6);
                assert!(((r[0] * r[0] + r[1] * r[1] + r[2] * r[2]) - 1.0).abs() < 1e-12);
            }
        }
    }

    #[test]
    fn scaling_keeps_pixel_edges() {
        let l = Intrinsics {
            distortion: [0.0; 5],
            ..lens()
        };
        let half = l.scaled_to(808, 616);
        // A point imaged at full-resolution pixel (u, v) lands at ((u + 0.5) / 2 - 0.5, ...).
        let p = [0.3, -0.2, 1.0];
        let a = l.project(p).unwrap();
        let b = half.project(p).unwrap();
        assert!((b[0] - ((a[0] + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
        assert!((b[1] - ((a[1] + 0.5) / 2.0 - 0.5)).abs() < 1e-9);
    }

    #[test]
    fn behind_the_camera_does_not_project() {
        assert!(lens().project([0.0, 0.0, -1.0]).is_none());
    }
}
