//! `bench mpm --backend gpu`: the peers' reference jelly cube (`sim::bench`) on the GPU.

use std::time::Instant;

use crate::sim::bench;
use crate::sim::error::SimError;

use super::solver::GpuSolver;

#[derive(Debug, Clone, serde::Serialize)]
pub struct GpuBench {
    pub backend: String,
    /// The cube's model and the parameters it was given ([`bench::material`]).
    pub model: String,
    pub material: serde_json::Value,
    pub adapter: String,
    pub atomics: String,
    pub particles: usize,
    pub substeps: u32,
    pub runs: u32,
    pub particle_substeps_per_s: f64,
    pub all_particle_substeps_per_s: Vec<f64>,
    pub wall_s: Vec<f64>,
    pub mean_position: [f64; 3],
    /// GPU memory held, divided by the particle count (particle arrays + allocated grid + rest).
    pub bytes_per_particle: f64,
    pub particle_bytes_per_particle: f64,
    pub grid_bytes_per_particle: f64,
    pub grid_blocks: u32,
}

/// Runs the jelly cube: one checked substep sizes the grid (like the peers' JIT warm-up), then
/// `substeps` timed substeps per run, submitted in batches with one wait at the end.
pub fn jelly_cube(particles: usize, substeps: u32, runs: u32, deterministic: bool) -> Result<GpuBench, SimError> {
    let material = bench::material(crate::sim::params::ModelKind::FixedCorotated)?;
    cube(particles, substeps, runs, deterministic, &material)
}

/// [`jelly_cube`] with the cube's material replaced (`bench mpm --model`).
pub fn cube(
    particles: usize,
    substeps: u32,
    runs: u32,
    deterministic: bool,
    material: &bench::BenchMaterial,
) -> Result<GpuBench, SimError> {
    let mut rates = Vec::new();
    let mut walls = Vec::new();
    let mut last = None;
    for _ in 0..runs.max(1) {
        let (mut config, setup) = bench::cube(particles, 0, material.params.clone())?;
        config.deterministic = deterministic;
        let n = setup.len();
        let mut solver = GpuSolver::new(config, setup)?;
        solver.run_substeps(bench::DT, 2)?;
        let t0 = Instant::now();
        solver.run_substeps_unchecked(bench::DT, substeps)?;
        let wall = t0.elapsed().as_secs_f64();
        walls.push(wall);
        rates.push((n as f64 * substeps as f64 / wall).round());
        // a checked substep afterwards: the timed ones must not have overflowed or blown up
        solver.run_substeps(bench::DT, 1)?;
        last = Some((solver, n));
    }
    let (mut solver, n) = last.ok_or_else(|| SimError::InvalidConfig { field: "runs", message: "≥ 1".into() })?;
    let x = &solver.sync_state()?.pos;
    let mean = [0, 1, 2].map(|c| x.iter().map(|p| p[c] as f64).sum::<f64>() / x.len().max(1) as f64);
    let mut sorted = rates.clone();
    sorted.sort_by(f64::total_cmp);
    let (pb, gb, ob) = solver.gpu_bytes();
    let per = |b: u64| b as f64 / n.max(1) as f64;
    Ok(GpuBench {
        backend: crate::sim::Backend::name(&solver),
        model: material.params.model.name().into(),
        material: material.given.clone(),
        adapter: solver.adapter_name(),
        atomics: solver.atomics_mode().name().into(),
        particles: n,
        substeps,
        runs: runs.max(1),
        particle_substeps_per_s: sorted[sorted.len() / 2],
        all_particle_substeps_per_s: rates,
        wall_s: walls,
        mean_position: mean,
        bytes_per_particle: per(pb + gb + ob),
        particle_bytes_per_particle: per(pb),
        grid_bytes_per_particle: per(gb),
        grid_blocks: solver.capacity_blocks(),
    })
}
