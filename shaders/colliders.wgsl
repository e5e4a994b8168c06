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
