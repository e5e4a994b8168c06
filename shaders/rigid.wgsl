// Rigid means rigid, on the GPU: after every G2P the particles of each rigid body are projected
// onto the rigid motion V + ω × r that keeps the body's linear and angular momentum, positions
// turned exactly by ω dt about the centre of mass, C = [ω]× and F its polar rotation. The CPU
// twin is `sim::cpu::rigid` (f64 sums there; f32 here, taken about the body's first particle so
// the second moments do not cancel). One workgroup sums one body in a fixed order
// (deterministic), its first thread solves for the motion; then one thread per particle applies it.

//#include "common.wgsl"
//#include "svd3.wgsl"

const NO_BODY: u32 = 0xffffffffu;
// Per body: centre (0..3), V (4..7), ω (8..11), R row-major (12..21), has mass (23).
const BODY_STRIDE: u32 = 24u;
const SUMS: u32 = 16u;

var<workgroup> partial: array<array<f32, 16>, 64>;

fn body_reference(start: u32, dt: f32) -> vec3<f32> {
    let first = rigid_members[start];
    return pos[first].xyz - dt * vel[first].xyz;
}

// Σ m, Σ m r, Σ m v, Σ m r × v, Σ m r rᵀ (xx, yy, zz, xy, xz, yz) over this thread's members.
fn member_sums(start: u32, end: u32, lid: u32, reference: vec3<f32>, dt: f32) -> array<f32, 16> {
    var s: array<f32, 16>;
    for (var k = start + lid; k < end; k += WG) {
        let p = rigid_members[k];
        if (material_id[p] & INACTIVE) != 0u {
            continue;
        }
        let v = vel[p].xyz;
        let m = vel[p].w;
        let r = pos[p].xyz - dt * v - reference;
        let l = cross(r, v);
        let e = array<f32, 16>(m, m * r.x, m * r.y, m * r.z, m * v.x, m * v.y, m * v.z, m * l.x, m * l.y,
            m * l.z, m * r.x * r.x, m * r.y * r.y, m * r.z * r.z, m * r.x * r.y, m * r.x * r.z, m * r.y * r.z);
        for (var i = 0u; i < SUMS; i++) {
            s[i] += e[i];
        }
    }
    return s;
}

// I⁺ L for the symmetric inertia I: singular directions (a line of particles) do not spin.
fn solve_inertia(inertia: mat3x3<f32>, l: vec3<f32>) -> vec3<f32> {
    let svd = svd3(inertia);
    let tol = 1e-6 * max(abs(svd.sigma.x), 1e-30);
    var inv = vec3<f32>(0.0);
    for (var i = 0u; i < 3u; i++) {
        if abs(svd.sigma[i]) > tol {
            inv[i] = 1.0 / svd.sigma[i];
        }
    }
    return svd.v * (diag3(inv) * (transpose(svd.u) * l));
}

// exp([θ]×) by Rodrigues' formula, row-major.
fn rotation_rows(theta: vec3<f32>) -> array<f32, 9> {
    let angle = length(theta);
    var k = vec3<f32>(0.0);
    if angle > 0.0 {
        k = theta / angle;
    }
    let s = sin(angle);
    let c = 1.0 - cos(angle);
    return array<f32, 9>(
        1.0 - c * (k.y * k.y + k.z * k.z), -s * k.z + c * k.x * k.y, s * k.y + c * k.x * k.z,
        s * k.z + c * k.x * k.y, 1.0 - c * (k.x * k.x + k.z * k.z), -s * k.x + c * k.y * k.z,
        -s * k.y + c * k.x * k.z, s * k.x + c * k.y * k.z, 1.0 - c * (k.x * k.x + k.y * k.y),
    );
}

fn store_motion(body: u32, s: array<f32, 16>, reference: vec3<f32>, dt: f32) {
    let b = body * BODY_STRIDE;
    let mass = s[0];
    rigid_state[b + 23u] = select(0.0, 1.0, mass > 0.0);
    if !(mass > 0.0) {
        return;
    }
    let d = vec3<f32>(s[1], s[2], s[3]) / mass;
    let linear = vec3<f32>(s[4], s[5], s[6]) / mass;
    // About the centre: L_c = Σ m r × v − M d × V, Σ m r' r'ᵀ = Σ m r rᵀ − M d dᵀ.
    let l = vec3<f32>(s[7], s[8], s[9]) - mass * cross(d, linear);
    let rr = mat3x3<f32>(vec3<f32>(s[10], s[13], s[14]), vec3<f32>(s[13], s[11], s[15]),
        vec3<f32>(s[14], s[15], s[12])) - mass * mat3x3<f32>(d * d.x, d * d.y, d * d.z);
    let trace = rr[0][0] + rr[1][1] + rr[2][2];
    let inertia = mat3x3<f32>(vec3<f32>(trace, 0.0, 0.0), vec3<f32>(0.0, trace, 0.0), vec3<f32>(0.0, 0.0, trace)) - rr;
    let w = solve_inertia(inertia, l);
    let centre = reference + d;
    let rot = rotation_rows(w * dt);
    for (var a = 0u; a < 3u; a++) {
        rigid_state[b + a] = centre[a];
        rigid_state[b + 4u + a] = linear[a];
        rigid_state[b + 8u + a] = w[a];
    }
    for (var i = 0u; i < 9u; i++) {
        rigid_state[b + 12u + i] = rot[i];
    }
}

@compute @workgroup_size(64)
fn rigid_sums(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
              @builtin(local_invocation_index) lid: u32) {
    let body = wid.y * nwg.x + wid.x;
    // Uniform per workgroup, so every thread reaches the barriers below or none does.
    if body >= params.counts.w {
        return;
    }
    let dt = params.gravity_dt.w;
    let start = rigid_offsets[body];
    let end = rigid_offsets[body + 1u];
    let reference = body_reference(start, dt);
    partial[lid] = member_sums(start, end, lid, reference, dt);
    workgroupBarrier();
    for (var stride = WG / 2u; stride > 0u; stride = stride / 2u) {
        if lid < stride {
            for (var i = 0u; i < SUMS; i++) {
                partial[lid][i] += partial[lid + stride][i];
            }
        }
        workgroupBarrier();
    }
    if lid == 0u {
        store_motion(body, partial[0], reference, dt);
    }
}

@compute @workgroup_size(64)
fn rigid_apply(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    let body = rigid_body[p];
    if body == NO_BODY || (material_id[p] & INACTIVE) != 0u {
        return;
    }
    let b = body * BODY_STRIDE;
    if rigid_state[b + 23u] == 0.0 {
        return;
    }
    let dt = params.gravity_dt.w;
    let centre = vec3<f32>(rigid_state[b], rigid_state[b + 1u], rigid_state[b + 2u]);
    let linear = vec3<f32>(rigid_state[b + 4u], rigid_state[b + 5u], rigid_state[b + 6u]);
    let w = vec3<f32>(rigid_state[b + 8u], rigid_state[b + 9u], rigid_state[b + 10u]);
    let r = pos[p].xyz - dt * vel[p].xyz - centre;
    var turned = vec3<f32>(0.0);
    for (var i = 0u; i < 3u; i++) {
        let row = b + 12u + 3u * i;
        turned[i] = rigid_state[row] * r.x + rigid_state[row + 1u] * r.y + rigid_state[row + 2u] * r.z;
    }
    pos[p] = vec4<f32>(centre + linear * dt + turned, pos[p].w);
    vel[p] = vec4<f32>(linear + cross(w, r), vel[p].w);
    store_affine(p, mat3x3<f32>(vec3<f32>(0.0, w.z, -w.y), vec3<f32>(-w.z, 0.0, w.x), vec3<f32>(w.y, -w.x, 0.0)));
    let rotation = polar_rotation(load_mat3(p, 0u));
    store_defgrad(p, rotation);
    // A rigid body has no plastic part: its total F is the same rotation.
    if params.counts.y != 0u {
        for (var row = 0u; row < 3u; row++) {
            for (var col = 0u; col < 3u; col++) {
                total_defgrad[p * 9u + row * 3u + col] = rotation[col][row];
            }
        }
    }
}
