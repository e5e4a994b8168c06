//! Host side of `shaders/frame.wgsl`: the polar rotation of every particle's F as a quaternion, once per frame,
//! for SH rotation (its CPU twin is `sim::models::polar_quaternion`).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const ENTRY: &str = "polar_quaternions";
/// `affine` too: common.wgsl's `load_mat3` reads F or C behind one branch, so naga (and wgpu)
/// count both as used.
pub const SLOTS: &[Slot] = &[Slot::Params, Slot::Defgrad, Slot::Affine, Slot::Rotation];

pub struct Frame {
    pub kernel: Kernel,
}

impl Frame {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Frame, ShaderError> {
        let m = module(ctx, "frame.wgsl", mode)?;
        Ok(Frame { kernel: Kernel::new(ctx, &m, ENTRY, SLOTS, params_size) })
    }
}
