//! The safety shield on a public ROS map (the Nav2 depot, a test map: nothing is tuned on it):
//! two robots driven by chance (a uniformly random action every step, self-advice updating the map
//! patch) from the depot's start set, whose first start is in a pocket about 1.4 m wide beside
//! shelving. With the shield reading the map patch and rotating in place no action it lets through
//! collides; reading the scan alone, with Table I actions only, some do.

use agent_core::{AgentConfig, Driver, ExploreConfig, ShieldConfig};
use sim_host::{EventKind, Sim, SimConfig};

fn collisions(shield_map: bool, shield_rotate: bool, steps: usize, seed: u64) -> usize {
    let map = sim_host::map::load(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../maps/ros/depot.toml"
    ))
    .expect("depot map");
    let agent = AgentConfig {
        driver: Driver::Random,
        explore: ExploreConfig::OFF,
        shield: ShieldConfig {
            on: true,
            map: shield_map,
            rotate: shield_rotate,
            ..ShieldConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    let sc = SimConfig {
        start_set: "real".into(),
        ..SimConfig::default()
    };
    let mut sim = Sim::new(&map, &sc, &agent, 2, seed).expect("sim");
    let mut n = 0;
    for _ in 0..steps {
        let out = sim.step::<&[u8]>(&[]);
        n += out
            .events
            .iter()
            .filter(|e| e.kind == EventKind::Collision)
            .count();
    }
    n
}

#[test]
fn chance_under_the_shield_never_collides_on_the_depot() {
    let (steps, seeds) = (1500, [1u64, 2, 3]);
    let on: Vec<_> = seeds
        .iter()
        .map(|s| collisions(true, true, steps, *s))
        .collect();
    let scan_only: Vec<_> = seeds
        .iter()
        .map(|s| collisions(false, false, steps, *s))
        .collect();
    println!("depot, 2 random robots, {steps} steps, seeds {seeds:?}: collisions with map + rotation {on:?}, scan only {scan_only:?}");
    assert!(on.iter().all(|c| *c == 0), "{on:?}");
    // Measured: 1, 1, 3 (the same seeds are the same runs).
    assert!(scan_only.iter().sum::<usize>() > 0, "{scan_only:?}");
}
