//! P2G and G2P eight particles at a time. Particles with the same base cell share all 27 stencil
//! nodes, so a block's particles are grouped by base cell (a stable counting sort). Each cell's
//! whole groups of [`GROUP`] run in SIMD lanes with the node values broadcast ([`OneCell`]); the
//! cells' leftovers (fewer than 8 each) are packed, in cell order, into mixed groups of 8 whose
//! lanes span several cells ([`MixedCells`]): each lane reads and writes its own cell's nodes, so
//! the lanes stay full in real scenes, where a cell rarely holds a multiple of 8.
//!
//! - G2P does each lane's arithmetic in [`super::transfer::gather`]'s order, with that lane's own
//!   node values, so a particle's velocity and C are bit-identical to it in either kind of group.
//! - P2G adds each lane's share into that lane's own 6³ buffer (a mixed group's lanes each at
//!   their own cell's node) and sums the eight buffers at the end of the block. The node sums are
//!   grouped differently from [`super::transfer::scatter`]'s particle-order sums, so they differ
//!   by rounding (the tests bound it); the order is fixed by the particles, so runs stay identical
//!   for any thread count.
//!
//! Padding lanes (only in a block's last group) carry zero mass and momentum at the group's first
//! position and cell: they add exact zeros (a mixed group's add none), and their gathered values
//! are dropped.

use super::transfer::{LOCAL, LOCAL3};

/// Particles per lane group: the 8 a cell holds in a lattice fill at dx/2.
pub const GROUP: usize = 8;
/// Base cells of a 4³-node block.
const CELLS: usize = 64;

/// One value per lane. Whole-vector operators (not loops over lanes inside loops over nodes) are
/// what LLVM reliably turns into single 8-wide instructions.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Lanes(pub [f32; GROUP]);

impl Lanes {
    pub const ZERO: Lanes = Lanes([0.0; GROUP]);
    #[inline(always)]
    pub fn splat(v: f32) -> Lanes {
        Lanes([v; GROUP])
    }
}

macro_rules! lane_op {
    ($trait:ident, $f:ident, $op:tt) => {
        impl std::ops::$trait for Lanes {
            type Output = Lanes;
            #[inline(always)]
            fn $f(self, o: Lanes) -> Lanes {
                Lanes(std::array::from_fn(|l| self.0[l] $op o.0[l]))
            }
        }
    };
}
lane_op!(Add, add, +);
lane_op!(Sub, sub, -);
lane_op!(Mul, mul, *);

impl std::ops::AddAssign for Lanes {
    #[inline(always)]
    fn add_assign(&mut self, o: Lanes) {
        *self = *self + o;
    }
}

/// A block's particles in lane groups: `order[..whole]` are whole-cell groups of [`GROUP`], each
/// one cell's particles; `order[whole..]` are the cells' leftovers in cell order, packed [`GROUP`]
/// at a time. Particle order is kept within a cell. `cells[k]` is `order[k]`'s base cell.
#[derive(Default)]
pub struct CellGroups {
    order: Vec<u32>,
    cells: Vec<u8>,
    whole: u32,
}

/// The grid geometry the lanes need.
#[derive(Clone, Copy)]
pub struct Geometry {
    pub origin: [f32; 3],
    pub dx: f32,
    pub inv_dx: f32,
    /// The block's lowest node.
    pub lo: [i32; 3],
}

/// A base cell's offset (0..4 per axis) within its block.
#[inline(always)]
fn cell_offset(c: u8) -> [usize; 3] {
    let c = c as usize % CELLS;
    [c / 16, c / 4 % 4, c % 4]
}

/// A base cell's first stencil node in the block's 6³ buffers.
#[inline(always)]
fn cell_row(c: u8) -> usize {
    let o = cell_offset(c);
    (o[0] * LOCAL + o[1]) * LOCAL + o[2]
}

/// Where a group's lanes read and write the block's 6³ buffers; `delta` is a stencil node's
/// row-major offset from the lane's base node.
pub trait Stencil {
    /// Each lane's base node coordinate along `axis`, as f32 (as `base as f32` in the scalar).
    fn base(&self, lo: [i32; 3], axis: usize) -> Lanes;
    /// Each lane's value `k` of its node `delta`.
    fn load(&self, buf: &[[f32; 4]; LOCAL3], delta: usize, k: usize) -> Lanes;
    /// Adds `vals` into each lane's own buffer (lane l of the node) at its node `delta`.
    fn add(&self, buf: &mut [[Lanes; 4]; LOCAL3], delta: usize, vals: &[Lanes; 4]);
}

/// A whole-cell group: every lane shares the cell's 27 nodes, so node values are broadcast.
#[derive(Clone, Copy, Debug)]
pub struct OneCell {
    off: [usize; 3],
    row: usize,
}

impl OneCell {
    #[inline(always)]
    pub fn new(cell: u8) -> OneCell {
        OneCell { off: cell_offset(cell), row: cell_row(cell) }
    }
}

impl Stencil for OneCell {
    #[inline(always)]
    fn base(&self, lo: [i32; 3], axis: usize) -> Lanes {
        Lanes::splat((lo[axis] + self.off[axis] as i32) as f32)
    }
    #[inline(always)]
    fn load(&self, buf: &[[f32; 4]; LOCAL3], delta: usize, k: usize) -> Lanes {
        Lanes::splat(buf[self.row + delta][k])
    }
    #[inline(always)]
    fn add(&self, buf: &mut [[Lanes; 4]; LOCAL3], delta: usize, vals: &[Lanes; 4]) {
        let node = &mut buf[self.row + delta];
        for k in 0..4 {
            node[k] += vals[k];
        }
    }
}

/// A mixed group: runs of consecutive lanes from different cells (`segments` of them, each a
/// cell's first node and a lane mask). A lane's node value is its run's broadcast value, selected
/// into its lanes; a scatter adds into each run's lanes only. Padding lanes belong to no run.
#[derive(Clone, Copy, Debug)]
pub struct MixedCells {
    /// Per lane, its cell's offset in the block (padding lanes: lane 0's).
    off: [[i32; GROUP]; 3],
    rows: [usize; GROUP],
    masks: [[bool; GROUP]; GROUP],
    segments: usize,
}

impl MixedCells {
    /// The runs of `cells` (a group's lanes' base cells, runs of equal cells in cell order).
    #[inline(always)]
    pub fn new(cells: &[u8]) -> MixedCells {
        let mut m = MixedCells { off: [[0; GROUP]; 3], rows: [0; GROUP], masks: [[false; GROUP]; GROUP], segments: 0 };
        for l in 0..GROUP {
            let c = cells.get(l).copied().unwrap_or(cells[0]);
            let o = cell_offset(c);
            for a in 0..3 {
                m.off[a][l] = o[a] as i32;
            }
        }
        for (l, &c) in cells.iter().enumerate().take(GROUP) {
            if l == 0 || c != cells[l - 1] {
                m.rows[m.segments] = cell_row(c);
                m.segments += 1;
            }
            m.masks[m.segments - 1][l] = true;
        }
        m
    }
}

impl Stencil for MixedCells {
    #[inline(always)]
    fn base(&self, lo: [i32; 3], axis: usize) -> Lanes {
        let mut b = Lanes::ZERO;
        for l in 0..GROUP {
            b.0[l] = (lo[axis] + self.off[axis][l]) as f32;
        }
        b
    }
    #[inline(always)]
    fn load(&self, buf: &[[f32; 4]; LOCAL3], delta: usize, k: usize) -> Lanes {
        // The first run's value everywhere (padding lanes included), then each later run's in its
        // lanes: a select, never arithmetic, so each lane holds exactly its own node's value.
        let mut v = Lanes::splat(buf[self.rows[0] + delta][k]);
        for s in 1..self.segments {
            let (n, mask) = (buf[self.rows[s] + delta][k], &self.masks[s]);
            for l in 0..GROUP {
                v.0[l] = if mask[l] { n } else { v.0[l] };
            }
        }
        v
    }
    #[inline(always)]
    fn add(&self, buf: &mut [[Lanes; 4]; LOCAL3], delta: usize, vals: &[Lanes; 4]) {
        for s in 0..self.segments {
            let (node, mask) = (&mut buf[self.rows[s] + delta], &self.masks[s]);
            for k in 0..4 {
                let (old, add) = (node[k].0, vals[k].0);
                for l in 0..GROUP {
                    node[k].0[l] = if mask[l] { old[l] + add[l] } else { old[l] };
                }
            }
        }
    }
}

/// One lane group as [`CellGroups::for_each_group`] hands it out.
pub enum Group<'a> {
    One(OneCell, &'a [u32]),
    Mixed(MixedCells, &'a [u32]),
}

impl CellGroups {
    /// Sorts a block's particles by base cell (`cells`, one per particle), keeping particle
    /// order within a cell: each cell's first ⌊n/8⌋·8 particles go to its whole groups, the rest
    /// to the packed leftovers.
    #[inline(always)]
    pub fn build(&mut self, cells: &[u8]) {
        let mut counts = [0u32; CELLS];
        for &c in cells {
            counts[c as usize % CELLS] += 1;
        }
        // Per cell: where its whole-group and its leftover particles go, and how many are whole.
        let (mut whole_at, mut tail_at, mut whole_n) = ([0u32; CELLS], [0u32; CELLS], [0u32; CELLS]);
        let mut whole = 0;
        for c in 0..CELLS {
            whole_n[c] = counts[c] / GROUP as u32 * GROUP as u32;
            whole_at[c] = whole;
            whole += whole_n[c];
        }
        let mut tail = whole;
        for c in 0..CELLS {
            tail_at[c] = tail;
            tail += counts[c] - whole_n[c];
        }
        self.whole = whole;
        self.order.clear();
        self.order.resize(cells.len(), 0);
        self.cells.clear();
        self.cells.resize(cells.len(), 0);
        let mut seen = [0u32; CELLS];
        for (i, &c) in cells.iter().enumerate() {
            let ci = c as usize % CELLS;
            let slot = if seen[ci] < whole_n[ci] { &mut whole_at[ci] } else { &mut tail_at[ci] };
            self.order[*slot as usize] = i as u32;
            self.cells[*slot as usize] = ci as u8;
            *slot += 1;
            seen[ci] += 1;
        }
    }

    /// (particles, lane groups) of the block: the lanes' fill is particles / (groups · GROUP).
    pub fn fill(&self) -> (u64, u64) {
        let whole = self.whole as usize;
        let groups = whole / GROUP + (self.order.len() - whole).div_ceil(GROUP);
        (self.order.len() as u64, groups as u64)
    }

    /// Calls `f` for every group of at most [`GROUP`] particles: the whole-cell groups, then the
    /// packed leftovers (a leftover group within one cell runs as a whole-cell one).
    #[inline(always)]
    pub fn for_each_group(&self, mut f: impl FnMut(Group)) {
        let whole = self.whole as usize;
        for (group, cells) in self.order[..whole].chunks(GROUP).zip(self.cells[..whole].chunks(GROUP)) {
            f(Group::One(OneCell::new(cells[0]), group));
        }
        for (group, cells) in self.order[whole..].chunks(GROUP).zip(self.cells[whole..].chunks(GROUP)) {
            if cells[0] == cells[cells.len() - 1] {
                f(Group::One(OneCell::new(cells[0]), group));
            } else {
                f(Group::Mixed(MixedCells::new(cells), group));
            }
        }
    }
}

/// Lanes of `value(particle)` for a group; padding lanes get `pad`, or the first particle's.
#[inline(always)]
fn lanes_of<const N: usize>(group: &[u32], pad: Option<[f32; N]>, value: impl Fn(usize) -> [f32; N]) -> [Lanes; N] {
    let mut out = [Lanes::ZERO; N];
    let pad = pad.unwrap_or_else(|| value(group[0] as usize));
    for l in 0..GROUP {
        let v = group.get(l).map_or(pad, |&i| value(i as usize));
        for k in 0..N {
            out[k].0[l] = v[k];
        }
    }
    out
}

/// A group's positions in lanes; padding lanes repeat the first particle's.
#[inline(always)]
pub fn positions(x: &[[f32; 3]], group: &[u32]) -> [Lanes; 3] {
    lanes_of(group, None, |i| x[i])
}

/// Per lane: quadratic B-spline weights `w[axis][node]` and the offset from the base node, in
/// [`super::transfer::weights`]'s operations.
#[inline(always)]
fn lane_weights(x: &[Lanes; 3], geo: &Geometry, st: &impl Stencil) -> ([[Lanes; 3]; 3], [Lanes; 3]) {
    let mut w = [[Lanes::ZERO; 3]; 3];
    let mut fx = [Lanes::ZERO; 3];
    let s = Lanes::splat;
    for a in 0..3 {
        let f = (x[a] - s(geo.origin[a])) * s(geo.inv_dx) - st.base(geo.lo, a);
        fx[a] = f;
        w[a][0] = s(0.5) * (s(1.5) - f) * (s(1.5) - f);
        w[a][1] = s(0.75) - (f - s(1.0)) * (f - s(1.0));
        w[a][2] = s(0.5) * (f - s(0.5)) * (f - s(0.5));
    }
    (w, fx)
}

/// What P2G scatters for one particle: mass, momentum and the APIC + stress matrix (row-major).
#[derive(Clone, Copy, Default)]
pub struct Staged {
    pub m: f32,
    pub mv: [f32; 3],
    pub affine: [f32; 9],
}

/// A block's eight per-lane 6³ buffers of (mass, momentum), lane-minor.
pub struct LaneBuffer(Box<[[Lanes; 4]; LOCAL3]>);

impl Default for LaneBuffer {
    fn default() -> Self {
        LaneBuffer(Box::new([[Lanes::ZERO; 4]; LOCAL3]))
    }
}

impl LaneBuffer {
    #[inline(always)]
    pub fn clear(&mut self) {
        self.0.fill([Lanes::ZERO; 4]);
    }

    /// Sums the lanes into one 6³ buffer, pairwise in a fixed order.
    #[inline(always)]
    pub fn sum_into(&self, local: &mut [[f32; 4]; LOCAL3]) {
        for (out, node) in local.iter_mut().zip(self.0.iter()) {
            for k in 0..4 {
                let s = node[k].0;
                out[k] = ((s[0] + s[1]) + (s[2] + s[3])) + ((s[4] + s[5]) + (s[6] + s[7]));
            }
        }
    }

    /// Scatters a group's mass and momentum (APIC + MLS stress) into the lanes' buffers:
    /// w·(m v + A (x_i − x_p)), built incrementally per node as in [`super::transfer::scatter`].
    #[inline(always)]
    pub fn scatter(&mut self, staged: &[Staged], x: &[[f32; 3]], group: &[u32], geo: &Geometry, st: &impl Stencil) {
        let xs = lanes_of(group, None, |i| x[i]);
        let (w, fx) = lane_weights(&xs, geo, st);
        // Padding lanes have no mass, momentum or stress: they scatter exact zeros.
        let [m] = lanes_of(group, Some([0.0]), |i| [staged[i].m]);
        let mv = lanes_of(group, Some([0.0; 3]), |i| staged[i].mv);
        let aff = lanes_of(group, Some([0.0; 9]), |i| staged[i].affine);
        let dx = Lanes::splat(geo.dx);
        let d = [fx[0] * dx, fx[1] * dx, fx[2] * dx];
        // Loops rather than `from_fn` throughout: LLVM may leave a `from_fn` closure out of line,
        // compiled without the caller's AVX2.
        let mut q = [Lanes::ZERO; 3];
        // cols[k][r] = A[r][k]·dx: the node value's change per node step along axis k.
        let mut cols = [[Lanes::ZERO; 3]; 3];
        for r in 0..3 {
            q[r] = mv[r] - (aff[3 * r] * d[0] + aff[3 * r + 1] * d[1] + aff[3 * r + 2] * d[2]);
            for k in 0..3 {
                cols[k][r] = aff[3 * r + k] * dx;
            }
        }
        for a in 0..3 {
            let fa = Lanes::splat(a as f32);
            let mut qa = q;
            for r in 0..3 {
                qa[r] = q[r] + cols[0][r] * fa;
            }
            for b in 0..3 {
                let fb = Lanes::splat(b as f32);
                let mut qab = qa;
                for r in 0..3 {
                    qab[r] = qa[r] + cols[1][r] * fb;
                }
                let wab = w[0][a] * w[1][b];
                let delta = (a * LOCAL + b) * LOCAL;
                for c in 0..3 {
                    let fc = Lanes::splat(c as f32);
                    let wt = wab * w[2][c];
                    let mut vals = [wt * m; 4];
                    for r in 0..3 {
                        vals[r + 1] = wt * (qab[r] + cols[2][r] * fc);
                    }
                    st.add(&mut self.0, delta + c, &vals);
                }
            }
        }
    }
}

/// Gathers a group's APIC velocity and affine matrix C (row-major) from a block's 6³ nodes
/// (lanes 1..3 of each node hold its velocity), in [`super::transfer::gather`]'s order.
#[inline(always)]
pub fn gather(
    vel: &[[f32; 4]; LOCAL3],
    xs: &[Lanes; 3],
    geo: &Geometry,
    st: &impl Stencil,
) -> ([Lanes; 3], [Lanes; 9]) {
    let (w, fx) = lane_weights(xs, geo, st);
    let zero = [Lanes::ZERO; 3];
    let mut v = zero;
    // s[k][r] = Σ w v_r · offset_k.
    let mut s = [zero; 3];
    let (w0, w1, w2) = (w[2][0], w[2][1], w[2][2]);
    let two_w2 = Lanes::splat(2.0) * w2;
    for a in 0..3 {
        let (mut ra, mut rb, mut rc) = (zero, zero, zero);
        for b in 0..3 {
            let delta = (a * LOCAL + b) * LOCAL;
            let wb = w[1][b];
            let fb_wb = Lanes::splat(b as f32) * wb;
            for r in 0..3 {
                let (n0, n1, n2) =
                    (st.load(vel, delta, r + 1), st.load(vel, delta + 1, r + 1), st.load(vel, delta + 2, r + 1));
                let r0 = w0 * n0 + w1 * n1 + w2 * n2;
                let r1 = w1 * n1 + two_w2 * n2;
                ra[r] += wb * r0;
                rb[r] += fb_wb * r0;
                rc[r] += wb * r1;
            }
        }
        let wa = w[0][a];
        let fa_wa = Lanes::splat(a as f32) * wa;
        for r in 0..3 {
            v[r] += wa * ra[r];
            s[0][r] += fa_wa * ra[r];
            s[1][r] += wa * rb[r];
            s[2][r] += wa * rc[r];
        }
    }
    let apic = Lanes::splat(4.0 / geo.dx);
    let mut c = [Lanes::ZERO; 9];
    for r in 0..3 {
        for k in 0..3 {
            c[3 * r + k] = apic * (s[k][r] - v[r] * fx[k]);
        }
    }
    (v, c)
}

#[cfg(test)]
mod tests {
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};

    use super::super::transfer::{self, base_node};
    use super::*;

    /// A block at node (8, 4, 12) with dx 0.1, particles spread over its cells (some crowded).
    fn block(n: usize, rng: &mut rand_pcg::Pcg64) -> (Geometry, Vec<[f32; 3]>) {
        let geo = Geometry { origin: [-0.3, 0.2, 0.0], dx: 0.1, inv_dx: 10.0, lo: [8, 4, 12] };
        let x = (0..n)
            .map(|i| {
                // Every fifth particle lands in one cell, so some cells hold more than a group.
                let cell = if i % 5 == 0 { [1.0, 2.0, 3.0] } else { [0.0; 3].map(|_| rng.random_range(0..4) as f32) };
                std::array::from_fn(|a| {
                    let node = geo.lo[a] as f32 + cell[a] + rng.random_range(0.5f32..1.5);
                    geo.origin[a] + node * geo.dx
                })
            })
            .collect();
        (geo, x)
    }

    fn offset(p: &[f32; 3], geo: &Geometry) -> [usize; 3] {
        let b = base_node(p, &geo.origin, geo.inv_dx);
        std::array::from_fn(|a| (b[a] - geo.lo[a]) as usize)
    }

    fn cells_of(x: &[[f32; 3]], geo: &Geometry) -> Vec<u8> {
        x.iter()
            .map(|p| {
                let o = offset(p, geo);
                ((o[0] * 4 + o[1]) * 4 + o[2]) as u8
            })
            .collect()
    }

    /// Each lane's base-cell offset in a group.
    fn lane_offsets(g: &Group) -> Vec<[usize; 3]> {
        match g {
            Group::One(st, group) => vec![st.off; group.len()],
            Group::Mixed(st, group) => {
                (0..group.len()).map(|l| std::array::from_fn(|a| st.off[a][l] as usize)).collect()
            }
        }
    }

    #[test]
    fn groups_cover_each_particle_once_by_cell_in_order() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let (geo, x) = block(300, &mut rng);
        let cells = cells_of(&x, &geo);
        let mut groups = CellGroups::default();
        groups.build(&cells);
        let (mut seen, mut sizes, mut mixed) = (Vec::new(), Vec::new(), 0);
        let mut last_in_cell = [None::<u32>; CELLS];
        groups.for_each_group(|g| {
            let offs = lane_offsets(&g);
            let group = match g {
                Group::One(_, group) => group,
                Group::Mixed(st, group) => {
                    mixed += 1;
                    // The runs' masks cover every real lane exactly once, and no padding lane.
                    for l in 0..GROUP {
                        let runs = (0..st.segments).filter(|&s| st.masks[s][l]).count();
                        assert_eq!(runs, (l < group.len()) as usize, "lane {l}");
                    }
                    for s in 0..st.segments {
                        let l = (0..GROUP).find(|&l| st.masks[s][l]).expect("a run has lanes");
                        assert_eq!(st.rows[s], cell_row(cells[group[l] as usize]), "run {s}'s nodes");
                    }
                    assert!(st.segments > 1);
                    group
                }
            };
            assert!(!group.is_empty() && group.len() <= GROUP);
            for (l, &i) in group.iter().enumerate() {
                assert_eq!(offset(&x[i as usize], &geo), offs[l], "particle {i} in lane {l} of the wrong cell");
                let c = cells[i as usize] as usize;
                assert!(last_in_cell[c].is_none_or(|j| j < i), "particle order within cell {c}");
                last_in_cell[c] = Some(i);
            }
            sizes.push(group.len());
            seen.extend_from_slice(group);
        });
        seen.sort_unstable();
        assert_eq!(seen, (0..300).collect::<Vec<u32>>());
        // Every group is full but the block's last; the crowded cell's 60 fill 7 whole groups.
        assert!(sizes[..sizes.len() - 1].iter().all(|&n| n == GROUP), "{sizes:?}");
        assert_eq!(groups.fill(), (300, 300usize.div_ceil(GROUP) as u64));
        assert!(mixed > 10 && sizes.len() - mixed > 7, "{mixed} mixed of {}", sizes.len());
    }

    #[test]
    fn lane_gather_is_bit_identical_to_the_scalar_gather() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let (geo, x) = block(203, &mut rng);
        let vel: Box<[[f32; 4]; LOCAL3]> =
            Box::new(std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-2.0f32..2.0))));
        let mut groups = CellGroups::default();
        groups.build(&cells_of(&x, &geo));
        let (mut checked, mut mixed) = (0, 0);
        groups.for_each_group(|g| {
            let offs = lane_offsets(&g);
            let ((v, c), group) = match g {
                Group::One(st, group) => (gather(&vel, &positions(&x, group), &geo, &st), group),
                Group::Mixed(st, group) => {
                    mixed += group.len();
                    (gather(&vel, &positions(&x, group), &geo, &st), group)
                }
            };
            for (l, &i) in group.iter().enumerate() {
                let p = &x[i as usize];
                let base = base_node(p, &geo.origin, geo.inv_dx);
                let (w, fx) = transfer::weights(p, &geo.origin, geo.inv_dx, &base);
                let (sv, sc) = transfer::gather(&vel, &w, &fx, offs[l], geo.dx);
                for r in 0..3 {
                    assert_eq!(v[r].0[l].to_bits(), sv[r].to_bits(), "v[{r}] of particle {i}");
                }
                for e in 0..9 {
                    assert_eq!(c[e].0[l].to_bits(), sc[e].to_bits(), "C[{e}] of particle {i}");
                }
                checked += 1;
            }
        });
        assert_eq!(checked, 203);
        assert!(mixed > 100, "{mixed} particles in mixed groups");
    }

    #[test]
    fn lane_scatter_matches_the_scalar_scatter() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        let (geo, x) = block(250, &mut rng);
        let staged: Vec<Staged> = (0..x.len())
            .map(|_| Staged {
                m: rng.random_range(0.5f32..2.0),
                mv: std::array::from_fn(|_| rng.random_range(-1.0f32..1.0)),
                affine: std::array::from_fn(|_| rng.random_range(-20.0f32..20.0)),
            })
            .collect();
        let mut groups = CellGroups::default();
        groups.build(&cells_of(&x, &geo));
        // The whole-cell groups, the mixed ones, and both (the solver's sum).
        let mut lanes = [LaneBuffer::default(), LaneBuffer::default(), LaneBuffer::default()];
        let mut members = [Vec::new(), Vec::new(), Vec::new()];
        for l in &mut lanes {
            l.clear();
        }
        groups.for_each_group(|g| match g {
            Group::One(st, group) => {
                lanes[0].scatter(&staged, &x, group, &geo, &st);
                lanes[2].scatter(&staged, &x, group, &geo, &st);
                members[0].extend_from_slice(group);
            }
            Group::Mixed(st, group) => {
                lanes[1].scatter(&staged, &x, group, &geo, &st);
                lanes[2].scatter(&staged, &x, group, &geo, &st);
                members[1].extend_from_slice(group);
            }
        });
        members[2] = (0..x.len() as u32).collect();
        assert!(members[0].len() >= 48 && members[1].len() > 100, "{} / {}", members[0].len(), members[1].len());
        for ((lanes, members), reach) in lanes.iter().zip(&members).zip([150, 300, 400]) {
            let mut got = [[0.0f32; 4]; LOCAL3];
            lanes.sum_into(&mut got);
            // The reference: the scalar scatter, particle by particle, summed in f64.
            let mut want = vec![[0.0f64; 4]; LOCAL3];
            let mut scale = vec![[0.0f64; 4]; LOCAL3];
            for &i in members {
                let (p, s) = (&x[i as usize], &staged[i as usize]);
                let base = base_node(p, &geo.origin, geo.inv_dx);
                let (w, fx) = transfer::weights(p, &geo.origin, geo.inv_dx, &base);
                let mut one = [[0.0f32; 4]; LOCAL3];
                let affine = Matrix3::from_row_slice(&s.affine);
                transfer::scatter(&mut one, &w, &fx, offset(p, &geo), geo.dx, s.m, &Vector3::from(s.mv), &affine);
                for (n, o) in one.iter().enumerate() {
                    for k in 0..4 {
                        want[n][k] += o[k] as f64;
                        scale[n][k] += (o[k] as f64).abs();
                    }
                }
            }
            let mut nonzero = 0;
            for n in 0..LOCAL3 {
                for k in 0..4 {
                    let err = (got[n][k] as f64 - want[n][k]).abs();
                    // f32 sums of ~100 terms: a few ulp of the summed magnitudes; a node no lane
                    // reaches stays exactly zero.
                    assert!(err <= 1e-5 * scale[n][k] + 1e-12, "node {n}[{k}]: {} vs {}", got[n][k], want[n][k]);
                    assert!(scale[n][k] != 0.0 || got[n][k] == 0.0, "node {n}[{k}] written by no particle");
                    nonzero += (want[n][k] != 0.0) as usize;
                }
            }
            assert!(nonzero > reach, "the particles reach much of the buffer ({nonzero} values)");
        }
    }
}
