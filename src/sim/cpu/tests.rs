//! Solver checks on tiny problems: free fall against the analytic parabola, momentum
//! conservation of a free body, bit-identical runs and checkpoint/restore.

use super::*;
use crate::sim::params::{
    BoundaryMode, ColliderParams, ColliderShape, MaterialParams, MaterialSpec, ModelKind, Motion,
};

pub(crate) fn material(model: ModelKind, e: f32, nu: f32, rho: f32) -> MaterialParams {
    MaterialParams::resolve(&MaterialSpec::new(&format!("{model:?}"), model, e, nu, rho))
        .unwrap_or_else(|e| panic!("{e}"))
}

/// A cube of `n³` particles at spacing dx/2 centred at `center`.
pub(crate) fn cube(center: [f32; 3], n: usize, dx: f32, material: u32) -> ParticleSetup {
    let h = dx / 2.0;
    let mut s = ParticleSetup::default();
    for i in 0..n {
        for j in 0..n {
            for k in 0..n {
                let o = |c: usize, a: usize| center[a] + (c as f32 - (n as f32 - 1.0) / 2.0) * h;
                s.positions.push([o(i, 0), o(j, 1), o(k, 2)]);
                s.velocities.push([0.0; 3]);
                s.volumes.push(h * h * h);
                s.material_ids.push(material);
            }
        }
    }
    s
}

pub(crate) fn config(dx: f32, materials: Vec<MaterialParams>, gravity: [f32; 3]) -> SimConfig {
    SimConfig {
        dx,
        domain_min: [0.0; 3],
        domain_max: [1.0; 3],
        gravity,
        fps: 50.0,
        frames: 10,
        cfl: 0.4,
        fixed_substep: None,
        max_substep: None,
        materials,
        colliders: vec![],
        deterministic: true,
        track_total_deformation: false,
    }
}

#[test]
fn free_fall_matches_the_parabola() {
    let mut cfg = config(0.05, vec![material(ModelKind::FixedCorotated, 1e4, 0.3, 1000.0)], [0.0, 0.0, -9.81]);
    cfg.fixed_substep = Some(1e-3);
    let setup = cube([0.5, 0.5, 0.8], 6, 0.05, 0);
    let z0: f64 = setup.positions.iter().map(|p| p[2] as f64).sum::<f64>() / setup.len() as f64;
    let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    let mut last = FrameState::default();
    for _ in 0..10 {
        last = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    }
    let t = s.time();
    assert!((t - 0.2).abs() < 1e-9, "time {t}");
    let z: f64 = last.positions.iter().map(|p| p[2] as f64).sum::<f64>() / last.positions.len() as f64;
    let expect = z0 - 0.5 * 9.81 * t * t;
    // Symplectic Euler lands ½ g t dt below the parabola (first order in dt); nothing else may add error.
    let dt = 1e-3;
    assert_eq!(last.diagnostics.substeps, 20);
    let lag = 0.5 * 9.81 * t * dt;
    assert!((z - (expect - lag)).abs() < 0.1 * lag, "z {z} vs {expect} - {lag}");
    let vz: f64 = last.velocities.iter().map(|v| v[2] as f64).sum::<f64>() / last.velocities.len() as f64;
    assert!((vz + 9.81 * t).abs() < 1e-3, "vz {vz}");
    assert!(last.diagnostics.max_j < 1.001 && last.diagnostics.min_j > 0.999);
}

fn spinning_run(threads: usize) -> (Vec<u8>, Vec<FrameDiagnostics>) {
    let pool = rayon::ThreadPoolBuilder::new().num_threads(threads).build().unwrap_or_else(|e| panic!("{e}"));
    pool.install(|| {
        let cfg = config(0.05, vec![material(ModelKind::Nacc, 2e4, 0.3, 1000.0)], [0.0, 0.0, -9.81]);
        let mut setup = cube([0.5, 0.5, 0.5], 8, 0.05, 0);
        for (p, v) in setup.positions.iter().zip(setup.velocities.iter_mut()) {
            *v = [-(p[1] - 0.5) * 3.0, (p[0] - 0.5) * 3.0, 0.3];
        }
        let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
        let d = (0..4).map(|_| s.advance_frame().unwrap_or_else(|e| panic!("{e}")).diagnostics).collect();
        (s.checkpoint(), d)
    })
}

#[test]
fn runs_are_bit_identical_for_any_thread_count() {
    let (a, da) = spinning_run(1);
    let (b, _) = spinning_run(2);
    let (c, _) = spinning_run(3);
    assert_eq!(a, b);
    assert_eq!(a, c);
    // Free body under gravity only: horizontal momentum stays zero, vertical follows m g t.
    let last = &da[3];
    assert!(last.momentum[0].abs() < 1e-4 && last.momentum[1].abs() < 1e-4, "{:?}", last.momentum);
}

#[test]
fn checkpoint_restore_continues_bit_identically() {
    let cfg = config(0.05, vec![material(ModelKind::NeoHookean, 1e4, 0.3, 1000.0)], [0.0, 0.0, -9.81]);
    let mut cfg = cfg;
    cfg.colliders.push(ColliderParams {
        shape: ColliderShape::Ground { height: 0.3 },
        mode: BoundaryMode::Separate,
        friction: 0.3,
        motion: Motion::Static,
    });
    let setup = cube([0.5, 0.5, 0.45], 6, 0.05, 0);
    let mut a = CpuSolver::new(cfg.clone(), setup.clone()).unwrap_or_else(|e| panic!("{e}"));
    for _ in 0..3 {
        a.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    }
    let ck = a.checkpoint();
    let fa = a.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    let mut b = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    b.restore(&ck).unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(b.frame(), 3);
    let fb = b.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(fa.positions, fb.positions);
    assert_eq!(fa.deformation, fb.deformation);
    assert!(b.restore(&ck[..ck.len() - 1]).is_err());
    // It landed on the ground at z = 0.3 and stays above it (within a cell).
    assert!(fb.positions.iter().all(|p| p[2] > 0.3 - 0.05), "fell through the ground");
}

#[test]
fn too_large_fixed_substep_is_refused() {
    let mut cfg = config(0.05, vec![material(ModelKind::FixedCorotated, 1e9, 0.3, 1000.0)], [0.0; 3]);
    cfg.fixed_substep = Some(1e-3);
    let err = CpuSolver::new(cfg, cube([0.5; 3], 2, 0.05, 0)).err().map(|e| e.to_string()).unwrap_or_default();
    assert!(err.contains("stable bound"), "{err}");
}

/// The per-substep energy (P2G's Σ V⁰ψ plus G2P's kinetic and potential sums, plus frozen
/// particles) is the same quantity `energies()` computes with a full pass at the frame end.
#[test]
fn per_substep_energy_matches_the_full_pass() {
    for (model, v0) in [(ModelKind::Nacc, 0.3f32), (ModelKind::FixedCorotated, 3.0)] {
        let cfg = config(0.05, vec![material(model, 2e4, 0.3, 1000.0)], [0.0, 0.0, -9.81]);
        // The fast cube runs into the domain's +x face, so particles freeze on the way.
        let mut setup = cube([0.8, 0.5, 0.5], 6, 0.05, 0);
        for (p, v) in setup.positions.iter().zip(setup.velocities.iter_mut()) {
            *v = [v0, -(p[0] - 0.8) * 2.0, 0.0];
        }
        let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
        for _ in 0..4 {
            s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
            let full = s.energies().total();
            assert!((s.substep_energy - full).abs() <= 1e-5 * full.abs(), "{model:?}: {} vs {full}", s.substep_energy);
        }
        if v0 > 1.0 {
            assert!(s.escaped() > 0, "the fast cube should have left the domain in part");
        }
    }
}

/// The growth guard runs every substep: with the reference energy lowered, the bake stops after
/// the first substep of the frame, naming it, not at the frame's end.
#[test]
fn energy_growth_stops_the_run_in_the_substep() {
    let cfg = config(0.05, vec![material(ModelKind::FixedCorotated, 1e4, 0.3, 1000.0)], [0.0; 3]);
    let mut setup = cube([0.5; 3], 6, 0.05, 0);
    setup.velocities.iter_mut().for_each(|v| *v = [0.5, 0.0, 0.0]);
    let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    assert!(s.next_substep() < 0.5 / s.config().fps as f64, "the frame must need several substeps");
    s.guard.energy0 *= 0.9;
    match s.advance_frame() {
        Err(e @ SimError::Unstable { frame: 0, substep: 0, .. }) => {
            assert!(e.to_string().contains("total energy grew"), "{e}");
            assert_eq!(s.substeps(), 1, "the guard must fire in the substep, not at the frame end");
        }
        other => panic!("expected an energy-growth error in substep 0, got {:?}", other.map(|f| f.diagnostics)),
    }
}

/// A fruit-like NACC cube (Table A1's row) thrown at the ground, with the total F tracked.
fn thrown_fruit(model: ModelKind) -> (FrameState, Vec<u8>, CpuSolver) {
    let mut spec = MaterialSpec::new("fruit", model, 2000.0, 0.38, 2.0);
    spec.alpha0 = Some(-0.04);
    let fruit = MaterialParams::resolve(&spec).unwrap_or_else(|e| panic!("{e}"));
    let mut cfg = config(0.04, vec![fruit], [0.0, 0.0, -9.81]);
    cfg.track_total_deformation = true;
    cfg.colliders.push(ColliderParams {
        shape: ColliderShape::Ground { height: 0.1 },
        mode: BoundaryMode::Separate,
        friction: 0.5,
        motion: Motion::Static,
    });
    let mut setup = cube([0.5, 0.5, 0.25], 8, 0.04, 0);
    setup.velocities.iter_mut().for_each(|v| *v = [1.0, 0.0, -12.0]);
    let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    let mut last = FrameState::default();
    for _ in 0..3 {
        last = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    }
    let checkpoint = s.checkpoint();
    (last, checkpoint, s)
}

/// F = F^E F^P, and NACC's hardening is α − α0 = ln det F^P (eq. A16 summed), so the tracked
/// total F must satisfy ln det F − ln det F^E = α − α0 for every particle: an independent check
/// of the integration against the return mapping's own bookkeeping.
#[test]
fn total_deformation_carries_the_plastic_volume_nacc_records() {
    let (state, _, s) = thrown_fruit(ModelKind::Nacc);
    let alpha0 = s.config().materials[0].alpha0;
    let ln_det = |f: &[f32; 9]| (Matrix3::from_row_slice(f).cast::<f64>().determinant()).ln();
    let mut worst: f64 = 0.0;
    let mut most_plastic: f64 = 0.0;
    for i in 0..state.positions.len() {
        let plastic_volume = (state.plastic[i] - alpha0) as f64;
        most_plastic = most_plastic.max(plastic_volume.abs());
        let gap = ln_det(&state.total_deformation[i]) - ln_det(&state.deformation[i]) - plastic_volume;
        worst = worst.max(gap.abs());
    }
    assert!(most_plastic > 0.05, "the throw must deform the cube plastically (max |α − α0| {most_plastic})");
    assert!(worst < 5e-4, "ln det F − ln det F^E − (α − α0) reaches {worst} (max |α − α0| {most_plastic})");
}

/// Without plasticity the total F is F^E (up to the order of the f32 sums), and the tracked F
/// survives a checkpoint.
#[test]
fn total_deformation_is_elastic_f_without_plasticity_and_is_checkpointed() {
    let (state, checkpoint, mut s) = thrown_fruit(ModelKind::FixedCorotated);
    let gap = state
        .total_deformation
        .iter()
        .zip(&state.deformation)
        .flat_map(|(t, e)| t.iter().zip(e).map(|(a, b)| (a - b).abs()))
        .fold(0.0f32, f32::max);
    assert!(gap < 1e-4, "total F − F^E reaches {gap}");
    assert!(state.deformation.iter().any(|f| (f[0] - 1.0).abs() > 1e-2), "the throw must deform the cube");
    let next = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    s.restore(&checkpoint).unwrap_or_else(|e| panic!("{e}"));
    let again = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(next.total_deformation, again.total_deformation);
}

/// A blade thinner than a cell sweeping down between two node planes: as given it touches no
/// node and would pass through unseen (nothing moves); resolved on the grid (half-size dx/2) it
/// drives the material under its path down, further than the rest of the grounded block.
#[test]
fn a_blade_thinner_than_a_cell_still_cuts() {
    let dx = 0.01;
    let settings = crate::sim::params::SimSettings {
        dx: Some(dx),
        domain_min: Some([0.0; 3]),
        domain_max: Some([1.0; 3]),
        gravity: [0.0; 3],
        fps: 50.0,
        frames: 3,
        cfl: 0.4,
        substep: None,
        max_substep: None,
        deterministic: true,
        track_total_deformation: false,
    };
    // Nodes sit at x = 0.50 and 0.51; the blade spans 0.503..0.507.
    let blade = ColliderShape::aligned_box([0.505, 0.5, 0.56], [0.002, 0.2, 0.01]);
    let given =
        ColliderParams::new(blade.clone(), BoundaryMode::Sticky, 0.0, Motion::translating([0.0, 0.0, -1.0]), 0)
            .unwrap_or_else(|e| panic!("{e}"));
    let touches = |shape: &ColliderShape| {
        (0..=100).any(|i| {
            let x = [i as f64 * dx as f64, 0.5, 0.56];
            let c = ColliderParams { shape: shape.clone(), mode: BoundaryMode::Sticky, friction: 0.0, motion: Motion::Static };
            crate::sim::colliders::place(&c, 0.0).sdf(x).is_some_and(|(phi, _, _)| phi <= 1e-3 * dx as f64)
        })
    };
    assert!(!touches(&blade), "the test's blade should miss every node as given");
    let setup = cube([0.5, 0.5, 0.5], 20, dx, 0);
    let materials = vec![material(ModelKind::FixedCorotated, 2e3, 0.3, 2.0)];
    // The block rests on sticky ground, so only a cut can move part of it.
    let ground =
        ColliderParams::new(ColliderShape::Ground { height: 0.445 }, BoundaryMode::Sticky, 0.0, Motion::Static, 1)
            .unwrap_or_else(|e| panic!("{e}"));
    let cfg = SimConfig::resolve(&settings, materials, vec![given, ground], &setup).unwrap_or_else(|e| panic!("{e}"));
    assert!(touches(&cfg.colliders[0].shape), "{:?}", cfg.colliders[0].shape);
    let rest = setup.positions.clone();
    let run = |cfg: SimConfig| {
        let mut s = CpuSolver::new(cfg, setup.clone()).unwrap_or_else(|e| panic!("{e}"));
        let mut last = FrameState::default();
        for _ in 0..3 {
            last = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
        }
        let mean_dz = |keep: &dyn Fn(f32) -> bool| {
            let moved: Vec<f32> = (0..rest.len())
                .filter(|&i| keep((rest[i][0] - 0.505).abs()))
                .map(|i| last.positions[i][2] - rest[i][2])
                .collect();
            moved.iter().sum::<f32>() / moved.len().max(1) as f32
        };
        (mean_dz(&|d| d < 0.01), mean_dz(&|d| d > 0.03))
    };
    // As given, the blade slips between the nodes: nothing moves.
    let mut unresolved = cfg.clone();
    unresolved.colliders[0].shape = blade;
    let (under, away) = run(unresolved);
    assert!(under.abs() < 1e-4 && away.abs() < 1e-4, "{under} {away}");
    let (under, away) = run(cfg);
    assert!(under < -0.01, "the material under the blade did not move down: mean dz {under}");
    assert!(under < 1.5 * away, "the blade's path moved no more than the rest: {under} vs {away}");
}
