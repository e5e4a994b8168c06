//! The GPU solver against the host and the CPU: the per-substep energy guard in the kernels
//! (`shaders/energy.wgsl`) against the host's f64 energies (it fires in the substep, not at the
//! frame's end), and progress within a frame.

use super::context::GpuContext;
use super::solver::GpuSolver;
use crate::sim::bench;
use crate::sim::params::ModelKind;
use crate::sim::{Backend, SimError};

/// A lavapipe (or real) adapter; CI requires one (`SPLATBAKE_TEST_CLIENTS=1`).
fn context() -> Option<GpuContext> {
    match GpuContext::new() {
        Ok(c) => Some(c),
        Err(e) if std::env::var("SPLATBAKE_TEST_CLIENTS").as_deref() == Ok("1") => {
            panic!("SPLATBAKE_TEST_CLIENTS=1 but no GPU adapter: {e}")
        }
        Err(_) => None,
    }
}

fn falling_cube(model: ModelKind) -> Option<GpuSolver> {
    let ctx = context()?;
    let material = bench::material(model).unwrap_or_else(|e| panic!("{e}"));
    let (mut config, setup) = bench::cube(4000, 3, material.params).unwrap_or_else(|e| panic!("{e}"));
    // short frames (a few dozen substeps), so a whole frame stays cheap on lavapipe
    config.fps = 250.0;
    Some(GpuSolver::with_context(ctx, config, setup).unwrap_or_else(|e| panic!("{e}")))
}

#[test]
fn the_kernels_energy_sum_matches_the_hosts_f64_energies() {
    for model in [ModelKind::FixedCorotated, ModelKind::Nacc, ModelKind::DruckerPrager, ModelKind::Fluid] {
        let Some(mut s) = falling_cube(model) else { return };
        s.run_substeps(bench::DT, 20).unwrap_or_else(|e| panic!("{model:?}: {e}"));
        let sum = s.kernel_energy_sum().unwrap_or_else(|e| panic!("{e}"));
        let host = s.host_energy_total();
        assert!((sum - host).abs() <= 1e-4 * host.abs(), "{model:?}: kernels {sum} J, host {host} J");
    }
}

#[test]
fn energy_growth_stops_the_gpu_run_in_the_substep() {
    let Some(mut s) = falling_cube(ModelKind::FixedCorotated) else { return };
    s.lower_energy_reference(0.9);
    match s.advance_frame() {
        Err(e @ SimError::Unstable { frame: 0, substep: 0, .. }) => {
            assert!(e.to_string().contains("total energy grew"), "{e}");
        }
        other => panic!("expected an energy-growth error in substep 0, got {:?}", other.map(|f| f.diagnostics)),
    }
    let Some(mut fine) = falling_cube(ModelKind::FixedCorotated) else { return };
    fine.advance_frame().unwrap_or_else(|e| panic!("an unchanged reference must pass: {e}"));
}

/// An observer sees a frame move batch by batch, and observing changes no result (the batch
/// size never changes the substep sequence).
#[test]
fn progress_moves_within_a_gpu_frame_without_changing_the_result() {
    use std::sync::{Arc, Mutex};
    let Some(mut plain) = falling_cube(ModelKind::Nacc) else { return };
    let Some(mut observed) = falling_cube(ModelKind::Nacc) else { return };
    let seen = Arc::new(Mutex::new(Vec::new()));
    let sink = seen.clone();
    observed.observe_substeps(Some(Arc::new(move |count, fraction| {
        sink.lock().unwrap_or_else(|e| e.into_inner()).push((count, fraction));
    })));
    let a = plain.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    let b = observed.advance_frame().unwrap_or_else(|e| panic!("{e}"));
    assert_eq!(a.positions, b.positions, "observing must not change the simulation");
    let seen = seen.lock().unwrap_or_else(|e| e.into_inner());
    assert!(seen.len() >= 2, "progress must move within the frame: {seen:?}");
    assert!(seen.windows(2).all(|w| w[1].0 > w[0].0 && w[1].1 >= w[0].1), "{seen:?}");
    assert_eq!(seen.last().map(|s| s.1), Some(1.0), "{seen:?}");
}
