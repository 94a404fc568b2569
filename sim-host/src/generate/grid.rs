//! The cell grid generated worlds are drawn on: 0.05 m cells (the ROS map's resolution), every
//! cell solid or free. Kinds carve free space out of it or put walls into it; the TOML writer
//! covers its solid cells with rectangles, the ROS writer writes it as it is.

/// Side of one cell (m): the resolution of the ROS map a world is written as.
pub const CELL: f32 = 0.05;

/// Wall thickness in cells (0.15 m, the TOML maps' default `wall_thickness`).
pub const WALL: i32 = 3;

/// Metres to whole cells (rounded).
pub fn cells(m: f32) -> i32 {
    (m / CELL).round() as i32
}

/// A rectangle of cells, half-open: x in [x0, x1), y in [y0, y1).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct CRect {
    pub x0: i32,
    pub y0: i32,
    pub x1: i32,
    pub y1: i32,
}

impl CRect {
    pub fn new(x0: i32, y0: i32, x1: i32, y1: i32) -> CRect {
        CRect { x0, y0, x1, y1 }
    }
    pub fn w(&self) -> i32 {
        self.x1 - self.x0
    }
    pub fn h(&self) -> i32 {
        self.y1 - self.y0
    }
    /// Grown by `d` cells on every side.
    pub fn expand(&self, d: i32) -> CRect {
        CRect::new(self.x0 - d, self.y0 - d, self.x1 + d, self.y1 + d)
    }
    pub fn overlaps(&self, o: &CRect) -> bool {
        self.x0 < o.x1 && o.x0 < self.x1 && self.y0 < o.y1 && o.y0 < self.y1
    }
    pub fn contains(&self, o: &CRect) -> bool {
        o.x0 >= self.x0 && o.x1 <= self.x1 && o.y0 >= self.y0 && o.y1 <= self.y1
    }
}

/// Solid/free cells, row-major from the bottom row (y = 0).
#[derive(Debug, Clone, PartialEq)]
pub struct Grid {
    pub w: usize,
    pub h: usize,
    solid: Vec<bool>,
}

impl Grid {
    /// A grid of `w` x `h` cells, all solid.
    pub fn new(w: usize, h: usize) -> Grid {
        Grid {
            w,
            h,
            solid: vec![true; w * h],
        }
    }

    /// Outside the grid counts as solid.
    pub fn is_solid(&self, x: i32, y: i32) -> bool {
        x < 0
            || y < 0
            || x as usize >= self.w
            || y as usize >= self.h
            || self.solid[y as usize * self.w + x as usize]
    }

    fn clip(&self, r: CRect) -> CRect {
        CRect::new(
            r.x0.max(0),
            r.y0.max(0),
            r.x1.min(self.w as i32),
            r.y1.min(self.h as i32),
        )
    }

    /// Makes every cell of `r` (clipped to the grid) solid or free.
    pub fn set(&mut self, r: CRect, solid: bool) {
        let r = self.clip(r);
        for y in r.y0..r.y1 {
            for x in r.x0..r.x1 {
                self.solid[y as usize * self.w + x as usize] = solid;
            }
        }
    }

    /// Are all cells of `r` solid (`solid`) or all free? Cells outside the grid are solid.
    pub fn all(&self, r: CRect, solid: bool) -> bool {
        (r.y0..r.y1).all(|y| (r.x0..r.x1).all(|x| self.is_solid(x, y) == solid))
    }

    /// Rectangles covering exactly the solid cells, without overlap: each row's runs of
    /// uncovered solid cells, grown upward while the rows above hold the same run.
    pub fn solid_rects(&self) -> Vec<CRect> {
        let mut covered = vec![false; self.w * self.h];
        let free =
            |x: usize, y: usize, c: &[bool]| !self.solid[y * self.w + x] || c[y * self.w + x];
        let mut out = Vec::new();
        for y in 0..self.h {
            let mut x = 0;
            while x < self.w {
                if free(x, y, &covered) {
                    x += 1;
                    continue;
                }
                let x0 = x;
                while x < self.w && !free(x, y, &covered) {
                    x += 1;
                }
                let mut y1 = y + 1;
                while y1 < self.h && (x0..x).all(|i| !free(i, y1, &covered)) {
                    y1 += 1;
                }
                for yy in y..y1 {
                    for c in &mut covered[yy * self.w + x0..yy * self.w + x] {
                        *c = true;
                    }
                }
                out.push(CRect::new(x0 as i32, y as i32, x as i32, y1 as i32));
            }
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn solid_rects_cover_the_solid_cells_exactly_once() {
        let mut g = Grid::new(20, 12);
        g.set(CRect::new(2, 2, 18, 10), false);
        g.set(CRect::new(6, 4, 9, 8), true);
        g.set(CRect::new(12, 0, 14, 12), false);
        let rects = g.solid_rects();
        let mut count = vec![0u8; 20 * 12];
        for r in &rects {
            for y in r.y0..r.y1 {
                for x in r.x0..r.x1 {
                    count[(y * 20 + x) as usize] += 1;
                }
            }
        }
        for y in 0..12 {
            for x in 0..20 {
                assert_eq!(
                    count[(y * 20 + x) as usize],
                    g.is_solid(x, y) as u8,
                    "({x}, {y})"
                );
            }
        }
        assert!(rects.len() < 12, "{} rects", rects.len());
    }
}
