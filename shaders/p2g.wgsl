// Particle to grid (MLS-MPM, APIC, quadratic B-splines): scatter mass and momentum, with the
// stress force folded into the affine term (Hu et al. 2018).

//#include "common.wgsl"
//#include "atomics.wgsl"
//#include "svd3.wgsl"
//#include "models.wgsl"

@compute @workgroup_size(64)
fn p2g(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
       @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    let x = pos[p];
    let base = stencil_base(x.xyz);
    if !stencil_inside(base) {
        return;
    }
    let dx = params.origin.w;
    let inv_dx = 1.0 / dx;
    let dt = params.gravity_dt.w;
    let vm = vel[p];
    let mass = vm.w;
    let mat = materials[material_id[p]];
    let f = load_mat3(p, 0u);
    let c = load_mat3(p, 1u);
    let tau = kirchhoff(f, mat);
    let stress = (-dt * x.w * 4.0 * inv_dx * inv_dx) * tau;
    let aff = stress + mass * c;
    let mv = mass * vm.xyz;
    let fx = (x.xyz - params.origin.xyz) * inv_dx - vec3<f32>(base);
    let w = bspline(fx);
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            for (var k = 0u; k < 3u; k++) {
                let offset = vec3<f32>(f32(i), f32(j), f32(k));
                let dpos = (offset - fx) * dx;
                let weight = w[i].x * w[j].y * w[k].z;
                let slot = node_slot(vec3<u32>(base) + vec3<u32>(i, j, k));
                if slot == BLOCK_EMPTY {
                    continue;
                }
                let mom = weight * (mv + aff * dpos);
                acc_add(slot, 0u, mom.x);
                acc_add(slot, 1u, mom.y);
                acc_add(slot, 2u, mom.z);
                acc_add(slot, 3u, weight * mass);
            }
        }
    }
}
