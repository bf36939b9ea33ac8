//! The synthetic building: vertical walls as 2D polylines, floor and ceiling planes, textures,
//! ArUco markers on the walls, and the path the cart drives.
//!
//! Everything is in the environment frame E (x West, y South, z up, metres). Walls stand on the
//! floor (`floor_z_m`) and rise `height_m`; doors, alcoves and pillars are wall geometry (a
//! recess is a notch in a polyline, a pillar a small closed polyline). The types are also the
//! world file's schema ([`crate::world_file`]), so field names carry the file's units.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use hal::frames::PlanarPose;

/// Printed side length of the thesis markers' black square, metres.
pub const MARKER_SIDE_M: f64 = 0.082;
/// Height of the marker centres above the floor (the camera height), metres.
pub const MARKER_CENTRE_HEIGHT_M: f64 = 0.934;
/// A marker centre farther than this from every wall is "not on a wall", metres.
pub const MARKER_ON_WALL_TOLERANCE_M: f64 = 0.01;
/// Wall segments shorter than this are zero-length, metres.
pub const MIN_SEGMENT_M: f64 = 1e-3;
/// A marker normal within this angle of the wall's normal is accepted, degrees.
const MARKER_NORMAL_TOLERANCE_DEG: f64 = 5.0;

/// How a texture looks: the camera renderer draws it, the LIDAR uses its reflectivity.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum TextureKind {
    /// One flat colour.
    Plain,
    /// Vertical stripes `scale_m` wide (doors, panels).
    Stripes,
    /// Brick courses `scale_m` high.
    Bricks,
    /// Value noise with features about `scale_m` across (carpet, concrete).
    Noise,
}

/// A procedural surface texture.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Texture {
    /// Id that walls, floor and ceiling refer to.
    pub id: u32,
    /// A human name.
    #[serde(default)]
    pub name: String,
    /// Pattern.
    pub kind: TextureKind,
    /// Pattern feature size, metres.
    #[serde(default = "default_texture_scale_m")]
    pub scale_m: f64,
    /// Mean diffuse reflectivity 0..1 (the LIDAR intensity and the image brightness).
    pub reflectivity: f64,
    /// Relative colour (red, green, blue) the camera sees, each 0..=2 and 1 = neutral grey;
    /// the LIDAR ignores it (it sees only `reflectivity`, at 905 nm).
    #[serde(default = "neutral_tint", skip_serializing_if = "is_neutral_tint")]
    pub tint: [f64; 3],
}

fn neutral_tint() -> [f64; 3] {
    [1.0; 3]
}

fn is_neutral_tint(t: &[f64; 3]) -> bool {
    *t == [1.0; 3]
}

fn default_texture_scale_m() -> f64 {
    0.5
}

/// A vertical wall: a polyline on the floor plan extruded from the floor up `height_m`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Wall {
    /// Name used in error messages.
    pub name: String,
    /// Vertices (x, y) in E, metres.
    pub points: Vec<[f64; 2]>,
    /// True if the last vertex joins the first (a pillar, a block of rooms).
    #[serde(default)]
    pub closed: bool,
    /// Height above the floor, metres; `None` = up to the ceiling.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub height_m: Option<f64>,
    /// Texture id of both faces.
    #[serde(default)]
    pub texture: u32,
}

impl Wall {
    /// The wall's segments as (start, end) vertex pairs, the closing one included.
    pub fn segments(&self) -> impl Iterator<Item = ([f64; 2], [f64; 2])> + '_ {
        let n = self.points.len();
        let count = if self.closed && n > 2 {
            n
        } else {
            n.saturating_sub(1)
        };
        (0..count).map(move |i| (self.points[i], self.points[(i + 1) % n]))
    }
}

/// An ArUco marker on a wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Marker {
    /// Dictionary id (6x6_250: 0..250; the thesis used 1..24).
    pub id: u32,
    /// Centre, x in E, metres.
    pub x_m: f64,
    /// Centre, y in E, metres.
    pub y_m: f64,
    /// Centre height above the floor, metres.
    #[serde(default = "default_marker_height_m")]
    pub height_m: f64,
    /// Horizontal unit normal (x, y) pointing out of the wall, towards where it is seen from.
    pub normal: [f64; 2],
    /// Side of the black square, metres.
    #[serde(default = "default_marker_side_m")]
    pub side_m: f64,
}

fn default_marker_height_m() -> f64 {
    MARKER_CENTRE_HEIGHT_M
}

fn default_marker_side_m() -> f64 {
    MARKER_SIDE_M
}

/// A poster or sign on a wall: a rectangle of seeded procedural artwork (blocks, discs and
/// lines of "text"), each one different, so that image features can be matched between
/// frames and against the database later. The camera sees posters; the LIDAR does not (paper
/// is flush with the wall).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Poster {
    /// Name used in error messages.
    pub name: String,
    /// Centre, x in E, metres.
    pub x_m: f64,
    /// Centre, y in E, metres.
    pub y_m: f64,
    /// Centre height above the floor, metres.
    pub height_m: f64,
    /// Horizontal unit normal (x, y) pointing out of the wall.
    pub normal: [f64; 2],
    /// Width, metres.
    pub width_m: f64,
    /// Height of the sheet, metres.
    pub tall_m: f64,
    /// Seed of the artwork.
    #[serde(default)]
    pub seed: u64,
}

/// The start pose and the waypoints of one loop.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// Start, x in E, metres.
    pub start_x_m: f64,
    /// Start, y in E, metres.
    pub start_y_m: f64,
    /// Start heading (counter-clockwise from E's +x, West), degrees.
    pub start_yaw_deg: f64,
    /// Corners of one loop, driven in order from the start and back to it; the cart rounds
    /// each corner on an arc.
    pub waypoints: Vec<[f64; 2]>,
}

/// A whole synthetic building.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct World {
    /// Name of the building.
    pub name: String,
    /// Floor plane height in E, metres.
    #[serde(default)]
    pub floor_z_m: f64,
    /// Ceiling plane height in E, metres.
    pub ceiling_z_m: f64,
    /// Texture id of the floor.
    #[serde(default)]
    pub floor_texture: u32,
    /// Texture id of the ceiling.
    #[serde(default)]
    pub ceiling_texture: u32,
    /// The cart's path.
    pub path: PathSpec,
    /// Textures by id.
    #[serde(default)]
    pub textures: Vec<Texture>,
    /// The walls.
    #[serde(default)]
    pub walls: Vec<Wall>,
    /// The markers.
    #[serde(default)]
    pub markers: Vec<Marker>,
    /// Posters and signs.
    #[serde(default)]
    pub posters: Vec<Poster>,
}

/// What is wrong with a world, naming the item.
#[derive(Debug, Clone, PartialEq, Error)]
pub enum WorldError {
    /// Ceiling not above the floor.
    #[error("ceiling_z_m = {ceiling_z_m} must be above floor_z_m = {floor_z_m}")]
    Heights {
        /// The floor height.
        floor_z_m: f64,
        /// The ceiling height.
        ceiling_z_m: f64,
    },
    /// A non-finite coordinate.
    #[error("{item}: coordinate is not a finite number")]
    NotFinite {
        /// The item (`wall "outer" point 3`, `marker 7`, ...).
        item: String,
    },
    /// Two textures share an id.
    #[error("texture id {id} is defined twice")]
    DuplicateTexture {
        /// The id.
        id: u32,
    },
    /// A reference to a texture that is not defined.
    #[error("{item} uses texture {texture}, which [[textures]] does not define")]
    UnknownTexture {
        /// The referring item.
        item: String,
        /// The id.
        texture: u32,
    },
    /// A texture reflectivity outside 0..1.
    #[error("texture {id}: reflectivity {reflectivity} is not in 0..=1")]
    Reflectivity {
        /// The texture id.
        id: u32,
        /// The value.
        reflectivity: f64,
    },
    /// A wall with fewer than two vertices (three when closed).
    #[error("wall \"{wall}\" (walls[{index}]) has {count} points, needs at least {needed}")]
    TooFewPoints {
        /// Wall name.
        wall: String,
        /// Position in the list.
        index: usize,
        /// Vertices given.
        count: usize,
        /// Vertices needed.
        needed: usize,
    },
    /// A wall segment of (nearly) zero length.
    #[error("wall \"{wall}\" segment {segment} at ({x:.3}, {y:.3}) has zero length")]
    ZeroLength {
        /// Wall name.
        wall: String,
        /// Segment number (from vertex `segment` to the next).
        segment: usize,
        /// Where, x.
        x: f64,
        /// Where, y.
        y: f64,
    },
    /// Two segments of one wall cross.
    #[error(
        "wall \"{wall}\" intersects itself: segment {a} crosses segment {b} at ({x:.3}, {y:.3})"
    )]
    SelfIntersecting {
        /// Wall name.
        wall: String,
        /// First segment number.
        a: usize,
        /// Second segment number.
        b: usize,
        /// Where, x.
        x: f64,
        /// Where, y.
        y: f64,
    },
    /// A wall height out of range.
    #[error("wall \"{wall}\": height_m = {height_m} is not in (0, {max_m}] (floor to ceiling)")]
    WallHeight {
        /// Wall name.
        wall: String,
        /// Given height.
        height_m: f64,
        /// Floor-to-ceiling height.
        max_m: f64,
    },
    /// A marker id used twice.
    #[error("marker {id} is listed twice (markers[{first}] and markers[{second}])")]
    DuplicateMarker {
        /// The id.
        id: u32,
        /// First position in the list.
        first: usize,
        /// Second position.
        second: usize,
    },
    /// A marker that is not on any wall.
    #[error(
        "marker {id} at ({x:.3}, {y:.3}) is not on a wall: the nearest, \"{nearest_wall}\", is \
         {distance_m:.3} m away (tolerance {MARKER_ON_WALL_TOLERANCE_M} m)"
    )]
    MarkerOffWall {
        /// The id.
        id: u32,
        /// Centre x.
        x: f64,
        /// Centre y.
        y: f64,
        /// Nearest wall's name (empty without walls).
        nearest_wall: String,
        /// Distance to it, metres.
        distance_m: f64,
    },
    /// A marker whose normal is not perpendicular to its wall, or whose height leaves the wall.
    #[error("marker {id}: {reason}")]
    MarkerPlacement {
        /// The id.
        id: u32,
        /// What is wrong.
        reason: String,
    },
    /// A poster that is not flat on a wall, or does not fit on it.
    #[error("poster \"{name}\": {reason}")]
    PosterPlacement {
        /// The poster's name.
        name: String,
        /// What is wrong.
        reason: String,
    },
    /// A texture tint outside 0..=2.
    #[error("texture {id}: tint {tint:?} must have three components in 0..=2")]
    Tint {
        /// The texture id.
        id: u32,
        /// The value.
        tint: [f64; 3],
    },
    /// Too few waypoints for a loop.
    #[error("path has {count} waypoints, a loop needs at least 3")]
    PathTooShort {
        /// Waypoints given.
        count: usize,
    },
    /// A path leg that passes through a wall.
    #[error("path leg {from} -> {to} leaves the corridors: it crosses wall \"{wall}\" at ({x:.3}, {y:.3})")]
    PathThroughWall {
        /// Start of the leg (`start` or `waypoints[i]`).
        from: String,
        /// End of the leg.
        to: String,
        /// The wall crossed.
        wall: String,
        /// Where, x.
        x: f64,
        /// Where, y.
        y: f64,
    },
}

/// 2D cross product.
#[inline]
pub(crate) fn cross(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[1] - a[1] * b[0]
}

#[inline]
fn sub(a: [f64; 2], b: [f64; 2]) -> [f64; 2] {
    [a[0] - b[0], a[1] - b[1]]
}

#[inline]
fn dot(a: [f64; 2], b: [f64; 2]) -> f64 {
    a[0] * b[0] + a[1] * b[1]
}

/// Where segments p0-p1 and q0-q1 intersect (a touching endpoint counts), if they do.
pub(crate) fn segment_intersection(
    p0: [f64; 2],
    p1: [f64; 2],
    q0: [f64; 2],
    q1: [f64; 2],
) -> Option<[f64; 2]> {
    let r = sub(p1, p0);
    let s = sub(q1, q0);
    let denom = cross(r, s);
    let qp = sub(q0, p0);
    const EPS: f64 = 1e-12;
    if denom.abs() < EPS {
        // Parallel: collinear overlap is an intersection too.
        if cross(qp, r).abs() > 1e-9 {
            return None;
        }
        let rr = dot(r, r).max(EPS);
        let t0 = dot(qp, r) / rr;
        let t1 = dot(sub(q1, p0), r) / rr;
        let (lo, hi) = (t0.min(t1), t0.max(t1));
        if hi < 0.0 || lo > 1.0 {
            return None;
        }
        let t = lo.max(0.0);
        return Some([p0[0] + t * r[0], p0[1] + t * r[1]]);
    }
    let t = cross(qp, s) / denom;
    let u = cross(qp, r) / denom;
    (-1e-12..=1.0 + 1e-12)
        .contains(&t)
        .then_some(())
        .filter(|_| (-1e-12..=1.0 + 1e-12).contains(&u))
        .map(|_| [p0[0] + t * r[0], p0[1] + t * r[1]])
}

/// Distance from point `p` to segment a-b, metres.
pub(crate) fn point_segment_distance(p: [f64; 2], a: [f64; 2], b: [f64; 2]) -> f64 {
    let e = sub(b, a);
    let ee = dot(e, e);
    let t = if ee > 0.0 {
        (dot(sub(p, a), e) / ee).clamp(0.0, 1.0)
    } else {
        0.0
    };
    let c = [a[0] + t * e[0], a[1] + t * e[1]];
    let d = sub(p, c);
    dot(d, d).sqrt()
}

impl World {
    /// The start pose of the run.
    pub fn start_pose(&self) -> PlanarPose {
        PlanarPose {
            x_m: self.path.start_x_m,
            y_m: self.path.start_y_m,
            yaw_rad: self.path.start_yaw_deg.to_radians(),
        }
    }

    /// A texture by id.
    pub fn texture(&self, id: u32) -> Option<&Texture> {
        self.textures.iter().find(|t| t.id == id)
    }

    /// A marker by id.
    pub fn marker(&self, id: u32) -> Option<&Marker> {
        self.markers.iter().find(|m| m.id == id)
    }

    /// The centre of a marker in E, metres.
    pub fn marker_centre_m(&self, marker: &Marker) -> [f64; 3] {
        [marker.x_m, marker.y_m, self.floor_z_m + marker.height_m]
    }

    /// Height from floor to ceiling, metres.
    pub fn storey_height_m(&self) -> f64 {
        self.ceiling_z_m - self.floor_z_m
    }

    /// The top of a wall in E, metres.
    pub fn wall_top_z_m(&self, wall: &Wall) -> f64 {
        self.floor_z_m + wall.height_m.unwrap_or(self.storey_height_m())
    }

    /// Checks the whole world; the first problem found is returned, naming the item.
    pub fn validate(&self) -> Result<(), WorldError> {
        if !(self.floor_z_m.is_finite()
            && self.ceiling_z_m.is_finite()
            && self.ceiling_z_m > self.floor_z_m)
        {
            return Err(WorldError::Heights {
                floor_z_m: self.floor_z_m,
                ceiling_z_m: self.ceiling_z_m,
            });
        }
        self.validate_textures()?;
        self.validate_walls()?;
        self.validate_markers()?;
        self.validate_posters()?;
        self.validate_path()
    }

    fn validate_textures(&self) -> Result<(), WorldError> {
        for (i, t) in self.textures.iter().enumerate() {
            if self.textures[..i].iter().any(|o| o.id == t.id) {
                return Err(WorldError::DuplicateTexture { id: t.id });
            }
            if !(0.0..=1.0).contains(&t.reflectivity) {
                return Err(WorldError::Reflectivity {
                    id: t.id,
                    reflectivity: t.reflectivity,
                });
            }
            if !t.tint.iter().all(|c| (0.0..=2.0).contains(c)) {
                return Err(WorldError::Tint {
                    id: t.id,
                    tint: t.tint,
                });
            }
            if !(t.scale_m.is_finite() && t.scale_m > 0.0) {
                return Err(WorldError::NotFinite {
                    item: format!("texture {} scale_m", t.id),
                });
            }
        }
        let refs = [
            ("floor_texture".to_owned(), self.floor_texture),
            ("ceiling_texture".to_owned(), self.ceiling_texture),
        ];
        let wall_refs = self
            .walls
            .iter()
            .map(|w| (format!("wall \"{}\"", w.name), w.texture));
        for (item, texture) in refs.into_iter().chain(wall_refs) {
            if self.texture(texture).is_none() {
                return Err(WorldError::UnknownTexture { item, texture });
            }
        }
        Ok(())
    }

    fn validate_walls(&self) -> Result<(), WorldError> {
        for (index, wall) in self.walls.iter().enumerate() {
            let needed = if wall.closed { 3 } else { 2 };
            if wall.points.len() < needed {
                return Err(WorldError::TooFewPoints {
                    wall: wall.name.clone(),
                    index,
                    count: wall.points.len(),
                    needed,
                });
            }
            if let Some(i) = wall
                .points
                .iter()
                .position(|p| !(p[0].is_finite() && p[1].is_finite()))
            {
                return Err(WorldError::NotFinite {
                    item: format!("wall \"{}\" point {i}", wall.name),
                });
            }
            if let Some(h) = wall.height_m {
                let max_m = self.storey_height_m();
                if !(h > 0.0 && h <= max_m + 1e-9) {
                    return Err(WorldError::WallHeight {
                        wall: wall.name.clone(),
                        height_m: h,
                        max_m,
                    });
                }
            }
            let segs: Vec<_> = wall.segments().collect();
            for (i, &(a, b)) in segs.iter().enumerate() {
                let e = sub(b, a);
                if dot(e, e).sqrt() < MIN_SEGMENT_M {
                    return Err(WorldError::ZeroLength {
                        wall: wall.name.clone(),
                        segment: i,
                        x: a[0],
                        y: a[1],
                    });
                }
            }
            let n = segs.len();
            for i in 0..n {
                for j in i + 1..n {
                    // Neighbours share a vertex by construction; only a fold back along the
                    // neighbour (collinear overlap) is a crossing there.
                    let adjacent = j == i + 1 || (wall.closed && i == 0 && j == n - 1);
                    let (a0, a1) = segs[i];
                    let (b0, b1) = segs[j];
                    if adjacent {
                        let (shared, a_other, b_other) = if j == i + 1 {
                            (a1, a0, b1)
                        } else {
                            (a0, a1, b0)
                        };
                        let u = sub(a_other, shared);
                        let v = sub(b_other, shared);
                        let folded = cross(u, v).abs() < 1e-9 * (dot(u, u) * dot(v, v)).sqrt()
                            && dot(u, v) > 0.0;
                        if folded {
                            return Err(WorldError::SelfIntersecting {
                                wall: wall.name.clone(),
                                a: i,
                                b: j,
                                x: shared[0],
                                y: shared[1],
                            });
                        }
                        continue;
                    }
                    if let Some(p) = segment_intersection(a0, a1, b0, b1) {
                        return Err(WorldError::SelfIntersecting {
                            wall: wall.name.clone(),
                            a: i,
                            b: j,
                            x: p[0],
                            y: p[1],
                        });
                    }
                }
            }
        }
        Ok(())
    }

    fn validate_markers(&self) -> Result<(), WorldError> {
        for (i, m) in self.markers.iter().enumerate() {
            if let Some(first) = self.markers[..i].iter().position(|o| o.id == m.id) {
                return Err(WorldError::DuplicateMarker {
                    id: m.id,
                    first,
                    second: i,
                });
            }
            let finite = [m.x_m, m.y_m, m.height_m, m.normal[0], m.normal[1], m.side_m]
                .iter()
                .all(|v| v.is_finite());
            if !finite {
                return Err(WorldError::NotFinite {
                    item: format!("marker {}", m.id),
                });
            }
            let p = [m.x_m, m.y_m];
            let mut nearest: Option<(f64, &Wall, [f64; 2], [f64; 2])> = None;
            for wall in &self.walls {
                for (a, b) in wall.segments() {
                    let d = point_segment_distance(p, a, b);
                    if nearest.is_none_or(|(best, ..)| d < best) {
                        nearest = Some((d, wall, a, b));
                    }
                }
            }
            let Some((_, wall, a, b)) = nearest.filter(|(d, ..)| *d <= MARKER_ON_WALL_TOLERANCE_M)
            else {
                return Err(WorldError::MarkerOffWall {
                    id: m.id,
                    x: m.x_m,
                    y: m.y_m,
                    nearest_wall: nearest.map(|n| n.1.name.clone()).unwrap_or_default(),
                    distance_m: nearest.map_or(f64::INFINITY, |n| n.0),
                });
            };
            let e = sub(b, a);
            let len_e = dot(e, e).sqrt();
            let len_n = dot(m.normal, m.normal).sqrt();
            let sin_off = if len_n > 0.0 {
                (dot(e, m.normal) / (len_e * len_n)).abs()
            } else {
                1.0
            };
            if (len_n - 1.0).abs() > 1e-3
                || sin_off > MARKER_NORMAL_TOLERANCE_DEG.to_radians().sin()
            {
                return Err(WorldError::MarkerPlacement {
                    id: m.id,
                    reason: format!(
                        "normal ({}, {}) is not a unit vector perpendicular to wall \"{}\"",
                        m.normal[0], m.normal[1], wall.name
                    ),
                });
            }
            let half = m.side_m / 2.0;
            let top = self.wall_top_z_m(wall) - self.floor_z_m;
            if !(m.side_m > 0.0 && m.height_m - half >= 0.0 && m.height_m + half <= top) {
                return Err(WorldError::MarkerPlacement {
                    id: m.id,
                    reason: format!(
                        "a {} m marker centred at height_m = {} does not fit on wall \"{}\" \
                         (0 to {top} m)",
                        m.side_m, m.height_m, wall.name
                    ),
                });
            }
        }
        Ok(())
    }

    /// The wall segment a flat item centred at `p` with outward normal `normal` lies on:
    /// the nearest segment within [`MARKER_ON_WALL_TOLERANCE_M`] whose normal matches.
    /// Returns the wall and the distance of the nearest segment either way.
    pub fn wall_under(&self, p: [f64; 2], normal: [f64; 2]) -> Result<&Wall, (String, f64)> {
        let mut nearest: Option<(f64, &Wall, [f64; 2], [f64; 2])> = None;
        for wall in &self.walls {
            for (a, b) in wall.segments() {
                let d = point_segment_distance(p, a, b);
                if nearest.is_none_or(|(best, ..)| d < best) {
                    nearest = Some((d, wall, a, b));
                }
            }
        }
        let Some((_, wall, a, b)) = nearest.filter(|(d, ..)| *d <= MARKER_ON_WALL_TOLERANCE_M)
        else {
            return Err((
                nearest.map(|n| n.1.name.clone()).unwrap_or_default(),
                nearest.map_or(f64::INFINITY, |n| n.0),
            ));
        };
        let e = sub(b, a);
        let len_e = dot(e, e).sqrt();
        let len_n = dot(normal, normal).sqrt();
        let sin_off = if len_n > 0.0 {
            (dot(e, normal) / (len_e * len_n)).abs()
        } else {
            1.0
        };
        if (len_n - 1.0).abs() > 1e-3 || sin_off > MARKER_NORMAL_TOLERANCE_DEG.to_radians().sin() {
            return Err((wall.name.clone(), 0.0));
        }
        Ok(wall)
    }

    fn validate_posters(&self) -> Result<(), WorldError> {
        for p in &self.posters {
            let bad = |reason: String| WorldError::PosterPlacement {
                name: p.name.clone(),
                reason,
            };
            let finite = [
                p.x_m,
                p.y_m,
                p.height_m,
                p.normal[0],
                p.normal[1],
                p.width_m,
                p.tall_m,
            ]
            .iter()
            .all(|v| v.is_finite());
            if !finite {
                return Err(WorldError::NotFinite {
                    item: format!("poster \"{}\"", p.name),
                });
            }
            let wall = self
                .wall_under([p.x_m, p.y_m], p.normal)
                .map_err(|(wall, d)| {
                    if d > 0.0 {
                        bad(format!(
                            "centre ({:.3}, {:.3}) is not on a wall: the nearest, \"{wall}\", is \
                         {d:.3} m away",
                            p.x_m, p.y_m
                        ))
                    } else {
                        bad(format!(
                            "normal ({}, {}) is not a unit vector perpendicular to wall \"{wall}\"",
                            p.normal[0], p.normal[1]
                        ))
                    }
                })?;
            let top = self.wall_top_z_m(wall) - self.floor_z_m;
            let half = p.tall_m / 2.0;
            if !(p.width_m > 0.0
                && p.tall_m > 0.0
                && p.height_m - half >= 0.0
                && p.height_m + half <= top)
            {
                return Err(bad(format!(
                    "a {} m x {} m poster centred at height_m = {} does not fit on wall \"{}\" \
                     (0 to {top} m)",
                    p.width_m, p.tall_m, p.height_m, wall.name
                )));
            }
        }
        Ok(())
    }

    fn validate_path(&self) -> Result<(), WorldError> {
        let path = &self.path;
        if path.waypoints.len() < 3 {
            return Err(WorldError::PathTooShort {
                count: path.waypoints.len(),
            });
        }
        let start = [path.start_x_m, path.start_y_m];
        let finite = start
            .iter()
            .chain(path.waypoints.iter().flatten())
            .chain(std::iter::once(&path.start_yaw_deg))
            .all(|v| v.is_finite());
        if !finite {
            return Err(WorldError::NotFinite {
                item: "path".to_owned(),
            });
        }
        let name = |i: usize| {
            if i == 0 {
                "start".to_owned()
            } else {
                format!("waypoints[{}]", i - 1)
            }
        };
        let mut stops = vec![start];
        stops.extend_from_slice(&path.waypoints);
        let n = stops.len();
        for i in 0..n {
            let j = (i + 1) % n;
            for wall in &self.walls {
                for (a, b) in wall.segments() {
                    if let Some(p) = segment_intersection(stops[i], stops[j], a, b) {
                        return Err(WorldError::PathThroughWall {
                            from: name(i),
                            to: name(j),
                            wall: wall.name.clone(),
                            x: p[0],
                            y: p[1],
                        });
                    }
                }
            }
        }
        Ok(())
    }

    /// The default world: the thesis's office hallway loop.
    ///
    /// About 2 m wide corridors around a 40 m x 20 m block of rooms (inner walls x -20..20,
    /// y 2.2..22.2; outer walls x -22..22, y 0.2..24.2), with a T-intersection (a dead-end
    /// corridor leaving the south corridor at x = 0 into a lobby with a pillar), an alcove
    /// in the north outer wall and door recesses in the block. The cart starts at (0, 1.2)
    /// heading West (+x) and drives counter-clockwise (left turns), so the block is on its
    /// left and the outer walls on its right, where sensor s1 (yaw -86 deg) looks: markers
    /// 1..24 are on the outer walls, numbered in driving order, at camera height.
    pub fn thesis_hallway() -> World {
        let mut textures = vec![
            texture(0, "carpet", TextureKind::Noise, 0.3, 0.2),
            texture(1, "painted wall", TextureKind::Noise, 1.5, 0.6),
            texture(2, "office block", TextureKind::Stripes, 1.2, 0.5),
            texture(3, "brick", TextureKind::Bricks, 0.075, 0.35),
            texture(4, "concrete pillar", TextureKind::Noise, 0.1, 0.45),
            texture(5, "ceiling tiles", TextureKind::Stripes, 0.6, 0.8),
        ];
        // Colour for the camera: blue-grey carpet, cream walls, warm doors and brick.
        for (t, tint) in textures.iter_mut().zip([
            [0.8, 0.9, 1.25],
            [1.05, 1.0, 0.9],
            [1.2, 1.0, 0.75],
            [1.4, 0.8, 0.6],
            [1.0, 1.0, 1.0],
            [1.0, 1.0, 1.0],
        ]) {
            t.tint = tint;
        }
        let outer = Wall {
            name: "outer".to_owned(),
            points: vec![
                [-22.0, 0.2],
                [8.0, 0.2],
                [8.0, -0.8], // alcove, 2 m wide, 1 m deep
                [10.0, -0.8],
                [10.0, 0.2],
                [22.0, 0.2],
                [22.0, 24.2],
                [1.0, 24.2], // the T: a corridor south at x = 0
                [1.0, 30.2],
                [3.0, 30.2], // ... into a 6 m x 6 m lobby
                [3.0, 36.2],
                [-3.0, 36.2],
                [-3.0, 30.2],
                [-1.0, 30.2],
                [-1.0, 24.2],
                [-22.0, 24.2],
            ],
            closed: true,
            height_m: None,
            texture: 1,
        };
        // Door recesses 1 m wide, 0.2 m deep.
        let block = Wall {
            name: "block".to_owned(),
            points: vec![
                [-20.0, 2.2],
                [-5.0, 2.2],
                [-5.0, 2.4],
                [-4.0, 2.4],
                [-4.0, 2.2],
                [12.0, 2.2],
                [12.0, 2.4],
                [13.0, 2.4],
                [13.0, 2.2],
                [20.0, 2.2],
                [20.0, 12.0],
                [19.8, 12.0],
                [19.8, 13.0],
                [20.0, 13.0],
                [20.0, 22.2],
                [6.0, 22.2],
                [6.0, 22.0],
                [5.0, 22.0],
                [5.0, 22.2],
                [-20.0, 22.2],
            ],
            closed: true,
            height_m: None,
            texture: 2,
        };
        let pillar = Wall {
            name: "lobby pillar".to_owned(),
            points: vec![[-0.25, 32.95], [0.25, 32.95], [0.25, 33.45], [-0.25, 33.45]],
            closed: true,
            height_m: None,
            texture: 4,
        };
        let lobby_bench = Wall {
            name: "lobby bench".to_owned(),
            points: vec![[2.0, 35.6], [2.0, 34.0]],
            closed: false,
            height_m: Some(0.45),
            texture: 3,
        };
        // (wall line, fixed coordinate, positions along it, normal into the corridor)
        let north: Vec<[f64; 2]> = [3.0, 6.0, 13.0, 17.0].iter().map(|&x| [x, 0.2]).collect();
        let west: Vec<[f64; 2]> = [4.0, 8.0, 12.0, 16.0, 20.0]
            .iter()
            .map(|&y| [22.0, y])
            .collect();
        let south: Vec<[f64; 2]> = [18.0, 14.0, 10.0, 6.0, 3.0, -4.0, -8.0, -12.0, -16.0, -20.0]
            .iter()
            .map(|&x| [x, 24.2])
            .collect();
        let east: Vec<[f64; 2]> = [18.0, 12.0, 6.0].iter().map(|&y| [-22.0, y]).collect();
        let north_again: Vec<[f64; 2]> = [-15.0, -6.0].iter().map(|&x| [x, 0.2]).collect();
        let mut markers = Vec::new();
        for (points, normal) in [
            (north, [0.0, 1.0]),
            (west, [-1.0, 0.0]),
            (south, [0.0, -1.0]),
            (east, [1.0, 0.0]),
            (north_again, [0.0, 1.0]),
        ] {
            for p in points {
                markers.push(Marker {
                    id: markers.len() as u32 + 1,
                    x_m: p[0],
                    y_m: p[1],
                    height_m: MARKER_CENTRE_HEIGHT_M,
                    normal,
                    side_m: MARKER_SIDE_M,
                });
            }
        }
        // Posters between the markers on both sides of the corridors, so that every stretch of
        // the loop has distinctive image features (seed = position in the list).
        let mut posters = Vec::new();
        let poster_sites: [([f64; 2], [f64; 2]); 12] = [
            ([-1.0, 0.2], [0.0, 1.0]),
            ([15.0, 0.2], [0.0, 1.0]),
            ([22.0, 10.0], [-1.0, 0.0]),
            ([8.0, 24.2], [0.0, -1.0]),
            ([-10.0, 24.2], [0.0, -1.0]),
            ([-22.0, 9.0], [1.0, 0.0]),
            ([-10.0, 0.2], [0.0, 1.0]),
            ([0.0, 2.2], [0.0, -1.0]),
            ([16.0, 2.2], [0.0, -1.0]),
            ([20.0, 8.0], [1.0, 0.0]),
            ([-2.0, 22.2], [0.0, 1.0]),
            ([-20.0, 14.0], [-1.0, 0.0]),
        ];
        for (i, (p, normal)) in poster_sites.into_iter().enumerate() {
            posters.push(Poster {
                name: format!("poster {}", i + 1),
                x_m: p[0],
                y_m: p[1],
                height_m: 1.45,
                normal,
                width_m: if i % 2 == 0 { 0.6 } else { 0.84 },
                tall_m: if i % 2 == 0 { 0.84 } else { 0.6 },
                seed: i as u64 + 1,
            });
        }
        World {
            name: "thesis hallway loop".to_owned(),
            floor_z_m: 0.0,
            ceiling_z_m: 2.7,
            floor_texture: 0,
            ceiling_texture: 5,
            path: PathSpec {
                start_x_m: 0.0,
                start_y_m: 1.2,
                start_yaw_deg: 0.0,
                waypoints: vec![[21.0, 1.2], [21.0, 23.2], [-21.0, 23.2], [-21.0, 1.2]],
            },
            textures,
            walls: vec![outer, block, pillar, lobby_bench],
            markers,
            posters,
        }
    }
}

fn texture(id: u32, name: &str, kind: TextureKind, scale_m: f64, reflectivity: f64) -> Texture {
    Texture {
        id,
        name: name.to_owned(),
        kind,
        scale_m,
        reflectivity,
        tint: neutral_tint(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thesis_hallway_is_valid_with_24_markers_in_driving_order() {
        let w = World::thesis_hallway();
        w.validate().expect("default world is valid");
        assert_eq!(w.markers.len(), 24);
        let ids: Vec<u32> = w.markers.iter().map(|m| m.id).collect();
        assert_eq!(ids, (1..=24).collect::<Vec<_>>());
    }

    #[test]
    fn errors_name_the_item() {
        let mut w = World::thesis_hallway();
        w.markers[5].id = 3;
        let e = w.validate().unwrap_err();
        assert!(
            matches!(e, WorldError::DuplicateMarker { id: 3, .. }),
            "{e}"
        );
        assert!(e.to_string().contains("marker 3"));

        let mut w = World::thesis_hallway();
        w.markers[0].y_m += 0.05;
        let e = w.validate().unwrap_err().to_string();
        assert!(
            e.contains("marker 1 ") && e.contains("not on a wall"),
            "{e}"
        );

        let mut w = World::thesis_hallway();
        w.walls[2].points[1] = w.walls[2].points[0];
        let e = w.validate().unwrap_err().to_string();
        assert!(
            e.contains("\"lobby pillar\"") && e.contains("zero length"),
            "{e}"
        );

        let mut w = World::thesis_hallway();
        w.walls[2].points.swap(1, 2); // a bow tie
        let e = w.validate().unwrap_err().to_string();
        assert!(e.contains("\"lobby pillar\" intersects itself"), "{e}");

        let mut w = World::thesis_hallway();
        w.path.waypoints[1] = [21.0, 12.0];
        w.path.waypoints[2] = [-21.0, 12.0]; // straight through the block
        let e = w.validate().unwrap_err().to_string();
        assert!(
            e.contains("waypoints[1] -> waypoints[2]") && e.contains("\"block\""),
            "{e}"
        );

        let mut w = World::thesis_hallway();
        w.walls[1].texture = 99;
        let e = w.validate().unwrap_err().to_string();
        assert!(e.contains("wall \"block\" uses texture 99"), "{e}");
    }
}
