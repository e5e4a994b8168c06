//! The fixed-corotated constitutive update for sixteen particles at once: [`svd::svd3_fast`] and
//! τ = U diag(2μ(σ−1)σ + λ(J−1)J) Uᵀ in SIMD lanes (one particle per lane).
//!
//! Every lane performs exactly the scalar code's IEEE operations in the same order: the
//! scalar early exits and branches become per-lane masks and selects, so the results are
//! bit-identical to [`super::update`] (the test below checks it on random, near-singular and
//! inverted matrices). The lanes are plain `[f32; 16]` arrays that LLVM vectorises; on x86-64 the
//! same code is compiled for AVX-512 (one 16-wide register), AVX2 (two 8-wide halves), whichever
//! the CPU has (detected at run time), and for the baseline (SSE2: four 4-wide quarters). Rust
//! never contracts `a * b + c` into an FMA, so every path rounds identically. Sixteen lanes
//! measured 10 % faster per core than eight on the AVX-512 dev VM (97k jelly cube).

use std::ops::{Add, Div, Mul, Neg, Sub};

use super::svd::{JACOBI_SKIP, SWEEPS, SWEEP_DONE};

/// Particles per lane group.
pub const LANES: usize = 16;

#[derive(Clone, Copy, Debug, PartialEq)]
pub struct VF(pub [f32; LANES]);
#[derive(Clone, Copy)]
pub(super) struct MF(pub(super) [bool; LANES]);

impl VF {
    #[inline(always)]
    pub fn splat(x: f32) -> VF {
        VF([x; LANES])
    }
    #[inline(always)]
    pub(super) fn map(self, f: impl Fn(f32) -> f32) -> VF {
        VF(std::array::from_fn(|l| f(self.0[l])))
    }
    #[inline(always)]
    pub(super) fn zip(self, o: VF, f: impl Fn(f32, f32) -> f32) -> VF {
        VF(std::array::from_fn(|l| f(self.0[l], o.0[l])))
    }
    #[inline(always)]
    pub(super) fn lt(self, o: VF) -> MF {
        MF(std::array::from_fn(|l| self.0[l] < o.0[l]))
    }
    #[inline(always)]
    pub(super) fn le(self, o: VF) -> MF {
        MF(std::array::from_fn(|l| self.0[l] <= o.0[l]))
    }
    #[inline(always)]
    pub(super) fn gt(self, o: VF) -> MF {
        MF(std::array::from_fn(|l| self.0[l] > o.0[l]))
    }
}

impl MF {
    #[inline(always)]
    pub(super) fn or(self, o: MF) -> MF {
        MF(std::array::from_fn(|l| self.0[l] | o.0[l]))
    }
    #[inline(always)]
    pub(super) fn and(self, o: MF) -> MF {
        MF(std::array::from_fn(|l| self.0[l] & o.0[l]))
    }
    #[inline(always)]
    pub(super) fn not(self) -> MF {
        MF(std::array::from_fn(|l| !self.0[l]))
    }
    #[inline(always)]
    pub(super) fn all(self) -> bool {
        self.0.iter().all(|&b| b)
    }
    #[inline(always)]
    pub(super) fn any(self) -> bool {
        self.0.iter().any(|&b| b)
    }
}

/// Per lane: `a` where `m`, else `b`.
#[inline(always)]
pub(super) fn sel(m: MF, a: VF, b: VF) -> VF {
    VF(std::array::from_fn(|l| if m.0[l] { a.0[l] } else { b.0[l] }))
}

macro_rules! binop {
    ($t:ident, $f:ident, $op:tt) => {
        impl $t for VF {
            type Output = VF;
            #[inline(always)]
            fn $f(self, o: VF) -> VF {
                self.zip(o, |a, b| a $op b)
            }
        }
    };
}
binop!(Add, add, +);
binop!(Sub, sub, -);
binop!(Mul, mul, *);
binop!(Div, div, /);
impl Neg for VF {
    type Output = VF;
    #[inline(always)]
    fn neg(self) -> VF {
        self.map(|a| -a)
    }
}

pub(super) type M3 = [[VF; 3]; 3];
pub(super) type Vec3 = [VF; 3];

#[inline(always)]
pub(super) fn dot(a: &Vec3, b: &Vec3) -> VF {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
#[inline(always)]
pub(super) fn norm(a: &Vec3) -> VF {
    dot(a, a).map(f32::sqrt)
}
#[inline(always)]
fn col(m: &M3, c: usize) -> Vec3 {
    [m[0][c], m[1][c], m[2][c]]
}
/// `a · b` summed over k = 0, 1, 2 in order (nalgebra's order for 3×3 products).
#[inline(always)]
pub(super) fn matmul(a: &M3, b: &M3) -> M3 {
    // Loops, not nested `from_fn`: LLVM left the outer `from_fn` out of line, compiled without
    // the caller's AVX2 (with the other closures, half the update's instructions).
    let mut out = [[VF::splat(0.0); 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = a[r][0] * b[0][c] + a[r][1] * b[1][c] + a[r][2] * b[2][c];
        }
    }
    out
}
#[inline(always)]
pub(super) fn transpose(a: &M3) -> M3 {
    let mut out = *a;
    for r in 0..3 {
        for c in 0..3 {
            out[r][c] = a[c][r];
        }
    }
    out
}

/// The trial deformation gradient (I + C dt) F of row-major C and F, in nalgebra's operations
/// and order (as `(Matrix3::identity() + c * dt) * f`).
#[inline(always)]
pub fn trial_deformation(c: &[VF; 9], f: &[VF; 9], dt: f32) -> [VF; 9] {
    let dt = VF::splat(dt);
    let mut a = [[VF::splat(0.0); 3]; 3];
    let mut b = a;
    for r in 0..3 {
        for k in 0..3 {
            a[r][k] = VF::splat(if r == k { 1.0 } else { 0.0 }) + c[3 * r + k] * dt;
            b[r][k] = f[3 * r + k];
        }
    }
    let [p0, p1, p2] = matmul(&a, &b);
    [p0[0], p0[1], p0[2], p1[0], p1[1], p1[2], p2[0], p2[1], p2[2]]
}

/// One masked Jacobi rotation of [`super::svd`]'s `rotate`: lanes in `idle` or already diagonal
/// in the (p, q) plane keep their values.
#[inline(always)]
fn rotate(a: &mut M3, v: &mut M3, p: usize, q: usize, idle: MF) {
    let apq = a[p][q];
    let aabs = apq.map(f32::abs);
    let skip = idle
        .or(aabs.le(VF::splat(JACOBI_SKIP) * (a[p][p].map(f32::abs) + a[q][q].map(f32::abs))))
        .or(aabs.le(VF::splat(1e-30)));
    if skip.all() {
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (VF::splat(2.0) * apq);
    let t = theta.map(f32::signum) / (theta.map(f32::abs) + (theta * theta + VF::splat(1.0)).map(f32::sqrt));
    let c = VF::splat(1.0) / (t * t + VF::splat(1.0)).map(f32::sqrt);
    let s = t * c;
    let keep = |old: VF, new: VF| sel(skip, old, new);
    for k in 0..3 {
        let (akp, akq) = (a[k][p], a[k][q]);
        a[k][p] = keep(akp, c * akp - s * akq);
        a[k][q] = keep(akq, s * akp + c * akq);
    }
    for k in 0..3 {
        let (apk, aqk) = (a[p][k], a[q][k]);
        a[p][k] = keep(apk, c * apk - s * aqk);
        a[q][k] = keep(aqk, s * apk + c * aqk);
    }
    for k in 0..3 {
        let (vkp, vkq) = (v[k][p], v[k][q]);
        v[k][p] = keep(vkp, c * vkp - s * vkq);
        v[k][q] = keep(vkq, s * vkp + c * vkq);
    }
}

/// Swaps columns i and j of `b` and `v` where `b`'s column j is longer, negating the new
/// column j (det V stays +1), as the scalar sort does.
#[inline(always)]
fn sort_pair(b: &mut M3, v: &mut M3, n: &mut [VF; 3], i: usize, j: usize) {
    let m = n[i].lt(n[j]);
    for r in 0..3 {
        for x in [&mut *b, &mut *v] {
            let (ci, cj) = (x[r][i], x[r][j]);
            x[r][i] = sel(m, cj, ci);
            x[r][j] = sel(m, -ci, cj);
        }
    }
    let (ni, nj) = (n[i], n[j]);
    n[i] = sel(m, nj, ni);
    n[j] = sel(m, ni, nj);
}

/// [`super::svd::svd3_fast`] in lanes: (U, σ, V).
#[inline(always)]
pub(super) fn svd(f: &M3) -> (M3, Vec3, M3) {
    let mut a = matmul(&transpose(f), f);
    let (zero, one) = (VF::splat(0.0), VF::splat(1.0));
    let mut v = [[one, zero, zero], [zero, one, zero], [zero, zero, one]];
    let mut done = MF([false; LANES]);
    for _ in 0..SWEEPS {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        done = done.or(off.le(VF::splat(SWEEP_DONE) * diag));
        if done.all() {
            break;
        }
        rotate(&mut a, &mut v, 0, 1, done);
        rotate(&mut a, &mut v, 0, 2, done);
        rotate(&mut a, &mut v, 1, 2, done);
    }
    let mut b = matmul(f, &v);
    let (b0, b1, b2) = (col(&b, 0), col(&b, 1), col(&b, 2));
    let mut n = [dot(&b0, &b0), dot(&b1, &b1), dot(&b2, &b2)];
    sort_pair(&mut b, &mut v, &mut n, 0, 1);
    sort_pair(&mut b, &mut v, &mut n, 0, 2);
    sort_pair(&mut b, &mut v, &mut n, 1, 2);
    let (b1, b2, b3) = (col(&b, 0), col(&b, 1), col(&b, 2));
    let s1 = norm(&b1);
    let m1 = s1.gt(VF::splat(1e-20));
    let u1 = [sel(m1, b1[0] / s1, one), sel(m1, b1[1] / s1, zero), sel(m1, b1[2] / s1, zero)];
    let d12 = dot(&u1, &b2);
    let r2 = [b2[0] - u1[0] * d12, b2[1] - u1[1] * d12, b2[2] - u1[2] * d12];
    let r2n = norm(&r2);
    let m2 = r2n.gt(VF::splat(1e-20) * s1.zip(VF::splat(1e-20), f32::max));
    // Fallback: any unit vector orthogonal to u1.
    let tx = u1[0].map(f32::abs).lt(VF::splat(0.9));
    let t = [sel(tx, one, zero), sel(tx, zero, one), zero];
    let d1t = dot(&u1, &t);
    let o = [t[0] - u1[0] * d1t, t[1] - u1[1] * d1t, t[2] - u1[2] * d1t];
    let on = norm(&o);
    let u2 = [sel(m2, r2[0] / r2n, o[0] / on), sel(m2, r2[1] / r2n, o[1] / on), sel(m2, r2[2] / r2n, o[2] / on)];
    let u3 = [u1[1] * u2[2] - u1[2] * u2[1], u1[2] * u2[0] - u1[0] * u2[2], u1[0] * u2[1] - u1[1] * u2[0]];
    let u = [[u1[0], u2[0], u3[0]], [u1[1], u2[1], u3[1]], [u1[2], u2[2], u3[2]]];
    (u, [s1, dot(&u2, &b2), dot(&u3, &b3)], v)
}

/// Eight particles' trial F (row-major, one particle per lane) and their Lamé parameters.
pub struct FcIn {
    pub f: [VF; 9],
    pub mu: VF,
    pub lambda: VF,
}

/// τ (row-major), σ, J and the energy density ψ (f64, for the energy guard) per lane.
pub struct FcOut {
    pub tau: [VF; 9],
    pub sigma: [VF; 3],
    pub j: VF,
    pub psi: [f64; LANES],
}

/// ψ = μ Σ(σᵢ − 1)² + λ/2 (J − 1)² in f64, as [`super::principal_energy_density`] evaluates it
/// (its `sum` starts from an exact 0 and `powi(2)` is one multiplication).
#[inline(always)]
fn fixed_corotated_energy(s: &Vec3, mu: VF, lambda: VF) -> [f64; LANES] {
    let mut psi = [0.0; LANES];
    for (l, psi) in psi.iter_mut().enumerate() {
        let (mu, lambda) = (mu.0[l] as f64, lambda.0[l] as f64);
        let s = [s[0].0[l] as f64, s[1].0[l] as f64, s[2].0[l] as f64];
        let j = s[0] * s[1] * s[2];
        let d = [(s[0] - 1.0) * (s[0] - 1.0), (s[1] - 1.0) * (s[1] - 1.0), (s[2] - 1.0) * (s[2] - 1.0)];
        *psi = mu * (d[0] + d[1] + d[2]) + 0.5 * lambda * ((j - 1.0) * (j - 1.0));
    }
    psi
}

#[inline(always)]
fn fixed_corotated_body(input: &FcIn) -> FcOut {
    let i = &input.f;
    let f: M3 = [[i[0], i[1], i[2]], [i[3], i[4], i[5]], [i[6], i[7], i[8]]];
    let (u, s, _) = svd(&f);
    let (tau, j, psi) = fixed_corotated_stress(&u, &s, input.mu, input.lambda);
    FcOut { tau, sigma: s, j, psi }
}

/// Fixed-corotated τ (row-major), J and ψ from the SVD's U and σ.
#[inline(always)]
pub(super) fn fixed_corotated_stress(u: &M3, s: &Vec3, mu: VF, lambda: VF) -> ([VF; 9], VF, [f64; LANES]) {
    let j = s[0] * s[1] * s[2];
    let one = VF::splat(1.0);
    let two_mu = VF::splat(2.0) * mu;
    let vol = lambda * (j - one) * j;
    let stress = |si: VF| two_mu * (si - one) * si + vol;
    let d = [stress(s[0]), stress(s[1]), stress(s[2])];
    (from_principal(u, &d), j, fixed_corotated_energy(s, mu, lambda))
}

/// U diag(d) Uᵀ (row-major), as [`super::update`]'s `from_principal` multiplies it: u · diag(d)
/// with its zeros (so even signed zeros agree), then · uᵀ.
#[inline(always)]
pub(super) fn from_principal(u: &M3, d: &Vec3) -> [VF; 9] {
    let zero = VF::splat(0.0);
    let dm = [[d[0], zero, zero], [zero, d[1], zero], [zero, zero, d[2]]];
    flat(&matmul(&matmul(u, &dm), &transpose(u)))
}

/// U diag(σ) Vᵀ (row-major), as [`super::update`] rebuilds a projected F.
#[inline(always)]
pub(super) fn compose(u: &M3, sig: &Vec3, v: &M3) -> [VF; 9] {
    let zero = VF::splat(0.0);
    let dm = [[sig[0], zero, zero], [zero, sig[1], zero], [zero, zero, sig[2]]];
    flat(&matmul(&matmul(u, &dm), &transpose(v)))
}

/// A 3×3 of lanes as nine row-major lanes.
#[inline(always)]
pub(super) fn flat(m: &M3) -> [VF; 9] {
    let [r0, r1, r2] = *m;
    [r0[0], r0[1], r0[2], r1[0], r1[1], r1[2], r2[0], r2[1], r2[2]]
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn fixed_corotated_avx2(input: &FcIn) -> FcOut {
    fixed_corotated_body(input)
}

#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
unsafe fn fixed_corotated_avx512(input: &FcIn) -> FcOut {
    fixed_corotated_body(input)
}

/// Fixed-corotated SVD and Kirchhoff stress for [`LANES`] particles (AVX-512 or AVX2 when the
/// CPU has it).
pub fn fixed_corotated(input: &FcIn) -> FcOut {
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx512f") {
        // SAFETY: the CPU supports AVX-512F, checked just above.
        return unsafe { fixed_corotated_avx512(input) };
    }
    #[cfg(target_arch = "x86_64")]
    if std::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU supports AVX2, checked just above.
        return unsafe { fixed_corotated_avx2(input) };
    }
    fixed_corotated_body(input)
}

/// The same computation compiled without AVX2 or AVX-512, for tests of the fallback path.
pub fn fixed_corotated_baseline(input: &FcIn) -> FcOut {
    fixed_corotated_body(input)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::models;
    use crate::sim::params::{MaterialParams, MaterialSpec, ModelKind};
    use nalgebra::Matrix3;
    use rand::{Rng, SeedableRng};

    fn random_f(rng: &mut rand_pcg::Pcg64, i: usize) -> Matrix3<f32> {
        let mut f = Matrix3::<f32>::from_fn(|_, _| rng.random_range(-1.0..1.0));
        match i % 6 {
            0 | 1 => f = Matrix3::identity() + f * 0.05,
            2 => f = Matrix3::identity() + f * 1e-4,
            3 => {
                let c: nalgebra::Vector3<f32> = f.column(0).into();
                f.set_column(2, &(c * 0.5 + f.column(1) * 1e-4));
            }
            4 if i % 12 == 4 => f = Matrix3::identity(),
            4 => f = Matrix3::from_diagonal(&nalgebra::Vector3::new(1.0, -1.0, 0.5)),
            _ => {}
        }
        f
    }

    #[test]
    fn lanes_are_bit_identical_to_the_scalar_update() {
        let mat: MaterialParams =
            MaterialParams::resolve(&MaterialSpec::new("jelly", ModelKind::FixedCorotated, 1e4, 0.3, 2000.0))
                .expect("material");
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        for group in 0..4000 {
            let fs: Vec<Matrix3<f32>> = (0..LANES).map(|l| random_f(&mut rng, group * LANES + l)).collect();
            let input = FcIn {
                f: std::array::from_fn(|k| VF(std::array::from_fn(|l| fs[l][(k / 3, k % 3)]))),
                mu: VF::splat(mat.mu),
                lambda: VF::splat(mat.lambda),
            };
            let mut outs = vec![fixed_corotated(&input), fixed_corotated_baseline(&input)];
            #[cfg(target_arch = "x86_64")]
            if std::is_x86_feature_detected!("avx2") {
                // SAFETY: the CPU supports AVX2, checked just above.
                outs.push(unsafe { fixed_corotated_avx2(&input) });
            }
            for out in outs {
                for (l, f) in fs.iter().enumerate() {
                    let mut plastic = 0.0;
                    let up = models::update(&mat, f, &mut plastic);
                    let (_, s, _) = models::svd3(f);
                    assert_eq!(out.j.0[l].to_bits(), up.j.to_bits(), "J of {f}");
                    assert_eq!(out.psi[l].to_bits(), up.psi.to_bits(), "ψ of {f}");
                    for k in 0..3 {
                        assert_eq!(out.sigma[k].0[l].to_bits(), s[k].to_bits(), "σ of {f}");
                    }
                    for k in 0..9 {
                        assert_eq!(out.tau[k].0[l].to_bits(), up.tau[(k / 3, k % 3)].to_bits(), "τ of {f}");
                    }
                }
            }
        }
    }

    #[test]
    fn trial_deformation_is_bit_identical_to_nalgebra() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(9);
        for _ in 0..500 {
            let cs: Vec<Matrix3<f32>> =
                (0..LANES).map(|_| Matrix3::from_fn(|_, _| rng.random_range(-50.0..50.0))).collect();
            let fs: Vec<Matrix3<f32>> = (0..LANES).map(|l| random_f(&mut rng, l)).collect();
            let lanes_of =
                |ms: &[Matrix3<f32>]| std::array::from_fn(|k| VF(std::array::from_fn(|l| ms[l][(k / 3, k % 3)])));
            let dt = 1e-4;
            let got = trial_deformation(&lanes_of(&cs), &lanes_of(&fs), dt);
            for l in 0..LANES {
                let want = (Matrix3::identity() + cs[l] * dt) * fs[l];
                for k in 0..9 {
                    assert_eq!(got[k].0[l].to_bits(), want[(k / 3, k % 3)].to_bits(), "entry {k}");
                }
            }
        }
    }
}
