//! A query camera: a pinhole with OpenCV's plumb-bob distortion ([`hal::intrinsics::Intrinsics`], the
//! one lens model the configuration, the renderer and fusion share) at a full 3D pose in E.
//!
//! The photo renderer walks *distorted* pixels, so it needs each pixel's ray: the lens model is
//! inverted once per camera ([`PixelRays::new`], Newton steps as OpenCV's `undistortPoints`
//! does) and every photo of that camera only rotates the table into E.

use hal::intrinsics::Intrinsics;

use super::super::truth::CameraPose;

/// A camera with a lens at a pose: what projects points of E into a photo.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotoCamera {
    /// The lens (image size, intrinsics, distortion).
    pub lens: Intrinsics,
    /// The camera's pose in E (camera frame x right, y down, z forward).
    pub pose: CameraPose,
}

impl PhotoCamera {
    /// The pixel where a point of E is imaged (distortion applied), or `None` behind the
    /// camera. The pixel may be outside the image.
    pub fn project(&self, p_e: [f64; 3]) -> Option<[f64; 2]> {
        self.lens.project(self.pose.to_camera(p_e))
    }

    /// True when `pixel` is inside the image (pixel centres at integer coordinates, so the
    /// image spans -0.5 to width - 0.5).
    pub fn in_image(&self, pixel: [f64; 2]) -> bool {
        let (w, h) = (f64::from(self.lens.width), f64::from(self.lens.height));
        (-0.5..w - 0.5).contains(&pixel[0]) && (-0.5..h - 0.5).contains(&pixel[1])
    }
}

/// The unit ray of every pixel of a lens's image in the camera frame, row-major; `[0, 0, 0]`
/// where the distortion cannot be inverted (beyond the model's valid field).
#[derive(Debug, Clone)]
pub struct PixelRays {
    width: usize,
    height: usize,
    rays: Vec<[f32; 3]>,
}

impl PixelRays {
    /// Inverts `lens` at every pixel centre.
    pub fn new(lens: &Intrinsics) -> PixelRays {
        let (width, height) = (lens.width as usize, lens.height as usize);
        let mut rays = Vec::with_capacity(width * height);
        for v in 0..height {
            for u in 0..width {
                rays.push(
                    lens.ray(u as f64, v as f64)
                        .map_or([0.0; 3], |r| r.map(|x| x as f32)),
                );
            }
        }
        PixelRays {
            width,
            height,
            rays,
        }
    }

    /// The ray of pixel (`col`, `row`), clamped to the image; `None` where there is none.
    #[inline]
    pub fn at(&self, col: usize, row: usize) -> Option<[f32; 3]> {
        let r = self.rays[row.min(self.height - 1) * self.width + col.min(self.width - 1)];
        (r[2] != 0.0).then_some(r)
    }

    /// Image width and height, pixels.
    pub fn size(&self) -> (usize, usize) {
        (self.width, self.height)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::photos::phone_lens;

    #[test]
    fn the_phone_lens_distorts_and_undistorts_across_the_whole_image() {
        let lens = phone_lens();
        // Mild pincushion: a corner moves outwards by about 2 %, the centre not at all.
        let (x, y) = ((1919.0 - lens.cx) / lens.fx, (1079.0 - lens.cy) / lens.fy);
        let (xd, yd) = lens.distort(x, y);
        let grow = (xd * xd + yd * yd).sqrt() / (x * x + y * y).sqrt();
        assert!((1.01..1.04).contains(&grow), "{grow}");
        for v in (0..1080).step_by(53) {
            for u in (0..1920).step_by(71) {
                let (x, y) = lens.undistort(u as f64, v as f64).expect("converges");
                let (xd, yd) = lens.distort(x, y);
                let (pu, pv) = (lens.fx * xd + lens.cx, lens.fy * yd + lens.cy);
                assert!(
                    (pu - u as f64).abs() < 1e-6 && (pv - v as f64).abs() < 1e-6,
                    "({u}, {v}) -> ({pu}, {pv})"
                );
            }
        }
        let rays = PixelRays::new(&Intrinsics {
            width: 64,
            height: 36,
            ..lens.scaled_to(64, 36)
        });
        for (col, row) in [(0, 0), (63, 35), (31, 17)] {
            let r = rays.at(col, row).expect("a ray");
            let r = r.map(f64::from);
            let p = lens.scaled_to(64, 36).project(r).expect("in front");
            assert!((p[0] - col as f64).abs() < 1e-3 && (p[1] - row as f64).abs() < 1e-3);
        }
    }

    #[test]
    fn a_point_on_the_optical_axis_projects_to_the_principal_point() {
        let lens = phone_lens();
        let pose = CameraPose {
            t_s: 0.0,
            centre: [1.0, 2.0, 1.5],
            // Looking West (+x) level: right = -y, down = -z.
            r_e_c: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
        };
        let cam = PhotoCamera { lens, pose };
        let p = cam.project([5.0, 2.0, 1.5]).expect("in front");
        assert!((p[0] - lens.cx).abs() < 1e-9 && (p[1] - lens.cy).abs() < 1e-9);
        // A point to the camera's right (-y) and above (+z) lands right of and above the centre.
        let q = cam.project([5.0, 1.5, 1.8]).expect("in front");
        assert!(q[0] > lens.cx && q[1] < lens.cy, "{q:?}");
        assert!(cam.in_image(q));
        assert!(cam.project([-3.0, 2.0, 1.5]).is_none(), "behind");
    }
}
