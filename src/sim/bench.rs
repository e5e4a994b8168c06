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
        // The peers kill outward velocity near the faces: our walls in `separate` mode.
        colliders: vec![ColliderParams {
            shape: ColliderShape::Walls,
            mode: BoundaryMode::Separate,
            friction: 0.0,
            motion: Motion::Static,
        }],
        deterministic: true,
    };
    Ok((config, setup))
}
