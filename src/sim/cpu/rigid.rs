//! Rigid means rigid: the particles of a `rigid` material move as one rigid body per connected
//! piece. After every G2P their velocities are projected onto the rigid motions V + ω × r that
//! keep the body's linear momentum P = Σ m v and angular momentum L = Σ m r × v (about its centre
//! of mass); positions are rotated exactly by ω dt about the centre, C becomes the rigid velocity
//! gradient [ω]× and F its polar rotation, so the body carries no elastic stress. The grid still
//! couples it two ways: P2G scatters its momentum with everyone else's, and G2P brings back what
//! the collisions and the surrounding material did to it before the projection.
//!
//! Bodies are the connected pieces (particles within 1.5 dx) of each rigid material at rest,
//! keyed by particle id, so the solver's reordering and checkpoints do not change them.

use std::collections::HashMap;

use nalgebra::{Matrix3, Rotation3, Vector3};

use crate::sim::models;
use crate::sim::params::{ModelKind, SimConfig};
use crate::sim::state::Particles;

/// Rigid body membership: `body[id]` is the body of the particle with setup index `id`.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct RigidBodies {
    body: Vec<Option<u32>>,
    count: usize,
}

impl RigidBodies {
    /// The connected pieces of every rigid material's particles, linked within `link`.
    pub fn from_setup(config: &SimConfig, positions: &[[f32; 3]], materials: &[u32], link: f32) -> RigidBodies {
        let rigid = |m: u32| config.materials.get(m as usize).is_some_and(|p| p.model == ModelKind::Rigid);
        let members: Vec<u32> = (0..positions.len() as u32).filter(|&i| rigid(materials[i as usize])).collect();
        let mut body = vec![None; positions.len()];
        if members.is_empty() {
            return RigidBodies { body, count: 0 };
        }
        let labels = connected_labels(&members, positions, materials, link);
        let mut ids: HashMap<u32, u32> = HashMap::new();
        for (k, &i) in members.iter().enumerate() {
            let next = ids.len() as u32;
            body[i as usize] = Some(*ids.entry(labels[k]).or_insert(next));
        }
        RigidBodies { body, count: ids.len() }
    }

    /// Each particle's body (`u32::MAX` for none), the particles of every body in id order, and
    /// where each body's run starts (`len() + 1` entries): the GPU backend's layout.
    pub fn flat(&self) -> (Vec<u32>, Vec<u32>, Vec<u32>) {
        let of: Vec<u32> = self.body.iter().map(|b| b.unwrap_or(u32::MAX)).collect();
        let mut offsets = vec![0u32; self.count + 1];
        for &b in self.body.iter().flatten() {
            offsets[b as usize + 1] += 1;
        }
        for i in 0..self.count {
            offsets[i + 1] += offsets[i];
        }
        let mut next = offsets.clone();
        let mut members = vec![0u32; offsets[self.count] as usize];
        for (id, b) in self.body.iter().enumerate() {
            if let Some(b) = b {
                members[next[*b as usize] as usize] = id as u32;
                next[*b as usize] += 1;
            }
        }
        (of, members, offsets)
    }

    /// Number of rigid bodies.
    pub fn len(&self) -> usize {
        self.count
    }
    pub fn is_empty(&self) -> bool {
        self.count == 0
    }

    /// Projects every body's particles onto its momentum-conserving rigid motion over the substep
    /// `dt` that G2P just took (x = x_old + dt v before the call).
    pub fn project(&self, p: &mut Particles, dt: f32) {
        if self.count == 0 {
            return;
        }
        let bodies = self.sums(p, dt);
        let motions: Vec<Option<Motion>> = bodies.iter().map(|b| b.motion(dt)).collect();
        for i in 0..p.len() {
            let Some(b) = self.of(p, i) else { continue };
            let (Some(m), body) = (&motions[b], &bodies[b]) else { continue };
            let x_old = old_position(p, i, dt);
            let r = x_old - body.centre();
            let v = m.linear + m.angular.cross(&r);
            let x = body.centre() + m.linear * dt as f64 + m.rotation * r;
            p.v[i] = [v.x as f32, v.y as f32, v.z as f32];
            p.x[i] = [x.x as f32, x.y as f32, x.z as f32];
            let w = m.angular;
            p.c[i] = [0.0, -w.z as f32, w.y as f32, w.z as f32, 0.0, -w.x as f32, -w.y as f32, w.x as f32, 0.0];
            p.f[i] = rotation_part(&p.f[i]);
            // A rigid body has no plastic part: its total F (when tracked) is the same rotation.
            if let Some(total) = p.f_total.get_mut(i) {
                *total = p.f[i];
            }
        }
    }

    fn of(&self, p: &Particles, i: usize) -> Option<usize> {
        if p.active[i] == 0 {
            return None;
        }
        self.body.get(p.id[i] as usize).copied().flatten().map(|b| b as usize)
    }

    /// Mass, first moment, momentum and the second-moment sums of every body at the substep's
    /// start positions (f64, particle order: deterministic).
    fn sums(&self, p: &Particles, dt: f32) -> Vec<BodySums> {
        let mut bodies = vec![BodySums::default(); self.count];
        for i in 0..p.len() {
            let Some(b) = self.of(p, i) else { continue };
            let m = p.mass[i] as f64;
            let x = old_position(p, i, dt);
            let v = Vector3::from(p.v[i]).map(|c| c as f64);
            let s = &mut bodies[b];
            s.mass += m;
            s.moment += m * x;
            s.momentum += m * v;
            s.x_cross_v += m * x.cross(&v);
            s.xx += m * x * x.transpose();
        }
        bodies
    }
}

/// The particle's position before G2P's advection.
fn old_position(p: &Particles, i: usize, dt: f32) -> Vector3<f64> {
    let (x, v) = (Vector3::from(p.x[i]), Vector3::from(p.v[i]));
    (x - v * dt).map(|c| c as f64)
}

/// F's polar rotation R = U Vᵀ (row-major).
fn rotation_part(f: &[f32; 9]) -> [f32; 9] {
    let (u, _, v) = models::svd3(&Matrix3::from_row_slice(f));
    let r = u * v.transpose();
    std::array::from_fn(|k| r[(k / 3, k % 3)])
}

#[derive(Debug, Clone, Copy, Default)]
struct BodySums {
    mass: f64,
    moment: Vector3<f64>,
    momentum: Vector3<f64>,
    /// Σ m x × v about the origin.
    x_cross_v: Vector3<f64>,
    /// Σ m x xᵀ about the origin.
    xx: Matrix3<f64>,
}

struct Motion {
    linear: Vector3<f64>,
    angular: Vector3<f64>,
    /// The rotation by ω dt over the substep.
    rotation: Rotation3<f64>,
}

impl BodySums {
    fn centre(&self) -> Vector3<f64> {
        self.moment / self.mass.max(f64::MIN_POSITIVE)
    }

    /// V = P / M and ω = I⁻¹ L about the centre of mass; `None` for a massless body. A body
    /// whose inertia is singular (a line of particles) spins only about the axes it resists.
    fn motion(&self, dt: f32) -> Option<Motion> {
        if !(self.mass > 0.0) {
            return None;
        }
        let c = self.centre();
        let linear = self.momentum / self.mass;
        // About the centre: L_c = Σ m x × v − M c × V, Σ m r rᵀ = Σ m x xᵀ − M c cᵀ.
        let l = self.x_cross_v - self.mass * c.cross(&linear);
        let rr = self.xx - self.mass * c * c.transpose();
        let inertia = Matrix3::identity() * rr.trace() - rr;
        let angular = inertia.pseudo_inverse(1e-12 * inertia.norm().max(f64::MIN_POSITIVE)).ok()? * l;
        Some(Motion { linear, angular, rotation: Rotation3::new(angular * dt as f64) })
    }
}

/// Labels of the connected pieces among `members` (same material, within `link`).
fn connected_labels(members: &[u32], positions: &[[f32; 3]], materials: &[u32], link: f32) -> Vec<u32> {
    let points: Vec<[f32; 3]> = members.iter().map(|&i| positions[i as usize]).collect();
    let material = |k: usize| materials[members[k] as usize];
    crate::util::components::connected_labels(&points, link.max(f32::MIN_POSITIVE), |a, b| material(a) == material(b))
}

#[cfg(test)]
mod tests {
    use super::super::tests::{config, cube, material};
    use super::*;
    use crate::sim::frames::ParticleSetup;
    use crate::sim::state::IDENTITY;
    use crate::sim::{Backend, BoundaryMode, ColliderParams, ColliderShape, Motion};

    fn particles(setup: &ParticleSetup, velocity: impl Fn(usize) -> [f32; 3]) -> Particles {
        let n = setup.len();
        Particles {
            x: setup.positions.clone(),
            v: (0..n).map(velocity).collect(),
            f: vec![[1.02, 0.01, 0.0, -0.01, 0.99, 0.0, 0.0, 0.0, 1.0]; n],
            c: vec![[0.0; 9]; n],
            plastic: vec![0.0; n],
            mass: (0..n).map(|i| 1e-3 * (1.0 + (i % 3) as f32)).collect(),
            volume0: setup.volumes.clone(),
            material: setup.material_ids.clone(),
            id: (0..n as u32).collect(),
            active: vec![1; n],
            f_total: Vec::new(),
        }
    }

    fn momenta(p: &Particles, select: &[bool], at: &[Vector3<f64>]) -> (Vector3<f64>, Vector3<f64>) {
        let (mut lin, mut ang) = (Vector3::zeros(), Vector3::zeros());
        for i in (0..p.len()).filter(|&i| select[i]) {
            let v = Vector3::from(p.v[i]).map(|c| c as f64) * p.mass[i] as f64;
            lin += v;
            ang += at[i].cross(&v);
        }
        (lin, ang)
    }

    #[test]
    fn the_projection_conserves_momentum_and_leaves_a_rigid_motion_and_rotations() {
        let dx = 0.02;
        let cfg = config(
            dx,
            vec![material(ModelKind::FixedCorotated, 1e3, 0.3, 2.0), material(ModelKind::Rigid, 1e3, 0.3, 2.0)],
            [0.0; 3],
        );
        // A rigid cube (material 1) beside a soft one (material 0), velocities far from rigid.
        let mut setup = cube([0.3, 0.5, 0.5], 5, dx, 1);
        let soft = cube([0.6, 0.5, 0.5], 3, dx, 0);
        setup.positions.extend(&soft.positions);
        setup.velocities.extend(&soft.velocities);
        setup.volumes.extend(&soft.volumes);
        setup.material_ids.extend(&soft.material_ids);
        let bodies = RigidBodies::from_setup(&cfg, &setup.positions, &setup.material_ids, 1.5 * dx);
        assert_eq!(bodies.len(), 1);
        let wobble = |i: usize| {
            let s = (i as f32 * 0.7).sin();
            [1.0 + s, -0.5 * (i as f32 * 1.3).cos(), 0.3 * s * s]
        };
        let mut p = particles(&setup, wobble);
        let dt = 1e-3;
        let rigid: Vec<bool> = p.material.iter().map(|&m| m == 1).collect();
        let x_old: Vec<Vector3<f64>> = (0..p.len()).map(|i| old_position(&p, i, dt)).collect();
        let before = momenta(&p, &rigid, &x_old);
        let soft_before: Vec<[f32; 3]> = (0..p.len()).filter(|&i| !rigid[i]).map(|i| p.v[i]).collect();
        bodies.project(&mut p, dt);
        let after = momenta(&p, &rigid, &x_old);
        assert!((before.0 - after.0).norm() < 1e-6 * before.0.norm(), "{before:?} {after:?}");
        assert!((before.1 - after.1).norm() < 1e-5 * before.1.norm(), "{before:?} {after:?}");
        // The soft particles are untouched.
        let soft_after: Vec<[f32; 3]> = (0..p.len()).filter(|&i| !rigid[i]).map(|i| p.v[i]).collect();
        assert_eq!(soft_before, soft_after);
        // v = V + ω × r: the velocity differences of any two rigid particles are ⟂ to their offset.
        let idx: Vec<usize> = (0..p.len()).filter(|&i| rigid[i]).collect();
        for w in idx.windows(7) {
            let (a, b) = (w[0], w[6]);
            let dv = Vector3::from(p.v[a]) - Vector3::from(p.v[b]);
            let dxv = (x_old[a] - x_old[b]).map(|c| c as f32);
            assert!(dv.dot(&dxv).abs() < 1e-4 * dv.norm().max(1.0) * dxv.norm(), "{a} {b}");
        }
        for &i in &idx {
            let f = Matrix3::from_row_slice(&p.f[i]);
            assert!((f.transpose() * f - Matrix3::identity()).norm() < 1e-5, "F {i} is not a rotation");
            assert!((f.determinant() - 1.0).abs() < 1e-5);
        }
    }

    #[test]
    fn separate_pieces_are_separate_bodies() {
        let dx = 0.02;
        let cfg = config(dx, vec![material(ModelKind::Rigid, 1e3, 0.3, 2.0)], [0.0; 3]);
        let mut setup = cube([0.3, 0.5, 0.5], 3, dx, 0);
        let other = cube([0.6, 0.5, 0.5], 3, dx, 0);
        setup.positions.extend(&other.positions);
        setup.material_ids.extend(&other.material_ids);
        let bodies = RigidBodies::from_setup(&cfg, &setup.positions, &setup.material_ids, 1.5 * dx);
        assert_eq!(bodies.len(), 2);
    }

    /// A soft jelly cube with a rigid core dropped on the ground: the core keeps its shape (F a
    /// rotation, pairwise distances unchanged) while the jelly around it squashes. Without the
    /// projection the core is as soft as the jelly (same E) and deforms with it.
    #[test]
    fn a_rigid_core_stays_undeformed_in_a_squashing_jelly() {
        let dx = 0.02;
        let mut cfg = config(
            dx,
            vec![material(ModelKind::FixedCorotated, 2e3, 0.3, 2.0), material(ModelKind::Rigid, 2e3, 0.3, 2.0)],
            [0.0, 0.0, -9.81],
        );
        cfg.colliders.push(
            ColliderParams::new(ColliderShape::Ground { height: 0.3 }, BoundaryMode::Separate, 0.5, Motion::Static, 0)
                .unwrap(),
        );
        let mut setup = cube([0.5, 0.5, 0.42], 10, dx, 0);
        let centre = Vector3::new(0.5f32, 0.5, 0.42);
        for i in 0..setup.len() {
            setup.velocities[i] = [0.3, 0.0, -4.0];
            if (Vector3::from(setup.positions[i]) - centre).amax() < 0.035 {
                setup.material_ids[i] = 1;
            }
        }
        let core: Vec<usize> = (0..setup.len()).filter(|&i| setup.material_ids[i] == 1).collect();
        assert!(core.len() >= 27, "{}", core.len());
        let rest = setup.positions.clone();
        let mut s = super::super::CpuSolver::new(cfg, setup).unwrap();
        let mut last = None;
        for _ in 0..4 {
            last = Some(s.advance_frame().unwrap());
        }
        let state = last.unwrap();
        let dist = |x: &[[f32; 3]], a: usize, b: usize| (Vector3::from(x[a]) - Vector3::from(x[b])).norm();
        let mut worst_core = 0.0f32;
        for w in core.windows(5) {
            let (a, b) = (w[0], w[4]);
            worst_core = worst_core.max((dist(&state.positions, a, b) - dist(&rest, a, b)).abs() / dist(&rest, a, b));
        }
        let strain = |i: usize| {
            let f = Matrix3::from_row_slice(&state.deformation[i]);
            (f.transpose() * f - Matrix3::identity()).norm()
        };
        for &i in &core {
            assert!(strain(i) < 1e-4, "core F {i} is not a rotation: {}", strain(i));
        }
        assert!(worst_core < 1e-3, "core strain {worst_core}");
        // The jelly of the same E around it did deform: the test would catch a soft core.
        let jelly = (0..state.deformation.len()).filter(|i| !core.contains(i)).map(strain).fold(0.0, f32::max);
        assert!(jelly > 0.02, "the jelly did not deform (max |FᵀF − I| {jelly}): the test shows nothing");
        assert_ne!(state.deformation[0], IDENTITY);
    }
}
