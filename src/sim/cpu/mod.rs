//! The CPU backend: MLS-MPM on a sparse block grid, parallel with rayon, bit-identical run to
//! run (and for any thread count), with stability guards every substep.

mod cell_lanes;
/// Particles per lane group of the transfers (a base cell's 8, or 8 cells' leftovers, at a time).
pub const LANE_GROUP: usize = cell_lanes::GROUP;
mod contact;
pub mod grid;
pub mod rigid;
mod transfer;

use std::time::Instant;

use nalgebra::Matrix3;
use rayon::prelude::*;

use crate::sim::checkpoint::{CheckpointReader, CheckpointWriter};
use crate::sim::error::SimError;
use crate::sim::frames::{FrameDiagnostics, FrameState, ParticleSetup};
pub use crate::sim::host::{Energies, ENERGY_GROWTH_TOLERANCE};
use crate::sim::host::{EnergyGuard, FrameCount, ParticleView};
use crate::sim::models;
use crate::sim::params::{validate_setup, SimConfig};
use crate::sim::state::{Particles, IDENTITY};
use crate::sim::Backend;

use grid::{ParticleBlock, SparseGrid};

pub struct CpuSolver {
    config: SimConfig,
    particles: Particles,
    frame: u32,
    time: f64,
    substeps: u64,
    max_speed: f32,
    /// Materials that have particles (only they limit the substep).
    used: Vec<bool>,
    /// The energy-growth guard, checked every substep and at every frame's end.
    pub(crate) guard: EnergyGuard,
    /// Potential + elastic energy of deactivated (escaped) particles: they leave the per-substep
    /// sums of P2G/G2P but stay in [`CpuSolver::energies`], and the two must agree.
    frozen_energy: f64,
    /// Total energy the guard saw after the latest substep.
    substep_energy: f64,
    grid: SparseGrid,
    blocks: Vec<ParticleBlock>,
    keys: Vec<u64>,
    /// Each particle's base cell within its block (see [`grid::block_keys`]).
    cells: Vec<u8>,
    /// The rigid bodies, projected to rigid motion after every G2P.
    rigid: rigid::RigidBodies,
    /// Told of every substep (progress within a frame).
    observer: Option<crate::sim::SubstepObserver>,
    /// Particles moved kinematically after every G2P.
    pins: crate::sim::pins::PinSet,
    /// Set by a signal handler: stop at the next substep boundary.
    cancel: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>,
    /// (particles, lane groups) summed over the transfers since the start and in this frame.
    lanes_total: (u64, u64),
    lanes_frame: (u64, u64),
}

/// particles / (groups · [`LANE_GROUP`]), 0 for no groups.
fn fill_of((particles, groups): (u64, u64)) -> f64 {
    if groups == 0 {
        0.0
    } else {
        particles as f64 / (groups * LANE_GROUP as u64) as f64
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
        let rigid = rigid::RigidBodies::from_setup(&config, &setup.positions, &setup.material_ids, 1.5 * config.dx);
        let plastic = config.initial_plastic_of(&setup);
        let particles = Particles {
            x: setup.positions,
            v: setup.velocities,
            f: vec![IDENTITY; n],
            c: vec![[0.0; 9]; n],
            plastic,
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
            f_total: if config.track_total_deformation { vec![IDENTITY; n] } else { Vec::new() },
        };
        let guard = EnergyGuard::new(&config, 0.0);
        let max_speed =
            particles.v.iter().map(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt()).fold(0.0, f32::max);
        let mut s = CpuSolver {
            config,
            particles,
            frame: 0,
            time: 0.0,
            substeps: 0,
            max_speed,
            used,
            guard,
            frozen_energy: 0.0,
            substep_energy: 0.0,
            grid: SparseGrid::default(),
            blocks: Vec::new(),
            keys: Vec::new(),
            cells: Vec::new(),
            rigid,
            observer: None,
            pins: Default::default(),
            cancel: None,
            lanes_total: (0, 0),
            lanes_frame: (0, 0),
        };
        s.deactivate_escaped();
        s.guard.energy0 = s.energies().total();
        Ok(s)
    }

    pub fn config(&self) -> &SimConfig {
        &self.config
    }
    pub fn particles(&self) -> &Particles {
        &self.particles
    }
    pub fn time(&self) -> f64 {
        self.time
    }
    pub fn substeps(&self) -> u64 {
        self.substeps
    }
    /// The share of the transfers' SIMD lanes that held a particle, over every substep so far.
    pub fn lane_fill(&self) -> f64 {
        fill_of(self.lanes_total)
    }

    /// Particles frozen because they left the domain.
    pub fn escaped(&self) -> usize {
        self.particles.active.iter().filter(|&&a| a == 0).count()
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
            None => self.config.auto_substep_in_frame(&self.used, self.max_speed as f64, self.frame),
        }
    }

    /// Freezes particles whose stencil would leave the domain (one cell inside each face);
    /// returns the kinetic energy that freezing took away.
    fn deactivate_escaped(&mut self) -> f64 {
        let mut removed_kinetic = 0.0;
        let lo = self.config.domain_min;
        let hi = self.config.domain_max;
        let dx = self.config.dx;
        let inner_lo = [lo[0] + dx, lo[1] + dx, lo[2] + dx];
        let inner_hi = [hi[0] - dx, hi[1] - dx, hi[2] - dx];
        // `&`, not `&&`: no early exits, so the scan below vectorises (NaN counts as outside).
        let outside = |p: &[f32; 3]| {
            let inside = (p[0] >= inner_lo[0]) & (p[0] <= inner_hi[0]) & (p[1] >= inner_lo[1]);
            !(inside & (p[1] <= inner_hi[1]) & (p[2] >= inner_lo[2]) & (p[2] <= inner_hi[2]))
        };
        let (x, active) = (&self.particles.x, &self.particles.active);
        // The common case, nobody left, in parallel; the freezing itself in particle order.
        let any_left = x
            .par_chunks(4096)
            .zip(active.par_chunks(4096))
            .any(|(x, active)| x.iter().zip(active).fold(false, |left, (p, &a)| left | ((a != 0) & outside(p))));
        if !any_left {
            return removed_kinetic;
        }
        for i in 0..self.particles.len() {
            if self.particles.active[i] == 0 {
                continue;
            }
            if outside(&self.particles.x[i]) {
                self.particles.active[i] = 0;
                let v = self.particles.v[i];
                removed_kinetic +=
                    0.5 * self.particles.mass[i] as f64 * v.iter().map(|&c| (c as f64).powi(2)).sum::<f64>();
                self.particles.v[i] = [0.0; 3];
                self.particles.c[i] = [0.0; 9];
                self.frozen_energy += self.resting_energy(i);
            }
        }
        removed_kinetic
    }

    /// Sorts particles by block (stable, so ties keep their order) and finds the block runs.
    fn sort_into_blocks(&mut self) {
        let n = self.particles.len();
        self.keys.resize(n, 0);
        self.cells.resize(n, 0);
        grid::block_keys(&self.particles.x, &self.particles.active, &self.config, &mut self.keys, &mut self.cells);
        if self.keys.par_windows(2).with_min_len(4096).any(|w| w[0] > w[1]) {
            let mut order: Vec<u32> = (0..n as u32).collect();
            let keys = &self.keys;
            // Stable, so the order is unique whatever the thread count.
            order.par_sort_by_key(|&i| keys[i as usize]);
            self.particles.permute(&order);
            let sorted: Vec<u64> = order.par_iter().with_min_len(4096).map(|&i| self.keys[i as usize]).collect();
            self.keys = sorted;
            let cells: Vec<u8> = order.par_iter().with_min_len(4096).map(|&i| self.cells[i as usize]).collect();
            self.cells = cells;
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
        if self.config.track_total_deformation {
            crate::sim::total_deformation::advance(&mut self.particles.f_total, &self.particles.c, dtf);
        }
        self.grid.allocate(&self.blocks);
        let health = self.grid.p2g(&mut self.particles, &self.cells, &self.blocks, &self.config, dtf);
        let (p, g) = self.grid.lane_fill(self.blocks.len());
        self.lanes_total = (self.lanes_total.0 + p, self.lanes_total.1 + g);
        self.lanes_frame = (self.lanes_frame.0 + p, self.lanes_frame.1 + g);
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
        let mut sums = self.grid.g2p(&mut self.particles, &self.cells, &self.blocks, &self.config, dtf);
        self.rigid.project(&mut self.particles, dtf);
        // After the rigid projection, so a rigid body's particles are kept out too.
        let contact = contact::apply(&mut self.particles, &self.config, self.time + dt);
        sums.kinetic += contact.kinetic;
        sums.potential += contact.potential;
        // Pins last: kinematic parts go where their path says, colliders or not.
        let vmax = sums.vmax.max(self.pins.apply(&mut self.particles, (self.time + dt) as f32, dtf));
        self.time += dt;
        self.substeps += 1;
        if !vmax.is_finite() {
            let bad: Vec<usize> =
                (0..self.particles.len()).filter(|&i| self.particles.v[i].iter().any(|c| !c.is_finite())).collect();
            let m = bad.first().map_or(0, |&i| self.particles.material[i] as usize);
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
        let m = self.particles.mass[i] as f64;
        let x = self.particles.x[i];
        let mat = &self.config.materials[self.particles.material[i] as usize];
        let elastic = models::energy_density(mat, &Matrix3::from_row_slice(&self.particles.f[i]))
            * self.particles.volume0[i] as f64;
        elastic - m * (0..3).map(|a| g[a] as f64 * (x[a] - lo[a]) as f64).sum::<f64>()
    }

    fn frozen_energy_of_inactive(&self) -> f64 {
        (0..self.particles.len()).filter(|&i| self.particles.active[i] == 0).map(|i| self.resting_energy(i)).sum()
    }

    /// Energies, momenta and det F range of the current state (sequential: fixed order).
    pub fn energies(&self) -> Energies {
        let p = &self.particles;
        crate::sim::host::energies(&self.config, p.len(), |i| ParticleView {
            x: p.x[i],
            v: p.v[i],
            f: &p.f[i],
            c: &p.c[i],
            mass: self.pins.true_mass(p.id[i] as usize, p.mass[i]),
            volume0: p.volume0[i],
            material: p.material[i] as usize,
        })
    }

    #[allow(clippy::needless_range_loop)]
    fn frame_state(&self, diagnostics: FrameDiagnostics) -> FrameState {
        let n = self.particles.len();
        let mut out = FrameState {
            positions: vec![[0.0; 3]; n],
            velocities: vec![[0.0; 3]; n],
            deformation: vec![IDENTITY; n],
            rotation: vec![[1.0, 0.0, 0.0, 0.0]; n],
            plastic: vec![0.0; n],
            total_deformation: if self.particles.f_total.is_empty() { Vec::new() } else { vec![IDENTITY; n] },
            diagnostics,
        };
        let rot: Vec<[f32; 4]> =
            self.particles.f.par_iter().map(|f| models::polar_quaternion(&Matrix3::from_row_slice(f))).collect();
        for i in 0..n {
            let id = self.particles.id[i] as usize;
            out.positions[id] = self.particles.x[i];
            out.velocities[id] = self.particles.v[i];
            out.deformation[id] = self.particles.f[i];
            out.rotation[id] = rot[i];
            out.plastic[id] = self.particles.plastic[i];
            if let Some(f) = self.particles.f_total.get(i) {
                out.total_deformation[id] = *f;
            }
        }
        out
    }

    /// Stops the run when the total energy grew beyond the tolerance with nothing adding energy.
    fn energy_guard(&self, total: f64, substep: u32) -> Result<(), SimError> {
        let material = &self.particles.material;
        self.guard.check(total, (self.frame, substep), &self.config, &self.used, |m| {
            material.iter().filter(|&&x| x as usize == m).count()
        })
    }
}

const KIND: &[u8; 4] = b"CPU ";

impl Backend for CpuSolver {
    fn advance_frame(&mut self) -> Result<FrameState, SimError> {
        let start = Instant::now();
        let frame_end = (self.frame as f64 + 1.0) * self.config.frame_duration();
        let mut count = 0u32;
        let mut dt = 0.0;
        self.lanes_frame = (0, 0);
        while self.time < frame_end {
            let remaining = frame_end - self.time;
            dt = self.next_substep().min(remaining);
            // Avoid a sliver substep at the end of the frame.
            let full = self.next_substep();
            if remaining > full && remaining < 1.5 * full {
                dt = 0.5 * remaining;
            }
            if self.cancel.as_ref().is_some_and(|c| c.load(std::sync::atomic::Ordering::SeqCst)) {
                return Err(SimError::Cancelled { frames: self.frame });
            }
            self.substep(dt, count)?;
            count += 1;
            if remaining - dt <= frame_end * 1e-12 {
                self.time = frame_end;
            }
            if let Some(observe) = &self.observer {
                let duration = self.config.frame_duration();
                observe(count, (1.0 - (frame_end - self.time) / duration).clamp(0.0, 1.0));
            }
        }
        self.frame += 1;
        let e = self.energies();
        self.energy_guard(e.total(), count.saturating_sub(1))?;
        let diagnostics = e.diagnostics(FrameCount {
            frame: self.frame,
            time: self.time,
            substeps: count,
            dt,
            max_speed: self.max_speed,
            active_blocks: self.grid.keys.len() as u32,
            lane_fill: fill_of(self.lanes_frame) as f32,
            started: start,
        });
        Ok(self.frame_state(diagnostics))
    }

    fn frame(&self) -> u32 {
        self.frame
    }

    fn observe_substeps(&mut self, observer: Option<crate::sim::SubstepObserver>) {
        self.observer = observer;
    }

    fn set_pins(&mut self, pins: crate::sim::pins::PinSet) -> Result<(), SimError> {
        if pins.member_of.len() != self.particles.len() && !pins.is_empty() {
            return Err(SimError::InvalidSetup(format!(
                "pins cover {} particles, the solver has {}",
                pins.member_of.len(),
                self.particles.len()
            )));
        }
        // A pin is an outside agent (and enters the per-substep sums at its grid mass): the
        // energy-growth guard stands down.
        self.guard.can_grow |= !pins.is_empty();
        let p = &mut self.particles;
        for i in 0..p.len() {
            let id = p.id[i] as usize;
            p.mass[i] = pins.grid_mass(id, self.pins.true_mass(id, p.mass[i]));
        }
        self.pins = pins;
        Ok(())
    }

    fn cancel_on(&mut self, flag: Option<std::sync::Arc<std::sync::atomic::AtomicBool>>) {
        self.cancel = flag;
    }

    fn checkpoint(&self) -> Vec<u8> {
        let p = &self.particles;
        CheckpointWriter::new(KIND, p.len() * 128)
            .u32(self.frame)
            .u64(self.substeps)
            .f64(self.time)
            .f32(self.max_speed)
            .f64(self.guard.energy0)
            .pods(&p.x)
            .pods(&p.v)
            .pods(&p.f)
            .pods(&p.c)
            .pods(&p.plastic)
            .pods(&p.mass)
            .pods(&p.volume0)
            .pods(&p.material)
            .pods(&p.id)
            .pods(&p.active)
            .pods(&p.f_total)
            .finish()
    }

    fn restore(&mut self, bytes: &[u8]) -> Result<(), SimError> {
        let mut r = CheckpointReader::new(bytes, KIND)?;
        let n = Some(self.particles.len());
        let frame = r.u32()?;
        let substeps = r.u64()?;
        let time = r.f64()?;
        let max_speed = r.f32()?;
        let energy0 = r.f64()?;
        let mut p = Particles {
            x: r.pods("x", n)?,
            v: r.pods("v", n)?,
            f: r.pods("F", n)?,
            c: r.pods("C", n)?,
            plastic: r.pods("plastic", n)?,
            mass: r.pods("mass", n)?,
            volume0: r.pods("volume0", n)?,
            material: r.pods("material", n)?,
            id: r.pods("id", n)?,
            active: r.pods("active", n)?,
            f_total: r
                .pods("F_total", Some(if self.config.track_total_deformation { self.particles.len() } else { 0 }))?,
        };
        r.finish()?;
        if p.material.iter().any(|&m| m as usize >= self.config.materials.len())
            || p.id.iter().any(|&i| i as usize >= p.len())
        {
            return Err(SimError::Checkpoint("material or particle index out of range".into()));
        }
        std::mem::swap(&mut self.particles, &mut p);
        self.frame = frame;
        self.substeps = substeps;
        self.time = time;
        self.max_speed = max_speed;
        self.guard.energy0 = energy0;
        self.frozen_energy = self.frozen_energy_of_inactive();
        Ok(())
    }

    fn name(&self) -> String {
        format!("cpu ({} threads)", rayon::current_num_threads())
    }
}

#[cfg(test)]
mod contact_tests;
#[cfg(test)]
mod tests;
