//! k nearest neighbours from a uniform cell list: the centres binned into cubic cells (a
//! counting sort, O(n)), each query scanning rings of cells outward until no unvisited cell can
//! hold a closer point. Building it costs a few passes over the cloud, where a k-d tree per frame
//! cost seconds at 1M Gaussians; the answer is exact (ties included), so the normals it feeds are
//! the k-d tree's.

use rayon::prelude::*;

/// Centres binned into cubic cells of side `cell`, stored in cell order for locality (by x
/// within a cell).
pub struct CellGrid {
    origin: [f32; 3],
    cell: f32,
    inv_cell: f32,
    dims: [usize; 3],
    /// `start[c]..start[c + 1]` indexes `points`/`ids` of cell `c` (x fastest).
    start: Vec<u32>,
    points: Vec<[f32; 3]>,
    ids: Vec<u32>,
}

/// One neighbour: its squared distance's bits (high half; non-negative floats order as their
/// bits) and its slot in the grid (low half), so a selection compares plain integers.
pub type Neighbour = u64;

/// The squared distance of a [`Neighbour`].
pub fn distance2(n: Neighbour) -> f32 {
    f32::from_bits((n >> 32) as u32)
}

/// The grid slot of a [`Neighbour`] ([`CellGrid::position`], [`CellGrid::id`]).
pub fn slot(n: Neighbour) -> u32 {
    n as u32
}

/// Rings of cells around a query's own that [`CellGrid::nearest_in_cell`] reads before it falls
/// back to the ring search (cells of about half the k-th neighbour distance suit 2).
pub const BLOCK_RINGS: usize = 2;

/// At most this many cells per point (and never fewer than 4096 allowed): far outliers make the
/// cells coarser instead of the grid huge. A captured surface is sparse in its bounding box, so
/// this cap, not the wanted cell size, sets its cells: at 8 the 1M guitar had 6.6M cells, mostly
/// empty, and its 26 MB of cell starts cost more in cache misses and page faults than the finer
/// cells saved (normals 0.195 → 0.165 s at 2). A filled volume wants about 0.5 cells a point.
const CELLS_PER_POINT: f64 = 2.0;

/// Keeps the neighbours within squared distance `limit`, at most `cap` of them (the nearest,
/// ties by slot), in no particular order.
fn keep_within(out: &mut Vec<Neighbour>, limit: f32, cap: usize) {
    let below = ((limit.to_bits() as u64) << 32) | u32::MAX as u64;
    out.retain(|&x| x <= below);
    if out.len() > cap && cap > 0 {
        out.select_nth_unstable(cap - 1);
    }
    out.truncate(cap);
}

/// The bounding box of the finite `positions`; `None` when there are none.
pub fn finite_bounds(positions: &[[f32; 3]]) -> Option<([f32; 3], [f32; 3])> {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for p in positions.iter().filter(|p| p.iter().all(|x| x.is_finite())) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    (lo[0] <= hi[0]).then_some((lo, hi))
}

impl CellGrid {
    /// Bins finite `positions` into cells of about `cell` (grown when the bounding box would need
    /// too many); non-finite centres are left out of every answer.
    pub fn new(positions: &[[f32; 3]], cell: f32) -> CellGrid {
        let (lo, hi) = finite_bounds(positions).unwrap_or(([0.0; 3], [0.0; 3]));
        let extent = [0, 1, 2].map(|a| (hi[a] - lo[a]) as f64);
        let max_cells = (CELLS_PER_POINT * positions.len() as f64).max(4096.0);
        let mut h = (cell as f64).max(extent.iter().fold(0.0f64, |m, e| m.max(*e)) * 1e-6).max(1e-12);
        let count = |h: f64| extent.iter().map(|e| (e / h).floor() + 1.0).product::<f64>();
        while count(h) > max_cells {
            h *= 1.25;
        }
        let dims = extent.map(|e| (e / h).floor() as usize + 1);
        let (h, inv) = (h as f32, (1.0 / h) as f32);
        let cell_of = |p: &[f32; 3]| -> Option<usize> {
            if !p.iter().all(|x| x.is_finite()) {
                return None;
            }
            let c = [0, 1, 2].map(|a| (((p[a] - lo[a]) * inv) as usize).min(dims[a] - 1));
            Some((c[2] * dims[1] + c[1]) * dims[0] + c[0])
        };
        // Keys (cell, x, index) sorted on every core: slots in cell order, and within a cell by x
        // (as `f32::total_cmp` orders it; ties by index), so a row of cells is sorted by x and a
        // query reads only the part of a row within reach.
        let mut keys: Vec<u128> = positions
            .par_iter()
            .enumerate()
            .with_min_len(8192)
            .filter_map(|(i, p)| {
                cell_of(p)
                    .map(|c| ((c as u128) << 64) | ((crate::util::total_order_key(p[0]) as u128) << 32) | i as u128)
            })
            .collect();
        keys.par_sort_unstable();
        let cell_of_key = |k: u128| (k >> 64) as u64;
        let mut start = vec![0u32; dims[0] * dims[1] * dims[2] + 1];
        start.par_chunks_mut(65_536).enumerate().for_each(|(chunk, out)| {
            let first = (chunk * 65_536) as u64;
            let mut at = keys.partition_point(|&k| cell_of_key(k) < first);
            for (c, slot) in (first..).zip(out.iter_mut()) {
                while at < keys.len() && cell_of_key(keys[at]) < c {
                    at += 1;
                }
                *slot = at as u32;
            }
        });
        let points: Vec<[f32; 3]> = keys.par_iter().map(|&k| positions[k as u32 as usize]).collect();
        let ids: Vec<u32> = keys.par_iter().map(|&k| k as u32).collect();
        CellGrid { origin: lo, cell: h, inv_cell: inv, dims, start, points, ids }
    }

    /// The side of a cell as built.
    pub fn cell_size(&self) -> f32 {
        self.cell
    }

    /// Centres binned (non-finite ones are left out).
    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    /// The centre in `slot` (slots run in cell order: neighbouring slots are near in space).
    pub fn position(&self, slot: u32) -> [f32; 3] {
        self.points[slot as usize]
    }

    /// The cloud index of the centre in `slot`.
    pub fn id(&self, slot: u32) -> u32 {
        self.ids[slot as usize]
    }

    /// The `k` nearest centres to `q` (a centre at `q` itself counts) and every centre tied with
    /// the k-th (within a relative `1e-4` of its squared distance), nearer than `max_d2`; at
    /// most `cap` of them (the nearest, ties by slot), in no particular order. `out` is reused
    /// between calls.
    pub fn nearest(&self, q: [f32; 3], k: usize, max_d2: f32, cap: usize, out: &mut Vec<Neighbour>) {
        out.clear();
        if self.points.is_empty() || k == 0 || !q.iter().all(|x| x.is_finite()) {
            return;
        }
        let c = [0, 1, 2].map(|a| (((q[a] - self.origin[a]) * self.inv_cell).max(0.0) as usize).min(self.dims[a] - 1));
        let mut limit = f32::INFINITY;
        for r in 0.. {
            self.visit_ring(q, c, r, max_d2, out);
            if out.len() >= k {
                let kth = distance2(*out.select_nth_unstable(k - 1).1);
                limit = (kth * (1.0 + 1e-4) + 1e-12).min(max_d2);
            } else {
                limit = max_d2;
            }
            let (bound, whole) = self.ring_bound(q, c, r);
            if whole || (limit.is_finite() && limit <= bound * bound) {
                break;
            }
        }
        keep_within(out, limit, cap);
    }

    /// How many cells the grid has (each one's slots are consecutive, cells in x-fastest order).
    pub fn cells(&self) -> usize {
        self.start.len() - 1
    }

    /// The cells holding a slot that `wanted` marks, in order: when few centres are queried, most
    /// of a surface's cells (several per centre) are not worth a visit.
    pub fn cells_with(&self, wanted: impl Fn(u32) -> bool + Sync) -> Vec<u32> {
        (0..self.cells() as u32)
            .into_par_iter()
            .with_min_len(4096)
            .filter(|&c| (self.start[c as usize]..self.start[c as usize + 1]).any(&wanted))
            .collect()
    }

    /// The k nearest neighbours (as [`CellGrid::nearest`], the same answer) of every slot of
    /// cell `cell` that `wanted` marks, handed to `f` with the slot. Queries of one cell read the
    /// same block of cells ([`BLOCK_RINGS`] around it); each first filters them at 1.7× the
    /// previous query's k-th squared distance (nearby queries have similar spacing), then at the
    /// block's own bound, and only falls back to the ring search when the block cannot prove the
    /// answer. The first query's guess is `hint` (a typical k-th squared distance; infinite for
    /// none), which matters where a cell holds one query. The guess only decides how much is
    /// filtered, never the answer, so results do not depend on the order or the threads.
    pub fn nearest_in_cell<T>(
        &self,
        cell: usize,
        wanted: impl Fn(u32) -> bool,
        (k, max_d2, cap, hint): (usize, f32, usize, f32),
        out: &mut Vec<Neighbour>,
        mut f: impl FnMut(u32, &mut Vec<Neighbour>) -> T,
    ) -> Vec<T> {
        let (d0, d1) = (self.dims[0], self.dims[1]);
        let c = [cell % d0, (cell / d0) % d1, cell / (d0 * d1)];
        let mut guess = hint;
        let mut results = Vec::new();
        for s in self.start[cell]..self.start[cell + 1] {
            if !wanted(s) {
                continue;
            }
            let q = self.points[s as usize];
            if k == 0 || !q.iter().all(|x| x.is_finite()) {
                out.clear();
            } else if let Some(kth) = self.nearest_in_block(q, c, (k, max_d2, cap), guess, out) {
                guess = 1.7 * kth;
            } else {
                self.nearest(q, k, max_d2, cap, out);
            }
            results.push(f(s, out));
        }
        results
    }

    /// The answer of [`CellGrid::nearest`] from the block of cells around `c` when it proves it, with
    /// the k-th squared distance (infinite when fewer than k lie within `max_d2`); `None` when the
    /// ring search is needed.
    fn nearest_in_block(
        &self,
        q: [f32; 3],
        c: [usize; 3],
        (k, max_d2, cap): (usize, f32, usize),
        guess: f32,
        out: &mut Vec<Neighbour>,
    ) -> Option<f32> {
        let (bound, whole) = self.ring_bound(q, c, BLOCK_RINGS);
        let hard = if whole { max_d2 } else { (bound * bound).min(max_d2) };
        let mut tried = f32::NEG_INFINITY;
        for lim in [guess.min(hard), hard] {
            if lim <= tried {
                continue;
            }
            tried = lim;
            out.clear();
            self.visit_ball(q, c, BLOCK_RINGS, lim, out);
            // Everything within `lim` of `q` is in `out` (lim ≤ the block's bound).
            let (limit, kth) = if out.len() >= k {
                let kth = distance2(*out.select_nth_unstable(k - 1).1);
                ((kth * (1.0 + 1e-4) + 1e-12).min(max_d2), kth)
            } else {
                (max_d2, f32::INFINITY)
            };
            if limit <= lim {
                keep_within(out, limit, cap);
                return Some(kth);
            }
        }
        None
    }

    /// Adds the centres within `lim` (squared) of `q` from the cells within `r` rings of cell
    /// `c`, skipping the rows and cells that cannot hold one (bounds a little short, so nothing
    /// within `lim` is missed through rounding).
    fn visit_ball(&self, q: [f32; 3], c: [usize; 3], r: usize, lim: f32, out: &mut Vec<Neighbour>) {
        let range = |a: usize| (c[a].saturating_sub(r), (c[a] + r).min(self.dims[a] - 1));
        let ((x0, x1), (y0, y1), (z0, z1)) = (range(0), range(1), range(2));
        let slop = self.cell * 1e-5;
        let gap = |a: usize, v: usize| {
            let lo = self.origin[a] + v as f32 * self.cell;
            ((lo - q[a]).max(q[a] - lo - self.cell).max(0.0) * (1.0 - 1e-5) - slop).max(0.0)
        };
        for z in z0..=z1 {
            let gz2 = gap(2, z).powi(2);
            if gz2 > lim {
                continue;
            }
            for y in y0..=y1 {
                let g2 = gz2 + gap(1, y).powi(2);
                if g2 > lim {
                    continue;
                }
                let rem = (lim - g2).sqrt() * (1.0 + 1e-5) + slop;
                // Truncation, not `floor` (a libm call per row): they differ only below zero,
                // where the clamp to the block or an empty row follows either way.
                let cell_x = |x: f32| ((x - self.origin[0]) * self.inv_cell) as i64;
                let xa = cell_x(q[0] - rem).max(x0 as i64) as usize;
                let xb = cell_x(q[0] + rem).min(x1 as i64);
                if xb >= 0 && xa <= xb as usize {
                    // The row is sorted by x: only the slots within `rem` of q in x. Cells are
                    // monotone in x, so those below q − rem lie in the first cell and those
                    // above q + rem in the last: each search reads one cell.
                    let row = (z * self.dims[1] + y) * self.dims[0];
                    let xb = xb as usize;
                    let at = |x: usize| self.start[row + x] as usize;
                    let (s, e) = (at(xa), at(xb + 1));
                    let head = &self.points[s..at(xa + 1)];
                    let first = s + head.partition_point(|p| p[0] < q[0] - rem);
                    let tail_start = at(xb).max(first);
                    let last = tail_start + self.points[tail_start..e].partition_point(|p| p[0] <= q[0] + rem);
                    for (slot, p) in (first..last).zip(&self.points[first..last]) {
                        let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
                        let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                        if d2 <= lim {
                            out.push(((d2.to_bits() as u64) << 32) | slot as u64);
                        }
                    }
                }
            }
        }
    }

    /// Adds the centres of every cell at Chebyshev distance exactly `r` from cell `c`.
    fn visit_ring(&self, q: [f32; 3], c: [usize; 3], r: usize, max_d2: f32, out: &mut Vec<Neighbour>) {
        let range = |a: usize| (c[a].saturating_sub(r), (c[a] + r).min(self.dims[a] - 1));
        let ((x0, x1), (y0, y1), (z0, z1)) = (range(0), range(1), range(2));
        let ring = |v: usize, a: usize| v.abs_diff(c[a]) == r;
        for z in z0..=z1 {
            for y in y0..=y1 {
                let row = (z * self.dims[1] + y) * self.dims[0];
                if r == 0 || ring(z, 2) || ring(y, 1) {
                    self.visit_cells(q, row + x0, row + x1, max_d2, out);
                } else {
                    if c[0] >= r {
                        self.visit_cells(q, row + x0, row + x0, max_d2, out);
                    }
                    if c[0] + r < self.dims[0] {
                        self.visit_cells(q, row + x1, row + x1, max_d2, out);
                    }
                }
            }
        }
    }

    /// Adds the centres of cells `first..=last` (consecutive in memory) nearer than `max_d2`.
    fn visit_cells(&self, q: [f32; 3], first: usize, last: usize, max_d2: f32, out: &mut Vec<Neighbour>) {
        let (s, e) = (self.start[first] as usize, self.start[last + 1] as usize);
        for (slot, p) in (s..e).zip(&self.points[s..e]) {
            let d = [p[0] - q[0], p[1] - q[1], p[2] - q[2]];
            let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
            if d2 <= max_d2 {
                out.push(((d2.to_bits() as u64) << 32) | slot as u64);
            }
        }
    }

    /// The distance from `q` to the nearest cell outside the rings `0..=r` around `c`, and
    /// whether those rings already cover the whole grid.
    fn ring_bound(&self, q: [f32; 3], c: [usize; 3], r: usize) -> (f32, bool) {
        let mut bound = f32::INFINITY;
        let mut whole = true;
        for a in 0..3 {
            if c[a] > r {
                whole = false;
                let face = self.origin[a] + (c[a] - r) as f32 * self.cell;
                bound = bound.min(q[a] - face);
            }
            if c[a] + r + 1 < self.dims[a] {
                whole = false;
                let face = self.origin[a] + (c[a] + r + 1) as f32 * self.cell;
                bound = bound.min(face - q[a]);
            }
        }
        // Rounding in the cell index can put `q` a hair outside its cell.
        (bound.max(0.0) * (1.0 - 1e-5), whole)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use kiddo::{ImmutableKdTree, SquaredEuclidean};
    use rand::{Rng, SeedableRng};
    use std::num::NonZeroUsize;

    /// The same neighbours as a k-d tree, on clustered points with an outlier, for several
    /// cell sizes (too small, about right, too big).
    #[test]
    fn the_cell_list_finds_what_a_kd_tree_finds() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let mut pts: Vec<[f32; 3]> = (0..3000)
            .map(|i| {
                let s = if i % 3 == 0 { 0.05 } else { 1.0 };
                [rng.random_range(-s..s), rng.random_range(-s..s), rng.random_range(-0.1..0.1)]
            })
            .collect();
        pts.push([40.0, -3.0, 2.0]);
        let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&pts);
        let k = 12;
        let mut out = Vec::new();
        for cell in [0.003f32, 0.05, 2.0] {
            let grid = CellGrid::new(&pts, cell);
            for (i, q) in pts.iter().enumerate().step_by(7) {
                let want = tree.nearest_n::<SquaredEuclidean>(q, NonZeroUsize::new(k).unwrap());
                grid.nearest(*q, k, f32::INFINITY, 64, &mut out);
                out.sort_unstable();
                assert!(out.len() >= k, "point {i}: {} neighbours", out.len());
                assert!(out.iter().all(|&x| {
                    let p = grid.position(slot(x));
                    let d = [0, 1, 2].map(|a| p[a] - q[a]);
                    let d2 = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                    (d2 - distance2(x)).abs() < 1e-6 && pts[grid.id(slot(x)) as usize] == p
                }));
                for (w, got) in want.iter().zip(&out) {
                    let got = distance2(*got);
                    assert!((w.distance - got).abs() <= 1e-6 * w.distance.max(1e-6), "point {i} cell {cell}");
                }
                // Bounded by a maximum distance: exactly the points within it.
                let max_d2 = 0.01;
                grid.nearest(*q, k, max_d2, 64, &mut out);
                let within = want.iter().filter(|w| w.distance <= max_d2).count();
                assert!(out.iter().all(|&x| distance2(x) <= max_d2) && out.len() >= within, "point {i} cell {cell}");
            }
            // The per-cell queries give the ring search's answer exactly (every other slot).
            let (mut a, mut b) = (Vec::new(), Vec::new());
            // Whatever the first guess (none, far too small, far too large).
            for (max_d2, hint) in [(f32::INFINITY, f32::INFINITY), (0.01, 1e-7), (f32::INFINITY, 4.0), (0.01, 1e-3)] {
                for c in 0..grid.cells() {
                    let got = grid.nearest_in_cell(
                        c,
                        |s| s % 2 == 0,
                        (k, max_d2, 16, hint),
                        &mut a,
                        |s, out| {
                            out.sort_unstable();
                            (s, out.clone())
                        },
                    );
                    for (s, got) in got {
                        grid.nearest(grid.position(s), k, max_d2, 16, &mut b);
                        b.sort_unstable();
                        assert!(s % 2 == 0 && got == b, "slot {s} cell size {cell} max_d2 {max_d2} hint {hint}");
                    }
                }
            }
            // The cells worth visiting: exactly those holding a wanted slot.
            let with_odd_ids = grid.cells_with(|s| grid.id(s) % 2 == 1);
            let want: Vec<u32> = (0..grid.cells() as u32)
                .filter(|&c| {
                    grid.start[c as usize..c as usize + 2].windows(2).any(|w| (w[0]..w[1]).any(|s| grid.id(s) % 2 == 1))
                })
                .collect();
            assert_eq!(with_odd_ids, want);
            assert!(!want.is_empty() && want.len() < grid.cells());
        }
    }
}
