//! The ORCA baseline (van den Berg, Guy, Lin, Manocha: "Reciprocal n-body collision avoidance",
//! ISRR 2009), computed by the host for robots whose driver is `agent_core::Driver::Orca`, with
//! the `dodgy_2d` crate (a port of RVO2).
//!
//! Each step, for every robot in id order, from the world as it is before anyone moves:
//! 1. preferred velocity: `max_speed` along the path to the goal ([`GoalField`]: around walls,
//!    straight when the goal is in sight), slowing within `slow_radius` of the goal;
//! 2. ORCA velocity: `dodgy_2d::Agent::compute_avoiding_velocity` against the other robots within
//!    `neighbour_range` (true positions, velocities measured from the last step's motion) and the
//!    map's wall edges within reach (each an open obstacle, solid on its left: `Map::walls` keeps
//!    outline edges with the free side on the right, the convention ORCA uses);
//! 3. command, by the [`Tracking`] of the driver:
//!    - [`Tracking::NearestAction`] (`Driver::Orca`): the one of the robot's five (v, w) actions
//!      whose mean velocity over the control period (the exact arc's displacement / 0.25 s) is
//!      nearest to ORCA's ([`nearest_action`]);
//!    - [`Tracking::Unicycle`] (`Driver::OrcaUnicycle`): a continuous unicycle command inside the
//!      same body's limits, 0 <= v <= 0.15 m/s and |w| <= 1.5 rad/s (Table I's fastest speed and
//!      sharpest turn), stopping included ([`unicycle_command`]).
//!
//! ORCA is collision-free by construction only for holonomic agents that execute its velocity. A
//! robot on the five actions drives one of five arcs, always forward at 0.12-0.15 m/s, turning at
//! most 0.375 rad per step: ORCA's velocity is tracked with an error of up to a turning circle
//! (0.08 m radius). The agents' radius therefore carries `tracking_margin` on top of half the
//! collision distance between two bodies (the enlargement of non-holonomic ORCA, Alonso-Mora et
//! al. 2010). The unicycle can stop and turn in place, so it tracks a velocity it is facing
//! exactly and one it is not by slowing down while it turns; it has a smaller margin and, since
//! robots that can stop can wait face to face for good, keeps right ([`OrcaParams::of`]).
//!
//! Deterministic: robots in id order, neighbours in the robot index's order, walls in map order.
//! (`dodgy_2d` draws a random direction only when two agents stand exactly on one point.)

use crate::body::{self, Pose, CONTROL_PERIOD, ROBOT_RADIUS};
use crate::geometry::{point_segment_dist2, v2, Segment, Vec2};
use crate::goal_field::{GoalField, Passable};
use crate::map::Map;
use crate::world::World;
use dodgy_2d::{Agent, AvoidanceOptions, Obstacle, Vec2 as OVec2};
use std::borrow::Cow;
use std::collections::HashMap;

/// ORCA's parameters (RVO2's names).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrcaParams {
    /// Added to each agent's radius (half the robot-robot collision distance) and to the wall
    /// margin (the collision distance), m: the tracking error of the five arcs.
    pub tracking_margin: f32,
    /// tau: how far ahead collisions with other robots count, s.
    pub time_horizon: f32,
    /// tau_obst: the same for walls, s.
    pub obstacle_time_horizon: f32,
    /// Robots within this distance are ORCA neighbours, m.
    pub neighbour_range: f32,
    /// Preferred speed falls linearly to 0 within this distance of the goal, m.
    pub slow_radius: f32,
    /// Passability grid of the path: cell side, m.
    pub path_cell: f32,
    /// How far along the path the preferred velocity looks, m.
    pub path_lookahead: f32,
    /// The preferred velocity is turned this far to the right (clockwise, rad) before ORCA:
    /// every robot keeps a little to the right, so that robots meeting head-on pass one
    /// another on the same side instead of stopping face to face; 0: none.
    pub right_bias: f32,
}

impl OrcaParams {
    /// The parameters of a tracking ([`Default`] for the five actions). The unicycle, which
    /// can stop, has a smaller margin (0.06 m) and keeps right by 0.3 rad: measured on the crowd
    /// scenes (docs/sim.md, "ORCA baseline"); without the bias four robots crossing a circle stop
    /// at its centre for good, and with the five actions' margin the robots hold each other off
    /// so far that half the 16-robot doorway's attempts run out waiting. The five actions never
    /// stop: they keep the defaults, no bias.
    pub fn of(tracking: Tracking) -> OrcaParams {
        match tracking {
            Tracking::NearestAction => OrcaParams::default(),
            Tracking::Unicycle => OrcaParams {
                tracking_margin: 0.06,
                right_bias: 0.3,
                ..OrcaParams::default()
            },
        }
    }
}

impl Default for OrcaParams {
    fn default() -> Self {
        OrcaParams {
            tracking_margin: 0.08,
            time_horizon: 3.0,
            obstacle_time_horizon: 1.0,
            neighbour_range: 2.5,
            slow_radius: 0.3,
            path_cell: 0.1,
            path_lookahead: 1.5,
            right_bias: 0.0,
        }
    }
}

/// The action whose mean velocity over one control period from `pose` is nearest to `v`
/// (ties: the lower index).
pub fn nearest_action(pose: Pose, v: Vec2) -> u8 {
    let mut best = (f32::INFINITY, 2u8);
    for (a, &(lin, ang)) in body::ACTIONS.iter().enumerate() {
        let end = body::integrate(pose, lin, ang, CONTROL_PERIOD);
        let u = v2(end.x - pose.x, end.y - pose.y) * (1.0 / CONTROL_PERIOD);
        let d = (u - v).len2();
        if d < best.0 {
            best = (d, a as u8);
        }
    }
    best.1
}

/// How a robot executes ORCA's velocity (module doc, step 3).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Tracking {
    /// The nearest of the five Table I actions: the body the learned policy drives.
    NearestAction,
    /// A continuous unicycle command within the same speed and turn-rate limits.
    Unicycle,
}

/// What one robot executes for one step of ORCA.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct OrcaCommand {
    /// The Table I action nearest to ORCA's velocity: what the robot reports and what a
    /// transition would record.
    pub action: u8,
    /// Linear (m/s) and angular (rad/s) velocity the body drives: `action`'s with
    /// [`Tracking::NearestAction`], the unicycle command with [`Tracking::Unicycle`].
    pub v: f32,
    pub w: f32,
}

impl Default for OrcaCommand {
    /// Straight on (what an unknown action drives).
    fn default() -> Self {
        let (v, w) = body::action_velocity(shared::actions::STRAIGHT);
        OrcaCommand {
            action: shared::actions::STRAIGHT,
            v,
            w,
        }
    }
}

/// The unicycle command that tracks the world velocity `u` from `pose`: turn toward `u`'s
/// direction as far as the turn rate allows in one control period, and drive the part of `u`
/// along the heading the robot has on average over that period (none when that heading is more
/// than 90 degrees off), within the body's limits. Facing `u`: `(|u|, 0)`; `u` = 0: stop.
pub fn unicycle_command(pose: Pose, u: Vec2) -> (f32, f32) {
    let speed = u.len();
    if !(speed.is_finite() && pose.yaw.is_finite()) || speed < 1e-6 {
        return (0.0, 0.0);
    }
    let wmax = body::max_turn_rate();
    let err = crate::geometry::wrap_angle(u.y.atan2(u.x) - pose.yaw);
    let w = (err / CONTROL_PERIOD).clamp(-wmax, wmax);
    // The heading error left on average over the step, turning at w.
    let mean_err = err - 0.5 * w * CONTROL_PERIOD;
    let v = (speed * mean_err.cos()).clamp(0.0, body::max_speed());
    (v, w)
}

/// ORCA for every robot of one world.
pub struct Orca {
    params: OrcaParams,
    tracking: Tracking,
    walls: Vec<Segment>,
    obstacles: Vec<Obstacle>,
    passable: Passable,
    /// Distance fields by goal (bit patterns of x, y), built on first use.
    fields: HashMap<(u32, u32), GoalField>,
    /// Each robot's position and episode at the last call (for its velocity).
    last: Vec<Option<(Vec2, u32)>>,
}

fn ov(p: Vec2) -> OVec2 {
    OVec2::new(p.x, p.y)
}

impl Orca {
    pub fn new(map: &Map, world: &World, params: OrcaParams, tracking: Tracking) -> Orca {
        let clearance = world.config().collision_distance + params.tracking_margin;
        Orca {
            params,
            tracking,
            walls: map.walls.clone(),
            obstacles: map
                .walls
                .iter()
                .map(|s| Obstacle::Open {
                    vertices: vec![ov(s.a), ov(s.b)],
                })
                .collect(),
            passable: Passable::new(world.walls(), map.bounds, params.path_cell, clearance),
            fields: HashMap::new(),
            last: vec![None; world.robots().len()],
        }
    }

    /// Writes ORCA's command for every robot of `world` into `out` (as many as both hold).
    pub fn commands(&mut self, world: &World, out: &mut [OrcaCommand]) {
        let p = self.params;
        let robots = world.robots();
        let dist = world.config().collision_distance;
        let vmax = body::max_speed();
        // Velocities from the last step's motion (0 after a reset or on the first call).
        let agents: Vec<Agent> = robots
            .iter()
            .enumerate()
            .map(|(i, r)| {
                let pos = v2(r.pose.x, r.pose.y);
                let vel = match self.last.get(i).copied().flatten() {
                    Some((q, ep)) if ep == r.episode => (pos - q) * (1.0 / CONTROL_PERIOD),
                    _ => v2(0.0, 0.0),
                };
                Agent {
                    position: ov(pos),
                    velocity: ov(vel),
                    radius: 0.5 * (dist + ROBOT_RADIUS) + p.tracking_margin,
                    avoidance_responsibility: 1.0,
                }
            })
            .collect();
        let opts = AvoidanceOptions {
            obstacle_margin: dist + p.tracking_margin,
            time_horizon: p.time_horizon,
            obstacle_time_horizon: p.obstacle_time_horizon,
        };
        let wall_reach = p.obstacle_time_horizon * vmax + opts.obstacle_margin + 0.5;
        let mut neighbours: Vec<Cow<Agent>> = Vec::new();
        let mut near_walls: Vec<Cow<Obstacle>> = Vec::new();
        for (i, (r, me)) in robots.iter().zip(&agents).enumerate().take(out.len()) {
            let pos = v2(r.pose.x, r.pose.y);
            neighbours.clear();
            world
                .index()
                .for_each_within(pos, p.neighbour_range, |k, _| {
                    if k != i {
                        if let Some(a) = agents.get(k) {
                            neighbours.push(Cow::Borrowed(a));
                        }
                    }
                });
            near_walls.clear();
            for (s, o) in self.walls.iter().zip(&self.obstacles) {
                if point_segment_dist2(pos, s) <= wall_reach * wall_reach {
                    near_walls.push(Cow::Borrowed(o));
                }
            }
            let preferred = rotate(
                preferred(&p, &self.passable, &mut self.fields, pos, r.goal, vmax),
                -p.right_bias,
            );
            let v = me.compute_avoiding_velocity(
                &neighbours,
                &near_walls,
                ov(preferred),
                vmax,
                CONTROL_PERIOD,
                &opts,
            );
            let v = v2(v.x, v.y);
            let action = nearest_action(r.pose, v);
            let (lin, ang) = match self.tracking {
                Tracking::NearestAction => body::action_velocity(action),
                Tracking::Unicycle => unicycle_command(r.pose, v),
            };
            out[i] = OrcaCommand {
                action,
                v: lin,
                w: ang,
            };
        }
        self.last = robots
            .iter()
            .map(|r| Some((v2(r.pose.x, r.pose.y), r.episode)))
            .collect();
    }
}

/// `v` turned by `angle` (rad, counter-clockwise).
fn rotate(v: Vec2, angle: f32) -> Vec2 {
    if angle == 0.0 {
        return v;
    }
    let (s, c) = angle.sin_cos();
    v2(c * v.x - s * v.y, s * v.x + c * v.y)
}

/// `vmax` along the path from `pos` to `goal`, slowing near the goal.
fn preferred(
    p: &OrcaParams,
    passable: &Passable,
    fields: &mut HashMap<(u32, u32), GoalField>,
    pos: Vec2,
    goal: Vec2,
    vmax: f32,
) -> Vec2 {
    let d = pos.dist(goal);
    if d < 1e-6 {
        return v2(0.0, 0.0);
    }
    let field = fields
        .entry((goal.x.to_bits(), goal.y.to_bits()))
        .or_insert_with(|| GoalField::new(passable, goal));
    let dir = field
        .direction(passable, pos, p.path_lookahead)
        .unwrap_or((goal - pos) * (1.0 / d));
    dir * (vmax * (d / p.slow_radius).min(1.0))
}

#[cfg(test)]
mod tests {
    use super::*;
    use core::f32::consts::PI;

    #[test]
    fn nearest_action_follows_the_velocity_direction() {
        let p = Pose::new(0.0, 0.0, 0.0);
        assert_eq!(nearest_action(p, v2(0.15, 0.0)), 2);
        assert_eq!(nearest_action(p, v2(0.0, 0.15)), 0);
        assert_eq!(nearest_action(p, v2(0.0, -0.15)), 4);
        assert_eq!(nearest_action(p, v2(0.12, 0.011)), 1);
        // Stop: the shortest displacement, the sharpest turn (a 0.08 m circle), left on a tie.
        assert_eq!(nearest_action(p, v2(0.0, 0.0)), 0);
        let q = Pose::new(1.0, 1.0, PI / 2.0);
        assert_eq!(nearest_action(q, v2(0.0, 0.15)), 2);
    }

    #[test]
    fn the_right_bias_turns_the_preferred_velocity_clockwise() {
        let v = rotate(
            v2(0.15, 0.0),
            -OrcaParams::of(Tracking::Unicycle).right_bias,
        );
        assert!((v.len() - 0.15).abs() < 1e-6 && v.y < 0.0, "{v:?}");
        assert!((v.y.atan2(v.x) + 0.3).abs() < 1e-6, "{v:?}");
        assert_eq!(rotate(v2(0.1, 0.2), 0.0), v2(0.1, 0.2));
        assert_eq!(
            OrcaParams::of(Tracking::NearestAction),
            OrcaParams::default()
        );
    }

    #[test]
    fn unicycle_command_turns_toward_the_velocity_and_slows_while_off_heading() {
        let p = Pose::new(0.0, 0.0, 0.0);
        // Facing it: the velocity as it is, capped at the fastest speed.
        assert_eq!(unicycle_command(p, v2(0.1, 0.0)), (0.1, 0.0));
        assert_eq!(unicycle_command(p, v2(0.3, 0.0)), (0.15, 0.0));
        // Standing still: stop.
        assert_eq!(unicycle_command(p, v2(0.0, 0.0)), (0.0, 0.0));
        // 0.2 rad to the left: turned in one period (0.8 rad/s), driven at cos(0.1) of the speed.
        let (v, w) = unicycle_command(p, v2(0.1 * 0.2f32.cos(), 0.1 * 0.2f32.sin()));
        assert!((w - 0.8).abs() < 1e-5, "{w}");
        assert!((v - 0.1 * 0.1f32.cos()).abs() < 1e-5, "{v}");
        // Straight to the left: the sharpest turn; 90 - 18.75 degrees off on average, so slow.
        let (v, w) = unicycle_command(p, v2(0.0, 0.15));
        assert_eq!(w, 1.5);
        assert!((v - 0.15 * (PI / 2.0 - 0.1875).cos()).abs() < 1e-5, "{v}");
        // Behind it, to the right: turn right in place.
        assert_eq!(unicycle_command(p, v2(-0.15, -0.01)), (0.0, -1.5));
        // Not a number: stop.
        assert_eq!(unicycle_command(p, v2(f32::NAN, 0.0)), (0.0, 0.0));
    }
}
