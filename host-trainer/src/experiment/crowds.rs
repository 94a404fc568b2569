//! `host-trainer experiment crowds`: how the learned policies and two untrained drivers hold as
//! the crowd grows, from 4 to 64 robots, on the five crowd scenarios of `sim-host scenario`
//! (docs/experiments.md, "Crowds").
//!
//! The sibling of `transfer`: the training is the transfer plan's (`train_plan`, normally
//! `configs/experiments/transfer.toml`: its variants, train config, budget and seeds), so the two
//! experiments test the same policies; `--trained DIR` tests the runs an earlier `experiment
//! transfer` wrote to `DIR/runs/` instead of training again. Every trained checkpoint, and every
//! `[[baseline]]` driver (ORCA on the five actions or on unicycle commands, the advisor alone) with the first variant's checkpoint of the same
//! seed for its config, is tested on every scenario with every robot count of `[[protocol]]`
//! (runs x minutes per robot count; the policy frozen and quantised, as `eval`). The scenario of
//! test seed `k` is generated with seed `k` (it moves the random starts and goals of `hall` and
//! `warehouse`; the other scenes are fixed) into `out/scenarios/`.
//!
//! Per test: team success, collisions per 1,000 robot-steps, attempts ended by their step limit
//! (a stand-off that was not broken ends so), mean time-to-goal and path length of the successful
//! attempts. A per-robot learner (STAPP) trained with fewer robots cannot run the larger crowds:
//! those cells say so. `results.json`, `report.md` and the figures are rewritten atomically after
//! every checkpoint's tests of one robot count; the same command again skips what is there.

use super::driver;
use super::plan;
use super::records::{load_results, RunRecord};
use super::stats::{median, num_spread, pct_spread};
use super::transfer::{
    self, test_checkpoint, train_run_name, BaselineSpec, MapSpec, TestRecord, TestSpec,
};
use super::Options;
use anyhow::{bail, Context};
use host_trainer::config::ExperimentConfig;
use host_trainer::run_dir::write_atomic;
use serde::{Deserialize, Serialize};
use sim_host::scenario::Kind;
use std::fmt::Write;
use std::path::{Path, PathBuf};

/// Robot-steps per which collisions are reported.
pub const COLLISIONS_PER: f64 = 1000.0;

/// The start set every generated scenario holds (docs/sim.md, "Crowd scenarios").
const START_SET: &str = "crowd";

/// The test protocol of one robot count.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct ProtocolSpec {
    pub robots: usize,
    pub runs: u32,
    /// Simulated minutes per run (steps of 0.25 s).
    pub minutes: f64,
}

/// A crowds plan file (`configs/experiments/crowds.toml`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct CrowdsPlan {
    pub name: String,
    pub title: String,
    /// The transfer plan whose training (variants, train config, budget, seeds) is tested here.
    pub train_plan: PathBuf,
    /// `sim-host scenario` kinds, in report order.
    pub scenarios: Vec<String>,
    /// Give the robots the scenario's map beforehand, as in the training.
    #[serde(default)]
    pub prior_map: bool,
    /// `--quick`: minutes of every test (one run).
    pub quick_minutes: f64,
    /// `sim.attempt_slack` of every test (docs/sim.md, "Attempt limit"; default 1.0, the paper's
    /// limit): an attempt whose shortest path is longer than `18.75 m / attempt_slack` may take
    /// `attempt_slack` times the path's full-speed time instead of 500 steps.
    #[serde(default = "paper_slack")]
    pub attempt_slack: f32,
    /// `sim.lidar.noise_std` of every test (m; default 0, the paper's noise-free lidar). On the
    /// fixed scenes the robots are deterministic, so without noise the runs of a test differ
    /// only where a reset draws a pose.
    #[serde(default)]
    pub lidar_noise_std: f32,
    /// Give every seed its own runs: seed k's tests use eval seeds 1001 + (k - 1) x runs + run
    /// index, so no two seeds share a run (default false: the run's seed + 1000 + run index, as
    /// `eval`, where seeds 1-3 of one driver on a fixed scene share runs).
    #[serde(default)]
    pub independent_runs: bool,
    pub protocol: Vec<ProtocolSpec>,
    #[serde(default)]
    pub baseline: Vec<BaselineSpec>,
}

fn paper_slack() -> f32 {
    1.0
}

/// `results.json` of a crowds experiment.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct CrowdsResults {
    pub plan: String,
    pub title: String,
    pub quick: bool,
    /// The transfer plan the policies were trained by.
    pub train_plan: String,
    pub train_config: String,
    /// Training minutes per run, as the runs' configs say.
    pub budget_minutes: f64,
    /// Robots the policies were trained with.
    pub trained_robots: usize,
    /// Tested policies an earlier transfer experiment trained (`--trained`), not trained here.
    pub reused_training: bool,
    pub seeds: u32,
    /// Column order: the transfer plan's variants, then the baselines.
    pub methods: Vec<String>,
    /// The method the goals are about (the paper's own learner) and the one it is held against
    /// (the `orca` driver), when the plan has them.
    pub main_method: Option<String>,
    pub reference: Option<String>,
    pub scenarios: Vec<String>,
    pub protocol: Vec<ProtocolSpec>,
    /// The plan's `attempt_slack`, which every test ran with.
    #[serde(default = "paper_slack")]
    pub attempt_slack: f32,
    /// The plan's `lidar_noise_std` and `independent_runs`, which every test ran with.
    #[serde(default)]
    pub lidar_noise_std: f32,
    #[serde(default)]
    pub independent_runs: bool,
    /// Runs trained by this experiment (empty with `--trained`).
    pub runs: Vec<RunRecord>,
    pub tests: Vec<TestRecord>,
}

/// Is `kind` a crowds plan (`crowds`, or a plan file with a `train_plan`)?
pub fn is_crowds(kind: &str) -> bool {
    plan::names_plan(kind, "crowds", "train_plan")
}

/// Loads `configs/experiments/crowds.toml` or a plan file, and checks it.
pub fn load_plan(kind: &str) -> anyhow::Result<CrowdsPlan> {
    let path = if kind == "crowds" {
        PathBuf::from("configs/experiments/crowds.toml")
    } else {
        PathBuf::from(kind)
    };
    let plan: CrowdsPlan = plan::read_plan(&path)?;
    let at = path.display();
    for s in &plan.scenarios {
        s.parse::<Kind>()
            .map_err(|e| anyhow::anyhow!("{at}: field scenarios: {e}"))?;
    }
    if plan.scenarios.is_empty() {
        bail!(
            "{at}: field scenarios: empty; expected scenario kinds such as [\"circle\", \"hall\"]"
        );
    }
    if plan.protocol.is_empty() {
        bail!("{at}: no [[protocol]]; expected one per robot count (robots, runs, minutes)");
    }
    for p in &plan.protocol {
        if p.robots == 0 || p.robots > 64 || p.runs == 0 || p.minutes.is_nan() || p.minutes <= 0.0 {
            bail!("{at}: [[protocol]] {p:?}: expected robots in 1..=64, runs >= 1 and minutes > 0");
        }
    }
    if !(plan.attempt_slack.is_finite() && plan.attempt_slack >= 1.0) {
        bail!(
            "{at}: field attempt_slack: {}; expected a number >= 1 (1: the paper's limit)",
            plan.attempt_slack
        );
    }
    if !(plan.lidar_noise_std.is_finite() && (0.0..=1.0).contains(&plan.lidar_noise_std)) {
        bail!(
            "{at}: field lidar_noise_std: {}; expected metres in 0..=1 (0: noise-free, the paper's)",
            plan.lidar_noise_std
        );
    }
    if plan.quick_minutes.is_nan() || plan.quick_minutes <= 0.0 {
        bail!(
            "{at}: field quick_minutes: {}; expected minutes > 0",
            plan.quick_minutes
        );
    }
    for b in &plan.baseline {
        let untrained = b
            .driver
            .parse::<host_trainer::eval::EvalDriver>()
            .is_ok_and(|d| d != host_trainer::eval::EvalDriver::Policy);
        if !untrained {
            bail!(
                "{at}: baseline {}: driver {:?}; accepted: advice, orca, orca-unicycle, random",
                b.name,
                b.driver
            );
        }
    }
    Ok(plan)
}

/// Seed of run 0 of seed `seed`'s tests with `independent_runs`: 1001 + (seed - 1) x runs, so
/// the runs of seeds 1, 2, ... follow each other without overlap (seed 1's are `eval`'s default).
fn independent_seed(seed: u64, runs: u32) -> u64 {
    1001 + seed.saturating_sub(1) * u64::from(runs)
}

/// Refuses to add tests to a `results.json` whose tests ran with another attempt limit, lidar
/// noise or run seeds.
fn same_test_settings(r: &CrowdsResults, plan: &CrowdsPlan, path: &Path) -> anyhow::Result<()> {
    if r.tests.is_empty() {
        return Ok(());
    }
    // (key, the folder's value, the plan's): the first that differs.
    let settings = [
        (
            "attempt_slack",
            r.attempt_slack.to_string(),
            plan.attempt_slack.to_string(),
        ),
        (
            "lidar_noise_std",
            r.lidar_noise_std.to_string(),
            plan.lidar_noise_std.to_string(),
        ),
        (
            "independent_runs",
            r.independent_runs.to_string(),
            plan.independent_runs.to_string(),
        ),
    ];
    if let Some((key, was, now)) = settings.iter().find(|(_, was, now)| was != now) {
        bail!(
            "{}: its tests ran with {key} {was}, the plan says {now}; results of two test \
             protocols would mix: use a new --out",
            path.display(),
        );
    }
    Ok(())
}

/// Refuses to add tests to a `results.json` whose tests of some robot count ran with other runs
/// or minutes than `protocol` gives that count (another plan, or `--quick` against a full run):
/// a cell's seeds would not be comparable.
fn same_protocol(r: &CrowdsResults, protocol: &[ProtocolSpec], path: &Path) -> anyhow::Result<()> {
    for old in &r.protocol {
        if !r.tests.iter().any(|t| t.robots == old.robots) {
            continue;
        }
        let new = protocol.iter().find(|p| p.robots == old.robots);
        if new != Some(old) {
            bail!(
                "{}: its tests of {} robots ran with {} run(s) of {} minutes, now {}; results of \
                 two protocols would mix: use a new --out",
                path.display(),
                old.robots,
                old.runs,
                old.minutes,
                new.map_or("no protocol for that count".to_string(), |p| format!(
                    "{} run(s) of {} minutes",
                    p.runs, p.minutes
                ))
            );
        }
    }
    Ok(())
}

/// Writes the scenario `kind` with `n` robots and seed `seed` under `dir` (once) and names it as
/// a test map.
fn scenario_map(dir: &Path, kind: &str, n: usize, seed: u64) -> anyhow::Result<MapSpec> {
    let k: Kind = kind.parse().map_err(anyhow::Error::msg)?;
    let path = dir.join(format!("{kind}-{n}-s{seed}.toml"));
    if !path.is_file() {
        let text = sim_host::scenario::generate(k, n, seed)
            .map_err(|e| anyhow::anyhow!("scenario {kind} with {n} robots: {e}"))?;
        write_atomic(&path, text.as_bytes())?;
    }
    Ok(MapSpec {
        name: kind.to_string(),
        map: path,
        start_set: Some(START_SET.into()),
        crowd_start_set: Some(START_SET.into()),
    })
}

/// `host-trainer experiment crowds [--trained DIR]`.
pub fn run(opts: &Options) -> anyhow::Result<()> {
    let plan = load_plan(&opts.kind)?;
    let tplan = transfer::load_plan(plan.train_plan.to_str().unwrap_or_default())
        .with_context(|| format!("train_plan of {}", plan.name))?;
    if opts.re_eval {
        bail!("--re-eval: not for `experiment crowds`; delete the tests to redo from results.json or use a new --out");
    }
    let settings = plan::run_settings(
        opts,
        &plan.name,
        tplan.seeds,
        tplan.budget_minutes,
        tplan.quick_budget_minutes,
    )?;
    let seeds = settings.seeds;
    let out = settings.out.clone();
    let mut results: CrowdsResults = load_results(&settings.results_path)?;
    same_test_settings(&results, &plan, &settings.results_path)?;
    let protocol: Vec<ProtocolSpec> = if opts.quick {
        plan.protocol
            .iter()
            .map(|p| ProtocolSpec {
                runs: 1,
                minutes: plan.quick_minutes,
                ..p.clone()
            })
            .collect()
    } else {
        plan.protocol.clone()
    };
    same_protocol(&results, &protocol, &settings.results_path)?;
    results.attempt_slack = plan.attempt_slack;
    results.lidar_noise_std = plan.lidar_noise_std;
    results.independent_runs = plan.independent_runs;
    results.plan = plan.name.clone();
    results.title = plan.title.clone();
    results.quick = opts.quick;
    results.train_plan = plan.train_plan.display().to_string();
    results.train_config = tplan.train_config.display().to_string();
    results.seeds = seeds;
    results.methods = tplan
        .variant
        .iter()
        .map(|v| v.name.clone())
        .chain(plan.baseline.iter().map(|b| b.name.clone()))
        .collect();
    results.main_method = tplan
        .variant
        .iter()
        .find(|v| {
            v.learner_info()
                .is_ok_and(|i| i.paper.is_some_and(|p| p.column == 0))
        })
        .or(tplan.variant.first())
        .map(|v| v.name.clone());
    results.reference = plan
        .baseline
        .iter()
        .find(|b| b.driver == "orca")
        .map(|b| b.name.clone());
    results.scenarios = plan.scenarios.clone();
    results.protocol = protocol;
    let save = |r: &CrowdsResults| write_outputs(&out, r);
    // The checkpoints: trained here, or an earlier transfer experiment's.
    let runs_dir = match &opts.trained {
        Some(dir) => {
            let runs = dir.join("runs");
            if !runs.is_dir() {
                bail!(
                    "--trained {}: no runs/ folder; expected the --out folder of an `experiment \
                     transfer` (runs/<variant>-train-s<seed>/)",
                    dir.display()
                );
            }
            let mut missing = Vec::new();
            for v in &tplan.variant {
                for seed in 1..=seeds as u64 {
                    let name = train_run_name(&v.name, seed);
                    let cfg = runs.join(&name).join("config.toml");
                    if !cfg.is_file() {
                        missing.push(name);
                        continue;
                    }
                    // A config this binary cannot read is an error here, not in every test.
                    let c = ExperimentConfig::load(&cfg, &[])
                        .with_context(|| format!("--trained {}", dir.display()))?;
                    results.budget_minutes = c.run.budget_minutes;
                    results.trained_robots = c.robots.count;
                }
            }
            if !missing.is_empty() {
                bail!(
                    "--trained {}: runs/ lacks {} (the train plan {} has these variants; \
                     --seeds N tests fewer seeds)",
                    dir.display(),
                    missing.join(", "),
                    plan.train_plan.display()
                );
            }
            results.reused_training = true;
            runs
        }
        None => {
            results.budget_minutes = settings.budget;
            let r = transfer::train_variants(
                opts,
                &tplan,
                &settings,
                results,
                |r, name| r.runs.iter().any(|x| x.name == name),
                |r, rec| r.runs.push(rec),
                save,
            )?;
            results = r;
            results.reused_training = false;
            if let Some(first) = tplan.variant.first() {
                let cfg = settings
                    .runs_dir
                    .join(train_run_name(&first.name, 1))
                    .join("config.toml");
                if let Ok(c) = ExperimentConfig::load(&cfg, &[]) {
                    results.trained_robots = c.robots.count;
                }
            }
            settings.runs_dir.clone()
        }
    };
    // Tests: one work item per (seed, robot count, method), the smaller crowds first, so that an
    // interrupted experiment has whole seeds.
    let scen_dir = out.join("scenarios");
    std::fs::create_dir_all(&scen_dir)
        .with_context(|| format!("creating {}", scen_dir.display()))?;
    let mut items = Vec::new();
    for seed in 1..=seeds as u64 {
        for p in &results.protocol {
            let tests = |driver: &str| -> anyhow::Result<Vec<TestSpec>> {
                plan.scenarios
                    .iter()
                    .map(|s| {
                        Ok(TestSpec {
                            map: scenario_map(&scen_dir, s, p.robots, seed)?,
                            robots: p.robots,
                            driver: driver.to_string(),
                            prior_map: plan.prior_map,
                            runs: p.runs,
                            minutes: p.minutes,
                            attempt_slack: Some(plan.attempt_slack),
                            lidar_noise_std: Some(plan.lidar_noise_std),
                            seed: plan
                                .independent_runs
                                .then(|| independent_seed(seed, p.runs)),
                        })
                    })
                    .collect()
            };
            for v in &tplan.variant {
                items.push((
                    v.name.clone(),
                    train_run_name(&v.name, seed),
                    seed,
                    tests("policy")?,
                ));
            }
            if let Some(first) = tplan.variant.first() {
                for b in &plan.baseline {
                    items.push((
                        b.name.clone(),
                        train_run_name(&first.name, seed),
                        seed,
                        tests(&b.driver)?,
                    ));
                }
            }
        }
    }
    let n_items = items.len();
    let done = |r: &CrowdsResults, method: &str, seed: u64, t: &TestSpec| {
        r.tests.iter().any(|x| {
            x.method == method && x.seed == seed && x.map == t.map.name && x.robots == t.robots
        })
    };
    let items: Vec<_> = items
        .into_iter()
        .enumerate()
        .filter_map(|(i, (method, run, seed, tests))| {
            let todo: Vec<TestSpec> = tests
                .into_iter()
                .filter(|t| !done(&results, &method, seed, t))
                .collect();
            (!todo.is_empty()).then_some((i, method, run, seed, todo))
        })
        .collect();
    eprintln!(
        "{} of {n_items} test items to run ({} already in results.json)",
        items.len(),
        n_items - items.len()
    );
    let results = driver::run_queue(
        opts.jobs,
        items,
        results,
        |(i, method, run, seed, todo)| {
            let t0 = std::time::Instant::now();
            let recs = test_checkpoint(&runs_dir.join(&run), &method, seed, &todo);
            eprintln!(
                "[test {}/{n_items}] {method} s{seed}, {} robots: {} in {:.0} s",
                i + 1,
                todo.first().map_or(0, |t| t.robots),
                recs.iter()
                    .map(|r| format!(
                        "{} {}",
                        r.map,
                        r.error
                            .as_ref()
                            .map(|_| "did not run".to_string())
                            .unwrap_or_else(|| show_pct(r.median_team_success))
                    ))
                    .collect::<Vec<_>>()
                    .join(", "),
                t0.elapsed().as_secs_f64()
            );
            recs
        },
        |r, recs| r.tests.extend(recs),
        save,
    )?;
    write_outputs(&out, &results)?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// The report's sentence on the untrained drivers among the methods, in column order.
fn baselines_sentence(r: &CrowdsResults) -> String {
    let words = |driver: &str| match driver {
        "orca" => "the sim's host-side ORCA on the five actions",
        "orca-unicycle" => {
            "the same ORCA on continuous unicycle commands within the body's speed and turn-rate \
             limits, stopping included"
        }
        "advice" => "the self-advice action with the collision controller, as configured",
        "random" => "a uniformly random action every step",
        _ => "an untrained driver",
    };
    let named: Vec<String> = r
        .methods
        .iter()
        .filter_map(|m| {
            let t = r.tests.iter().find(|t| &t.method == m)?;
            (t.driver != "policy").then(|| format!("{m} ({})", words(&t.driver)))
        })
        .collect();
    if named.is_empty() {
        return "No baselines without training.".into();
    }
    format!(
        "Baselines without training: {}; each uses the first variant's config and the same seeds.",
        named.join(", ")
    )
}

fn show_pct(v: Option<f64>) -> String {
    v.map_or_else(|| "no data".into(), |x| format!("{:.1}%", 100.0 * x))
}

/// Writes results.json, report.md and the figures (atomically).
pub fn write_outputs(out: &Path, r: &CrowdsResults) -> anyhow::Result<()> {
    write_atomic(&out.join("results.json"), &serde_json::to_vec_pretty(r)?)?;
    let mut figs = Vec::new();
    for (name, metric) in [
        ("crowds-success.png", Metric::Success),
        ("crowds-collisions.png", Metric::Collisions),
    ] {
        if metric_plot(&out.join(name), r, metric).is_ok() {
            figs.push(name.to_string());
        }
    }
    write_atomic(&out.join("report.md"), render_report(r, &figs).as_bytes())
}

/// What a table or a figure shows of each test.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Metric {
    Success,
    Collisions,
    TimeToGoal,
    PathLength,
    Timeouts,
}

impl Metric {
    fn of(self, t: &TestRecord) -> Option<f64> {
        if t.error.is_some() {
            return None;
        }
        match self {
            Metric::Success => t.median_team_success,
            Metric::Collisions => collision_rate(t),
            Metric::TimeToGoal => t.mean_time_to_goal_s,
            Metric::PathLength => t.mean_path_m,
            Metric::Timeouts => (t.attempts > 0).then(|| t.timeouts as f64 / t.attempts as f64),
        }
    }
    fn show(self, v: &[f64]) -> String {
        if v.is_empty() {
            return "no data".into();
        }
        match self {
            Metric::Success | Metric::Timeouts => pct_spread(v),
            Metric::Collisions => num_spread(v, 2),
            Metric::TimeToGoal | Metric::PathLength => num_spread(v, 1),
        }
    }
}

/// Collisions per [`COLLISIONS_PER`] robot-steps; `None` without steps.
pub fn collision_rate(t: &TestRecord) -> Option<f64> {
    let steps = t.runs as f64 * t.steps_per_run as f64 * t.robots as f64;
    (t.error.is_none() && steps > 0.0).then(|| t.collisions as f64 * COLLISIONS_PER / steps)
}

fn cell<'a>(r: &'a CrowdsResults, scen: &str, n: usize, method: &str) -> Vec<&'a TestRecord> {
    r.tests
        .iter()
        .filter(|t| t.map == scen && t.robots == n && t.method == method)
        .collect()
}

/// The values of `m` over the seeds of a cell.
fn values(r: &CrowdsResults, scen: &str, n: usize, method: &str, m: Metric) -> Vec<f64> {
    cell(r, scen, n, method)
        .into_iter()
        .filter_map(|t| m.of(t))
        .collect()
}

/// A table cell: median [min-max] over seeds; "cannot run (k networks)" where a per-robot
/// learner has too few networks; "no data" where nothing finished (or nothing ran).
fn show_cell(r: &CrowdsResults, scen: &str, n: usize, method: &str, m: Metric) -> String {
    let c = cell(r, scen, n, method);
    let v = values(r, scen, n, method, m);
    if v.is_empty() {
        if let Some(k) = c.iter().find_map(|t| t.networks) {
            return format!("cannot run ({k} networks)");
        }
    }
    m.show(&v)
}

fn methods(r: &CrowdsResults) -> Vec<String> {
    let mut v: Vec<String> = r.methods.clone();
    for t in &r.tests {
        if !v.contains(&t.method) {
            v.push(t.method.clone());
        }
    }
    v.retain(|m| r.tests.iter().any(|t| &t.method == m));
    v
}
fn scenarios(r: &CrowdsResults) -> Vec<String> {
    let mut v: Vec<String> = r.scenarios.clone();
    for t in &r.tests {
        if !v.contains(&t.map) {
            v.push(t.map.clone());
        }
    }
    v.retain(|s| r.tests.iter().any(|t| &t.map == s));
    v
}
fn robot_counts(r: &CrowdsResults) -> Vec<usize> {
    let mut v: Vec<usize> = r.tests.iter().map(|t| t.robots).collect();
    v.sort_unstable();
    v.dedup();
    v
}

/// The goals of the crowd experiment, each met or not, with its numbers.
fn goals(s: &mut String, r: &CrowdsResults) {
    let Some(main) = r.main_method.as_deref() else {
        return;
    };
    let _ = writeln!(s, "## Goals\n");
    let med = |scen: &str, n: usize, me: &str, m: Metric| median(&values(r, scen, n, me, m));
    let scens = scenarios(r);
    let verdict = |ok: Option<bool>| match ok {
        Some(true) => "**met**",
        Some(false) => "**not met**",
        None => "**no data**",
    };
    // 1. 16 robots: success, collisions, stand-offs.
    let n = 16;
    let mut lines = Vec::new();
    let (mut all_ok, mut any) = (true, false);
    for sc in &scens {
        let (su, co) = (
            med(sc, n, main, Metric::Success),
            med(sc, n, main, Metric::Collisions),
        );
        let tests: Vec<&TestRecord> = cell(r, sc, n, main)
            .into_iter()
            .filter(|t| t.error.is_none())
            .collect();
        let timeouts: u64 = tests.iter().map(|t| t.timeouts).sum();
        let attempts: u64 = tests.iter().map(|t| t.attempts).sum();
        match (su, co) {
            (Some(su), Some(co)) => {
                any = true;
                let ok = su >= 0.9 && co <= 0.5 && timeouts == 0;
                all_ok &= ok;
                lines.push(format!(
                    "  - {sc}: success {:.1}%, {co:.2} collisions per 1,000 robot-steps, {timeouts} \
                     of {attempts} attempts ended by their step limit: {}",
                    100.0 * su,
                    if ok { "met" } else { "not met" }
                ));
            }
            _ => {
                all_ok = false;
                lines.push(format!("  - {sc}: no data"));
            }
        }
    }
    let _ = writeln!(
        s,
        "1. {main} with 16 robots: success >= 90%, collisions <= 0.5 per 1,000 robot-steps and \
         stand-offs broken (no attempt ends by its step limit), on every scenario: {}\n{}",
        verdict(any.then_some(all_ok)),
        lines.join("\n")
    );
    // 2. 64 robots in the open hall and circle.
    let mut lines = Vec::new();
    let (mut all_ok, mut any) = (true, false);
    for sc in ["hall", "circle"] {
        match med(sc, 64, main, Metric::Success) {
            Some(su) => {
                any = true;
                all_ok &= su >= 0.8;
                lines.push(format!(
                    "  - {sc}: success {:.1}%{}",
                    100.0 * su,
                    timeout_note(r, sc, 64, main)
                ));
            }
            None => {
                all_ok = false;
                lines.push(format!("  - {sc}: no data"));
            }
        }
    }
    let _ = writeln!(
        s,
        "2. {main} with 64 robots in the open hall and the circle: success >= 80%: {}\n{}",
        verdict(any.then_some(all_ok)),
        lines.join("\n")
    );
    // 3. Against ORCA at every N.
    if let Some(orca) = r.reference.as_deref() {
        let mut short = Vec::new();
        let mut cells = 0;
        // Over the cells short on time: how many by mostly longer paths, and the speed ratios.
        let (mut slow, mut longer, mut speeds) = (0, 0, Vec::new());
        // Over the cells short on success: failed attempts (collisions, step limits) of each.
        let (mut fails, mut ofails) = ((0, 0), (0, 0));
        for sc in &scens {
            for n in robot_counts(r) {
                let (Some(su), Some(osu)) = (
                    med(sc, n, main, Metric::Success),
                    med(sc, n, orca, Metric::Success),
                ) else {
                    continue;
                };
                cells += 1;
                let (tt, ott) = (
                    med(sc, n, main, Metric::TimeToGoal),
                    med(sc, n, orca, Metric::TimeToGoal),
                );
                let mut why = Vec::new();
                if su + 1e-9 < osu {
                    let (f, of) = (failures(r, sc, n, main), failures(r, sc, n, orca));
                    fails = (fails.0 + f.0, fails.1 + f.1);
                    ofails = (ofails.0 + of.0, ofails.1 + of.1);
                    let theirs = failure_note(of);
                    why.push(format!(
                        "success {:.1}% < {orca}'s {:.1}%{}{}",
                        100.0 * su,
                        100.0 * osu,
                        failure_note(f),
                        if theirs.is_empty() {
                            String::new()
                        } else {
                            format!(", {orca}'s{theirs}")
                        }
                    ));
                }
                match (tt, ott) {
                    (Some(t), Some(o)) if t > 1.2 * o => {
                        let split = time_split(
                            t,
                            o,
                            med(sc, n, main, Metric::PathLength),
                            med(sc, n, orca, Metric::PathLength),
                        );
                        let note = match split {
                            Some(x) => {
                                slow += 1;
                                longer += usize::from(x.longer());
                                speeds.push(x.speed() / x.ref_speed());
                                x.note()
                            }
                            None => String::new(),
                        };
                        why.push(format!(
                            "time-to-goal {t:.1} s > 1.2 x {orca}'s {o:.1} s{note}"
                        ))
                    }
                    (None, Some(_)) => why.push("no goal reached".into()),
                    _ => {}
                }
                if !why.is_empty() {
                    short.push(format!("  - {sc}, {n} robots: {}", why.join("; ")));
                }
            }
        }
        let _ = writeln!(
            s,
            "3. {main} at least {orca}'s success with at most 1.2 x {orca}'s mean time-to-goal at \
             every scenario and N: {} ({} of {cells} cells with data for both fall short){}\n{}",
            verdict((cells > 0).then_some(short.is_empty())),
            short.len(),
            if short.is_empty() { "" } else { ":" },
            short.join("\n")
        );
        if slow > 0 {
            let lo = speeds.iter().copied().fold(f64::INFINITY, f64::min);
            let hi = speeds.iter().copied().fold(f64::NEG_INFINITY, f64::max);
            let _ = writeln!(
                s,
                "  - Why the time: in {longer} of the {slow} cells short on time the longer paths \
                 explain most of the gap ({main}'s speed along its paths {lo:.2}-{hi:.2} x \
                 {orca}'s). A robot that gives way in Phase 3 takes the action farthest from the \
                 nearest obstacle or robot, not the one toward its goal, and every Table I action \
                 drives at 0.12-0.15 m/s, so each yield is a detour; {orca} takes the velocity \
                 nearest the one toward its goal outside the velocity obstacles."
            );
        }
        if fails.0 + fails.1 + ofails.0 + ofails.1 > 0 {
            let _ = writeln!(
                s,
                "  - Why the success: in the cells short on success {main}'s failed attempts are \
                 {} collisions and {} step limits, {orca}'s {} collisions and {} step limits. A \
                 collision ends the attempt and the robot restarts at its start pose, which also \
                 clears the bottleneck; a robot that does not collide waits in it until its step \
                 limit (docs/agent-core.md, \"Stand-offs in crowds\").",
                fails.0, fails.1, ofails.0, ofails.1
            );
        }
    }
    let _ = writeln!(s);
}

/// A time-to-goal against the reference's, split into path and speed (time = path / speed).
struct TimeSplit {
    time: f64,
    ref_time: f64,
    path: f64,
    ref_path: f64,
}

impl TimeSplit {
    fn speed(&self) -> f64 {
        self.path / self.time
    }

    fn ref_speed(&self) -> f64 {
        self.ref_path / self.ref_time
    }

    /// " (paths P m vs Q m, R x; S vs T m/s: what explains most of the gap)".
    fn note(&self) -> String {
        format!(
            " (paths {:.1} m vs {:.1} m, {:.2} x; {:.3} vs {:.3} m/s: {})",
            self.path,
            self.ref_path,
            self.path / self.ref_path,
            self.speed(),
            self.ref_speed(),
            if self.longer() {
                "mostly longer paths"
            } else {
                "mostly slower along the path"
            }
        )
    }

    /// True when log(path / reference path) is at least half of log(time / reference time): the
    /// paths are longer (detours) more than the robots slower along them (waiting, turning in
    /// place).
    fn longer(&self) -> bool {
        (self.path / self.ref_path).ln() >= 0.5 * (self.time / self.ref_time).ln()
    }
}

/// The split of a mean time-to-goal `t` above the reference's `o`; `None` without both paths.
fn time_split(t: f64, o: f64, path: Option<f64>, ref_path: Option<f64>) -> Option<TimeSplit> {
    let (p, op) = (path?, ref_path?);
    (p > 0.0 && op > 0.0 && t > o && o > 0.0).then_some(TimeSplit {
        time: t,
        ref_time: o,
        path: p,
        ref_path: op,
    })
}

/// Failed attempts of a cell over its seeds: (collisions, step limits).
fn failures(r: &CrowdsResults, scen: &str, n: usize, method: &str) -> (u64, u64) {
    cell(r, scen, n, method)
        .into_iter()
        .filter(|t| t.error.is_none())
        .fold((0, 0), |(c, to), t| (c + t.collisions, to + t.timeouts))
}

/// ", failed attempts: C collisions, T step limits" for a cell (why it falls short).
fn timeout_note(r: &CrowdsResults, scen: &str, n: usize, method: &str) -> String {
    failure_note(failures(r, scen, n, method))
}

/// The note of failed attempts `(collisions, step limits)`; empty when there are none.
fn failure_note((c, to): (u64, u64)) -> String {
    if c + to == 0 {
        String::new()
    } else {
        format!(" (failed attempts over seeds: {c} collisions, {to} step limits)")
    }
}

/// How many tests of more than one run had the same team success in every run: with fixed starts
/// and goals, deterministic robots and no sensor noise the runs of a test repeat each other unless
/// a reset draws a pose, so the spread in the tables is the seeds' (the policies, and the scene in
/// the hall and the warehouse). Empty without such tests.
fn repeats_note(r: &CrowdsResults) -> String {
    let multi: Vec<&TestRecord> = r
        .tests
        .iter()
        .filter(|t| t.error.is_none() && t.team_success_per_run.len() > 1)
        .collect();
    if multi.is_empty() {
        return String::new();
    }
    let same = multi
        .iter()
        .filter(|t| t.team_success_per_run.windows(2).all(|w| w[0] == w[1]))
        .count();
    format!(
        ": {same} of the {} tests of more than one run had the same team success in every run, \
         so the spread in the tables is the seeds' (the policies, and the scene in the hall and \
         the warehouse)",
        multi.len()
    )
}

/// What makes the runs of a test differ, and how often they did not.
fn runs_note(r: &CrowdsResults) -> String {
    let seeds = if r.independent_runs {
        "runs differ by their seed (seed k's tests use 1001 + (k - 1) x runs + run index: no two \
         seeds share a run)"
    } else {
        "runs differ by their seed (the run's seed + 1000 + run index, as in `eval`: seeds 1-3 \
         share runs, so for one driver on a fixed scene the seeds' spread is largely that of the \
         same runs)"
    };
    if r.lidar_noise_std > 0.0 {
        format!(
            "{seeds}, which draws the lidar noise (standard deviation {} m) and the pose of a \
             robot reset while another stands on its start{}",
            r.lidar_noise_std,
            repeats_note(r)
        )
    } else {
        format!(
            "{seeds}, which draws only the pose of a robot reset while another stands on its \
             start (the lidar is noise-free){}",
            repeats_note(r)
        )
    }
}

/// The markdown report. `figs`: file names of written figures.
pub fn render_report(r: &CrowdsResults, figs: &[String]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", r.title);
    let trained = if r.reused_training {
        format!(
            "policies trained by `experiment transfer` ({}, {} min per seed",
            r.train_plan, r.budget_minutes
        )
    } else {
        format!(
            "policies trained here as `experiment transfer` trains them ({}, {} min per seed",
            r.train_plan, r.budget_minutes
        )
    };
    let _ = writeln!(
        s,
        "Plan `{}`{}: {trained}, on the generated worlds of `{}` with {} robots; {} seed(s)), \
         tested on the crowd scenarios of `sim-host scenario` with 4 to 64 robots. {} The \
         scenario of seed k is generated with seed k (it moves the random starts and goals of \
         hall and warehouse; circle, doorway and corridor are fixed scenes).\n",
        r.plan,
        if r.quick { " (--quick)" } else { "" },
        r.train_config,
        r.trained_robots,
        r.seeds,
        baselines_sentence(r),
    );
    let limit = if r.attempt_slack > 1.0 {
        let beyond = 18.75 / f64::from(r.attempt_slack);
        format!(
            "for a shortest path beyond {beyond:.2} m the limit is {} times that path's time at \
             full speed (the plan's `attempt_slack`, `sim.attempt_slack`; a deviation: at the \
             paper's 1.0 a path beyond 18.75 m gets its full-speed time with no slack, and on \
             the 64-robot circle, 24 m across, a robot that gives way at all runs out of steps)",
            r.attempt_slack
        )
    } else {
        "for a shortest path beyond the 18.75 m that 500 steps cover at full speed the limit is \
         that path's time at full speed, with no slack: the 64-robot circle, 24 m across, is \
         such a case, where a robot that gives way at all runs out of steps"
            .to_string()
    };
    let _ = writeln!(
        s,
        "Test protocol: the paper's (the policy frozen and quantised, no exploration, continuous \
         runs, each goal attempt limited to 500 steps of 0.25 s counted from its assignment; \
         {limit}; the robots know the map), with runs and minutes per robot count chosen to fit \
         the whole test phase into about 40 minutes of one core. Starts and goals of a scenario \
         are fixed per robot (each robot shuttles between its goal and its start); {}.\n",
        runs_note(r)
    );
    let _ = writeln!(s, "| robots | runs | minutes per run | steps per run |");
    let _ = writeln!(s, "|---|---|---|---|");
    for p in &r.protocol {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} |",
            p.robots,
            p.runs,
            p.minutes,
            (p.minutes * 240.0).round()
        );
    }
    let _ = writeln!(
        s,
        "\nA cell is the median over seeds [min-max over seeds] of each test's value: team \
         success (goals / finished attempts), collisions per 1,000 robot-steps, mean time-to-goal \
         (seconds from assignment to goal over the successful attempts), mean path length (metres \
         driven per successful attempt), and the share of attempts ended by their step limit (a \
         stand-off not broken ends so). \"no data\" where no attempt finished (or the test could \
         not run), never 0; \"cannot run (k networks)\" where a per-robot learner trained with k \
         robots has no network for more. Tests: {} ({} did not run).\n",
        r.tests.len(),
        r.tests.iter().filter(|t| t.error.is_some()).count()
    );
    goals(&mut s, r);
    let (ms, scs, ns) = (methods(r), scenarios(r), robot_counts(r));
    for (title, m, fig) in [
        ("Team success", Metric::Success, Some("crowds-success.png")),
        (
            "Collisions per 1,000 robot-steps",
            Metric::Collisions,
            Some("crowds-collisions.png"),
        ),
        ("Mean time-to-goal (s)", Metric::TimeToGoal, None),
        ("Mean path length (m)", Metric::PathLength, None),
        ("Attempts ended by their step limit", Metric::Timeouts, None),
    ] {
        let _ = writeln!(s, "## {title}\n");
        let _ = writeln!(s, "| scenario | robots | {} |", ms.join(" | "));
        let _ = writeln!(s, "|---|---|{}", "---|".repeat(ms.len()));
        for sc in &scs {
            for &n in &ns {
                let row: Vec<String> = ms.iter().map(|me| show_cell(r, sc, n, me, m)).collect();
                let _ = writeln!(s, "| {sc} | {n} | {} |", row.join(" | "));
            }
        }
        if let Some(f) = fig.filter(|f| figs.iter().any(|x| x == f)) {
            let _ = writeln!(s, "\n![{title}]({f})");
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "## Collisions by source\n\nWho chose the action that led to each collision, summed over \
         scenarios and seeds (`eval`'s `collision_sources`; ORCA's actions count as `scripted`):\n"
    );
    let mut sources: Vec<String> = Vec::new();
    for t in &r.tests {
        for k in t.collision_sources.keys() {
            if !sources.contains(k) {
                sources.push(k.clone());
            }
        }
    }
    sources.sort();
    if sources.is_empty() {
        let _ = writeln!(s, "No collisions recorded.\n");
    } else {
        let _ = writeln!(s, "| method | robots | {} |", sources.join(" | "));
        let _ = writeln!(s, "|---|---|{}", "---|".repeat(sources.len()));
        for me in &ms {
            for &n in &ns {
                let tests: Vec<&TestRecord> = r
                    .tests
                    .iter()
                    .filter(|t| &t.method == me && t.robots == n && t.error.is_none())
                    .collect();
                let row: Vec<String> = sources
                    .iter()
                    .map(|k| {
                        if tests.is_empty() {
                            "no data".into()
                        } else {
                            tests
                                .iter()
                                .map(|t| t.collision_sources.get(k).copied().unwrap_or(0))
                                .sum::<u64>()
                                .to_string()
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {me} | {n} | {} |", row.join(" | "));
            }
        }
        let _ = writeln!(s);
    }
    super::transfer::failures_section(&mut s, &r.tests, &r.runs);
    s
}

/// One panel per scenario, `metric` (median over seeds) against the robot count (log scale),
/// one line per method.
fn metric_plot(path: &Path, r: &CrowdsResults, metric: Metric) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let perr = |e: &dyn std::fmt::Display| anyhow::anyhow!("plotting: {e}");
    let (ms, scs, ns) = (methods(r), scenarios(r), robot_counts(r));
    if ms.is_empty() || scs.is_empty() {
        bail!("no tests");
    }
    let label = match metric {
        Metric::Success => "median team success",
        _ => "collisions per 1,000 robot-steps",
    };
    let cols = scs.len().min(3);
    let rows = scs.len().div_ceil(cols);
    let root =
        BitMapBackend::new(path, (420 * cols as u32, 360 * rows as u32 + 40)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(&e))?;
    let root = root
        .titled(&format!("{label} against robots"), ("sans-serif", 22))
        .map_err(|e| perr(&e))?;
    let areas = root.split_evenly((rows, cols));
    let x_of = |n: usize| (n as f64).log2();
    let (x0, x1) = (
        ns.first().map_or(0.0, |&n| x_of(n)) - 0.3,
        ns.last().map_or(1.0, |&n| x_of(n)) + 0.3,
    );
    let ymax = match metric {
        Metric::Success => 1.05,
        _ => {
            r.tests
                .iter()
                .filter_map(|t| metric.of(t))
                .fold(0.1f64, f64::max)
                * 1.1
        }
    };
    for (area, sc) in areas.iter().zip(&scs) {
        let mut chart = ChartBuilder::on(area)
            .caption(sc, ("sans-serif", 18))
            .margin(10)
            .x_label_area_size(35)
            .y_label_area_size(50)
            .build_cartesian_2d(x0..x1, 0f64..ymax)
            .map_err(|e| perr(&e))?;
        chart
            .configure_mesh()
            .light_line_style(WHITE)
            .x_labels(ns.len() * 2)
            .x_label_formatter(&|x: &f64| {
                ns.iter()
                    .find(|&&n| (x_of(n) - x).abs() < 0.05)
                    .map(|n| n.to_string())
                    .unwrap_or_default()
            })
            .x_desc("robots")
            .draw()
            .map_err(|e| perr(&e))?;
        for (k, me) in ms.iter().enumerate() {
            let colour = Palette99::pick(k).to_rgba();
            let pts: Vec<(f64, f64)> = ns
                .iter()
                .filter_map(|&n| median(&values(r, sc, n, me, metric)).map(|y| (x_of(n), y)))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.clone(), colour.stroke_width(2)))
                .map_err(|e| perr(&e))?
                .label(me.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], colour));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, colour.filled())))
                .map_err(|e| perr(&e))?;
        }
        // Success falls with the crowd, collisions mostly too: the legend where the lines are not.
        chart
            .configure_series_labels()
            .position(match metric {
                Metric::Success => SeriesLabelPosition::LowerLeft,
                _ => SeriesLabelPosition::UpperRight,
            })
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(|e| perr(&e))?;
    }
    root.present().map_err(|e| perr(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use host_trainer::learners;

    fn test(method: &str, seed: u64, scen: &str, n: usize, success: Option<f64>) -> TestRecord {
        TestRecord {
            method: method.into(),
            seed,
            map: scen.into(),
            robots: n,
            driver: "policy".into(),
            start_set: START_SET.into(),
            runs: 1,
            steps_per_run: 1000,
            median_team_success: success,
            team_success_per_run: success.into_iter().collect(),
            attempts: if success.is_some() { 20 } else { 0 },
            goals: 10,
            collisions: 4,
            timeouts: 0,
            mean_time_to_goal_s: success.map(|_| 30.0),
            mean_path_m: success.map(|_| 4.0),
            ..Default::default()
        }
    }

    fn synthetic() -> CrowdsResults {
        let mut tests = Vec::new();
        for seed in 1..=3 {
            for n in [16, 64] {
                let mut c = test(
                    "cma-sa-cc",
                    seed,
                    "circle",
                    n,
                    Some(0.9 + 0.02 * seed as f64),
                );
                // 4 collisions in 1000 x 16 robot-steps = 0.25 per 1,000.
                c.collisions = if n == 16 { 4 } else { 0 };
                // Seed 1's 64-robot test: two runs, the same success in both.
                if seed == 1 && n == 64 {
                    c.team_success_per_run = vec![0.92, 0.92];
                }
                if seed == 2 && n == 64 {
                    c.team_success_per_run = vec![0.9, 0.98];
                }
                tests.push(c);
                let mut o = test("orca", seed, "circle", n, Some(0.95));
                o.driver = "orca".into();
                o.mean_time_to_goal_s = Some(20.0);
                if n == 64 {
                    o.mean_path_m = Some(2.5);
                }
                tests.push(o);
                let mut st = test("stapp", seed, "circle", n, None);
                st.networks = Some(4);
                st.error = Some("STAPP has one network per trained robot (4): none".into());
                tests.push(st);
            }
            // A hall test where nothing finished: no data, never 0%.
            tests.push(test("cma-sa-cc", seed, "hall", 64, None));
        }
        CrowdsResults {
            plan: "crowds".into(),
            title: "Crowds".into(),
            train_plan: "configs/experiments/transfer.toml".into(),
            train_config: "configs/general.toml".into(),
            budget_minutes: 20.0,
            trained_robots: 4,
            reused_training: true,
            seeds: 3,
            methods: vec!["cma-sa-cc".into(), "stapp".into(), "orca".into()],
            main_method: Some("cma-sa-cc".into()),
            reference: Some("orca".into()),
            scenarios: vec!["circle".into(), "hall".into()],
            protocol: vec![ProtocolSpec {
                robots: 16,
                runs: 1,
                minutes: 1000.0 / 240.0,
            }],
            attempt_slack: 1.0,
            tests,
            ..Default::default()
        }
    }

    #[test]
    fn report_shows_cells_cannot_run_no_data_and_goals() {
        let md = render_report(&synthetic(), &[]);
        // The untrained drivers are named from the tests, the trained methods are not.
        assert!(
            md.contains(
                "Baselines without training: orca (the sim's host-side ORCA on the five \
                 actions); each uses"
            ),
            "{md}"
        );
        let mut none = synthetic();
        none.tests.retain(|t| t.driver == "policy");
        assert!(render_report(&none, &[]).contains("No baselines without training."));
        // Seeds 92, 94, 96%: median 94%.
        assert!(
            md.contains(
                "| circle | 16 | 94.0% [92.0-96.0] | cannot run (4 networks) | 95.0% [95.0-95.0] |"
            ),
            "{md}"
        );
        assert!(
            md.contains("| hall | 64 | no data | no data | no data |"),
            "{md}"
        );
        assert!(md.contains("| circle | 16 | 0.25 [0.25-0.25] |"), "{md}");
        // No success is shown as 0% for want of data (a share of 0 timeouts is a real 0%).
        let success =
            &md[md.find("## Team success").unwrap()..md.find("## Collisions per").unwrap()];
        assert!(!success.contains(" 0.0% "), "{md}");
        assert!(
            md.contains("policies trained by `experiment transfer` (configs/experiments/transfer.toml, 20 min per seed"),
            "{md}"
        );
        // Goal 1: circle met, hall has no 16-robot data: not met overall.
        assert!(
            md.contains("  - circle: success 94.0%, 0.25 collisions per 1,000 robot-steps, 0 of 60 attempts ended by their step limit: met"),
            "{md}"
        );
        assert!(md.contains("  - hall: no data"), "{md}");
        // Goal 2: circle 94%, hall no data: not met.
        assert!(
            md.contains(
                "success >= 80%: **not met**\n  - hall: no data\n  - circle: success 94.0%"
            ),
            "{md}"
        );
        // Goal 3: below ORCA's 95% and 30 s > 1.2 x 20 s, in both circle cells.
        assert!(
            md.contains("(2 of 2 cells with data for both fall short):"),
            "{md}"
        );
        assert!(
            md.contains("  - circle, 16 robots: success 94.0% < orca's 95.0% (failed attempts over seeds: \
                12 collisions, 0 step limits), orca's (failed attempts over seeds: 12 collisions, 0 step \
                limits); time-to-goal 30.0 s > 1.2 x orca's 20.0 s (paths 4.0 m vs 4.0 m, 1.00 x; 0.133 \
                vs 0.200 m/s: mostly slower along the path)\n"),
            "{md}"
        );
        // The 64-robot cell: ORCA's paths 2.5 m, the time gap is the longer path.
        assert!(
            md.contains("(paths 4.0 m vs 2.5 m, 1.60 x; 0.133 vs 0.125 m/s: mostly longer paths)"),
            "{md}"
        );
        assert!(
            md.contains(
                "  - Why the time: in 1 of the 2 cells short on time the longer paths \
                explain most of the gap (cma-sa-cc's speed along its paths 0.67-1.07 x orca's)."
            ),
            "{md}"
        );
        assert!(
            md.contains("  - Why the success: in the cells short on success cma-sa-cc's failed \
                attempts are 12 collisions and 0 step limits, orca's 24 collisions and 0 step limits."),
            "{md}"
        );
        assert!(md.contains("| 16 | 1 | 4.166"), "{md}");
        assert!(
            md.contains("another stands on its start (the lidar is noise-free): 1 of the 2 tests of more than one run had the same team success in every run"),
            "{md}"
        );
        assert!(
            md.contains("that path's time at full speed, with no slack: the 64-robot circle"),
            "{md}"
        );
        let slack = CrowdsResults {
            attempt_slack: 2.0,
            ..synthetic()
        };
        let md = render_report(&slack, &[]);
        assert!(
            md.contains("for a shortest path beyond 9.38 m the limit is 2 times that path's time"),
            "{md}"
        );
    }

    #[test]
    fn outputs_are_written_and_reloadable() {
        let dir = tempfile::tempdir().unwrap();
        let r = synthetic();
        write_outputs(dir.path(), &r).unwrap();
        let back: CrowdsResults =
            serde_json::from_slice(&std::fs::read(dir.path().join("results.json")).unwrap())
                .unwrap();
        assert_eq!(back.tests.len(), r.tests.len());
        let md = std::fs::read_to_string(dir.path().join("report.md")).unwrap();
        assert!(
            md.contains("(crowds-success.png)") && md.contains("(crowds-collisions.png)"),
            "{md}"
        );
        assert!(dir.path().join("crowds-collisions.png").exists());
    }

    #[test]
    fn shipped_plan_parses_and_trains_as_transfer() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let p = root.join("configs/experiments/crowds.toml");
        assert!(is_crowds(p.to_str().unwrap()));
        assert!(!transfer::is_transfer(p.to_str().unwrap()));
        let plan = load_plan(p.to_str().unwrap()).unwrap();
        assert_eq!(
            plan.train_plan,
            Path::new("configs/experiments/transfer.toml")
        );
        let ns: Vec<usize> = plan.protocol.iter().map(|p| p.robots).collect();
        assert_eq!(ns, [4, 8, 16, 32, 64]);
        assert_eq!(plan.scenarios.len(), Kind::ALL.len());
        let drivers: Vec<&str> = plan.baseline.iter().map(|b| b.driver.as_str()).collect();
        assert_eq!(drivers, ["orca", "orca-unicycle", "advice"]);
        assert_eq!(plan.attempt_slack, 2.0);
        // Tests of another attempt limit are not added to.
        let mut done = synthetic();
        (done.lidar_noise_std, done.independent_runs) = (0.01, true);
        done.attempt_slack = 1.0;
        let e = same_test_settings(&done, &plan, Path::new("out/results.json")).unwrap_err();
        assert!(
            e.to_string().contains("attempt_slack 1, the plan says 2"),
            "{e}"
        );
        done.attempt_slack = 2.0;
        assert!(same_test_settings(&done, &plan, Path::new("r")).is_ok());
        // Nor tests of another lidar noise or other run seeds: the shipped plan's tests are
        // independent samples (1 cm of lidar noise, no run shared between seeds).
        assert_eq!((plan.lidar_noise_std, plan.independent_runs), (0.01, true));
        let quiet = CrowdsResults {
            lidar_noise_std: 0.0,
            ..done.clone()
        };
        let shared_runs = CrowdsResults {
            independent_runs: false,
            ..done.clone()
        };
        for (r, says) in [
            (quiet, "lidar_noise_std 0, the plan says 0.01"),
            (shared_runs, "independent_runs false, the plan says true"),
        ] {
            let e = same_test_settings(&r, &plan, Path::new("r")).unwrap_err();
            assert!(e.to_string().contains(says), "{e}");
        }
        // Nor tests of another protocol for a robot count that has tests.
        assert!(same_protocol(&done, &done.protocol, Path::new("r")).is_ok());
        let mut more = done.protocol.clone();
        more[0].runs = 2;
        let e = same_protocol(&done, &more, Path::new("out/results.json")).unwrap_err();
        assert!(
            e.to_string().contains(&format!(
                "out/results.json: its tests of {} robots ran with {} run(s) of {} minutes, now 2 run(s)",
                done.protocol[0].robots, done.protocol[0].runs, done.protocol[0].minutes
            )),
            "{e}"
        );
        let e = same_protocol(&done, &[], Path::new("r")).unwrap_err();
        assert!(
            e.to_string().contains("now no protocol for that count"),
            "{e}"
        );
        done.tests.clear();
        done.attempt_slack = 1.0;
        assert!(same_test_settings(&done, &plan, Path::new("r")).is_ok());
        assert!(learners::find("cma-sa-cc").is_some());
        // Every scenario and robot count generates, with the start set the tests use.
        let dir = tempfile::tempdir().unwrap();
        for s in &plan.scenarios {
            for n in &ns {
                let m = scenario_map(dir.path(), s, *n, 1).unwrap();
                let map = sim_host::map::load(&m.map).unwrap();
                let set = map.start_set(START_SET).unwrap();
                assert_eq!(set.poses.len(), *n, "{s} {n}");
            }
        }
    }

    #[test]
    fn plan_errors_name_the_field_and_what_is_accepted() {
        let dir = tempfile::tempdir().unwrap();
        let write = |text: &str| {
            let p = dir.path().join("p.toml");
            std::fs::write(&p, text).unwrap();
            load_plan(p.to_str().unwrap()).unwrap_err().to_string()
        };
        let base = "name = \"c\"\ntitle = \"t\"\ntrain_plan = \"x.toml\"\nquick_minutes = 0.5\n";
        let e = write(&format!(
            "{base}scenarios = [\"plaza\"]\n[[protocol]]\nrobots = 4\nruns = 1\nminutes = 1.0\n"
        ));
        assert!(
            e.contains("field scenarios") && e.contains("circle, doorway"),
            "{e}"
        );
        let e = write(&format!(
            "{base}scenarios = [\"hall\"]\n[[protocol]]\nrobots = 65\nruns = 1\nminutes = 1.0\n"
        ));
        assert!(e.contains("robots in 1..=64"), "{e}");
        let e = write(&format!(
            "{base}scenarios = [\"hall\"]\n[[protocol]]\nrobots = 4\nruns = 1\nminutes = 1.0\n\
             [[baseline]]\nname = \"b\"\ndriver = \"rvo\"\n"
        ));
        assert!(
            e.contains("accepted: advice, orca, orca-unicycle, random"),
            "{e}"
        );
        let e = write(&format!(
            "{base}attempt_slack = 0.5\nscenarios = [\"hall\"]\n[[protocol]]\nrobots = 4\nruns = 1\nminutes = 1.0\n"
        ));
        assert!(
            e.contains("field attempt_slack: 0.5; expected a number >= 1"),
            "{e}"
        );
        let e = write(&format!(
            "{base}lidar_noise_std = -0.1\nscenarios = [\"hall\"]\n[[protocol]]\nrobots = 4\nruns = 1\nminutes = 1.0\n"
        ));
        assert!(
            e.contains("field lidar_noise_std: -0.1; expected metres in 0..=1"),
            "{e}"
        );
        let e = write(&format!("{base}scenarios = [\"hall\"]\nprotocl = 1\n"));
        assert!(e.contains("unknown field") && e.contains("protocl"), "{e}");
    }

    #[test]
    fn independent_runs_give_every_seed_its_own_runs_and_the_report_says_how_runs_differ() {
        // Seed 1 keeps eval's default (its run seed 1 + 1000); the seeds' runs do not overlap.
        assert_eq!(independent_seed(1, 5), 1001);
        let runs =
            |k: u64| (independent_seed(k, 5)..independent_seed(k, 5) + 5).collect::<Vec<_>>();
        assert_eq!(runs(2), [1006, 1007, 1008, 1009, 1010]);
        assert!(runs(3)
            .iter()
            .all(|x| !runs(2).contains(x) && !runs(1).contains(x)));
        let md = render_report(&synthetic(), &[]);
        assert!(md.contains("seeds 1-3 share runs"), "{md}");
        assert!(md.contains("(the lidar is noise-free)"), "{md}");
        let own = CrowdsResults {
            independent_runs: true,
            lidar_noise_std: 0.01,
            ..synthetic()
        };
        let md = render_report(&own, &[]);
        assert!(md.contains("no two seeds share a run"), "{md}");
        assert!(
            md.contains("draws the lidar noise (standard deviation 0.01 m)"),
            "{md}"
        );
    }
}
