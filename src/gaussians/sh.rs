//! Real spherical harmonics of degree 0–3 in the 3DGS convention (the INRIA/gsplat sign and
//! ordering), so that colour = 0.5 + Σ c_k Y_k(d) matches what capture tools trained.

pub const C0: f32 = 0.282_094_8;
const C1: f32 = 0.488_602_52;
const C2: [f32; 5] = [1.092_548_4, -1.092_548_4, 0.315_391_57, -1.092_548_4, 0.546_274_2];
const C3: [f32; 7] = [-0.590_043_6, 2.890_611_4, -0.457_045_8, 0.373_176_33, -0.457_045_8, 1.445_305_7, -0.590_043_6];

/// The 16 basis values Y_0..Y_15 at the unit direction `d` (only the first (degree+1)² matter).
pub fn basis(d: [f32; 3]) -> [f32; 16] {
    let [x, y, z] = d;
    let (xx, yy, zz) = (x * x, y * y, z * z);
    let (xy, yz, xz) = (x * y, y * z, x * z);
    [
        C0,
        -C1 * y,
        C1 * z,
        -C1 * x,
        C2[0] * xy,
        C2[1] * yz,
        C2[2] * (2.0 * zz - xx - yy),
        C2[3] * xz,
        C2[4] * (xx - yy),
        C3[0] * y * (3.0 * xx - yy),
        C3[1] * xy * z,
        C3[2] * y * (4.0 * zz - xx - yy),
        C3[3] * z * (2.0 * zz - 3.0 * xx - 3.0 * yy),
        C3[4] * x * (4.0 * zz - xx - yy),
        C3[5] * z * (xx - yy),
        C3[6] * x * (xx - 3.0 * yy),
    ]
}

/// RGB radiance of one Gaussian seen from direction `d` (unit, from the camera to the
/// Gaussian), with the 3DGS +0.5 offset; not clamped.
pub fn evaluate(degree: u8, dc: [f32; 3], rest: &[f32], d: [f32; 3]) -> [f32; 3] {
    let y = basis(d);
    let mut c = [0.5 + C0 * dc[0], 0.5 + C0 * dc[1], 0.5 + C0 * dc[2]];
    let n = ((degree as usize + 1) * (degree as usize + 1)).min(16);
    for k in 1..n {
        for ch in 0..3 {
            c[ch] += y[k] * rest[(k - 1) * 3 + ch];
        }
    }
    c
}

/// Directions at which each band is sampled to build its rotation matrix (generic enough that
/// every band's basis matrix is well conditioned; see `sample_matrices_are_well_conditioned`).
const SAMPLE_DIRS: [[f32; 3]; 7] = [
    [0.953_998, 0.190_799_6, 0.286_199_4],
    [0.092_057_9, 0.920_579, -0.368_231_7],
    [-0.256_776_5, 0.427_960_8, 0.855_921_6],
    [0.706_298_6, -0.605_398_8, 0.201_799_6],
    [-0.496_138_2, -0.793_821, 0.396_910_5],
    [0.291_730_5, 0.388_974, -0.875_191_5],
    [-0.867_721_2, 0.096_413_5, -0.482_067_3],
];

/// First basis index and size of band `l` (1..=3).
const fn band(l: usize) -> (usize, usize) {
    (l * l, 2 * l + 1)
}

/// Inverse of the band's sample matrix `A[j][m] = Y_{l,m}(d_j)`, computed once.
fn inverse_sample_matrices() -> &'static [[[f32; 7]; 7]; 3] {
    static INV: std::sync::OnceLock<[[[f32; 7]; 7]; 3]> = std::sync::OnceLock::new();
    INV.get_or_init(|| {
        let mut out = [[[0f32; 7]; 7]; 3];
        for l in 1..=3 {
            let (first, n) = band(l);
            let mut a = [[0f64; 14]; 7];
            for (j, d) in SAMPLE_DIRS.iter().take(n).enumerate() {
                let y = basis(*d);
                for m in 0..n {
                    a[j][m] = y[first + m] as f64;
                }
                a[j][n + j] = 1.0;
            }
            // Gauss-Jordan with partial pivoting on [A | I].
            for col in 0..n {
                let pivot = (col..n).max_by(|&p, &q| a[p][col].abs().total_cmp(&a[q][col].abs())).unwrap_or(col);
                a.swap(col, pivot);
                let p = a[col][col];
                if p.abs() < 1e-12 {
                    continue;
                }
                for v in a[col].iter_mut().take(2 * n) {
                    *v /= p;
                }
                let pivot_row = a[col];
                for (r, row) in a.iter_mut().enumerate().take(n) {
                    if r != col {
                        let f = row[col];
                        for (v, p) in row.iter_mut().zip(&pivot_row).take(2 * n) {
                            *v -= f * p;
                        }
                    }
                }
            }
            for r in 0..n {
                for c in 0..n {
                    out[l - 1][r][c] = a[r][n + c] as f32;
                }
            }
        }
        out
    })
}

/// The linear maps that rotate SH bands 1–3 by a rotation `R`: if a Gaussian's radiance is
/// `f(d)`, after rotating the Gaussian by `R` it is `f(Rᵀ d)`, which in each band is again a
/// combination of that band's basis. The map is found exactly (up to rounding) by sampling the
/// band at 2l+1 fixed directions: `D_l = A_l⁻¹ B_l` with `B_l[j][m] = Y_{l,m}(Rᵀ d_j)`.
/// This is the Wigner-D rotation of the paper's Appendix A.2, built without Euler angles.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ShRotation {
    /// `bands[l-1][m_out][m_in]`; only the top-left (2l+1)² block is used.
    bands: [[[f32; 7]; 7]; 3],
    degree: u8,
}

impl ShRotation {
    /// The rotation of every band up to `degree` (0..=3) by the row-major rotation matrix `r`.
    pub fn new(degree: u8, r: &[[f32; 3]; 3]) -> Self {
        let inv = inverse_sample_matrices();
        let mut bands = [[[0f32; 7]; 7]; 3];
        let degree = degree.min(3);
        for l in 1..=degree as usize {
            let (first, n) = band(l);
            let mut b = [[0f32; 7]; 7];
            for (j, d) in SAMPLE_DIRS.iter().take(n).enumerate() {
                // Rᵀ d
                let rd = [
                    r[0][0] * d[0] + r[1][0] * d[1] + r[2][0] * d[2],
                    r[0][1] * d[0] + r[1][1] * d[1] + r[2][1] * d[2],
                    r[0][2] * d[0] + r[1][2] * d[1] + r[2][2] * d[2],
                ];
                let y = basis(rd);
                b[j][..n].copy_from_slice(&y[first..first + n]);
            }
            // Coefficients c' solve A c' = B c, so D = A⁻¹ B.
            let a_inv = &inv[l - 1];
            for o in 0..n {
                for i in 0..n {
                    let mut s = 0.0;
                    for j in 0..n {
                        s += a_inv[o][j] * b[j][i];
                    }
                    bands[l - 1][o][i] = s;
                }
            }
        }
        Self { bands, degree }
    }

    /// Rotates one Gaussian's rest coefficients (`[coeff][channel]`, `(degree+1)² - 1` coefficients).
    pub fn apply(&self, rest: &mut [f32]) {
        let mut tmp = [[0f32; 3]; 7];
        for l in 1..=self.degree as usize {
            let (first, n) = band(l);
            let base = (first - 1) * 3;
            if rest.len() < base + n * 3 {
                return;
            }
            let d = &self.bands[l - 1];
            for (o, t) in tmp.iter_mut().enumerate().take(n) {
                *t = [0.0; 3];
                for i in 0..n {
                    let w = d[o][i];
                    for c in 0..3 {
                        t[c] += w * rest[base + i * 3 + c];
                    }
                }
            }
            for (o, t) in tmp.iter().enumerate().take(n) {
                rest[base + o * 3..base + o * 3 + 3].copy_from_slice(t);
            }
        }
    }
}

/// Rotates one Gaussian's degree 1..=`degree` coefficients (`[coeff][channel]`) by `r`
/// (row-major), so that the rotated Gaussian seen from `R d` looks as the original from `d`.
pub fn rotate_rest(degree: u8, rest: &mut [f32], r: &[[f32; 3]; 3]) {
    if degree > 0 {
        ShRotation::new(degree, r).apply(rest);
    }
}

/// Rotates every Gaussian's coefficients by its own rotation (`rest` holds the whole cloud,
/// `rotations[i]` belongs to Gaussian `i`), in parallel.
pub fn rotate_rest_each(degree: u8, rest: &mut [f32], rotations: &[[[f32; 3]; 3]]) {
    use rayon::prelude::*;
    let per = ((degree as usize + 1).pow(2) - 1) * 3;
    if per == 0 {
        return;
    }
    rest.par_chunks_mut(per * 1024).zip(rotations.par_chunks(1024)).for_each(|(block, rots)| {
        for (g, r) in block.chunks_exact_mut(per).zip(rots) {
            ShRotation::new(degree, r).apply(g);
        }
    });
}

/// Rotates every Gaussian's coefficients by the same rotation (builds the map once).
pub fn rotate_rest_all(degree: u8, rest: &mut [f32], r: &[[f32; 3]; 3]) {
    use rayon::prelude::*;
    let per = ((degree as usize + 1).pow(2) - 1) * 3;
    if per == 0 {
        return;
    }
    let rot = ShRotation::new(degree, r);
    rest.par_chunks_mut(per * 1024).for_each(|block| block.chunks_exact_mut(per).for_each(|g| rot.apply(g)));
}

#[cfg(test)]
mod tests {
    use super::*;

    fn rotation_from_axis_angle(axis: [f32; 3], angle: f32) -> [[f32; 3]; 3] {
        let n = (axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]).sqrt();
        let [x, y, z] = [axis[0] / n, axis[1] / n, axis[2] / n];
        let (s, c) = angle.sin_cos();
        let t = 1.0 - c;
        [
            [t * x * x + c, t * x * y - s * z, t * x * z + s * y],
            [t * x * y + s * z, t * y * y + c, t * y * z - s * x],
            [t * x * z - s * y, t * y * z + s * x, t * z * z + c],
        ]
    }

    fn mul(r: &[[f32; 3]; 3], d: [f32; 3]) -> [f32; 3] {
        [0, 1, 2].map(|i| r[i][0] * d[0] + r[i][1] * d[1] + r[i][2] * d[2])
    }

    /// The rotated SH seen from R d equals the original seen from d, for every degree, many
    /// rotations and 200 directions. Tolerance 2e-5 on colours of magnitude ~1 (f32 rounding
    /// through a 7×7 solve).
    #[test]
    fn rotated_sh_matches_original_in_rotated_directions() {
        let rots = [
            rotation_from_axis_angle([0.0, 0.0, 1.0], 0.7),
            rotation_from_axis_angle([1.0, 2.0, -0.5], 2.9),
            rotation_from_axis_angle([-0.3, 0.1, 0.9], -1.3),
            rotation_from_axis_angle([1.0, 0.0, 0.0], std::f32::consts::PI),
        ];
        for degree in 1..=3u8 {
            let per = ((degree as usize + 1).pow(2) - 1) * 3;
            let rest: Vec<f32> = (0..per).map(|k| ((k as f32) * 1.37).sin() * 0.4).collect();
            let dc = [0.3, -0.2, 0.1];
            for r in &rots {
                let mut rotated = rest.clone();
                rotate_rest(degree, &mut rotated, r);
                let mut worst = 0.0f32;
                for i in 0..200 {
                    let z = 1.0 - (2.0 * i as f32 + 1.0) / 200.0;
                    let rr = (1.0 - z * z).sqrt();
                    let phi = i as f32 * 2.399_963;
                    let d = [rr * phi.cos(), rr * phi.sin(), z];
                    let a = evaluate(degree, dc, &rest, d);
                    let b = evaluate(degree, dc, &rotated, mul(r, d));
                    for c in 0..3 {
                        worst = worst.max((a[c] - b[c]).abs());
                    }
                }
                assert!(worst < 2e-5, "degree {degree}: worst {worst}");
            }
        }
    }

    #[test]
    fn identity_leaves_coefficients_and_cloud_versions_agree() {
        let id = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
        let rest: Vec<f32> = (0..45).map(|k| (k as f32 * 0.3).cos()).collect();
        let mut same = rest.clone();
        rotate_rest(3, &mut same, &id);
        for (a, b) in rest.iter().zip(&same) {
            assert!((a - b).abs() < 1e-5);
        }
        let r = rotation_from_axis_angle([0.2, -1.0, 0.4], 1.1);
        let mut one = rest.clone();
        rotate_rest(3, &mut one, &r);
        let mut all: Vec<f32> = rest.iter().chain(&rest).copied().collect();
        rotate_rest_all(3, &mut all, &r);
        let mut each = rest.iter().chain(&rest).copied().collect::<Vec<_>>();
        rotate_rest_each(3, &mut each, &[r, r]);
        assert_eq!(&all[..45], &one[..]);
        assert_eq!(&each[45..], &one[..]);
    }

    #[test]
    fn degree_zero_is_view_independent() {
        let a = evaluate(0, [1.0, 0.0, -1.0], &[], [0.0, 0.0, 1.0]);
        let b = evaluate(0, [1.0, 0.0, -1.0], &[], [0.6, 0.8, 0.0]);
        assert_eq!(a, b);
        assert!((a[0] - (0.5 + C0)).abs() < 1e-6);
    }

    #[test]
    #[allow(clippy::needless_range_loop)]
    fn basis_is_orthonormal_by_quadrature() {
        // Monte-Carlo-free check: a Fibonacci sphere integrates low-degree polynomials well.
        let n = 20_000;
        let mut gram = [[0.0f64; 16]; 16];
        for i in 0..n {
            let z = 1.0 - (2.0 * i as f64 + 1.0) / n as f64;
            let r = (1.0 - z * z).sqrt();
            let phi = i as f64 * std::f64::consts::PI * (3.0 - 5f64.sqrt());
            let y = basis([(r * phi.cos()) as f32, (r * phi.sin()) as f32, z as f32]);
            for a in 0..16 {
                for b in 0..16 {
                    gram[a][b] += y[a] as f64 * y[b] as f64 * 4.0 * std::f64::consts::PI / n as f64;
                }
            }
        }
        for a in 0..16 {
            for b in 0..16 {
                let expected = if a == b { 1.0 } else { 0.0 };
                assert!((gram[a][b] - expected).abs() < 2e-3, "gram[{a}][{b}] = {}", gram[a][b]);
            }
        }
    }
}
