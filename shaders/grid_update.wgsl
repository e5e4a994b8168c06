// Grid update: momentum to velocity, gravity, then colliders and boundary conditions
// (sticky / slip / separate with Coulomb friction), relative to each collider's velocity.

//#include "common.wgsl"
//#include "atomics.wgsl"

/// Like Rust's f64::signum: +1 for +0.
fn signum(x: f32) -> f32 {
    return select(1.0, -1.0, x < 0.0);
}

fn signum3(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(signum(v.x), signum(v.y), signum(v.z));
}

/// Signed distance to a collider (negative inside) and its outward normal.
fn collider_sdf(col: Collider, x: vec3<f32>) -> vec4<f32> {
    switch col.kind.x {
        case COLLIDER_GROUND: {
            return vec4<f32>(0.0, 0.0, 1.0, x.z - col.a.w);
        }
        case COLLIDER_SPHERE: {
            let d = x - col.a.xyz;
            let len = length(d);
            let n = select(vec3<f32>(0.0, 0.0, 1.0), d / len, len > 0.0);
            return vec4<f32>(n, len - col.a.w);
        }
        case COLLIDER_BOX: {
            let d = x - col.a.xyz;
            let q = abs(d) - col.b.xyz;
            let outside = length(max(q, vec3<f32>(0.0)));
            let inside = min(max(q.x, max(q.y, q.z)), 0.0);
            var n: vec3<f32>;
            if outside > 0.0 {
                n = normalize(max(q, vec3<f32>(0.0)) * signum3(d));
            } else if q.x >= q.y && q.x >= q.z {
                n = vec3<f32>(signum(d.x), 0.0, 0.0);
            } else if q.y >= q.z {
                n = vec3<f32>(0.0, signum(d.y), 0.0);
            } else {
                n = vec3<f32>(0.0, 0.0, signum(d.z));
            }
            return vec4<f32>(n, outside + inside);
        }
        default: {
            return vec4<f32>(0.0, 0.0, 1.0, 1.0e30);
        }
    }
}

fn apply_boundary(v: vec3<f32>, n: vec3<f32>, v_body: vec3<f32>, mode: u32, friction: f32) -> vec3<f32> {
    if mode == MODE_STICKY {
        return v_body;
    }
    let rel = v - v_body;
    let vn = dot(rel, n);
    if mode == MODE_SEPARATE && vn >= 0.0 {
        return v;
    }
    let vt = rel - vn * n;
    let vt_len = length(vt);
    var out = vt;
    if friction > 0.0 && vt_len > 0.0 {
        out = vt * max(0.0, 1.0 - friction * abs(vn) / vt_len);
    }
    return out + v_body;
}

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
        if sd.w <= 0.0 {
            v = apply_boundary(v, sd.xyz, col.vel.xyz, col.kind.y, col.b.w);
        }
    }
    grid_v[slot] = vec4<f32>(v, mass);
}
