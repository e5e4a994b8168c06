// Grid update: momentum to velocity, gravity, then colliders and boundary conditions
// (sticky / slip / separate with Coulomb friction), relative to each collider's velocity.

//#include "common.wgsl"
//#include "atomics.wgsl"
//#include "colliders.wgsl"

/// One workgroup per active block, one thread per node.
@compute @workgroup_size(64)
fn grid_update(@builtin(workgroup_id) wid: vec3<u32>, @builtin(num_workgroups) nwg: vec3<u32>,
               @builtin(local_invocation_index) lid: u32) {
    let block = wid.y * nwg.x + wid.x;
    if block >= min(atomicLoad(&stats[STAT_ACTIVE_BLOCKS]), params.blocks.w) {
        return;
    }
    let slot = block * 64u + lid;
    let mass = acc_read(slot, 3u);
    if mass <= 0.0 {
        grid_v[slot] = vec4<f32>(0.0);
        return;
    }
    let key = block_list[block];
    let bx = key % params.blocks.x;
    let by = (key / params.blocks.x) % params.blocks.y;
    let bz = key / (params.blocks.x * params.blocks.y);
    let local = vec3<u32>(lid & 3u, (lid >> 2u) & 3u, lid >> 4u);
    let node = vec3<u32>(bx, by, bz) * 4u + local;
    let dx = params.origin.w;
    let xi = params.origin.xyz + vec3<f32>(node) * dx;
    let dt = params.gravity_dt.w;
    let inv = 1.0 / mass;
    var v = vec3<f32>(acc_read(slot, 0u), acc_read(slot, 1u), acc_read(slot, 2u)) * inv;
    v = v + dt * params.gravity_dt.xyz;
    for (var c = 0u; c < params.counts.x; c++) {
        let col = params.colliders[c];
        if col.kind.x == COLLIDER_WALLS {
            // the domain's six walls: nodes closer than kind.z cells to a face, inward normal
            let band = f32(col.kind.z) * dx;
            for (var a = 0u; a < 3u; a++) {
                var n = vec3<f32>(0.0);
                if xi[a] < params.origin[a] + band {
                    n[a] = 1.0;
                } else if xi[a] > params.domain_max[a] - band {
                    n[a] = -1.0;
                } else {
                    continue;
                }
                v = apply_boundary(v, n, vec3<f32>(0.0), col.kind.y, col.b.w);
            }
            continue;
        }
        let sd = collider_sdf(col, xi);
        // A node on the surface counts as inside, as on the CPU (`colliders::CONTACT_TOLERANCE`).
        if sd.w <= CONTACT_TOLERANCE * params.origin.w {
            v = apply_boundary(v, sd.xyz, collider_velocity(col, xi), col.kind.y, col.b.w);
        }
    }
    grid_v[slot] = vec4<f32>(v, mass);
}
