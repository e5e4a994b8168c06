//! What a bake will cost before it is paid: substeps per frame and what sets them (from the
//! materials, colliders and initial speeds), and the wall time, from a throughput this machine
//! measures on the spot: a few substeps of a small block of the scene's own particles, at the
//! scene's own substep. Past 1e6 substeps a frame or a day of estimated simulation the bake is
//! refused with the cause and the fix, unless `--force`.

use std::time::Instant;

use crate::report::run::{Calibration, CostEstimate};
use crate::sim::frames::ParticleSetup;
use crate::sim::{new_backend, BackendKind, SimConfig, SimError, SubstepCost, MAX_SUBSTEPS_PER_FRAME};

/// Refused past this many seconds of estimated simulation (a day).
pub const MAX_ESTIMATED_S: f64 = 86_400.0;

/// Particles in the calibration block: enough to fill a few grid blocks on two threads, few
/// enough that the run takes a fraction of a second.
const BLOCK: usize = 8192;

/// The `BLOCK` particles nearest the particles' centroid: a compact piece of the scene at its
/// own density (a strided sample would spread the same count over the whole grid).
fn block(setup: &ParticleSetup) -> ParticleSetup {
    let n = setup.len();
    if n <= BLOCK {
        return setup.clone();
    }
    let mut c = [0.0f64; 3];
    for p in &setup.positions {
        for a in 0..3 {
            c[a] += p[a] as f64 / n as f64;
        }
    }
    let d2 = |i: usize| (0..3).map(|a| (setup.positions[i][a] as f64 - c[a]).powi(2)).sum::<f64>();
    let mut order: Vec<(f64, usize)> = (0..n).map(|i| (d2(i), i)).collect();
    order.select_nth_unstable_by(BLOCK - 1, |a, b| a.0.total_cmp(&b.0));
    let mut pick: Vec<usize> = order[..BLOCK].iter().map(|x| x.1).collect();
    pick.sort_unstable();
    ParticleSetup {
        positions: pick.iter().map(|&i| setup.positions[i]).collect(),
        velocities: pick.iter().map(|&i| setup.velocities[i]).collect(),
        volumes: pick.iter().map(|&i| setup.volumes[i]).collect(),
        material_ids: pick.iter().map(|&i| setup.material_ids[i]).collect(),
    }
}

/// Particle-substeps per second of this machine on a block of `setup`, stepped at `cost.dt`:
/// one warm-up frame, then three timed frames of up to 8 substeps each (as many as a real
/// frame takes, when fewer, so per-frame work is weighed as in the bake).
pub fn calibrate(
    kind: BackendKind,
    config: &SimConfig,
    setup: &ParticleSetup,
    cost: &SubstepCost,
) -> Result<Calibration, SimError> {
    let piece = block(setup);
    let substeps = cost.per_frame.clamp(1.0, 8.0);
    let mut config = config.clone();
    config.fixed_substep = Some(cost.dt as f32);
    config.fps = (1.0 / (substeps * cost.dt)) as f32;
    config.frames = 4;
    let particles = piece.len();
    let mut backend = new_backend(kind, config, piece)?;
    backend.advance_frame()?;
    // The median of three timed frames: one hiccup of a shared machine does not set the price.
    let mut runs = Vec::with_capacity(3);
    for _ in 0..3 {
        let t = Instant::now();
        let state = backend.advance_frame()?;
        runs.push((t.elapsed().as_secs_f64().max(1e-9), state.diagnostics.substeps.max(1)));
    }
    runs.sort_by(|a, b| a.0.total_cmp(&b.0));
    let (wall_s, done) = runs[1];
    Ok(Calibration {
        particles,
        substeps: done,
        wall_s,
        particle_substeps_per_s: particles as f64 * done as f64 / wall_s,
    })
}

/// The estimate for `frames` frames of `particles` particles at `cost`; without a calibration
/// (it failed, `why`) the time is unknown and only the substep count is judged.
pub fn estimate(
    cost: &SubstepCost,
    set_by: String,
    particles: usize,
    frames: u32,
    calibration: Result<Calibration, String>,
) -> CostEstimate {
    let (calibration, note) = match calibration {
        Ok(c) => (Some(c), None),
        Err(why) => (None, Some(format!("no time estimate: the calibration run failed: {why}"))),
    };
    let work = cost.per_frame * frames as f64 * particles as f64;
    CostEstimate {
        substeps_per_frame: cost.per_frame,
        substep_s: cost.dt,
        set_by,
        particles,
        frames,
        estimated_simulate_s: calibration.as_ref().map(|c| work / c.particle_substeps_per_s),
        calibration,
        measured_simulate_s: None,
        measured_substeps: None,
        note,
        pricing_s: 0.0,
    }
}

/// Refuses an estimate past [`MAX_SUBSTEPS_PER_FRAME`] or [`MAX_ESTIMATED_S`], naming the cause,
/// the estimate and the fix; `force` passes everything.
pub fn check(estimate: &CostEstimate, fix: &str, force: bool) -> Result<(), CostRefused> {
    let too_many = !(estimate.substeps_per_frame.is_finite() && estimate.substeps_per_frame <= MAX_SUBSTEPS_PER_FRAME);
    let too_long = estimate.estimated_simulate_s.is_some_and(|s| !(s <= MAX_ESTIMATED_S));
    if force || !(too_many || too_long) {
        return Ok(());
    }
    let limit = if too_many {
        format!("more than {MAX_SUBSTEPS_PER_FRAME:.0e} substeps per frame")
    } else {
        "more than a day of estimated simulation".to_string()
    };
    Err(CostRefused { summary: estimate.summary(), limit, fix: fix.to_string() })
}

/// A bake refused before it starts for what it would cost.
#[derive(Debug, thiserror::Error)]
#[error("{summary}: refused ({limit}); fix: {fix}, or pass --force to run it anyway")]
pub struct CostRefused {
    pub summary: String,
    pub limit: String,
    pub fix: String,
}

/// What to change when `cost` is too high (the same advice as the solver's refusal).
pub fn fix_for(cost: &SubstepCost) -> String {
    match &cost.limit {
        crate::sim::SubstepLimit::Material { name, .. } => {
            format!("lower material `{name}`'s E or raise its rho, or raise dx")
        }
        crate::sim::SubstepLimit::Speed { .. } => "slow the fastest collider or particle, or raise dx".into(),
        crate::sim::SubstepLimit::Fixed => "raise `simulation.substep`".into(),
        crate::sim::SubstepLimit::Cap => "raise `simulation.max_substep`".into(),
        crate::sim::SubstepLimit::Frame => "lower `simulation.fps`, use fewer frames or raise dx".into(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn estimate_of(per_frame: f64, throughput: f64) -> CostEstimate {
        let cost = SubstepCost { dt: 1e-4, per_frame, limit: crate::sim::SubstepLimit::Frame };
        let cal = Calibration { particles: 10, substeps: 8, wall_s: 1.0, particle_substeps_per_s: throughput };
        estimate(&cost, "set by test".into(), 1000, 10, Ok(cal))
    }

    #[test]
    fn the_estimate_is_work_over_throughput_and_limits_refuse_unless_forced() {
        let e = estimate_of(100.0, 1e6);
        assert_eq!(e.estimated_simulate_s, Some(100.0 * 10.0 * 1000.0 / 1e6));
        assert!(check(&e, "fix it", false).is_ok());
        // 1e5 s of simulation (more than a day): refused with the estimate and the fix; --force passes.
        let slow = estimate_of(100.0, 10.0);
        let err = check(&slow, "fix it", false).unwrap_err().to_string();
        assert!(err.contains("a day") && err.contains("fix it") && err.contains("--force"), "{err}");
        assert!(err.contains("estimated"), "{err}");
        assert!(check(&slow, "fix it", true).is_ok());
        let many = estimate_of(2e6, 1e12);
        let err = check(&many, "fix it", false).unwrap_err().to_string();
        assert!(err.contains("substeps per frame"), "{err}");
    }

    #[test]
    fn the_block_is_a_compact_piece_of_the_scene() {
        let n = 3 * BLOCK;
        let positions: Vec<[f32; 3]> = (0..n).map(|i| [i as f32, 0.0, 0.0]).collect();
        let setup =
            ParticleSetup { velocities: vec![[0.0; 3]; n], volumes: vec![1.0; n], material_ids: vec![0; n], positions };
        let b = block(&setup);
        assert_eq!(b.len(), BLOCK);
        let xs: Vec<f32> = b.positions.iter().map(|p| p[0]).collect();
        let (lo, hi) = (xs.iter().copied().fold(f32::MAX, f32::min), xs.iter().copied().fold(f32::MIN, f32::max));
        assert!(hi - lo <= BLOCK as f32 + 1.0, "block spans {lo}..{hi}");
    }
}
