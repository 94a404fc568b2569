//! Phase 1: the robot's map patch and the coarse global grid.

use serde::{Deserialize, Serialize};

/// The robot's map (Phase 1, docs/paper-facts.md#phase-1-map) and its inflation for planning.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Map cell size, m (docs/paper-facts.md#phase-1-map: 0.075 m).
    pub cell_m: f32,
    /// Free counter increment per crossed cell (Phase 1, c_f = 1).
    pub c_f: u16,
    /// Occupied counter increment at the hit cell (Phase 1, c_o = 50).
    pub c_o: u16,
    /// Temporary counter increment at the hit cell, decays by 1 per update (Phase 1, c_t = 8).
    pub c_t: u8,
    /// A cell is occupied when occupied / free exceeds this (docs/paper-facts.md#phase-1-map: 7).
    pub occ_ratio: u16,
    /// Obstacle inflation radius in cells (docs/paper-facts.md#self-advice: 3 cells, 0.225 m).
    pub inflate_cells: u8,
    /// The inflation radius (`inflate_cells`) is measured from the obstacle cell's edge, not its
    /// centre, so every cell left free keeps the robot's centre at least `inflate_cells * cell_m`
    /// (0.225 m > the 0.18 m collision distance) from the obstacle. false = centre-to-centre disc
    /// (a free cell's centre can then be 0.16 m from a wall edge). Deviation (the reference code's
    /// cell-centre inflation clips corners), docs/agent-core.md.
    pub inflate_from_edge: bool,
    /// Radius (m) of the temporary obstacle painted at a neighbour's predicted position
    /// (robot body 0.105 m, Sec. IV-A).
    pub neighbour_radius_m: f32,
    /// Map cells per side of a coarse global cell (4 x 0.075 m = 0.3 m); 0 = no coarse grid.
    pub global_cell_cells: u8,
}

impl Default for MapConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl MapConfig {
    /// The defaults (docs/paper-facts.md#phase-1-map, #self-advice), usable in `const` context.
    pub const DEFAULT: MapConfig = MapConfig {
        cell_m: 0.075,
        c_f: 1,
        c_o: 50,
        c_t: 8,
        occ_ratio: 7,
        inflate_cells: 3,
        inflate_from_edge: true,
        neighbour_radius_m: 0.105,
        global_cell_cells: 4,
    };
}
