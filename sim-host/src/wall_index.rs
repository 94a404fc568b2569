//! A uniform grid over the map's wall segments, built once per map.
//!
//! Each cell holds copies of the segments that touch it, so a lidar ray walks
//! the cells it crosses in order (Amanatides-Woo traversal) and stops at the
//! first cell whose exit lies beyond the nearest hit: a ray tests a handful of
//! segments instead of all of them, and the cost per ray does not grow with the
//! size of the map. The same grid answers "nearest wall within r" for the
//! collision test.

use crate::geometry::{point_segment_dist2, Segment, Vec2};

/// A segment in the form the ray test wants: start and edge vector.
#[derive(Debug, Clone, Copy)]
struct Edge {
    a: Vec2,
    e: Vec2,
}

pub struct WallIndex {
    origin: Vec2,
    cell: f32,
    inv_cell: f32,
    nx: i32,
    ny: i32,
    /// `starts[c]..starts[c + 1]` are cell c's edges in `edges`.
    starts: Vec<u32>,
    edges: Vec<Edge>,
    all: Vec<Segment>,
}

/// Grid cell side (m): a few cells per wall piece; measured fastest of 0.2-0.5 on env1.
pub const WALL_CELL: f32 = 0.25;

impl WallIndex {
    /// Indexes `walls` over `bounds` (grown by one cell); segments outside are still hit
    /// (by the slow path for rays that start outside the grid).
    pub fn new(walls: &[Segment], bounds: (Vec2, Vec2), cell: f32) -> WallIndex {
        let origin = bounds.0 - Vec2 { x: cell, y: cell };
        let size = bounds.1 - bounds.0;
        let nx = ((size.x / cell).ceil() as i32 + 2).max(1);
        let ny = ((size.y / cell).ceil() as i32 + 2).max(1);
        let n = (nx * ny) as usize;
        let mut lists: Vec<Vec<Edge>> = vec![Vec::new(); n];
        let half_diag2 = cell * cell * 0.5;
        for s in walls {
            let lo = s.a.min(s.b);
            let hi = s.a.max(s.b);
            let i0 = (((lo.x - origin.x) / cell).floor() as i32).clamp(0, nx - 1);
            let i1 = (((hi.x - origin.x) / cell).floor() as i32).clamp(0, nx - 1);
            let j0 = (((lo.y - origin.y) / cell).floor() as i32).clamp(0, ny - 1);
            let j1 = (((hi.y - origin.y) / cell).floor() as i32).clamp(0, ny - 1);
            for j in j0..=j1 {
                for i in i0..=i1 {
                    // Keep the cell only if the segment passes within its circumcircle.
                    let c = Vec2 {
                        x: origin.x + (i as f32 + 0.5) * cell,
                        y: origin.y + (j as f32 + 0.5) * cell,
                    };
                    if point_segment_dist2(c, s) <= half_diag2 * 1.0001 {
                        lists[(j * nx + i) as usize].push(Edge {
                            a: s.a,
                            e: s.b - s.a,
                        });
                    }
                }
            }
        }
        let mut starts = Vec::with_capacity(n + 1);
        let mut edges = Vec::new();
        for l in &lists {
            starts.push(edges.len() as u32);
            edges.extend_from_slice(l);
        }
        starts.push(edges.len() as u32);
        WallIndex {
            origin,
            cell,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            starts,
            edges,
            all: walls.to_vec(),
        }
    }

    #[inline]
    fn cell_edges(&self, i: i32, j: i32) -> &[Edge] {
        let c = (j * self.nx + i) as usize;
        &self.edges[self.starts[c] as usize..self.starts[c + 1] as usize]
    }

    /// Distance along the unit ray `o + t d` to the first wall, or `max` if none is closer.
    #[inline]
    pub fn cast(&self, o: Vec2, d: Vec2, max: f32) -> f32 {
        let p = (o - self.origin) * self.inv_cell;
        let (mut i, mut j) = (p.x.floor() as i32, p.y.floor() as i32);
        if i < 0 || j < 0 || i >= self.nx || j >= self.ny {
            return self.cast_all(o, d, max);
        }
        let (si, t_dx, mut t_mx) = axis(p.x, i, d.x, self.cell);
        let (sj, t_dy, mut t_my) = axis(p.y, j, d.y, self.cell);
        let mut best = max;
        loop {
            for e in self.cell_edges(i, j) {
                let denom = d.cross(e.e);
                if denom != 0.0 {
                    let ao = e.a - o;
                    let inv = 1.0 / denom;
                    let t = ao.cross(e.e) * inv;
                    let u = ao.cross(d) * inv;
                    if t >= 0.0 && t < best && (0.0..=1.0).contains(&u) {
                        best = t;
                    }
                }
            }
            let t_exit = t_mx.min(t_my);
            if best <= t_exit {
                return best;
            }
            if t_mx < t_my {
                i += si;
                t_mx += t_dx;
                if i < 0 || i >= self.nx {
                    return best;
                }
            } else {
                j += sj;
                t_my += t_dy;
                if j < 0 || j >= self.ny {
                    return best;
                }
            }
        }
    }

    /// Brute force over every wall (rays from outside the grid; tests).
    pub fn cast_all(&self, o: Vec2, d: Vec2, max: f32) -> f32 {
        self.all
            .iter()
            .filter_map(|s| crate::geometry::ray_segment(o, d, s))
            .fold(max, f32::min)
    }

    /// Squared distance from `p` to the nearest wall, if one is within `r`
    /// (else some value > r^2).
    #[inline]
    pub fn nearest_within2(&self, p: Vec2, r: f32) -> f32 {
        let q = (p - self.origin) * self.inv_cell;
        let rc = r * self.inv_cell;
        let i0 = ((q.x - rc).floor() as i32).max(0);
        let i1 = ((q.x + rc).floor() as i32).min(self.nx - 1);
        let j0 = ((q.y - rc).floor() as i32).max(0);
        let j1 = ((q.y + rc).floor() as i32).min(self.ny - 1);
        if i0 > i1 || j0 > j1 {
            return self
                .all
                .iter()
                .map(|s| point_segment_dist2(p, s))
                .fold(f32::INFINITY, f32::min);
        }
        let mut best = f32::INFINITY;
        for j in j0..=j1 {
            for i in i0..=i1 {
                for e in self.cell_edges(i, j) {
                    let l2 = e.e.len2();
                    let t = if l2 > 0.0 {
                        ((p - e.a).dot(e.e) / l2).clamp(0.0, 1.0)
                    } else {
                        0.0
                    };
                    best = best.min((e.a + e.e * t - p).len2());
                }
            }
        }
        best
    }

    /// Number of stored edge copies (for docs and tests).
    pub fn stored_edges(&self) -> usize {
        self.edges.len()
    }
}

/// DDA set-up on one axis: step direction, t per cell, t to the first boundary.
#[inline]
fn axis(p: f32, i: i32, d: f32, cell: f32) -> (i32, f32, f32) {
    if d > 0.0 {
        (1, cell / d, ((i + 1) as f32 - p) * cell / d)
    } else if d < 0.0 {
        (-1, -cell / d, (p - i as f32) * cell / -d)
    } else {
        (0, f32::INFINITY, f32::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::v2;
    use crate::rng::Rng;

    #[test]
    fn grid_cast_equals_brute_force_on_random_rays() {
        let mut r = Rng::new(3);
        let walls: Vec<Segment> = (0..60)
            .map(|_| {
                let a = v2(r.range_f32(-5.0, 5.0), r.range_f32(-5.0, 5.0));
                let b = a + v2(r.range_f32(-1.5, 1.5), r.range_f32(-1.5, 1.5));
                Segment::new(a, b)
            })
            .collect();
        let idx = WallIndex::new(&walls, (v2(-6.0, -6.0), v2(6.0, 6.0)), WALL_CELL);
        for _ in 0..5000 {
            let o = v2(r.range_f32(-6.0, 6.0), r.range_f32(-6.0, 6.0));
            let d = Vec2::from_angle(r.range_f32(-4.0, 4.0));
            let a = idx.cast(o, d, 3.5);
            let b = idx.cast_all(o, d, 3.5);
            assert!((a - b).abs() < 1e-4, "{o:?} {d:?}: grid {a} brute {b}");
            let rr = r.range_f32(0.05, 0.6);
            let n = idx.nearest_within2(o, rr);
            let bn = walls
                .iter()
                .map(|s| point_segment_dist2(o, s))
                .fold(f32::INFINITY, f32::min);
            if bn <= rr * rr {
                assert!((n - bn).abs() < 1e-5, "{n} {bn}");
            } else {
                assert!(n > rr * rr * 0.999);
            }
        }
        // Axis-parallel rays (d.x or d.y exactly 0).
        for k in 0..4 {
            let d = [v2(1.0, 0.0), v2(0.0, 1.0), v2(-1.0, 0.0), v2(0.0, -1.0)][k];
            let o = v2(0.3, -0.7);
            assert!((idx.cast(o, d, 3.5) - idx.cast_all(o, d, 3.5)).abs() < 1e-4);
        }
    }
}
