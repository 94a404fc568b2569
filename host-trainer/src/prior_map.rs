//! The known map (`map.prior`, `--prior-map on`): the simulated world's geometry rasterised into
//! Phase 1 [`MapTile`]s, sent to the robots instead of the learned Phase 1 map (the same framing,
//! [`crate::broadcast::Broadcaster::send_map`]). A user with a real robot has such a map (a ROS
//! map_server map); with it the robots plan over the whole map (`AdviceConfig::global_plan`,
//! docs/agent-core.md). Deviation from the paper, whose robots know only the learned map.
//!
//! A cell (same indexing as [`crate::global_map`]: cell `(i, j)` covers
//! `[i*cell_m, (i+1)*cell_m) x [j*cell_m, (j+1)*cell_m)`) is occupied when its centre lies in a
//! solid (a thickened TOML wall, or a solid cell of a ROS grid) or a wall edge crosses it; every
//! other cell of the map's bounds is free; cells of a tile outside the bounds are unknown.
//!
//! The tiles are a function of a [`Map`] only, so a world that changes during training is sent
//! again by calling [`prior_tiles`] on the new one (`Trainer::set_prior_map`).

use crate::global_map::pack_tile;
use shared::{AuthKey, Cell, MapTile, TILE_CELLS};
use sim_host::geometry::v2;
use sim_host::map::Map;
use std::collections::BTreeSet;

/// The tiles of `map` at `cell_m` metres per cell, version `version` (row-major tile order).
/// Empty for a map without bounds or a non-positive cell size.
pub fn prior_tiles(map: &Map, cell_m: f32, version: u32) -> Vec<MapTile> {
    if !(cell_m.is_finite() && cell_m > 0.0) {
        return Vec::new();
    }
    let (lo, hi) = map.bounds;
    let cell = |v: f32| (v / cell_m).floor() as i32;
    let (x0, y0, x1, y1) = (cell(lo.x), cell(lo.y), cell(hi.x), cell(hi.y));
    if x1 < x0 || y1 < y0 {
        return Vec::new();
    }
    // Wall edges, sampled at a quarter cell: every cell one crosses.
    let mut edge = BTreeSet::new();
    for s in &map.walls {
        let d = s.b - s.a;
        let n = ((d.x.hypot(d.y) / (0.25 * cell_m)).ceil() as usize).max(1);
        for k in 0..=n {
            let p = s.a + d * (k as f32 / n as f32);
            edge.insert((cell(p.x), cell(p.y)));
        }
    }
    let state = |cx: i32, cy: i32| {
        if cx < x0 || cx > x1 || cy < y0 || cy > y1 {
            return Cell::Unknown;
        }
        let centre = v2((cx as f32 + 0.5) * cell_m, (cy as f32 + 0.5) * cell_m);
        if edge.contains(&(cx, cy)) || map.is_solid(centre) {
            Cell::Occupied
        } else {
            Cell::Free
        }
    };
    let t = TILE_CELLS as i32;
    let mut tiles = Vec::new();
    for ty in y0.div_euclid(t)..=y1.div_euclid(t) {
        for tx in x0.div_euclid(t)..=x1.div_euclid(t) {
            tiles.push(pack_tile(version, (tx, ty), |i| {
                let (lx, ly) = ((i % TILE_CELLS) as i32, (i / TILE_CELLS) as i32);
                state(tx * t + lx, ty * t + ly)
            }));
        }
    }
    tiles
}

/// `map`'s tiles as authenticated envelope frames under `run_id` and `key`, built by the
/// trainer's [`crate::broadcast::Broadcaster::send_map`] (for `eval`, which hands the robots
/// frames instead of a link).
pub fn map_frames(
    map: &Map,
    cell_m: f32,
    run_id: u64,
    key: &AuthKey,
) -> anyhow::Result<Vec<Vec<u8>>> {
    let mut out = transport::mem::Collected::default();
    crate::broadcast::Broadcaster::new(run_id, *key, 0)
        .send_map(prior_tiles(map, cell_m, 0), &mut out)?;
    Ok(out.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn env1() -> Map {
        sim_host::map::load(concat!(env!("CARGO_MANIFEST_DIR"), "/../maps/env1.toml")).unwrap()
    }

    /// Every wall edge's midpoint is an occupied cell, open floor is free, and the tiles cover
    /// the bounds.
    #[test]
    fn tiles_hold_the_walls_and_the_free_floor() {
        let m = env1();
        let c = 0.075;
        let tiles = prior_tiles(&m, c, 7);
        assert!(!tiles.is_empty());
        let at = |p: sim_host::geometry::Vec2| {
            let (cx, cy) = ((p.x / c).floor() as i32, (p.y / c).floor() as i32);
            tiles.iter().find_map(|t| {
                let (lx, ly) = (cx - t.origin_x as i32, cy - t.origin_y as i32);
                (lx >= 0 && ly >= 0)
                    .then(|| t.cell(lx as usize, ly as usize))
                    .flatten()
            })
        };
        for s in &m.walls {
            let mid = s.a + (s.b - s.a) * 0.5;
            assert_eq!(at(mid), Some(Cell::Occupied), "wall at {mid:?}");
        }
        let free = m
            .start_sets
            .iter()
            .flat_map(|s| &s.poses)
            .map(|p| at(v2(p.x, p.y)))
            .filter(|c| *c == Some(Cell::Free))
            .count();
        assert!(free >= 2, "start poses on free cells: {free}");
        assert!(tiles.iter().all(|t| t.version == 7));
        assert!(prior_tiles(&m, 0.0, 0).is_empty());
        // As frames: each decodes under the run's key to one of the tiles.
        let key = AuthKey::new([4; 32]);
        let frames = map_frames(&m, c, 9, &key).unwrap();
        assert_eq!(frames.len(), tiles.len());
        for f in &frames {
            let (_, msg) = shared::decode(f, 9, &key).unwrap();
            assert!(
                matches!(msg, shared::Message::MapTile(t) if tiles.iter().any(|u| u.cells == t.cells))
            );
        }
    }
}
