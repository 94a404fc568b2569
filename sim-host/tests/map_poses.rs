//! Every shipped map (`maps/*.toml`, `maps/ros/*.toml`): its starts and goals are free, clear of
//! walls, and all in one connected free region (so every robot can reach every goal), and the large
//! test maps have goals 15-25 m of path from the starts (docs/maps.md, "Test maps").
//!
//! The start and goal poses of the ROS test maps were chosen by the ignored `pick_poses` below,
//! run on a map's TOML wrapper holding only `name` and `ros_map`:
//! `PICK_MAP=maps/ros/depot.toml cargo test -p sim-host --test map_poses pick_poses -- --ignored --nocapture`
use sim_host::free_space::FreeSpace;
use sim_host::geometry::{v2, Vec2};
use sim_host::map::{self, Map};
use sim_host::wall_index::{WallIndex, WALL_CELL};
use std::collections::BinaryHeap;
use std::path::{Path, PathBuf};

/// Connectivity clearance: a robot centre this far from every wall can pass (above the 0.18 m
/// collision distance).
const PASSABLE: f32 = 0.25;
/// Starts are at least this far from walls (the sim's spawn clearance), except Env1's documented
/// 0.28 m training starts (maps.rs).
const START_CLEAR: f32 = 0.28;
/// Goals of the ROS test maps: this far from any occupied or unknown cell.
const ROS_GOAL_CLEAR: f32 = 0.5;
/// Goals of the TOML maps: the spawn clearance.
const TOML_GOAL_CLEAR: f32 = 0.3;
/// Grid cell of the path-length search (m).
const CELL: f32 = 0.1;

fn maps_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("../maps")
}

fn tomls(dir: &Path) -> Vec<PathBuf> {
    let mut v: Vec<PathBuf> = std::fs::read_dir(dir)
        .unwrap()
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "toml"))
        .collect();
    v.sort();
    v
}

/// Path lengths on a 0.1 m grid over the cells a robot can pass (8-connected; a diagonal step
/// needs both side cells passable).
struct PathField {
    lo: Vec2,
    nx: usize,
    ny: usize,
    pass: Vec<bool>,
}

impl PathField {
    fn new(m: &Map, walls: &WallIndex) -> PathField {
        let (lo, hi) = m.bounds;
        let nx = ((hi.x - lo.x) / CELL).ceil() as usize + 1;
        let ny = ((hi.y - lo.y) / CELL).ceil() as usize + 1;
        let mut pass = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let p = lo + v2((i as f32 + 0.5) * CELL, (j as f32 + 0.5) * CELL);
                pass[j * nx + i] =
                    !m.is_solid(p) && walls.nearest_within2(p, PASSABLE) > PASSABLE * PASSABLE;
            }
        }
        PathField { lo, nx, ny, pass }
    }
    fn cell(&self, p: Vec2) -> Option<usize> {
        let q = (p - self.lo) * (1.0 / CELL);
        let (i, j) = (q.x.floor(), q.y.floor());
        (i >= 0.0 && j >= 0.0 && (i as usize) < self.nx && (j as usize) < self.ny)
            .then(|| j as usize * self.nx + i as usize)
            .filter(|&c| self.pass[c])
    }
    fn centre(&self, c: usize) -> Vec2 {
        self.lo
            + v2(
                ((c % self.nx) as f32 + 0.5) * CELL,
                ((c / self.nx) as f32 + 0.5) * CELL,
            )
    }
    /// Path length (m) from `from` to every cell; infinite where unreachable.
    fn lengths(&self, from: Vec2) -> Vec<f32> {
        let mut d = vec![f32::INFINITY; self.nx * self.ny];
        let Some(s) = self.cell(from) else { return d };
        d[s] = 0.0;
        // Max-heap on negated integer millimetres.
        let mut heap = BinaryHeap::from([(0i64, s)]);
        while let Some((neg, c)) = heap.pop() {
            let dc = -neg as f32 / 1000.0;
            if dc > d[c] + 1e-3 {
                continue;
            }
            let (i, j) = ((c % self.nx) as i64, (c / self.nx) as i64);
            for (di, dj) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (a, b) = (i + di, j + dj);
                if a < 0 || b < 0 || a >= self.nx as i64 || b >= self.ny as i64 {
                    continue;
                }
                let idx = |x: i64, y: i64| y as usize * self.nx + x as usize;
                let n = idx(a, b);
                if !self.pass[n]
                    || (di != 0 && dj != 0 && !(self.pass[idx(a, j)] && self.pass[idx(i, b)]))
                {
                    continue;
                }
                let step = if di != 0 && dj != 0 {
                    CELL * std::f32::consts::SQRT_2
                } else {
                    CELL
                };
                if dc + step < d[n] {
                    d[n] = dc + step;
                    heap.push((-((d[n] * 1000.0) as i64), n));
                }
            }
        }
        d
    }
    fn at(&self, d: &[f32], p: Vec2) -> f32 {
        self.cell(p).map_or(f32::INFINITY, |c| d[c])
    }
}

/// A ROS map's pixels that map_saver itself writes as occupied or unknown (brightness 205/255 and
/// darker, p >= 0.196), whatever the YAML's `free_thresh` (the depot's 0.25 reads its grey as
/// free): goals keep their clearance from these too. Yaw 0 only (all shipped ROS maps).
struct Dark {
    origin: Vec2,
    res: f32,
    w: usize,
    h: usize,
    /// Row-major from the bottom row.
    dark: Vec<bool>,
}

impl Dark {
    fn of(toml_path: &Path) -> Option<Dark> {
        let t: toml::Table = std::fs::read_to_string(toml_path).ok()?.parse().ok()?;
        let yaml = toml_path.parent()?.join(t.get("ros_map")?.as_str()?);
        let y = map::ros::parse_yaml(&yaml, &std::fs::read_to_string(&yaml).ok()?).ok()?;
        assert_eq!(y.origin[2], 0.0, "{}: yaw 0 expected", yaml.display());
        let img = map::image::load(&yaml.parent()?.join(&y.image)).ok()?;
        let (w, h) = (img.width, img.height);
        let mut dark = vec![false; w * h];
        for row in 0..h {
            for i in 0..w {
                let x = img.pixels[row * w + i];
                let p = if y.negate { x } else { 1.0 - x };
                dark[(h - 1 - row) * w + i] = p >= 0.196;
            }
        }
        Some(Dark {
            origin: v2(y.origin[0], y.origin[1]),
            res: y.resolution,
            w,
            h,
            dark,
        })
    }
    /// Distance from `p` to the nearest dark pixel, up to `r` (`r` when none is nearer).
    fn clearance(&self, p: Vec2, r: f32) -> f32 {
        let q = (p - self.origin) * (1.0 / self.res);
        let k = (r / self.res).ceil() as i64 + 1;
        let mut best = r;
        for j in (q.y as i64 - k)..=(q.y as i64 + k) {
            for i in (q.x as i64 - k)..=(q.x as i64 + k) {
                let outside = i < 0 || j < 0 || i >= self.w as i64 || j >= self.h as i64;
                if !outside && !self.dark[j as usize * self.w + i as usize] {
                    continue;
                }
                let dx = (q.x - q.x.clamp(i as f32, i as f32 + 1.0)) * self.res;
                let dy = (q.y - q.y.clamp(j as f32, j as f32 + 1.0)) * self.res;
                best = best.min(dx.hypot(dy));
            }
        }
        best
    }
}

struct Loaded {
    map: Map,
    walls: WallIndex,
    free: FreeSpace,
    ros: bool,
}

fn load(path: &Path) -> Loaded {
    let map = map::load(path).unwrap_or_else(|e| panic!("{e}"));
    let walls = WallIndex::new(&map.walls, map.bounds, WALL_CELL);
    let free = FreeSpace::new(&map, &walls, PASSABLE, 0.3);
    let ros = map.grid.is_some();
    Loaded {
        map,
        walls,
        free,
        ros,
    }
}

fn check(path: &Path) {
    let Loaded {
        map: m,
        walls,
        free,
        ros,
    } = load(path);
    let name = path.display();
    let starts: Vec<Vec2> = m
        .start_sets
        .iter()
        .flat_map(|s| s.poses.iter().map(|p| v2(p.x, p.y)))
        .collect();
    assert!(!starts.is_empty(), "{name}: no start set");
    assert!(
        m.goals.len() >= 6 || !ros,
        "{name}: {} goals, 6 or more expected",
        m.goals.len()
    );
    let goal_clear = if ros { ROS_GOAL_CLEAR } else { TOML_GOAL_CLEAR };
    for s in &starts {
        assert!(!m.is_solid(*s), "{name}: start {s:?} is in a solid");
        assert!(
            m.clearance(*s) >= START_CLEAR - 1e-4,
            "{name}: start {s:?} only {} m from a wall",
            m.clearance(*s)
        );
    }
    for g in m.goals.iter().chain(&m.first_goals) {
        assert!(!m.is_solid(*g), "{name}: goal {g:?} is in a solid");
        assert!(
            m.clearance(*g) >= goal_clear - 1e-4,
            "{name}: goal {g:?} only {} m from a wall ({goal_clear} needed)",
            m.clearance(*g)
        );
    }
    let region = free
        .region(starts[0])
        .unwrap_or_else(|| panic!("{name}: start {:?} not passable", starts[0]));
    for p in starts.iter().chain(&m.goals).chain(&m.first_goals) {
        assert_eq!(
            free.region(*p),
            Some(region),
            "{name}: {p:?} is not connected to start {:?}",
            starts[0]
        );
    }
    for set in &m.start_sets {
        for (a, p) in set.poses.iter().enumerate() {
            for q in &set.poses[a + 1..] {
                assert!(
                    v2(p.x, p.y).dist(v2(q.x, q.y)) >= 0.6,
                    "{name}: set {}: starts {p:?} and {q:?} closer than the 0.6 m spawn separation",
                    set.name
                );
            }
        }
    }
    if ros {
        let dark = Dark::of(path).expect("a ROS test map's YAML and image");
        for g in &m.goals {
            let c = dark.clearance(*g, ROS_GOAL_CLEAR);
            assert!(
                c >= ROS_GOAL_CLEAR - 1e-4,
                "{name}: goal {g:?} only {c} m from an occupied or unknown cell"
            );
        }
        // Large maps (paths of 20 m and more from the first start): some goals 15-25 m of path away.
        let field = PathField::new(&m, &walls);
        let d = field.lengths(starts[0]);
        let longest = d
            .iter()
            .copied()
            .filter(|x| x.is_finite())
            .fold(0.0, f32::max);
        let far = m
            .goals
            .iter()
            .filter(|g| (15.0..=25.0).contains(&field.at(&d, **g)))
            .count();
        if longest >= 20.0 {
            assert!(
                far >= 2,
                "{name}: {far} goals 15-25 m of path from {:?} (longest path {longest:.1} m)",
                starts[0]
            );
        }
        for g in &m.goals {
            assert!(
                field.at(&d, *g).is_finite(),
                "{name}: goal {g:?} has no path from {:?}",
                starts[0]
            );
        }
        assert!(
            m.start_set("real").is_some()
                && m.start_set("crowd8").map(|s| s.poses.len()) == Some(8),
            "{name}: start sets `real` and `crowd8` (8 poses) expected"
        );
    }
}

#[test]
fn every_shipped_map_has_free_connected_starts_and_goals() {
    let mut n = 0;
    for p in tomls(&maps_dir())
        .into_iter()
        .chain(tomls(&maps_dir().join("ros")))
    {
        check(&p);
        n += 1;
    }
    assert!(
        n >= 8,
        "{n} maps checked; expected env1, env2, the two small maps and four ROS maps"
    );
}

#[test]
fn the_ros_test_maps_span_a_room_to_a_building() {
    // Free extent of each ROS test map's start region, in metres (longest side of its box).
    let mut sizes = Vec::new();
    for p in tomls(&maps_dir().join("ros")) {
        let l = load(&p);
        let g = l.map.grid.as_ref().expect("a ROS test map has a grid");
        let s = l.map.start_sets[0].poses[0];
        let region = l.free.region(v2(s.x, s.y)).unwrap();
        let (mut lo, mut hi) = (
            v2(f32::INFINITY, f32::INFINITY),
            v2(f32::NEG_INFINITY, f32::NEG_INFINITY),
        );
        for j in 0..g.height {
            for i in 0..g.width {
                let c = g.corner(i, j) + v2(0.5, 0.5) * g.resolution;
                if l.free.region(c) == Some(region) {
                    lo = lo.min(c);
                    hi = hi.max(c);
                }
            }
        }
        sizes.push((hi - lo).x.max((hi - lo).y));
    }
    sizes.sort_by(f32::total_cmp);
    assert!(sizes.len() >= 4, "{sizes:?}");
    assert!(sizes[0] < 6.0 && *sizes.last().unwrap() > 25.0, "{sizes:?}");
}

/// Prints start sets and goals for the map named by `PICK_MAP` (a TOML map), in TOML.
///
/// Starts: the first in a pocket about 1.4 m wide (the free width across it, along x or y, in
/// 1.25-1.6 m, 2 m or more along it) nearest the middle of the largest free region, else the roomiest
/// cell there; the second the nearest cell 2 m or more away with 0.6 m clearance; `crowd8` adds six
/// more by path length, 0.9 m apart with 0.4 m clearance. Yaw: towards the longest free ray.
/// Goals: 0.6 m clearance, 1.5 m apart and from the starts (0.55 m and 0.8 m on maps with paths
/// under 10 m), at path lengths spread up to the map's (fixed 2-22 m on maps with paths over 25 m).
#[test]
#[ignore]
fn pick_poses() {
    let Ok(path) = std::env::var("PICK_MAP") else {
        eprintln!("set PICK_MAP=<map.toml>");
        return;
    };
    let Loaded {
        map: m,
        walls,
        free,
        ..
    } = load(Path::new(&path));
    let dark = Dark::of(Path::new(&path));
    let field = PathField::new(&m, &walls);
    let region = free.regions_by_size()[0];
    let cells: Vec<usize> = (0..field.pass.len())
        .filter(|&c| field.pass[c] && free.region(field.centre(c)) == Some(region))
        .collect();
    // Clearance from walls and (ROS maps) from pixels map_saver marks occupied or unknown.
    let clear = |p: Vec2| {
        let w = walls.nearest_within2(p, 2.0).sqrt().min(2.0);
        dark.as_ref().map_or(w, |d| w.min(d.clearance(p, w)))
    };
    let ray = |p: Vec2, a: f32| walls.cast(p, Vec2::from_angle(a), 30.0);
    let mid =
        cells.iter().fold(v2(0.0, 0.0), |s, &c| s + field.centre(c)) * (1.0 / cells.len() as f32);
    let width = |p: Vec2| {
        let wx = ray(p, 0.0) + ray(p, std::f32::consts::PI);
        let wy = ray(p, std::f32::consts::FRAC_PI_2) + ray(p, -std::f32::consts::FRAC_PI_2);
        (wx.min(wy), wx.max(wy))
    };
    let by_mid = |a: &usize, b: &usize| {
        field
            .centre(*a)
            .dist(mid)
            .total_cmp(&field.centre(*b).dist(mid))
    };
    let mut pockets: Vec<usize> = cells
        .iter()
        .copied()
        .filter(|&c| {
            let p = field.centre(c);
            let (narrow, long) = width(p);
            (1.25..=1.6).contains(&narrow) && long >= 2.0 && clear(p) >= 0.55
        })
        .collect();
    pockets.sort_by(by_mid);
    let s0 = match pockets.first() {
        Some(&c) => field.centre(c),
        None => {
            let mut roomy: Vec<usize> = cells
                .iter()
                .copied()
                .filter(|&c| clear(field.centre(c)) >= 0.8)
                .collect();
            roomy.sort_by(by_mid);
            field.centre(roomy[0])
        }
    };
    let d0 = field.lengths(s0);
    let mut by_path = cells.clone();
    by_path.sort_by(|a, b| d0[*a].total_cmp(&d0[*b]));
    let s1 = by_path
        .iter()
        .map(|&c| field.centre(c))
        .find(|p| p.dist(s0) >= 2.0 && clear(*p) >= 0.6)
        .expect("a second start");
    let mut crowd = vec![s0, s1];
    for &c in &by_path {
        let p = field.centre(c);
        if crowd.len() < 8 && clear(p) >= 0.4 && crowd.iter().all(|q| q.dist(p) >= 0.9) {
            crowd.push(p);
        }
    }
    let longest = cells.iter().map(|&c| d0[c]).fold(0.0, f32::max);
    let targets: Vec<f32> = if longest > 25.0 {
        vec![2.0, 4.0, 7.0, 10.0, 13.0, 16.0, 19.0, 22.0]
    } else {
        [0.1, 0.2, 0.3, 0.45, 0.6, 0.75, 0.85, 0.95]
            .iter()
            .map(|f| f * longest)
            .collect()
    };
    // Small maps (paths under 10 m) take goals closer together.
    let (goal_clear, goal_sep) = if longest < 10.0 {
        (0.55, 0.8)
    } else {
        (0.6, 1.5)
    };
    let mut goals: Vec<Vec2> = Vec::new();
    for t in targets {
        let best = cells
            .iter()
            .copied()
            .filter(|&c| {
                let p = field.centre(c);
                clear(p) >= goal_clear
                    && goals
                        .iter()
                        .chain(&crowd[..2])
                        .all(|q| q.dist(p) >= goal_sep)
            })
            .min_by(|a, b| (d0[*a] - t).abs().total_cmp(&(d0[*b] - t).abs()));
        if let Some(c) = best {
            goals.push(field.centre(c));
        }
    }
    let yaw = |p: Vec2| {
        (0..16)
            .map(|k| k as f32 * std::f32::consts::PI / 8.0)
            .map(|a| (a, ray(p, a)))
            .fold((0.0, -1.0), |b, x| if x.1 > b.1 { x } else { b })
            .0
    };
    let pose = |p: &Vec2| format!("[{:.2}, {:.2}, {:.3}]", p.x, p.y, wrap(yaw(*p)));
    let pt = |p: &Vec2| format!("[{:.2}, {:.2}]", p.x, p.y);
    println!(
        "# longest path from the first start: {longest:.1} m; pocket start: {}",
        !pockets.is_empty()
    );
    println!(
        "[[start_set]]\nname = \"real\"\nposes = [{}]",
        crowd[..2].iter().map(pose).collect::<Vec<_>>().join(", ")
    );
    println!(
        "[[start_set]]\nname = \"crowd8\"\nposes = [\n  {},\n]",
        crowd.iter().map(pose).collect::<Vec<_>>().join(",\n  ")
    );
    println!(
        "[goals]\nlist = [{}]",
        goals.iter().map(pt).collect::<Vec<_>>().join(", ")
    );
    println!(
        "# path lengths of the goals: {:?}",
        goals
            .iter()
            .map(|g| (field.at(&d0, *g) * 10.0).round() / 10.0)
            .collect::<Vec<_>>()
    );
}

fn wrap(a: f32) -> f32 {
    sim_host::geometry::wrap_angle(a)
}
