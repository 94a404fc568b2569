//! Phase 2: self-advice (the rule-based advisor over A* on the map patch).

use serde::{Deserialize, Serialize};

/// Phase 2 self-advice.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AdviceConfig {
    /// Phase 2 self-advice on/off (paper: on). Off: a^j is the driver's own action and no map/A* runs.
    pub on: bool,
    /// Switch to driving_straight when the minimum beam exceeds this (0.20 m).
    pub straight_min_beam: f32,
    /// Back to follow_the_path when the minimum beam is at most this (0.667 m).
    pub follow_min_beam: f32,
    /// Headings errors of at least this pick the half-speed turn (10 degrees).
    pub turn_threshold_rad: f32,
    /// Index of the path point to steer to (a little ahead of the robot).
    pub lookahead_cells: u8,
    /// A* runs at least every this many steps while the kept path stays valid (it always runs
    /// when the goal cell or window changed, the path got blocked or the robot left it). 1 = A*
    /// every step, as the paper. Deviation (MCU budget), docs/agent-core.md.
    pub replan_every: u16,
    /// "The line to the goal is free" also needs every lidar hit point between the robot and the
    /// goal to be at least this far (m) from that line (a body-wide corridor), not only the three
    /// beams nearest the goal bearing to reach past the goal (15 degrees apart, they miss a corner
    /// beside the line). 0 = the three-beam test only. Deviation, see docs/agent-core.md.
    pub line_clearance_m: f32,
    /// An advised action whose pose after one control period would be closer than this (m) to a
    /// lidar hit point is replaced by the action keeping the largest clearance
    /// (`self_advice::keep_clear`). 0 = off (the state machine's action as is). Deviation (every
    /// action moves forward, so turning toward a path point behind the robot near a wall hits
    /// it), docs/agent-core.md.
    pub clearance_m: f32,
    /// Plan over the coarse global grid built from the received map tiles (the known map), then
    /// over the patch toward where the coarse path leaves it (`global_plan`). false = the paper:
    /// A* on the patch only, to the goal clamped into it. Deviation (the patch, 2.4-4.8 m, cannot
    /// route around a longer wall), docs/agent-core.md.
    pub global_plan: bool,
    /// With `global_plan`: the observation's heading entry (s_t[24]) and the reward's heading term
    /// use the bearing to the global route's waypoint (where the coarse path leaves the patch, the
    /// aim the patch's A* plans to) instead of the straight line to the goal. false = the paper:
    /// both face the goal. Deviation (on a large map the straight-line bearing points into walls
    /// the route goes around; the actor, unlike the advisor, would not know the route),
    /// docs/agent-core.md.
    pub route_heading: bool,
    /// Advice when the policy is stuck (`crate::stuck`): in tests and deployment (`eval`), a
    /// robot driven by its policy that has not come `stuck_progress_m` nearer its goal in this
    /// many steps executes self-advice's action a^j for as many steps; training (and the trainer's
    /// validation, which ranks the policies themselves) never does. 0 = off (the default: the
    /// paper's robot executes its policy). Deviation, docs/agent-core.md ("Advice when stuck").
    pub stuck_steps: u16,
    /// Progress toward the goal (m) that restarts the stuck count (default 0.3 m, as for
    /// stand-offs: more than a sharpest-turn circle's 0.16 m).
    pub stuck_progress_m: f32,
    /// A step with a neighbour's predicted position nearer than this (m) does not count toward
    /// `stuck_steps`: a robot held up by a crowd is not a stuck policy, and the advisor, which
    /// plans around walls only, does no better in a jam. 0 = every step counts (the default).
    pub stuck_crowd_m: f32,
}

impl Default for AdviceConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl AdviceConfig {
    /// The defaults (paper Phase 2, docs/paper-facts.md#self-advice), usable in `const` context.
    /// The defaults with the part switched off: self-advice off (a^j is the driver's own action; no map, no A*).
    pub const OFF: AdviceConfig = AdviceConfig {
        on: false,
        ..Self::DEFAULT
    };

    pub const DEFAULT: AdviceConfig = AdviceConfig {
        on: true,
        straight_min_beam: 0.20,
        follow_min_beam: 0.667,
        turn_threshold_rad: 10.0 * core::f32::consts::PI / 180.0,
        lookahead_cells: 4,
        replan_every: crate::self_advice::REPLAN_EVERY,
        line_clearance_m: 0.25,
        clearance_m: 0.22,
        global_plan: false,
        route_heading: false,
        stuck_steps: 0,
        stuck_progress_m: 0.3,
        stuck_crowd_m: 0.0,
    };
}
