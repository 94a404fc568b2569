//! Phase 1 of the paper (Sec. III-C): the 2D global map built in the cloud from every robot's
//! beams and poses, sent to the robots as [`MapTile`]s (Algorithm 2, line 16) and exportable as a
//! ROS `map_server` YAML + PGM pair.
//!
//! Cell `(i, j)` of the global grid covers `[i*CELL, (i+1)*CELL) x [j*CELL, (j+1)*CELL)` metres in
//! the world frame (so cell 0 starts at the world origin and indices may be negative). The grid is
//! stored sparsely as square tiles of [`TILE_CELLS`] cells, the same tiles that go on the wire:
//! tile `(tx, ty)` has its lower-left cell at global index `(tx*TILE_CELLS, ty*TILE_CELLS)`.
//!
//! Per beam (Phase 1, lines 8-18): every cell the ray crosses gets `c_f` added to its free
//! counter; the end cell, when the beam hit something (range below the maximum), gets `c_o`
//! added to its occupied counter and `c_t` to its temporary counter, which decays by one per
//! map update (so moving obstacles, other robots, fade). Lines 20-21: a cell is occupied when
//! `occupied / free > occupied_ratio`, free when `free >= 1`, unknown otherwise.

use serde::{Deserialize, Serialize};
use shared::{Cell, MapTile, Pose2, N_BEAMS, TILE_BYTES, TILE_CELLS};
use std::collections::BTreeMap;
use std::io::Write;
use std::path::Path;

/// Parameters of Phase 1 (docs/paper-facts.md#phase-1-map). The cell size, the counters' steps and
/// the occupied ratio are the robots' (`[agent.map]`) and the range is the lidar's (`sim.lidar.range`):
/// the config fills them in ([`MapConfig::follow`]), so the map the robots receive is in their own
/// cells. Only `temporary_as_occupied` is a `[map.phase1]` key.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MapConfig {
    /// Side of one grid cell in metres (docs/paper-facts.md#phase-1-map: 0.075 m).
    #[serde(skip)]
    pub cell_m: f32,
    /// Free-space increment c_f per crossed cell (Phase 1, line 16; docs/paper-facts.md#phase-1-map: 1).
    #[serde(skip)]
    pub c_f: u32,
    /// Occupied increment c_o for the end cell of a beam that hit (Phase 1, line 14; docs/paper-facts.md#phase-1-map: 50).
    #[serde(skip)]
    pub c_o: u32,
    /// Temporary-occupancy increment c_t for the end cell (Phase 1, line 5; docs/paper-facts.md#phase-1-map: 8),
    /// decaying by 1 per map update.
    #[serde(skip)]
    pub c_t: u32,
    /// A cell is occupied when occupied/free exceeds this (Phase 1, line 21; docs/paper-facts.md#phase-1-map: 7).
    #[serde(skip)]
    pub occupied_ratio: f32,
    /// Maximum lidar range in metres: a beam at or beyond it hit nothing (docs/paper-facts.md#lidar: 3.5 m).
    #[serde(skip)]
    pub max_range_m: f32,
    /// Angle between beams in radians, beam k at k * this from the heading, CCW (15 degrees).
    #[serde(skip)]
    pub beam_step_rad: f32,
    /// Also report cells whose temporary counter is still positive as occupied. Off by default:
    /// the paper's lines 20-21 classify by the occupied/free ratio only.
    pub temporary_as_occupied: bool,
}

impl MapConfig {
    /// Takes the robots' Phase 1 constants and the lidar's range (one definition each).
    pub fn follow(&mut self, robot: &agent_core::config::MapConfig, lidar_range_m: f32) {
        self.cell_m = robot.cell_m;
        self.c_f = u32::from(robot.c_f);
        self.c_o = u32::from(robot.c_o);
        self.c_t = u32::from(robot.c_t);
        self.occupied_ratio = f32::from(robot.occ_ratio);
        self.max_range_m = lidar_range_m;
    }
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            cell_m: 0.075,
            c_f: 1,
            c_o: 50,
            c_t: 8,
            occupied_ratio: 7.0,
            max_range_m: 3.5,
            beam_step_rad: 15f32.to_radians(),
            temporary_as_occupied: false,
        }
    }
}

/// Counters of one tile, row-major from its lower-left cell.
#[derive(Clone)]
struct Tile {
    free: Vec<u32>,
    occ: Vec<u32>,
    temp: Vec<u8>,
}

impl Tile {
    fn new() -> Tile {
        let n = TILE_CELLS * TILE_CELLS;
        Tile {
            free: vec![0; n],
            occ: vec![0; n],
            temp: vec![0; n],
        }
    }
}

/// The cloud's global occupancy map (Phase 1).
pub struct GlobalMap {
    cfg: MapConfig,
    tiles: BTreeMap<(i32, i32), Tile>,
    /// Incremented by every [`GlobalMap::update`]: the version carried by the tiles.
    version: u32,
    /// Cells whose temporary counter is positive (so decay does not scan the whole map).
    temp_cells: Vec<(i32, i32)>,
}

/// Rows of the in-memory snapshot of a cell (for tests and export).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Counters {
    pub free: u32,
    pub occupied: u32,
    pub temporary: u8,
}

/// Tile `(tx, ty)` (lower-left cell at global index `(tx, ty) * TILE_CELLS`) packed for the wire,
/// 2 bits per cell, LSB first; `cell(i)` is the state of cell `i`, row-major from the lower left.
pub fn pack_tile(version: u32, tile: (i32, i32), cell: impl Fn(usize) -> Cell) -> MapTile {
    let mut cells: heapless::Vec<u8, TILE_BYTES> = heapless::Vec::new();
    let mut byte = 0u8;
    for i in 0..TILE_CELLS * TILE_CELLS {
        byte |= (cell(i) as u8) << ((i % 4) * 2);
        if i % 4 == 3 {
            // TILE_BYTES = TILE_CELLS^2 / 4, so this never overflows.
            let _ = cells.push(byte);
            byte = 0;
        }
    }
    MapTile {
        version,
        origin_x: clamp_i16(tile.0 * TILE_CELLS as i32),
        origin_y: clamp_i16(tile.1 * TILE_CELLS as i32),
        width: TILE_CELLS as u8,
        height: TILE_CELLS as u8,
        cells,
    }
}

fn tile_of(c: i32) -> (i32, usize) {
    let t = c.div_euclid(TILE_CELLS as i32);
    (t, c.rem_euclid(TILE_CELLS as i32) as usize)
}

impl GlobalMap {
    pub fn new(cfg: MapConfig) -> GlobalMap {
        GlobalMap {
            cfg,
            tiles: BTreeMap::new(),
            version: 0,
            temp_cells: Vec::new(),
        }
    }

    /// Forgets every cell (a new world); the version goes on counting.
    pub fn clear(&mut self) {
        self.tiles.clear();
        self.temp_cells.clear();
    }

    pub fn config(&self) -> &MapConfig {
        &self.cfg
    }

    /// Number of updates so far (the version of the tiles [`GlobalMap::tiles`] returns).
    pub fn version(&self) -> u32 {
        self.version
    }

    /// Global cell index of a world coordinate.
    pub fn cell_index(&self, x: f32) -> i32 {
        (x / self.cfg.cell_m).floor() as i32
    }

    fn counters_mut(&mut self, cx: i32, cy: i32) -> (&mut u32, &mut u32, &mut u8) {
        let (tx, lx) = tile_of(cx);
        let (ty, ly) = tile_of(cy);
        let t = self.tiles.entry((tx, ty)).or_insert_with(Tile::new);
        let i = ly * TILE_CELLS + lx;
        let Tile { free, occ, temp } = t;
        (&mut free[i], &mut occ[i], &mut temp[i])
    }

    /// The counters of cell (cx, cy); zeros for a cell never seen.
    pub fn counters(&self, cx: i32, cy: i32) -> Counters {
        let (tx, lx) = tile_of(cx);
        let (ty, ly) = tile_of(cy);
        match self.tiles.get(&(tx, ty)) {
            Some(t) => {
                let i = ly * TILE_CELLS + lx;
                Counters {
                    free: t.free[i],
                    occupied: t.occ[i],
                    temporary: t.temp[i],
                }
            }
            None => Counters {
                free: 0,
                occupied: 0,
                temporary: 0,
            },
        }
    }

    /// Classification of a cell (Phase 1, lines 20-21).
    pub fn cell(&self, cx: i32, cy: i32) -> Cell {
        classify(&self.cfg, self.counters(cx, cy))
    }

    /// One map update (Algorithm 2, line 6: "Call Phase 1") with the scans of every robot in
    /// this step: decays the temporary counters, then integrates every scan.
    /// Non-finite poses are skipped (validated transitions never carry them).
    pub fn update<'a>(&mut self, scans: impl IntoIterator<Item = (&'a Pose2, &'a [u16; N_BEAMS])>) {
        self.version = self.version.wrapping_add(1);
        self.decay();
        for (pose, ranges_mm) in scans {
            self.integrate_scan(pose, ranges_mm);
        }
    }

    fn decay(&mut self) {
        let cells = std::mem::take(&mut self.temp_cells);
        let mut keep = Vec::with_capacity(cells.len());
        for (cx, cy) in cells {
            let (_, _, t) = self.counters_mut(cx, cy);
            *t = t.saturating_sub(1);
            if *t > 0 {
                keep.push((cx, cy));
            }
        }
        self.temp_cells = keep;
    }

    /// Adds one lidar scan taken at `pose` (ranges in millimetres, beam k at k * beam_step CCW).
    pub fn integrate_scan(&mut self, pose: &Pose2, ranges_mm: &[u16; N_BEAMS]) {
        if !pose.is_finite() {
            return;
        }
        for (k, &mm) in ranges_mm.iter().enumerate() {
            let range = (mm as f32 / 1000.0).min(self.cfg.max_range_m);
            let hit = range < self.cfg.max_range_m - 1e-3;
            let a = pose.yaw + k as f32 * self.cfg.beam_step_rad;
            self.integrate_beam(pose.x, pose.y, a, range, hit);
        }
    }

    /// Phase 1, lines 9-18 for one beam: a grid traversal (Amanatides-Woo) from the sensor to the
    /// beam's end; the crossed cells get c_f, the end cell c_o and c_t when the beam hit.
    fn integrate_beam(&mut self, x0: f32, y0: f32, angle: f32, range: f32, hit: bool) {
        let cell = self.cfg.cell_m;
        let (dx, dy) = (angle.cos(), angle.sin());
        let (x1, y1) = (x0 + dx * range, y0 + dy * range);
        let (mut cx, mut cy) = (self.cell_index(x0), self.cell_index(y0));
        let (ex, ey) = (self.cell_index(x1), self.cell_index(y1));
        let step_x: i32 = if dx > 0.0 { 1 } else { -1 };
        let step_y: i32 = if dy > 0.0 { 1 } else { -1 };
        let next_boundary = |c: i32, step: i32| (c + (step > 0) as i32) as f32 * cell;
        let mut t_max_x = if dx.abs() < 1e-9 {
            f32::INFINITY
        } else {
            (next_boundary(cx, step_x) - x0) / dx
        };
        let mut t_max_y = if dy.abs() < 1e-9 {
            f32::INFINITY
        } else {
            (next_boundary(cy, step_y) - y0) / dy
        };
        let t_dx = if dx.abs() < 1e-9 {
            f32::INFINITY
        } else {
            cell / dx.abs()
        };
        let t_dy = if dy.abs() < 1e-9 {
            f32::INFINITY
        } else {
            cell / dy.abs()
        };
        // A beam of 3.5 m crosses at most ~2 * 3.5 / 0.075 + 2 cells; bound the loop regardless.
        let max_cells = (2.0 * range / cell) as usize + 4;
        let (c_f, c_o, c_t) = (self.cfg.c_f, self.cfg.c_o, self.cfg.c_t.min(255) as u8);
        for _ in 0..max_cells {
            if (cx, cy) == (ex, ey) {
                break;
            }
            let (f, _, _) = self.counters_mut(cx, cy);
            *f = f.saturating_add(c_f);
            if t_max_x < t_max_y {
                if t_max_x > range {
                    break;
                }
                cx += step_x;
                t_max_x += t_dx;
            } else {
                if t_max_y > range {
                    break;
                }
                cy += step_y;
                t_max_y += t_dy;
            }
        }
        // The end cell of the beam (Phase 1, line 13).
        let (f, o, t) = self.counters_mut(ex, ey);
        if hit {
            *o = o.saturating_add(c_o);
            let was = *t;
            *t = t.saturating_add(c_t);
            if was == 0 && *t > 0 {
                self.temp_cells.push((ex, ey));
            }
        } else {
            *f = f.saturating_add(c_f);
        }
    }

    /// Every tile seen so far, packed for the wire (2 bits per cell, LSB first).
    pub fn tiles(&self) -> Vec<MapTile> {
        self.tiles
            .iter()
            .map(|(&(tx, ty), t)| {
                pack_tile(self.version, (tx, ty), |i| {
                    classify(
                        &self.cfg,
                        Counters {
                            free: t.free[i],
                            occupied: t.occ[i],
                            temporary: t.temp[i],
                        },
                    )
                })
            })
            .collect()
    }

    /// Bounds (inclusive) of the cells seen so far, `None` for an empty map.
    pub fn bounds(&self) -> Option<(i32, i32, i32, i32)> {
        let mut b: Option<(i32, i32, i32, i32)> = None;
        for (&(tx, ty), t) in &self.tiles {
            for i in 0..TILE_CELLS * TILE_CELLS {
                if t.free[i] == 0 && t.occ[i] == 0 {
                    continue;
                }
                let cx = tx * TILE_CELLS as i32 + (i % TILE_CELLS) as i32;
                let cy = ty * TILE_CELLS as i32 + (i / TILE_CELLS) as i32;
                b = Some(match b {
                    None => (cx, cy, cx, cy),
                    Some((a, b2, c, d)) => (a.min(cx), b2.min(cy), c.max(cx), d.max(cy)),
                });
            }
        }
        b
    }

    /// Writes `<stem>.pgm` and `<stem>.yaml` (ROS map_server format) into `dir`, atomically.
    /// Occupied cells are 0 (black), free 254, unknown 205, as map_server's trinary mode reads.
    pub fn export_ros(&self, dir: &Path, stem: &str) -> anyhow::Result<()> {
        let (x0, y0, x1, y1) = self.bounds().unwrap_or((0, 0, 0, 0));
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let mut pgm = format!("P5\n# CMA-SA&CC Phase 1 map\n{w} {h}\n255\n").into_bytes();
        // PGM rows go from the top (largest y) down.
        for row in 0..h {
            let cy = y1 - row as i32;
            for col in 0..w {
                pgm.push(match self.cell(x0 + col as i32, cy) {
                    Cell::Occupied => 0,
                    Cell::Free => 254,
                    Cell::Unknown => 205,
                });
            }
        }
        let cell = self.cfg.cell_m;
        let yaml = format!(
            "image: {stem}.pgm\nresolution: {cell}\norigin: [{}, {}, 0.0]\nnegate: 0\n\
             occupied_thresh: 0.65\nfree_thresh: 0.196\nmode: trinary\n",
            x0 as f32 * cell,
            y0 as f32 * cell
        );
        std::fs::create_dir_all(dir)?;
        crate::run_dir::write_atomic(&dir.join(format!("{stem}.pgm")), &pgm)?;
        crate::run_dir::write_atomic(&dir.join(format!("{stem}.yaml")), yaml.as_bytes())?;
        Ok(())
    }

    /// Serialises the counters (for checkpoints): little-endian tiles.
    pub fn save(&self, path: &Path) -> anyhow::Result<()> {
        let mut out = Vec::new();
        out.write_all(b"CMAMAP1\n")?;
        out.write_all(&self.version.to_le_bytes())?;
        out.write_all(&(self.tiles.len() as u32).to_le_bytes())?;
        for (&(tx, ty), t) in &self.tiles {
            out.write_all(&tx.to_le_bytes())?;
            out.write_all(&ty.to_le_bytes())?;
            for v in &t.free {
                out.write_all(&v.to_le_bytes())?;
            }
            for v in &t.occ {
                out.write_all(&v.to_le_bytes())?;
            }
            out.write_all(&t.temp)?;
        }
        crate::run_dir::write_atomic(path, &out)
    }

    /// Loads counters written by [`GlobalMap::save`].
    pub fn load(cfg: MapConfig, path: &Path) -> anyhow::Result<GlobalMap> {
        let data = std::fs::read(path)?;
        let mut r = Reader {
            data: &data,
            pos: 0,
        };
        anyhow::ensure!(
            r.take(8)? == b"CMAMAP1\n",
            "{}: not a global map file",
            path.display()
        );
        let version = r.u32()?;
        let n = r.u32()? as usize;
        let mut map = GlobalMap::new(cfg);
        map.version = version;
        let cells = TILE_CELLS * TILE_CELLS;
        for _ in 0..n {
            let tx = r.u32()? as i32;
            let ty = r.u32()? as i32;
            let mut t = Tile::new();
            for v in t.free.iter_mut() {
                *v = r.u32()?;
            }
            for v in t.occ.iter_mut() {
                *v = r.u32()?;
            }
            t.temp.copy_from_slice(r.take(cells)?);
            for (i, &v) in t.temp.iter().enumerate() {
                if v > 0 {
                    let cx = tx * TILE_CELLS as i32 + (i % TILE_CELLS) as i32;
                    let cy = ty * TILE_CELLS as i32 + (i / TILE_CELLS) as i32;
                    map.temp_cells.push((cx, cy));
                }
            }
            map.tiles.insert((tx, ty), t);
        }
        Ok(map)
    }
}

struct Reader<'a> {
    data: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> anyhow::Result<&'a [u8]> {
        let s = self
            .data
            .get(self.pos..self.pos + n)
            .ok_or_else(|| anyhow::anyhow!("global map file is truncated"))?;
        self.pos += n;
        Ok(s)
    }
    fn u32(&mut self) -> anyhow::Result<u32> {
        let b = self.take(4)?;
        Ok(u32::from_le_bytes([b[0], b[1], b[2], b[3]]))
    }
}

fn clamp_i16(v: i32) -> i16 {
    v.clamp(i16::MIN as i32, i16::MAX as i32) as i16
}

/// Phase 1, lines 20-21.
fn classify(cfg: &MapConfig, c: Counters) -> Cell {
    if cfg.temporary_as_occupied && c.temporary > 0 {
        return Cell::Occupied;
    }
    if c.occupied > 0 && c.occupied as f32 > cfg.occupied_ratio * c.free as f32 {
        Cell::Occupied
    } else if c.free >= 1 {
        Cell::Free
    } else {
        Cell::Unknown
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn scan_all(mm: u16) -> [u16; N_BEAMS] {
        [mm; N_BEAMS]
    }

    #[test]
    fn a_beam_marks_crossed_cells_free_and_the_end_occupied() {
        let mut m = GlobalMap::new(MapConfig::default());
        // Robot at the centre of cell (0,0) facing +x; only beam 0 hits at 1.0 m, others max.
        let mut r = scan_all(3500);
        r[0] = 1000;
        let pose = Pose2 {
            x: 0.0375,
            y: 0.0375,
            yaw: 0.0,
        };
        m.update([(&pose, &r)]);
        let end = m.cell_index(0.0375 + 1.0);
        assert_eq!(end, 13);
        // Every beam starts in the robot's cell; beams 1 and 23 (+-15 deg) leave row 0 by cell 2.
        assert_eq!(m.counters(0, 0).free, 24);
        for cx in 3..end {
            assert_eq!(m.counters(cx, 0).free, 1, "cell {cx}");
        }
        let c = m.counters(end, 0);
        assert_eq!((c.occupied, c.temporary), (50, 8));
        assert_eq!(m.cell(end, 0), Cell::Occupied);
        assert_eq!(m.cell(5, 0), Cell::Free);
        assert_eq!(m.cell(end + 1, 0), Cell::Unknown);
    }

    #[test]
    fn occupied_needs_ratio_above_seven() {
        let cfg = MapConfig::default();
        // 50 / 7 = 7.14: seven free marks keep it occupied, eight flip it to free.
        assert_eq!(
            classify(
                &cfg,
                Counters {
                    free: 7,
                    occupied: 50,
                    temporary: 0
                }
            ),
            Cell::Occupied
        );
        assert_eq!(
            classify(
                &cfg,
                Counters {
                    free: 8,
                    occupied: 50,
                    temporary: 0
                }
            ),
            Cell::Free
        );
        assert_eq!(
            classify(
                &cfg,
                Counters {
                    free: 0,
                    occupied: 0,
                    temporary: 0
                }
            ),
            Cell::Unknown
        );
        assert_eq!(
            classify(
                &cfg,
                Counters {
                    free: 1,
                    occupied: 0,
                    temporary: 0
                }
            ),
            Cell::Free
        );
    }

    #[test]
    fn temporary_counter_decays_by_one_per_update() {
        let mut m = GlobalMap::new(MapConfig::default());
        let mut r = scan_all(3500);
        r[0] = 500;
        let pose = Pose2 {
            x: 0.01,
            y: 0.01,
            yaw: 0.0,
        };
        m.update([(&pose, &r)]);
        let e = m.cell_index(0.51);
        assert_eq!(m.counters(e, 0).temporary, 8);
        for k in 1..=8u8 {
            m.update(std::iter::empty());
            assert_eq!(m.counters(e, 0).temporary, 8 - k);
        }
        m.update(std::iter::empty());
        assert_eq!(m.counters(e, 0).temporary, 0);
        assert_eq!(m.version(), 10);
    }

    #[test]
    fn negative_coordinates_and_diagonal_beams_work() {
        let mut m = GlobalMap::new(MapConfig::default());
        let mut r = scan_all(3500);
        r[9] = 1500; // 135 degrees
        let pose = Pose2 {
            x: -0.3,
            y: -0.2,
            yaw: 0.0,
        };
        m.update([(&pose, &r)]);
        let a = 135f32.to_radians();
        let (ex, ey) = (
            m.cell_index(-0.3 + 1.5 * a.cos()),
            m.cell_index(-0.2 + 1.5 * a.sin()),
        );
        assert_eq!(m.cell(ex, ey), Cell::Occupied);
        assert_eq!(m.cell(m.cell_index(-0.3), m.cell_index(-0.2)), Cell::Free);
        assert!(m.tiles.len() >= 2, "beams cross into negative tiles");
    }

    #[test]
    fn tiles_pack_the_same_cells_as_the_map() {
        let mut m = GlobalMap::new(MapConfig::default());
        let mut r = scan_all(3500);
        for (k, v) in r.iter_mut().enumerate() {
            *v = 600 + 37 * k as u16;
        }
        let pose = Pose2 {
            x: 0.4,
            y: -0.1,
            yaw: 0.3,
        };
        m.update([(&pose, &r)]);
        let tiles = m.tiles();
        assert!(!tiles.is_empty());
        let mut checked = 0;
        for t in &tiles {
            assert!(t.validate());
            assert_eq!(t.version, 1);
            for cy in 0..t.height as usize {
                for cx in 0..t.width as usize {
                    let g = m.cell(t.origin_x as i32 + cx as i32, t.origin_y as i32 + cy as i32);
                    assert_eq!(t.cell(cx, cy), Some(g));
                    checked += (g != Cell::Unknown) as usize;
                }
            }
        }
        assert!(checked > 100);
        // A tile fits one wire frame.
        let key = shared::AuthKey::new([7; 32]);
        let mut buf = [0u8; shared::MAX_FRAME];
        for t in tiles {
            shared::encode(&shared::Message::MapTile(t), 1, 0, &key, &mut buf).unwrap();
        }
    }

    #[test]
    fn export_writes_ros_map_server_files() {
        let mut m = GlobalMap::new(MapConfig::default());
        let pose = Pose2 {
            x: 0.0,
            y: 0.0,
            yaw: 0.0,
        };
        m.update([(&pose, &scan_all(1000))]);
        let dir = tempfile::tempdir().unwrap();
        m.export_ros(dir.path(), "map").unwrap();
        let yaml = std::fs::read_to_string(dir.path().join("map.yaml")).unwrap();
        assert!(yaml.contains("image: map.pgm"));
        assert!(yaml.contains("resolution: 0.075"));
        let pgm = std::fs::read(dir.path().join("map.pgm")).unwrap();
        let (x0, y0, x1, y1) = m.bounds().unwrap();
        let (w, h) = ((x1 - x0 + 1) as usize, (y1 - y0 + 1) as usize);
        let header = format!("P5\n# CMA-SA&CC Phase 1 map\n{w} {h}\n255\n");
        assert!(pgm.starts_with(header.as_bytes()));
        let body = &pgm[header.len()..];
        assert_eq!(body.len(), w * h);
        assert!(body.contains(&0) && body.contains(&254));
        // Ring of radius 1 m: about 27 cells across.
        assert!((25..=30).contains(&w), "width {w}");
    }

    #[test]
    fn save_and_load_round_trip() {
        let mut m = GlobalMap::new(MapConfig::default());
        let pose = Pose2 {
            x: 1.0,
            y: -2.0,
            yaw: 1.0,
        };
        m.update([(&pose, &scan_all(800))]);
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("map.bin");
        m.save(&p).unwrap();
        let l = GlobalMap::load(MapConfig::default(), &p).unwrap();
        assert_eq!(l.version(), m.version());
        assert_eq!(l.tiles(), m.tiles());
        assert_eq!(l.temp_cells.len(), m.temp_cells.len());
        std::fs::write(&p, b"CMAMAP1\n\x01").unwrap();
        assert!(GlobalMap::load(MapConfig::default(), &p).is_err());
    }
}
