//! The child-process driver every experiment shares: a queue of work items on a few threads, each
//! result merged and the outputs written after every item, and the `host-trainer train` and
//! `host-trainer eval` children of one run.
//!
//! Trainer memory is the child's peak resident set (`VmHWM` in `/proc/<pid>/status`, polled while
//! it runs).

use super::plan::{EnvSpec, Plan, VariantSpec};
use super::records::{eval_from_json, fill_from_summary, EvalRecord, RunRecord};
use anyhow::Context;
use serde_json::Value;
use sim_host::episode::LimitFrom;
use std::path::Path;
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

/// Works through `items` on `jobs` threads. `work` runs one item with no lock held (it may train
/// or test for minutes); `merge` then folds its outcome into `results` and `save` writes the
/// outputs, both under the lock, so an interrupted experiment keeps every finished item. A failed
/// save does not stop the other items: the first such error is returned at the end.
pub(super) fn run_queue<I: Send, O, R: Send>(
    jobs: usize,
    items: Vec<I>,
    results: R,
    work: impl Fn(I) -> O + Sync,
    merge: impl Fn(&mut R, O) + Sync,
    save: impl Fn(&R) -> anyhow::Result<()> + Sync,
) -> anyhow::Result<R> {
    let queue = std::sync::Mutex::new(std::collections::VecDeque::from(items));
    let shared = std::sync::Mutex::new((results, None::<anyhow::Error>));
    std::thread::scope(|scope| {
        for _ in 0..jobs.max(1) {
            // The queue's guard is moved into the closure and dropped there: no lock is held
            // while an item runs.
            scope.spawn(|| {
                while let Some(item) = queue.lock().ok().and_then(|mut q| q.pop_front()) {
                    let outcome = work(item);
                    let Ok(mut guard) = shared.lock() else { break };
                    let (results, err) = &mut *guard;
                    merge(results, outcome);
                    if let Err(e) = save(results) {
                        err.get_or_insert(e);
                    }
                }
            });
        }
    });
    let (results, err) = shared
        .into_inner()
        .map_err(|_| anyhow::anyhow!("an experiment worker panicked"))?;
    match err {
        Some(e) => Err(e),
        None => Ok(results),
    }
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

/// What every run of one experiment shares.
pub(super) struct RunContext<'a> {
    pub(super) exe: &'a Path,
    pub(super) out: &'a Path,
    pub(super) runs_dir: &'a Path,
    pub(super) plan: &'a Plan,
    pub(super) budget: f64,
    pub(super) sets: &'a [String],
    pub(super) total: usize,
}

/// Trains one run as a child process, then tests it from each of the environment's start sets.
/// Failures are recorded in the returned record, never returned: the experiment goes on.
pub(super) fn run_one(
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
    let sets = match var.train_sets() {
        Ok(s) => s,
        Err(e) => {
            rec.error = Some(format!("{e:#}"));
            return rec;
        }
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
    for s in sets.iter().chain(ctx.sets.iter()) {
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
pub(super) fn test_run(ctx: &RunContext, name: &str, env: &EnvSpec) -> Vec<EvalRecord> {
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
