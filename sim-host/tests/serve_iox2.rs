//! `sim-host serve` as a real process over iceoryx2, the test playing the trainer in lockstep.
use shared::{Heartbeat, Message, Role};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};
use transport::iox2::open_trainer_side;
use transport::{FrameRx, FrameTx};

#[test]
fn serve_runs_lockstep_against_a_trainer_process() {
    let wire = 0x5e7e_0000_0000_0000 | std::process::id() as u64;
    let id = transport::run_id::format(wire);
    let (mut tx, mut rx) = open_trainer_side(&id).unwrap();
    let map = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml");
    let key = shared::AuthKey::new([0x3a; 32]);
    let key_file = std::env::temp_dir().join(format!("{id}.key"));
    std::fs::write(&key_file, format!("{}\n", "3a".repeat(32))).unwrap();
    let mut child = Command::new(env!("CARGO_BIN_EXE_sim-host"))
        .args([
            "serve",
            "--run-id",
            &id,
            "--agents",
            "2",
            "--steps",
            "6",
            "--trainer-timeout-s",
            "30",
            "--map",
        ])
        .arg(&map)
        .arg("--auth-key-file")
        .arg(&key_file)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    tx.wait_for_peer(Duration::from_secs(30)).unwrap();
    let start = Instant::now();
    let (mut acked, mut transitions) = (0u64, 0usize);
    let mut buf = [0u8; shared::MAX_FRAME];
    while acked < 6 && start.elapsed() < Duration::from_secs(60) {
        let mut hb = None;
        rx.drain(&mut |f| match shared::decode(f, wire, &key) {
            Ok((_, Message::Heartbeat(h))) if h.role == Role::Sim => hb = Some(h.step),
            Ok((_, Message::Transition(_))) => transitions += 1,
            _ => {}
        })
        .unwrap();
        if let Some(s) = hb {
            assert_eq!(s, acked + 1, "the sim never runs ahead in lockstep");
            let m = Message::Heartbeat(Heartbeat {
                role: Role::Trainer,
                step: s,
                time_ms: 0,
                rejected: 0,
            });
            let n = shared::encode(&m, wire, s, &key, &mut buf).unwrap();
            tx.send(&buf[..n]).unwrap();
            acked = s;
        } else {
            std::thread::sleep(Duration::from_micros(200));
        }
    }
    if acked < 6 {
        child.kill().ok(); // do not hang the suite on a stuck child
    }
    let out = child.wait_with_output().unwrap();
    std::fs::remove_file(&key_file).ok();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(acked, 6);
    assert_eq!(
        transitions,
        2 * 5,
        "one transition per robot per step after the first"
    );
    let stats: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(stats["steps"], 6);
    assert_eq!(stats["trainer_heartbeats"], 6);
}
