//! Ray casting against the world: the LIDAR simulator's hot path (1.33 M rays per simulated
//! second, and the simulator is meant to run at ten times real time or more).
//!
//! **Why a uniform 2D grid over wall segments, hand-written, and not a BVH or a crate.** The
//! world is 2.5-dimensional: walls are vertical, so whether a ray meets a wall is decided
//! entirely in the floor plan, and floor and ceiling are two planes solved in closed form. A
//! 2D grid walked by a DDA (Amanatides and Woo) visits cells in the order the ray crosses them,
//! so the walk stops at the first cell that contains a hit: in a 2 m corridor most beams end
//! one or two cells from the sensor, and even a beam down a 40 m corridor visits ~20 cells of a
//! few segments each. There is no stack, no recursion and no allocation per ray, and the cell
//! lists are one contiguous array (CSR), so the walk is cache- and branch-friendly. A BVH would
//! pay a traversal stack and box tests at every level for the same few segments, and a general
//! 3D ray tracing crate would test triangles where one 2D crossing suffices. Floor plans have
//! roughly uniform wall density, which is exactly the case a uniform grid handles best.

use super::world::World;

/// Default grid cell size, metres: about a corridor width, so that a cell holds a few wall
/// segments and a beam crossing a corridor visits one or two cells (measured on the thesis
/// hallway: 2 to 4 m cells are equally fast, 1 m cells 9 % and 0.5 m cells 17 % slower).
pub const DEFAULT_CELL_M: f64 = 2.0;

/// What a ray hit.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Surface {
    /// A wall segment (index into [`RayCaster::segment`]).
    Wall {
        /// Segment index.
        segment: u32,
    },
    /// The floor plane.
    Floor,
    /// The ceiling plane.
    Ceiling,
}

/// The first surface along a ray.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Hit {
    /// Distance along the (unit) ray direction, metres.
    pub t_m: f64,
    /// Unit normal of the surface hit, facing the ray's origin, in E.
    pub normal: [f64; 3],
    /// Which surface.
    pub surface: Surface,
    /// Texture id of the surface.
    pub texture: u32,
}

/// One wall segment, with what the intersection test needs precomputed.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Segment {
    /// Start (x, y), metres.
    pub a: [f64; 2],
    /// End minus start, metres.
    pub e: [f64; 2],
    /// Unit normal (left of a -> b).
    pub normal: [f64; 2],
    /// Top of the wall, z in E, metres.
    pub top_z_m: f64,
    /// Index of the wall in [`World::walls`].
    pub wall: u32,
    /// Texture id.
    pub texture: u32,
}

/// The world's surfaces with a uniform 2D grid over the wall segments.
#[derive(Debug, Clone)]
pub struct RayCaster {
    segments: Vec<Segment>,
    floor_z_m: f64,
    ceiling_z_m: f64,
    floor_texture: u32,
    ceiling_texture: u32,
    origin: [f64; 2],
    cell_m: f64,
    inv_cell: f64,
    nx: usize,
    ny: usize,
    /// `cell_items[cell_start[c]..cell_start[c + 1]]` are the segments overlapping cell c.
    cell_start: Vec<u32>,
    cell_items: Vec<u32>,
}

impl RayCaster {
    /// Builds the index of a (validated) world with [`DEFAULT_CELL_M`] cells.
    pub fn new(world: &World) -> RayCaster {
        RayCaster::with_cell_size(world, DEFAULT_CELL_M)
    }

    /// Builds the index with cells of `cell_m` metres.
    pub fn with_cell_size(world: &World, cell_m: f64) -> RayCaster {
        let mut segments = Vec::new();
        for (w, wall) in world.walls.iter().enumerate() {
            let top_z_m = world.wall_top_z_m(wall);
            for (a, b) in wall.segments() {
                let e = [b[0] - a[0], b[1] - a[1]];
                let len = (e[0] * e[0] + e[1] * e[1]).sqrt().max(1e-12);
                segments.push(Segment {
                    a,
                    e,
                    normal: [-e[1] / len, e[0] / len],
                    top_z_m,
                    wall: w as u32,
                    texture: wall.texture,
                });
            }
        }
        let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
        for s in &segments {
            for p in [s.a, [s.a[0] + s.e[0], s.a[1] + s.e[1]]] {
                for k in 0..2 {
                    lo[k] = lo[k].min(p[k]);
                    hi[k] = hi[k].max(p[k]);
                }
            }
        }
        if segments.is_empty() {
            (lo, hi) = ([0.0; 2], [0.0; 2]);
        }
        let cell_m = if cell_m.is_finite() && cell_m > 0.0 {
            cell_m
        } else {
            DEFAULT_CELL_M
        };
        // One cell of margin on every side, so that segments on the boundary are inside.
        let origin = [lo[0] - cell_m, lo[1] - cell_m];
        let nx = (((hi[0] - origin[0]) / cell_m).ceil() as usize + 1).max(1);
        let ny = (((hi[1] - origin[1]) / cell_m).ceil() as usize + 1).max(1);
        let mut lists: Vec<Vec<u32>> = vec![Vec::new(); nx * ny];
        for (i, s) in segments.iter().enumerate() {
            // Conservative: every cell of the segment's bounding box that the segment's line
            // passes within half a cell diagonal of (cheap, exact enough for axis-aligned and
            // diagonal walls alike).
            let b = [s.a[0] + s.e[0], s.a[1] + s.e[1]];
            let cx0 = ((s.a[0].min(b[0]) - origin[0]) / cell_m).floor() as usize;
            let cx1 = ((s.a[0].max(b[0]) - origin[0]) / cell_m).floor() as usize;
            let cy0 = ((s.a[1].min(b[1]) - origin[1]) / cell_m).floor() as usize;
            let cy1 = ((s.a[1].max(b[1]) - origin[1]) / cell_m).floor() as usize;
            let half_diag = cell_m * std::f64::consts::FRAC_1_SQRT_2 + 1e-9;
            for cy in cy0..=cy1.min(ny - 1) {
                for cx in cx0..=cx1.min(nx - 1) {
                    let centre = [
                        origin[0] + (cx as f64 + 0.5) * cell_m,
                        origin[1] + (cy as f64 + 0.5) * cell_m,
                    ];
                    let d = (centre[0] - s.a[0]) * s.normal[0] + (centre[1] - s.a[1]) * s.normal[1];
                    if d.abs() <= half_diag {
                        lists[cy * nx + cx].push(i as u32);
                    }
                }
            }
        }
        let mut cell_start = Vec::with_capacity(nx * ny + 1);
        let mut cell_items = Vec::new();
        for list in &lists {
            cell_start.push(cell_items.len() as u32);
            cell_items.extend_from_slice(list);
        }
        cell_start.push(cell_items.len() as u32);
        RayCaster {
            segments,
            floor_z_m: world.floor_z_m,
            ceiling_z_m: world.ceiling_z_m,
            floor_texture: world.floor_texture,
            ceiling_texture: world.ceiling_texture,
            origin,
            cell_m,
            inv_cell: 1.0 / cell_m,
            nx,
            ny,
            cell_start,
            cell_items,
        }
    }

    /// The wall segment with index `i` (from [`Surface::Wall`]).
    pub fn segment(&self, i: u32) -> Option<&Segment> {
        self.segments.get(i as usize)
    }

    /// All wall segments.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }

    /// Distance from a point to the nearest surface (walls within their height, floor,
    /// ceiling), metres: how far a measured point is from the world. Brute force; for tests
    /// and tools, not the hot path.
    pub fn distance_to_surface_m(&self, p: [f64; 3]) -> f64 {
        let mut best = (p[2] - self.floor_z_m)
            .abs()
            .min((self.ceiling_z_m - p[2]).abs());
        for s in &self.segments {
            let ee = s.e[0] * s.e[0] + s.e[1] * s.e[1];
            let u = (((p[0] - s.a[0]) * s.e[0] + (p[1] - s.a[1]) * s.e[1]) / ee).clamp(0.0, 1.0);
            let dx = p[0] - (s.a[0] + u * s.e[0]);
            let dy = p[1] - (s.a[1] + u * s.e[1]);
            let dz = (p[2] - s.top_z_m).max(0.0) + (self.floor_z_m - p[2]).max(0.0);
            best = best.min((dx * dx + dy * dy + dz * dz).sqrt());
        }
        best
    }

    /// The first surface along the ray `origin + t * dir` (`dir` a unit vector) with
    /// `0 < t <= t_max_m`, or `None` (open space, or beyond `t_max_m`).
    #[inline]
    pub fn cast(&self, origin: [f64; 3], dir: [f64; 3], t_max_m: f64) -> Option<Hit> {
        // The planes first: they bound the horizontal walk.
        let mut best_t = t_max_m;
        let mut best = None;
        if dir[2] < -1e-12 {
            let t = (self.floor_z_m - origin[2]) / dir[2];
            if t > 0.0 && t <= best_t {
                best_t = t;
                best = Some(Hit {
                    t_m: t,
                    normal: [0.0, 0.0, 1.0],
                    surface: Surface::Floor,
                    texture: self.floor_texture,
                });
            }
        } else if dir[2] > 1e-12 {
            let t = (self.ceiling_z_m - origin[2]) / dir[2];
            if t > 0.0 && t <= best_t {
                best_t = t;
                best = Some(Hit {
                    t_m: t,
                    normal: [0.0, 0.0, -1.0],
                    surface: Surface::Ceiling,
                    texture: self.ceiling_texture,
                });
            }
        }
        let (dx, dy) = (dir[0], dir[1]);
        if dx * dx + dy * dy < 1e-18 {
            return best;
        }
        let (floor_z_m, oz, dz) = (self.floor_z_m, origin[2], dir[2]);
        let Some((best_t, best_seg)) =
            self.walk([origin[0], origin[1]], [dx, dy], best_t, |s, t| {
                let z = oz + t * dz;
                z <= s.top_z_m && z >= floor_z_m
            })
        else {
            return best;
        };
        let s = &self.segments[best_seg as usize];
        // Face the normal towards the ray's origin.
        let facing = if s.normal[0] * dx + s.normal[1] * dy > 0.0 {
            -1.0
        } else {
            1.0
        };
        Some(Hit {
            t_m: best_t,
            normal: [facing * s.normal[0], facing * s.normal[1], 0.0],
            surface: Surface::Wall { segment: best_seg },
            texture: s.texture,
        })
    }

    /// The first wall segment the plan-view ray `origin + t * dir` crosses with
    /// `0 < t < t_max_m`, whatever the walls' heights, and its `t` (in units of `dir`, which
    /// need not be a unit vector): the camera renderer's coarse visibility pass.
    #[inline]
    pub fn first_segment_2d(
        &self,
        origin: [f64; 2],
        dir: [f64; 2],
        t_max_m: f64,
    ) -> Option<(u32, f64)> {
        if dir[0] * dir[0] + dir[1] * dir[1] < 1e-18 {
            return None;
        }
        self.walk(origin, dir, t_max_m, |_, _| true)
            .map(|(t, seg)| (seg, t))
    }

    /// The grid walk shared by [`RayCaster::cast`] and [`RayCaster::first_segment_2d`]: the
    /// nearest crossing with `t < best_t` that `accept(segment, t)` allows, as `(t, segment)`.
    #[inline(always)]
    fn walk(
        &self,
        origin: [f64; 2],
        dir: [f64; 2],
        mut best_t: f64,
        accept: impl Fn(&Segment, f64) -> bool,
    ) -> Option<(f64, u32)> {
        let (dx, dy) = (dir[0], dir[1]);
        // One reciprocal per axis serves the clip, the steps and the first boundaries.
        let inv_dx = if dx != 0.0 { 1.0 / dx } else { f64::INFINITY };
        let inv_dy = if dy != 0.0 { 1.0 / dy } else { f64::INFINITY };
        let box_hi = [
            self.origin[0] + self.nx as f64 * self.cell_m,
            self.origin[1] + self.ny as f64 * self.cell_m,
        ];
        let inside = origin[0] >= self.origin[0]
            && origin[0] < box_hi[0]
            && origin[1] >= self.origin[1]
            && origin[1] < box_hi[1];
        // The sensor is inside the building: the clip to the grid box is only for rays
        // from outside it.
        let mut t_enter = 0.0f64;
        if !inside {
            let mut t_leave = best_t;
            for (o, d, inv, lo, hi) in [
                (origin[0], dx, inv_dx, self.origin[0], box_hi[0]),
                (origin[1], dy, inv_dy, self.origin[1], box_hi[1]),
            ] {
                if d == 0.0 {
                    if o < lo || o >= hi {
                        return None;
                    }
                } else {
                    let (t0, t1) = ((lo - o) * inv, (hi - o) * inv);
                    t_enter = t_enter.max(t0.min(t1));
                    t_leave = t_leave.min(t0.max(t1));
                }
            }
            if t_enter > t_leave {
                return None;
            }
        }
        let px = origin[0] + t_enter * dx;
        let py = origin[1] + t_enter * dy;
        let fx = (px - self.origin[0]) * self.inv_cell;
        let fy = (py - self.origin[1]) * self.inv_cell;
        // Truncation is floor here: negative values clamp to cell 0 either way (and a float to
        // integer cast is one instruction, floor() a libm call without SSE4.1).
        let mut cx = (fx.max(0.0) as usize).min(self.nx - 1);
        let mut cy = (fy.max(0.0) as usize).min(self.ny - 1);
        let step_x: isize = if dx > 0.0 { 1 } else { -1 };
        let step_y: isize = if dy > 0.0 { 1 } else { -1 };
        let t_delta_x = self.cell_m * inv_dx.abs();
        let t_delta_y = self.cell_m * inv_dy.abs();
        let next_x = self.origin[0] + (cx as f64 + if dx > 0.0 { 1.0 } else { 0.0 }) * self.cell_m;
        let next_y = self.origin[1] + (cy as f64 + if dy > 0.0 { 1.0 } else { 0.0 }) * self.cell_m;
        let mut t_max_x = if dx != 0.0 {
            (next_x - origin[0]) * inv_dx
        } else {
            f64::INFINITY
        };
        let mut t_max_y = if dy != 0.0 {
            (next_y - origin[1]) * inv_dy
        } else {
            f64::INFINITY
        };
        let mut best_seg = u32::MAX;
        loop {
            let cell = cy * self.nx + cx;
            let (s0, s1) = (
                self.cell_start[cell] as usize,
                self.cell_start[cell + 1] as usize,
            );
            for &i in &self.cell_items[s0..s1] {
                let s = &self.segments[i as usize];
                // origin + t d = a + u e, in the plan: t = cross(a - o, e) / cross(d, e).
                let denom = dx * s.e[1] - dy * s.e[0];
                if denom.abs() < 1e-15 {
                    continue;
                }
                // One reciprocal for both parameters (measured: faster than deferring the
                // division to accepted crossings, whose extra compares cost more).
                let inv = 1.0 / denom;
                let qx = s.a[0] - origin[0];
                let qy = s.a[1] - origin[1];
                let t = (qx * s.e[1] - qy * s.e[0]) * inv;
                let u = (qx * dy - qy * dx) * inv;
                if !(t > 1e-9 && t < best_t && (0.0..=1.0).contains(&u)) {
                    continue;
                }
                if !accept(s, t) {
                    continue;
                }
                best_t = t;
                best_seg = i;
            }
            // Every later cell starts beyond this one's exit: a hit before it is final, and
            // so is the end of the ray (the planes, or the range limit).
            if best_t <= t_max_x.min(t_max_y) {
                break;
            }
            if t_max_x < t_max_y {
                let n = cx as isize + step_x;
                if n < 0 || n as usize >= self.nx {
                    break;
                }
                cx = n as usize;
                t_max_x += t_delta_x;
            } else {
                let n = cy as isize + step_y;
                if n < 0 || n as usize >= self.ny {
                    break;
                }
                cy = n as usize;
                t_max_y += t_delta_y;
            }
        }
        (best_seg != u32::MAX).then_some((best_t, best_seg))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_walk_agrees_with_brute_force() {
        let world = World::thesis_hallway();
        let rc = RayCaster::new(&world);
        let mut rng = super::super::rng::Rng::new(3);
        let mut hits = 0;
        for _ in 0..20_000 {
            let o = [
                -21.5 + 43.0 * rng.uniform(),
                0.3 + 1.8 * rng.uniform(),
                0.2 + 2.3 * rng.uniform(),
            ];
            let az = std::f64::consts::TAU * rng.uniform();
            let el = (rng.uniform() - 0.5) * 1.2;
            let d = [el.cos() * az.cos(), el.cos() * az.sin(), el.sin()];
            let got = rc.cast(o, d, 120.0);
            // Brute force over every segment and both planes.
            let mut want = f64::INFINITY;
            for s in rc.segments() {
                let denom = d[0] * s.e[1] - d[1] * s.e[0];
                if denom.abs() < 1e-15 {
                    continue;
                }
                let (qx, qy) = (s.a[0] - o[0], s.a[1] - o[1]);
                let t = (qx * s.e[1] - qy * s.e[0]) / denom;
                let u = (qx * d[1] - qy * d[0]) / denom;
                let z = o[2] + t * d[2];
                if t > 1e-9 && (0.0..=1.0).contains(&u) && z <= s.top_z_m && z >= 0.0 {
                    want = want.min(t);
                }
            }
            for plane in [0.0, 2.7] {
                let t = (plane - o[2]) / d[2];
                if t > 0.0 {
                    want = want.min(t);
                }
            }
            let want = (want <= 120.0).then_some(want);
            match (got, want) {
                (Some(h), Some(w)) => {
                    assert!((h.t_m - w).abs() < 1e-9, "{o:?} {d:?}: {} vs {w}", h.t_m);
                    let p = [
                        o[0] + h.t_m * d[0],
                        o[1] + h.t_m * d[1],
                        o[2] + h.t_m * d[2],
                    ];
                    assert!(rc.distance_to_surface_m(p) < 1e-6);
                    hits += 1;
                }
                (None, None) => {}
                (g, w) => panic!("{o:?} {d:?}: grid {g:?}, brute force {w:?}"),
            }
        }
        assert!(hits > 19_000);
    }
}
