//! Rigid kinematic motion of colliders (and anything else that follows a path): the pose at a
//! time and the velocity field it implies. One place evaluates paths, so colliders, pinned
//! particles and exporters agree on what a keyframe means.
//!
//! A pose is relative to the rest placement: rotate by `rotation` about the pivot (the
//! collider's centre at rest), then move by `translation`. A world point at time t is
//! `pivot + translation + R (x_rest − pivot)`; its velocity is `v + ω × (x − pivot − translation)`.

use crate::sim::error::SimError;

/// A unit quaternion `[w, x, y, z]`.
pub type Quat = [f64; 4];

pub const IDENTITY: Quat = [1.0, 0.0, 0.0, 0.0];

/// Hamilton product `a ⊗ b` (apply b, then a).
pub fn quat_mul(a: Quat, b: Quat) -> Quat {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

pub fn quat_conj(q: Quat) -> Quat {
    [q[0], -q[1], -q[2], -q[3]]
}

/// `q` scaled to unit length (identity for a zero quaternion).
pub fn quat_normalize(q: Quat) -> Quat {
    let n = (q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if n > 0.0 && n.is_finite() {
        q.map(|c| c / n)
    } else {
        IDENTITY
    }
}

/// `v` rotated by the unit quaternion `q`.
pub fn rotate(q: Quat, v: [f64; 3]) -> [f64; 3] {
    let u = [q[1], q[2], q[3]];
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    std::array::from_fn(|a| v[a] + q[0] * t[a] + ut[a])
}

pub fn cross(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// The rotation by angle |w| about w (an axis-angle vector).
pub fn quat_from_rotvec(w: [f64; 3]) -> Quat {
    let angle = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
    if angle < 1e-300 {
        return IDENTITY;
    }
    let s = (0.5 * angle).sin() / angle;
    [(0.5 * angle).cos(), w[0] * s, w[1] * s, w[2] * s]
}

/// The axis-angle vector of a unit quaternion, taking the shorter arc.
pub fn quat_to_rotvec(q: Quat) -> [f64; 3] {
    let q = if q[0] < 0.0 { q.map(|c| -c) } else { q };
    let s = (q[1] * q[1] + q[2] * q[2] + q[3] * q[3]).sqrt();
    if s < 1e-300 {
        return [0.0; 3];
    }
    let angle = 2.0 * s.atan2(q[0]);
    [q[1] * angle / s, q[2] * angle / s, q[3] * angle / s]
}

/// Spherical interpolation from `a` to `b` along the shorter arc.
pub fn slerp(a: Quat, b: Quat, s: f64) -> Quat {
    let d = quat_mul(b, quat_conj(a));
    let w = quat_to_rotvec(d);
    quat_normalize(quat_mul(quat_from_rotvec(w.map(|c| c * s)), a))
}

/// A rigid displacement from the rest placement (see the module doc).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub translation: [f64; 3],
    pub rotation: Quat,
}

impl Pose {
    pub const REST: Pose = Pose { translation: [0.0; 3], rotation: IDENTITY };

    /// A rest-placement point `x` about `pivot`, moved into the world.
    pub fn apply(&self, pivot: [f64; 3], x: [f64; 3]) -> [f64; 3] {
        let r = rotate(self.rotation, std::array::from_fn(|a| x[a] - pivot[a]));
        std::array::from_fn(|a| pivot[a] + self.translation[a] + r[a])
    }

    /// The rest-placement point that [`Pose::apply`] takes to the world point `x`.
    pub fn inverse_apply(&self, pivot: [f64; 3], x: [f64; 3]) -> [f64; 3] {
        let d = std::array::from_fn(|a| x[a] - pivot[a] - self.translation[a]);
        let r = rotate(quat_conj(self.rotation), d);
        std::array::from_fn(|a| pivot[a] + r[a])
    }
}

/// One path keyframe: the time, the pivot's position and the orientation there.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Keyframe {
    pub t: f64,
    pub position: [f64; 3],
    pub rotation: Quat,
}

/// How a collider moves: kinematic, never pushed back by the material.
#[derive(Debug, Clone, PartialEq)]
pub enum Motion {
    Static,
    /// Constant linear velocity (m/s) of the pivot and angular velocity (rad/s) about it.
    Constant { velocity: [f32; 3], angular_velocity: [f32; 3] },
    /// Keyframes, positions interpolated linearly and orientations by slerp, relative to the
    /// first keyframe (so the rest placement is where the collider sits there); held outside.
    Keyframes(Vec<Keyframe>),
}

impl Motion {
    /// A constant translation, no spin.
    pub fn translating(velocity: [f32; 3]) -> Motion {
        Motion::Constant { velocity, angular_velocity: [0.0; 3] }
    }

    /// Translation-only `(t, x, y, z)` keyframes.
    pub fn translation_keys(keys: &[[f32; 4]]) -> Motion {
        Motion::Keyframes(
            keys.iter()
                .map(|k| Keyframe { t: k[0] as f64, position: [1, 2, 3].map(|a| k[a] as f64), rotation: IDENTITY })
                .collect(),
        )
    }

    /// The displacement from the rest placement at time `t`.
    pub fn pose_at(&self, t: f64) -> Pose {
        match self {
            Motion::Static => Pose::REST,
            Motion::Constant { velocity, angular_velocity } => Pose {
                translation: velocity.map(|v| v as f64 * t),
                rotation: quat_from_rotvec(angular_velocity.map(|w| w as f64 * t)),
            },
            Motion::Keyframes(k) => {
                let at = sample(k, t);
                let k0 = k[0];
                Pose {
                    translation: std::array::from_fn(|a| at.position[a] - k0.position[a]),
                    rotation: quat_normalize(quat_mul(at.rotation, quat_conj(k0.rotation))),
                }
            }
        }
    }

    /// Linear velocity of the pivot and angular velocity (world frame) at time `t`: the current
    /// keyframe segment's slopes; zero outside the keyframes.
    pub fn velocity_at(&self, t: f64) -> ([f64; 3], [f64; 3]) {
        match self {
            Motion::Static => ([0.0; 3], [0.0; 3]),
            Motion::Constant { velocity, angular_velocity } => {
                (velocity.map(|v| v as f64), angular_velocity.map(|w| w as f64))
            }
            Motion::Keyframes(k) => {
                for w in k.windows(2) {
                    if t >= w[0].t && t < w[1].t {
                        let s = 1.0 / (w[1].t - w[0].t);
                        let v = std::array::from_fn(|a| (w[1].position[a] - w[0].position[a]) * s);
                        let turn = quat_to_rotvec(quat_mul(w[1].rotation, quat_conj(w[0].rotation)));
                        return (v, turn.map(|c| c * s));
                    }
                }
                ([0.0; 3], [0.0; 3])
            }
        }
    }

    /// The translation part of [`Motion::pose_at`].
    pub fn offset(&self, t: f64) -> [f64; 3] {
        self.pose_at(t).translation
    }

    pub fn is_moving(&self) -> bool {
        !matches!(self, Motion::Static)
    }

    /// The largest speed a point within `radius` of the pivot reaches on the motion.
    pub fn max_speed(&self, radius: f64) -> f64 {
        let norm = |v: [f64; 3]| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]).sqrt();
        match self {
            Motion::Static => 0.0,
            Motion::Constant { .. } => {
                let (v, w) = self.velocity_at(0.0);
                norm(v) + norm(w) * radius
            }
            Motion::Keyframes(k) => k
                .windows(2)
                .map(|w| {
                    let (v, om) = self.velocity_at(w[0].t);
                    norm(v) + norm(om) * radius
                })
                .fold(0.0, f64::max),
        }
    }

    /// A collider's motion from a constant velocity and spin or keyframes (which win). Rows
    /// are `[t, x, y, z]` or `[t, x, y, z, qw, qx, qy, qz]`, all of one length; `index` names
    /// the collider in errors.
    pub fn resolve(
        velocity: &[f32; 3],
        angular_velocity: &[f32; 3],
        keyframes: Option<&[Vec<f32>]>,
        index: usize,
    ) -> Result<Motion, SimError> {
        let bad = |message: String| SimError::InvalidConfig {
            field: "colliders.path.keyframes",
            message: format!("collider {index}: {message}"),
        };
        let Some(rows) = keyframes else {
            let moving = velocity.iter().chain(angular_velocity).any(|&v| v != 0.0);
            return Ok(if moving {
                Motion::Constant { velocity: *velocity, angular_velocity: *angular_velocity }
            } else {
                Motion::Static
            });
        };
        if rows.is_empty() {
            return Err(bad("needs at least one keyframe".into()));
        }
        let width = rows[0].len();
        let mut keys = Vec::with_capacity(rows.len());
        for (j, r) in rows.iter().enumerate() {
            if r.len() != width || !(width == 4 || width == 8) {
                return Err(bad(format!(
                    "keyframe {j} has {} values; every row must be [t, x, y, z] or every row \
                     [t, x, y, z, qw, qx, qy, qz] (the first row has {width})",
                    r.len()
                )));
            }
            if r.iter().any(|c| !c.is_finite()) {
                return Err(bad(format!("keyframe {j} is not finite")));
            }
            let q = if width == 8 { [r[4], r[5], r[6], r[7]].map(|c| c as f64) } else { IDENTITY };
            if width == 8 && q.iter().map(|c| c * c).sum::<f64>() < 1e-12 {
                return Err(bad(format!("keyframe {j}: the quaternion is zero")));
            }
            keys.push(Keyframe { t: r[0] as f64, position: [1, 2, 3].map(|a| r[a] as f64), rotation: quat_normalize(q) });
        }
        if keys.windows(2).any(|w| w[1].t.partial_cmp(&w[0].t) != Some(std::cmp::Ordering::Greater)) {
            return Err(bad("keyframe times must increase".into()));
        }
        Ok(Motion::Keyframes(keys))
    }
}

/// The keyframe path's position and orientation at `t`, held outside the keys.
fn sample(k: &[Keyframe], t: f64) -> Keyframe {
    if t <= k[0].t {
        return k[0];
    }
    for w in k.windows(2) {
        if t < w[1].t {
            let s = (t - w[0].t) / (w[1].t - w[0].t);
            return Keyframe {
                t,
                position: std::array::from_fn(|a| w[0].position[a] + s * (w[1].position[a] - w[0].position[a])),
                rotation: slerp(w[0].rotation, w[1].rotation, s),
            };
        }
    }
    k[k.len() - 1]
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: [f64; 3], b: [f64; 3], tol: f64) -> bool {
        (0..3).all(|i| (a[i] - b[i]).abs() < tol)
    }

    /// A quarter turn about z in 0.5 s: the pose at the middle is 45°, the spin π rad/s, and
    /// the velocity field is ω × r (checked against a finite difference of the pose).
    #[test]
    fn a_rotating_path_slerps_and_has_the_spin_of_its_segment() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let rows = vec![vec![0.0, 1.0, 2.0, 3.0, 1.0, 0.0, 0.0, 0.0], vec![0.5, 1.0, 2.0, 3.0, h as f32, 0.0, 0.0, h as f32]];
        let m = Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&rows), 0).unwrap();
        let pivot = [1.0, 2.0, 3.0];
        let p = m.pose_at(0.25).apply(pivot, [2.0, 2.0, 3.0]);
        let c = std::f64::consts::FRAC_PI_4.cos();
        assert!(close(p, [1.0 + c, 2.0 + c, 3.0], 1e-6), "{p:?}");
        let end = m.pose_at(1.0).apply(pivot, [2.0, 2.0, 3.0]);
        assert!(close(end, [1.0, 3.0, 3.0], 1e-6), "{end:?}");
        let (v, w) = m.velocity_at(0.25);
        assert!(close(v, [0.0; 3], 1e-12) && close(w, [0.0, 0.0, std::f64::consts::PI], 1e-5), "{w:?}");
        let dt = 1e-6;
        let a = m.pose_at(0.25 - dt).apply(pivot, [2.0, 2.0, 3.0]);
        let b = m.pose_at(0.25 + dt).apply(pivot, [2.0, 2.0, 3.0]);
        let fd: [f64; 3] = std::array::from_fn(|i| (b[i] - a[i]) / (2.0 * dt));
        let r: [f64; 3] = std::array::from_fn(|i| p[i] - pivot[i]);
        assert!(close(fd, cross(w, r), 1e-4), "{fd:?} vs {:?}", cross(w, r));
        // The inverse takes the world point back.
        assert!(close(m.pose_at(0.25).inverse_apply(pivot, p), [2.0, 2.0, 3.0], 1e-9));
    }

    #[test]
    fn constant_spin_and_plain_rows() {
        let m = Motion::resolve(&[1.0, 0.0, 0.0], &[0.0, 0.0, 2.0], None, 0).unwrap();
        let p = m.pose_at(std::f64::consts::FRAC_PI_4).apply([0.0; 3], [1.0, 0.0, 0.0]);
        assert!(close(p, [std::f64::consts::FRAC_PI_4, 1.0, 0.0], 1e-9), "{p:?}");
        let rows = vec![vec![0.0, 0.0, 0.0, 0.0], vec![2.0, 2.0, 0.0, 0.0]];
        let m = Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&rows), 0).unwrap();
        assert_eq!(m.pose_at(1.0).translation, [1.0, 0.0, 0.0]);
        assert_eq!(m.pose_at(1.0).rotation, IDENTITY);
        let mixed = vec![vec![0.0, 0.0, 0.0, 0.0], vec![1.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0]];
        let e = Motion::resolve(&[0.0; 3], &[0.0; 3], Some(&mixed), 2).unwrap_err().to_string();
        assert!(e.contains("collider 2") && e.contains("keyframe 1 has 8 values"), "{e}");
    }
}
