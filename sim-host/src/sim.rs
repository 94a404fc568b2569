//! `Sim`: the world with an agent-core [`Agent`] in every robot
//! (docs/architecture.md, "Sim API").
//!
//! Each step, for every robot in id order: build its [`SensorFrame`] from the
//! world (only what it could sense: odometry, lidar, its goal, bump and goal
//! events), hand it its inbox (the trainer's frames of this step, then the
//! neighbours' pose forecasts the radio delivered), run `Agent::step`, route the
//! outbox (`to_cloud` frames into [`StepOutput::to_cloud`], `to_radio` frames to
//! the radio, delivered to neighbours in range from the next step on); then the
//! world executes all actions at once.
//!
//! A recorder ([`Sim::set_recorder`]) sees every robot's step: robot id, the
//! frame, the inbox, the result and the outbox (the firmware's replay tests feed
//! the same bytes to the Cortex-M4 image).

use crate::config::SimConfig;
use crate::frames::FrameBatch;
use crate::generate::WorldSchedule;
use crate::geometry::v2;
use crate::map::Map;
use crate::orca::{Orca, OrcaCommand, OrcaParams, Tracking};
use crate::radio::Radio;
use crate::rng::Rng;
use crate::world::{stream, Event, World, WorldError};
use agent_core::{Agent, AgentConfig, Driver, Outbox, PolicyStorage, SensorFrame, StepResult};

/// A run key for a sim that talks to no trainer (renders, benchmarks, tests): every frame is
/// authenticated (`docs/wire.md`), the robots' radio included, so robots without a key are
/// mute. 32 bytes from the OS's random source (from the clock and process id where that
/// cannot be read: such a key protects nothing a trainer sends).
pub fn standalone_key() -> shared::AuthKey {
    use std::io::Read;
    let mut k = [0u8; 32];
    let read = std::fs::File::open("/dev/urandom").and_then(|mut f| f.read_exact(&mut k));
    if read.is_err() {
        let t = std::time::SystemTime::now()
            .duration_since(std::time::UNIX_EPOCH)
            .map(|d| d.as_nanos())
            .unwrap_or(0);
        k[..16].copy_from_slice(&t.to_le_bytes());
        k[16..20].copy_from_slice(&std::process::id().to_le_bytes());
    }
    shared::AuthKey::new(k)
}

/// The agent as the host runs it: policy storage on the heap, the paper profile's 64-cell patch,
/// and a coarse global grid of `GLOBAL_SIDE` cells (used with `AdviceConfig::global_plan`).
pub type HostAgent = Agent<
    Box<PolicyStorage>,
    { agent_core::POLICY_BLOB_MAX },
    { agent_core::PATCH_SIDE },
    { agent_core::global_plan::GLOBAL_SIDE },
>;

/// What one step produced.
#[derive(Debug, Default, Clone)]
pub struct StepOutput {
    /// World steps done after this step.
    pub step: u64,
    /// Frames the robots sent to the cloud (transitions, update requests), in robot order.
    pub to_cloud: FrameBatch,
    /// Goals, collisions and timeouts of this step.
    pub events: Vec<Event>,
}

/// One robot's step, as the recorder sees it.
pub struct StepRecord<'a> {
    /// World step before this one executed (0 = the first).
    pub step: u64,
    pub robot: u16,
    pub frame: &'a SensorFrame,
    pub inbox: &'a [&'a [u8]],
    pub result: &'a StepResult,
    pub outbox: &'a Outbox,
}

/// A recorder callback (see [`Sim::set_recorder`]).
pub type Recorder = Box<dyn FnMut(&StepRecord) + Send>;

pub struct Sim {
    world: World,
    agents: Vec<Box<HostAgent>>,
    radio: Radio,
    outbox: Outbox,
    actions: Vec<u8>,
    results: Vec<Option<StepResult>>,
    recorder: Option<Recorder>,
    run_id: u64,
    seed: u64,
    worlds: Option<Worlds>,
    /// The host-side ORCA baseline, when the agents' driver is `Driver::Orca` or
    /// `Driver::OrcaUnicycle`.
    orca: Option<Box<Orca>>,
    orca_commands: Vec<OrcaCommand>,
    /// Frames all robots rejected so far (`DropCounters::rejected`).
    rejected: u64,
    /// The step it started at ([`Sim::start_at`]).
    started_at: u64,
}

/// Generated worlds changing on a schedule (see [`Sim::set_worlds`]).
struct Worlds {
    schedule: WorldSchedule,
    active: u64,
    changes: u64,
}

/// The robots' exploration seed in a sim seeded with `sim_seed`: the config's `seed` mixed with the
/// sim's agent stream (the same for every robot).
fn agent_seed(config_seed: u64, sim_seed: u64) -> u64 {
    config_seed ^ Rng::stream(sim_seed, stream::AGENT, 0).next_u64()
}

/// The frame robot `i` senses now.
fn frame_of(world: &World, i: usize) -> SensorFrame {
    let s = world.sensed(i);
    SensorFrame {
        step: s.step,
        pose: s.pose,
        ranges: s.ranges,
        goal: s.goal,
        collided: s.collided,
        goal_reached: s.goal_reached,
        episode_start: s.episode_start,
    }
}

impl Sim {
    /// `n` robots on `map`; robot i runs agent-core with `agent` (its `robot_id` set to i, its
    /// world facts `cfg.world()`, the world being the truth, and its exploration seed
    /// [`agent_seed`]).
    pub fn new(
        map: &Map,
        cfg: &SimConfig,
        agent: &AgentConfig,
        n: usize,
        seed: u64,
    ) -> Result<Sim, WorldError> {
        if n > u16::MAX as usize {
            return Err(WorldError::Config(format!("at most {} robots", u16::MAX)));
        }
        let world = World::new(map, cfg, n, seed)?;
        let robot = AgentConfig {
            seed: agent_seed(agent.seed, seed),
            world: cfg.world(),
            ..*agent
        };
        let agents = (0..n)
            .map(|i| {
                let c = AgentConfig {
                    robot_id: i as u16,
                    ..robot
                };
                Box::new(Agent::new(c, Box::new(PolicyStorage::new())))
            })
            .collect();
        let tracking = match agent.driver {
            Driver::Orca => Some(Tracking::NearestAction),
            Driver::OrcaUnicycle => Some(Tracking::Unicycle),
            _ => None,
        };
        let orca = tracking.map(|t| Box::new(Orca::new(map, &world, OrcaParams::of(t), t)));
        Ok(Sim {
            orca,
            orca_commands: vec![OrcaCommand::default(); n],
            radio: Radio::new(&cfg.radio, n, Rng::stream(seed, stream::RADIO, 0)),
            world,
            agents,
            outbox: Outbox::new(),
            actions: vec![2; n],
            results: vec![None; n],
            recorder: None,
            run_id: agent.run_id,
            seed,
            worlds: None,
            rejected: 0,
            started_at: 0,
        })
    }

    /// From now on the world follows `schedule`: before the step at which
    /// `schedule.world_at(step)` changes, every robot is moved into the new world (each keeps its
    /// agent and policy, forgets its map memory, and starts a new episode; the transition that
    /// ends there is marked as a timeout). The map the sim was built on is taken to be the world
    /// active now. A world that cannot be built (too many robots for it) is reported on stderr
    /// and the robots stay where they are until the next change.
    pub fn set_worlds(&mut self, schedule: WorldSchedule) {
        let active = schedule.world_at(self.world.time());
        self.worlds = Some(Worlds {
            schedule,
            active,
            changes: 0,
        });
    }

    /// The generated world active now, if the sim follows a schedule.
    pub fn active_world(&self) -> Option<u64> {
        self.worlds.as_ref().map(|w| w.active)
    }

    /// World changes so far.
    pub fn world_changes(&self) -> u64 {
        self.worlds.as_ref().map_or(0, |w| w.changes)
    }

    fn follow_schedule(&mut self) {
        let t = self.world.time();
        let Some(w) = &mut self.worlds else { return };
        let k = w.schedule.world_at(t);
        if k == w.active {
            return;
        }
        w.active = k;
        let seed = Rng::stream(self.seed, stream::WORLD, k).next_u64();
        let moved = w
            .schedule
            .map(k)
            .map_err(|e| e.to_string())
            .and_then(|m| self.world.change_map(&m, seed).map_err(|e| e.to_string()));
        match moved {
            Ok(()) => {
                w.changes += 1;
                for a in &mut self.agents {
                    a.forget_map();
                }
            }
            Err(e) => eprintln!("world {k}: {e}; the robots stay in the world they are in"),
        }
    }

    /// Calls `r` for every robot's step from now on (replaces an earlier recorder).
    pub fn set_recorder(&mut self, r: Recorder) {
        self.recorder = Some(r);
    }

    pub fn clear_recorder(&mut self) {
        self.recorder = None;
    }

    /// One control step of every robot; `cloud` frames go to every robot's inbox.
    pub fn step<F: AsRef<[u8]>>(&mut self, cloud: &[F]) -> StepOutput {
        let mut out = StepOutput::default();
        self.step_into(cloud, &mut out);
        out
    }

    /// As [`Sim::step`], reusing `out`'s buffers (cleared first).
    pub fn step_into<F: AsRef<[u8]>>(&mut self, cloud: &[F], out: &mut StepOutput) {
        out.to_cloud.clear();
        out.events.clear();
        self.follow_schedule();
        let t = self.world.time();
        let Radio {
            slots, outgoing, ..
        } = &mut self.radio;
        let mut inbox: Vec<&[u8]> = Vec::with_capacity(cloud.len() + 8);
        if let Some(o) = &mut self.orca {
            o.commands(&self.world, &mut self.orca_commands);
        }
        for i in 0..self.agents.len() {
            let frame = frame_of(&self.world, i);
            inbox.clear();
            inbox.extend(cloud.iter().map(|f| f.as_ref()));
            inbox.extend(slots.inbox(t, i).iter());
            let mut res = self.agents[i].step(&frame, &inbox, &mut self.outbox);
            if self.orca.is_some() {
                // The host-side baseline replaces the agent's action (docs/sim.md, "ORCA").
                res.action = self.orca_commands[i].action;
            }
            self.actions[i] = res.action;
            self.rejected = self
                .rejected
                .saturating_add(u64::from(res.dropped.rejected()));
            for f in &self.outbox.to_cloud {
                out.to_cloud.push(f);
            }
            let pos = v2(frame.pose.x, frame.pose.y);
            for f in &self.outbox.to_radio {
                outgoing.send(i, pos, f);
            }
            if let Some(rec) = &mut self.recorder {
                rec(&StepRecord {
                    step: t,
                    robot: i as u16,
                    frame: &frame,
                    inbox: &inbox,
                    result: &res,
                    outbox: &self.outbox,
                });
            }
            self.results[i] = Some(res);
        }
        // Positions at send time are those the frames were built from (before moving).
        self.radio.end_step(t, self.world.index());
        if self.orca.is_some() {
            let cmds = &self.orca_commands;
            self.world
                .step_velocities(|i| cmds.get(i).map(|c| (c.v, c.w)), &mut out.events);
        } else {
            self.world.step(&self.actions, &mut out.events);
        }
        out.step = self.world.time();
    }

    /// A sim that has not stepped yet starts at step `t` of a running run (a robot host that
    /// joins it, [`World::start_at`]); with generated worlds the next step moves the robots into
    /// the world of step `t`.
    pub fn start_at(&mut self, t: u64) {
        self.world.start_at(t);
        self.started_at = t;
    }

    /// Every robot numbers its next frames from `seq` on ([`agent_core::Agent::count_from`]): a
    /// host that (re)joins a running run starts its robots at its own start time, above every
    /// number a previous life of them sent.
    pub fn count_from(&mut self, seq: u64) {
        for a in &mut self.agents {
            a.count_from(seq);
        }
    }

    /// The step this sim started at (0 unless [`Sim::start_at`] moved it).
    pub fn started_at(&self) -> u64 {
        self.started_at
    }

    pub fn world(&self) -> &World {
        &self.world
    }

    pub fn agents(&self) -> &[Box<HostAgent>] {
        &self.agents
    }

    /// Mutable access to robot `i`'s agent (install a policy in local evaluation).
    pub fn agent_mut(&mut self, i: usize) -> Option<&mut HostAgent> {
        self.agents.get_mut(i).map(|a| &mut **a)
    }

    /// What each robot's agent decided in the last step.
    pub fn last_results(&self) -> &[Option<StepResult>] {
        &self.results
    }

    pub fn radio(&self) -> &Radio {
        &self.radio
    }

    /// The run id in every envelope (the agents' `run_id`).
    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// The run key of every envelope (the agents' `auth_key`; `None`: the robots can
    /// neither send nor take a frame).
    pub fn auth_key(&self) -> Option<shared::AuthKey> {
        self.agents.first().and_then(|a| a.config().auth_key)
    }

    /// Frames the robots rejected so far (bad tag, wrong run, replay, ...; the sum of
    /// their `DropCounters::rejected`), for the sim heartbeat.
    pub fn rejected(&self) -> u64 {
        self.rejected
    }

    pub fn n_robots(&self) -> usize {
        self.agents.len()
    }
}
