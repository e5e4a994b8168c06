//! Host side of `shaders/p2g.wgsl`: particle to grid: the constitutive update (its CPU twin is `sim::models`) and the
//! MLS-APIC scatter of momentum and stress into the grid accumulator.

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "p2g";
pub const SLOTS: &[Slot] = &[
    Slot::Params,
    Slot::Materials,
    Slot::Pos,
    Slot::Vel,
    Slot::MaterialId,
    Slot::Defgrad,
    Slot::Affine,
    Slot::Plastic,
    Slot::BlockTable,
    Slot::Stats,
    Slot::GridAcc,
    Slot::ElasticEnergy,
];

pub struct P2g {
    pub kernel: Kernel,
}

impl P2g {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<P2g, ShaderError> {
        let m = module(ctx, "p2g.wgsl", mode)?;
        Ok(P2g { kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size) })
    }
}
