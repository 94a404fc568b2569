//! The known map (`map.prior`): on a 16 m x 10 m floor of four rooms whose walls (6.5-7.5 m) are
//! longer than the robot's map patch (4.8 m), a robot driven by the advisor alone
//! (`Driver::Advice`) reaches more goals when the trainer's known-map tiles
//! (`prior_map::map_frames`) arrive and it plans over the coarse global grid
//! (`AdviceConfig::global_plan`) than with the patch alone.
use agent_core::{AdviceConfig, AgentConfig, Driver};
use host_trainer::prior_map::map_frames;
use shared::AuthKey;
use sim_host::episode::LimitFrom;
use sim_host::{EventKind, Sim, SimConfig};
use std::path::Path;

/// Four rooms: a wall x = 8 from the floor up to y = 7.5 (2.5 m gap at the top), and a wall
/// y = 5 on each side of it with a 1.5 m door next to the middle wall.
const FLOOR: &str = r#"
name = "four-rooms"
wall_thickness = 0.15

[[polygon]]
points = [[0.0, 0.0], [16.0, 0.0], [16.0, 10.0], [0.0, 10.0]]

[[segment]]
from = [8.0, 0.0]
to = [8.0, 7.5]
[[segment]]
from = [0.0, 5.0]
to = [6.5, 5.0]
[[segment]]
from = [9.5, 5.0]
to = [16.0, 5.0]

[[start_set]]
name = "corner"
poses = [[2.0, 2.0, 0.0]]

[goals]
list = [[2.0, 7.5], [14.0, 7.5], [14.0, 2.5], [2.0, 2.5]]
"#;

const STEPS: usize = 3000;

struct Outcome {
    goals: u32,
    collisions: u32,
    global_plans: u32,
    global_failed: u32,
    /// The patch's A* plans, and those that found no path.
    plans: u32,
    plans_failed: u32,
}

fn run(prior: bool) -> Outcome {
    let map = sim_host::map::toml_format::parse(Path::new("four-rooms.toml"), FLOOR).unwrap();
    drive(&map, "corner", 1, STEPS, prior)
}

/// `steps` steps of `robots` advisor-driven robots on `map`, with or without its known map.
fn drive(
    map: &sim_host::map::Map,
    starts: &str,
    robots: usize,
    steps: usize,
    prior: bool,
) -> Outcome {
    let key = AuthKey::new([7; 32]);
    let run_id = 77;
    let agent = AgentConfig {
        driver: Driver::Advice,
        run_id,
        auth_key: Some(key),
        advice: AdviceConfig {
            global_plan: prior,
            ..AdviceConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    // Room to room is up to 19 m (~600 steps): the limit measures planning, not speed.
    let sc = SimConfig {
        start_set: starts.into(),
        episode_steps: 1500,
        limit_from: LimitFrom::Attempt,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(map, &sc, &agent, robots, 3).unwrap();
    let frames = if prior {
        map_frames(map, agent.map.cell_m, run_id, &key).unwrap()
    } else {
        Vec::new()
    };
    let mut o = Outcome {
        goals: 0,
        collisions: 0,
        global_plans: 0,
        global_failed: 0,
        plans: 0,
        plans_failed: 0,
    };
    for t in 0..steps {
        let out = if t == 0 {
            sim.step(&frames)
        } else {
            sim.step::<&[u8]>(&[])
        };
        for e in &out.events {
            match e.kind {
                EventKind::Goal => o.goals += 1,
                EventKind::Collision => o.collisions += 1,
                EventKind::Timeout => {}
            }
        }
    }
    for a in sim.agents() {
        let sa = a.self_advice();
        o.global_plans += sa.global.plans;
        o.global_failed += sa.global.failed;
        o.plans += sa.plans;
        o.plans_failed += sa.reasons.failed;
    }
    o
}

#[test]
fn known_map_reaches_goals_the_patch_alone_does_not() {
    let with = run(true);
    let without = run(false);
    println!(
        "four rooms, 1 robot, {STEPS} steps: with the known map {} goals / {} collisions \
         ({} coarse plans, {} without a path; patch A* {} plans, {} without a path); \
         patch only {} goals / {} collisions (patch A* {} plans, {} without a path)",
        with.goals,
        with.collisions,
        with.global_plans,
        with.global_failed,
        with.plans,
        with.plans_failed,
        without.goals,
        without.collisions,
        without.plans,
        without.plans_failed
    );
    assert!(with.global_plans > 0, "no coarse plan ran");
    assert!(
        with.global_failed < with.global_plans,
        "the coarse plan never found a path"
    );
    assert_eq!(without.global_plans, 0, "global planning ran without a map");
    assert!(
        with.goals > without.goals,
        "known map: {} goals, patch only: {}",
        with.goals,
        without.goals
    );
}

/// Env1 (4.7 m, inside the 4.8 m patch), 2 robots, 600 steps: every goal is reachable, so every
/// coarse plan finds a path; prints the patch A*'s plans without a path with and without the map.
#[test]
fn env1_coarse_plans_all_find_a_path() {
    let m = sim_host::map::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../maps/env1.toml")).unwrap();
    let with = drive(&m, "training", 2, 600, true);
    let without = drive(&m, "training", 2, 600, false);
    println!(
        "env1 training starts, 2 robots, 600 steps: known map {} goals / {} collisions, patch A* \
         {} plans, {} without a path ({} coarse plans); patch only {} goals / {} collisions, \
         {} plans, {} without a path",
        with.goals,
        with.collisions,
        with.plans,
        with.plans_failed,
        with.global_plans,
        without.goals,
        without.collisions,
        without.plans,
        without.plans_failed
    );
    assert!(with.global_plans > 0);
    assert_eq!(with.global_failed, 0, "a coarse plan found no path on env1");
}
