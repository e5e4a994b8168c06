//! The total deformation gradient F = F^E F^P, for scenes that deform their Gaussians by it
//! (`[render] deform = "total"`, paper eq. A10 read with F rather than F^E). The solvers keep only
//! F^E, which plasticity projects every substep; this integrates F with the update P2G gives F^E
//! before the projection, `F ← (I + Δt C) F`, using the C of the previous G2P. Only scenes that
//! ask for it pay for it (36 bytes and 45 flops per particle-substep). The GPU twin is
//! `shaders/total_deformation.wgsl`, with the same operation order.

use rayon::prelude::*;

/// `(I + dt c) f`, row-major, summed in the WGSL kernel's order.
pub fn step(f: &[f32; 9], c: &[f32; 9], dt: f32) -> [f32; 9] {
    let mut a = c.map(|v| v * dt);
    a[0] += 1.0;
    a[4] += 1.0;
    a[8] += 1.0;
    std::array::from_fn(|e| {
        let (r, k) = (e / 3, e % 3);
        a[r * 3] * f[k] + a[r * 3 + 1] * f[3 + k] + a[r * 3 + 2] * f[6 + k]
    })
}

/// Advances every particle's total F by one substep of `dt` with its affine matrix `c`.
/// Particles frozen outside the domain have `c = 0` and keep their F.
pub fn advance(total: &mut [[f32; 9]], c: &[[f32; 9]], dt: f32) {
    total.par_iter_mut().zip(c.par_iter()).for_each(|(f, c)| *f = step(f, c, dt));
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::sim::state::IDENTITY;
    use nalgebra::Matrix3;

    fn integrate(c: [f32; 9], t: f32, steps: u32) -> Matrix3<f64> {
        let mut f = [IDENTITY];
        for _ in 0..steps {
            advance(&mut f, &[c], t / steps as f32);
        }
        Matrix3::from_row_slice(&f[0]).cast::<f64>()
    }

    /// A constant velocity gradient L deforms by exp(t L): forward Euler converges to it at
    /// first order, and a simple shear (L nilpotent) is exact at any step.
    #[test]
    fn a_constant_velocity_gradient_gives_its_exponential_at_first_order() {
        let l = [0.3, 0.1, 0.0, -0.2, -0.1, 0.05, 0.0, 0.2, 0.4];
        let exact = (Matrix3::from_row_slice(&l).cast::<f64>() * 1.5).exp();
        let err = |steps| (integrate(l, 1.5, steps) - exact).norm();
        let (coarse, fine) = (err(200), err(400));
        let order = (coarse / fine).log2();
        assert!((0.9..1.1).contains(&order), "order {order} (errors {coarse:e}, {fine:e})");
        let shear = [0.0, 0.8, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let f = integrate(shear, 2.0, 7);
        assert!((f[(0, 1)] - 1.6).abs() < 1e-6 && (f - Matrix3::identity()).norm() - 1.6 < 1e-6, "{f}");
    }

    #[test]
    fn no_velocity_gradient_keeps_f() {
        let f = [1.2, 0.1, 0.0, 0.0, 0.9, 0.3, -0.1, 0.0, 1.1];
        assert_eq!(step(&f, &[0.0; 9], 1e-3), f);
    }
}
