// Grid to particle: gather velocity and the APIC affine matrix, move the particle, update F and
// apply the material's plastic projection.

//#include "common.wgsl"
//#include "svd3.wgsl"
//#include "nacc.wgsl"
//#include "models.wgsl"

fn f32_order_bits(x: f32) -> u32 {
    // non-negative floats order like their bit patterns
    return bitcast<u32>(max(x, 0.0));
}

@compute @workgroup_size(64)
fn g2p(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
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
    let fx = (x.xyz - params.origin.xyz) * inv_dx - vec3<f32>(base);
    let w = bspline(fx);
    var v = vec3<f32>(0.0);
    var c = mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0));
    for (var i = 0u; i < 3u; i++) {
        for (var j = 0u; j < 3u; j++) {
            for (var k = 0u; k < 3u; k++) {
                let slot = node_slot(vec3<u32>(base) + vec3<u32>(i, j, k));
                if slot == BLOCK_EMPTY {
                    continue;
                }
                let offset = vec3<f32>(f32(i), f32(j), f32(k));
                let dpos = (offset - fx) * dx;
                let weight = w[i].x * w[j].y * w[k].z;
                let gv = grid_v[slot].xyz;
                v = v + weight * gv;
                // C += 4/dx² w v dposᵀ (outer product: column c = v * dpos[c])
                let s = 4.0 * inv_dx * inv_dx * weight;
                c = c + mat3x3<f32>(gv * (s * dpos.x), gv * (s * dpos.y), gv * (s * dpos.z));
            }
        }
    }
    let mat_index = material_id[p];
    let mat = materials[mat_index];
    let new_x = x.xyz + dt * v;
    let f_tr = (identity3() + dt * c) * load_mat3(p, 0u);
    let model = mat.kind.x;
    let has_state = model == MODEL_NACC || model == MODEL_DRUCKER_PRAGER;
    var state = 0.0;
    if has_state {
        state = plastic[p];
    }
    let pl = plasticity(f_tr, state, mat);
    if has_state {
        plastic[p] = pl.state;
    }
    pos[p] = vec4<f32>(new_x, x.w);
    vel[p] = vec4<f32>(v, vel[p].w);
    store_affine(p, c);
    store_defgrad(p, pl.f);
    let j = determinant(pl.f);
    if !is_finite3(new_x) || !is_finite3(v) || !(abs(j) <= 3.0e38) {
        atomicAdd(&stats[STAT_NONFINITE], 1u);
    }
    atomicMax(&stats[STAT_MAX_SPEED], f32_order_bits(length(v)));
    atomicMin(&stats[STAT_MIN_J], f32_order_bits(j));
    atomicMax(&stats[STAT_MAX_J], f32_order_bits(j));
}
