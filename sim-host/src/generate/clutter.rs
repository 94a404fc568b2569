//! `clutter`: an open room strewn with boxes (0.3-1.2 m), pillars (0.2-0.4 m) and U-shaped
//! pockets (alcoves 1.0-1.6 m wide, 1.0-1.5 m deep). Every obstacle's bounding box keeps at
//! least 0.7 m from every other one and from the outer walls, so the obstacles are islands and
//! the free space around them is one connected piece with passages no narrower than 0.7 m.

use super::grid::{cells, CRect, Grid, WALL};
use crate::rng::Rng;

/// Smallest gap between obstacles, and between an obstacle and the outer wall (m).
const GAP: f32 = 0.7;
/// Obstacles tried per square metre.
const DENSITY: f32 = 0.12;

pub(super) fn carve(g: &mut Grid, area: CRect, rng: &mut Rng) {
    g.set(area, false);
    let gap = cells(GAP);
    let m2 = area.w() as f32 * area.h() as f32 * super::grid::CELL * super::grid::CELL;
    let target = ((m2 * DENSITY) as usize).max(1);
    let mut placed: Vec<CRect> = Vec::new();
    for _ in 0..target * 30 {
        if placed.len() >= target {
            break;
        }
        let shape = rng.f32();
        let (bw, bh) = if shape < 0.15 {
            // U: opening, depth; the box is the opening plus two walls by the depth plus one.
            let (o, d) = (
                cells(rng.range_f32(1.0, 1.6)),
                cells(rng.range_f32(1.0, 1.5)),
            );
            if rng.f32() < 0.5 {
                (o + 2 * WALL, d + WALL)
            } else {
                (d + WALL, o + 2 * WALL)
            }
        } else if shape < 0.45 {
            let s = cells(rng.range_f32(0.2, 0.4));
            (s, s)
        } else {
            (
                cells(rng.range_f32(0.3, 1.2)),
                cells(rng.range_f32(0.3, 1.2)),
            )
        };
        let (sx, sy) = (area.w() - 2 * gap - bw, area.h() - 2 * gap - bh);
        if sx < 0 || sy < 0 {
            continue;
        }
        let x = area.x0 + gap + rng.below(sx as usize + 1) as i32;
        let y = area.y0 + gap + rng.below(sy as usize + 1) as i32;
        let b = CRect::new(x, y, x + bw, y + bh);
        if placed.iter().any(|p| p.expand(gap).overlaps(&b)) {
            continue;
        }
        g.set(b, true);
        if shape < 0.15 {
            // Hollow it out, open on one side (away from the wall across from the opening).
            let inner = if bw > bh || (bw == bh && rng.f32() < 0.5) {
                // Opening along x: walls left, right and at one end in y.
                if rng.f32() < 0.5 {
                    CRect::new(b.x0 + WALL, b.y0, b.x1 - WALL, b.y1 - WALL)
                } else {
                    CRect::new(b.x0 + WALL, b.y0 + WALL, b.x1 - WALL, b.y1)
                }
            } else if rng.f32() < 0.5 {
                CRect::new(b.x0, b.y0 + WALL, b.x1 - WALL, b.y1 - WALL)
            } else {
                CRect::new(b.x0 + WALL, b.y0 + WALL, b.x1, b.y1 - WALL)
            };
            g.set(inner, false);
        }
        placed.push(b);
    }
}
