//! Every constant the robot uses, with its source (paper equation / section, or
//! `docs/paper-facts.md` where the paper is silent), and the switches for every
//! deviation from the paper (listed in `docs/agent-core.md`, "Deviations").
//!
//! [`AgentConfig`] holds the robot's identity and driver and one part per concern, each its own
//! type in its own file: [`WorldConfig`] (the world's facts), [`MapConfig`] (Phase 1),
//! [`AdviceConfig`] (Phase 2), [`CollisionConfig`] (Phase 3), [`ExploreConfig`], [`ShieldConfig`]
//! and [`RewardConfig`]. In TOML each part is a sub-table of `[agent]` (`[agent.advice]`, ...).

mod advice;
mod collision;
mod explore;
mod map;
mod reward;
mod shield;
mod world;

pub use advice::AdviceConfig;
pub use collision::{CollisionConfig, YieldFrom};
pub use explore::{ExploreConfig, ExploreWith};
pub use map::MapConfig;
pub use reward::RewardConfig;
pub use shield::ShieldConfig;
pub use world::WorldConfig;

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
    /// The ORCA baseline with a continuous unicycle command (speed 0-0.15 m/s, turn rate up to
    /// 1.5 rad/s, stopping included) instead of the nearest Table I action; host-side as `Orca`.
    OrcaUnicycle,
    /// A uniformly random action every step, from the exploration RNG (seeded by `seed`): the
    /// chance baseline of `host-trainer eval --driver random`.
    Random,
}

/// Linear and angular velocity of each Table I action (one definition: [`shared::actions`]).
pub use shared::actions::ACTIONS;

/// The robot's configuration.
/// Serde: TOML/JSON embed it (e.g. the `[agent]` section of an experiment file, its parts as
/// sub-tables); every field has a default; the auth key is never (de)serialised (it is set by the
/// process that owns the run).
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
    /// Evaluation mode: no exploration regardless of `explore.on`.
    pub eval: bool,
    /// Seed of the exploration RNG (xorshift).
    pub seed: u64,
    /// The world's facts (control period, lidar range, goal and collision distances, episode
    /// length). The world owns them: sim-host sets them from its `[sim]` config, so an experiment
    /// file has no `[agent.world]`.
    pub world: WorldConfig,
    /// Phase 1: the map patch and the coarse global grid.
    pub map: MapConfig,
    /// Phase 2: self-advice.
    pub advice: AdviceConfig,
    /// Phase 3: the collision controller and its static-obstacle guard.
    pub collision: CollisionConfig,
    /// Advice-guided exploration.
    pub explore: ExploreConfig,
    /// The safety shield (checks the executed action last).
    pub shield: ShieldConfig,
    /// Reward constants.
    pub reward: RewardConfig,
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
        eval: false,
        seed: 1,
        world: WorldConfig::DEFAULT,
        map: MapConfig::DEFAULT,
        advice: AdviceConfig::DEFAULT,
        collision: CollisionConfig::DEFAULT,
        explore: ExploreConfig::DEFAULT,
        shield: ShieldConfig::DEFAULT,
        reward: RewardConfig::DEFAULT,
    };
}
