//! serve::run against a fake trainer thread over transport::mem_pair.
use agent_core::{AgentConfig, Driver};
use shared::{Heartbeat, Message, Role};
use sim_host::serve::{self, Budget, Mode};
use sim_host::{map, Sim, SimConfig};
use std::time::Duration;
use transport::{mem_pair, FrameRx, FrameTx};

const RUN: u64 = 42;

fn sim(n: usize) -> Sim {
    let m = map::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml"))
        .unwrap();
    let a = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        run_id: RUN,
        ..AgentConfig::default()
    };
    Sim::new(&m, &SimConfig::default(), &a, n, 1).unwrap()
}

fn hb(step: u64, seq: u32) -> Vec<u8> {
    let mut b = [0u8; shared::MAX_FRAME];
    let m = Message::Heartbeat(Heartbeat {
        role: Role::Trainer,
        step,
        time_ms: 0,
    });
    let n = shared::encode(&m, RUN, seq, None, &mut b).unwrap();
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
        while last_acked < steps {
            let mut sim_hb = None;
            up_rx
                .drain(&mut |f| match shared::decode(f, RUN, None) {
                    Ok((_, Message::Heartbeat(h))) => {
                        assert_eq!(h.role, Role::Sim);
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
                // A slow trainer: the sim must wait.
                std::thread::sleep(Duration::from_millis(2));
                down_tx.send(&[0xde, 0xad]).unwrap(); // garbage "policy" frame
                down_tx.send(&hb(s, s as u32)).unwrap();
                last_acked = s;
            } else {
                std::thread::yield_now();
            }
        }
        transitions_per_step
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
    let per_step = trainer.join().unwrap();
    assert_eq!(stats.steps, steps);
    assert_eq!(stats.trainer_heartbeats, steps);
    assert_eq!(stats.frames_down, steps);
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
