//! What the camera sees on a surface: albedo (0..1, per colour channel; light fixtures more)
//! at a point of a wall, the floor or the ceiling, including the decals on the walls (ArUco
//! markers, and the posters, doors, signs and fire equipment of [`super::artwork`]).
//!
//! Procedural textures are *baked* once into small tileable images (value noise, 256 x 256)
//! and looked up bilinearly, because evaluating noise per pixel would cost more than the rest
//! of the renderer. Two independent tiles at an irrational ratio of scales are mixed, because
//! one tile alone repeats every few metres and repeated patterns are exactly what makes
//! indoor localization fail. Stripes, bricks, floor tiles (grout, per-tile shade, accent
//! tiles, stains) and ceiling panels (grid, lights, vents, stains, sprinklers) are cheap
//! closed forms over that noise, with a hash per tile so that no stretch of floor or ceiling
//! is a copy of another. Markers are evaluated exactly from their cell grid
//! ([`super::super::aruco`]) because their corners are ground truth.

use super::super::aruco;
use super::super::raycast::RayCaster;
use super::super::rng::{mix64, Rng};
use super::super::world::{Texture, TextureKind, World};
use super::artwork::Artwork;

/// Side of a baked noise tile, texels (a power of two: wrapping is a mask).
const TILE: usize = 256;
/// Noise features per tile side: a feature (`scale_m`) is `TILE / FEATURES` texels.
const FEATURES: usize = 16;
/// White paper around a marker's black square, in marker cells per side (the quiet zone a
/// detector needs to find the square's outer edge).
pub const MARKER_MARGIN_CELLS: f64 = 2.0;
/// Length of the stretches of a wall segment whose decals are listed together, metres.
const DECAL_BUCKET_M: f64 = 0.25;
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
    /// Stripe width, brick course height or tile side, metres.
    scale_m: f64,
    /// Its reciprocal (a multiply per pixel instead of a divide).
    inv_scale: f64,
    /// Mean albedo times tint, per channel.
    colour: Rgb,
    /// Multiplicative noise around 1.0, `TILE * TILE`.
    noise: Vec<f32>,
    /// A second, independent noise tile, looked up at [`DETAIL_RATIO`] of the first's scale
    /// with its axes swapped: the sum of the two never repeats within a building, where one
    /// tile alone repeats every `FEATURES` features (4.8 m of carpet).
    detail: Vec<f32>,
    /// Per-texture hash seed of the tile and panel patterns.
    seed: u64,
    /// Baseboard height on walls, metres (0 = none).
    baseboard_m: f64,
}

/// Scale of the detail tile relative to the noise tile: the golden ratio's inverse, as far
/// from any ratio of small integers as a number can be.
const DETAIL_RATIO: f64 = 0.618_034;
/// Grout joint of floor tiles, share of the tile side.
const GROUT: f64 = 0.025;
/// Width of a suspended ceiling's metal grid, metres.
const CEILING_GRID_M: f64 = 0.024;
/// Baseboard colour (a dark rubber cove base) and its lighter top lip, albedo.
const BASEBOARD: Rgb = [0.1, 0.095, 0.09];
const BASEBOARD_LIP: Rgb = [0.17, 0.165, 0.16];

/// A hash's top 24 bits as a uniform 0..1.
#[inline]
fn unit(h: u64) -> f32 {
    (h >> 40) as f32 / (1u64 << 24) as f32
}

impl BakedTexture {
    fn bake(texture: &Texture, seed: u64) -> Self {
        let (kind, scale_m) = (texture.kind, texture.scale_m);
        // Two octaves of value noise on a wrapping lattice: features at scale_m, detail at a
        // quarter of it. Plain surfaces keep a faint grain (real paint is never flat, and a
        // perfectly flat image region would give the JPEG encoder an unrealistically easy
        // time). Tiles and panels carry their own pattern; the noise is their speckle.
        let amplitude = match kind {
            TextureKind::Plain => 0.04,
            TextureKind::Noise => 0.35,
            TextureKind::Stripes | TextureKind::Bricks => 0.12,
            TextureKind::Tiles | TextureKind::CeilingTiles => 0.15,
        };
        // The noise of tiles and panels is a speckle much finer than the tile.
        let feature_m = match kind {
            TextureKind::Tiles | TextureKind::CeilingTiles => scale_m / 8.0,
            _ => scale_m,
        };
        let tile = |seed: u64| {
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
            noise
        };
        let t = texture.tint;
        let r = texture.reflectivity;
        BakedTexture {
            kind,
            texels_per_m: (TILE / FEATURES) as f64 / feature_m,
            scale_m,
            inv_scale: 1.0 / scale_m,
            colour: [(r * t[0]) as f32, (r * t[1]) as f32, (r * t[2]) as f32],
            noise: tile(seed),
            detail: tile(mix64(seed ^ 0xDE7A11)),
            seed: mix64(seed ^ 0x7113),
            baseboard_m: texture.baseboard_m,
        }
    }

    /// Albedo of channel `ch` at surface coordinates (`s`, `t`) metres, `above_floor_m` above
    /// the floor (walls; the floor and ceiling pass infinity).
    #[inline]
    fn albedo(&self, s: f64, t: f64, above_floor_m: f64, ch: usize) -> f32 {
        self.albedo_rgb(s, t, above_floor_m)[ch]
    }

    /// Albedo per channel at surface coordinates (`s`, `t`) metres, `above_floor_m` above the
    /// floor.
    #[inline]
    fn albedo_rgb(&self, s: f64, t: f64, above_floor_m: f64) -> Rgb {
        if above_floor_m < self.baseboard_m {
            return if above_floor_m > self.baseboard_m - 0.012 {
                BASEBOARD_LIP
            } else {
                BASEBOARD
            };
        }
        let k = self.texels_per_m;
        let n1 = bilinear_wrap(&self.noise, s * k, t * k);
        let n2 = bilinear_wrap(
            &self.detail,
            t * k * DETAIL_RATIO + 37.1,
            s * k * DETAIL_RATIO + 11.3,
        );
        // The mix of two has 0.7 of one tile's contrast: restore it.
        let n = 1.0 + 1.4 * (0.55 * (n1 - 1.0) + 0.45 * (n2 - 1.0));
        let c = self.colour;
        match self.kind {
            TextureKind::Plain | TextureKind::Noise if above_floor_m.is_finite() => {
                let m = self.wall_mark(s, above_floor_m);
                [0, 1, 2].map(|k| c[k] * n * m[k])
            }
            TextureKind::Plain | TextureKind::Noise => c.map(|v| v * n),
            TextureKind::Stripes => {
                let p = if floor_i64(s * self.inv_scale) & 1 == 0 {
                    1.15
                } else {
                    0.8
                };
                c.map(|v| v * n * p)
            }
            TextureKind::Bricks => {
                let course_f = t * self.inv_scale;
                let course_i = floor_i64(course_f);
                let shift = if course_i & 1 == 0 { 0.0 } else { self.scale_m };
                let along = (s + shift) * 0.5 * self.inv_scale;
                let along_i = floor_i64(along);
                let (fs, ft) = (along - along_i as f64, course_f - course_i as f64);
                // Mortar joints: 8 % of a brick length, 15 % of a course height.
                let p = if !(0.04..=0.96).contains(&fs) || !(0.075..=0.925).contains(&ft) {
                    0.55
                } else {
                    // Each brick a little different.
                    let h = mix64((along_i as u64) ^ ((course_i as u64) << 32));
                    0.85 + 0.3 * unit(h)
                };
                c.map(|v| v * n * p)
            }
            TextureKind::Tiles => self.floor_tile(s, t, n),
            TextureKind::CeilingTiles => self.ceiling_panel(s, t, n),
        }
    }

    /// What a painted wall carries besides paint, in about one cell in five of a 0.35 m grid
    /// (seeded per cell, so no two stretches of wall are alike): scuffs low on the wall, nail
    /// and screw holes, filled and repainted patches, the residue of tape. A multiplier per
    /// channel on the paint (1 = none).
    #[inline]
    fn wall_mark(&self, s: f64, above_floor_m: f64) -> Rgb {
        const CELL_M: f64 = 0.35;
        let (fs, ft) = (s / CELL_M, above_floor_m / CELL_M);
        let (ci, cj) = (floor_i64(fs), floor_i64(ft));
        let h = mix64((ci as u64) ^ ((cj as u64) << 32) ^ self.seed ^ 0x5C0F_F000);
        if unit(h) > 0.2 {
            return [1.0; 3];
        }
        // Metres from the cell's corner, and the mark's centre in the cell.
        let (u, v) = ((fs - ci as f64) * CELL_M, (ft - cj as f64) * CELL_M);
        let h2 = mix64(h);
        let (mx, my) = (
            CELL_M * (0.25 + 0.5 * f64::from(unit(h2))),
            CELL_M * (0.25 + 0.5 * f64::from(unit(h2 << 24))),
        );
        let (du, dv) = (u - mx, v - my);
        let size = 0.5 + f64::from(unit(mix64(h2)));
        match (unit(h2 << 12) * 4.0) as u32 {
            // A scuff: a soft grey-brown streak, low on the wall where trolleys and feet hit.
            0 if above_floor_m < 1.1 => {
                let (a, b) = (0.12 * size, 0.012 * size);
                let q = (du / a).powi(2) + (dv / b).powi(2);
                let d = (0.35 * (1.0 - q).max(0.0)) as f32;
                [1.0 - d, 1.0 - d * 1.05, 1.0 - d * 1.15]
            }
            // A nail or screw hole with the filler around it.
            1 => {
                let r = (du * du + dv * dv).sqrt();
                if r < 0.0025 * size {
                    [0.35; 3]
                } else if r < 0.009 * size {
                    [1.07; 3]
                } else {
                    [1.0; 3]
                }
            }
            // A filled and repainted patch, a shade lighter than the wall around it.
            2 => {
                let (a, b) = (0.06 * size, 0.04 * size);
                if du.abs() < a && dv.abs() < b {
                    [1.06, 1.06, 1.05]
                } else {
                    [1.0; 3]
                }
            }
            // Tape residue: a small greyish rectangle.
            _ => {
                if du.abs() < 0.018 * size && dv.abs() < 0.01 * size {
                    [0.88, 0.87, 0.84]
                } else {
                    [1.0; 3]
                }
            }
        }
    }

    /// A floor tile: grout joints, each tile's own shade, a few accent tiles, and stains
    /// (soft blots seeded per tile, over the joints into the next tiles).
    #[inline]
    fn floor_tile(&self, s: f64, t: f64, n: f32) -> Rgb {
        let c = self.colour;
        let (fs, ft) = (s * self.inv_scale, t * self.inv_scale);
        let (is, it) = (floor_i64(fs), floor_i64(ft));
        let (u, v) = (fs - is as f64, ft - it as f64);
        let base = if u < GROUT || v < GROUT {
            let grey = (c[0] + c[1] + c[2]) / 3.0 * 0.6;
            [grey * 1.05, grey, grey * 0.92].map(|g| g * n)
        } else {
            let h = mix64((is as u64) ^ ((it as u64) << 32) ^ self.seed);
            let shade = 0.88 + 0.24 * unit(h);
            let accent = unit(mix64(h)) < 0.07;
            let tint = if accent { [0.55, 0.62, 0.75] } else { [1.0; 3] };
            [0, 1, 2].map(|k| c[k] * tint[k] * shade * n)
        };
        // A stain: a soft blot on one tile in twenty, reaching over the grout around it.
        let near = |i: i64, j: i64| {
            let h = mix64((i as u64) ^ ((j as u64) << 32) ^ self.seed ^ 0x57A1);
            (unit(h) < 0.05).then(|| {
                let (cx, cy) = (unit(mix64(h)), unit(mix64(h ^ 1)));
                (
                    i as f64 + f64::from(cx),
                    j as f64 + f64::from(cy),
                    0.3 + 0.5 * f64::from(unit(h << 24)),
                )
            })
        };
        // The stain of this tile or of the neighbour whose blot reaches over the joint.
        let (ni, nj) = (
            if u < 0.5 { is - 1 } else { is + 1 },
            if v < 0.5 { it - 1 } else { it + 1 },
        );
        let mut stain = 0.0f64;
        for (i, j) in [(is, it), (ni, it), (is, nj)] {
            if let Some((cx, cy, r)) = near(i, j) {
                let d2 = ((fs - cx).powi(2) + (ft - cy).powi(2)) / (r * r);
                stain = stain.max(1.0 - d2);
            }
        }
        if stain > 0.0 {
            let k = stain.min(0.6) as f32;
            let d = [0.35, 0.42, 0.5].map(|x| 1.0 - x * k);
            [0, 1, 2].map(|c| base[c] * d[c])
        } else {
            base
        }
    }

    /// A ceiling panel in its grid: most are fissured acoustic tiles; seeded ones are light
    /// fixtures (brighter than white: they saturate), vents, water stains or sprinkler heads.
    #[inline]
    fn ceiling_panel(&self, s: f64, t: f64, n: f32) -> Rgb {
        let c = self.colour;
        let (fs, ft) = (s * self.inv_scale, t * self.inv_scale);
        let (is, it) = (floor_i64(fs), floor_i64(ft));
        let (u, v) = (fs - is as f64, ft - it as f64);
        let g = CEILING_GRID_M * self.inv_scale;
        if u < g || v < g {
            return [0.9, 0.9, 0.88];
        }
        // The panel's edge sits a little below the grid: a shadow line.
        let edge = if u < g * 1.6 || v < g * 1.6 {
            0.78
        } else {
            1.0
        };
        let h = mix64((is as u64) ^ ((it as u64) << 32) ^ self.seed);
        let k = unit(h);
        let (cu, cv) = (u - 0.5 - g / 2.0, v - 0.5 - g / 2.0);
        if k < 0.12 {
            let ring = cu.abs().max(cv.abs());
            if ring > 0.42 {
                return [0.93, 0.93, 0.92].map(|x| x * edge);
            }
            // A prismatic diffuser: bright, with a fine cell pattern.
            let cell = ((u * 48.0) as i64 + (v * 48.0) as i64) & 1;
            let l = if cell == 0 { 1.55 } else { 1.75 };
            return [l, l, l * 0.97];
        }
        if k < 0.15 {
            let ring = cu.abs().max(cv.abs());
            if ring < 0.4 {
                let band = (ring * 22.0) as i64;
                let l = if band & 1 == 1 { 0.45 } else { 0.9 };
                return [l, l, l];
            }
        } else if k < 0.2 {
            // A water stain: a brownish blot with a darker rim, anywhere on the panel.
            let h2 = mix64(h);
            let (sx, sy) = (
                0.2 + 0.6 * f64::from(unit(h2)),
                0.2 + 0.6 * f64::from(unit(mix64(h2))),
            );
            let r = 0.12 + 0.25 * f64::from(unit(h2 << 20));
            let d = ((u - sx).powi(2) + (v - sy).powi(2)).sqrt() / r;
            if d < 1.0 {
                let rim = if d > 0.85 { 0.8 } else { 0.92 };
                return [0, 1, 2].map(|k| c[k] * n * rim * [0.95, 0.82, 0.6][k]);
            }
        } else if k < 0.24 {
            let d = (cu * cu + cv * cv).sqrt() * self.scale_m;
            if d < 0.018 {
                return [0.25, 0.25, 0.27];
            }
            if d < 0.03 {
                return [0.8, 0.8, 0.82];
            }
        }
        c.map(|x| x * n * edge)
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
#[inline(always)]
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
    /// An item's artwork (poster, door, sign, ...): index into [`Appearance::artworks`].
    Art { art: usize },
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
    /// Per segment: its first bucket and how many it has ([`DECAL_BUCKET_M`] each along it).
    segment_buckets: Vec<(u32, u32)>,
    /// `bucket_items[bucket_start[b]..bucket_start[b + 1]]`: the decals (indices into
    /// `decals`) that reach over bucket b, so a wall pixel looks at one or two decals and not
    /// at every door and sign of a long wall.
    bucket_start: Vec<u32>,
    bucket_items: Vec<u32>,
    artworks: Vec<Artwork>,
    floor_z_m: f64,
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
            textures.push(BakedTexture::bake(t, mix64(u64::from(t.id) ^ 0x7E47)));
        }
        if textures.is_empty() {
            textures.push(BakedTexture::bake(
                &Texture {
                    id: 0,
                    name: String::new(),
                    kind: TextureKind::Plain,
                    scale_m: 1.0,
                    reflectivity: 0.5,
                    tint: [1.0; 3],
                    baseboard_m: 0.0,
                },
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
        let mut artworks = Vec::new();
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
            let art = artworks.len();
            // The file's seed and the item's place: two items with one seed still differ.
            let place_hash = mix64(
                p.x_m.to_bits()
                    ^ p.y_m.to_bits().rotate_left(21)
                    ^ p.height_m.to_bits().rotate_left(42),
            );
            artworks.push(Artwork::bake(
                p.kind,
                p.width_m,
                p.tall_m,
                &p.text,
                mix64(p.seed) ^ place_hash,
            ));
            place(
                [p.x_m, p.y_m],
                p.normal,
                world.floor_z_m + p.height_m,
                (p.width_m / 2.0, p.tall_m / 2.0),
                DecalKind::Art { art },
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
        // The decals over each stretch of DECAL_BUCKET_M along each segment.
        let mut segment_buckets = Vec::with_capacity(segments.len());
        let mut lists: Vec<Vec<u32>> = Vec::new();
        for (seg, s) in segments.iter().enumerate() {
            let len = s.e[0].hypot(s.e[1]);
            let n = (len / DECAL_BUCKET_M).ceil().max(1.0) as usize;
            segment_buckets.push((lists.len() as u32, n as u32));
            let first = lists.len();
            lists.resize(first + n, Vec::new());
            let range = decal_start[seg] as usize..decal_start[seg + 1] as usize;
            for i in range {
                let d = &placed[i].1;
                let lo = ((d.u_m - d.half_w_m) / DECAL_BUCKET_M).floor().max(0.0) as usize;
                let hi =
                    (((d.u_m + d.half_w_m) / DECAL_BUCKET_M).floor().max(0.0) as usize).min(n - 1);
                for b in lo.min(n - 1)..=hi {
                    lists[first + b].push(i as u32);
                }
            }
        }
        let mut bucket_start = Vec::with_capacity(lists.len() + 1);
        let mut bucket_items = Vec::new();
        for l in &lists {
            bucket_start.push(bucket_items.len() as u32);
            bucket_items.extend_from_slice(l);
        }
        bucket_start.push(bucket_items.len() as u32);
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
            segment_buckets,
            bucket_start,
            bucket_items,
            artworks,
            floor_z_m: world.floor_z_m,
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
        self.textures[self.floor].albedo(x, y, f64::INFINITY, ch)
    }

    /// Albedo of channel `ch` on the ceiling at (`x`, `y`) in E.
    #[inline]
    pub fn ceiling(&self, x: f64, y: f64, ch: usize) -> f32 {
        self.textures[self.ceiling].albedo(x, y, f64::INFINITY, ch)
    }

    /// Albedo per channel on the floor at (`x`, `y`) in E.
    #[inline]
    pub fn floor_rgb(&self, x: f64, y: f64) -> Rgb {
        self.textures[self.floor].albedo_rgb(x, y, f64::INFINITY)
    }

    /// Albedo per channel on the ceiling at (`x`, `y`) in E.
    #[inline]
    pub fn ceiling_rgb(&self, x: f64, y: f64) -> Rgb {
        self.textures[self.ceiling].albedo_rgb(x, y, f64::INFINITY)
    }

    /// Albedo of channel `ch` on segment `seg` at `u_m` metres along it and height `z_m`,
    /// ignoring decals.
    #[inline]
    pub fn wall(&self, seg: u32, u_m: f64, z_m: f64, ch: usize) -> f32 {
        let s = seg as usize;
        self.textures[self.segment_texture[s]].albedo(
            self.segment_u0[s] + u_m,
            z_m,
            z_m - self.floor_z_m,
            ch,
        )
    }

    /// Albedo per channel on segment `seg` at `u_m` metres along it and height `z_m`,
    /// ignoring decals.
    #[inline]
    pub fn wall_rgb(&self, seg: u32, u_m: f64, z_m: f64) -> Rgb {
        let s = seg as usize;
        self.textures[self.segment_texture[s]].albedo_rgb(
            self.segment_u0[s] + u_m,
            z_m,
            z_m - self.floor_z_m,
        )
    }

    /// The decal on segment `seg` at (`u_m`, `z_m`) on the face whose outward normal is
    /// `face` (the side the ray comes from), if any (and not transparent there): its albedo
    /// for channel `ch`.
    #[inline]
    pub fn decal(&self, seg: u32, u_m: f64, z_m: f64, face: [f64; 2], ch: usize) -> Option<f32> {
        self.decal_hit(seg, u_m, z_m, face).map(|h| h.rgb[ch])
    }

    /// The decal on segment `seg` at (`u_m`, `z_m`) on the face whose outward normal is
    /// `face`, if any (and not transparent there): its albedo per channel.
    #[inline]
    pub fn decal_rgb(&self, seg: u32, u_m: f64, z_m: f64, face: [f64; 2]) -> Option<Rgb> {
        self.decal_hit(seg, u_m, z_m, face).map(|h| h.rgb)
    }

    /// The decal on segment `seg` at (`u_m`, `z_m`) on the face whose outward normal is
    /// `face`, if any (and not transparent there), and whether it is a marker.
    #[inline]
    pub fn decal_hit(&self, seg: u32, u_m: f64, z_m: f64, face: [f64; 2]) -> Option<DecalHit> {
        let (first, n) = *self.segment_buckets.get(seg as usize)?;
        let b = (first + ((u_m / DECAL_BUCKET_M).max(0.0) as u32).min(n.max(1) - 1)) as usize;
        let items =
            &self.bucket_items[self.bucket_start[b] as usize..self.bucket_start[b + 1] as usize];
        for &i in items {
            let d = &self.decals[i as usize];
            // Cheapest rejections first: most wall pixels are above or below every decal.
            let y = d.z_m - z_m;
            if y.abs() > d.half_h_m {
                continue;
            }
            let x = (u_m - d.u_m) * d.right_sign;
            if x.abs() > d.half_w_m || d.normal[0] * face[0] + d.normal[1] * face[1] <= 0.0 {
                continue;
            }
            match d.kind {
                DecalKind::Marker { id, side_m } => {
                    return Some(DecalHit {
                        rgb: [marker_albedo(id, side_m, x, y); 3],
                        marker: true,
                    })
                }
                DecalKind::Art { art } => {
                    let fx = (x + d.half_w_m) / (2.0 * d.half_w_m);
                    let fy = (y + d.half_h_m) / (2.0 * d.half_h_m);
                    if let Some(rgb) = self.artworks[art].at(fx, fy) {
                        return Some(DecalHit { rgb, marker: false });
                    }
                }
            }
        }
        None
    }
}

/// What a wall point's decal looks like.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct DecalHit {
    /// Albedo per channel.
    pub rgb: Rgb,
    /// True on a marker (its paper included): edges that are ground truth, which renderers
    /// supersample; artwork is filtered already (bilinear).
    pub marker: bool,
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
    fn textures_do_not_repeat_and_stay_near_their_reflectivity() {
        let texture = Texture {
            id: 0,
            name: String::new(),
            kind: TextureKind::Noise,
            scale_m: 0.5,
            reflectivity: 0.5,
            tint: [1.0; 3],
            baseboard_m: 0.0,
        };
        let t = BakedTexture::bake(&texture, 3);
        // One tile's period does not repeat the texture (the detail tile breaks it).
        let period = TILE as f64 / t.texels_per_m;
        let albedo = |s: f64, u: f64| t.albedo(s, u, f64::INFINITY, 1);
        let differ = (0..200)
            .filter(|i| {
                let (s, u) = (0.37 * *i as f64, 0.11 * *i as f64);
                (albedo(s, u) - albedo(s + period, u - period)).abs() > 0.01
            })
            .count();
        assert!(
            differ > 100,
            "{differ} of 200 points differ one tile period away"
        );
        let mean: f32 = (0..1000)
            .map(|i| albedo(i as f64 * 0.37, i as f64 * 0.11))
            .sum::<f32>()
            / 1000.0;
        assert!((mean - 0.5).abs() < 0.08, "{mean}");
    }
}
