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
//! 3. action: the one of the robot's five (v, w) actions whose mean velocity over the control
//!    period (the exact arc's displacement / 0.25 s) is nearest to ORCA's ([`nearest_action`]).
//!
//! ORCA is collision-free by construction only for holonomic agents that execute its velocity. A
//! robot here drives one of five arcs, always forward at 0.12-0.15 m/s, turning at most 0.375 rad
//! per step: ORCA's velocity is tracked with an error of up to a turning circle (0.08 m radius).
//! The agents' radius therefore carries `tracking_margin` on top of half the collision distance
//! between two bodies (the enlargement of non-holonomic ORCA, Alonso-Mora et al. 2010).
//! There is no continuous command: the body executes only the five actions (`body::ACTIONS`).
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
        }
    }
}

/// The fastest action's speed, m/s (`body::ACTIONS`, action 2).
pub fn max_speed() -> f32 {
    body::ACTIONS.iter().map(|a| a.0).fold(0.0, f32::max)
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

/// ORCA for every robot of one world.
pub struct Orca {
    params: OrcaParams,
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
    pub fn new(map: &Map, world: &World, params: OrcaParams) -> Orca {
        let clearance = world.config().collision_distance + params.tracking_margin;
        Orca {
            params,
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

    /// Writes ORCA's action for every robot of `world` into `out` (as many as both hold).
    pub fn actions(&mut self, world: &World, out: &mut [u8]) {
        let p = self.params;
        let robots = world.robots();
        let dist = world.config().collision_distance;
        let vmax = max_speed();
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
            let preferred = preferred(&p, &self.passable, &mut self.fields, pos, r.goal, vmax);
            let v = me.compute_avoiding_velocity(
                &neighbours,
                &near_walls,
                ov(preferred),
                vmax,
                CONTROL_PERIOD,
                &opts,
            );
            out[i] = nearest_action(r.pose, v2(v.x, v.y));
        }
        self.last = robots
            .iter()
            .map(|r| Some((v2(r.pose.x, r.pose.y), r.episode)))
            .collect();
    }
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
}
