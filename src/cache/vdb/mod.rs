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

/// Gaussians per splatting task. Fixed, so the sums (each chunk's, then the chunks' in order) are
/// the same whatever the thread count, and a re-bake writes the same bytes.
const CHUNK: usize = 8192;

/// A leaf's origin with its density and velocity leaves after the threshold.
type KeptLeaf = ([i32; 3], writer::Leaf<f32>, writer::Leaf<[f32; 3]>);

/// One leaf's density and momentum sums, and which voxels were touched.
struct LeafSums {
    density: [f32; 512],
    momentum: [[f32; 3]; 512],
    mask: [u64; 8],
}

impl LeafSums {
    fn new() -> Box<LeafSums> {
        Box::new(LeafSums { density: [0.0; 512], momentum: [[0.0; 3]; 512], mask: [0; 8] })
    }

    fn add(&mut self, other: &LeafSums) {
        for n in 0..512 {
            self.density[n] += other.density[n];
            for a in 0..3 {
                self.momentum[n][a] += other.momentum[n][a];
            }
        }
        for w in 0..8 {
            self.mask[w] |= other.mask[w];
        }
    }
}

/// The leaves one chunk of Gaussians touched, in the order it first touched them.
#[derive(Default)]
struct ChunkSums {
    index: std::collections::HashMap<[i32; 3], usize>,
    leaves: Vec<([i32; 3], Box<LeafSums>)>,
}

impl ChunkSums {
    /// The sums of the leaf holding voxel `ijk`, and the voxel's slot in it; `last` caches the
    /// previous leaf (a Gaussian's footprint walks one leaf for many voxels in a row).
    fn slot(&mut self, ijk: [i32; 3], last: &mut Option<([i32; 3], usize)>) -> (&mut LeafSums, usize) {
        let origin = [ijk[0] & !7, ijk[1] & !7, ijk[2] & !7];
        let n = (((ijk[0] & 7) << 6) | ((ijk[1] & 7) << 3) | (ijk[2] & 7)) as usize;
        let k = match *last {
            Some((o, k)) if o == origin => k,
            _ => {
                let next = self.leaves.len();
                let k = *self.index.entry(origin).or_insert(next);
                if k == next {
                    self.leaves.push((origin, LeafSums::new()));
                }
                *last = Some((origin, k));
                k
            }
        };
        (&mut self.leaves[k].1, n)
    }
}

/// Splats Gaussians `range` of `cloud` (see the module's density) into their leaves' sums.
fn splat_chunk(cloud: &Cloud, velocities: &[[f32; 3]], voxel: f32, range: std::ops::Range<usize>) -> ChunkSums {
    let mut sums = ChunkSums::default();
    let widen = (0.5 * voxel) * (0.5 * voxel);
    for i in range {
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
        let mut last = None;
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
                    let (leaf, n) = sums.slot(ijk, &mut last);
                    leaf.density[n] += w;
                    leaf.mask[n >> 6] |= 1 << (n & 63);
                    for a in 0..3 {
                        leaf.momentum[n][a] += w * v[a];
                    }
                }
            }
        }
    }
    sums
}

/// The density and velocity grids of `cloud` with per-Gaussian `velocities`, voxel size `voxel`.
/// Chunks of [`CHUNK`] Gaussians splat in parallel and are summed in chunk order.
pub fn splat_grids(
    cloud: &Cloud,
    velocities: &[[f32; 3]],
    voxel: f32,
) -> Result<(Grid<f32>, Grid<[f32; 3]>), VdbError> {
    use rayon::prelude::*;
    if !(voxel.is_finite() && voxel > 0.0) {
        return Err(VdbError::Voxel(voxel));
    }
    let chunks: Vec<ChunkSums> = (0..cloud.len().div_ceil(CHUNK))
        .into_par_iter()
        .map(|c| splat_chunk(cloud, velocities, voxel, c * CHUNK..((c + 1) * CHUNK).min(cloud.len())))
        .collect();
    let mut total: std::collections::BTreeMap<[i32; 3], Box<LeafSums>> = std::collections::BTreeMap::new();
    for chunk in chunks {
        for (origin, leaf) in chunk.leaves {
            match total.entry(origin) {
                std::collections::btree_map::Entry::Vacant(e) => {
                    e.insert(leaf);
                }
                std::collections::btree_map::Entry::Occupied(mut e) => e.get_mut().add(&leaf),
            }
        }
    }
    // Momentum → velocity, and drop voxels that are too thin to matter.
    let kept: Vec<KeptLeaf> = total
        .par_iter()
        .filter_map(|(origin, sums)| {
            let mut d = writer::Leaf { values: vec![0.0f32; 512], mask: [0; 8] };
            let mut v = writer::Leaf { values: vec![[0.0f32; 3]; 512], mask: [0; 8] };
            for n in 0..512 {
                let density = sums.density[n];
                if sums.mask[n >> 6] >> (n & 63) & 1 == 0 || density < DENSITY_FLOOR {
                    continue;
                }
                d.values[n] = density;
                v.values[n] = sums.momentum[n].map(|m| m / density);
                d.mask[n >> 6] |= 1 << (n & 63);
            }
            v.mask = d.mask;
            d.mask.iter().any(|&w| w != 0).then_some((*origin, d, v))
        })
        .collect();
    let mut density: Grid<f32> = Grid::new("density", "fog volume", voxel as f64);
    let mut velocity: Grid<[f32; 3]> = Grid::new("velocity", "unknown", voxel as f64);
    velocity.vector_type = Some("contravariant relative");
    for (origin, d, v) in kept {
        density.leaves.insert(origin, d);
        velocity.leaves.insert(origin, v);
    }
    Ok((density, velocity))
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
