//! `host-trainer train` on generated worlds (`[map.generator]`): the world changes every
//! `every_episodes` episodes in the sim process and the trainer alike, lockstep metrics are the
//! same in one process and two, and the Phase 1 map at the end is that of the last world only.

use sim_host::generate::{GeneratorConfig, Kind, WorldSchedule};
use sim_host::geometry::v2;
use std::path::{Path, PathBuf};
use std::process::Command;

const EPISODE_STEPS: u32 = 50;
const STEPS: u64 = 170;

fn root() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("..")
}

fn generator() -> GeneratorConfig {
    GeneratorConfig {
        kind: Kind::Corridors,
        width: [7.0, 9.0],
        height: [7.0, 9.0],
        seed: 5,
        every_episodes: 1,
    }
}

/// A small, fast run of configs/env1.toml on generated corridors, a new world every 50 steps.
fn train(runs: &Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let g = generator();
    let sets = [
        format!("run.runs_dir=\"{}\"", runs.display()),
        "learner.hidden=[32, 32]".into(),
        "learner.batch=16".into(),
        "learner.memory=2000".into(),
        format!("sim.episode_steps={EPISODE_STEPS}"),
        format!("map.generator.kind=\"{}\"", g.kind.name()),
        format!("map.generator.width={:?}", g.width),
        format!("map.generator.height={:?}", g.height),
        format!("map.generator.seed={}", g.seed),
        format!("map.generator.every_episodes={}", g.every_episodes),
    ];
    let mut c = Command::new(env!("CARGO_BIN_EXE_host-trainer"));
    c.current_dir(root())
        .args(["train", "--config", "configs/env1.toml", "--name", name])
        .args(["--steps", &STEPS.to_string(), "--no-eval"])
        .args(extra);
    for s in &sets {
        c.arg("--set").arg(s);
    }
    let o = c.output().expect("host-trainer runs");
    assert!(
        o.status.success(),
        "exit {:?}\nstderr:\n{}",
        o.status,
        String::from_utf8_lossy(&o.stderr)
    );
    let s = std::fs::read_to_string(runs.join(name).join("summary.json")).unwrap();
    serde_json::from_str(&s).unwrap()
}

/// Share of the Phase 1 map's occupied cells within 0.15 m of a wall of `map`.
fn occupied_near_walls(run: &Path, map: &sim_host::map::Map) -> f64 {
    let yaml = run.join("map.yaml");
    let y =
        sim_host::map::ros::parse_yaml(&yaml, &std::fs::read_to_string(&yaml).unwrap()).unwrap();
    let img = sim_host::map::image::load(&run.join(&y.image)).unwrap();
    let (mut occ, mut near) = (0usize, 0usize);
    for row in 0..img.height {
        for col in 0..img.width {
            if img.pixels[row * img.width + col] > 0.1 {
                continue;
            }
            let j = (img.height - 1 - row) as f32;
            let p = v2(
                y.origin[0] + (col as f32 + 0.5) * y.resolution,
                y.origin[1] + (j + 0.5) * y.resolution,
            );
            occ += 1;
            near += (map.clearance(p) < 0.15 || map.is_solid(p)) as usize;
        }
    }
    assert!(occ > 20, "the Phase 1 map has occupied cells ({occ})");
    near as f64 / occ as f64
}

#[test]
fn training_on_generated_worlds_changes_world_in_both_processes() {
    let dir = tempfile::tempdir().unwrap();
    let two = train(dir.path(), "two", &[]);
    let one = train(dir.path(), "one", &["--in-process"]);
    for s in [&two, &one] {
        assert_eq!(s["env_steps"], STEPS, "{s}");
        assert!(s["counters"]["world_changes"].as_u64().unwrap() >= 2, "{s}");
    }
    let metrics =
        |n: &str| std::fs::read_to_string(dir.path().join(n).join("metrics.csv")).unwrap();
    assert!(metrics("one").lines().count() > 2, "some attempts ended");
    assert_eq!(
        metrics("one"),
        metrics("two"),
        "the sim process follows the same worlds as the in-process sim"
    );
    // The Phase 1 map was restarted at the last change: its walls are the last world's.
    let k = two["counters"]["world"].as_u64().unwrap();
    let schedule = WorldSchedule::new(&generator(), EPISODE_STEPS).unwrap();
    let (last, before) = (schedule.map(k).unwrap(), schedule.map(k - 1).unwrap());
    let run = dir.path().join("two");
    let (on_last, on_before) = (
        occupied_near_walls(&run, &last),
        occupied_near_walls(&run, &before),
    );
    eprintln!(
        "world {k}: {on_last:.3} of the Phase 1 map's occupied cells on its walls, world {}: {on_before:.3}; summary counters {}",
        k - 1,
        two["counters"]
    );
    assert!(
        on_last > 0.9,
        "{on_last} of the occupied cells on world {k}'s walls"
    );
    assert!(
        on_last > on_before + 0.1,
        "world {k}: {on_last}, world {}: {on_before}",
        k - 1
    );
}
