//! The safety shield (`agent_core::shield`) against the sim, over 100,000 random scenes.
//!
//! Maps: pockets 1.0-1.6 m wide, corners, and clutters of rotated boxes; every wall a solid
//! 0.1-0.2 m thick (as every map the TOML format builds). Robot 0 stands next to a wall, in a
//! pocket or a corner, with 0-3 neighbours 0.32-1.0 m away closing in at random headings, each
//! holding a random action; their forecasts are the ones they sent one control period ago (the
//! radio delivers a step later). The sensor frame is sim-host's lidar at the robot's pose (walls
//! and the neighbours' bodies); the shield gets a random chosen action. Checked for every scene:
//! - *sound*: when some action's predicted arc is clear (`Assessment::arc_clear`), the action the
//!   shield picks does not collide in the sim's next step (`collision::collides` after every
//!   body moved, as `World::step`);
//! - *complete*: an action whose arc truly keeps the limit (plus 0.02 m for the neighbours'
//!   straight-line extrapolation) against the real walls and bodies is seen as arc-clear.
//!
//! Fixed seed: the same scenes every run.

use agent_core::pose_prediction::predict;
use agent_core::shield::{Scene, Shield};
use agent_core::{AgentConfig, ShieldConfig};
use shared::actions::N_EXECUTED;
use shared::{Pose2, PoseForecast, N_ACTIONS, N_BEAMS};
use sim_host::body::{action_velocity, integrate, Pose, CONTROL_PERIOD, ROBOT_RADIUS};
use sim_host::collision::collides;
use sim_host::geometry::{v2, Vec2};
use sim_host::lidar::{beam_offsets, scan, LidarConfig, StaticScene};
use sim_host::map::{toml_format, Map};
use sim_host::ray_candidates::{Prepared, RayCandidates, CAND_CELL};
use sim_host::rng::Rng;
use sim_host::spatial_index::{RobotIndex, ROBOT_CELL};
use sim_host::wall_index::{WallIndex, WALL_CELL};
use std::f32::consts::PI;

/// Scenes checked (about 100 per map).
const SCENES: usize = 100_000;
const SCENES_PER_MAP: usize = 100;
/// The sim's collision distance (docs/paper-facts.md#episodes: 0.18 m; `SimConfig::collision_distance`).
const COLLISION: f32 = 0.18;
/// Slack of the completeness check for the neighbours' straight-line extrapolation (m).
const SLACK: f32 = 0.02;
/// The step of the scenes (any; forecasts are heard in it).
const NOW: u32 = 10;

/// A random map as TOML text, and the region where robot 0 is placed.
fn random_map(rng: &mut Rng, kind: usize) -> (String, (Vec2, Vec2)) {
    let t = rng.range_f32(0.1, 0.2);
    let mut s = format!("name = \"random\"\nwall_thickness = {t}\n");
    let seg = |s: &mut String, a: (f32, f32), b: (f32, f32)| {
        s.push_str(&format!(
            "[[segment]]\nfrom = [{}, {}]\nto = [{}, {}]\n",
            a.0, a.1, b.0, b.1
        ));
    };
    let rect = |s: &mut String, c: (f32, f32), size: (f32, f32), yaw: f32| {
        s.push_str(&format!(
            "[[rect]]\ncenter = [{}, {}]\nsize = [{}, {}]\nyaw = {yaw}\n",
            c.0, c.1, size.0, size.1
        ));
    };
    match kind {
        // A pocket `w` wide (free width) and `l` deep, open at x = 0.
        0 => {
            let w = rng.range_f32(1.0, 1.6);
            let l = rng.range_f32(1.2, 2.5);
            let y = w / 2.0 + t / 2.0;
            let x = l + t / 2.0;
            seg(&mut s, (0.0, -y), (x, -y));
            seg(&mut s, (0.0, y), (x, y));
            seg(&mut s, (x, -y), (x, y));
            (s, (v2(0.2, -w / 2.0), v2(l, w / 2.0)))
        }
        // A corner (two walls meeting), maybe a box near it.
        1 => {
            let a = rng.range_f32(1.0, 3.0);
            let b = rng.range_f32(1.0, 3.0);
            seg(&mut s, (0.0, 0.0), (a, 0.0));
            seg(&mut s, (0.0, 0.0), (0.0, b));
            if rng.f32() < 0.5 {
                rect(
                    &mut s,
                    (rng.range_f32(0.5, 1.5), rng.range_f32(0.5, 1.5)),
                    (rng.range_f32(0.1, 0.6), rng.range_f32(0.1, 0.6)),
                    rng.range_f32(-3.2, 3.2),
                );
            }
            (s, (v2(0.0, 0.0), v2(1.2, 1.2)))
        }
        // Boxes of random size and orientation.
        _ => {
            for _ in 0..4 + rng.below(5) {
                rect(
                    &mut s,
                    (rng.range_f32(-1.5, 1.5), rng.range_f32(-1.5, 1.5)),
                    (rng.range_f32(0.1, 0.9), rng.range_f32(0.1, 0.5)),
                    rng.range_f32(-3.2, 3.2),
                );
            }
            (s, (v2(-1.5, -1.5), v2(1.5, 1.5)))
        }
    }
}

/// A free place within `region` whose wall clearance lies in `clear` (`None` after many tries).
fn place(rng: &mut Rng, map: &Map, region: (Vec2, Vec2), clear: (f32, f32)) -> Option<Vec2> {
    for _ in 0..200 {
        let p = v2(
            rng.range_f32(region.0.x, region.1.x),
            rng.range_f32(region.0.y, region.1.y),
        );
        let c = map.clearance(p);
        if c >= clear.0 && c <= clear.1 && !map.is_solid(p) {
            return Some(p);
        }
    }
    None
}

struct Neighbour {
    now: Pose,
    action: u8,
}

#[derive(Default, Debug)]
struct Tally {
    scenes: usize,
    with_clear_action: usize,
    changed: usize,
    chosen_unsafe_would_collide: usize,
    without_clear_action: usize,
    without_clear_action_collided: usize,
}

#[test]
fn the_shield_never_drives_into_what_it_can_see() {
    let cfg = AgentConfig {
        shield: ShieldConfig {
            on: true,
            ..ShieldConfig::DEFAULT
        },
        ..AgentConfig::default()
    };
    let shield = Shield::of(&cfg).expect("shield on");
    let lim = shield.limit_m;
    let offsets = beam_offsets();
    let lidar_cfg = LidarConfig::default();
    let mut prep = Box::<Prepared>::default();
    let mut rng = Rng::new(0x005A_1E1D);
    let mut noise = Rng::new(1);
    let mut tally = Tally::default();
    let mut m = 0usize;
    while tally.scenes < SCENES {
        m += 1;
        let (text, region) = random_map(&mut rng, m % 3);
        let map = toml_format::parse(std::path::Path::new("random.toml"), &text)
            .unwrap_or_else(|e| panic!("map {m}: {e}\n{text}"));
        let pad = v2(4.0, 4.0);
        let bounds = (map.bounds.0 - pad, map.bounds.1 + pad);
        let scene = StaticScene {
            walls: WallIndex::new(&map.walls, bounds, WALL_CELL),
            candidates: RayCandidates::new(&map.walls, bounds, lidar_cfg.range, CAND_CELL),
        };
        let mut index = RobotIndex::new(bounds, ROBOT_CELL);
        let mut placed = 0;
        let mut tries = 0;
        while placed < SCENES_PER_MAP && tries < 20 * SCENES_PER_MAP {
            tries += 1;
            // Next to a wall (0.19-0.6 m) most of the time, anywhere free otherwise.
            let near = if rng.f32() < 0.8 { 0.6 } else { 10.0 };
            let Some(p) = place(&mut rng, &map, region, (COLLISION + 0.01, near)) else {
                continue;
            };
            let me = Pose::new(p.x, p.y, rng.range_f32(-PI, PI));
            // Neighbours closing in.
            let k = [0, 0, 0, 0, 1, 1, 1, 2, 2, 3][rng.below(10)];
            let mut nbs: Vec<Neighbour> = Vec::new();
            for _ in 0..k {
                let bearing = rng.range_f32(-PI, PI);
                let d = rng.range_f32(0.32, 1.0);
                let q = v2(p.x + d * bearing.cos(), p.y + d * bearing.sin());
                let c = map.clearance(q);
                let apart = nbs.iter().all(|n| v2(n.now.x, n.now.y).dist(q) > 0.3);
                if c < COLLISION + 0.01 || map.is_solid(q) || !apart {
                    continue;
                }
                let toward = bearing + PI;
                let yaw = if rng.f32() < 0.5 {
                    toward + rng.range_f32(-0.8, 0.8)
                } else {
                    rng.range_f32(-PI, PI)
                };
                nbs.push(Neighbour {
                    now: Pose::new(q.x, q.y, yaw),
                    action: rng.below(N_ACTIONS) as u8,
                });
            }
            placed += 1;
            tally.scenes += 1;

            // The frame: sim-host's lidar at the robot's pose, the neighbours' bodies included.
            index.rebuild(std::iter::once(p).chain(nbs.iter().map(|n| v2(n.now.x, n.now.y))));
            let mut ranges = [0f32; N_BEAMS];
            scan(
                me,
                0,
                &scene,
                &mut prep,
                &index,
                &offsets,
                &lidar_cfg,
                &mut noise,
                &mut ranges,
            );
            // Their forecasts, sent one control period ago and heard now.
            let mut table = agent_core::neighbours::Neighbours::new();
            for (i, n) in nbs.iter().enumerate() {
                let (v, w) = action_velocity(n.action);
                let prev = integrate(n.now, v, w, -CONTROL_PERIOD).to_shared();
                let pred = predict(prev, n.action, n.action, cfg.collision.t_a);
                table.hear(
                    &PoseForecast {
                        robot: i as u16 + 1,
                        step: NOW - 1,
                        x: prev.x,
                        y: prev.y,
                        pred_x: pred.x,
                        pred_y: pred.y,
                        priority: true,
                    },
                    0,
                    NOW,
                    (0.0, 0.0),
                );
            }
            let pose: Pose2 = me.to_shared();
            let sc = Scene::new(pose, &ranges, cfg.world.max_range, &table, NOW);
            // Table I and the shield's two rotations in place.
            let marks: Vec<_> = (0..N_EXECUTED as u8)
                .map(|a| shield.assess(&sc, a))
                .collect();
            let intended = rng.below(N_ACTIONS) as u8;
            let chosen = shield.choose(&sc, intended, 2);
            assert!((chosen as usize) < N_EXECUTED);

            // The sim's next step: every body executes its action, then the collision test.
            let after = |t: f32, a: u8, from: Pose| {
                let (v, w) = action_velocity(a);
                let q = integrate(from, v, w, t);
                v2(q.x, q.y)
            };
            let next: Vec<Vec2> = nbs
                .iter()
                .map(|n| after(CONTROL_PERIOD, n.action, n.now))
                .collect();
            let collides_with = |a: u8, index: &mut RobotIndex| {
                let q = after(CONTROL_PERIOD, a, me);
                index.rebuild(std::iter::once(q).chain(next.iter().copied()));
                collides(q, 0, COLLISION, &scene.walls, index)
            };
            let hit = collides_with(chosen, &mut index);

            // Completeness: the true clearance of each action's arc (walls, the bodies where the
            // lidar saw them and where they will be) against the shield's view.
            for a in 0..N_ACTIONS as u8 {
                let mut truth = f32::INFINITY;
                for t in [0.5 * CONTROL_PERIOD, CONTROL_PERIOD] {
                    let q = after(t, a, me);
                    truth = truth.min(scene.walls.nearest_within2(q, 1.0).sqrt());
                    for n in &nbs {
                        for b in [v2(n.now.x, n.now.y), after(t, n.action, n.now)] {
                            truth = truth.min(q.dist(b) - ROBOT_RADIUS);
                        }
                    }
                }
                if truth >= lim + SLACK {
                    assert!(
                        marks[a as usize].arc_clear(lim),
                        "map {m} scene {placed}: action {a} truly keeps {truth} m but the shield \
                         sees {:?}\n{text}\npose {me:?} ranges {ranges:?}",
                        marks[a as usize]
                    );
                }
            }

            if chosen != intended {
                tally.changed += 1;
                if collides_with(intended, &mut index) {
                    tally.chosen_unsafe_would_collide += 1;
                }
            }
            if marks.iter().any(|s| s.arc_clear(lim)) {
                tally.with_clear_action += 1;
                assert!(
                    marks[chosen as usize].arc_clear(lim),
                    "map {m}: chose {chosen} although an arc-clear action exists: {marks:?}"
                );
                assert!(
                    !hit,
                    "map {m} scene {placed}: the shield chose {chosen} (intended {intended}, {:?}) \
                     and the sim reports a collision\n{text}\npose {me:?}\nranges {ranges:?}",
                    marks[chosen as usize]
                );
            } else {
                tally.without_clear_action += 1;
                tally.without_clear_action_collided += hit as usize;
            }
        }
    }
    println!(
        "{} scenes: {} with an arc-clear action (0 collisions), {} actions changed by the shield \
         (of those, {} intended actions would have collided in the next step); {} scenes without an \
         arc-clear action, {} of them collided",
        tally.scenes,
        tally.with_clear_action,
        tally.changed,
        tally.chosen_unsafe_would_collide,
        tally.without_clear_action,
        tally.without_clear_action_collided
    );
    // The scenes must test something: many changed actions, many that would have collided.
    assert!(tally.changed >= 10_000, "{tally:?}");
    assert!(tally.chosen_unsafe_would_collide >= 1_000, "{tally:?}");
}
