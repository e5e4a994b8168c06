//! OpenVDB volumes per frame: a float `density` fog volume of the Gaussian field and a vec3
//! `velocity` grid (`vdb/frame_0000.vdb`, ...), a sequence Blender imports as a volume.
//!
//! Density at a voxel centre x is Σᵢ oᵢ exp(-½ (x-μᵢ)ᵀ Σ̃ᵢ⁻¹ (x-μᵢ)), with Σ̃ᵢ the Gaussian's
//! covariance widened by a quarter voxel squared per axis so Gaussians smaller than a voxel still
//! land on one (a box-filter-like prefilter). Velocity is the density-weighted mean of the
//! particles' velocities. Each Gaussian is splatted within 3 σ (capped at `MAX_RADIUS_VOXELS`).

#[cfg(feature = "openvdb")]
pub mod points;
pub mod writer;

use std::path::{Path, PathBuf};

use nalgebra::{Matrix3, Vector3};
use thiserror::Error;

use super::frame_path;
use crate::gaussians::geometry::rotated_diagonal;
use crate::gaussians::Cloud;
use crate::util::atomic::write_bytes_atomically;
use writer::Grid;

#[derive(Debug, Error)]
pub enum VdbError {
    #[error("{path}: {source}")]
    Io {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("VDB voxel size must be positive, got {0}")]
    Voxel(f32),
}

/// Largest splat footprint, so a degenerate huge Gaussian cannot allocate the world.
pub const MAX_RADIUS_VOXELS: i32 = 12;
/// Densities below this are not stored (keeps the volume sparse).
const DENSITY_FLOOR: f32 = 1e-4;

/// The density and velocity grids of `cloud` with per-Gaussian `velocities`, voxel size `voxel`.
pub fn splat_grids(
    cloud: &Cloud,
    velocities: &[[f32; 3]],
    voxel: f32,
) -> Result<(Grid<f32>, Grid<[f32; 3]>), VdbError> {
    if !(voxel.is_finite() && voxel > 0.0) {
        return Err(VdbError::Voxel(voxel));
    }
    let mut density: Grid<f32> = Grid::new("density", "fog volume", voxel as f64);
    let mut momentum: Grid<[f32; 3]> = Grid::new("velocity", "unknown", voxel as f64);
    momentum.vector_type = Some("contravariant relative");
    let widen = (0.5 * voxel) * (0.5 * voxel);
    for i in 0..cloud.len() {
        let opacity = cloud.opacities[i];
        if opacity <= 0.0 {
            continue;
        }
        let cov = rotated_diagonal(cloud.rotations[i], cloud.scales[i].map(|v| v * v)) + Matrix3::identity() * widen;
        let Some(inv) = cov.try_inverse() else { continue };
        let mu = Vector3::from(cloud.positions[i]);
        let v = velocities.get(i).copied().unwrap_or([0.0; 3]);
        let reach = |a: usize| ((3.0 * cov[(a, a)].sqrt() / voxel).ceil() as i32).min(MAX_RADIUS_VOXELS);
        let centre = [(mu.x / voxel).round() as i32, (mu.y / voxel).round() as i32, (mu.z / voxel).round() as i32];
        let (rx, ry, rz) = (reach(0), reach(1), reach(2));
        for di in -rx..=rx {
            for dj in -ry..=ry {
                for dk in -rz..=rz {
                    let ijk = [centre[0] + di, centre[1] + dj, centre[2] + dk];
                    let x = Vector3::new(ijk[0] as f32, ijk[1] as f32, ijk[2] as f32) * voxel - mu;
                    let q = x.dot(&(inv * x));
                    if q > 9.0 {
                        continue;
                    }
                    let w = opacity * (-0.5 * q).exp();
                    if w < DENSITY_FLOOR * 0.1 {
                        continue;
                    }
                    *density.voxel_mut(ijk) += w;
                    let m = momentum.voxel_mut(ijk);
                    for a in 0..3 {
                        m[a] += w * v[a];
                    }
                }
            }
        }
    }
    // Momentum → velocity, and drop voxels that are too thin to matter.
    let mut velocity: Grid<[f32; 3]> = Grid::new("velocity", "unknown", voxel as f64);
    velocity.vector_type = Some("contravariant relative");
    let mut sparse: Grid<f32> = Grid::new("density", "fog volume", voxel as f64);
    for (origin, leaf) in &density.leaves {
        for n in 0..512 {
            if leaf.mask[n >> 6] >> (n & 63) & 1 == 0 || leaf.values[n] < DENSITY_FLOOR {
                continue;
            }
            let ijk = [origin[0] + (n >> 6) as i32, origin[1] + ((n >> 3) & 7) as i32, origin[2] + (n & 7) as i32];
            let d = leaf.values[n];
            *sparse.voxel_mut(ijk) = d;
            if let Some(m) = momentum.get(ijk) {
                *velocity.voxel_mut(ijk) = [m[0] / d, m[1] / d, m[2] / d];
            }
        }
    }
    Ok((sparse, velocity))
}

/// Writes frame `frame` atomically; returns its path and the active voxel count of `density`.
pub fn write_frame(
    dir: &Path,
    frame: u32,
    cloud: &Cloud,
    velocities: &[[f32; 3]],
    voxel: f32,
) -> Result<(PathBuf, u64), VdbError> {
    let path = frame_path(dir, frame, "vdb");
    let io = |source| VdbError::Io { path: path.clone(), source };
    std::fs::create_dir_all(dir).map_err(|source| VdbError::Io { path: dir.to_path_buf(), source })?;
    let (density, velocity) = splat_grids(cloud, velocities, voxel)?;
    let bytes = writer::vdb_bytes(&[&density], &[&velocity], frame as u64 + 1).map_err(io)?;
    write_bytes_atomically(&path, &bytes).map_err(io)?;
    Ok((path, density.active_voxel_count()))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_single_gaussian_integrates_to_its_opacity_times_its_volume() {
        let mut cloud = Cloud::with_capacity(1, 0);
        cloud.positions.push([0.013, -0.02, 0.5]);
        cloud.scales.push([0.03, 0.02, 0.04]);
        cloud.rotations.push([0.9, 0.1, 0.2, 0.3]);
        cloud.opacities.push(0.8);
        cloud.sh_dc.push([0.0; 3]);
        cloud.material_ids.push(0);
        cloud.interior.push(false);
        let voxel = 0.01;
        let (d, v) = splat_grids(&cloud, &[[1.0, 2.0, 3.0]], voxel).unwrap();
        let sum: f64 = d.leaves.values().flat_map(|l| l.values.iter()).map(|&x| x as f64).sum();
        let h2 = (0.5 * voxel as f64).powi(2);
        let det = (0.03f64.powi(2) + h2) * (0.02f64.powi(2) + h2) * (0.04f64.powi(2) + h2);
        // ∫ o exp(-½ xᵀΣ̃⁻¹x) dx = o (2π)^{3/2} √det Σ̃ (the isotropic widening commutes with the
        // rotation), times 0.9707 = P(χ²₃ ≤ 9) for the 3 σ cut-off.
        let expected = 0.8 * (2.0 * std::f64::consts::PI).powf(1.5) * det.sqrt() / (voxel as f64).powi(3) * 0.9707;
        assert!((sum - expected).abs() / expected < 0.01, "sum {sum} expected {expected}");
        let centre = v.get([1, -2, 50]).unwrap();
        assert!((centre[1] - 2.0).abs() < 1e-5);
    }
}
