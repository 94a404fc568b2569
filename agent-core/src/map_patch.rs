//! The local map patch (Phase 2, line 3-4): an `S x S` window of the global map around the robot.
//!
//! - The base layer comes from the cloud's `MapTile`s (Phase 1 map, Algorithm 2 line 16).
//! - Every step the robot adds its own beams with the Phase 1 counters: each crossed cell gets
//!   free += c_f, the hit cell occupied += c_o and temporary += c_t; the temporary counter decays by
//!   1 per update. Own evidence, where there is any, wins over the tile (it is newer).
//! - A cell is occupied when occupied / free > 7 (docs/paper-facts.md#phase-1-map), and temporarily occupied while
//!   its temporary counter is positive; neighbours' predicted positions are painted as temporary
//!   obstacles; everything occupied is inflated by 3 cells; the robot's and the goal's cells are
//!   cleared.
//!
//! Cells use global indices `floor(x / cell_m)` (world origin at the corner of cell (0, 0)), the
//! same indexing as `MapTile::origin_x/y`. The window follows the robot: when the robot is more than
//! S/4 cells from the centre it re-centres, keeping the overlap; new cells start unknown.

use crate::config::MapConfig;
use crate::observation::{beam_end, sanitize_range, sin_cos};
use shared::{Cell, MapTile, Pose2, N_BEAMS};

/// Counters are halved together when one would pass this (keeps the ratio).
const COUNT_LIMIT: u16 = 60_000;

/// What the patch needs from the robot's config: the Phase 1 constants and thresholds
/// (`[agent.map]`) and the lidar's range (a beam at it hit nothing).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PatchParams {
    pub map: MapConfig,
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
    /// Bit `x` of row `y`: `cell(x, y) == Occupied`, kept up to date by every counter or tile
    /// change (patches up to [`BIT_ROWS_MAX`] cells wide), so a step does not re-derive all cells.
    occ_bits: [Row; S],
    /// Bit `x` of row `y`: temporary counter positive (set by the decay pass of each scan).
    temp_bits: [Row; S],
    /// The bit rows must be re-derived (window moved, tile applied) before the next use.
    bits_stale: bool,
}

/// Widest patch with the bit-row fast path (two 32-bit words per row; wider ones use the
/// byte-per-cell path, the same result).
pub const BIT_ROWS_MAX: usize = 64;

/// One patch row as bits, cell x at bit `x % 32` of word `x / 32`.
type Row = [u32; 2];

#[inline(always)]
fn row_get(r: &Row, x: usize) -> bool {
    (r[(x >> 5) & 1] >> (x & 31)) & 1 != 0
}

#[inline(always)]
fn row_put(r: &mut Row, x: usize, v: bool) {
    let w = &mut r[(x >> 5) & 1];
    let b = 1u32 << (x & 31);
    *w = (*w & !b) | if v { b } else { 0 };
}

/// `r` shifted toward higher x by `k` (1..=31) cells.
#[inline(always)]
fn row_shl(r: Row, k: u32) -> Row {
    [r[0] << k, (r[1] << k) | (r[0] >> (32 - k))]
}

/// `r` shifted toward lower x by `k` (1..=31) cells.
#[inline(always)]
fn row_shr(r: Row, k: u32) -> Row {
    [(r[0] >> k) | (r[1] << (32 - k)), r[1] >> k]
}

#[inline(always)]
fn row_or(a: Row, b: Row) -> Row {
    [a[0] | b[0], a[1] | b[1]]
}

/// Bits of the cells `0..S`.
const fn row_mask(s: usize) -> Row {
    match s {
        0 => [0, 0],
        1..=31 => [(1u32 << s) - 1, 0],
        32 => [u32::MAX, 0],
        33..=63 => [u32::MAX, (1u32 << (s - 32)) - 1],
        _ => [u32::MAX, u32::MAX],
    }
}

/// Bits x0..=x1 of a 64-bit row (both within 0..64, x0 <= x1).
fn span_mask(x0: i64, x1: i64) -> u64 {
    let hi = if x1 >= 63 {
        u64::MAX
    } else {
        (1u64 << (x1 + 1)) - 1
    };
    hi & !((1u64 << x0.clamp(0, 63)) - 1)
}

/// Cells x0..=x1 (at most 63) of a row set: one mask, not a bit per cell.
fn row_run(x0: usize, x1: usize) -> Row {
    let x1 = x1.min(63);
    if x0 > x1 {
        return [0, 0];
    }
    let m = span_mask(x0 as i64, x1 as i64);
    [m as u32, (m >> 32) as u32]
}

/// Per row offset |dy| (0..=8), the largest |dx| still inflated at radius `r` cells: with
/// `from_edge` false, cell centres within r (`dx^2 + dy^2 <= r^2`); with it true, cells whose centre
/// is within r cells of some point of the obstacle cell (`(|dx| - 1/2)^2 + (|dy| - 1/2)^2 <= r^2`,
/// each term counted from 0), i.e. the robot's clearance is r cells from the obstacle's edge, not
/// its centre. -1: no cell on that row.
pub fn inflation_reach(r: i32, from_edge: bool) -> [i32; 9] {
    let r = r.clamp(0, 8);
    let mut reach = [-1i32; 9];
    for (dy, w) in reach.iter_mut().enumerate() {
        let dy = dy as i32;
        // In half cells: (2|dx| - 1)^2 + (2|dy| - 1)^2 <= (2r)^2, terms below 0 count as 0.
        let inside = |dx: i32| {
            if from_edge {
                let a = (2 * dx - 1).max(0);
                let b = (2 * dy - 1).max(0);
                a * a + b * b <= 4 * r * r
            } else {
                dx * dx + dy * dy <= r * r
            }
        };
        if !inside(0) {
            continue;
        }
        let mut dx = 0;
        while dx < 16 && inside(dx + 1) {
            dx += 1;
        }
        *w = dx;
    }
    reach
}

impl<const S: usize> Default for MapPatch<S> {
    fn default() -> Self {
        Self::new()
    }
}

fn cell_of(v: f32, cell_m: f32) -> Option<i32> {
    let c = crate::fmath::floor(v / cell_m);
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
            occ_bits: [[0; 2]; S],
            temp_bits: [[0; 2]; S],
            bits_stale: true,
        }
    }

    /// Whether this patch uses the bit rows.
    const BITS: bool = S <= BIT_ROWS_MAX;

    /// Re-derives the occupancy bit of cell (x, y) from its counters and the tile.
    #[inline]
    fn refresh(&mut self, x: usize, y: usize, occ_ratio: u16) {
        if Self::BITS && x < S && y < S {
            let v = self.cell(x, y, occ_ratio) == Cell::Occupied;
            row_put(&mut self.occ_bits[y], x, v);
        }
    }

    /// Re-derives every occupancy and temporary bit (after the window moved, or tests that set
    /// counters directly).
    pub fn refresh_all(&mut self, occ_ratio: u16) {
        if !Self::BITS {
            return;
        }
        for y in 0..S {
            for x in 0..S {
                self.refresh(x, y, occ_ratio);
                row_put(&mut self.temp_bits[y], x, self.temp[y][x] > 0);
            }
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
        if Self::BITS {
            // Uncovered cells are unseen and unknown: not occupied, no temporary counter.
            shift_bits(&mut self.occ_bits, dx, dy);
            shift_bits(&mut self.temp_bits, dx, dy);
        }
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
        self.bits_stale = true;
    }

    /// One update with the robot's own beams (Phase 1 counters; temporary counters decay first).
    pub fn add_scan(&mut self, pose: &Pose2, ranges: &[f32; N_BEAMS], p: &PatchParams) {
        if !pose.is_finite() || self.origin.is_none() {
            return;
        }
        if self.bits_stale {
            self.refresh_all(p.map.occ_ratio);
            self.bits_stale = false;
        }
        if Self::BITS {
            decay_with_bits(&mut self.temp, &mut self.temp_bits);
        } else {
            for row in self.temp.iter_mut() {
                for t in row.iter_mut() {
                    *t = t.saturating_sub(1);
                }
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
        let was_unseen = self.free[y][x] == 0;
        if self.free[y][x] > COUNT_LIMIT.saturating_sub(p.map.c_f) {
            self.free[y][x] /= 2;
            self.occ[y][x] /= 2;
        }
        self.free[y][x] = self.free[y][x].saturating_add(p.map.c_f);
        // More free evidence can only clear the bit, or hand the cell from the tile to the
        // counters: only then can the state change.
        if Self::BITS && (was_unseen || row_get(&self.occ_bits[y], x)) {
            self.refresh(x, y, p.map.occ_ratio);
        }
    }

    fn bump_occ(&mut self, c: (usize, usize), p: &PatchParams) {
        let (x, y) = c;
        if self.occ[y][x] > COUNT_LIMIT.saturating_sub(p.map.c_o) {
            self.free[y][x] /= 2;
            self.occ[y][x] /= 2;
        }
        self.occ[y][x] = self.occ[y][x].saturating_add(p.map.c_o);
        self.temp[y][x] = self.temp[y][x].saturating_add(p.map.c_t);
        if Self::BITS {
            self.refresh(x, y, p.map.occ_ratio);
            row_put(&mut self.temp_bits[y], x, self.temp[y][x] > 0);
        }
    }

    /// Walks the cells from `a` to `b` (grid traversal, Amanatides-Woo): crossed cells are free, the
    /// end cell is occupied when `hit`, else free too.
    fn ray(&mut self, a: (f32, f32), b: (f32, f32), hit: bool, p: &PatchParams) {
        let (Some(ga), Some(gb)) = (Self::global(a, p.map.cell_m), Self::global(b, p.map.cell_m))
        else {
            return;
        };
        let (x, y) = ga;
        let (dx, dy) = (b.0 - a.0, b.1 - a.1);
        let step_x = if dx > 0.0 { 1 } else { -1 };
        let step_y = if dy > 0.0 { 1 } else { -1 };
        let next_bx = if dx > 0.0 {
            (x + 1) as f32 * p.map.cell_m
        } else {
            x as f32 * p.map.cell_m
        };
        let next_by = if dy > 0.0 {
            (y + 1) as f32 * p.map.cell_m
        } else {
            y as f32 * p.map.cell_m
        };
        let inf = f32::INFINITY;
        let mut t_max_x = if dx != 0.0 { (next_bx - a.0) / dx } else { inf };
        let mut t_max_y = if dy != 0.0 { (next_by - a.1) / dy } else { inf };
        let t_dx = if dx != 0.0 {
            p.map.cell_m / libm::fabsf(dx)
        } else {
            inf
        };
        let t_dy = if dy != 0.0 {
            p.map.cell_m / libm::fabsf(dy)
        } else {
            inf
        };
        // The exact traversal from ga to gb takes one step per cell boundary crossed.
        let max_steps =
            (gb.0 - ga.0).unsigned_abs() as usize + (gb.1 - ga.1).unsigned_abs() as usize;
        let Some(o) = self.origin else {
            return;
        };
        // Local coordinates: one unsigned compare per axis tells "inside the window".
        let (mut lx, mut ly) = (x.wrapping_sub(o.0), y.wrapping_sub(o.1));
        let (ex, ey) = (gb.0.wrapping_sub(o.0), gb.1.wrapping_sub(o.1));
        let inside = |x: i32, y: i32| (x as u32) < S as u32 && (y as u32) < S as u32;
        let mut was_inside = false;
        for _ in 0..max_steps {
            if lx == ex && ly == ey {
                break;
            }
            if inside(lx, ly) {
                self.bump_free((lx as usize, ly as usize), p);
                was_inside = true;
            } else if was_inside {
                // Left the (convex) window: no later cell of this ray is inside it.
                return;
            }
            if t_max_x < t_max_y {
                lx += step_x;
                t_max_x += t_dx;
            } else {
                ly += step_y;
                t_max_y += t_dy;
            }
        }
        if inside(ex, ey) {
            let c = (ex as usize, ey as usize);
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

    /// Distance (m) from `p` to the nearest occupied cell (the cell's square, so an obstacle
    /// anywhere in it is at least this far) among the cells within `reach` cells of `p`'s cell;
    /// infinity when there is none, `p` is outside the window or not finite. Rows farther than
    /// `max_m` are not searched (a caller that already knows an obstacle that near). Reads the
    /// occupancy bit rows when they are current (two bit scans per row), else the counters.
    /// Used by the safety shield: the patch holds what the robot's beams hit in earlier steps
    /// and the known map's tiles, where one scan's 24 hit points leave gaps.
    pub fn occupied_distance(
        &self,
        p: (f32, f32),
        cell_m: f32,
        reach: usize,
        occ_ratio: u16,
        max_m: f32,
    ) -> f32 {
        let (Some(o), Some(g)) = (self.origin, Self::global(p, cell_m)) else {
            return f32::INFINITY;
        };
        let (cx, cy) = (g.0 as i64 - o.0 as i64, g.1 as i64 - o.1 as i64);
        let (r, s) = (reach.min(S) as i64, S as i64);
        if cx < -r || cy < -r || cx >= s + r || cy >= s + r {
            return f32::INFINITY;
        }
        // Distance along one axis from coordinate `v` to cell `i`'s interval.
        let axis = |v: f32, i: i64, origin: i32| {
            let lo = (origin as i64 + i) as f32 * cell_m;
            crate::fmath::max(crate::fmath::max(lo - v, v - (lo + cell_m)), 0.0)
        };
        let mut best = f32::INFINITY;
        let (x0, x1) = ((cx - r).max(0), (cx + r).min(s - 1));
        if x0 > x1 {
            return best;
        }
        for y in (cy - r).max(0)..=(cy + r).min(s - 1) {
            let dy = axis(p.1, y, o.1);
            if dy >= best || dy >= max_m {
                continue;
            }
            let mut consider = |x: i64| {
                let dx = axis(p.0, x, o.0);
                best = crate::fmath::min(best, crate::fmath::sqrt(dx * dx + dy * dy));
            };
            if Self::BITS && !self.bits_stale {
                let row = self.occ_bits[y as usize];
                let bits = ((row[1] as u64) << 32 | row[0] as u64) & span_mask(x0, x1);
                if bits == 0 {
                    continue;
                }
                // The nearest set bit at or left of cx, and at or right of it.
                let at = cx.clamp(x0, x1);
                let left = bits & span_mask(0, at);
                if left != 0 {
                    consider(63 - left.leading_zeros() as i64);
                }
                let right = bits & !span_mask(0, at);
                if right != 0 {
                    consider(right.trailing_zeros() as i64);
                }
            } else {
                for x in x0..=x1 {
                    if self.cell(x as usize, y as usize, occ_ratio) == Cell::Occupied {
                        consider(x);
                    }
                }
            }
        }
        best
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
        self.build_blocked_with(p, temporary, neighbour_radius_m, clear, false)
    }

    /// [`MapPatch::build_blocked`]; `from_edge` measures the inflation radius from the obstacle
    /// cell's edge instead of its centre (see [`inflation_reach`]).
    pub fn build_blocked_with(
        &mut self,
        p: &PatchParams,
        temporary: &[(f32, f32)],
        neighbour_radius_m: f32,
        clear: &[(usize, usize)],
        from_edge: bool,
    ) {
        let rn = libm::ceilf(neighbour_radius_m / p.map.cell_m).clamp(0.0, 8.0) as i32;
        let r = p.map.inflate_cells.min(8) as i32;
        let reach = inflation_reach(r, from_edge);
        if Self::BITS {
            if self.bits_stale {
                self.refresh_all(p.map.occ_ratio);
                self.bits_stale = false;
            }
            let mut raw = [[0u32; 2]; S];
            for (d, (o, t)) in raw
                .iter_mut()
                .zip(self.occ_bits.iter().zip(&self.temp_bits))
            {
                *d = row_or(*o, *t);
            }
            for q in temporary {
                if let Some((cx, cy)) = Self::global(*q, p.map.cell_m).and_then(|g| self.local(g)) {
                    // Exclusive ranges in the hot loops: `..=` costs an end flag per step.
                    for dy in -rn..rn + 1 {
                        let y = cy as i32 + dy;
                        if y < 0 || y >= S as i32 {
                            continue;
                        }
                        let mut w = 0;
                        while (w + 1) * (w + 1) + dy * dy <= rn * rn {
                            w += 1;
                        }
                        let x0 = (cx as i32 - w).max(0) as usize;
                        let x1 = ((cx as i32 + w) as usize).min(S - 1);
                        let row = &mut raw[y as usize];
                        *row = row_or(*row, row_run(x0, x1));
                    }
                }
            }
            dilate_rows(&raw, &mut self.blocked, &reach);
        } else {
            for y in 0..S {
                for x in 0..S {
                    self.raw[y][x] = (self.cell(x, y, p.map.occ_ratio) == Cell::Occupied
                        || self.temp[y][x] > 0) as u8;
                }
            }
            for q in temporary {
                if let Some(c) = Self::global(*q, p.map.cell_m).and_then(|g| self.local(g)) {
                    disc(&mut self.raw, c, rn, |v| *v = 1);
                }
            }
            inflate(&self.raw, &mut self.row_dist, &mut self.blocked, &reach);
        }
        for c in clear {
            if c.0 < S && c.1 < S {
                self.blocked[c.1][c.0] = 0;
            }
        }
    }
}

/// Decrements every positive temporary counter by one (four cells per 32-bit word) and writes the
/// bits of those still positive. On entry `bits` are exactly the positive counters (every write
/// of `temp` sets its bit: the decay, `bump_occ`, `refresh_all`, the window's shift), so only the
/// groups of four cells with a bit set are read: the others hold zeros, which stay zero.
fn decay_with_bits<const S: usize>(temp: &mut [[u8; S]; S], bits: &mut [Row; S]) {
    for (row, b) in temp.iter_mut().zip(bits.iter_mut()) {
        let old = *b;
        *b = [0, 0];
        for (w, word) in old.into_iter().enumerate() {
            let mut m = word;
            while m != 0 {
                let x = 32 * w + (m.trailing_zeros() & !3) as usize;
                m &= !(0xF << (x & 31));
                match row.get_mut(x..x + 4) {
                    Some(c) => {
                        let v = u32::from_le_bytes([c[0], c[1], c[2], c[3]]);
                        // High bit of each byte: byte non-zero.
                        let nz = (((v & 0x7f7f_7f7f) + 0x7f7f_7f7f) | v) & 0x8080_8080;
                        let d = v - (nz >> 7);
                        c.copy_from_slice(&d.to_le_bytes());
                        let nz2 = (((d & 0x7f7f_7f7f) + 0x7f7f_7f7f) | d) & 0x8080_8080;
                        // Bytes' flags at bits 7, 15, 23, 31 -> four adjacent bits.
                        let four = ((nz2 >> 7).wrapping_mul(0x0020_4081) >> 21) & 0xF;
                        b[(x >> 5) & 1] |= four << (x & 31);
                    }
                    // The last cells of a row whose width is not a multiple of four.
                    None => {
                        for (k, t) in row.iter_mut().enumerate().skip(x) {
                            *t = t.saturating_sub(1);
                            if *t > 0 {
                                row_put(b, k, true);
                            }
                        }
                    }
                }
            }
        }
    }
}

/// `out[y][x] = 1` iff some set bit of `raw` lies at (x + dx, y + dy) with |dx| <= reach[|dy|].
/// Each source row is dilated horizontally once per distinct width (not once per row offset), and
/// patches up to 32 cells wide touch only the first word of a row.
fn dilate_rows<const S: usize>(raw: &[Row; S], out: &mut [[u8; S]; S], reach: &[i32; 9]) {
    let one = S <= 32;
    let mask = row_mask(S);
    let r = reach.iter().rposition(|w| *w >= 0).unwrap_or(0) as i32;
    let mut acc = [[0u32; 2]; S];
    let mut h = [[0u32; 2]; S];
    let mut done = [false; 9];
    for dy0 in 0..r as usize + 1 {
        let w = reach[dy0];
        if w < 0 || done[dy0] {
            continue;
        }
        // Rows dilated by w cells.
        for (d, m) in h.iter_mut().zip(raw.iter()) {
            let mut v = *m;
            if one {
                for k in 1..w.min(31) as u32 + 1 {
                    v[0] |= (m[0] << k) | (m[0] >> k);
                }
            } else {
                for k in 1..w.min(31) as u32 + 1 {
                    v = row_or(v, row_or(row_shl(*m, k), row_shr(*m, k)));
                }
            }
            *d = v;
        }
        // Every row offset with this width.
        for dy in dy0..r as usize + 1 {
            if reach[dy] != w {
                continue;
            }
            done[dy] = true;
            if dy >= S {
                continue;
            }
            // acc[y] |= h[y + dy] and h[y - dy].
            for (a, hv) in acc[..S - dy].iter_mut().zip(&h[dy..]) {
                a[0] |= hv[0];
                if !one {
                    a[1] |= hv[1];
                }
            }
            if dy > 0 {
                for (a, hv) in acc[dy..].iter_mut().zip(&h[..S - dy]) {
                    a[0] |= hv[0];
                    if !one {
                        a[1] |= hv[1];
                    }
                }
            }
        }
    }
    for (a, dst) in acc.iter().zip(out.iter_mut()) {
        unpack_row([a[0] & mask[0], a[1] & mask[1]], dst);
    }
}

/// Bytes 0/1 of four cells from a nibble.
const NIBBLE_BYTES: [u32; 16] = {
    let mut t = [0u32; 16];
    let mut n = 0;
    while n < 16 {
        let mut v = 0u32;
        let mut b = 0;
        while b < 4 {
            if n & (1 << b) != 0 {
                v |= 1 << (8 * b);
            }
            b += 1;
        }
        t[n] = v;
        n += 1;
    }
    t
};

/// Writes the row's bits as bytes 0/1.
fn unpack_row<const S: usize>(bits: Row, dst: &mut [u8; S]) {
    let mut chunks = dst.chunks_exact_mut(4);
    let mut x = 0usize;
    for c in &mut chunks {
        let nib = (bits[(x >> 5) & 1] >> (x & 31)) & 0xF;
        c.copy_from_slice(&NIBBLE_BYTES[nib as usize].to_le_bytes());
        x += 4;
    }
    for v in chunks.into_remainder() {
        *v = row_get(&bits, x) as u8;
        x += 1;
    }
}

/// `out[y][x] = 1` iff some `raw` cell lies at (x + dx, y + dy) with |dx| <= reach[|dy|] (for
/// `reach` from [`inflation_reach`]: the union of the inflation shapes over the raw cells), in
/// O(S^2 r) instead of O(obstacles r^2). First the distance along each row to the nearest raw cell
/// (two passes, capped), then, per cell, whether a row `dy` away has one within reach. The
/// byte-per-cell path for patches wider than [`BIT_ROWS_MAX`], and the tests' reference.
#[allow(clippy::needless_range_loop)]
fn inflate<const S: usize>(
    raw: &[[u8; S]; S],
    row_dist: &mut [[u8; S]; S],
    out: &mut [[u8; S]; S],
    reach: &[i32; 9],
) {
    let r = reach.iter().rposition(|w| *w >= 0).unwrap_or(0) as i32;
    let wmax = reach.iter().copied().max().unwrap_or(0).max(0);
    let cap = (wmax + 1).clamp(1, 255) as u8;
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
    for y in 0..S {
        for x in 0..S {
            let mut b = 0u8;
            for dy in -r..=r {
                let yy = y as i32 + dy;
                let w = reach[dy.unsigned_abs() as usize];
                if yy < 0 || yy >= S as i32 || w < 0 {
                    continue;
                }
                if (row_dist[yy as usize][x] as i32) <= w {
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

/// Moves the contents so that new[y][x] = old[y + dy][x + dx]; uncovered cells become 0. Row by
/// row with slice copies (the window moves every few steps; this is 4 layers of S x S cells).
fn shift<T: Copy + Default, const S: usize>(g: &mut [[T; S]; S], dx: i32, dy: i32) {
    let s = S as i32;
    let blank = [T::default(); S];
    if dx.abs() >= s || dy.abs() >= s {
        g.fill(blank);
        return;
    }
    // Rows: new[y] = old[y + dy] (copy in the direction that does not overwrite sources first).
    if dy > 0 {
        g.copy_within(dy as usize.., 0);
        for r in g[(s - dy) as usize..].iter_mut() {
            *r = blank;
        }
    } else if dy < 0 {
        let d = (-dy) as usize;
        g.copy_within(..S - d, d);
        for r in g[..d].iter_mut() {
            *r = blank;
        }
    }
    // Within each row: new[x] = old[x + dx].
    if dx != 0 {
        for row in g.iter_mut() {
            if dx > 0 {
                let d = dx as usize;
                row.copy_within(d.., 0);
                row[S - d..].fill(T::default());
            } else {
                let d = (-dx) as usize;
                row.copy_within(..S - d, d);
                row[..d].fill(T::default());
            }
        }
    }
}

/// [`shift`] for bit rows (new bit (x, y) = old bit (x + dx, y + dy), 0 where uncovered).
fn shift_bits<const S: usize>(g: &mut [Row; S], dx: i32, dy: i32) {
    let s = S as i32;
    if dx.abs() >= s || dy.abs() >= s {
        g.fill([0, 0]);
        return;
    }
    if dy > 0 {
        g.copy_within(dy as usize.., 0);
        g[(s - dy) as usize..].fill([0, 0]);
    } else if dy < 0 {
        let d = (-dy) as usize;
        g.copy_within(..S - d, d);
        g[..d].fill([0, 0]);
    }
    let mask = row_mask(S);
    for r in g.iter_mut() {
        let v = u64::from(r[0]) | (u64::from(r[1]) << 32);
        let v = if dx > 0 {
            v >> dx
        } else if dx < 0 {
            v << (-dx)
        } else {
            v
        };
        *r = [(v as u32) & mask[0], ((v >> 32) as u32) & mask[1]];
    }
}

#[cfg(test)]
#[allow(
    clippy::needless_range_loop,
    clippy::manual_is_multiple_of,
    clippy::unnecessary_cast
)]
mod tests {
    use super::*;

    /// The inflation shape of one cell at (0, 0): offsets (dx, dy) it covers.
    fn covered(r: i32, from_edge: bool, dx: i32, dy: i32) -> bool {
        if from_edge {
            let a = (2 * dx.abs() - 1).max(0);
            let b = (2 * dy.abs() - 1).max(0);
            a * a + b * b <= 4 * r * r
        } else {
            dx * dx + dy * dy <= r * r
        }
    }

    #[allow(clippy::needless_range_loop)]
    fn union_of_shapes<const N: usize>(raw: &[[u8; N]; N], r: i32, e: bool) -> [[u8; N]; N] {
        let mut want = [[0u8; N]; N];
        for y in 0..N {
            for x in 0..N {
                for yy in 0..N {
                    for xx in 0..N {
                        if raw[yy][xx] != 0
                            && covered(r, e, x as i32 - xx as i32, y as i32 - yy as i32)
                        {
                            want[y][x] = 1;
                        }
                    }
                }
            }
        }
        want
    }

    fn to_rows<const N: usize>(raw: &[[u8; N]; N]) -> [Row; N] {
        let mut rows = [[0u32; 2]; N];
        for (r, src) in rows.iter_mut().zip(raw.iter()) {
            for (x, v) in src.iter().enumerate() {
                row_put(r, x, *v != 0);
            }
        }
        rows
    }

    #[test]
    fn inflate_equals_the_union_of_shapes() {
        let mut rng = crate::exploration::XorShift::new(7);
        for trial in 0..300 {
            let mut raw = [[0u8; 20]; 20];
            let density = trial % 10;
            for row in raw.iter_mut() {
                for c in row.iter_mut() {
                    *c = (rng.next_u64() % 40 < density as u64) as u8;
                }
            }
            let r = (trial % 9) as i32;
            let e = trial % 2 == 1;
            let want = union_of_shapes(&raw, r, e);
            let reach = inflation_reach(r, e);
            let (mut scratch, mut got) = ([[0u8; 20]; 20], [[9u8; 20]; 20]);
            inflate(&raw, &mut scratch, &mut got, &reach);
            assert_eq!(got, want, "trial {trial}, r {r}, edge {e}");
            let mut got = [[9u8; 20]; 20];
            dilate_rows(&to_rows(&raw), &mut got, &reach);
            assert_eq!(got, want, "bits: trial {trial}, r {r}, edge {e}");
        }
        // The full two-word width and the word boundary.
        let mut raw = [[0u8; 64]; 64];
        for (i, row) in raw.iter_mut().enumerate() {
            for (j, c) in row.iter_mut().enumerate() {
                *c = ((i * 7 + j * 13) % 37 == 0 || j == 0 || j == 63 || j == 31) as u8;
            }
        }
        for e in [false, true] {
            let want = union_of_shapes(&raw, 3, e);
            let mut got = [[0u8; 64]; 64];
            dilate_rows(&to_rows(&raw), &mut got, &inflation_reach(3, e));
            assert_eq!(got, want, "edge {e}");
        }
    }

    #[test]
    fn edge_inflation_keeps_the_robot_radius_from_the_obstacle_edge() {
        // r = 3 cells from the edge: (0, 3), (1, 3), (2, 3) covered, (3, 3) and (0, 4) not.
        let reach = inflation_reach(3, true);
        assert_eq!(&reach[..5], &[3, 3, 3, 2, -1]);
        assert_eq!(&inflation_reach(3, false)[..5], &[3, 2, 2, 0, -1]);
        // Any point of an obstacle cell is at least 3 cells from the centre of every cell left
        // free; with centre-to-centre inflation a free cell's centre can be 2.5 cells from it.
        for dy in 0..6i32 {
            for dx in 0..6i32 {
                let free = dx > reach[dy as usize].max(-1) || reach[dy as usize] < 0;
                let gap = (((dx as f32 - 0.5).max(0.0)).powi(2)
                    + ((dy as f32 - 0.5).max(0.0)).powi(2))
                .sqrt();
                if free {
                    assert!(gap > 3.0, "({dx}, {dy}) free at {gap} cells");
                }
            }
        }
    }

    #[test]
    fn swar_decay_equals_the_byte_loop() {
        let mut rng = crate::exploration::XorShift::new(3);
        for _ in 0..50 {
            let mut t = [[0u8; 23]; 23];
            for row in t.iter_mut() {
                for c in row.iter_mut() {
                    let v = rng.next_u64();
                    *c = if v % 3 == 0 {
                        0
                    } else {
                        (v >> 8) as u8 % 4 + (v % 7 == 0) as u8 * 250
                    };
                }
            }
            let mut want = t;
            for row in want.iter_mut() {
                for c in row.iter_mut() {
                    *c = c.saturating_sub(1);
                }
            }
            let mut bits = [[0u32; 2]; 23];
            for y in 0..23 {
                for x in 0..23 {
                    row_put(&mut bits[y], x, t[y][x] > 0);
                }
            }
            decay_with_bits(&mut t, &mut bits);
            assert_eq!(t, want);
            for y in 0..23 {
                for x in 0..23 {
                    assert_eq!(row_get(&bits[y], x), want[y][x] > 0);
                }
            }
        }
    }

    /// The bit-row patch (S <= 64) and the byte path (S > 64, forced here by comparing a 64 patch
    /// against a reference built from `cell()`) give the same blocked grid after scans, tiles and
    /// window moves.
    #[test]
    fn bit_rows_track_the_counters() {
        let mut m = MapPatch::<32>::new();
        let p = params();
        let mut rng = crate::exploration::XorShift::new(11);
        let mut pose = Pose2 {
            x: 1.0,
            y: 1.0,
            yaw: 0.0,
        };
        let (mut origin, mut moves) = (None, 0);
        for step in 0..200 {
            // Circles drifting along +x then -y: the window moves in both axes now and then.
            pose.x += 0.05 * libm::cosf(pose.yaw) + if step < 100 { 0.03 } else { 0.0 };
            pose.y += 0.05 * libm::sinf(pose.yaw) - if step >= 100 { 0.03 } else { 0.0 };
            pose.yaw += 0.1;
            let mut ranges = [3.5f32; N_BEAMS];
            for r in ranges.iter_mut() {
                if rng.next_u64() % 3 == 0 {
                    *r = 0.2 + rng.next_f32() * 1.5;
                }
            }
            let g = MapPatch::<32>::global((pose.x, pose.y), p.map.cell_m).unwrap();
            m.follow(g);
            m.add_scan(&pose, &ranges, &p);
            if m.origin() != origin {
                moves += 1;
                origin = m.origin();
            }
            m.build_blocked_with(&p, &[(pose.x + 0.5, pose.y)], 0.105, &[], step % 2 == 0);
            let mut raw = [[0u8; 32]; 32];
            for y in 0..32 {
                for x in 0..32 {
                    raw[y][x] =
                        (m.cell(x, y, p.map.occ_ratio) == Cell::Occupied || m.temp[y][x] > 0) as u8;
                }
            }
            if let Some(c) = MapPatch::<32>::global((pose.x + 0.5, pose.y), p.map.cell_m)
                .and_then(|g| m.local(g))
            {
                disc(&mut raw, c, 2, |v| *v = 1);
            }
            let want = union_of_shapes(&raw, 3, step % 2 == 0);
            assert_eq!(m.blocked(), &want, "step {step}");
        }
        assert!(moves >= 5, "the window moved only {moves} times");
    }

    fn params() -> PatchParams {
        PatchParams {
            map: MapConfig::DEFAULT,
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
        m.refresh_all(7);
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

    /// Brute force: the nearest occupied cell square within `reach` cells of `p`'s cell.
    fn nearest_brute<const N: usize>(m: &MapPatch<N>, p: (f32, f32), reach: i32) -> f32 {
        let cell = 0.075;
        let g = MapPatch::<N>::global(p, cell).unwrap();
        let mut best = f32::INFINITY;
        for gy in g.1 - reach..=g.1 + reach {
            for gx in g.0 - reach..=g.0 + reach {
                let Some((x, y)) = m.local((gx, gy)) else {
                    continue;
                };
                if m.cell(x, y, 7) != Cell::Occupied {
                    continue;
                }
                let d = |v: f32, i: i32| {
                    let lo = i as f32 * cell;
                    (lo - v).max(v - (lo + cell)).max(0.0)
                };
                best = best.min(d(p.0, gx).hypot(d(p.1, gy)));
            }
        }
        best
    }

    fn occupied_distance_matches_brute_force<const N: usize>() {
        let mut m = MapPatch::<N>::new();
        m.follow((100, -40));
        let mut rng = 0x2545_f491_u32;
        let mut next = || {
            rng ^= rng << 13;
            rng ^= rng >> 17;
            rng ^= rng << 5;
            rng
        };
        for y in 0..N {
            for x in 0..N {
                if next() % 23 == 0 {
                    m.occ[y][x] = 50;
                }
            }
        }
        m.refresh_all(7);
        m.bits_stale = false;
        let o = m.origin().unwrap();
        let mut found = 0;
        for _ in 0..3000 {
            // Points over the window and a little beyond its edges.
            let u = (next() % 10_000) as f32 / 10_000.0;
            let v = (next() % 10_000) as f32 / 10_000.0;
            let span = (N as f32 + 8.0) * 0.075;
            let p = (
                (o.0 as f32 - 4.0) * 0.075 + u * span,
                (o.1 as f32 - 4.0) * 0.075 + v * span,
            );
            let reach = (next() % 8) as usize;
            let want = nearest_brute(&m, p, reach as i32);
            let got = m.occupied_distance(p, 0.075, reach, 7, f32::INFINITY);
            // A bound prunes rows but keeps every distance below it.
            let bounded = m.occupied_distance(p, 0.075, reach, 7, 0.1);
            assert!(
                bounded >= 0.1 || bounded == got,
                "{p:?}: {bounded} vs {got}"
            );
            assert!(got >= 0.1 || bounded == got, "{p:?}: {bounded} vs {got}");
            assert!(
                (want == got) || (want - got).abs() < 1e-5,
                "{p:?} reach {reach}: {got} vs {want}"
            );
            found += want.is_finite() as usize;
            // The counters' path gives the same answer.
            m.bits_stale = true;
            let counted = m.occupied_distance(p, 0.075, reach, 7, f32::INFINITY);
            assert_eq!(counted.to_bits(), got.to_bits());
            m.bits_stale = false;
        }
        assert!(found > 1000, "{found}");
        let nan = m.occupied_distance((f32::NAN, 0.0), 0.075, 4, 7, f32::INFINITY);
        assert_eq!(nan, f32::INFINITY);
    }

    #[test]
    fn occupied_distance_is_the_nearest_occupied_square() {
        occupied_distance_matches_brute_force::<64>();
        occupied_distance_matches_brute_force::<40>();
        // Wider than the bit rows: the counters' path alone.
        occupied_distance_matches_brute_force::<80>();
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
