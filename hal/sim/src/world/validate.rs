//! Validation: [`World::validate`] checks a whole world (heights, textures, walls, markers,
//! posters, the path) and names the first item that is wrong; [`World::wall_under`] finds the
//! wall a flat item hangs on.

use super::geometry::{cross, dot, point_segment_distance, segment_intersection, sub};
use crate::camera::appearance::MARKER_MARGIN_CELLS;

use super::{
    Marker, Poster, Wall, World, WorldError, MARKER_NORMAL_TOLERANCE_DEG,
    MARKER_ON_WALL_TOLERANCE_M, MIN_SEGMENT_M,
};

impl World {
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
            if !(0.0..=1.0).contains(&t.baseboard_m) {
                return Err(WorldError::Baseboard {
                    id: t.id,
                    baseboard_m: t.baseboard_m,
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
            if let Some(m) = self.marker_under(p) {
                return Err(bad(format!(
                    "it covers marker {} (paper included): a marker's corners are ground truth \
                     and must stay visible",
                    m.id
                )));
            }
        }
        Ok(())
    }

    /// The first marker whose paper (the black square and its white margin) the flat item
    /// `p` overlaps on the same face of the same wall.
    fn marker_under(&self, p: &Poster) -> Option<&Marker> {
        let right = [-p.normal[1], p.normal[0]];
        self.markers.iter().find(|m| {
            let d = sub([m.x_m, m.y_m], [p.x_m, p.y_m]);
            let same_face = dot(m.normal, p.normal) > 0.99 && dot(d, p.normal).abs() < 0.02;
            let half = m.side_m / 2.0
                * (1.0 + 2.0 * MARKER_MARGIN_CELLS / crate::aruco::MARKER_CELLS as f64);
            same_face
                && dot(d, right).abs() < p.width_m / 2.0 + half
                && (m.height_m - p.height_m).abs() < p.tall_m / 2.0 + half
        })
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
}

#[cfg(test)]
mod tests {
    use super::*;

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

        // A door hung over marker 2 (x 6.0 on the outer wall at y 0.2) would hide it.
        let mut w = World::thesis_hallway();
        let door = w
            .posters
            .iter_mut()
            .find(|p| p.kind == crate::world::PosterKind::Door)
            .expect("the hallway has doors");
        (door.x_m, door.y_m, door.normal) = (6.3, 0.2, [0.0, 1.0]);
        let name = door.name.clone();
        let e = w.validate().unwrap_err().to_string();
        assert!(
            e.starts_with(&format!("poster \"{name}\": it covers marker 2")),
            "{e}"
        );

        let mut w = World::thesis_hallway();
        w.textures[1].baseboard_m = 3.0;
        let e = w.validate().unwrap_err().to_string();
        assert!(e.contains("baseboard_m = 3"), "{e}");
    }
}
