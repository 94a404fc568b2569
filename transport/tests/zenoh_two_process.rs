//! The Zenoh carrier between two real processes over TCP on 127.0.0.1: the test is the trainer
//! (listening), `transport-peer zenoh-peer` is a robot host (connecting).

use std::io::{BufRead, BufReader};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use transport::iox2::Side;
use transport::process::ChildGuard;
use transport::zenoh::{open_side, Endpoint, ZenohConfig, ZenohRx};
use transport::{FrameRx, FrameTx, PeerState};

const CHILD: &str = env!("CARGO_BIN_EXE_transport-peer");

fn free_endpoint() -> String {
    let l = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    format!("tcp/127.0.0.1:{}", l.local_addr().unwrap().port())
}

fn start(id: &str, ep: &str) -> ChildGuard {
    let mut child = Command::new(CHILD)
        .args(["zenoh-peer", id, ep])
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

fn collect(rx: &mut ZenohRx, want: usize) -> Vec<Vec<u8>> {
    let start = Instant::now();
    let mut got = Vec::new();
    while got.len() < want && start.elapsed() < Duration::from_secs(20) {
        rx.drain(&mut |f| got.push(f.to_vec())).unwrap();
        std::thread::sleep(Duration::from_micros(200));
    }
    got
}

#[test]
fn frames_cross_tcp_both_ways_and_a_killed_host_is_noticed() {
    let id = format!("zp{}", std::process::id());
    let ep = free_endpoint();
    let cfg = ZenohConfig::new(Endpoint::Listen(ep.clone()), "trainer");
    let (mut tx, mut rx) = open_side(&id, Side::Trainer, &cfg).unwrap();
    let mut child = start(&id, &ep);
    tx.wait_for_peer(Duration::from_secs(20)).unwrap();
    assert_eq!(rx.host_state("peer"), PeerState::Alive);
    // A policy burst of 300 largest frames, then small ones; the child echoes them batched.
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
    let got = collect(&mut rx, sent.len());
    assert_eq!(got.len(), sent.len());
    assert!(got == sent, "frames changed or reordered on the way");
    assert_eq!(rx.counts(), transport::RxCounts::default());
    child.signal(libc::SIGKILL).unwrap();
    let killed = Instant::now();
    let _ = child.wait();
    while rx.peer_state() == PeerState::Alive && killed.elapsed() < Duration::from_secs(20) {
        std::thread::sleep(Duration::from_millis(5));
    }
    assert_eq!(rx.peer_state(), PeerState::Gone);
    eprintln!("SIGKILLed robot host noticed after {:?}", killed.elapsed());
    assert!(!tx.peer_alive());
}
