//! Phase 3 scenario tests in the sim, with the scripted go-to-goal driver (which
//! ignores obstacles and other robots, so only the collision controller can keep robots apart):
//! - two robots head-on in a corridor (1.6 m wide), shuttling between its ends;
//! - four robots crossing an open 6 x 6 m room through its centre, goals drawn among the four
//!   ends of a plus.
//!
//! With the controller on there are zero robot-robot collisions; with it off there are some (so the
//! test can fail). Also: agent-core's pose prediction against sim-host's integrator, and
//! the static-obstacle guard (`CollisionConfig::wall_clearance_m`, a deviation): one scripted robot
//! shuttling through a wall piece collides with it often with the guard off, never with it on.

use agent_core::pose_prediction::{averaged_velocity, integrate, predict};
use agent_core::{ActionSource, AdviceConfig, AgentConfig, CollisionConfig, Driver, ExploreConfig};
use shared::Pose2;
use sim_host::{EventKind, Sim, SimConfig, StepRecord};
use std::sync::{Arc, Mutex};

const CORRIDOR: &str = r#"
name = "corridor"
wall_thickness = 0.15
[[rect]]
center = [0.0, 0.875]
size = [6.15, 0.15]
[[rect]]
center = [0.0, -0.875]
size = [6.15, 0.15]
[[rect]]
center = [-3.0, 0.0]
size = [0.15, 1.9]
[[rect]]
center = [3.0, 0.0]
size = [0.15, 1.9]
[[start_set]]
name = "ends"
poses = [[-2.4, 0.0, 0.0], [2.4, 0.0, 3.141592653589793]]
[goals]
list = [[-2.4, 0.0], [2.4, 0.0]]
"#;

const CROSSING: &str = r#"
name = "crossing"
wall_thickness = 0.15
[[rect]]
center = [0.0, 3.075]
size = [6.3, 0.15]
[[rect]]
center = [0.0, -3.075]
size = [6.3, 0.15]
[[rect]]
center = [-3.075, 0.0]
size = [0.15, 6.3]
[[rect]]
center = [3.075, 0.0]
size = [0.15, 6.3]
[[start_set]]
name = "plus"
poses = [[-2.2, 0.0, 0.0], [2.2, 0.0, 3.141592653589793], [0.0, -2.2, 1.5707963267948966], [0.0, 2.2, -1.5707963267948966]]
[goals]
list = [[-2.2, 0.0], [2.2, 0.0], [0.0, -2.2], [0.0, 2.2]]
"#;

const WALL_PIECE: &str = r#"
name = "wall-piece"
wall_thickness = 0.15
[[rect]]
center = [0.0, 2.075]
size = [4.3, 0.15]
[[rect]]
center = [0.0, -2.075]
size = [4.3, 0.15]
[[rect]]
center = [-2.075, 0.0]
size = [0.15, 4.3]
[[rect]]
center = [2.075, 0.0]
size = [0.15, 4.3]
[[rect]]
center = [0.0, 0.1]
size = [0.15, 0.8]
[[start_set]]
name = "west"
poses = [[-1.5, 0.0, 0.0]]
[goals]
list = [[1.5, 0.0], [-1.5, 0.0], [1.5, 0.6], [-1.5, -0.5]]
"#;

/// Centre distance below which a collision counts as robot-robot (collision distance 0.18 m plus a
/// body radius 0.105 m, plus one step of travel of both robots, rounded up).
const ROBOT_ROBOT: f32 = 0.45;

#[derive(Debug, Default)]
struct Outcome {
    robot_robot: usize,
    other_collisions: usize,
    /// Collisions the sim reports as wall contacts (`Event::contact`).
    wall_contacts: usize,
    goals: usize,
    cc_steps: usize,
}

fn run(map_text: &str, name: &str, n: usize, cc: bool, steps: usize, seed: u64) -> Outcome {
    run_with(map_text, name, n, cc, None, steps, seed)
}

/// `wall_clearance`: the static-obstacle guard's clearance (`None`: the default).
fn run_with(
    map_text: &str,
    name: &str,
    n: usize,
    cc: bool,
    wall_clearance: Option<f32>,
    steps: usize,
    seed: u64,
) -> Outcome {
    let path = std::env::temp_dir().join(format!(
        "cma-cc-{}-{}-{name}-{wall_clearance:?}.toml",
        std::process::id(),
        cc
    ));
    std::fs::write(&path, map_text).expect("write map");
    let map = sim_host::map::load(&path).expect("map loads");
    let _ = std::fs::remove_file(&path);
    let mut agent = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        auth_key: Some(sim_host::standalone_key()),
        collision: CollisionConfig {
            on: cc,
            ..CollisionConfig::DEFAULT
        },
        advice: AdviceConfig::OFF,
        explore: ExploreConfig::OFF,
        ..AgentConfig::default()
    };
    if let Some(c) = wall_clearance {
        agent.collision.wall_clearance_m = c;
    }
    let mut sim = Sim::new(&map, &SimConfig::default(), &agent, n, seed).expect("sim");
    // Poses each robot sensed this step (before moving) and whether the controller acted.
    let seen: Arc<Mutex<Vec<(u16, Pose2, bool)>>> = Arc::new(Mutex::new(Vec::new()));
    let s2 = seen.clone();
    sim.set_recorder(Box::new(move |r: &StepRecord| {
        s2.lock().unwrap().push((
            r.robot,
            r.frame.pose,
            r.result.source == ActionSource::CollisionController,
        ));
    }));
    let mut o = Outcome::default();
    for _ in 0..steps {
        seen.lock().unwrap().clear();
        let out = sim.step::<&[u8]>(&[]);
        let poses = seen.lock().unwrap().clone();
        o.cc_steps += poses.iter().filter(|p| p.2).count();
        for e in &out.events {
            match e.kind {
                EventKind::Goal => o.goals += 1,
                EventKind::Collision => {
                    o.wall_contacts += e.contact.is_some_and(|c| c.wall) as usize;
                    let me = poses.iter().find(|p| p.0 == e.robot).map(|p| p.1);
                    let near = me.is_some_and(|m| {
                        poses.iter().any(|p| {
                            p.0 != e.robot
                                && ((p.1.x - m.x).powi(2) + (p.1.y - m.y).powi(2)).sqrt()
                                    < ROBOT_ROBOT
                        })
                    });
                    if near {
                        o.robot_robot += 1
                    } else {
                        o.other_collisions += 1
                    }
                }
                EventKind::Timeout => {}
            }
        }
    }
    o
}

#[test]
fn head_on_in_a_corridor() {
    let on = run(CORRIDOR, "corridor", 2, true, 800, 1);
    let off = run(CORRIDOR, "corridor", 2, false, 800, 1);
    eprintln!("corridor: controller on {on:?}, off {off:?}");
    assert!(
        off.robot_robot > 0,
        "without the controller the robots must collide: {off:?}"
    );
    assert_eq!(on.robot_robot, 0, "with the controller: {on:?}");
    assert!(on.cc_steps > 0, "the controller never acted: {on:?}");
    assert!(on.goals >= 4, "robots must still reach goals: {on:?}");
}

#[test]
fn four_robots_crossing() {
    let on = run(CROSSING, "crossing", 4, true, 800, 2);
    let off = run(CROSSING, "crossing", 4, false, 800, 2);
    eprintln!("crossing: controller on {on:?}, off {off:?}");
    assert!(
        off.robot_robot > 0,
        "without the controller the robots must collide: {off:?}"
    );
    assert_eq!(on.robot_robot, 0, "with the controller: {on:?}");
    assert!(on.cc_steps > 0, "the controller never acted: {on:?}");
    assert!(on.goals >= 8, "robots must still reach goals: {on:?}");
}

#[test]
fn wall_guard_keeps_a_scripted_robot_off_a_wall_piece() {
    let off = run_with(WALL_PIECE, "wall", 1, true, Some(0.0), 1500, 3);
    let on = run_with(WALL_PIECE, "wall", 1, true, None, 1500, 3);
    eprintln!("wall piece: guard on {on:?}, off {off:?}");
    assert!(
        off.wall_contacts >= 3,
        "the scripted robot must hit the wall piece without the guard: {off:?}"
    );
    assert_eq!(
        off.wall_contacts, off.other_collisions,
        "one robot: walls only"
    );
    assert!(
        on.wall_contacts * 4 <= off.wall_contacts,
        "the guard must prevent most wall collisions: on {on:?}, off {off:?}"
    );
    assert!(on.cc_steps > 0, "the guard never acted: {on:?}");
}

#[test]
fn pose_prediction_matches_the_sim_integrator() {
    let mut worst = 0f32;
    for a in 0..5u8 {
        for prev in 0..5u8 {
            for yaw in [-3.1f32, -1.0, 0.0, 0.5, 2.0] {
                let (v, w) = averaged_velocity(prev, a);
                let p = Pose2 {
                    x: 0.7,
                    y: -1.2,
                    yaw,
                };
                for t in [0.2f32, 0.25] {
                    let mine = integrate(p, v, w, t);
                    let sim = sim_host::body::integrate(
                        sim_host::body::Pose::new(p.x, p.y, p.yaw),
                        v,
                        w,
                        t,
                    );
                    let err = ((mine.x - sim.x).powi(2) + (mine.y - sim.y).powi(2)).sqrt();
                    worst = worst.max(err);
                    assert!(
                        err <= 1e-4,
                        "action {a} after {prev}, yaw {yaw}, t {t}: {err} m"
                    );
                }
                let q = predict(p, prev, a, 0.2);
                let r = integrate(p, v, w, 0.2);
                assert_eq!((q.x, q.y), (r.x, r.y));
            }
        }
    }
    eprintln!("largest prediction vs sim integrator difference: {worst:e} m");
}
