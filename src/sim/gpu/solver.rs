//! `GpuSolver`: the CD-MPM substep on the GPU, behind the same `Backend` trait as the CPU solver.
//!
//! Substeps are batched into few submissions: the dt sequence of a batch is planned on the host
//! exactly as the CPU backend chooses it (fixed substep, or the elastic CFL bound while the
//! particles stay slower than the speed at which the velocity bound would take over), and a batch
//! whose particles got faster than that is redone one substep at a time with a readback after
//! each. The grid is sparse: only blocks that particles touch get slots, and a batch that ran out
//! of slots is redone with a larger grid. The state at each frame's start is kept on the host,
//! which makes redoing, checkpoints and frame output cheap to write.

use std::time::Instant;

use crate::sim::checkpoint::{CheckpointReader, CheckpointWriter};
use crate::sim::error::SimError;
use crate::sim::frames::{FrameState, ParticleSetup};
pub use crate::sim::host::{Energies, ENERGY_GROWTH_TOLERANCE, J_MAX, J_MIN};
use crate::sim::host::{EnergyGuard, FrameCount, ParticleView};
use crate::sim::params::{validate_setup, SimConfig};
use crate::sim::state::IDENTITY;
use crate::sim::Backend;

use super::buffers::{grid_buffers, storage, too_big, BufferSizes, Buffers};
use super::context::GpuContext;
use super::kernels::{groups, groups_for_threads, BindGroups, Kernels};
use super::layout::{
    deforming_fields, fixed_point_scales, pack_collider, pack_mesh_fields, GpuCollider, GpuMaterial, GpuParams,
    GridDims, MeshFields, MeshOffsets, BLOCK, INACTIVE, MAX_BATCH, MAX_COLLIDERS, STAT_ACTIVE_BLOCKS, STAT_BAD,
    STAT_BAD_MATERIAL, STAT_BATCH_MAX_SPEED, STAT_ENERGY_SUBSTEP, STAT_ENERGY_TOTAL, STAT_FIRST_BAD_SUBSTEP,
    STAT_MAX_ACTIVE, STAT_MAX_SPEED, STAT_NONFINITE, STAT_OVERFLOW, STAT_WORDS,
};
use super::shaders::AtomicsMode;

/// Particle state as the kernels store it, in setup order.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct HostState {
    /// position, initial volume
    pub pos: Vec<[f32; 4]>,
    /// velocity, mass
    pub vel: Vec<[f32; 4]>,
    /// material index, `INACTIVE` bit once the particle left the domain
    pub material: Vec<u32>,
    /// elastic deformation gradient F, row-major
    pub defgrad: Vec<[f32; 9]>,
    /// APIC affine velocity C, row-major
    pub affine: Vec<[f32; 9]>,
    /// NACC α / Drucker–Prager volume correction; empty when no material has plastic state
    pub plastic: Vec<f32>,
    /// The total deformation gradient; empty unless `SimConfig::track_total_deformation`
    pub f_total: Vec<[f32; 9]>,
}

/// Wall time one batch of substeps aims at while progress is observed (s).
const OBSERVED_BATCH_S: f64 = 0.25;

/// What a batch reported back.
#[derive(Debug, Clone, Copy, Default)]
struct BatchStats {
    active_blocks: u32,
    most_blocks: u32,
    overflow: bool,
    max_speed: f32,
    batch_max_speed: f32,
    nonfinite: u32,
    bad: u32,
    bad_material: u32,
    first_bad_substep: u32,
    /// The first substep (in the batch) whose total energy passed the guard's limit, and that total.
    energy_over: Option<(u32, f32)>,
}

pub struct GpuSolver {
    ctx: GpuContext,
    config: SimConfig,
    mode: AtomicsMode,
    dims: GridDims,
    n: usize,
    kernels: Kernels,
    bufs: Buffers,
    groups: BindGroups,
    /// grid block slots allocated
    capacity: u32,
    params_stride: u64,
    scales: [f32; 4],
    host: HostState,
    has_plastic: bool,
    frame: u32,
    time: f64,
    substeps: u64,
    max_speed: f32,
    active_blocks: u32,
    used: Vec<bool>,
    guard: EnergyGuard,
    /// Energy of the frozen (inactive) particles, which the kernels' sums leave out (J).
    frozen_energy: f64,
    /// Told after every batch of substeps (progress within a frame).
    observer: Option<crate::sim::SubstepObserver>,
    /// Most substeps in the next batch ([`GpuSolver::tune_batch`]).
    batch_limit: usize,
    /// Rigid bodies projected after every G2P (`shaders/rigid.wgsl`).
    rigid_bodies: u32,
    /// The pinned particles (`shaders/pins.wgsl` runs after contact when there are any).
    pins: crate::sim::pins::PinSet,
    /// Set by a signal handler: stop at the next batch boundary.
    cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// Where each collider's mesh field starts in the mesh buffers (rigid fields; zeros for
    /// deforming ones, whose fields follow the rigid ones, packed per batch).
    mesh_offsets: Vec<MeshOffsets>,
    /// The rigid mesh fields, kept to refill the mesh buffers when they grow.
    mesh_rigid: MeshFields,
    /// Whether a mesh collider deforms (its field is rebuilt for every substep's time).
    deforming: bool,
}

/// Most substeps in a batch while a mesh deforms: each substep's field is packed and uploaded.
const DEFORMING_BATCH: usize = 8;

/// The rigid bodies in the kernels' layout (`sim::cpu::rigid::RigidBodies::flat`).
struct RigidLayout {
    of: Vec<u32>,
    members: Vec<u32>,
    offsets: Vec<u32>,
}

impl RigidLayout {
    fn of(config: &SimConfig, setup: &ParticleSetup) -> RigidLayout {
        let bodies = crate::sim::cpu::rigid::RigidBodies::from_setup(
            config,
            &setup.positions,
            &setup.material_ids,
            1.5 * config.dx,
        );
        let (of, members, offsets) = bodies.flat();
        RigidLayout { of, members, offsets }
    }

    /// Writes the layout into its buffers; returns the number of bodies.
    fn upload(&self, ctx: &GpuContext, bufs: &Buffers) -> u32 {
        let bodies = self.offsets.len() as u32 - 1;
        if bodies > 0 {
            ctx.queue.write_buffer(&bufs.rigid_body, 0, bytemuck::cast_slice(&self.of));
            ctx.queue.write_buffer(&bufs.rigid_members, 0, bytemuck::cast_slice(&self.members));
            ctx.queue.write_buffer(&bufs.rigid_offsets, 0, bytemuck::cast_slice(&self.offsets));
        }
        bodies
    }
}

impl GpuSolver {
    pub fn new(config: SimConfig, setup: ParticleSetup) -> Result<GpuSolver, SimError> {
        let ctx = GpuContext::new()?;
        GpuSolver::with_context(ctx, config, setup)
    }

    /// As [`GpuSolver::new`] on an already opened device.
    pub fn with_context(ctx: GpuContext, config: SimConfig, setup: ParticleSetup) -> Result<GpuSolver, SimError> {
        GpuSolver::with_atomics(ctx, config, setup, None)
    }

    /// As [`GpuSolver::with_context`], forcing an accumulator variant (tests run the
    /// compare-exchange path on adapters that have float atomics). `None`: the scene's choice.
    pub fn with_atomics(
        ctx: GpuContext,
        config: SimConfig,
        setup: ParticleSetup,
        atomics: Option<AtomicsMode>,
    ) -> Result<GpuSolver, SimError> {
        check_setup(&ctx, &config, &setup, atomics)?;
        let dims = GridDims::new(&config)?;
        let mode = atomics.unwrap_or_else(|| ctx.atomics_mode(config.deterministic));
        let n = setup.len();
        let rigid = RigidLayout::of(&config, &setup);
        let mut used = vec![false; config.materials.len()];
        for &m in &setup.material_ids {
            used[m as usize] = true;
        }
        let has_plastic = setup.material_ids.iter().any(|&m| config.materials[m as usize].model.has_plastic_state());
        let mut host = host_state(&config, &setup, has_plastic);
        deactivate_escaped(&config, &mut host);
        let min_mass = host.vel.iter().map(|v| v[3]).fold(f32::INFINITY, f32::min);
        let scales = if mode == AtomicsMode::FixedPoint { fixed_point_scales(min_mass) } else { [1.0; 4] };
        let align = ctx.limits.min_uniform_buffer_offset_alignment as u64;
        let params_size = std::mem::size_of::<GpuParams>() as u64;
        let params_stride = params_size.div_ceil(align) * align;
        let kernels = Kernels::new(&ctx, mode, params_size).map_err(|e| {
            SimError::BackendUnavailable(format!("gpu backend: shader rejected on `{}`: {e}", ctx.info.name))
        })?;
        let max_binding = ctx.limits.max_storage_buffer_binding_size;
        let name = ctx.info.name.clone();
        let check = |what: &str, bytes: u64| {
            if bytes > max_binding {
                Err(too_big(what, bytes, max_binding, &name))
            } else {
                Ok(())
            }
        };
        check("particle F", n as u64 * 36)?;
        let total_blocks = dims.total_blocks();
        check("the block table", total_blocks * 4)?;
        let materials: Vec<GpuMaterial> = config.materials.iter().map(GpuMaterial::from_params).collect();
        let capacity = initial_capacity(&config, &dims, &host);
        let (mesh_rigid, mesh_offsets) = pack_mesh_fields(&config)?;
        check("the mesh colliders' fields", mesh_rigid.phi.len() as u64 * 4)?;
        let deforming = config
            .colliders
            .iter()
            .any(|c| matches!(&c.shape, crate::sim::params::ColliderShape::Mesh(m) if m.is_deforming()));
        let sizes = BufferSizes {
            particles: n as u64,
            materials: materials.len() as u64,
            total_blocks,
            has_plastic,
            total_deformation: config.track_total_deformation,
            rigid_bodies: rigid.offsets.len() as u64 - 1,
            rigid_members: rigid.members.len() as u64,
            mesh_table: mesh_rigid.table.len() as u64,
            mesh_phi: mesh_rigid.phi.len() as u64,
        };
        let bufs = Buffers::new(&ctx, mode, params_stride, &sizes, capacity, max_binding)?;
        ctx.queue.write_buffer(&bufs.materials, 0, bytemuck::cast_slice(&materials));
        let rigid_bodies = rigid.upload(&ctx, &bufs);
        if !mesh_rigid.phi.is_empty() {
            ctx.queue.write_buffer(&bufs.mesh_table, 0, bytemuck::cast_slice(&mesh_rigid.table));
            ctx.queue.write_buffer(&bufs.mesh_phi, 0, bytemuck::cast_slice(&mesh_rigid.phi));
        }
        let groups = kernels.bind(&ctx, &bufs, params_size);
        let guard = EnergyGuard::new(&config, 0.0);
        let max_speed = host.vel.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f32::max);
        let mut s = GpuSolver {
            ctx,
            config,
            mode,
            dims,
            n,
            kernels,
            bufs,
            groups,
            capacity,
            params_stride,
            scales,
            host,
            has_plastic,
            frame: 0,
            time: 0.0,
            substeps: 0,
            max_speed,
            active_blocks: 0,
            used,
            guard,
            frozen_energy: 0.0,
            observer: None,
            batch_limit: MAX_BATCH,
            rigid_bodies,
            pins: Default::default(),
            cancel: None,
            mesh_offsets,
            mesh_rigid,
            deforming,
        };
        s.upload();
        s.guard.energy0 = s.energies().total();
        Ok(s)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    pub fn atomics_mode(&self) -> AtomicsMode {
        self.mode
    }
    pub fn adapter_name(&self) -> String {
        self.ctx.adapter_name()
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn substeps(&self) -> u64 {
        self.substeps
    }
    /// The particle state at the end of the last frame (setup order).
    pub fn state(&self) -> &HostState {
        &self.host
    }
    /// Grid block slots allocated now.
    pub fn capacity_blocks(&self) -> u32 {
        self.capacity
    }

    /// GPU memory in bytes: particle arrays, grid (allocated slots) and the rest.
    pub fn gpu_bytes(&self) -> (u64, u64, u64) {
        let b = &self.bufs;
        let particles = b.pos.size()
            + b.vel.size()
            + b.material.size()
            + b.defgrad.size()
            + b.affine.size()
            + b.plastic.size()
            + b.elastic_energy.size();
        let grid = b.grid_acc.size() + b.grid_v.size() + b.block_list.size() + b.block_table.size();
        let other = b.params.size()
            + b.materials.size()
            + b.stats.size()
            + b.rotation.size()
            + b.total_defgrad.size()
            + b.energy_partials.size();
        (particles, grid, other)
    }

    fn upload(&mut self) {
        let q = &self.ctx.queue;
        let host = &self.host;
        q.write_buffer(&self.bufs.pos, 0, bytemuck::cast_slice(&host.pos));
        q.write_buffer(&self.bufs.vel, 0, bytemuck::cast_slice(&host.vel));
        q.write_buffer(&self.bufs.material, 0, bytemuck::cast_slice(&host.material));
        q.write_buffer(&self.bufs.defgrad, 0, bytemuck::cast_slice(&host.defgrad));
        q.write_buffer(&self.bufs.affine, 0, bytemuck::cast_slice(&host.affine));
        if self.has_plastic {
            q.write_buffer(&self.bufs.plastic, 0, bytemuck::cast_slice(&host.plastic));
        }
        if !host.f_total.is_empty() {
            q.write_buffer(&self.bufs.total_defgrad, 0, bytemuck::cast_slice(&host.f_total));
        }
    }

    fn download(&mut self) -> Result<(), SimError> {
        let n = self.n as u64;
        if n == 0 {
            return Ok(());
        }
        let ctx = &self.ctx;
        self.host.pos = bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.pos, n * 16)?[..(n * 16) as usize]);
        self.host.vel = bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.vel, n * 16)?[..(n * 16) as usize]);
        self.host.material =
            bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.material, n * 4)?[..(n * 4) as usize]);
        self.host.defgrad =
            bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.defgrad, n * 36)?[..(n * 36) as usize]);
        self.host.affine =
            bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.affine, n * 36)?[..(n * 36) as usize]);
        if self.has_plastic {
            self.host.plastic =
                bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.plastic, n * 4)?[..(n * 4) as usize]);
        }
        if self.config.track_total_deformation {
            self.host.f_total =
                bytemuck::pod_collect_to_vec(&ctx.read_buffer(&self.bufs.total_defgrad, n * 36)?[..(n * 36) as usize]);
        }
        Ok(())
    }

    fn rotations(&self) -> Result<Vec<[f32; 4]>, SimError> {
        let n = self.n as u64;
        if n == 0 {
            return Ok(Vec::new());
        }
        let params = self.params_for(0.0, 0, self.time, &self.mesh_offsets);
        self.ctx.queue.write_buffer(&self.bufs.params, 0, bytemuck::bytes_of(&params));
        let mut enc = self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("frame") });
        {
            let mut pass =
                enc.begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("frame"), timestamp_writes: None });
            self.kernels.frame.kernel.dispatch(&mut pass, &self.groups.polar_quaternions, 0, groups_for_threads(n));
        }
        self.ctx.queue.submit([enc.finish()]);
        Ok(bytemuck::pod_collect_to_vec(&self.ctx.read_buffer(&self.bufs.rotation, n * 16)?[..(n * 16) as usize]))
    }

    /// The kernels' parameters for a substep ending at `t_end`, with the colliders' mesh fields
    /// at `mesh`.
    fn params_for(&self, dt: f64, substep_in_frame: u32, t_end: f64, mesh: &[MeshOffsets]) -> GpuParams {
        let c = &self.config;
        let mut colliders = [<GpuCollider as bytemuck::Zeroable>::zeroed(); MAX_COLLIDERS];
        for ((slot, col), mesh) in colliders.iter_mut().zip(&c.colliders).zip(mesh) {
            *slot = pack_collider(col, t_end, *mesh);
        }
        GpuParams {
            origin: [c.domain_min[0], c.domain_min[1], c.domain_min[2], c.dx],
            nodes: [self.dims.nodes[0], self.dims.nodes[1], self.dims.nodes[2], self.n as u32],
            blocks: [self.dims.blocks[0], self.dims.blocks[1], self.dims.blocks[2], self.capacity],
            gravity_dt: [c.gravity[0], c.gravity[1], c.gravity[2], dt as f32],
            scales: self.scales,
            counts: [c.colliders.len() as u32, c.track_total_deformation as u32, substep_in_frame, self.rigid_bodies],
            // w: the substep's end time, where pins.wgsl evaluates the pin tracks.
            domain_max: [c.domain_max[0], c.domain_max[1], c.domain_max[2], t_end as f32],
            energy: [self.energy_limit(), 0.0, 0.0, 0.0],
            colliders,
        }
    }

    /// Submits the substeps `(dt, index in frame)` starting at `self.time`, then reads the stats.
    fn run_batch(&mut self, steps: &[(f64, u32)]) -> Result<BatchStats, SimError> {
        self.encode_batch(steps)?;
        let raw = self.ctx.read_buffer(&self.bufs.stats, (STAT_WORDS * 4) as u64)?;
        let w: Vec<u32> = bytemuck::pod_collect_to_vec(&raw[..STAT_WORDS * 4]);
        Ok(BatchStats {
            active_blocks: w[STAT_ACTIVE_BLOCKS],
            most_blocks: w[STAT_MAX_ACTIVE].max(w[STAT_ACTIVE_BLOCKS]),
            overflow: w[STAT_OVERFLOW] != 0,
            max_speed: f32::from_bits(w[STAT_MAX_SPEED]),
            batch_max_speed: f32::from_bits(w[STAT_BATCH_MAX_SPEED]),
            nonfinite: w[STAT_NONFINITE],
            bad: w[STAT_BAD],
            bad_material: !w[STAT_BAD_MATERIAL],
            first_bad_substep: !w[STAT_FIRST_BAD_SUBSTEP],
            energy_over: (w[STAT_ENERGY_SUBSTEP] > 0)
                .then(|| (w[STAT_ENERGY_SUBSTEP] - 1, f32::from_bits(w[STAT_ENERGY_TOTAL]))),
        })
    }

    /// Writes the batch's parameters (and deforming meshes' fields), resets the stats and
    /// submits the kernels (no wait).
    fn encode_batch(&mut self, steps: &[(f64, u32)]) -> Result<(), SimError> {
        let mut all = Vec::with_capacity(steps.len() * self.params_stride as usize);
        let times: Vec<f64> = steps
            .iter()
            .scan(self.time, |t, &(dt, _)| {
                *t += dt;
                Some(*t)
            })
            .collect();
        let meshes = match self.deforming {
            true => self.upload_deforming(&times)?,
            false => vec![self.mesh_offsets.clone(); steps.len()],
        };
        for ((&(dt, index), &t), mesh) in steps.iter().zip(&times).zip(&meshes) {
            let p = self.params_for(dt, index, t, mesh);
            let mut bytes = bytemuck::bytes_of(&p).to_vec();
            bytes.resize(self.params_stride as usize, 0);
            all.extend_from_slice(&bytes);
        }
        let q = &self.ctx.queue;
        q.write_buffer(&self.bufs.params, 0, &all);
        q.write_buffer(&self.bufs.stats, 0, &[0u8; STAT_WORDS * 4]);
        let mut enc =
            self.ctx.device.create_command_encoder(&wgpu::CommandEncoderDescriptor { label: Some("substeps") });
        let n = self.n as u64;
        let (px, py) = groups_for_threads(n);
        let (tx, ty) = groups_for_threads(self.dims.total_blocks());
        let (bx, by) = groups(self.capacity as u64);
        let contact = self.config.colliders.iter().any(crate::sim::colliders::acts_on_particles);
        let guarded = !self.guard.can_grow;
        {
            let mut pass = enc
                .begin_compute_pass(&wgpu::ComputePassDescriptor { label: Some("substeps"), timestamp_writes: None });
            for (i, _) in steps.iter().enumerate() {
                let offset = (i as u64 * self.params_stride) as u32;
                let (k, g) = (&self.kernels, &self.groups);
                k.blocks.clear_blocks.dispatch(&mut pass, &g.clear_blocks, offset, (tx, ty));
                if n == 0 {
                    continue;
                }
                k.blocks.mark_blocks.dispatch(&mut pass, &g.mark_blocks, offset, (px, py));
                k.blocks.compact_blocks.dispatch(&mut pass, &g.compact_blocks, offset, (tx, ty));
                k.blocks.clear_grid.dispatch(&mut pass, &g.clear_grid, offset, (bx, by));
                if self.config.track_total_deformation {
                    k.total_deformation.kernel.dispatch(&mut pass, &g.total_deformation, offset, (px, py));
                }
                k.p2g.kernel.dispatch(&mut pass, &g.p2g, offset, (px, py));
                k.grid_update.kernel.dispatch(&mut pass, &g.grid_update, offset, (bx, by));
                k.g2p.kernel.dispatch(&mut pass, &g.g2p, offset, (px, py));
                if self.rigid_bodies > 0 {
                    k.rigid.sums.dispatch(&mut pass, &g.rigid_sums, offset, groups(self.rigid_bodies as u64));
                    k.rigid.apply.dispatch(&mut pass, &g.rigid_apply, offset, (px, py));
                }
                if contact {
                    k.g2p.contact.dispatch(&mut pass, &g.contact, offset, (px, py));
                }
                if !self.pins.is_empty() {
                    k.pins.kernel.dispatch(&mut pass, &g.pin_apply, offset, (px, py));
                }
                if guarded {
                    k.energy.sums.dispatch(&mut pass, &g.energy_sums, offset, (px, py));
                    k.energy.check.dispatch(&mut pass, &g.energy_check, offset, (1, 1));
                }
            }
        }
        self.ctx.queue.submit([enc.finish()]);
        Ok(())
    }

    /// Builds the deforming meshes' fields for each time of `times` (the substeps' end times,
    /// as the CPU backend does), writes them after the rigid fields (growing the mesh buffers
    /// and rebinding when they do not fit) and returns each substep's collider offsets.
    fn upload_deforming(&mut self, times: &[f64]) -> Result<Vec<Vec<MeshOffsets>>, SimError> {
        let base = (self.mesh_rigid.table.len(), self.mesh_rigid.phi.len());
        let (dynamic, per_step) = deforming_fields(&self.config, times, &self.mesh_offsets, base)?;
        let need = ((base.0 + dynamic.table.len()) as u64 * 4, (base.1 + dynamic.phi.len()) as u64 * 4);
        let ctx = &self.ctx;
        if need.0 > self.bufs.mesh_table.size() || need.1 > self.bufs.mesh_phi.size() {
            let max = ctx.limits.max_storage_buffer_binding_size;
            if need.0.max(need.1) > max {
                return Err(too_big("the deforming mesh colliders' fields", need.0.max(need.1), max, &ctx.info.name));
            }
            let room = |n: u64| (n + n / 2).min(max);
            self.bufs.mesh_table = storage(ctx, "mesh_table", room(need.0), wgpu::BufferUsages::empty());
            self.bufs.mesh_phi = storage(ctx, "mesh_phi", room(need.1), wgpu::BufferUsages::empty());
            if !self.mesh_rigid.phi.is_empty() {
                ctx.queue.write_buffer(&self.bufs.mesh_table, 0, bytemuck::cast_slice(&self.mesh_rigid.table));
                ctx.queue.write_buffer(&self.bufs.mesh_phi, 0, bytemuck::cast_slice(&self.mesh_rigid.phi));
            }
            self.groups = self.kernels.bind(ctx, &self.bufs, std::mem::size_of::<GpuParams>() as u64);
        }
        if !dynamic.phi.is_empty() {
            ctx.queue.write_buffer(&self.bufs.mesh_table, base.0 as u64 * 4, bytemuck::cast_slice(&dynamic.table));
            ctx.queue.write_buffer(&self.bufs.mesh_phi, base.1 as u64 * 4, bytemuck::cast_slice(&dynamic.phi));
        }
        Ok(per_step)
    }

    /// Most substeps one batch may hold.
    fn max_batch(&self) -> usize {
        if self.deforming {
            DEFORMING_BATCH
        } else {
            MAX_BATCH
        }
    }

    /// Reallocates the grid for `blocks` slots (and rebuilds the bind group).
    fn grow(&mut self, blocks: u32) -> Result<(), SimError> {
        let total = self.dims.total_blocks().min(u32::MAX as u64) as u32;
        let capacity = blocks.max(self.capacity).min(total).max(1);
        let max_binding = self.ctx.limits.max_storage_buffer_binding_size;
        let (acc, v, list) = grid_buffers(&self.ctx, self.mode, capacity, max_binding)?;
        self.bufs.grid_acc = acc;
        self.bufs.grid_v = v;
        self.bufs.block_list = list;
        self.capacity = capacity;
        self.groups = self.kernels.bind(&self.ctx, &self.bufs, std::mem::size_of::<GpuParams>() as u64);
        Ok(())
    }

    fn next_substep(&self, max_speed: f32) -> f64 {
        match self.config.fixed_substep {
            Some(dt) => dt as f64,
            None => self.config.auto_substep_in_frame(&self.used, max_speed as f64, self.frame),
        }
    }

    fn unstable(&self, s: &BatchStats, dt: f64) -> SimError {
        let m = (s.bad_material as usize).min(self.config.materials.len().saturating_sub(1));
        let mat = &self.config.materials[m];
        if s.bad > 0 {
            return SimError::Unstable {
                frame: self.frame,
                substep: s.first_bad_substep,
                material: mat.name.clone(),
                particles: s.bad as usize,
                cause: format!(
                    "NaN/Inf in F or the stress, or det F outside [{J_MIN:e}, {J_MAX:e}]; likely cause: substep \
                     {dt:.3e} s too large for E = {:.3e} Pa (wave speed {:.3e} m/s, dx {}), a collider moving faster \
                     than a cell per substep, or too few particles per cell for this compression",
                    mat.youngs,
                    mat.wave_speed(),
                    self.config.dx
                ),
            };
        }
        SimError::Unstable {
            frame: self.frame,
            substep: 0,
            material: mat.name.clone(),
            particles: s.nonfinite as usize,
            cause: "non-finite velocity after the grid transfer; likely cause: substep too large for the material's \
                    stiffness or an exploding collider speed"
                .into(),
        }
    }

    /// Runs one frame from the state on the device; `Ok(None)` when it must be redone (the grid
    /// overflowed, or particles outran the planned substep), with `per_substep` then set.
    fn try_frame(&mut self, per_substep: &mut bool) -> Result<Option<(u32, f64)>, SimError> {
        let frame_end = (self.frame as f64 + 1.0) * self.config.frame_duration();
        let mut count = 0u32;
        let mut dt_last = 0.0;
        let mut max_speed = self.max_speed;
        while self.time < frame_end {
            // Plan a batch with the CPU's rule; in auto mode it stays valid while no particle
            // is faster than the speed at which the velocity CFL would shorten the step.
            let full = self.next_substep(max_speed);
            let mut steps = Vec::new();
            let mut t = self.time;
            let mut finished = false;
            let batch = if *per_substep { 1 } else { self.batch_limit.min(self.max_batch()) };
            while steps.len() < batch && t < frame_end {
                let remaining = frame_end - t;
                let mut dt = full.min(remaining);
                if remaining > full && remaining < 1.5 * full {
                    dt = 0.5 * remaining;
                }
                steps.push((dt, count + steps.len() as u32));
                t += dt;
                if remaining - dt <= frame_end * 1e-12 {
                    t = frame_end;
                    finished = true;
                }
            }
            if self.cancel.as_ref().is_some_and(|c| c.load(std::sync::atomic::Ordering::SeqCst)) {
                return Err(SimError::Cancelled { frames: self.frame });
            }
            let started = Instant::now();
            let stats = self.run_batch(&steps)?;
            self.tune_batch(steps.len(), started.elapsed().as_secs_f64());
            if stats.overflow {
                let want = (stats.most_blocks as f64 * 1.5) as u32 + 8;
                self.grow(want)?;
                return Ok(None);
            }
            if stats.bad > 0 || stats.nonfinite > 0 {
                return Err(self.unstable(&stats, full));
            }
            if let Some((i, total)) = stats.energy_over {
                // the kernels' f32 sums flagged it; the host's check words the error (and lets a
                // total within f32 rounding of the limit pass)
                self.check_energy(total as f64 + self.frozen_energy, count + i)?;
            }
            if self.config.fixed_substep.is_none() && steps.len() > 1 {
                // every substep but the first used `full`, chosen from the speed after the one before
                let limit = self.config.auto_substep_in_frame(&self.used, stats.batch_max_speed as f64, self.frame);
                if limit < full {
                    *per_substep = true;
                    return Ok(None);
                }
            }
            max_speed = stats.max_speed;
            self.active_blocks = stats.active_blocks;
            if stats.most_blocks as f64 > 0.8 * self.capacity as f64 {
                self.grow((stats.most_blocks as f64 * 1.5) as u32 + 8)?;
            }
            self.time = if finished { frame_end } else { t };
            count += steps.len() as u32;
            dt_last = steps.last().map_or(0.0, |s| s.0);
            if let Some(observe) = &self.observer {
                let duration = self.config.frame_duration();
                observe(count, (1.0 - (frame_end - self.time) / duration).clamp(0.0, 1.0));
            }
        }
        self.max_speed = max_speed;
        self.substeps += count as u64;
        Ok(Some((count, dt_last)))
    }

    /// The guard's limit less the frozen particles' energy, as the kernels compare their sums
    /// (f32); +∞ when the guard is off.
    fn energy_limit(&self) -> f32 {
        if self.guard.can_grow {
            return f32::INFINITY;
        }
        (self.guard.limit() - self.frozen_energy) as f32
    }

    fn check_energy(&self, total: f64, substep: u32) -> Result<(), SimError> {
        let material = &self.host.material;
        self.guard.check(total, (self.frame, substep), &self.config, &self.used, |m| {
            material.iter().filter(|&&x| (x & !INACTIVE) as usize == m).count()
        })
    }

    /// The kernels' latest energy sum (J, frozen particles added), read back for the tests.
    #[cfg(test)]
    pub(crate) fn kernel_energy_sum(&self) -> Result<f64, SimError> {
        let bytes = self.ctx.read_buffer(&self.bufs.energy_partials, self.bufs.energy_partials.size())?;
        let partials: Vec<f32> = bytemuck::pod_collect_to_vec(&bytes[..self.bufs.energy_partials.size() as usize]);
        Ok(partials.iter().map(|&x| x as f64).sum::<f64>() + self.frozen_energy)
    }

    #[cfg(test)]
    pub(crate) fn host_energy_total(&self) -> f64 {
        self.energies().total()
    }

    /// Scales the guard's reference energy, so a test can make it fire.
    #[cfg(test)]
    pub(crate) fn lower_energy_reference(&mut self, factor: f64) {
        self.guard.energy0 *= factor;
    }

    /// Total energy of the inactive particles in the host state (constant while they are frozen).
    fn frozen_particles_energy(&self) -> f64 {
        let host = &self.host;
        let frozen: Vec<usize> = (0..host.pos.len()).filter(|&i| host.material[i] & INACTIVE != 0).collect();
        if frozen.is_empty() {
            return 0.0;
        }
        crate::sim::host::energies(&self.config, frozen.len(), |k| self.particle_view(frozen[k])).total()
    }

    /// With an observer, sizes the next batch so one takes about [`OBSERVED_BATCH_S`] (progress
    /// then moves within a frame at the cost of one stats read-back per batch); without one,
    /// batches stay at [`MAX_BATCH`].
    fn tune_batch(&mut self, substeps: usize, wall_s: f64) {
        if self.observer.is_none() {
            self.batch_limit = MAX_BATCH;
            return;
        }
        if substeps >= self.batch_limit && wall_s < 0.5 * OBSERVED_BATCH_S {
            self.batch_limit = (self.batch_limit * 2).min(MAX_BATCH);
        } else if wall_s > 2.0 * OBSERVED_BATCH_S {
            self.batch_limit = (self.batch_limit / 2).max(1);
        }
    }

    fn energies(&self) -> Energies {
        crate::sim::host::energies(&self.config, self.host.pos.len(), |i| self.particle_view(i))
    }

    /// Particle `i` of the host state as the energy sums read it (pinned ones at their true mass).
    fn particle_view(&self, i: usize) -> ParticleView<'_> {
        let host = &self.host;
        ParticleView {
            x: [host.pos[i][0], host.pos[i][1], host.pos[i][2]],
            v: [host.vel[i][0], host.vel[i][1], host.vel[i][2]],
            f: &host.defgrad[i],
            c: &host.affine[i],
            mass: self.pins.true_mass(i, host.vel[i][3]),
            volume0: host.pos[i][3],
            material: (host.material[i] & !INACTIVE) as usize,
        }
    }

    /// Runs `count` substeps of exactly `dt` outside the frame loop (benchmarks, studies), in
    /// batches of up to [`MAX_BATCH`]; the state on the host is refreshed at the end.
    pub fn run_substeps(&mut self, dt: f64, count: u32) -> Result<(), SimError> {
        let (time0, substeps0) = (self.time, self.substeps);
        let mut done = 0u32;
        let mut tries = 0;
        while done < count {
            let k = (count - done).min(self.max_batch() as u32);
            let steps: Vec<(f64, u32)> = (0..k).map(|i| (dt, done + i)).collect();
            if self.cancel.as_ref().is_some_and(|c| c.load(std::sync::atomic::Ordering::SeqCst)) {
                return Err(SimError::Cancelled { frames: self.frame });
            }
            let stats = self.run_batch(&steps)?;
            if stats.overflow {
                // start again from the last state on the host, with room for the blocks asked for
                tries += 1;
                if tries > 8 {
                    return Err(SimError::BackendUnavailable("gpu backend: the sparse grid kept overflowing".into()));
                }
                self.grow((stats.most_blocks as f64 * 1.5) as u32 + 8)?;
                self.upload();
                self.time = time0;
                self.substeps = substeps0;
                done = 0;
                continue;
            }
            if stats.bad > 0 || stats.nonfinite > 0 {
                return Err(self.unstable(&stats, dt));
            }
            if stats.most_blocks as f64 > 0.8 * self.capacity as f64 {
                self.grow((stats.most_blocks as f64 * 1.5) as u32 + 8)?;
            }
            self.active_blocks = stats.active_blocks;
            self.max_speed = stats.max_speed;
            self.time += dt * k as f64;
            self.substeps += k as u64;
            done += k;
        }
        self.download()
    }

    /// Submits `count` substeps of `dt` and waits, without reading anything back: the kernels'
    /// own throughput (benchmarks call this after a `run_substeps` that sized the grid).
    pub fn run_substeps_unchecked(&mut self, dt: f64, count: u32) -> Result<(), SimError> {
        let mut done = 0u32;
        while done < count {
            let k = (count - done).min(self.max_batch() as u32);
            let steps: Vec<(f64, u32)> = (0..k).map(|i| (dt, done + i)).collect();
            self.encode_batch(&steps)?;
            self.time += dt * k as f64;
            done += k;
        }
        self.ctx.wait()?;
        self.substeps += count as u64;
        Ok(())
    }

    /// Refreshes the host copy of the particle state from the device.
    pub fn sync_state(&mut self) -> Result<&HostState, SimError> {
        self.download()?;
        Ok(&self.host)
    }
}

/// The checks a GPU run needs before anything is allocated.
fn check_setup(
    ctx: &GpuContext,
    config: &SimConfig,
    setup: &ParticleSetup,
    atomics: Option<AtomicsMode>,
) -> Result<(), SimError> {
    validate_setup(setup, config.materials.len())?;
    if atomics == Some(AtomicsMode::Float) && !ctx.float_atomics {
        return Err(SimError::BackendUnavailable(format!(
            "gpu backend: adapter `{}` has no SHADER_FLOAT32_ATOMIC",
            ctx.info.name
        )));
    }
    config.check_substep()?;
    if !(config.fps.is_finite() && config.fps > 0.0) {
        return Err(SimError::InvalidConfig { field: "simulation.fps", message: "must be positive".into() });
    }
    if config.colliders.len() > MAX_COLLIDERS {
        return Err(SimError::InvalidConfig {
            field: "colliders",
            message: format!(
                "gpu backend: at most {MAX_COLLIDERS} colliders, the scene has {}",
                config.colliders.len()
            ),
        });
    }
    Ok(())
}

/// The particle state in the kernels' layout, in setup order.
fn host_state(config: &SimConfig, setup: &ParticleSetup, has_plastic: bool) -> HostState {
    let n = setup.len();
    HostState {
        pos: (0..n)
            .map(|i| {
                let p = setup.positions[i];
                [p[0], p[1], p[2], setup.volumes[i]]
            })
            .collect(),
        vel: (0..n)
            .map(|i| {
                let v = setup.velocities[i];
                let m = setup.volumes[i] * config.materials[setup.material_ids[i] as usize].rho;
                [v[0], v[1], v[2], m]
            })
            .collect(),
        material: setup.material_ids.clone(),
        defgrad: vec![IDENTITY; n],
        affine: vec![[0.0; 9]; n],
        plastic: if has_plastic { config.initial_plastic_of(setup) } else { Vec::new() },
        f_total: if config.track_total_deformation { vec![IDENTITY; n] } else { Vec::new() },
    }
}

/// Blocks the active particles' stencils touch now, with room to move.
fn initial_capacity(config: &SimConfig, dims: &GridDims, host: &HostState) -> u32 {
    let inv_dx = 1.0 / config.dx;
    let mut keys: Vec<u64> = Vec::new();
    for (p, &m) in host.pos.iter().zip(&host.material) {
        if m & INACTIVE != 0 {
            continue;
        }
        let base: [i64; 3] = std::array::from_fn(|a| ((p[a] - config.domain_min[a]) * inv_dx - 0.5).floor() as i64);
        if (0..3).any(|a| base[a] < 0 || base[a] + 2 >= dims.nodes[a] as i64) {
            continue;
        }
        for o in 0..8 {
            let b: [i64; 3] = std::array::from_fn(|a| (base[a] + 2 * ((o >> a) & 1)) / BLOCK as i64);
            keys.push(((b[2] * dims.blocks[1] as i64 + b[1]) * dims.blocks[0] as i64 + b[0]) as u64);
        }
    }
    keys.sort_unstable();
    keys.dedup();
    let want = (keys.len() as u64 * 3 / 2 + 16).min(dims.total_blocks()).max(1);
    want as u32
}

/// Freezes particles outside the active region (one cell inside each face), as the CPU backend.
fn deactivate_escaped(config: &SimConfig, host: &mut HostState) {
    let lo = config.domain_min;
    let hi = config.domain_max;
    let dx = config.dx;
    for i in 0..host.pos.len() {
        if host.material[i] & INACTIVE != 0 {
            continue;
        }
        let x = host.pos[i];
        if (0..3).any(|a| !(x[a] >= lo[a] + dx && x[a] <= hi[a] - dx)) {
            host.material[i] |= INACTIVE;
            host.vel[i][0] = 0.0;
            host.vel[i][1] = 0.0;
            host.vel[i][2] = 0.0;
            host.affine[i] = [0.0; 9];
        }
    }
}

const KIND: &[u8; 4] = b"GPU ";

impl Backend for GpuSolver {
    fn advance_frame(&mut self) -> Result<FrameState, SimError> {
        let start = Instant::now();
        let (time0, substeps0, speed0) = (self.time, self.substeps, self.max_speed);
        self.frozen_energy = self.frozen_particles_energy();
        let mut per_substep = false;
        let mut tries = 0;
        let (count, dt) = loop {
            if let Some(r) = self.try_frame(&mut per_substep)? {
                break r;
            }
            tries += 1;
            if tries > 8 {
                return Err(SimError::BackendUnavailable(format!(
                    "gpu backend: frame {} could not be planned after {tries} retries (grid of {} blocks)",
                    self.frame, self.capacity
                )));
            }
            // redo the frame from its start state
            self.time = time0;
            self.substeps = substeps0;
            self.max_speed = speed0;
            self.upload();
        };
        self.download()?;
        self.frame += 1;
        let e = self.energies();
        self.check_energy(e.total(), 0)?;
        let rotation = self.rotations()?;
        let host = &self.host;
        Ok(FrameState {
            positions: host.pos.iter().map(|p| [p[0], p[1], p[2]]).collect(),
            velocities: host.vel.iter().map(|v| [v[0], v[1], v[2]]).collect(),
            deformation: host.defgrad.clone(),
            rotation,
            plastic: if host.plastic.len() == host.defgrad.len() {
                host.plastic.clone()
            } else {
                vec![0.0; host.defgrad.len()]
            },
            total_deformation: host.f_total.clone(),
            diagnostics: e.diagnostics(FrameCount {
                frame: self.frame,
                time: self.time,
                substeps: count,
                dt,
                max_speed: self.max_speed,
                active_blocks: self.active_blocks,
                lane_fill: 0.0,
                started: start,
            }),
        })
    }

    fn frame(&self) -> u32 {
        self.frame
    }

    fn set_pins(&mut self, pins: crate::sim::pins::PinSet) -> Result<(), SimError> {
        if !pins.is_empty() && pins.member_of.len() != self.n {
            return Err(SimError::InvalidSetup(format!(
                "pins cover {} particles, the solver has {}",
                pins.member_of.len(),
                self.n
            )));
        }
        // A pin is an outside agent (and enters the per-substep sums at its grid mass): the
        // energy-growth guard stands down.
        self.guard.can_grow |= !pins.is_empty();
        for (id, v) in self.host.vel.iter_mut().enumerate() {
            v[3] = pins.grid_mass(id, self.pins.true_mass(id, v[3]));
        }
        self.upload();
        self.bufs.set_pins(&self.ctx, &pins);
        self.groups = self.kernels.bind(&self.ctx, &self.bufs, std::mem::size_of::<GpuParams>() as u64);
        self.pins = pins;
        Ok(())
    }

    fn cancel_on(&mut self, flag: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>) {
        self.cancel = flag;
    }

    fn checkpoint(&self) -> Vec<u8> {
        let host = &self.host;
        CheckpointWriter::new(KIND, host.pos.len() * 120)
            .u8(self.has_plastic as u8)
            .u32(self.frame)
            .u64(self.substeps)
            .f64(self.time)
            .f32(self.max_speed)
            .f64(self.guard.energy0)
            .pods(&host.pos)
            .pods(&host.vel)
            .pods(&host.material)
            .pods(&host.defgrad)
            .pods(&host.affine)
            .pods(&host.plastic)
            .pods(&host.f_total)
            .finish()
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let mut r = CheckpointReader::new(bytes, KIND)?;
        let plastic = r.u8()? != 0;
        if plastic != self.has_plastic {
            return Err(SimError::Checkpoint("checkpoint's plastic state does not match the scene's materials".into()));
        }
        let n = Some(self.n);
        let frame = r.u32()?;
        let substeps = r.u64()?;
        let time = r.f64()?;
        let max_speed = r.f32()?;
        let energy0 = r.f64()?;
        let host = HostState {
            pos: r.pods("position", n)?,
            vel: r.pods("velocity", n)?,
            material: r.pods("material", n)?,
            defgrad: r.pods("F", n)?,
            affine: r.pods("C", n)?,
            plastic: r.pods("plastic", if plastic { n } else { Some(0) })?,
            f_total: r.pods("F_total", if self.config.track_total_deformation { n } else { Some(0) })?,
        };
        r.finish()?;
        if host.material.iter().any(|&m| (m & !INACTIVE) as usize >= self.config.materials.len()) {
            return Err(SimError::Checkpoint("material index out of range".into()));
        }
        self.host = host;
        self.frame = frame;
        self.substeps = substeps;
        self.time = time;
        self.max_speed = max_speed;
        self.guard.energy0 = energy0;
        self.upload();
        Ok(())
    }

    fn name(&self) -> String {
        format!("gpu: {}, {}", self.ctx.adapter_name(), self.mode.name())
    }

    fn observe_substeps(&mut self, observer: Option<crate::sim::SubstepObserver>) {
        self.batch_limit = if observer.is_some() { 8 } else { MAX_BATCH };
        self.observer = observer;
    }
}
