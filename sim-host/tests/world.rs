//! The world without agents: determinism, episodes, placement of many robots.
use sim_host::episode::{Attempts, LimitFrom, ResetRule};
use sim_host::geometry::v2;
use sim_host::world::{pattern_action, EventKind, World};
use sim_host::{map, SimConfig};

fn env(name: &str) -> map::Map {
    map::load(
        std::path::Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("../maps")
            .join(name),
    )
    .unwrap()
}

fn run_hash(m: &map::Map, cfg: &SimConfig, n: usize, seed: u64, steps: u64) -> (u64, usize) {
    let mut w = World::new(m, cfg, n, seed).unwrap();
    let mut ev = Vec::new();
    let mut h = 0u64;
    for t in 0..steps {
        let a: Vec<u8> = (0..n)
            .map(|i| pattern_action(t * 7 / 5 + seed, i))
            .collect();
        w.step(&a, &mut ev);
        h = h.rotate_left(5) ^ w.state_hash();
    }
    (h, ev.len())
}

#[test]
fn same_seed_same_trajectory_different_seed_differs() {
    let m = env("env1.toml");
    let cfg = SimConfig {
        lidar: sim_host::lidar::LidarConfig {
            noise_std: 0.01,
            dropout: 0.01,
            ..Default::default()
        },
        ..SimConfig::default()
    };
    let a = run_hash(&m, &cfg, 6, 11, 600);
    let b = run_hash(&m, &cfg, 6, 11, 600);
    let c = run_hash(&m, &cfg, 6, 12, 600);
    assert_eq!(a, b);
    assert_ne!(a.0, c.0);
    assert!(a.1 > 0, "something happened in 600 steps");
}

#[test]
fn first_frames_start_episodes_at_the_start_poses_with_goal_0_0() {
    let m = env("env1.toml");
    let w = World::new(&m, &SimConfig::default(), 2, 1).unwrap();
    let s0 = w.sensed(0);
    assert!(s0.episode_start && !s0.collided && !s0.goal_reached);
    assert_eq!((s0.pose.x, s0.pose.y), (2.0, 1.8));
    assert_eq!(s0.goal, (0.0, 0.0));
    assert_eq!(w.sensed(1).goal, (0.0, 0.0));
    // Robot 0 at (2, 1.8) facing -x: beam 6 (90 deg CCW = -y)... beam 18 (= +y) sees the top wall 0.53 m away.
    assert!((s0.ranges[18] - 0.53).abs() < 1e-4, "{:?}", s0.ranges);
    let w2 = World::new(
        &m,
        &SimConfig {
            start_set: "centre".into(),
            ..SimConfig::default()
        },
        2,
        1,
    )
    .unwrap();
    assert_eq!((w2.sensed(1).pose.x, w2.sensed(1).pose.y), (0.0, -1.5));
}

#[test]
fn timeout_after_episode_steps() {
    let m = env("env1.toml");
    let mut w = World::new(
        &m,
        &SimConfig {
            episode_steps: 40,
            ..SimConfig::default()
        },
        2,
        3,
    )
    .unwrap();
    let mut ev = Vec::new();
    for _ in 0..40 {
        w.step(&[0, 4], &mut ev); // tight circles (radius 0.08 m), no wall near
    }
    let timeouts: Vec<_> = ev.iter().filter(|e| e.kind == EventKind::Timeout).collect();
    assert_eq!(timeouts.len(), 2, "{ev:?}");
    assert!(timeouts.iter().all(|e| e.step == 40));
    assert!(w.sensed(0).episode_start && !w.sensed(0).collided);
    assert_eq!(w.robots()[0].episode, 1);
    assert_eq!(w.robots()[0].ep_steps, 0);
}

#[test]
fn a_goal_restarts_the_limit_only_when_it_counts_from_the_attempt() {
    // A goal radius larger than the arena: every step reaches the current goal.
    let m = env("env1.toml");
    let count = |limit_from| {
        let cfg = SimConfig {
            episode_steps: 40,
            goal_radius: 10.0,
            limit_from,
            ..SimConfig::default()
        };
        let mut w = World::new(&m, &cfg, 2, 3).unwrap();
        let mut ev = Vec::new();
        for _ in 0..40 {
            w.step(&[0, 4], &mut ev);
        }
        let n = |k| ev.iter().filter(|e| e.kind == k).count();
        (
            n(EventKind::Goal),
            n(EventKind::Timeout),
            w.robots()[0].episode,
        )
    };
    let (goals_e, timeouts_e, episode_e) = count(LimitFrom::Episode);
    let (goals_a, timeouts_a, episode_a) = count(LimitFrom::Attempt);
    assert_eq!(goals_e, 80);
    assert_eq!(goals_a, 80);
    // Paper training: the episode ends after 40 steps although both robots kept scoring.
    assert_eq!((timeouts_e, episode_e), (2, 1));
    // Test protocol: no attempt lasted 40 steps, so nothing timed out and no one was reset.
    assert_eq!((timeouts_a, episode_a), (0, 0));
    // The spelling of configs and of `eval --limit-from`.
    for l in [LimitFrom::Episode, LimitFrom::Attempt] {
        assert_eq!(l.name().parse::<LimitFrom>(), Ok(l));
    }
    let e = "goal".parse::<LimitFrom>().unwrap_err();
    assert!(e.contains("attempt") && e.contains("episode"), "{e}");
}

#[test]
fn wall_collision_is_geometric_and_resets_at_once() {
    let m = env("env1.toml");
    let mut ev = Vec::new();
    let mut w = World::new(&m, &SimConfig::default(), 2, 3).unwrap();
    // Robot 0 starts at (2, 1.8) facing -x; 4 steps of action 4 (-1.5 rad/s) turn it
    // to yaw pi - 1.5 (facing +y), then it drives straight at the top wall (y = 2.33).
    for _ in 0..4 {
        w.step(&[4, 2], &mut ev);
    }
    let y0 = w.sensed(0).pose.y;
    let mut steps = 0;
    while !w.sensed(0).collided && steps < 100 {
        w.step(&[2, 0], &mut ev);
        steps += 1;
    }
    let s = w.sensed(0);
    assert!(
        s.collided && s.episode_start,
        "collision frame starts the next episode"
    );
    assert_eq!((s.pose.x, s.pose.y), (2.0, 1.8), "reset to the start");
    assert_eq!(s.goal, (0.0, 0.0), "goal kept over the reset");
    assert!(ev
        .iter()
        .any(|e| e.robot == 0 && e.kind == EventKind::Collision));
    // Collision when the centre is 0.18 m from the wall face.
    let per_step = 0.15 * 0.25 * (std::f32::consts::PI - 1.5).sin();
    let expected = ((2.33 - 0.18 - y0) / per_step).ceil() as i64;
    assert!(
        (steps as i64 - expected).abs() <= 1,
        "steps {steps} expected {expected}"
    );
    w.step(&[2, 0], &mut ev);
    assert!(
        !w.sensed(0).collided && !w.sensed(0).episode_start,
        "flags last one frame"
    );
}

#[test]
fn many_robots_are_placed_without_overlap_in_reachable_space() {
    let m = env("env2.toml");
    let cfg = SimConfig::default();
    let w = World::new(&m, &cfg, 40, 5).unwrap();
    let r = w.robots();
    assert_eq!((r[0].pose.x, r[0].pose.y), (-1.0, 2.0));
    for i in 0..r.len() {
        let p = v2(r[i].pose.x, r[i].pose.y);
        assert!(!m.is_solid(p));
        assert!(m.clearance(p) >= cfg.spawn_clearance - 0.08, "{p:?}");
        for q in &r[..i] {
            assert!(p.dist(v2(q.pose.x, q.pose.y)) >= cfg.spawn_separation - 1e-4);
        }
        assert_eq!(r[i].region, r[0].region, "inside the boundary polygon");
    }
}

#[test]
fn tiled_map_keeps_goals_in_the_robots_own_tile() {
    let m = env("env1.toml").tiled(3);
    let mut w = World::new(&m, &SimConfig::default(), 18, 2).unwrap();
    let tile = |x: f32, y: f32| {
        (
            ((x + 2.57) / 5.0).floor() as i32,
            ((y + 2.52) / 5.0).floor() as i32,
        )
    };
    let mut ev = Vec::new();
    for t in 0..300 {
        let a: Vec<u8> = (0..18).map(|i| pattern_action(t, i)).collect();
        w.step(&a, &mut ev);
        for r in w.robots() {
            assert_eq!(tile(r.pose.x, r.pose.y), tile(r.goal.x, r.goal.y));
            assert_eq!(tile(r.pose.x, r.pose.y), tile(r.home.x, r.home.y));
        }
    }
}

#[test]
fn team_reset_resets_everyone() {
    let m = env("env1.toml");
    let mut w = World::new(
        &m,
        &SimConfig {
            reset: ResetRule::Team,
            ..SimConfig::default()
        },
        2,
        3,
    )
    .unwrap();
    let mut ev = Vec::new();
    for _ in 0..4 {
        w.step(&[4, 0], &mut ev);
    }
    for _ in 0..100 {
        w.step(&[2, 1], &mut ev);
        if w.sensed(0).collided {
            assert!(w.sensed(1).episode_start && !w.sensed(1).collided);
            assert_eq!(w.robots()[1].episode, 1);
            return;
        }
    }
    panic!("robot 0 never hit the wall: {ev:?}");
}

#[test]
fn bare_ros_map_samples_starts_and_goals() {
    let dir = std::env::temp_dir().join(format!("simhost-bare-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    // 40 x 30 cells of 0.1 m: black border, white inside.
    let (wd, ht) = (40, 30);
    let mut pgm = format!("P5 {wd} {ht} 255\n").into_bytes();
    for j in 0..ht {
        for i in 0..wd {
            pgm.push(if i == 0 || j == 0 || i == wd - 1 || j == ht - 1 {
                0
            } else {
                254
            });
        }
    }
    std::fs::write(dir.join("room.pgm"), pgm).unwrap();
    std::fs::write(
        dir.join("room.yaml"),
        "image: room.pgm\nresolution: 0.1\norigin: [0.0, 0.0, 0.0]\nnegate: 0\noccupied_thresh: 0.65\nfree_thresh: 0.196\n",
    )
    .unwrap();
    let m = map::load(dir.join("room.yaml")).unwrap();
    let mut w = World::new(&m, &SimConfig::default(), 3, 1).unwrap();
    let mut ev = Vec::new();
    for t in 0..50 {
        w.step(&[pattern_action(t, 0), 1, 3], &mut ev);
    }
    for r in w.robots() {
        assert!(
            r.goal.x > 0.3 && r.goal.x < 3.7 && r.goal.y > 0.3 && r.goal.y < 2.7,
            "{:?}",
            r.goal
        );
        assert!(r.home.x > 0.3 && r.home.x < 3.7);
    }
    std::fs::remove_dir_all(&dir).ok();
}

#[test]
fn lidar_equals_brute_force_ray_casting_on_both_maps_and_tiles() {
    use sim_host::geometry::{ray_circle, ray_segment, Vec2};
    for (m, n) in [
        (env("env1.toml"), 2),
        (env("env2.toml"), 12),
        (env("env1.toml").tiled(3), 30),
    ] {
        let mut w = World::new(&m, &SimConfig::default(), n, 9).unwrap();
        let mut ev = Vec::new();
        for t in 0..120 {
            let a: Vec<u8> = (0..n).map(|i| pattern_action(t, i)).collect();
            w.step(&a, &mut ev);
            let robots = w.robots();
            for (i, r) in robots.iter().enumerate() {
                let o = v2(r.pose.x, r.pose.y);
                for k in 0..24 {
                    let d = Vec2::from_angle(r.pose.yaw + k as f32 * std::f32::consts::TAU / 24.0);
                    let mut best = 3.5f32;
                    for s in &m.walls {
                        if let Some(t) = ray_segment(o, d, s) {
                            best = best.min(t);
                        }
                    }
                    for (j, q) in robots.iter().enumerate() {
                        if j != i {
                            if let Some(t) = ray_circle(o, d, v2(q.pose.x, q.pose.y), 0.105) {
                                best = best.min(t);
                            }
                        }
                    }
                    assert!(
                        (r.ranges[k] - best).abs() < 2e-4,
                        "{} robot {i} beam {k}: {} vs {best}",
                        m.name,
                        r.ranges[k]
                    );
                }
            }
        }
    }
}

#[test]
fn candidate_lists_stay_short_on_tiled_maps() {
    use sim_host::ray_candidates::{RayCandidates, CAND_CELL};
    let one = env("env1.toml");
    let nine = one.tiled(3);
    let a = RayCandidates::new(&one.walls, one.bounds, 3.5, CAND_CELL);
    let b = RayCandidates::new(&nine.walls, nine.bounds, 3.5, CAND_CELL);
    eprintln!(
        "mean candidate list: env1 {} env1x3 {}",
        a.mean_len(),
        b.mean_len()
    );
    assert!(
        b.mean_len() <= 1.6 * a.mean_len(),
        "{} vs {}",
        b.mean_len(),
        a.mean_len()
    );
}

#[test]
fn two_robots_driving_head_on_collide_with_each_other_in_the_same_step() {
    let m = env("env1.toml");
    let cfg = SimConfig {
        start_set: "centre".into(),
        ..SimConfig::default()
    };
    let mut w = World::new(&m, &cfg, 2, 1).unwrap();
    let mut ev = Vec::new();
    // (0, 1.5) and (0, -1.5), yaw 0: turn to face each other (4 x 0.375 rad), then drive straight.
    for _ in 0..4 {
        w.step(&[4, 0], &mut ev);
    }
    let mut seen_each_other = false;
    for _ in 0..60 {
        w.step(&[2, 2], &mut ev);
        if ev.iter().any(|e| e.kind == EventKind::Collision) {
            break;
        }
        let (a, b) = (&w.robots()[0], &w.robots()[1]);
        let d = v2(a.pose.x, a.pose.y).dist(v2(b.pose.x, b.pose.y));
        // Robot 0 faces about -y: its beam 0 sees robot 1's body once nothing else is nearer.
        if (a.ranges[0] - (d - 0.105)).abs() < 0.02 {
            seen_each_other = true;
        }
    }
    let hits: Vec<_> = ev
        .iter()
        .filter(|e| e.kind == EventKind::Collision)
        .collect();
    assert_eq!(hits.len(), 2, "{ev:?}");
    assert_eq!(hits[0].step, hits[1].step);
    assert!(seen_each_other, "the lidar saw the other robot coming");
    assert!(
        ev.iter().any(|e| e.kind == EventKind::Goal),
        "both passed through the goal (0, 0) radius first"
    );
}

/// A 20 m U-shaped corridor: two 1 m wide lanes joined at the far end; the start and the goal are
/// 1.2 m apart across the middle wall, about 39 m apart along the free path.
const U_TURN: &str = r#"
name = "u_turn"
[[rect]]
center = [10.0, -0.05]
size = [20.2, 0.1]
[[rect]]
center = [10.0, 2.25]
size = [20.2, 0.1]
[[rect]]
center = [-0.05, 1.1]
size = [0.1, 2.4]
[[rect]]
center = [20.05, 1.1]
size = [0.1, 2.4]
[[rect]]
center = [9.5, 1.1]
size = [19.0, 0.2]
[[start_set]]
name = "lane"
poses = [[0.55, 0.55, 0.0]]
[goals]
list = [[0.55, 1.75], [8.55, 0.55]]
first = [0.55, 1.75]
"#;

#[test]
fn path_attempt_limit_scales_with_the_detour_and_times_out_there() {
    use sim_host::episode::AttemptLimit;
    let m = map::toml_format::parse(std::path::Path::new("u_turn.toml"), U_TURN).unwrap();
    let cfg = SimConfig {
        limit_from: LimitFrom::Attempt,
        attempt_limit: AttemptLimit::Path,
        ..SimConfig::default()
    };
    let w = World::new(&m, &cfg, 1, 3).unwrap();
    let limit = w.robots()[0].limit;
    // ~39 m of path: 500 x 39 / 18.75 = ~1040 steps.
    assert!((1000..1100).contains(&limit), "{limit}");
    // The paper's rule, and `path` on training's episodes: 500.
    for c in [
        SimConfig {
            attempt_limit: AttemptLimit::Fixed,
            ..cfg.clone()
        },
        SimConfig {
            limit_from: LimitFrom::Episode,
            ..cfg.clone()
        },
    ] {
        assert_eq!(World::new(&m, &c, 1, 3).unwrap().robots()[0].limit, 500);
    }
    // Turning on the spot never reaches the goal: the timeout comes at the scaled limit.
    let mut w = World::new(&m, &cfg, 1, 3).unwrap();
    let mut ev = Vec::new();
    for _ in 0..limit {
        w.step(&[0], &mut ev);
    }
    assert_eq!(ev.len(), 1, "{ev:?}");
    assert_eq!((ev[0].kind, ev[0].step), (EventKind::Timeout, limit as u64));
}

#[test]
fn path_attempt_limit_keeps_500_steps_on_a_short_straight_path() {
    use sim_host::episode::AttemptLimit;
    // Goal (8.55, 0.55) straight down the lower lane, 8 m away.
    let text = U_TURN.replace("first = [0.55, 1.75]", "first = [8.55, 0.55]");
    let m = map::toml_format::parse(std::path::Path::new("u_turn.toml"), &text).unwrap();
    let cfg = SimConfig {
        limit_from: LimitFrom::Attempt,
        attempt_limit: AttemptLimit::Path,
        ..SimConfig::default()
    };
    assert_eq!(World::new(&m, &cfg, 1, 3).unwrap().robots()[0].limit, 500);
    // With a slack of 2 the 8 m path counts as 16 m: still within 18.75 m, still 500; 3 makes it
    // 24 m: ceil(500 x 24 / 18.75) = 640 steps, give or take the grid's path.
    let slack = |s: f32| {
        let c = SimConfig {
            attempt_slack: s,
            ..cfg.clone()
        };
        World::new(&m, &c, 1, 3).unwrap().robots()[0].limit
    };
    assert_eq!(slack(2.0), 500);
    assert!((600..700).contains(&slack(3.0)), "{}", slack(3.0));
}

#[test]
fn continuous_commands_are_held_to_the_bodys_limits() {
    // Robot 0 of env1 at (2, 1.8) facing -x; one step per command from the start pose.
    let m = env("env1.toml");
    let after = |cmd: (f32, f32)| {
        let mut w = World::new(&m, &SimConfig::default(), 2, 1).unwrap();
        w.step_velocities(|i| [cmd, (0.0, 0.0)].get(i).copied(), &mut Vec::new());
        let p = w.sensed(0).pose;
        (p.x, p.y, p.yaw)
    };
    let actions = |a: u8| {
        let mut w = World::new(&m, &SimConfig::default(), 2, 1).unwrap();
        w.step(&[a, 2], &mut Vec::new());
        let p = w.sensed(0).pose;
        (p.x, p.y, p.yaw)
    };
    // Within the limits a command is a Table I action's arc when it equals one.
    assert_eq!(after((0.12, 1.5)), actions(0));
    // Faster than 0.15 m/s or sharper than 1.5 rad/s: the limits; backwards: standing still.
    assert_eq!(after((1.0, 9.0)), after((0.15, 1.5)));
    assert_eq!(after((-0.1, 0.0)), (2.0, 1.8, after((0.0, 0.0)).2));
    // Not a number: straight on, as an unknown action.
    assert_eq!(after((f32::NAN, 0.0)), actions(2));
    assert_eq!(after((0.1, f32::INFINITY)), actions(2));
}

/// A 6 x 2 m room: robot 0 starts within its goal radius, robot 1 faces it from 2 m.
const HATCH: &str = r#"
name = "hatch"
[[segment]]
from = [0.0, 0.0]
to = [6.0, 0.0]
[[segment]]
from = [6.0, 0.0]
to = [6.0, 2.0]
[[segment]]
from = [6.0, 2.0]
to = [0.0, 2.0]
[[segment]]
from = [0.0, 2.0]
to = [0.0, 0.0]
[[start_set]]
name = "two"
poses = [[1.0, 1.0, 0.0], [3.0, 1.0, 3.14159265]]
goals = [[1.2, 1.0], [5.0, 1.0]]
"#;

#[test]
fn with_one_attempt_a_robot_leaves_the_world_when_its_attempt_ends() {
    let m = map::toml_format::parse(std::path::Path::new("hatch.toml"), HATCH).unwrap();
    let cfg = SimConfig {
        attempts: Attempts::Once,
        limit_from: LimitFrom::Attempt,
        episode_steps: 30,
        ..SimConfig::default()
    };
    let mut w = World::new(&m, &cfg, 2, 1).unwrap();
    // Robot 1's forward beam ends on robot 0's body (2 m minus its 0.105 m radius).
    assert!(
        (w.robots()[1].ranges[0] - 1.895).abs() < 0.02,
        "{}",
        w.robots()[1].ranges[0]
    );
    let mut ev = Vec::new();
    // Robot 0 turns on the spot (action 0 turns), robot 1 turns its back to the wall behind it.
    w.step(&[0, 0], &mut ev);
    assert_eq!(ev.len(), 1, "{ev:?}");
    assert_eq!((ev[0].robot, ev[0].kind), (0, EventKind::Goal));
    let gone = w.robots()[0].pose;
    assert!(w.robots()[0].left && !w.robots()[1].left);
    assert!(gone.x > 6.0 + cfg.lidar.range + cfg.radio.range, "{gone:?}");
    // Robot 1 no longer sees it: its beams end on the walls, none short of them.
    let (x, y, yaw) = (
        w.robots()[1].pose.x,
        w.robots()[1].pose.y,
        w.robots()[1].pose.yaw,
    );
    assert!(
        w.robots()[1].ranges[0] > 1.9,
        "robot 1 at ({x}, {y}, {yaw}) still sees something at {}",
        w.robots()[1].ranges[0]
    );
    // Robot 1 keeps turning on the spot: its attempt runs out after 30 steps and it leaves too,
    // with no reset, no further attempt of either and no event after that.
    for _ in 0..100 {
        w.step(&[0, 0], &mut ev);
    }
    let kinds: Vec<_> = ev.iter().map(|e| (e.robot, e.kind, e.step)).collect();
    assert_eq!(
        kinds,
        [(0, EventKind::Goal, 1), (1, EventKind::Timeout, 30)],
        "{ev:?}"
    );
    assert!(w.all_left());
    assert_eq!(w.robots()[0].pose, gone, "a robot that left stands still");
    assert_eq!(w.robots()[1].episode, 0, "no reset");
    // The two parking spots are out of each other's lidar and radio range.
    let (a, b) = (&w.robots()[0].pose, &w.robots()[1].pose);
    assert!(v2(a.x, a.y).dist(v2(b.x, b.y)) > cfg.lidar.range + cfg.radio.range);
    assert!(w.robots()[1].ranges.iter().all(|&r| r == cfg.lidar.range));
}
