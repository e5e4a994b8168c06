//! Axis conventions. The cloud keeps the PLY/`.splat` frame, RDF (x right, y down, z forward:
//! the OpenCV/COLMAP camera frame the capture tools train in). SPZ stores RUB (x right, y up,
//! z back: the OpenGL frame). The two differ by `S = diag(1, -1, -1)`, a 180° rotation about x,
//! so the conversion is its own inverse: positions and normals `(x, -y, -z)`, quaternions
//! `S R S ↔ (w, x, -y, -z)`, and each SH coefficient changes sign with the parity of its basis
//! function under `(y, z) → (-y, -z)`.
//!
//! glTF is Y up, +Z forward, +X left. splat-transform writes KHR_gaussian_splatting files as the
//! PLY frame turned 180° about z, `G = diag(-1, -1, 1)`, and so do we: positions `(-x, -y, z)`,
//! orientations `r ⊗ q` with `r` the 180° quaternion about z (the same product splat-transform
//! forms, so quaternions match it component for component), SH signs by parity under
//! `(x, y) → (-x, -y)`.

use crate::gaussians::Cloud;

/// Sign of SH basis function `k` (1..=15, index `k - 1`) under `(x, y, z) → (x, -y, -z)`.
pub const RDF_RUB_SH_SIGNS: [f32; 15] =
    [-1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0];

/// Sign of SH basis function `k` (1..=15, index `k - 1`) under `(x, y, z) → (-x, -y, z)`.
pub const RDF_GLTF_SH_SIGNS: [f32; 15] =
    [-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0];

/// A PLY-frame (RDF) position in the glTF frame, or back (the map is its own inverse).
#[inline]
pub fn flip_xy(p: [f32; 3]) -> [f32; 3] {
    [0.0 - p[0], 0.0 - p[1], p[2]]
}

/// `r ⊗ q` for `r` = 180° about z: a PLY-frame orientation `[w, x, y, z]` in the glTF frame.
#[inline]
pub fn rdf_to_gltf_quat(q: [f32; 4]) -> [f32; 4] {
    [0.0 - q[3], 0.0 - q[2], q[1], q[0]]
}

/// The inverse of [`rdf_to_gltf_quat`], `r⁻¹ ⊗ q`.
#[inline]
pub fn gltf_to_rdf_quat(q: [f32; 4]) -> [f32; 4] {
    [q[3], q[2], 0.0 - q[1], 0.0 - q[0]]
}

/// Multiplies each SH rest coefficient (`[coeff][channel]` per Gaussian) by its sign in `signs`.
pub fn apply_sh_signs(rest: &mut [f32], per_channel: usize, signs: &[f32; 15]) {
    if per_channel == 0 {
        return;
    }
    for g in rest.chunks_exact_mut(per_channel * 3) {
        for (k, coeff) in g.chunks_exact_mut(3).enumerate() {
            for c in coeff {
                *c *= signs[k];
            }
        }
    }
}

#[inline]
pub fn flip_yz(p: [f32; 3]) -> [f32; 3] {
    // `0 - v` rather than `-v`, so that 0 stays +0 (no "-0.0000" in reports).
    [p[0], 0.0 - p[1], 0.0 - p[2]]
}

/// The quaternion `[w, x, y, z]` of `S R S` for `S = diag(1, -1, -1)`.
#[inline]
pub fn flip_yz_quat(q: [f32; 4]) -> [f32; 4] {
    [q[0], q[1], 0.0 - q[2], 0.0 - q[3]]
}

/// Converts a cloud between RDF and RUB in place (the same operation both ways).
pub fn convert_rdf_rub(cloud: &mut Cloud) {
    for p in cloud.positions.iter_mut() {
        *p = flip_yz(*p);
    }
    if let Some(n) = cloud.normals.as_mut() {
        for v in n.iter_mut() {
            *v = flip_yz(*v);
        }
    }
    for q in cloud.rotations.iter_mut() {
        *q = flip_yz_quat(*q);
    }
    let per = cloud.sh_rest_per_channel();
    apply_sh_signs(&mut cloud.sh_rest, per, &RDF_RUB_SH_SIGNS);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::gaussians::sh;

    #[test]
    fn sh_signs_match_the_basis_parity() {
        let dirs = [[0.3f32, -0.5, 0.81], [-0.7, 0.2, -0.68], [0.1, 0.95, 0.3]];
        for d in dirs {
            let a = sh::basis(d);
            let b = sh::basis(flip_yz(d));
            for k in 1..16 {
                assert!((b[k] - RDF_RUB_SH_SIGNS[k - 1] * a[k]).abs() < 1e-6, "basis {k}");
            }
        }
    }

    #[test]
    fn gltf_sh_signs_match_the_basis_parity() {
        for d in [[0.3f32, -0.5, 0.81], [-0.7, 0.2, -0.68], [0.1, 0.95, 0.3]] {
            let (a, b) = (sh::basis(d), sh::basis(flip_xy(d)));
            for k in 1..16 {
                assert!((b[k] - RDF_GLTF_SH_SIGNS[k - 1] * a[k]).abs() < 1e-6, "basis {k}");
            }
        }
    }

    /// Row-major rotation matrix of a unit quaternion `[w, x, y, z]`.
    fn matrix(q: [f32; 4]) -> [[f32; 3]; 3] {
        let [w, x, y, z] = q;
        [
            [1.0 - 2.0 * (y * y + z * z), 2.0 * (x * y - w * z), 2.0 * (x * z + w * y)],
            [2.0 * (x * y + w * z), 1.0 - 2.0 * (x * x + z * z), 2.0 * (y * z - w * x)],
            [2.0 * (x * z - w * y), 2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y)],
        ]
    }

    #[test]
    fn gltf_quaternion_is_the_turned_frame_and_inverts() {
        let q = crate::formats::normalize_quat([0.8, 0.2, -0.4, 0.4]);
        let (r, g) = (matrix(q), matrix(rdf_to_gltf_quat(q)));
        // G R: each local axis (column of R) is turned by G = diag(-1, -1, 1).
        let sign = [-1.0, -1.0, 1.0];
        for i in 0..3 {
            for j in 0..3 {
                assert!((g[i][j] - sign[i] * r[i][j]).abs() < 1e-6);
            }
        }
        assert_eq!(gltf_to_rdf_quat(rdf_to_gltf_quat(q)), q);
    }

    #[test]
    fn conversion_preserves_appearance_and_is_an_involution() {
        let mut c = Cloud::with_capacity(1, 3);
        c.positions.push([1.0, 2.0, 3.0]);
        c.scales.push([0.1, 0.2, 0.3]);
        c.rotations.push([0.8, 0.2, -0.4, 0.4]);
        c.opacities.push(0.5);
        c.sh_dc.push([0.1, 0.2, 0.3]);
        c.sh_rest.extend((0..45).map(|k| (k as f32 * 0.37).sin() * 0.2));
        c.material_ids.push(0);
        c.interior.push(false);
        let original = c.clone();
        convert_rdf_rub(&mut c);
        // A view direction d in RDF is S d in RUB: the colour must agree.
        for d in [[0.0f32, 0.0, 1.0], [0.6, 0.0, 0.8], [0.48, -0.6, 0.64]] {
            let a = sh::evaluate(3, original.sh_dc[0], original.sh_rest_of(0), d);
            let b = sh::evaluate(3, c.sh_dc[0], c.sh_rest_of(0), flip_yz(d));
            for ch in 0..3 {
                assert!((a[ch] - b[ch]).abs() < 1e-6);
            }
        }
        assert_eq!(c.positions[0], [1.0, -2.0, -3.0]);
        convert_rdf_rub(&mut c);
        assert_eq!(c, original);
    }
}
