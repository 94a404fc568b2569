//! The world without brains: bodies on a map, moved by given actions, with
//! collisions, goals, episodes and lidar. [`crate::Sim`] puts agent-core in
//! front of it; the physics-only benchmark drives it directly.
//!
//! One step (all robots together):
//! 1. every robot executes its action for 0.25 s (exact arc);
//! 2. collision test against walls and other bodies (after all moved);
//! 3. goal test (a colliding robot does not score); a reached goal is replaced;
//! 4. episode end (collision, or the step limit: `episode_steps` actions, or with
//!    `attempt_limit = path` a limit scaled with the path to the goal) resets per [`ResetRule`];
//! 5. lidar scan of every robot at its new pose.

use crate::body::{self, Pose, CONTROL_PERIOD};
use crate::collision::{contact, Contact};
use crate::config::SimConfig;
use crate::episode::{AttemptLimit, Attempts, GoalPicker, LimitFrom, ResetRule};
use crate::free_space::FreeSpace;
use crate::geometry::{v2, Vec2};
use crate::lidar::{self, StaticScene};
use crate::map::Map;
use crate::ray_candidates::{Prepared, RayCandidates, CAND_CELL};
use crate::rng::Rng;
use crate::spatial_index::{RobotIndex, ROBOT_CELL};
use crate::wall_index::{WallIndex, WALL_CELL};
use shared::N_BEAMS;

/// Why the world cannot be built.
#[derive(Debug, thiserror::Error)]
pub enum WorldError {
    #[error("sim config: {0}")]
    Config(String),
    #[error("map '{map}': cannot place robot {robot} of {n}: no free pose {clear} m from walls and {sep} m from other robots")]
    NoRoom {
        map: String,
        robot: usize,
        n: usize,
        clear: f32,
        sep: f32,
    },
    #[error("map '{0}': no start set called '{1}' (it has: {2})")]
    NoStartSet(String, String, String),
    #[error("at least one robot is needed")]
    NoRobots,
}

/// RNG stream kinds (see [`Rng::stream`]).
pub mod stream {
    pub const SPAWN: u64 = 1;
    pub const GOALS: u64 = 2;
    pub const LIDAR: u64 = 3;
    pub const RADIO: u64 = 4;
    pub const AGENT: u64 = 5;
    /// Seeds of generated worlds after the first (`Sim::set_worlds`).
    pub const WORLD: u64 = 6;
}

/// What happened to a robot in a step (for tests, metrics and the CLI).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum EventKind {
    Goal,
    Collision,
    Timeout,
}

#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Event {
    pub robot: u16,
    /// World step in which it happened (1 = the first step).
    pub step: u64,
    pub kind: EventKind,
    /// Where the robot was when it happened (before a reset moved it), world frame.
    pub pos: (f32, f32),
    /// For a collision: what the robot touched (wall, robot or both); `None` otherwise.
    pub contact: Option<Contact>,
}

/// A robot's body and episode state (what the world knows; the agent sees only [`Sensed`]).
#[derive(Debug, Clone)]
pub struct Robot {
    pub pose: Pose,
    /// Where it starts each episode (if free).
    pub home: Pose,
    pub region: Option<u32>,
    pub goal: Vec2,
    picker: GoalPicker,
    goal_rng: Rng,
    lidar_rng: Rng,
    /// Actions executed in the current episode (or attempt, with `limit_from = attempt`).
    pub ep_steps: u32,
    /// Steps the current episode or attempt may take before it times out (`episode_steps`, or
    /// scaled with the path to the goal: [`AttemptLimit`]).
    pub limit: u32,
    /// Robot-local control step (monotonic over episodes).
    pub local_step: u32,
    pub episode: u32,
    pub ranges: [f32; N_BEAMS],
    pub collided: bool,
    pub goal_reached: bool,
    pub episode_start: bool,
    /// Its one attempt has ended and it has left the world (`sim.attempts = once`): it stands
    /// still at its parking spot far outside the map and takes part in nothing.
    pub left: bool,
}

/// Everything a robot can sense this step (the fields of agent-core's SensorFrame).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sensed {
    pub step: u32,
    pub pose: shared::Pose2,
    pub ranges: [f32; N_BEAMS],
    pub goal: (f32, f32),
    pub collided: bool,
    pub goal_reached: bool,
    pub episode_start: bool,
}

pub struct World {
    cfg: SimConfig,
    name: String,
    scene: StaticScene,
    prep: Box<Prepared>,
    free: FreeSpace,
    index: RobotIndex,
    robots: Vec<Robot>,
    allowed: Vec<u32>,
    spawn_rng: Rng,
    offsets: [(f32, f32); N_BEAMS],
    terminal: Vec<bool>,
    /// Where robot 0 parks when it leaves the world (`sim.attempts = once`; [`World::leave`]).
    park: Vec2,
    t: u64,
}

impl World {
    pub fn new(map: &Map, cfg: &SimConfig, n: usize, seed: u64) -> Result<World, WorldError> {
        cfg.validate().map_err(WorldError::Config)?;
        if n == 0 {
            return Err(WorldError::NoRobots);
        }
        let walls = WallIndex::new(&map.walls, map.bounds, WALL_CELL);
        let candidates = RayCandidates::new(&map.walls, map.bounds, cfg.lidar.range, CAND_CELL);
        let free = FreeSpace::new(map, &walls, cfg.collision_distance, cfg.spawn_clearance);
        let set = if map.start_sets.is_empty() {
            None
        } else if cfg.start_set.is_empty() {
            Some(&map.start_sets[0])
        } else {
            Some(map.start_set(&cfg.start_set).ok_or_else(|| {
                WorldError::NoStartSet(
                    map.name.clone(),
                    cfg.start_set.clone(),
                    map.start_sets
                        .iter()
                        .map(|s| s.name.as_str())
                        .collect::<Vec<_>>()
                        .join(", "),
                )
            })?)
        };
        let starts: Vec<Pose> = set.map(|s| s.poses.clone()).unwrap_or_default();
        // Per-robot goals of the start set (crowd scenarios), robot i's at index i.
        let own_goals: &[Vec2] = set.map(|s| s.goals.as_slice()).unwrap_or_default();
        // Regions robots may be placed in: those holding a start or goal, else the
        // largest region that is not inside a solid.
        let mut allowed: Vec<u32> = starts
            .iter()
            .map(|p| v2(p.x, p.y))
            .chain(map.goals.iter().copied())
            .filter_map(|p| free.region(p))
            .collect();
        allowed.sort_unstable();
        allowed.dedup();
        if allowed.is_empty() {
            allowed = free
                .regions_by_size()
                .into_iter()
                .filter(|&r| {
                    free.sample(&mut Rng::new(0), &[r])
                        .is_some_and(|p| !map.is_solid(p))
                })
                .take(1)
                .collect();
        }
        let mut w = World {
            cfg: cfg.clone(),
            name: map.name.clone(),
            scene: StaticScene { walls, candidates },
            prep: Box::default(),
            free,
            index: RobotIndex::new(map.bounds, ROBOT_CELL),
            robots: Vec::with_capacity(n),
            allowed,
            spawn_rng: Rng::stream(seed, stream::SPAWN, 0),
            offsets: lidar::beam_offsets(),
            terminal: vec![false; n],
            park: Vec2::default(),
            t: 0,
        };
        let gap = w.park_gap();
        w.park = map.bounds.1 + v2(gap, gap);
        for i in 0..n {
            let home = match starts.get(i) {
                Some(p) => *p,
                None => w.sample_pose(None, i).ok_or(WorldError::NoRoom {
                    map: w.name.clone(),
                    robot: i,
                    n,
                    clear: cfg.spawn_clearance,
                    sep: cfg.spawn_separation,
                })?,
            };
            let region = w.free.region(v2(home.x, home.y));
            let mine = |g: &Vec2| region.is_none() || w.free.region(*g) == region;
            let (list, first) = match own_goals.get(i) {
                // Its own goal first, then back to its start, and so on.
                Some(g) => (vec![*g, v2(home.x, home.y)], Some(*g)),
                None => (
                    map.goals.iter().copied().filter(mine).collect(),
                    map.first_goals.iter().copied().find(mine),
                ),
            };
            let mut r = Robot {
                pose: home,
                home,
                region,
                goal: v2(home.x, home.y),
                picker: GoalPicker::new(list, first),
                goal_rng: Rng::stream(seed, stream::GOALS, i as u64),
                lidar_rng: Rng::stream(seed, stream::LIDAR, i as u64),
                ep_steps: 0,
                limit: cfg.episode_steps,
                local_step: 0,
                episode: 0,
                ranges: [cfg.lidar.range; N_BEAMS],
                collided: false,
                goal_reached: false,
                episode_start: true,
                left: false,
            };
            r.goal = draw_goal(&w.free, &w.allowed, cfg.goal_radius, &mut r);
            r.limit = step_limit(&w.cfg, &w.free, &r);
            w.robots.push(r);
        }
        w.reindex();
        w.scan_all();
        Ok(w)
    }

    /// A free pose in `region` (or the allowed regions), clear of robots `0..upto`
    /// and of robot positions already placed.
    fn sample_pose(&mut self, region: Option<u32>, skip: usize) -> Option<Pose> {
        let own = region.map(|x| [x]);
        let regions: &[u32] = match &own {
            Some(x) => x,
            None => &self.allowed,
        };
        let sep2 = self.cfg.spawn_separation * self.cfg.spawn_separation;
        for _ in 0..2000 {
            let p = self.free.sample(&mut self.spawn_rng, regions)?;
            let clear = self
                .robots
                .iter()
                .enumerate()
                .all(|(k, r)| k == skip || (v2(r.pose.x, r.pose.y) - p).len2() >= sep2);
            let yaw = self
                .spawn_rng
                .range_f32(-std::f32::consts::PI, std::f32::consts::PI);
            if clear {
                return Some(Pose::new(p.x, p.y, yaw));
            }
        }
        None
    }

    fn reindex(&mut self) {
        self.index
            .rebuild(self.robots.iter().map(|r| v2(r.pose.x, r.pose.y)));
    }

    fn scan_all(&mut self) {
        for (i, r) in self.robots.iter_mut().enumerate() {
            lidar::scan(
                r.pose,
                i,
                &self.scene,
                &mut self.prep,
                &self.index,
                &self.offsets,
                &self.cfg.lidar,
                &mut r.lidar_rng,
                &mut r.ranges,
            );
        }
    }

    fn reset(&mut self, i: usize) {
        let home = self.robots[i].home;
        let sep2 = self.cfg.spawn_separation * self.cfg.spawn_separation;
        let home_free =
            self.robots.iter().enumerate().all(|(k, r)| {
                k == i || (v2(r.pose.x, r.pose.y) - v2(home.x, home.y)).len2() >= sep2
            });
        let region = self.robots[i].region;
        let pose = if home_free {
            home
        } else {
            // Someone stands on the start: a sampled free pose (else the start anyway).
            self.sample_pose(region, i).unwrap_or(home)
        };
        let r = &mut self.robots[i];
        r.pose = pose;
        r.ep_steps = 0;
        r.episode += 1;
        r.episode_start = true;
        if self.cfg.new_goal_on_reset {
            r.goal = draw_goal(&self.free, &self.allowed, self.cfg.goal_radius, r);
        }
        r.limit = step_limit(&self.cfg, &self.free, r);
    }

    /// Advances every robot by one control period; `actions[i]` is robot i's
    /// action (missing or invalid: drive straight). Appends what happened to `events`.
    pub fn step(&mut self, actions: &[u8], events: &mut Vec<Event>) {
        self.advance(
            |i| body::action_velocity(actions.get(i).copied().unwrap_or(shared::actions::STRAIGHT)),
            events,
        );
    }

    /// As [`World::step`] for bodies driven by continuous unicycle commands: `velocity(i)` is
    /// robot i's (v m/s, w rad/s), held to the body's limits (0 <= v <= the fastest action's
    /// speed, |w| <= the sharpest turn: a body that cannot reverse); `None` or not a number:
    /// drive straight, as an unknown action does.
    pub fn step_velocities(
        &mut self,
        velocity: impl Fn(usize) -> Option<(f32, f32)>,
        events: &mut Vec<Event>,
    ) {
        let (vmax, wmax) = (body::max_speed(), body::max_turn_rate());
        self.advance(
            |i| match velocity(i) {
                Some((v, w)) if v.is_finite() && w.is_finite() => {
                    (v.clamp(0.0, vmax), w.clamp(-wmax, wmax))
                }
                _ => body::action_velocity(shared::actions::STRAIGHT),
            },
            events,
        );
    }

    fn advance(&mut self, velocity: impl Fn(usize) -> (f32, f32), events: &mut Vec<Event>) {
        self.t += 1;
        for (i, r) in self.robots.iter_mut().enumerate() {
            r.collided = false;
            r.goal_reached = false;
            r.episode_start = false;
            if r.left {
                continue;
            }
            let (v, w) = velocity(i);
            r.pose = body::integrate(r.pose, v, w, CONTROL_PERIOD);
            r.ep_steps += 1;
            r.local_step = r.local_step.wrapping_add(1);
        }
        self.reindex();
        let mut any_end = false;
        let once = self.cfg.attempts == Attempts::Once;
        for i in 0..self.robots.len() {
            self.terminal[i] = false;
            if self.robots[i].left {
                continue;
            }
            let p = v2(self.robots[i].pose.x, self.robots[i].pose.y);
            let touched = contact(
                p,
                i,
                self.cfg.collision_distance,
                &self.scene.walls,
                &self.index,
            );
            let hit = touched.is_some();
            let ev = |kind| Event {
                robot: i as u16,
                step: self.t,
                kind,
                pos: (p.x, p.y),
                contact: if kind == EventKind::Collision {
                    touched
                } else {
                    None
                },
            };
            let mut end = false;
            if hit {
                self.robots[i].collided = true;
                events.push(ev(EventKind::Collision));
                end = true;
            } else if p.dist(self.robots[i].goal) < self.cfg.goal_radius {
                let r = &mut self.robots[i];
                r.goal_reached = true;
                if once {
                    // Its one attempt is over: it leaves below, with the goal it reached.
                    end = true;
                } else {
                    r.goal = draw_goal(&self.free, &self.allowed, self.cfg.goal_radius, r);
                    if self.cfg.limit_from == LimitFrom::Attempt {
                        r.ep_steps = 0;
                        r.limit = step_limit(&self.cfg, &self.free, r);
                    }
                }
                events.push(ev(EventKind::Goal));
            }
            if !end && self.robots[i].ep_steps >= self.robots[i].limit {
                events.push(ev(EventKind::Timeout));
                end = true;
            }
            self.terminal[i] = end;
            any_end |= end;
        }
        if any_end {
            let team = self.cfg.reset == ResetRule::Team && !once;
            for i in 0..self.robots.len() {
                if once && self.terminal[i] {
                    self.leave(i);
                } else if team || self.terminal[i] {
                    self.reset(i);
                }
            }
            self.reindex();
        }
        self.scan_all();
    }

    /// Robot i leaves the world (`sim.attempts = once`): it parks far outside the map, where no
    /// robot, beam or radio frame of the map reaches it, and stands still there.
    fn leave(&mut self, i: usize) {
        let x = self.park.x + self.park_gap() * i as f32;
        let r = &mut self.robots[i];
        r.left = true;
        r.pose = Pose::new(x, self.park.y, 0.0);
    }

    /// Parked robots stand this far beyond the map's corner and from one another: beyond every
    /// lidar and radio range.
    fn park_gap(&self) -> f32 {
        self.cfg.lidar.range + self.cfg.radio.range + 1.0
    }

    /// Whether every robot has left the world (`sim.attempts = once`: every attempt has ended).
    pub fn all_left(&self) -> bool {
        self.robots.iter().all(|r| r.left)
    }

    /// Moves every robot into `map` (a world change, see `generate::schedule`): the world is
    /// built anew there (starts, goals and RNG streams from `seed`), and every robot starts a new
    /// episode at its start of the new map. The step count and the robots' local steps and
    /// episode numbers go on, so frames and transitions keep counting up.
    pub fn change_map(&mut self, map: &Map, seed: u64) -> Result<(), WorldError> {
        let mut w = World::new(map, &self.cfg, self.robots.len(), seed)?;
        w.t = self.t;
        for (new, old) in w.robots.iter_mut().zip(&self.robots) {
            new.local_step = old.local_step;
            new.episode = old.episode.wrapping_add(1);
        }
        *self = w;
        Ok(())
    }

    /// Sets the clock of a world that has not stepped yet to `t` (a robot host that joins a
    /// running run at the trainer's step `t`, docs/sim.md, "Several robot hosts"): the world
    /// time and every robot's local step become `t` (the local step modulo 2^32, as it wraps), so
    /// its frames and transitions carry the run's step numbers. Nothing else changes: the robots
    /// stand at their starts, in their first episode.
    pub fn start_at(&mut self, t: u64) {
        self.t = t;
        let local = (t & u64::from(u32::MAX)) as u32;
        for r in &mut self.robots {
            r.local_step = local;
        }
    }

    pub fn robots(&self) -> &[Robot] {
        &self.robots
    }

    pub fn index(&self) -> &RobotIndex {
        &self.index
    }

    pub fn walls(&self) -> &WallIndex {
        &self.scene.walls
    }

    pub fn config(&self) -> &SimConfig {
        &self.cfg
    }

    /// World steps done.
    pub fn time(&self) -> u64 {
        self.t
    }

    /// What robot `i` senses now.
    pub fn sensed(&self, i: usize) -> Sensed {
        let r = &self.robots[i];
        Sensed {
            step: r.local_step,
            pose: r.pose.to_shared(),
            ranges: r.ranges,
            goal: (r.goal.x, r.goal.y),
            collided: r.collided,
            goal_reached: r.goal_reached,
            episode_start: r.episode_start,
        }
    }

    /// FNV-1a over every robot's pose, goal and ranges (bit patterns): equal
    /// hashes mean equal worlds.
    pub fn state_hash(&self) -> u64 {
        let mut h = 0xcbf2_9ce4_8422_2325u64;
        let mut eat = |x: u32| {
            for b in x.to_le_bytes() {
                h ^= b as u64;
                h = h.wrapping_mul(0x0000_0100_0000_01b3);
            }
        };
        for r in &self.robots {
            for v in [r.pose.x, r.pose.y, r.pose.yaw, r.goal.x, r.goal.y] {
                eat(v.to_bits());
            }
            for v in r.ranges {
                eat(v.to_bits());
            }
            eat(r.episode);
        }
        h
    }
}

/// The step limit of the robot's attempt from where it stands to its goal (`sim.attempt_limit`;
/// episodes, `limit_from = episode`, keep `episode_steps`).
fn step_limit(cfg: &SimConfig, free: &FreeSpace, r: &Robot) -> u32 {
    if cfg.attempt_limit == AttemptLimit::Fixed || cfg.limit_from != LimitFrom::Attempt {
        return cfg.episode_steps;
    }
    let path = free.path_length(v2(r.pose.x, r.pose.y), r.goal);
    cfg.attempt_limit
        .steps(cfg.episode_steps, path.map(|l| l * cfg.attempt_slack))
}

/// The robot's next goal: from its list, or (no list) a roomy point of its region
/// that is not where it stands.
fn draw_goal(free: &FreeSpace, allowed: &[u32], goal_radius: f32, r: &mut Robot) -> Vec2 {
    if let Some(g) = r.picker.next(&mut r.goal_rng) {
        return g;
    }
    let own = r.region.map(|x| [x]);
    let regions: &[u32] = match &own {
        Some(x) => x,
        None => allowed,
    };
    let here = v2(r.pose.x, r.pose.y);
    let mut g = here;
    for _ in 0..20 {
        match free.sample(&mut r.goal_rng, regions) {
            Some(p) => {
                g = p;
                if p.dist(here) > 2.0 * goal_radius {
                    break;
                }
            }
            None => break,
        }
    }
    g
}

/// The fixed action pattern of the physics benchmark and tests: mostly straight
/// with turns both ways, offset per robot.
pub fn pattern_action(t: u64, robot: usize) -> u8 {
    const P: [u8; 12] = [2, 2, 2, 1, 2, 2, 3, 2, 0, 2, 4, 2];
    P[((t + 5 * robot as u64) % P.len() as u64) as usize]
}
