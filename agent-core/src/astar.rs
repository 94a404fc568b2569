//! A* on the map patch (Phase 2, docs/paper-facts.md#self-advice): 8-connected, step costs 1 and sqrt 2 (as the
//! integers [`STRAIGHT`] = 1000 and [`DIAGONAL`] = 1414), octile heuristic (admissible and
//! consistent for these costs, so the first expansion of the goal is optimal). Fixed-size storage:
//! an indexed binary heap with decrease-key, no allocation; `S * S` must be below 65535.

/// Cost of a straight step.
pub const STRAIGHT: u32 = 1000;
/// Cost of a diagonal step (sqrt 2 rounded to 3 decimals).
pub const DIAGONAL: u32 = 1414;
/// Most path points kept for the lookahead.
pub const MAX_LOOKAHEAD: usize = 16;
const NONE: u16 = u16::MAX;

/// Octile distance between two cells.
pub fn octile(a: (usize, usize), b: (usize, usize)) -> u32 {
    let dx = a.0.abs_diff(b.0) as u32;
    let dy = a.1.abs_diff(b.1) as u32;
    let (lo, hi) = if dx < dy { (dx, dy) } else { (dy, dx) };
    DIAGONAL * lo + STRAIGHT * (hi - lo)
}

/// Why the last [`Astar::plan`] found no path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Failure {
    /// It found one (or was not run).
    None,
    /// Bad arguments, or the start or goal cell is blocked.
    Invalid,
    /// The start has no legal move.
    StartWalledIn,
    /// The goal's free region is small and does not hold the start.
    GoalWalledIn,
    /// The whole region reachable from the start was searched ([`Astar::reached`] tells it).
    Exhausted,
}

/// A found path.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Path {
    /// Total cost (STRAIGHT per straight step, DIAGONAL per diagonal step).
    pub cost: u32,
    /// Number of steps (cells after the start).
    pub steps: usize,
    /// The cell `lookahead` steps after the start (the goal if the path is shorter).
    pub lookahead: (usize, usize),
}

/// What A* plans over: whether cell (x, y) of an `S x S` grid is blocked. Implemented for the
/// byte grid of the map patch and for the bit-packed coarse grid
/// ([`crate::coarse_grid::CoarseGrid`]), so both are searched by the same code.
pub trait Grid<const S: usize> {
    /// Cell (x, y) is blocked (callers pass x, y < S).
    fn is_blocked(&self, x: usize, y: usize) -> bool;
}

impl<const S: usize> Grid<S> for [[u8; S]; S] {
    #[inline(always)]
    fn is_blocked(&self, x: usize, y: usize) -> bool {
        self[y][x] != 0
    }
}

/// Cells of the goal's free region explored to decide it is walled in (see [`Astar::plan`]).
pub const GOAL_PROBE: usize = 9;

/// A* working storage for an `S x S` grid.
pub struct Astar<const S: usize> {
    g: [[u32; S]; S],
    /// f = g + h of open cells (the heap's key; h is computed once per cell and plan).
    f: [[u32; S]; S],
    parent: [[u16; S]; S],
    /// 0 new, 1 open, 2 closed.
    state: [[u8; S]; S],
    heap: [[u16; S]; S],
    pos: [[u16; S]; S],
    heap_len: usize,
    /// Cells expanded over all plans (benchmarks: the planning work).
    pub expansions: u32,
    /// Why the last plan failed.
    pub failure: Failure,
}

impl<const S: usize> Default for Astar<S> {
    fn default() -> Self {
        Self::new()
    }
}

impl<const S: usize> Astar<S> {
    pub const fn new() -> Self {
        Astar {
            g: [[0; S]; S],
            f: [[0; S]; S],
            parent: [[NONE; S]; S],
            state: [[0; S]; S],
            heap: [[0; S]; S],
            pos: [[NONE; S]; S],
            heap_len: 0,
            expansions: 0,
            failure: Failure::None,
        }
    }

    /// Heap order of cells `a` and `b`: smaller f first; ties prefer the larger g (deeper node), a
    /// common A* tie-break.
    #[inline(always)]
    fn less(f: &[u32], g: &[u32], a: usize, b: usize) -> bool {
        let (fa, fb) = (f[a], f[b]);
        fa < fb || (fa == fb && g[a] > g[b])
    }

    fn up(&mut self, mut k: usize) {
        let (f, g) = (self.f.as_flattened(), self.g.as_flattened());
        let heap = self.heap.as_flattened_mut();
        let pos = self.pos.as_flattened_mut();
        let Some(&node) = heap.get(k) else {
            return;
        };
        let node = node as usize;
        while k > 0 {
            let p = (k - 1) / 2;
            let hp = heap[p] as usize;
            if Self::less(f, g, node, hp) {
                heap[k] = hp as u16;
                pos[hp] = k as u16;
                k = p;
            } else {
                break;
            }
        }
        heap[k] = node as u16;
        pos[node] = k as u16;
    }

    fn down(&mut self, mut k: usize) {
        let (f, g) = (self.f.as_flattened(), self.g.as_flattened());
        let heap = self.heap.as_flattened_mut();
        let pos = self.pos.as_flattened_mut();
        let n = self.heap_len.min(heap.len());
        let Some(&node) = heap.get(k) else {
            return;
        };
        let node = node as usize;
        loop {
            let l = 2 * k + 1;
            if l >= n {
                break;
            }
            let r = l + 1;
            let mut m = l;
            let mut hm = heap[l] as usize;
            if r < n {
                let hr = heap[r] as usize;
                if Self::less(f, g, hr, hm) {
                    m = r;
                    hm = hr;
                }
            }
            if !Self::less(f, g, hm, node) {
                break;
            }
            heap[k] = hm as u16;
            pos[hm] = k as u16;
            k = m;
        }
        heap[k] = node as u16;
        pos[node] = k as u16;
    }

    fn push_or_decrease(&mut self, i: usize) {
        let p = self.pos.as_flattened()[i];
        if p == NONE {
            let k = self.heap_len;
            self.heap.as_flattened_mut()[k] = i as u16;
            self.pos.as_flattened_mut()[i] = k as u16;
            self.heap_len += 1;
            self.up(k);
        } else {
            self.up(p as usize);
        }
    }

    fn pop(&mut self) -> Option<usize> {
        if self.heap_len == 0 {
            return None;
        }
        let top = self.heap.as_flattened()[0] as usize;
        self.heap_len -= 1;
        if self.heap_len > 0 {
            let last = self.heap.as_flattened()[self.heap_len];
            self.heap.as_flattened_mut()[0] = last;
            self.down(0);
        }
        self.pos.as_flattened_mut()[top] = NONE;
        Some(top)
    }

    /// Whether a move from cell (x, y) by (dx, dy) stays on the grid and is legal: the target is
    /// free, and for a diagonal both side cells are free (no corner cutting). Symmetric.
    #[inline(always)]
    fn can_move<G: Grid<S> + ?Sized>(
        blocked: &G,
        x: usize,
        y: usize,
        dx: isize,
        dy: isize,
    ) -> Option<usize> {
        let nx = x.checked_add_signed(dx).filter(|v| *v < S)?;
        let ny = y.checked_add_signed(dy).filter(|v| *v < S)?;
        if blocked.is_blocked(nx, ny) {
            return None;
        }
        if dx != 0 && dy != 0 && (blocked.is_blocked(nx, y) || blocked.is_blocked(x, ny)) {
            return None;
        }
        Some(ny * S + nx)
    }

    /// The eight moves, straight ones first.
    const MOVES: [(isize, isize); 8] = [
        (1, 0),
        (-1, 0),
        (0, 1),
        (0, -1),
        (1, 1),
        (1, -1),
        (-1, 1),
        (-1, -1),
    ];

    /// Explores the goal's free region (the same moves as A*) up to [`GOAL_PROBE`] cells: true when
    /// it is smaller than that and does not hold `start`, i.e. the goal is unreachable. A goal
    /// walled in (a neighbour robot parked on it, a goal inside an inflated obstacle whose cell was
    /// cleared) would otherwise make A* expand everything reachable from the start before failing.
    /// Its own small scratch (a queue and a bit set on the stack), so A* can call it mid-search.
    fn goal_walled_in<G: Grid<S> + ?Sized>(blocked: &G, start: usize, goal: usize) -> bool {
        let mut queue = [0u16; GOAL_PROBE];
        // One bit per cell, for patches up to 64 x 64 (larger ones skip the probe).
        let mut seen = [0u32; 128];
        if S * S > seen.len() * 32 {
            return false;
        }
        let mark = |seen: &mut [u32; 128], i: usize| -> bool {
            let (w, b) = (i >> 5, 1u32 << (i & 31));
            match seen.get_mut(w) {
                Some(v) if *v & b == 0 => {
                    *v |= b;
                    true
                }
                _ => false,
            }
        };
        let (mut head, mut tail) = (0usize, 1usize);
        queue[0] = goal as u16;
        mark(&mut seen, goal);
        while head < tail {
            let c = queue[head] as usize;
            head += 1;
            if c == start {
                return false;
            }
            let (x, y) = (c % S, c / S);
            for (dx, dy) in Self::MOVES {
                if let Some(ni) = Self::can_move(blocked, x, y, dx, dy) {
                    if mark(&mut seen, ni) {
                        if tail >= GOAL_PROBE {
                            return false;
                        }
                        queue[tail] = ni as u16;
                        tail += 1;
                    }
                }
            }
        }
        true
    }

    /// Shortest path from `start` to `goal` over cells where `blocked[y][x] == 0`. `None` when there
    /// is none, an endpoint is outside the grid or blocked, or the grid is too large to index.
    /// Diagonal steps may cut corners only when both side cells are free. A start without a legal
    /// move fails at once, and so does a goal whose free region is smaller than [`GOAL_PROBE`]
    /// cells and does not hold the start (probed before the search).
    pub fn plan<G: Grid<S> + ?Sized>(
        &mut self,
        blocked: &G,
        start: (usize, usize),
        goal: (usize, usize),
        lookahead: usize,
    ) -> Option<Path> {
        self.failure = Failure::Invalid;
        if S == 0
            || S * S >= NONE as usize
            || start.0 >= S
            || start.1 >= S
            || goal.0 >= S
            || goal.1 >= S
        {
            return None;
        }
        if blocked.is_blocked(start.0, start.1) || blocked.is_blocked(goal.0, goal.1) {
            return None;
        }
        let si = start.1 * S + start.0;
        let gi = goal.1 * S + goal.0;
        // A start with no legal move (walled in by inflation) fails at once.
        if si != gi
            && !Self::MOVES
                .iter()
                .any(|&(dx, dy)| Self::can_move(blocked, start.0, start.1, dx, dy).is_some())
        {
            self.failure = Failure::StartWalledIn;
            return None;
        }
        if Self::goal_walled_in(blocked, si, gi) {
            self.failure = Failure::GoalWalledIn;
            return None;
        }
        self.failure = Failure::Exhausted;
        self.state.as_flattened_mut().fill(0);
        self.pos.as_flattened_mut().fill(NONE);
        self.heap_len = 0;
        self.g.as_flattened_mut()[si] = 0;
        self.f.as_flattened_mut()[si] = octile(start, goal);
        self.parent.as_flattened_mut()[si] = NONE;
        self.state.as_flattened_mut()[si] = 1;
        self.push_or_decrease(si);
        while let Some(i) = self.pop() {
            if i == gi {
                self.failure = Failure::None;
                return Some(self.trace(si, gi, lookahead));
            }
            self.state.as_flattened_mut()[i] = 2;
            self.expansions = self.expansions.wrapping_add(1);

            let (x, y) = (i % S, i / S);
            let gcur = self.g.as_flattened()[i];
            for (dx, dy) in Self::MOVES {
                let Some(ni) = Self::can_move(blocked, x, y, dx, dy) else {
                    continue;
                };
                let st = self.state.as_flattened()[ni];
                if st == 2 {
                    continue;
                }
                let ng = gcur
                    + if dx != 0 && dy != 0 {
                        DIAGONAL
                    } else {
                        STRAIGHT
                    };
                if st == 0 || ng < self.g.as_flattened()[ni] {
                    let h = if st == 0 {
                        octile((ni % S, ni / S), goal)
                    } else {
                        self.f.as_flattened()[ni] - self.g.as_flattened()[ni]
                    };
                    self.g.as_flattened_mut()[ni] = ng;
                    self.f.as_flattened_mut()[ni] = ng + h;
                    self.parent.as_flattened_mut()[ni] = i as u16;
                    self.state.as_flattened_mut()[ni] = 1;
                    self.push_or_decrease(ni);
                }
            }
        }
        None
    }

    /// Whether the last [`Astar::plan`] reached cell `c` (opened or closed it). After a search that
    /// failed with [`Failure::Exhausted`] this is the start's whole free region.
    pub fn reached(&self, c: (usize, usize)) -> bool {
        c.0 < S && c.1 < S && self.state[c.1][c.0] != 0
    }

    /// After a successful [`Astar::plan`] from `start` to `goal`: the last cell of the path, counted
    /// from the start, before the path first leaves the region where `inside` holds (the goal when
    /// it never leaves). `None` when the start itself is outside, an endpoint is off the grid, or
    /// the parent chain does not lead to `start`. Walks the chain back from the goal once.
    pub fn last_inside(
        &self,
        start: (usize, usize),
        goal: (usize, usize),
        inside: impl Fn((usize, usize)) -> bool,
    ) -> Option<(usize, usize)> {
        if start.0 >= S || start.1 >= S || goal.0 >= S || goal.1 >= S {
            return None;
        }
        let (si, gi) = (start.1 * S + start.0, goal.1 * S + goal.0);
        let parent = self.parent.as_flattened();
        // Walking back: every outside cell makes the next cell visited (its predecessor on the
        // path) the answer; the last such assignment is the one nearest the start.
        let (mut ans, mut pending) = (Some(goal), false);
        let mut i = gi;
        for _ in 0..=S * S {
            let c = (i % S, i / S);
            if pending {
                ans = Some(c);
                pending = false;
            }
            if !inside(c) {
                ans = None;
                pending = true;
            }
            if i == si {
                return if pending { None } else { ans };
            }
            let p = *parent.get(i)?;
            if p == NONE {
                return None;
            }
            i = p as usize;
        }
        None
    }

    /// After a successful [`Astar::plan`] from `start` to `goal`: writes the path's cells (flat
    /// indices `y * S + x`, the start first, the goal last) into `out` and returns their number.
    /// `None` when the path does not fit in `out` or the parent chain does not lead to `start`.
    pub fn write_path(
        &self,
        start: (usize, usize),
        goal: (usize, usize),
        out: &mut [u16],
    ) -> Option<usize> {
        if start.0 >= S || start.1 >= S || goal.0 >= S || goal.1 >= S {
            return None;
        }
        let (si, gi) = (start.1 * S + start.0, goal.1 * S + goal.0);
        let parent = self.parent.as_flattened();
        // Count first (the chain is at most S * S long), then fill from the back.
        let mut n = 1usize;
        let mut i = gi;
        while i != si {
            let p = *parent.get(i)?;
            if p == NONE || n > S * S {
                return None;
            }
            i = p as usize;
            n += 1;
        }
        if n > out.len() {
            return None;
        }
        let mut i = gi;
        for k in (0..n).rev() {
            out[k] = i as u16;
            if k > 0 {
                i = parent[i] as usize;
            }
        }
        Some(n)
    }

    fn trace(&self, si: usize, gi: usize, lookahead: usize) -> Path {
        // Walk back from the goal keeping the last MAX_LOOKAHEAD + 1 cells in a ring.
        let la = lookahead.clamp(1, MAX_LOOKAHEAD);
        let mut ring = [0usize; MAX_LOOKAHEAD + 1];
        let mut n = 0usize;
        let mut i = gi;
        let limit = S * S;
        while n <= limit {
            ring[n % (MAX_LOOKAHEAD + 1)] = i;
            if i == si {
                break;
            }
            let p = self.parent.as_flattened()[i];
            if p == NONE {
                break;
            }
            i = p as usize;
            n += 1;
        }
        // ring[n] is the start; the cell k steps after the start is ring[n - k].
        let steps = n;
        let k = la.min(steps);
        let cell = ring[(n - k) % (MAX_LOOKAHEAD + 1)];
        Path {
            cost: self.g.as_flattened()[gi],
            steps,
            lookahead: (cell % S, cell / S),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::exploration::XorShift;

    const N: usize = 24;

    fn reference(grid: &[[u8; N]; N], s: (usize, usize), g: (usize, usize)) -> Option<u32> {
        let succ = |&(x, y): &(usize, usize)| {
            let mut v = [((0usize, 0usize), 0u32); 8];
            let mut n = 0;
            for (dx, dy) in [
                (1i32, 0i32),
                (-1, 0),
                (0, 1),
                (0, -1),
                (1, 1),
                (1, -1),
                (-1, 1),
                (-1, -1),
            ] {
                let (nx, ny) = (x as i32 + dx, y as i32 + dy);
                if nx < 0 || ny < 0 || nx >= N as i32 || ny >= N as i32 {
                    continue;
                }
                let (nx, ny) = (nx as usize, ny as usize);
                if grid[ny][nx] != 0 {
                    continue;
                }
                let diag = dx != 0 && dy != 0;
                if diag && (grid[y][nx] != 0 || grid[ny][x] != 0) {
                    continue;
                }
                v[n] = ((nx, ny), if diag { DIAGONAL } else { STRAIGHT });
                n += 1;
            }
            v.into_iter().take(n)
        };
        pathfinding::prelude::dijkstra(&s, succ, |p| *p == g).map(|(_, c)| c)
    }

    #[test]
    fn equal_cost_to_pathfinding_on_1000_random_grids() {
        let mut rng = XorShift::new(2024);
        let mut astar = Astar::<N>::new();
        let (mut found, mut none) = (0, 0);
        for t in 0..1000 {
            let density = (t % 5) as f32 * 0.1; // 0 .. 40 % blocked
            let mut grid = [[0u8; N]; N];
            for row in grid.iter_mut() {
                for c in row.iter_mut() {
                    *c = (rng.next_f32() < density) as u8;
                }
            }
            let s = (
                (rng.next_u64() % N as u64) as usize,
                (rng.next_u64() % N as u64) as usize,
            );
            let g = (
                (rng.next_u64() % N as u64) as usize,
                (rng.next_u64() % N as u64) as usize,
            );
            grid[s.1][s.0] = 0;
            grid[g.1][g.0] = 0;
            let mine = astar.plan(&grid, s, g, 4).map(|p| p.cost);
            let theirs = reference(&grid, s, g);
            assert_eq!(mine, theirs, "grid {t}: start {s:?} goal {g:?}");
            if mine.is_some() {
                found += 1
            } else {
                none += 1
            }
        }
        assert!(found > 700 && none > 10, "found {found}, none {none}");
    }

    #[test]
    fn open_grid_cost_is_octile_and_lookahead_on_path() {
        let grid = [[0u8; N]; N];
        let mut a = Astar::<N>::new();
        let p = a.plan(&grid, (0, 0), (10, 4), 3).unwrap();
        assert_eq!(p.cost, octile((0, 0), (10, 4)));
        assert_eq!(p.steps, 10);
        assert_eq!(p.lookahead.0.max(p.lookahead.1), 3, "{:?}", p.lookahead);
        let p = a.plan(&grid, (5, 5), (5, 5), 3).unwrap();
        assert_eq!((p.cost, p.steps, p.lookahead), (0, 0, (5, 5)));
    }

    #[test]
    fn wall_forces_detour_and_blocked_goal_fails() {
        let mut grid = [[0u8; N]; N];
        for row in grid.iter_mut().take(N - 1) {
            row[10] = 1;
        }
        let mut a = Astar::<N>::new();
        let p = a.plan(&grid, (5, 0), (15, 0), 4).unwrap();
        assert!(p.cost > octile((5, 0), (15, 0)) + 20 * STRAIGHT);
        grid[0][15] = 1;
        assert!(a.plan(&grid, (5, 0), (15, 0), 4).is_none());
        assert!(a.plan(&grid, (5, 0), (N, 0), 4).is_none());
    }
}
