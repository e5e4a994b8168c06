//! Pinned particles: kinematic parts whose position and velocity a keyframed rigid pose
//! prescribes every substep (after G2P, on both backends: `shaders/pins.wgsl` mirrors this
//! file's f32 arithmetic). Their momentum enters the grid in the next P2G like anyone's, so a
//! held end drags, lifts or swings the rest of the body.
//!
//! A track's keys are `(t, x, q)`; between keys the position is linear and the rotation turns at
//! the constant angular velocity of the shortest arc from one key's quaternion to the next (a
//! slerp); before the first and after the last key the pose is held. A pinned particle keeps
//! its offset in the pose's frame: `p(t) = x(t) + R(t) R(t0)ᵀ (p_rest − x(t0))`, velocity
//! `ẋ + ω × (p − x)`. Membership is keyed by particle id (setup index), so the CPU's reordering
//! and checkpoints do not change it.

use crate::sim::error::SimError;
use crate::sim::state::Particles;

/// No pin (the value of [`PinSet::member_of`] for free particles).
pub const NO_PIN: u32 = u32::MAX;

/// One keyframe of a pose track: time (s), position (m), unit quaternion `[w, x, y, z]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PoseKey {
    pub t: f32,
    pub x: [f32; 3],
    pub q: [f32; 4],
}

/// Keyframed rigid poses, times strictly increasing.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PoseTrack {
    pub keys: Vec<PoseKey>,
}

/// A pose and its rates at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Pose {
    pub x: [f32; 3],
    pub q: [f32; 4],
    /// Linear velocity of the pose's origin (m/s).
    pub velocity: [f32; 3],
    /// Angular velocity (rad/s, world frame).
    pub omega: [f32; 3],
}

/// One pinned particle: its track and its offset in the track's frame at the first key.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PinMember {
    pub track: u32,
    pub local: [f32; 3],
}

/// Which particles are pinned to which track.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct PinSet {
    pub tracks: Vec<PoseTrack>,
    /// Per particle id: index into `members`, or [`NO_PIN`].
    pub member_of: Vec<u32>,
    pub members: Vec<PinMember>,
}

pub fn quat_mul(a: [f32; 4], b: [f32; 4]) -> [f32; 4] {
    [
        a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
        a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
        a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
        a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
    ]
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

/// `v` rotated by the unit quaternion `q`: v + 2w (u × v) + 2 u × (u × v).
pub fn rotate(q: [f32; 4], v: [f32; 3]) -> [f32; 3] {
    let u = [q[1], q[2], q[3]];
    let t = cross(u, v).map(|c| 2.0 * c);
    let ut = cross(u, t);
    std::array::from_fn(|k| v[k] + q[0] * t[k] + ut[k])
}

fn conjugate(q: [f32; 4]) -> [f32; 4] {
    [q[0], -q[1], -q[2], -q[3]]
}

/// The shortest-arc rotation from `q0` to `q1` (world frame) as an axis and angle.
fn arc(q0: [f32; 4], q1: [f32; 4]) -> ([f32; 3], f32) {
    let mut d = quat_mul(q1, conjugate(q0));
    if d[0] < 0.0 {
        d = d.map(|c| -c);
    }
    let s = (d[1] * d[1] + d[2] * d[2] + d[3] * d[3]).sqrt();
    if s < 1e-7 {
        return ([0.0, 0.0, 1.0], 0.0);
    }
    ([d[1] / s, d[2] / s, d[3] / s], 2.0 * s.atan2(d[0]))
}

fn axis_angle(axis: [f32; 3], angle: f32) -> [f32; 4] {
    let (s, c) = (0.5 * angle).sin_cos();
    [c, axis[0] * s, axis[1] * s, axis[2] * s]
}

impl PoseTrack {
    /// The pose at `t`, with the velocities of the segment holding `t_rates` (a substep's
    /// midpoint, so a kink at a key is taken on the side the substep spends its time).
    pub fn pose(&self, t: f32, t_rates: f32) -> Pose {
        let still = |k: &PoseKey| Pose { x: k.x, q: k.q, velocity: [0.0; 3], omega: [0.0; 3] };
        let Some(first) = self.keys.first() else {
            return Pose { x: [0.0; 3], q: [1.0, 0.0, 0.0, 0.0], velocity: [0.0; 3], omega: [0.0; 3] };
        };
        let mut pose = still(first);
        if let Some(seg) = self.segment(t) {
            let (a, b) = (&self.keys[seg], &self.keys[seg + 1]);
            let s = ((t - a.t) / (b.t - a.t)).clamp(0.0, 1.0);
            let (axis, angle) = arc(a.q, b.q);
            pose.x = std::array::from_fn(|k| a.x[k] + s * (b.x[k] - a.x[k]));
            pose.q = quat_mul(axis_angle(axis, s * angle), a.q);
        } else if t >= first.t {
            pose = still(self.keys.last().unwrap_or(first));
        }
        if let Some(seg) = self.segment(t_rates) {
            let (a, b) = (&self.keys[seg], &self.keys[seg + 1]);
            let span = b.t - a.t;
            let (axis, angle) = arc(a.q, b.q);
            pose.velocity = std::array::from_fn(|k| (b.x[k] - a.x[k]) / span);
            pose.omega = axis.map(|c| c * angle / span);
        }
        pose
    }

    /// The key `k` with `keys[k].t <= t < keys[k + 1].t`, if `t` is inside the track.
    fn segment(&self, t: f32) -> Option<usize> {
        self.keys.windows(2).position(|w| t >= w[0].t && t < w[1].t)
    }

    /// Whether the pose ever changes (a moving track can add energy).
    pub fn moves(&self) -> bool {
        self.keys.windows(2).any(|w| w[0].x != w[1].x || arc(w[0].q, w[1].q).1 != 0.0)
    }
}

impl PinSet {
    /// Pins the particles with `track_of[id] != NO_PIN` (`positions`: their rest positions) to
    /// `tracks`; an out-of-range track is an error.
    pub fn new(tracks: Vec<PoseTrack>, track_of: &[u32], positions: &[[f32; 3]]) -> Result<PinSet, SimError> {
        let mut member_of = vec![NO_PIN; track_of.len()];
        let mut members = Vec::new();
        for (id, &track) in track_of.iter().enumerate() {
            if track == NO_PIN {
                continue;
            }
            let key = tracks.get(track as usize).and_then(|t| t.keys.first()).ok_or_else(|| {
                SimError::InvalidConfig { field: "pins", message: format!("particle {id} names pin track {track}") }
            })?;
            let p = positions.get(id).copied().unwrap_or([0.0; 3]);
            let offset = std::array::from_fn(|k| p[k] - key.x[k]);
            member_of[id] = members.len() as u32;
            members.push(PinMember { track, local: rotate(conjugate(key.q), offset) });
        }
        Ok(PinSet { tracks, member_of, members })
    }

    pub fn is_empty(&self) -> bool {
        self.members.is_empty()
    }

    pub fn moves(&self) -> bool {
        self.tracks.iter().any(PoseTrack::moves)
    }

    /// Prescribes every active pinned particle's position at `t_end`, its velocity, and C = [ω]×
    /// (the rigid velocity gradient) after a substep of `dt`; returns the fastest pinned speed.
    pub fn apply(&self, p: &mut Particles, t_end: f32, dt: f32) -> f32 {
        if self.members.is_empty() {
            return 0.0;
        }
        let poses: Vec<Pose> = self.tracks.iter().map(|tr| tr.pose(t_end, t_end - 0.5 * dt)).collect();
        let mut vmax = 0.0f32;
        for i in 0..p.len() {
            let Some(&m) = self.member_of.get(p.id[i] as usize) else { continue };
            if m == NO_PIN || p.active[i] == 0 {
                continue;
            }
            let member = self.members[m as usize];
            let pose = poses[member.track as usize];
            let r = rotate(pose.q, member.local);
            let spin = cross(pose.omega, r);
            p.x[i] = std::array::from_fn(|k| pose.x[k] + r[k]);
            p.v[i] = std::array::from_fn(|k| pose.velocity[k] + spin[k]);
            let w = pose.omega;
            p.c[i] = [0.0, -w[2], w[1], w[2], 0.0, -w[0], -w[1], w[0], 0.0];
            vmax = vmax.max((p.v[i][0] * p.v[i][0] + p.v[i][1] * p.v[i][1] + p.v[i][2] * p.v[i][2]).sqrt());
        }
        vmax
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quarter_turn_track() -> PoseTrack {
        let s = std::f32::consts::FRAC_1_SQRT_2;
        PoseTrack {
            keys: vec![
                PoseKey { t: 0.0, x: [0.0; 3], q: [1.0, 0.0, 0.0, 0.0] },
                PoseKey { t: 1.0, x: [1.0, 0.0, 0.0], q: [s, 0.0, 0.0, s] },
            ],
        }
    }

    #[test]
    fn a_quarter_turn_slerps_with_constant_omega_and_holds_after_the_last_key() {
        let track = quarter_turn_track();
        let half = track.pose(0.5, 0.5);
        // Half way: 45° about z, position half way, ω = (π/2) ẑ, v = x̂.
        let e = rotate(half.q, [1.0, 0.0, 0.0]);
        let c = std::f32::consts::FRAC_1_SQRT_2;
        assert!((e[0] - c).abs() < 1e-6 && (e[1] - c).abs() < 1e-6, "{e:?}");
        assert!((half.x[0] - 0.5).abs() < 1e-6);
        assert!((half.omega[2] - std::f32::consts::FRAC_PI_2).abs() < 1e-5, "{:?}", half.omega);
        assert!((half.velocity[0] - 1.0).abs() < 1e-6);
        let after = track.pose(2.0, 2.0);
        assert_eq!((after.velocity, after.omega), ([0.0; 3], [0.0; 3]));
        assert!((rotate(after.q, [1.0, 0.0, 0.0])[1] - 1.0).abs() < 1e-6);
        assert!(track.moves());
    }

    #[test]
    fn pinned_particles_keep_their_offset_in_the_moving_frame() {
        let track = quarter_turn_track();
        let set = PinSet::new(vec![track], &[0, NO_PIN], &[[2.0, 0.0, 0.0], [5.0, 0.0, 0.0]]).unwrap();
        let mut p = Particles {
            x: vec![[2.0, 0.0, 0.0], [5.0, 0.0, 0.0]],
            v: vec![[0.0; 3]; 2],
            c: vec![[0.0; 9]; 2],
            id: vec![1, 0],
            active: vec![1, 1],
            ..Particles::default()
        };
        // Slot 1 holds particle id 0 (reordered); slot 0 is free and untouched.
        p.x.swap(0, 1);
        let vmax = set.apply(&mut p, 1.0, 0.01);
        assert_eq!(p.x[0], [5.0, 0.0, 0.0]);
        // Offset 2 x̂ turned a quarter about z, from the path's end at x = 1.
        assert!((p.x[1][0] - 1.0).abs() < 1e-5 && (p.x[1][1] - 2.0).abs() < 1e-5, "{:?}", p.x[1]);
        // v = ẋ + ω × r near the end of the segment: x̂ + (π/2) ẑ × 2ŷ = (1 − π, 0, 0).
        assert!((p.v[1][0] - (1.0 - std::f32::consts::PI)).abs() < 1e-3, "{:?}", p.v[1]);
        assert!((vmax - (std::f32::consts::PI - 1.0)).abs() < 1e-3);
        assert!(PinSet::new(vec![], &[0], &[[0.0; 3]]).is_err());
    }
}
