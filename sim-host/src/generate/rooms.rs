//! `rooms`: the area split recursively into rooms (binary space partition) by 0.15 m walls, each
//! wall with a door (0.7-1.2 m), sometimes two. Every split keeps both sides connected through
//! its door, so all rooms are connected; a later wall never lands on an earlier door.

use super::grid::{cells, CRect, Grid, WALL};
use crate::rng::Rng;

/// Smallest room side (m).
const MIN_ROOM: f32 = 2.0;
/// Door widths (m): down to the narrowest passage a generated world has.
pub(super) const DOOR_WIDTHS: [f32; 5] = [0.7, 0.8, 0.9, 1.0, 1.2];

pub(super) fn carve(g: &mut Grid, area: CRect, rng: &mut Rng) {
    g.set(area, false);
    let mut doors = Vec::new();
    split(g, area, rng, &mut doors, 0);
}

pub(super) fn door_width(rng: &mut Rng) -> i32 {
    cells(DOOR_WIDTHS[rng.below(DOOR_WIDTHS.len())])
}

fn split(g: &mut Grid, r: CRect, rng: &mut Rng, doors: &mut Vec<CRect>, depth: u32) {
    let min = cells(MIN_ROOM);
    let can_x = r.w() >= 2 * min + WALL;
    let can_y = r.h() >= 2 * min + WALL;
    if !can_x && !can_y {
        return;
    }
    // Some mid-sized rooms stay whole, so room sizes vary.
    if depth >= 2 && r.w() < 3 * min && r.h() < 3 * min && rng.f32() < 0.3 {
        return;
    }
    let vertical = if can_x && can_y {
        r.w() > r.h() || (r.w() == r.h() && rng.f32() < 0.5)
    } else {
        can_x
    };
    // Along the split axis: the room's extent; across: the wall's length.
    let (lo, len) = if vertical {
        (r.x0, r.w())
    } else {
        (r.y0, r.h())
    };
    for _ in 0..20 {
        let at = lo + min + rng.below((len - 2 * min - WALL + 1) as usize) as i32;
        let wall = if vertical {
            CRect::new(at, r.y0, at + WALL, r.y1)
        } else {
            CRect::new(r.x0, at, r.x1, at + WALL)
        };
        if doors.iter().any(|d| d.expand(WALL).overlaps(&wall)) {
            continue;
        }
        g.set(wall, true);
        let (along0, along) = if vertical {
            (r.y0, r.h())
        } else {
            (r.x0, r.w())
        };
        let n_doors = if along >= cells(6.0) && rng.f32() < 0.35 {
            2
        } else {
            1
        };
        let mut mine: Vec<CRect> = Vec::new();
        for _ in 0..n_doors * 10 {
            if mine.len() == n_doors {
                break;
            }
            let dw = door_width(rng);
            let p = along0 + WALL + rng.below((along - dw - 2 * WALL + 1).max(1) as usize) as i32;
            let door = if vertical {
                CRect::new(at, p, at + WALL, p + dw)
            } else {
                CRect::new(p, at, p + dw, at + WALL)
            };
            if mine.iter().any(|d| d.expand(cells(1.0)).overlaps(&door)) {
                continue;
            }
            g.set(door, false);
            mine.push(door);
        }
        doors.extend(mine);
        let (a, b) = if vertical {
            (
                CRect::new(r.x0, r.y0, at, r.y1),
                CRect::new(at + WALL, r.y0, r.x1, r.y1),
            )
        } else {
            (
                CRect::new(r.x0, r.y0, r.x1, at),
                CRect::new(r.x0, at + WALL, r.x1, r.y1),
            )
        };
        split(g, a, rng, doors, depth + 1);
        split(g, b, rng, doors, depth + 1);
        return;
    }
}
