//! Gaussian geometry, written once: quaternions, covariances, SH rotation and the deformation
//! of a Gaussian by a deformation gradient (paper Appendix A.2).
//!
//! A Gaussian with rest covariance `A = R S Sᵀ Rᵀ` becomes `F A Fᵀ` (eq. A10). Writing
//! `M = F R S`, the new covariance is `M Mᵀ`; the SVD `M = U Σ Vᵀ` gives it as `U Σ² Uᵀ`, so the
//! deformed Gaussian has rotation `U` and linear scales `Σ` directly — without squaring, which keeps
//! thin Gaussians accurate in f32. View-dependent SH (degree ≥ 1) turns with F's polar rotation
//! ([`rotate_sh`]).

use nalgebra::{Matrix3, Quaternion, Rotation3, UnitQuaternion};

use super::Cloud;

/// `[w, x, y, z]` → rotation matrix (normalising first, so slightly denormal input is fine;
/// a zero or non-finite quaternion is the identity, as every splat viewer draws it).
pub fn quat_to_matrix(q: [f32; 4]) -> Matrix3<f32> {
    let n2 = q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3];
    if !(n2 > 1e-24) || !n2.is_finite() {
        return Matrix3::identity();
    }
    let uq = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    *uq.to_rotation_matrix().matrix()
}

/// [`quat_to_matrix`] as row arrays, for the renderer's plain-array kernels.
pub fn quat_to_rows(q: [f32; 4]) -> [[f32; 3]; 3] {
    let m = quat_to_matrix(q);
    [[m[(0, 0)], m[(0, 1)], m[(0, 2)]], [m[(1, 0)], m[(1, 1)], m[(1, 2)]], [m[(2, 0)], m[(2, 1)], m[(2, 2)]]]
}

/// [`quat_to_rows`] from the product formula with `s = 2 / |q|²` (no square root; within a few
/// ulp of it), for kernels that run per Gaussian and frame: the projection, the flat normals.
#[inline]
pub fn rotation_rows(q: [f32; 4]) -> [[f32; 3]; 3] {
    let [w, x, y, z] = q;
    let n2 = w * w + x * x + y * y + z * z;
    if !(n2 > 1e-24) || !n2.is_finite() {
        return [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]];
    }
    let s = 2.0 / n2;
    [
        [1.0 - s * (y * y + z * z), s * (x * y - w * z), s * (x * z + w * y)],
        [s * (x * y + w * z), 1.0 - s * (x * x + z * z), s * (y * z - w * x)],
        [s * (x * z - w * y), s * (y * z + w * x), 1.0 - s * (x * x + y * y)],
    ]
}

/// World-space covariance `R S Sᵀ Rᵀ` as `M Mᵀ` with `M = R S` (symmetric, full matrix).
pub fn covariance(scale: [f32; 3], rotation: [f32; 4]) -> [[f32; 3]; 3] {
    let r = quat_to_rows(rotation);
    let m: [[f32; 3]; 3] = std::array::from_fn(|i| std::array::from_fn(|j| r[i][j] * scale[j]));
    std::array::from_fn(|i| std::array::from_fn(|j| m[i][0] * m[j][0] + m[i][1] * m[j][1] + m[i][2] * m[j][2]))
}

/// `R diag(w) Rᵀ`: the covariance for `w = s²`, its inverse for `w = 1 / s²`.
pub fn rotated_diagonal(rotation: [f32; 4], w: [f32; 3]) -> Matrix3<f32> {
    let r = quat_to_matrix(rotation);
    r * Matrix3::from_diagonal(&nalgebra::Vector3::from(w)) * r.transpose()
}

/// Rotation matrix → `[w, x, y, z]` with `w ≥ 0`, so equal rotations give equal bytes.
pub fn matrix_to_quat(m: &Matrix3<f32>) -> [f32; 4] {
    let uq = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(*m));
    let q = uq.quaternion();
    let s = if q.w < 0.0 { -1.0 } else { 1.0 };
    [s * q.w, s * q.i, s * q.j, s * q.k]
}

/// Row-major `[f32; 9]` → matrix.
pub fn matrix_from_row_major(f: &[f32; 9]) -> Matrix3<f32> {
    Matrix3::new(f[0], f[1], f[2], f[3], f[4], f[5], f[6], f[7], f[8])
}

/// The deformed Gaussian's `(scales, rotation)` for rest `scales`, rest `rotation` and
/// deformation gradient `f`.
pub fn deform_gaussian(scales: [f32; 3], rotation: [f32; 4], f: &Matrix3<f32>) -> ([f32; 3], [f32; 4]) {
    // The rest state stays bit-exact (frame 0 of every cache is the input).
    if *f == Matrix3::identity() {
        return (scales, rotation);
    }
    let r = quat_to_matrix(rotation);
    let a = f * r;
    let m = a * Matrix3::from_diagonal(&nalgebra::Vector3::from(scales));
    let svd = m.svd(true, false);
    let (Some(u), sigma) = (svd.u, svd.singular_values) else {
        return (scales, rotation);
    };
    // The SVD sorts singular values; match each rest axis k to the singular direction closest to
    // F r_k (greedily), so a Gaussian's axes keep their order and orientation from frame to frame.
    let mut used = [false; 3];
    let mut out_u = Matrix3::zeros();
    let mut out_s = [0.0f32; 3];
    for k in 0..3 {
        let ak = a.column(k);
        let mut best = (0usize, -1.0f32, 1.0f32);
        for j in (0..3).filter(|&j| !used[j]) {
            let d = u.column(j).dot(&ak);
            if d.abs() > best.1 {
                best = (j, d.abs(), if d < 0.0 { -1.0 } else { 1.0 });
            }
        }
        used[best.0] = true;
        out_u.set_column(k, &(u.column(best.0) * best.2));
        out_s[k] = sigma[best.0];
    }
    // A reflection only flips the sign of an axis, which a Gaussian does not see.
    if out_u.determinant() < 0.0 {
        out_u.set_column(2, &(-out_u.column(2)));
    }
    (out_s, matrix_to_quat(&out_u))
}

/// Rotates the degree-1 coefficients of one Gaussian (layout `[coeff][channel]`) by `r`, in
/// closed form: degree-1 real SH in the 3DGS convention are `(-y, z, -x)` times C1, so the
/// coefficient triple `(c0, c1, c2)` is a vector `v = (-c2, -c0, c1)` in xyz, and rotating the
/// radiance field by `r` maps `v` to `r v`. Kept as an independent check of the band rotation.
pub fn rotate_sh_degree1(rest: &mut [f32], r: &Matrix3<f32>) {
    if rest.len() < 9 {
        return;
    }
    for ch in 0..3 {
        let c = [rest[ch], rest[3 + ch], rest[6 + ch]];
        let v = nalgebra::Vector3::new(-c[2], -c[0], c[1]);
        let w = r * v;
        rest[ch] = -w.y;
        rest[3 + ch] = w.z;
        rest[6 + ch] = -w.x;
    }
}

/// Rotates the view-dependent SH (all degrees) of Gaussian `i` by `rotations[i]`.
pub fn rotate_sh(cloud: &mut Cloud, rotations: &[[f32; 4]]) {
    if cloud.sh_rest_per_channel() == 0 {
        return;
    }
    let n = rotations.len().min(cloud.len());
    let matrices: Vec<[[f32; 3]; 3]> = rotations[..n].iter().map(|q| quat_to_rows(*q)).collect();
    let per = cloud.sh_rest_per_channel() * 3;
    super::sh::rotate_rest_each(cloud.sh_degree, &mut cloud.sh_rest[..n * per], &matrices);
}

/// Rotates every Gaussian's view-dependent SH by the same rotation (the map is built once).
pub fn rotate_sh_all(cloud: &mut Cloud, rotation: [f32; 4]) {
    if cloud.sh_rest_per_channel() == 0 {
        return;
    }
    super::sh::rotate_rest_all(cloud.sh_degree, &mut cloud.sh_rest, &quat_to_rows(rotation));
}

/// Turns a whole cloud by one rotation `[w, x, y, z]` about the origin: positions, orientations,
/// normals and view-dependent SH, so that every Gaussian looks the same from the turned view.
pub fn rotate_cloud(cloud: &mut Cloud, rotation: [f32; 4]) {
    let m = quat_to_matrix(rotation);
    let turn = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    let apply = |p: &mut [f32; 3]| {
        let v = m * nalgebra::Vector3::from(*p);
        *p = [v.x, v.y, v.z];
    };
    cloud.positions.iter_mut().for_each(apply);
    if let Some(normals) = cloud.normals.as_mut() {
        normals.iter_mut().for_each(apply);
    }
    for q in cloud.rotations.iter_mut() {
        // Through matrices, so a zero quaternion (drawn as the identity) turns like one.
        *q = matrix_to_quat(&(m * quat_to_matrix(*q)));
    }
    rotate_sh_all(cloud, [turn.w, turn.i, turn.j, turn.k]);
}

#[cfg(test)]
mod tests {
    use super::*;

    fn covariance(scales: [f32; 3], q: [f32; 4]) -> Matrix3<f32> {
        let r = quat_to_matrix(q);
        let s = Matrix3::from_diagonal(&nalgebra::Vector3::from(scales));
        r * s * s * r.transpose()
    }

    #[test]
    fn covariance_forms_agree_and_invert() {
        let (s, q): ([f32; 3], [f32; 4]) = ([0.02, 0.005, 0.01], [0.9, 0.1, -0.3, 0.2]);
        let a = super::covariance(s, q);
        let b = rotated_diagonal(q, s.map(|v| v * v));
        let inv = rotated_diagonal(q, s.map(|v| 1.0 / (v * v)));
        let id = b * inv;
        for i in 0..3 {
            for j in 0..3 {
                assert!((a[i][j] - b[(i, j)]).abs() < 1e-9, "{a:?} vs {b}");
                assert!((id[(i, j)] - if i == j { 1.0 } else { 0.0 }).abs() < 1e-3, "{id}");
            }
        }
        assert_eq!(quat_to_matrix([0.0; 4]), Matrix3::identity());
        assert_eq!(quat_to_matrix([f32::NAN, 0.0, 0.0, 1.0]), Matrix3::identity());
    }

    #[test]
    fn deformed_covariance_is_f_a_ft() {
        let scales = [0.02, 0.005, 0.01];
        let q = [0.9, 0.1, -0.3, 0.2];
        let f = Matrix3::new(1.2, 0.3, 0.0, -0.1, 0.8, 0.2, 0.05, 0.0, 1.1);
        let (s2, q2) = deform_gaussian(scales, q, &f);
        let expected = f * covariance(scales, q) * f.transpose();
        let got = covariance(s2, q2);
        let err = (expected - got).abs().max();
        assert!(err < 1e-7 * 1e3 * expected.abs().max(), "max error {err}");
    }

    #[test]
    fn identity_keeps_the_gaussian_and_small_deformations_keep_its_axis_order() {
        let q = [0.9, 0.1, -0.3, 0.2];
        let (s, q2) = deform_gaussian([0.01, 0.02, 0.03], q, &Matrix3::identity());
        assert_eq!((s, q2), ([0.01, 0.02, 0.03], q));
        // A slight stretch along x: the scales stay in rest order, near the rest values.
        let f = Matrix3::new(1.01, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 1.0);
        let (s, q3) = deform_gaussian([0.01, 0.02, 0.03], q, &f);
        for k in 0..3 {
            assert!((s[k] - [0.01, 0.02, 0.03][k]).abs() < 0.001, "{s:?}");
        }
        let qn = {
            let n = (q.iter().map(|v| v * v).sum::<f32>()).sqrt();
            q.map(|v| v / n)
        };
        let dot: f32 = (0..4).map(|i| qn[i] * q3[i]).sum();
        assert!(dot.abs() > 0.999, "{q3:?} vs {qn:?}");
    }

    #[test]
    fn band_rotation_agrees_with_the_closed_form_degree_1_and_keeps_degree_3_radiance() {
        let mut cloud = Cloud::with_capacity(1, 3);
        cloud.positions.push([0.0; 3]);
        cloud.scales.push([0.01; 3]);
        cloud.rotations.push([1.0, 0.0, 0.0, 0.0]);
        cloud.opacities.push(1.0);
        cloud.sh_dc.push([0.1, 0.2, 0.3]);
        let rest: Vec<f32> = (0..45).map(|k| ((k * 37 % 17) as f32 - 8.0) / 20.0).collect();
        cloud.sh_rest.extend_from_slice(&rest);
        cloud.material_ids.push(0);
        cloud.interior.push(false);
        let q = [0.8, 0.2, 0.5, -0.1];
        let r = quat_to_matrix(q);
        let mut rotated = cloud.clone();
        rotate_sh(&mut rotated, &[q]);
        let mut closed = rest[..9].to_vec();
        rotate_sh_degree1(&mut closed, &r);
        for k in 0..9 {
            assert!((rotated.sh_rest[k] - closed[k]).abs() < 1e-4, "coefficient {k}");
        }
        let d = nalgebra::Vector3::new(0.48, -0.6, 0.64);
        let back = r.transpose() * d;
        let a = super::super::sh::evaluate(3, [0.0; 3], &rotated.sh_rest, [d.x, d.y, d.z]);
        let b = super::super::sh::evaluate(3, [0.0; 3], &rest, [back.x, back.y, back.z]);
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-3, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn degree1_rotation_matches_evaluating_the_rotated_direction() {
        // Radiance of the rotated field in direction d equals the original's in rᵀ d.
        let rest = [0.3, -0.2, 0.1, 0.05, 0.4, -0.3, -0.25, 0.15, 0.2];
        let r = quat_to_matrix([0.8, 0.2, 0.5, -0.1]);
        let mut rotated = rest;
        rotate_sh_degree1(&mut rotated, &r);
        let d = nalgebra::Vector3::new(0.48, -0.6, 0.64);
        let back = r.transpose() * d;
        let a = super::super::sh::evaluate(1, [0.0; 3], &rotated, [d.x, d.y, d.z]);
        let b = super::super::sh::evaluate(1, [0.0; 3], &rest, [back.x, back.y, back.z]);
        for c in 0..3 {
            assert!((a[c] - b[c]).abs() < 1e-5, "{a:?} vs {b:?}");
        }
    }

    #[test]
    fn a_turned_cloud_keeps_each_covariance_and_radiance_in_the_turned_frame() {
        let mut cloud = Cloud::with_capacity(2, 3);
        for (i, q) in [[0.9f32, 0.1, -0.3, 0.2], [0.0; 4]].into_iter().enumerate() {
            cloud.positions.push([0.3, -0.2 + i as f32, 0.5]);
            cloud.scales.push([0.01, 0.02, 0.05]);
            cloud.rotations.push(q);
            cloud.opacities.push(1.0);
            cloud.sh_dc.push([0.1, 0.2, 0.3]);
            cloud.sh_rest.extend((0..45).map(|k| ((k * 37 % 17) as f32 - 8.0) / 20.0));
            cloud.material_ids.push(0);
            cloud.interior.push(false);
        }
        let turn = [0.6f32, 0.0, 0.8, 0.0];
        let r = quat_to_matrix(turn);
        let mut turned = cloud.clone();
        rotate_cloud(&mut turned, turn);
        for i in 0..2 {
            let p = r * nalgebra::Vector3::from(cloud.positions[i]);
            assert!((p - nalgebra::Vector3::from(turned.positions[i])).norm() < 1e-6);
            let want = r * Matrix3::from(covariance(cloud.scales[i], cloud.rotations[i])) * r.transpose();
            let got = Matrix3::from(covariance(turned.scales[i], turned.rotations[i]));
            assert!((want - got).norm() < 1e-7, "Gaussian {i}: covariance {got} vs {want}");
            let d = nalgebra::Vector3::new(0.48, -0.6, 0.64);
            let back = r.transpose() * d;
            let a = super::super::sh::evaluate(3, [0.0; 3], turned.sh_rest_of(i), [d.x, d.y, d.z]);
            let b = super::super::sh::evaluate(3, [0.0; 3], cloud.sh_rest_of(i), [back.x, back.y, back.z]);
            for c in 0..3 {
                assert!((a[c] - b[c]).abs() < 1e-3, "Gaussian {i}: {a:?} vs {b:?}");
            }
        }
    }
}
