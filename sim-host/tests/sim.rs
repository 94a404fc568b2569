//! The sim with agent-core in every robot.
use agent_core::{AgentConfig, Driver};
use sim_host::radio::RadioConfig;
use sim_host::{map, Sim, SimConfig};
use std::sync::{Arc, Mutex};

fn env1() -> map::Map {
    map::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps/env1.toml")).unwrap()
}

fn key() -> shared::AuthKey {
    shared::AuthKey::new([0x77; 32])
}

fn agent(driver: Driver) -> AgentConfig {
    AgentConfig {
        driver,
        run_id: 7,
        auth_key: Some(key()),
        ..AgentConfig::default()
    }
}

fn trajectory(seed: u64, driver: Driver, steps: usize) -> (u64, usize, usize) {
    let m = env1();
    // Seeded lidar noise, so that the seed shows even before the first goal.
    let cfg = SimConfig {
        lidar: sim_host::lidar::LidarConfig {
            noise_std: 0.01,
            ..Default::default()
        },
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&m, &cfg, &agent(driver), 2, seed).unwrap();
    let (mut h, mut frames, mut events) = (0u64, 0, 0);
    for _ in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
        h = h.rotate_left(7) ^ sim.world().state_hash();
        for f in out.to_cloud.iter() {
            for b in f {
                h = (h ^ *b as u64).wrapping_mul(0x100000001b3);
            }
            frames += 1;
        }
        events += out.events.len();
    }
    (h, frames, events)
}

#[test]
fn same_seed_same_trajectory_with_agents_different_seed_differs() {
    let a = trajectory(3, Driver::Advice, 250);
    let b = trajectory(3, Driver::Advice, 250);
    let c = trajectory(4, Driver::Advice, 250);
    assert_eq!(a, b);
    assert_ne!(a.0, c.0);
    // Every robot sends its previous transition every step (after the first).
    assert!(a.1 >= 2 * 249, "{a:?}");
}

#[test]
fn transitions_reach_the_cloud_and_forecasts_reach_neighbours() {
    let m = env1();
    let mut sim = Sim::new(
        &m,
        &SimConfig::default(),
        &agent(Driver::ScriptedGoToGoal),
        2,
        1,
    )
    .unwrap();
    let mut robots_seen = [false; 2];
    for _ in 0..5 {
        let out = sim.step::<&[u8]>(&[]);
        for f in out.to_cloud.iter() {
            if let Ok((_, shared::Message::Transition(t))) = shared::decode(f, 7, &key()) {
                robots_seen[t.robot as usize] = true;
            }
        }
    }
    assert_eq!(robots_seen, [true, true]);
    // Both robots heard each other over the radio (10 m range covers Env1).
    assert_eq!(sim.agents()[0].neighbours().len(), 1);
    assert_eq!(sim.agents()[1].neighbours().len(), 1);
    // With a 0 m radio nobody hears anybody.
    let cfg = SimConfig {
        radio: RadioConfig {
            range: 0.0,
            ..Default::default()
        },
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&m, &cfg, &agent(Driver::ScriptedGoToGoal), 2, 1).unwrap();
    for _ in 0..5 {
        sim.step::<&[u8]>(&[]);
    }
    assert!(sim.agents()[0].neighbours().is_empty());
    assert_eq!(sim.radio().delivered, 0);
}

#[test]
fn recorder_sees_every_robot_step_with_what_the_world_executed() {
    let m = env1();
    let mut sim = Sim::new(
        &m,
        &SimConfig::default(),
        &agent(Driver::ScriptedGoToGoal),
        3,
        1,
    )
    .unwrap();
    type Rec = (u64, u16, u8, usize, usize, f32, f32);
    let log: Arc<Mutex<Vec<Rec>>> = Arc::default();
    let l2 = log.clone();
    sim.set_recorder(Box::new(move |r| {
        l2.lock().unwrap().push((
            r.step,
            r.robot,
            r.result.action,
            r.inbox.len(),
            r.outbox.to_cloud.len() + r.outbox.to_radio.len(),
            r.frame.pose.x,
            r.frame.pose.y,
        ));
    }));
    let cloud = [vec![1u8, 2, 3]]; // garbage from the "cloud": dropped by the agents, still in the inbox
    for _ in 0..4 {
        sim.step(&cloud);
    }
    let log = log.lock().unwrap();
    assert_eq!(log.len(), 12);
    for (k, r) in log.iter().enumerate() {
        assert_eq!(r.0, (k / 3) as u64);
        assert_eq!(r.1 as usize, k % 3);
        assert!(r.3 >= 1, "the cloud frame is in every inbox");
        assert!(r.4 >= 1, "a forecast is sent every step");
    }
    // From step 1 on, each robot also hears its 2 neighbours.
    assert!(log[3..].iter().all(|r| r.3 == 3), "{:?}", &log[3..6]);
    // The frames given to the agents are the world's poses.
    let w = sim.world();
    let first = &log[9];
    assert_ne!(
        (first.5, first.6),
        (w.sensed(0).pose.x, w.sensed(0).pose.y),
        "the world moved after the record"
    );
    assert!(
        sim.agents()[0].dropped_total().total() >= 4,
        "garbage frames were counted"
    );
}

#[test]
fn scripted_driver_reaches_the_first_goal_from_the_centre_starts() {
    let m = env1();
    let cfg = SimConfig {
        start_set: "centre".into(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&m, &cfg, &agent(Driver::ScriptedGoToGoal), 2, 5).unwrap();
    let mut goals = Vec::new();
    for _ in 0..120 {
        let out = sim.step::<&[u8]>(&[]);
        goals.extend(
            out.events
                .iter()
                .filter(|e| e.kind == sim_host::EventKind::Goal)
                .copied(),
        );
    }
    // (0, 1.5) and (0, -1.5) to (0, 0): a quarter turn, then 1.2 m straight at 0.0375 m/step.
    let first = goals
        .iter()
        .find(|e| e.robot == 0)
        .expect("robot 0 reached (0, 0)");
    assert!((30..60).contains(&first.step), "{first:?}");
    assert!(goals.iter().any(|e| e.robot == 1));
}

#[test]
fn advice_driver_runs_for_a_whole_episode() {
    let (_, frames, events) = trajectory(5, Driver::Advice, 600);
    assert!(frames >= 2 * 599);
    assert!(events > 0);
}
