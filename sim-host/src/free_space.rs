//! Free space of a map, on a fine grid: which places a robot can be (more than
//! the collision distance from any wall), which of those are connected, and
//! which are roomy enough to spawn a robot or put a goal (the spawn clearance).
//!
//! The sim uses it to sample start poses when there are more robots than
//! starts, to sample goals on maps without a goal list, and to keep each
//! robot's goals in the region it can actually reach (so on a tiled map a
//! robot never gets a goal in a neighbouring, walled-off copy), and to measure
//! the shortest collision-free path to a goal ([`FreeSpace::path_length`], the
//! `sim.attempt_limit = "path"` rule of `crate::episode::AttemptLimit`).

use crate::geometry::{v2, Vec2};
use crate::map::Map;
use crate::rng::Rng;
use crate::wall_index::WallIndex;

/// Grid cell side for free space (m).
pub const FREE_CELL: f32 = 0.1;

pub struct FreeSpace {
    origin: Vec2,
    cell: f32,
    nx: usize,
    ny: usize,
    /// Connected-region label per cell; 0 = a robot cannot be here.
    label: Vec<u32>,
    /// Cells roomy enough for a spawn or a goal, per region label (index label - 1).
    roomy: Vec<Vec<u32>>,
}

impl FreeSpace {
    /// `passable`: the collision distance; `roomy`: the spawn/goal clearance.
    pub fn new(map: &Map, walls: &WallIndex, passable: f32, roomy_r: f32) -> FreeSpace {
        let (lo, hi) = map.bounds;
        let cell = FREE_CELL;
        let nx = (((hi.x - lo.x) / cell).ceil() as usize).max(1);
        let ny = (((hi.y - lo.y) / cell).ceil() as usize).max(1);
        let centre = |i: usize, j: usize| {
            v2(
                lo.x + (i as f32 + 0.5) * cell,
                lo.y + (j as f32 + 0.5) * cell,
            )
        };
        let mut pass = vec![false; nx * ny];
        let mut room = vec![false; nx * ny];
        for j in 0..ny {
            for i in 0..nx {
                let p = centre(i, j);
                if map.grid.as_ref().is_some_and(|g| g.is_solid(p)) {
                    continue;
                }
                let d2 = walls.nearest_within2(p, roomy_r);
                pass[j * nx + i] = d2 > passable * passable;
                room[j * nx + i] = d2 >= roomy_r * roomy_r;
            }
        }
        // 4-connected flood fill.
        let mut label = vec![0u32; nx * ny];
        let mut next = 0u32;
        let mut stack = Vec::new();
        for s in 0..nx * ny {
            if !pass[s] || label[s] != 0 {
                continue;
            }
            next += 1;
            label[s] = next;
            stack.push(s);
            while let Some(c) = stack.pop() {
                let (i, j) = (c % nx, c / nx);
                let mut visit = |n: usize| {
                    if pass[n] && label[n] == 0 {
                        label[n] = next;
                        stack.push(n);
                    }
                };
                if i > 0 {
                    visit(c - 1);
                }
                if i + 1 < nx {
                    visit(c + 1);
                }
                if j > 0 {
                    visit(c - nx);
                }
                if j + 1 < ny {
                    visit(c + nx);
                }
            }
        }
        let mut roomy = vec![Vec::new(); next as usize];
        for c in 0..nx * ny {
            if room[c] && label[c] > 0 {
                roomy[label[c] as usize - 1].push(c as u32);
            }
        }
        FreeSpace {
            origin: lo,
            cell,
            nx,
            ny,
            label,
            roomy,
        }
    }

    /// Grid cell holding `p`, if inside the grid.
    fn cell_of(&self, p: Vec2) -> Option<usize> {
        let q = (p - self.origin) * (1.0 / self.cell);
        if !(q.x >= 0.0 && q.y >= 0.0) {
            return None;
        }
        let (i, j) = (q.x as usize, q.y as usize);
        if i >= self.nx || j >= self.ny {
            return None;
        }
        Some(j * self.nx + i)
    }

    /// Region label at `p` (None where a robot cannot be).
    pub fn region(&self, p: Vec2) -> Option<u32> {
        self.cell_of(p).map(|c| self.label[c]).filter(|&l| l > 0)
    }

    /// Length (m) of the shortest path from `from` to `to` through cells a robot can be in
    /// (more than the collision distance from every wall): Dijkstra on the grid, 8-connected,
    /// a diagonal step only where both cells beside it are free too (no corner cutting), steps of
    /// 1 and 1.414 cells. It overestimates the Euclidean shortest path by at most 8 % (the
    /// octile metric) and is exact along the grid's axes. `None` when either end is not in free
    /// space or the two are not connected.
    pub fn path_length(&self, from: Vec2, to: Vec2) -> Option<f32> {
        use std::cmp::Reverse;
        use std::collections::BinaryHeap;
        const ORTHO: u32 = 1000;
        const DIAG: u32 = 1414;
        let (s, g) = (self.cell_of(from)?, self.cell_of(to)?);
        let region = self.label[s];
        if region == 0 || self.label[g] != region {
            return None;
        }
        let nx = self.nx;
        let free = |c: usize| self.label[c] == region;
        let mut dist = vec![u32::MAX; self.label.len()];
        let mut heap = BinaryHeap::new();
        dist[s] = 0;
        heap.push(Reverse((0u32, s)));
        while let Some(Reverse((d, c))) = heap.pop() {
            if c == g {
                return Some(d as f32 / ORTHO as f32 * self.cell);
            }
            if d > dist[c] {
                continue;
            }
            let (i, j) = ((c % nx) as isize, (c / nx) as isize);
            for (di, dj) in [
                (1, 0),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (a, b) = (i + di, j + dj);
                if a < 0 || b < 0 || a >= nx as isize || b >= self.ny as isize {
                    continue;
                }
                let n = b as usize * nx + a as usize;
                let diagonal = di != 0 && dj != 0;
                if !free(n)
                    || (diagonal
                        && !(free(j as usize * nx + a as usize)
                            && free(b as usize * nx + i as usize)))
                {
                    continue;
                }
                let nd = d.saturating_add(if diagonal { DIAG } else { ORTHO });
                if nd < dist[n] {
                    dist[n] = nd;
                    heap.push(Reverse((nd, n)));
                }
            }
        }
        None
    }

    /// Number of roomy cells of region `r`.
    pub fn roomy_cells(&self, r: u32) -> usize {
        self.roomy.get(r as usize - 1).map_or(0, |v| v.len())
    }

    /// All region labels, largest roomy area first.
    pub fn regions_by_size(&self) -> Vec<u32> {
        let mut r: Vec<u32> = (1..=self.roomy.len() as u32).collect();
        r.sort_by_key(|&l| std::cmp::Reverse(self.roomy_cells(l)));
        r
    }

    /// A uniformly random roomy point of one of `regions` (weighted by area).
    pub fn sample(&self, rng: &mut Rng, regions: &[u32]) -> Option<Vec2> {
        let total: usize = regions.iter().map(|&r| self.roomy_cells(r)).sum();
        if total == 0 {
            return None;
        }
        let mut k = rng.below(total);
        for &r in regions {
            let cells = &self.roomy[r as usize - 1];
            if k < cells.len() {
                let c = cells[k] as usize;
                let (i, j) = (c % self.nx, c / self.nx);
                // Centre of the cell: its clearance was checked there.
                return Some(v2(
                    self.origin.x + (i as f32 + 0.5) * self.cell,
                    self.origin.y + (j as f32 + 0.5) * self.cell,
                ));
            }
            k -= cells.len();
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::Path;

    fn free_space(map_toml: &str) -> FreeSpace {
        let map = crate::map::toml_format::parse(Path::new("test.toml"), map_toml).unwrap();
        let walls = WallIndex::new(&map.walls, map.bounds, crate::wall_index::WALL_CELL);
        FreeSpace::new(&map, &walls, 0.18, 0.3)
    }

    /// A closed 10 x 1 m corridor (walls 0.1 m thick around x in [0, 10], y in [0, 1]).
    const CORRIDOR: &str = "name = \"corridor\"\nwall_thickness = 0.1\n\
        [[rect]]\ncenter = [5.0, -0.05]\nsize = [10.2, 0.1]\n\
        [[rect]]\ncenter = [5.0, 1.05]\nsize = [10.2, 0.1]\n\
        [[rect]]\ncenter = [-0.05, 0.5]\nsize = [0.1, 1.2]\n\
        [[rect]]\ncenter = [10.05, 0.5]\nsize = [0.1, 1.2]\n";

    #[test]
    fn straight_path_is_the_distance_and_walls_are_not_crossed() {
        let f = free_space(CORRIDOR);
        let d = f.path_length(v2(1.05, 0.55), v2(9.05, 0.55)).unwrap();
        assert!((d - 8.0).abs() < 1e-4, "{d}");
        // Outside the corridor, or inside a wall: no path.
        assert_eq!(f.path_length(v2(1.05, 0.55), v2(5.0, 3.0)), None);
        assert_eq!(f.path_length(v2(1.05, 0.55), v2(5.0, -0.05)), None);
    }
}
