// Pinned particles on the GPU: after G2P (and the rigid projection and contact) every pinned
// particle is put where its keyframed pose says at the substep's end, with the pose's velocity
// ẋ + ω × r and C = [ω]×. The CPU twin is `sim::pins` (the same f32 arithmetic). The substep's
// end time is `params.domain_max.w`.

//#include "common.wgsl"

const NO_PIN: u32 = 0xffffffffu;

// Per particle (setup order): index into pin_members, or NO_PIN.
@group(0) @binding(32) var<storage, read_write> pin_of: array<u32>;
// Per pinned particle: its offset in the track's frame at the first key (xyz), its track (w, bits).
@group(0) @binding(33) var<storage, read_write> pin_members: array<vec4<f32>>;
// Two per key: (t, x, y, z) and the unit quaternion (w, x, y, z).
@group(0) @binding(34) var<storage, read_write> pin_keys: array<vec4<f32>>;
// Where each track's keys start (tracks + 1 entries).
@group(0) @binding(35) var<storage, read_write> pin_tracks: array<u32>;

fn quat_mul(a: vec4<f32>, b: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(
        a.x * b.x - a.y * b.y - a.z * b.z - a.w * b.w,
        a.x * b.y + a.y * b.x + a.z * b.w - a.w * b.z,
        a.x * b.z - a.y * b.w + a.z * b.x + a.w * b.y,
        a.x * b.w + a.y * b.z - a.z * b.y + a.w * b.x,
    );
}

// v + 2w (u × v) + 2 u × (u × v), q = (w, x, y, z) in xyzw order.
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let u = q.yzw;
    let t = 2.0 * cross(u, v);
    return v + q.x * t + cross(u, t);
}

struct Arc {
    axis: vec3<f32>,
    angle: f32,
}

// The shortest-arc rotation from q0 to q1 (world frame).
fn shortest_arc(q0: vec4<f32>, q1: vec4<f32>) -> Arc {
    var d = quat_mul(q1, vec4<f32>(q0.x, -q0.y, -q0.z, -q0.w));
    if d.x < 0.0 {
        d = -d;
    }
    let s = sqrt(d.y * d.y + d.z * d.z + d.w * d.w);
    if s < 1e-7 {
        return Arc(vec3<f32>(0.0, 0.0, 1.0), 0.0);
    }
    return Arc(d.yzw / s, 2.0 * atan2(s, d.x));
}

// The segment of `track` holding t (its first key's index), or NO_PIN outside the keys.
fn segment_at(track: u32, t: f32) -> u32 {
    let start = pin_tracks[track];
    let end = pin_tracks[track + 1u];
    for (var k = start; k + 1u < end; k++) {
        if t >= pin_keys[2u * k].x && t < pin_keys[2u * (k + 1u)].x {
            return k;
        }
    }
    return NO_PIN;
}

struct PinPose {
    x: vec3<f32>,
    q: vec4<f32>,
    velocity: vec3<f32>,
    omega: vec3<f32>,
}

fn pose_at(track: u32, t: f32, t_rates: f32) -> PinPose {
    let first = pin_tracks[track];
    let last = pin_tracks[track + 1u] - 1u;
    var pose = PinPose(pin_keys[2u * first].yzw, pin_keys[2u * first + 1u], vec3<f32>(0.0), vec3<f32>(0.0));
    let seg = segment_at(track, t);
    if seg != NO_PIN {
        let a = pin_keys[2u * seg];
        let b = pin_keys[2u * seg + 2u];
        let s = clamp((t - a.x) / (b.x - a.x), 0.0, 1.0);
        let arc = shortest_arc(pin_keys[2u * seg + 1u], pin_keys[2u * seg + 3u]);
        let half = 0.5 * s * arc.angle;
        pose.x = a.yzw + s * (b.yzw - a.yzw);
        pose.q = quat_mul(vec4<f32>(cos(half), arc.axis * sin(half)), pin_keys[2u * seg + 1u]);
    } else if t >= pin_keys[2u * first].x {
        pose.x = pin_keys[2u * last].yzw;
        pose.q = pin_keys[2u * last + 1u];
    }
    let rates = segment_at(track, t_rates);
    if rates != NO_PIN {
        let a = pin_keys[2u * rates];
        let b = pin_keys[2u * rates + 2u];
        let span = b.x - a.x;
        let arc = shortest_arc(pin_keys[2u * rates + 1u], pin_keys[2u * rates + 3u]);
        pose.velocity = (b.yzw - a.yzw) / span;
        pose.omega = arc.axis * (arc.angle / span);
    }
    return pose;
}

@compute @workgroup_size(64)
fn pin_apply(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
             @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    let m = pin_of[p];
    if m == NO_PIN || (material_id[p] & INACTIVE) != 0u {
        return;
    }
    let member = pin_members[m];
    let t_end = params.domain_max.w;
    let pose = pose_at(bitcast<u32>(member.w), t_end, t_end - 0.5 * params.gravity_dt.w);
    let r = quat_rotate(pose.q, member.xyz);
    let v = pose.velocity + cross(pose.omega, r);
    pos[p] = vec4<f32>(pose.x + r, pos[p].w);
    vel[p] = vec4<f32>(v, vel[p].w);
    let w = pose.omega;
    store_affine(p, mat3x3<f32>(vec3<f32>(0.0, w.z, -w.y), vec3<f32>(-w.z, 0.0, w.x), vec3<f32>(w.y, -w.x, 0.0)));
    // Non-negative floats order like their bit patterns.
    atomicMax(&stats[STAT_MAX_SPEED], bitcast<u32>(max(length(v), 0.0)));
}
