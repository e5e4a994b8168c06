//! Host side of `shaders/rigid.wgsl`: each rigid body's momentum sums and rigid motion (one
//! workgroup per body), then the projection of its particles onto that motion (its CPU twin is
//! `sim::cpu::rigid`).

use super::{module, Kernel, Slot};
use crate::sim::gpu::context::GpuContext;
use crate::sim::gpu::shaders::{AtomicsMode, ShaderError};

pub const SUMS: &[Slot] =
    &[Slot::Params, Slot::Pos, Slot::Vel, Slot::MaterialId, Slot::RigidMembers, Slot::RigidOffsets, Slot::RigidState];
pub const APPLY: &[Slot] = &[
    Slot::Params,
    Slot::Pos,
    Slot::Vel,
    Slot::MaterialId,
    Slot::Defgrad,
    Slot::Affine,
    Slot::TotalDefgrad,
    Slot::RigidBody,
    Slot::RigidState,
];

pub struct Rigid {
    pub sums: Kernel,
    pub apply: Kernel,
}

impl Rigid {
    pub fn new(ctx: &GpuContext, mode: AtomicsMode, params_size: u64) -> Result<Rigid, ShaderError> {
        let m = module(ctx, "rigid.wgsl", mode)?;
        Ok(Rigid {
            sums: Kernel::new(ctx, &m, "rigid_sums", SUMS, params_size),
            apply: Kernel::new(ctx, &m, "rigid_apply", APPLY, params_size),
        })
    }
}
