//! Host side of `shaders/energy.wgsl`: the per-substep energy guard, reduced in the kernels
//! (per-workgroup sums, then one workgroup's total against the limit), as the CPU backend's
//! `EnergyGuard` runs every substep (its CPU twin: the energy sums of `sim::cpu::grid`'s G2P).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const SUMS_ENTRY: &str = "energy_sums";
pub const SUMS: &[Slot] =
    &[Slot::Params, Slot::Pos, Slot::Vel, Slot::MaterialId, Slot::ElasticEnergy, Slot::EnergyPartials];
pub const CHECK_ENTRY: &str = "energy_check";
pub const CHECK: &[Slot] = &[Slot::Params, Slot::Stats, Slot::EnergyPartials];

pub struct Energy {
    pub sums: Kernel,
    pub check: Kernel,
}

impl Energy {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Energy, ShaderError> {
        let m = module(ctx, "energy.wgsl", mode)?;
        Ok(Energy {
            sums: Kernel::new(ctx, &m, SUMS_ENTRY, SUMS, params_size),
            check: Kernel::new(ctx, &m, CHECK_ENTRY, CHECK, params_size),
        })
    }
}
