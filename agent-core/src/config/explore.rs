//! Exploration: what the robot executes instead of its driver's action, and how often.

use serde::{Deserialize, Serialize};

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

/// Advice-guided exploration (docs/paper-facts.md#learning) and its eps schedule.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExploreConfig {
    /// Exploration on/off (docs/paper-facts.md#learning; off in evaluation). `AgentConfig::eval`
    /// turns it off regardless.
    pub on: bool,
    /// What the exploration step executes (`Advice`: a^j, the paper's CMA-SA&CC; `Random`: a
    /// uniform action, for the baselines).
    pub with: ExploreWith,
    /// Initial exploration probability eps (the advisor drives with probability eps).
    pub eps0: f32,
    /// eps is multiplied by this after every finished episode (increase factor delta = 0.99,
    /// docs/paper-facts.md#learning; 0.97 for env1, Algorithm 2 "increase factor").
    pub decay: f32,
    /// Lower bound of eps.
    pub eps_min: f32,
}

impl Default for ExploreConfig {
    fn default() -> Self {
        Self::DEFAULT
    }
}

impl ExploreConfig {
    /// The defaults (docs/paper-facts.md#learning), usable in `const` context.
    /// The defaults with the part switched off: no exploration.
    pub const OFF: ExploreConfig = ExploreConfig {
        on: false,
        ..Self::DEFAULT
    };

    pub const DEFAULT: ExploreConfig = ExploreConfig {
        on: true,
        with: ExploreWith::Advice,
        eps0: 1.0,
        decay: 0.99,
        eps_min: 0.05,
    };
}
