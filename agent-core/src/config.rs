//! Every constant the robot uses, with its source (paper equation / section, or
//! `docs/paper-facts.md` where the paper is silent), and the switches for every
//! deviation from the paper (listed in `docs/agent-core.md`, "Deviations").

use serde::{Deserialize, Serialize};
use shared::AuthKey;

/// What chooses the action before the collision controller.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum Driver {
    /// The actor pi(s_t) (Algorithm 1, line 5); falls back to the self-advice action until a policy
    /// has arrived.
    Policy,
    /// The self-advice action a^j (Phase 2) drives the robot (the rule-based advisor on its own).
    Advice,
    /// A simple go-to-goal controller that ignores obstacles and the policy (tests, benchmarks).
    ScriptedGoToGoal,
    /// The ORCA baseline (van den Berg et al., optimal reciprocal collision avoidance). A host-side
    /// baseline, not robot firmware: the host (sim-host `orca`) replaces the action with ORCA's;
    /// agent-core itself drives as `ScriptedGoToGoal` (what a robot running this firmware alone does).
    Orca,
    /// A uniformly random action every step, from the exploration RNG (seeded by `seed`): the
    /// chance baseline of `host-trainer eval --driver random`.
    Random,
}

/// What exploration executes, with probability eps, instead of the driver's action.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub enum ExploreWith {
    /// The self-advice action a^j: advice-guided exploration (CMA-SA&CC; docs/paper-facts.md#learning
    /// "Learning": the rule-based advisor drives the robot early in training).
    Advice,
    /// A uniformly random action (epsilon-greedy with the same eps schedule): the exploration of
    /// the baselines MADPG-TDEC [25] and STAPP [24], which have no self-advice module.
    Random,
}

/// Linear and angular velocity of each Table I action (one definition: [`shared::actions`]).
pub use shared::actions::ACTIONS;

/// Reward constants (docs/paper-facts.md#reward).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Scale of the progress term (e^{-d_prev} - e^{-d}) / (e^{-(d0-0.3)} - 1) * 300.
    pub progress_scale: f32,
    /// Scale of the heading term (cos of the heading error, * 15).
    pub heading_scale: f32,
    /// Penalty when the minimum beam is below `near_obstacle_range` (-5).
    pub near_obstacle_penalty: f32,
    /// Range for the near-obstacle penalty, metres (0.25).
    pub near_obstacle_range: f32,
    /// Reward for reaching the goal (+1000).
    pub goal_reward: f32,
    /// Largest time bonus added to the goal reward (+100, decreasing linearly over the episode).
    pub goal_time_bonus: f32,
    /// Reward on collision (-1000).
    pub collision_reward: f32,
    /// Deviation switch: the code's advice bonus (not in the paper).
    pub advice_bonus: bool,
    /// Advice bonus when the executed action equals the advised straight action (+40).
    pub advice_bonus_straight: f32,
    /// Advice bonus when the executed action equals an advised turn (+10).
    pub advice_bonus_turn: f32,
    /// Advice penalty when the executed action differs from the advised one (-10).
    pub advice_penalty: f32,
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl RewardConfig {
    /// The defaults (docs/paper-facts.md#reward), usable in `const` context.
    pub const DEFAULT: RewardConfig = RewardConfig {
        progress_scale: 300.0,
        heading_scale: 15.0,
        near_obstacle_penalty: -5.0,
        near_obstacle_range: 0.25,
        goal_reward: 1000.0,
        goal_time_bonus: 100.0,
        collision_reward: -1000.0,
        advice_bonus: false,
        advice_bonus_straight: 40.0,
        advice_bonus_turn: 10.0,
        advice_penalty: -10.0,
    };
}

/// The robot's configuration.
/// Serde: TOML/JSON embed it (e.g. the `[agent]` section of an experiment file); every field has
/// a default; the auth key is never (de)serialised (it is set by the process that owns the run).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct AgentConfig {
    /// This robot's id (index in the team); also the `target` it accepts policies for.
    pub robot_id: u16,
    /// Run id expected in every envelope (frames of other runs are dropped).
    pub run_id: u64,
    /// The run's key for HMAC-SHA256 on policy and map frames; `None` drops all of them.
    #[serde(skip)]
    pub auth_key: Option<AuthKey>,
    /// What picks the action before the collision controller.
    pub driver: Driver,
    /// Phase 3 collision controller on/off (paper: on).
    pub collision_controller: bool,
    /// Phase 2 self-advice on/off (paper: on). Off: a^j is the driver's own action and no map/A* runs.
    pub self_advice: bool,
    /// Advice-guided exploration on/off (docs/paper-facts.md#learning; off in evaluation).
    pub explore: bool,
    /// What the exploration step executes (`Advice`: a^j, the paper's CMA-SA&CC; `Random`: a
    /// uniform action, for the baselines).
    pub explore_with: ExploreWith,
    /// Evaluation mode: no exploration regardless of `explore`.
    pub eval: bool,
    /// Initial exploration probability eps (the advisor drives with probability eps).
    pub explore_eps0: f32,
    /// eps is multiplied by this after every finished episode (increase factor delta = 0.99,
    /// docs/paper-facts.md#learning; 0.97 for env1, Algorithm 2 "increase factor").
    pub explore_decay: f32,
    /// Lower bound of eps.
    pub explore_eps_min: f32,
    /// Seed of the exploration RNG (xorshift).
    pub seed: u64,
    /// Control period, s (docs/paper-facts.md#robot: 0.25 s).
    pub control_period_s: f32,
    /// Prediction horizon t_a, s (paper Eq. 16, 20; docs/paper-facts.md#collision-controller: 0.2 s).
    pub t_a: f32,
    /// Safe distance between predicted positions that triggers the controller, m (Phase 3, line 15;
    /// docs/paper-facts.md#collision-controller: 0.8 m).
    pub safe_distance: f32,
    /// A neighbour not heard for this many steps is forgotten.
    pub neighbour_timeout_steps: u32,
    /// Lidar maximum range, m (docs/paper-facts.md#lidar: 3.5 m).
    pub max_range: f32,
    /// Goal reached distance, m (docs/paper-facts.md#episodes: 0.3 m).
    pub goal_radius: f32,
    /// Collision distance, m (docs/paper-facts.md#episodes: 0.18 m); used only for the reward's sanity.
    pub collision_range: f32,
    /// Episode length in steps (paper Sec. IV-A: 500).
    pub episode_steps: u32,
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
    /// Radius (m) of the temporary obstacle painted at a neighbour's predicted position
    /// (robot body 0.105 m, Sec. IV-A).
    pub neighbour_radius_m: f32,
    /// Self-advice: switch to driving_straight when the minimum beam exceeds this (0.20 m).
    pub straight_min_beam: f32,
    /// Self-advice: back to follow_the_path when the minimum beam is at most this (0.667 m).
    pub follow_min_beam: f32,
    /// Self-advice: headings errors of at least this pick the half-speed turn (10 degrees).
    pub turn_threshold_rad: f32,
    /// Self-advice: index of the path point to steer to (a little ahead of the robot).
    pub lookahead_cells: u8,
    /// Self-advice: A* runs at least every this many steps while the kept path stays valid (it
    /// always runs when the goal cell or window changed, the path got blocked or the robot left
    /// it). 1 = A* every step, as the paper. Deviation (MCU budget), docs/agent-core.md.
    pub replan_every: u16,
    /// Self-advice: the inflation radius (`inflate_cells`) is measured from the obstacle cell's
    /// edge, not its centre, so every cell left free keeps the robot's centre at least
    /// `inflate_cells * cell_m` (0.225 m > the 0.18 m collision distance) from the obstacle.
    /// false = centre-to-centre disc (a free cell's centre can then be 0.16 m from a wall edge).
    /// Deviation (the reference code's cell-centre inflation clips corners), docs/agent-core.md.
    pub inflate_from_edge: bool,
    /// Self-advice: "the line to the goal is free" also needs every lidar hit point between the
    /// robot and the goal to be at least this far (m) from that line (a body-wide corridor), not
    /// only the three beams nearest the goal bearing to reach past the goal (15 degrees apart,
    /// they miss a corner beside the line). 0 = the three-beam test only. Deviation, see
    /// docs/agent-core.md.
    pub line_clearance_m: f32,
    /// Self-advice: an advised action whose pose after one control period would be closer than
    /// this (m) to a lidar hit point is replaced by the action keeping the largest clearance
    /// (`self_advice::keep_clear`). 0 = off (the state machine's action as is). Deviation (every
    /// action moves forward, so turning toward a path point behind the robot near a wall hits
    /// it), docs/agent-core.md.
    pub advice_clearance_m: f32,
    /// Self-advice: plan over the coarse global grid built from the received map tiles (the
    /// known map), then over the patch toward where the coarse path leaves it
    /// (`global_plan`). false = the paper: A* on the patch only, to the goal clamped into it.
    /// Deviation (the patch, 2.4-4.8 m, cannot route around a longer wall), docs/agent-core.md.
    pub global_plan: bool,
    /// Map cells per side of a coarse global cell (4 x 0.075 m = 0.3 m); 0 = no coarse grid.
    pub global_cell_cells: u8,
    /// Reward constants.
    pub reward: RewardConfig,
    // --- Phase 3 static-obstacle guard. ---
    /// Phase 3 also guards static obstacles: when the executed action's position after
    /// `cc_wall_horizon_s` would come closer than this (m) to a lidar hit point, the collision
    /// controller replaces it by Phase 3's kNN choice (the action farthest from the nearest
    /// point), for every robot (walls need no priority). 0 = off: the paper's controller, which
    /// acts only on predicted robot-robot conflicts. Default 0.26 m: the collision distance
    /// 0.18 m plus 0.08 m, the turning radius of the sharpest turn (0.12 m/s, 1.5 rad/s). Deviation
    /// (97-98 % of the test collisions were the policy driving into wall ends with the
    /// controller idle), docs/agent-core.md and docs/experiments.md ("Why tests fail").
    pub cc_wall_clearance_m: f32,
    /// Horizon (s) of the static-obstacle guard's prediction (default 0.5 s, two control
    /// periods). The guard predicts with the action alone (the sim and the robot execute it
    /// alone), not with Eq. 11-12's average with the previous action.
    pub cc_wall_horizon_s: f32,
    // --- Safety shield (`crate::shield`), checks the executed action last. ---
    /// The shield: before the robot executes any action (policy, advice, exploration, collision
    /// controller), it is checked against the lidar hit points and the neighbours' forecasts and
    /// replaced by the safe action closest to it when it would come within `collision_range` plus
    /// `shield_margin_m` (rule: `shield` module doc). false = the paper's behaviour. Deviation
    /// (every collision of a trained policy on unseen maps was an action nothing checked),
    /// docs/agent-core.md. With the shield on, the static-obstacle guard (`cc_wall_*`) is off.
    pub shield: bool,
    /// The shield's margin (m) on top of `collision_range` (default 0.04 m: covers the lidar's
    /// 15-degree beam spacing, where a wall between two hit points is up to a few cm nearer than
    /// both, and a neighbour turning off its forecast line).
    pub shield_margin_m: f32,
    /// How far ahead (s) the shield extrapolates the neighbours' forecasts: the action's arc is
    /// checked against their positions at the same times, the escape circle after it against their
    /// path up to this time (default 0.5 s, two control periods; at least one control period is
    /// used).
    pub shield_horizon_s: f32,
    /// The shield counts the map patch's occupied cells (earlier scans' hits, the known map's
    /// tiles) as obstacles beside the current scan's hit points (default true; `shield` module
    /// doc). false: the scan's hit points alone (a smaller step on the MCU).
    pub shield_map: bool,
    /// The shield may rotate the robot in place (v = 0 at Table I's sharpest turn rate) where no
    /// Table I action is safe (default true; `shield` module doc). Table I has no zero-speed
    /// action: without it the sharpest turn (0.12 m/s) is the nearest to stopping, and a robot
    /// boxed in by walls or neighbours keeps moving. false: Table I actions only.
    pub shield_rotate: bool,
}

impl Default for AgentConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl AgentConfig {
    /// The defaults (paper and docs/paper-facts.md), usable in `const` context (firmware statics).
    pub const DEFAULT: AgentConfig = AgentConfig {
        robot_id: 0,
        run_id: 0,
        auth_key: None,
        driver: Driver::Policy,
        collision_controller: true,
        self_advice: true,
        explore: true,
        explore_with: ExploreWith::Advice,
        eval: false,
        explore_eps0: 1.0,
        explore_decay: 0.99,
        explore_eps_min: 0.05,
        seed: 1,
        control_period_s: 0.25,
        t_a: 0.2,
        safe_distance: 0.8,
        neighbour_timeout_steps: 4,
        max_range: 3.5,
        goal_radius: 0.3,
        collision_range: 0.18,
        episode_steps: 500,
        cell_m: 0.075,
        c_f: 1,
        c_o: 50,
        c_t: 8,
        occ_ratio: 7,
        inflate_cells: 3,
        neighbour_radius_m: 0.105,
        straight_min_beam: 0.20,
        follow_min_beam: 0.667,
        turn_threshold_rad: 10.0 * core::f32::consts::PI / 180.0,
        lookahead_cells: 4,
        replan_every: crate::self_advice::REPLAN_EVERY,
        inflate_from_edge: true,
        line_clearance_m: 0.25,
        advice_clearance_m: 0.22,
        global_plan: false,
        global_cell_cells: 4,
        reward: RewardConfig::DEFAULT,
        cc_wall_clearance_m: 0.26,
        cc_wall_horizon_s: 0.5,
        shield: false,
        shield_margin_m: 0.04,
        shield_horizon_s: 0.5,
        shield_map: true,
        shield_rotate: true,
    };
}
