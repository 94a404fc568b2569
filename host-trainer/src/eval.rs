//! Evaluation with the paper's test protocol (Sec. V-B): the trained policy, frozen and quantised
//! exactly as the robots run it, no exploration, random goals; `runs` runs of `minutes` minutes of
//! simulated time (5 x 5 min = 5 x 1200 steps of 0.25 s); the median team success rate.
//!
//! The sim runs in-process (sim-host lib); the policy reaches the robots as authenticated policy
//! frames in the first step, like in training. Works on any map the sim loads, including one the
//! policy was not trained on (a bare ROS map_server YAML has no start set: robots start at
//! sampled free poses).
//!
//! The 500-step limit counts from each goal's assignment (`sim.limit_from = attempt`; the paper's
//! test runs are continuous, docs/sim.md "Episode limit"), unless [`EvalOptions::limit_from`] says
//! `episode` (the training rule: 500-step episodes, which cut attempts begun after a goal).
//!
//! Definitions (per run): a goal attempt ends in a goal, a collision or a 500-step timeout;
//! success rate = goals / finished attempts (attempts still open when the run ends are not
//! counted); team success = all robots' goals / all finished attempts; `lazy_index` = goals of the
//! robot with the fewest goals / all goals (0.5 for two equally productive robots, 0 when one
//! robot scores everything: STAPP's "lazy agent"); `mean_path_length` = mean metres driven per
//! successful attempt; `mean_time_to_goal_s` = mean seconds from a goal's assignment to reaching it
//! over the successful attempts (the crowd experiment's speed measure beside the success rate). A rate with no finished attempt, and a ratio over no goals, is "no data"
//! (`null` in the JSON), never 0; medians over runs take the runs with data (`null` when none).
//!
//! What drives ([`EvalDriver`]): the learned policy, its own advisor alone (the self-advice
//! action a^j, `agent_core::Driver::Advice`), chance (a uniformly random action every step,
//! `agent_core::Driver::Random`) or the host-side ORCA baseline (`agent_core::Driver::Orca`: the
//! sim replaces every robot's action with ORCA's, docs/sim.md; `OrcaUnicycle`: the same ORCA
//! driving continuous unicycle commands); the collision controller acts on the first three
//! drivers' actions as configured, and goals and seeds are the same, so all of them compare one
//! to one.
//! [`EvalOptions::agents`] tests any number of robots with the shared policy (a per-robot
//! learner, STAPP, has one policy per trained robot: at most that many).
//!
//! Collision accounting (why tests fail; docs/experiments.md, "Why tests fail"): every collision
//! is logged with what the robot touched (`kind`: `wall`, `robot` or `wall+robot`, from the sim's
//! geometric contact test), where (x, y), and the step that led to it: who chose the executed
//! action (`source`: `policy`, `collision_controller`, ...), the actor's and the advisor's
//! actions, whether the collision controller was triggered, the minimum beam and its bearing in
//! the frame the robot acted on, the distance to the nearest other robot, and the same for the
//! [`HISTORY`] steps before. Totals: `collision_kinds`, `collision_sources`.

use crate::broadcast::Broadcaster;
use crate::calibration::{self, Calibration};
use crate::config::{CheckpointChoice, ExperimentConfig};
use crate::learner::{make_learner, Learner};
use crate::metrics::{Outcome, Tally};
use crate::run_dir::{parse_key, RunDir};
use anyhow::Context;
use serde::Serialize;
use shared::{AuthKey, ALL_ROBOTS, OBS_DIM};
use sim_host::episode::{AttemptLimit, Attempts, LimitFrom};
use sim_host::world::EventKind;
use std::collections::{BTreeMap, VecDeque};
use std::path::{Path, PathBuf};

/// Seconds per sim step: the robots' control period.
const STEP_S: f64 = 0.25;

/// Steps before a collision kept in its [`CollisionRecord`] (the fatal step included).
pub const HISTORY: usize = 4;

/// What to evaluate on.
#[derive(Debug, Clone)]
pub struct EvalOptions {
    pub map: PathBuf,
    /// Start set name or index; `None`: the run's `sim.start_set`.
    pub start_set: Option<String>,
    pub runs: u32,
    pub minutes: f64,
    /// Goal-draw seed of run 0 (run k uses seed + k); `None`: the run's seed + 1000.
    pub seed: Option<u64>,
    /// What the 500-step limit counts from in the tests (`attempt`: the test protocol).
    pub limit_from: LimitFrom,
    /// Send the evaluation map as the known map in the first step and plan over it
    /// (`crate::prior_map`); `None`: the run's `map.prior`.
    pub prior_map: Option<bool>,
    /// Robots in the test; `None`: the run's `robots.count`.
    pub agents: Option<usize>,
    /// What chooses the robots' actions.
    pub driver: EvalDriver,
    /// How long an attempt may take; `None`: the run's `sim.attempt_limit`.
    pub attempt_limit: Option<AttemptLimit>,
    /// Pictures of the first run (`eval --snapshot`); `None`: none.
    pub snapshots: Option<Snapshots>,
}

/// Pictures of the first run of a test: the map, the robots, their goals and lidar rays
/// (`sim_host::render`) after each of `steps` steps, as `dir/step-<k>.png`. What the robots do
/// in a crowd or on a user's map is easier seen than read from the counters.
#[derive(Debug, Clone, PartialEq)]
pub struct Snapshots {
    pub steps: Vec<u32>,
    pub dir: PathBuf,
}

/// Largest side of a snapshot, px.
const SNAPSHOT_PX: usize = 800;

impl Snapshots {
    /// Every step within a run of `steps` steps (0 = the start, `steps` = the end).
    fn check(&self, steps: u32) -> anyhow::Result<()> {
        if let Some(k) = self.steps.iter().find(|k| **k > steps) {
            anyhow::bail!(
                "--snapshot {k}: beyond the run's {steps} steps (accepted: 0 to {steps}; a step is \
                 0.25 s, --minutes sets the run's length)"
            );
        }
        std::fs::create_dir_all(&self.dir)
            .with_context(|| format!("--snapshot-dir {}: cannot create", self.dir.display()))
    }

    /// Writes the picture after `k` steps when `k` is one of the steps asked for.
    fn take(
        &self,
        k: u32,
        map: &sim_host::map::Map,
        world: &sim_host::world::World,
    ) -> anyhow::Result<()> {
        if !self.steps.contains(&k) {
            return Ok(());
        }
        let path = self.dir.join(format!("step-{k}.png"));
        sim_host::render::draw(map, Some(world), SNAPSHOT_PX)
            .save_png(&path)
            .with_context(|| format!("{}: cannot write", path.display()))?;
        eprintln!("snapshot: {}", path.display());
        Ok(())
    }
}

/// What drives the robots in a test.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, serde::Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum EvalDriver {
    /// The learned policy, frozen and quantised (the paper's test).
    #[default]
    Policy,
    /// The policy's own advisor alone: the self-advice action a^j (Phase 2).
    Advice,
    /// A uniformly random action every step (the robots' exploration RNG, seeded by the run).
    Random,
    /// The ORCA baseline, computed by the sim for every robot (no policy, no advisor), on the
    /// five Table I actions.
    Orca,
    /// The same ORCA with continuous unicycle commands (stopping included) within the body's
    /// speed and turn-rate limits (docs/sim.md, "ORCA baseline").
    #[serde(rename = "orca-unicycle")]
    OrcaUnicycle,
}

impl EvalDriver {
    /// The command-line spelling (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            EvalDriver::Policy => "policy",
            EvalDriver::Advice => "advice",
            EvalDriver::Random => "random",
            EvalDriver::Orca => "orca",
            EvalDriver::OrcaUnicycle => "orca-unicycle",
        }
    }

    fn agent_driver(self) -> agent_core::Driver {
        match self {
            EvalDriver::Policy => agent_core::Driver::Policy,
            EvalDriver::Advice => agent_core::Driver::Advice,
            EvalDriver::Random => agent_core::Driver::Random,
            EvalDriver::Orca => agent_core::Driver::Orca,
            EvalDriver::OrcaUnicycle => agent_core::Driver::OrcaUnicycle,
        }
    }
}

impl core::str::FromStr for EvalDriver {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [
            EvalDriver::Policy,
            EvalDriver::Advice,
            EvalDriver::Random,
            EvalDriver::Orca,
            EvalDriver::OrcaUnicycle,
        ]
        .into_iter()
        .find(|d| d.name() == s)
        .ok_or_else(|| {
            format!(
                "{s:?}: `policy` (the learned policy), `advice` (its advisor alone), `random` (a \
                 uniformly random action), `orca` (the ORCA baseline on the five actions) or \
                 `orca-unicycle` (ORCA with continuous unicycle commands) accepted"
            )
        })
    }
}

/// One robot step as the collision log keeps it.
#[derive(Debug, Clone, Copy, Serialize, PartialEq)]
pub struct StepTrace {
    /// Evaluation step (0 = the first of the run).
    pub step: u32,
    pub x: f32,
    pub y: f32,
    pub yaw: f32,
    /// The executed action and who chose it (`ActionSource`, snake case).
    pub action: u8,
    pub source: &'static str,
    /// pi(s_t), the self-advice a^j, and whether Phase 3 was triggered.
    pub policy_action: Option<u8>,
    pub advised_action: u8,
    pub cc_triggered: bool,
    /// Smallest beam of the frame the robot acted on (m) and its bearing from the heading
    /// (degrees, CCW, -180..180).
    pub min_beam: f32,
    pub min_beam_deg: f32,
    /// Distance from this robot's centre to the nearest other robot's (m; infinity if alone).
    pub neighbour_dist: f32,
}

/// One collision of an evaluation run.
#[derive(Debug, Clone, Serialize)]
pub struct CollisionRecord {
    /// Run index (0-based) and world step of the collision (1 = after the first step).
    pub run: u32,
    pub step: u64,
    pub robot: u16,
    /// `wall`, `robot` or `wall+robot` (sim-host's `Contact::kind`).
    pub kind: &'static str,
    /// The other robot touched, if any.
    pub other: Option<u16>,
    /// Where the robot was when it collided.
    pub x: f32,
    pub y: f32,
    /// The fatal step (the last before the collision) and up to `HISTORY - 1` before it,
    /// oldest first.
    pub before: Vec<StepTrace>,
}

impl CollisionRecord {
    /// Who chose the action of the fatal step.
    pub fn source(&self) -> &'static str {
        self.before.last().map(|t| t.source).unwrap_or("unknown")
    }
}

fn source_name(s: agent_core::ActionSource) -> &'static str {
    use agent_core::ActionSource as A;
    match s {
        A::Policy => "policy",
        A::NoPolicyAdvice => "no_policy_advice",
        A::Advice => "advice",
        A::StuckAdvice => "stuck_advice",
        A::Scripted => "scripted",
        A::Exploration => "exploration",
        A::CollisionController => "collision_controller",
        A::Shield => "shield",
    }
}

/// Smallest beam and its bearing (degrees from the heading, CCW, in -180..180).
fn min_beam(ranges: &[f32; shared::N_BEAMS]) -> (f32, f32) {
    let mut best = (f32::INFINITY, 0usize);
    for (k, r) in ranges.iter().enumerate() {
        if *r < best.0 {
            best = (*r, k);
        }
    }
    let deg = (best.1 as f32 * 360.0 / shared::N_BEAMS as f32 + 180.0).rem_euclid(360.0) - 180.0;
    (best.0, deg)
}

/// Counts of the log's collisions by a key.
fn count_by<'a>(
    log: &'a [CollisionRecord],
    key: impl Fn(&'a CollisionRecord) -> &'a str,
) -> BTreeMap<String, u64> {
    let mut m = BTreeMap::new();
    for c in log {
        *m.entry(key(c).to_string()).or_insert(0) += 1;
    }
    m
}

/// One evaluation run.
#[derive(Debug, Clone, Serialize)]
pub struct RunResult {
    pub seed: u64,
    pub steps: u32,
    pub per_agent: Vec<Tally>,
    pub team: Tally,
    /// `None`: no attempt finished in this run (no data).
    pub team_success: Option<f64>,
    pub per_agent_success: Vec<Option<f64>>,
    pub lazy_index: Option<f64>,
    pub path_length_sum: f64,
    /// Steps from assignment to goal, summed over this run's successful attempts.
    pub time_to_goal_steps_sum: u64,
    /// Every collision of this run (in the JSON once, as `EvalResult::collision_log`).
    #[serde(skip)]
    pub collision_log: Vec<CollisionRecord>,
    /// Robot steps in the world (every robot's every step, less those of robots that have left:
    /// `sim.attempts = once`): the denominator of the step shares.
    pub robot_steps: u64,
    /// Robot steps in which the collision controller was triggered.
    pub cc_steps: u64,
    /// Robot steps that executed self-advice because the policy was stuck
    /// (`agent.advice.stuck_steps`).
    pub stuck_advice_steps: u64,
    /// Robot steps by who chose the executed action (see [`EvalResult::action_sources`]).
    #[serde(skip)]
    pub action_sources: BTreeMap<String, u64>,
    /// Team success when the attempts cut by the episode limit after a goal are not counted
    /// (see [`EvalResult::median_team_success_uncut`]).
    pub team_success_uncut: Option<f64>,
    /// Each timeout: (robot, x, y, steps of the attempt it ended) (in the JSON as
    /// `EvalResult::timeout_log`).
    #[serde(skip)]
    pub timeout_at: Vec<(u16, f32, f32, u32)>,
}

/// The result `eval` prints.
#[derive(Debug, Clone, Serialize)]
pub struct EvalResult {
    pub map: String,
    pub start_set: String,
    /// What the 500-step limit counted from: `attempt` or `episode` ([`EvalOptions::limit_from`]).
    pub limit_from: LimitFrom,
    /// How long an attempt could take: `fixed` (500 steps) or `path` (scaled with the path).
    pub attempt_limit: AttemptLimit,
    /// How many attempts a robot made: `repeat` (goal after goal) or `once` (`sim.attempts`).
    pub attempts: Attempts,
    /// What drove the robots: `policy`, `advice` or `random`.
    pub driver: EvalDriver,
    /// Robots in the test.
    pub agents: usize,
    pub runs: u32,
    pub steps_per_run: u32,
    /// Median over the runs with data; `null`: no attempt finished in any run.
    pub median_team_success: Option<f64>,
    /// `null` for a run in which no attempt finished.
    pub team_success_per_run: Vec<Option<f64>>,
    /// Mean over the runs with data, and its standard error (sample standard deviation / sqrt
    /// of the runs with data; `null` with fewer than two): what a difference between two
    /// configurations is judged against. `null`: no attempt finished in any run.
    pub mean_team_success: Option<f64>,
    pub team_success_stderr: Option<f64>,
    /// Success rate of each robot, pooled over the runs (`null`: none of its attempts finished).
    pub per_agent_success: Vec<Option<f64>>,
    pub collisions: u64,
    pub collisions_per_run: Vec<u64>,
    /// Collisions by what was touched: `wall`, `robot`, `wall+robot`.
    pub collision_kinds: BTreeMap<String, u64>,
    /// Collisions by who chose the fatal step's action: `policy`, `collision_controller`, ...
    pub collision_sources: BTreeMap<String, u64>,
    /// Every collision of every run, with the steps before it (see the module doc).
    pub collision_log: Vec<CollisionRecord>,
    /// Attempts that ended by the 500-step episode limit (the third outcome beside goals and
    /// collisions).
    pub timeouts: u64,
    /// Share of robot steps in which the collision controller was triggered (robot-robot
    /// conflict or, when on, the static-obstacle guard).
    pub cc_step_share: f64,
    /// Share of robot steps that executed self-advice because the policy was stuck
    /// (`agent.advice.stuck_steps`; 0 with other drivers or the switch off). The rest of a
    /// policy test's steps are the policy's, the shield's and the collision controller's.
    pub stuck_advice_step_share: f64,
    /// Robot steps by who chose the executed action: `policy`, `collision_controller`,
    /// `shield`, `stuck_advice`, ... (with the ORCA drivers the agent's own choice, which the sim
    /// replaces). Robots that have left the world (`sim.attempts = once`) are not counted.
    pub action_sources: BTreeMap<String, u64>,
    /// Timeouts whose attempt began after a goal in the same episode: the 500-step episode limit
    /// (paper Sec. IV-A) cut an attempt of a robot that was reaching goals, rather than a robot
    /// stuck for a whole episode. They count as failures like every timeout. Always 0 with
    /// `limit_from = attempt`.
    pub timeouts_after_goal: u64,
    /// Each timeout: (run, robot, x, y, steps of the attempt it ended).
    pub timeout_log: Vec<(u32, u16, f32, f32, u32)>,
    /// The median over runs of the team success when the `timeouts_after_goal` are not counted
    /// as finished attempts (like the attempts still open when a run ends): goals / (goals +
    /// collisions + timeouts of robots that reached no goal in the whole episode). Reported
    /// beside `median_team_success` (every timeout a failure): with `limit_from = episode`,
    /// 500-step episodes in 1200-step runs give every robot two cut attempts per run, which caps
    /// the team success at goals / (goals + 4) for two robots even without a single failure.
    /// Equal to `median_team_success` with `limit_from = attempt` (no attempt is cut).
    pub median_team_success_uncut: Option<f64>,
    pub goals: u64,
    /// `null` without goals.
    pub lazy_index: Option<f64>,
    /// `null` without goals.
    pub mean_path_length: Option<f64>,
    /// Mean seconds from a goal's assignment to reaching it, over the successful attempts;
    /// `null` without goals.
    pub mean_time_to_goal_s: Option<f64>,
    pub policy_accepted: bool,
    /// The checkpoint tested (`eval --checkpoint`; `None` in-process).
    pub checkpoint: Option<String>,
    /// The tested checkpoint's env step (its `state.json`; `None` in-process or unreadable).
    pub checkpoint_env_step: Option<u64>,
    /// Whether the checkpoint's run had finished training (`RunDir::finished`): `false` when
    /// it was still training (or stopped before its end), so a later test may find a newer
    /// checkpoint; `None` in-process or without the run's `summary.json`.
    pub run_finished: Option<bool>,
    /// Values of the run's config changed for this test (`eval --set`).
    pub sets: Vec<String>,
    pub per_run: Vec<RunResult>,
}

/// The median of the values with data; `None` when there are none.
fn median(v: &[Option<f64>]) -> Option<f64> {
    let s: Vec<f64> = v.iter().flatten().copied().collect();
    median_of(&s)
}

/// The mean of the values with data and its standard error (`None` with fewer than two
/// values); `None` when there are none.
pub fn mean_and_stderr(v: &[Option<f64>]) -> Option<(f64, Option<f64>)> {
    let s: Vec<f64> = v.iter().flatten().copied().collect();
    if s.is_empty() {
        return None;
    }
    let n = s.len() as f64;
    let mean = s.iter().sum::<f64>() / n;
    let se = (s.len() > 1).then(|| {
        let var = s.iter().map(|x| (x - mean) * (x - mean)).sum::<f64>() / (n - 1.0);
        (var / n).sqrt()
    });
    Some((mean, se))
}

/// The median of `v` (the mean of the two middle values for an even count); `None` when empty.
pub fn median_of(v: &[f64]) -> Option<f64> {
    if v.is_empty() {
        return None;
    }
    let mut s = v.to_vec();
    s.sort_by(|a, b| a.total_cmp(b));
    let n = s.len();
    Some(if n % 2 == 1 {
        s[n / 2]
    } else {
        0.5 * (s[n / 2 - 1] + s[n / 2])
    })
}

/// `num / den`, or no data when `den` is 0.
fn ratio(num: f64, den: f64) -> Option<f64> {
    (den > 0.0).then(|| num / den)
}

/// Goals / finished attempts; no data without a finished attempt.
fn success(t: &Tally) -> Option<f64> {
    ratio(t.successes as f64, t.attempts as f64)
}

/// A rate as text: percent with one decimal, or "no data".
pub fn pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.1}%", 100.0 * x))
        .unwrap_or_else(|| "no data".into())
}

/// The policy frames (header + chunks, authenticated) a team of `n` robots needs: one shared
/// policy, or one per robot for STAPP.
/// Quantised like the trainer quantises (`Broadcaster::for_run`, calibrated on `calib`).
pub fn policy_frames(
    learner: &dyn Learner,
    cfg: &ExperimentConfig,
    n: usize,
    run_id: u64,
    key: AuthKey,
    calib: &[[f32; OBS_DIM]],
) -> anyhow::Result<Vec<Vec<u8>>> {
    // The trainer's framing: one sequence counter over all targets (a robot takes a frame only if
    // it is newer than the last it took).
    let mut bc = Broadcaster::for_run(cfg, run_id, key, 0);
    let targets: Vec<(u16, usize)> = if learner.info().per_robot() {
        (0..n).map(|r| (r as u16, r)).collect()
    } else {
        vec![(ALL_ROBOTS, 0)]
    };
    let mut frames = transport::mem::Collected::default();
    for (target, robot) in targets {
        bc.send_policy(&learner.actor_layers(robot), target, calib, &mut frames)?;
    }
    Ok(frames.0)
}

/// Runs the protocol with `learner`'s current actor, quantised with the calibration set `calib`
/// (the trainer's; `None`: recorded in the evaluation's world with the advisor driving, see
/// `crate::calibration`).
pub fn evaluate(
    learner: &dyn Learner,
    cfg: &ExperimentConfig,
    opts: &EvalOptions,
    calib: Option<&[[f32; OBS_DIM]]>,
) -> anyhow::Result<EvalResult> {
    let map = sim_host::map::load(&opts.map).map_err(|e| anyhow::anyhow!("{e}"))?;
    let n = opts.agents.unwrap_or(cfg.robots.count);
    anyhow::ensure!(
        n >= 1 && n <= u16::MAX as usize,
        "--agents {n}: between 1 and {} robots accepted",
        u16::MAX
    );
    anyhow::ensure!(
        !learner.info().per_robot() || n <= cfg.robots.count,
        "--agents {n}: this run's learner ({}) has one policy per robot, trained for {} robots; \
         at most {} accepted (a shared-policy learner runs on any number)",
        learner.name(),
        cfg.robots.count,
        cfg.robots.count
    );
    let mut sim_cfg = cfg.sim.clone();
    sim_cfg.limit_from = opts.limit_from;
    if let Some(l) = opts.attempt_limit {
        sim_cfg.attempt_limit = l;
    }
    if let Some(s) = &opts.start_set {
        anyhow::ensure!(
            map.start_set(s).is_some(),
            "--start-set {s:?}: map {} has start sets {:?} (a name or an index is accepted)",
            opts.map.display(),
            map.start_sets
                .iter()
                .map(|s| s.name.clone())
                .collect::<Vec<_>>()
        );
        sim_cfg.start_set = s.clone();
    } else if !sim_cfg.start_set.is_empty() && map.start_set(&sim_cfg.start_set).is_none() {
        // The run's start set does not exist on this map: use the map's first (or sampled poses).
        sim_cfg.start_set = String::new();
    }
    let steps = (opts.minutes * 60.0 / STEP_S).round().max(1.0) as u32;
    if let Some(snap) = &opts.snapshots {
        snap.check(steps)?;
    }
    let run_id = 0xE7A1;
    let key = AuthKey::new([0x5A; 32]);
    let mut agent = cfg.agent;
    agent.run_id = run_id;
    agent.auth_key = Some(key);
    agent.eval = true;
    agent.explore.on = false;
    agent.driver = opts.driver.agent_driver();
    let prior = opts.prior_map.unwrap_or(cfg.map.prior);
    agent.advice.global_plan = prior || (opts.prior_map.is_none() && cfg.agent.advice.global_plan);
    if matches!(opts.driver, EvalDriver::Orca | EvalDriver::OrcaUnicycle) {
        // The sim replaces every action with ORCA's: the robot's own advisor, collision
        // controller and shield would only cost time and name themselves as the source of
        // actions they did not choose.
        agent.advice = agent_core::AdviceConfig::OFF;
        agent.collision = agent_core::CollisionConfig::OFF;
        agent.shield.on = false;
    }
    let base_seed = opts.seed.unwrap_or(cfg.run.seed + 1000);
    // Only the policy driver needs the policy (and the quantiser's calibration).
    let mut frames = if opts.driver == EvalDriver::Policy {
        let recorded;
        let calib = match calib {
            Some(c) if !c.is_empty() => c,
            _ => {
                let mut advisor = agent;
                advisor.driver = agent_core::Driver::Advice;
                let mut sim =
                    sim_host::sim::Sim::new(&map, &sim_cfg, &advisor, n, base_seed ^ 0xCA11)
                        .map_err(|e| anyhow::anyhow!("{e}"))?;
                let steps = cfg.broadcast.calib_samples.div_ceil(n.max(1)).max(1) as u32;
                recorded =
                    calibration::record(&mut sim, steps, cfg.broadcast.calib_samples, run_id, &key);
                recorded.samples()
            }
        };
        policy_frames(learner, cfg, n, run_id, key, calib)?
    } else {
        Vec::new()
    };
    if prior {
        frames.extend(crate::prior_map::map_frames(
            &map,
            cfg.agent.map.cell_m,
            run_id,
            &key,
        )?);
    }
    let mut per_run = Vec::new();
    let mut accepted = true;
    for k in 0..opts.runs {
        let seed = base_seed + k as u64;
        let mut sim = sim_host::sim::Sim::new(&map, &sim_cfg, &agent, n, seed)
            .map_err(|e| anyhow::anyhow!("{e}"))?;
        let mut per_agent = vec![Tally::default(); n];
        let mut team = Tally::default();
        let mut path = vec![0f64; n];
        let mut path_success = 0f64;
        let mut last: Vec<(f32, f32)> = sim
            .world()
            .robots()
            .iter()
            .map(|r| (r.pose.x, r.pose.y))
            .collect();
        let none: [&[u8]; 0] = [];
        let mut history: Vec<VecDeque<StepTrace>> = vec![VecDeque::with_capacity(HISTORY); n];
        let mut collision_log = Vec::new();
        let mut cc_steps = 0u64;
        let mut stuck_advice_steps = 0u64;
        let mut sources = BTreeMap::new();
        let mut robot_steps = 0u64;
        let mut timeout_at = Vec::new();
        let mut time_to_goal = 0u64;
        // World step at which each robot's current attempt began.
        let mut attempt_start = vec![0u64; n];
        let snapshots = opts.snapshots.as_ref().filter(|_| k == 0);
        for t in 0..steps {
            if let Some(snap) = snapshots {
                snap.take(t, &map, sim.world())?;
            }
            // What each robot senses now is the frame it acts on in this step.
            let sensed: Vec<_> = (0..n).map(|i| sim.world().sensed(i)).collect();
            let present: Vec<bool> = sim.world().robots().iter().map(|r| !r.left).collect();
            let out = if t == 0 {
                sim.step(&frames)
            } else {
                sim.step(&none)
            };
            for (i, s) in sensed.iter().enumerate() {
                let Some(res) = sim.last_results().get(i).copied().flatten() else {
                    continue;
                };
                if !present[i] {
                    continue;
                }
                robot_steps += 1;
                *sources
                    .entry(source_name(res.source).to_string())
                    .or_insert(0) += 1;
                cc_steps += res.cc_triggered as u64;
                stuck_advice_steps += (res.source == agent_core::ActionSource::StuckAdvice) as u64;
                let (mb, deg) = min_beam(&s.ranges);
                let nd = sensed
                    .iter()
                    .enumerate()
                    .filter(|(j, _)| *j != i)
                    .map(|(_, o)| (o.pose.x - s.pose.x).hypot(o.pose.y - s.pose.y))
                    .fold(f32::INFINITY, f32::min);
                let h = &mut history[i];
                if h.len() == HISTORY {
                    h.pop_front();
                }
                h.push_back(StepTrace {
                    step: t,
                    x: s.pose.x,
                    y: s.pose.y,
                    yaw: s.pose.yaw,
                    action: res.action,
                    source: source_name(res.source),
                    policy_action: res.policy_action,
                    advised_action: res.advised_action,
                    cc_triggered: res.cc_triggered,
                    min_beam: mb,
                    min_beam_deg: deg,
                    neighbour_dist: nd,
                });
            }
            for e in &out.events {
                if let Some(st) = attempt_start.get_mut(e.robot as usize) {
                    let age = e.step.saturating_sub(*st);
                    match e.kind {
                        EventKind::Timeout => timeout_at.push((
                            e.robot,
                            e.pos.0,
                            e.pos.1,
                            age.min(u32::MAX as u64) as u32,
                        )),
                        EventKind::Goal if (e.robot as usize) < n => time_to_goal += age,
                        _ => {}
                    }
                    *st = e.step;
                }
                if e.kind != EventKind::Collision || (e.robot as usize) >= n {
                    continue;
                }
                let c = e.contact.unwrap_or_default();
                collision_log.push(CollisionRecord {
                    run: k,
                    step: e.step,
                    robot: e.robot,
                    kind: c.kind(),
                    other: c.robot,
                    x: e.pos.0,
                    y: e.pos.1,
                    before: history[e.robot as usize].iter().copied().collect(),
                });
            }
            for (i, r) in sim.world().robots().iter().enumerate() {
                let (x, y) = (r.pose.x, r.pose.y);
                let d =
                    (((x - last[i].0) as f64).powi(2) + ((y - last[i].1) as f64).powi(2)).sqrt();
                if d < 0.5 {
                    path[i] += d;
                }
                last[i] = (x, y);
            }
            for e in &out.events {
                let i = e.robot as usize;
                if i >= n {
                    continue;
                }
                let o = match e.kind {
                    EventKind::Goal => Outcome::Success,
                    EventKind::Collision => Outcome::Collision,
                    EventKind::Timeout => Outcome::Timeout,
                };
                per_agent[i].add(o);
                team.add(o);
                if o == Outcome::Success {
                    path_success += path[i];
                }
                path[i] = 0.0;
            }
            if t == 0 && opts.driver == EvalDriver::Policy {
                accepted &= sim.agents().iter().all(|a| a.policy_version() > 0);
            }
            if snapshots.is_none() && sim.world().all_left() {
                // `sim.attempts = once` and every attempt has ended: the rest of the window is
                // an empty world.
                break;
            }
        }
        let goals: Vec<u64> = per_agent.iter().map(|t| t.successes).collect();
        let total: u64 = goals.iter().sum();
        let cut = timeout_at
            .iter()
            .filter(|t| t.3 < cfg.sim.episode_steps)
            .count() as u64;
        if let Some(snap) = snapshots {
            snap.take(steps, &map, sim.world())?;
        }
        let finished = team.attempts.saturating_sub(cut);
        let uncut = ratio(team.successes as f64, finished as f64);
        let lazy = ratio(*goals.iter().min().unwrap_or(&0) as f64, total as f64);
        per_run.push(RunResult {
            seed,
            steps,
            team_success: success(&team),
            per_agent_success: per_agent.iter().map(success).collect(),
            per_agent,
            team,
            lazy_index: lazy,
            path_length_sum: path_success,
            time_to_goal_steps_sum: time_to_goal,
            collision_log,
            robot_steps,
            cc_steps,
            stuck_advice_steps,
            action_sources: sources,
            timeout_at,
            team_success_uncut: uncut,
        });
    }
    let team_rates: Vec<Option<f64>> = per_run.iter().map(|r| r.team_success).collect();
    let mut pooled = vec![Tally::default(); n];
    for r in &per_run {
        for (p, t) in pooled.iter_mut().zip(&r.per_agent) {
            p.attempts += t.attempts;
            p.successes += t.successes;
            p.collisions += t.collisions;
            p.timeouts += t.timeouts;
        }
    }
    let goals: u64 = pooled.iter().map(|t| t.successes).sum();
    let min_goals = pooled.iter().map(|t| t.successes).min().unwrap_or(0);
    let path_sum: f64 = per_run.iter().map(|r| r.path_length_sum).sum();
    let robot_steps_all: u64 = per_run.iter().map(|r| r.robot_steps).sum();
    let log: Vec<CollisionRecord> = per_run
        .iter()
        .flat_map(|r| r.collision_log.iter().cloned())
        .collect();
    Ok(EvalResult {
        map: opts.map.display().to_string(),
        start_set: sim_cfg.start_set.clone(),
        limit_from: opts.limit_from,
        attempt_limit: sim_cfg.attempt_limit,
        attempts: sim_cfg.attempts,
        driver: opts.driver,
        agents: n,
        runs: opts.runs,
        steps_per_run: steps,
        median_team_success: median(&team_rates),
        mean_team_success: mean_and_stderr(&team_rates).map(|m| m.0),
        team_success_stderr: mean_and_stderr(&team_rates).and_then(|m| m.1),
        team_success_per_run: team_rates,
        per_agent_success: pooled.iter().map(success).collect(),
        collisions: pooled.iter().map(|t| t.collisions).sum(),
        collisions_per_run: per_run.iter().map(|r| r.team.collisions).collect(),
        collision_kinds: count_by(&log, |c| c.kind),
        collision_sources: count_by(&log, |c| c.source()),
        collision_log: log,
        timeouts: pooled.iter().map(|t| t.timeouts).sum(),
        cc_step_share: per_run.iter().map(|r| r.cc_steps).sum::<u64>() as f64
            / (robot_steps_all as f64).max(1.0),
        stuck_advice_step_share: per_run.iter().map(|r| r.stuck_advice_steps).sum::<u64>() as f64
            / (robot_steps_all as f64).max(1.0),
        median_team_success_uncut: median(
            &per_run
                .iter()
                .map(|r| r.team_success_uncut)
                .collect::<Vec<_>>(),
        ),
        action_sources: per_run.iter().fold(BTreeMap::new(), |mut m, r| {
            for (k, v) in &r.action_sources {
                *m.entry(k.clone()).or_insert(0) += v;
            }
            m
        }),
        timeouts_after_goal: per_run
            .iter()
            .flat_map(|r| r.timeout_at.iter())
            .filter(|t| t.3 < cfg.sim.episode_steps)
            .count() as u64,
        timeout_log: per_run
            .iter()
            .enumerate()
            .flat_map(|(k, r)| {
                r.timeout_at
                    .iter()
                    .map(move |t| (k as u32, t.0, t.1, t.2, t.3))
            })
            .collect(),
        goals,
        lazy_index: ratio(min_goals as f64, goals as f64),
        mean_path_length: ratio(path_sum, goals as f64),
        mean_time_to_goal_s: ratio(
            per_run
                .iter()
                .map(|r| r.time_to_goal_steps_sum)
                .sum::<u64>() as f64
                * STEP_S,
            goals as f64,
        ),
        policy_accepted: accepted,
        checkpoint: None,
        checkpoint_env_step: None,
        run_finished: None,
        sets: Vec::new(),
        per_run,
    })
}

/// Finds the run directory and checkpoint directory from either.
pub fn locate_checkpoint(p: &Path) -> anyhow::Result<(RunDir, PathBuf)> {
    let run = if p.join("state.json").is_file() {
        RunDir::open(p.parent().unwrap_or(Path::new(".")))
    } else {
        RunDir::open(p)
    };
    let (dir, _) = run.read_checkpoint()?;
    Ok((run, dir))
}

/// The checkpoint a test of `p` uses: `p` itself when it is a checkpoint directory; for a run
/// directory `checkpoint-best/` (`choice = best`, when the run has one) or `checkpoint/`.
pub fn locate_test_checkpoint(
    p: &Path,
    choice: CheckpointChoice,
) -> anyhow::Result<(RunDir, PathBuf)> {
    if p.join("state.json").is_file() || choice == CheckpointChoice::Last {
        return locate_checkpoint(p);
    }
    let run = RunDir::open(p);
    match run.read_best_checkpoint() {
        Some(best) => Ok((run, best?.0)),
        None => {
            eprintln!(
                "note: {} has no {}/ (no validation ran): testing the last checkpoint",
                p.display(),
                crate::run_dir::BEST_CHECKPOINT
            );
            locate_checkpoint(p)
        }
    }
}

/// The env step of the checkpoint in `dir` (its `state.json`), `None` when unreadable.
fn checkpoint_env_step(dir: &Path) -> Option<u64> {
    let bytes = std::fs::read(dir.join("state.json")).ok()?;
    serde_json::from_slice::<crate::run_dir::TrainerState>(&bytes)
        .ok()
        .map(|s| s.env_step)
}

/// A checkpoint's learner and calibration set, as `evaluate` takes them.
pub fn load_checkpoint(
    cfg: &ExperimentConfig,
    dir: &Path,
) -> anyhow::Result<(Box<dyn Learner>, Option<Calibration>)> {
    let mut learner = make_learner(&cfg.learner, cfg.robots.count, cfg.run.seed)?;
    learner.load(&dir.join("learner"))?;
    let calib = Calibration::load(&dir.join(calibration::FILE))?;
    if calib.is_none() {
        eprintln!(
            "note: {} has no {}: calibrating the quantiser on observations recorded with the advisor",
            dir.display(),
            calibration::FILE
        );
    }
    Ok((learner, calib))
}

/// `host-trainer eval`.
/// `sets` change values of the run's config for this test (`section.key=value`, as `train
/// --set`); the weights and the calibration are the checkpoint's.
pub fn eval_command(
    checkpoint: &Path,
    choice: CheckpointChoice,
    sets: &[String],
    opts: &EvalOptions,
    json: bool,
    plot: Option<&Path>,
) -> anyhow::Result<EvalResult> {
    let (run, dir) = locate_test_checkpoint(checkpoint, choice)?;
    let cfg = ExperimentConfig::load(&run.config(), sets)?;
    let env_step = checkpoint_env_step(&dir);
    let finished = run.finished();
    if finished == Some(false) {
        eprintln!(
            "note: {} has no stop reason in its summary.json: its training is still going (or \
             was stopped before its end), so this tests the checkpoint as it is now ({}); a \
             later test may find a newer one",
            run.root.display(),
            env_step.map_or("env step unknown".into(), |s| format!("env step {s}"))
        );
    }
    let (learner, calib) = load_checkpoint(&cfg, &dir)?;
    let _ = parse_key; // the eval uses its own run id and key: robots here are fresh.
    let mut r = evaluate(
        learner.as_ref(),
        &cfg,
        opts,
        calib.as_ref().map(|c| c.samples()),
    )?;
    r.checkpoint = Some(dir.display().to_string());
    r.checkpoint_env_step = env_step;
    r.run_finished = finished;
    r.sets = sets.to_vec();
    if let Some(p) = plot {
        crate::plots::eval_box(p, &r.box_plot_runs(), &cfg.run.name)?;
    }
    print_result(&r, json)?;
    Ok(r)
}

impl EvalResult {
    /// Each run's per-robot and team success for `plots::eval_box` (NaN: no data, left out of
    /// the boxes).
    pub fn box_plot_runs(&self) -> Vec<(Vec<f64>, f64)> {
        let v = |x: Option<f64>| x.unwrap_or(f64::NAN);
        self.per_run
            .iter()
            .map(|r| {
                (
                    r.per_agent_success.iter().map(|x| v(*x)).collect(),
                    v(r.team_success),
                )
            })
            .collect()
    }
}

/// Prints the result as one JSON object or as lines.
pub fn print_result(r: &EvalResult, json: bool) -> anyhow::Result<()> {
    if json {
        // `per_run` stays: `experiment` reads each run's per-robot success for its box plots.
        println!("{}", serde_json::to_string(r)?);
    } else {
        let list = |v: &[Option<f64>]| v.iter().map(|x| pct(*x)).collect::<Vec<_>>().join(", ");
        let num = |v: Option<f64>, unit: &str| {
            v.map(|x| format!("{x:.3}{unit}"))
                .unwrap_or_else(|| "no data".into())
        };
        println!(
            "map {} (start set {:?}), {} robots driven by {}, {} runs of {} steps, attempt limit \
             {} per {}{}",
            r.map,
            r.start_set,
            r.agents,
            r.driver.name(),
            r.runs,
            r.steps_per_run,
            match r.attempt_limit {
                AttemptLimit::Fixed => "500 steps (fixed)",
                AttemptLimit::Path => "scaled with the path beyond 18.75 m (path)",
            },
            r.limit_from.name(),
            match r.attempts {
                Attempts::Repeat => "",
                Attempts::Once => ", one attempt per robot (sim.attempts = once)",
            }
        );
        if let Some(c) = &r.checkpoint {
            let step = r
                .checkpoint_env_step
                .map_or(String::new(), |s| format!(" (env step {s})"));
            let open = if r.run_finished == Some(false) {
                ", of a run without a stop reason (still training, or stopped before its end)"
            } else {
                ""
            };
            println!("checkpoint {c}{step}{open}");
        }
        if !r.sets.is_empty() {
            println!("config changed for this test: {}", r.sets.join(" "));
        }
        println!(
            "median_team_success {}  (per run {})",
            pct(r.median_team_success),
            list(&r.team_success_per_run)
        );
        println!(
            "mean_team_success {}  standard error {}",
            pct(r.mean_team_success),
            r.team_success_stderr.map_or_else(
                || "no data (fewer than two runs with data)".into(),
                |e| format!("{:.1} points", 100.0 * e)
            )
        );
        println!(
            "median_team_success_uncut {}  (attempts cut by the episode limit after a goal \
             not counted)",
            pct(r.median_team_success_uncut)
        );
        println!("per_agent_success {}", list(&r.per_agent_success));
        println!(
            "collisions {}  goals {}  lazy_index {}  mean_path_length {}  mean_time_to_goal {}",
            r.collisions,
            r.goals,
            num(r.lazy_index, ""),
            num(r.mean_path_length, " m"),
            num(r.mean_time_to_goal_s, " s")
        );
        println!(
            "collisions by kind {:?}  by the fatal step's action source {:?}  timeouts {} ({} after a goal)  \
             collision controller triggered in {:.1}% of robot steps, advice when stuck in {:.1}%",
            r.collision_kinds,
            r.collision_sources,
            r.timeouts,
            r.timeouts_after_goal,
            100.0 * r.cc_step_share,
            100.0 * r.stuck_advice_step_share
        );
        println!("robot steps by action source {:?}", r.action_sources);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mean_and_standard_error_of_the_runs_with_data() {
        // 0.2, 0.4, 0.6: mean 0.4, sample variance 0.04, standard error sqrt(0.04 / 3).
        let (m, se) = mean_and_stderr(&[Some(0.2), None, Some(0.6), Some(0.4)]).unwrap();
        assert!((m - 0.4).abs() < 1e-12, "{m}");
        let se = se.unwrap();
        assert!((se - (0.04f64 / 3.0).sqrt()).abs() < 1e-12, "{se}");
        // One run with data: a mean, no error; none: no data.
        assert_eq!(mean_and_stderr(&[None, Some(0.5)]), Some((0.5, None)));
        assert_eq!(mean_and_stderr(&[None]), None);
    }

    #[test]
    fn median_of_odd_and_even_and_no_data() {
        assert_eq!(median(&[Some(0.3), Some(0.1), Some(0.2)]), Some(0.2));
        assert_eq!(
            median(&[Some(0.4), Some(0.1), Some(0.2), Some(0.3)]),
            Some(0.25)
        );
        // Runs without data are left out; none with data: no data, not 0.
        assert_eq!(median(&[None, Some(0.5), None]), Some(0.5));
        assert_eq!(median(&[None, None]), None);
        assert_eq!(median(&[]), None);
        assert_eq!(success(&Tally::default()), None);
        assert_eq!(pct(None), "no data");
        assert_eq!(pct(Some(0.267)), "26.7%");
        assert!("chance".parse::<EvalDriver>().is_err());
        assert_eq!("random".parse::<EvalDriver>(), Ok(EvalDriver::Random));
        assert_eq!("orca".parse::<EvalDriver>(), Ok(EvalDriver::Orca));
        assert_eq!(
            "orca-unicycle".parse::<EvalDriver>(),
            Ok(EvalDriver::OrcaUnicycle)
        );
        // The command line and results.json spell it alike.
        assert_eq!(
            serde_json::to_string(&EvalDriver::OrcaUnicycle).unwrap(),
            "\"orca-unicycle\""
        );
    }

    #[test]
    fn per_robot_policies_refuse_more_robots_than_trained() {
        let cfg = ExperimentConfig::parse(
            "t.toml",
            "[learner]\nalgorithm = \"stapp\"\nhidden = [8]\nbatch = 4\nmemory = 16\n",
            &[],
        )
        .unwrap();
        let learner = make_learner(&cfg.learner, cfg.robots.count, 1).unwrap();
        let opts = EvalOptions {
            map: Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml"),
            start_set: None,
            runs: 1,
            minutes: 0.01,
            seed: None,
            limit_from: LimitFrom::Attempt,
            agents: Some(3),
            driver: EvalDriver::Policy,
            attempt_limit: None,
            prior_map: None,
            snapshots: None,
        };
        let e = evaluate(learner.as_ref(), &cfg, &opts, None)
            .unwrap_err()
            .to_string();
        assert!(e.contains("--agents 3") && e.contains("at most 2"), "{e}");
        // One robot (fewer than trained) runs, on policy 0.
        let one = EvalOptions {
            agents: Some(1),
            ..opts
        };
        let r = evaluate(learner.as_ref(), &cfg, &one, None).unwrap();
        assert_eq!((r.agents, r.per_agent_success.len()), (1, 1));
        assert!(r.policy_accepted);
    }

    /// Four robots of the `circle` scenario under `dir`, driven by ORCA for one run of
    /// `minutes`: a test with goals and no trained policy.
    fn orca_circle(dir: &Path, minutes: f64) -> (ExperimentConfig, Box<dyn Learner>, EvalOptions) {
        let map = dir.join("circle.toml");
        let text = sim_host::scenario::generate(sim_host::scenario::Kind::Circle, 4, 1).unwrap();
        std::fs::write(&map, text).unwrap();
        let cfg = ExperimentConfig::parse(
            "t.toml",
            "[learner]\nhidden = [8]\nbatch = 4\nmemory = 16\n[robots]\ncount = 4\n",
            &[],
        )
        .unwrap();
        let learner = make_learner(&cfg.learner, cfg.robots.count, 1).unwrap();
        let opts = EvalOptions {
            map,
            start_set: Some("crowd".into()),
            runs: 1,
            minutes,
            seed: None,
            limit_from: LimitFrom::Attempt,
            agents: None,
            driver: "orca".parse().unwrap(),
            attempt_limit: None,
            prior_map: Some(false),
            snapshots: None,
        };
        (cfg, learner, opts)
    }

    #[test]
    fn with_one_attempt_each_robot_ends_one_attempt_and_leaves() {
        // ORCA crosses the 4-robot circle in about 30 s; in 1.5 minutes with goal after goal
        // the robots make several attempts each, with `sim.attempts = once` exactly one.
        let dir = tempfile::tempdir().unwrap();
        let (mut cfg, learner, opts) = orca_circle(dir.path(), 1.5);
        let repeat = evaluate(learner.as_ref(), &cfg, &opts, None).unwrap();
        cfg.sim.attempts = Attempts::Once;
        let once = evaluate(learner.as_ref(), &cfg, &opts, None).unwrap();
        assert_eq!(
            (repeat.attempts, once.attempts),
            (Attempts::Repeat, Attempts::Once)
        );
        assert!(
            repeat.per_run[0].team.attempts > 4,
            "{:?}",
            repeat.per_run[0].team
        );
        assert!(repeat.per_run[0].per_agent.iter().all(|t| t.attempts >= 2));
        assert!(once.per_run[0].per_agent.iter().all(|t| t.attempts == 1));
        assert_eq!(once.goals, 4);
        // The step shares count the robots in the world only: every robot's every step with
        // goal after goal, far fewer once they have left; both by action source too.
        let all = 4 * u64::from(repeat.steps_per_run);
        assert_eq!(repeat.per_run[0].robot_steps, all);
        let present = once.per_run[0].robot_steps;
        assert!(present < all / 2, "{present} of {all}");
        assert_eq!(once.action_sources.values().sum::<u64>(), present);
        assert_eq!(repeat.action_sources.values().sum::<u64>(), all);
    }

    #[test]
    fn orca_driver_reports_time_to_goal_and_path_length() {
        // Four robots cross a circle with ORCA: every goal's time and path are counted, and
        // they agree with the bodies' speed (0.12-0.15 m/s, less when giving way).
        let dir = tempfile::tempdir().unwrap();
        let (cfg, learner, opts) = orca_circle(dir.path(), 1.5);
        let r = evaluate(learner.as_ref(), &cfg, &opts, None).unwrap();
        assert_eq!(r.driver, EvalDriver::Orca);
        assert!(r.goals >= 4, "{} goals", r.goals);
        let (t, p) = (r.mean_time_to_goal_s.unwrap(), r.mean_path_length.unwrap());
        // The circle's diameter is 4 m: about 27 s straight across at 0.15 m/s.
        assert!((3.5..6.0).contains(&p), "path {p} m");
        assert!((0.08..=0.151).contains(&(p / t)), "{p} m in {t} s");
        let steps: u64 = r.per_run.iter().map(|x| x.time_to_goal_steps_sum).sum();
        assert!((t - steps as f64 * STEP_S / r.goals as f64).abs() < 1e-9);
        // No goal: no data, never 0 s.
        let short = EvalOptions {
            minutes: 0.05,
            ..opts.clone()
        };
        let r = evaluate(learner.as_ref(), &cfg, &short, None).unwrap();
        assert_eq!((r.goals, r.mean_time_to_goal_s), (0, None));
        // The same test on unicycle commands: its own driver, no collision, every robot across.
        let uni = EvalOptions {
            driver: EvalDriver::OrcaUnicycle,
            ..opts
        };
        let r = evaluate(learner.as_ref(), &cfg, &uni, None).unwrap();
        assert_eq!(r.driver, EvalDriver::OrcaUnicycle);
        assert_eq!(r.collisions, 0);
        assert!(r.goals >= 4, "{} goals", r.goals);
    }

    #[test]
    fn snapshots_picture_the_first_run_at_the_steps_asked() {
        let dir = tempfile::tempdir().unwrap();
        let (cfg, learner, opts) = orca_circle(dir.path(), 0.05); // 12 steps
        let pics = dir.path().join("pics");
        let opts = EvalOptions {
            runs: 2,
            snapshots: Some(Snapshots {
                steps: vec![0, 12],
                dir: pics.clone(),
            }),
            ..opts
        };
        evaluate(learner.as_ref(), &cfg, &opts, None).unwrap();
        let mut names: Vec<String> = std::fs::read_dir(&pics)
            .unwrap()
            .map(|e| e.unwrap().file_name().to_string_lossy().into_owned())
            .collect();
        names.sort();
        assert_eq!(names, ["step-0.png", "step-12.png"]);
        let (a, b) = (
            std::fs::read(pics.join("step-0.png")).unwrap(),
            std::fs::read(pics.join("step-12.png")).unwrap(),
        );
        assert!(a.starts_with(b"\x89PNG\r\n\x1a\n") && b.starts_with(b"\x89PNG"));
        assert_ne!(a, b, "the robots moved in 12 steps");
        // A step beyond the run is refused before anything runs, saying what is accepted.
        let late = EvalOptions {
            snapshots: Some(Snapshots {
                steps: vec![5, 13],
                dir: dir.path().join("late"),
            }),
            ..opts
        };
        let e = evaluate(learner.as_ref(), &cfg, &late, None)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("--snapshot 13: beyond the run's 12 steps (accepted: 0 to 12"),
            "{e}"
        );
        assert!(!dir.path().join("late").exists());
    }

    /// One 5-minute run of `n` robots on the crowd scenario `kind` (seed 1), driven by the
    /// shielded advisor of configs/general.toml on the known map, with `sets` changed.
    fn advisor_crowd(kind: sim_host::scenario::Kind, n: usize, sets: &[&str]) -> EvalResult {
        let dir = tempfile::tempdir().unwrap();
        let map = dir.path().join("scene.toml");
        std::fs::write(&map, sim_host::scenario::generate(kind, n, 1).unwrap()).unwrap();
        let general = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs/general.toml");
        let mut all = vec![
            "run.validate_maps=[]".to_string(),
            format!("robots.count={n}"),
        ];
        all.extend(sets.iter().map(|s| s.to_string()));
        let cfg = ExperimentConfig::load(&general, &all).unwrap();
        let learner = make_learner(&cfg.learner, cfg.robots.count, 1).unwrap();
        let opts = EvalOptions {
            map,
            start_set: Some("crowd".into()),
            runs: 1,
            minutes: 5.0,
            seed: Some(1),
            limit_from: LimitFrom::Attempt,
            agents: None,
            driver: EvalDriver::Advice,
            attempt_limit: None,
            prior_map: Some(true),
            snapshots: None,
        };
        let r = evaluate(learner.as_ref(), &cfg, &opts, None).unwrap();
        eprintln!(
            "{kind:?} {n} {sets:?}: {} goals, {} timeouts, {} collisions",
            r.goals, r.timeouts, r.collisions
        );
        r
    }

    #[test]
    fn passage_priority_lets_more_of_the_advisors_doorway_swap_through() {
        // Eight robots swap rooms through the 1 m door; the same with a robot in the door having
        // priority over robots outside it (`collision.passage_reach`, docs/agent-core.md
        // "Stand-offs in crowds").
        let door = sim_host::scenario::Kind::Doorway;
        let off = advisor_crowd(door, 8, &[]);
        let on = advisor_crowd(door, 8, &["agent.collision.passage_reach=2"]);
        // Measured: 23 goals and 6 step limits (79.3 %) without, 27 and 3 (90.0 %) with it.
        assert_eq!((off.collisions, on.collisions), (0, 0));
        assert!(on.goals > off.goals && on.timeouts < off.timeouts);
        assert!(
            on.median_team_success >= Some(0.85),
            "{:?}",
            on.median_team_success
        );
    }

    #[test]
    fn closing_only_in_the_open_keeps_the_papers_test_in_the_corridor() {
        // `collision.closing_only` with `closing_only_reach = 4`: the 2 m corridor is narrow
        // everywhere, so its run is the paper's rule exactly; the circle's open room has no narrow
        // place, so its run is closing_only's exactly (docs/agent-core.md, "Stand-offs in crowds").
        use sim_host::scenario::Kind;
        let only = "agent.collision.closing_only=true";
        let open = [only, "agent.collision.closing_only_reach=4"];
        let key = |r: &EvalResult| (r.goals, r.timeouts, r.collisions);
        let paper = advisor_crowd(Kind::Corridor, 16, &[]);
        let everywhere = advisor_crowd(Kind::Corridor, 16, &[only]);
        let in_the_open = advisor_crowd(Kind::Corridor, 16, &open);
        // Measured: 16 goals and 25 step limits with the paper's rule and in the open, 13 and 27
        // with closing_only everywhere.
        assert_eq!(key(&in_the_open), key(&paper));
        assert_ne!(key(&everywhere), key(&paper));
        let paper = advisor_crowd(Kind::Circle, 16, &[]);
        let everywhere = advisor_crowd(Kind::Circle, 16, &[only]);
        let in_the_open = advisor_crowd(Kind::Circle, 16, &open);
        // Measured: 50 goals and 6 step limits with the paper's rule, 55 and 2 with either.
        assert_eq!(key(&in_the_open), key(&everywhere));
        assert!(everywhere.goals > paper.goals && everywhere.timeouts < paper.timeouts);
        assert_eq!(everywhere.collisions, 0);
    }

    #[test]
    fn min_beam_and_its_bearing() {
        let mut r = [3.5f32; shared::N_BEAMS];
        r[3] = 0.4; // 45 degrees left
        r[20] = 0.2; // 300 degrees = 60 degrees right
        assert_eq!(min_beam(&r), (0.2, -60.0));
        r[12] = 0.1; // straight behind
        assert_eq!(min_beam(&r), (0.1, -180.0));
        r[0] = 0.05;
        assert_eq!(min_beam(&r), (0.05, 0.0));
    }

    #[test]
    fn collision_counts_by_kind_and_source() {
        let trace = |source| StepTrace {
            step: 0,
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
            action: 2,
            source,
            policy_action: Some(2),
            advised_action: 2,
            cc_triggered: false,
            min_beam: 0.2,
            min_beam_deg: 0.0,
            neighbour_dist: f32::INFINITY,
        };
        let rec = |kind, before: Vec<StepTrace>| CollisionRecord {
            run: 0,
            step: 1,
            robot: 0,
            kind,
            other: None,
            x: 0.0,
            y: 0.0,
            before,
        };
        let log = vec![
            rec("wall", vec![trace("collision_controller"), trace("policy")]),
            rec("wall", vec![trace("policy")]),
            rec("robot", vec![trace("collision_controller")]),
            rec("robot", vec![]),
        ];
        let kinds = count_by(&log, |c| c.kind);
        assert_eq!((kinds["wall"], kinds["robot"]), (2, 2));
        let src = count_by(&log, |c| c.source());
        assert_eq!(
            (src["policy"], src["collision_controller"], src["unknown"]),
            (2, 1, 1)
        );
    }
}
