//! Rendering one query photo: every pixel's ray cast in full 3D through the world's index
//! ([`RayCaster::cast`]), because a hand-held camera pitches, rolls and moves in height, and
//! the Ladybug renderer's shortcut (a planar pose, one plan-view cast per azimuth) does not
//! hold. Surfaces look as they do to the Ladybug ([`Appearance`]: the same textures, posters
//! and markers, lit the same way), but through another camera's processing: its own exposure,
//! white balance, tone curve, vignetting and sensor noise ([`PhotoLook`]), seeded per photo, so
//! a localizer cannot rely on the database's pixel values.
//!
//! Decal pixels (markers, posters, signs) are supersampled 3 x 3 over the pixel's footprint on
//! the wall, as the Ladybug renderer does, so marker edges (ground truth) are anti-aliased.
//! Rows are rendered in parallel bands; each row's noise is seeded by the row, so the bytes do
//! not depend on the number of threads.

use hal::intrinsics::Intrinsics;

use super::super::camera::appearance::Appearance;
use super::super::camera::Scene;
use super::super::raycast::{RayCaster, Surface};
use super::super::rng::{mix64, NormalTable, Rng};
use super::super::truth::CameraPose;
use super::super::world::World;
use super::pinhole::PixelRays;

/// Longest distance a pixel ray is followed, metres.
const MAX_RANGE_M: f64 = 200.0;
/// Sub-samples per axis on decal pixels.
const SUPERSAMPLE: usize = 3;
/// Entries of the tone curve's look-up table over linear 0..1.
const TONE_LUT: usize = 4096;

/// How a phone turns scene light into 8-bit RGB: unlike the Ladybug (linear, fixed gain,
/// neutral), a phone picks its exposure and white balance per shot and applies a display tone
/// curve.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PhotoLook {
    /// Scene albedo-times-light that maps to full scale before the tone curve.
    pub exposure: f32,
    /// Gain per channel (red, green, blue): the white balance.
    pub white_balance: [f32; 3],
    /// Tone curve exponent: output = linear^(1 / gamma).
    pub gamma: f32,
    /// Share of the light that does not depend on the angle to the surface (the rest falls
    /// off with the cosine, the Ladybug renderer's lighting).
    pub ambient: f32,
    /// Relative brightness lost in the image corners (lens vignetting, mostly corrected).
    pub vignetting: f32,
    /// Standard deviation of the per-pixel sensor noise, 8-bit digital numbers.
    pub noise_sigma_dn: f32,
}

impl PhotoLook {
    /// A phone's automatic exposure and white balance for one shot, drawn from `seed`:
    /// exposure 0.8-1.25x, red and blue gains 0.85-1.15 around green, tone curve gamma
    /// 2.0-2.4, 5-15 % vignetting, noise 1-2.5 DN.
    pub fn seeded(seed: u64) -> PhotoLook {
        let mut rng = Rng::new(mix64(seed ^ 0x9407_0100_C0DE));
        let mut between = |lo: f64, hi: f64| (lo + (hi - lo) * rng.uniform()) as f32;
        PhotoLook {
            exposure: between(0.8, 1.25),
            white_balance: [between(0.85, 1.15), 1.0, between(0.85, 1.15)],
            gamma: between(2.0, 2.4),
            ambient: 0.45,
            vignetting: between(0.05, 0.15),
            noise_sigma_dn: between(1.0, 2.5),
        }
    }
}

/// Renders photos of one world through one lens.
#[derive(Debug, Clone)]
pub struct PhotoRenderer {
    scene: Scene,
    lens: Intrinsics,
    rays: PixelRays,
    threads: usize,
    normals: NormalTable,
}

impl PhotoRenderer {
    /// The renderer of `world` (validated) through `lens`; the lens is inverted once here.
    pub fn new(world: &World, lens: Intrinsics) -> PhotoRenderer {
        let caster = RayCaster::new(world);
        let appearance = Appearance::new(world, &caster);
        PhotoRenderer {
            scene: Scene {
                caster,
                appearance,
                floor_z_m: world.floor_z_m,
                ceiling_z_m: world.ceiling_z_m,
            },
            rays: PixelRays::new(&lens),
            lens,
            threads: std::thread::available_parallelism().map_or(1, |n| n.get()),
            normals: NormalTable::new(),
        }
    }

    /// The same renderer rendering with `threads` threads (at least one).
    pub fn with_threads(mut self, threads: usize) -> PhotoRenderer {
        self.threads = threads.max(1);
        self
    }

    /// The lens photos are rendered through.
    pub fn lens(&self) -> &Intrinsics {
        &self.lens
    }

    /// The photo from `pose` as 8-bit RGB, row-major, `width * height * 3` bytes.
    /// `noise_seed` fixes the sensor noise.
    pub fn render(&self, pose: &CameraPose, look: &PhotoLook, noise_seed: u64) -> Vec<u8> {
        let (w, h) = self.rays.size();
        let develop = Development::new(look, &self.normals, noise_seed);
        let shot = Shot {
            renderer: self,
            pose,
            look,
        };
        render_rows(w, h, self.threads, |row, out| {
            develop.row(row, w, h, out, |col| shot.radiance(col, row))
        })
    }
}

/// Renders a `width` x `height` 8-bit RGB image in parallel bands of rows over `threads`
/// threads, `row(index, bytes)` filling one row.
pub(crate) fn render_rows(
    width: usize,
    height: usize,
    threads: usize,
    row: impl Fn(usize, &mut [u8]) + Sync,
) -> Vec<u8> {
    let mut rgb = vec![0u8; width * height * 3];
    let rows_per_band = height.div_ceil(threads.min(height).max(1));
    std::thread::scope(|scope| {
        for (band, chunk) in rgb.chunks_mut(rows_per_band * width * 3).enumerate() {
            let row = &row;
            scope.spawn(move || {
                for (i, bytes) in chunk.chunks_mut(width * 3).enumerate() {
                    row(band * rows_per_band + i, bytes);
                }
            });
        }
    });
    rgb
}

/// A camera's processing of one shot, scene light to 8-bit RGB: white balance, vignetting,
/// exposure, tone curve and sensor noise ([`PhotoLook`]). Each row's noise is seeded by the
/// row, so an image's bytes do not depend on how rows are shared between threads.
pub(crate) struct Development<'a> {
    look: &'a PhotoLook,
    tone: Vec<f32>,
    normals: &'a NormalTable,
    noise_seed: u64,
}

impl<'a> Development<'a> {
    /// The processing of a shot with `look`, its noise seeded by `noise_seed`.
    pub(crate) fn new(
        look: &'a PhotoLook,
        normals: &'a NormalTable,
        noise_seed: u64,
    ) -> Development<'a> {
        let tone = (0..TONE_LUT)
            .map(|i| 255.0 * (i as f32 / (TONE_LUT - 1) as f32).powf(1.0 / look.gamma))
            .collect();
        Development {
            look,
            tone,
            normals,
            noise_seed,
        }
    }

    /// Develops image row `row` of a `w` x `h` image into `out` (`w * 3` bytes) from the scene
    /// light of each column, `radiance(col)` (albedo times light, per channel).
    pub(crate) fn row(
        &self,
        row: usize,
        w: usize,
        h: usize,
        out: &mut [u8],
        radiance: impl Fn(usize) -> [f32; 3],
    ) {
        let look = self.look;
        // Vignetting: cos^4-like fall-off, as a quadratic in the squared radius from the
        // image centre (1 at the corners).
        let (hw, hh) = (w as f32 / 2.0, h as f32 / 2.0);
        let inv_corner2 = 1.0 / (hw * hw + hh * hh);
        let dy = row as f32 + 0.5 - hh;
        let mut noise_state = mix64(self.noise_seed ^ ((row as u64) << 32)) | 1;
        let lut_max = (TONE_LUT - 1) as f32;
        for col in 0..w {
            let radiance = radiance(col);
            let dx = col as f32 + 0.5 - hw;
            let vignette = 1.0 - look.vignetting * (dx * dx + dy * dy) * inv_corner2;
            for ch in 0..3 {
                let linear = radiance[ch] * look.white_balance[ch] * vignette / look.exposure;
                let tone = self.tone[(linear.clamp(0.0, 1.0) * lut_max) as usize];
                noise_state ^= noise_state << 13;
                noise_state ^= noise_state >> 7;
                noise_state ^= noise_state << 17;
                let n = self.normals.sample(noise_state >> 20) as f32 * look.noise_sigma_dn;
                out[col * 3 + ch] = ((tone + n).clamp(0.0, 255.0) + 0.5) as u8;
            }
        }
    }
}

/// One photo being rendered: what every pixel needs.
struct Shot<'a> {
    renderer: &'a PhotoRenderer,
    pose: &'a CameraPose,
    look: &'a PhotoLook,
}

impl Shot<'_> {
    /// The ray of pixel (`col`, `row`) in E.
    #[inline]
    fn ray_e(&self, col: usize, row: usize) -> Option<[f64; 3]> {
        let d = self.renderer.rays.at(col, row)?.map(f64::from);
        let m = &self.pose.r_e_c;
        Some([0, 1, 2].map(|i| m[i][0] * d[0] + m[i][1] * d[1] + m[i][2] * d[2]))
    }

    /// Albedo times light along pixel (`col`, `row`)'s ray, per channel.
    fn radiance(&self, col: usize, row: usize) -> [f32; 3] {
        let scene = &self.renderer.scene;
        let app = &scene.appearance;
        let c = self.pose.centre;
        let Some(dir) = self.ray_e(col, row) else {
            return [0.0; 3];
        };
        let Some(hit) = scene.caster.cast(c, dir, MAX_RANGE_M) else {
            return [0.0; 3];
        };
        let a = self.look.ambient;
        let cos = (dir[0] * hit.normal[0] + dir[1] * hit.normal[1] + dir[2] * hit.normal[2]).abs();
        let light = a + (1.0 - a) * cos as f32;
        let p = [0, 1, 2].map(|k| c[k] + hit.t_m * dir[k]);
        let albedo = match hit.surface {
            Surface::Floor => app.floor_rgb(p[0], p[1]),
            Surface::Ceiling => app.ceiling_rgb(p[0], p[1]),
            Surface::Wall { segment } => {
                self.wall(segment, dir, [hit.normal[0], hit.normal[1]], (col, row))
            }
        };
        albedo.map(|v| v * light)
    }

    /// Where `dir` from the camera meets the infinite line of wall segment `seg`: metres
    /// along the segment and height.
    #[inline]
    fn on_wall(&self, seg: u32, dir: [f64; 3]) -> Option<(f64, f64)> {
        let s = self.renderer.scene.caster.segment(seg)?;
        let c = self.pose.centre;
        let denom = dir[0] * s.e[1] - dir[1] * s.e[0];
        if denom.abs() < 1e-15 {
            return None;
        }
        let (qx, qy) = (s.a[0] - c[0], s.a[1] - c[1]);
        let t = (qx * s.e[1] - qy * s.e[0]) / denom;
        let u = (qx * dir[1] - qy * dir[0]) / denom;
        let len = (s.e[0] * s.e[0] + s.e[1] * s.e[1]).sqrt();
        Some((u * len, c[2] + t * dir[2]))
    }

    /// The wall's albedo where the ray `dir` of pixel (`col`, `row`) meets segment `seg` on
    /// its face `face`; decals supersampled over the pixel's footprint (from where the
    /// neighbouring pixels' rays meet the same wall).
    fn wall(
        &self,
        seg: u32,
        dir: [f64; 3],
        face: [f64; 2],
        (col, row): (usize, usize),
    ) -> [f32; 3] {
        let app = &self.renderer.scene.appearance;
        let Some((u, z)) = self.on_wall(seg, dir) else {
            return [0.0; 3];
        };
        if !app.may_have_decal(seg, z) {
            return app.wall_rgb(seg, u, z);
        }
        let Some(centre) = app.decal_rgb(seg, u, z, face) else {
            return app.wall_rgb(seg, u, z);
        };
        // The pixel's footprint from its neighbours' rays; the centre alone at the image edge.
        let neighbour = |c: usize, r: usize| {
            self.ray_e(c, r)
                .and_then(|d| self.on_wall(seg, d))
                .map(|(nu, nz)| (nu - u, nz - z))
        };
        let (Some(right), Some(down)) = (neighbour(col + 1, row), neighbour(col, row + 1)) else {
            return centre;
        };
        let mut sum = [0f32; 3];
        for sy in 0..SUPERSAMPLE {
            for sx in 0..SUPERSAMPLE {
                let ox = (sx as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                let oy = (sy as f64 + 0.5) / SUPERSAMPLE as f64 - 0.5;
                let (uu, zz) = (
                    u + ox * right.0 + oy * down.0,
                    z + ox * right.1 + oy * down.1,
                );
                let c = app
                    .decal_rgb(seg, uu, zz, face)
                    .unwrap_or_else(|| app.wall_rgb(seg, uu, zz));
                for (s, v) in sum.iter_mut().zip(c) {
                    *s += v;
                }
            }
        }
        sum.map(|s| s / (SUPERSAMPLE * SUPERSAMPLE) as f32)
    }
}
