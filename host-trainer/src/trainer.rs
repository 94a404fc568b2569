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
//!    down-frames go out, then `Heartbeat{Trainer, t}` releases the sim for step t+1.
//!
//! Free-running: groups are processed when every robot's transition arrived (or a newer step
//! overtook them), heartbeats are only liveness.

use crate::broadcast::{Broadcaster, Calibration};
use crate::config::{ExperimentConfig, Mode};
use crate::global_map::GlobalMap;
use crate::learner::{make_learner, Learner, Losses};
use crate::metrics::{Attempt, AttemptTracker, Footprint, MetricsWriter, Tally};
use crate::run_dir::{write_atomic, RunDir, TrainerState};
use serde::Serialize;
use shared::{decode, AuthKey, Message, Role, Transition, UpdateRequest, ALL_ROBOTS};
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

/// How the trainer talks to the sim.
pub struct Link<'a> {
    pub tx: &'a mut dyn FrameTx,
    pub rx: &'a mut dyn FrameRx,
    /// Is the sim still alive? (iceoryx2 node liveness; in-process: the thread is running.)
    pub sim_alive: Box<dyn FnMut() -> bool + 'a>,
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
    pub last_losses: Option<Losses>,
}

/// Everything the cloud holds for one run.
pub struct Trainer {
    pub cfg: ExperimentConfig,
    pub run: RunDir,
    run_id: u64,
    key: AuthKey,
    pub learner: Box<dyn Learner>,
    pub map: GlobalMap,
    bc: Broadcaster,
    calib: Calibration,
    pub tracker: AttemptTracker,
    metrics: MetricsWriter,
    pub state: TrainerState,
    /// Transitions waiting for the rest of their step, by robot-local step.
    pending: BTreeMap<u32, Vec<Transition>>,
    requests: Vec<UpdateRequest>,
    pub counters: Counters,
    /// Outcome tallies (whole run, including rows before a resume).
    pub per_robot: Vec<Tally>,
    pub team: Tally,
    /// Last attempts (for the recent success rate on the progress bar).
    recent: std::collections::VecDeque<bool>,
    started: Instant,
    wall_before: f64,
    last_ckpt_step: u64,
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
        let (metrics, rows) = if resume {
            let (dir, st) = run.read_checkpoint()?;
            learner.load(&dir.join("learner"))?;
            map = GlobalMap::load(cfg.map.phase1.clone(), &dir.join("map.bin"))?;
            if let Ok(s) = std::fs::read_to_string(dir.join("footprint.json")) {
                footprint = serde_json::from_str(&s)?;
            }
            let keep = if fresh_sim { Some(st.metrics_bytes) } else { None };
            state = st;
            MetricsWriter::resume(&run.metrics(), keep)?
        } else {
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
        let wall_before = state.wall_s;
        let last_ckpt_step = state.env_step;
        Ok(Trainer {
            bc: Broadcaster::new(run_id, key, state.policy_version),
            calib: Calibration::new(cfg.broadcast.calib_samples),
            tracker: AttemptTracker::new(n, next_attempt, footprint),
            metrics,
            learner,
            map,
            state,
            pending: BTreeMap::new(),
            requests: Vec::new(),
            counters: Counters::default(),
            per_robot,
            team,
            recent,
            started: Instant::now(),
            wall_before,
            last_ckpt_step,
            run_id,
            key,
            run,
            cfg,
        })
    }

    pub fn run_id(&self) -> u64 {
        self.run_id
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
        match decode(frame, self.run_id, Some(&self.key)) {
            Ok((_, Message::Transition(t))) => {
                if t.validate() && (t.robot as usize) < self.cfg.robots.count {
                    self.counters.transitions += 1;
                    self.pending.entry(t.step).or_default().push(t);
                } else {
                    self.counters.invalid_transitions += 1;
                }
            }
            Ok((_, Message::UpdateRequest(r))) => {
                self.counters.update_requests += 1;
                if (r.robot as usize) < self.cfg.robots.count {
                    self.requests.push(r);
                }
            }
            Ok((_, Message::Heartbeat(h))) if h.role == Role::Sim => return Some(h.step),
            Ok(_) => self.counters.unexpected_kinds += 1,
            Err(_) => {
                self.counters.dropped_frames += 1;
                self.state.dropped_frames += 1;
            }
        }
        None
    }

    /// One trainer step of Algorithm 2 on a complete group (sorted by robot id).
    fn process_group(&mut self, mut group: Vec<Transition>, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        group.sort_by_key(|t| t.robot);
        group.dedup_by_key(|t| t.robot);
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
        // Line 6: Phase 1.
        self.map.update(group.iter().map(|t| (&t.pose, &t.ranges_mm)));
        // Lines 7-14.
        for _ in 0..self.cfg.learner.updates_per_step {
            match self.learner.train_step() {
                Ok(Some(l)) => self.counters.last_losses = Some(l),
                Ok(None) => {}
                Err(d) => return Err(DivergedError(d.to_string()).into()),
            }
        }
        self.state.updates = self.learner.stats().updates;
        self.state.trainer_step += 1;
        let step = self.state.trainer_step;
        // Lines 15-16.
        if step % self.cfg.broadcast.map_every_steps == 0 {
            self.send_map(tx)?;
        }
        // Lines 17-18.
        if step % self.cfg.broadcast.policy_every_steps == 0 {
            self.send_policies(None, tx)?;
        }
        Ok(())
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

    /// Sends the map tiles now.
    pub fn send_map(&mut self, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let tiles = self.map.tiles();
        self.counters.map_tiles_sent += tiles.len() as u64;
        self.bc.send_map(tiles, tx)
    }

    /// Sends the current actor: to every robot (shared policy), or per robot for STAPP;
    /// `only` restricts a per-robot send to one robot (an update request).
    pub fn send_policies(&mut self, only: Option<u16>, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        let per_robot = self.learner.name() == "stapp";
        if per_robot {
            for r in 0..self.cfg.robots.count as u16 {
                if only.is_some_and(|o| o != r) {
                    continue;
                }
                let layers = self.learner.actor_layers(r as usize);
                self.bc.send_policy(&layers, r, self.calib.samples(), tx)?;
            }
        } else {
            let layers = self.learner.actor_layers(0);
            self.bc.send_policy(&layers, ALL_ROBOTS, self.calib.samples(), tx)?;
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
        if self.learner.name() == "stapp" {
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

    /// Drains the link and processes what is complete. Returns the sim heartbeats seen.
    fn pump(&mut self, link: &mut Link) -> anyhow::Result<Vec<u64>> {
        let mut frames: Vec<Vec<u8>> = Vec::new();
        let res = link.rx.drain(&mut |f| frames.push(f.to_vec()));
        if let Err(e) = res {
            return Err(SimGoneError(e.to_string()).into());
        }
        let mut beats = Vec::new();
        for f in &frames {
            if let Some(s) = self.on_frame(f) {
                // In lockstep a heartbeat closes the step: everything before it is complete.
                if self.cfg.run.mode == Mode::Lockstep {
                    self.flush_all(link.tx)?;
                }
                beats.push(s);
            }
        }
        if self.cfg.run.mode == Mode::FreeRunning {
            self.flush_complete(link.tx)?;
        }
        Ok(beats)
    }

    fn flush_all(&mut self, tx: &mut dyn FrameTx) -> anyhow::Result<()> {
        while let Some((_, g)) = self.pending.pop_first() {
            self.process_group(g, tx)?;
        }
        Ok(())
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
                self.process_group(g, tx)?;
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
            self.answer_requests(link.tx)?;
            for s in &beats {
                let ms = (self.wall_s() * 1000.0) as u64;
                self.bc.send_heartbeat(*s, ms, link.tx)?;
            }
            if self.state.env_step - self.last_ckpt_step >= self.cfg.run.checkpoint_every_steps {
                self.checkpoint()?;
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
                if last_heard.elapsed().as_secs_f64() > self.cfg.run.peer_timeout_s && !(link.sim_alive)() {
                    if self.cfg.run.wait_for_sim {
                        last_heard = Instant::now();
                    } else {
                        break StopReason::SimGone;
                    }
                }
                std::thread::sleep(Duration::from_micros(200));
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
        self.state.wall_s = self.wall_s();
        self.state.metrics_rows = self.metrics.rows();
        self.state.metrics_bytes = self.metrics.bytes();
        self.state.policy_version = self.bc.version();
        let learner = &self.learner;
        let map = &self.map;
        let fp = &self.tracker.footprint;
        self.run.write_checkpoint(&self.state, |dir| {
            learner.save(&dir.join("learner"))?;
            map.save(&dir.join("map.bin"))?;
            write_atomic(&dir.join("footprint.json"), serde_json::to_string(fp)?.as_bytes())?;
            Ok(())
        })?;
        self.last_ckpt_step = self.state.env_step;
        self.write_summary(None, None)?;
        Ok(())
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
            "eval": eval,
        });
        write_atomic(&self.run.summary(), serde_json::to_string_pretty(&v)?.as_bytes())?;
        Ok(v)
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

/// `progress.csv`: wall-clock progress (kept out of metrics.csv, which must not depend on time).
struct ProgressLog {
    file: std::fs::File,
}

const PROGRESS_HEADER: &str =
    "wall_s,env_step,trainer_step,updates,attempts,team_success_rate,recent_success_rate,replay_len,policy_version,dropped_frames";

impl ProgressLog {
    fn open(path: &std::path::Path) -> anyhow::Result<ProgressLog> {
        use std::io::Write;
        let new = !path.exists();
        let mut file = std::fs::OpenOptions::new().create(true).append(true).open(path)?;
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
            "{:.3},{},{},{},{},{:.4},{:.4},{},{},{}",
            t.wall_s(),
            t.state.env_step,
            t.state.trainer_step,
            s.updates,
            t.team.attempts,
            t.team.success_rate(),
            t.recent_success(),
            s.replay_len,
            t.bc.version(),
            t.state.dropped_frames
        )?;
        self.file.flush()?;
        Ok(())
    }
}
