//! Host side of `shaders/grid_update.wgsl`: momentum to velocity, gravity and the colliders' boundary conditions on
//! every active node (its CPU twin is `sim::cpu::grid` and `sim::colliders`).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "grid_update";
pub const SLOTS: &[Slot] =
    &[Slot::Params, Slot::BlockList, Slot::Stats, Slot::GridAcc, Slot::GridV, Slot::MeshTable, Slot::MeshPhi];

pub struct GridUpdate {
    pub kernel: Kernel,
}

impl GridUpdate {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<GridUpdate, ShaderError> {
        let m = module(ctx, "grid_update.wgsl", mode)?;
        Ok(GridUpdate { kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size) })
    }
}
