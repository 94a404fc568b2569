//! `host-trainer experiment crowds` end to end: a tiny crowds plan (two scenarios, 4 robots, a
//! few steps per test) trains the transfer plan's learners for a few seconds, tests them and the
//! untrained drivers, then tests the same runs again through `--trained` without training, and
//! a third call finds everything done.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn host_trainer(args: &[&str], extra: &[&Path]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_host-trainer"))
        .current_dir(root())
        .args(args)
        .args(extra)
        .output()
        .unwrap()
}

fn ok(o: &Output) {
    assert!(
        o.status.success(),
        "exit {:?}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
}

fn json(p: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(p).unwrap()).unwrap()
}

#[test]
fn crowds_trains_tests_reuses_a_training_and_resumes() {
    let dir = tempfile::tempdir().unwrap();
    let plan = dir.path().join("crowds.toml");
    std::fs::write(
        &plan,
        "name = \"crowds-e2e\"\ntitle = \"Crowds e2e\"\n\
         train_plan = \"configs/experiments/transfer.toml\"\n\
         scenarios = [\"circle\", \"doorway\"]\nprior_map = true\nquick_minutes = 0.05\n\
         [[protocol]]\nrobots = 4\nruns = 1\nminutes = 0.05\n\
         [[baseline]]\nname = \"orca\"\ndriver = \"orca\"\n\
         [[baseline]]\nname = \"advisor\"\ndriver = \"advice\"\n",
    )
    .unwrap();
    let plan = plan.to_str().unwrap();
    let (out, out2) = (dir.path().join("out"), dir.path().join("out2"));
    // 1. Train (a few seconds per learner) and test.
    let o = host_trainer(
        &[
            "experiment",
            plan,
            "--seeds",
            "1",
            "--budget-minutes",
            "0.03",
            "--jobs",
            "2",
            "--set",
            "learner.hidden=[16]",
            "--set",
            "learner.batch=8",
            "--set",
            "learner.memory=500",
            "--set",
            "run.process=\"in-process\"",
            "--out",
        ],
        &[&out],
    );
    ok(&o);
    let r = json(&out.join("results.json"));
    let runs = r["runs"].as_array().unwrap();
    assert_eq!(runs.len(), 3, "{r}");
    for x in runs {
        assert!(x["error"].is_null(), "{x}");
    }
    let tests = r["tests"].as_array().unwrap();
    // 2 scenarios x (3 learners + 2 baselines).
    assert_eq!(tests.len(), 10, "{r}");
    for t in tests {
        assert!(t["error"].is_null(), "{t}");
        assert_eq!(t["start_set"], "crowd", "{t}");
        assert_eq!(t["steps_per_run"], 12, "{t}");
    }
    assert!(tests.iter().any(|t| t["driver"] == "orca"));
    assert_eq!(r["reused_training"], false);
    let md = std::fs::read_to_string(out.join("report.md")).unwrap();
    assert!(
        md.contains("## Goals") && md.contains("| circle | 4 |"),
        "{md}"
    );
    assert!(out.join("crowds-success.png").is_file());
    assert!(out.join("scenarios/doorway-4-s1.toml").is_file());
    // 2. The same runs tested again from the first experiment's folder: nothing trained.
    let reuse = ["experiment", plan, "--seeds", "1", "--trained"];
    let o = host_trainer(&reuse, &[&out, Path::new("--out"), &out2]);
    ok(&o);
    let r2 = json(&out2.join("results.json"));
    assert_eq!(r2["runs"].as_array().unwrap().len(), 0, "{r2}");
    assert_eq!(r2["tests"].as_array().unwrap().len(), 10, "{r2}");
    assert_eq!(r2["reused_training"], true);
    assert_eq!(r2["trained_robots"], 4);
    let md = std::fs::read_to_string(out2.join("report.md")).unwrap();
    assert!(
        md.contains("policies trained by `experiment transfer`"),
        "{md}"
    );
    // 3. Again: every cell is done.
    let o = host_trainer(&reuse, &[&out, Path::new("--out"), &out2]);
    ok(&o);
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("0 of 5 test items to run"), "{err}");
    // 4. Independent runs: the noise level and run seeds reach the tests and the report, and a
    // folder of noise-free tests is not added to.
    let noisy = dir.path().join("crowds-noisy.toml");
    let text = std::fs::read_to_string(plan).unwrap().replace(
        "quick_minutes = 0.05\n",
        "quick_minutes = 0.05\nlidar_noise_std = 0.01\nindependent_runs = true\n",
    );
    std::fs::write(&noisy, text).unwrap();
    let noisy = noisy.to_str().unwrap();
    let out3 = dir.path().join("out3");
    let with_noise = ["experiment", noisy, "--seeds", "1", "--trained"];
    ok(&host_trainer(
        &with_noise,
        &[&out, Path::new("--out"), &out3],
    ));
    let r3 = json(&out3.join("results.json"));
    assert_eq!(
        (
            r3["lidar_noise_std"].as_f64(),
            r3["independent_runs"].as_bool()
        ),
        (Some(0.01), Some(true)),
        "{r3}"
    );
    assert_eq!(r3["tests"].as_array().unwrap().len(), 10, "{r3}");
    let md = std::fs::read_to_string(out3.join("report.md")).unwrap();
    assert!(
        md.contains("no two seeds share a run") && md.contains("(standard deviation 0.01 m)"),
        "{md}"
    );
    let o = host_trainer(&with_noise, &[&out, Path::new("--out"), &out2]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(
        err.contains("lidar_noise_std 0, the plan says 0.01"),
        "{err}"
    );
    // A folder without runs/ is refused, saying what is expected.
    let o = host_trainer(&reuse, &[dir.path(), Path::new("--out"), &out2]);
    assert!(!o.status.success());
    let err = String::from_utf8_lossy(&o.stderr);
    assert!(err.contains("no runs/ folder"), "{err}");
}
