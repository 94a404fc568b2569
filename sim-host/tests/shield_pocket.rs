//! The safety shield (`ShieldConfig::on`) in the sim: a robot in a pocket 1.4 m wide, driven by
//! the scripted go-to-goal controller (it ignores obstacles) toward a goal behind the pocket's end
//! wall, so every step pushes it into that wall. The static-obstacle guard is off in both runs
//! (the paper's collision controller): without the shield the robot hits the end wall again after
//! every reset; with it, never.

use agent_core::{
    ActionSource, AdviceConfig, AgentConfig, CollisionConfig, Driver, ExploreConfig, ShieldConfig,
};
use sim_host::map::toml_format;
use sim_host::{EventKind, Sim, SimConfig, StepRecord};
use std::sync::{Arc, Mutex};

/// A 6 x 5 m room; the pocket's free interior is x in [-1.5, 1.0], y in [-0.7, 0.7] (open to the
/// west); the goal lies behind its end wall.
const POCKET: &str = r#"
name = "pocket"
wall_thickness = 0.15
[[rect]]
center = [0.0, 2.575]
size = [6.3, 0.15]
[[rect]]
center = [0.0, -2.575]
size = [6.3, 0.15]
[[rect]]
center = [-3.075, 0.0]
size = [0.15, 5.3]
[[rect]]
center = [3.075, 0.0]
size = [0.15, 5.3]
[[rect]] # pocket, north side
center = [-0.25, 0.775]
size = [2.5, 0.15]
[[rect]] # pocket, south side
center = [-0.25, -0.775]
size = [2.5, 0.15]
[[rect]] # pocket, end wall
center = [1.075, 0.0]
size = [0.15, 1.7]
[[start_set]]
name = "pocket"
poses = [[-0.6, 0.3, 0.2]]
[goals]
list = [[2.2, 0.0], [2.2, 0.4]]
"#;

#[derive(Debug, Default)]
struct Outcome {
    collisions: usize,
    shield_steps: usize,
}

fn run(shield: bool, steps: usize) -> Outcome {
    let map = toml_format::parse(std::path::Path::new("pocket.toml"), POCKET).expect("map");
    let agent = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        shield: ShieldConfig {
            on: shield,
            ..ShieldConfig::DEFAULT
        },
        advice: AdviceConfig::OFF,
        explore: ExploreConfig::OFF,
        collision: CollisionConfig {
            wall_clearance_m: 0.0,
            ..CollisionConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    let sc = SimConfig {
        start_set: "pocket".into(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&map, &sc, &agent, 1, 1).expect("sim");
    let shielded = Arc::new(Mutex::new(0usize));
    let s2 = shielded.clone();
    sim.set_recorder(Box::new(move |r: &StepRecord| {
        if r.result.shielded {
            assert_eq!(r.result.source, ActionSource::Shield);
            *s2.lock().unwrap() += 1;
        }
    }));
    let mut o = Outcome::default();
    for _ in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
        o.collisions += out
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Collision)
            .count();
    }
    o.shield_steps = *shielded.lock().unwrap();
    o
}

#[test]
fn shield_keeps_a_scripted_robot_off_the_pocket_wall() {
    let steps = 600;
    let off = run(false, steps);
    let on = run(true, steps);
    println!("pocket 1.4 m, {steps} steps: shield off {off:?}, on {on:?}");
    assert!(off.collisions > 0, "shield off: {off:?}");
    assert_eq!(off.shield_steps, 0);
    assert_eq!(on.collisions, 0, "shield on: {on:?}");
    assert!(on.shield_steps > 0, "shield on: {on:?}");
}
