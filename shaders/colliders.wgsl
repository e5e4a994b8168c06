// Colliders' signed distance and velocity rule, shared by the grid update (nodes) and G2P's
// particle contact (as `sim::colliders`).

//#include "common.wgsl"

/// Like Rust's f64::signum: +1 for +0.
fn signum(x: f32) -> f32 {
    return select(1.0, -1.0, x < 0.0);
}

fn signum3(v: vec3<f32>) -> vec3<f32> {
    return vec3<f32>(signum(v.x), signum(v.y), signum(v.z));
}

/// `v` rotated by the unit quaternion `q` = (w, x, y, z).
fn quat_rotate(q: vec4<f32>, v: vec3<f32>) -> vec3<f32> {
    let u = q.yzw;
    let t = 2.0 * cross(u, v);
    return v + q.x * t + cross(u, t);
}

fn quat_conj(q: vec4<f32>) -> vec4<f32> {
    return vec4<f32>(q.x, -q.yzw);
}

/// The collider's velocity at `x`: v + ω × (x − centre), plus a deforming mesh's surface
/// velocity there.
fn collider_velocity(col: Collider, x: vec3<f32>) -> vec3<f32> {
    return col.vel.xyz + cross(col.omega.xyz, x - col.a.xyz) + mesh_surface_velocity(col, x);
}

/// Node `n`'s slot within its mesh field (`brick × 64 + node in brick`), or -1 outside the band
/// (as `SparseSdf::slot`).
fn mesh_slot(col: Collider, n: vec3<i32>) -> i32 {
    let nb = vec3<i32>(col.dims.xyz) * 4;
    if any(n < vec3<i32>(0)) || any(n >= nb) {
        return -1;
    }
    let un = vec3<u32>(n);
    let b = un / 4u;
    let l = un % 4u;
    let e = mesh_table[col.kind.z + b.x + col.dims.x * (b.y + col.dims.y * b.z)];
    if e == NO_BRICK {
        return -1;
    }
    return i32(e * 64u + l.x + 4u * (l.y + 4u * l.z));
}

/// A mesh field's value at lattice node `n`, "far" outside its band.
fn mesh_node(col: Collider, n: vec3<i32>) -> f32 {
    let s = mesh_slot(col, n);
    if s < 0 {
        return col.field.w;
    }
    return mesh_phi[col.kind.w * 64u + u32(s)];
}

/// A deforming mesh's surface velocity at world `x` (as `SparseSdf::sample`): trilinear over
/// the lattice corners in the band, turned with the mesh; zero for every other collider. The
/// velocities follow the field's values in `mesh_phi`, 3 per node, from `dims.w`.
fn mesh_surface_velocity(col: Collider, x: vec3<f32>) -> vec3<f32> {
    if col.kind.x != COLLIDER_MESH || col.dims.w == 0u {
        return vec3<f32>(0.0);
    }
    let rest = col.pivot.xyz + quat_rotate(quat_conj(col.rot), x - col.a.xyz);
    let u = (rest - col.field.xyz) / col.omega.w;
    let i0 = floor(u);
    let f = u - i0;
    let base = vec3<i32>(i0);
    var v = vec3<f32>(0.0);
    for (var c = 0u; c < 8u; c++) {
        let o = vec3<u32>(c & 1u, (c >> 1u) & 1u, (c >> 2u) & 1u);
        let s = mesh_slot(col, base + vec3<i32>(o));
        if s < 0 {
            continue;
        }
        let w = select(vec3<f32>(1.0) - f, f, o == vec3<u32>(1u));
        let at = col.dims.w + 3u * u32(s);
        v += w.x * w.y * w.z * vec3<f32>(mesh_phi[at], mesh_phi[at + 1u], mesh_phi[at + 2u]);
    }
    return quat_rotate(col.rot, v);
}

/// A mesh collider's trilinear field and unit gradient at world `x` (as `SparseSdf::sample`):
/// `x` taken back to the rest placement, the normal turned with the mesh.
fn mesh_sdf(col: Collider, x: vec3<f32>) -> vec4<f32> {
    let rest = col.pivot.xyz + quat_rotate(quat_conj(col.rot), x - col.a.xyz);
    let h = col.omega.w;
    let u = (rest - col.field.xyz) / h;
    let i0 = floor(u);
    let f = u - i0;
    let base = vec3<i32>(i0);
    var phi = 0.0;
    var g = vec3<f32>(0.0);
    var near = false;
    for (var c = 0u; c < 8u; c++) {
        let o = vec3<u32>(c & 1u, (c >> 1u) & 1u, (c >> 2u) & 1u);
        let val = mesh_node(col, base + vec3<i32>(o));
        near = near || val < col.field.w;
        let w = select(vec3<f32>(1.0) - f, f, o == vec3<u32>(1u));
        let s = select(vec3<f32>(-1.0), vec3<f32>(1.0), o == vec3<u32>(1u));
        phi += w.x * w.y * w.z * val;
        g += s * val * vec3<f32>(w.y * w.z, w.z * w.x, w.x * w.y) / h;
    }
    let len = length(g);
    if !near || len <= 0.0 {
        return vec4<f32>(0.0, 0.0, 1.0, 1.0e30);
    }
    return vec4<f32>(quat_rotate(col.rot, g / len), phi);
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
        case COLLIDER_MESH: {
            return mesh_sdf(col, x);
        }
        case COLLIDER_BOX: {
            // in the box's own axes, the normal turned back to the world
            let d = quat_rotate(quat_conj(col.rot), x - col.a.xyz);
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
            return vec4<f32>(quat_rotate(col.rot, n), outside + inside);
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
