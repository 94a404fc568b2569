//! Several robot hosts, one trainer, over Zenoh on 127.0.0.1: a lockstep run with the trainer
//! listening and two `sim-serve --connect` robot-host processes (one robot each) gives the same
//! `metrics.csv` as the same run over iceoryx2 with one sim process.

use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

fn exe() -> &'static str {
    env!("CARGO_BIN_EXE_host-trainer")
}

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

const STEPS: u64 = 400;

/// `host-trainer train` of a small configs/env1.toml (two robots), lockstep, no evaluation.
fn train(runs: &Path, name: &str, extra: &[&str]) -> Command {
    let mut c = Command::new(exe());
    c.current_dir(root())
        .args(["train", "--config", "configs/env1.toml", "--name", name])
        .args(["--steps", &STEPS.to_string(), "--no-eval"])
        .arg("--set")
        .arg(format!("run.runs_dir=\"{}\"", runs.display()))
        .args([
            "--set",
            "learner.hidden=[32, 32]",
            "--set",
            "learner.batch=16",
        ])
        .args(["--set", "learner.memory=2000", "--set", "run.plots=false"])
        .args(extra);
    c
}

/// Kills the child on drop (a failed assertion must not leave processes behind).
struct Kill(Child);
impl Drop for Kill {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn wait_exit(c: &mut Kill, limit: Duration, what: &str) -> std::process::ExitStatus {
    let t = Instant::now();
    loop {
        if let Some(s) = c.0.try_wait().unwrap() {
            return s;
        }
        assert!(
            t.elapsed() < limit,
            "{what} did not finish within {limit:?}"
        );
        std::thread::sleep(Duration::from_millis(50));
    }
}

#[test]
fn two_robot_hosts_over_zenoh_give_the_metrics_of_one_sim_over_iceoryx2() {
    let dir = tempfile::tempdir().unwrap();
    let base = train(dir.path(), "iox2", &[]).output().unwrap();
    assert!(
        base.status.success(),
        "{}",
        String::from_utf8_lossy(&base.stderr)
    );

    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    let ep = format!("tcp/127.0.0.1:{port}");
    let mut trainer = Kill(
        train(
            dir.path(),
            "zenoh",
            &["--transport", "zenoh", "--listen", &ep, "--hosts", "h0,h1"],
        )
        .stderr(Stdio::inherit())
        .spawn()
        .unwrap(),
    );
    // The robot hosts need the run's config, id and key: a real host gets a copy of these files.
    let run = dir.path().join("zenoh");
    let t = Instant::now();
    while !["config.toml", "run_id", "auth.key"]
        .iter()
        .all(|f| run.join(f).is_file())
    {
        assert!(
            t.elapsed() < Duration::from_secs(120),
            "the trainer wrote no run files"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    std::thread::sleep(Duration::from_millis(200));
    let host = |name: &str, robots: &str| {
        Kill(
            Command::new(exe())
                .current_dir(root())
                .args(["sim-serve", "--run"])
                .arg(&run)
                .args(["--connect", &ep, "--host", name, "--robots", robots])
                .spawn()
                .unwrap(),
        )
    };
    let mut h0 = host("h0", "0..1");
    let mut h1 = host("h1", "1..2");
    let s = wait_exit(&mut trainer, Duration::from_secs(600), "the Zenoh trainer");
    assert!(s.success(), "trainer exit {s:?}");
    // The hosts end with their trainer (its session is gone).
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());

    let m = |n: &str| std::fs::read_to_string(dir.path().join(n).join("metrics.csv")).unwrap();
    let (a, b) = (m("iox2"), m("zenoh"));
    assert!(a.lines().count() > 2, "some goal attempts finished:\n{a}");
    assert_eq!(
        a, b,
        "two robot hosts over Zenoh give the metrics of one sim over iceoryx2"
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap();
    assert_eq!(s["env_steps"], STEPS);
    assert_eq!(s["stop_reason"], "budget");
    assert_eq!(s["counters"]["incomplete_groups"], 0, "{s}");
    assert_eq!(s["counters"]["dropped_frames"], 0, "{s}");
}
