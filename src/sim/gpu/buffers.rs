//! The solver's GPU buffers: particle state, the sparse grid and the per-substep parameters.

use crate::sim::error::SimError;

use super::context::GpuContext;
use super::layout::{Slot, BODY_STRIDE, MAX_BATCH, STAT_WORDS};
use super::shaders::AtomicsMode;

/// Every buffer the MPM kernels bind, by name.
pub struct Buffers {
    pub params: wgpu::Buffer,
    pub materials: wgpu::Buffer,
    pub pos: wgpu::Buffer,
    pub vel: wgpu::Buffer,
    pub material: wgpu::Buffer,
    pub defgrad: wgpu::Buffer,
    pub affine: wgpu::Buffer,
    pub plastic: wgpu::Buffer,
    pub block_table: wgpu::Buffer,
    pub block_list: wgpu::Buffer,
    pub stats: wgpu::Buffer,
    pub grid_acc: wgpu::Buffer,
    pub grid_v: wgpu::Buffer,
    pub rotation: wgpu::Buffer,
    pub total_defgrad: wgpu::Buffer,
    pub rigid_body: wgpu::Buffer,
    pub rigid_members: wgpu::Buffer,
    pub rigid_offsets: wgpu::Buffer,
    pub rigid_state: wgpu::Buffer,
    /// Pins (`shaders/pins.wgsl`); one-entry buffers until [`Buffers::set_pins`].
    pub pin_of: wgpu::Buffer,
    pub pin_members: wgpu::Buffer,
    pub pin_keys: wgpu::Buffer,
    pub pin_tracks: wgpu::Buffer,
    pub mesh_table: wgpu::Buffer,
    pub mesh_phi: wgpu::Buffer,
}

/// How big the particle and block buffers are.
pub struct BufferSizes {
    pub particles: u64,
    pub materials: u64,
    pub total_blocks: u64,
    pub has_plastic: bool,
    /// The total deformation gradient is tracked (a full buffer; one matrix otherwise).
    pub total_deformation: bool,
    /// Rigid bodies and the particles in them (one-entry buffers when there are none).
    pub rigid_bodies: u64,
    pub rigid_members: u64,
    /// Words of the mesh colliders' brick tables and values ([`super::layout::pack_mesh_fields`]).
    pub mesh_table: u64,
    pub mesh_phi: u64,
}

impl Buffers {
    pub fn new(
        ctx: &GpuContext,
        mode: AtomicsMode,
        params_stride: u64,
        sizes: &BufferSizes,
        capacity: u32,
        max_binding: u64,
    ) -> Result<Buffers, SimError> {
        let none = wgpu::BufferUsages::empty();
        let nn = sizes.particles;
        let params = ctx.device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("params"),
            size: params_stride * MAX_BATCH as u64,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let (grid_acc, grid_v, block_list) = grid_buffers(ctx, mode, capacity, max_binding)?;
        Ok(Buffers {
            params,
            materials: storage(ctx, "materials", sizes.materials * 64, none),
            pos: storage(ctx, "pos", nn * 16, none),
            vel: storage(ctx, "vel", nn * 16, none),
            material: storage(ctx, "material_id", nn * 4, none),
            defgrad: storage(ctx, "defgrad", nn * 36, none),
            affine: storage(ctx, "affine", nn * 36, none),
            plastic: storage(ctx, "plastic", if sizes.has_plastic { nn * 4 } else { 4 }, none),
            block_table: storage(ctx, "block_table", sizes.total_blocks * 4, none),
            block_list,
            stats: storage(ctx, "stats", (STAT_WORDS * 4) as u64, none),
            grid_acc,
            grid_v,
            rotation: storage(ctx, "rotation", nn * 16, none),
            total_defgrad: storage(ctx, "total_defgrad", if sizes.total_deformation { nn * 36 } else { 36 }, none),
            rigid_body: storage(ctx, "rigid_body", if sizes.rigid_bodies > 0 { nn * 4 } else { 4 }, none),
            rigid_members: storage(ctx, "rigid_members", sizes.rigid_members.max(1) * 4, none),
            rigid_offsets: storage(ctx, "rigid_offsets", (sizes.rigid_bodies + 1) * 4, none),
            rigid_state: storage(ctx, "rigid_state", sizes.rigid_bodies.max(1) * 4 * BODY_STRIDE, none),
            pin_of: storage(ctx, "pin_of", 4, none),
            pin_members: storage(ctx, "pin_members", 16, none),
            pin_keys: storage(ctx, "pin_keys", 32, none),
            pin_tracks: storage(ctx, "pin_tracks", 8, none),
            mesh_table: storage(ctx, "mesh_table", sizes.mesh_table * 4, none),
            mesh_phi: storage(ctx, "mesh_phi", sizes.mesh_phi * 4, none),
        })
    }

    /// Replaces the pin buffers with `pins` in the kernels' layout (`shaders/pins.wgsl`).
    pub fn set_pins(&mut self, ctx: &GpuContext, pins: &crate::sim::pins::PinSet) {
        let members: Vec<[f32; 4]> = pins
            .members
            .iter()
            .map(|m| [m.local[0], m.local[1], m.local[2], f32::from_bits(m.track)])
            .collect();
        let mut keys: Vec<[f32; 4]> = Vec::new();
        let mut tracks = vec![0u32];
        for track in &pins.tracks {
            for k in &track.keys {
                keys.push([k.t, k.x[0], k.x[1], k.x[2]]);
                keys.push(k.q);
            }
            tracks.push((keys.len() / 2) as u32);
        }
        let upload = |label: &str, bytes: &[u8]| {
            let buffer = storage(ctx, label, bytes.len() as u64, wgpu::BufferUsages::empty());
            ctx.queue.write_buffer(&buffer, 0, bytes);
            buffer
        };
        self.pin_of = upload("pin_of", bytemuck::cast_slice(&pins.member_of));
        self.pin_members = upload("pin_members", bytemuck::cast_slice(&members));
        self.pin_keys = upload("pin_keys", bytemuck::cast_slice(&keys));
        self.pin_tracks = upload("pin_tracks", bytemuck::cast_slice(&tracks));
    }

    /// The buffer bound at `slot`.
    pub fn get(&self, slot: Slot) -> &wgpu::Buffer {
        match slot {
            Slot::Params => &self.params,
            Slot::Materials => &self.materials,
            Slot::Pos => &self.pos,
            Slot::Vel => &self.vel,
            Slot::MaterialId => &self.material,
            Slot::Defgrad => &self.defgrad,
            Slot::Affine => &self.affine,
            Slot::Plastic => &self.plastic,
            Slot::BlockTable => &self.block_table,
            Slot::BlockList => &self.block_list,
            Slot::Stats => &self.stats,
            Slot::GridAcc => &self.grid_acc,
            Slot::GridV => &self.grid_v,
            Slot::Rotation => &self.rotation,
            Slot::TotalDefgrad => &self.total_defgrad,
            Slot::RigidBody => &self.rigid_body,
            Slot::RigidMembers => &self.rigid_members,
            Slot::RigidOffsets => &self.rigid_offsets,
            Slot::RigidState => &self.rigid_state,
            Slot::PinOf => &self.pin_of,
            Slot::PinMembers => &self.pin_members,
            Slot::PinKeys => &self.pin_keys,
            Slot::PinTracks => &self.pin_tracks,
            Slot::MeshTable => &self.mesh_table,
            Slot::MeshPhi => &self.mesh_phi,
        }
    }
}

pub fn storage(ctx: &GpuContext, label: &str, size: u64, extra: wgpu::BufferUsages) -> wgpu::Buffer {
    ctx.device.create_buffer(&wgpu::BufferDescriptor {
        label: Some(label),
        size: size.max(16).div_ceil(16) * 16,
        usage: wgpu::BufferUsages::STORAGE | wgpu::BufferUsages::COPY_DST | wgpu::BufferUsages::COPY_SRC | extra,
        mapped_at_creation: false,
    })
}

pub fn grid_buffers(
    ctx: &GpuContext,
    mode: AtomicsMode,
    capacity: u32,
    max_binding: u64,
) -> Result<(wgpu::Buffer, wgpu::Buffer, wgpu::Buffer), SimError> {
    let nodes = capacity as u64 * 64;
    let acc = nodes * mode.words_per_node() * 4;
    if acc > max_binding {
        return Err(too_big("the sparse grid", acc, max_binding, &ctx.info.name));
    }
    let e = wgpu::BufferUsages::empty();
    Ok((
        storage(ctx, "grid_acc", acc, e),
        storage(ctx, "grid_v", nodes * 16, e),
        storage(ctx, "block_list", capacity as u64 * 4, e),
    ))
}

pub fn too_big(what: &str, bytes: u64, limit: u64, adapter: &str) -> SimError {
    SimError::BackendUnavailable(format!(
        "gpu backend: {what} needs a {bytes}-byte buffer but adapter `{adapter}` allows {limit} bytes per binding; \
         use fewer particles, a coarser dx, or `backend = \"cpu\"`"
    ))
}
