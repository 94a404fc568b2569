//! A small host-side world for recording traces when no simulator is at hand
//! (feature `std`): a walled rectangle with one box obstacle, disc robots with
//! unicycle kinematics under agent-core's action table, 24-beam lidar by ray
//! casting, the radio (every robot hears every other robot's forecast of the
//! previous step) and the cloud's policy frames. Frame semantics follow
//! sim-host's: a collision during step t gives frame t+1 with `collided` at the
//! collision pose, whose action is not executed, and frame t+2 starts a new
//! episode; `episode_steps` executed actions end an episode the same way
//! (final frame with no flags). It exists to exercise agent-core, not to be
//! a physics reference.
extern crate std;

use crate::format::{flag, TraceHeader, BEAMS};
use crate::host::{policy_frames, random_policy_blob, TraceWriter};
use agent_core::{
    Agent, AgentConfig, ExploreConfig, Outbox, PolicyStorage, SensorFrame, ShieldConfig,
};
use shared::{AuthKey, Pose2};
use std::boxed::Box;
use std::string::String;
use std::vec::Vec;

/// Robot body radius, m (paper Sec. IV-A: TurtleBot3 Burger, 0.105 m).
pub const ROBOT_RADIUS: f32 = 0.105;
/// Lidar maximum range, m (docs/paper-facts.md#lidar: 3.5 m).
pub const MAX_RANGE: f32 = 3.5;
/// Control period, s (docs/paper-facts.md#robot: 0.25 s).
pub const DT: f32 = 0.25;
/// Goal reached distance, m (docs/paper-facts.md#episodes: 0.3 m).
pub const GOAL_RADIUS: f32 = 0.3;

/// A policy the cloud sends: at `step`, version `version`, random weights from `seed`.
#[derive(Debug, Clone, Copy)]
pub struct PolicyDrop {
    pub step: u32,
    pub version: u32,
    pub seed: u64,
}

/// What to record.
#[derive(Debug, Clone)]
pub struct Scenario {
    pub steps: u32,
    pub robot: u16,
    pub run_id: u64,
    pub key: [u8; 32],
    pub seed: u32,
    /// Arena (0,0)-(w,h) in metres.
    pub arena: (f32, f32),
    /// Axis-aligned box obstacle (x0, y0, x1, y1).
    pub obstacle: (f32, f32, f32, f32),
    /// Start pose and goal of each robot (the goal and start swap on arrival).
    pub robots: Vec<(Pose2, (f32, f32))>,
    /// Hidden width of the random actors.
    pub hidden: usize,
    pub policies: Vec<PolicyDrop>,
    /// Most policy chunks delivered per step (the rest follow on later steps).
    pub chunks_per_step: usize,
    /// The robots' configuration (ids, run id and key are set per robot).
    pub config: AgentConfig,
}

impl Scenario {
    /// Three robots crossing in a 3 m x 3 m arena with a box in one corner:
    /// they meet in the middle (collision controller), hit walls now and then
    /// (collisions, resets), and receive two policies (a swap).
    pub fn crossing(steps: u32, hidden: usize) -> Scenario {
        let p = |x: f32, y: f32, yaw: f32| Pose2 { x, y, yaw };
        // The safety shield on, so the figures include its cost; on the small profile it reads
        // the scan alone (`ShieldConfig::map` off: the map patch lookups cost about 4,500 instructions
        // per step, the median of a 1,200-step trace, which the 100,000-instruction budget does
        // not hold; docs/firmware.md), and may rotate in place.
        let config = AgentConfig {
            explore: ExploreConfig {
                eps0: 0.8,
                ..ExploreConfig::DEFAULT
            },
            shield: ShieldConfig {
                on: true,
                map: false,
                ..ShieldConfig::DEFAULT
            },
            ..AgentConfig::default()
        };
        Scenario {
            steps,
            robot: 0,
            run_id: 0x00C0_FFEE,
            key: [0x5A; 32],
            seed: 8,
            arena: (3.0, 3.0),
            obstacle: (2.3, 2.3, 2.7, 2.7),
            robots: std::vec![
                (p(0.5, 1.5, 0.0), (2.5, 1.5)),
                (p(2.5, 1.4, core::f32::consts::PI), (0.5, 1.4)),
                (p(1.5, 0.5, core::f32::consts::FRAC_PI_2), (1.6, 2.2)),
            ],
            hidden,
            policies: std::vec![
                PolicyDrop {
                    step: 3,
                    version: 1,
                    seed: 11
                },
                PolicyDrop {
                    step: steps / 2,
                    version: 2,
                    seed: 22
                },
            ],
            chunks_per_step: 32,
            config,
        }
    }

    /// The crowd: 17 robots evenly on a circle of 2 m radius in a 5 m x 5 m arena, each bound
    /// for the diametrically opposite point, so the recorded robot has 16 neighbours in lidar and
    /// radio range (its table keeps the 8 nearest) and all of them meet in the centre. The
    /// configuration and policy drops are the crossing's.
    pub fn crowd(steps: u32, hidden: usize) -> Scenario {
        const N: usize = 17;
        let (cx, cy, r) = (2.5f32, 2.5f32, 2.0f32);
        let robots = (0..N)
            .map(|i| {
                let a = 2.0 * core::f32::consts::PI * i as f32 / N as f32;
                let (s, c) = a.sin_cos();
                let start = Pose2 {
                    x: cx + r * c,
                    y: cy + r * s,
                    yaw: libm_wrap(a + core::f32::consts::PI),
                };
                (start, (cx - r * c, cy - r * s))
            })
            .collect();
        Scenario {
            arena: (5.0, 5.0),
            // A box in a corner, off every robot's line.
            obstacle: (4.6, 4.6, 4.9, 4.9),
            robots,
            ..Scenario::crossing(steps, hidden)
        }
    }
}

/// Which recorded scenario a trace is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Trace {
    /// [`Scenario::crossing`]: three robots, the figures' usual trace.
    Crossing,
    /// [`Scenario::crowd`]: seventeen robots.
    Crowd,
}

impl Trace {
    pub fn name(self) -> &'static str {
        match self {
            Trace::Crossing => "crossing",
            Trace::Crowd => "crowd",
        }
    }

    /// The scenario of `steps` steps for an actor of `hidden` units.
    pub fn scenario(self, steps: u32, hidden: usize) -> Scenario {
        match self {
            Trace::Crossing => Scenario::crossing(steps, hidden),
            Trace::Crowd => Scenario::crowd(steps, hidden),
        }
    }
}

struct Body {
    pose: Pose2,
    start: Pose2,
    start_goal: (f32, f32),
    goal: (f32, f32),
    other_goal: (f32, f32),
    step: u32,
    executed: u32,
    /// Flags of the next frame.
    next_flags: u8,
    /// The next frame is a terminal one whose action is not executed.
    terminal: bool,
}

fn ray_box(o: (f32, f32), d: (f32, f32), b: (f32, f32, f32, f32)) -> Option<f32> {
    // Slab method; returns the first hit distance >= 0 from outside or inside.
    let (mut t0, mut t1) = (f32::NEG_INFINITY, f32::INFINITY);
    for (oc, dc, lo, hi) in [(o.0, d.0, b.0, b.2), (o.1, d.1, b.1, b.3)] {
        if dc.abs() < 1e-9 {
            if oc < lo || oc > hi {
                return None;
            }
        } else {
            let (a, c) = ((lo - oc) / dc, (hi - oc) / dc);
            t0 = t0.max(a.min(c));
            t1 = t1.min(a.max(c));
        }
    }
    if t1 < t0.max(0.0) {
        None
    } else if t0 >= 0.0 {
        Some(t0)
    } else {
        Some(t1)
    }
}

fn ray_disc(o: (f32, f32), d: (f32, f32), c: (f32, f32), r: f32) -> Option<f32> {
    let (fx, fy) = (o.0 - c.0, o.1 - c.1);
    let b = fx * d.0 + fy * d.1;
    let cc = fx * fx + fy * fy - r * r;
    let disc = b * b - cc;
    if disc < 0.0 {
        return None;
    }
    let t = -b - disc.sqrt();
    (t >= 0.0).then_some(t)
}

struct World<'a> {
    sc: &'a Scenario,
    bodies: Vec<Body>,
}

impl World<'_> {
    fn lidar(&self, i: usize) -> [f32; BEAMS] {
        let p = self.bodies[i].pose;
        let (w, h) = self.sc.arena;
        core::array::from_fn(|k| {
            let a = p.yaw + k as f32 * 15f32.to_radians();
            let d = (a.cos(), a.sin());
            let o = (p.x, p.y);
            let mut r = ray_box(o, d, (0.0, 0.0, w, h)).unwrap_or(MAX_RANGE);
            if let Some(t) = ray_box(o, d, self.sc.obstacle) {
                r = r.min(t);
            }
            for (j, b) in self.bodies.iter().enumerate() {
                if j != i {
                    if let Some(t) = ray_disc(o, d, (b.pose.x, b.pose.y), ROBOT_RADIUS) {
                        r = r.min(t);
                    }
                }
            }
            r.min(MAX_RANGE)
        })
    }

    fn collides(&self, i: usize, p: &Pose2) -> bool {
        let (w, h) = self.sc.arena;
        let o = self.sc.obstacle;
        let r = ROBOT_RADIUS;
        let wall = p.x < r || p.y < r || p.x > w - r || p.y > h - r;
        let bx = p.x.clamp(o.0, o.2) - p.x;
        let by = p.y.clamp(o.1, o.3) - p.y;
        let boxed = bx * bx + by * by < r * r;
        let robot = self.bodies.iter().enumerate().any(|(j, b)| {
            j != i && {
                let (dx, dy) = (b.pose.x - p.x, b.pose.y - p.y);
                dx * dx + dy * dy < 4.0 * r * r
            }
        });
        wall || boxed || robot
    }

    fn frame(&self, i: usize) -> SensorFrame {
        let b = &self.bodies[i];
        SensorFrame {
            step: b.step,
            pose: b.pose,
            ranges: self.lidar(i),
            goal: b.goal,
            collided: b.next_flags & flag::COLLIDED != 0,
            goal_reached: b.next_flags & flag::GOAL_REACHED != 0,
            episode_start: b.next_flags & flag::EPISODE_START != 0,
        }
    }

    /// Applies `action` to robot `i` (or resets it after a terminal frame).
    fn advance(&mut self, i: usize, action: u8) {
        let episode_steps = self.sc.config.world.episode_steps;
        let b = &mut self.bodies[i];
        b.step = b.step.wrapping_add(1);
        if b.terminal {
            b.pose = b.start;
            b.goal = b.start_goal;
            b.other_goal = (b.start.x, b.start.y);
            b.executed = 0;
            b.terminal = false;
            b.next_flags = flag::EPISODE_START;
            return;
        }
        // One action table (Table I and the shield's rotations in place).
        let (v, w) = shared::actions::velocity(action);
        let p = b.pose;
        let yaw = p.yaw + w * DT;
        let (x, y) = if w.abs() < 1e-6 {
            (p.x + v * DT * p.yaw.cos(), p.y + v * DT * p.yaw.sin())
        } else {
            (
                p.x + v / w * (yaw.sin() - p.yaw.sin()),
                p.y - v / w * (yaw.cos() - p.yaw.cos()),
            )
        };
        let yaw = libm_wrap(yaw);
        let new = Pose2 { x, y, yaw };
        let hit = self.collides(i, &new);
        let b = &mut self.bodies[i];
        b.pose = new;
        b.executed += 1;
        b.next_flags = 0;
        if hit {
            b.next_flags = flag::COLLIDED;
            b.terminal = true;
        } else if (x - b.goal.0).hypot(y - b.goal.1) < GOAL_RADIUS {
            core::mem::swap(&mut b.goal, &mut b.other_goal);
            b.next_flags = flag::GOAL_REACHED;
        } else if b.executed >= episode_steps {
            b.terminal = true;
        }
    }
}

fn libm_wrap(a: f32) -> f32 {
    let two_pi = 2.0 * core::f32::consts::PI;
    let mut a = a % two_pi;
    if a > core::f32::consts::PI {
        a -= two_pi;
    } else if a < -core::f32::consts::PI {
        a += two_pi;
    }
    a
}

/// Runs the scenario with every robot's agent-core (`B`, `S` as the replay's
/// profile) and records robot `sc.robot`'s frames and inbox.
pub fn record<const B: usize, const S: usize>(sc: &Scenario) -> Result<Vec<u8>, String> {
    let key = AuthKey::new(sc.key);
    let mut agents: Vec<Box<Agent<Box<PolicyStorage<B>>, B, S>>> = Vec::new();
    let mut bodies = Vec::new();
    for (i, (start, goal)) in sc.robots.iter().enumerate() {
        let cfg = AgentConfig {
            robot_id: i as u16,
            run_id: sc.run_id,
            auth_key: Some(key),
            seed: sc.config.seed.wrapping_add(i as u64),
            ..sc.config
        };
        agents.push(Box::new(Agent::new(cfg, Box::new(PolicyStorage::new()))));
        bodies.push(Body {
            pose: *start,
            start: *start,
            start_goal: *goal,
            goal: *goal,
            other_goal: (start.x, start.y),
            step: 0,
            executed: 0,
            next_flags: flag::EPISODE_START,
            terminal: false,
        });
    }
    let mut world = World { sc, bodies };
    let header = TraceHeader {
        robot: sc.robot,
        n_robots: sc.robots.len() as u16,
        run_id: sc.run_id,
        key: sc.key,
        n_steps: 0,
        seed: sc.seed,
    };
    let mut rec_cfg = *agents[sc.robot as usize].config();
    rec_cfg.auth_key = None;
    let mut w = TraceWriter::new(&header, &rec_cfg)?;
    // Cloud frames waiting to be delivered, in order.
    let mut pending: std::collections::VecDeque<Vec<u8>> = Default::default();
    let mut seq = 1u64;
    let mut radio: Vec<Vec<Vec<u8>>> = std::vec![Vec::new(); sc.robots.len()];
    let mut outbox = Outbox::new();
    for t in 0..sc.steps {
        for p in sc.policies.iter().filter(|p| p.step == t) {
            let blob = random_policy_blob(sc.hidden, p.seed)?;
            let frames = policy_frames(&blob, p.version, shared::ALL_ROBOTS, sc.run_id, &key, seq)?;
            seq += frames.len() as u64;
            pending.extend(frames);
        }
        let n = pending.len().min(sc.chunks_per_step);
        let cloud: Vec<Vec<u8>> = pending.drain(..n).collect();
        let mut new_radio = std::vec![Vec::new(); sc.robots.len()];
        for i in 0..sc.robots.len() {
            let frame = world.frame(i);
            let mut inbox: Vec<&[u8]> = cloud.iter().map(|f| f.as_slice()).collect();
            for (j, fs) in radio.iter().enumerate() {
                if j != i {
                    inbox.extend(fs.iter().map(|f| f.as_slice()));
                }
            }
            if i == sc.robot as usize {
                let r = crate::replay::record_of(&frame);
                w.push(&r, &inbox)?;
            }
            let res = agents[i].step(&frame, &inbox, &mut outbox);
            new_radio[i] = outbox.to_radio.iter().map(|f| f.to_vec()).collect();
            world.advance(i, res.action);
        }
        radio = new_radio;
    }
    Ok(w.finish())
}
