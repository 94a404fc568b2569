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
//! Update cost is 1000 / `updates_per_s` of the run's `summary.json` (wall-clock per update
//! including the environment, so an upper bound).
//!
//! One concern per file: `plan` (the plan file and the run's settings), `driver` (the child
//! processes and the work queue, shared with `transfer`), `records` (`results.json`), `stats`
//! (medians over seeds), `paper` (the paper's numbers), `goals` (the paper's goals judged),
//! `report` (markdown and the outputs), `figures` (PNG), `transfer` (the zero-shot transfer
//! experiment, a plan of its own), `crowds` (the transfer training tested on crowd scenarios from
//! 4 to 64 robots, a plan of its own).

mod crowds;
mod driver;
mod figures;
mod goals;
mod paper;
mod plan;
mod records;
mod report;
mod stats;
#[cfg(test)]
mod testdata;
mod transfer;

use anyhow::bail;
use driver::RunContext;
use plan::{load_plan, run_settings, RunSettings};
use records::{load_results, EvalRecord, Results, RunRecord};
use report::write_outputs;
use std::path::PathBuf;

/// Command-line options of `experiment`.
#[derive(Debug, Clone, clap::Args)]
pub struct Options {
    /// paper | ablations | scaling | transfer | crowds, or a plan .toml file.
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
    /// `crowds` only: test the runs an earlier `experiment transfer` trained (its --out folder,
    /// holding runs/<variant>-train-s<seed>/) instead of training again.
    #[arg(long, value_name = "DIR")]
    pub trained: Option<PathBuf>,
}

/// `host-trainer experiment ...`: a transfer plan goes to [`transfer::run`], a crowds plan to
/// [`crowds::run`].
pub fn run(opts: &Options) -> anyhow::Result<()> {
    if crowds::is_crowds(&opts.kind) {
        return crowds::run(opts);
    }
    if let Some(dir) = &opts.trained {
        bail!(
            "--trained {}: only `experiment crowds` tests an earlier training; `{}` trains its own",
            dir.display(),
            opts.kind
        );
    }
    if transfer::is_transfer(&opts.kind) {
        return transfer::run(opts);
    }
    let plan = load_plan(&opts.kind)?;
    let RunSettings {
        seeds,
        budget,
        out,
        runs_dir,
        exe,
        results_path,
    } = run_settings(
        opts,
        &plan.name,
        plan.seeds,
        plan.budget_minutes,
        plan.quick_budget_minutes,
    )?;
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
    let mut todo = Vec::new();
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
                todo.push((k, name, env, var, seed));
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
    /// What one work item gives: a trained run, or new tests of a run already recorded.
    enum Done {
        Trained(Box<RunRecord>),
        Retested(String, Vec<EvalRecord>),
    }
    let results = driver::run_queue(
        opts.jobs,
        todo,
        results,
        |(k, name, env, var, seed)| {
            if opts.re_eval {
                eprintln!("[{k}/{total}] {name}: testing again");
                let evals = driver::test_run(&ctx, &name, env);
                Done::Retested(name, evals)
            } else {
                Done::Trained(Box::new(driver::run_one(&ctx, k, &name, env, var, seed)))
            }
        },
        |results, done| match done {
            Done::Trained(rec) => results.runs.push(*rec),
            Done::Retested(name, evals) => {
                if let Some(rec) = results.runs.iter_mut().find(|r| r.name == name) {
                    rec.evals = evals;
                }
            }
        },
        |results| write_outputs(&out, results),
    )?;
    write_outputs(&out, &results)?;
    eprintln!("report: {}", out.join("report.md").display());
    Ok(())
}
