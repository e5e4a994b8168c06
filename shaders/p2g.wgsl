// Particle to grid (MLS-MPM, APIC, quadratic B-splines), as the CPU backend: F_tr = (I + dt C) F,
// the constitutive update (plasticity, then Kirchhoff stress), and the scatter of mass and
// momentum with the stress folded into the affine term (Hu et al. 2018).

//#include "common.wgsl"
//#include "atomics.wgsl"
//#include "models.wgsl"

fn report_bad(material: u32) {
    atomicAdd(&stats[STAT_BAD], 1u);
    // stats start at zero, so the smallest index is kept as the largest complement
    atomicMax(&stats[STAT_BAD_MATERIAL], ~material);
    atomicMax(&stats[STAT_FIRST_BAD_SUBSTEP], ~params.counts.z);
}

fn finite_mat3(m: mat3x3<f32>) -> bool {
    return is_finite3(m[0]) && is_finite3(m[1]) && is_finite3(m[2]);
}

@compute @workgroup_size(64)
fn p2g(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
       @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    let mat_index = material_id[p];
    if (mat_index & INACTIVE) != 0u {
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
    let mat = materials[mat_index];
    let c = load_mat3(p, 1u);
    let f_tr = (identity3() + c * dt) * load_mat3(p, 0u);
    // kind.z: the host's `ModelKind::has_plastic_state`
    let has_state = mat.kind.z != 0u;
    var state = 0.0;
    if has_state {
        state = plastic[p];
    }
    let up = constitutive_update(mat, f_tr, state);
    if has_state {
        plastic[p] = up.plastic;
    }
    if !finite_mat3(up.tau) || !finite_mat3(up.f) || !(up.j >= J_MIN && up.j <= J_MAX) {
        report_bad(mat_index);
    }
    store_defgrad(p, up.f);
    elastic_energy[p] = up.psi * x.w;
    let vm = vel[p];
    let mass = vm.w;
    let aff = up.tau * (-dt * 4.0 * inv_dx * inv_dx * x.w) + c * mass;
    let mv = vm.xyz * mass;
    let fx = (x.xyz - params.origin.xyz) * inv_dx - vec3<f32>(base);
    let w = bspline(fx);
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            for (var k = 0u; k < 3u; k++) {
                let slot = node_slot(vec3<u32>(base) + vec3<u32>(i, j, k));
                if slot == BLOCK_EMPTY {
                    continue;
                }
                let weight = w[i].x * w[j].y * w[k].z;
                let dpos = (vec3<f32>(f32(i), f32(j), f32(k)) - fx) * dx;
                let mom = (mv + aff * dpos) * weight;
                acc_add(slot, 0u, mom.x);
                acc_add(slot, 1u, mom.y);
                acc_add(slot, 2u, mom.z);
                acc_add(slot, 3u, weight * mass);
            }
        }
    }
}
