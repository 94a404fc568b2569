//! The experiment config: one TOML file per experiment (`configs/env1.toml`, `configs/env2.toml`).
//!
//! Sections: `[run]`, `[map]` (with `[map.phase1]`), `[robots]`, `[sim]` (sim-host's `SimConfig`),
//! `[agent]` (agent-core's `AgentConfig`), `[learner]` (the learners' `LearnerConfig`) and
//! `[broadcast]`. Every key is optional and has the default documented here (and in
//! `docs/trainer.md`); unknown keys are errors. CLI flags and `--set section.key=value` override the
//! file; the resolved config is written to `runs/<name>/config.toml`.
//!
//! A bad file is reported as `FILE line L, field SECTION.KEY: what was wrong (what is accepted)`.

use crate::global_map::MapConfig;
use crate::learner::LearnerConfig;
use serde::{Deserialize, Serialize};
use sim_host::generate::{GeneratorConfig, WorldSchedule};
use sim_host::SimConfig;
use std::path::{Path, PathBuf};

/// Lockstep or free-running (docs/architecture.md, "Lockstep").
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Mode {
    /// The sim waits for the trainer's heartbeat after every step: bit-reproducible runs.
    #[default]
    Lockstep,
    /// Sim and trainer each at their own pace, like the paper's cloud.
    FreeRunning,
}

/// Where the sim runs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum Process {
    /// `sim-host serve` as a child process, frames over iceoryx2 (the default).
    #[default]
    Separate,
    /// The sim on a thread of this process, frames over `transport::mem_pair()`.
    InProcess,
}

/// Which checkpoint a test uses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum CheckpointChoice {
    /// `checkpoint-best/`: the best validation score (the last checkpoint when the run has none).
    #[default]
    Best,
    /// `checkpoint/`: the last one (the one `--resume` continues from).
    Last,
}

impl CheckpointChoice {
    /// The config / command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            CheckpointChoice::Best => "best",
            CheckpointChoice::Last => "last",
        }
    }
}

impl std::str::FromStr for CheckpointChoice {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        [CheckpointChoice::Best, CheckpointChoice::Last]
            .into_iter()
            .find(|c| c.name() == s)
            .ok_or_else(|| {
                format!(
                    "{s:?}: `best` (the best validation score) or `last` (the last checkpoint) \
                     accepted"
                )
            })
    }
}

/// Validation seeds are `run.seed + VALIDATION_SEED_OFFSET + k`; the tests use `run.seed + 1000 +
/// k` with `k < run.eval_runs`, so the two never share a seed (`validate` keeps
/// `eval_runs` below the gap).
pub const VALIDATION_SEED_OFFSET: u64 = 500_000;

/// Which carrier a separate-process run uses between the trainer and the robots' side.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum TransportKind {
    /// iceoryx2 shared memory: the sim is a child process on this machine (the default).
    #[default]
    Iceoryx2,
    /// Zenoh over TCP: the trainer listens on `run.zenoh_listen` and waits for the robot hosts of
    /// `run.robot_hosts`, started by hand on their machines (docs/transport.md, "Zenoh").
    Zenoh,
}

/// What the trainer does when a robot host of a Zenoh run goes silent or away.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum HostLost {
    /// Keep waiting for it: the lockstep run stands still until it reports again.
    #[default]
    Wait,
    /// Drop it from the run and go on with the others (its robots' transitions are missing).
    Continue,
}

/// `[run]`: what, how long, and where.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RunConfig {
    /// Run name: the directory `runs_dir/<name>/`.
    pub name: String,
    /// Seed of everything (sim, robots' exploration, learner).
    pub seed: u64,
    /// Wall-clock training budget in minutes (the main job's default: a few minutes).
    pub budget_minutes: f64,
    /// Stop after this many environment steps as well (0: no step limit).
    pub budget_steps: u64,
    pub mode: Mode,
    /// Lockstep: release the sim for step t+1 before the learner's updates of step t, so the sim
    /// steps while the learner trains. Only on steps that send nothing else down (no policy, map
    /// tiles or answer to an update request, no robot host joining): the sim sees the same frames
    /// in the same order, so the run's results are the same either way; only the wall time differs.
    pub release_before_update: bool,
    /// Free-running: seconds between sim steps (0.25 = real time, the robots' control period;
    /// 0 = as fast as it can, which a slower trainer cannot keep up with).
    pub free_running_period_s: f64,
    pub process: Process,
    /// Parent directory of run directories.
    pub runs_dir: PathBuf,
    /// Checkpoint every this many environment steps (and at the end, and on Ctrl-C).
    pub checkpoint_every_steps: u64,
    /// Evaluate at the end of training (paper protocol, see `[run] eval_*`).
    pub eval_at_end: bool,
    /// Evaluation runs (paper Sec. V-B: 5).
    pub eval_runs: u32,
    /// Minutes of simulated time per evaluation run (paper: 5 min = 1200 steps of 0.25 s).
    pub eval_minutes: f64,
    /// Write plots at the end.
    pub plots: bool,
    /// Seconds between rows of progress.csv.
    pub progress_every_s: f64,
    /// Free-running: a sim silent this many seconds counts as gone. A killed sim is noticed at
    /// once from its iceoryx2 node state (or the thread's end in-process).
    pub peer_timeout_s: f64,
    /// When the sim process dies: `true` waits for it to come back, `false` saves and exits.
    pub wait_for_sim: bool,
    /// The carrier of a separate-process run (`iceoryx2` or `zenoh`).
    pub transport: TransportKind,
    /// Zenoh: the endpoint the trainer listens on, `tcp/<address>:<port>` or (mutual TLS)
    /// `tls/<address>:<port>`.
    pub zenoh_listen: String,
    /// Zenoh over `tls/`: the run's CA certificate (PEM); robot hosts' certificates must be
    /// signed by it. Empty: no TLS (docs/transport.md, "TLS").
    pub zenoh_tls_ca: PathBuf,
    /// Zenoh over `tls/`: the trainer's certificate (PEM, signed by the CA, naming the address the
    /// robot hosts connect to).
    pub zenoh_tls_cert: PathBuf,
    /// Zenoh over `tls/`: the trainer's private key (PEM, readable by its owner only).
    pub zenoh_tls_key: PathBuf,
    /// Zenoh: the robot hosts the trainer waits for; each runs `sim-serve --host NAME`.
    pub robot_hosts: Vec<String>,
    /// Zenoh: a host silent for `peer_timeout_s` (or disconnected) is waited for (`wait`) or
    /// dropped (`continue`).
    pub host_lost: HostLost,
    /// Validate every this many environment steps (0: never): a short in-process test of the
    /// current quantised policy (`validate_runs` runs of `validate_minutes`, seeds disjoint from
    /// the tests'); the best-scoring policy is kept in `checkpoint-best/` (docs/trainer.md).
    pub validate_every_steps: u64,
    /// Validation runs per map and validation.
    pub validate_runs: u32,
    /// Minutes of simulated time per validation run (0.25 s steps).
    pub validate_minutes: f64,
    /// Maps to validate on (relative paths like `map.path`); empty: the training map.
    pub validate_maps: Vec<PathBuf>,
    /// Which checkpoint the test at the end of training uses: `best` or `last`.
    pub test_checkpoint: CheckpointChoice,
    /// Start a fresh run's learner from a trained model (a run directory, e.g. `models/general`,
    /// or a checkpoint directory; relative to the working directory): fine-tuning.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub init_from: Option<PathBuf>,
}

impl Default for RunConfig {
    fn default() -> Self {
        RunConfig {
            name: "run".into(),
            seed: 1,
            budget_minutes: 3.0,
            budget_steps: 0,
            mode: Mode::Lockstep,
            release_before_update: true,
            free_running_period_s: 0.25,
            process: Process::Separate,
            runs_dir: PathBuf::from("runs"),
            checkpoint_every_steps: 5000,
            eval_at_end: true,
            eval_runs: 5,
            eval_minutes: 5.0,
            plots: true,
            progress_every_s: 5.0,
            peer_timeout_s: 1.0,
            wait_for_sim: false,
            transport: TransportKind::Iceoryx2,
            zenoh_listen: "tcp/127.0.0.1:7447".to_string(),
            zenoh_tls_ca: PathBuf::new(),
            zenoh_tls_cert: PathBuf::new(),
            zenoh_tls_key: PathBuf::new(),
            robot_hosts: Vec::new(),
            host_lost: HostLost::Wait,
            validate_every_steps: 2000,
            validate_runs: 5,
            validate_minutes: 2.0,
            validate_maps: Vec::new(),
            test_checkpoint: CheckpointChoice::Best,
            init_from: None,
        }
    }
}

/// `[map]`: the environment and the cloud's Phase 1 map.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapSection {
    /// Map file: TOML map or ROS map_server YAML (relative paths: from the config file's directory,
    /// then from the working directory).
    pub path: PathBuf,
    /// Phase 1 parameters.
    pub phase1: MapConfig,
    /// `[map.generator]`: train on generated worlds, a new one every `every_episodes` episodes
    /// (`sim_host::generate::schedule`); `path` is then the map of the end-of-training evaluation.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub generator: Option<GeneratorConfig>,
    /// Send the known map (the map file's geometry, `crate::prior_map`) to the robots instead of
    /// the learned Phase 1 map, and let them plan over it (`agent.advice.global_plan` is then on).
    /// false = the paper (the learned map). Deviation, docs/trainer.md.
    pub prior: bool,
}

impl Default for MapSection {
    fn default() -> Self {
        MapSection {
            path: PathBuf::from("maps/env1.toml"),
            phase1: MapConfig::default(),
            generator: None,
            prior: false,
        }
    }
}

/// `[robots]`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RobotsConfig {
    /// Number of robots (paper: 2).
    pub count: usize,
}

impl Default for RobotsConfig {
    fn default() -> Self {
        RobotsConfig { count: 2 }
    }
}

/// `[broadcast]`: what the cloud sends down (Algorithm 2, lines 15-19; Algorithm 1, line 16).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct BroadcastConfig {
    /// Send the actor every this many trainer steps (Algorithm 2, line 17: 20).
    pub policy_every_steps: u64,
    /// Send the 2D map every this many trainer steps (Algorithm 2, line 15: 200).
    pub map_every_steps: u64,
    /// Answer a robot's update request (after a collision, Algorithm 1 line 16) at once.
    pub on_request: bool,
    /// Observations kept to calibrate the quantiser's activation scales.
    pub calib_samples: usize,
    /// Error-compensating rounding of the broadcast policy (`shared::quant::quantize_with_scratch`,
    /// docs/quantisation.md); `false` = nearest rounding, cheaper for 512-wide layers.
    pub error_compensating: bool,
}

impl Default for BroadcastConfig {
    fn default() -> Self {
        BroadcastConfig {
            policy_every_steps: 20,
            map_every_steps: 200,
            on_request: true,
            calib_samples: 256,
            error_compensating: true,
        }
    }
}

/// One experiment.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ExperimentConfig {
    pub run: RunConfig,
    pub map: MapSection,
    pub robots: RobotsConfig,
    pub sim: SimConfig,
    /// agent-core's `AgentConfig`, its parts as sub-tables (`[agent.advice]`, `[agent.shield]`,
    /// ...); `robot_id`, `run_id` and the key are set per robot by the run. Its `world` is
    /// `sim.world()` (a file cannot set `[agent.world]`).
    pub agent: agent_core::AgentConfig,
    pub learner: LearnerConfig,
    pub broadcast: BroadcastConfig,
}

/// A config error that names the file, line and field.
#[derive(Debug, thiserror::Error)]
#[error("{file} line {line}, field {field}: {message}")]
pub struct ConfigError {
    pub file: String,
    pub line: usize,
    pub field: String,
    pub message: String,
}

impl ExperimentConfig {
    /// The trainer's Zenoh TLS files (`run.zenoh_tls_*`), if set.
    pub fn zenoh_tls(&self) -> Option<transport::zenoh::TlsFiles> {
        (!self.run.zenoh_tls_ca.as_os_str().is_empty()).then(|| transport::zenoh::TlsFiles {
            ca: self.run.zenoh_tls_ca.clone(),
            cert: self.run.zenoh_tls_cert.clone(),
            key: self.run.zenoh_tls_key.clone(),
        })
    }

    /// Reads `path`, applies `overrides` (`section.key=value`, value in TOML syntax; a bare word
    /// is taken as a string), checks ranges, and resolves the map path.
    pub fn load(path: &Path, overrides: &[String]) -> anyhow::Result<ExperimentConfig> {
        let text = std::fs::read_to_string(path)
            .map_err(|e| anyhow::anyhow!("{}: cannot read the config: {e}", path.display()))?;
        let mut cfg = Self::parse(&path.display().to_string(), &text, overrides)?;
        cfg.map.path = resolve_relative(path, &cfg.map.path);
        for (k, m) in cfg.run.validate_maps.iter_mut().enumerate() {
            *m = resolve_relative(path, m);
            if !m.exists() {
                return Err(ConfigError {
                    file: path.display().to_string(),
                    line: find_key_line(&text, "run.validate_maps").unwrap_or(0),
                    field: format!("run.validate_maps[{k}]"),
                    message: format!(
                        "{}: no such map file (a TOML map or ROS map_server YAML, relative to the \
                         config file or the working directory)",
                        m.display()
                    ),
                }
                .into());
            }
        }
        Ok(cfg)
    }

    /// Parses TOML text (`file` names it in errors).
    pub fn parse(file: &str, text: &str, overrides: &[String]) -> anyhow::Result<ExperimentConfig> {
        let mut value: toml::Table = text
            .parse::<toml::Table>()
            .map_err(|e| located(file, text, &e))?;
        for o in overrides {
            apply_override(&mut value, o).map_err(|m| ConfigError {
                file: "--set".into(),
                line: 0,
                field: o.clone(),
                message: m,
            })?;
        }
        // The robots' world facts are `[sim]`'s: an `[agent.world]` would state them twice.
        if let Some(agent) = value.get("agent").and_then(|a| a.as_table()) {
            sim_host::config::check_agent_table(agent, "agent").map_err(|message| ConfigError {
                file: file.into(),
                line: text
                    .lines()
                    .position(|l| l.trim().starts_with("[agent.world"))
                    .map(|i| i + 1)
                    .or_else(|| find_key_line(text, "agent.world"))
                    .unwrap_or(0),
                field: "agent.world".into(),
                message,
            })?;
        }
        // Without overrides, deserialise the file itself so spans point into it; with them, the
        // re-serialised merged table (errors then name that resolved text's lines).
        let mut cfg: ExperimentConfig = if overrides.is_empty() {
            toml::from_str(text).map_err(|e| located(file, text, &e))?
        } else {
            let merged = toml::to_string(&value)?;
            toml::from_str(&merged).map_err(|e| {
                located(
                    &format!("{file} with --set overrides (resolved)"),
                    &merged,
                    &e,
                )
            })?
        };
        // The known map is what the robots' global planning runs on.
        cfg.agent.advice.global_plan |= cfg.map.prior;
        // The robots take the world's facts from the sim (one definition each).
        cfg.agent.world = cfg.sim.world();
        // The cloud's Phase 1 map is in the robots' cells, with their counters and the lidar's range.
        cfg.map.phase1.follow(&cfg.agent.map, cfg.sim.lidar.range);
        cfg.validate().map_err(|(field, message)| ConfigError {
            file: file.into(),
            line: find_key_line(text, &field).unwrap_or(0),
            field,
            message,
        })?;
        Ok(cfg)
    }

    /// Range checks serde cannot do. Returns (field, message).
    pub fn validate(&self) -> Result<(), (String, String)> {
        let e = |f: &str, m: &str| Err((f.to_string(), m.to_string()));
        if self.robots.count == 0 || self.robots.count > 64 {
            return e("robots.count", "must be between 1 and 64");
        }
        if !(self.run.budget_minutes.is_finite() && self.run.budget_minutes > 0.0) {
            return e("run.budget_minutes", "must be a positive number of minutes");
        }
        if self.broadcast.policy_every_steps == 0 {
            return e("broadcast.policy_every_steps", "must be at least 1");
        }
        if self.broadcast.map_every_steps == 0 {
            return e("broadcast.map_every_steps", "must be at least 1");
        }
        if self.run.eval_runs == 0 {
            return e("run.eval_runs", "must be at least 1");
        }
        if !(self.run.eval_minutes.is_finite() && self.run.eval_minutes > 0.0) {
            return e("run.eval_minutes", "must be a positive number of minutes");
        }
        if self.run.checkpoint_every_steps == 0 {
            return e("run.checkpoint_every_steps", "must be at least 1");
        }
        if self.run.validate_runs == 0 {
            return e("run.validate_runs", "must be at least 1");
        }
        if !(self.run.validate_minutes.is_finite() && self.run.validate_minutes > 0.0) {
            return e(
                "run.validate_minutes",
                "must be a positive number of minutes",
            );
        }
        if self.run.eval_runs as u64 + 1000 >= VALIDATION_SEED_OFFSET
            || self.run.validate_runs as u64 >= VALIDATION_SEED_OFFSET
        {
            return e(
                "run.eval_runs",
                "with run.validate_runs: must stay below 499000 so test and validation seeds \
                 stay disjoint",
            );
        }
        if !(self.agent.map.cell_m.is_finite() && self.agent.map.cell_m > 0.0) {
            return e("agent.map.cell_m", "must be a positive number of metres");
        }
        if !(self.agent.explore.decay > 0.0 && self.agent.explore.decay <= 1.0) {
            return e("agent.explore.decay", "must be in (0, 1]");
        }
        if !(0.0..=1.0).contains(&self.agent.explore.eps0) {
            return e("agent.explore.eps0", "must be a probability in [0, 1]");
        }
        if self.run.transport == TransportKind::Zenoh {
            transport::zenoh::check_endpoint(&self.run.zenoh_listen)
                .map_err(|m| ("run.zenoh_listen".to_string(), m))?;
            if self.run.robot_hosts.is_empty() {
                return e(
                    "run.robot_hosts",
                    "must name at least one robot host with run.transport = \"zenoh\", \
                     e.g. [\"h0\", \"h1\"]",
                );
            }
            for h in &self.run.robot_hosts {
                transport::zenoh::check_host(h).map_err(|m| ("run.robot_hosts".to_string(), m))?;
            }
            let mut sorted = self.run.robot_hosts.clone();
            sorted.sort();
            sorted.dedup();
            if sorted.len() != self.run.robot_hosts.len() {
                return e("run.robot_hosts", "names a host twice: every name once");
            }
            if self.run.process == Process::InProcess {
                return e(
                    "run.transport",
                    "\"zenoh\" needs run.process = \"separate\" (the robot hosts are other processes)",
                );
            }
            let tls = transport::zenoh_tls::is_tls(&self.run.zenoh_listen);
            let files = [
                &self.run.zenoh_tls_ca,
                &self.run.zenoh_tls_cert,
                &self.run.zenoh_tls_key,
            ];
            if tls && files.iter().any(|f| f.as_os_str().is_empty()) {
                return e(
                    "run.zenoh_tls_ca",
                    "a tls/ endpoint in run.zenoh_listen needs run.zenoh_tls_ca, run.zenoh_tls_cert \
                     and run.zenoh_tls_key (PEM files)",
                );
            }
            if !tls && files.iter().any(|f| !f.as_os_str().is_empty()) {
                return e(
                    "run.zenoh_tls_ca",
                    "TLS files are set but run.zenoh_listen is not tls/<address>:<port>: use a \
                     tls/ endpoint or leave run.zenoh_tls_ca, _cert and _key empty",
                );
            }
        }
        if let Some(g) = &self.map.generator {
            g.validate()
                .map_err(|(f, m)| (format!("map.generator.{f}"), m))?;
        }
        self.sim.validate().map_err(|m| {
            let field = m.split(':').next().unwrap_or("sim").to_string();
            (field, m)
        })?;
        self.learner.validate().map_err(|m| {
            let m = m.to_string();
            let field = m.split([':', ' ']).next().unwrap_or("learner").to_string();
            (field, m)
        })?;
        Ok(())
    }

    /// The resolved config as TOML (saved as `runs/<name>/config.toml`). `agent.world` is left
    /// out: it is `[sim]`'s facts, written there.
    pub fn to_toml(&self) -> anyhow::Result<String> {
        let text = toml::to_string(self)?;
        // `[agent.world]` holds scalars only: its block ends at the next table header.
        let mut in_world = false;
        let body: String = text
            .split_inclusive('\n')
            .filter(|l| {
                if l.starts_with('[') {
                    in_world = l.trim_end() == "[agent.world]";
                }
                !in_world
            })
            .collect();
        Ok(format!(
            "# Resolved experiment config (file + CLI overrides), written by host-trainer.\n{body}"
        ))
    }

    /// The generated worlds of training (`[map.generator]`), if any.
    pub fn worlds(&self) -> Option<WorldSchedule> {
        let g = self.map.generator.as_ref()?;
        // validate() has checked the config; a config built in code that skipped it gets none.
        WorldSchedule::new(g, self.sim.episode_steps).ok()
    }

    /// Simulated steps of one evaluation run (0.25 s control period: 5 min = 1200 steps).
    pub fn eval_steps(&self) -> u32 {
        (self.run.eval_minutes * 60.0 / 0.25).round() as u32
    }
}

/// A map path relative to the config: tried next to the config file (and its parent, for
/// `configs/../maps`), then as given (relative to the working directory).
fn resolve_relative(config: &Path, p: &Path) -> PathBuf {
    if p.is_absolute() || p.exists() {
        return p.to_path_buf();
    }
    let dir = config.parent().unwrap_or(Path::new("."));
    for base in [dir.to_path_buf(), dir.join("..")] {
        let c = base.join(p);
        if c.exists() {
            return c;
        }
    }
    p.to_path_buf()
}

/// Turns a toml error into "file line L, field F: message".
fn located(file: &str, text: &str, e: &toml::de::Error) -> anyhow::Error {
    let (line, field) = match e.span() {
        Some(span) => {
            let line = text[..span.start.min(text.len())].matches('\n').count() + 1;
            (line, field_at(text, line))
        }
        None => (0, String::from("?")),
    };
    ConfigError {
        file: file.into(),
        line,
        field,
        message: e.message().trim().to_string(),
    }
    .into()
}

/// The dotted name of the key on line `line` (1-based): the last `[table]` above it plus the key.
fn field_at(text: &str, line: usize) -> String {
    let mut table = String::new();
    let mut key = String::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            table = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        }
        if i + 1 == line {
            if let Some((k, _)) = t.split_once('=') {
                key = k.trim().trim_matches('"').to_string();
            }
            break;
        }
    }
    match (table.is_empty(), key.is_empty()) {
        (true, _) => key,
        (false, true) => table,
        (false, false) => format!("{table}.{key}"),
    }
}

/// Line of `section.key` in the text, if written there.
fn find_key_line(text: &str, field: &str) -> Option<usize> {
    let (table, key) = field.rsplit_once('.')?;
    let mut cur = String::new();
    for (i, l) in text.lines().enumerate() {
        let t = l.trim();
        if t.starts_with('[') {
            cur = t.trim_matches(|c| c == '[' || c == ']').trim().to_string();
        } else if cur == table && t.split_once('=').map(|(k, _)| k.trim()) == Some(key) {
            return Some(i + 1);
        }
    }
    None
}

/// `a.b.c=value`: sets a nested key. The value is parsed as TOML (`3`, `true`, `"x"`, `[1, 2]`);
/// anything that does not parse is taken as a string.
pub fn apply_override(root: &mut toml::Table, o: &str) -> Result<(), String> {
    let (path, raw) = o
        .split_once('=')
        .ok_or_else(|| "expected section.key=value (e.g. learner.batch=64)".to_string())?;
    let value: toml::Value = format!("v = {}", raw.trim())
        .parse::<toml::Table>()
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(raw.trim().to_string()));
    let keys: Vec<&str> = path.trim().split('.').collect();
    if keys.iter().any(|k| k.is_empty()) {
        return Err("empty key in the dotted path".into());
    }
    let mut t = root;
    for k in &keys[..keys.len() - 1] {
        let entry = t
            .entry(k.to_string())
            .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        t = entry
            .as_table_mut()
            .ok_or_else(|| format!("{k} is not a table"))?;
    }
    t.insert(keys[keys.len() - 1].to_string(), value);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn empty_file_gives_the_defaults_and_round_trips() {
        let c = ExperimentConfig::parse("x.toml", "", &[]).unwrap();
        assert_eq!(c, ExperimentConfig::default());
        assert_eq!(c.broadcast.policy_every_steps, 20);
        assert_eq!(c.broadcast.map_every_steps, 200);
        assert_eq!(c.eval_steps(), 1200);
        let s = c.to_toml().unwrap();
        assert_eq!(ExperimentConfig::parse("y.toml", &s, &[]).unwrap(), c);
    }

    #[test]
    fn zenoh_runs_need_hosts_and_an_endpoint_and_say_what_is_accepted() {
        let parse = |sets: &[&str]| {
            let v: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
            ExperimentConfig::parse("z.toml", "", &v).map_err(|e| format!("{e:#}"))
        };
        let c = parse(&[
            "run.transport=\"zenoh\"",
            "run.robot_hosts=[\"h0\", \"h1\"]",
        ])
        .unwrap();
        assert_eq!(c.run.transport, TransportKind::Zenoh);
        assert_eq!(c.run.host_lost, HostLost::Wait);
        let e = parse(&["run.transport=\"zenoh\""]).unwrap_err();
        assert!(
            e.contains("run.robot_hosts") && e.contains("at least one"),
            "{e}"
        );
        let e = parse(&[
            "run.transport=\"zenoh\"",
            "run.robot_hosts=[\"h0\"]",
            "run.zenoh_listen=\"127.0.0.1:7447\"",
        ])
        .unwrap_err();
        assert!(
            e.contains("run.zenoh_listen") && e.contains("tcp/<address>:<port>"),
            "{e}"
        );
        let e = parse(&["run.transport=\"zenoh\"", "run.robot_hosts=[\"a/b\"]"]).unwrap_err();
        assert!(
            e.contains("run.robot_hosts") && e.contains("letters"),
            "{e}"
        );
        let e = parse(&["run.transport=\"zenoh\"", "run.robot_hosts=[\"a\", \"a\"]"]).unwrap_err();
        assert!(e.contains("twice"), "{e}");
        let e = parse(&[
            "run.transport=\"zenoh\"",
            "run.robot_hosts=[\"a\"]",
            "run.process=\"in-process\"",
        ])
        .unwrap_err();
        assert!(e.contains("run.transport") && e.contains("separate"), "{e}");
        assert!(parse(&["run.host_lost=\"later\""]).is_err());
        // TLS: a tls/ endpoint needs all three files, and the files need a tls/ endpoint.
        let zenoh = ["run.transport=\"zenoh\"", "run.robot_hosts=[\"h0\"]"];
        let tls = ["run.zenoh_listen=\"tls/0.0.0.0:7447\""];
        let files = [
            "run.zenoh_tls_ca=\"ca.pem\"",
            "run.zenoh_tls_cert=\"trainer.pem\"",
            "run.zenoh_tls_key=\"trainer.key\"",
        ];
        let c = parse(&[&zenoh[..], &tls[..], &files[..]].concat()).unwrap();
        let f = c.zenoh_tls().unwrap();
        assert_eq!(f.key, std::path::PathBuf::from("trainer.key"));
        let e = parse(&[&zenoh[..], &tls[..], &files[..2]].concat()).unwrap_err();
        assert!(e.contains("run.zenoh_tls_key") && e.contains("PEM"), "{e}");
        let e = parse(&[&zenoh[..], &files[..]].concat()).unwrap_err();
        assert!(e.contains("tls/<address>:<port>"), "{e}");
        assert!(parse(&zenoh).unwrap().zenoh_tls().is_none());
    }

    #[test]
    fn known_map_turns_on_global_planning() {
        let c = ExperimentConfig::parse("x.toml", "", &["map.prior=true".into()]).unwrap();
        assert!(c.map.prior && c.agent.advice.global_plan);
        let c = ExperimentConfig::parse("x.toml", "[map]\nprior = false\n", &[]).unwrap();
        assert!(!c.map.prior && !c.agent.advice.global_plan);
    }

    #[test]
    fn agent_parts_are_sub_tables_and_the_world_is_the_sims() {
        let text = "[sim]\nepisode_steps = 300\n\n[agent.shield]\non = true\n\n\
                    [agent.explore]\ndecay = 0.97\n";
        let c =
            ExperimentConfig::parse("a.toml", text, &["agent.collision.on=false".into()]).unwrap();
        assert!(c.agent.shield.on && !c.agent.collision.on);
        assert_eq!(c.agent.explore.decay, 0.97);
        assert_eq!(c.agent.world, c.sim.world());
        assert_eq!(c.agent.world.episode_steps, 300);
        // The saved config states each world fact once (in [sim]) and loads as it was.
        let saved = c.to_toml().unwrap();
        assert!(!saved.contains("[agent.world]"), "{saved}");
        let at = |t: &str| saved.find(t).unwrap_or_else(|| panic!("{t} in {saved}"));
        assert!(at("[run]") < at("[sim]") && at("[sim]") < at("[agent]"));
        assert!(
            at("[agent.advice]") < at("[agent.shield]") && at("[agent.shield]") < at("[learner]")
        );
        assert_eq!(ExperimentConfig::parse("s.toml", &saved, &[]).unwrap(), c);
        // A world fact under [agent] is an error that says where it belongs.
        let e = ExperimentConfig::parse("w.toml", "[agent.world]\nmax_range = 2.0\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("w.toml line 1, field agent.world:") && e.contains("sim.lidar.range"),
            "{e}"
        );
        let e = ExperimentConfig::parse("w.toml", "", &["agent.world.episode_steps=9".into()])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("agent.world") && e.contains("sim.episode_steps"),
            "{e}"
        );
        // A flat key of a part is an unknown field.
        let e = ExperimentConfig::parse("f.toml", "[agent]\nexplore_decay = 0.9\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("f.toml line 2, field agent.explore_decay:"),
            "{e}"
        );
    }

    #[test]
    fn the_clouds_map_follows_the_robots_cells_and_the_lidar() {
        let c = ExperimentConfig::parse(
            "m.toml",
            "[agent.map]\ncell_m = 0.1\nc_o = 40\n",
            &["sim.lidar.range=3.0".into()],
        )
        .unwrap();
        let p = &c.map.phase1;
        assert_eq!((p.cell_m, p.c_o, p.max_range_m), (0.1, 40, 3.0));
        let d = ExperimentConfig::parse("d.toml", "", &[]).unwrap();
        assert_eq!(d.map.phase1, crate::global_map::MapConfig::default());
        // Stating it under [map.phase1] too is an unknown field there.
        let e = ExperimentConfig::parse("m.toml", "[map.phase1]\ncell_m = 0.1\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.phase1.cell_m"), "{e}");
    }

    #[test]
    fn every_config_and_the_committed_model_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let mut n = 0;
        for e in std::fs::read_dir(root.join("configs")).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                ExperimentConfig::load(&p, &[]).unwrap_or_else(|e| panic!("{e:#}"));
                n += 1;
            }
        }
        assert!(n >= 4, "{n} configs");
        // A model's paths are relative to the repository root (where `eval` runs): parse only.
        let p = root.join("models/general/config.toml");
        let text = std::fs::read_to_string(&p).unwrap();
        let c = ExperimentConfig::parse("models/general/config.toml", &text, &[])
            .unwrap_or_else(|e| panic!("{e:#}"));
        assert!(c.agent.shield.on && c.agent.advice.global_plan);
    }

    #[test]
    fn unknown_keys_name_file_line_and_field() {
        let text = "[run]\nseed = 3\n\n[robots]\ncont = 2\n";
        let e = ExperimentConfig::parse("env.toml", text, &[])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("env.toml line 5, field robots.cont:"), "{e}");
        assert!(e.contains("count"), "lists what is accepted: {e}");
    }

    #[test]
    fn wrong_types_and_enum_values_are_located() {
        let e = ExperimentConfig::parse("a.toml", "[run]\nname = \"a\"\nseed = \"one\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("a.toml line 3, field run.seed:"), "{e}");
        let e = ExperimentConfig::parse("a.toml", "[run]\nmode = \"fast\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2, field run.mode") && e.contains("lockstep"),
            "{e}"
        );
    }

    #[test]
    fn range_errors_name_the_field() {
        let e = ExperimentConfig::parse("b.toml", "[robots]\ncount = 0\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("b.toml line 2, field robots.count: must be"),
            "{e}"
        );
    }

    #[test]
    fn validation_fields_are_checked() {
        let c = ExperimentConfig::parse("v.toml", "", &[]).unwrap();
        assert_eq!(
            (
                c.run.validate_every_steps,
                c.run.validate_runs,
                c.run.test_checkpoint
            ),
            (2000, 5, CheckpointChoice::Best)
        );
        let e = ExperimentConfig::parse("v.toml", "[run]\nvalidate_runs = 0\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("v.toml line 2, field run.validate_runs: must be"),
            "{e}"
        );
        let e = ExperimentConfig::parse("v.toml", "[run]\n\nvalidate_minutes = -1.0\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("v.toml line 3, field run.validate_minutes: must be a positive"),
            "{e}"
        );
        let e = ExperimentConfig::parse("v.toml", "[run]\ntest_checkpoint = \"first\"\n", &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2, field run.test_checkpoint") && e.contains("best"),
            "{e}"
        );
        let e = ExperimentConfig::parse("v.toml", "[run]\nvalidate_every_steps = -5\n", &[])
            .unwrap_err()
            .to_string();
        assert!(e.contains("field run.validate_every_steps"), "{e}");
        // A validation map that does not exist names the field.
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("c.toml");
        std::fs::write(&p, "[run]\nvalidate_maps = [\"nowhere.toml\"]\n").unwrap();
        let e = ExperimentConfig::load(&p, &[]).unwrap_err().to_string();
        assert!(
            e.contains("line 2, field run.validate_maps[0]") && e.contains("nowhere.toml"),
            "{e}"
        );
        assert_eq!(
            "last".parse::<CheckpointChoice>(),
            Ok(CheckpointChoice::Last)
        );
    }

    #[test]
    fn overrides_win_over_the_file() {
        let sets = vec![
            "run.seed=9".to_string(),
            "run.name=abc".into(),
            "broadcast.on_request=false".into(),
        ];
        let c = ExperimentConfig::parse("c.toml", "[run]\nseed = 3\n", &sets).unwrap();
        assert_eq!(
            (c.run.seed, c.run.name.as_str(), c.broadcast.on_request),
            (9, "abc", false)
        );
        assert!(ExperimentConfig::parse("c.toml", "", &["run.seed".into()]).is_err());
        let e = ExperimentConfig::parse("c.toml", "", &["run.sed=1".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("run.sed"), "{e}");
    }

    #[test]
    fn map_generator_parses_round_trips_and_errors_name_line_and_field() {
        let text = "[map.generator]\nkind = \"rooms\"\nwidth = [6.0, 9.0]\nevery_episodes = 4\n";
        let c = ExperimentConfig::parse("g.toml", text, &[]).unwrap();
        let g = c.map.generator.as_ref().unwrap();
        assert_eq!(
            (g.kind, g.width, g.every_episodes),
            (sim_host::generate::Kind::Rooms, [6.0, 9.0], 4)
        );
        let w = c.worlds().unwrap();
        assert_eq!(w.period_steps(), 4 * 500);
        let again = ExperimentConfig::parse("r.toml", &c.to_toml().unwrap(), &[]).unwrap();
        assert_eq!(again, c);
        let e = ExperimentConfig::parse("g.toml", &text.replace("6.0, 9.0", "6.0, 31.0"), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("g.toml line 3, field map.generator.width:"),
            "{e}"
        );
        assert!(e.contains("30"), "{e}");
        let e = ExperimentConfig::parse("g.toml", &text.replace("rooms", "caves"), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("line 2") && e.contains("map.generator.kind"),
            "{e}"
        );
        let e = ExperimentConfig::parse("g.toml", "", &["map.generator.every_episodes=0".into()])
            .unwrap_err()
            .to_string();
        assert!(e.contains("map.generator.every_episodes"), "{e}");
    }

    #[test]
    fn shipped_configs_parse() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../configs");
        for f in ["env1.toml", "env2.toml"] {
            let c = ExperimentConfig::load(&dir.join(f), &[]).unwrap();
            assert_eq!(c.robots.count, 2);
            assert!(
                c.map.path.exists(),
                "{f}: map {} exists",
                c.map.path.display()
            );
        }
    }
}
