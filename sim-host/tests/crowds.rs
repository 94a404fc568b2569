//! Crowd scenarios (`sim_host::scenario`) driven by the host-side ORCA baseline
//! (`agent_core::Driver::Orca` and `OrcaUnicycle`, `sim_host::orca`) and by the shielded advisor:
//! collisions and arrivals.

use agent_core::{AdviceConfig, AgentConfig, CollisionConfig, Driver, ExploreConfig, ShieldConfig};
use sim_host::scenario::{self, Kind};
use sim_host::{EventKind, Sim, SimConfig};
use std::path::Path;

/// What a run of a scenario gave.
#[derive(Debug, Default)]
struct Outcome {
    collisions: usize,
    /// World step of each robot's first goal (its own scenario goal), if reached.
    first_goal: Vec<Option<u64>>,
    timeouts: usize,
}

/// Runs `kind` with `n` robots under `agent` until every robot has reached its goal once, or
/// `max_steps`.
fn run(kind: Kind, n: usize, seed: u64, agent: &AgentConfig, max_steps: u64) -> Outcome {
    let text = scenario::generate(kind, n, seed).expect("scenario");
    let map = sim_host::map::toml_format::parse(Path::new("scenario.toml"), &text).expect("loads");
    // One attempt may take longer than the paper's 500-step arena episodes.
    let cfg = SimConfig {
        episode_steps: 4000,
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&map, &cfg, agent, n, seed).expect("sim");
    let mut o = Outcome {
        first_goal: vec![None; n],
        ..Default::default()
    };
    for _ in 0..max_steps {
        let out = sim.step::<&[u8]>(&[]);
        for e in &out.events {
            match e.kind {
                EventKind::Collision => o.collisions += 1,
                EventKind::Timeout => o.timeouts += 1,
                EventKind::Goal => {
                    let g = &mut o.first_goal[e.robot as usize];
                    g.get_or_insert(e.step);
                }
            }
        }
        if o.first_goal.iter().all(|g| g.is_some()) {
            break;
        }
    }
    o
}

fn orca() -> AgentConfig {
    AgentConfig {
        driver: Driver::Orca,
        advice: AdviceConfig::OFF,
        explore: ExploreConfig::OFF,
        ..AgentConfig::default()
    }
}

#[test]
fn orca_crosses_a_circle_of_8_without_collisions() {
    // Circle of radius 2 m: a 4 m crossing is 107 steps at 0.15 m/s.
    let o = run(Kind::Circle, 8, 1, &orca(), 400);
    eprintln!("{o:?}");
    assert_eq!(o.collisions, 0, "{o:?}");
    // Measured: every robot there by step 126.
    assert!(
        o.first_goal.iter().all(|g| g.is_some_and(|s| s <= 160)),
        "{o:?}"
    );
}

#[test]
fn orca_swaps_4_robots_through_a_doorway_without_collisions() {
    let o = run(Kind::Doorway, 4, 1, &orca(), 600);
    eprintln!("{o:?}");
    assert_eq!(o.collisions, 0, "{o:?}");
    // Measured: every robot through the door and there by step 120.
    assert!(
        o.first_goal.iter().all(|g| g.is_some_and(|s| s <= 200)),
        "{o:?}"
    );
}

fn orca_unicycle() -> AgentConfig {
    AgentConfig {
        driver: Driver::OrcaUnicycle,
        ..orca()
    }
}

#[test]
fn orca_on_unicycle_commands_crosses_circles_and_the_doorway_without_collisions() {
    // Seed 1, no collision, every robot at its goal by step `by`.
    let all_there_by = |kind, n, by| {
        let o = run(kind, n, 1, &orca_unicycle(), 1500);
        eprintln!("{kind:?} {n} {o:?}");
        assert_eq!(o.collisions, 0, "{o:?}");
        assert!(
            o.first_goal.iter().all(|g| g.is_some_and(|s| s <= by)),
            "{o:?}"
        );
    };
    // Four robots facing each other across the centre: without the right bias of the preferred
    // velocity they stop there for good (measured over seeds 1-3 with the five actions' margin:
    // none arrived within 2,000 steps); keeping right, they pass one another. Measured: every
    // robot there by step 103 (on the five actions: 115).
    all_there_by(Kind::Circle, 4, 150);
    // Measured: by step 108 (on the five actions: 126).
    all_there_by(Kind::Circle, 8, 160);
    // Eight robots swapping through the 1 m door, where the five actions collide (measured
    // there: 16 collisions over seeds 1-3): none, all through, more slowly (measured: by step
    // 724; on the five actions by 291).
    all_there_by(Kind::Doorway, 8, 900);
    let a = run(Kind::Hall, 8, 5, &orca_unicycle(), 300);
    let b = run(Kind::Hall, 8, 5, &orca_unicycle(), 300);
    assert_eq!(format!("{a:?}"), format!("{b:?}"), "deterministic per seed");
}

#[test]
fn go_to_goal_without_avoidance_collides_on_the_circle_and_orca_is_deterministic() {
    // The control: the same scene without avoidance meets in the centre.
    let scripted = AgentConfig {
        driver: Driver::ScriptedGoToGoal,
        collision: CollisionConfig {
            on: false,
            ..orca().collision
        },
        ..orca()
    };
    let o = run(Kind::Circle, 8, 1, &scripted, 400);
    assert!(o.collisions >= 4, "{o:?}");
    let a = run(Kind::Hall, 8, 5, &orca(), 300);
    let b = run(Kind::Hall, 8, 5, &orca(), 300);
    assert_eq!(format!("{a:?}"), format!("{b:?}"));
}

/// The self-advice robot with the collision controller and the safety shield (map patch and
/// rotations in place): the configuration the shipped general policy's advisor runs. With a run
/// key, so the robots hear each other's pose forecasts (a robot without one is mute and deaf).
fn advisor_shielded() -> AgentConfig {
    AgentConfig {
        driver: Driver::Advice,
        auth_key: Some(sim_host::standalone_key()),
        explore: ExploreConfig::OFF,
        shield: ShieldConfig {
            on: true,
            ..ShieldConfig::DEFAULT
        },
        ..AgentConfig::default()
    }
}

#[test]
fn the_shielded_advisor_crosses_a_circle_of_8_without_collisions_and_all_arrive() {
    let o = run(Kind::Circle, 8, 1, &advisor_shielded(), 1500);
    eprintln!("{o:?}");
    assert_eq!(o.collisions, 0, "{o:?}");
    assert_eq!(o.timeouts, 0, "{o:?}");
    // Measured: every robot there by step 457 (ORCA: 126).
    assert!(
        o.first_goal.iter().all(|g| g.is_some_and(|s| s <= 600)),
        "{o:?}"
    );
    // The same robots with Table I actions only (no rotation in place): boxed in at the centre,
    // their sharpest turns still move them into each other (measured: 4 collisions).
    let no_rot = AgentConfig {
        shield: ShieldConfig {
            rotate: false,
            ..advisor_shielded().shield
        },
        ..advisor_shielded()
    };
    let r = run(Kind::Circle, 8, 1, &no_rot, 1500);
    eprintln!("without rotations: {r:?}");
    assert!(r.collisions > 0, "{r:?}");
}

#[test]
fn the_shielded_advisor_swaps_8_robots_through_a_corridor_and_a_doorway() {
    // The swap of `sim-host scenario` (half the robots at each side, every goal the mirror of its
    // start), no known map, the shield's unsticking off (its default). Measured, last first
    // arrival: with the paper's priority rule corridor 1392, doorway 927; with conflicts only
    // between robots that close in (`collision.closing_only`, docs/agent-core.md "Stand-offs in
    // crowds") corridor 742, doorway 938. (With unsticking after 20 steps: 1562, 1039, 750, 938.) (With that, yielding away from the robots yielded to, stand-offs broken after 40 steps
    // and the 1.2 m trigger together, no robot reached the doorway's other side in 2000 steps.)
    let base = advisor_shielded();
    let closing = AgentConfig {
        collision: CollisionConfig {
            closing_only: true,
            ..base.collision
        },
        ..base
    };
    for (kind, agent, by) in [
        (Kind::Corridor, base, 1700),
        (Kind::Doorway, base, 1200),
        (Kind::Corridor, closing, 900),
        (Kind::Doorway, closing, 1100),
    ] {
        let o = run(kind, 8, 1, &agent, 2000);
        eprintln!(
            "{kind:?} closing_only {}: {o:?}",
            agent.collision.closing_only
        );
        assert_eq!(o.collisions, 0, "{kind:?} {o:?}");
        assert_eq!(o.timeouts, 0, "{kind:?} {o:?}");
        assert!(
            o.first_goal.iter().all(|g| g.is_some_and(|s| s <= by)),
            "{kind:?}: every robot at its goal by step {by}: {o:?}"
        );
    }
}
