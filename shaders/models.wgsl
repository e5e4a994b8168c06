// Constitutive models, per particle, as the CPU's `sim::models::update`: the plastic projection
// of the trial F (updating the plastic state) and the Kirchhoff stress τ = P Fᵀ. All isotropic,
// so everything happens on the singular values (F = U Σ Vᵀ, τ = U diag(τ_i) Uᵀ).

//#include "svd3.wgsl"
//#include "nacc.wgsl"

// Model codes: `ModelKind::code` on the host (checked by src/sim/gpu/shared_constants.rs)
const MODEL_FIXED_COROTATED: u32 = 0u;
const MODEL_NEO_HOOKEAN: u32 = 1u;
const MODEL_NACC: u32 = 2u;
const MODEL_DRUCKER_PRAGER: u32 = 3u;
const MODEL_FLUID: u32 = 4u;
const MODEL_RIGID: u32 = 5u;

struct Update {
    f: mat3x3<f32>,
    tau: mat3x3<f32>,
    j: f32,
    plastic: f32,
    // elastic energy density ψ(F) of the new F (J/m³), as the CPU's `models::energy_density`
    psi: f32,
}

/// e^x − 1 keeping small strains' digits (the CPU uses exp_m1).
fn exp_m1(x: f32) -> f32 {
    if abs(x) < 1.0e-3 {
        return x * (1.0 + x * (0.5 + x / 6.0));
    }
    return exp(x) - 1.0;
}

/// ψ from the principal log strains: Drucker–Prager's Hencky energy, NACC's split energy.
fn log_strain_energy(mat: Material, eps: vec3<f32>) -> f32 {
    let mu = mat.elastic.x;
    let tr = eps.x + eps.y + eps.z;
    if mat.kind.x == MODEL_DRUCKER_PRAGER {
        return mu * dot(eps, eps) + 0.5 * mat.elastic.y * tr * tr;
    }
    let dev = eps - vec3<f32>(tr / 3.0);
    return mu * dot(dev, dev) + 0.25 * mat.elastic.z * (exp_m1(2.0 * tr) - 2.0 * tr);
}

fn identity3() -> mat3x3<f32> {
    return mat3x3<f32>(vec3<f32>(1.0, 0.0, 0.0), vec3<f32>(0.0, 1.0, 0.0), vec3<f32>(0.0, 0.0, 1.0));
}

/// U diag(d) Uᵀ
fn from_principal(u: mat3x3<f32>, d: vec3<f32>) -> mat3x3<f32> {
    return u * diag3(d) * transpose(u);
}

fn update_nacc(mat: Material, f_tr: mat3x3<f32>, alpha: f32) -> Update {
    let mu = mat.elastic.x;
    let kappa = mat.elastic.z;
    let svd = svd3(f_tr);
    var eps = log(max(svd.sigma, vec3<f32>(SIGMA_MIN)));
    let tr = eps.x + eps.y + eps.z;
    let j_tr = exp(tr);
    let dev = eps - vec3<f32>(tr / 3.0);
    let n = length(dev);
    let p_tr = 0.5 * kappa * (1.0 - j_tr * j_tr);
    let q_tr = sqrt(1.5) * 2.0 * mu * n;
    let p0 = kappa * sinh(mat.nacc.z * max(-alpha, 0.0));
    let pr = nacc_project(p_tr, q_tr, p0, mat.nacc.y, mat.nacc.w, mat.extra.x, mat.kind.y);
    var f = f_tr;
    var alpha_new = alpha;
    if pr.case_ != CASE_ELASTIC {
        let j_new = sqrt(max(1.0 - 2.0 * pr.p / kappa, 1.0e-12));
        // A crack band scales softening (α-raising) increments by dx/ℓ (`extra.z`, 1 without).
        let d_alpha = log(j_tr / j_new);
        alpha_new = alpha + select(d_alpha, d_alpha * mat.extra.z, d_alpha > 0.0);
        let scale = select(0.0, pr.q / q_tr, q_tr > 0.0);
        eps = dev * scale + vec3<f32>(log(j_new) / 3.0);
        f = compose(svd, exp(eps));
    }
    let tr2 = eps.x + eps.y + eps.z;
    let j = exp(tr2);
    let dev2 = eps - vec3<f32>(tr2 / 3.0);
    let vol = 0.5 * kappa * (j * j - 1.0);
    return Update(f, from_principal(svd.u, 2.0 * mu * dev2 + vec3<f32>(vol)), j, alpha_new, log_strain_energy(mat, eps));
}

fn update_drucker_prager(mat: Material, f_tr: mat3x3<f32>, state: f32) -> Update {
    let mu = mat.elastic.x;
    let lambda = mat.elastic.y;
    let svd = svd3(f_tr);
    var eps = log(max(svd.sigma, vec3<f32>(SIGMA_MIN)));
    let tr = eps.x + eps.y + eps.z;
    var state_new = state;
    if tr >= 0.0 {
        // tension: sand carries none, the particle returns to the cone's tip
        state_new = state + tr;
        eps = vec3<f32>(0.0);
    } else {
        let hat = eps - vec3<f32>(tr / 3.0);
        let n = length(hat);
        let dg = n + (3.0 * lambda + 2.0 * mu) / (2.0 * mu) * tr * mat.extra.y;
        if dg > 0.0 && n > 0.0 {
            eps = eps - hat * (dg / n);
        }
    }
    let sig = exp(eps);
    let tr2 = eps.x + eps.y + eps.z;
    let d = 2.0 * mu * eps + vec3<f32>(lambda * tr2);
    let psi = log_strain_energy(mat, eps);
    return Update(compose(svd, sig), from_principal(svd.u, d), sig.x * sig.y * sig.z, state_new, psi);
}

/// Applies the material's plasticity to the trial F and returns the new F, its stress and det.
fn constitutive_update(mat: Material, f_tr: mat3x3<f32>, plastic: f32) -> Update {
    let mu = mat.elastic.x;
    let lambda = mat.elastic.y;
    switch mat.kind.x {
        case MODEL_FLUID: {
            // only volume matters; F is reset to J^{1/3} I so no shear stress builds up
            let j = max(determinant(f_tr), SIGMA_MIN * SIGMA_MIN * SIGMA_MIN);
            let tau = mat.elastic.z * (j - 1.0) * j;
            let psi = 0.5 * mat.elastic.z * (j - 1.0) * (j - 1.0);
            return Update(pow(j, 1.0 / 3.0) * identity3(), tau * identity3(), j, plastic, psi);
        }
        case MODEL_NEO_HOOKEAN: {
            let svd = svd3(f_tr);
            let s = svd.sigma;
            let j = max(s.x * s.y * s.z, SIGMA_MIN * SIGMA_MIN * SIGMA_MIN);
            let lnj = log(j);
            let d = mu * (s * s - vec3<f32>(1.0)) + vec3<f32>(lambda * lnj);
            let psi = 0.5 * mu * (dot(s, s) - 3.0) - mu * lnj + 0.5 * lambda * lnj * lnj;
            return Update(f_tr, from_principal(svd.u, d), j, plastic, psi);
        }
        case MODEL_NACC: {
            return update_nacc(mat, f_tr, plastic);
        }
        case MODEL_DRUCKER_PRAGER: {
            return update_drucker_prager(mat, f_tr, plastic);
        }
        default: {
            // fixed-corotated (jelly) and rigid (a very stiff fixed-corotated solid)
            let svd = svd3(f_tr);
            let s = svd.sigma;
            let j = s.x * s.y * s.z;
            let d = 2.0 * mu * (s - vec3<f32>(1.0)) * s + vec3<f32>(lambda * (j - 1.0) * j);
            let sm1 = s - vec3<f32>(1.0);
            let psi = mu * dot(sm1, sm1) + 0.5 * lambda * (j - 1.0) * (j - 1.0);
            return Update(f_tr, from_principal(svd.u, d), j, plastic, psi);
        }
    }
}
