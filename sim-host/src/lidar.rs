//! The 2D lidar: 24 beams over 360 degrees (beam k at k * 15 degrees CCW from
//! the heading), range 3.5 m (docs/paper-facts.md#lidar; TurtleBot3 LDS), hitting walls
//! and other robots' bodies (circles of radius 0.105 m). Optional Gaussian
//! range noise and beam dropout, drawn from the robot's own RNG stream.

use crate::body::{Pose, ROBOT_RADIUS};
use crate::geometry::v2;
use crate::ray_candidates::{Prepared, RayCandidates};
use crate::rng::Rng;
use crate::spatial_index::RobotIndex;
use crate::wall_index::WallIndex;
use serde::{Deserialize, Serialize};
use shared::N_BEAMS;

/// Lidar settings (`[sim.lidar]`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct LidarConfig {
    /// Maximum range (m); a beam that hits nothing reads this (docs/paper-facts.md#lidar: 3.5 m).
    pub range: f32,
    /// Standard deviation of Gaussian noise added to beams that hit something (m).
    /// 0 = exact (the default: the paper's Gazebo lidar is noise-free in the code).
    pub noise_std: f32,
    /// Probability that a beam returns nothing (reads `range`).
    pub dropout: f32,
}

impl Default for LidarConfig {
    fn default() -> Self {
        LidarConfig {
            range: 3.5,
            noise_std: 0.0,
            dropout: 0.0,
        }
    }
}

/// Unit directions of the 24 beams relative to the heading (cos, sin).
pub fn beam_offsets() -> [(f32, f32); N_BEAMS] {
    let mut o = [(1.0, 0.0); N_BEAMS];
    for (k, b) in o.iter_mut().enumerate() {
        let a = (k as f64) * std::f64::consts::TAU / N_BEAMS as f64;
        *b = (a.cos() as f32, a.sin() as f32);
    }
    o
}

/// The static part of the lidar: walls as a grid and as per-cell candidate lists.
pub struct StaticScene {
    pub walls: WallIndex,
    pub candidates: RayCandidates,
}

/// Casts all beams of robot `me` at `pose`. `robots` holds every robot's
/// current position (including `me`, which is skipped). `prep` is scratch.
#[allow(clippy::too_many_arguments)]
pub fn scan(
    pose: Pose,
    me: usize,
    scene: &StaticScene,
    prep: &mut Prepared,
    robots: &RobotIndex,
    offsets: &[(f32, f32); N_BEAMS],
    cfg: &LidarConfig,
    rng: &mut Rng,
    out: &mut [f32; N_BEAMS],
) {
    let o = v2(pose.x, pose.y);
    let max = cfg.range;
    let (s, c) = pose.yaw.sin_cos();
    let mut dx = [0.0f32; N_BEAMS];
    let mut dy = [0.0f32; N_BEAMS];
    for (k, &(bc, bs)) in offsets.iter().enumerate() {
        dx[k] = c * bc - s * bs;
        dy[k] = s * bc + c * bs;
    }
    // Walls: the cell's candidate list when it has one, else the grid walk.
    match scene.candidates.at(o) {
        Some(cand) => {
            prep.load(&cand, o);
            for k in 0..N_BEAMS {
                out[k] = prep.cast(v2(dx[k], dy[k]), max);
            }
        }
        None => {
            for k in 0..N_BEAMS {
                out[k] = scene.walls.cast(o, v2(dx[k], dy[k]), max);
            }
        }
    }
    // Other bodies: each neighbour against all beams at once (branch-free, so
    // the compiler vectorises it over the beams).
    let r2 = ROBOT_RADIUS * ROBOT_RADIUS;
    robots.for_each_within(o, max + ROBOT_RADIUS, |j, q| {
        if j == me {
            return;
        }
        let (ox, oy) = (o.x - q.x, o.y - q.y);
        let cc = ox * ox + oy * oy - r2;
        for k in 0..N_BEAMS {
            let b = ox * dx[k] + oy * dy[k];
            let disc = b * b - cc;
            let t = -b - disc.max(0.0).sqrt();
            // b < 0: the body is ahead; cc <= 0 would mean overlap (reads 0).
            let t = if cc <= 0.0 { 0.0 } else { t };
            let hit = (b < 0.0 && disc >= 0.0) || cc <= 0.0;
            out[k] = if hit && t < out[k] { t } else { out[k] };
        }
    });
    if cfg.noise_std > 0.0 || cfg.dropout > 0.0 {
        for r in out.iter_mut() {
            if cfg.dropout > 0.0 && rng.f32() < cfg.dropout {
                *r = max;
            } else if cfg.noise_std > 0.0 && *r < max {
                *r = (*r + cfg.noise_std * rng.normal()).clamp(0.0, max);
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Segment;

    fn square_room() -> StaticScene {
        // Inner faces of a room, free side (inside) on the right: clockwise.
        let c = [v2(-2.0, -2.0), v2(-2.0, 2.0), v2(2.0, 2.0), v2(2.0, -2.0)];
        let walls: Vec<Segment> = (0..4).map(|i| Segment::new(c[i], c[(i + 1) % 4])).collect();
        let b = (v2(-2.0, -2.0), v2(2.0, 2.0));
        StaticScene {
            walls: WallIndex::new(&walls, b, 0.25),
            candidates: RayCandidates::new(&walls, b, 3.5, 0.5),
        }
    }

    #[test]
    fn beams_read_walls_and_other_robots() {
        let walls = square_room();
        let mut robots = RobotIndex::new((v2(-2.0, -2.0), v2(2.0, 2.0)), 2.0);
        robots.rebuild([v2(0.0, 0.0), v2(1.0, 0.0)].into_iter());
        let mut out = [0.0; N_BEAMS];
        let cfg = LidarConfig::default();
        let pose = Pose::new(0.0, 0.0, std::f32::consts::FRAC_PI_2);
        scan(
            pose,
            0,
            &walls,
            &mut Prepared::default(),
            &robots,
            &beam_offsets(),
            &cfg,
            &mut Rng::new(0),
            &mut out,
        );
        // Heading +y: beam 0 hits the top wall at 2 m; beam 18 (270 deg CCW = -x... ) etc.
        assert!((out[0] - 2.0).abs() < 1e-5, "{:?}", out);
        assert!((out[6] - 2.0).abs() < 1e-5); // 90 deg CCW from +y is -x
                                              // 270 deg CCW from +y is +x: the other robot at 1 m, surface at 0.895 m.
        assert!((out[18] - (1.0 - ROBOT_RADIUS)).abs() < 1e-5, "{}", out[18]);
        // Beam 3 (45 deg): corner at 2 sqrt 2 = 2.83 m < 3.5.
        assert!((out[3] - 2.0 * 2f32.sqrt()).abs() < 1e-4);
        // The robot at (1, 0) sees robot 0 behind it at beam 6 (heading +y, 90 CCW = -x).
        scan(
            Pose::new(1.0, 0.0, std::f32::consts::FRAC_PI_2),
            1,
            &walls,
            &mut Prepared::default(),
            &robots,
            &beam_offsets(),
            &cfg,
            &mut Rng::new(0),
            &mut out,
        );
        assert!((out[6] - (1.0 - ROBOT_RADIUS)).abs() < 1e-5);
    }

    #[test]
    fn noise_and_dropout_are_seeded() {
        let walls = square_room();
        let mut robots = RobotIndex::new((v2(-2.0, -2.0), v2(2.0, 2.0)), 2.0);
        robots.rebuild([v2(0.0, 0.0)].into_iter());
        let cfg = LidarConfig {
            noise_std: 0.05,
            dropout: 0.2,
            ..LidarConfig::default()
        };
        let run = |seed| {
            let mut out = [0.0; N_BEAMS];
            scan(
                Pose::default(),
                0,
                &walls,
                &mut Prepared::default(),
                &robots,
                &beam_offsets(),
                &cfg,
                &mut Rng::new(seed),
                &mut out,
            );
            out
        };
        let (a, b, c) = (run(1), run(1), run(2));
        assert_eq!(a, b);
        assert_ne!(a, c);
        assert!(a.contains(&3.5), "some beam dropped");
        assert!(
            a.iter().any(|&r| r < 3.5 && (r - 2.0).abs() > 1e-4),
            "noise applied"
        );
        assert!(a.iter().all(|&r| (0.0..=3.5).contains(&r)));
    }
}
