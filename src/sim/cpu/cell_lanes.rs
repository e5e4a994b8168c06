//! P2G and G2P eight particles at a time. Particles with the same base cell share all 27 stencil
//! nodes, so a block's particles are grouped by base cell (a stable counting sort) and each group
//! of up to [`GROUP`] runs in SIMD lanes: node values are broadcast, weights are per lane. That
//! replaces one 4-wide node operation per particle with one 8-wide operation per group.
//!
//! - G2P does each lane's arithmetic in [`super::transfer::gather`]'s order, so a particle's
//!   velocity and C are bit-identical to it.
//! - P2G adds each lane's share into that lane's own 6³ buffer and sums the eight buffers at the
//!   end of the block. The node sums are grouped differently from
//!   [`super::transfer::scatter`]'s particle-order sums, so they differ by rounding (the tests
//!   bound it); the order is fixed by the particles, so runs stay identical for any thread count.
//!
//! Padding lanes carry zero mass and momentum at the group's first position: they add exact
//! zeros, and their gathered values are dropped.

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

/// A block's particles ordered by base cell; `starts[c]..starts[c + 1]` indexes `order`.
pub struct CellGroups {
    order: Vec<u32>,
    starts: [u32; CELLS + 1],
    /// Lane groups: Σ over cells of ⌈particles / GROUP⌉.
    groups: u32,
}

impl Default for CellGroups {
    fn default() -> Self {
        CellGroups { order: Vec::new(), starts: [0; CELLS + 1], groups: 0 }
    }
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

impl CellGroups {
    /// Sorts a block's particles by base cell (`cells`, one per particle), keeping particle
    /// order within a cell.
    #[inline(always)]
    pub fn build(&mut self, cells: &[u8]) {
        let mut counts = [0u32; CELLS];
        for &c in cells {
            counts[c as usize % CELLS] += 1;
        }
        self.starts[0] = 0;
        self.groups = 0;
        for c in 0..CELLS {
            self.starts[c + 1] = self.starts[c] + counts[c];
            self.groups += counts[c].div_ceil(GROUP as u32);
        }
        let mut next: [u32; CELLS] = std::array::from_fn(|c| self.starts[c]);
        self.order.clear();
        self.order.resize(cells.len(), 0);
        for (i, &c) in cells.iter().enumerate() {
            let slot = &mut next[c as usize % CELLS];
            self.order[*slot as usize] = i as u32;
            *slot += 1;
        }
    }

    /// (particles, lane groups) of the block: the lanes' fill is particles / (groups · GROUP).
    pub fn fill(&self) -> (u64, u64) {
        (self.order.len() as u64, self.groups as u64)
    }

    /// Calls `f(cell offset, particle indices)` for every group of at most [`GROUP`] particles.
    #[inline(always)]
    pub fn for_each_group(&self, mut f: impl FnMut([usize; 3], &[u32])) {
        for c in 0..CELLS {
            let run = &self.order[self.starts[c] as usize..self.starts[c + 1] as usize];
            for group in run.chunks(GROUP) {
                f([c / 16, c / 4 % 4, c % 4], group);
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
fn lane_weights(x: &[Lanes; 3], geo: &Geometry, off: [usize; 3]) -> ([[Lanes; 3]; 3], [Lanes; 3]) {
    let mut w = [[Lanes::ZERO; 3]; 3];
    let mut fx = [Lanes::ZERO; 3];
    let s = Lanes::splat;
    for a in 0..3 {
        let base = (geo.lo[a] + off[a] as i32) as f32;
        let f = (x[a] - s(geo.origin[a])) * s(geo.inv_dx) - s(base);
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
    pub fn scatter(&mut self, staged: &[Staged], x: &[[f32; 3]], group: &[u32], geo: &Geometry, off: [usize; 3]) {
        let xs = lanes_of(group, None, |i| x[i]);
        let (w, fx) = lane_weights(&xs, geo, off);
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
                let row = ((off[0] + a) * LOCAL + off[1] + b) * LOCAL + off[2];
                for c in 0..3 {
                    let fc = Lanes::splat(c as f32);
                    let wt = wab * w[2][c];
                    let node = &mut self.0[row + c];
                    node[0] += wt * m;
                    for r in 0..3 {
                        node[r + 1] += wt * (qab[r] + cols[2][r] * fc);
                    }
                }
            }
        }
    }
}

/// Gathers a group's APIC velocity and affine matrix C (row-major) from a block's 6³ nodes
/// (lanes 1..3 of each node hold its velocity), in [`super::transfer::gather`]'s order.
#[inline(always)]
pub fn gather(vel: &[[f32; 4]; LOCAL3], xs: &[Lanes; 3], geo: &Geometry, off: [usize; 3]) -> ([Lanes; 3], [Lanes; 9]) {
    let (w, fx) = lane_weights(xs, geo, off);
    let zero = [Lanes::ZERO; 3];
    let mut v = zero;
    // s[k][r] = Σ w v_r · offset_k.
    let mut s = [zero; 3];
    let (w0, w1, w2) = (w[2][0], w[2][1], w[2][2]);
    let two_w2 = Lanes::splat(2.0) * w2;
    for a in 0..3 {
        let (mut ra, mut rb, mut rc) = (zero, zero, zero);
        for b in 0..3 {
            let row = ((off[0] + a) * LOCAL + off[1] + b) * LOCAL + off[2];
            let (g0, g1, g2) = (vel[row], vel[row + 1], vel[row + 2]);
            let wb = w[1][b];
            let fb_wb = Lanes::splat(b as f32) * wb;
            for r in 0..3 {
                let (n0, n1, n2) = (Lanes::splat(g0[r + 1]), Lanes::splat(g1[r + 1]), Lanes::splat(g2[r + 1]));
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

    #[test]
    fn groups_cover_each_particle_once_by_cell_in_order() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        let (geo, x) = block(300, &mut rng);
        let mut groups = CellGroups::default();
        groups.build(&cells_of(&x, &geo));
        let mut seen = Vec::new();
        groups.for_each_group(|off, group| {
            assert!(!group.is_empty() && group.len() <= GROUP);
            assert!(group.windows(2).all(|w| w[0] < w[1]), "particle order within a cell");
            for &i in group {
                assert_eq!(offset(&x[i as usize], &geo), off, "particle {i} grouped in the wrong cell");
            }
            seen.extend_from_slice(group);
        });
        seen.sort_unstable();
        assert_eq!(seen, (0..300).collect::<Vec<u32>>());
    }

    #[test]
    fn lane_gather_is_bit_identical_to_the_scalar_gather() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(5);
        let (geo, x) = block(200, &mut rng);
        let vel: Box<[[f32; 4]; LOCAL3]> =
            Box::new(std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-2.0f32..2.0))));
        let mut groups = CellGroups::default();
        groups.build(&cells_of(&x, &geo));
        let mut checked = 0;
        groups.for_each_group(|off, group| {
            let (v, c) = gather(&vel, &positions(&x, group), &geo, off);
            for (l, &i) in group.iter().enumerate() {
                let p = &x[i as usize];
                let base = base_node(p, &geo.origin, geo.inv_dx);
                let (w, fx) = transfer::weights(p, &geo.origin, geo.inv_dx, &base);
                let (sv, sc) = transfer::gather(&vel, &w, &fx, off, geo.dx);
                for r in 0..3 {
                    assert_eq!(v[r].0[l].to_bits(), sv[r].to_bits(), "v[{r}] of particle {i}");
                }
                for e in 0..9 {
                    assert_eq!(c[e].0[l].to_bits(), sc[e].to_bits(), "C[{e}] of particle {i}");
                }
                checked += 1;
            }
        });
        assert_eq!(checked, 200);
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
        let mut lanes = LaneBuffer::default();
        lanes.clear();
        groups.for_each_group(|off, group| lanes.scatter(&staged, &x, group, &geo, off));
        let mut got = [[0.0f32; 4]; LOCAL3];
        lanes.sum_into(&mut got);
        // The reference: the scalar scatter, particle by particle, summed in f64.
        let mut want = vec![[0.0f64; 4]; LOCAL3];
        let mut scale = vec![[0.0f64; 4]; LOCAL3];
        for (p, s) in x.iter().zip(&staged) {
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
                // f32 sums of ~100 terms: a few ulp of the summed magnitudes.
                assert!(err <= 1e-5 * scale[n][k] + 1e-12, "node {n}[{k}]: {} vs {}", got[n][k], want[n][k]);
                nonzero += (want[n][k] != 0.0) as usize;
            }
        }
        assert!(nonzero > 400, "the particles reach most of the buffer ({nonzero} values)");
    }
}
