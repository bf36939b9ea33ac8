//! Rendering one Ladybug3 sensor's image of the world, straight into its four Bayer planes.
//!
//! **Why this is fast without a general ray tracer.** The world is 2.5D (vertical walls,
//! horizontal floor and ceiling) and the cart only drives and turns in the plane, so in the
//! platform frame every pixel's ray is *fixed*: it is computed once per sensor, distortion
//! inverted, and kept in a look-up table ([`SensorView::new`]). Per frame the rays are only
//! rotated by the cart's yaw. Which wall a ray meets depends only on its azimuth, so each
//! frame first casts one plan-view ray per quarter-pixel of azimuth through the wall grid
//! ([`RayCaster::first_segment_2d`]), and every pixel then intersects just the one or two
//! segments its azimuth bin found, exactly. Pixels where that is not conclusive (over a low
//! wall, at a corner between two bins) fall back to the full 3D cast, so the image is exact
//! everywhere. The camera takes the frame at one instant (the Ladybug3's CCDs have a global
//! shutter), so one pose serves the whole image.
//!
//! Each mosaic pixel is shaded only in the colour its Bayer filter passes and written into
//! its plane (`k = 2 * (row % 2) + col % 2`, the cell layout the fusion decoder interleaves),
//! so there is no separate mosaic or split step. Marker pixels are supersampled (3 x 3) so
//! that their edges, whose corners are ground truth, are anti-aliased; the other decals'
//! artwork is filtered when it is baked and looked up (bilinear), at one sample a pixel.

use super::super::raycast::{RayCaster, Segment, Surface};
use super::super::rng::mix64;
use super::appearance::Appearance;
use hal::frames::PlanarPose;
use hal::ladybug::head::{BayerCells, SensorModel};

/// No segment in an azimuth bin's boundary ray (open space).
const NO_SEGMENT: u32 = u32::MAX;
/// Pixels whose ray the lens model cannot invert are black.
const NO_RAY: u32 = u32::MAX;
/// Longest distance a pixel ray is followed, metres.
const MAX_RANGE_M: f64 = 200.0;
/// Azimuth bins per pixel of angular resolution.
const BINS_PER_PIXEL: f64 = 4.0;
/// Sub-samples per axis on marker pixels.
const SUPERSAMPLE: usize = 3;

/// How bright the rendered world is and how noisy the sensor.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exposure {
    /// Digital numbers per unit albedo under full light.
    pub gain_dn: f32,
    /// Share of light that does not depend on the viewing angle (the rest falls off with the
    /// cosine between the ray and the surface normal, as from a light at the camera).
    pub ambient: f32,
    /// Peak-to-peak amplitude of the per-pixel sensor noise, digital numbers.
    pub noise_dn: f32,
}

impl Default for Exposure {
    fn default() -> Self {
        Exposure {
            gain_dn: 250.0,
            ambient: 0.45,
            noise_dn: 3.0,
        }
    }
}

/// The scene every sensor renders: the world's index and its look.
#[derive(Debug, Clone)]
pub struct Scene {
    /// The wall index.
    pub caster: RayCaster,
    /// Textures and decals.
    pub appearance: Appearance,
    /// Floor plane, z in E.
    pub floor_z_m: f64,
    /// Ceiling plane, z in E.
    pub ceiling_z_m: f64,
}

/// One sensor's fixed per-pixel rays and its azimuth binning.
#[derive(Debug, Clone)]
pub struct SensorView {
    model: SensorModel,
    /// Unit ray of each mosaic pixel in the platform frame, row-major.
    rays: Vec<[f32; 3]>,
    /// Azimuth bin of each pixel ([`NO_RAY`] for none).
    bins: Vec<u32>,
    /// Azimuth (in P, counter-clockwise from +x) of bin boundary 0, radians.
    bin0_rad: f64,
    /// Width of a bin, radians.
    bin_rad: f64,
    /// Number of bins (boundaries: one more).
    n_bins: usize,
}

/// Per-frame scratch of one sensor: the bin table.
#[derive(Debug, Clone, Default)]
pub struct ViewScratch {
    boundary_segments: Vec<u32>,
}

impl SensorView {
    /// Precomputes the rays of every pixel of `model`'s image.
    pub fn new(model: SensorModel) -> SensorView {
        let (w, h) = (model.lens.width as usize, model.lens.height as usize);
        let r = model.r_p_s;
        let mut rays = Vec::with_capacity(w * h);
        let mut azimuths = Vec::with_capacity(w * h);
        for v in 0..h {
            for u in 0..w {
                match model.lens.ray(u as f64, v as f64) {
                    Some(s) => {
                        let p = [0, 1, 2].map(|i| (0..3).map(|k| r[i][k] * s[k]).sum::<f64>());
                        rays.push(p.map(|x| x as f32));
                        azimuths.push(Some(p[1].atan2(p[0])));
                    }
                    None => {
                        rays.push([0.0; 3]);
                        azimuths.push(None);
                    }
                }
            }
        }
        // Bins relative to the optical axis's azimuth, so a sensor looking backwards does
        // not straddle the +-pi cut (a sensor looking up spans all of it anyway).
        let axis = [r[0][2], r[1][2]];
        let reference = if axis[0].hypot(axis[1]) > 1e-6 {
            axis[1].atan2(axis[0])
        } else {
            0.0
        };
        let rel = |a: f64| {
            let mut d = a - reference;
            while d > std::f64::consts::PI {
                d -= std::f64::consts::TAU;
            }
            while d <= -std::f64::consts::PI {
                d += std::f64::consts::TAU;
            }
            d
        };
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for a in azimuths.iter().flatten() {
            lo = lo.min(rel(*a));
            hi = hi.max(rel(*a));
        }
        if lo > hi {
            (lo, hi) = (0.0, 0.0);
        }
        let bin_rad = 1.0 / (BINS_PER_PIXEL * model.lens.fx.max(model.lens.fy));
        let n_bins = (((hi - lo) / bin_rad).ceil() as usize).max(1);
        let bins = azimuths
            .iter()
            .map(|a| match a {
                Some(a) => (((rel(*a) - lo) / bin_rad) as usize).min(n_bins - 1) as u32,
                None => NO_RAY,
            })
            .collect();
        SensorView {
            model,
            rays,
            bins,
            bin0_rad: reference + lo,
            bin_rad,
            n_bins,
        }
    }

    /// The sensor.
    pub fn model(&self) -> &SensorModel {
        &self.model
    }

    /// Width and height of one Bayer plane, pixels.
    pub fn plane_size(&self) -> (usize, usize) {
        (
            self.model.lens.width as usize / 2,
            self.model.lens.height as usize / 2,
        )
    }

    /// Renders the sensor's image with the platform at `pose` into its four Bayer planes
    /// (each resized to [`SensorView::plane_size`]). `noise_seed` makes the sensor noise of
    /// each frame different and reproducible.
    #[allow(clippy::too_many_arguments)]
    pub fn render(
        &self,
        scene: &Scene,
        pose: PlanarPose,
        platform_z_m: f64,
        bayer: BayerCells,
        exposure: &Exposure,
        noise_seed: u64,
        scratch: &mut ViewScratch,
        planes: &mut [Vec<u8>; 4],
    ) {
        let (w, h) = (
            self.model.lens.width as usize,
            self.model.lens.height as usize,
        );
        let (pw, ph) = (w / 2, h / 2);
        for p in planes.iter_mut() {
            p.resize(pw * ph, 0);
        }
        let (_, centre) = self.model.pose_in_e(pose, platform_z_m);
        let o2 = [centre[0], centre[1]];
        let (sy, cy) = pose.yaw_rad.sin_cos();

        // The coarse pass: the first segment along each bin boundary.
        let table = &mut scratch.boundary_segments;
        table.clear();
        for j in 0..=self.n_bins {
            let (s, c) = (self.bin0_rad + j as f64 * self.bin_rad + pose.yaw_rad).sin_cos();
            table.push(
                scene
                    .caster
                    .first_segment_2d(o2, [c, s], MAX_RANGE_M)
                    .map_or(NO_SEGMENT, |(seg, _)| seg),
            );
        }

        let ctx = Pixel {
            scene,
            centre,
            sin_yaw: sy,
            cos_yaw: cy,
            exposure,
        };
        for row in 0..h {
            // Row pairs share a plane row; columns alternate between two planes.
            let (pr, kr) = (row / 2, 2 * (row % 2));
            if pr >= ph {
                break;
            }
            // Per-pixel noise from a xorshift stream seeded per row: reproducible and a few
            // cycles a pixel (a full hash per pixel cost ~5 % of the frame).
            let mut noise_state = mix64(noise_seed ^ ((row as u64) << 32)) | 1;
            for col in 0..(pw * 2) {
                let i = row * w + col;
                let ch = bayer[row % 2][col % 2];
                let b = self.bins[i];
                let value = if b == NO_RAY {
                    0.0
                } else {
                    let d = self.rays[i];
                    let dir = ctx.to_e(d);
                    let candidates = [table[b as usize], table[b as usize + 1]];
                    ctx.radiance(self, dir, candidates, row, col, ch)
                };
                let n = if exposure.noise_dn > 0.0 {
                    noise_state ^= noise_state << 13;
                    noise_state ^= noise_state >> 7;
                    noise_state ^= noise_state << 17;
                    let bits = noise_state;
                    ((bits >> 40) as f32 / (1u64 << 24) as f32 - 0.5) * exposure.noise_dn
                } else {
                    0.0
                };
                // Round half up by truncation (f32::round is a libm call on baseline x86-64).
                planes[kr + (col % 2)][pr * pw + col / 2] =
                    ((value * exposure.gain_dn + n).clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    }

    /// The platform-frame ray of pixel (`row`, `col`), clamped to the image.
    #[inline]
    fn ray_at(&self, row: usize, col: usize) -> [f32; 3] {
        let (w, h) = (
            self.model.lens.width as usize,
            self.model.lens.height as usize,
        );
        self.rays[row.min(h - 1) * w + col.min(w - 1)]
    }
}

/// What shading one pixel needs.
struct Pixel<'a> {
    scene: &'a Scene,
    centre: [f64; 3],
    sin_yaw: f64,
    cos_yaw: f64,
    exposure: &'a Exposure,
}

/// A ray's wall crossing: segment (its index and the segment itself, looked up once per
/// pixel), ray parameter, position along the segment (0..1).
#[derive(Debug, Clone, Copy)]
struct Crossing<'a> {
    seg: u32,
    s: &'a Segment,
    t: f64,
    u: f64,
}

impl<'a> Pixel<'a> {
    /// A platform-frame ray in E.
    #[inline]
    fn to_e(&self, d: [f32; 3]) -> [f64; 3] {
        let (x, y) = (f64::from(d[0]), f64::from(d[1]));
        [
            self.cos_yaw * x - self.sin_yaw * y,
            self.sin_yaw * x + self.cos_yaw * y,
            f64::from(d[2]),
        ]
    }

    /// Where `dir` crosses segment `seg` (ignoring heights), if ahead and within it.
    #[inline]
    fn cross(&self, seg: u32, dir: [f64; 3]) -> Option<Crossing<'a>> {
        let s = self.scene.caster.segment(seg)?;
        let denom = dir[0] * s.e[1] - dir[1] * s.e[0];
        if denom.abs() < 1e-15 {
            return None;
        }
        let inv = 1.0 / denom;
        let qx = s.a[0] - self.centre[0];
        let qy = s.a[1] - self.centre[1];
        let t = (qx * s.e[1] - qy * s.e[0]) * inv;
        let u = (qx * dir[1] - qy * dir[0]) * inv;
        (t > 1e-9 && (0.0..=1.0).contains(&u)).then_some(Crossing { seg, s, t, u })
    }

    /// Albedo times light of channel `ch` along `dir` (unit, E), given the candidate
    /// segments of its azimuth bin.
    #[inline]
    fn radiance(
        &self,
        view: &SensorView,
        dir: [f64; 3],
        candidates: [u32; 2],
        row: usize,
        col: usize,
        ch: usize,
    ) -> f32 {
        let scene = self.scene;
        let mut best: Option<Crossing<'a>> = None;
        for (k, &seg) in candidates.iter().enumerate() {
            if seg == NO_SEGMENT || (k == 1 && seg == candidates[0]) {
                continue;
            }
            if let Some(c) = self.cross(seg, dir) {
                if best.is_none_or(|b| c.t < b.t) {
                    best = Some(c);
                }
            }
        }
        let plane_t = self.plane_t(dir);
        match best {
            Some(c) => {
                let z = self.centre[2] + c.t * dir[2];
                let top = c.s.top_z_m;
                if z >= scene.floor_z_m && z <= top {
                    self.shade_wall(view, c, dir, row, col, ch)
                } else if z > top && top < scene.ceiling_z_m - 1e-9 {
                    // Over a low wall: something farther may be hit.
                    self.full_cast(view, dir, row, col, ch)
                } else {
                    self.shade_plane(dir, plane_t, ch)
                }
            }
            None if candidates == [NO_SEGMENT; 2] => self.shade_plane(dir, plane_t, ch),
            // The bin saw walls but this ray missed them (a corner inside the bin).
            None => self.full_cast(view, dir, row, col, ch),
        }
    }

    /// Ray parameter of the floor or ceiling along `dir`, infinite for a level ray.
    #[inline]
    fn plane_t(&self, dir: [f64; 3]) -> f64 {
        let s = self.scene;
        if dir[2] < -1e-12 {
            (s.floor_z_m - self.centre[2]) / dir[2]
        } else if dir[2] > 1e-12 {
            (s.ceiling_z_m - self.centre[2]) / dir[2]
        } else {
            f64::INFINITY
        }
    }

    #[inline]
    fn light(&self, cos: f64) -> f32 {
        let a = self.exposure.ambient;
        a + (1.0 - a) * cos.abs() as f32
    }

    fn shade_plane(&self, dir: [f64; 3], t: f64, ch: usize) -> f32 {
        if !t.is_finite() || t > MAX_RANGE_M {
            return 0.0;
        }
        let (x, y) = (self.centre[0] + t * dir[0], self.centre[1] + t * dir[1]);
        let albedo = if dir[2] < 0.0 {
            self.scene.appearance.floor(x, y, ch)
        } else {
            self.scene.appearance.ceiling(x, y, ch)
        };
        albedo * self.light(dir[2])
    }

    /// The exact 3D cast, for the pixels the bin table cannot settle.
    fn full_cast(
        &self,
        view: &SensorView,
        dir: [f64; 3],
        row: usize,
        col: usize,
        ch: usize,
    ) -> f32 {
        match self.scene.caster.cast(self.centre, dir, MAX_RANGE_M) {
            None => 0.0,
            Some(hit) => match hit.surface {
                Surface::Floor | Surface::Ceiling => self.shade_plane(dir, hit.t_m, ch),
                Surface::Wall { segment } => match self.cross(segment, dir) {
                    Some(c) => self.shade_wall(view, c, dir, row, col, ch),
                    None => 0.0,
                },
            },
        }
    }

    fn shade_wall(
        &self,
        view: &SensorView,
        c: Crossing<'a>,
        dir: [f64; 3],
        row: usize,
        col: usize,
        ch: usize,
    ) -> f32 {
        let app = &self.scene.appearance;
        let s = c.s;
        // sqrt is one instruction; hypot is a libm call, and this runs per wall pixel.
        let len = (s.e[0] * s.e[0] + s.e[1] * s.e[1]).sqrt();
        let cos = s.normal[0] * dir[0] + s.normal[1] * dir[1];
        // The face the ray sees has its outward normal against the ray.
        let face = if cos > 0.0 {
            [-s.normal[0], -s.normal[1]]
        } else {
            s.normal
        };
        let u_m = c.u * len;
        let z = self.centre[2] + c.t * dir[2];
        let light = self.light(cos);
        if !app.may_have_decal(c.seg, z) {
            return app.wall(c.seg, u_m, z, ch) * light;
        }
        let Some(hit) = app.decal_hit(c.seg, u_m, z, face) else {
            return app.wall(c.seg, u_m, z, ch) * light;
        };
        let centre_albedo = hit.rgb[ch];
        // Artwork is filtered already; only markers' edges (ground truth) need the samples.
        if !hit.marker {
            return centre_albedo * light;
        }
        // A decal: supersample its pixel footprint on the wall, from where the neighbouring
        // pixels' rays cross the same wall (first order in the sub-pixel offset).
        let at = |r: usize, cl: usize| {
            let d = self.to_e(view.ray_at(r, cl));
            self.cross_line(s, d)
                .map(|(u, t)| (u * len, self.centre[2] + t * d[2]))
        };
        let (Some(right), Some(down)) = (at(row, col + 1), at(row + 1, col)) else {
            return centre_albedo * light;
        };
        let (du_c, dz_c) = (right.0 - u_m, right.1 - z);
        let (du_r, dz_r) = (down.0 - u_m, down.1 - z);
        let mut sum = 0.0f32;
        for sy in 0..SUPERSAMPLE {
            for sx in 0..SUPERSAMPLE {
                let ox = (sx as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                let oy = (sy as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                let (uu, zz) = (u_m + ox * du_c + oy * du_r, z + ox * dz_c + oy * dz_r);
                sum += app
                    .decal(c.seg, uu, zz, face, ch)
                    .unwrap_or_else(|| app.wall(c.seg, uu, zz, ch));
            }
        }
        sum / (SUPERSAMPLE * SUPERSAMPLE) as f32 * light
    }

    /// Where `dir` meets the infinite line of segment `s`: (position along it in segment
    /// lengths, ray parameter).
    #[inline]
    fn cross_line(&self, s: &Segment, dir: [f64; 3]) -> Option<(f64, f64)> {
        let denom = dir[0] * s.e[1] - dir[1] * s.e[0];
        if denom.abs() < 1e-15 {
            return None;
        }
        let inv = 1.0 / denom;
        let qx = s.a[0] - self.centre[0];
        let qy = s.a[1] - self.centre[1];
        Some((
            (qx * dir[1] - qy * dir[0]) * inv,
            (qx * s.e[1] - qy * s.e[0]) * inv,
        ))
    }
}
