//! The generator's guarantees: sizes checked, same seed same bytes, seeds differ, starts and
//! goals in one connected free region with clearance, both formats load with the same walls.

use super::*;

fn spec(kind: Kind, w: f32, h: f32, seed: u64) -> GenSpec {
    GenSpec {
        kind,
        width: w,
        height: h,
        seed,
    }
}

#[test]
fn sizes_outside_4_to_30_m_are_refused() {
    for (w, h) in [(3.9, 8.0), (8.0, 30.5), (f32::NAN, 8.0)] {
        let e = generate(&spec(Kind::Rooms, w, h, 1))
            .unwrap_err()
            .to_string();
        assert!(e.contains("4 to 30 m"), "{e}");
    }
    assert!(generate(&spec(Kind::Rooms, 4.0, 30.0, 1)).is_ok());
}

#[test]
fn same_seed_same_bytes_and_different_seeds_differ() {
    for kind in Kind::ALL {
        let a = generate(&spec(kind, 12.0, 9.0, 7)).unwrap();
        let b = generate(&spec(kind, 12.0, 9.0, 7)).unwrap();
        let c = generate(&spec(kind, 12.0, 9.0, 8)).unwrap();
        assert_eq!(a.toml(), b.toml(), "{kind:?}");
        assert_eq!(a.map, b.map, "{kind:?}");
        assert_ne!(a.toml(), c.toml(), "{kind:?}");
        assert_ne!(a.map.walls, c.map.walls, "{kind:?}");
    }
}

/// Every start and goal lies in free space with clearance, in one 4-connected region of the
/// places a robot of the sim's collision distance can be (so a grid planner reaches every goal
/// from every start), built here independently of the generator's own placement.
fn check_reachable(m: &Map, what: &str) {
    let walls = WallIndex::new(&m.walls, m.bounds, WALL_CELL);
    let free = FreeSpace::new(m, &walls, PASSABLE, 0.3);
    let starts = &m.start_sets[0].poses;
    assert!(!starts.is_empty() && m.goals.len() >= 2, "{what}");
    let points: Vec<Vec2> = starts
        .iter()
        .map(|p| v2(p.x, p.y))
        .chain(m.goals.iter().copied())
        .collect();
    let region = free.region(points[0]);
    assert!(region.is_some(), "{what}: first start is not passable");
    for p in &points {
        assert!(!m.is_solid(*p), "{what}: {p:?} inside a wall");
        assert!(
            m.clearance(*p) >= CLEARANCE - 0.06,
            "{what}: {p:?} too near a wall"
        );
        assert_eq!(free.region(*p), region, "{what}: {p:?} in another region");
    }
}

#[test]
fn every_kind_at_several_sizes_has_reachable_starts_and_goals() {
    let sizes = [
        (4.0, 4.0),
        (6.0, 11.0),
        (9.5, 7.0),
        (14.0, 14.0),
        (20.0, 8.0),
    ];
    for kind in Kind::ALL {
        for seed in 0..50u64 {
            let (w, h) = sizes[seed as usize % sizes.len()];
            let s = spec(kind, w, h, seed);
            let m = generate_map(&s).unwrap_or_else(|e| panic!("{}: {e}", s.name()));
            check_reachable(&m, &s.name());
        }
    }
}

#[test]
fn the_largest_worlds_generate() {
    for kind in Kind::ALL {
        let s = spec(kind, 30.0, 30.0, 3);
        check_reachable(&generate_map(&s).unwrap(), &s.name());
    }
}

#[test]
fn kinds_have_their_features() {
    // Corridors: narrow passages exist (some free point with both sides within 0.5 m).
    let m = generate_map(&spec(Kind::Corridors, 14.0, 14.0, 2)).unwrap();
    let walls = WallIndex::new(&m.walls, m.bounds, WALL_CELL);
    let narrow = (0..140 * 140).any(|c| {
        let p = v2((c % 140) as f32 * 0.1 + 0.05, (c / 140) as f32 * 0.1 + 0.05);
        let d2 = walls.nearest_within2(p, 0.5);
        (0.3 * 0.3..=0.4 * 0.4).contains(&d2) && !m.is_solid(p)
    });
    assert!(narrow, "corridors of 0.7-0.8 m");
    // Hall: a point in the open middle sees no wall within the 3.5 m lidar range.
    let m = generate_map(&spec(Kind::Hall, 16.0, 16.0, 2)).unwrap();
    assert!(
        m.clearance(v2(8.0, 8.0)) > 3.5,
        "{}",
        m.clearance(v2(8.0, 8.0))
    );
    // Rooms: interior walls (more solids than the four outer walls).
    let m = generate_map(&spec(Kind::Rooms, 12.0, 12.0, 2)).unwrap();
    assert!(m.solids.len() > 8, "{} rects", m.solids.len());
}

#[test]
fn both_formats_load_with_the_same_walls() {
    let dir = std::env::temp_dir().join(format!("simhost-gen-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let g = generate(&spec(Kind::Mixed, 11.0, 7.5, 4)).unwrap();
    let files = g.write(&dir.join("w.toml")).unwrap();
    assert_eq!(std::fs::read_to_string(&files[0]).unwrap(), g.toml());
    let t = crate::map::load(dir.join("w.toml")).unwrap();
    assert_eq!(t.walls, g.map.walls);
    assert_eq!(t.start_sets, g.map.start_sets);
    assert_eq!(t.goals, g.map.goals);
    let files = g.write(&dir.join("w.yaml")).unwrap();
    assert_eq!(files.len(), 2);
    let r = crate::map::load(dir.join("w.yaml")).unwrap();
    let grid = r.grid.as_ref().unwrap();
    assert_eq!((grid.width, grid.height), (220, 150));
    // Cell centres agree between the two (the grid's cells are the TOML rects' cells).
    for j in 0..150 {
        for i in 0..220 {
            let p = v2((i as f32 + 0.5) * CELL, (j as f32 + 0.5) * CELL);
            assert_eq!(r.is_solid(p), t.is_solid(p), "{p:?}");
        }
    }
    let e = g.write(&dir.join("w.png")).unwrap_err().to_string();
    assert!(e.contains(".toml") && e.contains(".yaml"), "{e}");
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn schedule_changes_world_every_period() {
    let cfg = GeneratorConfig {
        kind: Kind::Rooms,
        width: [6.0, 9.0],
        height: [5.0, 5.0],
        seed: 10,
        every_episodes: 3,
    };
    let s = WorldSchedule::new(&cfg, 50).unwrap();
    assert_eq!(s.period_steps(), 150);
    assert_eq!((s.world_at(0), s.world_at(149), s.world_at(150)), (0, 0, 1));
    assert_eq!(s.first_step(2), 300);
    let (a, b) = (s.spec(0), s.spec(1));
    assert_eq!((a.seed, b.seed), (10, 11));
    assert!((6.0..=9.0).contains(&a.width) && a.height == 5.0);
    assert_eq!(s.map(1).unwrap(), s.map(1).unwrap());
    assert_ne!(s.map(0).unwrap().walls, s.map(1).unwrap().walls);
    let bad = GeneratorConfig {
        width: [3.0, 9.0],
        ..cfg.clone()
    };
    assert!(WorldSchedule::new(&bad, 50)
        .unwrap_err()
        .contains("map.generator.width"));
    let bad = GeneratorConfig {
        every_episodes: 0,
        ..cfg
    };
    assert!(WorldSchedule::new(&bad, 50)
        .unwrap_err()
        .contains("every_episodes"));
}

#[test]
fn the_sim_moves_every_robot_into_the_next_world() {
    use crate::{Sim, SimConfig};
    use std::sync::{Arc, Mutex};
    let cfg = GeneratorConfig {
        kind: Kind::Clutter,
        width: [6.0, 7.0],
        height: [6.0, 7.0],
        seed: 3,
        every_episodes: 2,
    };
    let sim_cfg = SimConfig {
        episode_steps: 15,
        ..SimConfig::default()
    };
    let schedule = WorldSchedule::new(&cfg, sim_cfg.episode_steps).unwrap();
    let (m0, m1) = (schedule.map(0).unwrap(), schedule.map(1).unwrap());
    let key = crate::sim::standalone_key();
    let agent = agent_core::AgentConfig {
        auth_key: Some(key),
        ..Default::default()
    };
    let mut sim = Sim::new(&m0, &sim_cfg, &agent, 3, 1).unwrap();
    sim.set_worlds(schedule);
    /// (step, robot, x, y, episode_start) of every robot's frame.
    type Seen = Vec<(u64, u16, f32, f32, bool)>;
    let seen: Arc<Mutex<Seen>> = Arc::default();
    let rec = seen.clone();
    sim.set_recorder(Box::new(move |r| {
        let p = r.frame.pose;
        rec.lock()
            .unwrap()
            .push((r.step, r.robot, p.x, p.y, r.frame.episode_start));
    }));
    for _ in 0..30 {
        sim.step::<&[u8]>(&[]);
    }
    assert_eq!((sim.world_changes(), sim.active_world()), (0, Some(0)));
    let episodes: Vec<u32> = sim.world().robots().iter().map(|r| r.episode).collect();
    let out = sim.step::<&[u8]>(&[]);
    assert_eq!((sim.world_changes(), sim.active_world()), (1, Some(1)));
    // Every robot sensed its start of world 1 at step 30, as a new episode.
    let seen = seen.lock().unwrap();
    let at30: Vec<_> = seen.iter().filter(|s| s.0 == 30).collect();
    assert_eq!(at30.len(), 3);
    for (i, s) in at30.iter().enumerate() {
        let home = m1.start_sets[0].poses[i];
        assert!(
            (s.2 - home.x).abs() < 1e-4 && (s.3 - home.y).abs() < 1e-4,
            "{s:?}"
        );
        assert!(s.4, "episode start");
        assert_eq!(sim.world().robots()[i].episode, episodes[i] + 1);
        assert_eq!(sim.world().robots()[i].local_step, 31);
    }
    // The transitions ending at the change are timeouts: none spans two worlds.
    let transitions: Vec<_> = out
        .to_cloud
        .iter()
        .filter_map(|f| match shared::decode(f, sim.run_id(), &key) {
            Ok((_, shared::Message::Transition(t))) => Some(t),
            _ => None,
        })
        .collect();
    assert_eq!(transitions.len(), 3);
    for t in transitions {
        assert_eq!(t.step, 29);
        let done = shared::flags::DONE | shared::flags::TIMEOUT;
        assert_eq!(t.flags & done, done, "{:#x}", t.flags);
    }
}
