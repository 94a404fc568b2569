//! The local map patch (Phase 2, line 3-4): an `S x S` window of the global map around the robot.
//!
//! - The base layer comes from the cloud's `MapTile`s (Phase 1 map, Algorithm 2 line 16).
//! - Every step the robot adds its own beams with the Phase 1 counters: each crossed cell gets
//!   free += c_f, the hit cell occupied += c_o and temporary += c_t; the temporary counter decays by
//!   1 per update. Own evidence, where there is any, wins over the tile (it is newer).
//! - A cell is occupied when occupied / free > 7 (reference-facts), and temporarily occupied while
//!   its temporary counter is positive; neighbours' predicted positions are painted as temporary
//!   obstacles; everything occupied is inflated by 3 cells; the robot's and the goal's cells are
//!   cleared.
//!
//! Cells use global indices `floor(x / cell_m)` (world origin at the corner of cell (0, 0)), the
//! same indexing as `MapTile::origin_x/y`. The window follows the robot: when the robot is more than
//! S/4 cells from the centre it re-centres, keeping the overlap; new cells start unknown.

use crate::observation::{beam_end, sanitize_range, sin_cos};
use shared::{Cell, MapTile, Pose2, N_BEAMS};

/// Counters are halved together when one would pass this (keeps the ratio).
const COUNT_LIMIT: u16 = 60_000;

/// The Phase 1 counter constants and thresholds the patch uses (from `AgentConfig`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchParams {
    pub cell_m: f32,
    pub c_f: u16,
    pub c_o: u16,
    pub c_t: u8,
    pub occ_ratio: u16,
    pub inflate_cells: u8,
    pub max_range: f32,
}

/// The patch and its derived blocked grid.
pub struct MapPatch<const S: usize> {
    /// Global cell index of patch cell (0, 0); `None` before the first update.
    origin: Option<(i32, i32)>,
    base: [[u8; S]; S],
    free: [[u16; S]; S],
    occ: [[u16; S]; S],
    temp: [[u8; S]; S],
    /// Raw obstacles, then (after [`MapPatch::build_blocked`]) the inflated grid A* runs on.
    blocked: [[u8; S]; S],
    raw: [[u8; S]; S],
    /// Scratch of the inflation: per cell, the distance along its row to the nearest raw obstacle.
    row_dist: [[u8; S]; S],
}

impl<const S: usize> Default for MapPatch<S> {
    fn default() -> Self {
        Self::new()
    }
}

fn cell_of(v: f32, cell_m: f32) -> Option<i32> {
    let c = libm::floorf(v / cell_m);
    if c.is_finite() && c.abs() < 1.0e6 {
        Some(c as i32)
    } else {
        None
    }
}

impl<const S: usize> MapPatch<S> {
    pub const fn new() -> Self {
        MapPatch {
            origin: None,
            base: [[0; S]; S],
            free: [[0; S]; S],
            occ: [[0; S]; S],
            temp: [[0; S]; S],
            blocked: [[0; S]; S],
            raw: [[0; S]; S],
            row_dist: [[0; S]; S],
        }
    }

    pub fn origin(&self) -> Option<(i32, i32)> {
        self.origin
    }

    /// Global cell -> patch cell.
    pub fn local(&self, g: (i32, i32)) -> Option<(usize, usize)> {
        let o = self.origin?;
        let (x, y) = (g.0 - o.0, g.1 - o.1);
        if x >= 0 && y >= 0 && (x as usize) < S && (y as usize) < S {
            Some((x as usize, y as usize))
        } else {
            None
        }
    }

    /// World point -> global cell.
    pub fn global(p: (f32, f32), cell_m: f32) -> Option<(i32, i32)> {
        Some((cell_of(p.0, cell_m)?, cell_of(p.1, cell_m)?))
    }

    /// Centre of a patch cell in world coordinates.
    pub fn centre(&self, c: (usize, usize), cell_m: f32) -> Option<(f32, f32)> {
        let o = self.origin?;
        Some((
            ((o.0 + c.0 as i32) as f32 + 0.5) * cell_m,
            ((o.1 + c.1 as i32) as f32 + 0.5) * cell_m,
        ))
    }

    /// The inflated grid (non-zero = blocked) after [`MapPatch::build_blocked`].
    pub fn blocked(&self) -> &[[u8; S]; S] {
        &self.blocked
    }

    /// Moves the window so the robot's cell `g` is near its centre (keeps the overlap).
    pub fn follow(&mut self, g: (i32, i32)) {
        let half = (S / 2) as i32;
        let want = (g.0 - half, g.1 - half);
        let o = match self.origin {
            None => {
                self.origin = Some(want);
                return;
            }
            Some(o) => o,
        };
        let (cx, cy) = (g.0 - o.0 - half, g.1 - o.1 - half);
        let q = (S / 4) as i32;
        if cx.abs() <= q && cy.abs() <= q {
            return;
        }
        let (dx, dy) = (want.0 - o.0, want.1 - o.1);
        shift(&mut self.base, dx, dy);
        shift(&mut self.free, dx, dy);
        shift(&mut self.occ, dx, dy);
        shift(&mut self.temp, dx, dy);
        self.origin = Some(want);
    }

    /// Copies the tile's cells that fall inside the window into the base layer.
    pub fn apply_tile(&mut self, t: &MapTile) {
        if self.origin.is_none() {
            return;
        }
        for ty in 0..t.height as usize {
            for tx in 0..t.width as usize {
                let g = (t.origin_x as i32 + tx as i32, t.origin_y as i32 + ty as i32);
                if let (Some((x, y)), Some(c)) = (self.local(g), t.cell(tx, ty)) {
                    self.base[y][x] = c as u8;
                }
            }
        }
    }

    /// One update with the robot's own beams (Phase 1 counters; temporary counters decay first).
    pub fn add_scan(&mut self, pose: &Pose2, ranges: &[f32; N_BEAMS], p: &PatchParams) {
        if !pose.is_finite() || self.origin.is_none() {
            return;
        }
        for row in self.temp.iter_mut() {
            for t in row.iter_mut() {
                *t = t.saturating_sub(1);
            }
        }
        let sc = sin_cos(pose.yaw);
        for (k, r) in ranges.iter().enumerate() {
            let r = sanitize_range(*r, p.max_range);
            let end = beam_end(pose, sc, k, r);
            let hit = r < p.max_range;
            self.ray((pose.x, pose.y), end, hit, p);
        }
    }

    fn bump_free(&mut self, c: (usize, usize), p: &PatchParams) {
        let (x, y) = c;
        if self.free[y][x] > COUNT_LIMIT - p.c_f {
            self.free[y][x] /= 2;
            self.occ[y][x] /= 2;
        }
        self.free[y][x] += p.c_f;
    }

    fn bump_occ(&mut self, c: (usize, usize), p: &PatchParams) {
        let (x, y) = c;
        if self.occ[y][x] > COUNT_LIMIT - p.c_o.min(COUNT_LIMIT) {
            self.free[y][x] /= 2;
            self.occ[y][x] /= 2;
        }
        self.occ[y][x] = self.occ[y][x].saturating_add(p.c_o);
        self.temp[y][x] = self.temp[y][x].saturating_add(p.c_t);
    }

    /// Walks the cells from `a` to `b` (grid traversal, Amanatides-Woo): crossed cells are free, the
    /// end cell is occupied when `hit`, else free too.
    fn ray(&mut self, a: (f32, f32), b: (f32, f32), hit: bool, p: &PatchParams) {
        let (Some(ga), Some(gb)) = (Self::global(a, p.cell_m), Self::global(b, p.cell_m)) else {
            return;
        };
        let (mut x, mut y) = ga;
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let step_x = if dx > 0.0 { 1 } else { -1 };
        let step_y = if dy > 0.0 { 1 } else { -1 };
        let next_bx = if dx > 0.0 {
            (x + 1) as f32 * p.cell_m
        } else {
            x as f32 * p.cell_m
        };
        let next_by = if dy > 0.0 {
            (y + 1) as f32 * p.cell_m
        } else {
            y as f32 * p.cell_m
        };
        let inf = f32::INFINITY;
        let mut t_max_x = if dx != 0.0 { (next_bx - a.0) / dx } else { inf };
        let mut t_max_y = if dy != 0.0 { (next_by - a.1) / dy } else { inf };
        let t_dx = if dx != 0.0 {
            p.cell_m / libm::fabsf(dx)
        } else {
            inf
        };
        let t_dy = if dy != 0.0 {
            p.cell_m / libm::fabsf(dy)
        } else {
            inf
        };
        // The exact traversal from ga to gb takes one step per cell boundary crossed.
        let max_steps =
            (gb.0 - ga.0).unsigned_abs() as usize + (gb.1 - ga.1).unsigned_abs() as usize;
        for _ in 0..max_steps {
            if (x, y) == gb {
                break;
            }
            if let Some(c) = self.local((x, y)) {
                self.bump_free(c, p);
            }
            if t_max_x < t_max_y {
                x += step_x;
                t_max_x += t_dx;
            } else {
                y += step_y;
                t_max_y += t_dy;
            }
        }
        if let Some(c) = self.local(gb) {
            if hit {
                self.bump_occ(c, p);
            } else {
                self.bump_free(c, p);
            }
        }
    }

    /// State of a patch cell from own counters, else the tile.
    pub fn cell(&self, x: usize, y: usize, occ_ratio: u16) -> Cell {
        if x >= S || y >= S {
            return Cell::Unknown;
        }
        let (f, o) = (self.free[y][x] as u32, self.occ[y][x] as u32);
        if o > occ_ratio as u32 * f {
            Cell::Occupied
        } else if f >= 1 {
            Cell::Free
        } else {
            match self.base[y][x] {
                1 => Cell::Free,
                2 => Cell::Occupied,
                _ => Cell::Unknown,
            }
        }
    }

    /// Builds the inflated blocked grid: occupied and temporarily occupied cells, plus discs of
    /// `neighbour_radius_m` at each of `temporary` (neighbours' predicted positions), inflated by
    /// `inflate_cells`; then `clear` cells (the robot's and the goal's) are freed.
    pub fn build_blocked(
        &mut self,
        p: &PatchParams,
        temporary: &[(f32, f32)],
        neighbour_radius_m: f32,
        clear: &[(usize, usize)],
    ) {
        for y in 0..S {
            for x in 0..S {
                self.raw[y][x] =
                    (self.cell(x, y, p.occ_ratio) == Cell::Occupied || self.temp[y][x] > 0) as u8;
            }
        }
        let rn = libm::ceilf(neighbour_radius_m / p.cell_m).clamp(0.0, 8.0) as i32;
        for q in temporary {
            if let Some(c) = Self::global(*q, p.cell_m).and_then(|g| self.local(g)) {
                disc(&mut self.raw, c, rn, |v| *v = 1);
            }
        }
        let r = p.inflate_cells.min(8) as i32;
        if !inflate_bits(&self.raw, &mut self.blocked, r) {
            inflate(&self.raw, &mut self.row_dist, &mut self.blocked, r);
        }
        for c in clear {
            if c.0 < S && c.1 < S {
                self.blocked[c.1][c.0] = 0;
            }
        }
    }
}

/// [`inflate`] with each row as the bits of a `u64` (patches up to 64 cells wide; returns false,
/// doing nothing, for wider ones): per row offset `dy`, the row `dy` away dilated horizontally by
/// `sqrt(r^2 - dy^2)` cells (shifts and ORs) is ORed in. About S (2r + 1)^2 word operations.
fn inflate_bits<const S: usize>(raw: &[[u8; S]; S], out: &mut [[u8; S]; S], r: i32) -> bool {
    if S > 64 || S == 0 {
        return false;
    }
    let mask = if S == 64 { u64::MAX } else { (1u64 << S) - 1 };
    let mut rows = [0u64; S];
    for (bits, src) in rows.iter_mut().zip(raw.iter()) {
        // Constant shifts only (a variable u64 shift is several instructions on a 32-bit core).
        for v in src.iter().rev() {
            *bits = (*bits << 1) | (*v != 0) as u64;
        }
    }
    let r = r.clamp(0, 8);
    let mut acc = [0u64; S];
    for dy in -r..=r {
        let mut w = 0;
        while (w + 1) * (w + 1) + dy * dy <= r * r {
            w += 1;
        }
        for (y, a) in acc.iter_mut().enumerate() {
            let yy = y as i32 + dy;
            if yy < 0 || yy >= S as i32 {
                continue;
            }
            let m = rows[yy as usize];
            if m == 0 {
                continue;
            }
            let mut d = m;
            for k in 1..=w {
                d |= (m << k) | (m >> k);
            }
            *a |= d & mask;
        }
    }
    for (dst, bits) in out.iter_mut().zip(acc.iter()) {
        let mut b = *bits;
        for v in dst.iter_mut() {
            *v = (b & 1) as u8;
            b >>= 1;
        }
    }
    true
}

/// `out[y][x] = 1` iff some `raw` cell lies within `r` cells (Euclidean, `dx^2 + dy^2 <= r^2`) of
/// (x, y): the union of discs of [`disc`] over the raw cells, in O(S^2 r) instead of O(obstacles
/// r^2). First the distance along each row to the nearest raw cell (two passes, capped at r + 1),
/// then, per cell, whether a row `dy` away has one within `sqrt(r^2 - dy^2)`.
#[allow(clippy::needless_range_loop)]
fn inflate<const S: usize>(
    raw: &[[u8; S]; S],
    row_dist: &mut [[u8; S]; S],
    out: &mut [[u8; S]; S],
    r: i32,
) {
    let cap = (r + 1).clamp(1, 255) as u8;
    for (src, d) in raw.iter().zip(row_dist.iter_mut()) {
        let mut run = cap;
        for x in 0..S {
            run = if src[x] != 0 {
                0
            } else {
                run.saturating_add(1).min(cap)
            };
            d[x] = run;
        }
        let mut run = cap;
        for x in (0..S).rev() {
            run = if src[x] != 0 {
                0
            } else {
                run.saturating_add(1).min(cap)
            };
            d[x] = d[x].min(run);
        }
    }
    // reach[dy] = largest |dx| with dx^2 + dy^2 <= r^2.
    let mut reach = [0i32; 9];
    for (dy, w) in reach
        .iter_mut()
        .enumerate()
        .take(r.clamp(0, 8) as usize + 1)
    {
        let dy = dy as i32;
        let mut dx = 0;
        while (dx + 1) * (dx + 1) + dy * dy <= r * r {
            dx += 1;
        }
        *w = dx;
    }
    for y in 0..S {
        for x in 0..S {
            let mut b = 0u8;
            for dy in -r..=r {
                let yy = y as i32 + dy;
                if yy < 0 || yy >= S as i32 {
                    continue;
                }
                if (row_dist[yy as usize][x] as i32) <= reach[dy.unsigned_abs() as usize] {
                    b = 1;
                    break;
                }
            }
            out[y][x] = b;
        }
    }
}

/// Applies `f` to every cell within `r` cells (Euclidean) of `c`.
fn disc<const S: usize>(g: &mut [[u8; S]; S], c: (usize, usize), r: i32, f: impl Fn(&mut u8)) {
    for dy in -r..=r {
        for dx in -r..=r {
            if dx * dx + dy * dy > r * r {
                continue;
            }
            let (x, y) = (c.0 as i32 + dx, c.1 as i32 + dy);
            if x >= 0 && y >= 0 && (x as usize) < S && (y as usize) < S {
                f(&mut g[y as usize][x as usize]);
            }
        }
    }
}

/// Moves the contents so that new[y][x] = old[y + dy][x + dx]; uncovered cells become 0.
fn shift<T: Copy + Default, const S: usize>(g: &mut [[T; S]; S], dx: i32, dy: i32) {
    let s = S as i32;
    let ys: [i32; 2] = if dy >= 0 { [0, 1] } else { [s - 1, -1] };
    let xs: [i32; 2] = if dx >= 0 { [0, 1] } else { [s - 1, -1] };
    let mut y = ys[0];
    for _ in 0..S {
        let mut x = xs[0];
        for _ in 0..S {
            let (sx, sy) = (x + dx, y + dy);
            let v = if sx >= 0 && sy >= 0 && sx < s && sy < s {
                g[sy as usize][sx as usize]
            } else {
                T::default()
            };
            g[y as usize][x as usize] = v;
            x += xs[1];
        }
        y += ys[1];
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn inflate_equals_the_union_of_discs() {
        let mut rng = crate::exploration::XorShift::new(7);
        for trial in 0..300 {
            let mut raw = [[0u8; 20]; 20];
            let density = trial % 10;
            for row in raw.iter_mut() {
                for c in row.iter_mut() {
                    *c = (rng.next_u64() % 40 < density as u64) as u8;
                }
            }
            let r = trial % 9;
            let mut want = [[0u8; 20]; 20];
            for y in 0..20 {
                for x in 0..20 {
                    if raw[y][x] != 0 {
                        disc(&mut want, (x, y), r, |v| *v = 1);
                    }
                }
            }
            let (mut scratch, mut got) = ([[0u8; 20]; 20], [[9u8; 20]; 20]);
            inflate(&raw, &mut scratch, &mut got, r);
            assert_eq!(got, want, "trial {trial}, r {r}");
            let mut got = [[9u8; 20]; 20];
            assert!(inflate_bits(&raw, &mut got, r));
            assert_eq!(got, want, "bits: trial {trial}, r {r}");
        }
        // The full 64-bit width (no mask) and a patch too wide for the bit form.
        let mut raw = [[0u8; 64]; 64];
        for (i, row) in raw.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = ((i * 7 + j * 13) % 37 == 0 || j == 0 || j == 63) as u8;
            }
        }
        let mut want = [[0u8; 64]; 64];
        for y in 0..64 {
            for x in 0..64 {
                if raw[y][x] != 0 {
                    disc(&mut want, (x, y), 3, |v| *v = 1);
                }
            }
        }
        let mut got = [[0u8; 64]; 64];
        assert!(inflate_bits(&raw, &mut got, 3));
        assert_eq!(got, want);
        assert!(!inflate_bits(&[[0u8; 65]; 65], &mut [[0u8; 65]; 65], 3));
    }

    fn params() -> PatchParams {
        PatchParams {
            cell_m: 0.075,
            c_f: 1,
            c_o: 50,
            c_t: 8,
            occ_ratio: 7,
            inflate_cells: 3,
            max_range: 3.5,
        }
    }

    #[test]
    fn beams_mark_free_and_hit_cells() {
        let mut m = MapPatch::<64>::new();
        let pose = Pose2 {
            x: 0.0375,
            y: 0.0375,
            yaw: 0.0,
        };
        m.follow(MapPatch::<64>::global((pose.x, pose.y), 0.075).unwrap());
        let mut ranges = [3.5f32; N_BEAMS];
        ranges[0] = 1.0; // wall 1 m ahead
        m.add_scan(&pose, &ranges, &params());
        let hit = m
            .local(MapPatch::<64>::global((1.0375, 0.0375), 0.075).unwrap())
            .unwrap();
        assert_eq!(m.cell(hit.0, hit.1, 7), Cell::Occupied);
        let mid = m
            .local(MapPatch::<64>::global((0.5, 0.0375), 0.075).unwrap())
            .unwrap();
        assert_eq!(m.cell(mid.0, mid.1, 7), Cell::Free);
        // Occupied needs o / f > 7: eight free passes (50 / 8 < 7) clear a single hit.
        for _ in 0..8 {
            m.bump_free(hit, &params());
        }
        assert_eq!(m.cell(hit.0, hit.1, 7), Cell::Free);
    }

    #[test]
    fn temporary_counter_decays() {
        let mut m = MapPatch::<32>::new();
        m.follow((0, 0));
        let c = m.local((0, 0)).unwrap();
        m.bump_occ(c, &params());
        assert_eq!(m.temp[c.1][c.0], 8);
        let pose = Pose2 {
            x: 10.0,
            y: 10.0,
            yaw: 0.0,
        }; // outside: scan only decays
        for _ in 0..8 {
            m.add_scan(&pose, &[3.5; N_BEAMS], &params());
        }
        assert_eq!(m.temp[c.1][c.0], 0);
    }

    #[test]
    fn inflation_neighbours_and_clearing() {
        let mut m = MapPatch::<32>::new();
        m.follow((16, 16));
        let c = m.local((16, 16)).unwrap();
        m.occ[c.1][c.0] = 50;
        m.build_blocked(&params(), &[], 0.105, &[]);
        assert_eq!(m.blocked()[c.1][c.0 + 3], 1);
        assert_eq!(m.blocked()[c.1][c.0 + 4], 0);
        assert_eq!(m.blocked()[c.1 + 2][c.0 + 2], 1);
        assert_eq!(m.blocked()[c.1 + 3][c.0 + 3], 0);
        m.build_blocked(&params(), &[], 0.105, &[c]);
        assert_eq!(m.blocked()[c.1][c.0], 0);
        let q = m.centre((5, 5), 0.075).unwrap();
        m.build_blocked(&params(), &[q], 0.105, &[]);
        assert_eq!(m.blocked()[5][5 + 5], 1); // radius 2 cells + inflation 3
        assert_eq!(m.blocked()[5][5 + 6], 0);
    }

    #[test]
    fn window_follows_and_keeps_overlap() {
        let mut m = MapPatch::<32>::new();
        m.follow((0, 0));
        let c = m.local((3, 3)).unwrap();
        m.occ[c.1][c.0] = 50;
        m.follow((2, 2)); // inside the dead band: no move
        assert_eq!(m.origin(), Some((-16, -16)));
        m.follow((12, 0));
        assert_eq!(m.origin(), Some((-4, -16)));
        let c2 = m.local((3, 3)).unwrap();
        assert_eq!(m.occ[c2.1][c2.0], 50);
        m.follow((-40, -40));
        assert!(m.occ.iter().all(|r| r.iter().all(|v| *v == 0)));
    }

    #[test]
    fn tiles_fill_the_base_and_own_evidence_wins() {
        let mut m = MapPatch::<32>::new();
        m.follow((16, 16));
        let mut cells = heapless::Vec::new();
        for _ in 0..4 {
            cells.push(0b10_10_10_10u8).unwrap(); // 16 cells occupied
        }
        let t = MapTile {
            version: 1,
            origin_x: 10,
            origin_y: 10,
            width: 4,
            height: 4,
            cells,
        };
        m.apply_tile(&t);
        let c = m.local((11, 11)).unwrap();
        assert_eq!(m.cell(c.0, c.1, 7), Cell::Occupied);
        m.free[c.1][c.0] = 3;
        assert_eq!(m.cell(c.0, c.1, 7), Cell::Free);
    }

    #[test]
    fn garbage_scan_never_panics() {
        let mut m = MapPatch::<16>::new();
        m.follow((0, 0));
        let r = [
            f32::NAN,
            f32::INFINITY,
            -5.0,
            1e30,
            0.0,
            3.4,
            1.0,
            2.0,
            0.1,
            0.2,
            0.3,
            0.4,
            0.5,
            0.6,
            0.7,
            0.8,
            0.9,
            1.1,
            1.2,
            1.3,
            1.4,
            1.5,
            1.6,
            1.7,
        ];
        m.add_scan(
            &Pose2 {
                x: 0.1,
                y: 0.1,
                yaw: 1e9,
            },
            &r,
            &params(),
        );
        m.add_scan(
            &Pose2 {
                x: 1e20,
                y: 0.1,
                yaw: 0.0,
            },
            &r,
            &params(),
        );
        m.build_blocked(
            &params(),
            &[(f32::NAN, 0.0), (1e30, 1e30)],
            f32::NAN,
            &[(99, 99)],
        );
    }
}
