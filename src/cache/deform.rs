//! Deforming rest Gaussians by the solver's per-particle state: the frame glue around
//! [`crate::gaussians::geometry`] (paper Appendix A.2). Opacity and colour coefficients are
//! unchanged; the positions are the particles'.

use crate::gaussians::geometry::{deform_gaussian, matrix_from_row_major, rotate_sh};
use crate::gaussians::{Cloud, ExtraAttribute};

use crate::gaussians::ALPHA_ATTRIBUTE as ALPHA;
use crate::sim::frames::FrameState;

/// The rest cloud deformed by one frame's state: positions from the particles, covariances
/// `F A Fᵀ`, SH rotated; everything else copied. Gaussian `i` is particle `i`.
pub fn deform_cloud(rest: &Cloud, state: &FrameState) -> Cloud {
    let mut out = rest.clone();
    let n = rest.len().min(state.positions.len()).min(state.deformation.len());
    for i in 0..n {
        out.positions[i] = state.positions[i];
        let f = matrix_from_row_major(&state.deformation[i]);
        let (s, q) = deform_gaussian(rest.scales[i], rest.rotations[i], &f);
        out.scales[i] = s;
        out.rotations[i] = q;
    }
    rotate_sh(&mut out, &state.rotation[..n.min(state.rotation.len())]);
    // The plastic state as the per-Gaussian `nacc_alpha` column (every frame has it, 0 where unknown).
    let mut alpha = vec![0.0; rest.len()];
    let m = n.min(state.plastic.len());
    alpha[..m].copy_from_slice(&state.plastic[..m]);
    out.extras.retain(|e| e.name != ALPHA);
    out.extras.push(ExtraAttribute { name: ALPHA.into(), values: alpha });
    out
}
