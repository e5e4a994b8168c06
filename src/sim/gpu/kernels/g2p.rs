//! Host side of `shaders/g2p.wgsl`: grid to particle: velocities, the APIC matrix and positions from the grid
//! (its CPU twin is `sim::cpu::grid`'s G2P), and the speed statistics.

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "g2p";
pub const SLOTS: &[Slot] =
    &[Slot::Params, Slot::Pos, Slot::Vel, Slot::MaterialId, Slot::Affine, Slot::BlockTable, Slot::Stats, Slot::GridV];

/// Particle contact with the ground, box, sphere and mesh colliders, after G2P and the rigid projection.
pub const CONTACT_ENTRY: &str = "contact";
pub const CONTACT_SLOTS: &[Slot] =
    &[Slot::Params, Slot::Pos, Slot::Vel, Slot::MaterialId, Slot::MeshTable, Slot::MeshPhi];

pub struct G2p {
    pub kernel: Kernel,
    pub contact: Kernel,
}

impl G2p {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<G2p, ShaderError> {
        let m = module(ctx, "g2p.wgsl", mode)?;
        Ok(G2p {
            kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size),
            contact: Kernel::new(ctx, &m, CONTACT_ENTRY, CONTACT_SLOTS, params_size),
        })
    }
}
