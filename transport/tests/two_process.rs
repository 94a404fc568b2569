//! The iceoryx2 transport between two real processes: the test is the trainer,
//! `transport-peer` is the sim.

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use transport::iox2::{open_trainer_side, side_running, PeerState, Side};
use transport::process::ChildGuard;
use transport::{FrameRx, FrameTx};

const CHILD: &str = env!("CARGO_BIN_EXE_transport-peer");

fn run_id(tag: &str) -> String {
    format!("tp{}-{tag}", std::process::id())
}

/// Starts the child in `mode` and waits for its "ready" line.
fn start(mode: &str, id: &str) -> ChildGuard {
    let mut child = Command::new(CHILD)
        .args([mode, id])
        .stdout(Stdio::piped())
        .spawn()
        .expect("spawn transport-peer");
    let out = child.stdout.take().unwrap();
    let guard = ChildGuard::new(child).with_grace(Duration::from_secs(2));
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready", "child said {line:?}");
    guard
}

fn collect(rx: &mut transport::Iox2Rx, want: usize, timeout: Duration) -> Vec<Vec<u8>> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < want && start.elapsed() < timeout {
        rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        std::thread::sleep(Duration::from_micros(200));
    }
    got
}

#[test]
fn frames_and_a_policy_burst_cross_processes_and_come_back() {
    let id = run_id("echo");
    let (mut tx, mut rx) = open_trainer_side(&id).unwrap();
    let mut child = start("sim-peer", &id);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    assert!(rx.peer_alive());
    assert!(side_running(&id, Side::Sim));
    // A burst like a lockstep policy broadcast: 300 chunks of ~1 KB, then small frames.
    let mut sent = Vec::new();
    for i in 0..300u32 {
        let mut f = vec![(i % 251) as u8; shared::MAX_FRAME - 8];
        f[..4].copy_from_slice(&i.to_le_bytes());
        sent.push(f);
    }
    for i in 0..200u32 {
        sent.push(i.to_le_bytes().to_vec());
    }
    for f in &sent {
        tx.send(f).unwrap();
    }
    let got = collect(&mut rx, sent.len(), Duration::from_secs(20));
    assert_eq!(got.len(), sent.len());
    assert!(got == sent, "frames changed or reordered on the way");
    assert_eq!(rx.lost(), 0);
    tx.send(&[]).unwrap(); // asks the child to exit
    assert!(child.wait().unwrap().success());
    std::thread::sleep(Duration::from_millis(150));
    assert_eq!(rx.peer_state(), PeerState::Gone);
}

#[test]
fn a_sigkilled_sim_is_noticed_within_a_second() {
    let id = run_id("kill");
    let (tx, rx) = open_trainer_side(&id).unwrap();
    let mut child = start("sim-peer", &id);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    assert_eq!(rx.peer_state(), PeerState::Alive);
    child.signal(libc::SIGKILL).unwrap();
    let killed = Instant::now();
    let _ = child.wait();
    while rx.peer_state() == PeerState::Alive && killed.elapsed() < Duration::from_secs(5) {
        std::thread::sleep(Duration::from_millis(5));
    }
    let noticed = killed.elapsed();
    assert_eq!(rx.peer_state(), PeerState::Gone);
    assert!(noticed < Duration::from_secs(1), "took {noticed:?}");
    assert!(!tx.peer_alive());
}

#[test]
fn a_restarted_sim_reconnects_to_the_same_services() {
    let id = run_id("restart");
    let (mut tx, mut rx) = open_trainer_side(&id).unwrap();
    let first = start("sim-peer", &id);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    first.signal(libc::SIGKILL).unwrap();
    drop(first);
    // The dead sim's subscriber still counts until its node is cleaned; peer_state does that.
    // Both the liveness view and the publisher's connection list are refreshed lazily, so poll for
    // both (a loaded 2-core CI machine can take a few seconds to reap the killed process).
    let t = Instant::now();
    while (rx.peer_state() != PeerState::Gone || tx.subscribers() != 0)
        && t.elapsed() < Duration::from_secs(15)
    {
        std::thread::sleep(Duration::from_millis(10));
    }
    assert_eq!(
        tx.subscribers(),
        0,
        "the dead sim's subscriber was not removed"
    );
    let mut second = start("sim-peer", &id);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    tx.send(b"after restart").unwrap();
    let got = collect(&mut rx, 1, Duration::from_secs(10));
    assert_eq!(got, vec![b"after restart".to_vec()]);
    tx.send(&[]).unwrap();
    assert!(second.wait().unwrap().success());
}
