//! Boundary conditions of colliders: signed distance, normal and the velocity projection
//! (sticky, slip, separate) with Coulomb friction, relative to a kinematic collider's velocity.
//! They act on grid nodes ([`apply`]) and, for all but the domain walls, again on particles
//! after advection ([`push_out`]): a grid-only rule lets particles settle about a cell inside.

use std::sync::Arc;

use crate::sim::mesh_sdf::SparseSdf;
use crate::sim::motion::{cross, rotate, Pose};
use crate::sim::params::BoundaryMode;
use crate::sim::params::{ColliderParams, ColliderShape};

/// A collider placed at one time: its pose, pivot velocity and spin, and a deforming mesh's
/// field for that time. Built once per substep ([`place`]), asked per node and particle.
#[derive(Debug, Clone)]
pub struct Placed<'a> {
    pub collider: &'a ColliderParams,
    pub pose: Pose,
    /// Pivot at rest, and where it is now.
    pub pivot: [f64; 3],
    pub pivot_now: [f64; 3],
    pub velocity: [f64; 3],
    pub angular_velocity: [f64; 3],
    field: Option<Arc<SparseSdf>>,
}

/// `c` placed at time `t`.
pub fn place(c: &ColliderParams, t: f64) -> Placed<'_> {
    let pose = c.motion.pose_at(t);
    let (velocity, angular_velocity) = c.motion.velocity_at(t);
    let pivot = c.shape.pivot();
    let pivot_now = std::array::from_fn(|a| pivot[a] + pose.translation[a]);
    let field = if let ColliderShape::Mesh(m) = &c.shape { m.field_at(t) } else { None };
    Placed { collider: c, pose, pivot, pivot_now, velocity, angular_velocity, field }
}

impl Placed<'_> {
    /// The rigid velocity field at world point `x`: `v + ω × (x − pivot(t))`.
    pub fn velocity_at(&self, x: [f64; 3]) -> [f64; 3] {
        let r = std::array::from_fn(|a| x[a] - self.pivot_now[a]);
        let w = cross(self.angular_velocity, r);
        std::array::from_fn(|a| self.velocity[a] + w[a])
    }

    /// Signed distance (negative inside), outward unit normal and the collider's velocity at
    /// world point `x` (a deforming mesh's surface velocity added). `None` for the walls and
    /// far from a mesh.
    pub fn sdf(&self, x: [f64; 3]) -> Option<(f64, [f64; 3], [f64; 3])> {
        let rigid = |(phi, n): (f64, [f64; 3])| (phi, n, self.velocity_at(x));
        match &self.collider.shape {
            ColliderShape::Ground { height } => {
                Some(rigid((x[2] - (*height as f64 + self.pose.translation[2]), [0.0, 0.0, 1.0])))
            }
            ColliderShape::Walls { .. } => None,
            ColliderShape::Sphere { radius, .. } => {
                let d: [f64; 3] = std::array::from_fn(|a| x[a] - self.pivot_now[a]);
                let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
                let n = if r > 0.0 { [d[0] / r, d[1] / r, d[2] / r] } else { [0.0, 0.0, 1.0] };
                Some(rigid((r - *radius as f64, n)))
            }
            ColliderShape::Box { half_size, rotation, .. } => {
                let q = crate::sim::motion::quat_mul(self.pose.rotation, rotation.map(|c| c as f64));
                let d: [f64; 3] = std::array::from_fn(|a| x[a] - self.pivot_now[a]);
                let local = rotate(crate::sim::motion::quat_conj(q), d);
                let (phi, n) = box_sdf(local, half_size.map(|h| h as f64));
                Some(rigid((phi, rotate(q, n))))
            }
            ColliderShape::Mesh(_) => {
                let f = self.field.as_ref()?;
                let rest = self.pose.inverse_apply(self.pivot, x);
                let (phi, n, deform) = f.sample(rest)?;
                let v = self.velocity_at(x);
                let dv = rotate(self.pose.rotation, deform);
                Some((phi, rotate(self.pose.rotation, n), std::array::from_fn(|a| v[a] + dv[a])))
            }
        }
    }

    /// Whether the collider can reach any point of the box `lo..=hi` (conservative: a `false`
    /// means no particle in the box is inside it).
    pub fn may_touch(&self, lo: [f32; 3], hi: [f32; 3]) -> bool {
        match &self.collider.shape {
            ColliderShape::Ground { height } => lo[2] as f64 <= *height as f64 + self.pose.translation[2],
            ColliderShape::Walls { .. } => false,
            shape => {
                let gap2 = (0..3)
                    .map(|a| {
                        let p = self.pivot_now[a];
                        let d = (lo[a] as f64 - p).max(p - hi[a] as f64).max(0.0);
                        d * d
                    })
                    .sum::<f64>();
                gap2 <= shape.reach().powi(2)
            }
        }
    }
}

/// The signed distance and outward normal of an axis-aligned box of `half` about the origin.
fn box_sdf(q: [f64; 3], half: [f64; 3]) -> (f64, [f64; 3]) {
    let out: [f64; 3] = std::array::from_fn(|a| q[a].abs() - half[a]);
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
        (inside, n)
    } else {
        let o: [f64; 3] = std::array::from_fn(|a| out[a].max(0.0) * q[a].signum());
        let len = (o[0] * o[0] + o[1] * o[1] + o[2] * o[2]).sqrt();
        (len, [o[0] / len, o[1] / len, o[2] / len])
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

/// Applies every placed collider to one grid node at world position `x`.
pub fn apply(placed: &[Placed], domain: ([f32; 3], [f32; 3]), dx: f32, x: [f64; 3], v: &mut [f32; 3]) {
    for p in placed {
        let c = p.collider;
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
                if let Some((phi, n, vc)) = p.sdf(x) {
                    // A node on the surface counts as inside, despite f32 node coordinates.
                    if phi <= CONTACT_TOLERANCE * dx as f64 {
                        *v = project_velocity(*v, vc, n, c.mode, c.friction);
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

/// Particle contact: a particle that ended inside the placed collider goes back to the
/// nearest surface along the SDF normal, and its velocity gets the grid's projection against
/// the collider's velocity there. Returns whether it acted (never on a non-finite position: the
/// solver's guards report those).
pub fn push_out(p: &Placed, x: &mut [f32; 3], v: &mut [f32; 3]) -> bool {
    if !x.iter().all(|a| a.is_finite()) {
        return false;
    }
    let xd = x.map(|a| a as f64);
    let Some((phi, n, vc)) = p.sdf(xd) else { return false };
    if phi >= 0.0 {
        return false;
    }
    *v = project_velocity(*v, vc, n, p.collider.mode, p.collider.friction);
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

    fn params(shape: ColliderShape, motion: crate::sim::Motion) -> ColliderParams {
        ColliderParams { shape, mode: BoundaryMode::Slip, friction: 0.0, motion }
    }

    /// The culling is conservative: a box holding a point inside a collider always touches it.
    #[test]
    fn may_touch_never_misses_a_point_inside() {
        let q45 = [std::f32::consts::FRAC_PI_8.cos(), 0.0, 0.0, std::f32::consts::FRAC_PI_8.sin()];
        let shapes = [
            ColliderShape::Ground { height: 0.3 },
            ColliderShape::Sphere { center: [0.5, 0.5, 0.5], radius: 0.2 },
            ColliderShape::aligned_box([0.4, 0.6, 0.5], [0.1, 0.2, 0.05]),
            ColliderShape::Box { center: [0.4, 0.6, 0.5], half_size: [0.3, 0.01, 0.05], rotation: q45 },
        ];
        let motion = crate::sim::Motion::Constant { velocity: [0.05, -0.02, 0.01], angular_velocity: [0.0, 0.0, 0.7] };
        let cs: Vec<ColliderParams> = shapes.iter().map(|s| params(s.clone(), motion.clone())).collect();
        let placed: Vec<Placed> = cs.iter().map(|c| place(c, 1.0)).collect();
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
            for pl in &placed {
                let touch = pl.may_touch(lo, hi);
                let (phi, _, _) = pl.sdf(p).unwrap_or((1.0, [0.0; 3], [0.0; 3]));
                if phi < 0.0 {
                    inside += 1;
                    assert!(touch, "{:?}: box {lo:?}..{hi:?} holds {p:?} (phi {phi}) but was culled", pl.collider.shape);
                }
                culled += !touch as u32;
            }
        }
        assert!(inside > 100 && culled > 100, "{inside} inside, {culled} culled");
        let walls = params(ColliderShape::Walls { cells: 2 }, crate::sim::Motion::Static);
        assert!(!place(&walls, 0.0).may_touch([0.0; 3], [1.0; 3]));
    }

    #[test]
    fn box_and_sphere_distances() {
        let b = params(ColliderShape::aligned_box([0.0; 3], [1.0, 2.0, 3.0]), crate::sim::Motion::Static);
        let (d, n, _) = place(&b, 0.0).sdf([0.5, 0.0, 0.0]).unwrap_or_default();
        assert!((d + 0.5).abs() < 1e-12 && n == [1.0, 0.0, 0.0]);
        let moved = params(b.shape.clone(), crate::sim::Motion::translating([1.0, 0.0, 0.0]));
        let (d, _, _) = place(&moved, 1.0).sdf([3.0, 0.0, 0.0]).unwrap_or_default();
        assert!((d - 1.0).abs() < 1e-12);
        let s = params(ColliderShape::Sphere { center: [0.0, 0.0, 1.0], radius: 0.5 }, crate::sim::Motion::Static);
        let (d, n, _) = place(&s, 0.0).sdf([0.0, 0.0, 2.0]).unwrap_or_default();
        assert!((d - 0.5).abs() < 1e-12 && n == [0.0, 0.0, 1.0]);
    }

    /// A thin wall turned 45° about z stays a thin wall: a point 1 cm off its mid-plane is
    /// outside, where the world box around it would hold it; its rim moves at ω × r.
    #[test]
    fn a_rotated_thin_wall_stays_thin_and_spins() {
        let h = std::f32::consts::FRAC_PI_8;
        let wall = ColliderShape::Box { center: [0.0; 3], half_size: [0.5, 0.005, 0.5], rotation: [h.cos(), 0.0, 0.0, h.sin()] };
        let c = params(wall, crate::sim::Motion::Constant { velocity: [0.0; 3], angular_velocity: [0.0, 0.0, 2.0] });
        let p = place(&c, 0.0);
        let s = std::f64::consts::FRAC_1_SQRT_2;
        let (on, _, v) = p.sdf([0.3 * s, 0.3 * s, 0.0]).unwrap_or_default();
        assert!(on < 0.0, "{on}");
        assert!((v[0] + 0.6 * s).abs() < 1e-6 && (v[1] - 0.6 * s).abs() < 1e-6, "{v:?}");
        let (off, n, _) = p.sdf([0.3 * s + 0.01 * s, 0.3 * s - 0.01 * s, 0.0]).unwrap_or_default();
        assert!((off - 0.005).abs() < 1e-6 && (n[0] - s).abs() < 1e-6, "{off} {n:?}");
    }
}
