//! The built-in world, the thesis's office hallway loop: `hal/sim/data/thesis_hallway.toml`,
//! compiled in and read through the world-file format.

use super::World;

/// The thesis hallway's world file, compiled in.
const THESIS_HALLWAY_TOML: &str = include_str!("../../data/thesis_hallway.toml");

impl World {
    /// The default world: the thesis's office hallway loop.
    ///
    /// About 2 m wide corridors around a 40 m x 20 m block of rooms (inner walls x -20..20,
    /// y 2.2..22.2; outer walls x -22..22, y 0.2..24.2), with a T-intersection (a dead-end
    /// corridor leaving the south corridor at x = 0 into a lobby with a pillar), an alcove
    /// in the north outer wall and door recesses in the block. The cart starts at (0, 1.2)
    /// heading West (+x) and drives counter-clockwise (left turns), so the block is on its
    /// left and the outer walls on its right, where sensor s1 (yaw -86 deg) looks: markers
    /// 1..24 are on the outer walls, numbered in driving order, at camera height.
    ///
    /// The world is the bundled world file `hal/sim/data/thesis_hallway.toml`, parsed and
    /// validated like any other ([`World::from_toml_str`]); edit it there.
    pub fn thesis_hallway() -> World {
        // The file is compiled in and the crate's tests load it, so a failure here is a bug in
        // this build (a broken edit of the data file), not something a user's input or the
        // machine can cause at run time: there is no error to hand back.
        World::from_toml_str(
            THESIS_HALLWAY_TOML,
            "hal/sim/data/thesis_hallway.toml (built in)",
        )
        .unwrap_or_else(|e| panic!("the bundled thesis hallway does not load: {e}"))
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
}
