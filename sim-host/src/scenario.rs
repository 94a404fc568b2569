//! Crowd scenarios as generated TOML maps (`sim-host scenario`, docs/sim.md "Crowd scenarios"):
//! walls, one start set `crowd` with a pose and a goal for every robot (docs/maps.md, per-robot
//! goals), sized to the number of robots so that the density stays the same from 4 to 64.
//!
//! - `circle`: robots evenly on a circle facing its centre, goals diametrically opposite;
//! - `doorway`: two rooms joined by a 1 m door, half the robots in each, swapping places;
//! - `corridor`: a 2 m wide corridor, half the robots at each end, swapping ends (both directions);
//! - `hall`: an open square hall, random starts and random goals;
//! - `warehouse`: the same hall with rows of shelves, random starts and goals in the aisles.
//!
//! The seed only moves the random starts and goals of `hall` and `warehouse`; every scenario is a
//! function of (kind, robots, seed).

use crate::geometry::{v2, Vec2};
use crate::map::{self, Map};
use crate::rng::Rng;
use std::f32::consts::PI;
use std::fmt::Write;
use std::path::Path;

/// The kinds of crowd scenario.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Kind {
    Circle,
    Doorway,
    Corridor,
    Hall,
    Warehouse,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Circle,
        Kind::Doorway,
        Kind::Corridor,
        Kind::Hall,
        Kind::Warehouse,
    ];

    /// The command-line spelling.
    pub fn name(self) -> &'static str {
        match self {
            Kind::Circle => "circle",
            Kind::Doorway => "doorway",
            Kind::Corridor => "corridor",
            Kind::Hall => "hall",
            Kind::Warehouse => "warehouse",
        }
    }
}

impl core::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("{s:?}: accepted are circle, doorway, corridor, hall, warehouse")
            })
    }
}

/// Distance between neighbouring robots in start blocks, m (two bodies' collision distance is
/// 0.285 m; 0.7 m leaves room to turn).
pub const SPACING: f32 = 0.7;
/// Wall thickness of generated scenes, m (the shipped maps' 0.15 m).
const WALL: f32 = 0.15;
/// Clearance of random starts and goals from walls, m.
const CLEAR: f32 = 0.45;

/// A scene being built: solids, poses [x, y, yaw] and goals.
#[derive(Default)]
struct Scene {
    name: String,
    rects: Vec<(Vec2, Vec2)>,
    segments: Vec<(Vec2, Vec2)>,
    poses: Vec<[f32; 3]>,
    goals: Vec<Vec2>,
}

impl Scene {
    /// Closed box walls with the free interior [-hx, hx] x [-hy, hy].
    fn boxed(&mut self, hx: f32, hy: f32) {
        let (x, y) = (hx + WALL / 2.0, hy + WALL / 2.0);
        let c = [v2(-x, -y), v2(x, -y), v2(x, y), v2(-x, y)];
        for k in 0..4 {
            self.segments.push((c[k], c[(k + 1) % 4]));
        }
    }

    fn toml(&self, with_robots: bool) -> String {
        let mut s = String::new();
        let f = |x: f32| format!("{x:.4}");
        let _ = writeln!(s, "name = \"{}\"\nwall_thickness = {WALL}", self.name);
        for (c, size) in &self.rects {
            let _ = writeln!(
                s,
                "\n[[rect]]\ncenter = [{}, {}]\nsize = [{}, {}]",
                f(c.x),
                f(c.y),
                f(size.x),
                f(size.y)
            );
        }
        for (a, b) in &self.segments {
            let _ = writeln!(
                s,
                "\n[[segment]]\nfrom = [{}, {}]\nto = [{}, {}]",
                f(a.x),
                f(a.y),
                f(b.x),
                f(b.y)
            );
        }
        if with_robots {
            let poses: Vec<String> = self
                .poses
                .iter()
                .map(|p| format!("[{}, {}, {}]", f(p[0]), f(p[1]), f(p[2])))
                .collect();
            let goals: Vec<String> = self
                .goals
                .iter()
                .map(|g| format!("[{}, {}]", f(g.x), f(g.y)))
                .collect();
            let _ = writeln!(
                s,
                "\n[[start_set]]\nname = \"crowd\"\nposes = [\n  {},\n]\ngoals = [\n  {},\n]",
                poses.join(",\n  "),
                goals.join(",\n  ")
            );
        }
        s
    }
}

/// `n` points of a block of `cols` columns, `SPACING` apart, centred on `c`.
fn block(n: usize, cols: usize, c: Vec2) -> Vec<Vec2> {
    let cols = cols.max(1);
    let rows = n.div_ceil(cols);
    (0..n)
        .map(|k| {
            let (i, j) = (k % cols, k / cols);
            c + v2(
                (i as f32 - (cols as f32 - 1.0) / 2.0) * SPACING,
                (j as f32 - (rows as f32 - 1.0) / 2.0) * SPACING,
            )
        })
        .collect()
}

/// Half the robots (the first ceil(n / 2)) in a block left of x = -gap, the others mirrored to the
/// right; every robot's goal is its mirror image (the two groups swap). Returns the block's columns
/// and rows.
fn swap_blocks(s: &mut Scene, n: usize, rows: usize, gap: f32) -> (usize, usize) {
    let left = n.div_ceil(2);
    let cols = left.div_ceil(rows);
    let cx = gap + (cols as f32 - 1.0) / 2.0 * SPACING;
    let l = block(left, cols, v2(-cx, 0.0));
    let r = block(n - left, cols, v2(-cx, 0.0));
    for p in &l {
        s.poses.push([p.x, p.y, 0.0]);
        s.goals.push(v2(-p.x, p.y));
    }
    for p in &r {
        s.poses.push([-p.x, p.y, PI]);
        s.goals.push(*p);
    }
    (cols, l.len().div_ceil(cols))
}

/// `n` random points of `m`'s free space, `CLEAR` from walls and `SPACING` apart, inside the box.
fn random_points(m: &Map, n: usize, half: Vec2, rng: &mut Rng) -> Result<Vec<Vec2>, String> {
    let mut pts: Vec<Vec2> = Vec::with_capacity(n);
    let mut tries = 0;
    while pts.len() < n {
        tries += 1;
        if tries > 200_000 {
            return Err(format!(
                "no room for {n} points {CLEAR} m from walls and {SPACING} m apart"
            ));
        }
        let p = v2(
            rng.range_f32(-half.x, half.x),
            rng.range_f32(-half.y, half.y),
        );
        if !m.is_solid(p) && m.clearance(p) >= CLEAR && pts.iter().all(|q| q.dist(p) >= SPACING) {
            pts.push(p);
        }
    }
    Ok(pts)
}

/// The scenario's TOML map text.
pub fn generate(kind: Kind, n: usize, seed: u64) -> Result<String, String> {
    if n == 0 {
        return Err("--agents: at least one robot is needed".into());
    }
    let mut s = Scene {
        name: format!("{}-{n}-s{seed}", kind.name()),
        ..Default::default()
    };
    match kind {
        Kind::Circle => {
            // Arc spacing of at least 1.2 m between neighbours, at least a 2 m radius.
            let r = (n as f32 * 1.2 / (2.0 * PI)).max(2.0);
            s.boxed(r + 1.0, r + 1.0);
            for i in 0..n {
                let a = 2.0 * PI * i as f32 / n as f32;
                let p = v2(r * a.cos(), r * a.sin());
                s.poses
                    .push([p.x, p.y, crate::geometry::wrap_angle(a + PI)]);
                s.goals.push(p * -1.0);
            }
        }
        Kind::Doorway => {
            // Rows of SPACING; the rooms hold the blocks 1 m from the door wall at x = 0.
            let rows = ((n.div_ceil(2) as f32).sqrt().ceil() as usize).max(1);
            let (cols, rows) = swap_blocks(&mut s, n, rows, 1.0);
            let hx = 1.0 + cols as f32 * SPACING + 0.8;
            let hy = (rows as f32 * SPACING / 2.0 + 0.8).max(2.0);
            s.boxed(hx, hy);
            let door = 0.5; // half the door's width, m
            s.segments.push((v2(0.0, -hy), v2(0.0, -door - WALL / 2.0)));
            s.segments.push((v2(0.0, door + WALL / 2.0), v2(0.0, hy)));
        }
        Kind::Corridor => {
            // Two lanes in a 2 m wide corridor; the groups start 1 m apart at its middle.
            let (cols, _) = swap_blocks(&mut s, n, 2, 0.5);
            let hx = 0.5 + cols as f32 * SPACING + 0.8;
            s.boxed(hx, 1.0);
        }
        Kind::Hall | Kind::Warehouse => {
            let area_per_robot = if kind == Kind::Hall { 4.0 } else { 8.0 };
            let h = ((n as f32 * area_per_robot).sqrt() / 2.0).max(3.0);
            s.boxed(h, h);
            if kind == Kind::Warehouse {
                // Shelves 0.6 x 2.0 m in columns 1.8 m apart (1.2 m aisles), rows 3.2 m apart.
                let mut x = -h + 1.5;
                while x <= h - 1.5 {
                    let mut y = -h + 2.0;
                    while y <= h - 2.0 {
                        s.rects.push((v2(x, y), v2(0.6, 2.0)));
                        y += 3.2;
                    }
                    x += 1.8;
                }
            }
            let geometry = map::toml_format::parse(Path::new("scenario.toml"), &s.toml(false))
                .map_err(|e| e.to_string())?;
            let mut rng = Rng::new(seed);
            let half = v2(h, h);
            let starts = random_points(&geometry, n, half, &mut rng)?;
            let goals = random_points(&geometry, n, half, &mut rng)?;
            for (p, g) in starts.iter().zip(&goals) {
                let d = *g - *p;
                s.poses.push([p.x, p.y, d.y.atan2(d.x)]);
            }
            s.goals = goals;
        }
    }
    let text = s.toml(true);
    // What is written must load.
    map::toml_format::parse(Path::new("scenario.toml"), &text).map_err(|e| e.to_string())?;
    Ok(text)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_kind_loads_with_a_pose_and_goal_per_robot_clear_of_walls() {
        for kind in Kind::ALL {
            for n in [4, 8, 16, 32, 64] {
                let text = generate(kind, n, 3).unwrap();
                let m = map::toml_format::parse(Path::new("x.toml"), &text).unwrap();
                let set = &m.start_sets[0];
                assert_eq!((set.poses.len(), set.goals.len()), (n, n), "{kind:?} {n}");
                for p in &set.poses {
                    assert!(m.clearance(v2(p.x, p.y)) >= 0.4, "{kind:?} {n} {p:?}");
                }
                for g in &set.goals {
                    assert!(m.clearance(*g) >= 0.4, "{kind:?} {n} {g:?}");
                }
                for (a, p) in set.poses.iter().enumerate() {
                    for q in &set.poses[..a] {
                        assert!(v2(p.x, p.y).dist(v2(q.x, q.y)) >= SPACING - 1e-3);
                    }
                }
            }
        }
        // Circle: goals diametrically opposite.
        let m =
            map::toml_format::parse(Path::new("x.toml"), &generate(Kind::Circle, 8, 1).unwrap())
                .unwrap();
        let set = &m.start_sets[0];
        for (p, g) in set.poses.iter().zip(&set.goals) {
            assert!((p.x + g.x).abs() < 1e-3 && (p.y + g.y).abs() < 1e-3);
        }
        // Hall: the seed moves the robots, the same seed gives the same text.
        assert_eq!(generate(Kind::Hall, 8, 1), generate(Kind::Hall, 8, 1));
        assert_ne!(generate(Kind::Hall, 8, 1), generate(Kind::Hall, 8, 2));
    }
}
