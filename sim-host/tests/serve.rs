//! serve::run against a fake trainer thread over transport::mem_pair.
use agent_core::{AgentConfig, Driver};
use shared::{AuthKey, Heartbeat, Message, Role};
use sim_host::serve::{self, Budget, Mode};
use sim_host::{map, Sim, SimConfig};
use std::time::Duration;
use transport::{mem_pair, FrameRx, FrameTx};

const RUN: u64 = 42;

fn key() -> AuthKey {
    AuthKey::new([0x42; 32])
}

fn sim(n: usize) -> Sim {
    let m = map::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml"))
        .unwrap();
    let a = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        run_id: RUN,
        auth_key: Some(key()),
        ..AgentConfig::default()
    };
    Sim::new(&m, &SimConfig::default(), &a, n, 1).unwrap()
}

fn hb(step: u64, seq: u64, key: &AuthKey) -> Vec<u8> {
    let mut b = [0u8; shared::MAX_FRAME];
    let m = Message::Heartbeat(Heartbeat {
        role: Role::Trainer,
        step,
        time_ms: 0,
        rejected: 0,
    });
    let n = shared::encode(&m, RUN, seq, key, &mut b).unwrap();
    b[..n].to_vec()
}

#[test]
fn lockstep_waits_for_the_trainer_and_delivers_its_frames_next_step() {
    let (mut up_tx, mut up_rx) = mem_pair();
    let (mut down_tx, mut down_rx) = mem_pair();
    let steps = 20u64;
    let trainer = std::thread::spawn(move || {
        let mut last_acked = 0u64;
        let mut transitions_per_step = Vec::new();
        let mut count = 0;
        let mut reported = Vec::new();
        let mut last_hb: Option<Vec<u8>> = None;
        while last_acked < steps {
            let mut sim_hb = None;
            up_rx
                .drain(&mut |f| match shared::decode(f, RUN, &key()) {
                    Ok((_, Message::Heartbeat(h))) => {
                        assert_eq!(h.role, Role::Sim);
                        reported.push(h.rejected);
                        // The sim never runs ahead of the trainer.
                        assert_eq!(h.step, last_acked + 1);
                        sim_hb = Some(h.step);
                    }
                    Ok((_, Message::Transition(_))) => count += 1,
                    _ => {}
                })
                .ok();
            if let Some(s) = sim_hb {
                transitions_per_step.push(count);
                count = 0;
                // A forger without the key releasing every step at once, and the last
                // genuine heartbeat replayed: neither may move the sim.
                down_tx
                    .send(&hb(u64::MAX, s + 100, &AuthKey::new([1; 32])))
                    .unwrap();
                if let Some(old) = &last_hb {
                    down_tx.send(old).unwrap();
                }
                // A slow trainer: the sim must wait.
                std::thread::sleep(Duration::from_millis(2));
                down_tx.send(&[0xde, 0xad]).unwrap(); // garbage "policy" frame
                let real = hb(s, s, &key());
                down_tx.send(&real).unwrap();
                last_hb = Some(real);
                last_acked = s;
            } else {
                std::thread::yield_now();
            }
        }
        (transitions_per_step, reported)
    });
    let mut s = sim(2);
    let stats = serve::run(
        &mut s,
        &mut up_tx,
        &mut down_rx,
        Mode::Lockstep,
        &Budget {
            steps: Some(steps),
            trainer_timeout: Some(Duration::from_secs(20)),
            ..Budget::default()
        },
    )
    .unwrap();
    let (per_step, reported) = trainer.join().unwrap();
    assert_eq!(stats.steps, steps);
    assert_eq!(stats.trainer_heartbeats, steps);
    assert_eq!(stats.frames_down, steps);
    // Every forged and every replayed heartbeat was refused and counted.
    assert_eq!(stats.rejected_heartbeats, steps + (steps - 1));
    // The sim heartbeats carried the totals: never falling, and at step t at least the robots'
    // garbage frames and the sim's refused heartbeats of the steps before.
    assert!(reported.windows(2).all(|w| w[0] <= w[1]), "{reported:?}");
    let last = *reported.last().unwrap();
    assert!(last >= 2 * (steps - 2) + 2 * (steps - 2), "{reported:?}");
    // First step: no previous transition; then one per robot per step, all before the heartbeat.
    assert_eq!(per_step[0], 0);
    assert!(per_step[1..].iter().all(|&c| c == 2), "{per_step:?}");
    // The garbage frames of steps 1..19 reached every robot's inbox (and were dropped there).
    assert_eq!(s.agents()[0].dropped_total().total(), (steps - 1) as u32);
    assert_eq!(s.agents()[1].dropped_total().total(), (steps - 1) as u32);
}

#[test]
fn lockstep_gives_up_without_a_trainer_and_free_running_does_not_wait() {
    let (mut up_tx, _up_rx) = mem_pair();
    let (_down_tx, mut down_rx) = mem_pair();
    let mut s = sim(2);
    let e = serve::run(
        &mut s,
        &mut up_tx,
        &mut down_rx,
        Mode::Lockstep,
        &Budget {
            steps: Some(3),
            trainer_timeout: Some(Duration::from_millis(50)),
            ..Budget::default()
        },
    )
    .unwrap_err();
    assert!(
        e.to_string().contains("no trainer heartbeat for step 1"),
        "{e}"
    );

    let stats = serve::run(
        &mut s,
        &mut up_tx,
        &mut down_rx,
        Mode::FreeRunning {
            period: Duration::from_millis(1),
        },
        &Budget {
            steps: Some(10),
            ..Budget::default()
        },
    )
    .unwrap();
    assert_eq!(stats.steps, 10);
    assert_eq!(stats.frames_up, 2 * 10);
}

/// Transitions per robot and heartbeats of a 10-step free run of 4 robots sending `own`'s frames.
fn frames_up(
    own: Option<std::ops::Range<u16>>,
) -> (std::collections::BTreeMap<u16, u64>, u64, u64) {
    let (mut up_tx, mut up_rx) = mem_pair();
    let (_down_tx, mut down_rx) = mem_pair();
    let mut s = sim(4);
    let stats = serve::run(
        &mut s,
        &mut up_tx,
        &mut down_rx,
        Mode::FreeRunning {
            period: Duration::ZERO,
        },
        &Budget {
            steps: Some(10),
            own_robots: own,
            ..Budget::default()
        },
    )
    .unwrap();
    let mut robots = std::collections::BTreeMap::<u16, u64>::new();
    let mut beats = 0;
    up_rx
        .drain(&mut |f| match shared::decode(f, RUN, &key()) {
            Ok((_, Message::Transition(t))) => *robots.entry(t.robot).or_default() += 1,
            Ok((_, Message::Heartbeat(_))) => beats += 1,
            _ => {}
        })
        .unwrap();
    (robots, beats, stats.frames_up)
}

/// A robot host that owns robots 1..3 of 4 sends exactly their frames of the same world (the
/// whole world still steps), plus its heartbeat every step.
#[test]
fn a_robot_host_sends_only_its_own_robots_frames() {
    let (all, all_beats, _) = frames_up(None);
    let (own, beats, up) = frames_up(Some(1..3));
    assert_eq!((all_beats, beats), (10, 10));
    assert_eq!(
        all.keys().copied().collect::<Vec<_>>(),
        vec![0, 1, 2, 3],
        "{all:?}"
    );
    assert_eq!(
        own.keys().copied().collect::<Vec<_>>(),
        vec![1, 2],
        "{own:?}"
    );
    assert_eq!(
        (own[&1], own[&2]),
        (all[&1], all[&2]),
        "same world, same frames"
    );
    assert!(own[&1] > 0);
    assert_eq!(up, own.values().sum::<u64>());
}

/// A joining robot host (`Budget::join`) waits for the trainer's heartbeat, starts its world's
/// clock at its step, and hands the frames that came before it to the robots in its second step.
#[test]
fn a_joining_host_starts_at_the_trainers_step() {
    let (mut up_tx, mut up_rx) = mem_pair();
    let (mut down_tx, mut down_rx) = mem_pair();
    // Before the trainer's word: a garbage "policy" frame; then the step to join at.
    down_tx.send(&[0xde, 0xad]).unwrap();
    down_tx.send(&hb(37, 1, &key())).unwrap();
    // The trainer releases each step the host reports, up to 39.
    let trainer = std::thread::spawn(move || {
        let (mut beats, mut steps, mut seqs) = (Vec::new(), Vec::new(), Vec::new());
        let mut asks = 0;
        let t = std::time::Instant::now();
        while beats.last() != Some(&39) && t.elapsed() < Duration::from_secs(20) {
            let mut release = None;
            up_rx
                .drain(&mut |f| match shared::decode(f, RUN, &key()) {
                    Ok((_, Message::Heartbeat(h))) if h.step == shared::JOIN_STEP => asks += 1,
                    Ok((_, Message::Heartbeat(h))) => {
                        beats.push(h.step);
                        release = Some(h.step);
                    }
                    Ok((h, m)) => {
                        if let Message::Transition(t) = m {
                            steps.push(t.step);
                        }
                        seqs.push(h.seq);
                    }
                    _ => {}
                })
                .unwrap();
            if let Some(step) = release {
                down_tx.send(&hb(step, step, &key())).unwrap();
            }
            std::thread::sleep(Duration::from_millis(1));
        }
        (beats, steps, seqs, asks)
    });
    let mut s = sim(2);
    let before = transport::host_seq_start();
    let stats = serve::run(
        &mut s,
        &mut up_tx,
        &mut down_rx,
        Mode::Lockstep,
        &Budget {
            steps: Some(2),
            trainer_timeout: Some(Duration::from_secs(20)),
            join: true,
            ..Budget::default()
        },
    )
    .unwrap();
    let (beats, steps, seqs, asks) = trainer.join().unwrap();
    assert_eq!(stats.joined_at, Some(37));
    // It asked to join under the run key once: the answer was already there.
    assert_eq!((stats.join_requests, asks), (1, 1));
    assert_eq!((stats.steps, stats.trainer_heartbeats), (2, 3));
    assert_eq!(s.world().time(), 39);
    // The robots number their frames from the host's start time, not from 1: a restarted
    // host's frames are newer than its previous life's.
    assert!(
        !seqs.is_empty() && seqs.iter().all(|&q| q >= before),
        "{seqs:?} vs {before}"
    );
    assert_eq!(beats, vec![38, 39], "the run's step numbers");
    assert!(
        !steps.is_empty() && steps.iter().all(|&t| (37..39).contains(&t)),
        "{steps:?}"
    );
    // The frame before the join reached each robot once, in the second step.
    assert_eq!(s.agents()[0].dropped_total().total(), 1);
    assert_eq!(s.agents()[1].dropped_total().total(), 1);

    // Nobody answers: the join gives up after the timeout and says why.
    let (_down_tx, mut down_rx) = mem_pair();
    let e = serve::run(
        &mut sim(2),
        &mut up_tx,
        &mut down_rx,
        Mode::Lockstep,
        &Budget {
            trainer_timeout: Some(Duration::from_millis(50)),
            join: true,
            ..Budget::default()
        },
    )
    .unwrap_err();
    assert!(e.to_string().contains("join"), "{e}");
}
