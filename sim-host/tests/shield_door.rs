//! The shield's narrow passages (`ShieldConfig::pass_straight`) in the sim: a robot on the centre
//! line of a 0.7 m door, driven by the scripted go-to-goal controller toward a goal straight
//! through it and back (self-advice on, for the map patch the shield reads: the scan's beams are
//! too sparse to show the door's 0.15 m jambs from inside it). A 0.7 m door holds no pose from which a sharpest-turn circle keeps the
//! shield's 0.22 m (that needs 0.76 m), so without the switch the shield stops the robot at the
//! door for good; with it the robot drives through, and nothing collides either way.

use agent_core::{AgentConfig, CollisionConfig, Driver, ExploreConfig, ShieldConfig};
use sim_host::map::toml_format;
use sim_host::{EventKind, Sim, SimConfig};

/// A 6 x 3 m room split by a wall at x = 0 with a 0.7 m door (faces at y = +-0.35).
const DOOR: &str = r#"
name = "door"
wall_thickness = 0.15
[[polygon]]
points = [[-3.0, -1.5], [3.0, -1.5], [3.0, 1.5], [-3.0, 1.5]]
[[segment]]
from = [0.0, -1.5]
to = [0.0, -0.425]
[[segment]]
from = [0.0, 0.425]
to = [0.0, 1.5]
[[start_set]]
name = "door"
poses = [[-1.2, 0.0, 0.0]]
goals = [[1.2, 0.0]]
"#;

/// Goals and collisions in `steps` steps.
fn run(pass_straight: bool, steps: usize) -> (usize, usize) {
    let map = toml_format::parse(std::path::Path::new("door.toml"), DOOR).expect("map");
    let agent = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        shield: ShieldConfig {
            on: true,
            pass_straight,
            ..ShieldConfig::DEFAULT
        },
        explore: ExploreConfig::OFF,
        collision: CollisionConfig {
            wall_clearance_m: 0.0,
            ..CollisionConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    let sc = SimConfig {
        start_set: "door".into(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&map, &sc, &agent, 1, 1).expect("sim");
    let (mut goals, mut collisions) = (0, 0);
    for _ in 0..steps {
        for e in sim.step::<&[u8]>(&[]).events {
            goals += (e.kind == EventKind::Goal) as usize;
            collisions += (e.kind == EventKind::Collision) as usize;
        }
    }
    (goals, collisions)
}

#[test]
fn pass_straight_lets_a_robot_through_a_door_narrower_than_a_turning_circle() {
    let steps = 600;
    let off = run(false, steps);
    let on = run(true, steps);
    println!("0.7 m door, {steps} steps: (goals, collisions) without {off:?}, with {on:?}");
    assert_eq!(off, (0, 0), "without pass_straight");
    assert_eq!(on.1, 0, "with pass_straight: {on:?}");
    // 2.4 m each way at up to 0.15 m/s: 64 steps at least. Measured: 5 crossings (the robot
    // rotates at the door's mouth until straight on fits).
    assert!(on.0 >= 4, "with pass_straight: {on:?}");
}
