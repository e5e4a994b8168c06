//! Particle contact after G2P (and the rigid projection): particles that ended inside a ground,
//! box or sphere collider go back to its surface with the grid's velocity rule (see
//! [`crate::sim::colliders::push_out`]). Chunks of particles in block order, so the work is
//! the same for any thread count and each chunk tests only the colliders its bounds can touch.

use rayon::prelude::*;

use crate::sim::colliders;
use crate::sim::colliders::Placed;
use crate::sim::params::SimConfig;
use crate::sim::state::Particles;

/// Particles per chunk: fixed, so the sums' order does not depend on the thread count.
const CHUNK: usize = 4096;

/// What contact changed in the G2P sums' kinetic and potential energy.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ContactSums {
    pub kinetic: f64,
    pub potential: f64,
}

/// Applies particle contact at time `t` (the substep's end, as the grid rule); a no-op without
/// ground, box or sphere colliders.
pub fn apply(p: &mut Particles, cfg: &SimConfig, t: f64) -> ContactSums {
    let placed: Vec<Placed> = cfg
        .colliders
        .iter()
        .filter(|c| colliders::acts_on_particles(c))
        .map(|c| colliders::place(c, t))
        .collect();
    if placed.is_empty() {
        return ContactSums::default();
    }
    let g = cfg.gravity.map(|c| c as f64);
    p.x.par_chunks_mut(CHUNK)
        .zip(p.v.par_chunks_mut(CHUNK))
        .zip(p.mass.par_chunks(CHUNK))
        .zip(p.active.par_chunks(CHUNK))
        .map(|(((x, v), mass), active)| chunk(x, v, mass, active, &placed, g))
        .collect::<Vec<_>>()
        .into_iter()
        .fold(ContactSums::default(), |a, b| ContactSums {
            kinetic: a.kinetic + b.kinetic,
            potential: a.potential + b.potential,
        })
}

/// One chunk: its active particles' bounds pick the colliders, then each particle is pushed out.
fn chunk(
    x: &mut [[f32; 3]],
    v: &mut [[f32; 3]],
    mass: &[f32],
    active: &[u8],
    placed: &[Placed],
    g: [f64; 3],
) -> ContactSums {
    let (mut lo, mut hi) = ([f32::INFINITY; 3], [f32::NEG_INFINITY; 3]);
    for (p, _) in x.iter().zip(active).filter(|(_, &a)| a != 0) {
        for a in 0..3 {
            lo[a] = lo[a].min(p[a]);
            hi[a] = hi[a].max(p[a]);
        }
    }
    let near: Vec<&Placed> = placed.iter().filter(|p| p.may_touch(lo, hi)).collect();
    let mut sums = ContactSums::default();
    if near.is_empty() {
        return sums;
    }
    for i in 0..x.len() {
        if active[i] == 0 {
            continue;
        }
        let (x0, v0) = (x[i], v[i]);
        let mut hit = false;
        for p in &near {
            hit |= colliders::push_out(p, &mut x[i], &mut v[i]);
        }
        if hit {
            let m = mass[i] as f64;
            let speed2 = |v: [f32; 3]| v.iter().map(|&c| (c as f64).powi(2)).sum::<f64>();
            sums.kinetic += 0.5 * m * (speed2(v[i]) - speed2(v0));
            sums.potential -= m * (0..3).map(|a| g[a] * (x[i][a] as f64 - x0[a] as f64)).sum::<f64>();
        }
    }
    sums
}
