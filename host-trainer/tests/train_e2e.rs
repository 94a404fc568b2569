//! `host-trainer train` end to end on Environment 1 with a small network: in-process and as two
//! processes (trainer + `sim-serve` child over iceoryx2), lockstep determinism of `metrics.csv`,
//! Ctrl-C, resume, eval and export-map.

use std::path::{Path, PathBuf};
use std::process::Command;

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_host-trainer")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

/// A small, fast variant of configs/env1.toml.
fn train(runs: &Path, name: &str, steps: u64, extra: &[&str]) -> std::process::Output {
    let mut c = Command::new(exe());
    c.current_dir(root())
        .args([
            "train",
            "--config",
            "configs/env1.toml",
            "--name",
            name,
            "--steps",
        ])
        .arg(steps.to_string())
        .arg("--set")
        .arg(format!("run.runs_dir=\"{}\"", runs.display()))
        .args([
            "--set",
            "learner.hidden=[32, 32]",
            "--set",
            "learner.batch=16",
            "--set",
            "learner.memory=2000",
        ])
        .args(["--set", "run.eval_runs=2", "--set", "run.eval_minutes=0.25"])
        .args(extra);
    c.output().expect("host-trainer runs")
}

fn ok(o: &std::process::Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstdout:\n{}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    );
}

#[test]
fn lockstep_metrics_identical_in_process_and_across_processes() {
    let dir = tempfile::tempdir().unwrap();
    let a = train(dir.path(), "a", 160, &["--in-process", "--no-eval"]);
    ok(&a);
    // The sim stepping while the learner trains changes nothing but the wall time.
    let b = train(
        dir.path(),
        "b",
        160,
        &[
            "--in-process",
            "--no-eval",
            "--set",
            "run.release_before_update=false",
        ],
    );
    ok(&b);
    let c = train(dir.path(), "c", 160, &["--no-eval"]);
    ok(&c);
    let m = |n: &str| std::fs::read_to_string(dir.path().join(n).join("metrics.csv")).unwrap();
    let (ma, mb, mc) = (m("a"), m("b"), m("c"));
    assert!(ma.lines().count() > 2, "some goal attempts finished:\n{ma}");
    assert_eq!(ma, mb, "same config and seed, same metrics (in-process)");
    assert_eq!(
        ma, mc,
        "two processes over iceoryx2 give the same metrics as one"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("c/summary.json")).unwrap())
            .unwrap();
    assert_eq!(s["env_steps"], 160);
    assert_eq!(s["stop_reason"], "budget");
    assert!(s["updates"].as_u64().unwrap() > 100);
    assert_eq!(s["counters"]["dropped_frames"], 0);
    let early = s["counters"]["released_before_update"].as_u64().unwrap();
    assert!(
        (100..160).contains(&early),
        "most steps release the sim before the updates, broadcast steps after: {early}"
    );
    let sb: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("b/summary.json")).unwrap())
            .unwrap();
    assert_eq!(sb["counters"]["released_before_update"], 0);
    for p in ["success_ratio.png", "heatmap.png", "trajectories.png"] {
        assert!(dir.path().join("c/plots").join(p).is_file(), "{p}");
    }
    assert!(dir.path().join("c/map.pgm").is_file());
    // A new seed changes the run.
    let d = train(
        dir.path(),
        "d",
        160,
        &["--in-process", "--no-eval", "--seed", "2"],
    );
    ok(&d);
    assert_ne!(ma, m("d"));
}

#[test]
fn resume_eval_and_export_map() {
    let dir = tempfile::tempdir().unwrap();
    let a = train(dir.path(), "r", 80, &["--in-process"]);
    ok(&a);
    let run = dir.path().join("r");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    // No data (null) exactly when no test attempt finished.
    let ev = &s["eval"];
    let finished = ["goals", "collisions", "timeouts"]
        .iter()
        .map(|k| ev[k].as_u64().unwrap())
        .sum::<u64>();
    assert_eq!(ev["median_team_success"].is_null(), finished == 0, "{s}");
    assert!(run.join("plots/eval_box.png").is_file());
    // A second train of the same name without --resume is refused.
    let again = train(dir.path(), "r", 10, &["--in-process"]);
    assert!(!again.status.success());
    assert!(String::from_utf8_lossy(&again.stderr).contains("--resume"));
    // Resume: steps continue, attempt numbers continue without gaps or repeats.
    let b = train(
        dir.path(),
        "r",
        60,
        &["--in-process", "--no-eval", "--resume"],
    );
    ok(&b);
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["env_steps"], 140);
    let rows = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    let ids: Vec<u64> = rows
        .lines()
        .skip(1)
        .map(|l| l.split(',').next().unwrap().parse().unwrap())
        .collect();
    assert!(
        ids.iter().enumerate().all(|(i, &v)| v == i as u64),
        "{ids:?}"
    );
    // eval on the other start set, JSON.
    let e = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(run.join("checkpoint"))
        .args([
            "--map",
            "maps/env1.toml",
            "--start-set",
            "centre",
            "--runs",
            "3",
            "--minutes",
            "0.25",
            "--json",
        ])
        .output()
        .unwrap();
    ok(&e);
    let v: serde_json::Value = serde_json::from_slice(&e.stdout).unwrap();
    for k in ["per_agent_success", "collisions"] {
        assert!(!v[k].is_null(), "{k} in {v}");
    }
    // Rates are no data without a finished attempt, ratios over goals without goals.
    let finished = ["goals", "collisions", "timeouts"]
        .iter()
        .map(|k| v[k].as_u64().unwrap())
        .sum::<u64>();
    assert_eq!(v["median_team_success"].is_null(), finished == 0, "{v}");
    for k in ["lazy_index", "mean_path_length"] {
        assert_eq!(v[k].is_null(), v["goals"] == 0, "{k} in {v}");
    }
    assert_eq!(v["runs"], 3);
    assert_eq!(v["steps_per_run"], 60);
    assert_eq!(v["policy_accepted"], true);
    // The test protocol limits each goal attempt, not 500-step episodes.
    assert_eq!(v["limit_from"], "attempt");
    assert_eq!(v["timeouts_after_goal"], 0);
    // Another map than the training one, cut into episodes like the training.
    let e2 = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args([
            "--map",
            "maps/env2.toml",
            "--runs",
            "1",
            "--minutes",
            "0.1",
            "--limit-from",
            "episode",
            "--set",
            "agent.shield.pass_straight=true",
            "--json",
        ])
        .output()
        .unwrap();
    ok(&e2);
    let v2: serde_json::Value = serde_json::from_slice(&e2.stdout).unwrap();
    assert_eq!(v2["limit_from"], "episode");
    // `--set` changes the run's config for the test and says so.
    assert_eq!(
        v2["sets"],
        serde_json::json!(["agent.shield.pass_straight=true"])
    );
    // ... and refuses what the config would refuse, naming the field.
    for (set, names) in [
        ("sim.attempt_slack=0.5", "sim.attempt_slack"),
        ("sim.no_such_key=1", "no_such_key"),
    ] {
        let bad = Command::new(exe())
            .current_dir(root())
            .args(["eval", "--checkpoint"])
            .arg(&run)
            .args(["--map", "maps/env1.toml", "--runs", "1", "--minutes", "0.1"])
            .args(["--set", set])
            .output()
            .unwrap();
        assert!(!bad.status.success(), "{set}");
        let err = String::from_utf8_lossy(&bad.stderr);
        assert!(err.contains(names), "{set}: {err}");
    }
    // A bad start set names what exists.
    let e3 = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args([
            "--map",
            "maps/env1.toml",
            "--start-set",
            "nope",
            "--runs",
            "1",
            "--minutes",
            "0.1",
        ])
        .output()
        .unwrap();
    assert!(!e3.status.success());
    assert!(String::from_utf8_lossy(&e3.stderr).contains("centre"));
    // A bad --limit-from says what is accepted.
    let e4 = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--map", "maps/env1.toml", "--limit-from", "goal"])
        .output()
        .unwrap();
    assert!(!e4.status.success());
    let err = String::from_utf8_lossy(&e4.stderr);
    assert!(err.contains("attempt") && err.contains("episode"), "{err}");
    // export-map.
    let out = dir.path().join("exported");
    let x = Command::new(exe())
        .args(["export-map", "--run"])
        .arg(&run)
        .arg("--out")
        .arg(&out)
        .output()
        .unwrap();
    ok(&x);
    let yaml = std::fs::read_to_string(out.join("map.yaml")).unwrap();
    assert!(yaml.contains("resolution: 0.075"));
}

#[test]
fn ctrl_c_stops_both_processes_with_checkpoint_and_metrics() {
    let dir = tempfile::tempdir().unwrap();
    let child = Command::new(exe())
        .current_dir(root())
        .args([
            "train",
            "--config",
            "configs/env1.toml",
            "--name",
            "int",
            "--budget-minutes",
            "5",
        ])
        .arg("--set")
        .arg(format!("run.runs_dir=\"{}\"", dir.path().display()))
        .args([
            "--set",
            "learner.hidden=[32, 32]",
            "--set",
            "learner.batch=16",
        ])
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let run = dir.path().join("int");
    // Wait until it trains (progress.csv gets its first row after progress_every_s = 5 s).
    let t0 = std::time::Instant::now();
    while !run.join("metrics.csv").is_file() && t0.elapsed().as_secs() < 60 {
        std::thread::sleep(std::time::Duration::from_millis(200));
    }
    std::thread::sleep(std::time::Duration::from_secs(4));
    // SAFETY: kill(2) on our own child.
    unsafe { libc::kill(child.id() as i32, libc::SIGINT) };
    let out = child.wait_with_output().unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["stop_reason"], "interrupted");
    assert!(s["env_steps"].as_u64().unwrap() > 0);
    let st: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("checkpoint/state.json")).unwrap())
            .unwrap();
    assert_eq!(st["env_step"], s["env_steps"]);
    let bytes = std::fs::metadata(run.join("metrics.csv")).unwrap().len();
    assert_eq!(
        st["metrics_bytes"].as_u64().unwrap(),
        bytes,
        "checkpoint holds the metrics position"
    );
    // The sim child is gone too: its iceoryx2 node is not alive.
    let id = std::fs::read_to_string(run.join("run_id")).unwrap();
    std::thread::sleep(std::time::Duration::from_millis(500));
    assert!(!transport::iox2::side_running(
        id.trim(),
        transport::iox2::Side::Sim
    ));
}

/// `host-trainer eval --json` on a run, with extra flags.
fn eval_json(run: &Path, extra: &[&str]) -> serde_json::Value {
    let e = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(run)
        .args(["--map", "maps/env1.toml", "--runs", "1", "--json"])
        .args(extra)
        .output()
        .unwrap();
    ok(&e);
    serde_json::from_slice(&e.stdout).unwrap()
}

/// A validation map on which robot 0 starts 0.1 m from its first goal: every validation run
/// finishes an attempt, so a score exists from the first validation on.
const NEAR_GOAL_MAP: &str = r#"
name = "near_goal"
[[rect]]
center = [0.0, -2.05]
size = [4.2, 0.1]
[[rect]]
center = [0.0, 2.05]
size = [4.2, 0.1]
[[rect]]
center = [-2.05, 0.0]
size = [0.1, 4.2]
[[rect]]
center = [2.05, 0.0]
size = [0.1, 4.2]
[[start_set]]
name = "near"
poses = [[0.0, 0.0, 0.0], [0.0, 1.5, 0.0]]
[goals]
first = [0.1, 0.0]
list = [[0.1, 0.0], [1.0, -1.0], [-1.0, -1.0]]
"#;

#[test]
fn validation_keeps_the_best_checkpoint_and_eval_uses_it() {
    let dir = tempfile::tempdir().unwrap();
    let vmap = dir.path().join("near_goal.toml");
    std::fs::write(&vmap, NEAR_GOAL_MAP).unwrap();
    let a = train(
        dir.path(),
        "v",
        120,
        &[
            "--in-process",
            "--set",
            "run.validate_every_steps=40",
            "--set",
            "run.validate_runs=1",
            "--set",
            "run.validate_minutes=0.25",
            "--set",
            &format!("run.validate_maps=[\"{}\"]", vmap.display()),
            "--set",
            "run.eval_runs=1",
        ],
    );
    ok(&a);
    let run = dir.path().join("v");
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    let val = &s["validation"];
    assert!(val["count"].as_u64().unwrap() >= 2, "{val}");
    assert!(
        val["wall_s_per_validation"].as_f64().unwrap() > 0.0,
        "{val}"
    );
    // progress.csv carries the scores.
    let progress = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    assert!(
        progress.lines().next().unwrap().ends_with(
            ",validation_score,best_validation_score,host_heartbeats_dropped,host_silent,\
                 host_gone,host_rejoined"
        ),
        "{progress}"
    );
    assert!(val["best_score"].as_f64().unwrap() > 0.0, "{val}");
    // The best checkpoint holds its score and step; the test at the end used it.
    let best: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(run.join("checkpoint-best/state.json")).unwrap(),
    )
    .unwrap();
    assert_eq!(best["best_validation_score"], val["best_score"]);
    assert_eq!(best["env_step"], val["best_step"]);
    assert!(val["best_score"].as_f64() >= val["last_score"].as_f64());
    assert!(run.join("checkpoint-best/learner").exists());
    assert!(
        s["eval"]["checkpoint"]
            .as_str()
            .unwrap()
            .ends_with("checkpoint-best"),
        "{}",
        s["eval"]
    );
    // eval on the run directory picks the best one, `--use-checkpoint last` the last.
    let v = eval_json(&run, &["--minutes", "0.1"]);
    assert!(v["checkpoint"]
        .as_str()
        .unwrap()
        .ends_with("checkpoint-best"));
    let v = eval_json(&run, &["--minutes", "0.1", "--use-checkpoint", "last"]);
    assert!(v["checkpoint"].as_str().unwrap().ends_with("checkpoint"));
}

#[test]
fn eval_drivers_agents_attempt_limit_and_no_data() {
    let dir = tempfile::tempdir().unwrap();
    ok(&train(dir.path(), "d", 40, &["--in-process", "--no-eval"]));
    let run = dir.path().join("d");
    // Chance on three robots (the run trained two), the path-scaled attempt limit.
    let v = eval_json(
        &run,
        &[
            "--minutes",
            "0.25",
            "--driver",
            "random",
            "--agents",
            "3",
            "--attempt-limit",
            "path",
        ],
    );
    assert_eq!(
        (&v["driver"], &v["agents"], &v["attempt_limit"]),
        (&"random".into(), &3.into(), &"path".into())
    );
    assert_eq!(v["per_agent_success"].as_array().unwrap().len(), 3);
    let v = eval_json(&run, &["--minutes", "0.25", "--driver", "advice"]);
    assert_eq!(
        (&v["driver"], &v["attempt_limit"]),
        (&"advice".into(), &"fixed".into())
    );
    // Five steps from the training starts: no attempt can finish, which is no data, not 0%.
    let v = eval_json(&run, &["--minutes", "0.02"]);
    assert_eq!(v["steps_per_run"], 5);
    assert!(v["median_team_success"].is_null(), "{v}");
    assert!(v["team_success_per_run"][0].is_null(), "{v}");
    let text = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args([
            "--map",
            "maps/env1.toml",
            "--runs",
            "1",
            "--minutes",
            "0.02",
        ])
        .output()
        .unwrap();
    ok(&text);
    let out = String::from_utf8_lossy(&text.stdout);
    assert!(out.contains("median_team_success no data"), "{out}");
    // A bad driver says what is accepted.
    let bad = Command::new(exe())
        .current_dir(root())
        .args(["eval", "--checkpoint"])
        .arg(&run)
        .args(["--map", "maps/env1.toml", "--driver", "chance"])
        .output()
        .unwrap();
    assert!(!bad.status.success());
    let err = String::from_utf8_lossy(&bad.stderr);
    assert!(err.contains("advice") && err.contains("random"), "{err}");
}
