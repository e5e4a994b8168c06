//! Axis conventions. The cloud keeps the PLY/`.splat` frame, RDF (x right, y down, z forward:
//! the OpenCV/COLMAP camera frame the capture tools train in). SPZ stores RUB (x right, y up,
//! z back: the OpenGL frame). The two differ by `S = diag(1, -1, -1)`, a 180° rotation about x,
//! so the conversion is its own inverse: positions and normals `(x, -y, -z)`, quaternions
//! `S R S ↔ (w, x, -y, -z)`, and each SH coefficient changes sign with the parity of its basis
//! function under `(y, z) → (-y, -z)`.

use crate::gaussians::Cloud;

/// Sign of SH basis function `k` (1..=15, index `k - 1`) under `(x, y, z) → (x, -y, -z)`.
pub const RDF_RUB_SH_SIGNS: [f32; 15] =
    [-1.0, -1.0, 1.0, -1.0, 1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0, -1.0, 1.0, -1.0, 1.0];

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
    if per > 0 {
        for g in cloud.sh_rest.chunks_exact_mut(per * 3) {
            for (k, coeff) in g.chunks_exact_mut(3).enumerate() {
                let s = RDF_RUB_SH_SIGNS[k];
                for c in coeff {
                    *c *= s;
                }
            }
        }
    }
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
