//! `hall`: one open hall. Along one wall, short stub walls (1.0-1.4 m long) make a row of
//! pockets 1.0-1.6 m wide; in halls of 12 m and more, pillars stand 2.2 m in from the other
//! walls. Nothing else is within 1.6 m of the walls' inside or inside the pillar ring, so a hall
//! wider than 7 m has an open middle where the 3.5 m lidar sees no wall at all.

use super::grid::{cells, CRect, Grid, WALL};
use crate::rng::Rng;

pub(super) fn carve(g: &mut Grid, area: CRect, rng: &mut Rng) {
    g.set(area, false);
    // Pocket row along one side (0: bottom, 1: top, 2: left, 3: right), over at most 60 % of it.
    let side = rng.below(4);
    let along = if side < 2 { area.w() } else { area.h() };
    let depth = cells(rng.range_f32(1.0, 1.4));
    let mut p = cells(rng.range_f32(1.0, 1.6));
    while p + WALL < along * 3 / 5 {
        let stub = match side {
            0 => CRect::new(area.x0 + p, area.y0, area.x0 + p + WALL, area.y0 + depth),
            1 => CRect::new(area.x0 + p, area.y1 - depth, area.x0 + p + WALL, area.y1),
            2 => CRect::new(area.x0, area.y0 + p, area.x0 + depth, area.y0 + p + WALL),
            _ => CRect::new(area.x1 - depth, area.y0 + p, area.x1, area.y0 + p + WALL),
        };
        g.set(stub, true);
        p += WALL + cells(rng.range_f32(1.0, 1.6));
    }
    // Pillars 2.2 m in from the walls, about every 3 m, in big halls.
    if area.w() >= cells(12.0) && area.h() >= cells(12.0) {
        let s = cells(rng.range_f32(0.3, 0.5));
        let inset = cells(2.2);
        let (x0, x1) = (area.x0 + inset, area.x1 - inset - s);
        let (y0, y1) = (area.y0 + inset, area.y1 - inset - s);
        let n = |len: i32| (len / cells(3.0)).max(1);
        let (nx, ny) = (n(x1 - x0), n(y1 - y0));
        for k in 0..=nx {
            let x = x0 + (x1 - x0) * k / nx;
            for y in [y0, y1] {
                g.set(CRect::new(x, y, x + s, y + s), true);
            }
        }
        for k in 1..ny {
            let y = y0 + (y1 - y0) * k / ny;
            for x in [x0, x1] {
                g.set(CRect::new(x, y, x + s, y + s), true);
            }
        }
    }
}
