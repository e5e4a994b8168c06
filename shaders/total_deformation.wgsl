// Every substep before P2G, only for scenes that deform their Gaussians by the total deformation
// gradient (`[render] deform = "total"`): F ← (I + dt C) F with the C of the previous G2P, the
// update P2G gives the elastic F before plasticity projects it. Its CPU twin is
// `sim::total_deformation::advance`.

//#include "common.wgsl"

@compute @workgroup_size(64)
fn total_deformation(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
                     @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    let dt = params.gravity_dt.w;
    let b = p * 9u;
    var a: array<f32, 9>;
    var f: array<f32, 9>;
    for (var i = 0u; i < 9u; i++) {
        a[i] = affine[b + i] * dt;
        f[i] = total_defgrad[b + i];
    }
    a[0] += 1.0;
    a[4] += 1.0;
    a[8] += 1.0;
    for (var r = 0u; r < 3u; r++) {
        for (var c = 0u; c < 3u; c++) {
            total_defgrad[b + r * 3u + c] = a[r * 3u] * f[c] + a[r * 3u + 1u] * f[3u + c] + a[r * 3u + 2u] * f[6u + c];
        }
    }
}
