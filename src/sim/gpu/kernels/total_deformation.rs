//! Host side of `shaders/total_deformation.wgsl`: the total deformation gradient, advanced before
//! every P2G when the scene asks for it (its CPU twin is `sim::total_deformation::advance`).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "total_deformation";
pub const SLOTS: &[Slot] = &[Slot::Params, Slot::Affine, Slot::TotalDefgrad];

pub struct TotalDeformation {
    pub kernel: Kernel,
}

impl TotalDeformation {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<TotalDeformation, ShaderError> {
        let m = module(ctx, "total_deformation.wgsl", mode)?;
        Ok(TotalDeformation { kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size) })
    }
}
