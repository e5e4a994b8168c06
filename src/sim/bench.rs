//! The peers' reference jelly cube (`shared/bench/peers/README.md`): fixed-corotated jelly,
//! E = 1e4 Pa, ν = 0.3, ρ = 2000 kg/m³, gravity (0, 0, −5), grid n = 100 over [0, 2]³, dt = 1e-4,
//! a jittered lattice at spacing dx/2 centred in x, y with its bottom 3.5 cells above z = 0
//! (`benchutil.cube`'s recipe; our jitter comes from PCG, not numpy, so layouts match in law only).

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

pub fn jelly_material() -> Result<MaterialParams, SimError> {
    MaterialParams::resolve(&MaterialSpec::new("jelly", ModelKind::FixedCorotated, 1e4, 0.3, 2000.0))
}

/// The reference scene with about `n_target` particles (a cube of round(∛n)³).
pub fn jelly_cube(n_target: usize, seed: u64) -> Result<(SimConfig, ParticleSetup), SimError> {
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
        materials: vec![jelly_material()?],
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
