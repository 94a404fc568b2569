//! Precomputed lidar candidate lists: for every cell of a coarse grid, the wall
//! edges a beam starting in that cell could hit first — within lidar range and
//! facing the cell (an edge's free side is on its right; a ray from free space
//! can only enter a solid through a face it sees, so back faces are dropped).
//!
//! A scan then tests each of its 24 beams against the cell's short list in
//! structure-of-arrays form, eight edges at a time without branches (the
//! compiler vectorises it), instead of walking grid cells. On Env1 this is the
//! fastest lidar we measured (docs/sim.md). Cells whose list would exceed
//! [`MAX_CANDIDATES`] (dense ROS maps) have none, and the scan falls back to the
//! grid walk of [`crate::wall_index::WallIndex`].

use crate::geometry::{point_segment_dist2, v2, Segment, Vec2};

/// Lanes of the branch-free inner loop.
pub const LANES: usize = 8;
/// Longest list kept (a multiple of LANES); longer cells use the grid walk.
pub const MAX_CANDIDATES: usize = 128;
/// Cell side of the candidate grid (m).
pub const CAND_CELL: f32 = 0.5;

pub struct RayCandidates {
    origin: Vec2,
    inv_cell: f32,
    nx: i32,
    ny: i32,
    /// Per cell: (offset, padded length); length 0 with offset u32::MAX = no list.
    cells: Vec<(u32, u32)>,
    ax: Vec<f32>,
    ay: Vec<f32>,
    ex: Vec<f32>,
    ey: Vec<f32>,
}

/// A cell's candidate edges, SoA, length a multiple of [`LANES`].
pub struct Candidates<'a> {
    pub ax: &'a [f32],
    pub ay: &'a [f32],
    pub ex: &'a [f32],
    pub ey: &'a [f32],
}

impl RayCandidates {
    pub fn new(walls: &[Segment], bounds: (Vec2, Vec2), range: f32, cell: f32) -> RayCandidates {
        let origin = bounds.0;
        let size = bounds.1 - bounds.0;
        let nx = ((size.x / cell).ceil() as i32).max(1);
        let ny = ((size.y / cell).ceil() as i32).max(1);
        let reach2 = (range + cell * std::f32::consts::FRAC_1_SQRT_2).powi(2);
        let mut cells = Vec::with_capacity((nx * ny) as usize);
        let (mut ax, mut ay, mut ex, mut ey) = (Vec::new(), Vec::new(), Vec::new(), Vec::new());
        let mut list: Vec<&Segment> = Vec::new();
        for j in 0..ny {
            for i in 0..nx {
                let lo = v2(origin.x + i as f32 * cell, origin.y + j as f32 * cell);
                let corners = [
                    lo,
                    lo + v2(cell, 0.0),
                    lo + v2(0.0, cell),
                    lo + v2(cell, cell),
                ];
                let c = lo + v2(cell * 0.5, cell * 0.5);
                list.clear();
                list.extend(walls.iter().filter(|s| {
                    let e = s.b - s.a;
                    // Front face seen from some point of the cell: free side is on the right.
                    let facing = corners.iter().any(|&q| e.cross(q - s.a) < 1e-6);
                    facing && point_segment_dist2(c, s) <= reach2
                }));
                let padded = list.len().div_ceil(LANES) * LANES;
                if padded > MAX_CANDIDATES {
                    cells.push((u32::MAX, 0));
                    continue;
                }
                cells.push((ax.len() as u32, padded as u32));
                for k in 0..padded {
                    // Padding: a zero-length edge never hits (denominator 0).
                    let (a, e) = match list.get(k) {
                        Some(s) => (s.a, s.b - s.a),
                        None => (c, Vec2::default()),
                    };
                    ax.push(a.x);
                    ay.push(a.y);
                    ex.push(e.x);
                    ey.push(e.y);
                }
            }
        }
        RayCandidates {
            origin,
            inv_cell: 1.0 / cell,
            nx,
            ny,
            cells,
            ax,
            ay,
            ex,
            ey,
        }
    }

    /// The candidate list of the cell holding `p`, if it has one.
    #[inline]
    pub fn at(&self, p: Vec2) -> Option<Candidates<'_>> {
        let q = (p - self.origin) * self.inv_cell;
        if q.x < 0.0 || q.y < 0.0 {
            return None;
        }
        let (i, j) = (q.x as i32, q.y as i32);
        if i >= self.nx || j >= self.ny {
            return None;
        }
        let (off, len) = self.cells[(j * self.nx + i) as usize];
        if off == u32::MAX {
            return None;
        }
        let r = off as usize..(off + len) as usize;
        Some(Candidates {
            ax: &self.ax[r.clone()],
            ay: &self.ay[r.clone()],
            ex: &self.ex[r.clone()],
            ey: &self.ey[r],
        })
    }

    /// Cells with a list, and the longest list (for docs and tests).
    pub fn stats(&self) -> (usize, usize, usize) {
        let with = self.cells.iter().filter(|c| c.0 != u32::MAX).count();
        let longest = self.cells.iter().map(|c| c.1 as usize).max().unwrap_or(0);
        (self.cells.len(), with, longest)
    }
}

/// Per-scan precomputation for one origin: edge start relative to the origin and
/// the beam-independent numerator of the hit distance.
pub struct Prepared {
    n: usize,
    aox: [f32; MAX_CANDIDATES],
    aoy: [f32; MAX_CANDIDATES],
    tnum: [f32; MAX_CANDIDATES],
    ex: [f32; MAX_CANDIDATES],
    ey: [f32; MAX_CANDIDATES],
}

impl Default for Prepared {
    fn default() -> Self {
        Prepared {
            n: 0,
            aox: [0.0; MAX_CANDIDATES],
            aoy: [0.0; MAX_CANDIDATES],
            tnum: [0.0; MAX_CANDIDATES],
            ex: [0.0; MAX_CANDIDATES],
            ey: [0.0; MAX_CANDIDATES],
        }
    }
}

impl Prepared {
    /// Prepares `c` for scans from `o` (reuses this buffer: no allocation, no zeroing).
    #[inline]
    pub fn load(&mut self, c: &Candidates, o: Vec2) {
        let n = c.ax.len().min(MAX_CANDIDATES);
        self.n = n;
        let p = self;
        for k in 0..n {
            let (x, y) = (c.ax[k] - o.x, c.ay[k] - o.y);
            p.aox[k] = x;
            p.aoy[k] = y;
            p.ex[k] = c.ex[k];
            p.ey[k] = c.ey[k];
            // t = cross(a - o, e) / cross(d, e)
            p.tnum[k] = x * c.ey[k] - y * c.ex[k];
        }
    }

    /// Distance along unit direction `d` to the nearest candidate edge, or `max`.
    /// Indexed lanes on purpose: this shape is what the compiler vectorises.
    #[inline]
    #[allow(clippy::needless_range_loop)]
    pub fn cast(&self, d: Vec2, max: f32) -> f32 {
        let mut acc = [max; LANES];
        let n = self.n;
        for base in (0..n).step_by(LANES) {
            for l in 0..LANES {
                let k = base + l;
                let den = d.x * self.ey[k] - d.y * self.ex[k];
                let unum = self.aox[k] * d.y - self.aoy[k] * d.x;
                let inv = 1.0 / den;
                let t = self.tnum[k] * inv;
                let u = unum * inv;
                let hit = t >= 0.0 && (0.0..=1.0).contains(&u) && t < acc[l];
                acc[l] = if hit { t } else { acc[l] };
            }
        }
        let mut best = max;
        for a in acc {
            best = if a < best { a } else { best };
        }
        best
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::map::toml_format::thick_segment;
    use crate::rng::Rng;
    use crate::wall_index::WallIndex;

    #[test]
    fn candidate_cast_equals_brute_force_from_free_space() {
        let mut r = Rng::new(4);
        // Random thick walls (CCW solids) in a 12 m square.
        let mut solids = Vec::new();
        for _ in 0..25 {
            let a = v2(r.range_f32(-6.0, 6.0), r.range_f32(-6.0, 6.0));
            let b = a + v2(r.range_f32(-1.5, 1.5), r.range_f32(-1.5, 1.5));
            solids.push(thick_segment(a, b, 0.15));
        }
        let walls: Vec<Segment> = solids
            .iter()
            .flat_map(|p| (0..4).map(move |i| Segment::new(p[i], p[(i + 1) % 4])))
            .collect();
        let bounds = (v2(-7.0, -7.0), v2(7.0, 7.0));
        let cand = RayCandidates::new(&walls, bounds, 3.5, CAND_CELL);
        let idx = WallIndex::new(&walls, bounds, 0.25);
        let mut tested = 0;
        let mut prep = Box::<Prepared>::default();
        for _ in 0..3000 {
            let o = v2(r.range_f32(-6.5, 6.5), r.range_f32(-6.5, 6.5));
            if solids
                .iter()
                .any(|p| crate::geometry::point_in_polygon(o, p))
            {
                continue; // lidar origins are always in free space
            }
            let Some(c) = cand.at(o) else { continue };
            prep.load(&c, o);
            for _ in 0..8 {
                let d = Vec2::from_angle(r.range_f32(-4.0, 4.0));
                let a = prep.cast(d, 3.5);
                let b = idx.cast_all(o, d, 3.5);
                assert!(
                    (a - b).abs() < 1e-4,
                    "{o:?} {d:?}: candidates {a} brute {b}"
                );
                tested += 1;
            }
        }
        assert!(tested > 10000);
        let (cells, with, longest) = cand.stats();
        assert_eq!(cells, with, "sparse map: every cell has a list");
        assert!(longest <= MAX_CANDIDATES && longest % LANES == 0);
    }
}
