//! The stiff and extreme suite: every case runs with the automatic substep and must finish with
//! finite state and no spurious energy growth (> 1 % where nothing adds energy), or — where the
//! request cannot be met — fail with the solver's clear error. Particle counts stay tiny.

use splatbake::scene::{self, ModelKind, ReturnMap};
use splatbake::sim::cpu::CpuSolver;
use splatbake::sim::frames::{FrameDiagnostics, ParticleSetup};
use splatbake::sim::{
    Backend, BoundaryMode, ColliderParams, ColliderShape, MaterialParams, Motion, SimConfig, SimError,
};

fn mat(name: &str, model: ModelKind, e: f32, nu: f32, rho: f32) -> scene::Material {
    scene::Material {
        name: name.into(),
        model,
        youngs_modulus: e,
        nu,
        rho,
        alpha0: None,
        beta: None,
        xi: None,
        m: None,
        friction_angle_deg: None,
        return_map: ReturnMap::PseudoCenter,
        k: 2.0,
        weibull_modulus: None,
        flaw_length: None,
        flaw_seed: None,
        crack_band: None,
        shininess: None,
    }
}

fn resolve(m: scene::Material) -> MaterialParams {
    scene::solver::material_params(&m).unwrap_or_else(|e| panic!("{e}"))
}

fn config(dx: f32, fps: f32, materials: Vec<MaterialParams>, colliders: Vec<ColliderParams>) -> SimConfig {
    SimConfig {
        dx,
        domain_min: [-1.0; 3],
        domain_max: [1.0; 3],
        gravity: [0.0, 0.0, -9.81],
        fps,
        frames: 1,
        cfl: 0.4,
        fixed_substep: None,
        max_substep: None,
        materials,
        colliders,
        deterministic: true,
        track_total_deformation: false,
    }
}

fn ground(height: f32, mode: BoundaryMode) -> ColliderParams {
    ColliderParams { shape: ColliderShape::Ground { height }, mode, friction: 0.3, motion: Motion::Static }
}

/// Particles filling `inside` on a lattice of spacing `sp` within the box [lo, hi].
fn fill(lo: [f32; 3], hi: [f32; 3], sp: f32, inside: impl Fn([f32; 3]) -> Option<u32>) -> ParticleSetup {
    let mut s = ParticleSetup::default();
    let n: [usize; 3] = std::array::from_fn(|a| ((hi[a] - lo[a]) / sp).round() as usize);
    for i in 0..n[0] {
        for j in 0..n[1] {
            for k in 0..n[2] {
                let p = [lo[0] + (i as f32 + 0.5) * sp, lo[1] + (j as f32 + 0.5) * sp, lo[2] + (k as f32 + 0.5) * sp];
                if let Some(m) = inside(p) {
                    s.positions.push(p);
                    s.velocities.push([0.0; 3]);
                    s.volumes.push(sp * sp * sp);
                    s.material_ids.push(m);
                }
            }
        }
    }
    s
}

fn cube(center: [f32; 3], half: f32, sp: f32) -> ParticleSetup {
    fill(center.map(|c| c - half), center.map(|c| c + half), sp, |_| Some(0))
}

struct Outcome {
    frames: Vec<FrameDiagnostics>,
    energy0: f64,
    solver: CpuSolver,
}

fn run(cfg: SimConfig, setup: ParticleSetup, frames: u32) -> Result<Outcome, SimError> {
    let mut solver = CpuSolver::new(cfg, setup)?;
    let energy0 = solver.energies().total();
    let mut out = Vec::new();
    for _ in 0..frames {
        let f = solver.advance_frame()?;
        assert!(f.positions.iter().flatten().all(|c| c.is_finite()), "non-finite position");
        assert!(f.deformation.iter().flatten().all(|c| c.is_finite()), "non-finite F");
        out.push(f.diagnostics);
    }
    Ok(Outcome { frames: out, energy0, solver })
}

/// Finite state and total energy never above 1 % over the start.
fn assert_passive(o: &Outcome) {
    for d in &o.frames {
        let e = d.kinetic_energy + d.potential_energy + d.elastic_energy;
        assert!(e <= o.energy0 * 1.01 + 1e-9, "frame {}: energy {e} > 1.01 × {}", d.frame, o.energy0);
        assert!(d.min_j > 0.0 && d.max_j.is_finite());
    }
}

fn ok(r: Result<Outcome, SimError>) -> Outcome {
    r.unwrap_or_else(|e| panic!("{e}"))
}

#[test]
fn youngs_modulus_1e9_on_the_ground() {
    let m = resolve(mat("steel-ish", ModelKind::FixedCorotated, 1e9, 0.3, 7800.0));
    let bound = 0.4 * 0.05 / m.wave_speed();
    let cfg = config(0.05, 500.0, vec![m], vec![ground(0.0, BoundaryMode::Separate)]);
    let o = ok(run(cfg, cube([0.0, 0.0, 0.11], 0.1, 0.025), 2));
    assert!(
        o.frames[0].dt <= bound * (1.0 + 1e-9),
        "automatic dt {} must follow the 1e9 Pa wave speed",
        o.frames[0].dt
    );
    assert!(o.frames[0].substeps as f64 >= 0.002 / bound, "{} substeps", o.frames[0].substeps);
    assert_passive(&o);
}

#[test]
fn nearly_incompressible_nu_0499() {
    let m = resolve(mat("rubber", ModelKind::NeoHookean, 1e5, 0.499, 1000.0));
    let cfg = config(0.05, 50.0, vec![m], vec![ground(0.0, BoundaryMode::Separate)]);
    let o = ok(run(cfg, cube([0.0, 0.0, 0.15], 0.1, 0.025), 2));
    assert_passive(&o);
    let d = o.frames.last().map(|d| (d.min_j, d.max_j)).unwrap_or_default();
    assert!(d.0 > 0.97 && d.1 < 1.03, "ν = 0.499 must keep volume: J in {d:?}");
}

#[test]
fn bullet_500_m_per_s_through_jelly() {
    let mut jelly = mat("jelly", ModelKind::Nacc, 2e4, 0.45, 1000.0);
    jelly.alpha0 = Some(-0.04);
    let bullet = ColliderParams {
        shape: ColliderShape::Sphere { center: [-0.3, 0.0, 0.0], radius: 0.03 },
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        motion: Motion::translating([500.0, 0.0, 0.0]),
    };
    let mut cfg = config(0.025, 1000.0, vec![resolve(jelly)], vec![bullet]);
    cfg.gravity = [0.0; 3];
    let o = ok(run(cfg, cube([0.0; 3], 0.1, 0.0125), 2));
    // The bullet (0.5 m per frame) has passed through: material moved, damage grew, nothing blew up.
    assert!(o.frames[1].max_speed > 50.0, "bullet did not hit: max speed {}", o.frames[1].max_speed);
    assert!(o.frames[0].dt <= 0.4 * 0.025 / 500.0 + 1e-12, "dt {} must follow the bullet's speed", o.frames[0].dt);
    let alpha_grew = o.solver.particles().plastic.iter().any(|&a| a > -0.04 + 1e-4);
    assert!(alpha_grew, "no particle softened (α never rose)");
}

#[test]
fn watermelon_three_materials_dropped_from_2m() {
    let layer = |name: &str, e: f32, beta: f32| {
        let mut m = mat(name, ModelKind::Nacc, e, 0.38, 1000.0);
        m.alpha0 = Some(-0.04);
        m.beta = Some(beta);
        m.xi = Some(2.0);
        m.m = Some(2.36);
        resolve(m)
    };
    let materials = vec![layer("rind", 2e7, 2.0), layer("flesh", 1e7, 0.6), layer("seed", 1e4, 5.0)];
    let r = 0.1;
    let c = [0.0, 0.0, r + 0.01];
    let mut setup = fill([-r, -r, 0.01], [r, r, 2.0 * r + 0.01], 0.02, |p| {
        let d = ((p[0] - c[0]).powi(2) + (p[1] - c[1]).powi(2) + (p[2] - c[2]).powi(2)).sqrt();
        let seed = ((p[0] - 0.03).powi(2) + p[1].powi(2) + (p[2] - c[2]).powi(2)).sqrt() < 0.03;
        (d < r).then_some(if d > 0.8 * r {
            0
        } else if seed {
            2
        } else {
            1
        })
    });
    // Released from 2 m: it meets the ground at √(2 g h).
    let v = (2.0f32 * 9.81 * 2.0).sqrt();
    setup.velocities.iter_mut().for_each(|w| *w = [0.0, 0.0, -v]);
    assert!(setup.material_ids.contains(&2) && setup.material_ids.contains(&0));
    let cfg = config(0.04, 100.0, materials, vec![ground(0.0, BoundaryMode::Separate)]);
    let o = ok(run(cfg, setup, 3));
    assert_passive(&o);
    let lowest = o.solver.particles().x.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    assert!(lowest > -0.04, "fell through the ground: z = {lowest}");
}

#[test]
fn near_collapse_compression_by_a_press() {
    let m = resolve(mat("foam", ModelKind::NeoHookean, 1e4, 0.2, 500.0));
    let press = ColliderParams {
        shape: ColliderShape::aligned_box([0.0, 0.0, 0.3], [0.5, 0.5, 0.1]),
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        // Down 0.16 m in 0.1 s: the 0.2 m block ends at 20 % of its height.
        motion: Motion::translation_keys(&[[0.0, 0.0, 0.0, 0.3], [0.1, 0.0, 0.0, 0.14], [1.0, 0.0, 0.0, 0.14]]),
    };
    let cfg = config(0.04, 50.0, vec![m], vec![ground(0.0, BoundaryMode::Sticky), press]);
    // The automatic substep follows the press (a kinematic collider moving 1.6 m/s): the run
    // must finish, compressed but not inverted, and no particle may pass through the ground.
    let o = ok(run(cfg, cube([0.0, 0.0, 0.1], 0.1, 0.02), 6));
    let d = o.frames.last().map(|d| d.min_j).unwrap_or(1.0);
    assert!(d < 0.6 && d > 0.0, "press did not compress (or inverted): min J {d}");
    let lowest = o.solver.particles().x.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    assert!(lowest > -0.04, "pressed through the ground: z = {lowest}");
}

#[test]
fn one_particle_per_cell() {
    let m = resolve(mat("jelly", ModelKind::FixedCorotated, 5e4, 0.3, 1000.0));
    let cfg = config(0.04, 50.0, vec![m], vec![ground(0.0, BoundaryMode::Separate)]);
    let o = ok(run(cfg, cube([0.0, 0.0, 0.2], 0.12, 0.04), 4));
    assert_passive(&o);
}

#[test]
fn particles_leaving_the_domain_are_frozen() {
    let m = resolve(mat("jelly", ModelKind::FixedCorotated, 1e4, 0.3, 1000.0));
    let mut cfg = config(0.05, 25.0, vec![m], vec![]);
    cfg.gravity = [0.0; 3];
    let mut setup = cube([0.7, 0.0, 0.0], 0.1, 0.025);
    setup.velocities.iter_mut().for_each(|v| *v = [5.0, 0.0, 0.0]);
    let o = ok(run(cfg, setup, 3));
    assert_eq!(o.solver.escaped(), o.solver.particles().len(), "all particles should have left");
    assert_passive(&o);
}

#[test]
fn far_too_large_substep_is_refused_with_the_bound() {
    let m = resolve(mat("stiff", ModelKind::FixedCorotated, 1e8, 0.3, 1000.0));
    let mut cfg = config(0.05, 24.0, vec![m], vec![]);
    cfg.fixed_substep = Some(1e-2);
    let err = CpuSolver::new(cfg, cube([0.0; 3], 0.05, 0.025)).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("stable bound") && err.contains("stiff"), "{err}");
}

#[test]
fn weakly_compressible_fluid_in_a_tank() {
    let m = resolve(mat("milk", ModelKind::Fluid, 1e5, 0.3, 1030.0));
    let walls = ColliderParams {
        shape: ColliderShape::Walls { cells: splatbake::sim::DEFAULT_WALL_CELLS },
        mode: BoundaryMode::Separate,
        friction: 0.0,
        motion: Motion::Static,
    };
    let mut cfg = config(0.04, 25.0, vec![m], vec![walls]);
    cfg.domain_min = [-0.3, -0.3, 0.0];
    cfg.domain_max = [0.3, 0.3, 0.6];
    let o = ok(run(cfg, fill([-0.2, -0.2, 0.1], [0.0, 0.2, 0.4], 0.02, |_| Some(0)), 4));
    assert_passive(&o);
}

#[test]
fn drucker_prager_sand_column_collapses() {
    let mut sand = mat("sand", ModelKind::DruckerPrager, 3.5e5, 0.3, 1600.0);
    sand.friction_angle_deg = Some(30.0);
    let cfg = config(0.04, 25.0, vec![resolve(sand)], vec![ground(0.0, BoundaryMode::Sticky)]);
    let o = ok(run(cfg, fill([-0.06, -0.06, 0.0], [0.06, 0.06, 0.36], 0.02, |_| Some(0)), 6));
    assert_passive(&o);
    let top = o.solver.particles().x.iter().map(|p| p[2]).fold(f32::NEG_INFINITY, f32::max);
    assert!(top < 0.34, "the column did not slump: top at {top}");
}

#[test]
fn rigid_block_on_soft_jelly() {
    let rigid = resolve(mat("sugar", ModelKind::Rigid, 1e9, 0.3, 1500.0));
    let jelly = resolve(mat("jelly", ModelKind::FixedCorotated, 2e4, 0.3, 1000.0));
    let cfg = config(0.04, 500.0, vec![rigid, jelly], vec![ground(0.0, BoundaryMode::Sticky)]);
    let setup = fill([-0.12, -0.12, 0.0], [0.12, 0.12, 0.3], 0.02, |p| Some(if p[2] > 0.2 { 0 } else { 1 }));
    let o = ok(run(cfg, setup, 2));
    assert_passive(&o);
    // The stiff part stays rigid while the jelly under it deforms.
    let p = o.solver.particles();
    let worst = (0..p.len())
        .filter(|&i| p.material[i] == 0)
        .map(|i| {
            let f = p.f[i];
            let j = f[0] * (f[4] * f[8] - f[5] * f[7]) - f[1] * (f[3] * f[8] - f[5] * f[6])
                + f[2] * (f[3] * f[7] - f[4] * f[6]);
            (j - 1.0).abs()
        })
        .fold(0.0, f32::max);
    assert!(worst < 1e-3, "rigid material changed volume by {worst}");
}

#[test]
fn nacc_bar_torn_apart_softens_and_stays_finite() {
    for map in [ReturnMap::PseudoCenter, ReturnMap::Center, ReturnMap::ClosestPoint] {
        let mut m = mat("dough", ModelKind::Nacc, 1e4, 0.3, 1000.0);
        m.return_map = map;
        m.alpha0 = Some(-0.04);
        m.beta = Some(0.3);
        let grip = |x: f32, v: f32| ColliderParams {
            shape: ColliderShape::aligned_box([x, 0.0, 0.0], [0.04, 0.2, 0.2]),
            mode: BoundaryMode::Sticky,
            friction: 0.0,
            motion: Motion::translating([v, 0.0, 0.0]),
        };
        let mut cfg = config(0.03, 50.0, vec![resolve(m)], vec![grip(-0.2, -1.0), grip(0.2, 1.0)]);
        cfg.gravity = [0.0; 3];
        let o = ok(run(cfg, fill([-0.24, -0.06, -0.06], [0.24, 0.06, 0.06], 0.015, |_| Some(0)), 3));
        let max_alpha = o.solver.particles().plastic.iter().copied().fold(f32::NEG_INFINITY, f32::max);
        assert!(max_alpha > 0.0, "{map:?}: tension must soften to fracture (α > 0), got {max_alpha}");
    }
}

#[test]
fn spinning_body_keeps_angular_momentum() {
    let m = resolve(mat("jelly", ModelKind::FixedCorotated, 5e4, 0.3, 1000.0));
    let mut cfg = config(0.04, 50.0, vec![m], vec![]);
    cfg.gravity = [0.0; 3];
    let mut setup = cube([0.0; 3], 0.12, 0.02);
    setup.velocities = setup.positions.iter().map(|p| [-p[1] * 4.0, p[0] * 4.0, 0.0]).collect();
    let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    let l0 = s.energies().angular_momentum[2];
    let mut l = l0;
    for _ in 0..5 {
        l = s.advance_frame().unwrap_or_else(|e| panic!("{e}")).diagnostics.angular_momentum[2];
    }
    // APIC conserves angular momentum exactly up to f32 rounding.
    assert!(((l - l0) / l0).abs() < 1e-3, "L drifted from {l0} to {l}");
}

#[test]
fn high_speed_impact_on_sticky_ground() {
    let m = resolve(mat("jelly", ModelKind::NeoHookean, 1e5, 0.35, 1000.0));
    let cfg = config(0.04, 500.0, vec![m], vec![ground(0.0, BoundaryMode::Sticky)]);
    let mut setup = cube([0.0, 0.0, 0.14], 0.1, 0.02);
    setup.velocities.iter_mut().for_each(|v| *v = [0.0, 0.0, -50.0]);
    // 50 m/s sets the substep (CFL on the particle speed): the run must finish, lose energy to
    // the sticky ground rather than gain it, and stop the cube at the ground.
    let o = ok(run(cfg, setup, 3));
    assert_passive(&o);
    let lowest = o.solver.particles().x.iter().map(|p| p[2]).fold(f32::INFINITY, f32::min);
    assert!(lowest > -0.04, "went through the ground: z = {lowest}");
    let last = o.frames.last().unwrap();
    assert!(last.max_speed < 50.0, "the ground did not slow the cube: {} m/s", last.max_speed);
}
