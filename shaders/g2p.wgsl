// Grid to particle, as the CPU backend: gather velocity and the APIC affine matrix, advect, and
// freeze particles that leave the domain (one cell inside each face). Then particle contact.

//#include "common.wgsl"
//#include "colliders.wgsl"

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
                let weight = w[i].x * w[j].y * w[k].z;
                let dpos = (vec3<f32>(f32(i), f32(j), f32(k)) - fx) * dx;
                let gv = grid_v[slot].xyz * weight;
                v = v + gv;
                // C += (w v) dposᵀ: column c is (w v) * dpos[c]
                c = c + mat3x3<f32>(gv * dpos.x, gv * dpos.y, gv * dpos.z);
            }
        }
    }
    c = c * (4.0 * inv_dx * inv_dx);
    let new_x = x.xyz + dt * v;
    let lo = params.origin.xyz + vec3<f32>(dx);
    let hi = params.domain_max.xyz - vec3<f32>(dx);
    let speed = length(v);
    if !is_finite3(v) {
        atomicAdd(&stats[STAT_NONFINITE], 1u);
    }
    atomicMax(&stats[STAT_MAX_SPEED], f32_order_bits(speed));
    if all(new_x >= lo) && all(new_x <= hi) {
        pos[p] = vec4<f32>(new_x, x.w);
        vel[p] = vec4<f32>(v, vel[p].w);
        store_affine(p, c);
    } else {
        // left the domain: frozen where it landed, no longer transferred
        pos[p] = vec4<f32>(new_x, x.w);
        vel[p] = vec4<f32>(vec3<f32>(0.0), vel[p].w);
        store_affine(p, mat3x3<f32>(vec3<f32>(0.0), vec3<f32>(0.0), vec3<f32>(0.0)));
        material_id[p] = mat_index | INACTIVE;
    }
}

/// Particle contact after G2P and the rigid projection, as `sim::cpu::contact`: a particle that
/// ended inside a ground, box, sphere or mesh collider goes back to its nearest surface along the SDF
/// normal and gets the grid's velocity rule. The walls stay grid-only.
@compute @workgroup_size(64)
fn contact(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
           @builtin(local_invocation_index) lid: u32) {
    let p = thread_index(wid, nwg, lid);
    if p >= params.nodes.w {
        return;
    }
    if (material_id[p] & INACTIVE) != 0u {
        return;
    }
    var x = pos[p].xyz;
    var v = vel[p].xyz;
    var hit = false;
    for (var c = 0u; c < params.counts.x; c++) {
        let col = params.colliders[c];
        if col.kind.x == COLLIDER_WALLS {
            continue;
        }
        let sd = collider_sdf(col, x);
        if sd.w < 0.0 {
            v = apply_boundary(v, sd.xyz, collider_velocity(col, x), col.kind.y, col.b.w);
            x = x - sd.w * sd.xyz;
            hit = true;
        }
    }
    if hit {
        pos[p] = vec4<f32>(x, pos[p].w);
        vel[p] = vec4<f32>(v, vel[p].w);
    }
}
