//! The coarse global grid: the whole known map at `k` map cells per side of a coarse cell (default
//! 4 x 0.075 m = 0.3 m), one bit per coarse cell, built from the received `MapTile`s. A coarse
//! cell is blocked when any of its map cells is occupied (a wall 0.05 m thick still blocks it; a
//! doorway of 0.9 m keeps at least two free coarse cells across). Unknown cells count as free.
//!
//! The grid is anchored at the lowest coarse cell received so far: a tile below or left of it moves
//! the anchor (the bits are shifted) as long as everything received still fits in `C x C`; cells
//! that do not fit are dropped and counted. Tiles are hostile input: every index is bounds-checked
//! and all arithmetic is on `i32` from `i16` origins and `u8` sizes (no overflow possible).
//!
//! Memory: `16 * C` bytes of bits (one `u128` per row, so `C <= 128`; [`MAX_SIDE`]).

use crate::astar::Grid;
use crate::map_patch::MapPatch;
use shared::{Cell, MapTile};

/// Largest side the bit rows hold.
pub const MAX_SIDE: usize = 128;

/// The coarse grid, `C x C` coarse cells (`C <= MAX_SIDE`; `C = 0` leaves it out).
pub struct CoarseGrid<const C: usize> {
    /// Bit x of row y: coarse cell `origin + (x, y)` holds an occupied map cell.
    rows: [u128; C],
    /// Global coarse index of local cell (0, 0); `None` before the first tile.
    origin: Option<(i32, i32)>,
    /// Inclusive global coarse bounds of the cells received (min x, min y, max x, max y).
    extent: Option<(i32, i32, i32, i32)>,
    /// Map cells per side of a coarse cell the bits were built with (0 before the first tile).
    k: u8,
    /// Bumped whenever a tile changed a bit or the anchor moved (a kept plan is then stale).
    pub changes: u32,
    /// Tiles applied, and coarse cells of tiles that fell outside the grid.
    pub tiles: u32,
    pub dropped: u32,
}

impl<const C: usize> Default for CoarseGrid<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize> CoarseGrid<C> {
    /// Bits of the cells `0..C` of a row.
    const MASK: u128 = if C >= 128 {
        u128::MAX
    } else {
        (1u128 << C) - 1
    };

    pub const fn new() -> Self {
        CoarseGrid {
            rows: [0; C],
            origin: None,
            extent: None,
            k: 0,
            changes: 0,
            tiles: 0,
            dropped: 0,
        }
    }

    /// Whether any tile has arrived (the map is known).
    pub fn is_known(&self) -> bool {
        C > 0 && C <= MAX_SIDE && self.extent.is_some()
    }

    /// Map cells per side of a coarse cell (0 before the first tile).
    pub fn k(&self) -> u8 {
        self.k
    }

    /// Global coarse index of local cell (0, 0).
    pub fn origin(&self) -> Option<(i32, i32)> {
        self.origin
    }

    /// The local coarse cell holding global map cell `m`.
    pub fn local_of(&self, m: (i32, i32)) -> Option<(usize, usize)> {
        let o = self.origin?;
        let k = self.k as i32;
        if k == 0 {
            return None;
        }
        let (x, y) = (m.0.div_euclid(k) - o.0, m.1.div_euclid(k) - o.1);
        if x >= 0 && y >= 0 && (x as usize) < C && (y as usize) < C {
            Some((x as usize, y as usize))
        } else {
            None
        }
    }

    /// Inclusive global map-cell span `(x0, y0, x1, y1)` of local coarse cell `c`.
    pub fn span(&self, c: (usize, usize)) -> Option<(i32, i32, i32, i32)> {
        let o = self.origin?;
        let k = self.k as i32;
        if k == 0 || c.0 >= C || c.1 >= C {
            return None;
        }
        let (x0, y0) = ((o.0 + c.0 as i32) * k, (o.1 + c.1 as i32) * k);
        Some((x0, y0, x0 + k - 1, y0 + k - 1))
    }

    /// World centre (m) of local coarse cell `c`.
    pub fn centre(&self, c: (usize, usize), cell_m: f32) -> Option<(f32, f32)> {
        let (x0, y0, x1, y1) = self.span(c)?;
        Some((
            (x0 + x1 + 1) as f32 * 0.5 * cell_m,
            (y0 + y1 + 1) as f32 * 0.5 * cell_m,
        ))
    }

    /// Whether world point `p` is in a passage of the known map: a free coarse cell with
    /// blocked coarse cells on both sides (left and right, or below and above), each within
    /// `reach` cells, or within `grow` cells (a square ring) of such a cell. False before the
    /// first tile, with `reach = 0`, or for a point off the grid or not a number.
    pub fn in_passage(&self, p: (f32, f32), cell_m: f32, reach: u8, grow: u8) -> bool {
        if !self.is_known() || reach == 0 {
            return false;
        }
        let Some((x, y)) = MapPatch::<1>::global(p, cell_m).and_then(|m| self.local_of(m)) else {
            return false;
        };
        let (x, y, r, g) = (x as i32, y as i32, reach as i32, grow as i32);
        let blocked =
            |cx: i32, cy: i32| cx >= 0 && cy >= 0 && self.is_blocked(cx as usize, cy as usize);
        let side =
            |cx: i32, cy: i32, sx: i32, sy: i32| (1..=r).any(|j| blocked(cx + sx * j, cy + sy * j));
        let narrow = |cx: i32, cy: i32| {
            !blocked(cx, cy)
                && ((side(cx, cy, 1, 0) && side(cx, cy, -1, 0))
                    || (side(cx, cy, 0, 1) && side(cx, cy, 0, -1)))
        };
        (-g..=g).any(|dy| (-g..=g).any(|dx| narrow(x + dx, y + dy)))
    }

    fn put(&mut self, x: usize, y: usize, v: bool) {
        if x >= C.min(MAX_SIDE) {
            return;
        }
        if let Some(r) = self.rows.get_mut(y) {
            let b = 1u128 << x;
            let new = if v { *r | b } else { *r & !b };
            if new != *r {
                *r = new;
                self.changes = self.changes.wrapping_add(1);
            }
        }
    }

    /// Moves the anchor to `o` (not above the old one on either axis): bits shift up and right.
    fn rebase(&mut self, o: (i32, i32)) {
        let Some(old) = self.origin else {
            self.origin = Some(o);
            return;
        };
        let (sx, sy) = ((old.0 - o.0).max(0) as usize, (old.1 - o.1).max(0) as usize);
        if (sx, sy) == (0, 0) {
            return;
        }
        for y in (0..C).rev() {
            let from = y.checked_sub(sy).and_then(|f| self.rows.get(f)).copied();
            self.rows[y] = match from {
                Some(r) if sx < 128 => (r << sx) & Self::MASK,
                _ => 0,
            };
        }
        self.origin = Some(o);
        self.changes = self.changes.wrapping_add(1);
    }

    /// Applies one tile with `k` map cells per coarse cell (a new `k` starts the grid anew).
    /// Coarse cells the tile covers whole are overwritten (a re-sent tile of a changed world
    /// clears them); cells it covers in part only gain its occupied cells.
    pub fn on_tile(&mut self, t: &MapTile, k: u8) {
        if C == 0 || C > MAX_SIDE || k == 0 || t.width == 0 || t.height == 0 {
            return;
        }
        if k != self.k {
            *self = Self::new();
            self.k = k;
        }
        let k = k as i32;
        let (ox, oy) = (t.origin_x as i32, t.origin_y as i32);
        let (ex, ey) = (ox + t.width as i32 - 1, oy + t.height as i32 - 1);
        let (cx0, cy0, cx1, cy1) = (
            ox.div_euclid(k),
            oy.div_euclid(k),
            ex.div_euclid(k),
            ey.div_euclid(k),
        );
        let union = match self.extent {
            None => (cx0, cy0, cx1, cy1),
            Some(e) => (e.0.min(cx0), e.1.min(cy0), e.2.max(cx1), e.3.max(cy1)),
        };
        let side = C as i32;
        if union.2 - union.0 < side && union.3 - union.1 < side {
            self.rebase((union.0, union.1));
            self.extent = Some(union);
        } else if self.origin.is_none() {
            self.origin = Some((cx0, cy0));
            self.extent = Some((
                cx0,
                cy0,
                (cx0 + side - 1).min(cx1),
                (cy0 + side - 1).min(cy1),
            ));
        }
        let Some(o) = self.origin else {
            return;
        };
        self.tiles = self.tiles.wrapping_add(1);
        for cy in cy0..=cy1 {
            for cx in cx0..=cx1 {
                let (lx, ly) = (cx - o.0, cy - o.1);
                if lx < 0 || ly < 0 || lx >= side || ly >= side {
                    self.dropped = self.dropped.saturating_add(1);
                    continue;
                }
                let (fx0, fy0) = ((cx * k).max(ox), (cy * k).max(oy));
                let (fx1, fy1) = ((cx * k + k - 1).min(ex), (cy * k + k - 1).min(ey));
                let occupied = (fy0..=fy1).any(|fy| {
                    (fx0..=fx1).any(|fx| {
                        t.cell((fx - ox) as usize, (fy - oy) as usize) == Some(Cell::Occupied)
                    })
                });
                let whole =
                    cx * k >= ox && cx * k + k - 1 <= ex && cy * k >= oy && cy * k + k - 1 <= ey;
                if whole || occupied {
                    self.put(lx as usize, ly as usize, occupied);
                }
            }
        }
    }
}

impl<const C: usize> Grid<C> for CoarseGrid<C> {
    #[inline]
    fn is_blocked(&self, x: usize, y: usize) -> bool {
        x < MAX_SIDE && self.rows.get(y).is_some_and(|r| (r >> x) & 1 != 0)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// A `w x h` tile at map cell (ox, oy), occupied where `occ(x, y)`.
    pub(crate) fn tile(
        ox: i16,
        oy: i16,
        w: u8,
        h: u8,
        occ: impl Fn(usize, usize) -> bool,
    ) -> MapTile {
        let mut cells: heapless::Vec<u8, { shared::TILE_BYTES }> = heapless::Vec::new();
        let n = w as usize * h as usize;
        let mut byte = 0u8;
        for i in 0..n {
            let c = if occ(i % w as usize, i / w as usize) {
                Cell::Occupied
            } else {
                Cell::Free
            };
            byte |= (c as u8) << ((i % 4) * 2);
            if i % 4 == 3 || i + 1 == n {
                cells.push(byte).unwrap();
                byte = 0;
            }
        }
        MapTile {
            version: 1,
            origin_x: ox,
            origin_y: oy,
            width: w,
            height: h,
            cells,
        }
    }

    #[test]
    fn tiles_set_clear_and_rebase_the_bits() {
        let mut g = CoarseGrid::<16>::new();
        assert!(!g.is_known());
        // A wall along map column 9 of a 16 x 16 tile at (16, 16): coarse column (16 + 9) / 4 = 6.
        g.on_tile(&tile(16, 16, 16, 16, |x, _| x == 9), 4);
        assert!(g.is_known());
        assert_eq!(g.origin(), Some((4, 4)));
        let c = g.local_of((25, 20)).unwrap();
        assert_eq!(c, (2, 1));
        assert!(g.is_blocked(2, 1) && g.is_blocked(2, 3) && !g.is_blocked(1, 1));
        // A tile to the lower left moves the anchor; the wall keeps its global place.
        g.on_tile(&tile(0, 0, 16, 16, |_, _| false), 4);
        assert_eq!(g.origin(), Some((0, 0)));
        assert_eq!(g.local_of((25, 20)), Some((6, 5)));
        assert!(g.is_blocked(6, 5) && !g.is_blocked(2, 1));
        // The same place sent again free: cleared.
        g.on_tile(&tile(16, 16, 16, 16, |_, _| false), 4);
        assert!(!g.is_blocked(6, 5));
        // Too far away to fit 16 x 16 coarse cells: dropped, nothing moves.
        let before = g.dropped;
        g.on_tile(&tile(200, 0, 8, 8, |_, _| true), 4);
        assert!(g.dropped > before);
        assert_eq!(g.origin(), Some((0, 0)));
    }

    #[test]
    fn a_door_is_a_passage_and_the_open_room_is_not() {
        let mut g = CoarseGrid::<16>::new();
        let cell_m = 0.075;
        // Not known yet: no passage anywhere.
        assert!(!g.in_passage((1.95, 1.95), cell_m, 2, 1));
        // A wall along map column 24 (coarse column 6) with a 0.9 m door in map rows 20..=31
        // (coarse rows 5..=7 free; rows 4 and 8 blocked).
        let wall = |x: usize, y: usize| x == 24 && !(20..=31).contains(&y);
        for (ox, oy) in [(0i16, 0i16), (32, 0), (0, 32), (32, 32)] {
            g.on_tile(
                &tile(ox, oy, 32, 32, |x, y| {
                    wall(x + ox as usize, y + oy as usize)
                }),
                4,
            );
        }
        let at = |c: (usize, usize)| g.centre(c, cell_m).unwrap();
        // The door's middle cell: walls 2 cells below and above.
        assert!(g.in_passage(at((6, 6)), cell_m, 2, 0));
        assert!(!g.in_passage(at((6, 6)), cell_m, 1, 0));
        // Its edge cell has a wall 1 cell below but 3 above: in the passage only as its mouth.
        assert!(!g.in_passage(at((6, 5)), cell_m, 2, 0));
        assert!(g.in_passage(at((6, 5)), cell_m, 2, 1));
        assert!(g.in_passage(at((7, 6)), cell_m, 2, 1));
        // The open room, and the wall itself.
        assert!(!g.in_passage(at((2, 6)), cell_m, 2, 1));
        assert!(!g.in_passage(at((6, 2)), cell_m, 2, 0));
        // Off the grid, not a number, or switched off.
        for p in [
            (f32::NAN, 1.0),
            (1.0, f32::INFINITY),
            (-50.0, 1.0),
            (1.0e9, 1.0e9),
        ] {
            assert!(!g.in_passage(p, cell_m, 2, 1), "{p:?}");
        }
        assert!(!g.in_passage(at((6, 6)), cell_m, 0, 1));
        assert!(!g.in_passage(at((6, 6)), 0.0, 2, 1));
    }

    #[test]
    fn hostile_tiles_do_not_panic() {
        let mut g = CoarseGrid::<8>::new();
        for (ox, oy, w, h) in [
            (i16::MIN, i16::MIN, 64u8, 64u8),
            (i16::MAX, i16::MAX, 64, 64),
            (i16::MAX - 3, 0, 64, 1),
            (-5, 7, 1, 64),
            (0, 0, 0, 5),
        ] {
            for k in [1u8, 3, 4, 255] {
                g.on_tile(&tile(ox, oy, w, h, |x, y| (x + y) % 3 == 0), k);
                // A tile whose cell bytes are too short for its size.
                let mut t = tile(ox, oy, 1, 1, |_, _| true);
                t.width = w;
                t.height = h;
                g.on_tile(&t, k);
            }
        }
        let _ = g.local_of((i32::MAX, i32::MIN));
        let _ = g.centre((7, 7), 0.075);
    }
}
