//! What an experiment records (`results.json`): one record per trained run with its tests, read
//! from the children's `summary.json` and `eval --json` output.

use anyhow::Context;
use serde::{Deserialize, Serialize};
use serde_json::Value;
use std::path::Path;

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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::experiment::paper::paper_value;
    use crate::experiment::stats::{pct_spread, test_medians};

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
}
