//! `SimConfig`: every number of the world, with its source. Embedded as the
//! `[sim]` section of an experiment TOML (unknown keys are errors).

use crate::episode::{AttemptLimit, Attempts, LimitFrom, ResetRule};
use crate::lidar::LidarConfig;
use crate::radio::RadioConfig;
use agent_core::WorldConfig;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct SimConfig {
    /// Steps per episode (paper Sec. IV-A: 500).
    pub episode_steps: u32,
    /// What `episode_steps` counts from: `episode` (paper Sec. IV-A, training) or `attempt` (the
    /// current goal's assignment; `eval` uses it, see [`LimitFrom`]).
    pub limit_from: LimitFrom,
    /// How long a goal attempt may take: `fixed` (`episode_steps`, paper Sec. IV-A) or `path`
    /// (scaled with the shortest free path to the goal beyond 18.75 m; with `limit_from =
    /// attempt` only; see [`AttemptLimit`]).
    pub attempt_limit: AttemptLimit,
    /// With `attempt_limit = path`: how many times the full-speed time of its path an attempt may
    /// take where that exceeds `episode_steps` (1.0, the default: the full-speed time itself beyond
    /// 18.75 m; 2.0: twice it beyond 9.375 m). Deviation switch, see [`AttemptLimit::steps`].
    pub attempt_slack: f32,
    /// How many goal attempts a robot makes: `repeat` (goal after goal, paper Sec. V-B) or `once`
    /// (one, then the robot leaves the world: a test mode, see [`Attempts`]).
    pub attempts: Attempts,
    /// A goal is reached when the robot's centre is closer than this (docs/paper-facts.md#episodes: 0.3 m).
    pub goal_radius: f32,
    /// Collision when a wall or another robot's body is within this of the centre
    /// (docs/paper-facts.md#episodes: 0.18 m).
    pub collision_distance: f32,
    /// Which start set of the map to use (name, or index as a string). Empty: the first.
    pub start_set: String,
    /// Robots beyond the map's starts, and robots whose start is taken at a reset,
    /// are placed at sampled poses this far from any wall (m).
    pub spawn_clearance: f32,
    /// ... and this far from any other robot's centre (m).
    pub spawn_separation: f32,
    /// Which robots a finished episode resets (see `episode.rs`).
    pub reset: ResetRule,
    /// Draw a new goal when a robot is reset (the code keeps the goal: false).
    pub new_goal_on_reset: bool,
    pub lidar: LidarConfig,
    pub radio: RadioConfig,
}

impl Default for SimConfig {
    fn default() -> Self {
        SimConfig {
            episode_steps: 500,
            limit_from: LimitFrom::Episode,
            attempt_limit: AttemptLimit::Fixed,
            attempt_slack: 1.0,
            attempts: Attempts::Repeat,
            goal_radius: 0.3,
            collision_distance: 0.18,
            start_set: String::new(),
            spawn_clearance: 0.3,
            spawn_separation: 0.6,
            reset: ResetRule::PerRobot,
            new_goal_on_reset: false,
            lidar: LidarConfig::default(),
            radio: RadioConfig::default(),
        }
    }
}

impl SimConfig {
    /// The world's facts as the robots take them (agent-core's `WorldConfig`): the one source of
    /// each robot's episode length, goal radius, collision distance, lidar range and control
    /// period ([`crate::body::CONTROL_PERIOD`], the sim's integration step).
    pub fn world(&self) -> WorldConfig {
        WorldConfig {
            control_period_s: crate::body::CONTROL_PERIOD,
            max_range: self.lidar.range,
            goal_radius: self.goal_radius,
            collision_range: self.collision_distance,
            episode_steps: self.episode_steps,
        }
    }

    /// Checks ranges serde cannot; the message names the field and what is accepted.
    pub fn validate(&self) -> Result<(), String> {
        let pos = |v: f32, f: &str| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(format!("sim.{f}: must be a positive number, got {v}"))
            }
        };
        let prob = |v: f32, f: &str| {
            if (0.0..=1.0).contains(&v) {
                Ok(())
            } else {
                Err(format!("sim.{f}: must be a probability in [0, 1], got {v}"))
            }
        };
        if self.episode_steps == 0 {
            return Err("sim.episode_steps: must be at least 1".into());
        }
        if !(self.attempt_slack.is_finite() && self.attempt_slack >= 1.0) {
            return Err(format!(
                "sim.attempt_slack: must be a number >= 1 (times the path's full-speed time), got {}",
                self.attempt_slack
            ));
        }
        pos(self.goal_radius, "goal_radius")?;
        pos(self.collision_distance, "collision_distance")?;
        pos(self.spawn_clearance, "spawn_clearance")?;
        pos(self.spawn_separation, "spawn_separation")?;
        pos(self.lidar.range, "lidar.range")?;
        if !(self.lidar.noise_std.is_finite() && self.lidar.noise_std >= 0.0) {
            return Err("sim.lidar.noise_std: must be >= 0".into());
        }
        prob(self.lidar.dropout, "lidar.dropout")?;
        if !(self.radio.range.is_finite() && self.radio.range >= 0.0) {
            return Err("sim.radio.range: must be >= 0 (metres)".into());
        }
        prob(self.radio.loss, "radio.loss")?;
        if self.radio.delay_steps > 1000 {
            return Err("sim.radio.delay_steps: at most 1000".into());
        }
        Ok(())
    }
}

/// Checks a robot config table read from a file (`table` names it in the message, e.g. `agent`):
/// it may not hold `world`, the world's facts being the sim's (`[sim]` `episode_steps`,
/// `goal_radius`, `collision_distance`, `lidar.range`; [`SimConfig::world`]), so a file cannot
/// state them twice.
pub fn check_agent_table(agent: &toml::Table, table: &str) -> Result<(), String> {
    if agent.contains_key("world") {
        return Err(format!(
            "{table}.world: the world's facts are the sim's: set sim.episode_steps, \
             sim.goal_radius, sim.collision_distance or sim.lidar.range instead (the robots get \
             them from there; the control period is the sim's {} s)",
            crate::body::CONTROL_PERIOD
        ));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn toml_round_trip_defaults_and_unknown_keys() {
        let c: SimConfig =
            toml::from_str("goal_radius = 0.4\n[lidar]\nnoise_std = 0.01\n").unwrap();
        assert_eq!(c.goal_radius, 0.4);
        assert_eq!(c.lidar.noise_std, 0.01);
        assert_eq!(c.episode_steps, 500);
        assert!(toml::from_str::<SimConfig>("goal_radiu = 0.4\n").is_err());
        let s = toml::to_string(&SimConfig::default()).unwrap();
        assert_eq!(
            toml::from_str::<SimConfig>(&s).unwrap(),
            SimConfig::default()
        );
        let bad = SimConfig {
            goal_radius: -1.0,
            ..SimConfig::default()
        };
        assert!(bad.validate().unwrap_err().contains("goal_radius"));
        assert!(SimConfig::default().validate().is_ok());
        for slack in [0.5, f32::NAN, f32::INFINITY] {
            let bad = SimConfig {
                attempt_slack: slack,
                ..SimConfig::default()
            };
            assert!(bad.validate().unwrap_err().contains("sim.attempt_slack"));
        }
    }

    #[test]
    fn a_robot_table_may_not_set_the_world() {
        let t: toml::Table = toml::from_str("[world]\nmax_range = 2.0\n").unwrap();
        let e = check_agent_table(&t, "agent").unwrap_err();
        assert!(
            e.starts_with("agent.world:") && e.contains("sim.lidar.range"),
            "{e}"
        );
        let t: toml::Table = toml::from_str("[shield]\non = true\n").unwrap();
        assert!(check_agent_table(&t, "agent").is_ok());
    }

    #[test]
    fn default_world_is_the_robots_default() {
        assert_eq!(SimConfig::default().world(), WorldConfig::DEFAULT);
        let c: SimConfig = toml::from_str("episode_steps = 300\n[lidar]\nrange = 2.0\n").unwrap();
        let w = c.world();
        assert_eq!((w.episode_steps, w.max_range), (300, 2.0));
    }
}
