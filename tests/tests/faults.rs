//! Fault tests of the two-process system.
//!
//! Processes here are real: a foreign process is this test executable started
//! again with `--ignored --exact <entry>` and an environment variable saying
//! what to do.

use agent_core::{
    ActionSource, Agent, AgentConfig, CollisionConfig, Driver, ExploreConfig, Outbox,
    PolicyStorage, SensorFrame,
};
use sha2::{Digest, Sha256};
use shared::quant::{quantize_into, BlobView, FloatLayer};
use shared::{
    AuthKey, Heartbeat, Message, PolicyChunk, PolicyHeader, Pose2, Role, ALL_ROBOTS, CHUNK_BYTES,
    MAX_FRAME, N_ACTIONS, N_BEAMS, OBS_DIM,
};
use std::io::{BufRead, BufReader, Write};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use transport::iox2::{open_sim_side, open_trainer_side, open_tx, Direction, Iox2Config};
use transport::process::ChildGuard;
use transport::{FrameRx, FrameTx};

/// The run's real key (the trainer and the robots share it).
static KEY: std::sync::LazyLock<AuthKey> = std::sync::LazyLock::new(|| AuthKey::new([0x5A; 32]));
/// What a foreign process might sign with: not the run's key.
static FOREIGN_KEY: std::sync::LazyLock<AuthKey> =
    std::sync::LazyLock::new(|| AuthKey::new([0xA5; 32]));

/// The next envelope sequence number of this process: from its start time in ns, as the host
/// processes count (`transport::host_seq_start`), so a restarted trainer process is newer.
fn next_seq() -> u64 {
    static BASE: std::sync::OnceLock<u64> = std::sync::OnceLock::new();
    static N: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
    let base = *BASE.get_or_init(transport::host_seq_start);
    base + N.fetch_add(1, std::sync::atomic::Ordering::Relaxed)
}

fn run_u64(run: &str) -> u64 {
    run.bytes().fold(0xcbf2_9ce4_8422_2325u64, |h, b| {
        (h ^ b as u64).wrapping_mul(0x100_0000_01b3)
    })
}

fn enc(m: &Message, run: u64, key: &AuthKey) -> Vec<u8> {
    let mut b = vec![0u8; MAX_FRAME];
    let n = shared::encode(m, run, next_seq(), key, &mut b).unwrap();
    b.truncate(n);
    b
}

/// A 29-48-5 policy that always prefers action `favourite`, as signed wire frames.
fn policy_frames(run: u64, version: u32, favourite: usize, key: &AuthKey) -> Vec<Vec<u8>> {
    let w0: Vec<f32> = (0..OBS_DIM * 48)
        .map(|i| ((i * 31 % 61) as f32 - 30.0) / 1000.0)
        .collect();
    let w1: Vec<f32> = (0..48 * N_ACTIONS)
        .map(|i| ((i * 7 % 41) as f32 - 20.0) / 1000.0)
        .collect();
    let mut b1 = [0f32; N_ACTIONS];
    b1[favourite] = 5.0;
    let layers = [
        FloatLayer {
            inputs: OBS_DIM,
            outputs: 48,
            weights: &w0,
            bias: &[0.0; 48],
        },
        FloatLayer {
            inputs: 48,
            outputs: N_ACTIONS,
            weights: &w1,
            bias: &b1,
        },
    ];
    let mut blob = vec![0u8; agent_core::POLICY_BLOB_MAX];
    let info = quantize_into(&layers, &[], &mut blob).unwrap();
    blob.truncate(info.blob_len);
    let view = BlobView::parse(&blob).unwrap();
    let count = blob.len().div_ceil(CHUNK_BYTES);
    let mut v = vec![enc(
        &Message::PolicyHeader(PolicyHeader {
            target: ALL_ROBOTS,
            version,
            layers: heapless::Vec::from_slice(view.shapes()).unwrap(),
            input_shift: view.input_shift(),
            blob_len: blob.len() as u32,
            chunk_count: count as u16,
            blob_sha256: Sha256::digest(&blob).into(),
        }),
        run,
        key,
    )];
    for i in 0..count {
        let s = i * CHUNK_BYTES;
        v.push(enc(
            &Message::PolicyChunk(PolicyChunk {
                target: ALL_ROBOTS,
                version,
                index: i as u16,
                count: count as u16,
                bytes: heapless::Vec::from_slice(&blob[s..(s + CHUNK_BYTES).min(blob.len())])
                    .unwrap(),
            }),
            run,
            key,
        ));
    }
    v
}

fn sensor(step: u32) -> SensorFrame {
    SensorFrame {
        step,
        pose: Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        },
        ranges: [3.5; N_BEAMS],
        goal: (2.0, 0.0),
        collided: false,
        goal_reached: false,
        episode_start: step == 0,
    }
}

/// Every kind of junk a foreign process can put on a run's `down` service.
fn foreign_frames(run: u64) -> Vec<Vec<u8>> {
    let mut v = Vec::new();
    // Random bytes of random lengths (a fixed LCG: reproducible).
    let mut x = 0x1234_5678_9abc_def0u64;
    for _ in 0..200 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let len = (x >> 54) as usize % MAX_FRAME;
        let f: Vec<u8> = (0..len)
            .map(|i| (x.rotate_left(i as u32 % 64) >> 13) as u8)
            .collect();
        v.push(f);
    }
    // Garbage that starts like a real envelope: right version and kind byte, right run id.
    for kind in 1u8..=7 {
        let mut f = vec![shared::PROTOCOL_VERSION, kind];
        f.extend_from_slice(&run.to_le_bytes());
        f.extend_from_slice(&[0; 40]);
        v.push(f);
    }
    // A complete, well-formed policy that favours action 0, signed with the wrong key.
    v.extend(policy_frames(run, 9, 0, &FOREIGN_KEY));
    // The same policy for another run, signed with the right key (a replay across runs).
    v.extend(policy_frames(run ^ 1, 10, 0, &KEY));
    // A well-formed policy whose tag bytes were flipped.
    let mut flipped = policy_frames(run, 11, 0, &KEY);
    for f in flipped.iter_mut() {
        let last = f.len() - 1;
        f[last] ^= 0x80;
    }
    v.extend(flipped);
    // A valid trainer heartbeat of another run (tag fine, run id wrong).
    v.push(enc(
        &Message::Heartbeat(Heartbeat {
            role: Role::Trainer,
            step: 3,
            time_ms: 0,
            rejected: 0,
        }),
        run ^ 2,
        &KEY,
    ));
    // Forged every-step kinds (no key): a neighbour's forecast, which the robot would yield
    // to; before protocol version 3 these carried only a CRC-32.
    v.push(enc(
        &Message::PoseForecast(shared::PoseForecast {
            robot: 3,
            step: 1,
            x: 0.3,
            y: 0.0,
            pred_x: 0.2,
            pred_y: 0.0,
            priority: true,
        }),
        run,
        &FOREIGN_KEY,
    ));
    v
}

/// Entry of the foreign process (started by `a_foreign_publisher_changes_nothing`).
#[test]
#[ignore = "child process of a_foreign_publisher_changes_nothing"]
fn foreign_publisher_process() {
    let Ok(run) = std::env::var("FAULTS_FOREIGN_RUN") else {
        return;
    };
    let run_id = run_u64(&run);
    let mut tx = open_tx(&run, Direction::Down, "foreign", &Iox2Config::default()).unwrap();
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    let frames = foreign_frames(run_id);
    let (single, batched) = frames.split_at(frames.len() - 40);
    for f in single {
        tx.send(f).unwrap();
    }
    // Some of it batched several per sample, as the real transport can.
    let refs: Vec<&[u8]> = batched.iter().map(|f| f.as_slice()).collect();
    tx.send_batch(&refs).unwrap();
    println!("SENT {}", frames.len());
    std::io::stdout().flush().unwrap();
    // Stay until the robots have read everything (the parent closes our stdin).
    let mut line = String::new();
    let _ = std::io::stdin().read_line(&mut line);
}

/// Drains `rx` until `n` frames arrived (or 20 s passed).
fn drain_n(rx: &mut transport::Iox2Rx, n: usize) -> Vec<Vec<u8>> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < n && start.elapsed() < Duration::from_secs(20) {
        rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        std::thread::sleep(Duration::from_millis(1));
    }
    got
}

/// A foreign process publishing garbage and unauthenticated policies on the run's
/// `down` service changes nothing: the robot counts and drops every one of those
/// frames and keeps driving with the policy the real trainer sent.
#[test]
fn a_foreign_publisher_changes_nothing() {
    let run = format!("faults-foreign-{}", std::process::id());
    let run_id = run_u64(&run);
    let (_sim_tx, mut sim_rx) = open_sim_side(&run).unwrap();
    let (mut trainer_tx, _trainer_rx) = open_trainer_side(&run).unwrap();
    trainer_tx.wait_for_peer(Duration::from_secs(10)).unwrap();

    let mut storage = Box::new(PolicyStorage::new());
    let cfg = AgentConfig {
        run_id,
        auth_key: Some(*KEY),
        driver: Driver::Policy,
        robot_id: 0,
        explore: ExploreConfig::OFF,
        collision: CollisionConfig::OFF,
        ..AgentConfig::default()
    };
    let mut robot: Agent<&mut PolicyStorage> = Agent::new(cfg, &mut storage);
    let mut out = Outbox::new();

    // The real trainer's policy (version 2, favours action 4) arrives and is installed.
    let real = policy_frames(run_id, 2, 4, &KEY);
    for f in &real {
        trainer_tx.send(f).unwrap();
    }
    let got = drain_n(&mut sim_rx, real.len());
    assert_eq!(got.len(), real.len());
    let inbox: Vec<&[u8]> = got.iter().map(|f| f.as_slice()).collect();
    let r = robot.step(&sensor(0), &inbox, &mut out);
    assert!(r.policy_swapped);
    assert_eq!(r.dropped.total(), 0);
    let r = robot.step(&sensor(1), &[], &mut out);
    assert_eq!(
        (r.policy_version, r.source, r.action),
        (2, ActionSource::Policy, 4)
    );

    // The foreign process.
    let mut child = Command::new(std::env::current_exe().unwrap())
        .args([
            "--ignored",
            "--exact",
            "foreign_publisher_process",
            "--nocapture",
        ])
        .env("FAULTS_FOREIGN_RUN", &run)
        .stdin(Stdio::piped())
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let stdin = child.stdin.take();
    let stdout = child.stdout.take().unwrap();
    let mut guard = ChildGuard::new(child).with_grace(Duration::from_secs(2));
    let mut lines = BufReader::new(stdout).lines();
    let sent = lines
        .by_ref()
        .map_while(Result::ok)
        .find_map(|l| {
            l.strip_prefix("SENT ")
                .and_then(|n| n.trim().parse::<usize>().ok())
        })
        .expect("the foreign process reports what it sent");
    assert_eq!(sent, foreign_frames(run_id).len());
    let junk = drain_n(&mut sim_rx, sent);
    assert_eq!(
        junk.len(),
        sent,
        "the transport delivers every foreign frame"
    );
    drop(stdin);
    // Read the child's remaining output so it never writes into a closed pipe.
    lines.for_each(drop);
    assert!(guard.wait().unwrap().success());

    // Feed the junk to the robot over several steps, as a sim would.
    let mut dropped = 0u32;
    let mut bad_auth = 0u32;
    for (k, chunk) in junk.chunks(16).enumerate() {
        let inbox: Vec<&[u8]> = chunk.iter().map(|f| f.as_slice()).collect();
        let r = robot.step(&sensor(2 + k as u32), &inbox, &mut out);
        dropped += r.dropped.total();
        bad_auth += r.dropped.bad_auth;
        assert!(!r.policy_swapped, "a foreign frame swapped the policy");
        assert_eq!((r.policy_version, r.action), (2, 4));
    }
    assert_eq!(
        dropped as usize, sent,
        "every foreign frame is counted as dropped"
    );
    // Every forged/flipped policy header fails authentication.
    assert!(bad_auth >= 2, "bad_auth = {bad_auth}");
    assert_eq!(robot.neighbours().len(), 0, "no forged forecast was heard");
    assert_eq!(sim_rx.lost(), 0);
    // The real trainer's frames, recorded off the wire and sent again: every one a replay.
    let inbox: Vec<&[u8]> = got.iter().map(|f| f.as_slice()).collect();
    let r = robot.step(&sensor(1000), &inbox, &mut out);
    assert_eq!(r.dropped.replayed as usize, got.len());
    assert!(!r.policy_swapped);
    assert_eq!((r.policy_version, r.action), (2, 4));
}

/// Entry of a trainer process (started by `a_sigkilled_trainer_leaves_the_robots_driving`):
/// sends one policy, then counts the transitions it receives until killed or told to stop.
#[test]
#[ignore = "child process of a_sigkilled_trainer_leaves_the_robots_driving"]
fn trainer_process() {
    let (Ok(run), Ok(version), Ok(favourite)) = (
        std::env::var("FAULTS_TRAINER_RUN"),
        std::env::var("FAULTS_TRAINER_VERSION"),
        std::env::var("FAULTS_TRAINER_FAVOURITE"),
    ) else {
        return;
    };
    let run_id = run_u64(&run);
    let (mut tx, mut rx) = open_trainer_side(&run).unwrap();
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    let frames = policy_frames(
        run_id,
        version.parse().unwrap(),
        favourite.parse().unwrap(),
        &KEY,
    );
    for f in &frames {
        tx.send(f).unwrap();
    }
    println!("SENT {}", frames.len());
    std::io::stdout().flush().unwrap();
    let mut transitions = 0usize;
    loop {
        let before = transitions;
        rx.drain(&mut |f| {
            if let Ok((_, Message::Transition(_))) = shared::decode(f, run_id, &KEY) {
                transitions += 1;
            }
        })
        .unwrap();
        if transitions != before {
            println!("GOT {transitions}");
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// A started `trainer_process`: its guard and, line by line, what it printed.
struct TrainerChild {
    guard: ChildGuard,
    lines: std::sync::mpsc::Receiver<String>,
    got: usize,
}

impl TrainerChild {
    /// Starts `trainer_process` for `run` with a policy of `version` favouring `favourite`.
    fn start(run: &str, version: u32, favourite: usize) -> Self {
        let mut child = Command::new(std::env::current_exe().unwrap())
            .args(["--ignored", "--exact", "trainer_process", "--nocapture"])
            .env("FAULTS_TRAINER_RUN", run)
            .env("FAULTS_TRAINER_VERSION", version.to_string())
            .env("FAULTS_TRAINER_FAVOURITE", favourite.to_string())
            .stdout(Stdio::piped())
            .spawn()
            .unwrap();
        let out = child.stdout.take().unwrap();
        let (tx, lines) = std::sync::mpsc::channel();
        std::thread::spawn(move || {
            for l in BufReader::new(out).lines().map_while(Result::ok) {
                if tx.send(l).is_err() {
                    break;
                }
            }
        });
        TrainerChild {
            guard: ChildGuard::new(child).with_grace(Duration::from_secs(2)),
            lines,
            got: 0,
        }
    }

    /// Transitions the trainer reported receiving so far.
    fn transitions(&mut self) -> usize {
        while let Ok(l) = self.lines.try_recv() {
            if let Some(n) = l.strip_prefix("GOT ").and_then(|n| n.trim().parse().ok()) {
                self.got = n;
            }
        }
        self.got
    }
}

/// Steps the robot, feeding it what arrived on `rx` and sending what it sends to
/// the cloud on `tx`, until `until` holds or 20 s pass; returns the last result.
fn drive(
    robot: &mut Agent<&mut PolicyStorage>,
    step: &mut u32,
    tx: &mut transport::Iox2Tx,
    rx: &mut transport::Iox2Rx,
    mut until: impl FnMut(&agent_core::StepResult) -> bool,
) -> agent_core::StepResult {
    let start = Instant::now();
    let mut out = Outbox::new();
    loop {
        let mut inbox_frames = Vec::new();
        rx.drain(&mut |f| inbox_frames.push(f.to_vec())).unwrap();
        let inbox: Vec<&[u8]> = inbox_frames.iter().map(|f| f.as_slice()).collect();
        out.clear();
        let r = robot.step(&sensor(*step), &inbox, &mut out);
        *step += 1;
        for f in out.to_cloud.iter() {
            // Sending never fails or blocks because the trainer is gone.
            tx.send(f).unwrap();
        }
        if until(&r) || start.elapsed() > Duration::from_secs(20) {
            return r;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
}

/// The trainer SIGKILLed mid-run: the robot notices the trainer is gone, keeps
/// driving with its last policy and keeps sending (nothing blocks); a restarted
/// trainer on the same run reconnects, receives transitions, and its new policy
/// is installed.
#[test]
fn a_sigkilled_trainer_leaves_the_robots_driving() {
    let run = format!("faults-trainer-{}", std::process::id());
    let run_id = run_u64(&run);
    let (mut tx, mut rx) = open_sim_side(&run).unwrap();
    let mut storage = Box::new(PolicyStorage::new());
    let cfg = AgentConfig {
        run_id,
        auth_key: Some(*KEY),
        driver: Driver::Policy,
        robot_id: 0,
        explore: ExploreConfig::OFF,
        collision: CollisionConfig::OFF,
        ..AgentConfig::default()
    };
    let mut robot: Agent<&mut PolicyStorage> = Agent::new(cfg, &mut storage);
    let mut step = 0u32;

    let mut first = TrainerChild::start(&run, 2, 4);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    let r = drive(&mut robot, &mut step, &mut tx, &mut rx, |r| {
        r.policy_version == 2 && first.transitions() >= 10
    });
    assert_eq!((r.policy_version, r.action), (2, 4));
    assert!(
        first.transitions() >= 10,
        "the trainer got the robot's transitions"
    );

    first.guard.signal(libc::SIGKILL).unwrap();
    let killed = Instant::now();
    drop(first);
    while rx.peer_state() != transport::iox2::PeerState::Gone
        && killed.elapsed() < Duration::from_secs(5)
    {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(rx.peer_state(), transport::iox2::PeerState::Gone);
    assert!(
        killed.elapsed() < Duration::from_secs(1),
        "{:?}",
        killed.elapsed()
    );
    assert!(trainer_gone(&run));
    // Keeps driving with the last policy while no trainer exists; sending does not block.
    let t = Instant::now();
    let r = drive(&mut robot, &mut step, &mut tx, &mut rx, |_| {
        t.elapsed() > Duration::from_millis(200)
    });
    assert_eq!(
        (r.policy_version, r.source, r.action),
        (2, ActionSource::Policy, 4)
    );

    // A restarted trainer on the same run reconnects, gets transitions, and its
    // policy 3 (favours action 1) is installed.
    let mut second = TrainerChild::start(&run, 3, 1);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    let r = drive(&mut robot, &mut step, &mut tx, &mut rx, |r| {
        r.policy_version == 3 && second.transitions() >= 10
    });
    assert_eq!((r.policy_version, r.action), (3, 1));
    assert!(second.transitions() >= 10);
}

/// Whether no live trainer holds `run` any more.
fn trainer_gone(run: &str) -> bool {
    !transport::iox2::side_running(run, transport::iox2::Side::Trainer)
}

// ---------------------------------------------------------------------------
// The real two-process run: `host-trainer train` with its `sim-serve` child.
// ---------------------------------------------------------------------------

/// The `host-trainer` binary of this build (cargo builds it for host-trainer's own
/// integration tests, in the same target directory as this test).
fn host_trainer() -> std::path::PathBuf {
    let exe = std::env::current_exe().unwrap();
    let dir = exe.parent().and_then(|d| d.parent()).unwrap();
    let bin = dir.join("host-trainer");
    assert!(
        bin.is_file(),
        "{} is missing: build it first (cargo build -p host-trainer; cargo test --workspace does)",
        bin.display()
    );
    bin
}

fn repo_root() -> std::path::PathBuf {
    std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
        .parent()
        .unwrap()
        .to_path_buf()
}

/// A fresh runs directory for one test.
fn runs_dir(tag: &str) -> std::path::PathBuf {
    let d = std::env::temp_dir().join(format!("cma-faults-{}-{tag}", std::process::id()));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// `host-trainer train` on env1, two processes, small checkpoint interval, no eval or plots.
fn train(runs: &std::path::Path, name: &str, extra: &[&str]) -> ChildGuard {
    let mut c = Command::new(host_trainer());
    c.current_dir(repo_root())
        .args(["train", "--config", "configs/env1.toml", "--name", name])
        .args(["--no-eval", "--budget-minutes", "10"])
        .arg("--set")
        .arg(format!("run.runs_dir={:?}", runs.display().to_string()))
        .args([
            "--set",
            "run.plots=false",
            "--set",
            "run.checkpoint_every_steps=200",
        ])
        .args(extra)
        .env("IOX2_LOG_LEVEL", "Error")
        .stdout(Stdio::null());
    ChildGuard::new(c.spawn().unwrap()).with_grace(Duration::from_secs(20))
}

/// Direct children of process `pid`.
fn children_of(pid: u32) -> Vec<u32> {
    let mut v = Vec::new();
    if let Ok(rd) = std::fs::read_dir(format!("/proc/{pid}/task")) {
        for t in rd.flatten() {
            if let Ok(s) = std::fs::read_to_string(t.path().join("children")) {
                v.extend(s.split_whitespace().filter_map(|x| x.parse::<u32>().ok()));
            }
        }
    }
    v
}

/// Whether `pid` runs (exists and is not a zombie).
fn running(pid: u32) -> bool {
    match std::fs::read_to_string(format!("/proc/{pid}/stat")) {
        Ok(s) => s
            .rsplit_once(')')
            .map(|(_, rest)| !rest.trim_start().starts_with('Z'))
            .unwrap_or(false),
        Err(_) => false,
    }
}

fn wait_until(timeout: Duration, mut f: impl FnMut() -> bool) -> bool {
    let start = Instant::now();
    while start.elapsed() < timeout {
        if f() {
            return true;
        }
        std::thread::sleep(Duration::from_millis(20));
    }
    f()
}

/// The `attempt` column of metrics.csv.
fn attempts(run: &std::path::Path) -> Vec<u64> {
    std::fs::read_to_string(run.join("metrics.csv"))
        .unwrap_or_default()
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').next().and_then(|a| a.parse().ok()))
        .collect()
}

/// The sim child of a running trainer, once it is up and a checkpoint exists.
fn wait_for_sim(trainer: &mut ChildGuard, run: &std::path::Path) -> u32 {
    let mut sim = None;
    let ok = wait_until(Duration::from_secs(120), || {
        if let Ok(Some(s)) = trainer.try_wait() {
            panic!("the trainer exited early: {s}");
        }
        sim = children_of(trainer.id()).first().copied();
        sim.is_some() && run.join("checkpoint").exists()
    });
    assert!(ok, "no sim child / no checkpoint after 120 s");
    sim.unwrap()
}

/// Rows in the run's progress.csv and when it was last written.
fn progress_rows(run: &std::path::Path) -> (usize, Option<std::time::SystemTime>) {
    let p = run.join("progress.csv");
    let rows = std::fs::read_to_string(&p)
        .map(|s| s.lines().count())
        .unwrap_or(0);
    (rows, std::fs::metadata(&p).and_then(|m| m.modified()).ok())
}

/// The sim killed: the trainer notices within a second, saves and exits
/// (`wait_for_sim = false`). The trainer writes its last progress.csv row the moment
/// it stops (before the checkpoint), with periodic rows turned off here, so that
/// file's modification time is when it noticed.
#[test]
fn a_killed_sim_makes_the_trainer_save_and_exit() {
    let runs = runs_dir("simkill");
    let run = runs.join("simkill");
    let mut trainer = train(&runs, "simkill", &["--set", "run.progress_every_s=3600.0"]);
    let sim = wait_for_sim(&mut trainer, &run);
    let (rows_before, _) = progress_rows(&run);
    let killed_at = std::time::SystemTime::now();
    // SAFETY: kill(2) on the pid of the trainer's child we just read from /proc.
    assert_eq!(unsafe { libc::kill(sim as i32, libc::SIGKILL) }, 0);
    let killed = Instant::now();
    let mut status = None;
    wait_until(Duration::from_secs(60), || {
        status = trainer.try_wait().unwrap();
        status.is_some()
    });
    let took = killed.elapsed();
    let status = status.expect("the trainer did not exit within 60 s of the sim's death");
    assert!(status.success(), "trainer exit {status}");
    let summary = std::fs::read_to_string(run.join("summary.json")).unwrap();
    assert!(
        summary.contains("\"sim-gone\"") || summary.contains("SimGone"),
        "stop reason in {summary}"
    );
    assert!(run.join("checkpoint").exists());
    let (rows_after, written) = progress_rows(&run);
    assert!(
        rows_after > rows_before,
        "no progress row written on stopping ({rows_before} -> {rows_after})"
    );
    let noticed = written
        .and_then(|w| w.duration_since(killed_at).ok())
        .expect("progress.csv written after the kill");
    assert!(
        noticed < Duration::from_secs(1),
        "the trainer noticed the dead sim only after {noticed:?}"
    );
    eprintln!("sim killed -> trainer noticed in {noticed:?}, saved and exited in {took:?}");
    let _ = std::fs::remove_dir_all(&runs);
}

/// The trainer SIGKILLed mid-run (free-running): the sim keeps running; the trainer
/// restarted with `--resume` attaches to it and training continues from the
/// checkpoint, and metrics.csv has every goal attempt exactly once.
#[test]
fn a_killed_trainer_resumes_against_the_running_sim() {
    let runs = runs_dir("trainerkill");
    let run = runs.join("tk");
    let free = ["--set", "run.mode=\"free-running\""];
    let mut first = train(&runs, "tk", &free);
    let sim = wait_for_sim(&mut first, &run);
    assert!(
        wait_until(Duration::from_secs(120), || attempts(&run).len() >= 2),
        "no metric rows"
    );
    first.signal(libc::SIGKILL).unwrap();
    let _ = first.wait();
    let rows_at_kill = attempts(&run).len();
    std::thread::sleep(Duration::from_secs(2));
    assert!(running(sim), "the sim died with its trainer");

    let mut second = train(&runs, "tk", &["--resume", free[0], free[1]]);
    assert!(
        wait_until(Duration::from_secs(120), || {
            if let Ok(Some(s)) = second.try_wait() {
                panic!("the resumed trainer exited: {s}");
            }
            attempts(&run).len() >= rows_at_kill + 2
        }),
        "training did not continue after --resume"
    );
    assert!(
        running(sim),
        "the resumed trainer should attach, not replace, the sim"
    );
    assert!(
        children_of(second.id()).is_empty(),
        "a second sim was spawned"
    );
    // Ctrl-C: a clean stop with checkpoint and metrics.
    second.signal(libc::SIGINT).unwrap();
    let status = second.wait().unwrap();
    assert!(status.success(), "resumed trainer exit {status}");
    // SAFETY: kill(2) on the orphaned sim's pid.
    unsafe { libc::kill(sim as i32, libc::SIGTERM) };
    let a = attempts(&run);
    assert!(a.len() > rows_at_kill && a[0] <= 1, "{a:?}");
    let want: Vec<u64> = (a[0]..a[0] + a.len() as u64).collect();
    assert_eq!(a, want, "metric rows lost or doubled across the kill");
    let _ = std::fs::remove_dir_all(&runs);
}
