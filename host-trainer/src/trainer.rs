//! The cloud loop of the paper's Algorithm 2, over any frame transport.
//!
//! For each environment step (a group of every robot's transitions for one robot-local step):
//! 1. receive and decode the frames under the run's id and key; a frame that fails to decode or a
//!    transition that fails `Transition::validate` is counted and dropped (line 4);
//! 2. `learner.observe` the group: store it in the replay memory (line 5);
//! 3. Phase 1 map update with the group's poses and beams (line 6);
//! 4. `learner.train_step` `updates_per_step` times (lines 7-14: minibatch, actor and critic,
//!    soft target update every kappa updates inside the learner);
//! 5. every `map_every_steps` trainer steps send the map tiles (lines 15-16), every
//!    `policy_every_steps` the quantised actor (lines 17-18), and at once the policy a robot asked
//!    for after a collision (Algorithm 1, line 16);
//! 6. lockstep: after the sim's `Heartbeat{Sim, t}` the group of step t is complete; the trainer's
//!    down-frames go out, then `Heartbeat{Trainer, t}` releases the sim for step t+1. On a step
//!    with no down-frames the heartbeat goes out before step 4 (`run.release_before_update`): the
//!    sim steps while the learner trains, and sees the same frames in the same order.
//!
//! Free-running: groups are processed when every robot's transition arrived (or a newer step
//! overtook them), heartbeats are only liveness.
//!
//! Validation (`run.validate_every_steps`, [`Trainer::validate`]): every so many environment
//! steps a short in-process test of the current policy, quantised as broadcast, on the training
//! map (or `run.validate_maps`) with seeds disjoint from the tests'; its score (goals / finished
//! attempts, pooled over the validation runs and maps) goes to progress.csv and summary.json, and
//! a new best score writes `checkpoint-best/`. Late-training collapse then costs the test
//! nothing: the test at the end uses the best checkpoint (`run.test_checkpoint`). Validation
//! time counts against the wall-clock budget.

use crate::broadcast::Broadcaster;
use crate::calibration::Calibration;
use crate::config::{ExperimentConfig, Mode};
use crate::global_map::GlobalMap;
use crate::hosts::HostEvents;
use crate::learner::{make_learner, Learner, Losses};
use crate::metrics::{Attempt, AttemptTracker, Footprint, MetricsWriter, Tally};
use crate::run_dir::{write_atomic, RunDir, TrainerState};
use crate::up_seqs::UpSeqs;
use serde::Serialize;
use shared::{
    decode, decode_transition, AuthKey, Message, Role, Transition, UpdateRequest, WireError,
    ALL_ROBOTS,
};
use sim_host::generate::WorldSchedule;
use std::collections::BTreeMap;
use std::time::{Duration, Instant};
use transport::{FrameRx, FrameTx};

/// Why training stopped.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(rename_all = "kebab-case")]
pub enum StopReason {
    /// The wall-clock or step budget ran out.
    Budget,
    /// Ctrl-C / SIGTERM.
    Interrupted,
    /// The sim side went away (killed, or its channel closed).
    SimGone,
    /// The learner diverged (its message).
    Diverged(String),
}

/// The receiving half from the sim, plus whether the sim is still alive (iceoryx2 node
/// liveness; in-process: the sim thread is running).
pub trait SimRx: FrameRx {
    fn sim_alive(&self) -> bool;
    /// Robot hosts' sim heartbeats this receiver dropped before the trainer saw them (replays,
    /// hosts not in the run): only a receiver that merges several robot hosts has any.
    fn dropped_heartbeats(&self) -> u64 {
        0
    }
    /// Several robot hosts: their silences, losses, drops and rejoins.
    fn host_events(&self) -> HostEvents {
        HostEvents::default()
    }
    /// Robot hosts waiting to start (the run's start, or a host that rejoined): the trainer
    /// answers with its heartbeat of [`Join::step`], after the current policy and map with
    /// [`Join::refresh`]. Only a receiver that merges several robot hosts has any.
    fn take_join(&mut self) -> Option<Join> {
        None
    }
    /// Whether [`SimRx::take_join`] has a join to answer.
    fn join_pending(&self) -> bool {
        false
    }
    /// Waits up to `timeout` for frames when a drain found none: a receiver that can be woken
    /// by its carrier returns as soon as one is there.
    fn wait(&mut self, timeout: Duration) {
        std::thread::sleep(timeout);
    }
}

/// Robot hosts wait for the trainer's heartbeat of `step` before their first step.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Join {
    /// The step their worlds start at (the last step released, 0 at the start).
    pub step: u64,
    /// Send the current policy and map tiles first (a host that rejoins a running run; at the
    /// start the trainer has just sent them).
    pub refresh: bool,
}

impl SimRx for transport::iox2::Iox2Rx {
    fn sim_alive(&self) -> bool {
        self.peer_alive()
    }
}

/// An in-process receiver with the sim thread's running flag.
pub struct ThreadRx {
    pub rx: transport::MemRx,
    pub running: std::sync::Arc<std::sync::atomic::AtomicBool>,
}

impl FrameRx for ThreadRx {
    fn drain(&mut self, f: &mut dyn FnMut(&[u8])) -> Result<usize, transport::TransportError> {
        self.rx.drain(f)
    }
    fn counts(&self) -> transport::RxCounts {
        self.rx.counts()
    }
}

impl SimRx for ThreadRx {
    fn sim_alive(&self) -> bool {
        self.running.load(std::sync::atomic::Ordering::SeqCst)
    }
}

/// How the trainer talks to the sim.
pub struct Link<'a> {
    pub tx: &'a mut dyn FrameTx,
    pub rx: &'a mut dyn SimRx,
}

/// Counters for progress and the summary.
#[derive(Debug, Clone, Default, Serialize)]
pub struct Counters {
    pub frames: u64,
    pub transitions: u64,
    pub dropped_frames: u64,
    pub invalid_transitions: u64,
    pub unexpected_kinds: u64,
    pub update_requests: u64,
    pub incomplete_groups: u64,
    pub policies_sent: u64,
    pub map_tiles_sent: u64,
    /// Lockstep steps whose heartbeat went out before the learner's updates
    /// (`run.release_before_update`).
    pub released_before_update: u64,
    /// Genuine frames whose sequence number was not newer than the last from their sender
    /// (replays; also in `dropped_frames`).
    pub replayed_frames: u64,
    /// What the transport lost or refused before decoding (`transport::RxCounts`).
    pub transport: transport::RxCounts,
    /// Frames the robots' side rejected (bad tag, wrong run, replays...): the robots' and the
    /// sim's own, as the last sim heartbeat reported them.
    pub robots_rejected: u64,
    /// Several robot hosts (Zenoh): their sim heartbeats dropped as replays or from hosts not in
    /// the run, before the trainer's decoder (`SimRx::dropped_heartbeats`).
    pub host_heartbeats_dropped: u64,
    /// Several robot hosts (Zenoh): silences, lost connections, drops and rejoins
    /// (`host_trainer::hosts::HostEvents`).
    pub hosts: HostEvents,
    pub last_losses: Option<Losses>,
    /// Generated worlds: the one the last transitions came from, and changes seen.
    pub world: u64,
    pub world_changes: u64,
}

/// Everything the cloud holds for one run.
pub struct Trainer {
    pub cfg: ExperimentConfig,
    pub run: RunDir,
    run_id: u64,
    key: AuthKey,
    fresh_sim: bool,
    pub learner: Box<dyn Learner>,
    pub map: GlobalMap,
    /// The known map's tiles (`map.prior`): sent instead of the learned map's.
    prior: Option<Vec<shared::MapTile>>,
    bc: Broadcaster,
    calib: Calibration,
    pub tracker: AttemptTracker,
    metrics: MetricsWriter,
    pub state: TrainerState,
    /// Transitions waiting for the rest of their step, by robot-local step, then robot id (the
    /// first transition of a robot for a step is kept): a step leaves here as the group the
    /// learner takes, in robot order, with no regrouping after.
    pending: BTreeMap<u32, BTreeMap<u16, Transition>>,
    requests: Vec<UpdateRequest>,
    up_seqs: UpSeqs,
    pub counters: Counters,
    /// Outcome tallies (whole run, including rows before a resume).
    pub per_robot: Vec<Tally>,
    pub team: Tally,
    /// Last attempts (for the recent success rate on the progress bar).
    recent: std::collections::VecDeque<bool>,
    /// Generated worlds (`[map.generator]`), and whether a transition of one was seen yet.
    worlds: Option<WorldSchedule>,
    seen_world: bool,
    started: Instant,
    wall_before: f64,
    last_ckpt_step: u64,
}

/// What one validation measured.
#[derive(Debug, Clone, Serialize)]
pub struct Validation {
    pub env_step: u64,
    /// Goals / finished attempts over every validation run and map; `None`: none finished.
    pub score: Option<f64>,
    /// Whether it beat every earlier score (and `checkpoint-best/` was written).
    pub best: bool,
    pub wall_s: f64,
}

/// Window of goal attempts for the "recent" success rate.
const RECENT: usize = 200;

impl Trainer {
    /// A fresh run, or (with `resume`) the run's last checkpoint. `fresh_sim`: the sim starts
    /// anew (rows of metrics.csv after the checkpoint are cut, they will be run again); `false`
    /// when attaching to a sim that kept running (its rows after the checkpoint happened and stay).
    pub fn new(
        cfg: ExperimentConfig,
        run: RunDir,
        run_id: u64,
        key: AuthKey,
        resume: bool,
        fresh_sim: bool,
    ) -> anyhow::Result<Trainer> {
        let n = cfg.robots.count;
        let mut learner = make_learner(&cfg.learner, n, cfg.run.seed)?;
        let mut map = GlobalMap::new(cfg.map.phase1.clone());
        let mut state = TrainerState::default();
        let mut footprint = Footprint::new(0.1);
        let mut resumed_calib = None;
        let (metrics, rows) = if resume {
            let (dir, st) = run.read_checkpoint()?;
            learner.load(&dir.join("learner"))?;
            map = GlobalMap::load(cfg.map.phase1.clone(), &dir.join("map.bin"))?;
            if let Ok(s) = std::fs::read_to_string(dir.join("footprint.json")) {
                footprint = serde_json::from_str(&s)?;
            }
            resumed_calib = Calibration::load(&dir.join(crate::calibration::FILE))?;
            let keep = if fresh_sim {
                Some(st.metrics_bytes)
            } else {
                None
            };
            state = st;
            MetricsWriter::resume(&run.metrics(), keep)?
        } else {
            if let Some(from) = &cfg.run.init_from {
                // Fine-tuning: a fresh run whose learner (networks and optimiser state) and
                // quantiser calibration start from a trained model.
                let (_, dir) = crate::eval::locate_test_checkpoint(
                    from,
                    crate::config::CheckpointChoice::Best,
                )?;
                learner.load(&dir.join("learner")).map_err(|e| {
                    anyhow::anyhow!(
                        "run.init_from: {}: {e}; the model must have this config's learner \
                         (learner.algorithm, learner.hidden, learner.twin_critics, robots.count for \
                         stapp)",
                        dir.display()
                    )
                })?;
                resumed_calib = Calibration::load(&dir.join(crate::calibration::FILE))?;
            }
            (MetricsWriter::create(&run.metrics())?, Vec::new())
        };
        let mut per_robot = vec![Tally::default(); n];
        let mut team = Tally::default();
        let mut recent = std::collections::VecDeque::new();
        for a in &rows {
            if let Some(t) = per_robot.get_mut(a.robot as usize) {
                t.add(a.outcome);
            }
            team.add(a.outcome);
            push_recent(&mut recent, a);
        }
        let next_attempt = rows.last().map(|a| a.attempt + 1).unwrap_or(0);
        if resume {
            // The best checkpoint may be newer than the last one: its score is the bar.
            if let Some(best) = run.read_best_checkpoint() {
                let (_, b) = best?;
                if better(b.best_validation_score, state.best_validation_score) {
                    state.best_validation_score = b.best_validation_score;
                    state.best_validation_step = b.best_validation_step;
                }
            }
        }
        let wall_before = state.wall_s;
        let last_ckpt_step = state.env_step;
        let bc = Broadcaster::for_run(&cfg, run_id, key, state.policy_version);
        let worlds = cfg.worlds();
        if worlds.is_some() && fresh_sim {
            // A fresh sim starts again at world 0: the checkpoint's map is of another world.
            map.clear();
        }
        let prior = if cfg.map.prior {
            // With generated worlds the robots start in world 0, else on the map file.
            let m = match &worlds {
                Some(w) => w.map(0).map_err(|e| anyhow::anyhow!("world 0: {e}"))?,
                None => sim_host::map::load(&cfg.map.path).map_err(|e| anyhow::anyhow!("{e}"))?,
            };
            Some(crate::prior_map::prior_tiles(&m, cfg.agent.map.cell_m, 0))
        } else {
            None
        };
        Ok(Trainer {
            bc,
            prior,
            calib: {
                let mut c = Calibration::new(cfg.broadcast.calib_samples);
                for o in resumed_calib.iter().flat_map(|r| r.samples()) {
                    c.push(o);
                }
                c
            },
            tracker: AttemptTracker::new(n, next_attempt, footprint),
            metrics,
            learner,
            map,
            state,
            pending: BTreeMap::new(),
            requests: Vec::new(),
            up_seqs: UpSeqs::new(n),
            counters: Counters::default(),
            per_robot,
            team,
            recent,
            worlds,
            seen_world: false,
            started: Instant::now(),
            wall_before,
            last_ckpt_step,
            run_id,
            key,
            fresh_sim,
            run,
            cfg,
        })
    }

    pub fn run_id(&self) -> u64 {
        self.run_id
    }

    /// The observations the next policy will be quantised with (the latest the robots sent).
    pub fn calibration(&self) -> &[[f32; shared::OBS_DIM]] {
        self.calib.samples()
    }

    /// Wall-clock seconds of training, over all resumes.
    pub fn wall_s(&self) -> f64 {
        self.wall_before + self.started.elapsed().as_secs_f64()
    }

    /// Success rate of the last goal attempts.
    pub fn recent_success(&self) -> f64 {
        if self.recent.is_empty() {
            0.0
        } else {
            self.recent.iter().filter(|&&s| s).count() as f64 / self.recent.len() as f64
        }
    }

    /// Decodes one up-frame; keeps transitions and requests, returns the sim's heartbeat step.
    fn on_frame(&mut self, frame: &[u8]) -> Option<u64> {
        self.counters.frames += 1;
        // Transitions (every robot, every step) take the fixed-layout decoder, which returns the
        // transition itself instead of a ~1 KB `Message`; the other kinds are rare.
        match decode_transition(frame, self.run_id, &self.key) {
            Ok((h, t)) => {
                if (t.robot as usize) >= self.cfg.robots.count {
                    self.counters.invalid_transitions += 1;
                } else if !self.up_seqs.transition(t.robot, h.seq) {
                    self.replayed();
                } else {
                    self.counters.transitions += 1;
                    self.pending
                        .entry(t.step)
                        .or_default()
                        .entry(t.robot)
                        .or_insert(t);
                }
                return None;
            }
            Err(WireError::BadKind(_)) => {}
            Err(_) => {
                self.drop_frame();
                return None;
            }
        }
        match decode(frame, self.run_id, &self.key) {
            Ok((h, Message::UpdateRequest(r))) => {
                if (r.robot as usize) < self.cfg.robots.count {
                    if self.up_seqs.request(r.robot, h.seq) {
                        self.counters.update_requests += 1;
                        self.requests.push(r);
                    } else {
                        self.replayed();
                    }
                } else {
                    self.counters.update_requests += 1;
                }
            }
            // A join request (`JOIN_STEP`) is for a robot-host receiver, not a step.
            Ok((h, Message::Heartbeat(b)))
                if b.role == Role::Sim && b.step != shared::JOIN_STEP =>
            {
                if self.up_seqs.sim_heartbeat(h.seq) {
                    self.counters.robots_rejected = b.rejected;
                    return Some(b.step);
                }
                self.replayed();
            }
            Ok(_) => self.counters.unexpected_kinds += 1,
            Err(_) => self.drop_frame(),
        }
        None
    }

    fn replayed(&mut self) {
        self.counters.replayed_frames += 1;
        self.drop_frame();
    }

    fn drop_frame(&mut self) {
        self.counters.dropped_frames += 1;
        self.state.dropped_frames += 1;
    }

    /// One trainer step of Algorithm 2 on a step's group (one transition per robot, by robot id).
    /// `release`: the lockstep heartbeat that closed the group, sent before the learner's updates
    /// when this step sends nothing else down (`run.release_before_update`). Returns whether it
    /// was sent.
    fn process_group(
        &mut self,
        group: BTreeMap<u16, Transition>,
        release: Option<u64>,
        tx: &mut dyn FrameTx,
    ) -> anyhow::Result<bool> {
        let group: Vec<Transition> = group.into_values().collect();
        if group.len() < self.cfg.robots.count {
            self.counters.incomplete_groups += 1;
        }
        self.state.env_step += 1;
        let env_step = self.state.env_step;
        // Metrics first: they depend only on what the robots sent.
        for t in &group {
            self.calib.push(&t.obs);
            if let Some(a) = self.tracker.observe(t, env_step) {
                self.record(a)?;
            }
        }
        // Lines 4-5.
        self.learner.observe(&group);
        let world_changed = self.follow_world(&group)?;
        // Line 6: Phase 1.
        self.map
            .update(group.iter().map(|t| (&t.pose, &t.ranges_mm)));
        let step = self.state.trainer_step + 1;
        let send_map = world_changed || step.is_multiple_of(self.cfg.broadcast.map_every_steps);
        let send_policy = step.is_multiple_of(self.cfg.broadcast.policy_every_steps);
        let released = match release {
            Some(s) if !send_map && !send_policy => {
                let ms = (self.wall_s() * 1000.0) as u64;
                self.bc.send_heartbeat(s, ms, tx)?;
                self.counters.released_before_update += 1;
                true
            }
            _ => false,
        };
        // Lines 7-14.
        for _ in 0..self.cfg.learner.updates_per_step {
            match self.learner.train_step() {
                Ok(Some(l)) => self.counters.last_losses = Some(l),
                Ok(None) => {}
                Err(d) => return Err(DivergedError(d.to_string()).into()),
            }
        }
        self.state.updates = self.learner.stats().updates;
        self.state.trainer_step = step;
        // Lines 15-16.
        // A new generated world's known map goes out at once (the robots forgot the old one).
        if send_map {
            self.send_map(tx)?;
        }
        // Lines 17-18.
        if send_policy {
            self.send_policies(None, tx)?;
        }
        Ok(released)
    }

    /// Generated worlds: the Phase 1 map restarts when the group's transitions (sensed at their
    /// `step`) come from another world than the last ones; with `map.prior` the known map becomes
    /// the new world's. Returns whether the world changed.
    fn follow_world(&mut self, group: &[Transition]) -> anyhow::Result<bool> {
        let (Some(w), Some(t)) = (&self.worlds, group.first()) else {
            return Ok(false);
        };
        let k = w.world_at(t.step as u64);
        let changed = self.seen_world && k != self.counters.world;
        if changed {
            self.map.clear();
            self.counters.world_changes += 1;
            if self.prior.is_some() {
                let m = w.map(k).map_err(|e| anyhow::anyhow!("world {k}: {e}"))?;
                let version = u32::try_from(k).unwrap_or(u32::MAX);
                self.prior = Some(crate::prior_map::prior_tiles(
                    &m,
                    self.cfg.agent.map.cell_m,
                    version,
                ));
            }
        }
        self.counters.world = k;
        self.seen_world = true;
        Ok(changed)
    }

    /// The generated worlds of this run (`[map.generator]`), if any.
    pub fn worlds(&self) -> Option<&WorldSchedule> {
        self.worlds.as_ref()
    }

    /// The generated world the latest transitions came from (None before the first, or without
    /// `[map.generator]`); its map is `worlds().map(k)`.
    pub fn active_world(&self) -> Option<u64> {
        (self.worlds.is_some() && self.seen_world).then_some(self.counters.world)
    }

    fn record(&mut self, a: Attempt) -> anyhow::Result<()> {
        self.metrics.append(&a)?;
        if let Some(t) = self.per_robot.get_mut(a.robot as usize) {
            t.add(a.outcome);
        }
        self.team.add(a.outcome);
        push_recent(&mut self.recent, &a);
        Ok(())
    }

    /// Sends the map tiles now: the known map's with `map.prior`, else the learned Phase 1 map's.
    pub fn send_map(&mut self, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let tiles = match &self.prior {
            Some(t) => t.clone(),
            None => self.map.tiles(),
        };
        self.counters.map_tiles_sent += tiles.len() as u64;
        self.bc.send_map(tiles, tx)
    }

    /// The world changed (`map.prior`): its tiles replace the known map's and are sent at once
    /// (version `version`, e.g. the world's generation). Without `map.prior` nothing is sent.
    pub fn set_prior_map(
        &mut self,
        map: &sim_host::map::Map,
        version: u32,
        tx: &mut dyn FrameTx,
    ) -> anyhow::Result<()> {
        if self.prior.is_none() {
            return Ok(());
        }
        self.prior = Some(crate::prior_map::prior_tiles(
            map,
            self.cfg.agent.map.cell_m,
            version,
        ));
        self.send_map(tx)
    }

    /// Sends the current actor: to every robot (shared policy), or per robot (a learner with
    /// per-robot policies);
    /// `only` restricts a per-robot send to one robot (an update request).
    pub fn send_policies(&mut self, only: Option<u16>, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        if self.learner.info().per_robot() {
            for r in 0..self.cfg.robots.count as u16 {
                if only.is_some_and(|o| o != r) {
                    continue;
                }
                let layers = self.learner.actor_layers(r as usize);
                self.bc.send_policy(&layers, r, self.calib.samples(), tx)?;
            }
        } else {
            let layers = self.learner.actor_layers(0);
            self.bc
                .send_policy(&layers, ALL_ROBOTS, self.calib.samples(), tx)?;
        }
        self.counters.policies_sent = self.bc.policies_sent;
        self.state.policy_version = self.bc.version();
        Ok(())
    }

    /// Answers the update requests received since the last call (Algorithm 1, line 16): one
    /// send per target serves every request of this step.
    fn answer_requests(&mut self, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let reqs = std::mem::take(&mut self.requests);
        if reqs.is_empty() || !self.cfg.broadcast.on_request {
            return Ok(());
        }
        // A robot that asked may have lost the known map too (a restarted robot has none).
        if self.prior.is_some() {
            self.send_map(tx)?;
        }
        if self.learner.info().per_robot() {
            let mut robots: Vec<u16> = reqs.iter().map(|r| r.robot).collect();
            robots.sort_unstable();
            robots.dedup();
            for r in robots {
                self.send_policies(Some(r), tx)?;
            }
        } else {
            self.send_policies(None, tx)?;
        }
        Ok(())
    }

    /// Drains the link and processes what is complete. Returns the sim heartbeats seen and not yet
    /// answered.
    ///
    /// The receive callback only decodes and queues: each frame is decoded where the transport
    /// holds it (over iceoryx2: in shared memory, not copied out first), and in lockstep a sim
    /// heartbeat closes the steps queued before it. Learning and the broadcasts it triggers run
    /// after the drain has returned, so no shared-memory sample is held while the learner trains.
    fn pump(&mut self, link: &mut Link) -> anyhow::Result<Vec<u64>> {
        let lockstep = self.cfg.run.mode == Mode::Lockstep;
        let mut beats = Vec::new();
        let mut closed: Vec<BTreeMap<u16, Transition>> = Vec::new();
        let res = link.rx.drain(&mut |f| {
            if let Some(s) = self.on_frame(f) {
                // In lockstep a heartbeat closes the step: everything before it is complete.
                if lockstep {
                    closed.extend(std::mem::take(&mut self.pending).into_values());
                }
                beats.push(s);
            }
        });
        self.counters.transport = link.rx.counts();
        self.counters.host_heartbeats_dropped = link.rx.dropped_heartbeats();
        self.counters.hosts = link.rx.host_events();
        if let Err(e) = res {
            return Err(SimGoneError(e.to_string()).into());
        }
        // The one group a heartbeat closed may release the sim before the learner trains, when
        // no answer to an update request or joining host's refresh has to reach the sim first.
        let early = lockstep
            && self.cfg.run.release_before_update
            && closed.len() == 1
            && beats.len() == 1
            && self.requests.is_empty()
            && !link.rx.join_pending();
        for g in closed {
            let release = if early { beats.first().copied() } else { None };
            if self.process_group(g, release, link.tx)? {
                beats.clear();
            }
        }
        if self.cfg.run.mode == Mode::FreeRunning {
            self.flush_complete(link.tx)?;
        }
        Ok(beats)
    }

    /// Free-running: a group is processed once every robot sent, or when two newer steps arrived.
    fn flush_complete(&mut self, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let n = self.cfg.robots.count;
        loop {
            let newest = match self.pending.last_key_value() {
                Some((&k, _)) => k,
                None => return Ok(()),
            };
            let (&k, g) = match self.pending.first_key_value() {
                Some(e) => e,
                None => return Ok(()),
            };
            if g.len() >= n || newest > k.saturating_add(2) {
                let (_, g) = self.pending.pop_first().unwrap_or_default();
                self.process_group(g, None, tx)?;
            } else {
                return Ok(());
            }
        }
    }

    /// Runs until the budget, a stop request, the sim's end, or divergence.
    /// `on_progress` is called about ten times a second.
    pub fn run(
        &mut self,
        link: &mut Link,
        stop: &dyn Fn() -> bool,
        on_progress: &mut dyn FnMut(&Trainer),
    ) -> anyhow::Result<StopReason> {
        let budget = Duration::from_secs_f64(self.cfg.run.budget_minutes * 60.0);
        let budget_steps = self.cfg.run.budget_steps;
        let start_steps = self.state.env_step;
        let t0 = Instant::now();
        let mut last_progress = Instant::now();
        let mut last_row = Instant::now();
        let mut last_heard = Instant::now();
        let mut progress = ProgressLog::open(&self.run.progress())?;
        // The first policy, so robots do not wait 20 steps for one.
        self.send_policies(None, link.tx)?;
        self.send_map(link.tx)?;
        // A sim that kept running while this trainer was down waits for a heartbeat of its step:
        // release it (a fresh sim takes its first step without waiting).
        if !self.fresh_sim {
            self.bc.send_heartbeat(u64::MAX, 0, link.tx)?;
        }
        let reason = loop {
            if stop() {
                break StopReason::Interrupted;
            }
            if t0.elapsed() >= budget {
                break StopReason::Budget;
            }
            if budget_steps > 0 && self.state.env_step - start_steps >= budget_steps {
                break StopReason::Budget;
            }
            let before = self.counters.frames;
            let beats = match self.pump(link) {
                Ok(b) => b,
                Err(e) if e.is::<SimGoneError>() => break StopReason::SimGone,
                Err(e) if e.is::<DivergedError>() => break StopReason::Diverged(e.to_string()),
                Err(e) => return Err(e),
            };
            if self.counters.frames > before {
                last_heard = Instant::now();
            }
            if let Some(j) = link.rx.take_join() {
                if j.refresh {
                    self.send_policies(None, link.tx)?;
                    self.send_map(link.tx)?;
                }
                let ms = (self.wall_s() * 1000.0) as u64;
                self.bc.send_heartbeat(j.step, ms, link.tx)?;
            }
            self.answer_requests(link.tx)?;
            for s in &beats {
                let ms = (self.wall_s() * 1000.0) as u64;
                self.bc.send_heartbeat(*s, ms, link.tx)?;
            }
            if self.state.env_step - self.last_ckpt_step >= self.cfg.run.checkpoint_every_steps {
                self.checkpoint()?;
            }
            let every = self.cfg.run.validate_every_steps;
            if every > 0 && self.state.env_step >= self.state.validation_step + every {
                self.validate()?;
            }
            if last_progress.elapsed() >= Duration::from_millis(100) {
                on_progress(self);
                last_progress = Instant::now();
            }
            if last_row.elapsed().as_secs_f64() >= self.cfg.run.progress_every_s {
                progress.row(self)?;
                last_row = Instant::now();
            }
            if self.counters.frames == before {
                // The sim's liveness (iceoryx2 node state, <= ~100 ms after a kill; in-process
                // the thread's flag); a live but silent sim is waited for up to peer_timeout_s.
                let silent = last_heard.elapsed().as_secs_f64() > self.cfg.run.peer_timeout_s;
                if !link.rx.sim_alive() || (silent && self.cfg.run.mode == Mode::FreeRunning) {
                    if self.cfg.run.wait_for_sim {
                        last_heard = Instant::now();
                    } else {
                        break StopReason::SimGone;
                    }
                }
                link.rx.wait(Duration::from_micros(200));
            }
        };
        progress.row(self)?;
        if !matches!(reason, StopReason::Diverged(_)) {
            self.checkpoint()?;
        }
        on_progress(self);
        Ok(reason)
    }

    /// Writes the checkpoint (learner with optimiser state, map, footprint, counters and the
    /// metrics position) and the summary.
    pub fn checkpoint(&mut self) -> anyhow::Result<()> {
        self.save_checkpoint(crate::run_dir::CHECKPOINT)?;
        self.last_ckpt_step = self.state.env_step;
        self.write_summary(None, None)?;
        Ok(())
    }

    /// Writes the checkpoint files into `runs/<name>/<dir>/` (atomically, `RunDir`).
    fn save_checkpoint(&mut self, dir_name: &str) -> anyhow::Result<()> {
        self.state.wall_s = self.wall_s();
        self.state.metrics_rows = self.metrics.rows();
        self.state.metrics_bytes = self.metrics.bytes();
        self.state.policy_version = self.bc.version();
        let learner = &self.learner;
        let map = &self.map;
        let fp = &self.tracker.footprint;
        let calib = &self.calib;
        self.run
            .write_checkpoint_named(dir_name, &self.state, |dir| {
                learner.save(&dir.join("learner"))?;
                map.save(&dir.join("map.bin"))?;
                calib.save(&dir.join(crate::calibration::FILE))?;
                write_atomic(
                    &dir.join("footprint.json"),
                    serde_json::to_string(fp)?.as_bytes(),
                )?;
                Ok(())
            })
    }

    /// One validation now: the current actor, quantised with the trainer's calibration set,
    /// `run.validate_runs` runs of `run.validate_minutes` on each validation map (the test
    /// protocol of `crate::eval`, seeds `run.seed + VALIDATION_SEED_OFFSET + k`; the policy alone,
    /// without `agent.advice.stuck_steps`). A better score than every earlier one writes
    /// `checkpoint-best/`.
    pub fn validate(&mut self) -> anyhow::Result<Validation> {
        let t0 = Instant::now();
        let run = &self.cfg.run;
        let maps = if run.validate_maps.is_empty() {
            vec![self.cfg.map.path.clone()]
        } else {
            run.validate_maps.clone()
        };
        // The policy alone: a deployed robot's advice when stuck would rank the advisor too.
        let mut cfg = self.cfg.clone();
        cfg.agent.advice.stuck_steps = 0;
        let mut pooled = Tally::default();
        for map in maps {
            let opts = crate::eval::EvalOptions {
                map,
                start_set: None,
                runs: run.validate_runs,
                minutes: run.validate_minutes,
                seed: Some(run.seed + crate::config::VALIDATION_SEED_OFFSET),
                limit_from: sim_host::episode::LimitFrom::Attempt,
                agents: None,
                driver: crate::eval::EvalDriver::Policy,
                attempt_limit: None,
                prior_map: None,
                snapshots: None,
            };
            let r = crate::eval::evaluate(
                self.learner.as_ref(),
                &cfg,
                &opts,
                Some(self.calib.samples()),
            )?;
            for x in &r.per_run {
                pooled.attempts += x.team.attempts;
                pooled.successes += x.team.successes;
            }
        }
        let score = (pooled.attempts > 0).then(|| pooled.successes as f64 / pooled.attempts as f64);
        let env_step = self.state.env_step;
        let best = replaces_best(score, self.state.best_validation_score);
        self.state.validation_step = env_step;
        self.state.validation_score = score;
        let wall_s = t0.elapsed().as_secs_f64();
        self.state.validations += 1;
        self.state.validation_wall_s += wall_s;
        if best {
            self.state.best_validation_score = score;
            self.state.best_validation_step = env_step;
            self.save_checkpoint(crate::run_dir::BEST_CHECKPOINT)?;
        }
        Ok(Validation {
            env_step,
            score,
            best,
            wall_s,
        })
    }

    /// `summary.json`: totals, rates, throughput, and the evaluation when there is one.
    pub fn write_summary(
        &self,
        stop: Option<&StopReason>,
        eval: Option<&serde_json::Value>,
    ) -> anyhow::Result<serde_json::Value> {
        let wall = self.wall_s().max(1e-9);
        let stats = self.learner.stats();
        let v = serde_json::json!({
            "name": self.cfg.run.name,
            "learner": self.learner.name(),
            "map": self.cfg.map.path.display().to_string(),
            "robots": self.cfg.robots.count,
            "seed": self.cfg.run.seed,
            "mode": self.cfg.run.mode,
            "stop_reason": stop,
            "env_steps": self.state.env_step,
            "trainer_steps": self.state.trainer_step,
            "updates": stats.updates,
            "wall_s": wall,
            "env_steps_per_s": self.state.env_step as f64 / wall,
            "updates_per_s": stats.updates as f64 / wall,
            "attempts": self.team.attempts,
            "successes": self.team.successes,
            "collisions": self.team.collisions,
            "timeouts": self.team.timeouts,
            "team_success_rate": self.team.success_rate(),
            "recent_success_rate": self.recent_success(),
            "per_robot": self.per_robot.iter().map(|t| serde_json::json!({
                "attempts": t.attempts, "successes": t.successes, "collisions": t.collisions,
                "timeouts": t.timeouts, "success_rate": t.success_rate(),
            })).collect::<Vec<_>>(),
            "learner_stats": stats,
            "counters": self.counters,
            "policy_version": self.bc.version(),
            "metrics_rows": self.metrics.rows(),
            "validation": {
                "every_steps": self.cfg.run.validate_every_steps,
                "count": self.state.validations,
                "last_step": self.state.validation_step,
                "last_score": self.state.validation_score,
                "best_step": self.state.best_validation_step,
                "best_score": self.state.best_validation_score,
                "wall_s": self.state.validation_wall_s,
                "wall_s_per_validation": (self.state.validations > 0)
                    .then(|| self.state.validation_wall_s / self.state.validations as f64),
                // Training's own wall time per 1000 env steps, validation excluded.
                "train_wall_s_per_1000_steps": (self.state.env_step > 0).then(|| {
                    1000.0 * (wall - self.state.validation_wall_s).max(0.0)
                        / self.state.env_step as f64
                }),
            },
            "eval": eval,
        });
        write_atomic(
            &self.run.summary(),
            serde_json::to_string_pretty(&v)?.as_bytes(),
        )?;
        Ok(v)
    }
}

/// Whether validation score `a` beats `b` (a score beats none; no data never beats).
fn better(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a > b,
        (Some(_), None) => true,
        (None, _) => false,
    }
}

/// Whether a validation score `a` of the current policy replaces the best checkpoint scored `b`: a
/// tie does too, since the later policy has trained longer (a validation that saturates, e.g. every
/// attempt of a short test on a small map succeeding, would otherwise keep the first perfect policy).
fn replaces_best(a: Option<f64>, b: Option<f64>) -> bool {
    match (a, b) {
        (Some(a), Some(b)) => a >= b,
        (Some(_), None) => true,
        (None, _) => false,
    }
}

fn push_recent(recent: &mut std::collections::VecDeque<bool>, a: &Attempt) {
    recent.push_back(a.outcome == crate::metrics::Outcome::Success);
    if recent.len() > RECENT {
        recent.pop_front();
    }
}

/// The sim side closed (an error type so `run` can tell it apart).
#[derive(Debug, thiserror::Error)]
#[error("the sim is gone: {0}")]
struct SimGoneError(String);

#[derive(Debug, thiserror::Error)]
#[error("{0}")]
struct DivergedError(String);

/// A score in progress.csv: 4 decimals, empty when there is none.
fn csv_score(v: Option<f64>) -> String {
    v.map(|x| format!("{x:.4}")).unwrap_or_default()
}

/// `progress.csv`: wall-clock progress (kept out of metrics.csv, which must not depend on time).
struct ProgressLog {
    file: std::fs::File,
}

const PROGRESS_HEADER: &str =
    "wall_s,env_step,trainer_step,updates,attempts,team_success_rate,recent_success_rate,replay_len,policy_version,dropped_frames,replayed_frames,transport_lost,transport_reordered,transport_malformed,transport_oversize,robots_rejected,validation_score,best_validation_score,host_heartbeats_dropped,host_silent,host_gone,host_rejoined";

impl ProgressLog {
    fn open(path: &std::path::Path) -> anyhow::Result<ProgressLog> {
        use std::io::Write;
        let new = !path.exists();
        let mut file = std::fs::OpenOptions::new()
            .create(true)
            .append(true)
            .open(path)?;
        if new {
            writeln!(file, "{PROGRESS_HEADER}")?;
        }
        Ok(ProgressLog { file })
    }
    fn row(&mut self, t: &Trainer) -> anyhow::Result<()> {
        use std::io::Write;
        let s = t.learner.stats();
        writeln!(
            self.file,
            "{:.3},{},{},{},{},{:.4},{:.4},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            t.wall_s(),
            t.state.env_step,
            t.state.trainer_step,
            s.updates,
            t.team.attempts,
            t.team.success_rate(),
            t.recent_success(),
            s.replay_len,
            t.bc.version(),
            t.state.dropped_frames,
            t.counters.replayed_frames,
            t.counters.transport.lost,
            t.counters.transport.reordered,
            t.counters.transport.malformed,
            t.counters.transport.oversize,
            t.counters.robots_rejected,
            csv_score(t.state.validation_score),
            csv_score(t.state.best_validation_score),
            t.counters.host_heartbeats_dropped,
            t.counters.hosts.silent,
            t.counters.hosts.gone,
            t.counters.hosts.rejoined
        )?;
        self.file.flush()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::ExperimentConfig;
    use shared::{encode, flags, Heartbeat, Pose2, UpdateReason, MAX_FRAME, N_BEAMS};
    use std::sync::atomic::{AtomicBool, Ordering};
    use std::sync::{Arc, Mutex};

    const RUN_ID: u64 = 77;
    static KEY: std::sync::LazyLock<AuthKey> = std::sync::LazyLock::new(|| AuthKey::new([4; 32]));

    /// What the scripted robots saw from the trainer.
    #[derive(Default, Debug, PartialEq)]
    struct Seen {
        /// (sim step, policy version) of every policy header.
        policies: Vec<(u64, u32)>,
        tiles: usize,
        bad: usize,
    }

    /// A scripted two-robot "sim" in lockstep: robot 0 reaches a goal every 7 steps and times out
    /// every 50, robot 1 collides every 11 and then asks for an update. `hostile`: every step it
    /// also sends what a process without the key, or one that recorded the run, could: forged
    /// transitions (a goal), update requests and heartbeats (a step far ahead), its previous
    /// transition, request and heartbeat again, and a transition of another run.
    fn fake_sim(
        mut up: transport::MemTx,
        mut down: transport::MemRx,
        stop: Arc<AtomicBool>,
        seen: Arc<Mutex<Seen>>,
        hostile: bool,
    ) {
        let forger = AuthKey::new([0xF0; 32]);
        let mut recorded: Vec<Vec<u8>> = Vec::new();
        let mut hostile_buf = vec![0u8; MAX_FRAME];
        let mut buf = vec![0u8; MAX_FRAME];
        let mut queue: std::collections::VecDeque<Option<Vec<u8>>> = Default::default();
        // As sim-host's serve: the first step does not wait for the trainer.
        queue.push_back(None);
        let mut t: u64 = 0;
        let mut seq = 0u64;
        // Sends `m` as the next genuine frame; returns its bytes (None: the trainer is gone).
        let mut send = |m: Message, up: &mut transport::MemTx| {
            seq += 1;
            let n = encode(&m, RUN_ID, seq, &KEY, &mut buf).unwrap();
            up.send(&buf[..n]).ok().map(|_| buf[..n].to_vec())
        };
        while !stop.load(Ordering::SeqCst) {
            if down
                .drain(&mut |f| match decode(f, RUN_ID, &KEY) {
                    Ok((_, Message::Heartbeat(_))) => queue.push_back(None),
                    Ok(_) => queue.push_back(Some(f.to_vec())),
                    Err(_) => seen.lock().unwrap().bad += 1,
                })
                .is_err()
            {
                return;
            }
            let Some(hb) = queue.iter().position(|f| f.is_none()) else {
                std::thread::sleep(Duration::from_micros(20));
                continue;
            };
            for f in queue.drain(..hb).flatten() {
                match decode(&f, RUN_ID, &KEY) {
                    Ok((_, Message::PolicyHeader(h))) => {
                        seen.lock().unwrap().policies.push((t, h.version))
                    }
                    Ok((_, Message::MapTile(_))) => seen.lock().unwrap().tiles += 1,
                    _ => {}
                }
            }
            queue.pop_front();
            if t > 0 {
                for r in 0..2u16 {
                    let s = t as u32 - 1;
                    let mut fl = 0;
                    if r == 0 && t.is_multiple_of(7) {
                        fl |= flags::GOAL;
                    }
                    if r == 0 && t.is_multiple_of(50) {
                        fl |= flags::TIMEOUT | flags::DONE;
                    }
                    if r == 1 && t.is_multiple_of(11) {
                        fl |= flags::COLLISION | flags::DONE;
                    }
                    let v = |k: usize| {
                        ((s as usize * 7 + k * 13 + r as usize * 5) % 100) as f32 / 100.0
                    };
                    let tr = Transition {
                        robot: r,
                        step: s,
                        episode: 0,
                        obs: core::array::from_fn(v),
                        next_obs: core::array::from_fn(|k| v(k + 1)),
                        action: (s % 5) as u8,
                        policy_action: (s % 5) as u8,
                        advised_action: ((s + 1) % 5) as u8,
                        reward: if fl & flags::GOAL != 0 { 100.0 } else { -1.0 },
                        flags: fl,
                        pose: Pose2 {
                            x: 0.1 * r as f32 + 0.01 * (s % 20) as f32,
                            y: 0.5,
                            yaw: 0.0,
                        },
                        ranges_mm: [1000; N_BEAMS],
                        policy_version: 0,
                    };
                    if hostile {
                        let mut forged = tr.clone();
                        forged.flags |= flags::GOAL | flags::DONE;
                        forged.reward = 100.0;
                        let frames = [
                            (Message::Transition(forged.clone()), RUN_ID, &forger),
                            (Message::Transition(forged), RUN_ID + 1, &*KEY),
                            (
                                Message::UpdateRequest(UpdateRequest {
                                    robot: r,
                                    reason: UpdateReason::Collision,
                                    have_version: 0,
                                }),
                                RUN_ID,
                                &forger,
                            ),
                            (
                                Message::Heartbeat(Heartbeat {
                                    role: Role::Sim,
                                    step: t + 5,
                                    time_ms: 0,
                                    rejected: 0,
                                }),
                                RUN_ID,
                                &forger,
                            ),
                        ];
                        for (m, run, key) in frames {
                            let n = encode(&m, run, u64::MAX, key, &mut hostile_buf).unwrap();
                            let _ = up.send(&hostile_buf[..n]);
                        }
                        for f in &recorded {
                            let _ = up.send(f);
                        }
                        recorded.clear();
                    }
                    let Some(f) = send(Message::Transition(tr), &mut up) else {
                        return;
                    };
                    if hostile {
                        recorded.push(f);
                    }
                    if fl & flags::COLLISION != 0 {
                        let q = UpdateRequest {
                            robot: r,
                            reason: UpdateReason::Collision,
                            have_version: 0,
                        };
                        if let Some(f) = send(Message::UpdateRequest(q), &mut up) {
                            if hostile {
                                recorded.push(f);
                            }
                        }
                    }
                }
                // Garbage on the wire is counted and dropped.
                if t.is_multiple_of(13) {
                    let _ = up.send(&[1, 2, 3, 4, 5]);
                }
            }
            t += 1;
            let hb = Heartbeat {
                role: Role::Sim,
                step: t,
                time_ms: 0,
                rejected: 0,
            };
            let Some(f) = send(Message::Heartbeat(hb), &mut up) else {
                return;
            };
            if hostile {
                recorded.push(f);
            }
        }
    }

    fn small_cfg(dir: &std::path::Path, steps: u64) -> ExperimentConfig {
        let text = format!(
            "[run]\nname = \"t\"\nbudget_steps = {steps}\nbudget_minutes = 5.0\nprocess = \"in-process\"\n\
             runs_dir = \"{}\"\ncheckpoint_every_steps = 40\n\
             [learner]\nhidden = [32]\nbatch = 16\nmemory = 500\n\
             [broadcast]\nmap_every_steps = 50\n",
            dir.display()
        );
        ExperimentConfig::parse("test.toml", &text, &[]).unwrap()
    }

    fn train_once(base: &std::path::Path, steps: u64, resume: bool) -> (Trainer, StopReason, Seen) {
        train_with(base, steps, resume, false)
    }

    fn train_with(
        base: &std::path::Path,
        steps: u64,
        resume: bool,
        hostile: bool,
    ) -> (Trainer, StopReason, Seen) {
        let cfg = small_cfg(base, steps);
        let run = RunDir::create(base, "t").unwrap();
        let mut trainer = Trainer::new(cfg, run, RUN_ID, *KEY, resume, true).unwrap();
        let (mut down_tx, down_rx) = transport::mem_pair();
        let (up_tx, up_rx) = transport::mem_pair();
        let stop = Arc::new(AtomicBool::new(false));
        let running = Arc::new(AtomicBool::new(true));
        let seen = Arc::new(Mutex::new(Seen::default()));
        let h = {
            let (stop, seen) = (stop.clone(), seen.clone());
            std::thread::spawn(move || fake_sim(up_tx, down_rx, stop, seen, hostile))
        };
        let mut rx = ThreadRx { rx: up_rx, running };
        let reason = trainer
            .run(
                &mut Link {
                    tx: &mut down_tx,
                    rx: &mut rx,
                },
                &|| false,
                &mut |_| {},
            )
            .unwrap();
        stop.store(true, Ordering::SeqCst);
        drop(down_tx);
        h.join().unwrap();
        let seen = std::mem::take(&mut *seen.lock().unwrap());
        (trainer, reason, seen)
    }

    /// With `map.prior` the map frames carry the map file's tiles (the learned map has none yet),
    /// and `set_prior_map` sends another world's at once.
    #[test]
    fn known_map_tiles_replace_the_learned_map() {
        use transport::mem::Collected as Sink;
        let tiles = |sink: &Sink| -> Vec<shared::MapTile> {
            sink.0
                .iter()
                .map(|f| match decode(f, RUN_ID, &KEY) {
                    Ok((_, Message::MapTile(t))) => t,
                    other => panic!("not a tile: {other:?}"),
                })
                .collect()
        };
        let maps = concat!(env!("CARGO_MANIFEST_DIR"), "/../maps/");
        let a = tempfile::tempdir().unwrap();
        let mut cfg = small_cfg(a.path(), 10);
        cfg.map.prior = true;
        cfg.map.path = format!("{maps}env1.toml").into();
        let run = RunDir::create(a.path(), "t").unwrap();
        let mut tr = Trainer::new(cfg, run, RUN_ID, *KEY, false, true).unwrap();
        let cell = tr.cfg.agent.map.cell_m;
        let mut sink = Sink::default();
        tr.send_map(&mut sink).unwrap();
        let env1 = sim_host::map::load(format!("{maps}env1.toml")).unwrap();
        let want = crate::prior_map::prior_tiles(&env1, cell, 0);
        assert!(!want.is_empty());
        assert_eq!(tiles(&sink), want);
        let env2 = sim_host::map::load(format!("{maps}env2.toml")).unwrap();
        sink.0.clear();
        tr.set_prior_map(&env2, 1, &mut sink).unwrap();
        assert_eq!(tiles(&sink), crate::prior_map::prior_tiles(&env2, cell, 1));
    }

    #[test]
    fn algorithm2_schedule_metrics_and_lockstep_determinism() {
        let a = tempfile::tempdir().unwrap();
        let (tr, reason, seen) = train_once(a.path(), 120, false);
        assert_eq!(reason, StopReason::Budget);
        assert_eq!(tr.state.env_step, 120);
        assert_eq!(tr.counters.incomplete_groups, 0);
        assert!(
            tr.counters.dropped_frames >= 9,
            "garbage counted: {:?}",
            tr.counters
        );
        assert_eq!(seen.bad, 0, "every down-frame verifies under the run's key");
        // Policies: the first one, every 20 trainer steps, and one per collision request.
        let collisions = (1..=120u64).filter(|t| t.is_multiple_of(11)).count();
        let periodic = 120 / 20;
        assert_eq!(
            seen.policies.len(),
            1 + periodic + collisions,
            "{:?}",
            seen.policies
        );
        let versions: Vec<u32> = seen.policies.iter().map(|p| p.1).collect();
        assert!(
            versions.windows(2).all(|w| w[1] == w[0] + 1),
            "versions increase: {versions:?}"
        );
        assert!(seen.tiles >= 2, "map at start and every 50 steps");
        // Metrics: one row per goal, collision and timeout.
        let rows = crate::metrics::read_metrics(&tr.run.metrics()).unwrap();
        let goals = (1..=120u64).filter(|t| t.is_multiple_of(7)).count();
        let timeouts = (1..=120u64)
            .filter(|t| t.is_multiple_of(50) && !t.is_multiple_of(7))
            .count();
        assert_eq!(rows.len(), goals + timeouts + collisions);
        assert_eq!(tr.team.successes as usize, goals);
        assert!(tr.learner.stats().updates > 50);
        assert!(tr.run.summary().is_file());
        // The same config and seed give the same metrics.csv.
        let b = tempfile::tempdir().unwrap();
        let (tr2, _, seen2) = train_once(b.path(), 120, false);
        let m1 = std::fs::read(tr.run.metrics()).unwrap();
        let m2 = std::fs::read(tr2.run.metrics()).unwrap();
        assert_eq!(m1, m2);
        assert_eq!(seen.policies, seen2.policies);
    }

    /// Forged transitions, update requests and heartbeats (no key), replays of every up kind
    /// and frames of another run change nothing: the same metrics.csv byte for byte, the same
    /// policies at the same steps; each is counted, and the counts reach progress.csv and
    /// summary.json.
    #[test]
    fn forged_replayed_and_foreign_run_frames_change_nothing() {
        let a = tempfile::tempdir().unwrap();
        let (clean, _, seen) = train_with(a.path(), 60, false, false);
        let b = tempfile::tempdir().unwrap();
        let (hostile, reason, seen_h) = train_with(b.path(), 60, false, true);
        assert_eq!(reason, StopReason::Budget);
        assert_eq!(hostile.state.env_step, 60);
        assert_eq!(
            std::fs::read(clean.run.metrics()).unwrap(),
            std::fs::read(hostile.run.metrics()).unwrap()
        );
        assert_eq!(
            seen.policies, seen_h.policies,
            "no forged request made a policy"
        );
        assert_eq!(
            clean.counters.update_requests,
            hostile.counters.update_requests
        );
        assert_eq!(clean.counters.transitions, hostile.counters.transitions);
        assert_eq!(clean.counters.replayed_frames, 0);
        // Each of the 60 steps: 2 x 4 forged or foreign frames, and replays of the frames sent
        // since the last robot's turn: robot 0's transition (60), the heartbeat before (60), robot
        // 1's transition of the step before (59) and every update request.
        let requests = clean.counters.update_requests;
        let c = &hostile.counters;
        assert_eq!(c.replayed_frames, 60 + 60 + 59 + requests, "{c:?}");
        assert_eq!(
            c.dropped_frames - clean.counters.dropped_frames,
            c.replayed_frames + 60 * 8,
            "{c:?}"
        );
        let progress = std::fs::read_to_string(hostile.run.progress()).unwrap();
        let mut lines = progress.lines();
        assert_eq!(lines.next(), Some(PROGRESS_HEADER));
        let last: Vec<&str> = lines.last().unwrap().split(',').collect();
        let col = |name: &str| PROGRESS_HEADER.split(',').position(|h| h == name).unwrap();
        assert_eq!(last[col("replayed_frames")], c.replayed_frames.to_string());
        let summary: serde_json::Value =
            serde_json::from_slice(&std::fs::read(hostile.run.summary()).unwrap()).unwrap();
        assert_eq!(summary["counters"]["replayed_frames"], c.replayed_frames);
        assert_eq!(summary["counters"]["transport"]["oversize"], 0);
    }

    #[test]
    fn init_from_starts_a_fresh_run_from_the_models_networks() {
        let a = tempfile::tempdir().unwrap();
        let (tr, _, _) = train_once(a.path(), 60, false);
        let trained = tr.learner.actor_layers(0);
        let model = tr.run.root.clone();
        drop(tr);
        let b = tempfile::tempdir().unwrap();
        let mut cfg = small_cfg(b.path(), 10);
        cfg.run.init_from = Some(model);
        let run = RunDir::create(b.path(), "t").unwrap();
        let tr = Trainer::new(cfg.clone(), run, RUN_ID, *KEY, false, true).unwrap();
        let same = |x: &[crate::learner::ActorLayer], y: &[crate::learner::ActorLayer]| {
            x.iter()
                .zip(y)
                .all(|(p, q)| p.weights == q.weights && p.bias == q.bias)
        };
        assert!(same(&tr.learner.actor_layers(0), &trained));
        assert_eq!(tr.state.env_step, 0, "a fresh run, not a resume");
        assert!(
            !tr.calibration().is_empty(),
            "the model's calibration comes along"
        );
        // Without init_from the same config starts from other weights.
        cfg.run.init_from = None;
        let c = tempfile::tempdir().unwrap();
        let fresh = Trainer::new(
            cfg.clone(),
            RunDir::create(c.path(), "t").unwrap(),
            RUN_ID,
            *KEY,
            false,
            true,
        )
        .unwrap();
        assert!(!same(&fresh.learner.actor_layers(0), &trained));
        // A model of another network size is refused with what must match.
        cfg.run.init_from = Some(a.path().join("t").join("checkpoint"));
        cfg.learner.hidden = vec![16];
        let d = tempfile::tempdir().unwrap();
        let e = Trainer::new(
            cfg,
            RunDir::create(d.path(), "t").unwrap(),
            RUN_ID,
            *KEY,
            false,
            true,
        )
        .err()
        .unwrap()
        .to_string();
        assert!(
            e.contains("run.init_from") && e.contains("learner.hidden"),
            "{e}"
        );
    }

    #[test]
    fn a_tie_replaces_the_best_checkpoint_no_data_never_does() {
        assert!(replaces_best(Some(1.0), Some(1.0)));
        assert!(replaces_best(Some(0.8), None));
        assert!(!replaces_best(Some(0.7), Some(0.8)));
        assert!(!replaces_best(None, Some(0.1)));
        assert!(!replaces_best(None, None));
        assert!(!better(Some(1.0), Some(1.0)));
    }

    #[test]
    fn resume_continues_counters_and_rows() {
        let a = tempfile::tempdir().unwrap();
        let (tr, _, _) = train_once(a.path(), 60, false);
        let rows1 = crate::metrics::read_metrics(&tr.run.metrics()).unwrap();
        let (updates, version) = (tr.learner.stats().updates, tr.state.policy_version);
        // The checkpoint carries the calibration set (eval quantises with it, resume keeps it).
        let saved = Calibration::load(&tr.run.checkpoint().join(crate::calibration::FILE))
            .unwrap()
            .expect("checkpoint has calibration.json");
        assert!(!saved.samples().is_empty());
        let mut a_saved: Vec<_> = saved.samples().to_vec();
        let mut a_live: Vec<_> = tr.calibration().to_vec();
        a_saved.sort_by(|x, y| x.partial_cmp(y).unwrap());
        a_live.sort_by(|x, y| x.partial_cmp(y).unwrap());
        assert_eq!(a_saved, a_live);
        drop(tr);
        let (tr, reason, seen) = train_once(a.path(), 30, true);
        assert_eq!(reason, StopReason::Budget);
        assert_eq!(tr.state.env_step, 90);
        assert!(
            tr.learner.stats().updates > updates,
            "the learner's counters continue"
        );
        assert!(
            seen.policies[0].1 > version,
            "new versions continue above the old ones"
        );
        let rows2 = crate::metrics::read_metrics(&tr.run.metrics()).unwrap();
        assert_eq!(&rows2[..rows1.len()], &rows1[..]);
        let ids: Vec<u64> = rows2.iter().map(|r| r.attempt).collect();
        assert!(
            ids.windows(2).all(|w| w[1] == w[0] + 1),
            "no row lost or doubled: {ids:?}"
        );
        assert!(rows2.len() > rows1.len());
    }
}
