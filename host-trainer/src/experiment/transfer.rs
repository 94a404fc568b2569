//! `host-trainer experiment transfer`: how a policy trained on one configuration holds, zero-shot,
//! on maps it never saw (docs/experiments.md, "Transfer").
//!
//! A transfer plan (`configs/experiments/transfer.toml`) names one training config
//! (`train_config`), the learners to train on it (the `[[variant]]`s of the other plans), the test
//! maps (`[[map]]`), the robot counts to test with (`robots`) and the drivers that need no
//! training (`[[baseline]]`: the advisor alone, chance). Every variant x seed is trained once as a
//! child `host-trainer train` (the other experiments' runner); then every checkpoint is tested on
//! every map with every robot count, with the paper's protocol (`eval_runs` runs of `eval_minutes`,
//! the trained policy frozen and quantised). A baseline is tested with the checkpoint of the first
//! variant and the same seed (for its config; its driver ignores the policy). `results.json` and
//! `report.md` are rewritten atomically after every run and every tested checkpoint; the same
//! command again skips what is already there.
//!
//! The test maps are for testing only: nothing is trained or tuned on them.

use super::driver::{self, RunContext};
use super::plan::{self, EnvSpec, Plan, VariantSpec};
use super::records::{load_results, RunRecord};
use super::stats::{median, num_spread, pct_spread};
use super::Options;
use anyhow::bail;
use host_trainer::calibration::{self, Calibration};
use host_trainer::config::ExperimentConfig;
use host_trainer::eval::{self, EvalOptions, EvalResult};
use host_trainer::learner::make_learner;
use host_trainer::run_dir::write_atomic;
use serde::{Deserialize, Serialize};
use sim_host::episode::LimitFrom;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

/// Robot-steps per which collisions are reported.
pub const COLLISIONS_PER: f64 = 5000.0;

/// One test map of a transfer plan.
#[derive(Debug, Clone, PartialEq, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct MapSpec {
    pub name: String,
    pub map: PathBuf,
    /// Start set for tests with as many robots as it has poses (or fewer); `None`: the map's first.
    #[serde(default)]
    pub start_set: Option<String>,
    /// Start set for tests with more robots than `start_set` holds (e.g. `crowd8`); `None`:
    /// `start_set`, and the sim places the extra robots at sampled free poses (docs/maps.md).
    #[serde(default)]
    pub crowd_start_set: Option<String>,
}

/// A driver tested without training.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct BaselineSpec {
    pub name: String,
    /// `advice` (the advisor alone) or `random` (a uniformly random action: chance).
    pub driver: String,
}

/// A transfer plan file.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct TransferPlan {
    pub name: String,
    pub title: String,
    /// The one config every variant trains on.
    pub train_config: PathBuf,
    pub budget_minutes: f64,
    pub quick_budget_minutes: f64,
    pub seeds: u32,
    pub eval_runs: u32,
    pub eval_minutes: f64,
    /// `--quick`: runs and minutes of each test.
    pub quick_eval_runs: u32,
    pub quick_eval_minutes: f64,
    /// Robot counts every map is tested with.
    pub robots: Vec<usize>,
    /// Give the robots the test map beforehand (instead of mapping it themselves).
    #[serde(default)]
    pub prior_map: bool,
    pub variant: Vec<VariantSpec>,
    #[serde(default)]
    pub baseline: Vec<BaselineSpec>,
    pub map: Vec<MapSpec>,
}

/// What one test runs: a method's checkpoint on one map with `robots` robots.
#[derive(Debug, Clone, PartialEq)]
pub struct TestSpec {
    pub map: MapSpec,
    pub robots: usize,
    /// `policy` (the trained checkpoint), `advice` or `random`.
    pub driver: String,
    pub prior_map: bool,
    pub runs: u32,
    pub minutes: f64,
    /// `sim.attempt_slack` of this test (docs/sim.md, "Attempt limit"); `None`: the run's config.
    pub attempt_slack: Option<f32>,
    /// `sim.lidar.noise_std` of this test (m); `None`: the run's config.
    pub lidar_noise_std: Option<f32>,
    /// Seed of run 0 (run k uses seed + k, as `eval --seed`); `None`: the run's seed + 1000.
    pub seed: Option<u64>,
}

impl TestSpec {
    /// The start set: `crowd_start_set` when there are more robots than the trained two, else
    /// `start_set`.
    pub fn start_set(&self) -> Option<String> {
        if self.robots > 2 {
            self.map
                .crowd_start_set
                .clone()
                .or(self.map.start_set.clone())
        } else {
            self.map.start_set.clone()
        }
    }
}

/// One test's result.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct TestRecord {
    /// Variant or baseline name.
    pub method: String,
    pub seed: u64,
    pub map: String,
    pub robots: usize,
    pub driver: String,
    pub prior_map: bool,
    pub start_set: String,
    pub runs: u32,
    pub steps_per_run: u32,
    /// Median over runs of team success, over runs where an attempt finished; `None`: no attempt
    /// finished in any run (no data, not 0%).
    pub median_team_success: Option<f64>,
    pub team_success_per_run: Vec<f64>,
    pub attempts: u64,
    pub goals: u64,
    pub collisions: u64,
    /// Collisions by who chose the fatal action (`policy`, `collision_controller`, ...).
    pub collision_sources: BTreeMap<String, u64>,
    /// Collisions by what was touched (`wall`, `robot`, `wall+robot`).
    #[serde(default)]
    pub collision_kinds: BTreeMap<String, u64>,
    /// Attempts that ended by their step limit.
    #[serde(default)]
    pub timeouts: u64,
    /// Mean seconds from assignment to goal over the successful attempts; `None` without goals.
    #[serde(default)]
    pub mean_time_to_goal_s: Option<f64>,
    /// Mean metres driven per successful attempt; `None` without goals.
    #[serde(default)]
    pub mean_path_m: Option<f64>,
    /// Set when the test could not run because a per-robot learner has only this many networks
    /// (one per trained robot) for more robots.
    #[serde(default)]
    pub networks: Option<usize>,
    pub error: Option<String>,
}

impl TestRecord {
    /// Collisions per [`COLLISIONS_PER`] robot-steps; `None` without steps.
    pub fn collision_rate(&self) -> Option<f64> {
        let steps = self.runs as f64 * self.steps_per_run as f64 * self.robots as f64;
        (self.error.is_none() && steps > 0.0)
            .then(|| self.collisions as f64 * COLLISIONS_PER / steps)
    }
    fn key(&self) -> (String, u64, String, usize) {
        (
            self.method.clone(),
            self.seed,
            self.map.clone(),
            self.robots,
        )
    }
}

/// `results.json` of a transfer experiment.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct TransferResults {
    pub plan: String,
    pub title: String,
    pub quick: bool,
    pub train_config: String,
    pub budget_minutes: f64,
    pub seeds: u32,
    /// Column and row order of the report: the plan's variants then baselines, and its maps.
    #[serde(default)]
    pub methods: Vec<String>,
    #[serde(default)]
    pub maps: Vec<String>,
    pub runs: Vec<RunRecord>,
    pub tests: Vec<TestRecord>,
}

/// Is `kind` a transfer plan (`transfer`, or a plan file with a `train_config`)?
pub fn is_transfer(kind: &str) -> bool {
    plan::names_plan(kind, "transfer", "train_config")
}

/// Loads `configs/experiments/transfer.toml` or a plan file.
pub fn load_plan(kind: &str) -> anyhow::Result<TransferPlan> {
    let path = if kind == "transfer" {
        PathBuf::from("configs/experiments/transfer.toml")
    } else {
        PathBuf::from(kind)
    };
    let plan: TransferPlan = plan::read_plan(&path)?;
    plan::check_variants(&path, &plan.variant)?;
    for b in &plan.baseline {
        if !matches!(b.driver.as_str(), "advice" | "random") {
            bail!(
                "{}: baseline {}: driver {:?}; accepted: advice, random",
                path.display(),
                b.name,
                b.driver
            );
        }
    }
    if plan.robots.is_empty() || plan.robots.iter().any(|&n| n == 0 || n > 64) {
        bail!(
            "{}: field robots: {:?}; expected a list of robot counts in 1..=64",
            path.display(),
            plan.robots
        );
    }
    Ok(plan)
}

/// The one place where a test's settings reach the evaluation. The robot count reaches it through
/// the run's config (`robots.count`, set by the caller); the driver and the known-map switch are
/// `EvalOptions` fields.
pub fn eval_options(t: &TestSpec) -> Result<EvalOptions, String> {
    let driver: eval::EvalDriver = t.driver.parse()?;
    Ok(EvalOptions {
        map: t.map.map.clone(),
        start_set: t.start_set(),
        runs: t.runs,
        minutes: t.minutes,
        seed: t.seed,
        limit_from: LimitFrom::Attempt,
        agents: None,
        driver,
        attempt_limit: None,
        prior_map: Some(t.prior_map),
        snapshots: None,
    })
}

/// Reads an evaluation into a test record (team success over the runs where an attempt finished).
pub fn record_from_eval(base: TestRecord, r: &EvalResult) -> TestRecord {
    let finished: Vec<f64> = r.per_run.iter().filter_map(|x| x.team_success).collect();
    TestRecord {
        start_set: r.start_set.clone(),
        runs: r.runs,
        steps_per_run: r.steps_per_run,
        median_team_success: median(&finished),
        team_success_per_run: r.team_success_per_run.iter().flatten().copied().collect(),
        attempts: r.per_run.iter().map(|x| x.team.attempts).sum(),
        goals: r.goals,
        collisions: r.collisions,
        collision_sources: r.collision_sources.clone(),
        collision_kinds: r.collision_kinds.clone(),
        timeouts: r.timeouts,
        mean_time_to_goal_s: r.mean_time_to_goal_s,
        mean_path_m: r.mean_path_length,
        ..base
    }
}

/// Tests one checkpoint (`run_path`) with every test of `tests`, loading it once.
pub(super) fn test_checkpoint(
    run_path: &Path,
    method: &str,
    seed: u64,
    tests: &[TestSpec],
) -> Vec<TestRecord> {
    let base = |t: &TestSpec| TestRecord {
        method: method.to_string(),
        seed,
        map: t.map.name.clone(),
        robots: t.robots,
        driver: t.driver.clone(),
        prior_map: t.prior_map,
        start_set: t.start_set().unwrap_or_default(),
        runs: t.runs,
        ..Default::default()
    };
    let failed = |t: &TestSpec, e: String| TestRecord {
        error: Some(e),
        ..base(t)
    };
    let loaded = (|| -> anyhow::Result<_> {
        let (run, dir) = eval::locate_checkpoint(run_path)?;
        let cfg = ExperimentConfig::load(&run.config(), &[])?;
        let mut learner = make_learner(&cfg.learner, cfg.robots.count, cfg.run.seed)?;
        learner.load(&dir.join("learner"))?;
        let calib = Calibration::load(&dir.join(calibration::FILE))?;
        Ok((cfg, learner, calib))
    })();
    let (cfg, learner, calib) = match loaded {
        Ok(x) => x,
        Err(e) => {
            let e = format!("{}: {e:#}", run_path.display());
            return tests.iter().map(|t| failed(t, e.clone())).collect();
        }
    };
    let trained = cfg.robots.count;
    tests
        .iter()
        .map(|t| {
            // As `eval`: robot i runs network i, so fewer robots than trained is fine.
            if learner.info().per_robot() && t.driver == "policy" && t.robots > trained {
                return TestRecord {
                    networks: Some(trained),
                    ..failed(
                        t,
                        format!(
                            "{} has one network per trained robot ({trained}): none for {} robots",
                            learner.info().label,
                            t.robots
                        ),
                    )
                };
            }
            let opts = match eval_options(t) {
                Ok(o) => o,
                Err(e) => return failed(t, e),
            };
            let mut cfg = cfg.clone();
            cfg.robots.count = t.robots;
            if let Some(slack) = t.attempt_slack {
                cfg.sim.attempt_slack = slack;
            }
            if let Some(noise) = t.lidar_noise_std {
                cfg.sim.lidar.noise_std = noise;
            }
            match eval::evaluate(
                learner.as_ref(),
                &cfg,
                &opts,
                calib.as_ref().map(|c| c.samples()),
            ) {
                Ok(r) => record_from_eval(base(t), &r),
                Err(e) => failed(t, format!("{e:#}")),
            }
        })
        .collect()
}

/// `host-trainer experiment transfer`.
pub fn run(opts: &Options) -> anyhow::Result<()> {
    let plan = load_plan(&opts.kind)?;
    let (eval_runs, eval_minutes) = if opts.quick {
        (plan.quick_eval_runs, plan.quick_eval_minutes)
    } else {
        (plan.eval_runs, plan.eval_minutes)
    };
    for m in &plan.map {
        sim_host::map::load(&m.map).map_err(|e| anyhow::anyhow!("map {}: {e}", m.name))?;
    }
    let settings = plan::run_settings(
        opts,
        &plan.name,
        plan.seeds,
        plan.budget_minutes,
        plan.quick_budget_minutes,
    )?;
    let plan::RunSettings {
        seeds,
        budget,
        out,
        runs_dir,
        results_path,
        ..
    } = &settings;
    let (seeds, budget) = (*seeds, *budget);
    let mut results: TransferResults = load_results(results_path)?;
    results.plan = plan.name.clone();
    results.title = plan.title.clone();
    results.methods = plan
        .variant
        .iter()
        .map(|v| v.name.clone())
        .chain(plan.baseline.iter().map(|b| b.name.clone()))
        .collect();
    results.maps = plan.map.iter().map(|m| m.name.clone()).collect();
    if opts.re_eval {
        results.tests.clear();
    } else {
        results.quick = opts.quick;
        results.train_config = plan.train_config.display().to_string();
        results.budget_minutes = budget;
        results.seeds = seeds;
    }
    let save = |r: &TransferResults| write_outputs(out, r);
    let results = if opts.re_eval {
        results
    } else {
        train_variants(
            opts,
            &plan,
            &settings,
            results,
            |r, name| r.runs.iter().any(|x| x.name == name),
            |r, rec| r.runs.push(rec),
            save,
        )?
    };
    // Tests: one work item per checkpoint (variant or baseline, seed).
    let tests_of = |driver: &str| -> Vec<TestSpec> {
        plan.map
            .iter()
            .flat_map(|m| {
                plan.robots.iter().map(move |&n| TestSpec {
                    map: m.clone(),
                    robots: n,
                    driver: driver.to_string(),
                    prior_map: plan.prior_map,
                    runs: eval_runs,
                    minutes: eval_minutes,
                    attempt_slack: None,
                    lidar_noise_std: None,
                    seed: None,
                })
            })
            .collect()
    };
    let mut items = Vec::new();
    for seed in 1..=seeds as u64 {
        for var in &plan.variant {
            items.push((
                var.name.clone(),
                train_run_name(&var.name, seed),
                seed,
                tests_of("policy"),
            ));
        }
        if let Some(first) = plan.variant.first() {
            for b in &plan.baseline {
                items.push((
                    b.name.clone(),
                    train_run_name(&first.name, seed),
                    seed,
                    tests_of(&b.driver),
                ));
            }
        }
    }
    let n_items = items.len();
    // Only the tests not yet in results.json; a checkpoint with none left is not loaded.
    let items: Vec<_> = items
        .into_iter()
        .enumerate()
        .filter_map(|(i, (method, run, seed, tests))| {
            let todo: Vec<TestSpec> = tests
                .into_iter()
                .filter(|t| {
                    !results
                        .tests
                        .iter()
                        .any(|r| r.key() == (method.clone(), seed, t.map.name.clone(), t.robots))
                })
                .collect();
            (!todo.is_empty()).then_some((i, method, run, seed, todo))
        })
        .collect();
    let results = driver::run_queue(
        opts.jobs,
        items,
        results,
        |(i, method, run, seed, todo)| {
            eprintln!(
                "[test {}/{n_items}] {method} s{seed} ({run}): {} tests",
                i + 1,
                todo.len()
            );
            test_checkpoint(&runs_dir.join(&run), &method, seed, &todo)
        },
        |r, recs| r.tests.extend(recs),
        save,
    )?;
    write_outputs(out, &results)?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// The run directory name of `variant`'s training with `seed` (`runs/<name>/`).
pub fn train_run_name(variant: &str, seed: u64) -> String {
    format!("{variant}-train-s{seed}")
}

/// Trains every variant x seed of `plan` on its `train_config` that `done` does not hold yet, as
/// child `host-trainer train` runs in `s.runs_dir` (the other experiments' runner: `push` records
/// each run, `save` writes the outputs after each). Shared with `experiment crowds`, which tests
/// the same training on crowd scenarios.
pub(super) fn train_variants<R: Send>(
    opts: &Options,
    plan: &TransferPlan,
    s: &plan::RunSettings,
    results: R,
    done: impl Fn(&R, &str) -> bool,
    push: impl Fn(&mut R, RunRecord) + Sync,
    save: impl Fn(&R) -> anyhow::Result<()> + Sync,
) -> anyhow::Result<R> {
    // The experiment runner trains; its plan carries only what training reads.
    let train_env = EnvSpec {
        name: "train".into(),
        config: plan.train_config.clone(),
        map: PathBuf::new(),
        eval_start_sets: Vec::new(),
    };
    let runner_plan = Plan {
        name: plan.name.clone(),
        title: plan.title.clone(),
        budget_minutes: s.budget,
        quick_budget_minutes: s.budget,
        seeds: s.seeds,
        eval_runs: plan.eval_runs,
        eval_minutes: plan.eval_minutes,
        env: vec![train_env.clone()],
        variant: plan.variant.clone(),
    };
    let total = plan.variant.len() * s.seeds as usize;
    let mut todo = Vec::new();
    for (i, var) in plan.variant.iter().enumerate() {
        for seed in 1..=s.seeds as u64 {
            let name = train_run_name(&var.name, seed);
            let k = i * s.seeds as usize + seed as usize;
            if done(&results, &name) {
                eprintln!("[{k}/{total}] {name}: already in results.json, skipped");
            } else {
                todo.push((k, name, var, seed));
            }
        }
    }
    let ctx = RunContext {
        exe: &s.exe,
        out: &s.out,
        runs_dir: &s.runs_dir,
        plan: &runner_plan,
        budget: s.budget,
        sets: &opts.sets,
        total,
    };
    driver::run_queue(
        opts.jobs,
        todo,
        results,
        |(k, name, var, seed)| driver::run_one(&ctx, k, &name, &train_env, var, seed),
        push,
        save,
    )
}

/// Writes results.json, report.md and the figures (atomically).
pub fn write_outputs(out: &Path, r: &TransferResults) -> anyhow::Result<()> {
    write_atomic(&out.join("results.json"), &serde_json::to_vec_pretty(r)?)?;
    let mut figs = Vec::new();
    for n in robot_counts(r) {
        let name = format!("transfer-{n}-robots.png");
        if success_plot(&out.join(&name), r, n).is_ok() {
            figs.push(name);
        }
    }
    write_atomic(&out.join("report.md"), render_report(r, &figs).as_bytes())
}

fn in_order(v: impl Iterator<Item = String>) -> Vec<String> {
    let mut o: Vec<String> = Vec::new();
    for x in v {
        if !o.contains(&x) {
            o.push(x);
        }
    }
    o
}
/// `first` (the plan's order) then any other name `of` a test gives, each only where tested.
fn ordered(
    r: &TransferResults,
    first: &[String],
    of: impl Fn(&TestRecord) -> &String,
) -> Vec<String> {
    in_order(
        first
            .iter()
            .cloned()
            .chain(r.tests.iter().map(|t| of(t).clone())),
    )
    .into_iter()
    .filter(|m| r.tests.iter().any(|t| of(t) == m))
    .collect()
}
fn methods(r: &TransferResults) -> Vec<String> {
    ordered(r, &r.methods, |t| &t.method)
}
fn maps(r: &TransferResults) -> Vec<String> {
    ordered(r, &r.maps, |t| &t.map)
}
fn robot_counts(r: &TransferResults) -> Vec<usize> {
    let mut v: Vec<usize> = r.tests.iter().map(|t| t.robots).collect();
    v.sort_unstable();
    v.dedup();
    v
}
fn cell<'a>(r: &'a TransferResults, map: &str, n: usize, method: &str) -> Vec<&'a TestRecord> {
    r.tests
        .iter()
        .filter(|t| t.map == map && t.robots == n && t.method == method)
        .collect()
}

/// A table cell: median [min-max] over seeds, or "no data" (no test finished an attempt).
fn show(v: &[f64], pct: bool) -> String {
    if v.is_empty() {
        "no data".into()
    } else if pct {
        pct_spread(v)
    } else {
        num_spread(v, 1)
    }
}

/// The name of the advisor-alone baseline (the `advice` driver) the learned policies are held
/// against.
const ADVISOR: &str = "advisor";

/// The learned policies against the advisor alone with `n` robots: per map, the difference of the
/// median team success over seeds in percentage points (negative: the policy falls short of
/// its own advisor), and the number of maps where it does.
fn against_advisor(s: &mut String, r: &TransferResults, n: usize, ms: &[String], mps: &[String]) {
    use std::fmt::Write;
    if !ms.iter().any(|m| m == ADVISOR) {
        return;
    }
    let success = |m: &str, me: &str| -> Option<f64> {
        let v: Vec<f64> = cell(r, m, n, me)
            .into_iter()
            .filter(|t| t.error.is_none())
            .filter_map(|t| t.median_team_success)
            .collect();
        median(&v)
    };
    // The learned methods: those tested with the `policy` driver.
    let names: Vec<&str> = ms
        .iter()
        .filter(|me| {
            r.tests
                .iter()
                .any(|t| &t.method == *me && t.driver == "policy")
        })
        .map(|me| me.as_str())
        .collect();
    if names.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "\nLearned policy minus the advisor alone (percentage points of the medians over seeds; \
         negative: below its advisor):\n"
    );
    let _ = writeln!(s, "| map | {} |", names.join(" | "));
    let _ = writeln!(s, "|---|{}", "---|".repeat(names.len()));
    // Per method: maps with data on both sides, maps below the advisor, the largest shortfall.
    let mut below = vec![(0usize, 0usize, 0f64); names.len()];
    for m in mps {
        let adv = success(m, ADVISOR);
        let row: Vec<String> = names
            .iter()
            .enumerate()
            .map(|(i, me)| match (success(m, me), adv) {
                (Some(p), Some(a)) => {
                    let d = 100.0 * (p - a);
                    below[i].0 += 1;
                    if d < -0.05 {
                        below[i].1 += 1;
                        below[i].2 = below[i].2.min(d);
                    }
                    format!("{d:+.1}")
                }
                _ => "no data".into(),
            })
            .collect();
        let _ = writeln!(s, "| {m} | {} |", row.join(" | "));
    }
    for (me, (with_data, k, worst)) in names.iter().zip(&below) {
        let _ = match (with_data, k) {
            (0, _) => writeln!(s, "\n{me}: no data (no map tested for both)."),
            (n, 0) => writeln!(s, "\n{me}: at least the advisor on all {n} maps with data."),
            (n, k) => writeln!(
                s,
                "\n{me}: below the advisor on {k} of {n} maps with data, by up to {:.1} points.",
                -worst
            ),
        };
    }
}

/// The markdown report. `figs`: file names of written figures.
pub fn render_report(r: &TransferResults, figs: &[String]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", r.title);
    let tr = r.tests.iter().find(|t| t.error.is_none());
    let _ = writeln!(
        s,
        "Plan `{}`{}: every method trained on `{}` ({} seed(s), {} min per run), then tested \
         zero-shot on maps it never saw, with the paper's protocol ({} run(s) x {} steps of \
         0.25 s per test, the 500-step limit per goal attempt). A cell is the median over seeds \
         of each test's median team success over its runs, [min-max] over seeds; \"no data\" \
         where no attempt finished (or the test could not run: see \"Tests that did not run\"). \
         Baselines (advisor alone, chance) use the first variant's config and the same seeds. \
         Trained runs: {} ({} failed); tests: {} ({} did not run).\n",
        r.plan,
        if r.quick { " (--quick)" } else { "" },
        r.train_config,
        r.seeds,
        r.budget_minutes,
        tr.map_or(0, |t| t.runs),
        tr.map_or(0, |t| t.steps_per_run),
        r.runs.len(),
        r.runs.iter().filter(|x| x.error.is_some()).count(),
        r.tests.len(),
        r.tests.iter().filter(|t| t.error.is_some()).count(),
    );
    let (ms, mps) = (methods(r), maps(r));
    let header = |s: &mut String, first: &str| {
        let _ = writeln!(s, "| {first} | {} |", ms.join(" | "));
        let _ = writeln!(s, "|---|{}", "---|".repeat(ms.len()));
    };
    for n in robot_counts(r) {
        let _ = writeln!(s, "## {n} robots\n");
        // One table: a row per map, a column per method, a cell over seeds of `value`.
        let table = |s: &mut String, value: &dyn Fn(&TestRecord) -> Option<f64>, pct: bool| {
            header(s, "map");
            for m in &mps {
                let row: Vec<String> = ms
                    .iter()
                    .map(|me| {
                        let v: Vec<f64> = cell(r, m, n, me).into_iter().filter_map(value).collect();
                        show(&v, pct)
                    })
                    .collect();
                let _ = writeln!(s, "| {m} | {} |", row.join(" | "));
            }
        };
        let _ = writeln!(s, "Team success (test median):\n");
        table(
            &mut s,
            &|t| t.median_team_success.filter(|_| t.error.is_none()),
            true,
        );
        let _ = writeln!(
            s,
            "\nCollisions per {COLLISIONS_PER} robot-steps (median [min-max] over seeds):\n"
        );
        table(&mut s, &|t| t.collision_rate(), false);
        against_advisor(&mut s, r, n, &ms, &mps);
        if let Some(f) = figs
            .iter()
            .find(|f| **f == format!("transfer-{n}-robots.png"))
        {
            let _ = writeln!(s, "\n![team success with {n} robots]({f})");
        }
        let _ = writeln!(s);
    }
    let _ = writeln!(
        s,
        "## Collisions by source\n\nWho chose the action that led to each collision, summed over \
         maps and seeds (`eval`'s `collision_sources`):\n"
    );
    let sources = in_order(
        r.tests
            .iter()
            .flat_map(|t| t.collision_sources.keys().cloned()),
    );
    if sources.is_empty() {
        let _ = writeln!(s, "No collisions recorded.\n");
    } else {
        let _ = writeln!(s, "| method | robots | {} |", sources.join(" | "));
        let _ = writeln!(s, "|---|---|{}", "---|".repeat(sources.len()));
        for me in &ms {
            for n in robot_counts(r) {
                let mut sum: BTreeMap<&str, u64> = BTreeMap::new();
                let mut any = false;
                for t in r
                    .tests
                    .iter()
                    .filter(|t| &t.method == me && t.robots == n && t.error.is_none())
                {
                    any = true;
                    for (k, v) in &t.collision_sources {
                        *sum.entry(k).or_default() += v;
                    }
                }
                let row: Vec<String> = sources
                    .iter()
                    .map(|k| {
                        if any {
                            sum.get(k.as_str()).copied().unwrap_or(0).to_string()
                        } else {
                            "no data".into()
                        }
                    })
                    .collect();
                let _ = writeln!(s, "| {me} | {n} | {} |", row.join(" | "));
            }
        }
        let _ = writeln!(s);
    }
    failures_section(&mut s, &r.tests, &r.runs);
    s
}

/// The report's closing sections: tests that did not run (one line per distinct reason, with the
/// tests it affected) and training runs that failed; nothing when there are none. Shared by the
/// plans that test trained runs on other maps (transfer, crowds).
pub(super) fn failures_section(s: &mut String, tests: &[TestRecord], runs: &[RunRecord]) {
    use std::fmt::Write;
    let failed: Vec<&TestRecord> = tests.iter().filter(|t| t.error.is_some()).collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "## Tests that did not run\n");
        let mut by: BTreeMap<String, Vec<String>> = BTreeMap::new();
        for t in failed {
            by.entry(t.error.clone().unwrap_or_default())
                .or_default()
                .push(format!("{} s{} {} {}r", t.method, t.seed, t.map, t.robots));
        }
        for (e, ts) in by {
            let _ = writeln!(s, "- {e}: {} test(s) ({})", ts.len(), ts.join(", "));
        }
        let _ = writeln!(s);
    }
    let bad: Vec<&RunRecord> = runs.iter().filter(|x| x.error.is_some()).collect();
    if !bad.is_empty() {
        let _ = writeln!(s, "## Failed training runs\n");
        for x in bad {
            let _ = writeln!(s, "- {}: {}", x.name, x.error.as_deref().unwrap_or(""));
        }
    }
}

/// Team success per map with `n` robots: one dot per seed, one colour per method.
fn success_plot(path: &Path, r: &TransferResults, n: usize) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let perr = |e: &dyn std::fmt::Display| anyhow::anyhow!("plotting: {e}");
    let (ms, mps) = (methods(r), maps(r));
    if ms.is_empty() || mps.is_empty() {
        bail!("no tests");
    }
    let root = BitMapBackend::new(path, (260 + 110 * mps.len() as u32, 560)).into_drawing_area();
    root.fill(&WHITE).map_err(|e| perr(&e))?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{n} robots: test median team success per seed"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.5f64..mps.len() as f64 - 0.5, 0f64..1.05f64)
        .map_err(|e| perr(&e))?;
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(mps.len())
        .x_label_formatter(&|x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                mps.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("median team success")
        .draw()
        .map_err(|e| perr(&e))?;
    let width = 0.7 / ms.len() as f64;
    for (k, me) in ms.iter().enumerate() {
        let colour = Palette99::pick(k).to_rgba();
        let dx = -0.35 + width * (k as f64 + 0.5);
        let dots: Vec<(f64, f64)> = mps
            .iter()
            .enumerate()
            .flat_map(|(i, m)| {
                cell(r, m, n, me)
                    .into_iter()
                    .filter(|t| t.error.is_none())
                    .filter_map(move |t| t.median_team_success.map(|y| (i as f64 + dx, y)))
            })
            .collect();
        chart
            .draw_series(dots.into_iter().map(|p| Circle::new(p, 5, colour.filled())))
            .map_err(|e| perr(&e))?
            .label(me.clone())
            .legend(move |(x, y)| Circle::new((x, y), 5, colour.filled()));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.8))
        .border_style(BLACK)
        .draw()
        .map_err(|e| perr(&e))?;
    root.present().map_err(|e| perr(&e))?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn test(method: &str, seed: u64, map: &str, n: usize, success: Option<f64>) -> TestRecord {
        TestRecord {
            method: method.into(),
            seed,
            map: map.into(),
            robots: n,
            driver: "policy".into(),
            start_set: "real".into(),
            runs: 5,
            steps_per_run: 1200,
            median_team_success: success,
            team_success_per_run: vec![success.unwrap_or(0.0); 5],
            attempts: if success.is_some() { 20 } else { 0 },
            goals: 10,
            collisions: 6,
            collision_sources: BTreeMap::from([
                ("policy".to_string(), 4),
                ("collision_controller".to_string(), 2),
            ]),
            ..Default::default()
        }
    }

    fn synthetic() -> TransferResults {
        let mut tests = Vec::new();
        for seed in 1..=3 {
            tests.push(test(
                "cma-sa-cc",
                seed,
                "depot",
                2,
                Some(0.5 + 0.1 * seed as f64),
            ));
            tests.push(test("cma-sa-cc", seed, "depot", 8, Some(0.4)));
            // No attempt finished: no data, never 0%.
            tests.push(test("stapp", seed, "depot", 2, None));
            let mut st8 = test("stapp", seed, "depot", 8, None);
            st8.error =
                Some("STAPP has one network per trained robot (2): none for 8 robots".into());
            tests.push(st8);
        }
        TransferResults {
            plan: "transfer".into(),
            title: "Transfer".into(),
            quick: true,
            train_config: "configs/env1.toml".into(),
            budget_minutes: 1.0,
            seeds: 3,
            methods: vec!["cma-sa-cc".into(), "madpg-tdec".into(), "stapp".into()],
            maps: vec!["depot".into()],
            runs: Vec::new(),
            tests,
        }
    }

    #[test]
    fn report_shows_success_collision_rate_sources_and_no_data() {
        let md = render_report(&synthetic(), &[]);
        // Seeds 0.6, 0.7, 0.8: median 70%.
        assert!(
            md.contains("| depot | 70.0% [60.0-80.0] | no data |"),
            "{md}"
        );
        assert!(
            md.contains("| depot | 40.0% [40.0-40.0] | no data |"),
            "{md}"
        );
        // 6 collisions in 5 x 1200 x 2 robot-steps = 2.5 per 5000; 8 robots: 0.6.
        assert!(
            md.contains("| depot | 2.5 [2.5-2.5] | 2.5 [2.5-2.5] |"),
            "{md}"
        );
        assert!(md.contains("| depot | 0.6 [0.6-0.6] | no data |"), "{md}");
        assert!(
            md.contains("| method | robots | collision_controller | policy |"),
            "{md}"
        );
        assert!(md.contains("| cma-sa-cc | 2 | 6 | 12 |"), "{md}");
        assert!(md.contains("| stapp | 8 | no data | no data |"), "{md}");
        assert!(
            md.contains(
                "STAPP has one network per trained robot (2): none for 8 robots: 3 test(s)"
            ),
            "{md}"
        );
        assert!(!md.contains(" 0.0% "), "{md}");
        // Columns in plan order, untested methods left out; the header quotes a test that ran.
        assert!(md.contains("| map | cma-sa-cc | stapp |"), "{md}");
        assert!(md.contains("5 run(s) x 1200 steps"), "{md}");
    }

    #[test]
    fn report_holds_each_learned_policy_against_the_advisor() {
        let mut r = synthetic();
        r.methods.push(ADVISOR.into());
        for seed in 1..=3 {
            let mut a = test(ADVISOR, seed, "depot", 2, Some(0.8));
            a.driver = "advice".into();
            r.tests.push(a);
        }
        let md = render_report(&r, &[]);
        // cma-sa-cc's median 70% against the advisor's 80%; stapp has no data.
        assert!(
            md.contains("| map | cma-sa-cc | stapp |\n|---|---|---|\n| depot | -10.0 | no data |"),
            "{md}"
        );
        assert!(
            md.contains(
                "cma-sa-cc: below the advisor on 1 of 1 maps with data, by up to 10.0 points."
            ),
            "{md}"
        );
        // Without advisor tests (8 robots here) the comparison says no data, never 0.
        assert!(md.contains("| depot | no data | no data |"), "{md}");
        assert!(
            md.contains("stapp: no data (no map tested for both)."),
            "{md}"
        );
        // Without an advisor at all there is no such section.
        assert!(!render_report(&synthetic(), &[]).contains("minus the advisor"));
    }

    #[test]
    fn outputs_are_written_and_reloadable() {
        let dir = std::env::temp_dir().join(format!("transfer-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = synthetic();
        write_outputs(&dir, &r).unwrap();
        let back: TransferResults =
            serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
        assert_eq!(back.tests.len(), r.tests.len());
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(
            md.contains("(transfer-2-robots.png)") && md.contains("(transfer-8-robots.png)"),
            "{md}"
        );
        assert!(dir.join("transfer-8-robots.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn shipped_plan_parses_and_its_maps_load() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        let p = root.join("configs/experiments/transfer.toml");
        assert!(is_transfer(p.to_str().unwrap()));
        assert!(!is_transfer(
            root.join("configs/experiments/paper.toml")
                .to_str()
                .unwrap()
        ));
        let plan = load_plan(p.to_str().unwrap()).unwrap();
        let names: Vec<&str> = plan.variant.iter().map(|v| v.name.as_str()).collect();
        assert_eq!(names, ["cma-sa-cc", "madpg-tdec", "stapp"]);
        for v in &plan.variant {
            let sets = v.train_sets().unwrap();
            let c = ExperimentConfig::load(&root.join(&plan.train_config), &sets)
                .unwrap_or_else(|e| panic!("{}: {e:#}", v.name));
            assert_eq!(c.agent.collision.on, v.name == "cma-sa-cc", "{}", v.name);
            assert_eq!(c.agent.shield.on, v.name == "cma-sa-cc", "{}", v.name);
        }
        assert_eq!(plan.robots, [2, 8]);
        assert!(plan.map.len() >= 8, "{:?}", plan.map);
        for m in &plan.map {
            let map = sim_host::map::load(root.join(&m.map)).unwrap();
            for s in m.start_set.iter().chain(&m.crowd_start_set) {
                assert!(map.start_set(s).is_some(), "{}: no start set {s}", m.name);
            }
        }
        // Every map under maps/ros/ is tested.
        for e in std::fs::read_dir(root.join("maps/ros")).unwrap() {
            let p = e.unwrap().path();
            if p.extension().is_some_and(|x| x == "toml") {
                let rel = Path::new("maps/ros").join(p.file_name().unwrap());
                assert!(
                    plan.map.iter().any(|m| m.map == rel),
                    "{} not in the plan",
                    rel.display()
                );
            }
        }
    }

    #[test]
    fn tests_pick_the_crowd_start_set_and_pass_driver_and_known_map() {
        let m = MapSpec {
            name: "x".into(),
            map: "maps/x.toml".into(),
            start_set: Some("real".into()),
            crowd_start_set: Some("crowd8".into()),
        };
        let t = TestSpec {
            map: m.clone(),
            robots: 8,
            driver: "policy".into(),
            prior_map: false,
            runs: 5,
            minutes: 5.0,
            attempt_slack: None,
            lidar_noise_std: None,
            seed: None,
        };
        assert_eq!(t.start_set().as_deref(), Some("crowd8"));
        let o = eval_options(&t).unwrap();
        assert_eq!(
            (o.runs, o.start_set.as_deref(), o.limit_from),
            (5, Some("crowd8"), LimitFrom::Attempt)
        );
        let two = TestSpec {
            robots: 2,
            ..t.clone()
        };
        assert_eq!(two.start_set().as_deref(), Some("real"));
        let adv = TestSpec {
            driver: "advice".into(),
            ..t.clone()
        };
        assert_eq!(eval_options(&adv).unwrap().driver, eval::EvalDriver::Advice);
        let chance = TestSpec {
            driver: "chance".into(),
            ..t.clone()
        };
        assert!(eval_options(&chance).unwrap_err().contains("random"));
        let prior = TestSpec {
            prior_map: true,
            ..t
        };
        assert_eq!(eval_options(&prior).unwrap().prior_map, Some(true));
        let seeded = TestSpec {
            seed: Some(1006),
            ..prior
        };
        assert_eq!(eval_options(&seeded).unwrap().seed, Some(1006));
    }
}
