//! Boundary conditions of colliders: signed distance, normal and the velocity projection
//! (sticky, slip, separate) with Coulomb friction, relative to a kinematic collider's velocity.
//! They act on grid nodes ([`apply`]) and, for all but the domain walls, again on particles
//! after advection ([`push_out`]): a grid-only rule lets particles settle about a cell inside.

use crate::sim::params::BoundaryMode;
use crate::sim::params::{ColliderParams, ColliderShape};

/// Signed distance (negative inside) and outward unit normal of a collider at `x`, with the
/// collider displaced by `offset`. `None` for shapes handled elsewhere (walls).
pub fn sdf(shape: &ColliderShape, offset: [f64; 3], x: [f64; 3]) -> Option<(f64, [f64; 3])> {
    match *shape {
        ColliderShape::Ground { height } => Some((x[2] - (height as f64 + offset[2]), [0.0, 0.0, 1.0])),
        ColliderShape::Walls { .. } => None,
        ColliderShape::Sphere { center, radius } => {
            let d = [
                x[0] - center[0] as f64 - offset[0],
                x[1] - center[1] as f64 - offset[1],
                x[2] - center[2] as f64 - offset[2],
            ];
            let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
            let n = if r > 0.0 { [d[0] / r, d[1] / r, d[2] / r] } else { [0.0, 0.0, 1.0] };
            Some((r - radius as f64, n))
        }
        ColliderShape::Box { center, half_size } => {
            let q: [f64; 3] = std::array::from_fn(|a| x[a] - center[a] as f64 - offset[a]);
            let out: [f64; 3] = std::array::from_fn(|a| q[a].abs() - half_size[a] as f64);
            let inside = out[0].max(out[1]).max(out[2]);
            if inside <= 0.0 {
                // Inside: leave through the nearest face.
                let mut a = 0;
                for b in 1..3 {
                    if out[b] > out[a] {
                        a = b;
                    }
                }
                let mut n = [0.0; 3];
                n[a] = q[a].signum();
                Some((inside, n))
            } else {
                let o: [f64; 3] = std::array::from_fn(|a| out[a].max(0.0) * q[a].signum());
                let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
                Some((len, [o[0] / len, o[1] / len, o[2] / len]))
            }
        }
    }
}

/// Projects a node velocity against a collider moving at `vc` with outward normal `n`.
pub fn project_velocity(v: [f32; 3], vc: [f64; 3], n: [f64; 3], mode: BoundaryMode, friction: f32) -> [f32; 3] {
    let rel: [f64; 3] = std::array::from_fn(|a| v[a] as f64 - vc[a]);
    let vn = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2];
    let out = match mode {
        BoundaryMode::Sticky => [0.0; 3],
        BoundaryMode::Slip | BoundaryMode::Separate => {
            if mode == BoundaryMode::Separate && vn >= 0.0 {
                rel
            } else {
                let t: [f64; 3] = std::array::from_fn(|a| rel[a] - vn * n[a]);
                let tl = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
                let fr = friction as f64 * vn.abs();
                let s = if tl > 0.0 && fr > 0.0 { (1.0 - fr / tl).max(0.0) } else { 1.0 };
                [t[0] * s, t[1] * s, t[2] * s]
            }
        }
    };
    std::array::from_fn(|a| (out[a] + vc[a]) as f32)
}

/// Fraction of a cell within which a node counts as touching a collider's surface.
pub const CONTACT_TOLERANCE: f64 = 1e-3;

/// Applies every collider to one grid node at world position `x` and time `t`.
pub fn apply(
    colliders: &[ColliderParams],
    domain: ([f32; 3], [f32; 3]),
    dx: f32,
    t: f64,
    x: [f64; 3],
    v: &mut [f32; 3],
) {
    for c in colliders {
        match c.shape {
            ColliderShape::Walls { cells } => {
                // Nodes closer than `cells` cells to a domain face act as a wall with inward normal.
                let band = cells as f64 * dx as f64;
                for a in 0..3 {
                    let mut n = [0.0; 3];
                    if x[a] < domain.0[a] as f64 + band {
                        n[a] = 1.0;
                    } else if x[a] > domain.1[a] as f64 - band {
                        n[a] = -1.0;
                    } else {
                        continue;
                    }
                    *v = project_velocity(*v, [0.0; 3], n, c.mode, c.friction);
                }
            }
            _ => {
                let offset = c.motion.offset(t);
                if let Some((phi, n)) = sdf(&c.shape, offset, x) {
                    // A node on the surface counts as inside, despite f32 node coordinates.
                    if phi <= CONTACT_TOLERANCE * dx as f64 {
                        *v = project_velocity(*v, c.motion.velocity(t), n, c.mode, c.friction);
                    }
                }
            }
        }
    }
}

/// Whether a collider also acts on particles: all but the domain walls, which stay grid-only
/// (the Taichi-parity reference has grid walls only).
pub fn acts_on_particles(c: &ColliderParams) -> bool {
    !matches!(c.shape, ColliderShape::Walls { .. })
}

/// Whether a collider displaced by `offset` can reach any point of the box `lo..=hi`
/// (conservative: a `false` means no particle in the box is inside it).
pub fn may_touch(shape: &ColliderShape, offset: [f64; 3], lo: [f32; 3], hi: [f32; 3]) -> bool {
    // Squared distance from the box to a point, per axis clamped.
    let gap2 = |p: [f64; 3]| {
        (0..3)
            .map(|a| {
                let d = (lo[a] as f64 - p[a]).max(p[a] - hi[a] as f64).max(0.0);
                d * d
            })
            .sum::<f64>()
    };
    match *shape {
        ColliderShape::Ground { height } => lo[2] as f64 <= height as f64 + offset[2],
        ColliderShape::Walls { .. } => false,
        ColliderShape::Sphere { center, radius } => {
            gap2(std::array::from_fn(|a| center[a] as f64 + offset[a])) <= (radius as f64).powi(2)
        }
        ColliderShape::Box { center, half_size } => (0..3).all(|a| {
            let c = center[a] as f64 + offset[a];
            lo[a] as f64 <= c + half_size[a] as f64 && hi[a] as f64 >= c - half_size[a] as f64
        }),
    }
}

/// Particle contact: a particle that ended inside the collider (displaced by `offset`, moving
/// at `vc`) goes back to the nearest surface along the SDF normal, and its velocity gets the
/// grid's projection. Returns whether it acted (never on a non-finite position: the solver's
/// guards report those).
pub fn push_out(c: &ColliderParams, offset: [f64; 3], vc: [f64; 3], x: &mut [f32; 3], v: &mut [f32; 3]) -> bool {
    if !x.iter().all(|a| a.is_finite()) {
        return false;
    }
    let xd = x.map(|a| a as f64);
    let Some((phi, n)) = sdf(&c.shape, offset, xd) else { return false };
    if phi >= 0.0 {
        return false;
    }
    *v = project_velocity(*v, vc, n, c.mode, c.friction);
    *x = std::array::from_fn(|a| (xd[a] - phi * n[a]) as f32);
    true
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn modes_against_the_ground() {
        let n = [0.0, 0.0, 1.0];
        let v = [1.0, 0.0, -2.0];
        assert_eq!(project_velocity(v, [0.0; 3], n, BoundaryMode::Sticky, 0.5), [0.0, 0.0, 0.0]);
        // Slip without friction keeps the tangential part only.
        assert_eq!(project_velocity(v, [0.0; 3], n, BoundaryMode::Slip, 0.0), [1.0, 0.0, 0.0]);
        // Coulomb: tangential speed loses μ |v_n| = 0.25 · 2.
        let s = project_velocity(v, [0.0; 3], n, BoundaryMode::Separate, 0.25);
        assert!((s[0] - 0.5).abs() < 1e-6 && s[2] == 0.0);
        // Separating motion is left alone.
        assert_eq!(project_velocity([1.0, 0.0, 2.0], [0.0; 3], n, BoundaryMode::Separate, 0.5), [1.0, 0.0, 2.0]);
        // Friction never reverses the tangential velocity.
        let s = project_velocity(v, [0.0; 3], n, BoundaryMode::Slip, 10.0);
        assert_eq!(s, [0.0, 0.0, 0.0]);
    }

    /// The culling is conservative: a box holding a point inside a collider always touches it.
    #[test]
    fn may_touch_never_misses_a_point_inside() {
        let shapes = [
            ColliderShape::Ground { height: 0.3 },
            ColliderShape::Sphere { center: [0.5, 0.5, 0.5], radius: 0.2 },
            ColliderShape::Box { center: [0.4, 0.6, 0.5], half_size: [0.1, 0.2, 0.05] },
        ];
        let offset = [0.05, -0.02, 0.01];
        let mut seed = 12345u64;
        let mut next = || {
            seed = seed.wrapping_mul(6364136223846793005).wrapping_add(1442695040888963407);
            (seed >> 40) as f32 / (1u64 << 24) as f32
        };
        let (mut inside, mut culled) = (0, 0);
        for _ in 0..4000 {
            let lo: [f32; 3] = std::array::from_fn(|_| next());
            let hi: [f32; 3] = std::array::from_fn(|a| lo[a] + 0.1 * next());
            let p: [f64; 3] = std::array::from_fn(|a| (lo[a] + (hi[a] - lo[a]) * next()) as f64);
            for shape in &shapes {
                let touch = may_touch(shape, offset, lo, hi);
                let (phi, _) = sdf(shape, offset, p).unwrap_or((1.0, [0.0; 3]));
                if phi < 0.0 {
                    inside += 1;
                    assert!(touch, "{shape:?}: box {lo:?}..{hi:?} holds {p:?} (phi {phi}) but was culled");
                }
                culled += !touch as u32;
            }
        }
        assert!(inside > 100 && culled > 100, "{inside} inside, {culled} culled");
        assert!(!may_touch(&ColliderShape::Walls { cells: 2 }, [0.0; 3], [0.0; 3], [1.0; 3]));
    }

    #[test]
    fn box_and_sphere_distances() {
        let b = ColliderShape::Box { center: [0.0; 3], half_size: [1.0, 2.0, 3.0] };
        let (d, n) = sdf(&b, [0.0; 3], [0.5, 0.0, 0.0]).unwrap_or_default();
        assert!((d + 0.5).abs() < 1e-12 && n == [1.0, 0.0, 0.0]);
        let (d, _) = sdf(&b, [1.0, 0.0, 0.0], [3.0, 0.0, 0.0]).unwrap_or_default();
        assert!((d - 1.0).abs() < 1e-12);
        let s = ColliderShape::Sphere { center: [0.0, 0.0, 1.0], radius: 0.5 };
        let (d, n) = sdf(&s, [0.0; 3], [0.0, 0.0, 2.0]).unwrap_or_default();
        assert!((d - 0.5).abs() < 1e-12 && n == [0.0, 0.0, 1.0]);
    }
}
