//! Closed-form eigen-decomposition of a symmetric 3×3 matrix (the PCA of a neighbourhood):
//! eigenvalues by the trigonometric solution of the characteristic cubic (Smith 1961), the
//! smallest one's eigenvector as the largest cross product of two rows of `A − λI` (Kopp 2008).
//! nalgebra's `SymmetricEigen` iterates (tridiagonalise, then QR sweeps) and was a tenth of the
//! normals' time at 1M; no maintained crate offers the closed form, so this small one is tested
//! against nalgebra below.

/// Eigenvalues of the symmetric `a` in ascending order and a unit eigenvector of the smallest
/// (any unit vector of its eigenspace when it is repeated). Computed in f64.
pub fn smallest_eigen(a: [[f64; 3]; 3]) -> ([f64; 3], [f64; 3]) {
    let off = a[0][1] * a[0][1] + a[0][2] * a[0][2] + a[1][2] * a[1][2];
    let diag = [a[0][0], a[1][1], a[2][2]];
    let scale = diag.iter().map(|d| d.abs()).fold(off.sqrt(), f64::max);
    if !(scale > 0.0) || off <= 1e-30 * scale * scale {
        // Diagonal (or zero, or not finite): the axes are the eigenvectors.
        let mut order = [0usize, 1, 2];
        order.sort_by(|&i, &j| diag[i].total_cmp(&diag[j]));
        let mut v = [0.0; 3];
        v[order[0]] = 1.0;
        return (order.map(|i| diag[i]), v);
    }
    let q = (diag[0] + diag[1] + diag[2]) / 3.0;
    let p2 = (diag[0] - q).powi(2) + (diag[1] - q).powi(2) + (diag[2] - q).powi(2) + 2.0 * off;
    let p = (p2 / 6.0).sqrt();
    let b = |i: usize, j: usize| (a[i][j] - if i == j { q } else { 0.0 }) / p;
    let det = b(0, 0) * (b(1, 1) * b(2, 2) - b(1, 2) * b(1, 2)) - b(0, 1) * (b(0, 1) * b(2, 2) - b(1, 2) * b(0, 2))
        + b(0, 2) * (b(0, 1) * b(1, 2) - b(1, 1) * b(0, 2));
    let phi = (0.5 * det).clamp(-1.0, 1.0).acos() / 3.0;
    let largest = q + 2.0 * p * phi.cos();
    let smallest = q + 2.0 * p * (phi + 2.0 * std::f64::consts::FRAC_PI_3).cos();
    let middle = 3.0 * q - largest - smallest;
    let values = [smallest, middle.clamp(smallest, largest), largest];
    let v = null_vector(a, smallest).or_else(|| null_vector(a, largest).map(perpendicular)).unwrap_or([0.0, 0.0, 1.0]);
    (values, v)
}

/// A unit vector `v` with `(a − λI) v ≈ 0` when that matrix has rank 2: the longest cross
/// product of two of its rows. `None` when every cross product vanishes (λ is repeated).
fn null_vector(a: [[f64; 3]; 3], lambda: f64) -> Option<[f64; 3]> {
    let mut m = a;
    for i in 0..3 {
        m[i][i] -= lambda;
    }
    let cross =
        |u: [f64; 3], w: [f64; 3]| [u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]];
    let norm2 = |v: [f64; 3]| v[0] * v[0] + v[1] * v[1] + v[2] * v[2];
    let candidates = [cross(m[0], m[1]), cross(m[0], m[2]), cross(m[1], m[2])];
    let best = candidates.into_iter().max_by(|x, y| norm2(*x).total_cmp(&norm2(*y)))?;
    let rows: f64 = m.iter().map(|r| norm2(*r)).sum();
    let n2 = norm2(best);
    (n2 > 1e-20 * rows * rows && n2.is_finite()).then(|| best.map(|x| x / n2.sqrt()))
}

/// A unit vector perpendicular to the unit `d`.
fn perpendicular(d: [f64; 3]) -> [f64; 3] {
    let t = if d[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
    let c = [d[1] * t[2] - d[2] * t[1], d[2] * t[0] - d[0] * t[2], d[0] * t[1] - d[1] * t[0]];
    let n = (c[0] * c[0] + c[1] * c[1] + c[2] * c[2]).sqrt();
    c.map(|x| x / n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Matrix3, SymmetricEigen};
    use rand::{Rng, SeedableRng};

    fn check(a: [[f64; 3]; 3]) {
        let (values, v) = smallest_eigen(a);
        let m = Matrix3::from_fn(|i, j| a[i][j]);
        let eig = SymmetricEigen::new(m);
        let mut want: Vec<f64> = eig.eigenvalues.iter().copied().collect();
        want.sort_by(f64::total_cmp);
        let size = want.iter().fold(1e-300f64, |s, x| s.max(x.abs()));
        for (got, w) in values.iter().zip(&want) {
            assert!((got - w).abs() <= 1e-7 * size, "{a:?}: {values:?} vs {want:?}");
        }
        // A unit eigenvector: A v = λ v.
        let vv = nalgebra::Vector3::from(v);
        assert!((vv.norm() - 1.0).abs() < 1e-12);
        let residual = (m * vv - vv * values[0]).norm();
        assert!(residual <= 1e-7 * size, "{a:?}: residual {residual}");
    }

    /// Random covariances of flat, elongated and round point sets, repeated and zero
    /// eigenvalues, against nalgebra's iterative solver.
    #[test]
    fn matches_nalgebra_on_random_and_degenerate_matrices() {
        let mut rng = rand_pcg::Pcg64::seed_from_u64(3);
        for _ in 0..2000 {
            let r = nalgebra::Rotation3::from_scaled_axis(nalgebra::Vector3::new(
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
                rng.random_range(-3.0..3.0),
            ));
            let e = [rng.random_range(0.0..1e-3), rng.random_range(0.0..1.0), rng.random_range(0.5..2.0)];
            let m = r.matrix() * Matrix3::from_diagonal(&nalgebra::Vector3::from(e)) * r.matrix().transpose();
            check(std::array::from_fn(|i| std::array::from_fn(|j| m[(i, j)])));
        }
        check([[2.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 3.0]]);
        check([[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]]);
        check([[0.0; 3]; 3]);
        // A repeated smallest eigenvalue (a line of points): any vector of the plane.
        check([[1.0, 1.0, 0.0], [1.0, 1.0, 0.0], [0.0, 0.0, 0.0]]);
        // A repeated largest one (a flat disc): the axis.
        let (values, v) = smallest_eigen([[1.0, 0.0, 0.0], [0.0, 0.5, 0.5], [0.0, 0.5, 0.5]]);
        assert!(values[0].abs() < 1e-12 && (v[1] + v[2]).abs() < 1e-9 && v[0].abs() < 1e-9, "{v:?}");
    }
}
