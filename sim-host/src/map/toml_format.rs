//! The TOML map format (documented with an example in `docs/maps.md`).
//!
//! Walls are solids: axis-aligned (optionally rotated) rectangles, thick
//! segments, and chains of thick segments along a polyline or closed polygon
//! (the wall centre line, as docs/paper-facts.md#environment-2 gives Env2). Starts are (x, y, yaw)
//! in named sets; goals are a list plus an optional first goal. Unknown keys are
//! errors, and every error names the line and the field.

use super::{bbox, polygon_edges, ros, Map, MapError, StartSet};
use crate::body::Pose;
use crate::geometry::{v2, Vec2};
use serde::Deserialize;
use std::path::Path;
use toml::Spanned;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct MapFile {
    name: Option<String>,
    /// Geometry from a ROS map_server YAML, relative to this file.
    ros_map: Option<String>,
    /// Default thickness of `segment` and `polygon` walls (m).
    wall_thickness: Option<Spanned<f32>>,
    bounds: Option<Spanned<BoundsDef>>,
    #[serde(default)]
    rect: Vec<Spanned<RectDef>>,
    #[serde(default)]
    segment: Vec<Spanned<SegmentDef>>,
    #[serde(default)]
    polygon: Vec<Spanned<PolygonDef>>,
    #[serde(default)]
    start_set: Vec<Spanned<StartSetDef>>,
    goals: Option<Spanned<GoalsDef>>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct BoundsDef {
    min: [f32; 2],
    max: [f32; 2],
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RectDef {
    center: [f32; 2],
    size: [f32; 2],
    #[serde(default)]
    yaw: f32,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct SegmentDef {
    from: [f32; 2],
    to: [f32; 2],
    thickness: Option<f32>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct PolygonDef {
    points: Vec<[f32; 2]>,
    thickness: Option<f32>,
    #[serde(default = "yes")]
    closed: bool,
}

fn yes() -> bool {
    true
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct StartSetDef {
    name: String,
    poses: Vec<[f32; 3]>,
    /// Per-robot goals: robot i's first goal is goals[i] (then it alternates with its start).
    #[serde(default)]
    goals: Vec<[f32; 2]>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct GoalsDef {
    first: Option<[f32; 2]>,
    #[serde(default)]
    list: Vec<[f32; 2]>,
}

/// 1-based line of byte offset `at` in `text`.
fn line_of(text: &str, at: usize) -> usize {
    text.as_bytes()[..at.min(text.len())]
        .iter()
        .filter(|&&b| b == b'\n')
        .count()
        + 1
}

fn finite(v: &[f32]) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// The solid rectangle around the segment a-b, `t` thick, extended by t/2 past
/// both ends so that walls meeting at a corner close it.
pub(crate) fn thick_segment(a: Vec2, b: Vec2, t: f32) -> Vec<Vec2> {
    let d = b - a;
    let l = d.len().max(1e-9);
    let u = d * (1.0 / l);
    let n = v2(-u.y, u.x) * (t / 2.0);
    let (a, b) = (a - u * (t / 2.0), b + u * (t / 2.0));
    vec![a - n, b - n, b + n, a + n]
}

fn rect_polygon(c: Vec2, size: Vec2, yaw: f32) -> Vec<Vec2> {
    let (co, si) = (yaw.cos(), yaw.sin());
    let h = size * 0.5;
    [v2(-h.x, -h.y), v2(h.x, -h.y), v2(h.x, h.y), v2(-h.x, h.y)]
        .iter()
        .map(|p| c + p.rotate_cs(co, si))
        .collect()
}

/// Parses a TOML map from `text`; `path` is used for messages and to resolve `ros_map`.
pub fn parse(path: &Path, text: &str) -> Result<Map, MapError> {
    let f: MapFile = toml::from_str(text).map_err(|e| {
        let loc = e
            .span()
            .map(|s| format!("line {}", line_of(text, s.start)))
            .unwrap_or_else(|| "file".into());
        MapError::new(path, loc, e.message().trim().to_string())
    })?;
    let err = |span: std::ops::Range<usize>, field: String, msg: &str| {
        MapError::new(
            path,
            format!("line {}, field {}", line_of(text, span.start), field),
            msg,
        )
    };

    let default_t = match &f.wall_thickness {
        Some(t) if !(t.get_ref().is_finite() && *t.get_ref() > 0.0) => {
            return Err(err(
                t.span(),
                "wall_thickness".into(),
                "must be a positive number of metres",
            ))
        }
        Some(t) => *t.get_ref(),
        None => 0.15,
    };

    let mut solids: Vec<Vec<Vec2>> = Vec::new();
    for (i, r) in f.rect.iter().enumerate() {
        let d = r.get_ref();
        if !finite(&d.center) || !finite(&[d.yaw]) {
            return Err(err(
                r.span(),
                format!("rect[{i}]"),
                "numbers must be finite",
            ));
        }
        if !(finite(&d.size) && d.size[0] > 0.0 && d.size[1] > 0.0) {
            return Err(err(
                r.span(),
                format!("rect[{i}].size"),
                "must be [width, height] with both > 0 (metres)",
            ));
        }
        solids.push(rect_polygon(
            v2(d.center[0], d.center[1]),
            v2(d.size[0], d.size[1]),
            d.yaw,
        ));
    }
    let thickness = |t: Option<f32>, span, field: String| match t {
        None => Ok(default_t),
        Some(t) if t.is_finite() && t > 0.0 => Ok(t),
        Some(_) => Err(err(span, field, "must be a positive number of metres")),
    };
    for (i, s) in f.segment.iter().enumerate() {
        let d = s.get_ref();
        let t = thickness(d.thickness, s.span(), format!("segment[{i}].thickness"))?;
        let (a, b) = (v2(d.from[0], d.from[1]), v2(d.to[0], d.to[1]));
        if !finite(&d.from) || !finite(&d.to) || a.dist(b) <= 0.0 {
            return Err(err(
                s.span(),
                format!("segment[{i}]"),
                "from and to must be two different finite points [x, y]",
            ));
        }
        solids.push(thick_segment(a, b, t));
    }
    for (i, p) in f.polygon.iter().enumerate() {
        let d = p.get_ref();
        let t = thickness(d.thickness, p.span(), format!("polygon[{i}].thickness"))?;
        let need = if d.closed { 3 } else { 2 };
        if d.points.len() < need || d.points.iter().any(|q| !finite(q)) {
            return Err(err(
                p.span(),
                format!("polygon[{i}].points"),
                &format!(
                    "needs at least {need} finite points [x, y] (closed = {})",
                    d.closed
                ),
            ));
        }
        let pts: Vec<Vec2> = d.points.iter().map(|q| v2(q[0], q[1])).collect();
        let n = if d.closed { pts.len() } else { pts.len() - 1 };
        for k in 0..n {
            let (a, b) = (pts[k], pts[(k + 1) % pts.len()]);
            if a.dist(b) <= 0.0 {
                return Err(err(
                    p.span(),
                    format!("polygon[{i}].points[{k}]"),
                    "two consecutive points are equal",
                ));
            }
            solids.push(thick_segment(a, b, t));
        }
    }

    let mut walls: Vec<_> = solids.iter().flat_map(|p| polygon_edges(p)).collect();
    let mut grid = None;
    if let Some(rel) = &f.ros_map {
        let yaml = path.parent().unwrap_or(Path::new(".")).join(rel);
        let g = ros::load_grid(&yaml)?;
        walls.extend(ros::grid_edges(&g));
        grid = Some(g);
    }
    if walls.is_empty() {
        return Err(MapError::new(
            path,
            "file",
            "the map has no walls: give at least one [[rect]], [[segment]], [[polygon]] or ros_map",
        ));
    }

    let bounds = match &f.bounds {
        Some(b) => {
            let d = b.get_ref();
            if !(finite(&d.min) && finite(&d.max) && d.min[0] < d.max[0] && d.min[1] < d.max[1]) {
                return Err(err(
                    b.span(),
                    "bounds".into(),
                    "min must be below max in x and y",
                ));
            }
            (v2(d.min[0], d.min[1]), v2(d.max[0], d.max[1]))
        }
        None => {
            let g = grid.as_ref().map(ros::grid_bounds);
            bbox(
                walls
                    .iter()
                    .flat_map(|s| [s.a, s.b])
                    .chain(g.into_iter().flat_map(|(a, b)| [a, b])),
            )
            .unwrap_or_default()
        }
    };

    let mut start_sets = Vec::new();
    for (i, s) in f.start_set.iter().enumerate() {
        let d = s.get_ref();
        if d.poses.is_empty() || d.poses.iter().any(|p| !finite(p)) {
            return Err(err(
                s.span(),
                format!("start_set[{i}].poses"),
                "needs at least one finite pose [x, y, yaw]",
            ));
        }
        if start_sets.iter().any(|o: &StartSet| o.name == d.name) {
            return Err(err(
                s.span(),
                format!("start_set[{i}].name"),
                "start set names must be unique",
            ));
        }
        if !d.goals.is_empty() && d.goals.len() != d.poses.len() {
            return Err(err(
                s.span(),
                format!("start_set[{i}].goals"),
                &format!(
                    "needs one goal [x, y] per pose ({} poses, {} goals), or none",
                    d.poses.len(),
                    d.goals.len()
                ),
            ));
        }
        if d.goals.iter().any(|g| !finite(g)) {
            return Err(err(
                s.span(),
                format!("start_set[{i}].goals"),
                "goal points must be finite [x, y]",
            ));
        }
        start_sets.push(StartSet {
            name: d.name.clone(),
            poses: d
                .poses
                .iter()
                .map(|p| Pose::new(p[0], p[1], p[2]))
                .collect(),
            goals: d.goals.iter().map(|g| v2(g[0], g[1])).collect(),
        });
    }
    let (mut goals, mut first_goals) = (Vec::new(), Vec::new());
    if let Some(g) = &f.goals {
        let d = g.get_ref();
        if d.list.iter().chain(d.first.iter()).any(|p| !finite(p)) {
            return Err(err(
                g.span(),
                "goals".into(),
                "goal points must be finite [x, y]",
            ));
        }
        goals = d.list.iter().map(|p| v2(p[0], p[1])).collect();
        first_goals = d.first.iter().map(|p| v2(p[0], p[1])).collect();
    }

    let map = Map {
        name: f.name.unwrap_or_else(|| {
            path.file_stem()
                .map(|s| s.to_string_lossy().into_owned())
                .unwrap_or_default()
        }),
        source: path.to_path_buf(),
        walls,
        solids,
        grid,
        bounds,
        start_sets,
        goals,
        first_goals,
    };
    // Starts and goals must lie in free space (not inside a wall).
    for s in &map.start_sets {
        for (k, p) in s.poses.iter().enumerate() {
            if map.is_solid(v2(p.x, p.y)) {
                return Err(MapError::new(
                    path,
                    format!("start set '{}', pose {k}", s.name),
                    format!("({}, {}) lies inside a wall", p.x, p.y),
                ));
            }
        }
        for (k, g) in s.goals.iter().enumerate() {
            if map.is_solid(*g) {
                return Err(MapError::new(
                    path,
                    format!("start set '{}', goal {k}", s.name),
                    format!("({}, {}) lies inside a wall", g.x, g.y),
                ));
            }
        }
    }
    for g in map.goals.iter().chain(map.first_goals.iter()) {
        if map.is_solid(*g) {
            return Err(MapError::new(
                path,
                "goals",
                format!("goal ({}, {}) lies inside a wall", g.x, g.y),
            ));
        }
    }
    Ok(map)
}

/// Reads and parses a TOML map file.
pub fn load(path: &Path) -> Result<Map, MapError> {
    let text = std::fs::read_to_string(path)
        .map_err(|e| MapError::new(path, "file", format!("cannot read: {e}")))?;
    parse(path, &text)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("test.toml")
    }

    #[test]
    fn a_small_map_parses() {
        let m = parse(
            p(),
            r#"
name = "box"
[[rect]]
center = [0.0, 0.0]
size = [1.0, 2.0]
[[polygon]]
points = [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]
[[start_set]]
name = "a"
poses = [[2.0, 2.0, 0.0]]
[goals]
first = [-2.0, -2.0]
list = [[2.0, -2.0], [-2.0, 2.0]]
"#,
        )
        .unwrap();
        assert_eq!(m.name, "box");
        assert_eq!(m.solids.len(), 5);
        assert_eq!(m.walls.len(), 20);
        assert!(m.is_solid(v2(0.2, 0.9)));
        assert!(!m.is_solid(v2(0.6, 0.0)));
        assert!((m.clearance(v2(0.7, 0.0)) - 0.2).abs() < 1e-5);
        assert_eq!(m.goals.len(), 2);
        assert_eq!(m.first_goals, vec![v2(-2.0, -2.0)]);
        assert!((m.bounds.0.x + 3.075).abs() < 1e-5);
    }

    #[test]
    fn errors_name_line_and_field() {
        let e = parse(p(), "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, -2.0]\n").unwrap_err();
        assert!(e.location.contains("rect[0].size"), "{e}");
        assert!(e.location.contains("line 1"), "{e}");
        let e = parse(
            p(),
            "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, 2.0]\ncolour = 3\n",
        )
        .unwrap_err();
        assert!(e.to_string().contains("colour"), "{e}");
        assert!(e.location.starts_with("line 4"), "{e}");
        let e = parse(p(), "[[segment]]\nfrom = [0.0, 0.0]\nto = [1.0]\n").unwrap_err();
        assert!(e.location.starts_with("line 3"), "{e}");
        let e = parse(p(), "name = \"x\"\n").unwrap_err();
        assert!(e.message.contains("no walls"), "{e}");
        let e = parse(
            p(),
            "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, 1.0]\n[[start_set]]\nname = \"s\"\nposes = [[0.1, 0.1, 0.0]]\n",
        )
        .unwrap_err();
        assert!(e.message.contains("inside a wall"), "{e}");
        assert!(e.to_string().starts_with("test.toml: "), "{e}");
        let e = parse(
            p(),
            "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, 1.0]\n[[start_set]]\nname = \"s\"\nposes = [[2.0, 0.0, 0.0]]\ngoals = [[3.0, 0.0], [4.0, 0.0]]\n",
        )
        .unwrap_err();
        assert!(e.location.contains("start_set[0].goals"), "{e}");
        assert!(e.message.contains("1 poses, 2 goals"), "{e}");
    }

    #[test]
    fn per_robot_goals_parse() {
        let m = parse(
            p(),
            "[[rect]]\ncenter = [0.0, 0.0]\nsize = [1.0, 1.0]\n[[start_set]]\nname = \"s\"\nposes = [[2.0, 0.0, 0.0], [3.0, 0.0, 0.0]]\ngoals = [[-2.0, 0.0], [-3.0, 0.0]]\n",
        )
        .unwrap();
        assert_eq!(m.start_sets[0].goals, vec![v2(-2.0, 0.0), v2(-3.0, 0.0)]);
    }
}
