//! The GPU backend: the CD-MPM substep as WGSL compute kernels on wgpu.
//!
//! Same math as the CPU backend (MLS-MPM, APIC, quadratic B-splines, per-particle constitutive
//! models and NACC return maps), on a sparse grid of 4×4×4-node blocks allocated only where
//! particles are. Runs on any Vulkan/Metal/DX12 adapter, including Mesa's lavapipe.

pub mod bench;
pub mod buffers;
pub mod context;
pub mod kernels;
pub mod layout;
pub mod shaders;
mod shared_constants;
pub mod solver;
#[cfg(test)]
mod solver_tests;

pub use context::GpuContext;
/// The NACC probe kernel, under its historical name.
pub use kernels::nacc_probe as probe;
pub use shaders::AtomicsMode;
pub use solver::GpuSolver;
