//! Phase 3: the kNN collision controller with priority tags (paper Sec. III-D, Fig. 3).
//!
//! A robot that yields to some neighbour (see [`yields_to`]) and whose predicted position is within
//! the safe distance of that neighbour's predicted position builds the point set (its lidar hit
//! points, at the real beam angles, plus every heard neighbour's current and predicted position),
//! predicts its pose for every action (Eq. 11-23), scores each by its distance to the nearest point
//! (kNN with k = 1) and executes the action with the largest score.
//!
//! # Priority rule for N robots (deterministic; docs/paper-facts.md#collision-controller gives only the two-robot rule)
//! - Every robot starts with its tag set. Reaching a goal clears it. A robot sets its tag again when
//!   it hears a neighbour's tag go from set to clear (that neighbour reached a goal). For two robots
//!   this is exactly the code's rule.
//! - Pairwise, robot i yields to neighbour j when j's tag is set and i's is not, or when both tags
//!   are equal and j has the lower robot id. So of any two robots exactly one yields, and the two
//!   agree without talking further (both see the same tags and ids).
//!
//! # Static-obstacle guard (deviation, off in the paper; `CollisionConfig::wall_clearance_m`)
//! The paper's controller acts only on predicted robot-robot conflicts. In our tests almost every
//! collision is the policy driving into the end of a wall piece while no neighbour is near
//! (docs/experiments.md, "Why tests fail"). With the guard on, every robot (walls need no
//! priority) whose executed action would bring it, after [`WallGuard::horizon_s`], closer than
//! [`WallGuard::clearance_m`] to a lidar hit point replaces the action by the kNN rule above
//! (largest distance to the nearest point of the same point set). The guard predicts with the
//! action alone (the robot executes it alone; Eq. 11-12's average with the previous action
//! models inertia the robot does not have), and runs only when no robot-robot conflict
//! triggered the paper's rule first.
//!
//! # Crowds (deviations, off in the paper; docs/agent-core.md, "Stand-offs in crowds")
//! - [`Situation::closing_only`]: a neighbour it yields to triggers the rule only when the two
//!   close in (predicted positions nearer each other than the current ones); with
//!   [`Situation::narrow`] only where neither robot is between walls of the known map, since in
//!   a bottleneck giving way early keeps the way clear.
//! - [`YieldFrom::Yielded`]: a yielding robot scores the actions against the neighbours it yields
//!   to alone and leaves walls and the other robots to the safety shield. With the paper's point
//!   set a robot in a doorway keeps away from the nearest point, often a door post, and so moves
//!   to the middle of the door it should clear.
//! - [`Situation::passage`]: a robot in a passage of the known map (a door) has priority over a
//!   robot outside one; between two robots both in or both out the tags decide. The door is a
//!   one-lane queue: with the tags alone the robot in it yields to a robot of lower id outside
//!   and blocks it for both sides. Both robots judge from positions on the same map, so no wire
//!   field is needed.
//! - [`Verdict`] says besides the decision whether the robot met a conflict on either side (it
//!   yields, or a neighbour yields to it): the stand-off rule (`crate::standoff`) counts them.

use crate::config::{AgentConfig, YieldFrom};
use crate::neighbours::{Neighbour, Neighbours};
use crate::observation::{beam_end, hypot, sanitize_range, sin_cos};
use crate::pose_prediction::predict;
use shared::{Pose2, N_ACTIONS, N_BEAMS};

/// Angle between beams (docs/paper-facts.md#lidar: 24 beams over 360 degrees, beam k at k * 15 degrees CCW).
pub const BEAM_STEP_RAD: f32 = 2.0 * core::f32::consts::PI / N_BEAMS as f32;

/// True when a robot (`my_tag`, `me`) must give way to a neighbour (`their_tag`, `them`).
pub fn yields_to(my_tag: bool, me: u16, their_tag: bool, them: u16) -> bool {
    (their_tag && !my_tag) || (their_tag == my_tag && them < me)
}

/// This robot's priority tag (see the module doc for the rule).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct PriorityTag(pub bool);

impl Default for PriorityTag {
    fn default() -> Self {
        PriorityTag(true)
    }
}

impl PriorityTag {
    pub fn on_goal_reached(&mut self) {
        self.0 = false;
    }
    pub fn on_neighbour_gave_up(&mut self) {
        self.0 = true;
    }
}

/// Why the controller acted or not (for tests and counters).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Decision {
    /// Nobody to yield to within the safe distance: keep the chosen action.
    Keep,
    /// Triggered: execute this action (may equal the chosen one).
    Override(u8),
}

/// The static-obstacle guard's parameters (module doc); `clearance_m <= 0` switches it off.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WallGuard {
    /// Smallest allowed distance (m) from the predicted position to a lidar hit point.
    pub clearance_m: f32,
    /// Prediction horizon (s).
    pub horizon_s: f32,
}

impl WallGuard {
    /// Off: the paper's controller.
    pub const OFF: WallGuard = WallGuard {
        clearance_m: 0.0,
        horizon_s: 0.5,
    };

    /// The guard of a robot's configuration (`CollisionConfig::wall_*`). Off when the shield is on
    /// (`ShieldConfig::on`): the shield checks every executed action against the same lidar
    /// points (and the neighbours) along its arc, so the guard would only replace an action
    /// earlier, by the one farthest from the walls instead of the safe one closest to the choice.
    pub fn of(cfg: &AgentConfig) -> WallGuard {
        if cfg.shield.on {
            return WallGuard::OFF;
        }
        WallGuard {
            clearance_m: cfg.collision.wall_clearance_m,
            horizon_s: cfg.collision.wall_horizon_s,
        }
    }

    fn on(&self) -> bool {
        self.clearance_m > 0.0 && self.horizon_s.is_finite() && self.horizon_s > 0.0
    }
}

/// Inputs of one decision.
pub struct Situation<'a> {
    pub pose: Pose2,
    pub prev_action: u8,
    pub chosen: u8,
    pub ranges: &'a [f32; N_BEAMS],
    pub max_range: f32,
    pub t_a: f32,
    pub safe_distance: f32,
    pub me: u16,
    pub tag: PriorityTag,
    pub neighbours: &'a Neighbours,
    /// The static-obstacle guard ([`WallGuard::OFF`]: the paper's controller).
    pub guard: WallGuard,
    /// Only a neighbour that closes in is a conflict (`CollisionConfig::closing_only`; false:
    /// the paper).
    pub closing_only: bool,
    /// The point set of a yielding robot's kNN scoring (`YieldFrom::All`: the paper).
    pub yield_from: YieldFrom,
    /// Passage priority (`CollisionConfig::passage_reach`; `None`: the paper).
    pub passage: Option<Passage<'a>>,
    /// Where `closing_only` does not apply (`CollisionConfig::closing_only_reach`): between walls
    /// of the known map, judged for both robots; `None`: everywhere it applies.
    pub narrow: Option<Passage<'a>>,
    /// The robot's current goal (world frame): what "right" means for `keep_right`.
    pub goal: (f32, f32),
    /// Keep right when giving way (`CollisionConfig::keep_right`; 0: the paper's score).
    pub keep_right: f32,
}

/// A view of the known map's passages (or narrow places) for one decision: passage priority's
/// and `closing_only`'s in the open.
#[derive(Clone, Copy)]
pub struct Passage<'a> {
    /// Whether this robot (its current position) is in a passage, judged once per decision.
    pub here: bool,
    /// Whether a world point is in a passage of the known map.
    pub at: &'a dyn Fn((f32, f32)) -> bool,
}

/// A decision and the conflicts seen on either side.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Verdict {
    pub decision: Decision,
    /// Some neighbour it yields to is in conflict with it (the paper's trigger, with
    /// `closing_only` when on): the robot yields.
    pub conflict: bool,
    /// Some neighbour that yields to it is in conflict with it (the same test from the other
    /// side): the robot holds priority over a robot in its way.
    pub held: bool,
}

/// Squared distance between two points.
fn dist_sq(a: (f32, f32), b: (f32, f32)) -> f32 {
    let (dx, dy) = (a.0 - b.0, a.1 - b.1);
    dx * dx + dy * dy
}

fn dist(a: (f32, f32), b: (f32, f32)) -> f32 {
    hypot(a.0 - b.0, a.1 - b.1)
}

/// True when `n` is in conflict with this robot: their predicted positions within the safe
/// distance (Phase 3, line 15) and, with `closing_only`, nearer each other than their current
/// positions. `own` is this robot's predicted position. Who yields is [`yields_to`]'s question.
fn conflicting(s: &Situation<'_>, own: (f32, f32), n: &Neighbour) -> bool {
    // NaN compares false: a neighbour whose distances are not numbers is no conflict.
    dist(own, n.pred) <= s.safe_distance
        && (!s.closing_only
            || dist_sq(own, n.pred) < dist_sq((s.pose.x, s.pose.y), n.pos)
            // Not closing in: still a conflict in a narrow place (the map only looked up here).
            || s.narrow.is_some_and(|w| w.here || (w.at)(n.pos)))
}

/// True when this robot gives way to `n`. With passage priority a robot in a passage has
/// priority over one outside; otherwise, and between two robots both in or both out, the tags
/// decide ([`yields_to`]). Both robots judge from positions on the same known map (their own
/// pose, the other's broadcast position), so they agree up to the forecast's age.
fn gives_way(s: &Situation<'_>, n: &Neighbour) -> bool {
    if let Some(p) = s.passage {
        let theirs = (p.at)(n.pos);
        if p.here != theirs {
            return theirs;
        }
    }
    yields_to(s.tag.0, s.me, n.priority, n.robot)
}

/// True when `n` is a neighbour this robot yields to and is in conflict with.
fn in_conflict(s: &Situation<'_>, own: (f32, f32), n: &Neighbour) -> bool {
    conflicting(s, own, n) && gives_way(s, n)
}

/// The Phase 3 decision.
pub fn decide(s: &Situation<'_>) -> Decision {
    verdict(s).decision
}

/// The Phase 3 decision and whether a conflict was seen ([`Verdict`]).
pub fn verdict(s: &Situation<'_>) -> Verdict {
    let mut v = Verdict {
        decision: Decision::Keep,
        conflict: false,
        held: false,
    };
    if !s.pose.is_finite() {
        return v;
    }
    let own = predict(s.pose, s.prev_action, s.chosen, s.t_a);
    let own = (own.x, own.y);
    for n in s.neighbours.iter() {
        if conflicting(s, own, n) {
            if gives_way(s, n) {
                v.conflict = true;
            } else {
                v.held = true;
            }
        }
    }
    if v.conflict {
        v.decision = Decision::Override(best_action(s));
    } else if s.guard.on() {
        if let Some(a) = guard_wall(s) {
            v.decision = Decision::Override(a);
        }
    }
    v
}

/// The static-obstacle guard: `Some(action)` when the chosen action's predicted position comes
/// within the clearance of a lidar hit point (module doc), `None` when it keeps clear.
pub fn guard_wall(s: &Situation<'_>) -> Option<u8> {
    let g = s.guard;
    let (hits, n) = hit_points(s);
    let hits = &hits[..n];
    if hits.is_empty() {
        return None;
    }
    let q = predict(s.pose, s.chosen, s.chosen, g.horizon_s);
    let d2 = nearest_sq(hits, (q.x, q.y));
    // Clear (or NaN: nothing to compare) -> keep the action.
    if d2.is_nan() || d2 >= g.clearance_m * g.clearance_m {
        return None;
    }
    // Phase 3's kNN score over the hit points and the neighbours, at the guard's prediction.
    Some(knn_best(
        s,
        hits,
        |a| predict(s.pose, a, a, g.horizon_s),
        |_| 0.0,
    ))
}

/// kNN (k = 1) scoring of every action: distance from its predicted position to the nearest point of
/// the point set; the largest wins (the lowest index on ties).
pub fn best_action(s: &Situation<'_>) -> u8 {
    let at = |a| predict(s.pose, s.prev_action, a, s.t_a);
    if s.yield_from == YieldFrom::Yielded {
        return yielded_best(s, at);
    }
    let (hits, n) = hit_points(s);
    let pos = (s.pose.x, s.pose.y);
    let right = keep_right_axis(s);
    knn_best(s, &hits[..n], at, |q| {
        right.map_or(0.0, |((rx, ry), k)| {
            k * ((q.0 - pos.0) * rx + (q.1 - pos.1) * ry)
        })
    })
}

/// `CollisionConfig::keep_right`: the unit vector to the right of the line from the robot to its
/// goal and the weight; `None` when off, or when the weight or the goal's direction is not a
/// number (garbage keeps the paper's score).
fn keep_right_axis(s: &Situation<'_>) -> Option<((f32, f32), f32)> {
    let k = s.keep_right;
    if !(k.is_finite() && k != 0.0) {
        return None;
    }
    let (gx, gy) = (s.goal.0 - s.pose.x, s.goal.1 - s.pose.y);
    let l = hypot(gx, gy);
    (l.is_finite() && l > 1e-3).then(|| ((gy / l, -gx / l), k))
}

/// [`YieldFrom::Yielded`]: the action whose predicted position (`at(action)`) is farthest from
/// the nearest current or predicted position of a neighbour in conflict; `s.chosen` when no
/// score is finite, the lowest index on ties.
fn yielded_best(s: &Situation<'_>, at: impl Fn(u8) -> Pose2) -> u8 {
    let own = at(s.chosen);
    let own = (own.x, own.y);
    let q: [Pose2; N_ACTIONS] = core::array::from_fn(|a| at(a as u8));
    // Each action's squared distance to the nearest such position; which neighbours are in
    // conflict does not depend on the action, so each is judged once.
    let mut d2 = [f32::INFINITY; N_ACTIONS];
    for n in s.neighbours.iter().filter(|n| in_conflict(s, own, n)) {
        for (d, q) in d2.iter_mut().zip(&q) {
            for p in [n.pos, n.pred] {
                *d = crate::fmath::min(*d, dist_sq((q.x, q.y), p));
            }
        }
    }
    let mut best = (s.chosen, f32::NEG_INFINITY);
    for (a, d2) in d2.into_iter().enumerate() {
        let a = a as u8;
        if d2.is_finite() && d2 > best.1 {
            best = (a, d2);
        }
    }
    best.0
}

/// The action whose predicted pose (`at(action)`) is farthest from the nearest point of the set
/// (hit points and neighbours), plus `bias` of its predicted position; `s.chosen` when no score
/// is finite, the lowest index on ties.
fn knn_best(
    s: &Situation<'_>,
    hits: &[(f32, f32)],
    at: impl Fn(u8) -> Pose2,
    bias: impl Fn((f32, f32)) -> f32,
) -> u8 {
    let mut best = (s.chosen, f32::NEG_INFINITY);
    for a in 0..N_ACTIONS as u8 {
        let q = at(a);
        let score = nearest(s, hits, (q.x, q.y)) + bias((q.x, q.y));
        if score > best.1 {
            best = (a, score);
        }
    }
    best.0
}

/// The lidar hit points of a decision, computed once per decision.
fn hit_points(s: &Situation<'_>) -> ([(f32, f32); N_BEAMS], usize) {
    lidar_points(&s.pose, s.ranges, s.max_range)
}

/// The lidar hit points (beams with a return, at their real angles) in world coordinates: the
/// first `n` entries of the array. Shared with the shield (`crate::shield`).
pub(crate) fn lidar_points(
    pose: &Pose2,
    ranges: &[f32; N_BEAMS],
    max_range: f32,
) -> ([(f32, f32); N_BEAMS], usize) {
    let mut hits = [(0f32, 0f32); N_BEAMS];
    let mut n = 0;
    let sc = sin_cos(pose.yaw);
    for (k, r) in ranges.iter().enumerate() {
        let r = sanitize_range(*r, max_range);
        if r >= max_range {
            continue; // no return: no obstacle on this beam
        }
        hits[n] = beam_end(pose, sc, k, r);
        n += 1;
    }
    (hits, n)
}

/// Distance from `p` to the nearest of `hits` or the neighbours' positions (infinity if none).
/// Compares squared distances and takes one square root.
fn nearest(s: &Situation<'_>, hits: &[(f32, f32)], p: (f32, f32)) -> f32 {
    let sq = |q: (f32, f32)| {
        let (dx, dy) = (p.0 - q.0, p.1 - q.1);
        dx * dx + dy * dy
    };
    let mut d2 = nearest_sq(hits, p);
    for n in s.neighbours.iter() {
        for q in [n.pos, n.pred] {
            let v = sq(q);
            if v.is_finite() {
                d2 = crate::fmath::min(d2, v);
            }
        }
    }
    crate::fmath::sqrt(d2)
}

/// Squared distance from `p` to the nearest of `hits` (infinity if none; `min` ignores a NaN).
pub(crate) fn nearest_sq(hits: &[(f32, f32)], p: (f32, f32)) -> f32 {
    hits.iter().fold(f32::INFINITY, |d2, h| {
        let (dx, dy) = (p.0 - h.0, p.1 - h.1);
        crate::fmath::min(d2, dx * dx + dy * dy)
    })
}

/// Distance from `p` to the nearest lidar hit point or neighbour position (infinity if none).
pub fn nearest_point_distance(s: &Situation<'_>, p: (f32, f32)) -> f32 {
    let (hits, n) = hit_points(s);
    nearest(s, &hits[..n], p)
}

/// Velocity of an action (Table I and the shield's rotations: [`shared::actions::velocity`]).
pub fn action_velocity(a: u8) -> (f32, f32) {
    shared::actions::velocity(a)
}

#[cfg(test)]
mod tests {
    use super::*;
    use shared::PoseForecast;

    fn hear(n: &mut Neighbours, robot: u16, pos: (f32, f32), pred: (f32, f32), priority: bool) {
        n.hear(
            &PoseForecast {
                robot,
                step: 1,
                x: pos.0,
                y: pos.1,
                pred_x: pred.0,
                pred_y: pred.1,
                priority,
            },
            99,
            1,
            (0.0, 0.0),
        );
    }

    fn sit<'a>(ranges: &'a [f32; N_BEAMS], n: &'a Neighbours, me: u16, tag: bool) -> Situation<'a> {
        Situation {
            pose: Pose2 {
                x: 0.0,
                y: 0.0,
                yaw: 0.0,
            },
            prev_action: 2,
            chosen: 2,
            ranges,
            max_range: 3.5,
            t_a: 0.2,
            safe_distance: 0.8,
            me,
            tag: PriorityTag(tag),
            neighbours: n,
            guard: WallGuard::OFF,
            closing_only: false,
            passage: None,
            narrow: None,
            yield_from: YieldFrom::All,
            goal: (5.0, 0.0),
            keep_right: 0.0,
        }
    }

    #[test]
    fn keep_right_gives_way_to_the_right_of_the_line_to_the_goal() {
        // A neighbour of priority head-on: the scores of mirrored turns tie, and the paper's
        // choice (lowest index) turns left. Keeping right turns right of the line to the goal,
        // whatever the heading; garbage keeps the paper's choice.
        let ranges = [3.5f32; N_BEAMS];
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.0), (0.57, 0.0), true);
        let with = |keep_right: f32, goal: (f32, f32)| {
            let s = Situation {
                keep_right,
                goal,
                ..sit(&ranges, &n, 1, true)
            };
            match decide(&s) {
                Decision::Override(a) => a,
                Decision::Keep => panic!("should trigger"),
            }
        };
        let left = |a: u8| a < 2;
        let right = |a: u8| a > 2 && a < N_ACTIONS as u8;
        assert!(left(with(0.0, (5.0, 0.0))));
        assert!(right(with(1.0, (5.0, 0.0))), "{}", with(1.0, (5.0, 0.0)));
        // The goal behind it: right of that line is the robot's left.
        assert!(left(with(1.0, (-5.0, 0.0))));
        // A negative weight keeps left of the line: with the goal behind, the robot's right.
        assert!(right(with(-1.0, (-5.0, 0.0))));
        assert_eq!(with(f32::NAN, (5.0, 0.0)), with(0.0, (5.0, 0.0)));
        assert_eq!(with(f32::INFINITY, (5.0, 0.0)), with(0.0, (5.0, 0.0)));
        assert_eq!(with(1.0, (f32::NAN, 0.0)), with(0.0, (5.0, 0.0)));
        assert_eq!(
            with(1.0, (0.0, 0.0)),
            with(0.0, (5.0, 0.0)),
            "at the goal: no line"
        );
    }

    #[test]
    fn exactly_one_of_two_yields() {
        for (ta, tb) in [(true, true), (true, false), (false, true), (false, false)] {
            let a = yields_to(ta, 1, tb, 2);
            let b = yields_to(tb, 2, ta, 1);
            assert!(a ^ b, "tags {ta} {tb}");
        }
        assert!(yields_to(false, 0, true, 5));
        assert!(yields_to(true, 3, true, 1));
    }

    #[test]
    fn head_on_neighbour_triggers_and_turns_away() {
        let ranges = [3.5f32; N_BEAMS];
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.0), (0.57, 0.0), true);
        let s = sit(&ranges, &n, 1, true);
        match decide(&s) {
            Decision::Override(a) => assert_ne!(a, 2, "driving straight at the neighbour"),
            Decision::Keep => panic!("should trigger"),
        }
        // The neighbour slightly to the left: turn right.
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.1), (0.57, 0.1), true);
        assert!(matches!(
            decide(&sit(&ranges, &n, 1, true)),
            Decision::Override(3 | 4)
        ));
    }

    #[test]
    fn priority_robot_and_far_neighbours_keep_their_action() {
        let ranges = [3.5f32; N_BEAMS];
        let mut n = Neighbours::new();
        hear(&mut n, 5, (0.6, 0.0), (0.57, 0.0), true);
        assert_eq!(decide(&sit(&ranges, &n, 1, true)), Decision::Keep); // lower id has priority
        let mut n = Neighbours::new();
        hear(&mut n, 0, (2.0, 0.0), (1.97, 0.0), true);
        assert_eq!(decide(&sit(&ranges, &n, 1, true)), Decision::Keep); // beyond 0.8 m
    }

    #[test]
    fn a_robot_in_a_passage_has_priority_over_one_outside() {
        let ranges = [3.5f32; N_BEAMS];
        // The passage: x >= 0.3 (the neighbour's side).
        let door = |p: (f32, f32)| p.0 >= 0.3;
        // Robot 1 at the origin, neighbour 5 in the passage 0.6 m ahead: by ids robot 1 keeps
        // its way; with passage priority it gives way.
        let mut n = Neighbours::new();
        hear(&mut n, 5, (0.6, 0.0), (0.57, 0.0), true);
        let mut s = sit(&ranges, &n, 1, true);
        assert_eq!(decide(&s), Decision::Keep);
        s.passage = Some(Passage {
            here: door((s.pose.x, s.pose.y)),
            at: &door,
        });
        let v = verdict(&s);
        assert!(v.conflict && !v.held && matches!(v.decision, Decision::Override(_)));
        // Seen from the neighbour (in the passage), robot 1 outside yields to it: exactly one
        // of the two gives way.
        let mut n1 = Neighbours::new();
        hear(&mut n1, 1, (0.0, 0.0), (0.03, 0.0), true);
        let mut s5 = sit(&ranges, &n1, 5, true);
        s5.pose.x = 0.6;
        s5.pose.yaw = core::f32::consts::PI;
        s5.passage = Some(Passage {
            here: door((s5.pose.x, s5.pose.y)),
            at: &door,
        });
        let v5 = verdict(&s5);
        assert!(!v5.conflict && v5.held && v5.decision == Decision::Keep);
        // Both in the passage: the tags and ids decide again (robot 1 keeps its way).
        let everywhere = |_: (f32, f32)| true;
        s.passage = Some(Passage {
            here: true,
            at: &everywhere,
        });
        assert_eq!(decide(&s), Decision::Keep);
    }

    #[test]
    fn lidar_points_use_real_beam_angles() {
        let mut ranges = [3.5f32; N_BEAMS];
        ranges[6] = 0.5; // 90 degrees: a wall point at (0, 0.5)
        let n = Neighbours::new();
        let s = sit(&ranges, &n, 1, true);
        assert!((nearest_point_distance(&s, (0.0, 0.0)) - 0.5).abs() < 1e-5);
        assert!((nearest_point_distance(&s, (0.0, 0.3)) - 0.2).abs() < 1e-5);
        // With a wall close on the left and a neighbour ahead, the best action turns right.
        ranges[6] = 0.25;
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.5, 0.0), (0.47, 0.0), true);
        let s = sit(&ranges, &n, 1, true);
        assert!(matches!(decide(&s), Decision::Override(3 | 4)));
    }

    #[test]
    fn wall_guard_turns_away_from_a_wall_ahead_only_when_on() {
        // A wall 0.30 m ahead (beams -15, 0, +15 degrees), no neighbours.
        let mut ranges = [3.5f32; N_BEAMS];
        ranges[0] = 0.30;
        ranges[1] = 0.31;
        ranges[N_BEAMS - 1] = 0.31;
        let n = Neighbours::new();
        let mut s = sit(&ranges, &n, 1, true);
        assert_eq!(
            decide(&s),
            Decision::Keep,
            "guard off: the paper's controller"
        );
        s.guard = WallGuard {
            clearance_m: 0.26,
            horizon_s: 0.5,
        };
        // Straight on: 0.075 m in 0.5 s leaves 0.225 m < 0.26 m: the guard picks a hard turn.
        assert!(matches!(decide(&s), Decision::Override(0 | 4)));
        // Far from the wall (1 m): no override.
        ranges[0] = 1.0;
        ranges[1] = 1.0;
        ranges[N_BEAMS - 1] = 1.0;
        assert_eq!(decide(&sit_guarded(&ranges, &n)), Decision::Keep);
        // A wall on the left at 0.22 m: a left turn is replaced by a right turn.
        let mut ranges = [3.5f32; N_BEAMS];
        ranges[5] = 0.23;
        ranges[6] = 0.22;
        ranges[7] = 0.23;
        let mut s = sit_guarded(&ranges, &n);
        s.chosen = 0;
        s.prev_action = 0;
        assert!(matches!(decide(&s), Decision::Override(3 | 4)));
        // No returns at all (open space), or garbage ranges: nothing to guard, never a panic.
        let open = [3.5f32; N_BEAMS];
        assert_eq!(decide(&sit_guarded(&open, &n)), Decision::Keep);
        let garbage = [f32::NAN; N_BEAMS];
        assert_eq!(decide(&sit_guarded(&garbage, &n)), Decision::Keep);
        let mut s = sit_guarded(&ranges, &n);
        s.guard.horizon_s = f32::NAN;
        assert_eq!(decide(&s), Decision::Keep);
    }

    fn sit_guarded<'a>(ranges: &'a [f32; N_BEAMS], n: &'a Neighbours) -> Situation<'a> {
        let mut s = sit(ranges, n, 1, true);
        s.guard = WallGuard::of(&AgentConfig::default());
        s
    }

    #[test]
    fn closing_only_ignores_a_neighbour_driving_away_and_reports_both_sides() {
        let ranges = [3.5f32; N_BEAMS];
        // Robot 0 ahead at 0.6 m, driving away (its prediction 0.03 m farther).
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.0), (0.63, 0.0), true);
        let mut s = sit(&ranges, &n, 1, true);
        // Our own prediction moves 0.03 m toward it: the paper's test triggers...
        assert!(matches!(decide(&s), Decision::Override(_)));
        // ...but the two do not close in (0.6 m now, 0.6 m predicted).
        s.closing_only = true;
        let v = verdict(&s);
        assert_eq!(
            (v.decision, v.conflict, v.held),
            (Decision::Keep, false, false)
        );
        // Head-on it closes in: a conflict, and robot 0 sees robot 1 in its way (it holds priority).
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.0), (0.57, 0.0), true);
        let mut s = sit(&ranges, &n, 1, true);
        s.closing_only = true;
        let v = verdict(&s);
        assert!(v.conflict && !v.held && matches!(v.decision, Decision::Override(_)));
        let mut s = sit(&ranges, &n, 1, true);
        s.me = 7;
        s.tag = PriorityTag(true);
        let mut m = Neighbours::new();
        hear(&mut m, 9, (0.6, 0.0), (0.57, 0.0), true);
        s.neighbours = &m;
        let v = verdict(&s);
        assert!(!v.conflict && v.held && v.decision == Decision::Keep);
    }

    #[test]
    fn closing_only_keeps_the_papers_test_in_narrow_places() {
        let ranges = [3.5f32; N_BEAMS];
        // Robot 0 ahead at 0.6 m, driving away: no conflict under closing_only in the open.
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.6, 0.0), (0.63, 0.0), true);
        let open = |_: (f32, f32)| false;
        let mut s = sit(&ranges, &n, 1, true);
        s.closing_only = true;
        s.narrow = Some(Passage {
            here: false,
            at: &open,
        });
        assert_eq!(decide(&s), Decision::Keep);
        // This robot in a narrow place: the paper's test, so it gives way.
        s.narrow = Some(Passage {
            here: true,
            at: &open,
        });
        assert!(matches!(decide(&s), Decision::Override(_)));
        // The neighbour in one (x > 0.3): the same, so both robots of the pair judge alike.
        let ahead = |p: (f32, f32)| p.0 > 0.3;
        s.narrow = Some(Passage {
            here: false,
            at: &ahead,
        });
        assert!(matches!(decide(&s), Decision::Override(_)));
    }

    #[test]
    fn yielded_scores_against_the_neighbours_it_yields_to_alone() {
        // A wall close on the right (beams -75..-105 degrees) and the robot it yields to ahead
        // on the left: the paper's point set turns away from the nearer wall (left, toward the
        // neighbour's side); `Yielded` turns away from the neighbour (right), leaving the wall
        // to the shield.
        let mut ranges = [3.5f32; N_BEAMS];
        for k in [17, 18, 19] {
            ranges[k] = 0.25;
        }
        let mut n = Neighbours::new();
        hear(&mut n, 0, (0.5, 0.25), (0.47, 0.25), true);
        let mut s = sit(&ranges, &n, 1, true);
        assert!(matches!(decide(&s), Decision::Override(0 | 1)));
        s.yield_from = YieldFrom::Yielded;
        assert!(matches!(decide(&s), Decision::Override(3 | 4)));
        // Garbage forecasts: an action, never a panic.
        let mut n = Neighbours::new();
        hear(&mut n, 0, (f32::NAN, 0.0), (0.1, f32::INFINITY), true);
        s.neighbours = &n;
        assert!(matches!(
            decide(&s),
            Decision::Keep | Decision::Override(0..=4)
        ));
    }

    #[test]
    fn n_neighbours_and_garbage() {
        let mut ranges = [f32::NAN; N_BEAMS];
        ranges[0] = -1.0;
        let mut n = Neighbours::new();
        for r in 0..8u16 {
            let a = r as f32;
            hear(
                &mut n,
                r,
                (libm::cosf(a) * 0.5, libm::sinf(a) * 0.5),
                (libm::cosf(a) * 0.5, libm::sinf(a) * 0.5),
                true,
            );
        }
        let s = sit(&ranges, &n, 10, true);
        assert!(matches!(decide(&s), Decision::Override(a) if a < 5));
        let mut s = sit(&ranges, &n, 10, true);
        s.pose.x = f32::NAN;
        assert_eq!(decide(&s), Decision::Keep);
    }
}
