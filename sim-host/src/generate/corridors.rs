//! `corridors`: a maze of corridors 0.7-1.4 m wide on a coarse lattice (about 2.2 m apart),
//! everything else solid. The lattice's spanning tree (randomised depth-first) connects every
//! junction; a few extra edges make loops; its leaves are dead ends; side alcoves 1.0-1.6 m
//! wide and 0.8-1.4 m deep are pockets off the corridors.

use super::grid::{cells, CRect, Grid, WALL};
use crate::rng::Rng;

/// Target lattice spacing (m).
const PITCH: f32 = 2.2;
/// Corridor widths (m).
const MIN_W: f32 = 0.7;
const MAX_W: f32 = 1.4;
/// Share of the lattice's non-tree edges added as loops.
const LOOPS: f32 = 0.1;
/// Chance of an alcove on a corridor.
const POCKETS: f32 = 0.35;

pub(super) fn carve(g: &mut Grid, area: CRect, rng: &mut Rng) {
    let nx = (area.w() / cells(PITCH)).max(2);
    let ny = (area.h() / cells(PITCH)).max(2);
    let cx = |i: i32| area.x0 + ((2 * i + 1) * area.w()) / (2 * nx);
    let cy = |j: i32| area.y0 + ((2 * j + 1) * area.h()) / (2 * ny);
    let pitch = (area.w() / nx).min(area.h() / ny);
    let wmin = cells(MIN_W);
    let wmax = cells(MAX_W).min(pitch - 2 * WALL).max(wmin);
    // Randomised depth-first spanning tree over the lattice.
    let n = (nx * ny) as usize;
    let mut seen = vec![false; n];
    let mut edges: Vec<(i32, i32)> = Vec::new();
    let start = rng.below(n) as i32;
    seen[start as usize] = true;
    let mut stack = vec![start];
    let nbrs = |c: i32| {
        let (i, j) = (c % nx, c / nx);
        let mut v = Vec::with_capacity(4);
        if i > 0 {
            v.push(c - 1);
        }
        if i + 1 < nx {
            v.push(c + 1);
        }
        if j > 0 {
            v.push(c - nx);
        }
        if j + 1 < ny {
            v.push(c + nx);
        }
        v
    };
    while let Some(&c) = stack.last() {
        let open: Vec<i32> = nbrs(c).into_iter().filter(|&m| !seen[m as usize]).collect();
        if open.is_empty() {
            stack.pop();
            continue;
        }
        let m = open[rng.below(open.len())];
        seen[m as usize] = true;
        edges.push((c.min(m), c.max(m)));
        stack.push(m);
    }
    for c in 0..n as i32 {
        for m in nbrs(c) {
            if m > c && !edges.contains(&(c, m)) && rng.f32() < LOOPS {
                edges.push((c, m));
            }
        }
    }
    let mut corridors = Vec::with_capacity(edges.len());
    for &(a, b) in &edges {
        let w = wmin + rng.below((wmax - wmin + 1) as usize) as i32;
        let (ax, ay, bx, by) = (cx(a % nx), cy(a / nx), cx(b % nx), cy(b / nx));
        let (h0, h1) = (w / 2, w - w / 2);
        let r = CRect::new(
            ax.min(bx) - h0,
            ay.min(by) - h0,
            ax.max(bx) + h1,
            ay.max(by) + h1,
        );
        g.set(r, false);
        corridors.push((r, ay == by));
    }
    for (r, horizontal) in corridors {
        if rng.f32() < POCKETS {
            pocket(g, area, r, horizontal, rng);
        }
    }
}

/// An alcove off the middle of corridor `r`, only where it meets nothing but rock.
fn pocket(g: &mut Grid, area: CRect, r: CRect, horizontal: bool, rng: &mut Rng) {
    let pw = cells(rng.range_f32(1.0, 1.6));
    let pd = cells(rng.range_f32(0.8, 1.4));
    let side = rng.f32() < 0.5;
    let a = if horizontal {
        let mid = (r.x0 + r.x1) / 2 - pw / 2;
        if side {
            CRect::new(mid, r.y1, mid + pw, r.y1 + pd)
        } else {
            CRect::new(mid, r.y0 - pd, mid + pw, r.y0)
        }
    } else {
        let mid = (r.y0 + r.y1) / 2 - pw / 2;
        if side {
            CRect::new(r.x1, mid, r.x1 + pd, mid + pw)
        } else {
            CRect::new(r.x0 - pd, mid, r.x0, mid + pw)
        }
    };
    // The alcove and a wall around it (except on the corridor's side) must be solid now.
    let check = match (horizontal, side) {
        (true, true) => CRect::new(a.x0 - WALL, a.y0, a.x1 + WALL, a.y1 + WALL),
        (true, false) => CRect::new(a.x0 - WALL, a.y0 - WALL, a.x1 + WALL, a.y1),
        (false, true) => CRect::new(a.x0, a.y0 - WALL, a.x1 + WALL, a.y1 + WALL),
        (false, false) => CRect::new(a.x0 - WALL, a.y0 - WALL, a.x1, a.y1 + WALL),
    };
    if area.contains(&check) && g.all(check, true) {
        g.set(a, false);
    }
}
