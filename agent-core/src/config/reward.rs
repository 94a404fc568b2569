//! The reward (docs/paper-facts.md#reward).

use serde::{Deserialize, Serialize};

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
