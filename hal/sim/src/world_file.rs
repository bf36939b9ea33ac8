//! World files: a synthetic building as TOML, so a user can model a real floor plan.
//!
//! `truthcart sim world --out FILE` writes the default ([`World::thesis_hallway`]). The format,
//! all lengths in metres in the environment frame E (x West, y South, z up):
//!
//! ```toml
//! name = "thesis hallway loop"
//! floor_z_m = 0.0          # floor plane (default 0)
//! ceiling_z_m = 2.7        # ceiling plane
//! floor_texture = 0        # texture ids (default 0)
//! ceiling_texture = 5
//!
//! [path]                   # the cart's run
//! start_x_m = 0.0
//! start_y_m = 1.2
//! start_yaw_deg = 0.0      # counter-clockwise from +x (West)
//! # corners of one loop, driven in order from the start and back to it
//! waypoints = [[21.0, 1.2], [21.0, 23.2], [-21.0, 23.2], [-21.0, 1.2]]
//!
//! [[textures]]             # procedural textures
//! id = 1
//! name = "painted wall"    # optional
//! kind = "noise"           # plain | stripes | bricks | noise | tiles | ceiling_tiles
//! scale_m = 1.5            # feature size; the tile side of tiles and ceiling_tiles (default 0.5)
//! reflectivity = 0.6       # 0..1: LIDAR intensity, image brightness
//! tint = [1.05, 1.0, 0.9]  # camera colour (red, green, blue), 0..2, default [1, 1, 1]
//! baseboard_m = 0.1        # dark baseboard at the foot of walls, metres (default 0: none)
//!
//! [[walls]]                # a vertical wall: a polyline extruded from the floor
//! name = "outer"           # used in error messages
//! points = [[-22.0, 0.2], [22.0, 0.2], [22.0, 24.2], [-22.0, 24.2]]
//! closed = true            # last point joins the first (default false)
//! height_m = 2.7           # optional, default floor to ceiling
//! texture = 1              # default 0
//!
//! [[markers]]              # ArUco markers (6x6_250 ids)
//! id = 1
//! x_m = 3.0                # centre, on a wall (within 0.01 m)
//! y_m = 0.2
//! height_m = 0.934         # centre above the floor (default 0.934)
//! normal = [0.0, 1.0]      # unit, out of the wall, perpendicular to it
//! side_m = 0.082           # default 0.082
//!
//! [[posters]]              # items flat on a wall: seeded procedural artwork, camera only
//! name = "poster 1"        # used in error messages
//! x_m = -1.0               # centre, on a wall (within 0.01 m)
//! y_m = 0.2
//! height_m = 1.45          # centre above the floor
//! normal = [0.0, 1.0]      # unit, out of the wall
//! width_m = 0.6
//! tall_m = 0.84
//! seed = 1                 # the artwork, with the item's position (default 0)
//! kind = "poster"          # poster | door | sign | notice_board | fire_extinguisher |
//!                          # fire_alarm | exit_sign | switch | outlet (default poster)
//! text = "B-214"           # lettering of a sign or exit sign (default: seeded)
//! ```
//!
//! Doors and alcoves are notches in a wall's polyline, pillars small closed polylines.
//! Loading rejects, naming the item: unknown keys (with the line), a wall that intersects
//! itself or has a zero-length segment, duplicate marker ids, a marker or poster off every wall, a
//! poster that covers a marker, a texture that is not defined, and a path leg that passes
//! through a wall.

use std::path::{Path, PathBuf};

use thiserror::Error;

use super::world::{World, WorldError};

/// Why a world file could not be loaded or written.
#[derive(Debug, Error)]
pub enum WorldFileError {
    /// The file could not be read or written.
    #[error("world file {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        source: std::io::Error,
    },
    /// Not valid TOML, an unknown key, a missing key or a value of the wrong type.
    #[error("world file {origin}: {message}")]
    Parse {
        /// The file as named by the user.
        origin: String,
        /// The parser's message (it names the key and the line).
        message: String,
    },
    /// Parsed, but the geometry is wrong.
    #[error("world file {origin}: {source}")]
    Invalid {
        /// The file as named by the user.
        origin: String,
        /// What is wrong, naming the item.
        source: WorldError,
    },
    /// The world could not be serialised (a non-finite number).
    #[error("cannot write world as TOML: {message}")]
    Serialize {
        /// The serialiser's message.
        message: String,
    },
}

impl World {
    /// Parses and validates a world file's text; `origin` names it in errors.
    pub fn from_toml_str(text: &str, origin: &str) -> Result<World, WorldFileError> {
        let world: World = toml::from_str(text).map_err(|e| WorldFileError::Parse {
            origin: origin.to_owned(),
            message: e.to_string().trim_end().to_owned(),
        })?;
        world.validate().map_err(|source| WorldFileError::Invalid {
            origin: origin.to_owned(),
            source,
        })?;
        Ok(world)
    }

    /// Reads, parses and validates a world file.
    pub fn load(path: impl AsRef<Path>) -> Result<World, WorldFileError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|source| WorldFileError::Io {
            path: path.to_owned(),
            source,
        })?;
        World::from_toml_str(&text, &path.display().to_string())
    }

    /// The world as a world file's text (parses back to an equal world).
    pub fn to_toml(&self) -> Result<String, WorldFileError> {
        let body = toml::to_string(self).map_err(|e| WorldFileError::Serialize {
            message: e.to_string(),
        })?;
        Ok(format!(
            "# truthcart world file (format: sim::world_file). Environment frame E:\n\
             # x West, y South, z up, metres.\n{body}"
        ))
    }

    /// Writes the world file.
    pub fn save(&self, path: impl AsRef<Path>) -> Result<(), WorldFileError> {
        let path = path.as_ref();
        std::fs::write(path, self.to_toml()?).map_err(|source| WorldFileError::Io {
            path: path.to_owned(),
            source,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_world_round_trips_through_toml() {
        let w = World::thesis_hallway();
        let text = w.to_toml().expect("serialise");
        let back = World::from_toml_str(&text, "default.toml").expect("parse back");
        assert_eq!(back, w);
    }

    #[test]
    fn unknown_keys_are_named_with_their_line() {
        let text = World::thesis_hallway()
            .to_toml()
            .expect("serialise")
            .replacen("[[walls]]\n", "[[walls]]\nthickness_m = 0.1\n", 1);
        let e = World::from_toml_str(&text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("w.toml") && e.contains("thickness_m"), "{e}");
        assert!(e.contains("line"), "{e}");
    }

    #[test]
    fn invalid_geometry_names_file_and_item() {
        let mut w = World::thesis_hallway();
        w.markers[3].id = 1;
        let text = w.to_toml().expect("serialise");
        let e = World::from_toml_str(&text, "w.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("world file w.toml: marker 1 is listed twice"),
            "{e}"
        );
    }
}
