// Constitutive models: Kirchhoff stress τ = P Fᵀ from the elastic F, and the plastic
// projections applied to the trial F after each G2P. Per-particle material parameters come from
// the material table.

//#include "svd3.wgsl"
//#include "nacc.wgsl"

struct Plastic {
    f: mat3x3<f32>,
    state: f32,
}

fn identity3() -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
}

/// Kirchhoff stress of the elastic deformation gradient.
fn kirchhoff(f: mat3x3<f32>, mat: Material) -> mat3x3<f32> {
    let mu = mat.elastic.x;
    let lambda = mat.elastic.y;
    let kappa = mat.elastic.z;
    let model = mat.kind.x;
    let j = determinant(f);
    switch model {
        case MODEL_NEO_HOOKEAN: {
            return mu * (f * transpose(f) - identity3()) + lambda * log(max(j, 1.0e-20)) * identity3();
        }
        case MODEL_NACC: {
            // CD-MPM's energy: μ/2 (tr(J^{-2/3} F Fᵀ) - 3) + κ/2 ((J² - 1)/2 - ln J)
            let b = f * transpose(f);
            let bbar = pow(max(j, 1.0e-20), -2.0 / 3.0) * b;
            let tr = bbar[0][0] + bbar[1][1] + bbar[2][2];
            return mu * (bbar - (tr / 3.0) * identity3()) + 0.5 * kappa * (j * j - 1.0) * identity3();
        }
        case MODEL_DRUCKER_PRAGER: {
            // St. Venant-Kirchhoff on the Hencky strain (Klár et al. 2016)
            let svd = svd3(f);
            let sig = max(abs(svd.sigma), vec3<f32>(1.0e-20));
            let eps = log(sig);
            let tau_diag = 2.0 * mu * eps + lambda * (eps.x + eps.y + eps.z);
            return svd.u * diag3(tau_diag) * transpose(svd.u);
        }
        case MODEL_FLUID: {
            // weakly compressible: pressure only
            return kappa * j * (j - 1.0) * identity3();
        }
        default: {
            // fixed-corotated (jelly) and rigid (very stiff fixed-corotated)
            let r = polar_rotation(f);
            return 2.0 * mu * (f - r) * transpose(f) + lambda * (j - 1.0) * j * identity3();
        }
    }
}

/// NACC: trial (p, q) from the elastic F's singular values, return map, compose F back,
/// harden α ← α + ln(J_tr / J_new).
fn plastic_nacc(f_tr: mat3x3<f32>, alpha: f32, mat: Material) -> Plastic {
    let mu = mat.elastic.x;
    let kappa = mat.elastic.z;
    let beta = mat.nacc.y;
    let xi = mat.nacc.z;
    let m = mat.nacc.w;
    let svd = svd3(f_tr);
    let sig = svd.sigma;
    let j_tr = sig.x * sig.y * sig.z;
    let b_hat = sig * sig;
    let jm23 = pow(max(abs(j_tr), 1.0e-20), -2.0 / 3.0);
    let bbar = jm23 * b_hat;
    let tr_bbar = bbar.x + bbar.y + bbar.z;
    let dev = bbar - vec3<f32>(tr_bbar / 3.0);
    let s_tr = mu * dev;
    let q_tr = sqrt(1.5) * length(s_tr);
    let p_tr = -0.5 * kappa * (j_tr * j_tr - 1.0);
    let p0 = kappa * sinh(xi * max(-alpha, 0.0));
    let pr = nacc_project(p_tr, q_tr, p0, beta, m, mat.extra.x, mat.kind.y);
    if pr.case_ == CASE_ELASTIC {
        return Plastic(f_tr, alpha);
    }
    let j_new = sqrt(max(1.0 - 2.0 * pr.p / kappa, 1.0e-12));
    var dev_new = vec3<f32>(0.0);
    if q_tr > 0.0 {
        dev_new = dev * (pr.q / q_tr);
    }
    let bbar_new = max(dev_new + vec3<f32>(tr_bbar / 3.0), vec3<f32>(1.0e-20));
    let sig_new = pow(j_new, 1.0 / 3.0) * sqrt(bbar_new);
    let alpha_new = alpha + log(max(j_tr, 1.0e-20) / j_new);
    return Plastic(compose(svd, sig_new), alpha_new);
}

/// Drucker-Prager sand on the Hencky strain (Klár et al. 2016), with volume correction in `state`.
fn plastic_drucker_prager(f_tr: mat3x3<f32>, state: f32, mat: Material) -> Plastic {
    let mu = mat.elastic.x;
    let lambda = mat.elastic.y;
    let friction = mat.extra.y;
    let svd = svd3(f_tr);
    let sig = max(abs(svd.sigma), vec3<f32>(1.0e-20));
    var eps = log(sig);
    let tr = eps.x + eps.y + eps.z;
    let eps_hat = eps - vec3<f32>(tr / 3.0);
    let norm_hat = length(eps_hat);
    if tr >= 0.0 {
        // tension: the sand separates, elastic strain goes to zero
        return Plastic(compose(svd, vec3<f32>(1.0)), state + tr);
    }
    let dgamma = norm_hat + (3.0 * lambda + 2.0 * mu) / (2.0 * mu) * tr * friction;
    if dgamma <= 0.0 || norm_hat == 0.0 {
        return Plastic(f_tr, state);
    }
    eps = eps - dgamma * eps_hat / norm_hat;
    return Plastic(compose(svd, exp(eps)), state);
}

/// Plastic projection of the trial F for models that have one; the rest pass through.
fn plasticity(f_tr: mat3x3<f32>, state: f32, mat: Material) -> Plastic {
    switch mat.kind.x {
        case MODEL_NACC: {
            return plastic_nacc(f_tr, state, mat);
        }
        case MODEL_DRUCKER_PRAGER: {
            return plastic_drucker_prager(f_tr, state, mat);
        }
        case MODEL_FLUID: {
            // keep only the volume change: F = J^{1/3} I
            let j = determinant(f_tr);
            return Plastic(pow(max(j, 1.0e-20), 1.0 / 3.0) * identity3(), state);
        }
        default: {
            return Plastic(f_tr, state);
        }
    }
}
