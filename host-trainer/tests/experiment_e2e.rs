//! `host-trainer experiment` end to end: the shipped plan of every registered learner
//! (`configs/experiments/learners.toml`), cut to one environment, a few seconds of training per
//! run and one short test, trains and tests every learner and writes its report.

use std::path::{Path, PathBuf};
use std::process::Command;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

#[test]
fn every_registered_learner_runs_through_an_experiment() {
    let shipped =
        std::fs::read_to_string(root().join("configs/experiments/learners.toml")).unwrap();
    let mut plan: toml::Table = shipped.parse().unwrap();
    let names: Vec<String> = plan["variant"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v["learner"].as_str().unwrap().to_string())
        .collect();
    for l in host_trainer::learners::names() {
        assert!(
            names.iter().any(|n| n == l),
            "learner {l} has no variant in configs/experiments/learners.toml"
        );
    }
    // One environment and the shortest tests: this checks the plumbing, not the learning.
    let env = plan["env"].as_array().unwrap()[0].clone();
    let mut env = env.as_table().unwrap().clone();
    env.insert(
        "eval_start_sets".into(),
        toml::Value::Array(vec!["training".into()]),
    );
    plan.insert(
        "env".into(),
        toml::Value::Array(vec![toml::Value::Table(env)]),
    );
    plan.insert("eval_runs".into(), 1.into());
    plan.insert("eval_minutes".into(), 0.02.into());
    let dir = tempfile::tempdir().unwrap();
    let plan_path = dir.path().join("plan.toml");
    std::fs::write(&plan_path, toml::to_string(&plan).unwrap()).unwrap();
    let out = dir.path().join("out");
    let o = Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .current_dir(root())
        .arg("experiment")
        .arg(&plan_path)
        .args(["--seeds", "1", "--budget-minutes", "0.04", "--out"])
        .arg(&out)
        .args(["--set", "learner.hidden=[16]", "--set", "learner.batch=8"])
        .args(["--set", "learner.memory=500"])
        .args(["--set", "run.process=\"in-process\""])
        .output()
        .unwrap();
    assert!(
        o.status.success(),
        "exit {:?}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let results: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("results.json")).unwrap()).unwrap();
    let runs = results["runs"].as_array().unwrap();
    assert_eq!(runs.len(), names.len(), "{results}");
    let report = std::fs::read_to_string(out.join("report.md")).unwrap();
    for r in runs {
        let name = r["name"].as_str().unwrap();
        assert!(r["error"].is_null(), "{name}: {}", r["error"]);
        assert!(r["env_steps"].as_u64().unwrap() > 0, "{name}: {r}");
        let ev = &r["evals"][0];
        assert!(ev["error"].is_null(), "{name}: test {ev}");
        // The child trained the plan's learner.
        let cfg: toml::Table =
            std::fs::read_to_string(out.join("runs").join(name).join("config.toml"))
                .unwrap()
                .parse()
                .unwrap();
        assert_eq!(
            cfg["learner"]["algorithm"].as_str(),
            r["learner"].as_str(),
            "{name}"
        );
        assert!(
            report.contains(&format!("| {} |", r["variant"].as_str().unwrap())),
            "{report}"
        );
    }
}
