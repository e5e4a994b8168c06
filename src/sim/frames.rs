//! The frames API: what a bake needs from the solver to deform Gaussians every frame.
//!
//! Deforming a Gaussian (paper Appendix A.2): its covariance becomes `F A Fᵀ` (eq. A10) and its
//! SH coefficients are rotated by the rotation `R` of F's polar decomposition `F = R S`.

/// Particles at rest, as the solver takes them. All arrays have the same length.
#[derive(Debug, Clone, Default)]
pub struct ParticleSetup {
    pub positions: Vec<[f32; 3]>,
    pub velocities: Vec<[f32; 3]>,
    /// Initial volume of each particle (m³); mass = volume × the material's density.
    pub volumes: Vec<f32>,
    /// Index into the solver's material table (the scene's `[[materials]]` order).
    pub material_ids: Vec<u32>,
}

impl ParticleSetup {
    pub fn len(&self) -> usize {
        self.positions.len()
    }
    pub fn is_empty(&self) -> bool {
        self.positions.is_empty()
    }
}

/// Per-frame diagnostics: enough to judge stability and to plot energy and momentum.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct FrameDiagnostics {
    pub frame: u32,
    /// Simulated time at the end of the frame (s).
    pub time: f64,
    pub substeps: u32,
    /// Substep used last in the frame (s).
    pub dt: f64,
    pub kinetic_energy: f64,
    pub potential_energy: f64,
    pub elastic_energy: f64,
    pub momentum: [f64; 3],
    pub angular_momentum: [f64; 3],
    pub max_speed: f32,
    /// Smallest and largest det F over all particles.
    pub min_j: f32,
    pub max_j: f32,
    pub active_blocks: u32,
    /// CPU: the share of the transfers' SIMD lanes (lane groups of [`GROUP`] particles)
    /// that held a particle over the frame's substeps; 0 where not counted (GPU).
    ///
    /// [`GROUP`]: crate::sim::cpu::LANE_GROUP
    #[serde(default)]
    pub lane_fill: f32,
    pub wall_s: f64,
}

/// The state at the end of a frame, in the particle order of the [`ParticleSetup`].
#[derive(Debug, Clone, Default)]
pub struct FrameState {
    pub positions: Vec<[f32; 3]>,
    pub velocities: Vec<[f32; 3]>,
    /// Elastic deformation gradient, row-major 3×3 (`F[r][c]` at `r * 3 + c`).
    pub deformation: Vec<[f32; 9]>,
    /// Polar rotation of F as a unit quaternion `[w, x, y, z]`.
    pub rotation: Vec<[f32; 4]>,
    /// The plastic state per particle: NACC's hardening α (log J_p form, eq. 7 / A16; Figure 4's
    /// damage map), Drucker–Prager's plastic volume log strain, 0 for the other models.
    pub plastic: Vec<f32>,
    /// The total deformation gradient F = F^E F^P, row-major; empty unless the solver was asked
    /// to track it (`SimConfig::track_total_deformation`).
    pub total_deformation: Vec<[f32; 9]>,
    pub diagnostics: FrameDiagnostics,
}

/// Which deformation gradient deforms the Gaussians (eq. A10): the elastic part F^E, as
/// PhysGaussian does (the default), or the total F = F^E F^P, under which plastic flow keeps
/// stretching a Gaussian.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum DeformBy {
    #[default]
    Elastic,
    Total,
}
