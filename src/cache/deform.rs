//! Deforming rest Gaussians by the solver's per-particle state: the frame glue around
//! [`crate::gaussians::geometry`] (paper Appendix A.2). Opacity and colour coefficients are
//! unchanged; the positions are the particles'.

use crate::gaussians::geometry::{deform_gaussian, matrix_from_row_major, rotate_sh};
use crate::gaussians::{Cloud, ExtraAttribute};

use rayon::prelude::*;

use crate::gaussians::ALPHA_ATTRIBUTE as ALPHA;
use crate::sim::frames::{DeformBy, FrameState};

/// The rest cloud deformed by one frame's state: positions from the particles, covariances
/// `F A Fᵀ` with the F that `by` picks, SH rotated by its polar rotation; everything else
/// copied. Gaussian `i` is particle `i`. A state without a total F (the rest frame, F = I)
/// deforms by F^E under either choice.
pub fn deform_cloud(rest: &Cloud, state: &FrameState, by: DeformBy) -> Cloud {
    let total = by == DeformBy::Total && !state.total_deformation.is_empty();
    let total_rotations: Vec<[f32; 4]>;
    let (gradients, rotations): (&[[f32; 9]], &[[f32; 4]]) = if total {
        total_rotations = state
            .total_deformation
            .par_iter()
            .map(|f| crate::sim::models::polar_quaternion(&matrix_from_row_major(f)))
            .collect();
        (&state.total_deformation, &total_rotations)
    } else {
        (&state.deformation, &state.rotation)
    };
    let mut out = rest.clone();
    let n = rest.len().min(state.positions.len()).min(gradients.len());
    for i in 0..n {
        out.positions[i] = state.positions[i];
        let f = matrix_from_row_major(&gradients[i]);
        let (s, q) = deform_gaussian(rest.scales[i], rest.rotations[i], &f);
        out.scales[i] = s;
        out.rotations[i] = q;
    }
    rotate_sh(&mut out, &rotations[..n.min(rotations.len())]);
    // The plastic state as the per-Gaussian `nacc_alpha` column (every frame has it, 0 where unknown).
    let mut alpha = vec![0.0; rest.len()];
    let m = n.min(state.plastic.len());
    alpha[..m].copy_from_slice(&state.plastic[..m]);
    out.extras.retain(|e| e.name != ALPHA);
    out.extras.push(ExtraAttribute { name: ALPHA.into(), values: alpha });
    out
}
