//! A uniform grid over robot positions, rebuilt every step (counting sort, no
//! allocation after the first step), so "which robots are within r of p" costs
//! the same for 2 robots as for 256 at the same density.

use crate::geometry::Vec2;

pub struct RobotIndex {
    origin: Vec2,
    inv_cell: f32,
    nx: i32,
    ny: i32,
    starts: Vec<u32>,
    items: Vec<u32>,
    cell_of: Vec<u32>,
    fill: Vec<u32>,
    pos: Vec<Vec2>,
}

/// Cell side (m): the lidar query (3.5 m + a body) then spans about 4 x 4 cells.
pub const ROBOT_CELL: f32 = 2.0;

impl RobotIndex {
    pub fn new(bounds: (Vec2, Vec2), cell: f32) -> RobotIndex {
        let size = bounds.1 - bounds.0;
        let nx = ((size.x / cell).ceil() as i32).max(1);
        let ny = ((size.y / cell).ceil() as i32).max(1);
        RobotIndex {
            origin: bounds.0,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            starts: vec![0; (nx * ny + 1) as usize],
            items: Vec::new(),
            cell_of: Vec::new(),
            fill: Vec::new(),
            pos: Vec::new(),
        }
    }

    #[inline]
    fn cell_xy(&self, p: Vec2) -> (i32, i32) {
        let q = (p - self.origin) * self.inv_cell;
        (
            (q.x.floor() as i32).clamp(0, self.nx - 1),
            (q.y.floor() as i32).clamp(0, self.ny - 1),
        )
    }

    /// Re-indexes all robots at positions `pos` (index = robot id).
    pub fn rebuild(&mut self, pos: impl Iterator<Item = Vec2>) {
        self.pos.clear();
        self.pos.extend(pos);
        self.cell_of.clear();
        self.starts.iter_mut().for_each(|s| *s = 0);
        for k in 0..self.pos.len() {
            let (i, j) = self.cell_xy(self.pos[k]);
            let c = (j * self.nx + i) as u32;
            self.cell_of.push(c);
            self.starts[c as usize + 1] += 1;
        }
        for c in 1..self.starts.len() {
            self.starts[c] += self.starts[c - 1];
        }
        self.items.resize(self.pos.len(), 0);
        self.fill.clear();
        self.fill.extend_from_slice(&self.starts);
        for (k, &c) in self.cell_of.iter().enumerate() {
            self.items[self.fill[c as usize] as usize] = k as u32;
            self.fill[c as usize] += 1;
        }
    }

    /// Calls `f(id, position)` for every indexed robot within `r` of `p` (in
    /// ascending cell, then id, order: deterministic).
    #[inline]
    pub fn for_each_within(&self, p: Vec2, r: f32, mut f: impl FnMut(usize, Vec2)) {
        let (i0, j0) = self.cell_xy(p - Vec2 { x: r, y: r });
        let (i1, j1) = self.cell_xy(p + Vec2 { x: r, y: r });
        let r2 = r * r;
        for j in j0..=j1 {
            let row = j * self.nx;
            let a = self.starts[(row + i0) as usize] as usize;
            let b = self.starts[(row + i1 + 1) as usize] as usize;
            for &k in &self.items[a..b] {
                let q = self.pos[k as usize];
                if (q - p).len2() <= r2 {
                    f(k as usize, q);
                }
            }
        }
    }

    pub fn position(&self, id: usize) -> Vec2 {
        self.pos[id]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::v2;
    use crate::rng::Rng;

    #[test]
    fn query_equals_brute_force() {
        let mut r = Rng::new(9);
        let pts: Vec<Vec2> = (0..300)
            .map(|_| v2(r.range_f32(-1.0, 21.0), r.range_f32(-1.0, 11.0)))
            .collect();
        let mut idx = RobotIndex::new((v2(0.0, 0.0), v2(20.0, 10.0)), ROBOT_CELL);
        idx.rebuild(pts.iter().copied());
        for _ in 0..200 {
            let p = v2(r.range_f32(0.0, 20.0), r.range_f32(0.0, 10.0));
            let rr = r.range_f32(0.1, 4.0);
            let mut got = Vec::new();
            idx.for_each_within(p, rr, |k, _| got.push(k));
            got.sort();
            let want: Vec<usize> = (0..pts.len())
                .filter(|&k| (pts[k] - p).len2() <= rr * rr)
                .collect();
            assert_eq!(got, want);
        }
    }
}
