//! The host-side MPM core both backends share: energies and momenta of a state, and the
//! energy-growth guard. The backends differ only in how they store particles, so they hand
//! these functions a per-particle view.

use nalgebra::Matrix3;
use rayon::prelude::*;

use std::time::Instant;

use crate::sim::frames::FrameDiagnostics;
use crate::sim::models;
use crate::sim::params::SimConfig;
use crate::sim::SimError;

/// det F bounds of the stability guard, shared by both backends and `shaders/common.wgsl`
/// (a naga test checks the shader's copies).
pub const J_MIN: f32 = 1e-6;
pub const J_MAX: f32 = 1e4;

/// Energy may grow by at most this fraction of the initial total where nothing can add energy.
pub const ENERGY_GROWTH_TOLERANCE: f64 = 0.01;

/// Energies and momenta of a state.
#[derive(Debug, Clone, Copy, Default)]
pub struct Energies {
    pub kinetic: f64,
    pub potential: f64,
    pub elastic: f64,
    pub momentum: [f64; 3],
    pub angular_momentum: [f64; 3],
    pub min_j: f32,
    pub max_j: f32,
}

impl Energies {
    pub fn total(&self) -> f64 {
        self.kinetic + self.potential + self.elastic
    }

    /// A frame's diagnostics: these energies and what the backend counted. Both backends
    /// assemble them here, so the two report the same fields the same way.
    pub fn diagnostics(&self, count: FrameCount) -> FrameDiagnostics {
        FrameDiagnostics {
            frame: count.frame,
            time: count.time,
            substeps: count.substeps,
            dt: count.dt,
            kinetic_energy: self.kinetic,
            potential_energy: self.potential,
            elastic_energy: self.elastic,
            momentum: self.momentum,
            angular_momentum: self.angular_momentum,
            max_speed: count.max_speed,
            min_j: self.min_j,
            max_j: self.max_j,
            active_blocks: count.active_blocks,
            lane_fill: count.lane_fill,
            wall_s: count.started.elapsed().as_secs_f64(),
        }
    }
}

/// What a backend counted over one frame, besides the energies ([`Energies::diagnostics`]).
#[derive(Debug, Clone, Copy)]
pub struct FrameCount {
    /// The frame just finished (1 after the first).
    pub frame: u32,
    /// Simulated time at its end (s).
    pub time: f64,
    pub substeps: u32,
    /// The last substep (s).
    pub dt: f64,
    pub max_speed: f32,
    pub active_blocks: u32,
    /// The share of filled transfer lanes (0 where not counted).
    pub lane_fill: f32,
    /// When the frame's work began (for `wall_s`).
    pub started: Instant,
}

/// One particle as the energy sums need it.
#[derive(Debug, Clone, Copy)]
pub struct ParticleView<'a> {
    pub x: [f32; 3],
    pub v: [f32; 3],
    pub f: &'a [f32; 9],
    pub c: &'a [f32; 9],
    pub mass: f32,
    pub volume0: f32,
    pub material: usize,
}

/// Energies, momenta and det F range of `n` particles (`at(i)` is particle `i`): elastic
/// energies in parallel, the sums sequential, so the result is the same for any thread count.
pub fn energies<'a>(config: &SimConfig, n: usize, at: impl Fn(usize) -> ParticleView<'a> + Sync) -> Energies {
    let g = config.gravity;
    let lo = config.domain_min;
    let elastic: Vec<f64> = (0..n)
        .into_par_iter()
        .map(|i| {
            let p = at(i);
            let mat = &config.materials[p.material];
            models::energy_density(mat, &Matrix3::from_row_slice(p.f)) * p.volume0 as f64
        })
        .collect();
    let d_quadratic = 0.25 * (config.dx as f64).powi(2);
    let mut e = Energies { min_j: f32::INFINITY, max_j: f32::NEG_INFINITY, ..Default::default() };
    for (i, elastic) in elastic.iter().enumerate() {
        let p = at(i);
        let m = p.mass as f64;
        let (x, v) = (p.x, p.v);
        let v2 = (v[0] as f64).powi(2) + (v[1] as f64).powi(2) + (v[2] as f64).powi(2);
        e.kinetic += 0.5 * m * v2;
        // Height above the domain's low corner along −g, so the potential is ≥ 0.
        e.potential -= m * (0..3).map(|a| g[a] as f64 * (x[a] - lo[a]) as f64).sum::<f64>();
        e.elastic += elastic;
        for a in 0..3 {
            e.momentum[a] += m * v[a] as f64;
        }
        let (x, v) = (x.map(|c| c as f64), v.map(|c| c as f64));
        e.angular_momentum[0] += m * (x[1] * v[2] - x[2] * v[1]);
        e.angular_momentum[1] += m * (x[2] * v[0] - x[0] * v[2]);
        e.angular_momentum[2] += m * (x[0] * v[1] - x[1] * v[0]);
        // APIC's affine part carries spin: L_a += m D ε_abc C_cb with D = dx²/4 (quadratic).
        let c = p.c.map(|c| c as f64);
        let md = m * d_quadratic;
        e.angular_momentum[0] += md * (c[7] - c[5]);
        e.angular_momentum[1] += md * (c[2] - c[6]);
        e.angular_momentum[2] += md * (c[3] - c[1]);
        let j = Matrix3::from_row_slice(p.f).determinant();
        e.min_j = e.min_j.min(j);
        e.max_j = e.max_j.max(j);
    }
    if n == 0 {
        e.min_j = 1.0;
        e.max_j = 1.0;
    }
    e
}

/// Stops a run whose total energy grew past [`ENERGY_GROWTH_TOLERANCE`] with nothing adding
/// energy (moving colliders can, so the guard is off with them).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EnergyGuard {
    /// Total energy at the start, the guard's reference.
    pub energy0: f64,
    pub can_grow: bool,
}

impl EnergyGuard {
    pub fn new(config: &SimConfig, energy0: f64) -> Self {
        EnergyGuard { energy0, can_grow: config.colliders.iter().any(|c| c.moves()) }
    }

    /// The most total energy a run may reach (J).
    pub fn limit(&self) -> f64 {
        self.energy0 * (1.0 + ENERGY_GROWTH_TOLERANCE) + 1e-12
    }

    /// `Ok` while `total` is within the limit; else an [`SimError::Unstable`] naming the frame,
    /// the substep and the stiffest material (`count(m)`: particles of material `m`).
    pub fn check(
        &self,
        total: f64,
        (frame, substep): (u32, u32),
        config: &SimConfig,
        used: &[bool],
        count: impl Fn(usize) -> usize,
    ) -> Result<(), SimError> {
        if self.can_grow || total <= self.limit() {
            return Ok(());
        }
        let (m, _) = config.stiffest(used).unwrap_or((0, 0.0));
        Err(SimError::Unstable {
            frame,
            substep,
            material: config.materials.get(m).map(|x| x.name.clone()).unwrap_or_default(),
            particles: count(m),
            cause: format!(
                "total energy grew {:.2} % (from {:.4e} J to {:.4e} J) with nothing adding energy; likely cause: \
                 substep too large for the stiffest material (lower `simulation.cfl` or `substep`)",
                100.0 * (total / self.energy0 - 1.0),
                self.energy0,
                total
            ),
        })
    }
}
