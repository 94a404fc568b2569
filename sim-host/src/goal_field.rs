//! Distance-to-goal fields on a passability grid: the path that host-side baselines (the ORCA
//! driver, `orca.rs`) follow to a goal behind walls. ORCA itself only avoids what is near; its
//! preferred velocity must point along a path, or a robot whose straight line to the goal crosses
//! a wall presses against it forever (a doorway, a warehouse aisle).
//!
//! The grid marks a cell passable when its centre is at least `clearance` from every wall; a field
//! is the 8-connected Dijkstra distance from the goal's cell over passable cells. The direction from
//! a point is toward the farthest cell, within a look-ahead, on the steepest-descent chain that is
//! in straight-line sight over passable cells (a smoothed path, not the grid's zig-zag).
//! Everything is deterministic: ties go to the lowest neighbour index.

use crate::geometry::{v2, Vec2};
use crate::wall_index::WallIndex;
use std::cmp::Reverse;
use std::collections::BinaryHeap;

/// The 8 neighbours (di, dj) and their step lengths in cells.
const NEIGHBOURS: [(i32, i32, f32); 8] = [
    (1, 0, 1.0),
    (-1, 0, 1.0),
    (0, 1, 1.0),
    (0, -1, 1.0),
    (1, 1, std::f32::consts::SQRT_2),
    (1, -1, std::f32::consts::SQRT_2),
    (-1, 1, std::f32::consts::SQRT_2),
    (-1, -1, std::f32::consts::SQRT_2),
];

/// Which grid cells a robot centre may occupy.
#[derive(Debug, Clone)]
pub struct Passable {
    origin: Vec2,
    cell: f32,
    nx: i32,
    ny: i32,
    free: Vec<bool>,
}

impl Passable {
    /// Cells of side `cell` over `bounds`; passable when the centre is `clearance` from every wall.
    pub fn new(walls: &WallIndex, bounds: (Vec2, Vec2), cell: f32, clearance: f32) -> Passable {
        let size = bounds.1 - bounds.0;
        let nx = ((size.x / cell).ceil() as i32).max(1);
        let ny = ((size.y / cell).ceil() as i32).max(1);
        let mut p = Passable {
            origin: bounds.0,
            cell,
            nx,
            ny,
            free: Vec::with_capacity((nx * ny) as usize),
        };
        for j in 0..ny {
            for i in 0..nx {
                let c = p.centre(i, j);
                p.free
                    .push(walls.nearest_within2(c, clearance) > clearance * clearance);
            }
        }
        p
    }

    fn centre(&self, i: i32, j: i32) -> Vec2 {
        self.origin + v2((i as f32 + 0.5) * self.cell, (j as f32 + 0.5) * self.cell)
    }

    fn cell_of(&self, p: Vec2) -> (i32, i32) {
        let q = (p - self.origin) * (1.0 / self.cell);
        (
            (q.x.floor() as i32).clamp(0, self.nx - 1),
            (q.y.floor() as i32).clamp(0, self.ny - 1),
        )
    }

    fn index(&self, i: i32, j: i32) -> Option<usize> {
        (i >= 0 && j >= 0 && i < self.nx && j < self.ny).then(|| (j * self.nx + i) as usize)
    }

    fn is_free(&self, i: i32, j: i32) -> bool {
        self.index(i, j).is_some_and(|k| self.free[k])
    }

    /// Is the straight segment a-b over passable cells only (sampled every half cell)?
    pub fn line_free(&self, a: Vec2, b: Vec2) -> bool {
        let n = ((a.dist(b) / (0.5 * self.cell)).ceil() as usize).max(1);
        (0..=n).all(|k| {
            let (i, j) = self.cell_of(a + (b - a) * (k as f32 / n as f32));
            self.is_free(i, j)
        })
    }
}

/// Distance (m) from every passable cell to one goal.
#[derive(Debug, Clone)]
pub struct GoalField {
    goal: Vec2,
    dist: Vec<f32>,
}

impl GoalField {
    /// Dijkstra from the goal's cell (seeded even when that cell is not passable).
    pub fn new(p: &Passable, goal: Vec2) -> GoalField {
        let mut dist = vec![f32::INFINITY; p.free.len()];
        let (gi, gj) = p.cell_of(goal);
        let mut heap = BinaryHeap::new();
        if let Some(k) = p.index(gi, gj) {
            dist[k] = 0.0;
            // Non-negative f32 order equals their bit patterns' order.
            heap.push(Reverse((0u32, k)));
        }
        while let Some(Reverse((d_bits, k))) = heap.pop() {
            let d = f32::from_bits(d_bits);
            if d > dist[k] {
                continue;
            }
            let (i, j) = (k as i32 % p.nx, k as i32 / p.nx);
            for (di, dj, len) in NEIGHBOURS {
                let (a, b) = (i + di, j + dj);
                // Diagonal steps need both side cells free (no corner cutting).
                if !p.is_free(a, b) || (di != 0 && dj != 0 && !(p.is_free(a, j) && p.is_free(i, b)))
                {
                    continue;
                }
                let Some(n) = p.index(a, b) else { continue };
                let nd = d + len * p.cell;
                if nd < dist[n] {
                    dist[n] = nd;
                    heap.push(Reverse((nd.to_bits(), n)));
                }
            }
        }
        GoalField { goal, dist }
    }

    /// Unit direction from `from` along the path to the goal, looking up to `lookahead` m ahead;
    /// `None` when no path is known from there (the caller goes straight).
    pub fn direction(&self, p: &Passable, from: Vec2, lookahead: f32) -> Option<Vec2> {
        let unit = |d: Vec2| {
            let l = d.len();
            (l > 1e-6).then(|| d * (1.0 / l))
        };
        if from.dist(self.goal) <= lookahead && p.line_free(from, self.goal) {
            return unit(self.goal - from);
        }
        let (mut i, mut j) = p.cell_of(from);
        let here = p.index(i, j)?;
        if !self.dist[here].is_finite() {
            // Standing in a cell too close to a wall: start from the best passable neighbour.
            let (di, dj, _) = NEIGHBOURS.iter().copied().min_by(|a, b| {
                let d = |(di, dj, _): (i32, i32, f32)| {
                    p.index(i + di, j + dj)
                        .map_or(f32::INFINITY, |k| self.dist[k])
                };
                d(*a).total_cmp(&d(*b))
            })?;
            let k = p.index(i + di, j + dj)?;
            if !self.dist[k].is_finite() {
                return None;
            }
            (i, j) = (i + di, j + dj);
        }
        let mut target = p.centre(i, j);
        let steps = (lookahead / p.cell).ceil() as usize;
        for _ in 0..steps {
            let k = p.index(i, j)?;
            let best = NEIGHBOURS
                .iter()
                .filter_map(|&(di, dj, _)| {
                    p.index(i + di, j + dj)
                        .map(|n| (self.dist[n], i + di, j + dj))
                })
                .fold(None, |acc: Option<(f32, i32, i32)>, c| match acc {
                    Some(a) if a.0 <= c.0 => Some(a),
                    _ => Some(c),
                });
            match best {
                Some((d, a, b)) if d < self.dist[k] => {
                    (i, j) = (a, b);
                    let c = p.centre(a, b);
                    if !p.line_free(from, c) {
                        break;
                    }
                    target = c;
                    if d == 0.0 {
                        target = self.goal;
                        break;
                    }
                }
                _ => break,
            }
        }
        unit(target - from).or_else(|| unit(self.goal - from))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::Segment;

    /// A 4 x 2 m box split at x = 0 by a wall with a gap at y in [0.2, 1.0].
    fn walls() -> (WallIndex, (Vec2, Vec2)) {
        let b = (v2(-2.0, -1.0), v2(2.0, 1.0));
        let s = vec![
            Segment::new(v2(-2.0, -1.0), v2(2.0, -1.0)),
            Segment::new(v2(2.0, -1.0), v2(2.0, 1.0)),
            Segment::new(v2(2.0, 1.0), v2(-2.0, 1.0)),
            Segment::new(v2(-2.0, 1.0), v2(-2.0, -1.0)),
            Segment::new(v2(0.0, -1.0), v2(0.0, 0.2)),
        ];
        (WallIndex::new(&s, b, 0.5), b)
    }

    #[test]
    fn path_goes_around_the_wall_and_straight_when_in_sight() {
        let (w, b) = walls();
        let p = Passable::new(&w, b, 0.1, 0.2);
        let f = GoalField::new(&p, v2(1.0, -0.5));
        // Behind the wall: the path heads up toward the gap, not straight at the goal (+x).
        let d = f.direction(&p, v2(-1.0, -0.5), 1.0).unwrap();
        assert!(d.y > 0.3, "{d:?}");
        // In sight and near: straight at the goal.
        let d = f.direction(&p, v2(1.0, 0.3), 1.0).unwrap();
        assert!(d.x.abs() < 1e-5 && (d.y + 1.0).abs() < 1e-5, "{d:?}");
    }
}
