//! Advice when the policy is stuck (deviation, off in the paper; `AdviceConfig::stuck_steps`,
//! docs/agent-core.md "Advice when stuck").
//!
//! A trained policy can circle or hold still short of its goal until the attempt runs out, while
//! self-advice, which plans over the map, still knows a way. The robot counts the steps since it
//! last came `stuck_progress_m` nearer its goal; at `stuck_steps` it executes a^j for as many
//! steps, then counts afresh from where it is. Deterministic (the robot's own history); a new goal
//! starts the count afresh; a non-finite goal distance restarts it and changes nothing. Steps beside a
//! neighbour (`stuck_crowd_m`) do not count: there the robot waits for the crowd, not for its policy.

use crate::config::AdviceConfig;
use crate::standoff::short_of_progress;

/// The robot's stuck state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stuck {
    /// Goal distance (m) when the count last started.
    since_m: f32,
    /// Steps since then.
    waited: u16,
    /// Steps of advice left.
    follow: u16,
}

impl Default for Stuck {
    fn default() -> Self {
        Self::new()
    }
}

impl Stuck {
    pub const fn new() -> Self {
        Stuck {
            since_m: f32::INFINITY,
            waited: 0,
            follow: 0,
        }
    }

    /// A new goal (or episode) at `goal_m` from the robot: the count starts afresh.
    pub fn restart(&mut self, goal_m: f32) {
        *self = Stuck {
            since_m: goal_m,
            ..Stuck::new()
        };
    }

    /// One step at `goal_m` from the goal, `crowded` when a neighbour is within
    /// `stuck_crowd_m`: true when this step executes a^j.
    pub fn update(&mut self, cfg: &AdviceConfig, goal_m: f32, crowded: bool) -> bool {
        if cfg.stuck_steps == 0 || !goal_m.is_finite() {
            self.restart(goal_m);
            return false;
        }
        if self.follow > 0 {
            self.follow -= 1;
            if self.follow == 0 {
                self.restart(goal_m);
            }
            return true;
        }
        if !short_of_progress(goal_m, self.since_m, cfg.stuck_progress_m) {
            self.restart(goal_m);
            return false;
        }
        // Held up beside a neighbour: the step does not count.
        if crowded {
            return false;
        }
        self.waited = self.waited.saturating_add(1);
        if self.waited >= cfg.stuck_steps {
            self.follow = cfg.stuck_steps - 1;
            if self.follow == 0 {
                self.restart(goal_m);
            }
            return true;
        }
        false
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(steps: u16) -> AdviceConfig {
        AdviceConfig {
            stuck_steps: steps,
            ..AdviceConfig::DEFAULT
        }
    }

    #[test]
    fn a_robot_without_progress_follows_advice_for_as_many_steps() {
        let c = cfg(3);
        let mut s = Stuck::new();
        s.restart(5.0);
        // No progress: steps 1-2 count, step 3 starts three steps of advice, then counting again.
        let follows: [bool; 8] = core::array::from_fn(|_| s.update(&c, 5.0, false));
        assert_eq!(
            follows,
            [false, false, true, true, true, false, false, true]
        );
        // Progress restarts the count.
        let mut s = Stuck::new();
        s.restart(5.0);
        assert!(!s.update(&c, 4.9, false));
        assert!(!s.update(&c, 4.8, false));
        assert!(!s.update(&c, 4.6, false)); // 0.4 m nearer: afresh
        assert!(!s.update(&c, 4.6, false));
        assert!(!s.update(&c, 4.6, false));
        assert!(s.update(&c, 4.6, false));
    }

    #[test]
    fn steps_beside_a_neighbour_do_not_count() {
        let c = cfg(3);
        let mut s = Stuck::new();
        s.restart(5.0);
        // Two free steps, then a crowd for as long as it lasts, then the third free step.
        assert!(!s.update(&c, 5.0, false));
        assert!(!s.update(&c, 5.0, false));
        for _ in 0..100 {
            assert!(!s.update(&c, 5.0, true));
        }
        assert!(s.update(&c, 5.0, false));
        // Advice once begun runs its steps, crowd or not.
        assert!(s.update(&c, 5.0, true));
    }

    #[test]
    fn off_and_garbage_change_nothing() {
        let mut s = Stuck::new();
        for d in [1.0, 1.0, 1.0, 1.0] {
            assert!(!s.update(&cfg(0), d, false));
        }
        for d in [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30, -1e30] {
            let _ = s.update(&cfg(1), d, false);
            let _ = s.update(&cfg(u16::MAX), d, false);
        }
        // After a NaN the count starts afresh at the next finite distance.
        let mut s = Stuck::new();
        assert!(!s.update(&cfg(1), f32::NAN, false));
        assert!(!s.update(&cfg(1), 2.0, false));
        assert!(s.update(&cfg(1), 2.0, false));
    }
}
