//! Phase 3: the collision controller, and its static-obstacle guard.

use serde::{Deserialize, Serialize};

/// Phase 3 collision controller (docs/paper-facts.md#collision-controller).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct CollisionConfig {
    /// Phase 3 collision controller on/off (paper: on).
    pub on: bool,
    /// Prediction horizon t_a, s (paper Eq. 16, 20; docs/paper-facts.md#collision-controller: 0.2 s).
    pub t_a: f32,
    /// Safe distance between predicted positions that triggers the controller, m (Phase 3, line 15;
    /// docs/paper-facts.md#collision-controller: 0.8 m).
    pub safe_distance: f32,
    /// A neighbour not heard for this many steps is forgotten.
    pub neighbour_timeout_steps: u32,
    /// Static-obstacle guard: Phase 3 also guards static obstacles: when the executed action's
    /// position after `wall_horizon_s` would come closer than this (m) to a lidar hit point, the
    /// collision controller replaces it by Phase 3's kNN choice (the action farthest from the
    /// nearest point), for every robot (walls need no priority). 0 = off: the paper's controller,
    /// which acts only on predicted robot-robot conflicts. Default 0.26 m: the collision distance
    /// 0.18 m plus 0.08 m, the turning radius of the sharpest turn (0.12 m/s, 1.5 rad/s).
    /// Deviation (97-98 % of the test collisions were the policy driving into wall ends with the
    /// controller idle), docs/agent-core.md and docs/experiments.md ("Why tests fail").
    pub wall_clearance_m: f32,
    /// Horizon (s) of the static-obstacle guard's prediction (default 0.5 s, two control
    /// periods). The guard predicts with the action alone (the sim and the robot execute it
    /// alone), not with Eq. 11-12's average with the previous action.
    pub wall_horizon_s: f32,
    /// Phase 3 triggers only on a neighbour that closes in: besides the paper's test (predicted
    /// positions within `safe_distance`), the predicted positions must be nearer each other than
    /// the current ones. false = the paper (any neighbour it yields to within the distance). In a
    /// crowd every robot has neighbours within 0.8 m; one driving away or alongside cannot reach
    /// the robot within the horizon, and yielding to it only stops the robot. Deviation,
    /// docs/agent-core.md ("Stand-offs in crowds").
    pub closing_only: bool,
    /// What a yielding robot keeps away from (`collision_controller::YieldFrom`). `All` = the
    /// paper's kNN point set. Deviation, docs/agent-core.md ("Stand-offs in crowds").
    pub yield_from: YieldFrom,
    /// Stand-off detection and breaking (`crate::standoff`): a robot that met a conflict on this
    /// many steps without coming `standoff_progress_m` nearer its goal flips its priority tag:
    /// it gives up its priority when a robot yielding to it is in its way, or takes priority
    /// when it yields with its tag clear. 0 = off: the paper, where the tags change only at
    /// goals. Deviation, docs/agent-core.md ("Stand-offs in crowds").
    pub standoff_steps: u16,
    /// Progress toward the goal (m) that restarts the stand-off count (default 0.3 m: more than
    /// the 0.16 m across a sharpest-turn circle, so a robot circling or turning on the spot while
    /// it waits makes none).
    pub standoff_progress_m: f32,
    /// Passage priority: a robot in a passage of the known map has priority over a robot
    /// outside one (Phase 3's pairwise rule; between two robots both in or both out the tags
    /// decide). A passage is a free coarse cell (`MapConfig::global_cell_cells`, 0.3 m) with
    /// blocked coarse cells on both sides within this many cells (2: a gap of up to 3 free coarse
    /// cells, 0.9-1.2 m as the walls fall on the grid: a door),
    /// or within `passage_grow` cells of one. Needs the known map and global planning
    /// (`AdviceConfig::global_plan`: its coarse grid). 0 = off: the paper's rule. Deviation,
    /// docs/agent-core.md ("Stand-offs in crowds").
    pub passage_reach: u8,
    /// Coarse cells around a passage cell that count as in the passage (1: the robot keeps its
    /// priority in the door's mouth).
    pub passage_grow: u8,
    /// `closing_only` in the open only: a place of the known map with blocked coarse cells on
    /// both sides within this many cells (as `passage_reach`; 4: a free width of up to 7 coarse
    /// cells, about 2 m), or within `closing_only_grow` cells of one, is narrow, and for a pair of
    /// which either robot is in a narrow place the paper's test applies. 0 = `closing_only`
    /// everywhere. In the open, a neighbour driving away or alongside cannot reach the robot;
    /// in a bottleneck, giving way to it early keeps the way clear. Needs the known map and
    /// global planning (`AdviceConfig::global_plan`: its coarse grid). Deviation, docs/agent-core.md
    /// ("Stand-offs in crowds").
    pub closing_only_reach: u8,
    /// Coarse cells around a narrow cell that count as narrow (3: about 1 m, a door's mouth and
    /// the robots queueing at it).
    pub closing_only_grow: u8,
    /// Keep right when giving way: a yielding robot's kNN score of an action (the distance of
    /// its predicted position to the nearest point) gains this many times the action's predicted
    /// displacement to the right of the line from the robot to its goal. Robots that meet then
    /// give way to the same side, each to its own right: crowds crossing in the open circle round
    /// one another instead of waiting face to face, and two flows in a corridor form lanes. 0 =
    /// off: the paper's score; negative: keep left (for fleets that drive on the left). It acts on
    /// the paper's point set (`yield_from = All`). Deviation, docs/agent-core.md ("Stand-offs in
    /// crowds").
    pub keep_right: f32,
}

/// The point set a yielding robot's kNN scoring keeps away from (Phase 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum YieldFrom {
    /// The paper: its lidar hit points and every heard neighbour's current and predicted position.
    All,
    /// The current and predicted positions of the neighbours it yields to within the safe
    /// distance: it gives way to them and leaves the walls and the other robots to the safety
    /// shield. Needs `ShieldConfig::on`; with the shield off it acts as `All`.
    Yielded,
}

impl Default for CollisionConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl CollisionConfig {
    /// The defaults (docs/paper-facts.md#collision-controller), usable in `const` context.
    /// The defaults with the part switched off: no collision controller.
    pub const OFF: CollisionConfig = CollisionConfig {
        on: false,
        ..Self::DEFAULT
    };

    pub const DEFAULT: CollisionConfig = CollisionConfig {
        on: true,
        t_a: 0.2,
        safe_distance: 0.8,
        neighbour_timeout_steps: 4,
        wall_clearance_m: 0.26,
        wall_horizon_s: 0.5,
        closing_only: false,
        yield_from: YieldFrom::All,
        standoff_steps: 0,
        standoff_progress_m: 0.3,
        passage_reach: 0,
        passage_grow: 1,
        closing_only_reach: 0,
        closing_only_grow: 3,
        keep_right: 0.0,
    };
}
