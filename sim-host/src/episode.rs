//! Episodes and goals (paper Sec. IV-A; docs/paper-facts.md#episodes).
//!
//! An episode ends after 500 steps or on a collision; reaching a goal (closer
//! than 0.3 m) draws a new goal and the episode goes on. Goals are drawn
//! uniformly from the map's list, never the same twice in a row, after the
//! map's first goal (Env1: (0, 0)). Each robot draws from the goals inside its
//! own free region, from its own RNG stream.
//!
//! Multi-robot reset rule ([`ResetRule`]): by default a robot whose episode
//! ends is reset alone (back to its start pose, or to a sampled free pose when
//! another robot is standing there), so one robot's crash does not cut short the
//! other robots' episodes — with 256 robots a team reset would fire almost every
//! step. `Team` resets every robot when any one's episode ends (the two-robot
//! Gazebo setting of the authors' code).

use crate::geometry::Vec2;
use crate::rng::Rng;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum ResetRule {
    /// Only the robot whose episode ended is reset.
    #[default]
    PerRobot,
    /// All robots are reset when any robot's episode ends.
    Team,
}

/// How many goal attempts a robot makes (`sim.attempts`).
///
/// The paper's tests (Sec. V-B) are continuous: a robot that reaches its goal gets the next one
/// and drives on, so in a swap scene the robots that arrive first drive back against those still on
/// their way. `Once` (deviation, a test mode; docs/sim.md, "One attempt per robot") measures a flow
/// on its own: each robot makes one attempt, and when it ends (goal, collision or step limit) the
/// robot leaves the world, as if it drove off through a hatch: it stands still far outside the map,
/// where no robot, beam or radio reaches it, and makes no further attempt. Episode resets
/// ([`ResetRule`]) do not apply to it.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Attempts {
    /// Goal after goal for as long as the run lasts (the paper's tests; training).
    #[default]
    Repeat,
    /// One attempt per robot, after which it leaves the world.
    Once,
}

/// What the `sim.episode_steps` limit counts from.
///
/// The paper (Sec. IV-A) ends a training episode after 500 steps, goals or not. Its tests
/// (Sec. V-B) are continuous runs of five minutes with random goals, not cut into episodes; cutting
/// them would end, as a timeout, an attempt that began a few steps earlier after a goal (with
/// 1200-step runs two such cuts per robot per run, capping two robots at goals / (goals + 4)).
/// `eval` therefore limits each goal attempt instead: a timeout means `episode_steps` steps
/// without reaching the current goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum LimitFrom {
    /// From the episode's start (paper Sec. IV-A; training).
    #[default]
    Episode,
    /// From the assignment of the current goal: a goal restarts the count (eval's default).
    Attempt,
}

impl LimitFrom {
    /// The config / command-line spelling (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            LimitFrom::Episode => "episode",
            LimitFrom::Attempt => "attempt",
        }
    }
}

impl core::str::FromStr for LimitFrom {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [LimitFrom::Attempt, LimitFrom::Episode]
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                format!(
                    "{s:?}: `attempt` (the limit per goal attempt, the test protocol) or `episode` \
                     (per episode, the training rule) accepted"
                )
            })
    }
}

/// How many steps a goal attempt may take before it times out.
///
/// The paper's 500-step limit (Sec. IV-A) covers 500 x 0.25 s x 0.15 m/s = 18.75 m at full speed
/// (the straight action's speed, `crate::body::ACTIONS`): enough in the 4.7 m arenas of the paper,
/// but not for a goal 40 m away on a large map, where every such attempt would time out whatever
/// the policy. `Path` scales the limit with the shortest collision-free path to the goal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum AttemptLimit {
    /// `episode_steps` for every attempt (paper Sec. IV-A).
    #[default]
    Fixed,
    /// `episode_steps` where the shortest free path from the robot to its goal is at most the
    /// distance `episode_steps` full-speed steps cover; beyond, the limit grows in proportion to
    /// the path length (deviation, docs/sim.md). Applies to goal attempts (`limit_from =
    /// attempt`); training's episodes (`limit_from = episode`) keep `episode_steps`.
    Path,
}

impl AttemptLimit {
    /// The config / command-line spelling (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            AttemptLimit::Fixed => "fixed",
            AttemptLimit::Path => "path",
        }
    }

    /// Metres `episode_steps` steps cover at full speed (18.75 m for 500 steps).
    pub fn full_speed_distance(episode_steps: u32) -> f32 {
        let v = crate::body::ACTIONS
            .iter()
            .map(|a| a.0)
            .fold(0.0f32, f32::max);
        episode_steps as f32 * v * crate::body::CONTROL_PERIOD
    }

    /// The step limit of an attempt whose shortest free path to the goal is `path_m` metres
    /// (`None`: unknown, e.g. the goal is not reachable on the grid: `episode_steps`). The sim
    /// passes the path times `SimConfig::attempt_slack`, so a slack of 2 allows twice the
    /// full-speed time where that is more than `episode_steps`.
    pub fn steps(self, episode_steps: u32, path_m: Option<f32>) -> u32 {
        let full = Self::full_speed_distance(episode_steps);
        match (self, path_m) {
            (AttemptLimit::Path, Some(l)) if l.is_finite() && l > full && full > 0.0 => {
                let scaled = (episode_steps as f64 * l as f64 / full as f64).ceil();
                scaled.min(u32::MAX as f64) as u32
            }
            _ => episode_steps,
        }
    }
}

impl core::str::FromStr for AttemptLimit {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [AttemptLimit::Fixed, AttemptLimit::Path]
            .into_iter()
            .find(|l| l.name() == s)
            .ok_or_else(|| {
                format!(
                    "{s:?}: `fixed` (episode_steps for every attempt, the paper's rule) or `path` \
                     (scaled with the shortest free path to the goal) accepted"
                )
            })
    }
}

/// Where a robot's goals come from.
#[derive(Debug, Clone)]
pub struct GoalPicker {
    /// The map's goals in this robot's region; empty: sample in free space.
    list: Vec<Vec2>,
    first: Option<Vec2>,
    last: Option<usize>,
}

impl GoalPicker {
    pub fn new(list: Vec<Vec2>, first: Option<Vec2>) -> GoalPicker {
        GoalPicker {
            list,
            first,
            last: None,
        }
    }

    pub fn uses_list(&self) -> bool {
        !self.list.is_empty()
    }

    /// The next goal from the list; `None` when the list is empty (caller samples).
    pub fn next(&mut self, rng: &mut Rng) -> Option<Vec2> {
        if let Some(f) = self.first.take() {
            self.last = self.list.iter().position(|g| *g == f);
            return Some(f);
        }
        let n = self.list.len();
        match (n, self.last) {
            (0, _) => None,
            (1, _) => Some(self.list[0]),
            (_, Some(last)) => {
                // Uniform over the other n - 1 goals.
                let mut k = rng.below(n - 1);
                if k >= last {
                    k += 1;
                }
                self.last = Some(k);
                Some(self.list[k])
            }
            (_, None) => {
                let k = rng.below(n);
                self.last = Some(k);
                Some(self.list[k])
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::v2;

    #[test]
    fn attempt_limit_scales_only_beyond_the_full_speed_distance() {
        // 500 steps x 0.25 s x 0.15 m/s.
        assert!((AttemptLimit::full_speed_distance(500) - 18.75).abs() < 1e-4);
        let p = AttemptLimit::Path;
        assert_eq!(p.steps(500, Some(8.0)), 500);
        assert_eq!(p.steps(500, Some(18.75)), 500);
        // A 40 m path: 500 x 40 / 18.75 = 1066.7 steps.
        assert_eq!(p.steps(500, Some(40.0)), 1067);
        assert_eq!(p.steps(500, None), 500);
        assert_eq!(p.steps(500, Some(f32::NAN)), 500);
        assert_eq!(AttemptLimit::Fixed.steps(500, Some(40.0)), 500);
        assert_eq!("path".parse::<AttemptLimit>(), Ok(AttemptLimit::Path));
        assert!("paths"
            .parse::<AttemptLimit>()
            .unwrap_err()
            .contains("fixed"));
    }

    #[test]
    fn first_goal_then_uniform_never_twice_in_a_row() {
        let list: Vec<Vec2> = (0..18).map(|i| v2(i as f32, 0.0)).collect();
        let mut g = GoalPicker::new(list.clone(), Some(v2(1.0, 0.0)));
        let mut rng = Rng::new(5);
        assert_eq!(g.next(&mut rng), Some(v2(1.0, 0.0)));
        let mut prev = v2(1.0, 0.0);
        let mut counts = [0usize; 18];
        for _ in 0..18000 {
            let n = g.next(&mut rng).unwrap();
            assert_ne!(n, prev);
            counts[n.x as usize] += 1;
            prev = n;
        }
        // Roughly uniform: each goal about 1000 times.
        assert!(
            counts.iter().all(|&c| (800..1200).contains(&c)),
            "{counts:?}"
        );
        assert_eq!(GoalPicker::new(vec![], None).next(&mut rng), None);
    }
}
