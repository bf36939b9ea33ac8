//! The synthetic building: vertical walls as 2D polylines, floor and ceiling planes, textures,
//! ArUco markers on the walls, and the path the cart drives.
//!
//! Everything is in the environment frame E (x West, y South, z up, metres). Walls stand on the
//! floor (`floor_z_m`) and rise `height_m`; doors, alcoves and pillars are wall geometry (a
//! recess is a notch in a polyline, a pillar a small closed polyline). The types are also the
//! world file's schema ([`crate::world_file`]), so field names carry the file's units.
//!
//! This file holds the types and their small accessors; `validate.rs` checks a world
//! ([`World::validate`]), `geometry.rs` has the plain 2D geometry both use, and `hallway.rs`
//! loads the built-in world ([`World::thesis_hallway`]) from `hal/sim/data/thesis_hallway.toml`.

use serde::{Deserialize, Serialize};
use thiserror::Error;

use hal::frames::PlanarPose;

pub(crate) mod geometry;
mod hallway;
mod validate;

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
    /// Value noise with features about `scale_m` across (carpet, concrete, paint).
    Noise,
    /// Floor tiles `scale_m` square with grout joints; every tile a little different, a few
    /// in an accent colour, and stains across them.
    Tiles,
    /// A suspended ceiling: acoustic panels `scale_m` square in a metal grid, with light
    /// fixtures, vents, sprinkler heads and water stains in seeded panels.
    CeilingTiles,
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
    /// Height of a dark baseboard along the foot of walls with this texture, metres (0 =
    /// none); camera only.
    #[serde(default, skip_serializing_if = "is_zero")]
    pub baseboard_m: f64,
}

fn is_zero(v: &f64) -> bool {
    *v == 0.0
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

/// What a [`Poster`] (an item flat on a wall) is: how its artwork is drawn.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PosterKind {
    /// A paper poster: a picture, colour blocks, a title and lines of text.
    #[default]
    Poster,
    /// A door in its frame (leaf, handle, hinges, kick plate, vision panel), standing on the
    /// floor: its centre height is half its height.
    Door,
    /// A room sign: a plate with the room number (`text`, else seeded) and a label.
    Sign,
    /// A cork notice board with papers pinned to it.
    NoticeBoard,
    /// A fire extinguisher on its bracket with the red sign above it.
    FireExtinguisher,
    /// A manual fire alarm call point.
    FireAlarm,
    /// An exit sign (`text`, else EXIT with an arrow).
    ExitSign,
    /// A light switch plate.
    Switch,
    /// A power outlet (two sockets on a plate), low on the wall.
    Outlet,
}

fn is_default_kind(k: &PosterKind) -> bool {
    *k == PosterKind::Poster
}

/// Something flat on a wall that the camera sees and the LIDAR does not (it is flush with the
/// wall): a poster, a door, a sign, fire equipment ([`PosterKind`]). Its artwork is procedural,
/// seeded by `seed` and by its position, so that no two are alike and image features can be
/// matched between frames and against the database later.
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
    /// What it is (default: a poster).
    #[serde(default, skip_serializing_if = "is_default_kind")]
    pub kind: PosterKind,
    /// Lettering for kinds that carry some (a sign's room number, an exit sign's words);
    /// empty = seeded.
    #[serde(default, skip_serializing_if = "String::is_empty")]
    pub text: String,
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
    /// Posters, doors, signs and fire equipment on the walls.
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
    /// A baseboard height outside 0..=1 m.
    #[error("texture {id}: baseboard_m = {baseboard_m} is not in 0..=1")]
    Baseboard {
        /// The texture id.
        id: u32,
        /// The value.
        baseboard_m: f64,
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
}
