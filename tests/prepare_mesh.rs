//! glTF import on every real fixture, and clear errors for what we cannot read.

mod common;

use std::path::PathBuf;

use splatbake::prepare::mesh::{load_gltf, sample::sample_surface, sample::SurfaceOptions};
use splatbake::prepare::AssetError;

fn gltf_fixtures() -> Vec<PathBuf> {
    let dir = common::real_fixtures().join("gltf");
    let mut files = Vec::new();
    for entry in std::fs::read_dir(&dir).unwrap() {
        let p = entry.unwrap().path();
        if p.is_dir() {
            for e in std::fs::read_dir(&p).unwrap() {
                let q = e.unwrap().path();
                if q.extension().is_some_and(|x| x == "gltf") {
                    files.push(q);
                }
            }
        } else if p.extension().is_some_and(|x| x == "glb") {
            files.push(p);
        }
    }
    files.sort();
    files
}

#[test]
fn every_real_gltf_fixture_imports_and_samples() {
    let files = gltf_fixtures();
    assert!(files.len() >= 8, "expected the 8 real glTF fixtures, found {files:?}");
    for path in files {
        let mesh = load_gltf(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
        assert!(!mesh.triangles.is_empty());
        let (lo, hi) = mesh.bounds().unwrap();
        let diag = ((0..3).map(|k| (hi[k] - lo[k]).powi(2)).sum::<f32>()).sqrt();
        let spacing = (mesh.area() as f32 / 20_000.0).sqrt();
        let (cloud, _) = sample_surface(&mesh, &SurfaceOptions::with_spacing(spacing)).unwrap();
        cloud.validate().unwrap();
        assert!(cloud.len() > 10_000, "{}: {} samples", path.display(), cloud.len());
        assert!(diag > 0.0 && diag.is_finite());
        let name = path.file_name().unwrap().to_string_lossy().into_owned();
        // Textured fixtures must have decoded textures (cat.glb's are WebP via EXT_texture_webp).
        if ["BoxTextured.glb", "BoxTextured.gltf", "Fox.glb", "cat.glb", "low-poly-tree.glb"].contains(&name.as_str()) {
            assert!(!mesh.textures.is_empty(), "{name}: no texture decoded");
            let textured = mesh.materials.iter().filter(|m| m.base_color_texture.is_some()).count();
            assert!(textured > 0, "{name}: no material uses its texture");
        }
        if name == "TextureTransformTest.gltf" {
            assert!(mesh.materials.len() >= 9);
        }
        if name == "BoxVertexColors.glb" {
            let distinct: std::collections::BTreeSet<[u32; 3]> =
                mesh.colors.iter().map(|c| [c[0].to_bits(), c[1].to_bits(), c[2].to_bits()]).collect();
            assert!(distinct.len() > 2, "COLOR_0 not read");
        }
        // Colours vary over a textured surface (a constant colour means the texture was ignored).
        if name == "cat.glb" {
            let mean = cloud.sh_dc.iter().map(|c| c[0]).sum::<f32>() / cloud.len() as f32;
            let var = cloud.sh_dc.iter().map(|c| (c[0] - mean).powi(2)).sum::<f32>() / cloud.len() as f32;
            assert!(var > 1e-3, "cat colours are flat: variance {var}");
        }
    }
}

#[test]
fn skinned_fox_is_imported_in_bind_pose_at_its_authored_size() {
    let mesh = load_gltf(&common::real_fixtures().join("gltf/Fox.glb")).unwrap();
    let (lo, hi) = mesh.bounds().unwrap();
    // The Fox's bind-pose vertices span about 155 units nose to tail; a node transform
    // applied on top of the skin would shrink or move it.
    let extent = (0..3).map(|k| hi[k] - lo[k]).fold(0.0f32, f32::max);
    assert!(extent > 100.0 && extent < 200.0, "extent {extent}");
}

#[test]
fn unsupported_required_extensions_and_garbage_give_clear_errors() {
    let dir = tempfile::tempdir().unwrap();
    let draco = dir.path().join("draco.gltf");
    std::fs::write(
        &draco,
        r#"{"asset":{"version":"2.0"},"extensionsUsed":["KHR_draco_mesh_compression"],"extensionsRequired":["KHR_draco_mesh_compression"]}"#,
    )
    .unwrap();
    let err = load_gltf(&draco).unwrap_err();
    assert!(matches!(err, AssetError::UnsupportedExtension { .. }));
    let msg = err.to_string();
    assert!(msg.contains("KHR_draco_mesh_compression") && msg.contains("draco.gltf"), "{msg}");

    let garbage = dir.path().join("bad.glb");
    std::fs::write(&garbage, b"glTF\x02\x00\x00\x00garbage-garbage").unwrap();
    let msg = load_gltf(&garbage).unwrap_err().to_string();
    assert!(msg.contains("bad.glb"), "{msg}");

    let bad_index = dir.path().join("index.gltf");
    std::fs::write(&bad_index, r#"{"asset":{"version":"2.0"},"scenes":[{"nodes":[5]}]}"#).unwrap();
    let msg = load_gltf(&bad_index).unwrap_err().to_string();
    assert!(msg.contains("scenes[0].nodes[0]"), "{msg}");
}
