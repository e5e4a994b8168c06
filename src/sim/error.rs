//! Errors of the simulation stage. `Unstable` carries what a user needs to fix a scene: where it
//! blew up, which material, how many particles, and the most likely cause.

use thiserror::Error;

#[derive(Debug, Error)]
pub enum SimError {
    #[error("material `{material}`: `{field}` {message}")]
    InvalidMaterial { material: String, field: &'static str, message: String },
    #[error("`{field}`: {message}")]
    InvalidConfig { field: &'static str, message: String },
    #[error("particle setup: {0}")]
    InvalidSetup(String),
    #[error(
        "requested substep {requested:.3e} s is larger than the stable bound {stable:.3e} s \
         (dx / wave speed of material `{material}`, {wave_speed:.3e} m/s); \
         remove `simulation.substep` for the automatic step or set it ≤ {stable:.3e}"
    )]
    SubstepTooLarge { requested: f64, stable: f64, material: String, wave_speed: f64 },
    #[error(
        "simulation unstable at frame {frame}, substep {substep}: {particles} particle(s) of material \
         `{material}`: {cause}"
    )]
    Unstable { frame: u32, substep: u32, material: String, particles: usize, cause: String },
    #[error(
        "{per_frame:.3e} substeps per frame ({cause}): a frame would take about {} substeps, refused above \
         {limit:.0e}; fix: {fix}, or pass --force to run it anyway",
        format_count(*per_frame)
    )]
    TooManySubsteps { per_frame: f64, limit: f64, cause: String, fix: String },
    #[error("checkpoint: {0}")]
    Checkpoint(String),
    #[error("{0}")]
    BackendUnavailable(String),
    /// A cancel flag ([`crate::sim::Backend::cancel_on`]) stopped the frame in flight after
    /// `frames` complete frames.
    #[error("cancelled after frame {frames}")]
    Cancelled { frames: u32 },
}

fn format_count(n: f64) -> String {
    if n < 1e6 {
        format!("{n:.0}")
    } else {
        format!("{n:.1e}")
    }
}
