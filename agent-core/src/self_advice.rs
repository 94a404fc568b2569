//! Phase 2: self-advice. Each step the map patch is updated (own beams, neighbours' predicted
//! positions as temporary obstacles, inflation), A* plans from the robot to the goal, and a
//! three-state machine (docs/paper-facts.md#self-advice) returns the advised action a^j:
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

use crate::astar::{Astar, Path};
use crate::config::{AgentConfig, ACTIONS};
use crate::global_plan::GlobalPlan;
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
    let mut k = crate::fmath::round(wrap_angle(rel) / step) as i32;
    k = k.rem_euclid(N_BEAMS as i32);
    let mut r = max_range;
    for d in [-1, 0, 1] {
        let i = (k + d).rem_euclid(N_BEAMS as i32) as usize;
        r = crate::fmath::min(r, sanitize_range(ranges[i], max_range));
    }
    r
}

/// Whether a body-wide corridor from the robot toward the goal bearing `rel` (rad, robot frame),
/// `dist` long and `2 * half_width` wide, holds no lidar hit point.
pub fn corridor_clear(
    ranges: &[f32; N_BEAMS],
    rel: f32,
    dist: f32,
    half_width: f32,
    max_range: f32,
) -> bool {
    if !rel.is_finite() || !dist.is_finite() {
        return false;
    }
    let (s0, c0) = crate::observation::sin_cos(rel);
    for (k, r) in ranges.iter().enumerate() {
        let r = sanitize_range(*r, max_range);
        if r >= max_range {
            continue;
        }
        // Beam k's hit point in the frame whose x axis points at the goal.
        let (cb, sb) = crate::observation::BEAM_DIRS[k];
        let (c, s) = (cb * c0 + sb * s0, sb * c0 - cb * s0);
        let (along, perp) = (r * c, r * s);
        if along > 0.0 && along < dist && libm::fabsf(perp) < half_width {
            return false;
        }
    }
    true
}

/// The advised action `a`, unless its pose after one control period would come closer than
/// `cfg.advice.clearance_m` to a lidar hit point: then the action whose pose keeps the largest
/// clearance (the first of equals). Every action moves forward (0.12-0.15 m/s), so a turn toward a
/// path point behind the robot sweeps an arc of 0.16 m radius; near a wall that arc is what hits it.
pub fn keep_clear(a: u8, pose: &Pose2, ranges: &[f32; N_BEAMS], cfg: &AgentConfig) -> u8 {
    let sc = crate::observation::sin_cos(pose.yaw);
    let mut hits = [(0f32, 0f32); N_BEAMS];
    let mut n = 0;
    for (k, r) in ranges.iter().enumerate() {
        let r = sanitize_range(*r, cfg.world.max_range);
        if r < cfg.world.max_range {
            hits[n] = crate::observation::beam_end(pose, sc, k, r);
            n += 1;
        }
    }
    let hits = &hits[..n];
    let clearance2 = |b: u8| {
        let q = crate::pose_prediction::predict(*pose, b, b, cfg.world.control_period_s);
        hits.iter().fold(f32::INFINITY, |m, h| {
            let (dx, dy) = (h.0 - q.x, h.1 - q.y);
            crate::fmath::min(m, dx * dx + dy * dy)
        })
    };
    let want = cfg.advice.clearance_m * cfg.advice.clearance_m;
    let mine = clearance2(a);
    if mine.is_nan() || mine >= want {
        return a;
    }
    let mut best = (a, mine);
    for b in 0..ACTIONS.len() as u8 {
        let c = clearance2(b);
        if c > best.1 {
            best = (b, c);
        }
    }
    best.0
}

/// Default of [`SelfAdvice::replan_every`]: A* runs at least every 8 control steps (2 s at the
/// 0.25 s period) even when the kept path is still valid, so cells that became free (a shorter
/// path) are taken up within 2 s. Not from the paper (it plans every step): an MCU budget choice
/// (docs/agent-core.md, Deviations). 1 plans every step, as the paper.
pub const REPLAN_EVERY: u16 = 8;

/// Most cells of a kept path (a longer path is not kept: A* then runs every step).
pub const PATH_CAP: usize = 256;

/// Why A* ran, counted per reason (benchmarks: where the planning cost comes from).
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct PlanReasons {
    /// No path kept (first step, episode start, the last plan failed, or `replan_every <= 1`).
    pub no_path: u32,
    /// The patch window moved.
    pub window: u32,
    /// The goal cell changed.
    pub goal: u32,
    /// `replan_every` steps since the last plan.
    pub age: u32,
    /// The robot is no longer on (or one step beside) the kept path.
    pub off_path: u32,
    /// A remaining cell of the kept path (or a corner of a diagonal step) became blocked.
    pub blocked: u32,
    /// Plans (of any reason) that found no path.
    pub failed: u32,
    /// Steps that reused a failed search instead of planning (see `SelfAdvice::failed_again`).
    pub failed_reused: u32,
}

/// A failed A* search, remembered so the same hopeless search is not repeated every step.
#[derive(Clone, Copy)]
struct FailMemo {
    valid: bool,
    origin: Option<(i32, i32)>,
    goal: (usize, usize),
    why: crate::astar::Failure,
    age: u16,
}

/// The last A* path, kept between steps so A* runs only when needed.
struct KeptPath {
    /// Flat patch indices `y * S + x`, from the planning start to the goal.
    cells: [u16; PATH_CAP],
    /// Number of cells; 0 = no path kept.
    len: usize,
    /// Index in `cells` of the robot's cell at the last step.
    at: usize,
    /// Patch origin and goal cell the path was planned for.
    origin: Option<(i32, i32)>,
    goal: (usize, usize),
    /// Steps since A* ran.
    age: u16,
}

/// The self-advice module with its patch and planner storage (`S x S` cells), and the coarse
/// global grid with its planner (`C x C` coarse cells; `C = 0` leaves global planning out).
pub struct SelfAdvice<const S: usize, const C: usize = 0> {
    pub patch: MapPatch<S>,
    astar: Astar<S>,
    /// Global planning over the known map (`AdviceConfig::global_plan`).
    pub global: GlobalPlan<C>,
    pub state: AdviceState,
    /// Whether the last plan found a path (for tests and counters).
    pub last_plan_ok: bool,
    /// A* runs when the goal cell or the patch window changed, a cell of the kept path (or a
    /// corner one of its diagonal steps needs) became blocked, the robot is not on the kept path,
    /// or this many steps passed since the last plan (set from `AdviceConfig::replan_every` by each
    /// [`SelfAdvice::advise`]; default [`REPLAN_EVERY`]; 0 or 1 = every step).
    pub replan_every: u16,
    /// How many times A* ran (for tests and benchmarks).
    pub plans: u32,
    /// Why it ran.
    pub reasons: PlanReasons,
    kept: KeptPath,
    fail: FailMemo,
    /// The last step's (goal, global route aim): what [`SelfAdvice::route_target`] hands the
    /// observation and the reward (`AdviceConfig::route_heading`).
    route: Option<((f32, f32), (f32, f32))>,
}

impl<const S: usize, const C: usize> Default for SelfAdvice<S, C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize, const C: usize> SelfAdvice<S, C> {
    pub const fn new() -> Self {
        SelfAdvice {
            patch: MapPatch::new(),
            astar: Astar::new(),
            global: GlobalPlan::new(),
            state: AdviceState::FollowThePath,
            last_plan_ok: false,
            replan_every: REPLAN_EVERY,
            plans: 0,
            reasons: PlanReasons {
                no_path: 0,
                window: 0,
                goal: 0,
                age: 0,
                off_path: 0,
                blocked: 0,
                failed: 0,
                failed_reused: 0,
            },
            fail: FailMemo {
                valid: false,
                origin: None,
                goal: (0, 0),
                why: crate::astar::Failure::None,
                age: 0,
            },
            kept: KeptPath {
                cells: [0; PATH_CAP],
                len: 0,
                at: 0,
                origin: None,
                goal: (0, 0),
                age: 0,
            },
            route: None,
        }
    }

    /// Where the route to `goal` leads from here: the global route's aim of the last
    /// [`SelfAdvice::advise`] when it was for this goal and found one, else `goal` itself (no
    /// known map, no coarse path, a new goal, a new episode).
    pub fn route_target(&self, goal: (f32, f32)) -> (f32, f32) {
        match self.route {
            Some((g, aim)) if g == goal => aim,
            _ => goal,
        }
    }

    /// The kept path from the robot's cell `start`, if it is still what A* needs not re-check:
    /// same window and goal cell, the robot on it, none of its remaining cells (nor a corner of a
    /// remaining diagonal step) blocked, and younger than `replan_every` steps. A suffix of a
    /// shortest path is a shortest path from its first cell, so on a grid that only got more
    /// blocked elsewhere this is the cost A* would find (the chosen path may differ among equal
    /// ones); cells that became free are taken up at the next periodic plan.
    fn reuse(
        &mut self,
        start: (usize, usize),
        goal: (usize, usize),
        lookahead: usize,
    ) -> Option<Path> {
        let k = &mut self.kept;
        let r = &mut self.reasons;
        let bump = |c: &mut u32| *c = c.wrapping_add(1);
        if self.replan_every <= 1 || k.len == 0 || start.0 >= S || start.1 >= S {
            bump(&mut r.no_path);
            return None;
        }
        if k.origin != self.patch.origin() {
            bump(&mut r.window);
            return None;
        }
        if k.goal != goal {
            bump(&mut r.goal);
            return None;
        }
        if k.age.saturating_add(1) >= self.replan_every {
            bump(&mut r.age);
            return None;
        }
        let si = (start.1 * S + start.0) as u16;
        let len = k.len.min(PATH_CAP);
        let blocked = self.patch.blocked().as_flattened();
        // The robot on the path, or one legal step from a cell of it (it steers toward a point
        // ahead, so it cuts across the path's cells): continue from the furthest such cell.
        let (sx, sy) = (start.0, start.1);
        let near = |c: usize| {
            let (cx, cy) = (c % S, c / S);
            let (dx, dy) = (cx.abs_diff(sx), cy.abs_diff(sy));
            dx <= 1
                && dy <= 1
                && (dx == 0 || dy == 0 || (blocked[sy * S + cx] == 0 && blocked[cy * S + sx] == 0))
        };
        let on = (k.at..len).find(|&m| k.cells[m] == si);
        let j = match on {
            Some(j) => j,
            None => match (k.at..len.min(k.at + 4))
                .rev()
                .find(|&m| near(k.cells[m] as usize))
            {
                Some(j) => j,
                None => {
                    bump(&mut r.off_path);
                    return None;
                }
            },
        };
        let mut cost = 0u32;
        let free = |i: usize| blocked.get(i).is_some_and(|b| *b == 0);
        for m in j..len {
            let c = k.cells[m] as usize;
            if !free(c) {
                bump(&mut r.blocked);
                return None;
            }
            if m > j {
                let p = k.cells[m - 1] as usize;
                let (px, py, cx, cy) = (p % S, p / S, c % S, c / S);
                if px != cx && py != cy {
                    if !free(py * S + cx) || !free(cy * S + px) {
                        bump(&mut r.blocked);
                        return None;
                    }
                    cost += crate::astar::DIAGONAL;
                } else {
                    cost += crate::astar::STRAIGHT;
                }
            }
        }
        k.at = j;
        k.age += 1;
        let steps = len - 1 - j;
        let la = lookahead.clamp(1, crate::astar::MAX_LOOKAHEAD).min(steps);
        let cell = k.cells[j + la] as usize;
        Some(Path {
            cost,
            steps,
            lookahead: (cell % S, cell / S),
        })
    }

    /// Cells A* expanded over all plans (benchmarks: the planning work).
    pub fn expansions(&self) -> u32 {
        self.astar.expansions
    }

    /// Whether the last search failed for this window and goal cell less than `replan_every` steps
    /// ago after exploring the whole region reachable from the start, and the robot's cell `start`
    /// is still in that region: then it is not repeated. A failed search costs as much as the
    /// region is large (hundreds of cells); a way out that opened since is found at the next
    /// periodic plan, as a shorter path is with the kept path.
    fn failed_again(&mut self, start: (usize, usize), goal: (usize, usize)) -> bool {
        let m = &mut self.fail;
        if m.valid
            && self.replan_every > 1
            && m.origin == self.patch.origin()
            && m.goal == goal
            && m.age.saturating_add(1) < self.replan_every
            // Only a search that explored the whole region (the costly failure; a walled-in start
            // or goal fails in a few hundred instructions and is simply retried), and the robot
            // still in that region.
            && m.why == crate::astar::Failure::Exhausted
            && self.astar.reached(start)
        {
            m.age += 1;
            self.reasons.failed_reused = self.reasons.failed_reused.wrapping_add(1);
            true
        } else {
            false
        }
    }

    /// A* from `start` to `goal`, keeping the path for [`SelfAdvice::reuse`].
    fn plan(
        &mut self,
        start: (usize, usize),
        goal: (usize, usize),
        lookahead: usize,
    ) -> Option<Path> {
        self.plans = self.plans.wrapping_add(1);
        let path = self
            .astar
            .plan(self.patch.blocked(), start, goal, lookahead);
        self.kept.len = 0;
        if path.is_none() {
            self.reasons.failed = self.reasons.failed.wrapping_add(1);
        }
        self.fail = FailMemo {
            valid: path.is_none(),
            origin: self.patch.origin(),
            goal,
            why: self.astar.failure,
            age: 0,
        };
        if path.is_some() {
            if let Some(n) = self.astar.write_path(start, goal, &mut self.kept.cells) {
                self.kept.len = n;
                self.kept.at = 0;
                self.kept.origin = self.patch.origin();
                self.kept.goal = goal;
                self.kept.age = 0;
            }
        }
        path
    }

    /// New episode: the state machine restarts, the map is kept (it is the same world).
    pub fn reset(&mut self) {
        self.state = AdviceState::FollowThePath;
        self.kept.len = 0;
        self.fail.valid = false;
        self.route = None;
    }

    /// A received map tile: into the patch's base layer, and with `cfg.advice.global_plan` into the
    /// coarse global grid.
    pub fn on_tile(&mut self, t: &MapTile, cfg: &AgentConfig) {
        self.patch.apply_tile(t);
        if cfg.advice.global_plan {
            self.global.grid.on_tile(t, cfg.map.global_cell_cells);
        }
    }

    fn params(cfg: &AgentConfig) -> PatchParams {
        PatchParams {
            map: cfg.map,
            max_range: cfg.world.max_range,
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
        self.route = None;
        if !pose.is_finite() || cfg.map.cell_m.is_nan() || cfg.map.cell_m <= 0.0 {
            return 2;
        }
        let err = heading_error(pose, goal);
        let d = goal_distance(pose, goal);
        let min_beam = ranges.iter().fold(cfg.world.max_range, |m, r| {
            crate::fmath::min(m, sanitize_range(*r, cfg.world.max_range))
        });
        let free = free_range_toward(ranges, err, cfg.world.max_range);
        let line_free = free > d
            && (cfg.advice.line_clearance_m <= 0.0
                || corridor_clear(
                    ranges,
                    err,
                    d,
                    cfg.advice.line_clearance_m,
                    cfg.world.max_range,
                ));
        self.replan_every = cfg.advice.replan_every;

        // Map update (lines 3-4) and planning (line 7).
        let me = MapPatch::<S>::global((pose.x, pose.y), cfg.map.cell_m);
        let mut path_action = None;
        if let Some(g) = me {
            self.patch.follow(g);
            self.patch.add_scan(pose, ranges, &p);
            let start = self.patch.local(g);
            // With a known map: plan to where the coarse global path leaves the patch.
            let aim = match MapPatch::<S>::global(goal, cfg.map.cell_m) {
                Some(gg) if cfg.advice.global_plan => {
                    let patch = &self.patch;
                    let aim = self
                        .global
                        .aim(g, gg, goal, cfg.map.cell_m, |c| patch.local(c).is_some());
                    self.route = aim.map(|a| (goal, a));
                    aim.unwrap_or(goal)
                }
                _ => goal,
            };
            let goal_cell =
                MapPatch::<S>::global(aim, cfg.map.cell_m).and_then(|gg| self.clamp_into(gg));
            if let (Some(s), Some(t)) = (start, goal_cell) {
                self.patch.build_blocked_with(
                    &p,
                    neighbour_preds,
                    cfg.map.neighbour_radius_m,
                    &[s, t],
                    cfg.map.inflate_from_edge,
                );
                let la = cfg.advice.lookahead_cells as usize;
                let planned = match self.reuse(s, t, la) {
                    Some(p) => Some(p),
                    None if self.failed_again(s, t) => None,
                    None => self.plan(s, t, la),
                };
                if let Some(path) = planned {
                    self.last_plan_ok = true;
                    let aim_inside = MapPatch::<S>::global(aim, cfg.map.cell_m)
                        .and_then(|gg| self.patch.local(gg))
                        .is_some();
                    let target = if path.steps <= cfg.advice.lookahead_cells as usize && aim_inside
                    {
                        aim
                    } else {
                        self.patch
                            .centre(path.lookahead, cfg.map.cell_m)
                            .unwrap_or(goal)
                    };
                    let want =
                        wrap_angle(libm::atan2f(target.1 - pose.y, target.0 - pose.x) - pose.yaw);
                    path_action = Some(heading_action(
                        want,
                        cfg.advice.turn_threshold_rad,
                        cfg.world.control_period_s,
                    ));
                } else {
                    self.last_plan_ok = false;
                }
            }
        }

        // State transitions.
        self.state = match self.state {
            AdviceState::FollowThePath if line_free && min_beam > cfg.advice.straight_min_beam => {
                AdviceState::OrientationHeading
            }
            AdviceState::OrientationHeading if !line_free => AdviceState::FollowThePath,
            AdviceState::OrientationHeading if libm::fabsf(err) < cfg.advice.turn_threshold_rad => {
                AdviceState::DrivingStraight
            }
            AdviceState::DrivingStraight
                if !line_free || min_beam <= cfg.advice.follow_min_beam =>
            {
                AdviceState::FollowThePath
            }
            s => s,
        };
        let a = match self.state {
            AdviceState::FollowThePath => path_action.unwrap_or_else(|| {
                heading_action(
                    err,
                    cfg.advice.turn_threshold_rad,
                    cfg.world.control_period_s,
                )
            }),
            AdviceState::OrientationHeading => heading_action(
                err,
                cfg.advice.turn_threshold_rad,
                cfg.world.control_period_s,
            ),
            AdviceState::DrivingStraight => 2,
        };
        if cfg.advice.clearance_m > 0.0 {
            keep_clear(a, pose, ranges, cfg)
        } else {
            a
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
    use crate::config::AdviceConfig;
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

    /// The route target: the global route's aim while the kept coarse path leads around a wall
    /// longer than the patch, the goal itself without a known map, for another goal, and after
    /// a new episode.
    #[test]
    fn route_target_leads_around_a_long_wall() {
        let cfg = AgentConfig {
            advice: AdviceConfig {
                global_plan: true,
                route_heading: true,
                ..AdviceConfig::DEFAULT
            },
            ..AgentConfig::default()
        };
        let mut sa = SelfAdvice::<32, 16>::new();
        let pose = Pose2 {
            x: 0.3,
            y: 0.3,
            yaw: 0.0,
        };
        let ranges = [3.5f32; N_BEAMS];
        let goal = (4.5, 0.3);
        sa.advise(&cfg, &pose, &ranges, goal, &[]);
        assert_eq!(sa.route_target(goal), goal, "no known map: the goal");
        // A 4.8 m tile with a wall along map column 32 except the top 8 rows (the gap at y > 4.2 m).
        sa.on_tile(
            &crate::coarse_grid::tests::tile(0, 0, 64, 64, |x, y| x == 32 && y < 56),
            &cfg,
        );
        sa.advise(&cfg, &pose, &ranges, goal, &[]);
        let aim = sa.route_target(goal);
        assert!(
            aim != goal && aim.1 > 0.9,
            "aim {aim:?} must lead up, toward the gap"
        );
        assert_eq!(sa.route_target((1.0, 1.0)), (1.0, 1.0), "another goal");
        sa.reset();
        assert_eq!(sa.route_target(goal), goal, "a new episode");
    }

    /// Replanning every k steps: the kept path gives the same advice as planning every step on a
    /// static map (driving a straight corridor past a wall), A* runs far less often, a new
    /// obstacle on the path forces a plan at once, and `replan_every = 1` plans every step.
    #[test]
    fn kept_path_is_reused_and_replanned_when_needed() {
        let cfg = AgentConfig::default();
        let mut ranges = [3.5f32; N_BEAMS];
        for k in [22, 23, 0, 1, 2] {
            ranges[k] = 0.6 / libm::cosf(k as f32 * PI / 12.0).abs().max(0.5);
        }
        let (mut every, mut kept) = (SelfAdvice::<32>::new(), SelfAdvice::<32>::new());
        let cfg_every = AgentConfig {
            advice: AdviceConfig {
                replan_every: 1,
                ..cfg.advice
            },
            ..cfg
        };
        let pose = Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: 0.0,
        };
        let mut same = 0;
        for _ in 0..20 {
            let a = every.advise(&cfg_every, &pose, &ranges, (3.0, 1.0), &[]);
            let b = kept.advise(&cfg, &pose, &ranges, (3.0, 1.0), &[]);
            same += (a == b) as u32;
        }
        assert_eq!(same, 20);
        assert_eq!(every.plans, 20);
        assert!(
            kept.plans <= 3,
            "kept path not reused: {} plans",
            kept.plans
        );
        // A neighbour parked on the path: the path is blocked, A* must run this step.
        let before = kept.plans;
        let look = kept
            .patch
            .centre(
                {
                    let k = &kept.kept;
                    let c = k.cells[(k.at + 2).min(k.len - 1)] as usize;
                    (c % 32, c / 32)
                },
                cfg.map.cell_m,
            )
            .unwrap();
        kept.advise(&cfg, &pose, &ranges, (3.0, 1.0), &[look]);
        assert_eq!(kept.plans, before + 1);
        // A new goal: plan at once.
        kept.advise(&cfg, &pose, &ranges, (1.0, 2.5), &[]);
        assert_eq!(kept.plans, before + 2);
    }

    /// The robot inside a closed ring of neighbours: A* searches the whole inside and fails; that
    /// failure is reused (no search) while the robot stays inside, until `replan_every` steps
    /// passed or the goal cell changes. A walled-in goal (cheap to detect) is simply retried.
    #[test]
    fn failed_search_is_not_repeated_every_step() {
        let cfg = AgentConfig::default();
        let mut sa = SelfAdvice::<64>::new();
        let pose = Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: 0.0,
        };
        let ranges = [3.5f32; N_BEAMS];
        let goal = (3.0, 1.0);
        let ring: [(f32, f32); 8] = core::array::from_fn(|k| {
            let a = k as f32 * core::f32::consts::PI / 4.0;
            (pose.x + 0.9 * libm::cosf(a), pose.y + 0.9 * libm::sinf(a))
        });
        sa.advise(&cfg, &pose, &ranges, goal, &ring);
        assert!(!sa.last_plan_ok);
        assert_eq!(sa.astar.failure, crate::astar::Failure::Exhausted);
        let plans = sa.plans;
        for _ in 0..cfg.advice.replan_every - 1 {
            sa.advise(&cfg, &pose, &ranges, goal, &ring);
        }
        assert_eq!(sa.plans, plans, "the failed search was repeated");
        assert_eq!(sa.reasons.failed_reused, cfg.advice.replan_every as u32 - 1);
        sa.advise(&cfg, &pose, &ranges, goal, &ring);
        assert_eq!(sa.plans, plans + 1, "no periodic retry");
        // A walled-in goal: detected by the probe and retried every step.
        let fence: [(f32, f32); 8] = core::array::from_fn(|k| {
            let a = k as f32 * core::f32::consts::PI / 4.0;
            (2.5 + 0.3 * libm::cosf(a), 2.5 + 0.3 * libm::sinf(a))
        });
        let p0 = sa.plans;
        for _ in 0..3 {
            sa.advise(&cfg, &pose, &ranges, (2.5, 2.5), &fence);
        }
        assert_eq!(sa.astar.failure, crate::astar::Failure::GoalWalledIn);
        assert_eq!(sa.plans, p0 + 3);
        // Another goal, reachable: planned at once, and found.
        let p1 = sa.plans;
        sa.advise(&cfg, &pose, &ranges, (1.0, 1.4), &ring);
        assert_eq!(sa.plans, p1 + 1);
        assert!(sa.last_plan_ok);
        // replan_every = 1: every step searches.
        let every = AgentConfig {
            advice: AdviceConfig {
                replan_every: 1,
                ..cfg.advice
            },
            ..cfg
        };
        let p2 = sa.plans;
        for _ in 0..3 {
            sa.advise(&every, &pose, &ranges, goal, &ring);
        }
        assert_eq!(sa.plans, p2 + 3);
    }
}
