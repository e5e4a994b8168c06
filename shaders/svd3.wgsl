// 3×3 singular value decomposition by one-sided (Hestenes) Jacobi: rotate column pairs of F
// until they are orthogonal. F = U diag(sigma) Vᵀ with U, V proper rotations, sigma sorted
// descending, and the smallest singular value negative when det F < 0 (rotation-variant SVD,
// as MPM's constitutive models expect). Working on F rather than FᵀF keeps small singular values
// accurate in f32.

struct Svd {
    u: mat3x3<f32>,
    sigma: vec3<f32>,
    v: mat3x3<f32>,
}

fn jacobi_rotate(a: ptr<function, array<vec3<f32>, 3>>, v: ptr<function, array<vec3<f32>, 3>>, p: u32, q: u32) {
    let ap = (*a)[p];
    let aq = (*a)[q];
    let alpha = dot(ap, ap);
    let beta = dot(aq, aq);
    let gamma = dot(ap, aq);
    if abs(gamma) <= 1.0e-12 * sqrt(alpha * beta) || gamma == 0.0 {
        return;
    }
    let zeta = (beta - alpha) / (2.0 * gamma);
    let t = sign(zeta + select(0.0, 1.0e-30, zeta == 0.0)) / (abs(zeta) + sqrt(1.0 + zeta * zeta));
    let c = inverseSqrt(1.0 + t * t);
    let s = c * t;
    (*a)[p] = c * ap - s * aq;
    (*a)[q] = s * ap + c * aq;
    let vp = (*v)[p];
    let vq = (*v)[q];
    (*v)[p] = c * vp - s * vq;
    (*v)[q] = s * vp + c * vq;
}

fn svd3(f: mat3x3<f32>) -> Svd {
    var a = array<vec3<f32>, 3>(f[0], f[1], f[2]);
    var v = array<vec3<f32>, 3>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
    for (var sweep = 0u; sweep < 6u; sweep++) {
        jacobi_rotate(&a, &v, 0u, 1u);
        jacobi_rotate(&a, &v, 0u, 2u);
        jacobi_rotate(&a, &v, 1u, 2u);
    }
    var s = vec3<f32>(length(a[0]), length(a[1]), length(a[2]));
    // sort descending (columns of a and v move together)
    for (var pass_ = 0u; pass_ < 2u; pass_++) {
        for (var i = 0u; i < 2u; i++) {
            if s[i] < s[i + 1u] {
                let ts = s[i]; s[i] = s[i + 1u]; s[i + 1u] = ts;
                let ta = a[i]; a[i] = a[i + 1u]; a[i + 1u] = ta;
                let tv = v[i]; v[i] = v[i + 1u]; v[i + 1u] = tv;
            }
        }
    }
    // V must be a proper rotation: swaps flip its handedness
    if dot(cross(v[0], v[1]), v[2]) < 0.0 {
        v[2] = -v[2];
        a[2] = -a[2];
    }
    var u0 = select(vec3<f32>(1.0, 0.0, 0.0), a[0] / s[0], s[0] > 1.0e-20);
    var u1: vec3<f32>;
    if s[1] > 1.0e-20 {
        u1 = a[1] / s[1];
    } else {
        // any unit vector orthogonal to u0
        let helper = select(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), abs(u0.x) > 0.9);
        u1 = normalize(cross(u0, helper));
    }
    var u2 = cross(u0, u1);
    // a[2] = s2 * (signed) u2; the sign of its projection on u0×u1 is the sign of det F
    let sign2 = select(1.0, -1.0, dot(a[2], u2) < 0.0);
    return Svd(mat3x3<f32>(u0, u1, u2), vec3<f32>(s[0], s[1], sign2 * s[2]), mat3x3<f32>(v[0], v[1], v[2]));
}

fn diag3(d: vec3<f32>) -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(d.x, 0.0, 0.0), vec3<f32>(0.0, d.y, 0.0), vec3<f32>(0.0, 0.0, d.z));
}

/// U diag(d) Vᵀ
fn compose(svd: Svd, d: vec3<f32>) -> mat3x3<f32> {
    return svd.u * diag3(d) * transpose(svd.v);
}

/// Rotation of the polar decomposition F = R S.
fn polar_rotation(f: mat3x3<f32>) -> mat3x3<f32> {
    let svd = svd3(f);
    return svd.u * transpose(svd.v);
}

/// Unit quaternion (w, x, y, z) of a rotation matrix (Shepperd's method).
fn quat_from_rotation(r: mat3x3<f32>) -> vec4<f32> {
    // r[c][r]: column c, row r
    let m00 = r[0][0]; let m11 = r[1][1]; let m22 = r[2][2];
    let m01 = r[1][0]; let m10 = r[0][1];
    let m02 = r[2][0]; let m20 = r[0][2];
    let m12 = r[2][1]; let m21 = r[1][2];
    let tr = m00 + m11 + m22;
    var q: vec4<f32>;
    if tr > 0.0 {
        let s = sqrt(tr + 1.0) * 2.0;
        q = vec4<f32>(0.25 * s, (m21 - m12) / s, (m02 - m20) / s, (m10 - m01) / s);
    } else if m00 > m11 && m00 > m22 {
        let s = sqrt(1.0 + m00 - m11 - m22) * 2.0;
        q = vec4<f32>((m21 - m12) / s, 0.25 * s, (m01 + m10) / s, (m02 + m20) / s);
    } else if m11 > m22 {
        let s = sqrt(1.0 + m11 - m00 - m22) * 2.0;
        q = vec4<f32>((m02 - m20) / s, (m01 + m10) / s, 0.25 * s, (m12 + m21) / s);
    } else {
        let s = sqrt(1.0 + m22 - m00 - m11) * 2.0;
        q = vec4<f32>((m10 - m01) / s, (m02 + m20) / s, (m12 + m21) / s, 0.25 * s);
    }
    if q.x < 0.0 {
        q = -q;
    }
    return normalize(q);
}
