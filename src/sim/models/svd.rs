//! Fast 3×3 SVD for the particle loop: cyclic Jacobi on FᵀF for V, then Gram–Schmidt on F V
//! for U (McAdams et al. 2011's structure, written here without their quaternion tricks).
//! Returns U, V proper rotations and σ sorted by magnitude, descending, with a reflection carried
//! by the sign of σ₃ — the convention the constitutive models use. nalgebra's general SVD is
//! accurate but about 4× slower and dominated the substep; the test below checks this one
//! against it.

use nalgebra::{Matrix3, Vector3};

pub(crate) const SWEEPS: usize = 4;
/// A plane counts as diagonal when |a_pq| ≤ this × (|a_pp| + |a_qq|).
pub(crate) const JACOBI_SKIP: f32 = 1e-7;
/// Sweeps stop once the off-diagonal sum of squares ≤ this × the diagonal's.
pub(crate) const SWEEP_DONE: f32 = 1e-13;

/// One Jacobi rotation zeroing a[p][q] of the symmetric `a`, accumulated into `v`.
#[inline(always)]
fn rotate(a: &mut [[f32; 3]; 3], v: &mut Matrix3<f32>, p: usize, q: usize) {
    let apq = a[p][q];
    // Already diagonal to f32 precision in this plane.
    if apq.abs() <= JACOBI_SKIP * (a[p][p].abs() + a[q][q].abs()) || apq.abs() <= 1e-30 {
        return;
    }
    let theta = (a[q][q] - a[p][p]) / (2.0 * apq);
    let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
    let c = 1.0 / (t * t + 1.0).sqrt();
    let s = t * c;
    // A ← Jᵀ A J with J the rotation in the (p, q) plane.
    for k in 0..3 {
        let akp = a[k][p];
        let akq = a[k][q];
        a[k][p] = c * akp - s * akq;
        a[k][q] = s * akp + c * akq;
    }
    for k in 0..3 {
        let apk = a[p][k];
        let aqk = a[q][k];
        a[p][k] = c * apk - s * aqk;
        a[q][k] = s * apk + c * aqk;
    }
    for k in 0..3 {
        let vkp = v[(k, p)];
        let vkq = v[(k, q)];
        v[(k, p)] = c * vkp - s * vkq;
        v[(k, q)] = s * vkp + c * vkq;
    }
}

/// SVD F = U diag(σ) Vᵀ with U, V rotations.
pub fn svd3_fast(f: &Matrix3<f32>) -> (Matrix3<f32>, Vector3<f32>, Matrix3<f32>) {
    let ata = f.transpose() * f;
    let mut a = [[0.0f32; 3]; 3];
    for r in 0..3 {
        for c in 0..3 {
            a[r][c] = ata[(r, c)];
        }
    }
    let mut v = Matrix3::<f32>::identity();
    for _ in 0..SWEEPS {
        let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
        let diag = a[0][0] * a[0][0] + a[1][1] * a[1][1] + a[2][2] * a[2][2];
        if off <= SWEEP_DONE * diag {
            break;
        }
        rotate(&mut a, &mut v, 0, 1);
        rotate(&mut a, &mut v, 0, 2);
        rotate(&mut a, &mut v, 1, 2);
    }
    let mut b = f * v;
    // Sort columns by norm, descending; each swap negates a column to keep det V = +1.
    let mut n = [b.column(0).norm_squared(), b.column(1).norm_squared(), b.column(2).norm_squared()];
    let swap = |b: &mut Matrix3<f32>, v: &mut Matrix3<f32>, n: &mut [f32; 3], i: usize, j: usize| {
        b.swap_columns(i, j);
        v.swap_columns(i, j);
        n.swap(i, j);
        for r in 0..3 {
            b[(r, j)] = -b[(r, j)];
            v[(r, j)] = -v[(r, j)];
        }
    };
    if n[0] < n[1] {
        swap(&mut b, &mut v, &mut n, 0, 1);
    }
    if n[0] < n[2] {
        swap(&mut b, &mut v, &mut n, 0, 2);
    }
    if n[1] < n[2] {
        swap(&mut b, &mut v, &mut n, 1, 2);
    }
    // Gram–Schmidt: B's columns are orthogonal up to rounding, so this is well conditioned.
    let b1: Vector3<f32> = b.column(0).into();
    let b2: Vector3<f32> = b.column(1).into();
    let b3: Vector3<f32> = b.column(2).into();
    let s1 = b1.norm();
    let u1 = if s1 > 1e-20 { b1 / s1 } else { Vector3::x() };
    let r2 = b2 - u1 * u1.dot(&b2);
    let r2n = r2.norm();
    let u2 = if r2n > 1e-20 * s1.max(1e-20) {
        r2 / r2n
    } else {
        // Any unit vector orthogonal to u1.
        let t = if u1.x.abs() < 0.9 { Vector3::x() } else { Vector3::y() };
        let o = t - u1 * u1.dot(&t);
        o / o.norm()
    };
    let u3 = u1.cross(&u2);
    let u = Matrix3::from_columns(&[u1, u2, u3]);
    let sigma = Vector3::new(s1, u2.dot(&b2), u3.dot(&b3));
    (u, sigma, v)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn check(f: &Matrix3<f32>) {
        let (u, s, v) = svd3_fast(f);
        let rec = u * Matrix3::from_diagonal(&s) * v.transpose();
        let scale = f.norm().max(1e-6);
        assert!((rec - f).norm() / scale < 2e-5, "reconstruction {} of {f}", (rec - f).norm() / scale);
        for m in [u, v] {
            assert!((m.transpose() * m - Matrix3::identity()).norm() < 1e-5);
            assert!((m.determinant() - 1.0).abs() < 1e-5);
        }
        let mut reference: Vec<f32> = f.svd(false, false).singular_values.iter().copied().collect();
        reference.sort_by(|a, b| b.total_cmp(a));
        for i in 0..3 {
            assert!((s[i].abs() - reference[i]).abs() < 2e-5 * scale, "σ {s} vs {reference:?}");
        }
        assert!(s[0] >= s[1] && s[1] >= s[2].abs() - 1e-6 * scale);
        assert_eq!(s[2] < 0.0 && s[2].abs() > 1e-4 * scale, f.determinant() < 0.0 && s[2].abs() > 1e-4 * scale);
    }

    #[test]
    fn matches_nalgebra_on_random_near_singular_and_inverted_matrices() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(7);
        check(&Matrix3::identity());
        check(&Matrix3::from_diagonal(&Vector3::new(2.0, 2.0, 2.0)));
        check(&Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, 0.5)));
        check(&Matrix3::zeros());
        for i in 0..20000 {
            let mut f = Matrix3::<f32>::from_fn(|_, _| rng.random_range(-1.0..1.0));
            if i % 3 == 0 {
                // Near a deformation gradient: identity plus a small perturbation.
                f = Matrix3::identity() + f * 0.05;
            }
            if i % 7 == 0 {
                // Nearly rank deficient.
                let c: Vector3<f32> = f.column(0).into();
                f.set_column(2, &(c * 0.5 + f.column(1) * 1e-4));
            }
            check(&f);
        }
    }
}
