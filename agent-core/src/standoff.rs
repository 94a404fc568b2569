//! Stand-off detection and breaking (deviation, off in the paper; `CollisionConfig::standoff_steps`,
//! docs/agent-core.md "Stand-offs in crowds").
//!
//! Phase 3's priority tags change only when a robot reaches a goal, so in a doorway or a corridor
//! the robot that holds priority can be held up by the very robots that yield to it (they have no
//! room to clear its way), and both wait until the goal attempt runs out. The rule here breaks
//! such a stand-off by changing the one input of the pairwise rule each robot owns and
//! broadcasts, its tag, so every pair still agrees on who yields ([`crate::collision_controller::
//! yields_to`] is unchanged):
//!
//! - the robot counts the steps in which it met a conflict (it yielded, or a neighbour yielding to
//!   it was in its way) since it last came `standoff_progress_m` nearer its goal;
//! - when the count reaches `standoff_steps`: if a neighbour yielding to it is in its way and its
//!   tag is set, it clears the tag (gives up its priority: the robots in its way, their tags set,
//!   now have priority over it and it gives way, moving off as Phase 3 scores); if it yields with
//!   its tag clear, it sets the tag (takes priority over the robots whose tags are clear); then
//!   it counts afresh.
//!
//! Deterministic (the robot's own history, no random draw), and no robot keeps priority it cannot
//! use, nor yields forever to a robot that cannot pass. Steps without a conflict do not count (a
//! robot held up by walls alone is in no stand-off), and a new goal starts the count afresh. A
//! non-finite goal distance restarts the count and changes nothing.

use crate::collision_controller::Verdict;
use crate::config::CollisionConfig;

/// The robot's stand-off state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StandOff {
    /// Goal distance (m) when the count last started.
    since_m: f32,
    /// Steps with a conflict since then.
    waited: u16,
}

impl Default for StandOff {
    fn default() -> Self {
        Self::new()
    }
}

impl StandOff {
    pub const fn new() -> Self {
        StandOff {
            since_m: f32::INFINITY,
            waited: 0,
        }
    }

    /// Steps with a conflict since the count last started.
    pub fn waited(&self) -> u16 {
        self.waited
    }

    /// A new goal (or episode) at `goal_m` from the robot: the count starts afresh.
    pub fn restart(&mut self, goal_m: f32) {
        *self = StandOff {
            since_m: goal_m,
            ..StandOff::new()
        };
    }

    /// After the step's Phase 3 decision `v`, with the robot's tag (`tag`) and its distance to
    /// its goal now: `Some(new tag)` when a stand-off is broken.
    pub fn update(
        &mut self,
        cfg: &CollisionConfig,
        v: &Verdict,
        tag: bool,
        goal_m: f32,
    ) -> Option<bool> {
        if cfg.standoff_steps == 0 || !goal_m.is_finite() {
            self.restart(goal_m);
            return None;
        }
        if !short_of_progress(goal_m, self.since_m, cfg.standoff_progress_m) {
            self.restart(goal_m);
            return None;
        }
        if v.conflict || v.held {
            self.waited = self.waited.saturating_add(1);
        }
        if self.waited < cfg.standoff_steps {
            return None;
        }
        self.restart(goal_m);
        if v.held && tag {
            Some(false)
        } else if v.conflict && !tag {
            Some(true)
        } else {
            None
        }
    }
}

/// Whether a robot `goal_m` from its goal has not come `progress_m` nearer it than `since_m`
/// (the distance when its count started). A fresh count (`since_m` infinite) and a NaN margin
/// count as progress. Shared by the stand-off count and the stuck count (`crate::stuck`).
pub(crate) fn short_of_progress(goal_m: f32, since_m: f32, progress_m: f32) -> bool {
    matches!(
        goal_m.partial_cmp(&(since_m - progress_m)),
        Some(core::cmp::Ordering::Greater)
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::collision_controller::Decision;

    fn cfg(steps: u16) -> CollisionConfig {
        CollisionConfig {
            standoff_steps: steps,
            standoff_progress_m: 0.3,
            ..CollisionConfig::DEFAULT
        }
    }

    fn seen(conflict: bool, held: bool) -> Verdict {
        Verdict {
            decision: Decision::Keep,
            conflict,
            held,
        }
    }

    #[test]
    fn a_held_up_priority_robot_gives_up_its_tag_and_a_waiting_one_takes_it() {
        let c = cfg(10);
        let mut s = StandOff::new();
        s.restart(5.0);
        for k in 0..9 {
            assert_eq!(
                s.update(&c, &seen(false, true), true, 5.0 + 0.01 * k as f32),
                None
            );
        }
        assert_eq!(
            s.update(&c, &seen(false, true), true, 5.0),
            Some(false),
            "gives up"
        );
        assert_eq!(s.waited(), 0, "counts afresh");
        // Yielding with the tag clear: takes priority after 10 conflicts.
        for _ in 0..9 {
            assert_eq!(s.update(&c, &seen(true, false), false, 5.0), None);
        }
        assert_eq!(s.update(&c, &seen(true, false), false, 5.0), Some(true));
        // Yielding with the tag set (to a lower id): nothing it can change.
        for _ in 0..30 {
            assert_eq!(s.update(&c, &seen(true, false), true, 5.0), None);
        }
    }

    #[test]
    fn progress_steps_without_conflict_a_new_goal_and_off_reset_or_do_not_count() {
        let c = cfg(10);
        let mut s = StandOff::new();
        s.restart(5.0);
        for _ in 0..9 {
            s.update(&c, &seen(false, true), true, 5.0);
        }
        assert_eq!(
            s.update(&c, &seen(false, true), true, 4.6),
            None,
            "progress"
        );
        assert_eq!(s.waited(), 0);
        for _ in 0..50 {
            assert_eq!(s.update(&c, &seen(false, false), true, 4.6), None);
        }
        for _ in 0..9 {
            s.update(&c, &seen(false, true), true, 4.6);
        }
        s.restart(3.0); // a new goal
        assert_eq!(s.update(&c, &seen(false, true), true, 3.0), None);
        assert_eq!(s.waited(), 1);
        for _ in 0..1000 {
            assert_eq!(s.update(&cfg(0), &seen(true, true), true, 3.0), None, "off");
        }
    }

    #[test]
    fn garbage_distances_and_extreme_settings_never_panic_nor_flip() {
        let mut s = StandOff::new();
        for g in [f32::NAN, f32::INFINITY, f32::NEG_INFINITY, -1.0, f32::MAX] {
            for _ in 0..3 {
                let r = s.update(&cfg(1), &seen(true, true), true, g);
                assert!(r.is_none() || g.is_finite());
            }
        }
        let mut s = StandOff::new();
        s.restart(2.0);
        for _ in 1..u16::MAX {
            assert_eq!(s.update(&cfg(u16::MAX), &seen(true, true), true, 2.0), None);
        }
        // The count saturates at the largest threshold and breaks there.
        let last = s.update(&cfg(u16::MAX), &seen(true, true), true, 2.0);
        assert_eq!(last, Some(false));
        let nan = CollisionConfig {
            standoff_progress_m: f32::NAN,
            ..cfg(1)
        };
        assert_eq!(s.update(&nan, &seen(true, true), true, 2.0), None);
    }
}
