//! Plain point-cloud PLYs (`x y z [red green blue] [nx ny nz]`, as COLMAP, LiDAR and
//! photogrammetry tools write them; read by [`crate::formats::points`]) turned into Gaussians:
//! each point one Gaussian whose size is the mean distance to its 3 nearest neighbours, flat
//! along the normal where one is given, isotropic otherwise, opaque, coloured by the point
//! colour (display sRGB, the 3DGS convention; grey when absent). Coordinates stay as stored, as
//! for splat PLYs.

use std::num::NonZeroUsize;
use std::path::Path;

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use rayon::prelude::*;

use super::mesh::sample::frame_quaternion;
use super::AssetError;
use crate::formats::points::PointCloud;
use crate::gaussians::Cloud;

const C0: f32 = 0.282_094_8;
/// Thickness of a Gaussian along its point's normal, relative to its size.
const NORMAL_SCALE: f32 = 0.1;

/// A point cloud read from `path` (by [`crate::formats::open`]) as Gaussians, and a note saying
/// that it was points.
pub fn point_cloud_gaussians(path: &Path, points: &PointCloud) -> Result<(Cloud, String), AssetError> {
    let n = points.positions.len();
    if n < 2 {
        return Err(AssetError::invalid(path.display().to_string(), format!("{n} points: too few to size Gaussians")));
    }
    let tree: ImmutableKdTree<f32, 3> = ImmutableKdTree::new_from_slice(&points.positions);
    let k = NonZeroUsize::new(4.min(n)).unwrap_or(NonZeroUsize::MIN);
    let mut spacing: Vec<f32> = points
        .positions
        .par_iter()
        .map(|p| {
            let nn = tree.nearest_n::<SquaredEuclidean>(p, k);
            let d: Vec<f32> = nn.iter().skip(1).map(|x| x.distance.sqrt()).filter(|d| *d > 0.0).collect();
            if d.is_empty() {
                0.0
            } else {
                d.iter().sum::<f32>() / d.len() as f32
            }
        })
        .collect();
    // Duplicated points have no spacing of their own: give them the median.
    let mut sorted: Vec<f32> = spacing.iter().copied().filter(|d| *d > 0.0).collect();
    sorted.sort_by(f32::total_cmp);
    let median = sorted.get(sorted.len() / 2).copied().unwrap_or(1e-3);
    for s in &mut spacing {
        if !(*s > 0.0) {
            *s = median;
        }
    }
    let mut cloud = Cloud::with_capacity(n, 0);
    for i in 0..n {
        let s = spacing[i];
        let normal =
            points.normals.as_ref().map(|v| v[i]).filter(|v| (v[0] * v[0] + v[1] * v[1] + v[2] * v[2]) > 1e-12);
        let (rotation, scale) = match normal {
            Some(nv) => {
                let len = (nv[0] * nv[0] + nv[1] * nv[1] + nv[2] * nv[2]).sqrt();
                let nn = nv.map(|x| x / len);
                let helper = if nn[0].abs() < 0.9 { [1.0, 0.0, 0.0] } else { [0.0, 1.0, 0.0] };
                let t1 = normalize(cross(helper, nn));
                let t2 = cross(nn, t1);
                (frame_quaternion(t1, t2, nn), [s, s, (s * NORMAL_SCALE).max(1e-7)])
            }
            None => ([1.0, 0.0, 0.0, 0.0], [s; 3]),
        };
        let color = points.colors.as_ref().map_or([0.5; 3], |c| c[i]);
        cloud.positions.push(points.positions[i]);
        cloud.scales.push(scale);
        cloud.rotations.push(rotation);
        cloud.opacities.push(1.0);
        cloud.sh_dc.push(color.map(|c| (c - 0.5) / C0));
        cloud.material_ids.push(0);
        cloud.interior.push(false);
    }
    let what = match (points.colors.is_some(), points.normals.is_some()) {
        (true, true) => "coloured points with normals",
        (true, false) => "coloured points",
        (false, true) => "uncoloured points with normals (grey)",
        (false, false) => "uncoloured points (grey)",
    };
    let note =
        format!("{n} {what}, not splats: one Gaussian per point, sized by the neighbour spacing (median {median:.4})");
    Ok((cloud, note))
}

fn cross(a: [f32; 3], b: [f32; 3]) -> [f32; 3] {
    [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]
}

fn normalize(a: [f32; 3]) -> [f32; 3] {
    let l = (a[0] * a[0] + a[1] * a[1] + a[2] * a[2]).sqrt().max(f32::MIN_POSITIVE);
    a.map(|x| x / l)
}
