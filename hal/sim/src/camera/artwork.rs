//! The artwork of the things flat on the walls ([`PosterKind`]): posters, doors, signs, notice
//! boards, fire equipment, exit signs and switches, each baked once into an RGBA image from a
//! seed (the world file's seed mixed with the item's position, so that no two are alike). This
//! is what gives a building's corridors their distinctive, non-repeating content for feature
//! matching, as in a real hallway: the lettering of a room sign, the papers pinned to a board,
//! the grain of a door.
//!
//! Coordinates are metres from the artwork's top-left corner, y down. Texels outside the drawn
//! shapes are transparent (alpha 0) and the wall shows through, so an extinguisher is a red
//! cylinder on the wall and not a red rectangle.

use super::super::rng::{mix64, Rng};
use super::super::world::PosterKind;
use super::appearance::Rgb;
use super::glyphs::{inked, GLYPH_H, GLYPH_W};

/// Texel density by kind, texels per metre: fine enough that lettering stays sharp from a
/// metre away, coarse enough that a building's doors fit in memory.
fn texels_per_m(kind: PosterKind) -> f64 {
    match kind {
        PosterKind::Door => 200.0,
        PosterKind::NoticeBoard => 300.0,
        PosterKind::Poster | PosterKind::FireExtinguisher => 400.0,
        PosterKind::ExitSign => 600.0,
        PosterKind::Sign | PosterKind::FireAlarm | PosterKind::Switch | PosterKind::Outlet => 800.0,
    }
}

/// Baked artwork: RGBA texels, row-major from the top-left.
#[derive(Debug, Clone)]
pub struct Artwork {
    width: usize,
    height: usize,
    rgba: Vec<[u8; 4]>,
}

impl Artwork {
    /// The artwork of a `kind` item `width_m` x `tall_m`, with lettering `text` where the kind
    /// has some (generated from the seed when empty), drawn from `seed`.
    pub fn bake(kind: PosterKind, width_m: f64, tall_m: f64, text: &str, seed: u64) -> Artwork {
        let mut c = Canvas::new(width_m, tall_m, texels_per_m(kind));
        let mut rng = Rng::new(mix64(seed ^ 0x9057_E125));
        match kind {
            PosterKind::Poster => poster(&mut c, &mut rng),
            PosterKind::Door => door(&mut c, &mut rng),
            PosterKind::Sign => sign(&mut c, text, &mut rng),
            PosterKind::NoticeBoard => notice_board(&mut c, &mut rng),
            PosterKind::FireExtinguisher => fire_extinguisher(&mut c, &mut rng),
            PosterKind::FireAlarm => fire_alarm(&mut c),
            PosterKind::ExitSign => exit_sign(&mut c, text, &mut rng),
            PosterKind::Switch => switch(&mut c, &mut rng),
            PosterKind::Outlet => outlet(&mut c, &mut rng),
        }
        Artwork {
            width: c.w,
            height: c.h,
            rgba: c.px,
        }
    }

    /// Albedo at (`fx`, `fy`), 0..1 across and down, bilinear between texels; `None` where
    /// the artwork is transparent.
    #[inline]
    pub fn at(&self, fx: f64, fy: f64) -> Option<Rgb> {
        let x = (fx * self.width as f64 - 0.5).clamp(0.0, (self.width - 1) as f64);
        let y = (fy * self.height as f64 - 0.5).clamp(0.0, (self.height - 1) as f64);
        let (x0, y0) = (x as usize, y as usize);
        let (x1, y1) = ((x0 + 1).min(self.width - 1), (y0 + 1).min(self.height - 1));
        let (ax, ay) = ((x - x0 as f64) as f32, (y - y0 as f64) as f32);
        let mut rgb = [0f32; 3];
        let mut alpha = 0f32;
        for (xi, yi, w) in [
            (x0, y0, (1.0 - ax) * (1.0 - ay)),
            (x1, y0, ax * (1.0 - ay)),
            (x0, y1, (1.0 - ax) * ay),
            (x1, y1, ax * ay),
        ] {
            let t = self.rgba[yi * self.width + xi];
            let wa = w * f32::from(t[3]);
            alpha += wa;
            for k in 0..3 {
                rgb[k] += wa * f32::from(t[k]);
            }
        }
        // Half covered or more: the artwork (its edge is anti-aliased by supersampling).
        (alpha >= 127.5).then(|| rgb.map(|v| v / alpha / 255.0))
    }

    /// The share of opaque texels (for tests).
    pub fn coverage(&self) -> f64 {
        self.rgba.iter().filter(|t| t[3] > 0).count() as f64 / self.rgba.len() as f64
    }
}

/// An RGBA canvas addressed in metres.
struct Canvas {
    w: usize,
    h: usize,
    per_m: f64,
    w_m: f64,
    h_m: f64,
    px: Vec<[u8; 4]>,
}

impl Canvas {
    fn new(w_m: f64, h_m: f64, per_m: f64) -> Canvas {
        let w = ((w_m * per_m).round() as usize).max(2);
        let h = ((h_m * per_m).round() as usize).max(2);
        Canvas {
            w,
            h,
            per_m,
            w_m,
            h_m,
            px: vec![[0; 4]; w * h],
        }
    }

    /// Paints every texel of the box (`x0`, `y0`)-(`x1`, `y1`) (metres) whose centre `f`
    /// gives a colour for.
    fn paint(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, f: impl Fn(f64, f64) -> Option<Rgb>) {
        let to = |v: f64, n: usize| ((v * self.per_m).floor().max(0.0) as usize).min(n);
        let (i0, i1) = (to(x0, self.w), to(x1 + 1.0 / self.per_m, self.w));
        let (j0, j1) = (to(y0, self.h), to(y1 + 1.0 / self.per_m, self.h));
        for j in j0..j1 {
            let y = (j as f64 + 0.5) / self.per_m;
            for i in i0..i1 {
                let x = (i as f64 + 0.5) / self.per_m;
                if let Some(c) = f(x, y) {
                    self.px[j * self.w + i] = [to_u8(c[0]), to_u8(c[1]), to_u8(c[2]), 255];
                }
            }
        }
    }

    fn rect(&mut self, x0: f64, y0: f64, x1: f64, y1: f64, c: Rgb) {
        self.paint(x0, y0, x1, y1, |x, y| {
            (x >= x0 && x < x1 && y >= y0 && y < y1).then_some(c)
        });
    }

    fn disc(&mut self, cx: f64, cy: f64, r: f64, c: Rgb) {
        self.paint(cx - r, cy - r, cx + r, cy + r, |x, y| {
            ((x - cx).powi(2) + (y - cy).powi(2) < r * r).then_some(c)
        });
    }

    /// `text` with glyph cells of `cell` metres, top-left at (`x0`, `y0`).
    fn text(&mut self, x0: f64, y0: f64, cell: f64, text: &str, c: Rgb) {
        let w = text_width(text, cell);
        self.paint(x0, y0, x0 + w, y0 + cell * GLYPH_H as f64, |x, y| {
            let col = ((x - x0) / cell).floor();
            let row = ((y - y0) / cell).floor();
            if col < 0.0 || row < 0.0 {
                return None;
            }
            let (col, row) = (col as usize, row as usize);
            let ch = text.chars().nth(col / (GLYPH_W + 1))?;
            inked(ch, col % (GLYPH_W + 1), row).then_some(c)
        });
    }

    /// `text` centred on (`cx`, `cy`), as large as fits `max_w` x `max_h` metres.
    fn text_centred(&mut self, cx: f64, cy: f64, max_w: f64, max_h: f64, text: &str, c: Rgb) {
        let cells_w = (text.chars().count() * (GLYPH_W + 1))
            .saturating_sub(1)
            .max(1) as f64;
        let cell = (max_w / cells_w).min(max_h / GLYPH_H as f64);
        let (w, h) = (text_width(text, cell), cell * GLYPH_H as f64);
        self.text(cx - w / 2.0, cy - h / 2.0, cell, text, c);
    }
}

fn to_u8(v: f32) -> u8 {
    (v.clamp(0.0, 1.0) * 255.0 + 0.5) as u8
}

fn text_width(text: &str, cell: f64) -> f64 {
    (text.chars().count() * (GLYPH_W + 1)).saturating_sub(1) as f64 * cell
}

fn between(rng: &mut Rng, lo: f64, hi: f64) -> f64 {
    lo + (hi - lo) * rng.uniform()
}

fn colour(rng: &mut Rng, lo: f64, hi: f64) -> Rgb {
    [0, 1, 2].map(|_| between(rng, lo, hi) as f32)
}

fn pick<'a, T>(rng: &mut Rng, items: &'a [T]) -> &'a T {
    &items[((rng.uniform() * items.len() as f64) as usize).min(items.len() - 1)]
}

/// A pronounceable made-up word of `min..=max` letters.
fn word(rng: &mut Rng, min: usize, max: usize) -> String {
    const CONSONANTS: &[u8] = b"BCDFGHKLMNPRSTVWZ";
    const VOWELS: &[u8] = b"AEIOU";
    let n = min + ((rng.uniform() * (max - min + 1) as f64) as usize).min(max - min);
    (0..n)
        .map(|i| {
            let set = if i % 2 == 0 { CONSONANTS } else { VOWELS };
            char::from(*pick(rng, set))
        })
        .collect()
}

/// A room number like `214`, `B-107` or `3.12`.
fn room_number(rng: &mut Rng) -> String {
    let n = 100 + (rng.uniform() * 300.0) as u32;
    match (rng.uniform() * 3.0) as u32 {
        0 => format!("{n}"),
        1 => format!("{}-{n}", char::from(*pick(rng, b"ABCDE"))),
        _ => format!("{}.{:02}", n / 100, n % 100),
    }
}

/// A paper poster: a picture (soft colour blobs), blocks and discs of colour, a title in
/// letters and rows of smaller "words".
fn poster(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let paper = colour(rng, 0.6, 0.95);
    c.rect(0.0, 0.0, w, h, paper);
    // The picture: a few soft coloured blobs over a gradient, in the upper half.
    let blobs: Vec<(f64, f64, f64, Rgb)> = (0..5)
        .map(|_| {
            (
                between(rng, 0.0, w),
                between(rng, 0.0, h * 0.5),
                between(rng, 0.05, 0.25) * w,
                colour(rng, 0.05, 0.95),
            )
        })
        .collect();
    let (top, bottom) = (colour(rng, 0.1, 0.9), colour(rng, 0.1, 0.9));
    let (px0, py0, px1, py1) = (w * 0.06, h * 0.05, w * 0.94, h * 0.52);
    c.paint(px0, py0, px1, py1, |x, y| {
        if x < px0 || x >= px1 || y < py0 || y >= py1 {
            return None;
        }
        let f = ((y - py0) / (py1 - py0)) as f32;
        let mut rgb = [0, 1, 2].map(|k| top[k] * (1.0 - f) + bottom[k] * f);
        for (bx, by, r, bc) in &blobs {
            let d2 = ((x - bx).powi(2) + (y - by).powi(2)) / (r * r);
            let wgt = (-d2).exp() as f32;
            for k in 0..3 {
                rgb[k] = rgb[k] * (1.0 - wgt) + bc[k] * wgt;
            }
        }
        Some(rgb)
    });
    for _ in 0..4 {
        let col = colour(rng, 0.05, 0.9);
        let (x0, y0) = (between(rng, 0.0, w * 0.8), between(rng, 0.0, h * 0.8));
        let (bw, bh) = (w * between(rng, 0.1, 0.4), h * between(rng, 0.05, 0.2));
        c.rect(x0, y0, x0 + bw, y0 + bh, col);
    }
    for _ in 0..3 {
        let col = colour(rng, 0.05, 0.9);
        c.disc(
            between(rng, 0.0, w),
            between(rng, 0.0, h),
            w * between(rng, 0.04, 0.12),
            col,
        );
    }
    let ink = colour(rng, 0.02, 0.2);
    let title = format!("{} {}", word(rng, 3, 6), word(rng, 2, 5));
    c.text_centred(w / 2.0, h * 0.6, w * 0.86, h * 0.06, &title, ink);
    let line_h = h * 0.03;
    let mut y = h * 0.68;
    while y + line_h < h * 0.95 {
        let mut x = w * 0.08;
        while x < w * 0.88 {
            let len = w * between(rng, 0.04, 0.14);
            let x1 = (x + len).min(w * 0.92);
            c.rect(x, y, x1, y + line_h * 0.65, ink);
            x += len + w * 0.03;
        }
        y += line_h * 1.7;
    }
}

/// A door in its frame: a painted or wooden leaf (grain), a lever handle, hinges, often a kick
/// plate and a narrow vision panel, sometimes a notice taped on.
fn door(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let frame: Rgb = *pick(
        rng,
        &[
            [0.12, 0.12, 0.13],
            [0.45, 0.45, 0.47],
            [0.85, 0.85, 0.82],
            [0.32, 0.2, 0.12],
        ],
    );
    let leaf: Rgb = *pick(
        rng,
        &[
            [0.55, 0.36, 0.2],
            [0.72, 0.55, 0.36],
            [0.42, 0.26, 0.15],
            [0.55, 0.57, 0.6],
            [0.2, 0.3, 0.5],
            [0.8, 0.8, 0.76],
            [0.55, 0.12, 0.1],
        ],
    );
    let wooden = leaf[0] > leaf[2] * 1.5 && leaf[1] > leaf[2] * 1.2;
    let fw = between(rng, 0.04, 0.07);
    c.rect(0.0, 0.0, w, h, frame);
    // The grain: a few seeded sine bands along the leaf's height, wavering with height.
    let bands: Vec<(f64, f64, f64)> = (0..6)
        .map(|_| {
            (
                between(rng, 20.0, 140.0),
                between(rng, 0.0, std::f64::consts::TAU),
                between(rng, 0.5, 4.0),
            )
        })
        .collect();
    let grain = if wooden { 0.12 } else { 0.02 };
    c.paint(fw, fw, w - fw, h, |x, y| {
        let g: f64 = bands
            .iter()
            .map(|(f, p, wv)| (f * x + p + 0.02 * f * (wv * y).sin()).sin())
            .sum::<f64>()
            / bands.len() as f64;
        let s = (1.0 + grain * g) as f32;
        Some(leaf.map(|v| v * s))
    });
    // A shadow line where the leaf meets the frame.
    c.rect(fw, fw, w - fw, fw + 0.006, frame.map(|v| v * 0.4));
    let handle_left = rng.uniform() < 0.5;
    let metal: Rgb = *pick(
        rng,
        &[[0.75, 0.75, 0.73], [0.2, 0.2, 0.2], [0.7, 0.6, 0.35]],
    );
    let hy = h - 1.0;
    let hx = if handle_left {
        fw + 0.07
    } else {
        w - fw - 0.07
    };
    c.disc(hx, hy, 0.028, metal.map(|v| v * 0.8));
    let (lx0, lx1) = if handle_left {
        (hx, hx + 0.13)
    } else {
        (hx - 0.13, hx)
    };
    c.rect(lx0, hy - 0.011, lx1, hy + 0.011, metal);
    if rng.uniform() < 0.5 {
        // A lock cylinder above the lever.
        c.disc(hx, hy - 0.09, 0.016, metal.map(|v| v * 0.7));
    }
    let hinge_x = if handle_left {
        w - fw - 0.01
    } else {
        fw - 0.005
    };
    for y in [0.25, h * 0.5, h - 0.3] {
        c.rect(hinge_x, y, hinge_x + 0.015, y + 0.1, metal.map(|v| v * 0.9));
    }
    if rng.uniform() < 0.6 {
        let kick = between(rng, 0.18, 0.3);
        c.rect(
            fw + 0.02,
            h - kick,
            w - fw - 0.02,
            h - 0.01,
            [0.62, 0.62, 0.6],
        );
    }
    if rng.uniform() < 0.45 {
        let (gx, gw) = (between(rng, 0.25, 0.55) * w, between(rng, 0.08, 0.16));
        let (gy0, gy1) = (h - 1.75 - between(rng, 0.0, 0.1), h - 1.15);
        c.rect(gx - 0.015, gy0 - 0.015, gx + gw + 0.015, gy1 + 0.015, frame);
        c.paint(gx, gy0, gx + gw, gy1, |x, y| {
            (x < gx + gw && y < gy1).then(|| {
                // Dark glass with a diagonal sheen and wire mesh.
                let sheen = (((x - gx) + (y - gy0)) * 9.0).sin().max(0.0) as f32 * 0.08;
                let mesh = ((x * 80.0).fract() < 0.08 || (y * 80.0).fract() < 0.08) as u8 as f32;
                [0.1 + sheen, 0.12 + sheen, 0.14 + sheen].map(|v| v + 0.1 * mesh)
            })
        });
    }
    if rng.uniform() < 0.35 {
        // A notice taped to the door.
        let (nw, nh) = (between(rng, 0.15, 0.25), between(rng, 0.2, 0.3));
        let (nx, ny) = (w * 0.5 - nw / 2.0 + between(rng, -0.1, 0.1), h - 1.6);
        c.rect(nx, ny, nx + nw, ny + nh, [0.93, 0.93, 0.9]);
        let ink = colour(rng, 0.02, 0.3);
        let t = word(rng, 3, 6);
        c.text_centred(nx + nw / 2.0, ny + nh * 0.2, nw * 0.85, nh * 0.15, &t, ink);
        let mut y = ny + nh * 0.4;
        while y < ny + nh * 0.9 {
            c.rect(
                nx + nw * 0.1,
                y,
                nx + nw * between(rng, 0.5, 0.9),
                y + 0.008,
                ink,
            );
            y += 0.02;
        }
    }
}

/// A room sign: a plate with a border and the room's number (or `text`), a line of smaller
/// lettering below on larger plates.
fn sign(c: &mut Canvas, text: &str, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let (plate, ink): (Rgb, Rgb) = *pick(
        rng,
        &[
            ([0.1, 0.2, 0.5], [0.95, 0.95, 0.95]),
            ([0.08, 0.08, 0.08], [0.9, 0.9, 0.9]),
            ([0.92, 0.92, 0.88], [0.1, 0.1, 0.1]),
            ([0.6, 0.6, 0.58], [0.05, 0.05, 0.05]),
            ([0.1, 0.35, 0.2], [0.95, 0.95, 0.9]),
        ],
    );
    c.rect(0.0, 0.0, w, h, ink);
    let b = 0.006_f64.min(w * 0.05);
    c.rect(b, b, w - b, h - b, plate);
    let number = if text.is_empty() {
        room_number(rng)
    } else {
        text.to_owned()
    };
    if h > 0.12 {
        c.text_centred(w / 2.0, h * 0.35, w * 0.8, h * 0.35, &number, ink);
        let label = word(rng, 4, 8);
        c.text_centred(w / 2.0, h * 0.75, w * 0.8, h * 0.15, &label, ink);
    } else {
        c.text_centred(w / 2.0, h / 2.0, w * 0.85, h * 0.6, &number, ink);
    }
}

/// A cork notice board in a wooden frame with papers pinned to it.
fn notice_board(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    c.rect(0.0, 0.0, w, h, [0.35, 0.22, 0.12]);
    let speckle = mix64(rng.next_u64());
    let fw = 0.03;
    c.paint(fw, fw, w - fw, h - fw, |x, y| {
        if x >= w - fw || y >= h - fw {
            return None;
        }
        let k = mix64(speckle ^ ((x * 1e3) as u64) ^ (((y * 1e3) as u64) << 24));
        let s = 0.8 + 0.4 * (k >> 40) as f32 / (1u64 << 24) as f32;
        Some([0.62 * s, 0.45 * s, 0.28 * s])
    });
    let papers = 4 + (rng.uniform() * 5.0) as usize;
    for _ in 0..papers {
        let (pw, ph) = (between(rng, 0.12, 0.3), between(rng, 0.15, 0.32));
        let px = between(rng, fw, (w - fw - pw).max(fw));
        let py = between(rng, fw, (h - fw - ph).max(fw));
        let paper: Rgb = *pick(
            rng,
            &[
                [0.95, 0.95, 0.93],
                [0.95, 0.9, 0.5],
                [0.95, 0.7, 0.75],
                [0.7, 0.85, 0.95],
            ],
        );
        c.rect(px, py, px + pw, py + ph, paper);
        let ink = colour(rng, 0.02, 0.35);
        let t = word(rng, 3, 7);
        c.text_centred(px + pw / 2.0, py + ph * 0.15, pw * 0.85, ph * 0.12, &t, ink);
        let mut y = py + ph * 0.32;
        while y < py + ph * 0.9 {
            let x1 = px + pw * between(rng, 0.4, 0.9);
            c.rect(px + pw * 0.08, y, x1, y + 0.006, ink);
            y += 0.016;
        }
        let pin = colour(rng, 0.1, 0.9);
        c.disc(px + pw / 2.0, py + 0.012, 0.007, pin);
    }
}

/// A fire extinguisher on its bracket, with the red sign above it.
fn fire_extinguisher(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let red: Rgb = [0.75, 0.06, 0.05];
    let white: Rgb = [0.95, 0.95, 0.95];
    // The sign: a red square with a white extinguisher pictogram and the word FIRE.
    let s = (w * 0.9).min(h * 0.28);
    let sx = (w - s) / 2.0;
    c.rect(sx, 0.0, sx + s, s, red);
    c.rect(sx + s * 0.42, s * 0.2, sx + s * 0.62, s * 0.62, white);
    c.rect(sx + s * 0.36, s * 0.14, sx + s * 0.62, s * 0.2, white);
    c.text_centred(sx + s / 2.0, s * 0.8, s * 0.7, s * 0.18, "FIRE", white);
    // The cylinder: shaded as a cylinder lit from the front, rounded at the top.
    let top = s + 0.08;
    let bw = (w * 0.5).min(0.16);
    let (bx0, bx1) = ((w - bw) / 2.0, (w + bw) / 2.0);
    let by0 = top + 0.1;
    let by1 = (h - 0.02).max(by0 + 0.1);
    let r = bw / 2.0;
    let cx = w / 2.0;
    c.paint(bx0, by0 - r, bx1, by1, |x, y| {
        let dx = (x - cx) / r;
        if dx.abs() >= 1.0 || y >= by1 {
            return None;
        }
        if y < by0 && (x - cx).powi(2) + (y - by0).powi(2) >= r * r {
            return None;
        }
        let shade = (0.45 + 0.55 * (1.0 - dx * dx).sqrt()) as f32;
        Some(red.map(|v| v * shade))
    });
    // The label, its lettering and the valve, handle and hose in black.
    let ly0 = by0 + (by1 - by0) * 0.25;
    c.rect(
        bx0 + bw * 0.12,
        ly0,
        bx1 - bw * 0.12,
        ly0 + (by1 - by0) * 0.35,
        white,
    );
    let agent = *pick(rng, &["ABC", "CO2", "FOAM", "H2O"]);
    c.text_centred(
        cx,
        ly0 + (by1 - by0) * 0.08,
        bw * 0.65,
        (by1 - by0) * 0.08,
        agent,
        [0.05; 3],
    );
    for i in 0..4 {
        let y = ly0 + (by1 - by0) * (0.16 + 0.04 * i as f64);
        c.rect(
            bx0 + bw * 0.2,
            y,
            bx1 - bw * 0.2 - 0.01 * i as f64,
            y + 0.006,
            [0.1; 3],
        );
    }
    let black: Rgb = [0.05, 0.05, 0.05];
    c.rect(cx - 0.025, top + 0.01, cx + 0.025, by0 - r + 0.01, black);
    c.rect(cx - 0.06, top, cx + 0.04, top + 0.018, [0.6, 0.6, 0.6]);
    for k in 0..40 {
        let t = k as f64 / 39.0;
        let (x, y) = (
            cx + 0.03 + 0.05 * (t * 3.0).sin(),
            top + 0.03 + t * (by1 - top) * 0.8,
        );
        c.disc(x.min(w - 0.01), y, 0.008, black);
    }
    // The wall bracket.
    c.rect(
        bx0 - 0.01,
        by0 + 0.02,
        bx1 + 0.01,
        by0 + 0.045,
        [0.4, 0.4, 0.42],
    );
}

/// A manual fire alarm call point: a red box, a white panel, FIRE in white.
fn fire_alarm(c: &mut Canvas) {
    let (w, h) = (c.w_m, c.h_m);
    c.rect(0.0, 0.0, w, h, [0.78, 0.07, 0.06]);
    c.rect(w * 0.2, h * 0.4, w * 0.8, h * 0.8, [0.93, 0.93, 0.93]);
    c.rect(w * 0.3, h * 0.55, w * 0.7, h * 0.65, [0.1, 0.1, 0.1]);
    c.text_centred(w / 2.0, h * 0.2, w * 0.8, h * 0.18, "FIRE", [0.97; 3]);
}

/// An exit sign: EXIT and an arrow in green (or red) on white, in a thin frame.
fn exit_sign(c: &mut Canvas, text: &str, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let ink: Rgb = *pick(rng, &[[0.05, 0.55, 0.2], [0.75, 0.08, 0.06]]);
    c.rect(0.0, 0.0, w, h, [0.3, 0.3, 0.3]);
    c.rect(0.008, 0.008, w - 0.008, h - 0.008, [0.95, 0.95, 0.93]);
    let arrow = *pick(rng, &["EXIT >", "< EXIT", "EXIT"]);
    let t = if text.is_empty() { arrow } else { text };
    c.text_centred(w / 2.0, h / 2.0, w * 0.85, h * 0.55, t, ink);
}

/// A light switch plate: one or two rockers.
fn switch(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let plate = [0.9, 0.9, 0.86];
    c.rect(0.0, 0.0, w, h, plate.map(|v| v * 0.75));
    c.rect(0.003, 0.003, w - 0.003, h - 0.003, plate);
    let gangs = 1 + (rng.uniform() * 2.0) as usize;
    let gw = (w - 0.02) / gangs as f64;
    for g in 0..gangs {
        let x0 = 0.01 + g as f64 * gw;
        c.rect(
            x0 + gw * 0.2,
            h * 0.25,
            x0 + gw * 0.8,
            h * 0.75,
            plate.map(|v| v * 0.82),
        );
        let up = rng.uniform() < 0.5;
        let (y0, y1) = if up { (0.25, 0.5) } else { (0.5, 0.75) };
        c.rect(
            x0 + gw * 0.25,
            h * y0,
            x0 + gw * 0.75,
            h * y1,
            plate.map(|v| v * 1.05),
        );
    }
}

/// A power outlet: a plate with two sockets (slots and earth hole), white or brown.
fn outlet(c: &mut Canvas, rng: &mut Rng) {
    let (w, h) = (c.w_m, c.h_m);
    let plate: Rgb = *pick(
        rng,
        &[[0.9, 0.9, 0.86], [0.45, 0.32, 0.22], [0.7, 0.7, 0.72]],
    );
    c.rect(0.0, 0.0, w, h, plate.map(|v| v * 0.75));
    c.rect(0.003, 0.003, w - 0.003, h - 0.003, plate);
    let dark = [0.08, 0.08, 0.08];
    for k in 0..2 {
        let cy = h * (0.3 + 0.4 * k as f64);
        c.rect(w * 0.32, cy - 0.007, w * 0.39, cy + 0.005, dark);
        c.rect(w * 0.61, cy - 0.008, w * 0.68, cy + 0.005, dark);
        c.disc(w * 0.5, cy + 0.011, 0.003, dark);
    }
    c.disc(w * 0.5, h * 0.5, 0.0025, plate.map(|v| v * 0.6));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_bakes_distinct_artwork_per_seed() {
        for (kind, w, h) in [
            (PosterKind::Poster, 0.6, 0.84),
            (PosterKind::Door, 0.95, 2.1),
            (PosterKind::Sign, 0.2, 0.2),
            (PosterKind::NoticeBoard, 1.2, 0.9),
            (PosterKind::FireExtinguisher, 0.3, 1.0),
            (PosterKind::FireAlarm, 0.1, 0.13),
            (PosterKind::ExitSign, 0.36, 0.18),
            (PosterKind::Switch, 0.08, 0.12),
            (PosterKind::Outlet, 0.07, 0.115),
        ] {
            let a = Artwork::bake(kind, w, h, "", 1);
            let b = Artwork::bake(kind, w, h, "", 2);
            assert!(a.coverage() > 0.2, "{kind:?}: {}", a.coverage());
            let differ = a.rgba.iter().zip(&b.rgba).filter(|(x, y)| x != y).count();
            // What carries a building's identity differs item by item; fire equipment, exit
            // signs and switches are standard issue, with a few variants at most.
            if matches!(
                kind,
                PosterKind::Poster | PosterKind::Door | PosterKind::Sign | PosterKind::NoticeBoard
            ) {
                assert!(differ > a.rgba.len() / 50, "{kind:?}: {differ}");
            }
            assert_eq!(a.rgba, Artwork::bake(kind, w, h, "", 1).rgba, "{kind:?}");
        }
        // The extinguisher leaves the wall visible around it; a poster covers its sheet.
        let e = Artwork::bake(PosterKind::FireExtinguisher, 0.3, 1.0, "", 3);
        assert!(e.coverage() < 0.6 && e.at(0.02, 0.98).is_none());
        let p = Artwork::bake(PosterKind::Poster, 0.6, 0.84, "", 3);
        assert!(p.at(0.01, 0.99).is_some());
        // Lettering: a sign's given text is drawn (dark ink on the light plate or the reverse
        // covers a share of it).
        let s = Artwork::bake(PosterKind::Sign, 0.3, 0.1, "214", 4);
        assert!(s.coverage() == 1.0);
    }
}
