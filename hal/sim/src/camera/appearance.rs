//! What the camera sees on a surface: albedo (0..1, per colour channel) at a point of a wall,
//! the floor or the ceiling, including the decals on the walls (ArUco markers, posters).
//!
//! Procedural textures are *baked* once into small tileable images (value noise, 256 x 256)
//! and looked up bilinearly, because evaluating noise per pixel would cost more than the rest
//! of the renderer; stripes and bricks are cheap closed forms over that noise. Posters are
//! baked into their own images at 400 px per metre. Markers are evaluated exactly from their
//! cell grid ([`super::super::aruco`]) because their corners are ground truth.

use super::super::aruco;
use super::super::raycast::RayCaster;
use super::super::rng::{mix64, Rng};
use super::super::world::{TextureKind, World};

/// Side of a baked noise tile, texels (a power of two: wrapping is a mask).
const TILE: usize = 256;
/// Noise features per tile side: a feature (`scale_m`) is `TILE / FEATURES` texels.
const FEATURES: usize = 16;
/// Poster artwork resolution, texels per metre.
const POSTER_TEXELS_PER_M: f64 = 400.0;
/// White paper around a marker's black square, in marker cells per side (the quiet zone a
/// detector needs to find the square's outer edge).
pub const MARKER_MARGIN_CELLS: f64 = 2.0;
/// Albedo of a marker's black print and of white paper.
const MARKER_BLACK: f32 = 0.04;
const PAPER_WHITE: f32 = 0.92;

/// A colour as albedo per channel (red, green, blue).
pub type Rgb = [f32; 3];

/// A procedural texture, baked.
#[derive(Debug, Clone)]
struct BakedTexture {
    kind: TextureKind,
    /// Texture coordinates per metre of the noise tile (tile texels per metre).
    texels_per_m: f64,
    /// Stripe width or brick course height, metres.
    scale_m: f64,
    /// Its reciprocal (a multiply per pixel instead of a divide).
    inv_scale: f64,
    /// Mean albedo times tint, per channel.
    colour: Rgb,
    /// Multiplicative noise around 1.0, `TILE * TILE`.
    noise: Vec<f32>,
}

impl BakedTexture {
    fn bake(kind: TextureKind, scale_m: f64, reflectivity: f64, tint: [f64; 3], seed: u64) -> Self {
        // Two octaves of value noise on a wrapping lattice: features at scale_m, detail at a
        // quarter of it. Plain surfaces keep a faint grain (real paint is never flat, and a
        // perfectly flat image region would give the JPEG encoder an unrealistically easy
        // time).
        let amplitude = match kind {
            TextureKind::Plain => 0.04,
            TextureKind::Noise => 0.35,
            TextureKind::Stripes | TextureKind::Bricks => 0.12,
        };
        let coarse = lattice(FEATURES, seed);
        let fine = lattice(FEATURES * 4, seed ^ 0xF1AE);
        let mut noise = vec![0f32; TILE * TILE];
        for (i, n) in noise.iter_mut().enumerate() {
            let (x, y) = ((i % TILE) as f64, (i / TILE) as f64);
            let c = sample_lattice(
                &coarse,
                FEATURES,
                x / (TILE / FEATURES) as f64,
                y / (TILE / FEATURES) as f64,
            );
            let f = sample_lattice(
                &fine,
                FEATURES * 4,
                x / (TILE / FEATURES / 4) as f64,
                y / (TILE / FEATURES / 4) as f64,
            );
            *n = (1.0 + amplitude * ((c - 0.5) * 1.6 + (f - 0.5) * 0.6)) as f32;
        }
        BakedTexture {
            kind,
            texels_per_m: (TILE / FEATURES) as f64 / scale_m,
            scale_m,
            inv_scale: 1.0 / scale_m,
            colour: [
                (reflectivity * tint[0]) as f32,
                (reflectivity * tint[1]) as f32,
                (reflectivity * tint[2]) as f32,
            ],
            noise,
        }
    }

    /// Albedo of channel `ch` at surface coordinates (`s`, `t`) metres.
    #[inline]
    fn albedo(&self, s: f64, t: f64, ch: usize) -> f32 {
        let n = bilinear_wrap(&self.noise, s * self.texels_per_m, t * self.texels_per_m);
        let pattern = match self.kind {
            TextureKind::Plain | TextureKind::Noise => 1.0,
            TextureKind::Stripes => {
                if floor_i64(s * self.inv_scale) & 1 == 0 {
                    1.15
                } else {
                    0.8
                }
            }
            TextureKind::Bricks => {
                let course_f = t * self.inv_scale;
                let course_i = floor_i64(course_f);
                let shift = if course_i & 1 == 0 { 0.0 } else { self.scale_m };
                let along = (s + shift) * 0.5 * self.inv_scale;
                let along_i = floor_i64(along);
                let (fs, ft) = (along - along_i as f64, course_f - course_i as f64);
                // Mortar joints: 8 % of a brick length, 15 % of a course height.
                if !(0.04..=0.96).contains(&fs) || !(0.075..=0.925).contains(&ft) {
                    0.55
                } else {
                    // Each brick a little different.
                    let h = mix64((along_i as u64) ^ ((course_i as u64) << 32));
                    0.85 + 0.3 * (h >> 40) as f32 / (1u64 << 24) as f32
                }
            }
        };
        self.colour[ch] * n * pattern
    }
}

/// A tileable lattice of `n * n` uniform values.
fn lattice(n: usize, seed: u64) -> Vec<f64> {
    let mut rng = Rng::new(seed);
    (0..n * n).map(|_| rng.uniform()).collect()
}

/// Smoothly interpolated value noise at lattice coordinates (`x`, `y`), wrapping at `n`.
fn sample_lattice(l: &[f64], n: usize, x: f64, y: f64) -> f64 {
    let (x0, y0) = (x.floor(), y.floor());
    let (fx, fy) = (x - x0, y - y0);
    let (sx, sy) = (fx * fx * (3.0 - 2.0 * fx), fy * fy * (3.0 - 2.0 * fy));
    let (i0, j0) = (x0 as usize % n, y0 as usize % n);
    let (i1, j1) = ((i0 + 1) % n, (j0 + 1) % n);
    let a = l[j0 * n + i0] * (1.0 - sx) + l[j0 * n + i1] * sx;
    let b = l[j1 * n + i0] * (1.0 - sx) + l[j1 * n + i1] * sx;
    a * (1.0 - sy) + b * sy
}

/// `x.floor()` as an integer: one conversion and a compare, where `f64::floor` is a libm call
/// on the baseline x86-64 target (no SSE4.1), and this runs several times per pixel.
#[inline(always)]
pub(crate) fn floor_i64(x: f64) -> i64 {
    let i = x as i64;
    i - i64::from((i as f64) > x)
}

/// Bilinear lookup in a `TILE * TILE` tile at texel coordinates (`x`, `y`), wrapping.
#[inline]
fn bilinear_wrap(tile: &[f32], x: f64, y: f64) -> f32 {
    let (x0, y0) = (floor_i64(x), floor_i64(y));
    let (fx, fy) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
    let mask = TILE as i64 - 1;
    let (i0, j0) = ((x0 & mask) as usize, (y0 & mask) as usize);
    let (i1, j1) = ((i0 + 1) & mask as usize, (j0 + 1) & mask as usize);
    let a = tile[j0 * TILE + i0] + (tile[j0 * TILE + i1] - tile[j0 * TILE + i0]) * fx;
    let b = tile[j1 * TILE + i0] + (tile[j1 * TILE + i1] - tile[j1 * TILE + i0]) * fx;
    a + (b - a) * fy
}

/// What a decal is.
#[derive(Debug, Clone, Copy, PartialEq)]
enum DecalKind {
    /// An ArUco marker: its dictionary id and the side of its black square, metres.
    Marker { id: u32, side_m: f64 },
    /// A poster: index into [`Appearance::posters`].
    Poster { art: usize },
}

/// A flat rectangle on one face of one wall segment, in that segment's coordinates.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Decal {
    kind: DecalKind,
    /// Centre, metres along the segment from its start.
    u_m: f64,
    /// Centre height, z in E, metres.
    z_m: f64,
    /// Half extents (along the wall, vertical), metres, paper included.
    half_w_m: f64,
    half_h_m: f64,
    /// +1 if the decal's "right" (as a viewer facing it sees it) runs along the segment
    /// direction, -1 if against it.
    right_sign: f64,
    /// The face it is on: its outward normal in the plan.
    normal: [f64; 2],
}

/// Baked poster artwork, RGB.
#[derive(Debug, Clone)]
struct PosterArt {
    width: usize,
    height: usize,
    rgb: Vec<Rgb>,
}

impl PosterArt {
    /// Seeded artwork: a paper background, coloured blocks and discs, and rows of dark
    /// "words". Every seed gives a different poster.
    fn bake(width_m: f64, tall_m: f64, seed: u64) -> PosterArt {
        let width = ((width_m * POSTER_TEXELS_PER_M) as usize).max(2);
        let height = ((tall_m * POSTER_TEXELS_PER_M) as usize).max(2);
        let mut rng = Rng::new(mix64(seed ^ 0x9057_E125));
        let colour = |rng: &mut Rng, lo: f64, hi: f64| -> Rgb {
            [0, 1, 2].map(|_| (lo + (hi - lo) * rng.uniform()) as f32)
        };
        let background = colour(&mut rng, 0.6, 0.95);
        let mut rgb = vec![background; width * height];
        let (w, h) = (width as f64, height as f64);
        for _ in 0..6 {
            let c = colour(&mut rng, 0.05, 0.9);
            let (x0, y0) = (rng.uniform() * w * 0.8, rng.uniform() * h * 0.8);
            let (bw, bh) = (
                w * (0.1 + 0.4 * rng.uniform()),
                h * (0.05 + 0.3 * rng.uniform()),
            );
            fill(
                &mut rgb,
                width,
                |x, y| x >= x0 && x < x0 + bw && y >= y0 && y < y0 + bh,
                c,
            );
        }
        for _ in 0..4 {
            let c = colour(&mut rng, 0.05, 0.9);
            let (cx, cy, r) = (
                rng.uniform() * w,
                rng.uniform() * h,
                w * (0.05 + 0.15 * rng.uniform()),
            );
            fill(
                &mut rgb,
                width,
                |x, y| (x - cx).powi(2) + (y - cy).powi(2) < r * r,
                c,
            );
        }
        // Text: rows of words of random length.
        let ink = colour(&mut rng, 0.02, 0.2);
        let line_h = h * 0.035;
        let mut y = h * 0.62;
        while y + line_h < h * 0.95 {
            let mut x = w * 0.08;
            while x < w * 0.9 {
                let len = w * (0.04 + 0.12 * rng.uniform());
                let (x0, x1, y0, y1) = (x, (x + len).min(w * 0.92), y, y + line_h * 0.7);
                fill(
                    &mut rgb,
                    width,
                    |px, py| px >= x0 && px < x1 && py >= y0 && py < y1,
                    ink,
                );
                x += len + w * 0.03;
            }
            y += line_h * 1.6;
        }
        PosterArt { width, height, rgb }
    }

    /// Colour at (`fx`, `fy`) in 0..1 across and down.
    #[inline]
    fn at(&self, fx: f64, fy: f64) -> Rgb {
        let x = ((fx * self.width as f64) as usize).min(self.width - 1);
        let y = ((fy * self.height as f64) as usize).min(self.height - 1);
        self.rgb[y * self.width + x]
    }
}

fn fill(rgb: &mut [Rgb], width: usize, inside: impl Fn(f64, f64) -> bool, c: Rgb) {
    for (i, px) in rgb.iter_mut().enumerate() {
        if inside((i % width) as f64 + 0.5, (i / width) as f64 + 0.5) {
            *px = c;
        }
    }
}

/// The look of a whole world, indexed like its [`RayCaster`]'s segments.
#[derive(Debug, Clone)]
pub struct Appearance {
    textures: Vec<BakedTexture>,
    /// Texture id -> index into `textures`.
    texture_ids: Vec<(u32, usize)>,
    floor: usize,
    ceiling: usize,
    /// Per segment: its wall's texture index and where it starts along the wall (so that
    /// texture runs on continuously around corners), metres.
    segment_texture: Vec<usize>,
    segment_u0: Vec<f64>,
    /// `decals[decal_start[s]..decal_start[s + 1]]` lie on segment s.
    decal_start: Vec<u32>,
    decals: Vec<Decal>,
    /// Per segment: the heights its decals span (empty range for none).
    decal_z_range: Vec<[f64; 2]>,
    posters: Vec<PosterArt>,
}

impl Appearance {
    /// Bakes the textures and places the decals of a (validated) `world`, indexed like
    /// `caster`'s segments. Markers and posters whose wall segment cannot be found (an
    /// unvalidated world) are left out.
    pub fn new(world: &World, caster: &RayCaster) -> Appearance {
        let mut textures = Vec::new();
        let mut texture_ids = Vec::new();
        for t in &world.textures {
            texture_ids.push((t.id, textures.len()));
            textures.push(BakedTexture::bake(
                t.kind,
                t.scale_m,
                t.reflectivity,
                t.tint,
                mix64(u64::from(t.id) ^ 0x7E47),
            ));
        }
        if textures.is_empty() {
            textures.push(BakedTexture::bake(
                TextureKind::Plain,
                1.0,
                0.5,
                [1.0; 3],
                0,
            ));
        }
        let index_of = |id: u32| {
            texture_ids
                .iter()
                .find(|(i, _)| *i == id)
                .map_or(0, |(_, k)| *k)
        };
        let segments = caster.segments();
        let mut segment_u0 = Vec::with_capacity(segments.len());
        let mut along = 0.0;
        let mut last_wall = u32::MAX;
        for s in segments {
            if s.wall != last_wall {
                along = 0.0;
                last_wall = s.wall;
            }
            segment_u0.push(along);
            along += s.e[0].hypot(s.e[1]);
        }
        let segment_texture = segments.iter().map(|s| index_of(s.texture)).collect();

        let mut placed: Vec<(usize, Decal)> = Vec::new();
        let mut posters = Vec::new();
        let mut place = |p: [f64; 2], normal: [f64; 2], z_m: f64, half: (f64, f64), kind| {
            if let Some((seg, u_m)) = segment_under(caster, p, normal) {
                let s = &segments[seg];
                let right = [-normal[1], normal[0]];
                let right_sign = (right[0] * s.e[0] + right[1] * s.e[1]).signum();
                placed.push((
                    seg,
                    Decal {
                        kind,
                        u_m,
                        z_m,
                        half_w_m: half.0,
                        half_h_m: half.1,
                        right_sign,
                        normal,
                    },
                ));
            }
        };
        for m in &world.markers {
            let half =
                m.side_m / 2.0 * (1.0 + 2.0 * MARKER_MARGIN_CELLS / aruco::MARKER_CELLS as f64);
            place(
                [m.x_m, m.y_m],
                m.normal,
                world.floor_z_m + m.height_m,
                (half, half),
                DecalKind::Marker {
                    id: m.id,
                    side_m: m.side_m,
                },
            );
        }
        for p in &world.posters {
            let art = posters.len();
            posters.push(PosterArt::bake(p.width_m, p.tall_m, p.seed));
            place(
                [p.x_m, p.y_m],
                p.normal,
                world.floor_z_m + p.height_m,
                (p.width_m / 2.0, p.tall_m / 2.0),
                DecalKind::Poster { art },
            );
        }
        placed.sort_by_key(|(seg, _)| *seg);
        let mut decal_start = vec![0u32; segments.len() + 1];
        for (seg, _) in &placed {
            decal_start[seg + 1] += 1;
        }
        for i in 0..segments.len() {
            decal_start[i + 1] += decal_start[i];
        }
        let mut decal_z_range = vec![[f64::INFINITY, f64::NEG_INFINITY]; segments.len()];
        for (seg, d) in &placed {
            let r = &mut decal_z_range[*seg];
            r[0] = r[0].min(d.z_m - d.half_h_m);
            r[1] = r[1].max(d.z_m + d.half_h_m);
        }
        Appearance {
            floor: index_of(world.floor_texture),
            ceiling: index_of(world.ceiling_texture),
            textures,
            texture_ids,
            segment_texture,
            segment_u0,
            decal_start,
            decals: placed.into_iter().map(|(_, d)| d).collect(),
            decal_z_range,
            posters,
        }
    }

    /// True if any decal is on segment `seg`.
    #[inline]
    pub fn has_decals(&self, seg: u32) -> bool {
        let s = seg as usize;
        self.decal_start[s] != self.decal_start[s + 1]
    }

    /// False when no decal of segment `seg` reaches height `z_m` (most wall pixels: one
    /// compare instead of a walk over the segment's decals).
    #[inline]
    pub fn may_have_decal(&self, seg: u32, z_m: f64) -> bool {
        let [lo, hi] = self.decal_z_range[seg as usize];
        z_m >= lo && z_m <= hi
    }

    /// Texture id lookup (for tests and tools).
    pub fn has_texture(&self, id: u32) -> bool {
        self.texture_ids.iter().any(|(i, _)| *i == id)
    }

    /// Albedo of channel `ch` on the floor at (`x`, `y`) in E.
    #[inline]
    pub fn floor(&self, x: f64, y: f64, ch: usize) -> f32 {
        self.textures[self.floor].albedo(x, y, ch)
    }

    /// Albedo of channel `ch` on the ceiling at (`x`, `y`) in E.
    #[inline]
    pub fn ceiling(&self, x: f64, y: f64, ch: usize) -> f32 {
        self.textures[self.ceiling].albedo(x, y, ch)
    }

    /// Albedo of channel `ch` on segment `seg` at `u_m` metres along it and height `z_m`,
    /// seen from the side `view_normal` points to, ignoring decals.
    #[inline]
    pub fn wall(&self, seg: u32, u_m: f64, z_m: f64, ch: usize) -> f32 {
        let s = seg as usize;
        self.textures[self.segment_texture[s]].albedo(self.segment_u0[s] + u_m, z_m, ch)
    }

    /// The decal on segment `seg` at (`u_m`, `z_m`) on the face whose outward normal is
    /// `face` (the side the ray comes from), if any: its albedo for channel `ch`.
    #[inline]
    pub fn decal(&self, seg: u32, u_m: f64, z_m: f64, face: [f64; 2], ch: usize) -> Option<f32> {
        let s = seg as usize;
        let range = self.decal_start[s] as usize..self.decal_start[s + 1] as usize;
        for d in &self.decals[range] {
            // Cheapest rejections first: most wall pixels are above or below every decal.
            let y = d.z_m - z_m;
            if y.abs() > d.half_h_m {
                continue;
            }
            let x = (u_m - d.u_m) * d.right_sign;
            if x.abs() > d.half_w_m || d.normal[0] * face[0] + d.normal[1] * face[1] <= 0.0 {
                continue;
            }
            return Some(match d.kind {
                DecalKind::Marker { id, side_m } => marker_albedo(id, side_m, x, y),
                DecalKind::Poster { art } => {
                    let fx = (x + d.half_w_m) / (2.0 * d.half_w_m);
                    let fy = (y + d.half_h_m) / (2.0 * d.half_h_m);
                    self.posters[art].at(fx, fy)[ch]
                }
            });
        }
        None
    }
}

/// Albedo of a marker (black square of side `side_m` on white paper) at (`x`, `y`) metres
/// right of and below its centre.
#[inline]
fn marker_albedo(id: u32, side_m: f64, x: f64, y: f64) -> f32 {
    let half = side_m / 2.0;
    if x.abs() >= half || y.abs() >= half {
        return PAPER_WHITE;
    }
    let cells = aruco::MARKER_CELLS as f64;
    let col = (((x + half) / side_m) * cells) as usize;
    let row = (((y + half) / side_m) * cells) as usize;
    match aruco::is_black(
        id,
        row.min(aruco::MARKER_CELLS - 1),
        col.min(aruco::MARKER_CELLS - 1),
    ) {
        Some(false) => PAPER_WHITE,
        _ => MARKER_BLACK,
    }
}

/// The segment a decal centred at `p` facing `normal` lies on, and how far along it.
fn segment_under(caster: &RayCaster, p: [f64; 2], normal: [f64; 2]) -> Option<(usize, f64)> {
    let mut best: Option<(f64, usize, f64)> = None;
    for (i, s) in caster.segments().iter().enumerate() {
        let ee = s.e[0] * s.e[0] + s.e[1] * s.e[1];
        let t = (((p[0] - s.a[0]) * s.e[0] + (p[1] - s.a[1]) * s.e[1]) / ee).clamp(0.0, 1.0);
        let d = (p[0] - s.a[0] - t * s.e[0]).hypot(p[1] - s.a[1] - t * s.e[1]);
        let along_normal = (s.normal[0] * normal[0] + s.normal[1] * normal[1]).abs();
        if along_normal > 0.99 && best.is_none_or(|(bd, ..)| d < bd) {
            best = Some((d, i, t * ee.sqrt()));
        }
    }
    best.filter(|(d, ..)| *d < 0.02).map(|(_, i, u)| (i, u))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_marker_and_poster_of_the_default_world_is_placed() {
        let w = World::thesis_hallway();
        let c = RayCaster::new(&w);
        let a = Appearance::new(&w, &c);
        assert_eq!(a.decals.len(), w.markers.len() + w.posters.len());
        // Marker 1's centre seen from the corridor is inside its black square; the border
        // cell row 0 is black.
        let m = &w.markers[0];
        let (seg, u) = segment_under(&c, [m.x_m, m.y_m], m.normal).expect("on a wall");
        let top_left_cell = a
            .decal(
                seg as u32,
                u - 0.0,
                m.height_m + m.side_m / 2.0 - 0.001,
                m.normal,
                0,
            )
            .expect("decal");
        assert_eq!(top_left_cell, MARKER_BLACK);
        // From behind the wall there is no decal.
        let behind = [-m.normal[0], -m.normal[1]];
        assert!(a.decal(seg as u32, u, m.height_m, behind, 0).is_none());
    }

    #[test]
    fn posters_differ_by_seed() {
        let a = PosterArt::bake(0.6, 0.84, 1);
        let b = PosterArt::bake(0.6, 0.84, 2);
        let differ = a.rgb.iter().zip(&b.rgb).filter(|(x, y)| x != y).count();
        assert!(differ > a.rgb.len() / 4, "{differ}");
    }

    #[test]
    fn textures_are_tileable_and_near_their_reflectivity() {
        let t = BakedTexture::bake(TextureKind::Noise, 0.5, 0.5, [1.0; 3], 3);
        let period = TILE as f64 / t.texels_per_m;
        let (a, b) = (
            t.albedo(0.123, 0.456, 1),
            t.albedo(0.123 + period, 0.456 - period, 1),
        );
        assert!((a - b).abs() < 1e-4);
        let mean: f32 = (0..1000)
            .map(|i| t.albedo(i as f64 * 0.37, i as f64 * 0.11, 1))
            .sum::<f32>()
            / 1000.0;
        assert!((mean - 0.5).abs() < 0.08, "{mean}");
    }
}
