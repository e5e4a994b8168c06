// Non-associated Cam-Clay return mapping in (p, q) space (paper eqs. 6-7, A11-A20):
// y(p, q) = (1 + 2β) q² + M² (p + β p0)(p - p0). Cases: 0 elastic, 1 right tip (p0, 0),
// 2 left tip (-β p0, 0), 3 interior (line to the (pseudo-)centre, or closest point).

const CASE_ELASTIC: u32 = 0u;
const CASE_TIP_RIGHT: u32 = 1u;
const CASE_TIP_LEFT: u32 = 2u;
const CASE_INTERIOR: u32 = 3u;

struct Projected {
    p: f32,
    q: f32,
    case_: u32,
}

fn nacc_yield(p: f32, q: f32, p0: f32, beta: f32, m: f32) -> f32 {
    return (1.0 + 2.0 * beta) * q * q + m * m * (p + beta * p0) * (p - p0);
}

/// Intersection of the segment from (pc, 0) to the trial point with the yield ellipse.
fn nacc_line_to_surface(p_tr: f32, q_tr: f32, pc: f32, p0: f32, beta: f32, m: f32) -> vec2<f32> {
    let d = p_tr - pc;
    let m2 = m * m;
    let qa = (1.0 + 2.0 * beta) * q_tr * q_tr + m2 * d * d;
    let qb = m2 * d * (2.0 * pc + beta * p0 - p0);
    let qc = m2 * (pc + beta * p0) * (pc - p0);
    if qa <= 0.0 {
        return vec2<f32>(pc, 0.0);
    }
    let disc = max(qb * qb - 4.0 * qa * qc, 0.0);
    // Numerically stable root of the positive branch (qc <= 0 when pc is inside the ellipse).
    var t: f32;
    if qb >= 0.0 {
        t = (-2.0 * qc) / (qb + sqrt(disc));
    } else {
        t = (-qb + sqrt(disc)) / (2.0 * qa);
    }
    t = clamp(t, 0.0, 1.0);
    return vec2<f32>(pc + t * d, t * q_tr);
}

/// Closest-point (normal) return, Appendix B.2: (p, q) = trial - dλ ∇y(p, q), y = 0.
/// For this quadratic y, p and q are explicit in dλ; dλ is found by bracketed bisection.
fn nacc_closest_point(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32) -> vec2<f32> {
    let m2 = m * m;
    let b1 = 1.0 + 2.0 * beta;
    var lo = 0.0;
    var hi = 1.0 / max(m2 * max(p0, 1.0e-30), 1.0e-30);
    for (var i = 0u; i < 64u; i++) {
        let pp = (p_tr + hi * m2 * (p0 - beta * p0)) / (1.0 + 2.0 * hi * m2);
        let qq = q_tr / (1.0 + 2.0 * hi * b1);
        if nacc_yield(pp, qq, p0, beta, m) <= 0.0 {
            break;
        }
        hi = hi * 2.0;
    }
    for (var i = 0u; i < 48u; i++) {
        let mid = 0.5 * (lo + hi);
        let pp = (p_tr + mid * m2 * (p0 - beta * p0)) / (1.0 + 2.0 * mid * m2);
        let qq = q_tr / (1.0 + 2.0 * mid * b1);
        if nacc_yield(pp, qq, p0, beta, m) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let pp = (p_tr + hi * m2 * (p0 - beta * p0)) / (1.0 + 2.0 * hi * m2);
    let qq = q_tr / (1.0 + 2.0 * hi * b1);
    return vec2<f32>(pp, qq);
}

/// k < 0 means k = ∞ (the original CD-MPM centre map).
fn nacc_project(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32, k: f32, map: u32) -> Projected {
    if nacc_yield(p_tr, q_tr, p0, beta, m) <= 0.0 {
        return Projected(p_tr, q_tr, CASE_ELASTIC);
    }
    if p_tr > p0 {
        return Projected(p0, 0.0, CASE_TIP_RIGHT);
    }
    if p_tr < -beta * p0 {
        return Projected(-beta * p0, 0.0, CASE_TIP_LEFT);
    }
    var r: vec2<f32>;
    if map == MAP_CLOSEST_POINT {
        r = nacc_closest_point(p_tr, q_tr, p0, beta, m);
    } else {
        let pc = 0.5 * (1.0 - beta) * p0;
        var pc_dyn = pc;
        if map == MAP_PSEUDO_CENTER && k >= 0.0 {
            let lp = p0 - pc;
            let ratio = min(abs((p_tr - pc) / lp), 1.0);
            var phi = 1.0;
            if k > 0.0 {
                phi = select(pow(ratio, k), 0.0, ratio == 0.0);
            }
            pc_dyn = pc + phi * (p_tr - pc);
        }
        r = nacc_line_to_surface(p_tr, q_tr, pc_dyn, p0, beta, m);
    }
    return Projected(r.x, r.y, CASE_INTERIOR);
}
