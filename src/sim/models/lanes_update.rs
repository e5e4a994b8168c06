//! Every model's constitutive update ([`super::update`]) for [`LANES`] particles at once, the
//! lanes free to mix materials and models: each lane carries its own parameters and model, each
//! model's code runs when any lane has it, and its results are selected into those lanes only.
//!
//! As in [`super::lanes`], each lane performs exactly the scalar code's IEEE operations in its
//! order (branches become masks and selects; NACC's return map runs in f64 lanes as `nacc.rs`
//! computes it), so the results are bit-identical to [`super::update`]: the tests below compare
//! bits on the yield surface's tips, the tension cut-off, fully damaged p0 = 0, near-inverted and
//! inverted F and random F. The transcendental functions (ln, exp, sinh, powf, cbrt) are the
//! scalar code's own, called per lane and only on the lanes that need them. The closest-point
//! return map (a bisection, a study option) runs per lane through [`nacc::project_closest_point`].

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::lanes::{compose, from_principal, norm, sel, svd, Vec3, LANES, M3, MF, VF};
use super::{lanes, nacc, SIGMA_MIN};
use crate::sim::params::{MaterialParams, ModelKind, ReturnMap};

/// f64 lanes, for NACC's (p, q) arithmetic.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VD(pub [f64; LANES]);

impl VD {
    #[inline(always)]
    fn splat(x: f64) -> VD {
        VD([x; LANES])
    }
    #[inline(always)]
    fn of(x: VF) -> VD {
        VD(std::array::from_fn(|l| x.0[l] as f64))
    }
    #[inline(always)]
    fn to_f32(self) -> VF {
        VF(std::array::from_fn(|l| self.0[l] as f32))
    }
    #[inline(always)]
    fn map(self, f: impl Fn(f64) -> f64) -> VD {
        VD(std::array::from_fn(|l| f(self.0[l])))
    }
    /// `f` on the lanes in `m` (the others get 0): transcendental calls only where needed.
    #[inline(always)]
    fn map_where(self, m: MF, f: impl Fn(f64) -> f64) -> VD {
        VD(std::array::from_fn(|l| if m.0[l] { f(self.0[l]) } else { 0.0 }))
    }
    #[inline(always)]
    fn zip(self, o: VD, f: impl Fn(f64, f64) -> f64) -> VD {
        VD(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }
    #[inline(always)]
    fn cmp(self, o: VD, f: impl Fn(f64, f64) -> bool) -> MF {
        MF(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }
}

macro_rules! binop {
    ($t:ident, $f:ident, $op:tt) => {
        impl $t for VD {
            type Output = VD;
            #[inline(always)]
            fn $f(self, o: VD) -> VD {
                self.zip(o, |a, b| a $op b)
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);
impl Neg for VD {
    type Output = VD;
    #[inline(always)]
    fn neg(self) -> VD {
        self.map(|a| -a)
    }
}

#[inline(always)]
fn seld(m: MF, a: VD, b: VD) -> VD {
    VD(std::array::from_fn(|l| if m.0[l] { a.0[l] } else { b.0[l] }))
}

/// `f` on the lanes in `m` (the others get 0).
#[inline(always)]
fn map_where(x: VF, m: MF, f: impl Fn(f32) -> f32) -> VF {
    VF(std::array::from_fn(|l| if m.0[l] { f(x.0[l]) } else { 0.0 }))
}

/// A lane group's materials, lane by lane. Unset lanes are fixed-corotated with μ = λ = 1 (the
/// padding that F = I turns into zero stress; the caller drops them).
#[derive(Clone, Copy)]
pub struct LaneMaterials {
    pub model: [ModelKind; LANES],
    pub map: [ReturnMap; LANES],
    pub mu: VF,
    pub lambda: VF,
    pub bulk: VF,
    pub beta: VF,
    pub m: VF,
    pub k: VF,
    pub xi: VF,
    pub dp_alpha: VF,
    pub softening_scale: VF,
}

impl Default for LaneMaterials {
    fn default() -> Self {
        let (one, zero) = (VF::splat(1.0), VF::splat(0.0));
        LaneMaterials {
            model: [ModelKind::FixedCorotated; LANES],
            map: [ReturnMap::PseudoCenter; LANES],
            mu: one,
            lambda: one,
            bulk: one,
            beta: zero,
            m: one,
            k: one,
            xi: zero,
            dp_alpha: zero,
            softening_scale: one,
        }
    }
}

impl LaneMaterials {
    /// Puts `mat` in lane `l`.
    #[inline(always)]
    pub fn set(&mut self, l: usize, mat: &MaterialParams) {
        (self.model[l], self.map[l]) = (mat.model, mat.return_map);
        (self.mu.0[l], self.lambda.0[l], self.bulk.0[l]) = (mat.mu, mat.lambda, mat.bulk);
        (self.beta.0[l], self.m.0[l], self.k.0[l]) = (mat.beta, mat.m, mat.k);
        (self.xi.0[l], self.dp_alpha.0[l]) = (mat.xi, mat.dp_alpha);
        self.softening_scale.0[l] = mat.softening_scale;
    }

    /// Copies lane `from`'s material into lane `to`.
    #[inline(always)]
    pub fn copy_lane(&mut self, from: usize, to: usize) {
        (self.model[to], self.map[to]) = (self.model[from], self.map[from]);
        for v in [&mut self.mu, &mut self.lambda, &mut self.bulk, &mut self.beta, &mut self.m, &mut self.k] {
            v.0[to] = v.0[from];
        }
        (self.xi.0[to], self.dp_alpha.0[to]) = (self.xi.0[from], self.dp_alpha.0[from]);
        self.softening_scale.0[to] = self.softening_scale.0[from];
    }

    #[inline(always)]
    fn is(&self, f: impl Fn(ModelKind) -> bool) -> MF {
        MF(std::array::from_fn(|l| f(self.model[l])))
    }
}

/// Per lane: the new F and τ (row-major), J and ψ (f64); the plastic state is updated in place.
pub struct Out {
    pub f: [VF; 9],
    pub tau: [VF; 9],
    pub j: VF,
    pub psi: [f64; LANES],
}

impl Out {
    /// Takes `f`, `tau`, `j` and `psi` for the lanes in `m`.
    #[inline(always)]
    fn merge(&mut self, m: MF, f: Option<&[VF; 9]>, tau: &[VF; 9], j: VF, psi: &[f64; LANES]) {
        for e in 0..9 {
            if let Some(f) = f {
                self.f[e] = sel(m, f[e], self.f[e]);
            }
            self.tau[e] = sel(m, tau[e], self.tau[e]);
        }
        self.j = sel(m, j, self.j);
        for l in 0..LANES {
            if m.0[l] {
                self.psi[l] = psi[l];
            }
        }
    }
}

/// The 3-vector of lanes `f(0), f(1), f(2)` (a loop: LLVM may leave `from_fn`'s closures out of
/// line, compiled without the caller's AVX2).
#[inline(always)]
fn v3(f: impl Fn(usize) -> VF) -> Vec3 {
    let mut out = [VF::splat(0.0); 3];
    for (a, o) in out.iter_mut().enumerate() {
        *o = f(a);
    }
    out
}

/// `((0 + a) + b) + c`, nalgebra's `sum` of a 3-vector.
#[inline(always)]
fn sum3(e: &Vec3) -> VF {
    VF::splat(0.0) + e[0] + e[1] + e[2]
}

/// The principal log strains ln max(σ, [`SIGMA_MIN`]) on the lanes in `m`.
#[inline(always)]
fn log_strains(s: &Vec3, m: MF) -> Vec3 {
    v3(|a| map_where(s[a].zip(VF::splat(SIGMA_MIN), f32::max), m, f32::ln))
}

/// Per lane f64: `f(lane)`.
#[inline(always)]
fn per_lane(f: impl Fn(usize) -> f64) -> [f64; LANES] {
    let mut out = [0.0; LANES];
    for (l, o) in out.iter_mut().enumerate() {
        *o = f(l);
    }
    out
}

#[inline(always)]
fn neo_hookean(mats: &LaneMaterials, u: &M3, s: &Vec3, m: MF) -> ([VF; 9], VF, [f64; LANES]) {
    let (mu, lambda) = (mats.mu, mats.lambda);
    let j = (s[0] * s[1] * s[2]).zip(VF::splat(SIGMA_MIN * SIGMA_MIN * SIGMA_MIN), f32::max);
    let lnj = map_where(j, m, f32::ln);
    let one = VF::splat(1.0);
    let d = v3(|a| mu * (s[a] * s[a] - one) + lambda * lnj);
    let psi = per_lane(|l| {
        if !m.0[l] {
            return 0.0;
        }
        let (mu, lambda) = (mu.0[l] as f64, lambda.0[l] as f64);
        let x = [s[0].0[l] as f64, s[1].0[l] as f64, s[2].0[l] as f64];
        let lnj = (x[0] * x[1] * x[2]).max(1e-12).ln();
        let sq = 0.0 + x[0] * x[0] + x[1] * x[1] + x[2] * x[2];
        0.5 * mu * (sq - 3.0) - mu * lnj + 0.5 * lambda * lnj * lnj
    });
    (from_principal(u, &d), j, psi)
}

/// Drucker–Prager (Klár et al. 2016): the tension cut-off to the cone's tip, the return to the
/// cone, F rebuilt from the projected strains, the Hencky stress and energy.
#[inline(always)]
fn drucker_prager(mats: &LaneMaterials, (u, s, v): (&M3, &Vec3, &M3), m: MF, plastic: &mut VF) -> Out {
    let (mu, lambda) = (mats.mu, mats.lambda);
    let zero = VF::splat(0.0);
    let eps = log_strains(s, m);
    let tr = sum3(&eps);
    let tension = zero.le(tr);
    *plastic = sel(tension.and(m), *plastic + tr, *plastic);
    let third = tr / VF::splat(3.0);
    let hat = v3(|a| eps[a] - third);
    let n = norm(&hat);
    let two_mu = VF::splat(2.0) * mu;
    let dg = n + (VF::splat(3.0) * lambda + two_mu) / two_mu * tr * mats.dp_alpha;
    let project = tension.not().and(zero.lt(dg)).and(zero.lt(n));
    let ratio = dg / n;
    let eps = v3(|a| sel(tension, zero, sel(project, eps[a] - hat[a] * ratio, eps[a])));
    let sig = v3(|a| map_where(eps[a], m, f32::exp));
    let f = compose(u, &sig, v);
    let tr = sum3(&eps);
    let d = v3(|a| two_mu * eps[a] + lambda * tr);
    let psi = per_lane(|l| {
        let e = [eps[0].0[l] as f64, eps[1].0[l] as f64, eps[2].0[l] as f64];
        let tr = 0.0 + e[0] + e[1] + e[2];
        mu.0[l] as f64 * (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) + 0.5 * lambda.0[l] as f64 * tr * tr
    });
    Out { f, tau: from_principal(u, &d), j: sig[0] * sig[1] * sig[2], psi }
}

/// NACC's trial point: the principal log strains, their deviator, and (p, q, J) of the trial
/// state in f64, with p0 of the plastic state.
struct NaccTrial {
    dev: Vec3,
    j_tr: VD,
    p_tr: VD,
    q_tr: VD,
    p0: VD,
    eps: Vec3,
}

#[inline(always)]
fn nacc_trial(mats: &LaneMaterials, s: &Vec3, m: MF, plastic: VF) -> NaccTrial {
    let eps = log_strains(s, m);
    let kappa = VD::of(mats.bulk);
    let tr = VD::of(sum3(&eps));
    let j_tr = tr.map_where(m, f64::exp);
    let third = (tr / VD::splat(3.0)).to_f32();
    let dev = v3(|a| eps[a] - third);
    let n = VD::of(norm(&dev));
    let p_tr = VD::splat(0.5) * kappa * (VD::splat(1.0) - j_tr * j_tr);
    let q_tr = VD::splat(1.5f64.sqrt()) * VD::splat(2.0) * VD::of(mats.mu) * n;
    let alpha = VD::of(plastic);
    let x = VD::of(mats.xi) * (-alpha).zip(VD::splat(0.0), f64::max);
    let p0 = kappa * x.map_where(m, f64::sinh);
    NaccTrial { dev, j_tr, p_tr, q_tr, p0, eps }
}

/// [`nacc::project_with`] in lanes: the projected (p, q) and the lanes that stayed elastic.
#[inline(always)]
fn nacc_project(mats: &LaneMaterials, t: &NaccTrial, m: MF) -> (VD, VD, MF) {
    let (p_tr, q_tr, p0) = (t.p_tr, t.q_tr, t.p0);
    let (beta, mm) = (VD::of(mats.beta), VD::of(mats.m));
    let (zero, one, two) = (VD::splat(0.0), VD::splat(1.0), VD::splat(2.0));
    let y = q_tr * q_tr * (one + two * beta) + mm * mm * (p_tr + beta * p0) * (p_tr - p0);
    let elastic = y.cmp(zero, |a, b| a <= b);
    let right = elastic.not().and(p_tr.cmp(p0, |a, b| a > b));
    let left_p = -beta * p0;
    let left = elastic.or(right).not().and(p_tr.cmp(left_p, |a, b| a < b));
    let damaged = elastic.or(right).or(left).not().and(p0.cmp(zero, |a, b| a <= b));
    let interior = elastic.or(right).or(left).or(damaged).not().and(m);
    let closest = MF(std::array::from_fn(|l| mats.map[l] == ReturnMap::ClosestPoint)).and(interior);
    let centre = MF(std::array::from_fn(|l| mats.map[l] == ReturnMap::Center || mats.k.0[l].is_infinite()));
    let pseudo = interior.and(closest.not());
    let (mut p, mut q) = (zero, zero);
    if pseudo.any() {
        let pc = VD::splat(0.5) * (one - beta) * p0;
        let semi = p0 - pc;
        let ratio = ((p_tr - pc) / semi).map(f64::abs).zip(one, f64::min);
        let k = VD::of(mats.k);
        let powed =
            VD(std::array::from_fn(|l| if pseudo.0[l] && !centre.0[l] { ratio.0[l].powf(k.0[l]) } else { 0.0 }));
        let step = seld(ratio.cmp(one, |a, b| a >= b), one, zero);
        let phi = seld(centre, step, powed);
        let a = pc + phi * (p_tr - pc);
        let (pl, ql) = line_intersection(a, p_tr, q_tr, p0, beta, mm);
        (p, q) = (seld(pseudo, pl, p), seld(pseudo, ql, q));
    }
    for l in (0..LANES).filter(|&l| closest.0[l]) {
        let (b, mm) = (mats.beta.0[l] as f64, mats.m.0[l] as f64);
        (p.0[l], q.0[l], _) = nacc::project_closest_point(p_tr.0[l], q_tr.0[l], p0.0[l], b, mm);
    }
    p = seld(elastic, p_tr, seld(right, p0, seld(left, left_p, seld(damaged, zero, p))));
    q = seld(elastic, q_tr, seld(right.or(left).or(damaged), zero, q));
    (p, q, elastic)
}

/// `nacc.rs`'s `line_intersection` in lanes (its flat case `qa ≤ 0` keeps (a, 0)).
#[inline(always)]
fn line_intersection(a: VD, p_tr: VD, q_tr: VD, p0: VD, beta: VD, mm: VD) -> (VD, VD) {
    let (zero, one, two) = (VD::splat(0.0), VD::splat(1.0), VD::splat(2.0));
    let d = p_tr - a;
    let m2 = mm * mm;
    let qa = (one + two * beta) * q_tr * q_tr + m2 * d * d;
    let qb = m2 * d * (two * a + beta * p0 - p0);
    let qc = (m2 * (a + beta * p0) * (a - p0)).zip(zero, f64::min);
    let disc = (qb * qb - VD::splat(4.0) * qa * qc).zip(zero, f64::max).map(f64::sqrt);
    let t = seld(qb.cmp(zero, |a, b| a > b), VD::splat(-2.0) * qc / (qb + disc), (disc - qb) / (two * qa));
    // f64::clamp(0, 1): NaN stays NaN.
    let t = seld(t.cmp(zero, |a, b| a < b), zero, t);
    let t = seld(t.cmp(one, |a, b| a > b), one, t);
    let flat = qa.cmp(zero, |a, b| a <= b);
    (seld(flat, a, a + t * d), seld(flat, zero, t * q_tr))
}

/// NACC (CD-MPM with the pseudo-centre map): trial (p, q), the return map, hardening, F rebuilt
/// on the yielded lanes, and the split stress and energy.
#[inline(always)]
fn nacc(mats: &LaneMaterials, (u, s, v): (&M3, &Vec3, &M3), m: MF, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    let t = nacc_trial(mats, s, m, *plastic);
    let (p, q, elastic) = nacc_project(mats, &t, m);
    let yielded = elastic.not().and(m);
    let mut eps = t.eps;
    let mut f = *f_trial;
    if yielded.any() {
        let kappa = VD::of(mats.bulk);
        let one = VD::splat(1.0);
        let j_new = (one - VD::splat(2.0) * p / kappa).zip(VD::splat(1e-12), f64::max).map(f64::sqrt);
        let ln_ratio = (t.j_tr / j_new).map_where(yielded, f64::ln);
        let increment = ln_ratio.zip(VD::of(mats.softening_scale), nacc::softening_increment);
        let hardened = (VD::of(*plastic) + increment).to_f32();
        *plastic = sel(yielded, hardened, *plastic);
        let scale = VF(std::array::from_fn(|l| if t.q_tr.0[l] > 0.0 { (q.0[l] / t.q_tr.0[l]) as f32 } else { 0.0 }));
        let vol = (j_new.map_where(yielded, f64::ln) / VD::splat(3.0)).to_f32();
        eps = v3(|a| sel(yielded, t.dev[a] * scale + vol, eps[a]));
        let sig = v3(|a| map_where(eps[a], yielded, f32::exp));
        let rebuilt = compose(u, &sig, v);
        for e in 0..9 {
            f[e] = sel(yielded, rebuilt[e], f[e]);
        }
    }
    let tr = sum3(&eps);
    let j = map_where(tr, m, f32::exp);
    let third = tr / VF::splat(3.0);
    let dev = v3(|a| eps[a] - third);
    let vol = VF::splat(0.5) * mats.bulk * (j * j - VF::splat(1.0));
    let two_mu = VF::splat(2.0) * mats.mu;
    let d = v3(|a| two_mu * dev[a] + vol);
    let psi = per_lane(|l| {
        if !m.0[l] {
            return 0.0;
        }
        let e = [eps[0].0[l] as f64, eps[1].0[l] as f64, eps[2].0[l] as f64];
        let tr = 0.0 + e[0] + e[1] + e[2];
        let dev = [e[0] - tr / 3.0, e[1] - tr / 3.0, e[2] - tr / 3.0];
        let jm1 = (2.0 * tr).exp_m1();
        let ns = dev[0] * dev[0] + dev[1] * dev[1] + dev[2] * dev[2];
        mats.mu.0[l] as f64 * ns + 0.25 * mats.bulk.0[l] as f64 * (jm1 - 2.0 * tr)
    });
    Out { f, tau: from_principal(u, &d), j, psi }
}

/// The weakly compressible fluid: J from det F, F reset to J^{1/3} I, pressure only.
#[inline(always)]
fn fluid(mats: &LaneMaterials, f: &[VF; 9], m: MF) -> Out {
    let [m11, m12, m13, m21, m22, m23, m31, m32, m33] = *f;
    let det = m11 * (m22 * m33 - m32 * m23) - m12 * (m21 * m33 - m31 * m23) + m13 * (m21 * m32 - m31 * m22);
    let j = det.zip(VF::splat(SIGMA_MIN * SIGMA_MIN * SIGMA_MIN), f32::max);
    let bulk = mats.bulk;
    let tau = bulk * (j - VF::splat(1.0)) * j;
    let c = map_where(j, m, f32::cbrt);
    let (one, zero) = (VF::splat(1.0), VF::splat(0.0));
    let diag = |x: VF| {
        let mut m = [zero * x; 9];
        for e in [0, 4, 8] {
            m[e] = one * x;
        }
        m
    };
    let psi = per_lane(|l| {
        let jm1 = j.0[l] as f64 - 1.0;
        0.5 * bulk.0[l] as f64 * (jm1 * jm1)
    });
    Out { f: diag(c), tau: diag(tau), j, psi }
}

#[inline(always)]
fn body(mats: &LaneMaterials, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    let zero = VF::splat(0.0);
    let mut out = Out { f: *f_trial, tau: [zero; 9], j: zero, psi: [0.0; LANES] };
    let is_fluid = mats.is(|k| k == ModelKind::Fluid);
    if !is_fluid.all() {
        let i = f_trial;
        let f3: M3 = [[i[0], i[1], i[2]], [i[3], i[4], i[5]], [i[6], i[7], i[8]]];
        let (u, s, v) = svd(&f3);
        let fc = mats.is(|k| matches!(k, ModelKind::FixedCorotated | ModelKind::Rigid));
        if fc.any() {
            let (tau, j, psi) = lanes::fixed_corotated_stress(&u, &s, mats.mu, mats.lambda);
            out.merge(fc, None, &tau, j, &psi);
        }
        let nh = mats.is(|k| k == ModelKind::NeoHookean);
        if nh.any() {
            let (tau, j, psi) = neo_hookean(mats, &u, &s, nh);
            out.merge(nh, None, &tau, j, &psi);
        }
        let dp = mats.is(|k| k == ModelKind::DruckerPrager);
        if dp.any() {
            let r = drucker_prager(mats, (&u, &s, &v), dp, plastic);
            out.merge(dp, Some(&r.f), &r.tau, r.j, &r.psi);
        }
        let na = mats.is(|k| k == ModelKind::Nacc);
        if na.any() {
            let r = nacc(mats, (&u, &s, &v), na, f_trial, plastic);
            out.merge(na, Some(&r.f), &r.tau, r.j, &r.psi);
        }
    }
    if is_fluid.any() {
        let r = fluid(mats, f_trial, is_fluid);
        out.merge(is_fluid, Some(&r.f), &r.tau, r.j, &r.psi);
    }
    out
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn update_avx2(mats: &LaneMaterials, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    body(mats, f_trial, plastic)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn update_avx512(mats: &LaneMaterials, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    body(mats, f_trial, plastic)
}

/// [`super::update`] for [`LANES`] particles of any models (AVX-512 or AVX2 when the CPU has
/// it): trial F per lane in, new F, τ, J, ψ out, `plastic` updated on the lanes that yield.
pub fn update(mats: &LaneMaterials, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU supports AVX-512F, checked just above.
        return unsafe { update_avx512(mats, f_trial, plastic) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { update_avx2(mats, f_trial, plastic) };
    }
    body(mats, f_trial, plastic)
}

/// The same computation compiled without AVX2 or AVX-512, for tests of the fallback path.
pub fn update_baseline(mats: &LaneMaterials, f_trial: &[VF; 9], plastic: &mut VF) -> Out {
    body(mats, f_trial, plastic)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::models;
    use crate::sim::params::{MaterialParams, MaterialSpec};
    use nalgebra::{Matrix3, Vector3};
    use rand::{Rng, SeedableRng};

    /// One build of the lanes' update.
    type Update = fn(&LaneMaterials, &[VF; 9], &mut VF) -> Out;

    /// The bench's five models, NACC also with β 0.6, the centre and closest-point maps, k = 4 and
    /// a crack band's softening scale.
    fn materials() -> Vec<MaterialParams> {
        let mut out: Vec<MaterialParams> = [
            ModelKind::FixedCorotated,
            ModelKind::NeoHookean,
            ModelKind::DruckerPrager,
            ModelKind::Nacc,
            ModelKind::Fluid,
        ]
        .into_iter()
        .map(|k| crate::sim::bench::material(k).expect("material").params)
        .collect();
        for (map, beta, k) in
            [(ReturnMap::Center, 0.6, 2.0), (ReturnMap::ClosestPoint, 0.3, 2.0), (ReturnMap::PseudoCenter, 0.6, 4.0)]
        {
            let mut spec = MaterialSpec::new("nacc", ModelKind::Nacc, 5e4, 0.3, 1000.0);
            (spec.alpha0, spec.beta, spec.xi, spec.m, spec.return_map, spec.k) =
                (Some(-0.04), Some(beta), Some(2.0), Some(2.36), map, k);
            out.push(MaterialParams::resolve(&spec).expect("nacc"));
        }
        out.push(
            MaterialParams::resolve(&MaterialSpec::new("rigid", ModelKind::Rigid, 1e5, 0.3, 1000.0)).expect("rigid"),
        );
        // A crack band on a coarse grid (softening ×6.67) and on a fine one (×0.5).
        for scale in [20.0 / 3.0, 0.5] {
            let mut spec = MaterialSpec::new("nacc_band", ModelKind::Nacc, 5e4, 0.3, 1000.0);
            (spec.alpha0, spec.beta, spec.crack_band) = (Some(-0.04), Some(0.6), Some(3e-3));
            let mut mat = MaterialParams::resolve(&spec).expect("nacc with a crack band");
            mat.softening_scale = scale;
            out.push(mat);
        }
        out
    }

    /// Hard and random trial F: hydrostatic compression and stretch (NACC's right and left tips,
    /// Drucker–Prager's tension cut-off), pure shear near the ellipse's ends, rank-deficient,
    /// inverted and random.
    fn trial_f(rng: &mut rand_pcg::Pcg64, i: usize) -> Matrix3<f32> {
        let r = Matrix3::<f32>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        let s: f32 = rng.random_range(0.5..1.5);
        match i % 10 {
            0 => Matrix3::identity() * rng.random_range(0.6f32..0.999),
            1 => Matrix3::identity() * rng.random_range(1.001f32..1.4),
            2 => Matrix3::from_diagonal(&Vector3::new(s, 1.0 / s, 1.0)) * rng.random_range(0.95f32..1.05),
            3 => Matrix3::identity() + r * 1e-3,
            4 => Matrix3::identity() + r * 0.05,
            5 => {
                let mut f = r;
                let c: Vector3<f32> = f.column(0).into();
                f.set_column(2, &(c * 0.5 + f.column(1) * 1e-4));
                f
            }
            6 => Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 0.5)),
            7 => Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, rng.random_range(-1e-3f32..1e-3))),
            8 => Matrix3::identity(),
            _ => r,
        }
    }

    /// Plastic states: NACC's α (hardened, initial, near and fully damaged p0 = 0).
    fn plastic(rng: &mut rand_pcg::Pcg64) -> f32 {
        [-0.5, -0.04, -1e-4, 0.0, 0.3, -3.0, rng.random_range(-1.0..0.5)][rng.random_range(0..7usize)]
    }

    #[test]
    fn every_model_in_lanes_is_bit_identical_to_the_scalar_update() {
        let mats = materials();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
        let mut yielded = [0usize; 4];
        for group in 0..6000 {
            // Every third group mixes materials lane by lane; the others use one material.
            let one = group % mats.len();
            let ids: Vec<usize> =
                (0..LANES).map(|_| if group % 3 == 0 { rng.random_range(0..mats.len()) } else { one }).collect();
            let fs: Vec<Matrix3<f32>> = (0..LANES).map(|l| trial_f(&mut rng, group * LANES + l)).collect();
            let alpha: Vec<f32> = (0..LANES).map(|_| plastic(&mut rng)).collect();
            let mut lm = LaneMaterials::default();
            for (l, &id) in ids.iter().enumerate() {
                lm.set(l, &mats[id]);
            }
            let f_in: [VF; 9] = std::array::from_fn(|k| VF(std::array::from_fn(|l| fs[l][(k / 3, k % 3)])));
            let mut runs: Vec<Update> = vec![update, update_baseline];
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                runs.push(|m, f, p| unsafe { update_avx2(m, f, p) });
            }
            for run in runs {
                let mut p = VF(std::array::from_fn(|l| alpha[l]));
                let out = run(&lm, &f_in, &mut p);
                for l in 0..LANES {
                    let mat = &mats[ids[l]];
                    let mut want_p = alpha[l];
                    let up = models::update(mat, &fs[l], &mut want_p);
                    let what = format!("{:?} {:?} α {} F {}", mat.model, mat.return_map, alpha[l], fs[l]);
                    assert_eq!(p.0[l].to_bits(), want_p.to_bits(), "plastic of {what}");
                    assert_eq!(out.j.0[l].to_bits(), up.j.to_bits(), "J of {what}");
                    assert_eq!(out.psi[l].to_bits(), up.psi.to_bits(), "ψ of {what}");
                    for k in 0..9 {
                        assert_eq!(out.f[k].0[l].to_bits(), up.f[(k / 3, k % 3)].to_bits(), "F[{k}] of {what}");
                        assert_eq!(out.tau[k].0[l].to_bits(), up.tau[(k / 3, k % 3)].to_bits(), "τ[{k}] of {what}");
                    }
                    if want_p != alpha[l] {
                        yielded[match mat.model {
                            ModelKind::DruckerPrager => 0,
                            _ if mat.return_map == ReturnMap::ClosestPoint => 1,
                            _ if want_p > alpha[l] => 2,
                            _ => 3,
                        }] += 1;
                    }
                }
            }
        }
        // The hard cases were reached: DP's cut-off, the closest-point map, softening, hardening.
        assert!(yielded.iter().all(|&n| n > 100), "yielded lanes by kind: {yielded:?}");
    }

    /// Each NACC branch of [`nacc::project_with`] is reached by the lanes' inputs above.
    #[test]
    fn the_hard_cases_reach_every_nacc_branch() {
        let mats = materials();
        let mut rng = rand_pcg::Pcg64::seed_from_u64(21);
        let mut seen = std::collections::BTreeMap::new();
        for i in 0..20000 {
            let mat = &mats[3 + i % 4];
            let f = trial_f(&mut rng, i);
            let alpha = plastic(&mut rng) as f64;
            let (_, s, _) = models::svd3(&f);
            let eps = s.map(|si| si.max(SIGMA_MIN).ln());
            let tr = eps.sum() as f64;
            let dev = eps - Vector3::repeat((tr / 3.0) as f32);
            let kappa = mat.bulk as f64;
            let p_tr = nacc::p_from_j(tr.exp(), kappa);
            let q_tr = 1.5f64.sqrt() * 2.0 * mat.mu as f64 * dev.norm() as f64;
            let p0 = nacc::p0_from_alpha(kappa, mat.xi as f64, alpha);
            let (_, _, case) =
                nacc::project_with(mat.return_map, p_tr, q_tr, p0, mat.beta as f64, mat.m as f64, mat.k as f64);
            *seen.entry((case.as_str(), p0 == 0.0)).or_insert(0) += 1;
        }
        for case in [("elastic", false), ("tip_right", false), ("tip_left", false), ("interior", false)] {
            assert!(seen.get(&case).copied().unwrap_or(0) > 50, "{case:?} reached {seen:?}");
        }
        for case in [("tip_right", true), ("tip_left", true)] {
            assert!(seen.get(&case).copied().unwrap_or(0) > 50, "damaged {case:?} reached {seen:?}");
        }
    }
}
