//! Particle contact: cubes dropped on the ground (three resolutions) and on a static box's top
//! face, and a moving box pushing a cube. The issues ask for no particle more than half a cell
//! inside a collider in any frame; the push-out leaves only f32 rounding, so the checks hold it
//! to 1e-3 dx (which grid-only contact fails). The bodies must settle.

use super::tests::{config, cube, material};
use super::*;
use crate::sim::params::{BoundaryMode, ColliderParams, ColliderShape, ModelKind, Motion};

const GROUND: f32 = 0.1;

fn ground() -> ColliderParams {
    ColliderParams {
        shape: ColliderShape::Ground { height: GROUND },
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        motion: Motion::Static,
    }
}

fn walls() -> ColliderParams {
    ColliderParams {
        shape: ColliderShape::Walls { cells: 2 },
        mode: BoundaryMode::Slip,
        friction: 0.0,
        motion: Motion::Static,
    }
}

/// Deepest penetration (in dx) of any active particle into `c` at time `t`.
fn depth(state: &FrameState, c: &ColliderParams, t: f64, dx: f32) -> f64 {
    state
        .positions
        .iter()
        .filter_map(|p| crate::sim::colliders::place(c, t).sdf(p.map(|a| a as f64)))
        .map(|(phi, _, _)| -phi / dx as f64)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Runs `frames` frames; returns the deepest penetration into each collider over all frames,
/// the last frame and the largest mean speed of any frame.
fn run(cfg: SimConfig, setup: ParticleSetup, frames: u32) -> (Vec<f64>, FrameState, f64) {
    let dx = cfg.dx;
    let colliders = cfg.colliders.clone();
    let mut s = CpuSolver::new(cfg, setup).unwrap_or_else(|e| panic!("{e}"));
    let mut worst = vec![f64::NEG_INFINITY; colliders.len()];
    let mut last = FrameState::default();
    let mut peak = 0.0f64;
    for _ in 0..frames {
        last = s.advance_frame().unwrap_or_else(|e| panic!("{e}"));
        peak = peak.max(mean_speed(&last));
        for (w, c) in worst.iter_mut().zip(&colliders) {
            if !matches!(c.shape, ColliderShape::Walls { .. }) {
                *w = w.max(depth(&last, c, s.time(), dx));
            }
        }
    }
    (worst, last, peak)
}

/// Mean particle speed: small only when the body as a whole and its wobble have settled.
fn mean_speed(s: &FrameState) -> f64 {
    let n = s.velocities.len() as f64;
    s.velocities.iter().map(|v| v.iter().map(|&c| (c as f64).powi(2)).sum::<f64>().sqrt()).sum::<f64>() / n
}

/// A 0.16 m cube of `model` as soft as the demo's jelly (E 2 kPa, ν 0.45: ρgh/E ≈ 0.8, it
/// squashes onto the ground with its full weight) dropped from 5 cm above the ground at `dx`,
/// 2 s. Grid-only contact let it sink 0.38 / 0.21 dx (jelly, dx 0.04 / 0.03) and 0.22 dx
/// (NACC, dx 0.04); the particle pass leaves f32 rounding only, which the 1e-3 dx bound checks.
fn drop_on_ground(model: ModelKind, dx: f32) {
    let mut cfg = config(dx, vec![material(model, 2e3, 0.45, 1000.0)], [0.0, 0.0, -9.81]);
    cfg.colliders = vec![ground(), walls()];
    let n = (0.16 / (dx / 2.0)).round() as usize;
    let setup = cube([0.5, 0.5, GROUND + 0.05 + 0.08], n, dx, 0);
    let (worst, last, peak) = run(cfg, setup, 100);
    eprintln!("{model:?} dx {dx}: deepest {:.3} dx, mean speed {:.2e} m/s", worst[0], mean_speed(&last));
    assert!(worst[0] <= 1e-3, "{model:?} at dx {dx}: a particle sank {:.3} dx into the ground", worst[0]);
    // Impact at about 1 m/s; the bounce must ring down (slowly: APIC barely damps).
    let end = mean_speed(&last);
    assert!(end < 0.3 && end < 0.5 * peak, "{model:?} at dx {dx}: not settling ({end:.3e} m/s, peak {peak:.3e})");
    let top = last.positions.iter().map(|p| p[2]).fold(f32::MIN, f32::max);
    assert!(top > GROUND + 0.05 && top < GROUND + 0.2, "{model:?} at dx {dx}: top at {top}");
}

#[test]
fn jelly_on_the_ground_stays_out_at_three_resolutions() {
    for dx in [0.04, 0.03, 0.02] {
        drop_on_ground(ModelKind::FixedCorotated, dx);
    }
}

#[test]
fn nacc_on_the_ground_stays_out_at_three_resolutions() {
    for dx in [0.04, 0.03, 0.02] {
        drop_on_ground(ModelKind::Nacc, dx);
    }
}

#[test]
fn cube_lands_on_a_static_box_top_face() {
    let dx = 0.03;
    let mut cfg = config(dx, vec![material(ModelKind::FixedCorotated, 2e3, 0.45, 1000.0)], [0.0, 0.0, -9.81]);
    let table = ColliderParams {
        shape: ColliderShape::aligned_box([0.5, 0.5, 0.25], [0.2, 0.2, 0.05]),
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        motion: Motion::Static,
    };
    cfg.colliders = vec![ground(), table, walls()];
    let setup = cube([0.5, 0.5, 0.3 + 0.05 + 0.08], 11, dx, 0);
    let (worst, last, peak) = run(cfg, setup, 100);
    eprintln!("box top: deepest {:.3} dx, mean speed {:.2e}", worst[1], mean_speed(&last));
    assert!(worst[1] <= 1e-3, "a particle went {:.3} dx into the box", worst[1]);
    let end = mean_speed(&last);
    assert!(end < 0.5 * peak, "not settling ({end:.3e} m/s, peak {peak:.3e})");
    let low = last.positions.iter().map(|p| p[2]).fold(f32::MAX, f32::min);
    assert!(low > 0.3 - 0.5 * dx, "the cube fell off or through the box (lowest {low})");
}

#[test]
fn moving_box_pushes_a_cube_without_entering_it() {
    let dx = 0.03;
    let mut cfg = config(dx, vec![material(ModelKind::FixedCorotated, 2e4, 0.3, 1000.0)], [0.0, 0.0, -9.81]);
    let pusher = ColliderParams {
        shape: ColliderShape::aligned_box([0.25, 0.5, GROUND + 0.1], [0.05, 0.2, 0.1]),
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        motion: Motion::translating([0.5, 0.0, 0.0]),
    };
    cfg.colliders = vec![ground(), pusher, walls()];
    let setup = cube([0.45, 0.5, GROUND + 0.09], 11, dx, 0);
    let x0 = setup.positions.iter().map(|p| p[0] as f64).sum::<f64>() / setup.len() as f64;
    let (worst, last, _) = run(cfg, setup, 25);
    let x1 = last.positions.iter().map(|p| p[0] as f64).sum::<f64>() / last.positions.len() as f64;
    eprintln!("pusher: deepest {:.3} dx (ground {:.3}), moved {:.3} m", worst[1], worst[0], x1 - x0);
    assert!(
        worst[1] <= 0.5 && worst[0] <= 0.5,
        "a particle went {:.3} dx into the box, {:.3} into the ground",
        worst[1],
        worst[0]
    );
    assert!(x1 - x0 > 0.1, "the box should push the cube along +x (moved {} m)", x1 - x0);
}

#[test]
fn a_particle_inside_a_blade_leaves_by_its_own_side() {
    let blade = ColliderParams {
        shape: ColliderShape::aligned_box([0.0; 3], [0.01, 0.5, 0.5]),
        mode: BoundaryMode::Sticky,
        friction: 0.0,
        motion: Motion::Static,
    };
    for (x, side) in [(-0.004f32, -1.0f32), (0.004, 1.0)] {
        let (mut p, mut v) = ([x, 0.1, 0.0], [-side, 0.0, 0.0]);
        assert!(crate::sim::colliders::push_out(&crate::sim::colliders::place(&blade, 0.0), &mut p, &mut v));
        assert_eq!(p, [0.01 * side, 0.1, 0.0]);
        assert_eq!(v, [0.0; 3], "sticky: the blade's velocity");
    }
    // Outside, or not finite: left alone.
    let (mut p, mut v) = ([0.02f32, 0.0, 0.0], [1.0f32, 0.0, 0.0]);
    assert!(!crate::sim::colliders::push_out(&crate::sim::colliders::place(&blade, 0.0), &mut p, &mut v));
    let mut nan = [f32::NAN, 0.0, 0.0];
    assert!(!crate::sim::colliders::push_out(&crate::sim::colliders::place(&blade, 0.0), &mut nan, &mut v));
}
