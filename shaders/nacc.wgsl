// Non-associated Cam-Clay return mapping in (p, q) space (paper eqs. 6-7, A11-A20), the same
// branches as the CPU's `sim::models::nacc` (which works in f64; this is f32):
// y(p, q) = (1 + 2β) q² + M² (p + β p0)(p - p0). p > 0 is compression.
// Cases: 0 elastic, 1 right tip (p0, 0), 2 left tip (-β p0, 0), 3 interior.

const CASE_ELASTIC: u32 = 0u;
const CASE_TIP_RIGHT: u32 = 1u;
const CASE_TIP_LEFT: u32 = 2u;
const CASE_INTERIOR: u32 = 3u;
const CASE_NONE: u32 = 4u;

const RETURN_PSEUDO_CENTER: u32 = 0u;
const RETURN_CENTER: u32 = 1u;
const RETURN_CLOSEST_POINT: u32 = 2u;

struct Projected {
    p: f32,
    q: f32,
    case_: u32,
}

fn nacc_yield(p: f32, q: f32, p0: f32, beta: f32, m: f32) -> f32 {
    return q * q * (1.0 + 2.0 * beta) + m * m * (p + beta * p0) * (p - p0);
}

/// Elastic and tip cases shared by all maps; CASE_NONE when the trial point is interior.
fn nacc_tips(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32) -> Projected {
    if nacc_yield(p_tr, q_tr, p0, beta, m) <= 0.0 {
        return Projected(p_tr, q_tr, CASE_ELASTIC);
    }
    if p_tr > p0 {
        return Projected(p0, 0.0, CASE_TIP_RIGHT);
    }
    if p_tr < -beta * p0 {
        return Projected(-beta * p0, 0.0, CASE_TIP_LEFT);
    }
    if p0 <= 0.0 {
        // fully damaged: the ellipse is the single point (0, 0)
        return Projected(0.0, 0.0, select(CASE_TIP_LEFT, CASE_TIP_RIGHT, p_tr >= 0.0));
    }
    return Projected(0.0, 0.0, CASE_NONE);
}

/// Intersection of the segment from (a, 0) (inside the ellipse) to the trial point with y = 0.
fn nacc_line_intersection(a: f32, p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32) -> Projected {
    let d = p_tr - a;
    let m2 = m * m;
    let qa = (1.0 + 2.0 * beta) * q_tr * q_tr + m2 * d * d;
    let qb = m2 * d * (2.0 * a + beta * p0 - p0);
    let qc = min(m2 * (a + beta * p0) * (a - p0), 0.0);
    if qa <= 0.0 {
        return Projected(a, 0.0, CASE_INTERIOR);
    }
    let disc = sqrt(max(qb * qb - 4.0 * qa * qc, 0.0));
    var t: f32;
    if qb > 0.0 {
        t = -2.0 * qc / (qb + disc);
    } else {
        t = (disc - qb) / (2.0 * qa);
    }
    t = clamp(t, 0.0, 1.0);
    return Projected(a + t * d, t * q_tr, CASE_INTERIOR);
}

/// Pseudo-centre map (eq. 10 / A20) with exponent k; k < 0 stands for k = ∞ (the centre map).
fn nacc_project_pseudo(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32, k: f32) -> Projected {
    let tip = nacc_tips(p_tr, q_tr, p0, beta, m);
    if tip.case_ != CASE_NONE {
        return tip;
    }
    let pc = 0.5 * (1.0 - beta) * p0;
    let semi = p0 - pc;
    let ratio = min(abs((p_tr - pc) / semi), 1.0);
    var phi: f32;
    if k < 0.0 {
        phi = select(0.0, 1.0, ratio >= 1.0);
    } else if ratio == 0.0 {
        phi = 0.0;
    } else {
        phi = pow(ratio, k);
    }
    let a = pc + phi * (p_tr - pc);
    return nacc_line_intersection(a, p_tr, q_tr, p0, beta, m);
}

fn nacc_closest_at(dl: f32, p_tr: f32, q_tr: f32, p0: f32, beta: f32, m2: f32, s: f32) -> vec2<f32> {
    return vec2<f32>((p_tr - dl * m2 * (beta * p0 - p0)) / (1.0 + 2.0 * dl * m2), q_tr / (1.0 + 2.0 * dl * s));
}

/// Appendix B.2's normal return: (p, q) = trial - Δλ ∇y(p, q), y = 0, Δλ ≥ 0. ∇y is linear in
/// (p, q), so the point is explicit in Δλ; Δλ is bracketed then bisected.
fn nacc_project_closest(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32) -> Projected {
    let tip = nacc_tips(p_tr, q_tr, p0, beta, m);
    if tip.case_ != CASE_NONE {
        return tip;
    }
    let m2 = m * m;
    let s = 1.0 + 2.0 * beta;
    var lo = 0.0;
    var hi = 1.0 / max(m2 + s, 1.0e-30) / max(p0, 1.0e-30);
    for (var grow = 0u; grow < 100u; grow++) {
        let x = nacc_closest_at(hi, p_tr, q_tr, p0, beta, m2, s);
        if nacc_yield(x.x, x.y, p0, beta, m) <= 0.0 {
            break;
        }
        lo = hi;
        hi = hi * 2.0;
    }
    for (var i = 0u; i < 100u; i++) {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        let x = nacc_closest_at(mid, p_tr, q_tr, p0, beta, m2, s);
        if nacc_yield(x.x, x.y, p0, beta, m) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let x = nacc_closest_at(0.5 * (lo + hi), p_tr, q_tr, p0, beta, m2, s);
    return Projected(x.x, x.y, CASE_INTERIOR);
}

fn nacc_project(p_tr: f32, q_tr: f32, p0: f32, beta: f32, m: f32, k: f32, map: u32) -> Projected {
    switch map {
        case RETURN_CENTER: {
            return nacc_project_pseudo(p_tr, q_tr, p0, beta, m, -1.0);
        }
        case RETURN_CLOSEST_POINT: {
            return nacc_project_closest(p_tr, q_tr, p0, beta, m);
        }
        default: {
            return nacc_project_pseudo(p_tr, q_tr, p0, beta, m, k);
        }
    }
}
