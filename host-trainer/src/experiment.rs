//! `host-trainer experiment paper|ablations|scaling`: the paper's experiments (Sec. V) and two
//! studies past them, as a driver of child processes.
//!
//! A plan (`configs/experiments/<kind>.toml`) lists environments (a train config, a map, the start
//! sets to test from) and variants (`--set` overrides). For every environment x variant x seed the
//! driver runs `host-trainer train ... --no-eval` as a child process, then `host-trainer eval
//! --json` once per start set (the paper's protocol: 5 runs x 1200 steps). A child that fails is
//! recorded as failed and the rest continue. After each run `results.json` and `report.md` are
//! rewritten atomically, so an interrupted experiment keeps what finished, and running the same
//! command again skips the runs already in `results.json`. `--re-eval` trains nothing and tests
//! the runs in `results.json` again (for changes that act only at test time).
//!
//! Trainer memory is the child's peak resident set (`VmHWM` in `/proc/<pid>/status`, polled while
//! it runs); update cost is 1000 / `updates_per_s` of the run's `summary.json` (wall-clock per update
//! including the environment, so an upper bound).

use anyhow::{bail, Context};
use host_trainer::plots;
use host_trainer::run_dir::write_atomic;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use sim_host::episode::LimitFrom;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// One environment of a plan.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct EnvSpec {
    pub name: String,
    /// Train config (configs/env1.toml), relative to the working directory.
    pub config: PathBuf,
    /// Map for `eval --map`.
    pub map: PathBuf,
    /// Start sets to evaluate from (`eval --start-set`).
    pub eval_start_sets: Vec<String>,
}

/// One variant: a learner and config overrides.
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct VariantSpec {
    pub name: String,
    /// Which paper column this variant is compared against (cma-sa-cc, madpg-tdec, stapp).
    pub learner: String,
    /// `train --set` overrides, `section.key=value` in TOML syntax.
    #[serde(default)]
    pub sets: Vec<String>,
}

/// A plan file (`configs/experiments/*.toml`).
#[derive(Debug, Clone, Deserialize, Serialize)]
#[serde(deny_unknown_fields)]
pub struct Plan {
    pub name: String,
    pub title: String,
    pub budget_minutes: f64,
    pub quick_budget_minutes: f64,
    pub seeds: u32,
    pub eval_runs: u32,
    pub eval_minutes: f64,
    pub env: Vec<EnvSpec>,
    pub variant: Vec<VariantSpec>,
}

/// Command-line options of `experiment`.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// paper | ablations | scaling | transfer, or a plan .toml file.
    pub kind: String,
    /// 1 seed and the plan's short budget (paper: ~20 min in all).
    #[arg(long)]
    pub quick: bool,
    /// Seeds per variant (default: the plan's; 1 with --quick).
    #[arg(long)]
    pub seeds: Option<u32>,
    /// Training budget per run in minutes (default: the plan's).
    #[arg(long)]
    pub budget_minutes: Option<f64>,
    /// Output directory (default: experiments/<plan>[-quick]).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Extra config value for every run, `section.key=value` (repeatable), e.g.
    /// `run.process="in-process"`.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    pub sets: Vec<String>,
    /// Runs trained at the same time (each trainer uses one libtorch thread, its sim another
    /// process): 2 fills a 2-core machine.
    #[arg(long, default_value_t = 2)]
    pub jobs: usize,
    /// Train nothing: test every run already in results.json again with this binary (its
    /// checkpoint, the plan's start sets and protocol) and replace its tests; for changes that act
    /// only at test time (e.g. the robot's collision controller).
    #[arg(long)]
    pub re_eval: bool,
}

/// One test (eval) of a trained run.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct EvalRecord {
    pub start_set: String,
    /// `None`: no test attempt finished (eval's `null`, "no data").
    #[serde(default)]
    pub median_team_success: Option<f64>,
    /// Per run; `None` for a run in which no attempt finished.
    pub team_success_per_run: Vec<Option<f64>>,
    pub per_agent_success: Vec<f64>,
    /// Per run: each robot's success rate (for the box plots).
    pub per_run_agent_success: Vec<Vec<f64>>,
    pub collisions: u64,
    pub goals: u64,
    pub lazy_index: f64,
    pub mean_path_length: f64,
    /// The median team success of the same tests cut into 500-step episodes (the training rule,
    /// `eval --limit-from episode`; the headline limits each goal attempt, docs/sim.md "Episode
    /// limit"): every attempt cut by an episode's end a failure. `None` when not measured.
    #[serde(default)]
    pub median_team_success_episode_cut: Option<f64>,
    pub error: Option<String>,
}

/// One training run and its tests.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct RunRecord {
    pub name: String,
    pub env: String,
    pub variant: String,
    pub learner: String,
    pub seed: u64,
    pub robots: u64,
    /// None when the training ran to its budget; the failure otherwise.
    pub error: Option<String>,
    pub stop_reason: String,
    pub wall_s: f64,
    pub env_steps: u64,
    pub env_steps_per_s: f64,
    pub updates: u64,
    pub updates_per_s: f64,
    pub attempts: u64,
    pub team_success: f64,
    pub per_robot_success: Vec<f64>,
    pub collisions: u64,
    pub max_rss_kb: u64,
    pub evals: Vec<EvalRecord>,
}

/// `results.json`.
#[derive(Debug, Clone, Default, Deserialize, Serialize)]
pub struct Results {
    pub plan: String,
    pub title: String,
    pub quick: bool,
    pub budget_minutes: f64,
    pub seeds: u32,
    pub runs: Vec<RunRecord>,
}

/// Loads a plan by kind name (configs/experiments/<kind>.toml) or path.
pub fn load_plan(kind: &str) -> anyhow::Result<Plan> {
    let path = if kind.ends_with(".toml") {
        PathBuf::from(kind)
    } else {
        match kind {
            "paper" | "ablations" | "scaling" => {
                PathBuf::from(format!("configs/experiments/{kind}.toml"))
            }
            _ => bail!(
                "experiment `{kind}`: expected paper, ablations, scaling or a plan .toml file"
            ),
        }
    };
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading plan {} (run from the repository root)",
            path.display()
        )
    })?;
    toml::from_str(&text).map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))
}

/// Peak resident set of a live process in kB (`VmHWM`), 0 when unknown.
fn peak_rss_kb(pid: u32) -> u64 {
    let Ok(s) = std::fs::read_to_string(format!("/proc/{pid}/status")) else {
        return 0;
    };
    s.lines()
        .find_map(|l| l.strip_prefix("VmHWM:"))
        .and_then(|v| v.split_whitespace().next())
        .and_then(|v| v.parse().ok())
        .unwrap_or(0)
}

/// Runs a child, polling its peak RSS; returns (success, stdout, stderr tail, peak RSS kB).
fn run_child(mut cmd: Command, log: &Path) -> anyhow::Result<(bool, String, u64)> {
    let log_file =
        std::fs::File::create(log).with_context(|| format!("creating {}", log.display()))?;
    let mut child = cmd
        .stdout(Stdio::piped())
        .stderr(log_file)
        .stdin(Stdio::null())
        .spawn()
        .context("starting a child host-trainer")?;
    let pid = child.id();
    let mut stdout = child.stdout.take();
    let reader = std::thread::spawn(move || {
        let mut s = String::new();
        if let Some(o) = stdout.as_mut() {
            use std::io::Read;
            let _ = o.read_to_string(&mut s);
        }
        s
    });
    let mut rss = 0;
    let status = loop {
        rss = rss.max(peak_rss_kb(pid));
        if let Some(st) = child.try_wait()? {
            break st;
        }
        std::thread::sleep(Duration::from_millis(500));
    };
    let out = reader.join().unwrap_or_default();
    Ok((status.success(), out, rss))
}

fn f(v: &Value, k: &str) -> f64 {
    v.get(k).and_then(Value::as_f64).unwrap_or(0.0)
}
fn u(v: &Value, k: &str) -> u64 {
    v.get(k).and_then(Value::as_u64).unwrap_or(0)
}
fn fvec(v: &Value, k: &str) -> Vec<f64> {
    v.get(k)
        .and_then(Value::as_array)
        .map(|a| a.iter().filter_map(Value::as_f64).collect())
        .unwrap_or_default()
}

/// Reads a train run's `summary.json` into the record.
pub fn fill_from_summary(rec: &mut RunRecord, s: &Value) {
    rec.stop_reason = match s.get("stop_reason") {
        Some(Value::String(x)) => x.clone(),
        Some(other) => other.to_string(),
        None => String::new(),
    };
    rec.wall_s = f(s, "wall_s");
    rec.env_steps = u(s, "env_steps");
    rec.env_steps_per_s = f(s, "env_steps_per_s");
    rec.updates = u(s, "updates");
    rec.updates_per_s = f(s, "updates_per_s");
    rec.attempts = u(s, "attempts");
    rec.team_success = f(s, "team_success_rate");
    rec.collisions = u(s, "collisions");
    rec.robots = u(s, "robots");
    rec.per_robot_success = s
        .get("per_robot")
        .and_then(Value::as_array)
        .map(|a| a.iter().map(|r| f(r, "success_rate")).collect())
        .unwrap_or_default();
}

/// Reads `eval --json` output.
pub fn eval_from_json(start_set: &str, v: &Value) -> EvalRecord {
    EvalRecord {
        start_set: start_set.to_string(),
        median_team_success: v.get("median_team_success").and_then(Value::as_f64),
        team_success_per_run: v
            .get("team_success_per_run")
            .and_then(Value::as_array)
            .map(|a| a.iter().map(Value::as_f64).collect())
            .unwrap_or_default(),
        per_agent_success: fvec(v, "per_agent_success"),
        per_run_agent_success: v
            .get("per_run")
            .and_then(Value::as_array)
            .map(|a| a.iter().map(|r| fvec(r, "per_agent_success")).collect())
            .unwrap_or_default(),
        collisions: u(v, "collisions"),
        goals: u(v, "goals"),
        lazy_index: f(v, "lazy_index"),
        mean_path_length: f(v, "mean_path_length"),
        median_team_success_episode_cut: None,
        error: None,
    }
}

/// Seeds, training budget (minutes) and the output directory (created, with `logs/`, and made
/// absolute) of an experiment from its command line and its plan's values.
pub(crate) fn run_settings(
    opts: &Options,
    plan_name: &str,
    plan_seeds: u32,
    budget_minutes: f64,
    quick_budget_minutes: f64,
) -> anyhow::Result<(u32, f64, PathBuf)> {
    let seeds = opts
        .seeds
        .unwrap_or(if opts.quick { 1 } else { plan_seeds })
        .max(1);
    let budget = opts.budget_minutes.unwrap_or(if opts.quick {
        quick_budget_minutes
    } else {
        budget_minutes
    });
    if !(budget > 0.0 && budget.is_finite()) {
        bail!("--budget-minutes {budget}: expected a positive number of minutes");
    }
    let out = opts.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "experiments/{plan_name}{}",
            if opts.quick { "-quick" } else { "" }
        ))
    });
    std::fs::create_dir_all(out.join("logs"))
        .with_context(|| format!("creating {}", out.display()))?;
    Ok((seeds, budget, out.canonicalize()?))
}

/// The results file an earlier run of a plan left in its output folder (the experiment goes on
/// from it), or empty results when there is none.
pub fn load_results<T: serde::de::DeserializeOwned + Default>(path: &Path) -> anyhow::Result<T> {
    match std::fs::read(path) {
        Ok(b) => serde_json::from_slice(&b)
            .with_context(|| format!("{}: not a results file", path.display())),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(T::default()),
        Err(e) => Err(e).with_context(|| format!("reading {}", path.display())),
    }
}

/// `host-trainer experiment ...`.
pub fn run(opts: &Options) -> anyhow::Result<()> {
    let plan = load_plan(&opts.kind)?;
    let (seeds, budget, out) = run_settings(
        opts,
        &plan.name,
        plan.seeds,
        plan.budget_minutes,
        plan.quick_budget_minutes,
    )?;
    let runs_dir = out.join("runs");
    let exe = std::env::current_exe().context("locating host-trainer")?;
    let results_path = out.join("results.json");
    let mut results: Results = load_results(&results_path)?;
    results.plan = plan.name.clone();
    results.title = plan.title.clone();
    let seeds = if opts.re_eval {
        // Testing again keeps what the runs were trained with.
        if results.runs.is_empty() {
            bail!(
                "--re-eval: {} has no trained runs to test again",
                results_path.display()
            );
        }
        opts.seeds.unwrap_or(results.seeds).max(1)
    } else {
        results.quick = opts.quick;
        results.budget_minutes = budget;
        results.seeds = seeds;
        seeds
    };
    let total = plan.env.len() * plan.variant.len() * seeds as usize;
    // The runs still to do, in plan order (environment, variant, seed).
    let mut todo = std::collections::VecDeque::new();
    let mut k = 0;
    for env in &plan.env {
        for var in &plan.variant {
            for seed in 1..=seeds as u64 {
                k += 1;
                let name = format!("{}-{}-s{seed}", var.name, env.name);
                let done = results.runs.iter().any(|r| r.name == name);
                if done && !opts.re_eval {
                    eprintln!("[{k}/{total}] {name}: already in results.json, skipped");
                    continue;
                }
                if !done && opts.re_eval {
                    eprintln!("[{k}/{total}] {name}: not trained yet, nothing to test again");
                    continue;
                }
                todo.push_back((k, name, env, var, seed));
            }
        }
    }
    let ctx = RunContext {
        exe: &exe,
        out: &out,
        runs_dir: &runs_dir,
        plan: &plan,
        budget,
        sets: &opts.sets,
        total,
    };
    let jobs = opts.jobs.max(1);
    let todo = std::sync::Mutex::new(todo);
    let shared = std::sync::Mutex::new((results, None::<anyhow::Error>));
    std::thread::scope(|scope| {
        for _ in 0..jobs {
            // The queue's guard is moved into the closure and dropped there: no lock is held
            // while a run trains.
            scope.spawn(|| {
                while let Some((k, name, env, var, seed)) =
                    todo.lock().ok().and_then(|mut q| q.pop_front())
                {
                    if opts.re_eval {
                        eprintln!("[{k}/{total}] {name}: testing again");
                        let evals = test_run(&ctx, &name, env);
                        let Ok(mut guard) = shared.lock() else { break };
                        let (results, err) = &mut *guard;
                        if let Some(rec) = results.runs.iter_mut().find(|r| r.name == name) {
                            rec.evals = evals;
                        }
                        if let Err(e) = write_outputs(&out, results) {
                            err.get_or_insert(e);
                        }
                        continue;
                    }
                    let rec = run_one(&ctx, k, &name, env, var, seed);
                    let Ok(mut guard) = shared.lock() else { break };
                    let (results, err) = &mut *guard;
                    results.runs.push(rec);
                    if let Err(e) = write_outputs(&out, results) {
                        err.get_or_insert(e);
                    }
                }
            });
        }
    });
    let (results, err) = shared
        .into_inner()
        .map_err(|_| anyhow::anyhow!("an experiment worker panicked"))?;
    if let Some(e) = err {
        return Err(e);
    }
    write_outputs(&out, &results)?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}

/// What every run of one experiment shares.
pub(crate) struct RunContext<'a> {
    pub(crate) exe: &'a Path,
    pub(crate) out: &'a Path,
    pub(crate) runs_dir: &'a Path,
    pub(crate) plan: &'a Plan,
    pub(crate) budget: f64,
    pub(crate) sets: &'a [String],
    pub(crate) total: usize,
}

/// Trains one run as a child process, then tests it from each of the environment's start sets.
/// Failures are recorded in the returned record, never returned: the experiment goes on.
pub(crate) fn run_one(
    ctx: &RunContext,
    k: usize,
    name: &str,
    env: &EnvSpec,
    var: &VariantSpec,
    seed: u64,
) -> RunRecord {
    eprintln!("[{k}/{}] {name}: training {} min", ctx.total, ctx.budget);
    let t0 = Instant::now();
    let mut rec = RunRecord {
        name: name.to_string(),
        env: env.name.clone(),
        variant: var.name.clone(),
        learner: var.learner.clone(),
        seed,
        ..Default::default()
    };
    let mut cmd = Command::new(ctx.exe);
    cmd.arg("train")
        .arg("--config")
        .arg(&env.config)
        .arg("--budget-minutes")
        .arg(ctx.budget.to_string())
        .arg("--name")
        .arg(name)
        .arg("--seed")
        .arg(seed.to_string())
        .arg("--no-eval")
        .arg("--set")
        .arg(format!(
            "run.runs_dir={:?}",
            ctx.runs_dir.display().to_string()
        ));
    for s in var.sets.iter().chain(ctx.sets.iter()) {
        cmd.arg("--set").arg(s);
    }
    let run_path = ctx.runs_dir.join(name);
    match run_child(cmd, &ctx.out.join("logs").join(format!("{name}.train.log"))) {
        Ok((ok, _, rss)) => {
            rec.max_rss_kb = rss;
            if !ok {
                rec.error = Some(format!("train exited non-zero (logs/{name}.train.log)"));
            }
        }
        Err(e) => rec.error = Some(format!("{e:#}")),
    }
    match std::fs::read(run_path.join("summary.json"))
        .ok()
        .and_then(|b| serde_json::from_slice::<Value>(&b).ok())
    {
        Some(s) => fill_from_summary(&mut rec, &s),
        None => {
            rec.error.get_or_insert_with(|| "no summary.json".into());
        }
    }
    if run_path.join("checkpoint").exists() {
        rec.evals = test_run(ctx, name, env);
    }
    eprintln!(
        "[{k}/{}] {name}: {} in {:.0} s, train success {:.3}, tests {:?}",
        ctx.total,
        rec.error.as_deref().unwrap_or("ok"),
        t0.elapsed().as_secs_f64(),
        rec.team_success,
        rec.evals
            .iter()
            .map(|e| (e.start_set.clone(), e.median_team_success))
            .collect::<Vec<_>>()
    );
    rec
}

/// Tests a trained run from each of the environment's start sets (`host-trainer eval` children,
/// the paper's protocol). A failed test is recorded in its record, never returned.
fn test_run(ctx: &RunContext, name: &str, env: &EnvSpec) -> Vec<EvalRecord> {
    let run_path = ctx.runs_dir.join(name);
    let eval = |set: &str, limit_from: LimitFrom| {
        let mut cmd = Command::new(ctx.exe);
        cmd.arg("eval")
            .arg("--checkpoint")
            .arg(&run_path)
            .arg("--map")
            .arg(&env.map)
            .arg("--start-set")
            .arg(set)
            .arg("--runs")
            .arg(ctx.plan.eval_runs.to_string())
            .arg("--minutes")
            .arg(ctx.plan.eval_minutes.to_string())
            .arg("--limit-from")
            .arg(limit_from.name())
            .arg("--json");
        let suffix = match limit_from {
            LimitFrom::Attempt => "",
            LimitFrom::Episode => ".episode",
        };
        let log = ctx
            .out
            .join("logs")
            .join(format!("{name}.eval-{set}{suffix}.log"));
        run_child(cmd, &log)
    };
    let mut evals = Vec::new();
    for set in &env.eval_start_sets {
        let ev = match eval(set, LimitFrom::Attempt) {
            Ok((true, stdout, _)) => match serde_json::from_str::<Value>(&stdout) {
                Ok(v) => EvalRecord {
                    // The same tests under the training's 500-step episodes, for comparison.
                    median_team_success_episode_cut: match eval(set, LimitFrom::Episode) {
                        Ok((true, out, _)) => serde_json::from_str::<Value>(&out)
                            .ok()
                            .and_then(|v| v.get("median_team_success").and_then(Value::as_f64)),
                        _ => None,
                    },
                    ..eval_from_json(set, &v)
                },
                Err(e) => EvalRecord {
                    start_set: set.clone(),
                    error: Some(format!("eval output not JSON: {e}")),
                    ..Default::default()
                },
            },
            Ok((false, _, _)) => EvalRecord {
                start_set: set.clone(),
                error: Some(format!("eval failed (logs/{name}.eval-{set}.log)")),
                ..Default::default()
            },
            Err(e) => EvalRecord {
                start_set: set.clone(),
                error: Some(format!("{e:#}")),
                ..Default::default()
            },
        };
        evals.push(ev);
    }
    evals
}

/// Writes results.json, report.md and the figures (atomically).
pub fn write_outputs(out: &Path, results: &Results) -> anyhow::Result<()> {
    write_atomic(
        &out.join("results.json"),
        &serde_json::to_vec_pretty(results)?,
    )?;
    let figs = write_figures(out, results);
    let md = render_report(results, &figs);
    write_atomic(&out.join("report.md"), md.as_bytes())
}

/// The paper's numbers (docs/paper-facts.md#results, Sec. V), as fractions. `measure` is one of
/// `train` (team training success), `collisions` (Env1 training collisions), `test:<start set>`.
pub fn paper_value(learner: &str, env: &str, measure: &str) -> Option<f64> {
    let col = match learner {
        "cma-sa-cc" => 0,
        "madpg-tdec" => 1,
        "stapp" => 2,
        _ => return None,
    };
    let row: [f64; 3] = match (env, measure) {
        ("env1", "train") => [0.5453, 0.4498, 0.35],
        ("env2", "train") => [0.5776, 0.2261, 0.1101],
        ("env1", "collisions") => [427390.0, 837078.0, 813172.0],
        ("env1", "test:training") => [0.67, 0.42, 0.36],
        ("env1", "test:centre") => [0.69, 0.61, 0.20],
        ("env2", "test:training") => [0.91, 0.13, 0.0001],
        _ => return None,
    };
    Some(row[col])
}

pub(crate) fn median(v: &[f64]) -> Option<f64> {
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

/// "median [min-max]" over seeds, as percent.
pub(crate) fn pct_spread(v: &[f64]) -> String {
    match median(v) {
        None => "no data".into(),
        Some(m) if v.len() == 1 => format!("{:.1}%", 100.0 * m),
        Some(m) => {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            format!("{:.1}% [{:.1}-{:.1}]", 100.0 * m, 100.0 * lo, 100.0 * hi)
        }
    }
}

pub(crate) fn num_spread(v: &[f64], prec: usize) -> String {
    match median(v) {
        None => "-".into(),
        Some(m) if v.len() == 1 => format!("{m:.prec$}"),
        Some(m) => {
            let lo = v.iter().cloned().fold(f64::INFINITY, f64::min);
            let hi = v.iter().cloned().fold(f64::NEG_INFINITY, f64::max);
            format!("{m:.prec$} [{lo:.prec$}-{hi:.prec$}]")
        }
    }
}

fn paper_pct(v: Option<f64>) -> String {
    v.map(|x| format!("{:.2}%", 100.0 * x))
        .unwrap_or_else(|| "-".into())
}

/// Successful runs of (env, variant).
fn group<'a>(r: &'a Results, env: &str, variant: &str) -> Vec<&'a RunRecord> {
    r.runs
        .iter()
        .filter(|x| x.env == env && x.variant == variant && x.error.is_none())
        .collect()
}

fn test_medians(runs: &[&RunRecord], set: &str) -> Vec<f64> {
    test_values(runs, set, |e| e.median_team_success)
}

fn test_values(
    runs: &[&RunRecord],
    set: &str,
    value: impl Fn(&EvalRecord) -> Option<f64>,
) -> Vec<f64> {
    runs.iter()
        .filter_map(|r| {
            r.evals
                .iter()
                .find(|e| e.start_set == set && e.error.is_none())
                .and_then(&value)
        })
        .collect()
}

/// A goal from the paper's table and whether the results meet it (None: no data).
#[derive(Debug, Clone, PartialEq)]
pub struct Goal {
    pub text: String,
    pub met: Option<bool>,
    pub detail: String,
}

/// The paper's goals for CMA-SA&CC, judged on the median over seeds.
pub fn goals(r: &Results) -> Vec<Goal> {
    let mut g = Vec::new();
    let med = |env: &str, var: &str, set: &str| median(&test_medians(&group(r, env, var), set));
    for (env, set, target) in [
        ("env1", "training", 0.67),
        ("env1", "centre", 0.69),
        ("env2", "training", 0.91),
    ] {
        let m = med(env, "cma-sa-cc", set);
        g.push(Goal {
            text: format!(
                "CMA-SA&CC {env} test median from the {set} start >= {:.0}%",
                100.0 * target
            ),
            met: m.map(|m| m >= target),
            detail: m
                .map(|m| format!("{:.1}%", 100.0 * m))
                .unwrap_or_else(|| "no data".into()),
        });
        let u = median(&test_values(&group(r, env, "cma-sa-cc"), set, |e| {
            e.median_team_success_episode_cut
        }));
        if let Some(u) = u {
            g.push(Goal {
                text: format!(
                    "CMA-SA&CC {env} episode-cut test median from the {set} start >= {:.0}% \
                     (the tests cut into 500-step episodes; for comparison)",
                    100.0 * target
                ),
                met: Some(u >= target),
                detail: format!("{:.1}%", 100.0 * u),
            });
        }
    }
    let envs: Vec<String> = {
        let mut e: Vec<String> = r.runs.iter().map(|x| x.env.clone()).collect();
        e.dedup();
        e.sort();
        e.dedup();
        e
    };
    for env in &envs {
        // Per 1000 environment steps: the learners run at different speeds within one budget.
        let coll = |v: &str| {
            median(
                &group(r, env, v)
                    .iter()
                    .filter(|x| x.env_steps > 0)
                    .map(|x| 1000.0 * x.collisions as f64 / x.env_steps as f64)
                    .collect::<Vec<_>>(),
            )
        };
        let (c, m, s) = (coll("cma-sa-cc"), coll("madpg-tdec"), coll("stapp"));
        let met = match (c, m, s) {
            (Some(c), Some(m), Some(s)) => Some(c < m && c < s),
            _ => None,
        };
        g.push(Goal {
            text: format!(
                "CMA-SA&CC {env}: fewer training collisions (per env step) than both baselines"
            ),
            met,
            detail: format!(
                "training collisions per 1000 env steps {} / {} / {} (CMA / MADPG / STAPP)",
                opt(c),
                opt(m),
                opt(s)
            ),
        });
        let sets: Vec<String> = {
            let mut s: Vec<String> = group(r, env, "cma-sa-cc")
                .iter()
                .flat_map(|x| x.evals.iter().map(|e| e.start_set.clone()))
                .collect();
            s.sort();
            s.dedup();
            s
        };
        for set in sets {
            let (c, m, s) = (
                med(env, "cma-sa-cc", &set),
                med(env, "madpg-tdec", &set),
                med(env, "stapp", &set),
            );
            let met = match (c, m, s) {
                (Some(c), Some(m), Some(s)) => Some(c > m && m > s),
                _ => None,
            };
            let p = |x: Option<f64>| {
                x.map(|x| format!("{:.1}%", 100.0 * x))
                    .unwrap_or_else(|| "-".into())
            };
            g.push(Goal {
                text: format!("ranking CMA-SA&CC > MADPG-TDEC > STAPP, {env} test from {set}"),
                met,
                detail: format!("{} / {} / {}", p(c), p(m), p(s)),
            });
        }
    }
    g
}

fn opt(x: Option<f64>) -> String {
    x.map(|x| format!("{x:.1}")).unwrap_or_else(|| "-".into())
}

fn variants_in_order(r: &Results) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for x in &r.runs {
        if !v.contains(&x.variant) {
            v.push(x.variant.clone());
        }
    }
    v
}
fn envs_in_order(r: &Results) -> Vec<String> {
    let mut v: Vec<String> = Vec::new();
    for x in &r.runs {
        if !v.contains(&x.env) {
            v.push(x.env.clone());
        }
    }
    v
}

/// The markdown report. `figs` are file names (relative to the report) of written figures.
pub fn render_report(r: &Results, figs: &[String]) -> String {
    use std::fmt::Write;
    let mut s = String::new();
    let _ = writeln!(s, "# {}\n", r.title);
    let _ = writeln!(
        s,
        "Plan `{}`{}, {} seed(s), {} min of training per run (wall clock, this machine); tests: \
         the paper's protocol (5 runs x 1200 steps of 0.25 s, median team success over runs), \
         then the median over seeds with [min-max] over seeds. A test run is continuous, as the \
         paper's: the 500-step limit applies to each goal attempt (a timeout is 500 steps without \
         reaching the goal); \"episode-cut\" below it is the same test cut into the training's \
         500-step episodes, where each cut attempt counts as a failure (two per robot per run, \
         which cap that number at goals / (goals + 4) for two robots). Paper: 19 h (Env1) / 15 h \
         (Env2) of Gazebo training. Runs finished: {} ({} failed).\n",
        r.plan,
        if r.quick { " (--quick)" } else { "" },
        r.seeds,
        r.budget_minutes,
        r.runs.len(),
        r.runs.iter().filter(|x| x.error.is_some()).count()
    );
    for env in envs_in_order(r) {
        let _ = writeln!(s, "## {env}\n");
        let sets: Vec<String> = {
            let mut v: Vec<String> = Vec::new();
            for x in r.runs.iter().filter(|x| x.env == env) {
                for e in &x.evals {
                    if !v.contains(&e.start_set) {
                        v.push(e.start_set.clone());
                    }
                }
            }
            v
        };
        let mut head = String::from(
            "| variant | runs | train team success (paper) | train per robot | train collisions (paper) | per 1000 steps |",
        );
        let mut sep = String::from("|---|---|---|---|---|---|");
        for set in &sets {
            let _ = write!(head, " test {set} (paper) | test collisions {set} |");
            sep.push_str("---|---|");
        }
        head.push_str(" lazy index | path m/goal | wall s | env steps | steps/s | updates | ms/update | peak RSS MB |");
        sep.push_str("---|---|---|---|---|---|---|---|");
        let _ = writeln!(s, "{head}\n{sep}");
        for var in variants_in_order(r) {
            let all: Vec<&RunRecord> = r
                .runs
                .iter()
                .filter(|x| x.env == env && x.variant == var)
                .collect();
            if all.is_empty() {
                continue;
            }
            let g = group(r, &env, &var);
            let learner = all[0].learner.clone();
            let col =
                |fun: &dyn Fn(&RunRecord) -> f64| g.iter().map(|x| fun(x)).collect::<Vec<f64>>();
            let robots = g
                .iter()
                .map(|x| x.per_robot_success.len())
                .max()
                .unwrap_or(0);
            let per_robot: Vec<String> = (0..robots.min(4))
                .map(|i| {
                    pct_spread(
                        &g.iter()
                            .filter_map(|x| x.per_robot_success.get(i).copied())
                            .collect::<Vec<_>>(),
                    )
                })
                .collect();
            let mut row = format!(
                "| {var} | {}/{} | {} ({}) | {}{} | {} ({}) | {} |",
                g.len(),
                all.len(),
                pct_spread(&col(&|x| x.team_success)),
                paper_pct(paper_value(&learner, &env, "train")),
                per_robot.join(" / "),
                if robots > 4 { " / ..." } else { "" },
                num_spread(&col(&|x| x.collisions as f64), 0),
                paper_value(&learner, &env, "collisions")
                    .map(|v| format!("{v:.0} in 19 h"))
                    .unwrap_or_else(|| "-".into()),
                num_spread(
                    &g.iter()
                        .filter(|x| x.env_steps > 0)
                        .map(|x| 1000.0 * x.collisions as f64 / x.env_steps as f64)
                        .collect::<Vec<_>>(),
                    1
                ),
            );
            let mut lazy = Vec::new();
            let mut path = Vec::new();
            for set in &sets {
                let ev: Vec<&EvalRecord> = g
                    .iter()
                    .filter_map(|x| {
                        x.evals
                            .iter()
                            .find(|e| &e.start_set == set && e.error.is_none())
                    })
                    .collect();
                // The index is undefined without goals (eval reports 0 then).
                lazy.extend(ev.iter().filter(|e| e.goals > 0).map(|e| e.lazy_index));
                path.extend(
                    ev.iter()
                        .filter(|e| e.goals > 0)
                        .map(|e| e.mean_path_length),
                );
                let cut: Vec<f64> = ev
                    .iter()
                    .filter_map(|e| e.median_team_success_episode_cut)
                    .collect();
                let _ = write!(
                    row,
                    " {} ({}){} | {} |",
                    pct_spread(
                        &ev.iter()
                            .filter_map(|e| e.median_team_success)
                            .collect::<Vec<_>>()
                    ),
                    paper_pct(paper_value(&learner, &env, &format!("test:{set}"))),
                    if cut.is_empty() {
                        String::new()
                    } else {
                        format!("<br>episode-cut {}", pct_spread(&cut))
                    },
                    num_spread(
                        &ev.iter().map(|e| e.collisions as f64).collect::<Vec<_>>(),
                        0
                    ),
                );
            }
            let _ = write!(
                row,
                " {} | {} | {} | {} | {} | {} | {} | {} |",
                num_spread(&lazy, 2),
                num_spread(&path, 2),
                num_spread(&col(&|x| x.wall_s), 0),
                num_spread(&col(&|x| x.env_steps as f64), 0),
                num_spread(&col(&|x| x.env_steps_per_s), 1),
                num_spread(&col(&|x| x.updates as f64), 0),
                num_spread(
                    &g.iter()
                        .filter(|x| x.updates_per_s > 0.0)
                        .map(|x| 1000.0 / x.updates_per_s)
                        .collect::<Vec<_>>(),
                    1
                ),
                num_spread(&col(&|x| x.max_rss_kb as f64 / 1024.0), 0),
            );
            let _ = writeln!(s, "{row}");
        }
        s.push('\n');
    }
    let gl = goals(r);
    let _ = writeln!(
        s,
        "## Goals (the paper's table)\n\n| goal | result | value |\n|---|---|---|"
    );
    for g in &gl {
        let flag = match g.met {
            Some(true) => "met",
            Some(false) => "NOT met",
            None => "no data",
        };
        let _ = writeln!(s, "| {} | {flag} | {} |", g.text, g.detail);
    }
    let failed: Vec<&RunRecord> = r.runs.iter().filter(|x| x.error.is_some()).collect();
    if !failed.is_empty() {
        let _ = writeln!(s, "\n## Failed runs\n");
        for x in failed {
            let _ = writeln!(s, "- `{}`: {}", x.name, x.error.as_deref().unwrap_or(""));
        }
    }
    let eval_errs: Vec<String> = r
        .runs
        .iter()
        .flat_map(|x| {
            x.evals.iter().filter_map(move |e| {
                e.error
                    .as_ref()
                    .map(|m| format!("- `{}` {}: {m}", x.name, e.start_set))
            })
        })
        .collect();
    if !eval_errs.is_empty() {
        let _ = writeln!(s, "\n## Failed tests\n\n{}", eval_errs.join("\n"));
    }
    if !figs.is_empty() {
        let _ = writeln!(s, "\n## Figures\n");
        for f in figs {
            let _ = writeln!(s, "![{f}]({f})");
        }
    }
    let _ = writeln!(
        s,
        "\nPer-run training curves, heat maps and trajectories: `runs/<run>/plots/`. Raw numbers: \
         `results.json`; child logs: `logs/`."
    );
    s
}

/// Figures: the test medians per variant (one dot per seed), box plots of the evaluation runs
/// (host-trainer's `plots::eval_box`), and for more than one robot count the cost against robots.
/// Plot errors are reported in the file list as missing figures, never fatal.
fn write_figures(out: &Path, r: &Results) -> Vec<String> {
    let mut figs = Vec::new();
    for env in envs_in_order(r) {
        for var in variants_in_order(r) {
            let g = group(r, &env, &var);
            let mut by_set: BTreeMap<String, Vec<(Vec<f64>, f64)>> = BTreeMap::new();
            for x in &g {
                for e in x.evals.iter().filter(|e| e.error.is_none()) {
                    let runs = by_set.entry(e.start_set.clone()).or_default();
                    for (i, t) in e.team_success_per_run.iter().enumerate() {
                        runs.push((
                            e.per_run_agent_success.get(i).cloned().unwrap_or_default(),
                            t.unwrap_or(f64::NAN),
                        ));
                    }
                }
            }
            for (set, per_run) in by_set {
                let name = format!("box-{env}-{var}-{set}.png");
                let title = format!("{var} on {env} from {set} (all seeds)");
                if plots::eval_box(&out.join(&name), &per_run, &title).is_ok() {
                    figs.push(name);
                }
            }
        }
        let name = format!("tests-{env}.png");
        if test_dots(&out.join(&name), r, &env).is_ok() {
            figs.push(name);
        }
    }
    let robots: Vec<u64> = {
        let mut v: Vec<u64> = r.runs.iter().map(|x| x.robots).collect();
        v.sort();
        v.dedup();
        v
    };
    if robots.len() > 1 && scaling_plot(&out.join("scaling.png"), r).is_ok() {
        figs.push("scaling.png".into());
    }
    figs
}

fn perr<E: std::fmt::Display>(e: E) -> anyhow::Error {
    anyhow::anyhow!("plotting: {e}")
}

/// Test median per (variant, start set), one dot per seed, with the paper's value as a cross.
fn test_dots(path: &Path, r: &Results, env: &str) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let mut cols: Vec<(String, String, Vec<f64>, Option<f64>)> = Vec::new();
    for var in variants_in_order(r) {
        let g = group(r, env, &var);
        let learner = g.first().map(|x| x.learner.clone()).unwrap_or_default();
        let mut sets: Vec<String> = g
            .iter()
            .flat_map(|x| x.evals.iter().map(|e| e.start_set.clone()))
            .collect();
        sets.sort();
        sets.dedup();
        for set in sets {
            let v = test_medians(&g, &set);
            cols.push((
                format!("{var}/{set}"),
                set.clone(),
                v,
                paper_value(&learner, env, &format!("test:{set}")),
            ));
        }
    }
    if cols.is_empty() {
        bail!("no tests");
    }
    let root = BitMapBackend::new(path, (300 + 140 * cols.len() as u32, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("{env}: test median team success per seed (x = paper)"),
            ("sans-serif", 20),
        )
        .margin(15)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-0.5f64..cols.len() as f64 - 0.5, 0f64..1.05f64)
        .map_err(perr)?;
    let labels: Vec<String> = cols.iter().map(|c| c.0.clone()).collect();
    chart
        .configure_mesh()
        .disable_x_mesh()
        .x_labels(cols.len())
        .x_label_formatter(&|x: &f64| {
            let i = x.round();
            if (x - i).abs() < 1e-6 && i >= 0.0 {
                labels.get(i as usize).cloned().unwrap_or_default()
            } else {
                String::new()
            }
        })
        .y_desc("median team success")
        .draw()
        .map_err(perr)?;
    for (i, (_, _, v, p)) in cols.iter().enumerate() {
        chart
            .draw_series(
                v.iter()
                    .map(|&y| Circle::new((i as f64, y), 5, BLUE.filled())),
            )
            .map_err(perr)?;
        if let Some(p) = p {
            chart
                .draw_series([Cross::new((i as f64, *p), 8, RED.stroke_width(2))])
                .map_err(perr)?;
        }
    }
    root.present().map_err(perr)?;
    Ok(())
}

/// Peak RSS and ms per update against robot count, one line per learner.
fn scaling_plot(path: &Path, r: &Results) -> anyhow::Result<()> {
    use plotters::prelude::*;
    let root = BitMapBackend::new(path, (1200, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(perr)?;
    let areas = root.split_evenly((1, 2));
    let mut learners: Vec<String> = r.runs.iter().map(|x| x.learner.clone()).collect();
    learners.sort();
    learners.dedup();
    let max_n = r.runs.iter().map(|x| x.robots).max().unwrap_or(1) as f64;
    type Getter = fn(&RunRecord) -> Option<f64>;
    let panels: [(&str, Getter); 2] = [
        ("trainer peak RSS (MB)", |x| {
            (x.max_rss_kb > 0).then(|| x.max_rss_kb as f64 / 1024.0)
        }),
        ("wall ms per update", |x| {
            (x.updates_per_s > 0.0).then(|| 1000.0 / x.updates_per_s)
        }),
    ];
    for (area, (label, get)) in areas.iter().zip(panels) {
        let ymax = r
            .runs
            .iter()
            .filter(|x| x.error.is_none())
            .filter_map(get)
            .fold(1.0f64, f64::max)
            * 1.1;
        let mut chart = ChartBuilder::on(area)
            .caption(label, ("sans-serif", 20))
            .margin(15)
            .x_label_area_size(40)
            .y_label_area_size(60)
            .build_cartesian_2d(0f64..max_n + 1.0, 0f64..ymax)
            .map_err(perr)?;
        chart
            .configure_mesh()
            .x_desc("robots")
            .y_desc(label)
            .draw()
            .map_err(perr)?;
        for (i, l) in learners.iter().enumerate() {
            let c = Palette99::pick(i).to_rgba();
            let mut pts: Vec<(f64, f64)> = r
                .runs
                .iter()
                .filter(|x| &x.learner == l && x.error.is_none())
                .filter_map(|x| get(x).map(|y| (x.robots as f64, y)))
                .collect();
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
            chart
                .draw_series(LineSeries::new(pts.clone(), c.stroke_width(2)))
                .map_err(perr)?
                .label(l.clone())
                .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c));
            chart
                .draw_series(pts.iter().map(|&p| Circle::new(p, 4, c.filled())))
                .map_err(perr)?;
        }
        chart
            .configure_series_labels()
            .background_style(WHITE.mix(0.8))
            .border_style(BLACK)
            .draw()
            .map_err(perr)?;
    }
    root.present().map_err(perr)?;
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn load_results_starts_fresh_only_when_there_is_no_file() {
        let dir = std::env::temp_dir().join(format!("load-results-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = dir.join("results.json");
        let fresh: Results = load_results(&p).unwrap();
        assert!(fresh.runs.is_empty());
        std::fs::write(&p, b"not json").unwrap();
        let e = load_results::<Results>(&p).unwrap_err();
        assert!(format!("{e:#}").contains("not a results file"), "{e:#}");
        // A folder where the file should be: a read error, not fresh results.
        std::fs::remove_file(&p).unwrap();
        std::fs::create_dir(&p).unwrap();
        assert!(load_results::<Results>(&p).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    fn run(
        env: &str,
        var: &str,
        seed: u64,
        train: f64,
        coll: u64,
        tests: &[(&str, f64)],
    ) -> RunRecord {
        RunRecord {
            name: format!("{var}-{env}-s{seed}"),
            env: env.into(),
            variant: var.into(),
            learner: var.into(),
            seed,
            robots: 2,
            stop_reason: "budget".into(),
            wall_s: 180.0,
            env_steps: 1500,
            env_steps_per_s: 8.3,
            updates: 1400,
            updates_per_s: 7.8,
            attempts: 30,
            team_success: train,
            per_robot_success: vec![train, train],
            collisions: coll,
            max_rss_kb: 300_000,
            evals: tests
                .iter()
                .map(|(set, m)| EvalRecord {
                    start_set: (*set).into(),
                    median_team_success: Some(*m),
                    team_success_per_run: vec![Some(*m); 5],
                    per_agent_success: vec![*m, *m],
                    per_run_agent_success: vec![vec![*m, *m]; 5],
                    collisions: 10,
                    goals: 20,
                    lazy_index: 0.5,
                    mean_path_length: 2.5,
                    median_team_success_episode_cut: Some((*m + 0.25).min(1.0)),
                    error: None,
                })
                .collect(),
            ..Default::default()
        }
    }

    fn synthetic() -> Results {
        let mut runs = Vec::new();
        for seed in 1..=3 {
            // CMA-SA&CC meets Env1 training start (0.70 >= 0.67) but not centre (0.50 < 0.69).
            runs.push(run(
                "env1",
                "cma-sa-cc",
                seed,
                0.6,
                100,
                &[("training", 0.70), ("centre", 0.50)],
            ));
            runs.push(run(
                "env1",
                "madpg-tdec",
                seed,
                0.4,
                200,
                &[("training", 0.40), ("centre", 0.60)],
            ));
            runs.push(run(
                "env1",
                "stapp",
                seed,
                0.3,
                300,
                &[("training", 0.30), ("centre", 0.10)],
            ));
        }
        let mut failed = run("env2", "cma-sa-cc", 1, 0.0, 0, &[]);
        failed.error = Some("train exited non-zero".into());
        runs.push(failed);
        Results {
            plan: "paper".into(),
            title: "test".into(),
            quick: true,
            budget_minutes: 3.0,
            seeds: 3,
            runs,
        }
    }

    #[test]
    fn report_has_paper_numbers_and_flags_goals() {
        let r = synthetic();
        let md = render_report(&r, &[]);
        // Paper values beside ours.
        assert!(md.contains("70.0% [70.0-70.0] (67.00%)"), "{md}");
        assert!(md.contains("50.0% [50.0-50.0] (69.00%)"), "{md}");
        assert!(md.contains("(54.53%)") && md.contains("(44.98%)") && md.contains("(35.00%)"));
        assert!(md.contains("427390 in 19 h"));
        let g = goals(&r);
        let find = |t: &str| g.iter().find(|x| x.text.contains(t)).map(|x| x.met);
        assert_eq!(find("env1 test median from the training"), Some(Some(true)));
        assert_eq!(find("env1 test median from the centre"), Some(Some(false)));
        // Episode-cut (a second accounting): 75% >= 69%, shown beside the headline number.
        assert_eq!(
            find("env1 episode-cut test median from the centre"),
            Some(Some(true))
        );
        assert!(md.contains("<br>episode-cut 75.0% [75.0-75.0]"), "{md}");
        // Env2's only run failed: no data, not "met".
        assert_eq!(find("env2 test median"), Some(None));
        assert_eq!(find("env1: fewer training collisions"), Some(Some(true)));
        assert_eq!(find("env1 test from training"), Some(Some(true)));
        // centre: 50% < 60% (MADPG): ranking refuted.
        assert_eq!(find("env1 test from centre"), Some(Some(false)));
        assert!(md.contains("| NOT met |") && md.contains("| met |") && md.contains("| no data |"));
        assert!(md.contains("## Failed runs") && md.contains("cma-sa-cc-env2-s1"));
        assert!(md.contains("3/3"));
        // 100 collisions in 1500 steps = 66.7 per 1000.
        assert!(md.contains("| 66.7 [66.7-66.7] |"), "{md}");
    }

    #[test]
    fn outputs_are_written_and_reloadable() {
        let dir = std::env::temp_dir().join(format!("exp-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let r = synthetic();
        write_outputs(&dir, &r).unwrap();
        let back: Results =
            serde_json::from_slice(&std::fs::read(dir.join("results.json")).unwrap()).unwrap();
        assert_eq!(back.runs.len(), r.runs.len());
        let md = std::fs::read_to_string(dir.join("report.md")).unwrap();
        assert!(md.contains("tests-env1.png"), "{md}");
        assert!(dir.join("tests-env1.png").exists());
        assert!(dir.join("box-env1-cma-sa-cc-centre.png").exists());
        let _ = std::fs::remove_dir_all(&dir);
    }

    #[test]
    fn summary_and_eval_json_are_read() {
        let s: Value = serde_json::from_str(
            r#"{"stop_reason":"budget","wall_s":181.5,"env_steps":1400,"env_steps_per_s":7.7,
                "updates":1300,"updates_per_s":7.1,"attempts":40,"team_success_rate":0.25,
                "collisions":12,"robots":2,"per_robot":[{"success_rate":0.3},{"success_rate":0.2}]}"#,
        )
        .unwrap();
        let mut rec = RunRecord::default();
        fill_from_summary(&mut rec, &s);
        assert_eq!((rec.env_steps, rec.collisions, rec.robots), (1400, 12, 2));
        assert_eq!(rec.per_robot_success, vec![0.3, 0.2]);
        let e: Value = serde_json::from_str(
            r#"{"median_team_success":0.4,"team_success_per_run":[0.4,0.5],"per_agent_success":[0.4,0.4],
                "collisions":3,"goals":7,"lazy_index":0.43,"mean_path_length":2.1,
                "per_run":[{"per_agent_success":[0.5,0.3]},{"per_agent_success":[0.4,0.6]}]}"#,
        )
        .unwrap();
        let ev = eval_from_json("centre", &e);
        assert_eq!(ev.goals, 7);
        assert_eq!(ev.per_run_agent_success[1], vec![0.4, 0.6]);
        assert_eq!(ev.median_team_success, Some(0.4));
        // A test in which no attempt finished is no data, not 0%.
        let none: Value = serde_json::from_str(
            r#"{"median_team_success":null,"team_success_per_run":[null,null],
                "per_agent_success":[null,null],"goals":0,"lazy_index":null,
                "mean_path_length":null,"per_run":[]}"#,
        )
        .unwrap();
        let ev0 = eval_from_json("training", &none);
        assert_eq!(ev0.median_team_success, None);
        assert_eq!(ev0.team_success_per_run, vec![None, None]);
        let mut run = RunRecord::default();
        run.evals.push(ev0);
        assert!(test_medians(&[&run], "training").is_empty());
        assert_eq!(pct_spread(&[]), "no data");
        assert_eq!(paper_value("stapp", "env2", "test:training"), Some(0.0001));
        assert_eq!(paper_value("cma-sa-cc", "env2", "test:centre"), None);
    }

    #[test]
    fn shipped_plans_parse() {
        let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("..");
        for k in ["paper", "ablations", "scaling", "twin-critics"] {
            let p = root.join(format!("configs/experiments/{k}.toml"));
            let plan = load_plan(p.to_str().unwrap()).unwrap();
            assert!(!plan.env.is_empty() && !plan.variant.is_empty(), "{k}");
            // Every variant's overrides apply to every environment's config.
            for env in &plan.env {
                for v in &plan.variant {
                    host_trainer::config::ExperimentConfig::load(&root.join(&env.config), &v.sets)
                        .unwrap_or_else(|e| panic!("{k}: {} on {}: {e:#}", v.name, env.name));
                }
            }
        }
    }
}
