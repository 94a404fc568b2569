//! Phase 2: self-advice. Each step the map patch is updated (own beams, neighbours' predicted
//! positions as temporary obstacles, inflation), A* plans from the robot to the goal, and a
//! three-state machine (reference-facts) returns the advised action a^j:
//!
//! - `FollowThePath`: steer toward the path point `lookahead_cells` ahead (Phase 2, lines 6-8);
//!   switch to `OrientationHeading` when the line to the goal is free and the minimum beam exceeds
//!   0.20 m.
//! - `OrientationHeading`: turn toward the goal (lines 9-11); when the heading error is below 10
//!   degrees switch to `DrivingStraight`; back to `FollowThePath` if the line is no longer free.
//! - `DrivingStraight`: action 2 while the free range toward the goal exceeds the goal distance
//!   (lines 12-18); back to `FollowThePath` when it does not, or when the minimum beam is at most
//!   0.667 m.
//!
//! Headings: |error| >= 10 degrees picks the half-speed turn (actions 1 / 3); below, the action that
//! brings the error closest to zero without overshoot over one control period.

use crate::astar::Astar;
use crate::config::{AgentConfig, ACTIONS};
use crate::map_patch::{MapPatch, PatchParams};
use crate::observation::{goal_distance, heading_error, sanitize_range, wrap_angle};
use shared::{MapTile, Pose2, N_BEAMS};

/// The state machine's state.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum AdviceState {
    FollowThePath,
    OrientationHeading,
    DrivingStraight,
}

/// The action that turns toward `err` (rad): the half-speed turn when |err| >= `threshold`, else the
/// one whose rotation over `dt` gets closest to zero error without overshooting.
pub fn heading_action(err: f32, threshold: f32, dt: f32) -> u8 {
    if !err.is_finite() {
        return 2;
    }
    if libm::fabsf(err) >= threshold {
        return if err > 0.0 { 1 } else { 3 };
    }
    let mut best = (2u8, libm::fabsf(err));
    for (a, (_, w)) in ACTIONS.iter().enumerate() {
        let turn = w * dt;
        let rest = err - turn;
        let overshoot =
            (err > 0.0 && rest < 0.0) || (err < 0.0 && rest > 0.0) || (err == 0.0 && turn != 0.0);
        if !overshoot && libm::fabsf(rest) < best.1 {
            best = (a as u8, libm::fabsf(rest));
        }
    }
    best.0
}

/// Range of the beam closest to the bearing `rel` (rad, robot frame) and its two neighbours (the
/// narrowest of the three, so the free corridor is about a body wide).
pub fn free_range_toward(ranges: &[f32; N_BEAMS], rel: f32, max_range: f32) -> f32 {
    let step = 2.0 * core::f32::consts::PI / N_BEAMS as f32;
    if !rel.is_finite() {
        return 0.0;
    }
    let mut k = libm::roundf(wrap_angle(rel) / step) as i32;
    k = k.rem_euclid(N_BEAMS as i32);
    let mut r = max_range;
    for d in [-1, 0, 1] {
        let i = (k + d).rem_euclid(N_BEAMS as i32) as usize;
        r = r.min(sanitize_range(ranges[i], max_range));
    }
    r
}

/// The self-advice module with its patch and planner storage (`S x S` cells).
pub struct SelfAdvice<const S: usize> {
    pub patch: MapPatch<S>,
    astar: Astar<S>,
    pub state: AdviceState,
    /// Whether the last plan found a path (for tests and counters).
    pub last_plan_ok: bool,
}

impl<const S: usize> Default for SelfAdvice<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> SelfAdvice<S> {
    pub const fn new() -> Self {
        SelfAdvice {
            patch: MapPatch::new(),
            astar: Astar::new(),
            state: AdviceState::FollowThePath,
            last_plan_ok: false,
        }
    }

    /// New episode: the state machine restarts, the map is kept (it is the same world).
    pub fn reset(&mut self) {
        self.state = AdviceState::FollowThePath;
    }

    pub fn on_tile(&mut self, t: &MapTile) {
        self.patch.apply_tile(t);
    }

    fn params(cfg: &AgentConfig) -> PatchParams {
        PatchParams {
            cell_m: cfg.cell_m,
            c_f: cfg.c_f,
            c_o: cfg.c_o,
            c_t: cfg.c_t,
            occ_ratio: cfg.occ_ratio,
            inflate_cells: cfg.inflate_cells,
            max_range: cfg.max_range,
        }
    }

    /// One Phase 2 step: returns a^j.
    pub fn advise(
        &mut self,
        cfg: &AgentConfig,
        pose: &Pose2,
        ranges: &[f32; N_BEAMS],
        goal: (f32, f32),
        neighbour_preds: &[(f32, f32)],
    ) -> u8 {
        let p = Self::params(cfg);
        if !pose.is_finite() || cfg.cell_m.is_nan() || cfg.cell_m <= 0.0 {
            return 2;
        }
        let err = heading_error(pose, goal);
        let d = goal_distance(pose, goal);
        let min_beam = ranges.iter().fold(cfg.max_range, |m, r| {
            m.min(sanitize_range(*r, cfg.max_range))
        });
        let free = free_range_toward(ranges, err, cfg.max_range);
        let line_free = free > d;

        // Map update (lines 3-4) and planning (line 7).
        let me = MapPatch::<S>::global((pose.x, pose.y), cfg.cell_m);
        let mut path_action = None;
        if let Some(g) = me {
            self.patch.follow(g);
            self.patch.add_scan(pose, ranges, &p);
            let start = self.patch.local(g);
            let goal_cell =
                MapPatch::<S>::global(goal, cfg.cell_m).and_then(|gg| self.clamp_into(gg));
            if let (Some(s), Some(t)) = (start, goal_cell) {
                self.patch
                    .build_blocked(&p, neighbour_preds, cfg.neighbour_radius_m, &[s, t]);
                if let Some(path) =
                    self.astar
                        .plan(self.patch.blocked(), s, t, cfg.lookahead_cells as usize)
                {
                    self.last_plan_ok = true;
                    let goal_inside = MapPatch::<S>::global(goal, cfg.cell_m)
                        .and_then(|gg| self.patch.local(gg))
                        .is_some();
                    let target = if path.steps <= cfg.lookahead_cells as usize && goal_inside {
                        goal
                    } else {
                        self.patch
                            .centre(path.lookahead, cfg.cell_m)
                            .unwrap_or(goal)
                    };
                    let want =
                        wrap_angle(libm::atan2f(target.1 - pose.y, target.0 - pose.x) - pose.yaw);
                    path_action = Some(heading_action(
                        want,
                        cfg.turn_threshold_rad,
                        cfg.control_period_s,
                    ));
                } else {
                    self.last_plan_ok = false;
                }
            }
        }

        // State transitions.
        self.state = match self.state {
            AdviceState::FollowThePath if line_free && min_beam > cfg.straight_min_beam => {
                AdviceState::OrientationHeading
            }
            AdviceState::OrientationHeading if !line_free => AdviceState::FollowThePath,
            AdviceState::OrientationHeading if libm::fabsf(err) < cfg.turn_threshold_rad => {
                AdviceState::DrivingStraight
            }
            AdviceState::DrivingStraight if !line_free || min_beam <= cfg.follow_min_beam => {
                AdviceState::FollowThePath
            }
            s => s,
        };
        match self.state {
            AdviceState::FollowThePath => path_action.unwrap_or_else(|| {
                heading_action(err, cfg.turn_threshold_rad, cfg.control_period_s)
            }),
            AdviceState::OrientationHeading => {
                heading_action(err, cfg.turn_threshold_rad, cfg.control_period_s)
            }
            AdviceState::DrivingStraight => 2,
        }
    }

    /// A global cell clamped into the window (a goal outside it is planned to the border).
    fn clamp_into(&self, g: (i32, i32)) -> Option<(usize, usize)> {
        let o = self.patch.origin()?;
        let x = (g.0 - o.0).clamp(0, S as i32 - 1) as usize;
        let y = (g.1 - o.1).clamp(0, S as i32 - 1) as usize;
        Some((x, y))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn heading_rule() {
        let th = 10.0 * PI / 180.0;
        assert_eq!(heading_action(0.5, th, 0.25), 1);
        assert_eq!(heading_action(-2.0, th, 0.25), 3);
        assert_eq!(heading_action(0.05, th, 0.25), 2); // any turn would overshoot
        assert_eq!(heading_action(f32::NAN, th, 0.25), 2);
        // A lower threshold lets the no-overshoot rule pick the half turn.
        assert_eq!(heading_action(0.19, 0.5, 0.25), 1);
        assert_eq!(heading_action(0.4, 0.5, 0.25), 0);
    }

    #[test]
    fn free_range_uses_the_goal_beam() {
        let mut r = [3.5f32; N_BEAMS];
        r[6] = 0.4;
        assert_eq!(free_range_toward(&r, PI / 2.0, 3.5), 0.4);
        assert_eq!(free_range_toward(&r, PI / 2.0 + 0.2, 3.5), 0.4);
        assert_eq!(free_range_toward(&r, 0.0, 3.5), 3.5);
    }

    #[test]
    fn open_field_turns_then_drives_straight() {
        let cfg = AgentConfig::default();
        let mut sa = SelfAdvice::<64>::new();
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        let ranges = [3.5f32; N_BEAMS];
        let a = sa.advise(&cfg, &pose, &ranges, (0.0, 1.5), &[]);
        assert_eq!(sa.state, AdviceState::OrientationHeading);
        assert_eq!(a, 1, "turn left toward the goal");
        let ahead = Pose2 {
            yaw: PI / 2.0,
            ..pose
        };
        sa.advise(&cfg, &ahead, &ranges, (0.0, 1.5), &[]);
        assert_eq!(sa.state, AdviceState::DrivingStraight);
        assert_eq!(sa.advise(&cfg, &ahead, &ranges, (0.0, 1.5), &[]), 2);
    }

    #[test]
    fn wall_in_the_way_follows_a_path_around_it() {
        let cfg = AgentConfig::default();
        let mut sa = SelfAdvice::<64>::new();
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        // A wall 0.6 m ahead spanning beams -30..30 degrees; the goal is behind it.
        let mut ranges = [3.5f32; N_BEAMS];
        for k in [22, 23, 0, 1, 2] {
            ranges[k] = 0.6 / libm::cosf(k as f32 * PI / 12.0).abs().max(0.5);
        }
        let mut a = 2;
        for _ in 0..3 {
            a = sa.advise(&cfg, &pose, &ranges, (2.0, 0.0), &[]);
        }
        assert_eq!(sa.state, AdviceState::FollowThePath);
        assert!(sa.last_plan_ok);
        assert_ne!(a, 2, "must steer around the wall, got straight");
    }
}
