//! Host side of `shaders/pins.wgsl`: pinned particles put on their keyframed pose after every
//! G2P (its CPU twin is `sim::pins`).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "pin_apply";
pub const SLOTS: &[Slot] = &[
    Slot::Params,
    Slot::Pos,
    Slot::Vel,
    Slot::MaterialId,
    Slot::Affine,
    Slot::Stats,
    Slot::PinOf,
    Slot::PinMembers,
    Slot::PinKeys,
    Slot::PinTracks,
];

pub struct Pins {
    pub kernel: Kernel,
}

impl Pins {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Pins, ShaderError> {
        let m = module(ctx, "pins.wgsl", mode)?;
        Ok(Pins { kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size) })
    }
}
