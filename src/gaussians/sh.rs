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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn degree_zero_is_view_independent() {
        let a = evaluate(0, [1.0, 0.0, -1.0], &[], [0.0, 0.0, 1.0]);
        let b = evaluate(0, [1.0, 0.0, -1.0], &[], [0.6, 0.8, 0.0]);
        assert_eq!(a, b);
        assert!((a[0] - (0.5 + C0)).abs() < 1e-6);
    }

    #[test]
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
