//! Mesh → surface Gaussians: area-uniform samples at a target spacing, each a flat Gaussian
//! in its triangle's plane coloured by the bilinear-filtered base colour at the sample.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_pcg::Pcg64Mcg;

use crate::formats::mesh::{cross, norm, sub, triangle_area, Mesh};
use crate::gaussians::Cloud;
use crate::prepare::AssetError;

/// How densely and how flat the surface Gaussians are.
#[derive(Debug, Clone, Copy)]
pub struct SurfaceOptions {
    /// Mean distance between neighbouring samples (m).
    pub spacing: f32,
    /// Tangent standard deviation as a fraction of the spacing (0.5 overlaps neighbours at 1σ).
    pub tangent_scale: f32,
    /// Normal standard deviation as a fraction of the spacing (thin discs).
    pub normal_scale: f32,
    /// Refuse inputs that would need more Gaussians than this.
    pub max_gaussians: usize,
    pub seed: u64,
}

impl SurfaceOptions {
    pub fn with_spacing(spacing: f32) -> Self {
        Self { spacing, tangent_scale: 0.5, normal_scale: 0.02, max_gaussians: 20_000_000, seed: 0 }
    }
}

/// The labels a surface sample inherits from its triangle (for glTF material/node rules).
#[derive(Debug, Clone, Default)]
pub struct SurfaceLabels {
    pub material: Vec<u32>,
    pub node: Vec<u32>,
    /// Per mesh vertex attribute (in [`Mesh::vertex_attributes`] order): its value interpolated
    /// at each sample.
    pub weights: Vec<Vec<f32>>,
}

/// Samples the mesh surface: triangle `t` gets ⌊A_t/h²⌋ samples plus one more with probability
/// equal to the fraction, so the density is uniform in area and the total is A/h² on average.
pub fn sample_surface(mesh: &Mesh, opts: &SurfaceOptions) -> Result<(Cloud, SurfaceLabels), AssetError> {
    let h = opts.spacing;
    if !(h.is_finite() && h > 0.0) {
        return Err(AssetError::invalid("surface spacing", format!("must be a positive length, got {h}")));
    }
    let expected = mesh.area() / (h as f64 * h as f64);
    if expected > opts.max_gaussians as f64 {
        return Err(AssetError::invalid(
            "surface spacing",
            format!("{h} m would need {expected:.0} Gaussians (limit {}); use a larger spacing", opts.max_gaussians),
        ));
    }
    let mut rng = Pcg64Mcg::seed_from_u64(opts.seed);
    let mut cloud = Cloud::with_capacity(expected as usize + mesh.triangles.len(), 0);
    let mut normals = Vec::with_capacity(cloud.positions.capacity());
    let mut labels = SurfaceLabels { weights: vec![Vec::new(); mesh.vertex_attributes.len()], ..Default::default() };
    for t in 0..mesh.triangles.len() {
        let tri = mesh.triangle(t);
        let area = triangle_area(tri);
        if !(area.is_finite() && area > 0.0) {
            continue;
        }
        let n_exact = area / (h * h);
        let mut count = n_exact.floor() as usize;
        if rng.random::<f32>() < n_exact - count as f32 {
            count += 1;
        }
        if count == 0 {
            continue;
        }
        let [a, b, c] = tri;
        let e1 = sub(b, a);
        let normal = cross(e1, sub(c, a));
        let n = normal.map(|x| x / (2.0 * area));
        let t1 = e1.map(|x| x / norm(e1).max(f32::MIN_POSITIVE));
        let t2 = cross(n, t1);
        let rotation = frame_quaternion(t1, t2, n);
        for _ in 0..count {
            let (r1, r2): (f32, f32) = (rng.random(), rng.random());
            let s = r1.sqrt();
            let bary = [1.0 - s, s * (1.0 - r2), s * r2];
            let p = std::array::from_fn(|k| bary[0] * a[k] + bary[1] * b[k] + bary[2] * c[k]);
            let color = mesh.color_at(t, bary);
            cloud.positions.push(p);
            cloud.scales.push([h * opts.tangent_scale, h * opts.tangent_scale, (h * opts.normal_scale).max(1e-7)]);
            cloud.rotations.push(rotation);
            cloud.opacities.push(color[3].clamp(0.0, 1.0));
            // Base colours are linear (glTF: sRGB textures decoded, factors and COLOR_0 linear);
            // SH holds the captures' display-referred convention.
            cloud.sh_dc.push(crate::gaussians::color::dc_from_linear([color[0], color[1], color[2]]));
            cloud.material_ids.push(0);
            cloud.interior.push(false);
            normals.push(n);
            labels.material.push(mesh.triangle_material[t]);
            labels.node.push(mesh.triangle_node[t]);
            for (a, w) in labels.weights.iter_mut().enumerate() {
                w.push(mesh.attribute_at(a, t, bary));
            }
        }
    }
    cloud.normals = Some(normals);
    Ok((cloud, labels))
}

/// The rotation whose columns are the local axes `(t1, t2, n)`, as `[w, x, y, z]`.
pub fn frame_quaternion(t1: [f32; 3], t2: [f32; 3], n: [f32; 3]) -> [f32; 4] {
    let m = Matrix3::from_columns(&[Vector3::from(t1), Vector3::from(t2), Vector3::from(n)]);
    let q = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m));
    [q.w, q.i, q.j, q.k]
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::formats::mesh::MeshMaterial;

    pub(crate) fn unit_square_mesh(color: [f32; 4]) -> Mesh {
        Mesh {
            positions: vec![[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [1.0, 1.0, 0.0], [0.0, 1.0, 0.0]],
            uvs: vec![[0.0; 2]; 4],
            colors: vec![[1.0; 4]; 4],
            triangles: vec![[0, 1, 2], [0, 2, 3]],
            triangle_material: vec![0, 0],
            triangle_node: vec![0, 0],
            materials: vec![MeshMaterial {
                name: "m".into(),
                base_color: color,
                base_color_texture: None,
                shininess: None,
            }],
            node_names: vec!["n".into()],
            textures: vec![],
            skipped_primitives: 0,
            warnings: Vec::new(),
        }
    }

    #[test]
    fn samples_are_area_uniform_flat_and_coloured() {
        let mesh = unit_square_mesh([0.8, 0.2, 0.1, 1.0]);
        let (cloud, labels) = sample_surface(&mesh, &SurfaceOptions::with_spacing(0.01)).unwrap();
        cloud.validate().unwrap();
        let n = cloud.len() as f32;
        assert!((n - 10_000.0).abs() < 300.0, "count {n}");
        assert_eq!(labels.material.len(), cloud.len());
        // Uniform in area: each quadrant holds a quarter.
        let q = cloud.positions.iter().filter(|p| p[0] < 0.5 && p[1] < 0.5).count() as f32;
        assert!((q / n - 0.25).abs() < 0.02, "quadrant fraction {}", q / n);
        for (i, p) in cloud.positions.iter().enumerate() {
            assert!(p[2].abs() < 1e-6);
            // Linear base colour 0.8, stored sRGB-encoded as captures store it.
            let c = crate::gaussians::color::linear_from_dc(cloud.sh_dc[i])[0];
            assert!((c - 0.8).abs() < 1e-5, "{c}");
            // The thin axis (local z) maps to the world normal.
            let [w, x, y, z] = cloud.rotations[i];
            let nz = 1.0 - 2.0 * (x * x + y * y);
            assert!((nz.abs() - 1.0).abs() < 1e-4, "normal z {nz} (q = {w} {x} {y} {z})");
        }
        assert!(cloud.scales[0][2] < cloud.scales[0][0] / 10.0);
    }

    #[test]
    fn refuses_a_spacing_that_would_explode() {
        let mesh = unit_square_mesh([1.0; 4]);
        let opts = SurfaceOptions { max_gaussians: 1000, ..SurfaceOptions::with_spacing(1e-4) };
        assert!(sample_surface(&mesh, &opts).is_err());
        assert!(sample_surface(&mesh, &SurfaceOptions::with_spacing(0.0)).is_err());
    }
}
