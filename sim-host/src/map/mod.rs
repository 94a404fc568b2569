//! Maps: the static world geometry plus the start poses and goals of a scenario.
//!
//! Two sources, one type: a TOML map ([`toml_format`], documented in
//! `docs/maps.md`) and a ROS map_server map (YAML + PGM/PNG, [`ros`]). A TOML map
//! may also take its geometry from a ROS map (`ros_map = "..."`). Every command
//! that takes `--map` calls [`load`], which picks the parser by file extension.
//! Internally every solid is reduced to the line segments of its outline
//! ([`Map::walls`]): that is all the lidar and the collision test need.

pub mod image;
pub mod ros;
pub mod toml_format;

use crate::body::Pose;
use crate::geometry::{point_in_polygon, point_segment_dist2, v2, Segment, Vec2};
use std::path::{Path, PathBuf};

/// A map file that could not be used: which file, where in it, and what is accepted.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{}: {location}: {message}", file.display())]
pub struct MapError {
    pub file: PathBuf,
    /// "line N, field F", "line N", or "file".
    pub location: String,
    pub message: String,
}

impl MapError {
    pub fn new(file: &Path, location: impl Into<String>, message: impl Into<String>) -> MapError {
        MapError {
            file: file.to_path_buf(),
            location: location.into(),
            message: message.into(),
        }
    }
}

/// A named list of start poses (Env1 has two: the paper's test sets 1 and 2).
#[derive(Debug, Clone, PartialEq)]
pub struct StartSet {
    pub name: String,
    pub poses: Vec<Pose>,
    /// Per-robot goals (crowd scenarios): robot i's goals alternate between `goals[i]` (first) and
    /// its start pose. Empty, or as long as `poses`.
    pub goals: Vec<Vec2>,
}

/// Solid cells of a ROS occupancy grid (occupied and unknown cells are solid).
#[derive(Debug, Clone, PartialEq)]
pub struct OccGrid {
    /// World pose of the lower-left corner of cell (0, 0) (ROS `origin`).
    pub origin: Vec2,
    pub yaw: f32,
    pub resolution: f32,
    pub width: usize,
    pub height: usize,
    /// Row-major from the bottom row (ROS map convention, the image flipped).
    pub solid: Vec<bool>,
}

impl OccGrid {
    /// Is the world point `p` in a solid cell (or outside the grid)?
    pub fn is_solid(&self, p: Vec2) -> bool {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        let q = (p - self.origin).rotate_cs(c, -s) * (1.0 / self.resolution);
        if q.x < 0.0 || q.y < 0.0 {
            return true;
        }
        let (i, j) = (q.x as usize, q.y as usize);
        if i >= self.width || j >= self.height {
            return true;
        }
        self.solid[j * self.width + i]
    }
    /// World position of grid point (i, j) (cell corners).
    pub fn corner(&self, i: usize, j: usize) -> Vec2 {
        let (c, s) = (self.yaw.cos(), self.yaw.sin());
        self.origin + v2(i as f32, j as f32).rotate_cs(c, s) * self.resolution
    }
}

/// A loaded map.
#[derive(Debug, Clone, PartialEq)]
pub struct Map {
    pub name: String,
    pub source: PathBuf,
    /// Outline edges of every solid: what lidar rays and bodies hit.
    pub walls: Vec<Segment>,
    /// Solid polygons (TOML walls, already thickened), for inside tests and drawing.
    pub solids: Vec<Vec<Vec2>>,
    /// Geometry from a ROS map, if any.
    pub grid: Option<OccGrid>,
    /// Axis-aligned box holding all geometry.
    pub bounds: (Vec2, Vec2),
    pub start_sets: Vec<StartSet>,
    /// Goals drawn uniformly (never the same twice in a row); empty: sampled in free space.
    pub goals: Vec<Vec2>,
    /// Each robot's first goal is the one of these in its free region (Env1: (0, 0)).
    pub first_goals: Vec<Vec2>,
}

/// Loads a TOML map (`.toml`) or a bare ROS map_server YAML (`.yaml` / `.yml`).
pub fn load(path: impl AsRef<Path>) -> Result<Map, MapError> {
    let path = path.as_ref();
    match path.extension().and_then(|e| e.to_str()) {
        Some("toml") => toml_format::load(path),
        Some("yaml") | Some("yml") => ros::load_map(path),
        _ => Err(MapError::new(
            path,
            "file",
            "unknown map type: accepted are a TOML map (.toml) or a ROS map_server YAML (.yaml, .yml)",
        )),
    }
}

impl Map {
    /// Is `p` inside a wall (or outside a ROS grid)?
    pub fn is_solid(&self, p: Vec2) -> bool {
        self.solids.iter().any(|poly| point_in_polygon(p, poly))
            || self.grid.as_ref().is_some_and(|g| g.is_solid(p))
    }

    /// Distance from `p` to the nearest wall edge (brute force; for checks, not the hot loop).
    pub fn clearance(&self, p: Vec2) -> f32 {
        self.walls
            .iter()
            .map(|s| point_segment_dist2(p, s))
            .fold(f32::INFINITY, f32::min)
            .sqrt()
    }

    /// The start set called `name`, or the `index`-th one.
    pub fn start_set(&self, which: &str) -> Option<&StartSet> {
        self.start_sets
            .iter()
            .find(|s| s.name == which)
            .or_else(|| {
                which
                    .parse::<usize>()
                    .ok()
                    .and_then(|i| self.start_sets.get(i))
            })
    }

    /// This map repeated `k` x `k` times side by side (one bounds-width apart), with
    /// starts and goals copied into every tile. For scaling benchmarks: the robot
    /// density stays that of the original when robots fill the starts.
    /// Start set poses are ordered tile by tile.
    pub fn tiled(&self, k: usize) -> Map {
        let k = k.max(1);
        let size = self.bounds.1 - self.bounds.0;
        let offsets: Vec<Vec2> = (0..k)
            .flat_map(|j| (0..k).map(move |i| v2(i as f32 * size.x, j as f32 * size.y)))
            .collect();
        let mut m = self.clone();
        m.name = format!("{}x{}", self.name, k);
        m.walls = offsets
            .iter()
            .flat_map(|o| {
                self.walls
                    .iter()
                    .map(move |s| Segment::new(s.a + *o, s.b + *o))
            })
            .collect();
        m.solids = offsets
            .iter()
            .flat_map(|o| {
                self.solids
                    .iter()
                    .map(move |p| p.iter().map(|q| *q + *o).collect())
            })
            .collect();
        // A ROS grid is tiled through its outline edges only (in `walls`).
        m.grid = None;
        m.bounds = (
            self.bounds.0,
            self.bounds.0 + v2(size.x * k as f32, size.y * k as f32),
        );
        m.start_sets = self
            .start_sets
            .iter()
            .map(|s| StartSet {
                name: s.name.clone(),
                poses: offsets
                    .iter()
                    .flat_map(|o| {
                        s.poses
                            .iter()
                            .map(move |p| Pose::new(p.x + o.x, p.y + o.y, p.yaw))
                    })
                    .collect(),
                goals: offsets
                    .iter()
                    .flat_map(|o| s.goals.iter().map(move |g| *g + *o))
                    .collect(),
            })
            .collect();
        let rep = |v: &[Vec2]| -> Vec<Vec2> {
            offsets
                .iter()
                .flat_map(|o| v.iter().map(move |g| *g + *o))
                .collect()
        };
        m.goals = rep(&self.goals);
        m.first_goals = rep(&self.first_goals);
        m
    }
}

/// Bounding box of points; None when empty.
pub(crate) fn bbox(points: impl Iterator<Item = Vec2>) -> Option<(Vec2, Vec2)> {
    points.fold(None, |acc, p| match acc {
        None => Some((p, p)),
        Some((lo, hi)) => Some((lo.min(p), hi.max(p))),
    })
}

/// Edges of a closed polygon.
pub(crate) fn polygon_edges(poly: &[Vec2]) -> impl Iterator<Item = Segment> + '_ {
    (0..poly.len()).map(move |i| Segment::new(poly[i], poly[(i + 1) % poly.len()]))
}
