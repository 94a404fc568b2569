//! Several robot hosts, one trainer, over Zenoh on 127.0.0.1: a lockstep run with the trainer
//! listening and two `sim-serve --connect` robot-host processes (one robot each) gives the same
//! `metrics.csv` as the same run over iceoryx2 with one sim process; so does a run in which one
//! host is stopped (SIGSTOP) for 3 s and continued, with the stop counted; a host SIGKILLed and
//! started again rejoins the run with the current policy; over mutual TLS the run is the same, and
//! a host with a certificate of another CA is refused; a foreign session that calls itself one of
//! the hosts and sends what a process without the key can changes nothing.
//!
//! The runs of this file take turns (`ONE_AT_A_TIME`): each is timing-free, but a loaded machine
//! would otherwise stretch the stopped host's silence counts.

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

static ONE_AT_A_TIME: std::sync::Mutex<()> = std::sync::Mutex::new(());

fn free_endpoint() -> String {
    let port = std::net::TcpListener::bind("127.0.0.1:0")
        .unwrap()
        .local_addr()
        .unwrap()
        .port();
    format!("tcp/127.0.0.1:{port}")
}

/// The run's `metrics.csv` over iceoryx2 (one sim process) with `extra` settings.
fn iceoryx2_metrics(runs: &Path, name: &str, extra: &[&str]) -> String {
    let base = train(runs, name, extra).output().unwrap();
    assert!(
        base.status.success(),
        "{}",
        String::from_utf8_lossy(&base.stderr)
    );
    std::fs::read_to_string(runs.join(name).join("metrics.csv")).unwrap()
}

/// A Zenoh trainer on `ep` waiting for hosts h0 and h1, once its run files are there.
fn zenoh_trainer(runs: &Path, name: &str, ep: &str, extra: &[&str]) -> Kill {
    let mut args = vec!["--transport", "zenoh", "--listen", ep, "--hosts", "h0,h1"];
    args.extend_from_slice(extra);
    let trainer = Kill(
        train(runs, name, &args)
            .stderr(Stdio::inherit())
            .spawn()
            .unwrap(),
    );
    // The robot hosts need the run's config, id and key: a real host gets a copy of these files.
    let run = runs.join(name);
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
    trainer
}

/// `sim-serve --connect ep --host name --robots robots` of run `run`.
fn robot_host(run: &Path, ep: &str, name: &str, robots: &str, stderr: Stdio) -> Kill {
    robot_host_with(run, ep, name, robots, stderr, &[])
}

fn robot_host_with(
    run: &Path,
    ep: &str,
    name: &str,
    robots: &str,
    stderr: Stdio,
    extra: &[String],
) -> Kill {
    Kill(
        Command::new(exe())
            .current_dir(root())
            .args(["sim-serve", "--run"])
            .arg(run)
            .args(["--connect", ep, "--host", name, "--robots", robots])
            .args(extra)
            .stderr(stderr)
            .spawn()
            .unwrap(),
    )
}

/// The env_step of the last row of the run's progress.csv (0 before the first).
fn progress_step(run: &Path) -> u64 {
    let p = std::fs::read_to_string(run.join("progress.csv")).unwrap_or_default();
    p.lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .last()
        .unwrap_or(0)
}

/// Waits until the trainer has done `step` environment steps; fails if it ended first.
fn wait_step(trainer: &mut Kill, run: &Path, step: u64) {
    let t = Instant::now();
    while progress_step(run) < step {
        assert!(
            trainer.0.try_wait().unwrap().is_none(),
            "the trainer ended before step {step}"
        );
        assert!(
            t.elapsed() < Duration::from_secs(300),
            "no step {step} within 300 s"
        );
        std::thread::sleep(Duration::from_millis(10));
    }
}

fn summary(run: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(run.join("summary.json")).unwrap()).unwrap()
}

/// Progress rows often enough to see where the run is (progress.csv only; metrics are not
/// touched by it).
const PROGRESS: [&str; 2] = ["--set", "run.progress_every_s=0.02"];

#[test]
fn two_robot_hosts_over_zenoh_give_the_metrics_of_one_sim_over_iceoryx2() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let a = iceoryx2_metrics(dir.path(), "iox2", &[]);
    let ep = free_endpoint();
    let mut trainer = zenoh_trainer(dir.path(), "zenoh", &ep, &[]);
    let run = dir.path().join("zenoh");
    let mut h0 = robot_host(&run, &ep, "h0", "0..1", Stdio::inherit());
    let mut h1 = robot_host(&run, &ep, "h1", "1..2", Stdio::inherit());
    let s = wait_exit(&mut trainer, Duration::from_secs(600), "the Zenoh trainer");
    assert!(s.success(), "trainer exit {s:?}");
    // The hosts end with their trainer (its session is gone).
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());

    let b = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(a.lines().count() > 2, "some goal attempts finished:\n{a}");
    assert_eq!(
        a, b,
        "two robot hosts over Zenoh give the metrics of one sim over iceoryx2"
    );
    let s = summary(&run);
    assert_eq!(s["env_steps"], STEPS);
    assert_eq!(s["stop_reason"], "budget");
    assert_eq!(s["counters"]["incomplete_groups"], 0, "{s}");
    assert_eq!(s["counters"]["dropped_frames"], 0, "{s}");
    let hosts = &s["counters"]["hosts"];
    assert_eq!(
        (&hosts["silent"], &hosts["gone"], &hosts["rejoined"]),
        (&0.into(), &0.into(), &0.into()),
        "{s}"
    );
}

/// One robot host stopped (SIGSTOP) for 3 s in the middle of a lockstep run, then continued:
/// the run waits for it, nothing is lost (metrics.csv is the undisturbed run's), and the counters
/// say what happened: a silence longer than run.peer_timeout_s (1 s), no connection lost, no
/// rejoin, a gap of about 3 s (at least 2 s) between two of its heartbeats.
#[test]
fn a_robot_host_stopped_for_3_s_loses_nothing_and_is_counted() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let undisturbed = iceoryx2_metrics(dir.path(), "iox2", &PROGRESS);
    let ep = free_endpoint();
    let timeout = ["--set", "run.peer_timeout_s=1.0"];
    let extra = [PROGRESS, timeout].concat();
    let mut trainer = zenoh_trainer(dir.path(), "zenoh", &ep, &extra);
    let run = dir.path().join("zenoh");
    let mut h0 = robot_host(&run, &ep, "h0", "0..1", Stdio::inherit());
    let mut h1 = robot_host(&run, &ep, "h1", "1..2", Stdio::inherit());
    wait_step(&mut trainer, &run, STEPS / 8);
    let pid = h1.0.id() as libc::pid_t;
    // SAFETY: signals to our own child process, which is still running (not yet waited for).
    assert_eq!(unsafe { libc::kill(pid, libc::SIGSTOP) }, 0);
    let stopped_at = progress_step(&run);
    std::thread::sleep(Duration::from_secs(3));
    let during = progress_step(&run);
    assert_eq!(unsafe { libc::kill(pid, libc::SIGCONT) }, 0);
    // progress.csv lags a step or two behind the trainer; 3 s of running would be hundreds.
    assert!(
        during < stopped_at + 10,
        "the run waited for the stopped host (steps {stopped_at} -> {during})"
    );
    let s = wait_exit(&mut trainer, Duration::from_secs(600), "the Zenoh trainer");
    assert!(s.success(), "trainer exit {s:?}");
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());

    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(undisturbed.lines().count() > 2, "{undisturbed}");
    assert_eq!(metrics, undisturbed, "nothing lost to the stop");
    let s = summary(&run);
    assert_eq!(s["env_steps"], STEPS);
    assert_eq!(s["stop_reason"], "budget");
    let c = &s["counters"];
    assert_eq!(c["incomplete_groups"], 0, "{s}");
    assert_eq!(c["dropped_frames"], 0, "{s}");
    assert_eq!(c["transport"]["lost"], 0, "{s}");
    let hosts = &c["hosts"];
    assert!(
        hosts["silent"].as_u64().unwrap() >= 1,
        "the stop is a silence: {s}"
    );
    assert_eq!(hosts["gone"], 0, "a 3 s stop is within Zenoh's lease: {s}");
    assert_eq!(hosts["rejoined"], 0, "{s}");
    assert_eq!(hosts["dropped"], 0, "{s}");
    // The stop lasts at least 3 s; a heartbeat the host sent just before it may reach the trainer
    // late (a loaded machine), so the measured gap can be shorter, but never near the 1 s timeout.
    assert!(hosts["longest_gap_ms"].as_u64().unwrap() >= 2000, "{s}");
    // progress.csv's last row says the same.
    let p = std::fs::read_to_string(run.join("progress.csv")).unwrap();
    let header: Vec<&str> = p.lines().next().unwrap().split(',').collect();
    let last: Vec<&str> = p.lines().last().unwrap().split(',').collect();
    let col = |n: &str| last[header.iter().position(|h| *h == n).unwrap()];
    assert_eq!(col("host_silent"), hosts["silent"].to_string());
    assert_eq!((col("host_gone"), col("host_rejoined")), ("0", "0"));
}

/// One robot host SIGKILLed in the middle of a lockstep run (run.host_lost = "wait") and started
/// again: the trainer waits, the new process rejoins at the trainer's step with the current policy
/// (the only policy sent after the first one: periodic and on-request broadcasts are off here),
/// and the run ends on budget. Its world copy started anew at that step, so the metrics equal the
/// undisturbed run's only up to it.
#[test]
fn a_killed_robot_host_started_again_rejoins_with_the_current_policy() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let quiet = [
        "--set",
        "broadcast.policy_every_steps=1000000",
        "--set",
        "broadcast.on_request=false",
    ];
    let extra = [&PROGRESS[..], &quiet[..]].concat();
    let undisturbed = iceoryx2_metrics(dir.path(), "iox2", &extra);
    let ep = free_endpoint();
    let mut trainer = zenoh_trainer(dir.path(), "zenoh", &ep, &extra);
    let run = dir.path().join("zenoh");
    let mut h0 = robot_host(&run, &ep, "h0", "0..1", Stdio::inherit());
    let mut h1 = robot_host(&run, &ep, "h1", "1..2", Stdio::inherit());
    wait_step(&mut trainer, &run, STEPS / 4);
    h1.0.kill().unwrap(); // SIGKILL
    h1.0.wait().unwrap();
    let killed_at = progress_step(&run);
    std::thread::sleep(Duration::from_millis(500));
    assert!(progress_step(&run) < killed_at + 10, "the trainer waits");
    let mut h1 = robot_host(&run, &ep, "h1", "1..2", Stdio::piped());
    let s = wait_exit(&mut trainer, Duration::from_secs(600), "the Zenoh trainer");
    assert!(s.success(), "trainer exit {s:?}");
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());
    let mut err = String::new();
    use std::io::Read;
    h1.0.stderr
        .take()
        .unwrap()
        .read_to_string(&mut err)
        .unwrap();

    let s = summary(&run);
    assert_eq!(s["env_steps"], STEPS, "{s}");
    assert_eq!(s["stop_reason"], "budget");
    let c = &s["counters"];
    let hosts = &c["hosts"];
    assert_eq!(hosts["gone"], 1, "{s}");
    assert_eq!(hosts["rejoined"], 1, "{s}");
    assert_eq!(hosts["dropped"], 0, "{s}");
    assert_eq!(
        c["policies_sent"], 2,
        "the first policy and the rejoin's: {s}"
    );
    // The restarted robots' first step has no transition yet (one needs two frames): that one
    // step's group misses robot 1, unless the killed process had sent it.
    assert!(c["incomplete_groups"].as_u64().unwrap() <= 1, "{s}");
    // What the restarted host says: where it started and its robots' policy versions.
    let line = err
        .lines()
        .find(|l| l.starts_with("robot host: started at step "))
        .unwrap_or_else(|| panic!("no end line from the restarted host:\n{err}"));
    let joined: u64 = line
        .trim_start_matches("robot host: started at step ")
        .split(',')
        .next()
        .unwrap()
        .parse()
        .unwrap();
    assert!(
        (STEPS / 4..STEPS).contains(&joined) && joined >= killed_at.saturating_sub(1),
        "it joined at the trainer's step: {line} (killed at {killed_at})"
    );
    let version = s["policy_version"].as_u64().unwrap();
    assert_eq!(version, 2, "{s}");
    assert!(
        line.ends_with(&format!("robots' policy versions [{version}, {version}]")),
        "its robots run the policy re-sent at the rejoin: {line}"
    );
    // Up to the rejoin the run is the undisturbed one; after it the restarted world differs.
    let upto = |m: &str| -> Vec<String> {
        m.lines()
            .skip(1)
            .filter(|l| {
                l.split(',')
                    .nth(1)
                    .and_then(|v| v.parse::<u64>().ok())
                    .is_some_and(|e| e <= joined)
            })
            .map(str::to_string)
            .collect()
    };
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(!upto(&undisturbed).is_empty(), "{undisturbed}");
    assert_eq!(upto(&metrics), upto(&undisturbed));
    assert_ne!(metrics, undisturbed, "the restarted world is another world");
}

/// A CA of the test's own (rcgen) and the PEM of its certificate.
fn test_ca(name: &str) -> (rcgen::Issuer<'static, rcgen::KeyPair>, String) {
    let key = rcgen::KeyPair::generate().unwrap();
    let mut p = rcgen::CertificateParams::new(Vec::<String>::new()).unwrap();
    p.is_ca = rcgen::IsCa::Ca(rcgen::BasicConstraints::Unconstrained);
    p.distinguished_name.push(rcgen::DnType::CommonName, name);
    let pem = p.self_signed(&key).unwrap().pem();
    (rcgen::Issuer::new(p, key), pem)
}

/// `dir/<stem>.pem` and `.key` (mode 0600): a certificate for `names` signed by `ca`.
fn test_cert(
    dir: &Path,
    stem: &str,
    names: &[&str],
    ca: &rcgen::Issuer<'static, rcgen::KeyPair>,
) -> (PathBuf, PathBuf) {
    use std::os::unix::fs::PermissionsExt;
    let key = rcgen::KeyPair::generate().unwrap();
    let mut p =
        rcgen::CertificateParams::new(names.iter().map(|s| s.to_string()).collect::<Vec<_>>())
            .unwrap();
    p.extended_key_usages = vec![
        rcgen::ExtendedKeyUsagePurpose::ServerAuth,
        rcgen::ExtendedKeyUsagePurpose::ClientAuth,
    ];
    let cert = p.signed_by(&key, ca).unwrap();
    let (c, k) = (
        dir.join(format!("{stem}.pem")),
        dir.join(format!("{stem}.key")),
    );
    std::fs::write(&c, cert.pem()).unwrap();
    std::fs::write(&k, key.serialize_pem()).unwrap();
    std::fs::set_permissions(&k, std::fs::Permissions::from_mode(0o600)).unwrap();
    (c, k)
}

/// The same two-host lockstep run over mutual TLS (`tls/127.0.0.1`, certificates the test makes
/// itself): a host h1 whose certificate another CA signed is refused (the trainer keeps waiting
/// for h1), the real h1 then joins, and metrics.csv is the iceoryx2 run's.
#[test]
fn over_tls_the_run_is_the_same_and_a_host_with_another_cas_certificate_is_refused() {
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let undisturbed = iceoryx2_metrics(dir.path(), "iox2", &PROGRESS);
    let pki = dir.path().join("pki");
    std::fs::create_dir_all(&pki).unwrap();
    let (ca, ca_pem) = test_ca("run CA");
    let (other, other_pem) = test_ca("another CA");
    let ca_file = pki.join("ca.pem");
    std::fs::write(&ca_file, &ca_pem).unwrap();
    std::fs::write(pki.join("other-ca.pem"), &other_pem).unwrap();
    let (tc, tk) = test_cert(&pki, "trainer", &["127.0.0.1"], &ca);
    let port = free_endpoint();
    let ep = port.replacen("tcp/", "tls/", 1);
    let sets = [
        format!("run.zenoh_tls_ca={:?}", ca_file.display().to_string()),
        format!("run.zenoh_tls_cert={:?}", tc.display().to_string()),
        format!("run.zenoh_tls_key={:?}", tk.display().to_string()),
    ];
    let mut extra: Vec<&str> = PROGRESS.to_vec();
    for s in &sets {
        extra.extend(["--set", s.as_str()]);
    }
    let mut trainer = zenoh_trainer(dir.path(), "zenoh", &ep, &extra);
    let run = dir.path().join("zenoh");
    let host_files = |stem: &str, signer| {
        let (c, k) = test_cert(&pki, stem, &[stem], signer);
        vec![
            "--tls-ca".to_string(),
            ca_file.display().to_string(),
            "--tls-cert".to_string(),
            c.display().to_string(),
            "--tls-key".to_string(),
            k.display().to_string(),
        ]
    };
    let mut h0 = robot_host_with(
        &run,
        &ep,
        "h0",
        "0..1",
        Stdio::inherit(),
        &host_files("h0", &ca),
    );
    // An intruder under h1's name, with a certificate of another CA: refused in the handshake.
    let mut intruder = robot_host_with(
        &run,
        &ep,
        "h1",
        "1..2",
        Stdio::inherit(),
        &host_files("intruder", &other),
    );
    std::thread::sleep(Duration::from_secs(3));
    assert_eq!(progress_step(&run), 0, "the trainer still waits for h1");
    assert!(trainer.0.try_wait().unwrap().is_none());
    assert!(
        intruder.0.try_wait().unwrap().is_none(),
        "it keeps trying, refused"
    );
    drop(intruder);
    let mut h1 = robot_host_with(
        &run,
        &ep,
        "h1",
        "1..2",
        Stdio::inherit(),
        &host_files("h1", &ca),
    );
    let s = wait_exit(
        &mut trainer,
        Duration::from_secs(600),
        "the Zenoh TLS trainer",
    );
    assert!(s.success(), "trainer exit {s:?}");
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());
    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(undisturbed.lines().count() > 2, "{undisturbed}");
    assert_eq!(metrics, undisturbed, "TLS changes the carrier only");
    let s = summary(&run);
    assert_eq!(s["env_steps"], STEPS);
    assert_eq!(s["counters"]["hosts"]["rejoined"], 0, "{s}");
    assert_eq!(s["counters"]["dropped_frames"], 0, "{s}");
}

/// Everything a Zenoh session without the run key can send as robot host h0, in the middle of
/// the run: garbage, frames under another key (join requests, heartbeats, transitions, update
/// requests), frames of another run under the right key, and frames under the right key whose
/// sequence numbers are not newer than their senders' last (what a recorder replays).
fn intruder_frames(run_id: u64, key: &shared::AuthKey) -> Vec<Vec<u8>> {
    use shared::{Heartbeat, Message, Pose2, Role, Transition, UpdateReason, UpdateRequest};
    let other = shared::AuthKey::new([0xA5; 32]);
    let beat = |step| {
        Message::Heartbeat(Heartbeat {
            role: Role::Sim,
            step,
            time_ms: 0,
            rejected: 0,
        })
    };
    let transition = Message::Transition(Transition {
        robot: 0,
        step: 60,
        episode: 0,
        obs: [0.5; shared::OBS_DIM],
        next_obs: [0.5; shared::OBS_DIM],
        action: 0,
        policy_action: 0,
        advised_action: 0,
        reward: 100.0,
        flags: shared::flags::GOAL | shared::flags::DONE,
        pose: Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: 0.0,
        },
        ranges_mm: [1000; shared::N_BEAMS],
        policy_version: 1,
    });
    let request = Message::UpdateRequest(UpdateRequest {
        robot: 0,
        reason: UpdateReason::Collision,
        have_version: 0,
    });
    let messages = [
        beat(shared::JOIN_STEP),
        beat(STEPS + 50),
        transition,
        request,
    ];
    let enc = |m: &Message, run: u64, seq: u64, k: &shared::AuthKey| {
        let mut b = vec![0u8; shared::MAX_FRAME];
        let n = shared::encode(m, run, seq, k, &mut b).unwrap();
        b.truncate(n);
        b
    };
    let mut frames: Vec<Vec<u8>> = (0..8u8)
        .map(|i| (0..(i as usize * 37 + 1)).map(|j| (j as u8) ^ i).collect())
        .collect();
    for (i, m) in messages.iter().enumerate() {
        let seq = u64::MAX - 10 + i as u64;
        frames.push(enc(m, run_id, seq, &other));
        frames.push(enc(m, run_id ^ 1, seq, key));
        frames.push(enc(m, run_id, 1, key));
    }
    frames
}

/// A foreign Zenoh session on the trainer's endpoint that calls itself robot host h0 (its
/// liveliness token and its key expression) and publishes [`intruder_frames`] changes nothing:
/// `metrics.csv` is the undisturbed iceoryx2 run's, nobody rejoins, and every frame is counted.
#[test]
fn a_foreign_zenoh_session_calling_itself_a_robot_host_changes_nothing_and_is_counted() {
    use transport::zenoh::{open_side, Endpoint, ZenohConfig};
    use transport::FrameTx;
    let _turn = ONE_AT_A_TIME.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let undisturbed = iceoryx2_metrics(dir.path(), "iox2", &PROGRESS);
    let ep = free_endpoint();
    let mut trainer = zenoh_trainer(dir.path(), "zenoh", &ep, &PROGRESS);
    let run = dir.path().join("zenoh");
    let mut h0 = robot_host(&run, &ep, "h0", "0..1", Stdio::inherit());
    let mut h1 = robot_host(&run, &ep, "h1", "1..2", Stdio::inherit());
    wait_step(&mut trainer, &run, STEPS / 4);
    let id = std::fs::read_to_string(run.join("run_id")).unwrap();
    let run_id = transport::run_id::parse(&id).unwrap();
    let key = host_trainer::run_dir::parse_key(
        std::fs::read_to_string(run.join("auth.key"))
            .unwrap()
            .trim(),
    )
    .unwrap();
    let frames = intruder_frames(run_id, &key);
    let (mut tx, _rx) = open_side(
        id.trim(),
        transport::iox2::Side::Sim,
        &ZenohConfig::new(Endpoint::Connect(ep.clone()), "h0"),
    )
    .unwrap();
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    for f in &frames {
        tx.send(f).unwrap();
    }
    // Batched as well, as the real hosts send a step.
    let refs: Vec<&[u8]> = frames.iter().map(|f| f.as_slice()).collect();
    tx.send_batch(&refs).unwrap();
    let s = wait_exit(&mut trainer, Duration::from_secs(600), "the Zenoh trainer");
    assert!(s.success(), "trainer exit {s:?}");
    assert!(wait_exit(&mut h0, Duration::from_secs(60), "robot host h0").success());
    assert!(wait_exit(&mut h1, Duration::from_secs(60), "robot host h1").success());
    drop(tx);

    let metrics = std::fs::read_to_string(run.join("metrics.csv")).unwrap();
    assert!(undisturbed.lines().count() > 2, "{undisturbed}");
    assert_eq!(metrics, undisturbed, "the intruder changed the run");
    let s = summary(&run);
    assert_eq!(s["env_steps"], STEPS);
    assert_eq!(s["stop_reason"], "budget");
    let c = &s["counters"];
    assert_eq!(c["hosts"]["rejoined"], 0, "a session is no join: {s}");
    assert_eq!(c["incomplete_groups"], 0, "{s}");
    // Sent twice (alone and batched). The sim heartbeats under the run key (another run's, and
    // h0's replayed join request and heartbeat) stop at the hosts' receiver; everything else
    // reaches the trainer's decoder and is dropped there.
    let sent = 2 * frames.len() as u64;
    let at_hosts_rx = c["host_heartbeats_dropped"].as_u64().unwrap();
    assert_eq!(at_hosts_rx, 2 * 2, "replayed h0 heartbeats: {s}");
    assert_eq!(
        c["dropped_frames"].as_u64().unwrap(),
        sent - at_hosts_rx,
        "{s}"
    );
    assert_eq!(
        c["replayed_frames"],
        2 * 2,
        "the transition and the request: {s}"
    );
}
