//! The rule-based advisor (`Driver::Advice`: Phase 2 self-advice drives, Phase 3 collision
//! controller on) in the sim on the paper's maps: it must keep off the walls and reach goals, since
//! advice-guided exploration replays its actions to the learner.
//!
//! Before the fixes (centre-to-centre inflation, three-beam line test, no clearance check) robot 0
//! on env1 from the training starts clipped the corner of the wall piece at (1.026, 0.873) at step
//! 36/37 of every episode: 109 collisions and 0 goals in 2,000 steps (the `paper_rules` case below
//! reproduces it, so this test can fail).
use agent_core::{AgentConfig, Driver};
use sim_host::{map, EventKind, Sim, SimConfig};

struct Tally {
    collisions: u32,
    goals: u32,
}

fn run(map_file: &str, start_set: &str, steps: usize, paper_rules: bool) -> Tally {
    let m = map::load(std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join(map_file))
        .unwrap_or_else(|e| panic!("{map_file}: {e}"));
    let mut a = AgentConfig {
        driver: Driver::Advice,
        auth_key: Some(sim_host::standalone_key()),
        ..AgentConfig::default()
    };
    if paper_rules {
        a.map.inflate_from_edge = false;
        a.advice.line_clearance_m = 0.0;
        a.advice.clearance_m = 0.0;
        a.advice.replan_every = 1;
        // The paper's collision controller (robot-robot conflicts only): the static-obstacle
        // guard would otherwise turn the robot away from the corner.
        a.collision.wall_clearance_m = 0.0;
    }
    let sc = SimConfig {
        start_set: start_set.into(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&m, &sc, &a, 2, 1).unwrap();
    let mut t = Tally {
        collisions: 0,
        goals: 0,
    };
    for _ in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
        for e in &out.events {
            match e.kind {
                EventKind::Collision => t.collisions += 1,
                EventKind::Goal => t.goals += 1,
                EventKind::Timeout => {}
            }
        }
    }
    t
}

const STEPS: usize = 1500;

/// Measured (seed 1, 2 robots, 1,500 steps; deterministic): env1 training 1 collision / 39 goals,
/// env1 centre 1 / 46, env2 0 / 28 (docs/agent-core.md).
#[test]
fn advisor_keeps_off_the_walls_and_reaches_goals() {
    for (map_file, set) in [
        ("../maps/env1.toml", "training"),
        ("../maps/env1.toml", "centre"),
        ("../maps/env2.toml", ""),
    ] {
        let t = run(map_file, set, STEPS, false);
        println!(
            "{map_file} {set:?}: {} collisions, {} goals in {STEPS} steps (2 robots); {:.1}% of goal attempts ended in a collision",
            t.collisions,
            t.goals,
            100.0 * t.collisions as f64 / (t.collisions + t.goals).max(1) as f64
        );
        assert!(
            t.collisions <= 2,
            "{map_file} {set:?}: {} collisions in {STEPS} steps (at most 2)",
            t.collisions
        );
        assert!(
            t.goals >= 20,
            "{map_file} {set:?}: only {} goals in {STEPS} steps (at least 20)",
            t.goals
        );
    }
}

/// The reference rules alone (switches off) reproduce the corner clip on env1's training starts.
#[test]
fn paper_rules_clip_the_env1_corner() {
    let t = run("../maps/env1.toml", "training", 400, true);
    assert!(
        t.collisions >= 10,
        "expected the known corner clip, got {} collisions",
        t.collisions
    );
}
