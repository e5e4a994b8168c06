//! Sparse grid of 4³-node blocks, allocated only where particles are, and the deterministic
//! MLS-MPM transfers.
//!
//! Particles are kept sorted by the block of their stencil's base node. A particle whose base
//! node lies in block `b` touches nodes `4b .. 4b+5` on each axis, i.e. only blocks `b` and
//! `b + 1`. P2G therefore scatters each particle block into a private 6³ buffer (8 particles at
//! a time, grouped by base cell, [`super::cell_lanes`], no atomics), and every grid block then sums the
//! ≤ 8 buffers that overlap it in a fixed order — bit-identical results for any thread count.

#[cfg(test)]
use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::sim::colliders;
#[cfg(test)]
use crate::sim::models;
use crate::sim::models::lanes::{self, FcIn, LANES, VF};
use crate::sim::models::lanes_update::{self, LaneMaterials};
use crate::sim::params::{ModelKind, SimConfig};
use crate::sim::state::{Particles, IDENTITY};

use super::cell_lanes::{self, CellGroups, Geometry, Group, LaneBuffer, Lanes, Staged, Stencil, GROUP};
use super::transfer::{LOCAL, LOCAL3};

pub const BLOCK: i32 = 4;
const _: () = assert!(BLOCK == 4, "block_keys divides by shifting");
const NODES: usize = 64;
const BITS: u32 = 21;
const MASK: u64 = (1 << BITS) - 1;

/// Block key: three 21-bit block coordinates (the domain is checked to fit).
pub fn key(b: [i32; 3]) -> u64 {
    ((b[0] as u64 & MASK) << (2 * BITS)) | ((b[1] as u64 & MASK) << BITS) | (b[2] as u64 & MASK)
}
pub fn unkey(k: u64) -> [i32; 3] {
    [((k >> (2 * BITS)) & MASK) as i32, ((k >> BITS) & MASK) as i32, (k & MASK) as i32]
}
/// Largest number of cells per axis the keys can address.
pub const MAX_CELLS: i64 = (BLOCK as i64) << BITS;

/// Each particle's block key (`u64::MAX` when inactive) and the base cell of its stencil within
/// that block, `(x * 4 + y) * 4 + z`. Eight particles at a time, so the floors vectorise.
pub fn block_keys(x: &[[f32; 3]], active: &[u8], cfg: &SimConfig, keys: &mut [u64], cells: &mut [u8]) {
    const CHUNK: usize = 4096;
    let origin = cfg.domain_min;
    let inv_dx = 1.0 / cfg.dx;
    let isa = Isa::detect();
    let chunks = x.par_chunks(CHUNK).zip(active.par_chunks(CHUNK));
    chunks.zip(keys.par_chunks_mut(CHUNK)).zip(cells.par_chunks_mut(CHUNK)).for_each(|(((x, active), keys), cells)| {
        // SAFETY: `Isa::detect` checked that the CPU has the instructions.
        match isa {
            #[cfg(target_arch = "x86_64")]
            Isa::Avx512 => unsafe { avx512::keys(x, active, origin, inv_dx, keys, cells) },
            #[cfg(target_arch = "x86_64")]
            Isa::Avx2 => unsafe { avx2::keys(x, active, origin, inv_dx, keys, cells) },
            Isa::Base => keys_chunk(x, active, origin, inv_dx, keys, cells),
        }
    });
}

/// `floor(v) as i32` for |v| ≤ 1e9 (NaN gives −1e9), in a form LLVM vectorises: the clamp
/// keeps the conversion in range, where `as i32`'s saturation stayed scalar.
#[inline(always)]
fn floor_lanes(v: [f32; 8]) -> [i32; 8] {
    let mut out = [0; 8];
    for l in 0..8 {
        // Not `clamp`: it passes NaN through, and NaN must not reach the unchecked conversion.
        #[allow(clippy::manual_clamp)]
        let c = v[l].max(-1.0e9).min(1.0e9);
        // SAFETY: `c` is finite and within i32's range.
        let t: i32 = unsafe { c.to_int_unchecked() };
        out[l] = t - (c < t as f32) as i32;
    }
    out
}

/// [`block_keys`] for one chunk (the baseline build does not vectorise the floors).
#[inline(always)]
fn keys_chunk(x: &[[f32; 3]], active: &[u8], origin: [f32; 3], inv_dx: f32, keys: &mut [u64], cells: &mut [u8]) {
    for (((x, active), keys), cells) in
        x.chunks(8).zip(active.chunks(8)).zip(keys.chunks_mut(8)).zip(cells.chunks_mut(8))
    {
        let mut pos = [[0.0f32; 8]; 3];
        for (l, p) in x.iter().enumerate() {
            for a in 0..3 {
                // base_node's expression, lane by lane.
                pos[a][l] = (p[a] - origin[a]) * inv_dx - 0.5;
            }
        }
        let base = pos.map(floor_lanes);
        // BLOCK is 4: the Euclidean quotient is an arithmetic shift, the remainder a mask.
        for l in 0..x.len() {
            let b = [base[0][l], base[1][l], base[2][l]];
            keys[l] = if active[l] == 0 { u64::MAX } else { key([b[0] >> 2, b[1] >> 2, b[2] >> 2]) };
            cells[l] = (((b[0] & 3) * 4 + (b[1] & 3)) * 4 + (b[2] & 3)) as u8;
        }
    }
}

/// A contiguous run of particles sharing a block.
#[derive(Debug, Clone, Copy)]
pub struct ParticleBlock {
    pub key: u64,
    pub start: usize,
    pub end: usize,
}

/// What went wrong in a block during P2G: count of bad particles and the first one's material;
/// and the block's elastic energy Σ V⁰ψ(F) for the per-substep energy guard.
#[derive(Debug, Clone, Copy, Default)]
pub struct BlockHealth {
    pub bad: u32,
    pub material: u32,
    pub non_finite: bool,
    pub elastic: f64,
}

/// Per-block reductions of G2P: the largest speed, and kinetic and potential energy of the new
/// state (potential measured from the domain's low corner along −g, as `CpuSolver::energies`).
#[derive(Debug, Clone, Copy, Default)]
pub struct G2pSums {
    pub vmax: f32,
    pub kinetic: f64,
    pub potential: f64,
}

#[derive(Default)]
pub struct SparseGrid {
    /// Sorted keys of allocated grid blocks, and per block 64 nodes of (mass, momentum→velocity).
    pub keys: Vec<u64>,
    pub nodes: Vec<[[f32; 4]; NODES]>,
    /// Per particle block: its 6³ private P2G buffer.
    local: Vec<[[f32; 4]; LOCAL3]>,
    /// Per particle block: its particles by base cell, built in P2G and read again in G2P
    /// (positions do not move in between).
    groups: Vec<CellGroups>,
}

/// Mutable views of one particle block's arrays.
struct View<'a> {
    x: &'a mut [[f32; 3]],
    v: &'a mut [[f32; 3]],
    f: &'a mut [[f32; 9]],
    c: &'a mut [[f32; 9]],
    plastic: &'a mut [f32],
    mass: &'a [f32],
    volume0: &'a [f32],
    material: &'a [u32],
    /// Base cell within the block, per particle.
    cells: &'a [u8],
}

fn split<'a, T>(mut s: &'a mut [T], blocks: &[ParticleBlock]) -> Vec<&'a mut [T]> {
    let mut out = Vec::with_capacity(blocks.len());
    let mut at = 0;
    for b in blocks {
        let (_, rest) = s.split_at_mut(b.start - at);
        let (mine, rest) = rest.split_at_mut(b.end - b.start);
        out.push(mine);
        s = rest;
        at = b.end;
    }
    out
}

fn views<'a>(p: &'a mut Particles, cells: &'a [u8], blocks: &[ParticleBlock]) -> Vec<View<'a>> {
    let xs = split(&mut p.x, blocks);
    let vs = split(&mut p.v, blocks);
    let fs = split(&mut p.f, blocks);
    let cs = split(&mut p.c, blocks);
    let ps = split(&mut p.plastic, blocks);
    xs.into_iter()
        .zip(vs)
        .zip(fs)
        .zip(cs)
        .zip(ps)
        .zip(blocks)
        .map(|(((((x, v), f), c), plastic), b)| View {
            x,
            v,
            f,
            c,
            plastic,
            mass: &p.mass[b.start..b.end],
            volume0: &p.volume0[b.start..b.end],
            material: &p.material[b.start..b.end],
            cells: &cells[b.start..b.end],
        })
        .collect()
}

#[cfg(test)]
fn mat3(a: &[f32; 9]) -> Matrix3<f32> {
    Matrix3::from_row_slice(a)
}
#[cfg(test)]
fn arr9(m: &Matrix3<f32>) -> [f32; 9] {
    [m[(0, 0)], m[(0, 1)], m[(0, 2)], m[(1, 0)], m[(1, 1)], m[(1, 2)], m[(2, 0)], m[(2, 1)], m[(2, 2)]]
}

/// Bounds on det F beyond which a particle counts as exploded or collapsed.
pub use crate::sim::host::{J_MAX, J_MIN};

/// Counts a particle whose stress or F is not finite, or whose J left [`J_MIN`, `J_MAX`].
#[inline(always)]
fn note_health(health: &mut BlockHealth, finite: bool, j: f32, material: u32) {
    if !finite || !(J_MIN..=J_MAX).contains(&j) {
        if health.bad == 0 {
            health.material = material;
        }
        health.bad += 1;
        health.non_finite |= !finite;
    }
}

/// What P2G needs of a particle with stress τ: m, m v and the APIC + stress matrix.
#[inline(always)]
fn stage(view: &View, i: usize, affine: [f32; 9]) -> Staged {
    let (m, v) = (view.mass[i], view.v[i]);
    Staged { m, mv: [v[0] * m, v[1] * m, v[2] * m], affine }
}

/// P2G's constitutive step for particles `start .. start + len` of a block, one at a time (any
/// model): trial F, the model's update, and the staged scatter values. The lanes' reference.
#[cfg(test)]
fn constitutive_one_by_one(view: &mut View, start: usize, len: usize, cfg: &SimConfig, dt: f32, out: &mut ChunkOut) {
    for i in start..start + len {
        let c = mat3(&view.c[i]);
        let f = (Matrix3::identity() + c * dt) * mat3(&view.f[i]);
        let mat = &cfg.materials[view.material[i] as usize];
        let up = models::update(mat, &f, &mut view.plastic[i]);
        let finite = up.tau.iter().all(|t| t.is_finite()) && up.f.iter().all(|t| t.is_finite());
        note_health(out.health, finite, up.j, view.material[i]);
        view.f[i] = arr9(&up.f);
        out.health.elastic += up.psi * view.volume0[i] as f64;
        let affine = up.tau * (out.stress_scale * view.volume0[i]) + c * view.mass[i];
        out.staged[i] = stage(view, i, arr9(&affine));
    }
}

/// The per-block outputs of the constitutive step.
struct ChunkOut<'a> {
    health: &'a mut BlockHealth,
    staged: &'a mut [Staged],
    /// −dt 4/dx²: the MLS stress term's factor before V⁰.
    stress_scale: f32,
}

/// [`constitutive_one_by_one`] for [`LANES`] fixed-corotated (or rigid) particles at once, in
/// SIMD lanes: every lane does the per-particle path's operations in its order, so the results
/// are bit-identical to it. Padding lanes hold F = I, C = 0 and are dropped.
#[inline(always)]
fn fixed_corotated_in_lanes(view: &mut View, start: usize, len: usize, cfg: &SimConfig, dt: f32, out: &mut ChunkOut) {
    let zero = VF::splat(0.0);
    let mut c = [zero; 9];
    let mut f = IDENTITY.map(VF::splat);
    let (mut mu, mut lambda, mut m, mut vol) = (VF::splat(1.0), VF::splat(1.0), zero, zero);
    for l in 0..len {
        let i = start + l;
        for e in 0..9 {
            c[e].0[l] = view.c[i][e];
            f[e].0[l] = view.f[i][e];
        }
        let mat = &cfg.materials[view.material[i] as usize];
        (mu.0[l], lambda.0[l]) = (mat.mu, mat.lambda);
        (m.0[l], vol.0[l]) = (view.mass[i], view.volume0[i]);
    }
    let trial = lanes::trial_deformation(&c, &f, dt);
    let r = lanes::fixed_corotated(&FcIn { f: trial, mu, lambda });
    let scale_vol = VF::splat(out.stress_scale) * vol;
    let mut affine = [zero; 9];
    // x · 0 is 0 for finite x and NaN for ±∞ or NaN, so the sum is 0 exactly when all are finite.
    let mut non_finite = zero;
    for e in 0..9 {
        affine[e] = r.tau[e] * scale_vol + c[e] * m;
        non_finite = non_finite + r.tau[e] * zero + trial[e] * zero;
    }
    for l in 0..len {
        let i = start + l;
        note_health(out.health, non_finite.0[l] == 0.0, r.j.0[l], view.material[i]);
        view.f[i] = std::array::from_fn(|e| trial[e].0[l]);
        out.health.elastic += r.psi[l] * view.volume0[i] as f64;
        out.staged[i] = stage(view, i, std::array::from_fn(|e| affine[e].0[l]));
    }
}

/// [`constitutive_one_by_one`] for [`LANES`] particles of any materials and models at once, in
/// SIMD lanes ([`lanes_update`]): bit-identical to it. Padding lanes hold F = I, C = 0 and are
/// dropped.
#[inline(always)]
fn constitutive_in_lanes(view: &mut View, start: usize, len: usize, cfg: &SimConfig, dt: f32, out: &mut ChunkOut) {
    let zero = VF::splat(0.0);
    let mut c = [zero; 9];
    let mut f = IDENTITY.map(VF::splat);
    let (mut m, mut vol, mut plastic) = (zero, zero, zero);
    let mut mats = LaneMaterials::default();
    let mut last = u32::MAX;
    for l in 0..len {
        let i = start + l;
        for e in 0..9 {
            c[e].0[l] = view.c[i][e];
            f[e].0[l] = view.f[i][e];
        }
        let id = view.material[i];
        if id != last {
            mats.set(l, &cfg.materials[id as usize]);
            last = id;
        } else {
            mats.copy_lane(l - 1, l);
        }
        (m.0[l], vol.0[l], plastic.0[l]) = (view.mass[i], view.volume0[i], view.plastic[i]);
    }
    let trial = lanes::trial_deformation(&c, &f, dt);
    let r = lanes_update::update(&mats, &trial, &mut plastic);
    let scale_vol = VF::splat(out.stress_scale) * vol;
    let mut affine = [zero; 9];
    // x · 0 is 0 for finite x and NaN for ±∞ or NaN, so the sum is 0 exactly when all are finite.
    let mut non_finite = zero;
    for e in 0..9 {
        affine[e] = r.tau[e] * scale_vol + c[e] * m;
        non_finite = non_finite + r.tau[e] * zero + r.f[e] * zero;
    }
    for l in 0..len {
        let i = start + l;
        note_health(out.health, non_finite.0[l] == 0.0, r.j.0[l], view.material[i]);
        view.f[i] = std::array::from_fn(|e| r.f[e].0[l]);
        view.plastic[i] = plastic.0[l];
        out.health.elastic += r.psi[l] * view.volume0[i] as f64;
        out.staged[i] = stage(view, i, std::array::from_fn(|e| affine[e].0[l]));
    }
}

impl SparseGrid {
    /// Allocates the blocks the particle blocks touch (each block and its +1 neighbours).
    pub fn allocate(&mut self, blocks: &[ParticleBlock]) {
        self.keys.clear();
        for b in blocks {
            let c = unkey(b.key);
            for o in 0..8 {
                self.keys.push(key([c[0] + (o >> 2 & 1), c[1] + (o >> 1 & 1), c[2] + (o & 1)]));
            }
        }
        self.keys.sort_unstable();
        self.keys.dedup();
        self.nodes.resize(self.keys.len(), [[0.0; 4]; NODES]);
        self.local.resize(blocks.len(), [[0.0; 4]; LOCAL3]);
        self.groups.resize_with(blocks.len(), CellGroups::default);
    }

    /// (particles, lane groups) of the latest P2G's cell groups, over the first `blocks` blocks.
    pub fn lane_fill(&self, blocks: usize) -> (u64, u64) {
        self.groups[..blocks.min(self.groups.len())]
            .iter()
            .map(CellGroups::fill)
            .fold((0, 0), |(p, g), (bp, bg)| (p + bp, g + bg))
    }

    /// P2G: constitutive update of every particle (F and plastic state written back) and the
    /// scatter of mass, momentum and stress into each block's private buffer.
    pub fn p2g(
        &mut self,
        p: &mut Particles,
        cells: &[u8],
        blocks: &[ParticleBlock],
        cfg: &SimConfig,
        dt: f32,
    ) -> Vec<BlockHealth> {
        let mut vs = views(p, cells, blocks);
        let locals = &mut self.local[..blocks.len()];
        let groups = &mut self.groups[..blocks.len()];
        let isa = Isa::detect();
        vs.par_iter_mut()
            .zip(locals.par_iter_mut().zip(groups.par_iter_mut()))
            .zip(blocks.par_iter())
            .map_init(Scratch::default, |scratch, ((view, (local, groups)), pb)| {
                groups.build(view.cells);
                let out = BlockOut { local, groups, scratch };
                // SAFETY: `Isa::detect` checked that the CPU has the instructions.
                match isa {
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx512 => unsafe { avx512::p2g(view, out, pb.key, cfg, dt) },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 => unsafe { avx2::p2g(view, out, pb.key, cfg, dt) },
                    Isa::Base => p2g_block(view, out, pb.key, cfg, dt),
                }
            })
            .collect()
    }

    /// Sums the private buffers into the grid blocks (fixed order) and updates node velocities:
    /// momentum → velocity, gravity, colliders. `t` is the time at the end of the substep.
    pub fn reduce_and_update(&mut self, pkeys: &[u64], cfg: &SimConfig, dt: f32, t: f64) {
        let local = &self.local;
        let g = cfg.gravity;
        let dx = cfg.dx;
        let origin = cfg.domain_min;
        let domain = (cfg.domain_min, cfg.domain_max);
        let placed: Vec<colliders::Placed> = cfg.colliders.iter().map(|c| colliders::place(c, t)).collect();
        self.nodes[..self.keys.len()].par_iter_mut().zip(self.keys.par_iter()).for_each(|(nodes, &gk)| {
            nodes.fill([0.0; 4]);
            let gc = unkey(gk);
            for o in 0..8 {
                let off = [o >> 2 & 1, o >> 1 & 1, o & 1];
                let pc = [gc[0] - off[0], gc[1] - off[1], gc[2] - off[2]];
                if pc.iter().any(|&c| c < 0) {
                    continue;
                }
                let Ok(pi) = pkeys.binary_search(&key(pc)) else { continue };
                let buf = &local[pi];
                for_each_shared_node(off, |node, l| {
                    let (n, s) = (&mut nodes[node], &buf[l]);
                    n[0] += s[0];
                    n[1] += s[1];
                    n[2] += s[2];
                    n[3] += s[3];
                });
            }
            for (idx, n) in nodes.iter_mut().enumerate() {
                if n[0] <= 0.0 {
                    continue;
                }
                let inv = 1.0 / n[0];
                let mut v = [n[1] * inv + dt * g[0], n[2] * inv + dt * g[1], n[3] * inv + dt * g[2]];
                if !placed.is_empty() {
                    let ni = [idx as i32 / 16, idx as i32 / 4 % 4, idx as i32 % 4];
                    let x: [f64; 3] =
                        std::array::from_fn(|a| origin[a] as f64 + ((gc[a] * BLOCK + ni[a]) as f64) * dx as f64);
                    colliders::apply(&placed, domain, dx, x, &mut v);
                }
                n[1] = v[0];
                n[2] = v[1];
                n[3] = v[2];
            }
        });
    }

    /// G2P: APIC velocity and affine matrix from the grid, then advection. Returns the largest
    /// particle speed and the new state's kinetic and potential energy (summed per block, then
    /// over blocks in order, so the sums are deterministic).
    pub fn g2p(&self, p: &mut Particles, cells: &[u8], blocks: &[ParticleBlock], cfg: &SimConfig, dt: f32) -> G2pSums {
        let mut vs = views(p, cells, blocks);
        let isa = Isa::detect();
        vs.par_iter_mut()
            .zip(self.groups[..blocks.len()].par_iter())
            .zip(blocks.par_iter())
            .map(|((view, groups), pb)| {
                let vel = self.block_velocities(pb.key);
                // SAFETY: `Isa::detect` checked that the CPU has the instructions.
                match isa {
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx512 => unsafe { avx512::g2p(view, &vel, groups, pb.key, cfg, dt) },
                    #[cfg(target_arch = "x86_64")]
                    Isa::Avx2 => unsafe { avx2::g2p(view, &vel, groups, pb.key, cfg, dt) },
                    Isa::Base => g2p_block(view, &vel, groups, pb.key, cfg, dt),
                }
            })
            .collect::<Vec<_>>()
            .into_iter()
            .fold(G2pSums::default(), |a, b| G2pSums {
                vmax: a.vmax.max(b.vmax),
                kinetic: a.kinetic + b.kinetic,
                potential: a.potential + b.potential,
            })
    }

    /// The 6³ nodes (mass, velocity) a particle block's stencils read, copied from the ≤ 8 grid
    /// blocks they overlap.
    fn block_velocities(&self, pkey: u64) -> Box<[[f32; 4]; LOCAL3]> {
        let bc = unkey(pkey);
        let mut vel = Box::new([[0.0f32; 4]; LOCAL3]);
        for o in 0..8 {
            let off = [o >> 2 & 1, o >> 1 & 1, o & 1];
            let gk = key([bc[0] + off[0], bc[1] + off[1], bc[2] + off[2]]);
            let Ok(gi) = self.keys.binary_search(&gk) else { continue };
            let nodes = &self.nodes[gi];
            for_each_shared_node(off, |node, l| vel[l] = nodes[node]);
        }
        vel
    }
}

/// The nodes a grid block shares with the local buffer of the particle block `off` (0 or 1 per
/// axis) below it: calls `f(node in the grid block, node in the local buffer)`. Grid node n
/// (0..4) is local node n + 4·off; the local buffer spans 6 nodes, so an offset block shares 2.
#[inline(always)]
fn for_each_shared_node(off: [i32; 3], mut f: impl FnMut(usize, usize)) {
    let range = |o: i32| if o == 0 { 0..4usize } else { 0..2usize };
    let shift = off.map(|o| 4 * o as usize);
    for nx in range(off[0]) {
        for ny in range(off[1]) {
            for nz in range(off[2]) {
                f((nx * 4 + ny) * 4 + nz, ((nx + shift[0]) * LOCAL + ny + shift[1]) * LOCAL + nz + shift[2]);
            }
        }
    }
}

/// Which build of the block loops this CPU runs. All builds do the same IEEE operations (Rust
/// never fuses a multiply-add), so they agree bit for bit; the wider ones only have more and
/// wider registers and `vroundps`.
#[derive(Clone, Copy)]
enum Isa {
    Base,
    #[cfg(target_arch = "x86_64")]
    Avx2,
    #[cfg(target_arch = "x86_64")]
    Avx512,
}

impl Isa {
    /// The widest build the CPU supports (std caches the answer).
    fn detect() -> Isa {
        #[cfg(target_arch = "x86_64")]
        {
            if std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") {
                return Isa::Avx512;
            }
            if std::is_x86_feature_detected!("avx2") {
                return Isa::Avx2;
            }
        }
        Isa::Base
    }
}

macro_rules! block_builds {
    ($name:ident, $features:literal) => {
        /// [`p2g_block`], [`g2p_block`] and [`keys_chunk`] compiled for these target features.
        #[cfg(target_arch = "x86_64")]
        mod $name {
            use super::*;
            #[target_feature(enable = $features)]
            pub(super) unsafe fn p2g(
                view: &mut View,
                out: BlockOut,
                pkey: u64,
                cfg: &SimConfig,
                dt: f32,
            ) -> BlockHealth {
                p2g_block(view, out, pkey, cfg, dt)
            }
            #[target_feature(enable = $features)]
            pub(super) unsafe fn keys(
                x: &[[f32; 3]],
                active: &[u8],
                origin: [f32; 3],
                inv_dx: f32,
                keys: &mut [u64],
                cells: &mut [u8],
            ) {
                keys_chunk(x, active, origin, inv_dx, keys, cells)
            }
            #[target_feature(enable = $features)]
            pub(super) unsafe fn g2p(
                view: &mut View,
                vel: &[[f32; 4]; LOCAL3],
                groups: &CellGroups,
                pkey: u64,
                cfg: &SimConfig,
                dt: f32,
            ) -> G2pSums {
                g2p_block(view, vel, groups, pkey, cfg, dt)
            }
        }
    };
}
block_builds!(avx2, "avx2");
block_builds!(avx512, "avx2,avx512f,avx512vl");

/// Per-thread scratch of P2G's block loop.
#[derive(Default)]
struct Scratch {
    staged: Vec<Staged>,
    lanes: LaneBuffer,
}

/// Where one particle block's P2G writes: its 6³ buffer, from its cell groups (already built),
/// with the thread's scratch.
struct BlockOut<'a> {
    local: &'a mut [[f32; 4]; LOCAL3],
    groups: &'a CellGroups,
    scratch: &'a mut Scratch,
}

/// The block's corner and the grid spacing, as the lane kernels take them.
#[inline(always)]
fn geometry(cfg: &SimConfig, pkey: u64) -> Geometry {
    let bc = unkey(pkey);
    Geometry { origin: cfg.domain_min, dx: cfg.dx, inv_dx: 1.0 / cfg.dx, lo: bc.map(|c| c * BLOCK) }
}

/// One particle block's P2G: constitutive update (F and plastic state written back), then the
/// scatter into the block's private buffer, a cell's particles at a time.
#[inline(always)]
fn p2g_block(view: &mut View, out: BlockOut, pkey: u64, cfg: &SimConfig, dt: f32) -> BlockHealth {
    let BlockOut { local, groups, scratch } = out;
    let geo = geometry(cfg, pkey);
    let stress_scale = -dt * 4.0 * geo.inv_dx * geo.inv_dx;
    let n = view.x.len();
    let mut health = BlockHealth::default();
    scratch.staged.clear();
    scratch.staged.resize(n, Staged::default());
    let mut out = ChunkOut { health: &mut health, staged: &mut scratch.staged, stress_scale };
    for start in (0..n).step_by(LANES) {
        let len = LANES.min(n - start);
        let models = view.material[start..start + len].iter().map(|&m| cfg.materials[m as usize].model);
        if models.into_iter().all(|m| matches!(m, ModelKind::FixedCorotated | ModelKind::Rigid)) {
            fixed_corotated_in_lanes(view, start, len, cfg, dt, &mut out);
        } else {
            constitutive_in_lanes(view, start, len, cfg, dt, &mut out);
        }
    }
    scratch.lanes.clear();
    let (lanes, staged, x) = (&mut scratch.lanes, &scratch.staged, &*view.x);
    groups.for_each_group(|g| match g {
        Group::One(st, group) => lanes.scatter(staged, x, group, &geo, &st),
        Group::Mixed(st, group) => lanes.scatter(staged, x, group, &geo, &st),
    });
    scratch.lanes.sum_into(local);
    health
}

/// One particle block's G2P, a lane group at a time: velocity and C from the block's nodes,
/// advection, and the block's speed and energy sums.
#[inline(always)]
fn g2p_block(
    view: &mut View,
    vel: &[[f32; 4]; LOCAL3],
    groups: &CellGroups,
    pkey: u64,
    cfg: &SimConfig,
    dt: f32,
) -> G2pSums {
    let geo = geometry(cfg, pkey);
    let mut sums = G2pSums::default();
    groups.for_each_group(|g| match g {
        Group::One(st, group) => g2p_group(view, vel, group, &geo, &st, cfg, dt, &mut sums),
        Group::Mixed(st, group) => g2p_group(view, vel, group, &geo, &st, cfg, dt, &mut sums),
    });
    sums
}

/// One group's G2P: velocity and C from its lanes' nodes, advection, and its sums.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn g2p_group(
    view: &mut View,
    vel: &[[f32; 4]; LOCAL3],
    group: &[u32],
    geo: &Geometry,
    st: &impl Stencil,
    cfg: &SimConfig,
    dt: f32,
    sums: &mut G2pSums,
) {
    let x = cell_lanes::positions(view.x, group);
    let (v, c) = cell_lanes::gather(vel, &x, geo, st);
    let dt = Lanes::splat(dt);
    let xn = [x[0] + dt * v[0], x[1] + dt * v[1], x[2] + dt * v[2]];
    for (l, &i) in group.iter().enumerate() {
        let i = i as usize;
        view.v[i] = [v[0].0[l], v[1].0[l], v[2].0[l]];
        view.x[i] = [xn[0].0[l], xn[1].0[l], xn[2].0[l]];
        let ci = &mut view.c[i];
        for e in 0..9 {
            ci[e] = c[e].0[l];
        }
    }
    add_group_sums(sums, &v, &xn, group, view.mass, cfg);
}

/// Adds a group's largest speed (∞ if one is NaN) and kinetic and potential energy (f64, lane
/// by lane, then summed over the lanes in order) to `sums`.
#[inline(always)]
fn add_group_sums(sums: &mut G2pSums, v: &[Lanes; 3], xn: &[Lanes; 3], group: &[u32], mass: &[f32], cfg: &SimConfig) {
    let speed2 = v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let mut m = [0.0f64; GROUP];
    for (l, &i) in group.iter().enumerate() {
        m[l] = mass[i as usize] as f64;
        let s = speed2.0[l].sqrt();
        sums.vmax = if s.is_nan() { f32::INFINITY } else { sums.vmax.max(s) };
    }
    let g = cfg.gravity.map(|c| c as f64);
    let o = cfg.domain_min;
    let (mut kinetic, mut potential) = ([0.0f64; GROUP], [0.0f64; GROUP]);
    // Padding lanes have m = 0 and add exact zeros.
    for l in 0..GROUP {
        let vv = [v[0].0[l] as f64, v[1].0[l] as f64, v[2].0[l] as f64];
        kinetic[l] = 0.5 * m[l] * (vv[0] * vv[0] + vv[1] * vv[1] + vv[2] * vv[2]);
        let h = [(xn[0].0[l] - o[0]) as f64, (xn[1].0[l] - o[1]) as f64, (xn[2].0[l] - o[2]) as f64];
        potential[l] = m[l] * (g[0] * h[0] + g[1] * h[1] + g[2] * h[2]);
    }
    for l in 0..GROUP {
        sums.kinetic += kinetic[l];
        sums.potential -= potential[l];
    }
}

#[cfg(test)]
mod tests {
    use rand::{Rng, SeedableRng};

    use super::*;

    #[test]
    fn floor_lanes_is_floor_within_its_range() {
        let mut vals: Vec<f32> = vec![0.0, -0.0, 0.5, -0.5, 1.0, -1.0, 2.5, -2.5, 1e-30, -1e-30, 8388607.5, -8388607.5];
        vals.extend([16777217.0, -16777217.0, 1e9, -1e9, 999_999_940.0]);
        vals.extend((0..20000).map(|i| (i as f32 - 10000.0) * 0.013_7));
        for chunk in vals.chunks(8) {
            let mut v = [0.0; 8];
            v[..chunk.len()].copy_from_slice(chunk);
            let got = floor_lanes(v);
            for l in 0..8 {
                assert_eq!(got[l], v[l].floor() as i32, "{}", v[l]);
            }
        }
        assert_eq!(
            floor_lanes([f32::NAN, f32::INFINITY, f32::NEG_INFINITY, 3e9, -3e9, 0.0, 0.0, 0.0])[..5],
            [-1_000_000_000, 1_000_000_000, -1_000_000_000, 1_000_000_000, -1_000_000_000]
        );
    }

    #[test]
    fn block_keys_are_the_base_nodes_blocks_and_cells() {
        let (cfg, _) = crate::sim::bench::jelly_cube(8, 0).expect("scene");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(11);
        let n = 10_007;
        let x: Vec<[f32; 3]> = (0..n).map(|_| std::array::from_fn(|_| rng.random_range(0.0f32..2.0))).collect();
        let active: Vec<u8> = (0..n).map(|i| (i % 13 != 0) as u8).collect();
        let (mut keys, mut cells) = (vec![0; n], vec![0; n]);
        block_keys(&x, &active, &cfg, &mut keys, &mut cells);
        for i in 0..n {
            let b = super::super::transfer::base_node(&x[i], &cfg.domain_min, 1.0 / cfg.dx);
            let want = if active[i] == 0 { u64::MAX } else { key(b.map(|c| c.div_euclid(BLOCK))) };
            assert_eq!(keys[i], want, "key of particle {i}");
            let c = b.map(|c| c.rem_euclid(BLOCK) as u8);
            assert_eq!(cells[i], (c[0] * 4 + c[1]) * 4 + c[2], "cell of particle {i}");
        }
    }

    #[test]
    fn lane_constitutive_step_is_bit_identical_to_one_by_one() {
        let (mut cfg, _) = crate::sim::bench::jelly_cube(8, 0).expect("scene");
        for model in [ModelKind::NeoHookean, ModelKind::DruckerPrager, ModelKind::Nacc, ModelKind::Fluid] {
            cfg.materials.push(crate::sim::bench::material(model).expect("material").params);
        }
        let mut rng = rand_pcg::Pcg64::seed_from_u64(13);
        let n = 6 * LANES + 5;
        let mut r = |lo: f32, hi: f32| rng.random_range(lo..hi);
        let x: Vec<[f32; 3]> = (0..n).map(|_| [r(0.5, 0.6), r(0.5, 0.6), r(0.5, 0.6)]).collect();
        let v: Vec<[f32; 3]> = (0..n).map(|_| [r(-1.0, 1.0), r(-1.0, 1.0), r(-1.0, 1.0)]).collect();
        let f: Vec<[f32; 9]> = (0..n).map(|_| std::array::from_fn(|e| IDENTITY[e] + r(-0.3, 0.3))).collect();
        let c: Vec<[f32; 9]> = (0..n).map(|_| std::array::from_fn(|_| r(-30.0, 30.0))).collect();
        let mass: Vec<f32> = (0..n).map(|_| r(1e-4, 1e-3)).collect();
        let volume0: Vec<f32> = (0..n).map(|_| r(1e-7, 1e-6)).collect();
        let plastic0: Vec<f32> = (0..n).map(|_| r(-0.6, 0.1)).collect();
        // The first two groups jelly only (the fixed-corotated lanes), then every material mixed.
        let material: Vec<u32> = (0..n).map(|i| if i < 2 * LANES { 0 } else { (i * 7 % 5) as u32 }).collect();
        let cells = vec![0u8; n];
        let run = |lanes: bool| {
            let (mut x, mut v, mut f, mut c, mut plastic) =
                (x.clone(), v.clone(), f.clone(), c.clone(), plastic0.clone());
            let mut view = View {
                x: &mut x,
                v: &mut v,
                f: &mut f,
                c: &mut c,
                plastic: &mut plastic,
                mass: &mass,
                volume0: &volume0,
                material: &material,
                cells: &cells,
            };
            let mut health = BlockHealth::default();
            let mut staged = vec![Staged::default(); n];
            let mut out = ChunkOut { health: &mut health, staged: &mut staged, stress_scale: -1e-4 * 4.0 * 2500.0 };
            for start in (0..n).step_by(LANES) {
                let len = LANES.min(n - start);
                if !lanes {
                    constitutive_one_by_one(&mut view, start, len, &cfg, 1e-4, &mut out);
                } else if start < 2 * LANES {
                    fixed_corotated_in_lanes(&mut view, start, len, &cfg, 1e-4, &mut out);
                } else {
                    constitutive_in_lanes(&mut view, start, len, &cfg, 1e-4, &mut out);
                }
            }
            let bits = |a: &[f32]| a.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let staged_bits: Vec<Vec<u32>> =
                staged.iter().map(|s| bits(&[[s.m].as_slice(), &s.mv, &s.affine].concat())).collect();
            let f_bits = f.iter().map(|m| bits(m)).collect::<Vec<_>>();
            (f_bits, bits(&plastic), staged_bits, health.elastic.to_bits(), health.bad)
        };
        let (lanes, one_by_one) = (run(true), run(false));
        assert!(lanes.1.iter().zip(&plastic0).any(|(&p, q)| p != q.to_bits()), "some particles yield");
        assert_eq!(lanes, one_by_one);
    }
}
