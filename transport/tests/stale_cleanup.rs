//! Shared memory left by a SIGKILLed process is removed on the next start.
//! Alone in its own test binary: it compares the files in /dev/shm and
//! /tmp/iceoryx2 before and after, which parallel tests would disturb.

use std::collections::BTreeSet;
use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Command, Stdio};
use transport::iox2::{cleanup_stale, open_trainer_side, side_running, Side};
use transport::process::ChildGuard;
use transport::{FrameRx, FrameTx};

fn files(dir: &Path, out: &mut BTreeSet<String>) {
    if let Ok(rd) = std::fs::read_dir(dir) {
        for e in rd.flatten() {
            let p = e.path();
            if p.is_dir() {
                files(&p, out);
            } else {
                out.insert(p.to_string_lossy().into_owned());
            }
        }
    }
}

fn snapshot() -> BTreeSet<String> {
    let mut s = BTreeSet::new();
    files(Path::new("/dev/shm"), &mut s);
    files(Path::new("/tmp/iceoryx2"), &mut s);
    s
}

#[test]
fn stale_shared_memory_of_a_killed_process_is_cleaned_on_start() {
    let id = format!("stale{}", std::process::id());
    let before = snapshot();
    let mut child = Command::new(env!("CARGO_BIN_EXE_transport-peer"))
        .args(["hold", &id])
        .stdout(Stdio::piped())
        .spawn()
        .unwrap();
    let out = child.stdout.take().unwrap();
    let guard = ChildGuard::new(child);
    let mut line = String::new();
    BufReader::new(out).read_line(&mut line).unwrap();
    assert_eq!(line.trim(), "ready");
    assert!(side_running(&id, Side::Sim));
    let made: BTreeSet<String> = snapshot().difference(&before).cloned().collect();
    assert!(
        !made.is_empty(),
        "the child created no shared-memory files?"
    );
    guard.signal(libc::SIGKILL).unwrap();
    drop(guard);
    // Killed: nothing ran its destructors, the files are still there.
    let left: Vec<&String> = made.iter().filter(|f| Path::new(f).exists()).collect();
    assert!(!left.is_empty(), "expected stale files after SIGKILL");
    assert!(!side_running(&id, Side::Sim));

    let report = cleanup_stale().unwrap();
    assert!(report.removed >= 1, "{report:?}");
    let still: Vec<&String> = made.iter().filter(|f| Path::new(f).exists()).collect();
    assert!(still.is_empty(), "stale files survived cleanup: {still:?}");

    // And the run's services open cleanly again afterwards.
    let (mut tx, mut rx) = open_trainer_side(&id).unwrap();
    tx.send(b"x").unwrap();
    let mut n = 0;
    rx.drain(&mut |_| n += 1).unwrap();
    assert_eq!(n, 0, "nothing of ours loops back to our own subscriber");
}
