//! A random strength field for NACC: real brittle material breaks at its flaws, not everywhere at
//! once, and where it breaks must not depend on the grid.
//!
//! The field is a continuum property of the material, defined at every point of space before any
//! particle exists: a Gaussian random field g(x) with the squared-exponential covariance
//! exp(−r²/2ℓ²) of correlation length ℓ (the flaw spacing, in metres), built from [`MODES`]
//! random Fourier modes (the spectral method, Shinozuka & Deodatis 1991), mapped point by point
//! to a Weibull variable of modulus m with median 1:
//! w(x) = (−ln(1 − Φ(g(x))) / ln 2)^(1/m).
//! A particle takes the factor at its rest position and starts with the hardening state whose
//! yield surface is w times the table's, p0 = w · K sinh(ξ |α0|). Sampled at any dx finer than ℓ
//! the particles see the same weak and strong regions, so the flaws that decide where a body
//! cracks are the same at every resolution; the table's α0 is the median particle's.

use std::f64::consts::PI;

/// Fourier modes of the field: enough for a near-Gaussian marginal (the sum of 64 cosines), few
/// enough to cost nothing at setup (it is evaluated once per particle).
pub const MODES: usize = 64;

/// The default correlation length ℓ (m) when a material gives a Weibull modulus alone: flaws
/// 2 cm apart, the scale of a fruit's fibres and seeds.
pub const DEFAULT_FLAW_LENGTH: f32 = 0.02;

/// A material's strength field: Weibull modulus m (scatter: larger is more uniform; brittle
/// solids 5–20), correlation length ℓ (m) and the seed that fixes the realisation.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct StrengthField {
    pub modulus: f32,
    pub length: f32,
    pub seed: u64,
}

/// splitmix64: a tiny, version-stable generator, so a seed gives the same field in every build.
struct SplitMix(u64);

impl SplitMix {
    fn next(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in (0, 1).
    fn uniform(&mut self) -> f64 {
        ((self.next() >> 11) as f64 + 0.5) / (1u64 << 53) as f64
    }

    /// Standard normal (Box–Muller).
    fn normal(&mut self) -> f64 {
        let (u, v) = (self.uniform(), self.uniform());
        (-2.0 * u.ln()).sqrt() * (2.0 * PI * v).cos()
    }
}

/// The field's modes, ready to evaluate.
#[derive(Debug, Clone, PartialEq)]
pub struct Sampler {
    field: StrengthField,
    waves: Vec<([f64; 3], f64)>,
}

impl Sampler {
    pub fn new(field: StrengthField) -> Sampler {
        let mut rng = SplitMix(field.seed ^ 0x5EED_F1E1_D000_0000);
        let inv = 1.0 / field.length as f64;
        let waves = (0..MODES)
            .map(|_| {
                // Wave vectors ~ N(0, I/ℓ²): the spectral density of exp(−r²/2ℓ²).
                let k = [rng.normal() * inv, rng.normal() * inv, rng.normal() * inv];
                (k, 2.0 * PI * rng.uniform())
            })
            .collect();
        Sampler { field, waves }
    }

    /// The standard normal field g at `x`.
    pub fn gaussian(&self, x: [f32; 3]) -> f64 {
        let x = x.map(|c| c as f64);
        let sum: f64 =
            self.waves.iter().map(|(k, phase)| (k[0] * x[0] + k[1] * x[1] + k[2] * x[2] + phase).cos()).sum();
        sum * (2.0 / MODES as f64).sqrt()
    }

    /// The strength factor w at `x` (median 1, Weibull of the field's modulus).
    pub fn factor(&self, x: [f32; 3]) -> f64 {
        let u = normal_cdf(self.gaussian(x)).clamp(1e-12, 1.0 - 1e-12);
        ((-(1.0 - u).ln()) / std::f64::consts::LN_2).powf(1.0 / self.field.modulus as f64)
    }
}

/// Φ(x), the standard normal CDF, through erfc (Numerical Recipes' Chebyshev fit, |error| < 1.2e-7).
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * erfc(-x / std::f64::consts::SQRT_2)
}

fn erfc(x: f64) -> f64 {
    let z = x.abs();
    let t = 1.0 / (1.0 + 0.5 * z);
    let poly = -z * z - 1.265_512_23
        + t * (1.000_023_68
            + t * (0.374_091_96
                + t * (0.096_784_18
                    + t * (-0.186_288_06
                        + t * (0.278_868_07
                            + t * (-1.135_203_98 + t * (1.488_515_87 + t * (-0.822_152_23 + t * 0.170_872_77))))))));
    let r = t * poly.exp();
    if x >= 0.0 {
        r
    } else {
        2.0 - r
    }
}

/// The initial hardening state whose yield surface is `factor` times that of α0:
/// K sinh(ξ |α|) = factor · K sinh(ξ |α0|). α0 ≥ 0 (no cohesion) and ξ = 0 stay as they are.
pub fn scaled_alpha0(alpha0: f32, xi: f32, factor: f64) -> f32 {
    if alpha0 >= 0.0 || xi <= 0.0 {
        return alpha0;
    }
    let (a, x) = (alpha0 as f64, xi as f64);
    (-(factor * (x * -a).sinh()).asinh() / x) as f32
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field() -> StrengthField {
        StrengthField { modulus: 6.0, length: 0.02, seed: 7 }
    }

    /// The marginal is Weibull with the given modulus and median 1: checked against the
    /// analytic CDF F(w) = 1 − 2^(−w^m) at a few quantiles over many independent points.
    #[test]
    fn marginal_is_weibull_with_median_one() {
        let m = 6.0;
        let mut all = Vec::new();
        // Many realisations (seeds), points far apart (≫ ℓ), so samples are nearly independent.
        for seed in 0..200u64 {
            let s = Sampler::new(StrengthField { seed, ..field() });
            for i in 0..20 {
                all.push(s.factor([i as f32 * 0.5, 0.3, -0.2]));
            }
        }
        all.sort_by(f64::total_cmp);
        for q in [0.1, 0.25, 0.5, 0.75, 0.9] {
            let w = all[(q * all.len() as f64) as usize];
            let f = 1.0 - 2f64.powf(-w.powf(m));
            assert!((f - q).abs() < 0.03, "quantile {q}: w {w:.4}, Weibull CDF there {f:.4}");
        }
    }

    /// Correlation: points much closer than ℓ see nearly the same g, points several ℓ apart
    /// unrelated ones; the sample correlation follows exp(−r²/2ℓ²).
    #[test]
    fn correlation_follows_the_length() {
        let l = 0.02f32;
        for (r, want) in [(0.25 * l, (-0.03125f64).exp()), (l, (-0.5f64).exp()), (3.0 * l, (-4.5f64).exp())] {
            let (mut sab, mut saa, mut sbb) = (0.0, 0.0, 0.0);
            for seed in 0..400u64 {
                let s = Sampler::new(StrengthField { seed, ..field() });
                let (a, b) = (s.gaussian([0.0, 0.0, 0.0]), s.gaussian([r, 0.0, 0.0]));
                sab += a * b;
                saa += a * a;
                sbb += b * b;
            }
            let c = sab / (saa * sbb).sqrt();
            assert!((c - want).abs() < 0.12, "r = {r}: correlation {c:.3}, expected {want:.3}");
        }
    }

    #[test]
    fn scaled_alpha0_scales_p0_and_keeps_the_median() {
        let (a0, xi) = (-0.04f32, 2.0f32);
        assert_eq!(scaled_alpha0(a0, xi, 1.0), a0);
        for w in [0.3, 2.5] {
            let a = scaled_alpha0(a0, xi, w);
            let ratio = (xi as f64 * -a as f64).sinh() / (xi as f64 * -a0 as f64).sinh();
            assert!((ratio - w).abs() < 1e-5, "w {w}: p0 ratio {ratio}");
        }
        assert_eq!(scaled_alpha0(0.1, xi, 0.5), 0.1);
        assert!((normal_cdf(0.0) - 0.5).abs() < 1e-7 && (normal_cdf(1.96) - 0.975).abs() < 1e-4);
    }
}
