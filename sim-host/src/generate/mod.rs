//! Generated worlds (docs/maps.md, "Generated worlds"): buildings of a given kind and size drawn
//! from a seed, so a shared policy can be trained on many maps instead of the paper's two.
//!
//! A world is drawn on a 0.05 m cell grid ([`grid`]): outer walls 0.15 m thick around the
//! `width` x `height` m box with its lower-left corner at the origin, and inside it one of the
//! kinds ([`Kind`]). Starts and goals are then placed in the free space the sim sees
//! ([`FreeSpace`] with the sim's default collision distance), at least [`CLEARANCE`] from any
//! wall and all in the one connected region with the most room, so every goal is reachable from
//! every start. The world is then written as a TOML map and parsed back: the in-memory [`Map`]
//! is exactly what loading the written file gives. Same spec, same bytes.

mod clutter;
mod corridors;
pub mod grid;
mod hall;
mod mixed;
mod rooms;
pub mod schedule;
mod write;

pub use schedule::{GeneratorConfig, WorldSchedule};

use crate::body::Pose;
use crate::free_space::FreeSpace;
use crate::geometry::{v2, Vec2};
use crate::map::{toml_format, Map};
use crate::rng::Rng;
use crate::wall_index::{WallIndex, WALL_CELL};
use grid::{cells, CRect, Grid, CELL, WALL};
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Smallest and largest world side (m).
pub const MIN_SIZE: f32 = 4.0;
pub const MAX_SIZE: f32 = 30.0;
/// Starts and goals are at least this far from any wall (m; above the sim's default
/// `spawn_clearance`, 0.3 m).
pub const CLEARANCE: f32 = 0.35;
/// The free space starts and goals must share is that of a robot this close to walls
/// (the sim's default `collision_distance`, docs/paper-facts.md#episodes: 0.18 m).
pub const PASSABLE: f32 = 0.18;
/// Least distance between two starts (the sim's default `spawn_separation` 0.6 m, plus margin).
const START_SEPARATION: f32 = 0.8;
/// Least distance between two goals, and between a goal and a start (m).
const GOAL_SEPARATION: f32 = 1.0;
/// RNG stream kinds (see [`Rng::stream`]).
const STREAM_LAYOUT: u64 = 101;
const STREAM_PLACE: u64 = 102;
/// Layouts tried (each from its own stream) before giving up.
const ATTEMPTS: u64 = 8;

/// What kind of building.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, Default)]
#[serde(rename_all = "snake_case")]
pub enum Kind {
    /// Rooms with doors (0.7-1.2 m).
    Rooms,
    /// A maze of corridors 0.7-1.4 m wide with dead ends and alcoves.
    Corridors,
    /// An open room with boxes, pillars and U-shaped pockets, gaps of 0.7 m or more.
    Clutter,
    /// One open hall: a row of pockets on one side, pillars in big halls.
    Hall,
    /// Zones of different kinds joined by doors.
    #[default]
    Mixed,
}

impl Kind {
    pub const ALL: [Kind; 5] = [
        Kind::Rooms,
        Kind::Corridors,
        Kind::Clutter,
        Kind::Hall,
        Kind::Mixed,
    ];

    /// The config / command-line spelling (as serde writes it).
    pub fn name(self) -> &'static str {
        match self {
            Kind::Rooms => "rooms",
            Kind::Corridors => "corridors",
            Kind::Clutter => "clutter",
            Kind::Hall => "hall",
            Kind::Mixed => "mixed",
        }
    }
}

impl core::str::FromStr for Kind {
    type Err = String;
    fn from_str(s: &str) -> Result<Kind, String> {
        Kind::ALL
            .into_iter()
            .find(|k| k.name() == s)
            .ok_or_else(|| {
                format!("{s:?}: accepted kinds are rooms, corridors, clutter, hall, mixed")
            })
    }
}

/// One world to generate.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GenSpec {
    pub kind: Kind,
    /// Outer size in metres (walls included), each in [`MIN_SIZE`, `MAX_SIZE`].
    pub width: f32,
    pub height: f32,
    pub seed: u64,
}

#[derive(Debug, thiserror::Error)]
pub enum GenError {
    #[error("{field}: {value} m is outside the accepted world sizes ({min} to {max} m)", min = MIN_SIZE, max = MAX_SIZE)]
    Size { field: &'static str, value: f32 },
    #[error("{0}: no room for starts and goals in {n} layouts (try another seed or a larger size)", n = ATTEMPTS)]
    NoRoom(String),
    #[error("{}: {message}", path.display())]
    Write { path: PathBuf, message: String },
    /// The writer wrote a map its own parser rejects (a bug in the generator).
    #[error("generated map does not parse: {0}")]
    Parse(#[from] crate::map::MapError),
}

impl GenSpec {
    pub fn validate(&self) -> Result<(), GenError> {
        for (field, value) in [("width", self.width), ("height", self.height)] {
            if !(value.is_finite() && (MIN_SIZE..=MAX_SIZE).contains(&value)) {
                return Err(GenError::Size { field, value });
            }
        }
        Ok(())
    }

    /// The map's name: `KIND-WxH-sSEED`.
    pub fn name(&self) -> String {
        let m = metres;
        format!(
            "{}-{}x{}-s{}",
            self.kind.name(),
            m(self.width),
            m(self.height),
            self.seed
        )
    }
}

/// A size to the centimetre, without trailing zeros (`12`, `8.35`).
fn metres(v: f32) -> String {
    let t = format!("{v:.2}");
    t.trim_end_matches('0').trim_end_matches('.').to_string()
}

/// A generated world: the map, and what its two file formats are written from.
#[derive(Debug, Clone)]
pub struct Generated {
    pub spec: GenSpec,
    pub map: Map,
    grid: Grid,
    toml: String,
}

impl Generated {
    /// The world as a TOML map (docs/maps.md), starts and goals included.
    pub fn toml(&self) -> &str {
        &self.toml
    }

    /// Writes the world to `out`: a TOML map (`.toml`), or a ROS map_server YAML and its PGM
    /// (`.yaml` / `.yml`; geometry only). Returns the files written.
    pub fn write(&self, out: &Path) -> Result<Vec<PathBuf>, GenError> {
        write::write(self, out)
    }
}

/// Carves the free space of `kind` into `area` (all solid on entry).
fn carve_kind(kind: Kind, g: &mut Grid, area: CRect, rng: &mut Rng) {
    match kind {
        Kind::Rooms => rooms::carve(g, area, rng),
        Kind::Corridors => corridors::carve(g, area, rng),
        Kind::Clutter => clutter::carve(g, area, rng),
        Kind::Hall => hall::carve(g, area, rng),
        Kind::Mixed => mixed::carve(g, area, rng),
    }
}

/// Generates the world `spec` describes.
pub fn generate(spec: &GenSpec) -> Result<Generated, GenError> {
    spec.validate()?;
    let (w, h) = (cells(spec.width), cells(spec.height));
    for attempt in 0..ATTEMPTS {
        let mut g = Grid::new(w as usize, h as usize);
        let mut rng = Rng::stream(spec.seed, STREAM_LAYOUT, attempt);
        carve_kind(
            spec.kind,
            &mut g,
            CRect::new(WALL, WALL, w - WALL, h - WALL),
            &mut rng,
        );
        let rects = g.solid_rects();
        let geometry = write::toml_text(spec, &rects, &[], &[]);
        let map = parse(spec, &geometry)?;
        let mut rng = Rng::stream(spec.seed, STREAM_PLACE, attempt);
        if let Some((starts, goals)) = place(&map, &g, &mut rng) {
            let toml = write::toml_text(spec, &rects, &starts, &goals);
            let map = parse(spec, &toml)?;
            return Ok(Generated {
                spec: *spec,
                map,
                grid: g,
                toml,
            });
        }
    }
    Err(GenError::NoRoom(spec.name()))
}

/// The map of `spec` (see [`generate`]).
pub fn generate_map(spec: &GenSpec) -> Result<Map, GenError> {
    generate(spec).map(|g| g.map)
}

/// Parses text the writer made: the map the written file will load as.
fn parse(spec: &GenSpec, text: &str) -> Result<Map, GenError> {
    let source = PathBuf::from(format!("generated:{}", spec.name()));
    Ok(toml_format::parse(&source, text)?)
}

/// How many starts and goals a world of `m2` square metres gets.
fn counts(m2: f32) -> (usize, usize) {
    (
        ((m2 / 6.0) as usize).clamp(4, 16),
        ((m2 / 4.0) as usize).clamp(4, 24),
    )
}

/// Starts and goals in the free region with the most room; None when fewer than one start or
/// two goals fit.
fn place(map: &Map, g: &Grid, rng: &mut Rng) -> Option<(Vec<Pose>, Vec<Vec2>)> {
    let walls = WallIndex::new(&map.walls, map.bounds, WALL_CELL);
    let free = FreeSpace::new(map, &walls, PASSABLE, CLEARANCE);
    // Free-space cells of a region that lie in solid (inside a thick block) do not count.
    let open = |p: Vec2| !g.is_solid((p.x / CELL) as i32, (p.y / CELL) as i32);
    let mut room: std::collections::BTreeMap<u32, usize> = Default::default();
    let step = crate::free_space::FREE_CELL;
    let (nx, ny) = (
        (map.bounds.1.x / step) as usize,
        (map.bounds.1.y / step) as usize,
    );
    for j in 0..ny {
        for i in 0..nx {
            let p = v2((i as f32 + 0.5) * step, (j as f32 + 0.5) * step);
            if let Some(r) = free.region(p).filter(|_| open(p)) {
                if walls.nearest_within2(p, CLEARANCE) >= CLEARANCE * CLEARANCE {
                    *room.entry(r).or_default() += 1;
                }
            }
        }
    }
    let region = room
        .iter()
        .max_by_key(|(&r, &n)| (n, std::cmp::Reverse(r)))
        .map(|(&r, _)| r)?;
    let (n_starts, n_goals) = counts(map.bounds.1.x * map.bounds.1.y);
    let round = |v: f32| (v * 1000.0).round() / 1000.0;
    let mut starts: Vec<Pose> = Vec::new();
    for _ in 0..n_starts * 100 {
        if starts.len() >= n_starts {
            break;
        }
        let p = free.sample(rng, &[region])?;
        let yaw = round(rng.range_f32(-std::f32::consts::PI, std::f32::consts::PI));
        if open(p)
            && starts
                .iter()
                .all(|s| v2(s.x, s.y).dist(p) >= START_SEPARATION)
        {
            starts.push(Pose::new(round(p.x), round(p.y), yaw));
        }
    }
    let mut goals: Vec<Vec2> = Vec::new();
    for _ in 0..n_goals * 100 {
        if goals.len() >= n_goals {
            break;
        }
        let p = free.sample(rng, &[region])?;
        if open(p)
            && goals.iter().all(|q| q.dist(p) >= GOAL_SEPARATION)
            && starts
                .iter()
                .all(|s| v2(s.x, s.y).dist(p) >= GOAL_SEPARATION)
        {
            goals.push(v2(round(p.x), round(p.y)));
        }
    }
    (!starts.is_empty() && goals.len() >= 2).then_some((starts, goals))
}

#[cfg(test)]
mod tests;
