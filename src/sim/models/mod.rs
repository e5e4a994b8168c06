//! Constitutive models, per particle: plasticity projection of the trial elastic F and the
//! Kirchhoff stress τ = P Fᵀ that MLS-MPM scatters. All isotropic, so everything happens on the
//! singular values of F (F = U Σ Vᵀ, U and V proper rotations) and τ = U diag(τ_i) Uᵀ.

pub mod lanes;
pub mod lanes_update;
pub mod nacc;
pub mod svd;

use nalgebra::{Matrix3, Vector3};

use crate::sim::params::MaterialParams;
use crate::sim::params::ModelKind;

/// Smallest singular value kept, so log strains and J stay finite under near-collapse.
pub const SIGMA_MIN: f32 = 1e-4;

/// SVD with U, V proper rotations (the sign of the smallest singular value absorbs reflections).
pub fn svd3(f: &Matrix3<f32>) -> (Matrix3<f32>, Vector3<f32>, Matrix3<f32>) {
    svd::svd3_fast(f)
}

/// Result of the constitutive update of one particle.
pub struct Update {
    /// Elastic F after plasticity.
    pub f: Matrix3<f32>,
    /// Kirchhoff stress τ = P Fᵀ.
    pub tau: Matrix3<f32>,
    /// det F after plasticity.
    pub j: f32,
    /// Elastic energy density ψ of the new F (J/m³), from the principal values the update already
    /// has, so the per-substep energy guard costs no second SVD.
    pub psi: f64,
}

fn from_principal(u: &Matrix3<f32>, d: &Vector3<f32>) -> Matrix3<f32> {
    u * Matrix3::from_diagonal(d) * u.transpose()
}

/// Applies the material's plasticity to the trial F (updating `plastic`) and returns the new F
/// and its Kirchhoff stress.
pub fn update(mat: &MaterialParams, f_trial: &Matrix3<f32>, plastic: &mut f32) -> Update {
    let mu = mat.mu;
    let lambda = mat.lambda;
    match mat.model {
        ModelKind::Fluid => {
            // Only volume matters; F is reset to J^{1/3} I so no shear stress ever builds up.
            let j = f_trial.determinant().max(SIGMA_MIN * SIGMA_MIN * SIGMA_MIN);
            let tau = mat.bulk * (j - 1.0) * j;
            let psi = 0.5 * mat.bulk as f64 * (j as f64 - 1.0).powi(2);
            Update { f: Matrix3::identity() * j.cbrt(), tau: Matrix3::identity() * tau, j, psi }
        }
        ModelKind::FixedCorotated | ModelKind::Rigid => {
            let (u, s, v) = svd3(f_trial);
            let j = s.x * s.y * s.z;
            let d = s.map(|si| 2.0 * mu * (si - 1.0) * si + lambda * (j - 1.0) * j);
            let _ = v;
            let psi = principal_energy_density(mat, &s.map(|x| x as f64));
            Update { f: *f_trial, tau: from_principal(&u, &d), j, psi }
        }
        ModelKind::NeoHookean => {
            let (u, s, _) = svd3(f_trial);
            let j = (s.x * s.y * s.z).max(SIGMA_MIN * SIGMA_MIN * SIGMA_MIN);
            let lnj = j.ln();
            let d = s.map(|si| mu * (si * si - 1.0) + lambda * lnj);
            let psi = principal_energy_density(mat, &s.map(|x| x as f64));
            Update { f: *f_trial, tau: from_principal(&u, &d), j, psi }
        }
        ModelKind::DruckerPrager => {
            let (u, s, v) = svd3(f_trial);
            let mut eps = s.map(|si| si.max(SIGMA_MIN).ln());
            let tr = eps.sum();
            if tr >= 0.0 {
                // Tension: sand carries none, the particle returns to the cone's tip.
                *plastic += tr;
                eps = Vector3::zeros();
            } else {
                let hat = eps - Vector3::repeat(tr / 3.0);
                let n = hat.norm();
                let dg = n + (3.0 * lambda + 2.0 * mu) / (2.0 * mu) * tr * mat.dp_alpha;
                if dg > 0.0 && n > 0.0 {
                    eps -= hat * (dg / n);
                }
            }
            let sig = eps.map(f32::exp);
            let f = u * Matrix3::from_diagonal(&sig) * v.transpose();
            let tr = eps.sum();
            let d = eps.map(|e| 2.0 * mu * e + lambda * tr);
            let psi = log_strain_energy_density(mat, &eps.map(|e| e as f64));
            Update { f, tau: from_principal(&u, &d), j: sig.x * sig.y * sig.z, psi }
        }
        ModelKind::Nacc => {
            let (u, s, v) = svd3(f_trial);
            let mut eps = s.map(|si| si.max(SIGMA_MIN).ln());
            let kappa = mat.bulk as f64;
            let tr = eps.sum() as f64;
            let j_tr = tr.exp();
            let dev = eps - Vector3::repeat((tr / 3.0) as f32);
            let n = dev.norm() as f64;
            let p_tr = nacc::p_from_j(j_tr, kappa);
            let q_tr = 1.5f64.sqrt() * 2.0 * mu as f64 * n;
            let p0 = nacc::p0_from_alpha(kappa, mat.xi as f64, *plastic as f64);
            let (p, q, case) =
                nacc::project_with(mat.return_map, p_tr, q_tr, p0, mat.beta as f64, mat.m as f64, mat.k as f64);
            let mut f = *f_trial;
            if case != nacc::Case::Elastic {
                let j_new = nacc::j_from_p(p, kappa);
                *plastic = nacc::harden(*plastic as f64, j_tr, j_new, mat.softening_scale as f64) as f32;
                let scale = if q_tr > 0.0 { (q / q_tr) as f32 } else { 0.0 };
                eps = dev * scale + Vector3::repeat((j_new.ln() / 3.0) as f32);
                let sig = eps.map(f32::exp);
                f = u * Matrix3::from_diagonal(&sig) * v.transpose();
            }
            let tr = eps.sum();
            let j = tr.exp();
            let dev = eps - Vector3::repeat(tr / 3.0);
            let vol = 0.5 * mat.bulk * (j * j - 1.0);
            let d = dev.map(|e| 2.0 * mu * e + vol);
            let psi = log_strain_energy_density(mat, &eps.map(|e| e as f64));
            Update { f, tau: from_principal(&u, &d), j, psi }
        }
    }
}

/// Elastic energy density ψ(F) per reference volume (J/m³), matching the stresses of [`update`].
pub fn energy_density(mat: &MaterialParams, f: &Matrix3<f32>) -> f64 {
    match mat.model {
        ModelKind::Fluid => {
            let j = f.determinant() as f64;
            0.5 * mat.bulk as f64 * (j - 1.0).powi(2)
        }
        _ => {
            let (_, s, _) = svd3(f);
            principal_energy_density(mat, &s.map(|x| x as f64))
        }
    }
}

/// ψ from the singular values of F (every model but the fluid, whose ψ depends on J alone).
#[inline]
pub(crate) fn principal_energy_density(mat: &MaterialParams, s: &Vector3<f64>) -> f64 {
    let mu = mat.mu as f64;
    let lambda = mat.lambda as f64;
    let j = s.x * s.y * s.z;
    match mat.model {
        ModelKind::FixedCorotated | ModelKind::Rigid => {
            mu * s.map(|x| (x - 1.0).powi(2)).sum() + 0.5 * lambda * (j - 1.0).powi(2)
        }
        ModelKind::NeoHookean => {
            let lnj = j.max(1e-12).ln();
            0.5 * mu * (s.map(|x| x * x).sum() - 3.0) - mu * lnj + 0.5 * lambda * lnj * lnj
        }
        ModelKind::Fluid => 0.5 * mat.bulk as f64 * (j - 1.0).powi(2),
        ModelKind::DruckerPrager | ModelKind::Nacc => {
            log_strain_energy_density(mat, &s.map(|x| x.max(SIGMA_MIN as f64).ln()))
        }
    }
}

/// ψ from the principal log strains (Drucker–Prager's Hencky energy, NACC's split energy).
fn log_strain_energy_density(mat: &MaterialParams, e: &Vector3<f64>) -> f64 {
    let mu = mat.mu as f64;
    let tr = e.sum();
    match mat.model {
        ModelKind::DruckerPrager => mu * e.norm_squared() + 0.5 * mat.lambda as f64 * tr * tr,
        _ => {
            let dev = e - Vector3::repeat(tr / 3.0);
            // (J² − 1 − 2 ln J)/4 with J = e^tr, via exp_m1 so small strains keep their digits.
            let jm1 = (2.0 * tr).exp_m1();
            mu * dev.norm_squared() + 0.25 * mat.bulk as f64 * (jm1 - 2.0 * tr)
        }
    }
}

/// Polar rotation R = U Vᵀ of F as a unit quaternion [w, x, y, z].
pub fn polar_quaternion(f: &Matrix3<f32>) -> [f32; 4] {
    let (u, _, v) = svd3(f);
    let r = u * v.transpose();
    let rot = nalgebra::Rotation3::from_matrix_unchecked(r);
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&rot);
    [q.w, q.i, q.j, q.k]
}
