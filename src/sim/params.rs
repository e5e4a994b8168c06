//! The solver's own parameter types: materials with Lamé constants, colliders with their motion,
//! and the grid, domain and time-stepping settings. The solver knows nothing of the scene file:
//! `crate::scene::solver` converts a scene into these.

use crate::sim::error::SimError;
use crate::sim::frames::ParticleSetup;

/// NACC defaults (paper Table A1, jelly row) for fields a material leaves out.
pub const DEFAULT_ALPHA0: f32 = -0.5;
pub const DEFAULT_BETA: f32 = 1.0;
pub const DEFAULT_XI: f32 = 2.0;
pub const DEFAULT_M: f32 = 2.36;
/// Drucker–Prager default friction angle (dry sand).
pub const DEFAULT_FRICTION_ANGLE_DEG: f32 = 30.0;

/// The constitutive model of a material: defined here once, read by the scene file (serde) and
/// asked by every backend and stage what it needs to know of the model (its plastic state, its
/// start state, its shader code), so no one else matches on the kinds.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
#[repr(u32)]
pub enum ModelKind {
    /// Fixed-corotated elasticity ("jelly").
    FixedCorotated = 0,
    NeoHookean = 1,
    /// Non-associated Cam-Clay (CD-MPM) with the chosen return map.
    Nacc = 2,
    /// Drucker–Prager sand.
    DruckerPrager = 3,
    /// Weakly compressible fluid (milk, water).
    Fluid = 4,
    /// Rigid / very stiff material (a sugar core, a bullet).
    Rigid = 5,
}

impl ModelKind {
    /// Every model, in code order.
    pub const ALL: [ModelKind; 6] = [
        ModelKind::FixedCorotated,
        ModelKind::NeoHookean,
        ModelKind::Nacc,
        ModelKind::DruckerPrager,
        ModelKind::Fluid,
        ModelKind::Rigid,
    ];

    /// The name the scene file gives the model (`model = "..."`).
    pub fn name(self) -> &'static str {
        match self {
            ModelKind::FixedCorotated => "fixed_corotated",
            ModelKind::NeoHookean => "neo_hookean",
            ModelKind::Nacc => "nacc",
            ModelKind::DruckerPrager => "drucker_prager",
            ModelKind::Fluid => "fluid",
            ModelKind::Rigid => "rigid",
        }
    }

    /// The code the shaders know the model by (`MODEL_*` in `shaders/models.wgsl`).
    pub fn code(self) -> u32 {
        self as u32
    }

    /// Whether a particle of this model carries a plastic state between substeps (NACC's
    /// hardening α, Drucker–Prager's volume correction): the solvers store it only then.
    pub fn has_plastic_state(self) -> bool {
        matches!(self, ModelKind::Nacc | ModelKind::DruckerPrager)
    }

    /// The plastic state a particle starts with: NACC's initial hardening `alpha0`, else 0.
    pub fn initial_plastic(self, alpha0: f32) -> f32 {
        match self {
            ModelKind::Nacc => alpha0,
            _ => 0.0,
        }
    }

    /// Whether the plastic state is damage (NACC's α, Figure 4's damage map); the other models'
    /// plastic state is not.
    pub fn plastic_state_is_damage(self) -> bool {
        self == ModelKind::Nacc
    }

    /// True for the models meant to keep their shape by elasticity (jelly, rubber, fruit): the
    /// ones asked whether they can hold themselves up ([`crate::sim::slump`]). Sand piles and
    /// fluid flows by design; a rigid body does not deform.
    pub fn holds_its_shape(self) -> bool {
        matches!(self, ModelKind::FixedCorotated | ModelKind::NeoHookean | ModelKind::Nacc)
    }
}

/// How NACC returns a trial stress outside the yield surface.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ReturnMap {
    /// The paper's continuous map (eq. 10 / A20) with exponent `k`.
    #[default]
    PseudoCenter,
    /// The original CD-MPM map (k = ∞).
    Center,
    /// Appendix B.2's normal (closest point) return.
    ClosestPoint,
}

/// What a collider does to the grid velocity it touches.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub enum BoundaryMode {
    /// Velocity set to the collider's.
    #[default]
    Sticky,
    /// Normal component removed, tangential kept (with friction).
    Slip,
    /// Only the inward normal component removed (with Coulomb friction).
    Separate,
}

/// A material as a user gives it: optional fields take the Table A1 defaults in
/// [`MaterialParams::resolve`].
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialSpec {
    pub name: String,
    pub model: ModelKind,
    pub youngs: f32,
    pub nu: f32,
    pub rho: f32,
    pub alpha0: Option<f32>,
    pub beta: Option<f32>,
    pub xi: Option<f32>,
    pub m: Option<f32>,
    pub friction_angle_deg: Option<f32>,
    pub return_map: ReturnMap,
    pub k: f32,
    /// NACC: a random (Weibull) strength field; `None` is the paper's uniform strength.
    pub strength: Option<crate::sim::strength::StrengthField>,
    /// NACC: crack-band length ℓ (m); `None` is the paper's softening at every dx.
    pub crack_band: Option<f32>,
}

impl MaterialSpec {
    /// An elastic (or any model's default-parameter) material.
    pub fn new(name: &str, model: ModelKind, youngs: f32, nu: f32, rho: f32) -> MaterialSpec {
        MaterialSpec {
            name: name.into(),
            model,
            youngs,
            nu,
            rho,
            alpha0: None,
            beta: None,
            xi: None,
            m: None,
            friction_angle_deg: None,
            return_map: ReturnMap::PseudoCenter,
            k: 2.0,
            strength: None,
            crack_band: None,
        }
    }
}

/// A material with every parameter the constitutive models need, resolved and validated.
#[derive(Debug, Clone, PartialEq)]
pub struct MaterialParams {
    pub name: String,
    pub model: ModelKind,
    /// Young's modulus (Pa), Poisson's ratio, density (kg/m³).
    pub youngs: f32,
    pub nu: f32,
    pub rho: f32,
    /// Lamé constants λ, μ and bulk modulus κ = λ + 2μ/3 (Pa).
    pub lambda: f32,
    pub mu: f32,
    pub bulk: f32,
    /// NACC initial hardening α0, cohesion β, hardening factor ξ, critical-state slope M.
    pub alpha0: f32,
    pub beta: f32,
    pub xi: f32,
    pub m: f32,
    /// Drucker–Prager friction coefficient `sqrt(2/3) · 2 sinφ / (3 − sinφ)` (Klár et al. 2016).
    pub dp_alpha: f32,
    pub return_map: ReturnMap,
    /// Pseudo-centre exponent (eq. 10); `f32::INFINITY` for the `center` map.
    pub k: f32,
    /// NACC: the random strength field its particles start from (`None`: every particle at α0).
    pub strength: Option<crate::sim::strength::Sampler>,
    /// NACC: crack-band length ℓ (m), the cell size the softening law is calibrated at.
    pub crack_band: Option<f32>,
    /// NACC: the factor on softening (α-raising) increments, dx / ℓ with a crack band, else 1.
    /// Softening localises into a band one cell wide, so a band of width dx must soften ℓ/dx as
    /// far per unit strain to dissipate the same energy per crack area (Bažant and Oh 1983).
    /// Set by [`SimConfig::resolve`], which knows dx.
    pub softening_scale: f32,
}

/// k for the shaders: negative stands for ∞ (WGSL has no portable infinity).
pub fn shader_k(k: f32) -> f32 {
    if k.is_finite() {
        k
    } else {
        -1.0
    }
}

impl MaterialParams {
    /// The material's `extra` vec4 as the shaders read it (`Material.extra` in `models.wgsl`):
    /// the pseudo-centre k, the Drucker–Prager friction coefficient, NACC's softening scale
    /// and a free slot. A model with a parameter of its own packs it here, beside its other
    /// parameters, so adding it does not touch the GPU layout.
    pub fn shader_extras(&self) -> [f32; 4] {
        [shader_k(self.k), self.dp_alpha, self.softening_scale, 0.0]
    }
}

/// Lamé λ and μ from Young's modulus and Poisson's ratio.
pub fn lame(youngs: f32, nu: f32) -> (f32, f32) {
    let e = youngs as f64;
    let nu = nu as f64;
    let lambda = e * nu / ((1.0 + nu) * (1.0 - 2.0 * nu));
    let mu = e / (2.0 * (1.0 + nu));
    (lambda as f32, mu as f32)
}

/// Critical-state slope M of Cam-Clay from a friction angle (triaxial compression:
/// M = 6 sinφ / (3 − sinφ)).
pub fn friction_angle_to_m(friction_angle_deg: f32) -> f32 {
    let s = (friction_angle_deg as f64).to_radians().sin();
    (6.0 * s / (3.0 - s)) as f32
}

/// Drucker–Prager cone coefficient from a friction angle (Klár et al. 2016, eq. 27).
pub fn friction_angle_to_dp_alpha(friction_angle_deg: f32) -> f32 {
    let s = (friction_angle_deg as f64).to_radians().sin();
    ((2.0f64 / 3.0).sqrt() * 2.0 * s / (3.0 - s)) as f32
}

impl MaterialParams {
    /// The plastic state a particle of this material starts with ([`ModelKind::initial_plastic`]).
    pub fn initial_plastic(&self) -> f32 {
        self.model.initial_plastic(self.alpha0)
    }

    /// The plastic state a particle of this material starts with at rest position `x`: with a
    /// strength field, NACC's α0 scaled so the yield surface is the field's factor times the
    /// table's there ([`crate::sim::strength`]).
    pub fn initial_plastic_at(&self, x: [f32; 3]) -> f32 {
        match (&self.strength, self.model) {
            (Some(field), ModelKind::Nacc) => {
                crate::sim::strength::scaled_alpha0(self.alpha0, self.xi, field.factor(x))
            }
            _ => self.initial_plastic(),
        }
    }

    /// Resolves and validates a material; errors name the material and the field.
    pub fn resolve(m: &MaterialSpec) -> Result<MaterialParams, SimError> {
        let bad = |field: &'static str, message: String| SimError::InvalidMaterial {
            material: m.name.clone(),
            field,
            message,
        };
        if !(m.youngs.is_finite() && m.youngs > 0.0) {
            return Err(bad("E", format!("must be a positive modulus in Pa, got {}", m.youngs)));
        }
        if !(m.nu.is_finite() && m.nu > -1.0 && m.nu < 0.5) {
            return Err(bad("nu", format!("must be in (-1, 0.5), got {}", m.nu)));
        }
        if !(m.rho.is_finite() && m.rho > 0.0) {
            return Err(bad("rho", format!("must be a positive density in kg/m³, got {}", m.rho)));
        }
        let (lambda, mu) = lame(m.youngs, m.nu);
        let bulk = lambda + 2.0 * mu / 3.0;
        let alpha0 = m.alpha0.unwrap_or(DEFAULT_ALPHA0);
        let beta = m.beta.unwrap_or(DEFAULT_BETA);
        let xi = m.xi.unwrap_or(DEFAULT_XI);
        let slope = match (m.m, m.friction_angle_deg) {
            (Some(v), _) => v,
            (None, Some(phi)) if m.model == ModelKind::Nacc => friction_angle_to_m(phi),
            _ => DEFAULT_M,
        };
        let phi = m.friction_angle_deg.unwrap_or(DEFAULT_FRICTION_ANGLE_DEG);
        if !alpha0.is_finite() {
            return Err(bad("alpha0", format!("must be finite, got {alpha0}")));
        }
        if !(beta.is_finite() && beta >= 0.0) {
            return Err(bad("beta", format!("must be ≥ 0, got {beta}")));
        }
        if !(xi.is_finite() && xi >= 0.0) {
            return Err(bad("xi", format!("must be ≥ 0, got {xi}")));
        }
        if !(slope.is_finite() && slope > 0.0) {
            return Err(bad("M", format!("must be positive, got {slope}")));
        }
        if !(phi.is_finite() && phi > 0.0 && phi < 90.0) {
            return Err(bad("friction_angle_deg", format!("must be in (0, 90) degrees, got {phi}")));
        }
        let k = match m.return_map {
            ReturnMap::Center => f32::INFINITY,
            _ => m.k,
        };
        if k.is_nan() || k <= 0.0 {
            return Err(bad("k", format!("must be positive (or inf), got {}", m.k)));
        }
        if let Some(l) = m.crack_band {
            if m.model != ModelKind::Nacc {
                return Err(bad("crack_band", "a crack band needs model = \"nacc\"".into()));
            }
            if !(l.is_finite() && l > 0.0) {
                return Err(bad("crack_band", format!("must be a positive length in m, got {l}")));
            }
        }
        if let Some(f) = m.strength {
            if m.model != ModelKind::Nacc {
                return Err(bad("weibull_modulus", "a strength field needs model = \"nacc\"".into()));
            }
            if !(f.modulus.is_finite() && f.modulus > 0.0) {
                return Err(bad("weibull_modulus", format!("must be a positive Weibull modulus, got {}", f.modulus)));
            }
            if !(f.length.is_finite() && f.length > 0.0) {
                return Err(bad("flaw_length", format!("must be a positive length in m, got {}", f.length)));
            }
        }
        Ok(MaterialParams {
            name: m.name.clone(),
            model: m.model,
            youngs: m.youngs,
            nu: m.nu,
            rho: m.rho,
            lambda,
            mu,
            bulk,
            alpha0,
            beta,
            xi,
            m: slope,
            dp_alpha: friction_angle_to_dp_alpha(phi),
            return_map: m.return_map,
            k,
            strength: m.strength.map(crate::sim::strength::Sampler::new),
            crack_band: m.crack_band,
            softening_scale: 1.0,
        })
    }

    /// Dilatational (P) wave speed √((λ+2μ)/ρ), the elastic limit on the substep.
    pub fn wave_speed(&self) -> f64 {
        ((self.lambda as f64 + 2.0 * self.mu as f64) / self.rho as f64).sqrt()
    }
}

/// How many cells deep a scene's domain walls act.
pub const DEFAULT_WALL_CELLS: u32 = 2;

/// What a collider is, in world space at time 0.
#[derive(Debug, Clone, PartialEq)]
pub enum ColliderShape {
    /// The half-space z < height (normal +Z).
    Ground {
        height: f32,
    },
    /// The six walls of the domain box, normals pointing inwards: every node closer than `cells`
    /// cells to a face ([`DEFAULT_WALL_CELLS`] for scenes; the peers' MLS-MPM uses `bound = 3`).
    Walls {
        cells: u32,
    },
    Sphere {
        center: [f32; 3],
        radius: f32,
    },
    /// A box, `half_size` along its own axes, which `rotation` (`[w, x, y, z]`) turns from the
    /// world's (blades are thin boxes).
    Box {
        center: [f32; 3],
        half_size: [f32; 3],
        rotation: [f32; 4],
    },
    /// A triangle mesh as a narrow-band signed distance field ([`crate::sim::mesh_sdf`]).
    Mesh(std::sync::Arc<crate::sim::mesh_sdf::MeshCollider>),
}

impl ColliderShape {
    /// An axis-aligned box.
    pub fn aligned_box(center: [f32; 3], half_size: [f32; 3]) -> ColliderShape {
        ColliderShape::Box { center, half_size, rotation: [1.0, 0.0, 0.0, 0.0] }
    }

    /// The point rotations turn about (the centre; none for the ground and walls).
    pub fn pivot(&self) -> [f64; 3] {
        match self {
            ColliderShape::Sphere { center, .. } | ColliderShape::Box { center, .. } => center.map(|c| c as f64),
            ColliderShape::Mesh(m) => m.pivot,
            ColliderShape::Ground { .. } | ColliderShape::Walls { .. } => [0.0; 3],
        }
    }

    /// The radius of a sphere about the pivot that holds the shape at rest (infinite for the
    /// ground and walls): bounds the speed of a spinning collider's surface.
    pub fn reach(&self) -> f64 {
        match self {
            ColliderShape::Sphere { radius, .. } => *radius as f64,
            ColliderShape::Box { half_size, .. } => half_size.iter().map(|h| (*h as f64).powi(2)).sum::<f64>().sqrt(),
            ColliderShape::Mesh(m) => m.reach,
            ColliderShape::Ground { .. } | ColliderShape::Walls { .. } => f64::INFINITY,
        }
    }

    /// The shape as the grid can resolve it. A collider acts on grid nodes, so a box thinner
    /// than a cell on some axis, or a sphere of radius under half a cell's diagonal, can sit
    /// between nodes and touch none: a blade would pass through the material unseen. Those are
    /// widened to the smallest size that always holds a node (half-size dx/2, radius √3/2 dx).
    /// Meshes get the same minimum thickness in their field ([`crate::sim::mesh_sdf`]).
    pub fn resolved_on_grid(&self, dx: f32) -> ColliderShape {
        match self {
            ColliderShape::Box { center, half_size, rotation } => ColliderShape::Box {
                center: *center,
                half_size: half_size.map(|h| h.max(0.5 * dx)),
                rotation: *rotation,
            },
            ColliderShape::Sphere { center, radius } => {
                ColliderShape::Sphere { center: *center, radius: radius.max(0.5 * 3f32.sqrt() * dx) }
            }
            other => other.clone(),
        }
    }
}

pub use crate::sim::motion::{Keyframe, Motion, Pose};

#[derive(Debug, Clone, PartialEq)]
pub struct ColliderParams {
    pub shape: ColliderShape,
    pub mode: BoundaryMode,
    /// Coulomb friction coefficient of the tangential velocity.
    pub friction: f32,
    pub motion: Motion,
}

impl ColliderParams {
    /// Whether the collider moves (a path, a velocity or spin, or a deforming mesh): it can
    /// then add energy to the material.
    pub fn moves(&self) -> bool {
        self.motion.is_moving() || matches!(&self.shape, ColliderShape::Mesh(m) if m.is_deforming())
    }

    /// A collider with its friction checked (finite, ≥ 0); `index` names it in errors.
    pub fn new(
        shape: ColliderShape,
        mode: BoundaryMode,
        friction: f32,
        motion: Motion,
        index: usize,
    ) -> Result<ColliderParams, SimError> {
        if !(friction.is_finite() && friction >= 0.0) {
            return Err(SimError::InvalidConfig {
                field: "colliders.friction",
                message: format!("collider {index}: must be ≥ 0, got {friction}"),
            });
        }
        Ok(ColliderParams { shape, mode, friction, motion })
    }
}

/// Past this many substeps per frame a run is refused unless forced (a frame at 1e6 substeps
/// of 100k particles is hours on a laptop).
pub const MAX_SUBSTEPS_PER_FRAME: f64 = 1e6;

/// What sets the substep.
#[derive(Debug, Clone, PartialEq)]
pub enum SubstepLimit {
    /// `simulation.substep` as given.
    Fixed,
    /// Nothing is faster than a frame.
    Frame,
    /// `simulation.max_substep` (CFL would allow more).
    Cap,
    /// The elastic wave of the stiffest material present.
    Material { name: String, wave_speed: f64 },
    /// The fastest particle or kinematic collider crossing a CFL fraction of a cell.
    Speed { speed: f64 },
}

/// A run's substep and how many a frame takes.
#[derive(Debug, Clone, PartialEq)]
pub struct SubstepCost {
    pub dt: f64,
    pub per_frame: f64,
    pub limit: SubstepLimit,
}

impl SubstepCost {
    /// "dt 1.2e-5 s, set by material `jelly` (wave speed 80 m/s at dx 0.02 m)".
    pub fn describe(&self, dx: f32) -> String {
        let by = match &self.limit {
            SubstepLimit::Fixed => "fixed by `simulation.substep`".to_string(),
            SubstepLimit::Frame => "one per frame: nothing is faster".to_string(),
            SubstepLimit::Cap => "capped by `simulation.max_substep` (the CFL step is longer)".to_string(),
            SubstepLimit::Material { name, wave_speed } => {
                format!("set by material `{name}` (elastic wave {wave_speed:.3e} m/s at dx {dx} m)")
            }
            SubstepLimit::Speed { speed } => {
                format!("set by the fastest collider or particle ({speed:.3e} m/s at dx {dx} m)")
            }
        };
        format!("dt {:.3e} s, {by}", self.dt)
    }
}

/// Grid and time-stepping settings as given; [`SimConfig::resolve`] fills in what is left out.
#[derive(Debug, Clone, PartialEq)]
pub struct SimSettings {
    pub dx: Option<f32>,
    pub domain_min: Option<[f32; 3]>,
    pub domain_max: Option<[f32; 3]>,
    pub gravity: [f32; 3],
    pub fps: f32,
    pub frames: u32,
    pub cfl: f32,
    pub substep: Option<f32>,
    /// Upper bound on the automatic substep (the paper's Δt_step of Table A1).
    pub max_substep: Option<f32>,
    pub deterministic: bool,
    /// Also integrate the total deformation gradient (for `[render] deform = "total"`).
    pub track_total_deformation: bool,
}

#[derive(Debug, Clone, PartialEq)]
pub struct SimConfig {
    pub dx: f32,
    pub domain_min: [f32; 3],
    pub domain_max: [f32; 3],
    pub gravity: [f32; 3],
    pub fps: f32,
    pub frames: u32,
    pub cfl: f32,
    pub fixed_substep: Option<f32>,
    /// Upper bound on the automatic substep; `None`: CFL and the frame only.
    pub max_substep: Option<f32>,
    pub materials: Vec<MaterialParams>,
    pub colliders: Vec<ColliderParams>,
    pub deterministic: bool,
    /// Integrate the total deformation gradient F = F^E F^P beside F^E, so frames carry it
    /// ([`crate::sim::total_deformation`]); off unless a scene deforms its Gaussians by F.
    pub track_total_deformation: bool,
}

impl SimConfig {
    /// The plastic state a particle of `material` starts with: α0 for NACC, 0 otherwise.
    pub fn initial_plastic(&self, material: u32) -> f32 {
        self.materials.get(material as usize).map_or(0.0, MaterialParams::initial_plastic)
    }

    /// Every particle's initial plastic state, from its material and rest position (a strength
    /// field varies it in space; see [`MaterialParams::initial_plastic_at`]).
    pub fn initial_plastic_of(&self, setup: &crate::sim::frames::ParticleSetup) -> Vec<f32> {
        setup
            .material_ids
            .iter()
            .zip(&setup.positions)
            .map(|(&m, &x)| self.materials.get(m as usize).map_or(0.0, |mat| mat.initial_plastic_at(x)))
            .collect()
    }

    /// Resolves the settings for these particles. Without `dx` the grid spacing follows the
    /// particles' volume at 8 per cell; without a domain it is the particles' and colliders'
    /// bounds plus a margin (the grid is sparse, so a generous domain costs nothing).
    pub fn resolve(
        sim: &SimSettings,
        materials: Vec<MaterialParams>,
        mut colliders: Vec<ColliderParams>,
        setup: &ParticleSetup,
    ) -> Result<SimConfig, SimError> {
        validate_setup(setup, materials.len())?;
        let mut materials = materials;
        let dx = match sim.dx {
            Some(dx) => dx,
            None => {
                let mean: f64 = setup.volumes.iter().map(|&v| v as f64).sum::<f64>() / setup.len().max(1) as f64;
                (2.0 * mean.cbrt()) as f32
            }
        };
        if !(dx.is_finite() && dx > 0.0) {
            return Err(SimError::InvalidConfig {
                field: "simulation.dx",
                message: format!("must be positive, got {dx}"),
            });
        }
        for m in &mut materials {
            m.softening_scale = m.crack_band.map_or(1.0, |band| dx / band);
        }
        for c in &mut colliders {
            c.shape = c.shape.resolved_on_grid(dx);
            if let ColliderShape::Mesh(m) = &c.shape {
                c.shape = ColliderShape::Mesh(std::sync::Arc::new(m.with_grid(dx as f64)));
            }
        }
        let (mut lo, mut hi) = bounds(&setup.positions);
        for c in &colliders {
            match &c.shape {
                ColliderShape::Ground { height } => {
                    lo[2] = lo[2].min(*height);
                }
                ColliderShape::Sphere { center, .. } | ColliderShape::Box { center, .. } => {
                    for a in 0..3 {
                        lo[a] = lo[a].min(center[a]);
                        hi[a] = hi[a].max(center[a]);
                    }
                }
                ColliderShape::Mesh(m) => {
                    for a in 0..3 {
                        lo[a] = lo[a].min(m.pivot[a] as f32);
                        hi[a] = hi[a].max(m.pivot[a] as f32);
                    }
                }
                ColliderShape::Walls { .. } => {}
            }
        }
        let (auto_min, auto_max) = default_domain(lo, hi, dx, sim.gravity, &setup.velocities);
        let domain_min = sim.domain_min.unwrap_or(auto_min);
        let domain_max = sim.domain_max.unwrap_or(auto_max);
        if (0..3).any(|a| domain_max[a] - domain_min[a] < 4.0 * dx) {
            return Err(SimError::InvalidConfig {
                field: "simulation.domain_max",
                message: format!("domain must span at least 4 cells of dx = {dx} on every axis"),
            });
        }
        let config = SimConfig {
            dx,
            domain_min,
            domain_max,
            gravity: sim.gravity,
            fps: sim.fps,
            frames: sim.frames,
            cfl: sim.cfl,
            fixed_substep: sim.substep,
            max_substep: sim.max_substep,
            materials,
            colliders,
            deterministic: sim.deterministic,
            track_total_deformation: sim.track_total_deformation,
        };
        config.check_substep()?;
        Ok(config)
    }

    /// The stiffest material present (largest wave speed) among `used`, with its speed.
    pub fn stiffest(&self, used: &[bool]) -> Option<(usize, f64)> {
        self.materials
            .iter()
            .enumerate()
            .filter(|(i, _)| used.get(*i).copied().unwrap_or(true))
            .map(|(i, m)| (i, m.wave_speed()))
            .max_by(|a, b| a.1.total_cmp(&b.1))
    }

    /// The elastic substep bound dx / c (Courant number 1) of the stiffest material.
    pub fn elastic_bound(&self, used: &[bool]) -> Option<(usize, f64)> {
        self.stiffest(used).map(|(i, c)| (i, self.dx as f64 / c))
    }

    /// Refuses a fixed substep beyond the elastic stability bound.
    pub fn check_substep(&self) -> Result<(), SimError> {
        if let (Some(dt), Some((i, bound))) = (self.fixed_substep, self.elastic_bound(&[])) {
            if dt as f64 > bound {
                return Err(SimError::SubstepTooLarge {
                    requested: dt as f64,
                    stable: bound,
                    material: self.materials[i].name.clone(),
                    wave_speed: self.materials[i].wave_speed(),
                });
            }
        }
        Ok(())
    }

    /// Automatic substep for the whole run (pricing): CFL on the elastic wave of the stiffest
    /// material present, on the fastest particle and on the fastest collider anywhere on its
    /// path, never longer than a frame.
    pub fn auto_substep(&self, used: &[bool], max_speed: f64) -> f64 {
        self.substep_for(used, max_speed, self.max_collider_speed())
    }

    /// The automatic substep the solvers take in frame `frame` (0-based): as [`Self::auto_substep`]
    /// but with the colliders' speed in that frame only ([`Self::collider_speed_in_frame`]), so a
    /// bullet that has left the domain no longer shortens every later substep. CPU and GPU
    /// both use the frame's window, so they choose the same substeps.
    pub fn auto_substep_in_frame(&self, used: &[bool], max_speed: f64, frame: u32) -> f64 {
        self.substep_for(used, max_speed, self.collider_speed_in_frame(frame))
    }

    /// Largest speed of a moving collider during frame `frame` (the window between its start
    /// and end), among those whose swept bounds reach the domain then: one wholly outside
    /// touches no node and no particle, so its speed cannot make a substep unstable.
    pub fn collider_speed_in_frame(&self, frame: u32) -> f64 {
        let d = self.frame_duration();
        let (t0, t1) = (frame as f64 * d, (frame as f64 + 1.0) * d);
        self.colliders
            .iter()
            .filter(|c| c.moves() && self.reaches_domain(c, t0, t1))
            .map(|c| {
                let deform = if let ColliderShape::Mesh(m) = &c.shape { m.max_vertex_speed() } else { 0.0 };
                c.motion.max_speed_between(t0, t1, c.shape.reach()) + deform
            })
            .fold(0.0, f64::max)
    }

    /// Whether collider `c`, moving from `t0` to `t1`, overlaps the domain (grown by a cell) at
    /// any time between; unbounded shapes (ground, walls) always do.
    fn reaches_domain(&self, c: &ColliderParams, t0: f64, t1: f64) -> bool {
        // Any orientation of the shape lies within its reach of the pivot.
        let reach = c.shape.reach();
        if !reach.is_finite() {
            return true;
        }
        let pivot = c.shape.pivot();
        let corners = c.motion.corners_between(t0, t1);
        let dx = self.dx as f64;
        (0..3).all(|a| {
            let (lo, hi) = corners.iter().fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), o| {
                let x = pivot[a] + o[a];
                (lo.min(x), hi.max(x))
            });
            lo - reach <= self.domain_max[a] as f64 + dx && hi + reach >= self.domain_min[a] as f64 - dx
        })
    }

    fn substep_for(&self, used: &[bool], max_speed: f64, collider_speed: f64) -> f64 {
        let dx = self.dx as f64;
        let cfl = self.cfl as f64;
        let frame = 1.0 / self.fps as f64;
        let wave = self.stiffest(used).map_or(0.0, |(_, c)| c);
        let mut dt = self.max_substep.map_or(frame, |m| frame.min(m as f64));
        if wave > 0.0 {
            dt = dt.min(cfl * dx / wave);
        }
        // A kinematic collider must not cross more than a CFL fraction of a cell per substep either.
        let fastest = max_speed.max(collider_speed);
        if fastest > 0.0 {
            dt = dt.min(cfl * dx / fastest);
        }
        dt
    }

    /// The automatic (or fixed) substep, how many a frame takes, and what sets it, so a run's
    /// cost is known before it is paid.
    pub fn substep_cost(&self, used: &[bool], max_speed: f64) -> SubstepCost {
        let frame = 1.0 / self.fps as f64;
        let (dt, limit) = match self.fixed_substep {
            Some(dt) => (dt as f64, SubstepLimit::Fixed),
            None => {
                let dt = self.auto_substep(used, max_speed);
                let speed = max_speed.max(self.max_collider_speed());
                let wave = self.stiffest(used);
                let capped = self.max_substep.is_some_and(|m| dt >= m as f64);
                let limit = if dt >= frame {
                    SubstepLimit::Frame
                } else if capped {
                    SubstepLimit::Cap
                } else if wave.is_some_and(|(_, c)| c >= speed) {
                    let (index, wave_speed) = wave.unwrap_or((0, 0.0));
                    SubstepLimit::Material { name: self.materials[index].name.clone(), wave_speed }
                } else {
                    SubstepLimit::Speed { speed }
                };
                (dt, limit)
            }
        };
        SubstepCost { dt, per_frame: (frame / dt).ceil(), limit }
    }

    /// [`SimConfig::substep_cost`], refused past [`MAX_SUBSTEPS_PER_FRAME`] with the cause and the fix.
    pub fn check_cost(&self, used: &[bool], max_speed: f64) -> Result<SubstepCost, SimError> {
        let cost = self.substep_cost(used, max_speed);
        if cost.per_frame.is_finite() && cost.per_frame <= MAX_SUBSTEPS_PER_FRAME {
            return Ok(cost);
        }
        let fix = match &cost.limit {
            SubstepLimit::Material { name, .. } => format!("lower material `{name}`'s E or raise its rho, or raise dx"),
            SubstepLimit::Speed { .. } => "slow the fastest collider or particle, or raise dx".into(),
            SubstepLimit::Fixed => "raise `simulation.substep`".into(),
            SubstepLimit::Frame => "lower `simulation.fps`".into(),
            SubstepLimit::Cap => "raise `simulation.max_substep`".into(),
        };
        Err(SimError::TooManySubsteps {
            per_frame: cost.per_frame,
            limit: MAX_SUBSTEPS_PER_FRAME,
            cause: cost.describe(self.dx),
            fix,
        })
    }

    /// Largest speed any kinematic collider's surface reaches on its path (a spinning one's
    /// rim included; a deforming mesh's vertices too).
    pub fn max_collider_speed(&self) -> f64 {
        self.colliders
            .iter()
            .map(|c| {
                let deform = if let ColliderShape::Mesh(m) = &c.shape { m.max_vertex_speed() } else { 0.0 };
                let reach = c.shape.reach();
                let rigid = if reach.is_finite() { c.motion.max_speed(reach) } else { c.motion.max_speed(0.0) };
                rigid + deform
            })
            .fold(0.0, f64::max)
    }

    pub fn frame_duration(&self) -> f64 {
        1.0 / self.fps as f64
    }
}

/// Rise room is capped at this many margins, so one wild velocity cannot make the GPU's dense
/// block table huge; a bake whose particles still leave says so in its report.
const MAX_RISE_MARGINS: f32 = 32.0;

/// The default domain: the particles' and colliders' bounds (`lo`, `hi`) plus a margin of
/// max(extent, 16 dx) on every side, and on the side against gravity also the highest the
/// fastest particle's kinetic energy can lift it (|v|² / 2|g|). Without that room a body that
/// bounces rises through the top and freezes there (a particle that leaves the domain is frozen),
/// which once read as a fracture; the margin alone shrinks with dx. Only the faces against
/// gravity move, so the grid's origin (and every result that does not reach the top) stays put.
fn default_domain(
    lo: [f32; 3],
    hi: [f32; 3],
    dx: f32,
    gravity: [f32; 3],
    velocities: &[[f32; 3]],
) -> ([f32; 3], [f32; 3]) {
    let extent = (0..3).map(|a| hi[a] - lo[a]).fold(0.0f32, f32::max);
    let margin = extent.max(16.0 * dx);
    let g = gravity.iter().map(|c| c * c).sum::<f32>().sqrt();
    let speed2 = velocities.iter().map(|v| v.iter().map(|c| c * c).sum::<f32>()).fold(0.0f32, f32::max);
    let rise = if g > 0.0 && speed2.is_finite() { (speed2 / (2.0 * g)).min(MAX_RISE_MARGINS * margin) } else { 0.0 };
    let mut min = lo.map(|c| c - margin);
    let mut max = hi.map(|c| c + margin);
    for a in 0..3 {
        // The unit "up" vector's component on this axis: −g_a / |g|.
        let up = if g > 0.0 { -gravity[a] / g } else { 0.0 };
        if up > 0.0 {
            max[a] += rise * up;
        } else if up < 0.0 {
            min[a] += rise * up;
        }
    }
    (min, max)
}

fn bounds(points: &[[f32; 3]]) -> ([f32; 3], [f32; 3]) {
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for p in points {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    if points.is_empty() {
        return ([0.0; 3], [0.0; 3]);
    }
    (lo, hi)
}

/// Checks array lengths, finiteness and material indices of a setup.
pub fn validate_setup(setup: &ParticleSetup, materials: usize) -> Result<(), SimError> {
    let n = setup.len();
    if setup.velocities.len() != n || setup.volumes.len() != n || setup.material_ids.len() != n {
        return Err(SimError::InvalidSetup(format!(
            "array lengths differ: {} positions, {} velocities, {} volumes, {} material ids",
            n,
            setup.velocities.len(),
            setup.volumes.len(),
            setup.material_ids.len()
        )));
    }
    if let Some(i) = setup.material_ids.iter().position(|&m| m as usize >= materials) {
        return Err(SimError::InvalidSetup(format!(
            "particle {i} has material index {} but the scene defines {materials} material(s)",
            setup.material_ids[i]
        )));
    }
    if let Some(i) = setup.positions.iter().chain(&setup.velocities).position(|p| p.iter().any(|c| !c.is_finite())) {
        return Err(SimError::InvalidSetup(format!("non-finite position or velocity at entry {}", i % n.max(1))));
    }
    if let Some(i) = setup.volumes.iter().position(|&v| !(v.is_finite() && v > 0.0)) {
        return Err(SimError::InvalidSetup(format!("particle {i} has volume {} (must be > 0)", setup.volumes[i])));
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_model_has_its_code_and_scene_name() {
        for (i, kind) in ModelKind::ALL.iter().enumerate() {
            assert_eq!(kind.code() as usize, i);
            assert_eq!(serde_json::to_string(kind).unwrap(), format!("\"{}\"", kind.name()));
        }
    }

    fn setup() -> ParticleSetup {
        ParticleSetup {
            positions: vec![[0.0; 3], [0.1, 0.1, 0.1]],
            velocities: vec![[0.0; 3]; 2],
            volumes: vec![1e-6; 2],
            material_ids: vec![0, 1],
        }
    }

    fn settings() -> SimSettings {
        SimSettings {
            dx: Some(0.02),
            domain_min: None,
            domain_max: None,
            gravity: [0.0, 0.0, -9.81],
            fps: 30.0,
            frames: 10,
            cfl: 0.4,
            substep: None,
            max_substep: None,
            deterministic: false,
            track_total_deformation: false,
        }
    }

    /// The default box holds what the particles' energy can reach: a body moving at 8 m/s can
    /// rise 8² / 2g = 3.26 m, so the top is that far above the bounds plus the margin, while the
    /// other faces (and so the grid's origin) stay where the margin alone puts them.
    #[test]
    fn the_default_domain_holds_a_bounce_against_gravity() {
        let (lo, hi) = ([-0.1, -0.1, 0.0], [0.1, 0.1, 0.2]);
        let margin = 0.2f32.max(16.0 * 0.01);
        let still = default_domain(lo, hi, 0.01, [0.0, 0.0, -9.81], &[[0.0; 3]]);
        assert_eq!(still, (lo.map(|c| c - margin), hi.map(|c| c + margin)));
        let (min, max) = default_domain(lo, hi, 0.01, [0.0, 0.0, -9.81], &[[0.0; 3], [0.0, 0.0, -8.0]]);
        assert_eq!(min, still.0, "the origin must not move");
        let rise = 64.0 / (2.0 * 9.81);
        assert!((max[2] - (hi[2] + margin + rise)).abs() < 1e-5, "{max:?}");
        assert_eq!((max[0], max[1]), (still.1[0], still.1[1]));
        // Gravity along +x: the room opens towards −x.
        let (min, max) = default_domain(lo, hi, 0.01, [9.81, 0.0, 0.0], &[[3.0, 4.0, 0.0]]);
        assert!((min[0] - (lo[0] - margin - 25.0 / 19.62)).abs() < 1e-5 && max == still.1, "{min:?} {max:?}");
        // No gravity: nothing to bounce against; a wild speed is capped at 32 margins.
        assert_eq!(default_domain(lo, hi, 0.01, [0.0; 3], &[[0.0, 0.0, 50.0]]), still);
        let (_, max) = default_domain(lo, hi, 0.01, [0.0, 0.0, -9.81], &[[1e4, 0.0, 0.0]]);
        assert!((max[2] - (still.1[2] + MAX_RISE_MARGINS * margin)).abs() < 1e-3, "{max:?}");
    }

    /// A crack band's softening scale is dx / ℓ, set where dx is known; without one it is 1.
    #[test]
    fn a_crack_band_scales_softening_by_dx_over_its_length() {
        let banded =
            MaterialSpec { crack_band: Some(0.004), ..MaterialSpec::new("melon", ModelKind::Nacc, 2000.0, 0.38, 2.0) };
        let plain = MaterialSpec::new("jelly", ModelKind::Nacc, 2000.0, 0.45, 2.0);
        let materials = vec![MaterialParams::resolve(&banded).unwrap(), MaterialParams::resolve(&plain).unwrap()];
        assert_eq!(materials[0].softening_scale, 1.0, "unscaled until the grid is known");
        let c = SimConfig::resolve(&settings(), materials, Vec::new(), &setup()).unwrap();
        assert!((c.materials[0].softening_scale - 5.0).abs() < 1e-6, "{}", c.materials[0].softening_scale);
        assert_eq!(c.materials[1].softening_scale, 1.0);
        assert_eq!(c.materials[0].shader_extras()[2], c.materials[0].softening_scale);
        let sand = MaterialSpec {
            crack_band: Some(0.004),
            ..MaterialSpec::new("sand", ModelKind::DruckerPrager, 3.5e5, 0.3, 1600.0)
        };
        let err = MaterialParams::resolve(&sand).unwrap_err().to_string();
        assert!(err.contains("crack_band") && err.contains("sand"), "{err}");
    }

    #[test]
    fn resolves_materials_colliders_and_domain() {
        let jelly = MaterialSpec {
            friction_angle_deg: Some(40.0),
            return_map: ReturnMap::Center,
            ..MaterialSpec::new("jelly", ModelKind::Nacc, 2000.0, 0.45, 1000.0)
        };
        let sand = MaterialSpec::new("sand", ModelKind::DruckerPrager, 3.5e5, 0.3, 1600.0);
        let materials = vec![MaterialParams::resolve(&jelly).unwrap(), MaterialParams::resolve(&sand).unwrap()];
        let blade_path = vec![vec![0.0, 0.0, 0.0, 0.3], vec![0.5, 0.0, 0.0, -0.1]];
        let colliders = vec![
            ColliderParams::new(ColliderShape::Ground { height: -0.5 }, BoundaryMode::Slip, 0.5, Motion::Static, 0)
                .unwrap(),
            ColliderParams::new(
                ColliderShape::aligned_box([0.0, 0.0, 0.3], [0.2, 0.001, 0.05]),
                BoundaryMode::Sticky,
                0.0,
                Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&blade_path), 1).unwrap(),
                1,
            )
            .unwrap(),
        ];
        let c = SimConfig::resolve(&settings(), materials, colliders, &setup()).unwrap();
        let j = &c.materials[0];
        let (l, m) = (2000.0 * 0.45 / (1.45 * 0.1), 2000.0 / 2.9);
        assert!((j.lambda - l).abs() < 1e-2 && (j.mu - m).abs() < 1e-3);
        assert!((j.bulk - (l + 2.0 * m / 3.0)).abs() < 1e-2);
        // M = 6 sin φ / (3 − sin φ) at φ = 40°.
        let s = 40f32.to_radians().sin();
        assert!((j.m - 6.0 * s / (3.0 - s)).abs() < 1e-5);
        assert!(j.k.is_infinite() && j.alpha0 == DEFAULT_ALPHA0);
        assert!(matches!(c.colliders[1].motion, Motion::Keyframes(_)));
        // 0.4 m in 0.5 s.
        assert!((c.max_collider_speed() - 0.8).abs() < 1e-6);
        let (v, _) = c.colliders[1].motion.velocity_at(0.25);
        assert!((v[2] + 0.8).abs() < 1e-6);
        assert!(c.domain_min[2] <= -0.5, "domain must include the ground");
        assert!((c.frame_duration() - 1.0 / 30.0).abs() < 1e-9);
    }

    /// A bullet counts for the substep only in the frames its path reaches the domain; a
    /// keyframed one only at the speed of the segments in that frame.
    #[test]
    fn a_collider_sets_the_substep_only_while_it_can_reach_the_domain() {
        let jelly = MaterialParams::resolve(&MaterialSpec::new("jelly", ModelKind::Nacc, 2e4, 0.45, 1000.0)).unwrap();
        let sphere = |motion| ColliderParams {
            shape: ColliderShape::Sphere { center: [0.0, 0.0, 0.0], radius: 0.02 },
            mode: BoundaryMode::Sticky,
            friction: 0.0,
            motion,
        };
        let mut s = settings();
        (s.domain_min, s.domain_max) = (Some([-0.1; 3]), Some([0.5; 3]));
        // 15 m/s along +x at 30 fps: 0.5 m per frame. Frame 0 ends at x = 0.5 (inside), frame 1
        // starts there (still within a cell of the face), frame 2 starts at 1.0 (outside).
        let bullet = sphere(Motion::translating([15.0, 0.0, 0.0]));
        let c = SimConfig::resolve(&s, vec![jelly.clone(), jelly.clone()], vec![bullet], &setup()).unwrap();
        assert_eq!(c.collider_speed_in_frame(0), 15.0);
        assert_eq!(c.collider_speed_in_frame(1), 15.0);
        assert_eq!(c.collider_speed_in_frame(2), 0.0);
        assert_eq!(c.max_collider_speed(), 15.0, "the price keeps the whole path");
        let used = [true, true];
        let wave = c.materials[0].wave_speed();
        assert!((c.auto_substep_in_frame(&used, 0.0, 0) - 0.4 * 0.02 / 15.0).abs() < 1e-9);
        assert!((c.auto_substep_in_frame(&used, 0.0, 2) - 0.4 * 0.02 / wave).abs() < 1e-9);
        // Keyframes: 3 m/s until t = 0.02 s (in frame 0), held still after.
        let keyed = sphere(Motion::translation_keys(&[[0.0, 0.0, 0.0, 0.0], [0.02, 0.06, 0.0, 0.0]]));
        let c = SimConfig::resolve(&s, vec![jelly.clone(), jelly], vec![keyed], &setup()).unwrap();
        assert!((c.collider_speed_in_frame(0) - 3.0).abs() < 1e-4);
        assert_eq!(c.collider_speed_in_frame(1), 0.0);
    }

    #[test]
    fn errors_name_the_material_and_field() {
        let bad = MaterialSpec::new("jelly", ModelKind::Nacc, 2000.0, 0.5, 1000.0);
        let e = MaterialParams::resolve(&bad).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("jelly") && e.contains("nu"), "{e}");
        let ok = MaterialParams::resolve(&MaterialSpec::new("jelly", ModelKind::Nacc, 2000.0, 0.4, 1000.0)).unwrap();
        let mut s = setup();
        s.material_ids[1] = 7;
        let e = SimConfig::resolve(&settings(), vec![ok], vec![], &s).err().map(|e| e.to_string()).unwrap_or_default();
        assert!(e.contains("material index 7"), "{e}");
        let rows = vec![vec![0.1, 0.0, 0.0, 0.0], vec![0.1, 1.0, 0.0, 0.0]];
        let e = Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&rows), 3).unwrap_err();
        assert!(e.to_string().contains("collider 3"), "{e}");
    }
}
