//! `mixed`: the area cut along its longer side into zones (two from 8 m, three from 18 m; one
//! below 8 m), each zone a different kind, zones joined by one or two doors (0.8-1.0 m) in the
//! 0.15 m wall between them. A door opens onto the free space of both zones: where a zone is
//! rock next to the door (corridors), a channel as wide as the door is dug straight in until it
//! meets free space.

use super::grid::{cells, CRect, Grid, WALL};
use super::Kind;
use crate::rng::Rng;

/// Longest channel dug from a door (m).
const MAX_CHANNEL: f32 = 4.0;

pub(super) fn carve(g: &mut Grid, area: CRect, rng: &mut Rng) {
    let along_x = area.w() >= area.h();
    let len = if along_x { area.w() } else { area.h() };
    let n = if len >= cells(18.0) {
        3
    } else if len >= cells(8.0) {
        2
    } else {
        1
    };
    let mut kinds = [Kind::Rooms, Kind::Corridors, Kind::Clutter, Kind::Hall];
    for i in (1..kinds.len()).rev() {
        kinds.swap(i, rng.below(i + 1));
    }
    // Zone boundaries: equal shares, each cut moved by up to 15 % of a share.
    let share = (len - (n - 1) * WALL) / n;
    let lo = if along_x { area.x0 } else { area.y0 };
    let mut cuts = Vec::new();
    for k in 1..n {
        let jitter = (share * 15 / 100).max(1);
        let c =
            lo + k * share + (k - 1) * WALL + rng.below(2 * jitter as usize + 1) as i32 - jitter;
        cuts.push(c);
    }
    let zone = |a: i32, b: i32| {
        if along_x {
            CRect::new(a, area.y0, b, area.y1)
        } else {
            CRect::new(area.x0, a, area.x1, b)
        }
    };
    let mut from = lo;
    for (k, &kind) in kinds.iter().take(n as usize).enumerate() {
        let to = cuts
            .get(k)
            .copied()
            .unwrap_or(if along_x { area.x1 } else { area.y1 });
        super::carve_kind(kind, g, zone(from, to), rng);
        from = to + WALL;
    }
    for &c in &cuts {
        let across = if along_x { area.h() } else { area.w() };
        let across0 = if along_x { area.y0 } else { area.x0 };
        let doors = if across >= cells(8.0) { 2 } else { 1 };
        for d in 0..doors {
            let dw = cells(0.8) + rng.below(cells(0.2) as usize + 1) as i32;
            // Door k in the k-th share of the wall.
            let part = across / doors;
            let p = across0
                + d * part
                + WALL
                + rng.below((part - dw - 2 * WALL).max(1) as usize) as i32;
            door(g, c, p, dw, along_x);
        }
    }
}

/// Opens the wall at `c` (WALL cells thick along the zone axis) over `p..p + dw`, and digs both
/// ways until free space.
fn door(g: &mut Grid, c: i32, p: i32, dw: i32, along_x: bool) {
    let slab = |at: i32| {
        if along_x {
            CRect::new(at, p, at + 1, p + dw)
        } else {
            CRect::new(p, at, p + dw, at + 1)
        }
    };
    for at in c..c + WALL {
        g.set(slab(at), false);
    }
    for dir in [-1, 1] {
        let mut at = if dir < 0 { c - 1 } else { c + WALL };
        for _ in 0..cells(MAX_CHANNEL) {
            let s = slab(at);
            let touched_free = !g.all(s, true);
            g.set(s, false);
            if touched_free {
                break;
            }
            at += dir;
        }
    }
}
