//! Segmentation: rules → a material id per Gaussian (paper §3.2 "Mixed material simulation").
//! Rules run in order and later rules win; Gaussians no rule selects keep the default material.
//!
//! A rules file (`--segment RULES.toml`, e.g. `fixtures/watermelon_segments.toml`) names the
//! materials (the scene schema's `[[materials]]`, whose order gives the ids written to the
//! PLY `material_id`), the `default` one and the `[[segments]]` rules of `scene::SegmentRule`.

use std::path::Path;

use rand::{Rng, SeedableRng};
use serde::Deserialize;

use super::nearest::NearestSurface;
use super::AssetError;
use crate::gaussians::Cloud;
use crate::scene::{Material, Region, SegmentRule};

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SegmentFile {
    /// Material for everything no rule selects.
    pub default: String,
    pub materials: Vec<Material>,
    #[serde(default)]
    pub segments: Vec<SegmentRule>,
}

impl SegmentFile {
    pub fn load(path: &Path) -> Result<SegmentFile, AssetError> {
        let text = crate::formats::side_files::read_text(path)?;
        toml::from_str(&text).map_err(|e| AssetError::Segment { message: format!("{}: {e}", path.display()) })
    }

    pub fn material_names(&self) -> Vec<String> {
        self.materials.iter().map(|m| m.name.clone()).collect()
    }
}

/// Which glTF material and node each Gaussian came from (interior Gaussians: the nearest
/// surface Gaussian's).
#[derive(Debug, Clone, Default)]
pub struct GltfLabels {
    pub material_names: Vec<String>,
    /// Per source material: the relighting shininess its file gives (spec-gloss glossiness).
    pub material_shininess: Vec<Option<f32>>,
    pub node_names: Vec<String>,
    pub material: Vec<u32>,
    pub node: Vec<u32>,
    /// The mesh's per-vertex attributes by name (glTF `_NAME`, PLY vertex properties), each
    /// interpolated at every Gaussian (interior ones: the nearest surface Gaussian's).
    pub weight_names: Vec<String>,
    pub weights: Vec<Vec<f32>>,
}

fn index_of(names: &[String], name: &str, what: &str) -> Result<u32, AssetError> {
    names.iter().position(|n| n == name).map(|i| i as u32).ok_or_else(|| AssetError::Segment {
        message: format!("unknown {what} `{name}` (known: {})", names.join(", ")),
    })
}

/// Linear RGB of a Gaussian's DC term (its display colour decoded from sRGB, clamped to [0, 1]).
pub fn base_color(dc: [f32; 3]) -> [f32; 3] {
    crate::gaussians::color::linear_from_dc(dc).map(|v| v.clamp(0.0, 1.0))
}

/// Assigns `cloud.material_ids` from `default` and the rules.
pub fn segment(
    cloud: &mut Cloud,
    materials: &[String],
    default: &str,
    rules: &[SegmentRule],
    labels: Option<&GltfLabels>,
) -> Result<(), AssetError> {
    let default = index_of(materials, default, "material")?;
    cloud.material_ids.iter_mut().for_each(|m| *m = default);
    for rule in rules {
        let material = index_of(materials, rule.material(), "material")?;
        let selected = select(cloud, &rule.region(), labels)?;
        for (id, sel) in cloud.material_ids.iter_mut().zip(selected) {
            if sel {
                *id = material;
            }
        }
    }
    Ok(())
}

/// Which Gaussians one rule's region selects (`box`, `sphere` and `depth` in the cloud's own units).
pub fn select(cloud: &Cloud, region: &Region, labels: Option<&GltfLabels>) -> Result<Vec<bool>, AssetError> {
    Ok(match region {
        Region::Box { min, max } => {
            cloud.positions.iter().map(|p| (0..3).all(|a| p[a] >= min[a] && p[a] <= max[a])).collect()
        }
        Region::Sphere { center, radius } => cloud
            .positions
            .iter()
            .map(|p| (0..3).map(|a| (p[a] - center[a]).powi(2)).sum::<f32>() <= radius * radius)
            .collect(),
        Region::Depth { max_depth } => within_depth(cloud, *max_depth),
        Region::Color { color, tolerance } => cloud
            .sh_dc
            .iter()
            .map(|&dc| {
                let c = base_color(dc);
                (0..3).map(|k| (c[k] - color[k]).powi(2)).sum::<f32>().sqrt() <= *tolerance
            })
            .collect(),
        Region::Kmeans { clusters, cluster } => {
            if *clusters == 0 || cluster >= clusters {
                return Err(AssetError::Segment {
                    message: format!("kmeans: cluster {cluster} is not in 0..{clusters}"),
                });
            }
            let colors: Vec<[f32; 3]> = cloud.sh_dc.iter().map(|&dc| base_color(dc)).collect();
            let assignment = kmeans(&colors, *clusters as usize, 0);
            assignment.iter().map(|&a| a == *cluster as usize).collect()
        }
        Region::GltfMaterial { name } | Region::GltfNode { name } => {
            let labels = labels.ok_or_else(|| AssetError::Segment {
                message: format!("rule for glTF name `{name}` needs a glTF/GLB input"),
            })?;
            let (names, ids, what) = match region {
                Region::GltfMaterial { .. } => (&labels.material_names, &labels.material, "glTF material"),
                _ => (&labels.node_names, &labels.node, "glTF node"),
            };
            let wanted = index_of(names, name, what)?;
            if ids.len() != cloud.len() {
                return Err(AssetError::Segment {
                    message: format!("{what} labels cover {} of {} Gaussians", ids.len(), cloud.len()),
                });
            }
            ids.iter().map(|&m| m == wanted).collect()
        }
        Region::Weight { attribute, threshold } => {
            weights_of(cloud, attribute, labels)?.iter().map(|&w| w >= *threshold).collect()
        }
    })
}

/// Each Gaussian's value of the mesh vertex attribute `attribute` (a painted weight).
pub fn weights_of<'a>(
    cloud: &Cloud,
    attribute: &str,
    labels: Option<&'a GltfLabels>,
) -> Result<&'a [f32], AssetError> {
    let labels = labels.ok_or_else(|| AssetError::Segment {
        message: format!("weight attribute `{attribute}` needs a mesh source (glTF/GLB or a PLY mesh)"),
    })?;
    let Some(a) = labels.weight_names.iter().position(|n| n == attribute) else {
        let known = if labels.weight_names.is_empty() { "none".to_string() } else { labels.weight_names.join(", ") };
        return Err(AssetError::Segment {
            message: format!(
                "the source has no scalar vertex attribute `{attribute}` (it has: {known}; glTF custom attributes \
                 start with `_`, Blender writes them with the exporter's export_attributes)"
            ),
        });
    };
    let w = &labels.weights[a];
    if w.len() != cloud.len() {
        return Err(AssetError::Segment {
            message: format!("weight `{attribute}` covers {} of {} Gaussians", w.len(), cloud.len()),
        });
    }
    Ok(w)
}

/// Which Gaussians lie at most `max_depth` below the nearest surface Gaussian (the surface
/// itself is depth 0; interior Gaussians of a cloud with no surface count as depth 0). A bounded,
/// exact search: deep Gaussians find nothing within `max_depth` and cost little.
pub fn within_depth(cloud: &Cloud, max_depth: f32) -> Vec<bool> {
    use rayon::prelude::*;
    let surface = NearestSurface::surface_of(cloud, max_depth);
    (0..cloud.len())
        .into_par_iter()
        .map(|i| !cloud.interior[i] || surface.is_empty() || surface.within(cloud.positions[i], max_depth).is_some())
        .collect()
}

/// Lloyd's k-means with k-means++ seeding (seeded, so reproducible); clusters are renumbered
/// by increasing luminance, so `cluster = 0` is always the darkest.
pub fn kmeans(points: &[[f32; 3]], k: usize, seed: u64) -> Vec<usize> {
    if points.is_empty() || k == 0 {
        return vec![0; points.len()];
    }
    let mut rng = rand_pcg::Pcg64Mcg::seed_from_u64(seed);
    let d2 = |a: [f32; 3], b: [f32; 3]| (0..3).map(|i| (a[i] - b[i]).powi(2)).sum::<f32>();
    let mut centres = vec![points[rng.random_range(0..points.len())]];
    let mut best: Vec<f32> = points.iter().map(|&p| d2(p, centres[0])).collect();
    while centres.len() < k {
        let total: f32 = best.iter().sum();
        let next = if total > 0.0 {
            let mut r = rng.random::<f32>() * total;
            best.iter()
                .position(|&b| {
                    r -= b;
                    r <= 0.0
                })
                .unwrap_or(points.len() - 1)
        } else {
            rng.random_range(0..points.len())
        };
        centres.push(points[next]);
        for (b, &p) in best.iter_mut().zip(points) {
            *b = b.min(d2(p, points[next]));
        }
    }
    let mut assignment = vec![0usize; points.len()];
    for _ in 0..50 {
        let mut changed = false;
        for (a, &p) in assignment.iter_mut().zip(points) {
            let c = (0..k).min_by(|&x, &y| d2(p, centres[x]).total_cmp(&d2(p, centres[y]))).unwrap_or(0);
            changed |= c != *a;
            *a = c;
        }
        let mut sums = vec![[0.0f64; 4]; k];
        for (&a, &p) in assignment.iter().zip(points) {
            for i in 0..3 {
                sums[a][i] += p[i] as f64;
            }
            sums[a][3] += 1.0;
        }
        for (c, s) in centres.iter_mut().zip(&sums) {
            if s[3] > 0.0 {
                *c = [(s[0] / s[3]) as f32, (s[1] / s[3]) as f32, (s[2] / s[3]) as f32];
            }
        }
        if !changed {
            break;
        }
    }
    let luminance = |c: [f32; 3]| 0.2126 * c[0] + 0.7152 * c[1] + 0.0722 * c[2];
    let mut order: Vec<usize> = (0..k).collect();
    order.sort_by(|&a, &b| luminance(centres[a]).total_cmp(&luminance(centres[b])));
    let mut rank = vec![0; k];
    for (r, &c) in order.iter().enumerate() {
        rank[c] = r;
    }
    assignment.into_iter().map(|a| rank[a]).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cloud_of(colors: &[[f32; 3]], interior: &[bool], positions: &[[f32; 3]]) -> Cloud {
        let n = colors.len();
        Cloud {
            positions: positions.to_vec(),
            scales: vec![[0.01; 3]; n],
            rotations: vec![[1.0, 0.0, 0.0, 0.0]; n],
            opacities: vec![1.0; n],
            sh_dc: colors.iter().map(|c| crate::gaussians::color::dc_from_linear(*c)).collect(),
            material_ids: vec![0; n],
            interior: interior.to_vec(),
            ..Cloud::default()
        }
    }

    #[test]
    fn watermelon_fixture_segments_rind_flesh_and_seeds() {
        let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("fixtures/watermelon_segments.toml");
        let file = SegmentFile::load(&path).unwrap();
        let betas: Vec<f32> = file.materials.iter().map(|m| m.beta.unwrap()).collect();
        assert_eq!(betas, vec![0.6, 2.0, 5.0]);
        // A green surface Gaussian, red flesh deep inside, a black seed deep inside, red flesh just under the rind.
        let colors = [[0.1, 0.45, 0.1], [0.8, 0.08, 0.1], [0.02, 0.02, 0.02], [0.8, 0.08, 0.1]];
        let positions = [[1.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.3, 0.0, 0.0], [0.99, 0.0, 0.0]];
        let mut cloud = cloud_of(&colors, &[false, true, true, true], &positions);
        segment(&mut cloud, &file.material_names(), &file.default, &file.segments, None).unwrap();
        assert_eq!(cloud.material_ids, vec![1, 0, 2, 1]);
    }

    #[test]
    fn kmeans_separates_clusters_and_numbers_them_dark_first() {
        let mut pts = Vec::new();
        for i in 0..50 {
            let e = i as f32 * 1e-3;
            pts.push([0.9 - e, 0.9, 0.9]);
            pts.push([0.05 + e, 0.05, 0.05]);
            pts.push([0.8, 0.1 + e, 0.1]);
        }
        let a = kmeans(&pts, 3, 7);
        for i in 0..50 {
            assert_eq!(a[3 * i], 2);
            assert_eq!(a[3 * i + 1], 0);
            assert_eq!(a[3 * i + 2], 1);
        }
    }

    #[test]
    fn gltf_rules_need_labels_and_unknown_names_are_errors() {
        let mut cloud = cloud_of(&[[0.5; 3]; 2], &[false, false], &[[0.0; 3], [1.0; 3]]);
        let names = vec!["a".to_string(), "b".to_string()];
        let rule = SegmentRule::GltfMaterial { material: "b".into(), name: "Skin".into() };
        assert!(segment(&mut cloud, &names, "a", std::slice::from_ref(&rule), None).is_err());
        let labels = GltfLabels {
            material_names: vec!["Body".into(), "Skin".into()],
            material_shininess: vec![None, None],
            node_names: vec!["root".into()],
            material: vec![0, 1],
            node: vec![0, 0],
            weight_names: vec!["_PAINT".into()],
            weights: vec![vec![0.2, 0.9]],
        };
        segment(&mut cloud, &names, "a", std::slice::from_ref(&rule), Some(&labels)).unwrap();
        assert_eq!(cloud.material_ids, vec![0, 1]);
        let paint = SegmentRule::Weight { material: "b".into(), attribute: "_PAINT".into(), threshold: 0.5 };
        let mut painted = cloud.clone();
        segment(&mut painted, &names, "a", std::slice::from_ref(&paint), Some(&labels)).unwrap();
        assert_eq!(painted.material_ids, vec![0, 1]);
        let missing = SegmentRule::Weight { material: "b".into(), attribute: "_NONE".into(), threshold: 0.5 };
        let e = segment(&mut painted, &names, "a", &[missing], Some(&labels)).unwrap_err().to_string();
        assert!(e.contains("_NONE") && e.contains("_PAINT"), "{e}");
        let bad = SegmentRule::GltfNode { material: "b".into(), name: "nope".into() };
        let e = segment(&mut cloud, &names, "a", &[bad], Some(&labels)).unwrap_err().to_string();
        assert!(e.contains("nope"), "{e}");
        assert!(segment(&mut cloud, &names, "zzz", &[], None).is_err());
    }
}
