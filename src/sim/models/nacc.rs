//! NACC (CD-MPM) yield surface and return maps, as pure functions of (p, q).
//!
//! Sign convention of the paper (eq. 6, A14): p > 0 is compression, the yield ellipse spans
//! p ∈ [−β p0, p0] on the p axis with centre p_c = (1 − β) p0 / 2 (eq. A12).
//! Everything is computed in f64 so the projected point satisfies y = 0 to ~1e-12 relative.

/// Which branch of the return map applied (eq. A15).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Case {
    Elastic,
    /// Compression beyond p0: projected to (p0, 0) (case 1).
    TipRight,
    /// Tension beyond −β p0: projected to (−β p0, 0) (case 2).
    TipLeft,
    /// −β p0 ≤ p_tr ≤ p0: projected onto the ellipse (case 3).
    Interior,
}

impl Case {
    pub fn as_str(self) -> &'static str {
        match self {
            Case::Elastic => "elastic",
            Case::TipRight => "tip_right",
            Case::TipLeft => "tip_left",
            Case::Interior => "interior",
        }
    }
}

/// Yield function y(p, q) (eq. 6 / A11).
pub fn yield_fn(p: f64, q: f64, p0: f64, beta: f64, m: f64) -> f64 {
    q * q * (1.0 + 2.0 * beta) + m * m * (p + beta * p0) * (p - p0)
}

/// A natural scale of y for relative checks: M² times the squared semi-axis on p.
pub fn yield_scale(p0: f64, beta: f64, m: f64) -> f64 {
    let semi = 0.5 * (1.0 + beta) * p0;
    (m * m * semi * semi).max(f64::MIN_POSITIVE)
}

/// Size of the yield surface, p0 = κ sinh(ξ max(−α, 0)) (eq. 7).
pub fn p0_from_alpha(bulk: f64, xi: f64, alpha: f64) -> f64 {
    bulk * (xi * (-alpha).max(0.0)).sinh()
}

/// Elastic volume ratio at pressure p (eq. A14), J_E(p) = √(1 − 2p/κ), clamped above zero so a
/// huge p0 (strong hardening) cannot produce NaN.
pub fn j_from_p(p: f64, bulk: f64) -> f64 {
    (1.0 - 2.0 * p / bulk).max(1e-12).sqrt()
}

/// Pressure of an elastic volume ratio, the inverse of [`j_from_p`]: p = κ (1 − J²) / 2.
pub fn p_from_j(j: f64, bulk: f64) -> f64 {
    0.5 * bulk * (1.0 - j * j)
}

/// Hardening update (eq. A16): α ← α + ln(J_tr / J_new). Compression past p0 lowers α (p0 grows),
/// tension past −βp0 raises it (softening toward fracture). A crack band scales the softening
/// increments only ([`softening_increment`]); at scale 1 this is eq. A16 bit for bit.
pub fn harden(alpha: f64, j_trial: f64, j_new: f64, softening_scale: f64) -> f64 {
    alpha + softening_increment((j_trial / j_new).ln(), softening_scale)
}

/// An α increment with the crack band's factor on softening (positive) increments; hardening
/// (negative) increments are the paper's, so compaction behaves the same at every dx.
#[inline(always)]
pub fn softening_increment(d_alpha: f64, softening_scale: f64) -> f64 {
    if d_alpha > 0.0 {
        d_alpha * softening_scale
    } else {
        d_alpha
    }
}

/// Tip cases shared by all maps; `None` when the trial point is elastic or interior.
fn tips(p_tr: f64, q_tr: f64, p0: f64, beta: f64, m: f64) -> Option<(f64, f64, Case)> {
    if yield_fn(p_tr, q_tr, p0, beta, m) <= 0.0 {
        return Some((p_tr, q_tr, Case::Elastic));
    }
    if p_tr > p0 {
        return Some((p0, 0.0, Case::TipRight));
    }
    if p_tr < -beta * p0 {
        return Some((-beta * p0, 0.0, Case::TipLeft));
    }
    if p0 <= 0.0 {
        // Fully damaged: the ellipse is the single point (0, 0).
        return Some((0.0, 0.0, if p_tr >= 0.0 { Case::TipRight } else { Case::TipLeft }));
    }
    None
}

/// The pseudo-centre return map (eq. 10 / A20) with exponent `k`; `k = ∞` is the original
/// centre map of CD-MPM. Returns the projected (p, q) and the case.
pub fn project(p_tr: f64, q_tr: f64, p0: f64, beta: f64, m: f64, k: f64) -> (f64, f64, Case) {
    if let Some(r) = tips(p_tr, q_tr, p0, beta, m) {
        return r;
    }
    let pc = 0.5 * (1.0 - beta) * p0;
    let semi = p0 - pc;
    let ratio = ((p_tr - pc) / semi).abs().min(1.0);
    let phi = if k.is_infinite() {
        if ratio >= 1.0 {
            1.0
        } else {
            0.0
        }
    } else {
        ratio.powf(k)
    };
    let a = pc + phi * (p_tr - pc);
    line_intersection(a, p_tr, q_tr, p0, beta, m)
}

/// Intersection of the segment from (a, 0) (inside the ellipse) to the trial point with y = 0.
fn line_intersection(a: f64, p_tr: f64, q_tr: f64, p0: f64, beta: f64, m: f64) -> (f64, f64, Case) {
    let d = p_tr - a;
    let m2 = m * m;
    // y(a + t d, t q) = A t² + B t + C, C ≤ 0 because (a, 0) is inside.
    let qa = (1.0 + 2.0 * beta) * q_tr * q_tr + m2 * d * d;
    let qb = m2 * d * (2.0 * a + beta * p0 - p0);
    let qc = (m2 * (a + beta * p0) * (a - p0)).min(0.0);
    if qa <= 0.0 {
        return (a, 0.0, Case::Interior);
    }
    let disc = (qb * qb - 4.0 * qa * qc).max(0.0).sqrt();
    // Stable form of the positive root.
    let t = if qb > 0.0 { -2.0 * qc / (qb + disc) } else { (disc - qb) / (2.0 * qa) };
    let t = t.clamp(0.0, 1.0);
    (a + t * d, t * q_tr, Case::Interior)
}

/// Appendix B.2's normal (closest-point) return for the interior branch:
/// (p, q) = (p_tr, q_tr) − Δλ ∇y(p, q), y(p, q) = 0, Δλ ≥ 0; tips as in the other maps.
pub fn project_closest_point(p_tr: f64, q_tr: f64, p0: f64, beta: f64, m: f64) -> (f64, f64, Case) {
    if let Some(r) = tips(p_tr, q_tr, p0, beta, m) {
        return r;
    }
    let m2 = m * m;
    let s = 1.0 + 2.0 * beta;
    // ∇y = (M² (2p + βp0 − p0), 2 s q) is linear in (p, q), so for a given Δλ the point is explicit.
    let at = |dl: f64| {
        let p = (p_tr - dl * m2 * (beta * p0 - p0)) / (1.0 + 2.0 * dl * m2);
        let q = q_tr / (1.0 + 2.0 * dl * s);
        (p, q)
    };
    let g = |dl: f64| {
        let (p, q) = at(dl);
        yield_fn(p, q, p0, beta, m)
    };
    // g(0) > 0 and g → y(p_c, 0) < 0 as Δλ → ∞: bracket, then bisect (robust, f64 exact enough).
    let mut lo = 0.0;
    let mut hi = 1.0 / (m2 + s).max(1e-300) / p0.max(1e-300);
    let mut grow = 0;
    while g(hi) > 0.0 && grow < 200 {
        lo = hi;
        hi *= 2.0;
        grow += 1;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if g(mid) > 0.0 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    let (p, q) = at(0.5 * (lo + hi));
    (p, q, Case::Interior)
}

/// Dispatches on the material's return-map kind.
pub fn project_with(
    map: crate::sim::params::ReturnMap,
    p_tr: f64,
    q_tr: f64,
    p0: f64,
    beta: f64,
    m: f64,
    k: f64,
) -> (f64, f64, Case) {
    match map {
        crate::sim::params::ReturnMap::PseudoCenter => project(p_tr, q_tr, p0, beta, m, k),
        crate::sim::params::ReturnMap::Center => project(p_tr, q_tr, p0, beta, m, f64::INFINITY),
        crate::sim::params::ReturnMap::ClosestPoint => project_closest_point(p_tr, q_tr, p0, beta, m),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const P0: f64 = 1000.0;
    const BETA: f64 = 0.6;
    const M: f64 = 2.36;

    fn rel_y(p: f64, q: f64) -> f64 {
        yield_fn(p, q, P0, BETA, M).abs() / yield_scale(P0, BETA, M)
    }

    #[test]
    fn projected_points_lie_on_the_surface() {
        for k in [1.0, 2.0, 4.0, f64::INFINITY] {
            for i in 0..40 {
                let p_tr = -BETA * P0 + (1.0 + BETA) * P0 * (i as f64 + 0.5) / 40.0;
                for q_tr in [10.0, 500.0, 1e4, 1e7] {
                    let (p, q, case) = project(p_tr, q_tr, P0, BETA, M, k);
                    if case == Case::Interior {
                        assert!(rel_y(p, q) < 1e-6, "k={k} p_tr={p_tr} q_tr={q_tr}: y={}", rel_y(p, q));
                    }
                    let (p, q, case) = project_closest_point(p_tr, q_tr, P0, BETA, M);
                    if case == Case::Interior {
                        assert!(rel_y(p, q) < 1e-6, "closest p_tr={p_tr} q_tr={q_tr}: y={}", rel_y(p, q));
                    }
                }
            }
        }
    }

    #[test]
    fn finite_k_is_continuous_at_both_tips_and_centre_map_jumps() {
        let q = 1e6;
        for eps in [1e-3, 1e-5, 1e-7] {
            let (pl, ql, _) = project(P0 * (1.0 - eps), q, P0, BETA, M, 2.0);
            let (pr, qr, case) = project(P0 * (1.0 + eps), q, P0, BETA, M, 2.0);
            assert_eq!(case, Case::TipRight);
            let jump = ((pl - pr).powi(2) + (ql - qr).powi(2)).sqrt() / P0;
            // q on the ellipse near the tip scales like √eps.
            assert!(jump < 4.0 * eps.sqrt(), "right tip jump {jump} at eps {eps}");
            let left = -BETA * P0;
            let (pl, ql, case) = project(left * (1.0 + eps), q, P0, BETA, M, 2.0);
            assert_eq!(case, Case::TipLeft);
            let (pr, qr, _) = project(left * (1.0 - eps), q, P0, BETA, M, 2.0);
            let jump = ((pl - pr).powi(2) + (ql - qr).powi(2)).sqrt() / P0;
            assert!(jump < 4.0 * eps.sqrt(), "left tip jump {jump} at eps {eps}");
        }
        // The original map jumps to the apex (eq. 8): q ≈ M(β+1)/(2√(1+2β)) p0.
        let (pc, qc, _) = project(P0 * (1.0 - 1e-7), 1e9, P0, BETA, M, f64::INFINITY);
        let apex = M * (BETA + 1.0) / (2.0 * (1.0 + 2.0 * BETA).sqrt()) * P0;
        assert!((pc - 0.5 * (1.0 - BETA) * P0).abs() / P0 < 1e-3);
        assert!((qc - apex).abs() / apex < 1e-3, "apex {qc} vs {apex}");
    }

    #[test]
    fn large_k_recovers_the_centre_map() {
        let (p_tr, q_tr) = (0.7 * P0, 3000.0);
        let (pi, qi, _) = project(p_tr, q_tr, P0, BETA, M, f64::INFINITY);
        let mut last = f64::INFINITY;
        for k in [2.0, 8.0, 32.0, 128.0] {
            let (p, q, _) = project(p_tr, q_tr, P0, BETA, M, k);
            let d = ((p - pi).powi(2) + (q - qi).powi(2)).sqrt();
            assert!(d < last, "distance must fall with k: {d} ≥ {last}");
            last = d;
        }
        assert!(last / P0 < 1e-6, "k = 128 still {last} from the centre map");
    }

    #[test]
    fn hardening_sign() {
        let bulk = 1e5;
        // Compression past p0: J_new > J_tr, α falls and p0 grows.
        let p0 = p0_from_alpha(bulk, 2.0, -0.04);
        let j_tr = j_from_p(2.0 * p0, bulk);
        let (p, _, case) = project(2.0 * p0, 0.0, p0, BETA, M, 2.0);
        assert_eq!(case, Case::TipRight);
        let a = harden(-0.04, j_tr, j_from_p(p, bulk), 1.0);
        assert!(a < -0.04 && p0_from_alpha(bulk, 2.0, a) > p0);
        // Tension past −βp0: α rises and the surface shrinks.
        let j_tr = j_from_p(-2.0 * BETA * p0, bulk);
        let (p, _, case) = project(-2.0 * BETA * p0, 0.0, p0, BETA, M, 2.0);
        assert_eq!(case, Case::TipLeft);
        let a = harden(-0.04, j_tr, j_from_p(p, bulk), 1.0);
        assert!(a > -0.04 && p0_from_alpha(bulk, 2.0, a) < p0);
        // p ↔ J round trip.
        assert!((p_from_j(j_from_p(123.0, bulk), bulk) - 123.0).abs() < 1e-9);
    }

    #[test]
    fn a_crack_band_scales_softening_only() {
        let bulk = 1000.0;
        // Tension past −βp0 softens: the increment scales by the band's factor.
        let (p, _, _) = project(-200.0, 10.0, p0_from_alpha(bulk, 2.0, -0.04), 0.6, 2.36, 2.0);
        let j_tr = j_from_p(-200.0, bulk);
        let paper = harden(-0.04, j_tr, j_from_p(p, bulk), 1.0);
        let band = harden(-0.04, j_tr, j_from_p(p, bulk), 5.0);
        assert!(paper > -0.04);
        assert!(((band + 0.04) - 5.0 * (paper + 0.04)).abs() < 1e-12, "{band} vs 5 × {paper}");
        // At scale 1 it is eq. A16 bit for bit.
        assert_eq!(paper.to_bits(), (-0.04f64 + (j_tr / j_from_p(p, bulk)).ln()).to_bits());
        // Compression past p0 hardens as the paper's law at any scale.
        let p0 = p0_from_alpha(bulk, 2.0, -0.04);
        let (p, _, _) = project(3.0 * p0, 1.0, p0, 0.6, 2.36, 2.0);
        let j_tr = j_from_p(3.0 * p0, bulk);
        let paper = harden(-0.04, j_tr, j_from_p(p, bulk), 1.0);
        assert!(paper < -0.04);
        assert_eq!(paper.to_bits(), harden(-0.04, j_tr, j_from_p(p, bulk), 5.0).to_bits());
    }

    #[test]
    fn elastic_points_are_untouched() {
        let (p, q, case) = project(0.1 * P0, 1.0, P0, BETA, M, 2.0);
        assert_eq!((p, q, case), (0.1 * P0, 1.0, Case::Elastic));
    }
}
