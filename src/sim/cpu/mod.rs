//! The CPU backend: MLS-MPM on a sparse block grid, parallel with rayon, bit-identical run to
//! run (and for any thread count), with stability guards every substep.

pub mod grid;

use std::time::Instant;

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::sim::error::SimError;
use crate::sim::frames::{FrameDiagnostics, FrameState, ParticleSetup};
use crate::sim::models;
use crate::sim::params::{validate_setup, SimConfig};
use crate::sim::state::{Particles, IDENTITY};
use crate::sim::Backend;

use grid::{ParticleBlock, SparseGrid};

/// Energy may grow by at most this fraction of the initial total where nothing can add energy.
pub const ENERGY_GROWTH_TOLERANCE: f64 = 0.01;

pub struct CpuSolver {
    config: SimConfig,
    p: Particles,
    frame: u32,
    time: f64,
    substeps: u64,
    max_speed: f32,
    /// Materials that have particles (only they limit the substep).
    used: Vec<bool>,
    /// Total energy at the start, the reference of the energy-growth guard.
    energy0: f64,
    /// True when moving colliders may add energy (the growth guard is off then).
    energy_can_grow: bool,
    /// Potential + elastic energy of deactivated (escaped) particles: they leave the per-substep
    /// sums of P2G/G2P but stay in [`CpuSolver::energies`], and the two must agree.
    frozen_energy: f64,
    /// Total energy the guard saw after the latest substep.
    substep_energy: f64,
    grid: SparseGrid,
    blocks: Vec<ParticleBlock>,
    keys: Vec<u64>,
}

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
}

impl CpuSolver {
    pub fn new(config: SimConfig, setup: ParticleSetup) -> Result<CpuSolver, SimError> {
        validate_setup(&setup, config.materials.len())?;
        config.check_substep()?;
        for a in 0..3 {
            let cells = ((config.domain_max[a] - config.domain_min[a]) / config.dx).ceil() as i64;
            if cells >= grid::MAX_CELLS {
                return Err(SimError::InvalidConfig {
                    field: "simulation.dx",
                    message: format!("domain spans {cells} cells on axis {a}; at most {} fit", grid::MAX_CELLS - 1),
                });
            }
        }
        if !(config.fps.is_finite() && config.fps > 0.0) {
            return Err(SimError::InvalidConfig { field: "simulation.fps", message: "must be positive".into() });
        }
        let n = setup.len();
        let mut used = vec![false; config.materials.len()];
        for &m in &setup.material_ids {
            used[m as usize] = true;
        }
        let p = Particles {
            x: setup.positions,
            v: setup.velocities,
            f: vec![IDENTITY; n],
            c: vec![[0.0; 9]; n],
            plastic: setup.material_ids.iter().map(|&m| initial_plastic(&config, m)).collect(),
            mass: setup
                .volumes
                .iter()
                .zip(&setup.material_ids)
                .map(|(v, &m)| v * config.materials[m as usize].rho)
                .collect(),
            volume0: setup.volumes,
            material: setup.material_ids,
            id: (0..n as u32).collect(),
            active: vec![1; n],
        };
        let energy_can_grow = config.colliders.iter().any(|c| c.motion.is_moving());
        let max_speed = p.v.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f32::max);
        let mut s = CpuSolver {
            config,
            p,
            frame: 0,
            time: 0.0,
            substeps: 0,
            max_speed,
            used,
            energy0: 0.0,
            energy_can_grow,
            frozen_energy: 0.0,
            substep_energy: 0.0,
            grid: SparseGrid::default(),
            blocks: Vec::new(),
            keys: Vec::new(),
        };
        s.deactivate_escaped();
        s.energy0 = s.energies().total();
        Ok(s)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    pub fn particles(&self) -> &Particles {
        &self.p
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn substeps(&self) -> u64 {
        self.substeps
    }
    /// Particles frozen because they left the domain.
    pub fn escaped(&self) -> usize {
        self.p.active.iter().filter(|&&a| a == 0).count()
    }

    /// Runs `count` substeps of exactly `dt` outside the frame loop (benchmarks, studies).
    pub fn run_substeps(&mut self, dt: f64, count: u32) -> Result<(), SimError> {
        for i in 0..count {
            self.substep(dt, i)?;
        }
        Ok(())
    }

    /// The substep the next step will take.
    pub fn next_substep(&self) -> f64 {
        match self.config.fixed_substep {
            Some(dt) => dt as f64,
            None => self.config.auto_substep(&self.used, self.max_speed as f64),
        }
    }

    /// Freezes particles whose stencil would leave the domain (one cell inside each face);
    /// returns the kinetic energy that freezing took away.
    fn deactivate_escaped(&mut self) -> f64 {
        let mut removed_kinetic = 0.0;
        let lo = self.config.domain_min;
        let hi = self.config.domain_max;
        let dx = self.config.dx;
        for i in 0..self.p.len() {
            if self.p.active[i] == 0 {
                continue;
            }
            let x = self.p.x[i];
            if (0..3).any(|a| !(x[a] >= lo[a] + dx && x[a] <= hi[a] - dx)) {
                self.p.active[i] = 0;
                let v = self.p.v[i];
                removed_kinetic += 0.5 * self.p.mass[i] as f64 * v.iter().map(|&c| (c as f64).powi(2)).sum::<f64>();
                self.p.v[i] = [0.0; 3];
                self.p.c[i] = [0.0; 9];
                self.frozen_energy += self.resting_energy(i);
            }
        }
        removed_kinetic
    }

    /// Sorts particles by block (stable, so ties keep their order) and finds the block runs.
    fn sort_into_blocks(&mut self) {
        let origin = self.config.domain_min;
        let inv_dx = 1.0 / self.config.dx;
        let n = self.p.len();
        self.keys.clear();
        self.keys.extend((0..n).map(|i| {
            if self.p.active[i] == 0 {
                u64::MAX
            } else {
                let b = grid::base_node(&self.p.x[i], &origin, inv_dx);
                grid::key([b[0].div_euclid(grid::BLOCK), b[1].div_euclid(grid::BLOCK), b[2].div_euclid(grid::BLOCK)])
            }
        }));
        if self.keys.windows(2).any(|w| w[0] > w[1]) {
            let mut order: Vec<u32> = (0..n as u32).collect();
            let keys = &self.keys;
            order.sort_by_key(|&i| keys[i as usize]);
            self.p.permute(&order);
            let sorted: Vec<u64> = order.iter().map(|&i| self.keys[i as usize]).collect();
            self.keys = sorted;
        }
        self.blocks.clear();
        let mut start = 0;
        while start < n && self.keys[start] != u64::MAX {
            let k = self.keys[start];
            let mut end = start + 1;
            while end < n && self.keys[end] == k {
                end += 1;
            }
            self.blocks.push(ParticleBlock { key: k, start, end });
            start = end;
        }
    }

    /// One substep of length `dt`, ending at `self.time + dt`.
    fn substep(&mut self, dt: f64, substep_in_frame: u32) -> Result<(), SimError> {
        self.sort_into_blocks();
        let dtf = dt as f32;
        self.grid.allocate(&self.blocks);
        let health = self.grid.p2g(&mut self.p, &self.blocks, &self.config, dtf);
        if let Some(h) = health.iter().find(|h| h.bad > 0) {
            let bad: usize = health.iter().filter(|b| b.material == h.material).map(|b| b.bad as usize).sum();
            let mat = &self.config.materials[h.material as usize];
            let cause = if h.non_finite {
                format!(
                    "NaN/Inf in the deformation gradient or stress; likely cause: substep {dt:.3e} s too large for \
                     E = {:.3e} Pa (wave speed {:.3e} m/s, dx {}) or a collider moving faster than a cell per substep",
                    mat.youngs,
                    mat.wave_speed(),
                    self.config.dx
                )
            } else {
                format!(
                    "det F left [{:e}, {:e}] (material exploded or collapsed); likely cause: substep {dt:.3e} s too \
                     large for E = {:.3e} Pa, or too few particles per cell for this compression",
                    grid::J_MIN,
                    grid::J_MAX,
                    mat.youngs
                )
            };
            return Err(SimError::Unstable {
                frame: self.frame,
                substep: substep_in_frame,
                material: mat.name.clone(),
                particles: bad,
                cause,
            });
        }
        let pkeys: Vec<u64> = self.blocks.iter().map(|b| b.key).collect();
        self.grid.reduce_and_update(&pkeys, &self.config, dtf, self.time + dt);
        let sums = self.grid.g2p(&mut self.p, &self.blocks, &self.config, dtf);
        let vmax = sums.vmax;
        self.time += dt;
        self.substeps += 1;
        if !vmax.is_finite() {
            let bad: Vec<usize> = (0..self.p.len()).filter(|&i| self.p.v[i].iter().any(|c| !c.is_finite())).collect();
            let m = bad.first().map_or(0, |&i| self.p.material[i] as usize);
            return Err(SimError::Unstable {
                frame: self.frame,
                substep: substep_in_frame,
                material: self.config.materials[m].name.clone(),
                particles: bad.len(),
                cause: "non-finite velocity after the grid transfer; likely cause: substep too large for the \
                        material's stiffness or an exploding collider speed"
                    .into(),
            });
        }
        self.max_speed = vmax;
        // The state now has F from this P2G and x, v from this G2P, the pairing `energies()`
        // sees, so this is the frame-end check run every substep at the cost of two sums.
        // Particles frozen now are still in the sums with their kinetic energy, which freezing removes.
        let frozen_before = self.frozen_energy;
        let removed_kinetic = self.deactivate_escaped();
        let elastic: f64 = health.iter().map(|h| h.elastic).sum();
        self.substep_energy = elastic + sums.kinetic + sums.potential + frozen_before - removed_kinetic;
        self.energy_guard(self.substep_energy, substep_in_frame)
    }

    /// Potential + elastic energy of particle `i` (for particles leaving the per-substep sums).
    fn resting_energy(&self, i: usize) -> f64 {
        let g = self.config.gravity;
        let lo = self.config.domain_min;
        let m = self.p.mass[i] as f64;
        let x = self.p.x[i];
        let mat = &self.config.materials[self.p.material[i] as usize];
        let elastic = models::energy_density(mat, &Matrix3::from_row_slice(&self.p.f[i])) * self.p.volume0[i] as f64;
        elastic - m * (0..3).map(|a| g[a] as f64 * (x[a] - lo[a]) as f64).sum::<f64>()
    }

    fn frozen_energy_of_inactive(&self) -> f64 {
        (0..self.p.len()).filter(|&i| self.p.active[i] == 0).map(|i| self.resting_energy(i)).sum()
    }

    /// Energies, momenta and det F range of the current state (sequential: fixed order).
    #[allow(clippy::needless_range_loop)]
    pub fn energies(&self) -> Energies {
        let g = self.config.gravity;
        let lo = self.config.domain_min;
        let elastic: Vec<f64> = (0..self.p.len())
            .into_par_iter()
            .map(|i| {
                let mat = &self.config.materials[self.p.material[i] as usize];
                models::energy_density(mat, &Matrix3::from_row_slice(&self.p.f[i])) * self.p.volume0[i] as f64
            })
            .collect();
        let d_quadratic = 0.25 * (self.config.dx as f64).powi(2);
        let mut e = Energies { min_j: f32::INFINITY, max_j: f32::NEG_INFINITY, ..Default::default() };
        for i in 0..self.p.len() {
            let m = self.p.mass[i] as f64;
            let x = self.p.x[i];
            let v = self.p.v[i];
            let v2 = (v[0] as f64).powi(2) + (v[1] as f64).powi(2) + (v[2] as f64).powi(2);
            e.kinetic += 0.5 * m * v2;
            // Height above the domain's low corner along −g, so the potential is ≥ 0.
            e.potential -= m * (0..3).map(|a| g[a] as f64 * (x[a] - lo[a]) as f64).sum::<f64>();
            e.elastic += elastic[i];
            for a in 0..3 {
                e.momentum[a] += m * v[a] as f64;
            }
            let (x, v) = (x.map(|c| c as f64), v.map(|c| c as f64));
            e.angular_momentum[0] += m * (x[1] * v[2] - x[2] * v[1]);
            e.angular_momentum[1] += m * (x[2] * v[0] - x[0] * v[2]);
            e.angular_momentum[2] += m * (x[0] * v[1] - x[1] * v[0]);
            // APIC's affine part carries spin: L_a += m D ε_abc C_cb with D = dx²/4 (quadratic).
            let c = self.p.c[i].map(|c| c as f64);
            let md = m * d_quadratic;
            e.angular_momentum[0] += md * (c[7] - c[5]);
            e.angular_momentum[1] += md * (c[2] - c[6]);
            e.angular_momentum[2] += md * (c[3] - c[1]);
            let j = Matrix3::from_row_slice(&self.p.f[i]).determinant();
            e.min_j = e.min_j.min(j);
            e.max_j = e.max_j.max(j);
        }
        if self.p.is_empty() {
            e.min_j = 1.0;
            e.max_j = 1.0;
        }
        e
    }

    #[allow(clippy::needless_range_loop)]
    fn frame_state(&self, diagnostics: FrameDiagnostics) -> FrameState {
        let n = self.p.len();
        let mut out = FrameState {
            positions: vec![[0.0; 3]; n],
            velocities: vec![[0.0; 3]; n],
            deformation: vec![IDENTITY; n],
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; n],
            diagnostics,
        };
        let rot: Vec<[f32; 4]> =
            self.p.f.par_iter().map(|f| models::polar_quaternion(&Matrix3::from_row_slice(f))).collect();
        for i in 0..n {
            let id = self.p.id[i] as usize;
            out.positions[id] = self.p.x[i];
            out.velocities[id] = self.p.v[i];
            out.deformation[id] = self.p.f[i];
            out.rotation[id] = rot[i];
        }
        out
    }

    /// Stops the run when the total energy grew beyond the tolerance with nothing adding energy.
    fn energy_guard(&self, total: f64, substep: u32) -> Result<(), SimError> {
        if self.energy_can_grow {
            return Ok(());
        }
        let limit = self.energy0 * (1.0 + ENERGY_GROWTH_TOLERANCE) + 1e-12;
        if total > limit {
            let (m, _) = self.config.stiffest(&self.used).unwrap_or((0, 0.0));
            let count = self.p.material.iter().filter(|&&x| x as usize == m).count();
            return Err(SimError::Unstable {
                frame: self.frame,
                substep,
                material: self.config.materials[m].name.clone(),
                particles: count,
                cause: format!(
                    "total energy grew {:.2} % (from {:.4e} J to {:.4e} J) with nothing adding energy; likely cause: \
                     substep too large for the stiffest material (lower `simulation.cfl` or `substep`)",
                    100.0 * (total / self.energy0 - 1.0),
                    self.energy0,
                    total
                ),
            });
        }
        Ok(())
    }
}

fn initial_plastic(config: &SimConfig, material: u32) -> f32 {
    let m = &config.materials[material as usize];
    match m.model {
        crate::scene::ModelKind::Nacc => m.alpha0,
        _ => 0.0,
    }
}

const MAGIC: &[u8; 8] = b"SBCKPT01";

impl Backend for CpuSolver {
    fn advance_frame(&mut self) -> Result<FrameState, SimError> {
        let start = Instant::now();
        let frame_end = (self.frame as f64 + 1.0) * self.config.frame_duration();
        let mut count = 0u32;
        let mut dt = 0.0;
        while self.time < frame_end {
            let remaining = frame_end - self.time;
            dt = self.next_substep().min(remaining);
            // Avoid a sliver substep at the end of the frame.
            let full = self.next_substep();
            if remaining > full && remaining < 1.5 * full {
                dt = 0.5 * remaining;
            }
            self.substep(dt, count)?;
            count += 1;
            if remaining - dt <= frame_end * 1e-12 {
                self.time = frame_end;
            }
        }
        self.frame += 1;
        let e = self.energies();
        self.energy_guard(e.total(), count.saturating_sub(1))?;
        let diagnostics = FrameDiagnostics {
            frame: self.frame,
            time: self.time,
            substeps: count,
            dt,
            kinetic_energy: e.kinetic,
            potential_energy: e.potential,
            elastic_energy: e.elastic,
            momentum: e.momentum,
            angular_momentum: e.angular_momentum,
            max_speed: self.max_speed,
            min_j: e.min_j,
            max_j: e.max_j,
            active_blocks: self.grid.keys.len() as u32,
            wall_s: start.elapsed().as_secs_f64(),
        };
        Ok(self.frame_state(diagnostics))
    }

    fn frame(&self) -> u32 {
        self.frame
    }

    fn checkpoint(&self) -> Vec<u8> {
        let p = &self.p;
        let mut out = Vec::with_capacity(64 + p.len() * 128);
        out.extend_from_slice(MAGIC);
        out.extend_from_slice(&(p.len() as u64).to_le_bytes());
        out.extend_from_slice(&self.frame.to_le_bytes());
        out.extend_from_slice(&self.substeps.to_le_bytes());
        out.extend_from_slice(&self.time.to_le_bytes());
        out.extend_from_slice(&self.max_speed.to_le_bytes());
        out.extend_from_slice(&self.energy0.to_le_bytes());
        out.extend_from_slice(bytemuck::cast_slice(&p.x));
        out.extend_from_slice(bytemuck::cast_slice(&p.v));
        out.extend_from_slice(bytemuck::cast_slice(&p.f));
        out.extend_from_slice(bytemuck::cast_slice(&p.c));
        out.extend_from_slice(bytemuck::cast_slice(&p.plastic));
        out.extend_from_slice(bytemuck::cast_slice(&p.mass));
        out.extend_from_slice(bytemuck::cast_slice(&p.volume0));
        out.extend_from_slice(bytemuck::cast_slice(&p.material));
        out.extend_from_slice(bytemuck::cast_slice(&p.id));
        out.extend_from_slice(&p.active);
        out
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let mut r = Reader { b: bytes, at: 0 };
        if r.take(8)? != MAGIC {
            return Err(SimError::Checkpoint("not a splatbake CPU checkpoint (bad magic)".into()));
        }
        let n = u64::from_le_bytes(r.arr()?) as usize;
        if n != self.p.len() {
            return Err(SimError::Checkpoint(format!(
                "checkpoint has {n} particles but the scene has {}",
                self.p.len()
            )));
        }
        // Exact size check before touching the arrays.
        let expected = 8 + 8 + 4 + 8 + 8 + 4 + 8 + n * (12 + 12 + 36 + 36 + 4 + 4 + 4 + 4 + 4 + 1);
        if bytes.len() != expected {
            return Err(SimError::Checkpoint(format!("{} bytes, expected {expected}", bytes.len())));
        }
        let frame = u32::from_le_bytes(r.arr()?);
        let substeps = u64::from_le_bytes(r.arr()?);
        let time = f64::from_le_bytes(r.arr()?);
        let max_speed = f32::from_le_bytes(r.arr()?);
        let energy0 = f64::from_le_bytes(r.arr()?);
        let mut p = Particles {
            x: r.pod(n)?,
            v: r.pod(n)?,
            f: r.pod(n)?,
            c: r.pod(n)?,
            plastic: r.pod(n)?,
            mass: r.pod(n)?,
            volume0: r.pod(n)?,
            material: r.pod(n)?,
            id: r.pod(n)?,
            active: r.take(n)?.to_vec(),
        };
        if p.material.iter().any(|&m| m as usize >= self.config.materials.len())
            || p.id.iter().any(|&i| i as usize >= n)
        {
            return Err(SimError::Checkpoint("material or particle index out of range".into()));
        }
        std::mem::swap(&mut self.p, &mut p);
        self.frame = frame;
        self.substeps = substeps;
        self.time = time;
        self.max_speed = max_speed;
        self.energy0 = energy0;
        self.frozen_energy = self.frozen_energy_of_inactive();
        Ok(())
    }

    fn name(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
}

struct Reader<'a> {
    b: &'a [u8],
    at: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, n: usize) -> Result<&'a [u8], SimError> {
        let end = self
            .at
            .checked_add(n)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| SimError::Checkpoint(format!("truncated at byte {} (need {n} more)", self.at)))?;
        let s = &self.b[self.at..end];
        self.at = end;
        Ok(s)
    }
    fn arr<const N: usize>(&mut self) -> Result<[u8; N], SimError> {
        let mut a = [0u8; N];
        a.copy_from_slice(self.take(N)?);
        Ok(a)
    }
    fn pod<T: bytemuck::Pod>(&mut self, n: usize) -> Result<Vec<T>, SimError> {
        let bytes = self.take(n * std::mem::size_of::<T>())?;
        Ok(bytemuck::pod_collect_to_vec(bytes))
    }
}

#[cfg(test)]
mod tests;
