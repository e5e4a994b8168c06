//! CD-MPM simulation: MLS-MPM with per-particle constitutive models, on the CPU or the GPU.
//!
//! The contract other stages use is in [`frames`]: a [`frames::ParticleSetup`] goes in, one
//! [`frames::FrameState`] per frame comes out of a [`Backend`]. [`params::SimConfig`] is the
//! resolved scene, [`state::Particles`] the plain-data state both backends share, and
//! [`models`] the constitutive math (pure functions, so the GPU parity tests can call them).

pub mod bench;
pub mod checkpoint;
pub mod colliders;
pub mod cpu;
pub mod error;
pub mod frames;
pub mod gpu;
pub mod host;
pub mod mesh_sdf;
pub mod models;
pub mod motion;
pub mod params;
pub mod pins;
pub mod slump;
pub mod state;
pub mod total_deformation;

pub use error::SimError;
pub use params::{
    BoundaryMode, ColliderParams, ColliderShape, MaterialParams, MaterialSpec, ModelKind, Motion, ReturnMap, SimConfig,
    SimSettings, SubstepCost, SubstepLimit, DEFAULT_WALL_CELLS, MAX_SUBSTEPS_PER_FRAME,
};

/// Which backend runs the solver.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BackendKind {
    #[default]
    Cpu,
    Gpu,
}

/// A simulation backend. Object safe: the bake holds a `Box<dyn Backend>`.
pub trait Backend {
    /// Runs one frame (1 / fps of simulated time) and returns its state. Errors are
    /// [`SimError::Unstable`] naming frame, substep, material, particle count and likely cause.
    fn advance_frame(&mut self) -> Result<frames::FrameState, SimError>;
    /// Frames completed.
    fn frame(&self) -> u32;
    /// Full state for `--resume`; restoring it continues bit-identically.
    fn checkpoint(&self) -> Vec<u8>;
    fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError>;
    /// Human-readable backend name, e.g. "cpu (2 threads)".
    fn name(&self) -> String;
    /// Asks to be called after every substep, so a long frame is visibly moving; backends that
    /// run a frame in one go (the GPU's) ignore it.
    fn observe_substeps(&mut self, _observer: Option<SubstepObserver>) {}
    /// Pins particles to keyframed poses ([`pins`]): their position and velocity are prescribed
    /// after every G2P from then on. Set before the first frame (and again after a restore).
    fn set_pins(&mut self, pins: pins::PinSet) -> Result<(), SimError>;
    /// Asks the backend to stop at the next substep boundary once `flag` is set:
    /// [`Backend::advance_frame`] then returns [`SimError::Cancelled`] and the frame in flight is
    /// dropped (the state is mid-frame; restore a checkpoint to go on).
    fn cancel_on(&mut self, _flag: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>) {}
}

/// Called with the substeps done in the current frame and the fraction of its simulated time
/// done (0..=1).
pub type SubstepObserver = std::sync::Arc<dyn Fn(u32, f64) + Send + Sync>;

/// Builds the backend a scene asks for.
pub fn new_backend(
    kind: BackendKind,
    config: SimConfig,
    setup: frames::ParticleSetup,
) -> Result<Box<dyn Backend>, SimError> {
    match kind {
        BackendKind::Cpu => Ok(Box::new(cpu::CpuSolver::new(config, setup)?)),
        BackendKind::Gpu => Ok(Box::new(gpu::GpuSolver::new(config, setup)?)),
    }
}
