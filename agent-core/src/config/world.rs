//! The facts the world owns: the robot's body, sensor and episodes.

use serde::{Deserialize, Serialize};

/// What the simulated or real world defines: the robot takes these as given. One definition per
/// fact: sim-host builds it from its `[sim]` config (`SimConfig::world`), the firmware's defaults
/// are the real robot's.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct WorldConfig {
    /// Control period, s (docs/paper-facts.md#robot: 0.25 s).
    pub control_period_s: f32,
    /// Lidar maximum range, m (docs/paper-facts.md#lidar: 3.5 m).
    pub max_range: f32,
    /// Goal reached distance, m (docs/paper-facts.md#episodes: 0.3 m).
    pub goal_radius: f32,
    /// Collision distance, m (docs/paper-facts.md#episodes: 0.18 m); used only for the reward's sanity.
    pub collision_range: f32,
    /// Episode length in steps (paper Sec. IV-A: 500).
    pub episode_steps: u32,
}

impl Default for WorldConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl WorldConfig {
    /// The defaults (paper and docs/paper-facts.md), usable in `const` context.
    pub const DEFAULT: WorldConfig = WorldConfig {
        control_period_s: 0.25,
        max_range: 3.5,
        goal_radius: 0.3,
        collision_range: 0.18,
        episode_steps: 500,
    };
}
