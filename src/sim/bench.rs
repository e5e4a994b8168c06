//! The peers' reference jelly cube (`shared/bench/peers/README.md`): fixed-corotated jelly,
//! E = 1e4 Pa, ν = 0.3, ρ = 2000 kg/m³, gravity (0, 0, −5), grid n = 100 over [0, 2]³, dt = 1e-4,
//! a jittered lattice at spacing dx/2 centred in x, y with its bottom 3.5 cells above z = 0
//! (`benchutil.cube`'s recipe; our jitter comes from PCG, not numpy, so layouts match in law only).
//!
//! `bench mpm --model` swaps the material and keeps the rest (ρ = 2000, the grid, dt, the walls):
//! see [`material`] for what each model takes.

use rand::{Rng, SeedableRng};

use crate::sim::frames::ParticleSetup;
use crate::sim::params::{
    BoundaryMode, ColliderParams, ColliderShape, MaterialParams, MaterialSpec, ModelKind, Motion, SimConfig,
};
use crate::sim::SimError;

pub const GRID_LIM: f32 = 2.0;
pub const N_GRID: u32 = 100;
pub const DT: f64 = 1e-4;
/// The peers' `bound`: nodes with index < 3 (or ≥ n − 3) on an axis are boundary nodes.
pub const PEER_BOUND_CELLS: u32 = 3;

/// The bench's density for every model (the peers' jelly's).
pub const RHO: f32 = 2000.0;

pub fn jelly_material() -> Result<MaterialParams, SimError> {
    MaterialParams::resolve(&MaterialSpec::new("jelly", ModelKind::FixedCorotated, 1e4, 0.3, RHO))
}

/// A bench material and the parameters it was given, by their scene-file names (for `--json`).
#[derive(Debug, Clone)]
pub struct BenchMaterial {
    pub params: MaterialParams,
    pub given: serde_json::Value,
}

/// The cube's material for `model`, always at ρ = 2000 kg/m³:
/// - `fixed_corotated`: the peers' jelly, E 1e4 Pa, ν 0.3 (the default; [`jelly_material`]).
/// - `neo_hookean`: the same E and ν.
/// - `nacc`: Table A1's jelly row as `fixtures/paper/fig1_jelly_bullet.toml` gives it, E 2000 Pa,
///   ν 0.45, α0 −0.5, β 1, ξ 2, M 2.36, with the scene's default return map (pseudo-centre,
///   k = 2); only Table A1's ρ = 2 is replaced by the bench's 2000.
/// - `drucker_prager`: sand after Klár et al. 2016, E 3.537e5 Pa, ν 0.3, friction angle 30°
///   (the scene default; `fixtures/paper/sandcastle.toml` is NACC sand, E/ρ = 25 m²/s², too soft
///   to hold the bench's 0.46 m cube at ρ 2000 without collapsing).
/// - `fluid`: weakly compressible water with `fixtures/paper/milk.toml`'s E/ρ = 100 m²/s² and
///   ν 0.3 at ρ 2000, i.e. E 2e5 Pa (bulk modulus 1.7e5 Pa, sound speed 9 m/s: 0.05 cells per
///   substep at dt 1e-4).
///
/// `rigid` is refused: a rigid body is projected per object, which this one-cube scene does not
/// exercise.
pub fn material(model: ModelKind) -> Result<BenchMaterial, SimError> {
    let mut spec = MaterialSpec::new(model.name(), model, 1e4, 0.3, RHO);
    let given = match model {
        ModelKind::FixedCorotated | ModelKind::NeoHookean => serde_json::json!({"E": 1e4, "nu": 0.3, "rho": RHO}),
        ModelKind::Nacc => {
            (spec.youngs, spec.nu) = (2000.0, 0.45);
            (spec.alpha0, spec.beta, spec.xi, spec.m) = (Some(-0.5), Some(1.0), Some(2.0), Some(2.36));
            serde_json::json!({
                "E": 2000.0, "nu": 0.45, "rho": RHO, "alpha0": -0.5, "beta": 1.0, "xi": 2.0, "M": 2.36,
                "k": spec.k, "return_map": spec.return_map,
            })
        }
        ModelKind::DruckerPrager => {
            (spec.youngs, spec.friction_angle_deg) = (3.537e5, Some(30.0));
            serde_json::json!({"E": 3.537e5, "nu": 0.3, "rho": RHO, "friction_angle_deg": 30.0})
        }
        ModelKind::Fluid => {
            spec.youngs = 2e5;
            serde_json::json!({"E": 2e5, "nu": 0.3, "rho": RHO})
        }
        ModelKind::Rigid => {
            return Err(SimError::InvalidMaterial {
                material: "bench".into(),
                field: "model",
                message:
                    "the bench has no rigid scene; pick fixed_corotated, neo_hookean, nacc, drucker_prager or fluid"
                        .into(),
            })
        }
    };
    Ok(BenchMaterial { params: MaterialParams::resolve(&spec)?, given })
}

/// The reference scene with about `n_target` particles (a cube of round(∛n)³).
pub fn jelly_cube(n_target: usize, seed: u64) -> Result<(SimConfig, ParticleSetup), SimError> {
    cube(n_target, seed, jelly_material()?)
}

/// The reference scene with its material replaced by `material` (see [`material`]).
pub fn cube(n_target: usize, seed: u64, material: MaterialParams) -> Result<(SimConfig, ParticleSetup), SimError> {
    let dx = GRID_LIM / N_GRID as f32;
    let sp = dx / 2.0;
    let s = (n_target as f64).cbrt().round().max(1.0) as usize;
    let mut rng = rand_pcg::Pcg64::seed_from_u64(seed);
    let mut setup = ParticleSetup::default();
    let shift = GRID_LIM / 2.0 - s as f32 * sp / 2.0;
    for i in 0..s {
        for j in 0..s {
            for k in 0..s {
                let jit =
                    |c: usize, rng: &mut rand_pcg::Pcg64| (c as f32 + 0.5 + rng.random_range(-0.25f32..0.25)) * sp;
                let x = jit(i, &mut rng) + shift;
                let y = jit(j, &mut rng) + shift;
                let z = jit(k, &mut rng) + 3.5 * dx;
                setup.positions.push([x, y, z]);
                setup.velocities.push([0.0; 3]);
                setup.volumes.push(sp * sp * sp);
                setup.material_ids.push(0);
            }
        }
    }
    let config = SimConfig {
        dx,
        domain_min: [0.0; 3],
        domain_max: [GRID_LIM; 3],
        gravity: [0.0, 0.0, -5.0],
        fps: 24.0,
        frames: 1,
        cfl: 0.4,
        fixed_substep: Some(DT as f32),
        max_substep: None,
        materials: vec![material],
        // The peers kill the outward velocity of every node within `bound = 3` cells of a face:
        // our walls, three cells deep, in `separate` mode without friction.
        colliders: vec![ColliderParams {
            shape: ColliderShape::Walls { cells: PEER_BOUND_CELLS },
            mode: BoundaryMode::Separate,
            friction: 0.0,
            motion: Motion::Static,
        }],
        deterministic: true,
        track_total_deformation: false,
    };
    Ok((config, setup))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::cpu::CpuSolver;

    /// Mean particle height after `substeps` substeps, with walls `cells` deep.
    fn mean_height(n: usize, cells: u32, substeps: u32) -> f64 {
        let (mut config, setup) = jelly_cube(n, 0).expect("scene");
        config.colliders[0].shape = ColliderShape::Walls { cells };
        let mut solver = CpuSolver::new(config, setup).expect("solver");
        solver.run_substeps(DT, substeps).expect("substeps");
        let x = &solver.particles().x;
        x.iter().map(|p| p[2] as f64).sum::<f64>() / x.len() as f64
    }

    /// Every benchable model's material resolves, names in `given` what it was set to, and the
    /// default is the peers' jelly itself.
    #[test]
    fn bench_materials_match_what_they_report() {
        for model in ModelKind::ALL.into_iter().filter(|&k| k != ModelKind::Rigid) {
            let m = material(model).expect("material");
            assert_eq!(m.params.model, model);
            let g = |k: &str| m.given[k].as_f64().unwrap_or(f64::NAN) as f32;
            assert_eq!((g("E"), g("nu"), g("rho")), (m.params.youngs, m.params.nu, m.params.rho), "{model:?}");
            if model == ModelKind::Nacc {
                let got = (g("alpha0"), g("beta"), g("xi"), g("M"), g("k"));
                assert_eq!(got, (m.params.alpha0, m.params.beta, m.params.xi, m.params.m, m.params.k));
            }
        }
        assert!(material(ModelKind::Rigid).is_err());
        let mut jelly = material(ModelKind::FixedCorotated).expect("jelly").params;
        jelly.name = "jelly".into();
        assert_eq!(jelly, jelly_material().expect("jelly"));
    }

    /// The lattice at dx/2 puts 8 particles in each cell of an even cube, so every transfer lane is
    /// full; an odd cube (9³) sits a quarter cell off the grid and the jitter spreads it over more
    /// cells. The reference counts the first P2G's groups from the positions: per 4³-cell block,
    /// each cell's whole groups Σ⌊n_cell / 8⌋ and the leftovers packed ⌈Σ (n_cell mod 8) / 8⌉.
    /// Grouping by cell alone (Σ⌈n_cell / 8⌉) gave the odd cube 0.28.
    #[test]
    fn lane_fill_counts_the_cells_groups() {
        for n in [1000, 729] {
            let (config, setup) = jelly_cube(n, 0).expect("scene");
            let mut per_block = std::collections::HashMap::new();
            for p in &setup.positions {
                let inv_dx = 1.0 / config.dx;
                let cell: [i32; 3] =
                    std::array::from_fn(|a| ((p[a] - config.domain_min[a]) * inv_dx - 0.5).floor() as i32);
                let block = cell.map(|c| c.div_euclid(4));
                let cells = per_block.entry(block).or_insert_with(std::collections::HashMap::new);
                *cells.entry(cell).or_insert(0usize) += 1;
            }
            let groups: usize = per_block
                .values()
                .map(|cells| {
                    let whole: usize = cells.values().map(|c| c / 8).sum();
                    whole + cells.values().map(|c| c % 8).sum::<usize>().div_ceil(8)
                })
                .sum();
            let by_cell: usize = per_block.values().flat_map(|cells| cells.values()).map(|c| c.div_ceil(8)).sum();
            eprintln!(
                "{n}: fill {} (by cell alone {})",
                setup.len() as f64 / (groups * 8) as f64,
                setup.len() as f64 / (by_cell * 8) as f64
            );
            let want = setup.len() as f64 / (groups * 8) as f64;
            let mut solver = CpuSolver::new(config, setup).expect("solver");
            solver.run_substeps(DT, 1).expect("substep");
            assert!((solver.lane_fill() - want).abs() < 1e-12, "{n}: {} vs {want}", solver.lane_fill());
            assert_eq!(want == 1.0, n == 1000, "{n}: {want}");
        }
    }

    /// The peers' rule on the peers' scene: Taichi 1.7.4's MLS-MPM
    /// (`shared/bench/peers/taichi_mlsmpm_bench.py --n 1000 --threads 2 --steps 3000 --runs 1
    /// --warmup 0`, i.e. its first substep plus 3000 = 3001 substeps, 0.3001 s) ends with mean
    /// z = 0.105503 m for the 10³-particle cube. Ours gave 0.105520 (numpy's and PCG's jitter
    /// draws differ); the tolerance is the 4e-4 m. The old two-cell walls gave 0.096283.
    #[test]
    fn mean_height_after_0_3_s_matches_the_peers_boundary_rule() {
        const TAICHI_MEAN_Z: f64 = 0.105503;
        let ours = mean_height(1000, PEER_BOUND_CELLS, 3001);
        let two_cells = mean_height(1000, 2, 3001);
        eprintln!(
            "mean z after 3001 substeps: {ours} (3-cell walls), {two_cells} (2-cell walls), Taichi {TAICHI_MEAN_Z}"
        );
        assert!((ours - TAICHI_MEAN_Z).abs() < 4e-4, "mean z {ours} vs Taichi {TAICHI_MEAN_Z}");
        assert!(TAICHI_MEAN_Z - two_cells > 5e-3, "two-cell walls should sit lower: {two_cells}");
    }
}
