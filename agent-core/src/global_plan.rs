//! Global planning over the coarse grid (deviation `AdviceConfig::global_plan`, docs/agent-core.md):
//! the map patch (Phase 2) is 2.4-4.8 m across, so A* on it cannot route around a wall longer than
//! the patch. With a known map (tiles of the whole map, e.g. a ROS map_server map), A* first runs
//! on the [`CoarseGrid`] from the robot's coarse cell to the goal's; the aim handed to the patch's
//! A* is the centre of the last coarse cell of that path, counted from the robot, before the path
//! first leaves the patch (the goal itself when the path stays inside). The same [`Astar`] code
//! searches both grids.
//!
//! The coarse search runs only when the robot's or the goal's coarse cell, or the grid, changed;
//! the waypoint is re-derived from the kept search every step (the patch window moves).
//!
//! Memory (`C x C` coarse cells): the grid's `16 * C` bytes plus A*'s scratch, `15 * C * C` bytes
//! (`C = 128`: 2,048 + 245,760 B; `C = 64`: 1,024 + 61,440 B).

use crate::astar::{Astar, Grid};
use crate::coarse_grid::CoarseGrid;

/// Coarse side of the host build (128 x 0.3 m = 38.4 m: a building floor).
pub const GLOBAL_SIDE: usize = 128;

/// The coarse grid with the robot's and the goal's cells cleared (the robot near a wall sits in
/// a blocked coarse cell; so may a goal).
struct Cleared<'a, const C: usize> {
    grid: &'a CoarseGrid<C>,
    free: [(usize, usize); 2],
}

impl<const C: usize> Grid<C> for Cleared<'_, C> {
    #[inline]
    fn is_blocked(&self, x: usize, y: usize) -> bool {
        !self.free.contains(&(x, y)) && self.grid.is_blocked(x, y)
    }
}

/// What the kept coarse search was for.
#[derive(Clone, Copy, PartialEq, Eq)]
struct Key {
    start: (usize, usize),
    goal: (usize, usize),
    origin: Option<(i32, i32)>,
    changes: u32,
}

/// The coarse grid and its planner.
pub struct GlobalPlan<const C: usize> {
    pub grid: CoarseGrid<C>,
    astar: Astar<C>,
    /// The last search's key and whether it found a path.
    kept: Option<(Key, bool)>,
    /// Coarse searches run, and those that found no path.
    pub plans: u32,
    pub failed: u32,
}

impl<const C: usize> Default for GlobalPlan<C> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const C: usize> GlobalPlan<C> {
    pub const fn new() -> Self {
        GlobalPlan {
            grid: CoarseGrid::new(),
            astar: Astar::new(),
            kept: None,
            plans: 0,
            failed: 0,
        }
    }

    /// Whether the last coarse search found a path (`None`: none ran).
    pub fn last_found(&self) -> Option<bool> {
        self.kept.map(|(_, f)| f)
    }

    /// The point the patch's A* should plan to: the goal `goal_cell`'s world point `goal` when the
    /// coarse path stays inside the patch, else the centre of the coarse path's last cell inside
    /// it. `me` and `goal_cell` are global map cells; `inside(c)`: map cell `c` lies in the patch.
    /// `None` (plan to the goal, as without a map) when no map is known, the robot or the goal is
    /// off the grid, or the coarse search finds no path.
    pub fn aim(
        &mut self,
        me: (i32, i32),
        goal_cell: (i32, i32),
        goal: (f32, f32),
        cell_m: f32,
        inside: impl Fn((i32, i32)) -> bool,
    ) -> Option<(f32, f32)> {
        if !self.grid.is_known() {
            return None;
        }
        let s = self.grid.local_of(me)?;
        let g = self.grid.local_of(goal_cell)?;
        let key = Key {
            start: s,
            goal: g,
            origin: self.grid.origin(),
            changes: self.grid.changes,
        };
        let found = match self.kept {
            Some((k, f)) if k == key => f,
            _ => {
                self.plans = self.plans.wrapping_add(1);
                let view = Cleared {
                    grid: &self.grid,
                    free: [s, g],
                };
                let f = self.astar.plan(&view, s, g, 1).is_some();
                if !f {
                    self.failed = self.failed.wrapping_add(1);
                }
                self.kept = Some((key, f));
                f
            }
        };
        if !found {
            return None;
        }
        let grid = &self.grid;
        let whole_inside = |c: (usize, usize)| {
            grid.span(c)
                .is_some_and(|(x0, y0, x1, y1)| inside((x0, y0)) && inside((x1, y1)))
        };
        let w = self.astar.last_inside(s, g, whole_inside)?;
        if w == g {
            Some(goal)
        } else {
            self.grid.centre(w, cell_m)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::coarse_grid::tests::tile;

    /// The memory the module docs give: 15 C^2 B of A* scratch + 16 C B of bit rows + a few words.
    #[test]
    fn memory_is_as_documented() {
        fn bytes<const C: usize>() -> usize {
            core::mem::size_of::<GlobalPlan<C>>()
        }
        for (c, n) in [
            (128, bytes::<128>()),
            (64, bytes::<64>()),
            (32, bytes::<32>()),
        ] {
            assert!(
                n >= 15 * c * c + 16 * c && n <= 15 * c * c + 16 * c + 128,
                "C = {c}: {n} B"
            );
        }
        assert!(bytes::<0>() <= 128);
    }

    /// A 64 x 64-cell tile (4.8 m) with a wall along map column 32 except the top 8 rows: from
    /// the lower left to the lower right the coarse path goes up to the gap; a window of the
    /// lower left 24 x 24 cells gives a waypoint on its top or right border, above the start.
    #[test]
    fn waypoint_leads_around_a_wall_longer_than_the_patch() {
        // 16 x 16 coarse cells: exactly the tile (unknown cells beyond it would count as free).
        let mut gp = GlobalPlan::<16>::new();
        let cell = 0.075;
        assert_eq!(gp.aim((2, 2), (60, 2), (4.5, 0.2), cell, |_| true), None);
        gp.grid
            .on_tile(&tile(0, 0, 64, 64, |x, y| x == 32 && y < 56), 4);
        let inside = |c: (i32, i32)| (0..24).contains(&c.0) && (0..24).contains(&c.1);
        let goal = (4.5, 0.2);
        let w = gp.aim((2, 2), (60, 2), goal, cell, inside).unwrap();
        assert_eq!(gp.last_found(), Some(true));
        assert!(
            w != goal && w.1 > 0.9,
            "waypoint {w:?} must lead up, toward the gap"
        );
        // Goal inside the window, open line: the goal itself.
        assert_eq!(
            gp.aim((2, 2), (20, 2), (1.5, 0.2), cell, inside),
            Some((1.5, 0.2))
        );
        // The gap closed (the world changed, the tile re-sent): no path, no aim.
        gp.grid.on_tile(&tile(0, 0, 64, 64, |x, _| x == 32), 4);
        assert_eq!(gp.aim((2, 2), (60, 2), goal, cell, inside), None);
        assert_eq!(gp.last_found(), Some(false));
        let plans = gp.plans;
        gp.aim((2, 2), (60, 2), goal, cell, inside);
        assert_eq!(gp.plans, plans, "the same search again");
    }
}
