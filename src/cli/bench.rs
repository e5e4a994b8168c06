use std::time::Instant;

use anyhow::{bail, Result};

use splatbake::report::progress::ProgressMode;
use splatbake::sim::{bench, cpu::CpuSolver, ModelKind};

/// Benchmarks.
#[derive(clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(clap::Subcommand)]
pub enum What {
    /// The MPM solver on the peers' reference jelly cube (shared/bench/peers/README.md).
    #[command(after_help = "Examples:\n  splatbake bench mpm --particles 100000 --substeps 100 --json")]
    Mpm(MpmArgs),
    /// PLY read and write throughput (GB/s) for generated splats.
    #[command(after_help = "Examples:\n  splatbake bench ply --splats 1000000 --sh 3\n  splatbake bench ply --json")]
    Ply(super::bench_ply::Args),
    /// Every cache a bake wrote: bytes per splat per frame, encode and decode time, worst errors
    /// against its PLY frames.
    #[command(after_help = "Examples:\n  splatbake bench caches out/\n  scripts/bench_caches.sh")]
    Caches(super::bench_caches::Args),
}

#[derive(clap::Args)]
pub struct MpmArgs {
    /// Target particle count (a cube of round(∛N)³ particles).
    #[arg(long, default_value_t = 100_000)]
    pub particles: usize,
    #[arg(long, default_value_t = 100)]
    pub substeps: u32,
    /// The cube's constitutive model: fixed_corotated (the peers' jelly), neo_hookean, nacc
    /// (Table A1's jelly), drucker_prager (sand) or fluid; always at ρ 2000 on the same grid.
    #[arg(long, default_value = "fixed_corotated", value_parser = parse_model)]
    pub model: ModelKind,
    #[arg(long, value_enum, default_value_t = Backend::Cpu)]
    pub backend: Backend,
    /// Worker threads (default: all cores).
    #[arg(long)]
    pub threads: Option<usize>,
    /// Timed repetitions; the median is reported.
    #[arg(long, default_value_t = 3)]
    pub runs: u32,
    #[arg(long)]
    pub json: bool,
    /// GPU only: fixed-point grid atomics, bit-identical run to run (measures determinism's cost).
    #[arg(long)]
    pub deterministic: bool,
}

#[derive(Clone, Copy, clap::ValueEnum)]
pub enum Backend {
    Cpu,
    Gpu,
}

pub fn run(args: Args, _progress: ProgressMode) -> Result<()> {
    match args.what {
        What::Mpm(a) => mpm(a),
        What::Ply(a) => super::bench_ply::run(a, _progress),
        What::Caches(a) => super::bench_caches::run(a),
    }
}

/// A `--model` name: one of [`ModelKind::ALL`]'s scene-file names.
fn parse_model(s: &str) -> Result<ModelKind, String> {
    ModelKind::ALL.into_iter().find(|k| k.name() == s).ok_or_else(|| {
        let names: Vec<&str> = ModelKind::ALL.iter().map(|k| k.name()).collect();
        format!("unknown model `{s}`; one of {}", names.join(", "))
    })
}

fn mpm(a: MpmArgs) -> Result<()> {
    if a.runs == 0 || a.substeps == 0 {
        bail!("--runs and --substeps must be ≥ 1");
    }
    let material = bench::material(a.model)?;
    if let Backend::Gpu = a.backend {
        let r = splatbake::sim::gpu::bench::cube(a.particles, a.substeps, a.runs, a.deterministic, &material)?;
        if a.json {
            println!("{}", serde_json::to_string(&r)?);
        } else {
            println!(
                "{}, {}: {} particles × {} substeps: {:.3} M particle-substeps/s (median of {}), {:.0} bytes/particle, \
                 mean position {:?}",
                r.backend,
                r.model,
                r.particles,
                r.substeps,
                r.particle_substeps_per_s / 1e6,
                r.runs,
                r.bytes_per_particle,
                r.mean_position
            );
        }
        return Ok(());
    }
    let pool = {
        let mut b = rayon::ThreadPoolBuilder::new();
        if let Some(t) = a.threads {
            b = b.num_threads(t);
        }
        b.build()?
    };
    pool.install(|| -> Result<()> {
        let mut rates = Vec::new();
        let mut walls = Vec::new();
        let mut cores = Vec::new();
        let mut cpu_rates = Vec::new();
        let mut mean = [0.0f64; 3];
        let mut lane_fill = 0.0;
        let mut n = 0;
        for _ in 0..a.runs {
            let (config, setup) = bench::cube(a.particles, 0, material.params.clone())?;
            n = setup.len();
            let mut solver = CpuSolver::new(config, setup)?;
            // One untimed substep warms caches and allocates the grid, like the peers' JIT warm-up.
            solver.run_substeps(bench::DT, 1)?;
            let cpu0 = process_cpu_seconds();
            let t0 = Instant::now();
            solver.run_substeps(bench::DT, a.substeps)?;
            let wall = t0.elapsed().as_secs_f64();
            let cpu = process_cpu_seconds() - cpu0;
            walls.push(wall);
            cores.push(cpu / wall);
            cpu_rates.push(n as f64 * a.substeps as f64 / cpu.max(1e-9));
            rates.push(n as f64 * a.substeps as f64 / wall);
            let x = &solver.particles().x;
            mean = [0, 1, 2].map(|c| x.iter().map(|p| p[c] as f64).sum::<f64>() / x.len() as f64);
            lane_fill = solver.lane_fill();
        }
        let mut sorted = rates.clone();
        sorted.sort_by(f64::total_cmp);
        let median = sorted[sorted.len() / 2];
        let threads = rayon::current_num_threads();
        // Bytes the particle state moves per substep (read + write of x, v, F, C; reads of the rest).
        let bytes_per_particle = 2.0 * (12.0 + 12.0 + 36.0 + 36.0) + 4.0 * 4.0 + 4.0;
        if a.json {
            let j = serde_json::json!({
                "backend": format!("cpu ({threads} threads)"),
                "model": a.model.name(),
                "material": material.given,
                "particles": n,
                "substeps": a.substeps,
                "runs": a.runs,
                "threads": threads,
                "particle_substeps_per_s": median.round(),
                "all_particle_substeps_per_s": rates.iter().map(|r| r.round()).collect::<Vec<_>>(),
                "wall_s": walls,
                // Like the peers' `own_cores` and `particle_steps_per_cpu_s_median`: robust to a busy machine.
                "own_cores": cores,
                "particle_substeps_per_cpu_s": median_of(&cpu_rates).round(),
                "mean_position": mean,
                // The share of the transfers' SIMD lanes (groups of 8 particles) filled.
                "lane_fill": lane_fill,
                "particle_state_gb_per_s": median * bytes_per_particle / 1e9,
            });
            println!("{j}");
        } else {
            println!(
                "cpu ({threads} threads), {}: {n} particles × {} substeps: {:.3} M particle-substeps/s (median of {}), lane fill {lane_fill:.3}, mean position {:?}",
                a.model.name(),
                a.substeps,
                median / 1e6,
                a.runs,
                mean
            );
        }
        Ok(())
    })
}

fn median_of(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    s.get(s.len() / 2).copied().unwrap_or(f64::NAN)
}

/// User + system CPU seconds of this process (all threads).
fn process_cpu_seconds() -> f64 {
    // SAFETY: getrusage only writes the struct we pass.
    let mut ru: libc::rusage = unsafe { std::mem::zeroed() };
    if unsafe { libc::getrusage(libc::RUSAGE_SELF, &mut ru) } != 0 {
        return f64::NAN;
    }
    let t = |tv: libc::timeval| tv.tv_sec as f64 + tv.tv_usec as f64 * 1e-6;
    t(ru.ru_utime) + t(ru.ru_stime)
}
