//! The safety shield (deviation, off in the paper; `ShieldConfig::on`): the last check of the
//! action the robot is about to execute, whoever chose it (policy, advisor, exploration, collision
//! controller). It never lets the robot drive into what it can see.
//!
//! # What it checks
//! Obstacles are the frame's lidar hit points at their real beam angles (the collision
//! controller's [`lidar_points`]) and every heard neighbour, moving along its forecast line: at
//! time t from now a neighbour is at `pos + (pred - pos) (age + t) / t_a`, where `age` is one
//! control period more than the steps since it was heard (a forecast is sent the step before it
//! arrives). The clearance of a point is the smaller of its distance to the nearest hit point and
//! its distance to each neighbour's centre minus the body radius (`neighbour_radius_m`). The
//! limit is `collision_range + margin_m` (`WorldConfig`, `ShieldConfig`).
//!
//! With `ShieldConfig::map` (the default when the shield is on) the occupied cells of the robot's map
//! patch count as obstacles too (their squares, [`KnownObstacles`]): what earlier scans hit and
//! the known map's tiles. One scan's 24 beams are 15 degrees apart, so a corner or a small
//! obstacle can sit between two hit points; a pose judged recoverable on the hit points alone
//! could then hold no safe action a step later (seen on a public depot map: a robot in a 1.4 m
//! pocket turned on its escape circle into a shelf corner the beams had missed).
//!
//! For an action a (its own velocity, as executed; Eq. 11-23 with a as both the previous and the
//! chosen action):
//! - *arc-clear*: its positions at half and at the end of the control period keep the limit;
//! - *recoverable*: from its end pose, one of the two sharpest-turn circles (actions 0 and 4,
//!   radius v / w = 0.08 m) keeps the limit, against the hit points and the neighbours' paths from
//!   the end of the period up to `ShieldConfig::horizon_s`. On such a circle the robot can turn for as
//!   long as it needs (Table I has no zero-speed action; the sharpest turn is the nearest it has to
//!   rotating in place), so from a recoverable pose some action is always safe next step while
//!   the scene stands still. (A pose from which only a rotation in place is safe does not count:
//!   a policy let into such poses meets states it never learned; the shipped general policy's
//!   validation score on generated worlds fell from 0.76 to 0.40 with it.)
//!
//! An action is *safe* when it is both.
//!
//! With `ShieldConfig::rotate` (the default when the shield is on) the shield may also execute a rotation
//! in place ([`shared::actions::ROTATE_LEFT`] / `ROTATE_RIGHT`, v = 0, Table I's sharpest turn
//! rate; not an action of the policy). A rotation's arc is the spot the robot stands on, its escape
//! the same spot against the neighbours' paths up to `ShieldConfig::horizon_s`: while the spot keeps the
//! limit, the robot can turn there for as long as it needs.
//!
//! # What it executes (deterministic)
//! 1. The chosen action when it is safe (one assessment: the common case costs little), or when it
//!    is straight on and passes a narrow passage (below).
//! 2. Else the safe Table I action nearest to it in Table I's turn-rate order (|a - chosen|), ties
//!    by the larger arc clearance, then the lower index.
//!    With `pass_straight`, else straight on when the advisor chose it and it passes a narrow
//!    passage.
//! 3. Else (with rotations) a safe rotation: the same way as the previous step's when that was a
//!    rotation (no left-right dithering while the chosen action changes), else to the side the
//!    chosen action turns to (straight on: the side whose sharpest turn has the larger arc
//!    clearance, left on ties).
//! 4. Else (nothing recoverable) the arc-clear Table I action with the largest escape clearance,
//!    then the lower index.
//! 5. Else (nothing arc-clear) of the sharpest turns (0, 4) and, with rotations, the two
//!    rotations, the one with the largest arc clearance (in that order on ties).
//!
//! # Narrow passages (`ShieldConfig::pass_straight`, off by default)
//! No pose in a door narrower than about 0.76 m keeps a sharpest-turn circle clear (0.22 m + 0.16 m
//! on one side, 0.22 m on the other, and the map patch's cells can reach a cell beyond a wall's
//! face). With the switch (and rotations) straight on, when it is the chosen action and arc-clear,
//! is kept where its end spot keeps the limit against the walls and the limit plus a turning
//! circle's room against the neighbours: the robot can rotate there. Where no Table I action is
//! safe, straight on is also taken when the advisor (a^j, which plans over the map) chose it and it
//! passes so; otherwise a robot that wants to turn in a door rotates on the spot.
//!
//! # Unsticking (`ShieldConfig::unstick_steps`, off by default)
//! A robot on a spot from which only a rotation is safe turns there until the scene changes; two
//! robots side by side in a 1 m door are such a scene for each other, and neither changes it.
//! After `unstick_steps` consecutive rotations in place the robot, for as many steps, also takes an
//! arc-clear Table I action whose end spot keeps the limit against the neighbours' paths up to the
//! horizon (it can rotate there again), nearest to the chosen one as in step 2.
//!
//! A non-finite pose, or a configuration with non-finite or non-positive values, leaves the action
//! as it is (nothing to check against).

use crate::collision_controller::{lidar_points, nearest_sq};
use crate::config::{AgentConfig, ACTIONS};
use crate::fmath;
use crate::map_patch::MapPatch;
use crate::neighbours::{Neighbour, Neighbours};
use crate::observation::{hypot, sin_cos};
use crate::pose_prediction::predict;
use shared::actions::{ROTATE_LEFT, ROTATE_RIGHT, STRAIGHT};
use shared::{Pose2, N_ACTIONS, N_BEAMS};

/// The left sharpest turn (Table I, action 0).
const HARD_LEFT: u8 = 0;
/// The right sharpest turn (Table I, action 4).
const HARD_RIGHT: u8 = (N_ACTIONS - 1) as u8;

/// The shield's parameters, from [`AgentConfig`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Shield {
    /// Smallest allowed clearance (m): `collision_range + margin_m` (`WorldConfig`, `ShieldConfig`).
    pub limit_m: f32,
    /// Control period (s): how long the action is executed.
    pub period_s: f32,
    /// End of the neighbours' extrapolated path for the escape circle (s from now, at least
    /// `period_s`).
    pub horizon_s: f32,
    /// A neighbour's body radius (m).
    pub body_m: f32,
    /// Horizon of the neighbours' forecasts (t_a, s; Eq. 16, 20).
    pub t_a: f32,
    /// Rotations in place may be executed (`ShieldConfig::rotate`).
    pub rotate: bool,
    /// This step an arc-clear action whose end spot keeps the limit counts as safe
    /// (`ShieldConfig::unstick_steps`: the robot has rotated in place for that many steps).
    pub unstick: bool,
    /// Straight on counts as recoverable where its end spot keeps the limit
    /// (`ShieldConfig::pass_straight`; only with `rotate`).
    pub pass_straight: bool,
    /// This step's advised action (a^j): with `pass_straight`, straight on where the advisor
    /// chose it and no Table I action is safe.
    pub advised: Option<u8>,
}

/// How one action fares (m; infinity when nothing is in sight, NaN for a non-finite pose).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Assessment {
    /// Smallest clearance of its positions at half and at the end of the control period.
    pub arc_m: f32,
    /// Clearance of the better of the two sharpest-turn circles from its end pose.
    pub escape_m: f32,
}

impl Assessment {
    /// Its arc keeps the limit.
    pub fn arc_clear(&self, limit_m: f32) -> bool {
        self.arc_m >= limit_m
    }
    /// Its arc keeps the limit and it ends on a pose it can turn clear from.
    pub fn safe(&self, limit_m: f32) -> bool {
        self.arc_clear(limit_m) && self.escape_m >= limit_m
    }
}

/// Obstacles the robot remembers beside the current scan.
pub trait KnownObstacles {
    /// Distance (m) from `p` to the nearest obstacle within `reach_m` of it; infinity when none
    /// is known there (a value at or above `reach_m` may also be returned: the caller takes the
    /// smaller of it and what it knows).
    fn distance(&self, p: (f32, f32), reach_m: f32) -> f32;
}

/// The map patch's occupied cells as [`KnownObstacles`].
pub struct PatchObstacles<'a, const S: usize> {
    pub patch: &'a MapPatch<S>,
    pub cell_m: f32,
    pub occ_ratio: u16,
}

impl<const S: usize> KnownObstacles for PatchObstacles<'_, S> {
    fn distance(&self, p: (f32, f32), reach_m: f32) -> f32 {
        // A cell k cells from p's cell is at least (k - 1) cells away; at most 8 cells around
        // (0.6 m at 0.075 m cells): the shield needs no more.
        let reach = (libm::floorf(reach_m / self.cell_m) + 1.0).clamp(0.0, 8.0) as usize;
        self.patch
            .occupied_distance(p, self.cell_m, reach, self.occ_ratio, reach_m)
    }
}

/// What the shield sees in one step: the lidar hit points (computed once), the neighbours and,
/// optionally, the obstacles the robot remembers.
pub struct Scene<'a> {
    pose: Pose2,
    hits: [(f32, f32); N_BEAMS],
    n_hits: usize,
    neighbours: &'a Neighbours,
    now: u32,
    known: Option<&'a dyn KnownObstacles>,
}

impl<'a> Scene<'a> {
    /// The scene of a frame (`ranges` at their beam angles from `pose`) at the robot's step `now`.
    pub fn new(
        pose: Pose2,
        ranges: &[f32; N_BEAMS],
        max_range: f32,
        neighbours: &'a Neighbours,
        now: u32,
    ) -> Scene<'a> {
        let (hits, n_hits) = lidar_points(&pose, ranges, max_range);
        Scene {
            pose,
            hits,
            n_hits,
            neighbours,
            now,
            known: None,
        }
    }

    /// The same scene with remembered obstacles as well.
    pub fn with_known(self, known: &'a dyn KnownObstacles) -> Scene<'a> {
        Scene {
            known: Some(known),
            ..self
        }
    }
}

/// Radius of a sharpest-turn circle (v / |w| of action 0, 0.08 m).
fn turn_radius() -> f32 {
    let (v, w) = ACTIONS[HARD_LEFT as usize];
    v / libm::fabsf(w)
}

/// Distance from `p` to the segment `a`-`b` (a point when they coincide).
fn segment_distance(p: (f32, f32), a: (f32, f32), b: (f32, f32)) -> f32 {
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let l2 = dx * dx + dy * dy;
    let u = if l2 > 0.0 {
        (((p.0 - a.0) * dx + (p.1 - a.1) * dy) / l2).clamp(0.0, 1.0)
    } else {
        0.0
    };
    hypot(p.0 - (a.0 + u * dx), p.1 - (a.1 + u * dy))
}

impl Shield {
    /// The shield of a robot's configuration; `None` when it is off or a parameter is unusable.
    pub fn of(cfg: &AgentConfig) -> Option<Shield> {
        let s = Shield {
            limit_m: cfg.world.collision_range + cfg.shield.margin_m,
            period_s: cfg.world.control_period_s,
            horizon_s: cfg.shield.horizon_s.max(cfg.world.control_period_s),
            body_m: cfg.map.neighbour_radius_m,
            t_a: cfg.collision.t_a,
            rotate: cfg.shield.rotate,
            unstick: false,
            pass_straight: cfg.shield.pass_straight && cfg.shield.rotate,
            advised: None,
        };
        let ok = [s.limit_m, s.period_s, s.horizon_s, s.t_a]
            .iter()
            .all(|v| v.is_finite() && *v > 0.0)
            && s.body_m.is_finite()
            && s.body_m >= 0.0;
        (cfg.shield.on && ok).then_some(s)
    }

    /// Where neighbour `n` is `t` seconds from now (on its forecast line).
    fn neighbour_at(&self, n: &Neighbour, now: u32, t: f32) -> (f32, f32) {
        let age_steps = now.saturating_sub(n.heard_at).saturating_add(1);
        let k = (age_steps as f32 * self.period_s + t) / self.t_a;
        (
            n.pos.0 + (n.pred.0 - n.pos.0) * k,
            n.pos.1 + (n.pred.1 - n.pos.1) * k,
        )
    }

    /// Clearance of `p` against the hit points and the neighbours' paths from `t0` to `t1` s.
    fn clearance(&self, sc: &Scene<'_>, p: (f32, f32), t0: f32, t1: f32) -> f32 {
        fmath::min(
            self.static_clearance(sc, p),
            self.neighbour_clearance(sc, p, t0, t1),
        )
    }

    /// Clearance of `p` against the hit points and the remembered obstacles.
    #[inline(always)]
    fn static_clearance(&self, sc: &Scene<'_>, p: (f32, f32)) -> f32 {
        let c = fmath::sqrt(nearest_sq(&sc.hits[..sc.n_hits], p));
        match sc.known {
            // Far enough to tell whether an escape circle's centre keeps the limit, and no
            // farther than a hit point already is.
            Some(k) => fmath::min(
                c,
                k.distance(p, fmath::min(c, self.limit_m + 2.0 * turn_radius())),
            ),
            None => c,
        }
    }

    /// Clearance of `p` against the neighbours' paths from `t0` to `t1` s (infinity without
    /// neighbours).
    #[inline(always)]
    fn neighbour_clearance(&self, sc: &Scene<'_>, p: (f32, f32), t0: f32, t1: f32) -> f32 {
        let mut c = f32::INFINITY;
        for n in sc.neighbours.iter() {
            let (a, b) = (
                self.neighbour_at(n, sc.now, t0),
                self.neighbour_at(n, sc.now, t1),
            );
            // `min` ignores a NaN (a forecast that extrapolates to nothing usable).
            c = fmath::min(c, segment_distance(p, a, b) - self.body_m);
        }
        c
    }

    /// Clearance of the better sharpest-turn circle from `q` (its centre's clearance minus the
    /// radius: the circle's nearest point to an obstacle point).
    fn escape(&self, sc: &Scene<'_>, q: Pose2) -> f32 {
        let r = turn_radius();
        let (s, c) = sin_cos(q.yaw);
        let (t0, t1) = (self.period_s, self.horizon_s);
        let left = self.clearance(sc, (q.x - r * s, q.y + r * c), t0, t1);
        let right = self.clearance(sc, (q.x + r * s, q.y - r * c), t0, t1);
        fmath::max(left, right) - r
    }

    /// How action `a` fares in the scene (the escape is computed only when the arc is clear; it
    /// reads NaN otherwise). A rotation in place is assessed on the spot it turns on.
    pub fn assess(&self, sc: &Scene<'_>, a: u8) -> Assessment {
        let half = 0.5 * self.period_s;
        if a == ROTATE_LEFT || a == ROTATE_RIGHT {
            let p = (sc.pose.x, sc.pose.y);
            let arc_m = self.clearance(sc, p, 0.0, self.period_s);
            let escape_m = if arc_m >= self.limit_m {
                self.clearance(sc, p, self.period_s, self.horizon_s)
            } else {
                f32::NAN
            };
            return Assessment { arc_m, escape_m };
        }
        let mid = predict(sc.pose, a, a, half);
        let end = predict(sc.pose, a, a, self.period_s);
        let arc_m = fmath::min(
            self.clearance(sc, (mid.x, mid.y), half, half),
            self.clearance(sc, (end.x, end.y), self.period_s, self.period_s),
        );
        let escape_m = if arc_m >= self.limit_m {
            let circle = self.escape(sc, end);
            if self.unstick && circle < self.limit_m {
                // Unsticking: the end spot itself, against the neighbours' paths to the horizon.
                fmath::max(
                    circle,
                    self.clearance(sc, (end.x, end.y), self.period_s, self.horizon_s),
                )
            } else {
                circle
            }
        } else {
            f32::NAN
        };
        Assessment { arc_m, escape_m }
    }

    /// Narrow passages (`pass_straight`): straight on ends on a spot the robot can rotate on, with
    /// a turning circle's room more kept against the neighbours (they move; walls do not).
    fn passes(&self, sc: &Scene<'_>) -> bool {
        if !self.pass_straight {
            return false;
        }
        let end = predict(sc.pose, STRAIGHT, STRAIGHT, self.period_s);
        let p = (end.x, end.y);
        let near = self.neighbour_clearance(sc, p, self.period_s, self.horizon_s);
        fmath::min(self.static_clearance(sc, p), near - 2.0 * turn_radius()) >= self.limit_m
    }

    /// The action to execute instead of `chosen` (module doc, "What it executes"); `prev` is the
    /// action executed in the previous step.
    pub fn choose(&self, sc: &Scene<'_>, chosen: u8, prev: u8) -> u8 {
        let chosen = if (chosen as usize) < N_ACTIONS {
            chosen
        } else {
            2
        };
        if !sc.pose.is_finite() {
            return chosen;
        }
        let lim = self.limit_m;
        let first = self.assess(sc, chosen);
        if first.safe(lim) || (chosen == STRAIGHT && first.arc_clear(lim) && self.passes(sc)) {
            return chosen;
        }
        let mut all = [first; N_ACTIONS];
        for (a, slot) in all.iter_mut().enumerate() {
            if a != chosen as usize {
                *slot = self.assess(sc, a as u8);
            }
        }
        // 2. The safe action nearest to the chosen one, then the larger arc clearance.
        let mut best: Option<(usize, u8, f32)> = None;
        for (a, s) in all.iter().enumerate() {
            if !s.safe(lim) {
                continue;
            }
            let gap = a.abs_diff(chosen as usize);
            if best.is_none_or(|(g, _, c)| gap < g || (gap == g && s.arc_m > c)) {
                best = Some((gap, a as u8, s.arc_m));
            }
        }
        if let Some((_, a, _)) = best {
            return a;
        }
        // 2b. A narrow passage the advisor (which plans over the map) drives straight through
        // (chosen straight on was checked in step 1).
        let s = STRAIGHT as usize;
        let other = chosen != STRAIGHT && self.advised == Some(STRAIGHT);
        if other && all[s].arc_clear(lim) && self.passes(sc) {
            return STRAIGHT;
        }
        // 3. A safe rotation in place, to the chosen action's side.
        let (hl, hr) = (HARD_LEFT as usize, HARD_RIGHT as usize);
        let rot = if self.rotate {
            let side = match chosen.cmp(&STRAIGHT) {
                _ if prev == ROTATE_LEFT || prev == ROTATE_RIGHT => prev,
                core::cmp::Ordering::Less => ROTATE_LEFT,
                core::cmp::Ordering::Greater => ROTATE_RIGHT,
                core::cmp::Ordering::Equal if all[hr].arc_m > all[hl].arc_m => ROTATE_RIGHT,
                core::cmp::Ordering::Equal => ROTATE_LEFT,
            };
            let other = if side == ROTATE_LEFT {
                ROTATE_RIGHT
            } else {
                ROTATE_LEFT
            };
            // Both rotations stand on the same spot: one assessment serves both.
            let here = self.assess(sc, side);
            if here.safe(lim) {
                return side;
            }
            Some([(side, here), (other, here)])
        } else {
            None
        };
        // 4. The arc-clear action with the largest escape clearance.
        let mut best: Option<(u8, f32)> = None;
        for (a, s) in all.iter().enumerate() {
            if s.arc_clear(lim) && best.is_none_or(|(_, e)| s.escape_m > e) {
                best = Some((a as u8, s.escape_m));
            }
        }
        if let Some((a, _)) = best {
            return a;
        }
        // 5. The sharpest turn or rotation with the largest arc clearance.
        let mut pick = (HARD_LEFT, all[hl].arc_m);
        let mut offer = |a: u8, arc: f32| {
            if arc > pick.1 {
                pick = (a, arc);
            }
        };
        offer(HARD_RIGHT, all[hr].arc_m);
        for (a, s) in rot.iter().flatten() {
            offer(*a, s.arc_m);
        }
        pick.0
    }
}

/// What the robot knows in the step the shield runs in.
pub struct Sensed<'a> {
    pub pose: Pose2,
    pub ranges: &'a [f32; N_BEAMS],
    pub neighbours: &'a Neighbours,
    /// The robot's step (the neighbours' ages count from it).
    pub now: u32,
    /// Remembered obstacles, read when `ShieldConfig::map` is on.
    pub known: Option<&'a dyn KnownObstacles>,
    /// Unsticking is in effect this step (`ShieldConfig::unstick_steps`).
    pub unstick: bool,
    /// The step's advised action (a^j), read with `ShieldConfig::pass_straight`.
    pub advised: Option<u8>,
}

/// The step's shield call: `Some(action)` when the shield (on in `cfg`) replaces `chosen`, `None`
/// when it is off or keeps it; `prev` is the previous step's executed action. Not inlined, so its
/// scene (the hit points) is on the stack only while it runs, never together with the planner's
/// frames.
#[inline(never)]
pub fn replace(cfg: &AgentConfig, s: &Sensed<'_>, chosen: u8, prev: u8) -> Option<u8> {
    let mut sh = Shield::of(cfg)?;
    sh.unstick = s.unstick;
    sh.advised = s.advised;
    let sc = Scene::new(s.pose, s.ranges, cfg.world.max_range, s.neighbours, s.now);
    let sc = match s.known {
        Some(k) if cfg.shield.map && !stale_under_body(cfg, k, s.pose) => sc.with_known(k),
        _ => sc,
    };
    let a = sh.choose(&sc, chosen, prev);
    (a != chosen).then_some(a)
}

/// True when the remembered obstacles put one under the robot's own body: nearer its centre than
/// the collision range less one map cell (a cell may reach up to one cell beyond the obstacle it
/// holds), which no real obstacle can be without a collision. Such a cell is stale: the spot of a
/// neighbour that has left, which the robot's own beams cannot clear while it stands on it (they
/// start inside it). Every arc would then read as blocked, and the fallback that keeps the most
/// clearance drives away from the phantom, into whatever real wall is there.
fn stale_under_body(cfg: &AgentConfig, known: &dyn KnownObstacles, pose: Pose2) -> bool {
    let body = cfg.world.collision_range - cfg.map.cell_m;
    // NaN (a garbage pose or config) compares false: the memory is kept.
    body > 0.0 && known.distance((pose.x, pose.y), body) < body
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ShieldConfig;
    use crate::observation::BEAM_DIRS;
    use shared::PoseForecast;

    fn sensed<'a>(
        pose: &Pose2,
        ranges: &'a [f32; N_BEAMS],
        neighbours: &'a Neighbours,
        now: u32,
        known: Option<&'a dyn KnownObstacles>,
    ) -> Sensed<'a> {
        Sensed {
            pose: *pose,
            ranges,
            neighbours,
            now,
            known,
            unstick: false,
            advised: None,
        }
    }

    #[test]
    fn unsticking_lets_a_robot_between_a_wall_and_a_neighbour_drive_on() {
        // A wall 0.27 m on the right, a standing neighbour 0.45 m on the left: every arc is clear
        // but no sharpest-turn circle is, so the shield rotates; unsticking lets it drive on.
        let mut ranges = [3.5f32; N_BEAMS];
        for k in [17, 18, 19] {
            ranges[k] = 0.27 / libm::cosf(BEAM_DIRS_STEP * (k as f32 - 18.0));
        }
        let mut n = Neighbours::new();
        n.hear(
            &PoseForecast {
                robot: 1,
                step: 1,
                x: 0.0,
                y: 0.45,
                pred_x: 0.0,
                pred_y: 0.45,
                priority: true,
            },
            0,
            1,
            (0.0, 0.0),
        );
        let s = sensed(&ORIGIN, &ranges, &n, 1, None);
        assert!(matches!(
            replace(&on(), &s, STRAIGHT, STRAIGHT),
            Some(ROTATE_LEFT | ROTATE_RIGHT)
        ));
        let s = Sensed { unstick: true, ..s };
        assert_eq!(replace(&on(), &s, STRAIGHT, ROTATE_LEFT), None);
    }

    /// Radians between beams.
    const BEAM_DIRS_STEP: f32 = 2.0 * core::f32::consts::PI / N_BEAMS as f32;

    const ORIGIN: Pose2 = Pose2 {
        x: 0.0,
        y: 0.0,
        yaw: 0.0,
    };

    fn on() -> AgentConfig {
        AgentConfig {
            shield: ShieldConfig {
                on: true,
                ..ShieldConfig::DEFAULT
            },
            ..AgentConfig::default()
        }
    }

    /// The ranges of a straight wall across the heading at `d` m (beams within 75 degrees).
    fn wall_ahead(d: f32) -> [f32; N_BEAMS] {
        core::array::from_fn(|k| {
            let c = BEAM_DIRS[k].0;
            if c > 0.25 {
                d / c
            } else {
                3.5
            }
        })
    }

    fn run(ranges: &[f32; N_BEAMS], n: &Neighbours, chosen: u8) -> Option<u8> {
        replace(&on(), &sensed(&ORIGIN, ranges, n, 1, None), chosen, 2)
    }

    #[test]
    fn wall_ahead_at_0_3_m_replaces_forward_by_a_rotation() {
        let n = Neighbours::new();
        // Straight on keeps 0.26 m > 0.22 m, but from there no turning circle stays clear; the
        // soft turns neither: only the sharpest turns (symmetric scene: either).
        let a = run(&wall_ahead(0.3), &n, 2);
        assert!(matches!(a, Some(HARD_LEFT | HARD_RIGHT)), "{a:?}");
        // At 0.325 m the soft turns are safe again: the nearest to straight on.
        let a = run(&wall_ahead(0.325), &n, 2);
        assert!(matches!(a, Some(1 | 3)), "{a:?}");
        // The same chosen action 1.5 m from the wall is kept.
        assert_eq!(run(&wall_ahead(1.5), &n, 2), None);
    }

    #[test]
    fn open_space_keeps_every_action_and_off_does_nothing() {
        let n = Neighbours::new();
        let open = [3.5f32; N_BEAMS];
        for a in 0..N_ACTIONS as u8 {
            assert_eq!(run(&open, &n, a), None);
        }
        let off = AgentConfig::default();
        assert_eq!(
            replace(&off, &sensed(&ORIGIN, &wall_ahead(0.2), &n, 1, None), 2, 2),
            None
        );
    }

    /// A wall across the heading at x = `.0` m that the scan does not show.
    struct WallAt(f32);
    impl KnownObstacles for WallAt {
        fn distance(&self, p: (f32, f32), reach_m: f32) -> f32 {
            let d = (self.0 - p.0).max(0.0);
            if d <= reach_m {
                d
            } else {
                f32::INFINITY
            }
        }
    }

    /// A remembered obstacle at one point (a stale cell where a neighbour stood).
    struct PointAt(f32, f32);

    impl KnownObstacles for PointAt {
        fn distance(&self, p: (f32, f32), reach_m: f32) -> f32 {
            let d = hypot(self.0 - p.0, self.1 - p.1);
            if d <= reach_m {
                d
            } else {
                f32::INFINITY
            }
        }
    }

    #[test]
    fn a_remembered_cell_under_the_body_is_stale_and_the_scan_decides() {
        let n = Neighbours::new();
        // A wall 0.25 m ahead on the scan; a stale cell 0.035 m behind the robot's centre. Read
        // as real, it blocks every arc, and the fallback drives away from it, toward the wall.
        let wall = wall_ahead(0.25);
        let phantom = PointAt(-0.035, 0.0);
        let a = replace(&on(), &sensed(&ORIGIN, &wall, &n, 1, Some(&phantom)), 2, 2);
        let scan_alone = replace(&on(), &sensed(&ORIGIN, &wall, &n, 1, None), 2, 2);
        assert_eq!(a, scan_alone);
        assert!(matches!(a, Some(ROTATE_LEFT | ROTATE_RIGHT)), "{a:?}");
        // Read as real, the cell makes the shield drive on toward the wall (a Table I action).
        let sh = Shield::of(&on()).unwrap();
        let sc = Scene::new(ORIGIN, &wall, 3.5, &n, 1).with_known(&phantom);
        assert!(sh.choose(&sc, 2, 2) < N_ACTIONS as u8);
        // A cell 0.11 m from the centre may hold a real wall 0.185 m away: it counts.
        let near = PointAt(-0.11, 0.0);
        assert!(!stale_under_body(&on(), &near, ORIGIN));
        assert!(stale_under_body(&on(), &phantom, ORIGIN));
        // Garbage never panics and keeps the memory.
        let nan = Pose2 {
            x: f32::NAN,
            ..ORIGIN
        };
        assert!(!stale_under_body(&on(), &phantom, nan));
    }

    #[test]
    fn a_remembered_obstacle_between_the_beams_counts() {
        let n = Neighbours::new();
        let open = [3.5f32; N_BEAMS];
        let wall = WallAt(0.3);
        // The scan sees nothing; the map knows a wall 0.3 m ahead: forward is replaced.
        let a = replace(&on(), &sensed(&ORIGIN, &open, &n, 1, Some(&wall)), 2, 2);
        assert!(a.is_some_and(|a| a != 2), "{a:?}");
        // Without `ShieldConfig::map` the map is not read.
        let no_map = AgentConfig {
            shield: ShieldConfig {
                map: false,
                ..on().shield
            },
            ..on()
        };
        assert_eq!(
            replace(&no_map, &sensed(&ORIGIN, &open, &n, 1, Some(&wall)), 2, 2),
            None
        );
        // Far away it changes nothing.
        assert_eq!(
            replace(
                &on(),
                &sensed(&ORIGIN, &open, &n, 1, Some(&WallAt(2.0))),
                2,
                2
            ),
            None
        );
    }

    #[test]
    fn everything_blocked_rotates_in_place() {
        let n = Neighbours::new();
        // A ring of obstacles 0.2 m around the robot: no position is 0.22 m clear; every move
        // comes nearer to some hit point, turning on the spot keeps 0.2 m.
        let ring = [0.2f32; N_BEAMS];
        assert_eq!(run(&ring, &n, 2), Some(ROTATE_LEFT));
        assert_eq!(run(&ring, &n, HARD_LEFT), Some(ROTATE_LEFT));
        // Blocked more on the left (0.12 m): the spot is worse than the hard right turn away.
        let mut ranges = ring;
        ranges[5] = 0.15;
        ranges[6] = 0.12;
        ranges[7] = 0.15;
        assert_eq!(run(&ranges, &n, 2), Some(HARD_RIGHT));
        // Without rotations: the sharpest turns only.
        let no_rot = AgentConfig {
            shield: ShieldConfig {
                rotate: false,
                ..on().shield
            },
            ..on()
        };
        assert_eq!(
            replace(&no_rot, &sensed(&ORIGIN, &ring, &n, 1, None), 2, 2),
            Some(HARD_LEFT)
        );
        assert_eq!(
            replace(&no_rot, &sensed(&ORIGIN, &ring, &n, 1, None), HARD_LEFT, 2),
            None
        );
        assert_eq!(
            replace(&no_rot, &sensed(&ORIGIN, &ranges, &n, 1, None), 2, 2),
            Some(HARD_RIGHT)
        );
    }

    #[test]
    fn boxed_in_but_on_a_clear_spot_rotates_toward_the_chosen_side() {
        let n = Neighbours::new();
        // A ring at 0.27 m: the spot keeps 0.22 m, but every Table I action ends where no
        // sharpest-turn circle stays clear. The rotation follows the chosen action's side.
        let ring = [0.27f32; N_BEAMS];
        assert_eq!(run(&ring, &n, 1), Some(ROTATE_LEFT));
        assert_eq!(run(&ring, &n, 3), Some(ROTATE_RIGHT));
        // A rotation keeps its way while the chosen action changes side.
        let keep = replace(&on(), &sensed(&ORIGIN, &ring, &n, 1, None), 1, ROTATE_RIGHT);
        assert_eq!(keep, Some(ROTATE_RIGHT));
    }

    #[test]
    fn wall_on_the_left() {
        let left = |d: f32| -> [f32; N_BEAMS] {
            core::array::from_fn(|k| {
                let s = BEAM_DIRS[k].1;
                if s > 0.25 {
                    d / s
                } else {
                    3.5
                }
            })
        };
        let n = Neighbours::new();
        // 0.3 m away: straight along it and even the hard left are safe (a right circle stays
        // clear) and kept.
        assert_eq!(run(&left(0.3), &n, 2), None);
        assert_eq!(run(&left(0.3), &n, HARD_LEFT), None);
        // 0.2 m away (inside the limit): nothing is clear; rotate away from it.
        assert_eq!(run(&left(0.2), &n, 2), Some(HARD_RIGHT));
        assert_eq!(run(&left(0.2), &n, HARD_LEFT), Some(HARD_RIGHT));
    }

    #[test]
    fn a_door_narrower_than_a_turning_circle_lets_straight_on_through_with_pass_straight() {
        // The robot on the centre line of a 0.7 m passage along x: walls 0.35 m on both sides.
        let door: [f32; N_BEAMS] = core::array::from_fn(|k| {
            let s = libm::fabsf(BEAM_DIRS[k].1);
            if s > 0.1 {
                (0.35 / s).min(3.5)
            } else {
                3.5
            }
        });
        let n = Neighbours::new();
        // No turning circle fits (0.35 - 0.16 < 0.22 m): straight on is not recoverable and the
        // shield rotates on the spot.
        assert!(matches!(
            run(&door, &n, STRAIGHT),
            Some(ROTATE_LEFT | ROTATE_RIGHT)
        ));
        let pass = AgentConfig {
            shield: ShieldConfig {
                pass_straight: true,
                ..on().shield
            },
            ..on()
        };
        let go = |ranges: &[f32; N_BEAMS], n: &Neighbours, chosen: u8| {
            replace(&pass, &sensed(&ORIGIN, ranges, n, 1, None), chosen, 2)
        };
        // With it straight on is kept; a turn (its circle does not fit) still becomes a rotation
        // to its side, unless the advisor chose straight on.
        assert_eq!(go(&door, &n, STRAIGHT), None);
        assert_eq!(go(&door, &n, 1), Some(ROTATE_LEFT));
        let advised = Sensed {
            advised: Some(STRAIGHT),
            ..sensed(&ORIGIN, &door, &n, 1, None)
        };
        assert_eq!(replace(&pass, &advised, 1, 2), Some(STRAIGHT));
        let advised_turn = Sensed {
            advised: Some(3),
            ..advised
        };
        assert_eq!(replace(&pass, &advised_turn, 1, 2), Some(ROTATE_LEFT));
        // A neighbour standing 0.45 m ahead in the door: the end spot keeps the limit against it
        // but not a turning circle's room more, so straight on is refused.
        assert!(matches!(
            go(&door, &on_the_axis(0.45, 0.45), STRAIGHT),
            Some(ROTATE_LEFT | ROTATE_RIGHT)
        ));
        // Without rotations it changes nothing: the spot must be one the robot can rotate on.
        let no_rot = AgentConfig {
            shield: ShieldConfig {
                rotate: false,
                ..pass.shield
            },
            ..pass
        };
        assert_ne!(
            replace(&no_rot, &sensed(&ORIGIN, &door, &n, 1, None), STRAIGHT, 2),
            None
        );
    }

    /// A neighbour heard at step 1 on the x axis at `x`, forecast at `pred_x` after t_a.
    fn on_the_axis(x: f32, pred_x: f32) -> Neighbours {
        let mut n = Neighbours::new();
        n.hear(
            &PoseForecast {
                robot: 3,
                step: 7,
                x,
                y: 0.0,
                pred_x,
                pred_y: 0.0,
                priority: true,
            },
            0,
            1,
            (0.0, 0.0),
        );
        n
    }

    #[test]
    fn a_neighbour_closing_in_head_on_stops_forward() {
        let open = [3.5f32; N_BEAMS];
        // 0.45 m ahead, coming at 0.15 m/s (0.03 m per t_a = 0.2 s).
        let a = run(&open, &on_the_axis(0.45, 0.42), 2);
        assert!(
            matches!(a, Some(0 | 1 | 3 | 4 | ROTATE_LEFT | ROTATE_RIGHT)),
            "{a:?}"
        );
        let no_rot = AgentConfig {
            shield: ShieldConfig {
                rotate: false,
                ..on().shield
            },
            ..on()
        };
        let a = replace(
            &no_rot,
            &sensed(&ORIGIN, &open, &on_the_axis(0.45, 0.42), 1, None),
            2,
            2,
        );
        assert!(matches!(a, Some(0 | 1 | 3 | 4)), "{a:?}");
        // The same neighbour driving away: forward is kept.
        assert_eq!(run(&open, &on_the_axis(0.45, 0.48), 2), None);
    }

    #[test]
    fn garbage_never_panics_and_gives_an_action() {
        let mut n = Neighbours::new();
        for (r, v) in [f32::NAN, f32::INFINITY, -f32::INFINITY, 1e30]
            .into_iter()
            .enumerate()
        {
            n.hear(
                &PoseForecast {
                    robot: r as u16 + 1,
                    step: u32::MAX,
                    x: v,
                    y: 0.1,
                    pred_x: -v,
                    pred_y: v,
                    priority: false,
                },
                0,
                u32::MAX,
                (0.0, 0.0),
            );
        }
        let ranges = [f32::NAN, -1.0, 0.0, f32::INFINITY, 0.1, 3.5, 9.0, 0.3]
            .iter()
            .cycle()
            .take(N_BEAMS)
            .copied()
            .collect::<heapless::Vec<f32, N_BEAMS>>();
        let mut r = [0f32; N_BEAMS];
        r.copy_from_slice(&ranges);
        for pose in [
            ORIGIN,
            Pose2 {
                x: f32::NAN,
                y: 0.0,
                yaw: 0.0,
            },
            Pose2 {
                x: 1e30,
                y: -1e30,
                yaw: 1e20,
            },
        ] {
            for chosen in [0u8, 2, 4, 5, 255] {
                for now in [0u32, 1, u32::MAX] {
                    if let Some(a) = replace(&on(), &sensed(&pose, &r, &n, now, None), chosen, 2) {
                        assert!(a < N_ACTIONS as u8 && a != chosen);
                    }
                }
            }
        }
        let mut bad = on();
        bad.shield.margin_m = f32::NAN;
        assert_eq!(Shield::of(&bad), None);
    }
}
