//! CD-MPM simulation: MLS-MPM with per-particle constitutive models, on the CPU or the GPU.
//!
//! The contract other stages use is in [`frames`]: a [`frames::ParticleSetup`] goes in, one
//! [`frames::FrameState`] per frame comes out.

pub mod frames;
pub mod gpu;
