// Runs the NACC return map on a list of trial states, so tests can compare the GPU's values with
// the CPU's `nacc::project_with` (and `yield-map`). Its own bind group: inputs
// (p_tr, q_tr, p0, β) and (M, k (negative = ∞), map, unused) per state; outputs (p, q, case, y).

//#include "nacc.wgsl"

@group(0) @binding(0) var<storage, read> probe_in: array<vec4<f32>>;
@group(0) @binding(1) var<storage, read_write> probe_out: array<vec4<f32>>;

@compute @workgroup_size(64)
fn nacc_probe(@builtin(global_invocation_id) gid: vec3<u32>) {
    let i = gid.x;
    if 2u * i + 1u >= arrayLength(&probe_in) {
        return;
    }
    let a = probe_in[2u * i];
    let b = probe_in[2u * i + 1u];
    let r = nacc_project(a.x, a.y, a.z, a.w, b.x, b.y, u32(b.z));
    probe_out[i] = vec4<f32>(r.p, r.q, f32(r.case_), nacc_yield(r.p, r.q, a.z, a.w, b.x));
}
